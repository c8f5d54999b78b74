"""The jobs ``capaman reproduce`` gives its worker processes (:class:`capaman.pool.Ahead`): an
optimisation run, a video, a case's figures, a front's study and its figure. Each is a
module-level function of picklable arguments and returns what it made with its wall time."""

from __future__ import annotations

import time

from capaman_sim.recording.rendering import render_states
from optimize.methods import run_method
from optimize.pareto import front_marks, pareto_study
from validate.plots import plot_crank_angles, plot_front, plot_platform_path, plot_torques


def run_job(method, params, case, kwargs):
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


def front_job(params, case, durations, nsga_generations) -> tuple[dict, float]:
    """The energy-time study of ``case`` (:func:`optimize.pareto.pareto_study`) in a worker
    process, and its wall time (s)."""
    clock = time.perf_counter()
    study = pareto_study(params, case, durations=durations, nsga_generations=nsga_generations)
    return study, time.perf_counter() - clock


def front_figure_job(path, study, case, params, ours) -> float:
    """The figure of a front (:func:`optimize.pareto.plot_front`) with the case's own optimum
    ``ours`` marked, in a worker process; its wall time (s)."""
    clock = time.perf_counter()
    plot_front(path, study, case, front_marks(params, case, study, ours))
    return time.perf_counter() - clock
