"""Regenerate the golden traces of ``tests/test_golden.py`` (``make golden``); only on purpose.

Each trace is a short run of a default scenario (0.4 s), run through the command line exactly as a user runs it,
with a handful of channels kept at 100 Hz. A change of the model's results shows as a difference against these
files; when a change is intended, regenerate them and say why in the commit.

Usage: ``.venv/bin/python tests/golden/generate.py [--out DIR]``
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))

from traces import CASES, DECIMATE, DURATION_S, select  # noqa: E402


def generate(out_dir):
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, case in CASES.items():
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / name
            cmd = [sys.executable, "-m", "exo_mj", "run", str(ROOT / case["scenario"]), "--no-video",
                   "--out", str(run_dir), "--set", f"duration={DURATION_S}"]
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            with np.load(run_dir / "timeseries.npz") as z:
                kept = select({k: z[k] for k in z.files if k != "units"}, case["channels"])
        np.savez_compressed(out_dir / f"{name}.npz", **kept)
        print(f"{out_dir / (name + '.npz')}: {len(kept) - 1} channels, {kept['time'].size} samples "
              f"(every {DECIMATE}th of 1 kHz)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE))
    generate(ap.parse_args().out)
