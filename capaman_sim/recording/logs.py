"""MCAP logs of replays, for Foxglove, and reading them back.

Written with ``foxglove-sdk`` (chunked, zstd-compressed, indexed, with chunk CRCs), read back
with the independent ``mcap`` package. ``log_time`` is wall-clock time: the moment the recording
opened, just before the run (metadata ``log_start_time_ns``), plus simulation time, so Foxglove's
timeline shows when the run happened. Every JSON message also carries ``t``, the simulation time
in seconds, so its series need no log time at all.

Topics:

* ``/scene`` -- ``foxglove.SceneUpdate``: every geom of the model as primitives locked to its
  body's frame, kept until replaced; the whole scene at the first log time and again at every
  /tf time, so that a viewer that clears its scene (Foxglove Studio 1.48's 3D panel does, on the
  first playback tick after a layout change) has it back within one /tf period, and Foxglove's
  seek backfill finds it as the last message before any seek point. Compressed, the repetition
  costs little (case 1: 150 more copies, 423,001 -> 446,887 bytes, +5.6 %);
* ``/tf`` -- ``foxglove.FrameTransforms`` at :data:`~capaman_sim.recording.scene.TF_RATE` (every
  4th step at 0.5 ms, and the last step): each body's pose in its MuJoCo parent body's frame;
* ``/capaman/joints`` -- JSON (schema ``capaman.Joints``), every step: ``t`` (s), ``alpha_plan``,
  ``alpha_dot_plan``, ``alpha_ddot_plan``, ``alpha_sim``, ``alpha_dot_sim`` (rad, rad/s, rad/s^2),
  ``tau_analytic``, ``tau_inverse``, ``tau_sim`` (N m), each a list of three, and
  ``loop_violation_nm`` (nm: its values, 1e-9 to 1e-7 m, read on a viewer's three-decimal axis);
* ``/capaman/energy`` -- JSON (``capaman.Energy``), every step: ``t`` (s), ``mechanical_plan``,
  ``mechanical_sim`` (J, MuJoCo's kinetic + potential energy of the planned and of the simulated
  state), ``power_analytic``, ``power_sim`` (W, sum tau alpha_dot), ``work_analytic``,
  ``work_sim`` (J, running integrals of those powers);
* ``/capaman/state`` -- JSON (``capaman.State``), every step: ``t`` (s), full ``qpos`` and
  ``qvel``, the source that ``capaman play`` renders and re-simulates from.

Attachments: ``capaman.xml`` (the model used, self-contained: fully resolved, full precision),
``assets/<name>`` (each mesh or texture it names, if any) and ``trajectory.json`` (control points,
T, case). Metadata record ``capaman``: versions, case, method, timestep, integrator, loop
constraint settings, servo gains, the log's start time and /tf rate, and the model's calibration
(``calibration``, ``calibration_gravity`` in m/s^2, ``calibration_unit_factor``; the attached
model is the calibrated one, so the record only says which it is). Attachments, metadata and
the scene are written first, so that a truncated log keeps them; messages follow in blocks while
the simulation runs, and the file is finalised whatever ends the run (completion, divergence,
Ctrl-C, SIGTERM), with a last metadata record ``capaman_status`` (``complete``, ``stopped_by``,
``steps``). The log is written under a temporary name beside its path and renamed onto it when
finalised, so two runs aimed at one path leave one valid log, and a run that fails to write (a
full disk) or stops before its first step leaves the previous file in place.

Reading (:func:`read_log`) goes through :mod:`.mcap_reader`: bounded, every CRC checked,
corruption an error and truncation a warning.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np

from ..errors import TrajectoryError
from ..fileio import (
    Terminated,
    WriteError,
    commit_temporary,
    json_text,
    remove_temporary,
    replaced_file,
    temporary_name,
)
from ..limits import limit_high
from .mcap_reader import LogCorrupt, LogError, LogTooLarge, read_mcap  # noqa: F401 (the readers' errors)
from .portable_model import ASSET_PREFIX
from .scene import TF_RATE, body_name, frame_transforms, scene_update, tf_stride

MODEL_ATTACHMENT = "capaman.xml"
TRAJECTORY_ATTACHMENT = "trajectory.json"
METADATA_NAME = "capaman"


@contextlib.contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM held back while the block runs and handed, when it ends, to the handlers
    that were set before. Python runs signal handlers in the main thread only, so only there is
    anything held (a thread mask would not do: another thread, the MCAP writer's, takes the signal)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {
        number: signal.signal(number, lambda signum, frame: caught.append(signum))
        for number in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, signal.SIG_DFL if handler is None else handler)
        if caught:
            signal.raise_signal(caught[0])


STATUS_NAME = "capaman_status"  # the last metadata record: complete, stopped_by, steps
JOINT_FIELDS = (
    "alpha_plan",
    "alpha_dot_plan",
    "alpha_ddot_plan",
    "alpha_sim",
    "alpha_dot_sim",
    "tau_analytic",
    "tau_inverse",
    "tau_sim",
)
ENERGY_FIELDS = ("mechanical_plan", "mechanical_sim", "power_analytic", "power_sim", "work_analytic", "work_sim")
TOPICS = ("/tf", "/scene", "/capaman/joints", "/capaman/energy", "/capaman/state")
STEP_TOPICS = ("/capaman/joints", "/capaman/energy", "/capaman/state")  # one message per recorded step
LOOP_FIELD = "loop_violation_nm"  # /capaman/joints: the largest loop-constraint error, in nm
NM_PER_M = 1e9


def _vector_schema(description: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3, "description": description}


_TIME = {"type": "number", "description": "simulation time from the start of the motion (s)"}
SCHEMAS = {
    "capaman.Joints": {
        "title": "capaman.Joints",
        "type": "object",
        "properties": {
            "t": _TIME,
            "alpha_plan": _vector_schema("planned crank angles (rad)"),
            "alpha_dot_plan": _vector_schema("planned crank rates (rad/s)"),
            "alpha_ddot_plan": _vector_schema("planned crank accelerations (rad/s^2)"),
            "alpha_sim": _vector_schema("simulated crank angles (rad)"),
            "alpha_dot_sim": _vector_schema("simulated crank rates (rad/s)"),
            "tau_analytic": _vector_schema("Newton-Euler crank torques of the plan (N m)"),
            "tau_inverse": _vector_schema("crank torques from MuJoCo's inverse dynamics of the plan (N m)"),
            "tau_sim": _vector_schema("crank torques the simulated servo applied (N m)"),
            LOOP_FIELD: {"type": "number", "description": "largest loop-constraint error (nm)"},
        },
    },
    "capaman.Energy": {
        "title": "capaman.Energy",
        "type": "object",
        "properties": {
            name: {"type": "number", "description": text}
            for name, text in (
                ("t", _TIME["description"]),
                ("mechanical_plan", "kinetic + potential energy of the planned state, MuJoCo (J)"),
                ("mechanical_sim", "kinetic + potential energy of the simulated state, MuJoCo (J)"),
                ("power_analytic", "sum of tau_analytic alpha_dot_plan (W)"),
                ("power_sim", "sum of tau_sim alpha_dot_sim (W)"),
                ("work_analytic", "running integral of power_analytic (J)"),
                ("work_sim", "running integral of power_sim (J)"),
            )
        },
    },
    "capaman.State": {
        "title": "capaman.State",
        "type": "object",
        "properties": {
            "t": _TIME,
            "qpos": {"type": "array", "items": {"type": "number"}, "description": "MuJoCo qpos"},
            "qvel": {"type": "array", "items": {"type": "number"}, "description": "MuJoCo qvel"},
        },
    },
}


class _SdkErrors(logging.Handler):
    """The first error the foxglove SDK logs while a log is open. Its writer never raises from a
    channel: on a full disk it logs one line per message and raises only when closed."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.first = None

    def emit(self, record):
        if self.first is None and "error" in record.getMessage().lower():
            self.first = record.getMessage()

    def reason(self, exc: BaseException | None = None) -> str:
        match = re.search(r'message: "([^"]+)"', self.first or "")
        if match:
            return match.group(1)
        return " ".join(str(exc or self.first or "the MCAP writer failed").split())[:200]

    def close(self):
        logging.getLogger("foxglove").removeHandler(self)
        super().close()


