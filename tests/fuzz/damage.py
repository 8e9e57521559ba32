"""Damaged MCAP logs for the fuzzer, and the harness that runs ``rirl info`` / ``rirl ingest``
on them.

Used by ``tests/fuzz/test_fuzz_logs.py`` (a small, fixed subset in the normal test suite) and
by ``benchmarks/fuzz_logs.py`` (the full run of >= 1000 files, counts printed).

Seeds are valid logs: simulated ones (patrol, corridor; zstd-chunked as ``rirl simulate``
writes them, plus rewrites without compression, without chunking, without CRCs, with lz4)
and the real rosbag2 recordings in ``tests/data/real-mcap/`` (:data:`REAL_FILES`; a missing
one is an error, not a skipped seed). Each damage is a deterministic function of (seed bytes,
a random generator): truncations at many offsets, bit flips aimed at the header, chunks,
indexes and summary, random byte spans, top-level records duplicated, reordered, deleted,
record and inner length fields set to zero or to huge values, and semantic rewrites (a channel
with the wrong message encoding, a schema of the wrong type, garbage or missing schemas, empty /
oversized payloads, absurd timestamps and ground-truth epochs).

Outcome of one command on one file (:func:`classify`):

* ``ok``: exit 0, nothing reported as damaged;
* ``salvaged``: exit 0 and the damage said (``DAMAGED`` / ``salvaged`` / problems listed);
* ``error``: exit 2 with exactly one line ``rirl: error: ...`` on stderr;
* ``BAD:*``: anything else: a traceback, another exit code, a multi-line error, a hang
  beyond the time bound, or a peak memory beyond what the file's size justifies.
"""

from __future__ import annotations

import io
import json
import random
import signal
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "data" / "real-mcap"
# the real recordings used as seeds (tests/data/real-mcap/README.md says where they come from)
REAL_FILES = ("cdr_test_0.mcap", "only_services.mcap", "rewriter_b_0.mcap", "talker.mcap",
              "test_bag_for_seek_0.mcap", "topics_and_services.mcap", "wrong_rmw_test_0.mcap")
REAL_SMALL = ("talker.mcap",)  # the one the normal test suite's subset uses
MAGIC = b"\x89MCAP0\r\n"
OPS = {"header": 0x01, "footer": 0x02, "schema": 0x03, "channel": 0x04, "message": 0x05,
       "chunk": 0x06, "message_index": 0x07, "chunk_index": 0x08, "attachment": 0x09,
       "attachment_index": 0x0A, "statistics": 0x0B, "metadata": 0x0C, "metadata_index": 0x0D,
       "summary_offset": 0x0E, "data_end": 0x0F}
INDEX_OPS = {0x07, 0x08, 0x0A, 0x0B, 0x0D, 0x0E}
TIME_BOUND_S = 20.0  # per command and file


# -- seeds ------------------------------------------------------------------------------------


def simulate(config: str, out: Path, epochs: int = 30, seed: int = 1,
             sets: tuple[str, ...] = ()) -> Path:
    from robust_irl_cli.logs.simulate import write_log
    from robust_irl_cli.settings import load_config

    cfg = load_config(ROOT / "configs" / config, [f"simulate.epochs={epochs}", *sets])
    write_log(cfg, seed, out, epochs)
    return out


def rewrite(data: bytes, *, compression: str = "zstd", chunking: bool = True, crcs: bool = True,
            channel: Callable[[Channel], Channel] | None = None,
            schema: Callable[[Schema], Schema] | None = None,
            message: Callable[[Message, Channel], Message | None] | None = None,
            chunk_size: int = 4096) -> bytes:
    """Read every record of a valid log and write it again with other writer options and,
    optionally, transformed schemas, channels and messages (``message`` returning None drops
    one)."""
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=comp, use_chunking=chunking,
               enable_crcs=crcs, enable_data_crcs=crcs)
    schemas, channels = {}, {}
    started = False
    for rec in StreamReader(io.BytesIO(data), validate_crcs=True).records:
        kind = type(rec).__name__
        if kind == "Header":
            w.start(profile=rec.profile, library=rec.library)
            started = True
        elif kind in ("Schema", "Channel") and rec.id in (
                schemas if kind == "Schema" else channels):
            continue  # repeated in the summary
        elif kind == "Schema":
            sc = schema(rec) if schema else rec
            schemas[rec.id] = w.register_schema(sc.name, sc.encoding, sc.data)
        elif kind == "Channel":
            ch = channel(rec) if channel else rec
            sid = schemas.get(ch.schema_id, ch.schema_id if ch.schema_id not in schemas else 0)
            cid = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            channels[rec.id] = (cid, rec)
        elif kind == "Message":
            cid, ch = channels[rec.channel_id]
            m = message(rec, ch) if message else rec
            if m is not None:
                w.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
        elif kind == "Metadata":
            w.add_metadata(rec.name, dict(rec.metadata))
        elif kind == "Attachment":
            w.add_attachment(rec.log_time, rec.create_time, rec.name, rec.media_type, rec.data)
    assert started
    w.finish()
    return out.getvalue()


