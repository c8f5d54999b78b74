"""The worker processes of ``capaman reproduce``: independent jobs (optimisation runs, videos,
figures: :mod:`capaman.jobs`) started ahead of need on a pool of spawned processes, one CPU each;
and the facts of the machine they run on, which the report gives beside every measured time.

Each job is a pure function of its arguments (seeded), so where it runs changes no result.
"""

from __future__ import annotations

import functools
import heapq
import multiprocessing
import os
import platform
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any


def _worker_start():
    """A worker leaves Ctrl-C to the main process, which stops the pool (no traceback per worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def usable_cpus() -> int:
    """The logical CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def pipeline_workers() -> int:
    """Worker processes for the independent runs: the CPUs this process may use (1: none), or
    ``CAPAMAN_WORKERS`` if it asks for fewer."""
    usable = usable_cpus()
    return max(1, min(usable, int(os.environ.get("CAPAMAN_WORKERS", usable))))


def machine_facts() -> dict:
    """What the measured times depend on: the CPU model, the logical CPUs (and those this
    process may use), the load average, the platform."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    return {
        "cpu_model": model or platform.processor() or "unknown",
        "logical_cpus": os.cpu_count(),
        "usable_cpus": usable_cpus(),
        "load_average_1_5_15_min": load,
        "platform": platform.platform(),
    }


class Ahead:
    """Independent jobs started ahead of need on a pool of ``workers`` spawned processes (spawn:
    a forked copy of a process with JAX loaded may deadlock) while the main process goes on; a
    job runs where it is, when asked for, with ``workers`` = 1. Each job is a pure function of its
    arguments (seeded), so where and when it runs changes no result.

    The pool is given one job per worker at a time, the waiting job of highest ``priority`` next
    (the main job gives each its estimated seconds plus those of the jobs that wait for it, so
    that the longest chains start first and the workers stay busy to the end). A job is asked for
    by its ``key``, as often as wanted; a key given twice is one job."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool: ProcessPoolExecutor | None = None
        if workers > 1:
            self.pool = ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
            )
        self.jobs: dict[Any, Future] = {}  # every job given, done or not
        self._calls: dict[Any, tuple[Callable, tuple]] = {}  # those not started yet
        self._waiting: list[tuple[float, int, Any]] = []  # heap of (-priority, order given, key)
        self._running = 0
        self._closed = False
        self._lock = threading.Lock()

    def run(self, key, method: str, params, case, priority: float = 0.0, **kwargs) -> None:
        """Start run ``key`` of ``method`` (:func:`~optimize.methods.run_method` arguments)."""
        from .jobs import run_job

        self.call(key, run_job, method, params, case, kwargs, priority=priority)

    def call(self, key, function: Callable, *args, priority: float = 0.0) -> None:
        """Start ``function(*args)``, a module-level function (a run, a video, figures)."""
        with self._lock:
            if key in self.jobs:
                return
            self.jobs[key] = Future()
            self._calls[key] = (function, args)
            heapq.heappush(self._waiting, (-priority, len(self.jobs), key))
        self._dispatch()

    def _dispatch(self, finished: Future | None = None) -> None:
        """Give the pool waiting jobs while a worker is free (called again as each job ends)."""
        if finished is not None:
            with self._lock:
                self._running -= 1
        if self.pool is None:
            return
        while True:
            with self._lock:
                if self._closed or self._running >= self.workers or not self._waiting:
                    return
                key = heapq.heappop(self._waiting)[2]
                function, args = self._calls.pop(key)
                self._running += 1
            mine = self.jobs[key]
            try:
                theirs = self.pool.submit(function, *args)
            except RuntimeError as exc:  # the pool was shut down meanwhile
                mine.set_exception(exc)
                return
            theirs.add_done_callback(functools.partial(_pass_on, mine))
            theirs.add_done_callback(self._dispatch)

    def done(self, key) -> bool:
        """Whether job ``key`` has ended (without a pool: whether it was run)."""
        return self.jobs[key].done()

    def result(self, key):
        """The job's result, waiting for it (or running it here)."""
        job = self.jobs[key]
        if self.pool is None and not job.done():
            function, args = self._calls.pop(key)
            try:
                job.set_result(function(*args))
            except BaseException as exc:
                job.set_exception(exc)
        return job.result()

    def ready(self, groups: dict, ended: Callable | None = None) -> Iterator:
        """Each name of ``groups`` ({name: [key, ...]}) once all its jobs have ended, as they end
        (without a pool: in their order, their jobs run as the caller asks for them);
        ``ended(key)``, if given, is called once per key as its job is seen to have ended."""
        left, seen = dict(groups), set()

        def note(keys):
            for key in keys:
                if key not in seen and self.done(key):
                    seen.add(key)
                    if ended is not None:
                        ended(key)

        while left:
            if self.pool is None:
                name = next(iter(left))
            else:
                note(k for keys in left.values() for k in keys)
                finished = [name for name, keys in left.items() if all(self.done(k) for k in keys)]
                if not finished:
                    pending = [self.jobs[k] for keys in left.values() for k in keys if not self.done(k)]
                    wait(pending, return_when=FIRST_COMPLETED)
                    continue
                name = finished[0]
            keys = left.pop(name)
            yield name
            note(keys)

    def close(self, failed: bool = False) -> None:
        """Stop the pool: after a failure (an error, Ctrl-C) without waiting for running jobs."""
        with self._lock:
            self._closed = True
            self._waiting.clear()
        if self.pool is None:
            return
        if failed:
            processes = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:  # the executor has no public way to stop a running job
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _pass_on(mine: Future, done: Future) -> None:
    """The outcome of the pool's future ``done`` given to the job's own future ``mine``."""
    if done.cancelled():
        mine.cancel()
    elif done.exception() is not None:
        mine.set_exception(done.exception())
    else:
        mine.set_result(done.result())
