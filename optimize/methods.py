"""Optimisers for eq. 13, all on the same model and scored on the same grid.

* ``timescale``: the baseline -- the initial trajectory's shape, only its duration T optimised;
* ``ga``: the paper's method, GAOT's real-coded GA (``optimize.gaot``), 200 x 200, N_p = 80; its
  budget is population x generations, GAOT's nominal count, of which only the individuals a
  generation changed are evaluated (``evaluations`` reports those);
* ``slsqp``: scipy's SLSQP on the full problem (N_p = 80) with exact gradients (reverse mode,
  ``optimize.gradients``), by the resolution ladder of ``optimize.ladder`` (rungs N_p = 8, or 10
  with ``rest="accel"``, then 20, then the 80 points), from the time-scaled initial trajectory,
  with the gene box as its only constraint (it implies the angle bounds: ``optimize.problem``);
* ``cmaes``: CMA-ES (the ``cma`` package) on a reduced parameterisation (N_p = 8: six free
  control points per independent leg, and T / T0; N_p = 10 with ``rest="accel"``, which pins
  three control points at each end instead of two, so that the genes are the same six), whole
  populations evaluated at once, the strong derivative-free reference.

Its results are also re-expressed with N_p = 80 (the reduced spline sampled at the 80 knots
and interpolated; with ``rest="accel"``, the N_p = 80 rest-accel spline closest to it on the time
grid) and scored again, reported under ``extra["recovered_n_points_80"]``. Every runner takes
``rest`` ("velocity", the paper's zero end rates, or "accel", zero end accelerations as well).
Every method returns an :class:`~optimize.results.OptimizationResult`; the same seed gives the
same result. Only the GA and CMA-ES draw random numbers (``optimize.SEEDED_METHODS``): time scaling
and SLSQP are deterministic, check the seed as the others do, and record none.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from capaman_sim.errors import CapamanError
from capaman_sim.limits import check_limit
from capaman_sim.trajectory import DEFAULT_POINTS, DEFAULT_REST, OPTIMISER_SAMPLES, CubicBSplineTrajectory

from . import METHODS
from .gaot import GaotGA
from .ladder import ITERATIONS, STAGE_EVALUATIONS, climb, reduced_points
from .problem import PENALTY, PymooProblem, TrajectoryProblem
from .results import OptimizationResult, make_result
from .tracker import Tracker

DEFAULT_BUDGETS = {"timescale": 400, "ga": 40_000, "slsqp": 20_000, "cmaes": 20_000}
GA_POPULATION = 200
GA_SEEDING = None  # the GA's first population by the problem (default_seeding)


def run_budget(method: str, budget, minimum: int, needs: str) -> int:
    """The evaluations a run of ``method`` may make: ``budget`` (its default when None), a whole
    number within the budget limit and at least the method's ``minimum``, else one line naming
    the minimum and what ``needs`` it. Every runner keeps to it: its ``evaluations`` never exceed
    the budget its result is named with."""
    if budget is None:
        budget = DEFAULT_BUDGETS[method]
    budget = check_limit("budget", budget, "the budget")
    if budget != int(budget):
        raise CapamanError(f"the budget must be a whole number of evaluations, got {budget:g}")
    if budget < minimum:
        raise CapamanError(
            f"a {method} budget of {int(budget)} evaluation{'s' * (budget != 1)} is below its minimum "
            f"of {minimum}: {needs}"
        )
    return int(budget)


def check_seed(seed) -> int:
    """A seed every method accepts: an integer in 0 .. 2^32 - 1 (one line otherwise)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise CapamanError(f"the seed must be an integer in 0..{2**32 - 1}, got {seed!r}")
    return int(check_limit("seed", int(seed), "the seed"))


