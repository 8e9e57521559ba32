"""The ``frames`` config section: the map frame learning works in, and sensors' fixed poses.

A sighting or scan is carried into the map frame by the log's ``/tf_static`` transforms when
they reach it, else by the poses given here (``static``), else refused; see docs/frames.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError, escape_key
from .schema import spec


@dataclass(frozen=True)
class StaticPose:
    """A frame's fixed pose in its ``parent`` frame, as a ``/tf_static`` transform from
    ``parent`` would give it: where its origin is (metres) and how it is turned (degrees,
    ROS's roll-pitch-yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)``)."""

    parent: str = spec("", help="the frame the pose is given in; empty: frames.map_frame")
    x: float = spec(0.0, help="metres")
    y: float = spec(0.0, help="metres")
    z: float = spec(0.0, help="metres (height; dropped when the point is projected on the map)")
    yaw_deg: float = spec(0.0, help="degrees counter-clockwise about z (0: facing the parent's x)")
    pitch_deg: float = spec(0.0, help="degrees about y (a tilt: positive points x down)")
    roll_deg: float = spec(0.0, help="degrees about x")


@dataclass(frozen=True)
class FramesConfig:
    """Frames: learning works in the map frame (``map_frame``). A sighting
    (``geometry_msgs/PointStamped``) or a scan (``sensor_msgs/LaserScan``) stamped with
    another ``header.frame_id`` is carried into it by the chain of the log's ``/tf_static``
    transforms (``topics.tf_static``) when one reaches the map frame, else by the poses of
    ``static`` (which may lean on the log's static transforms for the frames they do not
    name), else refused. A frame that reaches the map only through the moving ``/tf``
    (``topics.tf``) is refused: the learner's sensor does not move. An empty ``frame_id`` is
    taken as the map frame, with a warning. Sightings that land off the map, on a wall or
    outside the range finder's field of view are left out and counted. Written as
    ``static: {base_laser: {parent: base_link, x: 0.2, z: 0.3, yaw_deg: 90}}``."""

    map_frame: str = spec("map", help="the frame the domain's map and learning are in")
    static: dict[str, StaticPose] = spec(
        {}, help="fixed poses by frame name, for frames the log's /tf_static does not carry to "
        "the map: each {parent (empty: map_frame), x, y, z (metres), yaw_deg, pitch_deg, "
        "roll_deg (degrees, R = Rz(yaw) Ry(pitch) Rx(roll) as ROS's)}, all 0 unless given",
    )
    view_margin: float = spec(
        0.25, help="ingest: a sighting within this many metres of a cell the range finder sees "
        "counts as in view (a sighting's position noise at the field of view's edge); farther "
        "ones, and those off the map or on walls, are left out and counted", min=0,
    )

    def check(self, path: str) -> None:
        p = f"{path}." if path else ""
        if not self.map_frame:
            raise ConfigError(f"{p}map_frame: must not be empty")
        for name, pose in self.static.items():
            key = f"{p}static.{escape_key(name)}"
            if not name:
                raise ConfigError(f"{p}static: a frame name must not be empty")
            if name == self.map_frame:
                raise ConfigError(f"{key}: is the map frame, which has no pose of its own")
            if (pose.parent or self.map_frame) == name:
                raise ConfigError(f"{key}.parent: a frame cannot be placed in itself")
        self._check_loops(p)

    def _check_loops(self, p: str) -> None:
        """No chain of ``static`` parents may come back to where it started."""
        for start in self.static:
            seen, frame = [start], start
            while frame in self.static:
                frame = self.static[frame].parent or self.map_frame
                if frame == start:
                    loop = " -> ".join(escape_key(f) for f in seen + [start])
                    raise ConfigError(f"{p}static.{escape_key(start)}: the parents form a loop "
                                      f"({loop})")
                if frame in seen:
                    break  # a loop that does not pass through start: found from its own start
                seen.append(frame)
