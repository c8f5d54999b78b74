"""MuJoCo replays of short trajectories: inverse and forward, against the analytic torques."""

import copy
import json
import re
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.dynamics import rnea
from capaman_sim.errors import CapamanError, TrajectoryError
from capaman_sim.evaluation import check_trajectory
from capaman_sim.kinematics import platform_motion
from capaman_sim.model import DEFAULT_MODEL_PATH
from capaman_sim.simulation.assembly import loop_violation, mjcf_acceleration, mjcf_state
from capaman_sim.simulation.dynamic import SimulationDiverged, dynamic_replay, servo_model
from capaman_sim.simulation.plan import plan_simulation
from capaman_sim.simulation.replay import replay_trajectory
from capaman_sim.simulation.servo import start_jump, start_window, timestep_limit
from capaman_sim.simulation.settings import DEFAULT_GAINS, ReplaySettings, ServoGains
from capaman_sim.trajectory import CubicBSplineTrajectory, rest_to_rest_points
from cli_run import one_line_error
from validate.metrics import rms
from validate.presentation import METRIC_LABELS, failed_metrics
from validate.report import run_validation
from validate.verdict import TOLERANCES, check_outlasts_window, summarise


@pytest.fixture(scope="module")
def comparison(model, params, cases):
    # case 1 at its own T0 = 0.3 s: 601 steps at 0.5 ms per run, about half a second in all
    return replay_trajectory(model, params, cases[0].initial_trajectory())


@pytest.fixture(scope="module")
def summary(comparison):
    return summarise(comparison)


def test_inverse_replay_agrees_to_round_off(summary):
    # same physics, independent code paths: MuJoCo's M qacc + bias, split by the loop Jacobian
    assert summary.metrics["inverse_max_rel"] <= TOLERANCES["inverse_max_rel"]
    assert summary.metrics["inverse_loop_violation"] < 1e-12


@pytest.mark.parametrize("figure", sorted(TOLERANCES))
def test_replay_figures_within_tolerance(summary, figure):
    assert summary.metrics[figure] <= TOLERANCES[figure], summary.metrics[figure]


@pytest.mark.parametrize("figure", ["inverse_max_rel", "feedforward_rms_rel", "feedforward_energy_rel"])
def test_round_off_and_integration_error_are_held_at_about_a_hundred_times_what_they_measure(summary, figure):
    # case 1 measures 8.5e-16, 2.3e-5 and 3.1e-5 (118, 43 and 32 times within the tolerances);
    # a tolerance loosened beyond 300 times would hold nothing these figures could show
    assert 10 <= TOLERANCES[figure] / summary.metrics[figure] <= 300, summary.metrics[figure]


def test_each_figure_says_something_no_other_says(summary):
    # a figure equal to another by construction (the feed-forward "correction", ff.tau minus the
    # plan's torque fed forward, was feedforward_rms_rel again, to the bit) adds a row, not a fact
    shown = {key: summary.metrics[key] for key, _, _ in METRIC_LABELS if key in summary.metrics}
    assert len(set(shown.values())) == len(shown), shown


def test_feedback_alone_uses_no_analytic_input(model, params, comparison):
    # the analytic torques in the plan replaced by zeros: the feedback-alone run must not change
    # by a bit (it follows the planned angles and rates only), the feed-forward run must
    plan = comparison.plan
    blind = replace(plan, tau=np.zeros_like(plan.tau), stage_tau=np.zeros_like(plan.stage_tau))
    trajectory = plan.trajectory
    feedback = dynamic_replay(model, params, trajectory, "feedback", plan=blind)
    np.testing.assert_array_equal(feedback.tau, comparison.feedback.tau)
    feedforward = dynamic_replay(model, params, trajectory, "feedforward", plan=blind)
    assert np.max(np.abs(feedforward.tau - comparison.feedforward.tau)) > 0.1