@dataclass
class Seed:
    name: str
    data: bytes
    config: str  # configs/<config> for the ingest


def make_seeds(workdir: Path, small: bool = False) -> list[Seed]:
    """The valid logs the damage starts from (written into ``workdir``)."""
    workdir.mkdir(parents=True, exist_ok=True)
    seeds = []
    p = simulate("patrol.yaml", workdir / "patrol.mcap", 30 if not small else 12)
    patrol = p.read_bytes()
    seeds.append(Seed("patrol", patrol, "patrol.yaml"))
    seeds.append(Seed("patrol-none", rewrite(patrol, compression="none"), "patrol.yaml"))
    seeds.append(Seed("patrol-unchunked", rewrite(patrol, chunking=False), "patrol.yaml"))
    # without ground truth: the run's length comes from the sensor times alone
    no_gt = rewrite(patrol, message=lambda m, c: None if c.topic == GT else m)
    seeds.append(Seed("patrol-nogt", no_gt, "patrol.yaml"))
    if not small:
        no_crc = rewrite(patrol, compression="none", crcs=False)
        seeds.append(Seed("patrol-nocrc", no_crc, "patrol.yaml"))
        seeds.append(Seed("patrol-lz4", rewrite(patrol, compression="lz4"), "patrol.yaml"))
        c = simulate("corridor.yaml", workdir / "corridor.mcap", 30)
        seeds.append(Seed("corridor", c.read_bytes(), "corridor.yaml"))
        s = simulate("patrol.yaml", workdir / "scan.mcap", 6, sets=("range.laser_scan=true",))
        seeds.append(Seed("patrol-scan", s.read_bytes(), "patrol.yaml"))
        a = simulate("patrol.yaml", workdir / "audio.mcap", 4, sets=("sound.raw_audio=true",))
        seeds.append(Seed("patrol-audio", a.read_bytes(), "patrol.yaml"))
    for name in REAL_SMALL if small else REAL_FILES:
        f = REAL / name  # read_bytes raises if the file is missing: no seed is silently dropped
        seeds.append(Seed(f"real-{f.stem}", f.read_bytes(), "patrol.yaml"))
    return seeds


# -- damage -----------------------------------------------------------------------------------


