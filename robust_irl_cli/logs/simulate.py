"""``rirl simulate``: the expert's run and what a robot's sensors would record of it.

Pure parts (numpy in, numpy out): :func:`expert_run` (states and actions of one run
under the configured policy), :func:`motion_loudness`, :func:`sound_schedule`,
:func:`audio_schedule`, :func:`sighting_schedule`. The stage :func:`write_log` draws
them block by block (bounded memory for long runs) and writes an MCAP log as rosbag2
would: ROS 2 channels CDR-encoded with ``ros2msg`` schemas, a JSON ground-truth channel
with a ``jsonschema`` schema, a metadata record ``rirl`` (domain, true reward, seed,
timing) and the resolved config sections it used (``domain``, ``sound``, ``range``, ``simulate``,
``topics``) as the attachment ``config.yaml``, which ``rirl`` reads back as a config. A patrol
log carries its map on ``/map`` (``nav_msgs/msg/OccupancyGrid``, one cell per pixel, frame
``simulate.frame_id``), published once at the start as a latched map_server's is; a
``map_file`` is read and resolved into the ASCII map it stands for first.

Frames: the LaserScan and the sightings are in ``simulate.frame_id``, or, with
``simulate.sensor_frames``, in the range finder's own frame ``simulate.sensor_frame``, placed
by two static transforms on ``topics.tf_static`` (frame_id -> base_link -> sensor_frame, see
:func:`tf.sensor_chain`) published once at the start, as a robot_state_publisher would.

Timing: epoch ``i`` starts at ``t_i = start_time + i D`` (integer nanoseconds, a fixed
origin, never the wall clock). Within it the expert moves at constant velocity from
``positions[s_i]`` to ``positions[s_{i+1}]``. Randomness comes from independent streams
spawned from the seed (trajectory, sound, audio, range), so switching a sensor on or
off does not change the trajectory or the other sensors' draws. Same seed, same config,
same package versions: the same bytes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..core.planning import value_iteration
from ..domains import Domain, Motion, build_domain, motion_kinds
from ..errors import ConfigError, UserError
from ..sensors.frames import Rigid
from ..sensors.sound import motion_curve
from ..settings import Config
from ..settings.schema import to_mapping
from . import ros2
from .scan_sim import ScanSetup
from .tf import sensor_chain

NS = 1_000_000_000
SIMULATION_SECTIONS = ("domain", "sound", "range", "simulate", "topics")
# Keys of the sensor-frame option: a log in the map frame leaves them out of its config.yaml, so
# that it has the bytes it had before they existed.
FRAME_KEYS = {"simulate": ("sensor_frames", "sensor_frame", "sensor_mount"),
              "topics": ("tf_static", "tf")}
BLOCK_EPOCHS = 64  # epochs drawn and written at a time
CHUNK_SIZE = 512 * 1024

GROUND_TRUTH_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "rirl.GroundTruthEpoch",
    "description": "The expert's true decision epoch i: state s_i, action a_i, next state s_{i+1}.",
    "type": "object",
    "properties": {
        "epoch": {"type": "integer"},
        "t_start": {"type": "number", "description": "epoch start, seconds since the Unix epoch"},
        "state": {"type": "object", "properties": {"index": {"type": "integer"},
                                                   "name": {"type": "string"}}},
        "action": {"type": "object", "properties": {"index": {"type": "integer"},
                                                    "name": {"type": "string"}}},
        "next_state": {"type": "object", "properties": {"index": {"type": "integer"},
                                                        "name": {"type": "string"}}},
        "position": {"type": "array", "items": {"type": "number"},
                     "description": "metres, at t_start"},
        "heading": {"type": "number", "description": "radians, 0 = east"},
        "next_position": {"type": "array", "items": {"type": "number"}},
        "next_heading": {"type": "number"},
        "motion": {"type": "string", "enum": [m.label for m in Motion]},
    },
    "required": ["epoch", "t_start", "state", "action", "next_state"],
}


def expert_policy(domain: Domain, cfg: Config) -> np.ndarray:
    """``pi(a|s)`` ``(S, A)``: greedy in Q* (optimal) or Boltzmann in Q*/temperature (soft)."""
    sol = value_iteration(domain.mdp, domain.theta_true, domain.discount)
    s_count, a_count = sol.q.shape
    if cfg.simulate.policy == "optimal":
        pi = np.zeros((s_count, a_count))
        pi[np.arange(s_count), sol.policy] = 1.0
        return pi
    z = sol.q / cfg.simulate.temperature
    z = z - z.max(axis=1, keepdims=True)
    pi = np.exp(z)
    return pi / pi.sum(axis=1, keepdims=True)


def expert_run(domain: Domain, policy: np.ndarray, epochs: int, start: int | None,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One continuous run: states ``(epochs+1,)`` and actions ``(epochs,)``."""
    mdp = domain.mdp
    t = mdp.transitions
    states = np.empty(epochs + 1, dtype=np.int64)
    actions = np.empty(epochs, dtype=np.int64)
    s = int(rng.choice(mdp.num_states, p=mdp.initial)) if start is None else int(start)
    cum_pi = np.cumsum(policy, axis=1)
    for i in range(epochs):
        states[i] = s
        a = int(min(np.searchsorted(cum_pi[s], rng.random() * cum_pi[s, -1], side="right"),
                    mdp.num_actions - 1))
        actions[i] = a
        row = s * mdp.num_actions + a
        lo, hi = t.indptr[row], t.indptr[row + 1]
        p = t.data[lo:hi]
        j = int(min(np.searchsorted(np.cumsum(p), rng.random() * p.sum(), side="right"),
                    hi - lo - 1))
        s = int(t.indices[lo + j])
    states[epochs] = s
    return states, actions


