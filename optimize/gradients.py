"""Exact gradients of the energy and of eq. 13 (reverse mode) and of the robot's limits, by automatic
differentiation (JAX) of the one implementation of the physics
(``capaman_sim.evaluation.energy_and_validity``, the code numpy runs too).

This is the package's only JAX module; ``optimize.methods`` and ``optimize.ladder`` import it
inside the functions that need it, so nothing else pays for importing JAX.

* **Precision.** Double precision is switched on only around tracing and every call
  (``jax.enable_x64``): importing or using this module changes no global JAX setting but the
  compilation cache below.
* **One compilation per structure.** The model's numbers (every field of
  :class:`~capaman_sim.model.RobotParameters` but the joint layout) are *arguments* of the
  compiled function, not constants in it: one executable per (:class:`~capaman_sim.model.Structure`,
  N_p, samples, measure) serves every model of that structure (the nominal robot and the same robot
  with other gravity, masses or dimensions) and every case (the affine gene map of eq. 13 stays in
  numpy). The spline is sampled by its 4 taps, which JAX fuses.
* **Compilation cache.** Before the first compilation the adapter points JAX's persistent
  compilation cache at :func:`cache_directory` (``$CAPAMAN_JAX_CACHE``, else
  ``$XDG_CACHE_HOME/capaman/jax``, else ``~/.cache/capaman/jax``), unless the program has set a
  cache directory of its own: a new process then traces and lowers each function but loads its
  executable instead of compiling it (``docs/benchmarks.md`` gives both times). A cache path that
  cannot be a writable folder is one warning line, and the run compiles without it.
* **The robot's limits for SLSQP** (:class:`LimitConstraints`): the values alone by one compiled
  function, and their Jacobian by another, asked for only where SLSQP takes a step. The Jacobian
  uses that a sample's torques and slider travels depend on that sample's crank states alone:
  forward mode with one tangent per state gives every sample's Jacobian at once, and only the
  spline sampling, linear, is differentiated in reverse mode, for all twelve rows together.
* **Kinks.** The absolute work integrates |tau_k alpha_dot_k|, which has no derivative where one
  sample's power is exactly zero (a crank at rest for an instant; on the symmetric initial
  trajectories of cases 1, 3 and 4 the middle sample sits there). The objective is kept exactly
  as the paper's |x|, never smoothed; at a kink the gradient is the one JAX's convention gives,
  d|x|/dx = +1 at x = 0 (and at -0.0), one of the two one-sided slopes and so an element of the
  Clarke subdifferential; the positive work's max(x, 0) gets 1/2 there. SLSQP treats f as smooth:
  at a kink it may stop, "successfully", where f is not stationary. ``optimize.ladder`` is how the
  optimiser copes (coarse rungs first, every stage scored with the exact f and the best kept).
  Away from kinks the gradient agrees with central differences (``tests/test_gradients.py`` holds
  the bound; the measured figure is in ``docs/energy-and-optimisation.md``).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import weakref
from pathlib import Path
from typing import cast

import jax
import jax.numpy as jnp
import numpy as np

from capaman_sim.evaluation import energy_and_validity, finite_energy
from capaman_sim.model import RobotParameters, Structure

FIELDS = tuple(f.name for f in dataclasses.fields(RobotParameters) if f.name != "layout")  # traced numbers
_COMPILED: dict = {}
_VALUES: weakref.WeakKeyDictionary[RobotParameters, dict] = weakref.WeakKeyDictionary()
_SETUP = {"configured": False}


def cache_directory() -> Path:
    """Where compiled functions persist between processes: ``$CAPAMAN_JAX_CACHE``, else
    ``$XDG_CACHE_HOME/capaman/jax``, else ``~/.cache/capaman/jax``."""
    if os.environ.get("CAPAMAN_JAX_CACHE"):
        return Path(os.environ["CAPAMAN_JAX_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "capaman" / "jax"


def cache_problem(directory: Path) -> str | None:
    """Why ``directory`` cannot hold the compilation cache (made if missing), or None if it can."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return "it is a file, not a folder"
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    if not os.access(directory, os.W_OK | os.X_OK):
        return "it is not writable"
    return None