def records(data: bytes) -> list[tuple[int, int, int]]:
    """Top-level records ``(offset, opcode, body length)`` as far as they parse."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + n > len(data):
            break
        out.append((pos, op, n))
        pos += 9 + n
        if op == OPS["footer"]:
            break
    return out


def _flip(data: bytes, rng: random.Random, lo: int, hi: int, n: int) -> bytes:
    b = bytearray(data)
    hi = max(lo + 1, min(hi, len(b)))
    for _ in range(n):
        i = rng.randrange(lo, hi)
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _pick(recs, rng, ops=None):
    cand = [r for r in recs if ops is None or r[1] in ops]
    return rng.choice(cand) if cand else None


def _set_u64(data: bytes, at: int, value: int) -> bytes:
    b = bytearray(data)
    struct.pack_into("<Q", b, at, value)
    return bytes(b)


def _set_u32(data: bytes, at: int, value: int) -> bytes:
    b = bytearray(data)
    if at + 4 <= len(b):
        struct.pack_into("<I", b, at, value)
    return bytes(b)


HUGE = (2 ** 63 - 1, 2 ** 64 - 1, 2 ** 40, 2 ** 32 + 7, 0x7FFFFFFF)


def d_truncate(data, recs, rng):
    return data[: rng.randrange(0, len(data))]


def d_truncate_boundary(data, recs, rng):
    off, _, n = rng.choice(recs)
    return data[: max(0, off + rng.choice((0, 1, 9, 9 + n - 1, 9 + n)))]


def d_flip_header(data, recs, rng):
    end = recs[0][0] + 9 + recs[0][2] if recs else 40
    return _flip(data, rng, 0, end, rng.randint(1, 3))


def _flip_in(data, recs, rng, ops, head: int | None = None):
    r = _pick(recs, rng, ops)
    if r is None:
        return _flip(data, rng, 0, len(data), 2)
    off, _, n = r
    hi = off + 9 + (min(n, head) if head else n)
    return _flip(data, rng, off, hi, rng.randint(1, 4))


def d_flip_chunk(data, recs, rng):
    return _flip_in(data, recs, rng, {OPS["chunk"]})


def d_flip_chunk_head(data, recs, rng):
    return _flip_in(data, recs, rng, {OPS["chunk"]}, head=48)


def d_flip_index(data, recs, rng):
    return _flip_in(data, recs, rng, INDEX_OPS)


def d_flip_channel_schema(data, recs, rng):
    return _flip_in(data, recs, rng, {OPS["channel"], OPS["schema"]})


def d_flip_summary(data, recs, rng):
    ends = [r for r in recs if r[1] == OPS["data_end"]]
    lo = ends[0][0] if ends else len(data) // 2
    return _flip(data, rng, lo, len(data), rng.randint(1, 4))


def d_flip_any(data, recs, rng):
    return _flip(data, rng, 0, len(data), rng.randint(1, 16))


def d_random_span(data, recs, rng):
    b = bytearray(data)
    n = rng.randint(1, 256)
    at = rng.randrange(0, max(1, len(b) - n))
    b[at:at + n] = bytes(rng.getrandbits(8) for _ in range(n))
    return bytes(b)


def d_random_file(data, recs, rng):
    n = rng.choice((0, 1, 9, 100, 4096, 65536))
    body = bytes(rng.getrandbits(8) for _ in range(n))
    return (MAGIC + body) if rng.random() < 0.7 else body


def _rec_bytes(data, r):
    off, _, n = r
    return data[off: off + 9 + n]


def d_duplicate(data, recs, rng):
    r = _pick(recs[1:-1] or recs, rng)
    blob = _rec_bytes(data, r)
    at = rng.choice([x[0] for x in recs]) if rng.random() < 0.5 else r[0]
    return data[:at] + blob + data[at:]


def d_reorder(data, recs, rng):
    inner = recs[1:-1]
    if len(inner) < 2:
        return d_duplicate(data, recs, rng)
    i, j = sorted(rng.sample(range(len(inner)), 2))
    a, b = inner[i], inner[j]
    ab, bb = _rec_bytes(data, a), _rec_bytes(data, b)
    return data[:a[0]] + bb + data[a[0] + len(ab): b[0]] + ab + data[b[0] + len(bb):]


def d_delete(data, recs, rng):
    r = _pick(recs[1:-1] or recs, rng)
    return data[: r[0]] + data[r[0] + 9 + r[2]:]


def d_length_huge(data, recs, rng):
    r = _pick(recs, rng)
    return _set_u64(data, r[0] + 1, rng.choice(HUGE + (len(data) * 2, r[2] + 1)))


def d_length_zero(data, recs, rng):
    r = _pick(recs, rng)
    return _set_u64(data, r[0] + 1, 0)


def d_inner_length(data, recs, rng):
    """A u32 length prefix (strings, byte arrays, maps) inside a record set to 0 or huge."""
    r = _pick(recs, rng, {OPS["schema"], OPS["channel"], OPS["chunk"], OPS["metadata"],
                          OPS["attachment"], OPS["statistics"], OPS["chunk_index"],
                          OPS["message_index"]})
    if r is None:
        return d_length_huge(data, recs, rng)
    off, _, n = r
    at = off + 9 + rng.randrange(0, max(1, min(n, 64)))
    return _set_u32(data, at, rng.choice((0, 0xFFFFFFFF, 0x7FFFFFFF, len(data))))


def d_chunk_sizes(data, recs, rng):
    """A chunk's uncompressed size (body bytes 16..24) or its record length (body 28+..) huge
    or 0."""
    r = _pick(recs, rng, {OPS["chunk"]})
    if r is None:
        return d_length_huge(data, recs, rng)
    off = r[0] + 9
    if rng.random() < 0.6:
        return _set_u64(data, off + 16, rng.choice((0, 1, 2 ** 62, 2 ** 40, 2 ** 31)))
    # the chunk's compression string is at 28 (u32 length), then the records' u64 length
    clen = struct.unpack_from("<I", data, off + 28)[0]
    return _set_u64(data, off + 32 + min(clen, 16), rng.choice((0, 2 ** 62, 2 ** 40)))


DAMAGES: dict[str, Callable] = {
    "truncate": d_truncate, "truncate_boundary": d_truncate_boundary, "flip_header": d_flip_header,
    "flip_chunk": d_flip_chunk, "flip_chunk_head": d_flip_chunk_head, "flip_index": d_flip_index,
    "flip_channel_schema": d_flip_channel_schema, "flip_summary": d_flip_summary,
    "flip_any": d_flip_any,
    "random_span": d_random_span, "random_file": d_random_file, "duplicate": d_duplicate,
    "reorder": d_reorder, "delete": d_delete, "length_huge": d_length_huge,
    "length_zero": d_length_zero,
    "inner_length": d_inner_length, "chunk_sizes": d_chunk_sizes,
}


# semantic rewrites (valid MCAP, wrong content)

SOUND = "/rirl/sound_intensity"
GT = "/rirl/ground_truth"


def _replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


SEM_KINDS = ["encoding", "schema_type", "schema_garbage", "schema_encoding", "schema_missing",
             "payload_empty", "payload_short", "payload_huge", "time_huge", "time_zero",
             "gt_epoch_huge", "gt_epoch_negative", "gt_garbage", "gt_state_range", "nan_values",
             "drop_sound", "all_same_time"]


# Rewrites of channels or schemas: kind -> rng -> (channel map, schema map). Each draws from
# ``rng`` exactly as it always did, so a given rng seed still makes the same files.

def _sem_encoding(rng):
    enc = rng.choice(["json", "protobuf", "", "cdr2", "ros1"])
    return lambda c: _replace(c, message_encoding=enc) if c.topic in (SOUND, GT) else c, None


def _sem_schema_type(rng):
    name = rng.choice(["sensor_msgs/msg/LaserScan", "std_msgs/msg/Float64", "std_msgs/msg/String",
                       "geometry_msgs/msg/PointStamped", "", "x" * 300])
    return None, lambda s: _replace(s, name=name) if "Float32" in s.name else s


def _sem_schema_garbage(rng):
    blob = bytes(rng.getrandbits(8) for _ in range(rng.choice((0, 1, 50, 2000))))
    return None, lambda s: _replace(s, data=blob)


def _sem_schema_encoding(rng):
    enc = rng.choice(["ros2idl", "jsonschema", "", "protobuf"])
    return None, lambda s: _replace(s, encoding=enc)


def _sem_schema_missing(rng):
    return lambda c: _replace(c, schema_id=rng.choice((0, 77))), None


SEM_RECORDS = {"encoding": _sem_encoding, "schema_type": _sem_schema_type,
               "schema_garbage": _sem_schema_garbage, "schema_encoding": _sem_schema_encoding,
               "schema_missing": _sem_schema_missing}


# Rewrites of sound messages: kind -> (message, rng) -> message or None (dropped).

def _time_huge(m, local):
    t = local.choice((2 ** 63 - 1, 2 ** 62, 2 ** 64 - 1, min(m.log_time * 1000, 2 ** 64 - 1)))
    return _replace(m, log_time=t, publish_time=t)


def _nan_values(m, local):
    v = local.choice((float("nan"), float("inf"), -float("inf"), 1e38, -1e38))
    return _replace(m, data=m.data[:4] + struct.pack("<f", v))


SAME_TIME = 1_700_000_000 * 10 ** 9
SEM_SOUND = {
    "payload_empty": lambda m, local: _replace(m, data=b""),
    "payload_short": lambda m, local: _replace(
        m, data=m.data[: local.randrange(0, max(1, len(m.data)))]),
    "payload_huge": lambda m, local: _replace(
        m, data=m.data + bytes(local.choice((1, 1000, 100000)))),
    "time_huge": _time_huge,
    "time_zero": lambda m, local: _replace(m, log_time=0, publish_time=0),
    "nan_values": _nan_values,
    "drop_sound": lambda m, local: None,
    "all_same_time": lambda m, local: _replace(m, log_time=SAME_TIME, publish_time=SAME_TIME),
}


def _damage_ground_truth(kind, m, local):
    rec = json.loads(m.data)
    if kind == "gt_epoch_huge":
        rec["epoch"] = local.choice((10 ** 9, 10 ** 15, 2 ** 62, 1e300))
    elif kind == "gt_epoch_negative":
        rec["epoch"] = -local.randint(1, 10 ** 6)
    elif kind == "gt_state_range":
        rec["state"]["index"] = local.choice((-1, 10 ** 6, 2 ** 40))
    else:
        return _replace(m, data=bytes(local.getrandbits(8) for _ in range(20)))
    return _replace(m, data=json.dumps(rec).encode())


def _sem_messages(kind, p, local):
    """A message rewrite for ``kind``: each matching message damaged with probability ``p``."""

    def msg(m, c):
        if kind.startswith("gt_") and c.topic == GT and local.random() < p:
            return _damage_ground_truth(kind, m, local)
        if c.topic != SOUND or local.random() > p:
            return m
        return SEM_SOUND[kind](m, local) if kind in SEM_SOUND else m

    return msg


def _sem(seed: bytes, rng: random.Random) -> tuple[str, bytes]:
    kind = rng.choice(SEM_KINDS)
    ch = sc = msg = None
    if kind in SEM_RECORDS:
        ch, sc = SEM_RECORDS[kind](rng)
    else:  # payload_*, time_*, gt_*, nan_values, drop_sound, all_same_time
        p = rng.uniform(0.05, 1.0)
        local = random.Random(rng.random())
        msg = _sem_messages(kind, p, local)
    return "sem_" + kind, rewrite(seed, channel=ch, schema=sc, message=msg)


def generate(seeds: list[Seed], n: int, rng_seed: int = 0):
    """``n`` damaged files as ``(name, damage kind, seed, bytes)``, round robin over seeds."""
    rng = random.Random(rng_seed)
    kinds = list(DAMAGES) + ["semantic"] * 4
    for i in range(n):
        seed = seeds[i % len(seeds)]
        kind = kinds[(i // len(seeds)) % len(kinds)]
        recs = records(seed.data)
        if kind == "semantic":
            if seed.name.startswith("real-"):
                kind = "flip_any"
            else:
                try:
                    k, data = _sem(seed.data, rng)
                except (ValueError, KeyError, struct.error):
                    k, data = "sem_failed", seed.data
                yield f"{i:05d}-{seed.name}-{k}", k, seed, data
                continue
        data = DAMAGES[kind](seed.data, recs, rng)
        yield f"{i:05d}-{seed.name}-{kind}", kind, seed, data


# -- running ----------------------------------------------------------------------------------


class Hang(BaseException):
    """Raised by SIGALRM when one command takes longer than the time bound."""


def _alarm(signum, frame):
    raise Hang()


def _peak_reset() -> int:
    """Reset the peak RSS counter (Linux) and return the current RSS in bytes."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
    return _status("VmRSS")


