"""benchmarks/bench_building.py's floor: the map it draws builds the domain it describes.

Only the map generator and the domain are exercised here (a few seconds); the pipeline
itself is the benchmark's to run."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
import yaml
from paths import ROOT


def _load_bench():
    path = ROOT / "benchmarks" / "bench_building.py"
    spec = importlib.util.spec_from_file_location("bench_building", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_building", module)
    spec.loader.exec_module(module)
    return module


bench = _load_bench()


def union_cells(floor, cell: float) -> int:
    """Cells of ``cell`` metres covered by the plan's free rectangles (all on whole metres)."""
    n = round(1 / cell)
    covered = np.zeros((floor.height * n, floor.width * n), dtype=bool)
    for x0, y0, x1, y1 in floor.free:
        covered[round(y0 * n):round(y1 * n), round(x0 * n):round(x1 * n)] = True
    return int(covered.sum())


def cell_box(domain, cell: tuple[int, int]) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` of grid cell (row, col), map frame (the origin is (0, 0))."""
    rows = domain.grid.shape[0]
    size = domain.cell_size
    row, col = cell
    return (col * size, (rows - 1 - row) * size, (col + 1) * size, (rows - row) * size)


def inside(point, box) -> bool:
    return box[0] <= point[0] < box[2] and box[1] <= point[1] < box[3]


@pytest.mark.parametrize("cell", [1.0, 0.5])
def test_the_small_floor_gives_the_domain_its_plan_describes(tmp_path, cell):
    config = bench.make_building(tmp_path, 36, 20, cell=cell, resolution=0.25)
    floor = bench.floor_plan(36, 20)
    written = yaml.safe_load(config.read_text())["domain"]
    assert written["patrol"]["map_file"] == "building.yaml"
    assert (tmp_path / "building.pgm").is_file()

    cfg, domain = bench.load_building(config)
    hallway = int(domain.grid.walkable.sum())
    assert hallway == union_cells(floor, cell)  # every corridor, room and door, one piece
    assert domain.mdp.num_states == 4 * hallway
    if cell == 1.0:
        assert domain.mdp.num_states == 1328
    assert domain.mdp.feature_names == ("moved_forward", "turned", "in_zone:east_wing")
    assert domain.mdp.nnz > 10 * domain.mdp.num_states


@pytest.mark.parametrize("cell", [1.0, 0.5])
def test_hiding_spot_and_goal_resolve_where_the_plan_puts_them(tmp_path, cell):
    config = bench.make_building(tmp_path, 36, 20, cell=cell, resolution=0.25)
    floor = bench.floor_plan(36, 20)
    _, domain = bench.load_building(config)
    grid = domain.grid
    assert inside(floor.hiding_spot, cell_box(domain, grid.hide))
    assert inside(floor.goal, cell_box(domain, grid.goal))
    assert grid.walkable[grid.goal] and not grid.walkable[grid.hide]
    r, c = grid.hide
    assert grid.walkable[r - 1, c]  # the niche opens north onto the middle corridor
    x0, y0, x1, y1 = floor.east_wing
    assert x0 <= floor.goal[0] <= x1 and y0 <= floor.goal[1] <= y1
    assert domain.geometry.in_view.any()  # the range finder sees part of the corridor


def test_the_default_floor_is_building_sized(tmp_path):
    config = bench.make_building(tmp_path, cell=0.5, resolution=0.1)
    _, domain = bench.load_building(config)
    assert 8_000 <= domain.mdp.num_states <= 15_000
    assert 100_000 <= domain.mdp.nnz <= 300_000


def test_too_small_a_floor_is_refused():
    with pytest.raises(ValueError):
        bench.floor_plan(12, 8)


def test_quick_defaults_and_a_stage_measurement(tmp_path):
    args = bench.parse_args(["--quick"])
    assert (args.width, args.height, args.cell, args.minutes) == (36, 20, 1.0, [10.0])
    assert bench.parse_args([]).minutes == [30.0, 120.0]
    stage = bench.run_stage("echo", [sys.executable, "-c", "print('hi')"], tmp_path)
    assert stage.stdout.strip() == "hi"
    assert stage.seconds > 0 and stage.peak_mib > 1
