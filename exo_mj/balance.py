"""A dynamically consistent walk: the gait table's hips and knees, the ankles from exact contact closure, and the
pelvis pitch chosen so that the zero-moment point (ZMP) of the whole multibody motion stays inside the support.

Why not the kinematic fit of :func:`exo_mj.motion.solve_walk`: its least-squares ankle corrections leave the double
support open by up to 13 mm (the trailing toe slides against the leading heel) and the stance sole 5 mm off flat,
and it checks the centre of pressure with the cart-table point mass only. With stiff position servos the open loop
is fought by the contacts (a foot unloads, the body bounces) and the world spring had to carry the difference.

Here the walk is solved per half cycle (left heel strike at phase 0, the right leg the same half a cycle later):

* single support (FOOT_FLAT <= phase < 0.5): the stance ankle keeps the left sole flat, exactly
  (foot pitch = pitch - hip + knee - ankle = 0, the hinge signs of models/exo.xml); the swing ankle is the gait
  table's plus a smooth offset (n_swing knots) that starts at toe-off with the double support's angle and rate;
* double support (0 <= phase < FOOT_FLAT): the leading foot rolls on its heel (the heel rocker), its pitch
  prescribed as beta0 (1 - s)^2 (1 + c s), s = phase / FOOT_FLAT: monotone from its landing pitch beta0 to flat,
  with zero rate at foot flat (no toe through the floor, no slap); the trailing toe is pinned on the floor a step
  s0 behind the leading heel: the trailing ankle and knee by Newton's method on the closure (2 equations,
  2 unknowns) at each sample, so the pelvis pitch stays a smooth free function; the trailing knee's departure from
  the table (a few degrees) fades out over the first 15 % of the cycle of its swing;
* the step s0 is where the single support's end puts the swing heel (so the landing heel is exactly where the
  double support starts it, and the reference has no jump at the heel strike);
* the free functions, the pelvis pitch (a periodic spline, n_pitch knots per half cycle), the swing ankle offset
  and the rocker shape c, are chosen by least squares so that the multibody ZMP
  p = [sum m x (z'' + g) - sum m z x'' - sum I_yy theta''] / sum m (z'' + g)
  (every body's centre of mass and rotational inertia; Vukobratovic and Borovac 2004, docs/sources.md#balance-planning)
  stays ``zmp_margin`` inside the support (the stance sole; between trailing toe and leading heel in double
  support), the trailing foot is flat when the heel lands, the swing foot clears the floor, the ankle rates are
  continuous across heel strike and within ``max_ankle_rate``, the ankles inside their joint range, the pelvis
  pitch near ``pitch_nominal`` and smooth, and the walk's start posture (mid-stance, ``start_phase``) stands by
  itself (centre of mass ``start_margin`` inside the stance sole).

This replaces the cart-table preview control of Kajita et al. (2003) by its periodic equivalent: the same ZMP
condition, solved as a boundary-value problem over the periodic gait on the full multibody model rather than by
the causal preview filter on the cart-table (which needs the feet as a free choice; here the gait table fixes them).

Units: SI (m, rad, s).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from exo_mj import motion

GRAVITY = 9.81
#: the stance heel-off's start (fraction of the cycle; D: a choice, docs/sources.md#gait-events places the heel-off
#: between foot flat and toe-off but gives no instant; the heel-off itself is an option, [motion] heel_off)
HEEL_OFF_START = 0.40


def _inertia_yy(model):
    """(nb,) rotational inertia about the world y axis of each body (kg m^2; invariant under pitch)."""
    out = np.zeros(model.nbody)
    for b in range(model.nbody):
        w, x, y, z = model.body_iquat[b]
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        out[b] = (R @ np.diag(model.body_inertia[b]) @ R.T)[1, 1]
    return out


class _Kin:
    """Sagittal kinematics of the model for the planner (root x = z = 0), on top of motion._Planar."""

    def __init__(self, model, arm_swing, elbow):
        self.model = model
        self.pl = motion._Planar(model)
        self.arm_swing, self.elbow = arm_swing, elbow
        adr = motion._joint_adr
        self.adr = {(s, j): adr(model, f"{s}_{j}") for s in ("left", "right") for j in ("hip", "knee", "ankle")}
        self.pitch = adr(model, "root_pitch")
        self.Iyy = _inertia_yy(model)
        self.sp = motion.gait_splines()

    def angles(self, phase, pitch):
        """qpos (k, nq) at left-leg phases ``phase`` with the gait table's ankles and the given pitch (k,)."""
        q = motion.walk_angles(self.model, phase, lambda ph: np.zeros_like(ph), lambda ph: np.zeros_like(ph),
                               self.arm_swing, self.elbow)
        q[:, self.pitch] = pitch
        return q

    def flat_ankle(self, q, side):
        """The ankle angle (k,) that puts the sole of ``side`` flat (foot pitch 0) in configuration q."""
        return q[:, self.pitch] - q[:, self.adr[side, "hip"]] + q[:, self.adr[side, "knee"]]

    def corners(self, q):
        """(left heel, left toe, right heel, right toe), each (k, 2), relative to the pelvis origin (the leg chains
        pelvis - thigh - shank - foot only: the same frames as motion._Planar.frames, ~4x cheaper)."""
        pl = self.pl
        p = q[:, self.pitch]
        out = []
        for foot_body, heel, toe in pl.foot_geom:
            chain = []
            b = foot_body
            while b != pl.pelvis:
                chain.append(b)
                b = pl.parent[b]
            ang = p
            pos = 0.0
            for b in reversed(chain):
                pos = pos + motion._rot(ang, pl.pos[b])
                ang = ang + pl.sign[b] * q[:, pl.jnt[b]]
            out += [pos + motion._rot(ang, heel), pos + motion._rot(ang, toe)]
        return tuple(out)

    def close_double_support(self, q, s0, iters=16, unknowns=("left_ankle", "right_ankle"), beta=None):
        """Pin the left heel and the right toe a step apart, left heel - right toe = (s0, 0), by Newton's method on
        the two ``unknowns`` (qpos of the left / right ankle or the root pitch, in place in q). With ``beta`` (k,)
        the left (leading) ankle follows the pitch so that the left foot pitch is beta (rad, < 0 toe up). Returns
        the residual (m)."""
        a = [self.pitch if u == "pitch" else self.adr[tuple(u.split("_"))] for u in unknowns]
        aL = self.adr["left", "ankle"]
        eps = 1e-6

        def res(qq):
            if beta is not None:
                qq[:, aL] = self.flat_ankle(qq, "left") - beta
            lh, _, _, rt = self.corners(qq)
            return np.stack([lh[:, 0] - rt[:, 0] - s0, lh[:, 1] - rt[:, 1]], axis=1)

        for _ in range(iters):
            r = res(q)
            J = np.empty((len(q), 2, 2))
            for c, ac in enumerate(a):
                qq = q.copy()
                qq[:, ac] += eps
                J[:, :, c] = (res(qq) - r) / eps
            dx = np.clip(np.linalg.solve(J, -r[:, :, None])[:, :, 0], -0.1, 0.1)  # rad: damped far from the root
            q[:, a[0]] += dx[:, 0]
            q[:, a[1]] += dx[:, 1]
        return np.hypot(*res(q).T)

    def bodies(self, q):
        """Link pitch (k, nb) and centre-of-mass position (k, nb, 2) of every body (root x = z = 0)."""
        ang, pos = self.pl.frames(q)
        return ang, pos + motion._rot(ang, self.pl.ipos)


