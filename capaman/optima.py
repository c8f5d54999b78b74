"""Which optimum ``capaman reproduce`` validates and what it says of each: the best of a case's
runs, whether one keeps the robot's limits or its angle bounds, its peak acceleration; and which
cases get a front."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from capaman_sim.errors import CapamanError
from capaman_sim.trajectory import OPTIMISER_SAMPLES, check_bounds

FINE_GRID_FACTOR = 10  # the bound check of an optimum: ten times the optimiser's samples (2,010 for 201)


def validated_optimum(runs: dict, within: Callable | None = None):
    """The optimum reproduce replays and cross-validates: the lowest f on the check grid among
    all the ``runs`` (every method, every basis). Under the robot's limits (``optimize.limits``,
    the default problem) every one of them is a motion the reference servo follows, so the best
    one is the one proved. ``within(result) -> bool``, if given, keeps only the runs it accepts
    (the calibrated table, which optimises the paper's problem without the limits, validates its
    best optimum within the model's limits). Raises :class:`CapamanError` if none is left."""
    candidates = [r for r in runs.values() if within is None or within(r)]
    if not candidates:
        raise CapamanError("no optimum lies within the robot's limits: nothing to validate")
    return min(candidates, key=lambda r: r.objective)


def within_limits(params, case, result) -> bool:
    """Whether ``result``'s trajectory keeps the model's limits (``optimize.limits``, the default
    problem) on its check grid."""
    from optimize.problem import TrajectoryProblem, checked_samples

    problem = TrajectoryProblem(
        params,
        case,
        n_points=result.n_points,
        rest=result.rest,
        samples=checked_samples(result.settings.get("search_samples", OPTIMISER_SAMPLES), result.n_points),
    )
    return bool(problem.evaluate(problem.encode(result.trajectory)[None]).feasible[0])


def peak_acceleration(trajectory) -> float:
    """The largest |alpha_ddot_k| (rad/s^2) of a trajectory: at its knots, where the piecewise-linear
    acceleration of a cubic B-spline peaks (the start step of a rest-to-rest spline included)."""
    from optimize.limits import knot_accelerations

    return float(np.max(np.abs(knot_accelerations(trajectory.control_points, trajectory.duration))))


def bounds_problem(result, case) -> str | None:
    """Why an optimum breaks the case's angle bounds on a grid :data:`FINE_GRID_FACTOR` times
    finer than the optimiser's (None: it keeps them)."""
    try:
        check_bounds(result.trajectory, case.lower, case.upper, FINE_GRID_FACTOR * result.settings["search_samples"])
    except CapamanError as exc:
        return f"{case.name} {result.method} (rest {result.rest}): {exc}"
    return None


def front_cases(cases) -> list:
    """One case per distinct motion (start and end angles), the first given: the paper's cases
    4 and 5 repeat 1 and 2 with other weights, so their fronts are those of 1 and 2."""
    chosen, motions = [], set()
    for case in cases:
        motion = (tuple(case.start.tolist()), tuple(case.end.tolist()))
        if motion not in motions:
            motions.add(motion)
            chosen.append(case)
    return chosen
