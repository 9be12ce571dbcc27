"""Hydraulics-only speed: 10 servo valves + 10 cylinders + pump, prescribed loads (the paper's stand-up).

Prints the real-time factor (simulated s per wall s) of the production integrator (ROS34PW2 with the block Jacobian
at 250 us; also with the step-size choice of sim.step_tolerance = 3e-4 against the sub-steps alone) and of RK4 at its converged 31.25 us for both fidelity levels, the cost of one right-hand-side evaluation
(in a compiled loop, as the integrators' stages call it, and called from Python) and of one Jacobian refresh, and
RK-Merson for reference. Ratios are measured in the same run.

``--against DIR`` compares this tree with another checkout DIR of the repository (for example a ``git worktree`` of
an earlier commit): ``--rounds`` alternating pairs of processes, each running ``--quick`` (ROS34PW2 full level, the
right-hand side, the Jacobian refresh, one W-solve) with ``exo_mj`` imported from its tree; medians per tree and the
median of the per-round ratios (this tree / DIR; > 1: this tree is faster). Both wall-clock and CPU (thread) time,
since on a loaded machine the CPU time of the process is the steadier figure. Each tree compiles once into its own
subdirectory of the numba cache (the cache is keyed by the kernel sources).

``--inprocess DIR`` compares the two trees inside one process, where the load of a shared machine hits both alike
within a round: each tree's package is copied under another module name (``exo_this``, ``exo_other``, below the
numba cache directory, so that the copies' kernels are cached too), and ``--rounds`` rounds time, one tree after the
other (the order alternating), one stage right-hand side and the hydraulics of one 0.5 ms body step
(``advance_rosw``, 2 sub-steps, reference without a sine as in the coupled runs), by the CPU clock; the least time
of each (what the machine's other load adds is never negative) and the median of the per-round ratios.
Usage: .venv/bin/python benchmarks/bench_hydraulics.py [--json] [--quick] [--against DIR [--rounds N]]
       [--inprocess DIR [--rounds N]]
"""

import argparse
import importlib
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np
from numba import njit

from exo_mj.hydraulics import model as M
from exo_mj.hydraulics import rosw as R
from exo_mj.hydraulics.equilibrium import solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem

TABLE3 = np.array([4038, 2960, 2960, 4038, 2960, 2960, 4230, 2342, 4230, 2342.0])


def system(fidelity):
    hs = HydraulicSystem(fidelity=fidelity)
    hs.set_prescribed_masses([40.0] * 10)
    strokes = np.array([c.stroke for c in hs.cylinders])
    z0 = 0.2 * strokes
    hs.set_closed_loop(bias_current=solve_equilibrium(hs, z0, TABLE3))
    hs.set_reference(z0 + 0.3 * strokes, amp=0.3 * strokes, omega=2 * math.pi / 3, phase=-math.pi / 2, t0=0.0)
    hs.set_load(TABLE3)
    return hs


def rtf(step, seconds=1.0, dt=1e-3, repeats=3, clock=time.perf_counter):
    best = 0.0
    for _ in range(repeats):
        t0 = clock()
        for _ in range(int(seconds / dt)):
            step(dt)
        best = max(best, seconds / (clock() - t0))
    return best


@njit(cache=False)  # not cached: the kernel it calls depends on the tree exo_mj is imported from (--against)
def _rhs_loop(n, t, y, G, S, D, U, A, dydt, O, OG):
    """n stage evaluations (no outputs) as the integrators make them: rhs_lanes on a packed lane block where the
    tree has it, else rhs_core."""
    if HAS_LANES:
        X = np.empty(M.lane_block_size(D.shape[0]))
        M.pack_lanes(D, U, X)
        for _ in range(n):
            M.rhs_lanes(t, y, G, S, D, U, A, dydt, O, OG, False, X)
    else:
        for _ in range(n):
            M.rhs_core(t, y, G, S, D, U, A, dydt, O, OG, False)
    return dydt[0]


HAS_LANES = hasattr(M, "rhs_lanes")


@njit(cache=False)
def _solve_loop(n, gh, Wp, Wd, Jc, x0, x, tmp):
    """n W-solves as each ROS34PW2 stage makes them (rosw._solve_w, same signature in the trees compared), each of
    the right-hand side x0 copied into x first (the copy is timed with it)."""
    for _ in range(n):
        for k in range(x0.shape[0]):
            x[k] = x0[k]
        R._solve_w(gh, Wp, Wd, Jc, x, tmp)
    return x[0]


def per_call_us(f, n, clock, repeats=5):
    """Median over repeats of the time of f(n) / n, in us."""
    times = []
    for _ in range(repeats):
        t0 = clock()
        f(n)
        times.append((clock() - t0) / n * 1e6)
    return statistics.median(times)


