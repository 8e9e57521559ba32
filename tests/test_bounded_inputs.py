"""Bounded work from small files (issue 25, item 2, and the 0x0 /map of item 3): a grid of
too many points, a YAML alias bomb, a map image or a log's /map far larger than its file are
each refused on one line (exit 2) naming the size and the limit, or read within a memory
bound; nothing expands without end."""

from __future__ import annotations

import resource
import struct
import subprocess
import sys
import textwrap
import time
import tracemalloc
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from paths import CONFIGS, PATROL_YAML, RIRL
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains.occupancy import OccupancyGrid
from robust_irl_cli.errors import ConfigError, UserError
from robust_irl_cli.logs.mapfile import MAX_MAP_PIXELS, read_map_file
from robust_irl_cli.logs.occupancy import (
    DEFINITION,
    OCCUPANCY_GRID,
    encode_occupancy_grid,
    log_map_config,
)
from robust_irl_cli.settings import config_from_mapping, load_config
from robust_irl_cli.settings.safe_yaml import MAX_YAML_NODES, short
from robust_irl_cli.sweep.grid import MAX_POINTS, GridError
from robust_irl_cli.sweep.gridfile import read_grid

runner = CliRunner()
ENV = {"COLUMNS": "200", "TERM": "dumb"}
MB = 1 << 20


def _one_line(res) -> str:
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rirl: error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


