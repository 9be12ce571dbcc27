"""Physics checks of the hydraulic core (issue 2). Every expected value is recomputable from the parameters."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from exo_mj.errors import InputError
from exo_mj.hydraulics import experiments as E
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import hold_reference, solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem
from exo_mj.hydraulics.params import HydraulicParams, describe, load_params, params_from_dict
from exo_mj.hydraulics.stability import check_substep, rk4_max_step, rosw_amplification, spectrum
from exo_mj.units import BAR, LPM

TABLE3_LOADS = np.array([4038, 2960, 2960, 4038, 2960, 2960, 4230, 2342, 4230, 2342.0])  # N, paper Table 3


def test_every_parameter_has_unit_and_source():
    for section, name, value, unit, source, doc in describe():
        assert unit, f"{section}.{name} has no unit"
        assert source, f"{section}.{name} has no source"


def test_state_count_is_the_papers_116():
    hs = HydraulicSystem()
    assert hs.nstate == 116 == 10 * 11 + 6
    assert len(hs.state_names()) == 116
    assert HydraulicSystem(fidelity="reduced").n_active_states == 66


def test_parameter_validation_messages(tmp_path):
    bad = tmp_path / "h.toml"
    bad.write_text("[cylinder.knee]\nbore = 0.02\nrod_diameter = 0.02\n")
    with pytest.raises(InputError, match=r"cylinder.knee.rod_diameter: .*smaller than the bore"):
        load_params(bad)
    with pytest.raises(InputError, match=r"pump.pressure_setpoint: .*\[20, 210\] bar"):
        params_from_dict({"pump": {"pressure_setpoint": 5e6 * 10}})
    with pytest.raises(InputError, match=r"valve.colour: unknown key"):
        params_from_dict({"valve": {"colour": 1.0}})
    with pytest.raises(InputError, match="dead_volume_a"):
        params_from_dict({"cylinder": {"hip": {"dead_volume_a": -1e-6}}})
    with pytest.raises(InputError, match="file not found"):
        load_params(tmp_path / "missing.toml")


def test_compiled_rhs_equals_python_twin_on_random_states():
    """The compiled RHS and the same function run by the Python interpreter agree to ~1e-12."""
    rng = np.random.default_rng(1)
    hs = HydraulicSystem()
    hs.set_prescribed_masses(rng.uniform(5, 80, 10))
    hs.set_reference(rng.uniform(0, 0.1, 10), c1=rng.uniform(-0.1, 0.1, 10))
    hs.set_closed_loop()
    for trial in range(3):
        y = hs.rest_state() * (1 + 0.3 * rng.standard_normal(hs.nstate))
        for i in range(hs.n):
            y[hs.drive_index(i, M.XS)] = rng.uniform(-3e-4, 3e-4)
            y[hs.drive_index(i, M.PHI)] = rng.uniform(-2e-3, 2e-3)
            y[hs.drive_index(i, M.V)] = rng.uniform(-0.2, 0.2)
        d1 = np.zeros(hs.nstate)
        d2 = np.zeros(hs.nstate)
        o1, o2 = np.zeros((10, M.NO)), np.zeros((10, M.NO))
        g1, g2 = np.zeros(M.NOG), np.zeros(M.NOG)
        M.rhs(0.3, y, hs.G, hs.S, hs.D, hs.U, hs.A, d1, o1, g1)
        M.rhs.py_func(0.3, y, hs.G, hs.S, hs.D, hs.U, hs.A, d2, o2, g2)
        assert np.max(np.abs(d1 - d2) / (np.abs(d1).max())) < 1e-12
        np.testing.assert_allclose(o1, o2, rtol=1e-12, atol=1e-9)


def test_mass_conservation_at_every_node_on_random_states():
    """Net inflow = (V/beta) dp/dt + dV/dt at the cylinder chambers, the pilot chambers and the supply line."""
    rng = np.random.default_rng(7)
    p = HydraulicParams()
    hs = HydraulicSystem(p)
    beta = p.fluid.bulk_modulus
    for trial in range(5):
        y = hs.rest_state()
        y[M.PS] = rng.uniform(50, 200) * BAR
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            y[b + M.PA], y[b + M.PB] = rng.uniform(5, 150, 2) * BAR
            y[b + M.PY1], y[b + M.PY2] = rng.uniform(20, 100, 2) * BAR
            y[b + M.XS] = rng.uniform(-2.5e-4, 2.5e-4)
            y[b + M.VS] = rng.uniform(-0.05, 0.05)
            y[b + M.Z] = rng.uniform(0.1, 0.9) * c.stroke
            y[b + M.V] = rng.uniform(-0.2, 0.2)
        dydt, O, OG = hs.evaluate(0.0, y)
        v = p.valve
        q_total = 0.0
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            va = c.dead_volume_a + c.area_a * y[b + M.Z]
            vb = c.dead_volume_b + c.area_b * (c.stroke - y[b + M.Z])
            q_leak = c.leakage * (y[b + M.PA] - y[b + M.PB])
            # chamber A: inflow from the valve minus leakage = V/beta dp/dt + A_A v
            lhs = O[i, M.O_QA] - q_leak
            rhs = va / beta * dydt[b + M.PA] + c.area_a * y[b + M.V]
            assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-16)
            lhs = O[i, M.O_QB] + q_leak
            rhs = vb / beta * dydt[b + M.PB] - c.area_b * y[b + M.V]
            assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-16)
            # pilot chambers: sum over both = total inflow - outflow; check through the supply balance below
            v1 = v.control_chamber_volume + v.spool_area * y[b + M.XS]
            v2 = v.control_chamber_volume - v.spool_area * y[b + M.XS]
            pilot_in = O[i, M.O_QPILOT]
            k_c = v.nozzle_discharge * math.pi * v.nozzle_diameter * math.sqrt(2 / p.fluid.density)
            h = v.flapper_length * y[b + M.PHI]
            dpl = p.fluid.laminar_pressure
            eps = 0.02 * v.flapper_gap
            f1 = 0.5 * ((v.flapper_gap - h) + math.sqrt((v.flapper_gap - h) ** 2 + eps**2))
            f2 = 0.5 * ((v.flapper_gap + h) + math.sqrt((v.flapper_gap + h) ** 2 + eps**2))
            qn = (k_c * f1 * M.ssqrt(y[b + M.PY1], dpl) + k_c * f2 * M.ssqrt(y[b + M.PY2], dpl))
            lhs = pilot_in - qn
            rhs = v1 / beta * dydt[b + M.PY1] + v2 / beta * dydt[b + M.PY2]  # dV1 + dV2 = 0
            assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-16)
            q_total += O[i, M.O_QSUP]
        # supply line (4.3)-(4.4): pump flow - drives - regulator - relief = K_cz dp/dt
        lhs = OG[M.OG_QPUMP] - q_total - OG[M.OG_QREG] - OG[M.OG_QRELIEF]
        rhs = p.supply.volume / p.supply.bulk_modulus * dydt[M.PS]
        assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-16)


@pytest.fixture(scope="module")
def valve_steps():
    return {p: E.valve_step(p * BAR) for p in (70, 210)}


def test_valve_step_t90_in_catalogue_class(valve_steps):
    t90_210 = valve_steps[210]["t90_s"]
    assert 3e-3 <= t90_210 <= 8e-3  # Moog G77x: 0-100 % in 4 ms; docs/sources.md#step-response-reference
    # slower at 70 bar, roughly as p^-1/2: the ratio lies between 1 and sqrt(3)
    ratio = valve_steps[70]["t90_s"] / t90_210
    assert 1.2 < ratio < math.sqrt(3) * 1.1


def test_pilot_flow_in_catalogue_range(valve_steps):
    assert 0.3 * LPM <= valve_steps[210]["pilot_flow_m3s"] <= 0.8 * LPM


def test_steady_spool_position_matches_torque_balance(valve_steps):
    v = HydraulicParams().valve
    expected = v.steady_spool_position(v.rated_current)  # K_t i / ((r + b) K_w)
    assert valve_steps[210]["final_spool_m"] == pytest.approx(expected, rel=0.01)


def test_rated_flow_within_5_percent_of_10_lpm():
    q, _ = E.rated_flow()
    assert q == pytest.approx(10 * LPM, rel=0.05)


def test_pump_settles_within_droop_and_loop_is_stable():
    droop = 4 * BAR  # Rexroth RD 92711: DR pressure rise q_max -> 0 about 4 bar
    r = E.pump_step(210 * BAR, 15 * LPM)
    assert abs(r["steady_state_error_Pa"]) <= droop
    assert r["dip_Pa"] > 0  # the step is felt
    for p_set in (20, 100, 210):
        ev_pump, _ = E.pump_loop_eigenvalues(p_set * BAR)
        assert ev_pump.real.max() < 0, f"unstable regulator at {p_set} bar: {ev_pump}"


def _transient_system(fidelity="full"):
    hs = HydraulicSystem(drive_types=("knee",), drive_names=("knee",), fidelity=fidelity)
    hs.set_prescribed_masses([40.0])
    z0 = 0.05
    i_d = solve_equilibrium(hs, [z0], [1500.0])
    hold_reference(hs, i_d)
    # reference ramp 0.15 m/s after t = 0 plus a small sine: valve, cylinder and pump all move
    hs.set_reference(hs.U[0, M.U_C0], c1=0.15, amp=0.004, omega=2 * math.pi * 8, phase=0.0, t0=0.0)
    return hs


def _record(hs, step, T=0.2, dt=1e-3):
    rows = []
    for _ in range(int(round(T / dt))):
        step(hs, dt)
        _, O, _ = hs.evaluate()
        b = hs.drive_index(0, 0)
        rows.append((O[0, M.O_FNET], hs.y[b + M.PA], hs.y[b + M.PB], hs.y[M.PS], hs.y[b + M.XS]))
    return np.array(rows)


def _normalised_error(a, b):
    rng = b.max(axis=0) - b.min(axis=0)
    return (np.abs(a - b).max(axis=0) / rng).max()


def _held_at_table3(fraction):
    """Ten drives with 40 kg rods held by the equilibrium start at ``fraction`` of their strokes against Table 3's
    loads. Returns (hs, strokes (10,), z0 (10,))."""
    hs = HydraulicSystem()
    hs.set_prescribed_masses([40.0] * 10)
    strokes = np.array([c.stroke for c in hs.cylinders])
    z0 = fraction * strokes
    hold_reference(hs, solve_equilibrium(hs, z0, TABLE3_LOADS))
    return hs, strokes, z0


@pytest.fixture(scope="module")
def radau_transient():
    """The knee transient of _transient_system over 0.2 s by solve_ivp(Radau, rtol 1e-9), as _record's rows."""
    ref_sys = _transient_system()
    y0 = ref_sys.y.copy()
    f = ref_sys.rhs_function()
    times = np.arange(1, 201) * 1e-3
    sol = solve_ivp(f, (0.0, 0.2), y0, method="Radau", rtol=1e-9, atol=ref_sys.default_atol() * 1e-2,
                    t_eval=times)
    assert sol.success
    rows = []
    for k in range(len(times)):
        _, O, _ = ref_sys.evaluate(times[k], sol.y[:, k])
        b = ref_sys.drive_index(0, 0)
        yk = sol.y[:, k]
        rows.append((O[0, M.O_FNET], yk[b + M.PA], yk[b + M.PB], yk[M.PS], yk[b + M.XS]))
    return np.array(rows)


