"""What a log offers a config, for ``rirl init --from LOG``: one pass over it.

:func:`survey_log` reads every channel of a log (the salvaging reader of :mod:`mcap_read`)
and keeps, per channel: its topic, message type, count, first and last log time, and for the
channels of a role rirl reads (sound level, raw audio and its AudioInfo, sightings, LaserScans,
static transforms) what a config needs from a few of its messages: the LaserScans' frame,
``range_min`` / ``range_max``, beams and field of view; the sightings' and the audio's frames;
the audio's format (sample rate, channels, sample format, coding). Every ``/tf_static``
transform is kept (the latest per child frame, as the ingest keeps them). The map is read by
:func:`occupancy.read_map_topic` afterwards (its errors are the ingest's).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from . import ros2
from .collect import (
    AUDIO_INFO_TYPES,
    AUDIO_TYPES,
    RANGE_TYPES,
    SCAN_TYPES,
    SOUND_TYPES,
    find_dict,
)
from .frames import StaticTransform
from .mcap_read import scan_log
from .tf import NonFiniteTransform, transform_of

SAMPLE = 50  # messages decoded per channel for its details (every /tf_static message is read)
OCCUPANCY_TYPES = {"nav_msgs/OccupancyGrid"}
TF_TYPES = {"tf2_msgs/TFMessage"}
ROLE_TYPES = (("sound", SOUND_TYPES), ("audio", AUDIO_TYPES), ("audio_info", AUDIO_INFO_TYPES),
              ("range", RANGE_TYPES), ("scan", SCAN_TYPES), ("tf", TF_TYPES),
              ("map", OCCUPANCY_TYPES))
SOUND_WORDS = ("sound", "audio", "mic", "level", "loud", "intensity", "noise", "db", "volume")


@dataclass
class Channel:
    """One channel of the log: topic, type (as the schema names it), role (``""``: none rirl
    reads), messages, first and last log time (ns), and what its sampled messages said."""

    topic: str
    type: str
    role: str
    encoding: str
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    frames: Counter = field(default_factory=Counter)  # header.frame_id of the sampled messages
    details: dict = field(default_factory=dict)  # role-specific fields of the sampled messages
    sampled: int = 0  # messages decoded for the details
    failed: int = 0  # of those, the ones that did not decode
    decodable: bool = True  # False: not CDR with a definition rirl can read

    @property
    def rate_hz(self) -> float | None:
        """Messages per second over its span (None: fewer than two messages)."""
        if self.messages < 2 or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.messages - 1) / ((self.last_ns - self.first_ns) / 1e9)

    @property
    def frame(self) -> str:
        """The most common ``header.frame_id`` of its sampled messages (``""``: none)."""
        return self.frames.most_common(1)[0][0] if self.frames else ""


@dataclass
class Survey:
    """:func:`survey_log`'s result: the channels by topic, the static transforms, the span."""

    path: str
    channels: dict[str, Channel]
    static: dict[str, StaticTransform]
    messages: int
    duration_s: float
    problems: list[str]

    def of_role(self, role: str) -> list[Channel]:
        """The channels of ``role`` that decode, the most messages first."""
        found = [c for c in self.channels.values() if c.role == role and c.messages
                 and c.decodable and c.failed < max(1, c.sampled)]
        return sorted(found, key=lambda c: (-c.messages, c.topic))


def _role_of(type_name: str, topic: str) -> str:
    tname = ros2.normalise_type(type_name)
    for role, types in ROLE_TYPES:
        if tname in types:
            if role == "tf":
                return "tf_static" if "static" in topic else "tf"
            return role
    return ""


def _decoder(ch, schema):
    if ch.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
        return None
    try:
        return ros2.MessageType.from_definition(schema.name,
                                                schema.data.decode("utf-8", "replace"))
    except (ros2.UnsupportedType, ValueError):
        return None


