"""Trajectory evaluations per second: absolute energy of full trajectories (N_p = 80, three
legs) by the vectorised Newton-Euler model, one at a time and in batches (a GA population).

    python3 benchmarks/energy_rate.py [--samples 201] [--batch 200] [--seconds 3]

Prints the figures; asserts nothing. Set OMP/OPENBLAS threads to 1 for a one-core figure.
"""

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from capaman_sim.cases import load_case  # noqa: E402
from capaman_sim.evaluation import trajectory_energy  # noqa: E402
from capaman_sim.model import RobotParameters  # noqa: E402
from capaman_sim.trajectory import CubicBSplineTrajectory  # noqa: E402


def rate(params, trajectory, samples, seconds):
    """Trajectories evaluated per second over at least ``seconds`` of wall time."""
    size = int(np.prod(trajectory.batch_shape)) if trajectory.batch_shape else 1
    trajectory_energy(params, trajectory, samples, "absolute", check=False)  # warm caches
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        trajectory_energy(params, trajectory, samples, "absolute", check=False)
        count += size
    return count / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=201)
    parser.add_argument("--batch", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    params = RobotParameters.load()
    base = load_case(3).initial_trajectory(n_points=80)
    rng = np.random.default_rng(0)
    population = CubicBSplineTrajectory(
        base.control_points + rng.normal(0, 0.01, (args.batch, 3, base.n_points + 2)),
        rng.uniform(0.3, 1.0, args.batch))
    single = rate(params, base, args.samples, args.seconds)
    batched = rate(params, population, args.samples, args.seconds)
    print(f"N_p = {base.n_points}, {args.samples} time samples, absolute energy, one process")
    print(f"  single trajectories : {single:10.0f} evaluations/s")
    print(f"  batches of {args.batch:<4d}     : {batched:10.0f} evaluations/s")
    print(f"  paper's GA budget (200 x 200 = 40000 evaluations): {40000 / batched:.1f} s")


if __name__ == "__main__":
    main()
