"""MCAP logs of replays, playback from the log alone, and rendering."""

import shutil
import struct

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.integrate import cumulative_trapezoid

from capaman.cli import main
from capaman_sim.recording.log_format import STEP_TOPICS, TOPICS
from capaman_sim.recording.log_reader import read_log
from capaman_sim.recording.playback import open_replay_log, resimulate
from capaman_sim.simulation.assembly import mechanical_energy
from capaman_sim.simulation.replay import replay_trajectory

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("log")
    log, video = folder / "case3.mcap", folder / "case3.mp4"
    assert main(["replay", "3", "--T", "0.2", "--log", str(log), "--video", str(video), "--size", "160x120"]) == 0
    return log, video


def test_log_opens_with_an_independent_reader_and_valid_crcs(recorded):
    log, _ = recorded
    with log.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
        # 0.2 s at 0.5 ms: one message per step; /tf at 500 Hz (every 4th step); the scene with each /tf
        assert counts == {**{topic: 401 for topic in STEP_TOPICS}, "/tf": 101, "/scene": 101} and set(counts) == set(
            TOPICS
        )
        schemas = {
            summary.channels[i].topic: summary.schemas[summary.channels[i].schema_id].name for i in summary.channels
        }
        assert schemas["/tf"] == "foxglove.FrameTransforms" and schemas["/scene"] == "foxglove.SceneUpdate"
        assert {a.name for a in reader.iter_attachments()} == {"capaman.xml", "trajectory.json"}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}["capaman"]
        assert {"case", "method", "timestep", "integrator", "loop_solref", "kp", "kv", "version_mujoco"} <= set(
            metadata
        )
        assert all(idx.compression == "zstd" for idx in summary.chunk_indexes)
        times = [message.log_time for _, channel, message in reader.iter_messages(topics=["/capaman/state"])]
    np.testing.assert_array_equal(np.diff(times), 500_000)  # log_time: the start time plus simulation time (ns)
    assert times[0] == int(metadata["log_start_time_ns"])


@pytest.fixture(scope="module")
def replayed(model, params, cases):
    """The replay the recorded log is of, run again here (deterministic: the same numbers)."""
    return replay_trajectory(model, params, cases[2].initial_trajectory(duration=0.2))


def test_log_contents_match_the_replay(recorded, replayed, model):
    # every field of /capaman/state, /capaman/joints and /capaman/energy against the replay itself
    contents = read_log(recorded[0])
    assert not contents.truncated
    plan, fb = replayed.plan, replayed.feedback
    states = [m for _, m in contents.messages["/capaman/state"]]
    np.testing.assert_array_equal([m["qpos"] for m in states], fb.qpos)
    np.testing.assert_array_equal([m["qvel"] for m in states], fb.qvel)
    joints = {
        name: np.array([m[name] for _, m in contents.messages["/capaman/joints"]])
        for name in (
            "alpha_plan",
            "alpha_dot_plan",
            "alpha_ddot_plan",
            "alpha_sim",
            "alpha_dot_sim",
            "tau_analytic",
            "tau_inverse",
            "tau_sim",
            "loop_violation_nm",
        )
    }
    for name, expected in (
        ("alpha_plan", plan.alpha),
        ("alpha_dot_plan", plan.alpha_dot),
        ("alpha_ddot_plan", plan.alpha_ddot),
        ("alpha_sim", fb.alpha),
        ("alpha_dot_sim", fb.alpha_dot),
        ("tau_analytic", plan.tau),
        ("tau_inverse", replayed.inverse.tau),
        ("tau_sim", fb.tau),
        ("loop_violation_nm", fb.loop_violation * 1e9),
    ):
        np.testing.assert_array_equal(joints[name], expected, err_msg=name)
    energy = {
        name: contents.series("/capaman/energy", name)
        for name in ("mechanical_plan", "mechanical_sim", "power_analytic", "power_sim", "work_analytic", "work_sim")
    }
    potential, kinetic = mechanical_energy(model, plan.qpos, plan.qvel)
    np.testing.assert_array_equal(energy["mechanical_sim"], fb.energy)
    np.testing.assert_allclose(energy["mechanical_plan"], potential + kinetic, rtol=0, atol=1e-13)
    for side, tau, rate in (("analytic", plan.tau, plan.alpha_dot), ("sim", fb.tau, fb.alpha_dot)):
        power = np.sum(tau * rate, axis=1)
        np.testing.assert_allclose(energy[f"power_{side}"], power, rtol=0, atol=1e-13)
        np.testing.assert_allclose(
            energy[f"work_{side}"], cumulative_trapezoid(power, fb.t, initial=0.0), rtol=0, atol=1e-13, err_msg=side
        )


