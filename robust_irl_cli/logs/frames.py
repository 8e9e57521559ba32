"""Sightings and scans into the map frame, for the ingest (docs/frames.md says it for users).

While a log streams past, :class:`SensorFrames` keeps, for the range topics, each message's
``header.frame_id`` (as a small integer, :class:`FrameIds`), each sighting's ``z`` and each
message's ``header.stamp - log time``; and it reads every ``/tf_static`` message (latched:
each may carry some of the transforms). Afterwards :func:`place_sightings` resolves every
frame the range source used (:func:`resolve`: the log's static chain to the map frame, else
the config's ``frames.static`` poses, else refused, naming the fixes, or, when only the moving
``/tf`` reaches the map, refused because the learner's sensor does not move), carries the
sightings into the map frame, leaves out those off the map, on walls or out of view, and says
what it did in notes (warnings) and in a ``frames`` record for the ingest's meta.

A LaserScan in the map frame itself (or with an empty frame) is taken from a scanner at the
listener facing ``range.scan_yaw_deg``, as ever; one in another frame is cut into sightings in
its own frame (scanner at the origin facing x) and carried into the map here.
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from ..sensors.frames import IN_VIEW, PLACE_NAMES, Rigid, sighting_places
from ..settings import Config
from . import ros2
from .tf import NonFiniteTransform, moving_edges, transform_of

MAP, EMPTY = 0, 1  # FrameIds' fixed indices
NS = 1_000_000_000
ROLE_WORDS = {"range": "sightings", "scan": "scans"}


class FrameIds:
    """Frame names as small integers: :data:`MAP` is the map frame, :data:`EMPTY` the empty
    name; others get the next free index when first seen."""

    def __init__(self, map_frame: str):
        self.names = [map_frame, ""]
        self._index = {map_frame: MAP, "": EMPTY}

    def index(self, name: str) -> int:
        i = self._index.get(name)
        if i is None:
            i = self._index[name] = len(self.names)
            self.names.append(name)
        return i


@dataclass(frozen=True)
class StaticTransform:
    """The latest ``/tf_static`` transform of one child frame (``versions``: how many distinct
    ones the log carried for it)."""

    parent: str
    rigid: Rigid
    versions: int = 1


class SensorFrames:
    """What the collector keeps of the range topics' frames and stamps, and of ``/tf_static``
    (see the module docstring)."""

    def __init__(self, cfg: Config):
        self.ids = FrameIds(cfg.frames.map_frame)
        self.range_frame, self.range_z = array("q"), array("d")  # per sighting
        self.lags = {"range": array("q"), "scan": array("q")}  # per message, ns
        self.messages: Counter = Counter()  # (role, frame index) -> messages
        self.static: dict[str, StaticTransform] = {}
        self.non_finite: dict[str, str] = {}  # child frame -> the first non-finite field
        self.bad_transforms = 0

    def point(self, frame: str, z: float, stamp: int | None, t: int) -> None:
        """A PointStamped sighting: its frame, height and stamp (None: none) at log time ``t``."""
        f = self.ids.index(frame)
        self.messages["range", f] += 1
        self.range_frame.append(f)
        self.range_z.append(z)
        self.lags["range"].append(0 if stamp is None else stamp - t)

    def scan(self, frame: str, stamp: int | None, t: int) -> int:
        """A LaserScan's frame and stamp; returns the frame's index."""
        f = self.ids.index(frame)
        self.messages["scan", f] += 1
        self.lags["scan"].append(0 if stamp is None else stamp - t)
        return f

    def scans(self, names: list[str], index: np.ndarray, stamps: np.ndarray,
              times: np.ndarray) -> np.ndarray:
        """A chunk's LaserScans at once: ``names[index[i]]`` is scan i's frame, ``stamps``
        ``(k,)`` its ``header.stamp`` (0: none), ``times`` ``(k,)`` its log time; returns the
        frames' indices ``(k,)`` int64."""
        ids = np.array([self.ids.index(n) for n in names] or [0], dtype=np.int64)[index]
        for f, n in zip(*np.unique(ids, return_counts=True)):
            self.messages["scan", int(f)] += int(n)
        lag = np.where(stamps > 0, stamps - times, 0).astype("=i8")
        self.lags["scan"].frombytes(lag.tobytes())
        return ids

    def tf_static_handler(self, mt: ros2.MessageType, on_bad):
        """The handler of ``/tf_static`` messages; ``on_bad()`` counts one that does not
        decode. A transform with a NaN or infinite field is kept out, and noted (in
        ``non_finite``, by child frame) to say why its frame is not placed; the message's
        other transforms are used."""
        def handle(t, pt, data):
            try:
                found = mt.decode(bytes(data))["transforms"]
            except (ros2.DecodeError, ValueError, KeyError, TypeError):
                on_bad()
                return
            for i, ts in enumerate(found):
                try:
                    parent, child, _stamp, rigid = transform_of(ts, i)
                except NonFiniteTransform as exc:
                    self.non_finite.setdefault(exc.child, str(exc))
                    continue
                except (ValueError, KeyError, TypeError):
                    on_bad()
                    return
                self._add_static(parent, child, rigid)

        return handle

    def _add_static(self, parent: str, child: str, rigid: Rigid) -> None:
        old = self.static.get(child)
        versions = 1
        if old is not None:
            same = (old.parent == parent and np.array_equal(old.rigid.rotation, rigid.rotation)
                    and np.array_equal(old.rigid.translation, rigid.translation))
            versions = old.versions + (not same)
        self.static[child] = StaticTransform(parent, rigid, versions)


