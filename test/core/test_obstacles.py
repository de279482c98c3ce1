"""Obstacle model of one candidate (gomp_ros.core.obstacles): picked-object removal, required heights, boxes.

The scene is a synthetic raw height map on 5 mm cells: a bin floor at 1 cm, the picked box (4 cm across the
grasp axis x, 6 cm along y, top 6 cm) under a top-down grasp at (0.5, 0), and a neighbour 3 cm beyond the
+x jaw (top 9 cm). Cell centres sit half a cell off the box edges, so every cell is clearly in or out.
"""

from __future__ import annotations

import numpy as np
import pytest

from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.obstacles import ObstacleModel, build_obstacles, picked_region, without_picked

CELL = 0.005
ORIGIN = np.array([0.3525, -0.1475])  # cell centres at ... 0.4775, 0.4825 ...: box edges fall between them
NX = NY = 60  # x 0.3525 .. 0.6475, y -0.1475 .. 0.1475
FLOOR = 0.01
GRASP_XY = np.array([0.5, 0.0])
BOX = (0.48, 0.52, -0.03, 0.03)  # x0, x1, y0, y1 (m): the picked box
BOX_TOP = 0.06
HALF_WIDTH = 0.045  # m, fingertip offset from the TCP along x
JAW = HALF_WIDTH - 0.003  # the jaw half width the planner passes (gripper_half_width - JAW_MARGIN)
NEIGHBOUR = (GRASP_XY[0] + HALF_WIDTH + 0.03, 0.615, -0.03, 0.03)  # 3 cm beyond the +x jaw (x = 0.545)
NEIGHBOUR_TOP = 0.09
TCP_Z = BOX_TOP - 0.015  # the TCP 1.5 cm below the top face
CLEARANCE = 0.01
PICK_RADIUS = HALF_WIDTH + 0.03
CAP_TCP = TCP_Z - 0.002  # the TCP's cap
CAP_OBJECT = FLOOR - 0.002  # the held object's bottom rests on the floor: its cap


