"""``tf2_msgs/msg/TFMessage`` (``/tf_static``, ``/tf``) and ``header.frame_id`` on the wire.

* :func:`encode_tf_message` writes a TFMessage (the simulator's ``/tf_static``);
  :func:`transforms_of` reads one decoded by :class:`ros2.MessageType` into
  ``(parent, child, stamp_ns, Rigid)`` records.
* :func:`frame_id_of` and :func:`batch_frame_ids` read the ``header.frame_id`` of
  little-endian CDR payloads that start with a ``std_msgs/Header`` (LaserScan, PointStamped),
  one at a time or a chunk's at once, for the fast LaserScan paths of :mod:`collect`.
* :func:`sensor_chain` is the simulated range finder's pair of static transforms, and
  :func:`sensor_chain_message` the TFMessage that publishes it.
* :func:`moving_edges` reads the ``(parent, child)`` pairs a log's ``/tf`` carries: only to
  say why a frame that needs them is refused, so only then (a second pass over the log).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np

from ..domains import Domain
from ..sensors.frames import Rigid
from ..settings import Config
from . import bulk, ros2

BASE_FRAME = "base_link"  # the simulated robot's base

_U32 = struct.Struct("<I")


def _string(s: str) -> bytes:
    b = s.encode() + b"\0"
    return _U32.pack(len(b)) + b


def encode_tf_message(transforms: list[tuple[int, str, str, Rigid]]) -> bytes:
    """A little-endian CDR TFMessage of ``(stamp_ns, parent, child, transform)`` records."""
    buf = bytearray(b"\x00\x01\x00\x00")
    buf += _U32.pack(len(transforms))
    for stamp, parent, child, rigid in transforms:
        ros2._pad(buf, 4)
        sec, nsec = divmod(int(stamp), 1_000_000_000)
        buf += struct.pack("<iI", sec, nsec) + _string(parent)
        ros2._pad(buf, 4)
        buf += _string(child)
        ros2._pad(buf, 8)
        buf += struct.pack("<7d", *rigid.translation, *rigid.rotation)
    return bytes(buf)


def sensor_chain(cfg: Config, domain: Domain) -> tuple[Rigid, Rigid]:
    """The simulated range finder's static transforms: ``simulate.frame_id`` <- base_link and
    base_link <- ``simulate.sensor_frame`` (``simulate.sensor_mount``: x, y, z, yaw in degrees).
    base_link stands on the floor, placed so that the range finder sits over the listener
    facing ``range.scan_yaw_deg``."""
    mx, my, mz, myaw = cfg.simulate.sensor_mount
    mount = Rigid.from_pose(mx, my, mz, yaw=math.radians(myaw))
    yaw = math.radians(cfg.range.scan_yaw_deg - myaw)
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = (float(v) for v in domain.geometry.listener)
    base = Rigid.from_pose(lx - (c * mx - s * my), ly - (s * mx + c * my), 0.0, yaw=yaw)
    return base, mount


def sensor_chain_message(cfg: Config, domain: Domain, stamp: int) -> bytes:
    """The TFMessage of :func:`sensor_chain`, stamped ``stamp`` (ns)."""
    base, mount = sensor_chain(cfg, domain)
    return encode_tf_message([(stamp, cfg.simulate.frame_id, BASE_FRAME, base),
                              (stamp, BASE_FRAME, cfg.simulate.sensor_frame, mount)])


class NonFiniteTransform(ValueError):
    """A TransformStamped whose translation or rotation holds a NaN or an infinity; the
    message names the field (``transforms[0].transform.translation.x``) and the child."""

    def __init__(self, message: str, child: str):
        super().__init__(message)
        self.child = child


def transform_of(ts: dict, index: int = 0) -> tuple[str, str, int, Rigid]:
    """``(parent, child, stamp_ns, transform)`` of one decoded TransformStamped (``index``:
    its place in the message, for errors). Raises ``NonFiniteTransform`` naming the first
    field that is not a finite number, ``ValueError`` for a zero quaternion."""
    tr = ts["transform"]
    child = str(ts["child_frame_id"])
    values = []
    for part, keys in (("translation", "xyz"), ("rotation", "xyzw")):
        for k in keys:
            v = float(tr[part][k])
            if not math.isfinite(v):
                raise NonFiniteTransform(
                    f"transforms[{index}].transform.{part}.{k} of {child!r} is {v!r}, not a "
                    "finite number", child)
            values.append(v)
    if max(abs(v) for v in values[3:]) > 1e100:  # finite, but its norm would overflow
        raise NonFiniteTransform(f"transforms[{index}].transform.rotation of {child!r} is too "
                                 "large to normalise, not a finite number", child)
    stamp = ts["header"]["stamp"]
    rigid = Rigid(np.array(values[3:], dtype=np.float64), np.array(values[:3], dtype=np.float64))
    return (str(ts["header"]["frame_id"]), child,
            int(stamp["sec"]) * 1_000_000_000 + int(stamp["nanosec"]), rigid)


def transforms_of(msg: dict) -> list[tuple[str, str, int, Rigid]]:
    """``(parent, child, stamp_ns, transform)`` of each TransformStamped of a decoded TFMessage.
    Raises ``ValueError`` for a transform that is not one (``NonFiniteTransform`` for a NaN
    or infinite field, naming it; a zero quaternion)."""
    return [transform_of(ts, i) for i, ts in enumerate(msg["transforms"])]


def frame_id_of(payload) -> str:
    """``header.frame_id`` of a little-endian CDR payload that starts with a
    ``std_msgs/Header``; raises ``ros2.DecodeError`` when it does not fit."""
    if len(payload) < 16 or payload[0] != 0 or payload[1] != 1:
        raise ros2.DecodeError("not a little-endian CDR message with a header")
    (n,) = _U32.unpack_from(payload, 12)
    if 16 + n > len(payload):
        raise ros2.DecodeError("header.frame_id runs past the payload")
    return bytes(payload[16:16 + max(n - 1, 0)]).decode("utf-8", errors="replace")


def batch_frame_ids(b: bulk.Batch, ok: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The distinct ``header.frame_id`` of the rows ``ok`` of a batch (whose headers fit their
    payloads, as :func:`bulk.laser_scans` checked) and the index ``(k,)`` int64 of each row's
    among them (-1 where not ``ok``); the same names as :func:`frame_id_of`."""
    index = np.full(b.size, -1, dtype=np.int64)
    rows = np.flatnonzero(ok)
    if not rows.size:
        return [], index
    lengths = bulk.values_at(b.u8, b.start[rows] + 12, "<u4").astype(np.int64)
    names: list[str] = []
    for n in np.unique(lengths).tolist():
        sel = rows[lengths == n]
        raw = bulk.rows(b.u8, b.start[sel] + 16, n, "u1")
        if (raw == raw[0]).all():  # the usual case: one frame for the whole chunk
            uniq, inv = raw[:1], np.zeros(sel.size, np.int64)
        else:
            uniq, inv = np.unique(raw, axis=0, return_inverse=True)
        base = len(names)
        names += [bytes(u[:max(n - 1, 0)]).decode("utf-8", errors="replace") for u in uniq]
        index[sel] = base + inv.reshape(-1)
    return names, index


def moving_edges(path: str | Path, topic: str) -> set[tuple[str, str]]:
    """The ``(parent, child)`` pairs of the TFMessages on ``topic`` (a log's ``/tf``); messages
    that do not decode are passed over (this only explains a refusal)."""
    from .mcap_read import scan_log

    edges: set[tuple[str, str]] = set()

    def on_channel(ch, schema):
        if ch.topic != topic or ch.message_encoding != "cdr" or schema is None:
            return None
        if ros2.normalise_type(schema.name) != ros2.normalise_type(ros2.TF_MESSAGE):
            return None
        text = (schema.data.decode("utf-8", "replace") if schema.encoding == "ros2msg"
                and schema.data else ros2.DEFINITIONS[ros2.TF_MESSAGE])
        try:
            mt = ros2.MessageType.from_definition(schema.name, text)
        except ros2.UnsupportedType:
            return None

        def handle(t, pt, data):
            try:
                for ts in mt.decode(bytes(data))["transforms"]:
                    edges.add((str(ts["header"]["frame_id"]), str(ts["child_frame_id"])))
            except (ros2.DecodeError, KeyError, TypeError):
                pass

        return handle

    scan_log(path, on_channel)
    return edges