def config_transform(pose) -> Rigid:
    """A ``frames.static`` entry as a transform parent <- frame."""
    return Rigid.from_pose(pose.x, pose.y, pose.z, math.radians(pose.roll_deg),
                           math.radians(pose.pitch_deg), math.radians(pose.yaw_deg))


@dataclass(frozen=True)
class Placement:
    """How one frame is carried into the map frame: ``transform`` (map <- frame) composed along
    ``chain`` (from the map frame down to the frame), each link given by ``via`` (``/tf_static``
    or ``config``)."""

    frame: str
    transform: Rigid
    chain: tuple[str, ...]
    via: tuple[str, ...] = field(default=())

    def describe(self) -> str:
        links = " -> ".join(self.chain)
        kinds = sorted(set(self.via))
        return f"{links} ({' and '.join(kinds)})"


def _walk(frame: str, map_frame: str, parents) -> tuple[list[tuple[str, str, Rigid, str]], str]:
    """Up from ``frame`` by ``parents(x) -> (parent, transform, via) | None``: the links
    ``(child, parent, transform, via)`` walked and the frame the walk ended at (``map_frame``
    when it arrived). Raises ``UserError`` on a loop."""
    links, seen, x = [], {frame}, frame
    while x != map_frame:
        up = parents(x)
        if up is None:
            return links, x
        parent, rigid, via = up
        links.append((x, parent, rigid, via))
        if parent in seen:
            loop = " -> ".join([lk[0] for lk in links] + [parent])
            raise UserError(f"the static transforms form a loop ({loop})")
        seen.add(parent)
        x = parent
    return links, x


def resolve(frame: str, static: dict[str, StaticTransform], cfg: Config
            ) -> tuple[Placement | None, str]:
    """The placement of ``frame`` in the map frame: by the log's ``/tf_static`` chain when it
    reaches the map, else with the config's ``frames.static`` poses first (the log's static
    transforms filling the frames the config does not name). ``(None, root)`` when neither
    reaches it, ``root`` being where the static chain ends."""
    map_frame, poses = cfg.frames.map_frame, cfg.frames.static

    def log_only(x):
        s = static.get(x)
        return (s.parent, s.rigid, "/tf_static") if s is not None else None

    def config_first(x):
        if x in poses:
            return poses[x].parent or map_frame, config_transform(poses[x]), "config"
        return log_only(x)

    root = ""
    for parents in (log_only, config_first):
        links, end = _walk(frame, map_frame, parents)
        if end == map_frame:
            rigid = Rigid.identity()
            try:
                for _child, _parent, r, _via in reversed(links):
                    rigid = rigid.compose(r)
            except ValueError as exc:  # finite links whose product overflows (1e300 m)
                raise UserError(f"the static transforms that place {frame!r} in {map_frame!r} "
                                f"do not compose to a finite transform ({exc})") from None
            chain = tuple([map_frame] + [lk[0] for lk in reversed(links)])
            return Placement(frame, rigid, chain, tuple(lk[3] for lk in reversed(links))), ""
        root = root or end
    return None, root


