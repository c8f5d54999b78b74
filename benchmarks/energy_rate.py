"""Trajectory evaluations per second, side by side: the absolute work of full trajectories (N_p = 80,
three legs, 201 samples, a population around case 3's initial trajectory) by numpy (the one
implementation, dense basis product or 4-tap gather), JAX (the same code, jit with the batch axes
carried through, or lax.map one trajectory at a time), at batches of 1, 200 and 2000, on one core
and on every core this process may use. Also the cost of one exact gradient against today's central
differences.

    python3 benchmarks/energy_rate.py [--seconds 1.0] [--reps 3] [--batches 1,200,2000]

Each core count runs in a child process of its own (CPU affinity, and BLAS and XLA held to
that many threads before they load). Prints the figures; asserts nothing. Cells are wall-clock
evaluations/s, the best of the repeats, and in brackets evaluations per CPU-second of the process
(on a shared machine the second says what the code costs, the first what it got).
"""

import argparse
import json
import os
import subprocess
import sys
import time

IMPLEMENTATIONS = (
    "numpy, dense basis product (default)",
    "numpy, 4-tap gather",
    "JAX jit, batch axes",
    "JAX jit, lax.map over trajectories",
)


def worker(args):
    """Measure every implementation on the cores this process was given; JSON lines on stdout."""
    import numpy as np

    from capaman_sim.cases import load_case
    from capaman_sim.evaluation import energy_and_validity, finite_energy
    from capaman_sim.model import RobotParameters
    from optimize import gradients

    params = RobotParameters.load()
    base = load_case(3).initial_trajectory(n_points=80)
    rng = np.random.default_rng(0)
    populations = {
        B: (base.control_points + rng.normal(0, 0.01, (B, 3, 82)), rng.uniform(0.3, 1.0, B))
        for B in map(int, args.batches.split(","))
    }
    S = 201

    def numpy_energy(taps):
        return lambda c, T: finite_energy(*energy_and_validity(params, c, T, S, "absolute", taps=taps))

    functions = {
        IMPLEMENTATIONS[0]: numpy_energy(False),
        IMPLEMENTATIONS[1]: numpy_energy(True),
        IMPLEMENTATIONS[2]: lambda c, T: gradients.batch_energy(params, c, T, S, "absolute"),
        IMPLEMENTATIONS[3]: lambda c, T: gradients.batch_energy(params, c, T, S, "absolute", loop=True),
    }

    for name, function in functions.items():
        for B, (control, T) in populations.items():
            reference = functions[IMPLEMENTATIONS[0]](control, T)
            start = time.perf_counter()
            first = function(control, T)  # compiles (or loads from a cache) where it must
            first_call = time.perf_counter() - start
            error = float(np.max(np.abs(first - reference) / reference))
            rates, per_cpu = [], []
            for _ in range(args.reps):
                count, wall, cpu = 0, time.perf_counter(), time.process_time()
                while time.perf_counter() - wall < args.seconds:
                    function(control, T)
                    count += B
                rates.append(count / (time.perf_counter() - wall))
                per_cpu.append(count / max(time.process_time() - cpu, 1e-9))
            print(
                json.dumps(
                    {
                        "name": name,
                        "batch": B,
                        "rate": max(rates),
                        "per_cpu_second": max(per_cpu),
                        "first_call_s": first_call,
                        "max_rel_vs_numpy": error,
                    }
                ),
                flush=True,
            )

    # one exact gradient of f (N_p = 80, case 3: 235 genes) against 2 n + 1 numpy evaluations
    from optimize.methods import Tracker, finite_difference_gradient
    from optimize.problem import TrajectoryProblem

    problem = TrajectoryProblem(params, load_case(3))
    x = problem.initial_x(0.35)
    exact = gradients.ExactObjective(problem)
    exact(x)
    tracker = Tracker(problem, 10**9, "benchmark")
    for label, call in (
        ("exact gradient (JAX reverse mode)", lambda: exact(x)),
        (
            "central differences (2 n + 1 = 471 numpy evaluations, one batch)",
            lambda: finite_difference_gradient(tracker.penalised_f, x),
        ),
    ):
        call()
        count, wall = 0, time.perf_counter()
        while time.perf_counter() - wall < args.seconds:
            call()
            count += 1
        print(json.dumps({"gradient": label, "ms": 1e3 * (time.perf_counter() - wall) / count}), flush=True)


def child_environment(cores: int) -> dict:
    env = dict(os.environ)
    for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[variable] = str(cores)
    if cores == 1:  # XLA's CPU client: no intra-op thread pool
        env["XLA_FLAGS"] = (
            env.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        ).strip()
    return env


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="per repeat")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--batches", default="1,200,2000")
    parser.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        cpus = sorted(os.sched_getaffinity(0))[: args.worker]
        os.sched_setaffinity(0, cpus)
        return worker(args)
    usable = len(os.sched_getaffinity(0))
    counts = sorted({1, usable})
    results, gradients = {}, {}
    for cores in counts:
        print(f"measuring on {cores} core{'s' if cores > 1 else ''} ...", file=sys.stderr, flush=True)
        command = [
            sys.executable,
            __file__,
            "--worker",
            str(cores),
            "--seconds",
            str(args.seconds),
            "--reps",
            str(args.reps),
            "--batches",
            args.batches,
        ]
        run = subprocess.run(command, capture_output=True, text=True, env=child_environment(cores))
        if run.returncode != 0:
            sys.exit(f"energy_rate: the {cores}-core measurement failed:\n{run.stderr}")
        for line in run.stdout.splitlines():
            row = json.loads(line)
            if "gradient" in row:
                gradients[(row["gradient"], cores)] = row["ms"]
            else:
                results[(row["name"], row["batch"], cores)] = row
    batches = [int(b) for b in args.batches.split(",")]
    load = os.getloadavg()
    print(
        f"absolute work, N_p = 80, 201 samples; evaluations/s (per CPU-second in brackets); "
        f"{usable} usable CPUs, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}"
    )
    header = "".join(f" | B={B} {c}c".ljust(22) for c in counts for B in batches)
    print(f"{'implementation':<38}{header}")
    for name in IMPLEMENTATIONS:
        cells = []
        for cores in counts:
            for B in batches:
                row = results[(name, B, cores)]
                cells.append(f" | {row['rate']:7.0f} [{row['per_cpu_second']:6.0f}]".ljust(22))
        print(f"{name:<38}" + "".join(cells))
    print("first call (compile, or load from the persistent cache) and agreement with numpy:")
    for name in IMPLEMENTATIONS:
        rows = [results[key] for key in results if key[0] == name]
        if rows:
            print(
                f"  {name:<38} first call {max(r['first_call_s'] for r in rows):6.2f} s; "
                f"max relative difference {max(r['max_rel_vs_numpy'] for r in rows):.1e}"
            )
    print("one gradient of f, N_p = 80, case 3 (235 genes):")
    for (label, cores), ms in sorted(gradients.items(), key=lambda item: (item[0][1], item[0][0])):
        print(f"  {cores} core{'s' if cores > 1 else ' '}: {label:<66} {ms:8.2f} ms")
    best_200 = max(results[key]["rate"] for key in results if key[1] == 200)
    print(f"goal 50,000 evaluations/s at a batch of 200: best here {best_200:.0f}/s")


if __name__ == "__main__":
    main()
