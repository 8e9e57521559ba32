"""Robust MCAP reading: one pass in file order, CRCs checked, damage salvaged and counted.

``scan_log(path, on_channel)`` walks a file with the ``mcap`` package's non-seeking
``StreamReader`` (record by record, chunks handed over whole) and breaks chunks up itself:
it checks each chunk's CRC, skips a corrupted chunk (counting the messages its message
index says were in it) and goes on, and stops at a truncation, keeping everything that
was complete. The message indexes of good chunks are skipped unparsed (their bytes still
count towards the data section's CRC). ``on_channel(channel, schema)`` is called once per
channel when it first appears and returns a handler ``(log_time_ns, publish_time_ns,
payload) -> None`` for the channel's messages, or ``None`` to skip them (they are counted,
not parsed).

A handler with a ``batch`` attribute (not None) gets a chunk's messages of its channel at
once instead, as one :class:`bulk.Batch`. Each topic's messages reach their handlers in
file order, but the topics of a chunk are handed over one after the other: plain handlers
first (message by message, in file order), then the bulk ones. When two channels of one
topic meet in a chunk, their messages go one by one (``handler(...)``) to keep their order.

Every problem a user can cause with a file (missing, a directory, empty, not MCAP) is a
``UserError`` with one line; damage inside a readable file is recorded in the
:class:`ReadReport` instead.
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.opcode import Opcode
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
from .chunk_read import PIECE, ChunkRecords, decompress

MAGIC = b"\x89MCAP0\r\n"
Handler = Callable[[int, int, bytes], None]
OnChannel = Callable[[Channel, Schema | None], Handler | None]

# Anything the mcap package or a decompressor raises on a damaged file.
READ_ERRORS = (McapError, struct.error, OverflowError, RuntimeError, KeyError, ValueError,
               EOFError, MemoryError, IndexError, zlib.error)
try:  # pragma: no cover - optional
    import zstandard

    READ_ERRORS = READ_ERRORS + (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    zstandard = None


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
        return not (self.truncated or self.bad_chunks or self.stop_reason
                    or self.data_crc_ok is False or self.duplicate_chunks
                    or self.summary_crc_ok is False or self.count_mismatch)

    def problems(self) -> list[str]:
        out = []
        for b in self.bad_chunks:
            lost = b["messages_lost"]
            what = f"{lost} messages lost" if lost is not None else "its messages lost"
            out.append(f"chunk at byte {b['offset']}: {b['reason']} ({what})")
        for d in self.duplicate_chunks:
            out.append(f"chunk at byte {d['offset']} repeats an earlier chunk "
                       f"(skipped, {d['messages']} messages)")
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


def scan_log(path: str | Path, on_channel: OnChannel | None = None,
             keep_attachments: bool = False) -> ReadReport:
    """One pass over ``path`` (see the module docstring). Raises ``UserError`` only for files
    that are not MCAP at all; damage is recorded in the returned report."""
    p = check_file(path)
    scan = _LogScan(ReadReport(path=str(p), size=p.stat().st_size), on_channel, keep_attachments)
    report = scan.report
    with p.open("rb", buffering=1 << 20) as fh:
        # no record can be longer than the file: a damaged length field fails at once
        reader = _Reader(fh, lambda: scan.pending_bad is not None, report.size,
                         emit_chunks=True, validate_crcs=True,
                         record_size_limit=max(report.size, 64))
        try:
            scan.read_records(reader)
        except READ_ERRORS as exc:
            _record_stop(report, exc)
        if scan.footer is not None:
            _check_summary(fh, report, *scan.footer)
    report.time_range = scan.span
    return report


class _Reader(StreamReader):
    """The ``mcap`` package's ``StreamReader``, but a message index record is skipped (read
    past, so that the data section's CRC still covers it) unless ``wanted()``: only a bad
    chunk's indexes are of use, to count the messages it lost. The records generator asks
    for the next record only after the previous one was handled, so ``wanted`` sees the
    chunk before its indexes. The bytes skipped are those parsing would consume, so that a
    damaged length field leads where it always has, and an index that runs past the file's
    ``size`` is parsed, to fail as it always has. ``record_start``: where the last record
    read starts.
    (Overrides the private ``_read_record``; should a version of the package not call it,
    every index is parsed as before.)"""

    def __init__(self, fh, wanted: Callable[[], bool], size: int, **kwargs):
        super().__init__(fh, **kwargs)
        self._wanted = wanted
        self._size = size
        self.record_start: int | None = None

    def _read_record(self, opcode: int, length: int):
        self.record_start = self._stream.count - 9  # after the opcode and length
        if opcode == Opcode.MESSAGE_INDEX and not self._wanted() and self._skip_index(length):
            return None
        return super()._read_record(opcode, length)

    def _skip_index(self, length: int) -> bool:
        """Read past a message index record exactly as far as parsing it would (its own
        ``records_length`` decides, then the record's ``length`` if that is longer), in
        pieces; False (nothing read) when that cannot be told or would run past the file."""
        stream = self._stream
        peek = getattr(stream._stream, "peek", None)
        head = peek(6)[:6] if peek is not None else b""
        if len(head) < 6:
            return False
        (records_length,) = struct.unpack_from("<I", head, 2)  # after the channel id
        left = max(length, 6 + -(-records_length // 16) * 16)  # entries of 16 bytes
        if stream.count + left > self._size:
            return False
        while left > 0:
            left -= len(stream.read(min(left, PIECE)))
        return True


def _record_stop(report: ReadReport, exc: Exception) -> None:
    """Why the pass ended early: a CRC that failed outside a chunk, or a truncation."""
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


class _LogScan(ChunkRecords):
    """The state of one pass: the report it fills, each channel's handler, the time range,
    the chunks seen. One method per record type (``on_<record>(record, offset)``, offset: where
    the record starts in the file); the records of a chunk are broken out by
    :meth:`on_chunk`."""

    def __init__(self, report: ReadReport, on_channel: OnChannel | None, keep_attachments: bool):
        self.report = report
        self.on_channel = on_channel
        self.keep_attachments = keep_attachments
        self.handlers: dict[int, Handler | None] = {}
        self.counts = report.messages_by_channel
        self.span: list[int | None] = [None, None]  # earliest and latest log time read
        self.pending_bad: dict | None = None  # the last bad chunk, to count its lost messages
        self.seen_chunks: dict[tuple, int] = {}  # a chunk's identity -> its message count
        self.footer: tuple[int, Footer] | None = None  # (offset, record)
        self.add_message = self._message_adder()

    def read_records(self, reader: StreamReader) -> None:
        """Every record of the file in order; raises what the reader raises on damage."""
        handlers = {
            Chunk: self.on_chunk, MessageIndex: self.on_message_index,
            Message: self.on_message_record, Channel: self.on_channel_record,
            Schema: self.on_schema_record, Header: self.on_header, Metadata: self.on_metadata,
            Attachment: self.on_attachment, DataEnd: self.on_data_end,
            Statistics: self.on_statistics, Footer: self.on_footer,
        }
        stream = getattr(reader, "_stream", None)
        offset = len(MAGIC)  # the first record follows the magic
        for rec in reader.records:
            start = getattr(reader, "record_start", None)  # skipped records come in between
            handler = handlers.get(type(rec))
            if handler is not None:
                handler(rec, offset if start is None else start)
            offset = stream.count if stream is not None else -1  # where the next record starts

    # -- what chunks and the data section share ---------------------------------------------
    def add_channel(self, ch: Channel) -> None:
        if ch.id in self.report.channels:
            return
        self.report.channels[ch.id] = ch
        schema = self.report.schemas.get(ch.schema_id)
        self.handlers[ch.id] = self.on_channel(ch, schema) if self.on_channel else None

    def add_schema(self, sc: Schema) -> None:
        self.report.schemas.setdefault(sc.id, sc)

    def _message_adder(self) -> Callable[[int, int, int, bytes], None]:
        """``add_message(channel_id, log_time, publish_time, payload)``: count the message,
        widen the time range, hand it to its channel's handler. A closure over locals, not a
        method: it runs once per message."""
        report, counts, handlers, span = self.report, self.counts, self.handlers, self.span

        def add_message(cid: int, log_time: int, publish_time: int, data) -> None:
            report.messages += 1
            counts[cid] += 1
            if span[0] is None or log_time < span[0]:
                span[0] = log_time
            if span[1] is None or log_time > span[1]:
                span[1] = log_time
            h = handlers.get(cid)
            if h is not None:
                h(log_time, publish_time, data)

        return add_message

    # -- chunks -----------------------------------------------------------------------------
    def on_chunk(self, chunk: Chunk, offset: int) -> None:
        self.report.chunks += 1
        ident = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size,
                 chunk.uncompressed_crc, chunk.compression, zlib.crc32(chunk.data),
                 len(chunk.data))
        if ident in self.seen_chunks:  # the same bytes again (a duplicated record): read once
            self.report.duplicate_chunks.append({"offset": offset,
                                                 "messages": self.seen_chunks[ident]})
            self.pending_bad = None
            return
        data = self._checked_chunk_data(chunk, offset)
        if data is None:
            return
        self.pending_bad = None
        before = self.report.messages
        self._read_chunk_records(data)
        self.seen_chunks[ident] = self.report.messages - before

    def _checked_chunk_data(self, chunk: Chunk, offset: int) -> bytes | None:
        """The chunk's records, decompressed and CRC-checked; None (the chunk recorded as bad)
        when they cannot be had."""
        try:
            data = decompress(chunk)
        except READ_ERRORS as exc:
            self._bad_chunk(offset, f"cannot decompress ({type(exc).__name__})")
            return None
        if chunk.uncompressed_crc == 0:
            self.report.chunks_without_crc += 1
        elif zlib.crc32(data) != chunk.uncompressed_crc:
            self._bad_chunk(offset, "CRC mismatch (corrupted)")
            return None
        return data

    def _bad_chunk(self, offset: int, reason: str) -> None:
        self.pending_bad = {"offset": offset, "reason": reason, "messages_lost": None}
        self.report.bad_chunks.append(self.pending_bad)

    def on_message_index(self, rec: MessageIndex, offset: int) -> None:
        """A bad chunk's message indexes follow it: they say how many messages it lost."""
        if self.pending_bad is not None:
            lost = len(rec.records)
            self.pending_bad["messages_lost"] = (self.pending_bad["messages_lost"] or 0) + lost
            self.report.lost_messages += lost

    # -- records outside chunks -------------------------------------------------------------
    def on_message_record(self, rec: Message, offset: int) -> None:
        self.add_message(rec.channel_id, rec.log_time, rec.publish_time, rec.data)

    def on_channel_record(self, rec: Channel, offset: int) -> None:
        self.add_channel(rec)

    def on_schema_record(self, rec: Schema, offset: int) -> None:
        self.add_schema(rec)

    def on_header(self, rec: Header, offset: int) -> None:
        self.report.header = {"profile": rec.profile, "library": rec.library}

    def on_metadata(self, rec: Metadata, offset: int) -> None:
        item = {"name": rec.name, "data": dict(rec.metadata)}
        if item not in self.report.metadata:  # a repeated record is kept once
            self.report.metadata.append(item)

    def on_attachment(self, rec: Attachment, offset: int) -> None:
        item = {"name": rec.name, "media_type": rec.media_type, "size": len(rec.data),
                "log_time": rec.log_time}
        if self.keep_attachments:
            item["data"] = bytes(rec.data)
        self.report.attachments.append(item)

    def on_data_end(self, rec: DataEnd, offset: int) -> None:
        # The stream reader has checked it (it raises on a mismatch).
        self.report.data_crc_ok = True if rec.data_section_crc != 0 else None

    def on_statistics(self, rec: Statistics, offset: int) -> None:
        self.report.summary_present = True
        self.report.statistics = {
            "message_count": rec.message_count,
            "channel_message_counts": dict(rec.channel_message_counts),
            "message_start_time": rec.message_start_time,
            "message_end_time": rec.message_end_time,
        }

    def on_footer(self, rec: Footer, offset: int) -> None:
        self.report.summary_present = self.report.summary_present or rec.summary_start != 0
        self.footer = (offset, rec)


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
