"""The walk's planned pelvis path on MuJoCo's compliant floor: the loaded soles sink under their planned loads.

The planners (exo_mj.balance, exo_mj.motion.walk) put the soles on a rigid floor at z = 0. MuJoCo's contact is
soft: at rest a contact row carries f = K imp |d| / R (aref / R of MuJoCo's engine_core_constraint.c at zero
acceleration and velocity; d the penetration, K and imp from solref / solimp, R the row's regularisation, which
grows with the foot's ``body_invweight0``), so each sole corner is a spring whose stiffness the model sets: 199 kN/m
per corner of the default model, 0.80 MN/m for a flat foot. Under the walk's loads the lower sole sits 2-4 mm in the
floor (docs/balance.md, "The default walk's spring force, split"), the body with it, and the world spring, whose
anchor follows the planned pelvis path, read that sink as 34 N of mean force.

:func:`compensate` gives the plan's pelvis path on that floor, a named reduced level of the foot-floor contact
(static corner springs under a body that moves as one mass on them: no creep, no leg compliance):

1. the planned ground wrench: ``mj_inverse`` of the reference with the constraints off (the root's generalised
   force is what the floor must supply), smoothed over ``WRENCH_SMOOTH_S`` (the reference's pelvis height has kinks
   where the lowest sole corner changes; their spikes, -3 to 18 times the weight within 15 ms, are no load a body
   follows): vertical force F and centre of pressure x_c;
2. the load of each foot: the feet on the floor in the plan (a sole corner within ``CONTACT_TOL_M``) carry F by the
   lever rule between the trailing foot's front and the leading foot's rear contact point (:func:`foot_loads`);
3. each loaded foot's heel and toe corner pairs carry its load by the lever rule about its own centre of pressure,
   each pair sinking to the depth where MuJoCo's rows carry it (:func:`corner_force_curve`, :func:`sole_sinks`);
4. the load-weighted sink of the sole under each foot's ankle, smoothed over ``SINK_SMOOTH_S``, is the static
   sink s_st; the secant F / s_st is the floor's stiffness k under the body at that instant;
5. the sink's dynamics (:func:`sink_dynamics`): the whole body as one mass M on that spring and the rows' damping
   c = k (B / R) / (K imp / R) (2 timeconst dampratio^2 beyond solimp's width, 0.024 s on the default floor, whose
   contacts mix the floor's 4 ms with the foot's default 20 ms timeconst), M s'' + c s' + k s = F_planned with the
   planned wrench unsmoothed: the plan's heel strikes, velocity jumps of its rigid floor, become the impacts a body
   on this floor goes through (about 40 ms) instead of jumps of the anchor's rate. At rest s = s_st. The pelvis is
   lowered by s, solved for the lowered height itself (:func:`_anchor_height`: the same equation, in which the heel
   strike is a step of the rigid plan's rate instead of an impulse that three samples of F must line up with).
   Left out: MuJoCo's soft constraint also resists the sink's acceleration by 1 / R per row (a = aref - R f;
   27 kg per corner of the foot), and the legs' hydraulic compliance is in series; on the default walk's
   heel strikes the body sinks about 2 mm deeper than this model and 2 mm less with the 1 / R mass added
   (docs/balance.md, "The sink's dynamics").

The joint angles, and so the cylinders' reference lengths, stay the plan's: only the pelvis path, the world
spring's anchor, moves. Taking the flat stance foot's tilt (the two pairs' sinks differ by up to 4 mm over the
0.29 m sole) into the ankle, or turning the anchor with the foot, was tried and made the spring's x force larger
(docs/balance.md, "The plan on the compliant floor").
"""

import mujoco
import numpy as np

from exo_mj import body
from exo_mj import constants as C

#: a planned sole corner this close to the floor (m) is on it
CONTACT_TOL_M = 0.5e-3
#: Gaussian smoothing (s, standard deviation) of the planned ground wrench and of the sinks
WRENCH_SMOOTH_S = 0.025
SINK_SMOOTH_S = 0.01
#: the depth (m) at which the rows' damping per stiffness is read: the walk's median sink (docs/balance.md)
DAMPING_DEPTH_M = 3e-3
#: the penetrations (m) at which the corner force is tabulated
_DEPTHS = np.linspace(0.0, 0.012, 49)


