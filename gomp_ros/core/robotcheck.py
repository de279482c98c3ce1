"""The exact collision check of a trajectory with the robot's own geometry, independent of the planner's
model (its spheres, envelopes and linearizations).

Bodies: every arm link's collision mesh from the URDF (shoulder to wrist 3), the gripper's boxes and the
held object's box, each at the controller's interpolation (``check.hermite``, SUBSTEPS a period). Against:

- the table (z = 0): a mesh or box meets the plane only if one of its corners goes below it, so the lowest
  vertex is the exact test;
- every static box: coal's exact mesh-box (or box-box) collision, for the pairs whose bounding spheres
  meet;
- the height map (the raw cells without the picked object, as columns with the floor under them, within
  HEIGHT_TOL of noise): a body's surface is sampled so that every point of it lies within SAMPLE_DELTA of a
  sample (``spherefit.subdivide``), and a sample must be above every cell within SAMPLE_DELTA of it,
  lowered by SAMPLE_DELTA: a point of the surface inside a column would need a sample that fails, so nothing
  that penetrates the map passes (a surface nearer than SAMPLE_DELTA may fail). Samples are grouped (in
  cubes, the cubes in larger ones: ``Groups``), and a group whose box is above the highest cells under it is
  skipped whole, so a long link far above the map costs a few tests a step.

The held object starts where it lies, in contact with what it stands on: on the table it may go as low as it
starts (within TABLE_TOUCH: the start is a contact, which round-off puts on either side); over its own
(cleared) cells and
cells no higher than where a sample starts (``obstacles.CAP_SLIDE`` of noise) a sample may stay as low as it
starts; samples of its box that the map already holds at the grasp (the box is a bound of the sensed object)
are left out.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import coal
import numpy as np
from scipy.spatial import ConvexHull

from gomp_ros.core.collision import (
    ARM_LINKS,
    GRIPPER,
    TCP_FRAME,
    cached_arrays,
    coal_mesh,
    collision_meshes,
    geometry_key,
    gripper_triangles,
)
from gomp_ros.core.description import RobotDescription
from gomp_ros.core.geometry import FloatArray
from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.obstacles import CAP_SLIDE, block_tops
from gomp_ros.core.results import Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.spherefit import box_triangles, subdivide

SUBSTEPS = 4  # samples per controller period
SAMPLES_FORMAT = "samples/1"  # of the kept surface samples (their cache key has SAMPLE_DELTA, GROUP, OUTER too)
SAMPLE_DELTA = 0.0025  # m, every point of a body's surface is within this of one of its samples
HEIGHT_TOL = 0.003  # m below the raw height map (its noise)
GROUP = 0.03  # m, samples are grouped in cubes of this size (in the body's frame) for the broad phase
OUTER = 4  # groups a side of the outer groups
REACH_BLOCKS = 2  # blocks (obstacles.BLOCK cells each) around a group's centre that hold every cell it can reach
HELD = "held object"
TABLE_TOUCH = 0.001  # m the held object, which rests on the table at the pick, may touch it by (round-off)
_HELD_GROUPS: dict[bytes, Groups] = {}  # a held box's samples


@dataclass(frozen=True)
class HeldObject:
    """The held object as a box fixed to the TCP: centre (3,) m and rotation (3, 3) in the TCP frame, size
    (3,) m."""

    centre: FloatArray
    rotation: FloatArray
    size: FloatArray

    def placement(self) -> FloatArray:
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = self.rotation, self.centre
        return t


@dataclass(eq=False)
class _Body:
    """One rigid body: its frame on the robot, the corners of its surface (V, 3) and its coal geometry placed
    at ``placement`` (4, 4) in that frame, a bounding sphere, and (built when first needed) its surface
    samples in groups."""

    name: str
    frame: str
    corners: FloatArray
    triangles: FloatArray
    shape: coal.CollisionGeometry
    placement: FloatArray
    centre: FloatArray = field(init=False)
    radius: float = field(init=False)
    hull: FloatArray = field(init=False)
    key: str = ""  # a mesh's ``collision.geometry_key``: its samples are kept on disk by it ("": not kept)
    _groups: Groups | None = None

    def __post_init__(self) -> None:
        lo, hi = self.corners.min(axis=0), self.corners.max(axis=0)
        self.centre = (lo + hi) / 2
        self.radius = float(np.sqrt(((self.corners - self.centre) ** 2).sum(axis=1).max()))
        # the lowest point of a solid is one of its convex hull's corners: the table test needs only those
        self.hull = self.corners
        if len(self.corners) > 8:
            self.hull = np.ascontiguousarray(self.corners[ConvexHull(self.corners).vertices])

    def box_samples(self) -> FloatArray:
        """(N, 3) samples of a box body's surface in the body's frame, every point of it within SAMPLE_DELTA of
        one (square grids on its faces)."""
        from gomp_ros.core.collision import box_surface_grid

        size = 2 * np.abs(np.linalg.inv(self.placement[:3, :3]) @ (self.corners[0] - self.placement[:3, 3]))
        grid = box_surface_grid(np.zeros(3), size, SAMPLE_DELTA)
        return np.ascontiguousarray(grid @ self.placement[:3, :3].T + self.placement[:3, 3])

    def groups(self) -> Groups:
        """The surface samples in groups, in the body's frame (``Groups``); every point of the surface is within
        SAMPLE_DELTA of a sample."""
        if self._groups is None:
            self._groups = surface_groups(self.triangles, self.key)
        return self._groups


def surface_groups(triangles: FloatArray, key: str = "") -> Groups:
    """A surface's (T, 3, 3) samples in groups (``_Body.groups``); with a mesh's ``collision.geometry_key``
    they are kept on disk by it (a big arm's links take seconds to sample: each worker of each start would)."""
    def make() -> dict[str, np.ndarray]:
        pts = subdivide(triangles, SAMPLE_DELTA * math.sqrt(3.0) * (1 - 1e-9)).reshape(-1, 3)
        return _grouped(np.unique(np.round(pts, 7), axis=0))._asdict()

    if not key:
        return Groups(**make())
    sizes = hashlib.sha256(f"{SAMPLES_FORMAT} {SAMPLE_DELTA!r} {GROUP!r} {OUTER!r}".encode()).hexdigest()
    return Groups(**cached_arrays("samples", f"{key[:32]}-{sizes[:16]}", make))


class Groups(NamedTuple):
    """A body's surface samples pts (N, 3) in groups, group g's samples pts[start[g]:start[g + 1]] with the
    bounding box centres[g] (3,), half[g] (3,); the groups in outer groups, outer group o's groups
    outer_start[o] .. outer_start[o + 1] - 1 with the bounding box outer[o] (6,) (centre, half sizes). All in
    the body's frame. (The height-map test skips an outer group at once where it is clear: a long link far
    above the map costs a test per outer group, not one per group.)"""

    centres: FloatArray
    half: FloatArray
    start: np.ndarray
    pts: FloatArray
    outer: FloatArray
    outer_start: np.ndarray


def _grouped(pts: FloatArray) -> Groups:
    """Samples (N, 3) in groups of the GROUP cubes they fall in, and those in outer groups of the cubes OUTER
    groups a side (``robotcheck_kernels.group_samples``)."""
    from gomp_ros.core.robotcheck_kernels import group_samples

    order, start, lo, hi, outer_start, bounds = group_samples(np.ascontiguousarray(pts, dtype=float), GROUP, OUTER)
    olo, ohi = bounds[:, :3], bounds[:, 3:]
    return Groups((lo + hi) / 2, (hi - lo) / 2, start, np.ascontiguousarray(pts[order]),
                  np.ascontiguousarray(np.hstack([(olo + ohi) / 2, (ohi - olo) / 2])), outer_start)


class RobotGeometry:
    """The bodies of the robot (one per worker: the meshes' samples are built when first needed)."""

    def __init__(self, description: RobotDescription, gripper_boxes: FloatArray, links: tuple[str, ...] = ARM_LINKS,
                 prefix: str = "") -> None:
        self.bodies: list[_Body] = []
        for mesh in collision_meshes(description, links, prefix):
            self.bodies.append(_Body(mesh.link, mesh.link, mesh.vertices, mesh.triangles,
                                     coal_mesh(mesh.vertices, mesh.faces), np.eye(4), key=geometry_key([mesh])))
        boxes = np.asarray(gripper_boxes, dtype=float).reshape(-1, 6)
        for k, box in enumerate(boxes):
            self.bodies.append(_box_body(f"{GRIPPER} box {k}" if len(boxes) > 1 else GRIPPER, TCP_FRAME, box[3:],
                                         _translation(box[:3])))
        self.gripper = gripper_triangles(boxes)


def _translation(p: FloatArray) -> FloatArray:
    t = np.eye(4)
    t[:3, 3] = p
    return t


def _box_body(name: str, frame: str, size: FloatArray, placement: FloatArray) -> _Body:
    tris = box_triangles(np.zeros(3), size) @ placement[:3, :3].T + placement[:3, 3]
    corners = np.unique(tris.reshape(-1, 3).round(12), axis=0)
    return _Body(name, frame, corners, tris, coal.Box(*np.asarray(size, dtype=float)), placement)


@dataclass(frozen=True)
class Scene:
    """What the robot is checked against: the raw height map without the picked object, the static boxes
    (K, 6) (centre, size), the held object (None: nothing held) and its cells at the grasp."""

    height: HeightMap
    boxes: FloatArray
    held: HeldObject | None = None
    cleared: np.ndarray | None = None


@dataclass(frozen=True)
class RobotReport:
    ok: bool
    failures: tuple[str, ...] = ()
    min_table: float = math.inf  # m, the lowest point of any body above the table
    bodies: int = 0
    pairs: int = 0  # box pairs tested exactly
    samples: int = 0  # surface samples tested against the height map


def configurations(traj: Trajectory) -> tuple[FloatArray, FloatArray]:
    """The controller's interpolation of a trajectory at SUBSTEPS a period: q (S, n) and t (S,) s."""
    from gomp_ros.core.check import hermite

    (q,) = hermite(traj, np.arange(SUBSTEPS) / SUBSTEPS, "q")
    qs = np.concatenate([q.reshape(-1, q.shape[-1]), traj.q[-1:]])
    return qs, np.arange(len(qs)) * traj.t_step / SUBSTEPS


def check_robot(traj: Trajectory, geom: RobotGeometry, model: RobotModel, scene: Scene) -> RobotReport:
    """Every body of the robot (and the held object) clear of the table, the boxes and the height map at
    the controller's interpolation of ``traj``; each failure names the body, what it hits and when."""
    qs, times = configurations(traj)
    bodies = list(geom.bodies)
    if scene.held is not None:
        held = _box_body(HELD, TCP_FRAME, scene.held.size, scene.held.placement())
        bodies.append(held)
    poses = model.frames_poses(qs, list(dict.fromkeys(b.frame for b in bodies)), compiled=True)
    hm = scene.height
    # the broad phase: the blocks' maxima (an outer group's: those under it; a group's: the highest block within
    # REACH_BLOCKS of the block of its centre)
    tops = block_tops(hm.z, levels=REACH_BLOCKS + 1)
    boxes = np.asarray(scene.boxes, dtype=float).reshape(-1, 6)
    # each body's bounding sphere at every sample
    centres = [np.einsum("sij,j->si", poses[b.frame][:, :3, :3], b.centre) + poses[b.frame][:, :3, 3] for b in bodies]
    # the table: a body's lowest corner, at the samples where its sphere goes lower than the lowest corner found
    # so far (the bodies whose spheres go lowest first: the others then rarely need a corner; the same lowest
    # point and deepest sample as every corner at every sample give)
    below: dict[int, tuple[float, int, float]] = {}
    lowest = math.inf
    for k in sorted(range(len(bodies)), key=lambda i: float((centres[i][:, 2] - bodies[i].radius).min())):
        body, world = bodies[k], poses[bodies[k].frame]
        floor = _table_floor(body, world)
        near = np.flatnonzero(centres[k][:, 2] - body.radius < max(lowest, floor))
        if len(near) == 0:
            continue
        z = world[near, 2, :3] @ body.hull.T + world[near, 2, 3:4]  # (a matrix product: 3x einsum's speed here)
        low_each = z.min(axis=1)
        s = int(np.argmin(low_each))
        lowest = min(lowest, float(low_each[s]))
        if low_each[s] < floor:
            below[k] = float(low_each[s]), int(near[s]), floor
    failures: list[str] = []
    pairs = samples = 0
    for k, body in enumerate(bodies):
        world = poses[body.frame]
        if k in below:
            low, s, floor = below[k]
            failures.append(f"the {body.name} goes {1000 * (floor - low):.1f} mm below "
                            f"{'the table' if floor == FLOOR_Z else 'where it rests on the table'} at "
                            f"t={times[s]:.3f} s")
        # the static boxes: the samples at which its bounding sphere meets each box (only for the boxes that the
        # box around all its spheres meets), each exactly
        centre = centres[k]
        lo, hi = centre.min(axis=0) - body.radius, centre.max(axis=0) + body.radius
        swept = np.all((lo < boxes[:, :3] + boxes[:, 3:] / 2) & (hi > boxes[:, :3] - boxes[:, 3:] / 2), axis=1)
        pose = None
        for kb in np.flatnonzero(swept):
            box = boxes[kb]
            gap = np.maximum(np.abs(centre - box[:3]) - box[3:] / 2, 0.0)
            near = np.flatnonzero((gap * gap).sum(axis=1) < body.radius ** 2)
            if len(near) == 0:
                continue
            if pose is None:
                pose = world @ body.placement
            hit = _first_box_hit(body, pose, near, box)
            pairs += len(near)
            if hit is not None:
                failures.append(f"the {body.name} hits static box {kb} (centre {_xyz(box[:3])}) at "
                                f"t={times[hit]:.3f} s")
        # the height map
        if body.name == HELD:
            found, n = _held_hit(body, world, centre, hm, scene.cleared, tops)
        else:
            found, n = _height_hit(body, world, centre, hm, tops)
        samples += n
        if found is not None:
            s, depth = found
            failures.append(f"the {body.name} is {1000 * depth:.1f} mm into the height map at t={times[s]:.3f} s")
    return RobotReport(not failures, tuple(failures), lowest, len(bodies), pairs, samples)


def _table_floor(body: _Body, world: FloatArray) -> float:
    """m, how low a body may go: the table, but for the held object, which rests on it at the pick (when it
    stands on the table) and may stay as low as it starts there, within TABLE_TOUCH."""
    if body.name != HELD:
        return FLOOR_Z
    start = float((world[0, 2, :3] @ body.hull.T + world[0, 2, 3]).min())
    return min(FLOOR_Z, start) - TABLE_TOUCH


def _xyz(p: FloatArray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


def _first_box_hit(body: _Body, pose: FloatArray, near: np.ndarray, box: FloatArray) -> int | None:
    """The first of the samples ``near`` at which the body (its geometry at pose[s] (4, 4)) meets the box."""
    if len(near) == 0:
        return None
    shape = coal.Box(*box[3:])
    box_tf = coal.Transform3s(np.eye(3), box[:3])
    request = coal.CollisionRequest()
    for s in near:
        result = coal.CollisionResult()
        if coal.collide(body.shape, coal.Transform3s(pose[s, :3, :3], pose[s, :3, 3]), shape, box_tf, request,
                        result):
            return int(s)
    return None


def _held_hit(body: _Body, world: FloatArray, centre: FloatArray, hm: HeightMap, cleared: np.ndarray | None,
              tops: FloatArray) -> tuple[tuple[int, float] | None, int]:
    """``_height_hit`` for the held object (``robotcheck_kernels.held_hits``): over its own cells (``cleared``) and what
    it stands on it may stay where it starts; samples that start inside the map are not its surface."""
    from gomp_ros.core.obstacles import BLOCK
    from gomp_ros.core.robotcheck_kernels import held_hits

    key = body.placement.tobytes() + body.corners.tobytes()
    if key not in _HELD_GROUPS:  # the same object for every motion of a candidate
        if len(_HELD_GROUPS) >= 16:
            _HELD_GROUPS.clear()
        _HELD_GROUPS[key] = _grouped(body.box_samples())
    centres, half, start, pts, outer, outer_start = _HELD_GROUPS[key]
    own = np.zeros(hm.shape, dtype=np.bool_) if cleared is None else np.ascontiguousarray(cleared, dtype=np.bool_)
    # the start decides which samples count; then only the steps at which it may reach the map's highest cell
    high = max(FLOOR_Z, float(hm.z.max()))
    steps = np.nonzero((centre[:, 2] - body.radius - SAMPLE_DELTA < high + 1e-12) | (np.arange(len(world)) == 0))[0]
    s, depth, tested = held_hits(np.ascontiguousarray(world), steps, centres, half, start, pts, outer, outer_start,
                                 np.ascontiguousarray(hm.z), float(hm.origin[0]), float(hm.origin[1]), float(hm.cell),
                                 own, CAP_SLIDE, tops, BLOCK, REACH_BLOCKS, FLOOR_Z, SAMPLE_DELTA, HEIGHT_TOL)
    return ((int(s), float(depth)) if s >= 0 else None), int(tested)


def _height_hit(body: _Body, world: FloatArray, body_c: FloatArray, hm: HeightMap, tops: FloatArray
                ) -> tuple[tuple[int, float] | None, int]:
    """The first sample time at which a surface sample of the body (frame poses world (S, 4, 4), its bounding
    sphere's centre body_c (S, 3)) is inside
    the height map (with SAMPLE_DELTA and HEIGHT_TOL), and how deep; and how many samples were tested
    (``robotcheck_kernels.surface_hits``). tops: ``obstacles.block_tops`` of the map (the blocks' maxima grown by 0 ..
    REACH_BLOCKS blocks)."""
    from gomp_ros.core.obstacles import BLOCK
    from gomp_ros.core.robotcheck_kernels import surface_hits

    centres, half, start, pts, outer, outer_start = body.groups()
    high = max(FLOOR_Z, float(hm.z.max()))
    # broad phase: the body's sphere above the map's highest cell, then a group's above the blocks near it
    # ... and within reach of the map's cells (off the map there is only the table: the lowest corner's test)
    lo = hm.origin - hm.cell
    hi = hm.origin + np.array(hm.shape[::-1]) * hm.cell
    off = np.maximum(np.maximum(lo - body_c[:, :2], body_c[:, :2] - hi), 0.0)
    steps = np.nonzero((body_c[:, 2] - body.radius - SAMPLE_DELTA < high + 1e-12)
                       & (np.hypot(off[:, 0], off[:, 1]) < body.radius + SAMPLE_DELTA))[0]
    s, depth, tested = surface_hits(np.ascontiguousarray(world), steps.astype(np.int64), centres, half, start,
                                    pts, outer, outer_start, np.ascontiguousarray(hm.z), float(hm.origin[0]),
                                    float(hm.origin[1]), float(hm.cell), tops, BLOCK, REACH_BLOCKS, FLOOR_Z,
                                    SAMPLE_DELTA, HEIGHT_TOL)
    return ((int(s), float(depth)) if s >= 0 else None), int(tested)