def _status(field: str) -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def classify(exit_code: int, stdout: str, stderr: str, exception) -> str:
    """``ok`` / ``salvaged`` / ``error`` / ``BAD:*`` from what a command printed (module
    docstring)."""
    if exception is not None and not isinstance(exception, SystemExit):
        return f"BAD:exception:{type(exception).__name__}"
    if "Traceback" in stderr or "Traceback" in stdout:
        return "BAD:traceback"
    if exit_code == 2:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        errors = [ln for ln in lines if ln.startswith("rirl: error:")]
        return "error" if len(errors) == 1 and len(lines) == 1 else "BAD:error-not-one-line"
    if exit_code != 0:
        return f"BAD:exit-{exit_code}"
    text = stdout + stderr
    if "DAMAGED" in text or "salvaged" in text or '"healthy": false' in text:
        return "salvaged"
    return "ok"


def memory_bound(size: int) -> int:
    """Peak RSS growth one file may cause: generous, but linear in its size."""
    return 64 * 2 ** 20 + 64 * size


@dataclass
class Outcome:
    name: str
    command: str
    outcome: str
    seconds: float
    peak_bytes: int
    detail: str
    digest: object = None  # what the command produced, to compare with the undamaged seed's


def _commands(path: Path, config: str, cache_dir: Path) -> dict[str, list[str]]:
    return {
        "info": ["info", "--json", str(path)],
        "ingest": ["ingest", str(path), "--config", str(ROOT / "configs" / config),
                   "--cache-dir", str(cache_dir)],
    }


