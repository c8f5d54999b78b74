"""Replay speed: simulated seconds per wall second of the recorded dynamic replay (settling
included, with the model's integrator: RK4, controls set at every stage), beside the raw mj_step
rate of the same model with nothing recorded (its servos holding the keyframe's pose: a target of
0 rad would throw the model off at once and time MuJoCo's reset instead), and the inverse replay's
samples per second; then what ``capaman replay 3 --T 3 --dt 0.0001`` spends before its first
simulated step (the checks, the plan on the stage grid, the inverse replay) beside the time of its
three simulations, and the Pinocchio figure's time. Wall and CPU seconds, with the load average.

    python3 benchmarks/replay_rate.py [--case 4] [--repeat 3]

Prints the figures; asserts nothing.
"""

import argparse
import os
import time

import mujoco
import numpy as np

from capaman_sim.cases import load_case
from capaman_sim.evaluation import CHECK_SAMPLES, check_trajectory
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model
from capaman_sim.simulation.dynamic import dynamic_replay, servo_model
from capaman_sim.simulation.inverse import inverse_replay
from capaman_sim.simulation.plan import plan_motion, plan_simulation
from capaman_sim.simulation.servo import check_timestep
from capaman_sim.simulation.settings import DEFAULT_GAINS, DEFAULT_SETTLE, MODES, ReplaySettings
from capaman_sim.trajectory import check_bounds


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


def long_replay(model, params, case="3", T=3.0, dt=1e-4):
    """``capaman replay 3 --T 3 --dt 0.0001``'s preparation (its checks, the plan, the inverse
    replay: everything before the first simulated step) and its three simulations, timed."""
    trajectory = load_case(case).initial_trajectory(duration=T)
    settings = ReplaySettings(timestep=dt).resolved(model)
    with Clock() as prepare:
        check_trajectory(params, trajectory)
        check_bounds(trajectory, load_case(case).lower, load_case(case).upper, CHECK_SAMPLES)
        for mode in MODES:
            check_timestep(params, trajectory, settings.gains[mode], dt, mode)
        with Clock() as planning:
            plan = plan_simulation(params, trajectory, dt)
        with Clock() as inverse:
            inverse_replay(model, params, plan)
    with Clock() as simulate:
        for mode in MODES:
            dynamic_replay(model, params, trajectory, mode, settings, plan=plan)
    from validate.pinocchio_check import available, pinocchio_torques

    pinocchio = None
    if available():
        with Clock() as pinocchio:
            pinocchio_torques(DEFAULT_MODEL_PATH, params, trajectory, plan.t)
    samples = len(plan.t)
    print(f"capaman replay {case} --T {T:g} --dt {dt:g} ({samples} samples), wall (CPU) s:")
    print(
        f"  before the first simulated step: {prepare.wall:6.2f} ({prepare.cpu:.2f}); of it the plan "
        f"{planning.wall:.2f} ({planning.cpu:.2f}), the inverse replay {inverse.wall:.2f} ({inverse.cpu:.2f}): "
        f"{samples / inverse.wall:.0f} samples per s ({samples / inverse.cpu:.0f} per CPU s)"
    )
    print(f"  the three simulations          : {simulate.wall:6.2f} ({simulate.cpu:.2f})")
    print(
        f"  preparation / simulation       : {prepare.wall / simulate.wall:6.1%} wall, "
        f"{prepare.cpu / simulate.cpu:.1%} CPU (goal: at most 25 %)"
    )
    if pinocchio is not None:
        print(
            f"  Pinocchio figure               : {pinocchio.wall:6.2f} ({pinocchio.cpu:.2f}): "
            f"{samples / pinocchio.wall:.0f} samples per s"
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
    long_replay(model, params)
    print("load average (1, 5, 15 min): " + " / ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
