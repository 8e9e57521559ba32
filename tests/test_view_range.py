"""The view range follows the scanner's range_max unless set (issue 26, item 2): ingest reads
the LaserScans' range_max, filters the sightings with it, records it in meta.json, and
learning builds its domain with it; a view range set in the config is used as is, with one
warning when the scanner disagrees; sightings left out beyond the view range say so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from paths import PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains import build_domain
from robust_irl_cli.domains.grid import field_of_view
from robust_irl_cli.errors import UserError
from robust_irl_cli.logs import bulk, ros2
from robust_irl_cli.logs.occupancy import domain_from_ingest
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import _beyond_view_note, ingest_logs, load_ingest
from robust_irl_cli.stages.inputs import learning_inputs

SCAN = ["range.laser_scan=true", "range.scan_range_max=3.0", "range.scan_noise_std=0.002"]
EPOCHS = 80
runner = CliRunner()


@pytest.fixture(scope="module")
def scan_log(tmp_path_factory):
    """A simulated patrol whose LaserScans reach 3 m (the config leaves view_range unset)."""
    d = tmp_path_factory.mktemp("scans")
    cfg = load_config(PATROL_YAML, SCAN)
    assert cfg.domain.patrol.view_range is None
    write_log(cfg, 5, d / "l.mcap", epochs=EPOCHS)
    return d / "l.mcap"


def _in_view_distances(domain):
    g = domain.geometry
    return np.hypot(*(g.positions[g.in_view] - g.listener).T)


def test_unset_view_range_follows_the_scans_range_max(scan_log, tmp_path):
    cfg = load_config(PATROL_YAML, SCAN)
    entry = ingest_logs([scan_log], cfg, Cache(tmp_path / "c"))
    res = load_ingest(entry)
    assert res.meta["view_range"] == {"metres": 3.0, "source": "scan range_max",
                                      "scan_range_max": [3.0]}
    scans = res.meta["sources"][0]["scans"]
    assert scans["range_max"] == [[3.0, scans["read"]]] and scans["range_max_invalid"] == 0
    assert res.meta["domain"]["patrol"]["view_range"] == 3.0
    notes = " ".join(res.meta["sources"][0]["notes"])
    assert "view_range" not in notes and "range_max" not in notes
    # the domain learning uses sees the cells within 3 m only (in line of sight)
    domain = learning_inputs(entry, cfg).domain
    dist = _in_view_distances(domain)
    assert dist.size and dist.max() <= 3.0 + 1e-9
    wide = build_domain(cfg.domain)  # no ingest: the default 5 m
    assert _in_view_distances(wide).max() > 3.5
    seen = field_of_view(domain.grid, 3.0 / cfg.domain.cell_size)
    assert np.array_equal(domain.geometry.in_view, seen[domain.cells[:, 0], domain.cells[:, 1]])
    # the sightings kept lie in view of 3 m (within a cell's reach of it)
    xy = res.range_xy
    assert len(xy) > 20
    assert np.hypot(*(xy - domain.geometry.listener).T).max() < 3.0 + cfg.domain.cell_size


def test_an_explicit_view_range_wins_with_one_warning(scan_log, tmp_path):
    cfg_path = tmp_path / "cfg.yaml"
    text = Path(PATROL_YAML).read_text().replace("    view_range: null", "    view_range: 5.0")
    assert "view_range: 5.0" in text
    cfg_path.write_text(text.replace("../data/patrol.mcap", str(scan_log)))
    over = [f"--set={s}" for s in SCAN]
    r = runner.invoke(app, ["ingest", str(scan_log), "--config", str(cfg_path),
                            "--cache-dir", str(tmp_path / "c"), *over],
                      env={"COLUMNS": "200", "TERM": "dumb"})
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.stderr.splitlines() if "range_max" in ln]
    assert len(lines) == 1, r.stderr
    assert "warning" in lines[0] and "5 m" in lines[0] and "3 m" in lines[0]
    assert "domain.patrol.view_range" in lines[0]
    res = load_ingest(r.stdout.strip().splitlines()[-1])
    assert res.meta["view_range"]["metres"] == 5.0
    assert res.meta["view_range"]["source"] == "config"
    cfg = load_config(cfg_path, SCAN)
    domain = build_domain(domain_from_ingest(cfg, res.meta).domain)
    assert _in_view_distances(domain).max() > 3.5  # 5 m, as set


def test_an_explicit_view_range_equal_to_range_max_says_nothing(scan_log, tmp_path):
    cfg = load_config(PATROL_YAML, SCAN + ["domain.patrol.view_range=3.0"])
    res = load_ingest(ingest_logs([scan_log], cfg, Cache(tmp_path / "c")))
    assert res.meta["view_range"]["source"] == "config"
    assert not any("range_max" in n for n in res.meta["sources"][0]["notes"])


def test_logs_whose_scanners_disagree_are_refused_unless_set(scan_log, tmp_path):
    cfg4 = load_config(PATROL_YAML, SCAN[:1] + ["range.scan_range_max=4.0"])
    other = tmp_path / "four.mcap"
    write_log(cfg4, 6, other, epochs=EPOCHS)
    cfg = load_config(PATROL_YAML, SCAN)
    with pytest.raises(UserError, match=r"range_max is 4 m.*range_max is 3 m"):
        ingest_logs([scan_log, other], cfg, Cache(tmp_path / "c"))
    set_cfg = load_config(PATROL_YAML, SCAN + ["domain.patrol.view_range=4.0"])
    res = load_ingest(ingest_logs([scan_log, other], set_cfg, Cache(tmp_path / "c")))
    assert res.meta["view_range"] == {"metres": 4.0, "source": "config",
                                      "scan_range_max": [3.0, 4.0]}
    warned = [n for s in res.meta["sources"] for n in s["notes"] if "range_max" in n]
    assert len(warned) == 1 and "3 m" in warned[0]


def test_sightings_beyond_the_view_range_say_so(tmp_path):
    sim = load_config(PATROL_YAML, ["range.noise_std=0.0", "range.detect_prob=1.0"])
    log = tmp_path / "p.mcap"
    write_log(sim, 3, log, epochs=120)  # point sightings in 5 m of view
    cfg = load_config(PATROL_YAML, ["domain.patrol.view_range=2.5"])
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    src = res.meta["sources"][0]
    assert src["range_source"] == "sightings"
    assert res.meta["view_range"] == {"metres": 2.5, "source": "config", "scan_range_max": []}
    left = src["frames"]["left_out"]["out_of_view"]
    assert left > 0
    note = next(n for n in src["notes"] if n.startswith("sightings left out"))
    assert f"{left} of the {left} out of view lie beyond the view range of 2.5 m" in note
    assert "set domain.patrol.view_range" in note
    assert "wrong frame" not in note
    dist = np.hypot(*(res.range_xy - build_domain(cfg.domain).geometry.listener).T)
    assert dist.max() < 2.5 + 1.0


def test_the_note_keeps_the_wrong_frame_hint_for_sightings_within_range():
    note = ("sightings left out, farther than frames.view_margin (0.25 m) from every cell the "
            "range finder sees: 3 in hallway cells out of its view (of 10 from /sightings); a "
            "wrong frame or map?")
    counts = {"off_map": 0, "on_wall": 0, "out_of_view": 3}
    assert _beyond_view_note(note, 5.0, counts, np.array([1.0, 2.0, 3.0])) == note  # occluded
    mixed = _beyond_view_note(note, 2.5, counts, np.array([1.0, 3.0, 4.0]))
    assert "2 of the 3 out of view lie beyond the view range of 2.5 m, 3.00-4.00 m" in mixed
    assert mixed.endswith("; a wrong frame or map?")
    walls = _beyond_view_note(note, 0.5, {**counts, "on_wall": 1}, np.array([1.0, 3.0, 4.0]))
    assert walls.endswith("; a wrong frame or map?")


def test_both_decoders_read_range_max():
    payloads = [ros2.encode_laser_scan(1_700_000_000 * 10**9 + i, "laser", -1.0, 1.0, 0.5, 0.0,
                                       0.1, 0.05, rmax, np.full(5, 1.5, np.float32))
                for i, rmax in enumerate((3.0, 12.5, np.inf))]
    one = [ros2.decode_laser_scan_fields(p).range_max for p in payloads]
    assert one == [3.0, 12.5, np.inf]
    assert ros2.decode_laser_scan_fast(payloads[0])[1:3] == (-1.0, 0.5)  # the old 4-tuple
    data = b"\x00" + b"".join(payloads)
    sizes = np.array([len(p) for p in payloads])
    end = 1 + np.cumsum(sizes)
    t = np.arange(3, dtype=np.int64)
    b = bulk.Batch(data, np.frombuffer(data, np.uint8), t, t, end - sizes, end)
    d = bulk.laser_scans(b)
    assert d.ok.all() and d.range_max.tolist() == one


def test_without_an_ingest_the_view_range_is_5_m():
    unset = build_domain(load_config(PATROL_YAML).domain)
    five = build_domain(load_config(PATROL_YAML, ["domain.patrol.view_range=5.0"]).domain)
    assert np.array_equal(unset.geometry.in_view, five.geometry.in_view)


def test_scans_whose_range_max_varies_are_noted():
    from array import array

    from robust_irl_cli.logs.scans import ScanSightings

    cfg = load_config(PATROL_YAML)
    s = ScanSightings(cfg, build_domain(cfg.domain), array("q"), array("d"))
    assert s.range_max_used() is None and s.range_max_note() == ""
    for i, rmax in enumerate((3.0, 3.0, 4.5, np.nan)):
        s.add_raw(i, np.ones(8), 0.0, 0.1, range_max=rmax)
    s.add(9, {"ranges": np.ones(8), "angle_min": 0.0, "angle_increment": 0.1, "range_max": 0.0})
    assert s.range_max_used() == 4.5 and s.range_max == {3.0: 2, 4.5: 1}
    note = s.range_max_note()
    assert "range_max varies (3 m in 2 scans, 4.5 m in 1 scans)" in note
    assert "the largest, 4.5 m" in note and "2 LaserScans have a range_max that is not" in note
