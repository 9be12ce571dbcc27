"""Body-driven walking (issues 4 and 14): strides, progress, stance vs swing loads, tracking, balance by the
cylinders alone (no world spring), the floor contacts, energy."""

import numpy as np
import pytest

from exo_mj import constants as C
from exo_mj import motion, runner
from exo_mj import scenario as scn
from exo_mj.runio import load_run


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    sc = scn.load("scenarios/walk.toml")
    out = tmp_path_factory.mktemp("runs") / "walk"
    summary, out, code = runner.run_scenario(sc, out, video=False, progress=False)
    assert code == 0, summary.get("error")
    return sc, summary, load_run(out)


def _gait_phase(sc, t):
    """The left leg's gait phase (0..1) at times t: the gait starts at start_phase and speeds up over start_ramp."""
    m = sc.motion
    return (motion.gait_time(t, m.start_ramp) / m.stride_time + m.start_phase) % 1.0


def test_strides_and_forward_progress(walk_run):
    sc, summary, run = walk_run
    assert motion.gait_time(sc.duration, sc.motion.start_ramp) / sc.motion.stride_time >= 4 - 1e-9
    x = run.channel("pelvis_x")
    assert x[-1] - x[0] >= 2.0  # issue 14


def test_tracking_without_the_world_spring(walk_run):
    """Issue 14: the world spring is off, the cylinders track what they are commanded within 2 mm RMS."""
    sc, summary, run = walk_run
    assert sc.balance.stiffness == (0.0, 0.0, 0.0) and sc.balance.damping == (0.0, 0.0, 0.0)
    assert np.all(run.channel("balance_force_x") == 0.0) and np.all(run.channel("balance_force_z") == 0.0)
    t = run.time
    for cyl in run.cylinders:
        e = (run.channel(f"{cyl}.length") - run.channel(f"{cyl}.reference_length"))[t >= 0.2]
        assert np.sqrt(np.mean(e**2)) <= 2e-3, cyl


def test_only_the_feet_touch_and_the_zmp_stays_in_the_support(walk_run):
    """Issue 14: no body but the feet on the floor, the ZMP inside the support polygon >= 98 % of the time, the
    pelvis above 85 % of its standing height, both feet carry about half the weight on average."""
    _, summary, _ = walk_run
    g = summary["ground"]
    assert g["other_contacts"]["bodies"] == [] and g["other_contacts"]["peak_force_N"] == 0.0
    assert g["zmp"]["inside_share"] >= 0.98
    assert g["pelvis_min_fraction_of_standing_height"] >= 0.85
    for side in C.SIDES:
        assert 0.4 <= g["feet"][side]["mean_fraction_of_weight"] <= 0.6, side
    # with the spring off the feet carry the weight on average (the vertical momentum returns to its start)
    assert g["vertical_support_mean_fraction_of_weight"] == pytest.approx(1.0, abs=0.02)


def test_stance_leg_carries_the_weight(walk_run):
    """Knee and ankle cylinders carry more in stance (the foot's half cycle on the floor) than in swing."""
    sc, _, run = walk_run
    t = run.time
    phase = _gait_phase(sc, t)
    steady = t >= sc.motion.start_ramp
    for side, shift in (("left", 0.0), ("right", 0.5)):
        ph = (phase + shift) % 1.0
        stance = (ph > 0.05) & (ph < 0.5) & steady  # single/double support well inside stance (docs/sources.md#gait-events: stance 0-60 %)
        swing = (ph > 0.65) & (ph < 0.95) & steady
        for joint in ("knee", "ankle"):
            f = np.abs(run.channel(f"{side}_{joint}_cyl.force"))
            assert f[stance].mean() > 1.5 * f[swing].mean(), (side, joint)


def test_energy_ledger_closes_on_walk(walk_run):
    _, summary, _ = walk_run
    # round-off: measured 5e-15 (the make-up check valves feed the chambers the heel strikes pull down)
    assert abs(summary["energy_balance_residual"]) < 1e-10
    assert summary["status"] == "ok"
    assert summary["hydraulic_states"] == 116
    assert set(summary["cylinders"]) == set(C.CYLINDERS)


def test_port_reliefs_bound_the_heel_strike_peaks(walk_run):
    """The heel strikes compress a trapped chamber (without cylinder-port relief valves the default walk's left ankle
    reached 291 bar, past the 230 bar pump relief, which cannot see it): with the port reliefs no chamber exceeds
    their full-flow pressure, setting + override (docs/sources.md#cylinder-port-relief-valves), and what they vent
    is booked (tests/test_port_relief.py checks the valve itself)."""
    sc, summary, _ = walk_run
    from exo_mj.modes import hydraulic_params

    pr = hydraulic_params(sc).port_relief
    assert pr.fitted
    peak = max(c["peak_pressure_Pa"] for c in summary["cylinders"].values())
    assert peak <= pr.full_flow_pressure
    vented = summary["energy_ledger_J"]["port_relief_loss"]
    assert vented >= 0.0
    if peak > pr.setting:  # a chamber rises past the setting only while its valve vents
        assert vented > 0.0


def test_paper_report_shows_the_walks_joint_moments(walk_run, tmp_path):
    """Issue 14: the paper report, built from the body-driven walk alone, holds the joint moment peaks beside
    Winter's (the same numbers balance_report.compare gives from the bundle) and their figure."""
    from exo_mj import balance_report, paper
    from exo_mj.paper.runs import record_for

    _, _, run = walk_run
    comp = paper.build_report(tmp_path, {"walk": record_for("walk", run.path)})
    expected = balance_report.compare(run)
    assert [r["label"] for r in comp["walk_moments"]] == [e[0] for e in expected]
    assert [r["peak_Nm_per_kg"] for r in comp["walk_moments"]] == [e[3] for e in expected]
    md = (tmp_path / "report.md").read_text()
    assert "## The walk's joint moments beside people's" in md
    assert f"| {expected[0][0]} | 3-10 | 0.6-1.0 | {expected[0][3]:.2f} |" in md
    assert (tmp_path / "figures" / "walk_moments.png").stat().st_size > 10_000
