"""Optimiser speed: per case and method, wall and CPU time, and the evaluations and wall time to come
within 1e-3 of the best f any method found for that case.

    python3 benchmarks/optimizers.py [--cases 1,2,3,4,5] [--methods timescale,ga,slsqp,cmaes]

Prints the figures and the load average; asserts nothing. One process (the GA's population is one
numpy batch). On a shared machine CPU seconds say what a run costs; its wall time (the result's
``wall_time``, which leaves out SLSQP's one-off compilation) says how long it waited as well.
"""

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from capaman_sim.cases import load_case  # noqa: E402
from capaman_sim.model import RobotParameters  # noqa: E402
from optimize.methods import METHODS, run_method  # noqa: E402


def reach(history, target):
    """(evaluations, wall s) of the first history row at or below ``target``, or None."""
    for evaluations, best, wall in history:
        if best <= target:
            return evaluations, wall
    return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="1,2,3,4,5")
    parser.add_argument("--methods", default=",".join(METHODS))
    args = parser.parse_args()
    params = RobotParameters.load()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    print(f"{'case':<5}{'method':<11}{'f':>10}{'evals':>8}{'wall s':>8}{'CPU s':>8}  {'to within 1e-3 of best f':>28}")
    for number in args.cases.split(","):
        case = load_case(number)
        results, cpu = {}, {}
        for method in args.methods.split(","):
            start = time.process_time()
            results[method] = run_method(method, params, case, seed=0)
            cpu[method] = time.process_time() - start
        best = min(r.objective for r in results.values())
        for method, r in results.items():
            hit = reach(r.history, best + 1e-3)
            to_best = f"{hit[0]:8d} evals {hit[1]:7.2f} s" if hit else "not reached"
            print(
                f"{number:<5}{method:<11}{r.objective:10.5f}{r.evaluations:8d}{r.wall_time:8.2f}{cpu[method]:8.2f}  "
                f"{to_best:>28}"
            )
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
