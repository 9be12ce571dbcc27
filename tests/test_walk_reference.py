"""Kinematic checks of the walking reference (exo_mj.motion.walk): continuous pelvis path, contacts that neither
slide nor penetrate, a swing foot clear of the floor, hip/knee angles of docs/sources.md#walking-key-points, cylinder lengths inside the strokes."""

import math

import numpy as np
import pytest

from exo_mj import body, motion

STRIDE = 1.8
DT = 0.002


@pytest.fixture(scope="module")
def setup():
    model = body.load_model(payload_kg=0.0)
    ref = motion.walk(model, DT, 2 * STRIDE, stride_time=STRIDE)
    return model, ref, motion.sole_corners_along(model, ref.qpos)


def test_pelvis_path_is_continuous_and_moves_forward(setup):
    model, ref, _ = setup
    dq = np.diff(ref.qpos[:, :3], axis=0)
    assert np.abs(dq[:, 0]).max() < 2.0 * DT  # < 2 m/s
    assert np.abs(dq[:, 1]).max() < 0.5 * DT
    assert np.abs(dq[:, 2]).max() < 1.0 * DT
    assert ref.qpos[-1, 0] - ref.qpos[0, 0] > 1.0  # 2 strides


def test_no_penetration_and_one_foot_always_on_the_floor(setup):
    _, _, c = setup
    z = c[..., 2]
    assert z.min() > -1e-6
    assert np.all(z.min(axis=(1, 2)) < 1e-6)


def test_stance_heel_does_not_slide(setup):
    model, ref, c = setup
    phase = (ref.t / STRIDE + 1e-9) % 1.0
    heel = c[:, 0, 0, 0]  # left foot, corner (-x, -y): heel
    s = (phase > 0.01) & (phase < 0.49)
    for start in (0.0, STRIDE):
        m = s & (ref.t >= start) & (ref.t < start + STRIDE)
        assert np.ptp(heel[m]) < 0.003  # m
    # the left sole is flat (within a few mm) in single support
    ss = (phase > motion.FOOT_FLAT + 0.01) & (phase < 0.49)
    assert np.abs(c[ss, 0, :, 2]).max() < 0.008


def test_swing_foot_clears_the_floor(setup):
    _, ref, c = setup
    phase = (ref.t / STRIDE + 1e-9) % 1.0
    mid = (phase > 0.7) & (phase < 0.9)  # left leg in mid-swing
    assert c[mid, 0, :, 2].min() > 0.005


def test_hip_and_knee_follow_the_gait_table(setup):
    model, ref, _ = setup
    sp = motion.gait_splines()
    phase = (ref.t / STRIDE + 1e-9) % 1.0
    for side, shift in (("left", 0.0), ("right", 0.5)):
        for jt in ("hip", "knee"):
            a = ref.qpos[:, model.jnt_qposadr[model.joint(f"{side}_{jt}").id]]
            np.testing.assert_allclose(a, sp[jt]((phase + shift) % 1.0), atol=1e-9)


@pytest.mark.xfail(reason="known: solve_walk's ankle correction (period-1 spline, 20 knots) carries the push-off "
                   "dorsiflexion into early swing (up to ~23 deg off the table at 70 %); to be fixed", strict=False)
def test_swing_ankle_follows_the_gait_table(setup):
    model, ref, _ = setup
    sp = motion.gait_splines()
    phase = (ref.t / STRIDE + 1e-9) % 1.0
    for side, shift in (("left", 0.0), ("right", 0.5)):
        a = ref.qpos[:, model.jnt_qposadr[model.joint(f"{side}_ankle").id]]
        ph = (phase + shift) % 1.0
        sw = (ph > 0.7) & (ph < 0.95)
        assert np.abs(a[sw] - sp["ankle"](ph[sw])).max() < math.radians(8.0)


def test_lengths_inside_strokes(setup):
    model, ref, _ = setup
    rng = body.cylinder_length_range(model)
    assert np.all(ref.lengths >= rng[:, 0]) and np.all(ref.lengths <= rng[:, 1])
