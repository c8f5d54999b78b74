"""The GA's CPU time, and the part of it spent inside the objective's evaluations, on one case.

    python3 benchmarks/ga_overhead.py [--case 1] [--seeding uniform|initial] [--repeat 2]

``--seeding`` defaults to the run's own (``optimize.methods.default_seeding``: "initial" under the
model's limits, where a uniform first population holds no feasible motion).

Prints the figures; asserts nothing. A short warm-up run comes first (caches, compilation), then
``--repeat`` runs of the default 200 x 200, seed 0. "outside" is everything else a run does: the
generations' operators and bookkeeping, pymoo's frame, and the result's scoring on the check grid.
"""

import argparse
import time

import optimize.problem
from capaman_sim.cases import load_case
from capaman_sim.model import RobotParameters
from optimize.methods import run_ga


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="1")
    parser.add_argument("--seeding", default=None, choices=("uniform", "initial"))
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    inside = [0.0]
    evaluate = optimize.problem.PymooProblem._evaluate

    def timed(self, x, out, *more, **kwargs):
        start = time.process_time()
        evaluate(self, x, out, *more, **kwargs)
        inside[0] += time.process_time() - start

    optimize.problem.PymooProblem._evaluate = timed
    params, case = RobotParameters.load(), load_case(args.case)
    run_ga(params, case, seed=0, budget=2000, seeding=args.seeding)  # warm-up
    for _ in range(args.repeat):
        inside[0] = 0.0
        start = time.process_time()
        result = run_ga(params, case, seed=0, seeding=args.seeding)
        total = time.process_time() - start
        print(
            f"{case.name} ga ({result.settings['seeding']}): CPU {total:.2f} s, in evaluations {inside[0]:.2f} s, "
            f"outside {total - inside[0]:.2f} s; {result.evaluations} evaluations, f = {result.objective:.4f}"
        )


if __name__ == "__main__":
    main()
