"""Offscreen video of a saved run: the MuJoCo body replayed from qpos plus a live strip chart.

The 3-D view is rendered with mujoco.Renderer (EGL, no display). Below it a
strip chart shows supply pressure (bar) and each cylinder's force (kN) with a
moving time cursor. The chart is drawn once with matplotlib Agg; per frame
only the cursor and the time label are blitted onto the cached background, so
the strip costs a few milliseconds a frame. Cylinder tendons are drawn and
coloured by their force: red pushes the rod out, blue pulls it in, grey is idle. On the floor, a yellow disc marks
the zero-moment point and a green strip the support polygon (exo_mj.balance_analysis, recomputed from the bundle).

Anti-aliasing (``antialias``): "fxaa" (the default) draws one sample per pixel and smooths the edges afterwards
(exo_mj.antialias); "msaa" is MuJoCo's multisampling (``samples`` per pixel); "none" leaves the edges jagged. With
software OpenGL the multisampled image costs ~2.5x a one-sample frame, FXAA about a tenth of one (benchmarks/README.md,
"Video and demo (session 6)"). One process draws frame k + 1 while it finishes frame k: the OpenGL commands of the
next frame are flushed to llvmpipe's rasteriser threads before this thread anti-aliases the last one, draws its strip
chart and hands it to the encoder.
"""

import os

# Must precede the first `import mujoco` anywhere in the process: MuJoCo picks
# its GL backend at import time, and this machine has only software EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import imageio.v2 as imageio  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from exo_mj import antialias as aa  # noqa: E402
from exo_mj import atomic, body  # noqa: E402
from exo_mj import constants as C  # noqa: E402
from exo_mj.errors import InputError  # noqa: E402
from exo_mj.runio import load_run  # noqa: E402
from exo_mj.units import BAR  # noqa: E402

STRIP_FRACTION = 0.25  # share of the frame height taken by the strip chart
# Tendon colours (RGBA) for zero force, full push and full pull.
IDLE_RGBA = np.array([0.55, 0.55, 0.55, 1.0])
PUSH_RGBA = np.array([0.90, 0.10, 0.05, 1.0])
PULL_RGBA = np.array([0.10, 0.30, 0.95, 1.0])
MIN_TENDON_WIDTH = 0.008  # m; MuJoCo's default 3 mm is a pixel or two in a full-body shot
ANTIALIAS = aa.METHODS  # the anti-aliasing methods of :func:`render_run`


