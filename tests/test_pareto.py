"""Cases eq. 13 cannot normalise, cases with a leg that holds still, and the energy-time front."""

import numpy as np
import pytest

from capaman_sim.cases import load_case
from capaman_sim.errors import CapamanError
from cli_run import one_line_error
from optimize.methods import run_slsqp
from optimize.pareto import epsilon_constraint, nsga2
from optimize.problem import E0_FLOOR, TrajectoryProblem

STILL = "start_deg = [70.0, 70.0, 70.0]\nend_deg = [70.0, 70.0, 70.0]\nT0 = 0.5\n"
ONE_LEG_STILL = "start_deg = [60.0, 70.0, 60.0]\nend_deg = [110.0, 70.0, 110.0]\nT0 = 0.5\n"


def test_a_case_that_does_not_move_is_refused_in_one_line(params, capsys, tmp_path):
    # its E0 is round-off (1e-14 J): f = K1 E / E0 would divide round-off by round-off
    still = tmp_path / "still.toml"
    still.write_text(STILL)
    floor = E0_FLOOR * params.torque_scale
    for argv in (
        ["optimize", "--case", still, "--method", "timescale", "--out", tmp_path / "o"],
        ["pareto", "--case", still, "--budget", "300", "--out", tmp_path / "p"],
    ):
        err = one_line_error(capsys, *argv)
        assert "absolute energy E0 = " in err and f"is below {floor:.3g} J" in err and "does not move" in err, err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())
    # signed work cancels on case 1 (it ends at its start height): refused whatever its round-off sign
    err = one_line_error(
        capsys, "optimize", "--case", "1", "--energy", "signed", "--method", "timescale", "--out", tmp_path / "o"
    )
    assert "signed energy E0 = " in err and "signed work cancels" in err
    # the copper measure of a case that holds still is the holding torque's, a real number
    problem = TrajectoryProblem(params, load_case(still), measure="copper")
    assert problem.E0 > 1e3 * E0_FLOOR * params.torque_scale**2
    with pytest.raises(CapamanError, match="too small for eq. 13 to divide by"):
        TrajectoryProblem(params, load_case(still))


def test_the_floor_passes_every_paper_case_by_orders_of_magnitude(params, cases):
    for case in cases:
        for measure in ("absolute", "positive", "copper"):
            problem = TrajectoryProblem(params, case, n_points=8, measure=measure)
            reference = params.torque_scale ** (2 if measure == "copper" else 1)
            assert problem.E0 > 1e4 * E0_FLOOR * reference, (case.name, measure)


def test_a_case_with_a_leg_that_holds_still_gets_a_front(params, tmp_path):
    # the still leg sits on both its bounds: NSGA-II's constraint allows the round-off that
    # feasibility allows, or no candidate is feasible
    path = tmp_path / "one_leg_still.toml"
    path.write_text(ONE_LEG_STILL)
    front = nsga2(params, load_case(path), pop_size=20, generations=2)
    assert len(front["E"]) >= 1 and np.all(np.isfinite(front["E"]))


def gravity_floor(model, params, case, top_deg: float = 90.0) -> float:
    """The least absolute work (J) of any rest-to-rest motion of ``case`` whose cranks, all equal,
    pass ``top_deg`` where the potential energy is highest: the work of any part of a motion is at
    least its change of potential energy, so ``2 V(top) - V(start) - V(end)``. V is MuJoCo's
    (``mj_energyPos``) at poses whose loops MuJoCo closes itself: nothing of the analytic model."""
    from capaman_sim.simulation.assembly import close_loops, mechanical_energy

    def potential(alpha):
        qpos = close_loops(model, params, alpha)
        return float(mechanical_energy(model, qpos, np.zeros(model.nv))[0])

    return 2 * potential(np.radians([top_deg] * 3)) - potential(case.start) - potential(case.end)


def test_no_reported_energy_lies_below_the_work_against_gravity(model, params, cases):
    # cases 1 and 4: all legs 50 -> 130 deg, the platform rises to its top at 90 deg and falls back
    floor = gravity_floor(model, params, cases[0])
    assert floor == pytest.approx(0.859192, abs=1e-6)  # 2 (V(90) - V(50)): 59 % of case 1's E0
    # the front's minimum at T = 1.5 s (warm-started at 0.8 s) lies 5.7e-6 J above the floor; on
    # the optimiser's 201 samples it reads 6.3e-4 J below it, on 2,001 still 7.6e-7 J below
    front = epsilon_constraint(params, cases[0], durations=(0.8, 1.5))
    assert min(front["E"]) >= floor - 1e-12, (front["E"], floor)
    assert front["search"]["E"][-1] < floor  # what the optimiser's own grid makes of the 1.5 s minimum
    long = run_slsqp(params, cases[0], weights=(1.0, 0.0))  # energy alone: the longest duration allowed
    assert long.T > 2.9 and long.energy["absolute"] >= floor - 1e-12, (long.energy["absolute"], floor)
    assert long.search["energy"] < floor
    assert long.objective == pytest.approx(long.energy["absolute"] / long.E0, rel=1e-12)


def test_a_front_keeps_its_budget_and_refuses_one_below_its_minimum(params, cases, capsys, tmp_path):
    from optimize.pareto import pareto_study

    # case 1: one NSGA-II generation of 100, one gradient of its 6 shape genes (13 evaluations)
    # at each of the 16 default durations: 208
    err = one_line_error(capsys, "pareto", "--case", "1", "--budget", "207", "--out", tmp_path)
    assert "a pareto budget of 207 evaluations is below its minimum of 208: per front for case 1, one NSGA-II" in err
    assert not list(tmp_path.iterdir())
    with pytest.raises(CapamanError, match="below its minimum of 100: per front for case 1, one NSGA-II generation"):
        pareto_study(params, cases[0], durations=(0.3, 0.6), budget=99)
    for budget in (100, 160):
        study = pareto_study(params, cases[0], durations=(0.3, 0.6), budget=budget)
        assert study["epsilon_constraint"]["evaluations"] <= budget and study["nsga2"]["evaluations"] <= budget
