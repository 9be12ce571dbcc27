"""The fast stepping path: many body steps of :class:`exo_mj.coupling.CoupledSimulation` in one compiled call.

One call of :func:`run_chunk` runs up to ``nmax`` body steps with no Python in between: the balance spring, MuJoCo's
forward pass (its C functions called from numba, :mod:`exo_mj.mjc`), the Hessian mobility refresh every
``mobility_interval`` steps and wherever the constraint rows change (the variable-size constraint arrays read from
the MjData arena at the addresses MuJoCo stores in ``mjData``), the reference-feedback hook, the rod sync, the
pressure law, the hydraulic sub-steps (ROS34PW2 with its Jacobian refreshes, or RK4), the force write, the second
pass (the first solve's linear response, or MuJoCo's solver again: ``sim.second_pass``) and the integration, the
finiteness check and, in a recorded run, the samples at the record rate. It returns to Python at the end of the
chunk (progress, Ctrl-C) or with a code where Python must act (a divergence to raise, a sample beyond the physical
bounds to name). The same kernels as the Python path (:meth:`CoupledSimulation.step`) run in the same order on the
same arrays, so the two paths agree bit for bit where the kernels come from the cache, and to round-off where this
loop was compiled in a process that compiled its callees too (LLVM may then inline them; ``tests/test_fast_path.py``).

One constraint solve per body step (``mj_step1`` / forces / ``mj_step2``, a0 and the mobility from the previous
step's solve) was measured and dropped: 12 % faster, but up to 4 % of a channel's range away from the two-solve
step over a stand-up (benchmarks/README.md).

Units SI; shapes as in :mod:`exo_mj.coupling_kernels`.
"""

from __future__ import annotations

import math
import types as pytypes

import numpy as np
from numba import njit

from exo_mj import coupling_kernels as K
from exo_mj import mjc
from exo_mj.hydraulics.pressure_control import LoadSensing, control_step, required_body
from exo_mj.hydraulics.model import borrowed
from exo_mj.hydraulics.rk import advance_rk4
from exo_mj.hydraulics.rosw import advance_rosw, advance_rosw_paired, block_jacobian, makeup_switched, update_inverses
from exo_mj.recorder import record_body_sample

mjc.load()  # the symbols must be visible before the loop compiles or loads from the cache
_STAGE_NONE = 0  # mjSTAGE_NONE, compiled in (checked against the bindings in FastStepper)
_mj_forward = mjc.external("mj_forward")
_mj_forwardSkip = mjc.external("mj_forwardSkip")
_mj_implicit = mjc.external("mj_implicit")
_mj_fwdActuation = mjc.external("mj_fwdActuation")
_mj_checkPos = mjc.external("mj_checkPos")
_mj_checkVel = mjc.external("mj_checkVel")
_mj_checkAcc = mjc.external("mj_checkAcc")

#: the parts of a body step that :func:`_mark` separates (benchmarks/bench_coupled.py --profile-loop)
PROFILE_PARTS = ("recording", "balance spring + MuJoCo's first pass", "mobility refresh + row check",
                 "reference feedback + rod sync + pressure law", "hydraulics", "force write + second pass",
                 "mj_checkAcc + mj_implicit + finiteness check")
PROFILE_SLOTS = len(PROFILE_PARTS) + 2  # the parts' counts, the body steps, the last mark
# integer state / settings (iv) and float state / settings (fv) of run_chunk
(I_STEPS, I_CLIPS, I_HAVE_PREV, I_JREF, I_STEP, I_NTOTAL, I_EVERY, I_RECK, I_BAD, I_COUPLE, I_INTERVAL, I_INTEG,
 I_NSUB, I_LAW, I_AHEAD, I_REFLAST, I_STAGE_VEL, I_LAWSTEPS, I_FB, I_NV, I_MKUP, I_LINEAR, I_HFACT, I_LINSTEPS,
 I_XREFRESH, I_PROF, NI) = (*range(26), 26 + PROFILE_SLOTS)
