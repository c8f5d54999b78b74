"""The energy-time Pareto front that the paper only samples with two weight pairs.

* epsilon-constraint (:func:`epsilon_constraint`): the minimum energy at each duration of a grid,
  shortest first. At each, the duration gene is held at T / T0 and SciPy's SLSQP moves the shape
  genes of an N_p = 8 spline (``REDUCED_POINTS``), minimising the penalised objective of
  :meth:`~optimize.tracker.Tracker.penalised_f` (the robot's limits and the angle bounds
  penalised) with central-difference gradients (one batch of 2n + 1 evaluations,
  :func:`~optimize.methods.finite_difference_gradient`) and the angle bounds also as linear
  inequality constraints, started from the previous duration's optimum; a result that is not
  feasible is replaced by that start. A budget is shared equally between the durations.
* NSGA-II (pymoo, :func:`nsga2`) on (E / E0, T / T0), the angle bounds and the robot's limits as
  its two constraints, its first population the initial trajectory time-scaled over the duration
  range and random candidates.
* the hypervolume of each front and of the time-scaling curve on the normalised objectives
  (E / E0, T / T0) with the fixed reference point ``REFERENCE_POINT`` = (2, 4): points beyond it
  do not count.

Every point of both fronts, the time-scaling curve and E0 are reported on the check grid, 20
times finer than the one the optimisers search on (``optimize.problem``, "The check grid"): on
its own grid the front's long-duration minima lie below the work against gravity, a strict lower
bound. The fronts' plot is ``validate.plots.plot_front``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from capaman_sim.cases import CASE_DIR
from capaman_sim.errors import CapamanError
from capaman_sim.trajectory import OPTIMISER_SAMPLES

from .ladder import REDUCED_POINTS
from .methods import check_seed, finite_difference_gradient, run_budget
from .problem import ParetoProblem, TrajectoryProblem
from .tracker import Tracker

REFERENCE_POINT = (2.0, 4.0)  # (E / E0, T / T0)
NSGA_POPULATION = 100
DEFAULT_DURATIONS = tuple(np.round(np.geomspace(0.15, 1.5, 16), 4))  # s


def hypervolume(points, reference=REFERENCE_POINT) -> float:
    """Area dominated by ``points`` (n, 2) and bounded by ``reference`` (pymoo's HV)."""
    from pymoo.indicators.hv import HV

    points = np.asarray(points, dtype=float)
    inside = np.all(points < np.asarray(reference), axis=1)
    if not np.any(inside):
        return 0.0
    return float(HV(ref_point=np.asarray(reference, dtype=float))(points[inside]))


class _DurationSpent(Exception):
    """Raised inside one duration's SLSQP when its share of the front's budget is spent."""


def front_minimum_budget(problem: TrajectoryProblem, durations) -> tuple[int, str]:
    """The least budget (evaluations per front) a front of ``problem`` over ``durations`` can
    keep, and what needs it: one NSGA-II generation, and one central-difference gradient of the
    shape genes at every duration of the epsilon-constraint front."""
    gradient = 2 * (problem.n_var - 1) + 1
    minimum = max(NSGA_POPULATION, len(durations) * gradient)
    return minimum, (
        f"one NSGA-II generation of {NSGA_POPULATION}, and one gradient ({gradient} evaluations) at each "
        f"of the {len(durations)} durations of the epsilon-constraint front"
    )


def epsilon_constraint(
    params,
    case,
    durations=DEFAULT_DURATIONS,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    n_points=REDUCED_POINTS,
    progress=None,
    budget=None,
    limits=None,
) -> dict:
    """Minimum energy at each fixed duration (s). Returns T, E (J) and E0 on the check grid
    (:meth:`~optimize.problem.TrajectoryProblem.checked`; ``search``: on the optimiser's grid),
    the genes and evaluations. ``budget``, if given, is the number of objective evaluations to
    spend over all durations, shared equally and kept (a duration's SLSQP stops where its share
    ends, with the best point it evaluated); otherwise each duration's SLSQP runs up to 200
    iterations. ``progress(done, total, text)``, if given, is called as each duration starts."""
    durations = np.asarray(sorted(durations), dtype=float)
    bounds = (min(durations.min(), case.T0) * 0.999, max(durations.max(), case.T0) * 1.001)
    problem = TrajectoryProblem(
        params,
        case,
        n_points=n_points,
        samples=samples,
        measure=measure,
        weights=(1.0, 0.0),
        T_bounds=bounds,
        limits=limits,
    )
    share = None if budget is None else _front_budget(problem, durations, budget) // len(durations)
    tracker = Tracker(problem, 10**9, f"pareto {case.name}")
    start = time.perf_counter()
    shape = problem.initial_x()[:-1]
    energies, genes = [], []
    for k, T in enumerate(durations):
        if progress is not None:
            progress(k, len(durations), f"duration {k + 1} of {len(durations)}, T = {T:g} s")
        candidate, energy = _minimum_at_duration(tracker, shape, T / problem.T0, share)
        shape = candidate[:-1]
        energies.append(energy)
        genes.append(candidate.tolist())
    checked = problem.checked()  # every point scored again, E0 too, on the check grid
    return {
        "T": durations.tolist(),
        "E": checked.evaluate(np.array(genes)).energy.tolist(),
        "genes": genes,
        "evaluations": tracker.evaluations,
        "wall_time": time.perf_counter() - start,
        "E0": checked.E0,
        "T0": problem.T0,
        "n_points": n_points,
        "samples": checked.samples,
        "search": {"samples": problem.samples, "E": energies, "E0": problem.E0},
    }


def _minimum_at_duration(tracker: Tracker, shape, ratio: float, share: int | None) -> tuple[np.ndarray, float]:
    """One point of the epsilon-constraint front: SLSQP on the shape genes of ``tracker``'s
    problem from ``shape``, the duration gene held at ``ratio`` (T / T0), spending at most
    ``share`` evaluations (None: up to 200 iterations). Returns the genes (shape and ratio) and
    their energy (J) on the optimiser's grid; a result that is not feasible gives way to the
    start ``shape``."""
    problem = tracker.problem
    G, g = problem.linear_bound_constraints()
    # one SLSQP iteration costs a gradient: 2 n + 1 evaluations of the n shape genes
    iterations = 200 if share is None else share // (2 * len(shape) + 1)
    spent, best = tracker.evaluations, {"f": np.inf, "shape": shape}

    def energy_at_fixed_duration(shapes):
        if share is not None and tracker.evaluations + len(shapes) > spent + share:
            raise _DurationSpent
        f = tracker.penalised_f(np.column_stack([shapes, np.full(len(shapes), ratio)]))
        i = int(np.argmin(f))
        if f[i] < best["f"]:
            best.update(f=f[i], shape=shapes[i].copy())
        return f

    constraint = {"type": "ineq", "fun": lambda s: G[:, :-1] @ s + G[:, -1] * ratio + g, "jac": lambda s: G[:, :-1]}
    try:
        found = minimize(
            lambda s: finite_difference_gradient(energy_at_fixed_duration, s),
            shape,
            jac=True,
            method="SLSQP",
            bounds=list(zip(problem.xl[:-1], problem.xu[:-1], strict=True)),
            constraints=[constraint],
            options={"maxiter": iterations, "ftol": 1e-10},
        ).x
    except _DurationSpent:
        found = best["shape"]
    candidate = np.append(found, ratio)
    scores = problem.evaluate(candidate[None])
    if not scores.feasible[0]:  # keep the warm start rather than an infeasible point
        candidate = np.append(shape, ratio)
        scores = problem.evaluate(candidate[None])
    return candidate, float(scores.energy[0])


def _front_budget(problem: TrajectoryProblem, durations, budget) -> int:
    """``budget`` (evaluations per front) if a front of ``problem`` over ``durations`` can keep it
    (:func:`front_minimum_budget`), else one line stating the minimum."""
    minimum, needs = front_minimum_budget(problem, durations)
    return run_budget("pareto", budget, minimum, f"per front for {problem.case.name}, {needs}")


def nsga2(
    params,
    case,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    n_points=REDUCED_POINTS,
    pop_size=100,
    generations=100,
    seed=0,
    T_bounds=(0.1, 3.0),
    progress=None,
    limits=None,
) -> dict:
    """NSGA-II front on (E / E0, T / T0), its E and E0 reported on the check grid as
    :func:`epsilon_constraint`'s; the initial population holds the time-scaled initial
    trajectory over the duration range besides random candidates. ``progress(done, total,
    text)``, if given, is called after each generation."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.callback import Callback
    from pymoo.optimize import minimize as pymoo_minimize

    class Generations(Callback):
        def notify(self, algorithm):
            if progress is not None:
                progress(algorithm.n_iter, generations, f"NSGA-II generation {algorithm.n_iter} of {generations}")

    problem = TrajectoryProblem(
        params,
        case,
        n_points=n_points,
        samples=samples,
        measure=measure,
        weights=(1.0, 1.0),
        T_bounds=T_bounds,
        limits=limits,
    )
    rng = np.random.default_rng(seed)
    seeded = np.stack([problem.initial_x(T) for T in np.geomspace(T_bounds[0], T_bounds[1], pop_size // 2)])
    random = problem.xl + rng.random((pop_size - len(seeded), problem.n_var)) * (problem.xu - problem.xl)
    start = time.perf_counter()
    result = pymoo_minimize(
        ParetoProblem(problem),
        NSGA2(pop_size=pop_size, sampling=np.vstack([seeded, random])),
        ("n_gen", generations),
        seed=seed,
        verbose=False,
        callback=Generations(),
    )
    if result.F is None:  # pymoo's answer when no candidate met the constraint
        raise CapamanError(f"NSGA-II found no trajectory of {case.name} within its angle bounds")
    F, X = np.atleast_2d(result.F), np.atleast_2d(result.X)
    order = np.argsort(F[:, 1])
    checked = problem.checked()  # every point scored again, E0 too, on the check grid
    return {
        "E": checked.evaluate(X[order]).energy.tolist(),
        "T": (F[order, 1] * problem.T0).tolist(),
        "evaluations": int(result.algorithm.evaluator.n_eval),
        "wall_time": time.perf_counter() - start,
        "E0": checked.E0,
        "T0": problem.T0,
        "samples": checked.samples,
        "seed": seed,
        "pop_size": pop_size,
        "generations": generations,
        "search": {"samples": problem.samples, "E": (F[order, 0] * problem.E0).tolist(), "E0": problem.E0},
    }


def pareto_study(
    params,
    case,
    measure="absolute",
    samples=OPTIMISER_SAMPLES,
    seed=0,
    durations=DEFAULT_DURATIONS,
    progress=None,
    nsga_generations=100,
    budget=None,
    limits=None,
) -> dict:
    """Both fronts, their hypervolumes and the time-scaling curve of the initial trajectory.
    ``budget``, if given, is each front's number of objective evaluations, kept (NSGA-II: that
    many over its population of 100, so ``budget // 100`` generations instead of
    ``nsga_generations``), and at least :func:`front_minimum_budget`. ``progress(done, total,
    text)``, if given, follows the durations of the epsilon-constraint front and then the NSGA-II
    generations. ``limits`` (:func:`~optimize.limits.resolve_limits`: None for the model's and the
    case's) constrain both fronts: candidates beyond them are infeasible (the epsilon-constraint
    front's penalty, NSGA-II's constraint)."""
    seed = check_seed(seed)
    if budget is not None:  # both fronts keep it: refused at once if either cannot
        budget = _front_budget(
            TrajectoryProblem(
                params,
                case,
                n_points=REDUCED_POINTS,
                samples=samples,
                measure=measure,
                weights=(1.0, 0.0),
                limits=limits,
            ),
            durations,
            budget,
        )
    generations = nsga_generations if budget is None else budget // NSGA_POPULATION
    steps = len(durations) + generations
    report = None if progress is None else (lambda done, total, text: progress(done, steps, text))
    eps = epsilon_constraint(params, case, durations, measure, samples, progress=report, budget=budget, limits=limits)
    shifted = None if progress is None else (lambda done, total, text: progress(len(durations) + done, steps, text))
    front = nsga2(
        params,
        case,
        measure,
        samples,
        pop_size=NSGA_POPULATION,
        seed=seed,
        generations=generations,
        progress=shifted,
        limits=limits,
    )
    scaled, limits_document = _time_scaling(params, case, measure, samples, durations, limits)
    E0, T0 = eps["E0"], eps["T0"]

    def normalise(T, E) -> np.ndarray:
        return np.column_stack([np.asarray(E) / E0, np.asarray(T) / T0])

    return {
        "case": case.number,
        "case_key": case.key,
        "case_definition": case.to_dict(),
        "measure": measure,
        "E0": E0,
        "T0": T0,
        "reference_point": list(REFERENCE_POINT),
        "epsilon_constraint": eps,
        "nsga2": front,
        "limits": limits_document,
        "time_scaling": {"T": list(map(float, durations)), "E": scaled.tolist()},
        "hypervolume": {
            "epsilon_constraint": hypervolume(normalise(eps["T"], eps["E"])),
            "nsga2": hypervolume(normalise(front["T"], front["E"])),
            "time_scaling": hypervolume(normalise(durations, scaled)),
        },
    }


def _time_scaling(params, case, measure, samples, durations, limits) -> tuple[np.ndarray, dict]:
    """The energies (J, on the check grid) of the case's initial trajectory time-scaled to each
    of ``durations`` (s), and the limits (:meth:`~optimize.limits.Limits.to_json`) it is held to."""
    problem = TrajectoryProblem(
        params,
        case,
        samples=samples,
        measure=measure,
        weights=(1.0, 0.0),
        T_bounds=(min(durations) * 0.999, max(max(durations), case.T0) * 1.001),
        limits=limits,
    )
    scaled = problem.checked().evaluate(np.stack([problem.initial_x(T) for T in durations]))
    return scaled.energy, problem.limits.to_json()


PARTNER_CASES = {1: 4, 4: 1, 2: 5, 5: 2}  # the same motion with the other weight pair


def front_marks(params, case, study: dict, ours) -> dict:
    """Points to mark on the front plot, {label: (T s, E J)}: the initial trajectory, our optimum
    for the case's weights, and the paper's optimum of this case and of its partner case (the same
    motion, other weights), placed at the paper's T_opt and at the paper's E_opt / E0 times our
    E0 of that case: the paper's joules are not ours (``docs/cases.md``)."""
    measure = study["measure"]
    marks = {
        f"initial trajectory (T0 = {case.T0:g} s)": (case.T0, study["E0"]),
        f"our optimum, K1/K2 = {case.weights[0]:g}/{case.weights[1]:g} (slsqp)": (ours.T, ours.energy[measure]),
    }
    from capaman_sim.cases import load_case
    from capaman_sim.evaluation import initial_energy

    # the paper's case of this number and its partner, for the paper's own cases only: a case
    # file's number says nothing of its motion
    partners = (
        [load_case(PARTNER_CASES[case.number])]
        if case.source and Path(case.source).parent == CASE_DIR and case.number in PARTNER_CASES
        else []
    )
    for other in [case] + partners:
        paper = other.paper_optimum
        if paper is None:
            continue
        E0 = (
            study["E0"]
            if other is case
            else initial_energy(params, other, study["epsilon_constraint"]["samples"], measure)
        )
        marks[f"paper, {other.name} (K1/K2 = {other.weights[0]:g}/{other.weights[1]:g}): T_opt, E_opt/E0 x our E0"] = (
            paper["T_opt"],
            paper["E_opt"] / paper["E0"] * E0,
        )
    return marks
