"""The log config sections: ``simulate`` (the expert's run), ``topics`` (topic names) and
``ingest`` (epochs, windows, sources)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .schema import spec


@dataclass(frozen=True)
class SimulateConfig:
    """``rirl simulate``: the expert's run. Time starts at ``start_time`` (a fixed
    origin, never the wall clock) and epoch ``i`` spans ``[t_i, t_i + epoch_seconds)``."""

    epochs: int = spec(400, help="decision epochs in the run", min=1)
    epoch_seconds: float = spec(
        2.0, help="duration D of a decision epoch in seconds", min_exclusive=0
    )
    policy: Literal["optimal", "soft"] = spec(
        "optimal",
        help="optimal: greedy in Q* under the true reward; "
        "soft: pi(a|s) ~ exp(Q*(s,a)/temperature)",
    )
    temperature: float = spec(0.5, help="soft policy temperature", min_exclusive=0)
    start_state: str = spec("", help="first state's name; empty: drawn from the start distribution")
    seed: int = spec(0, help="default seed (--seed overrides)", min=0)
    start_time: float = spec(
        1_700_000_000.0, help="log time of epoch 0 in seconds since the Unix epoch", min=0
    )
    frame_id: str = spec("map", help="frame_id of the ROS messages")
    sensor_frames: bool = spec(
        False, help="write the LaserScan and the sightings in the range finder's own frame "
        "(sensor_frame), placed by /tf_static (frame_id -> base_link -> sensor_frame); false: "
        "in frame_id",
    )
    sensor_frame: str = spec("base_laser", help="sensor_frames: the range finder's frame")
    sensor_mount: tuple[float, float, float, float] = spec(
        (0.2, 0.1, 0.35, 90.0), help="sensor_frames: the range finder's pose on base_link: x, "
        "y, z (metres), yaw (degrees); base_link is placed so that the range finder sits at the "
        "listener facing range.scan_yaw_deg",
    )


@dataclass(frozen=True)
class TopicsConfig:
    """Topic names; the defaults match the simulator. Ingest reads each topic only if
    its message type is one it understands (checked against the log's schema)."""

    sound: str = spec("/rirl/sound_intensity", help="std_msgs/msg/Float32 intensity samples")
    audio: str = spec(
        "/rirl/audio", help="raw audio: audio_common_msgs AudioStamped or AudioData(Stamped)"
    )
    audio_info: str = spec(
        "/rirl/audio_info", help="audio_common_msgs/msg/AudioInfo for ros-drivers' raw AudioData"
    )
    range: str = spec("/rirl/range_sighting", help="geometry_msgs/msg/PointStamped sightings")
    scan: str = spec("/scan", help="sensor_msgs/msg/LaserScan")
    ground_truth: str = spec("/rirl/ground_truth", help="JSON ground truth, one message per epoch")
    tf_static: str = spec(
        "/tf_static", help="tf2_msgs/msg/TFMessage static transforms (latched): sensor frames' "
        "poses (see frames)"
    )
    tf: str = spec(
        "/tf", help="tf2_msgs/msg/TFMessage moving transforms: read only to say why a frame "
        "that needs them is refused"
    )


@dataclass(frozen=True)
class IngestConfig:
    """``rirl ingest``: cutting the run into epochs and windows, and what to read.

    Epoch 0 starts at: the ground truth's first epoch if the log has one, else the
    earliest message of the sensor topics used (``start: auto``); ``start_time``
    (seconds) overrides both. Epoch ``i`` covers ``[t0 + i D, t0 + (i+1) D)``.
    """

    epoch_seconds: float | None = spec(
        None, help="epoch duration D in seconds; empty: the log's own (a simulated log records it "
        "in its rirl metadata), else simulate.epoch_seconds", min_exclusive=0
    )
    window: int = spec(40, help="epochs per learning window (H)", min=1)
    start: Literal["auto", "ground_truth", "first_message"] = spec(
        "auto", help="where epoch 0 starts (see above)"
    )
    start_time: float | None = spec(None, help="epoch 0's start in seconds (overrides start)")
    min_samples: int = spec(8, help="fewest sound samples an epoch needs for a fit", min=4)
    sound_source: Literal["auto", "intensity", "audio"] = spec(
        "auto", help="auto: the Float32 intensity topic if the log has it, else raw audio"
    )
    range_source: Literal["auto", "sightings", "scan", "none"] = spec(
        "auto", help="auto: PointStamped sightings if present, else LaserScan, else none"
    )
    check_clock: bool = spec(
        True, help="compare how well the sound fits the epoch grid (start, epoch_seconds) with "
        "nearby starts and lengths, and warn with the --set of one that fits clearly better "
        "(docs/clock.md)"
    )
    stamp_tolerance: float | None = spec(
        None, help="seconds: sightings and scans whose header.stamp is farther than this from "
        "their log time are counted and warned about (still used, by header.stamp); empty: one "
        "epoch", min_exclusive=0,
    )
