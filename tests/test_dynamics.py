"""Newton-Euler torques against facts that do not come from the Newton-Euler code."""

import mujoco
import numpy as np
import pytest

from capaman_sim.cases import all_cases
from capaman_sim.dynamics import gravity_torques, rnea
from capaman_sim.energy import energies
from capaman_sim.evaluation import evaluate_trajectory, trajectory_energy
from capaman_sim.kinematics import platform_motion
from capaman_sim.simulation.assembly import close_loops, mechanical_energy, mjcf_state
from capaman_sim.simulation.inverse import inverse_replay
from capaman_sim.simulation.plan import plan_motion
from capaman_sim.trajectory import CubicBSplineTrajectory
from model_variants import edited_model

CASES = all_cases()


def mujoco_energy_rate(model, params, trajectory, t, h):
    """d/dt of MuJoCo's kinetic + potential energy at times t, by a 4th-order central difference
    of mj_energyPos + mj_energyVel evaluated at the assembled states t + j h."""

    def energy_at(times):
        alpha, rate, accel = (trajectory(times, d) for d in range(3))
        qpos, qvel = mjcf_state(params, alpha, rate, platform_motion(params, alpha, rate, accel))
        potential, kinetic = mechanical_energy(model, qpos, qvel)
        return potential + kinetic

    return (-energy_at(t + 2 * h) + 8 * energy_at(t + h) - 8 * energy_at(t - h) + energy_at(t - 2 * h)) / (12 * h)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_power_balance_against_mujoco_energies(model, params, case):
    # sum tau_k alpha_dot_k = d/dt (T + V), with T and V from MuJoCo's own mass matrix and body
    # positions. With h = 1e-5 T the difference's truncation is ~h^2 |E'''| ~ 1e-10 of the power
    # (the spline is only C2, so across knots the 4th order drops to 2nd) and its round-off
    # ~1e-16 E / h ~ 1e-11 W. Measured: at most 3.3e-10 over the cases and the model variants;
    # bound 3e-8, a hundred times that (a 1 % error in any inertia shows as 1e-3).
    trajectory = case.initial_trajectory()
    T = float(trajectory.duration)
    assert power_residual(model, params, trajectory, np.linspace(0.02 * T, 0.98 * T, 61), 1e-5 * T) <= 3e-8


def arbitrary_motion(rng):
    """A random spline with nonzero end rates, not a rest-to-rest cubic: every inertia term works."""
    points = np.radians(90) + rng.uniform(-0.6, 0.6, (3, 12))
    return CubicBSplineTrajectory.from_points(points, 0.4, start_rate=rng.normal(size=3), end_rate=rng.normal(size=3))


def power_residual(model, params, trajectory, t, h):
    """max |sum tau alpha_dot - dE/dt| / max |sum tau alpha_dot| along ``trajectory`` at times t."""
    alpha, rate, accel = (trajectory(t, d) for d in range(3))
    power = rnea(params, alpha, rate, accel).power.sum(axis=-1)
    return np.max(np.abs(power - mujoco_energy_rate(model, params, trajectory, t, h))) / np.max(np.abs(power))


def test_power_balance_on_an_arbitrary_motion(model, params, rng):
    # smooth within its knot spans at this h: measured 4.1e-12; bound 5e-10
    assert power_residual(model, params, arbitrary_motion(rng), np.linspace(0.01, 0.39, 77), 4e-6) <= 5e-10


def test_power_balance_on_model_variants(variant, rng):
    # a tilted base, armature, a payload off the platform's axis, other densities: the analytic
    # model read from each variant against that variant's own energies (measured <= 3.3e-10 and
    # 4.1e-12, as on the nominal model; with the slider's weight along u_k left out, 3e-3 tilted)
    name, model, params, _ = variant
    trajectory = CASES[2].initial_trajectory()
    assert power_residual(model, params, trajectory, np.linspace(0.006, 0.294, 61), 3e-6) <= 3e-8, name
    assert power_residual(model, params, arbitrary_motion(rng), np.linspace(0.01, 0.39, 77), 4e-6) <= 5e-10, name


