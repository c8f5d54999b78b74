"""``capaman reproduce``: the paper's section 6 end to end, and a report a researcher would read.

For each of the five cases: optimise (the time-scaling baseline, the faithful GA, SLSQP and
CMA-ES, each under the robot's limits: ``optimize.limits``), replay the best optimum whatever its
method and basis (:func:`validated_optimum`) in MuJoCo and cross-validate it against the analytic
torques, optimise it once more by SLSQP without the limits (``limits="none"``, the paper's
problem) to show what the limits cost in f,
log that replay to MCAP, render it to MP4, and plot the crank angles, the platform path and the
torques; then optimise again with zero end accelerations as well (``rest="accel"``: SLSQP and
CMA-ES) and cross-validate that optimum too, reported beside the paper-faithful one (f, T, peak
torque and the feedback-alone figure over the whole motion, which needs no start window). Then
trace the energy-time fronts of the three distinct motions (cases 1/4, 2/5, 3) and write
``report.md`` with the comparison with the paper's table, the validation figures, every case's
angle, path and torque figures and the fronts inline, links to every log and video, each measured
time beside the machine it was measured on, and the settings and versions used. The report names no
path of the machine that ran it: the model by its path in the repository (or, outside it, relative
to the report).

Then the paper's table again, on the model calibrated to the paper's own numbers
(:mod:`capaman_sim.calibration`, ``paper``): time scaling, the faithful GA (seed 0, and over ten
seeds in the full run), SLSQP and CMA-ES per case, and case 3 with its directions fitted to the
paper's E0 beside the literal one; the best calibrated optimum of each case is replayed and
cross-validated too, and the report explains the gap between our table and the paper's.

The whole pipeline runs on the calibration it is given (``calibration``, default ``nominal``);
results, logs and the report record it.

``quick`` keeps the pipeline and shrinks the budgets (a few hundred evaluations for SLSQP and
CMA-ES, a five-point front, the GA over one seed; the GA keeps GAOT's 200 x 200) so that the whole
run takes about two minutes.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import time
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import numpy as np

from capaman_sim.calibration import calibrated_parameters
from capaman_sim.calibration_report import calibration_report
from capaman_sim.cases import all_cases, load_case
from capaman_sim.errors import CapamanError
from capaman_sim.fileio import atomic_write, check_writable_dir, write_json
from capaman_sim.model import custom_model, default_model_path
from capaman_sim.recording.logs import replay_log
from capaman_sim.recording.portable_model import portable_mjcf
from capaman_sim.recording.rendering import render_states, speed_label
from capaman_sim.simulation.replay import ReplaySettings, replay_trajectory
from capaman_sim.trajectory import check_bounds
from capaman_sim.versions import versions
from optimize.methods import DEFAULT_BUDGETS, run_method
from optimize.pareto import front_marks, pareto_study, plot_front
from optimize.report import comparison_lines
from optimize.results import result_name
from validate.figures import plot_crank_angles, plot_platform_path, plot_torques
from validate.report import figure_table
from validate.verdict import judge

FULL = {
    "budgets": {"timescale": None, "ga": 40_000, "slsqp": 20_000, "cmaes": 20_000},
    "pareto_durations": tuple(np.round(np.geomspace(0.15, 1.5, 16), 4)),
    "nsga_generations": 100,
    "video_size": (640, 480),
    "ga_seeds": 10,
    "ga_initial_seeds": 3,
}
# the GA runs GAOT's own 200 x 200 in the quick run too: evaluating only what a generation changed,
# it costs about 1.5 s of CPU a run (seed 0, and seed 0 seeded with the initial trajectory); CMA-ES gets 3,000
# evaluations, at which it beats the paper's f on every calibrated case (at 800, not on case 3)
QUICK = {
    "budgets": {"timescale": None, "ga": 40_000, "slsqp": 1_500, "cmaes": 3_000},
    "pareto_durations": (0.2, 0.3, 0.45, 0.7, 1.0),
    "nsga_generations": 5,
    "video_size": (320, 240),
    "ga_seeds": 1,
    "ga_initial_seeds": 1,
}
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


IN_PROCESS = ("slsqp",)  # JAX-using runs stay in the main process (JAX and fork do not mix)


def _run_job(method, params, case, kwargs):
    """One optimisation run in a worker process, BLAS on one thread (each worker is one CPU's)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return run_method(method, params, case, **kwargs)


def _render_job(model, t, qpos, path, size, label):
    """One video in a worker process: what :func:`render_states` wrote and its wall time (s)."""
    clock = time.perf_counter()
    video = render_states(model, t, qpos, path, size=size, label=label)
    return video, time.perf_counter() - clock


def _figures_job(figures, case, shown, params, title, replays, start_window):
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


def pipeline_workers() -> int:
    """Worker processes for the independent runs: the CPUs this process may use (1: none)."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(usable, int(os.environ.get("CAPAMAN_WORKERS", usable))))


class Ahead:
    """Independent jobs started ahead of need: optimisation runs (every method but the
    JAX-using ones, :data:`IN_PROCESS`) and videos go to a pool of ``workers`` spawned processes
    (spawn: a forked copy of a process with JAX loaded may deadlock) while the main process goes
    on; a job runs where it is, when asked for, with ``workers`` = 1. Each job is a pure function
    of its arguments (seeded), so where it runs changes no result."""

    def __init__(self, workers: int):
        self.pool = None
        if workers > 1:
            self.pool = ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
            )
        self.jobs = {}

    def run(self, key, method, params, case, **kwargs):
        """Start (or note) run ``key`` of ``method`` (:func:`~optimize.methods.run_method` arguments)."""
        if self.pool is not None and method not in IN_PROCESS:
            self.jobs[key] = self.pool.submit(_run_job, method, params, case, kwargs)
        else:
            self.jobs[key] = (_run_job, (method, params, case, kwargs))

    def call(self, key, function, *args):
        """Start (or note) ``function(*args)``, a module-level function (a video, figures)."""
        self.jobs[key] = self.pool.submit(function, *args) if self.pool is not None else (function, args)

    def result(self, key):
        """The job's result, waiting for it (or running it here)."""
        job = self.jobs.pop(key)
        if isinstance(job, Future):
            return job.result()
        function, args = job
        return function(*args)

    def close(self, failed: bool = False):
        """Stop the pool: after a failure (an error, Ctrl-C) without waiting for running jobs."""
        if self.pool is None:
            return
        if failed:
            processes = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:  # the executor has no public way to stop a running job
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


def validated_optimum(runs: dict, within=None):
    """The optimum reproduce replays and cross-validates: the lowest f on the check grid among
    all the ``runs`` (every method, every basis). Under the robot's limits (``optimize.limits``,
    the default problem) every one of them is a motion the reference servo follows, so the best
    one is the one proved. ``within(result) -> bool``, if given, keeps only the runs it accepts
    (the calibrated table, which optimises the paper's problem without the limits, validates its
    best optimum within the model's limits)."""
    candidates = [r for r in runs.values() if within is None or within(r)]
    if not candidates:
        raise CapamanError("no optimum lies within the robot's limits: nothing to validate")
    return min(candidates, key=lambda r: r.objective)


def within_limits(params, case, result) -> bool:
    """Whether ``result``'s trajectory keeps the model's limits (``optimize.limits``, the default
    problem) on its check grid."""
    from optimize.problem import TrajectoryProblem, check_samples

    problem = TrajectoryProblem(
        params,
        case,
        n_points=result.n_points,
        rest=result.rest,
        samples=check_samples(result.settings.get("search_samples", 201), result.n_points),
    )
    return bool(problem.evaluate(problem.encode(result.trajectory)[None]).feasible[0])


def peak_acceleration(trajectory) -> float:
    """The largest |alpha_ddot_k| (rad/s^2) of a trajectory: at its knots, where the piecewise-linear
    acceleration of a cubic B-spline peaks (the start step of a rest-to-rest spline included)."""
    from optimize.limits import knot_accelerations

    return float(np.max(np.abs(knot_accelerations(trajectory.control_points, trajectory.duration))))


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
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    return {
        "cpu_model": model or platform.processor() or "unknown",
        "logical_cpus": os.cpu_count(),
        "usable_cpus": usable,
        "load_average_1_5_15_min": load,
        "platform": platform.platform(),
    }


def shown_path(path: Path, out: Path) -> str:
    """``path`` as the report names it: relative to the repository if inside it, else relative to
    the output folder (never an absolute path of this machine)."""
    path = Path(path).resolve()
    try:
        return path.relative_to(REPOSITORY).as_posix()
    except ValueError:
        return Path(os.path.relpath(path, out.resolve())).as_posix()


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


OUT_ENTRIES = ("results", "logs", "videos", "figures", "reproduce.json", "report.md")  # what a run writes


def reproduce(
    out_dir, quick: bool = False, model_path=None, progress=None, cases=None, calibration: str = "nominal"
) -> dict:
    """Run the whole pipeline into ``out_dir`` for ``cases`` (default the paper's five) on the
    model under ``calibration``, then the paper's table on the ``paper`` calibration; returns the
    report's data (``all_passed`` inside). ``progress(done, total, text)``, if given, is called as
    each step starts. The run is written into a fresh sibling folder that replaces ``out_dir``
    only once complete (:func:`capaman_sim.fileio.staged_folder`): ``out_dir`` always holds one
    whole run, and its report links only that run's files."""
    from capaman_sim.fileio import staged_folder

    with staged_folder(out_dir, OUT_ENTRIES) as stage:
        return _reproduce_into(stage, quick, model_path, progress, cases, calibration)


def _reproduce_into(out_dir, quick, model_path, progress, cases, calibration) -> dict:
    """:func:`reproduce`, written into ``out_dir`` (the stage)."""
    settings = QUICK if quick else FULL
    out = Path(out_dir)
    folders = {name: out / name for name in ("results", "logs", "videos", "figures")}
    for folder in folders.values():
        check_writable_dir(folder)
    model_path = Path(model_path) if model_path else default_model_path()
    model, params, record = calibrated_parameters(model_path, calibration)
    model_xml, model_assets = portable_mjcf(model_path, record)  # what the logs carry: it compiles to this very model
    model_setting = custom_model(model_path)
    start = time.perf_counter()
    cases = list(cases) if cases is not None else all_cases()
    fronts = front_cases(cases)

    def result_file(case, method, rest="velocity", calibration=record.name, limits=None):
        """The results/ path of a run, named by what made it (optimize.results.result_name)."""
        budget = settings["budgets"][method]
        return "results/" + result_name(
            case,
            method,
            0,
            {
                "rest": rest,
                "budget": None if budget in (None, DEFAULT_BUDGETS[method]) else budget,
                "model": model_setting,
                "calibration": calibration,
                "limits_label": limits,
            },
        )

    table_cases = paper_table_cases(cases)
    steps = (
        len(cases) * (len(settings["budgets"]) + len(REST_METHODS) + len(CASE_STEPS))
        + len(fronts)
        + len(table_cases) * (len(settings["budgets"]) + 2)
    )
    done = 0

    def step(text):
        nonlocal done
        if progress is not None:
            progress(done, steps, text)
        done += 1

    data = {
        "quick": quick,
        "cases": {},
        "fronts": {},
        "versions": versions(),
        "machine": machine_facts(),
        "settings": {
            "budgets": settings["budgets"],
            "model": shown_path(model_path, out),
            "calibration": record.to_json(),
            "timestep": float(model.opt.timestep),
            "energy_measure": "absolute",
            "seed": 0,
        },
    }
    results = []
    all_runs = {}  # (case key, method): result, the case's own SLSQP run read again by its energy-time front
    fine_grid = {}
    verdicts = {}
    settings_replay = ReplaySettings()
    ahead = Ahead(pipeline_workers())
    try:
        result = _reproduce(ahead, locals())
    except BaseException:
        ahead.close(failed=True)
        raise
    ahead.close()
    return result


def _submit_runs(ahead, cases, table_cases, settings, params, record, paper_params, paper_record):
    """Every optimisation run of a reproduction, started ahead in the order the pipeline needs them."""
    for case in cases:
        for method, budget in settings["budgets"].items():
            ahead.run((case.key, method), method, params, case, seed=0, budget=budget, calibration=record)
        for method in REST_METHODS:
            ahead.run(
                (case.key, method, "accel"),
                method,
                params,
                case,
                seed=0,
                budget=settings["budgets"][method],
                rest="accel",
                calibration=record,
            )
    for case in table_cases:  # the paper's problem (no limits): never this run's own optima
        for method, budget in settings["budgets"].items():
            ahead.run(
                ("paper", case.key, method),
                method,
                paper_params,
                case,
                seed=0,
                budget=budget,
                calibration=paper_record,
                limits=PAPER_PROBLEM,
            )
        for seed in range(1, int(settings["ga_seeds"])):
            ahead.run(
                ("paper", case.key, "ga", seed),
                "ga",
                paper_params,
                case,
                seed=seed,
                budget=settings["budgets"]["ga"],
                limits=PAPER_PROBLEM,
            )
        for seed in range(int(settings.get("ga_initial_seeds", 0))):
            ahead.run(
                ("paper", case.key, "ga initial", seed),
                "ga",
                paper_params,
                case,
                seed=seed,
                budget=settings["budgets"]["ga"],
                seeding="initial",
                limits=PAPER_PROBLEM,
            )


def _reproduce(ahead, scope) -> dict:
    """The body of :func:`reproduce` (its local names in ``scope``), with the runs on ``ahead``."""
    (
        settings,
        out,
        folders,
        model_path,
        model,
        params,
        record,
        model_xml,
        model_assets,
        start,
        cases,
        fronts,
        result_file,
        table_cases,
        step,
        data,
        results,
        all_runs,
        fine_grid,
        verdicts,
        settings_replay,
        progress,
        steps,
    ) = (
        scope[name]
        for name in (
            "settings",
            "out",
            "folders",
            "model_path",
            "model",
            "params",
            "record",
            "model_xml",
            "model_assets",
            "start",
            "cases",
            "fronts",
            "result_file",
            "table_cases",
            "step",
            "data",
            "results",
            "all_runs",
            "fine_grid",
            "verdicts",
            "settings_replay",
            "progress",
            "steps",
        )
    )
    _, paper_params, paper_record = calibrated_parameters(model_path, "paper")
    _submit_runs(ahead, cases, table_cases, settings, params, record, paper_params, paper_record)
    for case in cases:
        n, key = case.name, case.key
        runs, timings = {}, {}
        for method, _budget in settings["budgets"].items():
            step(f"{n} {method}")
            result = ahead.result((key, method))
            result.save(out / result_file(case, method))
            runs[method] = result
            all_runs[(key, method)] = result
            fine_grid[f"{n}/{method}"] = _bounds_hold(result, case, data)
            results.append(result.to_json())
        best = validated_optimum(runs)
        rest_runs = {}
        for method in REST_METHODS:
            step(f"{n} {method}, rest accel")
            result = ahead.result((key, method, "accel"))
            result.save(out / result_file(case, method, "accel"))
            rest_runs[method] = result
            fine_grid[f"{n}/{method}/rest accel"] = _bounds_hold(result, case, data)
        rest_best = validated_optimum(rest_runs)
        step(f"{n} replay of the rest-accel {rest_best.method} optimum, validation")
        rest_replays = replay_trajectory(model, params, rest_best.trajectory, settings_replay)
        rest_verdict = judge(rest_replays, model_path)
        verdicts[f"{key}_restaccel"] = rest_verdict
        step(f"{n} replay of the {best.method} optimum, validation, MCAP log")
        clock = time.perf_counter()
        log_path = folders["logs"] / f"{key}.mcap"
        log = replay_log(
            log_path,
            model,
            model_xml,
            best.trajectory,
            settings_replay,
            key,
            best.method,
            result_file(case, best.method),
            model_assets,
            record,
        )
        replays = replay_trajectory(model, params, best.trajectory, settings_replay, recorder=log.recording)
        verdict = judge(replays, model_path)
        verdicts[key] = verdict
        timings["replay_and_validation"] = time.perf_counter() - clock
        step(f"{n} slsqp without the robot's limits (the paper's problem)")
        unlimited = run_method(
            "slsqp", params, case, seed=0, budget=settings["budgets"]["slsqp"], calibration=record, limits=PAPER_PROBLEM
        )
        unlimited.save(out / result_file(case, "slsqp", limits="none"))
        step(f"{n} video")
        ahead.call(
            ("video", key),
            _render_job,
            model,
            replays.feedback.t,
            replays.feedback.qpos,
            folders["videos"] / f"{key}.mp4",
            settings["video_size"],
            f"{case.name}, {best.method} optimum",
        )
        timings["video"] = None  # filled in with the video (below)
        step(f"{n} figures")
        figures = {
            "angles": folders["figures"] / f"{key}_angles.png",
            "path": folders["figures"] / f"{key}_path.png",
            "torque": folders["figures"] / f"{key}_torque.png",
        }
        shown = {
            "initial": case.initial_trajectory(),
            f"optimum ({best.method})": best.trajectory,
            "paper's GA": runs["ga"].trajectory,
            f"rest accel ({rest_best.method})": rest_best.trajectory,
        }
        ahead.call(
            ("figures", key),
            _figures_job,
            figures,
            case,
            shown,
            params,
            f"{n} ({best.method} optimum)",
            replays,
            verdict.figures["start_window"],
        )
        timings["figures"] = None  # filled in with the figures (below)
        data["cases"][key] = {
            "name": case.name,
            "best_method": best.method,
            "objective": {m: r.objective for m, r in runs.items()},
            "T": best.T,
            "energy": best.energy,
            "E0": best.E0,
            "T0": best.T0,
            "validation": verdict.to_json(),
            "peak_torque": max(best.peak_torque),
            "log": log_path.relative_to(out).as_posix(),
            "log_bytes": log_path.stat().st_size,
            "video": None,
            "video_frames": None,
            "video_seconds": None,
            "video_speed": None,
            "video_fps": None,
            "figures": {k: v.relative_to(out).as_posix() for k, v in figures.items()},
            "results": {m: result_file(case, m) for m in runs},
            "wall_time": {**{m: r.wall_time for m, r in runs.items()}, **timings},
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
            },
            "rest_accel": {
                "best_method": rest_best.method,
                "objective": {m: r.objective for m, r in rest_runs.items()},
                "T": rest_best.T,
                "energy": rest_best.energy,
                "peak_torque": max(rest_best.peak_torque),
                "n_points": rest_best.n_points,
                "validation": rest_verdict.to_json(),
                "results": {m: result_file(case, m, "accel") for m in rest_runs},
                "wall_time": {m: r.wall_time for m, r in rest_runs.items()},
            },
        }
    for case in fronts:
        step(f"energy-time front of {case.name}")
        clock = time.perf_counter()
        study = pareto_study(
            params, case, durations=settings["pareto_durations"], nsga_generations=settings["nsga_generations"]
        )
        ours = all_runs[(case.key, "slsqp")]  # SLSQP is deterministic: the case's own run, not a second one
        figure = folders["figures"] / f"pareto_{case.key}.png"
        plot_front(figure, study, case, front_marks(params, case, study, ours))
        data["fronts"][case.key] = {
            "name": case.name,
            "hypervolume": study["hypervolume"],
            "reference_point": study["reference_point"],
            "figure": figure.relative_to(out).as_posix(),
            "durations": len(settings["pareto_durations"]),
            "wall_time": time.perf_counter() - clock,
            "epsilon_constraint": {"T": study["epsilon_constraint"]["T"], "E": study["epsilon_constraint"]["E"]},
        }
    data["comparison"] = comparison_lines(results, cases)
    # the calibrated table is the paper's problem (no limits): its runs are its own, never this run's
    data["paper_calibration"] = paper_table(
        model_path, table_cases, settings, out, step, result_file, data, fine_grid, verdicts, ahead
    )
    for key, case in data["cases"].items():  # the videos and figures, made meanwhile
        video, seconds = ahead.result(("video", key))
        case.update(
            {
                "video": Path(video["path"]).relative_to(out).as_posix(),
                "video_frames": video["frames"],
                "video_seconds": video["seconds"],
                "video_speed": video["speed"],
                "video_fps": video["fps"],
            }
        )
        case["wall_time"]["video"] = seconds
        case["wall_time"]["figures"] = ahead.result(("figures", key))
    data["bounds_on_finer_grid"] = fine_grid
    data["all_passed"] = all(v.all_passed for v in verdicts.values()) and all(fine_grid.values())
    data["wall_time"] = time.perf_counter() - start
    data["machine"]["load_average_at_end"] = machine_facts()["load_average_1_5_15_min"]
    write_json(out / "reproduce.json", data)  # NaN and infinities refused: JSON has neither
    atomic_write(out / "report.md", report_markdown(data, verdicts, out))
    if progress is not None:
        progress(steps, steps, "report written")
    return data


