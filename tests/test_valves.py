"""The valve-type registry and the direct-drive valve (issue 11): catalogue step, no pilot flow, the same rated
flow as the nozzle-flapper valve, mass and energy books, the block Jacobian and the start-up check with its frozen
states. Every expected value is recomputable from the parameters or the cited catalogue figure."""

import math

import numpy as np
import pytest

from exo_mj.hydraulics import components as HC
from exo_mj.hydraulics import experiments as E
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import hold_reference, solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem
from exo_mj.hydraulics.params import HydraulicParams
from exo_mj.hydraulics.stability import check_substep
from exo_mj.hydraulics.valves import VALVE_TYPES
from exo_mj.hydraulics.valves.direct_drive import FROZEN
from exo_mj.units import BAR, LPM

TABLE3_LOADS = np.array([4038, 2960, 2960, 4038, 2960, 2960, 4230, 2342, 4230, 2342.0])  # N, paper Table 3
DDV = "direct_drive"


@pytest.fixture(scope="module")
def ddv_steps():
    return {p: E.valve_step(p * BAR, valve_type=DDV, duration=0.05) for p in (70, 210)}


def test_direct_drive_step_in_catalogue_class(ddv_steps):
    """Moog D633 class: 0-100 % of the stroke in about 12 ms, read as the time to 90 % of the final position
    (docs/sources.md#direct-drive-valve). The catalogue gives a typical figure, not a bound, so +-25 % is accepted
    (9-15 ms); the model's own spread between 70 and 210 bar is the flow force on the blocked ports (5 %)."""
    for p, r in ddv_steps.items():
        assert 9e-3 <= r["t90_s"] <= 15e-3, f"{p} bar: t90 {r['t90_s'] * 1e3:.1f} ms"
    # a direct drive's dynamics do not depend on the supply (Moog D636 page, docs/sources.md#direct-drive-valve);
    # the nozzle-flapper valve's t90 changes by ~1.5x over the same range (tests/test_hydraulics.py)
    assert abs(ddv_steps[70]["t90_s"] / ddv_steps[210]["t90_s"] - 1.0) < 0.10
    # the spring-compensated position loop puts the unloaded spool at the rated stroke for the rated current
    x_r = HydraulicParams().valve.rated_stroke
    assert ddv_steps[210]["final_spool_m"] == pytest.approx(x_r, rel=0.01)


def test_direct_drive_has_no_pilot_flow_or_pilot_loss(ddv_steps):
    for r in ddv_steps.values():
        assert r["pilot_flow_m3s"] == 0.0 and r["pilot_power_W"] == 0.0
    hs = HydraulicSystem(valve_type=DDV)
    rng = np.random.default_rng(2)
    y = hs.rest_state()
    for i in range(hs.n):
        y[hs.drive_index(i, M.XS)] = rng.uniform(-2e-4, 2e-4)
        y[hs.drive_index(i, M.I_)] = rng.uniform(-0.5, 0.5)
    dydt, O, _ = hs.evaluate(0.0, y)
    assert not O[:, M.O_QPILOT].any() and not O[:, M.O_PPILOT].any()


def test_direct_drive_rated_flow_equals_the_nozzle_flapper_valves():
    """Same metering edges and rated stroke; the position loop's stiffness K_f K_x = 2e5 N/m gives the flow-force
    droop of the nozzle-flapper valve, so both pass 10 l/min at 70 bar valve drop (within the catalogue's 5 %)."""
    q_dd, _ = E.rated_flow(valve_type=DDV)
    q_nf, _ = E.rated_flow()
    assert q_dd == pytest.approx(10 * LPM, rel=0.05)
    assert q_dd == pytest.approx(q_nf, rel=0.02)


def test_frozen_states_and_their_rates():
    hs = HydraulicSystem(valve_type=DDV)
    assert hs.n_active_states == 116 - 10 * len(FROZEN) == 76
    assert VALVE_TYPES[DDV].frozen == FROZEN and not VALVE_TYPES[DDV].has_pilot
    # the reduced fidelity level does not apply to a valve without pilot stage: the same states
    assert HydraulicSystem(valve_type=DDV, fidelity="reduced").n_active_states == 76
    dydt, _, _ = hs.evaluate()
    for i in range(hs.n):
        for k in FROZEN:
            assert dydt[hs.drive_index(i, k)] == 0.0


