"""Coupled stand-up speed against a MuJoCo-only run of the same model and motion, measured in one process.

* coupled: scenarios/standup.toml as `exo-mj run` does it (full hydraulics, mobility coupling), recording on, with
  the default stepping (the compiled loop of exo_mj.fast_loop);
* the same run with ``stepping="python"`` (one Python call per body step, the path before issue 13), so that the
  before / after ratio comes from the same run;
* the same run with the overrides of ``--before`` (default ``sim.second_pass="solve"``: MuJoCo's constraint solver
  as the second pass of every body step, the stepping before the linear second pass; session 9 compared
  ``sim.step_tolerance=0.0``), for the same reason;
* MuJoCo only: the same model with the 10 tendon motors turned into MuJoCo's built-in position actuators
  (kp, kv on the cylinder lengths), tracking the same reference at the same body timestep (Python loop over
  ``mj_step``, as a user of the bindings writes it) and the same loop compiled (``mj_step`` called from numba);
  and the same with servos stiff enough to track the reference about as closely as the coupled run
  (TRACKING_GAINS, ``*_tracking``): the issue's servos (SERVO_GAINS) let the stand-up's cylinders lag up to
  34 mm, and its feet then carry a third of the coupled run's constraint rows (``mujoco_only_fidelity``).
Prints the median real-time factors of --repeats alternating runs and their ratios (and every run), for the
stand-up and (under "walk") two strides of the walk, by the wall clock (the real-time factors) and, as the steadier
figure on a shared VM, by the CPU clock of the same runs' time loops (``*_cpu``: the hypervisor's steal left out);
--json prints one JSON object. --profile adds where one body
step's time goes in the compiled loop, each part timed alone in compiled loops at the same state; --profile-loop R
adds the split measured inside the loop itself (a copy of the loop that counts the CPU's cycles between the parts
of every body step, fast_loop.PROFILE_PARTS), for the default and --before, R whole stand-ups each. --cold adds a
stand-up in a fresh process with an empty numba cache (compile time, then the real-time factor of its loop).
Usage: .venv/bin/python benchmarks/bench_coupled.py [--json] [--profile] [--cold] [--repeats N] [--no-walk]
       [--chunks R] [--profile-loop R] [--before 'KEY=VALUE,...']
"""

import argparse
import json
import types as pytypes
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import njit  # noqa: E402
from numba import types as nbtypes  # noqa: E402
from numba.core import cgutils  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

from exo_mj import fast_loop as fl  # noqa: E402
from exo_mj import mjc  # noqa: E402

from exo_mj import body, motion  # noqa: E402
from exo_mj.constants import CYLINDERS  # noqa: E402
from exo_mj.modes import body_runs  # noqa: E402
from exo_mj.modes.body_runs import build_body_simulation, simulate_body  # noqa: E402
from exo_mj import scenario as scn  # noqa: E402

mjc.load()
_mj_step = mjc.external("mj_step")
_mj_forward = mjc.external("mj_forward")
_mj_forwardSkip = mjc.external("mj_forwardSkip")
_mj_checkAcc = mjc.external("mj_checkAcc")
_mj_implicit = mjc.external("mj_implicit")


_LOOP_CPU = [0.0]


def _cpu_timed(run):
    """run (body_runs._run_fast / _run_python) with the CPU time of this thread over it kept in _LOOP_CPU."""
    def timed(*args, **kwargs):
        c0 = time.thread_time()
        try:
            return run(*args, **kwargs)
        finally:
            _LOOP_CPU[0] = time.thread_time() - c0
    return timed


# the time loops of simulate_body, timed by the CPU clock too: on this shared VM the wall clock of a run also holds
# the time the hypervisor gives other guests (steal), which the thread's CPU time leaves out
body_runs._run_fast = _cpu_timed(body_runs._run_fast)
body_runs._run_python = _cpu_timed(body_runs._run_python)


