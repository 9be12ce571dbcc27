"""The learned pelvis command (exo_mj/learned_path.py): the learning law against its closed form on a plant that
moves the pelvis by the command, the leg map against forward kinematics, the file's checks, and the shipped command
against the default walk's plan."""
import dataclasses

import mujoco
import numpy as np
import pytest

from exo_mj import balance_feedback as bf
from exo_mj import body, motion
from exo_mj import constants as C
from exo_mj import learned_path as pl
from exo_mj import scenario as scn
from exo_mj.errors import InputError


def test_learning_converges_on_a_plant_that_follows_the_command():
    """Each run departs by d - u (the body moved by the command u, the spring reading the rest, k = 1e4 N/m): the
    learning's fixed point in the filter's pass band is u* = H g d / (1 - H (1 - g)), H = 1 / (1 + (f / f_c)^4)
    the forward-backward second-order Butterworth's gain, reached as (H (1 - g))^n; a 40 Hz part of d is filtered
    out, and the command starts at 0 (the fade-in)."""
    t = np.arange(0, 8.0, 5e-4)
    f0 = 0.55  # Hz, the walk's step rate
    d = 0.005 * np.sin(2 * np.pi * f0 * t) + 0.002 * np.sin(2 * np.pi * 40.0 * t)
    u = np.zeros_like(t)
    k = 1e4
    for _ in range(12):
        u = pl.update(u, t, k * (d - u), k)
    H = 1.0 / (1.0 + (f0 / pl.CUTOFF_HZ) ** 4)
    g = pl.GAIN
    fixed = H * g / (1 - H * (1 - g))
    mid = (t > 2.0) & (t < 6.0)  # away from the filter's ends and the fade-in
    slow = 0.005 * np.sin(2 * np.pi * f0 * t)
    expected = fixed * (1 - (H * (1 - g)) ** 12) * slow
    np.testing.assert_allclose(u[mid], expected[mid], atol=2e-3 * 0.005)
    assert u[0] == 0.0
    fast = np.abs(np.fft.rfft(u[mid] - expected[mid]))
    assert fast.max() < 1e-3 * np.abs(np.fft.rfft(0.002 * np.sin(2 * np.pi * 40.0 * t[mid]))).max()


def test_since_touchdown():
    on = np.array([0, 1, 1, 1, 0, 1, 1], bool)
    command = np.arange(7.0)[:, None] * np.array([[1.0, -2.0]])
    out = bf._since_touchdown(command, on)
    np.testing.assert_array_equal(out[:, 0], [0, 0, 1, 2, 0, 0, 1])
    np.testing.assert_array_equal(out[:, 1], -2 * out[:, 0])


@pytest.fixture(scope="module")
def model():
    return body.load_model()


def test_leg_map_moves_the_pelvis_forward_against_both_feet(model):
    """Standing, both feet on the floor: a command ramped to 5 mm forward turns each leg's hip, knee and ankle (the
    length changes over the reference's moment arms) so that, by forward kinematics, the pelvis is 5 mm further
    forward of each foot to within 3 % (J J^+'s own gain in x: the map is damped, DAMP_POSE) and moves by under
    0.05 mm in z (the z part set for J J^+ to give none, to first order: 18 um here); the arms are not touched."""
    t = np.arange(200) * 5e-4
    q = np.tile(body.keyframe_qpos(model, "standing"), (len(t), 1))
    ref = motion.Reference(t, q, body.joint_reference_to_lengths(model, q), "standing")
    command = np.stack([np.linspace(0.0, 0.005, len(t)), np.zeros(len(t))], axis=1)
    delta = bf.pelvis_command_lengths(model, ref, command)
    arms = bf.reference_geometry(model, ref)[0]
    cyl = {n: i for i, n in enumerate(C.CYLINDERS)}
    assert not delta[:, [cyl[c] for c in C.CYLINDERS if "shoulder" in c or "elbow" in c]].any()
    q2 = q[-1].copy()
    for side in C.SIDES:
        for jt in ("hip", "knee", "ankle"):
            c = cyl[f"{side}_{jt}_cyl"]
            q2[model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] += delta[-1, c] / arms[-1, c]
    data = mujoco.MjData(model)
    root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_x", "root_z")]
    for side in C.SIDES:
        foot = model.body(f"{side}_foot").id
        rel = []
        for qq in (q[-1], q2):
            data.qpos[:] = qq
            mujoco.mj_kinematics(model, data)
            rel.append(np.array([qq[root[0]] - data.xpos[foot, 0], qq[root[1]] - data.xpos[foot, 2]]))
        moved = rel[1] - rel[0]
        assert moved[0] == pytest.approx(0.005, rel=0.03), side
        assert abs(moved[1]) < 5e-5, side


def _walk(overrides=()):
    return scn.load(scn.REPO_ROOT / "scenarios" / "walk.toml", list(overrides))


