"""A fuzzer for the input surfaces beside the logs (issue 25, item 8): grid files, map_server
maps (YAML and image), ``/map`` and ``/tf_static`` payloads and ``--set`` strings.

Thousands of seeded random inputs (fixed seeds: the same inputs every run) go through the
functions the CLI calls, in process; a sample goes through the CLI itself. Every input must
end in success or a ``UserError`` (the CLI: exit 0 or 2 with one line), never another
exception; each within :data:`PER_INPUT_S` (a SIGALRM turns a hang into a failure); the
resident memory of a whole phase within :data:`PHASE_BYTES` above where it started (Linux's
peak RSS, reset per phase); and nothing is written outside the folder the test gives. The
whole file runs in well under a minute."""

from __future__ import annotations

import contextlib
import math
import os
import random
import signal
import struct
import time
import zlib
from pathlib import Path

import damage
import numpy as np
import pytest
import yaml
from paths import CONFIGS
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.domains.occupancy import OccupancyGrid
from robust_irl_cli.errors import UserError
from robust_irl_cli.logs import ros2
from robust_irl_cli.logs.frames import SensorFrames, refusal, resolve
from robust_irl_cli.logs.mapfile import read_map_file, with_occupancy
from robust_irl_cli.logs.occupancy import DEFINITION, _MapReader, encode_occupancy_grid
from robust_irl_cli.logs.tf import encode_tf_message
from robust_irl_cli.sensors.frames import Rigid
from robust_irl_cli.settings import config_from_mapping, read_yaml
from robust_irl_cli.sweep.gridfile import read_grid

PER_INPUT_S = 5.0
PHASE_BYTES = 400 << 20
runner = CliRunner()
ENV = {"COLUMNS": "200", "TERM": "dumb"}
CORRIDOR = str(CONFIGS / "corridor.yaml")

WEIRD_NUMBERS = [0, -1, 1, 2 ** 31, 2 ** 63, 10 ** 12, 1e300, -1e300, math.nan, math.inf,
                 -math.inf, 0.5, 1e-300, True, None]
WEIRD_TEXT = ["", " ", "a" * 5000, "\n", "\x00", "../../etc", "{block}", "{seed}", "{x}",
              "é", "~", "null", "*a", "&a", "[", "]", ":", "- ", "25e-2", "0x10", "1_000"]
CONFIG_KEYS = ["sound.noise_std", "simulate.epochs", "learn.bootstrap", "learn.estep",
               "learn.observation", "range.noise_std", "ingest.window", "simulate.policy",
               "domain.kind", "domain.cell_size", "learn.methods", "simulate.seed", "nope.key",
               "sound", "domain.patrol.map", "ingest.sound_source", "frames.static.laser.x"]


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


@contextlib.contextmanager
def _bounded_phase(name: str):
    """Per phase: peak RSS reset, and the time of each input (see :func:`_one`)."""
    signal.signal(signal.SIGALRM, _alarm)
    base = damage._peak_reset()
    stats = {"n": 0, "ok": 0, "user": 0, "slowest": 0.0}
    try:
        yield stats
    finally:
        signal.alarm(0)
    peak = damage._status("VmHWM")
    if base and peak:
        assert peak - base < PHASE_BYTES, (name, (peak - base) >> 20, "MiB")
    assert stats["slowest"] < PER_INPUT_S, (name, stats)
    assert stats["n"] >= 100 and stats["user"], (name, stats)  # it exercised refusals


def _one(stats, label, fn, *args):
    """Run ``fn(*args)``: success or UserError, within PER_INPUT_S (else a failure naming
    ``label``, the input)."""
    stats["n"] += 1
    t = time.monotonic()
    signal.alarm(int(PER_INPUT_S * 2))
    try:
        fn(*args)
        stats["ok"] += 1
    except UserError as exc:
        stats["user"] += 1
        # one line, and no value expanded (an alias bomb printed): at most the input echoed
        assert "\n" not in str(exc), (label, str(exc)[:500])
        assert len(str(exc)) < 2 * len(str(label)) + 1500, (label, len(str(exc)))
    except Hang:
        pytest.fail(f"hang: {label!r}")
    except Exception as exc:  # noqa: BLE001 (the point: any other exception is a defect)
        pytest.fail(f"{type(exc).__name__}: {exc!s:.300} for input {label!r:.500}")
    finally:
        signal.alarm(0)
    stats["slowest"] = max(stats["slowest"], time.monotonic() - t)


