"""The robot's limits as constraints of eq. 13: motor torques, joint ranges and a servo bound.

A trajectory the optimisers return must be one the robot of the model can run and the reference
servo can follow (``docs/energy-and-optimisation.md``, "Limits"):

* **motor torque**: tau_k(t) within ``torque`` [low, high] (N m, (3, 2)), the model's
  ``RobotParameters.torque_limit`` (its motors' force ranges; +-inf where unlimited) unless
  ``--torque-limit`` sets |tau| <= value for every motor;
* **joint ranges**: alpha_k(t) within ``crank`` (rad, (3, 2): the effective crank range, where
  the crank, follower and coupler ranges of the model meet) and the slider travel s_k(t) within
  ``slider`` (m, (3, 2));
* **servo bound**, so that the reference feedback servo follows the motion at the model's
  timestep: |alpha_ddot_k(t)| <= ``accel`` (rad/s^2; the start and stop steps of a rest-to-rest
  spline included), the servo's predicted RMS torque error from the plan's jerk steps
  sqrt(c sum dj^2 / T) <= ``servo_error`` (N m, :func:`servo_coefficient`), and, if asked for,
  |alpha_dddot_k(t)| <= ``jerk`` (rad/s^3).

A cubic B-spline's acceleration is piecewise linear and its jerk piecewise constant, so both
peak at the knots (the acceleration at t = 0 is the start step of a rest-to-rest spline): the
bounds are checked there, exactly, by :func:`knot_accelerations`, :func:`jerk_steps` and
:func:`span_jerks`, linear in the control points. ``--limits none`` is the paper's problem: every
limit off (the angle bounds of eq. 13 always hold).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capaman_sim.errors import CapamanError

# The servo bound (docs/energy-and-optimisation.md, "The servo bound"): the reference feedback
# servo (kp 10000 N m/rad, kv 9.5 N m s/rad, RK4 at 0.5 ms) follows a rest-to-rest motion within
# its 1 % RMS torque metric where the crank accelerations stay within DEFAULT_MAX_ACCEL.
DEFAULT_MAX_ACCEL = 500.0  # rad/s^2
DEFAULT_MAX_JERK = np.inf  # rad/s^3: off unless asked for
# The bound on the servo's predicted RMS torque error from the plan's jerk steps, as a fraction of
# tau_ref (docs/energy-and-optimisation.md, "The servo bound"): 0.35 % of 1.95 N m = 6.8 mN m,
# 0.7 of the 1 % metric on a motion whose RMS torque is half tau_ref.
DEFAULT_SERVO_ERROR = 3.5e-3
MODES = ("model", "none")
TOLERANCE = 1e-9  # relative excess tolerated (round-off at an active bound)
# relative excess a result may show on the check grid, 20 times finer than the grid searched:
# a torque peak between two searched samples, |tau''| dt^2 / 8 (6e-6 of tau_ref measured, CMA-ES
# on case 1 at a 0.5 N m limit); 1e-4 of tau_ref is 0.2 mN m
CHECK_TOLERANCE = 1e-4


def _pairs(value, what: str) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.shape != (3, 2):
        raise CapamanError(f"{what} must be (3, 2) [low, high] per leg, got shape {array.shape}")
    return array


@dataclass(frozen=True, eq=False)
class Limits:
    """The limits one problem is optimised under (SI units; +-inf where a limit is off)."""

    torque: np.ndarray  # (3, 2) N m
    crank: np.ndarray  # (3, 2) rad
    slider: np.ndarray  # (3, 2) m
    accel: float  # rad/s^2
    jerk: float  # rad/s^3
    servo_error: float = np.inf  # N m: bound on the servo's predicted RMS torque error (:func:`servo_coefficient`)
    servo_gain: float = 0.0  # N^2 m^2 s^7 / rad^2 ... : c of :func:`servo_coefficient` (0: no servo bound)
    mode: str = "model"
    label: str | None = None  # the part of a result's name when not the default limits (None at it)

    @property
    def torque_active(self) -> bool:
        return bool(np.any(np.isfinite(self.torque)))

    @property
    def slider_active(self) -> bool:
        return bool(np.any(np.isfinite(self.slider)))

    @property
    def servo_active(self) -> bool:
        return bool(np.isfinite(self.servo_error) and self.servo_gain > 0)

    @property
    def dynamic_active(self) -> bool:
        """Whether the torques or the slider travel need the dynamics on the grid."""
        return self.torque_active or self.slider_active

    def to_json(self) -> dict:
        """The record a result carries (``settings["limits"]``): SI units, null where off."""
        finite = lambda a: [[float(v) if np.isfinite(v) else None for v in row] for row in np.asarray(a)]  # noqa: E731
        scalar = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {
            "mode": self.mode,
            "torque_nm": finite(self.torque),
            "crank_rad": finite(self.crank),
            "slider_m": finite(self.slider),
            "max_accel_rad_s2": scalar(self.accel),
            "max_jerk_rad_s3": scalar(self.jerk),
            "servo_error_nm": scalar(self.servo_error) if self.servo_active else None,
            "servo_coefficient": self.servo_gain if self.servo_active else None,
        }


def positive_bound(value, what: str, unit: str) -> float:
    """``value`` as a float, refused in one line (:class:`CapamanError` naming ``what`` and its
    ``unit``, the units it was written in) unless it is a positive number; inf passes (no bound)."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise CapamanError(f"{what} must be a number of {unit}, got {value!r}") from None
    if not value > 0:  # NaN too
        raise CapamanError(f"{what} must be positive ({unit}; 'inf' for no bound), got {value:g}")
    return value


