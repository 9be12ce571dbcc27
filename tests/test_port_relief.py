"""Cylinder-port relief valves (issue 12): the catalogue curve, a closed valve changes nothing to the bit, mass at
every chamber and the energy books with open valves, and a knee forced over the setting held inside the valve's
range. Every expected value is recomputable from the parameters (docs/sources.md#cylinder-port-relief-valves).
The walk's heel-strike peaks under the valves: tests/test_walk.py (its module's walk run)."""

import math

import numpy as np
import pytest

from exo_mj.hydraulics import components as HC
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import hold_reference, solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem
from exo_mj.hydraulics.params import HydraulicParams
from exo_mj.units import BAR, LPM


def _with_relief(fitted, **kw):
    p = HydraulicParams()
    return p.replace(port_relief=p.port_relief.__class__(fitted=fitted, **kw))


def test_port_relief_flow_against_its_catalogue_points():
    """The valve's curve (components.port_relief_flow): no flow up to the 260 bar setting; the rated 30 l/min at the
    full-flow pressure, setting + override = 280 bar; the area linear in between (half the area at 270 bar, at
    sqrt(270 / 280) of the full-flow velocity); an orifice beyond (Q ~ sqrt(dp)). The setting lies 10-20 % above
    the 230 bar pump relief (the practice for port reliefs) and the full-flow pressure below the cartridges'
    350 bar rating and the cylinders' 375 bar proof pressure (1.5 x their 250 bar rating)."""
    p = HydraulicParams()
    pr = p.port_relief
    G = HydraulicSystem(p).G
    flow = HC.port_relief_flow.py_func
    assert pr.fitted and pr.setting == 260 * BAR and pr.full_flow_pressure == 280 * BAR
    assert 1.10 <= pr.setting / p.pump.relief_pressure <= 1.20
    assert pr.full_flow_pressure < 350 * BAR < 1.5 * 250 * BAR
    assert flow(0.0, G) == 0.0 and flow(210 * BAR, G) == 0.0 and flow(pr.setting, G) == 0.0
    assert flow(-1e5, G) == 0.0
    assert flow(280 * BAR, G) == pytest.approx(30.0 * LPM, rel=1e-12)
    assert flow(270 * BAR, G) == pytest.approx(0.5 * 30.0 * LPM * math.sqrt(270 / 280), rel=1e-12)
    assert flow(300 * BAR, G) == pytest.approx(30.0 * LPM * math.sqrt(300 / 280), rel=1e-12)
    # the make-up valve's curve is untouched by the port relief's parameters in G
    assert HC.makeup_flow.py_func(0.5 * BAR, G) == pytest.approx(20.0 * LPM, rel=1e-12)


def _knee_impact(params, v0, mass=200.0, steps=100):
    """One knee drive holding its reference at 30 % stroke against a 150 bar load on its cap chamber A, hit at t = 0
    by an impact: its rod, carrying ``mass`` (kg), is given the velocity ``v0`` (m/s, negative: into the cylinder),
    as a heel strike drives the body's mass into a closed-centre drive. 1 ms steps with 250 us sub-steps. Returns
    the system and the peak pressure of A (Pa)."""
    hs = HydraulicSystem(params, drive_types=("knee",), drive_names=("knee",))
    hs.y[:] = hs.rest_state()
    hs.set_prescribed_masses([mass])
    z0 = 0.3 * hs.cylinders[0].stroke
    hold_reference(hs, solve_equilibrium(hs, [z0], [150 * BAR * hs.cylinders[0].area_a]))
    hs.y[hs.drive_index(0, M.V)] = v0
    hs.reset_ledger()
    peak = 0.0
    for _ in range(steps):
        hs.step_rosw(1e-3, 250e-6)
        peak = max(peak, hs.y[hs.drive_index(0, M.PA)])
    return hs, peak


def test_closed_valve_leaves_a_run_bit_identical():
    """A small impact (0.1 m/s into the knee) that lifts its cap chamber above the supply but not to the 260 bar
    setting: the run with port relief valves fitted is the run without them to the last bit (states, every ledger
    column, Jacobian refreshes)."""
    (a, pa), (b, pb) = (_knee_impact(_with_relief(f), -0.1) for f in (True, False))
    assert 215 * BAR < pa < 260 * BAR and pa == pb  # above the supply, never at the setting
    assert np.array_equal(a.y, b.y)
    assert np.array_equal(a.ledger_d, b.ledger_d) and np.array_equal(a.ledger_g, b.ledger_g)
    assert a.jacobian_refreshes == b.jacobian_refreshes
    assert a.ledger()["port_relief_loss"] == 0.0