def corner_force_curve(model, geom, pose, depths=_DEPTHS, damping=False):
    """(depths (m), force (N)) of one corner of box ``geom`` (id) at rest on MuJoCo's floor: the normal force its
    contact's rows carry at zero acceleration and velocity, sum over the rows (pyramidal edges) of K imp |d| / R, read
    from MuJoCo's efc_KBIP and efc_R after ``pose(data, depth)`` has put the geom ``depth`` into the floor and
    ``mj_forward``; each contact of the geom gives one sample at its own depth. So the curve follows the model's
    solref, solimp, impratio and masses. ``damping``: also return the rows' damping per corner, sum of B / R
    (N s/m, the force per sink rate; (depths, force, damping))."""
    data = mujoco.MjData(model)
    samples = [(0.0, 0.0, 0.0)]
    for depth in depths[1:]:
        pose(data, depth)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        for c in range(data.ncon):
            con = data.contact[c]
            if geom not in (con.geom1, con.geom2) or con.efc_address < 0 or con.dist >= 0:
                continue
            rows = slice(con.efc_address, con.efc_address + (2 * (con.dim - 1) if con.dim > 1 else 1))
            kbip, r = data.efc_KBIP[rows], data.efc_R[rows]
            samples.append((-con.dist, float(np.sum(kbip[:, 0] * kbip[:, 2] * -con.dist / r)),
                            float(np.sum(kbip[:, 1] / r))))
    if len(samples) == 1:
        raise ValueError(f"geom {geom} made no contact with the floor at depths up to {depths[-1]} m")
    d, f, c = np.array(sorted(samples)).T
    if damping:
        return depths, np.interp(depths, d, f), np.interp(depths, d[1:], c[1:])
    return depths, np.interp(depths, d, f)


def foot_corner_curve(model, foot=0, damping=False):
    """:func:`corner_force_curve` of the sole of ``foot`` (0 left, 1 right): the ``standing`` keyframe lowered into
    the floor."""
    q0 = body.keyframe_qpos(model, "standing")
    az = model.jnt_qposadr[model.joint("root_z").id]
    name = body.FOOT_GEOMS[foot]
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    mujoco.mj_kinematics(model, data)
    lowest = float(min(body.sole_corner_heights(model, data, name)))

    def pose(d, depth):
        d.qpos[:] = q0
        d.qpos[az] += -lowest - depth

    return corner_force_curve(model, model.geom(name).id, pose, damping=damping)


def planned_ground_wrench(model, t, qpos):
    """(F_x, F_z, M) (each (k,); N, N, N m) the floor must supply to the motion qpos (k, nq) sampled at t (s):
    the root's generalised force of ``mj_inverse`` with the constraints off (rates by central differences), and
    M = x_c F_z, the moment about the world origin's vertical of the centre of pressure x_c on the floor z = 0."""
    m = body._copy_without_constraints(model)
    data = mujoco.MjData(m)
    qvel = np.gradient(qpos, t, axis=0)
    qacc = np.gradient(qvel, t, axis=0)
    dof = [m.jnt_dofadr[m.joint(j).id] for j in C.ROOT_JOINTS]
    jp = m.joint("root_pitch").id
    out = np.empty((len(t), 3))
    for k in range(len(t)):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[k], qvel[k], qacc[k]
        mujoco.mj_inverse(m, data)
        fx, fz, tau = data.qfrc_inverse[dof]
        a = data.xanchor[jp]
        tau_y = tau * data.xaxis[jp][1]  # the hinge's torque about +y
        # the wrench (fx, fz) at (x_c, 0): tau_y = (0 - a_z) fx - (x_c - a_x) fz
        out[k] = fx, fz, a[0] * fz - (tau_y + a[2] * fx)
    return out[:, 0], out[:, 1], out[:, 2]


