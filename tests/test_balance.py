"""Balance (issue 14): the ground reactions recomputed from a recorded state obey Newton's law, the multibody ZMP
meets its analytic limits, the dynamically consistent walk closes its contacts exactly, the balance feedback writes
what its law says. All short: no coupled run here (tests/test_walk.py runs the walk)."""

import math

import mujoco
import numpy as np
import pytest

from exo_mj import balance, balance_analysis, balance_feedback, body, motion
from exo_mj import constants as C


@pytest.fixture(scope="module")
def model():
    return body.load_model(payload_kg=0.0, fuse_static=True)


def test_ground_reaction_obeys_newton(model):
    """At any state the recomputed floor forces equal M (a_com - g) in z and x (the only other external force,
    gravity, is known): checks the contact frames, signs and the per-foot sums against MuJoCo's own accelerations."""
    q = body.keyframe_qpos(model, "walk_start")
    q[model.jnt_qposadr[model.joint("root_z").id]] -= 0.004  # pressed 4 mm into the floor: both feet carry
    qs = np.tile(q, (3, 1))
    t = np.array([0.0, 1e-3, 2e-3])
    forces = np.tile(np.linspace(-300.0, 300.0, 10), (3, 1))
    gr = balance_analysis.ground_reactions(model, t, qs, forces)
    d = mujoco.MjData(model)
    d.qpos[:] = q
    d.ctrl[:10] = forces[0]
    mujoco.mj_forward(model, d)
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSubtreeCom(model, d, jac, 0)
    a_com = jac @ d.qacc  # qvel = 0: no Jdot term
    M = model.body_mass.sum()
    total = gr.foot[1].sum(axis=0)
    assert gr.foot[1, :, 1].min() > 0.0  # both feet on the floor
    np.testing.assert_allclose(total[1], M * (a_com[2] + 9.81), rtol=1e-6)
    np.testing.assert_allclose(total[0], M * a_com[0], atol=1e-6 * M * 9.81)
    assert not gr.other_bodies
    # the centre of pressure lies inside the hull of the contact points
    assert gr.hull[1, 0] <= gr.cop_x[1] <= gr.hull[1, 1]
    assert gr.zmp_x[1] == pytest.approx(gr.cop_x[1])  # no spring: ZMP = CoP


def test_foot_slides_count_sliding_not_rolling(model):
    """The slide of a foot (balance_analysis.foot_slides): the standing body moved 10 mm forward along the floor
    slides both feet by exactly 10 mm; turned rigidly by 0.1 rad about a floor point, every floor-level point of the
    body moves only vertically (v_x = w (z - 0) = 0), so it rolls and slides by 0, also with the translation added
    on top (then 10 mm again); moved 10 mm forward and back, the net slide is 0 and the excursion 10 mm. A stance
    interrupted for less than SLIP_GAP_S is one stance, for longer two."""
    q0 = body.keyframe_qpos(model, "standing")
    qa = {j: model.jnt_qposadr[model.joint(j).id] for j in C.ROOT_JOINTS}
    d = mujoco.MjData(model)
    t = np.arange(101) * 1e-3
    ramp = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])  # 0 -> 1 at rest at both ends
    there_and_back = np.sin(np.pi * t / t[-1]) ** 2  # 0 -> 1 -> 0

    def point(q, body_id, local):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        return d.xpos[body_id] + d.xmat[body_id].reshape(3, 3) @ local

    foot = model.body("left_foot").id
    d.qpos[:] = q0
    mujoco.mj_kinematics(model, d)
    P = d.xpos[foot] + np.array([0.08, 0.0, 0.0])
    P[2] = 0.0  # a floor point under the left sole
    local = d.xmat[foot].reshape(3, 3).T @ (P - d.xpos[foot])  # that point in the foot's frame

    def motion_of(alpha, shift, s=ramp):
        qs = np.tile(q0, (len(t), 1))
        for i in range(len(t)):
            qs[i, qa["root_pitch"]] += alpha * ramp[i]
            moved = point(qs[i], foot, local)  # where the turn took the floor point: bring it back, then shift
            qs[i, qa["root_x"]] += P[0] - moved[0] + shift * s[i]
            qs[i, qa["root_z"]] += P[2] - moved[2]
        return qs

    on = np.ones((len(t), 2), bool)
    for alpha, shift, s, net, excursion in ((0.0, 0.01, ramp, 0.01, 0.01), (0.1, 0.0, ramp, 0.0, 0.0),
                                            (0.1, 0.01, ramp, 0.01, 0.01), (0.0, 0.01, there_and_back, 0.0, 0.01)):
        slides = balance_analysis.foot_slides(model, t, motion_of(alpha, shift, s), on)
        for f in range(2):
            assert slides[f].shape == (1, 2)
            # measured: 1.2e-9 m with the turn (the trapezoidal rule of z_o d theta), 0 without
            np.testing.assert_allclose(slides[f][0], [net, excursion], rtol=0, atol=1e-8)
    qs = motion_of(0.0, 0.01)
    gap = on.copy()
    gap[40:60, 0] = False  # 20 ms off the floor: the same stance
    gap[10:80, 1] = False  # 70 ms: two stances
    left, right = balance_analysis.foot_slides(model, t, qs, gap)
    assert left.shape == (1, 2) and left[0, 0] == pytest.approx(0.01, abs=1e-8)
    assert right.shape == (2, 2) and right[:, 0].sum() < 0.01 - 1e-3  # the 70 ms off the floor did not count


