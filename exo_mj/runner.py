"""``exo-mj run``: scenario -> simulation -> results bundle (summary.json, timeseries.npz, scenario.toml, plots,
video). The bundle is written into a temporary directory and renamed on success; a failed or interrupted run
leaves a directory marked incomplete (file ``INCOMPLETE``, summary status ``diverged`` / ``interrupted``) holding
everything computed so far.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
from numba import njit

from exo_mj import constants as C
from exo_mj import scenario as scn
from exo_mj.errors import InputError, SimulationDiverged
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import EquilibriumError
from exo_mj.hydraulics.params import load_params, params_from_dict
from exo_mj.progress import Progress
from exo_mj.runio import save_timeseries, write_json

CYL = C.CYLINDERS
PER_CYL = {"length": "m", "reference_length": "m", "velocity": "m/s", "force": "N", "p_a": "Pa", "p_b": "Pa",
           "spool": "m", "current": "A", "useful_power": "W"}
GLOBAL = {"time": "s", "supply_pressure": "Pa", "pump_flow": "m^3/s", "pressure_setpoint": "Pa", "pump_power": "W",
          "useful_power": "W", "swashplate_angle": "rad"}
BODY = {"balance_force_x": "N", "balance_force_z": "N", "balance_moment_pitch": "N m", "pelvis_height": "m",
        "pelvis_x": "m", "pelvis_height_reference": "m"}


class Recorder:
    """Preallocated time series. Global quantities are (n,) arrays, per-cylinder quantities (n, 10) blocks,
    per-joint quantities (n, 10); :meth:`channels` expands them into the bundle's flat ``<cyl>.<quantity>`` channels.

    The arrays of each kind are views into one block (``glob_block`` (n_glob, n), ``cyl_block`` (9, n, 10),
    ``joint_block`` (2, n, 10)), so that the compiled body-run writer (:func:`_record_body_sample`) takes three
    arrays instead of 25; rows follow the order of ``glob`` / ``cyl`` / ``joint``."""

    def __init__(self, n, with_body, nq=0):
        self.n = n
        self.k = 0
        names = list(GLOBAL) + (list(BODY) if with_body else [])
        self.glob_block = np.zeros((len(names), n))
        self.glob = {name: self.glob_block[i] for i, name in enumerate(names)}
        self.cyl_block = np.zeros((len(PER_CYL), n, len(CYL)))
        self.cyl = {q: self.cyl_block[i] for i, q in enumerate(PER_CYL)}
        self.units = dict(GLOBAL)
        for c in CYL:
            for q, u in PER_CYL.items():
                self.units[f"{c}.{q}"] = u
        self.joint = {}
        self.joint_block = None
        if with_body:
            self.units.update(BODY)
            self.joint_block = np.zeros((2, n, len(C.JOINTS)))
            self.joint = {"angle": self.joint_block[0], "torque": self.joint_block[1]}
            for j in C.JOINTS:
                self.units[f"joint.{j}.angle"] = "rad"
                self.units[f"joint.{j}.torque"] = "N m"
        self.qpos = np.zeros((n, nq)) if with_body else None

    @property
    def data(self):
        return self.glob

    def channels(self):
        """Recorded part of every channel, flat names."""
        k = self.k
        out = {name: v[:k] for name, v in self.glob.items()}
        for q, block in self.cyl.items():
            for i, c in enumerate(CYL):
                out[f"{c}.{q}"] = block[:k, i]
        for q, block in self.joint.items():
            for j, name in enumerate(C.JOINTS):
                out[f"joint.{name}.{q}"] = block[:k, j]
        if self.qpos is not None:
            out["qpos"] = self.qpos[:k]
        return out


_IDX = {name: np.array([M.NPUMP + M.NDRV * i + k for i in range(len(CYL))])
        for name, k in (("p_a", M.PA), ("p_b", M.PB), ("spool", M.XS), ("current", M.I_))}


def _record_hydraulics(rec, k, t, hs, avg, avg_g, lengths, ref_lengths, velocities):
    g = rec.glob
    g["time"][k] = t
    g["supply_pressure"][k] = hs.y[M.PS]
    g["pump_flow"][k] = avg_g[M.OG_QPUMP]
    g["pressure_setpoint"][k] = hs.S[M.S_PSET]
    g["pump_power"][k] = avg_g[M.OG_PPUMP]
    g["swashplate_angle"][k] = avg_g[M.OG_GAMMA]
    g["useful_power"][k] = avg[:, M.O_PUSE].sum()
    c = rec.cyl
    c["length"][k] = lengths
    c["reference_length"][k] = ref_lengths
    c["velocity"][k] = velocities
    c["force"][k] = avg[:, M.O_FNET]
    c["useful_power"][k] = avg[:, M.O_PUSE]
    for q, idx in _IDX.items():
        c[q][k] = hs.y[idx]


# rows of the index array of _record_body_sample
(_R_GLOB, _R_CYL, _R_SRC, _R_PA, _R_PB, _R_XS, _R_I, _R_TEN, _R_JQ, _R_JD, _NR) = range(11)
_GLOB_ORDER = ("time", "supply_pressure", "pump_flow", "pressure_setpoint", "pump_power", "useful_power",
               "swashplate_angle", "balance_force_x", "balance_force_z", "balance_moment_pitch", "pelvis_height",
               "pelvis_x", "pelvis_height_reference")
_CYL_ORDER = ("length", "reference_length", "velocity", "force", "p_a", "p_b", "spool", "current", "useful_power")


def _body_record_index(rec, sim, root_z, root_x):
    """The int64 index array (_NR, width) of :func:`_record_body_sample`: recorder rows, source columns and
    addresses, each row left-aligned."""
    gi = [list(rec.glob).index(name) for name in _GLOB_ORDER]
    ci = [list(rec.cyl).index(q) for q in _CYL_ORDER]
    src = [M.PS, M.S_PSET, M.OG_QPUMP, M.OG_PPUMP, M.OG_GAMMA, M.O_FNET, M.O_PUSE, root_z, root_x]
    rows = [gi, ci, src, *(_IDX[q] for q in ("p_a", "p_b", "spool", "current")), sim.ten, sim.joint_qadr,
            sim.joint_dofs]
    out = np.full((_NR, max(len(r) for r in rows)), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


@njit(cache=True)
def _record_body_sample(k, t, glob, cyl, joint, qpos_rec, idx, y, S, avg, avg_g, ten_length,
                        ten_velocity, ref_lengths, ref_qpos, kr, qpos, qfrc_actuator, balance, bounds):
    """Write sample k of a body run (what _record_hydraulics and the body channels record, same values) and
    return whether the state is beyond the physical bounds of ``bounds`` (:class:`BoundsCheck`'s arrays, so the
    common case costs no second call; BoundsCheck then names the culprit).

    Args:
        k: sample index. t: time (s).
        glob, cyl, joint: the recorder blocks (n_glob, n), (9, n, 10), (2, n, 10); qpos_rec (n, nq).
        idx: :func:`_body_record_index`. y, S, avg, avg_g: hydraulic state, globals and step-averaged outputs.
        ten_length, ten_velocity, qpos, qfrc_actuator: MjData arrays. ref_lengths (nt, 10), ref_qpos (nt, nq):
        the reference, sample kr. balance: (3,) balance force (N, N, N m).
    """
    g = idx[_R_GLOB]
    src = idx[_R_SRC]
    glob[g[0], k] = t
    glob[g[1], k] = y[src[0]]
    glob[g[2], k] = avg_g[src[2]]
    glob[g[3], k] = S[src[1]]
    glob[g[4], k] = avg_g[src[3]]
    useful_power = 0.0  # W, all cylinders
    for i in range(avg.shape[0]):
        useful_power += avg[i, src[6]]
    glob[g[5], k] = useful_power
    glob[g[6], k] = avg_g[src[4]]
    glob[g[7], k] = balance[0]
    glob[g[8], k] = balance[1]
    glob[g[9], k] = balance[2]
    glob[g[10], k] = qpos[src[7]]
    glob[g[11], k] = qpos[src[8]]
    glob[g[12], k] = ref_qpos[kr, src[7]]
    c = idx[_R_CYL]
    for i in range(cyl.shape[2]):
        r = idx[_R_TEN, i]
        cyl[c[0], k, i] = ten_length[r]
        cyl[c[1], k, i] = ref_lengths[kr, i]
        cyl[c[2], k, i] = ten_velocity[r]
        cyl[c[3], k, i] = avg[i, src[5]]
        cyl[c[4], k, i] = y[idx[_R_PA, i]]
        cyl[c[5], k, i] = y[idx[_R_PB, i]]
        cyl[c[6], k, i] = y[idx[_R_XS, i]]
        cyl[c[7], k, i] = y[idx[_R_I, i]]
        cyl[c[8], k, i] = avg[i, src[6]]
    for j in range(joint.shape[2]):
        joint[0, k, j] = qpos[idx[_R_JQ, j]]
        joint[1, k, j] = qfrc_actuator[idx[_R_JD, j]]
    for j in range(qpos.size):
        qpos_rec[k, j] = qpos[j]
    p_idx, p_max, x_idx, x_max = bounds
    return _bounds_violated(y, p_idx, p_max, x_idx, x_max)


@njit(cache=True)
def _bounds_violated(y, p_idx, p_max, x_idx, x_max):
    """True if a pressure y[p_idx] exceeds p_max or a spool |y[x_idx]| exceeds x_max (NaN compares False)."""
    for i in p_idx:
        if y[i] > p_max:
            return True
    for i in x_idx:
        if abs(y[i]) > x_max:
            return True
    return False


class BoundsCheck:
    """Divergence beyond physical bounds: a pressure above 1.5x the relief setting, a spool beyond its stops."""

    def __init__(self, hs):
        self.hs = hs
        self.p_max = 1.5 * hs.params.pump.relief_pressure
        self.p_idx = hs.pressure_state_indices()
        self.x_idx = np.array([hs.drive_index(i, M.XS) for i in range(hs.n)])
        self.x_max = 1.2 * hs.params.valve.spool_stop
        self.names = hs.state_names()

    def __call__(self, t):
        y = self.hs.y
        if not _bounds_violated(y, self.p_idx, self.p_max, self.x_idx, self.x_max):
            return  # the common case, compiled; the numpy tests below name the culprit
        if (y[self.p_idx] > self.p_max).any():
            k = int(self.p_idx[np.argmax(y[self.p_idx] > self.p_max)])
            raise SimulationDiverged(t, self.names[k], y[k], drive=self._drive(k),
                                     reason=f"pressure above 1.5 x relief setting ({self.p_max / 1e5:.0f} bar)")
        if (np.abs(y[self.x_idx]) > self.x_max).any():
            k = int(self.x_idx[np.argmax(np.abs(y[self.x_idx]) > self.x_max)])
            raise SimulationDiverged(t, self.names[k], y[k], drive=self._drive(k),
                                     reason=f"spool beyond its stops (+-{self.hs.params.valve.spool_stop * 1e3:.2f} mm)")

    def _drive(self, k):
        name = self.names[k]
        return None if name.startswith("pump.") else name.split(".")[0]


def setpoint_schedule(sc):
    """p_set(t) (Pa) of the remote regulator, or None for a constant setpoint."""
    hy = sc["hydraulics"]
    if not hy["setpoint_times"]:
        return None
    times, values = np.array(hy["setpoint_times"]), np.array(hy["setpoint_values"])
    return lambda t: float(np.interp(t, times, values))


def _params(sc):
    path = scn.resolve_path(sc["hydraulics"]["params"])
    params = load_params(path if path.is_file() else None)
    over = {"amplifier": {"drive": sc["hydraulics"]["amplifier"], "loop_gain": sc["hydraulics"]["loop_gain"]},
            "pump": {"pressure_setpoint": sc["hydraulics"]["pressure_setpoint"]}}
    return params_from_dict(over, "scenario [hydraulics]", params)


# =============================================================================================================
# body-driven runs
# =============================================================================================================
def build_body_simulation(sc):
    """The validated model, reference and :class:`~exo_mj.coupling.CoupledSimulation` of a body-driven scenario,
    before the start posture is solved. Returns (model, reference, sim)."""
    from exo_mj import body, motion
    from exo_mj.coupling import CoupledSimulation

    model_path = scn.resolve_path(sc["body"]["model"])
    if not model_path.is_file():
        raise InputError(sc["_source"], "body.model", f"model file not found: {model_path}")
    s = sc["sim"]
    if s["integrator"] == "merson":
        raise InputError(sc["_source"], "sim.integrator", "body-driven runs use a fixed-step method: allowed rosw, rk4 "
                         "(merson is for the prescribed-load paper modes)")
    payload = sc["body"]["payload"]
    model = body.load_model(model_path, payload_kg=None if payload < 0 else payload,
                            heel_support_m=sc["body"]["heel_support"], fuse_static=True)
    dt, T = s["body_timestep"], sc[""]["duration"]
    m = sc["motion"]
    if sc[""]["mode"] == "standup":
        ref = motion.standup(model, dt, T + dt, period=m["period"], arm_raise=m["arm_raise"],
                             elbow_flex=m["elbow_flex"], balance=m["balance_ankle"])
    else:
        ref = motion.walk(model, dt, T + dt, stride_time=m["stride_time"], arm_swing=m["arm_swing"])
    _check_reference_in_range(model, ref, sc["_source"])
    sim = CoupledSimulation(model, _params(sc), ref, dt, s["hydraulic_substep"], fidelity=s["fidelity"],
                            coupling=s["coupling"], balance_k=sc["balance"]["stiffness"],
                            balance_c=sc["balance"]["damping"], pressure_setpoint=sc["hydraulics"]["pressure_setpoint"],
                            mobility_interval=s["mobility_interval"], integrator=s["integrator"],
                            jacobian_refresh=s["jacobian_refresh"])
    return model, ref, sim


def simulate_body(sc, progress=None):
    """Run a body-driven scenario. Returns (recorder, sim, info, error-or-None)."""
    from exo_mj.hydraulics.stability import check_substep

    t_setup = time.perf_counter()
    model, ref, sim = build_body_simulation(sc)
    model_path = scn.resolve_path(sc["body"]["model"])
    s = sc["sim"]
    dt, h, T = s["body_timestep"], s["hydraulic_substep"], sc[""]["duration"]
    try:
        sim.prepare()
    except EquilibriumError as exc:
        raise InputError(sc["_source"], "start posture", f"the hydraulics cannot hold the start posture: {exc}") from None
    # before any stepping: refuse unstable steps
    stability = check_substep(sim.hs, h, source=sc["_source"], integrator=s["integrator"])
    sim.settle(s["settle_time"])
    info = {"stability": stability,
            "hydraulic_natural_frequencies_Hz": (sim.natural_frequencies() / (2 * math.pi)).tolist(),
            "total_weight_N": sim.total_weight(), "reference": ref.description,
            "mobility_method": sim.mobility_method}
    n_steps = int(round(T / dt))
    every = max(1, int(round(1.0 / (s["record_rate"] * dt))))
    rec = Recorder(n_steps // every + 1, with_body=True, nq=model.nq)
    hs, d = sim.hs, sim.data
    root_z = model.jnt_qposadr[model.joint("root_z").id]
    root_x = model.jnt_qposadr[model.joint("root_x").id]
    rec_idx = _body_record_index(rec, sim, root_z, root_x)
    ref_lengths = np.ascontiguousarray(ref.lengths, dtype=float)
    ref_qpos = np.ascontiguousarray(ref.qpos, dtype=float)
    ten_length, ten_velocity, qpos, qfrc_actuator = d.ten_length, d.ten_velocity, d.qpos, d.qfrc_actuator
    error = None
    check = BoundsCheck(hs)
    bounds = (check.p_idx, check.p_max, check.x_idx, check.x_max)
    schedule = setpoint_schedule(sc)
    info["setup_wall_time_s"] = time.perf_counter() - t_setup
    t_loop = time.perf_counter()
    try:
        for step in range(n_steps + 1):
            if step % every == 0:
                # one compiled call writes the sample (same values as _record_hydraulics + the body channels)
                avg = hs.avg
                beyond = _record_body_sample(rec.k, sim.time, rec.glob_block, rec.cyl_block, rec.joint_block,
                                             rec.qpos, rec_idx, hs.y, hs.S, avg, hs.avg_g, ten_length, ten_velocity,
                                             ref_lengths, ref_qpos, sim._ref_index(sim.time), qpos, qfrc_actuator,
                                             sim.balance, bounds)
                rec.k += 1
                if beyond:
                    check(sim.time)  # raises, naming the state
                if progress:
                    progress.update(sim.time)
            if step == n_steps:
                break
            if schedule is not None:
                hs.set_pressure_setpoint(schedule(sim.time))
            sim.step()
    except SimulationDiverged as exc:
        error = ("diverged", exc)
    except KeyboardInterrupt as exc:
        error = ("interrupted", exc)
    info["loop_wall_time_s"] = time.perf_counter() - t_loop
    info["warnings"] = sim.mujoco_warnings()
    if sim.ctrl_clips:
        info["warnings"]["cylinder force beyond the 210 bar ctrlrange (steps)"] = sim.ctrl_clips
    info["model"] = str(model_path)
    info["hydraulic_states"] = sim.hs.n_active_states
    return rec, sim.hs, info, error


def _check_reference_in_range(model, ref, source):
    from exo_mj import body

    rng = body.cylinder_length_range(model)
    lo = ref.lengths.min(axis=0)
    hi = ref.lengths.max(axis=0)
    for i, c in enumerate(CYL):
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


# =============================================================================================================
# prescribed-load runs (the paper's modes)
# =============================================================================================================
PAPER_TABLE3 = {"hip": 4038.0, "knee": 2960.0, "ankle": 2960.0, "shoulder": 4230.0, "elbow": 2342.0}


def paper_lumped_masses(sc):
    """Moving mass per cylinder (kg): the scenario's list, or the body's tendon-space inertia at 'squat'."""
    given = sc["motion"]["lumped_mass"]
    if given:
        if len(given) != 10:
            raise InputError(sc["_source"], "motion.lumped_mass", f"needs 10 values (one per cylinder), got {len(given)}")
        return np.array(given), "scenario motion.lumped_mass"
    from exo_mj import body

    model = body.load_model(scn.resolve_path(sc["body"]["model"]))
    return body.tendon_space_masses(model, body.keyframe_qpos(model, "squat")), \
        "1/diag(J M^-1 J^T) of the body model at 'squat' (exo_mj.body.tendon_space_masses)"


def simulate_prescribed(sc, progress=None):
    """The paper's modes: rods are ODE states with lumped masses and prescribed loads (116 states)."""
    from exo_mj.hydraulics.equilibrium import solve_equilibrium
    from exo_mj.hydraulics.network import HydraulicSystem
    from exo_mj.hydraulics.stability import check_substep

    t_setup = time.perf_counter()
    params = _params(sc)
    s = sc["sim"]
    hs = HydraulicSystem(params, drive_types=[C.CYLINDER_TYPE[c] for c in CYL], drive_names=CYL,
                         fidelity=s["fidelity"])
    hs.set_pressure_setpoint(sc["hydraulics"]["pressure_setpoint"])
    masses, mass_source = paper_lumped_masses(sc)
    hs.set_prescribed_masses(masses + np.array([c.rod_mass for c in hs.cylinders]))
    strokes = np.array([c.stroke for c in hs.cylinders])
    types = [C.CYLINDER_TYPE[c] for c in CYL]
    m = sc["motion"]
    if sc[""]["mode"] == "paper_standup":
        travel = m["standup_travel"] * strokes
        z0 = 0.5 * (strokes - travel)
        w = 2 * math.pi / m["period"]
        loads = np.array([PAPER_TABLE3[t] for t in types])
        i_d = solve_equilibrium(hs, z0, loads)
        hs.set_closed_loop(bias_current=i_d)
        # z_ref = z0 + travel (1 - cos w t) / 2, both sides in phase (paper mode 1)
        hs.set_reference(z0 + 0.5 * travel, amp=0.5 * travel, omega=w, phase=-math.pi / 2, t0=0.0)
        hs.set_load(loads)
        desc = f"paper mode 1: constant Table-3 loads, sinusoidal input, period {m['period']} s"
    else:
        amp_leg = dict(zip(("hip", "knee", "ankle"), m["leg_load_amplitude"]))
        amp_arm = dict(zip(("shoulder", "elbow"), m["arm_load_amplitude"]))
        if len(m["leg_load_amplitude"]) != 3 or len(m["arm_load_amplitude"]) != 2:
            raise InputError(sc["_source"], "motion.leg_load_amplitude", "needs 3 (hip, knee, shin) and 2 "
                             "(shoulder, elbow) values")
        amps = np.array([{**amp_leg, **amp_arm}[t] for t in types])
        freq = np.array([m["leg_frequency"] if t in amp_leg else m["arm_frequency"] for t in types])
        phase = np.array([0.0 if c.startswith("left") else math.pi for c in CYL])  # opposite sides 180 deg apart
        zmid = 0.5 * strokes
        zamp = m["walk_amplitude"] * strokes
        # input z = zmid - a cos(w t + ph): starts at rest; load P = A sin(w t + ph), in phase with the rod velocity,
        # so it resists the motion as the stance/swing loads of walking do (the paper gives no phase)
        z0 = zmid - zamp * np.cos(phase)
        i_d = solve_equilibrium(hs, z0, np.zeros(10))
        hs.set_closed_loop(bias_current=i_d)
        hs.set_reference(zmid, amp=zamp, omega=2 * math.pi * freq, phase=phase - math.pi / 2, t0=0.0)
        hs.set_load(0.0, amp=amps, omega=2 * math.pi * freq, phase=phase)
        desc = ("paper mode 2: sine-law loads (2 Hz legs, 1 Hz arms) in phase with the rod velocity, inputs and loads "
                "of opposite sides 180 deg apart")
    hs.jacobian_refresh = s["jacobian_refresh"]
    info = {"stability": check_substep(hs, s["hydraulic_substep"], source=sc["_source"], integrator=s["integrator"]),
            "lumped_mass_kg": masses.tolist(), "lumped_mass_source": mass_source, "reference": desc,
            "model": None, "total_weight_N": None, "warnings": {}, "hydraulic_states": hs.n_active_states}
    hs.reset_ledger()
    T = sc[""]["duration"]
    dt = 1.0 / s["record_rate"]
    n = int(round(T / dt))
    rec = Recorder(n + 1, with_body=False)
    error = None
    check = BoundsCheck(hs)
    schedule = setpoint_schedule(sc)
    info["setup_wall_time_s"] = time.perf_counter() - t_setup
    t_loop = time.perf_counter()
    integrate = (lambda: hs.step_merson(dt, rtol=s["merson_rtol"])) if s["integrator"] == "merson" else \
        (lambda: hs.step(dt, s["hydraulic_substep"], s["integrator"]))
    try:
        idx_z = np.array([hs.drive_index(i, M.Z) for i in range(hs.n)])
        idx_v = np.array([hs.drive_index(i, M.V) for i in range(hs.n)])
        l_min = np.array([c.retracted_length for c in hs.cylinders])
        _, avg, avg_g = hs.evaluate()  # outputs at t = 0; afterwards the averages over each record interval
        for k in range(n + 1):
            if k:
                avg, avg_g = hs.avg, hs.avg_g
            _record_hydraulics(rec, k, hs.t, hs, avg, avg_g, hs.y[idx_z] + l_min, hs.reference_at(hs.t) + l_min,
                               hs.y[idx_v])
            rec.k += 1
            check(hs.t)
            if progress:
                progress.update(hs.t)
            if k == n:
                break
            if schedule is not None:
                hs.set_pressure_setpoint(schedule(hs.t))
            integrate()
    except SimulationDiverged as exc:
        error = ("diverged", exc)
    except KeyboardInterrupt as exc:
        error = ("interrupted", exc)
    info["loop_wall_time_s"] = time.perf_counter() - t_loop
    return rec, hs, info, error