def _value(rng: random.Random, depth: int = 0):
    r = rng.random()
    if r < 0.3:
        return rng.choice(WEIRD_NUMBERS)
    if r < 0.55:
        return rng.choice(WEIRD_TEXT)
    if r < 0.75 or depth > 2:
        return rng.choice([0.1, 1, 2, 3, "exact", "sound", "robust", "mlt", [1, 2]])
    if r < 0.88:
        return [_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {rng.choice(CONFIG_KEYS + WEIRD_TEXT[:6]): _value(rng, depth + 1)
            for _ in range(rng.randint(0, 3))}


def _mutate(text: str, rng: random.Random) -> str:
    """Small textual damage: a YAML token inserted, a span deleted or duplicated, or a
    billion-laughs tail."""
    for _ in range(rng.randint(0, 3)):
        k = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.4:
            text = text[:k] + rng.choice(["&a ", "*a", "[", "]", "{", ": ", "\n- ", "!!python/",
                                          "<<: *a\n", "'", '"', "\t", "%YAML 1.1\n"]) + text[k:]
        elif op < 0.7:
            text = text[:k] + text[k + rng.randint(1, 20):]
        else:
            text = text[:k] + text[k:k + 40] * rng.randint(2, 4) + text[k:]
    if rng.random() < 0.05:
        text += "\nbomb0: &b0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"bomb{i}: &b{i} [{', '.join([f'*b{i - 1}'] * 9)}]\n" for i in range(1, 9))
    return text


# ------------------------------------------------------------------------------------ grids

def _grid_data(rng: random.Random) -> dict:
    data = {"configs": rng.choice([[CORRIDOR], [CORRIDOR, {"config": CORRIDOR, "name": "b"}],
                                   _value(rng)]),
            "seeds": rng.choice([1, 3, 10 ** 9, [0, 1], [1, 1], -2, "x", 10 ** 5 + 1]),
            "methods": rng.choice([["mlt"], ["robust", "mlt"], "mlt", ["nope"], []])}
    if rng.random() < 0.7:
        data["axes"] = {rng.choice(CONFIG_KEYS + ["model", "bad name"]):
                        rng.choice([[0.1, 0.2], [_value(rng)], [{"sound.noise_std": 1}],
                                    list(range(rng.choice([2, 10, 400]))), _value(rng)])
                        for _ in range(rng.randint(1, 4))}
    for key in ("set", "fast", "point_name", "name", "description", "include", "junk"):
        if rng.random() < 0.2:
            data[key] = _value(rng)
    return data


def _grid_input(text: str, path: Path) -> None:
    """As ``rirl sweep`` reads a grid: the file, its includes, then both expansions."""
    path.write_text(text, encoding="utf-8")
    grid, _texts = read_grid(path)
    grid.points()
    if all(p.fast is not None for p in grid.parts):
        grid.points(fast=True)


def test_grid_files(tmp_path):
    rng = random.Random(25)
    with _bounded_phase("grids") as stats:
        for _ in range(1500):
            text = yaml.safe_dump(_grid_data(rng), allow_unicode=True)
            text = _mutate(text, rng) if rng.random() < 0.5 else text
            _one(stats, text, _grid_input, text, tmp_path / "g.yaml")
    assert stats["ok"] >= 5, stats
    assert sorted(os.listdir(tmp_path)) == ["g.yaml"]


# ------------------------------------------------------------------------------ --set strings

def test_set_strings(tmp_path):
    rng = random.Random(26)
    base = read_yaml(CORRIDOR)
    with _bounded_phase("--set") as stats:
        for _ in range(2000):
            key = rng.choice(CONFIG_KEYS + ["", ".", "a..b", "x" * 300])
            raw = rng.choice([yaml.safe_dump(_value(rng)).strip(), str(_value(rng))])
            item = _mutate(f"{key}={raw}" if rng.random() < 0.95 else raw, rng)
            _one(stats, item, config_from_mapping, base, [item])
    assert stats["ok"] > 50, stats


# ------------------------------------------------------------------------------ map files

def _png_header(w: int, h: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 32)) + chunk(b"IEND", b""))


