"""``rirl init --from LOG`` writes a config filled from the log (issue 28, item 1): the log's
topics per role, frames, the listener's pose from /tf_static, the scanner's range_max, the
map's cell size and an epoch length from the patroller's speed; the config loads, lists
every sensor and log key, and ingests the log. Bad inputs get one line and exit 2; the
no-symlink and --force rules of ``rirl init`` hold for --from."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.writer import Writer
from paths import PATROL_YAML, RIRL, ROOT
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs import occupancy, ros2
from robust_irl_cli.logs.mcap_read import scan_log
from robust_irl_cli.settings import Config, load_config

runner = CliRunner()
ROOMSIM = ROOT / "tests" / "data" / "roomsim"
HALLWAY = ROOMSIM / "hallway-s1-intensity.mcap"
OWN = ROOT / "examples" / "own_robot"
EVERY_KEY = ("sound", "range", "simulate", "topics", "ingest", "frames")
DEFINITIONS = {occupancy.OCCUPANCY_GRID: occupancy.DEFINITION}
AUDIO_RATE, AUDIO_CHUNK = 1600, 160  # the raw-audio rewrite: 0.1 s chunks, as the levels


def _init(out, log, *args):
    return runner.invoke(app, ["init", str(out), "--from", str(log), *map(str, args)])


def _one_line(res, *words):
    assert res.exit_code == 2, res.output
    [line] = res.stderr.strip().splitlines()
    assert line.startswith("rirl: error: "), line
    for w in words:
        assert w in line, (w, line)
    return line


def _config(out: Path) -> dict:
    return yaml.safe_load((out / "config.yaml").read_text())


def _ingest(out: Path, log: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
    return subprocess.run([*RIRL, "ingest", "-c", str(out / "config.yaml"), str(log)],
                          capture_output=True, text=True, env=env, timeout=300)


def rewrite(src: Path, dst: Path, drop=(), extra=()) -> Path:
    """``src``'s channels but ``drop``'s topics, plus ``extra`` messages (topic, type name,
    log time ns, payload), into ``dst``."""
    with open(dst, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test_init_from")
        ids = {}

        def on_channel(ch, schema):
            if ch.topic in drop:
                return None
            sid = w.register_schema(schema.name, schema.encoding, schema.data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            return lambda t, pt, payload: w.add_message(ids[ch.id], t, bytes(payload), pt)

        scan_log(src, on_channel)
        channels = {}
        for topic, tname, t, payload in extra:
            if topic not in channels:
                definition = DEFINITIONS.get(tname) or ros2.DEFINITIONS[tname]
                sid = w.register_schema(tname, "ros2msg", definition.encode())
                channels[topic] = w.register_channel(topic, "cdr", sid)
            w.add_message(channels[topic], t, payload, t)
        w.finish()
    return dst


def _levels(src: Path, topic: str) -> list[tuple[int, float]]:
    out = []

    def on_channel(ch, schema):
        if ch.topic != topic:
            return None
        return lambda t, pt, payload: out.append((t, float(np.frombuffer(payload[4:8], "<f4")[0])))

    scan_log(src, on_channel)
    return out


def raw_audio_log(tmp_path: Path) -> Path:
    """The roomsim hallway log heard as ros-drivers' audio_capture records it: S16LE chunks
    in ``AudioDataStamped`` on /audio/audio (stamped at the chunk's first sample, logged at
    its end) whose mean square is the sound level's, an ``AudioInfo`` on /audio/audio_info;
    no Float32 level."""
    chunk_ns = AUDIO_CHUNK * 10 ** 9 // AUDIO_RATE
    sign = np.where(np.arange(AUDIO_CHUNK) % 2 == 0, 1.0, -1.0)
    extra = [("/audio/audio_info", ros2.AUDIO_INFO, 1_700_000_000 * 10 ** 9,
              ros2.encode_audio_info(1, AUDIO_RATE, "S16LE", 16 * AUDIO_RATE, "wave"))]
    for t, ms in _levels(HALLWAY, "/sound_level"):
        pcm = np.rint(sign * math.sqrt(max(ms, 0.0)) * 32768).astype("<i2").tobytes()
        buf = bytearray(ros2._header_bytes(t - chunk_ns, "mic_link"))
        ros2._pad(buf, 4)
        payload = bytes(buf) + len(pcm).to_bytes(4, "little") + pcm
        extra.append(("/audio/audio", ros2.AUDIO_DATA_STAMPED, t, payload))
    return rewrite(HALLWAY, tmp_path / "raw-audio.mcap", drop={"/sound_level"}, extra=extra)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """The repository's simulator in a robot's conventions: LaserScans in base_laser placed by
    /tf_static, raw audio (mgonzs13's AudioStamped) beside the Float32 level, ground truth;
    and a copy without the Float32 level."""
    from robust_irl_cli.logs.simulate import write_log

    tmp = tmp_path_factory.mktemp("sim")
    cfg = load_config(PATROL_YAML, ["simulate.sensor_frames=true", "range.laser_scan=true",
                                    "sound.raw_audio=true", "sound.audio_rate_hz=4000"])
    log = tmp / "sim.mcap"
    write_log(cfg, 3, log, epochs=120)
    return log, rewrite(log, tmp / "sim-audio.mcap", drop={"/rirl/sound_intensity"})


def _check_every_key(data: dict) -> None:
    hints = typing.get_type_hints(Config)
    for section in EVERY_KEY:
        keys = {f.name for f in dataclasses.fields(hints[section])}
        assert keys == set(data[section]), (section, keys ^ set(data[section]))


@pytest.mark.parametrize("scene", ["hallway", "office"])
def test_a_roomsim_log_gives_its_own_config(tmp_path, scene):
    """The values rirl init reads match the ones the log's writer put in its user config
    (tests/data/roomsim/*.yaml) and its truth: topics, frames, the listener to the mm, the
    view range, the cell size, the epoch length; ingest then runs with the config."""
    log = ROOMSIM / f"{scene}-s1-intensity.mcap"
    mine = yaml.safe_load(log.with_suffix(".yaml").read_text())
    truth = json.loads((ROOMSIM / f"{scene}-s1.truth.json").read_text())
    out = tmp_path / "mine"
    res = _init(out, log)
    assert res.exit_code == 0, res.output
    assert res.stdout.split() == [str(out / "config.yaml")]
    data = _config(out)
    for key in ("sound", "scan", "tf_static", "ground_truth"):
        assert data["topics"][key] == mine["topics"][key], key
    assert data["topics"]["audio"] == data["topics"]["range"] == ""
    assert data["frames"]["map_frame"] == "map" and data["frames"]["static"] == {}
    patrol = data["domain"]["patrol"]
    assert np.allclose(patrol["hiding_spot"], mine["domain"]["patrol"]["hiding_spot"], atol=5e-3)
    assert patrol["view_range"] == data["range"]["scan_range_max"] == truth["lidar"]["range_max"]
    assert data["range"]["scan_range_min"] == pytest.approx(truth["lidar"]["range_min"])
    assert data["domain"]["cell_size"] == truth["domain"]["cell_size"]
    assert data["ingest"]["epoch_seconds"] == pytest.approx(truth["epoch_seconds"], abs=0.1)
    assert (data["ingest"]["sound_source"], data["ingest"]["range_source"]) == (
        mine["ingest"]["sound_source"], mine["ingest"]["range_source"])
    assert data["run"]["logs"] == [os.path.relpath(log, out)]
    _check_every_key(data)
    assert "base_link -> base_laser (/tf_static)" in res.stderr
    assert "typical speed" in res.stderr and "check before learning:" in res.stderr
    load_config(out / "config.yaml")
    proc = _ingest(out, log, tmp_path)
    assert proc.returncode == 0, proc.stderr
    entry = Path(proc.stdout.strip())
    meta = json.loads((entry / "meta.json").read_text())
    assert meta["sources"][0]["frames"]["left_out"]["off_map"] == 0
    assert meta["view_range"]["metres"] == 5.0
    if scene == "hallway":  # and rirl learn takes the config and the entry (a quick method)
        env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
        learn = subprocess.run([*RIRL, "learn", str(entry), "-c", str(out / "config.yaml"),
                                "-m", "mlt", "--set", "learn.bootstrap=0", "--set",
                                "sound.calibrate=false"], capture_output=True, text=True,
                               env=env, timeout=300)
        assert learn.returncode == 0, learn.stderr


def test_a_raw_audio_log_names_its_audio_and_its_format(tmp_path):
    log = raw_audio_log(tmp_path)
    out = tmp_path / "mine"
    res = _init(out, log)
    assert res.exit_code == 0, res.output
    data = _config(out)
    assert data["topics"]["audio"] == "/audio/audio"
    assert data["topics"]["audio_info"] == "/audio/audio_info"
    assert data["topics"]["sound"] == ""
    assert data["ingest"]["sound_source"] == "audio"
    assert (data["sound"]["audio_rate_hz"], data["sound"]["audio_chunk"]) == (AUDIO_RATE,
                                                                              AUDIO_CHUNK)
    assert "S16LE, 1600 Hz, 1 channel(s), coding wave" in res.stderr
    proc = _ingest(out, log, tmp_path)
    assert proc.returncode == 0, proc.stderr
    source = json.loads((Path(proc.stdout.strip()) / "meta.json").read_text())["sources"][0]
    assert (source["sound_source"], source["audio_flavour"]) == ("audio", "raw")


def test_raw_audio_it_cannot_read_and_a_log_of_sound_alone(tmp_path):
    """Raw bytes without an AudioInfo, or coded as mp3: one line, nothing written. A log of
    sound alone (no range sensor): the listener is base_link, learning from sound."""
    raw = raw_audio_log(tmp_path)
    out = tmp_path / "out"
    no_info = rewrite(raw, tmp_path / "no-info.mcap", drop={"/audio/audio_info"})
    _one_line(_init(out, no_info), "/audio/audio", "no audio_common_msgs/msg/AudioInfo")
    mp3 = rewrite(raw, tmp_path / "mp3.mcap", drop={"/audio/audio_info"}, extra=[(
        "/audio/audio_info", ros2.AUDIO_INFO, 1_700_000_000 * 10 ** 9,
        ros2.encode_audio_info(1, AUDIO_RATE, "S16LE", 16 * AUDIO_RATE, "mp3"))])
    line = _one_line(_init(out, mp3), "does not ingest", "'mp3'", "wave")
    assert line.count(str(mp3)) == 1
    assert not out.exists()
    sound_only = rewrite(HALLWAY, tmp_path / "sound-only.mcap", drop={"/scan"})
    res = _init(out, sound_only)
    assert res.exit_code == 0, res.output
    data = _config(out)
    assert np.allclose(data["domain"]["patrol"]["hiding_spot"], [14.5, 1.5], atol=5e-3)
    assert "the robot's base 'base_link'" in res.stderr
    assert (data["learn"]["observation"], data["ingest"]["range_source"]) == ("sound", "none")
    assert data["topics"]["scan"] == data["topics"]["range"] == ""
    assert "is a guess" in res.stderr  # no motion seen: the epoch length is the starter's


def test_the_simulator_s_robot_conventions(tmp_path, simulated):
    """LaserScans in base_laser through /tf_static (base_link mounted 0.2, 0.1 off the laser,
    turned 90 degrees), ground truth on /rirl/ground_truth, a Float32 level and raw audio."""
    log, audio_only = simulated
    out = tmp_path / "sim"
    res = _init(out, log)
    assert res.exit_code == 0, res.output
    data = _config(out)
    assert data["topics"]["sound"] == "/rirl/sound_intensity"
    assert data["topics"]["audio"] == "/rirl/audio"
    assert data["topics"]["ground_truth"] == "/rirl/ground_truth"
    assert data["ingest"]["start"] == "auto" and data["ingest"]["sound_source"] == "intensity"
    assert np.allclose(data["domain"]["patrol"]["hiding_spot"], [14.5, 1.5], atol=5e-3)
    assert data["domain"]["cell_size"] == 1.0
    assert data["ingest"]["epoch_seconds"] == pytest.approx(2.0, abs=0.1)
    assert data["range"]["scan_range_max"] == 5.0
    _check_every_key(data)
    assert _ingest(out, log, tmp_path).returncode == 0

    out = tmp_path / "audio"
    res = _init(out, audio_only)
    assert res.exit_code == 0, res.output
    data = _config(out)
    assert (data["topics"]["sound"], data["topics"]["audio"]) == ("", "/rirl/audio")
    assert data["sound"]["audio_rate_hz"] == 4000 and data["ingest"]["sound_source"] == "audio"
    assert "typed samples (int16_data" in res.stderr
    proc = _ingest(out, audio_only, tmp_path)
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="module")
def own_robot_log(tmp_path_factory):
    import sys

    log = tmp_path_factory.mktemp("own") / "robot.mcap"
    subprocess.run([sys.executable, str(OWN / "write_log.py"), str(log), "--epochs", "120"],
                   check=True, capture_output=True, timeout=300)
    return log


def test_the_own_robot_example_log_with_its_map_file(tmp_path, own_robot_log):
    """examples/own_robot's log (no /map, sightings in base_laser placed by /tf_static, a
    patroller of 0.4 m/s deciding every 2.5 s) with --map: the example's own config's values,
    the epoch length found from the motion."""
    example = yaml.safe_load((OWN / "config.yaml").read_text())
    out = tmp_path / "mine"
    res = _init(out, own_robot_log, "--map", OWN / "map.yaml")
    assert res.exit_code == 0, res.output
    data = _config(out)
    for key in ("sound", "range", "ground_truth"):
        assert data["topics"][key] == example["topics"][key], key
    assert data["ingest"]["range_source"] == "sightings"
    patrol = data["domain"]["patrol"]
    assert (out / patrol["map_file"]).resolve() == (OWN / "map.yaml").resolve()
    assert np.allclose(patrol["hiding_spot"], [14.4, 1.5], atol=5e-3)  # the laser, in H's cell
    assert data["domain"]["cell_size"] == example["domain"]["cell_size"]
    assert data["ingest"]["epoch_seconds"] == pytest.approx(2.5, abs=0.1)
    assert "view_range" in res.stderr  # no LaserScans: the reach is the user's to set
    proc = _ingest(out, own_robot_log, tmp_path)
    assert proc.returncode == 0, proc.stderr
    _one_line(runner.invoke(app, ["init", str(tmp_path / "x"), "--map", str(OWN / "map.yaml")]),
              "--map goes with --from")
    _one_line(_init(tmp_path / "x", own_robot_log), "no map", "--map")
    _one_line(_init(tmp_path / "x", own_robot_log, "--map", tmp_path / "none.yaml"), "none.yaml")


def _fine_map(occ, k: int):
    from robust_irl_cli.domains.occupancy import OccupancyGrid

    return OccupancyGrid(np.kron(occ.data, np.ones((k, k), np.int8)), occ.resolution / k,
                         occ.origin, occ.frame_id)


def test_a_fine_map_s_cell_size_is_its_hallways_width(tmp_path):
    """A map_saver-like map of 5 cm pixels: the cells are the hallways' width (1 m), not the
    pixels; and 2 m wide hallways give 2 m cells."""
    from robust_irl_cli.logs.occupancy import encode_occupancy_grid, read_map_topic
    from robust_irl_cli.stages.from_log_geometry import pick_cell

    occ = read_map_topic(HALLWAY)
    fine = encode_occupancy_grid(_fine_map(occ, 20), 1_700_000_000 * 10 ** 9)
    log = rewrite(HALLWAY, tmp_path / "fine.mcap", drop={"/map"},
                  extra=[("/map", occupancy.OCCUPANCY_GRID, 1_700_000_000 * 10 ** 9, fine)])
    out = tmp_path / "mine"
    res = _init(out, log)
    assert res.exit_code == 0, res.output
    assert _config(out)["domain"]["cell_size"] == 1.0
    assert "hallways are about 1 m wide" in res.stderr
    wide = _fine_map(occ, 40)  # 2 m hallways of 5 cm pixels
    cell, why, _, _ = pick_cell(dataclasses.replace(wide, resolution=0.05), (29.0, 3.0))
    assert cell == 2.0 and "2 m wide" in why


def test_a_log_written_by_rosbags(tmp_path):
    """The simulator's sensor-frame log copied by a third-party writer (rosbags: its own
    schema texts, rosbag2 metadata): the same topics, listener and suggestions."""
    pytest.importorskip("rosbags")
    from test_logs_interop import _rewrite_with_rosbags

    from robust_irl_cli.logs.simulate import write_log

    cfg = load_config(PATROL_YAML, ["simulate.sensor_frames=true", "range.laser_scan=true",
                                    "topics.ground_truth="])
    write_log(cfg, 4, tmp_path / "ours.mcap", epochs=100)
    log = _rewrite_with_rosbags(tmp_path / "ours.mcap", tmp_path / "bag")
    out = tmp_path / "mine"
    res = _init(out, log)
    assert res.exit_code == 0, res.output
    data = _config(out)
    assert (data["topics"]["sound"], data["topics"]["scan"]) == ("/rirl/sound_intensity", "/scan")
    assert np.allclose(data["domain"]["patrol"]["hiding_spot"], [14.5, 1.5], atol=5e-3)
    assert data["ingest"]["epoch_seconds"] == pytest.approx(2.0, abs=0.1)


def test_bad_logs_get_one_line_and_exit_2(tmp_path):
    out = tmp_path / "out"
    _one_line(_init(out, tmp_path / "missing.mcap"), "missing.mcap", "no such file")
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    _one_line(_init(out, text), "not an MCAP file")
    silent = rewrite(HALLWAY, tmp_path / "silent.mcap", drop={"/sound_level"})
    _one_line(_init(out, silent), "no sound", "Float32", "AudioDataStamped")
    no_map = rewrite(HALLWAY, tmp_path / "no-map.mcap", drop={"/map"})
    _one_line(_init(out, no_map), "no map", "map_file")
    no_tf = rewrite(HALLWAY, tmp_path / "no-tf.mcap", drop={"/tf_static"})
    _one_line(_init(out, no_tf), "no listener pose", "base_laser", "hiding_spot")
    from robust_irl_cli.logs.tf import encode_tf_message
    from robust_irl_cli.sensors.frames import Rigid

    t0 = 1_700_000_000 * 10 ** 9
    in_hallway = rewrite(HALLWAY, tmp_path / "in-hallway.mcap", drop={"/tf_static"}, extra=[(
        "/tf_static", ros2.TF_MESSAGE, t0, encode_tf_message([
            (t0, "map", "base_link", Rigid.from_pose(12.5, 1.5, 0.0)),
            (t0, "base_link", "base_laser", Rigid.from_pose(0.0, 0.0, 0.25))]))])
    _one_line(_init(out, in_hallway), "(12.5, 1.5) falls in a hallway cell", "--map")
    _one_line(runner.invoke(app, ["init", str(out), "--from", str(HALLWAY), "--domain",
                                  "corridor"]), "patrol")
    assert not out.exists()  # nothing written, not even the folder


@pytest.mark.parametrize("force", [False, True])
def test_from_never_writes_through_a_symlink(tmp_path, force):
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    (out / "config.yaml").symlink_to(outside / "planted")
    _one_line(_init(out, HALLWAY, *(["--force"] if force else [])), "symlink")
    assert not (outside / "planted").exists()
    link = tmp_path / "link"
    link.symlink_to(outside)
    _one_line(_init(link, HALLWAY, *(["--force"] if force else [])), str(link), "symlink")
    assert list(outside.iterdir()) == []


def test_from_keeps_a_config_unless_forced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "config.yaml").write_text("mine\n")
    hard = tmp_path / "hard.yaml"
    os.link(out / "config.yaml", hard)
    _one_line(_init(out, HALLWAY), "already exists", "--force")
    assert (out / "config.yaml").read_text() == "mine\n"
    res = _init(out, HALLWAY, "--force")
    assert res.exit_code == 0, res.output
    assert hard.read_text() == "mine\n"  # the name replaced, never the file written into
    assert _config(out)["topics"]["sound"] == "/sound_level"
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml"]  # no temporaries left


def test_the_starter_lists_the_audio_keys():
    data = yaml.safe_load((ROOT / "robust_irl_cli" / "starters" / "patrol.yaml").read_text())
    assert {"audio", "audio_info"} <= set(data["topics"])
    assert {"sound_source", "range_source"} <= set(data["ingest"])
    assert "audio_reference" in data["sound"]


def _msg_blocks(text: str) -> dict[tuple[str, str], str]:
    """The ```` ```msg ```` blocks of a Markdown text by their first line,
    ``# pkg/msg/Name (flavour)``: ``(pkg/Name, flavour) -> .msg text``."""
    blocks = {}
    for part in text.split("```msg\n")[1:]:
        first, body = part.split("```", 1)[0].split("\n", 1)
        name, flavour = first.lstrip("# ").split(" ", 1)
        blocks[ros2.normalise_type(name), flavour.strip("()").split("/")[0]] = body
    return blocks


def test_own_robot_shows_the_audio_definitions_the_decoder_accepts():
    """docs/own-robot.md's .msg texts, put together as a log's schema holds them, have the
    layouts of the definitions the reader and the simulator use (logs/ros2.py)."""
    b = _msg_blocks((ROOT / "docs" / "own-robot.md").read_text())
    sep = "=" * 80 + "\n"

    def msg(name, flavour):
        return sep + f"MSG: audio_common_msgs/{name}\n" + b["audio_common_msgs/" + name, flavour]

    header = ros2.DEFINITIONS[ros2.POINT_STAMPED].split(sep, 1)[1]  # Header and Time
    full = {
        ros2.AUDIO_DATA: b["audio_common_msgs/AudioData", "ros-drivers"],
        ros2.AUDIO_INFO: b["audio_common_msgs/AudioInfo", "ros-drivers"],
        ros2.AUDIO_DATA_STAMPED: b["audio_common_msgs/AudioDataStamped", "ros-drivers"] + sep
        + header + msg("AudioData", "ros-drivers"),
        ros2.AUDIO_STAMPED: b["audio_common_msgs/AudioStamped", "mgonzs13"] + sep + header
        + msg("Audio", "mgonzs13") + msg("AudioData", "mgonzs13") + msg("AudioInfo", "mgonzs13"),
    }
    for name, text in full.items():
        mt = ros2.MessageType.from_definition(name, text)
        assert ros2.same_layout(mt, name), (name, text)
