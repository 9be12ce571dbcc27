"""The planned pelvis path on MuJoCo's compliant floor (exo_mj/floor_compliance.py): the corner springs against
MuJoCo's own resting contact, the planned wrench against statics, the load split and the sinks against the lever
rule, and the compensated walk reference against its parts."""
import mujoco
import numpy as np
import pytest

from exo_mj import balance_analysis, body, motion
from exo_mj import floor_compliance as fc

# a box on the floor with the exoskeleton's foot contact (models/exo.xml's "collision" class, MuJoCo's default
# solref / solimp), on a vertical slide: it can only sink
BOX = """
<mujoco>
  <option timestep="0.0005"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="box" pos="0 0 0.1">
      <joint name="z" type="slide" axis="0 0 1" damping="0"/>
      <geom name="sole" type="box" size="0.143 0.058 0.006" mass="{mass}" condim="3" friction="1 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model():
    return body.load_model()


@pytest.mark.parametrize("mass", [2.0, 20.0])
def test_corner_curve_carries_a_resting_box(mass):
    """A box let come to rest on the floor by MuJoCo's dynamics (6 s) sinks to the depth at which the corner curve,
    read from the constraint rows' K imp |d| / R, carries a quarter of its weight on each of its 4 corners (to 1e-6 of
    the weight; the box does not touch anywhere else)."""
    m = mujoco.MjModel.from_xml_string(BOX.format(mass=mass))
    g = m.geom("sole").id

    def pose(d, depth):
        d.qpos[0] = -0.1 + 0.006 - depth  # the body at 0.1, the sole's bottom 0.006 below it

    data = mujoco.MjData(m)
    data.qpos[0] = -0.1 + 0.006
    for _ in range(12000):
        mujoco.mj_step(m, data)
    assert abs(data.qvel[0]) < 1e-9
    sink = -(0.1 + data.qpos[0] - 0.006)
    assert data.ncon == 4 and sink > 1e-5
    weight = mass * 9.81
    depths, force = fc.corner_force_curve(m, g, pose, depths=np.array([0.0, sink]))  # read at the sink itself
    np.testing.assert_allclose(4 * force[1], weight, rtol=1e-6)


def test_planned_wrench_of_a_still_posture_is_the_weight_under_the_centre_of_mass(model):
    """Standing still: the floor supplies the weight, no shear, at the centre of mass's x (1e-9)."""
    q = np.tile(body.keyframe_qpos(model, "standing"), (5, 1))
    fx, fz, moment = fc.planned_ground_wrench(model, np.arange(5) * 0.001, q)
    data = mujoco.MjData(model)
    data.qpos[:] = q[0]
    mujoco.mj_forward(model, data)
    weight = balance_analysis.weight(model)
    np.testing.assert_allclose(fz, weight, rtol=1e-9)
    np.testing.assert_allclose(fx, 0.0, atol=1e-9 * weight)
    np.testing.assert_allclose(moment / fz, data.subtree_com[0][0], atol=1e-9)


def _corners(heel_x, toe_x, heel_z=0.0, toe_z=0.0):
    """(2, k, 2) corners of one foot over k samples."""
    k = len(heel_x)
    return np.stack([np.stack([heel_x, np.full(k, heel_z)], -1), np.stack([toe_x, np.full(k, toe_z)], -1)])


def test_foot_loads_follow_the_lever_rule():
    """Single support: the stance foot carries all at x_c clipped to its sole. Double support, the trailing foot on
    its toe at 0 and the leading on its heel at 0.6 m: x_c = 0.15 m gives 3/4 and 1/4, and the loads' moment is
    F x_c. Feet side by side: half each."""
    f = np.array([1000.0, 1000.0, 1000.0])
    x_c = np.array([0.05, 0.15, 0.5])
    stance = _corners(np.full(3, -0.1), np.full(3, 0.2))
    swing = _corners(np.full(3, 0.4), np.full(3, 0.7), 0.05, 0.05)
    load, cop = fc.foot_loads(np.stack([stance, swing]), f, x_c)
    np.testing.assert_array_equal(load, [[1000.0] * 3, [0.0] * 3])
    np.testing.assert_array_equal(cop[0], [0.05, 0.15, 0.2])
    trail = _corners(np.full(3, -0.29), np.zeros(3), heel_z=0.05)
    lead = _corners(np.full(3, 0.6), np.full(3, 0.89), toe_z=0.08)
    load, cop = fc.foot_loads(np.stack([lead, trail]), f, x_c)
    np.testing.assert_allclose(load[:, 1], [250.0, 750.0], rtol=1e-15)
    np.testing.assert_allclose((load * cop).sum(axis=0)[:2], f[:2] * x_c[:2], rtol=1e-15)
    np.testing.assert_allclose(load.sum(axis=0), f, rtol=1e-15)
    side = _corners(np.full(3, -0.1), np.full(3, 0.2))
    load, _ = fc.foot_loads(np.stack([side, side]), f, x_c)
    np.testing.assert_array_equal(load, np.full((2, 3), 500.0))


