"""What the body is doing on the floor, from a saved run: ground reaction of each foot, centre of pressure / zero-moment
point (ZMP) and its margin to the support polygon, and any body other than the feet touching the floor.

The bundle saves qpos, the cylinder forces (the actuator ctrl) and the balance spring's wrench at 1 kHz. The contact
forces are recomputed here by MuJoCo's forward dynamics (``mj_forward``) at each saved sample, with qvel the central
difference of the saved qpos (second order, the 1 kHz record is 2 body steps apart) and ctrl = the recorded cylinder
forces: the constraint solver then gives the contact forces of that state and those controls (exact for the given
state and controls; the velocity estimate is the one approximation, measured in tests/test_balance.py against the
forces of the running simulation).

Definitions (sagittal model, flat floor at z = 0):

* ground reaction of a foot: the sum of the contact forces of its geoms (sole and heel plate) with the floor (N);
* centre of pressure (CoP): the floor point about which the ground contact forces have no moment about y;
* ZMP: the floor point about which the whole support wrench (ground + the world spring, where on) has no moment:
  the ZMP of the gravito-inertial wrench of the motion (Sardain and Bessonnet 2004, docs/sources.md#zmp). With the
  spring off it is the CoP; with the spring on it is where the feet alone would have to push for the same motion;
  undefined (NaN) while that support carries less than ZMP_MIN_SUPPORT_FRACTION of the weight;
* slide of a foot: the floor-level points of a foot (planar model) all move in x at v = x_o' - theta' z_o (x_o,
  z_o the foot body's origin, theta its pitch about +y): zero while it rolls on its heel or toe, the slip of the sole
  on the floor otherwise. Integrated over each stance (the foot carrying >= SLIP_LOAD_FRACTION of the weight), it is
  the distance the foot slid in that stance: its range there is the excursion, its end value the net slide.
  MuJoCo's friction is a soft constraint: a foot under a tangential load creeps at a speed that grows with the load
  (docs/balance.md#the-feet-slide), which a shoe on a floor below its friction limit does not;
* support polygon: the convex hull of the floor contact points of the feet (in x, the model is planar); margin:
  the ZMP's distance to its nearest edge (m, negative outside). A margin near zero means a foot rotates about an
  edge (heel or toe rocker, or tipping).

Units: SI (m, N, s).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from exo_mj import body
from exo_mj import constants as C

CONTACT_MIN_N = 1.0  # N, a contact point carrying less is not counted in the support polygon
STANCE_FRACTION = 0.01  # a foot carrying more than 1 % of the weight is on the floor
NEAR_EDGE_M = 0.01  # m, margin below which the ZMP counts as near the polygon edge
ZMP_MIN_SUPPORT_FRACTION = 0.01  # the ZMP of a support (ground + spring) carrying under 1 % of the weight is left
# undefined: the spring pulling down on a barely touching foot leaves a denominator of a few newtons and a "ZMP" metres
# away (one spring-on walk reported a margin of -20.8 m)
SLIP_LOAD_FRACTION = 0.1  # a foot carrying at least 10 % of the weight counts for the slide (lighter touches, a
# toe leaving or a heel arriving, slide at almost no load and say nothing about the grip)
SLIP_GAP_S = 0.05  # s, a stance interrupted for less than this is one stance (the load flickers about the threshold)
INSIDE_TOL_M = 1e-6  # m, round-off of a centre of pressure on a single contact line (a foot on its heel or toe edge)


@dataclasses.dataclass
class GroundReactions:
    """Per-sample ground reactions of a run (n samples).

    foot: (n, 2, 2) x and z force of each foot [left, right] (N); cop_x, zmp_x: (n,) world x (m, NaN without
    support); hull: (n, 2) [x_min, x_max] of the feet's contact points (m, NaN without contact); other: (n,)
    vertical force on bodies other than the feet (N); other_bodies: names of those bodies that touched the floor.
    """

    t: np.ndarray
    foot: np.ndarray
    cop_x: np.ndarray
    zmp_x: np.ndarray
    hull: np.ndarray
    other: np.ndarray
    other_bodies: list

    @property
    def margin(self):
        """(n,) distance (m) of the ZMP to the nearest edge of the support polygon, negative outside (NaN: none)."""
        return np.minimum(self.zmp_x - self.hull[:, 0], self.hull[:, 1] - self.zmp_x)


def _foot_bodies(model):
    return [model.geom_bodyid[model.geom(g).id] for g in body.FOOT_GEOMS]


def ground_reactions(model, t, qpos, forces, balance=None, compiled=True):
    """Recompute the floor contacts of a recorded motion.

    Args:
        model: the run's MjModel (:func:`run_model`). t: (n,) sample times (s). qpos: (n, nq).
        forces: (n, 10) cylinder forces (N, drive order = actuator order). balance: (n, 3) world spring wrench on
            the pelvis (N, N, N m: x, z, pitch) or None. compiled: replay the samples in the compiled loop of
            :mod:`exo_mj.contact_kernels` (falls back to the Python loop, its reference twin, where MuJoCo's C
            path is unavailable); False: the Python loop.
    Returns :class:`GroundReactions`.
    """
    if compiled:
        try:
            return _ground_reactions_compiled(model, t, qpos, forces, balance)
        except RuntimeError:
            pass  # an unsupported MuJoCo build or layout: the same numbers from the Python loop
    return _ground_reactions_python(model, t, qpos, forces, balance)


def _ground_reactions_compiled(model, t, qpos, forces, balance):
    """:func:`ground_reactions` from the contacts of :func:`exo_mj.contact_kernels.replay`, reduced over all
    samples at once (the same sums as the Python twin, in the same order of the contacts)."""
    from exo_mj import contact_kernels

    n = len(t)
    qvel = np.gradient(qpos, t, axis=0) if n > 1 else np.zeros_like(qpos)
    root_dofs = [model.jnt_dofadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    applied = np.zeros((n, 0)) if balance is None else np.asarray(balance, float)
    n_con, geom, efc, x, force, anchor = contact_kernels.replay(
        model, qpos, qvel, forces, applied, root_dofs if balance is not None else [], model.joint("root_pitch").id)
    k = max(int(n_con.max()), 1) if n else 1  # the columns any sample uses (of MAX_CONTACTS)
    geom, efc, x, force = geom[:, :k], efc[:, :k], x[:, :k], force[:, :k]
    body_of = np.asarray(model.geom_bodyid)
    foot_of = np.full(model.nbody, -1)
    foot_of[_foot_bodies(model)] = np.arange(2)
    listed = np.arange(geom.shape[1])[None, :] < n_con[:, None]
    g1, g2 = np.where(listed, geom[:, :, 0], 0), np.where(listed, geom[:, :, 1], 0)
    floor1, floor2 = body_of[g1] == 0, body_of[g2] == 0
    use = listed & (efc >= 0) & (floor1 | floor2)
    sign = np.where(floor1, 1.0, -1.0)  # the force of geom1 on geom2 (MuJoCo's convention)
    b = np.where(floor1, body_of[g2], body_of[g1])
    fx = np.where(use, sign * force[:, :, 0], 0.0)
    fz = np.where(use, sign * force[:, :, 1], 0.0)
    fi = np.where(use, foot_of[b], -1)
    foot = np.zeros((n, 2, 2))
    for f in range(2):
        foot[:, f, 0] = _ordered_sum(np.where(fi == f, fx, 0.0))
        foot[:, f, 1] = _ordered_sum(np.where(fi == f, fz, 0.0))
    carrying = use & (fz > CONTACT_MIN_N)
    on_foot = carrying & (fi >= 0)
    lo = np.where(on_foot, x, np.inf).min(axis=1)
    hi = np.where(on_foot, x, -np.inf).max(axis=1)
    hull = np.where((hi >= lo)[:, None], np.stack([lo, hi], axis=1), np.nan)
    off_feet = use & (fi < 0)
    other = _ordered_sum(np.where(off_feet, fz, 0.0))
    others = sorted({model.body(int(bb)).name for bb in np.unique(b[off_feet & carrying])})
    m_cop = _ordered_sum(np.where(use, x * fz, 0.0))  # sum of x_i Fz_i over the floor contacts (N m), z_i = 0
    fz_all = _ordered_sum(fz)
    with np.errstate(invalid="ignore", divide="ignore"):
        cop = np.where(fz_all > CONTACT_MIN_N, m_cop / fz_all, np.nan)
        if balance is None:
            m_s = fz_s = 0.0
        else:  # the spring: a force (Fx, Fz) through the pitch hinge's anchor and a couple about +y
            fx_s, fz_s, my_s = applied[:, 0], applied[:, 1], applied[:, 2]
            m_s = anchor[:, 0] * fz_s - anchor[:, 1] * fx_s - my_s
        zmp = np.where(fz_all + fz_s > _zmp_min_support(model), (m_cop + m_s) / (fz_all + fz_s), np.nan)
    return GroundReactions(np.asarray(t), foot, cop, zmp, hull, other, others)


def weight(model):
    """The model's whole weight (N): its mass times the magnitude of its gravity."""
    return float(model.body_mass.sum() * -model.opt.gravity[2])


