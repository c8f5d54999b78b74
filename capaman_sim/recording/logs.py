"""Writing the MCAP log of a replay, for Foxglove (what it holds: :mod:`.log_format`).

Written with ``foxglove-sdk`` (chunked, zstd-compressed, indexed, with chunk CRCs) and read back
by :mod:`.log_reader`. ``log_time`` is wall-clock time: the moment the recording opened, just
before the run (metadata ``log_start_time_ns``), plus simulation time, so Foxglove's timeline
shows when the run happened. Every JSON message also carries ``t``, the simulation time in
seconds, so its series need no log time at all.

Attachments, metadata and the scene are written first, so that a truncated log keeps them;
messages follow in blocks while the simulation runs, and the file is finalised whatever ends the
run (completion, divergence, Ctrl-C, SIGTERM), with a last metadata record ``capaman_status``.
The log is written under a temporary name beside its path and renamed onto it when finalised, so
two runs aimed at one path leave one valid log, and a run that fails to write (a full disk) or
stops before its first step leaves the previous file in place.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import signal
import threading
import time
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np

from ..fileio import (
    Terminated,
    WriteError,
    commit_temporary,
    json_text,
    remove_temporary,
    replaced_file,
    temporary_name,
)
from .log_format import (
    ENERGY_FIELDS,
    JOINT_FIELDS,
    LOOP_FIELD,
    METADATA_NAME,
    MODEL_ATTACHMENT,
    NM_PER_M,
    SCHEMAS,
    STATUS_NAME,
    TRAJECTORY_ATTACHMENT,
)
from .portable_model import ASSET_PREFIX
from .scene import TF_RATE, body_name, frame_transforms, scene_update, tf_stride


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
