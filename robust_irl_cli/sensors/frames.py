"""Rigid transforms between frames (as ROS's tf2 composes them) and where sightings land.

Pure numpy. A :class:`Rigid` maps points of a child frame into its parent frame,
``p_parent = R(q) p_child + t``, with ``q`` a unit quaternion ``(x, y, z, w)`` as in
``geometry_msgs/Quaternion``: a ``geometry_msgs/TransformStamped`` whose ``header.frame_id``
is the parent and whose ``child_frame_id`` is the child is exactly such a transform.
Composition follows the chain: ``T_map_laser = T_map_base.compose(T_base_laser)``.

:func:`sighting_places` says where map-frame points fall on a domain: in view of the range
finder, in a hallway cell it does not see, on a wall, or off the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..domains import Domain
from ..domains.grid import cell_of_point


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product ``a b`` of quaternions ``(..., 4)`` in ``(x, y, z, w)`` order: the
    rotation ``b`` first, then ``a``."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The unit quaternion ``(4,)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (radians; ROS's
    roll-pitch-yaw, tf2's ``Quaternion.setRPY``)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy,
                     cr * cp * cy + sr * sp * sy])


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """The ``(3, 3)`` rotation of the unit quaternion ``q`` ``(4,)`` ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True, eq=False)
class Rigid:
    """``p_parent = R(rotation) p_child + translation``.

    Attributes:
        rotation: ``(4,)`` quaternion ``(x, y, z, w)``; any finite non-zero one is accepted and
            stored normalised (tf2 normalises too), see :attr:`norm_error`.
        translation: ``(3,)`` metres.
        norm_error: ``| |q| - 1 |`` of the quaternion as given (0 for one built here).
    """

    rotation: np.ndarray
    translation: np.ndarray
    norm_error: float = 0.0

    def __post_init__(self):
        q = np.array(self.rotation, dtype=np.float64).reshape(-1)
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if q.shape != (4,) or t.shape != (3,):
            raise ValueError(f"a rigid transform needs a (4,) quaternion and a (3,) translation, "
                             f"got {q.shape} and {t.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
            raise ValueError("a rigid transform must be finite")
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise ValueError("a rotation quaternion must not be zero")
        q.flags.writeable = t.flags.writeable = False
        object.__setattr__(self, "rotation", q if n == 1.0 else q / n)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "norm_error", max(float(self.norm_error), abs(n - 1.0)))

    @classmethod
    def identity(cls) -> Rigid:
        return cls(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))

    @classmethod
    def from_pose(cls, x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0,
                  yaw: float = 0.0) -> Rigid:
        """A child at ``(x, y, z)`` metres of its parent, turned by roll-pitch-yaw (radians)."""
        return cls(quaternion_from_rpy(roll, pitch, yaw), np.array([x, y, z], dtype=np.float64))

    def compose(self, inner: Rigid) -> Rigid:
        """``self`` after ``inner``: with ``self`` = parent <- a and ``inner`` = a <- child, the
        transform parent <- child."""
        q = quaternion_product(self.rotation, inner.rotation)
        t = self.translation + self.matrix() @ inner.translation
        return Rigid(q, t, max(self.norm_error, inner.norm_error))

    def inverse(self) -> Rigid:
        """child <- parent."""
        qi = self.rotation * np.array([-1.0, -1.0, -1.0, 1.0])
        return Rigid(qi, -(rotation_matrix(qi) @ self.translation), self.norm_error)

    def matrix(self) -> np.ndarray:
        """``R`` ``(3, 3)``."""
        return rotation_matrix(self.rotation)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points ``(m, 3)`` of the child frame in the parent frame ``(m, 3)``."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p @ self.matrix().T + self.translation

    def planar(self) -> tuple[float, float, float]:
        """``(x, y, yaw)``: where the child's origin is on the parent's xy plane and where its x
        axis points there (radians counter-clockwise from the parent's x)."""
        r = self.matrix()
        return float(self.translation[0]), float(self.translation[1]), math.atan2(r[1, 0], r[0, 0])

    def tilt(self) -> float:
        """Radians between the child's z axis and the parent's (0: the child's xy plane is
        level)."""
        return math.acos(max(-1.0, min(1.0, float(self.matrix()[2, 2]))))


IN_VIEW, OUT_OF_VIEW, ON_WALL, OFF_MAP = 0, 1, 2, 3
PLACE_NAMES = {OUT_OF_VIEW: "out_of_view", ON_WALL: "on_wall", OFF_MAP: "off_map"}
CHUNK = 1 << 16  # points placed at a time (bounded working memory)


def _probe_offsets(margin: float, cell: float, yaw: float) -> np.ndarray:
    """Offsets ``(P, 2)`` in the map frame of a lattice over the square ``[-margin, margin]^2``
    of the grid frame, at most one cell apart: a point's square touches a cell iff one of its
    probes lies in it."""
    k = int(math.ceil(margin / cell)) if margin > 0 else 0
    u = np.linspace(-margin, margin, 2 * k + 1)
    g = np.stack(np.meshgrid(u, u, indexing="ij"), axis=-1).reshape(-1, 2)
    c, s = math.cos(yaw), math.sin(yaw)
    return g @ np.array([[c, s], [-s, c]])


def sighting_places(domain: Domain, xy: np.ndarray, margin: float) -> np.ndarray:
    """Where each map-frame point ``xy (m, 2)`` falls, ``(m,)`` int8: :data:`IN_VIEW` when the
    square of half-side ``margin`` metres round it touches a cell the range finder sees
    (``domain.geometry.in_view``), else :data:`OUT_OF_VIEW` when it touches a hallway cell,
    else :data:`ON_WALL` when it touches the grid, else :data:`OFF_MAP`."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    shape = domain.grid_shape
    origin = domain.grid.origin if domain.grid is not None else (0.0, 0.0, 0.0)
    walk = np.zeros(shape, dtype=bool)
    walk[domain.cells[:, 0], domain.cells[:, 1]] = True
    seen = np.zeros(shape, dtype=bool)
    cells = domain.cells[domain.geometry.in_view]
    seen[cells[:, 0], cells[:, 1]] = True
    probes = _probe_offsets(float(margin), domain.cell_size, float(origin[2]))
    out = np.empty(xy.shape[0], dtype=np.int8)
    for lo in range(0, xy.shape[0], CHUNK):
        p = xy[lo:lo + CHUNK, None, :] + probes  # (c, P, 2)
        row, col = cell_of_point(p, shape, domain.cell_size, origin)
        inside = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
        r, c = np.where(inside, row, 0), np.where(inside, col, 0)
        code = np.full(p.shape[0], OFF_MAP, dtype=np.int8)
        code[inside.any(axis=1)] = ON_WALL
        code[(inside & walk[r, c]).any(axis=1)] = OUT_OF_VIEW
        code[(inside & seen[r, c]).any(axis=1)] = IN_VIEW
        out[lo:lo + CHUNK] = code
    return out