def test_sole_heights_are_the_lowest_corners_of_the_foot_boxes(model):
    """balance_analysis.sole_heights against the lowest of the 8 corners of each foot box, posed by MuJoCo; and the
    body lowered by 3 mm lowers both soles by exactly that."""
    q = body.keyframe_qpos(model, "walk_start")
    q[model.jnt_qposadr[model.joint("root_pitch").id]] += 0.07  # tilted: a heel or a toe edge lowest
    low = q.copy()
    low[model.jnt_qposadr[model.joint("root_z").id]] -= 0.003
    h = balance_analysis.sole_heights(model, np.stack([q, low]))
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    for f, name in enumerate(body.FOOT_GEOMS):
        g = model.geom(name).id
        corners = d.geom_xpos[g] + (signs * model.geom_size[g]) @ d.geom_xmat[g].reshape(3, 3).T
        assert h[0, f] == pytest.approx(corners[:, 2].min(), abs=1e-14)
    np.testing.assert_allclose(h[1], h[0] - 0.003, atol=1e-14)


def test_spring_parts_split_a_known_spring_force():
    """balance_report.spring_parts on a constructed run: the body off a planned path by known errors, the force
    made as the spring makes it (k e + c (the plan's forward difference on its grid - the body's exact rate)), one
    500 N spike. The stiffness part is exact; the damper part and the residual carry only the central difference of
    the body's samples, h^2 / 6 times its third derivative; the heel-strike window is the
    spike's, 10 ms before to 40 ms after (the samples 1.5 ms apart: no window edge falls on one)."""
    from exo_mj import balance_report

    dt, w, c = 5e-4, 2000.0, 1e3
    om1, om2 = 2 * np.pi * 1.1, 2 * np.pi * 2.2

    def plan_at(tt):
        return np.stack([0.8 * tt + 0.01 * np.sin(om1 * tt), 0.9 + 0.005 * np.sin(om2 * tt)], axis=1)

    def plan_rate_at(tt):
        return np.stack([0.8 + 0.01 * om1 * np.cos(om1 * tt), 0.005 * om2 * np.cos(om2 * tt)], axis=1)

    plan = plan_at(np.arange(4100) * dt)
    k = np.arange(1333) * 3  # every third body step
    t = k * dt
    ph = om1 * t + 0.3
    e = np.stack([0.006 * np.sin(ph) + 0.001, np.full(t.size, 0.003)], axis=1)  # plan - body at the samples
    body_xz = plan_at(t) - e
    body_rate = plan_rate_at(t) - np.stack([0.006 * om1 * np.cos(ph), np.zeros(t.size)], axis=1)
    gains = np.array([[1e4, 1e4], [c, c]])
    damper = c * ((plan[k + 1] - plan[k]) / dt - body_rate)
    force = gains[0] * e + damper
    spike = (t > 1.0) & (t < 1.01)
    force[spike, 1] += 500.0
    p = balance_report.spring_parts(t, dt, plan, body_xz, gains, force, w)
    assert p["x_stiffness"] == pytest.approx(np.sqrt(np.mean((1e4 * e[:, 0]) ** 2)) / w, rel=1e-12)
    # the central difference's error h^2/6 |x'''| (twice that at the two ends, one-sided second order), x and z
    h2 = (3 * dt) ** 2 / 6
    third = np.array([om1 ** 3 * 0.016, om2 ** 3 * 0.005])  # bounds of the body's third derivatives (m/s^3)
    assert abs(p["x_damper"] - np.sqrt(np.mean(damper[:, 0] ** 2)) / w) < 2 * c * h2 * third[0] / w
    spiked = np.zeros_like(force)
    spiked[spike, 1] = 500.0
    assert abs(p["residual"] - np.sqrt(np.mean((spiked ** 2).sum(axis=1))) / w) < 2 * c * h2 * np.hypot(*third) / w
    assert p["z_mean"] == pytest.approx(force[:, 1].mean() / w, rel=1e-12)
    window = (t > t[spike][0] - 0.01) & (t < t[spike][-1] + 0.04)  # 0.9905-1.0495 s: the samples 661-699
    assert window.sum() == 39 and p["strike_time_share"] == pytest.approx(window.mean(), rel=1e-12)
    f2 = (force ** 2).sum(axis=1)
    assert p["rms_outside_strikes"] == pytest.approx(np.sqrt(f2[~window].mean()) / w, rel=1e-12)
    assert p["strike_share_of_mean_square"] == pytest.approx(f2[window].sum() / f2.sum(), rel=1e-12)


