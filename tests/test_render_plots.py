"""Rendering and plotting from a saved run, on a tiny synthetic scene and run bundle."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (via exo_mj.render)

import json  # noqa: E402

import imageio.v2 as imageio  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from exo_mj.errors import InputError  # noqa: E402
from exo_mj.plots import make_plots  # noqa: E402
from exo_mj import render  # noqa: E402
from exo_mj.render import render_run  # noqa: E402
from exo_mj.runio import load_run, save_timeseries  # noqa: E402

# Planar 2-link leg on a sliding pelvis: qpos = (pelvis z, hip, knee); two spatial
# tendons with motor actuators stand in for the hydraulic cylinders.
SCENE_XML = """
<mujoco model="synthetic">
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <camera name="front" pos="2.5 0 1" xyaxes="0 1 0 -0.3 0 1"/>
    <body name="pelvis" pos="0 0 1.1">
      <joint name="pelvis_z" type="slide" axis="0 0 1"/>
      <camera name="side" mode="track" pos="0 -2.5 0" xyaxes="1 0 0 0 0 1"/>
      <geom type="box" size="0.1 0.1 0.05" rgba="0.3 0.5 0.8 1"/>
      <site name="hip_a" pos="0.08 0 0"/>
      <body name="thigh" pos="0 0 -0.05">
        <joint name="hip" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.45" size="0.04" rgba="0.8 0.6 0.3 1"/>
        <site name="hip_b" pos="0.05 0 -0.2"/>
        <site name="knee_a" pos="0.05 0 -0.25"/>
        <body name="shin" pos="0 0 -0.45">
          <joint name="knee" type="hinge" axis="0 1 0" range="-150 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.45" size="0.035" rgba="0.8 0.6 0.3 1"/>
          <site name="knee_b" pos="0.05 0 -0.15"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="left_hip_tendon" width="0.01"><site site="hip_a"/><site site="hip_b"/></spatial>
    <spatial name="left_knee_tendon" width="0.01"><site site="knee_a"/><site site="knee_b"/></spatial>
  </tendon>
  <actuator>
    <motor name="left_hip_cyl" tendon="left_hip_tendon"/>
    <motor name="left_knee_cyl" tendon="left_knee_tendon"/>
  </actuator>
