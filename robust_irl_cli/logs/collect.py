"""Choosing and decoding a log's channels for the ingest: by topic AND message type.

:class:`LogCollector` is the ``on_channel`` callback of :func:`mcap_read.scan_log`. A channel
is used when its topic is one the config names and its schema is a type the ingest
understands; anything else on a configured topic is skipped with the reason recorded
(wrong type, not CDR, a service schema, an undecodable definition). Messages that fail
to decode are counted per topic. Values are kept in compact arrays, raw audio reduced
to one intensity per chunk and scans to sightings as they stream past, so memory grows
with the number of samples, not with the raw data.
"""

from __future__ import annotations

import json
import math
import struct
from array import array
from collections import Counter

import numpy as np

from ..domains import Domain
from ..settings import Config
from . import bulk, ros2, sound_health
from .frames import SensorFrames
from .scans import ScanSightings, _extend
from .tf import batch_frame_ids, frame_id_of

SOUND_TYPES = {"std_msgs/Float32": "<f", "std_msgs/Float64": "<d"}
RANGE_TYPES = {"geometry_msgs/PointStamped"}
SCAN_TYPES = {"sensor_msgs/LaserScan"}
AUDIO_TYPES = {"audio_common_msgs/AudioStamped", "audio_common_msgs/AudioData",
               "audio_common_msgs/AudioDataStamped"}
AUDIO_INFO_TYPES = {"audio_common_msgs/AudioInfo"}
TF_TYPES = {"tf2_msgs/TFMessage"}
EXPECTED_TYPES = {"sound": SOUND_TYPES, "range": RANGE_TYPES, "scan": SCAN_TYPES,
                  "audio": AUDIO_TYPES, "audio_info": AUDIO_INFO_TYPES,
                  "tf_static": TF_TYPES}  # by role
TYPED_AUDIO = (("float32_data", 1.0), ("int32_data", 2.0 ** 31), ("int24_data", 2.0 ** 23),
               ("int16_data", 2.0 ** 15), ("int8_data", 2.0 ** 7))
RAW_CODINGS = {"", "wave", "wav", "raw", "pcm"}
MAX_TIME_NS = 2 ** 63 - 1
MAX_EPOCH = 2 ** 31 - 1  # a ground-truth epoch number beyond this is damage


def _finite_float(x) -> float:
    v = float(x)
    if not math.isfinite(v) or abs(v) > 9.2e9:  # beyond int64 nanoseconds
        raise ValueError(f"time {x!r} out of range")
    return v


def _message_type(schema, tname: str) -> tuple[ros2.MessageType | None, str]:
    """The decoder of a channel of type ``tname``: from the schema's ros2msg definition, else
    from ours; ``(None, why not)`` when there is none."""
    try:
        if schema is not None and schema.encoding == "ros2msg" and schema.data:
            text = schema.data.decode("utf-8", "replace")
            return ros2.MessageType.from_definition(schema.name, text), ""
        key = next((k for k in ros2.DEFINITIONS if ros2.normalise_type(k) == tname), None)
        if key is None:
            encoding = getattr(schema, "encoding", "")
            return None, f"schema encoding {encoding!r} without a ros2msg definition"
        return ros2.MessageType.from_definition(key, ros2.DEFINITIONS[key]), ""
    except (ros2.UnsupportedType, ValueError) as exc:
        return None, f"cannot use its definition: {exc}"


def _typed_samples(typed: dict) -> tuple[np.ndarray | None, str]:
    """The first non-empty typed array of a decoded mgonzs13 ``AudioData``, scaled to
    ``[-1, 1]`` (``uint8_data`` is offset binary), and its name; ``(None, "")`` when every
    array is empty."""
    for key, scale in TYPED_AUDIO:
        arr = typed.get(key)
        if arr is not None and len(arr):
            return np.asarray(arr, dtype=np.float64) / scale, key
    if typed.get("uint8_data"):
        x = (np.frombuffer(typed["uint8_data"], np.uint8).astype(np.float64) - 128.0) / 128.0
        return x, "uint8_data"
    return None, ""


