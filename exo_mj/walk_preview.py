"""The walk planned by preview control of the zero-moment point (ZMP) on the cart-table model (Kajita et al. 2003,
docs/sources.md#balance-planning), the legs' joint angles then by planar inverse kinematics.

``[motion] walk_plan = "preview"``. Where the ``zmp`` plan (exo_mj.balance) keeps the gait table's hips and knees
and searches pelvis pitch, swing ankle, rocker and step for a ZMP inside the support (which that centre-of-mass
path cannot give, docs/balance.md#where-the-spring-pulls), here the order is the pattern generator's:

1. **the feet** (:func:`foot_poses`), each a rigid box sole, in its own gait phase phi (heel strike at 0):
   heel rocker 0 <= phi < FOOT_FLAT (pitch beta0 (1 - S(s)), S the quintic smoothstep, the heel pinned on the
   floor), flat to ``heel_off``, toe rocker to TOE_OFF (the toe pinned), swing to the next heel strike 2 steps
   ahead, landing at rest (the heel's path and pitch by S); the stance and the landing are the plan's, the toe
   rocker's pitch and the swing in between come from the legs (step 4);
2. **the reference ZMP** (:func:`reference_zmp`), piecewise linear in the leading foot's phase: ``zmp_toe`` ahead
   of the trailing toe at the heel strike, ``zmp_heel`` ahead of the leading heel at foot flat, on the leading
   toe line from ``heel_off`` (the foot on its toe edge);
3. **the centre of mass** x (:func:`cart_table_com`): Kajita et al.'s (2003, Sec. III) preview problem on the
   cart-table, min sum Qe (p - p_ref)^2 + R u^2, p = x - z_c x'' / g, u the jerk, solved over the whole (known)
   reference at once from rest (the causal preview servo of Katayama et al. 1985 that Kajita et al. use spiked
   from rest: docs/balance.md#session-6-zmp-preview-planning); the reference runs PREVIEW_S past the walk's end;
4. **the pelvis and legs** (:meth:`_Walker.posture`, :func:`pelvis_height`): pitch constant (``pitch``), x so that
   the whole-body centre of mass (every body, the arms swinging as in exo_mj.motion.walk_angles) is the planned
   one (fixed point), height the mean and first ``harmonics`` harmonics of the step of the legs' reach bound (each
   knee flexed at least ``knee_min``) shifted down to lie under it; the stance legs from the pelvis and foot pose
   analytically (:func:`leg_ik`); in the toe rocker the knee flexes from its heel-off value by ``toe_knee`` of the
   gait table's flexion, the foot's pitch following (:meth:`_Walker._toe_rocker`); the swing leg is the table's plus
   the toe-off's departure (value and rate) fading out over SWING_TABLE[0] of the swing, blended into the planned
   landing after SWING_TABLE[1], its ankle lifted by :func:`swing_lift`;
5. **Kajita's second stage**: the multibody ZMP of that motion (every body's mass and rotational inertia,
   :func:`multibody_zmp`) departs from the cart-table's by d; the centre of mass is planned again for p_ref - d and
   steps 4-5 repeat ``iterations`` times;
6. **the drives' bound** (``ankle_bound``, session 6 later): in single support with the stance foot flat the
   reference ZMP is clipped to what the stance ankle cylinder can carry (:func:`ankle_zmp_bounds`: the plan's own
   inverse dynamics, :func:`stance_ankles`, against :func:`ankle_force_limits`); on the toe edge (the heel-off in
   single support) the rotation about the toe is not driven, so the plan's ZMP is held on the toe line (a ZMP behind
   it tips the body forward faster than planned, one ahead of it asks the impossible); both by ``bound_weight``
   times the ZMP error weight where they apply.

The plan is sampled on the body's time grid into a :class:`exo_mj.motion.Reference` (the pelvis x and height
interpolated from PLAN_DT by cubic splines, the feet and the inverse kinematics at every body step). It starts at
rest at ``start_phase`` (left mid-stance: the right foot in the air, the centre of mass over the left sole) and
speeds up over ``start_ramp`` (exo_mj.motion.gait_time). Under a second of CPU.

Status (docs/balance.md#session-6-zmp-preview-planning and "Session 6, later"): an option, not the default: the plan
keeps its stance ankle inside the cylinder's force and its ZMP on the toe line in the heel-off, but the spring-free
body rolls on its heel in the flat single support (its centre of pressure behind the plan's), the toe slaps down at
the heel-off (tracking max 8 mm), and the world spring, switched back on, pulls more than with the zmp plan.

Units: SI (m, rad, s); x forward, z up, pitch about +y (positive: toe / trunk down-forward).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.interpolate import CubicSpline
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from exo_mj import body, motion
from exo_mj import constants as C
from exo_mj.balance import GRAVITY, _inertia_yy, multibody_zmp

FOOT_FLAT, TOE_OFF = motion.FOOT_FLAT, motion.TOE_OFF  # gait events, docs/sources.md#gait-events
PLAN_DT = 0.005  # s, the pattern generator's sample time (Kajita et al. 2003 use 5 ms)
PREVIEW_S = 1.6  # s, the reference planned past the walk's end (Kajita et al. 2003's preview: 1.6 s)
SWING_TABLE = (0.5, 0.75)  # fractions of the swing between which the swing leg is the gait table's (D)
LIFT = (0.3, 0.7)  # fractions of the swing: the swing ankle's lift complete / starting to fall (D)
ON_FLOOR_M = 1e-3  # m, a sole corner this close to the floor counts in the support (MuJoCo's soft contact)
ANKLE_LOAD_SHARE = 2.0 / 3.0  # load / supply pressure at a valve's maximum power (docs/sources.md#balance-planning)
ANKLE_MARGIN = 0.85  # share of that force the plan may use: the rest is the feedback's reserve (D)
Q_ERROR, R_JERK = 1.0, 1e-6  # weights of the ZMP error (1/m^2) and the jerk (s^6/m^2), as Kajita et al. 2003


@dataclasses.dataclass(frozen=True)
class PreviewPlan:
    """Choices of the preview plan (D unless said: docs/balance.md#session-6-zmp-preview-planning).

    step: heel to heel (m; 0.50 keeps the stance ankle inside its dorsiflexion range with the toe-line ZMP; the
    table's own, :func:`table_step` with None, 0.614 m, takes the hips past their extension range at toe-off);
    landing_pitch: the foot pitch at heel strike (rad, < 0 toe up; None: the table's); toe_off_pitch (rad): the
    planned foot at toe-off, for the pelvis height's reach bound and the swing's planned path (the zmp plan's
    trailing foot there, 0.73 rad); heel_off: the toe rocker's start (fraction of the cycle; 36 %: about the latest
    that keeps the stance ankle inside its dorsiflexion range); toe_knee: the share of the table's knee flexion the
    toe rocker follows; pitch: the pelvis pitch (rad; the zmp plan's mean, 0.04); knee_min: the least knee flexion
    of a leg reaching its foot (rad, sets the pelvis height); zmp_heel / zmp_toe (m): the reference ZMP's distance
    ahead of the heel line at foot flat / from the toe line at the heel strikes; swing_lift (m): the swing ankle's
    lift in mid-swing; harmonics: of the step in the pelvis height; iterations: Kajita's second-stage passes;
    ankle_bound: the drives' bound (module docstring, step 6) at supply_pressure (Pa, the walk's 210 bar setting:
    the plan does not see the run's pressure law), bound_weight its ZMP error weight (relative). Session 6's first
    version: step 0.55, heel_off 0.37, knee_min 0.10, iterations 3, no bound.
    """

    step: float | None = 0.50
    landing_pitch: float | None = None
    toe_off_pitch: float = 0.73
    heel_off: float = 0.36
    toe_knee: float = 0.8
    pitch: float = 0.04
    knee_min: float = 0.05
    zmp_heel: float = 0.05
    zmp_toe: float = 0.02
    swing_lift: float = 0.05
    harmonics: int = 4
    iterations: int = 5
    ankle_bound: bool = True
    bound_weight: float = 100.0
    supply_pressure: float = 210e5


class Geometry:
    """The planar leg and foot of the model: thigh and shank lengths l1, l2 (m), the heel and toe sole corners in
    the foot frame (x, z) (m), the hip in the pelvis frame (x, z), the pelvis body's height above the root (m)."""

    def __init__(self, model):
        def pos(name):
            return model.body_pos[model.body(name).id][[0, 2]]

        shank, foot = pos("left_shank"), pos("left_foot")
        if abs(shank[0]) > 1e-12 or abs(foot[0]) > 1e-12:
            raise ValueError("walk_preview: the leg segments must be vertical at q = 0 (models/README.md)")
        self.l1, self.l2 = -shank[1], -foot[1]
        self.hip = pos("left_thigh")
        g = model.geom(body.FOOT_GEOMS[0]).id
        gp, size = model.geom_pos[g][[0, 2]], model.geom_size[g]
        self.heel = gp + [-size[0], -size[2]]
        self.toe = gp + [size[0], -size[2]]
        self.foot_len = float(self.toe[0] - self.heel[0])
        self.pelvis_z0 = float(model.body_pos[model.body("pelvis").id][2])


def _smoothstep(s):
    """The quintic smoothstep S(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1]: zero rate and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (6.0 * s - 15.0))


def foot_poses(c, x0, step, geo, beta0, theta_to, heel_off=0.5, pitch=0.04):
    """World ankle position (k, 2) and foot pitch (k,) of one foot at its own gait cycles c (k,) (cycle n + phase
    phi; heel strike of cycle n with the heel at x0 + 2 n step, the floor at z = 0); see the module docstring."""
    n = np.floor(c)
    ph = c - n
    xh = x0 + 2.0 * step * n
    th = np.zeros_like(ph)
    sp = motion.gait_splines()

    def table_pitch(phase, nu=0):  # the gait table's foot pitch (rad; its rate per cycle for nu = 1)
        return (pitch if nu == 0 else 0.0) - sp["hip"](phase, nu) + sp["knee"](phase, nu) - sp["ankle"](phase, nu)

    rock, toe, swing = ph < FOOT_FLAT, (ph >= heel_off) & (ph < TOE_OFF), ph >= TOE_OFF
    th[rock] = beta0 * (1.0 - _smoothstep(ph[rock] / FOOT_FLAT))
    th[toe] = theta_to * _smoothstep((ph[toe] - heel_off) / (TOE_OFF - heel_off))
    # stance: the pinned contact point (heel; toe in the toe rocker) and its corner in the foot frame
    point = np.stack([xh, np.zeros_like(xh)], axis=1)
    corner = np.broadcast_to(geo.heel, (len(c), 2)).copy()
    point[toe, 0] += geo.foot_len
    corner[toe] = geo.toe
    # swing: heel from the toe-off pose to the next heel strike by the smoothstep; pitch the gait table's foot
    # pitch (``table_pitch``) plus a departure that starts at toe-off with the toe rocker's end (theta_to, at rest)
    # and fades out by the landing, where the table's is beta0
    s = (ph[swing] - TOE_OFF) / (1.0 - TOE_OFF)
    S = _smoothstep(s)
    tab, tab0, rate0 = table_pitch(ph[swing]), table_pitch(TOE_OFF), table_pitch(TOE_OFF, 1)
    th[swing] = tab + (theta_to - tab0) * (1.0 - S) - rate0 * (1.0 - TOE_OFF) * s * (1.0 - s) ** 3
    th[swing] += (beta0 - table_pitch(1.0)) * S
    toe_off = np.stack([xh[swing] + geo.foot_len, np.zeros_like(s)], axis=1)
    heel_off = toe_off - motion._rot(np.full_like(s, theta_to), geo.toe - geo.heel)
    landing = np.stack([xh[swing] + 2.0 * step, np.zeros_like(s)], axis=1)
    point[swing] = heel_off + (landing - heel_off) * S[:, None]
    ankle = point - motion._rot(th, corner)
    return ankle, th


def reference_zmp(c_left, x0, step, geo, zmp_heel, zmp_toe, heel_off=0.5):
    """Reference ZMP x (k,) at the left leg's gait cycles c_left (k,): per half cycle (the leading foot's heel at
    x0 + h step, h = floor(2 c_left)) piecewise linear in its phase: trailing toe + zmp_toe at 0 (that foot then
    rolls on its toe), leading heel + zmp_heel at FOOT_FLAT, the leading toe line from ``heel_off`` to 0.5 (the
    foot rolls on its toe there): a jump of 2 zmp_toe at each heel strike, which the centre-of-mass plan smooths."""
    h = np.floor(2.0 * c_left)
    psi = (2.0 * c_left - h) / 2.0
    heel = x0 + h * step
    toe = heel + geo.foot_len
    ds = psi < FOOT_FLAT
    a = np.where(ds, toe - step + zmp_toe, heel + zmp_heel)
    b = np.where(ds, heel + zmp_heel, toe)
    w = np.where(ds, psi / FOOT_FLAT, np.minimum((psi - FOOT_FLAT) / (heel_off - FOOT_FLAT), 1.0))
    return a + (b - a) * w


def support_bounds(feet, geo, tol=ON_FLOOR_M):
    """(lo, hi) world x (k,) of the support polygon: the hull of the sole corners (heel, toe of each foot) less
    than ``tol`` (m) above the floor; NaN where none is. feet: [(ankle (k, 2), pitch (k,))] as foot_poses."""
    xs, on = [], []
    for ankle, th in feet:
        for corner in (geo.heel, geo.toe):
            p = ankle + motion._rot(th, corner)
            xs.append(p[:, 0])
            on.append(p[:, 1] < tol)
    xs, on = np.array(xs), np.array(on)
    return np.where(on, xs, np.inf).min(axis=0), np.where(on, xs, -np.inf).max(axis=0)


def cart_table_com(p_ref, dt, zc, x_start, r_jerk=R_JERK, q_error=Q_ERROR):
    """Centre-of-mass x (k,) (m, every dt s) of the cart-table whose ZMP follows p_ref (k,) (m).

    The preview control problem of Kajita et al. (2003, Sec. III): min sum Qe (p - p_ref)^2 + R u^2, the ZMP
    p = x - zc x'' / g, the jerk u = x''' the input, here solved over the whole (known) reference at once from
    rest at x_start (the tail of p_ref is the preview). x'' and the jerk by central and third differences of x (x
    before the first sample held at x_start); sparse banded normal equations, O(k)."""
    k = len(p_ref)
    c = zc / GRAVITY / dt**2
    cols = k + 2  # z = (x_-2, x_-1, x_0, ..., x_(k-1)); the first three are x_start
    rows = np.arange(k - 1)
    # ZMP rows i = 0..k-2: p_i = x_i - c (x_(i+1) - 2 x_i + x_(i-1)); x_i is column i + 2
    P = sp.csr_matrix((np.concatenate([np.full(k - 1, -c), np.full(k - 1, 1 + 2 * c), np.full(k - 1, -c)]),
                       (np.tile(rows, 3), np.concatenate([rows + 1, rows + 2, rows + 3]))), shape=(k - 1, cols))
    # jerk rows: (x_(i+1) - 3 x_i + 3 x_(i-1) - x_(i-2)) / dt^3
    J = sp.csr_matrix((np.concatenate([np.full(k - 1, v / dt**3) for v in (-1.0, 3.0, -3.0, 1.0)]),
                       (np.tile(rows, 4), np.concatenate([rows + j for j in range(4)]))), shape=(k - 1, cols))
    known = np.full(3, float(x_start))
    Pu, Ju = P[:, 3:], J[:, 3:]
    a = p_ref[:k - 1] - P[:, :3] @ known
    b = -(J[:, :3] @ known)
    Qe = sp.diags(np.broadcast_to(np.asarray(q_error, dtype=float), (k,))[:k - 1])
    lhs = (Pu.T @ Qe @ Pu + r_jerk * (Ju.T @ Ju)).tocsc()
    y = spl.spsolve(lhs, Pu.T @ (Qe @ a) + r_jerk * (Ju.T @ b))
    return np.concatenate([[x_start], y])


def cart_table_zmp(x, dt, zc):
    """The cart-table ZMP x - zc x'' / g (k,) of the centre-of-mass path x (k,) (m, every dt s; x'' by central
    differences, the path at rest before its first sample, extrapolated linearly after its last)."""
    ext = np.concatenate([[x[0]], x, [2 * x[-1] - x[-2]]])
    return x - zc / GRAVITY * (ext[2:] - 2 * ext[1:-1] + ext[:-2]) / dt**2


def leg_ik(hip, ankle, foot_pitch, pelvis_pitch, l1, l2):
    """Hip, knee, ankle angles (3, k) (rad; flexion +, knee flexion +, dorsiflexion +) of a planar leg with the
    hip at ``hip`` (k, 2) and the ankle at ``ankle`` (k, 2) (world x, z), thigh l1 and shank l2 (m), the foot
    at world pitch foot_pitch (k,), the pelvis at pelvis_pitch (k,). The knee flexed (>= 0) branch; link pitches
    a1 = pitch - hip, a2 = a1 + knee, foot = a2 - ankle (the hinge signs of models/exo.xml). Also returns the
    cosine of the knee before clipping (> 1: out of reach)."""
    d = ankle - hip
    r2 = (d * d).sum(axis=1)
    cos_k = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    knee = np.arccos(np.clip(cos_k, -1.0, 1.0))
    gamma = np.arctan2(-d[:, 0], -d[:, 1])  # the hip-to-ankle direction's angle from straight down
    a1 = gamma - np.arctan2(l2 * np.sin(knee), l1 + l2 * np.cos(knee))
    return np.stack([pelvis_pitch - a1, knee, a1 + knee - foot_pitch]), cos_k


def swing_lift(ph, lift):
    """The swing ankle's lift (m) at leg phases ph: ``lift`` from LIFT[0] of the swing to LIFT[1], rising and
    falling by the smoothstep, 0 at toe-off and landing."""
    s = np.clip((ph - TOE_OFF) / (1.0 - TOE_OFF), 0.0, 1.0)
    return lift * _smoothstep(s / LIFT[0]) * (1.0 - _smoothstep((s - LIFT[1]) / (1.0 - LIFT[1])))


def pelvis_height(c, bound, harmonics=1):
    """Pelvis height (k,) (m) at the left leg's gait cycles c (k,): the bound's mean and first ``harmonics``
    harmonics of the step (period half a cycle, least squares over all samples), shifted down until it is
    nowhere above ``bound`` (k,): smooth in the gait phase, touching the bound where the legs reach furthest."""
    cols = [np.ones_like(c)]
    for h in range(1, harmonics + 1):
        cols += [np.cos(4 * np.pi * h * c), np.sin(4 * np.pi * h * c)]
    M = np.stack(cols, axis=1)
    coef = np.linalg.lstsq(M, bound, rcond=None)[0]
    z = M @ coef
    return z - (z - bound).max()


class _Walker:
    """The feet, the arms and the kinematics of one planned walk (module docstring, steps 1 and 4)."""

    def __init__(self, model, stride_time, arm_swing, elbow, start_ramp, start_phase, prm):
        self.model, self.prm, self.geo = model, prm, Geometry(model)
        self.pl = motion._Planar(model)
        self.stride, self.ramp, self.start_phase = stride_time, start_ramp, start_phase
        self.arm_swing, self.elbow = arm_swing, elbow
        self.step = table_step(model, prm.pitch) if prm.step is None else prm.step
        self.beta0 = table_landing_pitch(prm.pitch) if prm.landing_pitch is None else prm.landing_pitch
        self.x0 = 0.0  # the left heel at its heel strike of cycle 0 (world x)
        self.adr = {(s, j): motion._joint_adr(model, f"{s}_{j}") for s in ("left", "right")
                    for j in ("hip", "knee", "ankle")}
        self.root = motion._root_adr(model)
        self.mass, self.Iyy = self.pl.mass, _inertia_yy(model)

    def cycles(self, t):
        """The left and right legs' gait cycles (k,) at times t (s)."""
        c = (motion.gait_time(t, self.ramp) + self.start_phase * self.stride) / self.stride + 1e-9
        return c, c + 0.5

    def feet(self, t):
        """[(ankle (k, 2), foot pitch (k,)) left, right] at times t."""
        prm, geo = self.prm, self.geo
        cl, cr = self.cycles(t)
        args = (self.step, geo, self.beta0, prm.toe_off_pitch, prm.heel_off, prm.pitch)
        return [foot_poses(cl, self.x0, *args), foot_poses(cr, self.x0 - self.step, *args)]

    def zmp_ref(self, t):
        return reference_zmp(self.cycles(t)[0], self.x0, self.step, self.geo, self.prm.zmp_heel, self.prm.zmp_toe,
                             self.prm.heel_off)

    def support(self, t):
        """(lo, hi) (k,) of the support polygon (world x) at times t (:func:`support_bounds`)."""
        return support_bounds(self.feet(t), self.geo)

    def height_bound(self, px, feet):
        """Largest pelvis-origin height (k,) (world z) with both knees flexed >= knee_min, pelvis x px (k,)."""
        g, p = self.geo, self.prm.pitch
        r = math.sqrt(g.l1**2 + g.l2**2 + 2 * g.l1 * g.l2 * math.cos(self.prm.knee_min))
        hip = motion._rot(np.full(1, p), g.hip)[0]
        zs = [ank[:, 1] + np.sqrt(np.maximum(r * r - (ank[:, 0] - px - hip[0]) ** 2, 0.0)) - hip[1]
              for ank, _ in feet]
        return np.minimum(*zs)

    def _knee_at_heel_off(self, t, c, px, pz, toe_x):
        """The knee (k,) of each sample's cycle at its heel-off (the flat foot's, from the pelvis then: px, pz
        interpolated at that instant; the first sample's where the heel-off was before the walk's start)."""
        g = self.geo
        t_ho = np.interp(np.floor(c) + self.prm.heel_off, c, t)
        hip = np.stack([np.interp(t_ho, t, px), np.interp(t_ho, t, pz)], axis=1)
        hip += motion._rot(np.full(len(t), self.prm.pitch), g.hip)
        toe = np.stack([toe_x, np.zeros_like(toe_x)], axis=1)
        return leg_ik(hip, toe - g.toe, np.zeros_like(toe_x), np.full(len(t), self.prm.pitch), g.l1, g.l2)[0][1]

    def _toe_off(self, t, c, px, pz, cycle, toe_x, knee0, d=1e-3):
        """The toe rocker's leg angles (3, k) at the toe-off of each given cycle (k,) and their rate per unit of
        gait phase (one-sided difference over d), the pelvis interpolated at those instants (NaN before the
        walk's start)."""
        out = []
        for ph in (TOE_OFF, TOE_OFF - d):
            t_x = np.interp(cycle + ph, c, t, left=np.nan)
            hip = np.stack([np.interp(t_x, t, px), np.interp(t_x, t, pz)], axis=1)
            hip += motion._rot(np.full(len(t_x), self.prm.pitch), self.geo.hip)
            out.append(self._toe_rocker(hip, toe_x, np.full(len(t_x), ph), np.full(len(t_x), self.prm.pitch),
                                        knee0)[0])
        return out[0], (out[0] - out[1]) / d

    def _toe_rocker(self, hip, toe_x, ph, pitch, knee0):
        """Leg angles (3, k) and knee cosines (k,) with the toe pinned at (toe_x, 0) (k,) and the knee flexing from
        knee0 (k,), its value at ``heel_off``, as the gait table's does (leg phases ph (k,)): the ankle where the
        circle of the toe corner's radius about the toe meets the circle of the leg's length about the hip (the
        branch of the flat foot), the foot's pitch from it."""
        g, sp = self.geo, motion.gait_splines()
        toe = np.stack([toe_x, np.zeros_like(toe_x)], axis=1)
        knee = knee0 + self.prm.toe_knee * (sp["knee"](ph) - sp["knee"](self.prm.heel_off))
        r = np.sqrt(g.l1**2 + g.l2**2 + 2 * g.l1 * g.l2 * np.cos(knee))
        rho = float(np.hypot(*g.toe))
        d = hip - toe
        dist = np.hypot(d[:, 0], d[:, 1])
        a = (rho * rho - r * r + dist * dist) / (2 * dist)
        h = np.sqrt(np.maximum(rho * rho - a * a, 0.0))
        u = d / dist[:, None]
        perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
        side = np.sign(u[:, 0] * (-g.toe[1]) - u[:, 1] * (-g.toe[0]))  # the flat ankle's side of the toe-hip line
        ankle = toe + a[:, None] * u + (side * h)[:, None] * perp
        tv = toe - ankle
        th = math.atan2(g.toe[1], g.toe[0]) - np.arctan2(tv[:, 1], tv[:, 0])
        return leg_ik(hip, ankle, th, pitch, g.l1, g.l2)

    def posture(self, t, px, pz, feet):
        """qpos (k, nq) at times t with the pelvis origin at (px, pz) (world) and the feet ``feet`` (the swing legs
        the gait table's plus the toe-off's departure, the ankle lifted by :func:`swing_lift`; module docstring);
        the knees' cosines before clipping (2, k)."""
        cl = self.cycles(t)[0]
        zero = lambda ph: np.zeros_like(ph)  # noqa: E731
        q = motion.walk_angles(self.model, cl % 1.0, lambda ph: np.full_like(ph, self.prm.pitch), zero,
                               self.arm_swing, self.elbow)
        ax, az, ap = self.root
        q[:, ax], q[:, az], q[:, ap] = px, pz - self.geo.pelvis_z0, self.prm.pitch
        hip = np.stack([px, pz], axis=1) + motion._rot(q[:, ap], self.geo.hip)
        cosk, sp, g, ho = [], motion.gait_splines(), self.geo, self.prm.heel_off
        table = lambda ph: np.array([sp[j](ph) for j in ("hip", "knee", "ankle")])  # noqa: E731
        for leg, (side, (ank, th), c) in enumerate(zip(("left", "right"), feet, self.cycles(t))):
            ang, ck = leg_ik(hip, ank, th, q[:, ap], g.l1, g.l2)
            ph = c % 1.0
            toe_x = self.x0 - leg * self.step + 2.0 * self.step * np.floor(c) + g.foot_len
            roll = (ph >= ho) & (ph < TOE_OFF)
            knee0 = self._knee_at_heel_off(t, c, px, pz, toe_x)
            if roll.any():  # the toe rocker: the toe pinned, the knee flexing as the table's (foot pitch free)
                ang[:, roll], ck[roll] = self._toe_rocker(hip[roll], toe_x[roll], ph[roll], q[roll, ap],
                                                          knee0[roll])
            sw = ph >= TOE_OFF
            if sw.any():  # the swing: the table's leg plus the toe-off's departure fading out, landing by the plan
                s = (ph[sw] - TOE_OFF) / (1.0 - TOE_OFF)
                a_to, rate = self._toe_off(t, c, px, pz, np.floor(c[sw]), toe_x[sw], knee0[sw])
                dep = np.nan_to_num(a_to - table(np.full(int(sw.sum()), TOE_OFF)))  # none before the walk's start
                table_rate = np.array([sp[j](TOE_OFF, 1) for j in ("hip", "knee", "ankle")])[:, None]
                dep_rate = np.nan_to_num(rate - table_rate)  # per unit of gait phase
                lo, hi = SWING_TABLE
                sig = np.clip(s / lo, 0.0, 1.0)
                fade = dep * (1.0 - _smoothstep(sig)) + dep_rate * lo * (1.0 - TOE_OFF) * sig * (1 - sig) ** 3
                a = table(ph[sw]) + fade
                a += _smoothstep((s - hi) / (1.0 - hi)) * (ang[:, sw] - a)
                a1 = q[sw, ap] - a[0]
                a2 = a1 + a[1]
                fk = hip[sw] - np.stack([g.l1 * np.sin(a1) + g.l2 * np.sin(a2), g.l1 * np.cos(a1) + g.l2 * np.cos(a2)],
                                        axis=1)
                fk[:, 1] += swing_lift(ph[sw], self.prm.swing_lift)
                ang[:, sw], ck[sw] = leg_ik(hip[sw], fk, a2 - a[2], q[sw, ap], g.l1, g.l2)
            for j, a in zip(("hip", "knee", "ankle"), ang):
                q[:, self.adr[side, j]] = a
            cosk.append(ck)
        return q, np.array(cosk)

    def com_offset(self, q):
        """Whole-body centre of mass relative to the pelvis origin (k, 2)."""
        return self.pl.feet(q)[1]

    def bodies(self, q):
        """Every body's pitch (k, nb), frame origin and centre of mass (k, nb, 2) (world x, z) at postures q."""
        ang, pos = self.pl.frames(q)
        root = np.stack([q[:, self.root[0]], q[:, self.root[1]] + self.geo.pelvis_z0], axis=1)[:, None, :]
        return ang, pos + root, pos + motion._rot(ang, self.pl.ipos) + root

    def multibody_zmp(self, q, dt):
        """The multibody ZMP x (k,) of the posture series q (k, nq) sampled every dt (s)."""
        ang, _, com = self.bodies(q)
        return multibody_zmp(self.mass, self.Iyy, com, ang, dt)


def ankle_force_limits(p_supply, share=None, margin=None):
    """(pull < 0, push > 0) ankle cylinder forces (N) the plan may ask for at supply pressure p_supply (Pa): the
    load pressure share ``share`` of the supply on the pulling annulus / pushing cap (Merritt 1967, the servo valve's
    load pressure at its maximum power, 2/3 p_s, docs/sources.md#balance-planning; the walk's ankle saturates there,
    docs/balance.md, "Session 6, later") times ``margin`` (the reserve left to the feedback), tank at 0 bar gauge."""
    from exo_mj.hydraulics import params  # areas only (the cylinder's one owner)

    cyl = params.default_cylinders()["ankle"]
    share = ANKLE_LOAD_SHARE if share is None else share
    margin = ANKLE_MARGIN if margin is None else margin
    return -share * margin * p_supply * cyl.area_b, share * margin * p_supply * cyl.area_a


def ankle_moment_arms(model, q, side, dq=1e-6):
    """The ankle cylinder's moment arm (k,) (m, d length / d ankle angle, central difference of MuJoCo's tendon
    length) of leg ``side`` at the posture series q (k, nq)."""
    i, a = C.CYLINDERS.index(f"{side}_ankle_cyl"), motion._joint_adr(model, f"{side}_ankle")
    qp, qm = q.copy(), q.copy()
    qp[:, a] += dq
    qm[:, a] -= dq
    return (body.joint_reference_to_lengths(model, qp)[:, i] - body.joint_reference_to_lengths(model, qm)[:, i]) / (
        2 * dq)


def stance_ankles(w, t, q, dt):
    """The single-support stance ankle by the plan's own inverse dynamics: (tau (2, k), arm (2, k), fz (k,)): the
    ankle's joint torque (N m, + dorsiflexing; left, right; NaN where that leg is not the only one on the floor),
    its cylinder's moment arm (m, :func:`ankle_moment_arms`) and the floor's vertical force sum m_b (z_b'' + g) (N).
    The moment about the stance ankle of every body but that foot, sum (r_b - r_A) x m_b (a_b + g) +
    I_b theta_b'' (rates by central differences of the posture series q (k, nq) sampled every dt s), is the moment
    the foot gives the shank: the joint torque; the cylinder force is tau / arm (+ extends)."""
    ang, pos, com = w.bodies(q)
    acc = np.gradient(np.gradient(com, dt, axis=0), dt, axis=0)
    alpha = np.gradient(np.gradient(ang, dt, axis=0), dt, axis=0)
    tau, arm = np.full((2, len(t)), np.nan), np.full((2, len(t)), np.nan)
    cycles = w.cycles(t)
    m = w.model
    for leg, side in enumerate(("left", "right")):
        foot = m.body(f"{side}_foot").id
        rest = [b for b in range(1, m.nbody) if b != foot and m.body_parentid[b] != foot]
        r = com[:, rest] - pos[:, foot][:, None]
        F = w.mass[rest][:, None] * (acc[:, rest] + [0.0, GRAVITY])
        single = (cycles[1 - leg] % 1.0) >= TOE_OFF  # the other foot in the air
        tau[leg, single] = ((r[..., 1] * F[..., 0] - r[..., 0] * F[..., 1]).sum(axis=1)
                            + alpha[:, rest] @ w.Iyy[rest])[single]
        arm[leg, single] = ankle_moment_arms(m, q[single], side)
    return tau, arm, (w.mass[None, :] * (acc[:, :, 1] + GRAVITY)).sum(axis=1)


def stance_ankle_forces(w, t, q, dt):
    """The single-support stance ankle cylinder forces (2, k) (N, + extends; NaN elsewhere; :func:`stance_ankles`)."""
    tau, arm, _ = stance_ankles(w, t, q, dt)
    return tau / arm


def ankle_zmp_bounds(w, t, q, dt, p_mb, limits):
    """(lo, hi) (k,) of the ZMP the stance ankle can carry in single support (-inf / inf elsewhere): the ankle's
    torque falls by F_z per metre the ZMP moves forward (tau = -(p - x_A) F_z + h F_x + ..., the foot's own
    inertia left out), so with the plan's torque tau at its multibody ZMP p_mb (k,) and the cylinder's force range
    ``limits`` (pull, push) (N): hi = p_mb + (tau - arm pull) / F_z, lo = p_mb - (arm push - tau) / F_z."""
    tau, arm, fz = stance_ankles(w, t, q, dt)
    hi = np.nanmin(np.where(np.isnan(tau), np.inf, p_mb + (tau - arm * limits[0]) / fz), axis=0)
    lo = np.nanmax(np.where(np.isnan(tau), -np.inf, p_mb - (arm * limits[1] - tau) / fz), axis=0)
    return lo, hi


def table_step(model, pitch):
    """The gait table's step (m): heel to heel at its heel strike (phase 0, the table's ankles) at pelvis pitch."""
    one = np.array([0.0])
    q = motion.walk_angles(model, one, lambda ph: np.full_like(ph, pitch), lambda ph: np.zeros_like(ph))
    (lh, _), (rh, _) = motion._Planar(model).feet(q)[0]
    return float(lh[0, 0] - rh[0, 0])


def table_landing_pitch(pitch):
    """The gait table's foot pitch at heel strike (rad): pitch - hip + knee - ankle at phase 0."""
    sp = motion.gait_splines()
    return float(pitch - sp["hip"](0.0) + sp["knee"](0.0) - sp["ankle"](0.0))


def plan(model, duration, stride_time=1.8, arm_swing=0.3, elbow=0.35, start_ramp=0.0, start_phase=0.0,
         prm=PreviewPlan()):
    """Plan the walk over [0, duration] (s) on the PLAN_DT grid (module docstring, steps 1-5).

    Returns (walker, t (k,), pelvis x (k,), pelvis-origin height (k,) (world, m), info): info holds the cart-table
    and multibody ZMP against the reference (m), the multibody ZMP's margin to the support (m, < 0 outside) over
    [0, duration], the lowest knee cosine (> 1: a leg out of reach) and the centre-of-mass height z_c (m)."""
    w = _Walker(model, stride_time, arm_swing, elbow, start_ramp, start_phase, prm)
    limits = ankle_force_limits(prm.supply_pressure)
    n_prev = int(round(PREVIEW_S / PLAN_DT))
    t = np.arange(int(math.ceil((duration + PREVIEW_S) / PLAN_DT)) + 1) * PLAN_DT
    k = len(t)
    p_ref = w.zmp_ref(np.arange(k + n_prev + 1) * PLAN_DT)  # the reference and its look-ahead beyond the plan
    feet = w.feet(t)
    zc = w.geo.pelvis_z0  # first guess of the centre of mass height, then the planned one
    target, off, pz = p_ref.copy(), np.zeros((k, 2)), np.full(k, w.geo.pelvis_z0)
    weight = np.full(len(target), Q_ERROR)
    ph = [c % 1.0 for c in w.cycles(t)]
    on_toe = np.zeros(k, bool)  # single support on one foot's toe edge: the rotation about it is not driven
    for leg in range(2):
        on_toe |= (ph[leg] >= prm.heel_off) & (ph[leg] < TOE_OFF) & (ph[1 - leg] >= TOE_OFF)
    for _ in range(prm.iterations + 1):
        xs = cart_table_com(target, PLAN_DT, zc, target[0], q_error=weight[:len(target)])[:k]
        for _ in range(4):  # the pelvis that carries the planned centre of mass (fixed point)
            px = xs - off[:, 0]
            pz = pelvis_height(w.cycles(t)[0], w.height_bound(px, feet), prm.harmonics)
            q, cosk = w.posture(t, px, pz, feet)
            off = w.com_offset(q)
        p_cart = cart_table_zmp(xs, PLAN_DT, zc)
        p_mb = w.multibody_zmp(q, PLAN_DT)
        target = p_ref.copy()
        if prm.ankle_bound:  # the reference ZMP no further than the stance ankle's cylinder can hold it
            lo, hi = ankle_zmp_bounds(w, t, q, PLAN_DT, p_mb, limits)
            lo[on_toe], hi[on_toe] = -np.inf, np.inf  # on the toe edge the ZMP can only be on it
            bound = (target[:k] < lo) | (target[:k] > hi) | on_toe
            weight[:k][bound] = prm.bound_weight * Q_ERROR  # where a bound held once, it is tracked closely
            target[:k] = np.clip(target[:k], lo, hi)
        target[:k] -= p_mb - p_cart  # Kajita's second stage: the reference less the multibody model's departure
        zc = float(np.mean(pz + off[:, 1]))
    use = t <= duration + 1e-9
    lo, hi = w.support(t)
    margin = np.minimum(p_mb - lo, hi - p_mb)[use]
    info = dict(step=w.step, landing_pitch=w.beta0, z_c=zc, com_error_m=float(np.abs(xs - px - off[:, 0]).max()),
                cart_zmp_error_m=float(np.abs(p_cart - p_ref[:k])[use].max()),
                multibody_zmp_error_m=float(np.abs(p_mb - p_ref[:k])[use].max()),
                zmp_min_margin_m=float(margin.min()), zmp_inside_share=float(np.mean(margin >= 0.0)),
                knee_cos_max=float(cosk[:, use].max()), pelvis_height_min_m=float(pz[use].min()))
    return w, t, px, pz, info


def walk(model, dt, duration, stride_time=1.8, arm_swing=0.3, elbow=0.35, start_ramp=0.0, start_phase=0.0,
         prm=PreviewPlan()):
    """The preview-planned walk (:func:`plan`) sampled every dt (s) over [0, duration] into a motion.Reference:
    the pelvis x and height by cubic splines through the plan, the feet and the legs' inverse kinematics at every
    sample (the feet exactly on their planned poses)."""
    w, tp, px, pz, info = plan(model, duration, stride_time, arm_swing, elbow, start_ramp, start_phase, prm)
    t = np.arange(int(math.ceil(duration / dt)) + 2) * dt
    pxs, pzs = CubicSpline(tp, px)(t), CubicSpline(tp, pz)(t)
    q, _ = w.posture(t, pxs, pzs, w.feet(t))
    lengths = body.joint_reference_to_lengths(model, q)
    ramp = f", from rest over {start_ramp} s" if start_ramp > 0 else ""
    ref = motion.Reference(t, q, lengths, f"level walking{ramp}, stride {stride_time} s, step {w.step:.3f} m: "
                           "centre of mass by ZMP preview control (Kajita et al. 2003), legs by inverse kinematics")
    ref.info = info
    return ref