def test_mass_conservation_with_the_direct_drive_valve():
    """Net inflow = (V/beta) dp/dt + dV/dt at every cylinder chamber and at the supply line, which feeds the ten
    valves' edges and nothing else (no pilot)."""
    rng = np.random.default_rng(5)
    p = HydraulicParams()
    hs = HydraulicSystem(p, valve_type=DDV)
    beta = p.fluid.bulk_modulus
    for trial in range(5):
        y = hs.rest_state()
        y[M.PS] = rng.uniform(50, 200) * BAR
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            y[b + M.PA], y[b + M.PB] = rng.uniform(5, 150, 2) * BAR
            y[b + M.XS] = rng.uniform(-2.5e-4, 2.5e-4)
            y[b + M.VS] = rng.uniform(-0.05, 0.05)
            y[b + M.Z] = rng.uniform(0.1, 0.9) * c.stroke
            y[b + M.V] = rng.uniform(-0.2, 0.2)
        dydt, O, OG = hs.evaluate(0.0, y)
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            va = c.dead_volume_a + c.area_a * y[b + M.Z]
            vb = c.dead_volume_b + c.area_b * (c.stroke - y[b + M.Z])
            q_leak = c.leakage * (y[b + M.PA] - y[b + M.PB])
            assert O[i, M.O_QA] - q_leak == pytest.approx(va / beta * dydt[b + M.PA] + c.area_a * y[b + M.V],
                                                           rel=1e-10, abs=1e-16)
            assert O[i, M.O_QB] + q_leak == pytest.approx(vb / beta * dydt[b + M.PB] - c.area_b * y[b + M.V],
                                                           rel=1e-10, abs=1e-16)
        lhs = OG[M.OG_QPUMP] - O[:, M.O_QSUP].sum() - OG[M.OG_QREG] - OG[M.OG_QRELIEF]
        assert lhs == pytest.approx(p.supply.volume / p.supply.bulk_modulus * dydt[M.PS], rel=1e-10, abs=1e-16)


def _held(valve_type):
    hs = HydraulicSystem(valve_type=valve_type)
    hs.set_prescribed_masses([40.0] * 10)
    strokes = np.array([c.stroke for c in hs.cylinders])
    hold_reference(hs, solve_equilibrium(hs, 0.2 * strokes, TABLE3_LOADS))
    return hs, strokes


def test_direct_drive_ledger_closes_and_the_start_up_check_passes():
    """One second of the paper's stand-up motion against Table 3's loads with ROS34PW2 at 250 us: the books close
    to round-off with no pilot term, the rods track, and the start-up check (its block Jacobian without the frozen
    states) accepts the production sub-step."""
    hs, strokes = _held(DDV)
    info = check_substep(hs, 250e-6, integrator="rosw")
    assert info["stable_at_margin"] and info["rosw_spectral_radius"] <= 1.0
    amp = 0.2 * strokes
    z0 = hs.U[:, M.U_C0].copy()
    hs.set_reference(z0 + amp, amp=amp, omega=2 * math.pi / 2.0, phase=-math.pi / 2, t0=0.0)
    hs.reset_ledger()
    for _ in range(1000):
        hs.step_rosw(1e-3, 250e-6)
    books = hs.ledger()
    assert books["pump_energy"] > 0 and books["pilot_loss"] == 0.0
    assert abs(books["relative_residual"]) < 1e-10
    assert not hs.clamps.any()
    z = hs.y[[hs.drive_index(i, M.Z) for i in range(10)]]
    np.testing.assert_allclose(z, hs.reference_at(hs.t), atol=3e-3)  # m


