"""Bounded work from any input: every number that sizes work is checked against its limit (one
table, stated in docs/limits.md) before anything is allocated, in one line."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.errors import CapamanError
from capaman_sim.limits import LIMITS, LimitError, check_limit, check_steps, limit_text
from capaman_sim.trajectory import CubicBSplineTrajectory, basis_matrix

ROOT = Path(__file__).resolve().parent.parent


def test_the_docs_state_every_limit_with_its_range_and_reason():
    page = (ROOT / "docs" / "limits.md").read_text()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `([A-Za-z_]+)` \| ([^|]+) \|", page, re.MULTILINE)}
    for name, limit in LIMITS.items():
        assert name in rows, f"docs/limits.md lacks the limit {name}"
        assert rows[name].strip() == limit_text(name), (name, rows[name])
        assert limit.reason.split(";")[0][:40] in page, name


@pytest.mark.parametrize(
    "argv,match",
    [
        (["evaluate", "--case", "1", "--T", "1e9"], "--T: 1e9 is outside the limit 0.001..30 s"),
        (["evaluate", "--case", "1", "--samples", "100000000"], "--samples: 100000000 is outside the limit 2..20,001"),
        (["evaluate", "--case", "1", "--points", "100000"], "--points: 100000 is outside the limit 4..500"),
        (["replay", "1", "--fps", "1e9", "--video", "x.mp4"], "--fps: 1e9 is outside the limit 1..240 frames/s"),
        (["replay", "1", "--dt", "1e-9"], "--dt: 1e-9 is outside the limit 1e-05..0.002 s"),
        (
            ["replay", "1", "--dt", "1.0"],
            "--dt: 1.0 is outside the limit 1e-05..0.002 s (a longer step makes the crank servos unstable",
        ),
        (["replay", "1", "--T", "1e4"], "--T: 1e4 is outside the limit 0.001..30 s"),
        (["replay", "1", "--T", "nan"], "--T: nan is outside the limit"),
        (["optimize", "--case", "1", "--budget", "3000000"], "--budget: 3000000 is outside the limit 1..2,000,000"),
        (["optimize", "--case", "1", "--seed", "-1"], "--seed: -1 is outside the limit 0..4,294,967,295"),
        (["optimize", "--case", "1", "--seed", str(2**32)], "--seed: 4294967296 is outside the limit 0..4,294,967,295"),
        (["optimize", "--case", "1", "--workers", "100000"], "--workers: 100000 is outside the limit 1..256"),
        (["pareto", "--case", "1", "--seed", "-1"], "--seed: -1 is outside the limit"),
        (["play", "x.mcap", "--fps", "0"], "--fps: 0 is outside the limit 1..240"),
        (
            ["replay", "1", "--video", "x.png", "--speed", "inf"],
            "--speed: inf is outside the limit 0.001..1000 x real time",
        ),
        (["play", "x.mcap", "--video", "x.png", "--speed", "1e-9"], "--speed: 1e-9 is outside the limit 0.001..1000"),
        (
            ["optimize", "--case", "1", "--weights", "1e308", "1e308"],
            "--weights: 1e308 is outside the limit 0..1,000,000",
        ),
        (["optimize", "--case", "1", "--weights", "-1", "1"], "--weights: -1 is outside the limit 0..1,000,000"),
        (["replay", "1", "--video", "x.png", "--size", "10x640"], "--size: 10x640 is outside the limit 16..4096 px"),
    ],
)
def test_command_line_numbers_beyond_their_limits_are_one_line(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("capaman: error: ") and match in err, err


def test_the_library_entry_points_refuse_before_allocating(model, params, cases):
    from capaman_sim.simulation.dynamic import dynamic_replay
    from capaman_sim.simulation.replay import replay_trajectory
    from capaman_sim.simulation.settings import ReplaySettings

    with pytest.raises(LimitError, match="duration T = 1e\\+09 is outside the limit 0.001..30 s"):
        CubicBSplineTrajectory(np.zeros((3, 10)), 1e9)
    with pytest.raises(LimitError, match="N_p = 100,000 is outside the limit 4..500"):
        cases[0].initial_trajectory(n_points=100_000)
    trajectory = cases[0].initial_trajectory()
    with pytest.raises(LimitError, match="time samples = 100,000,000 is outside the limit 2..20,001"):
        trajectory.sample(100_000_000)
    with pytest.raises(CapamanError, match="needs 10,000,500 basis values, more than the limit 1..10,000,000"):
        basis_matrix(498, 20_001, 0)
    with pytest.raises(LimitError, match="the timestep = 1e-09 is outside the limit 1e-05..0.002 s"):
        dynamic_replay(model, params, trajectory, settings=ReplaySettings(timestep=1e-9))
    with pytest.raises(LimitError, match="the settling time = 1e\\+09 is outside the limit 0..1 s"):
        dynamic_replay(model, params, trajectory, settings=ReplaySettings(settle=1e9))
    with pytest.raises(LimitError, match="= 300,801 steps, more than the limit of 200,000"):
        replay_trajectory(model, params, trajectory.with_duration(30.0), ReplaySettings(timestep=1e-4, settle=0.08))
    with pytest.raises(LimitError, match="the timestep = 1 is outside"):
        ReplaySettings(timestep=1.0).resolved(model)


def test_the_renderer_and_the_optimisers_refuse_before_working(model, params, cases, tmp_path):
    from capaman_sim.recording.rendering import frame_indices, render_states
    from optimize.methods import run_method

    for speed, match in (
        (float("inf"), "the speed = inf is not a finite number"),
        (1e-9, "the speed = 1e-09 is outside the limit 0.001..1000 x real time"),
    ):
        with pytest.raises(LimitError, match=match):
            render_states(
                model, np.linspace(0.0, 0.3, 4), np.tile(model.qpos0, (4, 1)), tmp_path / "x.png", speed=speed
            )

    with pytest.raises(LimitError, match="its frame count = 24,001 is outside the limit 1..10,000"):
        frame_indices(np.linspace(0.0, 100.0, 11), 240.0)  # a crafted log's times may span anything
    with pytest.raises(LimitError, match="its frame count = 1,000,000,001 is outside the limit 1..10,000"):
        frame_indices(np.linspace(0.0, 1.0, 11), 1e9)
    for method in ("timescale", "ga", "slsqp", "cmaes"):
        for seed in (-1, 2**32, 2**64, 1.5, "3"):
            with pytest.raises(CapamanError, match="seed"):
                run_method(method, params, cases[0], seed=seed, budget=10)
        with pytest.raises(LimitError, match="the budget = 3,000,000 is outside the limit 1..2,000,000"):
            run_method(method, params, cases[0], budget=3_000_000)


def test_check_limit_works_for_any_number():
    assert check_limit("seed", np.int64(7)) == 7 and check_limit("T", np.float32(0.5)) == 0.5
    with pytest.raises(LimitError, match="is not a finite number"):
        check_limit("T", float("inf"))
    with pytest.raises(LimitError, match="is not a number"):
        check_limit("T", "1")
    with pytest.raises(LimitError, match="seed = an integer of 401 digits is outside"):
        check_limit("seed", 10**400)
    assert check_steps(1.0, 0.0005, 0.2) == 2401


@pytest.mark.parametrize(
    "content,match",
    [
        (
            {"T": 0.5, "control_points": [[[0.9] * 12] * 3] * 2},
            "must be 3 lists of N_p + 2 angles, got shape (2, 3, 12)",
        ),
        ({"T": 0.5, "control_points": [[0.9] * 12] * 3, "settings": [1, 2]}, "'settings' must be a JSON object"),
        ([1, 2, 3], "is not a JSON object"),
        ('{"T": NaN, "control_points": []}', "NaN is not a finite number"),
        ("[" * 100_000, "nested too deeply"),
        ('{"T": 1' + "0" * 5000 + "}", "is not valid JSON"),
        ({"T": 1e9, "control_points": [[0.9] * 12] * 3}, "duration T = 1e+09 is outside the limit 0.001..30 s"),
        ({"T": 0.5, "control_points": [[0.9] * 12] * 3, "case": [1]}, "'case' must be a case number or name"),
        ({"T": 0.5, "control_points": [[0.9] * 12] * 3, "case_definition": {"T0": 1}}, "missing key 'start_deg'"),
        # numbers only: "0.3" and true are not durations, nor strings and booleans angles
        ({"T": "0.3", "control_points": [[0.9] * 12] * 3}, "'T' must be a number of seconds, got '0.3'"),
        ({"T": True, "control_points": [[0.9] * 12] * 3}, "'T' must be a number of seconds, got True"),
        (
            {"T": 0.5, "control_points": [["0.9"] * 12] * 3},
            "'control_points' must be 3 lists of numbers (rad), got '0.9'",
        ),
        (
            {"T": 0.5, "control_points": [[0.9] * 11 + [True]] * 3},
            "'control_points' must be 3 lists of numbers (rad), got True",
        ),
        ({"T": 0.5, "control_points": [[0.9] * 11 + [None]] * 3}, "got 'null' among them"),
        # the grid a result's energies were computed on, which evaluate reuses
        *[
            (
                {"T": 0.5, "control_points": [[0.9] * 12] * 3, "settings": {"samples": bad}},
                "settings.samples (the grid its energies were computed on) "
                "must be an integer within 2..20,001 samples, "
                f"got {bad!r}",
            )
            for bad in ("abc", [3], 0, 2.7, True, 10**6)
        ],
    ],
)
def test_crafted_trajectory_files_are_one_line(capsys, tmp_path, content, match):
    path = tmp_path / "crafted.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    for command in (["evaluate", "--trajectory", str(path)], ["replay", str(path)]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("capaman: error: ") and match in err, err


def test_input_files_beyond_the_size_limit_are_refused_unread(capsys, tmp_path):
    path = tmp_path / "huge.json"
    with path.open("wb") as handle:
        handle.truncate((64 << 20) + 1)  # sparse: nothing to read is ever read
    assert main(["evaluate", "--trajectory", str(path)]) == 2
    assert "its size = 67,108,865 is outside the limit 0..67,108,864 bytes" in capsys.readouterr().err
