"""The main job, timed: ``capaman reproduce`` (or ``--quick``) run once, each stage's time beside
its goal, wall and CPU seconds of the whole with the load average; then each optimiser run once
on one case (the job's budgets) with the share of its time spent evaluating trajectories
(``TrajectoryProblem.evaluate``: the batched closed form, loop solve and Newton-Euler) against the
rest (the optimiser's own work per generation or iteration, and SLSQP's gradients).

    python3 benchmarks/main_job.py [--quick] [--out DIR] [--case 3] [--no-share]

A stage's time is the sum of its jobs' times where they ran (jobs run side by side on the worker
processes, so the stages add up to more than the wall time). Prints the figures; asserts nothing.
"""

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

GOALS = {False: 60.0, True: 20.0}  # s, the whole run on 2 idle CPUs (full, quick)
# a split of the whole run's goal over its stages, in shares of it (the stages overlap on the workers)
STAGE_SHARES = {
    "optimisers, the job's calibration": 0.25,
    "optimisers, rest accel": 0.1,
    "optimisers, without the robot's limits": 0.05,
    "replays, validation, logs": 0.1,
    "videos": 0.15,
    "figures": 0.1,
    "energy-time fronts": 0.2,
    "calibrated table (four methods, GA seeds)": 0.35,
}


def cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def stages(data: dict) -> dict:
    """Seconds per stage of a reproduction's data (``reproduce.json``)."""
    cases = data["cases"].values()
    optimisers = {m: sum(c["wall_time"][m] for c in cases) for m in ("timescale", "ga", "slsqp", "cmaes")}
    table = data["paper_calibration"]["cases"].values()
    return {
        "optimisers, the job's calibration": sum(optimisers.values()),
        "optimisers, rest accel": sum(sum(c["rest_accel"]["wall_time"].values()) for c in cases),
        "optimisers, without the robot's limits": sum(c["without_limits"]["wall_time"] for c in cases),
        "replays, validation, logs": sum(c["wall_time"]["replay_and_validation"] for c in cases),
        "videos": sum(c["wall_time"]["video"] for c in cases),
        "figures": sum(c["wall_time"]["figures"] for c in cases),
        "energy-time fronts": sum(f["wall_time"] for f in data["fronts"].values()),
        "calibrated table (four methods, GA seeds)": sum(
            sum(m["wall_time"] for m in c["methods"].values()) + sum(c["ga_seeds"]["wall_time"][1:]) for c in table
        ),
    }, optimisers


def evaluation_share(case_name: str, budgets: dict) -> list:
    """(method, run seconds, evaluation seconds, evaluations) of each optimiser on one case."""
    from capaman_sim.cases import load_case
    from capaman_sim.model import RobotParameters
    from optimize import problem as problem_module
    from optimize.methods import run_method

    spent = [0.0]
    evaluate = problem_module.TrajectoryProblem.evaluate

    def timed(self, *args, **kwargs):
        clock = time.perf_counter()
        try:
            return evaluate(self, *args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - clock

    params, case = RobotParameters.load(), load_case(case_name)
    rows = []
    problem_module.TrajectoryProblem.evaluate = timed
    try:
        run_method("slsqp", params, case, budget=budgets["slsqp"])  # compiles the gradient once, untimed
        for method, budget in budgets.items():
            spent[0] = 0.0
            clock = time.perf_counter()
            result = run_method(method, params, case, seed=0, budget=budget)
            rows.append((method, time.perf_counter() - clock, spent[0], result.evaluations))
    finally:
        problem_module.TrajectoryProblem.evaluate = evaluate
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="time 'capaman reproduce --quick'")
    parser.add_argument("--out", default=None, help="output folder (default: a temporary one)")
    parser.add_argument("--case", default="3", help="the case of the evaluation shares")
    parser.add_argument("--no-share", action="store_true", help="leave out the evaluation shares")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from capaman.pool import pipeline_workers
    from capaman.reproduce import FULL, QUICK, reproduce

    settings = QUICK if args.quick else FULL
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(args.out or scratch)
        cpu, wall = cpu_seconds(), time.perf_counter()
        data = reproduce(out, quick=args.quick)
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
    load_end = os.getloadavg()
    goal = GOALS[args.quick]
    seconds, optimisers = stages(data)
    print(
        f"capaman reproduce{' --quick' if args.quick else ''}: {pipeline_workers()} worker processes, "
        f"{os.cpu_count()} logical CPUs, load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end"
    )
    print(f"  {'stage':<44} {'time (s)':>9} {'goal (s)':>9}")
    for name, value in seconds.items():
        print(f"  {name:<44} {value:9.1f} {STAGE_SHARES[name] * goal:9.1f}")
    print("  of the first: " + ", ".join(f"{m} {v:.1f} s" for m, v in optimisers.items()))
    print(f"  {'whole run, wall':<44} {wall:9.1f} {goal:9.1f}")
    print(f"  {'whole run, CPU (all processes)':<44} {cpu:9.1f}")
    workers = pipeline_workers()
    print(f"  {f'CPUs kept busy: CPU / ({workers} x wall)':<44} {cpu / (workers * wall):9.0%}")
    print(f"  (the report's own figure: {data['wall_time']:.1f} s)")
    if args.no_share:
        return
    print(f"optimisers on case {args.case} alone, one process, the job's budgets: share of the run spent evaluating")
    for method, run, evaluating, evaluations in evaluation_share(args.case, settings["budgets"]):
        print(
            f"  {method:<10} {run:7.2f} s, {evaluations:6d} evaluations, evaluating {evaluating:6.2f} s "
            f"({evaluating / run:4.0%}), the rest {run - evaluating:6.2f} s"
        )
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