def multibody_zmp(mass, Iyy, com, ang, dt, shift=None):
    """ZMP x (k,) of a motion sampled every dt (s): body centres of mass com (k, nb, 2) (world x, z), link pitches
    ang (k, nb), masses (nb,) and inertias about y (nb,) (docs/sources.md#zmp, the multibody form):

        p = [d/dt (sum m (x z' - z x') - sum I theta') + g sum m x] / (sum m z'' + g sum m).

    ``shift`` (m): the motion is periodic, repeating after k samples displaced by ``shift`` in x, and the rates are
    central differences across the ends; None: an open motion, one-sided differences at its ends."""
    if shift is None:
        x, z = com[:, :, 0], com[:, :, 1]
        v = np.gradient(com, dt, axis=0)
        w = np.gradient(ang, dt, axis=0)
        K = np.einsum("b,kb->k", mass, x * v[:, :, 1] - z * v[:, :, 0]) - w @ Iyy
        Kd = np.gradient(K, dt)
        zdd = np.gradient(np.gradient(z @ mass, dt), dt)
    else:
        sh = np.array([shift, 0.0])
        ext = np.concatenate([com[-2:] - sh, com, com[:2] + sh])
        v = (ext[2:] - ext[:-2]) / (2 * dt)  # (k + 2, nb, 2), centred on samples -1 .. k
        aext = np.concatenate([ang[-2:], ang, ang[:2]])
        w = (aext[2:] - aext[:-2]) / (2 * dt)
        x, z = ext[1:-1, :, 0], ext[1:-1, :, 1]
        K = np.einsum("b,kb->k", mass, x * v[:, :, 1] - z * v[:, :, 0]) - w @ Iyy
        Kd = (K[2:] - K[:-2]) / (2 * dt)
        # d2/dt2 sum m z (kg m / s2) by the same difference of a difference as Kd, so that a mass heaving at fixed
        # x has its ZMP at x to round-off
        zdd = (v[2:, :, 1] - v[:-2, :, 1]) @ mass / (2 * dt)
    return (Kd + GRAVITY * (com[:, :, 0] @ mass)) / (zdd + GRAVITY * mass.sum())


