"""The products of a finished run's bundle, the PNG plots and the video, drawn at the same time.

The plots (matplotlib, one thread, ~5 s of CPU for a body run) are drawn in a second process (a fresh interpreter)
while this one renders the video: the video's own thread waits for the rasteriser (llvmpipe) for part of every
frame, so the two together take less wall time than one after the other (benchmarks/README.md, "Video and demo (session 6)"). Each file is
written atomically by its own writer (exo_mj.atomic) and is the same, bit for bit, as when drawn one after the
other. A failure of one does not stop the other: its files are complete before the first error is raised.

They are drawn one after the other where the second process would only compete for the cores: in a process that
was itself started by another (a study's worker, a render worker: its siblings use the cores), and while the
machine has no core to spare (1-minute load average, this process's own simulation included, above the cores). On the 2-core development VM with two other
agents' simulations running (load 3.5-5) drawing them together took 0.76-0.84x the wall time of one after the
other and ~20 % more CPU (the second interpreter's start, contention).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
import traceback
from pathlib import Path

from exo_mj.errors import InputError


def write_products(run_dir, plots=True, video=None, progress=None, concurrent=None):
    """Write the plots (``RUN_DIR/plots/*.png``) and the video of a run bundle.

    Args:
        run_dir: the bundle (see exo_mj.runio).
        plots: draw the plots (:func:`exo_mj.plots.make_plots`).
        video: None (no video) or the keyword arguments of :func:`exo_mj.render.render_run` (``out_path``,
            ``camera``, ...) except ``progress``.
        progress: the video's progress callback, or None.
        concurrent: draw the plots in a second process while the video renders (None: where a core is spare, see
            the module docstring; the files are the same either way).

    Raises:
        InputError, or the first error of either product once both have finished (Ctrl-C stops both at once).
    """
    run_dir = Path(run_dir)
    if concurrent is None:
        concurrent = multiprocessing.parent_process() is None and _spare_core()
    if not plots or video is None or not concurrent:
        if plots:
            from exo_mj.plots import make_plots

            make_plots(run_dir)
        if video is not None:
            _render(run_dir, video, progress)
        return
    child = _start_plots(run_dir)
    try:
        _render(run_dir, video, progress)
    except KeyboardInterrupt:
        child.kill()
        child.wait()
        raise
    except BaseException:
        _plots_result(child)  # the plots still complete; the video's error comes first
        raise
    error = _plots_result(child)
    if error is not None:
        raise error


def _spare_core():
    """Whether the 1-minute load average leaves at least one of this process's cores idle. The average includes
    this process itself, which has just simulated on one core (~1 of it): a spare core is a load of at most the
    core count (on the 2-core VM a lone `make demo` sees 1.3-1.5 there)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return os.getloadavg()[0] <= cores


def _render(run_dir, video, progress):
    from exo_mj import render

    render.render_run(run_dir, progress=progress, **video)


def _start_plots(run_dir):
    """The plots process: a fresh interpreter (not multiprocessing: its spawned child would run the caller's main
    script again when that script has no ``if __name__ == "__main__"`` guard), on this process's import path; its
    warnings go to this process's stderr, its result (one JSON line) to a pipe."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    code = "from exo_mj.products import _plots_main; _plots_main()"
    return subprocess.Popen([sys.executable, "-c", code, str(run_dir)], env=env, stdout=subprocess.PIPE)


def _plots_main():
    """Entry point of the plots process (``sys.argv[1]``: the bundle): draws them and prints null or the error."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops this process
    message = None
    try:
        from exo_mj.plots import make_plots

        make_plots(sys.argv[1])
    except InputError as exc:
        message = ["input", exc.source, exc.key, exc.message]
    except BaseException as exc:  # noqa: BLE001 - any failure goes to the parent, which raises it
        message = ["error", f"{type(exc).__name__}: {exc}", traceback.format_exc()]
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


def _plots_result(child):
    """Wait for the plots process; None, or the exception to raise for its failure."""
    out, _ = child.communicate()
    try:
        message = json.loads(out.decode().strip().splitlines()[-1])
    except (ValueError, IndexError):
        message = ["error", f"the plots process ended without a result (exit code {child.returncode})", ""]
    if message is None:
        return None
    if message[0] == "input":
        return InputError(*message[1:])
    return RuntimeError(f"plots failed: {message[1]}\n{message[2]}".rstrip())
