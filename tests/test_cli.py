"""The capaman command: evaluate's output and JSON format, and one-line errors on bad input."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.model import DEFAULT_MODEL_PATH
from cli_run import one_line_error, run


def test_evaluate_prints_the_table_and_writes_the_documented_json(capsys, tmp_path):
    path = tmp_path / "case1.json"
    code, out, err = run(capsys, "evaluate", "--case", "1", "--samples", "101", "--json", str(path))
    assert code == 0 and err == ""
    assert "absolute energy" in out and "peak |tau| per leg" in out and "0.3000 s" in out
    document = json.loads(path.read_text())
    assert document["case"] == 1 and document["T"] == 0.3 and document["energy_measure"] == "absolute"
    assert set(document["energy"]) == {"signed", "absolute", "positive", "copper"}
    assert abs(document["energy"]["signed"]) < 1e-12
    samples = document["samples"]
    assert len(samples) == 101 and samples[0]["t"] == 0.0 and samples[-1]["t"] == pytest.approx(0.3)
    for key, length in [
        ("alpha", 3),
        ("alpha_dot", 3),
        ("alpha_ddot", 3),
        ("tau", 3),
        ("platform_position", 3),
        ("platform_quaternion", 4),
    ]:
        assert all(len(s[key]) == length for s in samples)
    assert np.degrees(samples[0]["alpha"]) == pytest.approx([50, 50, 50])
    assert np.linalg.norm(samples[50]["platform_quaternion"]) == pytest.approx(1.0)
    # the document is itself a trajectory file
    code, out, _ = run(capsys, "evaluate", "--trajectory", str(path), "--samples", "101")
    assert code == 0 and f"{document['energy']['absolute']:.6g}" in out


def test_time_scaling_and_all_cases(capsys, tmp_path):
    # --T time-scales each case's initial trajectory: the same path in crank space, rates scaled
    # by T0 / T, the same signed work (the change of potential energy does not depend on T)
    from capaman_sim.cases import all_cases

    scaled, native = tmp_path / "scaled.json", tmp_path / "native.json"
    assert run(capsys, "evaluate", "--case", "all", "--T", "0.6", "--samples", "51", "--json", str(scaled))[0] == 0
    assert run(capsys, "evaluate", "--case", "all", "--samples", "51", "--json", str(native))[0] == 0
    pairs = zip(
        json.loads(scaled.read_text())["evaluations"],
        json.loads(native.read_text())["evaluations"],
        all_cases(),
        strict=True,
    )
    for fast_or_slow, own, case in pairs:
        assert fast_or_slow["case"] == own["case"] == case.number and fast_or_slow["T"] == 0.6 and own["T"] == case.T0
        for a, b in zip(fast_or_slow["samples"], own["samples"], strict=True):  # same normalised times s = t / T
            np.testing.assert_allclose(a["alpha"], b["alpha"], rtol=0, atol=1e-13)
            np.testing.assert_allclose(a["alpha_dot"], np.array(b["alpha_dot"]) * case.T0 / 0.6, rtol=0, atol=1e-11)
        assert fast_or_slow["energy"]["signed"] == pytest.approx(
            own["energy"]["signed"], abs=1e-3 * own["energy"]["absolute"]
        )


def test_bad_inputs_give_one_line_errors(capsys, tmp_path):
    one_line_error(capsys, "evaluate", "--case", "9", match="unknown case 9")
    one_line_error(capsys, "evaluate", "--case", "1", "--T", "0", match="--T: 0 is outside the limit 0.001..30 s")
    one_line_error(capsys, "evaluate", "--case", "1", "--T", "-1", match="--T: -1 is outside the limit 0.001..30 s")
    one_line_error(capsys, "evaluate", "--case", "1", "--points", "3", match="--points: 3 is outside the limit 4..500")
    one_line_error(capsys, "evaluate", "--case", "1", "--T", "abc", match="not a number of seconds")
    one_line_error(capsys, "evaluate", "--case", "1", "--energy", "heat", match="invalid choice")
    one_line_error(
        capsys, "--model", str(tmp_path / "none.xml"), "evaluate", "--case", "1", match="model file not found"
    )
    broken = tmp_path / "broken.xml"
    broken.write_text(DEFAULT_MODEL_PATH.read_text().replace("</worldbody>", ""))
    one_line_error(capsys, "--model", str(broken), "evaluate", "--case", "1", match="does not compile")


def test_angles_outside_the_workspace_or_the_cases_range(capsys, tmp_path):
    case = tmp_path / "low.toml"
    case.write_text("start_deg = [10.0, 90.0, 90.0]\nend_deg = [90.0, 90.0, 90.0]\nT0 = 1.0\n")
    # evaluate judges it against the crank joint's range (exit 1 naming the joint); replay refuses it
    code, _, err = run(capsys, "evaluate", "--case", str(case))
    assert code == 1 and err == (
        "capaman: low: joint 'crank_1' (crank) reaches [10.00 deg, 90.00 deg], limit "
        "[20.00 deg, 160.00 deg]: 10.00 deg at t = 0.0000 s is beyond it\n"
    ), err
    one_line_error(
        capsys,
        "replay",
        str(case),
        match="alpha_1 = 10.000 deg at t = 0.0000 s leaves the crank range [20.0, 160.0] deg",
    )
    # a trajectory of case 1 that overshoots the case's 130 deg
    trajectory = tmp_path / "overshoot.json"
    control = np.radians(np.linspace(50, 140, 12))
    trajectory.write_text(json.dumps({"case": 1, "T": 0.5, "control_points": [control.tolist()] * 3}))
    one_line_error(capsys, "evaluate", "--trajectory", str(trajectory), match="leaves its range [50.000, 130.000] deg")


@pytest.mark.parametrize(
    "command, runs",
    [
        (["replay", "TRAJECTORY"], "capaman_sim.simulation.replay.replay_trajectory"),
        (["render", "TRAJECTORY", "--video", "VIDEO"], "capaman_sim.simulation.dynamic.dynamic_replay"),
        (["validate", "--trajectory", "TRAJECTORY", "--out", "OUT"], "validate.report.run_validation"),
    ],
)
def test_every_command_that_runs_a_trajectory_refuses_one_beyond_its_cases_bounds(
    capsys, tmp_path, monkeypatch, command, runs
):
    """The shared preamble: replay, render and validate check a trajectory file against its case's
    angle bounds (as evaluate does) before anything is simulated."""
    trajectory = tmp_path / "overshoot.json"  # case 1's 130 deg overshot; inside the crank ranges
    control = np.radians(np.linspace(50, 140, 12))
    trajectory.write_text(json.dumps({"case": 1, "T": 0.5, "control_points": [control.tolist()] * 3}))
    monkeypatch.setattr(runs, lambda *a, **k: pytest.fail("the run started"))
    names = {"TRAJECTORY": trajectory, "VIDEO": tmp_path / "still.png", "OUT": tmp_path / "v"}
    argv = [names.get(word, word) for word in command]
    one_line_error(capsys, *argv, match="leaves its range [50.000, 130.000] deg")


def test_the_installed_command_fails_without_a_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "capaman", "evaluate", "--case", "1", "--T", "0"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert result.stderr.startswith("capaman: error: argument --T: 0 is outside the limit 0.001..30 s")
    assert result.stderr.count("\n") == 1
    assert "Traceback" not in result.stderr


def test_every_option_of_every_command_has_help():
    import argparse

    from capaman.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, sub in [("capaman", parser)] + list(commands.choices.items()):
        for action in sub._actions:
            if isinstance(action, argparse._SubParsersAction):
                assert all(choice.help for choice in action._choices_actions)
            elif not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing


def test_version(capsys):
    assert main(["--version"]) == 0
    assert re.fullmatch(r"capaman \S+ \(mujoco 4\.\S+, Python 3\.\S+\)\n", capsys.readouterr().out)


def test_evaluate_needs_a_case_or_a_trajectory(capsys):
    one_line_error(capsys, "evaluate", match="give --case N|all|FILE.toml or --trajectory FILE.json")


def test_long_runs_report_their_progress_in_a_log(capsys, monkeypatch, tmp_path):
    """Where stderr is not a terminal, progress goes out as whole lines (no carriage returns)
    naming the step of how many and the time left; the delay before any shows (2 s) is set to 0
    here so that the test does not depend on the machine's speed."""
    from capaman import progress

    monkeypatch.setattr(progress, "DELAY", 0.0)
    monkeypatch.setattr(progress, "LOG_INTERVAL", 0.0)
    # 0.15 s: in 0.1 s case 3 needs 4.33 N m, beyond its motors' 4 N m
    assert main(["replay", "3", "--T", "0.15"]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    assert re.search(r"^replay case 3: \d+/903 steps \(\d+ %\), \d\d:\d\d elapsed, ETA \S+, feedforward$", err, re.M), (
        err
    )
    assert re.search(r"^replay case 3: 903/903 steps \(100 %\)", err, re.M), err
    # pareto: which of its durations, then which NSGA-II generation, within a budget
    assert main(["pareto", "--case", "1", "--budget", "300", "--out", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    for k in (1, 8, 16):
        assert re.search(rf"^pareto case 1: {k - 1}/19 steps .*, ETA \S+, duration {k} of 16, T = ", err, re.M), err
    assert re.search(r"^pareto case 1: 19/19 steps .*NSGA-II generation 3 of 3$", err, re.M), err
    assert re.search(r"evaluations: epsilon-constraint \d+, NSGA-II 300$", out, re.M), out


def test_bad_video_options_give_one_line_errors(capsys, tmp_path):
    one_line_error(capsys, "render", "1", "--video", str(tmp_path / "x.avi"), match="must end in .mp4, .gif or .png")
    one_line_error(
        capsys,
        "render",
        "1",
        "--video",
        str(tmp_path / "x.mp4"),
        "--speed",
        "0",
        match="--speed: 0 is outside the limit 0.001..1000 x real time",
    )
    one_line_error(capsys, "render", "1", "--video", str(tmp_path / "x.mp4"), "--size", "64", match="WIDTHxHEIGHT")
    one_line_error(
        capsys, "pareto", "--case", "1", "--budget", "0", match="--budget: 0 is outside the limit 1..2,000,000"
    )


def test_a_tilted_robots_torques_agree_with_mujocos_constrained_inverse_dynamics(capsys, tmp_path):
    # a robot on an inclined base: capaman --model TILTED.xml evaluate --case 3 --json X, then
    # MuJoCo's inverse dynamics of the same file with the loop forces projected out, at the same
    # samples (round-off only: measured 1e-14 of the peak torque)
    from capaman_sim.model import RobotParameters, load_model
    from capaman_sim.simulation.inverse import inverse_replay
    from capaman_sim.simulation.plan import plan_motion
    from capaman_sim.trajectory import CubicBSplineTrajectory

    text = DEFAULT_MODEL_PATH.read_text()
    assert text.count('gravity="0 0 -9.81"') == 1
    tilted = tmp_path / "tilted.xml"
    tilted.write_text(text.replace('gravity="0 0 -9.81"', 'gravity="0.8 -0.5 -9.7"'))
    path = tmp_path / "case3.json"
    code, _, err = run(capsys, "--model", str(tilted), "evaluate", "--case", "3", "--json", str(path))
    assert code == 0, err
    document = json.loads(path.read_text())
    tau = np.array([s["tau"] for s in document["samples"]])
    model = load_model(tilted)
    params = RobotParameters.from_model(model)
    plan = plan_motion(
        params, CubicBSplineTrajectory.from_dict(document), np.array([s["t"] for s in document["samples"]])
    )
    inverse = inverse_replay(model, params, plan).tau
    assert np.max(np.abs(inverse - tau)) <= 1e-12 * np.max(np.abs(tau))


def test_a_model_with_a_loop_removed_is_refused_in_one_line(capsys, tmp_path):
    text = DEFAULT_MODEL_PATH.read_text()
    line = '<connect name="ball_2" site1="slider_H_2" site2="platform_H_2"/>'
    assert line in text
    open_loop = tmp_path / "open.xml"
    open_loop.write_text(text.replace(line, ""))
    for command in (["evaluate", "--case", "1"], ["replay", "1"], ["validate", "--cases", "1"]):
        one_line_error(capsys, "--model", str(open_loop), *command, match="no connect closes the loop slider_H_2")


def test_model_and_calibration_go_before_or_after_the_command(capsys, tmp_path):
    from capaman.cli import build_parser

    parse = build_parser().parse_args
    assert (parse(["evaluate", "--case", "1"]).model, parse(["evaluate", "--case", "1"]).calibration) == (
        None,
        "nominal",
    )
    before = parse(["--model", "a.xml", "--calibration", "paper", "evaluate", "--case", "1"])
    assert (before.model, before.calibration) == ("a.xml", "paper")  # not reset by the command's own options
    after = parse(["replay", "1", "--model", "b.xml", "--calibration", "paper"])
    assert (after.model, after.calibration) == ("b.xml", "paper")
    assert parse(["--model", "a.xml", "pareto", "--case", "1", "--model", "b.xml"]).model == "b.xml"  # the later wins
    # and the model given after the command is the one used
    tilted = tmp_path / "tilted.xml"
    tilted.write_text(DEFAULT_MODEL_PATH.read_text().replace('gravity="0 0 -9.81"', 'gravity="0.8 -0.5 -9.7"'))
    outputs = {}
    for argv in (
        ["evaluate", "--case", "3"],
        ["--model", str(tilted), "evaluate", "--case", "3"],
        ["evaluate", "--case", "3", "--model", str(tilted)],
    ):
        code, out, err = run(capsys, *argv)
        assert code == 0, err
        outputs[len(outputs)] = out
    assert outputs[1] == outputs[2] != outputs[0]
    one_line_error(
        capsys, "evaluate", "--case", "1", "--model", str(tmp_path), match=f"model {tmp_path} is a directory"
    )


@pytest.fixture
def no_runs(monkeypatch, tmp_path):
    """Every long run refused (a check that should have stopped the command first, once broken,
    must not start a main job), in a working folder of the test's own."""
    import capaman.reproduce
    import capaman_sim.calibration_report
    import capaman_sim.simulation.dynamic
    import capaman_sim.simulation.replay
    import optimize.pareto
    import optimize.sweep
    import validate.report

    for module, name in [
        (validate.report, "run_validation"),
        (capaman.reproduce, "reproduce"),
        (optimize.sweep, "run_sweep"),
        (optimize.pareto, "pareto_study"),
        (capaman_sim.simulation.replay, "replay_trajectory"),
        (capaman_sim.simulation.dynamic, "dynamic_replay"),
        (capaman_sim.calibration_report, "calibration_report"),
    ]:
        monkeypatch.setattr(module, name, lambda *a, _name=name, **k: pytest.fail(f"{_name} started"))
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--case", "1", "--json", ""],
        ["evaluate", "--trajectory", ""],
        ["--model", "", "evaluate", "--case", "1"],
        ["replay", "1", "--log", ""],
        ["replay", "1", "--video", ""],
        ["replay", "1", "--json", " "],
        ["render", "1", "--video", ""],
        ["optimize", "--case", "1", "--out", ""],
        ["validate", "--out", ""],
        ["pareto", "--case", "1", "--out", ""],
        ["reproduce", "--out", ""],
        ["calibrate", "--json", ""],
    ],
)
def test_an_empty_path_is_refused(capsys, no_runs, argv):
    # before, an empty --log or --video silently wrote nothing, --out "" wrote into the working
    # folder and --json "" ended in a traceback
    one_line_error(capsys, *argv, match="an empty path")


def test_options_that_do_not_apply_are_refused(capsys, tmp_path, no_runs):
    trajectory = tmp_path / "t.json"
    assert run(capsys, "evaluate", "--case", "1", "--samples", "11", "--json", trajectory)[0] == 0
    one_line_error(
        capsys,
        "evaluate",
        "--trajectory",
        str(trajectory),
        "--points",
        "10",
        match="--points sets N_p of a case's initial trajectory",
    )
    one_line_error(capsys, "reproduce", "--cases", "", match="unknown case ''")  # not the paper's five


def test_two_cases_or_trajectories_with_one_key_are_refused_before_any_run(capsys, tmp_path, no_runs):
    """The key names a case's result files and report entries: two with one key would overwrite
    each other (validate then judged only the last, and could exit 0 with a failing one)."""
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "motion.toml").write_text(
            "start_deg = [50.0, 55.0, 50.0]\nend_deg = [120.0, 115.0, 120.0]\nT0 = 0.3\n"
        )
    a, b = tmp_path / "a" / "motion.toml", tmp_path / "b" / "motion.toml"
    both = f"the case file {a} and the case file {b} both have the key 'motion'"
    for command in (
        ["evaluate", "--case"],
        ["optimize", "--method", "timescale", "--out", str(tmp_path), "--case"],
        ["validate", "--cases"],
        ["reproduce", "--out", str(tmp_path), "--cases"],
    ):
        one_line_error(capsys, *command, f"{a},{b}", match=both)
    one_line_error(capsys, "evaluate", "--case", "1,case1", match="case 1 is given twice")
    trajectory = tmp_path / "a" / "x.json"
    assert run(capsys, "evaluate", "--case", "1", "--samples", "11", "--json", trajectory)[0] == 0
    (tmp_path / "b" / "x.json").write_bytes(trajectory.read_bytes())
    named = tmp_path / "case1.json"
    named.write_bytes(trajectory.read_bytes())
    for argv, match in [
        (
            ["--trajectory", trajectory, "--trajectory", tmp_path / "b" / "x.json"],
            f"the trajectory file {trajectory} and the trajectory file {tmp_path / 'b' / 'x.json'} "
            "both have the key 'x'",
        ),
        (["--cases", "1", "--trajectory", named], f"case 1 and the trajectory file {named} both have the key 'case1'"),
        (["--trajectory", trajectory, "--trajectory", trajectory], f"the trajectory file {trajectory} is given twice"),
    ]:
        one_line_error(capsys, "validate", "--out", str(tmp_path / "v"), *map(str, argv), match=match)


def test_the_exit_status_follows_all_passed_not_the_lines_that_name_failures(capsys, monkeypatch):
    """A metric held to a tolerance but missing from the list that names failing metrics (as one
    outside METRIC_LABELS was) still makes the status 1."""
    from capaman.status import EXIT_FIGURE, verdict_status
    from validate import presentation, verdict

    monkeypatch.setattr(presentation, "failure_lines", lambda v: [])  # a display list that misses the figure
    failing = verdict.Verdict({"unlabelled_figure": 2.0, "fine": 0.1}, {"unlabelled_figure": 1.0, "fine": 1.0})
    assert not failing.all_passed
    assert verdict_status("case 1", [verdict.Verdict({"fine": 0.1}, {"fine": 1.0}), failing]) == EXIT_FIGURE
    assert capsys.readouterr().err == "capaman: case 1: figures 'unlabelled_figure' exceed their tolerances\n"
    assert verdict_status("case 1", [verdict.Verdict({"fine": 0.1}, {"fine": 1.0})]) == 0
