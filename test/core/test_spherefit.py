"""Two-level sphere fitting of closed surfaces (gomp_ros.core.spherefit), checked against geometry worked out here.

- ``box_triangles``: twelve faces of the box, oriented outwards (positive signed volume, normals away from the
  centre), its corners and its area;
- ``subdivide``: the same surface cut into pieces (area kept, every random point of a triangle in exactly one
  piece, orientation kept) with no edge longer than asked;
- ``surface_points``: the covering property (random points of the surface within delta of a returned point),
  the points on the surface, the greedy net's spacing, determinism;
- ``enclosing_ball``: every point inside, the radius near the true minimum (cube corners, a sphere, a pair);
- ``cover`` / ``assign``: every fine sphere whole in a ball no larger than asked, the nearest such ball, and a
  ValueError when the balls do not cover.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import sample_surface

from gomp_ros.core.spherefit import Ball, assign, box_triangles, cover, enclosing_ball, subdivide, surface_points

DELTA = 0.007
CENTRE = np.array([0.1, -0.2, 0.3])
SIZE = np.array([0.08, 0.05, 0.11])
SMALL = np.array([0.05, 0.03, 0.04])  # the box the (slower) covering tests fit balls to


# --- helpers ---------------------------------------------------------------------------------------------


def areas(tris: np.ndarray) -> np.ndarray:
    """(T,) m^2, the area of each triangle (T, 3, 3)."""
    return 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)


def normals(tris: np.ndarray) -> np.ndarray:
    """(T, 3) the right-handed (counter-clockwise) normal of each triangle, not normalized."""
    return np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])


def edge_lengths(tris: np.ndarray) -> np.ndarray:
    """(T, 3) m, the three edge lengths of each triangle."""
    return np.linalg.norm(tris[:, [1, 2, 0]] - tris, axis=-1)




def barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3) barycentric coordinates of points p (N, 3) in the plane of triangle tri (3, 3)."""
    e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
    gram = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    rhs = np.stack([(p - tri[0]) @ e1, (p - tri[0]) @ e2], axis=1)
    uv = np.linalg.solve(gram, rhs.T).T
    return np.column_stack([1 - uv.sum(axis=1), uv])


def nearest_distance(points: np.ndarray, to: np.ndarray) -> np.ndarray:
    """(N,) m, the distance of each point (N, 3) to the nearest of ``to`` (M, 3)."""
    from scipy.spatial import cKDTree

    return cKDTree(to).query(points)[0]


