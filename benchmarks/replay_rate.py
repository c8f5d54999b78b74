"""Replay speed: simulated seconds per wall second of the recorded dynamic replay (settling
included, with the model's integrator: RK4, controls set at every stage), beside the raw mj_step
rate of the same model with nothing recorded (its servos holding the keyframe's pose: a target of
0 rad would throw the model off at once and time MuJoCo's reset instead), and the inverse replay's
samples per second; then what ``capaman replay 3 --T 3 --dt 0.0001``, run as a user runs it (a
process of its own), spends before its first simulated step (from the interpreter's start:
imports, the model, the checks, the plan on the stage grid, the inverse replay) beside the time of
its three simulations, and the Pinocchio figure's time. Wall and CPU seconds, with the load
average.

    python3 benchmarks/replay_rate.py [--case 4] [--repeat 3]

Prints the figures; asserts nothing.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from capaman_sim.cases import load_case
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model
from capaman_sim.simulation.dynamic import dynamic_replay, servo_model
from capaman_sim.simulation.inverse import inverse_replay
from capaman_sim.simulation.plan import plan_motion, plan_simulation
from capaman_sim.simulation.settings import DEFAULT_GAINS, DEFAULT_SETTLE


def best_of(repeat, run):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


class Clock:
    """Wall and CPU seconds of a block."""

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


# run as the command itself in a child process: times from the interpreter's start to its first
# simulated step (mj_step of the settling), the plan and the inverse replay inside it, and the rest
# of the replays (the three simulations) until replay_trajectory returns
CHILD = """
import time

clock = lambda: (time.perf_counter(), time.process_time())
marks = {"start": (time.perf_counter(), 0.0)}  # CPU time counts from the process's start

import json, sys
import mujoco
import capaman_sim.simulation.replay as replay
step = mujoco.mj_step


def first_step(model, data, *rest):
    marks.setdefault("first_step", clock())
    mujoco.mj_step = step
    return step(model, data, *rest)


def timed(module, name):
    original = getattr(module, name)

    def run(*args, **kwargs):
        begin = marks[name + "_start"] = clock()
        result = original(*args, **kwargs)
        marks[name] = [b - a for a, b in zip(begin, clock())]
        marks[name + "_end"] = clock()
        return result

    setattr(module, name, run)


for name in ("plan_simulation", "inverse_replay", "replay_trajectory"):
    timed(replay, name)
mujoco.mj_step = first_step
from capaman.cli import main

marks["main"] = clock()
code = main(sys.argv[2:])
with open(sys.argv[1], "w") as out:
    json.dump({**marks, "code": code}, out)
"""


def long_replay(case="3", T=3.0, dt=1e-4):
    """``capaman replay 3 --T 3 --dt 0.0001`` as the command runs, in a child process: what it
    spends before its first simulated step (from the interpreter's start: imports, the model, the
    checks, the plan on the stage grid, the inverse replay) beside the time of its three
    simulations; the inverse replay's rate; then the Pinocchio figure alone, in this process."""
    with tempfile.TemporaryDirectory() as folder:
        marks_path = Path(folder) / "marks.json"
        argv = [sys.executable, "-c", CHILD, str(marks_path), "replay", case, "--T", f"{T:g}", "--dt", f"{dt:g}"]
        subprocess.run(argv, check=True, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        marks = json.loads(marks_path.read_text())

    def between(first, last):  # (wall, CPU) s from mark first to mark last
        return tuple(b - a for a, b in zip(marks[first], marks[last], strict=True))

    simulate = between("first_step", "replay_trajectory_end")
    before = {
        "start": "the interpreter's start",
        "main": "the command's start",
        "replay_trajectory_start": "the replays' start",
    }
    planning, inverse = marks["plan_simulation"], marks["inverse_replay"]
    model = load_model()
    params = RobotParameters.from_model(model)
    trajectory = load_case(case).initial_trajectory(duration=T)
    plan = plan_simulation(params, trajectory, dt)
    samples = len(plan.t)
    print(f"capaman replay {case} --T {T:g} --dt {dt:g} ({samples} samples), wall (CPU) s:")
    print(f"  the three simulations          : {simulate[0]:6.2f} ({simulate[1]:.2f})")
    for mark, label in before.items():
        prepare = between(mark, "first_step")
        print(
            f"  before the first simulated step: {prepare[0]:6.2f} ({prepare[1]:.2f}) from {label}: "
            f"{prepare[0] / simulate[0]:.1%} of the simulations' wall time, {prepare[1] / simulate[1]:.1%} of their "
            "CPU time (goal: at most 25 %)"
        )
    print(
        f"  of it the plan {planning[0]:.2f} ({planning[1]:.2f}), the inverse replay {inverse[0]:.2f} "
        f"({inverse[1]:.2f}): {samples / inverse[0]:.0f} samples per s ({samples / inverse[1]:.0f} per CPU s)"
    )
    from validate.pinocchio_check import available, pinocchio_torques

    if available():
        with Clock() as pinocchio:
            pinocchio_torques(DEFAULT_MODEL_PATH, params, plan)
        print(
            f"  Pinocchio figure               : {pinocchio.wall:6.2f} ({pinocchio.cpu:.2f}): "
            f"{samples / pinocchio.wall:.0f} samples per s ({samples / pinocchio.cpu:.0f} per CPU s)"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="4")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    model = load_model()
    params = RobotParameters.from_model(model)
    trajectory = load_case(args.case).initial_trajectory()
    T, h = float(trajectory.duration), model.opt.timestep
    steps = int(round(T / h)) + 1
    settle = DEFAULT_SETTLE

    sim = servo_model(model, params, "feedback", DEFAULT_GAINS["feedback"], h, None)
    data = mujoco.MjData(sim)

    cranks = [sim.jnt_qposadr[sim.actuator_trnid[a, 0]] for a in params.layout.actuators]

    def raw():
        mujoco.mj_resetDataKeyframe(sim, data, 0)
        data.ctrl[params.layout.actuators] = data.qpos[cranks]  # the servos hold the keyframe's pose
        for _ in range(steps + int(round(settle / h))):
            mujoco.mj_step(sim, data)

    raw_time = best_of(args.repeat, raw)
    replay_time = best_of(args.repeat, lambda: dynamic_replay(model, params, trajectory, "feedback"))
    plan = plan_motion(params, trajectory, np.arange(steps) * h)
    inverse_cpu = time.process_time()
    inverse_time = best_of(args.repeat, lambda: inverse_replay(model, params, plan))
    inverse_cpu = (time.process_time() - inverse_cpu) / args.repeat
    simulated = T + settle
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name
    print(
        f"case {args.case}: T = {T} s (+ {settle} s settling), timestep {1e3 * h:g} ms, {integrator}, "
        f"{steps} recorded steps"
    )
    print(f"  raw mj_step, nothing recorded : {simulated / raw_time:8.1f} simulated s per wall s")
    print(
        f"  dynamic replay, recorded      : {simulated / replay_time:8.1f} simulated s per wall s "
        f"({replay_time:.3f} s wall for the {T} s trajectory)"
    )
    print(f"  recording keeps {raw_time / replay_time:.0%} of the raw rate")
    print(
        f"  inverse replay                : {steps / inverse_time:8.0f} samples per s "
        f"({steps / inverse_cpu:.0f} per CPU s, mean of {args.repeat})"
    )
    long_replay()
    print("load average (1, 5, 15 min): " + " / ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
