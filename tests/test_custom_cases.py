"""Results named by what made them, carrying their case; custom case files in every command;
seeds; sweeps whose results come back to the client."""

import functools
import json
import logging
import os
import threading

import pytest

from capaman_sim.cases import load_case
from cli_run import run
from optimize.methods import run_method

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

CUSTOM = """title = "custom motion"
start_deg = [50.0, 55.0, 50.0]
end_deg = [120.0, 115.0, 120.0]
equal_legs = [[1, 3]]
weights = [0.8, 0.2]
T0 = 0.3
"""


@pytest.fixture
def unnumbered(tmp_path):
    path = tmp_path / "my_motion.toml"
    path.write_text(CUSTOM + "[paper]\nE0 = 600.0\n")  # no number; a [paper] table with only E0
    return path


def test_a_case_file_without_number_optimises_and_its_result_evaluates_and_replays_back(capsys, tmp_path, unnumbered):
    out = tmp_path / "results"
    code, text, err = run(capsys, "optimize", "--case", unnumbered, "--method", "timescale", "--out", out)
    assert code == 0, err
    assert "my_motion  timescale" in text and "Beside the paper" not in text  # only E0: nothing to compare
    result = out / "my_motion_timescale.json"
    document = json.loads(result.read_text())
    assert document["case"] is None and document["case_key"] == "my_motion"
    assert document["case_definition"]["start_deg"] == [50.0, 55.0, 50.0]
    unnumbered.unlink()  # the result alone is enough from here on
    code, text, err = run(capsys, "evaluate", "--trajectory", result)
    assert code == 0 and f"{document['energy']['absolute']:.6g}" in text, err
    code, text, err = run(capsys, "replay", result, "--json", tmp_path / "replay.json")
    assert code == 0, err
    assert json.loads((tmp_path / "replay.json").read_text())["case_key"] == "my_motion"


def test_a_result_of_a_case_file_numbered_7_is_evaluated_and_validated_back(capsys, tmp_path):
    seven = tmp_path / "seven.toml"
    seven.write_text("number = 7\n" + CUSTOM)
    code, _, err = run(capsys, "optimize", "--case", seven, "--method", "timescale", "--out", tmp_path)
    assert code == 0, err
    result = tmp_path / "case7_timescale.json"
    code, text, err = run(capsys, "evaluate", "--trajectory", result)
    assert code == 0 and "unknown case" not in err, err
    code, text, err = run(capsys, "validate", "--trajectory", result, "--no-convergence", "--out", tmp_path / "v")
    assert code == 0, err
    assert (tmp_path / "v" / "case7_timescale_torque.png").is_file()
    # the case's bounds are those of its definition: a result that leaves them is refused
    document = json.loads(result.read_text())
    document["case_definition"]["end_deg"] = [110.0, 110.0, 110.0]
    result.write_text(json.dumps(document))
    code, _, err = run(capsys, "evaluate", "--trajectory", result)
    assert code == 2 and "leaves its range" in err


def test_settings_that_change_the_result_name_its_file(capsys, tmp_path):
    for weights in (("1", "0"), ("0", "1"), ("0.8", "0.2")):
        assert (
            run(capsys, "optimize", "--case", "1", "--method", "timescale", "--weights", *weights, "--out", tmp_path)[0]
            == 0
        )
    assert (
        run(
            capsys,
            "optimize",
            "--case",
            "1",
            "--method",
            "timescale",
            "--energy",
            "copper",
            "--budget",
            "80",
            "--seed",
            "3",
            "--out",
            tmp_path,
        )[0]
        == 0
    )
    names = sorted(p.name for p in tmp_path.glob("*.json"))
    # the case's own weights (0.8 0.2) are its default: the plain name; time scaling is
    # deterministic: no seed in its names
    assert names == [
        "case1_timescale.json",
        "case1_timescale_Ecopper_budget80.json",
        "case1_timescale_w0-1.json",
        "case1_timescale_w1-0.json",
    ]
    assert json.loads((tmp_path / "case1_timescale_w0-1.json").read_text())["weights"] == [0.0, 1.0]


def test_a_custom_case_file_in_validate(capsys, tmp_path, unnumbered):
    code, text, err = run(capsys, "validate", "--cases", unnumbered, "--no-convergence", "--out", tmp_path / "v")
    assert code == 0, err
    assert (
        "my_motion" in (tmp_path / "v" / "report.md").read_text()
        and (tmp_path / "v" / "my_motion_torque.png").is_file()
    )