def test_fast_integrator_agrees_with_radau_and_merson(radau_transient):
    radau = radau_transient
    rk4 = _record(_transient_system(), lambda hs, dt: hs.step_rk4(dt, 20e-6))
    merson = _record(_transient_system(), lambda hs, dt: hs.step_merson(dt, rtol=1e-8))
    assert _normalised_error(rk4, radau) < 0.005
    assert _normalised_error(merson, radau) < 0.005
    # the production method: ROS34PW2 with the block Jacobian at the default 250 us sub-step (measured 3.9e-3, the
    # spool; forces 6.8e-4), and it converges: halving the sub-step cuts the error at least 4x (measured 4.9x)
    errors = [_normalised_error(_record(_transient_system(), lambda hs, dt: hs.step_rosw(dt, h)), radau)
              for h in (250e-6, 125e-6)]
    assert errors[0] < 0.005
    assert errors[0] / errors[1] > 4.0


def test_block_jacobian_equals_the_blocks_of_the_full_jacobian():
    """The 13-probe block Jacobian of ROS34PW2 (pump block, drive blocks, the drives' supply-pressure column) equals
    those entries of the 116-column central-difference Jacobian; the difference left is the forward difference's
    truncation (probe 1e-6 of each state's scale; measured 1.2e-3 relative at worst, median 4e-10)."""
    hs, _, _ = _held_at_table3(0.3)
    hs.set_reference(hs.U[:, M.U_C0], c1=0.05)  # moving, so the spools are off null
    for _ in range(20):
        hs.step_rosw(1e-3, 250e-6)
    hs.refresh_jacobian(250e-6)
    J, Jb = hs.jacobian(), hs.block_jacobian_matrix()
    inside = np.zeros(J.shape, dtype=bool)
    inside[:M.NPUMP, :M.NPUMP] = True
    for i in range(hs.n):
        b = hs.drive_index(i, 0)
        inside[b:b + M.NDRV, b:b + M.NDRV] = True
        inside[b:b + M.NDRV, M.PS] = True
    assert not Jb[~inside].any()
    big = inside & (np.abs(J) > 1e-9 * np.abs(J).max())
    rel = np.abs(Jb - J)[big] / np.abs(J)[big]
    assert rel.max() < 5e-3 and np.median(rel) < 1e-6
    # entries that are structurally zero stay zero
    assert np.abs(Jb[inside & (J == 0.0)]).max() < 1e-6 * np.abs(J).max()


