"""The calibrated model: derived from models/capaman.xml by MjSpec (gravity alone), the fit of its
effective gravity to the paper's own numbers, ``capaman calibrate``, and ``--calibration paper``
on every command, in results, sweeps and logs."""

import json

import mujoco
import numpy as np
import pytest

from capaman.cli import build_parser, main
from capaman_sim.calibration import (
    CALIBRATIONS,
    Calibration,
    calibrated_model,
    calibrated_parameters,
    fit_gravity,
    initial_energy_at,
    paper_calibration_of,
    with_gravity,
)
from capaman_sim.cases import load_case
from capaman_sim.errors import CapamanError
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model
from capaman_sim.recording.portable_model import load_attached_model, model_differences, portable_mjcf
from cli_run import run
from optimize import SEEDED_METHODS
from optimize.results import result_name

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def paper():
    return calibrated_parameters(None, "paper")


def test_the_calibrated_model_is_the_model_file_with_its_gravity_set_and_nothing_else(model, params, paper):
    calibrated, calibrated_params, record = paper
    # the same file with the gravity written by hand at full precision compiles to the same arrays
    text = DEFAULT_MODEL_PATH.read_text()
    assert text.count('gravity="0 0 -9.81"') == 1
    by_hand = mujoco.MjModel.from_xml_string(text.replace('gravity="0 0 -9.81"', f'gravity="0 0 {-record.gravity!r}"'))
    assert model_differences(calibrated, by_hand) == []
    assert model_differences(calibrated, model) == ["opt.gravity"]
    assert model_differences(calibrated_model(None, "nominal")[0], model) == []
    # the fit's shortcut (the parameters with their gravity replaced) is that model, to the bit
    assert np.array_equal(calibrated_params.gravity, with_gravity(params, record.gravity).gravity)
    case = load_case(2)
    assert initial_energy_at(calibrated_params, case) == initial_energy_at(with_gravity(params, record.gravity), case)
    # and the self-contained form a log or a Dask job carries compiles to it too
    xml, assets = portable_mjcf(DEFAULT_MODEL_PATH, record)
    assert model_differences(calibrated, load_attached_model(xml, assets)) == []


def test_the_fit_reproduces_the_papers_own_ratios(params, cases, paper):
    # per pair the model's E0(0.3 s)/E0(1 s) equals the paper's (root found to 1e-13 in g); the joint
    # g lies between; A/G and E0 of cases 1, 2, 4, 5 then match the paper's (measured: A/G within
    # 0.14 %, E0 within 0.42 % after one unit factor): findings about the paper, held at 1 % and 0.5 %
    fit = fit_gravity(params, cases)
    for (i, j), g in fit["per_pair"].items():
        p = with_gravity(params, g)
        ratio = initial_energy_at(p, cases[i - 1]) / initial_energy_at(p, cases[j - 1])
        assert ratio == pytest.approx(cases[i - 1].paper["E0"] / cases[j - 1].paper["E0"], rel=1e-9)
    assert min(fit["per_pair"].values()) < fit["joint"] < max(fit["per_pair"].values())
    _, calibrated, record = paper
    assert record.gravity == fit["joint"] and record.name == "paper"
    from capaman_sim.calibration_report import e0_table, model_a_over_g, paper_law

    law = paper_law(cases)["pairs"]
    for pair, value in model_a_over_g(calibrated, cases).items():
        assert value == pytest.approx(law[pair]["A_over_G"], rel=0.01)
    for row in e0_table(calibrated, record.unit_factor, cases):
        if row["in_fit"]:
            assert abs(row["residual"]) < 0.005, row
        else:
            assert row["case"] == 3 and row["residual"] < -0.2  # all legs rising: 22.6 % low


def test_a_changed_robot_gets_its_own_fit(params, cases):
    from model_variants import _densities, _tilt_strongly, edited_model

    nominal = paper_calibration_of(params, cases)
    heavy = RobotParameters.from_model(edited_model(_densities))  # steel links, light sliders, plastic platform
    own = paper_calibration_of(heavy, cases)
    assert own.gravity != nominal.gravity and abs(own.unit_factor / nominal.unit_factor - 1) > 0.03
    for (i, j), g in fit_gravity(heavy, cases)["per_pair"].items():  # its own ratios, met exactly
        p = with_gravity(heavy, g)
        assert initial_energy_at(p, cases[i - 1]) / initial_energy_at(p, cases[j - 1]) == pytest.approx(
            cases[i - 1].paper["E0"] / cases[j - 1].paper["E0"], rel=1e-9
        )
    tilted = RobotParameters.from_model(edited_model(_tilt_strongly))
    own = paper_calibration_of(tilted, cases)
    assert abs(own.gravity / nominal.gravity - 1) > 0.01  # a tilted base changes the work against gravity
    direction = tilted.gravity / np.linalg.norm(tilted.gravity)  # and keeps its tilt
    np.testing.assert_allclose(np.array(own.gravity_vector) / own.gravity, direction, rtol=0, atol=1e-15)