def paper_table_cases(cases) -> list:
    """The cases of the calibrated table: those with the paper's figures, each followed, for the
    literal case 3, by case 3 with its directions fitted to the paper's E0 (``case3_fitted``)."""
    literal = load_case(3).fingerprint
    chosen = []
    for case in cases:
        if case.paper_optimum is not None:
            chosen.append(case)
            if case.fingerprint == literal:
                chosen.append(load_case("case3_fitted"))
    return chosen


TIME_SCALING_CASES = ("case1", "case2", "case4", "case5")  # whose T the calibration is fitted to reproduce
T_AGREEMENT = 0.02  # s: time scaling on the calibrated model against the paper's T (issue's criterion)
STUCK_F = 0.99  # a GA run that ends above this f kept the initial trajectory, barely moved


def ga_statistics(runs: list, case) -> dict:
    """f over a list of GA runs (seeds 0, 1, ...): its values, mean, sd, median, extremes, the
    runs left above :data:`STUCK_F`, and how far each moved the initial trajectory's control points."""
    f = np.array([r.objective for r in runs])
    if not len(runs):
        return {"seeds": [], "f": []}
    return {
        "seeds": list(range(len(runs))),
        "f": f.tolist(),
        "T": [r.T for r in runs],
        "mean": float(f.mean()),
        "sd": float(f.std(ddof=1)) if len(runs) > 1 else None,
        "median": float(np.median(f)),
        "min": float(f.min()),
        "max": float(f.max()),
        "stuck": int(np.sum(f > STUCK_F)),
        "evaluations": [r.evaluations for r in runs],
        "shape_change_deg": [
            float(np.degrees(np.max(np.abs(r.control_points - case.initial_trajectory().control_points)))) for r in runs
        ],
        "wall_time": [r.wall_time for r in runs],
    }