def render_run(run_dir, out_path=None, camera="side", width=1280, height=720, fps=30, strip=True, progress=None,
               shadows=False, workers=1, antialias="fxaa", samples=4):
    """Render a saved run to an MP4 video.

    Frame k shows t = time[0] + k / fps, for k in 0 .. round(fps * duration) - 1
    with duration = time[-1] - time[0] (s); qpos is linearly interpolated
    between samples (quaternions renormalised).

    Args:
        run_dir: the run directory (see exo_mj.runio).
        out_path: the video file; default ``RUN_DIR/video.mp4``.
        camera: name of a camera in the model.
        width, height: frame size in pixels; both even (H.264 needs that).
        fps: frames per second of video time, which equals simulated time.
        strip: draw the strip chart in the bottom quarter of the frame.
        progress: optional callable(frames_done, frames_total), called after each frame.
        shadows: draw shadows and the floor reflection. Off by default: with software OpenGL (no GPU) they make a
            frame about 4x slower (measured 3.2 s against 0.7 s per 1280x540 view on this 2-core VM under load,
            benchmarks/README.md), for no information about the motion.
        antialias: "fxaa" (one sample per pixel, edges smoothed afterwards by :func:`exo_mj.antialias.fxaa`),
            "msaa" (MuJoCo's multisampling, ``samples`` per pixel) or "none". With software OpenGL "msaa" costs
            ~2.5x a one-sample frame and "fxaa" ~1.1x, at close to the multisampled edges (benchmarks/README.md,
            "Video and demo (session 6)", with side-by-side crops).
        samples: samples per pixel of "msaa" (``model.vis.quality.offsamples``; MuJoCo's default 4; llvmpipe
            draws 2 as slowly as 4).
        workers: processes that render frames (each its own OpenGL context; this process encodes them in order).
            1 (the default): render here, no process started. With software OpenGL (Mesa's llvmpipe) one process
            already rasterises on every core, and a pool of processes was slower (0.90x with 2 workers on 2 cores,
            benchmarks/README.md); a pool may pay where a frame's work is single-threaded. None: one per core, at
            most one per ``FRAMES_PER_WORKER`` frames.

    Returns:
        Path of the written video. It appears only when complete (temp file + os.replace).

    Raises:
        InputError: the run has no body states (prescribed-load run), no usable
            model, an unknown camera, or a bad frame size / rate.
    """
    run = load_run(run_dir)
    if run.qpos is None:
        raise InputError(run.path, "qpos", "run has no body states (prescribed-load run); nothing to render")
    width, height, fps = _check_video_args(width, height, fps)
    out = Path(out_path) if out_path is not None else run.path / "video.mp4"
    model = _load_model(run)
    if run.qpos.shape[1] != model.nq:
        raise InputError(
            run.path / "timeseries.npz", "qpos", f"has {run.qpos.shape[1]} columns but the model has nq = {model.nq}"
        )
    cam_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    if camera not in cam_names:
        available = ", ".join(n for n in cam_names if n) or "(none)"
        raise InputError(run.path, "--camera", f"no camera named {camera}; available: {available}")
    t0 = run.time[0]
    n_frames = int(round(fps * (run.time[-1] - t0)))
    if n_frames < 1:
        raise InputError(
            run.path / "timeseries.npz", "time", f"run lasts {run.time[-1] - t0:g} s: shorter than one frame at {fps:g} fps"
        )
    frame_times = t0 + np.arange(n_frames) / fps
    if not 0 <= int(samples) <= 16:
        raise InputError("command line", "--samples", f"{samples}: must be in [0, 16]")
    if antialias not in ANTIALIAS:
        raise InputError("command line", "--antialias", f"{antialias!r}: must be one of {', '.join(ANTIALIAS)}")
    look = dict(camera=camera, width=width, height=height, strip=strip, shadows=shadows, antialias=antialias,
                samples=int(samples), zmp=_zmp_track(run))
    n_workers = worker_count(workers, n_frames)

    atomic.make_dir(out.parent)
    with atomic.replacing(out) as tmp:  # same directory, same suffix (ffmpeg picks the container by it)
        writer = imageio.get_writer(
            tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1, pixelformat="yuv420p",
            ffmpeg_log_level="error", output_params=["-preset", X264_PRESET],
        )
        # imageio's Writer.__exit__ closes only on success: on an exception ffmpeg would go on (and write the
        # temporary file) until garbage collection, after replacing() removed it; so close it here always
        try:
            with _FrameSource(run.path, model, run, look, n_workers) as frames:
                for k, frame in enumerate(frames(frame_times)):
                    writer.append_data(frame)
                    if progress is not None:
                        progress(k + 1, n_frames)
        finally:
            writer.close()
    return out


#: libx264's speed preset: "veryfast" encodes a 1280 x 720 frame in about half the CPU of the default "medium"
#: (0.047 against 0.09-0.10 s here, the encoder running beside the renderer on the same cores) for a 3 % larger file
#: at the same quality setting
X264_PRESET = "veryfast"

#: frames a render worker must draw to pay for its start (~2 s of imports and set-up against ~0.2-0.7 s a frame)
FRAMES_PER_WORKER = 30


def worker_count(workers, n_frames):
    """The number of render processes for ``n_frames`` frames (see :func:`render_run`)."""
    if workers is not None:
        if int(workers) < 1:
            raise InputError("command line", "--workers", f"{workers}: must be at least 1")
        return int(workers)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, n_frames // FRAMES_PER_WORKER))


class _FrameSource:
    """Renders frames in this process (one worker) or in a pool of processes, yielding them in order."""

    def __init__(self, run_dir, model, run, look, n_workers):
        self.pool = None
        if n_workers == 1:
            self.painter = _Painter(model, run, **look)
        else:
            import multiprocessing

            # spawn, not fork: a forked child would share this process's OpenGL and MuJoCo state
            ctx = multiprocessing.get_context("spawn")
            self.pool = ctx.Pool(n_workers, initializer=_worker_start, initargs=(str(run_dir), look))

    def __call__(self, times):
        if self.pool is None:
            return self.painter.frames(times)
        return self.pool.imap(_worker_draw, times, chunksize=2)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.pool is not None:
            self.pool.terminate()  # also on Ctrl-C or an error: the workers stop at once
            self.pool.join()
        else:
            self.painter.close()


_WORKER = {}


