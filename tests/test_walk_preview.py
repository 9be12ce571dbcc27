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


def test_ankle_force_limits_are_two_thirds_of_supply_on_the_areas():
    """The plan's ankle force range: 2/3 of the supply pressure (Merritt's load pressure at the servo valve's
    maximum power) on the 25 mm bore's annulus (12 mm rod) in pull and its cap in push, times the margin."""
    pull, push = wp.ankle_force_limits(210e5, margin=1.0)
    assert abs(pull + 2 / 3 * 210e5 * np.pi / 4 * (0.025**2 - 0.012**2)) < 1e-9
    assert abs(push - 2 / 3 * 210e5 * np.pi / 4 * 0.025**2) < 1e-9
    assert wp.ankle_force_limits(210e5)[0] == pytest.approx(wp.ANKLE_MARGIN * pull, rel=1e-15)


def test_stance_ankle_torque_balances_the_floor_reaction(model, planned):
    """The single-support stance ankle's torque by the plan's inverse dynamics (every body above the ankle,
    top-down) against the floor's reaction at the multibody ZMP (the whole body's momentum rates): with the stance
    foot flat and still, tau = -(p - x_A) F_z - z_A F_x + m_foot g (x_foot - x_A). The two sum the same dynamics
    by different finite differences: within 0.5 N m of a few hundred."""
    w, t, px, pz, _ = planned
    q, _ = w.posture(t, px, pz, w.feet(t))
    dt = wp.PLAN_DT
    tau, arm, fz = wp.stance_ankles(w, t, q, dt)
    p = w.multibody_zmp(q, dt)
    ang, pos = w.pl.frames(q)
    root = np.stack([q[:, w.root[0]], q[:, w.root[1]] + w.geo.pelvis_z0], axis=1)[:, None, :]
    com = pos + motion._rot(ang, w.pl.ipos) + root
    fx = (w.mass[None] * np.gradient(np.gradient(com[..., 0], dt, axis=0), dt, axis=0)).sum(axis=1)
    foot = model.body("left_foot").id
    ankle = pos[:, foot] + root[:, 0]
    ph = w.cycles(t)[0] % 1.0
    flat = ~np.isnan(tau[0]) & (ph > wp.FOOT_FLAT + 0.02) & (ph < w.prm.heel_off - 0.02)
    floor = -(p - ankle[:, 0]) * fz - ankle[:, 1] * fx + (com[:, foot, 0] - ankle[:, 0]) * w.mass[foot] * wp.GRAVITY
    assert flat.sum() > 100 and np.abs(tau[0] - floor)[flat].max() < 0.5
    assert np.abs(tau[0])[flat].max() > 200.0  # a real load, not a trivial agreement
    assert np.all(arm[0][flat] > 0.09)  # the ankle cylinder's moment arm (models/README.md: ankle +)


def test_planned_stance_ankle_inside_the_cylinders_force_range(model, planned):
    """The point of the ankle bound (docs/balance.md#session-6-zmp-preview-planning): through every single
    support the plan's stance ankle cylinder force stays inside 2/3 of the supply on its areas (the valve's
    maximum-power load), where the walk without the bound asked 5.06 kN of pull (the cylinder saturated there)."""
    w, t, px, pz, _ = planned
    q, _ = w.posture(t, px, pz, w.feet(t))
    F = wp.stance_ankle_forces(w, t, q, wp.PLAN_DT)
    pull, push = wp.ankle_force_limits(w.prm.supply_pressure, margin=1.0)
    single = ~np.isnan(F)
    assert single.sum() > 200
    assert pull < np.nanmin(F) and np.nanmax(F) < push
