"""Trajectory optimisation: the problem, the optimisers, fronts and sweeps (GAOT's operators: test_gaot.py)."""

import json

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.errors import CapamanError
from capaman_sim.trajectory import CubicBSplineTrajectory, check_bounds
from optimize.methods import (
    Tracker,
    finite_difference_gradient,
    run_cmaes,
    run_ga,
    run_method,
    run_slsqp,
    run_timescale,
)
from optimize.pareto import epsilon_constraint, hypervolume
from optimize.problem import TrajectoryProblem, check_weights


@pytest.fixture(scope="module")
def problem(params, cases):
    return TrajectoryProblem(params, cases[1], n_points=8)  # case 2: legs 1 and 3 equal


def test_genes_fix_start_end_and_rest_and_keep_equal_legs_equal(problem, rng):
    x = problem.xl + rng.random((20, problem.n_var)) * (problem.xu - problem.xl)
    trajectory = problem.decode(x)
    T = trajectory.duration
    case = problem.case
    np.testing.assert_allclose(trajectory(np.zeros((20, 1)))[:, 0], np.broadcast_to(case.start, (20, 3)), atol=1e-13)
    np.testing.assert_allclose(trajectory(T[:, None])[:, 0], np.broadcast_to(case.end, (20, 3)), atol=1e-13)
    np.testing.assert_allclose(trajectory(np.zeros((20, 1)), 1), 0, atol=1e-12)
    np.testing.assert_allclose(trajectory(T[:, None], 1), 0, atol=1e-12)
    np.testing.assert_array_equal(trajectory.control_points[:, 0], trajectory.control_points[:, 2])
    np.testing.assert_allclose(problem.encode(trajectory), x, atol=1e-15)
    assert problem.n_var == 2 * 6 + 1


def mujoco_absolute_work(model, params, trajectory, samples):
    """Absolute work (J) of a trajectory with the torques MuJoCo's inverse dynamics give on a
    grid of ``samples`` points (trapezoidal rule): an energy that owes nothing to the Newton-Euler
    code nor to the energy module."""
    from capaman_sim.simulation.inverse import inverse_replay
    from capaman_sim.simulation.plan import plan_motion

    t = np.linspace(0.0, float(trajectory.duration), samples)
    tau = inverse_replay(model, params, plan_motion(params, trajectory, t)).tau
    power = np.abs(tau * trajectory(t, 1)).sum(axis=1)
    return float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))


