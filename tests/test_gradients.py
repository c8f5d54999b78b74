"""Exact gradients (optimize.gradients: JAX reverse mode of the one implementation) against central
differences of the numpy evaluation, the level platform, the kinks of |x|, the gene box and the
lazy import of JAX.

One compiled function serves the whole module (N_p = 80, 201 samples, absolute work, the nominal
structure): the tilted model below has the same structure, so it reuses it.
"""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from capaman_sim.dynamics import rnea_leg_first
from capaman_sim.evaluation import trajectory_energy
from capaman_sim.trajectory import CubicBSplineTrajectory, spline_samples
from model_variants import ROOT, _tilt, edited_model
from optimize import gradients
from optimize.problem import TrajectoryProblem

STEP = 1e-5  # rad (and T / T0): a control point of N_p = 80 moved by 1e-3 changes alpha_ddot by ~60 rad/s^2
# and flips the sign of many samples' power; at 1e-5 round-off limits the differences to ~4e-11


def sample_powers(params, control_points, duration, samples):
    """tau_k alpha_dot_k leg-first (3, B, S) of a batch (numpy)."""
    _, a, a_dot, a_ddot = spline_samples(control_points, duration, samples)
    tau_p, tau_l, _, _ = rnea_leg_first(params, a, a_dot, a_ddot, None, check=False)
    return (tau_p + tau_l) * a_dot


def richardson_gradient(function, x, step=STEP):
    """Central differences at steps h and h / 2, Richardson-extrapolated; ``function`` maps a
    batch (B, n) to (B,). Also the stencil itself (4n, n), for the kink detector."""
    n = len(x)
    eye = np.eye(n)
    stencil = np.vstack([x + step * eye, x - step * eye, x + step / 2 * eye, x - step / 2 * eye])
    f = function(stencil)
    coarse, fine = (f[:n] - f[n : 2 * n]) / (2 * step), (f[2 * n : 3 * n] - f[3 * n :]) / step
    return (4 * fine - coarse) / 3, stencil


def straddling(powers_at, x, stencil):
    """Components whose stencil changes the sign of some sample's power: the central difference
    there straddles a kink of |x| and measures no derivative. ``powers_at`` maps a batch of
    points to (3, B, S). Powers below 1e-12 of the largest count as zero: at rest ends alpha_dot
    is 0 up to the round-off of a fused multiply-add (a few 1e-15), which moves E by 1e-18."""
    n = len(x)
    here, there = powers_at(x[None]), powers_at(stencil)
    floor = 1e-12 * np.max(np.abs(here))
    here, there = (np.sign(np.where(np.abs(p) > floor, p, 0.0)) for p in (here[:, 0], there))
    return np.any(there != here[:, None], axis=(0, 2)).reshape(4, n).any(axis=0)


def off_symmetric(problem, rng, size=0.08):
    """Genes off the case's symmetric initial trajectory: each leg group follows the initial
    cubic in a randomly warped time s + a sin(pi s) + b sin(2 pi s) (monotone, so the control
    points are too and no crank reverses: few samples of near-zero power), at a random duration.
    Within the gene box by construction."""
    x = problem.initial_x(problem.case.T0 * rng.uniform(0.8, 1.3))
    s = (np.arange(problem.n_free) + problem.pinned - 1.0) / (problem.n_points - 1)
    for i, group in enumerate(problem.groups):
        a, b = rng.uniform(-size, size, 2)
        warped = np.clip(s + a * np.sin(np.pi * s) + b * np.sin(2 * np.pi * s), 0.0, 1.0)
        start, end = problem.case.start[group[0]], problem.case.end[group[0]]
        x[i * problem.n_free : (i + 1) * problem.n_free] = start + (end - start) * (3 * warped**2 - 2 * warped**3)
    return x


def problem_powers(problem):
    return lambda X: sample_powers(problem.params, problem.control_points(X), X[:, -1] * problem.T0, problem.samples)


def check_objective_gradient(problem, x):
    """max |AD - FD| / max |AD| over the components whose stencil straddles no kink, the count of
    those left out, and |f_AD - f_numpy|."""
    f, gradient, _, valid = gradients.ExactObjective(problem)(x)
    assert valid and np.all(np.isfinite(gradient))
    reference, stencil = richardson_gradient(lambda X: problem.evaluate(X).f, x)
    kinks = straddling(problem_powers(problem), x, stencil)
    error = np.max(np.abs(gradient - reference)[~kinks]) / np.max(np.abs(gradient))
    return error, int(kinks.sum()), abs(f - problem.evaluate(x[None]).f[0])


@pytest.fixture(scope="module")
def problems(params, cases):
    return {case.number: TrajectoryProblem(params, case) for case in cases}