def _protobuf_fields(data: bytes):
    """(field number, value) pairs of one protobuf message: varints as int, 64-bit fields as
    float (doubles), length-delimited ones as bytes (an independent reader of /tf)."""
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, kind = key >> 3, key & 7
        if kind == 0:
            value, i = _varint(data, i)
        elif kind == 1:
            value, i = struct.unpack("<d", data[i : i + 8])[0], i + 8
        elif kind == 2:
            size, i = _varint(data, i)
            value, i = data[i : i + size], i + size
        elif kind == 5:
            value, i = struct.unpack("<f", data[i : i + 4])[0], i + 4
        else:
            raise ValueError(f"wire type {kind}")
        yield number, value


def _varint(data: bytes, i: int):
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _frame_transforms(message: bytes) -> dict:
    """{child frame: (parent frame, translation (3,), quaternion w x y z)} of a
    foxglove.FrameTransforms message (fields: transforms 1; in each, parent 2, child 3,
    translation 4 (x 1, y 2, z 3), rotation 5 (x 1, y 2, z 3, w 4); absent fields are 0)."""
    frames = {}
    for number, transform in _protobuf_fields(message):
        if number != 1:
            continue
        fields = dict(_protobuf_fields(transform))
        xyz = dict(_protobuf_fields(fields.get(4, b"")))
        quat = dict(_protobuf_fields(fields[5])) if 5 in fields else {4: 1.0}
        frames[fields[3].decode()] = (
            fields.get(2, b"").decode(),
            np.array([xyz.get(k, 0.0) for k in (1, 2, 3)]),
            np.array([quat.get(k, 0.0) for k in (4, 1, 2, 3)]),
        )
    return frames


def _world_pose(frames: dict, frame: str):
    """Position and rotation matrix of ``frame`` in world, composed along its parents."""
    position, rotation = np.zeros(3), np.eye(3)
    while frame != "world":
        parent, translation, quaternion = frames[frame]
        local = np.zeros(9)
        mujoco.mju_quat2Mat(local, quaternion)
        position = translation + local.reshape(3, 3) @ position
        rotation = local.reshape(3, 3) @ rotation
        frame = parent
    return position, rotation


def test_tf_gives_every_bodys_pose_as_mujoco_computes_it(recorded, replayed, model):
    # /tf, composed from each frame up to world (flat or as a tree), against MuJoCo's own body
    # poses at the replay's states, at sampled steps
    with recorded[0].open("rb") as stream:
        messages = [
            (message.log_time, message.data) for _, _, message in make_reader(stream).iter_messages(topics=["/tf"])
        ]
    qpos, timestep = replayed.feedback.qpos, replayed.feedback.timestep
    # /tf goes at a display rate: each message belongs to the step at its time from the first
    steps = [round((log_time - messages[0][0]) / (1e9 * timestep)) for log_time, _ in messages]
    assert steps[0] == 0 and steps[-1] == len(qpos) - 1 and len(set(steps)) == len(steps)
    data = mujoco.MjData(model)
    for i in (0, 1, 14, 50, len(messages) - 1):
        n, frames = steps[i], _frame_transforms(messages[i][1])
        data.qpos[:] = qpos[n]
        mujoco.mj_kinematics(model, data)
        for body in range(1, model.nbody):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
            position, rotation = _world_pose(frames, name)
            np.testing.assert_allclose(position, data.xpos[body], rtol=0, atol=1e-12, err_msg=f"step {n} {name}")
            np.testing.assert_allclose(
                rotation, data.xmat[body].reshape(3, 3), rtol=0, atol=1e-12, err_msg=f"step {n} {name}"
            )