def _summary(result) -> dict:
    """T, dE = E/E0 - 1, f, evaluations and wall time of a result."""
    E = result.energy.get(result.energy_measure, float("nan"))
    return {
        "T": result.T,
        "dE": E / result.E0 - 1,
        "f": result.objective,
        "E": E,
        "E0": result.E0,
        "evaluations": result.evaluations,
        "wall_time": result.wall_time,
    }


def paper_table(
    model_path, cases, settings, out, step, result_file, data, fine_grid, verdicts, ahead: Ahead | None = None
) -> dict:
    """The paper's table on the ``paper`` calibration of the model file: every method of
    ``settings["budgets"]`` per case, the GA over ``settings["ga_seeds"]`` seeds, and the validated optimum
    of each case (:func:`validated_optimum`: the best within the model's limits, since the table
    optimises the paper's problem, ``limits="none"``) replayed and judged (its verdict added to
    ``verdicts`` as ``<key>_calpaper``). Runs started on ``ahead`` (keys ``("paper", case key,
    method)``, ``("paper", case key, "ga", seed)`` and ``("paper", case key, "ga initial",
    seed)``) are taken from it; others run here."""
    model, params, calibration = calibrated_parameters(model_path, "paper")

    def run(key, method, case, **kwargs):
        if ahead is not None and key in ahead.jobs:
            return ahead.result(key)
        return run_method(method, params, case, **kwargs)

    report = calibration_report(calibrated_parameters(model_path, "nominal")[1], shown_path(model_path, out))
    seeds = int(settings["ga_seeds"])
    table = {"calibration": calibration.to_json(), "report": report, "ga_seeds": seeds, "cases": {}}
    for case in cases:
        runs, files = {}, {}
        for method, budget in settings["budgets"].items():
            step(f"{case.name} {method}, paper calibration")
            runs[method] = run(
                ("paper", case.key, method),
                method,
                case,
                seed=0,
                budget=budget,
                calibration=calibration,
                limits=PAPER_PROBLEM,
            )
            runs[method].save(out / result_file(case, method, calibration="paper", limits="none"))
            fine_grid[f"{case.name}/{method}/paper calibration"] = _bounds_hold(runs[method], case, data)
            files[method] = result_file(case, method, calibration="paper", limits="none")
        step(f"{case.name} faithful GA over {seeds} seeds (and initial-seeded), paper calibration")
        ga = [runs["ga"]] + [
            run(
                ("paper", case.key, "ga", seed),
                "ga",
                case,
                seed=seed,
                budget=settings["budgets"]["ga"],
                limits=PAPER_PROBLEM,
            )
            for seed in range(1, seeds)
        ]
        # the alternative the paper may have used: the initial trajectory in the first population
        ga_initial = [
            run(
                ("paper", case.key, "ga initial", seed),
                "ga",
                case,
                seed=seed,
                budget=settings["budgets"]["ga"],
                seeding="initial",
                limits=PAPER_PROBLEM,
            )
            for seed in range(int(settings.get("ga_initial_seeds", 0)))
        ]
        best = validated_optimum(runs, within=lambda r, case=case: within_limits(params, case, r))
        step(f"{case.name} replay of the validated calibrated optimum, validation")
        verdict = judge(replay_trajectory(model, params, best.trajectory, ReplaySettings()), model_path)
        verdicts[f"{case.key}_calpaper"] = verdict
        p, (k1, k2) = case.paper_optimum, case.weights
        table["cases"][case.key] = {
            "name": case.name,
            "title": case.title,
            "paper": {
                "T": p["T_opt"],
                "dE": p["E_opt"] / p["E0"] - 1,
                "f": k1 * p["E_opt"] / p["E0"] + k2 * p["T_opt"] / case.T0,
                "E0": p["E0"],
            },
            "E0_paper_units": calibration.unit_factor * runs["timescale"].E0,
            "methods": {m: _summary(r) for m, r in runs.items()},
            "results": files,
            "ga_seeds": ga_statistics(ga, case),
            "ga_initial": ga_statistics(ga_initial, case),
            "best_method": best.method,
            "validation": verdict.to_json(),
            "n_points": best.n_points,
            "peak_acceleration": peak_acceleration(best.trajectory),
        }
    rows = table["cases"]
    table["time_scaling_dT"] = {
        k: rows[k]["methods"]["timescale"]["T"] - rows[k]["paper"]["T"] for k in TIME_SCALING_CASES if k in rows
    }
    table["time_scaling_within"] = all(abs(v) <= T_AGREEMENT for v in table["time_scaling_dT"].values())
    table["better_below_paper_f"] = {
        k: min(r["methods"]["slsqp"]["f"], r["methods"]["cmaes"]["f"]) < r["paper"]["f"] for k, r in rows.items()
    }
    table["lines"] = paper_table_lines(table)
    return table


