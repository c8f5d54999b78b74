"""Optimisation results: one JSON file per run, readable as a trajectory file.

Keys (README "Result files"): ``case`` (number or null), ``case_key`` (the case's stable name),
``case_definition`` (the whole case, as a case file's keys), ``method``, ``seed`` (null for the
deterministic methods, timescale and slsqp), ``weights`` [K1, K2], ``T`` (s),
``objective`` (f), ``energy`` (every measure, J; ``copper`` in N^2 m^2 s), ``energy_measure``,
``E0`` (J), ``T0`` (s) -- E, E0 and f on the check grid, 20 times finer than the optimiser's
(``settings.samples`` points; :meth:`~optimize.problem.TrajectoryProblem.checked`) --, ``search``
(``samples``, ``objective``, ``energy``, ``E0`` on the grid the optimiser searched on, and
``energy_error``, its E less the check grid's), ``n_points``, ``control_points`` (3 lists of N_p + 2, rad),
``rest`` (the end condition: "velocity", zero end rates, or "accel", zero end rates and
accelerations), ``peak_torque`` (N m per leg), ``evaluations``, ``wall_time`` (s), ``feasible``, ``settings``
(including ``samples``, the time grid E was computed on, ``search_samples``, the optimiser's, and
``calibration``, the model's calibration record, :mod:`capaman_sim.calibration`), ``versions`` and
``history`` (``[evaluations, best f on the optimiser's grid, wall seconds]`` rows), plus ``extra``
(method-specific numbers).

A result's file name (:func:`result_name`) holds the case key, the method, every setting that
changes the result and is not at its default, and the seed of a method that draws random numbers,
so that runs of one case with other settings never overwrite each other.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capaman_sim.errors import CapamanError
from capaman_sim.evaluation import evaluate_trajectory
from capaman_sim.fileio import atomic_write
from capaman_sim.trajectory import CubicBSplineTrajectory
from capaman_sim.versions import versions

from . import SEEDED_METHODS
from .limits import CHECK_TOLERANCE

# The settings that change a result, each with its part of a file name (None at its default). A
# setting at its default adds nothing, so the default run of a case keeps the plain name
# ``case1_slsqp.json``. A new option that changes results adds its line here, and its value
# reaches result_name through the job's settings (optimize.sweep.job_result_name).
NAME_PARTS = {
    "rest": lambda value, case: "restaccel" if value == "accel" else None,
    "weights": lambda value, case: (
        None
        if value is None or tuple(map(float, value)) == tuple(case.weights)
        else f"w{float(value[0]):g}-{float(value[1]):g}"
    ),
    "measure": lambda value, case: None if value in (None, "absolute") else f"E{value}",
    "budget": lambda value, case: None if value is None else f"budget{int(value)}",
    "samples": lambda value, case: None if value is None else f"samples{int(value)}",
    "model": lambda value, case: None if value is None else f"model-{Path(value).stem}",
    "calibration": lambda value, case: (
        None if _calibration_name(value) in (None, "nominal") else f"cal{_calibration_name(value)}"
    ),
    "seeding": lambda value, case: None if value in (None, "uniform") else f"gaseed{value}",  # the GA's only
    # optimize.limits.Limits.label: "none" (the paper's problem), "amax<deg/s^2>", "tau<N m>", ...
    "limits_label": lambda value, case: None if value is None else f"lim{value}",
}


def _calibration_name(value) -> str | None:
    """A calibration's name from its name or its record (``Calibration.to_json``)."""
    return value.get("name") if isinstance(value, dict) else value


def settings_suffix(case, settings: dict | None) -> str:
    """``_<part>`` for each setting of :data:`NAME_PARTS` in ``settings`` that is not at its
    default, in the table's order ('' when all are)."""
    parts = [part((settings or {}).get(name), case) for name, part in NAME_PARTS.items()]
    return "".join(f"_{text}" for text in parts if text)


def result_name(case, method: str, seed: int, settings: dict | None = None) -> str:
    """The file name of a result: ``<case key>_<method>``, the settings not at their default
    (:func:`settings_suffix`), and ``_seed<S>`` for a method a seed changes
    (:data:`~optimize.SEEDED_METHODS`), ``.json``: ``case1_slsqp.json``, ``case1_cmaes_seed0.json``,
    ``case4_slsqp_restaccel.json``, ``case1_timescale_w0-1_Ecopper_budget500.json``,
    ``case1_ga_calpaper_seed0.json``. A deterministic method's runs with other seeds are one
    result, so they share one name."""
    seed_part = f"_seed{seed}" if method in SEEDED_METHODS else ""
    return f"{case.key}_{method}{settings_suffix(case, settings)}{seed_part}.json"


@dataclass
class OptimizationResult:
    case: int | None  # the case's number (None for a case file without one)
    method: str
    seed: int | None  # None for a deterministic method (timescale, slsqp)
    weights: tuple
    T: float
    objective: float
    energy: dict
    energy_measure: str
    E0: float
    T0: float
    control_points: np.ndarray  # (3, N_p + 2) rad
    peak_torque: list
    evaluations: int
    wall_time: float
    feasible: bool
    settings: dict
    history: list
    versions: dict = field(default_factory=versions)
    extra: dict = field(default_factory=dict)
    rest: str = "velocity"
    case_key: str = ""
    case_definition: dict = field(default_factory=dict)  # the case file's keys (Case.to_dict)
    search: dict = field(default_factory=dict)  # f, E, E0 on the optimiser's own grid, and E's error there

    @property
    def trajectory(self) -> CubicBSplineTrajectory:
        return CubicBSplineTrajectory(self.control_points, self.T)

    @property
    def n_points(self) -> int:
        return self.control_points.shape[-1] - 2

    def to_json(self) -> dict:
        return {
            "case": self.case,
            "case_key": self.case_key,
            "case_definition": self.case_definition,
            "method": self.method,
            "seed": self.seed,
            "weights": list(self.weights),
            **self.trajectory.to_dict(),
            "rest": self.rest,
            "objective": self.objective,
            "energy": self.energy,
            "energy_measure": self.energy_measure,
            "E0": self.E0,
            "T0": self.T0,
            "peak_torque": self.peak_torque,
            "evaluations": self.evaluations,
            "wall_time": self.wall_time,
            "feasible": self.feasible,
            "settings": self.settings,
            "search": self.search,
            "versions": self.versions,
            "history": self.history,
            "extra": self.extra,
        }

    def save(self, path) -> Path:
        """Write the result JSON to ``path`` atomically (a previous file is never lost)."""
        return save_document(path, self.to_json())


