"""Rendering and plotting from a saved run, on a tiny synthetic scene and run bundle."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (via exo_mj.render)

import json  # noqa: E402
from pathlib import Path  # noqa: E402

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


def test_render_antialias_methods(body_run, rendered, tmp_path):
    """video.antialias: without anti-aliasing the frames differ from the multisampled ones only along edges (a few %
    of the pixels); FXAA (the default, ``rendered``) brings those pixels closer to the multisampled ones."""
    _, fxaa, _ = rendered
    msaa = np.stack(imageio.mimread(render_run(body_run, tmp_path / "ms.mp4", width=W, height=H, fps=FPS,
                                               antialias="msaa")))
    raw = np.stack(imageio.mimread(render_run(body_run, tmp_path / "raw.mp4", width=W, height=H, fps=FPS,
                                              antialias="none")))
    view = slice(0, H * 3 // 4)
    changed = np.abs(msaa[:, view].astype(int) - raw[:, view]).max(axis=-1) > 24
    assert 0.0 < changed.mean() < 0.2
    # on those edge pixels FXAA is nearer the multisampled colours (elsewhere it also softens texture edges, which
    # multisampling leaves alone)
    err_raw = np.abs(raw[:, view].astype(float) - msaa[:, view])[changed].mean()
    err_fxaa = np.abs(fxaa[:, view].astype(float) - msaa[:, view])[changed].mean()
    assert err_fxaa < err_raw
    with pytest.raises(InputError, match="--samples"):
        render_run(body_run, tmp_path / "x.mp4", width=W, height=H, samples=-1)
    with pytest.raises(InputError, match="--antialias: 'smaa': must be one of fxaa, msaa, none"):
        render_run(body_run, tmp_path / "x.mp4", width=W, height=H, antialias="smaa")


def _edge_image(h, w, slope, y0, lo=40, hi=220, ss=16):
    """A dark/bright half-plane split by the line y = y0 + slope x (px; pixel centres at k + 1/2): (the exact image,
    each pixel the mean over its area (16 x 16 samples), float (h, w, 3); the aliased one, each pixel its centre's
    colour, uint8)."""
    o = (np.arange(ss) + 0.5) / ss
    ys = np.arange(h)[:, None, None, None] + o[None, None, :, None]
    xs = np.arange(w)[None, :, None, None] + o[None, None, None, :]
    cover = (ys > y0 + slope * xs).mean(axis=(2, 3))
    centre = (np.arange(h)[:, None] + 0.5 > y0 + slope * (np.arange(w)[None, :] + 0.5)).astype(float)
    return [np.repeat((lo + (hi - lo) * c)[..., None], 3, axis=2) for c in (cover, centre)]


@pytest.mark.parametrize("slope, y0", [(0.1, 20.0), (0.25, 20.0), (-0.3, 40.0), (2.0, -40.0)])
def test_fxaa_brings_a_jagged_edge_closer_to_its_area_coverage(slope, y0):
    """FXAA of an edge drawn with one sample per pixel: nearer the exact image (each pixel the share of its area on
    either side) than the jagged input, by at least half, for shallow and steep edges (a 45 degree staircase gains
    nothing: FXAA's known blind spot); a flat image passes unchanged; the same input gives the same bytes."""
    from exo_mj.antialias import fxaa

    exact, jagged = _edge_image(64, 64, slope, y0)
    jagged = np.round(jagged).astype(np.uint8)
    out = fxaa(jagged)
    assert np.abs(out - exact).mean() < 0.5 * np.abs(jagged - exact).mean()
    assert np.array_equal(fxaa(jagged), out)
    flat = np.full((20, 30, 3), 77, np.uint8)
    assert np.array_equal(fxaa(flat), flat)


def _bundle_copy(body_run, dest):
    import shutil

    return Path(shutil.copytree(body_run, dest, ignore=shutil.ignore_patterns("*.mp4", "plots")))


def test_plots_drawn_beside_the_video_give_the_same_files(body_run, rendered, tmp_path):
    """write_products draws the plots in a second process while this one renders the video: the same files, bit for
    bit, as drawn one after the other (the ``rendered`` fixture's video; make_plots here)."""
    from exo_mj.products import write_products

    run = _bundle_copy(body_run, tmp_path / "run")
    write_products(run, plots=True, video=dict(out_path=run / "video.mp4", width=W, height=H, fps=FPS),
                   concurrent=True)
    assert (run / "video.mp4").read_bytes() == rendered[0].read_bytes()
    one_by_one = make_plots(body_run, tmp_path / "one_by_one")
    assert sorted(os.listdir(run / "plots")) == sorted(p.name for p in one_by_one)  # no temporary files either
    for p in one_by_one:
        assert (run / "plots" / p.name).read_bytes() == p.read_bytes()


def test_a_failing_product_leaves_the_other_complete(body_run, tmp_path):
    """The plots fail (their directory's name is taken by a file): the video is still written, then the plots'
    error raised; the video fails (no such camera): the plots are all written, then the video's error raised."""
    from exo_mj.products import write_products

    run = _bundle_copy(body_run, tmp_path / "a")
    (run / "plots").write_text("not a directory")
    with pytest.raises(InputError, match="plots"):
        write_products(run, plots=True, video=dict(out_path=run / "video.mp4", width=W, height=H, fps=FPS),
                       concurrent=True)
    assert len(imageio.mimread(run / "video.mp4")) == FPS
    run = _bundle_copy(body_run, tmp_path / "b")
    with pytest.raises(InputError, match="no camera named nope"):
        write_products(run, plots=True, video=dict(out_path=run / "video.mp4", camera="nope", width=W, height=H),
                       concurrent=True)
    assert len(list((run / "plots").glob("*.png"))) == 9 and not (run / "video.mp4").exists()
    assert not [f for f in run.rglob(".*")]  # no temporary file left by either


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
