"""Uniform cubic B-spline trajectories (eq. 6-7) against scipy's independent B-spline."""

import json

import numpy as np
import pytest

from capaman_sim.errors import TrajectoryError
from capaman_sim.trajectory import (
    CubicBSplineTrajectory,
    basis_matrix,
    check_bounds,
    load_trajectory,
    rest_accel_control_points,
    rest_to_rest_points,
)


@pytest.mark.parametrize("n_points", [4, 7, 80])
def test_basis_is_cox_de_boor_on_uniform_knots(rng, n_points):
    # scipy.interpolate.BSpline evaluates the Cox-de Boor recursion of eq. (7) itself
    trajectory = CubicBSplineTrajectory(rng.normal(size=(3, n_points + 2)), 0.7)
    splines = trajectory.to_scipy()
    t = np.linspace(0.0, 0.7, 333)
    for d in range(3):
        reference = np.stack([s.derivative(d)(t) if d else s(t) for s in splines], axis=-1)
        scale = np.max(np.abs(reference))
        np.testing.assert_allclose(trajectory(t, d), reference, atol=1e-12 * scale)
    grid = trajectory.sample(333)
    for d, values in enumerate((grid.alpha, grid.alpha_dot, grid.alpha_ddot)):
        np.testing.assert_allclose(values, trajectory(t, d), atol=1e-12 * np.max(np.abs(values)))


def test_interpolation_points_zero_end_rates_and_control_point_count(rng):
    points = rng.uniform(0.9, 2.2, (3, 80))
    trajectory = CubicBSplineTrajectory.from_points(points, 0.3)
    assert trajectory.control_points.shape == (3, 82)  # N_p + 2 per leg
    np.testing.assert_allclose(trajectory.knot_values(), points, atol=1e-13)
    knots = np.linspace(0.0, 0.3, 80)
    np.testing.assert_allclose(trajectory(knots), points.T, atol=1e-13)
    np.testing.assert_allclose(trajectory(np.array([0.0, 0.3]), 1), 0.0, atol=1e-10)


def test_initial_profile_is_reproduced_exactly():
    # the spline space on the knots contains every cubic: the rest-to-rest cubic is exact
    start, end = np.radians([50.0, 60.0, 80.0]), np.radians([130.0, 90.0, 100.0])
    trajectory = CubicBSplineTrajectory.from_points(rest_to_rest_points(start, end, 80), 0.3)
    t = np.linspace(0, 0.3, 1001)
    s = t / 0.3
    np.testing.assert_allclose(trajectory(t), start + np.outer(3 * s**2 - 2 * s**3, end - start), atol=1e-13)
    np.testing.assert_allclose(trajectory(t, 2), np.outer((6 - 12 * s) / 0.09, end - start), atol=1e-9)


def test_time_scaling_keeps_the_path_and_scales_the_derivatives(rng):
    trajectory = CubicBSplineTrajectory(rng.normal(size=(3, 12)), 0.5)
    slower = trajectory.with_duration(2.0)
    s = np.linspace(0, 1, 50)
    np.testing.assert_allclose(slower(2.0 * s), trajectory(0.5 * s), atol=1e-14)
    np.testing.assert_allclose(slower(2.0 * s, 1), trajectory(0.5 * s, 1) / 4, atol=1e-12)
    np.testing.assert_allclose(slower(2.0 * s, 2), trajectory(0.5 * s, 2) / 16, atol=1e-10)


def test_batches_broadcast_durations(rng):
    control = rng.normal(size=(5, 3, 10))
    durations = np.linspace(0.2, 1.0, 5)
    batch = CubicBSplineTrajectory(control, durations)
    grid = batch.sample(41)
    assert grid.alpha.shape == (5, 41, 3) and grid.t.shape == (5, 41)
    for i in range(5):
        single = CubicBSplineTrajectory(control[i], durations[i]).sample(41)
        np.testing.assert_allclose(grid.alpha_ddot[i], single.alpha_ddot, rtol=1e-14)


def test_basis_matrix_is_cached_and_read_only():
    assert basis_matrix(80, 201, 1) is basis_matrix(80, 201, 1)
    with pytest.raises(ValueError):
        basis_matrix(80, 201, 0)[0, 0] = 1.0
    np.testing.assert_allclose(basis_matrix(80, 201, 0).sum(axis=1), 1.0, atol=1e-14)  # partition of unity