def grasp_pose(x: float = GRASP_XY[0], y: float = GRASP_XY[1], z: float = TCP_Z) -> np.ndarray:
    """Top-down TCP pose: z = (0, 0, -1), grasp axis x = (1, 0, 0), y = z cross x."""
    t = np.eye(4)
    t[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    t[:3, 3] = [x, y, z]
    return t


def cells_in(hm: HeightMap, rect: tuple[float, float, float, float]) -> np.ndarray:
    X, Y = hm.cell_xy()
    x0, x1, y0, y1 = rect
    return (X > x0) & (X < x1) & (Y > y0) & (Y < y1)


def scene(neighbour: tuple[float, float, float, float] = NEIGHBOUR, neighbour_top: float = NEIGHBOUR_TOP
          ) -> HeightMap:
    hm = HeightMap(ORIGIN.copy(), CELL, np.full((NY, NX), FLOOR), np.ones((NY, NX), dtype=bool))
    z = hm.z.copy()
    z[cells_in(hm, neighbour)] = neighbour_top
    z[cells_in(hm, BOX)] = BOX_TOP
    return HeightMap(hm.origin, hm.cell, z, hm.observed)


def grown(mask: np.ndarray, cells: int = 1) -> np.ndarray:
    """mask grown by ``cells`` in the 8-neighbourhood (a square)."""
    out = mask.copy()
    for _ in range(cells):
        m = out.copy()
        m[1:, :] |= out[:-1, :]
        m[:-1, :] |= out[1:, :]
        out = m.copy()
        m[:, 1:] |= out[:, :-1]
        m[:, :-1] |= out[:, 1:]
        out = m
    return out


@pytest.fixture(scope="module")
def raw() -> HeightMap:
    return scene()


@pytest.fixture(scope="module")
def removed(raw: HeightMap) -> tuple[HeightMap, np.ndarray, float]:
    return without_picked(raw, grasp_pose(), JAW)


@pytest.fixture(scope="module")
def obstacles(removed: tuple[HeightMap, np.ndarray, float]) -> ObstacleModel:
    base, region, _ = removed
    return build_obstacles(base, region, grasp_pose(), np.array([CAP_TCP, CAP_OBJECT]), np.zeros((0, 6)),
                           CLEARANCE, PICK_RADIUS)


def required_at(obs: ObstacleModel, point: int, x: float, y: float, z: float = 0.0) -> tuple[float, np.ndarray]:
    """Required height and gradient for collision point ``point`` at (x, y, z) (the others at the grasp)."""
    pos = np.tile([*GRASP_XY, TCP_Z], (obs.req.shape[0], 1))
    pos[point] = [x, y, z]
    r, g = obs.required(pos)
    return float(r[point]), g[point]


# --- picked_region, without_picked ------------------------------------------------------------------------


def test_scene_is_as_described(raw: HeightMap) -> None:
    box, nb = cells_in(raw, BOX), cells_in(raw, NEIGHBOUR)
    assert box.sum() == 8 * 12 and nb.sum() == 8 * 12
    assert np.all(raw.z[box] == BOX_TOP) and np.all(raw.z[nb] == NEIGHBOUR_TOP)
    assert np.all(raw.z[~box & ~nb] == FLOOR)


def test_picked_region_covers_the_top_and_not_the_neighbour(raw: HeightMap) -> None:
    region = picked_region(raw, grasp_pose(), JAW)
    box = cells_in(raw, BOX)
    assert region.dtype == bool and region.shape == raw.shape
    assert np.all(region[box])  # the whole top face
    assert np.all(~region | grown(box, 1))  # grown by at most one cell for the edges
    assert not np.any(region & cells_in(raw, NEIGHBOUR))


def test_neighbour_touching_at_the_same_height_across_the_jaw_line_is_kept() -> None:
    # a neighbour at the box's height, touching it along its +x side and reaching well past the jaw line
    touching = (BOX[1], 0.6, BOX[2], BOX[3])
    raw = scene(touching, BOX_TOP)
    region = picked_region(raw, grasp_pose(), JAW)
    X, _ = raw.cell_xy()
    assert np.all(region[cells_in(raw, BOX)])
    # nothing beyond the jaws (along the grasp axis) is erased
    assert not np.any(region & (np.abs(X - GRASP_XY[0]) > JAW))
    beyond = cells_in(raw, touching) & (X > GRASP_XY[0] + HALF_WIDTH)
    assert beyond.sum() >= 8 * 12
    base, _, _ = without_picked(raw, grasp_pose(), JAW)
    assert np.all(base.z[beyond] == BOX_TOP)


def rim_scene(rim_point_x: float) -> tuple[HeightMap, np.ndarray]:
    """A box whose face ends 0.5 mm inside the +x jaw line: the cells whose centres lie just past the line
    (x = 0.5425) read the box's top, from a highest point at ``rim_point_x``; every other cell's highest point
    is its centre. Returns the map and those rim cells."""
    face = GRASP_XY[0] + JAW - 0.0005
    hm = HeightMap(ORIGIN.copy(), CELL, np.full((NY, NX), FLOOR), np.ones((NY, NX), dtype=bool))
    X, Y = hm.cell_xy()
    z = hm.z.copy()
    z[cells_in(hm, (BOX[0], face, BOX[2], BOX[3]))] = BOX_TOP
    rim = np.isclose(X, 0.5425) & (Y > BOX[2]) & (Y < BOX[3])
    z[rim] = BOX_TOP
    top = np.stack([X, Y], axis=-1)
    top[rim, 0] = rim_point_x
    return HeightMap(hm.origin, hm.cell, z, hm.observed, top), rim


def test_a_rim_cell_on_the_jaw_line_goes_with_the_object_when_its_points_are_between_the_jaws() -> None:
    hm, rim = rim_scene(GRASP_XY[0] + JAW - 0.001)
    assert rim.sum() == 12
    assert np.all(picked_region(hm, grasp_pose(), JAW)[rim])
    # by the cell centres alone it would stay (the centre is past the jaw line): a fingertip beside the box
    # would read the box's top
    no_points = HeightMap(hm.origin, hm.cell, hm.z, hm.observed)
    assert not np.any(picked_region(no_points, grasp_pose(), JAW)[rim])


def test_a_cell_on_the_jaw_line_whose_points_are_beyond_it_stays() -> None:
    # the same height right there, but sensed past the jaw line: a neighbour flush with the box
    hm, rim = rim_scene(GRASP_XY[0] + JAW + 0.0015)
    region = picked_region(hm, grasp_pose(), JAW)
    assert not np.any(region[rim])
    base, _, _ = without_picked(hm, grasp_pose(), JAW)
    assert np.all(base.z[rim] == BOX_TOP)


def test_nothing_sensed_at_the_grasp_gives_an_empty_region(raw: HeightMap) -> None:
    high = grasp_pose(z=BOX_TOP + 0.2)  # 20 cm above anything under it
    assert not picked_region(raw, high, JAW).any()
    off = grasp_pose(x=2.0)  # off the map
    assert not picked_region(raw, off, JAW).any()
    base, region, floor = without_picked(raw, off, JAW)
    assert not region.any() and floor == FLOOR_Z
    np.testing.assert_array_equal(base.z, raw.z)


def test_without_picked_lowers_the_region_to_the_floor(raw: HeightMap,
                                                       removed: tuple[HeightMap, np.ndarray, float]) -> None:
    base, region, floor = removed
    np.testing.assert_array_equal(region, picked_region(raw, grasp_pose(), JAW))
    assert floor == pytest.approx(FLOOR)
    assert np.all(base.z[region] == pytest.approx(FLOOR))
    np.testing.assert_array_equal(base.z[~region], raw.z[~region])  # nothing else changes
    assert np.all(base.z[cells_in(raw, NEIGHBOUR)] == NEIGHBOUR_TOP)
    assert base.z.max() == NEIGHBOUR_TOP
    np.testing.assert_array_equal(base.origin, raw.origin)
    assert base.cell == raw.cell
    # the input is left alone
    assert np.all(raw.z[cells_in(raw, BOX)] == BOX_TOP)


def test_without_picked_floor_is_at_most_the_tcp(raw: HeightMap) -> None:
    # a TCP 5 mm under the floor level (a grasp pushed too deep): the object cannot rest below the TCP
    _, region, floor = without_picked(raw, grasp_pose(z=FLOOR - 0.005), JAW)
    assert region.any()
    assert floor == pytest.approx(FLOOR - 0.005)


# --- required heights -------------------------------------------------------------------------------------


def test_required_covers_the_map_plus_clearance_away_from_the_grasp(raw: HeightMap, obstacles: ObstacleModel
                                                                    ) -> None:
    X, Y = raw.cell_xy()
    away = np.hypot(X - GRASP_XY[0], Y - GRASP_XY[1]) > PICK_RADIUS
    xy = np.stack([X[away], Y[away]], axis=-1)
    for point in range(2):
        pos = np.zeros((len(xy), 2, 3))
        pos[:, :, :2] = xy[:, None]
        r, _ = obstacles.required(pos)
        assert np.all(r[:, point] >= raw.z[away] + CLEARANCE - 1e-9), point


def test_required_is_dilated_beside_the_neighbour(obstacles: ObstacleModel) -> None:
    # 1.2 cm beyond the neighbour's far side and beyond its +y side, at its top height: below the full
    # requirement (top + clearance). The envelope is 2 cm wide from the last cell's centre, less the 5 mm
    # smoothing ramp: from the neighbour's edge (a quarter cell past that centre) it holds fully to 1.25 cm.
    for x, y in [(NEIGHBOUR[1] + 0.012, 0.0), (0.595, NEIGHBOUR[3] + 0.012)]:
        assert np.hypot(x - GRASP_XY[0], y - GRASP_XY[1]) > PICK_RADIUS
        r, _ = required_at(obstacles, 0, x, y, NEIGHBOUR_TOP)
        assert r == pytest.approx(NEIGHBOUR_TOP + CLEARANCE, abs=1e-9), (x, y)
    # further out it ramps down to the floor's requirement, never below it
    xs = NEIGHBOUR[1] + np.linspace(0.0, 0.03, 31)
    pos = np.zeros((len(xs), 2, 3))
    pos[:, :, 0], pos[:, :, 1] = xs[:, None], 0.0
    r, g = obstacles.required(pos)
    assert np.all(np.diff(r[:, 0]) <= 1e-12)
    assert r[-1, 0] == pytest.approx(FLOOR + CLEARANCE, abs=1e-9)
    assert np.all(g[:, 0, 0] <= 1e-12)  # the slope points back at the neighbour
    # 5 cm beyond it the floor is all that counts
    r, g = required_at(obstacles, 0, 0.595, NEIGHBOUR[3] + 0.05)
    assert r == pytest.approx(FLOOR + CLEARANCE, abs=1e-9)
    np.testing.assert_allclose(g, 0.0, atol=1e-9)


def test_required_at_the_neighbour_is_its_top_plus_clearance(obstacles: ObstacleModel) -> None:
    for point in range(2):
        r, g = required_at(obstacles, point, 0.595, 0.0)
        assert r == pytest.approx(NEIGHBOUR_TOP + CLEARANCE, abs=1e-9)
        np.testing.assert_allclose(g, 0.0, atol=1e-9)


def test_picked_region_gives_the_cap_at_the_start_height(obstacles: ObstacleModel, raw: HeightMap) -> None:
    # the held object's bottom, resting on the floor under the grasp: only its cap is required there, not
    # the floor plus the clearance (let alone the object's own top)
    full = FLOOR + CLEARANCE
    r, _ = required_at(obstacles, 1, *GRASP_XY, FLOOR)
    assert r == pytest.approx(CAP_OBJECT, abs=1e-12)
    assert r < full and r <= FLOOR
    # the TCP at its start height is clear too, by its own margin
    r, _ = required_at(obstacles, 0, *GRASP_XY, TCP_Z)
    assert r <= CAP_TCP
    # anywhere on the removed top face
    X, Y = raw.cell_xy()
    top = cells_in(raw, BOX)
    pos = np.zeros((top.sum(), 2, 3))
    pos[:, :, 0], pos[:, :, 1] = X[top][:, None], Y[top][:, None]
    r, _ = obstacles.required(pos)
    np.testing.assert_allclose(r[:, 1], CAP_OBJECT, atol=1e-12)
    assert np.all(r[:, 0] <= CAP_TCP + 1e-12)


def test_pick_zone_above_low_cells_gives_the_cap(obstacles: ObstacleModel) -> None:
    # 0.5 cm from the neighbour's wall, inside the pick zone, over floor cells: the TCP at its cap height
    # is fine (it may leave upwards), though the envelope of the neighbour is higher there
    x = NEIGHBOUR[0] - 0.005
    assert np.hypot(x - GRASP_XY[0], 0.0) < PICK_RADIUS
    r_tcp, _ = required_at(obstacles, 0, x, 0.0, CAP_TCP)
    assert r_tcp == pytest.approx(CAP_TCP, abs=1e-12)
    # the object's bottom has a cap under the floor: for it no cell there is free, the full envelope holds
    r_obj, _ = required_at(obstacles, 1, x, 0.0)
    assert r_obj > NEIGHBOUR_TOP - 0.01
    assert r_obj > CAP_TCP + 0.03


def test_required_off_the_map_is_the_table(obstacles: ObstacleModel) -> None:
    pos = np.array([[[2.0, 2.0, 0.5], [-1.0, 0.0, 0.0]], [[0.5, 5.0, 0.0], [0.5, -5.0, 1.0]]])
    r, g = obstacles.required(pos)
    assert r.shape == (2, 2) and g.shape == (2, 2, 2)
    np.testing.assert_allclose(r, FLOOR_Z + CLEARANCE, atol=1e-12)
    np.testing.assert_array_equal(g, 0.0)


def test_required_broadcasts_over_waypoints(obstacles: ObstacleModel) -> None:
    rng = np.random.default_rng(4)
    pos = rng.uniform([0.36, -0.14, 0.0], [0.64, 0.14, 0.1], size=(5, 7, 2, 3))
    r, g = obstacles.required(pos)
    assert r.shape == (5, 7, 2) and g.shape == (5, 7, 2, 2)
    for i, j in [(0, 0), (3, 5), (4, 6)]:
        r1, g1 = obstacles.required(pos[i, j])
        np.testing.assert_array_equal(r[i, j], r1)
        np.testing.assert_array_equal(g[i, j], g1)


# --- height_rows --------------------------------------------------------------------------------------------


def plane(slope: tuple[float, float], n: int = 80) -> HeightMap:
    ys, xs = np.mgrid[0:n, 0:n] * CELL
    z = 0.05 + slope[0] * xs + slope[1] * ys
    return HeightMap(np.zeros(2), CELL, z, np.ones((n, n), dtype=bool))


def test_height_rows_predict_the_change_on_a_slope() -> None:
    slope = np.array([0.4, -0.25])
    hm = plane(tuple(slope))
    far = grasp_pose(x=10.0, y=10.0)  # no pick zone on the map
    obs = build_obstacles(hm, np.zeros(hm.shape, dtype=bool), far, np.array([-1.0, -1.0]), np.zeros((0, 6)),
                          CLEARANCE, PICK_RADIUS)
    rng = np.random.default_rng(2)
    m, n = 40, 6
    # away from the map's edges (the dilation and smoothing run into them)
    pos = np.concatenate([rng.uniform(0.12, 0.28, size=(m, 2, 2)), rng.uniform(0.0, 0.3, size=(m, 2, 1))], -1)
    jac = rng.normal(scale=0.3, size=(m, 2, 3, n))
    dq = rng.normal(scale=0.03, size=(m, n))  # moves each point by 1-2 cm
    coef, lower = obs.height_rows(pos, jac)
    assert coef.shape == (m, 2, n) and lower.shape == (m, 2)
    r0, g0 = obs.required(pos)
    np.testing.assert_allclose(g0, np.broadcast_to(slope, g0.shape), atol=1e-9)
    np.testing.assert_allclose(lower, r0 - pos[..., 2], atol=1e-15)
    # the row: z gains J_z dq, the requirement g . J_xy dq
    np.testing.assert_allclose(coef, jac[..., 2, :] - np.einsum("k,mpkj->mpj", slope, jac[..., :2, :]),
                               atol=1e-9)
    moved = pos + np.einsum("mpkj,mj->mpk", jac, dq)
    r1, _ = obs.required(moved)
    true = (moved[..., 2] - r1) - (pos[..., 2] - r0)
    predicted = np.einsum("mpj,mj->mp", coef, dq)
    lateral = np.einsum("k,mpk->mp", slope, moved[..., :2] - pos[..., :2])
    assert np.median(np.abs(lateral)) > 3e-3  # the requirement changes by several mm: not trivial
    # the requirement may be sampled per cell (a step of up to one cell's rise), never more than that off
    np.testing.assert_allclose(predicted, true, atol=np.abs(slope).sum() * CELL + 1e-9)
    assert np.mean(np.abs(predicted - true)) < 0.5 * np.abs(slope).sum() * CELL


def test_height_rows_near_a_wall_push_away_from_it(obstacles: ObstacleModel) -> None:
    # the object's bottom 1 cm outside the neighbour's far side (its envelope slopes down in +x there)
    pos = np.array([[[*GRASP_XY, TCP_Z], [NEIGHBOUR[1] + 0.01, 0.0, 0.05]]])
    jac = np.zeros((1, 2, 3, 3))
    jac[..., :, :] = np.eye(3)  # dq moves the point by dq
    coef, lower = obstacles.height_rows(pos, jac)
    assert lower[0, 1] > 0.0  # inside the envelope
    assert coef[0, 1, 2] == pytest.approx(1.0)
    assert coef[0, 1, 0] > 0.0  # moving away (+x) helps, as moving up does
    assert abs(coef[0, 1, 1]) < 1e-9


def test_slope_is_capped() -> None:
    hm = plane((8.0, 0.0))
    obs = build_obstacles(hm, np.zeros(hm.shape, dtype=bool), grasp_pose(x=10.0), np.array([-1.0]),
                          np.zeros((0, 6)), CLEARANCE, PICK_RADIUS)
    _, g = obs.required(np.array([[0.2, 0.2, 0.0]]))
    assert np.linalg.norm(g[0]) == pytest.approx(3.0)
    assert g[0, 0] > 0.0


# --- box_distance ---------------------------------------------------------------------------------------------

CENTRE = np.array([0.5, 0.2, 0.3])
SIZE = np.array([0.2, 0.1, 0.4])  # half extents 0.1, 0.05, 0.2


def with_boxes(boxes: np.ndarray) -> ObstacleModel:
    one = np.zeros((1, 2, 2))
    return ObstacleModel(origin=np.zeros(2), cell=CELL, req=one, guide=one, boxes=boxes, clearance=CLEARANCE)


CASES = [
    # point, signed distance, normal
    ((0.5, 0.2, 0.55), 0.05, (0.0, 0.0, 1.0)),  # above the top face
    ((0.3, 0.22, 0.3), 0.1, (-1.0, 0.0, 0.0)),  # beside the -x face
    ((0.65, 0.3, 0.31), 0.05 * np.sqrt(2), (np.sqrt(0.5), np.sqrt(0.5), 0.0)),  # off the +x +y edge
    ((0.7, 0.1, 0.0), 0.15, (0.1 / 0.15, -0.05 / 0.15, -0.1 / 0.15)),  # off the +x -y -z corner
    ((0.52, 0.23, 0.35), -0.02, (0.0, 1.0, 0.0)),  # inside, 2 cm from the +y face
    ((0.43, 0.19, 0.15), -0.03, (-1.0, 0.0, 0.0)),  # inside, 3 cm from the -x face
]


@pytest.mark.parametrize(("point", "sd", "normal"), CASES)
def test_box_distance_against_hand_computed_values(point: tuple, sd: float, normal: tuple) -> None:
    obs = with_boxes(np.array([[*CENTRE, *SIZE]]))
    d, n = obs.box_distance(np.array(point))
    assert d.shape == () and n.shape == (3,)
    assert float(d) == pytest.approx(sd, abs=1e-12)
    np.testing.assert_allclose(n, normal, atol=1e-12)


def test_box_distance_normal_is_the_gradient() -> None:
    obs = with_boxes(np.array([[*CENTRE, *SIZE]]))
    eps = 1e-6
    for point, _, _ in CASES:
        p = np.array(point)
        _, n = obs.box_distance(p)
        fd = [(obs.box_distance(p + eps * e)[0] - obs.box_distance(p - eps * e)[0]) / (2 * eps) for e in np.eye(3)]
        np.testing.assert_allclose(fd, n, atol=1e-6)


def test_box_distance_takes_the_nearest_box_and_broadcasts() -> None:
    other = np.array([1.0, 0.2, 0.3, 0.1, 0.1, 0.1])  # a 10 cm cube at x = 1
    obs = with_boxes(np.array([[*CENTRE, *SIZE], other]))
    pos = np.array([[[0.8, 0.2, 0.3], [0.9, 0.2, 0.3]], [[0.61, 0.2, 0.3], [1.0, 0.2, 0.3]]])
    d, n = obs.box_distance(pos)
    assert d.shape == (2, 2) and n.shape == (2, 2, 3)
    np.testing.assert_allclose(d, [[0.15, 0.05], [0.01, -0.05]], atol=1e-12)
    np.testing.assert_allclose(n[0, 0], [-1.0, 0.0, 0.0], atol=1e-12)  # 15 cm to the cube's -x face
    np.testing.assert_allclose(n[0, 1], [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(n[1, 0], [1.0, 0.0, 0.0], atol=1e-12)  # 1 cm off the big box's +x face
    assert np.abs(n[1, 1]).sum() == pytest.approx(1.0)  # the cube's centre: one face's normal


def test_box_rows_are_the_linearized_distance() -> None:
    obs = with_boxes(np.array([[*CENTRE, *SIZE]]))
    pos = np.array([[[0.5, 0.2, 0.505], [0.65, 0.3, 0.31]]])
    jac = np.zeros((1, 2, 3, 3))
    jac[..., :, :] = np.eye(3)
    coef, lower = obs.box_rows(pos, jac)
    d, n = obs.box_distance(pos)
    np.testing.assert_allclose(coef, n, atol=1e-12)
    np.testing.assert_allclose(lower, CLEARANCE - d, atol=1e-12)
    assert lower[0, 0] > 0.0 > lower[0, 1]  # 5 mm from the top is inside the clearance; 7 cm is not


def test_no_boxes_is_infinitely_far() -> None:
    obs = with_boxes(np.zeros((0, 6)))
    pos = np.random.default_rng(0).normal(size=(4, 3, 3))
    d, n = obs.box_distance(pos)
    assert d.shape == (4, 3) and np.all(np.isposinf(d))
    assert n.shape == (4, 3, 3) and np.all(n == 0.0)


def test_swept_heights_keep_a_waypoint_up_before_the_cliff_it_crosses() -> None:
    from gomp_ros.core.sqp import _swept

    # a cliff at x = 0.095 m: 0 before it, 0.1 m after; one point, four waypoints moving 4 cm a step
    req = np.zeros((1, 4, 30))
    req[:, :, 10:] = 0.1
    model = ObstacleModel(origin=np.zeros(2), cell=0.01, req=req, guide=req, boxes=np.zeros((0, 6)),
                          clearance=0.0)
    x = np.array([0.002, 0.042, 0.082, 0.122])
    pos = np.stack([x, np.full(4, 0.015), np.zeros(4)], axis=1)[:, None, :]
    r, g = model.required(pos)
    assert r[:, 0].tolist() == pytest.approx([0.0, 0.0, 0.0, 0.1])  # waypoint 2 is on the low side
    rs, gs = _swept(model, pos, r, g)
    # halfway from waypoint 2 to 3 is past the cliff: 2 must already be up; 0 and 1 see only low cells
    assert rs[:, 0].tolist() == pytest.approx([0.0, 0.0, 0.1, 0.1])
    assert gs.shape == g.shape and np.all(rs >= r)
    assert r[2, 0] == 0.0  # the inputs are not changed in place


def _required_reference(o: ObstacleModel, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The required heights written out in numpy, array by array: each point's own nearest cell of its
    map (its patch where the window covers the cell, else the shared map), the guide's bilinear slope
    capped at MAX_SLOPE, the table plus clearance off the map."""
    from gomp_ros.core.obstacles import MAX_SLOPE

    ny, nx = o.grid_shape
    f = (pos[..., :2] - o.origin) / o.cell
    fx, fy = np.clip(f[..., 0], 0.0, nx - 1.000001), np.clip(f[..., 1], 0.0, ny - 1.000001)
    ix, iy = np.floor(fx).astype(int), np.floor(fy).astype(int)
    p = np.broadcast_to(np.arange(pos.shape[-2]), ix.shape)

    def at(own: np.ndarray, shared: np.ndarray | None, cy: np.ndarray, cx: np.ndarray) -> np.ndarray:
        if shared is None:
            return own[p, cy, cx]
        jy, jx = cy - o.window[0], cx - o.window[1]
        mine = (jy >= 0) & (jy < own.shape[1]) & (jx >= 0) & (jx < own.shape[2])
        return np.where(mine, own[p, np.clip(jy, 0, max(own.shape[1] - 1, 0)), np.clip(jx, 0, max(own.shape[2] - 1, 0))]
                        if own.size else 0.0, shared[cy, cx])

    r = at(o.req, o.shared_req, np.rint(fy).astype(int), np.rint(fx).astype(int))
    z00, z01 = at(o.guide, o.shared_guide, iy, ix), at(o.guide, o.shared_guide, iy, ix + 1)
    z10, z11 = at(o.guide, o.shared_guide, iy + 1, ix), at(o.guide, o.shared_guide, iy + 1, ix + 1)
    tx, ty = fx - ix, fy - iy
    gx = ((1 - ty) * (z01 - z00) + ty * (z11 - z10)) / o.cell
    gy = ((1 - tx) * (z10 - z00) + tx * (z11 - z01)) / o.cell
    inside = (f[..., 0] >= 0) & (f[..., 0] <= nx - 1) & (f[..., 1] >= 0) & (f[..., 1] <= ny - 1)
    cap = np.where(inside, np.minimum(1.0, MAX_SLOPE / np.maximum(np.sqrt(gx * gx + gy * gy), 1e-12)), 0.0)
    return np.where(inside, r, FLOOR_Z + o.clearance), np.stack([gx * cap, gy * cap], axis=-1)


@pytest.mark.parametrize("window", [None, (3, 5, 7, 6), (0, 0, 0, 0), (10, 12, 9, 9)])
def test_required_is_the_reference_bit_for_bit(window: tuple | None) -> None:
    """The compiled lookup against the numpy reference, on random maps, with and without shared maps and
    patch windows (one empty), points on and off the map and exactly on cell centres and edges."""
    rng = np.random.default_rng(7)
    n_points, ny, nx = 4, 20, 24
    shared = None
    if window is None:
        req, guide = rng.uniform(0, 0.2, (n_points, ny, nx)), rng.uniform(0, 0.2, (n_points, ny, nx))
        w = (0, 0)
    else:
        y0, x0, wy, wx = window
        req, guide = rng.uniform(0, 0.2, (n_points, wy, wx)), rng.uniform(0, 0.2, (n_points, wy, wx))
        shared = rng.uniform(0, 0.2, (ny, nx)), rng.uniform(0, 0.2, (ny, nx))
        w = (y0, x0)
    o = ObstacleModel(np.array([0.1, -0.2]), 0.005, req, guide, np.zeros((0, 6)), 0.01,
                      None if shared is None else shared[0], None if shared is None else shared[1], w)
    pos = rng.uniform([0.05, -0.25, 0.0], [0.25, -0.05, 0.3], (30, n_points, 3))
    pos[:5, :, :2] = np.round(pos[:5, :, :2] / 0.0025) * 0.0025 + [0.0, 0.0]  # on centres and edges
    r, g = o.required(pos)
    r_ref, g_ref = _required_reference(o, pos)
    np.testing.assert_array_equal(r, r_ref)
    np.testing.assert_array_equal(g, g_ref)


def test_box_distance_is_the_reference_bit_for_bit() -> None:
    """The compiled box distances against the per-pair definition in numpy: the bounding box's distance
    beyond BOX_NEAR, else the nearest box's (the first of equal ones; a duplicate box makes ties), the
    face normal inside."""
    from gomp_ros.core.obstacles import BOX_NEAR

    rng = np.random.default_rng(11)
    boxes = np.array([[0.5, 0.3, 0.1, 0.6, 0.02, 0.2], [0.5, -0.3, 0.1, 0.6, 0.02, 0.2],
                      [0.2, 0.0, 0.1, 0.02, 0.6, 0.2], [0.0, 0.6, 0.3, 0.3, 0.3, 0.6],
                      [0.5, 0.3, 0.1, 0.6, 0.02, 0.2]])
    o = ObstacleModel(np.zeros(2), 0.005, np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), boxes, 0.01)
    pos = np.concatenate([rng.uniform([-0.1, -0.5, -0.1], [1.0, 0.8, 0.7], (3000, 3)),
                          np.round(rng.uniform([-0.1, -0.5, -0.1], [1.0, 0.8, 0.7], (2000, 3)), 2),
                          rng.uniform([-1.0, -1.5, -1.0], [2.0, 1.8, 1.7], (1000, 3))])
    sd, n = o.box_distance(pos.reshape(60, 100, 3))
    lo = (boxes[:, :3] - boxes[:, 3:] / 2).min(axis=0)
    hi = (boxes[:, :3] + boxes[:, 3:] / 2).max(axis=0)
    gap = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
    sd_ref = np.sqrt(gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] + gap[:, 2] * gap[:, 2])
    n_ref = np.where(pos < lo, -1.0, 1.0) * gap / np.maximum(sd_ref, 1e-12)[:, None]
    for i in np.nonzero(sd_ref < BOX_NEAR)[0]:
        rel = pos[i] - boxes[:, :3]
        d = np.abs(rel) - boxes[:, 3:] / 2
        out = np.maximum(d, 0.0)
        norm = np.sqrt(out[:, 0] * out[:, 0] + out[:, 1] * out[:, 1] + out[:, 2] * out[:, 2])
        per_box = np.where(norm > 0, norm, d.max(axis=1))
        k = int(np.argmin(per_box))
        sign = np.where(rel[k] >= 0, 1.0, -1.0)
        sd_ref[i] = per_box[k]
        if per_box[k] > 0:
            n_ref[i] = sign * out[k] / max(norm[k], 1e-12)
        else:
            n_ref[i] = 0.0
            n_ref[i, int(np.argmax(d[k]))] = sign[int(np.argmax(d[k]))]
    np.testing.assert_array_equal(sd.ravel(), sd_ref)
    np.testing.assert_array_equal(n.reshape(-1, 3), n_ref)
    assert (sd_ref < 0).any() and (sd_ref >= BOX_NEAR).any()  # inside, near and far points all tested
