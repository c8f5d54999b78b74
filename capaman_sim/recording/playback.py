"""Playback of recorded MCAP logs: what a log holds, and re-simulation from the log alone.

Everything comes from the log itself -- the model from its ``capaman.xml`` attachment (and its
``assets/`` attachments), the trajectory from ``trajectory.json``, the settings from the
``capaman`` metadata record -- so a log can be replayed without the project files. Rendering the
recorded states is :func:`capaman_sim.recording.rendering.render_states` on
:func:`recorded_states`.

A log may come from anyone, so it is read like command-line input: the model is compiled from
memory and never reads a local file (:mod:`.portable_model`); every metadata value, the
trajectory and each message's fields are checked for type, length and range, and every number
that sizes work against :mod:`capaman_sim.limits`, before anything is allocated. Each refusal
is one :class:`~capaman_sim.recording.mcap_reader.LogError` line.
"""

from __future__ import annotations

import math
from typing import Literal, overload

import mujoco
import numpy as np

from ..errors import CapamanError, TrajectoryError
from ..limits import check_limit, check_steps, is_finite_number
from ..model import RobotParameters
from ..simulation.dynamic import dynamic_replay
from ..simulation.settings import MODES, ReplaySettings, ServoGains
from ..trajectory import CubicBSplineTrajectory, parse_json
from .log_format import (
    ENERGY_FIELDS,
    JOINT_FIELDS,
    LOOP_FIELD,
    METADATA_NAME,
    MODEL_ATTACHMENT,
    TRAJECTORY_ATTACHMENT,
)
from .log_reader import read_log, require_replay_log
from .mcap_reader import LogError
from .portable_model import attached_assets, load_attached_model

METADATA_CHARS = 64  # a metadata number is read from at most this many characters


def model_from_log(log) -> mujoco.MjModel:
    """The model compiled from the log's own MJCF attachment and asset attachments, from memory
    only (:func:`~capaman_sim.recording.portable_model.load_attached_model`), compiled once per
    log object: the summary, the video and the re-simulation of one command share it (a model that
    compiles reads nothing but the log, so the result cannot change)."""
    model = log.__dict__.get("_compiled_model")
    if model is None:
        model = load_attached_model(
            log.attachments[MODEL_ATTACHMENT], attached_assets(log.attachments), f"the model attached to {log.path}"
        )
        log.__dict__["_compiled_model"] = model
    return model


def trajectory_from_log(log) -> CubicBSplineTrajectory:
    """The trajectory of ``trajectory.json``: a JSON object with 3 lists of N_p + 2 finite
    angles and a duration T, both within their limits."""
    where = f"{log.path}: trajectory.json"
    try:
        document = parse_json(log.attachments[TRAJECTORY_ATTACHMENT], where)
        if not isinstance(document, dict):
            raise TrajectoryError(f"{where} is not a JSON object")
        points, duration = document.get("control_points"), document.get("T")
        if (
            not isinstance(points, list)
            or len(points) != 3
            or not all(isinstance(row, list) for row in points)
            or len({len(row) for row in points}) != 1
        ):
            raise TrajectoryError(f"{where}: 'control_points' must be 3 lists of N_p + 2 numbers (rad)")
        check_limit("points", len(points[0]) - 2, f"{where}: N_p")
        if not all(is_finite_number(x) for row in points for x in row):
            raise TrajectoryError(f"{where}: 'control_points' must be finite numbers (rad)")
        if not is_finite_number(duration):
            raise TrajectoryError(f"{where}: 'T' must be a finite number of seconds")
        check_limit("T", float(duration), f"{where}: 'T'")
        return CubicBSplineTrajectory.from_dict(document)
    except CapamanError as exc:
        raise LogError(str(exc) if str(exc).startswith(str(log.path)) else f"{where}: {exc}") from None


@overload
def _metadata_number(meta: dict, key: str, limit: str, where: str, optional: Literal[False] = ...) -> float: ...
@overload
def _metadata_number(meta: dict, key: str, limit: str, where: str, optional: bool) -> float | None: ...
def _metadata_number(meta: dict, key: str, limit: str, where: str, optional: bool = False) -> float | None:
    if key not in meta:
        if optional:
            return None
        raise LogError(f"{where}: the metadata record lacks '{key}'")
    text = meta[key]
    try:
        value = float(text) if isinstance(text, str) and len(text) <= METADATA_CHARS else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise LogError(f"{where}: metadata '{key}' = {str(text)[:40]!r} is not a finite number")
    try:
        return check_limit(limit, value, f"metadata '{key}'")
    except CapamanError as exc:
        raise LogError(f"{where}: {exc}") from None


