"""A bounded, corruption-aware walk over the records of an MCAP file.

It reads the file's top-level records itself (opcode u8, length u64) and hands each record's
body, already read in full, to the ``mcap`` package's record parsers, which gives what the
``mcap`` StreamReader lacks:

* **bounds before allocation**: a record's declared length is checked against the limits of
  :mod:`capaman_sim.limits` before its bytes are read, a chunk's uncompressed size before it is
  decompressed, and decompression itself is bounded (python-zstandard ignores its output bound
  when the frame header declares a content size); each message, the message count and the total
  decompressed bytes are bounded; a parser only ever sees one record's bytes, so an inner length
  that lies cannot make it allocate more than that record;
* **every CRC the file carries is checked**: attachments (``mcap`` skips theirs), chunks, the data
  section (DataEnd) and the summary (``mcap`` skips it); a CRC of 0 means "not computed";
* **corruption is told from truncation**: a record whose bytes are all there but fail a CRC or do
  not decode is corruption (:class:`LogCorrupt`); a record that runs past the end of the file is
  truncation -- unless the file ends with a valid footer and magic, for then a length lied. A
  truncated file yields what was complete, and says where it ends.

A CRC detects damage, not a forgery: a crafted file can carry right CRCs, which is why a log's
contents are also validated like command-line input (:mod:`capaman_sim.recording.playback`).
Exceptions are caught by type: ``struct.error``, ``mcap.exceptions.McapError`` (a parser running
out of a body), ``UnicodeDecodeError``, ``zstandard.ZstdError``, lz4's ``RuntimeError``.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import CapamanError
from ..limits import limit_high

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_TAIL = 9 + 20 + len(MAGIC)  # a Footer record (opcode, length, 8 + 8 + 4 bytes) then the magic
_UNFINISHED = 2**64 - 1  # the length foxglove's writer leaves on a chunk it has not finished


class LogError(CapamanError):
    """A file that is not a readable capaman MCAP log."""


class LogCorrupt(LogError):
    """Bytes that are present but wrong: a CRC mismatch or a record that does not decode."""


class LogTooLarge(LogError):
    """A declared or decompressed size beyond the limits of :mod:`capaman_sim.limits`."""


@dataclass
class McapContents:
    """What :func:`read_mcap` found besides the messages it handed on."""

    path: Path
    attachments: dict = field(default_factory=dict)  # name -> bytes (CRC checked)
    metadata: dict = field(default_factory=dict)  # name -> {key: value}
    schemas: dict = field(default_factory=dict)  # id -> mcap.records.Schema
    channels: dict = field(default_factory=dict)  # id -> mcap.records.Channel
    messages: int = 0
    decompressed_bytes: int = 0
    truncated: bool = False
    end: str = ""  # where a truncated file ends, in words


def _parse(cls, body: bytes, *args):
    from mcap.data_stream import ReadDataStream

    return cls.read(ReadDataStream(io.BytesIO(body)), *args)


def _decompress(chunk, limit: int, where: str) -> bytes:
    """The chunk's records, never more than ``limit`` + 1 bytes produced."""
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        import zstandard

        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
        parts, total = [], 0
        try:
            while total <= limit:
                part = reader.read(min(1 << 20, limit + 1 - total))
                if not part:
                    break
                parts.append(part)
                total += len(part)
        except zstandard.ZstdError as exc:
            raise LogCorrupt(f"{where} does not decompress (zstd: {exc})") from None
        data = b"".join(parts)
    elif chunk.compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise LogError(f"{where} is lz4-compressed, which needs the 'lz4' package") from None
        try:
            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=limit + 1)
        except RuntimeError as exc:  # lz4.frame's only error type
            raise LogCorrupt(f"{where} does not decompress (lz4: {exc})") from None
    else:
        raise LogCorrupt(f"{where} has an unknown compression {chunk.compression[:20]!r}")
    if len(data) != chunk.uncompressed_size:
        got = f"more than {limit}" if len(data) > limit else str(len(data))
        raise LogCorrupt(f"{where} decompresses to {got} bytes, not the {chunk.uncompressed_size} it declares")
    return data


