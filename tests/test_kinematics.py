"""Closed-form kinematics against the loop equations, finite differences and the MJCF itself."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from capaman_sim.cases import all_cases
from capaman_sim.errors import WorkspaceError
from capaman_sim.kinematics import (
    euler_rotation,
    forward_kinematics,
    inverse_kinematics,
    loop_residual,
    platform_motion,
    rotation_to_quaternion,
    slider_travel,
)
from capaman_sim.model import RobotParameters, load_model
from capaman_sim.simulation.assembly import close_loops, loop_violation, mjcf_state

PARAMS = RobotParameters.from_model(load_model())
CASES = all_cases()


def case_angles(case):
    """Crank angles drawn uniformly from a case's range, leg by leg."""
    return st.tuples(*(st.floats(float(lo), float(hi)) for lo, hi in zip(case.lower, case.upper, strict=True))).map(
        np.array
    )


any_case_angles = st.sampled_from(CASES).flatmap(case_angles)


@settings(max_examples=300, deadline=None)
@given(any_case_angles)
def test_closed_form_pose_closes_every_loop(alpha):
    # H_k = P + r_p R u_k must sit at the coupler top (y_k, z_k) of leg k: 1e-12 m is a thousand
    # times the round-off of 0.1 m quantities and a billion times below any modelling error
    pose = forward_kinematics(PARAMS, alpha)
    assert np.max(np.abs(loop_residual(PARAMS, alpha, pose.position, pose.rotation))) < 1e-12
    R = pose.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@settings(max_examples=200, deadline=None)
@given(any_case_angles)
def test_inverse_kinematics_inverts_forward_kinematics(alpha):
    pose = forward_kinematics(PARAMS, alpha)
    np.testing.assert_allclose(inverse_kinematics(PARAMS, pose.position, pose.rotation), alpha, atol=1e-12)
    again = forward_kinematics(PARAMS, inverse_kinematics(PARAMS, pose.position, pose.rotation))
    np.testing.assert_allclose(again.position, pose.position, atol=1e-13)


def literal_closed_form(alpha):
    """Eq. (1)-(2) as printed, with inverse trigonometric functions, psi by atan2."""
    b, h, r_p = PARAMS.crank_length, PARAMS.bar_height, PARAMS.platform_radius
    y, z = b * np.cos(alpha), b * np.sin(alpha) + h
    v1 = z[0] ** 2 + z[1] ** 2 + z[2] ** 2 - z[0] * z[1] - z[0] * z[2] - z[1] * z[2]
    phi = np.arccos(2 / (3 * r_p) * np.sqrt(v1))
    psi = np.arctan2(-np.sqrt(3) * (z[2] - z[1]), -(2 * z[0] - z[1] - z[2]))
    theta = np.arcsin(2 * y.sum() / (3 * r_p * (1 + np.sin(phi)))) - psi
    x = (y[2] - y[1]) / np.sqrt(3) - r_p / 2 * (1 - np.sin(phi)) * np.cos(psi - theta)
    yp = y[0] - r_p * (np.cos(theta) * np.sin(psi) + np.sin(theta) * np.sin(phi) * np.cos(psi))
    return np.array([x, yp, z.mean()]), np.array([theta, phi, psi])


def test_matches_the_printed_inverse_trigonometric_form(rng):
    alpha = rng.uniform(np.radians(50), np.radians(130), (200, 3))
    pose = forward_kinematics(PARAMS, alpha)
    for a, p, R in zip(alpha, pose.position, pose.rotation, strict=True):
        position, euler = literal_closed_form(a)
        np.testing.assert_allclose(p, position, atol=1e-12)
        np.testing.assert_allclose(R, euler_rotation(*euler), atol=1e-9)  # psi ill-conditioned near level


def test_printed_arctan_loses_the_quadrant(rng):
    # docs/mechanism.md: tg^-1 taken literally violates the loop equations by centimetres
    alpha = rng.uniform(np.radians(50), np.radians(130), (200, 3))
    worst = 0.0
    for a in alpha:
        position, (theta, phi, psi) = literal_closed_form(a)
        z = PARAMS.crank_length * np.sin(a) + PARAMS.bar_height
        psi_principal = np.arctan(np.sqrt(3) * (z[2] - z[1]) / (2 * z[0] - z[1] - z[2]))
        theta_p = theta + psi - psi_principal
        R = euler_rotation(theta_p, phi, psi_principal)
        worst = max(worst, np.max(np.abs(loop_residual(PARAMS, a, position, R))))
    assert worst > 1e-2


def test_level_pose_for_equal_angles(params):
    alpha = np.full(3, np.radians(70.0))
    pose = forward_kinematics(params, alpha)
    assert pose.position[:2] == pytest.approx([0, 0], abs=1e-15)
    assert pose.rotation[2, 2] == pytest.approx(1.0, abs=1e-15)  # phi = 90 deg
    theta, phi, psi = pose.euler
    assert phi == pytest.approx(np.pi / 2) and psi == 0.0
    y = params.crank_length[0] * np.cos(alpha[0])
    assert theta == pytest.approx(np.arcsin(y / params.platform_radius), abs=1e-14)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_mjcf_closed_by_mujoco_has_the_closed_form_pose(model, params, case):
    # MuJoCo closes the loops with its own kinematics (Gauss-Newton on the connect sites); the
    # platform must land where eq. (1)-(5) put it, and the sliders at s_k
    platform = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    data = mujoco.MjData(model)
    for alpha in (case.start, 0.5 * (case.start + case.end), case.end):
        qpos = close_loops(model, params, alpha)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        pose = forward_kinematics(params, alpha)
        np.testing.assert_allclose(data.xpos[platform], pose.position, atol=1e-9)
        np.testing.assert_allclose(data.xmat[platform].reshape(3, 3), pose.rotation, atol=1e-9)
        np.testing.assert_allclose(
            qpos[params.layout.slider_qpos], slider_travel(params, pose.position, pose.rotation), atol=1e-9
        )


