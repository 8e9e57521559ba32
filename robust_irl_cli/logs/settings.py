"""Config sections of the sensor logs: ``sound``, ``range``, ``simulate``, ``topics``, ``ingest``.

They are fields of ``Config`` (``robust_irl_cli/config.py``); every key can be set from
the YAML file or with ``--set section.key=value``. This module imports only the schema
helpers, so ``config.py`` can import it without a cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..errors import ConfigError
from ..schema import spec


@dataclass(frozen=True)
class SoundConfig:
    """The microphone at the listener: intensity ``k / r^2`` plus additive Gaussian noise.

    The motion type of an epoch ``s -> s'`` picks the loudness: ``move`` when the
    positions differ, ``turn`` when only the heading differs, else ``stop``. The
    per-epoch fit uses ``k_move`` as its reference loudness (see
    ``sound.expected_fit_params`` for what other motions fit to).

    Coverage: each epoch has samples on a window of ``coverage * D`` seconds: at its
    start (``coverage_mode: start``) or at a uniformly random place inside the
    epoch (``random``), sampled every ``1 / sample_rate_hz`` seconds.
    """

    k_move: float = spec(1.0, help="loudness of a moving source (intensity at 1 m)", min_exclusive=0)
    k_turn: float = spec(0.6, help="loudness of a turning source", min_exclusive=0)
    k_stop: float = spec(0.3, help="loudness of a stationary source", min_exclusive=0)
    sample_rate_hz: float = spec(20.0, help="intensity samples per second", min_exclusive=0, max=100000)
    coverage: float = spec(
        0.5, help="fraction of each epoch that has samples", min_exclusive=0, max=1
    )
    coverage_mode: Literal["start", "random"] = spec(
        "start", help="where the sampled window sits in each epoch: its start, or a random place"
    )
    noise_std: float = spec(0.02, help="std of the additive Gaussian noise on intensity", min=0)
    raw_audio: bool = spec(
        False,
        help="simulate: also write raw int16 PCM audio chunks (audio_common_msgs/AudioStamped) "
        "whose mean square encodes the intensity",
    )
    audio_rate_hz: int = spec(16000, help="raw audio sample rate", min=1)
    audio_chunk: int = spec(512, help="raw audio samples per message", min=1)
    audio_reference: float = spec(
        4.0,
        help="intensity of a full-scale signal: intensity = audio_reference * mean((x/32768)^2). "
        "Raw audio cannot carry a negative reading; the simulator clips those to 0",
        min_exclusive=0,
    )
    likelihood: Literal["samples", "params"] = spec(
        "samples",
        help="learning's sound emission: exact Gaussian likelihood of the samples, or the "
        "paper's Gaussian in (a, b, c) space",
    )
    model_noise: float = spec(
        1e-3, help="params likelihood: std of the model noise Sigma_0 = model_noise^2 I (m^2)", min=0
    )


@dataclass(frozen=True)
class RangeConfig:
    """The range finder at the listener: sightings of the expert when it is in view.

    Simulated rule: at each sighting time the expert's continuous position ``p(t)``
    is seen iff the state whose cell it is in (``s`` for the first half of the epoch,
    ``s'`` for the second) is in view, with probability ``detect_prob``; the reported
    point is ``p(t)`` plus isotropic Gaussian noise of std ``noise_std``.
    With ``laser_scan: true`` the simulator writes raw ``sensor_msgs/LaserScan`` (walls
    plus the expert's round body) instead, and ingest extracts sightings from them
    (background subtraction, clustering: the ``scan_*`` keys).
    """

    enabled: bool = spec(True, help="simulate the range finder at all")
    rate_hz: float = spec(5.0, help="sightings (or scans) per second", min_exclusive=0, max=10000)
    noise_std: float = spec(0.05, help="position noise std of a sighting in metres", min=0)
    detect_prob: float = spec(0.9, help="probability that an in-view expert is sighted", min=0, max=1)
    unseen: Literal["none", "negative"] = spec(
        "none", help="learning: an unseen epoch carries no information, or negative information"
    )
    laser_scan: bool = spec(False, help="simulate raw LaserScan messages instead of sightings")
    scan_beams: int = spec(360, help="beams per scan", min=2)
    scan_fov_deg: float = spec(360.0, help="scan field of view in degrees", min_exclusive=0, max=360)
    scan_yaw_deg: float = spec(0.0, help="direction of the scan's centre beam (0 = east)")
    scan_range_min: float = spec(0.05, help="shortest valid range in metres", min=0)
    scan_range_max: float = spec(
        5.0, help="longest valid range in metres (keep it at domain.patrol.view_range so that the "
        "scanner sees what the learner's field of view says)", min_exclusive=0,
    )
    scan_noise_std: float = spec(0.005, help="std of the Gaussian noise on each beam's range", min=0)
    body_radius: float = spec(0.2, help="radius of the expert's body seen by the scanner (m)", min_exclusive=0)
    scan_min_gap: float = spec(
        0.3, help="ingest: a beam at least this much shorter than the background is foreground (m)",
        min_exclusive=0,
    )
    scan_min_beams: int = spec(2, help="ingest: fewest foreground beams that make a sighting", min=1)
    scan_cluster_gap: float = spec(
        0.3, help="ingest: largest gap between neighbouring foreground points of one cluster (m)",
        min_exclusive=0,
    )
    background_scans: int = spec(
        300, help="ingest: the background is estimated from the first this many scans", min=1
    )

    def check(self, path: str) -> None:
        p = f"{path}." if path else ""
        if self.scan_range_min >= self.scan_range_max:
            raise ConfigError(f"{p}scan_range_min: must be < scan_range_max")


@dataclass(frozen=True)
class SimulateConfig:
    """``rirl simulate``: the expert's run. Time starts at ``start_time`` (a fixed
    origin, never the wall clock) and epoch ``i`` spans ``[t_i, t_i + epoch_seconds)``."""

    epochs: int = spec(400, help="decision epochs in the run", min=1)
    epoch_seconds: float = spec(2.0, help="duration D of a decision epoch in seconds", min_exclusive=0)
    policy: Literal["optimal", "soft"] = spec(
        "optimal",
        help="optimal: greedy in Q* under the true reward; soft: pi(a|s) ~ exp(Q*(s,a)/temperature)",
    )
    temperature: float = spec(0.5, help="soft policy temperature", min_exclusive=0)
    start_state: str = spec("", help="first state's name; empty: drawn from the start distribution")
    seed: int = spec(0, help="default seed (--seed overrides)", min=0)
    start_time: float = spec(
        1_700_000_000.0, help="log time of epoch 0 in seconds since the Unix epoch", min=0
    )
    frame_id: str = spec("map", help="frame_id of the ROS messages")


@dataclass(frozen=True)
class TopicsConfig:
    """Topic names; the defaults match the simulator. Ingest reads each topic only if
    its message type is one it understands (checked against the log's schema)."""

    sound: str = spec("/rirl/sound_intensity", help="std_msgs/msg/Float32 intensity samples")
    audio: str = spec("/rirl/audio", help="raw audio: audio_common_msgs AudioStamped or AudioData(Stamped)")
    audio_info: str = spec(
        "/rirl/audio_info", help="audio_common_msgs/msg/AudioInfo for ros-drivers' raw AudioData"
    )
    range: str = spec("/rirl/range_sighting", help="geometry_msgs/msg/PointStamped sightings")
    scan: str = spec("/scan", help="sensor_msgs/msg/LaserScan")
    ground_truth: str = spec("/rirl/ground_truth", help="JSON ground truth, one message per epoch")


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
