"""The Dask worker plugin of the study engine (:class:`exo_mj.study.engine.DaskScheduler` registers it): a module
of its own because it imports ``distributed`` (optional), so that the plugin class is importable by name on the
workers."""

from __future__ import annotations

import asyncio
import time

from distributed import WorkerPlugin

NAME = "exo-mj-warm"


class WarmWorker(WorkerPlugin):
    """On each worker of the cluster, now and joining later: import the run's modules
    (:func:`exo_mj.study.engine._import_run_modules`, off the worker's event loop) and pause, until the study
    unregisters the plugin (teardown starts them again), the worker's periodic callbacks that take the GIL from the
    task thread many times a second and serve no task:

    * the statistical profiler (``profile``: every 10 ms, under the GIL, it walks the task thread's stack, ~15 % of
      these Python-heavy runs);
    * the event-loop health check (``tick``, ``distributed.admin.tick.interval`` = 20 ms, and its ``ticks`` cycle:
      a latency metric and an "event loop was unresponsive" log line): each wake-up takes the GIL from the task
      thread, which then sleeps until the event loop gives it back. On a shared machine a sleeping thread also loses
      its core. Measured on paper_standup, 3 s (0.5 s of wall per run), one Dask worker with one thread: the task
      thread blocked 84 times per run with it, 6 with it paused (a local worker: 6), and the worker's other threads
      used 0.037 s of CPU per run with it, 0.005 s without (benchmarks/README.md, "Dask workers").

    and slows the worker's memory monitor (``memory_monitor``, ``distributed.worker.memory.monitor-interval`` =
    100 ms: spilling and pausing, which a study's tasks, holding no data, need little) to once a second, the next
    largest source of those wake-ups (benchmarks/bench_dask_worker.py). Heartbeats, the system monitor, the nanny's
    memory monitor (which restarts a worker near its memory limit, in the nanny's own process) and the rest keep
    running."""

    idempotent = False
    PAUSED = ("profile", "profile-cycle", "tick", "ticks")  # Worker.periodic_callbacks entries
    SLOWED = {"memory_monitor": 1000.0}  # Worker.periodic_callbacks entry -> its interval meanwhile, ms

    def __init__(self, paused=None, slowed=None):
        # instance attributes travel to the workers with the plugin (the benchmarks compare settings)
        self.paused = tuple(self.PAUSED if paused is None else paused)
        self.slowed = dict(self.SLOWED if slowed is None else slowed)
        self._intervals = {}

    async def setup(self, worker):
        from exo_mj.study.engine import _import_run_modules

        for name in self.paused:
            pc = worker.periodic_callbacks.get(name)
            if pc is not None:
                pc.stop()
        for name, ms in self.slowed.items():
            pc = worker.periodic_callbacks.get(name)
            if pc is not None and pc.callback_time < ms:  # tornado reads it at each scheduling
                self._intervals[name] = pc.callback_time
                pc.callback_time = ms
        await asyncio.get_running_loop().run_in_executor(None, _import_run_modules)

    def teardown(self, worker):
        # the health check starts afresh: else its first tick would time the whole pause and log it as an
        # unresponsive event loop (as Server.start_periodic_callbacks resets it)
        now = time.time()
        if hasattr(worker, "_last_tick"):
            worker._last_tick = worker._last_tick_cycle = now
            worker._last_tick_counter = getattr(worker, "_tick_counter", 0)
        for name in self.paused:
            pc = worker.periodic_callbacks.get(name)
            if pc is not None:
                pc.start()
        for name, ms in self._intervals.items():
            pc = worker.periodic_callbacks.get(name)
            if pc is not None:
                pc.callback_time = ms