def _capture_sdk_errors() -> _SdkErrors:
    """Route the SDK's log records to Python logging (once per process, before its first sink)
    and collect them for one log, instead of thousands of lines on stderr."""
    import foxglove

    sdk = logging.getLogger("foxglove")
    sdk.propagate = False  # the records are the log's own business: reported once, as a WriteError
    handler = _SdkErrors()
    sdk.addHandler(handler)
    foxglove.set_log_level("WARNING")  # only the first call in a process has an effect
    return handler


def _nanoseconds(t: float) -> int:
    return int(round(float(t) * 1e9))


class ReplayLog:
    """Writes one replay's MCAP log; use as a context manager (the file is finalised on exit).

    ``model`` is the compiled model the run used, ``model_xml`` its exact MJCF text,
    ``trajectory`` the trajectory document (control_points, T, case), ``metadata`` flat
    key-value settings (written as strings; its ``timestep`` sets the /tf stride, else the
    model's). ``start_time_ns``, the log time of simulation time 0, defaults to the wall clock
    when the log is opened.
    """

    def __init__(
        self,
        path,
        model: mujoco.MjModel,
        model_xml: str,
        trajectory: dict,
        metadata: dict,
        start_time_ns: int | None = None,
        assets: dict | None = None,
    ):
        self.path, self.model = Path(path), model
        self.model_xml, self.trajectory, self.metadata = model_xml, trajectory, metadata
        self.start_time_ns = start_time_ns
        self.assets = dict(assets or {})  # {bare name: bytes}: the meshes and textures model_xml names
        self.data = mujoco.MjData(model)
        self.names = [body_name(model, b) for b in range(model.nbody)]
        timestep = float(metadata.get("timestep", model.opt.timestep))
        self.tf_stride = tf_stride(timestep, TF_RATE)
        self.tf_rate = 1.0 / (self.tf_stride * timestep)  # Hz
        self.steps = 0
        self._writer: Any = None  # the SDK's MCAPWriter while the log is open
        self._last: tuple[int, np.ndarray] | None = (
            None  # (log time ns, qpos) of the last step if its /tf is not written yet
        )
        self._temp: Path | None = None
        self._target: Path | None = None  # the file the log replaces: path with its links followed
        self._sdk_errors: _SdkErrors | None = None

    def __enter__(self) -> ReplayLog:
        """Open the log under a temporary name beside :attr:`path` (renamed onto it in
        :meth:`__exit__`; beside the file a link names, and a device or FIFO is refused), with the
        model, its assets, the trajectory and the metadata written first."""
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if self.start_time_ns is None:
            self.start_time_ns = time.time_ns()
        start = self.start_time_ns
        self._target = replaced_file(self.path)
        self._sdk_errors = _capture_sdk_errors()
        self._temp = temporary_name(self._target)
        try:
            self._target.parent.mkdir(parents=True, exist_ok=True)
            self.context = foxglove.Context()
            options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=256 * 1024)
            self._writer = foxglove.open_mcap(
                self._temp, allow_overwrite=False, context=self.context, writer_options=options
            )
            self._writer.attach(
                log_time=start,
                create_time=start,
                name=MODEL_ATTACHMENT,
                media_type="application/xml",
                data=self.model_xml.encode(),
            )
            for name, data in self.assets.items():
                self._writer.attach(
                    log_time=start,
                    create_time=start,
                    name=ASSET_PREFIX + name,
                    media_type="application/octet-stream",
                    data=data,
                )
            self._writer.attach(
                log_time=start,
                create_time=start,
                name=TRAJECTORY_ATTACHMENT,
                media_type="application/json",
                data=json_text(self.trajectory, None).encode(),
            )
            started = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(start // 10**9)) + f".{start % 10**9:09d}Z"
            self._writer.write_metadata(
                METADATA_NAME,
                {
                    **{k: str(v) for k, v in self.metadata.items()},
                    "log_start_time_ns": str(start),
                    "log_start_time_utc": started,
                    "tf_rate_hz": f"{self.tf_rate:g}",
                },
            )
        except (OSError, RuntimeError) as exc:  # RuntimeError: the SDK's FoxgloveError
            self._abandon()
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else self._sdk_errors.reason(exc)
            raise WriteError(f"cannot write {self.path}: {reason}") from None
        self.tf = FrameTransformsChannel("/tf", context=self.context)
        self.scene = SceneUpdateChannel("/scene", context=self.context)
        # the geometry never changes, but a viewer may clear it: sent now (a truncated log keeps
        # it) and again with every /tf message
        self.scene.log(scene_update(self.model, start), log_time=start)
        self._scene_ns = start
        self.json_channels = {
            topic: foxglove.Channel(
                topic,
                message_encoding="json",
                context=self.context,
                schema=foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(SCHEMAS[name]).encode()),
            )
            for topic, name in (
                ("/capaman/joints", "capaman.Joints"),
                ("/capaman/energy", "capaman.Energy"),
                ("/capaman/state", "capaman.State"),
            )
        }
        return self

    def log_time(self, t: float) -> int:
        """The log time (ns since the epoch) of simulation time ``t`` (s)."""
        if self.start_time_ns is None:
            raise RuntimeError("log_time of a log that is not open")
        return self.start_time_ns + _nanoseconds(t)

    def _write_tf(self, ns: int, qpos) -> None:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        self.tf.log(frame_transforms(self.model, self.data, ns, self.names), log_time=ns)
        if ns != self._scene_ns:
            self.scene.log(scene_update(self.model, ns), log_time=ns)
            self._scene_ns = ns

    def write_steps(self, t, qpos, qvel, joints: dict, energy: dict, loop_violation) -> None:
        """Messages of a block of steps: t (n,), qpos (n, nq), qvel (n, nv); ``joints`` maps
        :data:`JOINT_FIELDS` to (n, 3) arrays, ``energy`` :data:`ENERGY_FIELDS` to (n,) arrays.
        /tf goes at every ``tf_stride``-th step counted over the whole run, and at the last.
        Ctrl-C and SIGTERM wait for the block to be written: a step is in the log whole, on every
        topic, and counted in ``capaman_status`` (a signal between two messages of a step left
        the count one short of the state messages)."""
        with _signals_held():
            self._write_block(t, qpos, qvel, joints, energy, loop_violation)
        self._raise_if_failed()

    def _write_block(self, t, qpos, qvel, joints: dict, energy: dict, loop_violation) -> None:
        for i in range(len(t)):
            ns, ti = self.log_time(t[i]), float(t[i])
            if self.steps % self.tf_stride == 0:
                self._write_tf(ns, qpos[i])
                self._last = None
            else:
                self._last = (ns, np.array(qpos[i]))
            message = {"t": ti, **{name: [float(v) for v in joints[name][i]] for name in JOINT_FIELDS}}
            message[LOOP_FIELD] = float(loop_violation[i]) * NM_PER_M
            self.json_channels["/capaman/joints"].log(message, log_time=ns)
            self.json_channels["/capaman/energy"].log(
                {"t": ti, **{name: float(energy[name][i]) for name in ENERGY_FIELDS}}, log_time=ns
            )
            self.json_channels["/capaman/state"].log(
                {"t": ti, "qpos": qpos[i].tolist(), "qvel": qvel[i].tolist()}, log_time=ns
            )
            self.steps += 1

    def _raise_if_failed(self) -> None:
        """The SDK never raises from a channel: a write that failed (a full disk) is only logged."""
        if self._sdk_errors is not None and self._sdk_errors.first is not None:
            raise WriteError(f"cannot write {self.path}: {self._sdk_errors.reason()}")

    def __exit__(self, kind, value, tb) -> Literal[False]:
        """Finalise the log -- a last metadata record ``capaman_status`` says whether the run
        completed, what stopped it and how many steps were recorded -- and rename it onto
        :attr:`path`. A run that failed to write, or stopped before its first step, leaves the
        previous file at :attr:`path` as it was."""
        if self._writer is None:
            return False
        assert self._temp is not None and self._target is not None and self._sdk_errors is not None  # set on entry
        stopped = (
            ""
            if kind is None
            else "SIGTERM"
            if issubclass(kind, Terminated)
            else "SIGINT"
            if issubclass(kind, KeyboardInterrupt)
            else kind.__name__
        )
        try:
            if self._last is not None:  # the last recorded pose, whatever ended the run
                self._write_tf(*self._last)
                self._last = None
            self._writer.write_metadata(
                STATUS_NAME, {"complete": str(kind is None).lower(), "stopped_by": stopped, "steps": str(self.steps)}
            )
            self._writer.close()
            self._writer = None
            self._raise_if_failed()
            failed_to_write = kind is not None and issubclass(kind, (WriteError, OSError))
            if kind is None or (self.steps > 0 and not failed_to_write):
                commit_temporary(self._temp, self._target)
            else:
                remove_temporary(self._temp)
        except (OSError, RuntimeError, WriteError) as exc:
            self._abandon()
            if isinstance(exc, WriteError):
                raise
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else self._sdk_errors.reason(exc)
            raise WriteError(f"cannot write {self.path}: {reason}") from None
        finally:
            self._sdk_errors.close()
        return False

    def _abandon(self) -> None:
        """Drop the temporary file (the SDK's writer is closed as far as it can be)."""
        if self._writer is not None:
            try:
                self._writer.close()
            except RuntimeError:
                pass  # a writer that failed refuses to close cleanly; its file is removed below
            self._writer = None
        if self._temp is not None:
            remove_temporary(self._temp)

    @contextlib.contextmanager
    def recording(self, plan, inverse):
        """Open the log for a feedback-alone run of ``plan`` (a
        :class:`~capaman_sim.simulation.plan.PlannedMotion`) whose inverse replay is ``inverse``,
        and yield the run's ``on_block`` callback; the log is finalised when the block ends. Pass
        this method as the ``recorder`` of
        :func:`~capaman_sim.simulation.replay.replay_trajectory`."""
        with self:
            yield self.block_writer(plan, inverse.tau)

    def block_writer(self, plan, tau_inverse):
        """The ``on_block`` callback of :func:`~capaman_sim.simulation.dynamic.dynamic_replay` that
        writes each block of simulated steps with the plan, the analytic and the inverse torques,
        the mechanical energies and the running works beside them (the log must be open)."""
        from scipy.integrate import cumulative_trapezoid

        from ..simulation.assembly import mechanical_energy

        t = plan.t
        potential, kinetic = mechanical_energy(self.model, plan.qpos, plan.qvel)
        mechanical_plan = potential + kinetic
        power_plan = np.sum(plan.tau * plan.alpha_dot, axis=1)
        work_plan = cumulative_trapezoid(power_plan, t, initial=0.0)
        state = {"work": 0.0, "power": None, "t": None}
        crank_qpos, crank_dof = self._crank_indices()

        def write(tb, qpos_b, qvel_b, tau_b, energy_b, violation_b):
            index = int(np.searchsorted(t, tb[0]))
            rows = slice(index, index + len(tb))
            alpha, alpha_dot = qpos_b[:, crank_qpos], qvel_b[:, crank_dof]
            power = np.sum(tau_b * alpha_dot, axis=1)
            # the running work continues across blocks: prepend the previous block's last step
            times = np.concatenate([[tb[0] if state["t"] is None else state["t"]], tb])
            powers = np.concatenate([[power[0] if state["power"] is None else state["power"]], power])
            work = state["work"] + cumulative_trapezoid(powers, times)
            state.update(work=float(work[-1]), power=float(power[-1]), t=float(tb[-1]))
            joints = {
                "alpha_plan": plan.alpha[rows],
                "alpha_dot_plan": plan.alpha_dot[rows],
                "alpha_ddot_plan": plan.alpha_ddot[rows],
                "alpha_sim": alpha,
                "alpha_dot_sim": alpha_dot,
                "tau_analytic": plan.tau[rows],
                "tau_inverse": tau_inverse[rows],
                "tau_sim": tau_b,
            }
            energy = {
                "mechanical_plan": mechanical_plan[rows],
                "mechanical_sim": energy_b,
                "power_analytic": power_plan[rows],
                "power_sim": power,
                "work_analytic": work_plan[rows],
                "work_sim": work,
            }
            self.write_steps(tb, qpos_b, qvel_b, joints, energy, violation_b)

        return write

    def _crank_indices(self):
        """qpos and qvel indices of the three cranks (joints ``crank_1`` .. ``crank_3``)."""
        joints = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"crank_{k}") for k in (1, 2, 3)]
        return self.model.jnt_qposadr[joints], self.model.jnt_dofadr[joints]