def test_impact_held_in_the_valve_range_and_the_books_close():
    """A heel-strike-like impact, 200 kg at 0.4 m/s into the knee (its cap chamber's oil spring alone would stop it
    about 300 bar above the 150 bar it holds): without port reliefs the trapped chamber passes 290 bar; with them
    it is held between the setting and the full-flow pressure (the impact flow A_a v = 11.8 l/min is within the
    rated 30 l/min); the books close to round-off with the port-relief item, which is the vented volume times a
    pressure inside the valve's range; mass at the chamber: valve edges - port relief - leakage
    = V / beta dp/dt + A_a v."""
    bare, peak_bare = _knee_impact(_with_relief(False), -0.4)
    assert peak_bare > 290 * BAR
    hs, peak = _knee_impact(_with_relief(True), -0.4)
    pr = hs.params.port_relief
    assert pr.setting < peak <= pr.full_flow_pressure
    books = hs.ledger()
    assert abs(books["relative_residual"]) < 1e-10
    volume = hs.ledger_d[0, M.O_QPRA]  # m^3 vented from A over the run
    assert volume > 0 and hs.ledger_d[0, M.O_QPRB] == 0.0
    assert pr.setting * volume <= books["port_relief_loss"] <= pr.full_flow_pressure * volume * (1 + 1e-12)
    b = hs.drive_index(0, 0)
    c = hs.cylinders[0]
    dydt, O, _ = hs.evaluate()
    va = c.dead_volume_a + c.area_a * hs.y[b + M.Z]
    q_leak = c.leakage * (hs.y[b + M.PA] - hs.y[b + M.PB])
    beta = hs.params.fluid.bulk_modulus
    assert O[0, M.O_QA] - O[0, M.O_QPRA] - q_leak == pytest.approx(
        va / beta * dydt[b + M.PA] + c.area_a * hs.y[b + M.V], rel=1e-10, abs=1e-16)


def test_mass_conservation_with_open_port_reliefs():
    """Random states with chambers from 200 to 300 bar (rods moving either way, up to 0.5 m/s): at every chamber
    the valve's edge flow minus the port-relief flow and the leakage equals (V / beta) dp/dt + dV/dt; the
    port-relief flow is at most the catalogue flow at the chamber's pressure (0 below the setting) and at most the
    chamber's surplus, so an open valve never drives the chamber's pressure down; the supply balance is untouched
    (the vented oil goes to the return line)."""
    rng = np.random.default_rng(12)
    p = HydraulicParams()
    hs = HydraulicSystem(p)
    bare = HydraulicSystem(_with_relief(False))
    beta = p.fluid.bulk_modulus
    opened = 0
    for trial in range(8):
        y = hs.rest_state()
        y[M.PS] = rng.uniform(150, 225) * BAR
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            y[b + M.PA], y[b + M.PB] = rng.uniform(200, 300, 2) * BAR
            y[b + M.XS] = rng.uniform(-2.5e-4, 2.5e-4)
            y[b + M.Z] = rng.uniform(0.1, 0.9) * c.stroke
            y[b + M.V] = rng.uniform(-0.5, 0.5)  # m/s: impacts drive rods faster than the valves' flow
        dydt, O, OG = hs.evaluate(0.0, y)
        dydt0, _, _ = bare.evaluate(0.0, y)
        for i, c in enumerate(hs.cylinders):
            b = hs.drive_index(i, 0)
            va = c.dead_volume_a + c.area_a * y[b + M.Z]
            vb = c.dead_volume_b + c.area_b * (c.stroke - y[b + M.Z])
            q_leak = c.leakage * (y[b + M.PA] - y[b + M.PB])
            for q_pr, k in ((O[i, M.O_QPRA], M.PA), (O[i, M.O_QPRB], M.PB)):
                assert 0.0 <= q_pr <= HC.port_relief_flow.py_func(y[b + k], hs.G)
                if q_pr > 0:
                    opened += 1
                    assert 0.0 <= dydt[b + k] <= dydt0[b + k]  # between held and the rate without the valve
                else:
                    assert dydt[b + k] == dydt0[b + k]
            assert O[i, M.O_QA] - O[i, M.O_QPRA] - q_leak == pytest.approx(
                va / beta * dydt[b + M.PA] + c.area_a * y[b + M.V], rel=1e-10, abs=1e-16)
            assert O[i, M.O_QB] - O[i, M.O_QPRB] + q_leak == pytest.approx(
                vb / beta * dydt[b + M.PB] - c.area_b * y[b + M.V], rel=1e-10, abs=1e-16)
            assert O[i, M.O_PPR] == pytest.approx(y[b + M.PA] * O[i, M.O_QPRA] + y[b + M.PB] * O[i, M.O_QPRB],
                                                  rel=1e-15, abs=0.0)
        lhs = OG[M.OG_QPUMP] - O[:, M.O_QSUP].sum() - OG[M.OG_QREG] - OG[M.OG_QRELIEF]
        assert lhs == pytest.approx(p.supply.volume / p.supply.bulk_modulus * dydt[M.PS], rel=1e-10, abs=1e-16)
    assert opened >= 10  # the states did exercise open valves


def test_port_relief_setting_checked_against_the_supply():
    """A setting at or below the supply setpoint would vent every loaded chamber: refused as bad input."""
    from exo_mj.errors import InputError
    from exo_mj.hydraulics.params import params_from_dict

    with pytest.raises(InputError, match="port_relief.setting"):
        params_from_dict({"port_relief": {"setting": 200e5}})
    assert params_from_dict({"port_relief": {"setting": 200e5, "fitted": False}}).port_relief.fitted is False


def test_optimize_bounds_the_chambers_by_the_port_reliefs_full_flow():
    """The optimiser's "port_relief" bound (exo_mj/study/optimize.py; studies/joint_optimize.toml): the port
    reliefs' full-flow pressure, setting + override = 280 bar; the 230 bar pump relief where none are fitted."""
    from exo_mj import scenario as scn
    from exo_mj.study import optimize

    sc = scn.load(scn.resolve_path("scenarios/standup.toml"))
    bare = scn.load(scn.resolve_path("scenarios/standup.toml"), ["params.port_relief.fitted=false"])
    assert optimize._relief(sc, optimize.PORT_RELIEF) == 280 * BAR
    assert optimize._relief(bare, optimize.PORT_RELIEF) == optimize._relief(sc, optimize.RELIEF) == 230 * BAR