def test_sole_sinks_on_linear_corners():
    """Corners of 2e5 N/m: a flat foot loaded at its middle sinks F / (4 k) at heel and toe, at its heel F / (2 k)
    there and 0 at the toe; a foot on its toe edge sinks F / (2 k) there. The sink under a point of the flat sole is
    linear between the pairs, at the edge foot its edge's."""
    k = 2e5
    depths = np.linspace(0, 0.01, 11)
    force = k * depths
    flat = _corners(np.zeros(3), np.full(3, 0.3))
    toe = _corners(np.zeros(3), np.full(3, 0.3), heel_z=0.02)
    corners = np.stack([flat, toe])
    load = np.full((2, 3), 1000.0)
    cop = np.array([[0.15, 0.0, 0.3], [0.3, 0.3, 0.3]])
    sinks = fc.sole_sinks(corners, load, cop, depths, force)
    np.testing.assert_allclose(sinks[0, :, 0], [1000 / (4 * k)] * 2, rtol=1e-12)
    np.testing.assert_allclose(sinks[0, :, 1], [1000 / (2 * k), 0.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sinks[1, :, 0], [0.0, 1000 / (2 * k)], rtol=1e-12, atol=1e-15)
    under = fc.sink_under(corners, sinks, np.array([[0.1] * 3, [0.1] * 3]))
    np.testing.assert_allclose(under[0, 1], (2 / 3) * 1000 / (2 * k), rtol=1e-12)
    np.testing.assert_allclose(under[1], 1000 / (2 * k), rtol=1e-12)
    # beyond the curve's last point (2 kN per corner) the sink grows at its last slope
    far = fc.sole_sinks(corners, np.full((2, 3), 1e4), cop, depths, force)
    np.testing.assert_allclose(far[0, :, 1], [1e4 / (2 * k), 0.0], rtol=1e-12, atol=1e-15)


def test_compensated_reference_lowers_the_pelvis_only(model):
    """Standing still for 0.2 s: the joints and lengths are the reference's, and the pelvis is lowered by the sink
    of each foot's sole under its ankle, each foot carrying half the weight at the centre of mass's x (the lever
    rule about its own centre of pressure on the corner curve of the default floor, 199 kN/m per corner beyond the
    first millimetre, recomputed here)."""
    t = np.arange(400) * 5e-4
    q = np.tile(body.keyframe_qpos(model, "standing"), (len(t), 1))
    ref = motion.Reference(t, q, body.joint_reference_to_lengths(model, q), "standing")
    new, info = fc.compensate(model, ref)
    az = model.jnt_qposadr[model.joint("root_z").id]
    others = np.arange(model.nq) != az
    np.testing.assert_array_equal(new.qpos[:, others], q[:, others])
    np.testing.assert_array_equal(new.lengths, ref.lengths)
    depths, force = fc.foot_corner_curve(model)
    k = (force[-1] - force[-5]) / (depths[-1] - depths[-5])
    assert 1.5e5 < k < 2.5e5  # the default floor's corners beyond solimp's 1 mm width (docs/balance.md)
    data = mujoco.MjData(model)
    data.qpos[:] = q[0]
    mujoco.mj_forward(model, data)
    x_com = data.subtree_com[0][0]
    expected = []
    for f in range(2):
        heel, toe = motion._Planar(model).feet(q[:1])[0][f]
        x0 = q[0, model.jnt_qposadr[model.joint("root_x").id]] + model.body_pos[model.body("pelvis").id][0]
        xh, xt = heel[0, 0] + x0, toe[0, 0] + x0
        share_toe = np.clip((x_com - xh) / (xt - xh), 0, 1)
        half = balance_analysis.weight(model) / 2
        r_h, r_t = np.interp([(1 - share_toe) * half / 2, share_toe * half / 2], force, depths)
        xa = data.xpos[model.body(("left_foot", "right_foot")[f]).id][0]
        expected.append(r_h + (xa - xh) / (xt - xh) * (r_t - r_h))
    np.testing.assert_allclose(q[:, az] - new.qpos[:, az], np.mean(expected), rtol=1e-6)
    assert info["pelvis_drop_max_m"] == pytest.approx(np.mean(expected), rel=1e-6)


def test_sink_dynamics_against_the_damped_oscillator():
    """The sink's recursion (exo_mj.floor_compliance.sink_dynamics) for constant coefficients: a step of force on a
    mass at rest follows the analytic step response of the damped oscillator (the walk's numbers: 207 kg on a flat
    foot's 0.8 MN/m, damping ratio 0.4; within 0.2 % of the static sink at the walk's 0.5 ms step, the scheme's
    O((w dt)^2) phase error), and settles on F / k; an impulse J in one step sets the rate J / M."""
    mass, k, c, dt = 207.0, 8e5, 0.4 * 2 * np.sqrt(8e5 * 207.0), 5e-4
    t = np.arange(2000) * dt
    f = np.full(t.size, 1000.0)
    f[0] = 0.0
    s = fc.sink_dynamics(dt, mass, np.full(t.size, k), np.full(t.size, c), f, 0.0)
    wn = np.sqrt(k / mass)
    zeta = c / (2 * np.sqrt(k * mass))
    wd = wn * np.sqrt(1 - zeta**2)
    # the force steps between samples 0 and 1 (trapezoidal: half of it over the first step)
    tau = np.maximum(t - 0.5 * dt, 0.0)
    exact = 1000.0 / k * (1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta * wn / wd * np.sin(wd * tau)))
    np.testing.assert_allclose(s, exact, atol=2e-3 * 1000.0 / k)
    assert s[-1] == pytest.approx(1000.0 / k, rel=1e-9)
    impulse = np.zeros(40)
    impulse[1] = 50.0 / dt  # the trapezoid gives sample 1 half of each of its two steps: 50 N s in all
    s = fc.sink_dynamics(dt, mass, np.zeros(40), np.zeros(40), impulse, 0.0)
    np.testing.assert_allclose(np.diff(s[2:]) / dt, 50.0 / mass, rtol=1e-12)