def _worker_start(run_dir, look):
    """Pool initializer: this worker's painter (its own model, OpenGL context and strip chart)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the parent, which stops the pool
    # the pool is the parallelism: one rasteriser thread per worker (Mesa's llvmpipe starts one per core in every
    # context otherwise, and the workers' threads then compete; read when the context is made, below)
    os.environ.setdefault("LP_NUM_THREADS", "1")
    run = load_run(run_dir)
    _WORKER["painter"] = _Painter(_load_model(run), run, **look)


def _worker_draw(t):
    return _WORKER["painter"].draw(t).copy()


class _Painter:
    """Draws the frame of one time (s): the 3-D view (tendons and cylinders coloured by force, the ZMP on the floor)
    above the strip chart. RGB uint8, shape (height, width, 3)."""

    def __init__(self, model, run, camera, width, height, strip, shadows, antialias, samples, zmp):
        self.model, self.run, self.shadows, self.zmp, self.antialias = model, run, shadows, zmp, antialias
        model.vis.quality.offsamples = samples if antialias == "msaa" else 0
        strip_h = _even(round(height * STRIP_FRACTION)) if strip else 0
        self.view_h = height - strip_h
        # The offscreen framebuffer must be at least as large as the image.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.view_h)
        self.tendons = _cylinder_tendons(model, run)
        for tid, _ in self.tendons:
            model.tendon_width[tid] = max(model.tendon_width[tid], MIN_TENDON_WIDTH)
        self.force_scale = max((np.abs(f).max() for _, f in self.tendons), default=0.0) or 1.0
        # the exoskeleton's cylinders are drawn as barrel + rod (coloured by force) when the model has their sites
        try:
            [model.site(f"{c}_{end}") for c in C.CYLINDERS for end in ("base", "rod")]
            self.cyl_forces = [run.channel(f"{c}.force") for c in C.CYLINDERS]
        except (KeyError, InputError):
            self.cyl_forces = None
        self.opt = mujoco.MjvOption()
        self.opt.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = True
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self.data = mujoco.MjData(model)
        self.chart = _StripChart(run, width, strip_h) if strip else None
        self.frame = np.empty((height, width, 3), np.uint8)
        self.raw = np.empty((self.view_h, width, 3), np.uint8)  # the view as read, top row first
        self.luma = np.empty((self.view_h, width), np.float32)  # FXAA's scratch
        self.view = _View(model, width, self.view_h)
        # the first image of a new OpenGL context can differ from later ones by a level of a colour: draw one to
        # throw away, so that every frame is the same whichever process draws it
        self.draw(run.time[0])

    def draw(self, t):
        """The frame at time t (s); the array is reused by the next call."""
        self._submit(t)
        self.view.read(self.raw)
        return self._compose(t)

    def frames(self, times):
        """The frames at ``times`` in order, each drawn while the one before is finished: the next frame's OpenGL
        commands are flushed to the rasteriser's threads before this thread anti-aliases the last frame and draws
        its strip (the same images as :meth:`draw`; each array is reused by the next frame)."""
        times = list(times)
        if times:
            self._submit(times[0])
        for k, t in enumerate(times):
            self.view.read(self.raw)
            if k + 1 < len(times):
                self._submit(times[k + 1])
            yield self._compose(t)

    def _submit(self, t):
        """Pose the body at time t (s), build the scene and send it to OpenGL (returns before it is drawn)."""
        model, data, run, view = self.model, self.data, self.run, self.view
        data.qpos[:] = _interp_qpos(model, run.time, run.qpos, t)
        for tid, force in self.tendons:
            model.tendon_rgba[tid] = _force_rgba(np.interp(t, run.time, force) / self.force_scale)
        # mj_forward fills tendon paths and tracking-camera poses, not just body poses.
        mujoco.mj_forward(model, data)
        mujoco.mjv_updateScene(model, data, self.opt, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL, view.scene)
        view.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        view.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.shadows
        if self.cyl_forces is not None:
            rgbas = [_force_rgba(np.interp(t, run.time, f) / self.force_scale) for f in self.cyl_forces]
            body.add_cylinder_geoms(model, data, view.scene, barrel_rgbas=rgbas)
        if self.zmp is not None:
            _add_zmp_marker(view.scene, run.time, self.zmp, t)
        view.start()

    def _compose(self, t):
        """The frame at time t (s) from the view's pixels in ``self.raw``: anti-aliased, with the strip below."""
        if self.antialias == "fxaa":
            aa.fxaa(self.raw, out=self.frame[:self.view_h], luma=self.luma)
        else:
            self.frame[:self.view_h] = self.raw
        if self.chart is not None:
            self.frame[self.view_h:] = self.chart.draw(t)
        return self.frame

    def close(self):
        self.view.close()


