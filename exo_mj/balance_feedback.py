"""Balance feedback on the joint references from the measured body state, at the control rate inside the
simulation (the hook :attr:`exo_mj.coupling.CoupledSimulation.reference_feedback`): the hydraulics do the balancing,
and their loads include it.

Two layers, the standard ones of human and humanoid balance (Horak and Nashner 1986; Kajita et al. 2003,
docs/sources.md#balance-planning):

* ankle strategy: the error of the whole-body centre of mass relative to the stance foot against the plan,
  e_x = (x_com - x_foot) - (x_com - x_foot)_ref (m), and its rate, turn the ankles of the feet on the floor:
  delta_ankle = -w_i (K_x e_x + D_x e_x') (rad, dorsiflexion +), w_i the share of foot i in the support (from the
  reference: 1 in single stance, blended across double support, 0 in swing). A centre of mass ahead of the plan
  plantarflexes, pushing the centre of pressure forward and the body back.
* hip strategy: the pelvis (trunk) pitch error against the plan, e_p = pitch - pitch_ref (rad), and its rate, turn
  the hips of the stance legs: delta_hip = -w_i (K_p e_p + D_p e_p'), rotating the trunk back toward its planned
  pitch about the stance hip.
* swing hip: the same pitch error turns the hip of the leg in the air, delta_hip = (1 - v_i) K_w e_p (v_i =
  min(2 w_i, 1) as below: 1 in the air, 0 in a double support), so that the
  swing thigh's world pitch (pelvis pitch - hip) follows its plan by the share K_w: a trunk pitched back lifts the
  swing heel (14 mrad: 4 mm at the heel strike of the default walk) and the heel lands late on a body that keeps
  falling (swing-leg placement in world axes, as in SIMBICON, Yin et al. 2007, docs/sources.md#balance-planning).
* pelvis-path strategy: the pelvis position error against the planned pelvis path, e = (x, z) - (x, z)_ref - (x0,
  0) (m; what an inertial unit with leg odometry measures, its origin set where the feet stand when the feedback
  starts: x0 = the stance feet's x - their planned x at the first call), its rate and its integral move the hip,
  knee and ankle of each foot on the floor by delta_q_i = -v_i J_i^+ (K_s e + D_s e' + I_s int e dt, 0) (rad; the
  pelvis moved, not turned: its pitch is the hip strategy's), v_i = min(2 w_i, 1) (each leg
  on the floor moves the pelvis by the whole command, the two of a double support in parallel), J_i (3 x 3) the pose
  per joint angle of leg i with its foot held (d pose / d(hip, knee, ankle) at the reference posture; J^+ its
  damped inverse, DAMP_POSE); the command is low-passed (POSE_FILTER_S). With stiff position servos this commands
  the pelvis by -K_s e: the steady departure
  of the body from the plan (the servos' load and velocity errors summed over the chain, a foot placed off the plan)
  falls to 1 / (1 + K_s) of what it would be, and the integral takes the slow rest (a departure at frequency f
  falls by about I_s / (2 pi f)) without the loop gain above 1 out to the servos' bandwidth that a large K_s
  needs. This is what pulls the body back onto the path the world spring is anchored to
  (docs/balance.md#the-pelvis-path-feedback). Why the origin at the start: the feet creep on MuJoCo's soft
  friction while the body settles (0.3 mm more at a 0.5 ms body step than at 0.25 ms), and a feedback on the world
  position turns that contact-model detail into joint angles (0.6 mrad at the ankles); from the start on, the creep
  is a departure to correct like any other.

Each correction is limited to +-``max_angle`` and mapped to the cylinder length through the reference's moment arm
of that cylinder (dL/dtheta, m/rad, at the reference posture); the kernel writes rows k and k + 1 of the sim's
reference lengths as original + correction, so the reference rate (row k + 1 - row k) is the planned one.

Units: SI (m, rad, s); gains K_x rad/m, D_x rad s/m, K_p rad/rad, D_p rad s/rad, K_s 1, D_s s, I_s 1/s, K_w rad/rad.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from numba import njit

from exo_mj import body
from exo_mj import constants as C

ON_FLOOR_M = 2e-3  # m, a reference foot whose lowest corner is this low is on the floor
BLEND_S = 0.05  # s, the stance shares are smoothed over this time (a double support blends the legs)
RATE_FILTER_S = 0.01  # s, time constant of the centre-of-mass rate estimate
POSE_FILTER_S = 0.02  # s, first-order low-pass of the pelvis-path command (unfiltered, the stand-up rings at 50 Hz
# with the servo-hydraulics and its result depends on the body step; docs/balance.md#the-pelvis-path-feedback)
DAMP_POSE = 0.05  # m/rad, damping of the pose Jacobian's inverse (a straight knee leaves the leg's length singular)
INTEGRAL_MAX_M = 0.02  # m, bound of the pelvis-path integral term (the stand-up's departure without the feedback is
# at most 6 mm): a correction held at max_angle cannot wind it up


@dataclasses.dataclass
class ReferenceFeedback:
    """The object the coupling calls: ``kernel`` and its ``args`` (see the module docstring)."""

    kernel: object
    args: tuple
    gains: tuple


def _stance_shares(model, ref):
    """(nt, 2) share of the support of each foot [left, right] along the reference, smoothed over BLEND_S."""
    d = mujoco.MjData(model)
    on = np.zeros((len(ref.t), 2))
    for k, q in enumerate(ref.qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        on[k] = body.foot_clearance(model, d) < ON_FLOOR_M
    dt = ref.t[1] - ref.t[0]
    width = max(1, int(round(BLEND_S / dt)))
    kernel = np.ones(width) / width
    sm = np.stack([np.convolve(np.pad(on[:, i], (width // 2, width - 1 - width // 2), mode="edge"), kernel,
                               mode="valid") for i in range(2)], axis=1)
    total = sm.sum(axis=1, keepdims=True)
    return np.where(total > 0, sm / np.maximum(total, 1e-12), 0.5)


def _reference_geometry(model, ref, every=8):
    """Moment arms (nt, 10) (m/rad, dL/dtheta of each cylinder's own joint), whole-body centre-of-mass x (nt,) and
    foot-body x (nt, 2) along the reference (m); the arms on every ``every``-th sample, interpolated."""
    d = mujoco.MjData(model)
    nt = len(ref.t)
    idx = np.unique(np.append(np.arange(0, nt, every), nt - 1))
    arms = np.empty((len(idx), 10))
    for n, k in enumerate(idx):
        d.qpos[:] = ref.qpos[k]
        mujoco.mj_forward(model, d)
        arms[n] = body.moment_arms(model, d)
    arms = np.stack([np.interp(np.arange(nt), idx, arms[:, i]) for i in range(10)], axis=1)
    feet = [model.body(f"{s}_foot").id for s in C.SIDES]
    com = np.empty(nt)
    fx = np.empty((nt, 2))
    for k, q in enumerate(ref.qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        com[k] = d.subtree_com[0, 0]
        fx[k] = d.xpos[feet, 0]
    return arms, com, fx


def _pose_jacobians(model, ref, every=8, eps=1e-6):
    """(nt, 2, 3, 3) damped inverse J^+ of each leg's pose Jacobian along the reference (module docstring): rows
    (hip, knee, ankle) of leg [left, right], columns pelvis (x, z, pitch) relative to the foot held fixed (world
    axes); rad per m, m, rad; and (nt, 2, 3, 3) J J^+, the pose change a pose command gets through J^+ (the identity
    but for the damping). On every ``every``-th sample, interpolated."""
    d = mujoco.MjData(model)
    nt = len(ref.t)
    idx = np.unique(np.append(np.arange(0, nt, every), nt - 1))
    root = [model.jnt_qposadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    feet = [model.body(f"{s}_foot").id for s in C.SIDES]

    def rel(q, foot):
        """pelvis pose - foot pose (x, z, pitch) in world axes."""
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        R = d.xmat[foot].reshape(3, 3)
        return np.array([q[root[0]] - d.xpos[foot, 0], q[root[1]] - d.xpos[foot, 2],
                         q[root[2]] - np.arctan2(R[0, 2], R[0, 0])])

    out = np.empty((len(idx), 2, 3, 3))
    realised = np.empty((len(idx), 2, 3, 3))
    for n, k in enumerate(idx):
        q0 = ref.qpos[k]
        for s, side in enumerate(C.SIDES):
            r0 = rel(q0, feet[s])
            J = np.empty((3, 3))
            for c, jt in enumerate(("hip", "knee", "ankle")):
                q = q0.copy()
                q[model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] += eps
                J[:, c] = (rel(q, feet[s]) - r0) / eps
            # the joint change that moves the pelvis by dp with the foot held: (J^T J + l^2 I)^-1 J^T dp
            out[n, s] = np.linalg.solve(J.T @ J + DAMP_POSE**2 * np.eye(3), J.T)
            realised[n, s] = J @ out[n, s]

    def along(a):
        flat = a.reshape(len(idx), 18)
        return np.stack([np.interp(np.arange(nt), idx, flat[:, i]) for i in range(18)], axis=1).reshape(nt, 2, 3, 3)

    return along(out), along(realised)


def reference_geometry(model, ref):
    """(arms (nt, 10) m/rad, com x (nt,) m, feet x (nt, 2) m, stance shares (nt, 2)) along the reference, through
    the solve cache (they depend on the model and the reference alone)."""
    from exo_mj import solve_cache

    return solve_cache.reference_arrays(
        "balance-geometry", model, ref, lambda: (*_reference_geometry(model, ref), _stance_shares(model, ref)),
        __file__)


def pose_inverses(model, ref):
    """(J^+, J J^+), each (nt, 2, 3, 3), of the legs' pose Jacobians along the reference (:func:`_pose_jacobians`),
    through the solve cache."""
    from exo_mj import solve_cache

    return solve_cache.reference_arrays("balance-pose", model, ref, lambda: _pose_jacobians(model, ref), __file__)


def _since_touchdown(command, on):
    """command (nt, 2) less its value at the first sample of each run of ``on`` (nt,) (bool), 0 where not on."""
    out = np.zeros_like(command)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        out[a:b] = command[a:b] - command[a]
    return out


def pelvis_command_lengths(model, ref, command):
    """(nt, 10) cylinder length changes (m) that move the pelvis by ``command`` (nt, 2) (x, z; m) in the world: each
    leg on the floor moves the pelvis relative to its foot by v_i J_i^+ (c_i, 0) on hip, knee and ankle, as the
    pelvis-path strategy does (v_i = min(2 w_i, 1); the module docstring), mapped through the reference's moment arms.
    c_i is the command's change since that foot touched down (the swing leg is left as planned, so a foot lands where
    the moved pelvis carries it, and the legs of a double support then agree; with the whole command on each, the
    leading leg would push the pelvis on by the command at its landing), its z part chosen so that J J^+ (c_i, 0)
    has the commanded z (the damping of J^+ alone would raise a pelvis moved 20 mm back over the stance leg by
    2.2 mm), then beyond first order by the legs' forward kinematics (:func:`_second_order_z`: at the walk's 20 mm
    the first order left the pelvis up to 2.6 mm low). x keeps J J^+'s own gain (solving for it as well made the
    learning diverge, docs/balance.md)."""
    arms, _, _, share = reference_geometry(model, ref)
    pose_inv, realised = pose_inverses(model, ref)
    cyl = {name: i for i, name in enumerate(C.CYLINDERS)}
    out = np.zeros((len(ref.t), len(C.CYLINDERS)))
    for s, side in enumerate(C.SIDES):
        wp = np.minimum(2.0 * share[:, s], 1.0)
        leg = _since_touchdown(np.asarray(command, float), share[:, s] > 0.0)
        r = realised[:, s]
        leg[:, 1] = (leg[:, 1] - r[:, 1, 0] * leg[:, 0]) / r[:, 1, 1]
        leg[:, 1] = _second_order_z(model, ref.qpos, side, pose_inv[:, s], wp, leg)
        for j, jt in enumerate(("hip", "knee", "ankle")):
            c = cyl[f"{side}_{jt}_cyl"]
            out[:, c] = arms[:, c] * wp * (pose_inv[:, s, j, 0] * leg[:, 0] + pose_inv[:, s, j, 1] * leg[:, 1])
    return out


def _second_order_z(model, qpos, side, pose_inv, wp, leg, iters=4, damping=0.3, dz=1e-4):
    """The z part (nt,) (m) of the leg's command ``leg`` (nt, 2) corrected beyond first order: damped Newton
    (Levenberg-Marquardt, ``damping`` on the slope) on the pelvis height over the foot by the planar forward
    kinematics at the reference qpos (nt, nq), so that wp J^+ (x_c, z_c) leaves it where the first order aimed.
    Over a nearly straight leg the height cannot be held (moving the pelvis forward over a straight leg lowers it):
    the damping (m/m, of the height's slope per unit z_c, about 1 at a bent knee) shortens the step where the slope
    fails; ``dz`` (m) the slope's finite difference."""
    from exo_mj import motion

    active = np.flatnonzero((wp > 0.0) & (leg[:, 0] != 0.0))
    z_c = leg[:, 1].copy()
    if active.size == 0:
        return z_c
    pl = motion._Planar(model)
    foot = model.body(f"{side}_foot").id
    adr = [model.jnt_qposadr[model.joint(f"{side}_{jt}").id] for jt in ("hip", "knee", "ankle")]
    q0, w, x = qpos[active], wp[active, None], leg[active, 0]

    def height(z):  # pelvis height over the foot's origin (m) with the leg moved by w J^+ (x, z)
        q = q0.copy()
        q[:, adr] += w * (pose_inv[active, :, 0] * x[:, None] + pose_inv[active, :, 1] * z[:, None])
        return -pl.frames(q)[1][:, foot, 1]

    h0 = -pl.frames(q0)[1][:, foot, 1]
    z = z_c[active]
    for _ in range(iters):
        r = height(z) - h0
        slope = (height(z + dz) - h0 - r) / dz
        z = z - r * slope / (slope**2 + damping**2)
    z_c[active] = z
    return z_c


def make_feedback(model, ref, gains, max_angle, length_range):
    """The :class:`ReferenceFeedback` for reference ``ref`` (motion.Reference on the body grid).

    Args:
        gains: (K_x rad/m, D_x rad s/m, K_p rad/rad, D_p rad s/rad[, K_s, D_s s, I_s 1/s[, K_w rad/rad]]) (module
            docstring; the pelvis-path gains K_s, D_s, I_s and the swing hip's K_w are 0 when left out).
            max_angle: limit of each correction (rad).
        length_range: (10, 2) cylinder length range (m); the corrected lengths stay 1 mm inside.
    """
    # they depend on the model and the reference alone: computed once (~5 s) and cached
    arms, com_ref, foot_ref, share = reference_geometry(model, ref)
    gains = tuple(gains) + (0.0,) * (8 - len(gains))
    if gains[4] or gains[5] or gains[6]:
        pose_inv = pose_inverses(model, ref)[0]
    else:  # the pelvis-path strategy off: no Jacobians needed (the kernel reads none)
        pose_inv = np.zeros((len(ref.t), 2, 3, 3))
    cyl = {name: i for i, name in enumerate(C.CYLINDERS)}
    ankle = np.array([cyl[f"{s}_ankle_cyl"] for s in C.SIDES])
    hip = np.array([cyl[f"{s}_hip_cyl"] for s in C.SIDES])
    knee = np.array([cyl[f"{s}_knee_cyl"] for s in C.SIDES])
    feet = np.array([model.body(f"{s}_foot").id for s in C.SIDES])
    pitch_q = model.jnt_qposadr[model.joint("root_pitch").id]
    pitch_v = model.jnt_dofadr[model.joint("root_pitch").id]
    dt = ref.t[1] - ref.t[0]
    pitch_ref = np.ascontiguousarray(ref.qpos[:, pitch_q])
    pitch_rate_ref = np.gradient(pitch_ref, dt)
    root_q = np.array([model.jnt_qposadr[model.joint(j).id] for j in C.ROOT_JOINTS], np.int64)
    root_v = np.array([model.jnt_dofadr[model.joint(j).id] for j in C.ROOT_JOINTS], np.int64)
    pose_ref = np.ascontiguousarray(ref.qpos[:, root_q])  # (nt, 3) planned pelvis x, z, pitch
    pose_rate_ref = np.ascontiguousarray(np.gradient(pose_ref, dt, axis=0))
    com_rate_ref = np.gradient(com_ref, dt)
    foot_rate_ref = np.gradient(foot_ref, dt, axis=0)
    lim = np.asarray(length_range, float) + np.array([1e-3, -1e-3])
    idx = np.array([ankle[0], ankle[1], hip[0], hip[1], feet[0], feet[1], pitch_q, pitch_v, knee[0], knee[1],
                    *root_q, *root_v], np.int64)
    g = np.array([*gains[:4], max_angle, np.exp(-dt / RATE_FILTER_S), gains[4], gains[5],
                  np.exp(-dt / POSE_FILTER_S), gains[6], INTEGRAL_MAX_M, gains[7]], float)
    # previous (com - stance foot) x, its filtered rate, started flag, the odometry's origin x0, pose command (x, z),
    # the integral terms I_s int e dt (x, z)
    state = np.zeros(8)
    lengths0 = np.array(ref.lengths, float, order="C")
    args = (lengths0, np.ascontiguousarray(arms), np.ascontiguousarray(share), com_ref, com_rate_ref,
            np.ascontiguousarray(foot_ref), np.ascontiguousarray(foot_rate_ref), pitch_ref, pitch_rate_ref,
            np.ascontiguousarray(lim), idx, g, state, pose_ref, pose_rate_ref, np.ascontiguousarray(pose_inv))
    return ReferenceFeedback(balance_kernel, args, tuple(gains))


@njit(cache=True)
def balance_kernel(k, settle, dt, qpos, qvel, subtree_com, xpos, ref_lengths, lengths0, arms, share, com_ref,
                   com_rate_ref, foot_ref, foot_rate_ref, pitch_ref, pitch_rate_ref, lim, idx, g, state, pose_ref,
                   pose_rate_ref, pose_inv):
    """One control step (module docstring): rewrite rows k, k + 1 of ref_lengths (nt, 10; m)."""
    wl = share[k, 0]
    wr = share[k, 1]
    # the stance foot's x (m): the support-weighted mean of the feet, measured and planned
    foot = wl * xpos[idx[4], 0] + wr * xpos[idx[5], 0]
    rel = subtree_com[0, 0] - foot
    rel_ref = com_ref[k] - (wl * foot_ref[k, 0] + wr * foot_ref[k, 1])
    rate_ref = com_rate_ref[k] - (wl * foot_rate_ref[k, 0] + wr * foot_rate_ref[k, 1])
    if state[2] == 0.0:
        state[0] = rel
        state[1] = rate_ref
        state[2] = 1.0
        state[3] = foot - (wl * foot_ref[k, 0] + wr * foot_ref[k, 1])
    raw = (rel - state[0]) / dt
    state[1] = g[5] * state[1] + (1.0 - g[5]) * raw
    state[0] = rel
    e_x = rel - rel_ref
    e_v = state[1] - rate_ref
    e_p = qpos[idx[6]] - pitch_ref[k]
    e_w = qvel[idx[7]] - pitch_rate_ref[k]
    lim_a = g[4]
    u_ankle = -(g[0] * e_x + g[1] * e_v)
    u_hip = -(g[2] * e_p + g[3] * e_w)
    # the pelvis-path strategy: the commanded pelvis position change -(K_s e + D_s e' + I_s int e dt) (m, m),
    # low-passed with POSE_FILTER_S (exact discretisation of the first-order lag: the same filter at any body step);
    # e in x from the odometry's origin state[3] (where the feet stood at the first call; module docstring)
    # x and z only: the pitch is the hip strategy's (fed back through the hips as well, K_s = 1.5 on the pitch made
    # the stand-up ring at 52 Hz); the legs move the pelvis without turning it
    for i in range(2):
        e = qpos[idx[10 + i]] - pose_ref[k, i] - (state[3] if i == 0 else 0.0)
        state[6 + i] = min(max(state[6 + i] + g[9] * e * dt, -g[10]), g[10])
        raw = -(g[6] * e + g[7] * (qvel[idx[13 + i]] - pose_rate_ref[k, i]) + state[6 + i])
        state[4 + i] = g[8] * state[4 + i] + (1.0 - g[8]) * raw
    dp0 = state[4]
    dp1 = state[5]
    n = ref_lengths.shape[0]
    for side in range(2):
        w = share[k, side]
        P = pose_inv[k, side]
        # every leg on the floor moves the pelvis by the whole command (the legs of a double support in parallel):
        # weight 1 from a share of 1/2 up, blended to 0 with the share as the foot leaves the floor
        wp = min(2.0 * w, 1.0)
        dqh = wp * (P[0, 0] * dp0 + P[0, 1] * dp1)  # the pitch column unused: the pelvis moved, not turned
        dqk = wp * (P[1, 0] * dp0 + P[1, 1] * dp1)
        dqa = wp * (P[2, 0] * dp0 + P[2, 1] * dp1)
        da = min(max(w * u_ankle + dqa, -lim_a), lim_a)
        # the swing hip turns the thigh's world pitch (pelvis pitch - hip) back toward the plan's by the share
        # g[11] of the pitch error: weight 1 - wp, 1 in the air, 0 from a share of 1/2 up (a double support)
        dh = min(max(w * u_hip + dqh + (1.0 - wp) * g[11] * e_p, -lim_a), lim_a)
        dk = min(max(dqk, -lim_a), lim_a)
        for c, dq in ((idx[side], da), (idx[2 + side], dh), (idx[8 + side], dk)):
            for row in (k, k + 1):
                if row < n:
                    v = lengths0[row, c] + arms[row, c] * dq
                    ref_lengths[row, c] = min(max(v, lim[c, 0]), lim[c, 1])
