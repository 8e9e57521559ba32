"""benchmarks/roomsim: a patrol rendered with a room-acoustics simulator (pyroomacoustics) and
driven by a robot simulator (ir-sim) makes a log that rirl reads as a robot's.

Renders one short log (40 s of patrol in the hallway, both variants: raw audio and sound
level) once per session and checks: ``rirl info`` and ``rirl ingest`` read both, the raw
audio's and the sound level's intensities agree, the room's RT60 is 0.3-0.4 s (median over
the visited cells), the intensity falls with distance as a power law well below the free
field's 2, the ventilation floor is positive, nothing clips, there is no ground-truth
topic and the truth lies beside the log. Skipped without the ``roomsim`` extras; the
committed logs in tests/data/roomsim are checked without them.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from paths import RIRL, ROOT

DATA = ROOT / "tests" / "data" / "roomsim"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    pytest.importorskip("pyroomacoustics")
    pytest.importorskip("irsim")
    sys.path.insert(0, str(ROOT))
    from benchmarks.roomsim import __main__ as roomsim

    out = tmp_path_factory.mktemp("roomsim")
    args = ["--scene", "hallway", "--seed", "5", "--minutes", "0.67", "--out", str(out),
            "--rays", "500"]
    assert roomsim.main(args) == 0
    truth = json.loads((out / "hallway-s5.truth.json").read_text())
    return out, truth


def _rirl(*args, cwd):
    proc = subprocess.run([*RIRL, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


@pytest.mark.parametrize("variant", ["audio", "intensity"])
def test_rirl_reads_the_log(rendered, variant):
    out, _ = rendered
    log, cfg = f"hallway-s5-{variant}.mcap", f"hallway-s5-{variant}.yaml"
    info = _rirl("info", log, "-c", cfg, cwd=out)
    assert "ingest        possible" in info
    assert "ground_truth                               absent" in info
    role = "audio         /audio/audio                 used" if variant == "audio" else \
        "sound         /sound_level                 used"
    assert role in info
    assert "scan          /scan                        used" in info
    _rirl("ingest", log, "--config", cfg, "--out", f"ing-{variant}", cwd=out)
    meta = json.loads((out / f"ing-{variant}" / "meta.json").read_text())
    assert meta["epochs"] == 20
    rows = (out / f"ing-{variant}" / "epochs.csv").read_text().splitlines()[1:]
    sighted = sum(int(r.split(",")[15]) > 0 for r in rows)  # n_range
    assert sighted >= 5  # the lidar sees the patroller near the hiding spot


def test_audio_and_intensity_agree(rendered):
    out, _ = rendered
    for v in ("audio", "intensity"):
        if not (out / f"ing-{v}" / "meta.json").exists():
            _rirl("ingest", f"hallway-s5-{v}.mcap", "--config", f"hallway-s5-{v}.yaml",
                  "--out", f"ing-{v}", cwd=out)
    a = json.loads((out / "ing-audio" / "meta.json").read_text())
    i = json.loads((out / "ing-intensity" / "meta.json").read_text())
    assert a["pooled_noise_std"] == pytest.approx(i["pooled_noise_std"], rel=1e-5)


def test_room_and_sound_are_physical(rendered):
    _, truth = rendered
    assert 0.3 <= truth["rt60_s"]["median"] <= 0.4, truth["rt60_s"]
    law = truth["distance_law"]
    assert 0.3 < law["exponent"] < 1.6, law  # reverberant: far below the free field's 2
    assert law["floor_ms"] > 0
    assert truth["audio"]["clipped_samples"] == 0
    assert truth["audio"]["peak_ms"] < 0.1  # below -10 dBFS


def test_truth_beside_the_log(rendered):
    out, truth = rendered
    assert len(truth["states"]) == truth["epochs"] + 1 == 21
    assert set(truth["motions"]) <= {"move", "turn", "stop"}
    import numpy as np

    with np.load(out / "hallway-s5.truth.npz") as z:
        assert z["t"].shape[0] == z["xy"].shape[0] > 0
        # a robot that drives continuously is rarely on a cell centre
        assert np.median(np.abs(z["xy"] - np.round(z["xy"] - 0.5) - 0.5).max(axis=1)) > 0.02


@pytest.mark.skipif(not DATA.exists(), reason="no committed roomsim logs")
def test_committed_logs_ingest(tmp_path):
    """The 12-minute sound-level logs in tests/data/roomsim (hallway and office, seed 1)."""
    for cfg in sorted(DATA.glob("*.yaml")):
        _rirl("ingest", cfg.with_suffix(".mcap").name, "--config", cfg.name, "--out",
              str(tmp_path / cfg.stem), "--cache-dir", str(tmp_path / "cache"), cwd=DATA)
        meta = json.loads((tmp_path / cfg.stem / "meta.json").read_text())
        truth = json.loads((DATA / (cfg.stem.rsplit("-", 1)[0] + ".truth.json")).read_text())
        assert meta["epochs"] == truth["epochs"] == 360
        assert 0.3 <= truth["rt60_s"]["median"] <= 0.4
        assert truth["distance_law"]["los"]["exponent"] < 1.2
        assert truth["distance_law"]["floor_ms"] > 0