def _full_cycle(kin, model, q_half, n, heel_off=None):
    """Body centres of mass and pitches over one whole cycle in world coordinates (left heel at x = 0 first), from
    the first half cycle ``q_half`` (n, nq) and its mirror image (right leads); ``heel_off`` (n,) bool: the samples
    where the stance foot pivots on its toe (the toe held where the flat foot had it). Returns (com, ang, feet,
    step)."""
    q2 = q_half.copy()
    for j in ("hip", "knee", "ankle"):
        q2[:, kin.adr["left", j]], q2[:, kin.adr["right", j]] = (q_half[:, kin.adr["right", j]],
                                                                  q_half[:, kin.adr["left", j]])
    for j in ("shoulder", "elbow"):
        a, b = motion._joint_adr(model, f"left_{j}"), motion._joint_adr(model, f"right_{j}")
        q2[:, a], q2[:, b] = q_half[:, b], q_half[:, a].copy()
    qa = np.concatenate([q_half, q2])
    lh, lt, rh, rt = kin.corners(qa)
    ang, com = kin.bodies(qa)
    step = lh[0, 0] - rh[0, 0]  # heel to heel at the left heel strike
    if heel_off is not None and heel_off.any():  # the trailing heel is up there: heel to heel of the flat feet
        step = lh[0, 0] - rt[0, 0] + np.hypot(*(lt[0] - lh[0]))
    origin = np.where(np.arange(2 * n)[:, None] < n, -lh, np.array([step, 0.0]) - rh)
    if heel_off is not None and heel_off.any():
        ho = np.concatenate([heel_off, heel_off])[:, None]
        foot_len = np.hypot(*(lt[0] - lh[0]))  # heel to toe of the rigid foot (m)
        toe_origin = np.where(np.arange(2 * n)[:, None] < n, np.array([foot_len, 0.0]) - lt,
                              np.array([step + foot_len, 0.0]) - rt)
        origin = np.where(ho, toe_origin, origin)
    com = com + origin[:, None, :]
    feet = [c + origin for c in (lh, lt, rh, rt)]
    return com, ang, feet, step


def _support_bounds(ds, wlh, wlt, wrt, n, heel_off=None, margin=0.0):
    """The support's rear and front edge (m, world x) over the first half cycle: trailing right toe to leading
    left heel in double support (``ds``), the left sole in single support; in the stance heel-off (``heel_off``
    (n,) bool) the toe line alone, widened by ``margin`` each side so that the planner's margin targets it."""
    lo, hi = np.where(ds, wrt[:n, 0], wlh[:n, 0]), np.where(ds, wlh[:n, 0], wlt[:n, 0])
    if heel_off is not None and heel_off.any():
        lo, hi = np.where(heel_off, wlt[:n, 0] - margin, lo), np.where(heel_off, wlt[:n, 0] + margin, hi)
    return lo, hi


def _heel_off_profile(phases, heel_off, start):
    """The stance foot's heel-off pitch (k,) (rad, > 0 heel up) at half-cycle phases: heel_off s^2,
    s = (phase - start) / (0.5 - start) clipped to [0, 1] (zero rate at its start, heel_off at the heel strike)."""
    return heel_off * np.clip((phases - start) / (0.5 - start), 0.0, 1.0) ** 2