def test_analytic_state_closes_the_mjcf_loops(model, params, rng):
    alpha = rng.uniform(np.radians(50), np.radians(130), (50, 3))
    zeros = np.zeros_like(alpha)
    qpos, _ = mjcf_state(params, alpha, zeros, platform_motion(params, alpha, zeros, zeros))
    assert np.max(loop_violation(model, qpos)) < 1e-12


def derivative(f, x, dx, h):
    """Fourth-order central difference of f along x + s dx at s = 0."""
    return (-f(x + 2 * h * dx) + 8 * f(x + h * dx) - 8 * f(x - h * dx) + f(x - 2 * h * dx)) / (12 * h)


def angular_velocity_of(rotations_at, h):
    """omega from R(s) sampled by a callable, via the skew part of R_dot R^T."""
    dR = (-rotations_at(2 * h) + 8 * rotations_at(h) - 8 * rotations_at(-h) + rotations_at(-2 * h)) / (12 * h)
    W = dR @ np.swapaxes(rotations_at(0.0), -1, -2)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1)


def test_twist_and_its_derivative_agree_with_finite_differences(params, rng):
    # 4th-order differences with h = 1e-4: truncation ~h^4 = 1e-16, round-off ~1e-16 / h = 1e-12,
    # amplified near the level pose (psi ill-conditioned) by ~1e3: tolerance 1e-8
    alpha = rng.uniform(np.radians(50), np.radians(130), (400, 3))
    rate = rng.normal(size=alpha.shape) * 3
    accel = rng.normal(size=alpha.shape) * 30
    h = 1e-4
    m = platform_motion(params, alpha, rate, accel)
    position = lambda a: forward_kinematics(params, a).position  # noqa: E731
    np.testing.assert_allclose(m.velocity, derivative(position, alpha, rate, h), atol=1e-8)
    omega = angular_velocity_of(lambda s: forward_kinematics(params, alpha + s * rate).rotation, h)
    np.testing.assert_allclose(m.angular_velocity, omega, atol=1e-8)
    slider = lambda a: slider_travel(params, *(lambda p: (p.position, p.rotation))(forward_kinematics(params, a)))  # noqa: E731
    np.testing.assert_allclose(m.slider_velocity, derivative(slider, alpha, rate, h), atol=1e-8)
    # acceleration: differentiate the twist along the motion (alpha, rate) -> (rate, accel)
    state = np.concatenate([alpha, rate], axis=-1)
    along = np.concatenate([rate, accel], axis=-1)
    at = lambda s: platform_motion(params, s[..., :3], s[..., 3:], accel)  # noqa: E731
    scale = 1e-5  # s along the motion: rate * 1e-5 keeps the step within the 1e-4 rad above
    np.testing.assert_allclose(m.acceleration, derivative(lambda s: at(s).velocity, state, along, scale), atol=1e-6)
    np.testing.assert_allclose(
        m.angular_acceleration, derivative(lambda s: at(s).angular_velocity, state, along, scale), atol=1e-6
    )
    np.testing.assert_allclose(
        m.slider_acceleration, derivative(lambda s: at(s).slider_velocity, state, along, scale), atol=1e-6
    )


def test_angles_outside_the_crank_range_are_refused(params):
    with pytest.raises(WorkspaceError, match=r"alpha_2 leaves the crank range \[20.0, 160.0\] deg") as info:
        forward_kinematics(params, np.radians([90.0, 10.0, 90.0]))
    assert "\n" not in str(info.value)
    with pytest.raises(WorkspaceError, match="not a finite number"):
        platform_motion(params, np.array([np.nan, 1.0, 1.0]), np.zeros(3), np.zeros(3))


def test_unchecked_evaluation_marks_instead_of_raising(params):
    alpha = np.radians([[90.0, 90.0, 90.0], [90.0, 10.0, 90.0]])
    pose = forward_kinematics(params, alpha, check=False)
    assert pose.valid.tolist() == [True, False]
    assert np.all(np.isfinite(pose.position[0])) and np.all(np.isnan(pose.position[1]))


def test_unreachable_pose_is_refused_by_inverse_kinematics(params):
    with pytest.raises(WorkspaceError, match="not reachable"):
        inverse_kinematics(params, np.array([0.0, 0.0, 0.3]), np.eye(3))


def test_quaternion_matches_mujoco(params, rng):
    alpha = rng.uniform(np.radians(50), np.radians(130), (100, 3))
    rotations = forward_kinematics(params, alpha).rotation
    ours = rotation_to_quaternion(rotations)
    for R, q in zip(rotations, ours, strict=True):
        theirs = np.zeros(4)
        mujoco.mju_mat2Quat(theirs, R.ravel())
        theirs *= np.sign(theirs[0])
        np.testing.assert_allclose(q, theirs, atol=1e-14)
    half_turn = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(np.abs(rotation_to_quaternion(half_turn)), [0, 0, 0, 1], atol=1e-15)