def test_rosw_amplification_is_the_tableau_stability_function():
    """The transformed-form stage maps in stability.py reproduce R(z) = 1 + z b^T (I - z (alpha + Gamma))^-1 1 of
    the ROS34PW2 tableau (Hairer-Wanner IV.7) on scalar problems, and the method is L-stable: |R| <= 1 on the
    negative real axis and R(-inf) = 0 (stiffly accurate)."""
    beta = M.ROSW_ALPHA + M.ROSW_GAMMAS
    for lam in (-1.0, -37.0, -2.0e4, -1.0e9, complex(-300.0, 4000.0)):
        h = 1e-3
        z = h * lam
        expected = 1 + z * M.ROSW_B @ np.linalg.solve(np.eye(4) - z * beta, np.ones(4))
        J = np.array([[lam]])
        got = rosw_amplification(J.astype(complex), J.astype(complex), h)[0, 0]
        assert got == pytest.approx(expected, rel=1e-10, abs=1e-12)
        if np.isreal(lam):
            assert abs(got) <= 1.0
    assert abs(rosw_amplification(np.array([[-1e12]]), np.array([[-1e12]]), 1e-3)[0, 0]) < 1e-6
    # with the stiff mode left out of W (Jb = 0) the method is explicit and a large step blows up
    assert abs(rosw_amplification(np.array([[-2.0e4]]), np.zeros((1, 1)), 1e-3)[0, 0]) > 1.0