def coupled(sc, stepping="auto"):
    """(real-time factor by the wall clock of the time loop, info); info["loop_cpu_time_s"]: its CPU time."""
    rec, hs, info, err = simulate_body(sc, stepping=stepping)
    assert err is None, err
    assert stepping != "auto" or info["stepping"] == "fast", info.get("stepping_reason")
    info["loop_cpu_time_s"] = _LOOP_CPU[0]
    ch = rec.channels()
    late = ch["time"] >= 0.2
    info["max_tracking_error_m"] = max(float(np.abs(ch[f"{c}.length"] - ch[f"{c}.reference_length"])[late].max())
                                       for c in CYLINDERS)
    return sc.duration / info["loop_wall_time_s"], info


@njit(cache=False)
def _mj_steps(m, d, n, ctrl, lengths):
    for k in range(n):
        ctrl[:] = lengths[k + 1]
        _mj_step(m, d)


#: the position servos of MuJoCo alone on the cylinder lengths (kp N/m, kv N s/m): the issue's baseline, and
#: servos that track the reference as closely as the coupled run does (its contact rows too; mujoco_only_fidelity)
SERVO_GAINS = (2.0e5, 2.0e3)
TRACKING_GAINS = (1.0e7, 1.0e5)


def mujoco_only(sc, compiled=False, cpu=None, gains=SERVO_GAINS, check=None):
    """Real-time factor of MuJoCo alone by the wall clock; with a list ``cpu``, the one by the CPU clock is
    appended to it; with a dict ``check``, the largest tracking error of the cylinder lengths after 0.2 s (m) and
    the median count of constraint rows (every 50th step) go into it (Python loop only)."""
    spec = body.load_spec(scn.resolve_path(sc.body.model), payload_kg=sc.body.payload,
                          heel_support_m=sc.body.heel_support)
    for act in spec.actuators:
        act.set_to_position(kp=gains[0], kv=gains[1])  # a position servo on the cylinder length
    model = body.compile_fused(spec)  # the same fused model as the coupled run
    dt = sc.sim.body_timestep
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    T = sc.duration
    ref = motion.GAITS[sc.mode](model, sc.motion, dt, T + dt)  # the reference `exo-mj run` uses
    data.qpos[:] = ref.qpos[0]
    mujoco.mj_forward(model, data)
    n = int(round(T / dt))
    if compiled:
        lengths = np.ascontiguousarray(ref.lengths)
        _mj_steps(model._address, data._address, 0, data.ctrl, lengths)  # compile
        c0, t0 = time.thread_time(), time.perf_counter()
        _mj_steps(model._address, data._address, n, data.ctrl, lengths)
    elif check is not None:
        ten = body.cylinder_ids(model)
        err, rows = 0.0, []
        c0, t0 = time.thread_time(), time.perf_counter()
        for k in range(n):
            data.ctrl[:] = ref.lengths[k + 1]
            mujoco.mj_step(model, data)
            if k % 50 == 0:
                rows.append(data.nefc)
                if k * dt >= 0.2:
                    err = max(err, float(np.abs(data.ten_length[ten] - ref.lengths[k + 1]).max()))
        check.update(max_tracking_error_m=err, median_constraint_rows=float(np.median(rows)))
    else:
        c0, t0 = time.thread_time(), time.perf_counter()
        for k in range(n):
            data.ctrl[:] = ref.lengths[k + 1]
            mujoco.mj_step(model, data)
    wall, c = time.perf_counter() - t0, time.thread_time() - c0
    if cpu is not None:
        cpu.append(T / c)
    return T / wall


@njit(cache=False)
def _forward_n(m, d, n):
    for _ in range(n):
        _mj_forward(m, d)


@njit(cache=False)
def _second_pass_n(m, d, n, stage):
    for _ in range(n):
        _mj_forwardSkip(m, d, stage, np.int32(0))
        _mj_checkAcc(m, d)
        _mj_implicit(m, d)


@njit(cache=False)
def _linear_pass_n(adr, mjv, efc, sa, iv, n):
    m, d = adr[0], adr[1]
    for _ in range(n):
        fl._linear_second_pass(adr, mjv, efc, sa, iv)
        _mj_checkAcc(m, d)
        _mj_implicit(m, d)


@njit(cache=False)
def _mobility_n(adr, mjv, efc, sa, iv, fv, n):
    for _ in range(n):
        fl._mobility(adr, mjv, efc, sa, iv, fv)


