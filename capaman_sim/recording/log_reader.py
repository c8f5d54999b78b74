"""Reading a capaman MCAP log back: every record in one bounded pass (:mod:`.mcap_reader`,
every CRC checked, corruption an error and truncation a warning), the JSON step messages
decoded within the limits of :mod:`capaman_sim.limits`. What the records mean is
:mod:`.log_format`'s."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import TrajectoryError
from ..limits import limit_high
from .log_format import MODEL_ATTACHMENT, STEP_TOPICS, TRAJECTORY_ATTACHMENT
from .mcap_reader import LogError, LogTooLarge, read_mcap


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