def _digest(command: str, stdout: str):
    """info: per-topic message counts; ingest: the hashes of epochs.csv and samples.npz."""
    import hashlib

    try:
        if command == "info":
            d = json.loads(stdout)
            return tuple(sorted((c["topic"], c["type"], c["message_encoding"], c["messages"])
                                for c in d["channels"]))
        entry = Path(stdout.strip().splitlines()[-1])
        return tuple(hashlib.sha256((entry / n).read_bytes()).hexdigest()
                     for n in ("epochs.csv", "samples.npz"))
    except (ValueError, KeyError, OSError, IndexError):
        return None


def run_in_process(path: Path, config: str, cache_dir: Path,
                   time_bound: float = TIME_BOUND_S) -> list[Outcome]:
    """``rirl info`` and ``rirl ingest`` on ``path`` through typer's CliRunner, each timed,
    its peak memory measured and its outcome classified."""
    from typer.testing import CliRunner

    from robust_irl_cli.cli import app

    runner = CliRunner()
    size = path.stat().st_size
    out = []
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for name, args in _commands(path, config, cache_dir).items():
            base = _peak_reset()
            t = time.perf_counter()
            digest = None
            signal.setitimer(signal.ITIMER_REAL, time_bound)
            try:
                res = runner.invoke(app, args, env={"COLUMNS": "200", "TERM": "dumb"})
                signal.setitimer(signal.ITIMER_REAL, 0)
                outcome = classify(res.exit_code, res.stdout, res.stderr, res.exception)
                detail = (res.stderr.strip().splitlines() or [""])[-1][:300]
                if res.exception is not None and not isinstance(res.exception, SystemExit):
                    import traceback

                    detail = "".join(traceback.format_exception(res.exception))[-1500:]
                if res.exit_code == 0:
                    digest = _digest(name, res.stdout)
            except Hang:
                outcome, detail = "BAD:hang", f"over {time_bound} s"
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            secs = time.perf_counter() - t
            peak = max(0, _status("VmHWM") - base)
            if not outcome.startswith("BAD") and peak > memory_bound(size):
                outcome = "BAD:memory"
                detail = f"peak RSS grew {peak / 2**20:.0f} MiB for a {size} B file"
            out.append(Outcome(path.name, name, outcome, secs, peak, detail, digest))
    finally:
        signal.signal(signal.SIGALRM, old)
    return out


