"""The time series of a run: preallocated channel blocks, the compiled sample writer of body runs, and the check
that stops a run whose state leaves its physical bounds.

Channels (flat names in the bundle): the global quantities of :data:`GLOBAL`, ``<cylinder>.<quantity>`` for
:data:`PER_CYL`, the body channels of :data:`BODY` and ``joint.<joint>.angle`` / ``.torque`` in body runs, and
``qpos`` for replay. Units in the dicts below (SI).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from exo_mj import constants as C
from exo_mj.errors import SimulationDiverged
from exo_mj.units import BAR
from exo_mj.hydraulics import model as M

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
    ``joint_block`` (2, n, 10)), so that the compiled body-run writer (:func:`record_body_sample`) takes three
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


def record_prescribed_sample(rec, k, t, hs, avg, avg_g, lengths, ref_lengths, velocities):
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


# rows of the index array of record_body_sample
(_R_GLOB, _R_CYL, _R_SRC, _R_PA, _R_PB, _R_XS, _R_I, _R_TEN, _R_JQ, _R_JD, _NR) = range(11)
_GLOB_ORDER = ("time", "supply_pressure", "pump_flow", "pressure_setpoint", "pump_power", "useful_power",
               "swashplate_angle", "balance_force_x", "balance_force_z", "balance_moment_pitch", "pelvis_height",
               "pelvis_x", "pelvis_height_reference")
_CYL_ORDER = ("length", "reference_length", "velocity", "force", "p_a", "p_b", "spool", "current", "useful_power")


def body_record_index(rec, sim, root_z, root_x):
    """The int64 index array (_NR, width) of :func:`record_body_sample`: recorder rows, source columns and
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
def record_body_sample(k, t, glob, cyl, joint, qpos_rec, idx, y, S, avg, avg_g, ten_length,
                        ten_velocity, ref_lengths, ref_qpos, kr, qpos, qfrc_actuator, balance, bounds):
    """Write sample k of a body run (what record_prescribed_sample and the body channels record, same values) and
    return whether the state is beyond the physical bounds of ``bounds`` (:class:`BoundsCheck`'s arrays, so the
    common case costs no second call; BoundsCheck then names the culprit).

    Args:
        k: sample index. t: time (s).
        glob, cyl, joint: the recorder blocks (n_glob, n), (9, n, 10), (2, n, 10); qpos_rec (n, nq).
        idx: :func:`body_record_index`. y, S, avg, avg_g: hydraulic state, globals and step-averaged outputs.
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
                                     reason=f"pressure above 1.5 x relief setting ({self.p_max / BAR:.0f} bar)")
        if (np.abs(y[self.x_idx]) > self.x_max).any():
            k = int(self.x_idx[np.argmax(np.abs(y[self.x_idx]) > self.x_max)])
            raise SimulationDiverged(t, self.names[k], y[k], drive=self._drive(k),
                                     reason=f"spool beyond its stops (+-{self.hs.params.valve.spool_stop * 1e3:.2f} mm)")

    def _drive(self, k):
        name = self.names[k]
        return None if name.startswith("pump.") else name.split(".")[0]