class _View:
    """MuJoCo's offscreen image of a scene in its own OpenGL context, in two halves: :meth:`start` sends the scene
    and flushes (llvmpipe rasterises it on its own threads), :meth:`read` waits for the pixels."""

    def __init__(self, model, width, height):
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        # glFlush from the GL library of PyOpenGL's platform, already loaded by MuJoCo's EGL / OSMesa back-end (the
        # raw entry point: importing OpenGL.GL's wrappers takes 0.3-1.5 s)
        from OpenGL import platform as gl_platform

        self._flush = gl_platform.PLATFORM.GL.glFlush
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.scene = mujoco.MjvScene(model, maxgeom=10000)  # mujoco.Renderer's default
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.pixels = np.empty((height, width, 3), np.uint8)  # OpenGL's order: bottom row first

    def start(self):
        self.gl.make_current()
        mujoco.mjr_render(self.rect, self.scene, self.context)
        self._flush()  # starts the rasteriser now instead of in read()

    def read(self, out):
        """The image into ``out`` (uint8, (height, width, 3)), top row first."""
        self.gl.make_current()
        mujoco.mjr_readPixels(self.pixels, None, self.rect, self.context)
        out[:] = self.pixels[::-1]

    def close(self):
        if self.context is not None:
            self.gl.make_current()
            self.context.free()
            self.context = None
            self.gl.free()


ZMP_RGBA = np.array([1.0, 0.85, 0.0, 1.0], np.float32)  # the ZMP disc on the floor
HULL_RGBA = np.array([0.1, 0.75, 0.2, 0.6], np.float32)  # the support polygon (hull of the feet's contacts)


def _zmp_track(run):
    """(zmp_x (n,), hull (n, 2)) of a body run (exo_mj.balance_analysis, from the bundle), or None."""
    from exo_mj import balance_analysis
    from exo_mj import scenario as scn

    toml = run.path / "scenario.toml"
    if not toml.is_file() or "balance_force_x" not in run.channels:
        return None
    try:
        model = balance_analysis.run_model(scn.load(toml))
    except (InputError, OSError, ValueError):
        return None
    if model.nq != run.qpos.shape[1]:
        return None
    ch = dict(run.channels, qpos=run.qpos)
    gr = balance_analysis.reactions_from_channels(model, ch)
    return gr.zmp_x, gr.hull


def _add_zmp_marker(scene, times, track, t):
    """A yellow disc at the ZMP and a green strip over the support polygon on the floor, at time t (s)."""
    zmp_x, hull = track
    i = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
    items = []
    if np.all(np.isfinite(hull[i])):
        lo, hi = hull[i]
        items.append((mujoco.mjtGeom.mjGEOM_BOX, [0.5 * (hi - lo) + 0.005, 0.16, 0.001],
                      [0.5 * (lo + hi), 0.0, 0.001], HULL_RGBA))
    if np.isfinite(zmp_x[i]):
        items.append((mujoco.mjtGeom.mjGEOM_CYLINDER, [0.035, 0.035, 0.003], [zmp_x[i], 0.0, 0.003], ZMP_RGBA))
    for kind, size, pos, rgba in items:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.array(size, float), np.array(pos, float),
                            np.eye(3).ravel(), rgba)
        scene.ngeom += 1


def _even(n):
    return int(n) - int(n) % 2


def _check_video_args(width, height, fps):
    try:
        width, height, fps = int(width), int(height), float(fps)
    except (TypeError, ValueError):
        raise InputError("command line", "--size/--fps", f"not numbers: {width}x{height} at {fps} fps") from None
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise InputError("command line", "--size", f"{width}x{height}: width and height must be even and >= 16 px")
    if not 0 < fps <= 240:
        raise InputError("command line", "--fps", f"{fps:g}: must be in (0, 240]")
    return width, height, fps


def _load_model(run):
    """MjModel from summary["model"], resolved against the cwd, then the run dir and its parents."""
    summary_file = run.path / "summary.json"
    model_path = run.summary.get("model")
    if not model_path:
        raise InputError(summary_file, "model", "run names no scene model; nothing to render")
    candidate = Path(model_path)
    if candidate.is_absolute():
        tried = [candidate]
    else:
        tried = [Path.cwd() / candidate] + [base / candidate for base in [run.path, *run.path.resolve().parents]]
    for path in tried:
        if path.is_file():
            try:
                return mujoco.MjModel.from_xml_path(str(path))
            except ValueError as exc:
                raise InputError(path, "model", f"MuJoCo cannot load it: {exc}") from None
    raise InputError(
        summary_file, "model",
        f"scene file {model_path} not found (looked relative to the current directory and the run directory's parents)",
    )


def _cylinder_tendons(model, run):
    """[(tendon id, force channel (N, shape (n_samples,)))] for cylinders driving a tendon."""
    pairs = []
    for cyl in run.cylinders:
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, cyl)
        force = run.channels.get(f"{cyl}.force")
        if aid < 0 or force is None or model.actuator_trntype[aid] != mujoco.mjtTrn.mjTRN_TENDON:
            continue
        pairs.append((int(model.actuator_trnid[aid, 0]), force))
    return pairs