def _zmp_min_support(model):
    """The least vertical support (N) with a defined ZMP: ZMP_MIN_SUPPORT_FRACTION of the model's weight."""
    return ZMP_MIN_SUPPORT_FRACTION * weight(model)


def _ordered_sum(a):
    """(n,) sums over axis 1 of (n, k), left to right as the Python twin adds (numpy's reduction order may not)."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[1]):
        out += a[:, i]
    return out


def _ground_reactions_python(model, t, qpos, forces, balance):
    """The per-sample Python loop of :func:`ground_reactions` (the reference twin of the compiled path)."""
    n = len(t)
    qvel = np.gradient(qpos, t, axis=0) if n > 1 else np.zeros_like(qpos)
    d = mujoco.MjData(model)
    feet = _foot_bodies(model)
    body_of = [int(b) for b in model.geom_bodyid]
    is_floor = [b == 0 for b in body_of]
    foot_index = {b: f for f, b in enumerate(feet)}
    root_dofs = [model.jnt_dofadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    pitch_jnt = model.joint("root_pitch").id
    zmp_min = _zmp_min_support(model)
    foot = np.zeros((n, 2, 2))
    cop = np.full(n, np.nan)
    zmp = np.full(n, np.nan)
    hull = np.full((n, 2), np.nan)
    other = np.zeros(n)
    others = set()
    f6 = np.zeros(6)
    for k in range(n):
        d.qpos[:] = qpos[k]
        d.qvel[:] = qvel[k]
        d.ctrl[:10] = forces[k]
        d.qfrc_applied[:] = 0.0
        if balance is not None:
            d.qfrc_applied[root_dofs] = balance[k]
        mujoco.mj_forward(model, d)
        m_cop = 0.0  # sum of x_i Fz_i - z_i Fx_i over the floor contacts (N m), z_i = 0 on the floor
        fz_all = 0.0
        lo, hi = np.inf, -np.inf
        ncon = d.ncon
        con = d.contact
        geoms, pos, frames, adr = con.geom[:ncon], con.pos[:ncon], con.frame[:ncon], con.efc_address[:ncon]
        for i in range(ncon):
            if adr[i] < 0:
                continue
            g1, g2 = geoms[i]
            if is_floor[g1]:
                b, sign = body_of[g2], 1.0  # the force of geom1 on geom2 (MuJoCo's convention)
            elif is_floor[g2]:
                b, sign = body_of[g1], -1.0
            else:
                continue
            mujoco.mj_contactForce(model, d, i, f6)
            fr = frames[i]  # rows: normal, tangent 1, tangent 2 (world)
            fx = sign * (fr[0] * f6[0] + fr[3] * f6[1] + fr[6] * f6[2])
            fz = sign * (fr[2] * f6[0] + fr[5] * f6[1] + fr[8] * f6[2])
            x = pos[i, 0]
            fi = foot_index.get(b, -1)
            if fi >= 0:
                foot[k, fi, 0] += fx
                foot[k, fi, 1] += fz
                if fz > CONTACT_MIN_N:
                    lo, hi = min(lo, x), max(hi, x)
            else:
                other[k] += fz
                if fz > CONTACT_MIN_N:
                    others.add(model.body(b).name)
            m_cop += x * fz
            fz_all += fz
        if fz_all > CONTACT_MIN_N:
            cop[k] = m_cop / fz_all
        if hi >= lo:
            hull[k] = lo, hi
        fz_s = 0.0
        m_s = 0.0
        if balance is not None:
            # the spring: a force (Fx, Fz) through the pitch hinge's anchor and a couple about +y
            xs, _, zs = d.xanchor[pitch_jnt]
            fx_s, fz_s, my_s = balance[k]
            m_s = xs * fz_s - zs * fx_s - my_s
        if fz_all + fz_s > zmp_min:
            zmp[k] = (m_cop + m_s) / (fz_all + fz_s)
    return GroundReactions(np.asarray(t), foot, cop, zmp, hull, other, sorted(others))


def run_model(sc):
    """The MjModel a body-driven scenario ``sc`` simulates (same loader as the run)."""
    from exo_mj import scenario as scn

    return body.load_run_model(scn.resolve_path(sc.body.model), sc.body)


def reactions_from_channels(model, ch):
    """:func:`ground_reactions` of a run's channels (the recorder's or a bundle's)."""
    forces = np.stack([ch[f"{c}.force"] for c in C.CYLINDERS], axis=1)
    bal = np.stack([ch["balance_force_x"], ch["balance_force_z"], ch["balance_moment_pitch"]], axis=1)
    return ground_reactions(model, ch["time"], ch["qpos"], forces, bal)


