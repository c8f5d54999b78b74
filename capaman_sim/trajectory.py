"""Crank-angle trajectories as uniform cubic B-splines (paper eq. 6-7).

Each crank angle is alpha_k(t) = sum_i p_i^k B_i(t / T): N_p interpolation points at the knots
t_j = j T / (N_p - 1), j = 0 .. N_p - 1, hence N_p - 1 spans and N_p + 2 control points per leg
(the paper's N_p interpolation equations plus the two end-velocity equations). The basis is the
Cox-de Boor recursion of eq. (7) on uniform knots extended by three spans at each end; on one span
it reduces to the four cubic blending functions below (tested against ``scipy.interpolate``).

One :class:`CubicBSplineTrajectory` holds the control points of a batch of trajectories, shape
(..., 3, N_p + 2) (rad), and their durations, shape (...) (s). Time scaling keeps the control
points and changes T: alpha_dot scales by 1/T, alpha_ddot by 1/T^2.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .arrays import namespace
from .errors import TrajectoryError
from .limits import LIMITS, check_limit, limit_text

MIN_POINTS = 4
DEFAULT_POINTS = 80  # N_p of the paper (section 6)
EVALUATION_SAMPLES = 401  # time samples of ``capaman evaluate``'s grid (``evaluation.evaluate_trajectory``)
OPTIMISER_SAMPLES = 201  # time samples the optimisers search on (``optimize.problem``); E0 of eq. 13 is scored on them
REST_CONDITIONS = ("velocity", "accel")  # at the ends: zero rates (the paper's), or zero rates and accelerations
DEFAULT_REST = "velocity"
MAX_CONTROL_RAD = 100.0  # |control point| of a trajectory file: 16 crank turns (the workspace is within one)


def _blend(u: np.ndarray, derivative: int) -> np.ndarray:
    """The four uniform cubic B-spline blending functions (or their derivatives with respect to
    the span parameter u in [0, 1]), shape u.shape + (4,)."""
    if derivative == 0:
        w = [(1 - u) ** 3, 3 * u**3 - 6 * u**2 + 4, -3 * u**3 + 3 * u**2 + 3 * u + 1, u**3]
        return np.stack(w, axis=-1) / 6.0
    if derivative == 1:
        w = [-((1 - u) ** 2), 3 * u**2 - 4 * u, -3 * u**2 + 2 * u + 1, u**2]
        return np.stack(w, axis=-1) / 2.0
    if derivative == 2:
        return np.stack([1 - u, 3 * u - 2, 1 - 3 * u, u], axis=-1)
    if derivative == 3:
        one = np.ones_like(u)
        return np.stack([-one, 3 * one, -3 * one, one], axis=-1)
    return np.zeros(u.shape + (4,))


def _span(s: np.ndarray, n_points: int):
    """Span index (0 .. N_p - 2) and span parameter u for normalised times s in [0, 1]."""
    x = np.clip(s, 0.0, 1.0) * (n_points - 1)
    index = np.minimum(np.floor(x).astype(int), n_points - 2)
    return index, x - index


@lru_cache(maxsize=64)
def spline_taps(n_points: int, samples: int):
    """The non-zeros of the basis matrices on the uniform grid s = linspace(0, 1, samples): the
    indices (samples, 4) of the four control points each sample reads, and their weights
    (3, samples, 4) for the derivatives 0, 1, 2 with respect to s (multiply by T^-derivative).
    Cached and read-only."""
    check_grid(n_points, samples)
    index, u = _span(np.linspace(0.0, 1.0, samples), n_points)
    taps = index[:, None] + np.arange(4)
    weights = np.stack([_blend(u, d) * float(n_points - 1) ** d for d in range(3)])
    taps.setflags(write=False)
    weights.setflags(write=False)
    return taps, weights


@lru_cache(maxsize=64)
def basis_matrix(n_points: int, samples: int, derivative: int = 0) -> np.ndarray:
    """Basis matrix (samples, N_p + 2) on the uniform grid s = linspace(0, 1, samples), for the
    ``derivative``-th derivative with respect to normalised time s (multiply by T^-derivative).

    Cached and read-only: it is what lets a whole population be evaluated by one matrix product.
    """
    check_grid(n_points, samples)
    matrix = np.zeros((samples, n_points + 2))
    if derivative < 3:
        taps, weights = spline_taps(n_points, samples)
        matrix[np.arange(samples)[:, None], taps] = weights[derivative]
    else:
        index, u = _span(np.linspace(0.0, 1.0, samples), n_points)
        weights = _blend(u, derivative) * float(n_points - 1) ** derivative
        matrix[np.arange(samples)[:, None], index[:, None] + np.arange(4)] = weights
    matrix.setflags(write=False)
    return matrix


def spline_samples(control_points, duration, samples: int, taps: bool = False):
    """t (..., S) and alpha, alpha_dot, alpha_ddot leg-first, (3, ..., S), of control points
    (..., 3, N_p + 2) (rad) and durations (...) (s) on the uniform grid of S = ``samples`` points
    over [0, T] (numpy or JAX, :mod:`capaman_sim.arrays`).

    Each sample reads 4 control points: ``taps`` gathers those 4 (:func:`spline_taps`), otherwise
    one dense product with the cached (S, N_p + 2) basis matrix per derivative. In numpy the dense
    product wins (BLAS, about 30 % at a batch of 200); the gather wins where operations are fused
    (JAX, compiled kernels).
    """
    xp = namespace(control_points, duration)
    n_points = control_points.shape[-1] - 2
    p = xp.moveaxis(control_points, -2, 0)  # (3, ..., N + 2)
    T = duration[..., None]
    if taps:
        index, weights = spline_taps(n_points, samples)
        gathered = xp.reshape(xp.take(p, xp.asarray(index.reshape(-1)), axis=-1), p.shape[:-1] + (samples, 4))
        values = [xp.sum(gathered * xp.asarray(weights[d]), axis=-1) for d in range(3)]
    else:
        values = [p @ xp.asarray(basis_matrix(n_points, samples, d).T) for d in range(3)]
    return (T * xp.asarray(np.linspace(0.0, 1.0, samples)), values[0], values[1] / T, values[2] / (T * T))


@lru_cache(maxsize=64)
def _interpolation_inverse(n_points: int) -> np.ndarray:
    """Inverse of the (N_p + 2)-square system: values at the N_p knots, then the start and end
    derivatives (with respect to s), in terms of the control points."""
    system = np.zeros((n_points + 2, n_points + 2))
    for j in range(n_points):
        system[j, j : j + 3] = (1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0)
    half = 0.5 * (n_points - 1)
    system[n_points, 0:3] = (-half, 0.0, half)
    system[n_points + 1, n_points - 1 : n_points + 2] = (-half, 0.0, half)
    inverse = np.linalg.inv(system)
    inverse.setflags(write=False)
    return inverse


def _check_points(n_points: int) -> None:
    if n_points < MIN_POINTS:
        raise TrajectoryError(f"N_p must be at least {MIN_POINTS} interpolation points, got {n_points}")
    check_limit("points", n_points, "N_p")


def _check_duration(duration) -> np.ndarray:
    duration = np.asarray(duration, dtype=float)
    if not np.all(np.isfinite(duration)) or np.any(duration <= 0):
        bad = duration[~(np.isfinite(duration) & (duration > 0))].ravel()[0]
        raise TrajectoryError(f"duration T must be a positive number of seconds, got {bad}")
    limit = LIMITS["T"]
    if np.any((duration < limit.low) | (duration > limit.high)):
        bad = duration[(duration < limit.low) | (duration > limit.high)].ravel()[0]
        check_limit("T", float(bad), "duration T")
    return duration


def check_grid(n_points: int, samples: int) -> None:
    """Refuse a time grid of ``samples`` points, or a basis matrix samples x (N_p + 2), beyond
    its limit (:mod:`capaman_sim.limits`), before it is allocated."""
    if samples < 2:
        raise TrajectoryError(f"need at least 2 time samples, got {samples}")
    check_limit("samples", samples, "time samples")
    if samples * (n_points + 2) > LIMITS["grid"].high:
        raise TrajectoryError(
            f"a grid of {samples} samples for N_p = {n_points} needs {samples * (n_points + 2):,} "
            f"basis values, more than the limit {limit_text('grid')}"
        )


@dataclass(frozen=True)
class TrajectorySamples:
    """A trajectory sampled on a time grid: t (..., S) in s; alpha, alpha_dot, alpha_ddot
    (..., S, 3) in rad, rad/s, rad/s^2."""

    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray


class CubicBSplineTrajectory:
    """Uniform cubic B-spline crank trajectories (eq. 6-7), one or a batch.

    ``control_points``: (..., 3, N_p + 2) rad; ``duration``: T (s), scalar or shape (...).
    """

    def __init__(self, control_points, duration):
        control_points = np.asarray(control_points, dtype=float)
        if control_points.ndim < 2 or control_points.shape[-2] != 3:
            raise TrajectoryError(f"control points must have shape (..., 3, N_p + 2), got {control_points.shape}")
        _check_points(control_points.shape[-1] - 2)
        if not np.all(np.isfinite(control_points)):
            raise TrajectoryError("control points must be finite numbers")
        duration = _check_duration(duration)
        self.control_points = control_points
        self.duration = np.broadcast_to(duration, control_points.shape[:-2]).copy()

    @property
    def n_points(self) -> int:
        """N_p, the number of interpolation points per leg."""
        return self.control_points.shape[-1] - 2

    @property
    def batch_shape(self) -> tuple:
        return self.control_points.shape[:-2]

    @classmethod
    def from_points(cls, points, duration, start_rate=0.0, end_rate=0.0) -> CubicBSplineTrajectory:
        """The spline through ``points`` (..., 3, N_p) (rad) at the N_p uniform knots, with crank
        rates ``start_rate`` and ``end_rate`` (rad/s, default 0: rest to rest) at the ends."""
        points = np.asarray(points, dtype=float)
        if points.ndim < 2 or points.shape[-2] != 3:
            raise TrajectoryError(f"interpolation points must have shape (..., 3, N_p), got {points.shape}")
        n_points = points.shape[-1]
        _check_points(n_points)
        duration = _check_duration(duration)
        T = np.broadcast_to(duration, points.shape[:-2])[..., None]
        rates = np.stack(np.broadcast_arrays(np.asarray(start_rate) * T, np.asarray(end_rate) * T), axis=-1)
        rhs = np.concatenate([points, np.broadcast_to(rates, points.shape[:-1] + (2,))], axis=-1)
        return cls(rhs @ _interpolation_inverse(n_points).T, duration)

    def with_duration(self, duration) -> CubicBSplineTrajectory:
        """The same path in crank space, traversed in ``duration`` (s) instead of T."""
        return CubicBSplineTrajectory(self.control_points, duration)

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """The ``derivative``-th time derivative of alpha at times ``t`` (s).

        ``t`` broadcasts against the batch: shape (S,) for every trajectory, or (..., S).
        Returns (..., S, 3). Times outside [0, T] are clamped to the ends (rest there).
        """
        t = np.asarray(t, dtype=float)
        T = self.duration[..., None]
        s = t / T
        index, u = _span(s, self.n_points)
        weights = _blend(u, derivative) * ((self.n_points - 1) / T[..., None]) ** derivative
        outside = (s < 0) | (s > 1)
        if derivative > 0 and np.any(outside):
            weights = np.where(outside[..., None], 0.0, weights)
        p = self.control_points  # (..., 3, N + 2)
        batch = np.broadcast_shapes(p.shape[:-2], index.shape[:-1])
        p = np.broadcast_to(p, batch + p.shape[-2:])
        index = np.broadcast_to(index, batch + index.shape[-1:])
        weights = np.broadcast_to(weights, batch + weights.shape[-2:])
        gathered = np.stack(
            [np.take_along_axis(p, (index + j)[..., None, :], axis=-1) for j in range(4)], axis=-1
        )  # (..., 3, S, 4)
        return np.einsum("...ksj,...sj->...sk", gathered, weights)

    def sample(self, samples: int) -> TrajectorySamples:
        """alpha and its two derivatives on the uniform grid of ``samples`` points over [0, T],
        by the cached basis matrices (one matrix product per derivative)."""
        t, alpha, alpha_dot, alpha_ddot = self.sample_leg_first(samples)
        return TrajectorySamples(
            t=t,
            alpha=np.moveaxis(alpha, 0, -1),
            alpha_dot=np.moveaxis(alpha_dot, 0, -1),
            alpha_ddot=np.moveaxis(alpha_ddot, 0, -1),
        )

    def sample_leg_first(self, samples: int):
        """As :meth:`sample`, but t (..., S) and alpha and its derivatives leg-first, (3, ..., S),
        contiguous: the layout the vectorised dynamics works in."""
        check_grid(self.n_points, samples)
        return spline_samples(self.control_points, self.duration, samples)

    def knot_values(self) -> np.ndarray:
        """alpha at the N_p knots (the interpolation points), shape (..., 3, N_p)."""
        p = self.control_points
        return (p[..., :-2] + 4 * p[..., 1:-1] + p[..., 2:]) / 6.0

    def to_dict(self) -> dict:
        """The trajectory as JSON-ready data: ``T`` (s), ``n_points`` (N_p) and
        ``control_points`` (3 lists of N_p + 2 angles, rad); single trajectories only. The one
        form in which every file of this package stores a trajectory (:meth:`from_dict`)."""
        if self.batch_shape:
            raise TrajectoryError("to_dict() takes a single trajectory, not a batch")
        return {"T": float(self.duration), "n_points": self.n_points, "control_points": self.control_points.tolist()}

    @classmethod
    def from_dict(cls, document) -> CubicBSplineTrajectory:
        """The single trajectory stored by :meth:`to_dict` (other keys of ``document`` are
        ignored). Raises :class:`TrajectoryError` on a malformed document."""
        if not isinstance(document, dict) or "control_points" not in document or "T" not in document:
            raise TrajectoryError("a trajectory needs the keys 'control_points' and 'T'")
        duration, points = document["T"], document["control_points"]
        if not _is_number(duration):
            raise TrajectoryError(f"'T' must be a number of seconds, got {repr(duration)[:40]}")
        bad = _first_non_number(points)
        if bad is not None:
            raise TrajectoryError(f"'control_points' must be 3 lists of numbers (rad), got {repr(bad)[:40]} among them")
        try:
            points = np.array(points, dtype=float)
        except OverflowError:  # an integer beyond a float's range (JSON integers have any length)
            raise TrajectoryError(f"'control_points' holds a number beyond +-{MAX_CONTROL_RAD:g} rad") from None
        except (TypeError, ValueError):
            raise TrajectoryError("'control_points' must be 3 lists of numbers and 'T' a number") from None
        if points.size and not np.all(np.abs(points) <= MAX_CONTROL_RAD):  # also NaN; before any arithmetic
            raise TrajectoryError(
                f"'control_points' holds a number beyond +-{MAX_CONTROL_RAD:g} rad (a crank "
                "angle is within one turn; larger values overflow the energy sums)"
            )
        if points.ndim != 2 or points.shape[0] != 3:
            raise TrajectoryError(f"'control_points' must be 3 lists of N_p + 2 angles, got shape {points.shape}")
        n_points = document.get("n_points")
        if n_points is not None and n_points != points.shape[1] - 2:
            raise TrajectoryError(f"'n_points' is {n_points!r} but 'control_points' holds N_p = {points.shape[1] - 2}")
        return cls(points, duration)

    def to_scipy(self):
        """A list (one per leg) of :class:`scipy.interpolate.BSpline` in time (s), valid on
        [0, T] (outside it scipy extends the end polynomials, where this class rests); single
        trajectories only."""
        from scipy.interpolate import BSpline

        if self.batch_shape:
            raise TrajectoryError("to_scipy() takes a single trajectory, not a batch")
        T, n = float(self.duration), self.n_points
        knots = T * (np.arange(n + 6) - 3.0) / (n - 1)
        return [BSpline(knots, self.control_points[k], 3) for k in range(3)]


def _is_number(value) -> bool:
    """A real number, not a boolean (JSON's true is 1 to Python, not a duration)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _first_non_number(value):
    """The first leaf of nested lists ``value`` that is not a number (a string, a boolean, null,
    an object), else None; a bare value counts as a leaf, a numeric numpy array as numbers."""
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, (list, tuple)):
            stack.extend(reversed(item))
        elif isinstance(item, np.ndarray) and item.dtype.kind in "iuf":
            continue
        elif not _is_number(item):
            return "null" if item is None else item
    return None