def _half_cycle_model(kin, FF, n_pitch, n_swing, d_ph=1e-4, knee_fade=0.15, heel_off=0.0,
                      heel_off_start=HEEL_OFF_START):
    """The planner's walk over the half cycle as a function of its unknowns u (:func:`plan_walk`): returns
    ``half_cycle(u, phases)`` -> (q (k, nq), closure residual (k,), leading foot pitch at heel strike (rad), trailing
    knee's departure from the table at heel strike (rad)) and ``table(joint, ph, nu=0)`` (the gait table, rad).
    FF: foot flat = trailing toe-off (fraction of the cycle); d_ph: the phase step of the one-sided slopes at the
    events; knee_fade: fraction of the cycle over which the trailing knee's departure fades out in the swing;
    heel_off (rad, > 0): the stance heel-off in terminal stance (:func:`_heel_off_profile` from ``heel_off_start``;
    the stance foot pivots on its toe), its pitch at the heel strike u's last entry; 0: the stance sole flat to the
    end of the single support. The step follows from the landing: ``half_cycle.s0(u)``."""
    kp = np.arange(n_pitch) * 0.5 / n_pitch
    swing_lo, swing_hi = 0.5 + FF, 1.0
    ks = swing_lo + (np.arange(n_swing) + 1) * (swing_hi - swing_lo) / (n_swing + 1)
    aL, aR, kR = kin.adr["left", "ankle"], kin.adr["right", "ankle"], kin.adr["right", "knee"]

    def table(joint, ph, nu=0):
        """The gait table's angle of ``joint`` (rad) at leg phases ph (its slope per unit phase with nu = 1)."""
        return kin.sp[joint](ph, nu)

    def sp_ank(ph, nu=0):
        return table("ankle", ph, nu)


    def double_support(u, phases):
        """q (k, nq) in double support at half-cycle phases in [0, FF] (module docstring), the closure residual,
        the leading foot's pitch at heel strike and the trailing knee's departure from the table there (rad)."""
        c, s0 = u[n_pitch + n_swing], s0_of(u)
        pf = motion._periodic(kp, u[:n_pitch], 0.5)
        q = kin.angles(phases, pf(phases))
        q[:, aR] = kin.flat_ankle(q, "right")
        q0 = kin.angles(np.zeros(1), pf(np.zeros(1)))  # heel strike: the leading ankle the table's
        q0[:, aR] = kin.flat_ankle(q0, "right")
        k_table0 = q0[0, kR]
        kin.close_double_support(q0, s0, unknowns=("right_ankle", "right_knee"))
        beta0 = kin.flat_ankle(q0, "left")[0] - q0[0, aL]  # the leading foot's pitch at heel strike (< 0: toe up)
        s = np.clip(phases / FF, 0.0, 1.0)
        beta = beta0 * (1 - s) ** 2 * (1 + c * s)  # heel rocker: monotone to flat, flat with zero rate at FF
        res = kin.close_double_support(q, s0, unknowns=("right_ankle", "right_knee"), beta=beta)
        return q, res, beta0, q0[0, kR] - k_table0

    def events(u):
        """Trailing ankle and knee departure (value, slope per unit phase) at foot flat (FF)."""
        ph = np.array([FF - d_ph, FF])
        q = double_support(u, ph)[0]
        a, k = q[:, aR], q[:, kR] - table("knee", ph + 0.5)
        return (a[1], (a[1] - a[0]) / d_ph), (k[1], (k[1] - k[0]) / d_ph)

    def splines(u):
        """The swing ankle offset (leg phase 0.5 + FF..1) clamped to the double support's value and slope at
        toe-off; the trailing knee's departure, faded out over ``knee_fade`` from toe-off (cubic Hermite)."""
        (af, daf), (kf, dkf) = events(u)
        off0 = af - sp_ank(swing_lo)
        doff0 = daf - sp_ank(swing_lo, 1)
        swing = CubicSpline(np.concatenate([[swing_lo], ks, [swing_hi]]),
                            np.concatenate([[off0], u[n_pitch:n_pitch + n_swing], [0.0]]),
                            bc_type=((1, doff0), (2, 0.0)))
        knee = CubicSpline([swing_lo, swing_lo + knee_fade], [kf, 0.0], bc_type=((1, dkf), (1, 0.0)))
        return swing, lambda ph: np.where(ph < swing_lo + knee_fade, knee(np.minimum(ph, swing_lo + knee_fade)), 0.0)

    def half_cycle(u, phases):
        """q (k, nq) over half-cycle phases [0, 0.5), the double-support closure residual (k,), the leading foot's
        pitch and the trailing knee's departure at heel strike."""
        swing, knee = splines(u)
        d = phases < FF - 1e-12
        q = kin.angles(phases, motion._periodic(kp, u[:n_pitch], 0.5)(phases))
        phR = (phases + 0.5) % 1.0
        phR = np.where(phR < 1e-12, 1.0, phR)
        q[:, aL] = kin.flat_ankle(q, "left")
        if heel_off:  # terminal stance: the stance ankle plantarflexes, the foot pivots on its toe
            q[:, aL] -= _heel_off_profile(phases, u[-1], heel_off_start)
        q[:, aR] = sp_ank(phR) + swing(np.clip(phR, swing_lo, 1.0))
        q[:, kR] += knee(np.clip(phR, swing_lo, 1.0))
        res = np.zeros(len(phases))
        qd, res_d, beta0, kdev0 = double_support(u, phases[d] if d.any() else np.zeros(1))
        if d.any():
            q[d] = qd
            res[d] = res_d
        return q, res, beta0, kdev0

    def s0_of(u):
        """The step s0 (m): where the single support's end puts the swing heel ahead of the stance toe (the swing
        ankle and knee are the table's there), so that the landing heel is exactly where the double support starts
        it (no jump of the reference at the heel strike)."""
        ph = np.array([0.5 - 1e-9])
        q = kin.angles(ph, motion._periodic(kp, u[:n_pitch], 0.5)(ph))
        q[:, aL] = kin.flat_ankle(q, "left")
        if heel_off:
            q[:, aL] -= _heel_off_profile(ph, u[-1], heel_off_start)
        _, lt, rh, _ = kin.corners(q)
        return rh[0, 0] - lt[0, 0]

    half_cycle.s0 = s0_of
    return half_cycle, table