(F_TIME, F_HT, F_JACT, F_ROSWH, F_DT, F_H, F_JREFRESH, F_SUMCMD, F_TBAD, F_PROBE, F_MKBELOW, F_PRABOVE, F_STEPTOL,
 NF) = range(14)
# return codes
OK, HYD_DIVERGED, BODY_NONFINITE, OUT_OF_BOUNDS, LAYOUT_ERROR = range(5)


@njit(cache=True)
def _no_feedback(k, settle, dt, qpos, qvel, subtree_com, xpos, ref_lengths, *args):
    return None


_feedback = _no_feedback  # a variant with a reference feedback replaces this global (see _variant)


@njit(cache=True)
def _mobility(adr, mjv, efc, sa, iv, fv):
    """Refresh A (sa[8]) at the present forward pass: from the constraint Hessian, or by finite differences where
    H is not positive definite (as CoupledSimulation._refresh_mobility). Returns (code, qacc0): qacc0 the
    accelerations at the applied force (MjData.qacc, or its saved copy after the probes)."""
    m, d = adr[0], adr[1]
    qpos, qvel, qacc, qfrc_applied, ctrl, ten_J, ten_length, ten_velocity, Mm, subtree_com, xpos, qfrc_actuator = \
        mjv[:12]
    lay, jac, A, mob_scale, H, Y, qacc_copy, dq, no_map = sa[2], sa[6], sa[8], sa[11], sa[12], sa[13], sa[14], \
        sa[15], sa[16]
    ok, nefc, efc_J, row_D, row_state, row_efc, efc_type, efc_id, _, _, _ = mjc.constraint_rows(efc, iv[I_NV])
    if not ok:
        return LAYOUT_ERROR, qacc
    if nefc == 0:
        row_efc = no_map
    if K.hessian_mobility(ten_J, lay, jac, mob_scale, Mm, efc_J, row_D, row_state, row_efc, H, Y, A):
        # the factor serves the linear second pass while the rows stay these
        iv[I_HFACT] = 1 if K.active_set(efc_type, efc_id, row_state, row_efc, sa[20], True) else 0
        if iv[I_HFACT] != 0:
            K.force_response(H, Y, sa[22], sa[21])
        return OK, qacc
    iv[I_HFACT] = 0
    # finite differences of the forward dynamics, one-sided, FD probe on each actuator in turn
    K.tendon_jacobian(ten_J, lay, jac)
    nv = qacc.size
    for i in range(nv):
        qacc_copy[i] = qacc[i]
    probe = fv[F_PROBE]
    n = A.shape[0]
    for j in range(n):
        base = ctrl[j]
        ctrl[j] = base + probe
        _mj_forwardSkip(m, d, np.int32(iv[I_STAGE_VEL]), np.int32(1))
        for i in range(nv):
            dq[i, j] = qacc[i]
        ctrl[j] = base
    for i in range(nv):
        for j in range(n):
            dq[i, j] -= qacc_copy[i]
    for a in range(n):
        for j in range(n):
            s = 0.0
            for i in range(nv):
                s += jac[a, i] * dq[i, j]
            A[a, j] = s / probe
    return OK, qacc_copy


