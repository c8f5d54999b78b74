"""Hostile inputs, second round (issue 21): every failure is one line and exit 2, whatever
raised it (the OS, tomllib, MuJoCo, the process pool, Dask), nothing a file holds reaches the
terminal with its control characters, case files parse within a second at their limit, a Dask
sweep never hangs, and a main-job folder always holds one whole run. Every crafted file is made
here."""

import json
import os
import re
import shutil
import subprocess
import sys
import time
import warnings
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from types import SimpleNamespace

import pytest

from capaman_sim.cases import CASE_DIR
from capaman_sim.errors import CapamanError
from capaman_sim.fileio import staged_folder
from cli_run import one_line_error, run

ROOT = Path(__file__).resolve().parent.parent
CASE1 = (CASE_DIR / "case1.toml").read_text()


def custom_case(tmp_path, text: str, name: str = "hostile.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--case", "1", "--samples", "11", "--json", "{long}.json"],
        ["evaluate", "--case", "{long}.toml"],
        ["evaluate", "--case", "1", "--model", "{long}.xml"],
        ["replay", "3", "--T", "0.1", "--log", "{long}.mcap"],
        ["optimize", "--case", "1", "--method", "timescale", "--out", "{long}"],
    ],
)
def test_a_path_component_of_300_bytes_is_one_line_naming_it(tmp_path, capsys, argv):
    long = tmp_path / ("x" * 300)
    argv = [a.format(long=long) for a in argv]
    err = one_line_error(capsys, *argv)
    assert err.endswith(": File name too long\n") and str(long) in err, err


def test_a_newline_or_escape_in_an_output_path_is_one_line_escaped(tmp_path, capsys):
    err = one_line_error(capsys, "evaluate", "--case", "1", "--json", tmp_path / "a\nb\x1b[31m" / "x.json")
    assert "a\\nb\\x1b[31m" in err and "\x1b" not in err


def test_a_case_title_with_control_characters_is_refused_escaped(tmp_path, capsys):
    path = custom_case(
        tmp_path, CASE1.replace("number = 1", "number = 7").replace('title = "', 'title = "\\u001b]0;pwned\\u0007')
    )
    err = one_line_error(capsys, "evaluate", "--case", path, match="'title' must be printable text")
    assert "\x1b" not in err and "\\x1b]0;pwned\\x07" in err


def test_deeply_nested_toml_and_huge_numbers_are_located_by_file_and_field(tmp_path, capsys):
    deep = custom_case(tmp_path, "[a]\nx = " + "[" * 5000 + "]" * 5000 + "\n", "deep.toml")
    one_line_error(capsys, "evaluate", "--case", deep, match=f"case file {deep} is not valid TOML: it nests too deeply")
    big = custom_case(tmp_path, CASE1.replace("T0 =", "T0 = 1" + "0" * 400 + "\n#"), "big.toml")
    one_line_error(capsys, "evaluate", "--case", big, match=f"case file {big}: 'T0' must be a positive duration")
    angle = custom_case(tmp_path, CASE1.replace("start_deg = [", "start_deg = [1" + "0" * 400 + ", "), "angle.toml")
    one_line_error(capsys, "evaluate", "--case", angle, match="'start_deg' must be a list of 3 angles")


def test_huge_control_points_are_refused_naming_the_file_with_no_numpy_warning(tmp_path, capsys):
    good = tmp_path / "t.json"
    assert run(capsys, "evaluate", "--case", "1", "--samples", "11", "--json", good)[0] == 0
    document = json.loads(good.read_text())
    for label, value in (("int", 10**400), ("float", 1e308)):
        document["control_points"][0][3] = value
        path = tmp_path / f"{label}.json"
        path.write_text(json.dumps(document))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a numpy overflow warning fails the test
            one_line_error(
                capsys,
                "evaluate",
                "--trajectory",
                path,
                match=f"trajectory file {path}: 'control_points' holds a number beyond +-100 rad",
            )