def plan_walk(model, stride_time=1.8, n=60, n_pitch=10, n_swing=6, pitch_nominal=0.08, zmp_margin=0.03,
              clearance=motion.SWING_CLEARANCE, arm_swing=0.3, elbow=0.35, max_nfev=60, max_ankle_rate=3.0,
              foot_flat=motion.FOOT_FLAT, start_phase=0.3, start_margin=0.08, u0=None, heel_off=0.0,
              heel_off_start=HEEL_OFF_START, export="periodic"):
    """Solve the dynamically consistent walk (module docstring). Returns a :class:`exo_mj.motion.WalkSolution`
    (pitch(phase) period 0.5, ankle_offset(leg phase) period 1) whose ``info`` holds the step, the closure
    residuals, the planned ZMP margins (m), the largest planned ankle rate (rad/s) and knee departure (deg).

    Unknowns u: the pelvis pitch at ``n_pitch`` knots per half cycle (rad), the swing ankle offset at ``n_swing``
    knots (rad) and the shape c of the heel rocker (the step s0 follows from the landing: ``half_cycle.s0(u)``);
    ``u0`` a warm start (with max_nfev = 0: the plan at u0, no solve). ankle_offset(leg phase) is (k, 2): the
    ankle's and the knee's departure from the gait table (rad). ``heel_off`` (rad, 0: off): the stance heel-off in
    terminal stance from ``heel_off_start`` (fraction of the cycle; :func:`_heel_off_profile`): the stance foot
    pivots on its toe, the ZMP is held at the toe there, the trailing foot lands the double support with that
    pitch, the swing foot's clearance and landing are measured from the toe's floor level; u gains a last entry,
    the heel-off's pitch at the heel strike (near ``heel_off``), and the departure is exported in two pieces
    (:func:`_piecewise_offset`). ``export``: "periodic" (one periodic spline through the fine samples) or
    "piecewise" (:func:`_piecewise_offset`, always with the heel-off)."""
    kin = _Kin(model, arm_swing, elbow)
    FF = foot_flat  # foot flat of the leading foot = toe-off of the trailing one (fraction of the cycle)
    half = np.arange(n) / (2 * n)  # [0, 0.5)
    ds = half < FF - 1e-12
    ss = ~ds
    dtp = stride_time / (2 * n)
    aL, aR, P, kR = kin.adr["left", "ankle"], kin.adr["right", "ankle"], kin.pitch, kin.adr["right", "knee"]
    ankle_lo, ankle_hi = model.jnt_range[model.joint("left_ankle").id] + np.array([0.03, -0.03])
    half_cycle, table = _half_cycle_model(kin, FF, n_pitch, n_swing, heel_off=heel_off, heel_off_start=heel_off_start)
    ho = (half >= heel_off_start) if heel_off else np.zeros(n, bool)  # samples of the heel-off (the toe carries)
    # the reference's pelvis at the heel strike is set by the landing: a miss is a jump of it (at 300, session 13's
    # weight without the heel-off, the heel landed 0.6 mm short and low: the pelvis rate spiked by 0.2 m/s)
    w_land = 3000.0
    mass = kin.pl.mass
    clear = clearance * np.sin(np.pi * np.clip((half - FF) / (0.5 - FF), 0, 1)) ** 0.5

    def evaluate(u):
        q, res, beta0, kdev0 = half_cycle(u, half)
        lh, lt, rh, rt = kin.corners(q)
        ankle = np.concatenate([q[:, aL], q[:, aR]])  # the leg's whole cycle: left over [0, 0.5), right after
        return q, lh, lt, rh, rt, ankle, beta0, kdev0

    def residual(u):
        q, lh, lt, rh, rt, ankle, beta0, kdev0 = evaluate(u)
        r = []
        # heel strike: the trailing foot still flat (its heel down) and its knee the table's when the heel lands
        foot_len = np.hypot(*(rt[0] - rh[0]))
        psi_hs = u[-1] if heel_off else 0.0  # the trailing foot's pitch: the heel-off's at the heel strike
        r.append([w_land * (rh[0, 1] - rt[0, 1] - foot_len * np.sin(psi_hs)), w_land / 10 * kdev0])
        # ... and the swing heel of the single support's end is where the double support puts it: on the floor,
        # s0 ahead of the stance toe (no early landing, no jump at the event)
        elh, elt, erh, _ = kin.corners(half_cycle(u, np.array([0.5 - 1e-9]))[0])
        efloor = elt if heel_off else elh  # the stance foot's floor level: its toe in heel-off
        r.append([w_land * (erh[0, 1] - efloor[0, 1])])
        # the leading foot lands toe up (at least 5 deg), trailing heel above its toe in double support
        r.append([100 * min(-beta0 - np.radians(5.0), 0.0)])
        r.append(100 * np.minimum(rh[ds, 1] - rt[ds, 1], 0))
        # swing foot clear of the floor in single support
        floor = np.where(ho, lt[:, 1], lh[:, 1])  # the stance foot's lowest corner
        r.append(300 * np.minimum(np.minimum(rh[ss, 1], rt[ss, 1]) - floor[ss] - clear[ss], 0))
        # ankle rates continuous across heel strike (the leading and the trailing ankle; rad per sample)
        for i in (0, n):
            a = np.roll(ankle, -i)
            r.append([3.0 * ((a[1] - a[0]) - (a[-1] - a[-2]))])
        # the ankles inside their joint range (models/exo.xml), 0.03 rad clear of its ends
        r.append(100 * np.maximum(ankle - ankle_hi, 0))
        r.append(100 * np.maximum(ankle_lo - ankle, 0))
        # ankle rate within what the drive can follow (rad/s)
        rate = np.diff(np.append(ankle, ankle[0])) / dtp
        r.append(3.0 * np.maximum(np.abs(rate) - max_ankle_rate, 0))
        # a smooth swing ankle: its acceleration (rad/s^2) over the swing (the right leg's [0.5 + FF, 1))
        sw = np.concatenate([ankle[n - 1:], ankle[:1]])[np.arange(n + 2) >= int(np.ceil(FF * 2 * n))]
        r.append(0.03 * (sw[2:] - 2 * sw[1:-1] + sw[:-2]) / dtp**2)
        # a smooth trunk: the pelvis pitch acceleration (rad/s^2) over the whole half cycle
        p = np.concatenate([q[-1:, P], q[:, P], q[:1, P]])
        r.append(0.05 * (p[2:] - 2 * p[1:-1] + p[:-2]) / dtp**2)
        # ZMP inside the support with a margin; the support carries at least half the weight (no near fall)
        com, ang, (wlh, wlt, wrh, wrt), step = _full_cycle(kin, model, q, n, ho)
        zc = com[:, :, 1] @ mass / mass.sum()
        zdd = (np.roll(zc, -1) - 2 * zc + np.roll(zc, 1)) / dtp**2
        r.append(30 * np.minimum(zdd / GRAVITY + 0.5, 0))
        zmp = multibody_zmp(mass, kin.Iyy, com, ang, dtp, 2 * step)[:n]
        lo, hi = _support_bounds(ds, wlh, wlt, wrt, n, ho, zmp_margin)
        # the walk starts from rest at ``start_phase`` (motion.start_phase): the centre of mass over the stance
        # sole there, ``start_margin`` inside its edges (it stands by itself)
        i0 = int(round(start_phase * 2 * n)) % n
        xc = com[i0, :, 0] @ mass / mass.sum()
        r.append([300 * min(xc - lo[i0] - start_margin, 0.0), 300 * min(hi[i0] - start_margin - xc, 0.0)])
        lo = lo + zmp_margin
        hi = hi - zmp_margin
        r.append(30 * np.minimum(zmp - lo, 0))
        r.append(30 * np.minimum(hi - zmp, 0))
        r.append(1.0 * (zmp - 0.5 * (lo + hi)))
        # regularisation: pitch near nominal, swing ankle near the table, the trailing knee near the table
        r.append(10.0 * (u[:n_pitch] - pitch_nominal))
        r.append(3.0 * u[n_pitch:n_pitch + n_swing])
        r.append(3.0 * (q[ds, kR] - table("knee", half[ds] + 0.5)))
        if heel_off:  # the heel-off's pitch near the one asked for
            r.append([10.0 * (u[-1] - heel_off)])
        return np.concatenate([np.atleast_1d(np.asarray(x, float)) for x in r])

    if u0 is None:
        u0 = np.concatenate([np.full(n_pitch, pitch_nominal), np.zeros(n_swing), [0.0], [heel_off] if heel_off else []])
    sol = _least_squares(residual, np.asarray(u0, float), max_nfev)
    return _solved_plan(kin, model, sol, evaluate, half_cycle, table, (n, n_pitch, n_swing), (ds, ss, ho), dtp,
                        heel_off, heel_off_start, export)


