"""Sampling a :class:`SceneTruth` from a :class:`SceneSpec`: bins, objects, camera, candidates, place pose."""

from __future__ import annotations

import math

import numpy as np

from .geometry import Bin, Box, FloatArray, Pose7, heights, look_at, matrix_to_pose, top_down_rotation
from .model import Candidate, Intrinsics, SceneError, SceneSpec, SceneTruth

__all__ = ["generate", "make_intrinsics"]

_PLACE_ATTEMPTS = 400  # per object, before giving up on the layout
_LAYOUT_ATTEMPTS = 20  # whole layouts (object count kept) before raising
_CAMERA_ATTEMPTS = 50
_IMAGE_MARGIN = 2.0  # px the bin's outline must stay inside the image


_GRASP_TRIES = 8


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(r[0]) if r[0] == r[1] else float(rng.uniform(r[0], r[1]))


def _integer(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(int(r[0]), int(r[1]) + 1))


def make_intrinsics(spec: SceneSpec) -> Intrinsics:
    """The spec's pinhole model; principal point at the image centre (w/2, h/2)."""
    w, h = (int(v) for v in spec.image_size)
    return Intrinsics(w, h, float(spec.focal_length[0]), float(spec.focal_length[1]), w / 2.0, h / 2.0)


def _overlap(a: FloatArray, b: FloatArray) -> bool:
    """Whether two convex polygons (k, 2) overlap (separating axis test)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.column_stack([-edges[:, 1], edges[:, 0]]):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _grown(box: Box, margin: float) -> Box:
    return Box(box.centre, (box.size[0] + 2 * margin, box.size[1] + 2 * margin, box.size[2]), box.yaw)


def _against_walls(spec: SceneSpec, pick: Bin, short: float, long: float, rng: np.random.Generator
                   ) -> tuple[float, float, float]:
    """A pose (bin-frame x, y and world yaw) for a box of sides (long, short) against one of the pick bin's
    inner walls, or two of them (a corner) half the time, turned with the bin, ``spec.wall_contact`` m off."""
    ix, iy = pick.inner_size
    quarter = bool(rng.integers(0, 2))  # the long side along the bin's y instead of its x
    sx, sy = (short, long) if quarter else (long, short)
    free_x = max(0.5 * (ix - sx) - spec.wall_contact, 0.0)
    free_y = max(0.5 * (iy - sy) - spec.wall_contact, 0.0)
    lx, ly = float(rng.uniform(-1.0, 1.0)) * free_x, float(rng.uniform(-1.0, 1.0)) * free_y
    corner, x_wall = rng.random() < 0.5, rng.random() < 0.5
    if corner or x_wall:
        lx = free_x if rng.random() < 0.5 else -free_x
    if corner or not x_wall:
        ly = free_y if rng.random() < 0.5 else -free_y
    return lx, ly, pick.yaw + (math.pi / 2 if quarter else 0.0) + (math.pi if rng.random() < 0.5 else 0.0)


def _place_objects(spec: SceneSpec, pick: Bin, n: int, rng: np.random.Generator) -> tuple[Box, ...]:
    """``n`` boxes on the bin floor, inside the walls and apart by ``spec.object_gap``, random yaw; a fraction
    ``spec.wall_objects`` of them against a wall or in a corner instead (``_against_walls``)."""
    gap = spec.object_gap
    inner = Box(
        (*pick.centre, 0.5), (pick.inner_size[0] - 2 * gap, pick.inner_size[1] - 2 * gap, 1.0), pick.yaw
    )
    walls = Box((*pick.centre, 0.5), (pick.inner_size[0], pick.inner_size[1], 1.0), pick.yaw)
    for _ in range(_LAYOUT_ATTEMPTS):
        placed: list[Box] = []
        for _ in range(n):
            for _ in range(_PLACE_ATTEMPTS):
                short = _uniform(rng, spec.object_short_side)
                long = _uniform(
                    rng, (max(short, spec.object_long_side[0]), max(short, spec.object_long_side[1]))
                )
                height = _uniform(rng, spec.object_height)
                # (drawn only for specs that ask for it: the other specs' scenes stay what they were)
                against = spec.wall_objects > 0 and rng.random() < spec.wall_objects
                if against:
                    lx, ly, yaw = _against_walls(spec, pick, short, long, rng)
                else:
                    yaw = float(rng.uniform(-math.pi, math.pi))
                    # The box's own x is its long side, so the grasp axis is its y.
                    lx, ly = rng.uniform(-0.5, 0.5, size=2) * np.array(inner.size[:2])
                c, s = math.cos(pick.yaw), math.sin(pick.yaw)
                cx, cy = pick.centre[0] + c * lx - s * ly, pick.centre[1] + s * lx + c * ly
                box = Box((cx, cy, pick.floor_top + 0.5 * height), (long, short, height), yaw)
                if not (walls if against else inner).covers(*box.footprint().T).all():
                    continue
                grown = _grown(box, 0.5 * gap).footprint()
                if any(_overlap(grown, _grown(o, 0.5 * gap).footprint()) for o in placed):
                    continue
                placed.append(box)
                break
            else:
                break
        if len(placed) == n:
            return tuple(placed)
    raise SceneError(f"scene {spec.name!r}: cannot fit {n} objects in the pick bin")


def _camera(spec: SceneSpec, pick: Bin, intr: Intrinsics, rng: np.random.Generator) -> Pose7:
    """Optical-frame pose looking at the pick bin floor centre; the image x axis follows the bin's x."""
    target = np.array([*pick.centre, pick.floor_top])
    hint = np.array([math.cos(pick.yaw), math.sin(pick.yaw), 0.0])
    outline = [b.footprint() for b in pick.walls()]
    rim = np.array([[x, y, pick.rim] for fp in outline for x, y in fp])
    floor = np.array([[x, y, pick.floor_top] for x, y in pick.inner().footprint()])
    corners = np.vstack([rim, floor])
    for _ in range(_CAMERA_ATTEMPTS):
        height = _uniform(rng, spec.camera_height)
        tilt = _uniform(rng, spec.camera_tilt)
        azimuth = float(rng.uniform(-math.pi, math.pi))
        offset = (height - target[2]) * math.tan(tilt)
        position = target + np.array([offset * math.cos(azimuth), offset * math.sin(azimuth), 0.0])
        position[2] = height
        t = look_at(position, target, hint)
        pts = (corners - t[:3, 3]) @ t[:3, :3]  # into the optical frame
        if (pts[:, 2] <= 0).any():
            continue
        uv = intr.project(pts)
        m = _IMAGE_MARGIN
        if (
            (uv[:, 0] >= m).all()
            and (uv[:, 0] <= intr.width - 1 - m).all()
            and ((uv[:, 1] >= m).all() and (uv[:, 1] <= intr.height - 1 - m).all())
        ):
            return matrix_to_pose(t)
    raise SceneError(f"scene {spec.name!r}: the camera cannot see the whole pick bin; raise camera_height")