def _image(path: Path, rng: random.Random) -> None:
    from PIL import Image

    if rng.random() < 0.15:
        path.write_bytes(_png_header(rng.choice([1, 9000, 20000, 2 ** 20]),
                                     rng.choice([1, 9000, 20000, 2 ** 20])))
        return
    h, w = rng.randint(1, 40), rng.randint(1, 40)
    mode = rng.choice(["L", "LA", "RGB", "RGBA", "P", "1", "I;16", "I", "F", "CMYK"])
    arr = np.random.default_rng(rng.randrange(2 ** 32)).integers(0, 256, (h, w), dtype=np.uint8)
    im = Image.fromarray(arr, "L").convert(mode) if mode != "I;16" else Image.fromarray(
        arr.astype(np.uint16) * 257)
    fmt = "PNG" if mode in ("L", "LA", "RGB", "RGBA", "P", "1", "I;16") else "TIFF"
    im.save(path, format=fmt)
    if rng.random() < 0.2:  # truncated or damaged
        data = bytearray(path.read_bytes())
        data = data[:rng.randrange(len(data))] if rng.random() < 0.5 else data
        if data:
            data[rng.randrange(len(data))] ^= 0xFF
        path.write_bytes(bytes(data))


def _map_input(path: Path, spots) -> None:
    occ = read_map_file(path)
    cfg = config_from_mapping({"domain": {"kind": "patrol", "cell_size": 0.5, "patrol": {
        "hiding_spot": list(spots[0]), "goal": list(spots[1])}}})
    with_occupancy(cfg, occ)


def test_map_files(tmp_path):
    rng = random.Random(27)
    with _bounded_phase("map files") as stats:
        for i in range(300):
            _image(tmp_path / "m.img", rng)
            params = {"image": rng.choice(["m.img", "m.img", "none.png", "", 3, "."]),
                      "resolution": rng.choice([0.05, 0.25, "25e-2", 0, -1, math.nan, "x"]),
                      "origin": rng.choice([[0, 0, 0], [1.0, -2.0, 0.3], [math.nan, 0, 0],
                                            [0, 0], "0 0 0", [math.inf, 0, 0]]),
                      "negate": rng.choice([0, 1, True, 2, 0.5]),
                      "occupied_thresh": rng.choice([0.65, 0.1, 2]),
                      "free_thresh": rng.choice([0.196, 0.9, -1]),
                      "mode": rng.choice(["trinary", "scale", "raw", "nope"])}
            for key in list(params):
                if rng.random() < 0.05:
                    del params[key]
            text = _mutate(yaml.safe_dump(params), rng) if rng.random() < 0.3 else \
                yaml.safe_dump(params)
            (tmp_path / "m.yaml").write_text(text)
            spots = [(rng.uniform(-1, 12), rng.uniform(-1, 12)) for _ in range(2)]
            _one(stats, (i, text), _map_input, tmp_path / "m.yaml", spots)
    assert sorted(os.listdir(tmp_path)) == ["m.img", "m.yaml"]


# ---------------------------------------------------------------------- /map and /tf_static

def _flip(payload: bytes, rng: random.Random) -> bytes:
    data = bytearray(payload)
    for _ in range(rng.choice([0, 0, 1, 3])):
        if data:
            data[rng.randrange(len(data))] = rng.randrange(256)
    if rng.random() < 0.1:
        data = data[:rng.randrange(len(data) + 1)]
    return bytes(data)


def _map_payload_input(mt, payload: bytes, cfg) -> None:
    reader = _MapReader("/map")
    reader._message(mt, 1, payload)
    if reader.problem:
        raise UserError(reader.problem)
    if reader.first is not None:
        if not reader.first.data.size:
            raise UserError("empty")
        with_occupancy(cfg, reader.first)


def test_map_payloads():
    rng = random.Random(28)
    mt = ros2.MessageType.from_definition("nav_msgs/msg/OccupancyGrid", DEFINITION)
    cfg = config_from_mapping({"domain": {"kind": "patrol", "cell_size": 1.0, "patrol": {
        "hiding_spot": [1.5, 0.5], "goal": [1.5, 1.5]}}})
    with _bounded_phase("/map") as stats:
        for _ in range(1500):
            h, w = rng.choice([0, 1, 4, 12, 50]), rng.choice([0, 1, 4, 12, 50])
            data = np.random.default_rng(rng.randrange(2 ** 32)).choice(
                np.array([-1, 0, 0, 0, 100], np.int8), size=(h, w))
            origin = (*(rng.choice([0.0, 0.0, -3.0, 1e9, math.nan, math.inf]) for _ in "xy"),
                      rng.choice([0.0, 0.3, -3.0]))  # a NaN yaw comes from the byte flips
            res = rng.choice([1.0, 0.5, 0.05, 1e-30, 1e30, math.nan, -1.0])
            payload = encode_occupancy_grid(OccupancyGrid(data, res, origin), 10 ** 18)
            _one(stats, payload[:200], _map_payload_input, mt, _flip(payload, rng), cfg)


