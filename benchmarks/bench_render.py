"""Video rendering speed and anti-aliasing quality at 1280x720.

Speed: frames per second of `render_run`, alternating in one run between the anti-aliasing methods
(video.antialias): "msaa" (MuJoCo's 4 samples per pixel: the default before session 6, the same video bit for bit),
"fxaa" (the default: one sample per pixel, edges smoothed by exo_mj.antialias) and "none"; optionally the frames in
worker processes and with shadows (software OpenGL on this machine).

Quality (--quality DIR): a few frames of the view (no strip) drawn by each method and by a 4 x 4 supersampled
reference (the view drawn at 4x the size with one sample per pixel, averaged over each 4 x 4 block: 16 samples per
pixel); prints each method's mean absolute difference (levels of 255, RGB) from the reference over all pixels and
over the edge pixels (those where the one-sample image differs from the reference by more than 8 levels), and writes
DIR/antialias_crops.png: crops (3x enlarged) of the frame at 1.5 s: the floor grid, the legs' tendons, the arm and
the feet, one row per crop, columns none | fxaa | msaa | reference.

Products (--products N): N rounds alternating the plots then the video (one after the other) against
exo_mj.products.write_products(concurrent=True) (the plots in a second interpreter while the video renders), on
copies of RUN_DIR: wall and CPU seconds (this process and its children) and whether the files are the same.

Usage: .venv/bin/python benchmarks/bench_render.py RUN_DIR [--frames N] [--repeats N] [--workers-case]
       [--shadows-case] [--quality DIR] [--products N] [--json]
RUN_DIR: a body-driven bundle, e.g. from `exo-mj run scenarios/standup.toml --no-video --out RUN_DIR`.
"""

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from exo_mj import render  # noqa: E402

CORES = len(os.sched_getaffinity(0))
CASES = {"msaa": dict(antialias="msaa"), "fxaa": dict(antialias="fxaa"), "none": dict(antialias="none")}
OPTIONAL = {"workers_fxaa": dict(antialias="fxaa", workers=CORES), "shadows_fxaa": dict(antialias="fxaa", shadows=True)}
#: crops of the 1280 x 540 view (rows y0:y1, columns x0:x1): floor grid, legs and tendons, arm, feet
CROPS = [(300, 360, 900, 1060), (280, 400, 560, 660), (190, 250, 660, 800), (470, 520, 560, 680)]


def frames_per_second(run_dir, frames, antialias, workers=1, shadows=False, width=1280, height=720, fps=30):
    """Render the first ``frames`` frames (the rest is never drawn). Returns (frames per second of wall time, CPU
    seconds per frame of this process (its rasteriser threads included) and of the encoder (ffmpeg)); the
    renderer's set-up and the workers' start included."""
    import resource
    with tempfile.TemporaryDirectory() as tmp:
        done = []

        def stop_after(k, n):
            done.append(k)
            if k >= frames:
                raise StopIteration

        def children():
            r = resource.getrusage(resource.RUSAGE_CHILDREN)
            return r.ru_utime + r.ru_stime

        t0, c0, e0 = time.perf_counter(), time.process_time(), children()
        try:
            render.render_run(run_dir, Path(tmp) / "v.mp4", width=width, height=height, fps=fps, shadows=shadows,
                              progress=stop_after, workers=workers, antialias=antialias)
        except StopIteration:
            pass
        n = len(done)
        return n / (time.perf_counter() - t0), (time.process_time() - c0) / n, (children() - e0) / n


