"""Body-driven walking (issue 4): strides, progress, stance vs swing loads, tracking, balance, energy."""

import numpy as np
import pytest

from exo_mj import constants as C
from exo_mj import runner
from exo_mj import scenario as scn
from exo_mj.runio import load_run


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    sc = scn.load("scenarios/walk.toml")
    out = tmp_path_factory.mktemp("runs") / "walk"
    summary, out, code = runner.run_scenario(sc, out, video=False, progress=False)
    assert code == 0, summary.get("error")
    return sc, summary, load_run(out)


def test_strides_and_forward_progress(walk_run):
    sc, summary, run = walk_run
    assert sc.duration / sc.motion.stride_time >= 4 - 1e-9
    x = run.channel("pelvis_x")
    assert x[-1] - x[0] >= 1.0


def test_tracking_and_balance(walk_run):
    _, summary, run = walk_run
    t = run.time
    for cyl in run.cylinders:
        e = (run.channel(f"{cyl}.length") - run.channel(f"{cyl}.reference_length"))[t >= 0.2]
        assert np.sqrt(np.mean(e**2)) <= 3e-3, cyl
    f = np.hypot(run.channel("balance_force_x"), run.channel("balance_force_z"))
    assert np.sqrt(np.mean(f**2)) <= 0.15 * summary["total_weight_N"]


def test_stance_leg_carries_the_weight(walk_run):
    """Knee and ankle cylinders carry more in stance (the foot's half cycle on the floor) than in swing."""
    sc, _, run = walk_run
    t = run.time
    phase = (t / sc.motion.stride_time) % 1.0
    for side, shift in (("left", 0.0), ("right", 0.5)):
        ph = (phase + shift) % 1.0
        stance = (ph > 0.05) & (ph < 0.5)  # single/double support well inside stance (docs/sources.md#gait-events: stance 0-60 %)
        swing = (ph > 0.65) & (ph < 0.95)
        for joint in ("knee", "ankle"):
            f = np.abs(run.channel(f"{side}_{joint}_cyl.force"))
            assert f[stance].mean() > 1.5 * f[swing].mean(), (side, joint)


def test_energy_ledger_closes_on_walk(walk_run):
    _, summary, _ = walk_run
    assert abs(summary["energy_balance_residual"]) < 1e-10  # round-off: measured 6e-15
    assert summary["status"] == "ok"
    assert summary["hydraulic_states"] == 116
    assert set(summary["cylinders"]) == set(C.CYLINDERS)