def save_document(path, document: dict) -> Path:
    """Write a result document to ``path`` atomically (a ``path`` key, if any, is not saved). Strict
    JSON: a number that is not finite, which the package's own readers refuse, is one line naming
    where it is, and nothing is written."""
    document = {k: v for k, v in document.items() if k != "path"}
    try:
        text = json.dumps(document, indent=1, allow_nan=False)
    except ValueError:
        raise CapamanError(
            f"{path}: not written, the result holds a number that is not finite at {non_finite_key(document)}"
        ) from None
    return atomic_write(path, text)


def non_finite_key(value, where: str = "") -> str | None:
    """The first key path (``extra.stages[0].f``) of ``value`` that holds inf or NaN, or None."""
    if isinstance(value, float):
        return None if np.isfinite(value) else (where or "the top level")
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, (list, tuple)) else ()
    for key, item in items:
        found = non_finite_key(item, f"{where}[{key}]" if isinstance(key, int) else f"{where}.{key}".lstrip("."))
        if found:
            return found
    return None


def make_result(
    problem,
    method: str,
    x,
    seed,
    evaluations: int,
    wall_time: float,
    history: list,
    settings: dict,
    extra: dict | None = None,
) -> OptimizationResult:
    """Package the run whose best genes are ``x`` of ``problem``: E in every measure, E0 and f of
    eq. 13 on the problem's check grid (:meth:`~optimize.problem.TrajectoryProblem.checked`, 20
    times finer than the grid the optimiser searched on), with the optimiser's own numbers under
    ``search``. A trajectory that leaves the angle bounds on either grid, or whose f is not finite,
    is no result (one line)."""
    x = np.asarray(x, dtype=float)
    checked = problem.checked()
    scores, check = problem.evaluate(x[None]), checked.evaluate(x[None])
    _check_scores(problem, checked, scores, check, f"{problem.case.name} {method}")
    trajectory = problem.decode(x)
    evaluation = evaluate_trajectory(problem.params, trajectory, checked.samples)
    settings = dict(
        settings,
        samples=checked.samples,
        search_samples=problem.samples,
        n_points=problem.n_points,
        T_bounds=list(problem.T_bounds),
        energy_measure=problem.measure,
        rest=problem.rest,
        limits=problem.limits.to_json(),
        limits_label=problem.limits.label,
        limit_excess_check_grid=float(check.limit_violation[0]),
    )
    search = {
        "samples": problem.samples,
        "objective": float(scores.objective[0]),
        "energy": float(scores.energy[0]),
        "E0": problem.E0,
        "energy_error": float(scores.energy[0]) - evaluation.energy[problem.measure],
    }
    return OptimizationResult(
        case=problem.case.number,
        method=method,
        seed=seed,
        weights=tuple(problem.weights),
        T=float(trajectory.duration),
        objective=float(check.f[0]),
        energy=evaluation.energy,
        energy_measure=problem.measure,
        E0=checked.E0,
        T0=problem.T0,
        control_points=trajectory.control_points,
        peak_torque=evaluation.peak_torque.tolist(),
        evaluations=int(evaluations),
        wall_time=float(wall_time),
        feasible=True,
        settings=settings,
        history=history,
        extra=extra or {},
        rest=problem.rest,
        case_key=problem.case.key,
        case_definition=problem.case.to_dict(),
        search=search,
    )


def _check_scores(problem, checked, scores, check, case_method: str) -> None:
    """Refuse, in one line naming ``case_method``, a best trajectory that is not feasible on the
    grid searched (``scores`` of ``problem``) or on the check grid (``check`` of ``checked``), or
    whose f is not finite."""
    for grid, on in ((problem, scores), (checked, check)):
        # the check grid may see a torque peak between the samples searched, by |tau''| dt^2 / 8
        # at most: up to CHECK_TOLERANCE of its scale is reported (settings.limit_excess_check_grid),
        # not refused
        allowed = CHECK_TOLERANCE if grid is checked and grid is not problem else 0.0
        if not (
            on.feasible[0]
            or (np.isfinite(on.energy[0]) and on.violation[0] <= 1e-12 and on.limit_violation[0] <= allowed)
        ):
            raise CapamanError(
                f"{case_method}: its best trajectory is not feasible on {grid.samples} samples "
                f"(E = {on.energy[0]:.6g}, bound violation {on.violation[0]:.3g} rad, limit "
                f"violation {on.limit_violation[0]:.3g} of the bound's scale): no result"
            )
    if not (np.isfinite(check.f[0]) and np.isfinite(scores.objective[0])):
        raise CapamanError(
            f"{case_method}: f of eq. 13 = {check.f[0]} is not finite (weights K1 K2 = "
            f"{problem.weights[0]:g} {problem.weights[1]:g}): no result"
        )