def _solved_plan(kin, model, sol, evaluate, half_cycle, table, sizes, masks, dtp, heel_off, heel_off_start, export):
    """The :class:`exo_mj.motion.WalkSolution` of the least-squares result ``sol`` (:func:`plan_walk`, whose
    ``evaluate`` and ``half_cycle`` model it was): the exported pitch and departure splines and the plan's record.
    sizes: (n, n_pitch, n_swing); masks: the half cycle's double-support, single-support and heel-off samples."""
    (n, n_pitch, n_swing), (ds, ss, ho) = sizes, masks
    u = sol.x
    q, lh, lt, rh, rt, ankle, beta0, kdev0 = evaluate(u)
    pf = motion._periodic(np.arange(n_pitch) * 0.5 / n_pitch, u[:n_pitch], 0.5)
    offset, dev, res_f = _exported_offset(kin, half_cycle, table, u, n, heel_off or export == "piecewise")
    margin, step = _planned_zmp_margin(kin, model, q, n, ds, ho, dtp)
    rate = np.diff(np.append(ankle, ankle[0])) / dtp
    info = dict(cost=float(sol.cost), nfev=int(sol.nfev), message=sol.message, step=float(step),
                ds_closure_mm=float(res_f.max() * 1e3),
                flat_mm=float(np.abs(lh[ss & ~ho, 1] - lt[ss & ~ho, 1]).max() * 1e3),
                zmp_min_margin_m=float(margin.min()), zmp_margin_ds_m=float(margin[ds].min()),
                zmp_margin_ss_m=float(margin[ss].min()), s0=float(half_cycle.s0(u)),
                rocker_c=float(u[n_pitch + n_swing]),
                heel_strike_foot_pitch_deg=float(np.degrees(beta0)), max_ankle_rate=float(np.abs(rate).max()),
                max_knee_departure_deg=float(np.degrees(np.abs(dev[:, 1]).max())),
                heel_off=float(u[-1] if heel_off else 0.0),
                heel_off_asked=float(heel_off), heel_off_start=float(heel_off_start),
                export="piecewise" if heel_off or export == "piecewise" else "periodic", u=[float(x) for x in u])
    return motion.WalkSolution(pf, offset, info)