def _cell(row: dict) -> str:
    return f"{row['T']:.3f} {100 * row['dE']:+6.1f}% {row['f']:.4f}"


def paper_table_lines(table: dict) -> list[str]:
    """The calibrated table as text: per case, T (s), dE and f of the paper and of each method;
    the GA over its seeds; whether time scaling meets the paper's T and the better optimisers
    beat the paper's f."""
    calibration = table["calibration"]
    methods = [m for m in next(iter(table["cases"].values()))["methods"]] if table["cases"] else []
    names = {"ga": "ga (seed 0)"}
    width = max([14] + [len(c["name"]) + 2 for c in table["cases"].values()])
    lines = [
        f"The paper's table on the model calibrated to the paper's own numbers (gravity {calibration['gravity']:.5f} "
        "m/s^2; 'capaman calibrate'): T (s), dE = E/E0 - 1, f",
        f"{'case':<{width}}| {'paper':<21}" + "".join(f"| {names.get(m, m):<21}" for m in methods),
    ]
    for row in table["cases"].values():
        lines.append(
            f"{row['name']:<{width}}| {_cell(row['paper']):<21}"
            + "".join(f"| {_cell(row['methods'][m]):<21}" for m in methods)
        )
    if table["ga_seeds"] > 1:
        lines += [
            "",
            f"faithful GA (GAOT's ga.m, 200 x 200, uniform first population) over seeds 0-{table['ga_seeds'] - 1}: "
            f"f mean +- sd, median, min - max, runs left above f = {STUCK_F}; the paper's GA",
        ]
        for row in table["cases"].values():
            g = row["ga_seeds"]
            lines.append(
                f"{row['name']:<{width}}{g['mean']:.4f} +- {g['sd']:.4f}  median {g['median']:.4f}  "
                f"{g['min']:.4f} - {g['max']:.4f}  {g['stuck']} of {len(g['f'])} above {STUCK_F}   "
                f"paper {row['paper']['f']:.4f}"
            )
    else:
        lines += ["", "faithful GA over ten seeds: in the full run only (capaman reproduce without --quick)"]
    initial = [row.get("ga_initial", {"f": []}) for row in table["cases"].values()]
    if initial and all(len(g["f"]) for g in initial):
        k = len(initial[0]["f"])
        lines += [
            "",
            f"the GA with the initial trajectory in its first population (--ga-seeding initial) over seed"
            f"{'s 0-' + str(k - 1) if k > 1 else ' 0'}: f mean"
            + (" +- sd" if k > 1 else "")
            + ", min - max, largest control-point change; the paper's GA",
        ]
        for row, g in zip(table["cases"].values(), initial, strict=True):
            sd = f" +- {g['sd']:.4f}" if g["sd"] is not None else ""
            lines.append(
                f"{row['name']:<{width}}{g['mean']:.4f}{sd}  {g['min']:.4f} - {g['max']:.4f}  "
                f"{max(g['shape_change_deg']):.2g} deg   paper {row['paper']['f']:.4f}"
            )
    dT = table["time_scaling_dT"]
    if dT:
        lines += [
            "",
            f"time scaling within {T_AGREEMENT} s of the paper's T on {', '.join(dT)}: "
            f"{'yes' if table['time_scaling_within'] else 'NO'} (dT "
            + ", ".join(f"{v:+.3f}" for v in dT.values())
            + " s)",
        ]
    beaten = table["better_below_paper_f"]
    lines.append(
        "best of SLSQP and CMA-ES below the paper's f on every case: "
        + ("yes" if all(beaten.values()) else "NO: " + ", ".join(k for k, v in beaten.items() if not v))
    )
    return lines