def test_torques_equal_mujocos_constrained_inverse_dynamics_on_model_variants(variant):
    # MuJoCo's inverse dynamics of the variant's MJCF with the loop forces projected out
    # (inverse_replay): round-off only, measured <= 1.2e-14 of the peak torque; bound 1e-12
    name, model, params, _ = variant
    plan = plan_motion(params, CASES[2].initial_trajectory(), np.arange(601) * 5e-4)
    difference = np.max(np.abs(inverse_replay(model, params, plan).tau - plan.tau))
    assert difference <= 1e-12 * np.max(np.abs(plan.tau)), (name, difference)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_signed_work_is_the_change_of_potential_energy(model, params, case):
    # rest to rest: the kinetic energy is zero at both ends. Trapezoidal rule on 4001 samples:
    # error <= T^3 max|P''| / (12 N^2) ~ 1e-8 of the absolute work; bound 1e-6 of it.
    evaluation = evaluate_trajectory(params, case.initial_trajectory(), samples=4001)
    zero = np.zeros(3)
    ends = [mjcf_state(params, a, zero, platform_motion(params, a, zero, zero)) for a in (case.start, case.end)]
    (v0, k0), (v1, k1) = (mechanical_energy(model, q, v) for q, v in ends)
    assert k0 == 0 and k1 == 0
    assert evaluation.energy["signed"] == pytest.approx(v1 - v0, abs=1e-6 * evaluation.energy["absolute"])


def test_case_1_ends_at_its_start_height_in_mujoco(model, params):
    # why case 1's signed work is zero (README: so the paper's E0 cannot be signed work): MuJoCo,
    # closing the loops itself, puts the platform at 50 and at 130 deg at one height with one
    # potential energy. The signed work itself is held to MuJoCo's change of potential energy on
    # every case above (test_signed_work_is_the_change_of_potential_energy)
    case = CASES[0]
    poses = [close_loops(model, params, alpha) for alpha in (case.start, case.end)]
    (v0, _), (v1, _) = (mechanical_energy(model, q, np.zeros(model.nv)) for q in poses)
    assert abs(v1 - v0) <= 1e-12 * abs(v0) and abs(v0) > 1.0
    heights = []
    for qpos in poses:
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        heights.append(data.body("platform").xpos[2])
    assert heights[0] == pytest.approx(heights[1], abs=1e-12)
    assert not np.allclose(poses[0], poses[1])  # not the same pose: the sliders and cranks mirror


def assert_virtual_work(model, params, alpha):
    """tau_k = dV/d alpha_k with V MuJoCo's potential energy at configurations closed by MuJoCo
    itself (not by the closed form). Central difference with eps = 1e-4 rad: truncation
    eps^2 V''' / 6 ~ 1e-9 N m, closure error 1e-13 m * m g / eps ~ 1e-8 N m; measured at most
    8.8e-10 N m over the cases and the model variants: tolerance 1e-7 N m."""
    eps = 1e-4
    zero = np.zeros(model.nv)
    virtual = np.empty(3)
    for k in range(3):
        step = np.zeros(3)
        step[k] = eps
        up, down = (mechanical_energy(model, close_loops(model, params, alpha + s * step), zero)[0] for s in (1, -1))
        virtual[k] = (up - down) / (2 * eps)
    np.testing.assert_allclose(gravity_torques(params, alpha), virtual, rtol=0, atol=1e-7)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_static_torques_are_the_gravity_torques_of_virtual_work(model, params, case):
    assert_virtual_work(model, params, 0.5 * (case.start + case.end) + np.radians([3.0, -2.0, 1.0]))


def test_static_torques_on_model_variants(variant):
    name, model, params, _ = variant
    assert_virtual_work(model, params, np.radians([65.0, 112.0, 97.0]))


def test_ball_joint_forces_satisfy_the_platforms_newton_euler_equations(params, rng):
    # eq. (9)-(10) checked directly: sum F_k + M g = M a_P, sum rho_k x F_k = I w_dot + w x I w
    alpha = rng.uniform(np.radians(50), np.radians(130), (100, 3))
    rate, accel = rng.normal(size=alpha.shape) * 3, rng.normal(size=alpha.shape) * 30
    dyn = rnea(params, alpha, rate, accel)
    m = dyn.motion
    F = dyn.leg_forces
    np.testing.assert_allclose(
        F.sum(axis=-2) + params.platform_mass * params.gravity, params.platform_mass * m.acceleration, atol=1e-10
    )
    R = m.pose.rotation
    rho = params.platform_radius * np.einsum("nij,kj->nki", R, params.radial)
    inertia = R @ params.platform_inertia @ np.swapaxes(R, -1, -2)
    w, w_dot = m.angular_velocity, m.angular_acceleration
    expected = np.einsum("nij,nj->ni", inertia, w_dot) + np.cross(w, np.einsum("nij,nj->ni", inertia, w))
    np.testing.assert_allclose(np.cross(rho, F).sum(axis=-2), expected, atol=1e-10)


