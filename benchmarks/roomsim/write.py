"""Writing a rendered patrol as a robot's recorder would, and the truth beside it.

The MCAP (ROS 2 profile, CDR with ``ros2msg`` schemas, written with rirl's own encoders in
``robust_irl_cli.logs``) holds what the learner's robot publishes, and nothing of the
truth:

* ``/map`` ``nav_msgs/msg/OccupancyGrid`` (latched, at the start): the floor's map;
* ``/tf_static`` ``tf2_msgs/msg/TFMessage``: ``map -> base_link -> base_laser``, the
  learner's robot standing at its hiding spot with its lidar 25 cm up;
* ``/scan`` ``sensor_msgs/msg/LaserScan`` in ``base_laser``: the lidar's ranges of the walls
  and the patroller's round body, with range noise, millimetre quantisation, dropouts
  (``inf``), ``range_max``;
* raw audio (``--variant audio``): ``/audio/audio`` ``audio_common_msgs/msg/AudioDataStamped``
  (ros-drivers' audio_capture: S16LE bytes, stamped at the chunk's first sample, logged at its
  end) and ``/audio/audio_info`` ``AudioInfo``; or a sound level (``--variant intensity``):
  ``/sound_level`` ``std_msgs/msg/Float32``, each chunk's mean square of the same samples
  (``x / 32768``), logged at the chunk's end, as a sound-level node would publish.

Beside it: ``<base>.truth.json`` (the scene, seed, per-epoch states, actions, cells and
motions, the domain config, the measured RT60, the floor) and ``<base>.truth.npz`` (the
patroller's continuous poses with times, each chunk's source position, speeds, mean square
and the ambient's), and ``<log>.yaml``, the rirl config a user would write for the log.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import yaml

from robust_irl_cli.domains import Domain, motion_kinds
from robust_irl_cli.domains.base import Motion
from robust_irl_cli.logs import occupancy, ros2, tf
from robust_irl_cli.logs.scan_sim import ScanSetup
from robust_irl_cli.settings import config_from_mapping

from .render import NS, Audio, Drive, Scene

T0_NS = 1_700_000_000 * NS  # the log's first message (a fixed origin, not the wall clock)
LIDAR = {"rate_hz": 5.0, "beams": 360, "range_min": 0.12, "range_max": 5.0, "noise_std": 0.01,
         "dropout": 0.01, "yaw_deg": 180.0, "mount": [0.0, 0.0, 0.25, 0.0]}
TOPICS = {"audio": "/audio/audio", "audio_info": "/audio/audio_info", "sound": "/sound_level",
          "scan": "/scan", "tf_static": "/tf_static"}
SENSOR_FRAME = "base_laser"
MIC_FRAME = "mic_link"


class Channels:
    """An MCAP writer's channels by topic, with per-channel sequence numbers."""

    def __init__(self, writer):
        self.writer, self.ids, self.seq = writer, {}, {}

    def add(self, topic: str, type_name: str, definition: str | None = None,
            qos: str = "") -> None:
        sid = self.writer.register_schema(
            type_name, "ros2msg", (definition or ros2.DEFINITIONS[type_name]).encode())
        meta = {"offered_qos_profiles": qos} if qos else {}
        self.ids[topic] = self.writer.register_channel(topic, "cdr", sid, meta)
        self.seq[topic] = 0

    def write(self, topic: str, log_time: int, data: bytes) -> None:
        self.writer.add_message(self.ids[topic], log_time, data, log_time,
                                sequence=self.seq[topic])
        self.seq[topic] += 1


def lidar_config(domain_section: dict, lidar: dict | None = None):
    """The rirl config of the lidar's geometry (for ScanSetup and the /tf_static chain) in
    the domain ``domain_section``."""
    li = {**LIDAR, **(lidar or {})}
    return config_from_mapping({
        "domain": domain_section,
        "range": {"laser_scan": True, "rate_hz": li["rate_hz"], "scan_beams": li["beams"],
                  "scan_range_min": li["range_min"], "scan_range_max": li["range_max"],
                  "scan_noise_std": 0.0, "scan_yaw_deg": li["yaw_deg"], "body_radius": 0.18},
        "simulate": {"sensor_frames": True, "sensor_frame": SENSOR_FRAME,
                     "sensor_mount": li["mount"], "frame_id": "map"},
    }), li


def encode_audio_data_stamped(stamp_ns: int, frame_id: str, pcm_bytes: bytes) -> bytes:
    """ros-drivers' ``AudioDataStamped``: a header and ``AudioData`` (``uint8[] data``)."""
    buf = bytearray(ros2._header_bytes(stamp_ns, frame_id))
    ros2._pad(buf, 4)
    return bytes(buf) + struct.pack("<I", len(pcm_bytes)) + pcm_bytes