def standing_pelvis_height(model):
    """World z (m) of the pelvis frame in the ``standing`` keyframe."""
    d = mujoco.MjData(model)
    d.qpos[:] = body.keyframe_qpos(model, "standing")
    mujoco.mj_kinematics(model, d)
    return float(d.xpos[model.body("pelvis").id][2])


def sole_heights(model, qpos):
    """(n, 2) world z (m) of the lower sole corner (heel or toe) of each foot [left, right] at every row of qpos
    (n, nq), from the planar chain the planners use (``motion._Planar.feet``, all samples at once): negative where
    MuJoCo's soft contact lets the sole sink into the floor (docs/balance.md, "The default walk's spring force,
    split")."""
    from exo_mj import motion

    corners, _ = motion._Planar(model).feet_in_world(np.asarray(qpos, float))
    return corners[..., 1].min(axis=1).T


def foot_slides(model, t, qpos, loaded, gap_s=SLIP_GAP_S):
    """How far each foot slid on the floor in each of its stances (module docstring, "slide of a foot").

    Args:
        model: the run's MjModel. t: (n,) sample times (s). qpos: (n, nq). loaded: (n, 2) bool, foot [left, right]
            on the floor and carrying. gap_s: stances closer than this (s) are joined.
    Returns [left, right]: each an (n_stances, 2) array, per stance in time order the net slide (m, + forward) and
    the excursion (m): the range of the slid distance within the stance (a foot that slid 8 mm back and 9 mm forward
    has the excursion 17 mm and the net slide 1 mm).
    """
    from exo_mj import motion

    feet = _foot_bodies(model)
    qpos = np.asarray(qpos, float)
    n = len(t)
    # the feet's world pitch and origin for all samples at once (the planar chain of motion._Planar, root at 0)
    ang, pos = motion._Planar(model).frames(qpos)
    pelvis = model.body_pos[model.body("pelvis").id]
    x = pos[:, feet, 0] + (qpos[:, model.jnt_qposadr[model.joint("root_x").id]] + pelvis[0])[:, None]
    z = pos[:, feet, 1] + (qpos[:, model.jnt_qposadr[model.joint("root_z").id]] + pelvis[2])[:, None]
    out = []
    for f in range(2):
        th = ang[:, feet[f]]
        on = np.asarray(loaded[:, f], bool).copy()
        off = np.flatnonzero(np.diff(np.concatenate([[1], on.astype(int), [1]])))  # edges of the runs of False
        for a, b in zip(off[::2], off[1::2]):  # fill short gaps between two stances
            if 0 < a and b < n and t[b] - t[a - 1] < gap_s:
                on[a:b] = True
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        rows = []
        for a, b in zip(edges[::2], edges[1::2]):
            # the slid distance since the stance began: the integral of x_o' - theta' z_o dt is the origin's travel
            # less the integral of z_o d theta (trapezoidal rule over the samples; exact for a pure translation)
            turn = 0.5 * (z[a + 1:b, f] + z[a:b - 1, f]) * np.diff(th[a:b])
            slid = x[a:b, f] - x[a, f] - np.concatenate([[0.0], np.cumsum(turn)])
            rows.append((slid[-1], slid.max() - slid.min()))
        out.append(np.array(rows).reshape(-1, 2))
    return out


