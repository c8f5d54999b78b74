"""Cases eq. 13 cannot normalise, cases with a leg that holds still, and the energy-time front."""

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.cases import load_case
from capaman_sim.errors import CapamanError
from optimize.pareto import nsga2
from optimize.problem import E0_FLOOR, TrajectoryProblem

STILL = "start_deg = [70.0, 70.0, 70.0]\nend_deg = [70.0, 70.0, 70.0]\nT0 = 0.5\n"
ONE_LEG_STILL = "start_deg = [60.0, 70.0, 60.0]\nend_deg = [110.0, 70.0, 110.0]\nT0 = 0.5\n"


def one_line_error(capsys, *argv) -> str:
    assert main([str(a) for a in argv]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("capaman: error: ") and "Traceback" not in out + err, err
    return err


def test_a_case_that_does_not_move_is_refused_in_one_line(params, capsys, tmp_path):
    # its E0 is round-off (1e-14 J): f = K1 E / E0 would divide round-off by round-off
    still = tmp_path / "still.toml"
    still.write_text(STILL)
    floor = E0_FLOOR * params.torque_scale
    for argv in (["optimize", "--case", still, "--method", "timescale", "--out", tmp_path / "o"],
                 ["pareto", "--case", still, "--budget", "300", "--out", tmp_path / "p"]):
        err = one_line_error(capsys, *argv)
        assert f"absolute energy E0 = " in err and f"is below {floor:.3g} J" in err and "does not move" in err, err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())
    # signed work cancels on case 1 (it ends at its start height): refused whatever its round-off sign
    err = one_line_error(capsys, "optimize", "--case", "1", "--energy", "signed", "--method", "timescale",
                         "--out", tmp_path / "o")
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