def servo_coefficient(params, case) -> float:
    """c = mu^2 / (4 zeta omega_n^3) of the reference feedback servo on the largest reduced crank
    inertia mu along ``case``'s initial trajectory (``capaman_sim.simulation.servo``): a step
    dj in the planned jerk (at a knot of the spline) leaves the servo a torque error of energy
    integral dtau^2 dt = c dj^2, so the RMS torque error over a motion of duration T is
    sqrt(c sum dj^2 / T) (docs/energy-and-optimisation.md, "The servo bound")."""
    from capaman_sim.simulation.servo import reduced_inertia, trajectory_poses
    from capaman_sim.simulation.settings import DEFAULT_GAINS

    gains = DEFAULT_GAINS["feedback"]
    try:
        mu = float(np.max(np.linalg.eigvalsh(reduced_inertia(params, trajectory_poses(case.initial_trajectory())))))
    except CapamanError:  # an initial trajectory outside the workspace: refused by the problem, in its words
        return 0.0
    omega = np.sqrt(gains.kp / mu)
    zeta = gains.kv / (2 * np.sqrt(gains.kp * mu))
    return float(mu**2 / (4 * zeta * omega**3))


def problem_limits(
    params, mode: str = "model", max_accel=None, max_jerk=None, torque_limit=None, servo_error=None, case=None
) -> Limits:
    """The limits of a problem on ``params``: ``mode`` "model" (the model's motor and joint limits
    and the servo bound) or "none" (the paper's problem: no limit beyond the angle bounds).
    ``max_accel`` (rad/s^2), ``max_jerk`` (rad/s^3) and ``torque_limit`` (N m, |tau| for every
    motor) and ``servo_error`` (N m, the servo bound, which needs ``case``) override one bound
    each, in either mode (``inf`` relaxes it); None keeps the mode's."""
    if mode not in MODES:
        raise CapamanError(f"limits must be one of {', '.join(MODES)}, got {mode!r}")
    off = np.tile([-np.inf, np.inf], (3, 1))
    if mode == "none":
        torque, crank, slider, accel, jerk, servo = off, off, off, np.inf, np.inf, np.inf
    else:
        torque = _pairs(getattr(params, "torque_limit", off), "the torque limit")
        crank, slider = _pairs(params.crank_range, "the crank range"), _pairs(params.slider_range, "the slider range")
        accel, jerk = DEFAULT_MAX_ACCEL, DEFAULT_MAX_JERK
        servo = DEFAULT_SERVO_ERROR * params.torque_scale if hasattr(params, "moving_mass") else np.inf
    parts = [] if mode == "model" else ["none"]
    if max_accel is not None:
        accel = positive_bound(max_accel, "the acceleration bound", "rad/s^2")
        parts.append(f"amax{np.degrees(accel):g}")
    if max_jerk is not None:
        jerk = positive_bound(max_jerk, "the jerk bound", "rad/s^3")
        parts.append(f"jmax{np.degrees(jerk):g}")
    if torque_limit is not None:
        value = positive_bound(torque_limit, "the torque limit", "N m")
        torque = np.tile([-value, value], (3, 1))
        parts.append(f"tau{value:g}")
    if servo_error is not None:
        servo = positive_bound(servo_error, "the servo error bound", "N m")
        parts.append(f"servo{servo:g}")
    gain = servo_coefficient(params, case) if np.isfinite(servo) and case is not None else 0.0
    return Limits(
        torque=torque,
        crank=crank,
        slider=slider,
        accel=float(accel),
        jerk=float(jerk),
        servo_error=float(servo),
        servo_gain=gain,
        mode=mode,
        label="-".join(parts) or None,
    )


# A case file's keys for the limits (degrees there, SI here): capaman_sim.cases reads them.
CASE_LIMIT_KEYS = {
    "limits": "mode",
    "max_accel_deg": "max_accel",
    "max_jerk_deg": "max_jerk",
    "torque_limit": "torque_limit",
    "servo_error": "servo_error",
}


def case_overrides(case) -> dict:
    """The limit settings a case file gives (``limits``, ``max_accel_deg`` deg/s^2, ``max_jerk_deg``
    deg/s^3, ``torque_limit`` N m) as :func:`problem_limits` keywords in SI units."""
    definition = getattr(case, "definition", None) or {}
    out = {}
    for key, name in CASE_LIMIT_KEYS.items():
        if key in definition:
            value = definition[key]
            value = float(value) if key != "limits" else value  # "inf" as text in a case file
            out[name] = float(np.radians(value)) if key.endswith("_deg") else value
    return out