@njit(cache=True)
def _hydraulics(ha, iv, fv):
    """All hydraulic sub-steps of one body step (as HydraulicSystem.step_rosw / step_rk4). Returns the code."""
    (y, U, hA, S, G, D, work, O, OG, avg, avg_g, ledger_d, ledger_g, clamps, winv_pump, winv_drive, jac_supply,
     tmp, f0, yp, fp, fd_scale, jac_pump, jac_drive, mk_idx, mk_open, winv_pump2, winv_drive2, O0, OG0, inv_scale,
     step_stats, winv_stale) = ha
    # views without reference counts for the kernels below (model.borrowed: ~70 atomic count updates per body step
    # fewer); ha holds the arrays
    y, U, hA, S, G, D, work, O, OG, avg, avg_g = (borrowed(y), borrowed(U), borrowed(hA), borrowed(S), borrowed(G),
                                                  borrowed(D), borrowed(work), borrowed(O), borrowed(OG),
                                                  borrowed(avg), borrowed(avg_g))
    ledger_d, ledger_g, clamps, winv_pump, winv_drive, jac_supply, tmp = (
        borrowed(ledger_d), borrowed(ledger_g), borrowed(clamps), borrowed(winv_pump), borrowed(winv_drive),
        borrowed(jac_supply), borrowed(tmp))
    h = fv[F_H]
    nsub = iv[I_NSUB]
    if iv[I_INTEG] == 0:
        if iv[I_MKUP] != 0 and makeup_switched(y, mk_idx, mk_open, fv[F_MKBELOW], fv[F_PRABOVE]):
            fv[F_JACT] = -np.inf  # refresh now (an open valve is a stiff path W must contain)
        if fv[F_ROSWH] != h or abs(fv[F_HT] - fv[F_JACT]) >= fv[F_JREFRESH] * (1.0 - 1e-9):
            block_jacobian(fv[F_HT], y, G, S, D, U, hA, fd_scale, f0, yp, fp, O, OG, jac_pump, jac_drive, jac_supply)
            winv_stale[:] = 1
            fv[F_ROSWH] = h
            fv[F_JACT] = fv[F_HT]
            iv[I_JREF] += 1
        paired = fv[F_STEPTOL] > 0.0 and nsub >= 2
        update_inverses(h, paired, jac_pump, jac_drive, winv_pump, winv_drive, winv_pump2, winv_drive2, winv_stale)
        if paired:
            t_new, code = advance_rosw_paired(fv[F_HT], y, h, nsub, G, S, D, U, hA, work, O, OG, avg, avg_g,
                                              ledger_d, ledger_g, clamps, winv_pump, winv_drive, jac_supply, tmp,
                                              winv_pump2, winv_drive2, O0, OG0, inv_scale, fv[F_STEPTOL],
                                              step_stats, jac_pump, jac_drive, winv_stale)
        else:
            t_new, code = advance_rosw(fv[F_HT], y, h, nsub, G, S, D, U, hA, work, O, OG, avg, avg_g, ledger_d,
                                       ledger_g, clamps, winv_pump, winv_drive, jac_supply, tmp)
    else:
        t_new, code = advance_rk4(fv[F_HT], y, h, nsub, G, S, D, U, hA, work, O, OG, avg, avg_g, ledger_d, ledger_g,
                                  clamps)
    if code != 0:
        fv[F_TBAD] = t_new
        return HYD_DIVERGED
    fv[F_HT] = t_new
    return OK


@njit(cache=True, inline="always")
def _mark(iv, part):
    """The end of ``part`` (an index of PROFILE_PARTS; -1: a body step begins) of a body step: nothing here, so the
    loop compiles it away; benchmarks/bench_coupled.py --profile-loop compiles a copy of the loop in which it adds
    the CPU's cycles since the last mark to iv[I_PROF + part]."""
    return None


@njit(cache=True)
def _factor_stale(efc, sa, iv):
    """(code, stale): whether the constraint rows or their states differ from those of the last refresh, whose
    Hessian factor the linear second pass would use (then the caller refreshes the mobility now)."""
    ok, nefc, _, _, row_state, row_efc, efc_type, efc_id, _, _, _ = mjc.constraint_rows(efc, iv[I_NV])
    if not ok:
        return LAYOUT_ERROR, False
    if K.active_set(efc_type, efc_id, row_state, row_efc if nefc else sa[16], sa[20], False):
        return OK, False
    iv[I_XREFRESH] += 1
    return OK, True


