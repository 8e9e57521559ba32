"""CDR encoders and decoders: our encoders against mcap-ros2-support's decoder, our generic
decoder against the fast paths, definitions that differ only in layout-neutral ways."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from robust_irl_cli.logs import ros2

stamps = st.integers(min_value=1, max_value=2**31 * 10**9 - 1)
frames = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=12)
finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def _theirs(type_name: str):
    schema = Schema(id=1, name=type_name, encoding="ros2msg",
                    data=ros2.DEFINITIONS[type_name].encode())
    return DecoderFactory().decoder_for("cdr", schema)


def _mine(type_name: str):
    return ros2.MessageType.from_definition(type_name, ros2.DEFINITIONS[type_name])


@settings(max_examples=60, deadline=None)
@given(stamps, frames, st.floats(allow_nan=False), st.floats(allow_nan=False),
       st.floats(allow_nan=False))
def test_point_stamped(stamp, frame, x, y, z):
    data = ros2.encode_point_stamped(stamp, frame, x, y, z)
    m = _mine(ros2.POINT_STAMPED).decode(data)
    t = _theirs(ros2.POINT_STAMPED)(data)
    assert (m["point"]["x"], m["point"]["y"], m["point"]["z"]) == (x, y, z) \
        == (t.point.x, t.point.y, t.point.z)
    assert m["header"]["frame_id"] == frame == t.header.frame_id
    assert ros2.stamp_ns(m) == stamp


# a scan's angles in radians, small enough that angle_min + increment stays a float32
angles32 = st.floats(-2.0**100, 2.0**100, width=32, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(stamps, frames, st.lists(st.one_of(finite32, st.just(float("inf"))), max_size=50), angles32,
       angles32)
def test_laser_scan_and_fast_path(stamp, frame, ranges, angle_min, inc):
    r = np.asarray(ranges, dtype=np.float32)
    data = ros2.encode_laser_scan(stamp, frame, angle_min, angle_min + inc, inc, 0.001, 0.03, 0.05,
                                  10.0, r)
    m = _mine(ros2.LASER_SCAN).decode(data)
    t = _theirs(ros2.LASER_SCAN)(data)
    assert np.array_equal(m["ranges"], r) and np.array_equal(np.asarray(t.ranges, np.float32), r)
    assert m["intensities"].size == 0 and m["header"]["frame_id"] == t.header.frame_id == frame
    fs, fmin, finc, fr = ros2.decode_laser_scan_fast(data)
    assert fs == stamp and np.array_equal(fr, r)
    assert fmin == m["angle_min"] and finc == m["angle_increment"] == t.angle_increment


@settings(max_examples=60, deadline=None)
@given(stamps, frames, st.lists(st.integers(-32768, 32767), max_size=600), st.integers(1, 48000))
def test_audio_stamped_and_fast_path(stamp, frame, pcm, rate):
    x = np.asarray(pcm, dtype=np.int16)
    data = ros2.encode_audio_stamped(stamp, frame, x, rate)
    m = _mine(ros2.AUDIO_STAMPED).decode(data)
    t = _theirs(ros2.AUDIO_STAMPED)(data)
    assert np.array_equal(m["audio"]["audio_data"]["int16_data"], x)
    assert list(t.audio.audio_data.int16_data) == pcm and t.audio.info.rate == rate
    fs, name, samples, channels, frate = ros2.decode_audio_stamped_fast(data)
    assert fs == stamp and frate == rate and channels == 1
    if pcm:
        assert name == "int16_data" and np.array_equal(samples, x)
    else:
        assert name == "" and samples.size == 0


def test_audio_info_and_data():
    info = ros2.encode_audio_info(2, 44100, "S16LE", 1411200, "wave")
    m = _mine(ros2.AUDIO_INFO).decode(info)
    t = _theirs(ros2.AUDIO_INFO)(info)
    assert m == {"channels": 2, "sample_rate": 44100, "sample_format": "S16LE", "bitrate": 1411200,
                 "coding_format": "wave"}
    assert (t.channels, t.sample_rate, t.coding_format) == (2, 44100, "wave")
    raw = ros2.encode_audio_data(b"\x01\x02\x03")
    assert _mine(ros2.AUDIO_DATA).decode(raw) == {"data": b"\x01\x02\x03"}


def test_big_endian_payloads_decode():
    mt = ros2.MessageType.from_definition("pkg/msg/T", "int16 a\nfloat64 b\nstring s\nint32[] v\n")
    import struct

    body = (struct.pack(">h", -3) + b"\0" * 6 + struct.pack(">d", 2.5) + struct.pack(">I", 3)
            + b"hi\0")
    body += b"\0" * ((-len(body)) % 4) + struct.pack(">I", 2) + struct.pack(">ii", 7, -8)
    m = mt.decode(b"\x00\x00\x00\x00" + body)
    assert m["a"] == -3 and m["b"] == 2.5 and m["s"] == "hi" and list(m["v"]) == [7, -8]


def test_layout_check_and_refusals():
    mine = _mine(ros2.LASER_SCAN)
    assert ros2.same_layout(mine, ros2.LASER_SCAN)
    commented = "# a comment\n" + ros2.DEFINITIONS[ros2.LASER_SCAN].replace("float32[] ranges",
                                                                            "float32[] ranges  # m")
    assert ros2.same_layout(ros2.MessageType.from_definition(ros2.LASER_SCAN, commented),
                            ros2.LASER_SCAN)
    renamed = ros2.DEFINITIONS[ros2.LASER_SCAN].replace("float32 angle_min", "float32 angle_start")
    assert not ros2.same_layout(ros2.MessageType.from_definition(ros2.LASER_SCAN, renamed),
                                ros2.LASER_SCAN)
    with pytest.raises(ros2.UnsupportedType):
        ros2.MessageType.from_definition("example_interfaces/srv/AddTwoInts_Event",
                                         "int64 a\n---\nint64 sum\n")
    with pytest.raises(ros2.UnsupportedType):
        ros2.MessageType.from_definition("pkg/msg/W", "wstring w\n")
    with pytest.raises(ros2.UnsupportedType, match="does not include"):
        ros2.MessageType.from_definition("pkg/msg/N", "other_pkg/Missing m\n")
    with pytest.raises(ros2.DecodeError):
        _mine(ros2.POINT_STAMPED).decode(b"\x00\x01\x00\x00\x05")
