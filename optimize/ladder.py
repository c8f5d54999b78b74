"""SLSQP on the full N_p = 80 problem by a resolution ladder, with exact gradients.

SLSQP started on all the genes of the full problem needs hundreds of iterations to pass the reduced
basis's optimum, and near a kink of |tau alpha_dot| (``optimize.gradients``) a well-preconditioned
start can stop early at a point where f is not stationary (``docs/benchmarks.md`` gives the figures
behind this design). The ladder climbs instead: SLSQP in
nested subspaces of the N_p = 80 problem, coarse first,

    rung N_p = 8 (10 under rest accel)  ->  rung N_p = 20  ->  the N_p = 80 genes themselves.

A rung with N_p = m has genes y (its own free control points per leg group, and T / T0); its
spline on the time grid, fitted in least squares by the N_p = 80 spline, gives the full genes
x = M y + m0 (affine: :func:`lift_map`). Every rung therefore evaluates the one N_p = 80 objective
and its exact reverse-mode gradient (M^T grad f), compiled once. A rung's genes have their own box
as SLSQP's bounds; its result, lifted, is clipped to the full genes' box, inside which the angle
bounds hold on every time grid (:meth:`~optimize.problem.TrajectoryProblem.gene_map`); the last
stage has that box as SLSQP's bounds (holding each rung's lifted genes in the full box by linear
constraints instead gave the same f in more time). The coarse rungs take the big steps cheaply and
step over kinks, which the full genes then only refine.

Every stage is scored with the exact f of eq. 13 (numpy, the same implementation) and the best
point so far is kept: a stage can never make the result worse, and the objective reported is never
anything but the paper's. Iterations per stage: 60, 60 and 10 (SLSQP, ftol 1e-10); 60, 100 and
100 where one of the robot's limits binds at the stage's start.

The robot's limits (``optimize.limits``) are SLSQP's inequality constraints in every stage, on the
full genes (:class:`~optimize.gradients.LimitConstraints`, pulled back to a rung's genes by M), so
that only points within them are kept; their Jacobian is computed only at the points where SLSQP
asks for it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from .problem import TrajectoryProblem
from .tracker import FINITE_CAP, Tracker

REDUCED_POINTS = 8
MIDDLE_RUNG = 20  # N_p of the rung between the reduced basis and the full problem
# SLSQP iterations per stage: the rungs, then the full genes (20 there: f -1e-4, 20 % more time).
# Where the robot's limits bind, more: the rungs' lifted splines carry their jerk steps at their
# own few knots and the full genes do the smoothing under the servo bound (case 5 reaches f 0.4505
# with (60, 100, 40), 0.4487 with (60, 100, 100)); where none binds (the energy-only optimum at
# T = 3 s) more iterations only fit the 201-sample grid closer, 7e-5 J below the gravity floor
# on the check grid
ITERATIONS = (60, 60, 10)
BOUND_ITERATIONS = (60, 100, 100)  # where a limit binds at the stage's start (within BINDING of its bound)
BINDING = 0.05
FTOL = 1e-10
STAGE_EVALUATIONS = 2  # the least a stage spends: one objective call and the stage's score
REPAIR_STRETCH = np.geomspace(1e-8, 1e-2, 13)  # relative lengthenings of T tried on a stage's point beyond a limit


def reduced_points(rest: str) -> int:
    """N_p of the reduced parameterisation, the ladder's first rung (and CMA-ES's and the energy-
    time front's genes): six free control points per leg either way (``rest`` "velocity" pins two
    at each end, "accel" three)."""
    return REDUCED_POINTS + (2 if rest == "accel" else 0)


class BudgetExhausted(Exception):
    """Raised inside an SLSQP stage when the evaluation budget is spent."""


_LIFTS: dict = {}


def lift_map(coarse: TrajectoryProblem, full: TrajectoryProblem):
    """(M, m0): full genes x = M @ y + m0 for the genes y of the ``coarse`` problem (same case,
    grid and rest condition, fewer points): the coarse spline's angles on the time grid fitted
    in least squares by the full spline (normal equations: the B-spline Gram matrix is well
    conditioned), T / T0 carried over. It depends on the case's geometry only, not on the model:
    made once per case, rest condition, grid and N_p pair."""
    key = (
        full.case.fingerprint,
        tuple(map(tuple, full.groups)),
        full.rest,
        full.samples,
        coarse.n_points,
        full.n_points,
    )
    if key not in _LIFTS:

        def angles(problem):  # alpha on the grid is affine in the genes: columns and offset
            base = problem.angles_on_grid(np.zeros(problem.n_var))[0].ravel()
            return (problem.angles_on_grid(np.eye(problem.n_var)[:-1]).reshape(problem.n_var - 1, -1) - base).T, base

        A_full, a_full = angles(full)
        A_coarse, a_coarse = angles(coarse)
        rhs = A_full.T @ np.column_stack([A_coarse, a_coarse - a_full])
        solved = cho_solve(cho_factor(A_full.T @ A_full), rhs)
        M = np.zeros((full.n_var, coarse.n_var))
        M[:-1, :-1], M[-1, -1] = solved[:, :-1], 1.0
        _LIFTS[key] = (M, np.append(solved[:, -1], 0.0))
    return _LIFTS[key]


def _stage_function(objective, tracker: Tracker, M, m0, best: dict) -> Callable:
    """SLSQP's (f, gradient) of a stage's genes y: the full genes ``M @ y + m0`` (``M`` None: y
    are the full genes) scored by ``objective``, each call counted against ``tracker``'s budget
    (one evaluation stays for the stage's score: :class:`BudgetExhausted` before it), the stage's
    best valid point kept in ``best`` (keys f, y) for when the budget ends the stage."""

    def fun(y):
        if tracker.remaining() <= 1:
            raise BudgetExhausted
        tracker.spend(1)
        f, gradient, _, valid = objective(_lift(M, m0, y))
        if not valid:  # outside the workspace: the gradient is zero there
            return FINITE_CAP, np.zeros_like(y)
        if f < best["f"]:
            best.update(f=f, y=np.array(y, dtype=float))
        return f, gradient if M is None else M.T @ gradient

    return fun


def _limit_constraints(limits, M, m0) -> tuple:
    """SLSQP's inequality constraints of a stage's genes y: the robot's limits on the full genes
    ``M @ y + m0`` (:class:`~optimize.gradients.LimitConstraints`, g >= 0), none where no limit is
    active. SLSQP reads the values at every point it tries and the Jacobian only where it takes a
    step (about one point in four): the values come alone, the Jacobian (pulled back to y) only
    when asked for."""
    if not limits.active:
        return ()
    cache: dict = {}

    def jacobian(y):
        key = np.asarray(y, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            jac = limits(_lift(M, m0, y))[1]
            cache[key] = jac if M is None else jac @ M
        return cache[key]

    return ({"type": "ineq", "fun": lambda y: limits.values(_lift(M, m0, y)), "jac": jacobian},)


def _lift(M, m0, y):
    """The full genes of a stage's genes ``y`` (``M`` None: the stage is the full problem)."""
    return y if M is None else M @ y + m0


def _rung(problem: TrajectoryProblem, level: int) -> tuple[TrajectoryProblem, np.ndarray | None, np.ndarray | None]:
    """(the problem with N_p = ``level``, M, m0) of one stage: ``problem`` itself and no lift at
    its own N_p, else the coarser problem of the same case and settings and :func:`lift_map`."""
    if level == problem.n_points:
        return problem, None, None
    rung = TrajectoryProblem(
        problem.params,
        problem.case,
        n_points=level,
        samples=problem.samples,
        measure=problem.measure,
        weights=problem.weights,
        T_bounds=problem.T_bounds,
        rest=problem.rest,
        limits=problem.limits,
    )
    M, m0 = lift_map(rung, problem)
    return rung, M, m0


def _stage_counts(levels: tuple, iterations: tuple) -> list[tuple[int, int]]:
    """(SLSQP iterations, those where a limit binds) per stage: the rungs get the first counts, the
    full genes the last, which only refines a rung's point (a problem as coarse as the first rung
    has no rung below it and gets the first count)."""

    def per_stage(counts: tuple) -> tuple:
        return counts[: len(levels) - 1] + (counts[-1] if len(levels) > 1 else counts[0],)

    return list(zip(per_stage(iterations), per_stage(BOUND_ITERATIONS), strict=True))


def _run_stage(problem, rung, M, m0, y0, maxiter: int, objective, tracker: Tracker, limits) -> tuple:
    """One SLSQP stage from ``y0`` (clipped to the rung's box) within the budget; its result
    lifted, clipped to the full box and scored, and if it lies a hair beyond a limit, the same
    shape a little slower scored as well. Returns (SLSQP's message, iterations, f of the stage)."""
    y0 = np.clip(y0, rung.xl, rung.xu)
    best = {"f": np.inf, "y": y0}  # the stage's best valid point, kept if the budget ends it
    constraints = _limit_constraints(limits, M, m0)
    message, nit = "budget exhausted", 0
    try:
        found = minimize(
            _stage_function(objective, tracker, M, m0, best),
            y0,
            jac=True,
            method="SLSQP",
            bounds=list(zip(rung.xl, rung.xu, strict=True)),
            constraints=constraints,
            options={"maxiter": maxiter, "ftol": FTOL},
        )
        y, message, nit = found.x, str(found.message), int(found.nit)
    except BudgetExhausted:
        y = best["y"]
    x = np.clip(_lift(M, m0, y), problem.xl, problem.xu)
    f_stage = float(tracker.penalised_f(x[None])[0])
    if limits.active and tracker.remaining() >= len(REPAIR_STRETCH) and not problem.evaluate(x[None]).feasible[0]:
        # SLSQP ends within its own tolerance of the limits, a hair beyond some: the same shape
        # a little slower (every limit but the slider travel eases with T) is scored as well
        stretched = np.repeat(x[None], len(REPAIR_STRETCH), axis=0)
        stretched[:, -1] = np.minimum(stretched[:, -1] * (1 + REPAIR_STRETCH), problem.xu[-1])
        tracker.penalised_f(stretched)
    return message, nit, f_stage


def climb(problem: TrajectoryProblem, objective, tracker: Tracker, start_x_of, iterations=ITERATIONS, progress=None):
    """Run the ladder on ``problem`` (the full N_p) from the start ``start_x_of(rung_problem)``
    gives for the first rung; ``objective`` is an :class:`~optimize.gradients.ExactObjective`
    of ``problem``; ``tracker`` scores every stage exactly, keeps the best feasible point and
    counts evaluations against its budget; every rung holds the full genes to the robot's limits
    (:class:`~optimize.gradients.LimitConstraints`). Returns one record per stage (N_p,
    iterations, objective calls, f after it, seconds, SLSQP's message)."""
    from .gradients import LimitConstraints  # JAX: imported when SLSQP runs, not with the module

    limits = LimitConstraints(problem)
    candidates = (reduced_points(problem.rest), MIDDLE_RUNG, problem.n_points)
    levels = tuple(sorted({m for m in candidates if problem.pinned + 2 <= m <= problem.n_points}))
    stages: list[dict] = []
    x_current = None
    for level, (maxiter, bound_maxiter) in zip(levels, _stage_counts(levels, iterations), strict=True):
        if tracker.remaining() < STAGE_EVALUATIONS:
            break
        start, calls = time.perf_counter(), objective.calls
        rung, M, m0 = _rung(problem, level)
        if x_current is None:
            y0 = start_x_of(rung)
        elif M is None:
            y0 = x_current
        else:  # the best point so far, projected on this rung
            y0 = np.linalg.lstsq(M, x_current - m0, rcond=None)[0]
        binding = limits.active and np.min(limits.values(_lift(M, m0, np.clip(y0, rung.xl, rung.xu))), initial=np.inf)
        if limits.active and iterations == ITERATIONS and binding < BINDING:
            maxiter = bound_maxiter
        message, nit, f_stage = _run_stage(problem, rung, M, m0, y0, maxiter, objective, tracker, limits)
        if tracker.best_x is not None:
            x_current = tracker.best_x.copy()
        stages.append(
            {
                "n_points": level,
                "iterations": nit,
                "objective_calls": objective.calls - calls,
                "f": f_stage,
                "best_f": tracker.best_f,
                "seconds": round(time.perf_counter() - start, 4),
                "message": message,
            }
        )
        if progress is not None:
            progress(
                f"{tracker.label}: rung N_p = {level}, f = {tracker.best_f:.6f} on the {problem.samples} samples "
                "searched"
            )
        if tracker.exhausted:
            break
    return stages