@pytest.mark.parametrize("number", [1, 2, 3, 4, 5])
def test_gradient_of_f_agrees_with_central_differences_away_from_kinks(problems, number):
    # measured <= 4.3e-11 (the differences' round-off); 100x that. Points off the symmetric
    # initial trajectories, where a sample's power can be exactly zero (cases 1, 3, 4 at t = T / 2)
    problem = problems[number]
    x = off_symmetric(problem, np.random.default_rng(number))
    error, kinks, value_error = check_objective_gradient(problem, x)
    print(f"case {number}: {error:.1e}, {kinks} of {len(x)} components straddle a kink")
    assert error < 4e-9, (error, kinks)
    assert kinks < len(x) // 8
    assert value_error < 1e-12


def test_gradient_of_f_under_rest_accel(params, cases):
    # three pinned control points at each end: another gene map, the same compiled energy
    problem = TrajectoryProblem(params, cases[2], rest="accel")
    error, kinks, value_error = check_objective_gradient(problem, off_symmetric(problem, np.random.default_rng(3)))
    assert error < 4e-9 and kinks < problem.n_var // 8 and value_error < 1e-12, (error, kinks)


def test_gradient_of_the_energy_in_control_points_and_duration(params, cases):
    # dE/dp and dE/dT of one trajectory (every control point free, the end ones too) against
    # central differences of trajectory_energy
    rng = np.random.default_rng(7)
    case = cases[2]
    base = case.initial_trajectory()
    control = base.control_points + 0.01 * np.sin(np.linspace(0, 3 * np.pi, 82)) * rng.normal(size=(3, 1))
    T = 0.37
    exact = gradients.ExactEnergy(params, 201, "absolute")
    value, valid, d_control, d_duration = exact(control, T)
    assert valid
    assert value == pytest.approx(
        float(trajectory_energy(params, CubicBSplineTrajectory(control, T), 201, "absolute")), rel=1e-13
    )
    x = np.append(control.ravel(), T)

    def energy_of(X):
        return trajectory_energy(
            params, CubicBSplineTrajectory(X[:, :-1].reshape(-1, 3, 82), X[:, -1]), 201, "absolute", check=False
        )

    reference, stencil = richardson_gradient(energy_of, x)
    kinks = straddling(lambda X: sample_powers(params, X[:, :-1].reshape(-1, 3, 82), X[:, -1], 201), x, stencil)
    gradient = np.append(d_control.ravel(), d_duration)
    error = np.max(np.abs(gradient - reference)[~kinks]) / np.max(np.abs(gradient))
    print(f"energy gradient: {error:.1e}, {kinks.sum()} of {len(x)} components straddle a kink")
    assert error < 4e-9 and kinks.sum() < len(x) // 4


def test_the_level_platform_has_a_finite_exact_gradient(params, cases):
    # case 1 moves all three legs alike: the platform is level at every sample, where psi alone is
    # undefined and sqrt(num^2 + den^2) = 0; the gradient with the legs independent (directions
    # that tilt the platform) must be finite and right. A literal port of the old closed form gave
    # NaN here
    case = dataclasses.replace(cases[0], equal_legs=())
    problem = TrajectoryProblem(params, case)
    x = problem.initial_x(0.4)
    error, kinks, value_error = check_objective_gradient(problem, x)
    assert error < 4e-9 and kinks < len(x) // 4, (error, kinks)
    assert value_error < 1e-12


def test_a_tilted_model_reuses_the_compiled_gradient_and_gets_its_own_numbers(params, cases, problems):
    # the model's numbers are arguments of the compiled function: a robot on an inclined base
    # (same structure) differentiates with its own gravity, without a second compilation
    problems[3]  # the nominal problem's objective is compiled by now (module fixture)
    gradients.ExactObjective(problems[3])(problems[3].initial_x())
    compiled = dict(gradients._COMPILED)
    tilted = type(params).from_model(edited_model(_tilt))
    assert tilted.structure == params.structure
    problem = TrajectoryProblem(tilted, cases[2])
    x = off_symmetric(problem, np.random.default_rng(11))
    error, kinks, value_error = check_objective_gradient(problem, x)
    assert error < 4e-9 and kinks < len(x) // 8 and value_error < 1e-12
    assert gradients._COMPILED.keys() == compiled.keys()
    nominal_f = gradients.ExactObjective(TrajectoryProblem(params, cases[2]))(x)[0]
    assert abs(nominal_f - gradients.ExactObjective(problem)(x)[0]) > 1e-3  # gravity really entered


def test_at_a_kink_the_objective_is_the_exact_one_and_the_gradient_a_one_sided_slope(problems):
    # case 3's initial trajectory: at t = T / 2 a crank is momentarily at rest with zero
    # acceleration, its power exactly zero. f stays the paper's |x| (f = 1 there), and each
    # component of the gradient is one of the two one-sided slopes, never their average
    # (d|x|/dx = 1 at x = 0 is JAX's convention)
    problem = problems[3]
    x = problem.initial_x()
    f, gradient, _, _ = gradients.ExactObjective(problem)(x)
    assert f == pytest.approx(1.0, abs=1e-13)
    h = 1e-7
    n = len(x)
    values = problem.evaluate(np.vstack([x[None], x + h * np.eye(n), x - h * np.eye(n)])).f
    right, left = (values[1 : n + 1] - values[0]) / h, (values[0] - values[n + 1 :]) / h
    kinked = np.abs(right - left) > 1e-3 * np.max(np.abs(gradient))
    assert kinked.sum() >= 5  # the kink is real: several genes see two different slopes
    tol = 1e-5 * np.max(np.abs(gradient))
    one_sided = (np.abs(gradient - right) < tol) | (np.abs(gradient - left) < tol)
    assert np.all(one_sided[kinked])


