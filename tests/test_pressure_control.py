"""Supply-pressure laws (issue 11): the registry and the scenario keys, the load-sensing law's valve model against
the simulated valve, the pressure pilot's lag, rate limit and peak hold, a held posture that settles without
oscillation, and a body run with load sensing and the direct-drive valve. docs/pressure-control.md has the
derivations."""

import math

import numpy as np
import pytest

from exo_mj import runner
from exo_mj import scenario as scn
from exo_mj.errors import InputError
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics import pressure_control as PC
from exo_mj.hydraulics.equilibrium import hold_reference, solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem
from exo_mj.hydraulics.valves import VALVE_TYPES
from exo_mj.units import BAR


def test_scenario_choices_come_from_the_registries():
    spec = scn.SCHEMA["hydraulics"]
    assert scn.choices_of(spec["pressure_control"]) == tuple(PC.PRESSURE_LAWS)
    assert scn.choices_of(spec["valve_type"]) == tuple(VALVE_TYPES)
    assert scn.choices_of(spec["load_signal"]) == PC.LOAD_SIGNALS
    sc = scn.load(scn.resolve_path("scenarios/standup.toml"))
    assert (sc.hydraulics.pressure_control, sc.hydraulics.valve_type) == ("constant", "nozzle_flapper")
    with pytest.raises(InputError, match="hydraulics.pressure_control: 'ls' is not allowed; one of constant"):
        scn.load(scn.resolve_path("scenarios/standup.toml"), ['hydraulics.pressure_control="ls"'])
    with pytest.raises(InputError, match="hydraulics.load_margin: .*out of range"):
        scn.load(scn.resolve_path("scenarios/standup.toml"), ["hydraulics.load_margin=-1.0"])
    with pytest.raises(InputError, match='setpoint schedule needs pressure_control = "schedule"'):
        scn.load(scn.resolve_path("scenarios/standup.toml"), ["hydraulics.setpoint_times=[0.0]",
                                                              "hydraulics.setpoint_values=[100e5]"])


def _moving_knee(load, velocity, p_set):
    """One knee drive (40 kg) moving at ``velocity`` (m/s) against a constant ``load`` (N, + opposes extension)
    at a fixed setting p_set (Pa), after 0.5 s of motion (the position loop's 67 ms transient has died out)."""
    hs = HydraulicSystem(drive_types=("knee",), drive_names=("knee",))
    hs.set_pressure_setpoint(p_set)
    hs.y[:] = hs.rest_state()
    hs.set_prescribed_masses([40.0])
    z0 = 0.5 * hs.cylinders[0].stroke - 0.25 * velocity
    hold_reference(hs, solve_equilibrium(hs, [z0], [load]))
    hs.set_reference(hs.U[0, M.U_C0], c1=velocity, t0=0.0)
    for _ in range(500):
        hs.step_rosw(1e-3, 250e-6)
    return hs


@pytest.mark.parametrize("load, velocity", [(3000.0, 0.08), (3000.0, -0.08), (-1500.0, 0.06)])
def test_the_laws_valve_model_matches_the_simulated_valve(load, velocity):
    """The requirement of one drive is the bridge balance of a critically lapped spool with four equal edges.
    Solved for the opening, it must give the simulated valve's spool opening at the simulated supply: with the
    measured force F = p_a A_a - p_b A_b, velocity and supply, the opening x at which the law's requirement equals
    the supply is the simulated spool position (within 8 %, the flow-force droop and the underlap). For an
    overrunning load (retracting under a pushing load, extending under a pulling one) the law's chamber limit
    predicts the fed chamber's pressure p_fed = (p_s - r^2 F / A_a) / (1 + r^3) resp. (F / A_a + r^3 p_s) / (1 + r^3)
    (within 3 bar)."""
    hs = _moving_knee(load, velocity, 120 * BAR)
    b = hs.drive_index(0, 0)
    c = hs.cylinders[0]
    aa, ab = c.area_a, c.area_b
    ps, pa, pb, xs, v = hs.y[M.PS], hs.y[b + M.PA], hs.y[b + M.PB], hs.y[b + M.XS], hs.y[b + M.V]
    assert v == pytest.approx(velocity, rel=0.01)
    force = pa * aa - pb * ab
    kv = hs.D[0, M.D_KV]
    req = PC._drive_requirement.py_func
    overrunning = force * velocity < 0
    if not overrunning:
        lo, hi = 1e-6, 1e-3  # m: bisection on the opening at which the requirement (margin 0) is the supply
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if req(v, force, aa, ab, kv * mid, 0.005, 0.0, ps, pa, pb, False, True) > ps else (lo, mid)
        assert abs(xs) == pytest.approx(lo, rel=0.08)
    else:
        r = ab / aa
        p_fed = pb if velocity < 0 else pa
        expected = ((ps - r * r * force / aa) if velocity < 0 else (force / aa + r ** 3 * ps)) / (1 + r ** 3)
        assert p_fed == pytest.approx(expected, abs=3 * BAR)