@njit(cache=True)
def _linear_second_pass(adr, mjv, efc, sa, iv):
    """The second pass as the first solve's linear response to the new cylinder forces (CoupledSimulation.step,
    K.linear_response). Returns OK where it was taken, LAYOUT_ERROR, or -1 where a row would change state (then
    the caller runs MuJoCo's solver)."""
    m, d = adr[0], adr[1]
    qacc, Mm, qfrc_actuator, qfrc_smooth, qfrc_constraint, actuator_force = (mjv[2], mjv[8], mjv[11], mjv[12],
                                                                             mjv[13], mjv[14])
    lay, no_map, qfrc_prev, qn, dq, G, force_prev = sa[2], sa[16], sa[17], sa[18], sa[19], sa[21], sa[23]
    for i in range(qacc.size):
        qfrc_prev[i] = qfrc_actuator[i]
    for i in range(force_prev.size):
        force_prev[i] = actuator_force[i]
    _mj_fwdActuation(m, d)
    ok, nefc, efc_J, _, row_state, row_efc, _, _, efc_aref, ne, nf = mjc.constraint_rows(efc, iv[I_NV])
    if not ok:
        return LAYOUT_ERROR
    if not K.linear_response(G, force_prev, actuator_force, qacc, efc_J, efc_aref, row_state,
                             row_efc if nefc else no_map, ne, nf, qn, dq):
        return -1
    K.apply_linear_response(lay, Mm, qfrc_prev, qfrc_actuator, dq, qfrc_smooth, qfrc_constraint, qacc)
    iv[I_LINSTEPS] += 1
    return OK