def _bounded(args, timeout=60, memory=1500 * MB, cwd=None):
    """Run rirl in a subprocess whose address space is capped, so that a defect shows as a
    MemoryError (a traceback) or a timeout, not as a machine out of memory."""
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    return subprocess.run([*RIRL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=cap, cwd=cwd,
                          env={**ENV, "PATH": "/usr/bin:/bin"})


def _one_line_sub(proc) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rirl: error: "), proc.stderr[-2000:]
    return lines[0]


# ------------------------------------------------------------------------------------ grids

def _grid(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "g.yaml"
    path.write_text(f"configs: [{CONFIGS / 'corridor.yaml'}]\nmethods: [mlt]\n"
                    + textwrap.dedent(body))
    return path


def test_a_grid_of_ten_billion_points_is_counted_not_expanded(tmp_path):
    values = ", ".join(str(i / 100) for i in range(1, 11))
    keys = ["sound.noise_std", "sound.k_move", "sound.k_turn", "sound.k_stop",
            "sound.coverage", "sound.model_noise", "range.noise_std", "range.rate_hz",
            "range.detect_prob"]
    axes = "".join(f"  {key}: [{values}]\n" for key in keys)
    path = _grid(tmp_path, "seeds: 10\naxes:\n" + axes)
    t = time.monotonic()
    line = _one_line_sub(_bounded(["sweep", path, "--out", tmp_path / "o", "-q"]))
    assert time.monotonic() - t < 30
    assert "10000000000 points" in line and f"limit is {MAX_POINTS}" in line, line
    assert not (tmp_path / "o").exists()


def test_a_billion_seeds_is_one_line_not_a_memory_error(tmp_path):
    path = _grid(tmp_path, "seeds: 1000000000\n")
    line = _one_line_sub(_bounded(["sweep", path, "--out", tmp_path / "o", "-q"]))
    assert "1000000000 points" in line and str(MAX_POINTS) in line, line


def test_the_fast_subset_and_included_grids_are_counted_too(tmp_path):
    path = _grid(tmp_path, "seeds: 2\nfast: {seeds: 100000000}\n")
    with pytest.raises(GridError, match=r"fast.*100000000 points"):
        read_grid(path)
    sub = _grid(tmp_path, f"seeds: {MAX_POINTS // 2 + 1}\n")
    top = tmp_path / "top.yaml"
    (tmp_path / "b.yaml").write_text(sub.read_text().replace("configs:", "name: b\nconfigs:"))
    top.write_text("include: [g.yaml, b.yaml]\n")
    with pytest.raises(GridError, match=rf"{2 * (MAX_POINTS // 2 + 1)} points"):
        read_grid(top)
    # at the limit is fine
    ok = _grid(tmp_path, f"seeds: {MAX_POINTS}\n")
    grid, _ = read_grid(ok)
    assert len(grid.points()) == MAX_POINTS


# ------------------------------------------------------------------------- YAML alias bombs

def _bomb(levels: int = 9, key: str = "x") -> str:
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        refs = ", ".join([f"*a{i - 1}"] * 9)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return "\n".join(lines) + f"\n{key}: *a{levels - 1}\n"


def test_a_billion_laughs_config_is_refused_at_once(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text("domain:\n  kind: corridor\nsimulate:\n"
                    + textwrap.indent(_bomb(key="policy"), "  "))
    assert path.stat().st_size < 700
    t = time.monotonic()
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert time.monotonic() - t < 5
    msg = str(err.value)
    assert "alias" in msg and str(MAX_YAML_NODES) in msg and len(msg) < 400, msg
    proc = _bounded(["simulate", "--config", path, "--out", tmp_path / "s.mcap"], timeout=60)
    line = _one_line_sub(proc)
    assert "alias" in line and len(line) < 400


def test_a_billion_laughs_grid_and_set_value_are_refused(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text(f"configs: [{CONFIGS / 'corridor.yaml'}]\nmethods: [mlt]\nseeds: 1\n"
                    + "description: " + "{" + ", ".join(_bomb().splitlines()) + "}\n")
    t = time.monotonic()
    line = _one_line_sub(_bounded(["sweep", path, "--out", tmp_path / "o", "-q"]))
    assert time.monotonic() - t < 30 and "alias" in line and len(line) < 400, line
    # small aliases are fine (a config's anchors), a bomb in --set is not
    small = tmp_path / "small.yaml"
    small.write_text("domain: {kind: corridor}\nsound: {k_move: &k 0.9, k_turn: *k}\n")
    assert load_config(small).sound.k_turn == 0.9
    flow = "&a0 [x, x, x, x, x, x, x, x, x]"
    for i in range(1, 9):
        flow = f"&a{i} [{flow}, " + ", ".join([f"*a{i - 1}"] * 8) + "]"
    with pytest.raises(ConfigError, match="alias"):
        config_from_mapping({}, [f"learn.restarts={flow}"])


def test_long_values_in_messages_are_cut():
    assert short("x" * 10_000).endswith("…") and len(short("x" * 10_000)) <= 210
    shared = [[1] * 50] * 50
    for _ in range(8):  # a value whose repr would be 50**9 items long
        shared = [shared] * 50
    assert len(short(shared)) <= 210
    assert short("abc") == "'abc'" and short(3) == "3"
    with pytest.raises(GridError) as err:
        from robust_irl_cli.sweep.grid import parse_part

        parse_part({"name": "n" * 5000 + "!", "configs": ["a.yaml"]}, "g.yaml", ".")
    assert len(str(err.value)) < 400


# ------------------------------------------------------------------------------ map images

def _png_header(width: int, height: int, colour: int = 0) -> bytes:
    """A PNG whose header says ``width x height`` grey (colour 0) or RGBA (6) pixels, with
    a few bytes of data: what a hostile 'small file' looks like to the header check."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))


def _map_yaml(d: Path, image: str, **extra) -> Path:
    params = {"image": image, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196, **extra}
    (d / "m.yaml").write_text(yaml.safe_dump(params))
    return d / "m.yaml"


@pytest.mark.parametrize(("width", "height", "colour"),
                         [(12000, 12000, 0), (9000, 9000, 6), (20000, 20000, 0),
                          (1, 100_000_000, 0)])
def test_a_map_image_beyond_the_pixel_budget_is_refused_with_its_size(tmp_path, width,
                                                                       height, colour):
    (tmp_path / "big.png").write_bytes(_png_header(width, height, colour))
    path = _map_yaml(tmp_path, "big.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no DecompressionBombWarning on the terminal
        with pytest.raises(ConfigError) as err:
            read_map_file(path)
    msg = str(err.value)
    assert f"{width} x {height} pixels" in msg and f"{MAX_MAP_PIXELS}" in msg, msg


_PEAK = """
import resource, sys
from robust_irl_cli.logs.mapfile import read_map_file
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
occ = read_map_file(sys.argv[1])
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(occ.shape[0], occ.shape[1], occ.data.dtype, int(occ.data.sum()), (peak - base) // 1024)
"""


@pytest.mark.parametrize("mode", ["L", "RGBA"])
def test_a_map_image_is_read_at_about_a_byte_per_pixel(tmp_path, mode):
    from PIL import Image

    n = 3000
    a = np.full((n, n), 254, np.uint8)
    a[:40] = 0
    im = (Image.fromarray(a, "L") if mode == "L" else
          Image.fromarray(np.stack([a, a, a, np.full_like(a, 255)], -1), "RGBA"))
    im.save(tmp_path / "m.png")
    path = _map_yaml(tmp_path, "m.png")
    out = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out[:3] == [str(n), str(n), "int8"]
    assert int(out[3]) == 40 * n * 100  # the top rows are walls (100), the rest free (0)
    # 9 Mpx: a byte each for the result, Pillow's own image (4 bytes a pixel for RGBA) and
    # strips; the float64 copies made it 700 MB (grey) and 1.1 GB (RGBA)
    bound = (4 if mode == "RGBA" else 1) * n * n / MB + 9 + 80
    assert int(out[4]) < bound, (out, bound)


# --------------------------------------------------------------------------------- log /map

def _map_log(path: Path, occ: OccupancyGrid) -> Path:
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2")
        sid = w.register_schema(OCCUPANCY_GRID, "ros2msg", DEFINITION.encode())
        cid = w.register_channel("/map", "cdr", sid)
        t = 1_700_000_000 * 10 ** 9
        w.add_message(cid, t, encode_occupancy_grid(occ, t), t)
        w.finish()
    return path


def _no_map_config(cell_size: float, hide, goal, *sets):
    return config_from_mapping({"domain": {"kind": "patrol", "cell_size": cell_size, "patrol": {
        "hiding_spot": list(hide), "goal": list(goal)}}}, list(sets))


def test_a_large_log_map_is_resampled_without_a_text_detour(tmp_path):
    n = 8000
    data = np.zeros((n, n), np.int8)
    data[:40], data[:, :40] = 100, 100  # walls along two edges (2 m at 0.05 m a pixel)
    log = _map_log(tmp_path / "big.mcap", OccupancyGrid(data, 0.05, (0.0, 0.0, 0.0)))
    del data
    assert log.stat().st_size < 300_000
    cfg = _no_map_config(2.0, (5.0, 1.0), (5.0, 3.0))
    tracemalloc.start()
    t = time.monotonic()
    try:
        out = log_map_config(cfg, [log])
        took = time.monotonic() - t
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    rows = out.domain.patrol.map.splitlines()
    assert len(rows) == 202 and {len(r) for r in rows} == {202}  # 200 cells and a wall ring
    # 64 Mpx: the message's bytes, the grid and one free mask; the int32 counts, the per-cell
    # Python strings and float copies made it 1.4 GB and 14 s
    assert peak < 330 * MB, peak / MB
    assert took < 8, took


def test_a_log_map_of_too_many_cells_is_refused_before_resampling(tmp_path):
    from robust_irl_cli.domains.occupancy import MAX_GRID_CELLS

    data = np.zeros((3000, 3000), np.int8)
    log = _map_log(tmp_path / "fine.mcap", OccupancyGrid(data, 0.05, (0.0, 0.0, 0.0)))
    with pytest.raises(ConfigError) as err:
        log_map_config(_no_map_config(0.05, (0.025, 0.025), (1.025, 1.025)), [log])
    msg = str(err.value)
    assert "3000 x 3000 cells" in msg and str(MAX_GRID_CELLS) in msg and "cell_size" in msg


def test_a_0x0_log_map_is_one_line(tmp_path):
    log = _map_log(tmp_path / "zero.mcap",
                   OccupancyGrid(np.zeros((0, 0), np.int8), 0.05, (0.0, 0.0, 0.0)))
    with pytest.raises(UserError, match=r"/map.*is empty \(0 x 0 cells\)"):
        log_map_config(_no_map_config(1.0, (0.5, 0.5), (1.5, 1.5)), [log])
    cfg = tmp_path / "c.yaml"
    data = yaml.safe_load(Path(PATROL_YAML).read_text())
    patrol = data["domain"]["patrol"]
    patrol.pop("map", None)
    patrol.update(hiding_spot=[0.5, 0.5], goal=[1.5, 1.5])
    cfg.write_text(yaml.safe_dump(data))
    res = runner.invoke(app, ["ingest", str(log), "--config", str(cfg), "--cache-dir",
                              str(tmp_path / "c")], env=ENV)
    assert "is empty (0 x 0 cells)" in _one_line(res)
