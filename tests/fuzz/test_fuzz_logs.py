"""A small fixed subset of the damaged-log fuzzer (benchmarks/fuzz_logs.py runs >= 1000 files),
and regression tests for what the fuzzer found in the reader and the ingest."""

from __future__ import annotations

import collections
import json
import struct
import zlib
from pathlib import Path

import damage
import pytest
from paths import CONFIGS
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs import ros2
from robust_irl_cli.logs.mcap_read import scan_log

runner = CliRunner()
ENV = {"COLUMNS": "200", "TERM": "dumb"}
PATROL = str(CONFIGS / "patrol.yaml")


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return damage.make_seeds(tmp_path_factory.mktemp("seeds"), small=True)


@pytest.fixture(scope="module")
def references(seeds, tmp_path_factory):
    d = tmp_path_factory.mktemp("refs")
    refs = {}
    for s in seeds:
        p = d / f"{s.name}.mcap"
        p.write_bytes(s.data)
        outs = damage.run_in_process(p, s.config, d / "cache")
        assert all(o.outcome in ("ok", "error") for o in outs), [
            (o.command, o.outcome, o.detail) for o in outs]
        refs[s.name] = {o.command: o.digest for o in outs}
    return refs


def test_the_real_recordings_are_seeds(seeds):
    assert "real-talker" in {s.name for s in seeds}
    assert all((damage.REAL / name).is_file() for name in damage.REAL_FILES)


def test_damaged_logs_get_a_salvage_report_or_one_line(seeds, references, tmp_path):
    counts = collections.Counter()
    problems = []
    for name, kind, seed, data in damage.generate(seeds, 80, rng_seed=7):
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(data)
        outs = damage.run_in_process(p, seed.config, tmp_path / "cache", time_bound=30)
        for o in damage.judge(outs, references[seed.name]):
            counts[o.outcome] += 1
            crc_protected = not seed.name.startswith("real-") and "nocrc" not in seed.name
            if o.outcome.startswith("BAD") or (o.outcome == "ok-altered" and crc_protected
                                               and not kind.startswith("sem_")):
                problems.append((name, o.command, o.outcome, o.detail))
        p.unlink()
    assert not problems, problems
    # the subset exercises every kind of outcome, so the checks above had something to check
    assert counts["salvaged"] and counts["error"], counts


def test_a_subprocess_sample_has_real_exit_codes(seeds, tmp_path):
    picked = [g for g in damage.generate(seeds, 40, rng_seed=3)][::20]
    for name, _kind, seed, data in picked:
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(data)
        for o in damage.run_subprocess(p, seed.config, tmp_path / "cache"):
            assert not o.outcome.startswith("BAD"), (name, o.command, o.outcome, o.detail)


# -- regressions ------------------------------------------------------------------------------


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env=ENV)


@pytest.fixture(scope="module")
def patrol(tmp_path_factory):
    return damage.simulate("patrol.yaml", tmp_path_factory.mktemp("p") / "patrol.mcap", 12)


def _one_line_error(res):
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rirl: error:"), res.stderr
    return lines[0]


@pytest.mark.parametrize("epoch", [10 ** 15, 2 ** 62, 1e300, -5, "3", True])
def test_absurd_ground_truth_epochs_are_counted_not_trusted(patrol, tmp_path, epoch):
    def msg(m, c):
        if c.topic != damage.GT:
            return m
        rec = json.loads(m.data)
        if rec["epoch"] == 3:
            rec["epoch"] = epoch
        return damage._replace(m, data=json.dumps(rec).encode())

    p = tmp_path / "gt.mcap"
    p.write_bytes(damage.rewrite(patrol.read_bytes(), message=msg))
    res = _invoke("ingest", p, "--config", PATROL, "--cache-dir", tmp_path / "c", "--json")
    assert res.exit_code == 0, res.output
    assert "1 messages on /rirl/ground_truth could not be decoded" in res.stderr
    assert json.loads(res.stdout)["epochs"] == 12


def test_one_far_future_timestamp_is_refused_not_allocated(patrol, tmp_path):
    """Without ground truth the run's length comes from the times: one damaged time must not
    make the ingest allocate billions of epochs."""
    def msg(m, c):
        if c.topic == damage.GT:
            return None
        if c.topic == damage.SOUND and m.sequence == 5:
            return damage._replace(m, log_time=2 ** 62, publish_time=2 ** 62)
        return m

    p = tmp_path / "t.mcap"
    p.write_bytes(damage.rewrite(patrol.read_bytes(), message=msg))
    line = _one_line_error(_invoke("ingest", p, "--config", PATROL, "--cache-dir", tmp_path / "c"))
    assert "a damaged timestamp?" in line


def test_a_time_past_int64_is_counted_and_the_rest_is_read(patrol, tmp_path):
    def msg(m, c):
        if c.topic == damage.SOUND and m.sequence == 5:
            return damage._replace(m, log_time=2 ** 64 - 1, publish_time=2 ** 64 - 1)
        return m

    p = tmp_path / "t.mcap"
    p.write_bytes(damage.rewrite(patrol.read_bytes(), message=msg))
    res = _invoke("ingest", p, "--config", PATROL, "--cache-dir", tmp_path / "c")
    assert res.exit_code == 0, res.output
    assert "1 messages on /rirl/sound_intensity could not be decoded" in res.stderr
    assert "salvaged" not in res.stderr  # not mistaken for a truncation


