"""Where a run inside a Dask worker loses against a local worker process: one worker of each (one thread), the same
runs of paper_standup one after another, and per run (median) its wall time, the CPU time of the thread that ran
it, the CPU time of the worker's other threads, and the thread's voluntary context switches (each one a wait: on
the GIL, which another thread of the worker holds, or on I/O) and involuntary ones (the OS took its core).

The Dask worker runs with the study engine's worker plugin (exo_mj.study.dask_worker.WarmWorker) as it is
(profiler and event-loop health check paused, memory monitor slowed to 1 s), with the memory monitor at its 100 ms,
and with the profiler alone paused (the plugin before 2026-12-16 session 4: the health check's 20 ms wake-ups
running). Counts are less sensitive than times to the other load on a shared machine;
one worker each leaves the other core to the rest. Each worker's first run (kernel loading) is not counted.
Usage: .venv/bin/python benchmarks/bench_dask_worker.py [--runs N] [--duration S] [--rounds R] [--json]
"""

import argparse
import concurrent.futures as cf
import json
import multiprocessing
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from exo_mj.study import dask_worker, engine, spec, sweep  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
PROFILER_ONLY = ("profile", "profile-cycle")


def timed_job(job):
    """Run ``job`` (in the worker) and return its figures."""
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    r0 = resource.getrusage(resource.RUSAGE_THREAD)
    rec = engine.run_job(job)
    r1 = resource.getrusage(resource.RUSAGE_THREAD)
    thread = time.thread_time() - c0
    return {"status": rec["status"], "wall_s": time.perf_counter() - t0, "thread_cpu_s": thread,
            "other_threads_cpu_s": time.process_time() - p0 - thread,
            "voluntary_switches": r1.ru_nvcsw - r0.ru_nvcsw, "involuntary_switches": r1.ru_nivcsw - r0.ru_nivcsw}


def make_jobs(tmp, tag, n, duration):
    p = Path(tmp) / f"{tag}.toml"
    points = [round(210e5 - 80e5 * k / max(n - 1, 1), 1) for k in range(n)]
    p.write_text(f'[study]\nname = "{tag}"\nbase = "{REPO}/scenarios/paper_standup.toml"\nset = ["duration={duration}"]'
                 f'\nsolve_cache = "off"\n[vary]\n"hydraulics.pressure_setpoint" = {json.dumps(points)}\n')
    study = spec.load(p)
    _, jobs = sweep.plan(study, Path(tmp) / tag)
    sweep.prepare_dir(Path(tmp) / tag, "sweep", study, False, True)
    return jobs


def run_local(jobs):
    saved = {k: os.environ.get(k) for k in engine.THREAD_ENV}
    os.environ.update({k: "1" for k in engine.THREAD_ENV})
    try:
        with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                    initializer=engine._worker_init) as ex:
            return list(ex.map(timed_job, jobs))[1:]
    finally:
        for k, v in saved.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def run_dask(jobs, paused, slowed):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        client.register_plugin(dask_worker.WarmWorker(paused, slowed), name=dask_worker.NAME)
        out = []
        for j in jobs:  # one after another, as the local worker's map
            out.append(client.submit(timed_job, j, pure=False).result())
        return out[1:]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=3.0, help="simulated time per run, s")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of the three cases")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_dask_worker-"))
    engine.warm_up(make_jobs(tmp, "warm", 1, 0.05), progress=False)
    cases = {"local": run_local, "dask_plugin_default": lambda j: run_dask(j, None, None),
             "dask_tick_paused_only": lambda j: run_dask(j, None, {}),
             "dask_profiler_only_paused": lambda j: run_dask(j, PROFILER_ONLY, {})}
    out = {"runs": args.runs, "duration_s": args.duration, "load_average_before": os.getloadavg()[0], "rounds": []}
    for r in range(args.rounds):
        rnd = {}
        for name, fn in cases.items():
            res = fn(make_jobs(tmp, f"{name}-{r}", args.runs + 1, args.duration))
            assert all(x["status"] == "ok" for x in res), res
            rnd[name] = {k: statistics.median(x[k] for x in res) for k in res[0] if k != "status"}
            rnd[name]["load_average"] = os.getloadavg()[0]
        out["rounds"].append(rnd)
    shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(out, indent=1))
        return
    for i, rnd in enumerate(out["rounds"]):
        for name, v in rnd.items():
            print(f"round {i} {name:26s} wall {v['wall_s']:.3f} s, thread {v['thread_cpu_s']:.3f} s, other threads "
                  f"{v['other_threads_cpu_s']:.3f} s, switches voluntary {v['voluntary_switches']:.0f} / involuntary "
                  f"{v['involuntary_switches']:.0f} (load {v['load_average']:.2f})")


if __name__ == "__main__":
    main()
