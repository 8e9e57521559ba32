"""Patrol maps from ROS: map_server YAML + image files, a log's /map, zone features, and
`rirl domain` on such a map. The map files are drawn here, into tmp_path."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains import build_domain
from robust_irl_cli.domains.occupancy import (
    OccupancyGrid,
    free_fractions,
    grid_occupancy,
    occupancy_from_image,
)
from robust_irl_cli.errors import ConfigError, UserError
from robust_irl_cli.logs.mapfile import load_map, read_map_file, resolve_map_file
from robust_irl_cli.logs.occupancy import (
    DEFINITION,
    OCCUPANCY_GRID,
    domain_from_ingest,
    encode_occupancy_grid,
    log_map_config,
    read_map_topic,
)
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import config_from_mapping
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import learn

runner = CliRunner()

# A ring corridor around a block, with a side room (3 x 3 cells) off its east side through a
# one-cell door; the learner hides at the east end of the bottom corridor, looking west along
# it. Drawn at 4 pixels per 1 m cell: hallway 254 (free), walls 0, the block's inside and
# the hiding spot's cell as map_saver draws them (205 unknown, 0 wall).
RING = """\
###############
#.........#####
#.#######.#####
#.#     #.#...#
#.#     #.....#
#.#######.#...#
#.........H####
###############
"""
PX, RES = 4, 0.25  # pixels per cell, metres per pixel
SHADES = {"#": 0, "H": 0, " ": 205, ".": 254, "G": 254}
ROWS = len(RING.splitlines())


def ring_pixels(text: str = RING) -> np.ndarray:
    """``(rows * PX, cols * PX)`` uint8 grey, the image's first row the map's top."""
    a = np.array([[SHADES[ch] for ch in row] for row in text.splitlines()], dtype=np.uint8)
    return np.kron(a, np.ones((PX, PX), dtype=np.uint8))


def write_pgm(path: Path, pixels: np.ndarray, maxval: int = 255) -> Path:
    h, w = pixels.shape
    dtype = ">u2" if maxval > 255 else "u1"
    header = f"P5\n# CREATOR: map_saver.cpp {RES:.3f} m/pix\n{w} {h}\n{maxval}\n".encode()
    path.write_bytes(header + pixels.astype(dtype).tobytes())
    return path


def write_map(d: Path, image: str = "ring.pgm", origin=(0.0, 0.0, 0.0), name="ring.yaml",
              **extra) -> Path:
    params = {"image": image, "resolution": RES, "origin": list(origin), "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196, **extra}
    (d / name).write_text(yaml.safe_dump(params))
    return d / name


def centre(row: int, col: int, origin=(0.0, 0.0, 0.0)) -> list[float]:
    """The map-frame centre of cell (row, col) of RING (1 m cells)."""
    x, y = col + 0.5, ROWS - 1 - row + 0.5
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return [origin[0] + c * x - s * y, origin[1] + s * x + c * y]


HIDE, GOAL = (6, 10), (4, 12)
ROOM = [11.0, 2.0, 14.0, 5.0]  # the room's cells' centres: x 11.5..13.5, y 2.5..4.5


def patrol_config(extra_patrol=None, origin=(0.0, 0.0, 0.0), **domain) -> dict:
    patrol = {"map_file": "ring.yaml", "hiding_spot": centre(*HIDE, origin),
              "goal": centre(*GOAL, origin), **(extra_patrol or {})}
    return {"domain": {"kind": "patrol", "patrol": patrol, **domain}}


@pytest.fixture
def ring_dir(tmp_path):
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path)
    return tmp_path


def resolved(d: Path, mapping: dict, overrides=()):
    return resolve_map_file(config_from_mapping(mapping, overrides), d)


def ascii_twin(origin=(0.0, 0.0, 0.0), **patrol):
    """The same domain from the ASCII map with 'G' marked, placed at ``origin``."""
    rows = [list(r) for r in RING.splitlines()]
    rows[GOAL[0]][GOAL[1]] = "G"
    text = "".join("".join(r) + "\n" for r in rows)
    return config_from_mapping({"domain": {"kind": "patrol", "patrol": {
        "map": text, "map_origin": list(origin), **patrol}}})


def assert_same_domain(a, b):
    assert a.mdp.state_names == b.mdp.state_names
    assert a.mdp.feature_names == b.mdp.feature_names
    assert (a.mdp.transitions != b.mdp.transitions).nnz == 0
    np.testing.assert_array_equal(a.mdp.features, b.mdp.features)
    np.testing.assert_allclose(a.geometry.positions, b.geometry.positions, atol=1e-12)
    np.testing.assert_allclose(a.geometry.headings, b.geometry.headings, atol=1e-12)
    np.testing.assert_allclose(a.geometry.listener, b.geometry.listener, atol=1e-12)
    np.testing.assert_array_equal(a.geometry.in_view, b.geometry.in_view)
    np.testing.assert_array_equal(a.grid.walkable, b.grid.walkable)
    assert (a.grid.hide, a.grid.goal) == (b.grid.hide, b.grid.goal)
    np.testing.assert_allclose(a.grid.origin, b.grid.origin, atol=1e-12)


# ------------------------------------------------------------------------ the hand-drawn ring

def test_the_ring_map_file_gives_the_domain_drawn(tmp_path):
    origin = (-3.0, -2.0, 0.0)
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path, origin=origin)
    cfg = resolved(tmp_path, patrol_config(origin=origin))
    dom = build_domain(cfg.domain)
    assert cfg.domain.patrol.map_file == "" and cfg.domain.patrol.hiding_spot is None
    assert_same_domain(dom, build_domain(ascii_twin(origin).domain))
    # cells: the ring (26) and the door and room (10); walls everywhere else
    assert dom.grid.walkable.sum() == 36 and dom.mdp.num_states == 144
    assert dom.grid.walkable[4, 10] and not dom.grid.walkable[3, 10]  # the door, its wall
    assert not dom.grid.walkable[3:5, 3:8].any()  # the block's unknown inside is wall
    # the listener sits at the hiding spot's centre, in the map frame
    np.testing.assert_allclose(dom.geometry.listener, centre(*HIDE, origin))
    np.testing.assert_allclose(dom.geometry.positions.min(axis=0), [-3 + 1.5, -2 + 1.5])
    # the field of view: the bottom corridor within 5 m of the hiding spot, and the corner
    # cell diagonally beside it; not the room behind the wall
    seen = {(int(r), int(c)) for r, c in dom.cells[dom.geometry.in_view]}
    assert seen == {(6, c) for c in range(5, 10)} | {(5, 9)}


def test_a_16_bit_pgm_and_pngs_read_as_the_8_bit_pgm(ring_dir):
    base = read_map_file(ring_dir / "ring.yaml")
    px = ring_pixels()
    write_pgm(ring_dir / "r16.pgm", px.astype(np.uint16) * 257, maxval=65535)
    Image.fromarray(px, "L").save(ring_dir / "r.png")
    Image.fromarray(np.stack([px, px, px], axis=-1), "RGB").save(ring_dir / "rgb.png")
    Image.fromarray(px.astype(np.uint16) * 257).save(ring_dir / "r16.png")
    for image in ("r16.pgm", "r.png", "rgb.png", "r16.png"):
        occ = read_map_file(write_map(ring_dir, image=image, name=f"{image}.yaml"))
        assert occ.same_map(base), image
    assert set(np.unique(base.data)) == {-1, 0, 100}
    # an opaque alpha channel is averaged in (trinary), as map_server does: the unknown grey
    # 205 then reads as free (p = 1 - (3 * 205 + 255) / 4 / 255 = 0.147 < free_thresh)
    rgba = np.stack([px, px, px, np.full_like(px, 255)], axis=-1)
    Image.fromarray(rgba, "RGBA").save(ring_dir / "rgba.png")
    occ = read_map_file(write_map(ring_dir, image="rgba.png", name="rgba.yaml"))
    assert (occ.data == np.where(base.data == -1, 0, base.data)).all()
    # the message's row 0 is the image's last row
    assert (base.data[0] == 100).all() and (base.data[PX, PX:PX * 10] == 0).all()


def test_negate_swaps_black_and_white(ring_dir):
    px = ring_pixels()
    write_pgm(ring_dir / "neg.pgm", 255 - px)
    occ = read_map_file(write_map(ring_dir, image="neg.pgm", name="neg.yaml", negate=1))
    assert occ.same_map(read_map_file(ring_dir / "ring.yaml"))


# ------------------------------------------------------------------ map_server's conventions

def occ_of(values, mode, negate=False, max_value=255, free=0.196, occupied=0.65):
    px = np.asarray(values, dtype=np.int64).reshape(1, -1)
    return occupancy_from_image(px, max_value, mode=mode, negate=negate, free_thresh=free,
                                occupied_thresh=occupied)[0].tolist()


def test_trinary_follows_map_server():
    # p = (255 - v) / 255: 254 free, 205 (p = 0.196...) unknown, 0 occupied; thresholds strict
    assert occ_of([254, 205, 0, 128], "trinary") == [0, -1, 100, -1]
    assert occ_of([254, 205, 0, 128], "trinary", negate=True) == [100, 100, 0, -1]
    # map_saver's default free_thresh 0.25 reads its own unknown grey (205) as free
    assert occ_of([205], "trinary", free=0.25) == [0]
    # 16 bits: the same shades
    assert occ_of([254 * 257, 205 * 257, 0], "trinary", max_value=65535) == [0, -1, 100]


def test_trinary_with_alpha_averages_it_in_and_scale_makes_it_unknown():
    px = np.array([[[254, 254, 254, 255], [254, 254, 254, 0], [0, 0, 0, 0]]])
    tri = occupancy_from_image(px, 255, mode="trinary", negate=False, free_thresh=0.196,
                               occupied_thresh=0.65)[0].tolist()
    assert tri == [0, -1, 100]  # (3 * 254 + 0) / 4 = 190.5: p = 0.25; (0 + 0) / 4: p = 1
    scale = occupancy_from_image(px, 255, mode="scale", negate=False, free_thresh=0.196,
                                 occupied_thresh=0.65)[0].tolist()
    assert scale == [0, -1, -1]


def test_scale_interpolates_between_the_thresholds():
    # v = 153: p = 0.4, halfway between 0.2 and 0.6 -> 50; v = 128: p = 0.498 -> rint(74.51) = 75
    out = occ_of([153, 128, 255, 0], "scale", free=0.2, occupied=0.6)
    assert out == [50, 75, 0, 100]


def test_raw_reads_the_value_itself_and_ignores_negate():
    assert occ_of([0, 37, 100, 101, 255], "raw") == [0, 37, 100, -1, -1]
    assert occ_of([0, 37, 100, 101, 255], "raw", negate=True) == [0, 37, 100, -1, -1]
    assert occ_of([37 * 257], "raw", max_value=65535) == [37]


def test_mode_from_the_yaml(ring_dir):
    px = np.array([[0, 60, 100, 200]] * 4, dtype=np.uint8)
    write_pgm(ring_dir / "raw.pgm", px)
    occ = read_map_file(write_map(ring_dir, image="raw.pgm", name="raw.yaml", mode="raw"))
    assert occ.data[0].tolist() == [0, 60, 100, -1]


# ---------------------------------------------------------------------------- resampling

def test_a_cell_is_hallway_when_its_free_fraction_passes_the_threshold(tmp_path):
    # cell (1, 5) of the top corridor: 3 of its 4 pixel columns free
    px = ring_pixels()
    px[1 * PX:2 * PX, 5 * PX + 3] = 0  # a thin wall inside it
    write_pgm(tmp_path / "ring.pgm", px)
    write_map(tmp_path)
    occ = read_map_file(tmp_path / "ring.yaml")
    assert free_fractions(occ, 1.0)[1, 5] == pytest.approx(0.75)
    half = build_domain(resolved(tmp_path, patrol_config()).domain)
    assert half.grid.walkable[1, 5]
    strict = build_domain(resolved(tmp_path, patrol_config({"free_fraction": 0.8})).domain)
    assert not strict.grid.walkable[1, 5] and strict.grid.walkable.sum() == 35
    # unknown never counts as free, whatever the threshold
    assert free_fractions(occ, 1.0)[3:5, 3:8].max() == 0.0


def test_cells_of_two_metres_and_a_free_island_dropped(tmp_path):
    px = ring_pixels()
    px[3 * PX:5 * PX, 4 * PX:6 * PX] = 254  # a free island inside the block
    write_pgm(tmp_path / "ring.pgm", px)
    write_map(tmp_path)
    dom = build_domain(resolved(tmp_path, patrol_config()).domain)
    assert not dom.grid.walkable[3:5, 3:8].any()  # the island is not the goal's hallway
    occ = read_map_file(tmp_path / "ring.yaml")
    assert free_fractions(occ, 2.0).shape == (4, 8)  # 15 cells of 1 m -> 8 of 2 m


def test_a_hallway_on_the_image_edge_gets_a_wall_ring(tmp_path):
    px = ring_pixels()[PX:-PX, PX:-PX]  # the outer walls cut away
    write_pgm(tmp_path / "ring.pgm", px)
    write_map(tmp_path, origin=(1.0, 1.0, 0.0))  # so the map frame stays the same
    dom = build_domain(resolved(tmp_path, patrol_config()).domain)
    assert_same_domain(dom, build_domain(ascii_twin().domain))


def test_a_yawed_origin_rotates_the_domain(tmp_path):
    origin = (2.0, -1.0, math.pi / 2)
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path, origin=origin)
    dom = build_domain(resolved(tmp_path, patrol_config(origin=origin)).domain)
    flat = build_domain(ascii_twin().domain)
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(dom.geometry.positions, flat.geometry.positions @ rot.T + [2, -1],
                               atol=1e-12)
    turned = np.angle(np.exp(1j * (flat.geometry.headings + math.pi / 2)))
    np.testing.assert_allclose(dom.geometry.headings, turned, atol=1e-12)
    assert (dom.mdp.transitions != flat.mdp.transitions).nnz == 0
    np.testing.assert_array_equal(dom.geometry.in_view, flat.geometry.in_view)
    row, col = dom.cell_at(dom.geometry.positions)
    np.testing.assert_array_equal(np.stack([row, col], axis=1), dom.cells)


def test_the_view_fraction_follows_the_map_origin(tmp_path):
    from robust_irl_cli.sensors.observation import in_view_fraction, support_motions

    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path, origin=(-3.0, -2.0, 0.0))
    moved = build_domain(resolved(tmp_path, patrol_config(origin=(-3.0, -2.0, 0.0))).domain)
    flat = build_domain(ascii_twin().domain)
    np.testing.assert_array_equal(in_view_fraction(support_motions(moved), moved),
                                  in_view_fraction(support_motions(flat), flat))


# ------------------------------------------------------------------------------ bad inputs

def _error(d: Path, mapping: dict, overrides=()) -> str:
    with pytest.raises(ConfigError) as exc:
        build_domain(resolved(d, mapping, overrides).domain)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("yaml_text, expected", [
    ("image: ring.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n",
     "missing key 'free_thresh'"),
    ("image: ring.pgm\nresolution: 0.25\norigin: [0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\n", "origin must be [x, y, yaw]"),
    ("image: ring.pgm\nresolution: -1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\n", "resolution must be > 0"),
    ("image: ring.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.2\n"
     "free_thresh: 0.65\n", "0 <= free_thresh < occupied_thresh <= 1"),
    ("image: ring.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 2\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\n", "negate must be 0 or 1"),
    ("image: ring.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\nmode: fancy\n", "mode must be one of trinary, scale, raw"),
    ("image: gone.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\n", "gone.pgm not found"),
    ("image: ring.yaml\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
     "free_thresh: 0.2\n", "not an image Pillow can read"),
    ("- a list\n", "not a map_server YAML file"),
    ("image: [unclosed\n", "invalid YAML"),
])
def test_a_bad_map_file_is_one_line_naming_the_key(ring_dir, yaml_text, expected):
    (ring_dir / "ring.yaml").write_text(yaml_text)
    msg = _error(ring_dir, patrol_config())
    assert msg.startswith("domain.patrol.map_file: ") and expected in msg, msg


@pytest.mark.parametrize("patrol, expected", [
    ({"map_file": "nowhere.yaml"}, "map file not found"),
    ({"hiding_spot": centre(6, 5)}, "hiding_spot: (5.5, 1.5) falls in a hallway cell"),
    ({"hiding_spot": centre(3, 5)}, "is not beside the hallway"),
    ({"goal": centre(3, 5)}, "goal: (5.5, 4.5) falls in cell (row 3, column 5)"),
    ({"goal": [100.0, 0.0]}, "goal: (100, 0) lies outside the map"),
    ({"zones": {"attic": [20, 20, 30, 30]}}, "zones.attic: holds no hallway cell"),
])
def test_bad_spots_and_zones_are_one_line(ring_dir, patrol, expected):
    msg = _error(ring_dir, patrol_config(patrol))
    assert expected in msg, msg


@pytest.mark.parametrize("patrol, expected", [
    ({"map": "###\n#H#\n#G#\n###\n"}, "map_file: given with domain.patrol.map"),
    ({"goal": None}, "domain.patrol.goal: required with map_file"),
    ({"map_origin": [1, 2, 0]}, "map_origin: only for an ASCII map"),
    ({"zones": {"a b": [0, 0, 1, 1]}}, "a zone's name is letters"),
    ({"zones": {"w": [3, 0, 1, 1]}}, "xmin < xmax"),
])
def test_conflicting_keys_are_config_errors(patrol, expected):
    with pytest.raises(ConfigError, match=None) as exc:
        config_from_mapping(patrol_config(patrol))
    assert expected in str(exc.value), str(exc.value)


def test_cells_finer_than_the_pixels_are_refused(ring_dir):
    msg = _error(ring_dir, patrol_config(), ["domain.cell_size=0.1"])
    assert "domain.cell_size: 0.1 m is finer than the map's resolution" in msg


def test_an_unresolved_map_file_and_a_log_map_tell_what_to_do():
    with pytest.raises(ConfigError, match="resolve_map_file"):
        build_domain(config_from_mapping(patrol_config()).domain)
    no_map = patrol_config()
    del no_map["domain"]["patrol"]["map_file"]
    with pytest.raises(ConfigError, match="only rirl ingest and rirl learn read"):
        build_domain(config_from_mapping(no_map).domain)


def test_rirl_domain_refuses_a_bad_map_file_on_one_line(ring_dir):
    (ring_dir / "cfg.yaml").write_text(yaml.safe_dump(patrol_config({"goal": centre(3, 5)})))
    res = runner.invoke(app, ["domain", str(ring_dir / "cfg.yaml")])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rirl: error: ")
    assert "domain.patrol.goal" in lines[0] and "Traceback" not in res.output


# ------------------------------------------------------------------------------------ zones

def test_zone_features_mark_the_room(ring_dir):
    cfg = resolved(ring_dir, patrol_config({"zones": {"room": ROOM}}),
                   ["domain.reward.in_zone:room=1.0"])
    dom = build_domain(cfg.domain)
    names = dom.mdp.feature_names
    assert names == ("moved_forward", "turned", "in_zone:room")
    inside = dom.mdp.features[:, :, 2]
    assert (inside == inside[:, :1]).all()  # a state feature: the same for every action
    room = {tuple(c) for c in dom.cells[inside[:, 0] == 1]}
    assert room == {(r, c) for r in range(3, 6) for c in range(11, 14)}
    assert dom.theta_true.tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ConfigError, match="domain.reward.in_zone:hall: unknown feature"):
        build_domain(resolved(ring_dir, patrol_config({"zones": {"room": ROOM}}),
                              ["domain.reward.in_zone:hall=1.0"]).domain)


ZONE_REWARD = {"moved_forward": 0.2, "turned": -0.1, "in_zone:room": 1.0}
LOW_NOISE = ["sound.noise_std=0.0001", "ingest.window=20", "simulate.policy=soft",
             "learn.observation=fused", "learn.bootstrap=0"]  # intervals: test_bootstrap.py


def test_a_reward_that_prefers_the_room_is_learned_from_noisy_logs(ring_dir):
    mapping = patrol_config({"zones": {"room": ROOM}}, reward=ZONE_REWARD)
    cfg = resolved(ring_dir, mapping, LOW_NOISE)
    log = ring_dir / "zone.mcap"
    write_log(cfg, 1, log, epochs=1200)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = learn(log, cfg, ["robust"], Cache(ring_dir / "cache"))
    [(res, _, _)] = results
    assert res["ile"] == 0.0 and res["policy_agreement"] == 1.0
    theta = res["theta"]
    assert theta["in_zone:room"] > 0 and theta["turned"] < 0
    # the learned reward's patrol, from the far corner of the ring, ends up circling the room
    from robust_irl_cli.core.planning import value_iteration
    from robust_irl_cli.domains import greedy_route

    dom = build_domain(cfg.domain)
    learned = np.array([theta[n] for n in dom.mdp.feature_names])
    policy = value_iteration(dom.mdp, learned, dom.discount).policy
    _, cycle = greedy_route(dom, policy, start=dom.mdp.state_names.index("r1c1E"))
    assert {tuple(dom.cells[s]) for s, _ in cycle} <= {(r, c) for r in range(3, 6)
                                                      for c in range(11, 14)}


# ------------------------------------------------------------------------------ the log's /map

def test_a_simulated_log_carries_its_map(ring_dir):
    cfg = resolved(ring_dir, patrol_config(), ["topics.ground_truth="])
    log = ring_dir / "ring.mcap"
    summary = write_log(cfg, 0, log, epochs=5)
    assert summary["messages"]["/map"] == 1
    dom = build_domain(cfg.domain)
    occ = read_map_topic(log)
    assert occ.same_map(grid_occupancy(dom.grid, dom.cell_size))
    assert occ.frame_id == "map" and occ.resolution == 1.0
    # a config that names no map takes the log's, and builds the same domain
    no_map = patrol_config()
    del no_map["domain"]["patrol"]["map_file"]
    from_log = log_map_config(config_from_mapping(no_map), [log])
    assert_same_domain(build_domain(from_log.domain), dom)


def test_a_log_map_at_a_finer_resolution_and_a_yaw(tmp_path):
    origin = (1.0, 2.0, 0.3)
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path, origin=origin)
    occ = read_map_file(tmp_path / "ring.yaml")
    back = _roundtrip(tmp_path, [occ])
    assert back.same_map(occ)
    no_map = patrol_config(origin=origin)
    del no_map["domain"]["patrol"]["map_file"]
    a = log_map_config(config_from_mapping(no_map), [tmp_path / "maps.mcap"])
    b = resolved(tmp_path, patrol_config(origin=origin))
    assert_same_domain(build_domain(a.domain), build_domain(b.domain))


def _roundtrip(d: Path, maps: list[OccupancyGrid], topic: str = "/map"):
    """Write ``maps`` on ``topic`` into ``d/maps.mcap`` (one per second) and read its /map."""
    from mcap.writer import Writer

    with open(d / "maps.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema(OCCUPANCY_GRID, "ros2msg", DEFINITION.encode())
        cid = w.register_channel(topic, "cdr", sid)
        for i, occ in enumerate(maps):
            t = (1_700_000_000 + i) * 10**9
            w.add_message(cid, t, encode_occupancy_grid(occ, t), t)
        w.finish()
    return read_map_topic(d / "maps.mcap")


def test_a_log_map_in_another_frame_than_the_map_frame_is_refused(tmp_path):
    write_pgm(tmp_path / "ring.pgm", ring_pixels())
    write_map(tmp_path)
    occ = dataclasses.replace(read_map_file(tmp_path / "ring.yaml"), frame_id="world")
    _roundtrip(tmp_path, [occ])
    no_map = patrol_config()
    del no_map["domain"]["patrol"]["map_file"]
    with pytest.raises(UserError, match=r"its /map is in frame 'world', not the map frame "
                       r"'map'.*set frames.map_frame: world"):
        log_map_config(config_from_mapping(no_map), [tmp_path / "maps.mcap"])
    named = config_from_mapping(no_map, ["frames.map_frame=world"])
    assert log_map_config(named, [tmp_path / "maps.mcap"]).domain.patrol.map


def test_a_map_that_changes_mid_log_is_refused(tmp_path):
    a = OccupancyGrid(np.zeros((3, 4), dtype=np.int8), 0.5, (0.0, 0.0, 0.0))
    again = OccupancyGrid(a.data.copy(), 0.5, (0.0, 0.0, 0.0))
    assert _roundtrip(tmp_path, [a, again, a]).same_map(a)  # republished: fine
    grown = OccupancyGrid(np.where(np.arange(4) < 2, 0, -1).astype(np.int8)[None].repeat(3, 0),
                          0.5, (0.0, 0.0, 0.0))
    with pytest.raises(UserError, match=r"changes during the log \(first at t=1700000000.000 s, "
                       r"another at t=1700000001.000 s\).*map_saver_cli"):
        _roundtrip(tmp_path, [a, grown])


def test_a_log_without_a_map_and_a_config_naming_none(tmp_path):
    a = OccupancyGrid(np.zeros((3, 4), dtype=np.int8), 0.5, (0.0, 0.0, 0.0))
    assert _roundtrip(tmp_path, [a], topic="/other") is None
    no_map = patrol_config()
    del no_map["domain"]["patrol"]["map_file"]
    with pytest.raises(UserError, match="the log has none on /map"):
        log_map_config(config_from_mapping(no_map), [tmp_path / "maps.mcap"])


def test_learn_takes_the_map_the_ingest_resolved_from_the_log(ring_dir):
    cfg = resolved(ring_dir, patrol_config(), ["topics.ground_truth=", "ingest.window=5"])
    log = ring_dir / "ring.mcap"
    write_log(cfg, 0, log, epochs=10)
    no_map = patrol_config()
    del no_map["domain"]["patrol"]["map_file"]
    user = config_from_mapping(no_map, ["topics.ground_truth=", "ingest.window=5"])
    # what ingest does with the wiring: resolve from the log, then ingest as today
    entry = ingest_logs([log], log_map_config(user, [log]), Cache(ring_dir / "cache"))
    meta = load_ingest(entry).meta
    learned = domain_from_ingest(user, meta)
    assert_same_domain(build_domain(learned.domain), build_domain(cfg.domain))
    with pytest.raises(UserError, match="resampled the log's map to 1 m cells"):
        domain_from_ingest(config_from_mapping(no_map, ["domain.cell_size=2"]), meta)


# --------------------------------------------------------------------------- rirl domain

def test_rirl_domain_describes_and_draws_a_map_file(ring_dir):
    (ring_dir / "cfg.yaml").write_text(yaml.safe_dump(patrol_config({"zones": {"room": ROOM}})))
    png = ring_dir / "map.png"
    res = runner.invoke(app, ["domain", str(ring_dir / "cfg.yaml"), "--plot", str(png)])
    assert res.exit_code == 0, res.output
    assert "grid                 8 x 15 cells of 1 m, 36 hallway" in res.stdout
    assert "map image            60 x 32 pixels of 0.25 m" in res.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svgs = []
    for name in ("a.svg", "b.svg"):
        runner.invoke(app, ["domain", str(ring_dir / "cfg.yaml"), "--plot", str(ring_dir / name)])
        svgs.append((ring_dir / name).read_bytes())
    assert svgs[0] == svgs[1] and b"<image" in svgs[0]  # the occupancy grid underneath
    info = json.loads(runner.invoke(app, ["domain", str(ring_dir / "cfg.yaml"), "--json"]).stdout)
    assert info["features"][-1] == "in_zone:room" and info["grid"]["hallway_cells"] == 36
    assert info["map_image"] == {"width": 60, "height": 32, "resolution_m": 0.25}


def test_load_map_keeps_the_occupancy_for_the_plot(ring_dir):
    cfg, occ = load_map(config_from_mapping(patrol_config()), ring_dir)
    assert occ is not None and occ.shape == (32, 60)
    same, none = load_map(cfg, ring_dir)
    assert none is None and same is cfg