def test_a_case_file_above_its_limit_is_refused_before_parsing(tmp_path, capsys):
    path = custom_case(tmp_path, CASE1 + "# " + "x" * (300 << 10) + "\n")
    start = time.process_time()
    one_line_error(capsys, "evaluate", "--case", path, match="its size = 307,842 is outside the limit 0..262,144 bytes")
    assert time.process_time() - start < 5  # generous: the refusal reads only the size


@pytest.mark.parametrize("name", ["f_%300d.png", "f_%2000000000d.png", "f_%s.png", "f_%d_%d.png"])
def test_a_video_pattern_is_refused_before_any_name_is_built(tmp_path, capsys, name):
    one_line_error(capsys, "render", "1", "--video", tmp_path / name, match="a numbered PNG pattern takes one integer")


@pytest.mark.parametrize("name", ["f_%300d.png", "f_%d_%d.png", "f_%s.png"])
def test_the_renderer_refuses_the_video_patterns_the_command_refuses(tmp_path, name):
    """One rule for a video path: the command's check before the run is the renderer's own."""
    from capaman_sim.recording.rendering import render_states

    with pytest.raises(CapamanError, match="a numbered PNG pattern takes one integer field of at most 12 digits"):
        render_states(None, [0.0], [[0.0]], tmp_path / name)  # refused before the model is used


def test_missing_ffmpeg_is_named(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
    one_line_error(
        capsys, "render", "1", "--video", tmp_path / "x.mp4", match="an MP4 needs ffmpeg, which is not found"
    )


def test_an_empty_dask_address_is_refused(capsys):
    one_line_error(
        capsys, "optimize", "--case", "1", "--method", "timescale", "--dask", "", match="'' is not a scheduler address"
    )


def test_an_invalid_mujoco_gl_is_one_line(tmp_path):
    env = dict(os.environ, MUJOCO_GL="garbage", PYTHONPATH=str(ROOT))
    result = subprocess.run(
        [sys.executable, "-m", "capaman", "evaluate", "--case", "1", "--samples", "11"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        result.returncode == 2
        and result.stderr == "capaman: error: RuntimeError: invalid value for environment variable MUJOCO_GL: garbage\n"
    ), result.stderr


def test_a_library_exception_is_one_line_exit_2(capsys, monkeypatch):
    import capaman.cli as cli
    import capaman.commands.evaluate as evaluate

    def boom(args):
        raise RuntimeError("Error: engine error\nsecond line \x1b[2J")

    monkeypatch.setattr(evaluate, "cmd_evaluate", boom)
    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_run(parser(), boom))
    err = one_line_error(capsys, "evaluate", "--case", "1", match="RuntimeError: Error: engine error second line")
    assert "\x1b" not in err


def _with_run(parser, run):
    parser.set_defaults(run=run)
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            sub.set_defaults(run=run)
    return parser


def test_a_worker_failure_is_one_sweep_error_line():
    from distributed.scheduler import KilledWorker

    from optimize.sweep import SweepError, _result

    job = {"case_key": "case1", "method": "slsqp"}
    for exc, match in (
        (BrokenProcessPool("gone"), "a worker process died while running case1 slsqp"),
        (
            KilledWorker("run_job-1", SimpleNamespace(address="tcp://127.0.0.1:1"), 3),
            "failed on its worker (KilledWorker",
        ),
        (ConnectionError("lost"), "failed on its worker (ConnectionError: lost)"),
    ):
        future = Future()
        future.set_exception(exc)
        with pytest.raises(SweepError, match=re.escape(match)) as refusal:
            _result(future, job)
        assert "\n" not in str(refusal.value) and "finished before are saved" in str(refusal.value)
    future = Future()
    future.set_exception(CapamanError("a job's own error"))
    with pytest.raises(CapamanError, match="^a job's own error$"):
        _result(future, job)


@pytest.fixture
def scheduler(tmp_path):
    """A real Dask scheduler on 127.0.0.1, started from another folder, with no worker."""
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    folder = tmp_path / "cluster"
    folder.mkdir()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
        ],
        cwd=folder,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    address = f"tcp://127.0.0.1:{port}"
    for _ in range(200):
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.1)
    yield address, folder
    process.terminate()
    process.wait(timeout=30)