def test_calibrate_command_prints_and_writes_the_fit_the_hypotheses_and_case_3s_directions(capsys, tmp_path):
    code, out, err = run(capsys, "calibrate", "--json", tmp_path / "calibration.json")
    assert code == 0, err
    report = json.loads((tmp_path / "calibration.json").read_text())
    assert report["parameter"].startswith("effective gravity") and "one MJCF option" in report["why"]
    assert set(report["fit"]["per_pair"]) == {"1/4", "2/5"} and report["calibration"]["name"] == "paper"
    assert f"{report['fit']['joint']['g_eff']:.5f}" in out and "case 3" in out
    hypotheses = {h["hypothesis"][:3]: h for h in report["unit_hypotheses"]}
    weight_as_mass = hypotheses["(a)"]
    assert weight_as_mass["excluded"] and any(r.startswith("A/G") for r in weight_as_mass["excluded_by"])
    assert abs(weight_as_mass["E0_residual"]["1"]) < 0.05  # it gets the magnitude, not the ratios
    assert [h["excluded"] for h in report["unit_hypotheses"]] == [True] * (len(hypotheses) - 1) + [False]
    directions = report["case3_directions"]
    assert len({tuple(d["directions"]) for d in directions}) == 8
    for d in directions:  # the time reverse of a motion does the same absolute work
        reverse = next(r for r in directions if r["start_deg"] == d["end_deg"] and r["end_deg"] == d["start_deg"])
        assert reverse["E0_model"] == pytest.approx(d["E0_model"], rel=1e-12)
    best = [d for d in directions if d["best"]]
    assert len(best) == 2 and {d["case_file"] for d in best} == {"case3_fitted.toml", None}
    literal = next(d for d in directions if d["case_file"] == "case3.toml")
    assert literal["directions"] == ["up"] * 3 and literal["residual"] < -0.2
    fitted = load_case("case3_fitted")
    _, calibrated, _ = calibrated_parameters(None, "paper")
    assert initial_energy_at(calibrated, fitted) == pytest.approx(best[0]["E0_model"], rel=1e-12)
    assert fitted.number is None and fitted.key == "case3_fitted" and fitted.paper == load_case(3).paper
    code, _, err = run(capsys, "--calibration", "paper", "calibrate")
    assert code == 2 and "drop --calibration" in err


# the smallest budget every method takes (the GA's one generation of 200): these runs prove what a
# calibrated result records and names, not how good it is
BUDGET = 200
# the tests of one set of calibrated runs share it on one pytest-xdist worker (tests/conftest.py)
CALIBRATED_RUNS = pytest.mark.xdist_group("calibrated runs")


@pytest.fixture(scope="module")
def calibrated_runs(tmp_path_factory):
    """``capaman --calibration paper optimize --case all --method all --budget 200``: its folder."""
    out = tmp_path_factory.mktemp("calibrated") / "results"
    argv = ["--calibration", "paper", "optimize", "--case", "all", "--method", "all", "--budget", str(BUDGET)]
    assert main([*argv, "--out", str(out)]) == 0
    return out


@CALIBRATED_RUNS
def test_every_method_on_every_case_records_the_calibration_and_names_its_file(calibrated_runs, paper):
    _, calibrated, record = paper
    out = calibrated_runs
    files = sorted(p.name for p in out.iterdir())
    assert len(files) == 20 and all(
        name.endswith("_calpaper_seed0.json" if name.split("_")[1] in SEEDED_METHODS else "_calpaper.json")
        for name in files
    ), files
    for name in files:
        document = json.loads((out / name).read_text())
        assert document["settings"]["calibration"] == record.to_json()
        case = load_case(document["case"])
        # E0 on the optimisers' grid, where the fit computes it (the result's own E0 is on its check grid)
        assert document["search"]["E0"] == pytest.approx(initial_energy_at(calibrated, case), rel=1e-12)


