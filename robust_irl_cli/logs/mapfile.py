"""Reading a ROS map_server map (a YAML file beside a PGM or PNG image) into an
``OccupancyGrid``, and resolving a config's ``domain.patrol.map_file`` into the ASCII map it
stands for.

The YAML is map_server's: ``image`` (relative to the YAML file's folder), ``resolution``
(metres per pixel), ``origin`` ``[x, y, yaw]`` (the pose of the image's lower-left corner in
the map frame, yaw in radians), ``negate`` (0 / 1 or a boolean), ``occupied_thresh``,
``free_thresh`` and the optional ``mode`` (``trinary``, the default, ``scale`` or ``raw``);
other keys are ignored, as map_server does. The image is read with Pillow: 8- or 16-bit
PGM, PNG (grey, grey + alpha, RGB, RGBA, palette), or anything else Pillow reads as those.
Pixels become occupancy values exactly as nav2_map_server's ``map_io.cpp`` makes them
(``domains.occupancy.occupancy_from_image``). Numbers are read as map_server's YAML 1.2
parser reads them: ``25e-2`` is 0.25 (YAML 1.1, PyYAML's, would make it a string).

Bounded work: an image may have at most :data:`MAX_MAP_PIXELS` pixels, checked from its
header before it is decoded (a 168 KB PNG can stand for 400 million); within the budget it
is decoded once by Pillow (1 byte a pixel for grey, 2 for 16-bit, 4 for colour) and
converted strip by strip into the int8 occupancy (1 byte a pixel), never as float copies
of the whole image. The YAML is read by ``settings.safe_yaml`` (aliases bounded).

:func:`resolve_map_file` replaces ``map_file``, ``hiding_spot`` and ``goal`` by the
resampled grid as an ASCII ``map`` and its ``map_origin``: everything downstream (cache keys,
the simulated log's attached config, the ingest's record of its domain) then sees the map's
contents, not a path, so editing the image changes the keys. Every problem is one
``ConfigError`` line that names ``domain.patrol.map_file`` and the file.
"""

from __future__ import annotations

import dataclasses
import math
import re
import threading
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..domains.occupancy import MODES, OccupancyGrid, metric_grid, occupancy_from_image
from ..errors import ConfigError
from ..settings import Config
from ..settings.safe_yaml import load as load_yaml
from ..settings.safe_yaml import short

KEY = "domain.patrol.map_file"
REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
SIXTEEN_BIT = ("I;16", "I;16B", "I;16L", "I;16N", "I")
MAX_MAP_PIXELS = 64 * 1024 * 1024
"""The most pixels (width x height) a map image may have: 64 Mpx, a 400 m square building at
5 cm a pixel; decoded, at most 256 MiB (RGBA) plus the 64 MiB occupancy."""
STRIP_ROWS_PIXELS = 1 << 20  # pixels converted from Pillow's image at a time
_YAML12_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")


def read_map_yaml(path: str | Path) -> dict[str, Any]:
    """The map_server YAML's parameters, checked: ``image`` (a ``Path``, resolved against the
    YAML's folder), ``resolution``, ``origin`` (3 floats), ``negate`` (bool),
    ``occupied_thresh``, ``free_thresh`` and ``mode``."""
    import yaml

    path = Path(path)
    where = f"{KEY}: {path}"
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: map file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{where}: is a directory, not a map_server YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read it ({exc})") from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: not a map_server YAML file (expected a mapping of "
                          f"{', '.join(REQUIRED)})")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise ConfigError(f"{where}: missing key {missing[0]!r} (a map_server YAML needs "
                          f"{', '.join(REQUIRED)}; mode is optional)")
    return _checked_params(data, path, where)


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, str) and _YAML12_FLOAT.fullmatch(value.strip()):
        value = float(value)  # 25e-2: a number to YAML 1.2 (map_server's yaml-cpp)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a finite number, got {short(value)}")
    return float(value)