def test_a_dask_sweep_ends_with_one_line_when_no_worker_can_run_it(scheduler, monkeypatch):
    from optimize import sweep

    address, folder = scheduler
    monkeypatch.setattr(sweep, "WORKER_WAIT", 2.0)
    jobs = [{"case": 1, "method": "timescale", "out": None}]
    start = time.monotonic()
    with pytest.raises(sweep.SweepError, match="has no workers \\(none joined within 2 s\\)"):
        sweep.run_sweep(jobs, dask_address=address)
    assert time.monotonic() - start < 30
    # a worker that cannot import the package: python -S with site-packages on its path but not the
    # editable install's finder, from a folder without the package
    site = next(p for p in sys.path if p.endswith("site-packages"))
    code = (
        f"import sys; sys.path.append({site!r}); sys.argv = ['dask-worker', {address!r}, '--nthreads', '1', "
        "'--no-nanny']; from distributed.cli.dask_worker import main; main()"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    worker = subprocess.Popen(
        [sys.executable, "-S", "-c", code], cwd=folder, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        monkeypatch.setattr(sweep, "WORKER_WAIT", 60.0)
        with pytest.raises(
            sweep.SweepError, match="cannot run this package \\(ModuleNotFoundError: No module named 'optimize'\\)"
        ):
            sweep.run_sweep(jobs, dask_address=address)
    finally:
        worker.terminate()
        worker.wait(timeout=30)


def test_a_staged_folder_replaces_the_old_run_whole_or_not_at_all(tmp_path):
    out = tmp_path / "out"
    (out / "logs").mkdir(parents=True)
    (out / "logs" / "case1.mcap").write_text("run A")
    (out / "report.md").write_text("[log](logs/case1.mcap) of run A")
    (out / "notes.txt").write_text("the user's own file")
    with pytest.raises(KeyboardInterrupt):  # interrupted after its first case
        with staged_folder(out, ("logs", "report.md")) as stage:
            (stage / "logs").mkdir()
            (stage / "logs" / "case1.mcap").write_text("run B")
            raise KeyboardInterrupt
    assert (out / "logs" / "case1.mcap").read_text() == "run A" and "run A" in (out / "report.md").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # the stage is gone
    with staged_folder(out, ("logs", "report.md")) as stage:
        (stage / "logs").mkdir()
        (stage / "logs" / "case2.mcap").write_text("run B")
        (stage / "report.md").write_text("[log](logs/case2.mcap) of run B")
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["case2.mcap"]  # nothing of run A left
    assert (out / "notes.txt").read_text() == "the user's own file"  # what the run does not write is kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_reproduce_writes_through_a_stage(tmp_path, monkeypatch):
    import capaman.reproduce as reproduce

    seen = []

    def fake(out, *args):
        seen.append(Path(out))
        (Path(out) / "report.md").write_text("partial")
        raise RuntimeError("stopped")

    monkeypatch.setattr(reproduce, "_reproduce_into", fake)
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("previous")
    with pytest.raises(RuntimeError):
        reproduce.reproduce(out)
    assert seen[0] != out and seen[0].parent == out.parent and not seen[0].exists()
    assert (out / "report.md").read_text() == "previous"
    shutil.rmtree(out)


def test_a_json_file_of_empty_lists_is_refused_before_it_is_decoded(tmp_path, capsys):
    # 3.1 MB of "[]," decode to a million Python lists (23 MB took 0.7 GB): counted first
    path = tmp_path / "lists.json"
    path.write_text('{"T": 0.3, "control_points": [' + "[]," * 1_000_001 + "[]]}")
    one_line_error(
        capsys,
        "evaluate",
        "--trajectory",
        path,
        match=f"trajectory file {path} holds 1,000,004 JSON lists and objects, more than the limit of 1,000,000",
    )
