"""The epoch length found, not guessed (issue 28, item 2): the clock check's search.

From a 2.0 s config the old check drifted to 1.333 s and 1.067 s on a 3.0 s log whose clock
starts 1.15 s after the configured start, and took 1.5 s (a divisor) as fitting. The search
(sensors.epoch_search) finds the sound's motion boundaries, the period they keep over
0.5-10 s, and names the longest length that fits (a divisor fits as well); a robot that
drives continuously (tests/data/roomsim, ir-sim) is said to, with the length its cell size
and speed imply, and not warned about."""

from __future__ import annotations

import re

import numpy as np
import pytest
from paths import PATROL_YAML, ROOT
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.sensors.epoch_search import (
    boundary_times,
    clock_search,
    patroller_speed,
)
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages import clock_check as cc
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest

T0 = 1_700_000_000.0
ROOMSIM = ROOT / "tests" / "data" / "roomsim"
# a continuous microphone at noise 0.02, a 3.0 s decision clock from T0
SIM = ["sound.coverage=1.0", "sound.noise_std=0.02", "topics.ground_truth="]
CLOCK = [*SIM, "simulate.epoch_seconds=3.0"]


def _stops(d_true=3.0, start=1.15, epochs=150, rate=20.0, seed=0):
    """Samples of a source that stands still at another loudness in each epoch."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(epochs * d_true * rate)) / rate + 1e-3
    level = rng.uniform(0.3, 1.5, epochs + 1)
    y = level[np.floor((t - start) / d_true).astype(int) + 1] + rng.normal(0, 0.02, t.size)
    return t, y


def test_the_search_finds_the_clock_and_its_divisors_and_names_the_longest():
    t, y = _stops()
    b = boundary_times(t, y)
    phase = (b - 1.15) % 3.0
    assert np.mean(np.minimum(phase, 3.0 - phase) < 0.05) > 0.9  # the boundaries are the clock's
    s = clock_search(t, y)
    lengths = [round(p.length, 3) for p in s.periods]
    assert lengths[0] == 3.0 and 1.5 in lengths  # the clock, then its divisors
    assert s.clock.length == pytest.approx(3.0, abs=1e-3)
    assert (s.clock.start - 1.15) % 3.0 < 0.06 or (s.clock.start - 1.15) % 3.0 > 2.94
    # where the cell size and speed say 1.5 s, the divisor that fits is preferred
    assert clock_search(t, y, implied=1.45).clock.length == pytest.approx(1.5, abs=1e-3)


def test_a_smooth_sound_keeps_no_clock():
    t = np.arange(0, 600, 0.05)
    rng = np.random.default_rng(3)
    y = 0.5 + 0.4 * np.sin(t / 7.0) * np.cos(t / 13.0) + rng.normal(0, 0.02, t.size)
    assert clock_search(t, y).clock is None


def test_the_patrollers_speed_from_its_sightings():
    t = np.arange(0, 100, 0.2)
    x = np.where((t // 10) % 3 == 2, 0.0, 0.5)  # drives 0.5 m/s, stands still a third
    xy = np.column_stack([np.cumsum(x * 0.2), np.zeros(t.size)])
    assert patroller_speed(t, xy) == pytest.approx(0.5, rel=0.02)
    assert patroller_speed(t[:10], xy[:10]) is None


@pytest.fixture(scope="module")
def clock_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("clock3") / "three.mcap"
    write_log(load_config(PATROL_YAML, CLOCK), 3, path, epochs=200)
    return path


def _check(tmp_path, log, over):
    cfg = load_config(PATROL_YAML, [*SIM, *over])
    meta = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c"))).meta["sources"][0]
    return meta["clock_check"], [n for n in meta["notes"] if "epoch" in n and "grid" in n
                                 or "clock" in n]


def _suggested(record, key):
    m = re.search(rf"--set ingest\.{key}=(\S+)", record["suggestion"] or "")
    return float(m.group(1)) if m else None


def test_3_s_epochs_are_found_from_the_starters_2_s_and_a_start_1_15_s_off(tmp_path, clock_log):
    record, notes = _check(tmp_path, clock_log,
                           ["ingest.epoch_seconds=2.0", f"ingest.start_time={T0 - 1.15}"])
    assert record["verdict"] == cc.BETTER, record
    assert _suggested(record, "epoch_seconds") == pytest.approx(3.0, abs=1e-3)
    start = (_suggested(record, "start_time") - T0) % 3.0
    assert min(start, 3.0 - start) < 0.05  # within a sampling interval of the clock
    fit = [p["epoch_seconds"] for p in record["search"]["lengths_that_fit"]]
    assert fit[0] == pytest.approx(3.0, abs=1e-3) and any(abs(f - 1.5) < 1e-3 for f in fit)
    # the sightings give the patroller's speed: 1 m cells in 3 s
    assert record["implied_epoch_s"] == pytest.approx(3.0, rel=0.15)
    (note,) = notes
    assert record["suggestion"] in note
    again, notes = _check(tmp_path, clock_log, [w for w in record["suggestion"].split()
                                                 if w != "--set"])
    assert again["verdict"] in (cc.FITS, cc.NO_BETTER) and not notes


def test_a_divisor_of_the_clock_is_not_taken_as_fitting(tmp_path, clock_log):
    record, notes = _check(tmp_path, clock_log, ["ingest.epoch_seconds=1.5"])
    assert record["verdict"] == cc.DIVISOR, record
    assert record["suggestion"] == "--set ingest.epoch_seconds=3.0"
    (note,) = notes
    assert "2 times the configured 1.5 s" in note and record["suggestion"] in note


@pytest.mark.parametrize("scene", ["hallway", "office"])
def test_a_continuously_driving_robot_is_said_to_be_and_not_warned(tmp_path, scene):
    log, yaml = ROOMSIM / f"{scene}-s1-intensity.mcap", ROOMSIM / f"{scene}-s1-intensity.yaml"
    res = CliRunner().invoke(app, ["ingest", str(log), "--config", str(yaml), "--cache-dir",
                                   str(tmp_path / "c")], env={"COLUMNS": "200", "TERM": "dumb"})
    assert res.exit_code == 0, res.output
    assert "warning" not in res.stderr, res.stderr
    (line,) = [ln for ln in res.stderr.splitlines() if "clock check" in ln]
    assert "seems to move continuously" in line
    # ir-sim drives 0.5 m/s along 1 m cells: the sightings' speed implies about 2 s
    m = re.search(r"implies domain\.cell_size / speed = 1 / ([\d.]+) = ([\d.]+) s", line)
    assert m and float(m.group(2)) == pytest.approx(2.0, rel=0.1), line
    assert "about the configured 2.0 s" in line