def _force_rgba(f):
    """Tendon colour for a force normalised to [-1, 1]: grey at 0, red push, blue pull."""
    end = PUSH_RGBA if f >= 0 else PULL_RGBA
    a = min(abs(f), 1.0)
    return (1.0 - a) * IDLE_RGBA + a * end


def _interp_qpos(model, times, qpos, t):
    """qpos at time t (s), linear between samples; free/ball quaternions renormalised.

    Args:
        times: sample times, shape (n,), increasing.
        qpos: shape (n, nq).
    """
    i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
    span = times[i + 1] - times[i]
    w = 0.0 if span <= 0 else float(np.clip((t - times[i]) / span, 0.0, 1.0))
    q = (1.0 - w) * qpos[i] + w * qpos[i + 1]
    for j in range(model.njnt):
        kind = model.jnt_type[j]
        if kind in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL):
            # Quaternion follows the 3 position coordinates of a free joint.
            a = model.jnt_qposadr[j] + (3 if kind == mujoco.mjtJoint.mjJNT_FREE else 0)
            norm = np.linalg.norm(q[a : a + 4])
            if norm > 0:
                q[a : a + 4] /= norm
    return q


class _StripChart:
    """Strip chart of supply pressure (bar) and cylinder forces (kN) over the whole run.

    The static part is rendered once; draw(t) restores it and blits the cursor
    and time label, returning an RGB image of shape (height, width, 3), uint8.
    """

    def __init__(self, run, width, height):
        dpi = 100
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        t = run.time
        # Fonts scale with the strip so small test videos still lay out.
        fs = float(np.clip(height / 22.0, 2.0, 9.0))
        roomy = height >= 120  # legends and axis labels only where they can be read
        # Axes rectangles in figure fractions: pressure on the left, forces on the right,
        # with a legend column at the far right.
        bottom, top = (0.22, 0.82) if roomy else (0.12, 0.9)
        ax_p = self.fig.add_axes([0.05, bottom, 0.25, top - bottom])
        ax_f = self.fig.add_axes([0.36, bottom, 0.46 if roomy else 0.62, top - bottom])
        for ax in (ax_p, ax_f):
            ax.set_xlim(t[0], t[-1])
            # Tick labels would be unreadable smudges in a thumbnail-sized strip.
            ax.tick_params(labelsize=fs, length=2, pad=1, labelleft=roomy, labelbottom=roomy)
            ax.grid(True, alpha=0.3)

        if "supply_pressure" in run.channels:
            ax_p.plot(t, run.channels["supply_pressure"] / BAR, "C0", lw=1.0)
        if "pressure_setpoint" in run.channels:
            ax_p.plot(t, run.channels["pressure_setpoint"] / BAR, "k--", lw=0.7)
        for i, cyl in enumerate(run.cylinders):
            force = run.channels.get(f"{cyl}.force")
            if force is not None:
                ax_f.plot(t, force / 1e3, color=f"C{i % 10}", lw=0.9, label=cyl.removesuffix("_cyl"))
        if roomy:
            ax_p.set_title("supply pressure (bar); dashed: setpoint", fontsize=fs, pad=2)
            ax_f.set_title("cylinder force (kN); 3-D tendons: red push, blue pull", fontsize=fs, pad=2)
            ax_f.set_xlabel("time (s)", fontsize=fs, labelpad=1)
            if ax_f.lines:
                ax_f.legend(fontsize=fs * 0.85, ncol=2, loc="center left", bbox_to_anchor=(1.005, 0.5),
                            frameon=False, handlelength=1.2, columnspacing=0.8, labelspacing=0.2)

        self.cursors = [ax.axvline(t[0], color="k", lw=1.0, animated=True) for ax in (ax_p, ax_f)]
        # Time label in figure coordinates, under the legend column, clear of all tick labels.
        self.label = self.fig.text(
            0.835, 0.5 * bottom, "", fontsize=fs * 1.2, weight="bold", animated=True, va="center", visible=roomy
        )
        self.canvas.draw()  # animated artists are skipped here: this is the clean background
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def draw(self, t):
        """The chart with the cursor at time t (s): RGB uint8, shape (height, width, 3)."""
        self.canvas.restore_region(self.background)
        for line in self.cursors:
            line.set_xdata([t, t])
            line.axes.draw_artist(line)
        self.label.set_text(f"t = {t:5.2f} s")
        self.fig.draw_artist(self.label)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3]
