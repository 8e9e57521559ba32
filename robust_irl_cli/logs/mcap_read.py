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
    duplicate_chunks: list = field(default_factory=list)  # {"offset", "messages"}: repeats, skipped
    summary_crc_ok: bool | None = None  # None: no summary, or no CRC stored
    count_mismatch: str = ""  # the summary's statistics disagree with what was read

    @property
    def healthy(self) -> bool:
        return not (self.truncated or self.bad_chunks or self.stop_reason or self.data_crc_ok is False
                    or self.duplicate_chunks or self.summary_crc_ok is False or self.count_mismatch)

    def problems(self) -> list[str]:
        out = []
        for b in self.bad_chunks:
            lost = b["messages_lost"]
            what = f"{lost} messages lost" if lost is not None else "its messages lost"
            out.append(f"chunk at byte {b['offset']}: {b['reason']} ({what})")
        for d in self.duplicate_chunks:
            out.append(f"chunk at byte {d['offset']} repeats an earlier chunk (skipped, {d['messages']} messages)")
        if self.data_crc_ok is False:
            out.append("data section CRC mismatch")
        if self.summary_crc_ok is False:
            out.append("summary section CRC mismatch (its statistics and indexes are not trusted)")
        if self.count_mismatch:
            out.append(self.count_mismatch)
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


PIECE = 1 << 20  # decompress in pieces: memory grows with the data there is, not with a size field


def _decompress(chunk: Chunk) -> bytes:
    """A chunk's records. The output is never allowed past the chunk's stated uncompressed
    size, and is produced piece by piece, so a damaged size field cannot make the reader
    allocate more than the data actually decompresses to."""
    comp = chunk.compression
    size = chunk.uncompressed_size
    if comp == "":
        return bytes(chunk.data)  # the CRC (when there is one) decides
    if comp == "zstd":
        if _ZSTD is None:
            raise RuntimeError("zstd-compressed chunk but zstandard is not installed")
        reader = _ZSTD.stream_reader(io.BytesIO(chunk.data), read_across_frames=False)
        parts, got = [], 0
        while got < size:
            piece = reader.read(min(PIECE, size - got))
            if not piece:
                break
            parts.append(piece)
            got += len(piece)
        if got == size and reader.read(1):
            raise ValueError(f"chunk decompresses to more than the {size} bytes its header says")
        return b"".join(parts)  # shorter than said: the CRC (when there is one) decides
    if comp == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
        out = dec.decompress(bytes(chunk.data), max_length=size)
        if len(out) == size and not dec.eof and dec.decompress(b"", max_length=1):
            raise ValueError(f"chunk decompresses to more than the {size} bytes its header says")
        return out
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

    seen_chunks: dict[tuple, int] = {}  # a chunk's identity -> its message count

    def break_chunk(chunk: Chunk, offset: int) -> None:
        nonlocal pending_bad
        report.chunks += 1
        ident = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size,
                 chunk.uncompressed_crc, chunk.compression, zlib.crc32(chunk.data), len(chunk.data))
        if ident in seen_chunks:  # the same bytes again (a duplicated record): read once
            report.duplicate_chunks.append({"offset": offset, "messages": seen_chunks[ident]})
            pending_bad = None
            return
        before = report.messages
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
        seen_chunks[ident] = report.messages - before

    with p.open("rb", buffering=1 << 20) as fh:
        # no record can be longer than the file: a damaged length field fails at once
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True, record_size_limit=max(report.size, 64))
        records = reader.records
        stream = getattr(reader, "_stream", None)
        offset = 8
        footer = None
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
                    footer = (offset, rec)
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
        if footer is not None:
            _check_summary(fh, report, *footer)
    report.time_range = [t_lo, t_hi]
    return report


def _check_summary(fh, report: ReadReport, footer_offset: int, footer: Footer) -> None:
    """The summary's CRC, then (if it holds) its statistics against what the pass read: a
    missing or repeated chunk that no CRC covers shows up as a count that disagrees."""
    start = footer.summary_start
    if start and footer.summary_crc and 8 <= start <= footer_offset:
        end = footer_offset + 1 + 8 + 8 + 8  # through the footer's summary_offset_start field
        fh.seek(start)
        crc = 0
        left = end - start
        while left > 0:
            b = fh.read(min(left, 1 << 20))
            if not b:
                break
            crc = zlib.crc32(b, crc)
            left -= len(b)
        report.summary_crc_ok = left == 0 and crc == footer.summary_crc
    stats = report.statistics
    if stats is None or report.summary_crc_ok is False or report.truncated or report.stop_reason:
        return
    read = report.messages + report.lost_messages
    if report.bad_chunks and any(b["messages_lost"] is None for b in report.bad_chunks):
        return  # lost messages not known: the counts cannot be compared
    said = stats["message_count"]
    per = {int(k): int(v) for k, v in stats["channel_message_counts"].items()}
    # lost messages are not attributed to channels: compare per channel only without them
    by_channel = None if report.bad_chunks else dict(report.messages_by_channel)
    if said != read or (by_channel is not None and per and
                        any(per.get(c, 0) != n for c, n in by_channel.items() if n)):
        report.count_mismatch = (f"the summary counts {said} messages but {read} were found "
                                 "(a chunk or message missing or repeated?)")
