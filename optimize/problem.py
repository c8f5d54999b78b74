"""The optimisation problem of the paper (eq. 12-13), evaluated for a whole population at once.

    min f = K1 E / E0 + K2 T / T0   subject to   alpha_k^l <= alpha_k(t) <= alpha_k^u

over the B-spline control points of the three legs and the duration T. Start and end angles are
fixed and the end velocities zero, so of each leg's N_p + 2 control points the first two and the
last two follow from the others (p_0 = p_2 and (p_0 + 4 p_1 + p_2)/6 = alpha_start, likewise at
the end): the free genes are p_2 .. p_{N_p - 1} of each *independent* leg (legs a case declares
equal share one set, so they stay equal), and T / T0 (scaled so that every gene is O(1)).
With ``rest="accel"`` the end accelerations are zero as well: the first three control points
equal the start angle and the last three the end angle
(:func:`~capaman_sim.trajectory.rest_accel_control_points`), and the free genes are
p_3 .. p_{N_p - 2} (N_p >= 5).

E is one of :mod:`capaman_sim.energy`'s measures (absolute work unless asked otherwise); E0 and
T0 belong to the case's initial trajectory, always evaluated with N_p = 80 on the same time grid,
so that every parameterisation is scored on the same scale. The angle bounds are checked on the
time grid (``samples`` points), not only at the control points; a candidate that leaves them, or
the workspace, is infeasible.

**The gene box implies the angle bounds.** Each gene of a leg lies in that leg's
[alpha^l, alpha^u] (the box ``xl``, ``xu`` that every optimiser keeps its genes in), and inside
that box alpha_k(t) stays within the bounds at *every* instant, not only on the grid: the
optimisers need no other constraint, and the grid rows of :meth:`linear_bound_constraints` can
never bind (``tests/test_gradients.py`` checks every row of every case, N_p and rest condition).
Proof: a sample in span j is alpha = sum_i w_i(u) p_(j+i), i = 0..3, u in [0, 1], with the
uniform cubic B-spline weights w_i >= 0 summing to 1. Under rest accel every control point is a
gene or an end angle, all within [alpha^l, alpha^u] (the smaller and larger end angle), so alpha,
a convex combination of them, is too. Under rest velocity the only other control points are
p_1 = 1.5 s - 0.5 x_0 and its mirror p_N at the end (s the start angle, x_0 = p_0 = p_2 the first
gene); p_1 enters spans 0 and 1 only. In span 0, alpha = (w_0 + w_2 - w_1 / 2) x_0 + 1.5 w_1 s +
w_3 x_1 with w_0 + w_2 - w_1 / 2 = u^2 (18 - 11 u) / 12 >= 0; in span 1, alpha = 1.5 w_0 s +
(w_1 - w_0 / 2) x_0 + w_2 x_1 + w_3 x_2 with w_1 - w_0 / 2 = (7 u^3 - 15 u^2 + 3 u + 7) / 12 >= 1/6.
The coefficients are non-negative and sum to 1, so alpha is again a convex combination of values
within the bounds; the end spans mirror these (with N_p = 4 the middle span reads p_1 and p_N at
once, with the same two coefficients).

**The robot's limits** (``optimize.limits``; ``limits`` of :class:`TrajectoryProblem`: the
model's, the case file's and the caller's settings, or ``{"mode": "none"}`` for the paper's
problem) are checked with every evaluation: motor torque on the grid and at the knots, slider
travel on the grid, crank acceleration, jerk and the servo bound at the knots. Their relative
excess is :attr:`Evaluation.limit_violation`: a candidate beyond them is infeasible, and the
penalty and the fronts' constraint count it. The effective crank range is the gene box's
concern: a case whose end angles it holds is held at every instant (above); one whose end angles
it does not hold is refused.

Time scaling makes the parameterisation cheap: all evaluations use the normalised grid
s = t / T, whose basis matrices are computed once (``capaman_sim.trajectory.basis_matrix``).

**The check grid.** The optimisers search on ``samples`` points (201), where the trapezoidal rule
falls short of the absolute work: on a smooth integrand f its error is -(h^2 / 12) (f'(T) - f'(0)),
and |tau alpha_dot| climbs steeply from zero at an optimum's start and falls back at its stop, so
E comes out low there and an optimiser drifts towards the shapes where it does; the energy-time front's
long-duration minima came out below the work against gravity, a strict lower bound. Every result
and every front point is therefore scored again, by the same trapezoidal rule, on a grid
:data:`CHECK_FACTOR` times finer (:meth:`TrajectoryProblem.checked`: 4,001 samples), E0 too, and
that is the E and f reported; the optimiser's own figures are kept beside them. The objective the
optimisers minimise is unchanged (``docs/energy-and-optimisation.md`` gives the errors measured).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymoo.core.problem import Problem

from capaman_sim.cases import Case
from capaman_sim.dynamics import rnea_leg_first
from capaman_sim.energy import check_measure, energy
from capaman_sim.errors import CapamanError
from capaman_sim.evaluation import initial_energy, trajectory_energy
from capaman_sim.limits import LIMITS
from capaman_sim.trajectory import (
    DEFAULT_POINTS,
    DEFAULT_REST,
    OPTIMISER_SAMPLES,
    CubicBSplineTrajectory,
    basis_matrix,
    check_rest,
    spline_samples,
)

from .limits import TOLERANCE as LIMIT_TOLERANCE
from .limits import (
    Limits,
    excess,
    knot_accelerations,
    knot_states,
    resolve_limits,
    servo_error,
    span_jerks,
)

# The check grid's intervals per interval of the optimiser's grid: at 10 (2,001 samples) the
# trapezoidal rule still leaves a front's minimum at 1.5 s (case 1, warm-started at 0.8 s) 7.6e-7 J
# below the work against gravity, a strict lower bound it lies 5.7e-6 J above; at 20 its error
# there is 1.6e-6 J, and at most 1.1e-5 of E on every optimiser's optimum of the five cases
CHECK_FACTOR = 20
DEFAULT_T_BOUNDS = (0.1, 3.0)  # s
VIOLATION_TOL = 1e-12  # rad: round-off allowed where the trajectory starts and ends on a bound
PENALTY = 100.0  # per radian of bound violation, for the optimisers that rank infeasible candidates
# The smallest E0 that eq. 13 divides by, as a fraction of tau_ref x 1 rad (J; tau_ref^2 x 1 s for
# the copper measure), tau_ref = m_moving |g| b the model's torque scale. A case that does not
# move has an E0 of pure round-off (1e-14 tau_ref rad measured), and K1 E / E0 would divide
# round-off by round-off; the floor is 1e8 times that, so f carries under 1e-8 relative round-off
# from E0, and 1/17,000 of the work tau_ref does over one degree, so any real motion passes.
E0_FLOOR = 1e-6


def check_weights(weights) -> tuple:
    """(K1, K2) if both are finite, non-negative, not both zero and K1 + K2 is finite; else a
    one-line error."""
    try:
        k1, k2 = (float(w) for w in weights)
    except (TypeError, ValueError):
        raise CapamanError(f"weights must be two numbers K1 K2, got {weights!r}") from None
    if not (np.isfinite(k1) and np.isfinite(k2)) or k1 < 0 or k2 < 0 or k1 + k2 == 0:
        raise CapamanError(f"weights K1 K2 must be non-negative and not both zero, got {k1:g} {k2:g}")
    if not np.isfinite(k1 + k2):  # f of the initial trajectory itself, K1 + K2, would be inf
        raise CapamanError(f"weights K1 K2 = {k1:g} {k2:g} overflow f = K1 E/E0 + K2 T/T0 (K1 + K2 is not finite)")
    return k1, k2


def checked_samples(samples: int, n_points: int = DEFAULT_POINTS) -> int:
    """The number of samples of the check grid (the grid every result is scored again on) of an
    optimiser's grid of ``samples`` points: :data:`CHECK_FACTOR` times as fine, 20 (S - 1) + 1
    points (4,001 for 201, every point of the optimiser's grid among them), within the samples and
    grid limits (:mod:`capaman_sim.limits`; at them as fine as they allow, never coarser than the
    optimiser's). ``n_points``: the N_p of the splines scored (E0's is 80)."""
    finest = min(LIMITS["samples"].high, LIMITS["grid"].high // (max(int(n_points), DEFAULT_POINTS) + 2))
    return max(int(samples), min(CHECK_FACTOR * (int(samples) - 1) + 1, int(finest)))


def e0_floor(params, measure: str) -> tuple[float, str]:
    """The smallest E0 eq. 13 may divide by (:data:`E0_FLOOR` of the model's reference work) and
    its unit."""
    tau_ref = params.torque_scale
    if measure == "copper":
        return E0_FLOOR * tau_ref**2, "N^2 m^2 s"
    return E0_FLOOR * tau_ref, "J"


def check_e0(params, case: Case, E0: float, measure: str) -> float:
    """``E0`` if eq. 13 can divide by it: finite and at least :func:`e0_floor`; else one line (a
    case that does not move, or a signed work that cancels)."""
    floor, unit = e0_floor(params, measure)
    if not (np.isfinite(E0) and E0 >= floor):
        why = (
            "signed work cancels where a motion ends at its start height"
            if measure == "signed"
            else "a case that does not move"
        )
        raise CapamanError(
            f"{case.name}: the initial trajectory's {measure} energy E0 = {E0:.3g} {unit} is below "
            f"{floor:.3g} {unit} ({E0_FLOOR:g} tau_ref x 1 {'s' if measure == 'copper' else 'rad'}), "
            f"too small for eq. 13 to divide by ({why})"
        )
    return E0


def leg_groups(case: Case) -> list[list[int]]:
    """Independent leg groups (0-based): the case's equal legs, then every other leg alone."""
    groups = [[k - 1 for k in group] for group in case.equal_legs]
    taken = {k for g in groups for k in g}
    return groups + [[k] for k in range(3) if k not in taken]


@dataclass
class Evaluation:
    """Scores of a population (each of shape (B,))."""

    f: np.ndarray  # f of eq. 13 whether or not the angle bounds hold (inf outside the workspace)
    # ``objective`` below is f where the candidate is feasible: the one quantity called objective
    energy: np.ndarray  # E in the problem's measure (inf where outside the workspace)
    T: np.ndarray  # s
    violation: np.ndarray  # rad beyond the angle bounds on the grid (0 when within)
    # relative excess beyond the robot's limits (optimize.limits: torque / tau_ref, slider travel
    # / b, acceleration / its bound, jerk / its bound; the largest of them, 0 when within)
    limit_violation: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        return np.isfinite(self.energy) & (self.violation <= VIOLATION_TOL) & (self.limit_violation <= LIMIT_TOLERANCE)

    @property
    def objective(self) -> np.ndarray:
        """f of eq. 13 where the candidate is feasible, inf elsewhere."""
        return np.where(self.feasible, self.f, np.inf)

    def penalised(self, penalty: float = PENALTY) -> np.ndarray:
        """f plus ``penalty`` per radian of bound violation: finite for any candidate inside the
        workspace, so that an optimiser can rank infeasible ones (inf outside it)."""
        return np.where(np.isfinite(self.energy), self.f + penalty * (self.violation + self.limit_violation), np.inf)


class TrajectoryProblem:
    """Eq. 13 for one case with N_p interpolation points per leg; vectorised over candidates.

    ``x`` has shape (B, n_var): the free control points of each leg group (rad) then T / T0.
    """

    def __init__(
        self,
        params,
        case: Case,
        n_points: int = DEFAULT_POINTS,
        samples: int = OPTIMISER_SAMPLES,
        measure: str = "absolute",
        weights=None,
        T_bounds=DEFAULT_T_BOUNDS,
        rest: str = DEFAULT_REST,
        limits: Limits | dict | None = None,
    ):
        self.params, self.case = params, case
        self.limits = resolve_limits(params, case, limits)
        self._check_ends_in_range()
        self.n_points, self.samples = int(n_points), int(samples)
        self.rest = check_rest(rest)
        self.pinned = 3 if self.rest == "accel" else 2  # control points fixed at each end
        if self.n_points < self.pinned + 2:
            raise CapamanError(
                f"N_p must be at least {self.pinned + 2} interpolation points"
                f"{' with --rest accel' if self.rest == 'accel' else ''}, got {n_points}"
            )
        self.measure = check_measure(measure)
        self.weights = check_weights(case.weights if weights is None else weights)
        lo, hi = (float(x) for x in T_bounds)
        if not 0 < lo < hi:
            raise CapamanError(f"duration bounds must satisfy 0 < T_min < T_max, got {lo:g} {hi:g}")
        self.T0 = case.T0
        if not lo <= self.T0 <= hi:
            raise CapamanError(f"T0 = {self.T0:g} s lies outside the duration bounds [{lo:g}, {hi:g}] s")
        self.T_bounds = (lo, hi)
        self.groups = leg_groups(case)
        self.n_free = self.n_points + 2 - 2 * self.pinned
        self.n_var = len(self.groups) * self.n_free + 1
        lower, upper = case.lower, case.upper
        self.xl = np.concatenate([np.full(self.n_free, lower[g[0]]) for g in self.groups] + [[lo / self.T0]])
        self.xu = np.concatenate([np.full(self.n_free, upper[g[0]]) for g in self.groups] + [[hi / self.T0]])
        self.E0 = initial_energy(params, case, self.samples, self.measure, DEFAULT_POINTS)
        check_e0(params, case, self.E0, self.measure)
        self._basis = basis_matrix(self.n_points, self.samples, 0)

    def _check_ends_in_range(self) -> None:
        """Refuse, in one line naming the joint, a case whose start or end angle lies outside the
        effective crank range: no trajectory between them can stay inside it (the gene box holds
        every alpha_k(t) within [start, end], module docstring, so a range that holds both ends
        holds the whole motion)."""
        crank = self.limits.crank
        joints = getattr(self.params, "crank_range_joint", None)
        for k in range(3):
            for label, angle in (("start", self.case.start[k]), ("end", self.case.end[k])):
                if not crank[k, 0] - VIOLATION_TOL <= angle <= crank[k, 1] + VIOLATION_TOL:
                    side = 0 if angle < crank[k, 0] else 1
                    joint = f"joint {np.asarray(joints)[k, side]}" if joints is not None else f"crank_{k + 1}"
                    raise CapamanError(
                        f"{self.case.name}: alpha_{k + 1}'s {label} angle {np.degrees(angle):.2f} deg lies outside "
                        f"the range [{np.degrees(crank[k, 0]):.2f}, {np.degrees(crank[k, 1]):.2f}] deg that "
                        f"{joint} allows (margins applied): no motion from start to end stays inside it "
                        "(--limits none optimises without the model's limits)"
                    )

    # -- parameterisation -----------------------------------------------------------------
    def decode(self, x) -> CubicBSplineTrajectory:
        """Trajectories (batch shape x.shape[:-1]) of genes ``x``."""
        x = np.asarray(x, dtype=float)
        return CubicBSplineTrajectory(self.control_points(x), x[..., -1] * self.T0)

    def control_points(self, x) -> np.ndarray:
        """B-spline control points (..., 3, N_p + 2) (rad) of genes ``x``; affine in x."""
        x = np.asarray(x, dtype=float)
        lead = x.shape[:-1]
        N = self.n_points
        control = np.empty(lead + (3, N + 2))
        start, end = self.case.start, self.case.end
        for i, group in enumerate(self.groups):
            free = x[..., i * self.n_free : (i + 1) * self.n_free]
            for k in group:
                if self.rest == "accel":
                    control[..., k, 3 : N - 1] = free
                    control[..., k, :3], control[..., k, N - 1 :] = start[k], end[k]
                    continue
                control[..., k, 2:N] = free
                control[..., k, 0] = free[..., 0]
                control[..., k, 1] = 1.5 * start[k] - 0.5 * free[..., 0]
                control[..., k, N] = 1.5 * end[k] - 0.5 * free[..., -1]
                control[..., k, N + 1] = free[..., -1]
        return control

    def gene_map(self):
        """(A, c) with control points (A @ x[:-1] + c).reshape(3, N_p + 2) for genes ``x``: the
        parameterisation is affine and T does not enter it (:meth:`control_points`, made once)."""
        if not hasattr(self, "_gene_map"):
            n = self.n_var
            c = self.control_points(np.zeros(n)).ravel()
            A = (self.control_points(np.eye(n)[:-1]).reshape(n - 1, -1) - c).T
            self._gene_map = (A, c)
        return self._gene_map

    def encode(self, trajectory: CubicBSplineTrajectory) -> np.ndarray:
        """Genes of a trajectory with this problem's N_p (its first leg of each group)."""
        if trajectory.n_points != self.n_points:
            raise CapamanError(f"trajectory has N_p = {trajectory.n_points}, the problem {self.n_points}")
        p = trajectory.control_points
        free = [p[..., g[0], self.pinned : self.n_points + 2 - self.pinned] for g in self.groups]
        return np.concatenate(free + [np.asarray(trajectory.duration / self.T0)[..., None]], axis=-1)

    def initial_x(self, duration: float | None = None) -> np.ndarray:
        """Genes of the case's initial trajectory with this problem's rest condition (duration T0
        unless given)."""
        return self.encode(self.case.initial_trajectory(n_points=self.n_points, duration=duration, rest=self.rest))

    def closest_x(self, trajectory: CubicBSplineTrajectory) -> np.ndarray:
        """Genes of this problem whose angles are closest, in least squares on the time grid, to
        those of a single ``trajectory`` (of any N_p), at its duration."""
        n = self.n_var
        base = self.angles_on_grid(np.zeros(n))[0]  # (3, S): alpha is affine in the genes
        columns = self.angles_on_grid(np.eye(n)[:-1]) - base  # (n - 1, 3, S): T does not enter
        target = trajectory(float(trajectory.duration) * np.linspace(0.0, 1.0, self.samples)).T
        genes = np.linalg.lstsq(columns.reshape(n - 1, -1).T, (target - base).ravel(), rcond=None)[0]
        return np.append(genes, float(trajectory.duration) / self.T0)

    # -- evaluation -----------------------------------------------------------------------
    def angles_on_grid(self, x) -> np.ndarray:
        """alpha (B, 3, S) on the normalised time grid; T does not enter."""
        return self.control_points(np.atleast_2d(x)) @ self._basis.T

    def linear_bound_constraints(self):
        """The angle bounds on the grid as ``G x + g >= 0`` (G (2 * 3 * (S - 2), n_var), g): alpha
        on the grid is affine in the genes and independent of T, so this is exact. The end samples
        are left out: they are fixed at the start and end angles. Within the gene box no row can
        bind (module docstring)."""
        n = self.n_var
        base = self.angles_on_grid(np.zeros(n))[0]  # (3, S)
        columns = self.angles_on_grid(np.eye(n)) - base  # (n, 3, S)
        inner = slice(1, -1)
        A = columns[:, :, inner].reshape(n, -1).T
        a = base[:, inner].ravel()
        lower = np.repeat(self.case.lower, self.samples - 2)
        upper = np.repeat(self.case.upper, self.samples - 2)
        return np.vstack([A, -A]), np.concatenate([a - lower, upper - a])

    def bound_violation(self, x) -> np.ndarray:
        """Largest excursion beyond [alpha^l, alpha^u] on the grid (rad, >= 0), shape (B,)."""
        alpha = self.angles_on_grid(x)
        lower, upper = self.case.lower[:, None], self.case.upper[:, None]
        beyond = np.maximum(alpha - upper, lower - alpha)
        return np.maximum(np.max(beyond, axis=(-2, -1)), 0.0)

    def evaluate(self, x) -> Evaluation:
        """Objective, energy, duration, bound violation and limit violation of every candidate in
        ``x`` (B, n_var)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        trajectories = self.decode(x)
        limits, T = self.limits, trajectories.duration
        if limits.dynamic_active:  # energy, torques and slider travel from one Newton-Euler pass
            energies, beyond = self._energy_and_dynamic_excess(trajectories.control_points, T)
        else:
            energies = trajectory_energy(self.params, trajectories, self.samples, self.measure, check=False)
            beyond = np.zeros(len(x))
        control = trajectories.control_points
        with np.errstate(divide="ignore", invalid="ignore"):
            if np.isfinite(limits.accel):
                beyond = np.maximum(
                    beyond, np.max(np.abs(knot_accelerations(control, T)), axis=(-2, -1)) / limits.accel - 1.0
                )
            if np.isfinite(limits.jerk):
                beyond = np.maximum(beyond, np.max(np.abs(span_jerks(control, T)), axis=(-2, -1)) / limits.jerk - 1.0)
            if limits.servo_active:
                beyond = np.maximum(beyond, np.max(servo_error(limits, control, T), axis=-1) / limits.servo_error - 1.0)
        violation = self.bound_violation(x)
        k1, k2 = self.weights
        with np.errstate(over="ignore"):  # huge weights: f = inf, ranked last, never a result (make_result)
            f = k1 * energies / self.E0 + k2 * T / self.T0
        return Evaluation(f=f, energy=energies, T=T, violation=violation, limit_violation=np.maximum(beyond, 0.0))

    def _energy_and_dynamic_excess(self, control, T):
        """E (B,) (+inf outside the workspace) and the relative excess beyond the torque and
        slider limits on the grid (B,): :func:`~capaman_sim.evaluation.energy_and_validity`'s
        pass, with the torques and slider travel it computes kept."""
        t, alpha, alpha_dot, alpha_ddot = spline_samples(control, T, self.samples)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            tau_platform, tau_legs, _, motion = rnea_leg_first(self.params, alpha, alpha_dot, alpha_ddot, None, False)
            tau = tau_platform + tau_legs
            value = energy(t, tau, alpha_dot, self.measure, leg_axis=0)
        valid = np.all(motion.valid, axis=-1)
        energies = np.where(valid & np.isfinite(value), value, np.inf)
        beyond = np.zeros(len(T))
        if self.limits.torque_active:
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                knot_alpha, knot_alpha_dot, knot_alpha_ddot = knot_states(control, T)
                knots = rnea_leg_first(self.params, knot_alpha, knot_alpha_dot, knot_alpha_ddot, None, False)
            tau = np.concatenate([tau, knots[0] + knots[1]], axis=-1)  # the grid and the knots
            beyond = np.maximum(beyond, excess(tau, self.limits.torque, self.params.torque_scale))
        if self.limits.slider_active:
            beyond = np.maximum(
                beyond, excess(motion.slider, self.limits.slider, float(np.mean(self.params.crank_length)))
            )
        return energies, beyond

    def penalised(self, x, penalty: float = PENALTY) -> np.ndarray:
        """:meth:`Evaluation.penalised` of the candidates ``x``."""
        return self.evaluate(x).penalised(penalty)

    def checked(self) -> TrajectoryProblem:
        """This problem on its check grid (:func:`checked_samples`), E0 included: what every result
        and front reports (module docstring, "The check grid")."""
        if not hasattr(self, "_checked"):
            fine = checked_samples(self.samples, self.n_points)
            self._checked = (
                self
                if fine == self.samples
                else TrajectoryProblem(
                    self.params,
                    self.case,
                    n_points=self.n_points,
                    samples=fine,
                    measure=self.measure,
                    weights=self.weights,
                    T_bounds=self.T_bounds,
                    rest=self.rest,
                    limits=self.limits,
                )
            )
        return self._checked


class PymooProblem(Problem):
    """The single-objective problem for pymoo algorithms: F = penalised f."""

    def __init__(self, problem: TrajectoryProblem, penalty: float = PENALTY):
        super().__init__(n_var=problem.n_var, n_obj=1, xl=problem.xl, xu=problem.xu)
        self.inner, self.penalty = problem, penalty

    def _evaluate(self, x, out, *args, **kwargs):
        out["F"] = self.inner.penalised(x, self.penalty)[:, None]


class ParetoProblem(Problem):
    """Two objectives, (E / E0, T / T0), with the angle bounds and the robot's limits as
    constraints (G <= 0): the angle violation beyond :data:`VIOLATION_TOL`, the round-off
    :attr:`Evaluation.feasible` allows too (a leg that holds still sits exactly on both its
    bounds), and the relative limit violation beyond :data:`~optimize.limits.TOLERANCE`."""

    def __init__(self, problem: TrajectoryProblem):
        super().__init__(n_var=problem.n_var, n_obj=2, n_ieq_constr=2, xl=problem.xl, xu=problem.xu)
        self.inner = problem

    def _evaluate(self, x, out, *args, **kwargs):
        e = self.inner.evaluate(x)
        energy = np.where(np.isfinite(e.energy), e.energy, 1e6 * self.inner.E0)
        out["F"] = np.column_stack([energy / self.inner.E0, e.T / self.inner.T0])
        finite = np.isfinite(e.energy)
        out["G"] = np.column_stack(
            [
                np.where(finite, e.violation - VIOLATION_TOL, 1.0),
                np.where(finite, e.limit_violation - LIMIT_TOLERANCE, 1.0),
            ]
        )
