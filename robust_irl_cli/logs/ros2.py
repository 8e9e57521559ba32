"""ROS 2 messages without a ROS install: definitions (``ros2msg``), a CDR decoder driven by
any definition text, and fast encoders for the messages the simulator writes.

Decoding (``MessageType.from_definition(name, text).decode(payload)``) follows the rules
rosbag2 uses when it stores a schema: the first section is the message itself, further
sections start with a line of ``=`` and ``MSG: pkg/Type``; nested types are written
``pkg/Type``, ``pkg/msg/Type``, ``Type`` (same package) or ``Header``. Payloads are XCDR1
with the 4-byte encapsulation header (little or big endian); primitives are aligned to
their size relative to the end of that header. Primitive arrays come back as read-only
numpy arrays, ``uint8[]``/``byte[]`` as ``bytes``, messages as dicts. Service and action
definitions (``---`` separators) and ``wstring`` are refused with :class:`UnsupportedType`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

SEPARATOR = "=" * 80

# name -> (struct code, size, numpy dtype)
PRIMITIVES = {
    "bool": ("?", 1, "u1"),
    "byte": ("B", 1, "u1"),
    "char": ("B", 1, "u1"),
    "int8": ("b", 1, "i1"),
    "uint8": ("B", 1, "u1"),
    "int16": ("h", 2, "i2"),
    "uint16": ("H", 2, "u2"),
    "int32": ("i", 4, "i4"),
    "uint32": ("I", 4, "u4"),
    "int64": ("q", 8, "i8"),
    "uint64": ("Q", 8, "u8"),
    "float32": ("f", 4, "f4"),
    "float64": ("d", 8, "f8"),
}


class UnsupportedType(ValueError):
    """A definition this decoder cannot handle (service, action, wstring, unknown type)."""


class DecodeError(ValueError):
    """A payload that does not match its definition."""


def normalise_type(name: str) -> str:
    """``pkg/msg/Type`` and ``pkg/Type`` -> ``pkg/Type``."""
    parts = name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return name.strip()


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # a primitive, "string", or a normalised message type
    array: str  # "", "fixed" or "seq"
    length: int = 0


def _parse_fields(text: str, package: str) -> list[Field]:
    """The fields of one message section of a definition (constants left out)."""
    fields = []
    for raw in text.splitlines():
        f = _parse_field_line(raw, package)
        if f is not None:
            fields.append(f)
    return fields


def _parse_field_line(raw: str, package: str) -> Field | None:
    """One definition line: a field, or None for a blank or comment line or a constant."""
    line = raw.split("#", 1)[0].strip()
    if not line:
        return None
    if line == "---":
        raise UnsupportedType("a service or action definition ('---'), not a message")
    parts = line.split(None, 2)
    if len(parts) < 2:
        raise UnsupportedType(f"cannot parse definition line {raw!r}")
    tp, name = parts[0], parts[1]
    if "=" in name or (len(parts) > 2 and parts[2].startswith("=")) or "=" in tp:
        return None  # a constant
    tp, array, length = _split_array(tp, raw)
    return Field(name, _element_type(tp, package), array, length)


def _split_array(tp: str, raw: str) -> tuple[str, str, int]:
    """``T[]`` and ``T[<=N]`` (sequences), ``T[N]`` (fixed) or ``T``: ``(T, array, length)``
    with ``array`` one of ``"seq"``, ``"fixed"``, ``""``."""
    if not tp.endswith("]"):
        return tp, "", 0
    base, _, inner = tp[:-1].partition("[")
    if inner == "" or inner.startswith("<="):
        return base, "seq", 0
    try:
        length = int(inner)
    except ValueError:
        raise UnsupportedType(f"cannot parse array size in {raw!r}") from None
    if length < 0:
        raise UnsupportedType(f"negative array size in {raw!r}")
    return base, "fixed", length


def _element_type(tp: str, package: str) -> str:
    """A field's type as :class:`Field` holds it: a primitive, ``string`` (bounded strings
    too), or a message type's normalised full name (``Header`` and same-package names
    resolved)."""
    if "<=" in tp:  # bounded string
        tp = tp.split("<=", 1)[0]
    if tp == "wstring":
        raise UnsupportedType("wstring fields are not supported")
    if tp in PRIMITIVES or tp == "string":
        return tp
    if tp == "Header":
        tp = "std_msgs/Header"
    elif "/" not in tp:
        tp = f"{package}/{tp}"
    return normalise_type(tp)


def parse_definition(name: str, text: str) -> dict[str, list[Field]]:
    """All message types in a rosbag2-style definition, by normalised name."""
    name = normalise_type(name)
    if "/srv/" in name or "/action/" in name:
        raise UnsupportedType(f"{name} is a service or action type, not a message")
    types: dict[str, list[Field]] = {}
    current, lines = name, []

    def flush():
        if current is None:  # two separator lines in a row
            return
        pkg = current.split("/", 1)[0]
        types[current] = _parse_fields("\n".join(lines), pkg)

    for line in text.splitlines():
        if line.strip() and set(line.strip()) == {"="}:
            flush()
            current, lines = None, []
            continue
        if current is None:
            if line.startswith("MSG:"):
                current = normalise_type(line[4:].strip())
            continue
        lines.append(line)
    if current is not None:
        flush()
    return types


class MessageType:
    """A compiled decoder for one message type and its dependencies."""

    def __init__(self, name: str, types: dict[str, list[Field]]):
        self.name = normalise_type(name)
        self.types = types
        self._check(self.name, set())

    @classmethod
    def from_definition(cls, name: str, text: str) -> MessageType:
        return cls(name, parse_definition(name, text))

    def _check(self, name: str, seen: set) -> None:
        if name not in self.types:
            raise UnsupportedType(f"the definition does not include {name}")
        if name in seen:
            return
        seen.add(name)
        for f in self.types[name]:
            if f.type not in PRIMITIVES and f.type != "string":
                self._check(f.type, seen)

    def field_names(self, name: str | None = None) -> list[str]:
        return [f.name for f in self.types[name or self.name]]

    def decode(self, payload: bytes) -> dict:
        if len(payload) < 4:
            raise DecodeError("payload shorter than the CDR header")
        kind = payload[1]
        if payload[0] != 0 or kind not in (0, 1, 2, 3):
            raise DecodeError(f"unknown CDR encapsulation {payload[:2].hex()}")
        endian = "<" if kind in (1, 3) else ">"
        try:
            value, _ = self._decode(self.name, memoryview(payload), 4, endian)
        except (struct.error, ValueError, IndexError, OverflowError) as exc:
            raise DecodeError(f"payload does not match {self.name}: {exc}") from None
        except RecursionError:  # a definition whose type contains itself
            raise DecodeError(f"the definition of {self.name} nests without end") from None
        return value

    def _decode(self, name: str, buf, pos: int, e: str):
        out = {}
        fields = self.types[name]
        if not fields:  # ROS 2 gives an empty message one uint8 placeholder member
            return out, min(pos + 1, len(buf))
        for f in fields:
            out[f.name], pos = self._field(f, buf, pos, e)
        return out, pos

    def _field(self, f: Field, buf, pos: int, e: str):
        if f.array:
            if f.array == "seq":
                pos += (-(pos - 4)) % 4
                (count,) = struct.unpack_from(e + "I", buf, pos)
                pos += 4
            else:
                count = f.length
            if f.type in PRIMITIVES:
                code, size, dt = PRIMITIVES[f.type]
                if count:
                    pos += (-(pos - 4)) % size
                end = pos + count * size
                if end > len(buf):
                    raise DecodeError(f"array {f.name} runs past the payload")
                if f.type in ("uint8", "byte"):
                    return bytes(buf[pos:end]), end
                dtype = np.dtype(dt).newbyteorder(e)
                return np.frombuffer(buf, dtype=dtype, count=count, offset=pos), end
            if count > len(buf) - pos:  # every element takes at least one byte
                raise DecodeError(f"array {f.name} of {count} elements runs past the payload")
            items = []
            for _ in range(count):
                v, pos = self._scalar(f.type, buf, pos, e)
                items.append(v)
            return items, pos
        return self._scalar(f.type, buf, pos, e)

    def _scalar(self, tp: str, buf, pos: int, e: str):
        if tp in PRIMITIVES:
            code, size, _ = PRIMITIVES[tp]
            pos += (-(pos - 4)) % size
            (v,) = struct.unpack_from(e + code, buf, pos)
            return v, pos + size
        if tp == "string":
            pos += (-(pos - 4)) % 4
            (n,) = struct.unpack_from(e + "I", buf, pos)
            pos += 4
            if pos + n > len(buf):
                raise DecodeError("string runs past the payload")
            s = bytes(buf[pos:pos + max(n - 1, 0)]).decode("utf-8", errors="replace")
            return s, pos + n
        return self._decode(tp, buf, pos, e)


# ---------------------------------------------------------------------------------------
# Definitions of the messages the simulator writes (as rosbag2 stores them).

_HEADER = """\
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec"""

FLOAT32 = "std_msgs/msg/Float32"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
AUDIO_STAMPED = "audio_common_msgs/msg/AudioStamped"  # mgonzs13/audio_common
AUDIO_DATA = "audio_common_msgs/msg/AudioData"  # ros-drivers/audio_common (uint8[] data)
AUDIO_DATA_STAMPED = "audio_common_msgs/msg/AudioDataStamped"
AUDIO_INFO = "audio_common_msgs/msg/AudioInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"  # /tf_static and /tf

DEFINITIONS = {
    FLOAT32: "float32 data\n",
    POINT_STAMPED: "std_msgs/Header header\ngeometry_msgs/Point point\n" + _HEADER + """
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
""",
    LASER_SCAN: """std_msgs/Header header