def test_zmp_is_undefined_while_the_support_carries_almost_nothing(model):
    """The body held 0.1 m above the floor by the spring alone (no contact): a spring carrying 100 N puts the ZMP
    under the pitch hinge's anchor (its force acts there; no couple, no x force), in both twins; carrying 5 N (under
    ZMP_MIN_SUPPORT_FRACTION of the weight: a denominator like the one that once gave a margin of -20.8 m) it is
    NaN."""
    q = body.keyframe_qpos(model, "walk_start")
    q[model.jnt_qposadr[model.joint("root_z").id]] += 0.1
    qs = np.tile(q, (3, 1))
    t = np.array([0.0, 1e-3, 2e-3])
    forces = np.zeros((3, 10))
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    xs = d.xanchor[model.joint("root_pitch").id][0]
    weight = model.body_mass.sum() * 9.81
    assert 5.0 < balance_analysis.ZMP_MIN_SUPPORT_FRACTION * weight < 100.0
    for carried, defined in ((100.0, True), (5.0, False)):
        spring = np.tile([0.0, carried, 0.0], (3, 1))
        for compiled in (True, False):
            gr = balance_analysis.ground_reactions(model, t, qs, forces, spring, compiled=compiled)
            assert np.all(gr.foot == 0.0) and np.isnan(gr.hull[1]).all()
            if defined:
                assert gr.zmp_x[1] == pytest.approx(xs, abs=1e-12), compiled
            else:
                assert np.isnan(gr.zmp_x[1]), compiled


def test_zmp_of_the_spring_wrench():
    """ZMP with a world spring: the floor point where ground + spring wrench have no moment (a hand computation)."""
    # one contact at x = 0.1 carrying 1000 N; a spring pushing 100 N forward at 1 m height and 50 N up, no couple:
    # p (1000 + 50) = 0.1 * 1000 + x_s * 50 - 1.0 * 100  with x_s = 0.3
    p = (0.1 * 1000 + 0.3 * 50 - 1.0 * 100) / 1050
    assert p == pytest.approx(15 / 1050)


