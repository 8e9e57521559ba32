"""Benchmark: the whole pipeline (simulate, ingest, learn, attack) on a building-sized floor.

The script draws its own floor: a map_server map (YAML + 8-bit PGM, as ``map_saver_cli``
writes them: free 254, occupied 0, unknown 205) of a ``--width`` x ``--height`` metre
office floor (default 60 m x 30 m, 0.05 m pixels) with three east-west corridors, four
north-south ones (all 2 m wide), and one room per block off the middle corridor through a
2 m door. Unmapped office space inside the blocks is unknown (so wall). The learner hides
in a niche of the middle corridor's south wall in the east wing; the goal is the middle of
the east wing's northern room. The config (``building-patrol.yaml``, beside the map) names
the map (``domain.patrol.map_file``, hiding spot and goal in metres) and a true reward that
prefers the east wing (``in_zone:east_wing``), with 2 s epochs and a soft patroller.

Then, each stage in a fresh process of the project's CLI (``python -m robust_irl_cli``),
timed (wall clock) and its peak RSS measured (``/usr/bin/time``'s maximum resident set
size, else the child's ``wait4`` rusage, which also counts the benchmark's own pages at the
fork):

* ``simulate`` a patrol of each ``--minutes`` (epochs = minutes * 60 / epoch length);
* ``ingest`` it (a cache of its own under the output directory, ``--force``);
* ``learn`` from the ingest entry with ``-m robust -m mlt --set learn.bootstrap=0 --set
  learn.restarts=0`` (the bootstrap's refits would multiply the fit's cost by
  ``learn.bootstrap``, 100 by default, and the default four restarts by 5);
  the fits' seconds, E-steps and phases are read from each method's ``result.json``;
* ``attack`` (``--runs``, robust and mlt, once per cell size: it simulates its own
  patrols of ``attack.budget_seconds`` and learns from ``attack.observe_seconds``).

``--profile`` reruns the slowest stage of the shortest log under cProfile and prints the
functions that dominate it. ``--attack-scaling`` times one attack run on two smaller floors
to show how its cost grows with the number of states.

    python benchmarks/bench_building.py [--minutes 30 120] [--cell 0.5] [--out DIR]
        [--runs 4] [--profile] [--attack-scaling] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CONFIG_NAME = "building-patrol.yaml"
MAP_NAME = "building"
CORRIDOR = 2  # metres, every corridor's width
DOOR = 2  # metres, every room's door
FREE, OCCUPIED, UNKNOWN = 254, 0, 205  # map_saver_cli's shades
EPOCH_SECONDS = 2.0
# the learn stage's peak RSS over its per-epoch array, the per-motion log-emissions W L M
# float64 (the baseline keeps only each epoch's best pair since 8193773): 3.01 measured at 30
# min and 2.13 at 120 min on the 60 m x 30 m floor, with margin
LEARN_PEAK_FACTOR = 3.5
# no bootstrap, and one start: four restarts (the default) make the fit 5x (bench_restarts.py)
ONE_START = ("--set", "learn.bootstrap=0", "--set", "learn.restarts=0")
REWARD = {"moved_forward": 0.2, "turned": -0.1, "in_zone:east_wing": 1.0}


# ----------------------------------------------------------------------------- the floor plan

class Floor(NamedTuple):
    """A floor plan in metres (map frame, origin at the image's lower-left corner).

    Attributes:
        width, height: the floor's size.
        free: ``[(x0, y0, x1, y1)]`` rectangles of free space (corridors, rooms, doors).
        rooms: the rooms' rectangles (their inside), in block order.
        hiding_spot, goal: ``(x, y)`` points (the hiding spot inside a wall cell beside the
            middle corridor, the goal at the centre of the east wing's northern room).
        east_wing: the zone ``[x0, y0, x1, y1]`` east of the last interior corridor.
    """

    width: int
    height: int
    free: list[tuple[float, float, float, float]]
    rooms: list[tuple[float, float, float, float]]
    hiding_spot: tuple[float, float]
    goal: tuple[float, float]
    east_wing: tuple[float, float, float, float]


def corridor_lines(width: int, height: int) -> tuple[list[int], list[int]]:
    """The west (x) edges of the north-south corridors and the south (y) edges of the
    east-west ones, in whole metres: a 1 m outer wall, three east-west corridors (south,
    middle, north) and a north-south one every ~20 m (at least the two ends)."""
    if width < 16 or height < 12:
        raise ValueError(f"a floor needs at least 16 m x 12 m, not {width} x {height}")
    n_cols = max(1, round(width / 20))  # blocks per row
    xs = [1] + [round(k * width / n_cols) - 1 for k in range(1, n_cols)] + [width - 1 - CORRIDOR]
    ys = [1, height // 2 - 1, height - 1 - CORRIDOR]
    return xs, ys


def floor_plan(width: int = 60, height: int = 30) -> Floor:
    """The benchmark's office floor of ``width`` x ``height`` metres (whole metres)."""
    xs, ys = corridor_lines(width, height)
    free = [(1, y, width - 1, y + CORRIDOR) for y in ys]
    free += [(x, 1, x + CORRIDOR, height - 1) for x in xs]
    rooms = []
    mid = ys[1]
    for xa, xb in zip(xs[:-1], xs[1:]):
        x0 = xa + CORRIDOR + 1  # the room's west wall is 1 m thick
        room_w = (xb - xa - CORRIDOR - 2) // 2
        for south in (True, False):
            ya, yb = (ys[0] + CORRIDOR, mid) if south else (mid + CORRIDOR, ys[2])
            depth = (yb - ya - 2) // 2
            if room_w < DOOR or depth < 2:
                continue
            y0 = yb - 1 - depth if south else ya + 1
            rooms.append((x0, y0, x0 + room_w, y0 + depth))
            door_y = (y0 + depth, mid) if south else (mid + CORRIDOR, y0)
            free.append((x0, door_y[0], x0 + DOOR, door_y[1]))
    free += rooms
    if len(rooms) < 2:
        raise ValueError(f"a floor of {width} x {height} m has no room for the goal")
    east = xs[-2] + CORRIDOR + 1  # the east block's west edge + its wall
    goal_room = rooms[-1]  # the east block's northern room
    hide_x = goal_room[2] + 1.25  # beyond the room's east wall, in the unmapped block
    return Floor(width, height, free, rooms, (hide_x, mid - 0.25),
                 ((goal_room[0] + goal_room[2]) / 2 + 0.25, (goal_room[1] + goal_room[3]) / 2),
                 (east - 1.0, 0.0, float(width), float(height)))


def floor_pixels(floor: Floor, resolution: float) -> np.ndarray:
    """``(rows, cols)`` uint8 grey image of ``floor``, its first row the top (highest y):
    unknown everywhere, walls 1 m thick around the corridors and rooms, free inside."""
    rows, cols = round(floor.height / resolution), round(floor.width / resolution)
    img = np.full((rows, cols), UNKNOWN, dtype=np.uint8)

    def paint(rect, shade, grow=0.0):
        x0, y0, x1, y1 = (round((v + d) / resolution) for v, d in
                          zip(rect, (-grow, -grow, grow, grow)))
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cols), min(y1, rows)
        img[rows - y1:rows - y0, x0:x1] = shade  # image rows count from the top

    for rect in floor.free:
        paint(rect, OCCUPIED, grow=1.0)
    for rect in floor.free:
        paint(rect, FREE)
    return img


def write_map(out: Path, floor: Floor, resolution: float = 0.05) -> Path:
    """``out/building.pgm`` and ``out/building.yaml`` (map_server's format); the YAML's path."""
    out.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    Image.fromarray(floor_pixels(floor, resolution), mode="L").save(out / f"{MAP_NAME}.pgm")
    (out / f"{MAP_NAME}.yaml").write_text(
        f"image: {MAP_NAME}.pgm\nmode: trinary\nresolution: {resolution}\n"
        "origin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return out / f"{MAP_NAME}.yaml"


def write_config(out: Path, floor: Floor, cell: float) -> Path:
    """``out/building-patrol.yaml``: the patrol on ``out/building.yaml`` at ``cell`` metres."""
    import yaml

    config = {
        "domain": {
            "kind": "patrol", "name": "building-patrol", "cell_size": cell, "slip": 0.1,
            "discount": 0.95, "reward": dict(REWARD),
            "patrol": {"map_file": f"{MAP_NAME}.yaml", "hiding_spot": list(floor.hiding_spot),
                       "goal": list(floor.goal), "view_range": 5.0,
                       "zones": {"east_wing": list(floor.east_wing)}},
        },
        "simulate": {"epoch_seconds": EPOCH_SECONDS, "policy": "soft", "temperature": 0.5},
        "learn": {"methods": ["robust", "mlt"], "observation": "fused"},
    }
    path = out / CONFIG_NAME
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def make_building(out: Path, width: int = 60, height: int = 30, cell: float = 0.5,
                  resolution: float = 0.05) -> Path:
    """Draw the floor's map and write its config into ``out``; the config's path."""
    floor = floor_plan(width, height)
    write_map(out, floor, resolution)
    return write_config(out, floor, cell)


def load_building(config: Path, overrides=()):
    """``(config, domain)`` of a benchmark config, its map file read as the CLI reads it."""
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.logs.mapfile import resolve_map_file
    from robust_irl_cli.settings import load_config

    cfg = resolve_map_file(load_config(config, list(overrides)), config.parent)
    return cfg, build_domain(cfg.domain)


# ------------------------------------------------------------------------ running the stages

class Stage(NamedTuple):
    """One stage's measurement: wall seconds, the child's peak RSS (MiB), its stdout."""

    name: str
    seconds: float
    peak_mib: float
    stdout: str


def cli(*args: str) -> list[str]:
    """The project's CLI in a fresh interpreter."""
    return [sys.executable, "-m", "robust_irl_cli", *args]


def run_stage(name: str, argv: list[str], cwd: Path) -> Stage:
    """Run ``argv`` in a fresh process; its wall time and peak RSS. Raises on failure."""
    gnu_time = shutil.which("time")  # GNU time: the child's own maximum resident set size
    with tempfile.TemporaryDirectory() as tmp:
        out_f, err_f, rss_f = (Path(tmp) / n for n in ("out", "err", "rss"))
        cmd = [gnu_time, "-f", "%M", "-o", str(rss_f), *argv] if gnu_time else argv
        with out_f.open("w") as out, err_f.open("w") as err:
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, stdout=out, stderr=err, cwd=cwd)
            _, status, usage = os.wait4(proc.pid, 0)
            seconds = time.perf_counter() - t0
            proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            raise RuntimeError(f"{name} failed ({proc.returncode}): {' '.join(argv)}\n"
                               f"{err_f.read_text()[-3000:]}")
        kib = int(rss_f.read_text().split()[-1]) if gnu_time else usage.ru_maxrss
        return Stage(name, seconds, kib / 1024, out_f.read_text())


def learn_array_gib(epochs: int, sizes: dict) -> float:
    """GiB of the learn stage's array that grows with the log: the log-emissions per motion
    ``(W, L, M)``, float64."""
    return epochs * sizes["motions"] * 8 / 2**30


def pipeline(config: Path, minutes: float, work: Path, sizes: dict
             ) -> tuple[list[Stage], list[dict]]:
    """simulate, ingest and learn a patrol of ``minutes``, each stage printed as it ends; the
    stages and the learn results (none when the learn stage would not fit in memory)."""
    epochs = round(minutes * 60 / EPOCH_SECONDS)
    log, cache = work / f"patrol-{minutes:g}min.mcap", work / "cache"
    cwd = config.parent
    print(f"\n{minutes:g} min of patrol ({epochs} epochs)")
    print(f"  {'stage':<10}{'seconds':>10}{'peak RSS MiB':>14}")
    stages = [run_stage("simulate", cli("simulate", str(config), "--out", str(log),
                                        "--epochs", str(epochs), "--seed", "0", "-q"), cwd)]
    print_stage(stages[-1])
    stages.append(run_stage("ingest", cli("ingest", str(log), "-c", str(config), "--cache-dir",
                                          str(cache), "--force", "-q"), cwd))
    print_stage(stages[-1])
    need = LEARN_PEAK_FACTOR * learn_array_gib((epochs // 40) * 40, sizes)
    if need > available_gib():
        print(f"  learn      skipped: its peak would be about {need:.1f} GiB "
              f"({LEARN_PEAK_FACTOR:g}x its per-epoch array, W L M float64), "
              f"more than the {available_gib():.1f} GiB available")
        return stages, []
    stages.append(run_stage("learn", learn_argv(config, log_entry(stages[-1]), cache), cwd))
    print_stage(stages[-1])
    return stages, json.loads(stages[-1].stdout)


def log_entry(ingest: Stage) -> str:
    return ingest.stdout.strip().splitlines()[-1]


def available_gib() -> float:
    """MemAvailable (Linux), else the physical RAM."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30


def learn_argv(config: Path, entry: str, cache: Path) -> list[str]:
    return cli("learn", entry, "-c", str(config), "-m", "robust", "-m", "mlt", *ONE_START,
               "--cache-dir", str(cache), "--force", "--json")


def attack_argv(config: Path, runs: int, cache: Path) -> list[str]:
    return cli("attack", str(config), "--runs", str(runs), "-m", "robust", "-m", "mlt",
               *ONE_START, "--cache-dir", str(cache), "--force", "--json")


def run_attack(config: Path, runs: int, work: Path) -> tuple[Stage, dict]:
    stage = run_stage("attack", attack_argv(config, runs, work / "cache"), config.parent)
    return stage, json.loads(stage.stdout)


# ----------------------------------------------------------------------------------- printing

def machine() -> str:
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem = math.nan
    return (f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} CPUs, {mem:.1f} GiB RAM, python {platform.python_version()}, "
            f"numpy {np.__version__}, "
            f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


def describe_domain(config: Path) -> dict:
    """Sizes of the benchmark's domain, printed and returned."""
    from robust_irl_cli.sensors.observation import support_motions

    cfg, domain = load_building(config)
    grid = domain.grid
    sizes = {"states": domain.mdp.num_states, "nnz": domain.mdp.nnz,
             "actions": domain.mdp.num_actions, "motions": len(support_motions(domain).kind),
             "hallway": int(grid.walkable.sum()), "shape": grid.shape,
             "cell": cfg.domain.cell_size, "features": domain.mdp.feature_names}
    print(f"domain: {sizes['shape'][1]} x {sizes['shape'][0]} cells of {sizes['cell']:g} m, "
          f"{sizes['hallway']} hallway cells, {sizes['states']} states, "
          f"nnz(T) = {sizes['nnz']}, {sizes['motions']} distinct motions, "
          f"features {', '.join(sizes['features'])}")
    return sizes


def print_stage(s: Stage) -> None:
    print(f"  {s.name:<10}{s.seconds:>10.1f}{s.peak_mib:>14.0f}", flush=True)


def print_fits(results: list[dict], sizes: dict, learn: Stage) -> float:
    """Each method's fit: seconds, E-steps, phases; returns the fits' total seconds."""
    total = 0.0
    for r in results:
        d = r.get("details", {})
        total += r["seconds"]
        line = (f"  fit {r['method']:<7}{r['seconds']:>8.1f} s, {r['iterations']} iterations, "
                f"converged {r['converged']}")
        if "estep_evaluations" in d:
            ev = d["estep_evaluations"]
            phases = ", ".join(f"{k} {v:.1f} s" for k, v in d.get("phase_seconds", {}).items())
            per = d.get("phase_seconds", {}).get("evaluation", math.nan) / max(ev, 1)
            line += f"; {ev} E-steps ({per:.2f} s each); phases: {phases}"
        print(line + f"; normalised ILE {r.get('normalized_ile')}")
    r = results[0]
    epochs = r["windows"] * r["window_length"]
    motion_gib, support_gib = (epochs * sizes[k] * 8 / 2**30 for k in ("motions", "nnz"))
    arrays = learn_array_gib(epochs, sizes)
    print(f"  learn data: {r['windows']} windows of {r['window_length']} epochs "
          f"({r['epochs_skipped']} skipped); log-emissions per motion (W, L, M) float64 "
          f"{motion_gib:.2f} GiB (the support form's (W, L, nnz) would be {support_gib:.2f}); "
          f"peak RSS {learn.peak_mib / 1024:.2f} GiB = {learn.peak_mib / 1024 / arrays:.2f}x "
          f"W L M float64; learn stage {learn.seconds:.1f} s, of which fits "
          f"{total:.1f} s, the rest (emissions, planning, scores, files) "
          f"{learn.seconds - total:.1f} s")
    return total


def print_attack(stage: Stage, doc: dict, runs: int) -> None:
    print(f"\nattack: {runs} runs x (robust, mlt): {stage.seconds:.1f} s "
          f"({stage.seconds / runs:.1f} s per run), peak RSS {stage.peak_mib:.0f} MiB")
    for row in doc.get("summary", []):
        print(f"  {row['method']:<7} success {row['success']}/{row['runs']}, seen {row['seen']}, "
              f"out of time {row['out_of_time']}")
    learn_s = [r["learn_seconds"] for r in doc.get("runs", []) if r.get("learn_seconds")]
    if learn_s:
        print(f"  learning inside the attack: {sum(learn_s):.1f} s in all "
              f"({stage.seconds - sum(learn_s):.1f} s for simulate, ingest, emissions, "
              "filtering and P(unseen))")


# ---------------------------------------------------------------------- what limits the size

def profile_stage(stage: str, argv: list[str], cwd: Path, out: Path, top: int = 12) -> None:
    """Rerun one stage under cProfile; print the functions with the most own time."""
    import pstats

    prof = out / f"{stage}.prof"
    cmd = [argv[0], "-m", "cProfile", "-o", str(prof), *argv[1:]]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    print(f"\nprofile of {stage} ({time.perf_counter() - t0:.1f} s under cProfile, {prof}): "
          f"the {top} functions with the most own time")
    stats = pstats.Stats(str(prof))
    total = stats.total_tt
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    print(f"  {'own s':>8}{'share':>7}{'cum s':>9}{'calls':>10}  function")
    for (file, line, fn), (_, calls, own, cum, _) in rows:
        where = f"{Path(file).name}:{line}" if line else file
        print(f"  {own:>8.2f}{own / total:>7.0%}{cum:>9.2f}{calls:>10}  {fn} ({where})")
    ours = [(k, v) for k, v in stats.stats.items() if "robust_irl_cli" in k[0]]
    print(f"  the package's {top} functions with the most cumulative time:")
    for (file, line, fn), (_, calls, own, cum, _) in sorted(ours, key=lambda kv: kv[1][3],
                                                             reverse=True)[:top]:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line}"
        print(f"  {own:>8.2f}{cum / total:>7.0%}{cum:>9.2f}{calls:>10}  {fn} ({where})")


def print_memory_outlook(rows: list[tuple[float, list[Stage]]]) -> None:
    """Per stage, the peak RSS's growth per minute of log and the longest log the machine's
    RAM would hold at that rate (a straight line through the measured lengths)."""
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError):
        return
    print(f"\nmemory outlook ({ram / 1024:.1f} GiB RAM):")
    for k, name in enumerate(s.name for s in min((r[1] for r in rows), key=len)):
        (m0, s0), (m1, s1) = rows[0], rows[-1]
        p0, p1 = s0[k].peak_mib, s1[k].peak_mib
        slope = (p1 - p0) / (m1 - m0) if m1 > m0 else p0 / m0
        base = p0 - slope * m0
        fits = (ram - base) / slope / 60 if slope > 0 else math.inf
        bound = " (one length: an upper bound)" if m1 <= m0 else ""
        print(f"  {name:<10}{slope:>8.1f} MiB per minute of log{bound}; RAM full at about "
              f"{fits:.1f} hours of log")


def attack_scaling(out: Path, runs: int) -> None:
    """One attack of ``runs`` runs on two smaller floors: how its cost grows with S."""
    print("\nattack cost against the number of states (smaller floors, 1 m cells):")
    for width, height in ((36, 20), (60, 30)):
        work = out / f"attack-{width}x{height}"
        config = make_building(work, width, height, cell=1.0)
        sizes = describe_domain(config)
        stage, _ = run_attack(config, runs, work)
        print(f"  -> {sizes['states']} states: {stage.seconds / runs:.1f} s per run, "
              f"peak RSS {stage.peak_mib:.0f} MiB")


# --------------------------------------------------------------------------------------- main

def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=None,
                    help="log lengths to simulate (default 30 120; --quick: 10)")
    ap.add_argument("--cell", type=float, default=None, help="cell size, m (default 0.5)")
    ap.add_argument("--width", type=int, default=None, help="floor width, m (default 60)")
    ap.add_argument("--height", type=int, default=None, help="floor height, m (default 30)")
    ap.add_argument("--resolution", type=float, default=0.05, help="map pixel size, m")
    ap.add_argument("--runs", type=int, default=None, help="attack runs (default 4; 0: none)")
    ap.add_argument("--out", type=Path, default=None, help="keep the map, logs and cache here")
    ap.add_argument("--profile", action="store_true",
                    help="rerun the slowest stage of the shortest log under cProfile")
    ap.add_argument("--attack-scaling", action="store_true",
                    help="time one attack run on two smaller floors")
    ap.add_argument("--quick", action="store_true", help="a small floor, for a smoke run")
    args = ap.parse_args(argv)
    small = args.quick
    defaults = {"minutes": [10.0] if small else [30.0, 120.0], "cell": 1.0 if small else 0.5,
                "width": 36 if small else 60, "height": 20 if small else 30,
                "runs": 2 if small else 4}
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="rirl-bench-building-")
        args.out = Path(tmp.name)
    out = args.out.resolve()
    try:
        run_benchmark(args, out)
    finally:
        if tmp is not None:
            tmp.cleanup()