@njit(cache=True)
def run_chunk(nmax, record, adr, mjv, efc, sa, ha, law, rec, fb_args, iv, fv):
    """Up to nmax body steps: settling (record False: the reference held at t = 0, until the time reaches 0) or the
    recorded run (record True: a sample every iv[I_EVERY] steps, I_NTOTAL steps in all, sample I_RECK next).

    adr: (2,) int64 MjModel and MjData addresses. mjv: the MjData views (qpos, qvel, qacc, qfrc_applied, ctrl,
    ten_J, ten_length, ten_velocity, M, subtree_com, xpos, qfrc_actuator). efc: mjc.DataLayout's (ints, words,
    arena_f, arena_i, offs). sa: the simulation's arrays (FastStepper.sim_arrays). ha: the hydraulic arrays.
    law: (par, state, geometry, ref_lengths) of the load-sensing law. rec: recorder blocks, record index,
    reference, bounds. fb_args: the reference feedback's args. iv, fv: integer / float state and settings (I_*,
    F_*), updated in place. Returns (code, steps done): OK, or the code of what Python must handle.
    """
    m, d = adr[0], adr[1]
    qpos, qvel, qacc, qfrc_applied, ctrl, ten_J, ten_length, ten_velocity, Mm, subtree_com, xpos, qfrc_actuator = \
        mjv[:12]
    (ref_qpos, ref_lengths, lay, kbc, balance, l_min, jac, jac_prev, A, force, ctrl_range, mob_scale) = sa[:12]
    y, U, hA, S = ha[0], ha[1], ha[2], ha[3]
    avg, avg_g = ha[9], ha[10]
    par, lstate, geom, law_ref = law
    glob, cyl, joint, qpos_rec, rec_idx, rec_lengths, rec_qpos, bounds = rec
    dt = fv[F_DT]
    couple = iv[I_COUPLE] != 0
    linear = couple and iv[I_LINEAR] != 0
    interval = iv[I_INTERVAL]
    stage_vel = np.int32(iv[I_STAGE_VEL])
    last = iv[I_REFLAST]
    settle = not record
    done = 0
    while done < nmax:
        _mark(iv, -1)
        t = fv[F_TIME]
        if settle:
            if not t < -1e-12:
                break
            k = 0
        else:
            step = iv[I_STEP]
            if step % iv[I_EVERY] == 0 and iv[I_RECK] <= step // iv[I_EVERY]:
                kr = min(max(int(round(t / dt)), 0), last)
                beyond = record_body_sample(iv[I_RECK], t, glob, cyl, joint, qpos_rec, rec_idx, y, S, avg, avg_g,
                                            ten_length, ten_velocity, rec_lengths, rec_qpos, kr, qpos, qfrc_actuator,
                                            balance, bounds)
                iv[I_RECK] += 1
                if beyond:
                    return OUT_OF_BOUNDS, done
            if step == iv[I_NTOTAL]:
                break
            k = min(max(int(round(t / dt)), 0), last)
        # ---- one body step (CoupledSimulation.step)
        _mark(iv, 0)
        K.balance_force(ref_qpos, k, dt, lay, kbc, qpos, qvel, qfrc_applied, balance)
        _mj_checkPos(m, d)
        _mj_checkVel(m, d)
        _mj_forwardSkip(m, d, np.int32(_STAGE_NONE), np.int32(1))  # mj_forward without the sensors
        _mark(iv, 1)
        qacc0 = qacc
        refresh = couple and iv[I_STEPS] % interval == 0
        if linear and not refresh and iv[I_HFACT] != 0:
            code, refresh = _factor_stale(efc, sa, iv)
            if code != OK:
                return code, done
        if refresh:
            code, qacc0 = _mobility(adr, mjv, efc, sa, iv, fv)
            if code != OK:
                return code, done
        iv[I_STEPS] += 1
        _mark(iv, 2)
        if iv[I_FB] != 0 and not settle:
            _feedback(k, settle, dt, qpos, qvel, subtree_com, xpos, ref_lengths, *fb_args)
        K.sync_rods(dt, k, settle, couple, fv[F_HT], iv[I_HAVE_PREV] != 0, lay, ten_J, ten_length, ten_velocity,
                    qvel, qacc0, l_min, ref_lengths, jac, jac_prev, A, force, y, U, hA, S)
        iv[I_HAVE_PREV] = 1
        if iv[I_LAW] == 1:
            required_body(y, U, avg, law_ref, k, iv[I_AHEAD], dt, geom, par, lstate)
            cmd = control_step(par, lstate, S)
            if not settle:
                iv[I_LAWSTEPS] += 1
                fv[F_SUMCMD] += cmd
        _mark(iv, 3)
        code = _hydraulics(ha, iv, fv)
        if code != OK:
            return code, done
        _mark(iv, 4)
        iv[I_CLIPS] += K.apply_force(avg, lay, ctrl_range, force, ctrl)
        # positions and velocities are those of mj_forward above: the constraint solution's linear response to the
        # new force, or actuation, acceleration and a constraint solve with it; then integrate (what mj_step would
        # do, without a second full pass)
        taken = False
        if linear and iv[I_HFACT] != 0:
            code = _linear_second_pass(adr, mjv, efc, sa, iv)
            if code == LAYOUT_ERROR:
                return code, done
            taken = code == OK
        if not taken:
            _mj_forwardSkip(m, d, stage_vel, np.int32(1))
        _mark(iv, 5)
        _mj_checkAcc(m, d)
        _mj_implicit(m, d)
        bad = K.first_nonfinite(qpos, qvel)
        if bad >= 0:
            iv[I_BAD] = bad
            return BODY_NONFINITE, done
        _mark(iv, 6)
        fv[F_TIME] = t + dt
        if record:
            iv[I_STEP] += 1
        done += 1
    return OK, done


_VARIANTS = {}


def _variant(kernel):
    """run_chunk calling ``kernel`` as the reference feedback instead of _no_feedback (numba caches no function
    that takes or closes over another dispatcher). A module-level kernel gets a generated source file in numba's
    cache directory (run_chunk's source, with the kernel imported as _feedback), so that its loop is compiled
    once and cached like run_chunk; any other kernel, or where that file cannot be written, a copy of run_chunk
    with the global rebound, compiled in this process."""
    key = id(kernel)
    if key not in _VARIANTS:
        fn = None
        try:
            fn = _cached_variant(kernel)
        except (OSError, ImportError, TypeError, ValueError):
            fn = None
        if fn is None:
            g = dict(run_chunk.py_func.__globals__)
            g["_feedback"] = kernel
            fn = njit(cache=False)(pytypes.FunctionType(run_chunk.py_func.__code__, g, "run_chunk_feedback"))
        _VARIANTS[key] = (kernel, fn)  # the kernel is kept alive with its id
    return _VARIANTS[key][1]


