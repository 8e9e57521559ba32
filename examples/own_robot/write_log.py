"""Write a log as your own robot's software would: the example for rirl's own-robot docs.

A patroller walks the hallway of ``map.yaml`` (one cell of 1 m per 2.5 s epoch, 0.4 m/s);
the learner's microphone publishes its loudness and its tracker the patroller's position
as seen from the tracker's own frame. The log carries only what a real robot's would:

* ``/mic/intensity``: ``std_msgs/msg/Float32`` at 20 Hz, intensity ``k / r^2`` plus noise,
  stamped with the log time (a Float32 has no header);
* ``/tracker/position``: ``geometry_msgs/msg/PointStamped`` at 5 Hz while the patroller
  is in the tracker's view, in frame ``base_laser`` (the tracker's), ``header.stamp`` the
  time of the measurement (the message reaches the log 30 ms later);
* ``/tf_static``: ``tf2_msgs/msg/TFMessage`` placing ``base_link`` in ``map`` and
  ``base_laser`` on ``base_link`` (what ``static_transform_publisher`` publishes);

and no ground truth, no rirl metadata. With ``--raw-audio`` the microphone publishes raw
audio instead of its loudness: ``/mic/audio``, ``audio_common_msgs/msg/AudioStamped`` chunks
of 512 int16 samples at 16 kHz whose mean square is the intensity over ``AUDIO_REFERENCE``
(rirl's ``sound.audio_reference``; learn with ``--set topics.audio=/mic/audio``). The
patroller is 1.5 times as loud as ``config.yaml``'s gains say, which ``sound.calibrate``
finds. The route is drawn with rirl's own model (the MDP of the map, the soft policy of a
reward that likes moving on and dislikes turning), as a stand-in for the robot.

    python examples/own_robot/write_log.py robot.mcap [--epochs 300] [--seed 7] [--raw-audio]
        [--cell 1.0]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

HERE = Path(__file__).resolve().parent
NS = 1_000_000_000
EPOCH_S = 2.5  # one decision of the patroller
START_NS = 1_765_432_100 * NS  # an arbitrary wall-clock start
LOUDNESS = {"move": 1.5, "turn": 0.9, "stop": 0.45}  # the truth; config.yaml guesses 1/0.6/0.3
NOISE = 0.05  # the microphone's noise std
MIC_HZ, TRACKER_HZ, DETECT, TRACKER_NOISE = 20.0, 5.0, 0.9, 0.05
AUDIO_RATE, AUDIO_CHUNK, AUDIO_REFERENCE = 16000, 512, 4.0  # raw audio: rirl's defaults
TRUE_REWARD = (1.0, -0.5)  # moved_forward, turned: what the learner should find
# the tracker: base_link stands at the hiding spot facing west, the laser 10 cm ahead, 30 cm up
BASE_LINK = (14.5, 1.5, 0.0, math.pi)  # x, y, z, yaw in map
BASE_LASER = (0.1, 0.0, 0.3, 0.0)  # in base_link

FLOAT32 = "float32 data\n"
SEPARATOR = "=" * 80 + "\n"
HEADER = ("MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n" + SEPARATOR
          + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")  # both messages'
POINT_STAMPED = ("std_msgs/Header header\ngeometry_msgs/Point point\n" + SEPARATOR + HEADER
                 + SEPARATOR + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n")
TF_MESSAGE = (
    "geometry_msgs/TransformStamped[] transforms\n" + SEPARATOR
    + "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/Transform transform\n" + SEPARATOR + HEADER + SEPARATOR
    + "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n"
    "geometry_msgs/Quaternion rotation\n" + SEPARATOR
    + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" + SEPARATOR
    + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")


AUDIO_STAMPED = "audio_common_msgs/msg/AudioStamped"  # as mgonzs13/audio_common defines it


def audio_stamped_definition() -> str:
    """AudioStamped's message definition, the one rirl reads (its ``logs.ros2``)."""
    from robust_irl_cli.logs import ros2

    return ros2.DEFINITIONS[ros2.AUDIO_STAMPED]


def route(epochs: int, seed: int, cell: float = 1.0):
    """The patroller's cells (of ``cell`` metres): positions ``(epochs + 1, 2)`` in metres
    and each epoch's motion kind, and which positions the tracker sees ``(epochs + 1,)``."""
    from robust_irl_cli import build_domain, soft_backup
    from robust_irl_cli.core.rollout import sample_trajectories
    from robust_irl_cli.domains import motion_kinds
    from robust_irl_cli.logs.mapfile import resolve_map_file
    from robust_irl_cli.settings import load_config

    cfg = load_config(HERE / "config.yaml", [f"domain.cell_size={cell}"] if cell != 1.0 else [])
    dom = build_domain(resolve_map_file(cfg, HERE).domain)
    policy = soft_backup(dom.mdp, np.array(TRUE_REWARD), epochs).policy
    states = sample_trajectories(dom.mdp, policy, 1, np.random.default_rng(seed)).states[0]
    kinds = motion_kinds(dom.geometry, states[:-1], states[1:])
    return dom.geometry.positions[states], kinds, dom.geometry.in_view[states]