def quality(run_dir, out_dir, times=(0.5, 2.5, 1.5), width=1280, height=540, ss=4):
    """The quality comparison of the module docstring; returns {method: [(all, edges) per frame]}."""
    import imageio.v2 as imageio

    from exo_mj.runio import load_run

    run = load_run(run_dir)
    zmp = render._zmp_track(run)

    def painter(w, h, antialias):
        return render._Painter(render._load_model(run), run, camera="side", width=w, height=h, strip=False,
                               shadows=False, antialias=antialias, samples=4, zmp=zmp)

    big = painter(width * ss, height * ss, "none")
    painters = {m: painter(width, height, m) for m in ("none", "fxaa", "msaa")}
    errors = {m: [] for m in painters}
    for t in times:
        t = run.time[0] + t
        ref = big.draw(t).astype(float).reshape(height, ss, width, ss, 3).mean(axis=(1, 3))
        images = {m: p.draw(t).copy() for m, p in painters.items()}
        edge = np.abs(images["none"] - ref).max(axis=-1) > 8
        for m, im in images.items():
            d = np.abs(im - ref)
            errors[m].append((round(float(d.mean()), 3), round(float(d[edge].mean()), 2)))
    columns = [*images.values(), np.round(ref).astype(np.uint8)]  # the last frame's (1.5 s: mid-rise)
    rows = []
    for y0, y1, x0, x1 in CROPS:
        cells = []
        for im in columns:
            cells += [im[y0:y1, x0:x1].repeat(3, 0).repeat(3, 1), np.full((3 * (y1 - y0), 6, 3), 255, np.uint8)]
        rows.append(np.concatenate(cells, 1))
    w = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 6), (0, w - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    imageio.imwrite(Path(out_dir) / "antialias_crops.png", np.concatenate(rows, 0))
    for p in (big, *painters.values()):
        p.close()
    return errors


def products(run_dir, rounds, work_dir):
    """The --products comparison: {"one_by_one": [(wall s, cpu s, load)], "together": [...], "same_files": bool}."""
    import resource
    import shutil

    from exo_mj.plots import make_plots
    from exo_mj.products import write_products

    def cpu():
        a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    out = {"one_by_one": [], "together": []}
    for _ in range(rounds):
        for case, runs in out.items():
            run = Path(work_dir) / case
            shutil.rmtree(run, ignore_errors=True)
            shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("*.mp4", "plots"))
            w, c = time.perf_counter(), cpu()
            if case == "one_by_one":
                make_plots(run)
                render.render_run(run, run / "video.mp4")
            else:
                write_products(run, plots=True, video=dict(out_path=run / "video.mp4"), concurrent=True)
            runs.append((round(time.perf_counter() - w, 2), round(cpu() - c, 2), round(os.getloadavg()[0], 2)))
    a, b = Path(work_dir) / "one_by_one", Path(work_dir) / "together"
    names = ["video.mp4"] + [f"plots/{q.name}" for q in sorted((b / "plots").iterdir())]
    out["same_files"] = all((a / n).read_bytes() == (b / n).read_bytes() for n in names)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--frames", type=int, default=60, help="frames per measurement (default 60)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers-case", action="store_true", help=f"also fxaa with {CORES} worker processes")
    ap.add_argument("--shadows-case", action="store_true", help="also fxaa with shadows (slow)")
    ap.add_argument("--quality", metavar="DIR", help="write the quality comparison's crops to DIR")
    ap.add_argument("--products", type=int, metavar="N", help="also N rounds of the plots beside the video")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cases = dict(CASES)
    if a.workers_case:
        cases["workers_fxaa"] = OPTIONAL["workers_fxaa"]
    if a.shadows_case:
        cases["shadows_fxaa"] = OPTIONAL["shadows_fxaa"]
    out = {"frames": a.frames, "width": 1280, "height": 720, "cores": CORES, "load_average_before": os.getloadavg()[0]}
    if a.quality:
        out["quality_mean_abs_difference_all_and_edges"] = quality(a.run_dir, a.quality)
    fps, cpu, enc = ({k: [] for k in cases} for _ in range(3))
    for _ in range(a.repeats):  # alternating: each round measures every case once
        for k, c in cases.items():
            f, c, e = frames_per_second(a.run_dir, a.frames, **c)
            fps[k].append(round(f, 3))
            cpu[k].append(round(c, 4))
            enc[k].append(round(e, 4))
    out.update({f"frames_per_second_{k}": v for k, v in fps.items()})
    out.update({f"cpu_s_per_frame_{k}": v for k, v in cpu.items()})
    out.update({f"encoder_cpu_s_per_frame_{k}": v for k, v in enc.items()})
    for k in cases if a.repeats else ():
        if k != "msaa":
            out[f"speedup_{k}_over_msaa"] = round(statistics.median(x / m for x, m in zip(fps[k], fps["msaa"])), 3)
            out[f"cpu_ratio_msaa_over_{k}"] = round(statistics.median(
                (m + me) / (x + xe) for x, xe, m, me in zip(cpu[k], enc[k], cpu["msaa"], enc["msaa"])), 3)
    if a.products:
        with tempfile.TemporaryDirectory() as tmp:
            out["products_wall_cpu_load"] = products(a.run_dir, a.products, tmp)
    out["load_average_after"] = os.getloadavg()[0]
    print(json.dumps(out, indent=1) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