def find_dict(obj, keys: tuple[str, ...]):
    """The first dict (depth first) holding any of ``keys``."""
    if isinstance(obj, dict):
        if any(k in obj for k in keys):
            return obj
        for v in obj.values():
            found = find_dict(v, keys)
            if found is not None:
                return found
    return None


class _Counted:
    """A channel's handler: counts the message for its role, counts a time past int64 as
    undecodable (MCAP times are uint64; past int64 they are damage, not a time) and one
    earlier than its topic's previous message as out of order, then hands it on: to
    ``fn(t, pt, payload)`` one at a time, or with ``in_bulk`` given, a chunk's messages at
    once as a :class:`bulk.Batch` (:attr:`batch`, which :mod:`mcap_read` calls)."""

    def __init__(self, col: LogCollector, rec: dict, topic: str, fn, in_bulk=None):
        self.col, self.rec, self.topic, self.fn, self.in_bulk = col, rec, topic, fn, in_bulk
        self.batch = self._batch if in_bulk is not None else None

    def __call__(self, t, pt, data):
        col = self.col
        self.rec["messages"] += 1
        if t > MAX_TIME_NS:
            col.undecodable[self.topic] += 1
            return
        last = col._last.get(self.topic)
        if last is not None and t < last:
            col.out_of_order[self.topic] += 1
        col._last[self.topic] = t
        self.fn(t, pt, data)

    def _batch(self, b: bulk.Batch) -> None:
        col, topic = self.col, self.topic
        self.rec["messages"] += b.size
        late = b.log_time > MAX_TIME_NS
        if late.any():
            col.undecodable[topic] += int(np.count_nonzero(late))
            b = b.take(~late)
            if not b.size:
                return
        t = b.log_time.astype(np.int64)
        last = col._last.get(topic)
        later = int(np.count_nonzero(t[1:] < t[:-1])) + int(last is not None and t[0] < last)
        if later:
            col.out_of_order[topic] += later
        col._last[topic] = int(t[-1])
        self.in_bulk(b._replace(log_time=t))


