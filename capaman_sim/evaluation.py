"""Evaluate trajectories: torques, platform motion and energies on a time grid.

* :func:`evaluate_trajectory`: one trajectory in full (what ``capaman evaluate`` prints and
  writes; its JSON format is documented in the README);
* :func:`trajectory_energy`: one energy measure of a whole batch at once (what the optimisers
  call), by :func:`energy_and_validity`, the hot path written once for numpy and JAX;
* :func:`initial_energy`: E0 of a case, computed once per model;
* :func:`check_trajectory`: refuse, before any simulation, a trajectory the robot cannot follow;
* :func:`limit_figures`: one trajectory against the model's motor and joint limits (what
  ``capaman evaluate`` judges).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, replace

import numpy as np

from .arrays import namespace
from .dynamics import rnea, rnea_leg_first
from .energy import MEASURES, energies, energy
from .errors import CapamanError, TrajectoryError
from .kinematics import platform_motion, rotation_to_quaternion
from .model import RobotParameters
from .trajectory import DEFAULT_POINTS, EVALUATION_SAMPLES, CubicBSplineTrajectory, TrajectorySamples, spline_samples

SIMULATION_CHECK_SAMPLES = 2001  # grid on which a trajectory is checked before it is simulated
RANGE_SLACK = 1e-9  # rad: round-off allowed at a joint limit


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
    slider: np.ndarray  # (S, 3) slider travel s_k (m): limit_figures judges the slider ranges by it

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
        rows = [
            {
                "t": float(s.t[i]),
                "alpha": s.alpha[i].tolist(),
                "alpha_dot": s.alpha_dot[i].tolist(),
                "alpha_ddot": s.alpha_ddot[i].tolist(),
                "tau": self.tau[i].tolist(),
                "tau_platform": self.tau_platform[i].tolist(),
                "tau_legs": self.tau_legs[i].tolist(),
                "platform_position": self.platform_position[i].tolist(),
                "platform_quaternion": self.platform_quaternion[i].tolist(),
            }
            for i in range(len(s.t))
        ]
        return {
            **self.trajectory.to_dict(),
            "energy": {k: float(v) for k, v in self.energy.items()},
            "energy_units": {k: unit for k, (unit, _) in MEASURES.items()},
            "peak_torque": self.peak_torque.tolist(),
            "samples": rows,
        }

    def limits_json(self, params: RobotParameters) -> dict:
        """``limits`` (every :class:`LimitFigure`) and ``within_limits`` of the JSON document."""
        figures = limit_figures(params, self)
        return {"limits": [f.to_json() for f in figures], "within_limits": all(f.passed for f in figures)}


def without_ranges(params: RobotParameters) -> RobotParameters:
    """``params`` with no crank or slider range: the torques of a trajectory that leaves one
    (to judge it against the limits, :func:`limit_figures`, rather than refuse it)."""
    unlimited = np.tile([-np.inf, np.inf], (3, 1))
    return replace(params, crank_range=unlimited, slider_range=unlimited.copy())


def evaluate_trajectory(
    params: RobotParameters, trajectory: CubicBSplineTrajectory, samples: int = EVALUATION_SAMPLES, ranges: bool = True
) -> TrajectoryEvaluation:
    """Newton-Euler torques and every energy measure of one trajectory, on ``samples`` uniform
    time samples. Raises :class:`~capaman_sim.errors.WorkspaceError` if it leaves the workspace,
    or, with ``ranges`` (default), a crank or slider range of the model (without, those are
    judged by :func:`limit_figures`)."""
    grid = trajectory.sample(samples)
    dyn = rnea(params if ranges else without_ranges(params), grid.alpha, grid.alpha_dot, grid.alpha_ddot)
    return TrajectoryEvaluation(
        trajectory=trajectory,
        samples=grid,
        tau=dyn.tau,
        tau_platform=dyn.tau_platform,
        tau_legs=dyn.tau_legs,
        leg_forces=dyn.leg_forces,
        platform_position=dyn.motion.pose.position,
        platform_quaternion=rotation_to_quaternion(dyn.motion.pose.rotation),
        energy={k: float(v) for k, v in energies(grid.t, dyn.tau, grid.alpha_dot).items()},
        slider=np.asarray(dyn.motion.slider),
    )


@dataclass(frozen=True)
class LimitFigure:
    """One motor or joint of a trajectory against its limit (SI: N m, rad or m).

    ``kind`` 'motor' (the torque of crank motor ``name``) or a joint kind (crank, follower,
    coupler, slider, joint ``name``); ``low``/``high`` the limit (a joint's range less its
    ``margin``, where its limit constraint starts to act); ``minimum``/``maximum`` the
    trajectory's extremes; ``t`` and ``value`` the sample farthest beyond the limit (or nearest to
    it, when within)."""

    kind: str
    name: str
    low: float
    high: float
    minimum: float
    maximum: float
    t: float
    value: float
    margin: float = 0.0

    @property
    def passed(self) -> bool:
        return bool(self.minimum >= self.low - RANGE_SLACK and self.maximum <= self.high + RANGE_SLACK)

    @property
    def unit(self) -> str:
        return {"motor": "N m", "slider": "m"}.get(self.kind, "rad")

    def shown(self, x: float) -> str:
        """``x`` in the figure's display unit (degrees for a hinge)."""
        if not np.isfinite(x):
            return f"{x:g}"
        return f"{np.degrees(x):.2f} deg" if self.unit == "rad" else f"{x:.4g} {self.unit}"

    def describe(self) -> str:
        """One line: what, the extremes and the limit, and where it is beyond."""
        what = f"motor '{self.name}' torque" if self.kind == "motor" else f"joint '{self.name}' ({self.kind})"
        margin = f" (range less its margin {self.shown(self.margin)})" if self.margin else ""
        limit = (
            f"limit [{self.shown(self.low)}, {self.shown(self.high)}]{margin}"
            if np.isfinite(self.low) or np.isfinite(self.high)
            else "no limit in the model"
        )
        text = f"{what} reaches [{self.shown(self.minimum)}, {self.shown(self.maximum)}], {limit}"
        return text if self.passed else f"{text}: {self.shown(self.value)} at t = {self.t:.4f} s is beyond it"

    def to_json(self) -> dict:
        bound = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731 (JSON has no infinity)
        return {
            "kind": self.kind,
            "name": self.name,
            "unit": self.unit,
            "limit": [bound(self.low), bound(self.high)],
            "margin": self.margin,
            "min": self.minimum,
            "max": self.maximum,
            "t": self.t,
            "value": self.value,
            "passed": self.passed,
        }