</mujoco>
"""
CYLINDERS = ["left_hip_cyl", "left_knee_cyl"]
W, H, FPS = 160, 120, 10


def _write_run(run_dir, scene, duration=1.0, with_body=True, with_joints=True):
    """A synthetic run bundle: sinusoidal motion sampled at 200 Hz for `duration` s."""
    run_dir.mkdir(parents=True)
    t = np.arange(0.0, duration + 1e-9, 0.005)
    w = 2 * np.pi * 1.5
    ch = {
        "time": t,
        "supply_pressure": 100e5 + 5e5 * np.sin(w * t),
        "pressure_setpoint": np.full_like(t, 100e5),
        "pump_flow": 2e-4 + 1e-5 * np.sin(w * t),
        "pump_power": 2000 + 200 * np.sin(w * t),
        "useful_power": 500 + 300 * np.sin(w * t),
    }
    units = {"time": "s", "supply_pressure": "Pa", "pressure_setpoint": "Pa", "pump_flow": "m^3/s",
             "pump_power": "W", "useful_power": "W"}
    for i, cyl in enumerate(CYLINDERS):
        phase = np.sin(w * t + i)
        for suffix, value, unit in [
            ("length", 0.30 + 0.02 * phase, "m"),
            ("reference_length", 0.30 + 0.021 * np.sin(w * t + i + 0.1), "m"),
            ("velocity", 0.02 * w * np.cos(w * t + i), "m/s"),
            ("force", 8e3 * phase, "N"),
            ("p_a", 60e5 + 20e5 * phase, "Pa"),
            ("p_b", 40e5 - 20e5 * phase, "Pa"),
            ("spool", 2e-4 * phase, "m"),
            ("current", 0.01 * phase, "A"),
        ]:
            ch[f"{cyl}.{suffix}"] = value
            units[f"{cyl}.{suffix}"] = unit
    if with_joints:
        for j, name in enumerate(["hip", "knee"]):
            ch[f"joint.{name}.angle"] = 0.5 * np.sin(w * t + j)
            ch[f"joint.{name}.torque"] = 50 * np.cos(w * t + j)
    if with_body:
        ch["qpos"] = np.column_stack([0.1 * np.sin(w * t), 0.6 * np.sin(w * t), -0.6 - 0.5 * np.sin(w * t)])
    save_timeseries(run_dir / "timeseries.npz", ch, units)
    summary = {"scenario": "synthetic", "model": str(scene) if with_body else None, "status": "ok",
               "cylinders": {c: {} for c in CYLINDERS}}
    (run_dir / "summary.json").write_text(json.dumps(summary))
    return run_dir


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.xml"
    path.write_text(SCENE_XML)
    return path


@pytest.fixture(scope="module")
def body_run(tmp_path_factory, scene):
    return _write_run(tmp_path_factory.mktemp("runs") / "body", scene)


@pytest.fixture(scope="module")
def rendered(body_run):
    """Frames of the same run with and without the strip chart, shape (n, H, W, 3)."""
    with_strip = render_run(body_run, width=W, height=H, fps=FPS)
    plain = render_run(body_run, body_run / "plain.mp4", width=W, height=H, fps=FPS, strip=False)
    return with_strip, np.stack(imageio.mimread(with_strip)), np.stack(imageio.mimread(plain))


def test_load_run_roundtrip(body_run):
    run = load_run(body_run)
    assert run.cylinders == CYLINDERS
    assert run.qpos.shape == (len(run.time), 3)
    assert run.units["left_knee_cyl.force"] == "N"
    assert "qpos" not in run.channels and "units" not in run.channels
    assert run.joints() == ["hip", "knee"]
    assert not list(body_run.glob("*.tmp"))


def test_load_run_missing_dir(tmp_path):
    with pytest.raises(InputError, match="no such run directory"):
        load_run(tmp_path / "nope")


def test_load_run_missing_timeseries(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(InputError, match="timeseries.npz"):
        load_run(tmp_path)


def test_plots_written(body_run, tmp_path):
    paths = make_plots(body_run, tmp_path / "plots")
    names = {p.name for p in paths}
    assert names == {"displacement.png", "power.png", "supply_pressure.png", "chamber_pressures.png", "spool.png",
                     "forces.png", "currents.png", "joint_angles.png", "joint_torques.png"}
    for p in paths:
        assert p.stat().st_size > 5000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(tmp_path / "plots")) == sorted(names)  # no temp files left


def test_plots_prescribed_load_run(tmp_path, scene):
    run = _write_run(tmp_path / "load", scene, with_body=False, with_joints=False)
    names = {p.name for p in make_plots(run)}
    assert "displacement.png" in names and "joint_angles.png" not in names
    assert (run / "plots" / "power.png").is_file()


def test_render_frames(rendered):
    path, frames, _ = rendered
    assert path.name == "video.mp4"
    assert frames.shape[1:] == (H, W, 3)
    assert abs(len(frames) - round(FPS * 1.0)) <= 1
    view = frames[:, : H * 3 // 4].astype(float)
    assert np.abs(view[0] - view[len(view) // 2]).mean() > 1.0  # the body moves
    assert not list(path.parent.glob(".video.*"))  # temp file was renamed away


def test_render_strip_differs_from_plain(rendered):
    _, frames, plain = rendered
    strip = slice(H - H // 4, H)
    assert np.abs(frames[:, strip].astype(float) - plain[:, strip]).mean() > 10.0
    # The strip's cursor moves: the chart differs between first and last frame.
    assert np.abs(frames[0, strip].astype(float) - frames[-1, strip]).mean() > 0.5


def test_render_progress(body_run, tmp_path):
    calls = []
    render_run(body_run, tmp_path / "p.mp4", width=32, height=32, fps=5, progress=lambda k, n: calls.append((k, n)))
    assert calls[-1] == (5, 5) and len(calls) == 5


def test_render_resolves_model_against_run_parents(tmp_path, monkeypatch):
    """A repo-relative model path ("models/scene.xml") works from any cwd for runs under the repo."""
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "scene.xml").write_text(SCENE_XML)
    run = _write_run(tmp_path / "runs" / "r", "models/scene.xml")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # so the real repo's models/scene.xml is not found first
    assert render_run(run, width=32, height=32, fps=5).is_file()


def test_render_failure_leaves_nothing(body_run, tmp_path):
    def stop(k, n):
        if k == 3:
            raise KeyboardInterrupt  # e.g. the user pressing Ctrl-C mid-render

    with pytest.raises(KeyboardInterrupt):
        render_run(body_run, tmp_path / "v.mp4", width=32, height=32, fps=5, progress=stop)
    assert not list(tmp_path.iterdir())


def test_frames_rendered_by_worker_processes_give_the_same_video(body_run, tmp_path):
    """Two worker processes (each its own OpenGL context and a share of the frames), encoded here in order, give
    the very file that rendering every frame in this process gives."""
    one = render_run(body_run, tmp_path / "one.mp4", width=W, height=H, fps=FPS, workers=1)
    two = render_run(body_run, tmp_path / "two.mp4", width=W, height=H, fps=FPS, workers=2)
    assert one.read_bytes() == two.read_bytes()
    assert render.worker_count(None, 10) == 1 and render.worker_count(3, 10) == 3  # too few frames to start one


def test_render_without_antialiasing(body_run, tmp_path):
    """video.samples = 0: the same scene without multisampling differs only along edges (a few % of the pixels)."""
    aa = np.stack(imageio.mimread(render_run(body_run, tmp_path / "aa.mp4", width=W, height=H, fps=FPS)))
    raw = np.stack(imageio.mimread(render_run(body_run, tmp_path / "raw.mp4", width=W, height=H, fps=FPS, samples=0)))
    view = slice(0, H * 3 // 4)
    changed = np.abs(aa[:, view].astype(int) - raw[:, view]).max(axis=-1) > 24
    assert 0.0 < changed.mean() < 0.2
    with pytest.raises(InputError, match="--samples"):
        render_run(body_run, tmp_path / "x.mp4", width=W, height=H, samples=-1)


def test_interrupted_render_with_workers_stops_them_and_leaves_nothing(body_run, tmp_path):
    import multiprocessing

    def stop(k, n):
        if k == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render_run(body_run, tmp_path / "v.mp4", width=W, height=H, fps=FPS, progress=stop, workers=2)
    assert not list(tmp_path.iterdir())
    assert not multiprocessing.active_children()


def test_render_prescribed_load_run(tmp_path, scene):
    run = _write_run(tmp_path / "load", scene, with_body=False)
    with pytest.raises(InputError, match="prescribed-load run"):
        render_run(run)
    assert not (run / "video.mp4").exists()


def test_render_unknown_camera(body_run, tmp_path):
    with pytest.raises(InputError, match="no camera named nope; available: front, side") as err:
        render_run(body_run, tmp_path / "x.mp4", camera="nope", width=W, height=H)
    assert err.value.key == "--camera"
    assert not list(tmp_path.iterdir())
