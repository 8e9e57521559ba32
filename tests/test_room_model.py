"""The room sound model end to end on a log that no simulator of ours made: a
pyroomacoustics rendering of the hallway ring (RT60 about 0.34 s, ventilation noise, a robot
driven by ir-sim that accelerates and is never on a cell centre; tests/data/roomsim,
made by benchmarks/roomsim). Learned from the configured gains with ``sound.model: room``,
the learned model's posterior must find the patroller and its loop; the ideal model,
calibrated the same way, must not have done so (the defect this model fixes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from paths import RIRL, ROOT

pytestmark = pytest.mark.slow  # two learns with calibration, about a minute each

LOGS = ROOT / "tests" / "data" / "roomsim"


def _learn(stem: str, cache: Path, *extra: str) -> dict:
    env = {**os.environ, "RIRL_CACHE_DIR": str(cache)}
    proc = subprocess.run([*RIRL, "learn", str(LOGS / f"{stem}-intensity.mcap"), "-c",
                           str(LOGS / f"{stem}-intensity.yaml"), "-m", "robust", "-q",
                           "--json", "--set", "learn.bootstrap=0", *extra],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    sys.path.insert(0, str(ROOT))
    from benchmarks.roomsim.score import score

    return score(LOGS / f"{stem}.truth.json", cache / "learn")


def test_the_room_model_finds_the_patroller_and_its_loop(tmp_path):
    s = _learn("hallway-s1", tmp_path / "room", "--set", "sound.model=room")
    assert s["cell"]["hit"] >= 0.6  # chance 1/32
    assert s["cell"]["hit_sighted"] >= 0.9
    assert s["route"]["true_loop"]
    assert s["ile"] == pytest.approx(0.0, abs=1e-9)
    entry = Path(s["entry"])
    room = json.loads((entry / "result.json").read_text())["sound_calibration"]["room"]
    assert room["law"] == "power"  # mean squares: no reading <= 0
    assert room["trend_noise"] > room["noise"]  # the robot's own dynamics inside an epoch
    # the same learn again (a cache hit) as a user reads it: the room's line and its check
    proc = subprocess.run([*RIRL, "learn", str(LOGS / "hallway-s1-intensity.mcap"), "-c",
                           str(LOGS / "hallway-s1-intensity.yaml"), "-m", "robust",
                           "--set", "learn.bootstrap=0", "--set", "sound.model=room"],
                          capture_output=True, text=True,
                          env={**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "room")})
    assert proc.returncode == 0, proc.stderr
    assert "room: floor" in proc.stdout and "power law, log units" in proc.stdout
    assert "model check (robust, room model)" in proc.stdout


def test_the_ideal_model_was_confidently_wrong_there(tmp_path):
    s = _learn("hallway-s1", tmp_path / "ideal")
    assert s["cell"]["hit"] < 0.2
    assert not s["route"]["true_loop"]