float32 angle_min
float32 angle_max
float32 angle_increment
float32 time_increment
float32 scan_time
float32 range_min
float32 range_max
float32[] ranges
float32[] intensities
""" + _HEADER + "\n",
    AUDIO_STAMPED: "std_msgs/Header header\naudio_common_msgs/Audio audio\n" + _HEADER + """
================================================================================
MSG: audio_common_msgs/Audio
audio_common_msgs/AudioData audio_data
audio_common_msgs/AudioInfo info
================================================================================
MSG: audio_common_msgs/AudioData
float32[] float32_data
int32[] int32_data
int32[] int24_data
int16[] int16_data
int8[] int8_data
uint8[] uint8_data
================================================================================
MSG: audio_common_msgs/AudioInfo
int32 format
int32 channels
int32 rate
int32 chunk
""",
    # ros-drivers' flavour, for tests of the reader (the simulator does not write it).
    AUDIO_DATA: "uint8[] data\n",
    AUDIO_DATA_STAMPED: "std_msgs/Header header\naudio_common_msgs/AudioData audio\n"
    + _HEADER + """
================================================================================
MSG: audio_common_msgs/AudioData
uint8[] data
""",
    AUDIO_INFO: "uint8 channels\nuint32 sample_rate\nstring sample_format\nuint32 bitrate\n"
    "string coding_format\n",
    TF_MESSAGE: "geometry_msgs/TransformStamped[] transforms\n" + """\
