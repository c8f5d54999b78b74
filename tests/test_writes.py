"""Writes that never lose a good file: atomic replacement, kills at any moment, SIGTERM like
Ctrl-C, full disks and unwritable folders in one line, outputs that would overwrite an input."""

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim import fileio
from capaman_sim.fileio import WriteError, atomic_path, atomic_write, check_writable, save_figure
from capaman_sim.recording.log_format import STATUS_NAME
from capaman_sim.recording.log_reader import read_log

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def capaman(*argv, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "capaman", *map(str, argv)],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def leftovers(folder: Path) -> list:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_a_failed_replace_leaves_the_previous_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "result.json"
    target.write_text('{"good": true}')
    os.chmod(target, 0o640)

    def refuse(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(fileio.os, "replace", refuse)
    with pytest.raises(WriteError, match=f"^cannot write {target}: No space left on device$"):
        atomic_write(target, "{}")
    assert target.read_text() == '{"good": true}' and leftovers(tmp_path) == []
    monkeypatch.undo()
    atomic_write(target, '{"new": true}')
    assert json.loads(target.read_text()) == {"new": True} and oct(target.stat().st_mode & 0o777) == oct(0o640)


def test_a_temporary_path_keeps_the_suffix_and_commits_only_on_success(tmp_path):
    from matplotlib.figure import Figure

    figure = Figure()
    figure.subplots().plot([0, 1], [1, 0])
    save_figure(figure, tmp_path / "plot.png")
    save_figure(figure, tmp_path / "plot.svg")
    assert (tmp_path / "plot.png").read_bytes()[:4] == b"\x89PNG" and b"<svg" in (tmp_path / "plot.svg").read_bytes()
    with pytest.raises(KeyError):
        with atomic_path(tmp_path / "plot.png") as temp:
            temp.write_bytes(b"half")
            raise KeyError("fails")
    assert (tmp_path / "plot.png").read_bytes()[:4] == b"\x89PNG" and leftovers(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):  # a log commits what it recorded when interrupted
        with atomic_path(tmp_path / "log.mcap", commit_on=(KeyboardInterrupt,)) as temp:
            temp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert (tmp_path / "log.mcap").read_bytes() == b"partial"


KILL_DURING_JSON = """
import os, sys, time
from capaman_sim import fileio
real = os.fsync
def stall(fd):
    real(fd)
    open(sys.argv[2], "w").close()  # the temporary file is written: kill me now
    time.sleep(60)
fileio.os.fsync = stall
from capaman.cli import main
main(["evaluate", "--case", "1", "--samples", "201", "--json", sys.argv[1]])
"""


def test_killing_a_run_while_it_writes_leaves_the_previous_result_intact(tmp_path):
    target, ready = tmp_path / "case1.json", tmp_path / "ready"
    assert main(["evaluate", "--case", "1", "--samples", "101", "--json", str(target)]) == 0
    previous = target.read_bytes()
    process = subprocess.Popen(
        [sys.executable, "-c", KILL_DURING_JSON, str(target), str(ready)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        for _ in range(600):
            if ready.exists() or process.poll() is not None:
                break
            time.sleep(0.1)
        assert ready.exists(), "the run never reached its write"
    finally:
        process.kill()
        process.wait()
    assert target.read_bytes() == previous  # byte for byte
    assert len(leftovers(tmp_path)) == 1  # the hidden temporary file, which replaces nothing


def limited_file_size(limit: int):
    """A child whose files cannot grow past ``limit`` bytes: writes fail with EFBIG, as on a
    full disk (Python ignores SIGXFSZ)."""
    import resource

    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_full_disk_is_one_line_and_the_previous_file_stays(tmp_path):
    target = tmp_path / "case1.json"
    target.write_text('{"previous": true}')
    process = capaman(
        "evaluate", "--case", "1", "--samples", "20001", "--json", target, preexec_fn=limited_file_size(1 << 20)
    )
    _, err = process.communicate(timeout=300)
    assert process.returncode == 2 and err == f"capaman: error: cannot write {target}: File too large\n"
    assert target.read_text() == '{"previous": true}' and leftovers(tmp_path) == []
    log = tmp_path / "run.mcap"
    log.write_bytes(b"previous log")
    process = capaman("replay", "3", "--T", "0.3", "--log", log, preexec_fn=limited_file_size(200_000))
    out, err = process.communicate(timeout=300)
    assert process.returncode == 2 and err == f"capaman: error: cannot write {log}: File too large\n", err
    assert log.read_bytes() == b"previous log" and leftovers(tmp_path) == []


def test_outputs_are_checked_before_the_run(tmp_path, capsys, monkeypatch):
    from capaman_sim.simulation import replay

    monkeypatch.setattr(replay, "replay_trajectory", lambda *a, **k: pytest.fail("the run started"))
    real_open = open

    def read_only(path, mode="r", *args, **kwargs):
        if "x" in mode or "w" in mode:
            raise OSError(30, "Read-only file system")
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(fileio, "open", read_only, raising=False)
    video = tmp_path / "video.mp4"
    assert main(["replay", "3", "--T", "0.1", "--video", str(video)]) == 2
    assert capsys.readouterr().err == f"capaman: error: cannot write {video}: Read-only file system\n"
    monkeypatch.undo()
    monkeypatch.setattr(replay, "replay_trajectory", lambda *a, **k: pytest.fail("the run started"))
    same = tmp_path / "same.out"
    for argv, message in [
        (["replay", "3", "--log", same, "--json", same], f"--log and --json name the same file {same}"),
        (["replay", "3", "--json", ROOT / "models" / "capaman.xml"], "--json and --model name the same file"),
        (["replay", "3", "--video", tmp_path / "v.avi"], "--video must end in .mp4, .gif or .png"),
        (["replay", "3", "--log", tmp_path], f"cannot write {tmp_path}: it is a directory"),
    ]:
        assert main([str(a) for a in argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    trajectory = tmp_path / "t.json"
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(trajectory)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--trajectory", str(trajectory), "--json", str(trajectory)]) == 2
    assert "--json and --trajectory name the same file" in capsys.readouterr().err


def wait_for_steps(folder: Path, stem: str, size: int, process) -> None:
    """Until the log's temporary file holds ``size`` bytes (steps are being recorded)."""
    for _ in range(1200):
        temps = [p for p in folder.glob(f".{stem}.*.tmp.mcap")]
        if (temps and temps[0].stat().st_size > size) or process.poll() is not None:
            return
        time.sleep(0.05)


def test_sigterm_stops_a_run_like_ctrl_c_and_finalises_its_log(tmp_path):
    log = tmp_path / "run.mcap"
    process = capaman("replay", "1", "--T", "3", "--log", log)
    wait_for_steps(tmp_path, "run", 300_000, process)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143
    *progress, last = err.splitlines()
    # a loaded machine stretches the run past the 2 s after which progress lines appear
    assert all(line.startswith("replay case 1: ") for line in progress), err
    assert last == "capaman: terminated (SIGTERM); what was recorded is finalised", err
    contents = read_log(log)
    status = contents.metadata[STATUS_NAME]
    assert not contents.truncated and status["complete"] == "false" and status["stopped_by"] == "SIGTERM"
    assert 0 < int(status["steps"]) == contents.counts["/capaman/state"] < 6001
    assert leftovers(tmp_path) == []


def test_sigkill_during_a_log_leaves_the_previous_log_and_two_runs_leave_one_valid_log(tmp_path):
    log = tmp_path / "run.mcap"
    assert main(["replay", "3", "--T", "0.15", "--log", str(log)]) == 0  # 0.1 s needs more than the 4 N m motors
    previous = log.read_bytes()
    process = capaman("replay", "1", "--T", "3", "--log", log)
    wait_for_steps(tmp_path, "run", 300_000, process)
    process.kill()
    process.communicate()
    assert log.read_bytes() == previous and len(leftovers(tmp_path)) == 1
    for temp in tmp_path.glob(".run.*"):
        temp.unlink()
    first, second = (
        capaman("replay", "3", "--T", "0.2", "--log", log),
        capaman("replay", "3", "--T", "0.25", "--log", log),
    )
    for process in (first, second):
        out, err = process.communicate(timeout=300)
        assert process.returncode == 0, err
    contents = read_log(log)
    status = contents.metadata[STATUS_NAME]
    assert not contents.truncated and status["complete"] == "true"
    assert contents.counts["/capaman/state"] == int(status["steps"]) in (401, 501) and leftovers(tmp_path) == []


def test_check_writable_refuses_what_cannot_hold_a_file(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(WriteError, match=f"{tmp_path / 'file'} is not a directory"):
        check_writable(tmp_path / "file" / "out.json")
    with pytest.raises(WriteError, match="it is a directory"):
        check_writable(tmp_path)
    with pytest.raises(WriteError, match=f"the folder {tmp_path / 'new'} does not exist"):
        check_writable(tmp_path / "new" / "out.json")
    assert not (tmp_path / "new").exists()
    assert check_writable(tmp_path / "out.json") and leftovers(tmp_path) == []


def test_a_video_that_did_not_get_every_frame_replaces_nothing(model, tmp_path, monkeypatch):
    import imageio_ffmpeg
    import numpy as np

    from capaman_sim.recording.rendering import render_states

    video = tmp_path / "run.mp4"
    video.write_bytes(b"previous video")
    t, qpos = np.linspace(0.0, 0.1, 5), np.tile(model.qpos0, (5, 1))
    # ffmpeg on a full disk returns normally with a short file: the frame count tells
    monkeypatch.setattr(imageio_ffmpeg, "count_frames_and_secs", lambda path: (2, 0.07))  # of many
    with pytest.raises(WriteError, match=f"^cannot write {video}: "):
        render_states(model, t, qpos, video, fps=30, size=(64, 48))
    assert video.read_bytes() == b"previous video" and leftovers(tmp_path) == []
    monkeypatch.undo()
    info = render_states(model, t, qpos, video, fps=30, size=(64, 48))
    assert info["frames"] > 4 and imageio_ffmpeg.count_frames_and_secs(str(video))[0] == info["frames"]


def null_device(folder: Path) -> Path:
    """A character device like /dev/null (major 1, minor 3) in ``folder``: it takes root."""
    import stat

    path = folder / "null"
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("making a device node takes root")
    return path


def test_a_link_is_replaced_not_followed_and_a_device_or_fifo_is_never_replaced(tmp_path, capsys):
    # a link planted at an output path (a shared --out folder) aims at a file elsewhere: the link is
    # replaced by the output, the file it names keeps its bytes and its mode
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    real, link = elsewhere / "real.json", tmp_path / "link.json"
    real.write_text('{"old": true}')
    real.chmod(0o600)
    link.symlink_to(real)
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(link)]) == 0
    assert not link.is_symlink() and json.loads(link.read_text())["case"] == 1
    assert real.read_text() == '{"old": true}' and stat.S_IMODE(real.stat().st_mode) == 0o600
    from capaman_sim.fileio import _umask

    assert stat.S_IMODE(link.stat().st_mode) == 0o666 & ~_umask()  # a new file's mode, not the named file's
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(elsewhere / "new.json")  # a link to a file not there yet: not created through it
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(dangling)]) == 0
    assert not (elsewhere / "new.json").exists() and dangling.is_file() and not dangling.is_symlink()
    assert leftovers(tmp_path) == []
    # a document goes straight into a character device or a FIFO, which stay what they are; the
    # device is a null device of the test's own (never /dev/null: as root, a broken check would
    # replace the machine's)
    null = null_device(tmp_path)
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(null)]) == 0
    assert null.is_char_device()
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE)
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(fifo)]) == 0
    assert json.loads(reader.communicate(timeout=60)[0])["case"] == 1
    assert fifo.is_fifo() and leftovers(tmp_path) == []
    capsys.readouterr()
    # writers that open a file by name (a log, a video) would seek in it or read it back: refused
    for option, path in (("--log", null), ("--video", fifo.with_name("pipe.mp4"))):
        if option == "--video":
            os.mkfifo(path)
        assert main(["replay", "3", "--T", "0.1", option, str(path)]) == 2
        err = capsys.readouterr().err
        kind = "a character device" if option == "--log" else "a FIFO"
        assert err == f"capaman: error: cannot write {path}: it is {kind}, not a regular file\n", err
    with pytest.raises(WriteError, match="it is a FIFO, not a regular file"):
        with atomic_path(fifo):
            pytest.fail("a FIFO was given to a writer that opens it by name")
    loop = tmp_path / "loop.json"
    loop.symlink_to("loop.json")
    atomic_write(loop, "{}")  # a loop of links is a link like any other: replaced
    assert loop.read_text() == "{}" and not loop.is_symlink()