def _fingers_clear(spec: SceneSpec, t: np.ndarray, others: tuple[Box, ...], width: float) -> bool:
    """Both jaws of a grasp at TCP pose t (4, 4) on an object ``width`` wide clear every other solid by
    ``finger_clearance``: nothing within that distance of a finger (from its tip at +-gripper_half_width on
    the grasp axis up its approach axis by ``finger_length``: a leaning finger reaches over its
    neighbours) rises above that point of it, and nothing stands in a jaw's way as it closes onto the
    object (between the object's side and the open fingertip; else the finger would go down on the far side
    of a wall)."""
    r = spec.finger_clearance
    grid = np.linspace(-r, r, 7)
    dx, dy = np.meshgrid(grid, grid)
    disk = (dx**2 + dy**2) <= r * r
    steps = np.linspace(0.5 * width, spec.gripper_half_width, 9)
    up = np.linspace(0.0, spec.finger_length, 6) if abs(t[2, 2] + 1.0) > 1e-9 else np.zeros(1)
    for side in (1.0, -1.0):
        tip = t[:3, 3] + side * spec.gripper_half_width * t[:3, 0]
        for p in tip[None] - up[:, None] * t[:3, 2][None]:
            if heights(p[0] + dx[disk], p[1] + dy[disk], others).max() > p[2] - r:
                return False
        path = t[:3, 3, None] + side * t[:3, 0, None] * steps  # (3, k): the jaw's closing path at the tip
        if heights(path[0], path[1], others).max() > tip[2]:
            return False
    return True