================================================================================
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
Transform transform
""" + _HEADER + """
================================================================================
MSG: geometry_msgs/Transform
Vector3 translation
Quaternion rotation
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""",
}

PA_INT16 = 8  # PortAudio's paInt16, the format code mgonzs13's nodes use


def _header_bytes(stamp_ns: int, frame_id: str) -> bytes:
    """CDR header (LE) + std_msgs/Header; returns bytes whose length is 4 + header size."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    fid = frame_id.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nsec, len(fid)) + fid


def _pad(buf: bytearray, align: int) -> None:
    buf.extend(b"\0" * ((-(len(buf) - 4)) % align))


def encode_float32(value: float) -> bytes:
    return struct.pack("<4sf", b"\x00\x01\x00\x00", value)


def encode_point_stamped(stamp_ns: int, frame_id: str, x: float, y: float,
                         z: float = 0.0) -> bytes:
    buf = bytearray(_header_bytes(stamp_ns, frame_id))
    _pad(buf, 8)
    buf += struct.pack("<ddd", x, y, z)
    return bytes(buf)


def encode_laser_scan(
    stamp_ns: int, frame_id: str, angle_min: float, angle_max: float, angle_increment: float,
    time_increment: float, scan_time: float, range_min: float, range_max: float,
    ranges: np.ndarray, intensities: np.ndarray | None = None,
) -> bytes:
    buf = bytearray(_header_bytes(stamp_ns, frame_id))
    _pad(buf, 4)
    buf += struct.pack("<7f", angle_min, angle_max, angle_increment, time_increment, scan_time,
                       range_min, range_max)
    r = np.ascontiguousarray(ranges, dtype="<f4")
    buf += struct.pack("<I", r.size) + r.tobytes()
    i = (np.zeros(0, "<f4") if intensities is None
         else np.ascontiguousarray(intensities, dtype="<f4"))
    buf += struct.pack("<I", i.size) + i.tobytes()
    return bytes(buf)


