"""Reference motions for the body-driven runs: joint-angle references and the kinematically consistent pelvis path.

* stand-up (the paper's mode 1): from the ``squat`` keyframe to standing and back, sinusoidal in time (one period =
  rise + knee-bend), arms raising at the same time; the feet stay where they are.
* walking: the gait table of docs/sources.md#walking-key-points as a periodic cubic spline, the right leg shifted by half a
  cycle, arms swinging in opposite phase to the legs; the pelvis moves so that the stance foot does not slide.

Every reference is sampled on the body's time grid into a :class:`Reference` (qpos path and cylinder lengths).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline

from exo_mj import body
from exo_mj import constants as C

# docs/sources.md#walking-key-points, level walking key points (% gait cycle -> degrees); hip flexion +, knee flexion +,
# ankle dorsiflexion +.
GAIT_PCT = np.array([0, 5, 12, 20, 30, 40, 50, 60, 62, 70, 73, 80, 87, 95, 100], float)
GAIT_DEG = {
    "hip": np.array([25, 25, 22, 15, 5, -5, -10, -2, 1, 15, 19, 25, 30, 28, 25], float),
    "knee": np.array([3, 10, 18, 14, 8, 5, 10, 38, 43, 60, 63, 50, 25, 5, 3], float),
    "ankle": np.array([0, -5, -3, 2, 6, 9, 8, -12, -18, -10, -7, -2, 0, 0, 0], float),
}


@dataclasses.dataclass
class Reference:
    """A reference motion sampled at times ``t`` (s, shape (k,)).

    qpos: (k, nq) full configuration incl. the pelvis path; lengths: (k, 10) cylinder lengths (m, drive order);
    root_dofs: indices of the pelvis dofs in qvel; description: text.
    """

    t: np.ndarray
    qpos: np.ndarray
    lengths: np.ndarray
    description: str

    def at(self, time):
        """(qpos, lengths) linearly interpolated at ``time`` (s)."""
        k = np.searchsorted(self.t, time) - 1
        k = min(max(k, 0), len(self.t) - 2)
        w = (time - self.t[k]) / (self.t[k + 1] - self.t[k])
        w = min(max(w, 0.0), 1.0)
        return (1 - w) * self.qpos[k] + w * self.qpos[k + 1], (1 - w) * self.lengths[k] + w * self.lengths[k + 1]


def _joint_adr(model, name):
    return model.jnt_qposadr[model.joint(name).id]


def _root_adr(model):
    return [_joint_adr(model, n) for n in C.ROOT_JOINTS]


def _sole_corners(model, data, foot):
    """World coordinates (4, 3) of the bottom corners of foot ``foot`` (0 left, 1 right)."""
    g = model.geom(body.FOOT_GEOMS[foot]).id
    size = model.geom_size[g]
    corners = np.array([[sx, sy, -1.0] for sx in (-1, 1) for sy in (-1, 1)]) * size
    return data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T


def sole_corners_along(model, qpos):
    """World coordinates (k, 2, 4, 3) of both soles' bottom corners (left, right) at each of the k postures qpos
    (k, nq) (m; the corners of :func:`_sole_corners`)."""
    data = mujoco.MjData(model)
    out = np.empty((len(qpos), 2, 4, 3))
    for k, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for f in range(2):
            out[k, f] = _sole_corners(model, data, f)
    return out


def _foot_pose(model, data, foot):
    """World (x, z, pitch) of a foot body (planar model)."""
    b = model.body(foot).id
    R = data.xmat[b].reshape(3, 3)
    return data.xpos[b][0], data.xpos[b][2], math.atan2(R[0, 2], R[0, 0])


def _fix_root_to_foot(model, data, q, foot, target):
    """Set the planar root of q so that ``foot`` sits at the world pose ``target`` (x, z, pitch)."""
    ax, az, ap = _root_adr(model)
    q[ax] = q[az] = q[ap] = 0.0
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    pitch0 = _foot_pose(model, data, foot)[2]
    # rotations about y commute in the plane: foot pitch = root pitch + (pitch with root 0)
    q[ap] = target[2] - pitch0
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    fx, fz, _ = _foot_pose(model, data, foot)
    q[ax] = target[0] - fx
    q[az] = target[1] - fz
    return q


def _com_ahead_of_heel(model, data, q):
    """Horizontal distance (m) of the whole-body centre of mass ahead of the left heel."""
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    g = model.geom(body.FOOT_GEOMS[0]).id
    heel = data.geom_xpos[g][0] - model.geom_size[g][0]
    return data.subtree_com[0][0] - heel


def _balancing_ankle(model, data, q, foot_target, ankle_adr, target, max_offset):
    """Extra dorsiflexion (rad, >= 0) that brings the centre of mass ``target`` m ahead of the heel (bisection)."""
    def ahead(delta):
        qq = q.copy()
        qq[ankle_adr] += delta
        return _com_ahead_of_heel(model, data, _fix_root_to_foot(model, data, qq, "left_foot", foot_target))

    if ahead(0.0) >= target:
        return 0.0
    if ahead(max_offset) <= target:
        return max_offset
    lo, hi = 0.0, max_offset
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if ahead(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def standup(model, dt, duration, period=3.0, arm_raise=1.2, elbow_flex=0.5, keyframe="squat", balance=False,
            com_target=0.12, ramp=0.15):
    """Mode 1 of the paper with the body: squat -> standing -> squat, s(t) = (1 - cos(2 pi t / period)) / 2.

    With ``balance`` the ankles dorsiflex on the way (the knees move forward, as in a human sit-to-stand) just
    enough to keep the centre of mass ``com_target`` m ahead of the heels; the extra dorsiflexion is limited by
    the joint range and ramps in over the first ``ramp`` of the rise, so the motion starts exactly at the keyframe
    (where a seat carries the body, see models/scene_standup.xml).
    """
    data = mujoco.MjData(model)
    q_squat = body.keyframe_qpos(model, keyframe)
    q_stand = body.keyframe_qpos(model, "standing")
    t = np.arange(int(math.ceil(duration / dt)) + 2) * dt
    s = 0.5 * (1 - np.cos(2 * math.pi * t / period))
    joints = [_joint_adr(model, j) for j in C.JOINTS]
    arm_target = {"shoulder": arm_raise, "elbow": elbow_flex}
    # foot pose to keep (left foot; the motion is left-right symmetric)
    data.qpos[:] = q_squat
    mujoco.mj_kinematics(model, data)
    foot_target = _foot_pose(model, data, "left_foot")
    ankles = [_joint_adr(model, f"{side}_ankle") for side in C.SIDES]
    ankle_hi = model.jnt_range[model.joint("left_ankle").id][1] - 0.02

    def posture(sk):
        q = q_squat.copy()
        for j, adr in zip(C.JOINTS, joints):
            jt = j.split("_", 1)[1]
            end = arm_target.get(jt, q_stand[adr])
            q[adr] = q_squat[adr] + (end - q_squat[adr]) * sk
        return q

    # the balancing dorsiflexion as a function of s, on a fine grid, then interpolated (smooth in s)
    s_grid = np.linspace(0.0, 1.0, 201)
    offset = np.zeros_like(s_grid)
    if balance:
        for n, sg in enumerate(s_grid):
            q = posture(sg)
            cap = min(ankle_hi - q[ankles[0]], (ankle_hi - q_squat[ankles[0]]) * min(sg / ramp, 1.0))
            offset[n] = _balancing_ankle(model, data, q, foot_target, ankles[0], com_target, max(cap, 0.0))
        # light smoothing so the reference velocity stays continuous
        kernel = np.hanning(9)
        offset = np.convolve(np.pad(offset, 4, mode="edge"), kernel / kernel.sum(), mode="valid")
        offset[0] = 0.0
    qpos = np.empty((len(t), model.nq))
    for k, sk in enumerate(s):
        q = posture(sk)
        off = np.interp(sk, s_grid, offset)
        for adr in ankles:
            q[adr] += off
        qpos[k] = _fix_root_to_foot(model, data, q, "left_foot", foot_target)
    lengths = body.joint_reference_to_lengths(model, qpos)
    return Reference(t, qpos, lengths, f"stand-up from '{keyframe}', period {period} s, arms to {arm_raise} rad")


def gait_splines():
    """Periodic cubic splines of the walking table (docs/sources.md#walking-key-points): phase (0..1) -> angle
    (rad), per joint type."""
    return {j: CubicSpline(GAIT_PCT / 100.0, np.radians(v), bc_type="periodic") for j, v in GAIT_DEG.items()}


# ---------------------------------------------------------------------------------------------------------------
# walking
# ---------------------------------------------------------------------------------------------------------------
class _Planar:
    """Vectorised sagittal-plane kinematics of the model (root x = z = 0): positions of sole corners and of the
    whole-body centre of mass relative to the pelvis origin, for batches of (pitch, joint angles).

    Every body frame is aligned with the world at q = 0 (models/README.md), every joint is a hinge about +-y, so a
    link's world pitch is the root pitch plus the signed sum of the hinge angles above it.
    """

    def __init__(self, model):
        self.model = model
        nb = model.nbody
        self.parent = model.body_parentid.copy()
        self.pos = model.body_pos[:, [0, 2]].copy()
        self.ipos = model.body_ipos[:, [0, 2]].copy()
        self.mass = model.body_mass.copy()
        self.jnt = -np.ones(nb, int)  # qpos address of the hinge of each body (-1: welded or root)
        self.sign = np.zeros(nb)
        for j in range(model.njnt):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and model.names[model.name_jntadr[j]:].split(
                    b"\0", 1)[0].decode() not in C.ROOT_JOINTS:
                b = model.jnt_bodyid[j]
                self.jnt[b] = model.jnt_qposadr[j]
                self.sign[b] = model.jnt_axis[j][1]
        self.pelvis = model.body("pelvis").id
        self.foot_geom = []
        for f in range(2):
            g = model.geom(body.FOOT_GEOMS[f]).id
            size = model.geom_size[g]
            gp = model.geom_pos[g][[0, 2]]
            self.foot_geom.append((model.geom_bodyid[g], gp + [-size[0], -size[2]], gp + [size[0], -size[2]]))

    def frames(self, q):
        """World pitch (k, nb) and position (k, nb, 2) of every body for qpos batch q (root x = z = 0)."""
        k = q.shape[0]
        ang = np.zeros((k, self.model.nbody))
        pos = np.zeros((k, self.model.nbody, 2))
        pitch = q[:, _joint_adr(self.model, "root_pitch")]
        for b in range(1, self.model.nbody):
            p = self.parent[b]
            if b == self.pelvis:
                ang[:, b] = pitch
                pos[:, b] = 0.0
                continue
            pos[:, b] = pos[:, p] + _rot(ang[:, p], self.pos[b])
            ang[:, b] = ang[:, p] + (self.sign[b] * q[:, self.jnt[b]] if self.jnt[b] >= 0 else 0.0)
        return ang, pos

    def feet(self, q):
        """(heel, toe) sole corners (k, 2) of each foot [left, right] and the centre of mass (k, 2)."""
        ang, pos = self.frames(q)
        out = []
        for b, heel, toe in self.foot_geom:
            out.append((pos[:, b] + _rot(ang[:, b], heel), pos[:, b] + _rot(ang[:, b], toe)))
        com = np.einsum("b,kbi->ki", self.mass, pos + _rot(ang, self.ipos)) / self.mass.sum()
        return out, com

    def feet_in_world(self, q):
        """World (x, z) of each foot's heel and toe corners (2 feet, 2 [heel, toe], k, 2) and of its body origin (the
        ankle hinge; 2, k, 2) for qpos batch q (k, nq), the root's x and z included (m)."""
        m = self.model
        off = np.stack([q[:, _joint_adr(m, "root_x")], q[:, _joint_adr(m, "root_z")]], axis=1) + self.pos[self.pelvis]
        _, pos = self.frames(q)
        corners, _ = self.feet(q)
        return (np.array([[heel + off, toe + off] for heel, toe in corners]),
                np.stack([pos[:, b] + off for b, _, _ in self.foot_geom]))


