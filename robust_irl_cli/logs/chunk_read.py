"""Inside a chunk: its records decompressed (with bounded memory) and broken up, runs of
message records counted and handed to their channels' handlers in bulk (see
:mod:`mcap_read`'s docstring for the order handlers see them in)."""

from __future__ import annotations

import io
import struct

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Schema

from .bulk import Batch, rows

try:  # pragma: no cover - optional
    import zstandard

    _ZSTD = zstandard.ZstdDecompressor()
except ImportError:  # pragma: no cover
    _ZSTD = None

PIECE = 1 << 20  # decompress in pieces: memory grows with the data there is, not with a size field


def decompress(chunk: Chunk) -> bytes:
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


_UNPACK_RECORD = struct.Struct("<BQ").unpack_from  # opcode, length
_UNPACK_MESSAGE = struct.Struct("<HIQQ").unpack_from  # channel id, sequence, log and publish time
# a message record's opcode, length and header, as numpy reads a run of them
_MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                          ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])


class ChunkRecords:
    """The chunk half of ``mcap_read._LogScan``: needs its ``report``, ``counts``, ``span``,
    ``handlers``, ``add_message``, ``add_schema`` and ``add_channel``."""

    def _read_chunk_records(self, data: bytes) -> None:
        """The schema, channel and message records of one chunk's decompressed bytes. Runs
        of message records are handed over in bulk (:meth:`_deliver`) when a schema or
        channel record (or a message too short for its header) interrupts them, at the
        chunk's end, and before an error is raised."""
        mv = memoryview(data)
        unpack_record = _UNPACK_RECORD  # a local: the loop is hot
        pos, end = 0, len(mv)
        run: list[int] = []  # where the pending message records start
        while pos + 9 <= end:
            opcode, length = unpack_record(mv, pos)
            nxt = pos + 9 + length
            if nxt > end:
                self._deliver(data, run)
                raise ValueError("a record inside a chunk runs past the chunk's end")
            if opcode == 0x05 and length >= 22:  # message
                run.append(pos)
            elif opcode in (0x03, 0x04, 0x05):
                self._deliver(data, run)
                run = []
                self._chunk_record(opcode, mv, pos + 9, nxt)
            pos = nxt
        self._deliver(data, run)

    def _chunk_record(self, opcode: int, mv: memoryview, body: int, nxt: int) -> None:
        """A schema or channel record, or a message record too short for its header (which
        borrows the bytes that follow, as it always has)."""
        if opcode == 0x05:
            cid, _seq, log_time, publish_time = _UNPACK_MESSAGE(mv, body)
            self.add_message(cid, log_time, publish_time, mv[body + 22:nxt])
        elif opcode == 0x03:
            self.add_schema(Schema.read(ReadDataStream(io.BytesIO(bytes(mv[body:nxt])))))
        else:
            self.add_channel(Channel.read(ReadDataStream(io.BytesIO(bytes(mv[body:nxt])))))

    def _deliver(self, data: bytes, run: list[int]) -> None:
        """The message records starting at ``run`` (offsets into ``data``): counted, then
        handed to their handlers (see the module docstring). Should a plain handler raise,
        the messages after its one are neither counted nor handed over, as when each
        message is added alone."""
        if not run:
            return
        u8 = np.frombuffer(data, np.uint8)
        at = np.asarray(run, dtype=np.int64)
        head = rows(u8, at, _MESSAGE_HEAD.itemsize, _MESSAGE_HEAD).reshape(-1)
        cid = head["channel"]
        batch = Batch(data, u8, head["log_time"], head["publish_time"], at + 31,
                      at + 9 + head["length"].astype(np.int64))
        plain, bulk = self._handlers_of(cid)
        failed = self._deliver_plain(batch, cid, plain) if plain else None
        done = cid.size if failed is None else failed[0] + 1
        self._count(cid[:done], batch.log_time[:done])
        for c in bulk:
            sel = np.flatnonzero(cid[:done] == c)
            if sel.size:
                self.handlers[c].batch(batch.take(sel))
        if failed is not None:
            raise failed[1]

    def _handlers_of(self, cid: np.ndarray) -> tuple[list[int], list[int]]:
        """The channels of ``cid`` whose messages go one by one, and those that go in bulk."""
        by_topic: dict[str, list[int]] = {}
        for c in np.unique(cid).tolist():
            if self.handlers.get(c) is not None:
                by_topic.setdefault(self.report.channels[c].topic, []).append(c)
        plain, bulk = [], []
        for chans in by_topic.values():
            if len(chans) == 1 and getattr(self.handlers[chans[0]], "batch", None) is not None:
                bulk.extend(chans)
            else:
                plain.extend(chans)
        return plain, bulk

    def _deliver_plain(self, batch: Batch, cid: np.ndarray, plain: list[int]
                       ) -> tuple[int, Exception] | None:
        """Hand the messages of the channels ``plain`` over one by one, in file order. None,
        or where in the batch a handler raised and what."""
        handlers, mv = self.handlers, memoryview(batch.data)
        idx = np.flatnonzero(np.isin(cid, plain))
        cids, starts, ends = cid[idx].tolist(), batch.start[idx].tolist(), batch.end[idx].tolist()
        times, ptimes = batch.log_time[idx].tolist(), batch.publish_time[idx].tolist()
        for j in range(idx.size):
            try:
                handlers[cids[j]](times[j], ptimes[j], mv[starts[j]:ends[j]])
            except Exception as exc:  # noqa: BLE001 - re-raised by the caller
                return int(idx[j]), exc
        return None

    def _count(self, cid: np.ndarray, log_time: np.ndarray) -> None:
        """Count the messages (channels in the order they first appear) and widen the time
        range."""
        if not cid.size:
            return
        self.report.messages += int(cid.size)
        chans, first, n = np.unique(cid, return_index=True, return_counts=True)
        for k in np.argsort(first, kind="stable"):
            self.counts[int(chans[k])] += int(n[k])
        lo, hi = int(log_time.min()), int(log_time.max())
        span = self.span
        if span[0] is None or lo < span[0]:
            span[0] = lo
        if span[1] is None or hi > span[1]:
            span[1] = hi