def test_multibody_zmp_limits():
    """Static: the ZMP is the centre of mass. A point mass on x = A sin(w t) at height h (the cart-table):
    p = x (1 + h w^2 / g). A spinning body at rest adds - I theta'' / (m g)."""
    n, T = 400, 2.0
    t = np.arange(n) * T / n
    dt = T / n
    mass, I = np.array([2.0]), np.array([0.5])
    still = np.tile([[[0.3, 0.9]]], (n, 1, 1))
    p = balance.multibody_zmp(mass, I, still, np.zeros((n, 1)), dt, 0.0)
    np.testing.assert_allclose(p, 0.3, atol=1e-12)
    w, A, h = 2 * math.pi / T, 0.05, 0.8
    x = A * np.sin(w * t)
    cart = np.stack([x, np.full(n, h)], axis=1)[:, None, :]
    p = balance.multibody_zmp(mass, I, cart, np.zeros((n, 1)), dt, 0.0)
    np.testing.assert_allclose(p, x * (1 + h * w**2 / 9.81), atol=2e-5)  # central differences, O(dt^2)
    th = 0.2 * np.sin(w * t)
    p = balance.multibody_zmp(mass, I, still, th[:, None], dt, 0.0)
    np.testing.assert_allclose(p, 0.3 + I[0] * 0.2 * w**2 * np.sin(w * t) / (2.0 * 9.81), atol=2e-5)


def test_multibody_zmp_of_a_heaving_point_mass_is_its_x():
    """A point mass at fixed x moving only vertically has its ZMP at x, whatever its vertical acceleration:
    p = m x (z'' + g) / (m (z'' + g)); both forms, periodic and open (the session-6 stop found the periodic one's
    denominator M (sum m z'' + g), docs/balance.md)."""
    n, T = 400, 2.0
    t = np.arange(n) * T / n
    mass, I = np.array([70.0]), np.array([1.0])
    heave = np.stack([np.full(n, 0.1), 1.0 + 0.02 * np.sin(8 * math.pi * t / T)], axis=1)[:, None, :]
    for shift in (0.0, None):
        p = balance.multibody_zmp(mass, I, heave, np.zeros((n, 1)), T / n, shift)
        np.testing.assert_allclose(p, 0.1, atol=1e-6)


def test_double_support_closes_exactly(model):
    """The planner's Newton closure pins the leading heel and the trailing toe a step apart (to round-off)."""
    kin = balance._Kin(model, 0.3, 0.35)
    ph = np.linspace(0.0, motion.FOOT_FLAT, 7)
    q = kin.angles(ph, np.full(ph.size, 0.08))
    for side in ("left", "right"):
        q[:, kin.adr[side, "ankle"]] = kin.flat_ankle(q, side)
    res = kin.close_double_support(q, 0.31)
    assert res.max() < 1e-9
    lh, lt, rh, rt = kin.corners(q)
    np.testing.assert_allclose(lh[:, 0] - rt[:, 0], 0.31, atol=1e-9)
    np.testing.assert_allclose(lh[:, 1], rt[:, 1], atol=1e-9)


