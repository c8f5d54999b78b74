"""A planned trajectory sampled once for its replays (:class:`PlannedMotion`): crank angles,
platform motion, analytic (Newton-Euler) torques and the MJCF states on the simulation's step
grid (:func:`simulation_times`) and, for the integrator's stages, the plan on the half-step grid
(:func:`plan_simulation`); and the servo controls that follow it (:func:`servo_controls`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..dynamics import rnea
from ..errors import CapamanError
from ..kinematics import PlatformMotion
from ..model import RobotParameters
from ..trajectory import CubicBSplineTrajectory
from .assembly import mjcf_acceleration, mjcf_state
from .settings import ServoGains


def simulation_times(duration: float, timestep: float) -> np.ndarray:
    """The recorded step times n h, n = 0, 1, ..., up to and including ``duration`` but never
    beyond it: past T the plan is at rest, and a step there would compare the servo against a
    plan that has already stopped (a jump in acceleration, not a torque error)."""
    return np.arange(int(np.floor(duration / timestep + 1e-9)) + 1) * timestep


def servo_controls(mode: str, gains: ServoGains, alpha, alpha_dot, tau_ff) -> np.ndarray:
    """The controls (..., 3) of a ``mode`` servo with ``gains`` that follows crank angles
    ``alpha`` (rad) and rates ``alpha_dot`` (rad/s) with the torque ``tau_ff`` (N m) fed forward:
    the torque itself in open loop, else the position reference alpha + (kv/kp) alpha_dot +
    tau_ff/kp of the affine-bias servo (``capaman_sim.simulation.dynamic``)."""
    if mode == "open_loop":
        return np.asarray(tau_ff, dtype=float)
    return alpha + gains.kv / gains.kp * alpha_dot + tau_ff / gains.kp


@dataclass(frozen=True)
class PlannedMotion:
    """A trajectory sampled once at times ``t`` (n,) s: crank angles, rates and accelerations
    (n, 3) rad, rad/s, rad/s^2, the platform motion, the analytic (Newton-Euler) torques tau
    (n, 3) N m, and the MJCF states qpos (n, nq), qvel (n, nv), qacc (n, nv).

    A plan for a simulation (:func:`plan_simulation`) is sampled on its step grid t_n = n h and
    also holds the plan on the stage grid j h/2, j = 0 .. 2 n, that the integrator's stages read
    (``timestep`` h; ``stage_alpha``, ``stage_alpha_dot`` and ``stage_tau``, (2 n + 1, 3); even rows
    are the step samples, the last one is t_n + h, where the plan may already rest at its end)."""

    trajectory: CubicBSplineTrajectory
    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    motion: PlatformMotion
    tau: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    timestep: float | None = None
    stage_alpha: np.ndarray | None = None
    stage_alpha_dot: np.ndarray | None = None
    stage_tau: np.ndarray | None = None

    def stage_controls(self, mode: str, gains: ServoGains) -> np.ndarray:
        """The ``mode`` run's controls (2 n + 1, 3) on the stage grid (:func:`servo_controls`);
        raises :class:`CapamanError` on a plan sampled without its stage grid."""
        if self.stage_tau is None or self.stage_alpha is None or self.stage_alpha_dot is None:
            raise CapamanError("the planned motion was sampled without its stage grid (use plan_simulation)")
        tau_ff = np.zeros_like(self.stage_tau) if mode == "feedback" else self.stage_tau
        return np.ascontiguousarray(servo_controls(mode, gains, self.stage_alpha, self.stage_alpha_dot, tau_ff))


def plan_motion(params: RobotParameters, trajectory: CubicBSplineTrajectory, t) -> PlannedMotion:
    """Sample ``trajectory`` at times ``t`` (s) with everything the inverse replay needs."""
    t = np.asarray(t, dtype=float)
    alpha, alpha_dot, alpha_ddot = (trajectory(t, d) for d in range(3))
    dynamics = rnea(params, alpha, alpha_dot, alpha_ddot)
    motion = dynamics.motion
    qpos, qvel = mjcf_state(params, alpha, alpha_dot, motion)
    qacc = mjcf_acceleration(params, alpha, alpha_ddot, motion)
    return PlannedMotion(
        trajectory=trajectory,
        t=t,
        alpha=alpha,
        alpha_dot=alpha_dot,
        alpha_ddot=alpha_ddot,
        motion=motion,
        tau=dynamics.tau,
        qpos=qpos,
        qvel=qvel,
        qacc=qacc,
    )


def plan_simulation(params: RobotParameters, trajectory: CubicBSplineTrajectory, timestep: float) -> PlannedMotion:
    """The plan of a simulation at ``timestep`` h (s): sampled on its step times
    (:func:`simulation_times`) and, between them, at every t_n + h/2 and at the last t_n + h,
    which completes the stage grid (each time sampled once)."""
    t = simulation_times(float(trajectory.duration), timestep)
    plan = plan_motion(params, trajectory, t)
    between = np.append(t + 0.5 * timestep, t[-1] + timestep)
    alpha, rate, accel = (trajectory(between, d) for d in range(3))
    tau = rnea(params, alpha, rate, accel).tau
    stages = []
    for on_steps, off_steps in ((plan.alpha, alpha), (plan.alpha_dot, rate), (plan.tau, tau)):
        grid = np.empty((2 * len(t) + 1, 3))
        grid[0:-1:2], grid[1::2], grid[-1] = on_steps, off_steps[:-1], off_steps[-1]
        stages.append(grid)
    return replace(
        plan, timestep=float(timestep), stage_alpha=stages[0], stage_alpha_dot=stages[1], stage_tau=stages[2]
    )