def test_a_file_output_needs_its_folder_and_an_output_folder_is_made(tmp_path, capsys):
    missing = tmp_path / "no" / "such" / "x.json"
    assert main(["evaluate", "--case", "1", "--samples", "11", "--json", str(missing)]) == 2
    assert (
        capsys.readouterr().err
        == f"capaman: error: cannot write {missing}: the folder {missing.parent} does not exist\n"
    )
    assert not (tmp_path / "no").exists()
    # a folder of results, or the folder of a numbered series of frames, is made
    assert main(["optimize", "--case", "1", "--method", "timescale", "--out", str(tmp_path / "a" / "b")]) == 0
    assert (tmp_path / "a" / "b" / "case1_timescale.json").is_file()
    assert main(["render", "3", "--T", "0.1", "--speed", "1", "--video", str(tmp_path / "frames" / "f_%02d.png")]) == 0
    assert (tmp_path / "frames" / "f_00.png").is_file()


def test_a_document_with_a_number_json_does_not_have_is_refused_and_nothing_is_written(tmp_path):
    target = tmp_path / "result.json"
    target.write_text('{"previous": true}')
    with pytest.raises(WriteError, match=r"^cannot write .*result.json: energy.absolute = inf is not a finite number$"):
        fileio.write_json(target, {"energy": {"signed": 0.0, "absolute": float("inf")}})
    with pytest.raises(WriteError, match=r"samples.1 = nan is not a finite number$"):
        fileio.write_json(target, {"samples": [1.0, float("nan")]})
    assert target.read_text() == '{"previous": true}' and leftovers(tmp_path) == []
    fileio.write_json(target, {"fine": [1.0, 2]})
    assert json.loads(target.read_text()) == {"fine": [1.0, 2]}


