"""Video rendering speed: frames per second of `exo-mj render` with the default look (no shadows, no floor
reflection) against shadows and reflection on, alternating in one run (software OpenGL on this machine).

Usage: .venv/bin/python benchmarks/bench_render.py RUN_DIR [--frames N] [--repeats N] [--json]
RUN_DIR: a body-driven bundle, e.g. from `exo-mj run scenarios/standup.toml --no-video --out RUN_DIR`.
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from exo_mj import render  # noqa: E402


def frames_per_second(run_dir, shadows, frames, width=1280, height=720, fps=30):
    """Render the first ``frames`` frames (a short copy of the run is not needed: the rest is never drawn)."""
    with tempfile.TemporaryDirectory() as tmp:
        done = []

        def stop_after(k, n):
            done.append(k)
            if k >= frames:
                raise StopIteration

        t0 = time.perf_counter()
        try:
            render.render_run(run_dir, Path(tmp) / "v.mp4", width=width, height=height, fps=fps, shadows=shadows,
                              progress=stop_after)
        except StopIteration:
            pass
        return len(done) / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--frames", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    pairs = [(frames_per_second(a.run_dir, False, a.frames), frames_per_second(a.run_dir, True, a.frames))
             for _ in range(a.repeats)]
    out = {"frames_per_second_default": [p[0] for p in pairs], "frames_per_second_shadows": [p[1] for p in pairs],
           "ratio_per_pair": [p[0] / p[1] for p in pairs], "width": 1280, "height": 720}
    print(json.dumps(out, indent=1) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
