"""A log's map: ``nav_msgs/msg/OccupancyGrid`` on ``/map``, read and written.

* :func:`read_map_topic` reads the map a log carries, with the package's own reader
  (``mcap_read.scan_log``, CRCs checked) and CDR decoder (``ros2.MessageType``, from the
  definition stored in the file), into a ``domains.occupancy.OccupancyGrid``.
* :func:`encode_occupancy_grid` writes one (``rirl simulate`` publishes its map once, at the
  start of the log, in frame ``map``: what a latched ``map_server`` leaves in a bag).
* :func:`log_map_config` (for ``rirl ingest``) and :func:`domain_from_ingest` (for ``rirl
  learn``): when the config names no map (neither ``domain.patrol.map`` nor ``map_file``, but
  ``hiding_spot`` and ``goal`` in metres), the domain is the log's ``/map``, resampled and
  resolved into an ASCII map as a map file is (``mapfile.resolve_map_file``).

A map with no cells (0 x 0), or whose origin or resolution is not a finite number (NaN, inf),
is refused naming the field. A map that changes during the log is refused: the model's
hallway is fixed, and a map that is still growing (SLAM running while logging) is not the
building's. Republishing the same map (same pixels, resolution, origin and frame; the stamps
may differ) is fine. The fix the error suggests: save the finished map with nav2's
``map_saver_cli`` and name it in ``domain.patrol.map_file``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..domains.occupancy import OccupancyGrid, grid_occupancy
from ..errors import ConfigError, UserError
from ..settings import Config
from . import ros2
from .mapfile import names_no_map, replace_patrol, with_occupancy
from .mcap_read import scan_log

MAP_TOPIC = "/map"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
NS = 1_000_000_000
# rosbag2's record of a latched publisher (map_server's): keep last 1, reliable, transient local
LATCHED_QOS = """\
- history: 1
  depth: 1
  reliability: 1
  durability: 1
  deadline:
    sec: 0
    nsec: 0
  lifespan:
    sec: 0
    nsec: 0
  liveliness: 1
  liveliness_lease_duration:
    sec: 0
    nsec: 0
  avoid_ros_namespace_conventions: false"""

DEFINITION = """\
# This represents a 2-D grid map
std_msgs/Header header

# MetaData for the map
MapMetaData info

# The map data, in row-major order, starting with (0,0).
# Cell (1, 0) will be listed second, representing the next cell in the x direction.
# Cell (0, 1) will be at the index equal to info.width, followed by (1, 1).
# The values inside are application dependent, but frequently,
# 0 represents unoccupied, 1 represents definitely occupied, and
# -1 represents unknown.
int8[] data

================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec

================================================================================
MSG: nav_msgs/MapMetaData
builtin_interfaces/Time map_load_time
float32 resolution
uint32 width
uint32 height
geometry_msgs/Pose origin

================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation

================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z

================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""


# ------------------------------------------------------------------------------ writing