def _candidates(spec: SceneSpec, objects: tuple[Box, ...], walls: tuple[Box, ...],
                rng: np.random.Generator) -> tuple[Candidate, ...]:
    """Top-down grasps across each object's short side (its box y), spread over the objects, shuffled.

    A grasp whose jaws would touch a neighbour or a wall is drawn again (a grasp planner checks the
    gripper too); an object with no such grasp in a few tries is left out.
    """
    n = _integer(rng, spec.n_candidates)
    graspable = [i for i, o in enumerate(objects) if o.size[1] <= spec.max_grasp_width]
    out: list[Candidate] = []
    exhausted: set[int] = set()
    k = 0
    while len(out) < n and len(exhausted) < len(graspable):
        idx = graspable[k % len(graspable)]
        k += 1
        if idx in exhausted:
            continue
        obj = objects[idx]
        others = walls + objects[:idx] + objects[idx + 1:]
        rot = obj.rotation
        long_dir, short_dir = rot[:, 0], rot[:, 1]
        free = max(0.0, 0.5 * obj.size[0] - 0.5 * obj.size[1])
        for _ in range(_GRASP_TRIES):
            along = float(rng.uniform(-1.0, 1.0)) * spec.grasp_offset * free
            depth = min(_uniform(rng, spec.grasp_depth), 0.5 * obj.size[2])
            sign = 1.0 if rng.random() < 0.5 else -1.0
            t = np.eye(4)
            t[:3, :3] = top_down_rotation(sign * short_dir)
            if spec.approach_lean[1] > 0:  # (drawn only for specs that ask for it)
                lean = _uniform(rng, spec.approach_lean) * (1.0 if rng.random() < 0.5 else -1.0)
                t[:3, :3] = t[:3, :3] @ _rot_x(lean)
            t[:3, 3] = np.array(obj.centre) + along * long_dir
            t[2, 3] = obj.top - depth
            if _fingers_clear(spec, t, others, obj.size[1]):
                out.append(Candidate(matrix_to_pose(t), idx, obj.size[2], obj.size[1], depth))
                break
        else:
            exhausted.add(idx)
    if not out:
        raise SceneError(f"scene {spec.name!r}: no object can be grasped without the jaws hitting a neighbour")
    order = rng.permutation(len(out))
    return tuple(out[i] for i in order)


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _requests(spec: SceneSpec, candidates: tuple[Candidate, ...]) -> tuple[tuple[int, ...], ...]:
    """All candidates first; then (optionally) those of the object with the most candidates."""
    everything = tuple(range(len(candidates)))
    owners = [c.object_index for c in candidates]
    if not spec.second_request or len(set(owners)) < 2:
        return (everything,)
    best = max(sorted(set(owners)), key=owners.count)
    return everything, tuple(i for i, o in enumerate(owners) if o == best)


def _place_pose(spec: SceneSpec, place: Bin, extent: float, rng: np.random.Generator) -> Pose7:
    yaw = _uniform(rng, spec.place_yaw)
    t = np.eye(4)
    t[:3, :3] = top_down_rotation((math.cos(yaw), math.sin(yaw), 0.0))
    t[:3, 3] = (place.centre[0], place.centre[1], place.rim + _uniform(rng, spec.place_height) + extent)
    if t[2, 3] - extent < place.floor_top:
        raise SceneError(f"scene {spec.name!r}: the place pose puts the object through the place bin floor")
    return matrix_to_pose(t)


def generate(spec: SceneSpec, seed: int | None = None) -> SceneTruth:
    """Sample one scene. Deterministic: the same spec and seed give the same truth.

    Args:
        spec: what to draw.
        seed: overrides ``spec.seed``.

    Raises:
        SceneError: the objects do not fit, or no camera pose within the spec sees the whole bin.
    """
    seed = spec.seed if seed is None else int(seed)
    rng = np.random.default_rng([seed, 0x5CE4E])
    pick = Bin(
        spec.pick_bin_centre,
        spec.pick_bin_inner,
        _uniform(rng, spec.pick_bin_wall_height),
        spec.wall_thickness,
        spec.floor_thickness if spec.pick_floor_thickness is None else _uniform(rng, spec.pick_floor_thickness),
        spec.pick_bin_yaw,
    )
    place = Bin(
        (_uniform(rng, spec.place_bin_x), _uniform(rng, spec.place_bin_y)),
        spec.place_bin_inner,
        _uniform(rng, spec.place_bin_wall_height),
        spec.wall_thickness,
        spec.floor_thickness,
        0.0,
    )
    if _overlap(_grown(pick.inner(), 0.05).footprint(), _grown(place.inner(), 0.05).footprint()):
        raise SceneError(f"scene {spec.name!r}: the bins overlap")
    objects = _place_objects(spec, pick, _integer(rng, spec.n_objects), rng)
    intr = make_intrinsics(spec)
    camera = _camera(spec, pick, intr, rng)
    candidates = _candidates(spec, objects, pick.solids(), rng)
    extent = spec.object_extent
    if extent is None:
        extent = math.ceil((max(c.hang for c in candidates) + 0.005) * 1000.0) / 1000.0
    return SceneTruth(
        name=spec.name,
        seed=seed,
        pick_bin=pick,
        place_bin=place,
        objects=objects,
        camera_pose=camera,
        intrinsics=intr,
        candidates=candidates,
        requests=_requests(spec, candidates),
        place_pose=_place_pose(spec, place, extent, rng),
        object_extent=float(extent),
        joint_positions=tuple(float(q) for q in spec.joint_positions),
    )
