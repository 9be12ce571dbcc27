"""The compiled stepping loop (exo_mj.fast_loop, issue 13) against the Python step of CoupledSimulation: the
MuJoCo internals it assumes, agreement on the stand-up, determinism, the pressure law and the reference feedback
inside the loop, and the fallback with its reason."""

import numpy as np
import pytest

from exo_mj import mjc
from exo_mj import scenario as scn
from exo_mj.modes import body_runs, hydraulic_params
from exo_mj.modes.body_runs import build_body_simulation, prepare_body_simulation, simulate_body

AGREEMENT = 1e-3  # of each channel's range (issue 13)


def _scenario(*overrides):
    return scn.load("scenarios/standup.toml", list(overrides))


def _worst(a, b):
    """Largest difference of any channel (qpos excluded) as a fraction of its range in a, and the channel."""
    worst, name = 0.0, None
    for k, x in a.items():
        if k == "qpos":
            continue
        scale = max(float(np.ptp(x)), 1e-12 * max(float(np.abs(x).max()), 1.0))
        e = float(np.abs(x - b[k]).max()) / scale
        if e >= worst:
            worst, name = e, k
    return worst, name


def test_mujoco_internals_the_c_call_path_assumes():
    """Library, symbols, version range and the mjData layout (checked against the bindings); then, at a state
    with 48+ contact rows, the constraint arrays the compiled loop reads from the arena are the bindings' arrays."""
    import mujoco

    from exo_mj.mjc import constraint_rows

    why = mjc.load()
    assert why == "", f"the C-call path of exo_mj.fast_loop cannot run with this MuJoCo: {why}"
    model, ref, sim, info = prepare_body_simulation(_scenario("duration=0.1", "sim.settle_time=0.05"))
    d = sim.data
    mujoco.mj_forward(model, d)
    assert d.nefc >= 48, d.nefc
    why = mjc.unavailable(d)
    assert why == "", f"the C-call path of exo_mj.fast_loop cannot run with this MuJoCo: {why}"
    lay = mjc.DataLayout(d)
    assert lay.check_arrays(d), "mjData's constraint-array pointers are not where mujoco.introspect puts them"
    ok, nefc, efc_J, row_D, row_state, row_efc, efc_type, efc_id, efc_aref, ne, nf = constraint_rows(
        (lay.ints, lay.words, lay.arena_f, lay.arena_i, lay.offs), model.nv)
    assert ok and nefc == d.nefc and (ne, nf) == (d.ne, d.nf)
    np.testing.assert_array_equal(efc_J, d.efc_J.ravel())
    np.testing.assert_array_equal(efc_type, d.efc_type)
    np.testing.assert_array_equal(efc_id, d.efc_id)
    np.testing.assert_array_equal(efc_aref, d.efc_aref)
    if d.nisland:
        np.testing.assert_array_equal(row_D, d.iefc_D)
        np.testing.assert_array_equal(row_state, d.iefc_state)
        np.testing.assert_array_equal(row_efc, d.map_iefc2efc)
    else:
        np.testing.assert_array_equal(row_D, d.efc_D)
        np.testing.assert_array_equal(row_state, d.efc_state)


def test_fast_and_python_paths_agree_on_the_standup():
    """The whole stand-up (3 s) both ways: every recorded channel within 1e-3 of its range (measured: identical
    bit for bit, the same kernels and MuJoCo calls in the same order), the same books and counters."""
    sc = _scenario()
    fast = simulate_body(sc, stepping="fast")
    slow = simulate_body(sc, stepping="python")
    assert fast.error is None and slow.error is None
    assert fast.info["stepping"] == "fast" and slow.info["stepping"] == "python"
    a, b = slow.recorder.channels(), fast.recorder.channels()
    assert a.keys() == b.keys() and len(a["time"]) == 3001
    worst, name = _worst(a, b)
    assert worst <= AGREEMENT, f"{name} differs by {worst:.3g} of its range"
    np.testing.assert_allclose(fast.hydraulics.ledger_d, slow.hydraulics.ledger_d, rtol=AGREEMENT)
    assert fast.hydraulics.jacobian_refreshes == slow.hydraulics.jacobian_refreshes
    assert fast.info["warnings"] == slow.info["warnings"]


def test_fast_path_is_deterministic():
    sc = _scenario("duration=0.3")
    a = simulate_body(sc).recorder.channels()
    b = simulate_body(sc).recorder.channels()
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_load_sensing_and_reference_feedback_run_in_the_fast_path(monkeypatch):
    """The load-sensing pressure law and the stand-up's balance feedback (the hip strategy, through the
    reference_feedback hook) inside the compiled loop give what they give in the Python step (within 1e-3 of every
    channel's range; measured identical), the law's books and the commanded references agree."""
    sc = _scenario("duration=0.3", "sim.settle_time=0.05", 'hydraulics.pressure_control="load_sensing"')
    assert any(sc.balance.feedback_gains), "the stand-up scenario no longer has a balance feedback"
    out = {}
    for stepping in ("python", "fast"):
        model, ref, sim = build_body_simulation(sc, stepping=stepping)
        assert sim.reference_feedback is not None and sim.pressure_law is not None
        monkeypatch.setattr(body_runs, "build_body_simulation", lambda *a, **k: (model, ref, sim))
        res = simulate_body(sc, stepping=stepping)
        assert res.error is None and res.info["stepping"] == stepping
        out[stepping] = (res.recorder.channels(), res.info["pressure_law"], sim._ref_lengths.copy(), ref.lengths)
    (a, law_a, ref_a, planned), (b, law_b, ref_b, _) = out["python"], out["fast"]
    worst, name = _worst(a, b)
    assert worst <= AGREEMENT, f"{name} differs by {worst:.3g} of its range"
    assert law_a["mean_command_Pa"] == pytest.approx(law_b["mean_command_Pa"], rel=AGREEMENT)
    np.testing.assert_allclose(ref_b, ref_a, rtol=0, atol=1e-9)
    assert np.abs(ref_a - planned).max() > 0  # the feedback did act


def test_unsupported_run_falls_back_with_a_reason():
    sc = _scenario("duration=0.05", "sim.settle_time=0.01")
    model, ref, sim = build_body_simulation(sc)
    assert sim.uses_fast_path() and sim.stepping_reason == ""
    from exo_mj.coupling import CoupledSimulation

    s = sc.sim
    fd = CoupledSimulation(model, hydraulic_params(sc), ref, s.body_timestep, s.hydraulic_substep,
                           mobility_method="fd")
    assert not fd.uses_fast_path() and "finite-difference" in fd.stepping_reason
    fd.stepping = "fast"
    with pytest.raises(ValueError, match="finite-difference"):
        fd.uses_fast_path()
    with pytest.raises(ValueError, match="stepping"):
        CoupledSimulation(model, hydraulic_params(sc), ref, s.body_timestep, s.hydraulic_substep, stepping="gpu")