def motion_types(domain: Domain, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
    """The ``domains.Motion`` of each ``s -> s'`` (shared with the observation models)."""
    return motion_kinds(domain.geometry, s, s_next)


def motion_loudness(cfg: Config, kinds: np.ndarray) -> np.ndarray:
    """The configured loudness (``sound.k_move`` ...) of each motion in ``kinds``."""
    k = np.array([getattr(cfg.sound, m.gain_key) for m in Motion])
    return k[kinds]


def coverage_windows(cfg: Config, epochs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Start (seconds after the epoch's start) of each epoch's sampled window."""
    d = cfg.simulate.epoch_seconds
    span = cfg.sound.coverage * d
    if cfg.sound.coverage_mode == "start" or span >= d:
        return np.zeros(len(epochs))
    return rng.random(len(epochs)) * (d - span)


def sound_schedule(cfg: Config, n_epochs: int,
                   window_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample times: (epoch index, offset in seconds within the epoch), flat arrays."""
    d = cfg.simulate.epoch_seconds
    rate = cfg.sound.sample_rate_hz
    n = max(1, int(np.floor(cfg.sound.coverage * d * rate + 1e-9)))
    j = np.arange(n) / rate
    epoch = np.repeat(np.arange(n_epochs), n)
    offset = window_start[epoch] + np.tile(j, n_epochs)
    keep = offset < d
    return epoch[keep], offset[keep]


def intensity_at(domain: Domain, cfg: Config, s: np.ndarray, s_next: np.ndarray,
                 tau: np.ndarray) -> np.ndarray:
    """Noise-free ``k / r^2(tau)`` of motions ``s -> s_next`` at normalised times ``tau``."""
    g = domain.geometry
    abc = motion_curve(g.positions[s], g.positions[s_next], g.listener)
    k = motion_loudness(cfg, motion_types(domain, s, s_next))
    r2 = (abc[:, 0] * tau + abc[:, 1]) * tau + abc[:, 2]
    return k / r2


def audio_pcm(intensity: np.ndarray, cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """``(m, chunk)`` int16 chunks whose mean square is ``intensity / audio_reference`` (full scale
    32768): random-sign samples of one amplitude. Negative readings clip to silence."""
    chunk = cfg.sound.audio_chunk
    amp = np.sqrt(np.clip(intensity, 0.0, None) / cfg.sound.audio_reference) * 32768.0
    amp = np.clip(np.rint(amp), 0, 32767).astype(np.int32)
    signs = rng.integers(0, 2, size=(len(intensity), chunk), dtype=np.int8) * 2 - 1
    return (signs * amp[:, None]).astype(np.int16)


class _Channels:
    def __init__(self, writer):
        self.writer = writer
        self.ids: dict[str, int] = {}
        self.seq: dict[int, int] = {}

    def add(self, topic: str, type_name: str, encoding: str = "cdr", definition: str = "",
            qos: str = "") -> int:
        if encoding == "cdr":
            sid = self.writer.register_schema(
                type_name, "ros2msg", (definition or ros2.DEFINITIONS[type_name]).encode())
        else:
            sid = self.writer.register_schema(
                type_name, "jsonschema", json.dumps(GROUND_TRUTH_SCHEMA, sort_keys=True).encode()
            )
        metadata = {"offered_qos_profiles": qos} if encoding == "cdr" else {}
        cid = self.writer.register_channel(topic, encoding, sid, metadata)
        self.ids[topic] = cid
        self.seq[cid] = 0
        return cid

    def write(self, cid: int, log_time: int, data: bytes, publish_time: int | None = None) -> None:
        self.writer.add_message(cid, log_time, data,
                                publish_time if publish_time is not None else log_time,
                                sequence=self.seq[cid])
        self.seq[cid] += 1


def write_log(cfg: Config, seed: int, out: str | Path, epochs: int | None = None) -> dict:
    """Simulate the expert and write its log to ``out``; returns a summary (counts, times).

    The log is written to a temporary ``.<name>.*.part`` beside ``out`` and renamed into place
    when complete, so a killed run never leaves half a log under ``out``."""
    import yaml

    from .mapfile import resolve_map_file

    cfg = resolve_map_file(cfg)  # a no-op when the CLI resolved it against the config's folder
    domain = build_domain(cfg.domain)
    n_epochs = cfg.simulate.epochs if epochs is None else int(epochs)
    if cfg.range.enabled and cfg.range.laser_scan and domain.grid is None:
        raise ConfigError("range.laser_scan: needs a map to scan (domain.kind: patrol)")
    start = None
    if cfg.simulate.start_state:
        names = domain.mdp.state_names
        if cfg.simulate.start_state not in names:
            raise ConfigError(f"simulate.start_state: no state {cfg.simulate.start_state!r} "
                              f"(e.g. {', '.join(names[:4])}, ...)")
        start = names.index(cfg.simulate.start_state)
    rng_traj = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(5)[0])
    policy = expert_policy(domain, cfg)
    states, actions = expert_run(domain, policy, n_epochs, start, rng_traj)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # The attachment holds the sections the simulation used, resolved (defaults filled in), so
    # that editing an unrelated section (learn, report, ...) does not change the log's bytes.
    full = to_mapping(cfg)
    resolved = {k: full[k] for k in SIMULATION_SECTIONS}
    resolved["simulate"]["seed"] = int(seed)
    resolved["simulate"]["epochs"] = n_epochs
    if not cfg.simulate.sensor_frames:
        for section, keys in FRAME_KEYS.items():
            for k in keys:
                resolved[section].pop(k, None)
    config_text = yaml.safe_dump(resolved, sort_keys=False)
    import tempfile

    # a name of our own beside the target: two runs writing the same log cannot mix their bytes
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        summary = _write(tmp, cfg, seed, domain, states, actions, n_epochs, config_text)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out)
    return {"path": str(out), "domain": domain.name, **summary}


# A message to write: (log_time, channel id, order among equal times, payload, publish_time).
Msg = tuple[int, int, int, bytes, int]


def _write(tmp: Path, cfg: Config, seed: int, domain: Domain, states: np.ndarray,
           actions: np.ndarray, n_epochs: int, config_text: str) -> dict:
    """Write the run's log to ``tmp``, ``BLOCK_EPOCHS`` epochs at a time; returns the summary
    (message counts per topic)."""
    import mcap
    from mcap.writer import CompressionType, Writer

    run = _Run(cfg, domain, states, actions, int(round(cfg.simulate.start_time * NS)),
               int(round(cfg.simulate.epoch_seconds * NS)))
    with open(tmp, "wb") as fh:
        writer = Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                        enable_data_crcs=True)
        writer.start(profile="ros2", library=f"rirl {__version__} (python mcap {mcap.__version__})")
        ch = _Channels(writer)
        sensors = _Sensors(run, ch, seed)
        _write_map(ch, run)
        if cfg.simulate.sensor_frames:
            _write_tf_static(ch, run)
        for b0 in range(0, n_epochs, BLOCK_EPOCHS):
            msgs = sensors.block_messages(b0, min(n_epochs, b0 + BLOCK_EPOCHS))
            # time order; at equal times by sensor (the stable sort keeps each one's own order)
            msgs.sort(key=lambda m: (m[0], m[2]))
            for t, cid, _, data, pub in msgs:
                ch.write(cid, t, data, pub)
        writer.add_metadata("rirl", _run_metadata(run, seed, n_epochs))
        writer.add_attachment(run.t0, run.t0, "config.yaml", "application/yaml",
                              config_text.encode())
        writer.finish()
        counts = {topic: ch.seq[cid] for topic, cid in ch.ids.items()}
    return {"epochs": n_epochs, "seed": int(seed), "messages": counts,
            "duration_s": n_epochs * cfg.simulate.epoch_seconds}


def _write_map(ch: _Channels, run: _Run) -> None:
    """The domain's map on ``/map`` at the log's start, latched (transient local)."""
    from . import occupancy

    occ = occupancy.domain_occupancy(run.domain, run.cfg.simulate.frame_id)
    if occ is not None:
        cid = ch.add(occupancy.MAP_TOPIC, occupancy.OCCUPANCY_GRID,
                     definition=occupancy.DEFINITION, qos=occupancy.LATCHED_QOS)
        ch.write(cid, run.t0, occupancy.encode_occupancy_grid(occ, run.t0))


def _write_tf_static(ch: _Channels, run: _Run) -> None:
    """The sensor's chain (:func:`tf.sensor_chain`) on ``topics.tf_static`` at the log's start,
    latched."""
    from . import occupancy
    from .tf import sensor_chain_message

    cid = ch.add(run.cfg.topics.tf_static, ros2.TF_MESSAGE, qos=occupancy.LATCHED_QOS)
    ch.write(cid, run.t0, sensor_chain_message(run.cfg, run.domain, run.t0))


def range_frame(cfg: Config) -> str:
    """The frame the simulated LaserScan and sightings are in."""
    return cfg.simulate.sensor_frame if cfg.simulate.sensor_frames else cfg.simulate.frame_id


def _run_metadata(run: _Run, seed: int, n_epochs: int) -> dict[str, str]:
    """The log's ``rirl`` metadata record: domain, true reward, seed, timing, listener, the
    sound's noise std (what reports label the log with)."""
    domain, mdp = run.domain, run.domain.mdp
    return {
        "domain": domain.name, "kind": domain.kind, "seed": str(int(seed)),
        "features": json.dumps(list(mdp.feature_names)),
        "reward": json.dumps({n: float(w) for n, w in zip(mdp.feature_names, domain.theta_true)}),
        "epochs": str(n_epochs), "epoch_seconds": repr(float(run.cfg.simulate.epoch_seconds)),
        "start_time_ns": str(run.t0),
        "listener": json.dumps([float(v) for v in domain.geometry.listener]),
        "sound_noise_std": repr(float(run.cfg.sound.noise_std)),
        "rirl_version": __version__,
    }


@dataclass(frozen=True, eq=False)
class _Run:
    """The expert's run as the message generators see it: ``states (epochs+1,)``,
    ``actions (epochs,)``; epoch ``i`` starts at ``t0 + i d_ns`` (integer nanoseconds)."""

    cfg: Config
    domain: Domain
    states: np.ndarray
    actions: np.ndarray
    t0: int
    d_ns: int

    def intensity(self, e: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Noise-free intensity during epochs ``e`` at normalised times ``tau``."""
        return intensity_at(self.domain, self.cfg, self.states[e], self.states[e + 1], tau)


class _Sensors:
    """The log's channels (registered in a fixed order: ground truth, sound, audio, range or
    scan) and their messages, drawn block of epochs by block. Each sensor has its own random
    stream, spawned from the seed, so switching one on or off changes no other's draws."""

    def __init__(self, run: _Run, ch: _Channels, seed: int):
        cfg = run.cfg
        self.run = run
        self.rng_sound, self.rng_audio, self.rng_range, self.rng_scan = (
            np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(5)[1:])
        # An empty topics.ground_truth writes no ground-truth channel (tools that only know
        # ROS 2 schemas, e.g. rosbags, refuse a jsonschema channel).
        self.c_gt = (ch.add(cfg.topics.ground_truth, "rirl.GroundTruthEpoch", "json")
                     if cfg.topics.ground_truth else None)
        self.c_sound = ch.add(cfg.topics.sound, ros2.FLOAT32)
        self.c_audio = ch.add(cfg.topics.audio, ros2.AUDIO_STAMPED) if cfg.sound.raw_audio else None
        self.c_range = self.c_scan = None
        if cfg.range.enabled:
            if cfg.range.laser_scan:
                self.c_scan = ch.add(cfg.topics.scan, ros2.LASER_SCAN)
            else:
                self.c_range = ch.add(cfg.topics.range, ros2.POINT_STAMPED)
        self.scan = ScanSetup(run.domain, cfg) if self.c_scan is not None else None
        self.audio_ns = int(round(cfg.sound.audio_chunk * NS / cfg.sound.audio_rate_hz))
        self.next_audio = 0  # the audio stream's next chunk number, counted from t0
        self.range_ns = int(round(NS / cfg.range.rate_hz))
        self.next_range = 0  # the range finder's next reading number, counted from t0
        # map -> the sensor's frame, for sightings written in it (None: in the map frame)
        self.to_sensor = (None if not cfg.simulate.sensor_frames else
                          Rigid.compose(*sensor_chain(cfg, run.domain)).inverse())

    def block_messages(self, b0: int, b1: int) -> list[Msg]:
        """Every message of epochs ``b0 .. b1-1``, unsorted."""
        ep = np.arange(b0, b1)
        msgs: list[Msg] = []
        if self.c_gt is not None:
            msgs += self._ground_truth(ep)
        # the sampled windows: the sound samples lie in them, and so do the kept audio chunks
        window_start = coverage_windows(self.run.cfg, ep, self.rng_sound)
        msgs += self._sound(ep, window_start)
        block_end = self.run.t0 + b1 * self.run.d_ns
        if self.c_audio is not None:
            msgs += self._audio(b0, window_start, block_end)
        if self.c_range is not None or self.c_scan is not None:
            msgs += self._range(block_end)
        return msgs

    def _ground_truth(self, ep: np.ndarray) -> list[Msg]:
        """One JSON record per epoch: its state, action and next state, where and how the
        expert moves."""
        run = self.run
        mdp, g = run.domain.mdp, run.domain.geometry
        msgs = []
        for i in ep:
            s, a, s2 = int(run.states[i]), int(run.actions[i]), int(run.states[i + 1])
            kind = motion_types(run.domain, np.array([s]), np.array([s2]))[0]
            tt = run.t0 + int(i) * run.d_ns
            rec = {
                "epoch": int(i), "t_start": tt / NS,
                "state": {"index": s, "name": mdp.state_names[s]},
                "action": {"index": a, "name": mdp.action_names[a]},
                "next_state": {"index": s2, "name": mdp.state_names[s2]},
                "position": [float(v) for v in g.positions[s]], "heading": float(g.headings[s]),
                "next_position": [float(v) for v in g.positions[s2]],
                "next_heading": float(g.headings[s2]),
                "motion": Motion(int(kind)).label,
            }
            msgs.append((tt, self.c_gt, 0, json.dumps(rec, sort_keys=True).encode(), tt))
        return msgs

    def _sound(self, ep: np.ndarray, window_start: np.ndarray) -> list[Msg]:
        """Float32 intensity samples, every ``1 / sample_rate_hz`` s of each sampled window."""
        run, cfg = self.run, self.run.cfg
        d = cfg.simulate.epoch_seconds
        e_loc, off = sound_schedule(cfg, len(ep), window_start)
        e = ep[e_loc]
        val = run.intensity(e, off / d)
        if cfg.sound.noise_std > 0:
            val = val + self.rng_sound.normal(0.0, cfg.sound.noise_std, size=val.shape)
        times = run.t0 + e * run.d_ns + np.rint(off * NS).astype(np.int64)
        return [(t, self.c_sound, 1, ros2.encode_float32(v), t)
                for t, v in zip(times.tolist(), val.astype(np.float32).tolist())]

    def _audio(self, b0: int, window_start: np.ndarray, block_end: int) -> list[Msg]:
        """Raw audio: a continuous stream of chunks, kept where the chunk's middle lies in a
        sampled window; each stamped at its start and logged at its end."""
        run, cfg = self.run, self.run.cfg
        t0, d_ns, audio_ns = run.t0, run.d_ns, self.audio_ns
        m_end = (block_end - t0) // audio_ns + 1
        m = np.arange(self.next_audio, m_end)
        mids = t0 + m * audio_ns + audio_ns // 2
        m = m[mids < block_end]
        self.next_audio = int(m[-1]) + 1 if m.size else self.next_audio
        starts = t0 + m * audio_ns
        mids = starts + audio_ns // 2
        ei = (mids - t0) // d_ns
        within = (mids - t0 - ei * d_ns) / NS - window_start[ei - b0]
        keep = (within >= 0) & (within < cfg.sound.coverage * cfg.simulate.epoch_seconds)
        starts, mids, ei = starts[keep], mids[keep], ei[keep]
        val = run.intensity(ei, (mids - t0 - ei * d_ns) / d_ns)
        if cfg.sound.noise_std > 0:
            val = val + self.rng_audio.normal(0.0, cfg.sound.noise_std, size=val.shape)
        pcm = audio_pcm(val, cfg, self.rng_audio)
        frame, rate = cfg.simulate.frame_id, cfg.sound.audio_rate_hz
        return [(st + audio_ns, self.c_audio, 2,
                 ros2.encode_audio_stamped(st, frame, pcm[k], rate), st + audio_ns)
                for k, st in enumerate(starts.tolist())]

    def _range(self, block_end: int) -> list[Msg]:
        """Sightings or scans at a fixed rate over the run, of the expert's continuous
        position."""
        run, cfg = self.run, self.run.cfg
        t0, d_ns, g = run.t0, run.d_ns, run.domain.geometry
        j_end = (block_end - t0 + self.range_ns - 1) // self.range_ns
        j = np.arange(self.next_range, j_end)
        self.next_range = int(j_end)
        tj = t0 + j * self.range_ns
        ei = (tj - t0) // d_ns
        tau = (tj - t0 - ei * d_ns) / d_ns
        p0, p1 = g.positions[run.states[ei]], g.positions[run.states[ei + 1]]
        pos = p0 + tau[:, None] * (p1 - p0)
        frame = range_frame(cfg)
        if self.c_range is None:
            return [(t, self.c_scan, 3, self.scan.message(t, x, y, self.rng_scan), t)
                    for t, (x, y) in zip(tj.tolist(), pos.tolist())]
        # seen iff the state whose cell the expert is in (s, then s' from mid-epoch) is in view
        cell_state = np.where(tau < 0.5, run.states[ei], run.states[ei + 1])
        seen = g.in_view[cell_state] & (self.rng_range.random(len(tj)) < cfg.range.detect_prob)
        obs = pos + self.rng_range.normal(0.0, cfg.range.noise_std, size=pos.shape)
        obs = obs[seen]
        if self.to_sensor is None:
            xyz = np.column_stack([obs, np.zeros(len(obs))])
        else:  # the same points on the floor, as the sensor sees them
            xyz = self.to_sensor.apply(np.column_stack([obs, np.zeros(len(obs))]))
        return [(t, self.c_range, 3, ros2.encode_point_stamped(t, frame, x, y, z), t)
                for t, (x, y, z) in zip(tj[seen].tolist(), xyz.tolist())]


def check_seed(seed: int) -> int:
    if seed < 0:
        raise UserError(f"--seed: must be >= 0, got {seed}")
    return seed
