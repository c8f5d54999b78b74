"""What a ``capaman reproduce`` run holds and writes: its settings, what each case and each row
of the calibrated table made, a case's entry in ``reproduce.json``, and the estimated time of
each job, by which the pool orders them."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NotRequired, TypedDict

from .optima import peak_acceleration

REPOSITORY = Path(__file__).resolve().parent.parent
REST_METHODS = ("slsqp", "cmaes")  # optimised again with zero end accelerations
PAPER_PROBLEM = {"mode": "none"}  # optimize.limits overrides: angle bounds only, the paper's eq. 13
CASE_STEPS = (
    "rest-accel replay",
    "replay",
    "slsqp without limits",
    "video",
    "figures",
)  # after the optimisers, per case

# Estimated seconds of one job on one CPU, from the timings of `capaman reproduce --quick` (load
# about 1); the pool starts the waiting job of the longest chain first, so only their order
# matters. A case's runs carry the video and figures that wait for them (AFTER_CASE).
SECONDS = {"video": 9.0, "figures": 5.0, "timescale": 0.1, "ga": 3.0, "slsqp": 12.0, "slsqp without limits": 1.5}
CMAES_SECONDS = 1e-3  # per evaluation of its budget
FRONT_SECONDS = 3.0  # per duration of a front
AFTER_CASE = SECONDS["video"] + SECONDS["figures"]


def run_seconds(method: str, budget: int | None, limits: str | None) -> float:
    """The estimated seconds of one run of ``method`` with ``budget`` evaluations under the
    limits mode ``limits`` (None: the robot's limits; ``"none"``: the paper's problem)."""
    if method == "cmaes":
        return CMAES_SECONDS * (budget or 20_000)
    if method == "slsqp" and limits == "none":
        return SECONDS["slsqp without limits"]
    return SECONDS[method]


def run_label(case, method: str, paper: bool, kwargs: dict) -> str:
    """What the progress calls a run of ``method`` on ``case`` (``run_method``'s ``kwargs``)."""
    words = [f"{case.name} {method}"]
    if kwargs.get("rest", "velocity") != "velocity":
        words.append(f"rest {kwargs['rest']}")
    if kwargs.get("seeding"):
        words.append(f"{kwargs['seeding']}-seeded")
    if kwargs.get("seed"):
        words.append(f"seed {kwargs['seed']}")
    if paper:
        words.append("paper calibration")
    elif kwargs.get("limits", {}).get("mode") == "none":
        words.append("without the robot's limits")
    return ", ".join(words)


class Settings(TypedDict):
    """The budgets of a run (``capaman.reproduce.FULL`` or ``QUICK``)."""

    budgets: dict[str, int | None]  # per method, in evaluations (None: the method's own)
    pareto_durations: tuple[float, ...]  # s, the fronts' fixed durations
    nsga_generations: int
    video_size: tuple[int, int]  # pixels, width and height
    ga_seeds: int  # the calibrated table's GA over seeds 0 .. ga_seeds - 1
    ga_initial_seeds: NotRequired[int]  # and seeded with the initial trajectory (default none)


@dataclass
class CaseRuns:
    """What one case of the run made: the pool's keys of its runs, its runs by method (and with
    zero end accelerations, and SLSQP's without the limits), the optimum of each set that was
    validated, their verdicts, the log and the replays behind it, its video and figures, and the
    wall times (s) of its steps."""

    keys: dict[str, tuple] = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    rest_runs: dict = field(default_factory=dict)
    best: Any = None
    rest_best: Any = None
    unlimited: Any = None
    verdict: Any = None
    rest_verdict: Any = None
    replays: Any = None
    log_path: Path | None = None
    video: dict | None = None
    figures: dict[str, Path] = field(default_factory=dict)
    timings: dict[str, float | None] = field(default_factory=dict)


@dataclass
class TableRow:
    """What one case of the calibrated table made: the pool's keys of its runs (by method, the
    GA's other seeds, the GA seeded with the initial trajectory), its runs by method, its
    validated optimum and that optimum's verdict."""

    keys: dict[str, tuple] = field(default_factory=dict)
    seed_keys: list[tuple] = field(default_factory=list)
    initial_keys: list[tuple] = field(default_factory=list)
    runs: dict = field(default_factory=dict)
    best: Any = None
    verdict: Any = None


def shown_path(path: Path, out: Path) -> str:
    """``path`` as the report names it: relative to the repository if inside it, else relative to
    the output folder (never an absolute path of this machine)."""
    path = Path(path).resolve()
    try:
        return path.relative_to(REPOSITORY).as_posix()
    except ValueError:
        return Path(os.path.relpath(path, out.resolve())).as_posix()


def case_entry(case, made: CaseRuns, out: Path, result_file) -> dict:
    """A case's entry in the data: what ``made`` holds, its files named relative to ``out``
    (``result_file(case, method, rest=..., limits=...)``: a run's results/ path)."""
    best, rest_best, unlimited = made.best, made.rest_best, made.unlimited
    assert made.log_path is not None and made.video is not None
    return {
        "name": case.name,
        "best_method": best.method,
        "objective": {m: r.objective for m, r in made.runs.items()},
        "T": best.T,
        "energy": best.energy,
        "E0": best.E0,
        "T0": best.T0,
        "validation": made.verdict.to_json(),
        "peak_torque": max(best.peak_torque),
        "log": made.log_path.relative_to(out).as_posix(),
        "log_bytes": made.log_path.stat().st_size,
        "video": Path(made.video["path"]).relative_to(out).as_posix(),
        **{f"video_{k}": made.video[k] for k in ("frames", "seconds", "speed", "fps")},
        "figures": {k: v.relative_to(out).as_posix() for k, v in made.figures.items()},
        "results": {m: result_file(case, m) for m in made.runs},
        "wall_time": {**{m: r.wall_time for m, r in made.runs.items()}, **made.timings},
        "n_points": best.n_points,
        "peak_acceleration": peak_acceleration(best.trajectory),
        "limits": best.settings.get("limits"),
        "without_limits": {
            "method": "slsqp",
            "objective": unlimited.objective,
            "T": unlimited.T,
            "peak_acceleration": peak_acceleration(unlimited.trajectory),
            "peak_torque": max(unlimited.peak_torque),
            "result": result_file(case, "slsqp", limits="none"),
            "wall_time": unlimited.wall_time,
        },
        "rest_accel": {
            "best_method": rest_best.method,
            "objective": {m: r.objective for m, r in made.rest_runs.items()},
            "T": rest_best.T,
            "energy": rest_best.energy,
            "peak_torque": max(rest_best.peak_torque),
            "n_points": rest_best.n_points,
            "validation": made.rest_verdict.to_json(),
            "results": {m: result_file(case, m, "accel") for m in made.rest_runs},
            "wall_time": {m: r.wall_time for m, r in made.rest_runs.items()},
        },
    }