def test_resimulating_from_the_log_alone_is_identical(recorded):
    difference = resimulate(open_replay_log(recorded[0]))
    assert difference["steps_compared"] == 401
    assert difference["max_abs_qpos_difference"] == 0.0 and difference["max_abs_qvel_difference"] == 0.0


def test_play_command(recorded, capsys, tmp_path):
    log, _ = recorded
    moved = tmp_path / "elsewhere.mcap"  # no project files needed: only the log
    shutil.copy(log, moved)
    assert main(["play", str(moved), "--resimulate", "--video", str(tmp_path / "again.gif"), "--size", "96x72"]) == 0
    out = capsys.readouterr().out
    assert "401 steps" in out and "max |qpos difference| = 0.000e+00" in out and "torque agreement" in out
    assert "0.2000 s recorded" in out  # simulated seconds, though log times are the wall clock
    # 0.2 s at the default x0.05: 4 s of motion at 25 frames/s between two 500 ms holds
    assert f"wrote {tmp_path / 'again.gif'} (103 frames, 5.0 s on screen at 25 frames/s, speed x0.05" in out


def test_a_truncated_log_still_plays_up_to_where_it_ends(recorded, capsys, tmp_path):
    data = recorded[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])
    contents = read_log(cut)
    assert contents.truncated and 0 < contents.counts["/capaman/state"] < 401
    assert main(["play", str(cut)]) == 0
    out, err = capsys.readouterr()
    assert "(truncated)" in out
    assert err.count("\n") == 1 and err.startswith(f"capaman: warning: {cut} is truncated: the file ends early at byte")
    stub = tmp_path / "stub.mcap"
    stub.write_bytes(data[:300])
    assert main(["play", str(stub)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "capaman: error:" in err and "Traceback" not in err


def test_play_refuses_what_is_not_a_capaman_log(capsys, tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    assert main(["play", str(text)]) == 2
    assert "is not an MCAP file" in capsys.readouterr().err
    assert main(["play", str(tmp_path / "missing.mcap")]) == 2
    assert "cannot open" in capsys.readouterr().err
    # a valid MCAP file without the replay's attachments
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with other.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.finish()
    assert main(["play", str(other)]) == 2
    assert "lacks the attachment 'capaman.xml'" in capsys.readouterr().err


def test_an_interrupted_run_leaves_a_readable_log(model, params, cases, tmp_path):
    from capaman_sim.recording.logs import ReplayLog
    from capaman_sim.simulation.replay import replay_trajectory

    log = ReplayLog(tmp_path / "interrupted.mcap", model, "<mujoco/>", {"T": 0.3}, {"mode": "feedback"})
    original = log.write_steps
    calls = []

    def interrupt_after_two_blocks(*args):
        original(*args)
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt

    log.write_steps = interrupt_after_two_blocks
    with pytest.raises(KeyboardInterrupt):
        replay_trajectory(model, params, cases[0].initial_trajectory(), recorder=log.recording)
    contents = read_log(tmp_path / "interrupted.mcap")
    assert not contents.truncated and contents.counts["/capaman/state"] == 100
    # the last recorded pose reaches /tf too (step 99 is not one of every fourth)
    assert contents.log_times["/tf"][-1] == contents.log_times["/capaman/state"][-1]
    assert contents.counts["/tf"] == 25 + 1


def test_video_has_the_expected_frames_and_they_change(recorded):
    import imageio.v3 as iio

    frames = np.stack(list(iio.imiter(recorded[1])))
    # 0.2 s at x0.05 and 30 frames/s: 121 frames of motion, 15 held at each end
    assert frames.shape == (int(np.floor(0.2 / 0.05 * 30 + 1e-9)) + 1 + 30, 120, 160, 3)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.1
    assert frames.std() > 10  # not a blank image


def test_rendering_leaves_the_callers_model_alone(model):
    from capaman_sim.recording.rendering import FrameRenderer

    before = (model.vis.global_.offwidth, model.vis.quality.shadowsize, model.vis.quality.offsamples)
    renderer = FrameRenderer(model, size=(800, 600))
    renderer.close()
    assert renderer.model is not model and renderer.model.vis.global_.offwidth == 800
    assert (model.vis.global_.offwidth, model.vis.quality.shadowsize, model.vis.quality.offsamples) == before


def test_the_opengl_backend_is_chosen_before_mujoco_is_imported():
    # in a fresh process with no MUJOCO_GL: the probe settles it (EGL here) before mujoco loads;
    # once mujoco is imported the choice is never changed
    import os
    import subprocess
    import sys

    code = (
        "import os, sys; from capaman_sim.recording.gl import select_backend; "
        "chosen = select_backend(); import mujoco; print(chosen, os.environ['MUJOCO_GL'], "
        "select_backend())"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["egl", "egl", "egl"]


@pytest.mark.parametrize("motion", ["holding still", "case 1"])
def test_playback_reports_the_verdicts_own_torque_figures(model, params, cases, tmp_path, motion):
    # what `capaman play` prints of a log is what `capaman replay` judged for that run, floors
    # included: holding still, |tau| ~ 1e-17 N m, round-off over round-off without them; case 1
    # peaks at 0.87 N m, below tau_ref = 1.95 N m, the inverse figure's floor
    from capaman_sim.model import default_model_path
    from capaman_sim.recording.logs import replay_log
    from capaman_sim.simulation.settings import ReplaySettings
    from capaman_sim.trajectory import CubicBSplineTrajectory
    from validate.log_metrics import log_start_window, recorded_torque_agreement
    from validate.verdict import summarise

    trajectory = (
        CubicBSplineTrajectory.from_points(np.full((3, 8), np.radians(90.0)), 0.05)
        if motion == "holding still"
        else cases[0].initial_trajectory()
    )
    settings = ReplaySettings()
    log = replay_log(tmp_path / "run.mcap", model, default_model_path().read_text(), trajectory, settings)
    verdict = summarise(replay_trajectory(model, params, trajectory, settings, open_loop=False, recorder=log.recording))
    recorded = open_replay_log(tmp_path / "run.mcap")
    assert log_start_window(recorded) == verdict.metrics["start_window"]
    played = recorded_torque_agreement(recorded, log_start_window(recorded))
    figures = verdict.metrics
    assert played == pytest.approx(
        {
            "rms_rel_sim_vs_analytic": figures["feedback_rms_rel"],
            "rms_rel_sim_vs_analytic_whole": figures["feedback_rms_rel_whole_motion"],
            "max_rel_inverse_vs_analytic": figures["inverse_max_rel"],
            "max_loop_violation": figures["feedback_loop_violation"],
        },
        rel=1e-12,
        abs=0,
    )


def test_the_portable_model_is_checked_against_the_model_the_caller_runs(model):
    """``portable_mjcf(..., reference=model)`` holds the log's model to the caller's compiled model
    (no second compile): a reference that differs (gravity) is refused, the file's own passes."""
    from capaman_sim.errors import ModelError
    from capaman_sim.model import default_model_path
    from capaman_sim.recording.portable_model import portable_mjcf

    xml, assets = portable_mjcf(default_model_path(), reference=mujoco.MjModel.from_xml_path(str(default_model_path())))
    assert xml.startswith("<mujoco") and assets == {}
    other = mujoco.MjModel.from_xml_path(str(default_model_path()))
    other.opt.gravity[2] *= 1.01
    with pytest.raises(ModelError, match=r"compiles differently \(opt\.gravity\)"):
        portable_mjcf(default_model_path(), reference=other)
