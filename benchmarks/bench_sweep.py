"""Study throughput: points per second of one sweep with 1 and 2 local worker processes and through a local Dask
cluster (2 worker processes, 1 thread each; the engine's worker plugin as it is, and, for comparison, pausing the
profiler alone, as before 2026-12-16 session 4), measured in one run, and the start-up share of a run in a sweep
(setup_wall_time_s / wall time of the run in its worker) for the paper's stand-up and for the walk with the
reference-solve cache warm and off.

Each measurement is a whole `exo_mj.study.sweep.sweep` call into a fresh directory: worker start (imports and
numba-cache loading per worker), every run, the records and results.csv; the Dask cluster is started before its
clock starts (its workers import exo_mj when the sweep registers its worker plugin, as local workers do when the
sweep starts them). The numba kernels are compiled before anything is timed. `sweep_overhead_s` is the part of a
sweep's wall time not spent inside runs (wall - summed run wall times / workers: worker start, planning, the last
worker waiting for the other), `steady_ratio_local_2_over_local_1` the ratio of the runs alone (2 x summed run
time on 1 worker / summed run time on 2). On a shared machine the ratios say little unless `cores_obtained` of
local_2 is near 2 (CPU seconds of the sweep and its workers per wall second); the load averages are recorded.
Usage: .venv/bin/python benchmarks/bench_sweep.py [--json] [--points N] [--duration S] [--repeats R] [--no-walk]
"""

import argparse
import json
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from exo_mj.study import dask_worker, results, sweep  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
# the sweeps timed: local worker processes, and a local Dask cluster (2 worker processes, 1 thread each) with the
# engine's worker plugin as it is (profiler and event-loop health check paused, memory monitor slowed) or, as
# before 2026-12-16 session 4, pausing the profiler alone (the health check's 20 ms wake-ups running)
VARIANTS = (("local_1", {"workers": 1}), ("local_2", {"workers": 2}),
            ("dask_local_2", {"paused": dask_worker.WarmWorker.PAUSED, "slowed": dask_worker.WarmWorker.SLOWED}),
            ("dask_local_2_tick_running", {"paused": ("profile", "profile-cycle"), "slowed": {}}))


def study_file(folder, name, base, sets, vary, solve_cache="study"):
    p = Path(folder) / f"{name}.toml"
    lines = [f'[study]\nname = "{name}"\nbase = "{base}"\nset = {json.dumps(sets)}\nsolve_cache = "{solve_cache}"',
             "[vary]"] + [f'"{k}" = {json.dumps(v)}' for k, v in vary.items()]
    p.write_text("\n".join(lines) + "\n")
    return p


def _cpu():
    """CPU seconds of this process and its finished children (the local and LocalCluster workers)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _self_cpu():
    """CPU seconds of this process alone (with a LocalCluster: its scheduler and nannies, which run here)."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    return a.ru_utime + a.ru_stime


CLIENT_CPU = {}  # study directory -> CPU seconds of this process during its sweep


