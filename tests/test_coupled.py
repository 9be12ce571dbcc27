"""Coupled stand-up with loads from the body (issue 4): tracking, statics, supply, balance, energy, convergence."""

import numpy as np
import pytest

from exo_mj import scenario as scn
from exo_mj import runner
from exo_mj.modes import hydraulic_params
from exo_mj.modes.body_runs import simulate_body
from exo_mj.runio import load_run

SKIP = 0.2  # s: tracking metrics after the first 0.2 s (issue 4)


def _scenario(*overrides):
    return scn.load("scenarios/standup.toml", list(overrides))


@pytest.fixture(scope="module")
def standup_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "standup"
    summary, out, code = runner.run_scenario(_scenario(), out, video=False, progress=False, plots=False)
    assert code == 0, summary.get("error")
    return summary, load_run(out)


def test_all_cylinders_track_the_reference(standup_run):
    summary, run = standup_run
    t = run.time
    for cyl in run.cylinders:
        e = (run.channel(f"{cyl}.length") - run.channel(f"{cyl}.reference_length"))[t >= SKIP]
        assert np.sqrt(np.mean(e**2)) <= 2e-3, cyl
        assert np.abs(e).max() <= 5e-3, cyl
        assert summary["cylinders"][cyl]["rms_tracking_error_m"] == pytest.approx(np.sqrt(np.mean(e**2)))


def test_body_really_stands_up(standup_run):
    """The pelvis rises by the kinematically expected amount (reference path from the model's kinematics)."""
    _, run = standup_run
    z = run.channel("pelvis_height")
    z_ref = run.channel("pelvis_height_reference")
    rise, rise_ref = z.max() - z[0], z_ref.max() - z_ref[0]
    assert rise_ref > 0.3  # squat -> standing is a real rise
    assert abs(rise - rise_ref) <= 0.02


def test_supply_pressure_holds(standup_run):
    _, run = standup_run
    assert run.channel("supply_pressure").min() >= 0.8 * run.channel("pressure_setpoint").min()


def test_balance_assistance_small(standup_run):
    summary, run = standup_run
    f = np.hypot(run.channel("balance_force_x"), run.channel("balance_force_z"))
    weight = summary["total_weight_N"]
    assert weight == pytest.approx(236.69 * 9.81, rel=1e-3)  # masses of models/README.md, default payload
    assert np.sqrt(np.mean(f**2)) <= 0.10 * weight


def test_energy_ledger_closes_and_pump_energy_is_p_times_q(standup_run):
    summary, run = standup_run
    assert abs(summary["energy_balance_residual"]) < 1e-10  # round-off: measured 7e-16
    # pump.energy_J is the integral of supply pressure x pump flow: recompute from the time series
    t = run.time
    e = np.trapezoid(run.channel("supply_pressure") * run.channel("pump_flow"), t)
    assert summary["pump"]["energy_J"] == pytest.approx(e, rel=0.01)
    assert 0 < summary["efficiency"]["positive_work"] < summary["efficiency"]["absolute_work"] < 1


def test_step_size_choice_agrees_with_the_sub_steps(standup_run):
    """The default stepping (sim.step_tolerance = 3e-4: one 500 us hydraulic step per body step where the embedded
    estimate allows, here every one) against the sub-steps alone (0, the stepping before), over the whole stand-up:
    every recorded channel within 1e-3 RMS of its range (measured: worst 1.9e-4, the ankle valves' currents; the
    largest single difference 1.5e-3 of range, the hip torques). The summary counts the steps."""
    summary, run = standup_run
    steps = summary["hydraulic_steps"]
    assert steps["step_tolerance"] == 3e-4 and steps["double_substep"] > 0.9 * 6000
    rec, hs, info, err = simulate_body(_scenario("sim.step_tolerance=0.0"))
    assert err is None and hs.step_stats.sum() == 0
    fixed = rec.channels()
    compared = 0
    np.testing.assert_array_equal(run.time, fixed["time"])
    for key, now in run.channels.items():
        ref = fixed[key]
        rng = np.ptp(ref)
        if key == "time" or rng == 0.0:
            continue
        assert np.sqrt(np.mean((now - ref) ** 2)) < 1e-3 * rng, key
        compared += 1
    assert compared > 100


