"""Conservative two-level sphere models of closed surfaces: the planner's model of the arm and the gripper.

Fine level: small spheres of one radius ``delta`` centred on the surface, so close together that every point
of the surface is inside one (the surface subdivided until no triangle edge is longer than delta * sqrt(3):
every point of a triangle with edges that short lies within delta of one of its corners, Jung's theorem).
Coarse level: balls, each holding a patch of the fine spheres whole, split until none is larger than a given
radius. A coarse ball clear of an obstacle proves its fine spheres clear; near one, the fine spheres say
exactly (within delta of the surface) where the surface is. The union of either level holds the surface, so
an obstacle cannot reach the solid without entering it.

Deterministic: the same triangles give the same spheres. No ROS, no pinocchio: triangles in, spheres out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gomp_ros.core.geometry import FloatArray

SPLIT_ITERATIONS = 12  # 2-means iterations per split
BALL_ITERATIONS = 400  # core-set iterations of the enclosing-ball approximation


@dataclass(frozen=True)
class Ball:
    """A coarse ball: centre (3,) m and radius m in the frame of the solid it covers."""

    centre: tuple[float, float, float]
    radius: float


def mesh_triangles(vertices: FloatArray, faces: np.ndarray) -> FloatArray:
    """(T, 3, 3) corner coordinates of the faces (T, 3) indexing vertices (V, 3)."""
    return np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=np.int64)]


def box_triangles(centre: FloatArray, size: FloatArray) -> FloatArray:
    """(12, 3, 3) the faces of an axis-aligned box (centre (3,), size (3,)), each oriented outwards."""
    c, h = np.asarray(centre, dtype=float), 0.5 * np.asarray(size, dtype=float)
    tris = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        for side in (-1.0, 1.0):
            quad = []
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.empty(3)
                p[axis], p[u], p[v] = side * h[axis], su * h[u], sv * h[v]
                quad.append(c + p)
            if side < 0:  # (u, v, axis) is right-handed: counter-clockwise seen from +axis, so flip for -axis
                quad.reverse()
            tris += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
    return np.array(tris)


def subdivide(tris: FloatArray, max_edge: float) -> FloatArray:
    """The same surface with triangles cut in two at the midpoint of their longest edge until no edge is
    longer than ``max_edge`` m (longest-edge bisection: few triangles, none degenerate)."""
    out = []
    todo = np.asarray(tris, dtype=float)
    while len(todo):
        edges = np.linalg.norm(todo[:, [1, 2, 0]] - todo, axis=-1)  # edge k runs from corner k to k + 1
        longest = edges.argmax(axis=1)
        done = edges.max(axis=1) <= max_edge
        out.append(todo[done])
        big, k = todo[~done], longest[~done]
        rows = np.arange(len(big))
        a, b, c = big[rows, k], big[rows, (k + 1) % 3], big[rows, (k + 2) % 3]  # a-b is the longest edge
        m = (a + b) / 2
        todo = np.concatenate([np.stack([a, m, c], axis=1), np.stack([m, b, c], axis=1)])
    return np.concatenate(out)


def surface_points(tris: FloatArray, delta: float) -> FloatArray:
    """(N, 3) points of the surface ``tris`` (T, 3, 3) such that every point of it is within ``delta`` m of
    one. The surface is subdivided to edges of at most sqrt(3) delta / 4 (every point then lies within
    delta / 4 of a corner); of those corners a greedy net keeps, in order, each one farther than 3 delta / 4
    from every corner kept before it."""
    from scipy.spatial import cKDTree

    dense = subdivide(tris, 0.25 * delta * np.sqrt(3.0) * (1 - 1e-9)).reshape(-1, 3)
    # corners shared by neighbouring triangles are the same midpoints, equal to round-off: merge on a 1 um grid
    _, first = np.unique(np.round(dense * 1e6).astype(np.int64), axis=0, return_index=True)
    dense = dense[np.sort(first)]
    tree = cKDTree(dense)
    covered = np.zeros(len(dense), dtype=bool)
    kept = []
    for i in range(len(dense)):
        if not covered[i]:
            kept.append(i)
            covered[tree.query_ball_point(dense[i], 0.75 * delta)] = True
    return dense[kept]


def enclosing_ball(points: FloatArray, margin: float = 0.0) -> Ball:
    """A ball holding every point (N, 3) with ``margin`` m to spare: the Badoiu-Clarkson core-set iteration
    (close to the smallest), its radius then the exact largest distance plus the margin."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    for k in range(1, BALL_ITERATIONS + 1):
        far = p[np.argmax(((p - c) ** 2).sum(axis=1))]
        c = c + (far - c) / (k + 1)
    r = float(np.sqrt(((p - c) ** 2).sum(axis=1).max())) + margin
    return Ball((float(c[0]), float(c[1]), float(c[2])), r)


def _split(points: FloatArray) -> np.ndarray:
    """A boolean mask cutting points (N, 3) in two: 2-means started from the two extremes along their
    principal axis (deterministic)."""
    mean = points.mean(axis=0)
    axis = np.linalg.svd(points - mean, full_matrices=False)[2][0]
    t = (points - mean) @ axis
    centres = np.array([points[np.argmin(t)], points[np.argmax(t)]])
    first = t < np.median(t)
    for _ in range(SPLIT_ITERATIONS):
        near0 = ((points - centres[0]) ** 2).sum(axis=1) <= ((points - centres[1]) ** 2).sum(axis=1)
        if near0.all() or not near0.any():
            break
        first = near0
        centres = np.array([points[first].mean(axis=0), points[~first].mean(axis=0)])
    return first


def cover(points: FloatArray, delta: float, max_radius: float) -> tuple[Ball, ...]:
    """Coarse balls holding the fine spheres (centres (N, 3), radius delta) whole: patches of them split in
    two (largest ball first) until no ball's radius exceeds ``max_radius`` m."""
    patches = [np.asarray(points, dtype=float)]
    balls = [enclosing_ball(patches[0], delta)]
    while True:
        worst = int(np.argmax([b.radius for b in balls]))
        if balls[worst].radius <= max_radius or len(patches[worst]) < 2:
            return tuple(balls)
        pts = patches.pop(worst)
        balls.pop(worst)
        first = _split(pts)
        for part in (pts[first], pts[~first]):
            patches.append(part)
            balls.append(enclosing_ball(part, delta))


def assign(points: FloatArray, delta: float, balls: tuple[Ball, ...]) -> np.ndarray:
    """For each fine sphere (centres (N, 3), radius delta) the index of the coarse ball that holds it whole,
    the nearest such; ValueError naming how far out the worst one is when some ball holds none."""
    c = np.array([b.centre for b in balls])
    r = np.array([b.radius for b in balls])
    dist = np.sqrt(((points[:, None, :] - c[None]) ** 2).sum(axis=-1)) + delta  # (N, B) farthest point of each
    slack = np.where(dist <= r[None] * (1 + 1e-9), dist, np.inf)
    owner = np.argmin(slack, axis=1)
    lost = ~np.isfinite(slack[np.arange(len(points)), owner])
    if lost.any():
        excess = float((dist - r[None]).min(axis=1)[lost].max())
        raise ValueError(f"{int(lost.sum())} fine spheres lie outside every coarse ball (by up to "
                         f"{excess * 1000:.1f} mm): the balls were fitted to another surface")
    return owner