def encode_audio_stamped(stamp_ns: int, frame_id: str, pcm: np.ndarray, rate: int,
                         channels: int = 1) -> bytes:
    """mgonzs13's AudioStamped with int16 PCM in ``int16_data``."""
    buf = bytearray(_header_bytes(stamp_ns, frame_id))
    pcm = np.ascontiguousarray(pcm, dtype="<i2")
    _pad(buf, 4)
    buf += struct.pack("<IIII", 0, 0, 0, pcm.size)  # float32, int32, int24 empty; int16 count
    buf += pcm.tobytes()
    _pad(buf, 4)
    buf += struct.pack("<II", 0, 0)  # int8, uint8 empty
    buf += struct.pack("<iiii", PA_INT16, channels, rate, pcm.size // max(channels, 1))
    return bytes(buf)


def encode_audio_data(pcm_bytes: bytes) -> bytes:
    """ros-drivers' AudioData (raw bytes)."""
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(pcm_bytes)) + pcm_bytes


def encode_audio_info(channels: int, sample_rate: int, sample_format: str, bitrate: int,
                      coding: str) -> bytes:
    buf = bytearray(b"\x00\x01\x00\x00")
    buf += struct.pack("<B", channels)
    _pad(buf, 4)
    buf += struct.pack("<I", sample_rate)
    sf = sample_format.encode() + b"\0"
    buf += struct.pack("<I", len(sf)) + sf
    _pad(buf, 4)
    buf += struct.pack("<I", bitrate)
    cf = coding.encode() + b"\0"
    buf += struct.pack("<I", len(cf)) + cf
    return bytes(buf)


def stamp_ns(msg: dict) -> int | None:
    """``header.stamp`` in nanoseconds, or None if the message has no (nonzero) header stamp."""
    header = msg.get("header") if isinstance(msg, dict) else None
    if not isinstance(header, dict) or not isinstance(header.get("stamp"), dict):
        return None
    st = header["stamp"]
    ns = int(st.get("sec", 0)) * 1_000_000_000 + int(st.get("nanosec", st.get("nsec", 0)))
    return ns if ns > 0 else None


def same_layout(mt: MessageType, type_name: str) -> bool:
    """Whether ``mt`` has exactly the wire layout of our definition of ``type_name``."""
    ours = MessageType.from_definition(type_name, DEFINITIONS[type_name])

    def layout(m: MessageType, name: str):
        return [(f.name, f.array, f.length, f.type if f.type in PRIMITIVES or f.type == "string"
                 else layout(m, f.type)) for f in m.types[name]]

    try:
        return layout(mt, mt.name) == layout(ours, ours.name)
    except KeyError:
        return False