def test_along_the_prismatic_axis_the_ball_joint_carries_the_sliders_weight_and_inertia(variant, rng):
    # the slider's Newton equation along u_k: f_x = m (g . u_k) - (m + armature) s_ddot, with its
    # mass alone under gravity and the slide's armature only in its inertia; masses read here
    # from MuJoCo's bodies and dofs, not from RobotParameters
    name, model, params, _ = variant
    alpha = rng.uniform(np.radians(50), np.radians(130), (50, 3))
    dyn = rnea(params, alpha, rng.normal(size=alpha.shape) * 3, rng.normal(size=alpha.shape) * 30)
    mass = model.body_mass[[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"slider_{k}") for k in (1, 2, 3)]]
    inertia = mass + model.dof_armature[params.layout.slider_dof]
    expected = mass * (params.radial @ model.opt.gravity) - inertia * dyn.motion.slider_acceleration
    np.testing.assert_allclose(
        np.einsum("nki,ki->nk", dyn.leg_forces, params.radial), expected, rtol=0, atol=1e-12, err_msg=name
    )


def test_external_wrench_enters_by_virtual_power(params, rng):
    # (tau(w) - tau(0)) . alpha_dot = -w . twist for any wrench w and any crank rates
    alpha = rng.uniform(np.radians(50), np.radians(130), (50, 3))
    rate, accel = rng.normal(size=alpha.shape), rng.normal(size=alpha.shape)
    wrench = rng.normal(size=(50, 6))
    loaded, free = rnea(params, alpha, rate, accel, external_wrench=wrench), rnea(params, alpha, rate, accel)
    twist = free.motion.twist
    np.testing.assert_allclose(((loaded.tau - free.tau) * rate).sum(-1), -(wrench * twist).sum(-1), atol=1e-12)


def test_a_batch_is_evaluated_as_its_members(params, cases, rng):
    base = cases[2].initial_trajectory()
    control = base.control_points + rng.normal(0, 0.02, (4, 3, base.n_points + 2))
    durations = np.array([0.3, 0.5, 0.7, 1.1])
    batch = CubicBSplineTrajectory(control, durations)
    together = trajectory_energy(params, batch, 201, "absolute")
    alone = [
        trajectory_energy(params, CubicBSplineTrajectory(c, T), 201, "absolute")
        for c, T in zip(control, durations, strict=True)
    ]
    np.testing.assert_allclose(together, alone, rtol=1e-13)
    # and the batch path gives what the single evaluation reports
    assert alone[0] == pytest.approx(
        evaluate_trajectory(params, batch_member(batch, 0), 201).energy["absolute"], rel=1e-13
    )


def batch_member(batch, i):
    return CubicBSplineTrajectory(batch.control_points[i], batch.duration[i])


def test_infeasible_candidates_get_infinite_energy(params, cases):
    good = cases[0].initial_trajectory()
    bad = CubicBSplineTrajectory(good.control_points - np.radians(40), good.duration)  # down to 10 deg
    batch = CubicBSplineTrajectory(np.stack([good.control_points, bad.control_points]), [0.3, 0.3])
    values = trajectory_energy(params, batch, 101, "absolute", check=False)
    assert np.isfinite(values[0]) and values[1] == np.inf


def test_energy_measures_are_ordered_and_scale_with_time(params, cases):
    # |P| >= max(P, 0) >= P pointwise; a slower motion of the same path needs less absolute work
    for case in cases:
        e = evaluate_trajectory(params, case.initial_trajectory()).energy
        assert e["absolute"] >= e["positive"] >= e["signed"] - 1e-15
        slower = evaluate_trajectory(params, case.initial_trajectory(duration=3 * case.T0)).energy
        assert slower["absolute"] < e["absolute"]
        assert slower["signed"] == pytest.approx(e["signed"], abs=1e-4 * e["absolute"])


