"""The validation report, one verdict for replay and validate, and the convergence study (the
full five-case run is a command)."""

import json
import re

import pytest

from capaman.cli import main
from capaman_sim.errors import CapamanError
from capaman_sim.model import DEFAULT_MODEL_PATH
from test_verdict import assert_tables_are_whole
from validate.convergence import convergence_study, observed_orders
from validate.report import run_validation


def test_the_numerical_error_shrinks_with_the_timestep_at_rk4s_order(model, params, cases):
    # feed-forward isolates the numerical error: from 1 to 0.5 ms it falls 18-fold (observed
    # order 4.2: RK4 is fourth order), then the soft loops' own lag takes over; the feedback
    # servo is refused at 1 ms (|lambda| h = 1.55), and the study says so instead of a verdict
    base = float(model.eq_solref[0, 0])
    rows = convergence_study(
        model, params, cases[0].initial_trajectory(), timesteps=(0.001, 0.0005), timeconsts=(base,)
    )
    (order,) = observed_orders(rows).values()
    assert order[0] > 3.0
    refused = [r for r in rows if "refused" in r]
    assert [(r["timestep"], r["mode"]) for r in refused] == [(0.001, "feedback")]
    assert "at most 0.646 ms" in refused[0]["refused"]
    assert all(r["passes"]["feedforward_rms_rel"] for r in rows if r["mode"] == "feedforward")


def test_validation_writes_report_figures_and_json(model, params, cases, tmp_path):
    document = run_validation(model, params, [cases[2]], tmp_path, convergence=False, progress=lambda *_: None)
    assert document["all_passed"]
    saved = json.loads((tmp_path / "validation.json").read_text())
    assert saved["cases"]["case3"]["passed"]["inverse_max_rel"]
    report = (tmp_path / "report.md").read_text()
    assert "| figure | tolerance | case 3 |" in report and "All figures within tolerance" in report
    assert "start window left out (ms)" in report and "(whole motion)" in report
    assert assert_tables_are_whole(report) == 1
    png = (tmp_path / "case3_torque.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_validate_command_exit_status(capsys, tmp_path, monkeypatch):
    # case 1, the shortest motion (0.3 s: 601 steps a run, against case 4's 2001)
    assert main(["validate", "--cases", "1", "--no-convergence", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out  # a summary and where the report is, not the report
    assert (
        re.search(r"^case 1: all \d+ held figures within tolerance$", out, re.M)
        and f"report: {tmp_path / 'report.md'}" in out
    )
    assert "| figure |" not in out
    # a tolerance nobody can meet makes the command fail
    from validate import verdict

    monkeypatch.setitem(verdict.TOLERANCES, "inverse_max_rel", 0.0)
    assert main(["validate", "--cases", "1", "--no-convergence", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "case 1: OVER TOLERANCE: inverse_max_rel" in out and "SOME FIGURES EXCEED THEIR TOLERANCE" in out


def test_a_failing_figure_makes_replay_and_validate_exit_1_naming_it(capsys, tmp_path):
    # loops a hundred times softer than the model's (solref 0.2 s): they sag by 5e-5 m in motion,
    # beyond the 1e-6 m the loop-violation figure holds; every other figure still passes
    soft = tmp_path / "soft.xml"
    soft.write_text(DEFAULT_MODEL_PATH.read_text().replace('<equality solref="0.002 1"', '<equality solref="0.2 1"'))
    assert main(["--model", str(soft), "replay", "1"]) == 1
    out, err = capsys.readouterr()
    assert "SOME FIGURES EXCEED THEIR TOLERANCE" in out
    lines = err.strip().splitlines()
    assert (
        len(lines) == 1 and "figure 'feedback_loop_violation'" in lines[0] and "exceeds its tolerance 1e-06" in lines[0]
    )
    assert "stiffer loop constraints" in lines[0]
    assert main(["--model", str(soft), "validate", "--cases", "1", "--no-convergence", "--out", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert "SOME FIGURES EXCEED THEIR TOLERANCE" in out and "figure 'feedback_loop_violation'" in err
    assert main(["validate", "--cases", "9", "--out", str(tmp_path)]) == 2


def test_two_trajectories_of_one_name_are_refused_before_anything_runs(model, params, cases, tmp_path):
    # the later entry would replace the earlier one in the document, so a failing trajectory
    # could vanish from the verdict behind a passing one of the same name
    trajectory = cases[0].initial_trajectory()
    entries = [
        ("x", "s1/x.json", trajectory),
        ("y", "y.json", trajectory),
        ("x", "s2/x.json", trajectory.with_duration(0.6)),
    ]
    with pytest.raises(CapamanError, match=r"share the name 'x'"):
        run_validation(model, params, entries, tmp_path, convergence=False)
    with pytest.raises(CapamanError, match=r"share the name 'case1'"):
        run_validation(model, params, [cases[0], ("case1", "case1.json", trajectory)], tmp_path, convergence=False)
    assert list(tmp_path.iterdir()) == []