def _problem(params, case, n_points, weights, measure, samples, T_bounds, rest=DEFAULT_REST, limits=None):
    kwargs = {} if T_bounds is None else {"T_bounds": T_bounds}
    return TrajectoryProblem(
        params,
        case,
        n_points=n_points,
        samples=samples,
        measure=measure,
        weights=weights,
        rest=rest,
        limits=limits,
        **kwargs,
    )


SCAN_DURATIONS = 64  # the time scaling's batch scan over the duration bounds
BRENT_EVALUATIONS = 2  # scipy's bounded Brent evaluates f twice even with maxiter = 1
TIME_SCALING_EVALUATIONS = SCAN_DURATIONS + BRENT_EVALUATIONS
TIME_SCALING_NEEDS = (
    f"the time scaling's scan of {SCAN_DURATIONS} durations and {BRENT_EVALUATIONS} steps of Brent's method"
)


def cmaes_population(n_var: int) -> int:
    """cma's default population size for ``n_var`` genes, made explicit."""
    return 4 + int(3 * np.log(n_var))


def minimum_budget(method: str, n_var: int | None = None, pop_size: int = GA_POPULATION) -> tuple[int, str]:
    """The fewest evaluations a run of ``method`` can keep to, and what needs them. ``n_var``,
    the genes of the run's problem, sizes CMA-ES's population (needed for ``cmaes`` only)."""
    if method == "timescale":
        return TIME_SCALING_EVALUATIONS, TIME_SCALING_NEEDS
    if method == "ga":
        return pop_size, f"one generation of {pop_size} (the GA's budget is population x generations)"
    if method == "slsqp":
        return TIME_SCALING_EVALUATIONS + STAGE_EVALUATIONS, f"{TIME_SCALING_NEEDS}, then one SLSQP step and its score"
    if method == "cmaes":
        if n_var is None:
            raise ValueError("the minimum budget of cmaes needs n_var, the genes of the run's problem")
        popsize = cmaes_population(n_var)
        return TIME_SCALING_EVALUATIONS + popsize, f"{TIME_SCALING_NEEDS}, then one population of {popsize}"
    raise CapamanError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")


def check_budget(method: str, params, case, budget, rest: str = DEFAULT_REST) -> int:
    """:func:`run_budget` of a run of ``method`` on ``case`` with its default settings, before
    it starts: a sweep checks every job's budget this way before running any."""
    n_var = (
        TrajectoryProblem(params, case, n_points=reduced_points(rest), rest=rest).n_var if method == "cmaes" else None
    )
    return run_budget(method, budget, *minimum_budget(method, n_var))


def time_scaling(problem: TrajectoryProblem, tracker: Tracker, reserve: int = 0) -> float:
    """Best duration (s) for the initial shape: a batch scan over the duration bounds, refined by
    bounded Brent iterations within the tracker's budget less ``reserve`` evaluations (kept for
    what follows; the budget must hold :data:`TIME_SCALING_EVALUATIONS` + ``reserve``)."""
    lo, hi = problem.T_bounds
    grid = np.geomspace(lo, hi, SCAN_DURATIONS)
    genes = np.stack([problem.initial_x(T) for T in grid])
    f = tracker.penalised_f(genes)
    i = int(np.argmin(f))
    bracket = (grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)])
    remaining = max(tracker.budget - tracker.evaluations - reserve, BRENT_EVALUATIONS)
    found = minimize_scalar(
        lambda T: float(tracker.penalised_f(problem.initial_x(T)[None])[0]),
        bounds=bracket,
        method="bounded",
        options={"maxiter": remaining, "xatol": 1e-6},
    )
    return float(found.x) if found.fun <= f[i] else float(grid[i])