def resolve_limits(params, case, overrides=None) -> Limits:
    """The limits of a problem of ``case`` on ``params``: the model's, then the case file's
    settings (:func:`case_overrides`), then ``overrides`` (a :class:`Limits`, which is taken as it
    is, or a dict of :func:`problem_limits` keywords, e.g. from the command line; None values
    keep the case's)."""
    if isinstance(overrides, Limits):
        return overrides
    settings = case_overrides(case)
    settings.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return problem_limits(params, case=case, **settings)


def overrides_label(overrides) -> str | None:
    """The name part of results optimised under ``overrides`` (a dict of :func:`problem_limits`
    keywords; None or all None: the default limits, no part)."""
    settings = {k: v for k, v in (overrides or {}).items() if v is not None}
    if not settings or settings == {"mode": "model"}:
        return None
    off = np.tile([-np.inf, np.inf], (3, 1))

    class Unlimited:  # the label does not depend on the model
        torque_limit, crank_range, slider_range = off, off, off

    return problem_limits(Unlimited, **settings).label


def knot_states(control_points, duration):
    """alpha, alpha_dot, alpha_ddot leg-first (3, ..., N_p) at the N_p knots of cubic B-splines
    (control points (..., 3, N_p + 2) rad, durations (...) s; numpy or JAX). The acceleration,
    piecewise linear, peaks there, and with it the inertial torque: the torque limit is checked at
    the knots besides the time grid, which need not hold them."""
    from capaman_sim.arrays import namespace

    xp = namespace(control_points, duration)
    p = xp.moveaxis(control_points, -2, 0)  # (3, ..., N + 2)
    n = p.shape[-1] - 2
    T = xp.asarray(duration)[..., None]
    alpha = (p[..., :-2] + 4 * p[..., 1:-1] + p[..., 2:]) / 6
    rate = (p[..., 2:] - p[..., :-2]) / 2 * (n - 1) / T
    accel = (p[..., :-2] - 2 * p[..., 1:-1] + p[..., 2:]) * (n - 1) ** 2 / T**2
    return alpha, rate, accel


def knot_accelerations(control_points, duration):
    """alpha_ddot (rad/s^2) at the N_p knots of cubic B-splines, (..., 3, N_p): exact peaks of
    the piecewise-linear acceleration (numpy or JAX)."""
    p = control_points
    n = p.shape[-1] - 2
    second = p[..., :-2] - 2 * p[..., 1:-1] + p[..., 2:]
    T = duration[..., None, None] if hasattr(duration, "ndim") and duration.ndim else duration
    return second * (n - 1) ** 2 / T**2


def jerk_steps(control_points, duration):
    """The steps of alpha_dddot (rad/s^3) at the N_p - 2 inner knots, (..., 3, N_p - 2): the
    fourth differences of the control points over (T / (N_p - 1))^3."""
    p = control_points
    n = p.shape[-1] - 2
    fourth = p[..., 4:] - 4 * p[..., 3:-1] + 6 * p[..., 2:-2] - 4 * p[..., 1:-3] + p[..., :-4]
    T = duration[..., None, None] if hasattr(duration, "ndim") and duration.ndim else duration
    return fourth * (n - 1) ** 3 / T**3


def servo_error(limits: Limits, control_points, duration):
    """The servo's predicted RMS torque error (N m) per leg, (..., 3): sqrt(c sum dj^2 / T)
    (:func:`servo_coefficient`; 0 without jerk steps)."""
    steps = jerk_steps(control_points, duration)
    T = duration[..., None] if hasattr(duration, "ndim") and duration.ndim else duration
    return np.sqrt(limits.servo_gain * np.sum(steps**2, axis=-1) / T)


def span_jerks(control_points, duration):
    """alpha_dddot (rad/s^3) in the N_p - 1 spans, (..., 3, N_p - 1): constant in each span."""
    p = control_points
    n = p.shape[-1] - 2
    third = p[..., 3:] - 3 * p[..., 2:-1] + 3 * p[..., 1:-2] - p[..., :-3]
    T = duration[..., None, None] if hasattr(duration, "ndim") and duration.ndim else duration
    return third * (n - 1) ** 3 / T**3


def excess(values, bounds, scale):
    """Largest excursion of ``values`` (3, ..., S) leg-first beyond ``bounds`` (3, 2), over the
    samples, divided by ``scale``: (...) >= 0 (0 within). Infinite bounds never bind."""
    lo = bounds[:, 0].reshape((3,) + (1,) * (values.ndim - 1))
    hi = bounds[:, 1].reshape((3,) + (1,) * (values.ndim - 1))
    with np.errstate(invalid="ignore"):
        beyond = np.maximum(values - hi, lo - values)
    beyond = np.where(np.isnan(beyond), 0.0, beyond)  # inf - inf cannot happen: bounds are (low, high)
    return np.maximum(np.max(beyond, axis=(0, -1)), 0.0) / scale