def _rot(theta, v):
    """Rotate planar vectors v (..., 2) = (x, z) by theta about +y (x' = x c + z s, z' = -x s + z c)."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.broadcast_to(v, np.shape(theta) + (2,)) if np.ndim(v) == 1 else v
    return np.stack([v[..., 0] * c + v[..., 1] * s, -v[..., 0] * s + v[..., 1] * c], axis=-1)


# gait events of the reference (fractions of the cycle, docs/sources.md#gait-events: stance 0-60 %, double support
# 0-12 % and 50-62 %): heel strike at 0, the foot is flat from FOOT_FLAT to 50 %, rolls over the toe until toe-off.
FOOT_FLAT = 0.12
TOE_OFF = 0.62
SWING_CLEARANCE = 0.02  # m, least height of the swing foot above the stance sole in mid-swing
PITCH_WEIGHT = 1.0  # 1/rad, weight of the pitch regularisation


class WalkSolution:
    """The solved half-cycle of the walk (left heel strike at phase 0; the right leg is the same half a cycle later).

    pitch(phase): pelvis pitch (rad), period 0.5; ankle_offset(phase): added to the walking-table ankle (rad), period 1, per
    leg at its own phase; residual: the least-squares residual of the contact conditions at the solution.
    """

    def __init__(self, pitch, ankle_offset, info):
        self.pitch = pitch
        self.ankle_offset = ankle_offset
        self.info = info


def _periodic(knots_x, values, period):
    x = np.append(knots_x, period)
    return CubicSpline(x, np.append(values, values[0]), bc_type="periodic")


def walk_angles(model, phase, pitch_fn, ankle_fn, arm_swing=0.3, elbow=0.35, base=None):
    """qpos (k, nq) at the gait phases ``phase`` (left-leg phase, k values) with root x = z = 0. ``ankle_fn(leg
    phase)`` gives the ankle offset (rad, (k,)) from the gait table, or the ankle and knee offsets ((k, 2))."""
    sp = gait_splines()
    q = np.tile(body.keyframe_qpos(model, "walk_start") if base is None else base, (len(phase), 1))
    hip_mean = np.radians(10.0)
    hip_half = np.radians(20.0)
    for side, shift in (("left", 0.0), ("right", 0.5)):
        ph = (phase + shift) % 1.0
        off = np.asarray(ankle_fn(ph))  # (k,) ankle offset, or (k, 2): ankle and knee offsets (rad)
        q[:, _joint_adr(model, f"{side}_hip")] = sp["hip"](ph)
        q[:, _joint_adr(model, f"{side}_knee")] = sp["knee"](ph) + (off[:, 1] if off.ndim == 2 else 0.0)
        q[:, _joint_adr(model, f"{side}_ankle")] = sp["ankle"](ph) + (off[:, 0] if off.ndim == 2 else off)
        other = (phase + 0.5 - shift) % 1.0  # the arm swings with the opposite leg's hip
        q[:, _joint_adr(model, f"{side}_shoulder")] = arm_swing * (sp["hip"](other) - hip_mean) / hip_half
        q[:, _joint_adr(model, f"{side}_elbow")] = elbow
    ax, az, ap = _root_adr(model)
    q[:, ax] = q[:, az] = 0.0
    q[:, ap] = pitch_fn(phase % 0.5)
    return q


def solve_walk(model, stride_time=1.6, n=120, n_pitch=10, n_ankle=20, pitch_nominal=0.2, zmp_margin=0.03,
               arm_swing=0.3, elbow=0.35):
    """Pelvis pitch and stance-ankle corrections that make the walking-table gait kinematically consistent.

    Conditions over the half cycle (left heel strike at 0, the right leg half a cycle later):
    double support (0..FOOT_FLAT): the left heel and the right toe on one level, their distance constant (no slide);
    single support (FOOT_FLAT..0.5): the left sole flat, the right (swing) foot above it (clearance), the centre of
    pressure of the motion (x_com - z_com x''_com / g) inside the left sole; small ankle corrections (larger in
    swing), pitch near ``pitch_nominal`` (the upper body's centre of mass over the hips), smooth.
    """
    from scipy.optimize import least_squares

    pl = _Planar(model)
    phase = np.arange(n) / (2 * n)  # [0, 0.5)
    kp = np.arange(n_pitch) * 0.5 / n_pitch
    ka = np.arange(n_ankle) / n_ankle
    ds = phase <= FOOT_FLAT + 1e-9
    ss = ~ds
    # weight of the ankle correction by the leg's own phase: free in stance, held to the table in swing
    swing_a = (ka > TOE_OFF + 0.03) & (ka < 0.97)
    w_ank = np.where(swing_a, 1.0, 0.05)
    dtp = stride_time / (2 * n)  # s per sample
    g = 9.81
    clear = SWING_CLEARANCE * np.sin(np.pi * np.clip((phase - FOOT_FLAT) / (0.5 - FOOT_FLAT), 0, 1)) ** 0.5

    def unpack(u):
        return _periodic(kp, u[:n_pitch], 0.5), _periodic(ka, u[n_pitch:n_pitch + n_ankle], 1.0), u[-1]

    def evaluate(u):
        pf, af, s0 = unpack(u)
        q = walk_angles(model, phase, pf, af, arm_swing, elbow)
        (lh, lt), (rh, rt) = pl.feet(q)[0]
        com = pl.feet(q)[1]
        return q, lh, lt, rh, rt, com, s0

    def residual(u):
        q, lh, lt, rh, rt, com, s0 = evaluate(u)
        r = []
        # double support: left heel and right toe level, constant distance
        r.append(100 * (lh[ds, 1] - rt[ds, 1]))
        r.append(100 * (lh[ds, 0] - rt[ds, 0] - s0))
        # rockers: left heel the lowest point of the left foot, right toe of the right one
        r.append(100 * np.minimum(lt[ds, 1] - lh[ds, 1], 0))
        r.append(100 * np.minimum(rh[ds, 1] - rt[ds, 1], 0))
        # single support: left foot flat, right foot clear
        r.append(100 * (lh[ss, 1] - lt[ss, 1]))
        low_r = np.minimum(rh[ss, 1], rt[ss, 1])
        r.append(100 * np.minimum(low_r - lh[ss, 1] - clear[ss], 0))
        # centre of pressure inside the sole (world x of the pelvis from the non-sliding left heel)
        x_pel = -lh[:, 0]
        step = lh[0, 0] - rh[0, 0]
        xc = x_pel + com[:, 0]
        xc_ext = np.concatenate([[xc[-1] - step], xc, [xc[0] + step]])
        acc = (xc_ext[2:] - 2 * xc_ext[1:-1] + xc_ext[:-2]) / dtp**2
        zc = com[:, 1] - lh[:, 1]  # centre of mass height above the floor
        cop = xc - zc * acc / g
        heel_w, toe_w = x_pel + lh[:, 0], x_pel + lt[:, 0]
        r.append(30 * np.minimum(cop[ss] - heel_w[ss] - zmp_margin, 0))
        r.append(30 * np.minimum(toe_w[ss] - zmp_margin - cop[ss], 0))
        r.append(3 * (cop[ss] - 0.5 * (heel_w[ss] + toe_w[ss])))
        # regularisation
        r.append(PITCH_WEIGHT * (u[:n_pitch] - pitch_nominal))
        r.append(w_ank * u[n_pitch:n_pitch + n_ankle])
        r.append(3.0 * np.diff(np.append(u[:n_pitch], u[0]), 2))
        a = u[n_pitch:n_pitch + n_ankle]
        r.append(3.0 * (np.roll(a, 1) - 2 * a + np.roll(a, -1)))
        return np.concatenate(r)

    u0 = np.concatenate([np.full(n_pitch, pitch_nominal), np.zeros(n_ankle), [0.5]])
    sol = least_squares(residual, u0, method="trf", x_scale=np.full(u0.size, 0.1), ftol=1e-10, xtol=1e-10, max_nfev=60)
    pf, af, s0 = unpack(sol.x)
    q, lh, lt, rh, rt, com, s0 = evaluate(sol.x)
    info = dict(cost=float(sol.cost), message=sol.message, step=float(lh[0, 0] - rh[0, 0]), nfev=int(sol.nfev),
                ds_level_mm=float(np.abs(lh[ds, 1] - rt[ds, 1]).max() * 1e3),
                ds_slide_mm=float(np.ptp(lh[ds, 0] - rt[ds, 0]) * 1e3),
                flat_mm=float(np.abs(lh[ss, 1] - lt[ss, 1]).max() * 1e3))
    return WalkSolution(pf, af, info)


def gait_time(t, ramp):
    """Gait time tau(t) (s) of a walk that starts from rest: the gait's speed ds/dt = tau'(t) rises as the smoothstep
    3 u^2 - 2 u^3 (u = t / ramp) from 0 to 1 over ``ramp`` s, so the body starts at rest in the phase-0 double support
    and reaches the gait table's speed with a continuous acceleration; tau = t - ramp / 2 after the ramp.
    ramp = 0: tau = t (the body starts at full speed)."""
    t = np.asarray(t, float)
    if ramp <= 0.0:
        return t
    u = np.clip(t / ramp, 0.0, 1.0)
    return np.where(t < ramp, ramp * (u**3 - 0.5 * u**4), t - 0.5 * ramp)


def walk(model, dt, duration, stride_time=1.6, arm_swing=0.3, elbow=0.35, solution=None, start_ramp=0.0,
         start_phase=0.0):
    """Level walking from the gait table (docs/sources.md#walking-key-points), kinematically consistent with a flat floor.

    Hip and knee angles are the walking-table periodic splines, the right leg half a cycle behind the left; the ankles are the
    walking table spline plus the stance corrections of :func:`solve_walk` (which also gives the pelvis pitch). The pelvis
    height puts the lowest sole corner on the floor, its x keeps the heel of the leading foot (the carrying contact
    from its heel strike to the other heel strike) in place: the contacts do not slide. ``start_ramp`` (s): the gait
    starts from rest and speeds up over this time (:func:`gait_time`); ``start_phase``: the gait phase (of the left
    leg, 0..1) of the start posture.
    """
    from exo_mj import solve_cache  # on-disk cache of solve_walk, bit-identical to a fresh solve

    sol = solve_cache.walk_solution(model, stride_time, arm_swing=arm_swing, elbow=elbow) if solution is None \
        else solution
    pl = _Planar(model)
    t = np.arange(int(math.ceil(duration / dt)) + 2) * dt
    ax, az, ap = _root_adr(model)
    q0 = body.keyframe_qpos(model, "walk_start")
    # heel strikes every half cycle, the step being the heel-to-heel distance at heel strike
    q_hs = walk_angles(model, np.array([0.0]), sol.pitch, sol.ankle_offset, arm_swing, elbow)
    (h0, t0), (h1, t1) = pl.feet(q_hs)[0]
    step = float(h0[0, 0] - h1[0, 0])
    heel_off = sol.info.get("heel_off", 0.0) if isinstance(sol.info, dict) else 0.0
    if heel_off:  # the trailing heel is already up at heel strike (exo_mj.balance): heel to heel of the flat feet
        foot_len = float(np.hypot(*(t0[0] - h0[0])))
        step = float(h0[0, 0] - t1[0, 0]) + foot_len
    q = np.empty((len(t), model.nq))
    chunk = 4096  # the vectorised kinematics use ~5 kB per sample: bound the temporaries of long walks
    for a in range(0, len(t), chunk):
        tc = gait_time(t[a:a + chunk], start_ramp) + start_phase * stride_time
        phase = (tc / stride_time + 1e-9) % 1.0
        qc = walk_angles(model, phase, sol.pitch, sol.ankle_offset, arm_swing, elbow)
        (lh, lt), (rh, rt) = pl.feet(qc)[0]
        lowest = np.min(np.stack([lh[:, 1], lt[:, 1], rh[:, 1], rt[:, 1]]), axis=0)
        qc[:, az] = -lowest - model.body_pos[model.body("pelvis").id][2]  # root_z = 0: pelvis frame at its body pos
        n_step = np.floor(tc / (0.5 * stride_time) + 1e-9)
        heel_rel = np.where(n_step % 2 == 0, lh[:, 0], rh[:, 0])
        if heel_off:  # in the stance heel-off the toe carries: keep it where the flat foot had it
            lifted = (phase % 0.5) >= sol.info["heel_off_start"]
            toe_rel = np.where(n_step % 2 == 0, lt[:, 0], rt[:, 0]) - foot_len
            heel_rel = np.where(lifted, toe_rel, heel_rel)
        qc[:, ax] = float(q0[ax] + h0[0, 0]) + n_step * step - heel_rel
        q[a:a + chunk] = qc
    lengths = body.joint_reference_to_lengths(model, q)
    ramp = f", from rest over {start_ramp} s" if start_ramp > 0 else ""
    return Reference(t, q, lengths, f"level walking{ramp}, stride {stride_time} s, step {step:.3f} m, gait table "
                     f"docs/sources.md#walking-key-points (hip, knee; ankle + stance corrections), solved pelvis pitch")


# ---------------------------------------------------------------------------------------------------------------
# the gait registry: each entry is a body-driven scenario mode (``mode = "<name>"``, exo_mj.modes.MODES)
# ---------------------------------------------------------------------------------------------------------------
#: name -> gait(model, motion, dt, duration) -> Reference, with ``motion`` the scenario's [motion] section
#: (:class:`exo_mj.scenario.Motion`), dt the body timestep (s) and duration the time to cover (s).
GAITS = {}


def gait(name):
    """Register the decorated function as the gait (and body-driven mode) ``name``."""
    def add(fn):
        GAITS[name] = fn
        return fn

    return add


@gait("standup")
def standup_gait(model, motion, dt, duration):
    """The paper's mode 1 with loads from the body: squat -> standing -> squat, arms raising."""
    return standup(model, dt, duration, period=motion.period, arm_raise=motion.arm_raise,
                   elbow_flex=motion.elbow_flex, balance=motion.balance_ankle)


@gait("walk")
def walk_gait(model, motion, dt, duration):
    """Level walking from the gait table, loads from the body and the foot contacts."""
    solution = None
    if motion.walk_plan == "preview":  # centre of mass by ZMP preview control, legs by inverse kinematics
        from exo_mj import walk_preview

        return walk_preview.walk(model, dt, duration, stride_time=motion.stride_time, arm_swing=motion.arm_swing,
                                 start_ramp=motion.start_ramp, start_phase=motion.start_phase)
    if motion.walk_plan == "zmp":  # the dynamically consistent plan (exo_mj.balance)
        from exo_mj import balance

        solution = balance.planned_walk(model, motion.stride_time, arm_swing=motion.arm_swing,
                                        heel_off=motion.heel_off, export=motion.walk_export)
    ref = walk(model, dt, duration, stride_time=motion.stride_time, arm_swing=motion.arm_swing, solution=solution,
               start_ramp=motion.start_ramp, start_phase=motion.start_phase)
    if motion.floor_compliance:  # the pelvis path lowered by the soles' sink on MuJoCo's soft floor
        from exo_mj import floor_compliance

        ref = floor_compliance.compensate(model, ref)[0]
    return ref
