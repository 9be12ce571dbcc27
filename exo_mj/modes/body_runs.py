"""Body-driven modes: a gait of :data:`exo_mj.motion.GAITS` drives the MuJoCo body, whose motion loads the
cylinders (:class:`exo_mj.coupling.CoupledSimulation`)."""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from exo_mj import constants as C
from exo_mj import scenario as scn
from exo_mj.errors import InputError, SimulationDiverged
from exo_mj.modes import RunResult, hydraulic_params
from exo_mj.recorder import BoundsCheck, Recorder, body_record_index, record_body_sample


def build_body_simulation(sc, stepping="auto"):
    """The validated model, reference and :class:`~exo_mj.coupling.CoupledSimulation` of a body-driven scenario,
    before the start posture is solved: the one builder of body runs (the CLI, the benchmarks and the tests).
    ``stepping``: see CoupledSimulation. Returns (model, reference, sim)."""
    from exo_mj import body, motion, solve_cache
    from exo_mj.coupling import CoupledSimulation
    from exo_mj.hydraulics.pressure_control import make_pressure_law

    model_path = scn.resolve_path(sc.body.model)
    if not model_path.is_file():
        raise InputError(sc.source, "body.model", f"model file not found: {model_path}")
    s = sc.sim
    if s.integrator == "merson":
        raise InputError(sc.source, "sim.integrator", "body-driven runs use a fixed-step method: allowed rosw, rk4 "
                         "(merson is for the prescribed-load paper modes)")
    model = body.load_run_model(model_path, sc.body)
    body.require_exoskeleton(model, model_path)
    dt = s.body_timestep
    # the sampled reference through the solve cache (on disk, and kept by a study worker)
    ref = solve_cache.reference(model, sc.mode, sc.motion, dt, sc.duration + dt, motion.GAITS[sc.mode])
    check_reference_in_range(model, ref, sc.source)
    sim = CoupledSimulation(model, hydraulic_params(sc), ref, dt, s.hydraulic_substep, fidelity=s.fidelity,
                            coupling=s.coupling, balance_k=sc.balance.stiffness, balance_c=sc.balance.damping,
                            pressure_setpoint=sc.hydraulics.pressure_setpoint, mobility_interval=s.mobility_interval,
                            integrator=s.integrator, jacobian_refresh=s.jacobian_refresh,
                            valve_type=sc.hydraulics.valve_type, stepping=stepping, step_tolerance=s.step_tolerance,
                            second_pass=s.second_pass)
    law = make_pressure_law(sc.hydraulics, sim.hs, dt)
    if law.updates:  # the constant law never touches the setting: no call at all
        law.bind_body(ref.lengths, dt)
        sim.pressure_law = law
    sim.law_summary = law.summary
    if any(sc.balance.feedback_gains):  # balance feedback on the joint references (exo_mj.balance_feedback)
        from exo_mj import balance_feedback
        sim.reference_feedback = balance_feedback.make_feedback(model, ref, sc.balance.feedback_gains,
                                                                sc.balance.max_correction,
                                                                body.cylinder_length_range(model))
    if sc.balance.learned_path:  # the learned pelvis command on the joint references (exo_mj.learned_path)
        from exo_mj import learned_path
        learned_path.apply(sim, model, ref, learned_path.load(sc.balance.learned_path, sc, ref),
                            body.cylinder_length_range(model))
    return model, ref, sim


def check_reference_in_range(model, ref, source):
    """InputError if a reference cylinder length leaves its stroke or a joint angle its range."""
    from exo_mj import body

    rng = body.cylinder_length_range(model)
    lo = ref.lengths.min(axis=0)
    hi = ref.lengths.max(axis=0)
    for i, c in enumerate(C.CYLINDERS):
        if lo[i] < rng[i, 0] or hi[i] > rng[i, 1]:
            raise InputError(source, "motion", f"reference length of {c} spans [{lo[i]:.4f}, {hi[i]:.4f}] m, outside "
                             f"its stroke [{rng[i, 0]:.4f}, {rng[i, 1]:.4f}] m")
    jr = model.jnt_range
    for j in C.JOINTS:
        jid = model.joint(j).id
        a = ref.qpos[:, model.jnt_qposadr[jid]]
        if model.jnt_limited[jid] and (a.min() < jr[jid, 0] - 1e-9 or a.max() > jr[jid, 1] + 1e-9):
            raise InputError(source, "motion", f"reference of joint {j} spans [{a.min():.3f}, {a.max():.3f}] rad, "
                             f"outside its range [{jr[jid, 0]:.3f}, {jr[jid, 1]:.3f}] rad")


