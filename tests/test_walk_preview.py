"""The preview walk plan (exo_mj/walk_preview.py, [motion] walk_plan = "preview"): the cart-table centre of mass
against its reference ZMP, the legs' inverse kinematics against MuJoCo's forward kinematics, the multibody ZMP at
rest. Each a second or two (the plan itself takes < 1 s)."""

import mujoco
import numpy as np
import pytest

from exo_mj import body, motion
from exo_mj import walk_preview as wp


@pytest.fixture(scope="module")
def model():
    return body.load_model(payload_kg=0.0, fuse_static=True)


@pytest.fixture(scope="module")
def planned(model):
    """The plan of a 3 s walk from left mid-stance (the walk scenario's start), PLAN_DT grid."""
    return wp.plan(model, 3.0, 1.8, 0.3, start_ramp=0.6, start_phase=0.3)


def test_cart_table_com_at_rest_and_its_zmp_follows_the_reference(model, planned):
    """A constant reference from rest leaves the centre of mass at rest over it (the optimum, cost 0; to 0.1 mm,
    the round-off of the banded normal equations, whose jerk and ZMP rows differ by 1e3 in scale); along the walk's
    reference ZMP the cart-table ZMP x - z_c x'' / g of the planned centre of mass (central differences) follows
    the reference within 10 mm outside the heel strikes' jumps (the reference jumps there by 2 zmp_toe) once the
    start from rest (the first 1.5 s, where the plan puts the ZMP back toward the heel to set the body going) is
    over."""
    x = wp.cart_table_com(np.full(400, 0.1), wp.PLAN_DT, 0.9, 0.1)
    assert np.abs(x - 0.1).max() < 1e-4
    w = planned[0]
    t = np.arange(int(6.0 / wp.PLAN_DT)) * wp.PLAN_DT
    p_ref = w.zmp_ref(t)
    x = wp.cart_table_com(p_ref, wp.PLAN_DT, 0.9, p_ref[0])
    p = wp.cart_table_zmp(x, wp.PLAN_DT, 0.9)
    psi = (2 * w.cycles(t)[0]) % 1.0 / 2  # the leading foot's phase in its half cycle
    away = (t > 1.5) & (t < 4.0) & (psi > 0.03) & (psi < 0.47)
    assert np.abs(p - p_ref)[away].max() < 0.010


def test_legs_put_the_feet_exactly_on_their_planned_poses(model, planned):
    """MuJoCo's forward kinematics of the planned postures (walk_preview's inverse kinematics): in the heel rocker
    and the flat stance each foot body is at its planned ankle position and pitch (1e-9 m / rad); in the toe
    rocker its toe corner stays where the flat foot had it (1e-9 m); no sole corner below the floor."""
    w, t, px, pz, info = planned
    feet = w.feet(t)
    q, cosk = w.posture(t, px, pz, feet)
    assert cosk.max() < 1.0  # every leg within reach
    d = mujoco.MjData(model)
    err, toe_err, n = 0.0, 0.0, [0, 0]
    for k in range(0, len(t), 7):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(model, d)
        for f, (name, c) in enumerate(zip(("left_foot", "right_foot"), w.cycles(t[k:k + 1]))):
            ph, cycle = c[0] % 1.0, np.floor(c[0])
            if ph < w.prm.heel_off:
                x, z, pitch = motion._foot_pose(model, d, name)
                ankle, th = feet[f][0][k], feet[f][1][k]
                err, n[0] = max(err, abs(x - ankle[0]), abs(z - ankle[1]), abs(pitch - th)), n[0] + 1
            elif ph < wp.TOE_OFF:
                toe = motion._sole_corners(model, d, f)[2:].mean(axis=0)  # the toe edge's middle (x, z)
                toe_x = w.x0 - f * w.step + 2 * w.step * cycle + w.geo.foot_len
                toe_err, n[1] = max(toe_err, abs(toe[0] - toe_x), abs(toe[2])), n[1] + 1
    assert min(n) > 20 and err < 1e-9 and toe_err < 1e-9
    corners = motion.sole_corners_along(model, q[::7])[..., 2]  # (k, 2, 4)
    assert corners.min() > -1e-9


def test_multibody_zmp_at_rest_is_the_centre_of_mass(model, planned):
    """A posture held still: the multibody ZMP is the whole-body centre of mass's x (MuJoCo's subtree_com)."""
    w, t, px, pz, _ = planned
    q, _ = w.posture(t[:1], px[:1], pz[:1], w.feet(t[:1]))
    qs = np.repeat(q, 9, axis=0)
    p = w.multibody_zmp(qs, wp.PLAN_DT)
    d = mujoco.MjData(model)
    d.qpos[:] = q[0]
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    assert np.abs(p - d.subtree_com[0][0]).max() < 1e-9