def foot_loads(corners, fz, x_c, tol=CONTACT_TOL_M):
    """Vertical load (2, k) (N) and own centre of pressure x (2, k) (m) of each foot, from the whole support's F_z and
    x_c (k,) and the planned heel / toe corners (2, 2, k, 2): the feet with a corner within ``tol`` of the floor
    carry the load, shared by the lever rule between the trailing foot's front and the leading foot's rear contact
    point (half each where the feet's spans overlap); a foot's own centre of pressure is x_c clipped to its contact
    span, or that point where the load is shared between them."""
    k = fz.size
    x, z = corners[..., 0], corners[..., 1]  # (2 feet, 2 corners, k)
    on = z < tol
    big = 1e9
    lo = np.where(on, x, big).min(axis=1)  # each foot's rear contact x (2, k)
    hi = np.where(on, x, -big).max(axis=1)
    touching = on.any(axis=1)
    load = np.zeros((2, k))
    cop = np.where(touching, np.clip(x_c, lo, hi), np.nan)
    both = touching.all(axis=0)
    lead = np.argmax(np.where(touching, lo, -big), axis=0)  # the foot ahead (its rear point the furthest forward)
    trail = 1 - lead
    idx = np.arange(k)
    x_t, x_l = hi[trail, idx], lo[lead, idx]
    apart = x_l > x_t
    s = np.clip((x_c - x_t) / np.where(apart, x_l - x_t, 1.0), 0.0, 1.0)
    # feet side by side (their spans overlap): the load is not determined by statics; each carries half
    s = np.where(apart, s, 0.5)
    load[lead, idx] = np.where(both, s, touching[lead, idx]) * fz
    load[trail, idx] = np.where(both, 1.0 - s, touching[trail, idx]) * fz
    between = both & apart & (s > 0.0) & (s < 1.0)
    cop[lead, idx] = np.where(between, x_l, cop[lead, idx])
    cop[trail, idx] = np.where(between, x_t, cop[trail, idx])
    return load, cop


def sole_sinks(corners, load, cop, depths, force, tol=CONTACT_TOL_M):
    """Sink (2 feet, 2 [heel, toe], k) (m) of each foot's heel and toe corner pair under its load (2, k) (N): a flat
    foot's pairs carry it by the lever rule about the foot's own centre of pressure cop (2, k) (m), a foot on one edge
    carries it there; each pair sinks to the depth where two corners of the corner curve (depths (m), force (N) per
    corner) carry its share, linear beyond the curve's last point."""
    x, z = corners[..., 0], corners[..., 1]
    on = z < tol
    flat = on.all(axis=1)
    span = x[:, 1] - x[:, 0]
    w_toe = np.where(flat, np.clip((np.nan_to_num(cop) - x[:, 0]) / span, 0.0, 1.0), on[:, 1].astype(float))
    per_corner = np.stack([(1.0 - w_toe) * load, w_toe * load], axis=1) / 2.0
    slope = (depths[-1] - depths[-2]) / (force[-1] - force[-2])
    return np.where(per_corner > force[-1], depths[-1] + (per_corner - force[-1]) * slope,
                    np.interp(per_corner, force, depths))


def sink_under(corners, sinks, x, tol=CONTACT_TOL_M):
    """Sink (2, k) (m) of each foot's sole under the points x (2, k) (m): linear between the heel and toe pair of a
    flat foot, the edge's sink for a foot on one edge (it pivots there), 0 in the air."""
    on = corners[..., 1] < tol
    xh, xt = corners[:, 0, :, 0], corners[:, 1, :, 0]
    s = np.clip((x - xh) / (xt - xh), 0.0, 1.0)
    flat = sinks[:, 0] + s * (sinks[:, 1] - sinks[:, 0])
    return np.where(on.all(axis=1), flat, np.where(on[:, 0], sinks[:, 0], np.where(on[:, 1], sinks[:, 1], 0.0)))


def sink_dynamics(dt, mass, stiffness, damping, force, s0, v0=0.0):
    """Sink s (k,) (m) of a mass (kg) on the floor's spring-damper, M s'' + c s' + k s = F, from s0 (m) at the
    rate v0 (m/s): stiffness k (k,) (N/m), damping c (k,) (N s/m) and force F (k,) (N) on a grid of step dt (s);
    the average-acceleration (trapezoidal) Newmark scheme, unconditionally stable and exact for the impulse of F
    over a step. (A Python loop, once per reference: 15000 samples in ~0.05 s; the reference is cached.)"""
    n = force.size
    s = np.empty(n)
    s[0] = s0
    v = float(v0)
    a = (force[0] - stiffness[0] * s0) / mass
    stiffness, damping, force = (np.asarray(x, float).tolist() for x in (stiffness, damping, force))
    for i in range(1, n):
        k, c = stiffness[i], damping[i]
        a_new = (force[i] - c * (v + 0.5 * dt * a) - k * (s[i - 1] + dt * v + 0.25 * dt * dt * a)) / (
            mass + 0.5 * dt * c + 0.25 * dt * dt * k)
        s[i] = s[i - 1] + dt * v + 0.25 * dt * dt * (a + a_new)
        v += 0.5 * dt * (a + a_new)
        a = a_new
    return s