def random_triangles(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """(n, 3, 3) random triangles of about ``scale`` m, none degenerate."""
    tris = rng.normal(size=(n, 3, 3)) * scale
    assert areas(tris).min() > 1e-4 * scale**2
    return tris


def tetrahedron(scale: float) -> np.ndarray:
    """(4, 3, 3) a closed, outward-oriented, irregular tetrahedron of about ``scale`` m."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 0.9, 0.1], [0.3, 0.3, 1.2]]) * scale
    faces = [(0, 2, 1), (0, 1, 3), (1, 2, 3), (2, 0, 3)]
    return v[np.array(faces)]


# --- box_triangles ---------------------------------------------------------------------------------------


def test_box_triangles_are_the_twelve_outward_faces() -> None:
    tris = box_triangles(CENTRE, SIZE)
    assert tris.shape == (12, 3, 3)
    # the corners are the box's eight, all used
    corners = np.unique(tris.reshape(-1, 3).round(12), axis=0)
    expected = np.array([CENTRE + SIZE / 2 * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1)
                         for sz in (-1, 1)])
    assert len(corners) == 8
    assert np.allclose(np.sort(corners, axis=0), np.sort(expected, axis=0), atol=1e-12)
    # every triangle lies on a face: its three corners share one coordinate (at +-half size there)
    on_face = np.ptp(tris, axis=1) < 1e-12  # (12, 3): the axis whose coordinate the corners share
    assert (on_face.sum(axis=1) == 1).all()
    # two triangles per face, covering it: the area is the box's
    assert areas(tris).sum() == pytest.approx(2 * (SIZE[0] * SIZE[1] + SIZE[1] * SIZE[2] + SIZE[2] * SIZE[0]))
    for axis in range(3):
        for side in (-1, 1):
            here = on_face[:, axis] & (np.sign(tris[:, 0, axis] - CENTRE[axis]) == side)
            assert here.sum() == 2
            u, v = [a for a in range(3) if a != axis]
            assert areas(tris[here]).sum() == pytest.approx(SIZE[u] * SIZE[v])


def test_box_triangles_point_outwards() -> None:
    tris = box_triangles(CENTRE, SIZE)
    n = normals(tris)
    outward = tris.mean(axis=1) - CENTRE
    assert (np.einsum("ij,ij->i", n, outward) > 0).all()
    # each normal is the face's axis, signed outwards
    unit = n / np.linalg.norm(n, axis=1)[:, None]
    assert np.allclose(np.abs(unit).max(axis=1), 1.0)
    # the divergence theorem: the signed volume of a closed outward surface is the box's volume, positive
    volume = np.einsum("ij,ij->i", tris[:, 0], np.cross(tris[:, 1], tris[:, 2])).sum() / 6
    assert volume == pytest.approx(np.prod(SIZE), rel=1e-12)


# --- subdivide ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("max_edge", [0.05, 0.013, 0.004])
def test_subdivide_keeps_the_area_and_bounds_every_edge(max_edge: float) -> None:
    rng = np.random.default_rng(1)
    tris = random_triangles(rng, 20, 0.05)
    out = subdivide(tris, max_edge)
    assert out.ndim == 3 and out.shape[1:] == (3, 3)
    assert edge_lengths(out).max() <= max_edge
    assert areas(out).sum() == pytest.approx(areas(tris).sum(), rel=1e-10)
    assert len(out) > len(tris)  # (some of them had to be cut)


def test_subdivide_leaves_short_triangles_alone() -> None:
    rng = np.random.default_rng(2)
    tris = random_triangles(rng, 6, 0.01)
    out = subdivide(tris, float(edge_lengths(tris).max()))
    assert out.shape == tris.shape
    assert np.array_equal(np.sort(out.reshape(len(out), -1), axis=0), np.sort(tris.reshape(len(tris), -1), axis=0))


def test_subdivide_partitions_the_triangle_and_keeps_its_orientation() -> None:
    """Every piece lies in the triangle, faces the same way, and every random point of the triangle is in
    exactly one piece: the same surface, not overlapping pieces of the right total area."""
    tri = np.array([[0.0, 0.0, 0.0], [0.11, 0.01, 0.02], [0.03, 0.07, -0.01]])
    pieces = subdivide(tri[None], 0.02)
    assert edge_lengths(pieces).max() <= 0.02
    n0 = normals(tri[None])[0]
    assert (normals(pieces) @ n0 > 0).all()
    for piece in pieces:
        b = barycentric(tri, piece)
        assert (b >= -1e-12).all()
        # in the plane: the corner is the barycentric combination of the triangle's
        assert np.allclose(b @ tri, piece, atol=1e-14)
    rng = np.random.default_rng(3)
    pts = sample_surface(tri[None], 2000, rng)
    inside = np.stack([(barycentric(p, pts) >= -1e-9).all(axis=1) for p in pieces])  # (pieces, points)
    strictly = np.stack([(barycentric(p, pts) > 1e-9).all(axis=1) for p in pieces])
    assert inside.any(axis=0).all()  # covered
    assert (strictly.sum(axis=0) <= 1).all()  # not overlapping


# --- surface_points ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("surface", ["box", "tetrahedron"])
def test_surface_points_cover_the_surface_within_delta(surface: str) -> None:
    tris = box_triangles(CENTRE, SIZE) if surface == "box" else tetrahedron(0.09)
    pts = surface_points(tris, DELTA)
    rng = np.random.default_rng(4)
    probe = sample_surface(tris, 20000, rng)
    edges = (tris + tris[:, [1, 2, 0]]).reshape(-1, 3) / 2
    probe = np.concatenate([probe, tris.reshape(-1, 3), edges])  # and the corners and edge midpoints
    assert nearest_distance(probe, pts).max() <= DELTA
    # not vacuous: a coarser net (a quarter of the points) leaves some of the surface uncovered
    assert nearest_distance(probe, pts[::4]).max() > DELTA


def test_surface_points_lie_on_the_surface_and_are_a_sparse_net() -> None:
    tris = box_triangles(CENTRE, SIZE)
    pts = surface_points(tris, DELTA)
    # on the box's surface: inside it, and on one of its faces
    rel = np.abs(pts - CENTRE) / (SIZE / 2)
    assert rel.max() <= 1 + 1e-9
    assert np.isclose(rel.max(axis=1), 1.0, atol=1e-9).all()
    # the greedy net keeps each point more than 3 delta / 4 from every one kept before it
    from scipy.spatial.distance import pdist

    assert pdist(pts).min() > 0.75 * DELTA * (1 - 1e-9)
    # far fewer than a grid at delta / 4 would need: about the area over the area each one covers
    area = 2 * (SIZE[0] * SIZE[1] + SIZE[1] * SIZE[2] + SIZE[2] * SIZE[0])
    assert len(pts) < 3 * area / (np.pi * (0.75 * DELTA / 2) ** 2)


def test_surface_points_are_deterministic() -> None:
    tris = tetrahedron(0.07)
    assert np.array_equal(surface_points(tris, DELTA), surface_points(tris.copy(), DELTA))


# --- enclosing_ball ------------------------------------------------------------------------------------------


def contains(ball: Ball, pts: np.ndarray, margin: float = 0.0) -> bool:
    """Every point (N, 3), with ``margin`` m around it, inside the ball (to round-off)."""
    d = np.linalg.norm(pts - np.array(ball.centre), axis=1) + margin
    return bool((d <= ball.radius * (1 + 1e-12)).all())


def test_enclosing_ball_of_cube_corners_is_the_circumscribed_ball() -> None:
    side = 0.1
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float) * side
    corners += np.array([0.3, -0.2, 0.5])
    ball = enclosing_ball(corners)
    assert contains(ball, corners)
    assert ball.radius == pytest.approx(np.sqrt(3) / 2 * side, rel=1e-3)
    assert np.allclose(ball.centre, corners.mean(axis=0), atol=1e-3 * side)


def test_enclosing_ball_margin_is_added_to_the_exact_largest_distance() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(300, 3)) * 0.02
    plain, padded = enclosing_ball(pts), enclosing_ball(pts, margin=0.007)
    assert padded.centre == plain.centre
    assert padded.radius == pytest.approx(plain.radius + 0.007, abs=1e-15)
    far = float(np.linalg.norm(pts - np.array(plain.centre), axis=1).max())
    assert plain.radius == pytest.approx(far, abs=1e-15)  # no slack: a point lies on the sphere


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_enclosing_ball_is_close_to_the_smallest(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # points on a sphere of radius 5 cm (the smallest ball is at most that), lopsided: most on one cap
    v = rng.normal(size=(400, 3))
    v[:350, 2] = np.abs(v[:350, 2]) + 1.0
    v /= np.linalg.norm(v, axis=1)[:, None]
    pts = v * 0.05 + rng.normal(size=3)
    ball = enclosing_ball(pts)
    assert contains(ball, pts)
    from scipy.spatial.distance import pdist

    assert ball.radius >= pdist(pts).max() / 2 - 1e-12  # any enclosing ball is at least half the diameter
    assert ball.radius <= 0.05 * 1.02
    # two points: the ball on their segment as diameter
    pair = enclosing_ball(np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]))
    assert pair.radius == pytest.approx(0.1, rel=1e-3)


# --- cover, assign ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_box_points() -> np.ndarray:
    return surface_points(box_triangles(CENTRE, SMALL), DELTA)


@pytest.mark.parametrize("max_radius", [0.1, 0.025, 0.015])
def test_cover_holds_every_fine_sphere_in_a_small_enough_ball(max_radius: float, small_box_points: np.ndarray
                                                               ) -> None:
    pts = small_box_points
    balls = cover(pts, DELTA, max_radius)
    radii = np.array([b.radius for b in balls])
    assert (radii <= max_radius).all()
    owner = assign(pts, DELTA, balls)  # raises when some fine sphere is in no ball
    c = np.array([b.centre for b in balls])
    far = np.linalg.norm(pts - c[owner], axis=1) + DELTA
    assert (far <= radii[owner] * (1 + 1e-9)).all()
    # the balls are no more than they need to be: each holds some fine sphere, and one ball would not do
    assert set(owner.tolist()) == set(range(len(balls)))
    whole = enclosing_ball(pts, DELTA).radius
    assert (len(balls) == 1) == (whole <= max_radius)


def test_cover_stops_at_single_spheres() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05], [0.03, 0.03, 0.03]])
    balls = cover(pts, DELTA, 0.0)  # no ball can be that small: each fine sphere gets its own
    assert len(balls) == len(pts)
    assert np.allclose([b.radius for b in balls], DELTA)
    assert np.allclose(np.sort(np.array([b.centre for b in balls]), axis=0), np.sort(pts, axis=0))


def test_cover_is_deterministic(small_box_points: np.ndarray) -> None:
    assert cover(small_box_points, DELTA, 0.02) == cover(small_box_points.copy(), DELTA, 0.02)


def test_assign_takes_the_nearest_ball_that_holds_the_sphere() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.06, 0.0, 0.0]])
    balls = (Ball((0.0, 0.0, 0.0), 0.05), Ball((0.05, 0.0, 0.0), 0.05), Ball((0.0, 0.0, 0.0), 0.2))
    owner = assign(pts, DELTA, balls)
    # point 0: balls 0 and 2 hold it, both at distance 0 (the first); point 1: all three, ball 1 nearest;
    # point 2: ball 1 (0.01 + delta <= 0.05) and ball 2
    assert owner.tolist() == [0, 1, 1]


def test_assign_raises_when_the_balls_do_not_cover(small_box_points: np.ndarray) -> None:
    pts = small_box_points
    balls = cover(pts, DELTA, 0.025)
    shrunk = tuple(Ball(b.centre, b.radius - 0.002) for b in balls)
    with pytest.raises(ValueError, match="outside every coarse ball"):
        assign(pts, DELTA, shrunk)
    moved = tuple(Ball((b.centre[0] + 0.01, b.centre[1], b.centre[2]), b.radius) for b in balls)
    with pytest.raises(ValueError, match=r"by up to \d+\.\d mm"):
        assign(pts, DELTA, moved)
    # a ball holding the centre but not the whole sphere does not count
    with pytest.raises(ValueError):
        assign(np.zeros((1, 3)), DELTA, (Ball((0.0, 0.0, 0.0), DELTA * 0.99),))
    assert assign(np.zeros((1, 3)), DELTA, (Ball((0.0, 0.0, 0.0), DELTA),)).tolist() == [0]