@pytest.mark.parametrize("step_tolerance", [0.0, 3e-4])
def test_energy_ledger_closes_on_paper_standup_loads(step_tolerance):
    """3 s of the paper's stand-up: constant Table-3 loads, sinusoidal references, books close to round-off
    (measured 1.6e-15 of the pump energy; 1e-10 allows the sum of 3000 steps' rounding, and fails for any dropped
    or mis-weighted term: the smallest, leakage, is 4e-3) with the production integrator, ROS34PW2 at 250 us,
    on the sub-steps alone and with the step-size choice (its double steps' outputs on their own end points)."""
    hs, strokes, z0 = _held_at_table3(0.2)
    hs.step_tolerance = step_tolerance
    amp = 0.3 * strokes
    hs.set_reference(hs.U[:, M.U_C0] + amp, amp=amp, omega=2 * math.pi / 3.0, phase=-math.pi / 2, t0=0.0)
    hs.reset_ledger()
    e0 = hs.stored_energy()
    for _ in range(3000):
        hs.step_rosw(1e-3, 250e-6)
    books = hs.ledger()
    assert books["pump_energy"] > 0
    assert abs(books["relative_residual"]) < 1e-10
    assert (hs.step_stats[1] > 0) == (step_tolerance > 0)  # double steps taken where the choice is on
    # the compression term integrates to the change of V p^2 / (2 beta) up to the moving-wall correction
    assert books["compression_storage"] == pytest.approx(hs.stored_energy() - e0, abs=0.02 * books["pump_energy"])
    # every cylinder traced its reference
    z = hs.y[[hs.drive_index(i, M.Z) for i in range(10)]]
    assert np.all(np.abs(z - z0) < 0.01)  # back at the start after one period