def test_energy_integrand_definitions():
    t = np.linspace(0.0, 1.0, 3)
    tau = np.array([[1.0, -2.0, 0.0]] * 3)
    rate = np.array([[1.0, 1.0, 5.0]] * 3)
    e = energies(t, tau, rate)
    assert e == {
        "signed": pytest.approx(-1.0),
        "absolute": pytest.approx(3.0),
        "positive": pytest.approx(1.0),
        "copper": pytest.approx(5.0),
    }


def legs_alone(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """The legs without the platform and its ball joints: each leg's parallelogram and its
    slider, nothing on top (the platform, its ball connects and the keyframe deleted)."""
    for k in (1, 2, 3):
        spec.delete(spec.equality(f"ball_{k}"))
    spec.delete(spec.body("platform"))
    spec.delete(spec.key("home"))
    return spec


def test_the_torque_splits_into_the_platforms_share_and_the_legs_own(variant, rng):
    # eq. 11, tau = tau_P + tau_M, checked share by share against MuJoCo: tau_M, the torque that
    # moves the legs' own links, is the crank torque of the legs alone (platform and ball joints
    # deleted) on the same motion, with the sliders driven along their axes; those slide forces
    # are the ball joints' u_k components. With the whole torque checked against the full model
    # (test_torques_equal_mujocos_constrained_inverse_dynamics_on_model_variants), tau_P is too.
    from capaman_sim.simulation.assembly import loop_constraints

    name, model, params, edits = variant
    legs = edited_model(*edits, legs_alone)
    alpha = rng.uniform(np.radians(55), np.radians(125), (20, 3))
    rate, accel = rng.normal(size=alpha.shape) * 3, rng.normal(size=alpha.shape) * 30
    dyn = rnea(params, alpha, rate, accel)
    m = dyn.motion
    joint = {
        n: mujoco.mj_name2id(legs, mujoco.mjtObj.mjOBJ_JOINT, n)
        for n in [f"{j}_{k}" for j in ("crank", "coupler", "follower", "slider") for k in (1, 2, 3)]
    }
    qadr = lambda j, k: legs.jnt_qposadr[joint[f"{j}_{k}"]]  # noqa: E731
    vadr = lambda j, k: legs.jnt_dofadr[joint[f"{j}_{k}"]]  # noqa: E731
    legs.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # f = M qacc + bias, loops apart
    data = mujoco.MjData(legs)
    B = np.zeros((legs.nv, 6))
    for k in (1, 2, 3):
        B[vadr("crank", k), k - 1] = 1.0
        B[vadr("slider", k), k + 2] = 1.0
    ref = params.layout
    for i in range(len(alpha)):
        for k in (1, 2, 3):
            a, r, c = alpha[i, k - 1], rate[i, k - 1], accel[i, k - 1]
            coupler = ref.coupler_ref[k - 1] - (a - ref.crank_ref[k - 1])
            for j, (q, v, acc) in {
                "crank": (a, r, c),
                "follower": (a, r, c),
                "coupler": (coupler, -r, -c),
                "slider": (m.slider[i, k - 1], m.slider_velocity[i, k - 1], m.slider_acceleration[i, k - 1]),
            }.items():
                data.qpos[qadr(j, k)], data.qvel[vadr(j, k)], data.qacc[vadr(j, k)] = q, v, acc
        mujoco.mj_inverse(legs, data)
        _, jac = loop_constraints(legs, data)
        _, singular, vt = np.linalg.svd(jac)
        null = vt[np.sum(singular > 1e-9 * singular[0]) :].T
        assert null.shape[1] == 6  # three cranks and three slides
        tau_legs, slide_force = np.split(np.linalg.solve(null.T @ B, null.T @ data.qfrc_inverse), 2)
        np.testing.assert_allclose(dyn.tau_legs[i], tau_legs, rtol=0, atol=1e-12, err_msg=name)
        # the slide force MuJoCo needs is what the platform pushes the slider with: -f_x
        f_x = np.einsum("ki,ki->k", dyn.leg_forces[i], params.radial)
        np.testing.assert_allclose(-f_x, slide_force, rtol=0, atol=1e-12, err_msg=name)
