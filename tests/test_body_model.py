"""Body model (models/scene.xml + exo.xml): structure, masses, cylinder kinematics, statics, keyframes.

Every expected number comes from the paper's tables (exo_mj.constants) or from physics recomputed here.
"""

import math
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from exo_mj import body
from exo_mj import constants as C

DEG = math.pi / 180.0
ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def model():
    return body.load_model()


def _forward(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    return data


# ----------------------------------------------------------------------------------------------------- structure
@pytest.mark.parametrize("key", ["standing", "squat"])
def test_scene_steps_one_second_without_warnings(model, key):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(key).id)
    rng = np.random.default_rng(20040079)
    lo, hi = model.actuator_ctrlrange.T
    while data.time < 1.0:
        data.ctrl[:] = 0.05 * rng.uniform(-1.0, 1.0, model.nu) * np.maximum(abs(lo), abs(hi))
        mujoco.mj_step(model, data)
    assert np.all(data.warning.number == 0), [
        (mujoco.mjtWarning(i).name, n) for i, n in enumerate(data.warning.number) if n
    ]
    assert np.all(np.isfinite(data.qpos))


def test_everything_is_named(model):
    for kind, count in [
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
        (mujoco.mjtObj.mjOBJ_TENDON, model.ntendon),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
        (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor),
        (mujoco.mjtObj.mjOBJ_CAMERA, model.ncam),
    ]:
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        for i in range(start, count):
            assert mujoco.mj_id2name(model, kind, i), f"unnamed {kind.name} {i}"
    # geoms that carry mass or collide are named
    for i in range(model.ngeom):
        if model.geom_contype[i] or model.geom_conaffinity[i] or model.body_mass[model.geom_bodyid[i]] > 0:
            assert model.geom(i).name, f"unnamed geom {i}"


def test_counts_and_order(model):
    assert model.nu == 10 and model.ntendon == 10
    assert model.ncam >= 2 and {"side"} <= {model.camera(i).name for i in range(model.ncam)}
    assert tuple(model.actuator(i).name for i in range(model.nu)) == C.CYLINDERS
    assert tuple(model.tendon(i).name for i in range(model.ntendon)) == C.CYLINDERS
    hinges = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert set(hinges) == set(C.JOINTS) | {"root_pitch"}
    for name in C.JOINTS:  # sagittal plane: rotation axis along y
        np.testing.assert_allclose(np.abs(model.jnt_axis[model.joint(name).id]), [0, 1, 0])
    for i, name in enumerate(C.CYLINDERS):
        assert model.actuator_trnid[i, 0] == model.tendon(name).id
        assert model.actuator_gear[i, 0] == 1.0
        for role in ("base", "rod"):
            model.site(f"{name}_{role}")
        for suffix, kind in (("length", "tendonpos"), ("vel", "tendonvel"), ("force", "actuatorfrc")):
            sensor = model.sensor(f"{name}_{suffix}")
            assert sensor.type[0] == getattr(mujoco.mjtSensor, f"mjSENS_{kind.upper()}")