def timed_sweep(study, out, **kw):
    """(wall s, rows, start-up shares, busy s: the runs' wall times summed) of one sweep into ``out``."""
    t0, c0 = time.perf_counter(), _self_cpu()
    code, counts = sweep.sweep(study, out, progress=False, **kw)
    wall = time.perf_counter() - t0
    CLIENT_CPU[str(out)] = _self_cpu() - c0
    assert code == 0 and counts == {"ok": sum(counts.values())}, counts
    header, rows = results.read_csv(Path(out) / "results.csv")
    col = {h: i for i, h in enumerate(header)}
    shares = [float(r[col["setup_wall_time_s"]]) / float(r[col["wall_time_s"]]) for r in rows]
    return wall, len(rows), shares, sum(float(r[col["wall_time_s"]]) for r in rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--keep", action="store_true", help="keep the study directories (else removed at the end)")
    ap.add_argument("--json", action="store_true")
    # 144: a design study's size (hundreds of points); with today's ~0.4 s runs a worker's fixed start (~3 s of
    # imports and kernel loading) is a quarter of a 48-point sweep's wall time (2 workers 1.53x one at 48 points,
    # 1.93x at 144, both quiet; docs/design-study.md)
    ap.add_argument("--points", type=int, default=144, help="points of the throughput sweep (paper_standup)")
    ap.add_argument("--duration", type=float, default=3.0, help="simulated time per point, s")
    ap.add_argument("--walk-duration", type=float, default=7.5, help="simulated time per walk point, s (the walk's own)")
    ap.add_argument("--repeats", type=int, default=1, help="alternating repeats of the throughput sweeps (best)")
    ap.add_argument("--no-walk", action="store_true", help="throughput sweeps only (no walk start-up sweeps)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep-"))
    n = args.points
    setpoints = [round(210e5 - 80e5 * k / max(n - 1, 1), 1) for k in range(n)]
    st = study_file(tmp, "throughput", "scenarios/paper_standup.toml", [f"duration={args.duration}"],
                    {"hydraulics.pressure_setpoint": setpoints})
    warm = study_file(tmp, "warm", "scenarios/paper_standup.toml", ["duration=0.05"],
                      {"hydraulics.pressure_setpoint": [210e5]})
    timed_sweep(warm, tmp / "warm", workers=1)  # compiles the kernels (numba cache) if needed: not timed

    out = {"cores": len(os.sched_getaffinity(0)), "points": n, "duration_s": args.duration,
           "load_average_before": os.getloadavg()[0]}
    from distributed import LocalCluster

    best = {}
    for rep in range(args.repeats):  # alternating, best of the repeats (a shared machine)
        for name, kw in VARIANTS:
            d = tmp / f"{name}-{rep}"
            cpu0 = _cpu()
            if "paused" in kw:
                W = dask_worker.WarmWorker
                with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0") as cluster:
                    default = W.PAUSED, W.SLOWED
                    W.PAUSED, W.SLOWED = kw["paused"], kw["slowed"]
                    try:  # the plugin the sweep registers takes its settings from the class here
                        wall, _, share, busy = timed_sweep(st, d, scheduler=cluster.scheduler_address)
                    finally:
                        W.PAUSED, W.SLOWED = default
            else:
                wall, _, share, busy = timed_sweep(st, d, **kw)
            cpu = _cpu() - cpu0  # Dask: with the cluster's start and stop
            if name not in best or wall < best[name][0]:
                best[name] = (wall, d, share, busy, cpu)
    ref = [r[:-2] for r in results.read_csv(best["local_1"][1] / "results.csv")[1]]
    same = all([r[:-2] for r in results.read_csv(b[1] / "results.csv")[1]] == ref for b in best.values())
    out["throughput_points_per_s"] = {k: n / b[0] for k, b in best.items()}
    out["ratio_local_2_over_local_1"] = best["local_1"][0] / best["local_2"][0]
    out["ratio_dask_over_local_2"] = best["local_2"][0] / best["dask_local_2"][0]
    out["ratio_dask_tick_running_over_local_2"] = best["local_2"][0] / best["dask_local_2_tick_running"][0]
    # the share of the workers' time spent inside runs (the rest: worker start, imports, the engine)
    out["worker_busy_fraction"] = {k: b[3] / (b[0] * (1 if k == "local_1" else 2)) for k, b in best.items()}
    # CPU seconds the sweep got (this process + its workers) per wall second: on a shared machine, how many of
    # the cores it had; the throughput ratios are only meaningful where local_2 got close to 2
    out["cores_obtained"] = {k: b[4] / b[0] for k, b in best.items()}
    out["cpu_s_per_point"] = {k: b[4] / n for k, b in best.items()}
    # this process's CPU during the sweep per wall second: the client (planning, records, results.csv) and, on
    # the LocalCluster, the scheduler and the nannies (their event loops), beside the workers on the same cores
    out["client_cores_during_sweep"] = {k: CLIENT_CPU[str(b[1])] / b[0] for k, b in best.items()}
    out["sweep_overhead_s"] = {k: b[0] - b[3] / (1 if k == "local_1" else 2) for k, b in best.items()}
    out["steady_ratio_local_2_over_local_1"] = 2 * best["local_1"][3] / best["local_2"][3]
    out["steady_ratio_dask_over_local_2"] = best["local_2"][3] / best["dask_local_2"][3]
    out["steady_ratio_dask_tick_running_over_local_2"] = best["local_2"][3] / best["dask_local_2_tick_running"][3]
    out["results_identical_non_timing_columns"] = bool(same)
    share_ps = best["local_1"][2]
    out["startup_share_median"] = {"paper_standup": statistics.median(share_ps)}
    out["load_average_after"] = os.getloadavg()[0]

    if not args.no_walk:
        walk_startup(args, tmp, out)
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    report(args, out)