def _configure() -> None:
    """Point JAX's persistent compilation cache at :func:`cache_directory` (once, before the first
    compilation; a cache directory the program chose itself is kept), caching every entry. A
    directory that cannot hold it (a file, not writable) is one warning line on stderr, and the
    run compiles without the cache: JAX would warn at every entry it fails to read or write."""
    if _SETUP["configured"]:
        return
    if not jax.config.values.get("jax_compilation_cache_dir"):
        directory = cache_directory()
        problem = cache_problem(directory)
        if problem is None:
            jax.config.update("jax_compilation_cache_dir", str(directory))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
            jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        else:
            print(
                f"capaman: warning: the JAX compilation cache {directory} cannot be used ({problem}; set "
                "$CAPAMAN_JAX_CACHE to a folder): compiling without it",
                file=sys.stderr,
            )
    _SETUP["configured"] = True


class TracedParameters:
    """The model's numbers as arrays of the trace (the compiled function's arguments), with its
    :class:`~capaman_sim.model.Structure`, which decides the form of the computation. Reads of
    anything else fail: no number of one model can be baked into a function others reuse."""

    def __init__(self, structure, values: dict):
        self.structure = structure
        self.__dict__.update(values)


def traced(structure: Structure, values: dict) -> RobotParameters:
    """:class:`TracedParameters` where the physics takes a :class:`~capaman_sim.model.RobotParameters`:
    it reads the same fields, as arrays of the trace."""
    return cast(RobotParameters, TracedParameters(structure, values))


def model_values(params: RobotParameters) -> dict:
    """The traced numbers of ``params`` as float64 JAX arrays (made once per model)."""
    if params not in _VALUES:
        with jax.enable_x64(True):
            _VALUES[params] = {name: jnp.asarray(np.asarray(getattr(params, name), dtype=float)) for name in FIELDS}
    return _VALUES[params]


def _compiled(kind: str, structure, samples: int, measure: str):
    """The jitted function ``kind`` for one structure, grid and measure (built once a process)."""
    key = (kind, structure, int(samples), measure)
    if key not in _COMPILED:
        _configure()

        def energy(values, control, duration):
            return energy_and_validity(traced(structure, values), control, duration, samples, measure, taps=True)

        if kind == "value_and_grad":  # one flat array out: (E, valid, dE/dT, dE/dcontrol...), one transfer

            def function(values, control, duration):
                (value, valid), (d_control, d_duration) = jax.value_and_grad(energy, argnums=(1, 2), has_aux=True)(
                    values, control, duration
                )
                head = jnp.stack([value, valid.astype(value.dtype), d_duration])
                return jnp.concatenate([head, jnp.ravel(d_control)])
        elif kind == "batch":

            def function(values, control, duration):
                return finite_energy(*energy(values, control, duration))
        elif kind == "map":  # one trajectory at a time through the batch, in a compiled loop

            def function(values, control, duration):
                return jax.lax.map(lambda one: finite_energy(*energy(values, one[0], one[1])), (control, duration))
        else:
            raise ValueError(kind)
        _COMPILED[key] = jax.jit(function)
    return _COMPILED[key]