def prepare_body_simulation(sc, stepping="auto"):
    """Build the run, solve the start posture, check the sub-step's stability and settle. Returns
    (model, reference, sim, info)."""
    from exo_mj.hydraulics.equilibrium import EquilibriumError
    from exo_mj.hydraulics.stability import check_substep

    model, ref, sim = build_body_simulation(sc, stepping)
    try:
        sim.prepare()
    except EquilibriumError as exc:
        raise InputError(sc.source, "start posture", f"the hydraulics cannot hold the start posture: {exc}") from None
    if sim.pressure_law is not None:
        sim.pressure_law.start()  # holds the start's requirement; the pilot moves there while settling
    # before any stepping: refuse unstable steps
    stability = check_substep(sim.hs, sc.sim.hydraulic_substep, source=sc.source, integrator=sc.sim.integrator)
    t_compile = time.perf_counter()
    compile_body_kernels(sim, model, ref)
    compile_wall_time = time.perf_counter() - t_compile
    sim.settle(sc.sim.settle_time)
    info = {"stability": stability,
            "hydraulic_natural_frequencies_Hz": (sim.natural_frequencies() / (2 * math.pi)).tolist(),
            "total_weight_N": sim.total_weight(), "reference": ref.description,
            "mobility_method": sim.mobility_method, "model": str(scn.resolve_path(sc.body.model)),
            "hydraulic_states": sim.hs.n_active_states, "compile_wall_time_s": compile_wall_time}
    return model, ref, sim, info


def compile_body_kernels(sim, model, ref):
    """Compile (or load from numba's cache) every compiled kernel of the stepping loop by one body step and one
    recorded sample on a throwaway copy of the prepared run, so that the time loop, and its real-time factor,
    measure stepping alone, also on a cold start. The run itself is untouched."""
    scratch = copy.deepcopy(sim)
    scratch.step()
    rec = Recorder(1, with_body=True, nq=model.nq)
    root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_z", "root_x")]
    check = BoundsCheck(scratch.hs)
    d, hs = scratch.data, scratch.hs
    if scratch.uses_fast_path():  # the compiled loop: one settling step and one recorded step
        fast = scratch._fast_stepper()
        scratch.time = -scratch.dt
        fast.settle_steps()
        rec2 = Recorder(2, with_body=True, nq=model.nq)
        fast.run(1, 1, rec2, body_record_index(rec2, scratch, *root), np.ascontiguousarray(ref.lengths, dtype=float),
                 np.ascontiguousarray(ref.qpos, dtype=float), (check.p_idx, check.p_max, check.x_idx, check.x_max))
    record_body_sample(0, scratch.time, rec.glob_block, rec.cyl_block, rec.joint_block, rec.qpos,
                       body_record_index(rec, scratch, *root), hs.y, hs.S, hs.avg, hs.avg_g, d.ten_length,
                       d.ten_velocity, np.ascontiguousarray(ref.lengths, dtype=float),
                       np.ascontiguousarray(ref.qpos, dtype=float), 0, d.qpos, d.qfrc_actuator, scratch.balance,
                       (check.p_idx, check.p_max, check.x_idx, check.x_max))


def simulator(gait):
    """The simulate function of the body mode of ``gait`` (all gaits run the same way)."""
    def simulate(sc, progress=None):
        return simulate_body(sc, progress)

    simulate.__doc__ = f"Run the body-driven {gait!r} scenario ``sc``."
    return simulate