def _checked_params(data: dict, path: Path, where: str) -> dict[str, Any]:
    image = data["image"]
    if not isinstance(image, str) or not image.strip():
        raise ConfigError(f"{where}: image must name the map's image file, got {short(image)}")
    resolution = _number(data["resolution"], "resolution", where)
    if resolution <= 0:
        raise ConfigError(f"{where}: resolution must be > 0 metres per pixel, got {resolution:g}")
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ConfigError(f"{where}: origin must be [x, y, yaw], got {short(origin)}")
    origin = tuple(_number(v, "origin", where) for v in origin)
    occ_t = _number(data["occupied_thresh"], "occupied_thresh", where)
    free_t = _number(data["free_thresh"], "free_thresh", where)
    if not 0.0 <= free_t < occ_t <= 1.0:
        raise ConfigError(f"{where}: needs 0 <= free_thresh < occupied_thresh <= 1, got "
                          f"free_thresh {free_t:g}, occupied_thresh {occ_t:g}")
    negate = data["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise ConfigError(f"{where}: negate must be 0 or 1 (or a boolean), got {short(negate)}")
    mode = data.get("mode", "trinary")
    if mode not in MODES:
        raise ConfigError(f"{where}: mode must be one of {', '.join(MODES)}, got {short(mode)}")
    image_path = Path(image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    return {"image": image_path, "resolution": resolution, "origin": origin,
            "negate": bool(negate), "occupied_thresh": occ_t, "free_thresh": free_t,
            "mode": mode}


_PIL_LIMIT = threading.Lock()  # Pillow's own pixel limit is lifted while a header is read


def _open_image(path: Path):
    """``Image.open(path)`` (lazy: the header only) with Pillow's decompression-bomb check
    left to :func:`image_occupancy`'s own budget, which is lower and names the size."""
    from PIL import Image

    with _PIL_LIMIT:
        limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                return Image.open(path)
        finally:
            Image.MAX_IMAGE_PIXELS = limit


def image_occupancy(path: Path, where: str, params: dict[str, Any]) -> np.ndarray:
    """The occupancy ``(height, width)`` int8 (message order) of the image at ``path``, with
    ``params`` (``read_map_yaml``'s): its size checked against :data:`MAX_MAP_PIXELS` before
    it is decoded, then converted :data:`STRIP_ROWS_PIXELS` pixels at a time."""
    from PIL import Image, UnidentifiedImageError

    try:
        with _open_image(path) as im:
            w, h = im.size
            if w * h > MAX_MAP_PIXELS:
                raise ConfigError(f"{where}: image {path} is {w} x {h} pixels ({w * h}), more "
                                  f"than the {MAX_MAP_PIXELS} pixels a map may have "
                                  "(logs.mapfile.MAX_MAP_PIXELS): crop it or save it at a "
                                  "coarser resolution")
            if not w or not h:
                raise ConfigError(f"{where}: image {path} is empty")
            im.load()
            return _strips(im, where, params)
    except FileNotFoundError:
        raise ConfigError(f"{where}: image {path} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{where}: image {path} is a directory") from None
    except UnidentifiedImageError:
        raise ConfigError(f"{where}: image {path} is not an image Pillow can read") from None
    except Image.DecompressionBombError as exc:
        raise ConfigError(f"{where}: image {path} is too large to read safely ({exc})") from None
    except MemoryError:
        raise ConfigError(f"{where}: image {path} is too large to read in this machine's "
                          "memory") from None
    except (OSError, ValueError, SyntaxError) as exc:  # truncated or damaged images
        raise ConfigError(f"{where}: cannot read image {path} ({exc})") from None


def _strips(im, where: str, params: dict[str, Any]) -> np.ndarray:
    """``occupancy_from_image`` of a decoded Pillow image, a strip of rows at a time."""
    w, h = im.size
    out = np.empty((h, w), dtype=np.int8)
    step = max(1, STRIP_ROWS_PIXELS // w)
    for y0 in range(0, h, step):
        y1 = min(h, y0 + step)
        pixels, max_value = _pixels(im.crop((0, y0, w, y1)), where)
        out[h - y1:h - y0] = occupancy_from_image(
            pixels, max_value, mode=params["mode"], negate=params["negate"],
            free_thresh=params["free_thresh"], occupied_thresh=params["occupied_thresh"])
    return out


def _pixels(im, where: str) -> tuple[np.ndarray, float]:
    mode = im.mode
    if mode in SIXTEEN_BIT:
        a = np.asarray(im)
        if a.dtype != np.uint16 and a.size and (a.min() < 0 or a.max() > 65535):
            raise ConfigError(f"{where}: image values beyond 16 bits ({mode})")
        return a, 65535.0
    if mode == "1":
        im = im.convert("L")
    elif mode == "P":
        im = im.convert("RGBA" if "transparency" in im.info else "RGB")
    elif mode == "PA":
        im = im.convert("RGBA")
    elif mode not in ("L", "LA", "RGB", "RGBA"):
        try:
            im = im.convert("RGBA" if "A" in mode else "RGB")
        except ValueError:
            raise ConfigError(f"{where}: unsupported image mode {mode}") from None
    return np.asarray(im), 255.0


def read_map_file(path: str | Path, free_thresh: float | None = None) -> OccupancyGrid:
    """A map_server YAML and its image as an ``OccupancyGrid`` (frame ``map``); ``free_thresh``
    replaces the YAML's (None: the YAML's)."""
    params = read_map_yaml(path)
    if free_thresh is not None:
        params = {**params, "free_thresh": min(float(free_thresh), params["free_thresh"])}
    where = f"{KEY}: {Path(path)}"
    data = image_occupancy(params["image"], where, params)
    return OccupancyGrid(data, params["resolution"], params["origin"], "map")


def map_file_path(cfg: Config, base_dir: str | Path | None = None) -> Path | None:
    """The config's map file (relative paths against ``base_dir``, the config file's folder),
    or None when it names none."""
    d = cfg.domain
    if d.kind != "patrol" or d.patrol is None or not d.patrol.map_file:
        return None
    path = Path(d.patrol.map_file).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    return path


def load_map(cfg: Config, base_dir: str | Path | None = None
             ) -> tuple[Config, OccupancyGrid | None]:
    """``(resolved config, the map file's occupancy grid)``; a config without a map file comes
    back unchanged, with None."""
    path = map_file_path(cfg, base_dir)
    if path is None:
        return cfg, None
    occ = read_map_file(path)
    try:
        return with_occupancy(cfg, occ, source=f"map file {path}"), occ
    except ConfigError as exc:
        cause = _unknown_read_free(cfg, path, str(exc))
        if cause:
            raise ConfigError(f"{exc}{cause}") from None
        raise


ROS_FREE_THRESH = 0.196  # map_server's convention (occupied_thresh 0.65): map_saver's unknown
# grey 205 (occupancy (255 - 205) / 255 = 0.196) stays unknown; some map_saver versions write
# free_thresh 0.25, which reads it as free


def _unknown_read_free(cfg: Config, path: Path, message: str) -> str:
    """When the hiding spot fell in a hallway cell only because the map's ``free_thresh``
    reads unknown pixels as free (with map_server's 0.196 the map resolves, or at least the
    hiding spot's cell is not hallway): the clause naming that cause and the fix; else ''."""
    if "hiding_spot" not in message or "falls in a hallway cell" not in message:
        return ""
    free_t = read_map_yaml(path)["free_thresh"]
    if free_t <= ROS_FREE_THRESH + 1e-9:
        return ""
    try:
        with_occupancy(cfg, read_map_file(path, ROS_FREE_THRESH), source=f"map file {path}")
    except ConfigError as again:
        if "falls in a hallway cell" in str(again):
            return ""
    return (f"; the map's free_thresh {free_t:g} reads unknown pixels (map_saver's grey 205, "
            f"occupancy {50 / 255:.3f}) as free, and the hiding spot's cell is unknown in the "
            f"map: set free_thresh: {ROS_FREE_THRESH:g} in {path.name} (map_server's "
            "convention, with occupied_thresh 0.65; some map_saver versions write 0.25)")


def resolve_map_file(cfg: Config, base_dir: str | Path | None = None) -> Config:
    """The config with its ``map_file`` read and resampled into an ASCII ``map`` (with
    ``map_origin``; ``hiding_spot`` and ``goal`` become its 'H' and 'G'). Relative paths are
    taken against ``base_dir`` (the config file's folder; None: the working directory)."""
    return load_map(cfg, base_dir)[0]


def replace_patrol(cfg: Config, **changes: Any) -> Config:
    """``cfg`` with ``domain.patrol`` fields replaced."""
    patrol = dataclasses.replace(cfg.domain.patrol, **changes)
    return dataclasses.replace(cfg, domain=dataclasses.replace(cfg.domain, patrol=patrol))


def with_occupancy(cfg: Config, occ: OccupancyGrid, source: str = "the map") -> Config:
    """``cfg`` with ``domain.patrol`` resolved from ``occ``: the resampled grid as an ASCII
    ``map`` and its ``map_origin``; ``map_file``, ``hiding_spot`` and ``goal`` cleared (they
    are the map's 'H' and 'G' now)."""
    d = cfg.domain
    p = d.patrol
    grid = metric_grid(occ, d.cell_size, free_fraction=p.free_fraction,
                       free_occupancy=p.free_occupancy, hiding_spot=p.hiding_spot, goal=p.goal,
                       where="domain.patrol", source=source)
    return replace_patrol(cfg, map="".join(line + "\n" for line in grid.text), map_file="",
                          hiding_spot=None, goal=None, map_origin=grid.origin)


def names_no_map(cfg: Config) -> bool:
    """Whether the config's domain comes from a log's ``/map``."""
    d = cfg.domain
    return d.kind == "patrol" and d.patrol is not None and d.patrol.map_source == "log"