def log_settings(log) -> dict:
    """The run's settings from the ``capaman`` metadata record, each checked like command-line
    input: ``mode``, ``timestep`` (s), ``kp``, ``kv``, ``settle`` (s), ``transient`` (s)."""
    where = str(log.path)
    meta = log.metadata.get(METADATA_NAME)
    if meta is None:
        raise LogError(f"{where} has no '{METADATA_NAME}' metadata record")
    mode = meta.get("mode", "feedback")
    if mode not in MODES:
        raise LogError(f"{where}: metadata 'mode' = {str(mode)[:40]!r} is not one of {', '.join(MODES)}")
    settings = {
        "mode": mode,
        "timestep": _metadata_number(meta, "timestep", "dt", where),
        "kp": _metadata_number(meta, "kp", "kp", where),
        "kv": _metadata_number(meta, "kv", "kv", where),
        "settle": _metadata_number(meta, "settle", "settle", where),
        "transient": recorded_transient(log),
    }
    if mode != "open_loop" and settings["kp"] <= 0:
        raise LogError(f"{where}: metadata 'kp' must be positive for the {mode} mode")
    return settings


def recorded_transient(log) -> float | None:
    """The start window (s) the run's settings imposed on its figures (metadata ``transient``),
    checked; None when the log has none (the verdict then derives it)."""
    meta = log.metadata.get(METADATA_NAME, {})
    return _metadata_number(meta, "transient", "transient", str(log.path), optional=True)


def recorded_gains(log) -> ServoGains | None:
    """The run's servo gains (metadata ``kp``, ``kv``), checked; None when the log has neither."""
    meta = log.metadata.get(METADATA_NAME, {})
    if "kp" not in meta and "kv" not in meta:
        return None
    where = str(log.path)
    return ServoGains(_metadata_number(meta, "kp", "kp", where), _metadata_number(meta, "kv", "kv", where))


def _vector_problem(value, length: int | None) -> str | None:
    if not isinstance(value, list):
        return f"got {type(value).__name__}"
    if length is not None and len(value) != length:
        return f"got {len(value)} values"
    if not all(is_finite_number(x) for x in value):
        return "got a value that is not a finite number"
    return None


def _check_messages(log, topic: str, fields: dict) -> None:
    """Every message of ``topic``: each of ``fields`` ({name: list length, or 0 for a number})
    present and finite; a ``t`` (s), where a message has one, finite too."""
    for index, (_, message) in enumerate(log.messages.get(topic, [])):
        for name, length in {**fields, **({"t": 0} if "t" in message else {})}.items():
            value = message.get(name)
            problem = (
                (None if is_finite_number(value) else f"got {type(value).__name__}")
                if length == 0
                else _vector_problem(value, length)
            )
            if problem is not None:
                what = "a finite number" if length == 0 else f"{length} finite numbers"
                raise LogError(f"{log.path}: {topic} message {index}: '{name}' must be {what}, {problem}")


def check_recorded_messages(log) -> None:
    """Refuse, in one line, a ``/capaman/joints``, ``/capaman/energy`` or ``/capaman/state``
    message that lacks a field or holds a value of the wrong type or length (what the summary reads)."""
    _check_messages(log, "/capaman/joints", {**{name: 3 for name in JOINT_FIELDS}, LOOP_FIELD: 0})
    _check_messages(log, "/capaman/energy", {name: 0 for name in ENERGY_FIELDS})
    recorded_states(log)  # every state: a finite t, never decreasing, qpos and qvel of one length


def recorded_states(log, model: mujoco.MjModel | None = None):
    """t (n,), qpos (n, nq), qvel (n, nv) from ``/capaman/state``: every message a JSON object
    with a finite ``t``, never decreasing, and finite ``qpos`` and ``qvel`` of the lengths of
    ``model`` (the attached model) or, without it, of the first message. The messages are walked
    once per log object (the check, the video and the re-simulation of one command share it);
    a model's lengths are then checked on the arrays, with the message a walk would have named."""
    states = log.__dict__.get("_recorded_states")
    if states is None:
        states = _walk_states(log)
        log.__dict__["_recorded_states"] = states
    if model is not None:
        for name, array, length, size in (("qpos", states[1], model.nq, "nq"), ("qvel", states[2], model.nv, "nv")):
            if array.shape[1] != length:  # every message has the first one's length: message 0 is the first wrong
                raise LogError(
                    f"{log.path}: /capaman/state message 0: '{name}' must be {length} finite numbers "
                    f"(the attached model's {size}), got {array.shape[1]} values"
                )
    return states