def simulate_body(sc, progress=None, stepping="auto"):
    """Run a body-driven scenario. Returns :class:`~exo_mj.modes.RunResult`; ``progress.update(t)`` (s) is called
    at every recorded sample (Python path) or every 0.1 s of simulated time (the compiled loop). ``stepping``:
    see :class:`~exo_mj.coupling.CoupledSimulation` (the default runs the compiled loop where it supports the
    run)."""
    t_setup = time.perf_counter()
    model, ref, sim, info = prepare_body_simulation(sc, stepping)
    dt, T = sc.sim.body_timestep, sc.duration
    n_steps = int(round(T / dt))
    every = max(1, int(round(1.0 / (sc.sim.record_rate * dt))))
    rec = Recorder(n_steps // every + 1, with_body=True, nq=model.nq)
    hs, d = sim.hs, sim.data
    root_z = model.jnt_qposadr[model.joint("root_z").id]
    root_x = model.jnt_qposadr[model.joint("root_x").id]
    rec_idx = body_record_index(rec, sim, root_z, root_x)
    ref_lengths = sim._ref_lengths  # what the servo loops are commanded (a reference feedback rewrites it)
    ref_qpos = np.ascontiguousarray(ref.qpos, dtype=float)
    error = None
    check = BoundsCheck(hs)
    bounds = (check.p_idx, check.p_max, check.x_idx, check.x_max)
    info["setup_wall_time_s"] = time.perf_counter() - t_setup
    fast = sim.uses_fast_path()
    info["stepping"] = "fast" if fast else "python"
    if sim.stepping_reason:
        info["stepping_reason"] = sim.stepping_reason
    t_loop = time.perf_counter()
    steps_before = sim._steps
    try:
        if fast:
            _run_fast(sim, n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, check, progress)
        else:
            _run_python(sim, n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, check, progress)
    except SimulationDiverged as exc:
        error = ("diverged", exc)
    except KeyboardInterrupt as exc:
        error = ("interrupted", exc)
    info["loop_wall_time_s"] = time.perf_counter() - t_loop
    info["second_pass"] = second_pass_summary(sim, sim._steps - steps_before)
    info["pressure_law"] = sim.law_summary()
    info["warnings"] = sim.mujoco_warnings()
    if sim.ctrl_clips:
        info["warnings"]["cylinder force beyond the 210 bar ctrlrange (steps)"] = sim.ctrl_clips
    return RunResult(rec, sim.hs, info, error)


def second_pass_summary(sim, steps):
    """How the ``steps`` body steps of the recorded run answered the new cylinder forces (sim.second_pass)."""
    linear, extra = (int(v) for v in sim.second_pass_stats)
    return {"method": sim.second_pass, "body_steps": steps, "linear": linear, "solved": steps - linear,
            "linear_share": linear / steps if steps else None, "extra_mobility_refreshes": extra}


def _run_fast(sim, n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, check, progress):
    """The time loop in the compiled loop of exo_mj.fast_loop (same samples as :func:`_run_python`)."""
    from exo_mj.fast_loop import OUT_OF_BOUNDS

    on_chunk = (lambda: progress.update(sim.time)) if progress else None
    code = sim._fast_stepper().run(n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, on_chunk)
    if code == OUT_OF_BOUNDS:
        check(sim.time)  # raises, naming the state


def _run_python(sim, n_steps, every, rec, rec_idx, ref_lengths, ref_qpos, bounds, check, progress):
    """The time loop, one Python call of CoupledSimulation.step per body step."""
    hs, d = sim.hs, sim.data
    ten_length, ten_velocity, qpos, qfrc_actuator = d.ten_length, d.ten_velocity, d.qpos, d.qfrc_actuator
    for step in range(n_steps + 1):
        if step % every == 0:
            # one compiled call writes the sample (same values as record_prescribed_sample + the body channels)
            beyond = record_body_sample(rec.k, sim.time, rec.glob_block, rec.cyl_block, rec.joint_block,
                                        rec.qpos, rec_idx, hs.y, hs.S, hs.avg, hs.avg_g, ten_length,
                                        ten_velocity, ref_lengths, ref_qpos, sim._ref_index(sim.time), qpos,
                                        qfrc_actuator, sim.balance, bounds)
            rec.k += 1
            if beyond:
                check(sim.time)  # raises, naming the state
            if progress:
                progress.update(sim.time)
        if step == n_steps:
            break
        sim.step()  # the pressure law, if any, runs inside (the control rate is the body rate)


def summarize(ch, info):
    """The body run's own summary entries: the wearer's balance assistance and the pelvis motion."""
    fb = np.hypot(ch["balance_force_x"], ch["balance_force_z"])
    rms = float(np.sqrt(np.mean(fb**2)))
    return {
        "balance_assistance": {"rms_N": rms, "peak_N": float(fb.max()),
                               "rms_fraction_of_weight": rms / info["total_weight_N"],
                               "rms_pitch_moment_Nm": float(np.sqrt(np.mean(ch["balance_moment_pitch"]**2)))},
        "pelvis": {"height_rise_m": float(ch["pelvis_height"].max() - ch["pelvis_height"][0]),
                   "reference_height_rise_m": float(ch["pelvis_height_reference"].max()
                                                    - ch["pelvis_height_reference"][0]),
                   "forward_travel_m": float(ch["pelvis_x"][-1] - ch["pelvis_x"][0])},
        "hydraulic_natural_frequencies_Hz": info.get("hydraulic_natural_frequencies_Hz"),
    }
