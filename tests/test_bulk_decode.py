"""Bulk decoding (a chunk's messages at once) against the per-message path: the numpy CDR
decoders of ``logs.bulk`` against ``ros2``'s, and the collector's bulk handlers against
the same handlers one message at a time (bitwise), on logs with LaserScan, int16 audio,
Float32 and damaged payloads."""

from __future__ import annotations

import struct
from array import array

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from paths import PATROL_YAML

from robust_irl_cli.domains import build_domain
from robust_irl_cli.logs import bulk, chunk_read, ros2
from robust_irl_cli.logs.collect import LogCollector
from robust_irl_cli.logs.mcap_read import scan_log
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def _batch(payloads: list[bytes], lead: int = 3) -> bulk.Batch:
    """The payloads back to back after ``lead`` bytes (offsets need not be aligned)."""
    data = b"\xee" * lead + b"".join(payloads)
    sizes = np.array([len(p) for p in payloads], dtype=np.int64)
    end = lead + np.cumsum(sizes)
    t = np.arange(len(payloads), dtype=np.int64)
    return bulk.Batch(data, np.frombuffer(data, np.uint8), t, t, end - sizes, end)


def _damaged(rng: np.random.Generator, good: list[bytes]) -> list[bytes]:
    """Truncations, big-endian headers, absurd counts, garbage and empty payloads."""
    out = []
    for p in good:
        cut = p[: int(rng.integers(0, len(p)))]
        be = b"\x00\x00" + p[2:]
        huge = bytearray(p)
        at = int(rng.integers(4, max(len(p) - 4, 5)))
        huge[at:at + 4] = struct.pack("<I", 0xFFFFFFF0)
        out += [cut, be, bytes(huge), rng.bytes(int(rng.integers(0, 64))), b""]
    return out


def _scans(rng: np.random.Generator) -> list[bytes]:
    out = []
    for i in range(40):
        n = int(rng.choice([0, 1, 7, 360]))
        ranges = rng.uniform(0.1, 10.0, n).astype(np.float32)
        ranges[rng.uniform(size=n) < 0.1] = np.inf
        out.append(ros2.encode_laser_scan(T0 + i * NS // 30 if i % 5 else 0, "laser" * (i % 4),
                                          -3.1, 3.1, float(rng.uniform(0.001, 0.02)), 0.0,
                                          0.033, 0.05, 10.0, ranges))
    return out


def test_bulk_laser_scans_decode_what_the_fast_decoder_decodes():
    rng = np.random.default_rng(0)
    good = _scans(rng)
    payloads = good + _damaged(rng, good)
    d = bulk.laser_scans(_batch(payloads))
    b = _batch(payloads)
    assert d.ok[: len(good)].all() and not d.ok.all()
    for i, p in enumerate(payloads):
        try:
            stamp, amin, inc, ranges = ros2.decode_laser_scan_fast(p)
        except ros2.DecodeError:
            assert not d.ok[i], i
            continue
        assert d.ok[i], i
        assert d.stamp[i] == stamp
        assert struct.pack("<dd", d.angle_min[i], d.angle_increment[i]) == struct.pack(
            "<dd", amin, inc)  # bitwise (NaN too)
        got = bulk.rows(b.u8, d.at[i:i + 1], 4 * int(d.count[i]), "<f4")[0]
        assert got.tobytes() == ranges.tobytes()