def test_startup_check_refuses_unstable_substep():
    hs = HydraulicSystem(drive_types=("knee",), drive_names=("knee",))
    hs.set_prescribed_masses([40.0])
    hold_reference(hs, solve_equilibrium(hs, [0.05], [1000.0]))
    ev = spectrum(hs)
    h_max = rk4_max_step(ev)
    assert 5e-6 < h_max < 1e-4
    info = check_substep(hs, 20e-6)
    assert info["max_stable_step_s"] == pytest.approx(h_max)
    with pytest.raises(InputError, match="outside RK4's stability region"):
        check_substep(hs, 1.2 * h_max)
    # the Rosenbrock-W method with the block Jacobian is stable far beyond (the stiff modes sit inside the blocks)
    info = check_substep(hs, 1e-3, integrator="rosw")
    assert info["rosw_spectral_radius"] <= 1.0 and info["stable_at_margin"]
    # its summary's modes come from the drive and pump blocks alone (the full spectrum only where the test needs
    # the growth allowance): the couplings between them are weak
    fast = ev[np.argmax(np.abs(ev))]
    assert info["modes_of"].startswith("the drive and pump blocks")
    assert info["fastest_mode_Hz"] == pytest.approx(abs(fast) / (2 * math.pi), rel=1e-4)
    assert info["max_real_part_per_s"] == pytest.approx(ev.real.max(), rel=1e-3)


def test_reduced_fidelity_against_full():
    """Reduced level: step response within the docs/sources.md#reduced-order-valve fit error; forces close to the full model."""
    full = E.valve_step(210 * BAR)
    red = E.valve_step(210 * BAR, fidelity="reduced")
    t = full["time"]
    err_step = np.sqrt(np.mean((full["fraction"] - np.interp(t, red["time"], red["fraction"])) ** 2))
    assert err_step < 0.05  # RMS error of the normalised step, stated in docs/fidelity.md
    a = _record(_transient_system("full"), lambda hs, dt: hs.step_rk4(dt, 20e-6))
    b = _record(_transient_system("reduced"), lambda hs, dt: hs.step_rk4(dt, 20e-6))
    force_err = np.sqrt(np.mean((a[:, 0] - b[:, 0]) ** 2)) / (a[:, 0].max() - a[:, 0].min())
    assert force_err < 0.10


