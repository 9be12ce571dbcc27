"""Reference motions for the body-driven runs: joint-angle references and the kinematically consistent pelvis path.

* stand-up (the paper's mode 1): from the ``squat`` keyframe to standing and back, sinusoidal in time (one period =
  rise + knee-bend), arms raising at the same time; the feet stay where they are.
* walking: the gait table of hydraulics-data.md §6.2 as a periodic cubic spline, the right leg shifted by half a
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

# hydraulics-data.md §6.2, level walking key points (% gait cycle -> degrees); hip flexion +, knee flexion +,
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


def _lowest_sole_point(model, data):
    """(x, z, foot index) of the lowest bottom corner of the two foot boxes."""
    best = (0.0, np.inf, -1)
    for f, geom in enumerate(body.FOOT_GEOMS):
        g = model.geom(geom).id
        size = model.geom_size[g]
        corners = np.array([[sx, sy, -1.0] for sx in (-1, 1) for sy in (-1, 1)]) * size
        world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
        k = int(np.argmin(world[:, 2]))
        if world[k, 2] < best[1] - 1e-9:
            best = (world[k, 0], world[k, 2], f)
    return best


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
    """Periodic cubic splines of the §6.2 table: phase (0..1) -> angle (rad), per joint type."""
    return {j: CubicSpline(GAIT_PCT / 100.0, np.radians(v), bc_type="periodic") for j, v in GAIT_DEG.items()}


def walk(model, dt, duration, stride_time=1.6, arm_swing=0.3, elbow=0.35):
    """Level walking from the gait table; pelvis x from the non-sliding stance foot, z from the lowest sole point."""
    data = mujoco.MjData(model)
    sp = gait_splines()
    t = np.arange(int(math.ceil(duration / dt)) + 2) * dt
    q0 = body.keyframe_qpos(model, "walk_start")
    ax, az, ap = _root_adr(model)
    pitch = q0[ap]
    hip_mean = np.radians(10.0)
    hip_half = np.radians(20.0)
    qpos = np.empty((len(t), model.nq))
    x_root = 0.0
    prev = None
    for k, tk in enumerate(t):
        phase = (tk / stride_time) % 1.0
        q = q0.copy()
        for side, shift in (("left", 0.0), ("right", 0.5)):
            ph = (phase + shift) % 1.0
            for jt in ("hip", "knee", "ankle"):
                q[_joint_adr(model, f"{side}_{jt}")] = float(sp[jt](ph))
            # arm swings with the opposite leg's hip
            other = (phase + 0.5 - shift) % 1.0
            q[_joint_adr(model, f"{side}_shoulder")] = arm_swing * (float(sp["hip"](other)) - hip_mean) / hip_half
            q[_joint_adr(model, f"{side}_elbow")] = elbow
        q[ax], q[az], q[ap] = 0.0, 0.0, pitch
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        px, pz, foot = _lowest_sole_point(model, data)
        if prev is not None and prev[2] == foot:
            x_root += -(px - prev[0])  # the stance contact point stays put
        prev = (px, pz, foot)
        q[ax] = q0[ax] + x_root
        q[az] = -pz
        qpos[k] = q
    lengths = body.joint_reference_to_lengths(model, qpos)
    return Reference(t, qpos, lengths, f"level walking, stride {stride_time} s, gait table hydraulics-data.md §6.2")