def test_rest_accel_genes_fix_end_angles_rates_and_accelerations(params, cases, rng):
    # case 2 with zero end accelerations: three pinned control points at each end, six free ones
    # per independent leg at N_p 10, legs 1 and 3 equal; any genes give such a trajectory
    problem = TrajectoryProblem(params, cases[1], n_points=10, rest="accel")
    assert problem.n_var == 2 * 6 + 1
    x = problem.xl + rng.random((20, problem.n_var)) * (problem.xu - problem.xl)
    trajectory = problem.decode(x)
    T = trajectory.duration[:, None]
    for when, angle in ((np.zeros((20, 1)), problem.case.start), (T, problem.case.end)):
        np.testing.assert_allclose(trajectory(when)[:, 0], np.broadcast_to(angle, (20, 3)), rtol=0, atol=1e-13)
        for derivative in (1, 2):
            np.testing.assert_allclose(trajectory(when, derivative), 0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(trajectory.control_points[:, 0], trajectory.control_points[:, 2])
    np.testing.assert_allclose(problem.encode(trajectory), x, atol=1e-15)
    # its initial genes are the case's rest-accel trajectory, scored against the paper's E0 and T0
    initial = problem.decode(problem.initial_x())
    np.testing.assert_array_equal(
        initial.control_points, cases[1].initial_trajectory(n_points=10, rest="accel").control_points
    )
    assert problem.E0 == TrajectoryProblem(params, cases[1], n_points=10).E0
    # the closest N_p = 80 rest-accel spline on the grid reproduces a rest-accel optimum
    full = TrajectoryProblem(params, cases[1], rest="accel")
    closest = full.decode(full.closest_x(initial))
    grid = np.linspace(0.0, cases[1].T0, 201)
    assert np.max(np.abs(closest(grid) - initial(grid))) < 1e-6
    with pytest.raises(CapamanError, match="N_p must be at least 5 interpolation points with --rest accel"):
        TrajectoryProblem(params, cases[1], n_points=4, rest="accel")


def test_optimize_rest_accel_command_records_the_condition(capsys, tmp_path):
    assert (
        main(
            [
                "optimize",
                "--case",
                "1",
                "--method",
                "cmaes",
                "--budget",
                "400",
                "--rest",
                "accel",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    document = json.loads((tmp_path / "case1_cmaes_restaccel_budget400_seed0.json").read_text())
    assert document["rest"] == "accel" and document["settings"]["rest"] == "accel" and document["n_points"] == 10
    trajectory = CubicBSplineTrajectory.from_dict(document)
    np.testing.assert_allclose(trajectory(np.array([0.0, document["T"]]), 2), 0, rtol=0, atol=1e-9)
    assert document["extra"]["recovered_n_points_80"]["objective"] == pytest.approx(document["objective"], rel=1e-3)
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "case1_cmaes_restaccel_budget400_seed0.json"), "--rest", "accel"]) == 2
    assert "is a trajectory file" in capsys.readouterr().err


def test_e0_is_the_absolute_work_of_the_initial_trajectory_on_the_problems_grid(model, params, problem):
    # E0 against the absolute work of MuJoCo's torques on the problem's own 201-sample grid, N_p 80
    # (a grid of 401 samples differs by 5e-5, the positive work by 40 %),
    # and the reduced parameterisation reproduces the initial cubic exactly, so it scores f = 1
    case = problem.case
    assert problem.E0 == pytest.approx(mujoco_absolute_work(model, params, case.initial_trajectory(), 201), rel=1e-11)
    assert problem.T0 == case.T0
    scores = problem.evaluate(problem.initial_x())
    assert scores.objective[0] == pytest.approx(1.0, abs=1e-12) and scores.violation[0] <= 1e-12
    twice = problem.evaluate(problem.initial_x(2 * case.T0))
    k1, k2 = case.weights
    slower = mujoco_absolute_work(model, params, case.initial_trajectory(duration=2 * case.T0), 201)
    assert twice.objective[0] == pytest.approx(k1 * slower / problem.E0 + 2 * k2, rel=1e-11)


def test_bound_violation_is_measured_on_the_grid(problem):
    x = problem.initial_x()
    x[3] = problem.case.upper[0] + 0.3  # a control point beyond alpha_1^u
    violation = problem.bound_violation(x)[0]
    with pytest.raises(Exception, match="leaves its range"):
        check_bounds(problem.decode(x), problem.case.lower, problem.case.upper, problem.samples)
    assert violation > 0.05 and np.isinf(problem.evaluate(x).objective[0])


@pytest.mark.parametrize(
    "weights,message", [((-0.1, 1.0), "non-negative"), ((0, 0), "not both zero"), (("a", 1), "two numbers")]
)
def test_bad_weights(weights, message):
    with pytest.raises(CapamanError, match=message):
        check_weights(weights)


def test_ga_is_reproducible_and_records_its_operators(params, cases):
    # GAOT's operators, schedule and elitism are tested in tests/test_gaot.py; here the method
    first = run_ga(params, cases[0], budget=2000, seed=7, seeding="initial")
    again = run_ga(params, cases[0], budget=2000, seed=7, seeding="initial")
    assert first.objective == again.objective
    np.testing.assert_array_equal(first.control_points, again.control_points)
    # elitist: never worse than its start on the grid it searches (on the check grid it may be, by
    # the quadrature error it drifted into)
    assert first.search["objective"] <= 1.0 and first.settings["budget"] == 2000 == 200 * first.settings["generations"]
    assert first.settings["seeding"] == "initial" and first.extra["generations_run"] == 9  # maxGenTerm: gen 1 ... 9
    operators = first.extra["operators"]
    assert operators["multiNonUnifMutation"]["applied"] == 6 * 9 and operators["nonUnifMutation"]["applied"] == 4 * 9
    # GAOT's evaluations: the initial 200 and every new child; the package makes those a later
    # operator did not overwrite before anything read them
    new = sum(entry["changed_individuals"] for entry in operators.values())
    assert first.extra["gaot_evaluations"] == 200 + new >= first.evaluations > 200
    # the paper's problem starts as GAOT does; under the servo bound a uniform draw holds no motion
    # the servo follows, and the default puts the initial trajectory in the first population
    uniform = run_ga(params, cases[0], budget=400, seed=7, limits={"mode": "none"})
    assert uniform.settings["seeding"] == "uniform" and uniform.search["objective"] > 1.5  # no initial trajectory
    assert run_ga(params, cases[0], budget=400, seed=7).settings["seeding"] == "initial"
    with pytest.raises(CapamanError, match="not feasible"):
        run_ga(params, cases[0], budget=400, seed=7, seeding="uniform")
    with pytest.raises(CapamanError, match="seeding"):
        run_ga(params, cases[0], budget=400, seeding="best")


def test_gradient_agrees_with_a_fourth_order_difference(params, cases):
    # the batch central difference (step 1e-6) against a 4th-order difference (step 1e-4) on a
    # smooth measure: both approximate the same derivative to ~1e-6 relative
    problem = TrajectoryProblem(params, cases[2], n_points=8, measure="copper")
    tracker = Tracker(problem, 10**6, "test")
    x = problem.initial_x(0.5)
    _, grad = finite_difference_gradient(tracker.penalised_f, x)
    h = 1e-4
    n = len(x)
    f = lambda y: tracker.penalised_f(y)  # noqa: E731
    ref = (
        -f(x + 2 * h * np.eye(n)) + 8 * f(x + h * np.eye(n)) - 8 * f(x - h * np.eye(n)) + f(x - 2 * h * np.eye(n))
    ) / (12 * h)
    np.testing.assert_allclose(grad, ref, rtol=1e-5, atol=1e-7 * np.abs(ref).max())


def test_better_optimisers_beat_the_ga_and_the_time_scaling_baseline(params, cases):
    case = cases[0]
    ga = run_ga(params, case, budget=4000, seed=0)
    scaling = run_timescale(params, case)
    slsqp = run_slsqp(params, case, budget=4000, seed=0)
    cmaes = run_cmaes(params, case, budget=3000, seed=0)
    best = min(slsqp.objective, cmaes.objective)
    assert best < ga.objective and best < scaling.objective
    assert scaling.objective < 1.0  # stretching the initial trajectory already helps
    for result in (ga, scaling, slsqp, cmaes):
        assert result.feasible
        # the bounds hold on a grid ten times finer than the optimiser's
        check_bounds(result.trajectory, case.lower, case.upper, 10 * result.settings["search_samples"])
    assert slsqp.n_points == 80  # the full problem, by the ladder
    recovered = cmaes.extra["recovered_n_points_80"]
    assert recovered["objective"] == pytest.approx(cmaes.objective, rel=1e-3)


def test_same_seed_same_result(params, cases):
    a = run_cmaes(params, cases[3], budget=600, seed=3)
    b = run_cmaes(params, cases[3], budget=600, seed=3)
    assert a.objective == b.objective and a.T == b.T


def test_deterministic_methods_record_and_name_no_seed(params, cases, capsys, tmp_path):
    # time scaling and SLSQP draw no random numbers: another seed is the same run, one result
    # under one name; the GA and CMA-ES name theirs
    for method in ("timescale", "slsqp"):
        first, again = (run_method(method, params, cases[0], seed=seed, budget=200) for seed in (0, 7))
        np.testing.assert_array_equal(first.control_points, again.control_points)
        assert first.seed is None and again.seed is None
    for method in ("timescale", "slsqp", "cmaes"):
        assert (
            main(
                [
                    "optimize",
                    "--case",
                    "1",
                    "--method",
                    method,
                    "--seed",
                    "5",
                    "--budget",
                    "200",
                    "--out",
                    str(tmp_path),
                ]
            )
            == 0
        )
    capsys.readouterr()
    names = sorted(p.name for p in tmp_path.glob("*.json"))
    assert names == ["case1_cmaes_budget200_seed5.json", "case1_slsqp_budget200.json", "case1_timescale_budget200.json"]
    assert [json.loads((tmp_path / name).read_text())["seed"] for name in names] == [5, None, None]


def test_unknown_method_and_zero_budget(params, cases):
    with pytest.raises(CapamanError, match="unknown method 'annealing'"):
        run_method("annealing", params, cases[0])
    with pytest.raises(CapamanError, match="the budget = 0 is outside the limit 1..2,000,000"):
        run_method("slsqp", params, cases[0], budget=0)
    with pytest.raises(CapamanError, match="the budget must be a whole number of evaluations, got 80.5"):
        run_method("timescale", params, cases[0], budget=80.5)


# the least each method can spend: the time scaling's 64-duration scan and Brent's first two
# steps; SLSQP one gradient step of its first rung and that stage's score; CMA-ES one population
# (9 candidates for case 1's 7 genes, 12 for case 3's 19); the GA one generation of 200
MINIMUM_BUDGETS = {("timescale", 1): 66, ("slsqp", 1): 68, ("cmaes", 1): 75, ("cmaes", 3): 78, ("ga", 1): 200}


@pytest.mark.parametrize("method,number", sorted(MINIMUM_BUDGETS))
def test_a_budget_below_a_methods_minimum_is_refused_and_every_budget_is_kept(params, method, number):
    from capaman_sim.cases import load_case

    case, minimum = load_case(number), MINIMUM_BUDGETS[method, number]
    for budget in (1, minimum - 1):
        with pytest.raises(
            CapamanError, match=f"a {method} budget of {budget} evaluations? is below its minimum of {minimum}: "
        ):
            run_method(method, params, case, budget=budget)
    for budget in (minimum, minimum + 7):  # a run named with a budget never spends more
        result = run_method(method, params, case, budget=budget)
        assert result.evaluations <= budget and result.settings["budget"] == budget and result.feasible
        if budget == minimum:  # and the minimum is what it needs: all of it spent, SLSQP's first stage run
            assert result.evaluations == minimum
            assert method != "slsqp" or result.extra["stages"][0]["objective_calls"] >= 1


def test_optimize_command_refuses_a_budget_below_the_minimum_in_one_line(capsys, tmp_path):
    for method, minimum in (("timescale", 66), ("slsqp", 68), ("cmaes", 75)):
        assert main(["optimize", "--case", "1", "--method", method, "--budget", "1", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"a {method} budget of 1 evaluation is below its minimum of {minimum}" in err, (
            err
        )
    assert not list(tmp_path.iterdir())  # nothing named budget1


def test_epsilon_constraint_front_lies_below_time_scaling(params, cases):
    case = cases[0]
    front = epsilon_constraint(params, case, durations=(0.25, 0.4, 0.7))
    scaling = TrajectoryProblem(params, case, T_bounds=(0.2, 1.0), weights=(1, 0))
    baseline = scaling.evaluate(np.stack([scaling.initial_x(T) for T in front["T"]])).energy
    assert np.all(np.array(front["E"]) <= baseline + 1e-9)
    assert np.all(np.diff(front["E"]) < 0)  # more time, less energy


def test_hypervolume_of_known_point_sets():
    assert hypervolume([[1.0, 1.0]], (2.0, 4.0)) == pytest.approx(3.0)
    # [1, 2] x [3, 4] plus [1.5, 2] x [1, 4], minus their overlap [1.5, 2] x [3, 4]
    assert hypervolume([[1.0, 3.0], [1.5, 1.0]], (2.0, 4.0)) == pytest.approx(1.0 + 1.5 - 0.5)
    assert hypervolume([[3.0, 1.0]], (2.0, 4.0)) == 0.0


def test_sweep_on_processes_matches_inline():
    # on a multi-process Dask cluster: tests/test_custom_cases.py
    from optimize.sweep import run_sweep

    jobs = [{"case": n, "method": "timescale"} for n in (1, 5)]
    inline = [r["objective"] for r in run_sweep(jobs, workers=1)]
    on_processes = [r["objective"] for r in run_sweep(jobs, workers=2)]
    assert inline == on_processes


def test_optimize_command_writes_results_that_evaluate_reproduces(model, params, capsys, tmp_path):
    assert main(["optimize", "--case", "4", "--method", "slsqp", "--budget", "1500", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "slsqp" in out and "Beside the paper" in out
    path = tmp_path / "case4_slsqp_budget1500.json"  # a budget not at its default names the file
    document = json.loads(path.read_text())
    for key in (
        "case",
        "method",
        "seed",
        "weights",
        "T",
        "objective",
        "energy",
        "E0",
        "T0",
        "control_points",
        "settings",
        "versions",
        "history",
    ):
        assert key in document
    assert document["rest"] == "velocity"
    # E, E0 and f on the check grid, 20 times finer than the 201 samples searched on, whose own
    # figures come beside them: there the optimum's E reads low
    assert document["settings"]["samples"] == 4001 and document["settings"]["search_samples"] == 201
    assert document["search"]["samples"] == 201 and document["search"]["energy_error"] < 0
    assert document["search"]["energy"] - document["energy"]["absolute"] == document["search"]["energy_error"]
    # the stored E, against the absolute work of MuJoCo's torques on the stored grid, and f of eq. 13
    trajectory = CubicBSplineTrajectory.from_dict(document)
    samples = document["settings"]["samples"]
    energy = mujoco_absolute_work(model, params, trajectory, samples)
    assert document["energy"]["absolute"] == pytest.approx(energy, rel=1e-11)
    k1, k2 = document["weights"]
    assert document["objective"] == pytest.approx(
        k1 * energy / document["E0"] + k2 * document["T"] / document["T0"], rel=1e-11
    )
    # evaluate --trajectory on the result's own grid by default: the same E and T
    evaluated = tmp_path / "evaluated.json"
    assert main(["evaluate", "--trajectory", str(path), "--json", str(evaluated)]) == 0
    again = json.loads(evaluated.read_text())
    assert again["T"] == document["T"] and len(again["samples"]) == samples
    assert again["energy"]["absolute"] == pytest.approx(energy, rel=1e-11)


def test_weights_that_overflow_f_and_non_finite_results_are_one_line(params, cases, capsys, tmp_path):
    from optimize.results import make_result, save_document

    for weights in ((1e308, 1e308), (1.7e308, 1.7e308)):  # K1 + K2, f of the initial trajectory, is inf
        with pytest.raises(CapamanError, match="overflow f = K1 E/E0 \\+ K2 T/T0"):
            check_weights(weights)
        assert (
            main(
                [
                    "optimize",
                    "--case",
                    "1",
                    "--method",
                    "timescale",
                    "--weights",
                    *map(str, weights),
                    "--out",
                    str(tmp_path),
                ]
            )
            == 2
        )
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "weights" in err, err
    # K1 + K2 finite, but f of a short motion is not: no result of it
    problem = TrajectoryProblem(
        params, cases[0], weights=(1e308, 0.5e308), limits={"mode": "none"}
    )  # 0.1 s: 838 rad/s^2
    with pytest.raises(CapamanError, match="case 1 timescale: f of eq. 13 = inf is not finite"):
        make_result(problem, "timescale", problem.initial_x(0.1), None, 1, 0.0, [], {})
    outside = problem.initial_x()
    outside[0] = problem.xl[0] - 0.2  # the first free control point below the start angle, the lower bound
    with pytest.raises(CapamanError, match="case 1 timescale: its best trajectory is not feasible"):
        make_result(problem, "timescale", outside, None, 1, 0.0, [], {})
    # a result document is strict JSON: a number that is not finite is refused where it is, nothing written
    good = make_result(problem, "timescale", problem.initial_x(), None, 1, 0.0, [], {}).to_json()
    for key, bad, where in (
        ("objective", float("inf"), "objective"),
        ("extra", {"stages": [{"f": float("nan")}]}, "extra.stages[0].f"),
    ):
        path = tmp_path / f"bad_{key}.json"
        with pytest.raises(CapamanError) as refused:
            save_document(path, dict(good, **{key: bad}))
        assert str(refused.value).endswith(f"not written, the result holds a number that is not finite at {where}")
        assert not path.exists()
    assert not list(tmp_path.iterdir())
    json.loads(save_document(tmp_path / "good.json", good).read_text(), parse_constant=pytest.fail)


def test_an_empty_output_folder_is_refused_before_any_run(capsys, tmp_path, monkeypatch):
    from optimize.sweep import run_sweep

    monkeypatch.chdir(tmp_path)  # an empty folder must not mean "here", nor "nowhere"
    assert main(["optimize", "--case", "1", "--method", "timescale", "--out", ""]) == 2
    out, err = capsys.readouterr()
    assert err.startswith("capaman: error: ") and err.count("\n") == 1 and "empty" in err and not out, err
    ran = []
    with pytest.raises(CapamanError, match="the output folder is empty"):
        run_sweep(
            [{"case": 1, "method": "timescale", "out": str(tmp_path)}, {"case": 1, "method": "timescale", "out": " "}],
            progress=lambda *args: ran.append(args),
        )
    assert not ran and not list(tmp_path.iterdir())


def test_optimize_command_bad_input(capsys, tmp_path):
    for argv, message in [
        (["--weights", "-1", "1"], "--weights: -1 is outside the limit 0..1,000,000"),
        (["--weights", "0", "0"], "not both zero"),
        (["--method", "annealing"], "unknown method"),
        (["--budget", "0"], "--budget: 0 is outside the limit 1..2,000,000"),
    ]:
        assert main(["optimize", "--case", "1", *argv, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    infeasible = tmp_path / "low.toml"
    infeasible.write_text("start_deg = [5.0, 90.0, 90.0]\nend_deg = [90.0, 90.0, 90.0]\nT0 = 1.0\n")
    assert main(["optimize", "--case", str(infeasible), "--out", str(tmp_path)]) == 2
    assert "crank range" in capsys.readouterr().err


def test_a_sweep_checks_every_budget_before_any_run(tmp_path, capsys):
    # --method all at 100 evaluations: time scaling could run, the GA cannot (one generation is 200);
    # nothing runs, nothing is written, and the one line names the GA's minimum
    for argv in (
        ["--case", "1", "--method", "all", "--budget", "100"],
        ["--case", "all", "--method", "cmaes", "--budget", "76"],
    ):
        out = tmp_path / argv[3]
        assert main(["optimize", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is below its minimum" in err, err
        assert not out.exists() or not any(out.iterdir())


# -- the robot's limits as constraints (optimize.limits) ----------------------------------------


def _limited(params, torque=None, slider=None):
    import dataclasses

    changes = {}
    if torque is not None:
        changes["torque_limit"] = np.tile([-torque, torque], (3, 1))
    if slider is not None:
        changes["slider_range"] = np.asarray(slider, dtype=float)
    return dataclasses.replace(params, **changes)


def _peaks(params, result):
    from capaman_sim.evaluation import evaluate_trajectory
    from optimize.limits import knot_accelerations

    trajectory = result.trajectory
    evaluation = evaluate_trajectory(params, trajectory, result.settings["samples"])
    accel = float(np.max(np.abs(knot_accelerations(trajectory.control_points, trajectory.duration))))
    return float(np.max(evaluation.peak_torque)), accel


def test_the_limits_are_read_from_the_model_and_none_drops_them(params, cases):
    from optimize.limits import DEFAULT_MAX_ACCEL, problem_limits, resolve_limits

    limits = problem_limits(params)
    np.testing.assert_array_equal(limits.crank, params.crank_range)
    np.testing.assert_array_equal(limits.slider, params.slider_range)
    np.testing.assert_array_equal(limits.torque, params.torque_limit)
    assert limits.accel == DEFAULT_MAX_ACCEL and limits.label is None
    free = problem_limits(params, "none")
    assert not free.dynamic_active and free.accel == np.inf and free.label == "none"
    tight = resolve_limits(_limited(params, torque=0.5), cases[0], {"max_accel": np.radians(20000.0)})
    np.testing.assert_array_equal(tight.torque, np.tile([-0.5, 0.5], (3, 1)))
    assert tight.accel == pytest.approx(np.radians(20000.0)) and tight.label == "amax20000"
    with pytest.raises(CapamanError, match="must be positive"):
        problem_limits(params, max_accel=-1.0)


def test_a_candidate_beyond_a_limit_is_infeasible_and_ranked_by_its_excess(params, cases):
    # the feasibility rule CMA-ES, the GA and the fronts rank by: the relative excess of torque,
    # slider travel, acceleration and jerk, added to the penalty and a constraint of the fronts
    from optimize.problem import ParetoProblem

    case = cases[0]
    fast = TrajectoryProblem(params, case, limits={"mode": "none"})
    x = fast.initial_x(0.15)[None]  # the initial shape at 0.15 s: 6 x 80 deg / T^2 = 372 rad/s^2 at the start
    peak_accel = float(np.max(np.abs(fast.decode(x[0]).sample(201).alpha_ddot)))
    assert fast.evaluate(x).feasible[0]
    for limits in ({"max_accel": 0.5 * peak_accel}, {"torque_limit": 0.3}, {"max_jerk": 100.0}):
        problem = TrajectoryProblem(params, case, limits=limits)
        scores = problem.evaluate(x)
        assert not scores.feasible[0] and scores.limit_violation[0] > 0.1, limits
        assert scores.penalised()[0] > fast.evaluate(x).penalised()[0] + 10, limits
        out = {}
        ParetoProblem(problem)._evaluate(x, out)
        assert out["G"][0, 1] > 0 and out["G"][0, 0] <= 0, limits
    relaxed = TrajectoryProblem(params, case, limits={"max_accel": 2 * peak_accel})
    assert relaxed.evaluate(x).feasible[0]


@pytest.mark.parametrize("method", ["slsqp", "cmaes"])
def test_every_optimiser_keeps_the_motor_torque_limit(params, cases, method):
    # each motor limited to 0.5 N m, below the 0.87 N m case 1's initial trajectory needs: the
    # optimum's analytic peak torque on the check grid stays within it; without it, it does not
    robot = _limited(params, torque=0.5)
    budget = {"slsqp": 1500, "cmaes": 3000}[method]
    free = run_method(method, params, cases[0], budget=budget)
    assert _peaks(params, free)[0] > 0.6
    result = run_method(method, robot, cases[0], budget=budget)
    # within the limit on the grid searched and at the knots; on the 20 times finer check grid a
    # peak between two samples may exceed it by optimize.limits.CHECK_TOLERANCE x tau_ref at most
    from optimize.limits import CHECK_TOLERANCE

    assert _peaks(robot, result)[0] <= 0.5 + CHECK_TOLERANCE * params.torque_scale
    assert result.settings["limits"]["torque_nm"] == [[-0.5, 0.5]] * 3
    assert result.objective > free.objective
    # and it optimises within the limit, not only filters: well below the time-scaled initial
    # shape under the same limit (an optimiser blind to the limit keeps that feasible start)
    assert result.objective < run_timescale(robot, cases[0]).objective - 0.01


def test_slsqp_keeps_the_servo_bound_and_without_limits_does_not(params, cases):
    from optimize.limits import DEFAULT_MAX_ACCEL

    limited = run_slsqp(params, cases[0], budget=1500)
    free = run_slsqp(params, cases[0], budget=1500, limits={"mode": "none"})
    assert _peaks(params, limited)[1] <= DEFAULT_MAX_ACCEL * (1 + 1e-9) < _peaks(params, free)[1]
    assert free.objective < limited.objective < 0.7526  # below CMA-ES's optimum of the paper's problem
    assert free.settings["limits"]["mode"] == "none" and free.settings["limits_label"] == "none"
    tighter = run_slsqp(params, cases[0], budget=1500, limits={"max_accel": 200.0, "max_jerk": 5000.0})
    from optimize.limits import span_jerks

    trajectory = tighter.trajectory
    assert _peaks(params, tighter)[1] <= 200.0 * (1 + 1e-9)
    assert np.max(np.abs(span_jerks(trajectory.control_points, trajectory.duration))) <= 5000.0 * (1 + 1e-9)


def test_a_case_whose_ends_leave_a_joint_range_is_refused_in_one_line(params, cases, capsys, tmp_path):
    import dataclasses

    robot = dataclasses.replace(params, crank_range=np.tile(np.radians([60.0, 120.0]), (3, 1)))
    with pytest.raises(CapamanError, match=r"alpha_1's start angle 50.00 deg lies outside the range \[60.00, 120.00\]"):
        TrajectoryProblem(robot, cases[0])
    wide = dataclasses.replace(params, crank_range=np.tile(np.radians([45.0, 135.0]), (3, 1)))
    TrajectoryProblem(wide, cases[0], n_points=8)  # a range that holds both ends holds every motion between


def test_the_command_line_sets_and_relaxes_the_limits_and_names_the_results(capsys, tmp_path):
    out = tmp_path / "out"
    assert main(["optimize", "--case", "1", "--method", "timescale", "--out", str(out), "--limits", "none"]) == 0
    assert (
        main(
            [
                "optimize",
                "--case",
                "1",
                "--method",
                "timescale",
                "--out",
                str(out),
                "--max-accel",
                "20000",
                "--torque-limit",
                "3",
            ]
        )
        == 0
    )
    assert main(["optimize", "--case", "1", "--method", "timescale", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["case1_timescale.json", "case1_timescale_limamax20000-tau3.json", "case1_timescale_limnone.json"]
    document = json.loads((out / "case1_timescale_limamax20000-tau3.json").read_text())
    assert document["settings"]["limits"]["max_accel_rad_s2"] == pytest.approx(np.radians(20000.0))
    assert document["settings"]["limits"]["torque_nm"] == [[-3.0, 3.0]] * 3
    capsys.readouterr()
    # refused in the degrees the user wrote, not in the radians they become
    assert main(["optimize", "--case", "1", "--method", "timescale", "--out", str(out), "--max-accel", "-5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["capaman: error: --max-accel must be positive (deg/s^2; 'inf' for no bound), got -5"]


def test_a_case_file_sets_the_limits(params, tmp_path):
    from capaman_sim.cases import load_case

    text = tmp_path / "slow.toml"
    text.write_text(
        'title = "slow"\nstart_deg = [50, 50, 50]\nend_deg = [130, 130, 130]\nequal_legs = [[1, 2, 3]]\n'
        'weights = [0.8, 0.2]\nT0 = 0.3\nmax_accel_deg = 5000\ntorque_limit = "inf"\n'
    )
    problem = TrajectoryProblem(params, load_case(str(text)))
    assert problem.limits.accel == pytest.approx(np.radians(5000.0)) and not problem.limits.torque_active
    text.write_text(text.read_text().replace("5000", "-1"))
    with pytest.raises(CapamanError, match="'max_accel_deg' must be a positive number"):
        load_case(str(text))
