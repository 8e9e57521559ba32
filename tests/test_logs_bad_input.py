"""Bad input: one line and exit 2, or a salvage that says what it lost; dirty streams counted."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.errors import UserError
from robust_irl_cli.logs import ros2
from robust_irl_cli.logs.mcap_read import scan_log
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest

runner = CliRunner()
NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200", "TERM": "dumb"})


def write_custom(path: Path, messages, compression=CompressionType.ZSTD, chunk_size=4096,
                 profile="ros2"):
    """messages: (topic, type_name, log_time_ns, payload) in the order to write."""
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=compression)
        w.start(profile=profile, library="test")
        channels = {}
        for topic, tname, t, payload in messages:
            if topic not in channels:
                sid = w.register_schema(tname, "ros2msg", ros2.DEFINITIONS[tname].encode())
                channels[topic] = w.register_channel(topic, "cdr", sid)
            w.add_message(channels[topic], t, payload, t)
        w.finish()
    return path


def _sound(t_ns, v):
    return ("/rirl/sound_intensity", ros2.FLOAT32, t_ns, ros2.encode_float32(v))


@pytest.fixture()
def cfg():
    return load_config(CORRIDOR_YAML, ["ingest.start_time=1700000000", "ingest.min_samples=8"])


@pytest.mark.parametrize("kind", ["missing", "directory", "empty", "not_mcap"])
def test_unreadable_files_one_line_exit_2(tmp_path, kind):
    p = tmp_path / "x.mcap"
    if kind == "directory":
        p.mkdir()
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "not_mcap":
        p.write_text("name,value\n1,2\n")
    for cmd in (["info", p],
                ["ingest", p, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c"]):
        res = _invoke(*cmd)
        assert res.exit_code == 2, res.output
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rirl: error: ") and str(p) in lines[0]
        assert "Traceback" not in res.output
    word = {"missing": "no such file", "directory": "is a directory", "empty": "empty file",
            "not_mcap": "not an MCAP file"}[kind]
    assert word in res.stderr


def test_bad_config_key_one_line(tmp_path):
    log = tmp_path / "l.mcap"
    write_custom(log, [_sound(T0, 1.0)])
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--set", "ingest.windw=3")
    assert res.exit_code == 2 and "ingest.windw: unknown key" in res.stderr
    res = _invoke("simulate", CORRIDOR_YAML, "--out", tmp_path / "s.mcap",
                  "--set", "sound.noise_std=-1")
    assert res.exit_code == 2 and "sound.noise_std: must be >= 0" in res.stderr


def test_truncated_log_is_salvaged(tmp_path):
    cfg = load_config(PATROL_YAML, ["sound.raw_audio=true"])
    full = tmp_path / "full.mcap"
    write_log(cfg, 1, full, epochs=100)  # several chunks
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    total = scan_log(full).messages
    rep = scan_log(cut)
    assert rep.truncated and not rep.healthy and 0 < rep.messages < total
    res = _invoke("ingest", cut, "--config", PATROL_YAML, "--set", "sound.raw_audio=true",
                  "--cache-dir", tmp_path / "c", "--json")
    assert res.exit_code == 0, res.output
    assert f"salvaged {rep.messages} messages" in res.stderr
    out = json.loads(res.stdout)
    meta = load_ingest(out["entry"]).meta["sources"][0]["health"]
    assert meta["truncated"] and meta["messages_read"] == rep.messages
    info = json.loads(_invoke("info", cut, "--json").stdout)
    assert info["health"]["truncated"] and not info["health"]["summary_present"]


def test_corrupted_uncompressed_chunk_detected_by_crc(tmp_path):
    msgs = [_sound(T0 + i * NS // 20, 0.5 + 0.001 * i) for i in range(2000)]
    log = write_custom(tmp_path / "u.mcap", msgs, compression=CompressionType.NONE, chunk_size=8192)
    good = scan_log(log)
    assert good.healthy and good.messages == 2000
    data = bytearray(log.read_bytes())
    at = len(data) // 3
    data[at] ^= 0x55  # inside some chunk's records (payload bytes)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rep = scan_log(bad)
    assert len(rep.bad_chunks) == 1 and "CRC mismatch" in rep.bad_chunks[0]["reason"]
    lost = rep.bad_chunks[0]["messages_lost"]
    assert lost and rep.messages + lost == 2000
    res = _invoke("info", bad)
    assert "CRC mismatch" in res.stdout and f"{lost} messages lost" in res.stdout


def test_dirty_stream_is_cleaned_and_counted(tmp_path, cfg):
    d = cfg.simulate.epoch_seconds
    rng = np.random.default_rng(0)
    msgs = []
    # epoch 0: 40 good samples; epoch 1: none; epoch 2: 5 samples (too few); epoch 3: good,
    # written out of order, with NaN, inf, an exact duplicate, a same-time other value and
    # non-positive readings.
    for j in range(40):
        msgs.append(_sound(T0 + int(j * d / 40 * NS), 0.2 + 0.01 * j))
    for j in range(5):
        msgs.append(_sound(T0 + int((2 * d + j * 0.1) * NS), 0.3))
    e3 = [T0 + int((3 * d + j * d / 40) * NS) for j in range(40)]
    vals = 0.5 + rng.normal(0, 0.02, 40)
    vals[:3] = [-0.05, 0.0, -0.2]
    idx = rng.permutation(40)
    for j in idx:
        msgs.append(_sound(e3[j], float(vals[j])))
    msgs += [_sound(e3[5], math.nan), _sound(e3[6], math.inf),
             _sound(e3[7], float(np.float32(vals[7]))),
             _sound(e3[8], 9.0)]
    msgs.append(_sound(T0 - NS, 1.0))  # before the run
    log = write_custom(tmp_path / "dirty.mcap", msgs)
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    df = res.epochs
    assert list(df["n_sound"]) == [40, 0, 5, 41]
    assert np.isfinite(df.loc[0, "a"]) and np.isnan(df.loc[1, "a"]) and np.isnan(df.loc[2, "a"])
    assert np.isfinite(df.loc[3, "c"])
    m = res.meta["sources"][0]
    s = m["sound_samples"]
    assert s["non_finite"] == 2 and s["duplicates"] == 1 and s["duplicate_times"] == 1
    assert s["outside_run"] == 1 and s["non_positive_kept"] == 3
    assert m["out_of_order_messages"]["/rirl/sound_intensity"] > 10
    assert m["fits"]["no_fit"] == {"no samples": 1, "too few samples": 1}
    assert m["epochs_without_sound"] == 1
    tau, y = res.sound(3)
    assert np.all(np.diff(tau) >= 0) and (y <= 0).sum() == 3


def test_configured_topic_missing_names_it_and_lists_the_log(tmp_path):
    msgs = [("/other", ros2.POINT_STAMPED, T0, ros2.encode_point_stamped(T0, "map", 1, 2))]
    log = write_custom(tmp_path / "o.mcap", msgs)
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c")
    assert res.exit_code == 2
    assert "/rirl/sound_intensity" in res.stderr
    assert "/other (geometry_msgs/msg/PointStamped)" in res.stderr
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                  "--set", "topics.sound=/other")
    assert res.exit_code == 2 and "type geometry_msgs/msg/PointStamped, expected" in res.stderr


def test_undecodable_messages_are_counted_not_fatal(tmp_path, cfg):
    msgs = [_sound(T0 + j * NS // 10, 0.5) for j in range(30)]
    msgs.insert(5, ("/rirl/sound_intensity", ros2.FLOAT32, T0 + NS // 20, b"\x00\x01"))
    log = write_custom(tmp_path / "u.mcap", msgs)
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    assert res.meta["sources"][0]["undecodable_messages"] == {"/rirl/sound_intensity": 1}
    assert res.epochs["n_sound"].sum() == 30


def _ros_drivers_audio(tmp_path, coding):
    pcm = (np.ones(512) * 8000).astype("<i2")
    msgs = [("/rirl/audio_info", ros2.AUDIO_INFO, T0,
             ros2.encode_audio_info(1, 16000, "S16LE", 256000, coding))]
    for j in range(200):
        t = T0 + (j + 1) * 32_000_000
        msgs.append(("/rirl/audio", ros2.AUDIO_DATA, t, ros2.encode_audio_data(pcm.tobytes())))
    return write_custom(tmp_path / f"{coding}.mcap", msgs)


def test_mp3_audio_is_refused_clearly(tmp_path):
    log = _ros_drivers_audio(tmp_path, "mp3")
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c")
    assert res.exit_code == 2
    assert "coded as 'mp3'" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_ros_drivers_raw_pcm_audio_is_read(tmp_path, cfg):
    log = _ros_drivers_audio(tmp_path, "wave")
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    assert res.meta["sources"][0]["audio_flavour"] == "raw"
    expect = cfg.sound.audio_reference * (8000 / 32768) ** 2
    assert np.allclose(res.sound_intensity, expect)
    # chunk j covers [T0 + j*32ms, T0 + (j+1)*32ms): its reading sits at the middle
    assert res.sound_tau[0] == pytest.approx(0.016 / cfg.simulate.epoch_seconds, abs=1e-9)


def test_start_ground_truth_without_ground_truth(tmp_path):
    log = write_custom(tmp_path / "s.mcap", [_sound(T0 + j * NS // 10, 0.5) for j in range(30)])
    cfg = load_config(CORRIDOR_YAML, ["ingest.start=ground_truth"])
    with pytest.raises(UserError, match="no ground truth"):
        ingest_logs([log], cfg, Cache(tmp_path / "c"))
    cfg = load_config(CORRIDOR_YAML)
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    assert res.meta["sources"][0]["start_rule"] == "first_message"
    assert "true_state" not in res.epochs
    assert len(res.epochs) == 2  # 3 s of samples at D = 2 s


def test_chunks_without_crc_are_reported(tmp_path):
    path = tmp_path / "nocrc.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, enable_crcs=False, chunk_size=1024)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros2.FLOAT32, "ros2msg", ros2.DEFINITIONS[ros2.FLOAT32].encode())
        cid = w.register_channel("/rirl/sound_intensity", "cdr", sid)
        for j in range(500):
            w.add_message(cid, T0 + j * NS // 20, ros2.encode_float32(0.5), T0 + j * NS // 20)
        w.finish()
    rep = scan_log(path)
    assert rep.chunks > 1 and rep.chunks_without_crc == rep.chunks and rep.messages == 500
    res = _invoke("info", path)
    assert "CRCs absent (damage would go unnoticed)" in res.stdout


def test_unwritable_outputs_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    log = write_custom(tmp_path / "l.mcap", [_sound(T0 + j * NS // 10, 0.5) for j in range(30)])
    cases = [
        ["ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", blocker / "sub"],
        ["ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c", "--out", blocker],
        ["simulate", CORRIDOR_YAML, "--epochs", 2, "--out", blocker / "x.mcap"],
    ]
    for args in cases:
        res = _invoke(*args)
        assert res.exit_code == 2, (args, res.output)
        assert "cannot write" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_missing_range_topic_is_a_warning(tmp_path):
    log = write_custom(tmp_path / "s.mcap", [_sound(T0 + j * NS // 10, 0.5) for j in range(30)])
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c", "--json")
    assert res.exit_code == 0
    assert "warning" in res.stderr
    assert "no usable range topic (/rirl/range_sighting or /scan)" in res.stderr
    res = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                  "--set", "ingest.range_source=scan")
    assert res.exit_code == 2
    assert "ingest.range_source is scan but topic /scan is absent" in res.stderr