def test_rest_outside_the_time_interval():
    trajectory = CubicBSplineTrajectory.from_points(rest_to_rest_points([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], 6), 1.0)
    np.testing.assert_allclose(trajectory(np.array([-1.0, 2.0])), [[1.0] * 3, [2.0] * 3], atol=1e-14)
    assert np.all(trajectory(np.array([-1.0, 2.0]), 1) == 0)


@pytest.mark.parametrize("n_points", [0, 2, 3])
def test_too_few_points_are_refused(n_points):
    with pytest.raises(TrajectoryError, match="N_p must be at least 4"):
        rest_to_rest_points([1, 1, 1], [2, 2, 2], n_points)
    with pytest.raises(TrajectoryError, match="N_p must be at least 4"):
        CubicBSplineTrajectory(np.zeros((3, n_points + 2)), 1.0)


@pytest.mark.parametrize("duration", [0.0, -1.0, np.nan, np.inf])
def test_non_positive_durations_are_refused(duration):
    with pytest.raises(TrajectoryError, match="duration T must be a positive"):
        CubicBSplineTrajectory(np.zeros((3, 10)), duration)


def test_bounds_violation_names_leg_time_and_angle():
    points = rest_to_rest_points(np.radians([50, 50, 50]), np.radians([130, 130, 130]), 10)
    points[1, 5] = np.radians(140)
    trajectory = CubicBSplineTrajectory.from_points(points, 1.0)
    with pytest.raises(
        TrajectoryError,
        match=r"alpha_2 = 1[34]\d\.\d{3} deg at t = 0\.\d{4} s leaves its range \[50\.000, 130\.000\] deg",
    ):
        check_bounds(trajectory, np.radians([50] * 3), np.radians([130] * 3), 500)


def test_trajectory_files(tmp_path):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"control_points": np.ones((3, 10)).tolist(), "T": 0.5, "case": 1}))
    trajectory, document = load_trajectory(path)
    assert trajectory.n_points == 8 and document["case"] == 1
    for text, message in [
        ("{", "not valid JSON"),
        ('{"T": 1}', "needs the keys"),
        ('{"T": 1, "control_points": [[1, 2]]}', "shape"),
        ('{"T": "x", "control_points": [[1]]}', "'T' must be a number of seconds, got 'x'"),
        ('{"T": 1, "control_points": [[1, "2"]]}', "must be 3 lists of numbers"),
    ]:
        path.write_text(text)
        with pytest.raises(TrajectoryError, match=message):
            load_trajectory(path)
    with pytest.raises(TrajectoryError, match="not found"):
        load_trajectory(tmp_path / "missing.json")


@pytest.mark.parametrize("n_points", [4, 10, 80])
def test_rest_accel_splines_start_and_stop_with_zero_rate_and_acceleration(n_points):
    start, end = np.radians([50.0, 60.0, 80.0]), np.radians([130.0, 90.0, 100.0])
    trajectory = CubicBSplineTrajectory(rest_accel_control_points(start, end, n_points), 0.4)
    ends = np.array([0.0, 0.4])
    np.testing.assert_allclose(trajectory(ends), [start, end], rtol=0, atol=1e-14)
    for derivative in (1, 2):
        np.testing.assert_allclose(trajectory(ends, derivative), 0.0, rtol=0, atol=1e-9)
    # and the acceleration is continuous there (it is a cubic spline): small just inside
    assert np.max(np.abs(trajectory(np.array([1e-6, 0.4 - 1e-6]), 2))) < 1e-3 * np.max(
        np.abs(trajectory.sample(401).alpha_ddot)
    )
    # monotone from start to end, never beyond them
    alpha = trajectory.sample(401).alpha
    assert np.all(np.diff(alpha, axis=0) * np.sign(end - start) >= -1e-15)


def test_a_cases_rest_accel_trajectory_follows_the_quintic_profile():
    from capaman_sim.cases import load_case

    case = load_case(3)
    trajectory = case.initial_trajectory(rest="accel")
    t = np.linspace(0.0, case.T0, 301)
    s = t / case.T0
    quintic = case.start + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, case.end - case.start)
    # variation diminishing: the spline of its control points stays within 1 % of the range of it
    assert np.max(np.abs(trajectory(t) - quintic)) < 0.01 * np.max(np.abs(case.end - case.start))
    assert case.initial_trajectory().n_points == trajectory.n_points == 80
    with pytest.raises(TrajectoryError, match="unknown rest condition 'jerk'"):
        case.initial_trajectory(rest="jerk")
