"""Video rendering speed: frames per second of `exo-mj render` at 1280x720, alternating in one run between the
frames rendered in this process (workers = 1, the path before), in worker processes (the default: one per core),
the same without multisample anti-aliasing (video.samples = 0), and with shadows and reflection on (one process;
software OpenGL on this machine).

Usage: .venv/bin/python benchmarks/bench_render.py RUN_DIR [--frames N] [--repeats N] [--json]
RUN_DIR: a body-driven bundle, e.g. from `exo-mj run scenarios/standup.toml --no-video --out RUN_DIR`.
A run of the default video (the whole run, its own process starts included) is what `make demo` pays; the frames
figure includes the workers' start.
"""

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from exo_mj import render  # noqa: E402

CORES = len(os.sched_getaffinity(0))
#: the default video of a run (>= 30 frames per core) renders with one worker per core: the "workers" case
CASES = {"one_process": dict(workers=1, shadows=False), "workers": dict(workers=CORES, shadows=False),
         "workers_no_antialiasing": dict(workers=CORES, shadows=False, samples=0),
         "one_process_no_antialiasing": dict(workers=1, shadows=False, samples=0),
         "shadows_one_process": dict(workers=1, shadows=True)}


def frames_per_second(run_dir, frames, workers, shadows, samples=4, width=1280, height=720, fps=30):
    """Render the first ``frames`` frames (the rest is never drawn) and return frames per second of wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        done = []

        def stop_after(k, n):
            done.append(k)
            if k >= frames:
                raise StopIteration

        t0 = time.perf_counter()
        try:
            render.render_run(run_dir, Path(tmp) / "v.mp4", width=width, height=height, fps=fps, shadows=shadows,
                              progress=stop_after, workers=workers, samples=samples)
        except StopIteration:
            pass
        return len(done) / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--frames", type=int, default=60, help="frames per measurement (default 60)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-shadows-case", action="store_true", help="skip the (slow) shadows case")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cases = {k: v for k, v in CASES.items() if not (a.no_shadows_case and v["shadows"])}
    fps = {k: [] for k in cases}
    for _ in range(a.repeats):  # alternating: each round measures every case once
        for k, c in cases.items():
            fps[k].append(frames_per_second(a.run_dir, a.frames, **c))
    out = {"frames": a.frames, "width": 1280, "height": 720, "cores": CORES, "render_workers": CORES,
           "load_average_before": os.getloadavg()[0],
           **{f"frames_per_second_{k}": v for k, v in fps.items()},
           "speedup_workers_over_one_process": statistics.median(
               w / o for w, o in zip(fps["workers"], fps["one_process"])),
           "speedup_workers_no_antialiasing_over_one_process": statistics.median(
               w / o for w, o in zip(fps["workers_no_antialiasing"], fps["one_process"])),
           "speedup_no_antialiasing_one_process": statistics.median(
               w / o for w, o in zip(fps["one_process_no_antialiasing"], fps["one_process"]))}
    if "shadows_one_process" in fps:
        out["slowdown_shadows"] = statistics.median(o / s for o, s in zip(fps["one_process"],
                                                                           fps["shadows_one_process"]))
    print(json.dumps(out, indent=1) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