def summarize(model, ch, skip=0.0):
    """The summary's ``ground`` entries: ZMP margin, per-foot reactions, other contacts, pelvis height.

    Args: model: the run's MjModel. ch: channels incl. ``qpos``. skip: samples before this time (s) are left out
    of the ZMP statistics (the start-up transient, like the tracking metrics).
    """
    gr = reactions_from_channels(model, ch)
    w = weight(model)
    use = gr.t >= skip
    margin = gr.margin[use]
    has = np.isfinite(margin)
    feet = {}
    slides = foot_slides(model, gr.t, ch["qpos"], gr.foot[:, :, 1] >= SLIP_LOAD_FRACTION * w)
    for f, side in enumerate(C.SIDES):
        fz = gr.foot[:, f, 1]
        feet[side] = {"peak_fraction_of_weight": float(fz.max() / w),
                      "mean_fraction_of_weight": float(fz.mean() / w),
                      "peak_shear_fraction_of_weight": float(np.abs(gr.foot[:, f, 0]).max() / w),
                      "stance_share": float(np.mean(fz > STANCE_FRACTION * w)),
                      "stances": len(slides[f]),
                      "slide_max_m": float(slides[f][:, 1].max()) if len(slides[f]) else 0.0,
                      "slide_net_max_m": float(np.abs(slides[f][:, 0]).max()) if len(slides[f]) else 0.0}
    pel = model.body("pelvis").id
    z_pel = model.body_pos[pel][2] + ch["qpos"][:, model.jnt_qposadr[model.joint("root_z").id]]
    stand = standing_pelvis_height(model)
    return {
        "zmp": {"min_margin_m": float(margin[has].min()) if has.any() else None,
                "mean_margin_m": float(margin[has].mean()) if has.any() else None,
                "inside_share": float(np.mean(margin >= -INSIDE_TOL_M)) if margin.size else None,
                "near_edge_share": float(np.mean(margin < NEAR_EDGE_M)) if margin.size else None,
                "definition": "ZMP of the support wrench (ground + world spring) against the hull of the feet's "
                              "floor contacts; margin < 0 outside (exo_mj/balance_analysis.py)"},
        "feet": feet,
        "other_contacts": {"bodies": gr.other_bodies, "peak_force_N": float(gr.other.max()),
                           "share_of_time": float(np.mean(gr.other > CONTACT_MIN_N))},
        "vertical_support_mean_fraction_of_weight": float(gr.foot[:, :, 1].sum(axis=1).mean() / w),
        "pelvis_min_fraction_of_standing_height": float(z_pel.min() / stand),
        "method": "contact forces recomputed by mj_forward from the saved qpos (qvel by central differences) and "
                  "the recorded cylinder forces and spring wrench",
    }