class ExactEnergy:
    """E of single trajectories and its exact gradient with respect to their control points and
    duration, for one model, grid and measure (``samples`` uniform samples, as
    :func:`~capaman_sim.evaluation.trajectory_energy`)."""

    def __init__(self, params: RobotParameters, samples: int, measure: str):
        self.params, self.samples, self.measure = params, int(samples), measure
        self._function = _compiled("value_and_grad", params.structure, samples, measure)
        self._values = model_values(params)
        self.setup_seconds: float | None = None  # wall time of the first call: trace and compile, or cache load

    def __call__(self, control_points, duration) -> tuple[float, bool, np.ndarray, float]:
        """(E, valid, dE/dcontrol (3, N_p + 2), dE/dT) of one trajectory: control points
        (3, N_p + 2) rad, duration T s; E in the measure's unit, finite but meaningless where not
        ``valid`` (outside the workspace)."""
        start = time.perf_counter()
        with jax.enable_x64(True):
            # numpy arguments go straight in (float64 under x64): cheaper than making JAX arrays first
            control_points = np.asarray(control_points, dtype=float)
            out = np.asarray(self._function(self._values, control_points, np.float64(duration)))
        value, valid, d_duration = float(out[0]), bool(out[1]), float(out[2])
        d_control = out[3:].reshape(control_points.shape)
        if self.setup_seconds is None:
            self.setup_seconds = time.perf_counter() - start
        return value, valid, d_control, d_duration


class ExactObjective:
    """f of eq. 13 and its exact gradient for one :class:`~optimize.problem.TrajectoryProblem`,
    where its energy is finite (gene box: the angle bounds hold, see
    :meth:`~optimize.problem.TrajectoryProblem.gene_map`). Counts its calls."""

    def __init__(self, problem):
        self.problem = problem
        self.energy = ExactEnergy(problem.params, problem.samples, problem.measure)
        self.A, self.c = problem.gene_map()
        self.calls = 0

    def __call__(self, x) -> tuple[float, np.ndarray, float, bool]:
        """(f, grad f (n_var,), E, valid) at genes ``x`` (n_var,)."""
        self.calls += 1
        p, x = self.problem, np.asarray(x, dtype=float)
        control = (self.A @ x[:-1] + self.c).reshape(3, p.n_points + 2)
        energy, valid, d_control, d_duration = self.energy(control, x[-1] * p.T0)
        k1, k2 = p.weights
        gradient = np.empty_like(x)
        gradient[:-1] = k1 / p.E0 * (self.A.T @ d_control.ravel())
        gradient[-1] = k1 / p.E0 * d_duration * p.T0 + k2
        valid = valid and bool(np.isfinite(energy))
        return k1 * energy / p.E0 + k2 * x[-1], gradient, energy, valid


def batch_energy(
    params: RobotParameters, control_points, duration, samples: int, measure: str, loop: bool = False
) -> np.ndarray:
    """One energy measure of a batch, (B, 3, N_p + 2) rad and (B,) s -> (B,), +inf outside the
    workspace (:func:`~capaman_sim.evaluation.trajectory_energy` with ``check=False``), compiled
    once per batch size: the batch axes carried through every operation, or with ``loop`` one
    trajectory at a time by ``jax.lax.map`` (faster on CPU for large batches: its arrays stay in
    cache)."""
    function = _compiled("map" if loop else "batch", params.structure, samples, measure)
    with jax.enable_x64(True):
        return np.asarray(
            function(
                model_values(params),
                jnp.asarray(control_points, dtype=jnp.float64),
                jnp.asarray(duration, dtype=jnp.float64),
            )
        )


# Smoothness of the torque and slider constraints SLSQP sees: each is the Kreisselmeier-Steinhauser
# aggregate KS(z) = max z + ln(sum exp(rho (z - max z))) / rho of a normalised quantity z (tau /
# tau_ref, s / b) over the grid, an upper bound on max z by at most ln(S) / rho (0.011 at 201
# samples: 0.02 N m of torque, 0.9 mm of slider travel, in the worst case of S equal peaks; a
# smooth peak is shared by a few samples, ln(3) / rho = 0.0022 tau_ref).
KS_RHO = 500.0
SLSQP_MARGIN = 1e-6  # relative: SLSQP's final point may violate its constraints by round-off


