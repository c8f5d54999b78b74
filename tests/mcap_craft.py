"""Crafted MCAP logs for the tests: a good log rewritten with one thing changed (with the
independent ``mcap`` writer, so every CRC is right and only the content is hostile), or its bytes
damaged (a flipped byte, a cut, a chunk that lies about its size)."""

from __future__ import annotations

import json
import struct

from mcap.writer import CompressionType, Writer

from capaman_sim.recording.log_reader import read_log

CHUNK = 0x06


def rewrite(source, target, attachments=None, metadata=None, state=None, extra_messages=(), drop_metadata=()):
    """``source`` written again to ``target``: attachments replaced or added ({name: bytes}, None
    removes), metadata records updated ({record: {key: value}}), and ``state(index, message)``
    returning the JSON object (or raw bytes) written for each /capaman/state message. ``extra_messages``:
    (topic, bytes) appended on a channel of their own."""
    log = read_log(source)
    names = dict(log.attachments)
    for name, data in (attachments or {}).items():
        if data is None:
            names.pop(name, None)
        else:
            names[name] = data
    records = {name: dict(values) for name, values in log.metadata.items() if name not in drop_metadata}
    for name, values in (metadata or {}).items():
        records.setdefault(name, {}).update(values)
        records[name] = {k: v for k, v in records[name].items() if v is not None}
    with open(target, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start()
        for name, data in names.items():
            writer.add_attachment(
                create_time=0, log_time=0, name=name, media_type="application/octet-stream", data=data
            )
        for name, values in records.items():
            writer.add_metadata(name, values)
        schema = writer.register_schema("capaman.State", "jsonschema", b"{}")
        channels = {topic: writer.register_channel(topic, "json", schema) for topic in log.messages}
        for topic, messages in log.messages.items():
            for index, (log_time, message) in enumerate(messages):
                if topic == "/capaman/state" and state is not None:
                    message = state(index, message)
                data = message if isinstance(message, bytes) else json.dumps(message).encode()
                writer.add_message(channels[topic], log_time=log_time, data=data, publish_time=log_time)
        for topic, data in extra_messages:
            channel = writer.register_channel(topic, "json", schema)
            writer.add_message(channel, log_time=0, data=data, publish_time=0)
        writer.finish()
    return target


def replace_bytes(source, target, old: bytes, new: bytes):
    """``source`` with the first ``old`` replaced by ``new`` (same length), nothing else changed."""
    data = source.read_bytes()
    assert len(old) == len(new) and old in data
    target.write_bytes(data.replace(old, new, 1))
    return target


def top_records(data: bytes):
    """(offset, opcode, length) of every top-level record."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, length))
        if opcode == 0x02:  # footer
            break
        pos += 9 + length
    return out


def lie_about_chunk_size(source, target, factor: float = 0.5):
    """``source`` with its first chunk declaring ``factor`` times its true uncompressed size."""
    data = bytearray(source.read_bytes())
    offset = next(pos for pos, opcode, _ in top_records(bytes(data)) if opcode == CHUNK)
    field = offset + 9 + 16  # after message_start_time and message_end_time
    size = struct.unpack_from("<Q", data, field)[0]
    struct.pack_into("<Q", data, field, int(size * factor))
    target.write_bytes(bytes(data))
    return target