def test_feedback_torques_are_the_machines_own_not_zero(comparison, summary):
    # what the servo applies is the torque the motion needs: its RMS is the analytic RMS (to the
    # 1 % of the feedback figure) and far from zero, and the mean power it delivers is the plan's
    fb, plan = comparison.feedback, comparison.plan
    assert summary.metrics["rms_tau_analytic"] > 0.1
    assert rms(fb.tau) == pytest.approx(rms(plan.tau), rel=1e-2)
    np.testing.assert_allclose(
        np.mean(fb.tau * fb.alpha_dot, axis=0),
        np.mean(plan.tau * plan.alpha_dot, axis=0),
        rtol=0,
        atol=1e-2 * np.max(np.abs(plan.tau * plan.alpha_dot)),
    )


def test_open_loop_holds_the_plan_with_the_right_torques_and_loses_it_with_wrong_ones(model, params, comparison):
    # open loop, the analytic torques alone: over this 0.3 s motion the drift stays at the
    # integrator's level (measured 2.3e-7 rad); torques 1 % off drift by 0.1 rad
    plan, trajectory = comparison.plan, comparison.plan.trajectory
    assert np.max(np.abs(comparison.open_loop.alpha - plan.alpha)) < 1e-5
    for scale in (1.01, 0.99):
        wrong = replace(plan, stage_tau=scale * plan.stage_tau)
        drift = np.max(np.abs(dynamic_replay(model, params, trajectory, "open_loop", plan=wrong).alpha - plan.alpha))
        assert drift > 1e-2, (scale, drift)


def test_what_is_recorded_at_a_step_belongs_to_the_state_at_its_start(model, params, comparison):
    # MuJoCo's own forward pass at the recorded qpos, qvel and control gives the recorded torque
    # (qfrc_actuator), energy and loop violation: under RK4 the fields left after mj_step hold
    # stage-4 values, so anything read there would differ
    for mode in ("feedback", "feedforward"):
        run = getattr(comparison, mode)
        sim = servo_model(model, params, mode, run.gains, run.timestep, None)
        rows = comparison.plan.stage_controls(mode, run.gains)
        data = mujoco.MjData(sim)
        for n in (0, 1, 7, 300, len(run.t) - 1):
            data.qpos[:], data.qvel[:], data.ctrl[:] = run.qpos[n], run.qvel[n], rows[2 * n]
            mujoco.mj_forward(sim, data)
            np.testing.assert_allclose(run.tau[n], data.qfrc_actuator[params.layout.crank_dof], rtol=0, atol=1e-11)
            assert run.energy[n] == pytest.approx(data.energy.sum(), abs=1e-12)
        np.testing.assert_allclose(
            run.loop_violation[::50], loop_violation(model, run.qpos[::50]), rtol=1e-9, atol=1e-15
        )