def _limit_function(structure: Structure, samples: int, jacobian: bool):
    """Jitted (values, control, duration, scales) -> (KS of tau/tau_ref, -tau/tau_ref, s/b, -s/b
    per leg (12,), valid), and with ``jacobian`` their Jacobian w.r.t. control (12, 3, N_p + 2) and
    duration (12,) between them.

    The Jacobian is assembled where it is cheap: the torques and slider travels of a sample depend
    on that sample's nine crank states (alpha, alpha_dot, alpha_ddot of the three legs) alone, so
    forward mode with nine tangents, each the same unit state at every sample, gives every
    sample's (6 x 9) Jacobian in one pass; the KS weights contract it over the outputs, and reverse
    mode pulls the resulting state cotangents back through the spline sampling (linear) to the
    control points and the duration, twelve rows at once."""
    key = ("limits", structure, int(samples), KS_RHO, jacobian)
    if key not in _COMPILED:
        _configure()
        from capaman_sim.dynamics import rnea_leg_first
        from capaman_sim.trajectory import spline_samples

        from .limits import knot_states

        def states(control, duration, taps=True):  # (3 derivatives, 3 legs, grid + knots)
            grid = spline_samples(control, duration, samples, taps)[1:]
            knots = knot_states(control, duration)  # where alpha_ddot peaks
            return jnp.stack([jnp.concatenate([g, k], axis=-1) for g, k in zip(grid, knots, strict=True)])

        def pointwise(values, state):  # every sample's torques and slider travels from its own state
            tau_platform, tau_legs, _, motion = rnea_leg_first(
                traced(structure, values), state[0], state[1], state[2], None, False
            )
            return tau_platform + tau_legs, motion.slider, motion.valid

        def rows(tau, slider):  # the 12 normalised quantities (12, grid + knots); the knots hold no slider figure
            pad = jnp.full((3, tau.shape[-1] - samples), -jnp.inf)
            slider = jnp.concatenate([slider[..., :samples], pad], axis=-1)
            return jnp.concatenate([tau, -tau, slider, jnp.concatenate([-slider[:, :samples], pad], axis=-1)])

        def ks_of(z):  # KS per row and its gradient dKS/dz (the softmax weights)
            top = jnp.max(z, axis=-1, keepdims=True)
            weights = jnp.exp(KS_RHO * (z - top))
            total = jnp.sum(weights, axis=-1)
            return top[:, 0] + jnp.log(total) / KS_RHO, weights / total[:, None]

        def values_only(values, control, duration, scales):
            tau, slider, valid = pointwise(values, states(control, duration))
            return ks_of(rows(tau * scales[0], slider * scales[1]))[0], jnp.all(valid[:samples])

        def with_jacobian(values, control, duration, scales):
            state = states(control, duration)
            # the same linear map by the dense basis: its transpose is a product, the taps' a scatter
            pullback = jax.vjp(lambda c, d: states(c, d, False), control, duration)[1]
            tangents = jnp.eye(9, dtype=state.dtype).reshape(9, 3, 3, 1) * jnp.ones_like(state)
            (tau, slider, valid), (d_tau, d_slider, _) = jax.vmap(
                lambda tangent: jax.jvp(lambda s: pointwise(values, s), (state,), (tangent,)), out_axes=(None, 0)
            )(tangents)
            ks, weights = ks_of(rows(tau * scales[0], slider * scales[1]))
            d_slider = jnp.concatenate([d_slider[..., :samples], jnp.zeros_like(d_tau[..., samples:])], axis=-1)
            d_tau, d_slider = d_tau * scales[0], d_slider * scales[1]
            d_z = jnp.concatenate([d_tau, -d_tau, d_slider, -d_slider], axis=1)  # (9 states, 12, grid + knots)
            cotangents = jnp.moveaxis((d_z * weights).reshape(3, 3, 12, -1), 2, 0)  # (12, 3, 3, grid + knots)
            d_control, d_duration = jax.vmap(pullback)(cotangents)
            return ks, d_control, d_duration, jnp.all(valid[:samples])

        _COMPILED[key] = jax.jit(with_jacobian if jacobian else values_only)
    return _COMPILED[key]


