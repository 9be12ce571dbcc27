"""``exo-mj run``: scenario -> simulation -> results bundle (summary.json, timeseries.npz, scenario.toml, plots,
video).

The bundle is written into a temporary directory and renamed on success; a failed or interrupted run leaves a
directory marked incomplete (file ``INCOMPLETE``, summary status ``diverged`` / ``interrupted``) holding
everything computed so far. How a mode simulates is its entry in :data:`exo_mj.modes.MODES`; this module only
runs it and writes what it returns.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path

from exo_mj import atomic
from exo_mj import scenario as scn
from exo_mj.errors import InputError
from exo_mj.modes import MODES
from exo_mj.progress import Progress
from exo_mj.runio import save_timeseries, write_json
from exo_mj.summary import format_summary, summarize


def simulate(sc, progress=None):
    """Simulate the scenario ``sc`` with its mode's entry. Returns :class:`~exo_mj.modes.RunResult`."""
    return MODES[sc.mode].simulate(sc, progress)


def _temporary_dir(out):
    """A fresh temporary directory beside ``out`` (same file system, so the final rename is atomic)."""
    atomic.make_dir(out.parent)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
    except OSError as exc:
        raise InputError(out, "--out", f"cannot write in {out.parent} ({exc.strerror or exc})") from None
    return tmp


def _publish(tmp, out):
    """Move the finished bundle ``tmp`` to ``out``, replacing an old one only once the new one is complete."""
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def run_scenario(sc, out, force=False, video=None, progress=True, plots=True, render_workers=1):
    """Run a resolved :class:`~exo_mj.scenario.Scenario` into the directory ``out``.

    video: render the video (None: the scenario's ``video.enabled``). progress: show progress bars. plots: write
    the PNG plots (a study's runs skip them, ~15 s per run; ``exo-mj plot RUN_DIR`` writes them later).
    render_workers: processes that render the video's frames (:func:`exo_mj.render.render_run`: 1, this process, the
    fastest with software OpenGL; None: one per core).
    Returns (summary, out path, exit code): 0 ok, 1 diverged, 130 interrupted.
    """
    out = Path(out)
    if out.exists() and not force:
        raise InputError("command line", "--out", f"{out} exists; use --force to overwrite it")
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out", "exists and is not a directory")
    mode = MODES[sc.mode]
    tmp = _temporary_dir(out)
    prog = Progress(sc.name, sc.duration) if progress else None
    t0 = time.perf_counter()
    try:
        atomic.write_text(tmp / "scenario.toml", scn.dumps(sc))
        result = mode.simulate(sc, prog)
    except BaseException:
        # failed or interrupted before the time loop: nothing computed worth keeping, leave no temp directory
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    wall = time.perf_counter() - t0
    rec = result.recorder
    if prog:
        prog.close(rec.data["time"][max(rec.k - 1, 0)])
    status = "ok" if result.error is None else result.error[0]
    summary = summarize(sc, mode, result, wall, status)
    save_timeseries(tmp / "timeseries.npz", rec.channels(), rec.units)
    write_json(tmp / "summary.json", summary)
    code = 0
    if result.error is None:
        from exo_mj.products import write_products

        want_video = (sc.video.enabled if video is None else video) and mode.has_body
        v = sc.video
        # the plots and the video at the same time (the plots in a second process), each file written atomically
        write_products(tmp, plots=plots, progress=_render_progress() if progress and want_video else None,
                       video=dict(out_path=tmp / "video.mp4", camera=v.camera, width=v.width, height=v.height,
                                  fps=v.fps, shadows=v.shadows, antialias=v.antialias, samples=v.samples,
                                  workers=render_workers) if want_video else None)
    else:
        atomic.write_text(tmp / "INCOMPLETE", f"{status}: {summary.get('error', '')}\n")
        code = 1 if status == "diverged" else 130
    _publish(tmp, out)
    return summary, out, code


def _render_progress():
    p = {"bar": None}

    def cb(done, total):
        if p["bar"] is None:
            p["bar"] = Progress("video", total, unit="frames")
        p["bar"].update(done, force=done >= total)
        if done >= total:
            p["bar"].close()

    return cb


def run_command(args):
    """``exo-mj run SCENARIO [--out DIR] [--set key=value ...] [--force] [--no-video] [--no-plots]``."""
    sc = scn.load(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-{datetime.now():%Y%m%d-%H%M%S}"
    summary, out, code = run_scenario(sc, out, force=args.force, video=False if args.no_video else None,
                                      plots=not getattr(args, "no_plots", False))
    print(format_summary(summary, out))
    if code:
        sys.stderr.write(f"error: run {summary['status']}: {summary.get('error', '')}; partial results kept in {out}\n")
    return code