class LogCollector:
    """Collects the configured streams of one log (see the module docstring)."""

    def __init__(self, cfg: Config, domain: Domain, executor=None, jobs: int = 1):
        self.cfg = cfg
        self.domain = domain
        t = cfg.topics
        self.roles = {t.sound: "sound", t.audio: "audio", t.audio_info: "audio_info",
                      t.range: "range", t.scan: "scan", t.ground_truth: "ground_truth",
                      t.tf_static: "tf_static"}
        self.roles.pop("", None)
        self.sound_t, self.sound_v = array("q"), array("d")
        self.audio_t, self.audio_v = array("q"), array("d")
        self.audio_full = array("q")  # each typed chunk's samples at full scale (sound_health)
        # ros-drivers' raw chunks: (time, stamped, bytes, mean square, samples at full scale)
        self.raw_audio: list[tuple[int, bool, int, float, int]] = []
        self.audio_infos: list[dict] = []
        self.range_t, self.range_xy = array("q"), array("d")
        self.scan_t, self.scan_xy = array("q"), array("d")
        self.gt: dict[int, dict] = {}
        self.used: dict[str, dict] = {}  # role -> {"topic", "type", "messages"}
        self.skipped: list[dict] = []  # channels on configured topics that were not used
        self.undecodable: Counter = Counter()
        self.out_of_order: Counter = Counter()
        self.audio_kind = ""  # "typed" (mgonzs13) or "raw" (ros-drivers)
        self._last: dict[str, int] = {}
        self.scan_frame = array("q")  # the frame (a frames.FrameIds index) of each scan sighting
        self.scans = ScanSightings(cfg, domain, self.scan_t, self.scan_xy, executor, jobs,
                                   self.scan_frame)
        self.frames = SensorFrames(cfg)  # the range topics' frames and stamps, and /tf_static
        self.notes: list[str] = []

    # -- channel selection ------------------------------------------------------------
    def on_channel(self, ch, schema):
        """The handler for a channel's messages, or None (the channel is skipped; when it is on
        a configured topic, with the reason recorded)."""
        role = self.roles.get(ch.topic)
        if role is None:
            return None
        full = schema.name if schema is not None else "(no schema)"
        if role == "ground_truth":
            if ch.message_encoding != "json":
                return self._skip(ch, full,
                                  f"message encoding {ch.message_encoding!r}, expected json")
            return self._counted(role, ch.topic, full, self._on_gt)
        if ch.message_encoding != "cdr":
            return self._skip(ch, full, f"message encoding {ch.message_encoding!r} is not cdr")
        tname = ros2.normalise_type(schema.name) if schema is not None else ""
        expected = EXPECTED_TYPES[role]
        if tname not in expected:
            return self._skip(ch, full, f"type {full}, expected {' or '.join(sorted(expected))}")
        mt, why_not = _message_type(schema, tname)
        if mt is None:
            return self._skip(ch, full, why_not)
        if role == "sound":
            return self._sound_channel(ch, full, tname, mt)
        if role == "tf_static":
            topic = ch.topic
            return self._counted(role, topic, full, self.frames.tf_static_handler(
                mt, lambda: self.undecodable.update([topic])))
        return self._sensor_channel(role, ch, full, tname, mt)

    def _skip(self, ch, type_name: str, reason: str) -> None:
        self.skipped.append({"topic": ch.topic, "type": type_name,
                             "encoding": ch.message_encoding, "reason": reason})

    def _sound_channel(self, ch, full: str, tname: str, mt):
        if mt.field_names() != ["data"]:
            return self._skip(ch, full, f"definition of {full} has fields {mt.field_names()}, "
                              "expected 'data'")
        code, topic = SOUND_TYPES[tname], ch.topic
        return self._counted("sound", topic, full, self._sound_handler(mt, code, topic),
                             lambda b: self._on_sound_batch(mt, code, topic, b))

    def _sensor_channel(self, role: str, ch, full: str, tname: str, mt):
        """Range, scan, audio and audio info channels: the fast decoders where the layout is
        ours (in bulk, a chunk at a time), the generic one otherwise."""
        topic = ch.topic
        ruled_out = self._range_source_rules_out(role)
        if ruled_out:
            return self._skip(ch, full, ruled_out)
        if role == "scan" and ros2.same_layout(mt, ros2.LASER_SCAN):
            return self._counted(role, topic, full,
                                 lambda t, pt, data: self._on_scan_fast(topic, t, data),
                                 lambda b: self._on_scan_batch(topic, b))
        if (role == "audio" and tname == "audio_common_msgs/AudioStamped"
                and ros2.same_layout(mt, ros2.AUDIO_STAMPED)):
            return self._counted(role, topic, full,
                                 lambda t, pt, data: self._on_audio_fast(topic, t, data),
                                 lambda b: self._on_audio_batch(topic, b))
        handler = {"range": self._on_point, "scan": self._on_scan, "audio": self._on_audio,
                   "audio_info": self._on_audio_info}[role]
        return self._counted(role, topic, full, lambda t, pt, data: handler(mt, topic, t, data))

    def _range_source_rules_out(self, role: str) -> str:
        """Why ``ingest.range_source`` rules a sightings or scan channel out ("" if it does
        not). A sightings channel under ``auto`` also switches scan extraction off."""
        source = self.cfg.ingest.range_source
        if role == "range":
            self.scans.disabled = source == "auto" or self.scans.disabled
        if (role == "scan" and source in ("none", "sightings")
                or role == "range" and source in ("none", "scan")):
            return f"ingest.range_source is {source}"
        return ""

    def _counted(self, role, topic, type_name, fn, in_bulk=None) -> _Counted:
        rec = self.used.setdefault(role, {"topic": topic, "type": type_name, "messages": 0})
        return _Counted(self, rec, topic, fn, in_bulk)

    # -- handlers ---------------------------------------------------------------------
    def _sound_handler(self, mt, code, topic):
        size = struct.calcsize(code)
        unpack = struct.Struct(code).unpack_from
        st, sv = self.sound_t, self.sound_v

        def h(t, pt, data):
            if len(data) >= 4 + size and data[0] == 0 and data[1] == 1:
                (v,) = unpack(data, 4)
            else:
                try:
                    v = float(mt.decode(bytes(data))["data"])
                except ros2.DecodeError:
                    self.undecodable[topic] += 1
                    return
            st.append(t)
            sv.append(v)

        return h

    def _decode(self, mt, topic, data):
        try:
            return mt.decode(bytes(data))
        except ros2.DecodeError:
            self.undecodable[topic] += 1
            return None

    def _on_gt(self, t, pt, data):
        try:
            rec = json.loads(bytes(data))
            epoch = rec["epoch"]
            if isinstance(epoch, bool) or not isinstance(epoch, int) or not 0 <= epoch <= MAX_EPOCH:
                raise ValueError(f"epoch {epoch!r} is not an epoch number")
            self.gt[epoch] = {
                "t_start": _finite_float(rec["t_start"]) if "t_start" in rec else None,
                "state": int(rec["state"]["index"]), "state_name": rec["state"].get("name"),
                "action": int(rec["action"]["index"]),
                "next_state": int(rec["next_state"]["index"]),
                "log_time": int(t),
            }
        except (ValueError, KeyError, TypeError, AttributeError, OverflowError):
            self.undecodable[self.cfg.topics.ground_truth] += 1

    def _on_point(self, mt, topic, t, data):
        msg = self._decode(mt, topic, data)
        if msg is None:
            return
        stamp = ros2.stamp_ns(msg)
        header = msg.get("header") if isinstance(msg.get("header"), dict) else {}
        self.range_t.append(stamp if stamp is not None else t)
        self.range_xy.append(float(msg["point"]["x"]))
        self.range_xy.append(float(msg["point"]["y"]))
        self.frames.point(str(header.get("frame_id", "")), float(msg["point"].get("z", 0.0)),
                          stamp, t)

    def _on_scan(self, mt, topic, t, data):
        if self.scans.disabled:
            return
        msg = self._decode(mt, topic, data)
        if msg is None:
            return
        stamp = ros2.stamp_ns(msg)
        header = msg.get("header") if isinstance(msg.get("header"), dict) else {}
        frame = self.frames.scan(str(header.get("frame_id", "")), stamp, t)
        self.scans.add(stamp if stamp is not None else t, msg, frame)

    def _on_scan_fast(self, topic, t, data):
        if self.scans.disabled:
            return
        try:
            f = ros2.decode_laser_scan_fields(data)
            name = frame_id_of(data)
        except ros2.DecodeError:
            self.undecodable[topic] += 1
            return
        stamp = f.stamp_ns
        frame = self.frames.scan(name, stamp if stamp > 0 else None, t)
        self.scans.add_raw(stamp if stamp > 0 else t, f.ranges, f.angle_min, f.angle_increment,
                           frame, f.range_max)

    def _on_audio_info(self, mt, topic, t, data):
        msg = self._decode(mt, topic, data)
        if msg is not None and not self.audio_infos:
            self.audio_infos.append(msg)

    def _audio_wanted(self) -> bool:
        src = self.cfg.ingest.sound_source
        return not (src == "intensity" or (src == "auto" and "sound" in self.used))

    def _on_audio_fast(self, topic, t, data):
        if not self._audio_wanted():
            return
        try:
            stamp, name, x, channels, rate = ros2.decode_audio_stamped_fast(data)
        except ros2.DecodeError:
            self.undecodable[topic] += 1
            return
        if not x.size:
            self.notes.append("empty audio chunk")
            return
        self.audio_kind = "typed"
        if name == "uint8_data":
            xf = (x.astype(np.float64) - 128.0) / 128.0
        else:
            xf = x.astype(np.float64) / dict(TYPED_AUDIO)[name]
        self._add_chunk(stamp if stamp > 0 else None, t, xf, max(channels, 1),
                        rate or self.cfg.sound.audio_rate_hz,
                        sound_health.full_scale_count(xf, name))

    def _add_chunk(self, stamp, t, x, channels, rate, full: int):
        dur = int(round(x.size / channels / rate * 1e9))
        centre = (stamp + dur // 2) if stamp is not None else (t - dur // 2)
        self.audio_t.append(centre)
        self.audio_v.append(self.cfg.sound.audio_reference * float(np.dot(x, x) / x.size))
        self.audio_full.append(full)

    # -- the same handlers for a chunk's messages at once (bitwise the same results) ---------
    def _count_undecodable(self, topic: str, ok: np.ndarray) -> None:
        bad = int(ok.size - np.count_nonzero(ok))
        if bad:
            self.undecodable[topic] += bad

    def _on_sound_batch(self, mt, code: str, topic: str, b: bulk.Batch) -> None:
        ok, values = bulk.float_payloads(b, code)
        if not ok.all():  # not little-endian or short: the generic decoder, one by one
            for i in np.flatnonzero(~ok).tolist():
                try:
                    values[i] = float(mt.decode(bytes(b.payload(i)))["data"])
                    ok[i] = True
                except ros2.DecodeError:
                    self.undecodable[topic] += 1
        _extend(self.sound_t, b.log_time[ok])
        _extend(self.sound_v, values[ok])

    def _on_scan_batch(self, topic: str, b: bulk.Batch) -> None:
        if self.scans.disabled:
            return
        d = bulk.laser_scans(b)
        self._count_undecodable(topic, d.ok)
        ok = d.ok
        t = np.where(d.stamp > 0, d.stamp, b.log_time)
        names, index = batch_frame_ids(b, ok)
        frame = self.frames.scans(names, index[ok], d.stamp[ok], b.log_time[ok])
        self.scans.add_batch(b.u8, t[ok], d.count[ok], d.at[ok], d.angle_min[ok],
                             d.angle_increment[ok], frame, d.range_max[ok])

    def _on_audio_batch(self, topic: str, b: bulk.Batch) -> None:
        if not self._audio_wanted():
            return
        d = bulk.audio_stamped(b)
        rate = np.where(d.rate != 0, d.rate, self.cfg.sound.audio_rate_hz)
        if np.any(d.ok & (rate <= 0)):  # no sample rate: one by one, as ever
            for i in range(b.size):
                self._on_audio_fast(topic, int(b.log_time[i]), b.payload(i))
            return
        self._count_undecodable(topic, d.ok)
        self.notes.extend(["empty audio chunk"] * int(np.count_nonzero(d.ok & (d.kind < 0))))
        good = np.flatnonzero(d.ok & (d.kind >= 0))
        if not good.size:
            return
        self.audio_kind = "typed"
        kind, count, at = d.kind[good], d.count[good], d.at[good]
        dur = np.rint(count / np.maximum(d.channels[good], 1) / rate[good] * 1e9).astype(np.int64)
        stamp = d.stamp[good]
        centre = np.where(stamp > 0, stamp + dur // 2, b.log_time[good] - dur // 2)
        ms, full = np.empty(good.size), np.empty(good.size, np.int64)
        key = kind * 2 ** 33 + count
        for k in np.unique(key).tolist():
            sel = np.flatnonzero(key == k)
            ms[sel], full[sel] = bulk.audio_levels(b.u8, k >> 33, k & (2 ** 33 - 1), at[sel])
        _extend(self.audio_t, centre)
        _extend(self.audio_v, self.cfg.sound.audio_reference * ms)
        _extend(self.audio_full, full)

    def _on_audio(self, mt, topic, t, data):
        if not self._audio_wanted():
            return  # the Float32 topic is there and preferred
        msg = self._decode(mt, topic, data)
        if msg is None:
            return
        stamp = ros2.stamp_ns(msg)
        typed = find_dict(msg, tuple(k for k, _ in TYPED_AUDIO) + ("uint8_data",))
        if typed is not None:
            self.audio_kind = "typed"
            info = find_dict(msg, ("rate", "sample_rate")) or {}
            rate = int(info.get("rate", info.get("sample_rate", 0)) or self.cfg.sound.audio_rate_hz)
            channels = max(int(info.get("channels", 1) or 1), 1)
            x, name = _typed_samples(typed)
            if x is None:
                self.notes.append("empty audio chunk")
                return
            self._add_chunk(stamp, t, x, channels, rate, sound_health.full_scale_count(x, name))
            return
        raw = find_dict(msg, ("data",))
        if raw is None or not isinstance(raw.get("data"), bytes):
            self.undecodable[topic] += 1
            return
        self.audio_kind = "raw"
        b = raw["data"]
        x = np.frombuffer(b[: len(b) // 2 * 2], dtype="<i2").astype(np.float64) / 32768.0
        ms = float(np.mean(x * x)) if x.size else float("nan")
        full = sound_health.full_scale_count(x, "int16_data")  # S16LE (raw_audio_streams checks)
        self.raw_audio.append((stamp if stamp is not None else t, stamp is not None, len(b), ms,
                               full))

    # -- results ----------------------------------------------------------------------
    def finish(self) -> None:
        self.scans.finish()

    def raw_audio_streams(self) -> tuple[np.ndarray, np.ndarray]:
        """ros-drivers' raw chunks as (times, intensities); raises ValueError (a user error)
        when the coding cannot be read as PCM."""
        topic = self.cfg.topics.audio
        if not self.audio_infos:
            raise ValueError(
                f"raw audio on {topic} is audio_common_msgs/AudioData (bytes) but there is no "
                f"AudioInfo on {self.cfg.topics.audio_info} to say how it is coded"
            )
        info = self.audio_infos[0]
        coding = str(info.get("coding_format", "")).lower()
        if coding not in RAW_CODINGS:
            raise ValueError(
                f"raw audio on {topic} is coded as {coding!r} (AudioInfo.coding_format); only "
                "uncompressed PCM (wave) can be read: record with coding_format wave"
            )
        fmt = str(info.get("sample_format", "S16LE")).upper()
        if fmt not in ("S16LE", ""):
            raise ValueError(f"raw audio on {topic} has sample_format {fmt!r}; only S16LE is "
                             "supported")
        rate = int(info.get("sample_rate", 0)) or self.cfg.sound.audio_rate_hz
        channels = max(int(info.get("channels", 1)), 1)
        times, vals = [], []
        for t, stamped, nbytes, ms, _ in self.raw_audio:
            dur = int(round(nbytes / 2 / channels / rate * 1e9))
            times.append(t + dur // 2 if stamped else t - dur // 2)
            vals.append(self.cfg.sound.audio_reference * ms)
        return np.asarray(times, dtype=np.int64), np.asarray(vals, dtype=np.float64)

    def audio_full_scale(self) -> np.ndarray:
        """Each audio chunk's samples at full scale ``(n,)`` int64, in the order of the audio
        stream :func:`stages.ingest` reads (ros-drivers' raw chunks when the audio is raw, as
        :meth:`raw_audio_streams` gives them; else the typed chunks)."""
        if self.audio_kind == "raw":
            return np.asarray([r[4] for r in self.raw_audio], dtype=np.int64)
        return np.frombuffer(self.audio_full, np.int64)
