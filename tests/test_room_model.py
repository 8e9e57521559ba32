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


ROOM_ALONE = ("--set", "sound.model=room", "--set", "sound.outliers=0")


def test_the_room_model_finds_the_patroller_and_its_loop(tmp_path):
    """Without its outlier component (with it, the default, the posterior puts the
    patroller's first epoch two cells back on this log: README, "Sensors in a real room";
    ``test_with_outliers_the_office_loop_is_learned`` runs the default)."""
    s = _learn("hallway-s1", tmp_path / "room", *ROOM_ALONE)
    assert s["cell"]["hit"] >= 0.6  # chance 1/32
    assert s["cell"]["hit_package_posterior"] == pytest.approx(s["cell"]["hit"])  # the report's
    assert s["cell"]["hit_sighted"] >= 0.9
    assert s["route"]["true_loop"]
    assert s["ile"] == pytest.approx(0.0, abs=1e-9)
    entry = Path(s["entry"])
    room = json.loads((entry / "result.json").read_text())["sound_calibration"]["room"]
    assert room["law"] == "power"  # mean squares: no reading <= 0
    assert room["trend_noise"] > room["noise"]  # the robot's own dynamics inside an epoch
    _the_drawn_route_is_the_true_loop(entry)
    # the same learn again (a cache hit) as a user reads it: the room's line and its check
    proc = subprocess.run([*RIRL, "learn", str(LOGS / "hallway-s1-intensity.mcap"), "-c",
                           str(LOGS / "hallway-s1-intensity.yaml"), "-m", "robust",
                           "--set", "learn.bootstrap=0", *ROOM_ALONE],
                          capture_output=True, text=True,
                          env={**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "room")})
    assert proc.returncode == 0, proc.stderr
    assert "room: floor" in proc.stdout and "power law, log units" in proc.stdout
    assert "model check (robust, room model)" in proc.stdout


def _the_drawn_route_is_the_true_loop(entry: Path) -> None:
    """The report's route (``position_posterior``'s) starts where the patroller started and
    runs the true policy's loop from there, the right way round (issue 28, item 4: drawn
    from state 0 it ran the loop backwards)."""
    import numpy as np

    from robust_irl_cli.core.planning import value_iteration
    from robust_irl_cli.domains import greedy_route
    from robust_irl_cli.stages.posterior import learned_model, position_posterior

    truth = json.loads((LOGS / "hallway-s1.truth.json").read_text())
    post, model = position_posterior(entry), learned_model(entry)
    dom = model.domain
    assert dom.mdp.state_names[post.start_state] == truth["state_names"][0]
    theta = np.array([truth["reward"][f] for f in dom.mdp.feature_names])
    true_policy = value_iteration(dom.mdp, theta, dom.discount).policy
    _, true_cycle = greedy_route(dom, true_policy, post.start_state)
    _, drawn = greedy_route(dom, model.greedy, post.start_state)
    assert post.route[len(post.route) - len(drawn):] == drawn
    assert set(drawn) == set(true_cycle)


def test_the_ideal_model_was_confidently_wrong_there(tmp_path):
    s = _learn("hallway-s1", tmp_path / "ideal")
    assert s["cell"]["hit"] < 0.2
    assert not s["route"]["true_loop"]


def test_with_outliers_the_office_loop_is_learned(tmp_path):
    """On the office rendering the room model alone learns a reward that penalises turning
    too much (the loop fails from many of the patroller's states); with the outlier
    component (its share learned, the default) the epochs a robot starting from rest makes
    are left to the background and the learned loop is the true one (README, "Sensors in a
    real room")."""
    without = _learn("office-s1", tmp_path / "room", *ROOM_ALONE)
    assert not without["route"]["true_loop"]
    s = _learn("office-s1", tmp_path / "outliers", "--set", "sound.model=room")
    assert s["route"]["true_loop"]
    assert s["ile"] == pytest.approx(0.0, abs=1e-9)
    assert s["cell"]["hit_sighted"] >= 0.9
    room = json.loads((Path(s["entry"]) / "result.json").read_text())
    share = room["sound_calibration"]["room"]["outlier"]
    assert 1e-4 < share < 0.5  # learned, inside its bounds
    check = room["model_check"]
    assert check["computed"] and check["logs"][0]["inside_band"] > 0.9
