"""One ``capaman reproduce``: the run object that holds its settings, its pool, its output folder
and its results, with one method per step (the optimisations, each case's validation, video and
figures, the fronts, the calibrated table, the report)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NotRequired, TypedDict

from capaman_sim.calibration import calibrated_parameters
from capaman_sim.calibration_report import calibration_report
from capaman_sim.fileio import atomic_write, check_writable_dir, write_json
from capaman_sim.model import custom_model
from capaman_sim.recording.logs import replay_log
from capaman_sim.recording.portable_model import portable_mjcf
from capaman_sim.simulation.replay import ReplaySettings, replay_trajectory
from capaman_sim.versions import versions
from optimize.methods import DEFAULT_BUDGETS, run_method
from optimize.pareto import front_marks, pareto_study, plot_front
from optimize.report import comparison_lines
from optimize.results import result_name
from validate.verdict import judge

from .calibrated_table import add_conclusions, ga_statistics, method_summary, paper_row, paper_table_cases
from .calibration_markdown import paper_table_lines
from .optima import bounds_problem, front_cases, peak_acceleration, validated_optimum, within_limits
from .pool import figures_job, machine_facts, render_job
from .report_markdown import report_markdown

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
    """What one case of the run made: its runs by method (and with zero end accelerations), the
    optimum of each that was validated, their verdicts, the log and the replays behind it."""

    runs: dict = field(default_factory=dict)
    rest_runs: dict = field(default_factory=dict)
    best: Any = None
    rest_best: Any = None
    verdict: Any = None
    rest_verdict: Any = None
    replays: Any = None
    log_path: Path | None = None
    unlimited: Any = None
    timings: dict[str, float | None] = field(default_factory=dict)


def shown_path(path: Path, out: Path) -> str:
    """``path`` as the report names it: relative to the repository if inside it, else relative to
    the output folder (never an absolute path of this machine)."""
    path = Path(path).resolve()
    try:
        return path.relative_to(REPOSITORY).as_posix()
    except ValueError:
        return Path(os.path.relpath(path, out.resolve())).as_posix()


class ReproduceRun:
    """The pipeline of :func:`capaman.reproduce.reproduce` into the folder ``out`` (its stage) for
    ``cases`` on the model file ``model_path`` under ``calibration``, with the budgets of
    ``settings``, its independent jobs on ``pool``. ``progress(done, total, text)``, if given, is
    called as each step starts. :meth:`run` runs it all and returns the report's data."""

    def __init__(self, out: Path, settings: Settings, model_path: Path, calibration: str, cases: list, **options):
        quick, self.progress, self.pool = options["quick"], options.get("progress"), options["pool"]
        self.out, self.settings, self.model_path = out, settings, model_path
        self.folders = {name: out / name for name in ("results", "logs", "videos", "figures")}
        for folder in self.folders.values():
            check_writable_dir(folder)
        self.model, self.params, self.record = calibrated_parameters(model_path, calibration)
        self.model_xml, self.model_assets = portable_mjcf(model_path, self.record)  # the logs': this very model
        self.model_setting = custom_model(model_path)
        self.start = time.perf_counter()
        self.cases, self.fronts = cases, front_cases(cases)
        self.table_cases = paper_table_cases(cases)
        self.steps = (
            len(cases) * (len(settings["budgets"]) + len(REST_METHODS) + len(CASE_STEPS))
            + len(self.fronts)
            + len(self.table_cases) * (len(settings["budgets"]) + 2)
        )
        self.done = 0
        self.data: dict[str, Any] = {
            "quick": quick,
            "cases": {},
            "fronts": {},
            "versions": versions(),
            "machine": machine_facts(),
            "settings": {
                "budgets": settings["budgets"],
                "model": shown_path(model_path, out),
                "calibration": self.record.to_json(),
                "timestep": float(self.model.opt.timestep),
                "energy_measure": "absolute",
                "seed": 0,
            },
        }
        self.results: list[dict] = []  # every run of the main table, as JSON, for its comparison
        self.slsqp_runs: dict[str, Any] = {}  # case key: its SLSQP run, read again by its front
        self.fine_grid: dict[str, bool] = {}  # run: whether it keeps its angle bounds on the finer grid
        self.verdicts: dict[str, Any] = {}  # validated optimum: its Verdict
        self.replay_settings = ReplaySettings()
        self.paper_model, self.paper_params, self.paper_record = calibrated_parameters(model_path, "paper")

    def run(self) -> dict:
        """Every step, the report written; the report's data (``all_passed`` inside)."""
        self.submit_optimisations()
        for case in self.cases:
            self.reproduce_case(case)
        for case in self.fronts:
            self.trace_front(case)
        self.data["comparison"] = comparison_lines(self.results, self.cases)
        # the calibrated table is the paper's problem (no limits): its runs are its own, never this run's
        self.data["paper_calibration"] = self.calibrated_table()
        self.collect_media()
        return self.write_report()

    def step(self, text: str) -> None:
        """Show that the step ``text`` starts."""
        if self.progress is not None:
            self.progress(self.done, self.steps, text)
        self.done += 1

    def result_file(self, case, method: str, rest: str = "velocity", calibration=None, limits=None) -> str:
        """The results/ path of a run, named by what made it (:func:`optimize.results.result_name`)."""
        budget = self.settings["budgets"][method]
        return "results/" + result_name(
            case,
            method,
            0,
            {
                "rest": rest,
                "budget": None if budget in (None, DEFAULT_BUDGETS[method]) else budget,
                "model": self.model_setting,
                "calibration": calibration or self.record.name,
                "limits_label": limits,
            },
        )

    def bounds_hold(self, result, case) -> bool:
        """Whether an optimum keeps the case's angle bounds on the finer grid (the reason added
        to ``data["problems"]`` when not)."""
        problem = bounds_problem(result, case)
        if problem is not None:
            self.data.setdefault("problems", []).append(problem)
        return problem is None

    def submit_optimisations(self) -> None:
        """Every optimisation run of the reproduction, started ahead in the order the pipeline needs them."""
        budgets, pool = self.settings["budgets"], self.pool
        for case in self.cases:
            for method, budget in budgets.items():
                pool.run((case.key, method), method, self.params, case, seed=0, budget=budget, calibration=self.record)
            for method in REST_METHODS:
                pool.run(
                    (case.key, method, "accel"),
                    method,
                    self.params,
                    case,
                    seed=0,
                    budget=budgets[method],
                    rest="accel",
                    calibration=self.record,
                )
        paper = {"limits": PAPER_PROBLEM}  # the paper's problem (no limits): never this run's own optima
        for case in self.table_cases:
            for method, budget in budgets.items():
                key = ("paper", case.key, method)
                pool.run(
                    key, method, self.paper_params, case, seed=0, budget=budget, calibration=self.paper_record, **paper
                )
            for seed in range(1, int(self.settings["ga_seeds"])):
                pool.run(
                    ("paper", case.key, "ga", seed),
                    "ga",
                    self.paper_params,
                    case,
                    seed=seed,
                    budget=budgets["ga"],
                    **paper,
                )
            for seed in range(int(self.settings.get("ga_initial_seeds", 0))):
                pool.run(
                    ("paper", case.key, "ga initial", seed),
                    "ga",
                    self.paper_params,
                    case,
                    seed=seed,
                    budget=budgets["ga"],
                    seeding="initial",
                    **paper,
                )

    def reproduce_case(self, case) -> None:
        """One case: its optimisers' results, its validated optima replayed and judged, the paper's
        problem without the limits, its video and figures started; its entry in the data."""
        made = CaseRuns()
        self.collect_runs(case, made)
        self.validate_case(case, made)
        self.step(f"{case.name} slsqp without the robot's limits (the paper's problem)")
        made.unlimited = run_method(
            "slsqp",
            self.params,
            case,
            seed=0,
            budget=self.settings["budgets"]["slsqp"],
            calibration=self.record,
            limits=PAPER_PROBLEM,
        )
        made.unlimited.save(self.out / self.result_file(case, "slsqp", limits="none"))
        figures = self.submit_media(case, made)
        self.data["cases"][case.key] = self.case_entry(case, made, figures)

    def collect_runs(self, case, made: CaseRuns) -> None:
        """A case's runs (each method, and with zero end accelerations) saved and checked on the
        finer grid, and the optimum of each set that is validated."""
        n, key = case.name, case.key
        for method in self.settings["budgets"]:
            self.step(f"{n} {method}")
            result = made.runs[method] = self.pool.result((key, method))
            result.save(self.out / self.result_file(case, method))
            if method == "slsqp":
                self.slsqp_runs[key] = result
            self.fine_grid[f"{n}/{method}"] = self.bounds_hold(result, case)
            self.results.append(result.to_json())
        made.best = validated_optimum(made.runs)
        for method in REST_METHODS:
            self.step(f"{n} {method}, rest accel")
            result = made.rest_runs[method] = self.pool.result((key, method, "accel"))
            result.save(self.out / self.result_file(case, method, "accel"))
            self.fine_grid[f"{n}/{method}/rest accel"] = self.bounds_hold(result, case)
        made.rest_best = validated_optimum(made.rest_runs)

    def validate_case(self, case, made: CaseRuns) -> None:
        """The rest-accel optimum replayed and judged; the validated optimum replayed into its
        MCAP log and judged (its wall time in ``made.timings``)."""
        n, key, best = case.name, case.key, made.best
        self.step(f"{n} replay of the rest-accel {made.rest_best.method} optimum, validation")
        rest_replays = replay_trajectory(self.model, self.params, made.rest_best.trajectory, self.replay_settings)
        made.rest_verdict = self.verdicts[f"{key}_restaccel"] = judge(rest_replays, self.model_path)
        self.step(f"{n} replay of the {best.method} optimum, validation, MCAP log")
        clock = time.perf_counter()
        made.log_path = self.folders["logs"] / f"{key}.mcap"
        log = replay_log(
            made.log_path,
            self.model,
            self.model_xml,
            best.trajectory,
            self.replay_settings,
            key,
            best.method,
            self.result_file(case, best.method),
            self.model_assets,
            self.record,
        )
        made.replays = replay_trajectory(
            self.model, self.params, best.trajectory, self.replay_settings, recorder=log.recording
        )
        made.verdict = self.verdicts[key] = judge(made.replays, self.model_path)
        made.timings["replay_and_validation"] = time.perf_counter() - clock

    def submit_media(self, case, made: CaseRuns) -> dict[str, Path]:
        """A case's video and figures started on the pool (their times filled in by
        :meth:`collect_media`); the figures' paths."""
        n, key, best = case.name, case.key, made.best
        self.step(f"{n} video")
        self.pool.call(
            ("video", key),
            render_job,
            self.model,
            made.replays.feedback.t,
            made.replays.feedback.qpos,
            self.folders["videos"] / f"{key}.mp4",
            self.settings["video_size"],
            f"{case.name}, {best.method} optimum",
        )
        made.timings["video"] = None
        self.step(f"{n} figures")
        figures = {name: self.folders["figures"] / f"{key}_{name}.png" for name in ("angles", "path", "torque")}
        shown = {
            "initial": case.initial_trajectory(),
            f"optimum ({best.method})": best.trajectory,
            "paper's GA": made.runs["ga"].trajectory,
            f"rest accel ({made.rest_best.method})": made.rest_best.trajectory,
        }
        start_window = made.verdict.figures["start_window"]
        title = f"{n} ({best.method} optimum)"
        self.pool.call(
            ("figures", key), figures_job, figures, case, shown, self.params, title, made.replays, start_window
        )
        made.timings["figures"] = None
        return figures

    def case_entry(self, case, made: CaseRuns, figures: dict[str, Path]) -> dict:
        """The case's entry in the data (its video's, filled in by :meth:`collect_media`)."""
        best, rest_best, unlimited, runs, rest_runs = (
            made.best,
            made.rest_best,
            made.unlimited,
            made.runs,
            made.rest_runs,
        )
        assert made.log_path is not None
        return {
            "name": case.name,
            "best_method": best.method,
            "objective": {m: r.objective for m, r in runs.items()},
            "T": best.T,
            "energy": best.energy,
            "E0": best.E0,
            "T0": best.T0,
            "validation": made.verdict.to_json(),
            "peak_torque": max(best.peak_torque),
            "log": made.log_path.relative_to(self.out).as_posix(),
            "log_bytes": made.log_path.stat().st_size,
            **dict.fromkeys(("video", "video_frames", "video_seconds", "video_speed", "video_fps")),
            "figures": {k: v.relative_to(self.out).as_posix() for k, v in figures.items()},
            "results": {m: self.result_file(case, m) for m in runs},
            "wall_time": {**{m: r.wall_time for m, r in runs.items()}, **made.timings},
            "n_points": best.n_points,
            "peak_acceleration": peak_acceleration(best.trajectory),
            "limits": best.settings.get("limits"),
            "without_limits": {
                "method": "slsqp",
                "objective": unlimited.objective,
                "T": unlimited.T,
                "peak_acceleration": peak_acceleration(unlimited.trajectory),
                "peak_torque": max(unlimited.peak_torque),
                "result": self.result_file(case, "slsqp", limits="none"),
            },
            "rest_accel": {
                "best_method": rest_best.method,
                "objective": {m: r.objective for m, r in rest_runs.items()},
                "T": rest_best.T,
                "energy": rest_best.energy,
                "peak_torque": max(rest_best.peak_torque),
                "n_points": rest_best.n_points,
                "validation": made.rest_verdict.to_json(),
                "results": {m: self.result_file(case, m, "accel") for m in rest_runs},
                "wall_time": {m: r.wall_time for m, r in rest_runs.items()},
            },
        }

    def trace_front(self, case) -> None:
        """The energy-time front of ``case``'s motion, plotted with its own SLSQP optimum marked."""
        self.step(f"energy-time front of {case.name}")
        clock = time.perf_counter()
        settings = self.settings
        study = pareto_study(
            self.params, case, durations=settings["pareto_durations"], nsga_generations=settings["nsga_generations"]
        )
        ours = self.slsqp_runs[case.key]  # SLSQP is deterministic: the case's own run, not a second one
        figure = self.folders["figures"] / f"pareto_{case.key}.png"
        plot_front(figure, study, case, front_marks(self.params, case, study, ours))
        self.data["fronts"][case.key] = {
            "name": case.name,
            "hypervolume": study["hypervolume"],
            "reference_point": study["reference_point"],
            "figure": figure.relative_to(self.out).as_posix(),
            "durations": len(settings["pareto_durations"]),
            "wall_time": time.perf_counter() - clock,
            "epsilon_constraint": {"T": study["epsilon_constraint"]["T"], "E": study["epsilon_constraint"]["E"]},
        }

    def calibrated_table(self) -> dict:
        """The paper's table on the ``paper`` calibration of the model file: every method of the
        budgets per case, the GA over ``ga_seeds`` seeds (and seeded with the initial trajectory),
        and each case's validated optimum (the best within the model's limits, since the table
        optimises the paper's problem) replayed and judged (its verdict in ``verdicts`` as
        ``<key>_calpaper``)."""
        nominal = calibrated_parameters(self.model_path, "nominal")[1]
        report = calibration_report(nominal, shown_path(self.model_path, self.out))
        seeds = int(self.settings["ga_seeds"])
        table = {"calibration": self.paper_record.to_json(), "report": report, "ga_seeds": seeds, "cases": {}}
        for case in self.table_cases:
            table["cases"][case.key] = self.table_case(case)
        add_conclusions(table)
        table["lines"] = paper_table_lines(table)
        return table

    def table_case(self, case) -> dict:
        """One case of the calibrated table: its row, its GA over the seeds, its validated optimum."""
        runs, files = {}, {}
        for method in self.settings["budgets"]:
            self.step(f"{case.name} {method}, paper calibration")
            runs[method] = self.pool.result(("paper", case.key, method))
            files[method] = self.result_file(case, method, calibration="paper", limits="none")
            runs[method].save(self.out / files[method])
            self.fine_grid[f"{case.name}/{method}/paper calibration"] = self.bounds_hold(runs[method], case)
        seeds = int(self.settings["ga_seeds"])
        self.step(f"{case.name} faithful GA over {seeds} seeds (and initial-seeded), paper calibration")
        ga = [runs["ga"]] + [self.pool.result(("paper", case.key, "ga", seed)) for seed in range(1, seeds)]
        # the alternative the paper may have used: the initial trajectory in the first population
        initial = range(int(self.settings.get("ga_initial_seeds", 0)))
        ga_initial = [self.pool.result(("paper", case.key, "ga initial", seed)) for seed in initial]
        best = validated_optimum(runs, within=lambda r: within_limits(self.paper_params, case, r))
        self.step(f"{case.name} replay of the validated calibrated optimum, validation")
        replays = replay_trajectory(self.paper_model, self.paper_params, best.trajectory, ReplaySettings())
        verdict = self.verdicts[f"{case.key}_calpaper"] = judge(replays, self.model_path)
        return {
            "name": case.name,
            "title": case.title,
            "paper": paper_row(case),
            "E0_paper_units": self.paper_record.unit_factor * runs["timescale"].E0,
            "methods": {m: method_summary(r) for m, r in runs.items()},
            "results": files,
            "ga_seeds": ga_statistics(ga, case),
            "ga_initial": ga_statistics(ga_initial, case),
            "best_method": best.method,
            "validation": verdict.to_json(),
            "n_points": best.n_points,
            "peak_acceleration": peak_acceleration(best.trajectory),
        }

    def collect_media(self) -> None:
        """The videos and figures, made meanwhile: their files and wall times into each case's entry."""
        for key, case in self.data["cases"].items():
            video, seconds = self.pool.result(("video", key))
            case.update(
                {
                    "video": Path(video["path"]).relative_to(self.out).as_posix(),
                    "video_frames": video["frames"],
                    "video_seconds": video["seconds"],
                    "video_speed": video["speed"],
                    "video_fps": video["fps"],
                }
            )
            case["wall_time"]["video"] = seconds
            case["wall_time"]["figures"] = self.pool.result(("figures", key))

    def write_report(self) -> dict:
        """``reproduce.json`` and ``report.md`` written; the data."""
        data = self.data
        data["bounds_on_finer_grid"] = self.fine_grid
        data["all_passed"] = all(v.all_passed for v in self.verdicts.values()) and all(self.fine_grid.values())
        data["wall_time"] = time.perf_counter() - self.start
        data["machine"]["load_average_at_end"] = machine_facts()["load_average_1_5_15_min"]
        write_json(self.out / "reproduce.json", data)  # NaN and infinities refused: JSON has neither
        atomic_write(self.out / "report.md", report_markdown(data, self.verdicts, self.out))
        if self.progress is not None:
            self.progress(self.steps, self.steps, "report written")
        return data
