"""The run engine of studies and of ``exo-mj paper``: many scenario runs in parallel, each through
:func:`exo_mj.runner.run_scenario`, on local worker processes or a Dask cluster.

One code path: :meth:`Pool.run` submits :func:`run_job` to a :class:`concurrent.futures.Executor` and collects the
records; only the executor differs:

* :class:`LocalProcesses`: a :class:`~concurrent.futures.ProcessPoolExecutor` with the "spawn" context (no state
  forked from the parent; the workers ignore Ctrl-C, which the parent handles, and die with it: Linux
  ``PR_SET_PDEATHSIG``), one BLAS/OpenMP thread per worker (as Dask's nanny sets for its workers), at most one
  job per worker in flight, so a worker that dies loses only its own job, which is retried in a fresh pool;
* :class:`DaskScheduler`: ``distributed.Client(address).get_executor()``, whose futures are concurrent.futures
  futures (a scheduler started by hand, by ``LocalCluster`` or by dask-jobqueue); the scheduler itself retries
  the job of a dead worker;
* :class:`InProcess`: the calling process (one run of the paper, the tests).

Every worker does the same per job: local workers import the run's modules when they start
(:func:`_import_run_modules`; the pool starts them as soon as it is made), Dask workers when the client registers
:class:`exo_mj.study.dask_worker.WarmWorker` (which also pauses their statistical profiler while the study runs).
A job is a pure function of its :class:`Job` apart from the files it writes (no per-job patching of module
state); its task carries the Job alone. Inside a worker the compiled models, parameter files and references stay
in memory between jobs (:func:`exo_mj.solve_cache.warm`), bit for bit what a fresh process builds.

A job is self-contained and small: the resolved scenario as TOML text (:func:`exo_mj.scenario.dumps`), where its
bundle goes, and where its record goes. The worker writes the bundle, then the record (:mod:`exo_mj.atomic`), so
a run is either finished and recorded or it is rerun by a resumed study; a killed client loses at most the runs in
flight. The output directory must be visible to the workers (on a cluster: a shared file system).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import uuid
from dataclasses import dataclass
from pathlib import Path

from exo_mj.study import results

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
MAX_TRIES = 3  # a job whose worker dies this often is reported "lost" (and rerun by a resumed study)


@dataclass(frozen=True)
class Job:
    """One run. key: identity (a hash for studies, the run name for the paper); label: for messages;
    scenario_toml: the resolved scenario; source: the file named by its errors; bundle: absolute directory of
    its results bundle; record_file: where the worker stores the final record ("" for nowhere); video, plots:
    render the video / write the PNG plots into the bundle (a study's runs skip the plots, ~15 s per run here);
    solve_cache: directory of the reference-solve cache (None: the worker's default, "off": none); variant: the
    compiled-kernel variant of the run (:func:`kernel_variant`; "" to read it from the scenario)."""

    key: str
    label: str
    scenario_toml: str
    source: str
    bundle: str
    record_file: str = ""
    video: bool = False
    plots: bool = False
    solve_cache: str | None = None
    variant: str = ""


#: what a run imports (a worker imports it once, when it starts, not inside its first job's clock)
RUN_MODULES = ("mujoco", "scipy.optimize", "scipy.interpolate", "exo_mj.runner", "exo_mj.modes.paper_modes",
               "exo_mj.modes.body_runs", "exo_mj.coupling", "exo_mj.motion", "exo_mj.body",
               "exo_mj.hydraulics.network", "exo_mj.hydraulics.equilibrium", "exo_mj.hydraulics.stability",
               "exo_mj.hydraulics.pressure_control", "exo_mj.summary", "exo_mj.recorder", "exo_mj.runio",
               "exo_mj.solve_cache", "exo_mj.study.results")


def _import_run_modules():
    """Import :data:`RUN_MODULES` (imports only: numba compiles or loads a kernel at its first call, in the job)."""
    import importlib

    os.environ.setdefault("MUJOCO_GL", "egl")
    for name in RUN_MODULES:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


def run_job(job):
    """Run ``job`` (in a worker). Returns its record (:mod:`exo_mj.study.results`) with ``key``; a final record
    (ok, diverged, failed) is also written to ``job.record_file`` atomically, after the bundle."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from exo_mj import runner, solve_cache
    from exo_mj import scenario as scn
    from exo_mj.runio import write_json

    t0 = time.perf_counter()
    rec = {"key": job.key, "label": job.label, "status": "failed", "reason": None, "has_bundle": False}
    bundle = Path(job.bundle)
    try:
        sc = scn.validate(tomllib.loads(job.scenario_toml), job.source)
        with solve_cache.directory(job.solve_cache), solve_cache.warm():
            # the study's workers already use every core: a point's video is rendered in its worker alone
            summary, _, code = runner.run_scenario(sc, bundle, force=True, video=job.video, progress=False,
                                                   plots=job.plots, render_workers=1)
        rec.update(status=summary["status"], reason=summary.get("error"), has_bundle=True,
                   setup_wall_time_s=summary.get("setup_wall_time_s"))
        if rec["status"] == "ok":
            rec.update(results.metrics(summary, bundle))
    except KeyboardInterrupt:
        rec.update(status="interrupted", reason="interrupted")
    except Exception as exc:  # a run that cannot start (no static equilibrium, reference out of stroke) is a row
        rec.update(reason=f"{type(exc).__name__}: {exc}")
        if bundle.exists():  # never leave a bundle of an earlier run of the same key
            shutil.rmtree(bundle, ignore_errors=True)
    rec["wall_time_s"] = time.perf_counter() - t0
    if job.record_file and rec["status"] in results.FINAL:
        write_json(job.record_file, rec)
    return rec


# =============================================================================================================
# executors
# =============================================================================================================
def _worker_init():
    """Local worker: Ctrl-C is the parent's to handle; die with the parent (Linux); import the run's modules."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    _import_run_modules()


def _started():
    return os.getpid()


class LocalProcesses:
    """``n`` local worker processes (spawn), one BLAS thread each."""

    def __init__(self, n):
        self.n = int(n)
        self.max_in_flight = self.n
        self.description = f"{self.n} local worker process{'es' if self.n != 1 else ''}"
        self._saved_env = {k: os.environ.get(k) for k in THREAD_ENV}
        for k in THREAD_ENV:
            os.environ[k] = "1"  # inherited by the workers spawned from here on
        self.executor = None
        self.restart()

    def restart(self):
        """A fresh pool (after a worker died, the old one is broken)."""
        import multiprocessing

        if self.executor is not None:
            self.executor.shutdown(wait=False, cancel_futures=True)
        self.executor = cf.ProcessPoolExecutor(self.n, mp_context=multiprocessing.get_context("spawn"),
                                               initializer=_worker_init)
        for _ in range(self.n):  # start every worker now (each submit spawns one while none is idle), so that
            self.executor.submit(_started)  # they import while this process plans and checks the kernels

    def submit(self, fn, job, attempt=0):
        return self.executor.submit(fn, job)

    @staticmethod
    def is_lost(exc):
        return isinstance(exc, cf.process.BrokenProcessPool)

    def abort(self):
        """Stop now: cancel what is queued and kill the workers (their runs in flight are lost)."""
        procs = list(getattr(self.executor, "_processes", {}).values())  # CPython's pool keeps them here
        self.executor.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.kill()

    def close(self):
        self.executor.shutdown(wait=True)
        for k, v in self._saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class DaskScheduler:
    """The workers of the Dask scheduler at ``address`` (``tcp://host:8786``, or the JSON file written by
    ``dask scheduler --scheduler-file FILE``)."""

    def __init__(self, address, connect_timeout=30):
        from exo_mj.errors import InputError

        try:
            from distributed import Client
        except ImportError:
            raise InputError("command line", "--scheduler", "needs dask[distributed] (pip install "
                             "'dask[distributed]')") from None
        by_file = "://" not in str(address) and Path(address).is_file()
        try:
            self.client = (Client(scheduler_file=str(address), timeout=connect_timeout) if by_file else
                           Client(address, timeout=connect_timeout))
        except (OSError, TimeoutError, ValueError, KeyError) as exc:
            raise InputError("command line", "--scheduler", f"cannot connect to {address} ({exc})") from None
        self.executor = self.client.get_executor(pure=False)
        self.max_in_flight = None  # the scheduler queues; adaptive clusters grow and shrink
        self.description = f"Dask scheduler {address}"
        self.session = uuid.uuid4().hex[:8]
        from exo_mj.study import dask_worker

        with contextlib.suppress(Exception):  # warm-up only: a cluster that refuses plugins still runs the jobs
            self.client.register_plugin(dask_worker.WarmWorker(), name=dask_worker.NAME)

    def submit(self, fn, job, attempt=0):
        # a task named by its point and attempt (the dashboard shows which point runs where), never shared with
        # another submission; its arguments are the small Job alone
        return self.executor.submit(fn, job, key=f"exo-mj-{job.key}-{attempt}-{self.session}")

    @staticmethod
    def is_lost(exc):
        from distributed.scheduler import KilledWorker

        return isinstance(exc, (KilledWorker, cf.CancelledError))

    def restart(self):
        pass

    def abort(self):
        self.executor.shutdown(wait=False)  # cancels the futures; runs in flight finish and record themselves

    def close(self):
        with contextlib.suppress(Exception):
            self.executor.shutdown(wait=False)
        from exo_mj.study import dask_worker

        with contextlib.suppress(Exception):  # the workers' profilers run again
            self.client.unregister_worker_plugin(dask_worker.NAME)
        self.client.close()


class InProcess:
    """The calling process: each job runs at submit."""

    max_in_flight = 1
    description = "this process"

    def submit(self, fn, job, attempt=0):
        f = cf.Future()
        try:
            f.set_result(fn(job))
        except BaseException as exc:  # noqa: B036 - handed to the caller through the future
            f.set_exception(exc)
        return f

    @staticmethod
    def is_lost(exc):
        return False

    def restart(self):
        pass

    def abort(self):
        pass

    def close(self):
        pass


def default_workers():
    """Local workers when none are asked for: the usable cores."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def make_executor(workers=None, scheduler=None):
    """:class:`DaskScheduler` for an address, else :class:`LocalProcesses` (``workers``, default the cores);
    ``workers=0`` runs in this process."""
    from exo_mj.errors import InputError

    if scheduler:
        return DaskScheduler(scheduler)
    if workers is None:
        workers = default_workers()
    if workers < 0 or workers > 1024:
        raise InputError("command line", "--workers", f"{workers} out of range; allowed [0, 1024] (0: in this process)")
    return InProcess() if workers == 0 else LocalProcesses(workers)


# =============================================================================================================
# warm-up: fill numba's cache in a throwaway process
# =============================================================================================================
def kernel_variant(sc):
    """What decides which compiled kernels a run uses: body or prescribed, integrator, fidelity, coupling."""
    from exo_mj.modes import MODES

    kind = "body" if MODES[sc.mode].has_body else "prescribed"
    return f"{kind}-{sc.sim.integrator}-{sc.sim.fidelity}-{sc.sim.coupling}"


def _warm_main(args):
    """Entry of the warm-up process: args = [solve cache or "", scenario file, ...]; runs each for a few steps."""
    from exo_mj import runner, solve_cache
    from exo_mj import scenario as scn

    with solve_cache.directory(args[0] or None):
        for f in args[1:]:
            with contextlib.suppress(Exception):
                runner.simulate(scn.load(f), None)


def warm_up(jobs, progress=True):
    """Make sure numba's on-disk cache holds the kernels of ``jobs`` before any worker starts.

    A process that compiles a kernel itself gets results that differ at round-off (1e-15) from a process that
    loads the same kernel from numba's cache (observed on paper_standup; exo_mj/__init__.py keys the cache by
    the package's sources, so every edit makes it cold). Left alone, the workers that happen to compile would
    disagree with the others, and a study would depend on its worker count. So a throwaway process runs a
    few steps of each kernel variant first (:func:`kernel_variant`), and every worker loads the kernels from
    the cache. A marker file in the cache directory remembers each variant done. Dask workers on other machines
    share this only if they share the cache directory (``$NUMBA_CACHE_DIR``) and the CPU type."""
    import tempfile

    import numba

    import exo_mj  # noqa: F401  (sets numba.config.CACHE_DIR)
    from exo_mj import scenario as scn

    cache = Path(numba.config.CACHE_DIR)
    todo = {}
    for j in jobs:
        v = j.variant or kernel_variant(scn.validate(tomllib.loads(j.scenario_toml), j.source))
        if v not in todo and not (cache / f".exo_mj-warm-{v}").is_file():
            todo[v] = (j, scn.validate(tomllib.loads(j.scenario_toml), j.source))
    if not todo:
        return
    if progress:
        print(f"compiling the kernels once ({', '.join(todo)}; numba's cache) before the workers start",
              flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for v, (j, sc) in todo.items():
            f = Path(tmp) / f"{v}.toml"
            f.write_text(scn.dumps(sc.with_overrides(["duration=0.01", "sim.settle_time=0.0"])), encoding="utf-8")
            files.append(str(f))
        env = dict(os.environ, **{k: "1" for k in THREAD_ENV})
        res = subprocess.run([sys.executable, "-c", "import sys; from exo_mj.study.engine import _warm_main; "
                              "_warm_main(sys.argv[1:])", next(iter(todo.values()))[0].solve_cache or "", *files],
                             env=env, capture_output=True, text=True, timeout=3600)
    if res.returncode == 0:
        cache.mkdir(parents=True, exist_ok=True)
        for v in todo:
            (cache / f".exo_mj-warm-{v}").write_text("warmed by exo_mj.study.engine.warm_up\n")


# =============================================================================================================
# progress
# =============================================================================================================
class PointsBar:
    """Points done / failed / estimated time left, on stderr: a tqdm bar on a terminal, else a line every 10 s
    (and the last)."""

    def __init__(self, label, total, enabled=True, stream=None):
        self.label, self.total, self.enabled = label, total, enabled and total > 0
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.done = self.failed = 0
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        if self.enabled and self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=label, unit="points", file=self.stream, ncols=100,
                            bar_format="{desc} {percentage:5.1f}%|{bar:30}| {n_fmt}/{total_fmt} points{postfix}, "
                                       "{remaining} left")

    def _left(self):
        el = time.perf_counter() - self.t0
        if not self.done:
            return "?"
        s = el / self.done * (self.total - self.done)
        return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"

    def update(self, failed):
        self.done += 1
        self.failed += bool(failed)
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.failed} failed", refresh=False)
            self.bar.update(1)
            return
        now = time.perf_counter()
        if now - self.last >= 10.0 or self.done == self.total:
            self.last = now
            self.stream.write(f"{self.label}: {self.done}/{self.total} points, {self.failed} failed, "
                              f"{self._left()} left\n")
            self.stream.flush()

    def close(self):
        if self.bar is not None:
            self.bar.close()


# =============================================================================================================
# the pool
# =============================================================================================================
class Pool:
    """Context manager around an executor (:func:`make_executor` arguments): :meth:`run` runs jobs."""

    def __init__(self, workers=None, scheduler=None):
        self.executor = make_executor(workers, scheduler)
        self.description = self.executor.description

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is not None:  # Ctrl-C (or an error) outside run(): stop the workers now, do not wait for them
            self.executor.abort()
        self.executor.close()

    def run(self, jobs, label="runs", progress=True, on_record=None):
        """Run ``jobs`` (duplicate keys once). Returns (records: key -> record, interrupted: bool); the records of
        jobs that did not finish have status "interrupted" or "lost". ``on_record(job, record)`` is called in
        this process as each job ends. Ctrl-C stops at once: the runs in flight are lost, nothing else."""
        todo = list({j.key: j for j in jobs}.values())
        queue = list(reversed(todo))
        records, tries, pending = {}, {}, {}
        bar = PointsBar(label, len(todo), progress)
        ex = self.executor
        interrupted = False

        def fill():
            while queue and (ex.max_in_flight is None or len(pending) < ex.max_in_flight):
                job = queue.pop()
                pending[ex.submit(run_job, job, tries.get(job.key, 0))] = job

        def finish(job, rec):
            records[job.key] = rec
            if rec["status"] == "interrupted":  # Ctrl-C reached the run itself (in this process)
                raise KeyboardInterrupt
            bar.update(rec["status"] != "ok")
            if on_record is not None:
                on_record(job, rec)

        try:
            if not isinstance(ex, InProcess) and todo:
                warm_up(todo, progress)  # may compile for minutes: Ctrl-C there is an interrupted study too
            fill()
            while pending:
                done, _ = cf.wait(list(pending), timeout=1.0, return_when=cf.FIRST_COMPLETED)
                broken = False
                for f in done:
                    job = pending.pop(f)
                    try:
                        finish(job, f.result())
                    except Exception as exc:
                        if not ex.is_lost(exc):
                            finish(job, _record(job, "failed", f"{type(exc).__name__}: {exc}"))
                            continue
                        broken = True
                        tries[job.key] = tries.get(job.key, 0) + 1
                        if tries[job.key] >= MAX_TRIES:
                            finish(job, _record(job, "lost", f"its worker died {MAX_TRIES} times ({exc})"))
                        else:
                            queue.append(job)
                if broken and isinstance(ex, LocalProcesses):
                    for f, job in pending.items():  # every other job of a broken pool fails too: run it again
                        f.cancel()
                        queue.append(job)
                    pending.clear()
                    ex.restart()
                fill()
        except KeyboardInterrupt:
            interrupted = True
            ex.abort()
            for job in list(pending.values()) + queue:
                records.setdefault(job.key, _record(job, "interrupted", "interrupted (Ctrl-C)"))
        finally:
            bar.close()
        return records, interrupted


def _record(job, status, reason):
    return {"key": job.key, "label": job.label, "status": status, "reason": reason, "has_bundle": False,
            "wall_time_s": None}