@pytest.mark.parametrize("definition", ["float32[x] data", "float32[-3] data"])
def test_broken_definitions_are_unsupported_types(definition):
    with pytest.raises(ros2.UnsupportedType):
        ros2.MessageType.from_definition("pkg/msg/T", definition)


def test_two_separators_in_a_row_do_not_crash_the_parser():
    separator = "=" * 80 + "\n"
    mt = ros2.MessageType.from_definition("pkg/msg/T", "float32 data\n" + separator + separator)
    assert mt.field_names() == ["data"]


def test_a_self_nesting_definition_fails_to_decode_cleanly():
    mt = ros2.MessageType.from_definition("pkg/msg/A", "pkg/A inner\n")
    with pytest.raises(ros2.DecodeError):
        mt.decode(b"\x00\x01\x00\x00" + bytes(16))


def test_a_huge_array_count_of_empty_messages_does_not_spin():
    mt = ros2.MessageType.from_definition(
        "pkg/msg/A", "pkg/E[] items\n" + "=" * 80 + "\nMSG: pkg/E\n")
    with pytest.raises(ros2.DecodeError):
        mt.decode(b"\x00\x01\x00\x00" + struct.pack("<I", 0xFFFFFFFF))


def _records(data):
    return damage.records(data)


def test_a_deleted_chunk_is_reported_by_the_summary_counts(patrol, tmp_path):
    data = patrol.read_bytes()
    off, _, n = next(r for r in _records(data) if r[1] == damage.OPS["chunk"])
    p = tmp_path / "d.mcap"
    p.write_bytes(data[:off] + data[off + 9 + n:])
    rep = scan_log(p)
    assert rep.data_crc_ok is False and not rep.healthy, rep.problems()
    # and without any CRC at all, the statistics still give it away
    nocrc = damage.rewrite(data, crcs=False, compression="none")
    off, _, n = next(r for r in _records(nocrc) if r[1] == damage.OPS["chunk"])
    p.write_bytes(nocrc[:off] + nocrc[off + 9 + n:])
    rep = scan_log(p)
    assert rep.count_mismatch and not rep.healthy, rep.problems()


def test_a_duplicated_chunk_is_read_once_and_reported(patrol, tmp_path):
    data = damage.rewrite(patrol.read_bytes(), crcs=False, compression="none")
    chunks = [r for r in _records(data) if r[1] == damage.OPS["chunk"]]
    off, _, n = chunks[0]
    blob = data[off:off + 9 + n]
    p = tmp_path / "dup.mcap"
    p.write_bytes(data[:off + 9 + n] + blob + data[off + 9 + n:])
    clean = scan_log(_write(tmp_path / "clean.mcap", data))
    rep = scan_log(p)
    assert rep.messages == clean.messages
    assert len(rep.duplicate_chunks) == 1 and not rep.healthy


def _write(p: Path, data: bytes) -> Path:
    p.write_bytes(data)
    return p


def test_a_damaged_summary_is_reported(patrol, tmp_path):
    data = bytearray(patrol.read_bytes())
    stats = next(r for r in _records(bytes(data)) if r[1] == damage.OPS["statistics"])
    data[stats[0] + 9] ^= 0x01  # the message count
    rep = scan_log(_write(tmp_path / "s.mcap", bytes(data)))
    assert rep.summary_crc_ok is False and not rep.healthy
    assert rep.messages == scan_log(patrol).messages  # the data itself is intact


@pytest.mark.parametrize("size", [0, 1, 2 ** 31, 2 ** 62])
def test_a_chunk_size_field_bounds_what_is_decompressed(patrol, tmp_path, size):
    data = patrol.read_bytes()
    off = next(r for r in _records(data) if r[1] == damage.OPS["chunk"])[0]
    p = _write(tmp_path / "u.mcap", damage._set_u64(data, off + 9 + 16, size))
    base = damage._peak_reset()
    rep = scan_log(p)
    assert damage._status("VmHWM") - base < 64 * 2 ** 20
    if size < 2 ** 31:  # stated smaller than the data: the chunk is refused, the rest read
        assert rep.bad_chunks and not rep.healthy
    else:  # the data decompresses to what its CRC expects: intact
        assert rep.messages == scan_log(patrol).messages


@pytest.mark.parametrize("length", [2 ** 63 - 1, 2 ** 40, 3_000_000_000])
def test_a_huge_record_length_stops_the_pass_without_allocating_it(patrol, tmp_path, length):
    data = patrol.read_bytes()
    off = next(r for r in _records(data) if r[1] == damage.OPS["chunk"])[0]
    p = _write(tmp_path / "l.mcap", damage._set_u64(data, off + 1, length))
    base = damage._peak_reset()
    rep = scan_log(p)
    assert damage._status("VmHWM") - base < 64 * 2 ** 20
    assert rep.truncated and not rep.healthy
    res = _invoke("ingest", p, "--config", PATROL, "--cache-dir", tmp_path / "c")
    assert "the log is damaged" in _one_line_error(res)


def test_simulated_logs_carry_a_data_section_crc(patrol):
    data = patrol.read_bytes()
    end = next(r for r in _records(data) if r[1] == damage.OPS["data_end"])
    (crc,) = struct.unpack_from("<I", data, end[0] + 9)
    assert crc == zlib.crc32(data[:end[0]])
    assert scan_log(patrol).data_crc_ok is True