def test_static_equilibrium_start_holds_without_a_jolt():
    """Chamber pressures, spool null and pump state solved for given rods and loads: nothing moves afterwards."""
    hs, _, z0 = _held_at_table3(0.3)
    dydt, O, _ = hs.evaluate()
    np.testing.assert_allclose(O[:, M.O_FP], TABLE3_LOADS, rtol=1e-6)  # p_a A_a - p_b A_b = P_eo
    for _ in range(100):
        hs.step_rk4(1e-3, 20e-6)
    z = hs.y[[hs.drive_index(i, M.Z) for i in range(10)]]
    assert np.abs(z - z0).max() < 1e-6  # m, after 0.1 s
    assert abs(hs.y[M.PS] - hs.S[M.S_PSET]) < 4 * BAR  # within the regulator droop


def test_committed_parameter_file_equals_the_defaults():
    """models/hydraulics.toml is the generated listing of the defaults (`exo-mj params --toml`)."""
    from exo_mj.hydraulics.params import to_toml
    from exo_mj.scenario import REPO_ROOT

    path = REPO_ROOT / "models" / "hydraulics.toml"
    assert path.read_text() == to_toml()
    assert load_params(path) == HydraulicParams()


def test_voltage_driven_coil_is_slower_than_current_drive():
    """(2.1): with voltage drive the coil's L/R lag (2.4 ms) adds to the spool response (docs/sources.md#current-controlled-amplifier:
    t90 4.2 -> 8.2 ms at 210 bar); the steady spool position is the same."""
    from exo_mj.hydraulics.params import Amplifier

    cur = E.valve_step(210 * BAR, duration=0.04)
    volt = E.valve_step(210 * BAR, params=HydraulicParams(amplifier=Amplifier(drive="voltage")), duration=0.04)
    assert volt["t90_s"] > cur["t90_s"] + 1.5e-3
    assert volt["final_spool_m"] == pytest.approx(cur["final_spool_m"], rel=0.01)


def test_equilibrium_newton_over_all_drives_matches_the_hybrid_method_drive_by_drive():
    """The start solve's Newton on all ten drives at once (one network evaluation per Jacobian column of every
    drive) rests on the drives seeing each other only through the supply pressure: perturbing one drive leaves
    every other drive's rates unchanged, bit for bit. Its root is the one Powell's hybrid method finds drive by
    drive, and every solved rate is zero there."""
    from exo_mj.hydraulics import equilibrium as EQ

    hs, _, _ = _held_at_table3(0.3)
    dydt0, _, _ = hs.evaluate()
    y = hs.y.copy()
    b3 = hs.drive_index(3, 0)
    y[b3 + M.PA] *= 1.01
    y[b3 + M.XS] += 1e-7
    dydt1, _, _ = hs.evaluate(y=y)
    others = np.ones(hs.nstate, bool)
    others[:M.NPUMP] = False
    others[b3:b3 + M.NDRV] = False
    assert np.array_equal(dydt0[others], dydt1[others])

    unknowns = np.array(EQ._DRIVE_UNKNOWNS)
    idx = np.array([hs.drive_index(i, 0) for i in range(10)])[:, None] + unknowns
    v = hs.params.valve
    ps = hs.S[M.S_PSET]
    scale = np.array((v.rated_current, 1e-4, 1e-2, ps, ps, 1e-7, 1e-4, ps, ps))  # the solve's own scales
    rate_scale = EQ._rate_scale(scale)
    max_force = np.array([max(c.max_force(ps), 1.0) for c in hs.cylinders])
    hs.U[:, M.U_KPON] = 0.0  # the demand is an unknown, as in the solve
    start = np.column_stack([hs.y[idx] / scale, hs.U[:, M.U_IBIAS] / v.rated_current]) * 1.001  # 0.1 % off
    x = start.copy()
    ok = EQ._newton_drives(hs, hs.t, idx, scale, rate_scale, max_force, x, v.rated_current)
    assert ok.all()
    r = EQ._residuals(hs, hs.t, idx, scale, rate_scale, max_force, x, v.rated_current)
    assert np.abs(r).max() < 1e-9  # rates as relative change per millisecond, forces over the largest force
    for i in (0, 3, 7):  # the hybrid method from the same start, drive by drive, at the same supply pressure
        xi = EQ._solve_drive_hybr(hs, hs.t, i, unknowns, scale, rate_scale, max_force[i], hs.U[i, M.U_L0],
                                  start[i], 1e-12, None)
        np.testing.assert_allclose(xi, x[i], rtol=1e-7, atol=1e-9)