# =============================================================================================================
# summary
# =============================================================================================================
def summarize(sc, rec, hs, info, wall, status, error=None):
    ch = rec.channels()
    t = ch["time"]
    skip = t >= sc["sim"]["metrics_skip"]
    books = hs.ledger()
    per = hs.per_drive_ledger()
    cyl = {}
    abs_work = 0.0
    for i, c in enumerate(CYL):
        e = (ch[f"{c}.length"] - ch[f"{c}.reference_length"])[skip]
        f = ch[f"{c}.force"]
        p = np.maximum(ch[f"{c}.p_a"], ch[f"{c}.p_b"])
        pw = ch[f"{c}.useful_power"]
        aw = float(np.trapezoid(np.abs(pw), t)) if len(t) > 1 else 0.0
        abs_work += aw
        cyl[c] = {"rms_tracking_error_m": float(np.sqrt(np.mean(e**2))) if e.size else None,
                  "max_tracking_error_m": float(np.abs(e).max()) if e.size else None,
                  "peak_force_N": float(np.abs(f).max()) if f.size else None,
                  "mean_force_N": float(f.mean()) if f.size else None,
                  "rms_force_N": float(np.sqrt(np.mean(f**2))) if f.size else None,
                  "peak_pressure_Pa": float(p.max()) if p.size else None,
                  "min_pressure_Pa": float(np.minimum(ch[f"{c}.p_a"], ch[f"{c}.p_b"]).min()) if p.size else None,
                  "useful_work_J": float(per[c]["useful_work"]),
                  "positive_work_J": float(per[c]["useful_work_positive"]),
                  "absolute_work_J": aw,
                  "throttling_loss_J": float(per[c]["throttling"])}
    T = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    e_pump = books["pump_energy"]
    summary = {
        "scenario": sc[""]["name"], "mode": sc[""]["mode"], "status": status,
        "model": info.get("model"),
        "sim_time_s": T, "wall_time_s": wall,
        "realtime_factor": T / info["loop_wall_time_s"] if info.get("loop_wall_time_s") else None,
        "realtime_factor_note": "simulated time / wall time of the time-stepping loop (setup, the start-up "
                                "stability check, the equilibrium solve and the settling phase excluded)",
        "setup_wall_time_s": info.get("setup_wall_time_s"),
        "body_timestep_s": sc["sim"]["body_timestep"] if info.get("model") else None,
        "hydraulic_substep_s": sc["sim"]["hydraulic_substep"], "hydraulic_integrator": sc["sim"]["integrator"],
        "jacobian_refresh_s": sc["sim"]["jacobian_refresh"] if sc["sim"]["integrator"] == "rosw" else None,
        "mobility_method": info.get("mobility_method"),
        "hydraulic_states": info["hydraulic_states"], "fidelity": sc["sim"]["fidelity"],
        "coupling": sc["sim"]["coupling"] if info.get("model") else "prescribed loads (rods as ODE states)",
        "cylinders": cyl,
        "pump": {"energy_J": e_pump, "mean_power_W": e_pump / T if T else None,
                 "min_supply_pressure_Pa": float(ch["supply_pressure"].min()),
                 "max_supply_pressure_Pa": float(ch["supply_pressure"].max())},
        "useful": {"energy_J": books["useful_work"], "mean_power_W": books["useful_work"] / T if T else None,
                   "positive_work_J": books["useful_work_positive"],
                   "positive_mean_power_W": books["useful_work_positive"] / T if T else None},
        "efficiency": {"positive_work": books["useful_work_positive"] / e_pump if e_pump > 0 else None,
                       "absolute_work": abs_work / e_pump if e_pump > 0 else None},
        "energy_ledger_J": {k: float(v) for k, v in books.items()},
        "energy_balance_residual": books["relative_residual"],
        "clamp_events": int(hs.clamps.sum()),
        "warnings": info.get("warnings", {}),
        "total_weight_N": info.get("total_weight_N"),
        "stability": info.get("stability"),
        "reference": info.get("reference"),
    }
    if "balance_force_x" in ch:
        fb = np.hypot(ch["balance_force_x"], ch["balance_force_z"])
        summary["balance_assistance"] = {"rms_N": float(np.sqrt(np.mean(fb**2))), "peak_N": float(fb.max()),
                                         "rms_fraction_of_weight": float(np.sqrt(np.mean(fb**2)))
                                         / info["total_weight_N"],
                                         "rms_pitch_moment_Nm": float(np.sqrt(np.mean(ch["balance_moment_pitch"]**2)))}
        summary["pelvis"] = {"height_rise_m": float(ch["pelvis_height"].max() - ch["pelvis_height"][0]),
                             "reference_height_rise_m": float(ch["pelvis_height_reference"].max()
                                                              - ch["pelvis_height_reference"][0]),
                             "forward_travel_m": float(ch["pelvis_x"][-1] - ch["pelvis_x"][0])}
        summary["hydraulic_natural_frequencies_Hz"] = info.get("hydraulic_natural_frequencies_Hz")
    else:
        summary["balance_assistance"] = {"rms_N": None, "peak_N": None, "note": "no body in prescribed-load mode"}
        summary["lumped_mass_kg"] = info.get("lumped_mass_kg")
        summary["lumped_mass_source"] = info.get("lumped_mass_source")
    if error is not None:
        exc = error[1]
        summary["error"] = str(exc) if str(exc) else error[0]
        if isinstance(exc, SimulationDiverged):
            summary["divergence"] = {"time_s": exc.time_s, "state": exc.state, "drive": exc.drive,
                                     "value": exc.value, "reason": exc.reason}
    return summary