def test_anchor_height_through_a_heel_strike_kink():
    """The pelvis height on the compliant floor (floor_compliance._anchor_height) where the rigid plan's height has
    a kink, its rate turning from -0.3 to +0.14 m/s between two samples (the default walk's heel strike) and F the
    plan's vertical force M (z'' + g) with z'' by central differences (as planned_ground_wrench's): the exact sink
    takes the impulse M dv at the kink, s = s0 + dv h(t) (h the damped oscillator's impulse response), so the
    anchor's rate z' - s' is continuous. The discrete anchor's rate (forward differences, as the world spring reads
    it) follows it to 1 % of dv at every step; the sink solved for directly (sink_dynamics on F) misses by over 20 %
    for one step (the impulse, spread over three samples from one before the kink, against the kink)."""
    mass, k, c, dt = 207.0, 8e5, 0.4 * 2 * np.sqrt(8e5 * 207.0), 5e-4
    t = (np.arange(400) - 200) * dt
    v1, v2 = -0.3, 0.14
    z = np.where(t < 0, v1 * t, v2 * t)
    force = mass * (np.gradient(np.gradient(z, dt), dt) + 9.81)
    stiff, damp = np.full(t.size, k), np.full(t.size, c)
    s0 = mass * 9.81 / k
    p = fc._anchor_height(dt, mass, stiff, damp, force, z, s0)
    wn = np.sqrt(k / mass)
    zeta = c / (2 * np.sqrt(k * mass))
    wd = wn * np.sqrt(1 - zeta**2)
    dv = v2 - v1

    def anchor(tt):  # the exact anchor height z - s
        h = np.where(tt > 0, np.exp(-zeta * wn * tt) * np.sin(wd * np.maximum(tt, 0)) / wd, 0.0)
        return np.where(tt < 0, v1 * tt, v2 * tt) - s0 - dv * h

    exact_rate = np.diff(anchor(t)) / dt
    assert np.abs(np.diff(p) / dt - exact_rate).max() < 0.01 * dv
    sink = fc.sink_dynamics(dt, mass, stiff, damp, force, s0)
    assert np.abs(np.diff(z - sink) / dt - exact_rate).max() > 0.2 * dv


def test_corner_damping_is_mujocos_impedance(model):
    """The rows' damping per stiffness at a depth beyond solimp's width, c / k = (B / R) / (K imp / R), is MuJoCo's
    b / (k d(r)) with b = 2 / (d_max timeconst), k = 1 / (d_max^2 timeconst^2 dampratio^2) and d(r) = d_max there
    (MuJoCo's documentation, "Solver parameters"): 2 timeconst dampratio^2, with the contact's own (mixed) solref."""
    depths, force, damping = fc.foot_corner_curve(model, damping=True)
    q0 = body.keyframe_qpos(model, "standing")
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] -= 0.005
    mujoco.mj_forward(model, data)
    sole = model.geom(body.FOOT_GEOMS[0]).id
    con = next(data.contact[i] for i in range(data.ncon) if sole in (data.contact[i].geom1, data.contact[i].geom2))
    timeconst, dampratio = con.solref
    i = np.searchsorted(depths, fc.DAMPING_DEPTH_M)
    assert depths[i] > 1.5e-3  # beyond the width, where d(r) = d_max
    np.testing.assert_allclose(damping[i] / (force[i] / depths[i]), 2 * timeconst * dampratio**2, rtol=1e-9)
