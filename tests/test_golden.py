"""Golden traces (as Hopsan's validation files): short runs of paper_standup, paper_walk and the stand-up against
stored traces (tests/golden/*.npz, written by ``make golden``), each channel within RELATIVE_TOLERANCE of its
range (a case's own "tolerance" where it names one: traces.py says why). A change of the model's results fails
here; regenerate the traces only when the change is intended."""

import sys
from pathlib import Path

import numpy as np
import pytest

from exo_mj import runner
from exo_mj import scenario as scn

GOLDEN = Path(__file__).parent / "golden"
sys.path.insert(0, str(GOLDEN))
from traces import CASES, DURATION_S, RELATIVE_TOLERANCE, select  # noqa: E402


@pytest.mark.parametrize("case", sorted(CASES))
def test_run_matches_its_golden_trace(case):
    spec = CASES[case]
    with np.load(GOLDEN / f"{case}.npz") as z:
        golden = {k: z[k] for k in z.files}
    assert len(golden) == len(spec["channels"]) + 1  # time + every channel of the case
    sc = scn.load(scn.resolve_path(spec["scenario"]), [f"duration={DURATION_S}"])
    result = runner.simulate(sc)
    assert result.error is None, result.error
    now = select(result.recorder.channels(), spec["channels"])
    np.testing.assert_array_equal(now["time"], golden["time"])
    tolerance = spec.get("tolerance", RELATIVE_TOLERANCE)
    compared = 0
    for name in spec["channels"]:
        ref = golden[name]
        scale = max(float(np.ptp(ref)), 1e-12 * max(float(np.abs(ref).max()), 1.0))
        err = float(np.abs(now[name] - ref).max()) / scale
        assert err <= tolerance, f"{case}: {name} differs by {err:.3g} of its range"
        compared += 1
    assert compared == len(spec["channels"]) >= 6