def judge(outcomes: list[Outcome], reference: dict[str, object]) -> list[Outcome]:
    """Refine ``ok``: the same result as the undamaged seed (``ok``), or a different one that
    nothing reported (``ok-altered``: the damage changed the data without a CRC or check
    catching it; listed for inspection, not a crash)."""
    for o in outcomes:
        if o.outcome == "ok" and o.digest is not None and o.digest != reference.get(o.command):
            o.outcome = "ok-altered"
    return outcomes


def run_subprocess(path: Path, config: str, cache_dir: Path,
                   time_bound: float = TIME_BOUND_S) -> list[Outcome]:
    """The same through real ``python -m robust_irl_cli`` processes (real exit codes and
    tracebacks)."""
    import subprocess
    import sys

    out = []
    for name, args in _commands(path, config, cache_dir).items():
        t = time.perf_counter()
        try:
            res = subprocess.run([sys.executable, "-m", "robust_irl_cli", *args],
                                 capture_output=True, text=True, timeout=time_bound + 10, cwd=ROOT)
            outcome = classify(res.returncode, res.stdout, res.stderr, None)
            detail = (res.stderr.strip().splitlines() or [""])[-1][:300]
        except subprocess.TimeoutExpired:
            outcome, detail = "BAD:hang", f"over {time_bound + 10} s"
        out.append(Outcome(path.name, name, outcome, time.perf_counter() - t, 0, detail))
    return out