def _planned_zmp_margin(kin, model, q, n, ds, ho, dtp):
    """(margin (n,) m, step m): the planned ZMP's distance to the support's nearer edge over the half cycle (the
    double-support polygon in ``ds``, the stance sole else; in the heel-off samples ``ho`` the toe line carries
    alone, and the margin there is the ZMP's distance to it, negative off it)."""
    mass = kin.pl.mass
    com, ang, (wlh, wlt, wrh, wrt), step = _full_cycle(kin, model, q, n, ho)
    zmp = multibody_zmp(mass, kin.Iyy, com, ang, dtp, 2 * step)[:n]
    lo, hi = _support_bounds(ds, wlh, wlt, wrt, n)
    lo = np.where(ho, wlt[:n, 0], lo)
    return np.minimum(zmp - lo, hi - zmp), step


def _least_squares(residual, u0, max_nfev):
    """scipy's least_squares on the plan's residual from u0; with max_nfev = 0 no solve: the plan at u0 (to export
    a solved u again), with its cost."""
    from scipy.optimize import least_squares

    if max_nfev == 0:
        r0 = residual(u0)
        return type("Fixed", (), dict(x=u0, cost=float(0.5 * r0 @ r0), nfev=0, message="u0"))
    return least_squares(residual, u0, method="trf", x_scale=np.full(u0.size, 0.05), ftol=1e-10, xtol=1e-10,
                         max_nfev=max_nfev)