def _cached_variant(kernel):
    """The generated-file variant of :func:`_variant`, or None for a kernel that is not a module global."""
    import importlib
    import importlib.util
    import inspect
    import os

    import numba

    py = kernel.py_func
    module, name = py.__module__, py.__name__
    if getattr(importlib.import_module(module), name, None) is not kernel:
        return None
    here = run_chunk.py_func
    names = sorted(n for n in here.__code__.co_names if n in here.__globals__ and n != "_feedback")
    text = (f'"""Generated by exo_mj.fast_loop: run_chunk with the reference feedback {module}.{name}."""\n'
            f"from exo_mj.fast_loop import {', '.join(names)}  # noqa\n"
            f"from exo_mj.fast_loop import njit  # noqa\n"
            f"from {module} import {name} as _feedback  # noqa\n\n\n" + inspect.getsource(here))
    folder = os.path.join(numba.config.CACHE_DIR, "fast_loop_variants")
    os.makedirs(folder, exist_ok=True)
    stem = f"run_chunk__{module.replace('.', '_')}__{name}"
    path = os.path.join(folder, stem + ".py")
    old = None
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            old = f.read()
    if old != text:  # rewritten only when it changes: numba's cache index keys on the file's time stamp
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    import sys

    name = f"exo_mj_fast_loop_variant_{stem}"
    if name not in sys.modules:  # numba imports the module by name when it loads the loop from its cache
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            del sys.modules[name]
            raise
    return sys.modules[name].run_chunk


def unsupported(sim):
    """'' if the fast path can run ``sim`` (a CoupledSimulation), else why not (the Python path then runs it)."""
    err = mjc.unavailable(sim.data)
    if err:
        return err
    if sim.coupling == "mobility" and sim.mobility_method != "hessian":
        return "the finite-difference mobility runs in Python (mobility_method='fd')"
    if sim._efc_sparse:
        return "sparse constraint Jacobian (MjModel.opt.jacobian): the compiled mobility reads the dense one"
    law = sim.pressure_law
    if law is not None and not (type(law) is LoadSensing and law._body is not None):
        return f"pressure law {law.name!r} runs in Python"
    fb = sim.reference_feedback
    if fb is not None and not hasattr(fb.kernel, "py_func"):
        return "the reference feedback's kernel is not a numba function"
    return ""