class _Walk:
    """One pass over a file; ``on_message(channel, log_time, data)`` receives every message."""

    def __init__(self, path: Path, stream, size: int, on_message):
        self.path, self.stream, self.size, self.on_message = path, stream, size, on_message
        self.contents = McapContents(path=path)
        self.first_time = self.last_time = None
        self.data_crc, self.summary_crc, self.in_data = 0, 0, True  # set by run()

    def truncated(self, what: str, ends_complete: bool, offset: int) -> McapContents:
        if ends_complete:  # the file has its footer: a length must have lied
            raise LogCorrupt(
                f"{self.path} is corrupt: the record at byte {offset} runs past the end of the file, "
                "yet the file ends with its footer"
            )
        self.contents.truncated = True
        where = (
            "no message"
            if self.last_time is None
            else f"messages complete up to t = {(self.last_time - self.first_time) / 1e9:.4f} s after the first"
        )
        self.contents.end = f"the file ends early at byte {self.size:,}, {what}; {where}"
        return self.contents

    def message(self, body: bytes, length: int, where: str) -> None:
        from mcap.records import Message

        if length - 22 > limit_high("log_message_bytes"):
            raise LogTooLarge(
                f"{self.path}: a message of {length - 22:,} bytes {where}, more than the limit of "
                f"{limit_high('log_message_bytes'):,}"
            )
        if self.contents.messages >= limit_high("log_messages"):
            raise LogTooLarge(f"{self.path}: more than {limit_high('log_messages'):,} messages")
        message = _parse(Message, body, length)
        channel = self.contents.channels.get(message.channel_id)
        if channel is None:
            raise LogCorrupt(f"{self.path} is corrupt: a message {where} is on an undeclared channel")
        self.contents.messages += 1
        self.first_time = message.log_time if self.first_time is None else min(self.first_time, message.log_time)
        self.last_time = message.log_time if self.last_time is None else max(self.last_time, message.log_time)
        self.on_message(channel, message.log_time, message.data)

    def chunk_records(self, data: bytes, offset: int) -> None:
        """Schemas, channels and messages inside one decompressed (CRC-checked) chunk."""
        from mcap.opcode import Opcode
        from mcap.records import Channel, Schema

        pos, end = 0, len(data)
        while pos < end:
            if end - pos < 9:
                raise LogCorrupt(f"{self.path} is corrupt: the chunk at byte {offset} ends inside a record header")
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if length > end - pos - 9:
                raise LogCorrupt(f"{self.path} is corrupt: a record in the chunk at byte {offset} overruns the chunk")
            body = data[pos + 9 : pos + 9 + length]
            if opcode == Opcode.MESSAGE:
                self.message(body, length, f"in the chunk at byte {offset}")
            elif opcode == Opcode.CHANNEL:
                channel = _parse(Channel, body)
                self.contents.channels[channel.id] = channel
            elif opcode == Opcode.SCHEMA:
                schema = _parse(Schema, body)
                self.contents.schemas[schema.id] = schema
            pos += 9 + length

    def run(self) -> McapContents:
        """Walk the records from the magic to the footer (or to where the file ends)."""
        from mcap.exceptions import McapError
        from mcap.opcode import Opcode

        stream, size, path = self.stream, self.size, self.path
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogError(f"{path} is not an MCAP file")
        ends_complete = self._ends_complete()
        self.data_crc = zlib.crc32(MAGIC)  # the data section's CRC covers the magic too
        self.in_data, self.summary_crc, offset = True, 0, len(MAGIC)
        while True:
            head = stream.read(9)
            if len(head) < 9:
                section = "data section" if self.in_data else "summary"
                return self.truncated(
                    f"inside the record header at byte {offset:,}"
                    if head
                    else f"at a record boundary, before the end of the {section}",
                    ends_complete,
                    offset,
                )
            opcode, length = struct.unpack("<BQ", head)
            try:
                name = Opcode(opcode).name
            except ValueError:
                name = f"record 0x{opcode:02x}"
            if offset + 9 + length > size:  # a cut file or a writer that stopped; with a footer, a lie
                unfinished = "unfinished " if length == _UNFINISHED else ""
                return self.truncated(f"inside the {unfinished}{name} record at byte {offset:,}", ends_complete, offset)
            if length > limit_high("log_record_bytes"):
                raise LogTooLarge(
                    f"{path}: the {name} record at byte {offset:,} has {length:,} bytes, more than the "
                    f"limit of {limit_high('log_record_bytes'):,}"
                )
            body = stream.read(length)
            if len(body) < length:  # the file shrank while being read
                return self.truncated(f"inside the {name} record at byte {offset:,}", ends_complete, offset)
            if self.in_data and opcode != Opcode.DATA_END:
                self.data_crc = zlib.crc32(body, zlib.crc32(head, self.data_crc))
            elif not self.in_data:  # the summary CRC runs up to the footer's summary_crc field
                covered = body[:16] if opcode == Opcode.FOOTER else body
                self.summary_crc = zlib.crc32(covered, zlib.crc32(head, self.summary_crc))
            try:
                if self.record(opcode, body, length, offset):
                    return self.closing()
            except (struct.error, McapError, UnicodeDecodeError) as exc:
                raise LogCorrupt(
                    f"{path} is corrupt: the {name} record at byte {offset:,} does not decode ({type(exc).__name__})"
                ) from None
            offset += 9 + length

    def _ends_complete(self) -> bool:
        """Whether the file ends with a Footer record and the magic (the stream is left after
        the opening magic)."""
        from mcap.opcode import Opcode

        if self.size < len(MAGIC) + _FOOTER_TAIL:
            return False
        self.stream.seek(self.size - _FOOTER_TAIL)
        tail = self.stream.read(_FOOTER_TAIL)
        self.stream.seek(len(MAGIC))
        return tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER and tail[1:9] == struct.pack("<Q", 20)

    def record(self, opcode: int, body: bytes, length: int, offset: int) -> bool:
        """Take one top-level record whose bytes are all there; True at the footer."""
        from mcap.opcode import Opcode
        from mcap.records import Attachment, Channel, Chunk, Footer, Header, Metadata, Schema

        path, contents = self.path, self.contents
        if opcode == Opcode.HEADER:
            _parse(Header, body)
        elif opcode == Opcode.ATTACHMENT:
            self.attachment(_parse(Attachment, body), body, offset)
        elif opcode == Opcode.METADATA:
            metadata = _parse(Metadata, body)
            contents.metadata[metadata.name] = dict(metadata.metadata)
        elif opcode == Opcode.CHUNK:
            self.chunk(_parse(Chunk, body), offset)
        elif opcode == Opcode.SCHEMA:
            schema = _parse(Schema, body)
            contents.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = _parse(Channel, body)
            contents.channels[channel.id] = channel
        elif opcode == Opcode.DATA_END:
            stored = struct.unpack_from("<I", body)[0]
            if stored and stored != self.data_crc:
                raise LogCorrupt(f"{path} is corrupt: its data section fails its CRC (DataEnd)")
            self.in_data, self.summary_crc = False, 0
        elif opcode == Opcode.FOOTER:
            footer = _parse(Footer, body)
            if footer.summary_crc and footer.summary_start and footer.summary_crc != self.summary_crc:
                raise LogCorrupt(f"{path} is corrupt: its summary section fails its CRC")
            return True
        elif opcode == Opcode.MESSAGE:  # foxglove chunks its messages; accept loose ones all the same
            self.message(body, length, f"at byte {offset:,}")
        elif opcode in (
            Opcode.MESSAGE_INDEX,
            Opcode.CHUNK_INDEX,
            Opcode.ATTACHMENT_INDEX,
            Opcode.METADATA_INDEX,
            Opcode.STATISTICS,
            Opcode.SUMMARY_OFFSET,
        ):
            pass  # indexes: this reader does not seek
        elif opcode < 0x80:  # 0x80-0xff are the spec's user-defined records: skipped
            raise LogCorrupt(f"{path} is corrupt: unknown record type 0x{opcode:02x} at byte {offset:,}")
        return False

    def attachment(self, attachment, body: bytes, offset: int) -> None:
        stored = struct.unpack_from("<I", body, len(body) - 4)[0]
        if stored and zlib.crc32(body[:-4]) != stored:
            raise LogCorrupt(
                f"{self.path} is corrupt: the attachment {attachment.name[:60]!r} at byte {offset:,} fails its CRC"
            )
        if len(attachment.data) > limit_high("log_attachment_bytes"):
            raise LogTooLarge(
                f"{self.path}: the attachment {attachment.name[:60]!r} has {len(attachment.data):,} bytes, "
                f"more than the limit of {limit_high('log_attachment_bytes'):,}"
            )
        if attachment.name in self.contents.attachments:
            raise LogCorrupt(f"{self.path} is corrupt: two attachments are named {attachment.name[:60]!r}")
        self.contents.attachments[attachment.name] = attachment.data

    def chunk(self, chunk, offset: int) -> None:
        where = f"{self.path} is corrupt: the chunk at byte {offset:,}"
        if chunk.uncompressed_size > limit_high("log_chunk_bytes"):
            raise LogTooLarge(
                f"{self.path}: the chunk at byte {offset:,} declares {chunk.uncompressed_size:,} bytes "
                f"uncompressed, more than the limit of {limit_high('log_chunk_bytes'):,}"
            )
        if self.contents.decompressed_bytes + chunk.uncompressed_size > limit_high("log_total_bytes"):
            raise LogTooLarge(f"{self.path}: more than {limit_high('log_total_bytes'):,} bytes of messages")
        records = _decompress(chunk, chunk.uncompressed_size, where)
        if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
            raise LogCorrupt(f"{where} fails its CRC")
        self.contents.decompressed_bytes += len(records)
        self.chunk_records(records, offset)

    def closing(self) -> McapContents:
        closing = self.stream.read(len(MAGIC) + 1)
        if closing != MAGIC:
            if len(closing) < len(MAGIC) and MAGIC.startswith(closing):
                self.contents.truncated = True  # every record is there; only the closing magic is cut
                self.contents.end = f"the file ends early at byte {self.size:,}, inside its closing magic"
            else:
                raise LogCorrupt(f"{self.path} is corrupt: no MCAP magic after its footer")
        return self.contents


def read_mcap(path, on_message) -> McapContents:
    """Walk the MCAP file ``path`` within the limits, calling ``on_message(channel, log_time ns,
    data bytes)`` for every message in file order. Returns attachments, metadata, schemas and
    channels; a truncated file is returned with ``truncated`` True and ``end`` saying where it
    ends. Raises :class:`LogError`, :class:`LogCorrupt` or :class:`LogTooLarge`, one line each."""
    path = Path(path)
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise LogError(f"cannot open {path}: {exc.strerror}") from None
    with stream:
        try:
            import os

            size = os.fstat(stream.fileno()).st_size
            if size > limit_high("log_bytes"):
                raise LogTooLarge(f"{path} has {size:,} bytes, more than the limit of {limit_high('log_bytes'):,}")
            return _Walk(path, stream, size, on_message).run()
        except OSError as exc:
            raise LogError(f"cannot read {path}: {exc.strerror}") from None