def scan_messages(scene: Scene, domain: Domain, run: Drive, rng: np.random.Generator,
                  lidar: dict | None = None):
    """``(log_time, payload)`` of every LaserScan: the patroller's body where the drive puts
    it at the scan's time, range noise, 1 mm quantisation, dropouts."""
    cfg, li = lidar_config(scene.domain_section, lidar)
    setup = ScanSetup(domain, cfg)
    period = 1.0 / li["rate_hz"]
    times = np.arange(0.0, run.t[-1], period)
    xy, _, _ = run.at(times)
    for t, (x, y) in zip(times, xy):
        r = setup.ranges(float(x), float(y)).astype(np.float64)
        fin = np.isfinite(r)
        r[fin] = np.round(r[fin] + rng.normal(0.0, li["noise_std"], int(fin.sum())), 3)
        r[(r > li["range_max"]) | (rng.random(r.size) < li["dropout"])] = np.inf
        r[r < li["range_min"]] = np.inf
        stamp = T0_NS + int(round(t * NS))
        yield stamp, ros2.encode_laser_scan(
            stamp, SENSOR_FRAME, setup.angle_min, setup.angle_max, setup.inc, period / setup.n,
            period, li["range_min"], li["range_max"], r.astype(np.float32))


def sound_messages(audio: Audio, variant: str):
    """``(topic, log_time, payload)`` of the raw audio chunks or the sound levels."""
    chunk_ns = int(round(audio.chunk * NS / audio.rate))
    pcm = audio.pcm.astype("<i2")
    for k in range(len(audio.ms)):
        start = T0_NS + k * chunk_ns
        if variant == "audio":
            data = pcm[k * audio.chunk:(k + 1) * audio.chunk].tobytes()
            yield TOPICS["audio"], start + chunk_ns, encode_audio_data_stamped(start, MIC_FRAME,
                                                                               data)
        else:
            yield TOPICS["sound"], start + chunk_ns, ros2.encode_float32(float(audio.ms[k]))


def write_mcap(path: Path, scene: Scene, domain: Domain, run: Drive, audio: Audio, variant: str,
               rng_lidar: np.random.Generator) -> dict[str, int]:
    """Write the log (see the module); returns the message count per topic."""
    import mcap
    from mcap.writer import CompressionType, Writer

    cfg, _ = lidar_config(scene.domain_section)
    msgs = [(t, 1, TOPICS["scan"], d) for t, d in scan_messages(scene, domain, run, rng_lidar)]
    msgs += [(t, 2, topic, d) for topic, t, d in sound_messages(audio, variant)]
    msgs.sort(key=lambda m: (m[0], m[1]))
    tmp = path.with_name(f".{path.name}.part")
    with open(tmp, "wb") as fh:
        w = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library=f"roomsim (python mcap {mcap.__version__})")
        ch = Channels(w)
        ch.add(occupancy.MAP_TOPIC, occupancy.OCCUPANCY_GRID, occupancy.DEFINITION,
               occupancy.LATCHED_QOS)
        ch.add(TOPICS["tf_static"], ros2.TF_MESSAGE, qos=occupancy.LATCHED_QOS)
        ch.add(TOPICS["scan"], ros2.LASER_SCAN)
        if variant == "audio":
            ch.add(TOPICS["audio_info"], ros2.AUDIO_INFO, qos=occupancy.LATCHED_QOS)
            ch.add(TOPICS["audio"], ros2.AUDIO_DATA_STAMPED)
        else:
            ch.add(TOPICS["sound"], ros2.FLOAT32)
        occ = occupancy.domain_occupancy(domain, "map")
        ch.write(occupancy.MAP_TOPIC, T0_NS, occupancy.encode_occupancy_grid(occ, T0_NS))
        ch.write(TOPICS["tf_static"], T0_NS, tf.sensor_chain_message(cfg, domain, T0_NS))
        if variant == "audio":
            ch.write(TOPICS["audio_info"], T0_NS, ros2.encode_audio_info(
                1, audio.rate, "S16LE", 16 * audio.rate, "wave"))
        for t, _, topic, data in msgs:
            ch.write(topic, t, data)
        w.finish()
    tmp.replace(path)
    return dict(ch.seq)


