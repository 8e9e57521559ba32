"""The gains' scale searched over decades before the local steps (irl.scale_search): its
grid on known score functions, and a robot 300 times quieter than configured calibrated
to its gains (the old x1/8..x8 screen ended at 0.174 for a true 0.003)."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from robust_irl_cli.irl.scale_search import COARSE_DECADES, search_scale


def test_the_search_finds_a_peak_between_decades():
    peak = -2.5
    seen = []

    def score(c):
        seen.append(c)
        return -(np.log10(c) - peak) ** 2

    s = search_scale(score, basins=1)
    assert s.starts[0] == pytest.approx(10 ** peak, rel=1e-9)
    assert not s.on_edge
    assert len(seen) == len(set(np.round(np.log10(seen), 9)))  # nothing scored twice


def test_the_second_basin_is_searched_too():
    def score(c):  # a higher narrow bump at 10^3, the broad true peak at 2
        x = np.log10(c)
        return max(-(x - np.log10(2)) ** 2, 1.0 - 40 * (x - 3) ** 2)

    s = search_scale(score, basins=2)
    assert s.starts[0] == pytest.approx(1e3)
    assert s.starts[1] == pytest.approx(10 ** 0.25, rel=1e-9)  # the eighth-decade nearest 2


@pytest.mark.parametrize("peak", [COARSE_DECADES[0] - 2.0, COARSE_DECADES[-1] + 1.0])
def test_a_peak_beyond_the_grid_is_on_its_edge(peak):
    s = search_scale(lambda c: -(np.log10(c) - peak) ** 2)
    assert s.on_edge


QUIET = 0.003


@pytest.mark.slow
def test_a_robot_300_times_quieter_gets_its_gains(tmp_path):
    from paths import PATROL_YAML, RIRL

    log = tmp_path / "quiet.mcap"
    gains = {"k_move": QUIET, "k_turn": 0.6 * QUIET, "k_stop": 0.3 * QUIET}
    sets = [f"sound.{k}={v}" for k, v in gains.items()] + [f"sound.noise_std={0.02 * QUIET}"]
    subprocess.run([*RIRL, "simulate", "-c", PATROL_YAML, "-o", str(log), "--seed", "3", "-q",
                    *[a for s in sets for a in ("--set", s)]], check=True)
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([*RIRL, "learn", str(log), "-c", PATROL_YAML, "--json", "-q",
                           "-m", "robust", "--set", "learn.bootstrap=0",
                           "--set", "sound.calibrate=true"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)[0]
    for k, v in gains.items():
        assert r["sound_gains"][k] == pytest.approx(v, rel=0.05)
    cal = r["sound_calibration"]
    assert not cal["scale_on_edge"]
    assert cal["scales_searched"][0] <= 1e-4 and cal["scales_searched"][1] >= 1e4
    assert r["ile"] == pytest.approx(0.0, abs=1e-9)