def _anchor_height(dt, mass, stiffness, damping, force, z_rigid, s0):
    """The pelvis height p = z - s (k,) (m) on the compliant floor, for the planned height z_rigid (k,) on the rigid
    floor and the sink s of :func:`sink_dynamics` (the same arguments): solved for p itself, in the base-excitation
    form M p'' + c p' + k p = k z + c z' - (F - M z''). The same equation, but the plan's heel strikes, where z has a
    kink and F the impulse that turns the body's velocity, enter as the step of c z' (z' by central differences):
    solved for s, the impulse (F from central differences, spread over three samples from one before the kink) and
    the kink did not line up, and p's rate glitched by 0.1 m/s for one body step at each heel strike. F - M z''
    (the bodies' motion relative to the pelvis) has no such impulse."""
    z_rate = np.gradient(z_rigid, dt)
    z_acc = np.gradient(z_rate, dt)
    rhs = stiffness * z_rigid + damping * z_rate - (force - mass * z_acc)
    return sink_dynamics(dt, mass, stiffness, damping, rhs, z_rigid[0] - s0, z_rate[0])


def _smooth(v, dt, sigma):
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(v, sigma / dt, axis=-1, mode="nearest")


def compensate(model, ref):
    """The reference ``ref`` (exo_mj.motion.Reference) with its pelvis path on MuJoCo's compliant floor (module
    docstring): returns (Reference, info); the joint angles and the cylinder lengths are ref's own arrays' values,
    the pelvis height (root_z) lowered. info: ``pelvis_drop_median_m``, ``pelvis_drop_max_m`` and ``sink_max_m``
    (the deepest corner pair, m)."""
    from exo_mj import balance_analysis, motion

    pl = motion._Planar(model)
    t, q = ref.t, ref.qpos
    dt = float(t[1] - t[0])
    _, fz_planned, moment = planned_ground_wrench(model, t, q)
    weight = balance_analysis.weight(model)
    fz = np.maximum(_smooth(fz_planned, dt, WRENCH_SMOOTH_S), 0.0)
    x_c = _smooth(moment, dt, WRENCH_SMOOTH_S) / np.maximum(fz, 0.05 * weight)
    corners, origin = pl.feet_in_world(q)
    load, cop = foot_loads(corners, fz, x_c)
    depths, force, damping = foot_corner_curve(model, damping=True)
    sinks = sole_sinks(corners, load, cop, depths, force)
    share = load / np.maximum(fz, 1e-9)
    static = _smooth(np.einsum("fk,fk->k", share, sink_under(corners, sinks, origin[..., 0])), dt, SINK_SMOOTH_S)
    # the sink's dynamics: the whole body as one mass on the soles' rows, the stiffness the static secant F / s
    # (the load split and the support as above), the damping the rows' B / R per K imp / R at DAMPING_DEPTH_M
    stiffness = _smooth(fz / np.maximum(static, 1e-4), dt, SINK_SMOOTH_S)
    ratio = np.interp(DAMPING_DEPTH_M, depths, damping) / (np.interp(DAMPING_DEPTH_M, depths, force) / DAMPING_DEPTH_M)
    az = model.jnt_qposadr[model.joint("root_z").id]
    drop = q[:, az] - _anchor_height(dt, float(model.body_mass.sum()), stiffness, ratio * stiffness, fz_planned,
                                     q[:, az], static[0])
    q_new = q.copy()
    q_new[:, az] -= drop
    info = {"pelvis_drop_median_m": float(np.median(drop)), "pelvis_drop_max_m": float(drop.max()),
            "sink_max_m": float(sinks.max())}
    return motion.Reference(t, q_new, ref.lengths.copy(), ref.description + ", pelvis path on the compliant floor"), \
        info
