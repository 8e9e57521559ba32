"""examples/own_robot end to end, as the README's own-robot section runs it: a log written
by a user's script (its own topics, sensor-frame sightings placed by /tf_static, 2.5 s
epochs, a robot 1.5 times as loud as configured, no ground truth) through `rirl run`."""

import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from paths import RIRL, ROOT

EXAMPLE = ROOT / "examples" / "own_robot"


def _writer():
    spec = importlib.util.spec_from_file_location("own_robot_write_log", EXAMPLE / "write_log.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def own_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("own")
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp / "cache")}
    log = tmp / "robot.mcap"
    subprocess.run([sys.executable, str(EXAMPLE / "write_log.py"), str(log)], check=True,
                   env=env, capture_output=True)
    proc = subprocess.run([*RIRL, "run", str(EXAMPLE / "config.yaml"), "--set",
                           f"run.logs=[{log}]", "--set", "learn.bootstrap=20", "--out",
                           str(tmp / "report")], capture_output=True, text=True, env=env)
    return tmp, proc


def test_rirl_run_prints_and_writes_the_theta_table_with_intervals(own_run):
    tmp, proc = own_run
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in proc.stderr  # its frames, clock and topics are all taken right
    assert "theta [95% bootstrap interval]" in proc.stdout + proc.stderr
    assert "no ground truth in this log" in proc.stdout + proc.stderr
    report = tmp / "report"
    theta = pd.read_csv(report / "theta_table.csv")
    assert set(theta["method"]) == {"robust", "mlt"}
    assert theta["ci_low"].notna().all() and theta["ci_high"].notna().all()
    assert theta["noise_estimated"].all()
    md = (report / "theta_table.md").read_text()
    assert "no ground truth" in md and "not computed" not in md
    assert "(estimated)" in (report / "ile_table.md").read_text()
    for figure in ("theta", "route", "posterior", "visits"):
        assert (report / f"{figure}_my-patrol.png").stat().st_size > 10_000


def test_it_learns_the_robot_s_loudness_frames_and_reward(own_run):
    from robust_irl_cli import build_domain, value_iteration
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.inputs import load_with_map

    tmp, proc = own_run
    writer = _writer()
    results = {json.loads(p.read_text())["method"]: (json.loads(p.read_text()), p.parent)
               for p in (tmp / "cache" / "learn").glob("*/result.json")}
    robust, where = results["robust"]
    for kind, k in zip(("k_move", "k_turn", "k_stop"), ("move", "turn", "stop")):
        assert robust["sound_gains"][kind] == pytest.approx(writer.LOUDNESS[k], rel=0.05)
    assert robust["sound_calibration"]["noise_std"] == pytest.approx(writer.NOISE, rel=0.1)
    assert robust["noise_std_source"] == "estimated" and robust["theta_true"] is None
    dom = build_domain(load_with_map(EXAMPLE / "config.yaml").domain)
    best = value_iteration(dom.mdp, np.array(writer.TRUE_REWARD), dom.discount).policy
    learned = np.load(where / "policy.npz")["greedy"]
    assert (learned == best).mean() == 1.0  # the patroller's own patrol
    (ingest,) = Cache(tmp / "cache").root.joinpath("ingest").glob("*/meta.json")
    frames = json.loads(ingest.read_text())["sources"][0]["frames"]
    assert frames["frames"]["base_laser"]["placed_by"] == \
        "map -> base_link -> base_laser (/tf_static)"
    assert frames["left_out"] == {"off_map": 0, "on_wall": 0, "out_of_view": 0}


def test_the_writer_s_raw_audio_is_read_as_audio(tmp_path):
    """write_log.py --raw-audio (benchmarks/bench_phases.py's log): AudioStamped chunks on
    /mic/audio in place of the loudness, every chunk read, and the loudness they carry."""
    log = tmp_path / "audio.mcap"
    subprocess.run([sys.executable, str(EXAMPLE / "write_log.py"), str(log), "--epochs", "24",
                    "--raw-audio"], check=True, capture_output=True)
    proc = subprocess.run([*RIRL, "ingest", str(log), "-c", str(EXAMPLE / "config.yaml"),
                           "--set", "topics.audio=/mic/audio", "--cache-dir",
                           str(tmp_path / "cache"), "-q"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    from robust_irl_cli.stages.ingest import load_ingest

    ing = load_ingest(proc.stdout.strip().splitlines()[-1])
    health = ing.meta["sound_health"]
    assert health["samples"] == int(24 * 2.5 * 16000 / 512)  # every chunk, 1875
    assert health["silent_chunks"] == health["non_positive"] > 0  # negative readings: silence
    assert ing.epochs["n_sound"].sum() == health["samples"]
    assert ing.epochs["rmse"].median() < 0.1  # the loudness curve fits the chunks' levels
