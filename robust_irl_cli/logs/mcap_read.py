"""Reading MCAP files robustly: one pass in file order, CRCs checked, damage salvaged and counted.

``scan_log(path, on_channel)`` walks a file with the ``mcap`` package's non-seeking
``StreamReader`` (record by record, chunks handed over whole) and breaks chunks up itself:
it checks each chunk's CRC, skips a corrupted chunk (counting the messages its message
index says were in it) and goes on, and stops at a truncation, keeping everything that
was complete. ``on_channel(channel, schema)`` is called once per channel when it first
appears and returns a handler ``(log_time_ns, publish_time_ns, payload) -> None`` for the
channel's messages, or ``None`` to skip them (they are counted, not parsed).

Every problem a user can cause with a file (missing, a directory, empty, not MCAP) is a
``UserError`` with one line; damage inside a readable file is recorded in the
:class:`ReadReport` instead.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader

from ..errors import UserError

MAGIC = b"\x89MCAP0\r\n"
Handler = Callable[[int, int, bytes], None]
OnChannel = Callable[[Channel, Schema | None], Handler | None]

# Anything the mcap package or a decompressor raises on a damaged file.
READ_ERRORS = (McapError, struct.error, OverflowError, RuntimeError, KeyError, ValueError,
               EOFError, MemoryError, IndexError, zlib.error)
try:  # pragma: no cover - optional
    import zstandard

    READ_ERRORS = READ_ERRORS + (zstandard.ZstdError,)
    _ZSTD = zstandard.ZstdDecompressor()
except ImportError:  # pragma: no cover
    zstandard = None
    _ZSTD = None


@dataclass
class ReadReport:
    """What one pass over a file saw and what it could not read."""

    path: str
    size: int = 0
    header: dict = field(default_factory=dict)
    messages: int = 0  # message records read intact
    messages_by_channel: Counter = field(default_factory=Counter)
    chunks: int = 0
    chunks_without_crc: int = 0  # chunks whose writer stored no CRC (damage there is undetectable)
    bad_chunks: list = field(default_factory=list)  # {"offset", "reason", "messages_lost"}
    lost_messages: int = 0  # known from message indexes of bad chunks
    truncated: bool = False
    stop_reason: str = ""  # why the pass ended early ("" if it reached the footer)
    data_crc_ok: bool | None = None
    summary_present: bool = False
    statistics: dict | None = None
    metadata: list = field(default_factory=list)  # [{"name", "data"}]
    attachments: list = field(default_factory=list)  # [{"name", "media_type", "size", "data"?}]
    channels: dict = field(default_factory=dict)  # id -> Channel
    schemas: dict = field(default_factory=dict)  # id -> Schema
    time_range: list = field(default_factory=lambda: [None, None])

    @property
    def healthy(self) -> bool:
        return not (self.truncated or self.bad_chunks or self.stop_reason or self.data_crc_ok is False)

    def problems(self) -> list[str]:
        out = []
        for b in self.bad_chunks:
            lost = b["messages_lost"]
            what = f"{lost} messages lost" if lost is not None else "its messages lost"
            out.append(f"chunk at byte {b['offset']}: {b['reason']} ({what})")
        if self.data_crc_ok is False:
            out.append("data section CRC mismatch")
        if self.stop_reason:
            out.append(self.stop_reason)
        return out


def check_file(path: str | Path) -> Path:
    """The one-line user errors: missing, a directory, empty, not MCAP."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: no such file")
    if p.is_dir():
        raise UserError(f"{p}: is a directory, not an MCAP log")
    try:
        with p.open("rb") as fh:
            head = fh.read(len(MAGIC))
    except OSError as exc:
        raise UserError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not head:
        raise UserError(f"{p}: empty file, not an MCAP log")
    if head != MAGIC:
        raise UserError(f"{p}: not an MCAP file (no MCAP magic at its start)")
    return p


def _decompress(chunk: Chunk) -> bytes:
    comp = chunk.compression
    if comp == "":
        return bytes(chunk.data)
    if comp == "zstd":
        if _ZSTD is None:
            raise RuntimeError("zstd-compressed chunk but zstandard is not installed")
        return _ZSTD.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if comp == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    raise ValueError(f"unknown chunk compression {comp!r}")