def test_block_jacobian_of_the_direct_drive_valve():
    """The block Jacobian equals those entries of the full central-difference Jacobian (as for the nozzle-flapper
    valve, tests/test_hydraulics.py), and the frozen states' rows and columns are zero in both."""
    hs, _ = _held(DDV)
    hs.set_reference(hs.U[:, M.U_C0], c1=0.05)
    for _ in range(20):
        hs.step_rosw(1e-3, 250e-6)
    hs.refresh_jacobian(250e-6)
    J, Jb = hs.jacobian(), hs.block_jacobian_matrix()
    frozen = ~hs.active_state_mask()
    assert not J[frozen].any() and not Jb[frozen].any() and not Jb[:, frozen].any()
    inside = np.zeros(J.shape, dtype=bool)
    inside[:M.NPUMP, :M.NPUMP] = True
    for i in range(hs.n):
        b = hs.drive_index(i, 0)
        inside[b:b + M.NDRV, b:b + M.NDRV] = True
        inside[b:b + M.NDRV, M.PS] = True
    big = inside & (np.abs(J) > 1e-9 * np.abs(J).max())
    rel = np.abs(Jb - J)[big] / np.abs(J)[big]
    assert rel.max() < 5e-3 and np.median(rel) < 1e-6


# ------------------------------------------------------------------------------------------------ make-up valves
def test_makeup_valve_flow_against_its_catalogue_figures():
    """The make-up check valve's curve (components.makeup_flow, docs/sources.md#make-up-check-valves): no flow up
    to the cracking drop of the 3 psi spring (0.2 bar); the crack as the catalogues define it (HydraForce: the
    drop at which 16.4 cc/min pass) within 1 % above it; the poppet's area linear up to full lift (0.5 bar,
    20 l/min), an orifice (Q ~ sqrt(dp)) beyond; at the 0.95 bar a chamber can draw below the return line before
    the oil cavitates, 27.6 l/min, more than twice the largest make-up demand (a 32 mm hip extending at 0.2 m/s:
    9.7 l/min)."""
    p = HydraulicParams()
    mk = p.makeup_valve
    G = HydraulicSystem(p).G
    flow = HC.makeup_flow.py_func
    assert mk.fitted and mk.cracking_pressure == pytest.approx(3 * 6894.76, rel=0.05)  # 3 psi
    assert flow(0.0, G) == 0.0 and flow(mk.cracking_pressure, G) == 0.0 and flow(-1e5, G) == 0.0
    crack_flow = 16.4e-6 / 60.0  # m^3/s: 1 cu. in./min
    lo, hi = mk.cracking_pressure, mk.full_lift_pressure_drop
    for _ in range(60):  # the drop at which the crack flow passes
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if flow(mid, G) > crack_flow else (mid, hi)
    assert mk.cracking_pressure < hi < 1.01 * mk.cracking_pressure
    assert flow(0.5 * BAR, G) == pytest.approx(20.0 * LPM, rel=1e-12)
    mid = 0.35 * BAR  # half lift: half the area at sqrt(0.35 / 0.5) of the full-lift velocity
    assert flow(mid, G) == pytest.approx(0.5 * 20.0 * LPM * math.sqrt(0.35 / 0.5), rel=1e-12)
    assert flow(0.95 * BAR, G) == pytest.approx(20.0 * LPM * math.sqrt(0.95 / 0.5), rel=1e-12)
    hip = p.cylinders["hip"]
    assert flow(0.95 * BAR, G) > 2 * hip.area_a * 0.2


def _overrun_knee(fitted, p_set=40 * BAR, load=-1200.0, velocity=0.08):
    """One knee drive extending at ``velocity`` (m/s) under a pulling load (N, negative: the load drives the rod)
    at a supply too low to keep its cap chamber up without make-up valves: the balance of the four equal edges
    gives p_a = (F / A_a + r^3 p_s) / (1 + r^3) = -4.3 bar (docs/pressure-control.md), below the -0.95 bar floor.
    0.3 s of motion."""
    p = HydraulicParams()
    p = p.replace(makeup_valve=p.makeup_valve.__class__(fitted=fitted))
    hs = HydraulicSystem(p, drive_types=("knee",), drive_names=("knee",))
    hs.set_pressure_setpoint(p_set)
    hs.y[:] = hs.rest_state()
    hs.set_prescribed_masses([40.0])
    z0 = 0.3 * hs.cylinders[0].stroke
    hold_reference(hs, solve_equilibrium(hs, [z0], [load]))
    hs.set_reference(hs.U[0, M.U_C0], c1=velocity, t0=0.0)
    hs.reset_ledger()
    for _ in range(300):
        hs.step_rosw(1e-3, 250e-6)
    return hs


