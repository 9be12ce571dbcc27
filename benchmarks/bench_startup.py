"""Start-up of a prescribed run in a study worker: the paper's stand-up (3 s) built as a sweep point is built.

Times ``paper_modes.build_prescribed`` (the hydraulic system, its equilibrium start and the start-up stability
check) inside ``solve_cache.warm()`` (the MJCF and the parameter file kept, as in a worker after its first run),
``--repeats`` times, and the equilibrium solve and the stability check inside it; medians of CPU time (the
steadier clock on a shared machine) and of wall time, in ms.

``--against DIR`` compares this tree with another checkout DIR (for example a ``git worktree`` of an earlier
commit): ``--rounds`` alternating pairs of processes, each importing ``exo_mj`` from its own tree.
Usage: .venv/bin/python benchmarks/bench_startup.py [--json] [--repeats N] [--against DIR [--rounds N]]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def measure(repeats):
    """{part: {"cpu_ms", "wall_ms"}} medians over ``repeats`` builds, after one untimed build."""
    from exo_mj import scenario as scn
    from exo_mj import solve_cache
    from exo_mj.hydraulics import equilibrium, stability
    from exo_mj.modes import paper_modes as pm

    times = {}

    def timed(mod, name):
        f = getattr(mod, name)

        def g(*a, **k):
            c, w = time.process_time(), time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                times.setdefault(name, []).append((time.process_time() - c, time.perf_counter() - w))
        setattr(mod, name, g)

    timed(equilibrium, "solve_equilibrium")
    timed(stability, "check_substep")
    sc = scn.load(REPO / "scenarios" / "paper_standup.toml", ["duration=3.0"])
    with solve_cache.warm():
        pm.build_prescribed(sc, pm.setup_standup)  # the worker's first run: kernels, model, parameter file
        times.clear()
        for _ in range(repeats):
            c, w = time.process_time(), time.perf_counter()
            pm.build_prescribed(sc, pm.setup_standup)
            times.setdefault("build_prescribed", []).append((time.process_time() - c, time.perf_counter() - w))
    return {k: {"cpu_ms": 1e3 * statistics.median(t[0] for t in v), "wall_ms": 1e3 * statistics.median(t[1] for t in v)}
            for k, v in times.items()}


def against(other, rounds, repeats):
    """Alternating processes of this tree and ``other``: medians per tree and per-round ratios (other / this)."""
    trees = {"this": REPO, "other": Path(other).resolve()}
    runs = {k: [] for k in trees}
    for _ in range(rounds):
        for name, tree in trees.items():
            env = dict(os.environ, PYTHONPATH=str(tree))
            out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--json", "--repeats", str(repeats)],
                                 env=env, cwd=tree, capture_output=True, text=True, check=True)
            runs[name].append(json.loads(out.stdout))
    parts = runs["this"][0].keys()
    res = {"trees": {k: str(v) for k, v in trees.items()}, "rounds": rounds}
    for p in parts:
        res[p] = {name: statistics.median(r[p]["cpu_ms"] for r in rs) for name, rs in runs.items()}
        res[p]["ratio_other_over_this_cpu"] = statistics.median(
            o[p]["cpu_ms"] / t[p]["cpu_ms"] for o, t in zip(runs["other"], runs["this"]))
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=15, help="builds timed per process")
    ap.add_argument("--against", metavar="DIR", help="compare with the checkout DIR (alternating processes)")
    ap.add_argument("--rounds", type=int, default=3, help="--against: pairs of processes")
    args = ap.parse_args()
    out = against(args.against, args.rounds, args.repeats) if args.against else measure(args.repeats)
    if args.json:
        print(json.dumps(out, indent=1))
        return
    for k, v in out.items():
        print(f"{k}: {v}")


if __name__ == "__main__":
    main()