def test_the_stage_table_is_the_plan_at_every_half_step(comparison):
    # rows 2n, 2n + 1, 2n + 2 serve the stages of step n at t_n, t_n + h/2, t_n + h
    plan = comparison.plan
    h = plan.timestep
    t = np.arange(2 * len(plan.t) + 1) * (h / 2)
    trajectory = plan.trajectory
    np.testing.assert_array_equal(plan.stage_alpha[0:-1:2], plan.alpha)
    np.testing.assert_allclose(plan.stage_alpha, trajectory(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(plan.stage_alpha_dot, trajectory(t, 1), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(plan.stage_tau[0:-1:2], plan.tau)
    between = t[1::2].tolist() + [t[-1]]  # the half steps and the last step's end (knots: round-off 3e-13 N m)
    np.testing.assert_allclose(
        np.concatenate([plan.stage_tau[1::2], plan.stage_tau[-1:]]),
        rnea(comparison.params, *(trajectory(between, d) for d in range(3))).tau,
        rtol=0,
        atol=1e-10,
    )


def test_the_stage_control_callback_is_per_data_chained_and_always_removed(model):
    # one process-wide mjcb_control: two models stepped in turn each see only their own handler,
    # data without a handler keeps its control, a user's own callback is chained for other data
    # and restored afterwards, and an exception raised by a handler inside mj_step removes it
    from capaman_sim.simulation import control

    rk4, euler = copy.deepcopy(model), copy.deepcopy(model)
    euler.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    a, b, c = mujoco.MjData(rk4), mujoco.MjData(euler), mujoco.MjData(euler)
    seen_a, seen_b, user_calls = [], [], []
    mujoco.set_mjcb_control(lambda m, d: user_calls.append(d.time))
    try:
        with control.stage_control(a, lambda d: seen_a.append(d.time)):
            with control.stage_control(b, lambda d: seen_b.append(d.time)):
                for _ in range(3):
                    mujoco.mj_step(rk4, a)
                    mujoco.mj_step(euler, b)
                    c.ctrl[:] = 7.0
                    mujoco.mj_step(euler, c)
                    assert np.all(c.ctrl == 7.0)
        h = model.opt.timestep
        np.testing.assert_allclose(seen_a, [n * h + s * h for n in range(3) for s in (0, 0.5, 0.5, 1)], atol=1e-15)
        np.testing.assert_allclose(seen_b, [0, h, 2 * h], atol=1e-15)
        assert len(user_calls) == 3  # c's three forward passes, nobody else's
        with pytest.raises(ZeroDivisionError):
            with control.stage_control(a, lambda d: 1 / 0):
                mujoco.mj_step(rk4, a)
        assert not control._HANDLERS
        assert mujoco.get_mjcb_control() is not None and mujoco.get_mjcb_control() is not control._dispatch
    finally:
        mujoco.set_mjcb_control(None)
    assert mujoco.get_mjcb_control() is None


def test_a_timestep_too_large_for_the_servo_is_refused_naming_the_range(model, params, cases):
    # the feedback servo's fastest pole, 1548 1/s on this machine, allows h <= 1/1548 s
    trajectory = cases[0].initial_trajectory()
    with pytest.raises(CapamanError) as info:
        dynamic_replay(model, params, trajectory, settings=ReplaySettings(timestep=0.0007))
    text = str(info.value)
    assert "\n" not in text and "|lambda| h = 1.08 > 1" in text and "at most 0.646 ms" in text, text
    assert dynamic_replay(model, params, trajectory, settings=ReplaySettings(timestep=0.00064)).complete
    assert timestep_limit(params, trajectory, DEFAULT_GAINS["feedback"]) == pytest.approx(1 / 1547.9, rel=1e-4)


def test_a_dynamic_replay_runs_with_the_gains_and_loops_of_its_settings(model, params, comparison):
    # a softer feedback servo (kp 8000, kv 8), then also loops twice as soft: each run uses and
    # records its settings; the softer servo's torques differ from the default servo's, the
    # softer loops open further (measured 3.9 times: 8.4e-8 against 2.2e-8 m; the other modes' gains
    # are not read)
    gains = {"feedback": ServoGains(8000.0, 8.0)}
    trajectory = comparison.plan.trajectory
    softer = dynamic_replay(model, params, trajectory, "feedback", ReplaySettings(gains=gains))
    assert softer.gains == gains["feedback"] and (softer.settings["kp"], softer.settings["kv"]) == (8000.0, 8.0)
    assert np.max(np.abs(softer.tau - comparison.feedback.tau)) > 1e-4
    loose = dynamic_replay(model, params, trajectory, "feedback", ReplaySettings(gains=gains, loop_timeconst=0.004))
    assert softer.settings["loop_solref"][0] == model.eq_solref[0, 0] != 0.004 == loose.settings["loop_solref"][0]
    assert np.max(loose.loop_violation) > 1.5 * np.max(softer.loop_violation)


def test_the_start_window_is_where_the_servos_answer_to_the_start_has_decayed(model, params):
    # a plan that starts with a step in acceleration and keeps it (alpha0 + a t^2 / 2): the
    # feedback-alone torque error starts at the jump and must fall below eps times it no later
    # than ln(1/eps) / sigma_min (measured 4.0 and 7.5 ms against 4.2 and 8.4 ms predicted)
    a0, accel, T = np.radians([80.0, 80, 80]), np.array([-300.0, 300, 0]), 0.06
    knots = np.linspace(0, T, 40)
    trajectory = CubicBSplineTrajectory.from_points(
        a0[:, None] + 0.5 * accel[:, None] * knots**2, T, start_rate=0.0, end_rate=accel * T
    )
    gains = DEFAULT_GAINS["feedback"]
    run = dynamic_replay(model, params, trajectory, "feedback")
    plan = plan_simulation(params, trajectory, run.timestep)
    error = np.max(np.abs(run.tau - plan.tau), axis=1)
    assert error[0] == pytest.approx(start_jump(params, trajectory), rel=1e-5)  # the servo held the start pose
    from_then_on = np.maximum.accumulate(error[::-1])[::-1]  # the largest error from t on
    for eps in (1e-1, 1e-2):
        predicted = start_window(params, trajectory, gains, eps * error[0])
        measured = run.t[np.argmax(from_then_on < eps * error[0])]
        assert 0.5 * predicted <= measured <= predicted, (eps, measured, predicted)


def test_a_trajectory_that_holds_still_passes_on_absolute_floors(model, params):
    # |tau| ~ 1e-17 N m: without the floors a relative figure divides round-off by round-off
    hold = CubicBSplineTrajectory.from_points(np.full((3, 8), np.radians(90.0)), 0.05)
    verdict = summarise(replay_trajectory(model, params, hold))
    assert verdict.metrics["rms_tau_analytic"] < 1e-12 and verdict.all_passed, failed_metrics(verdict)
    assert verdict.metrics["start_window"] == 0.0


def test_mjcf_acceleration_is_the_derivative_of_the_mjcf_velocity(params, cases):
    # the free joint's angular qacc is d/dt (R^T w): checked against differences of qvel
    trajectory = cases[2].initial_trajectory()
    t, h = np.linspace(0.02, 0.28, 27), 1e-5

    def qvel(times):
        a, r, acc = (trajectory(times, d) for d in range(3))
        return mjcf_state(params, a, r, platform_motion(params, a, r, acc))[1]

    a, r, acc = (trajectory(t, d) for d in range(3))
    qacc = mjcf_acceleration(params, a, acc, platform_motion(params, a, r, acc))
    np.testing.assert_allclose(qacc, (qvel(t + h) - qvel(t - h)) / (2 * h), atol=1e-5 * np.abs(qacc).max())


def test_a_diverging_simulation_stops_and_keeps_its_record(model, params, cases):
    # a divergence bound below the loop error of the fastest part of the motion (2.2e-8 m): the
    # run must stop at the first step beyond it and keep everything recorded before
    with pytest.raises(SimulationDiverged, match=r"diverged at step \d+ \(t = 0\.\d+ s\): a loop opened") as info:
        dynamic_replay(model, params, cases[0].initial_trajectory(), settings=ReplaySettings(divergence=1.5e-8))
    partial = info.value.replay
    assert not partial.complete and 0 < len(partial.t) < 601
    assert np.all(partial.loop_violation <= 1.5e-8)
    assert np.all(np.isfinite(partial.tau)) and np.all(np.isfinite(partial.alpha))


def test_a_trajectory_outside_the_joint_ranges_is_refused_before_simulation(params):
    points = rest_to_rest_points(np.radians([50.0] * 3), np.radians([130.0, 170.0, 130.0]), 12)
    trajectory = CubicBSplineTrajectory.from_points(points, 0.5)
    with pytest.raises(TrajectoryError, match=r"alpha_2 = 16\d\.\d{3} deg at t = 0\.\d{4} s leaves the crank range"):
        check_trajectory(params, trajectory)


def test_replay_command_json_and_errors(capsys, tmp_path):
    path = tmp_path / "replay.json"
    assert main(["replay", "3", "--T", "0.25", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "all figures within tolerance" in out
    document = json.loads(path.read_text())
    assert document["summary"]["all_passed"] and document["case"] == 3
    keys = {"t", "tau_analytic", "tau_inverse", "tau_sim", "tau_sim_ff", "alpha_plan", "alpha_sim", "loop_violation"}
    assert keys <= set(document["samples"][0]) and len(document["samples"]) == 501

    # loops far too stiff for the timestep (solref as stiffness 1e9, damping 1): they blow up
    stiff = tmp_path / "stiff.xml"
    stiff.write_text(DEFAULT_MODEL_PATH.read_text().replace('<equality solref="0.002 1"', '<equality solref="-1e9 -1"'))
    partial = tmp_path / "partial.json"
    assert main(["--model", str(stiff), "replay", "1", "--json", str(partial)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("capaman: error: simulation diverged") and err.count("\n") == 1
    assert "error" in json.loads(partial.read_text())

    assert main(["replay", "1", "--dt", "0.0012"]) == 2
    err = capsys.readouterr().err
    assert "too large for the feedback servo" in err and "at most 0.646 ms" in err and err.count("\n") == 1

    assert main(["replay", "1", "--dt", "0"]) == 2
    assert "--dt: 0 is outside the limit 1e-05..0.002 s" in capsys.readouterr().err
    assert main(["replay", "nonsense.toml"]) == 2
    assert "unknown case" in capsys.readouterr().err


def test_a_motion_shorter_than_the_start_window_is_refused_in_one_line(model, params, cases, capsys, tmp_path):
    # case 1 in 10 ms starts with a step of the planned torque that the feedback servo needs
    # 13.7 ms to answer: no sample lies after the window, so the figures after it are undefined
    short = cases[0].initial_trajectory().with_duration(0.01)
    replays = replay_trajectory(model, params, short)
    with pytest.raises(
        CapamanError,
        match=r"the motion \(T = 10 ms\) ends before the feedback servo's start window "
        r"of 13\.7 ms .*--rest accel",
    ) as refused:
        summarise(replays)
    with pytest.raises(CapamanError) as before:  # the same refusal before anything is simulated
        check_outlasts_window(model, params, short)
    assert str(before.value) == str(refused.value)
    check_outlasts_window(model, params, cases[0].initial_trajectory().with_duration(0.02))
    with pytest.raises(CapamanError, match=r"the motion \(T = 10 ms\) ends before"):
        run_validation(model, params, [cases[0], ("short", "10 ms", short)], tmp_path, convergence=False)
    assert list(tmp_path.iterdir()) == []
    imposed = replace(replays, settings=replace(replays.settings, transient=0.0101))
    with pytest.raises(CapamanError, match=r"ends before the start window of 10\.1 ms the replay settings impose"):
        summarise(imposed)
    assert (
        summarise(replace(replays, settings=replace(replays.settings, transient=0.01))).metrics["start_window"] == 0.01
    )
    assert main(["replay", "1", "--T", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("capaman: error: the motion (T = 10 ms) ends before") and err.count("\n") == 1


def test_the_dynamic_replay_docstring_states_the_servos_as_they_are(params, cases):
    # gains, stiffness ratio and damping ratios of both servos over the reduced crank inertia
    # along the cases, as capaman_sim.simulation.dynamic says them
    from capaman_sim.simulation import dynamic
    from capaman_sim.simulation.servo import reduced_inertia, trajectory_poses

    text = " ".join(dynamic.__doc__.split())
    mu = np.concatenate(
        [np.linalg.eigvalsh(reduced_inertia(params, trajectory_poses(c.initial_trajectory()))).ravel() for c in cases]
    )
    fb, ff = DEFAULT_GAINS["feedback"], DEFAULT_GAINS["feedforward"]
    zeta = {mode: g.kv / (2 * np.sqrt(g.kp * mu)) for mode, g in (("feedback", fb), ("feedforward", ff))}
    assert (
        f"kp = {ff.kp:g} N m/rad ({fb.kp / ff.kp:g} times softer than the feedback servo's) and kv = {ff.kv:g}" in text
    )
    assert f"kp = {fb.kp:g} N m/rad and kv = {fb.kv:g} N m s/rad" in text
    for mode, z in zeta.items():
        assert f"damping ratios {z.min():.2f}-{z.max():.2f}" in text, mode
    assert f"between {mu.min():.4f} and {mu.max():.4f} kg m^2" in text


def _variant_file(tmp_path, name, *replacements):
    """models/capaman.xml with text ``replacements`` (old, new), written to ``tmp_path/name``."""
    text = DEFAULT_MODEL_PATH.read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


HALF_NEWTON_METRE = [
    (
        f'<motor name="motor_{k}" joint="crank_{k}" forcerange="-4 4"/>',
        f'<motor name="motor_{k}" joint="crank_{k}" forcerange="-0.5 0.5"/>',
    )
    for k in (1, 2, 3)
]
COUPLER_RANGE = [
    (
        '<joint name="coupler_1" class="coupler" ref="-1.5707963267948966"/>',
        '<joint name="coupler_1" class="coupler" ref="-1.5707963267948966" '
        'range="-2.0943951023931953 -1.0471975511965976"/>',
    )
]  # -120..-60 deg: alpha_1 60..120


def test_evaluate_judges_a_trajectory_against_every_motor_and_joint_limit(capsys, tmp_path):
    from cli_run import run

    code, out, err = run(capsys, "evaluate", "--case", "1", "--json", tmp_path / "ok.json")
    assert (
        code == 0
        and err == ""
        and re.search(r"motor_1 torque \(N m\) +-0\.8705 +0\.8705 +\[-4\.0000, 4\.0000\] +yes", out)
    )
    document = json.loads((tmp_path / "ok.json").read_text())
    assert document["within_limits"] and {f["name"] for f in document["limits"]} >= {"motor_3", "crank_2", "slider_1"}
    # each crank motor limited to 0.5 N m: case 1's initial trajectory needs 0.87 N m
    half = _variant_file(tmp_path, "half.xml", *HALF_NEWTON_METRE)
    code, out, err = run(capsys, "evaluate", "--case", "1", "--model", half, "--json", tmp_path / "half.json")
    assert code == 1 and err.count("\n") == 3, err
    assert (
        "capaman: case 1: motor 'motor_1' torque reaches [-0.8705 N m, 0.8705 N m], limit [-0.5 N m, 0.5 N m]: "
        "0.8705 N m at t = 0.0000 s is beyond it"
    ) in err
    document = json.loads((tmp_path / "half.json").read_text())
    motor = next(f for f in document["limits"] if f["name"] == "motor_2")
    assert not document["within_limits"] and not motor["passed"] and motor["limit"] == [-0.5, 0.5]
    assert motor["value"] == pytest.approx(0.87052, abs=1e-5) and motor["t"] == 0.0
    # a passive joint range that case 1 crosses: judged, not refused (and not the unlimited robot's verdict)
    coupler = _variant_file(tmp_path, "coupler.xml", *COUPLER_RANGE)
    code, out, err = run(capsys, "evaluate", "--case", "1", "--model", coupler)
    assert (
        code == 1
        and err.count("\n") == 1
        and "joint 'coupler_1' (coupler) reaches [-130.00 deg, -50.00 deg], "
        "limit [-120.00 deg, -60.00 deg]: -50.00 deg at t = 0.0000 s is beyond it"
        in err
    ), err
    # a replay refuses it before simulating, naming the joint that sets the crank range
    one_line_error(
        capsys,
        "replay",
        "1",
        "--model",
        coupler,
        match="alpha_1 = 50.000 deg at t = 0.0000 s leaves the crank range [60.0, 120.0] deg (set by joint coupler_1)",
    )


def test_the_replay_keeps_the_motors_torque_limit_and_names_it_when_it_acts(capsys, tmp_path):
    from capaman_sim.model import RobotParameters, load_model

    half = _variant_file(tmp_path, "half.xml", *HALF_NEWTON_METRE)
    model = load_model(half)
    params = RobotParameters.from_model(model)
    sim = servo_model(model, params, "feedback", DEFAULT_GAINS["feedback"], 5e-4, None)
    np.testing.assert_array_equal(sim.actuator_forcerange[params.layout.actuators], [[-0.5, 0.5]] * 3)
    assert np.all(sim.actuator_forcelimited[params.layout.actuators])
    from cli_run import run

    code, out, err = run(capsys, "replay", "1", "--model", half)
    assert code == 1 and "SOME FIGURES EXCEED" in out
    lines = [line for line in err.splitlines() if line.startswith("capaman: ")]  # not the progress lines
    assert len(lines) == 6 and all(
        "a limit of the model acted in the" in line
        and "motor_1, motor_2, motor_3 saturated at the torque limit [-0.5, 0.5] N m" in line
        for line in lines
    ), err
    assert not any("smoother" in line or "--dt" in line for line in lines)  # not the servo or timestep hints


def test_the_replays_recorded_torque_is_the_saturated_one(params, cases, tmp_path):
    from capaman_sim.model import RobotParameters, load_model

    model = load_model(_variant_file(tmp_path, "half.xml", *HALF_NEWTON_METRE))
    limited = RobotParameters.from_model(model)
    run = dynamic_replay(model, limited, cases[0].initial_trajectory().with_duration(0.05), "feedforward")
    assert np.max(np.abs(run.tau)) == pytest.approx(0.5, abs=1e-12) and np.any(run.saturated)
    assert "saturated at the torque limit [-0.5, 0.5] N m (first at t = 0.0000 s" in run.limits_acted(limited)


@pytest.mark.parametrize("integrator", ["implicit", "implicitfast"])
def test_integrators_the_replay_is_not_defined_for_are_refused_before_simulating(capsys, tmp_path, integrator):
    path = _variant_file(tmp_path, "implicit.xml", ('integrator="RK4"', f'integrator="{integrator}"'))
    one_line_error(
        capsys,
        "replay",
        "1",
        "--model",
        path,
        match=f'the model\'s integrator="{integrator}" cannot replay this closed chain',
    )


def test_a_motion_far_shorter_than_the_start_window_is_refused_before_simulating(capsys, monkeypatch):
    # 1 ms: without motor limits the simulation opened a loop at step 2; the start-window refusal comes first
    import capaman_sim.simulation.replay as replay_module

    def simulated(*args, **kwargs):
        raise AssertionError("simulated before the refusal")

    monkeypatch.setattr(replay_module, "replay_trajectory", simulated)
    one_line_error(
        capsys,
        "replay",
        "1",
        "--T",
        "0.001",
        match="the motion (T = 1 ms) ends before the feedback servo's start window",
    )


def test_a_motors_ctrlrange_limits_the_servo_as_its_torque_limit_not_its_position_reference(tmp_path):
    # ctrl of a gain-1 motor is its torque: the ctrlrange is a torque limit, folded into the servo's
    # forcerange; kept as a ctrlrange it clamped the servo's position reference (the open loop drifted 2 rad)
    from capaman_sim.model import RobotParameters, load_model

    path = _variant_file(
        tmp_path,
        "ctrl.xml",
        (
            '<motor name="motor_2" joint="crank_2" forcerange="-4 4"/>',
            '<motor name="motor_2" joint="crank_2" ctrlrange="-3 2"/>',
        ),
    )
    model = load_model(path)
    params = RobotParameters.from_model(model)
    np.testing.assert_array_equal(params.torque_limit[1], [-3, 2])
    for mode in ("feedback", "open_loop"):
        sim = servo_model(model, params, mode, DEFAULT_GAINS[mode], 5e-4, None)
        actuator = params.layout.actuators[1]
        assert not sim.actuator_ctrllimited[actuator] and sim.actuator_forcelimited[actuator]
        np.testing.assert_array_equal(sim.actuator_forcerange[actuator], [-3, 2])


def test_batched_loop_jacobians_are_mujocos_own(model, params, cases):
    # the inverse replay assembles the loop Jacobians over all samples at once from what
    # mj_inverse leaves (cdof, subtree_com, site_xpos); mj_jacSite per state is the reference
    from capaman_sim.simulation.assembly import connect_sites, loop_constraints
    from capaman_sim.simulation.inverse import LoopChains, loop_jacobians

    trajectory = cases[2].initial_trajectory()
    plan = plan_simulation(params, trajectory, 0.01)
    data = mujoco.MjData(model)
    cdof, com, sites, reference = [], [], [], []
    for q in plan.qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        cdof.append(data.cdof.copy()), com.append(data.subtree_com.copy()), sites.append(data.site_xpos.copy())
        reference.append(loop_constraints(model, data)[1])
    batched = loop_jacobians(LoopChains.of(model, connect_sites(model)), np.array(cdof), np.array(com), np.array(sites))
    assert np.max(np.abs(np.moveaxis(batched, -1, 0) - np.array(reference))) < 1e-15