def walk_startup(args, tmp, out):
    """The start-up share of the walk in a 2-worker sweep, the reference-solve cache warm and off (into ``out``)."""
    walk_sets = [f"duration={args.walk_duration}"]
    gains = {"hydraulics.loop_gain": [12.0, 13.0, 14.0, 15.0, 16.0, 17.0]}  # 6 walks: the median is not a
    # worker's first run (which also loads the kernels, once per worker)
    cached = study_file(tmp, "walk_cached", "scenarios/walk.toml", walk_sets, gains)
    off = study_file(tmp, "walk_off", "scenarios/walk.toml", walk_sets, gains, solve_cache="off")
    timed_sweep(study_file(tmp, "walk_fill", "scenarios/walk.toml", ["duration=0.05"], {"hydraulics.loop_gain":
                [15.0]}), tmp / "walk_cached", workers=1)  # fills DIR/cache with the walk's solve: not timed
    wall_c, _, share_c, _ = timed_sweep(cached, tmp / "walk_cached", workers=2, force=True)
    wall_o, _, share_o, _ = timed_sweep(off, tmp / "walk_off", workers=2)
    # cache off: no disk cache; each worker still keeps what its first walk computed (solve_cache.warm)
    out["startup_share_median"].update(walk_solve_cached=statistics.median(share_c),
                                       walk_solve_cache_off=statistics.median(share_o))
    out["walk_sweep_wall_s"] = {"solve_cached": wall_c, "solve_cache_off": wall_o, "points": 6,
                                "duration_s": args.walk_duration}


def report(args, out):
    out["load_average_end"] = os.getloadavg()[0]
    n = args.points
    if args.json:
        print(json.dumps(out, indent=1))
        return
    t = out["throughput_points_per_s"]
    print(f"{n} points of paper_standup ({args.duration} s each): 1 worker {t['local_1']:.3f}, 2 workers "
          f"{t['local_2']:.3f}, Dask 2 workers {t['dask_local_2']:.3f} points/s; 2 workers / 1 = "
          f"{out['ratio_local_2_over_local_1']:.2f}x, Dask / local 2 = {out['ratio_dask_over_local_2']:.2f} "
          f"(with the event-loop health check running {out['ratio_dask_tick_running_over_local_2']:.2f})")
    s = out["startup_share_median"]
    walk = (f", walk {s['walk_solve_cached']:.1%} with the solve cache, {s['walk_solve_cache_off']:.1%} without"
            if "walk_solve_cached" in s else "")
    print(f"start-up share per run (median): paper_standup {s['paper_standup']:.1%}{walk}")
    c = out["cores_obtained"]
    print(f"cores obtained {c['local_1']:.2f} / {c['local_2']:.2f} / {c['dask_local_2']:.2f} / "
          f"{c['dask_local_2_tick_running']:.2f}; load average "
          f"{out['load_average_before']:.2f} before, {out['load_average_end']:.2f} at the end")


if __name__ == "__main__":
    main()