def _exported_offset(kin, half_cycle, table, u, n, piecewise):
    """The exported departure from the gait table over the leg's cycle: (spline of leg phase -> (ankle, knee) rad,
    the samples dev (8n, 2) rad, the closure residuals of the fine half cycle). Sampled 4x finer than the solve's
    n per half cycle (the closure between the samples); one periodic spline, or two pieces (:func:`_piecewise_offset`:
    the ankles' kink at the heel strikes, no ringing)."""
    qf, res_f, _, _ = half_cycle(u, np.arange(4 * n) / (8 * n))
    leg_phase = np.arange(8 * n) / (8 * n)
    ank_f = np.concatenate([qf[:, kin.adr["left", "ankle"]], qf[:, kin.adr["right", "ankle"]]])
    knee_f = np.concatenate([qf[:, kin.adr["left", "knee"]], qf[:, kin.adr["right", "knee"]]])
    dev = np.stack([ank_f - table("ankle", leg_phase), knee_f - table("knee", leg_phase)], axis=1)
    if piecewise:
        return _piecewise_offset(dev, leg_phase, 4 * n), dev, res_f
    return CubicSpline(np.append(leg_phase, 1.0), np.vstack([dev, dev[:1]]), bc_type="periodic"), dev, res_f


def _piecewise_offset(dev, leg_phase, m):
    """The exported departure from the gait table (ankle, knee; rad) as two cubic splines, leg phases [0, 0.5] and
    [0.5, 1] (not-a-knot), each through its own samples and ending on the other's first one: continuous in value,
    free in slope at the heel strikes. The stance ankle's heel-off rate and the trailing ankle of the closure differ
    there (so do the swing ankle's and the rocker's), and a periodic spline across that kink rang over its last fine
    interval (the reference pelvis x rate dipped to -0.5 m/s within 4 ms of each heel strike); ending each piece on
    its own one-sided value instead left the landing's residual (0.4-0.5 mm) as a jump of the reference pelvis within
    one body step. Evaluates like a periodic spline (period 1)."""
    pieces = [CubicSpline(np.append(leg_phase[:m], 0.5), np.vstack([dev[:m], dev[m:m + 1]])),
              CubicSpline(np.append(leg_phase[m:], 1.0), np.vstack([dev[m:], dev[:1]]))]
    return CubicSpline.construct_fast(np.concatenate([p.c for p in pieces], axis=1),
                                      np.concatenate([pieces[0].x, pieces[1].x[1:]]), "periodic", 0)


#: solved plans shipped with the repository (the default walk's), named like solve-cache entries: a file is used
#: only for the very key it was solved for (model, arguments, solver code), so an edit never reads a stale plan
SHIPPED = Path(__file__).resolve().parent.parent / "models" / "solves"


def _inputs(model, stride_time, arm_swing, elbow, heel_off=0.0, export="periodic"):
    from exo_mj import solve_cache

    inputs = {"model": solve_cache.model_digest(model), "stride_time": stride_time, "arm_swing": arm_swing,
              "elbow": elbow, "code": hashlib.sha256(Path(__file__).read_bytes()).hexdigest()}
    if heel_off:  # (absent when off: the key of a plan without heel-off has the former fields only)
        inputs["heel_off"] = heel_off
    if export != "periodic":
        inputs["export"] = export
    return inputs


def shipped_path(model, stride_time, arm_swing=0.3, elbow=0.35, heel_off=0.0, export="periodic"):
    """Where the shipped plan of these inputs lives (it may not exist). Its key leaves out the numpy and scipy
    versions (a shipped plan is the walk's data, as the gait table is: another release's round-off does not make it
    stale); an edit of the planner's code does (:mod:`exo_mj.shipped_plans` re-keys the shipped plans)."""
    from exo_mj import solve_cache

    key = solve_cache.solve_key("walk_zmp", _inputs(model, stride_time, arm_swing, elbow, heel_off, export),
                                library_versions=False)
    return SHIPPED / f"walk_zmp-{key[:40]}.npz"


def planned_walk(model, stride_time, arm_swing=0.3, elbow=0.35, heel_off=0.0, export="periodic"):
    """:func:`plan_walk` from the shipped plan of the same key, else through the on-disk solve cache
    (exo_mj.solve_cache; the key includes this file's code). The solve takes about a minute."""
    from exo_mj import solve_cache

    shipped = shipped_path(model, stride_time, arm_swing, elbow, heel_off, export)
    if shipped.is_file():
        with np.load(shipped, allow_pickle=False) as z:
            return solve_cache._decode_walk({k: z[k] for k in z.files})
    return solve_cache.cached("walk_zmp", _inputs(model, stride_time, arm_swing, elbow, heel_off, export),
                              lambda: plan_walk(model, stride_time, arm_swing=arm_swing, elbow=elbow,
                                                heel_off=heel_off, export=export),
                              solve_cache._encode_walk, solve_cache._decode_walk)