def encode_occupancy_grid(occ: OccupancyGrid, stamp_ns: int) -> bytes:
    """CDR (little endian) ``nav_msgs/msg/OccupancyGrid`` of ``occ``, stamped and loaded at
    ``stamp_ns``. ``resolution`` is a float32 in the message."""
    sec, nsec = divmod(int(stamp_ns), NS)
    fid = occ.frame_id.encode() + b"\0"
    buf = bytearray(b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nsec, len(fid)) + fid)
    _pad(buf, 4)
    h, w = occ.data.shape
    buf += struct.pack("<iIfII", sec, nsec, occ.resolution, w, h)
    _pad(buf, 8)
    x, y, yaw = occ.origin
    buf += struct.pack("<7d", x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    buf += struct.pack("<I", h * w)
    buf += np.ascontiguousarray(occ.data, dtype=np.int8).tobytes()
    return bytes(buf)


def _pad(buf: bytearray, align: int) -> None:
    buf.extend(b"\0" * ((-(len(buf) - 4)) % align))


def domain_occupancy(domain, frame_id: str = "map") -> OccupancyGrid | None:
    """The map ``rirl simulate`` publishes for a domain (None: the corridor has none)."""
    if domain.grid is None:
        return None
    return grid_occupancy(domain.grid, domain.cell_size, frame_id)


# ------------------------------------------------------------------------------ reading

class NonFiniteField(ValueError):
    """A field of a message that must be a finite number is NaN or infinite."""


def finite(value, field: str) -> float:
    """``value`` as a float; ``NonFiniteField`` naming ``field`` when NaN or infinite."""
    v = float(value)
    if not math.isfinite(v):
        raise NonFiniteField(f"{field} is {v!r}, not a finite number")
    return v


def decode_occupancy_grid(msg: dict) -> OccupancyGrid:
    """An ``OccupancyGrid`` from a decoded message (``ros2.MessageType.decode``). Raises
    ``ValueError`` (``NonFiniteField`` naming the field for a NaN or infinite origin)."""
    info = msg["info"]
    w, h = int(info["width"]), int(info["height"])
    data = np.asarray(msg["data"], dtype=np.int8)
    if data.size != w * h:
        raise ValueError(f"{data.size} cells for a {w} x {h} map")
    pos, q = info["origin"]["position"], info["origin"]["orientation"]
    x, y = (finite(pos[k], f"info.origin.position.{k}") for k in ("x", "y"))
    qx, qy, qz, qw = (finite(q[k], f"info.origin.orientation.{k}") for k in ("x", "y", "z", "w"))
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if norm == 0.0:
        qx = qy = qz = 0.0
        qw = norm = 1.0
    if abs(qx) / norm > 1e-6 or abs(qy) / norm > 1e-6:
        raise ValueError("the map's origin is tilted (roll or pitch); a floor map must lie flat")
    yaw = 2.0 * math.atan2(qz, qw)
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    # a float32 in the message: back to the decimal it was written as (0.05, not 0.0500000007)
    resolution = float(str(np.float32(info["resolution"])))
    if not resolution > 0 or not math.isfinite(resolution):
        raise ValueError(f"resolution {resolution!r} is not a positive number")
    return OccupancyGrid(data.reshape(h, w).copy(), resolution, (x, y, yaw),
                         str(msg["header"]["frame_id"]))


class _MapReader:
    """``on_channel`` for ``scan_log``: keeps the first map on ``topic`` and notes whether a
    later one differs (only the first differing one is decoded further)."""

    def __init__(self, topic: str):
        self.topic = topic
        self.first: OccupancyGrid | None = None
        self.first_time: int | None = None
        self.changed_at: int | None = None
        self.messages = 0
        self.problem = ""

    def on_channel(self, channel, schema) -> Callable[[int, int, bytes], None] | None:
        if channel.topic != self.topic:
            return None
        name = schema.name if schema is not None else ""
        if (schema is None or schema.encoding != "ros2msg" or channel.message_encoding != "cdr"
                or ros2.normalise_type(name) != "nav_msgs/OccupancyGrid"):
            self.problem = (f"the {self.topic} channel is not a CDR nav_msgs/msg/OccupancyGrid "
                            f"(schema {name or 'none'!r}, encoding {channel.message_encoding!r})")
            return None
        try:
            mt = ros2.MessageType.from_definition(name, schema.data.decode("utf-8", "replace"))
        except ValueError as exc:
            self.problem = f"cannot read the {self.topic} definition ({exc})"
            return None
        return lambda t, pt, data: self._message(mt, t, data)

    def _message(self, mt, log_time: int, payload: bytes) -> None:
        self.messages += 1
        if self.changed_at is not None or self.problem:
            return
        try:
            occ = decode_occupancy_grid(mt.decode(payload))
        except NonFiniteField as exc:
            self.problem = f"the {self.topic} message's {exc}"
            return
        except (ValueError, KeyError, TypeError) as exc:
            self.problem = f"a {self.topic} message does not decode ({exc})"
            return
        if self.first is None:
            self.first, self.first_time = occ, log_time
        elif not self.first.same_map(occ):
            self.changed_at = log_time


def read_map_topic(path: str | Path, topic: str = MAP_TOPIC) -> OccupancyGrid | None:
    """The map on ``topic`` of the log at ``path``, or None when it has none. Raises
    ``UserError`` when the channel is not an OccupancyGrid, does not decode, or the map
    changes during the log."""
    reader = _MapReader(topic)
    scan_log(path, reader.on_channel)
    if reader.problem:
        raise UserError(f"{path}: {reader.problem}")
    if reader.first is not None and not reader.first.data.size:
        h, w = reader.first.data.shape
        raise UserError(f"{path}: the map on {topic} is empty ({w} x {h} cells)")
    if reader.changed_at is not None:
        t0, t1 = reader.first_time / NS, reader.changed_at / NS
        raise UserError(
            f"{path}: the map on {topic} changes during the log (first at t={t0:.3f} s, another "
            f"at t={t1:.3f} s); rirl needs one map for the whole log: save the finished map "
            "(ros2 run nav2_map_server map_saver_cli -f mymap) and set domain.patrol.map_file "
            "to mymap.yaml")
    return reader.first


# ------------------------------------------------------------------------------ resolving

def log_map_config(cfg: Config, paths: Sequence[str | Path], topic: str = MAP_TOPIC) -> Config:
    """For ``rirl ingest``: a config that names no map, resolved from the logs' ``/map``
    (every log must carry the same map); any other config comes back unchanged."""
    if not names_no_map(cfg):
        return cfg
    first = None
    for path in paths:
        occ = read_map_topic(path, topic)
        if occ is None:
            raise UserError(f"{path}: the config names no map (domain.patrol.map or map_file) "
                            f"and the log has none on {topic} (nav_msgs/msg/OccupancyGrid)")
        if first is None:
            first = occ
        elif not first.same_map(occ):
            raise UserError(f"{path}: its {topic} differs from the first log's; ingest logs of "
                            "different maps separately")
    if first is None:
        return cfg
    if first.frame_id not in ("", cfg.frames.map_frame):
        raise UserError(f"{paths[0]}: its {topic} is in frame {first.frame_id!r}, not the map "
                        f"frame {cfg.frames.map_frame!r} that learning works in (the hiding "
                        f"spot, the goal and the sightings' frames); set frames.map_frame: "
                        f"{first.frame_id}")
    try:
        return with_occupancy(cfg, first, source=f"the {topic} of {paths[0]}")
    except ConfigError as exc:
        raise ConfigError(f"{exc} (the map is the log's {topic})") from None


def domain_from_ingest(cfg: Config, meta: dict[str, Any]) -> Config:
    """For ``rirl learn``: a config that names no map takes the map its ingest resolved from
    the log (``meta["domain"]``, the ingest's ``meta.json``), and a patrol config that leaves
    ``domain.patrol.view_range`` unset takes the view range the ingest filtered the sightings
    with (``meta["view_range"]``: the scanner's ``range_max``, or the default); a config that
    sets both comes back unchanged. The ingest's cell size must be the config's."""
    cfg = _map_from_ingest(cfg, meta)
    d = cfg.domain
    if d.kind != "patrol" or d.patrol is None or d.patrol.view_range is not None:
        return cfg
    metres = (meta.get("view_range") or {}).get("metres")  # older entries: none (the default)
    return cfg if metres is None else replace_patrol(cfg, view_range=float(metres))


def _map_from_ingest(cfg: Config, meta: dict[str, Any]) -> Config:
    """:func:`domain_from_ingest`'s map: the one the ingest resolved from the logs' ``/map``."""
    if not names_no_map(cfg):
        return cfg
    domain = meta.get("domain") or {}
    patrol = domain.get("patrol") or {}
    if patrol.get("hiding_spot") is not None or not patrol.get("map"):
        raise UserError("the ingest entry holds no map resolved from its logs' /map; ingest the "
                        "logs again with this version of rirl")
    if float(domain.get("cell_size", cfg.domain.cell_size)) != cfg.domain.cell_size:
        raise UserError(f"the ingest resampled the log's map to {domain['cell_size']:g} m cells, "
                        f"the config asks for {cfg.domain.cell_size:g} m; ingest again")
    return replace_patrol(cfg, map=patrol["map"], map_file="", hiding_spot=None, goal=None,
                          map_origin=tuple(float(v) for v in patrol["map_origin"]))
