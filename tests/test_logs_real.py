"""`rirl info` and `rirl ingest` on the real rosbag2 files in tests/data/real-mcap/, and the
CDR decoder against mcap-ros2-support on them.

The files are part of the repository (tests/data/real-mcap/README.md says where they come
from). The list below is fixed, not globbed: a missing file fails its tests, never skips them.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from paths import CONFIGS
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs import ros2
from robust_irl_cli.logs.mcap_read import scan_log

REAL = Path(__file__).resolve().parent / "data" / "real-mcap"
PATROL = str(CONFIGS / "patrol.yaml")

# message counts from the README of the test data
EXPECTED = {
    "talker.mcap": {"/topic": 10, "/rosout": 10},
    "rewriter_b_0.mcap": {"c_strings": 50, "a_empty": 25},
    "cdr_test_0.mcap": {"/test_topic": 3, "/array_topic": 4},
    "test_bag_for_seek_0.mcap": {"topic1": 5},
}
UNDECODABLE = {
    "wrong_rmw_test_0.mcap": {"/test_topic", "/array_topic"},
    "only_services.mcap": {"/add_two_ints/_service_event"},
    "topics_and_services.mcap": {"/add_two_ints/_service_event", "/add_two_ints2/_service_event"},
}

FILES = [REAL / name for name in sorted(set(EXPECTED) | set(UNDECODABLE))]

runner = CliRunner()


def _invoke(*args):
    return runner.invoke(app, list(args), env={"COLUMNS": "200", "TERM": "dumb"})


def test_all_files_are_there():
    missing = [f.name for f in FILES if not f.is_file()]
    assert not missing, f"missing from {REAL}: {missing}"
    assert {f.name for f in REAL.glob("*.mcap")} == {f.name for f in FILES}
    assert (REAL / "LICENSE.rosbag2").is_file() and (REAL / "README.md").is_file()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_info_reads_every_file(path):
    res = _invoke("info", str(path), "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["profile"] == "ros2" and d["health"]["healthy"]
    by_topic = {c["topic"]: c for c in d["channels"]}
    for topic, n in EXPECTED.get(path.name, {}).items():
        assert by_topic[topic]["messages"] == n
        assert by_topic[topic]["status"] == "decodable"
        assert by_topic[topic]["checked"] == n and by_topic[topic]["failed"] == 0
    for topic in UNDECODABLE.get(path.name, ()):
        assert by_topic[topic]["status"] == "undecodable"
        assert by_topic[topic]["reason"]
    if path.name == "wrong_rmw_test_0.mcap":
        assert "wrong_format" in by_topic["/test_topic"]["reason"]
    if path.name == "topics_and_services.mcap":
        assert by_topic["/parameter_events"]["status"] == "decodable"
    assert d["rirl"]["would_ingest"] is False
    assert d["messages"] == d["health"]["statistics_message_count"]
    text = _invoke("info", str(path))
    assert text.exit_code == 0 and "not possible: no usable sound topic" in text.stdout


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_ingest_says_the_sound_topic_is_absent(path, tmp_path):
    res = _invoke("ingest", str(path), "--config", PATROL, "--cache-dir", str(tmp_path))
    assert res.exit_code == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.output
    assert "sound topic /rirl/sound_intensity" in err[0] and "absent" in err[0]
    for topic in UNDECODABLE.get(path.name, ()):
        assert f"{topic} (" in err[0] and "undecodable" in err[0]


def test_wrong_encoding_on_the_sound_topic_is_named(tmp_path):
    path = REAL / "wrong_rmw_test_0.mcap"
    res = _invoke("ingest", str(path), "--config", PATROL, "--set", "topics.sound=/test_topic",
                  "--cache-dir", str(tmp_path))
    assert res.exit_code == 2
    assert "/test_topic skipped: message encoding 'wrong_format' is not cdr" in res.stderr


def test_wrong_type_on_the_sound_topic_is_named(tmp_path):
    res = _invoke("ingest", str(REAL / "talker.mcap"), "--config", PATROL,
                  "--set", "topics.sound=/topic", "--cache-dir", str(tmp_path))
    assert res.exit_code == 2
    assert "type std_msgs/msg/String, expected std_msgs/Float32 or std_msgs/Float64" in res.stderr


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_decoder_agrees_with_mcap_ros2(name):
    from mcap_ros2.decoder import DecoderFactory

    pairs = []

    def on_channel(ch, schema):
        mine = ros2.MessageType.from_definition(schema.name, schema.data.decode())
        theirs = DecoderFactory().decoder_for("cdr", schema)

        def h(t, pt, data):
            pairs.append((mine.decode(bytes(data)), theirs(bytes(data))))

        return h

    scan_log(REAL / name, on_channel)
    assert len(pairs) == sum(EXPECTED[name].values())
    for a, b in pairs:
        _same(a, b)


def _same(mine, theirs):
    import numpy as np

    if isinstance(mine, dict):
        names = [n for n in mine]
        for n in names:
            _same(mine[n], getattr(theirs, n))
    elif isinstance(mine, list):
        assert len(mine) == len(theirs)
        for x, y in zip(mine, theirs):
            _same(x, y)
    elif isinstance(mine, np.ndarray):
        assert np.array_equal(mine, np.asarray(theirs, dtype=mine.dtype))
    else:
        assert mine == theirs