def test_leg_map_holds_the_pelvis_height_beyond_first_order():
    """The default walk's reference under a command of 20 mm amplitude (the learned command's size): in single
    support the leg map's z part, to first order, leaves the pelvis over the stance foot up to 7.7 mm off its
    height (by the planar forward kinematics of the joint changes); the damped Newton step on the forward kinematics
    (balance_feedback._second_order_z) is never worse, and where the command moves the pelvis back over the stance
    leg (the right leg's stances here) it holds the height to 0.5 mm at the median of the samples the first order
    misses by over 1 mm. Moving it forward over a straight leg necessarily lowers it: there it cannot help."""
    from exo_mj import solve_cache

    sc = _walk()
    model = body.load_run_model(scn.resolve_path(sc.body.model), sc.body)
    dt = sc.sim.body_timestep
    ref = solve_cache.reference(model, sc.mode, sc.motion, dt, sc.duration + dt, motion.GAITS[sc.mode])
    command = np.stack([0.02 * np.sin(2 * np.pi * ref.t / sc.motion.stride_time), np.zeros(len(ref.t))], axis=1)
    arms, _, _, share = bf.reference_geometry(model, ref)
    cyl = {n: i for i, n in enumerate(C.CYLINDERS)}
    planar = motion._Planar(model)

    def height_change(delta, side):
        q = ref.qpos.copy()
        for jt in ("hip", "knee", "ankle"):
            q[:, model.jnt_qposadr[model.joint(f"{side}_{jt}").id]] += delta[:, cyl[f"{side}_{jt}_cyl"]] / \
                arms[:, cyl[f"{side}_{jt}_cyl"]]
        foot = model.body(f"{side}_foot").id
        return planar.frames(ref.qpos)[1][:, foot, 1] - planar.frames(q)[1][:, foot, 1]

    second = bf.pelvis_command_lengths(model, ref, command)
    original = bf._second_order_z
    try:
        bf._second_order_z = lambda model, qpos, side, pose_inv, wp, leg: leg[:, 1]
        first = bf.pelvis_command_lengths(model, ref, command)
    finally:
        bf._second_order_z = original
    for s, side in enumerate(C.SIDES):
        single = share[:, s] == 1.0
        e1 = np.abs(height_change(first, side)[single])
        e2 = np.abs(height_change(second, side)[single])
        assert np.all(e2 <= e1 + 1e-6), side
        missed = e1 > 1e-3
        assert missed.sum() > 1000, side  # the command is large enough to matter
        if side == "right":
            assert np.median(e2[missed]) < 5e-4


def test_a_command_for_other_motion_settings_is_refused():
    sc = _walk()
    ref = motion.Reference(np.arange(3) * 5e-4, np.zeros((3, 1)), np.zeros((3, 10)), "")
    with pytest.raises(InputError, match="balance.learned_path: learned for motion.stride_time = 1.8"):
        pl.load(sc.balance.learned_path, dataclasses.replace(sc, motion=dataclasses.replace(sc.motion,
                                                                                             stride_time=1.6)), ref)
    with pytest.raises(InputError, match="balance.learned_path: file not found"):
        pl.load("models/learned/none.npz", sc, ref)


def test_shipped_command_was_learned_on_the_default_plan():
    """The shipped command (scenarios/walk.toml's) belongs to the plan the default walk has now: its recorded
    pelvis path is the reference's to 1e-9 m. After an edit that changes the plan, learn it again:
    ``python -m exo_mj.path_learning scenarios/walk.toml --out models/learned/walk.npz`` (about 3 min)."""
    from exo_mj import solve_cache

    sc = _walk()
    assert sc.balance.learned_path, "scenarios/walk.toml names its learned command"
    model = body.load_run_model(scn.resolve_path(sc.body.model), sc.body)
    dt = sc.sim.body_timestep
    ref = solve_cache.reference(model, sc.mode, sc.motion, dt, sc.duration + dt, motion.GAITS[sc.mode])
    with np.load(scn.resolve_path(sc.balance.learned_path)) as z:
        root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_x", "root_z")]
        assert z["plan_x"].shape == ref.t.shape, "learned on another grid: learn it again (docstring)"
        np.testing.assert_allclose(z["plan_x"], ref.qpos[:, root[0]], atol=1e-9, err_msg="learn it again")
        np.testing.assert_allclose(z["plan_z"], ref.qpos[:, root[1]], atol=1e-9, err_msg="learn it again")


def test_one_learning_step_takes_out_most_of_the_walks_horizontal_pull(tmp_path):
    """The learning loop end to end on the default walk (spring on, two runs): the first update leaves the spring's
    x force at under 0.8 of the plan's (a gain of 0.6 on the departure leaves about 0.4 of its part below the filter's
    cut-off; 0.64 measured), and the file records both runs and loads for the walk."""
    from exo_mj import path_learning

    out = tmp_path / "command.npz"
    history = path_learning.learn(scn.REPO_ROOT / "scenarios" / "walk.toml", out, iterations=1, report=lambda s: None)
    assert len(history) == 2
    assert history[1]["x_rms"] < 0.8 * history[0]["x_rms"]
    with np.load(out) as z:
        import json

        meta = json.loads(str(z["meta"]))
    assert meta["history"] == history and meta["motion"]["stride_time"] == 1.8


def test_learning_a_standup_is_refused_with_one_line(tmp_path, capsys):
    from exo_mj import path_learning

    code = path_learning.main([str(scn.REPO_ROOT / "scenarios" / "standup.toml"), "--out", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1 and "mode" in err
    assert not (tmp_path / "x.npz").exists()