def _moving_path(frame: str, static: dict[str, StaticTransform], cfg: Config,
                 moving: set[tuple[str, str]]) -> list[tuple[str, str]] | None:
    """The ``/tf`` links ``(parent, child)`` of a chain from ``frame`` to the map frame through
    static, configured and moving links (breadth first), or None when there is none."""
    ups: dict[str, set[tuple[str, bool]]] = {}
    for child, s in static.items():
        ups.setdefault(child, set()).add((s.parent, False))
    for child, pose in cfg.frames.static.items():
        ups.setdefault(child, set()).add((pose.parent or cfg.frames.map_frame, False))
    for parent, child in moving:
        ups.setdefault(child, set()).add((parent, True))
    prev: dict[str, tuple[str, bool] | None] = {frame: None}
    queue = [frame]
    for x in queue:
        if x == cfg.frames.map_frame:
            path, y = [], x
            while prev[y] is not None:
                child, is_moving = prev[y]
                if is_moving:
                    path.append((y, child))
                y = child
            return path
        for parent, is_moving in sorted(ups.get(x, ())):
            if parent not in prev:
                prev[parent] = (x, is_moving)
                queue.append(parent)
    return None


def refusal(path: str, cfg: Config, role: str, frame: str, root: str,
            static: dict[str, StaticTransform],
            non_finite: dict[str, str] | None = None) -> UserError:
    """The one-line error for a frame no static transform places in the map frame
    (``non_finite``: the ``/tf_static`` transforms left out as not finite, by child)."""
    map_frame = cfg.frames.map_frame
    what = f"the {ROLE_WORDS[role]} on {getattr(cfg.topics, role)} are in frame {frame!r}"
    example = (f"frames.static: {{{frame}: {{parent: {map_frame}, x: ..., y: ..., z: ..., "
               "yaw_deg: ...}}")
    moving = None
    if cfg.topics.tf:  # read only now, to say why
        moving = _moving_path(frame, static, cfg, moving_edges(path, cfg.topics.tf))
    if moving:
        links = ", ".join(f"{p} -> {c}" for p, c in moving)
        return UserError(
            f"{path}: {what}, which reaches the map frame {map_frame!r} only through the moving "
            f"{cfg.topics.tf} ({links}): the learner's sensor does not move, so its pose must be "
            f"static: publish it on {cfg.topics.tf_static}, or give it in the config ({example})")
    bad = (non_finite or {}).get(root or frame) or (non_finite or {}).get(frame)
    if bad:
        why = f"its transform on {cfg.topics.tf_static} is left out: {bad}"
    elif not static:
        why = f"the log has no transforms on {cfg.topics.tf_static}"
    elif root and root != frame:
        why = f"its static chain ends at {root!r}, which nothing places in {map_frame!r}"
    else:
        why = f"no transform on {cfg.topics.tf_static} has it as its child"
    if frame.startswith("/") and (frame.lstrip("/") == map_frame or frame.lstrip("/") in static):
        why += f"; ROS 2 frame ids have no leading '/': {frame.lstrip('/')!r} is known"
    return UserError(
        f"{path}: {what}, which no static transform places in the map frame {map_frame!r} "
        f"({why}): publish the sensor's static transform on {cfg.topics.tf_static}, or give "
        f"its pose in the config ({example})")


def _stamp_note(cfg: Config, role: str, sf: SensorFrames, d: float) -> tuple[str, dict]:
    """A note on messages whose ``header.stamp`` is far from their log time."""
    tol = cfg.ingest.stamp_tolerance if cfg.ingest.stamp_tolerance is not None else d
    lags = np.frombuffer(sf.lags[role], dtype=np.int64)
    far = int(np.count_nonzero(np.abs(lags) > int(round(tol * NS)))) if lags.size else 0
    rec = {"stamp_tolerance_s": tol, "stamp_far": far,
           "max_stamp_lag_s": float(np.abs(lags).max() / NS) if lags.size else 0.0}
    if not far:
        return "", rec
    return (f"{far} of {lags.size} {ROLE_WORDS[role]} on {getattr(cfg.topics, role)} have a "
            f"header.stamp more than {tol:g} s from their log time (up to "
            f"{rec['max_stamp_lag_s']:.3g} s; ingest.stamp_tolerance): their header.stamp is "
            "used; check the recording machine's clock"), rec