# =============================================================================================================
# command
# =============================================================================================================
def run_scenario(sc, out, force=False, video=None, progress=True, quiet=False):
    """Run a resolved scenario into the directory ``out``. Returns (summary, out path, exit code)."""
    out = Path(out)
    if out.exists() and not force:
        raise InputError("command line", "--out", f"{out} exists; use --force to overwrite it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    (tmp / "scenario.toml").write_text(scn.dumps({k: v for k, v in sc.items() if not k.startswith("_")}))
    body_mode = sc[""]["mode"] in ("standup", "walk")
    prog = Progress(sc[""]["name"], sc[""]["duration"]) if progress else None
    t0 = time.perf_counter()
    try:
        rec, hs, info, error = (simulate_body if body_mode else simulate_prescribed)(sc, prog)
    except BaseException:
        # failed or interrupted before the time loop: nothing computed worth keeping, leave no temp directory
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    wall = time.perf_counter() - t0
    if prog:
        prog.close(rec.data["time"][max(rec.k - 1, 0)])
    status = "ok" if error is None else error[0]
    summary = summarize(sc, rec, hs, info, wall, status, error)
    save_timeseries(tmp / "timeseries.npz", rec.channels(), rec.units)
    write_json(tmp / "summary.json", summary)
    code = 0
    if error is None:
        from exo_mj import plots

        plots.make_plots(tmp)
        want_video = sc["video"]["enabled"] if video is None else video
        if want_video and body_mode:
            from exo_mj import render

            v = sc["video"]
            render.render_run(tmp, tmp / "video.mp4", camera=v["camera"], width=v["width"], height=v["height"],
                              fps=v["fps"], progress=_render_progress() if progress else None)
    else:
        (tmp / "INCOMPLETE").write_text(f"{status}: {summary.get('error', '')}\n")
        code = 1 if status == "diverged" else 130
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)
    return summary, out, code


