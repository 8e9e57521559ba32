"""`rirl simulate` and `rirl info` through the CLI: outputs, metadata, attachment, errors."""

from __future__ import annotations

import json

import yaml
from paths import CORRIDOR_YAML, PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs.mcap_read import scan_log

runner = CliRunner()


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200", "TERM": "dumb"})


def test_simulate_then_info(tmp_path):
    log = tmp_path / "p.mcap"
    res = _invoke("simulate", PATROL_YAML, "--seed", 1, "--epochs", 20, "--out", log,
                  "--set", "sound.noise_std=0.3", "--set", "sound.raw_audio=true")
    assert res.exit_code == 0, res.output
    assert res.stdout.strip() == str(log)
    assert "20 epochs" in res.stderr and "/rirl/audio" in res.stderr
    rep = scan_log(log, keep_attachments=True)
    (att,) = rep.attachments
    assert att["name"] == "config.yaml" and att["media_type"] == "application/yaml"
    resolved = yaml.safe_load(att["data"])
    assert resolved["sound"]["noise_std"] == 0.3 and resolved["simulate"]["seed"] == 1
    assert resolved["simulate"]["epochs"] == 20
    info = _invoke("info", log, "--json")
    assert info.exit_code == 0
    d = json.loads(info.stdout)
    health = d["health"]
    assert health["healthy"] and health["summary_present"] and health["data_crc_ok"] is not False
    meta = {m["name"]: m["data"] for m in d["metadata"]}
    assert meta["rirl"]["seed"] == "1" and meta["rirl"]["domain"] == "hallway-patrol"
    assert d["rirl"]["true_reward"] == {"moved_forward": 1.0, "turned": -0.5}
    topics = d["rirl"]["topics"]
    assert all(topics[t]["usable"] for t in ("sound", "audio", "ground_truth"))
    assert not topics["scan"]["present"]
    by = {c["topic"]: c for c in d["channels"]}
    assert by["/rirl/ground_truth"]["message_encoding"] == "json"
    assert by["/rirl/ground_truth"]["schema_encoding"] == "jsonschema"
    assert by["/rirl/ground_truth"]["messages"] == 20
    assert by["/rirl/sound_intensity"]["type"] == "std_msgs/msg/Float32"
    assert by["/rirl/audio"]["type"] == "audio_common_msgs/msg/AudioStamped"
    assert all(c["status"] == "decodable" for c in d["channels"] if c["messages"])
    assert d["duration_s"] > 39
    text = _invoke("info", log)
    assert "true reward   moved_forward=1, turned=-0.5" in text.stdout
    assert "attachment:  config.yaml" in text.stdout


def test_simulate_json_summary(tmp_path):
    res = _invoke("simulate", CORRIDOR_YAML, "--epochs", 5, "--out", tmp_path / "c.mcap",
                  "--json", "-q")
    assert res.exit_code == 0 and res.stderr == ""
    d = json.loads(res.stdout)
    assert d["epochs"] == 5 and d["messages"]["/rirl/ground_truth"] == 5 and d["seed"] == 0


def test_simulate_errors(tmp_path):
    cases = [
        (["--out", tmp_path], "is a directory"),
        (["--out", tmp_path / "x.mcap", "--set", "range.laser_scan=true"],
         "range.laser_scan: needs a map"),
        (["--out", tmp_path / "x.mcap", "--set", "simulate.start_state=nowhere"],
         "simulate.start_state: no state"),
        (["--out", tmp_path / "x.mcap", "--set", "sound.coverage=0"],
         "sound.coverage: must be > 0"),
    ]
    for extra, msg in cases:
        res = _invoke("simulate", CORRIDOR_YAML, *extra)
        assert res.exit_code == 2, (extra, res.output)
        assert msg in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()


def test_info_several_files_one_missing(tmp_path):
    log = tmp_path / "c.mcap"
    _invoke("simulate", CORRIDOR_YAML, "--epochs", 3, "--out", log)
    res = _invoke("info", log, tmp_path / "missing.mcap", "--json")
    assert res.exit_code == 2
    assert "missing.mcap: no such file" in res.stderr
    assert [d["path"] for d in json.loads(res.stdout)] == [str(log)]


def test_start_state_and_soft_policy(tmp_path):
    log = tmp_path / "s.mcap"
    res = _invoke("simulate", CORRIDOR_YAML, "--epochs", 30, "--out", log,
                  "--set", "simulate.start_state=c3+",
                  "--set", "simulate.policy=soft", "--set", "simulate.temperature=5")
    assert res.exit_code == 0, res.output
    ing = _invoke("ingest", log, "--config", CORRIDOR_YAML, "--cache-dir", tmp_path / "c",
                  "--json", "-q")
    from robust_irl_cli.stages.ingest import load_ingest

    df = load_ingest(json.loads(ing.stdout)["entry"]).epochs
    assert df.loc[0, "true_state"] == 6  # c3+ is cell 3, heading +x
    assert df["true_action"].nunique() == 3  # a hot soft policy tries every action


def test_attachment_is_a_config_that_reproduces_the_log(tmp_path):
    from robust_irl_cli.logs.simulate import write_log
    from robust_irl_cli.settings import load_config

    log = tmp_path / "a.mcap"
    res = _invoke("simulate", CORRIDOR_YAML, "--seed", 4, "--epochs", 12, "--out", log,
                  "--set", "sound.coverage=0.7", "--set", "learn.l2=0.5")
    assert res.exit_code == 0, res.output
    (att,) = scan_log(log, keep_attachments=True).attachments
    cfg_file = tmp_path / "config.yaml"
    cfg_file.write_bytes(att["data"])
    assert set(yaml.safe_load(att["data"])) == {"domain", "sound", "range", "simulate", "topics"}
    again = tmp_path / "b.mcap"
    cfg = load_config(cfg_file)
    write_log(cfg, cfg.simulate.seed, again)
    assert again.read_bytes() == log.read_bytes()