def test_radius_bound_is_an_upper_bound_that_closes_on_the_radius():
    """Gelfand's formula from above: ||R^m||^(1/m) >= rho(R) for every m, and -> rho(R) as m grows; the start-up
    check passes its margin step on the bound alone where it is at most 1."""
    from exo_mj.hydraulics.stability import radius_bound

    rng = np.random.default_rng(7)
    for _ in range(5):
        V = rng.standard_normal((30, 30))  # non-normal: eigenvectors far from orthogonal
        lam = rng.uniform(-0.999, 0.999, 30)
        R = V @ np.diag(lam) @ np.linalg.inv(V)
        rho = np.abs(lam).max()
        b = radius_bound(R)
        assert rho * (1 - 1e-12) <= b <= rho * (1 + 1e-4)
    jordan = np.eye(4) * 0.9 + np.eye(4, k=1) * 50.0  # defective: ||R^m|| ~ m^3 rho^m
    assert 0.9 <= radius_bound(jordan) <= 0.9 * (1 + 1e-4)
    assert radius_bound(np.zeros((3, 3))) == 0.0


def test_block_inverse_of_w_is_the_inverse():
    """The start-up check inverts W = I - gamma h J_b by its blocks (pump first, then each drive beside the
    supply-pressure column): it is W's inverse, and a matrix with any other entry gets the dense inverse."""
    from exo_mj.hydraulics.stability import _inverse_pump_first

    hs, _, _ = _held_at_table3(0.3)
    h = 250e-6
    hs.refresh_jacobian(h)
    mask = hs.active_state_mask()
    w = np.eye(mask.sum()) - M.ROSW_GAMMA * h * hs.block_jacobian_matrix()[np.ix_(mask, mask)]
    inv = _inverse_pump_first(w, mask)
    assert np.abs(inv @ w - np.eye(len(w))).max() < 1e-5  # entries span ~1e-10..1e10 (SI states)
    assert np.all(inv[:M.NPUMP, M.NPUMP:] == 0.0)  # block lower-triangular, as W
    w2 = w.copy()
    w2[0, -1] = 1e-3  # a pump row seeing a drive state: not block-triangular any more
    np.testing.assert_array_equal(_inverse_pump_first(w2, mask), np.linalg.inv(w2))


def test_ros34pw2_embedded_pair_orders_and_stiff_limits():
    """The error estimate's pair (Rang & Angermann 2005; PETSc's RA34PW2 and MATLODE carry the same numbers): the
    main weights meet the Rosenbrock order conditions to order 3, the embedded ones to order 2 and not 3 (Hairer-
    Wanner IV.7, Table 7.1, with beta'_i the off-diagonal row sums of alpha + Gamma); the main method is L-stable,
    R(-inf) = 0, the embedded one is not, R^(-inf) = -0.478: why the estimate leaves out the stiff pilot stage
    (HydraulicSystem.error_weights)."""
    g, A = M.ROSW_GAMMA, M.ROSW_ALPHA
    Bp = A + M.ROSW_GAMMAS - g * np.eye(4)
    bp, a = Bp.sum(axis=1), A.sum(axis=1)

    def conditions(b):
        return np.array([b.sum() - 1, b @ bp - (0.5 - g), b @ a ** 2 - 1 / 3, b @ Bp @ bp - (1 / 6 - g + g * g)])

    from exo_mj.hydraulics import rosw
    assert np.abs(conditions(M.ROSW_B)).max() < 1e-15
    assert np.abs(conditions(rosw.ROSW_BHAT)[:2]).max() < 1e-15
    assert np.abs(conditions(rosw.ROSW_BHAT)[2:]).min() > 0.03  # order 2 only: the difference estimates the error
    beta = A + M.ROSW_GAMMAS

    def R(b, z):
        return 1 + z * b @ np.linalg.solve(np.eye(4) - z * beta, np.ones(4))

    assert abs(R(M.ROSW_B, -1e9)) < 1e-6
    assert R(rosw.ROSW_BHAT, -1e9) == pytest.approx(-0.47835, abs=1e-4)
    np.testing.assert_allclose(rosw.ROSW_E, (M.ROSW_B - rosw.ROSW_BHAT) @ np.linalg.inv(M.ROSW_GAMMAS))