def test_stance_heel_off_pivots_on_the_toe(model):
    """The planner's stance heel-off (balance._heel_off_profile): the stance foot's pitch is heel_off s^2 from its
    start to the heel strike, and in the planner's world frame (balance._full_cycle) its toe stays where the flat
    foot had it, on the floor, while the heel rises by the foot length times sin(pitch) (to round-off)."""
    kin = balance._Kin(model, 0.3, 0.35)
    half_cycle, _ = balance._half_cycle_model(kin, motion.FOOT_FLAT, 10, 6, heel_off=0.15)
    u = np.concatenate([np.full(10, 0.08), np.zeros(6), [0.0, 0.15]])  # the last: the heel-off's pitch (rad)
    n = 60
    ph = np.arange(n) / (2 * n)
    q = half_cycle(u, ph)[0]
    lh, lt, _, _ = kin.corners(q)
    pitch = np.arctan2(lh[:, 1] - lt[:, 1], lt[:, 0] - lh[:, 0])  # > 0: heel up
    ss = ph >= motion.FOOT_FLAT
    s = np.clip((ph - balance.HEEL_OFF_START) / (0.5 - balance.HEEL_OFF_START), 0.0, 1.0)
    np.testing.assert_allclose(pitch[ss], 0.15 * s[ss] ** 2, atol=1e-12)
    ho = ph >= balance.HEEL_OFF_START
    _, _, (wlh, wlt, _, _), _ = balance._full_cycle(kin, model, q, n, ho)
    foot_len = np.hypot(*(lt[0] - lh[0]))
    flat = ss & ~ho
    np.testing.assert_allclose(wlt[:n][ss], np.tile([foot_len, 0.0], (ss.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(wlh[:n][flat], 0.0, atol=1e-12)
    np.testing.assert_allclose(wlh[:n][ho, 1], foot_len * np.sin(pitch[ho]), atol=1e-12)
    lo, hi = balance._support_bounds(ph < motion.FOOT_FLAT, wlh, wlt, wlt, n, ho, 0.03)
    np.testing.assert_allclose(lo[ho] + 0.03, wlt[:n][ho, 0])  # the ZMP's target: the toe line
    np.testing.assert_allclose(hi[ho] - 0.03, wlt[:n][ho, 0])


def test_heel_off_reference_pivots_on_the_toe_and_lands_without_a_jump(model):
    """The walk reference of the shipped heel-off plan (heel_off 0.15; motion.walk): in the stance heel-off the
    stance toe stays put on the floor (MuJoCo's own kinematics of the reference, 1e-6 m) while its heel rises; no
    sole corner goes below the floor; the reference pelvis moves at most 0.4 mm per 2 ms sample (0.2 m/s above the
    gait's speed) across the heel strikes: the landing is exact in x and continuous in the export."""
    sol = balance.planned_walk(model, 1.8, heel_off=0.15)  # models/solves/ (a fresh solve takes ~11 min)
    assert sol.info["heel_off"] > 0.05 and sol.info["export"] == "piecewise"
    dt = 0.002
    ref = motion.walk(model, dt, 1.8, stride_time=1.8, solution=sol)
    c = motion.sole_corners_along(model, ref.qpos)
    phase = (ref.t / 1.8 + 1e-9) % 1.0
    lifted = (phase > balance.HEEL_OFF_START + 0.01) & (phase < 0.495)
    toe, heel = c[lifted, 0, 2:, :], c[lifted, 0, :2, 2]  # left foot: corners (+x) toe, (-x) heel
    assert np.ptp(toe[:, :, 0], axis=0).max() < 1e-6 and np.abs(toe[:, :, 2]).max() < 1e-6
    assert heel.min() > 1e-4 and np.all(np.diff(heel[:, 0]) > 0)  # up, and rising to the heel strike
    assert c[..., 2].min() > -1e-6
    ax, az, _ = motion._root_adr(model)
    speed = np.diff(ref.qpos[:, ax]) / dt
    assert np.abs(speed - np.median(speed)).max() < 0.4 and np.abs(np.diff(ref.qpos[:, az])).max() < 4e-4


def test_feedback_law(model):
    """With the measured state on the plan the kernel writes the planned lengths; a pelvis pitch error e turns the
    hips of the feet on the floor by -K_p e (through each hip cylinder's moment arm)."""
    dt = 0.002
    ref = motion.standup(model, dt, 0.1)
    gains = (0.0, 0.0, 0.5, 0.0)
    fb = balance_feedback.make_feedback(model, ref, gains, 0.1, body.cylinder_length_range(model))
    d = mujoco.MjData(model)
    k = 10
    d.qpos[:] = ref.qpos[k]
    mujoco.mj_forward(model, d)
    lengths = np.array(ref.lengths, order="C")
    qvel = np.zeros(model.nv)
    qvel[model.jnt_dofadr[model.joint("root_pitch").id]] = fb.args[8][k]  # the planned pitch rate
    fb.kernel(k, False, dt, d.qpos, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
    np.testing.assert_allclose(lengths, ref.lengths, atol=1e-12)
    e = 0.02
    q = d.qpos.copy()
    q[model.jnt_qposadr[model.joint("root_pitch").id]] += e
    fb.kernel(k, False, dt, q, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
    arms, share = fb.args[1], fb.args[2]
    for s, side in enumerate(C.SIDES):
        i = C.CYLINDERS.index(f"{side}_hip_cyl")
        for row in (k, k + 1):
            assert lengths[row, i] - ref.lengths[row, i] == pytest.approx(-0.5 * e * share[k, s] * arms[row, i],
                                                                          rel=1e-9)
    assert share[k].sum() == pytest.approx(1.0)


@pytest.fixture(scope="module")
def plan_corners(model):
    """The default walk's plan (the shipped solve, the scenario's heel-off) on a fine grid of the first half cycle:
    phases, qpos, corners."""
    from exo_mj import scenario as scn

    sol = balance.planned_walk(model, 1.8, heel_off=scn.load("scenarios/walk.toml").motion.heel_off)
    kin = balance._Kin(model, 0.3, 0.35)
    ph = np.arange(2400) / 4800  # [0, 0.5): left heel strike to right heel strike
    q = motion.walk_angles(model, ph, sol.pitch, sol.ankle_offset, 0.3, 0.35)
    return sol, kin, ph, q, kin.corners(q)


def test_planned_walk_keeps_its_contacts(model, plan_corners):
    """In double support the leading heel and the trailing toe stay a step apart on one level (0.5 / 1 mm: the
    closure is exact at the solver's samples, the shipped spline interpolates between them) and the leading toe never
    dips below its heel (the heel rocker; the former plan let it 16 mm through the floor); in single support the
    stance sole is flat (to the heel-off, where its pitch is the heel-off's, 0.5 mrad) and the swing foot above its
    lowest corner; the ankles inside their joint range."""
    sol, kin, ph, q, (lh, lt, rh, rt) = plan_corners
    ff = motion.FOOT_FLAT
    ds, ss = ph < ff - 1e-3, (ph > ff + 1e-3) & (ph < 0.49)
    psi = balance._heel_off_profile(ph, sol.info.get("heel_off", 0.0), balance.HEEL_OFF_START)
    pitch = np.arctan2(lh[:, 1] - lt[:, 1], lt[:, 0] - lh[:, 0])  # the stance foot's, > 0 heel up
    np.testing.assert_allclose(pitch[ss], psi[ss], atol=5e-4)
    floor = np.minimum(lh[:, 1], lt[:, 1])
    np.testing.assert_allclose(lh[ds, 0] - rt[ds, 0], sol.info["s0"], atol=5e-4)
    np.testing.assert_allclose(lh[ds, 1], rt[ds, 1], atol=1e-3)
    assert (lt[ds, 1] - lh[ds, 1]).min() > -1e-4
    flat = ss & (psi == 0.0)
    assert np.abs(lt[flat, 1] - lh[flat, 1]).max() < 1e-4
    assert (np.minimum(rh[ss, 1], rt[ss, 1]) - floor[ss]).min() > -1e-4
    lo, hi = model.jnt_range[model.joint("left_ankle").id]
    for side in ("left", "right"):
        a = q[:, kin.adr[side, "ankle"]]
        assert lo < a.min() and a.max() < hi


def test_planned_swing_heel_lands_at_heel_strike(model, plan_corners):
    """The swing heel stays above the stance sole until the heel strike at 50 % and lands there, on the sole's level
    and a step ahead of the stance heel (the step follows from the landing, balance._half_cycle_model's s0): the
    exported plan at 50 %- is the double support's start at 0 %+ (mirrored), so the reference pelvis, which the
    carrying heel holds (motion.walk), neither jumps nor spikes in rate across the switch of heels."""
    sol, kin, ph, q, (lh, lt, rh, rt) = plan_corners
    late = ph > 0.49
    assert (rh[late, 1] - lh[late, 1]).min() > -2e-5
    end = kin.corners(motion.walk_angles(model, np.array([0.5 - 1e-9]), sol.pitch, sol.ankle_offset, 0.3, 0.35))
    assert abs(end[2][0, 1] - end[0][0, 1]) < 5e-5
    assert abs(end[2][0, 0] - end[0][0, 0] - sol.info["step"]) < 1e-5
    # the pelvis rate relative to the carrying heel across the heel strike: its spread under 0.05 m/s
    # (the former plan missed the landing by 0.6 mm and its spline spread that over 3.75 ms: +0.2 m/s)
    around = 0.5 + np.arange(-200, 201) * 2.5e-5
    c = kin.corners(motion.walk_angles(model, around % 1.0, sol.pitch, sol.ankle_offset, 0.3, 0.35))
    carry = np.where(around < 0.5, c[0][:, 0], c[2][:, 0] - sol.info["step"])
    rate = -np.diff(carry) / np.diff(around) / 1.8
    assert np.ptp(rate) < 0.05


def test_pelvis_path_feedback_moves_the_pelvis_back(model):
    """The pelvis-path strategy: with the measured state on the plan it writes the planned lengths; a pelvis found
    e ahead of its planned path turns hip, knee and ankle of each leg on the floor so that, by the forward
    kinematics with the foot held, the pelvis moves back by K_s e (x) and stays put in z and pitch, up to what the
    damped inverse leaves undone, once the command's first-order low-pass has settled."""
    dt = 0.002
    ref = motion.standup(model, dt, 0.1)
    K = 1.5
    fb = balance_feedback.make_feedback(model, ref, (0.0, 0.0, 0.0, 0.0, K, 0.0), 0.1,
                                        body.cylinder_length_range(model))
    d = mujoco.MjData(model)
    k = 20
    d.qpos[:] = ref.qpos[k]
    mujoco.mj_forward(model, d)
    root_q = [model.jnt_qposadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    root_v = [model.jnt_dofadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    qvel = np.zeros(model.nv)
    qvel[root_v] = fb.args[14][k]  # the planned pelvis rates
    lengths = np.array(ref.lengths, order="C")
    fb.kernel(k, False, dt, d.qpos, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
    np.testing.assert_allclose(lengths, ref.lengths, atol=1e-12)
    e = 1e-3  # m, the pelvis ahead of the plan
    q = d.qpos.copy()
    q[root_q[0]] += e
    fb.kernel(k, False, dt, q, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
    arms = fb.args[1]
    # the command is low-passed: after one step the first-order lag has passed 1 - exp(-dt / tau) of it ...
    i = C.CYLINDERS.index("left_knee_cyl")
    first = lengths[k, i] - ref.lengths[k, i]
    for _ in range(400):  # ... and after 400 steps (0.8 s = 40 tau) all of it
        fb.kernel(k, False, dt, q, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
    assert first == pytest.approx((1 - math.exp(-dt / balance_feedback.POSE_FILTER_S))
                                  * (lengths[k, i] - ref.lengths[k, i]), rel=1e-9)
    feet = [model.body(f"{s}_foot").id for s in C.SIDES]

    def rel(qq, foot):
        d.qpos[:] = qq
        mujoco.mj_kinematics(model, d)
        R = d.xmat[foot].reshape(3, 3)
        return np.array([qq[root_q[0]] - d.xpos[foot, 0], qq[root_q[1]] - d.xpos[foot, 2],
                         qq[root_q[2]] - math.atan2(R[0, 2], R[0, 0])])

    for s, side in enumerate(C.SIDES):
        qc = ref.qpos[k].copy()
        for jt in ("hip", "knee", "ankle"):
            i = C.CYLINDERS.index(f"{side}_{jt}_cyl")
            dq = (lengths[k, i] - ref.lengths[k, i]) / arms[k, i]
            assert dq != 0.0
            qc[model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] += dq
        q0 = ref.qpos[k]
        moved = rel(qc, feet[s]) - rel(q0, feet[s])
        # the damped inverse J^T (J J^T + l^2)^-1 leaves at most l^2 / (s_min^2 + l^2) of the command undone,
        # s_min the smallest singular value of the leg's pose Jacobian (recomputed here by finite differences)
        J = np.empty((3, 3))
        for c, jt in enumerate(("hip", "knee", "ankle")):
            qq = q0.copy()
            qq[model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] += 1e-6
            J[:, c] = (rel(qq, feet[s]) - rel(q0, feet[s])) / 1e-6
        lam2 = balance_feedback.DAMP_POSE**2
        bound = lam2 / (np.linalg.svd(J, compute_uv=False).min() ** 2 + lam2) * K * e
        assert np.linalg.norm(moved - [-K * e, 0.0, 0.0]) <= bound + 1e-7  # + the linearisation over 1.5 mm
        assert moved[0] < -0.9 * K * e


def test_pelvis_path_feedback_origin_and_integral(model, monkeypatch):
    """The pelvis-path strategy's odometry starts where the feet stand: a body found shifted by s with its feet
    (a foot that crept on the floor while settling) writes the planned lengths; a pelvis then e ahead of that origin
    is corrected as e. The integral term after n steps of a constant error is I_s e n dt (before the command's
    first-order lag, recomputed here), bounded by INTEGRAL_MAX_M."""
    dt = 0.002
    ref = motion.standup(model, dt, 0.1)
    rng = body.cylinder_length_range(model)
    k = 20
    d = mujoco.MjData(model)
    root_q = [model.jnt_qposadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    root_v = [model.jnt_dofadr[model.joint(j).id] for j in C.ROOT_JOINTS]
    i = C.CYLINDERS.index("left_knee_cyl")
    s, e = 3e-3, 1e-3  # m: the start shift of the whole body, then the pelvis error

    def run(gains, n, shift, err):
        fb = balance_feedback.make_feedback(model, ref, (0.0, 0.0, 0.0, 0.0, *gains), 0.1, rng)
        q = ref.qpos[k].copy()
        q[root_q[0]] += shift
        d.qpos[:] = q
        mujoco.mj_forward(model, d)  # the feet shifted with the body
        qvel = np.zeros(model.nv)
        qvel[root_v] = fb.args[14][k]
        lengths = np.array(ref.lengths, order="C")
        fb.kernel(k, False, dt, d.qpos, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
        first = lengths[k, i] - ref.lengths[k, i]
        q[root_q[0]] += err  # the pelvis moves from the origin, the feet stay
        for _ in range(n):
            fb.kernel(k, False, dt, q, qvel, d.subtree_com, d.xpos, lengths, *fb.args)
        return first, lengths[k, i] - ref.lengths[k, i]

    first, _ = run((1.5, 0.0, 0.0), 0, s, 0.0)
    assert first == 0.0  # the shifted start is the origin: no correction
    _, prop = run((1.0, 0.0, 0.0), 400, s, e)  # settled proportional command -e
    _, ref_prop = run((1.0, 0.0, 0.0), 400, 0.0, e)
    assert prop == pytest.approx(ref_prop, rel=1e-6) and prop != 0.0
    I_s, n = 5.0, 50
    a = math.exp(-dt / balance_feedback.POSE_FILTER_S)
    y = 0.0
    for m in range(1, n + 1):
        y = a * y + (1 - a) * (-I_s * e * m * dt)
    _, integ = run((0.0, 0.0, I_s), n, s, e)
    assert integ == pytest.approx(prop * y / -e, rel=1e-6)
    # bounded: I_s e n dt far beyond INTEGRAL_MAX_M, the settled command is the bound (a smaller bound here, so
    # that no joint correction reaches max_angle)
    monkeypatch.setattr(balance_feedback, "INTEGRAL_MAX_M", 4e-3)
    _, held = run((0.0, 0.0, 100.0), 2000, s, 10 * e)
    _, ref10 = run((1.0, 0.0, 0.0), 400, s, 10 * e)
    assert held == pytest.approx(ref10 * balance_feedback.INTEGRAL_MAX_M / (10 * e), rel=1e-3)