@dataclass
class RecordedLog:
    """What a log holds, as read back by :func:`read_log`."""

    path: Path
    attachments: dict = field(default_factory=dict)  # name -> bytes
    metadata: dict = field(default_factory=dict)  # name -> {key: value}
    counts: dict = field(default_factory=dict)  # topic -> messages
    schemas: dict = field(default_factory=dict)  # topic -> schema name
    messages: dict = field(default_factory=dict)  # JSON topic -> list of (log_time ns, decoded dict)
    log_times: dict = field(default_factory=dict)  # topic -> list of ns
    truncated: bool = False
    problem: str = ""

    def series(self, topic: str, name: str) -> np.ndarray:
        """One field of a JSON topic over its messages, as an array."""
        return np.array([m[name] for _, m in self.messages.get(topic, [])], dtype=float)

    def times(self, topic: str) -> np.ndarray:
        """Simulation time (s) of each message of a JSON topic: its own ``t``, or (a log without
        it) its log time since the topic's first message."""
        messages = self.messages.get(topic, [])
        if messages and all("t" in m for _, m in messages):
            return np.array([m["t"] for _, m in messages], dtype=float)
        return np.array([ns - messages[0][0] for ns, _ in messages], dtype=float) / 1e9 if messages else np.zeros(0)

    @property
    def duration(self) -> float:
        """Simulated seconds the recorded states span (their own ``t``)."""
        t = self.times("/capaman/state")
        return float(t[-1] - t[0]) if len(t) else 0.0