def rest_to_rest_points(start, end, n_points: int = DEFAULT_POINTS) -> np.ndarray:
    """Interpolation points (3, N_p) of the cubic polynomial rest-to-rest motion
    alpha(s) = start + (end - start)(3 s^2 - 2 s^3) (rad), the paper's "cubic polynomial" (sec. 3)."""
    _check_points(n_points)
    s = np.linspace(0.0, 1.0, n_points)
    shape = 3 * s**2 - 2 * s**3
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    return start[:, None] + (end - start)[:, None] * shape


def check_rest(rest: str) -> str:
    """``rest`` if it is one of :data:`REST_CONDITIONS`, else a one-line error."""
    if rest not in REST_CONDITIONS:
        raise TrajectoryError(f"unknown rest condition '{rest}' (choose from {', '.join(REST_CONDITIONS)})")
    return rest


def rest_accel_control_points(start, end, n_points: int = DEFAULT_POINTS) -> np.ndarray:
    """Control points (3, N_p + 2) (rad) of a rest-to-rest spline with zero end rates *and* zero
    end accelerations ("rest accel"). At s = 0 the rate is (N_p - 1)/(2T) (p_2 - p_0) and the
    acceleration ((N_p - 1)/T)^2 (p_0 - 2 p_1 + p_2), so both vanish with p_0 = p_1 = p_2, and the
    start angle (p_0 + 4 p_1 + p_2)/6 makes them equal to it: p_0 = p_1 = p_2 = start and
    p_(N_p - 1) = p_N_p = p_(N_p + 1) = end. The points between follow the quintic rest-to-rest
    profile start + (end - start)(10 s^3 - 15 s^4 + 6 s^5) at their abscissae s_i = (i - 1)/(N_p - 1)."""
    _check_points(n_points)
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    s = np.clip((np.arange(n_points + 2) - 1.0) / (n_points - 1), 0.0, 1.0)
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    control = start[:, None] + (end - start)[:, None] * shape
    control[:, :3], control[:, -3:] = start[:, None], end[:, None]
    return control