def test_linear_second_pass_agrees_with_the_solve_at_every_step(standup_run):
    """The default second pass (sim.second_pass = "linear": the first constraint solve's linear response to the new
    force, the mobility and its factor refreshed every 4th step and wherever the constraint rows or their states
    change) against MuJoCo's solve at every step with the mobility refreshed every step, the most exact coupling
    of the former path, over the whole stand-up: every recorded channel within 1e-4 of its range (measured 1.1e-5;
    the former default, the solve with the mobility every 4th step, is 2.5e-3 from the same reference, the supply
    pressure, forces 1.8e-3: docs/coupling.md). The summary counts the passes."""
    summary, run = standup_run
    passes = summary["second_pass"]
    assert passes["method"] == "linear" and passes["body_steps"] == 6000
    assert passes["linear"] > 0.99 * passes["body_steps"], passes
    rec, hs, info, err = simulate_body(_scenario('sim.second_pass="solve"', "sim.mobility_interval=1"))
    assert err is None and info["second_pass"]["linear"] == 0
    ref = rec.channels()
    compared = 0
    for key, now in run.channels.items():
        rng = np.ptp(ref[key])
        if key == "time" or rng == 0.0:
            continue
        assert np.sqrt(np.mean((now - ref[key]) ** 2)) < 1e-4 * rng, key
        compared += 1
    assert compared > 100


def test_start_from_the_static_loads(standup_run):
    """After the equilibrium start and settling, the big static loads (knees, ankles) are those of the squat's
    statics (feet as the base, exo_mj.body.static_joint_torques) within 10 %."""
    from exo_mj import body
    from exo_mj import constants as C
    import mujoco

    _, run = standup_run
    model = body.load_model(run.summary["model"], payload_kg=30.0, heel_support_m=0.35)
    data = mujoco.MjData(model)
    data.qpos[:] = run.qpos[0]
    mujoco.mj_forward(model, data)
    tau = body.static_joint_torques(model, qpos=run.qpos[0])
    arms = body.moment_arms(model, data)
    for i, cyl in enumerate(C.CYLINDERS):
        if C.CYLINDER_TYPE[cyl] in ("knee", "ankle"):
            expected = tau[C.CYLINDER_JOINT[cyl]] / arms[i]
            assert run.channel(f"{cyl}.force")[0] == pytest.approx(expected, rel=0.10), cyl


def test_convergence_halving_both_steps():
    """Halving the body step and the hydraulic sub-step (defaults 0.5 ms / 250 us) changes forces and joint angles
    < 0.5 % RMS of their range (measured: forces 0.17 %, joint angles 0.13 %)."""
    runs = []
    for dt, h in ((5e-4, 2.5e-4), (2.5e-4, 1.25e-4)):
        sc = _scenario(f"sim.body_timestep={dt}", f"sim.hydraulic_substep={h}", "sim.record_rate=500.0")
        rec, hs, info, err = simulate_body(sc)
        assert err is None
        runs.append(rec.channels())
    a, b = runs
    n = min(len(a["time"]), len(b["time"]))
    np.testing.assert_allclose(a["time"][:n], b["time"][:n], atol=1e-9)
    for key in a:
        if key.endswith(".force") or (key.startswith("joint.") and key.endswith(".angle")):
            ref = b[key][:n]
            rng = ref.max() - ref.min()
            err = np.sqrt(np.mean((a[key][:n] - ref) ** 2)) / rng
            assert err < 0.005, f"{key}: {err:.4f}"


def test_rosenbrock_default_agrees_with_fine_rk4():
    """The default hydraulic integrator (ROS34PW2 with the block Jacobian, 250 us) against RK4 at 31.25 us (4x
    inside its stability limit) over 1 s of the coupled stand-up: cylinder forces, chamber pressures and spools
    within 1e-3 RMS of their range (measured: forces 2.8e-4, chamber pressures 3.6e-4, spools 6e-5), joint angles
    within 10 urad (measured 3 urad)."""
    runs = []
    for extra in ((), ('sim.integrator="rk4"', "sim.hydraulic_substep=3.125e-5")):
        rec, hs, info, err = simulate_body(_scenario("duration=1.0", *extra))
        assert err is None
        runs.append(rec.channels())
    rosw, rk4 = runs
    for key in rk4:
        if key.endswith((".force", ".p_a", ".p_b", ".spool")):
            r = rk4[key]
            assert np.sqrt(np.mean((rosw[key] - r) ** 2)) / (r.max() - r.min()) < 1e-3, key
        if key.startswith("joint.") and key.endswith(".angle"):
            assert np.abs(rosw[key] - rk4[key]).max() < 1e-5, key  # rad