def heel_strike_landing(model, stride_time=1.8, heel_off=0.0, start=0.40, d=1e-4, plan_heel_off=0.0):
    """The planned walk's heel strike on the planner's own model (exo_mj.balance, the shipped or cached plan of
    ``plan_heel_off``, its own heel-off included), with an optional further stance heel-off prescribed on top of it
    (no re-solve): the stance ankle plantarflexed by heel_off s^2, s = (phase - start) / (0.5 - start), the stance
    foot pivoting on its toe (docs/balance.md, session 5). Returns (swing heel height above the floor (m), its
    velocity relative to the floor (x, z) (m/s), the pelvis velocity relative to the floor (x, z) (m/s), the
    singular values of the swing heel's Jacobian over the swing hip and knee (m/rad)) at 50 %- of the cycle;
    one-sided differences over ``d`` of the cycle."""
    from exo_mj import balance, motion

    sol = balance.planned_walk(model, stride_time, heel_off=plan_heel_off)
    u = np.array(sol.info["u"])
    kin = balance._Kin(model, 0.3, 0.35)
    own = sol.info.get("heel_off", 0.0)
    half_cycle, _ = balance._half_cycle_model(kin, motion.FOOT_FLAT, 10, 6, heel_off=own,
                                              heel_off_start=sol.info.get("heel_off_start", balance.HEEL_OFF_START))
    ph = np.array([0.5 - d - 1e-9, 0.5 - 1e-9])
    q = half_cycle(u, ph)[0]
    q[:, kin.adr["left", "ankle"]] -= heel_off * np.clip((ph - start) / (0.5 - start), 0.0, 1.0) ** 2
    lifted = heel_off > 0 or own > 0
    lh, lt, rh, rt = kin.corners(q)
    floor = lt if lifted else lh  # the stance foot's point on the floor
    rel = rh - floor
    v_heel = (rel[1] - rel[0]) / d / stride_time
    v_pelvis = -(floor[1] - floor[0]) / d / stride_time
    J = np.empty((2, 2))
    for c, j in enumerate(("hip", "knee")):
        qq = q[1:].copy()
        qq[:, kin.adr["right", j]] += 1e-6
        c2 = kin.corners(qq)
        J[:, c] = ((c2[2] - (c2[1] if lifted else c2[0]))[0] - rel[1]) / 1e-6
    return float(rel[1, 1]), v_heel, v_pelvis, np.linalg.svd(J, compute_uv=False)