def ga_paragraph(table: dict) -> list[str]:
    """The faithful GA on the calibrated model beside the paper's GA, in words and numbers: GAOT's
    own first population (uniform) and the alternative with the initial trajectory in it."""
    rows = table["cases"]
    names = ", ".join(r["name"] for r in rows.values())
    seed0 = " / ".join(f"{r['methods']['ga']['f']:.4f}" for r in rows.values())
    paper = " / ".join(f"{r['paper']['f']:.4f}" for r in rows.values())
    law = table["report"]["paper_law"]["cases"].values()
    above = [100 * v["E_opt_over_time_scaled_shape"] for v in law]
    text = [
        "**The faithful GA** (GAOT's `ga.m` with its defaults, 200 x 200, its first population uniform in the",
        f"bounds as GAOT's `initializega` draws it; seed 0) gives f = {seed0} for {names}, against the paper's GA",
        f"{paper}.",
    ]
    if table["ga_seeds"] > 1:
        text += [
            f"Over {table['ga_seeds']} seeds its mean f is "
            + " / ".join(f"{r['ga_seeds']['mean']:.4f} (sd {r['ga_seeds']['sd']:.4f})" for r in rows.values())
            + "."
        ]
    initial = [r.get("ga_initial", {"f": []}) for r in rows.values()]
    if initial and all(len(g["f"]) for g in initial):
        k = len(initial[0]["f"])
        change = max(max(g["shape_change_deg"]) for g in initial)
        text += [
            f"With the case's initial trajectory in its first population (`--ga-seeding initial`; over seed"
            f"{'s 0-' + str(k - 1) if k > 1 else ' 0'}) its mean f is "
            + " / ".join(f"{g['mean']:.4f}" for g in initial)
            + ", the best seed of each case the time-scaled initial trajectory's f plus "
            + " / ".join(
                f"{g['min'] - r['methods']['timescale']['f']:+.4f}" for g, r in zip(initial, rows.values(), strict=True)
            )
            + f", its optima within {change:.2g} deg of the initial trajectory's control points."
        ]
    if all(r["methods"]["ga"]["f"] > r["paper"]["f"] for r in rows.values()):
        text += [
            "From GAOT's uniform start the GA stays above the paper's f on every case: the paper's GA either",
            "started from its initial trajectory or searched fewer genes than the 78 free control points per",
            "independent leg and T here",
            "(the paper does not say).",
        ]
    text += [
        f"By the paper's own numbers (above) its GA ended {min(above):.1f}-{max(above):.1f} % of energy above its "
        "initial shape stretched to its own T."
    ]
    return text


def _calibration_words(calibration: dict) -> str:
    """' (calibration paper: gravity 1.21563 m/s^2)' where the run is calibrated, else ''."""
    if calibration["name"] == "nominal":
        return ""
    return f" under the **{calibration['name']}** calibration (gravity {calibration['gravity']:.5f} m/s^2)"


def _list(values, fmt: str = "{:.3f}") -> str:
    return " / ".join(fmt.format(v) for v in values)