def check_bounds(trajectory: CubicBSplineTrajectory, lower, upper, samples: int, slack: float = 1e-9) -> None:
    """Raise :class:`TrajectoryError` naming leg, time and angle where a single trajectory leaves
    [lower, upper] (rad, (3,)) on a grid of ``samples`` points."""
    grid = trajectory.sample(samples)
    lower, upper = np.asarray(lower), np.asarray(upper)
    bad = (grid.alpha < lower - slack) | (grid.alpha > upper + slack)
    if np.any(bad):
        index = tuple(np.argwhere(bad)[0])
        leg = index[-1]
        raise TrajectoryError(
            f"alpha_{leg + 1} = {np.degrees(grid.alpha[index]):.3f} deg at t = {grid.t[index[:-1]]:.4f} s "
            f"leaves its range [{np.degrees(lower[leg]):.3f}, {np.degrees(upper[leg]):.3f}] deg"
        )


def load_trajectory(path) -> tuple[CubicBSplineTrajectory, dict]:
    """Read a trajectory file: a JSON object holding the keys of
    :meth:`CubicBSplineTrajectory.to_dict`, as written by ``capaman evaluate --json`` and the
    optimisers. Returns the trajectory and the whole parsed document (its ``case`` key, if any,
    names the case it belongs to; ``case_definition``, if any, defines it). The file is refused
    above the ``input_bytes`` limit before it is read."""
    from pathlib import Path

    from .fileio import read_input

    path = Path(path)
    try:
        document = parse_json(read_input(path, "trajectory file"), f"trajectory file {path}")
    except FileNotFoundError:
        raise TrajectoryError(f"trajectory file not found: {path}") from None
    except OSError as exc:
        raise TrajectoryError(f"cannot read the trajectory file {path}: {exc.strerror}") from None
    if not isinstance(document, dict):
        raise TrajectoryError(f"trajectory file {path} is not a JSON object")
    settings = document.get("settings", {})
    if not isinstance(settings, dict):
        raise TrajectoryError(f"trajectory file {path}: 'settings' must be a JSON object")
    samples = settings.get("samples")
    if samples is not None and not (
        isinstance(samples, int)
        and not isinstance(samples, bool)
        and LIMITS["samples"].low <= samples <= LIMITS["samples"].high
    ):
        raise TrajectoryError(
            f"trajectory file {path}: settings.samples (the grid its energies were computed on) must "
            f"be an integer within {limit_text('samples')}, got {repr(samples)[:40]}"
        )
    try:
        return CubicBSplineTrajectory.from_dict(document), document
    except TrajectoryError as exc:
        raise TrajectoryError(f"trajectory file {path}: {exc}") from None


def _refuse_constant(name):
    raise ValueError(f"{name} is not a finite number")


def parse_json(data, what: str):
    """``data`` (bytes or str) parsed as JSON, with NaN and Infinity refused and too deep nesting
    or too long integers reported as what they are: a :class:`TrajectoryError` naming ``what``."""
    import json

    text = data if isinstance(data, (bytes, bytearray)) else str(data).encode("utf-8", "replace")
    containers = text.count(b"[") + text.count(b"{")  # each decodes to a Python object: counted first
    if containers > LIMITS["json_containers"].high:
        raise TrajectoryError(
            f"{what} holds {containers:,} JSON lists and objects, more than the limit of "
            f"{int(LIMITS['json_containers'].high):,}"
        )
    try:
        return json.loads(data, parse_constant=_refuse_constant)
    except RecursionError:
        raise TrajectoryError(f"{what} is not valid JSON (nested too deeply)") from None
    except UnicodeDecodeError as exc:
        raise TrajectoryError(f"{what} is not UTF-8 text (byte {exc.start})") from None
    except ValueError as exc:  # json.JSONDecodeError, NaN, integers of more than 4300 digits
        raise TrajectoryError(f"{what} is not valid JSON: {' '.join(str(exc).split())[:120]}") from None