def _transform(parent: str, child: str, pose) -> dict:
    x, y, z, yaw = pose
    return {"header": {"stamp": _stamp(START_NS), "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                       "w": math.cos(yaw / 2)}}}


def _stamp(t_ns: int) -> dict:
    sec, nanosec = divmod(int(t_ns), NS)
    return {"sec": sec, "nanosec": nanosec}


def in_laser_frame(p: np.ndarray) -> tuple[float, float, float]:
    """A floor point of the map as the laser's frame has it."""
    bx, by, _, byaw = BASE_LINK
    lx, ly, lz, lyaw = BASE_LASER
    ox, oy = bx + math.cos(byaw) * lx - math.sin(byaw) * ly, by + math.sin(byaw) * lx + \
        math.cos(byaw) * ly
    yaw = byaw + lyaw
    dx, dy = p[0] - ox, p[1] - oy
    return (math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy,
            -lz)


def messages(epochs: int, seed: int, raw_audio: bool = False, cell: float = 1.0):
    """``(log time ns, topic, message)`` of the whole run, in no particular order: cells of
    ``cell`` metres, one a decision epoch at the patroller's 0.4 m/s."""
    rng = np.random.default_rng(seed + 1)
    pos, kinds, seen = route(epochs, seed, cell)
    epoch_s = EPOCH_S * cell
    listener = np.array(BASE_LINK[:2])
    gain = np.array([LOUDNESS["move"], LOUDNESS["turn"], LOUDNESS["stop"]])

    def loudness(i: int, tau: float) -> float:
        """The microphone's reading at the fraction ``tau`` of epoch ``i``."""
        p = pos[i] + tau * (pos[i + 1] - pos[i])
        return gain[kinds[i]] / float(np.sum((p - listener) ** 2)) + rng.normal(0, NOISE)

    out = [(START_NS, "/tf_static", {"transforms": [
        _transform("map", "base_link", BASE_LINK), _transform("base_link", "base_laser",
                                                                BASE_LASER)]})]
    if raw_audio:
        out += audio_messages(epochs, epoch_s, loudness, rng)
    for i in range(epochs):
        t0 = START_NS + int(round(i * epoch_s * NS))
        for tau in np.arange(0, epoch_s, 1 / MIC_HZ) / epoch_s if not raw_audio else ():
            y = loudness(i, tau)
            out.append((t0 + int(round(tau * epoch_s * NS)), "/mic/intensity", {"data": y}))
        for tau in np.arange(0, epoch_s, 1 / TRACKER_HZ) / epoch_s:
            if not seen[i if tau < 0.5 else i + 1] or rng.random() > DETECT:
                continue
            p = pos[i] + tau * (pos[i + 1] - pos[i]) + rng.normal(0, TRACKER_NOISE, 2)
            stamp = t0 + int(round(tau * epoch_s * NS))
            x, y, z = in_laser_frame(p)
            out.append((stamp + 30_000_000, "/tracker/position", {
                "header": {"stamp": _stamp(stamp), "frame_id": "base_laser"},
                "point": {"x": x, "y": y, "z": z}}))
    return out


def audio_messages(epochs: int, epoch_s: float, loudness, rng: np.random.Generator) -> list:
    """``/mic/audio`` chunks over the run: each chunk random-sign samples of one amplitude,
    its mean square the reading at its middle over ``AUDIO_REFERENCE`` (a negative reading
    is silence), stamped at its start and logged at its end."""
    chunk_s = AUDIO_CHUNK / AUDIO_RATE
    out = []
    for m in range(int(epochs * epoch_s / chunk_s)):
        i, tau = divmod((m + 0.5) * chunk_s / epoch_s, 1.0)
        level = max(loudness(int(i), tau), 0.0) / AUDIO_REFERENCE
        amp = min(round(math.sqrt(level) * 32768.0), 32767)
        pcm = (rng.integers(0, 2, AUDIO_CHUNK) * 2 - 1) * amp
        stamp = START_NS + int(round(m * chunk_s * NS))
        out.append((stamp + int(round(chunk_s * NS)), "/mic/audio", {
            "header": {"stamp": _stamp(stamp), "frame_id": "mic"},
            "audio": {"audio_data": {"int16_data": pcm.tolist()},
                      "info": {"format": 8, "channels": 1, "rate": AUDIO_RATE,
                               "chunk": AUDIO_CHUNK}}}))  # format 8: PortAudio's paInt16
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--epochs", type=int, default=300)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--raw-audio", action="store_true",
                    help="raw audio on /mic/audio instead of the loudness on /mic/intensity")
    ap.add_argument("--cell", type=float, default=1.0,
                    help="the model's cell in metres, one per epoch of 2.5 s x cell (learn "
                         "with --set domain.cell_size=CELL --set ingest.epoch_seconds=...)")
    args = ap.parse_args()
    with open(args.out, "wb") as fh:
        writer = Writer(fh)
        mic = (("/mic/audio", AUDIO_STAMPED, audio_stamped_definition()) if args.raw_audio
               else ("/mic/intensity", "std_msgs/msg/Float32", FLOAT32))
        schemas = {mic[0]: writer.register_msgdef(*mic[1:]),
                   "/tracker/position": writer.register_msgdef("geometry_msgs/msg/PointStamped",
                                                               POINT_STAMPED),
                   "/tf_static": writer.register_msgdef("tf2_msgs/msg/TFMessage", TF_MESSAGE)}
        for seq, (t, topic, msg) in enumerate(sorted(messages(args.epochs, args.seed,
                                                              args.raw_audio, args.cell),
                                                     key=lambda m: m[0])):
            writer.write_message(topic, schemas[topic], msg, log_time=t, publish_time=t,
                                 sequence=seq)
        writer.finish()
    print(args.out)


if __name__ == "__main__":
    main()