def _frame_placements(path: str, cfg: Config, role: str, sf: SensorFrames
                      ) -> tuple[dict[int, Placement | None], list[str], dict]:
    """Every frame the role's messages used: its placement (None: the map frame, or the empty
    one, taken as it), the notes to give and a record per frame. Raises ``UserError`` for a
    frame that cannot be placed."""
    topic = getattr(cfg.topics, role)
    used = sorted(f for (r, f), n in sf.messages.items() if r == role and n)
    places, notes, record = {}, [], {}
    for f in used:
        name, n = sf.ids.names[f], sf.messages[role, f]
        if f in (MAP, EMPTY):
            places[f] = None
            record[name] = {"messages": n, "placed_by": "map frame" if f == MAP else
                            "empty frame_id, taken as the map frame"}
            if f == EMPTY:
                notes.append(f"{n} {ROLE_WORDS[role]} on {topic} have an empty header.frame_id: "
                             f"taken as the map frame {cfg.frames.map_frame!r}")
            continue
        placement, root = resolve(name, sf.static, cfg)
        if placement is None:
            raise refusal(path, cfg, role, name, root, sf.static, sf.non_finite)
        places[f] = placement
        x, y, yaw = placement.transform.planar()
        record[name] = {"messages": n, "placed_by": placement.describe(),
                        "pose": [x, y, float(placement.transform.translation[2]),
                                 math.degrees(yaw)],
                        "tilt_deg": math.degrees(placement.transform.tilt())}
        notes += _chain_notes(cfg, placement, sf.static)
    return places, notes, record


def _chain_notes(cfg: Config, placement: Placement, static: dict[str, StaticTransform]
                 ) -> list[str]:
    """Notes on a chain: transforms that changed during the log, quaternions that were not
    unit, config poses the log's own transforms made unnecessary."""
    notes = []
    for child in placement.chain[1:]:
        s = static.get(child)
        if s is not None and s.versions > 1:
            notes.append(f"the {cfg.topics.tf_static} transform of {child!r} changes during the "
                         f"log ({s.versions} versions): the last one is used")
        if child in cfg.frames.static and "config" not in placement.via:
            notes.append(f"frames.static.{child} is not used: the log's {cfg.topics.tf_static} "
                         f"places {child!r} in {cfg.frames.map_frame!r}")
    if placement.transform.norm_error > 1e-3:
        notes.append(f"a rotation on the chain of {placement.frame!r} is not a unit quaternion "
                     f"(off by {placement.transform.norm_error:.3g}): normalised")
    return notes


def _carry(places: dict[int, Placement | None], frame: np.ndarray, xy: np.ndarray,
           z: np.ndarray | None) -> np.ndarray:
    """The points ``xy (m, 2)`` (heights ``z (m,)``, None: 0) of frames ``frame (m,)`` in the
    map frame ``(m, 2)``: each through its frame's placement, as 3D points projected on the
    map's plane."""
    out = np.array(xy, dtype=np.float64).reshape(-1, 2)
    for f, placement in places.items():
        if placement is None:
            continue
        sel = np.flatnonzero(frame == f)
        if not sel.size:
            continue
        p = np.column_stack([out[sel], np.zeros(sel.size) if z is None else z[sel]])
        out[sel] = placement.transform.apply(p)[:, :2]
    return out


LISTENER_CELLS = 2.0  # a range frame farther than this many cells from the listener: refused


def _listener_key(cfg: Config) -> str:
    """The config key that places the listener."""
    if cfg.domain.kind == "corridor":
        return "domain.corridor.listener"
    return "domain.patrol.hiding_spot, or the map's 'H'"


def _check_listener(path: str, cfg: Config, domain, role: str, sf: SensorFrames,
                    places: dict[int, Placement | None]) -> None:
    """Refuse a range frame that its transforms put far from the listener: the range finder
    is the learner's and sits where it listens, so a frame more than :data:`LISTENER_CELLS`
    cells (of ``domain.cell_size``) from the hiding spot (a mount's offset is centimetres)
    means the hiding spot or the transform is wrong; taken as it is, most sightings would fall
    out of view and be left out, and the rest be misplaced."""
    listener = np.asarray(domain.geometry.listener, dtype=np.float64)
    tolerance = LISTENER_CELLS * cfg.domain.cell_size
    for placement in places.values():
        if placement is None:
            continue
        x, y, _ = placement.transform.planar()
        far = math.hypot(x - listener[0], y - listener[1])
        if far <= tolerance:
            continue
        fix = (f"frames.static.{placement.frame}" if "config" in placement.via
               else f"the transform on {cfg.topics.tf_static}")
        raise UserError(
            f"{path}: the {ROLE_WORDS[role]} on {getattr(cfg.topics, role)} are in frame "
            f"{placement.frame!r}, which {placement.describe()} puts at ({x:.2f}, {y:.2f}) m in "
            f"{cfg.frames.map_frame!r}, {far:.1f} m from the listener at ({listener[0]:g}, "
            f"{listener[1]:g}) m ({_listener_key(cfg)}): the range finder sits where the learner "
            f"listens (within {LISTENER_CELLS:g} cells of {cfg.domain.cell_size:g} m), so one of "
            f"them is wrong: set the hiding spot to where the learner listened, or correct {fix}")


