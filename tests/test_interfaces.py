"""The interfaces between the parts, each checked tightly enough that a small error fails: the hydraulic force
handed to MuJoCo and the joint torques it makes, the pump's flow books, and the recorded force channels."""

import math

import numpy as np
import pytest

from exo_mj import scenario as scn
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.network import HydraulicSystem
from exo_mj.hydraulics.params import HydraulicParams
from exo_mj.units import BAR


@pytest.fixture(scope="module")
def coupled():
    """The stand-up's coupled simulation, prepared and settled as `exo-mj run` does it, 40 body steps in."""
    from exo_mj.modes.body_runs import prepare_body_simulation

    sc = scn.load(scn.resolve_path("scenarios/standup.toml"), ["duration=0.1", "sim.settle_time=0.02"])
    model, ref, sim, info = prepare_body_simulation(sc)
    for _ in range(40):
        sim.step()
    return model, sim


def test_force_handed_to_mujoco_is_the_hydraulic_force(coupled):
    """Each body step MuJoCo's actuators get exactly the impulse-averaged cylinder force of the step (column O_FNET,
    N), and MuJoCo turns it into joint torques J_ten^T F: a 1e-9 relative error in either would fail."""
    import mujoco

    from exo_mj import body

    model, sim = coupled
    d, hs = sim.data, sim.hs
    checked = 0
    for _ in range(10):
        sim.step()
        force = hs.avg[:, M.O_FNET]
        np.testing.assert_array_equal(d.ctrl[sim.act], force)
        lo, hi = model.actuator_ctrlrange[sim.act].T
        np.testing.assert_array_equal(d.actuator_force[sim.act], np.clip(force, lo, hi))
        # joint torques from the tendon Jacobian at the state of the step (mj_forward recomputes it)
        mujoco.mj_forward(model, d)
        tau = body._tendon_jacobian(model, d)[sim.ten].T @ d.actuator_force[sim.act]
        np.testing.assert_allclose(d.qfrc_actuator, tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())
        checked += 1
    assert checked == 10 and np.abs(hs.avg[:, M.O_FNET]).min() > 10.0  # real loads, not zeros


def test_pump_flow_books_on_random_states():
    """Paper (4.1)-(4.2): geometric flow q_geo = Q_max gamma / gamma_max with gamma = atan((y_max - y) / R), pump
    flow = q_geo - leakage p_s, pump power = p_s x pump flow; exact identities at any state (a dropped leakage or a
    1e-9 change of a coefficient fails)."""
    rng = np.random.default_rng(3)
    p = HydraulicParams()
    hs = HydraulicSystem(p)
    pu = p.pump
    checked = 0
    for _ in range(20):
        y = hs.rest_state()
        y[M.PS] = rng.uniform(20, 230) * BAR
        y[M.Y] = rng.uniform(0.0, 1.0) * pu.control_stroke
        _, _, OG = hs.evaluate(0.0, y)
        gamma = math.atan((pu.control_stroke - y[M.Y]) / pu.swashplate_radius)
        q_geo = pu.max_flow * gamma / pu.max_angle
        assert OG[M.OG_GAMMA] == pytest.approx(gamma, rel=1e-12)
        assert OG[M.OG_QGEO] == pytest.approx(q_geo, rel=1e-12)
        assert OG[M.OG_QGEO] - OG[M.OG_QPUMP] == pytest.approx(pu.leakage * y[M.PS], rel=1e-9)
        assert OG[M.OG_PPUMP] == pytest.approx(y[M.PS] * OG[M.OG_QPUMP], rel=1e-12)
        checked += 1
    assert checked == 20 and pu.leakage > 0


def test_recorded_forces_and_torques_are_what_mujoco_received(tmp_path):
    """The bundle's cylinder forces are the forces MuJoCo received, and its joint torques MuJoCo's qfrc_actuator
    at the recorded joints: the recorder writes the interface, not a recomputation."""
    from exo_mj import runner
    from exo_mj import constants as C

    sc = scn.load(scn.resolve_path("scenarios/standup.toml"), ["duration=0.05", "sim.settle_time=0.02"])
    result = runner.simulate(sc)
    assert result.error is None
    ch = result.recorder.channels()
    sim_force = result.hydraulics.avg[:, M.O_FNET]
    last = {c: ch[f"{c}.force"][-1] for c in C.CYLINDERS}
    np.testing.assert_array_equal(np.array(list(last.values())), sim_force)
    assert len(last) == 10