def _figure(kind: str, name: str, t, series, low: float, high: float, margin: float = 0.0) -> LimitFigure:
    excess = np.maximum(low - series, series - high)
    i = int(np.argmax(excess))
    return LimitFigure(
        kind=kind,
        name=name,
        low=float(low),
        high=float(high),
        minimum=float(np.min(series)),
        maximum=float(np.max(series)),
        t=float(t[i]),
        value=float(series[i]),
        margin=margin,
    )


def limit_figures(params: RobotParameters, evaluation: TrajectoryEvaluation) -> list[LimitFigure]:
    """The trajectory of ``evaluation`` against every limit of the model: the torque of each crank
    motor against :attr:`~capaman_sim.model.RobotParameters.torque_limit` (shown even where it is
    unlimited), then every limited crank, follower, coupler and slider joint against its range
    less its margin (the crank and the follower turn with alpha, the coupler reads
    coupler_ref - (alpha - crank_ref), the slider its travel s_k)."""
    t, alpha = evaluation.samples.t, evaluation.samples.alpha
    layout = params.layout
    figures = [
        _figure("motor", params.motor_names[k], t, evaluation.tau[:, k], *params.torque_limit[k]) for k in range(3)
    ]
    order = {"crank": 0, "follower": 1, "coupler": 2, "slider": 3}
    for limit in sorted(params.joint_limits, key=lambda limit: (order[limit.kind], limit.leg)):
        k = limit.leg
        if limit.kind == "slider":
            series = evaluation.slider[:, k]
        elif limit.kind == "coupler":
            series = layout.coupler_ref[k] - (alpha[:, k] - layout.crank_ref[k])
        else:
            series = alpha[:, k]
        figures.append(_figure(limit.kind, limit.name, t, series, *limit.free, limit.margin))
    return figures


def energy_and_validity(
    params: RobotParameters,
    control_points,
    duration,
    samples: int,
    measure: str,
    taps: bool = False,
    check: bool = False,
):
    """One energy measure of control points (..., 3, N_p + 2) (rad) and durations (...) (s) on
    ``samples`` uniform samples, and whether every sample lies in the workspace, each (...).

    The hot path, written once for numpy and JAX (:mod:`capaman_sim.arrays`): spline sampling
    (``taps``: the 4-tap gather, else the dense basis product), Newton-Euler and the energy. It
    never raises on data unless ``check`` (numpy only); where a sample is not valid the energy is
    finite but meaningless (use :func:`finite_energy`)."""
    t, alpha, alpha_dot, alpha_ddot = spline_samples(control_points, duration, samples, taps)
    tau_platform, tau_legs, _, motion = rnea_leg_first(params, alpha, alpha_dot, alpha_ddot, None, check)
    xp = namespace(control_points, duration)
    return energy(t, tau_platform + tau_legs, alpha_dot, measure, leg_axis=0), xp.all(motion.valid, axis=-1)


def finite_energy(value, valid):
    """The energy where ``valid`` and finite, +inf elsewhere (the marker an optimiser needs to
    reject a candidate, never a NaN)."""
    xp = namespace(value, valid)
    return xp.where(valid & xp.isfinite(value), value, xp.inf)