def test_a_custom_case_file_in_pareto(capsys, tmp_path, unnumbered, monkeypatch):
    import optimize.methods
    import optimize.pareto

    # the front with fewer durations and generations, the weighted optimum with a small budget
    monkeypatch.setattr(
        optimize.pareto,
        "pareto_study",
        functools.partial(optimize.pareto.pareto_study, durations=(0.3, 0.6), nsga_generations=2),
    )
    monkeypatch.setattr(optimize.methods, "run_slsqp", functools.partial(optimize.methods.run_slsqp, budget=300))
    code, text, err = run(capsys, "pareto", "--case", unnumbered, "--out", tmp_path / "p")
    assert code == 0, err
    study = json.loads((tmp_path / "p" / "pareto_my_motion.json").read_text())
    assert study["case_key"] == "my_motion" and not any("paper" in mark for mark in study["marks"])
    assert (tmp_path / "p" / "pareto_my_motion.png").is_file()


def test_a_custom_case_file_in_reproduce(capsys, tmp_path, unnumbered, small_reproduce):
    code, text, err = run(capsys, "reproduce", "--quick", "--cases", unnumbered, "--out", tmp_path / "r")
    assert code == 0, err
    data = json.loads((tmp_path / "r" / "reproduce.json").read_text())
    assert list(data["cases"]) == ["my_motion"] and list(data["fronts"]) == ["my_motion"]
    report = (tmp_path / "r" / "report.md").read_text()
    for link in [
        *data["cases"]["my_motion"]["results"].values(),
        data["cases"]["my_motion"]["log"],
        data["fronts"]["my_motion"]["figure"],
    ]:
        assert f"]({link})" in report and (tmp_path / "r" / link).is_file(), link


@pytest.mark.parametrize(("method", "budget"), [("timescale", 100), ("ga", 400), ("slsqp", 300), ("cmaes", 300)])
def test_the_same_seed_gives_the_same_result_for_every_method(params, cases, method, budget):
    for seed in (0, 2**32 - 1):
        first = run_method(method, params, cases[1], seed=seed, budget=budget)
        again = run_method(method, params, cases[1], seed=seed, budget=budget)
        assert first.objective == again.objective and first.T == again.T, (method, seed)
        assert (first.control_points == again.control_points).all()


def test_cmaes_in_two_threads_at_once_gives_the_sequential_results(params, cases):
    # CMA-ES draws from its own generator: threads running at once give the sequential results
    sequential = {seed: run_method("cmaes", params, cases[0], seed=seed, budget=300).objective for seed in (1, 2)}
    threaded = {}
    workers = [
        threading.Thread(
            target=lambda s=s: threaded.__setitem__(
                s, run_method("cmaes", params, cases[0], seed=s, budget=300).objective
            )
        )
        for s in (1, 2)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    assert threaded == sequential and sequential[1] != sequential[2]


def test_a_sweep_on_a_multi_process_dask_cluster_writes_its_results_at_the_client(tmp_path, monkeypatch):
    from distributed import Client, LocalCluster

    from optimize.sweep import run_sweep

    client_dir, worker_dir = tmp_path / "client", tmp_path / "worker"
    client_dir.mkdir()
    worker_dir.mkdir()
    monkeypatch.chdir(client_dir)
    case = load_case(5)
    jobs = [
        {
            "case": case.source,
            "case_key": case.key,
            "case_definition": case.to_dict(),
            "method": "timescale",
            "budget": 80,
            "out": "results",
        },
        {"case": "1", "method": "timescale", "budget": 80, "out": "results"},
    ]
    inline = [r["objective"] for r in run_sweep([dict(j, out=None) for j in jobs], workers=1)]
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        worker_dashboard_address=None,
        silence_logs=logging.ERROR,
        memory_limit=None,
    ) as cluster:
        with Client(cluster) as client:
            client.run(os.chdir, str(worker_dir))  # the workers' disks stand apart from the client's
            pids = set(client.run(os.getpid).values())
            results = run_sweep(jobs, dask_address=cluster.scheduler_address)
    assert len(pids) == 2 and os.getpid() not in pids
    assert [r["objective"] for r in results] == inline
    assert sorted(p.name for p in (client_dir / "results").iterdir()) == [
        "case1_timescale_budget80.json",
        "case5_timescale_budget80.json",
    ]
    assert not (worker_dir / "results").exists()


@pytest.mark.parametrize(
    "address", ["not an address", "localhost:notaport", "http://127.0.0.1:8786", "tls://127.0.0.1:1"]
)
def test_a_bad_dask_address_is_one_line(capsys, tmp_path, address):
    code, _, err = run(capsys, "optimize", "--case", "1", "--method", "timescale", "--dask", address, "--out", tmp_path)
    assert code == 2 and err.count("\n") == 1 and f"cannot reach the Dask scheduler at {address!r}" in err, err