def run_timescale(
    params,
    case,
    weights=None,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    budget=None,
    seed=0,
    progress=None,
    T_bounds=None,
    rest=DEFAULT_REST,
    limits=None,
):
    """The initial shape with its duration optimised. Deterministic: ``seed`` is checked like every
    method's but changes nothing, and the result records none."""
    check_seed(seed)
    problem = _problem(params, case, DEFAULT_POINTS, weights, measure, samples, T_bounds, rest, limits)
    budget = run_budget("timescale", budget, *minimum_budget("timescale"))
    tracker = Tracker(problem, budget, f"timescale {case.name}", progress)
    T = time_scaling(problem, tracker)
    return make_result(
        problem,
        "timescale",
        problem.initial_x(T),
        None,
        tracker.evaluations,
        tracker.wall(),
        tracker.history,
        {"budget": tracker.budget},
    )


def default_seeding(limits) -> str:
    """The GA's first population when none is asked for: "uniform", GAOT's own draw in the gene
    box, on a problem without the servo bound (the paper's, ``--limits none``); "initial", the
    case's initial trajectory among the individuals, under it. A control polygon drawn uniformly
    steps its acceleration and jerk at every knot, and a uniform start then finds no motion the
    servo follows: on case 1 the best of a 40,000-evaluation run still exceeded the bound 5.9
    times its scale, so the run had no result."""
    bounded = limits.servo_active or bool(np.isfinite(limits.accel)) or bool(np.isfinite(limits.jerk))
    return "initial" if bounded else "uniform"


def run_ga(
    params,
    case,
    weights=None,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    budget=None,
    seed=0,
    progress=None,
    T_bounds=None,
    pop_size=GA_POPULATION,
    rest=DEFAULT_REST,
    seeding=GA_SEEDING,
    limits=None,
):
    """GAOT's GA (``optimize.gaot``), ``budget // pop_size`` generations (GAOT's maxGen) of
    ``pop_size``. ``seeding``: "uniform", GAOT's initial population, or "initial", the case's
    initial trajectory as one of its individuals; None: :func:`default_seeding` of the problem's
    limits. The result's ``extra["operators"]`` counts each
    operator's applications and the individuals it changed."""
    from pymoo.core.callback import Callback
    from pymoo.optimize import minimize as pymoo_minimize

    from .gaot import SEEDINGS

    seed = check_seed(seed)
    if seeding is not None and seeding not in SEEDINGS:
        raise CapamanError(f"unknown GA seeding '{seeding}' (choose from {', '.join(SEEDINGS)})")
    budget = run_budget("ga", budget, *minimum_budget("ga", pop_size=pop_size))
    generations = budget // pop_size
    problem = _problem(params, case, DEFAULT_POINTS, weights, measure, samples, T_bounds, rest, limits)
    if seeding is None:
        seeding = default_seeding(problem.limits)
    tracker = Tracker(problem, budget, f"ga {case.name}", None)
    start = time.perf_counter()

    class Progress(Callback):
        def notify(self, algorithm):
            best = float(algorithm.best_f)
            tracker.history.append([algorithm.evaluator.n_eval, best, round(time.perf_counter() - start, 4)])
            if progress is not None and (algorithm.n_iter % 10 == 0 or algorithm.n_iter == generations):
                progress(
                    f"ga {case.name}: generation {algorithm.n_iter}/{generations}, "
                    f"{algorithm.evaluator.n_eval} evaluations, best f = {best:.6f} on the {problem.samples} "
                    f"samples searched; changed/applied: {algorithm.progress_counts()}"
                )

    algorithm = GaotGA(pop_size=pop_size, n_gen=generations, initial=problem.initial_x(), seeding=seeding)
    result = pymoo_minimize(
        PymooProblem(problem, PENALTY), algorithm, ("n_gen", generations), seed=seed, callback=Progress(), verbose=False
    )
    algorithm = result.algorithm  # minimize() ran on a copy
    counts = algorithm.operator_counts()
    return make_result(
        problem,
        "ga",
        algorithm.best_x,
        seed,
        algorithm.evaluator.n_eval,
        time.perf_counter() - start,
        tracker.history,
        {
            "population": pop_size,
            "generations": generations,
            "budget": budget,
            "seeding": seeding,
            "evaluated": "only the individuals a generation changed (GAOT's ga.m)",
            "selection": "normalised geometric, q = 0.08",
            "crossovers": "arithmetic 2, heuristic 2 (3 retries), simple 2",
            "mutations": "boundary 4, multi-non-uniform 6, non-uniform 4, uniform 4 (b = 3)",
            "elitism": "the best of each population replaces the worst of the next",
            "penalty_per_rad": PENALTY,
        },
        {
            "operators": counts["operators"],
            "gaot_evaluations": counts["gaot_evaluations"],
            "generations_run": counts["generations"],
        },
    )