def test_pilot_lag_rate_limit_and_peak_hold():
    """control_step: the requirement is held at its peak and decays with exp(-dt / tau_d); the pilot follows the
    command with the exact first-order update 1 - exp(-dt / tau) per step and never faster than its rate limit."""
    par = np.zeros(PC.NP)
    dt, tau, tau_d, rate = 1e-3, 0.03, 0.3, 3000e5
    par[PC.P_DECAY] = math.exp(-dt / tau_d)
    par[PC.P_LAG] = 1.0 - math.exp(-dt / tau)
    par[PC.P_RATE] = rate * dt
    par[PC.P_PMIN], par[PC.P_PMAX] = 20e5, 210e5
    st = np.zeros(PC.NST)
    S = np.zeros(M.NS)
    st[PC.ST_SET] = st[PC.ST_HOLD] = 100e5
    # a small step up: linear range, exact exponential
    st[PC.ST_REQ] = 110e5
    for k in range(1, 31):
        PC.control_step(par, st, S)
        assert st[PC.ST_HOLD] == 110e5
        assert S[M.S_PSET] == pytest.approx(110e5 - 10e5 * math.exp(-k * dt / tau), rel=1e-12)
    # the requirement falls: the hold decays toward it with tau_d
    st[PC.ST_REQ] = 50e5
    PC.control_step(par, st, S)
    assert st[PC.ST_HOLD] == pytest.approx(50e5 + 60e5 * math.exp(-dt / tau_d), rel=1e-12)
    # a large step up: the rate limit governs (3000 bar/s = 3 bar per ms)
    st[PC.ST_SET] = st[PC.ST_HOLD] = 30e5
    st[PC.ST_REQ] = 300e5  # beyond the highest setting: clamped to 210 bar
    p0 = st[PC.ST_SET]
    for _ in range(5):
        cmd = PC.control_step(par, st, S)
    assert cmd == 210e5
    assert S[M.S_PSET] - p0 == pytest.approx(5 * rate * dt, rel=1e-12)


def _paper_standup(overrides, duration):
    sc = scn.load(scn.resolve_path("scenarios/paper_standup.toml"), [f"duration={duration}", *overrides])
    return runner.simulate(sc)


def test_load_sensing_holds_a_posture_without_oscillation():
    """The paper's stand-up posture held (zero travel) under Table 3's loads with load sensing: after 0.5 s the
    supply stays within 5 bar peak to peak, at the law's requirement for holding, the largest load-bearing
    pressure F / A plus the margin (the shoulder: 4230 N on 25 mm, 86 bar, + the margin), less the regulator's droop
    (at most 4 bar, docs/sources.md#pump-catalogue-data); the books close to round-off."""
    result = _paper_standup(['hydraulics.pressure_control="load_sensing"', "motion.standup_travel=0.0"], 1.5)
    assert result.error is None
    ch = result.recorder.channels()
    t, ps = ch["time"], ch["supply_pressure"]
    late = ps[t >= 0.5]
    assert np.ptp(late) < 5 * BAR
    hs = result.hydraulics
    shoulder = hs.cylinders[hs.drive_types.index("shoulder")]
    expected = 4230.0 / shoulder.area_a + scn.Hydraulics().load_margin
    assert late.mean() == pytest.approx(expected, abs=4 * BAR)
    assert abs(hs.ledger()["relative_residual"]) < 1e-10 and not hs.clamps.any()