@njit(cache=False)
def _hydraulics_n(ha, iv, fv, n, y0, t0, refresh):
    """n body steps' hydraulics, each from the state y0 at the time t0 (s) that a body step handed them (its rods
    synced): held there, the step neither drifts nor refreshes its Jacobian after the first call; with ``refresh``
    every call refreshes it first, as the loop does every ``jacobian_refresh`` (s)."""
    y = ha[0]
    for _ in range(n):
        y[:] = y0
        fv[fl.F_HT] = t0
        if refresh:
            fv[fl.F_JACT] = -np.inf
        fl._hydraulics(ha, iv, fv)


def breakdown(sc, n=2000):
    """Where one body step's time goes in the compiled loop: each part timed alone in a compiled loop of n calls
    (no Python in between) at the same state 0.5 s into the stand-up (state restored between parts), the least of
    5 such timings; the hydraulics from the state a body step hands them (each call from it again: alone, without
    the body, they would drift), plus the Jacobian refreshes at the rate of the 1000 steps before; 'glue' is the
    whole step (the compiled loop, recording at the record rate) minus the parts. Microseconds per body step."""
    model, ref, sim = build_body_simulation(sc)
    s = sc.sim
    sim.prepare()
    sim.settle(s.settle_time)
    hs = sim.hs
    refreshes = hs.jacobian_refreshes
    for _ in range(1000):
        sim.step()
    refreshes = (hs.jacobian_refreshes - refreshes) / 1000  # per body step, as the run makes them
    # one more step, its hydraulics' starting state kept (the rods synced to the body, as the loop hands it over)
    advance, handed = sim._advance_hydraulics, []

    def keep(dt, h):
        handed.append((hs.y.copy(), hs.t))
        return advance(dt, h)
    sim._advance_hydraulics = keep
    try:
        sim.step()
    finally:
        sim._advance_hydraulics = advance
    y_handed, t_handed = handed[0]
    d = sim.data
    saved = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), hs.y.copy(), hs.t, sim.time, sim._steps)
    fast = sim._fast_stepper()
    m_, d_ = model._address, d._address
    stage = np.int32(mujoco.mjtStage.mjSTAGE_VEL)

    def restore():
        d.qpos[:], d.qvel[:], d.ctrl[:], hs.y[:] = saved[:4]
        hs.t, sim.time, sim._steps = saved[4:]
        mujoco.mj_forward(model, d)
        fast._pull()

    def per_call(fn, calls=n, repeats=5):
        """Least time per call of ``repeats`` timings of ``calls`` calls, each from the saved state (the least:
        what the other guests of this VM add to a timing is never negative)."""
        restore()
        fn(1)
        best = math.inf
        for _ in range(repeats):
            restore()
            t0 = time.perf_counter()
            fn(calls)
            best = min(best, (time.perf_counter() - t0) / calls * 1e6)
        return best

    f = fast
    if sim.second_pass == "linear" and sim._h_factor:
        second = ("second pass, linear (the first solve's response) + mj_checkAcc + mj_implicit",
                  lambda k: _linear_pass_n(f.adr, f.mjv, f.efc, f.sa, f.iv, k))
    else:
        second = ("MuJoCo mj_forwardSkip (new force) + mj_checkAcc + mj_implicit",
                  lambda k: _second_pass_n(m_, d_, k, stage))
    held = per_call(lambda k: _hydraulics_n(f.ha, f.iv, f.fv, k, y_handed, t_handed, False))
    out = {"MuJoCo mj_forward": per_call(lambda k: _forward_n(m_, d_, k)),
           second[0]: per_call(second[1]),
           "mobility refresh (per step, 1 in mobility_interval)": per_call(
               lambda k: _mobility_n(f.adr, f.mjv, f.efc, f.sa, f.iv, f.fv, k)) / s.mobility_interval,
           "hydraulics (compiled sub-steps, Jacobian refreshes included)": held + refreshes * (per_call(
               lambda k: _hydraulics_n(f.ha, f.iv, f.fv, k, y_handed, t_handed, True), calls=max(n // 20, 10)) - held)}
    from exo_mj.recorder import BoundsCheck, Recorder, body_record_index

    every = max(1, int(round(1.0 / (s.record_rate * s.body_timestep))))
    root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_z", "root_x")]
    check = BoundsCheck(hs)
    bounds = (check.p_idx, check.p_max, check.x_idx, check.x_max)
    lengths, qpos = np.ascontiguousarray(ref.lengths), np.ascontiguousarray(ref.qpos)

    def whole(k):
        rec = Recorder(k // every + 1, with_body=True, nq=model.nq)
        f.run(k, every, rec, body_record_index(rec, sim, *root), lengths, qpos, bounds)

    total = per_call(whole)
    out["glue (balance, rod sync, force write, checks, recording at the record rate)"] = total - sum(out.values())
    out["whole body step"] = total
    return out


def breakdown_python(sc, n=2000):
    """Where one body step's time goes on the Python path (stepping="python"): each part timed alone, n times, at
    the same state 0.5 s into the stand-up (state restored between parts); 'glue' is the whole step minus the
    parts. Microseconds per body step."""
    model, _, sim = build_body_simulation(sc, stepping="python")  # exactly as `exo-mj run` builds it
    s = sc.sim
    dt = s.body_timestep
    sim.prepare()
    sim.settle(s.settle_time)
    for _ in range(1000):
        sim.step()
    d, hs = sim.data, sim.hs
    saved = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), hs.y.copy(), hs.t)

    def restore():
        d.qpos[:], d.qvel[:], d.ctrl[:], hs.y[:] = saved[:4]
        hs.t = saved[4]
        mujoco.mj_forward(model, d)

    def per_call(fn, calls=n):
        restore()
        fn()
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        return (time.perf_counter() - t0) / calls * 1e6

    out = {"MuJoCo mj_forward": per_call(lambda: mujoco.mj_forward(model, d)),
           "MuJoCo mj_forwardSkip (new force) + mj_implicit": per_call(
               lambda: (mujoco.mj_forwardSkip(model, d, mujoco.mjtStage.mjSTAGE_VEL, 0), mujoco.mj_implicit(model, d))),
           "mobility refresh (per step, 1 in mobility_interval)": per_call(sim._refresh_mobility) / s.mobility_interval,
           "hydraulics (compiled sub-steps, Jacobian refreshes included)": per_call(
               lambda: hs.step(dt, s.hydraulic_substep, s.integrator))}
    restore()
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step()
    total = (time.perf_counter() - t0) / n * 1e6
    out["glue (balance, rod sync, force write, checks, Python)"] = total - sum(out.values())
    out["whole body step"] = total
    return out


def measure(sc, before, repeats):
    """Median real-time factors of ``repeats`` alternating rounds (coupled, MuJoCo only, coupled on the Python
    path, MuJoCo only compiled, coupled as ``before``, the same scenario with --before's overrides) of the scenario
    ``sc``, after one warm-up round (numba cache, MuJoCo), and every run. The ratios are per round, then the
    median."""
    fixed = before
    coupled(sc), coupled(sc, "python"), mujoco_only(sc, compiled=True), coupled(fixed)
    rounds, cpu, subs, tight = [], [], [], []
    fidelity = {"servo": {}, "tracking": {}}
    mujoco_only(sc, check=fidelity["servo"]), mujoco_only(sc, gains=TRACKING_GAINS, check=fidelity["tracking"])
    for _ in range(repeats):  # alternate, so the VM's load drifts hit all alike
        rtf, info = coupled(sc)
        cpu_mj = []
        rtf_mj = mujoco_only(sc, cpu=cpu_mj)
        tight.append(mujoco_only(sc, gains=TRACKING_GAINS))
        cpu.append((sc.duration / info["loop_cpu_time_s"], cpu_mj[0]))
        rtf_py, _ = coupled(sc, "python")
        rounds.append((rtf, rtf_mj, rtf_py, mujoco_only(sc, compiled=True)))
        subs.append(coupled(fixed)[0])
    med = [statistics.median(r[i] for r in rounds) for i in range(4)]
    return {"realtime_factor": med[0], "mujoco_only_realtime_factor": med[1],
            "ratio_to_mujoco_only": statistics.median(r[0] / r[1] for r in rounds),
            # the same pairs by the CPU clock (time loop of the coupled run, MuJoCo's loop): the steadier figure
            "realtime_factor_cpu": statistics.median(c[0] for c in cpu),
            "mujoco_only_realtime_factor_cpu": statistics.median(c[1] for c in cpu),
            "ratio_to_mujoco_only_cpu": statistics.median(c[0] / c[1] for c in cpu),
            "ratio_per_pair_cpu": [c[0] / c[1] for c in cpu],
            "python_path_realtime_factor": med[2],
            "speedup_over_python_path": statistics.median(r[0] / r[2] for r in rounds),
            "mujoco_only_compiled_realtime_factor": med[3],
            "ratio_to_mujoco_only_compiled": statistics.median(r[0] / r[3] for r in rounds),
            "before_realtime_factor": statistics.median(subs),
            "before_ratio_to_mujoco_only": statistics.median(s / r[1] for s, r in zip(subs, rounds)),
            "speedup_over_before": statistics.median(r[0] / s for s, r in zip(subs, rounds)),
            "before_all_runs": subs,
            "realtime_factor_all_runs": [r[0] for r in rounds], "mujoco_only_all_runs": [r[1] for r in rounds],
            "python_path_all_runs": [r[2] for r in rounds], "mujoco_only_compiled_all_runs": [r[3] for r in rounds],
            "ratio_per_pair": [r[0] / r[1] for r in rounds], "duration_s": sc.duration,
            # MuJoCo alone with servos that track like the coupled run (and so carry its contact rows)
            "mujoco_only_tracking_realtime_factor": statistics.median(tight),
            "ratio_to_mujoco_only_tracking": statistics.median(r[0] / m for r, m in zip(rounds, tight)),
            "ratio_per_pair_tracking": [r[0] / m for r, m in zip(rounds, tight)],
            "mujoco_only_fidelity": {"servo_gains": SERVO_GAINS, "tracking_gains": TRACKING_GAINS,
                                     "coupled_max_tracking_error_m": info["max_tracking_error_m"], **fidelity},
            "body_timestep_s": sc.sim.body_timestep, "hydraulic_substep_s": sc.sim.hydraulic_substep,
            "hydraulic_integrator": sc.sim.integrator, "setup_wall_time_s": info["setup_wall_time_s"],
            "compile_wall_time_s": info["compile_wall_time_s"]}


class _ChunkClock:
    """A progress sink that keeps the wall time between the ends of the compiled loop's chunks (0.1 s of simulated
    time each): chunks 1, 2, ... of the recorded run (the first has no start mark), then the last call's record."""

    def __init__(self):
        self.marks = []

    def update(self, t):
        self.marks.append(time.perf_counter())

    def chunks(self):
        return np.diff(self.marks)


def _mujoco_chunks(sc, chunk=200):
    """Wall time of every ``chunk`` steps of MuJoCo alone (as mujoco_only, Python loop over mj_step)."""
    spec = body.load_spec(scn.resolve_path(sc.body.model), payload_kg=sc.body.payload,
                          heel_support_m=sc.body.heel_support)
    for act in spec.actuators:
        act.set_to_position(kp=2.0e5, kv=2.0e3)
    model = body.compile_fused(spec)
    dt = sc.sim.body_timestep
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    ref = motion.GAITS[sc.mode](model, sc.motion, dt, sc.duration + dt)
    data.qpos[:] = ref.qpos[0]
    mujoco.mj_forward(model, data)
    n = int(round(sc.duration / dt))
    marks = [time.perf_counter()]
    for k in range(n):
        data.ctrl[:] = ref.lengths[k + 1]
        mujoco.mj_step(model, data)
        if (k + 1) % chunk == 0:
            marks.append(time.perf_counter())
    return np.diff(marks)


def chunk_minima(sc, before, repeats):
    """The steadier figure on a VM whose neighbours come in bursts: the same runs as measure(), alternating, each
    timed per chunk of 0.1 s of simulated time; each chunk's least time over the ``repeats`` runs, summed. Returns
    the real-time factors of those sums (coupled, coupled as ``before``, MuJoCo alone) and their ratios."""
    fixed = before
    runs = {"coupled": [], "before": [], "mujoco_only": []}
    assert sc.sim.body_timestep * fl.FastStepper.CHUNK == 0.1
    nk = int(round(sc.duration / 0.1)) - 1
    for _ in range(repeats):
        for name, scen in (("coupled", sc), ("before", fixed)):
            clock = _ChunkClock()
            result = simulate_body(scen, progress=clock)
            assert result.error is None, result.error
            runs[name].append(clock.chunks()[:nk])  # chunks 1 .. nk
        runs["mujoco_only"].append(_mujoco_chunks(sc)[1:nk + 1])
    best = {k: float(np.sum(np.min(np.array(v), axis=0))) for k, v in runs.items()}
    rtf = {k: nk * 0.1 / v for k, v in best.items()}
    return {"realtime_factor": rtf["coupled"], "before_realtime_factor": rtf["before"],
            "mujoco_only_realtime_factor": rtf["mujoco_only"],
            "ratio_to_mujoco_only": rtf["coupled"] / rtf["mujoco_only"],
            "before_ratio_to_mujoco_only": rtf["before"] / rtf["mujoco_only"],
            "speedup_over_before": rtf["coupled"] / rtf["before"], "repeats": repeats}


@intrinsic
def _cycles(typingctx):
    """The CPU's cycle counter (llvm.readcyclecounter: rdtsc on x86-64, a constant rate on current CPUs)."""
    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return nbtypes.int64(), codegen


_NPART = len(fl.PROFILE_PARTS)


@njit(inline="always")
def _counting_mark(iv, part):
    """fast_loop._mark for the profiled loop: the cycles since the last mark into iv[I_PROF + part], the body
    steps into iv[I_PROF + NPART], the stamp into iv[I_PROF + NPART + 1]."""
    t = _cycles()
    if part >= 0:
        iv[fl.I_PROF + part] += t - iv[fl.I_PROF + _NPART + 1]
        if part == _NPART - 1:
            iv[fl.I_PROF + _NPART] += 1
    iv[fl.I_PROF + _NPART + 1] = t


@njit
def _now():
    return _cycles()


def _cycle_rate(seconds=0.3):
    """Cycles per second of _cycles against the wall clock."""
    t0, c0 = time.perf_counter(), _now()
    while time.perf_counter() - t0 < seconds:
        pass
    return (_now() - c0) / (time.perf_counter() - t0)


def loop_profile(scenarios, repeats):
    """Where a body step's time goes inside the compiled loop itself: a copy of fast_loop.run_chunk compiled here
    with _mark counting the CPU's cycles between the parts of every body step (PROFILE_PARTS), the scenarios'
    whole runs (settling and the recorded run) alternating ``repeats`` times with MuJoCo alone. For each scenario
    (name -> scenario) the run with the fewest cycles per body step, its parts in us, and the median of the runs;
    MuJoCo alone's least and median us per step of the same rounds."""
    plain = fl.run_chunk.py_func
    loops = {}

    def profiled(kernel):
        if id(kernel) not in loops:
            g = dict(plain.__globals__)
            g["_mark"] = _counting_mark
            if kernel is not None:
                g["_feedback"] = kernel
            loops[id(kernel)] = (kernel, njit(cache=False)(pytypes.FunctionType(plain.__code__, g, "run_chunk_prof")))
        return loops[id(kernel)][1]

    steppers = []
    init = fl.FastStepper.__init__

    def init_and_keep(self, sim):
        init(self, sim)
        fb = sim.reference_feedback
        self.fn = profiled(fb.kernel if fb is not None else None)
        steppers.append(self)

    fl.FastStepper.__init__ = init_and_keep
    try:
        rate = _cycle_rate()
        runs = {name: [] for name in scenarios}
        alone = []
        for r in range(repeats + 1):  # the first round compiles
            for name, sc in scenarios.items():
                del steppers[:]
                coupled(sc)
                iv = max(steppers, key=lambda f: f.iv[fl.I_PROF + _NPART]).iv
                per_step = iv[fl.I_PROF:fl.I_PROF + _NPART] / iv[fl.I_PROF + _NPART] / rate * 1e6
                if r:
                    runs[name].append(per_step)
            if r:
                sc = next(iter(scenarios.values()))
                alone.append(sc.sim.body_timestep / mujoco_only(sc) * 1e6)
    finally:
        fl.FastStepper.__init__ = init
    out = {"cycles_per_us": rate / 1e6, "repeats": repeats,
           "mujoco_only_us_per_step": {"least": min(alone), "median": statistics.median(alone)}}
    for name, rs in runs.items():
        best = min(rs, key=lambda x: x.sum())
        med = np.median(np.array(rs), axis=0)
        out[name] = {"least_run_us_per_step": {p: float(v) for p, v in zip(fl.PROFILE_PARTS, best)},
                     "least_run_whole_step_us": float(best.sum()),
                     "median_us_per_step": {p: float(v) for p, v in zip(fl.PROFILE_PARTS, med)},
                     "median_whole_step_us": float(np.median([x.sum() for x in rs]))}
    return out


def cold(scenario="scenarios/standup.toml"):
    """A stand-up in a fresh process with an empty numba cache directory: its compile time (outside the loop) and
    the real-time factor of its loop, against a warm run in a second fresh process on the now filled cache."""
    code = ("import json, time; t = time.perf_counter(); from exo_mj import scenario as scn; "
            "from exo_mj.modes.body_runs import simulate_body; "
            f"r = simulate_body(scn.load({scenario!r})); "
            "print(json.dumps({'rtf': r.info['loop_wall_time_s'] and scn.load(%r).duration / "
            "r.info['loop_wall_time_s'], 'compile_wall_time_s': r.info['compile_wall_time_s'], "
            "'process_wall_time_s': time.perf_counter() - t}))" % scenario)
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("cold", "warm"):
            p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            out[name] = json.loads(p.stdout.strip().splitlines()[-1])
    out["cold_over_warm_realtime_factor"] = out["cold"]["rtf"] / out["warm"]["rtf"]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--profile", action="store_true", help="add the per-part breakdown of one body step")
    ap.add_argument("--repeats", type=int, default=5, help="coupled / MuJoCo-only pairs, alternating (median)")
    ap.add_argument("--no-walk", action="store_true", help="the stand-up only")
    ap.add_argument("--cold", action="store_true", help="add a stand-up in a fresh process, empty numba cache")
    ap.add_argument("--chunks", type=int, default=0, metavar="R",
                    help="add the chunk-minimum figures (chunk_minima) of R alternating runs of each")
    ap.add_argument("--profile-loop", type=int, default=0, metavar="R",
                    help="add the in-loop split of a body step (loop_profile), R rounds, default and --before")
    ap.add_argument("--before", default='sim.second_pass="solve"', metavar="OVERRIDES",
                    help="comma-separated --set overrides of the 'before' runs (default: %(default)s)")
    args = ap.parse_args()
    before = [o for o in args.before.split(",") if o]
    walk = ["duration=3.6"]  # two strides
    sc = scn.load("scenarios/standup.toml")
    sc_before = scn.load("scenarios/standup.toml", before)
    out = {"before_overrides": before, **measure(sc, sc_before, args.repeats)}
    if not args.no_walk:
        out["walk"] = measure(scn.load("scenarios/walk.toml", walk), scn.load("scenarios/walk.toml", walk + before),
                              args.repeats)
    if args.chunks:
        out["chunk_minima"] = chunk_minima(sc, sc_before, args.chunks)
        if not args.no_walk:
            out["walk"]["chunk_minima"] = chunk_minima(scn.load("scenarios/walk.toml", walk),
                                                       scn.load("scenarios/walk.toml", walk + before), args.chunks)
    if args.profile:
        out["breakdown_us_per_body_step"] = breakdown(sc)
        out["breakdown_python_path_us_per_body_step"] = breakdown_python(sc)
    if args.profile_loop:
        out["loop_profile"] = loop_profile({"default": sc, "before": sc_before}, args.profile_loop)
    if args.cold:
        out["cold_start"] = cold()
    print(json.dumps(out, indent=1) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