def _count_values(log: RecordedLog, data: bytes, where: str) -> None:
    """Bound what decoding ``data`` allocates, before it is decoded: at most ``log_message_containers``
    lists and objects in one message, ``log_values`` values (commas, lists and objects) in all."""
    containers = data.count(b"[") + data.count(b"{")
    if containers > limit_high("log_message_containers"):
        raise LogTooLarge(
            f"{where} holds {containers:,} JSON lists and objects, more than the limit of "
            f"{limit_high('log_message_containers')}"
        )
    log.__dict__["_values"] = log.__dict__.get("_values", 0) + containers + data.count(b",")
    if log.__dict__["_values"] > limit_high("log_values"):
        raise LogTooLarge(f"{log.path}: more than {limit_high('log_values'):,} JSON values in its messages")


def read_log(path) -> RecordedLog:
    """Read every record of an MCAP log in one pass within the limits of
    :mod:`capaman_sim.limits`, checking every CRC it carries (:mod:`.mcap_reader`). A truncated
    file is read up to where it ends (``truncated`` is then True and ``problem`` says where);
    corruption raises :class:`LogCorrupt`, a size beyond a limit :class:`LogTooLarge`, a file that
    is not MCAP or a JSON message that does not decode :class:`LogError`, each in one line."""
    from ..trajectory import parse_json

    path = Path(path)
    log = RecordedLog(path=path)

    def on_message(channel, log_time, data):
        topic = channel.topic
        log.counts[topic] = log.counts.get(topic, 0) + 1
        log.log_times.setdefault(topic, []).append(log_time)
        if channel.message_encoding == "json" and topic in STEP_TOPICS:  # only what the package reads
            index = len(log.messages.setdefault(topic, []))
            _count_values(log, data, f"{path}: the {topic} message {index}")
            try:
                message = parse_json(data, f"{path}: the {topic} message {index}")
            except TrajectoryError as exc:
                raise LogError(str(exc)) from None
            if not isinstance(message, dict):
                raise LogError(f"{path}: the {topic} message {index} is not a JSON object")
            log.messages[topic].append((log_time, message))

    contents = read_mcap(path, on_message)
    for channel in contents.channels.values():
        schema = contents.schemas.get(channel.schema_id)
        log.schemas[channel.topic] = schema.name if schema is not None else ""
        log.counts.setdefault(channel.topic, 0)
    log.attachments, log.metadata = contents.attachments, contents.metadata
    log.truncated, log.problem = contents.truncated, contents.end
    return log


