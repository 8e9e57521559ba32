"""``rirl init --from LOG``: a patrol config filled from one log.

:func:`config_from_log` surveys the log (:mod:`logs.survey`): the topics per role (a sound
level, raw audio and its format, sightings, LaserScans, ``/tf_static``, ``/map``) with their
types and frames; it places the listener by ``/tf_static``, takes the scanner's ``range_max``
as the view range and the map from ``/map`` (or a map_server map given), suggests a cell size
from the map (:mod:`stages.from_log_geometry`), and renders the config
(:mod:`stages.from_log_text`). The text is then loaded and ingested with the log, as ``rirl
ingest`` would, in a temporary folder, with the starter's epoch length first: a config that
would not load or ingest is never written (the ingest's own error is raised). The ingest's
sightings give the patroller's typical speed, and the epoch length suggested is the cell
size over it; a config with another epoch length than the first is ingested again. The
ingest's warnings and its clock check's verdict on the suggested epochs are handed back with
what was read, suggested and why (``lines``), and what the user must still check
(``checks``).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from ..errors import ConfigError, UserError
from ..logs.survey import Channel, Survey, fov_deg, sound_level_score, survey_log
from ..settings import config_from_mapping
from . import from_log_geometry as geo
from .from_log_text import render, yaml_value

PROVISIONAL_EPOCH_S = 2.0  # the starter's: the first ingest's (its sightings do not depend on it)
DOMAIN_ORDER = ("kind", "name", "cell_size", "slip", "discount", "reward", "patrol")
PATROL_ORDER = ("map_file", "hiding_spot", "goal", "view_range", "free_fraction", "free_occupancy")
MAX_SHOWN = (40, 80)  # the largest grid (rows, columns) printed
ROLE_WORDS = {"sound": "sound level", "audio": "raw audio", "audio_info": "audio format",
              "range": "sightings", "scan": "LaserScans", "tf_static": "static transforms",
              "tf": "moving transforms", "map": "map"}


@dataclass
class FromLog:
    """The config's ``text``; ``lines``: what was read and suggested, and why; ``checks``:
    what the user must still check."""

    text: str
    lines: list[str] = field(default_factory=list)
    checks: list[str] = field(default_factory=list)


class _Draft:
    """The values filled in (nested by section), their comments, and what to say."""

    def __init__(self):
        self.filled: dict = {"domain": {}, "learn": {}, "run": {}}
        self.comments: dict[str, str] = {}
        self.lines: list[str] = []
        self.checks: list[str] = []
        self.map_file: tuple[str, str] | None = None  # (relative to the config, absolute)

    def set(self, dotted: str, value, comment: str = "") -> None:
        *parents, key = dotted.split(".")
        node = self.filled
        for p in parents:
            node = node.setdefault(p, {})
        node[key] = value
        if comment:
            self.comments[dotted] = comment

    def say(self, what: str, text: str) -> None:
        self.lines.append(f"{what:<11} {text}")


def pick_topics(survey: Survey, d: _Draft) -> dict[str, Channel | None]:
    """The channel of each role (the most messages; a sound level by its topic's words),
    noting the others of the same role."""
    roles: dict[str, Channel | None] = {}
    for role in ROLE_WORDS:
        found = survey.of_role(role)
        if role == "sound":
            found.sort(key=lambda c: tuple(-v for v in sound_level_score(c)))
        if role == "map":
            found.sort(key=lambda c: (c.topic != "/map", "costmap" in c.topic))
        roles[role] = found[0] if found else None
        if len(found) > 1:
            others = ", ".join(f"{c.topic} ({c.messages} msgs)" for c in found[1:])
            d.checks.append(f"the log has other {ROLE_WORDS[role]} channels than "
                            f"{found[0].topic}: {others}; set topics.{role} to use another")
    audio, info = roles["audio"], roles["audio_info"]
    if roles["sound"] is None and audio is not None and "bytes" in audio.details and not info:
        raise UserError(f"{survey.path}: the raw audio on {audio.topic} is {audio.type} (bytes) "
                        "and the log has no audio_common_msgs/msg/AudioInfo to say how it is "
                        "coded; record audio_capture's audio_info topic with it")
    if roles["sound"] is None and audio is None:
        raise UserError(f"{survey.path}: no sound: the log has no std_msgs/msg/Float32 or "
                        "Float64 sound level and no audio_common_msgs audio (AudioStamped, "
                        "AudioData, AudioDataStamped) that decodes; rirl learns from sound "
                        f"(rirl info {survey.path} lists the log's channels)")
    return roles


def _map(survey: Survey, roles: dict, map_file: Path | None, folder: Path, d: _Draft):
    """The map (the ``map_file``'s, else the log's ``/map``) and the words that say which;
    a map file is named in ``domain.patrol.map_file``, relative to ``folder``."""
    from ..logs.mapfile import read_map_file
    from ..logs.occupancy import read_map_topic

    ch = roles["map"]
    if map_file is not None:
        occ = read_map_file(map_file)
        d.map_file = (_relative(map_file, folder), str(map_file.resolve()))
        if ch is not None:
            d.checks.append(f"the log has a map on {ch.topic}: --map {map_file} is used instead")
        return occ, f"map file {map_file}"
    occ = read_map_topic(survey.path, ch.topic) if ch is not None else None
    if occ is None:
        raise UserError(f"{survey.path}: no map: the log has no nav_msgs/msg/OccupancyGrid "
                        "(record /map with the robot's map_server running), and rirl init "
                        "--from takes the floor from it; name your map_saver map with --map "
                        "map.yaml, or start from `rirl init DIR` and set domain.patrol.map_file")
    return occ, ch.topic


def _relative(path: Path, folder: Path) -> str:
    try:
        return os.path.relpath(path.resolve(), folder.resolve())
    except ValueError:  # another drive
        return str(path.resolve())


def _listener(survey: Survey, roles: dict, map_frame: str) -> geo.Listener:
    frames_cfg = config_from_mapping({"domain": {"kind": "patrol"},
                                      "frames": {"map_frame": map_frame}})
    candidates = [(roles[r].frame, w) for r, w in (("scan", "the scanner's frame"),
                                                   ("range", "the sightings' frame"),
                                                   ("audio", "the microphone's frame"))
                  if roles[r] is not None]
    candidates.append(("base_link", "the robot's base"))
    found = geo.find_listener(candidates, survey.static, frames_cfg)
    if found is None:
        tried = ", ".join(sorted({f for f, _ in candidates if f})) or "none"
        raise UserError(f"{survey.path}: no listener pose: no transform on /tf_static places "
                        f"the sensors' frames ({tried}) in the map frame {map_frame!r}; "
                        "publish the robot's static transforms (static_transform_publisher) "
                        "while recording, or start from `rirl init DIR` and set "
                        "domain.patrol.hiding_spot by hand")
    return found


def _sound(roles: dict, d: _Draft) -> str:
    """Fill the sound topics; returns the ingest's sound source."""
    level, audio, info = roles["sound"], roles["audio"], roles["audio_info"]
    d.set("topics.sound", level.topic if level else "",
          f"log: {level.type}, {level.messages} msgs" if level else "none in the log")
    d.set("topics.audio", audio.topic if audio else "",
          f"log: {audio.type}, {audio.messages} msgs" if audio else "none in the log")
    d.set("topics.audio_info", info.topic if info else "",
          f"log: {info.type}" if info else "none in the log")
    if level is not None:
        rate = level.rate_hz
        d.say("sound", f"{level.topic} ({level.type}, {level.messages} msgs"
              + (f", {rate:.3g} Hz" if rate else "") + "): a sound level, placed by log time")
        if rate:
            d.set("sound.sample_rate_hz", round(rate, 3), "log: the sound level's rate")
    if audio is not None:
        d.say("audio", f"{audio.topic} ({audio.type}, {audio.messages} msgs): "
              + _audio_format(audio, info, d) + ("" if level is None else
                                                 "; the sound level is used, not the audio"))
    source = "intensity" if level is not None else "audio"
    d.set("ingest.sound_source", source, f"log: the {ROLE_WORDS['sound' if level else 'audio']}")
    return source


def _audio_format(audio: Channel, info: Channel | None, d: _Draft) -> str:
    """The audio's format in words, filling ``sound.audio_rate_hz`` and ``audio_chunk``."""
    a = audio.details
    if "bytes" in a:  # ros-drivers: the format is AudioInfo's
        if info is None:
            d.checks.append(f"the raw audio on {audio.topic} has no AudioInfo beside it: the "
                            "ingest cannot tell how it is coded")
            return f"raw bytes ({a['bytes']} per chunk), no AudioInfo"
        i = info.details
        rate, channels = int(i.get("sample_rate", 0)), max(int(i.get("channels", 1) or 1), 1)
        if rate:
            d.set("sound.audio_rate_hz", rate, f"log: {info.topic}'s sample_rate")
        d.set("sound.audio_chunk", max(1, a["bytes"] // 2 // channels),
              "log: samples per audio message")
        return (f"raw bytes ({a['bytes']} per chunk) coded as {info.topic} says: "
                f"{i.get('sample_format', '?')}, {rate} Hz, {channels} channel(s), coding "
                f"{i.get('coding_format', '') or '-'}")
    rate = int(a.get("rate", 0) or 0)
    if rate:
        d.set("sound.audio_rate_hz", rate, "log: the audio's info.rate")
    if a.get("samples"):
        d.set("sound.audio_chunk", int(a["samples"]), "log: samples per audio message")
    return (f"typed samples ({a.get('array', '?')}, {a.get('samples', '?')} per chunk), "
            f"{rate or '?'} Hz, {a.get('channels', '?')} channel(s), format code "
            f"{a.get('format', '?')}")


def _range(roles: dict, d: _Draft) -> str:
    """Fill the range topics, the scanner's settings and the view range; returns the
    ingest's range source."""
    points, scan = roles["range"], roles["scan"]
    d.set("topics.range", points.topic if points else "",
          f"log: {points.type} in frame {points.frame!r}" if points else "none in the log")
    d.set("topics.scan", scan.topic if scan else "",
          f"log: {scan.type} in frame {scan.frame!r}" if scan else "none in the log")
    source = "sightings" if points is not None else ("scan" if scan is not None else "none")
    d.set("ingest.range_source", source, {"sightings": "log: the sightings",
                                          "scan": "log: the LaserScans (no sightings)",
                                          "none": "the log has no sightings and no LaserScans"
                                          }[source])
    if points is not None:
        d.say("sightings", f"{points.topic} ({points.type}, {points.messages} msgs) in frame "
              f"{points.frame!r}")
    if scan is None:
        if points is not None:
            d.checks.append("domain.patrol.view_range: the log has no LaserScans to take it "
                            "from; null is 5 m: set the range finder's reach")
        return source
    s = scan.details
    rmax = geo.f32(s["range_max"])
    d.say("scan", f"{scan.topic} ({scan.type}, {scan.messages} msgs) in frame {scan.frame!r}: "
          f"range {geo.f32(s['range_min']):g}-{rmax:g} m, {s['beams']} beams over "
          f"{fov_deg(s):.4g} deg" + ("" if points is None else "; the sightings are used"))
    d.set("domain.patrol.view_range", rmax, "log: the scanner's range_max (null: follow each "
          "log's range_max)")
    d.say("view range", f"{rmax:g} m: the scanner's range_max")
    for key, value in (("laser_scan", points is None), ("scan_beams", s["beams"]),
                       ("scan_fov_deg", round(fov_deg(s), 3)),
                       ("scan_range_min", geo.f32(s["range_min"])), ("scan_range_max", rmax)):
        d.set(f"range.{key}", value)
    d.comments["range.scan_range_max"] = "log: the LaserScans' (and the view range)"
    if scan.rate_hz:
        d.set("range.rate_hz", round(scan.rate_hz, 3), "log: the LaserScans' rate")
    return source


def _frames(survey: Survey, roles: dict, listener: geo.Listener, map_frame: str,
            d: _Draft) -> None:
    tf_static, tf = roles["tf_static"], roles["tf"]
    d.set("topics.tf_static", tf_static.topic if tf_static else "/tf_static",
          f"log: {len(survey.static)} static transforms" if tf_static else "none in the log")
    d.set("topics.tf", tf.topic if tf else "/tf")
    d.set("frames.map_frame", map_frame, "log: the map's frame")
    pairs = sorted((tf_static.details.get("transforms") or ()) if tf_static else ())
    d.say("tf_static", (f"{tf_static.topic}: " + ", ".join(f"{p} -> {c}" for p, c in pairs))
          if tf_static else "none")
    x, y = listener.xy
    d.set("domain.patrol.hiding_spot", [x, y], f"log: {listener.what} {listener.frame!r} in "
          f"{map_frame!r}, placed by {listener.placement.describe()}")
    d.say("listener", f"({x:g}, {y:g}) in {map_frame!r}: {listener.what} {listener.frame!r}, "
          f"placed by {listener.placement.describe()}")


def _ground_truth(survey: Survey, d: _Draft) -> None:
    gt = [c for c in survey.channels.values()
          if c.encoding == "json" and "ground_truth" in c.topic and c.messages]
    d.set("topics.ground_truth", gt[0].topic if gt else "",
          "log: JSON ground truth" if gt else "none in the log (a real robot has none)")
    d.set("ingest.start", "auto" if gt else "first_message",
          "the ground truth's epoch 0" if gt else "epoch 0 starts at the first sensor message")


def _domain(log: Path, folder: Path, occ, listener: geo.Listener, range_src: str,
            d: _Draft) -> float:
    """Fill the domain, learn and run sections; returns the cell size."""
    try:
        cell, why, walk, hide = geo.pick_cell(occ, listener.xy)
    except ConfigError as exc:
        raise UserError(f"{log}: the map cannot hold the listener as the model needs: {exc}; "
                        f"check the map and /tf_static (rirl info {log} lists the log's "
                        "channels)") from None
    goal = geo.farthest_cell(occ, cell, walk, hide)
    d.set("domain.kind", "patrol")
    d.set("domain.name", log.stem)
    d.set("domain.cell_size", cell, f"suggested: {why}. The model moves one cell per epoch")
    d.say("cell size", f"{cell:g} m: {why}")
    _show_grid(walk, hide, goal, occ, cell, d)
    d.set("domain.slip", 0.1)
    d.set("domain.discount", 0.95)
    d.set("domain.reward", {"moved_forward": 1.0, "turned": -0.5},
          "only for rirl simulate and scoring: your robot's reward is what learning finds")
    d.set("domain.patrol.goal", list(goal), "a placeholder (only rirl attack uses it): the "
          "hallway cell farthest from the hiding spot; set the cell the learner wants to reach")
    d.set("domain.patrol.free_fraction", 0.5)
    d.set("domain.patrol.free_occupancy", 0)
    d.checks.append(f"domain.patrol.goal {yaml_value(list(goal))} is a placeholder (rirl attack "
                    "only): set the cell the learner wants to reach")
    d.set("learn.methods", ["robust", "mlt"], "robust-IRL and the most likely trajectory baseline")
    d.set("learn.observation", "fused" if range_src != "none" else "sound")
    d.set("learn.estep", "exact")
    d.set("learn.l2", 0.01)
    d.set("learn.bootstrap", 100)
    d.set("run.logs", [_relative(log, folder)], "relative to this file")
    return cell


def _show_grid(walk, hide, goal, occ, cell: float, d: _Draft) -> None:
    """The grid the model will use, as ASCII (when it is small enough to read)."""
    import numpy as np

    from ..domains.grid import cell_of_point
    from ..domains.occupancy import ascii_rows

    if walk.shape[0] > MAX_SHOWN[0] or walk.shape[1] > MAX_SHOWN[1]:
        return
    row, col = cell_of_point(np.asarray(goal), walk.shape, cell, tuple(occ.origin))
    d.say("grid", f"{walk.shape[1]} x {walk.shape[0]} cells ('.' hallway, H the hiding spot, "
          "G the goal):")
    d.lines += [" " * 12 + r for r in ascii_rows(walk, hide, (int(row), int(col)))]


def _draft(log: Path, folder: Path, map_file: Path | None) -> tuple[_Draft, float]:
    survey = survey_log(log)
    d = _Draft()
    roles = pick_topics(survey, d)
    occ, map_topic = _map(survey, roles, map_file, folder, d)
    map_frame = occ.frame_id or "map"
    listener = _listener(survey, roles, map_frame)
    d.say("log", f"{log} ({survey.duration_s:.1f} s, {survey.messages} messages)")
    if survey.problems:
        d.checks.append("the log is damaged: " + "; ".join(survey.problems))
    _sound(roles, d)
    range_src = _range(roles, d)
    _frames(survey, roles, listener, map_frame, d)
    h, w = occ.data.shape
    d.say("map", f"{map_topic}: {w} x {h} pixels of {occ.resolution:g} m in frame {map_frame!r}")
    _ground_truth(survey, d)
    d.set("sound.calibrate", True, "learn the three gains and the noise with the reward")
    return d, _domain(log, folder, occ, listener, range_src, d)


def _text(log: Path, d: _Draft, epoch_s: float, why: str, absolute: bool = False) -> str:
    """The config's text with ``epoch_s``; ``absolute``: the map file by its absolute path
    (the check ingest's config lives in a temporary folder)."""
    d.set("ingest.epoch_seconds", epoch_s, why)
    if d.map_file is not None:
        d.set("domain.patrol.map_file", d.map_file[1 if absolute else 0],
              "the --map given (relative to this file)")
    dom = d.filled["domain"]
    dom["patrol"] = {k: dom["patrol"][k] for k in PATROL_ORDER if k in dom["patrol"]}
    d.filled["domain"] = {k: dom[k] for k in DOMAIN_ORDER if k in dom}
    header = [f"A config for {log.name}, written by `rirl init --from` (robust-irl "
              f"{__version__}).", "A comment 'log: ...' says where in the log a value comes "
              "from; 'suggested: ...' values", "are estimates to check. Every key is in "
              "docs/config.md; docs/own-robot.md walks through it.", ""]
    return render(header, d.filled, d.comments)


def _ingest(text: str, log: Path):
    """Load ``text`` as a config file and ingest ``log`` with it in a temporary folder, as
    ``rirl ingest`` would: the ingest result and its warnings."""
    from ..stages.cache import Cache
    from ..stages.ingest import ingest_logs, load_ingest
    from .inputs import load_with_map

    said: list[str] = []
    with tempfile.TemporaryDirectory(prefix="rirl-init-") as tmp:
        path = Path(tmp) / "config.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            cfg = load_with_map(path)
            result = load_ingest(ingest_logs([log], cfg, Cache(Path(tmp) / "cache",
                                                               warn=said.append),
                                             progress=said.append))
        except UserError as exc:
            msg = str(exc).replace(str(path), "the config rirl init would write")
            msg = msg.removeprefix(f"{log}: ")
            raise UserError(f"{log}: the config filled from it does not ingest: {msg}") from None
    return result, [m.split("warning: ", 1)[1] for m in said if "warning: " in m]


def _sightings(result):
    import numpy as np

    d = result.meta["epoch_seconds"]
    rows = np.repeat(np.arange(len(result.epochs)), np.diff(result.range_offsets))
    t = result.epochs["t_start"].to_numpy()[rows] + result.range_tau * d
    return t, result.range_xy


def config_from_log(log: str | Path, folder: str | Path,
                    map_file: str | Path | None = None) -> FromLog:
    """The config ``rirl init --from LOG`` writes into ``folder`` (see the module docstring),
    with the map of the map_server YAML ``map_file`` if given, else the log's ``/map``.
    Raises ``UserError`` for a log it cannot fill one from (missing, not MCAP, no sound, no
    map, no listener pose) or whose config would not ingest."""
    log, folder = Path(log), Path(folder)
    d, cell = _draft(log, folder, Path(map_file) if map_file is not None else None)
    first, first_warnings = _ingest(_text(log, d, PROVISIONAL_EPOCH_S, "provisional", True),
                                    log)
    speed = geo.typical_speed(*_sightings(first))
    epoch, why = _epoch(cell, speed, d)
    d.say("epoch", f"{epoch:g} s: {why.removeprefix('suggested: ')}")
    text = _text(log, d, epoch, why)
    # the same values as the first ingest's config: its result stands; else ingest again
    result, warnings = ((first, first_warnings) if epoch == PROVISIONAL_EPOCH_S
                        else _ingest(_text(log, d, epoch, why, True), log))
    suggested = _verdict(result, epoch, speed is not None, d)
    for w in warnings:
        if not (suggested and "epoch grid" in w):  # the clock check's, said by _verdict
            d.checks.append(f"rirl ingest warns: {w}")
    d.checks.append("sound: a real room's microphone may want sound.model: room "
                    "(docs/own-robot.md, section 5)")
    return FromLog(text, d.lines, d.checks)


def _epoch(cell: float, speed, d: _Draft) -> tuple[float, str]:
    """The epoch length suggested (the cell size over the typical speed, else the starter's)
    and why."""
    if speed is None:
        epoch = PROVISIONAL_EPOCH_S
        why = (f"suggested: the starter's {epoch:g} s; the log has too few sightings of the "
               "patroller moving to estimate its speed")
        d.checks.append(f"ingest.epoch_seconds {epoch:g} s is a guess: set how long one "
                        "decision of the patroller takes (docs/own-robot.md, section 6)")
        return epoch, why
    epoch = geo.epoch_from_speed(cell, speed)
    return epoch, (f"suggested: cell size {cell:g} m / typical speed "
                   f"{speed.metres_per_second:.3g} m/s (the median speed over 1 s of the "
                   f"patroller's sightings while it moves: {speed.moving} of {speed.pairs} "
                   "pairs)")


def _verdict(result, epoch: float, from_motion: bool, d: _Draft) -> bool:
    """What the check ingest found, and the clock check's verdict on the suggested epochs;
    whether the clock check suggested another grid."""
    src = result.meta["sources"][0]
    clock = src.get("clock_check") or {}
    n = int(result.meta["epochs"])
    d.say("ingest", f"checked with this config: {n} epochs, "
          f"{int(result.epochs['n_range'].sum())} sightings; clock check: "
          f"{clock.get('verdict', '-')}" + (f" ({clock['suggestion']})"
                                           if clock.get("suggestion") else ""))
    if clock.get("suggestion"):
        source = "the patroller's motion suggests" if from_motion else "the guess is"
        d.checks.append(f"ingest.epoch_seconds: {source} {epoch:g} s, "
                        f"but ingest's clock check fits another grid better "
                        f"({clock['suggestion']}); they disagree: check how long one decision "
                        "of the patroller takes (docs/clock.md)")
    return bool(clock.get("suggestion"))
