"""Contradictions refused, not warned (issue 28, item 3).

A hiding spot 15 m from where the log's /tf_static puts the range finder was ingested with
"161 left out ... a wrong frame or map?" and exit 0; now it is one line, exit 2, naming both
positions. A map_saver map read with its ``free_thresh: 0.25`` reads unknown cells as free;
the error that the hiding spot falls in a hallway cell now names that cause and the fix.
(The ingest made with another cell size: tests/test_ingest_domain_mismatch.py; sightings
beyond the view range: tests/test_view_range.py.)"""

from __future__ import annotations

import re

import yaml
from test_frames import IN_VIEW, _ingest, _laser_xyz, _one_error_line, _sightings, _tf, _tiny_log
from test_occupancy_maps import (
    HIDE,
    RING,
    centre,
    patrol_config,
    ring_pixels,
    runner,
    write_map,
    write_pgm,
)

from robust_irl_cli.cli import app


def _scan_log(tmp_path, at):
    """Sightings in the laser's frame, which /tf_static puts at ``at`` (map frame)."""
    seen = [_laser_xyz(IN_VIEW, at=at)] * 8
    tf = [[_tf("map", "base_laser", at[0], at[1], 0.3, 180.0)]]
    return _tiny_log(tmp_path / "far.mcap", _sightings("base_laser", seen), tf_static=tf)


def test_a_range_finder_far_from_the_hiding_spot_is_refused_naming_both(tmp_path):
    line = _one_error_line(_ingest(tmp_path, _scan_log(tmp_path, (-0.5, 1.5))))
    assert "frame 'base_laser', which map -> base_laser (/tf_static) puts at (-0.50, 1.50) m" \
        in line
    assert "15.0 m from the listener at (14.5, 1.5) m" in line
    assert "domain.patrol.hiding_spot" in line and "the transform on /tf_static" in line


def test_a_range_finder_a_cell_from_the_hiding_spot_is_taken(tmp_path):
    # a mount's offset (here 0.9 m, within 2 cells of 1 m) is no contradiction
    res = _ingest(tmp_path, _scan_log(tmp_path, (14.5, 2.4)))
    assert res.exit_code == 0, res.output


def _unknown_hide_map(d, free_thresh):
    """The ring map with the hiding spot's cell drawn as map_saver's unknown grey (205)."""
    rows = [list(r) for r in RING.splitlines()]
    rows[HIDE[0]][HIDE[1]] = " "
    write_pgm(d / "ring.pgm", ring_pixels("".join("".join(r) + "\n" for r in rows)))
    write_map(d, free_thresh=free_thresh)
    (d / "cfg.yaml").write_text(yaml.safe_dump(patrol_config()))
    return runner.invoke(app, ["domain", str(d / "cfg.yaml")])


def test_unknown_cells_read_as_free_by_map_savers_free_thresh_are_named_with_the_fix(tmp_path):
    res = _unknown_hide_map(tmp_path, 0.25)
    assert res.exit_code == 2, res.output
    (line,) = res.output.strip().splitlines()
    assert line.startswith("rirl: error: ") and "Traceback" not in res.output
    x, y = centre(*HIDE)
    assert f"hiding_spot: ({x:g}, {y:g}) falls in a hallway cell" in line
    # (a long message keeps its head and its tail: under a deep tmp path, as pytest-xdist's,
    # the middle of the cause is cut, so only the cause's head is asserted with the fix)
    assert re.search(r"free_thresh 0\.25 reads unknown pixels \(map_saver's grey 205", line), line
    assert "set free_thresh: 0.196 in ring.yaml" in line and "occupied_thresh 0.65" in line
    # as the message says: map_server's free_thresh, and the map resolves
    assert _unknown_hide_map(tmp_path, 0.196).exit_code == 0


def test_a_hiding_spot_in_a_mapped_hallway_cell_names_no_threshold(tmp_path):
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path, free_thresh=0.25)
    cfg = patrol_config({"hiding_spot": centre(6, 5)})
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    res = runner.invoke(app, ["domain", str(tmp_path / "cfg.yaml")])
    assert res.exit_code == 2 and "falls in a hallway cell" in res.output
    assert "free_thresh" not in res.output


def test_sightings_beyond_the_view_range_name_the_scanners_reach():
    import numpy as np

    from robust_irl_cli.stages.ingest import _beyond_view_note

    note = ("sightings left out, farther than frames.view_margin (0.25 m) from every cell the "
            "range finder sees: 3 in hallway cells out of its view (of 10 from /scan); a "
            "wrong frame or map?")
    counts = {"off_map": 0, "on_wall": 0, "out_of_view": 3}
    said = _beyond_view_note(note, 2.5, counts, np.array([3.0, 3.5, 4.0]), reach=8.0)
    assert "3 of the 3 out of view lie beyond the view range of 2.5 m" in said
    assert said.endswith("; the scanner reaches 8 m (its LaserScans' range_max): set "
                         "domain.patrol.view_range to it, or leave view_range unset to follow it")
    assert "wrong frame" not in said