def _walk_states(log):
    """The states of ``/capaman/state``, each message checked (:func:`recorded_states`)."""
    messages = [m for _, m in log.messages.get("/capaman/state", [])]
    if not messages:
        raise LogError(f"{log.path} has no /capaman/state messages")

    def first_length(name):
        value = messages[0].get(name)
        return len(value) if isinstance(value, list) else None

    nq, nv = first_length("qpos"), first_length("qvel")
    previous = -math.inf
    for index, message in enumerate(messages):
        t = message.get("t")
        if not is_finite_number(t):
            raise LogError(f"{log.path}: /capaman/state message {index} has no finite 't'")
        if t < previous:
            raise LogError(f"{log.path}: /capaman/state message {index} goes back in time")
        previous = t
        for name, length in (("qpos", nq), ("qvel", nv)):
            problem = _vector_problem(message.get(name), length)
            if problem is not None:
                count = "a list of" if length is None else str(length)
                raise LogError(
                    f"{log.path}: /capaman/state message {index}: '{name}' must be {count} finite numbers, {problem}"
                )
    return (
        np.array([m["t"] for m in messages], dtype=float),
        np.array([m["qpos"] for m in messages], dtype=float).reshape(len(messages), nq or 0),
        np.array([m["qvel"] for m in messages], dtype=float).reshape(len(messages), nv or 0),
    )


def log_summary(log) -> dict:
    """Duration, topics with message counts and schemas, attachments and the run's metadata
    (values shown as printable text of at most 60 characters: a log may come from anyone)."""
    meta = {str(k)[:60]: _printable(v) for k, v in log.metadata.get(METADATA_NAME, {}).items()}
    return {
        "path": str(log.path),
        "duration": log.duration,
        "truncated": log.truncated,
        "topics": {
            _printable(topic): {"messages": count, "schema": _printable(log.schemas.get(topic, ""))}
            for topic, count in sorted(log.counts.items())
        },
        "attachments": sorted(_printable(name) for name in log.attachments),
        "metadata": meta,
    }


def _printable(value, limit: int = 60) -> str:
    text = "".join(c if c.isprintable() else "?" for c in str(value))
    return text if len(text) <= limit else text[:limit] + "..."


def resimulation_inputs(log):
    """The settings and the trajectory of a re-simulation from ``log``, each checked, and its step
    count held to the limit: everything is refused here, before a model is compiled or anything
    is allocated. Returns (settings, trajectory)."""
    settings = log_settings(log)
    trajectory = trajectory_from_log(log)
    try:
        check_steps(float(trajectory.duration), settings["timestep"], settings["settle"], f"re-simulating {log.path}")
    except CapamanError as exc:
        raise LogError(str(exc)) from None
    return settings, trajectory


def resimulate(log) -> dict:
    """Re-run the logged simulation from the attached model, trajectory and settings and compare
    its states with the recorded ones (identical on the same versions); the inputs are checked
    first (:func:`resimulation_inputs`)."""
    settings, trajectory = resimulation_inputs(log)
    model = model_from_log(log)
    params = RobotParameters.from_model(model)
    t, qpos, qvel = recorded_states(log, model)
    # the run as it was logged: the servo check of a new replay is not held against a recording
    mode = settings["mode"]
    gains = {mode: ServoGains(settings["kp"], settings["kv"])}
    logged = ReplaySettings(timestep=settings["timestep"], settle=settings["settle"], gains=gains)
    run = dynamic_replay(model, params, trajectory, mode, logged, servo_check=False)
    n = min(len(t), len(run.t))
    return {
        "steps_compared": int(n),
        "max_abs_qpos_difference": float(np.max(np.abs(run.qpos[:n] - qpos[:n]))),
        "max_abs_qvel_difference": float(np.max(np.abs(run.qvel[:n] - qvel[:n]))),
        "max_abs_time_difference": float(np.max(np.abs(run.t[:n] - t[:n]))),
    }


def open_replay_log(path):
    """Read a log and check that it can be played: its attachments, and every message the
    summary reads."""
    log = read_log(path)
    require_replay_log(log)
    check_recorded_messages(log)
    return log