def finite_difference_gradient(function, x, step: float = 1e-6):
    """``function`` (a batch of points (B, n) -> values (B,)) at ``x`` (n,) and its gradient by
    central differences, the 2n perturbed points evaluated as one batch."""
    n = len(x)
    f = function(np.vstack([x, x + step * np.eye(n), x - step * np.eye(n)]))
    return f[0], (f[1 : n + 1] - f[n + 1 :]) / (2 * step)


def _recover_full(problem_reduced: TrajectoryProblem, x, params, case, weights, measure, samples, T_bounds):
    """The reduced optimum with N_p = 80 (sampled at the 80 knots and interpolated, or under
    rest accel the closest N_p = 80 rest-accel spline on the grid) and its scores on the check grid."""
    trajectory = problem_reduced.decode(x)
    T = float(trajectory.duration)
    problem = _problem(
        params, case, DEFAULT_POINTS, weights, measure, samples, T_bounds, problem_reduced.rest, problem_reduced.limits
    )
    if problem.rest == "accel":
        genes = problem.closest_x(trajectory)
    else:
        knots = np.linspace(0.0, T, DEFAULT_POINTS)
        genes = problem.encode(CubicBSplineTrajectory.from_points(trajectory(knots).T, T))
    checked = problem.checked()  # scored as results are, on the check grid
    scores = checked.evaluate(genes[None])

    def finite(value) -> float | None:  # strict JSON: no inf or NaN
        return float(value) if np.isfinite(value) else None

    return {
        "n_points": DEFAULT_POINTS,
        "objective": finite(scores.objective[0]),
        "energy": finite(scores.energy[0]),
        "T": T,
        "bound_violation_rad": float(scores.violation[0]),
        "feasible": bool(scores.feasible[0]),
        "samples": checked.samples,
    }


def run_slsqp(
    params,
    case,
    weights=None,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    budget=None,
    seed=0,
    progress=None,
    T_bounds=None,
    n_points=None,
    rest=DEFAULT_REST,
    limits=None,
):
    """SLSQP by the ladder from the time-scaled initial trajectory. Deterministic: ``seed`` is
    checked like every method's but changes nothing, and the result records none."""
    from threadpoolctl import threadpool_limits

    from .gradients import ExactObjective

    check_seed(seed)
    budget = run_budget("slsqp", budget, *minimum_budget("slsqp"))
    problem = _problem(params, case, n_points or DEFAULT_POINTS, weights, measure, samples, T_bounds, rest, limits)
    tracker = Tracker(problem, budget, f"slsqp {case.name}", progress)
    setup = time.perf_counter()
    objective = ExactObjective(problem)
    objective(problem.initial_x())  # trace and compile, or load from the compilation cache
    setup = time.perf_counter() - setup
    tracker.start += setup  # the optimisation's wall time leaves out the one-off compilation
    # Every array here is small (at most 600 x 235): BLAS threads cost more than they give, and
    # several times more on a loaded machine (0.5 s a case becomes 3-4 s on two busy cores).
    with threadpool_limits(limits=1, user_api="blas"):
        T_start = time_scaling(problem, tracker, reserve=STAGE_EVALUATIONS)
        stages = climb(problem, objective, tracker, lambda rung: rung.initial_x(T_start), progress=progress)
    if tracker.best_x is None:
        raise CapamanError(f"slsqp found no feasible trajectory for {case.name}")
    extra = {
        "start": "time-scaled initial trajectory",
        "start_T": T_start,
        "stages": stages,
        "setup_seconds": round(setup, 3),
    }
    return make_result(
        problem,
        "slsqp",
        tracker.best_x,
        None,
        tracker.evaluations,
        tracker.wall(),
        tracker.history,
        {
            "budget": budget,
            "ladder_iterations": list(ITERATIONS),
            "gradient": "exact, reverse mode (JAX) of the one implementation; d|x|/dx = 1 at x = 0",
            "constraints": "the gene box, which implies the angle bounds on every time grid; the "
            "robot's limits (settings.limits) as smooth inequalities with exact "
            "Jacobians (optimize.gradients.LimitConstraints)",
        },
        extra,
    )