def require_replay_log(log: RecordedLog) -> None:
    """Raise :class:`LogError` unless ``log`` has what playback needs."""
    for name in (MODEL_ATTACHMENT, TRAJECTORY_ATTACHMENT):
        if name not in log.attachments:
            raise LogError(f"{log.path} lacks the attachment '{name}' (not a capaman replay log?)")
    if not log.counts.get("/capaman/state"):
        detail = " (the file is truncated before its first message)" if log.truncated else ""
        raise LogError(f"{log.path} has no /capaman/state messages{detail}")


def replay_log(
    path,
    model: mujoco.MjModel,
    model_xml: str,
    trajectory,
    settings,
    case_key=None,
    method: str = "initial",
    source: str = "",
    assets: dict | None = None,
    calibration=None,
) -> ReplayLog:
    """The :class:`ReplayLog` of the feedback-alone run of ``trajectory`` that ``settings`` (the
    run's :class:`~capaman_sim.simulation.settings.ReplaySettings`) describe: the trajectory
    document, and as metadata every setting of that run, the case, method, the model's
    calibration (:class:`~capaman_sim.calibration.Calibration`, if given) and versions.
    ``model_xml`` and ``assets`` are the model's self-contained form
    (:func:`~capaman_sim.recording.portable_model.portable_mjcf`, written under the same
    calibration), so that the log plays anywhere on the model that ran."""
    from ..versions import versions

    metadata = {
        "case": case_key if case_key is not None else "",
        "method": method,
        **settings.describe(model, "feedback"),
        "source": source,
    }
    if calibration is not None:
        metadata.update(
            {
                "calibration": calibration.name,
                "calibration_gravity": repr(calibration.gravity),
                "calibration_unit_factor": "" if calibration.unit_factor is None else repr(calibration.unit_factor),
            }
        )
    metadata.update({f"version_{k}": v for k, v in versions().items()})
    document = {"case": case_key, "method": method, **trajectory.to_dict()}
    return ReplayLog(path, model, model_xml, document, metadata, assets=assets)