def test_body_run_with_load_sensing_and_the_direct_drive_valve():
    """A body run (the stand-up, 0.2 s) with load sensing from the load detector (the cylinders' forces) and the
    direct-drive valve: the law runs in the body step, the pilot has brought the setting down from 210 bar while
    settling, no pilot flow, no clamp, and the books close."""
    sc = scn.load(scn.resolve_path("scenarios/standup.toml"),
                  ["duration=0.2", 'hydraulics.pressure_control="load_sensing"',
                   'hydraulics.valve_type="direct_drive"', 'hydraulics.load_signal="load_detector"'])
    result = runner.simulate(sc)
    assert result.error is None
    hs, info = result.hydraulics, result.info
    assert hs.valve_type == "direct_drive" and hs.n_active_states == 76
    law = info["pressure_law"]
    assert law["law"] == "load_sensing" and law["load_signal"] == "load_detector"
    assert law["mean_command_Pa"] < 150 * BAR
    ch = result.recorder.channels()
    assert ch["pressure_setpoint"].max() < 200 * BAR
    books = hs.ledger()
    assert books["pilot_loss"] == 0.0 and abs(books["relative_residual"]) < 1e-10 and not hs.clamps.any()
    rms = max(np.sqrt(np.mean((ch[f"{c}.length"] - ch[f"{c}.reference_length"]) ** 2)) for c in hs.drive_names)
    assert rms < 2e-3


def test_load_sensing_with_makeup_valves_keeps_the_chambers_out_of_cavitation():
    """The walk's first 0.4 s with load sensing: the make-up valves are fitted (the default), so the law drops the
    fed-chamber limit; the chambers an overrunning load draws down are fed from the return line and none is held
    at the cavitation floor (at HEAD before the valves the law with its chamber limit let the right ankle's cap
    chamber cavitate in the gait's first 50 ms, its load rising faster than the pilot); the books close."""
    sc = scn.load(scn.resolve_path("scenarios/walk.toml"), ["duration=0.4", 'hydraulics.pressure_control="load_sensing"'])
    result = runner.simulate(sc)
    assert result.error is None
    hs = result.hydraulics
    assert hs.params.makeup_valve.fitted
    law = PC.LoadSensing(sc.hydraulics, hs, 5e-4)
    assert law.par[PC.P_CHAMBER] == 0.0  # no fed-chamber term with the valves fitted
    assert not hs.clamps.any()
    assert abs(hs.ledger()["relative_residual"]) < 1e-10


def _run(scenario, overrides):
    sc = scn.load(scn.resolve_path(scenario), overrides)
    result = runner.simulate(sc)
    assert result.error is None
    return result


def _tracking(result, skip=0.2):
    ch = result.recorder.channels()
    late = ch["time"] >= skip
    err = np.array([(ch[f"{c}.length"] - ch[f"{c}.reference_length"])[late] for c in result.hydraulics.drive_names])
    return np.sqrt(np.mean(err ** 2, axis=1)).max(), np.abs(err).max()


@pytest.mark.slow
@pytest.mark.parametrize("valve, limit", [("nozzle_flapper", 0.45), ("direct_drive", 0.35)])
def test_stand_up_pump_energy_with_load_sensing(valve, limit):
    """The default stand-up (docs/pressure-control.md#figures): load sensing needs at most 0.45 of the pump energy
    of the constant 210 bar run with the nozzle-flapper valve and 0.35 with the direct-drive valve (issue 11's
    targets; measured 0.389 and 0.345 at 37ebe13), tracking within 2 mm RMS and 5 mm at worst after the first
    0.2 s, no pilot loss with the direct drive."""
    base = _run("scenarios/standup.toml", [])
    ls = _run("scenarios/standup.toml", ['hydraulics.pressure_control="load_sensing"',
                                          f'hydraulics.valve_type="{valve}"'])
    ratio = ls.hydraulics.ledger()["pump_energy"] / base.hydraulics.ledger()["pump_energy"]
    assert ratio <= limit
    rms, worst = _tracking(ls)
    assert rms <= 2e-3 and worst <= 5e-3
    if valve == "direct_drive":
        assert ls.hydraulics.ledger()["pilot_loss"] == 0.0


@pytest.mark.slow
def test_paper_standup_efficiency_with_load_sensing():
    """The paper's stand-up (Table 3's loads) with load sensing: efficiency (positive work) at least 25 % (measured
    43.7 % at 049ffe7, 46.3 % at 37ebe13), against 13.9 % at 210 bar (docs/pressure-control.md#figures)."""
    r = _run("scenarios/paper_standup.toml", ['hydraulics.pressure_control="load_sensing"'])
    books = r.hydraulics.ledger()
    assert books["useful_work_positive"] / books["pump_energy"] >= 0.25
    assert abs(books["relative_residual"]) < 1e-10
