"""Scene geometry: oriented boxes, bins, poses and vectorised ray casting / height queries.

Every solid is a box turned about the world z axis (``yaw``); the table is the plane z = 0. Poses are
``(x, y, z, qx, qy, qz, qw)`` tuples (m, unit quaternion, scalar last) or 4x4 homogeneous matrices.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Pose7 = tuple[float, float, float, float, float, float, float]

__all__ = [
    "Bin",
    "Box",
    "FloatArray",
    "Pose7",
    "Vec3",
    "heights",
    "look_at",
    "matrix_to_pose",
    "pose_to_matrix",
    "ray_box",
    "raycast",
    "rot_z",
    "top_down_rotation",
]


def _floats(value: Iterable[Any], n: int, name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in value)
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be {n} finite numbers, got {out!r}")
    return out


def rot_z(yaw: float) -> FloatArray:
    """Rotation matrix (3, 3) about z by ``yaw`` rad."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def top_down_rotation(x_axis: ArrayLike) -> FloatArray:
    """TCP rotation (3, 3) for a top-down grasp: z = (0, 0, -1), x = ``x_axis`` made horizontal, y = z x x.

    Columns are the TCP axes in the world; the result is right-handed (det +1).
    """
    x = np.asarray(x_axis, dtype=float).copy()
    x[2] = 0.0
    norm = float(np.linalg.norm(x))
    if norm < 1e-9:
        raise ValueError("top-down grasp axis must have a horizontal component")
    x /= norm
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def pose_to_matrix(pose: Sequence[float]) -> FloatArray:
    """``(x, y, z, qx, qy, qz, qw)`` -> (4, 4) homogeneous transform (the quaternion is normalized)."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (7,):
        raise ValueError(f"pose must have 7 numbers, got shape {p.shape}")
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(p[3:]).as_matrix()
    t[:3, 3] = p[:3]
    return t


def matrix_to_pose(t: ArrayLike) -> Pose7:
    """(4, 4) transform -> ``(x, y, z, qx, qy, qz, qw)`` with qw >= 0."""
    m = np.asarray(t, dtype=float)
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    x, y, z = (float(v) + 0.0 for v in m[:3, 3])  # + 0.0 turns -0.0 into 0.0
    qx, qy, qz, qw = (float(v) + 0.0 for v in q)
    return (x, y, z, qx, qy, qz, qw)


def look_at(position: ArrayLike, target: ArrayLike, right_hint: ArrayLike) -> FloatArray:
    """Optical-frame pose (4, 4) in the world for a camera at ``position`` looking at ``target``.

    REP 103 optical convention: z forward (towards ``target``), x right, y down. ``right_hint`` is the world
    direction the image's x axis should follow as closely as possible (it is projected onto the image
    plane), e.g. the pick bin's long axis.
    """
    c = np.asarray(position, dtype=float)
    z = np.asarray(target, dtype=float) - c
    z /= np.linalg.norm(z)
    a = np.asarray(right_hint, dtype=float)
    x = a - float(a @ z) * z
    norm = float(np.linalg.norm(x))
    if norm < 1e-6:
        raise ValueError("right_hint is parallel to the viewing direction")
    x /= norm
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    t[:3, 3] = c
    return t


@dataclass(frozen=True)
class Box:
    """A solid box turned by ``yaw`` about the world z axis.

    Attributes:
        centre: (3,) m, world position of the box centre.
        size: (3,) m, full edge lengths along the box's own x, y, z (z stays vertical).
        yaw: rad, rotation about world z.
    """

    centre: Vec3
    size: Vec3
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _floats(self.centre, 3, "Box.centre"))
        object.__setattr__(self, "size", _floats(self.size, 3, "Box.size"))
        if min(self.size) <= 0:
            raise ValueError(f"Box.size must be positive, got {self.size!r}")
        if not math.isfinite(self.yaw):
            raise ValueError("Box.yaw must be finite")
        object.__setattr__(self, "yaw", float(self.yaw))

    @property
    def top(self) -> float:
        """m, z of the top face."""
        return self.centre[2] + 0.5 * self.size[2]

    @property
    def bottom(self) -> float:
        """m, z of the bottom face."""
        return self.centre[2] - 0.5 * self.size[2]

    @property
    def rotation(self) -> FloatArray:
        """(3, 3) box axes in the world (columns)."""
        return rot_z(self.yaw)

    def footprint(self) -> FloatArray:
        """(4, 2) m, world xy corners of the box's footprint, counter-clockwise."""
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ self.rotation[:2, :2].T + np.array(self.centre[:2])

    def corners(self) -> FloatArray:
        """(8, 3) m, world corners: the footprint at the bottom, then at the top."""
        fp = self.footprint()
        return np.vstack([np.column_stack([fp, np.full(4, z)]) for z in (self.bottom, self.top)])

    def covers(self, x: ArrayLike, y: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether the footprint (grown by ``margin`` m) contains the world points (x, y); edges included."""
        dx = np.asarray(x, dtype=float) - self.centre[0]
        dy = np.asarray(y, dtype=float) - self.centre[1]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        return (np.abs(lx) <= 0.5 * self.size[0] + margin) & (np.abs(ly) <= 0.5 * self.size[1] + margin)

    def as_obstacle(self) -> tuple[float, float, float, float, float, float]:
        """``(cx, cy, cz, sx, sy, sz)`` for ``obstacles.boxes``; only for axis-aligned boxes (yaw 0)."""
        if abs(math.remainder(self.yaw, math.pi / 2)) > 1e-12:
            raise ValueError(f"box with yaw {self.yaw} is not axis aligned")
        sx, sy, sz = self.size
        if abs(math.remainder(self.yaw, math.pi)) > 1e-12:  # a quarter turn swaps x and y
            sx, sy = sy, sx
        return (*self.centre, sx, sy, sz)

    def to_dict(self) -> dict[str, Any]:
        return {"centre": list(self.centre), "size": list(self.size), "yaw": self.yaw}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Box:
        return cls(tuple(d["centre"]), tuple(d["size"]), float(d.get("yaw", 0.0)))  # type: ignore[arg-type]


@dataclass(frozen=True)
class Bin:
    """An open-top box standing on the table: a floor slab and four walls.

    Attributes:
        centre: (2,) m, world xy of the inner centre.
        inner_size: (2,) m, inner length along the bin's x and y.
        wall_height: m, rim height above the table.
        wall_thickness: m.
        floor_thickness: m; objects rest on z = ``floor_thickness``; 0: the bin has no floor of its own and
            its objects lie on the table.
        yaw: rad about world z.
    """

    centre: tuple[float, float]
    inner_size: tuple[float, float]
    wall_height: float
    wall_thickness: float = 0.01
    floor_thickness: float = 0.01
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _floats(self.centre, 2, "Bin.centre"))
        object.__setattr__(self, "inner_size", _floats(self.inner_size, 2, "Bin.inner_size"))
        for name in ("wall_height", "wall_thickness", "floor_thickness"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and (value > 0 or (name == "floor_thickness" and value == 0))):
                raise ValueError(f"Bin.{name} must be positive, got {value!r}")
            object.__setattr__(self, name, value)
        if self.floor_thickness >= self.wall_height:
            raise ValueError("Bin.floor_thickness must be below the wall height")
        if min(self.inner_size) <= 0:
            raise ValueError("Bin.inner_size must be positive")

    @property
    def floor_top(self) -> float:
        """m, z of the floor's upper face (where objects rest)."""
        return self.floor_thickness

    @property
    def rim(self) -> float:
        """m, z of the wall tops."""
        return self.wall_height

    @property
    def outer_size(self) -> tuple[float, float]:
        """m, outer length along the bin's x and y."""
        return (self.inner_size[0] + 2 * self.wall_thickness, self.inner_size[1] + 2 * self.wall_thickness)

    def inner(self) -> Box:
        """The space inside the walls from the table up to the rim, as a world box (its footprint is the
        floor's)."""
        return Box((*self.centre, 0.5 * self.wall_height), (*self.inner_size, self.wall_height), self.yaw)

    def walls(self) -> tuple[Box, ...]:
        """The walls at -x, +x (full outer length), -y, +y (inner length), as world boxes."""
        return self.solids()[-4:]

    def solid_names(self, prefix: str) -> tuple[str, ...]:
        """Words for each of ``solids()``: ``<prefix> floor``, ``<prefix> wall k``."""
        return (*((f"{prefix} floor",) if self.floor_thickness > 0 else ()),
                *(f"{prefix} wall {k}" for k in range(4)))

    def solids(self) -> tuple[Box, ...]:
        """Floor (none when ``floor_thickness`` is 0), then the walls at -x, +x (full outer length), -y, +y
        (inner length), as world boxes."""
        ix, iy = self.inner_size
        t, h, f = self.wall_thickness, self.wall_height, self.floor_thickness
        rot = rot_z(self.yaw)[:2, :2]
        centre = np.array(self.centre)
        local = [
            ((0.0, 0.0, 0.5 * f), (ix, iy, f)),
            ((-0.5 * (ix + t), 0.0, 0.5 * h), (t, iy + 2 * t, h)),
            ((0.5 * (ix + t), 0.0, 0.5 * h), (t, iy + 2 * t, h)),
            ((0.0, -0.5 * (iy + t), 0.5 * h), (ix, t, h)),
            ((0.0, 0.5 * (iy + t), 0.5 * h), (ix, t, h)),
        ]
        boxes = []
        if f == 0:
            local = local[1:]
        for (lx, ly, lz), size in local:
            xy = rot @ np.array([lx, ly]) + centre
            boxes.append(Box((float(xy[0]), float(xy[1]), lz), size, self.yaw))
        return tuple(boxes)

    def to_dict(self) -> dict[str, Any]:
        return {
            "centre": list(self.centre),
            "inner_size": list(self.inner_size),
            "wall_height": self.wall_height,
            "wall_thickness": self.wall_thickness,
            "floor_thickness": self.floor_thickness,
            "yaw": self.yaw,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Bin:
        return cls(
            tuple(d["centre"]),  # type: ignore[arg-type]
            tuple(d["inner_size"]),  # type: ignore[arg-type]
            float(d["wall_height"]),
            float(d["wall_thickness"]),
            float(d["floor_thickness"]),
            float(d.get("yaw", 0.0)),
        )


def heights(x: ArrayLike, y: ArrayLike, boxes: Iterable[Box]) -> FloatArray:
    """m, top of the highest box whose footprint covers each (x, y); 0 (the table) where none does.

    ``x`` and ``y`` broadcast together; the result has their broadcast shape.
    """
    xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    z = np.zeros(xa.shape)
    for box in boxes:
        z = np.where(box.covers(xa, ya), np.maximum(z, box.top), z)
    return z


def ray_box(origin: FloatArray, dirs: FloatArray, box: Box) -> FloatArray:
    """Entry parameter t (N,) of the rays ``origin + t * dirs[i]`` into ``box`` (slab method).

    Args:
        origin: (3,) m, world ray origin.
        dirs: (N, 3) world ray directions.

    Returns:
        (N,) t of the entry point; ``inf`` where the ray misses or starts inside the box.
    """
    rot = box.rotation
    o = rot.T @ (origin - np.array(box.centre))  # (3,) ray origin in box coordinates
    d = dirs @ rot  # (N, 3) = (R^T d_i) for every ray
    half = 0.5 * np.array(box.size)
    parallel = d == 0.0
    safe = np.where(parallel, 1.0, d)
    t1 = (-half - o) / safe
    t2 = (half - o) / safe
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    # A ray parallel to a slab is inside it for all t, or never.
    inside = np.abs(o) <= half
    lo = np.where(parallel, np.where(inside, -np.inf, np.inf), lo)
    hi = np.where(parallel, np.where(inside, np.inf, -np.inf), hi)
    t_near, t_far = lo.max(axis=1), hi.min(axis=1)
    hit = (t_near <= t_far) & (t_near > 0.0)
    return np.where(hit, t_near, np.inf)


def raycast(origin: ArrayLike, dirs: ArrayLike, boxes: Iterable[Box], table: bool = True) -> FloatArray:
    """First-hit ray parameter t (N,) of the rays ``origin + t * dirs[i]`` against boxes and the table.

    Args:
        origin: (3,) m, common ray origin in the world.
        dirs: (N, 3) ray directions in the world (not necessarily unit; t scales with them).
        boxes: solids to hit.
        table: also hit the plane z = 0 (from above).

    Returns:
        (N,) t of the nearest hit, ``inf`` where nothing is hit.
    """
    o = np.asarray(origin, dtype=float).reshape(3)
    d = np.asarray(dirs, dtype=float).reshape(-1, 3)
    t = np.full(d.shape[0], np.inf)
    if table and o[2] > 0:
        down = d[:, 2] < 0
        t = np.where(down, -o[2] / np.where(down, d[:, 2], -1.0), t)
    for box in boxes:
        t = np.minimum(t, ray_box(o, d, box))
    return t
