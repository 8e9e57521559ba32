"""The sensor config sections: ``sound`` (the microphone) and ``range`` (the range finder)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..errors import ConfigError
from .schema import spec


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

    k_move: float = spec(
        1.0, help="loudness of a moving source (intensity at 1 m)", min_exclusive=0
    )
    k_turn: float = spec(0.6, help="loudness of a turning source", min_exclusive=0)
    k_stop: float = spec(0.3, help="loudness of a stationary source", min_exclusive=0)
    sample_rate_hz: float = spec(
        20.0, help="intensity samples per second", min_exclusive=0, max=100000
    )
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
        1e-3, help="params likelihood: std of the model noise Sigma_0 = model_noise^2 I (m^2)",
        min=0,
    )
    calibrate: bool = spec(
        False, help="learn: estimate k_move, k_turn, k_stop and the noise std with the reward "
        "(closed-form EM steps alternating with the reward's fit; needs the samples likelihood "
        "and the exact E-step); the configured gains are then only the start, and the "
        "baselines use the calibrated ones",
    )
    calibrate_tol: float = spec(
        1e-4, help="calibration stops when no gain nor the noise std changes by more than "
        "this (relative) in a step", min_exclusive=0,
    )
    calibrate_max_rounds: int = spec(50, help="calibration: gain steps at most", min=1)
    model: Literal["ideal", "room"] = spec(
        "ideal", help="learning's sound model: ideal (k / r^2 plus additive noise, the "
        "paper's) or room (power in a real room: a floor, a reverberant share, a distance "
        "exponent, walls on the line of sight and each epoch's model error, all learned with "
        "the reward; implies calibrate). Use room for a real robot's or a room simulator's log",
    )
    noise_law: Literal["auto", "power", "additive"] = spec(
        "auto", help="room model: power (log-normal: a mean square, its spread grows with its "
        "level) or additive (Gaussian of fixed std); auto: power unless some samples are "
        "non-positive, which no power can be",
    )
    exponent: float | None = spec(
        None, help="room model: the distance exponent (2 in free field); empty: learned "
        "in [1, 3]", min=1, max=3,
    )
    wall_transmission: float | None = spec(
        None, help="room model: the direct sound's power share that passes one wall of the map; "
        "empty: learned (where walls lie between a path and the listener)", min_exclusive=0,
        max=1,
    )
    outliers: float | None = spec(
        None, help="room model: the share of epochs whose sound no motion explains (a robot "
        "starting from rest, a door, a voice), read by a background model that knows no "
        "motion so that one such epoch cannot veto the patroller's true motion; empty (null): "
        "learned in [1e-4, 0.5]; a share: fixed; 0: off, every epoch the room model's (the "
        "README's \"Sensors in a real room\" measures both)", min=0, max=0.5,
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
    detect_prob: float = spec(
        0.9, help="probability that an in-view expert is sighted", min=0, max=1
    )
    unseen: Literal["none", "negative"] = spec(
        "none", help="learning: an unseen epoch carries no information, or negative information"
    )
    extent: Literal["cell", "point"] = spec(
        "cell", help="learning: a sighting's likelihood integrates the expert's position over a "
        "cell-sized square around its path (cell: a robot that is never on a cell centre; "
        "noise_std is then the sensor's own noise), or takes it at the point on the path "
        "between cell centres (point: the paper's, where noise_std must also cover the "
        "discretisation)"
    )
    laser_scan: bool = spec(False, help="simulate raw LaserScan messages instead of sightings")
    scan_beams: int = spec(360, help="beams per scan", min=2)
    scan_fov_deg: float = spec(
        360.0, help="scan field of view in degrees", min_exclusive=0, max=360
    )
    scan_yaw_deg: float = spec(
        0.0, help="direction of the scan's centre beam (0 = east) of a LaserScan in the map frame, "
        "taken from a scanner at the listener; a scan in its own frame is placed by /tf_static "
        "or frames.static instead (docs/frames.md)"
    )
    scan_range_min: float = spec(0.05, help="shortest valid range in metres", min=0)
    scan_range_max: float = spec(
        5.0, help="longest valid range in metres (keep it at domain.patrol.view_range so that the "
        "scanner sees what the learner's field of view says)", min_exclusive=0,
    )
    scan_noise_std: float = spec(
        0.005, help="std of the Gaussian noise on each beam's range", min=0
    )
    body_radius: float = spec(
        0.2, help="radius of the expert's body seen by the scanner (m)", min_exclusive=0
    )
    scan_min_gap: float = spec(
        0.3, help="ingest: a beam at least this much shorter than the background is foreground (m)",
        min_exclusive=0,
    )
    scan_min_beams: int = spec(
        2, help="ingest: fewest foreground beams that make a sighting", min=1
    )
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
