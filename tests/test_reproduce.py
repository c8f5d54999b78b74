"""End to end: ``capaman reproduce --quick`` and everything it writes."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from capaman.cli import main
from capaman_sim.calibration import calibrated_parameters
from capaman_sim.cases import all_cases, load_case
from capaman_sim.recording.log_format import STEP_TOPICS, TOPICS
from optimize import SEEDED_METHODS
from optimize.methods import run_method
from small_budgets import SMALL_REPRODUCE_SLSQP_CONVERGED, small_quick

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


# the tests of the one run below share it: under pytest-xdist (pyproject.toml) they go to one worker
# together, the run first (the largest group), while the other worker takes the rest of the suite
ONE_RUN = pytest.mark.xdist_group("reproduce")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """``capaman reproduce --quick`` on the smallest budgets that run every stage
    with SLSQP's converged (:data:`small_budgets.SMALL_REPRODUCE_SLSQP_CONVERGED`): what it writes,
    links and judges. What CMA-ES and the GA reach on the quick run's own budgets is tested run by
    run below."""
    out = tmp_path_factory.mktemp("reproduce")
    with small_quick(SMALL_REPRODUCE_SLSQP_CONVERGED):
        assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "reproduce.json").read_text())


@ONE_RUN
def test_report_compares_with_the_paper_and_links_every_file(reproduced):
    out, data = reproduced
    report = (out / "report.md").read_text()
    assert "Beside the paper" in report and "684.65" in report  # the paper's case 1 E0
    assert "All validation figures of the validated optima within tolerance" in report and data["all_passed"]
    for n in "12345":
        case = data["cases"][f"case{n}"]
        for link in [case["log"], case["video"], *case["figures"].values(), *case["results"].values()]:
            assert f"]({link})" in report and (out / link).is_file(), link
    for case in data["paper_calibration"]["cases"].values():  # the calibrated table's results too
        for link in case["results"].values():
            assert f"]({link})" in report and (out / link).is_file(), link
    assert "ten times finer" in report and all(data["bounds_on_finer_grid"].values())
    assert "pareto_case1.png" in report and (out / "figures" / "pareto_case1.png").is_file()
    assert '"mujoco"' in report  # settings and versions


@ONE_RUN
def test_report_shows_every_figure_inline_and_names_no_path_of_this_machine(reproduced):
    out, data = reproduced
    report = (out / "report.md").read_text()
    inline = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    expected = [f for c in data["cases"].values() for f in c["figures"].values()] + [
        f["figure"] for f in data["fronts"].values()
    ]
    assert sorted(inline) == sorted(expected) and len(inline) >= 10  # 5 x (angles, path, torque) + 3 fronts
    for figure in inline:
        assert (out / figure).is_file() and (out / figure).with_suffix(".svg").is_file(), figure
    for machine_path in (str(out), str(out.resolve()), str(Path(__file__).resolve().parent.parent), str(Path.home())):
        assert machine_path not in report
    assert "rerun on the model `models/capaman.xml`" in report and data["settings"]["model"] == "models/capaman.xml"
    # every measured time is next to what it depends on: the machine's CPUs, model and load
    timings = report[report.index("## Timings") :]
    machine = data["machine"]
    assert f"{machine['logical_cpus']} logical CPUs" in timings and machine["cpu_model"] in timings
    assert "load average" in timings and "Whole run:" in timings
    assert "Wall times (s) measured on" in report[: report.index("## Cross-validation")]


@ONE_RUN
def test_every_optimum_passes_every_figure_at_the_models_timestep(reproduced):
    # no refinement: each verdict is taken at the model's 0.5 ms; the rest-accel optima pass the
    # feedback-alone figure over the whole motion at 1 %, with no start window at all
    out, data = reproduced
    for case in data["cases"].values():
        for validation in (case["validation"], case["rest_accel"]["validation"]):
            assert validation["all_passed"] and validation["figures"]["timestep"] == 0.0005
        rest = case["rest_accel"]["validation"]["figures"]
        assert rest["start_window"] == 0.0 and rest["feedback_rms_rel_whole_motion"] <= 1e-2
        assert case["validation"]["figures"]["start_window"] > 0.01  # the paper-faithful optima start with a step
        rest_file = json.loads((out / case["rest_accel"]["results"][case["rest_accel"]["best_method"]]).read_text())
        assert rest_file["rest"] == "accel"
    assert "Zero end accelerations (`--rest accel`)" in (out / "report.md").read_text()


@ONE_RUN
def test_the_validated_optimum_is_the_best_of_every_method_and_basis_and_within_the_limits(reproduced):
    # the optimum replayed is the lowest f on the check grid among all the runs of a case (SLSQP's
    # N_p = 80 optimum among them), each run under the robot's limits; its verdict decides the exit
    # status (all passed above), and the separate "full resolution" table is gone
    out, data = reproduced
    report = (out / "report.md").read_text()
    for key, case in data["cases"].items():
        f = case["objective"]
        assert f[case["best_method"]] == min(f.values()), key
        document = json.loads((out / case["results"][case["best_method"]]).read_text())
        limits = document["settings"]["limits"]
        assert limits["mode"] == "model" and limits["max_accel_rad_s2"] is not None
        assert case["peak_acceleration"] <= limits["max_accel_rad_s2"] * (1 + 1e-9), key
        free = case["without_limits"]  # the paper's problem, no limits: never worse in f
        assert free["objective"] <= f[case["best_method"]] + 1e-9, key
        free_document = json.loads((out / free["result"]).read_text())
        assert free_document["settings"]["limits"]["mode"] == "none" and free["result"].endswith("_limnone.json")
    assert "full resolution" not in report.lower() and "What the robot's limits cost" in report
    validations = [row["validation"] for row in data["cases"].values()]
    validations += [row["validation"] for row in data["paper_calibration"]["cases"].values()]
    validations += [case["rest_accel"]["validation"] for case in data["cases"].values()]
    failing = sum(not ok for v in validations for ok in v["passed"].values())
    assert report.count("**✗**") == failing


@ONE_RUN
def test_better_optimisers_beat_the_ga_and_the_time_scaling_in_every_case(reproduced):
    _, data = reproduced
    for case in data["cases"].values():
        f = case["objective"]
        assert min(f["slsqp"], f["cmaes"]) < min(f["ga"], f["timescale"])


@ONE_RUN
def test_logs_have_every_topic_per_step_and_both_attachments(reproduced):
    out, data = reproduced
    for _n, case in data["cases"].items():
        with (out / case["log"]).open("rb") as stream:
            reader = make_reader(stream, validate_crcs=True)
            summary = reader.get_summary()
            counts = {summary.channels[i].topic: c for i, c in summary.statistics.channel_message_counts.items()}
            # the static scene comes again with every /tf, so a viewer that clears it gets it back
            assert set(counts) == set(TOPICS) and len({counts[t] for t in STEP_TOPICS}) == 1
            assert counts["/scene"] == counts["/tf"] > 1
            steps = counts["/capaman/state"]
            assert steps == int(np.floor(case["T"] / 0.0005 + 1e-9)) + 1
            assert {a.name for a in reader.iter_attachments()} == {"capaman.xml", "trajectory.json"}


@ONE_RUN
def test_videos_have_the_expected_frames(reproduced):
    import imageio.v3 as iio

    out, data = reproduced
    for case in data["cases"].values():
        frames = np.stack(list(iio.imiter(out / case["video"])))
        assert len(frames) == case["video_frames"] and case["video_fps"] == 30
        assert case["T"] / case["video_speed"] >= 3.0 - 1e-9 and len(frames) / 30 >= 3.0 + 1.0  # and two holds
        assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.1


@ONE_RUN
def test_the_papers_table_on_the_calibrated_model(reproduced):
    # the calibration reproduces the paper's durations by time scaling alone (cases 1, 2, 4, 5;
    # measured within 0.009 s; time scaling has no budget); the table shows each run's f beside the
    # paper's, eq. 13 at the paper's own optimum, and says where the better optimisers beat it (on
    # the quick run's own budgets they do on every case: the test after this one)
    out, data = reproduced
    table = data["paper_calibration"]
    rows = table["cases"]
    assert table["calibration"]["name"] == "paper" and data["settings"]["calibration"]["name"] == "nominal"
    assert list(rows) == ["case1", "case2", "case3", "case3_fitted", "case4", "case5"]
    for key in ("case1", "case2", "case4", "case5"):
        assert abs(rows[key]["methods"]["timescale"]["T"] - rows[key]["paper"]["T"]) <= 0.02, key
    for key, row in rows.items():
        p, case = row["paper"], load_case(key)
        (k1, k2), T0 = case.weights, case.T0
        assert p["f"] == pytest.approx(k1 * (1 + p["dE"]) + k2 * p["T"] / T0, rel=1e-12), key
        # SLSQP on the quick run's own budget here (small_budgets.py); CMA-ES on its own: the next test
        assert row["methods"]["slsqp"]["f"] < p["f"] and table["better_below_paper_f"][key], key
        assert len(row["ga_initial"]["f"]) == 1  # the GA seeded with the initial trajectory, seed 0
        assert row["validation"]["all_passed"]
        for method, link in row["results"].items():
            document = json.loads((out / link).read_text())
            ending = "_calpaper_limnone_seed0.json" if method in SEEDED_METHODS else "_calpaper_limnone.json"
            assert link.endswith(ending) and document["settings"]["calibration"] == table["calibration"]
            assert document["objective"] == row["methods"][method]["f"]
            assert document["settings"]["limits"]["mode"] == "none"  # the calibrated table: the paper's problem
    report = (out / "report.md").read_text()
    section = report[report.index("## The paper's table on a model calibrated") : report.index("## Cross-validation")]
    for words in (
        "A/G",
        "floor",
        "jointly **",
        "unit factor",
        "The unit hypothesis",
        "excluded",
        "implied by its own A and G",
        "did not reach plain time scaling",
        "case3_fitted",
        "Pinocchio",
    ):
        assert words in section, words
    assert f"{table['calibration']['gravity']:.5f} m/s^2" in section


@pytest.mark.parametrize("key", ["case1", "case2", "case3", "case3_fitted", "case4", "case5"])
def test_the_quick_runs_cmaes_beats_the_papers_f_on_the_calibrated_model_and_its_seeded_ga_moves(key):
    # the quick run's own budgets, run by run as its calibrated table runs them (the paper's
    # problem, seed 0; where a run goes changes nothing: the worker-pool test below): CMA-ES beats
    # the paper's f on every case at its 3,000 evaluations (at 800 it does not on case 3; SLSQP, on
    # the quick run's budget in the run above, does too), and GAOT's 200 x 200 with the initial
    # trajectory seeded moves off it (from GAOT's uniform start it ends at f 4.9-11.8:
    # docs/calibration.md)
    from capaman.calibrated_table import paper_table_cases
    from capaman.reproduce import QUICK
    from capaman.run_data import PAPER_PROBLEM

    case = next(c for c in paper_table_cases(all_cases()) if c.key == key)
    _, paper, record = calibrated_parameters(None, "paper")
    p, (k1, k2) = case.paper_optimum, case.weights
    paper_f = k1 * p["E_opt"] / p["E0"] + k2 * p["T_opt"] / case.T0  # eq. 13 at the paper's own optimum
    budgets = QUICK["budgets"]
    cmaes = run_method("cmaes", paper, case, seed=0, budget=budgets["cmaes"], calibration=record, limits=PAPER_PROBLEM)
    assert cmaes.objective < paper_f, (cmaes.objective, paper_f)
    seeded = run_method("ga", paper, case, seed=0, budget=budgets["ga"], seeding="initial", limits=PAPER_PROBLEM)
    assert seeded.objective < 0.99


def test_a_run_on_the_worker_pool_is_the_run_in_process(params, cases):
    # reproduce starts its GA, CMA-ES and time-scaling runs on spawned workers: where a seeded
    # run goes must change nothing in its result
    from capaman.pool import Ahead
    from optimize.methods import run_method

    jobs = {("ga",): ("ga", 400), ("cmaes",): ("cmaes", 300), ("timescale",): ("timescale", None)}
    ahead = Ahead(2)
    try:
        for key, (method, budget) in jobs.items():
            ahead.run(key, method, params, cases[1], seed=3, budget=budget)
        for key, (method, budget) in jobs.items():
            pooled, here = ahead.result(key), run_method(method, params, cases[1], seed=3, budget=budget)
            assert pooled.objective == here.objective and (pooled.control_points == here.control_points).all()
    finally:
        ahead.close()


@ONE_RUN
def test_the_report_opens_with_one_summary_screen(reproduced):
    """Before any table: per case its best optimum, f beside the paper's, its replay's verdict and
    the links to its log, video and result; the viewer screenshot's place is named."""
    out, data = reproduced
    report = (out / "report.md").read_text()
    summary = report[report.index("## Summary") : report.index("## Optimisation")]
    assert report.index("## Summary") < report.index("```")  # the first screen, before any table
    paper = data["paper_calibration"]["cases"]
    for key, case in data["cases"].items():
        row = next(line for line in summary.splitlines() if line.startswith(f"| {case['name']} |"))
        assert f"{case['objective'][case['best_method']]:.5f}" in row and case["best_method"] in row
        if key in paper:
            assert f"{paper[key]['paper']['f']:.5f}" in row
        assert ("all figures within tolerance" in row) == case["validation"]["all_passed"]
        for link in (case["log"], case["video"], case["results"][case["best_method"]]):
            assert f"]({link})" in row and (out / link).is_file(), link
    assert "scripts/viewer_check.py" in summary and "viewer/case1_3_played.png" in summary