def scan_log(path: str | Path, on_channel: OnChannel | None = None, keep_attachments: bool = False) -> ReadReport:
    """One pass over ``path`` (see the module docstring). Raises ``UserError`` only for files
    that are not MCAP at all; damage is recorded in the returned report."""
    p = check_file(path)
    report = ReadReport(path=str(p), size=p.stat().st_size)
    handlers: dict[int, Handler | None] = {}
    counts = report.messages_by_channel
    t_lo, t_hi = None, None
    pending_bad: dict | None = None  # the last bad chunk, to count its lost messages
    unpack_msg = struct.Struct("<HIQQ").unpack_from
    unpack_rec = struct.Struct("<BQ").unpack_from

    def add_channel(ch: Channel) -> None:
        if ch.id in report.channels:
            return
        report.channels[ch.id] = ch
        schema = report.schemas.get(ch.schema_id)
        handlers[ch.id] = on_channel(ch, schema) if on_channel else None

    def add_schema(sc: Schema) -> None:
        report.schemas.setdefault(sc.id, sc)

    def on_message(cid: int, log_time: int, publish_time: int, data) -> None:
        nonlocal t_lo, t_hi
        report.messages += 1
        counts[cid] += 1
        if t_lo is None or log_time < t_lo:
            t_lo = log_time
        if t_hi is None or log_time > t_hi:
            t_hi = log_time
        h = handlers.get(cid)
        if h is not None:
            h(log_time, publish_time, data)

    def break_chunk(chunk: Chunk, offset: int) -> None:
        nonlocal pending_bad
        report.chunks += 1
        try:
            data = _decompress(chunk)
        except READ_ERRORS as exc:
            pending_bad = {"offset": offset, "reason": f"cannot decompress ({type(exc).__name__})",
                           "messages_lost": None}
            report.bad_chunks.append(pending_bad)
            return
        if chunk.uncompressed_crc == 0:
            report.chunks_without_crc += 1
        elif zlib.crc32(data) != chunk.uncompressed_crc:
            pending_bad = {"offset": offset, "reason": "CRC mismatch (corrupted)", "messages_lost": None}
            report.bad_chunks.append(pending_bad)
            return
        pending_bad = None
        mv = memoryview(data)
        pos, end = 0, len(data)
        # Messages are parsed first into a list so that a chunk damaged past its CRC
        # (impossible unless the CRC is absent) cannot deliver half its contents twice.
        while pos + 9 <= end:
            opcode, length = unpack_rec(mv, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end:
                raise ValueError("a record inside a chunk runs past the chunk's end")
            if opcode == 0x05:
                cid, _seq, log_time, publish_time = unpack_msg(mv, body)
                on_message(cid, log_time, publish_time, mv[body + 22:nxt])
            elif opcode == 0x03:
                from mcap.data_stream import ReadDataStream

                add_schema(Schema.read(ReadDataStream(io.BytesIO(bytes(mv[body:nxt])))))
            elif opcode == 0x04:
                from mcap.data_stream import ReadDataStream

                add_channel(Channel.read(ReadDataStream(io.BytesIO(bytes(mv[body:nxt])))))
            pos = nxt

    with p.open("rb", buffering=1 << 20) as fh:
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True)
        records = reader.records
        stream = getattr(reader, "_stream", None)
        offset = 8
        try:
            for rec in records:
                if isinstance(rec, Chunk):
                    break_chunk(rec, offset)
                elif isinstance(rec, MessageIndex):
                    if pending_bad is not None:
                        pending_bad["messages_lost"] = (pending_bad["messages_lost"] or 0) + len(rec.records)
                        report.lost_messages += len(rec.records)
                elif isinstance(rec, Message):
                    on_message(rec.channel_id, rec.log_time, rec.publish_time, rec.data)
                elif isinstance(rec, Channel):
                    add_channel(rec)
                elif isinstance(rec, Schema):
                    add_schema(rec)
                elif isinstance(rec, Header):
                    report.header = {"profile": rec.profile, "library": rec.library}
                elif isinstance(rec, Metadata):
                    if not any(m["name"] == rec.name and m["data"] == dict(rec.metadata) for m in report.metadata):
                        report.metadata.append({"name": rec.name, "data": dict(rec.metadata)})
                elif isinstance(rec, Attachment):
                    item = {"name": rec.name, "media_type": rec.media_type, "size": len(rec.data),
                            "log_time": rec.log_time}
                    if keep_attachments:
                        item["data"] = bytes(rec.data)
                    report.attachments.append(item)
                elif isinstance(rec, DataEnd):
                    # The stream reader has checked it (it raises on a mismatch).
                    report.data_crc_ok = True if rec.data_section_crc != 0 else None
                elif isinstance(rec, Statistics):
                    report.summary_present = True
                    report.statistics = {
                        "message_count": rec.message_count,
                        "channel_message_counts": dict(rec.channel_message_counts),
                        "message_start_time": rec.message_start_time,
                        "message_end_time": rec.message_end_time,
                    }
                elif isinstance(rec, Footer):
                    report.summary_present = report.summary_present or rec.summary_start != 0
                offset = stream.count if stream is not None else -1  # where the next record starts
        except READ_ERRORS as exc:
            name = type(exc).__name__
            if "CRC" in name or "crc" in str(exc).lower():
                report.data_crc_ok = False
                if not report.bad_chunks:
                    report.stop_reason = f"CRC check failed outside a chunk: {exc}"
            else:
                report.truncated = True
                report.stop_reason = (
                    f"truncated or damaged after {report.messages} messages "
                    f"({name}{': ' + str(exc) if str(exc) else ''})"
                )
    report.time_range = [t_lo, t_hi]
    return report