class LimitConstraints:
    """The robot's limits of a :class:`~optimize.problem.TrajectoryProblem` as smooth inequality
    constraints g(x) >= 0 for SLSQP, with their exact Jacobian (``optimize.limits``):

    * acceleration at every knot, both signs: x_T^2 -+ alpha_ddot_knot(T = T0) / a_max >= 0
      (alpha_ddot scales as 1 / T^2, so each row is a polynomial of the genes, exact);
    * jerk in every span likewise with x_T^3 and j_max;
    * torque and slider travel per leg and side: the bound less the KS aggregate of the grid
      (:data:`KS_RHO`), differentiated by JAX through the one Newton-Euler implementation.

    Rows of limits that are off (infinite) are left out; each row keeps a relative margin
    :data:`SLSQP_MARGIN` so that SLSQP's final point is feasible, not at round-off beyond.
    ``servo=False`` leaves the servo bound's rows out. :meth:`values` gives g alone, the
    call g and its Jacobian; ``calls`` counts the calls."""

    def __init__(self, problem, servo: bool = True):
        self.problem = problem
        limits = problem.limits
        self.A, self.c = problem.gene_map()
        n = problem.n_points
        legs = [g[0] for g in problem.groups]  # equal legs give equal rows
        eye = np.eye(3 * (n + 2)).reshape(-1, 3, n + 2)
        self.linear = []  # (rows on the flattened control points, power of x_T, scale)
        from .limits import knot_accelerations, span_jerks

        for bound, operator, power in ((limits.accel, knot_accelerations, 2), (limits.jerk, span_jerks, 3)):
            if np.isfinite(bound):
                rows = operator(eye, problem.T0)[:, legs, :].reshape(3 * (n + 2), -1).T  # (rows, 3 (N + 2))
                self.linear.append((rows / bound, power))
        # the servo bound: (D4 rows per leg group (legs, N_p - 2, 3 (N_p + 2)), scale)
        self.quadratic: tuple[np.ndarray, float] | None = None
        if servo and limits.servo_active and n >= 4:
            from .limits import jerk_steps

            steps = jerk_steps(eye, 1.0)[:, legs, :]  # (3 (N + 2), legs, N - 2): fourth differences x (N - 1)^3
            self.quadratic = (np.moveaxis(steps, 0, -1), limits.servo_gain / (limits.servo_error**2 * problem.T0**7))
        self.dynamic = []  # (index in the 12 KS values, bound / scale) of the finite torque and slider bounds
        tau_ref, b = problem.params.torque_scale, float(np.mean(problem.params.crank_length))
        for block, (bounds, scale) in enumerate(((limits.torque, tau_ref), (limits.slider, b))):
            for k in range(3):
                if np.isfinite(bounds[k, 1]):
                    self.dynamic.append((6 * block + k, bounds[k, 1] / scale))
                if np.isfinite(bounds[k, 0]):
                    self.dynamic.append((6 * block + 3 + k, -bounds[k, 0] / scale))
        self.scales = np.array([1.0 / tau_ref, 1.0 / b])
        if self.dynamic:
            self._function = _limit_function(problem.params.structure, problem.samples, False)
            self._jacobian = _limit_function(problem.params.structure, problem.samples, True)
            self._values = model_values(problem.params)
        self.calls = 0

    @property
    def active(self) -> bool:
        return bool(self.linear or self.dynamic or self.quadratic is not None)

    def _dynamic(self, x: np.ndarray, jacobian: bool) -> tuple:
        """The compiled KS rows at genes ``x``: (ks (12,), valid), with ``jacobian`` also
        d ks / d control (12, 3, N_p + 2) and d ks / d T (12,) before valid."""
        p = self.problem
        control = (self.A @ x[:-1] + self.c).reshape(3, p.n_points + 2)
        function = self._jacobian if jacobian else self._function
        with jax.enable_x64(True):
            out = function(self._values, control, np.float64(x[-1] * p.T0), self.scales)
            return tuple(np.asarray(v) for v in out)

    def values(self, x) -> np.ndarray:
        """g (m,) at genes ``x`` (n_var,), as :meth:`__call__` without the Jacobian."""
        x = np.asarray(x, dtype=float)
        control = self.A @ x[:-1] + self.c
        values = []
        for rows, power in self.linear:
            level = rows @ control * x[-1] ** -power
            values += [1 - SLSQP_MARGIN - level, 1 - SLSQP_MARGIN + level]
        if self.quadratic is not None:
            values.append(1 - SLSQP_MARGIN - self._servo_ratio(self.quadratic, x, control)[0])
        if self.dynamic:
            ks, valid = self._dynamic(x, False)
            values.append(self._dynamic_rows(ks, bool(valid)))
        return np.concatenate(values) if values else np.zeros(0)

    @staticmethod
    def _servo_ratio(quadratic: tuple, x: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r per leg group, the jerk steps at T = T0 (legs, N - 2)) of the servo bound's rows
        ``quadratic`` (:attr:`quadratic`)."""
        rows, scale = quadratic
        steps = rows @ control  # the jerk steps at T = T0 (times T0^3)
        square = scale * np.sum(steps**2, axis=-1) / x[-1] ** 7  # r^2
        return np.sqrt(np.maximum(square, 1e-300)), steps

    def _dynamic_rows(self, ks: np.ndarray, valid: bool) -> np.ndarray:
        """g of the finite torque and slider bounds from the KS values; -1 (infeasible) each
        outside the workspace."""
        index = [i for i, _ in self.dynamic]
        if not (valid and np.all(np.isfinite(ks))):
            return np.full(len(index), -1.0)
        bound = np.array([v for _, v in self.dynamic])
        return bound * (1 - SLSQP_MARGIN) - ks[index] - SLSQP_MARGIN

    def __call__(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(g (m,), dg/dx (m, n_var)) at genes ``x`` (n_var,); g >= 0 where every limit holds."""
        self.calls += 1
        p, x = self.problem, np.asarray(x, dtype=float)
        control = self.A @ x[:-1] + self.c
        values, jacobians = [], []
        for rows, power in self.linear:
            level = rows @ control  # alpha_ddot (or jerk) at T = T0, over its bound
            grad_genes = rows @ self.A
            scale = x[-1] ** -power  # the level at the duration x_T T0, over the bound: 1 - it >= 0
            for sign in (1.0, -1.0):
                values.append(1 - SLSQP_MARGIN - sign * level * scale)
                jac = np.empty((len(level), len(x)))
                jac[:, :-1] = -sign * scale * grad_genes
                jac[:, -1] = sign * power * level * scale / x[-1]
                jacobians.append(jac)
        if self.quadratic is not None:  # 1 - r >= 0 per leg group, r = sqrt(c sum dj^2 / T) / delta
            rows, scale = self.quadratic
            ratio, steps = self._servo_ratio(self.quadratic, x, control)
            values.append(1 - SLSQP_MARGIN - ratio)
            jac = np.empty((len(steps), len(x)))
            jac[:, :-1] = -(scale / x[-1] ** 7 / ratio)[:, None] * (np.einsum("li,lij->lj", steps, rows) @ self.A)
            jac[:, -1] = 3.5 * ratio / x[-1]
            jacobians.append(jac)
        if self.dynamic:
            ks, d_control, d_duration, valid = self._dynamic(x, True)
            index = [i for i, _ in self.dynamic]
            values.append(self._dynamic_rows(ks, bool(valid)))
            jac = np.zeros((len(index), len(x)))  # outside the workspace: no direction (f returns its cap)
            if bool(valid) and np.all(np.isfinite(ks)):
                jac[:, :-1] = -(d_control[index].reshape(len(index), -1) @ self.A)
                jac[:, -1] = -d_duration[index] * p.T0
            jacobians.append(jac)
        if not values:
            return np.zeros(0), np.zeros((0, len(x)))
        return np.concatenate(values), np.vstack(jacobians)