def _audio(rng: np.random.Generator) -> list[bytes]:
    """AudioStamped with each typed array non-empty in turn, several, or none."""
    out = []
    dtypes = [dt for _, dt, _ in bulk.AUDIO_ARRAYS]
    for i in range(36):
        header = ros2._header_bytes(T0 + i * NS // 10 if i % 7 else 0, "mic" * (i % 3))
        buf = bytearray(header)
        for j, dt in enumerate(dtypes):
            n = int(rng.integers(1, 600)) if (j == i % 7 or (i % 5 == 0 and j == 5)) else 0
            arr = (rng.normal(size=n).astype(dt) if "f" in dt else
                   rng.integers(np.iinfo(dt).min, np.iinfo(dt).max, n, endpoint=True).astype(dt))
            ros2._pad(buf, 4)
            buf += struct.pack("<I", n)
            if n:
                ros2._pad(buf, np.dtype(dt).itemsize)
                buf += arr.tobytes()
        ros2._pad(buf, 4)
        buf += struct.pack("<iiii", 8, int(rng.integers(1, 3)), 16000, 512)
        out.append(bytes(buf))
    return out


def test_bulk_audio_decodes_what_the_fast_decoder_decodes_and_its_mean_squares():
    rng = np.random.default_rng(1)
    good = _audio(rng)
    payloads = good + _damaged(rng, good)
    b = _batch(payloads)
    d = bulk.audio_stamped(b)
    assert d.ok[: len(good)].all() and not d.ok.all()
    names = [n for n, _, _ in bulk.AUDIO_ARRAYS]
    kinds = set()
    for i, p in enumerate(payloads):
        try:
            stamp, name, x, channels, rate = ros2.decode_audio_stamped_fast(p)
        except ros2.DecodeError:
            assert not d.ok[i], i
            continue
        assert d.ok[i] and (d.stamp[i], d.channels[i], d.rate[i]) == (stamp, channels, rate)
        if not x.size:
            assert d.kind[i] == -1
            continue
        kind = names.index(name)
        kinds.add(kind)
        assert d.kind[i] == kind and d.count[i] == x.size
        xf = ((x.astype(np.float64) - 128.0) / 128.0 if name == "uint8_data"
              else x.astype(np.float64) / bulk.SCALES[kind])
        want = np.dot(xf, xf) / xf.size
        got = bulk.mean_squares(b.u8, kind, x.size, d.at[i:i + 1])[0]
        assert struct.pack("<d", got) == struct.pack("<d", want), (name, got, want)  # bitwise
    assert kinds == set(range(6))


@pytest.mark.parametrize("code", ["<f", "<d"])
def test_bulk_floats_read_what_the_fast_path_reads(code):
    rng = np.random.default_rng(2)
    good = [b"\x00\x01\x00\x00" + struct.pack(code, v) for v in rng.normal(size=30)]
    payloads = good + _damaged(rng, good)
    ok, values = bulk.float_payloads(_batch(payloads), code)
    size = struct.calcsize(code)
    for i, p in enumerate(payloads):
        fast = len(p) >= 4 + size and p[0] == 0 and p[1] == 1
        assert ok[i] == fast
        if fast:
            want = struct.unpack_from(code, p, 4)[0]
            assert struct.pack("<d", values[i]) == struct.pack("<d", want)  # bitwise, NaN too


def _one_by_one(monkeypatch) -> None:
    """Every channel's messages one at a time, as before bulk handlers."""
    def handlers_of(self, cid):
        chans = [c for c in np.unique(cid).tolist() if self.handlers.get(c) is not None]
        return chans, []

    monkeypatch.setattr(chunk_read.ChunkRecords, "_handlers_of", handlers_of)


def _collect(cfg, log):
    col = LogCollector(cfg, build_domain(cfg.domain))
    report = scan_log(log, col.on_channel)
    col.finish()
    arrays = {k: bytes(getattr(col, k)) for k in ("sound_t", "sound_v", "audio_t", "audio_v",
                                                   "scan_t", "scan_xy")}
    state = (dict(col.undecodable), dict(col.out_of_order), col.used, col.audio_kind,
             len(col.notes), col.scans.scans, col.scans.mismatched, report.messages,
             list(report.messages_by_channel.items()), report.time_range, report.problems())
    return arrays, state


@pytest.fixture(scope="module")
def sensor_log(tmp_path_factory):
    cfg = load_config(PATROL_YAML, ["sound.raw_audio=true", "range.laser_scan=true",
                                    "range.rate_hz=30", "sound.sample_rate_hz=100"])
    log = tmp_path_factory.mktemp("bulk") / "s.mcap"
    write_log(cfg, 3, log, epochs=40)
    return log


@pytest.mark.parametrize("source", ["intensity", "audio"])
def test_bulk_handlers_collect_bitwise_what_one_by_one_collects(sensor_log, source, monkeypatch):
    cfg = load_config(PATROL_YAML, ["sound.raw_audio=true", "range.laser_scan=true",
                                    f"ingest.sound_source={source}", "range.background_scans=50"])
    bulk_arrays, bulk_state = _collect(cfg, sensor_log)
    assert len(bulk_arrays["scan_t"]) > 0 and len(bulk_arrays["sound_t"]) > 0
    assert len(bulk_arrays["audio_t"]) > 0 if source == "audio" else True
    _one_by_one(monkeypatch)
    one_arrays, one_state = _collect(cfg, sensor_log)
    assert bulk_arrays == one_arrays
    assert bulk_state == one_state


def _damaged_sensor_log(src, dst, rng: np.random.Generator) -> None:
    """``src`` rewritten with some payloads damaged, some times past int64 or out of order,
    and the sound topic split over two channels in places."""
    with open(dst, "wb") as fh:
        w = Writer(fh, chunk_size=64 * 1024, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test")
        ids, extra = {}, {}

        def on_channel(ch, schema):
            sid = w.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            if ch.topic == "/rirl/sound_intensity":
                extra[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)

            def h(t, pt, payload):
                p, u = bytes(payload), rng.uniform()
                if u < 0.02:
                    p = p[: int(rng.integers(0, len(p) + 1))]
                elif u < 0.03:
                    p = b"\x00\x00" + p[2:]
                elif u < 0.035:
                    t = 2 ** 63 + int(rng.integers(0, 100))
                elif u < 0.05:
                    t -= NS
                cid = extra[ch.id] if ch.id in extra and rng.uniform() < 0.01 else ids[ch.id]
                w.add_message(cid, t, p, pt)

            return h

        scan_log(src, on_channel)
        w.finish()


@pytest.mark.parametrize("source", ["intensity", "audio"])
def test_bulk_handlers_on_damaged_payloads(sensor_log, tmp_path, source, monkeypatch):
    log = tmp_path / "d.mcap"
    _damaged_sensor_log(sensor_log, log, np.random.default_rng(4))
    cfg = load_config(PATROL_YAML, ["sound.raw_audio=true", "range.laser_scan=true",
                                    f"ingest.sound_source={source}", "range.background_scans=50"])
    bulk_arrays, bulk_state = _collect(cfg, log)
    assert bulk_state[0] and bulk_state[1]  # undecodable and out-of-order messages seen
    _one_by_one(monkeypatch)
    assert (bulk_arrays, bulk_state) == _collect(cfg, log)


def test_plain_handlers_see_every_message_in_file_order_and_bulk_ones_by_topic(sensor_log):
    plain, batched = [], {}

    class Bulk:
        def __init__(self, topic):
            self.topic = topic

        def __call__(self, t, pt, data):
            raise AssertionError("a bulk handler alone on its topic gets batches")

        def batch(self, b):
            batched.setdefault(self.topic, []).extend(
                (int(t), b.payload(i).tobytes()) for i, t in enumerate(b.log_time))

    def on_channel(ch, schema):
        if ch.topic in ("/scan", "/rirl/audio"):
            return Bulk(ch.topic)
        return lambda t, pt, data: plain.append((ch.topic, t, bytes(data)))

    rep = scan_log(sensor_log, on_channel)
    every = []
    scan_log(sensor_log, lambda ch, sc: lambda t, pt, d: every.append((ch.topic, t, bytes(d))))
    assert rep.messages == len(every)
    assert plain == [m for m in every if m[0] not in batched]
    for topic, got in batched.items():
        assert got == [(t, d) for tp, t, d in every if tp == topic]


def test_a_plain_handler_that_raises_stops_the_count_at_its_message(tmp_path):
    log = tmp_path / "r.mcap"
    with open(log, "wb") as fh:
        w = Writer(fh, chunk_size=1 << 20, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros2.FLOAT32, "ros2msg", ros2.DEFINITIONS[ros2.FLOAT32].encode())
        a, b = w.register_channel("/a", "cdr", sid), w.register_channel("/b", "cdr", sid)
        for i in range(100):
            w.add_message(a if i % 2 else b, T0 + i, ros2.encode_float32(i), T0 + i)
        w.finish()
    seen = array("q")

    def on_channel(ch, schema):
        def h(t, pt, data):
            if t == T0 + 41:
                raise KeyError("boom")
            seen.append(t)

        return h

    rep = scan_log(log, on_channel)
    assert rep.messages == 42 and rep.truncated and "KeyError" in rep.stop_reason
    assert list(seen) == [T0 + i for i in range(41)]


@pytest.mark.parametrize("where,value", [(0, 0), (2, 0x40), (2, 0x01), (-1, 0xFF)])
def test_a_skipped_message_index_leads_where_parsing_it_would(sensor_log, tmp_path, monkeypatch,
                                                               where, value):
    """Damage to a good chunk's message index (its length, its records_length, an entry):
    skipping it reads exactly as far as parsing it did, so the pass ends the same."""
    import sys
    from pathlib import Path

    from robust_irl_cli.logs import mcap_read

    sys.path.insert(0, str(Path(__file__).parent / "fuzz"))
    import damage

    data = bytearray(sensor_log.read_bytes())
    idx = [r for r in damage.records(bytes(data)) if r[1] == damage.OPS["message_index"]][3]
    if where == 0:  # the record's length field
        data[idx[0] + 1:idx[0] + 9] = bytes(8)
    elif where == 2:  # records_length
        data[idx[0] + 9 + 2 + 1] ^= value
    else:  # the last entry
        data[idx[0] + 9 + idx[2] - 1] ^= value
    p = tmp_path / "i.mcap"
    p.write_bytes(bytes(data))
    skipped = scan_log(p)
    assert not skipped.healthy
    monkeypatch.setattr(mcap_read._Reader, "_skip_index", lambda self, length: False)
    parsed = scan_log(p)
    assert vars(skipped) == vars(parsed)