def user_config(scene: Scene, domain: Domain, log_name: str, variant: str, epoch_s: float,
                lidar: dict | None = None) -> dict:
    """The rirl config a user would write for the log: the map from the log's /map (the
    hiding spot and the goal in metres), the log's topics, the lidar's range, 2 s epochs, the
    sound gains calibrated. The reward is the true one, for scoring only."""
    li = {**LIDAR, **(lidar or {})}
    g = domain.grid
    goal = domain.geometry.positions[np.flatnonzero(
        (domain.cells[:, 0] == g.goal[0]) & (domain.cells[:, 1] == g.goal[1]))[0]]
    d = scene.domain_section
    sound = {"calibrate": True}
    ingest = {"epoch_seconds": epoch_s, "window": 40, "start": "first_message",
              "range_source": "scan", "sound_source": variant}
    topics = {"scan": TOPICS["scan"], "tf_static": TOPICS["tf_static"], "ground_truth": ""}
    if variant == "audio":
        topics |= {"audio": TOPICS["audio"], "audio_info": TOPICS["audio_info"]}
        sound["audio_reference"] = 1.0
    else:
        topics["sound"] = TOPICS["sound"]
    return {
        "domain": {"kind": "patrol", "name": f"{scene.name}-roomsim", "cell_size": d["cell_size"],
                   "slip": d["slip"], "discount": d["discount"], "reward": d["reward"],
                   "patrol": {"hiding_spot": [float(v) for v in domain.geometry.listener],
                              "goal": [float(v) for v in goal],
                              "view_range": li["range_max"]}},
        "learn": {"methods": ["robust", "mlt"], "observation": "fused"},
        "run": {"logs": [log_name]},
        "sound": sound,
        "range": {"laser_scan": True, "body_radius": 0.18, "scan_range_max": li["range_max"]},
        "topics": topics,
        "ingest": ingest,
    }


def write_truth(base: Path, scene: Scene, domain: Domain, run: Drive, audio: Audio, seed: int,
                extra: dict) -> None:
    """``<base>.truth.json`` and ``<base>.truth.npz`` (see the module)."""
    np.savez_compressed(f"{base}.truth.npz", t=run.t, xy=run.xy, yaw=run.yaw, v=run.v, w=run.w,
                        chunk_t=(np.arange(len(audio.ms)) + 0.5) * audio.chunk / audio.rate,
                        chunk_xy=audio.xy, chunk_v=audio.v, chunk_w=audio.w, chunk_ms=audio.ms,
                        chunk_ms_ambient=audio.ms_ambient)
    mdp = domain.mdp
    s, a = run.states, run.actions
    kinds = motion_kinds(domain.geometry, s[:-1], s[1:])
    truth = {
        "scene": scene.name, "seed": int(seed), "epochs": int(len(a)),
        "epoch_seconds": run.epoch_s, "t0_ns": T0_NS,
        "states": s.tolist(), "actions": a.tolist(),
        "state_names": [mdp.state_names[i] for i in s],
        "action_names": [mdp.action_names[i] for i in a],
        "cells": domain.cells[s].tolist(),
        "motions": [Motion(int(k)).label for k in kinds],
        "reward": {n: float(v) for n, v in zip(mdp.feature_names, domain.theta_true)},
        "domain": scene.domain_section, "robot": vars(scene.robot),
        "acoustics": vars(scene.acoustics), "lidar": LIDAR,
        "audio": {"rate": audio.rate, "chunk": audio.chunk, "gain": audio.gain,
                  "clipped_samples": audio.clipped,
                  "floor_ms": float(np.mean(audio.ms_ambient)),
                  "peak_ms": float(np.max(audio.ms))},
        "distance_law": distance_exponent(f"{base}.truth.npz", domain),
        **extra,
    }
    Path(f"{base}.truth.json").write_text(json.dumps(truth, indent=1, default=_plain) + "\n")


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple | np.ndarray):
        return list(x)
    raise TypeError(type(x))


def write_config(path: Path, cfg: dict, header: str) -> None:
    """The user's config as YAML with a comment header."""
    lines = "".join(f"# {line}\n" for line in header.splitlines())
    path.write_text(lines + yaml.safe_dump(cfg, sort_keys=False))


def distance_exponent(truth_npz: Path | str, domain: Domain, min_speed: float = 0.35) -> dict:
    """The power law ``ms - floor ~ r^-n`` fitted (least squares in logs) over the chunks where
    the patroller drives at cruise speed, ``r`` its distance to the microphone: over the
    chunks in line of sight of the microphone (``los``: along the hallway) and over all
    (``all``: with the chunks the central block occludes)."""
    from robust_irl_cli.domains.grid import field_of_view

    with np.load(truth_npz) as z:
        ms, amb, xy, v = z["chunk_ms"], z["chunk_ms_ambient"], z["chunk_xy"], z["chunk_v"]
    r = np.linalg.norm(xy - domain.geometry.listener, axis=1)
    row, col = domain.cell_at(xy)
    los = field_of_view(domain.grid, 1e9)[row, col]
    keep = (np.abs(v) > min_speed) & (ms > 2 * amb)
    out = {"floor_ms": float(amb.mean()), "floor_dbfs": 10 * math.log10(float(amb.mean()))}
    for name, sel in (("los", keep & los), ("all", keep)):
        slope, _ = np.polyfit(np.log(r[sel]), np.log(ms[sel] - amb[sel]), 1)
        out[name] = {"exponent": float(-slope), "chunks": int(sel.sum()),
                     "r_range": [float(r[sel].min()), float(r[sel].max())]}
    out["exponent"] = out["los"]["exponent"]
    return out