def test_reduced_fidelity_runs_with_the_default_integrator():
    """The reduced level's linearised start has a slowly growing 11 Hz arm mode (Re lambda ~ +2 1/s) that the
    nonlinear loop holds; the start-up check compares with the exact growth exp(h Re lambda), as RK4's does, and
    lets the run go."""
    rec, hs, info, err = simulate_body(_scenario("duration=0.2", 'sim.fidelity="reduced"'))
    assert err is None
    st = info["stability"]
    assert st["integrator"] == "rosw" and st["stable_at_margin"] and st["max_real_part_per_s"] > 0
    assert st["modes_of"] == "the full Jacobian"  # the radius above 1 asked for the growth allowance


def test_run_bundle_with_a_small_video(tmp_path):
    import imageio.v3 as iio

    sc = _scenario("duration=0.5", "video.width=160", "video.height=120", "video.fps=10")
    summary, out, code = runner.run_scenario(sc, tmp_path / "v", progress=False)
    assert code == 0
    for name in ("summary.json", "timeseries.npz", "scenario.toml", "video.mp4", "plots/displacement.png",
                 "plots/power.png"):
        assert (out / name).is_file(), name
    frames = iio.imread(out / "video.mp4")
    assert abs(len(frames) - 10 * 0.5) <= 1
    assert frames.shape[1:3] == (120, 160)
    assert np.abs(frames[-1].astype(float) - frames[0].astype(float)).mean() > 0.5  # the body and cursor moved
    # the saved scenario reloads to the same resolved scenario
    again = scn.load(out / "scenario.toml")
    assert again.video.fps == 10 and again.duration == 0.5
    assert again == sc


def test_mobility_coupling_agrees_with_a_fine_explicit_reference():
    """The default coupling (rods as local states, 0.5 ms body step) against the plain explicit coupling at a
    25 us body step (omega_h dt <= 0.04 for the stiffest drive, where explicit coupling is accurate to a few %,
    docs/sources.md#coupling-stability), over the first 0.5 s of the stand-up."""
    runs = []
    for extra in ((), ('sim.coupling="explicit"', "sim.body_timestep=2.5e-5", "sim.hydraulic_substep=1.25e-5")):
        rec, hs, info, err = simulate_body(_scenario("duration=0.5", *extra))
        assert err is None
        runs.append(rec.channels())
    mob, ref = runs
    n = min(len(mob["time"]), len(ref["time"]))
    for key in ref:
        if key.endswith(".force"):
            r = ref[key][:n]
            assert np.sqrt(np.mean((mob[key][:n] - r) ** 2)) / (r.max() - r.min()) < 0.05, key
        if key.startswith("joint.") and key.endswith(".angle"):
            assert np.abs(mob[key][:n] - ref[key][:n]).max() < 1e-3, key  # rad


def _standup_model():
    from exo_mj import body

    sc = _scenario()
    return body.load_model(scn.resolve_path(sc.body.model), payload_kg=sc.body.payload,
                           heel_support_m=sc.body.heel_support)


def _coupled_sim(model=None, **kw):
    """A CoupledSimulation of the stand-up scenario, prepared and settled for 0.05 s (feet on the ground)."""
    from exo_mj import motion
    from exo_mj.coupling import CoupledSimulation

    sc = _scenario()
    s = sc.sim
    model = _standup_model() if model is None else model
    dt = s.body_timestep
    ref = motion.GAITS["standup"](model, sc.motion, dt, 1.0)
    sim = CoupledSimulation(model, hydraulic_params(sc), ref, dt, s.hydraulic_substep, integrator=s.integrator,
                            balance_k=sc.balance.stiffness, balance_c=sc.balance.damping,
                            pressure_setpoint=sc.hydraulics.pressure_setpoint, **kw)
    sim.prepare()
    sim.settle(0.05)
    return sim