def _tf_input(handler, sf, cfg, payload: bytes) -> None:
    handler(1, 1, payload)
    placement, root = resolve("laser", sf.static, cfg)
    if placement is None:
        raise refusal("log.mcap", cfg, "range", "laser", root, sf.static, sf.non_finite)


def test_tf_static_payloads(tmp_path):
    rng = random.Random(29)
    cfg = config_from_mapping(read_yaml(CORRIDOR), ["topics.tf="])
    mt = ros2.MessageType.from_definition(ros2.TF_MESSAGE, ros2.DEFINITIONS[ros2.TF_MESSAGE])
    weird = [0.0, 1.0, -2.5, 1e300, math.nan, math.inf, -math.inf, 1e-300]
    with _bounded_phase("/tf_static") as stats:
        for _ in range(1500):
            sf = SensorFrames(cfg)
            handler = sf.tf_static_handler(mt, lambda: None)
            records = []
            for _k in range(rng.randint(0, 4)):
                parent, child = rng.choice([("map", "laser"), ("map", "base"), ("base", "laser"),
                                            ("laser", "laser"), ("laser", "map")])
                rigid = Rigid(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))
                records.append((rng.randrange(2 ** 31) * 10 ** 9, parent, child, rigid))
            payload = bytearray(encode_tf_message(records))
            for _k in range(rng.randint(0, 3)):  # doubles of the transforms made weird
                if len(payload) >= 8:
                    at = rng.randrange(0, len(payload) - 7)
                    payload[at:at + 8] = struct.pack("<d", rng.choice(weird))
            _one(stats, bytes(payload[:200]), _tf_input, handler, sf, cfg,
                 _flip(bytes(payload), rng))


# --------------------------------------------------------------------------------- the CLI

def _one_line(res, label) -> None:
    assert res.exit_code in (0, 2), (label, res.exit_code, res.output[-1500:])
    assert "Traceback" not in res.output, label
    if res.exit_code == 2:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("rirl: error: "), (label, res.stderr)


def test_a_sample_through_the_cli(tmp_path, monkeypatch):
    """Bad grids through ``rirl sweep`` (only those the in-process check refuses: a good one
    would start a sweep), map files and --set strings through ``rirl domain``; the working
    directory stays empty."""
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    rng = random.Random(30)
    grids = 0
    while grids < 8:
        text = _mutate(yaml.safe_dump(_grid_data(rng)), rng)
        try:
            _grid_input(text, tmp_path / "g.yaml")
            continue
        except UserError:
            pass
        res = runner.invoke(app, ["sweep", str(tmp_path / "g.yaml"), "--out",
                                  str(tmp_path / "o"), "-q"], env=ENV)
        _one_line(res, text)
        assert res.exit_code == 2 and not (tmp_path / "o").exists(), text
        grids += 1
    for i in range(6):
        _image(tmp_path / "m.img", rng)
        (tmp_path / "m.yaml").write_text(yaml.safe_dump({
            "image": "m.img", "resolution": rng.choice([0.5, "25e-2", math.nan]),
            "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65,
            "free_thresh": 0.196}))
        (tmp_path / "c.yaml").write_text(yaml.safe_dump({"domain": {
            "kind": "patrol", "cell_size": 0.5, "patrol": {
                "map_file": "m.yaml", "hiding_spot": [0.25, 0.25], "goal": [1.25, 1.25]}}}))
        _one_line(runner.invoke(app, ["domain", str(tmp_path / "c.yaml")], env=ENV), i)
    for _ in range(6):
        item = _mutate(f"{rng.choice(CONFIG_KEYS)}={rng.choice(WEIRD_TEXT)}", rng)
        _one_line(runner.invoke(app, ["domain", CORRIDOR, "--set", item], env=ENV), item)
    assert os.listdir(work) == []
