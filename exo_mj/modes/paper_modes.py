"""The paper's prescribed-load modes: rods are ODE states with lumped masses and prescribed loads (116 states).

* ``paper_standup`` (mode 1): constant Table-3 loads, sinusoidal rod input, both sides in phase.
* ``paper_walk`` (mode 2): sine-law loads, 2 Hz legs / 1 Hz arms, opposite sides 180 deg apart.

Each mode is a setup function (it loads the :class:`~exo_mj.hydraulics.network.HydraulicSystem` with its
reference and loads and returns a description); everything else is shared.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from exo_mj import constants as C
from exo_mj import scenario as scn
from exo_mj.errors import InputError, SimulationDiverged
from exo_mj.hydraulics import model as M
from exo_mj.modes import Mode, RunResult, hydraulic_params
from exo_mj.recorder import BoundsCheck, Recorder, record_prescribed_sample

CYL = C.CYLINDERS


def paper_lumped_masses(sc):
    """Moving mass per cylinder (kg): the scenario's list, or the body's tendon-space inertia at 'squat'."""
    given = sc.motion.lumped_mass
    if given:
        if len(given) != len(CYL):
            raise InputError(sc.source, "motion.lumped_mass", f"needs {len(CYL)} values (one per cylinder), "
                             f"got {len(given)}")
        return np.array(given), "scenario motion.lumped_mass"
    from exo_mj import body, solve_cache

    path = scn.resolve_path(sc.body.model)

    def masses():
        model = body.load_model(path)
        return body.tendon_space_masses(model, body.keyframe_qpos(model, "squat"))

    # a study worker computes them once per model (they depend on nothing else)
    if solve_cache.is_warm():
        masses_kg = solve_cache.memo("lumped_masses", solve_cache.mjcf_key(path), masses)
    else:
        masses_kg = masses()
    return masses_kg, "1/diag(J M^-1 J^T) of the body model at 'squat' (exo_mj.body.tendon_space_masses)"


def setup_standup(sc, hs, strokes, types):
    """Paper mode 1: z_ref = z0 + travel (1 - cos w t) / 2, both sides in phase, constant Table-3 loads (N)."""
    from exo_mj.hydraulics.equilibrium import solve_equilibrium

    m = sc.motion
    travel = m.standup_travel * strokes
    z0 = 0.5 * (strokes - travel)
    w = 2 * math.pi / m.period
    loads = np.array([C.TABLE3_FORCE[t] for t in types])
    i_d = solve_equilibrium(hs, z0, loads)
    hs.set_closed_loop(bias_current=i_d)
    hs.set_reference(z0 + 0.5 * travel, amp=0.5 * travel, omega=w, phase=-math.pi / 2, t0=0.0)
    hs.set_load(loads)
    return f"paper mode 1: constant Table-3 loads, sinusoidal input, period {m.period} s"


def setup_walk(sc, hs, strokes, types):
    """Paper mode 2: input z = zmid - a cos(w t + ph), load P = A sin(w t + ph) (N), opposite sides 180 deg apart."""
    from exo_mj.hydraulics.equilibrium import solve_equilibrium

    m = sc.motion
    if len(m.leg_load_amplitude) != 3 or len(m.arm_load_amplitude) != 2:
        raise InputError(sc.source, "motion.leg_load_amplitude", "needs 3 (hip, knee, shin) and 2 "
                         "(shoulder, elbow) values")
    amp_leg = dict(zip(("hip", "knee", "ankle"), m.leg_load_amplitude))
    amp_arm = dict(zip(("shoulder", "elbow"), m.arm_load_amplitude))
    amps = np.array([{**amp_leg, **amp_arm}[t] for t in types])
    freq = np.array([m.leg_frequency if t in amp_leg else m.arm_frequency for t in types])
    phase = np.array([0.0 if c.startswith("left") else math.pi for c in CYL])  # opposite sides 180 deg apart
    zmid = 0.5 * strokes
    zamp = m.walk_amplitude * strokes
    # the input starts at rest; the load is in phase with the rod velocity, so it resists the motion as the
    # stance/swing loads of walking do (the paper gives no phase)
    z0 = zmid - zamp * np.cos(phase)
    i_d = solve_equilibrium(hs, z0, np.zeros(len(CYL)))
    hs.set_closed_loop(bias_current=i_d)
    hs.set_reference(zmid, amp=zamp, omega=2 * math.pi * freq, phase=phase - math.pi / 2, t0=0.0)
    hs.set_load(0.0, amp=amps, omega=2 * math.pi * freq, phase=phase)
    return ("paper mode 2: sine-law loads (2 Hz legs, 1 Hz arms) in phase with the rod velocity, inputs and loads "
            "of opposite sides 180 deg apart")


def build_prescribed(sc, setup):
    """The hydraulic system of a prescribed-load run, at its equilibrium start. Returns (hs, info)."""
    from exo_mj.hydraulics.network import HydraulicSystem
    from exo_mj.hydraulics.pressure_control import make_pressure_law
    from exo_mj.hydraulics.stability import check_substep

    s = sc.sim
    types = [C.CYLINDER_TYPE[c] for c in CYL]
    hs = HydraulicSystem(hydraulic_params(sc), drive_types=types, drive_names=CYL, fidelity=s.fidelity,
                         valve_type=sc.hydraulics.valve_type)
    hs.set_pressure_setpoint(sc.hydraulics.pressure_setpoint)
    masses, mass_source = paper_lumped_masses(sc)
    hs.set_prescribed_masses(masses + np.array([c.rod_mass for c in hs.cylinders]))
    strokes = np.array([c.stroke for c in hs.cylinders])
    desc = setup(sc, hs, strokes, types)
    law = make_pressure_law(sc.hydraulics, hs, 1.0 / s.record_rate)
    if law.updates:
        _start_at_the_laws_setting(sc, hs, law, setup, strokes, types)
    hs.jacobian_refresh = s.jacobian_refresh
    hs.step_tolerance = s.step_tolerance
    info = {"stability": check_substep(hs, s.hydraulic_substep, source=sc.source, integrator=s.integrator),
            "law": law,
            "lumped_mass_kg": masses.tolist(), "lumped_mass_source": mass_source, "reference": desc,
            "model": None, "total_weight_N": None, "warnings": {}, "hydraulic_states": hs.n_active_states}
    t_compile = time.perf_counter()
    compile_prescribed_kernels(hs, s, law)
    info["compile_wall_time_s"] = time.perf_counter() - t_compile
    hs.reset_ledger()
    return hs, info


def _start_at_the_laws_setting(sc, hs, law, setup, strokes, types, rounds=4):
    """Start a pressure law's run in equilibrium at the law's own setting: solve the start at the setting, ask the
    law what it commands there, and repeat until the two agree within 0.1 bar."""
    for _ in range(rounds):
        hs.avg[:] = hs.evaluate()[1]  # the outputs a force signal reads before the first step
        p = law.start()
        if abs(p - hs.S[M.S_PSET]) < 1e4:
            break
        if hasattr(law, "set_start"):
            law.set_start(p)
        hs.y[M.PS] = p  # the supply starts the solve at the new setting
        setup(sc, hs, strokes, types)
    hs.avg[:] = hs.evaluate()[1]
    law.start()


def compile_prescribed_kernels(hs, s, law=None):
    """Compile (or load from numba's cache) the kernels of the time loop by one step of a throwaway copy, so that
    the loop's real-time factor measures stepping alone, also on a cold start."""
    if law is not None and law.updates:
        copy.deepcopy(law).update(hs.t)
    scratch = copy.deepcopy(hs)
    dt = 1.0 / s.record_rate
    if s.integrator == "merson":
        scratch.step_merson(dt, rtol=s.merson_rtol)
    else:
        scratch.step(dt, s.hydraulic_substep, s.integrator)
    scratch.evaluate()
    BoundsCheck(scratch)(scratch.t)


def simulate_prescribed(sc, setup, progress=None):
    """Run a prescribed-load scenario with the mode's ``setup``. Returns :class:`~exo_mj.modes.RunResult`."""
    t_setup = time.perf_counter()
    hs, info = build_prescribed(sc, setup)
    s = sc.sim
    dt = 1.0 / s.record_rate
    n = int(round(sc.duration / dt))
    rec = Recorder(n + 1, with_body=False)
    error = None
    check = BoundsCheck(hs)
    law = info.pop("law")
    info["setup_wall_time_s"] = time.perf_counter() - t_setup
    t_loop = time.perf_counter()
    integrate = (lambda: hs.step_merson(dt, rtol=s.merson_rtol)) if s.integrator == "merson" else \
        (lambda: hs.step(dt, s.hydraulic_substep, s.integrator))
    try:
        idx_z = np.array([hs.drive_index(i, M.Z) for i in range(hs.n)])
        idx_v = np.array([hs.drive_index(i, M.V) for i in range(hs.n)])
        l_min = np.array([c.retracted_length for c in hs.cylinders])
        _, avg, avg_g = hs.evaluate()  # outputs at t = 0; afterwards the averages over each record interval
        for k in range(n + 1):
            if k:
                avg, avg_g = hs.avg, hs.avg_g
            record_prescribed_sample(rec, k, hs.t, hs, avg, avg_g, hs.y[idx_z] + l_min,
                                     hs.reference_at(hs.t) + l_min, hs.y[idx_v])
            rec.k += 1
            check(hs.t)
            if progress:
                progress.update(hs.t)
            if k == n:
                break
            if law.updates:  # the control rate is the record rate
                law.update(hs.t)
            integrate()
    except SimulationDiverged as exc:
        error = ("diverged", exc)
    except KeyboardInterrupt as exc:
        error = ("interrupted", exc)
    info["loop_wall_time_s"] = time.perf_counter() - t_loop
    info["pressure_law"] = law.summary()
    return RunResult(rec, hs, info, error)


def summarize(ch, info):
    """The prescribed run's own summary entries: no body; the lumped masses and where they came from."""
    return {"balance_assistance": {"rms_N": None, "peak_N": None, "note": "no body in prescribed-load mode"},
            "lumped_mass_kg": info.get("lumped_mass_kg"), "lumped_mass_source": info.get("lumped_mass_source")}


def _mode(name, setup, description):
    return Mode(name, lambda sc, progress=None: simulate_prescribed(sc, setup, progress), summarize, False,
                description)


MODES = {
    "paper_standup": _mode("paper_standup", setup_standup, "the paper's mode 1: constant Table-3 loads, "
                           "sinusoidal input, rods as ODE states"),
    "paper_walk": _mode("paper_walk", setup_walk, "the paper's mode 2: sine-law loads, 2 Hz legs / 1 Hz arms"),
}