@CALIBRATED_RUNS
def test_a_calibrated_result_evaluates_validates_and_renders_on_the_calibrated_model(
    capsys, tmp_path, paper, calibrated_runs
):
    _, _, record = paper
    result = calibrated_runs / f"case2_slsqp_budget{BUDGET}_calpaper.json"
    code, text, err = run(
        capsys, "--calibration", "paper", "evaluate", "--trajectory", result, "--json", tmp_path / "e.json"
    )
    assert code == 0 and "warning" not in err and "calibration paper" in text
    evaluated = json.loads((tmp_path / "e.json").read_text())
    assert evaluated["energy"]["absolute"] == pytest.approx(
        json.loads(result.read_text())["energy"]["absolute"], rel=1e-12
    )
    code, text, err = run(capsys, "evaluate", "--trajectory", result)  # the nominal model: said on stderr
    assert code == 0 and "was made with --calibration paper" in err

    code, text, err = run(
        capsys,
        "--calibration",
        "paper",
        "validate",
        "--trajectory",
        result,
        "--no-convergence",
        "--out",
        tmp_path / "v",
    )
    assert code == 0, err
    validation = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert validation["calibration"] == record.to_json()
    assert "Model calibration: **paper**" in (tmp_path / "v" / "report.md").read_text()
    code, text, err = run(capsys, "--calibration", "paper", "render", result, "--video", tmp_path / "still.png")
    assert code == 0 and (tmp_path / "still.png").is_file(), err


def test_pareto_runs_on_the_calibrated_model_and_records_it(capsys, tmp_path, paper, monkeypatch):
    import functools

    import optimize.pareto

    _, _, record = paper
    monkeypatch.setattr(
        optimize.pareto,
        "pareto_study",
        functools.partial(optimize.pareto.pareto_study, durations=(0.3, 0.6), nsga_generations=2),
    )
    code, text, err = run(
        capsys, "--calibration", "paper", "pareto", "--case", "1", "--budget", "300", "--out", tmp_path / "p"
    )
    assert code == 0, err
    study = json.loads((tmp_path / "p" / "pareto_case1_budget300_calpaper.json").read_text())
    assert study["calibration"] == record.to_json()
    assert study["our_optimum"]["settings"]["calibration"] == record.to_json()


def test_a_calibrated_log_resimulates_exactly_on_the_calibrated_model(capsys, tmp_path, paper):
    from capaman_sim.recording.playback import model_from_log, open_replay_log

    _, _, record = paper
    log = tmp_path / "calibrated.mcap"
    code, text, err = run(capsys, "--calibration", "paper", "replay", "1", "--log", log)
    assert code == 0, err
    recorded = open_replay_log(log)
    assert recorded.metadata["capaman"]["calibration"] == "paper"
    assert float(recorded.metadata["capaman"]["calibration_gravity"]) == record.gravity
    assert tuple(model_from_log(recorded).opt.gravity) == record.gravity_vector
    code, text, err = run(capsys, "play", log, "--resimulate")
    assert code == 0, err
    assert (
        "calibration paper" in text and "max |qpos difference| = 0.000e+00, max |qvel difference| = 0.000e+00" in text
    )


def test_a_job_applies_its_recorded_calibration_without_fitting_again(params, cases):
    from optimize.sweep import run_job

    recorded = Calibration("paper", 2.0, (0.0, 0.0, -2.0), 1.0)  # not what the fit gives: applied as recorded
    document = run_job({"case": "1", "method": "timescale", "calibration": recorded.to_json()})
    assert document["settings"]["calibration"] == recorded.to_json()
    assert document["search"]["E0"] == pytest.approx(initial_energy_at(with_gravity(params, 2.0), cases[0]), rel=1e-12)


def test_result_names_and_records(cases):
    assert result_name(cases[0], "ga", 0, {"calibration": "nominal"}) == "case1_ga_seed0.json"
    assert result_name(cases[0], "ga", 0, {"calibration": "paper"}) == "case1_ga_calpaper_seed0.json"
    assert (
        result_name(cases[0], "ga", 3, {"rest": "accel", "calibration": {"name": "paper"}})
        == "case1_ga_restaccel_calpaper_seed3.json"
    )
    assert result_name(cases[0], "slsqp", 3, {"calibration": "paper"}) == "case1_slsqp_calpaper.json"  # deterministic
    record = Calibration("paper", 1.5, (0.0, 0.0, -1.5), 900.0)
    assert Calibration.from_json(json.loads(json.dumps(record.to_json()))) == record
    for bad in (
        {"name": "moon", "gravity": 1.6, "gravity_vector": [0, 0, -1.6]},
        {"name": "paper"},
        {"name": "paper", "gravity": "nan", "gravity_vector": [0, 0, -1]},
    ):
        with pytest.raises(CapamanError):
            Calibration.from_json(bad)
    with pytest.raises(CapamanError, match="unknown calibration 'moon'"):
        calibrated_model(None, "moon")
    choices = next(a for a in build_parser()._actions if a.dest == "calibration").choices
    assert tuple(choices) == CALIBRATIONS
    assert RobotParameters.from_model(load_model()).gravity[2] == -9.81  # the file itself is untouched