class _Surveyor:
    """``scan_log``'s ``on_channel``: counts every channel's messages and samples the details
    of those of a role."""

    def __init__(self):
        self.channels: dict[int, Channel] = {}
        self.static: dict[str, StaticTransform] = {}

    def on_channel(self, ch, schema):
        name = schema.name if schema is not None else ""
        role = _role_of(name, ch.topic) if name else ""
        rec = self.channels[ch.id] = Channel(ch.topic, name, role, ch.message_encoding)
        mt = _decoder(ch, schema) if role and role != "map" else None
        rec.decodable = mt is not None or role in ("", "map")

        def h(t, pt, data):
            rec.messages += 1
            rec.first_ns = t if rec.first_ns is None else min(rec.first_ns, t)
            rec.last_ns = t if rec.last_ns is None else max(rec.last_ns, t)
            if mt is not None and (role == "tf_static" or rec.messages <= SAMPLE):
                self._sample(rec, mt, data)

        return h

    def _sample(self, rec: Channel, mt, data) -> None:
        rec.sampled += 1
        try:
            msg = mt.decode(bytes(data))
        except (ros2.DecodeError, ValueError, KeyError, TypeError):
            rec.failed += 1
            return
        header = msg.get("header")
        if isinstance(header, dict) and "frame_id" in header:
            rec.frames[str(header["frame_id"])] += 1
        if rec.role == "tf_static":
            self._transforms(rec, msg)
        elif rec.role == "scan":
            _scan_details(rec, msg)
        elif rec.role in ("audio", "audio_info"):
            _audio_details(rec, msg)

    def _transforms(self, rec: Channel, msg: dict) -> None:
        for i, ts in enumerate(msg.get("transforms", ())):
            try:
                parent, child, _stamp, rigid = transform_of(ts, i)
            except (NonFiniteTransform, ValueError, KeyError, TypeError):
                rec.failed += 1
                continue
            rec.details.setdefault("transforms", set()).add((parent, child))
            self.static[child] = StaticTransform(parent, rigid)


def _scan_details(rec: Channel, msg: dict) -> None:
    d = rec.details
    d["range_max"] = max(d.get("range_max", 0.0), float(msg["range_max"]))
    d["range_min"] = float(msg["range_min"])
    d["angle_min"], d["angle_max"] = float(msg["angle_min"]), float(msg["angle_max"])
    d["angle_increment"] = float(msg["angle_increment"])
    d["beams"] = len(msg["ranges"])


def _audio_details(rec: Channel, msg: dict) -> None:
    """The format an audio message says it has: mgonzs13's ``info`` (format code, channels,
    rate) and the typed array used, ros-drivers' ``AudioInfo`` fields, or a raw chunk's
    bytes."""
    if rec.details:
        return
    info = find_dict(msg, ("rate", "sample_rate"))
    if info is not None:
        rec.details.update({k: v for k, v in info.items() if not isinstance(v, (dict, list))})
    typed = find_dict(msg, ("int16_data", "float32_data", "int32_data", "uint8_data"))
    if typed is not None:
        arrays = {k: len(v) for k, v in typed.items() if hasattr(v, "__len__") and len(v)}
        if arrays:
            rec.details["array"], rec.details["samples"] = next(iter(arrays.items()))
        return
    raw = find_dict(msg, ("data",))
    if raw is not None and isinstance(raw.get("data"), bytes):
        rec.details["bytes"] = len(raw["data"])


def survey_log(path) -> Survey:
    """One pass over the log at ``path`` (see the module docstring). Raises ``UserError`` for a
    file that is not MCAP (missing, a folder, empty, no magic)."""
    s = _Surveyor()
    report = scan_log(path, s.on_channel)
    by_topic: dict[str, Channel] = {}
    for cid in sorted(s.channels):
        ch = s.channels[cid]
        old = by_topic.get(ch.topic)
        if old is None or ch.messages > old.messages:
            by_topic[ch.topic] = ch
    lo, hi = report.time_range
    duration = (hi - lo) / 1e9 if lo is not None and hi is not None else 0.0
    return Survey(str(path), by_topic, s.static, report.messages, duration, report.problems())


def sound_level_score(ch: Channel) -> tuple[int, int]:
    """How much a Float32 / Float64 channel looks like a sound level: a word of
    :data:`SOUND_WORDS` in its topic first, then its message count."""
    words = sum(w in ch.topic.lower() for w in SOUND_WORDS)
    return (words, ch.messages)


def fov_deg(d: dict) -> float:
    """A LaserScan's field of view in degrees (its beams' span plus one increment), at most
    360."""
    span = abs(d["angle_max"] - d["angle_min"]) + abs(d["angle_increment"])
    return min(360.0, math.degrees(span))