def _render_progress():
    p = {"bar": None}

    def cb(done, total):
        if p["bar"] is None:
            p["bar"] = Progress("video", total, unit="frames")
        p["bar"].update(done, force=done >= total)

    return cb


def run_command(args):
    sc = scn.load(args.scenario, args.set)
    sc["_source"] = str(args.scenario)
    out = Path(args.out) if args.out else Path("runs") / f"{sc['']['name']}-{datetime.now():%Y%m%d-%H%M%S}"
    summary, out, code = run_scenario(sc, out, force=args.force, video=False if args.no_video else None)
    print(format_summary(summary, out))
    if code:
        sys.stderr.write(f"error: run {summary['status']}: {summary.get('error', '')}; partial results kept in {out}\n")
    return code


def format_summary(s, out):
    lines = [f"{s['scenario']} ({s['mode']}): status {s['status']}, {s['sim_time_s']:.2f} s simulated, "
             f"{s['realtime_factor'] or 0:.2f}x real time in the time loop ({s['wall_time_s']:.1f} s wall with "
             f"start-up), {s['hydraulic_states']} hydraulic states"]
    lines.append(f"  pump: mean power {(s['pump']['mean_power_W'] or 0) / 1e3:.2f} kW, min supply "
                 f"{s['pump']['min_supply_pressure_Pa'] / 1e5:.1f} bar; efficiency (positive work) "
                 f"{(s['efficiency']['positive_work'] or 0) * 100:.1f} %, ledger residual "
                 f"{s['energy_balance_residual'] * 100:.3f} %")
    rms = [c["rms_tracking_error_m"] for c in s["cylinders"].values() if c["rms_tracking_error_m"] is not None]
    if rms:
        lines.append(f"  tracking: worst RMS {max(rms) * 1e3:.2f} mm, worst max "
                     f"{max(c['max_tracking_error_m'] for c in s['cylinders'].values()) * 1e3:.2f} mm")
    ba = s.get("balance_assistance", {})
    if ba.get("rms_N") is not None:
        lines.append(f"  balance assistance: RMS {ba['rms_N']:.0f} N ({ba['rms_fraction_of_weight'] * 100:.1f} % of "
                     f"the weight {s['total_weight_N']:.0f} N), peak {ba['peak_N']:.0f} N")
    if s["warnings"]:
        lines.append(f"  warnings: {s['warnings']}")
    lines.append(f"  results: {out}")
    return "\n".join(lines)