def run_benchmark(args: argparse.Namespace, out: Path) -> None:
    print(machine(), flush=True)
    config = make_building(out, args.width, args.height, args.cell, args.resolution)
    print(f"floor: {args.width} m x {args.height} m, map {out / (MAP_NAME + '.yaml')} "
          f"({args.resolution:g} m pixels); config {config}; epochs of {EPOCH_SECONDS:g} s; "
          f"true reward {REWARD}; learn -m robust -m mlt {' '.join(ONE_START)}")
    sizes = describe_domain(config)
    rows = []
    for minutes in sorted(args.minutes):
        stages, results = pipeline(config, minutes, out / f"{minutes:g}min", sizes)
        if results:
            print_fits(results, sizes, stages[-1])
        rows.append((minutes, stages))
        sys.stdout.flush()
    print_memory_outlook(rows)
    if args.runs > 0:
        print_attack(*run_attack(config, args.runs, out / "attack"), args.runs)
    if args.attack_scaling:
        attack_scaling(out, 1)
    if args.profile:
        profile_slowest(config, rows[0], out)


def profile_slowest(config: Path, row: tuple[float, list[Stage]], out: Path) -> None:
    """cProfile the slowest stage of the shortest log (its inputs are still in ``out``)."""
    minutes, stages = row
    slowest = max(stages, key=lambda s: s.seconds)
    work = out / f"{minutes:g}min"
    if slowest.name == "learn":
        entry = next(r["input"] for r in json.loads(slowest.stdout))
        argv = learn_argv(config, entry, work / "cache")
    elif slowest.name == "ingest":
        argv = cli("ingest", str(work / f"patrol-{minutes:g}min.mcap"), "-c", str(config),
                   "--cache-dir", str(work / "cache"), "--force", "-q")
    else:
        argv = cli("simulate", str(config), "--out", str(work / "profiled.mcap"), "--epochs",
                   str(round(minutes * 60 / EPOCH_SECONDS)), "-q")
    profile_stage(slowest.name, argv, config.parent, out)


if __name__ == "__main__":
    main()