def paper_calibration_markdown(data: dict, verdicts: dict) -> list[str]:
    """The report's section on the calibrated model: why our table differs from the paper's, in
    the report's own words and numbers, then the calibrated table, the GA over its seeds and the
    cross-validation of the calibrated optima."""
    table = data["paper_calibration"]
    r = table["report"]
    law, fit = r["paper_law"], r["fit"]
    ag = r["A_over_G"]
    pairs = list(law["pairs"])
    e0 = {row["case"]: row for row in r["E0"]}
    fitted = [e0[n]["residual"] for n in sorted(e0) if e0[n]["in_fit"]]
    hypothesis_a = next(h for h in r["unit_hypotheses"] if h["hypothesis"].startswith("(a)"))
    ts = {k: v for k, v in law["cases"].items()}
    directions = r["case3_directions"]
    literal = next(d for d in directions if d["case_file"] == "case3.toml")
    best = next(d for d in directions if d["case_file"] == "case3_fitted.toml")
    nominal_T = {k: c["T"] for k, c in data["cases"].items()}
    lines = [
        "## The paper's table on a model calibrated to the paper's own numbers",
        "",
        "**Why the table above differs from the paper's.** For a fixed shape stretched in time, the absolute",
        "work is E(T) = A/T^2 + G: A is the inertial part, G the work against gravity, a floor that no slower",
        "motion goes below. The paper's cases 1 and 4 are one motion at T0 = 0.3 s and 1 s, and so are cases",
        "2 and 5, so the paper's own table gives A and G: A/G = "
        + " and ".join(f"{law['pairs'][k]['A_over_G']:.3f} s^2 (cases {k})" for k in pairs)
        + ". Our nominal model gives "
        + " and ".join(f"{ag['nominal_model'][k]:.3f}" for k in pairs)
        + " s^2: its work is mostly against gravity, so stretching a motion saves little, and its optima",
        "stretch T far less than the paper's (the best optima above: T = " + _list(nominal_T.values()) + " s).",
        "",
        "**The calibration.** Masses cannot move A/G (a common factor leaves it as it is), and every length x L",
        "is, in every ratio, the robot under gravity / L. So one parameter, the effective gravity, is fitted",
        "so that E0(T0 = 0.3 s) / E0(T0 = 1 s) of our initial trajectories equals the paper's: "
        + ", ".join(f"{v['g_eff']:.4f} m/s^2 from cases {k}" for k, v in fit["per_pair"].items())
        + f", jointly **{fit['joint']['g_eff']:.5f} m/s^2** (the same as a CaPaMan {fit['joint']['length_scale']:.2f}"
        f" times the nominal size under {fit['model_gravity']:g} m/s^2). After one overall unit factor,"
        f" {r['unit_factor']:.1f} paper J per model J (fitted on cases 1, 2, 4, 5), E0 of those cases matches",
        "the paper within "
        + f"{100 * max(abs(x) for x in fitted):.2f} % ("
        + ", ".join(f"case {n} {100 * e0[n]['residual']:+.2f} %" for n in sorted(e0))
        + "; case 3 is shown,",
        "not fitted: the paper gives its leg ranges as intervals, not directions). `capaman calibrate` prints",
        "the fit, and `capaman --calibration paper ...` runs any command on this model.",
        "",
        "**The unit hypothesis.** Weight entered as m instead of m g, with masses in grams, explains the paper's",
        "magnitudes with no fitted factor (E0 "
        + ", ".join(f"{100 * v:+.1f} %" for v in hypothesis_a["E0_residual"].values())
        + " for cases 1-5), but not",
        "its A/G ("
        + ", ".join(f"{hypothesis_a['A_over_G'][k]:.3f} s^2" for k in pairs)
        + f") nor E0(1)/E0(4) ({hypothesis_a['E0_1_over_E0_4']:.2f} against the paper's "
        f"{e0[1]['E0_paper'] / e0[4]['E0_paper']:.2f}): excluded. "
        "So are lengths in mm, cm or inches, masses in grams alone and degrees in the rates or the dynamics",
        "(`capaman calibrate` lists each with its figures). The calibration is a fit of the paper's own",
        "ratios, not an explanation of its units.",
        "",
        "**What the paper's own numbers imply.** Its T is implied by its own A and G: time scaling of the",
        "initial shape under them gives T* = "
        + _list(v["T_time_scaling"] for v in ts.values())
        + " s for cases "
        + ", ".join(ts)
        + " against its reported "
        + _list((v["T_paper"] for v in ts.values()), "{:g}")
        + " s, so the durations below agreeing with the paper's is no independent evidence. At its own T, the",
        "paper's optimal energy is "
        + _list((100 * v["E_opt_over_time_scaled_shape"] for v in ts.values()), "{:.1f}")
        + " % above what its initial shape stretched to that T would need: by its own numbers, its GA",
        "did not reach plain time scaling.",
        "",
        f"**Case 3.** With every leg rising (`case3.toml`, the paper's wording) E0 is "
        f"{100 * literal['residual']:+.1f} % off the paper's; of the eight",
        f"directions of its intervals, leg 1 falling fits best ({100 * best['residual']:+.1f} %, "
        "`capaman_sim/cases/case3_fitted.toml`, optimised below beside",
        "the literal one). At the paper's T = 0.5 s, time scaling saves at most "
        f"{100 * (1 - min(d['E_at_paper_T_over_E0'] for d in directions)):.1f} % in any direction against the paper's "
        f"{100 * (1 - r['case3_paper']['E_opt'] / r['case3_paper']['E0']):.1f} %:",
        "the paper's case 3 needs a change of shape.",
        "",
    ]
    if not table["cases"]:
        return lines + ["No case of this run has the paper's figures, so the table is not drawn.", ""]
    lines += [
        "The table: T (s), dE = E/E0 - 1 and f per case, for the paper and each method on the calibrated model",
        "(the GA with seed 0, GAOT's 200 x 200).",
        "",
        "```",
    ]
    lines += table["lines"] + ["```", ""]
    lines += ga_paragraph(table) + [""]
    lines += [
        "Results on the calibrated model: "
        + "; ".join(
            f"{c['name']} " + ", ".join(f"[{m}]({path})" for m, path in c["results"].items())
            for c in table["cases"].values()
        )
        + ".",
        "",
    ]
    keys = [f"{k}_calpaper" for k in table["cases"]]
    lines += [
        "Each case's validated calibrated optimum (the best of its methods within the model's limits), "
        "replayed in MuJoCo on the calibrated model:",
        "",
    ]
    lines += figure_table(
        {k: verdicts[k] for k in keys},
        {f"{k}_calpaper": f"{c['name']} ({c['best_method']})" for k, c in table["cases"].items()},
    )
    lines += [""]
    return lines