def test_makeup_valves_feed_an_overrun_chamber_and_the_books_close():
    """The overrunning knee: without make-up valves the cap chamber cavitates (clamped at the floor, the books
    open); with them it is fed from the return line, held within the valve's lift range (0.2-0.5 bar below the
    return line) and never clamped; mass at the chamber: valve + make-up flow - leakage = V / beta dp/dt + A_a v;
    the ledger closes to round-off with the make-up item, which is the make-up volume times the chamber's
    depression below the return line."""
    bare = _overrun_knee(False)
    assert bare.clamps.any()
    hs = _overrun_knee(True)
    assert not hs.clamps.any()
    b = hs.drive_index(0, 0)
    c = hs.cylinders[0]
    pa = hs.y[b + M.PA]
    mk = hs.params.makeup_valve
    assert -mk.full_lift_pressure_drop < pa < -mk.cracking_pressure  # fed, within the valve's lift range
    assert hs.y[b + M.V] == pytest.approx(0.08, rel=0.05)  # the position loop still closing its 67 ms lag
    dydt, O, _ = hs.evaluate()
    q_mu = O[0, M.O_QMUA]
    assert 0 < q_mu <= HC.makeup_flow.py_func(-pa, hs.G)  # the deficit, within what the valve can pass there
    assert dydt[b + M.PA] == 0.0  # held where it landed in the lift range (the quasi-static poppet)
    va = c.dead_volume_a + c.area_a * hs.y[b + M.Z]
    q_leak = c.leakage * (pa - hs.y[b + M.PB])
    beta = hs.params.fluid.bulk_modulus
    assert O[0, M.O_QA] + q_mu - q_leak == pytest.approx(va / beta * dydt[b + M.PA] + c.area_a * hs.y[b + M.V],
                                                         rel=1e-10)
    books = hs.ledger()
    assert abs(books["relative_residual"]) < 1e-10
    assert books["makeup_loss"] > 0
    volume = hs.ledger_d[0, M.O_QMUA]  # m^3 over the run
    assert books["makeup_loss"] == pytest.approx(volume * -pa, rel=0.05)  # p nearly constant while fed


def test_mass_conservation_with_open_makeup_valves():
    """Random states with chambers down to the cavitation floor: at every chamber the valve's edge flow plus the
    make-up flow minus the leakage equals (V / beta) dp/dt + dV/dt, the make-up flow at most the valve's catalogue
    flow at the chamber's depression (0 above the cracking drop), and the supply balance is untouched (the
    make-up oil comes from the return line)."""
    rng = np.random.default_rng(11)
    p = HydraulicParams()
    hs = HydraulicSystem(p)
    beta = p.fluid.bulk_modulus
    opened = 0
    for trial in range(5):
        y = hs.rest_state()
        y[M.PS] = rng.uniform(50, 200) * BAR
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            y[b + M.PA], y[b + M.PB] = rng.uniform(-0.9, 2.0, 2) * BAR
            y[b + M.XS] = rng.uniform(-2.5e-4, 2.5e-4)
            y[b + M.Z] = rng.uniform(0.1, 0.9) * c.stroke
            y[b + M.V] = rng.uniform(-0.2, 0.2)
        dydt, O, OG = hs.evaluate(0.0, y)
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            va = c.dead_volume_a + c.area_a * y[b + M.Z]
            vb = c.dead_volume_b + c.area_b * (c.stroke - y[b + M.Z])
            q_leak = c.leakage * (y[b + M.PA] - y[b + M.PB])
            for q_mu, p_ch in ((O[i, M.O_QMUA], y[b + M.PA]), (O[i, M.O_QMUB], y[b + M.PB])):
                assert 0.0 <= q_mu <= HC.makeup_flow.py_func(-p_ch, hs.G)
                opened += q_mu > 0
            assert O[i, M.O_QA] + O[i, M.O_QMUA] - q_leak == pytest.approx(
                va / beta * dydt[b + M.PA] + c.area_a * y[b + M.V], rel=1e-10, abs=1e-16)
            assert O[i, M.O_QB] + O[i, M.O_QMUB] + q_leak == pytest.approx(
                vb / beta * dydt[b + M.PB] - c.area_b * y[b + M.V], rel=1e-10, abs=1e-16)
        lhs = OG[M.OG_QPUMP] - O[:, M.O_QSUP].sum() - OG[M.OG_QREG] - OG[M.OG_QRELIEF]
        assert lhs == pytest.approx(p.supply.volume / p.supply.bulk_modulus * dydt[M.PS], rel=1e-10, abs=1e-16)
    assert opened >= 10  # the states did exercise open valves