def trajectory_energy(
    params: RobotParameters, trajectory: CubicBSplineTrajectory, samples: int, measure: str, check: bool = True
) -> np.ndarray:
    """One energy measure for a whole batch of trajectories at once, shape batch_shape.

    With ``check=False`` a trajectory that leaves the workspace gets +inf instead of an error:
    the marker an optimiser needs to reject a candidate, never a NaN.
    """
    if samples < 2:
        raise TrajectoryError(f"need at least 2 time samples, got {samples}")
    value, valid = energy_and_validity(
        params, trajectory.control_points, trajectory.duration, samples, measure, check=check
    )
    return value if check else finite_energy(value, valid)


_INITIAL_ENERGY: weakref.WeakKeyDictionary[RobotParameters, dict] = weakref.WeakKeyDictionary()


def initial_energy(params: RobotParameters, case, samples: int, measure: str, n_points: int = DEFAULT_POINTS) -> float:
    """E0 of eq. 13: ``measure`` of ``case``'s initial trajectory (N_p = ``n_points``) on
    ``samples`` uniform samples, in the measure's unit. Computed once per model (``params``) and
    case and cached: every optimiser, front and report of a run normalises by the same number."""
    per_model = _INITIAL_ENERGY.setdefault(params, {})
    key = (case.fingerprint, int(samples), measure, int(n_points))
    if key not in per_model:
        trajectory = case.initial_trajectory(n_points=n_points)
        per_model[key] = float(trajectory_energy(params, trajectory, samples, measure))
    return per_model[key]


def check_trajectory(
    params: RobotParameters, trajectory: CubicBSplineTrajectory, samples: int = SIMULATION_CHECK_SAMPLES
) -> None:
    """Refuse, before any simulation, a single trajectory that leaves the crank ranges, the
    workspace or the slider ranges on a grid of ``samples`` points: one
    :class:`~capaman_sim.errors.TrajectoryError` line naming leg, time and angle."""
    grid = trajectory.sample(samples)
    lower, upper = params.crank_range[:, 0], params.crank_range[:, 1]
    bad = (grid.alpha < lower - RANGE_SLACK) | (grid.alpha > upper + RANGE_SLACK)
    if np.any(bad):
        i, leg = np.argwhere(bad)[0]
        raise TrajectoryError(
            f"alpha_{leg + 1} = {np.degrees(grid.alpha[i, leg]):.3f} deg at t = {grid.t[i]:.4f} s "
            f"leaves the crank range [{np.degrees(lower[leg]):.1f}, {np.degrees(upper[leg]):.1f}] deg"
            f"{params.crank_range_source(leg)}"
        )
    motion = platform_motion(params, grid.alpha, grid.alpha_dot, grid.alpha_ddot, check=False)
    if not np.all(motion.pose.valid):
        i = int(np.argmin(motion.pose.valid))
        try:
            platform_motion(params, grid.alpha[i], grid.alpha_dot[i], grid.alpha_ddot[i])
        except CapamanError as exc:
            raise TrajectoryError(f"at t = {grid.t[i]:.4f} s: {exc}") from None


def format_limits(figures: list[LimitFigure]) -> str:
    """The limits table ``capaman evaluate`` prints under its summary: one row per figure, in its
    display unit (N m, deg, m), the joints' limits less their margins."""

    def number(figure, x):
        if not np.isfinite(x):
            return f"{x:g}"
        x = 0.0 if abs(x) < 1e-12 else x  # round-off, whichever its sign
        return f"{np.degrees(x):.2f}" if figure.unit == "rad" else f"{x + 0.0:.4f}"

    lines = [f"  {'limit of the model':<26}{'min':>10} {'max':>10}   {'allowed':<20}ok"]
    for f in figures:
        unit = "deg" if f.unit == "rad" else f.unit
        label = f"{f.name}{' torque' if f.kind == 'motor' else ''} ({unit})"
        allowed = f"[{number(f, f.low)}, {number(f, f.high)}]" if np.isfinite(f.low) or np.isfinite(f.high) else "none"
        lines.append(
            f"  {label:<26}{number(f, f.minimum):>10} {number(f, f.maximum):>10}   {allowed:<20}"
            f"{'yes' if f.passed else 'NO'}"
        )
    return "\n".join(lines)


def format_summary(title: str, evaluation: TrajectoryEvaluation, measure: str) -> str:
    """The short table ``capaman evaluate`` prints: duration, every energy measure (the chosen
    one marked) and the peak torque per leg."""
    lines = [
        title,
        f"  duration T          {evaluation.duration:10.4f} s   "
        f"({len(evaluation.samples.t)} samples, N_p = {evaluation.trajectory.n_points})",
    ]
    for name, (unit, description) in MEASURES.items():
        mark = "*" if name == measure else " "
        lines.append(f"{mark} {name + ' energy':<18}{evaluation.energy[name]:12.6g} {unit:<10} {description}")
    peaks = "  ".join(f"{x:9.5f}" for x in evaluation.peak_torque)
    lines.append(f"  peak |tau| per leg  {peaks}  N m")
    return "\n".join(lines)