def _left_out_note(cfg: Config, role: str, counts: dict[str, int], total: int) -> str:
    """The warning for sightings left out, by where they fell (``counts``)."""
    parts = [f"{counts[k]} {label}" for k, label in
             (("off_map", "off the map"), ("on_wall", "on walls or cells the patroller cannot "
              "enter"), ("out_of_view", "in hallway cells out of its view")) if counts[k]]
    if not parts:
        return ""
    return (f"sightings left out, farther than frames.view_margin ({cfg.frames.view_margin:g} m) "
            f"from every cell the range finder sees: {', '.join(parts)} (of {total} from "
            f"{getattr(cfg.topics, role)}); a wrong frame or map?")


def place_sightings(path: str, cfg: Config, domain, sf: SensorFrames, role: str,
                    t: np.ndarray, xy: np.ndarray, frame: np.ndarray, z: np.ndarray | None,
                    d: float) -> tuple[np.ndarray, np.ndarray, list[str], dict]:
    """The sightings of ``role`` (``range`` or ``scan``), times ``t (m,)`` and points
    ``xy (m, 2)`` in their frames ``frame (m,)`` (heights ``z (m,)``, None: in their frame's
    plane), in the map frame: the times and points ``(k,)``, ``(k, 2)`` kept (in view), the
    notes (warnings) and the ``frames`` record of the ingest's meta. Raises ``UserError`` for
    a frame that cannot be placed (``d``: the epoch duration, the default stamp tolerance)."""
    try:
        places, notes, record = _frame_placements(path, cfg, role, sf)
    except UserError as exc:
        msg = str(exc)
        raise UserError(msg if msg.startswith(f"{path}: ") else f"{path}: {msg}") from None
    _check_listener(path, cfg, domain, role, sf, places)
    stamp_note, stamps = _stamp_note(cfg, role, sf, d)
    notes += [stamp_note] if stamp_note else []
    xy_map = _carry(places, np.asarray(frame, dtype=np.int64), xy, z)
    codes = np.full(xy_map.shape[0], IN_VIEW, dtype=np.int8)  # non-finite: cleaned later
    finite = np.flatnonzero(np.isfinite(xy_map).all(axis=1))
    codes[finite] = sighting_places(domain, xy_map[finite], cfg.frames.view_margin)
    counts = {name: int(np.count_nonzero(codes == c)) for c, name in PLACE_NAMES.items()}
    note = _left_out_note(cfg, role, counts, int(codes.size))
    notes += [note] if note else []
    keep = codes == IN_VIEW
    rec = {"topic": getattr(cfg.topics, role), "map_frame": cfg.frames.map_frame,
           "frames": record, **stamps, "sightings": int(codes.size), "left_out": counts,
           "view_margin": cfg.frames.view_margin}
    return np.asarray(t)[keep], xy_map[keep], notes, rec


def place_source(path: str, cfg: Config, domain, col, source: str, t: np.ndarray,
                 xy: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray, list[str], dict | None]:
    """:func:`place_sightings` of the range source the ingest used (``sightings``, ``scan`` or
    ``none``) from the collector ``col``: times ``(k,)``, map-frame points ``(k, 2)``, notes,
    the ``frames`` record (None without a range source)."""
    if source == "none":
        return t, xy, [], None
    sf = col.frames
    if source == "sightings":
        role, z = "range", np.frombuffer(sf.range_z, np.float64)
        frame = np.frombuffer(sf.range_frame, np.int64)
    else:
        role, z, frame = "scan", None, np.frombuffer(col.scan_frame, np.int64)
    return place_sightings(path, cfg, domain, sf, role, t, xy, frame, z, d)
