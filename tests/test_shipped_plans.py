"""The shipped walk plans (models/solves/, exo_mj.shipped_plans): current for today's code, and re-keyed only when
today's code exports the very same plan."""

import json
import shutil

import numpy as np
import pytest

from exo_mj import balance, shipped_plans


def test_every_shipped_plan_is_under_its_current_key():
    """Without them a fresh clone's walk (and make test) solves each plan again, minutes each."""
    stale = shipped_plans.missing()
    assert not stale, (f"shipped walk plans under stale keys: {stale}; run .venv/bin/python -m exo_mj.shipped_plans "
                       "(and --solve where it says the code changed the plan)")
    names = {balance.shipped_path(shipped_plans.model(), shipped_plans.STRIDE_TIME, **v).name
             for v in shipped_plans.VARIANTS}
    assert {p.name for p in balance.SHIPPED.glob("*.npz")} == names  # no stale file left beside them


@pytest.fixture()
def stale_copy(tmp_path, monkeypatch):
    """The default plan alone, under a stale name, in a private shipped directory."""
    m = shipped_plans.model()
    shipped = balance.shipped_path(m, shipped_plans.STRIDE_TIME)
    monkeypatch.setattr(balance, "SHIPPED", tmp_path)
    stale = tmp_path / "walk_zmp-stale.npz"
    shutil.copyfile(shipped, stale)
    return shipped, stale, balance.shipped_path(m, shipped_plans.STRIDE_TIME)


def test_re_keying_keeps_the_plan_bit_for_bit(stale_copy):
    """Today's code exports the shipped plan again (to round-off: ~1e-12 between CPUs), so the stale file moves to
    the current key with its bits unchanged."""
    shipped, stale, new = stale_copy
    left = shipped_plans.upkeep(say=lambda _: None)
    assert left == list(shipped_plans.VARIANTS[1:])  # the others have no file here, and nothing is solved
    assert new.is_file() and not stale.exists()
    a, b = shipped_plans._read(shipped), shipped_plans._read(new)
    assert a.keys() == b.keys()
    for k in a:
        if k != "info":
            assert np.array_equal(a[k], b[k]), k
    ia, ib = json.loads(str(a["info"])), json.loads(str(b["info"]))
    assert ib["u"] == ia["u"] and all(ib[k] == ia[k] for k in shipped_plans.SOLVE_RECORD)


def test_round_off_is_not_a_change_and_the_shipped_bits_are_kept(stale_copy):
    """A shipped plan whose export differs from today's by round-off (here: every ankle coefficient scaled by
    1 + 1e-13, as another CPU's vector units give; shipped_plans.ROUND_OFF is 1e-10) is re-keyed, and the new file
    holds the shipped coefficients, not today's."""
    _, stale, new = stale_copy
    arrays = shipped_plans._read(stale)
    arrays["ankle_c"] = arrays["ankle_c"] * (1.0 + 1e-13)
    shipped_plans._write(stale, arrays)
    left = shipped_plans.upkeep(say=lambda _: None)
    assert left == list(shipped_plans.VARIANTS[1:]) and new.is_file() and not stale.exists()
    kept = shipped_plans._read(new)
    assert np.array_equal(kept["ankle_c"], arrays["ankle_c"])


def test_a_changed_plan_is_not_re_keyed(stale_copy):
    """A plan that today's code would export differently (here: its unknowns moved by 1e-9 rad) keeps its stale
    name and is reported, not written under the new key."""
    _, stale, new = stale_copy
    arrays = shipped_plans._read(stale)
    info = json.loads(str(arrays["info"]))
    info["u"][0] += 1e-9
    arrays["info"] = np.array(json.dumps(info))
    shipped_plans._write(stale, arrays)
    said = []
    left = shipped_plans.upkeep(say=said.append)
    assert left[0] == {} and not new.exists() and stale.is_file()
    assert "changes the plan of walk_zmp-stale.npz" in said[0]


def test_a_changed_residual_is_not_re_keyed(stale_copy, monkeypatch):
    """An edit of the plan's residual alone (here: its ZMP 1 mm further forward, the kind of edit 24a0e94's formula
    fix was) leaves the export at the solved unknowns the same, but moves the plan's record (its ZMP
    margins) and the optimum: the plan is reported, not re-keyed."""
    _, stale, new = stale_copy
    zmp = balance.multibody_zmp
    monkeypatch.setattr(balance, "multibody_zmp", lambda *a, **k: zmp(*a, **k) + 1e-3)
    said = []
    left = shipped_plans.upkeep(say=said.append)
    assert left[0] == {} and not new.exists() and stale.is_file()
    assert "changes the plan of walk_zmp-stale.npz" in said[0]
