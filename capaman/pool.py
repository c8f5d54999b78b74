"""The worker processes of ``capaman reproduce``: independent jobs (optimisation runs, videos,
figures) started ahead of need on a pool of spawned processes, one CPU each; and the facts of the
machine they run on, which the report gives beside every measured time.

Each job is a pure function of its arguments (seeded), so where it runs changes no result.
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from capaman_sim.recording.rendering import render_states
from optimize.methods import run_method
from validate.figures import plot_crank_angles, plot_platform_path, plot_torques

IN_PROCESS = ("slsqp",)  # JAX-using runs stay in the main process (JAX and fork do not mix)


def _run_job(method, params, case, kwargs):
    """One optimisation run in a worker process, BLAS on one thread (each worker is one CPU's)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return run_method(method, params, case, **kwargs)


def render_job(model, t, qpos, path, size, label) -> tuple[dict, float]:
    """One video in a worker process: what :func:`render_states` wrote and its wall time (s)."""
    clock = time.perf_counter()
    video = render_states(model, t, qpos, path, size=size, label=label)
    return video, time.perf_counter() - clock


def figures_job(figures, case, shown, params, title, replays, start_window) -> float:
    """A case's three figures in a worker process; their wall time (s)."""
    clock = time.perf_counter()
    plot_crank_angles(figures["angles"], case, shown)
    plot_platform_path(figures["path"], params, case, shown)
    plot_torques(figures["torque"], title, replays, start_window)
    return time.perf_counter() - clock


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
    """Independent jobs started ahead of need: optimisation runs (every method but the
    JAX-using ones, :data:`IN_PROCESS`) and videos go to a pool of ``workers`` spawned processes
    (spawn: a forked copy of a process with JAX loaded may deadlock) while the main process goes
    on; a job runs where it is, when asked for, with ``workers`` = 1. Each job is a pure function
    of its arguments (seeded), so where it runs changes no result."""

    def __init__(self, workers: int):
        self.pool: ProcessPoolExecutor | None = None
        if workers > 1:
            self.pool = ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
            )
        self.jobs: dict[Any, Future | tuple[Callable, tuple]] = {}

    def run(self, key, method: str, params, case, **kwargs) -> None:
        """Start (or note) run ``key`` of ``method`` (:func:`~optimize.methods.run_method` arguments)."""
        if self.pool is not None and method not in IN_PROCESS:
            self.jobs[key] = self.pool.submit(_run_job, method, params, case, kwargs)
        else:
            self.jobs[key] = (_run_job, (method, params, case, kwargs))

    def call(self, key, function: Callable, *args) -> None:
        """Start (or note) ``function(*args)``, a module-level function (a video, figures)."""
        self.jobs[key] = self.pool.submit(function, *args) if self.pool is not None else (function, args)

    def result(self, key):
        """The job's result, waiting for it (or running it here)."""
        job = self.jobs.pop(key)
        if isinstance(job, Future):
            return job.result()
        function, args = job
        return function(*args)

    def close(self, failed: bool = False) -> None:
        """Stop the pool: after a failure (an error, Ctrl-C) without waiting for running jobs."""
        if self.pool is None:
            return
        if failed:
            processes = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:  # the executor has no public way to stop a running job
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)
