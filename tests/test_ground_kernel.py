"""The compiled replay of recorded states (exo_mj/contact_kernels.py) gives the ground reactions of its Python
reference twin bit for bit, with and without the world spring, on a motion that rolls the feet over their heels and
toes and lifts one off the floor; its layout check holds for the installed MuJoCo."""

import numpy as np
import pytest

from exo_mj import balance_analysis, body, contact_kernels, mjc


@pytest.fixture(scope="module")
def model():
    return body.load_model(payload_kg=0.0, fuse_static=True)


def _motion(model, n=300):
    """A rocking, bouncing stance from the walk's start posture (1 kHz): pitch +-0.15 rad, the pelvis 2-8 mm into
    and up to 15 mm above the floor, so that contacts come, go and move along the soles."""
    t = np.arange(n) * 1e-3
    q = np.tile(body.keyframe_qpos(model, "walk_start"), (n, 1))
    z = model.jnt_qposadr[model.joint("root_z").id]
    pitch = model.jnt_qposadr[model.joint("root_pitch").id]
    q[:, z] += -0.005 + 0.01 * np.sin(2 * np.pi * 7 * t)
    q[:, pitch] += 0.15 * np.sin(2 * np.pi * 3 * t)
    rng = np.random.default_rng(3)
    forces = rng.uniform(-2000.0, 2000.0, (n, 10))
    spring = np.stack([rng.uniform(-200, 200, n), rng.uniform(-100, 300, n), rng.uniform(-50, 50, n)], axis=1)
    return t, q, forces, spring


@pytest.mark.parametrize("with_spring", [False, True])
def test_compiled_replay_equals_the_python_twin(model, with_spring):
    assert mjc.unavailable() == "", mjc.unavailable()  # the C path must run here: else this test checks nothing
    t, q, forces, spring = _motion(model)
    bal = spring if with_spring else None
    # the compiled path itself: ground_reactions(compiled=True) would fall back to the twin on a layout error, and
    # this comparison would then pass without checking anything
    fast = balance_analysis._ground_reactions_compiled(model, t, q, forces, bal)
    slow = balance_analysis.ground_reactions(model, t, q, forces, bal, compiled=False)
    on = fast.foot[:, :, 1] > 1.0
    assert on.all(axis=1).any() and (~on).any() and np.isnan(fast.cop_x).any()  # both feet, one foot, none
    for name in ("foot", "cop_x", "zmp_x", "hull", "other"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    assert fast.other_bodies == slow.other_bodies


def test_layout_matches_the_bindings(model):
    """The introspected mjContact offsets read the contacts the bindings report (raises otherwise)."""
    import mujoco

    d = mujoco.MjData(model)
    d.qpos[:] = body.keyframe_qpos(model, "walk_start")
    d.qpos[model.jnt_qposadr[model.joint("root_z").id]] -= 0.004
    mujoco.mj_forward(model, d)
    assert d.ncon >= 2
    lay, _ = contact_kernels.layout(d)
    assert lay[contact_kernels.L_SIZE] % 8 == 0