def machine_line(data: dict) -> str:
    """One sentence on the machine the times were measured on."""
    m = data["machine"]
    load = m.get("load_average_1_5_15_min")
    end = m.get("load_average_at_end")
    text = f"{m['logical_cpus']} logical CPUs ({m['usable_cpus']} usable by the run), {m['cpu_model']}, {m['platform']}"
    if load:
        text += f"; load average (1, 5, 15 min) {load[0]:g} / {load[1]:g} / {load[2]:g} at the start"
        if end:
            text += f", {end[0]:g} / {end[1]:g} / {end[2]:g} at the end"
        text += " (a load above the CPU count means other work shared the machine)"
    return text + "."


def _figure(path: str, caption: str) -> list[str]:
    return [f"![{caption}]({path})", ""]


def _bounds_hold(result, case, data) -> bool:
    """Whether an optimum keeps the case's angle bounds on a grid ten times finer than the
    optimiser's (the reason added to ``data["problems"]`` when not)."""
    try:
        check_bounds(result.trajectory, case.lower, case.upper, 10 * result.settings["search_samples"])
        return True
    except CapamanError as exc:
        data.setdefault("problems", []).append(f"{case.name} {result.method} (rest {result.rest}): {exc}")
        return False


def rest_accel_lines(data: dict) -> list[str]:
    """The rest-accel optima beside the paper-faithful ones: f, T, peak torque, and the
    feedback-alone torque figure over the whole motion (no start window) and its start window."""
    lines = [
        "| case | paper-faithful: f | T (s) | peak torque (N m) | feedback alone, whole motion | start window (ms) "
        "| rest accel: f | T (s) | peak torque (N m) | feedback alone, whole motion | start window (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in data["cases"].values():
        cells = []
        for side in (c, c["rest_accel"]):
            figures = side["validation"]["figures"]
            cells.append(
                f"{side['objective'][side['best_method']]:.4f} ({side['best_method']}) | "
                f"{side['T']:.3f} | {side['peak_torque']:.2f} | {figures['feedback_rms_rel_whole_motion']:.1e} | "
                f"{1e3 * figures['start_window']:.1f}"
            )
        lines.append(f"| {c['name']} | " + " | ".join(cells) + " |")
    return lines


def limits_cost_lines(cases: dict) -> list[str]:
    """What the robot's limits cost in f: each case's validated optimum (under the limits) beside
    SLSQP's optimum of the paper's problem without them (``--limits none``), with the peak crank
    acceleration and torque of each."""
    keys = [k for k in cases if cases[k].get("without_limits")]
    if not keys:
        return []
    lines = [
        "What the robot's limits cost: each case's validated optimum (under the motor, joint and servo",
        "limits of `optimize.limits`) beside SLSQP's optimum of the paper's problem without them",
        "(`capaman optimize --limits none`), which the reference servo need not be able to follow:",
        "",
        "| case | f with limits | peak accel (rad/s^2) | peak torque (N m) | f without | peak accel (rad/s^2) | "
        "peak torque (N m) | cost in f |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        c, free = cases[k], cases[k]["without_limits"]
        f = c["objective"][c["best_method"]]
        lines.append(
            f"| {c['name']} | {f:.4f} ({c['best_method']}, N_p = {c['n_points']}) | "
            f"{c['peak_acceleration']:.0f} | {c['peak_torque']:.3f} | {free['objective']:.4f} | "
            f"{free['peak_acceleration']:.0f} | {free['peak_torque']:.3f} | {f - free['objective']:+.4f} |"
        )
    return lines


VIEWER_SHOT = "viewer/{stem}_3_played.png"  # scripts/viewer_check.py LOG --out OUT/viewer, after Play


def summary_lines(data: dict, verdicts: dict, out: Path | None = None) -> list[str]:
    """The screen a reviewer reads first: per case the best optimum, its f against the paper's
    (section 6; none for a case the paper does not optimise) and the verdict of its replay in
    MuJoCo, with its log, video and result; then the viewer screenshot of the first case, shown
    when ``out`` holds one (the job opens no browser: see :data:`VIEWER_SHOT`)."""
    paper = data.get("paper_calibration", {}).get("cases", {})
    lines = [
        "## Summary",
        "",
        "| case | best optimum | f | paper's f | replay in MuJoCo | files |",
        "|---|---|---|---|---|---|",
    ]
    for key, c in data["cases"].items():
        f, paper_f = c["objective"][c["best_method"]], paper.get(key, {}).get("paper", {}).get("f")
        verdict = verdicts[key]
        judged = (
            "all figures within tolerance"
            if verdict.all_passed
            else "**fails** " + ", ".join(f"`{name}`" for name in verdict.failed)
        )
        lines.append(
            f"| {c['name']} | {c['best_method']}, T = {c['T']:.4f} s | {f:.5f} | "
            + (f"{paper_f:.5f}" if paper_f is not None else "none")
            + f" | {judged} | "
            f"[log]({c['log']}), [video]({c['video']}), [result]({c['results'][c['best_method']]}) |"
        )
    lines += [
        "",
        "f = K1 E/E0 + K2 T/T0 (eq. 13) of the case's validated optimum; the tables below give every",
        "method, the calibrated model and every figure of each replay.",
    ]
    if data["cases"]:
        first = next(iter(data["cases"].values()))
        shot = VIEWER_SHOT.format(stem=Path(first["log"]).stem)
        shown = (
            out is not None
            and (out / shot).is_file()  # and of this run's log, not an older one
            and (out / shot).stat().st_mtime >= (out / first["log"]).stat().st_mtime
        )
        lines += [
            "",
            f"Seen in Foxglove Studio 1.48 (headless chromium, the shipped layout, after Play): "
            f"`python3 scripts/viewer_check.py {first['log']} --out viewer` in this folder writes "
            + (f"[{shot}]({shot})" if shown else f"`{shot}`")
            + " and checks it; the job itself opens no browser (a minute a log, past its time budget).",
        ]
        if shown:
            lines += ["", f"![{first['name']} in Foxglove]({shot})"]
    return lines + [""]


def report_markdown(data: dict, verdicts: dict, out: Path | None = None) -> str:
    """The report of a reproduction: its data and the verdict of each case's validated optimum
    (``{key: Verdict}``); ``out``, its folder, where a viewer screenshot may be shown."""
    numbers = list(data["cases"])
    lines = [
        "# CaPaMan: optimal trajectories reproduced and cross-validated in MuJoCo",
        "",
        "Saramago, Rosa and Oliveira, *Optimal trajectory of a parallel structure for different combinations",
        f"of the input angles*, section 6, rerun on the model `{data['settings']['model']}`"
        + _calibration_words(data["settings"]["calibration"])
        + (" (**quick run: small budgets**)." if data["quick"] else "."),
        "",
    ]
    lines += summary_lines(data, verdicts, out)
    lines += [
        "## Optimisation: the paper's table beside ours",
        "",
        "The objective is eq. 13, f = K1 E/E0 + K2 T/T0, with E the absolute actuator work. Our joules are",
        "not the paper's: its dimensions, masses and units are unknown (`docs/cases.md`), so compare the",
        "optimal times, the relative energy change and f; the next section explains the gap and reproduces",
        "the paper's table on a model calibrated to its own numbers.",
        "",
        "```",
    ]
    lines += data["comparison"] + ["```", "", f"Wall times (s) measured on {machine_line(data)}", ""]
    failed = [k for k, ok in data["bounds_on_finer_grid"].items() if not ok]
    lines += [
        (
            "Every optimum, here and on the calibrated model below, keeps alpha_k within [alpha_k^l, alpha_k^u] "
            "on a grid ten times finer than the optimiser's."
            if not failed
            else f"**Angle bounds broken on the finer grid by: {', '.join(failed)}.**"
        ),
        "",
    ]
    lines += paper_calibration_markdown(data, verdicts)
    lines += [
        "## Cross-validation of each optimum in MuJoCo",
        "",
        "Each case's best optimum (the lowest f on the check grid of every method and basis above, each",
        "optimised under the robot's motor, joint and servo limits) is replayed in the closed-chain MJCF",
        "model, and these verdicts decide the exit status. The replay: inverse replay, a",
        "feedback-alone servo with no analytic input, feed-forward plus a soft servo, and open loop",
        "(`validate/verdict.py` gives each tolerance and its reason). Every figure is taken at the",
        "model's own timestep with its own integrator (RK4, the plan looked up at every stage); the",
        "feedback-alone torque and tracking figures leave out the start window in which the servo answers",
        "the step in planned acceleration at t = 0, derived from the servo's bandwidth, and the whole",
        "motion is reported beside them.",
        "",
    ]
    lines += figure_table({key: verdicts[key] for key in numbers}, {key: data["cases"][key]["name"] for key in numbers})
    lines += [""] + limits_cost_lines(data["cases"])
    lines += [
        "",
        "### Zero end accelerations (`--rest accel`)",
        "",
        "The paper's splines start and stop at rest with zero rates but not zero accelerations, so an",
        "optimum starts with a step in acceleration that no servo follows at once (the start window",
        "above). The same optimisers with zero end accelerations as well (the first and last three",
        "control points at the end angles, six free control points per leg, `capaman optimize --rest accel`)",
        "give optima a servo follows from rest: their feedback-alone figure holds over the whole motion,",
        "with no start window. E0 and T0 are the paper's in both.",
        "",
    ]
    lines += rest_accel_lines(data)
    rest_keys = [key for key in verdicts if key.endswith("_restaccel")]
    lines += ["", "Every figure of the rest-accel optima:", ""]
    lines += figure_table(
        {key: verdicts[key] for key in rest_keys},
        {key: data["cases"][key.removesuffix("_restaccel")]["name"] + " rest accel" for key in rest_keys},
    )
    lines += [
        "",
        (
            "**All validation figures of the validated optima within tolerance.**"
            if data["all_passed"]
            else "**Some validation figures of the validated optima exceed their tolerance.**"
        ),
        "",
    ]
    lines += [
        "## Each case: angles, path, torques",
        "",
        "Crank angles against time (the paper's Fig. 3, 5, 6, 8, 9), the platform centre's path with equal",
        "scales on the three axes (Fig. 4, 7), and the analytic torque against MuJoCo's for the best optimum.",
        "A curve that another one covers is named in the legend. Each log opens in Foxglove with the",
        "repository's layout `foxglove/capaman.layout.json`; each video plays the motion slowed down, with",
        "the first and last pose held half a second.",
        "",
    ]
    for n in numbers:
        c = data["cases"][n]
        lines += [
            f"### {c['name']}: {c['best_method']} optimum, T = {c['T']:.4f} s, E = {c['energy']['absolute']:.4f} J",
            "",
            f"Log [{c['log']}]({c['log']}) ({c['log_bytes'] / 1024:.0f} KiB); video [{c['video']}]({c['video']}) "
            f"({c['video_frames']} frames, {c['video_seconds']:.1f} s on screen at {speed_label(c['video_speed'])}); "
            "results "
            + ", ".join(
                [f"[{m}]({p})" for m, p in c["results"].items()]
                + [f"[{m}, rest accel]({p})" for m, p in c["rest_accel"]["results"].items()]
            )
            + ".",
            "",
        ]
        lines += _figure(c["figures"]["angles"], f"{c['name']}: crank angles")
        lines += _figure(c["figures"]["path"], f"{c['name']}: path of the platform centre")
        lines += _figure(c["figures"]["torque"], f"{c['name']}: analytic against simulated torque")
    lines += [
        "## Energy-time fronts",
        "",
        "Minimum energy at fixed duration (epsilon-constraint) and NSGA-II; hypervolume on (E/E0, T/T0)",
        "up to the reference point (2, 4).",
        "",
        "| case | epsilon-constraint | NSGA-II | initial shape, time-scaled | figure |",
        "|---|---|---|---|---|",
    ]
    for _n, front in data["fronts"].items():
        hv = front["hypervolume"]
        lines.append(
            f"| {front['name']} | {hv['epsilon_constraint']:.4f} | {hv['nsga2']:.4f} | {hv['time_scaling']:.4f} | "
            f"[{front['figure']}]({front['figure']}) |"
        )
    lines.append("")
    for front in data["fronts"].values():
        lines += _figure(front["figure"], f"{front['name']}: energy-time front")
    lines += [
        "## Timings",
        "",
        f"Measured on {machine_line(data)}",
        "",
        "| case | timescale (s) | GA (s) | SLSQP (s) | CMA-ES (s) "
        "| replay, validation, log (s) | video (s) | figures (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in numbers:
        w = data["cases"][n]["wall_time"]
        lines.append(
            f"| {data['cases'][n]['name']} | "
            + " | ".join(
                f"{w[k]:.2f}"
                for k in ("timescale", "ga", "slsqp", "cmaes", "replay_and_validation", "video", "figures")
            )
            + " |"
        )
    lines += [
        "",
        "Fronts: "
        + ", ".join(f"{f['name']} {f['wall_time']:.1f} s ({f['durations']} durations)" for f in data["fronts"].values())
        + ".",
        "Calibrated table, the four methods (and the GA's other seeds): "
        + ", ".join(
            f"{c['name']} {sum(m['wall_time'] for m in c['methods'].values()):.1f} s"
            + (f" (+{sum(c['ga_seeds']['wall_time'][1:]):.1f} s)" if len(c["ga_seeds"]["f"]) > 1 else "")
            for c in data["paper_calibration"]["cases"].values()
        )
        + ".",
        f"Whole run: {data['wall_time']:.0f} s.",
        "",
    ]
    lines += [
        "## Settings and versions",
        "",
        "```",
        json.dumps({"settings": data["settings"], "versions": data["versions"], "machine": data["machine"]}, indent=1),
        "```",
        "",
    ]
    return "\n".join(lines)