def test_hessian_mobility_equals_finite_differences():
    """The constrained mobility from the Newton solver's constraint Hessian, A = J_ten (M + J^T D J)^-1 J_ten^T,
    against finite differences of MuJoCo's forward dynamics, 0.3 s into the stand-up with both feet in contact
    (48 pyramidal contact rows). Measured: largest entry difference 2e-13 of the largest entry (central, 1 N
    probes) and 1e-14 (one-sided, 50 N); over a whole stand-up the 1 N central difference stays < 1e-10 in all but
    the few steps where a probe flips a contact row's state."""
    import mujoco

    sim = _coupled_sim()
    assert sim.mobility_method == "hessian"
    for _ in range(600):
        sim.step()
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    assert d.nefc >= 48 and m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    a_h = sim.measure_mobility("hessian")
    assert np.all(np.diag(a_h) > 0) and np.array_equal(a_h, a_h.T)
    for probe, central in ((1.0, True), (50.0, False)):
        mujoco.mj_forward(m, d)
        a_fd = sim.measure_mobility("fd", probe=probe, central=central)
        assert np.abs(a_fd - a_h).max() <= 1e-9 * np.abs(a_h).max(), (probe, central)

    # the same with MuJoCo's sparse constraint Jacobian (converted to dense rows for the Hessian)
    model = _standup_model()
    model.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
    sparse = _coupled_sim(model=model)
    assert mujoco.mj_isSparse(sparse.model)
    for name in ("qpos", "qvel", "ctrl", "qfrc_applied", "qacc_warmstart"):
        getattr(sparse.data, name)[:] = getattr(d, name)
    mujoco.mj_forward(sparse.model, sparse.data)
    np.testing.assert_allclose(sparse.measure_mobility("hessian"), a_h, rtol=0, atol=1e-12 * np.abs(a_h).max())


def test_linear_second_pass_is_the_constraint_solve_at_fixed_states():
    """The linear second pass (sim.second_pass = "linear") against MuJoCo's own solve, 0.3 s into the stand-up (48
    contact rows), with a fresh Hessian factor: a change dF of the ten cylinder forces (alternating signs, 10 N to
    10 kN) either keeps every constraint row in its state, and then the accelerations are the solver's to 1e-8 of
    their change (measured 1e-14 at 10 and 100 N) and M qacc = qfrc_smooth + qfrc_constraint holds for the
    integrator, or it changes some rows' states in the solve (12 and 38 rows at 1 and 10 kN, where the linear answer
    would be 6 % and 95 % off), and then the linear check says so: the solver must run."""
    import mujoco

    from exo_mj import coupling_kernels as K

    sim = _coupled_sim()
    for _ in range(600):
        sim.step()
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    sim._refresh_mobility()
    assert sim._h_factor and d.nefc >= 48
    states = (d.iefc_state if d.nisland else d.efc_state).copy()
    pattern = np.array([1.0, -1.0] * 5)
    kept = changed = 0
    for scale in (10.0, 100.0, 1e3, 1e4):
        solved, lin = mujoco.MjData(m), mujoco.MjData(m)
        for x in (solved, lin):
            mujoco.mj_copyData(x, m, d)
            x.ctrl[:10] += scale * pattern
        mujoco.mj_forwardSkip(m, solved, mujoco.mjtStage.mjSTAGE_VEL, 1)
        same = np.array_equal(solved.iefc_state if solved.nisland else solved.efc_state, states)
        qfrc_prev, force_prev = lin.qfrc_actuator.copy(), lin.actuator_force[:10].copy()
        mujoco.mj_fwdActuation(m, lin)
        rows = (lin.iefc_state, lin.map_iefc2efc) if lin.nisland else (lin.efc_state, np.zeros(0, np.int32))
        qn, dq = np.zeros(m.nv), np.zeros(m.nv)
        ok = K.linear_response(sim._G, force_prev, lin.actuator_force, lin.qacc, lin.efc_J, lin.efc_aref, *rows,
                               lin.ne, lin.nf, qn, dq)
        assert ok == same, scale
        if not ok:
            changed += 1
            continue
        kept += 1
        K.apply_linear_response(sim._lay, lin.M, qfrc_prev, lin.qfrc_actuator, dq, lin.qfrc_smooth,
                                lin.qfrc_constraint, lin.qacc)
        change = np.abs(solved.qacc - d.qacc).max()
        assert np.abs(lin.qacc - solved.qacc).max() <= 1e-8 * change, scale
        ma = np.zeros(m.nv)
        mujoco.mj_mulM(m, lin, ma, lin.qacc)
        total = lin.qfrc_smooth + lin.qfrc_constraint
        assert np.abs(ma - total).max() <= 1e-9 * np.abs(total).max(), scale
    assert kept >= 2 and changed >= 1, (kept, changed)


def test_mobility_falls_back_to_finite_differences_for_elliptic_cones():
    import mujoco

    model = _standup_model()
    model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    sim = _coupled_sim(model=model)
    assert sim.mobility_method == "fd"
    with pytest.raises(ValueError, match="elliptic"):
        _coupled_sim(model=model, mobility_method="hessian")