def test_option_and_compiler(model):
    assert model.opt.timestep == 0.0005
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_generator_reproduces_committed_xml():
    result = subprocess.run([sys.executable, str(ROOT / "models" / "build_exo.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


# --------------------------------------------------------------------------------------------------- cylinders
def test_ctrlrange_is_cap_force_at_210_bar(model):
    for i, name in enumerate(C.CYLINDERS):
        bore = C.CYLINDER_GEOMETRY[C.CYLINDER_TYPE[name]]["bore"]
        force = math.pi / 4 * bore**2 * 210e5
        np.testing.assert_allclose(model.actuator_ctrlrange[i], [-force, force], rtol=1e-6)
        assert model.actuator_ctrllimited[i]


def test_hydraulic_defaults_agree_with_constants():
    areas = body.hydraulic_cap_areas()
    expected = [C.cap_area(C.CYLINDER_TYPE[n]) for n in C.CYLINDERS]
    np.testing.assert_allclose(areas, expected, rtol=1e-12)


def test_tendon_range_is_the_stroke(model):
    rng = body.cylinder_length_range(model)
    for i, name in enumerate(C.CYLINDERS):
        g = C.CYLINDER_GEOMETRY[C.CYLINDER_TYPE[name]]
        lmin = g["stroke"] + g["dead_length"]
        np.testing.assert_allclose(rng[i], [lmin, lmin + g["stroke"]], atol=1e-9)
        assert model.tendon_limited[i]
    np.testing.assert_allclose(body.cylinder_strokes(model), [C.CYLINDER_GEOMETRY[C.CYLINDER_TYPE[n]]["stroke"]
                                                              for n in C.CYLINDERS], atol=1e-9)


def test_moment_arms_at_squat_match_table3(model):
    data = _forward(model, body.keyframe_qpos(model, "squat"))
    arms = body.moment_arms(model, data)
    for i, name in enumerate(C.CYLINDERS):
        target = C.TABLE3_LEVER_ARM[C.CYLINDER_TYPE[name]]
        assert abs(abs(arms[i]) - target) <= 0.05 * target, (name, arms[i], target)


def test_moment_arm_equals_finite_difference_of_length(model):
    """The tendon-Jacobian moment arm is d(length)/d(joint angle): check by central differences."""
    q0 = body.keyframe_qpos(model, "squat")
    arms = body.moment_arms(model, _forward(model, q0))
    h = 1e-6
    for i, name in enumerate(C.CYLINDERS):
        adr = model.jnt_qposadr[model.joint(C.CYLINDER_JOINT[name]).id]
        qp, qm = q0.copy(), q0.copy()
        qp[adr] += h
        qm[adr] -= h
        lp, lm = body.joint_reference_to_lengths(model, np.stack([qp, qm]))[:, i]
        np.testing.assert_allclose(arms[i], (lp - lm) / (2 * h), rtol=1e-5)


def _gait_postures(model):
    """Joint-angle samples (n, nq): stand-up path squat -> standing with arm raise, and the walking table (docs/sources.md#walking-key-points)."""
    squat = body.keyframe_qpos(model, "squat")
    standing = body.keyframe_qpos(model, "standing")
    s = np.linspace(0.0, 1.0, 41)[:, None]
    path = (1 - s) * squat + s * standing
    arm = {"shoulder": s[:, 0] * 90 * DEG, "elbow": s[:, 0] * 30 * DEG}
    for side in C.SIDES:
        for jt, values in arm.items():
            path[:, model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] = values
    # docs/sources.md#walking-key-points (deg), left at 0 %, right shifted by 50 %; arms swing +-25 deg, elbow 10..40 deg
    hip = [25, 25, 22, 15, 5, -5, -10, -2, 1, 15, 19, 25, 30, 28, 25]
    knee = [3, 10, 18, 14, 8, 5, 10, 38, 43, 60, 63, 50, 25, 5, 3]
    ankle = [0, -5, -3, 2, 6, 9, 8, -12, -18, -10, -7, -2, 0, 0, 0]
    n = len(hip)
    walk = np.tile(standing, (2 * n, 1))
    for k in range(2 * n):
        for side, shift in (("left", 0), ("right", n // 2)):
            i = (k + shift) % n
            for jt, table in (("hip", hip), ("knee", knee), ("ankle", ankle)):
                walk[k, model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] = table[i] * DEG
            phase = 2 * math.pi * k / (2 * n) + (math.pi if side == "right" else 0.0)
            walk[k, model.jnt_qposadr[model.joint(f"{side}_shoulder").id]] = 25 * DEG * math.sin(phase)
            walk[k, model.jnt_qposadr[model.joint(f"{side}_elbow").id]] = (25 + 15 * math.sin(phase)) * DEG
    return np.vstack([path, walk])


def test_cylinders_stay_inside_stroke_over_gaits(model):
    lengths = body.joint_reference_to_lengths(model, _gait_postures(model))
    rng = body.cylinder_length_range(model)
    margin = 0.002  # m: strictly inside, a few mm from the end stops
    assert np.all(lengths > rng[:, 0] + margin), (lengths.min(axis=0) - rng[:, 0])
    assert np.all(lengths < rng[:, 1] - margin), (rng[:, 1] - lengths.max(axis=0))


def test_joint_reference_to_lengths_matches_simulation_state(model):
    q = body.keyframe_qpos(model, "walk_start")
    data = _forward(model, q)
    np.testing.assert_allclose(body.joint_reference_to_lengths(model, q)[0], body.cylinder_lengths(model, data),
                               atol=1e-12)
    np.testing.assert_allclose(body.cylinder_lengths(model, data), data.sensordata[0::3], atol=1e-12)


# ------------------------------------------------------------------------------------------------------ masses
def test_hydraulic_mass_is_table2_total(model):
    m = body.masses(model)
    assert abs(m["hydraulics"] - 64.1) <= 1.0
    expected = sum(2 * (v + 2.64) for v in (2.02, 2.06, 1.71, 1.91, 2.132)) + 8.0 + 10.0
    assert m["hydraulics"] == pytest.approx(expected, abs=1e-6)


def test_exo_link_masses_equal_table1(model):
    table1 = {"upper_arm": 4.29, "forearm": 2.16, "hand": 3.00, "thigh": 4.67, "shank": 4.39, "foot": 2.50}
    for side in C.SIDES:
        for seg, mass in table1.items():
            assert model.body(f"{side}_{seg}_exo").mass[0] == pytest.approx(mass, abs=1e-6)
    assert model.body("back_frame_exo").mass[0] == pytest.approx(5.61 + 20.0, abs=1e-6)
    assert body.masses(model)["exoskeleton"] == pytest.approx(2 * sum(table1.values()) + 25.61, abs=1e-6)


def test_mass_categories_add_up(model):
    m = body.masses(model)
    assert m["wearer"] == pytest.approx(75.0, abs=1e-6)
    assert m["total"] == pytest.approx(m["exoskeleton"] + m["hydraulics"] + m["wearer"] + m["payload"], abs=1e-9)


def test_payload_override():
    m = body.masses(body.load_model(payload_kg=12.0))
    assert m["payload"] == pytest.approx(12.0, abs=1e-9)


# ------------------------------------------------------------------------------------------------------ statics
def test_static_knee_torque_at_squat_matches_table1(model):
    torques = body.static_joint_torques(model, "squat")
    for side in C.SIDES:
        assert abs(abs(torques[f"{side}_knee"]) - 370.1) <= 0.15 * 370.1, torques


def test_static_torques_balance_gravity(model):
    """Independent check: the knee carries, about its axis, the weight of everything above it (half per leg)."""
    q = body.keyframe_qpos(model, "squat")
    data = _forward(model, q)
    g = -model.opt.gravity[2]
    knee = data.xanchor[model.joint("left_knee").id]
    above = model.body("left_thigh").id
    # bodies above the left knee: the left thigh subtree minus the left shank subtree, plus half of the rest above
    # the hips (pelvis subtree minus both leg subtrees is shared by the two legs)
    def subtree(b):
        return model.body_subtreemass[b], data.subtree_com[b]

    m_th, c_th = subtree(above)
    m_sh, c_sh = subtree(model.body("left_shank").id)
    m_all, c_all = subtree(model.body("pelvis").id)
    m_r, c_r = subtree(model.body("right_thigh").id)
    m_up = m_all - m_th - m_r
    c_up = (m_all * c_all - m_th * c_th - m_r * c_r) / m_up
    m_thigh = m_th - m_sh
    c_thigh = (m_th * c_th - m_sh * c_sh) / m_thigh
    # moment about the knee of the weights: tau_y = sum m g (x - x_knee); the knee axis is +y (flexion +)
    expected = g * (m_thigh * (c_thigh[0] - knee[0]) + 0.5 * m_up * (c_up[0] - knee[0]))
    torques = body.static_joint_torques(model, "squat")
    # actuator torque must cancel gravity; with the +y knee axis a weight behind the knee (x < x_knee) flexes it
    assert torques["left_knee"] == pytest.approx(expected, rel=1e-6)
    assert torques["left_knee"] == pytest.approx(torques["right_knee"], rel=1e-9)


def test_free_root_gives_same_statics():
    planar = body.static_joint_torques(body.load_model(), "squat")
    free = body.load_model(free_root=True)
    assert free.nq == 7 + 10 and free.nv == 6 + 10
    free_torques = body.static_joint_torques(free, "squat")
    for name in C.JOINTS:
        assert free_torques[name] == pytest.approx(planar[name], rel=1e-6, abs=1e-6)


# ---------------------------------------------------------------------------------------------------- keyframes
@pytest.mark.parametrize("key", C.KEYFRAMES)
def test_feet_rest_on_the_floor(model, key):
    data = _forward(model, body.keyframe_qpos(model, key))
    lowest = body.foot_clearance(model, data)
    assert np.all(lowest >= -0.001), lowest  # no penetration > 1 mm
    assert np.all(lowest <= 0.002), lowest  # both feet touch (walk_start: left heel and right toe)
    if key != "walk_start":
        for geom in body.FOOT_GEOMS:  # flat: every sole corner within [-1, 2] mm
            corners = body.sole_corner_heights(model, data, geom)
            assert np.all(corners >= -0.001) and np.all(corners <= 0.002), (geom, corners)


def test_squat_posture(model):
    q = body.keyframe_qpos(model, "squat")
    data = _forward(model, q)
    knee = {s: q[model.jnt_qposadr[model.joint(f"{s}_knee").id]] for s in C.SIDES}
    assert all(abs(v - math.pi / 2) < 1e-4 for v in knee.values())
    for side in C.SIDES:  # thigh horizontal: hip and knee at the same height
        hip_z = data.xanchor[model.joint(f"{side}_hip").id][2]
        knee_z = data.xanchor[model.joint(f"{side}_knee").id][2]
        assert abs(hip_z - knee_z) < 1e-4
    for name in C.JOINTS:  # inside the joint ranges
        j = model.joint(name).id
        assert model.jnt_range[j, 0] <= q[model.jnt_qposadr[j]] <= model.jnt_range[j, 1]


def test_check_model_structure():
    d = body.check_model()
    assert set(d) == {"model", "masses_kg", "cylinders", "joints"}
    assert set(d["masses_kg"]) == {"exoskeleton", "hydraulics", "wearer", "payload", "total"}
    assert tuple(d["cylinders"]) == C.CYLINDERS
    assert set(d["joints"]) == set(C.JOINTS)
    for c in d["cylinders"].values():
        assert set(c) == {"stroke_m", "moment_arm_squat_m", "moment_arm_standing_m", "lever_arm_table3_m",
                          "length_range_m", "force_range_N"}
    text = body.format_check_model(d)
    assert "left_knee_cyl" in text and "N m" in text


def test_cylinder_render_geoms_span_the_sites(model):
    """The barrel starts at the base site and the rod ends at the rod site (no GL needed for MjvScene)."""
    data = _forward(model, body.keyframe_qpos(model, "squat"))
    scene = mujoco.MjvScene(model, maxgeom=2000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(), mujoco.mjtCatBit.mjCAT_ALL,
                           scene)
    n0 = scene.ngeom
    assert body.add_cylinder_geoms(model, data, scene) == 2 * len(C.CYLINDERS)
    barrel = scene.geoms[n0]
    base = data.site_xpos[model.site(f"{C.CYLINDERS[0]}_base").id]
    axis = barrel.mat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(barrel.pos - axis * barrel.size[2], base, atol=1e-5)


def test_fused_simulation_model_has_the_same_dynamics():
    """load_model(fuse_static=True), the simulation's model (12 instead of 64 bodies), gives the same forward
    dynamics as the MJCF with its per-category mass bodies: accelerations, constraint forces and contact
    regularisation at a squat pressed 3 mm into the floor (contacts active) agree to round-off."""
    kw = dict(payload_kg=30.0, heel_support_m=0.35)
    plain, fused = body.load_model(**kw), body.load_model(fuse_static=True, **kw)
    assert fused.nbody == 12 < plain.nbody
    assert fused.nq == plain.nq and fused.nv == plain.nv and fused.ntendon == plain.ntendon
    assert sum(fused.body_mass) == pytest.approx(sum(plain.body_mass), rel=1e-14)
    out = []
    for m in (plain, fused):
        d = mujoco.MjData(m)
        d.qpos[:] = body.keyframe_qpos(m, "squat")
        d.qpos[m.jnt_qposadr[m.joint("root_z").id]] -= 0.003
        d.ctrl[:] = 800.0
        mujoco.mj_forward(m, d)
        out.append((d.nefc, d.qacc.copy(), d.efc_R.copy(), d.efc_force.copy(), d.ten_length.copy()))
    assert out[0][0] == out[1][0] > 0
    for a, b in zip(out[0][1:], out[1][1:]):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_contact_impratio_reaches_the_model_and_slows_the_creep():
    """[body] contact_impratio (docs/balance.md#the-feet-slide): 0 keeps the model's own (MuJoCo's 1), a value reaches
    the model of the run's loader (body.load_run_model), which the ground analysis rebuilds. The property it is there
    for, checked on MuJoCo itself with our floor's solref and friction (an assumed internal, so it fails loudly if a
    release changes it): a 20 kg box pushed sideways at 0.3 of its weight, below its friction limit, creeps at a
    steady speed, and with pyramidal cones that speed and its sink both fall by the factor (measured: 0.930, 0.466,
    0.233 mm/s at 1, 2, 4)."""
    from exo_mj import balance_analysis
    from exo_mj import scenario as scn

    assert balance_analysis.run_model(scn.load("scenarios/walk.toml")).opt.impratio == 1.0
    firm = scn.load("scenarios/walk.toml", ["body.contact_impratio=4.0"])
    assert balance_analysis.run_model(firm).opt.impratio == 4.0
    m0 = body.load_model()
    floor = next(g for g in range(m0.ngeom) if m0.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE)
    sr, fr = m0.geom_solref[floor], m0.geom_friction[floor]
    assert m0.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    creep = []
    for ratio in (1.0, 4.0):
        xml = f"""<mujoco><option timestep="{m0.opt.timestep}" impratio="{ratio}"/><worldbody>
          <geom type="plane" size="5 5 0.1" solref="{sr[0]} {sr[1]}" friction="{fr[0]} {fr[1]} {fr[2]}"/>
          <body pos="0 0 0.05"><freejoint/><geom type="box" size="0.12 0.05 0.05" mass="20"
            friction="{fr[0]} {fr[1]} {fr[2]}"/></body></worldbody></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        for _ in range(2000):  # 1 s to settle on the floor
            mujoco.mj_step(m, d)
        d.xfrc_applied[1, 0] = 0.3 * 20.0 * 9.81
        speed = []
        for i in range(4000):
            mujoco.mj_step(m, d)
            if i >= 2000:
                speed.append(d.qvel[0])
        creep.append((np.mean(speed), 0.05 - d.qpos[2]))
    (v1, s1), (v4, s4) = creep
    assert 0.0 < v4 and v1 / v4 == pytest.approx(4.0, rel=1e-2)  # measured 3.993
    assert 0.0 < s4 and s1 / s4 == pytest.approx(4.0, rel=1e-2)  # measured 3.99