@pytest.mark.parametrize("valve_type", ["nozzle_flapper", DDV])
def test_amplifier_feeds_forward_the_reference_acceleration(valve_type):
    """Servo amplifier with the acceleration feed-forward (components.servo_amplifier): the demand current is
    i_bias + k_on (K_p (z_ref - z) + K_vff (v_ref + T_a a_ref)), a_ref = -a w^2 sin(w t + ph) of the paper's sine
    reference; T_a is the direct-drive valve's parameter (its own lag) and 0 for the paper's valve, whose
    amplifier (Fig. 10) has none."""
    hs = HydraulicSystem(valve_type=valve_type)
    t_a = HydraulicParams().direct_drive.acceleration_feedforward if valve_type == DDV else 0.0
    assert np.all(hs.D[:, M.D_TAFF] == t_a)
    c0, amp, w, ph, t = 0.05, 4e-3, 2 * math.pi * 2.0, 0.3, 0.137
    hs.set_reference(c0, amp=amp, omega=w, phase=ph, t0=0.0)
    y = hs.rest_state()
    _, O, _ = hs.evaluate(t, y)
    z = y[[hs.drive_index(i, M.Z) for i in range(hs.n)]]
    s, c = math.sin(w * t + ph), math.cos(w * t + ph)
    D, U = hs.D, hs.U
    i_d = U[:, M.U_IBIAS] + U[:, M.U_KPON] * (D[:, M.D_KP] * (c0 + amp * s - z)
                                             + D[:, M.D_KVFF] * (amp * w * c - t_a * amp * w * w * s))
    np.testing.assert_allclose(O[:, M.O_ID], np.clip(i_d, -D[:, M.D_ISAT], D[:, M.D_ISAT]), rtol=1e-12, atol=1e-15)


def test_body_step_takes_the_planned_acceleration_over_the_lead():
    """coupling_kernels.sync_rods: a drive with lead m body steps gets (rate(k + m) - rate(k)) / (m dt) of its
    reference table in U_C2 (for a parabola L = L0 + c t^2 exactly 2 c), a drive without lead 0, and nothing while
    settling."""
    from exo_mj import coupling_kernels as K

    n, nv, nt, dt, curv = 3, 2, 50, 5e-4, 0.8  # curv: m/s^2 / 2
    tk = np.arange(nt) * dt
    ref = np.ascontiguousarray(np.stack([0.3 + curv * tk**2] * n, axis=1))
    lead = np.array([11, 0, 3], dtype=np.int64)
    none = np.zeros(0, dtype=np.int64)
    lay = K.make_layout(np.arange(n), np.arange(n), np.arange(n), (np.zeros(n, np.int64), np.zeros(n, np.int64), none),
                        (np.zeros(nv, np.int64), np.zeros(nv, np.int64), none), np.arange(3), np.arange(3),
                        (M.U_ABIAS, M.U_C0, M.U_C1, M.S_T0, M.O_FNET, M.U_C2), lead)
    U = np.zeros((n, M.NU))
    for k, settle in ((20, False), (45, False), (20, True)):
        K.sync_rods(dt, k, settle, False, 0.0, False, lay, np.zeros(0), np.full(n, 0.35), np.zeros(n), np.zeros(nv),
                    np.zeros(nv), np.full(n, 0.1), ref, np.zeros((n, nv)), np.zeros((n, nv)), np.zeros((n, n)),
                    np.zeros(n), np.zeros(2 * n), U, np.zeros((n, n)), np.zeros(M.NS))
        if settle:
            assert not U[:, M.U_C2].any()
            continue
        assert U[1, M.U_C2] == 0.0
        assert U[0, M.U_C2] == pytest.approx(2 * curv, rel=1e-9) and U[2, M.U_C2] == pytest.approx(2 * curv, rel=1e-9)