def run_cmaes(
    params,
    case,
    weights=None,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    budget=None,
    seed=0,
    progress=None,
    T_bounds=None,
    n_points=None,
    sigma0=0.1,
    rest=DEFAULT_REST,
    limits=None,
):
    import cma

    seed = check_seed(seed)
    problem = _problem(
        params, case, n_points or reduced_points(rest), weights, measure, samples, T_bounds, rest, limits
    )
    popsize = cmaes_population(problem.n_var)
    budget = run_budget("cmaes", budget, *minimum_budget("cmaes", problem.n_var))
    tracker = Tracker(problem, budget, f"cmaes {case.name}", progress)
    x0 = problem.initial_x(time_scaling(problem, tracker, reserve=popsize))
    # cma's own seeding goes through numpy's global generator (not thread-safe) and treats 0 as
    # "from the clock": its samples are drawn from a generator of this run instead
    rng = np.random.default_rng(seed)
    options = {
        "bounds": [list(problem.xl), list(problem.xu)],
        "seed": np.nan,
        "verbose": -9,
        "popsize": popsize,
        "randn": lambda *shape: rng.standard_normal(shape),
        "maxfevals": budget - tracker.evaluations,
        "tolfun": 1e-12,
        "tolx": 1e-10,
    }
    strategy = cma.CMAEvolutionStrategy(x0, sigma0, options)
    while not strategy.stop() and tracker.evaluations + popsize <= budget:  # whole populations within the budget
        candidates = np.array(strategy.ask())
        strategy.tell(list(candidates), tracker.penalised_f(candidates).tolist())
    if tracker.best_x is None:
        raise CapamanError(f"cmaes found no feasible trajectory for {case.name}")
    extra = {
        "stop": {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in strategy.stop().items()},
        "recovered_n_points_80": _recover_full(
            problem, tracker.best_x, params, case, weights, measure, samples, T_bounds
        ),
    }
    return make_result(
        problem,
        "cmaes",
        tracker.best_x,
        seed,
        tracker.evaluations,
        tracker.wall(),
        tracker.history,
        {"budget": budget, "sigma0": sigma0, "popsize": int(strategy.popsize)},
        extra,
    )


RUNNERS: dict[str, Callable[..., OptimizationResult]] = {
    "timescale": run_timescale,
    "ga": run_ga,
    "slsqp": run_slsqp,
    "cmaes": run_cmaes,
}


def run_method(method: str, params, case, seed: int = 0, calibration=None, **kwargs):
    """Run one optimiser by name (``METHODS``); the same ``seed`` (0 .. 2^32 - 1) gives the same
    result for every method (the deterministic ones ignore it). ``calibration``, the
    :class:`~capaman_sim.calibration.Calibration` that made ``params``, is recorded in the result's
    ``settings["calibration"]``."""
    if method not in RUNNERS:
        raise CapamanError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")
    result = RUNNERS[method](params, case, seed=check_seed(seed), **kwargs)
    if calibration is not None:
        result.settings["calibration"] = calibration.to_json()
    return result
