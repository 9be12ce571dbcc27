"""The products of a finished run's bundle, the PNG plots and the video, drawn at the same time.

The plots (matplotlib, one thread, ~5 s of CPU for a body run) are drawn in a second process while this one renders
the video: the video's own thread waits for the rasteriser (llvmpipe) for part of every frame, so the two together
take less wall time than one after the other (benchmarks/README.md, "Video and demo (session 6)"). Each file is
written atomically by its own writer (exo_mj.atomic) and is the same, bit for bit, as when drawn one after the
other. A failure of one does not stop the other: its files are complete before the first error is raised.

A process that was itself started by another (a study's worker, a render worker) draws them one after the other:
its siblings already use the cores.
"""

from __future__ import annotations

import multiprocessing
import traceback
from pathlib import Path

from exo_mj.errors import InputError


def write_products(run_dir, plots=True, video=None, progress=None):
    """Write the plots (``RUN_DIR/plots/*.png``) and the video of a run bundle.

    Args:
        run_dir: the bundle (see exo_mj.runio).
        plots: draw the plots (:func:`exo_mj.plots.make_plots`).
        video: None (no video) or the keyword arguments of :func:`exo_mj.render.render_run` (``out_path``,
            ``camera``, ...) except ``progress``.
        progress: the video's progress callback, or None.

    Raises:
        InputError, or the first error of either product once both have finished (Ctrl-C stops both at once).
    """
    run_dir = Path(run_dir)
    if not plots or video is None or multiprocessing.parent_process() is not None:
        if plots:
            from exo_mj.plots import make_plots

            make_plots(run_dir)
        if video is not None:
            _render(run_dir, video, progress)
        return
    ctx = multiprocessing.get_context("spawn")  # not fork: the child must not share this process's MuJoCo/GL state
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_plots_child, args=(str(run_dir), send), name="exo_mj plots", daemon=True)
    child.start()
    send.close()  # the child's end: recv() sees EOF if the child dies without a word
    try:
        _render(run_dir, video, progress)
    except KeyboardInterrupt:
        child.terminate()
        child.join()
        raise
    except BaseException:
        _plots_result(receive, child)  # the plots still complete; the video's error comes first
        raise
    error = _plots_result(receive, child)
    if error is not None:
        raise error


def _render(run_dir, video, progress):
    from exo_mj import render

    render.render_run(run_dir, progress=progress, **video)


def _plots_child(run_dir, send):
    """The plots process: draws them and sends None, or a description of the error."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops this process
    message = None
    try:
        from exo_mj.plots import make_plots

        make_plots(run_dir)
    except InputError as exc:
        message = ("input", exc.source, exc.key, exc.message)
    except BaseException as exc:  # noqa: BLE001 - any failure goes to the parent, which raises it
        message = ("error", f"{type(exc).__name__}: {exc}", traceback.format_exc())
    send.send(message)
    send.close()


def _plots_result(receive, child):
    """Wait for the plots process; None, or the exception to raise for its failure."""
    try:
        message = receive.recv()
    except EOFError:
        message = ("error", "the plots process ended without a result", "")
    child.join()
    receive.close()
    if message is None:
        return None
    if message[0] == "input":
        return InputError(*message[1:])
    return RuntimeError(f"plots failed: {message[1]}\n{message[2]}".rstrip())