@pytest.mark.parametrize(
    "argv,label",
    [
        (["evaluate", "--case", "1", "--json", "{model}"], "--json and --model"),  # the default model, never named
        (["evaluate", "--case", "1", "--json", "{case1}"], "--json and the case file of case 1"),
        (["evaluate", "--case", "{custom}", "--json", "{custom}"], "--json and the case file of custom"),
        (["replay", "{custom}", "--json", "{custom}"], "--json and the case file of custom"),
        (["replay", "1", "--log", "{case1}"], "--log and the case file of case 1"),
        (["render", "{custom}", "--video", "{png}"], "--video and the case file of custom"),
        (["calibrate", "--json", "{model}"], "--json and --model"),
    ],
)
def test_no_output_overwrites_an_input_the_default_model_and_case_files_included(
    tmp_path, capsys, monkeypatch, argv, label
):
    import shutil

    from capaman_sim import cases
    from capaman_sim.model import DEFAULT_MODEL_PATH

    # the default model and the package's case files, copied: a broken check overwrites only copies
    model = tmp_path / "capaman.xml"
    shutil.copy(DEFAULT_MODEL_PATH, model)
    monkeypatch.setenv("CAPAMAN_MODEL", str(model))
    monkeypatch.setattr(cases, "CASE_DIR", Path(shutil.copytree(cases.CASE_DIR, tmp_path / "cases")))
    custom = tmp_path / "custom.toml"
    custom.write_text("start_deg = [50.0, 55.0, 50.0]\nend_deg = [120.0, 115.0, 120.0]\nT0 = 0.3\n")
    png = tmp_path / "custom.png"
    png.symlink_to(custom.name)  # a video named otherwise, but the same file
    paths = {"model": model, "case1": cases.CASE_DIR / "case1.toml", "custom": custom, "png": png}
    before = {name: Path(path).read_bytes() for name, path in paths.items()}
    assert main([a.format(**paths) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"capaman: error: {label} name the same file "), err
    assert {name: Path(path).read_bytes() for name, path in paths.items()} == before


def test_a_file_output_named_as_a_folder_is_refused(tmp_path, capsys, monkeypatch):
    # pathlib drops a trailing '/': 'min.json/' would be written as min.json, over that file
    monkeypatch.chdir(tmp_path)
    (tmp_path / "min.json").write_text("keep")
    for option, path in (("--json", "missing/"), ("--json", "min.json/"), ("--log", "missing/")):
        command = (
            ["replay", "1", "--T", "0.05"] if option == "--log" else ["evaluate", "--case", "1", "--samples", "11"]
        )
        assert main([*command, option, path]) == 2
        assert capsys.readouterr().err.endswith(
            f"'{path}' names a folder (it ends in '/'), not a file (see 'capaman {command[0]} --help')\n"
        )
    assert (tmp_path / "min.json").read_text() == "keep" and not (tmp_path / "missing").exists()


def test_a_signal_in_the_middle_of_a_step_waits_for_the_block(tmp_path):
    # SIGTERM arrives after a step's joints message and before its energy and state messages: the
    # block is written whole first, so every per-step topic holds as many messages as the status counts
    from capaman_sim.fileio import Terminated
    from capaman_sim.model import default_model_path, load_model
    from capaman_sim.recording.log_format import ENERGY_FIELDS, JOINT_FIELDS
    from capaman_sim.recording.logs import ReplayLog

    class SignalOnRead(dict):
        """An energy block that sends this process SIGTERM when step 3's first value is read."""

        def __getitem__(self, name):
            column = dict.__getitem__(self, name)
            return SignalingColumn(column)

    class SignalingColumn:
        def __init__(self, column):
            self.column = column

        def __getitem__(self, i):
            if i == 3:
                os.kill(os.getpid(), signal.SIGTERM)
            return self.column[i]

    def raise_terminated(signum, frame):
        raise Terminated()

    model = load_model()
    n = 8
    t = np.arange(n) * model.opt.timestep
    qpos, qvel = np.tile(model.qpos0, (n, 1)), np.zeros((n, model.nv))
    joints = {name: np.zeros((n, 3)) for name in JOINT_FIELDS}
    energy = SignalOnRead({name: np.zeros(n) for name in ENERGY_FIELDS})
    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        with pytest.raises(Terminated):
            with ReplayLog(tmp_path / "held.mcap", model, default_model_path().read_text(), {}, {}) as log:
                log.write_steps(t, qpos, qvel, joints, energy, np.zeros(n))
    finally:
        signal.signal(signal.SIGTERM, previous)
    contents = read_log(tmp_path / "held.mcap")
    status = contents.metadata[STATUS_NAME]
    assert status["stopped_by"] == "SIGTERM" and int(status["steps"]) == n
    for topic in ("/capaman/joints", "/capaman/energy", "/capaman/state"):
        assert contents.counts[topic] == n, (topic, contents.counts)
