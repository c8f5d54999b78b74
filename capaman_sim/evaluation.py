"""Evaluate one trajectory: torques, platform motion and energies on a time grid.

This is what ``capaman evaluate`` prints and writes; its JSON format is documented in the README.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import _rnea, rnea
from .energy import MEASURES, energies, energy
from .kinematics import rotation_to_quaternion
from .model import RobotParameters
from .trajectory import CubicBSplineTrajectory, TrajectorySamples

DEFAULT_SAMPLES = 401


@dataclass
class TrajectoryEvaluation:
    """A single trajectory evaluated on ``samples`` uniform time samples (shapes (S,) or (S, k))."""

    trajectory: CubicBSplineTrajectory
    samples: TrajectorySamples
    tau: np.ndarray  # (S, 3) N m
    tau_platform: np.ndarray  # (S, 3) N m
    tau_legs: np.ndarray  # (S, 3) N m
    leg_forces: np.ndarray  # (S, 3, 3) N
    platform_position: np.ndarray  # (S, 3) m
    platform_quaternion: np.ndarray  # (S, 4) w, x, y, z
    energy: dict  # measure -> float, units in capaman_sim.energy.MEASURES

    @property
    def duration(self) -> float:
        return float(self.trajectory.duration)

    @property
    def peak_torque(self) -> np.ndarray:
        """max |tau_k| over the samples, per leg (N m)."""
        return np.max(np.abs(self.tau), axis=0)

    def to_json(self) -> dict:
        """The document written by ``capaman evaluate --json`` (see README)."""
        s = self.samples
        rows = [{"t": float(s.t[i]), "alpha": s.alpha[i].tolist(), "alpha_dot": s.alpha_dot[i].tolist(),
                 "alpha_ddot": s.alpha_ddot[i].tolist(), "tau": self.tau[i].tolist(),
                 "tau_platform": self.tau_platform[i].tolist(), "tau_legs": self.tau_legs[i].tolist(),
                 "platform_position": self.platform_position[i].tolist(),
                 "platform_quaternion": self.platform_quaternion[i].tolist()}
                for i in range(len(s.t))]
        return {"T": self.duration, "n_points": self.trajectory.n_points,
                "control_points": self.trajectory.control_points.tolist(),
                "energy": {k: float(v) for k, v in self.energy.items()},
                "energy_units": {k: unit for k, (unit, _) in MEASURES.items()},
                "peak_torque": self.peak_torque.tolist(), "samples": rows}


def evaluate_trajectory(params: RobotParameters, trajectory: CubicBSplineTrajectory,
                        samples: int = DEFAULT_SAMPLES) -> TrajectoryEvaluation:
    """Newton-Euler torques and every energy measure of one trajectory, on ``samples`` uniform
    time samples. Raises :class:`~capaman_sim.errors.WorkspaceError` if it leaves the workspace."""
    grid = trajectory.sample(samples)
    dyn = rnea(params, grid.alpha, grid.alpha_dot, grid.alpha_ddot)
    return TrajectoryEvaluation(
        trajectory=trajectory, samples=grid, tau=dyn.tau, tau_platform=dyn.tau_platform,
        tau_legs=dyn.tau_legs, leg_forces=dyn.leg_forces, platform_position=dyn.motion.pose.position,
        platform_quaternion=rotation_to_quaternion(dyn.motion.pose.rotation),
        energy={k: float(v) for k, v in energies(grid.t, dyn.tau, grid.alpha_dot).items()})


def trajectory_energy(params: RobotParameters, trajectory: CubicBSplineTrajectory, samples: int,
                      measure: str, check: bool = True) -> np.ndarray:
    """One energy measure for a whole batch of trajectories at once, shape batch_shape.

    With ``check=False`` a trajectory that leaves the workspace gets +inf instead of an error:
    the marker an optimiser needs to reject a candidate, never a NaN.
    """
    t, alpha, alpha_dot, alpha_ddot = trajectory.sample_leg_first(samples)
    tau_platform, tau_legs, _, motion = _rnea(params, alpha, alpha_dot, alpha_ddot, None, check)
    value = energy(t, tau_platform + tau_legs, alpha_dot, measure, leg_axis=0)
    if not check:
        feasible = np.all(motion.valid, axis=-1)
        value = np.where(feasible & np.isfinite(value), value, np.inf)
    return value


def format_summary(title: str, evaluation: TrajectoryEvaluation, measure: str) -> str:
    """The short table ``capaman evaluate`` prints: duration, every energy measure (the chosen
    one marked) and the peak torque per leg."""
    lines = [title,
             f"  duration T          {evaluation.duration:10.4f} s   "
             f"({len(evaluation.samples.t)} samples, N_p = {evaluation.trajectory.n_points})"]
    for name, (unit, description) in MEASURES.items():
        mark = "*" if name == measure else " "
        lines.append(f"{mark} {name + ' energy':<18}{evaluation.energy[name]:12.6g} {unit:<10} {description}")
    peaks = "  ".join(f"{x:9.5f}" for x in evaluation.peak_torque)
    lines.append(f"  peak |tau| per leg  {peaks}  N m")
    return "\n".join(lines)