@pytest.mark.parametrize("rest", ["velocity", "accel"])
def test_no_angle_bound_on_the_grid_can_bind_inside_the_gene_box(params, cases, rest):
    # the proof in optimize.problem's docstring, checked row by row: the smallest value of each
    # row G x + g over the gene box is >= 0 (to round-off) for every case, N_p and grid
    worst = np.inf
    for case in cases:
        for n_points in (5, 8, 10, 20, 80):
            for samples in (201, 401):
                problem = TrajectoryProblem(params, case, n_points=n_points, samples=samples, rest=rest)
                G, g = problem.linear_bound_constraints()
                lowest = np.sum(np.minimum(G * problem.xl, G * problem.xu), axis=1) + g
                worst = min(worst, lowest.min())
    assert worst > -1e-12, worst


def test_importing_the_optimisers_and_the_command_loads_no_jax():
    code = (
        "import sys; import optimize.methods, optimize.problem, optimize.ladder, capaman.cli; "
        "print('jax' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_the_compilation_cache_goes_to_the_user_cache_directory(monkeypatch, tmp_path):
    monkeypatch.delenv("CAPAMAN_JAX_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert gradients.cache_directory() == tmp_path / "capaman" / "jax"
    monkeypatch.setenv("CAPAMAN_JAX_CACHE", str(tmp_path / "elsewhere"))
    assert gradients.cache_directory() == tmp_path / "elsewhere"


def test_the_compilation_cache_is_set_before_the_first_compilation_and_not_in_the_repository(problems):
    import jax

    gradients.ExactObjective(problems[2])
    where = jax.config.jax_compilation_cache_dir
    assert where and ROOT not in __import__("pathlib").Path(where).resolve().parents


def test_a_compilation_cache_that_cannot_be_a_folder_is_one_warning_line_and_the_run_goes_on(tmp_path):
    # JAX itself would warn, in several lines, at every entry it fails to read or write
    cache = tmp_path / "cache"
    cache.write_text("not a folder")
    code = (
        "from capaman_sim.cases import load_case; from capaman_sim.model import RobotParameters; "
        "from optimize.gradients import batch_energy; t = load_case(1).initial_trajectory(n_points=8); "
        "print(batch_energy(RobotParameters.load(), t.control_points[None], [t.duration], 5, 'absolute')[0])"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**__import__("os").environ, "CAPAMAN_JAX_CACHE": str(cache)},
    )
    assert result.returncode == 0, result.stderr
    assert 0.5 < float(result.stdout) < 5  # case 1's initial trajectory: a joule or so, on 5 samples
    assert result.stderr == (
        f"capaman: warning: the JAX compilation cache {cache} cannot be used (it is a file, not "
        "a folder; set $CAPAMAN_JAX_CACHE to a folder): compiling without it\n"
    ), result.stderr
    assert cache.read_text() == "not a folder"


def test_the_limit_constraints_have_exact_jacobians_and_bound_what_the_problem_checks(params, cases):
    # every row SLSQP sees (knot accelerations, span jerks, the servo bound's jerk steps, KS of
    # torque and slider travel) against central differences of the same rows, and g >= 0 where
    # the problem calls the candidate within its limits. KS (rho 500) is stiff: measured 2.5e-6
    # relative at h = 1e-6 (truncation), 4e-5 allowed
    robot = dataclasses.replace(params, torque_limit=np.tile([-1.0, 1.0], (3, 1)))
    problem = TrajectoryProblem(
        robot, cases[2], n_points=20, limits={"max_jerk": 1e4, "servo_error": 0.05, "max_accel": 400.0}
    )
    constraints = gradients.LimitConstraints(problem)
    assert constraints.linear and constraints.dynamic and constraints.quadratic is not None
    rng = np.random.default_rng(3)
    x = problem.initial_x() + 0.002 * rng.standard_normal(problem.n_var)
    x[-1] = 1.3
    g, jac = constraints(x)
    # the values alone, as SLSQP reads them between Jacobians: their own compiled function, the
    # same rows to round-off (measured 0 or 2e-16)
    assert np.max(np.abs(constraints.values(x) - g)) < 1e-13
    h = 1e-6
    numeric = np.array(
        [(constraints.values(x + h * e) - constraints.values(x - h * e)) / (2 * h) for e in np.eye(len(x))]
    ).T
    assert np.max(np.abs(numeric - jac)) < 4e-5 * np.max(np.abs(jac))
    for scale in (1.3, 0.6, 0.35):  # slower to faster: within, then beyond some limit
        x[-1] = scale
        within = problem.evaluate(x[None]).feasible[0]
        assert within == bool(np.all(constraints(x)[0] >= 0)), scale
    assert not within  # the fastest breaks a limit
