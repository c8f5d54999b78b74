"""One ``capaman reproduce``: the run object that holds its settings, its pool, its output folder
and its results, with one method per step (start every job; each case's results, validation,
video and figures; each front's figure; each row of the calibrated table; put the data together;
write the report)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from capaman_sim.calibration import calibrated_parameters
from capaman_sim.calibration_report import calibration_report
from capaman_sim.fileio import atomic_write, check_writable_dir, write_json
from capaman_sim.model import custom_model
from capaman_sim.recording.logs import replay_log
from capaman_sim.recording.portable_model import portable_mjcf
from capaman_sim.simulation.replay import replay_trajectory
from capaman_sim.simulation.settings import ReplaySettings
from capaman_sim.versions import versions
from optimize.methods import DEFAULT_BUDGETS
from optimize.report import comparison_lines
from optimize.results import result_name
from validate.verdict import judge

from .calibrated_table import add_conclusions, ga_statistics, method_summary, paper_row, paper_table_cases
from .calibration_markdown import paper_table_lines
from .jobs import figures_job, front_figure_job, front_job, render_job
from .optima import bounds_problem, front_cases, peak_acceleration, validated_optimum, within_limits
from .pool import machine_facts
from .report_markdown import report_markdown
from .run_data import (
    AFTER_CASE,
    CASE_STEPS,
    FRONT_SECONDS,
    PAPER_PROBLEM,
    REST_METHODS,
    SECONDS,
    CaseRuns,
    Settings,
    TableRow,
    case_entry,
    run_label,
    run_seconds,
    shown_path,
)


class ReproduceRun:
    """The pipeline of :func:`capaman.reproduce.reproduce` into the folder ``out`` (its stage) for
    ``cases`` on the model file ``model_path`` under ``calibration``, with the budgets of
    ``settings``, its jobs on ``pool`` (an :class:`~capaman.pool.Ahead`). ``progress(done, total,
    text)``, if given, is called as each step starts. :meth:`run` runs it all and returns the
    report's data.

    Every optimisation run and front is started at once, the longest chain first; each case, each
    row of the calibrated table and each front is taken up as its runs end, in whatever order
    they end, and the data are put together in the cases' order at the end, so that the order in
    which jobs end changes nothing in ``reproduce.json`` or the report."""

    def __init__(self, out: Path, settings: Settings, model_path: Path, calibration: str, cases: list, **options):
        quick, self.progress, self.pool = options["quick"], options.get("progress"), options["pool"]
        self.out, self.settings, self.model_path = out, settings, model_path
        self.folders = {name: out / name for name in ("results", "logs", "videos", "figures")}
        for folder in self.folders.values():
            check_writable_dir(folder)
        self.model, self.params, self.record = calibrated_parameters(model_path, calibration)
        # the logs' model: this very one, its portable form checked against it
        self.model_xml, self.model_assets = portable_mjcf(model_path, self.record, reference=self.model)
        self.model_setting = custom_model(model_path)
        self.paper_model, self.paper_params, self.paper_record = calibrated_parameters(model_path, "paper")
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
        self.labels: dict[tuple, str] = {}  # a job's key: what the progress calls it
        self.made: dict[str, CaseRuns] = {}  # case key: what the case made
        self.rows: dict[str, TableRow] = {}  # case key: its row of the calibrated table
        self.replay_settings = ReplaySettings()

    def run(self) -> dict:
        """Every step, the report written; the report's data (``all_passed`` inside)."""
        groups = self.submit_jobs()
        cases = {case.key: case for case in self.cases + self.table_cases}
        steps = {"case": self.reproduce_case, "table": self.table_case, "front": self.submit_front_figure}
        self.steps += len({key for keys in groups.values() for key in keys})  # and each job's end
        for kind, key in self.pool.ready(groups, ended=lambda key: self.step(f"{self.labels[key]}: done")):
            steps[kind](cases[key])
        self.collect_media()
        return self.write_report(self.put_together())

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

    def start_run(self, case, method: str, paper: bool = False, after: float = 0.0, **kwargs) -> tuple:
        """Start one optimisation run of ``case`` (:func:`~optimize.methods.run_method`'s keyword
        arguments; on the paper's calibration if ``paper``), ``after`` seconds of jobs waiting
        for it; its key, which names the run by all that makes it, so that a run asked for twice
        is made once."""
        params, record = (self.paper_params, self.paper_record) if paper else (self.params, self.record)
        calibration = kwargs.get("calibration")
        described = {**kwargs, "calibration": calibration.name if calibration is not None else None}
        key = ("run", record.name, case.fingerprint, method, repr(sorted(described.items())))
        self.labels[key] = run_label(case, method, paper, kwargs)
        limits = kwargs.get("limits", {}).get("mode")
        self.pool.run(
            key, method, params, case, priority=run_seconds(method, kwargs.get("budget"), limits) + after, **kwargs
        )
        return key

    def submit_jobs(self) -> dict:
        """Every optimisation run and every front's study started; the groups of jobs each step
        waits for (``("case" | "table" | "front", case key)``: the keys of its jobs)."""
        budgets, groups = self.settings["budgets"], {}
        for case in self.cases:  # their video and figures wait for them
            made = self.made[case.key] = CaseRuns()
            kwargs: dict[str, Any] = {"seed": 0, "calibration": self.record, "after": AFTER_CASE}
            for method, budget in budgets.items():
                made.keys[method] = self.start_run(case, method, budget=budget, **kwargs)
            for method in REST_METHODS:
                made.keys[f"{method} accel"] = self.start_run(
                    case, method, budget=budgets[method], rest="accel", **kwargs
                )
            made.keys["unlimited"] = self.start_run(
                case, "slsqp", budget=budgets["slsqp"], limits=PAPER_PROBLEM, **kwargs
            )
            groups[("case", case.key)] = list(made.keys.values())
        for case in self.fronts:
            durations = self.settings["pareto_durations"]
            key, priority = ("front", case.key), FRONT_SECONDS * len(durations)
            self.labels[key] = f"energy-time study of {case.name}"
            self.pool.call(
                key, front_job, self.params, case, durations, self.settings["nsga_generations"], priority=priority
            )
            groups[("front", case.key)] = [key, self.made[case.key].keys["slsqp"]]
        for case in self.table_cases:  # the paper's problem (no limits)
            row = self.rows[case.key] = TableRow()
            paper: dict[str, Any] = {"paper": True, "limits": PAPER_PROBLEM}
            for method, budget in budgets.items():
                row.keys[method] = self.start_run(
                    case, method, seed=0, budget=budget, calibration=self.paper_record, **paper
                )
            for seed in range(1, int(self.settings["ga_seeds"])):
                row.seed_keys.append(self.start_run(case, "ga", seed=seed, budget=budgets["ga"], **paper))
            for seed in range(int(self.settings.get("ga_initial_seeds", 0))):
                key = self.start_run(case, "ga", seed=seed, budget=budgets["ga"], seeding="initial", **paper)
                row.initial_keys.append(key)
            groups[("table", case.key)] = [*row.keys.values(), *row.seed_keys, *row.initial_keys]
        return groups

    def reproduce_case(self, case) -> None:
        """One case whose runs have ended: its results saved, its validated optima replayed and
        judged, its video and figures started."""
        made = self.made[case.key]
        for method in self.settings["budgets"]:
            self.step(f"{case.name} {method}")
            made.runs[method] = self.pool.result(made.keys[method])
            made.runs[method].save(self.out / self.result_file(case, method))
        made.best = validated_optimum(made.runs)
        for method in REST_METHODS:
            self.step(f"{case.name} {method}, rest accel")
            made.rest_runs[method] = self.pool.result(made.keys[f"{method} accel"])
            made.rest_runs[method].save(self.out / self.result_file(case, method, "accel"))
        made.rest_best = validated_optimum(made.rest_runs)
        self.validate_case(case, made)
        self.step(f"{case.name} slsqp without the robot's limits (the paper's problem)")
        made.unlimited = self.pool.result(made.keys["unlimited"])
        made.unlimited.save(self.out / self.result_file(case, "slsqp", limits="none"))
        self.submit_media(case, made)

    def validate_case(self, case, made: CaseRuns) -> None:
        """The rest-accel optimum replayed and judged; the validated optimum replayed into its
        MCAP log and judged (its wall time in ``made.timings``)."""
        n, key, best = case.name, case.key, made.best
        self.step(f"{n} replay of the rest-accel {made.rest_best.method} optimum, validation")
        rest_replays = replay_trajectory(self.model, self.params, made.rest_best.trajectory, self.replay_settings)
        made.rest_verdict = judge(rest_replays, self.model_path)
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
        made.verdict = judge(made.replays, self.model_path)
        made.timings["replay_and_validation"] = time.perf_counter() - clock

    def submit_media(self, case, made: CaseRuns) -> None:
        """A case's video and figures started (their times filled in by :meth:`collect_media`)."""
        n, key, best = case.name, case.key, made.best
        self.step(f"{n} video")
        feedback = made.replays.feedback
        path, label = self.folders["videos"] / f"{key}.mp4", f"{case.name}, {best.method} optimum"
        video = (self.model, feedback.t, feedback.qpos, path, self.settings["video_size"], label)
        self.pool.call(("video", key), render_job, *video, priority=SECONDS["video"])
        made.timings["video"] = None
        self.step(f"{n} figures")
        made.figures = {name: self.folders["figures"] / f"{key}_{name}.png" for name in ("angles", "path", "torque")}
        shown = {
            "initial": case.initial_trajectory(),
            f"optimum ({best.method})": best.trajectory,
            "paper's GA": made.runs["ga"].trajectory,
            f"rest accel ({made.rest_best.method})": made.rest_best.trajectory,
        }
        plots = (made.figures, case, shown, self.params, f"{n} ({best.method} optimum)", made.replays)
        self.pool.call(
            ("figures", key), figures_job, *plots, made.verdict.metrics["start_window"], priority=SECONDS["figures"]
        )
        made.timings["figures"] = None
        made.replays = None  # the figures job has them; they are not kept

    def submit_front_figure(self, case) -> None:
        """The energy-time front of ``case``'s motion, its study ended: its figure started, with
        the case's own SLSQP optimum marked (SLSQP is deterministic: the case's run, not a second one)."""
        self.step(f"energy-time front of {case.name}")
        ours = self.pool.result(self.made[case.key].keys["slsqp"])
        study, _ = self.pool.result(("front", case.key))
        figure = self.folders["figures"] / f"pareto_{case.key}.png"
        self.pool.call(
            ("front figure", case.key), front_figure_job, figure, study, case, self.params, ours, priority=1.0
        )

    def table_case(self, case) -> None:
        """One case of the calibrated table whose runs have ended: its results saved, and its
        validated optimum (the best within the model's limits, since the table optimises the
        paper's problem) replayed and judged."""
        row = self.rows[case.key]
        for method in self.settings["budgets"]:
            self.step(f"{case.name} {method}, paper calibration")
            row.runs[method] = self.pool.result(row.keys[method])
            row.runs[method].save(self.out / self.result_file(case, method, calibration="paper", limits="none"))
        self.step(
            f"{case.name} faithful GA over {self.settings['ga_seeds']} seeds (and initial-seeded), paper calibration"
        )
        best = row.best = validated_optimum(row.runs, within=lambda r: within_limits(self.paper_params, case, r))
        self.step(f"{case.name} replay of the validated calibrated optimum, validation")
        replays = replay_trajectory(self.paper_model, self.paper_params, best.trajectory, ReplaySettings())
        row.verdict = judge(replays, self.model_path)

    def collect_media(self) -> None:
        """The videos and figures, made meanwhile: their files and wall times."""
        for key, made in self.made.items():
            made.video, made.timings["video"] = self.pool.result(("video", key))
            made.timings["figures"] = self.pool.result(("figures", key))

    def bounds_hold(self, result, case) -> bool:
        """Whether an optimum keeps the case's angle bounds on the finer grid (the reason added
        to ``data["problems"]`` when not)."""
        problem = bounds_problem(result, case)
        if problem is not None:
            self.data.setdefault("problems", []).append(problem)
        return problem is None

    def put_together(self) -> dict:
        """Every case's, front's and calibrated row's entry in the data, in the cases' order,
        with the finer grid's check of every run; the verdicts ({key: Verdict}) of the report."""
        data, fine_grid, verdicts, results = self.data, {}, {}, []
        for case in self.cases:
            made = self.made[case.key]
            for method, result in made.runs.items():
                fine_grid[f"{case.name}/{method}"] = self.bounds_hold(result, case)
                results.append(result.to_json())
            for method, result in made.rest_runs.items():
                fine_grid[f"{case.name}/{method}/rest accel"] = self.bounds_hold(result, case)
            verdicts[f"{case.key}_restaccel"], verdicts[case.key] = made.rest_verdict, made.verdict
            data["cases"][case.key] = case_entry(case, made, self.out, self.result_file)
        for case in self.fronts:
            data["fronts"][case.key] = self.front_entry(case)
        data["comparison"] = comparison_lines(results, self.cases)
        # the calibrated table is the paper's problem (no limits): its runs are its own, never this run's
        data["paper_calibration"] = self.calibrated_table(fine_grid, verdicts)
        data["bounds_on_finer_grid"] = fine_grid
        data["all_passed"] = all(v.all_passed for v in verdicts.values()) and all(fine_grid.values())
        return verdicts

    def front_entry(self, case) -> dict:
        """A front's entry in the data."""
        study, seconds = self.pool.result(("front", case.key))
        figure = self.folders["figures"] / f"pareto_{case.key}.png"
        return {
            "name": case.name,
            "hypervolume": study["hypervolume"],
            "reference_point": study["reference_point"],
            "figure": figure.relative_to(self.out).as_posix(),
            "durations": len(self.settings["pareto_durations"]),
            "wall_time": seconds + self.pool.result(("front figure", case.key)),
            "epsilon_constraint": {"T": study["epsilon_constraint"]["T"], "E": study["epsilon_constraint"]["E"]},
        }

    def calibrated_table(self, fine_grid: dict, verdicts: dict) -> dict:
        """The paper's table on the ``paper`` calibration of the model file: every method of the
        budgets per case, the GA over ``ga_seeds`` seeds (and seeded with the initial trajectory)
        and each case's validated optimum; each run's check on the finer grid added to
        ``fine_grid``, each verdict to ``verdicts`` as ``<key>_calpaper``."""
        nominal = self.params if self.record.name == "nominal" else calibrated_parameters(self.model_path)[1]
        report = calibration_report(nominal, shown_path(self.model_path, self.out))
        seeds = int(self.settings["ga_seeds"])
        table = {"calibration": self.paper_record.to_json(), "report": report, "ga_seeds": seeds, "cases": {}}
        for case in self.table_cases:
            row = self.rows[case.key]
            for method, result in row.runs.items():
                fine_grid[f"{case.name}/{method}/paper calibration"] = self.bounds_hold(result, case)
            files = {m: self.result_file(case, m, calibration="paper", limits="none") for m in row.runs}
            verdicts[f"{case.key}_calpaper"] = row.verdict
            ga = [row.runs["ga"]] + [self.pool.result(key) for key in row.seed_keys]
            # the alternative the paper may have used: the initial trajectory in the first population
            ga_initial = [self.pool.result(key) for key in row.initial_keys]
            table["cases"][case.key] = {
                "name": case.name,
                "title": case.title,
                "paper": paper_row(case),
                "E0_paper_units": self.paper_record.unit_factor * row.runs["timescale"].E0,
                "methods": {m: method_summary(r) for m, r in row.runs.items()},
                "results": files,
                "ga_seeds": ga_statistics(ga, case),
                "ga_initial": ga_statistics(ga_initial, case),
                "best_method": row.best.method,
                "validation": row.verdict.to_json(),
                "n_points": row.best.n_points,
                "peak_acceleration": peak_acceleration(row.best.trajectory),
            }
        add_conclusions(table)
        table["lines"] = paper_table_lines(table)
        return table

    def write_report(self, verdicts: dict) -> dict:
        """``reproduce.json`` and ``report.md`` written; the data."""
        data = self.data
        data["wall_time"] = time.perf_counter() - self.start
        data["machine"]["load_average_at_end"] = machine_facts()["load_average_1_5_15_min"]
        write_json(self.out / "reproduce.json", data)  # NaN and infinities refused: JSON has neither
        atomic_write(self.out / "report.md", report_markdown(data, verdicts, self.out))
        if self.progress is not None:
            self.progress(self.steps, self.steps, "report written")
        return data