def test_step_size_choice_takes_double_steps_and_falls_back_to_the_sub_steps(radau_transient):
    """step_tolerance > 0: each pair of 250 us sub-steps is one 500 us step where the embedded estimate allows.
    On the knee transient (ramp + 8 Hz sine) the default 3e-4 spends 73 % of the time in double steps (108 of 400
    pairs rejected) and stays as close to Radau as the sub-steps (both 3.9e-3 of range, the spool); a tolerance no
    estimate meets rejects every trial and gives the sub-steps' trajectory (to round-off: only the outputs'
    trapezoidal sums are added in another order)."""
    radau = radau_transient
    runs = {}
    for tol in (0.0, 3e-4, 1e-14):
        hs = _transient_system()
        hs.step_tolerance = tol
        runs[tol] = (_record(hs, lambda s, dt: s.step_rosw(dt, 250e-6)), hs.step_stats.copy(), hs.y.copy())
    fixed, default, never = runs[0.0], runs[3e-4], runs[1e-14]
    assert fixed[1].sum() == 0  # the fixed sub-steps count nothing
    single, double, rejected = default[1]
    assert 2 * double / (single + 2 * double) > 0.5 and rejected > 0
    assert _normalised_error(default[0], radau) < 1.2 * _normalised_error(fixed[0], radau) + 1e-4
    assert list(never[1]) == [800, 0, 400]  # 0.2 s: 400 pairs, every trial rejected, 800 sub-steps
    np.testing.assert_allclose(never[2], fixed[2], rtol=1e-12, atol=1e-12 * np.abs(fixed[2]).max())
    np.testing.assert_allclose(never[0], fixed[0], rtol=1e-10, atol=1e-9)


def test_startup_check_refuses_an_unstable_double_step():
    """With the step-size choice on, the start-up check also covers the steps of twice the sub-step. Two knee drives
    coupled through a strong off-diagonal mobility (A = [[0.5, 0.495], [0.495, 0.5]] 1/kg, left explicit by the
    block Jacobian): ROS34PW2 is stable at 250 and 325 us (spectral radius 0.9997 / 0.9996) but not at 500 us (1.07),
    so the sub-steps pass and the choice is refused on its own key, with the step that would be allowed."""
    hs = HydraulicSystem(drive_types=("knee", "knee"), drive_names=("a", "b"))
    hs.set_prescribed_masses([40.0, 40.0])
    hold_reference(hs, solve_equilibrium(hs, [0.05, 0.05], [1000.0, 1000.0]))
    hs.A[:, :] = [[0.5, 0.495], [0.495, 0.5]]
    info = check_substep(hs, 2.5e-4, integrator="rosw")
    assert info["stable_at_margin"] and "double_step_spectral_radius" not in info
    hs.step_tolerance = 3e-4
    with pytest.raises(InputError, match=r"sim.step_tolerance: steps of twice the sub-step \(500.0 us\) are outside"):
        check_substep(hs, 2.5e-4, integrator="rosw")
    # with 40 kg on each rod (the same coupling ratio) the double step is stable, and its radius is reported
    hs.A[:, :] = [[0.025, 0.0225], [0.0225, 0.025]]
    info = check_substep(hs, 2.5e-4, integrator="rosw")
    assert info["double_step_spectral_radius"] <= 1.0
