"""Replay speed: simulated seconds per wall second of the recorded dynamic replay (settling
included, with the model's integrator: RK4, controls set at every stage), beside the raw mj_step
rate of the same model with nothing recorded (its servos holding the keyframe's pose: a target of
0 rad would throw the model off at once and time MuJoCo's reset instead), and the inverse replay's
samples per second.

    python3 benchmarks/replay_rate.py [--case 4] [--repeat 3]

Prints the figures; asserts nothing.
"""

import argparse
import time

import mujoco
import numpy as np

from capaman_sim.cases import load_case
from capaman_sim.model import RobotParameters, load_model
from capaman_sim.simulation.replay import (DEFAULT_GAINS, DEFAULT_SETTLE, dynamic_replay, inverse_replay, plan_motion,
                                           servo_model)


def best_of(repeat, run):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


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
    inverse_time = best_of(args.repeat, lambda: inverse_replay(model, params, plan))
    simulated = T + settle
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name
    print(f"case {args.case}: T = {T} s (+ {settle} s settling), timestep {1e3 * h:g} ms, {integrator}, "
          f"{steps} recorded steps")
    print(f"  raw mj_step, nothing recorded : {simulated / raw_time:8.1f} simulated s per wall s")
    print(f"  dynamic replay, recorded      : {simulated / replay_time:8.1f} simulated s per wall s "
          f"({replay_time:.3f} s wall for the {T} s trajectory)")
    print(f"  recording keeps {raw_time / replay_time:.0%} of the raw rate")
    print(f"  inverse replay                : {steps / inverse_time:8.0f} samples per s")


if __name__ == "__main__":
    main()