_SCAN_HEAD = struct.Struct("<iII")
_SCAN_FLOATS = struct.Struct("<7f")


class LaserScanFields(NamedTuple):
    """The fields of a LaserScan the ingest reads (:func:`decode_laser_scan_fields`)."""

    stamp_ns: int
    angle_min: float
    angle_increment: float
    range_max: float  # the scanner's longest valid range (metres, a float32 value)
    ranges: np.ndarray  # float32, a view of the payload


def decode_laser_scan_fast(payload) -> tuple[int, float, float, np.ndarray]:
    """``(stamp_ns, angle_min, angle_increment, ranges)`` of a little-endian LaserScan payload
    (the layout of ``DEFINITIONS[LASER_SCAN]``, checked with :func:`same_layout`)."""
    f = decode_laser_scan_fields(payload)
    return f.stamp_ns, f.angle_min, f.angle_increment, f.ranges


def decode_laser_scan_fields(payload) -> LaserScanFields:
    """:func:`decode_laser_scan_fast`'s fields and the scan's ``range_max``."""
    if len(payload) < 16 or payload[0] != 0 or payload[1] != 1:
        raise DecodeError("not a little-endian CDR LaserScan")
    try:
        sec, nsec, n = _SCAN_HEAD.unpack_from(payload, 4)
        pos = 16 + n
        pos += (-(pos - 4)) % 4
        floats = _SCAN_FLOATS.unpack_from(payload, pos)
        pos += 28
        (count,) = struct.unpack_from("<I", payload, pos)
        pos += 4
        if pos + 4 * count > len(payload):
            raise DecodeError("ranges run past the payload")
        ranges = np.frombuffer(payload, dtype="<f4", count=count, offset=pos)
    except struct.error as exc:
        raise DecodeError(f"payload does not match LaserScan: {exc}") from None
    return LaserScanFields(sec * 1_000_000_000 + nsec, floats[0], floats[2], floats[6], ranges)


_AUDIO_ARRAYS = (("float32_data", "<f4", 4), ("int32_data", "<i4", 4), ("int24_data", "<i4", 4),
                 ("int16_data", "<i2", 2), ("int8_data", "i1", 1))


def decode_audio_stamped_fast(payload) -> tuple[int, str, np.ndarray, int, int]:
    """``(stamp_ns, array name, samples, channels, rate)`` of a little-endian AudioStamped payload
    with the layout of ``DEFINITIONS[AUDIO_STAMPED]`` (checked with :func:`same_layout`); the
    samples are the first non-empty typed array (``uint8_data`` as ``"uint8_data"``)."""
    if len(payload) < 16 or payload[0] != 0 or payload[1] != 1:
        raise DecodeError("not a little-endian CDR AudioStamped")
    try:
        sec, nsec, n = _SCAN_HEAD.unpack_from(payload, 4)
        pos = 16 + n
        found = None
        for name, dt, size in _AUDIO_ARRAYS + (("uint8_data", "u1", 1),):
            pos += (-(pos - 4)) % 4
            (count,) = struct.unpack_from("<I", payload, pos)
            pos += 4
            if count:
                pos += (-(pos - 4)) % size
            end = pos + count * size
            if end > len(payload):
                raise DecodeError("audio array runs past the payload")
            if count and found is None:
                found = (name, np.frombuffer(payload, dtype=dt, count=count, offset=pos))
            pos = end
        pos += (-(pos - 4)) % 4
        _fmt, channels, rate, _chunk = struct.unpack_from("<iiii", payload, pos)
    except struct.error as exc:
        raise DecodeError(f"payload does not match AudioStamped: {exc}") from None
    if found is None:
        return sec * 1_000_000_000 + nsec, "", np.zeros(0), channels, rate
    return sec * 1_000_000_000 + nsec, found[0], found[1], channels, rate