def quick(substep):
    """The figures compared by --against: ROS34PW2 at the full level (real-time factor by wall and CPU clock),
    one stage right-hand side in a compiled loop and one called from Python, one Jacobian refresh, one stage's
    W-solve in a compiled loop (us, CPU)."""
    out = {}
    hs = system("full")
    hs.step_rosw(1e-3, substep)
    out["full_rosw_realtime_factor"] = rtf(lambda dt: hs.step_rosw(dt, substep))
    out["full_rosw_realtime_factor_cpu"] = rtf(lambda dt: hs.step_rosw(dt, substep), clock=time.thread_time)
    for _ in range(100):  # a state inside the motion, not the start
        hs.step_rosw(1e-3, substep)
    y, d, O, OG = hs.y.copy(), np.zeros(hs.nstate), np.zeros((10, M.NO)), np.zeros(M.NOG)
    args = (hs.t, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    _rhs_loop(10, *args)
    out["rhs_stage_us_cpu"] = per_call_us(lambda n: _rhs_loop(n, *args), 20000, time.thread_time)
    out["rhs_stage_us"] = per_call_us(lambda n: _rhs_loop(n, *args), 20000, time.perf_counter)

    def from_python(n):
        for _ in range(n):
            M.rhs(hs.t, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    out["rhs_call_from_python_us_cpu"] = per_call_us(from_python, 5000, time.thread_time)
    out["jacobian_refresh_us_cpu"] = per_call_us(lambda n: [hs.refresh_jacobian(substep) for _ in range(n)], 500,
                                                 time.thread_time)
    gh = R.ROSW_GAMMA * substep  # one stage's solve: x0 = gamma h f at the state, W from the refresh above
    M.rhs(hs.t, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    x0, x = gh * d, np.empty_like(d)
    sargs = (gh, hs._winv_pump, hs._winv_drive, hs.jac_supply, x0, x, hs._tmp)
    _solve_loop(10, *sargs)
    out["w_solve_us_cpu"] = per_call_us(lambda n: _solve_loop(n, *sargs), 20000, time.thread_time)
    return out


def against(other, rounds, substep):
    """Alternating --quick processes of this tree and of the tree ``other``; medians and per-round ratios."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    runs = {"this": [], "other": []}
    for r in range(rounds):
        for tag, tree in (("other", other), ("this", here)) if r % 2 == 0 else (("this", here), ("other", other)):
            env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
            cmd = [sys.executable, os.path.abspath(__file__), "--quick", "--json", "--substep", str(substep)]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            runs[tag].append(json.loads(res.stdout))
    keys = runs["this"][0].keys()
    out = {"this_tree": here, "other_tree": os.path.abspath(other), "rounds": rounds}
    for k in keys:
        a = [x[k] for x in runs["this"]]
        b = [x[k] for x in runs["other"]]
        speed = (lambda p, q: p / q) if "realtime" in k else (lambda p, q: q / p)  # > 1: this tree faster
        out[k] = {"this": statistics.median(a), "other": statistics.median(b),
                  "speedup_median_per_round": statistics.median(speed(p, q) for p, q in zip(a, b)),
                  "this_all": a, "other_all": b}
    return out


def _package_copy(tree, name):
    """tree's exo_mj package as the module ``name`` (copied, every 'exo_mj' in its sources renamed) in a folder of
    its own below the numba cache directory, with the tree's models/ and scenarios/ beside it; that folder goes on
    sys.path. Returns the package's hydraulics modules (model, rosw, network, equilibrium)."""
    import numba

    root = os.path.join(numba.config.CACHE_DIR or os.path.expanduser("~/.cache"), "inprocess_ab", name)
    src = os.path.join(os.path.abspath(tree), "exo_mj")
    dst = os.path.join(root, name)
    texts = {}
    for folder, _, files in os.walk(src):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                with open(path, encoding="utf-8") as fh:
                    texts[os.path.relpath(path, src)] = re.sub(r"\bexo_mj\b", name, fh.read())
    for rel, text in texts.items():  # written only where changed: numba's cache index keys on the file's time
        path = os.path.join(dst, rel)
        old = None
        if os.path.exists(path):
            with open(path, encoding="utf-8") as fh:
                old = fh.read()
        if old != text:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
    for sub in ("models", "scenarios"):
        link = os.path.join(root, sub)
        if os.path.islink(link):
            os.remove(link)
        elif os.path.isdir(link):
            shutil.rmtree(link)
        os.symlink(os.path.join(os.path.abspath(tree), sub), link)
    sys.path.insert(0, root)
    return [importlib.import_module(f"{name}.hydraulics.{m}") for m in ("model", "rosw", "network", "equilibrium")]


def _timing_loops(Mm, Rm):
    """Compiled loops of n stage right-hand sides and of n body steps (advance_rosw from a saved state) of the
    package whose model and rosw modules are Mm, Rm."""
    @njit(cache=False)
    def rhs_n(n, t, y, G, S, D, U, A, dydt, O, OG, flag):
        X = np.empty(Mm.lane_block_size(D.shape[0]))
        Mm.pack_lanes(D, U, X)
        for _ in range(n):
            Mm.rhs_lanes(t, y, G, S, D, U, A, dydt, O, OG, flag, X)
        return dydt[0]

    @njit(cache=False)
    def step_n(n, t, y0, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ld, lg, cl, Wp, Wd, Jc, tmp):
        for _ in range(n):
            y[:] = y0
            Rm.advance_rosw(t, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ld, lg, cl, Wp, Wd, Jc, tmp)
        return y[0]
    return rhs_n, step_n


def inprocess(other, rounds, substep):
    """This tree against the tree ``other`` in one process (module doc): least CPU us per call and the median of
    the per-round ratios (> 1: this tree faster), and the largest difference of dydt at the same state (relative
    to the rate's largest magnitude over the drives)."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cases = {}
    for tag, tree in (("this", here), ("other", other)):
        Mm, Rm, Nm, Em = _package_copy(tree, f"exo_{tag}")

        def held(sine):
            """The bench's system 100 ms into its motion (sine) or holding its start posture (no sine)."""
            hs = Nm.HydraulicSystem(fidelity="full")
            hs.set_prescribed_masses([40.0] * 10)
            strokes = np.array([c.stroke for c in hs.cylinders])
            z0 = 0.2 * strokes
            hs.set_closed_loop(bias_current=Em.solve_equilibrium(hs, z0, TABLE3))
            if sine:
                hs.set_reference(z0 + 0.3 * strokes, amp=0.3 * strokes, omega=2 * math.pi / 3, phase=-math.pi / 2,
                                 t0=0.0)
            else:
                hs.set_reference(z0, t0=0.0)
            hs.set_load(TABLE3)
            for _ in range(100):
                hs.step_rosw(1e-3, substep)
            return hs

        hs = held(False)
        hs.refresh_jacobian(substep)
        rhs_n, step_n = _timing_loops(Mm, Rm)
        ra = (hs.t, hs.y.copy(), hs.G, hs.S, hs.D, hs.U, hs.A, np.zeros(hs.nstate), hs.O, hs.OG)
        sa = (hs.t, hs.y.copy(), hs.y.copy(), substep, 2, hs.G, hs.S, hs.D, hs.U, hs.A, hs.work, hs.O, hs.OG,
              hs.avg, hs.avg_g, hs.ledger_d, hs.ledger_g, hs.clamps, hs._winv_pump, hs._winv_drive, hs.jac_supply,
              hs._tmp)
        off = Mm.FLAG[Mm.OFF]
        rhs_n(1, *ra, off)
        step_n(1, *sa)
        hm = held(True)
        cases[tag] = {"rhs": (lambda k, f=rhs_n, a=ra, fl=off: f(k, *a, fl), 5000),
                      "step": (lambda k, f=step_n, a=sa: f(k, *a), 500), "moving": hm, "model": Mm}
    # dydt of both trees at this tree's state 100 ms into the bench's motion (away from the held posture, where
    # rates are differences of far larger flows); the states after 100 ms differ by the two trees' round-off
    ref = cases["this"]["moving"]
    dd = {}
    for tag, c in cases.items():
        h = c["moving"]
        d = np.zeros_like(ref.y)
        c["model"].rhs(ref.t, ref.y, h.G, h.S, h.D, h.U, h.A, d, h.O, h.OG)
        dd[tag] = d
    # each rate's difference against the largest magnitude of that rate over the drives (a rate near zero in one
    # drive would make a plain relative difference meaningless); the pump's against itself
    npump = Mm.NPUMP
    scale = np.abs(dd["other"]).copy()
    drv = scale[npump:].reshape(-1, Mm.NDRV)
    drv[:] = drv.max(axis=0)
    rel = np.abs(dd["this"] - dd["other"]) / np.maximum(scale, 1e-300)
    out = {"this_tree": here, "other_tree": os.path.abspath(other), "rounds": rounds,
           "dydt_max_diff_of_scale": float(rel.max())}
    times = {(tag, k): [] for tag in cases for k in ("rhs", "step")}
    for r in range(rounds):
        for tag in (("this", "other") if r % 2 else ("other", "this")):
            for k in ("rhs", "step"):
                fn, n = cases[tag][k]
                c0 = time.thread_time()
                fn(n)
                times[tag, k].append((time.thread_time() - c0) / n * 1e6)
    for k, name in (("rhs", "rhs_stage_us_cpu"), ("step", "body_step_hydraulics_us_cpu")):
        a, b = times["this", k], times["other", k]
        out[name] = {"this_min": min(a), "other_min": min(b), "speedup_of_min": min(b) / min(a),
                     "speedup_median_per_round": statistics.median(q / p for p, q in zip(a, b))}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--substep", type=float, default=2.5e-4, help="ROS34PW2 sub-step, s (scenario default)")
    ap.add_argument("--rk4-substep", type=float, default=3.125e-5, help="RK4 sub-step, s")
    ap.add_argument("--quick", action="store_true", help="only the figures --against compares")
    ap.add_argument("--against", metavar="DIR", help="compare with the checkout DIR (alternating processes)")
    ap.add_argument("--rounds", type=int, default=5, help="--against: pairs of processes; --inprocess: rounds")
    ap.add_argument("--inprocess", metavar="DIR", help="compare with the checkout DIR inside this process")
    args = ap.parse_args()
    if args.inprocess:
        print(json.dumps(inprocess(args.inprocess, args.rounds, args.substep), indent=1))
        return
    if args.against or args.quick:
        out = against(args.against, args.rounds, args.substep) if args.against else quick(args.substep)
        print(json.dumps(out, indent=1))
        return
    out = {"rosw_substep_s": args.substep, "rk4_substep_s": args.rk4_substep}
    for fid in ("full", "reduced"):
        hs = system(fid)
        hs.step_rosw(1e-3, args.substep)  # compile / load cache
        hs.step_rk4(1e-3, args.rk4_substep)
        out[f"{fid}_rosw_realtime_factor"] = rtf(lambda dt: hs.step_rosw(dt, args.substep))
        out[f"{fid}_rk4_realtime_factor"] = rtf(lambda dt: hs.step_rk4(dt, args.rk4_substep))
        out[f"{fid}_states"] = hs.n_active_states
    # the step-size choice (sim.step_tolerance, the scenarios' default 3e-4) against the sub-steps alone, alternating
    pair = {0.0: system("full"), 3e-4: system("full")}
    for tol, s in pair.items():
        s.step_tolerance = tol
        s.step_rosw(1e-3, args.substep)
    rounds = [{tol: rtf(lambda dt: s.step_rosw(dt, args.substep), seconds=0.5, repeats=1) for tol, s in pair.items()}
              for _ in range(5)]
    out["full_rosw_step_choice_realtime_factor"] = statistics.median(r[3e-4] for r in rounds)
    out["full_rosw_step_choice_speedup"] = statistics.median(r[3e-4] / r[0.0] for r in rounds)
    st = pair[3e-4].step_stats
    out["full_rosw_step_choice_share_in_double_steps"] = float(2 * st[1] / (st[0] + 2 * st[1]))
    hs = system("full")
    y, d, O, OG = hs.y.copy(), np.zeros(hs.nstate), np.zeros((10, M.NO)), np.zeros(M.NOG)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        M.rhs(0.0, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    out["rhs_call_from_python_us"] = (time.perf_counter() - t0) / n * 1e6
    steps = out["full_rk4_realtime_factor"]
    out["rhs_inside_compiled_loop_us"] = 1e6 / (steps * 4 / args.rk4_substep)  # RK4's, outputs and its loop included
    for _ in range(100):
        hs.step_rosw(1e-3, args.substep)
    y = hs.y.copy()
    stage = (hs.t, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    _rhs_loop(10, *stage)
    out["rhs_stage_us"] = per_call_us(lambda k: _rhs_loop(k, *stage), 20000, time.perf_counter)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        hs.refresh_jacobian(args.substep)
    out["jacobian_refresh_us"] = (time.perf_counter() - t0) / n * 1e6
    hs = system("full")
    hs.step_merson(1e-3)
    out["full_merson_realtime_factor"] = rtf(lambda dt: hs.step_merson(dt), seconds=0.5, repeats=1)
    out["merson_steps_per_ms"] = float(hs.merson_stats[0]) / (hs.t * 1e3)
    out["ratio_rosw_to_rk4"] = out["full_rosw_realtime_factor"] / out["full_rk4_realtime_factor"]
    out["ratio_reduced_to_full_rosw"] = out["reduced_rosw_realtime_factor"] / out["full_rosw_realtime_factor"]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")


if __name__ == "__main__":
    main()