class FastStepper:
    """Runs a :class:`~exo_mj.coupling.CoupledSimulation` through :func:`run_chunk`: packs its arrays once (views,
    no copies), moves its scalar state in and out of ``iv`` / ``fv`` around each call and turns the return codes
    into the Python path's exceptions."""

    CHUNK = 200  # body steps per call (0.1 s at 0.5 ms): progress and Ctrl-C in between, ~0.05 us per step

    def __init__(self, sim):
        import mujoco

        self.sim = sim
        m, d, hs = sim.model, sim.data, sim.hs
        self.layout = mjc.DataLayout(d)
        L = self.layout
        self.adr = np.array([m._address, d._address], dtype=np.int64)
        self.mjv = (d.qpos, d.qvel, d.qacc, d.qfrc_applied, d.ctrl, d.ten_J, d.ten_length, d.ten_velocity, d.M,
                    d.subtree_com, d.xpos, d.qfrc_actuator, d.qfrc_smooth, d.qfrc_constraint,
                    d.actuator_force)
        self.efc = (L.ints, L.words, L.arena_f, L.arena_i, L.offs)
        nv = m.nv
        self.sa = (sim._ref_qpos, sim._ref_lengths, sim._lay, sim._kbc, sim.balance, sim.l_min, sim._jac,
                   sim._jac_prev, sim.A, sim.force, sim._ctrl_range, sim._mob_scale, sim._H, sim._Y, sim._qacc0,
                   sim._dqacc, np.zeros(0, dtype=np.int32), sim._qfrc_prev, sim._qn, sim._dq_lin,
                   sim._active_set, sim._G, sim._gear, sim._force_prev)
        f0, yp, fp = hs._jac_scratch
        self._mk_open = hs._mk_open.copy()
        self.ha = (hs.y, hs.U, hs.A, hs.S, hs.G, hs.D, hs.work, hs.O, hs.OG, hs.avg, hs.avg_g, hs.ledger_d,
                   hs.ledger_g, hs.clamps, hs._winv_pump, hs._winv_drive, hs.jac_supply, hs._tmp, f0, yp, fp,
                   hs._fd_scale, hs.jac_pump, hs.jac_drive, hs._mk_idx, self._mk_open, hs._winv_pump2,
                   hs._winv_drive2, hs._O0, hs._OG0, hs._inv_scale, hs.step_stats, hs._winv_stale)
        law = sim.pressure_law
        if law is not None:
            self.law = (law.par, law.state, law.geometry, law._body[0])
            self._ahead = law._body[2]
        else:
            self.law = (np.zeros(1), np.zeros(1), np.zeros((1, 3)), np.zeros((2, 10)))
            self._ahead = 0
        self.iv = np.zeros(NI, dtype=np.int64)
        self.fv = np.zeros(NF)
        iv, fv = self.iv, self.fv
        substep = sim.h
        nsub = max(1, int(round(sim.dt / substep)))
        iv[I_NSUB] = nsub
        fv[F_H] = sim.dt / nsub
        fv[F_DT] = sim.dt
        iv[I_COUPLE] = 1 if sim._couple else 0
        iv[I_INTERVAL] = sim.mobility_interval
        iv[I_INTEG] = 0 if sim.integrator == "rosw" else 1
        iv[I_LAW] = 1 if law is not None else 0
        iv[I_AHEAD] = self._ahead
        iv[I_REFLAST] = sim._ref_last
        iv[I_STAGE_VEL] = int(mujoco.mjtStage.mjSTAGE_VEL)
        if int(mujoco.mjtStage.mjSTAGE_NONE) != _STAGE_NONE:
            raise RuntimeError("fast path: mjSTAGE_NONE is not 0 in this MuJoCo; run with sim.stepping = 'python'")
        iv[I_NV] = nv
        iv[I_MKUP] = 0 if hs._mk_open_below is None else 1
        fv[F_MKBELOW] = 0.0 if hs._mk_open_below is None else hs._mk_open_below
        fv[F_PRABOVE] = hs._pr_open_above
        from exo_mj.coupling import FD_FORCE

        fv[F_PROBE] = FD_FORCE
        fb = sim.reference_feedback
        self.fb_args = tuple(fb.args) if fb is not None else ()
        iv[I_FB] = 1 if fb is not None else 0
        self.fn = _variant(fb.kernel) if fb is not None else run_chunk
        self._empty_rec = None

    def __deepcopy__(self, memo):
        return None  # views of one MjData: a copied simulation builds its own

    # ---------------------------------------------------------------- state in / out
    def _pull(self):
        s, hs, iv, fv = self.sim, self.sim.hs, self.iv, self.fv
        iv[I_STEPS] = s._steps
        iv[I_CLIPS] = s.ctrl_clips
        iv[I_HAVE_PREV] = 1 if s._have_jac_prev else 0
        iv[I_HFACT] = 1 if s._h_factor else 0
        iv[I_LINEAR] = 1 if s.second_pass == "linear" else 0
        iv[I_LINSTEPS], iv[I_XREFRESH] = s.second_pass_stats
        iv[I_JREF] = hs.jacobian_refreshes
        fv[F_TIME] = s.time
        fv[F_HT] = hs.t
        fv[F_JACT] = hs._jac_time
        fv[F_ROSWH] = math.nan if hs._rosw_h is None else hs._rosw_h
        fv[F_JREFRESH] = hs.jacobian_refresh
        fv[F_STEPTOL] = hs.step_tolerance
        self._mk_open[:] = hs._mk_open
        law = s.pressure_law
        if law is not None:
            iv[I_LAWSTEPS] = law._steps
            fv[F_SUMCMD] = law._sum_cmd

    def _push(self):
        s, hs, iv, fv = self.sim, self.sim.hs, self.iv, self.fv
        s._steps = int(iv[I_STEPS])
        s.ctrl_clips = int(iv[I_CLIPS])
        s._have_jac_prev = bool(iv[I_HAVE_PREV])
        s._h_factor = bool(iv[I_HFACT])
        s.second_pass_stats[:] = iv[I_LINSTEPS], iv[I_XREFRESH]
        hs.jacobian_refreshes = int(iv[I_JREF])
        s.time = float(fv[F_TIME])
        hs.t = float(fv[F_HT])
        hs._jac_time = float(fv[F_JACT])
        hs._rosw_h = None if math.isnan(fv[F_ROSWH]) else float(fv[F_ROSWH])
        hs._mk_open = self._mk_open.copy()
        law = s.pressure_law
        if law is not None:
            law._steps = int(iv[I_LAWSTEPS])
            law._sum_cmd = float(fv[F_SUMCMD])

    def _call(self, nmax, record, rec):
        self._pull()
        try:
            code, done = self.fn(nmax, record, self.adr, self.mjv, self.efc, self.sa, self.ha, self.law, rec,
                                 self.fb_args, self.iv, self.fv)
        finally:
            self._push()
        if code == HYD_DIVERGED:
            self.sim.hs._raise_diverged(float(self.fv[F_TBAD]))
        if code == BODY_NONFINITE:
            from exo_mj.errors import SimulationDiverged

            bad = int(self.iv[I_BAD])
            raise SimulationDiverged(self.sim.time, f"body.qpos[{bad}]", float(self.sim.data.qpos[bad]),
                                     reason="non-finite body state")
        if code == LAYOUT_ERROR:
            raise RuntimeError("fast path: a constraint array's address in mjData lies outside the arena (MuJoCo "
                               "layout changed?); run with sim.stepping = 'python'")
        return code, done

    def _no_rec(self):
        if self._empty_rec is None:
            z1 = np.zeros((1, 1))
            i0 = np.zeros(0, dtype=np.int64)
            self._empty_rec = (z1, np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), z1, np.zeros((1, 1), dtype=np.int64),
                               np.zeros((1, 1)), z1, (i0, 0.0, i0, 0.0))
        return self._empty_rec

    # ---------------------------------------------------------------- runs
    def settle_steps(self):
        """Step with the held start reference until the simulation's time reaches 0 (CoupledSimulation.settle)."""
        while True:
            _, done = self._call(self.CHUNK, False, self._no_rec())
            if done < self.CHUNK:
                return

    def run(self, n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, on_chunk=None):
        """The recorded run: n_steps body steps, a sample every ``every`` steps (as simulate_body's loop), into
        the recorder ``rec``. ``bounds`` is BoundsCheck's arrays; returns normally or with code OUT_OF_BOUNDS
        (then the caller names the state). ``on_chunk()`` runs between calls (progress)."""
        iv = self.iv
        iv[I_STEP] = 0
        iv[I_NTOTAL] = n_steps
        iv[I_EVERY] = every
        iv[I_RECK] = rec.k
        blocks = (rec.glob_block, rec.cyl_block, rec.joint_block, rec.qpos, rec_idx, ref_lengths, ref_qpos, bounds)
        try:
            while True:
                code, done = self._call(self.CHUNK, True, blocks)
                rec.k = int(iv[I_RECK])
                if code == OUT_OF_BOUNDS:
                    return code
                if on_chunk is not None:
                    on_chunk()
                if done < self.CHUNK:  # the loop stopped at step n_steps
                    return OK
        finally:
            rec.k = int(iv[I_RECK])
