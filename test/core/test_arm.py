"""The robot's spheres on its chain (gomp_ros.core.arm, kernel ``arm_kernels.arm_rows``), against brute force
worked out here.

The scene: a bare table with a tall column under the forearm, a lower block beside the gripper and a static box
under it, on a 5 mm map. The reference positions of the spheres come from pinocchio (``RobotModel.fk_frame``),
the reference depth of a sphere of radius R is the exact one in the map's cells taken as columns (over a cell's
square how far it must rise, beside one R less its Euclidean distance to it, the floor's at least; also off the
map), and the reference box distance the exact signed distance.

- (a) ``coef`` is the derivative of ``-lower`` (central differences, where the row's sphere and what binds it
  do not switch);
- (b) a near ball's ``lower`` is the exact worst of its fine spheres; a far ball's is a bound of it; the map's
  edge and low cells included;
- (c) the forearm through a tall column is found, and named; the same arm over an empty table is clear;
- (d) without a map, the table: a link below the clearance is reported, by exactly how much.
"""

from __future__ import annotations

import numpy as np
import pytest

from gomp_ros.core.arm import NEAR, ArmModel
from gomp_ros.core.collision import SphereModel, load_spheres, robot_spheres
from gomp_ros.core.heightmap import FLOOR_Z
from gomp_ros.core.obstacles import ObstacleModel, block_tops, sphere_field
from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES
from gomp_ros.core.robot import RobotModel

CELL = 0.005
CLEARANCE = 0.01
Q0 = np.array([0.0, -1.2, 1.4, -1.77, -1.57, 0.0])  # TCP 17.5 cm above the table, pointing down
ORIGIN = np.array([0.2, -0.2])
SHAPE = (80, 100)  # (ny, nx): x 0.2 .. 0.695, y -0.2 .. 0.195
COLUMN = (0.33, 0.37, 0.0, 0.05, 0.47)  # x0, x1, y0, y1, top (m): under the forearm
BLOCK = (0.55, 0.60, 0.05, 0.09, 0.20)  # beside the gripper
BOX = np.array([[0.62, 0.11, 0.20, 0.06, 0.06, 0.04]])  # a static box under the gripper
TOL = 1e-9  # m
NO_BOXES = np.zeros((0, 6))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(tcp_offset=[0, 0, 0.15, 0, 0, 0, 1])


@pytest.fixture(scope="module")
def spheres() -> SphereModel:
    return robot_spheres(np.array(DEFAULT_GRIPPER_BOXES))


@pytest.fixture(scope="module")
def arm(robot: RobotModel, spheres: SphereModel) -> ArmModel:
    return ArmModel(robot, spheres)


def cells_in(rect: tuple[float, float, float, float], origin: np.ndarray = ORIGIN,
             shape: tuple[int, int] = SHAPE) -> np.ndarray:
    """(ny, nx) the cells whose centres lie in the rectangle (x0, x1, y0, y1)."""
    x = origin[0] + np.arange(shape[1]) * CELL
    y = origin[1] + np.arange(shape[0]) * CELL
    x0, x1, y0, y1 = rect
    return ((y > y0) & (y < y1))[:, None] & ((x > x0) & (x < x1))[None, :]


def scene_map(*rects: tuple[float, float, float, float, float]) -> np.ndarray:
    """(ny, nx) the floor with rectangles (x0, x1, y0, y1, top) raised."""
    z = np.full(SHAPE, FLOOR_Z)
    for *rect, top in rects:
        z[cells_in(tuple(rect))] = top
    return z


def obstacles(arm: ArmModel, z: np.ndarray | None, boxes: np.ndarray = NO_BOXES,
              origin: np.ndarray = ORIGIN, clearance: float = CLEARANCE) -> ObstacleModel:
    """The obstacle model of a ground map z (None: the table alone) and boxes, for the arm's spheres."""
    if z is None:
        return ObstacleModel(origin=origin, cell=CELL, req=np.zeros((0, 1, 1)), guide=np.zeros((0, 1, 1)),
                             boxes=boxes, clearance=clearance)
    reach = arm.fine_reach(clearance)
    return ObstacleModel(origin=origin, cell=CELL, req=np.zeros((0, 1, 1)), guide=np.zeros((0, 1, 1)), boxes=boxes,
                         clearance=clearance, ground=z, tops=block_tops(z), robot_clearance=clearance,
                         sphere_reach=reach, sphere_own=sphere_field(z, reach, CELL)[None])


def column_depth(p: np.ndarray, radius: float, z: np.ndarray | None, origin: np.ndarray, cell: float
                 ) -> np.ndarray:
    """(N,) m, how far a ball of ``radius`` centred at p (N, 3) is inside the cells of z taken as columns (each
    cell's square up to its height) and the floor under and around them: the largest of FLOOR_Z + radius - z,
    over a cell's square h + radius - z, and beside one radius less the Euclidean distance to it (to its top
    edge from above the top, to its side below it). Clear (<= 0) exactly where the ball keeps ``radius`` from
    every column. Every such cell is within ceil(radius / cell) cells of the point's nearest cell (on or off
    the map), so only those are looked at."""
    out = FLOOR_Z + radius - p[:, 2]
    if z is None:
        return out
    ny, nx = z.shape
    f = (p[:, :2] - origin) / cell
    ix, iy = np.rint(f[:, 0]).astype(int), np.rint(f[:, 1]).astype(int)
    k = int(np.ceil(radius / cell)) + 1
    for dy in range(-k, k + 1):
        for dx in range(-k, k + 1):
            jx, jy = ix + dx, iy + dy
            on = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
            h = z[np.clip(jy, 0, ny - 1), np.clip(jx, 0, nx - 1)]
            gx = np.maximum(np.abs(p[:, 0] - (origin[0] + jx * cell)) - cell / 2, 0.0)
            gy = np.maximum(np.abs(p[:, 1] - (origin[1] + jy * cell)) - cell / 2, 0.0)
            d2 = gx * gx + gy * gy
            use = on & (d2 < radius * radius)
            above = np.maximum(p[:, 2] - h, 0.0)
            depth = np.where(d2 == 0.0, h + radius - p[:, 2], radius - np.sqrt(d2 + above * above))
            out = np.where(use, np.maximum(out, depth), out)
    return out


def box_distance(p: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) m, the exact signed distance of points p (N, 3) to the nearest box (K, 6); +inf without boxes."""
    best = np.full(len(p), np.inf)
    for box in boxes:
        d = np.abs(p - box[:3]) - box[3:] / 2
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
        best = np.minimum(best, np.where((d > 0).any(axis=1), outside, d.max(axis=1)))
    return best


def world(robot: RobotModel, frames: tuple[str, ...], local: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 3) points ``local`` (N, 3) fixed to ``frames`` (N,) at q, by pinocchio."""
    out = np.empty_like(local)
    names = np.array(frames)
    for f in dict.fromkeys(frames):
        t = robot.fk_frame(q, f)
        mine = names == f
        out[mine] = local[mine] @ t[:3, :3].T + t[:3, 3]
    return out


def fine_lower(robot: RobotModel, spheres: SphereModel, q: np.ndarray, z: np.ndarray | None, boxes: np.ndarray,
               origin: np.ndarray = ORIGIN, clearance: float = CLEARANCE) -> np.ndarray:
    """(F,) m, how far each fine sphere (with the clearance) is inside the columns or a box at q."""
    owner = spheres.fine_owner()
    p = world(robot, tuple(spheres.frames[b] for b in owner), spheres.fine, q)
    r = spheres.delta + clearance
    v = column_depth(p, r, z, origin, CELL)
    return np.maximum(v, r - box_distance(p, boxes)) if len(boxes) else v


def brute_lower(robot: RobotModel, spheres: SphereModel, q: np.ndarray, z: np.ndarray | None, boxes: np.ndarray,
                origin: np.ndarray = ORIGIN, clearance: float = CLEARANCE) -> np.ndarray:
    """(B,) m, per coarse ball the worst of all its fine spheres."""
    v = fine_lower(robot, spheres, q, z, boxes, origin, clearance)
    out = np.full(spheres.n_balls, -np.inf)
    np.maximum.at(out, spheres.fine_owner(), v)
    return out


def random_configurations(n: int, seed: int, spread: float = 0.15) -> np.ndarray:
    return Q0 + np.random.default_rng(seed).uniform(-spread, spread, size=(n, 6))


# --- (b) exactness ---------------------------------------------------------------------------------------------


def test_scene_puts_balls_near_every_kind_of_obstacle(arm: ArmModel, robot: RobotModel, spheres: SphereModel
                                                      ) -> None:
    """The scene of the tests below is what they need: near balls over the column, the block and the box."""
    z = scene_map(COLUMN, BLOCK)
    obs = obstacles(arm, z, BOX)
    lower = arm.rows(random_configurations(12, 0), obs, jacobians=False).lower
    near = lower >= -NEAR
    assert near.sum() >= 30
    labels = {arm.labels[b] for b in np.nonzero(near.any(axis=0))[0]}
    assert {"forearm_link", "gripper", "upper_arm_link"} <= labels
    assert (lower > 0).any() and (lower[near] < 0).any()  # some inside, some near but clear


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_near_balls_are_their_worst_fine_sphere_and_far_ones_a_bound(seed: int, arm: ArmModel, robot: RobotModel,
                                                                     spheres: SphereModel) -> None:
    z = scene_map(COLUMN, BLOCK)
    obs = obstacles(arm, z, BOX)
    qs = random_configurations(6, seed)
    rows = arm.rows(qs, obs, jacobians=False)
    compared = 0
    for m, q in enumerate(qs):
        exact = brute_lower(robot, spheres, q, z, BOX)
        near = rows.lower[m] >= -NEAR
        assert rows.lower[m][near] == pytest.approx(exact[near], abs=TOL)
        assert (rows.lower[m] >= exact - TOL).all()
        compared += int(near.sum())
        # the row's sphere is one of the ball's own; the centres are the balls' at q
        ball_pos = world(robot, spheres.frames, spheres.centres, q)
        assert np.allclose(rows.centres[m], ball_pos, atol=1e-12)
        owner = spheres.fine_owner()
        chosen = rows.which[m] >= 0
        assert (owner[rows.which[m][chosen]] == np.nonzero(chosen)[0]).all()
    assert compared >= 10


def test_over_low_cells_the_rows_stay_a_bound(arm: ArmModel, robot: RobotModel, spheres: SphereModel) -> None:
    """Cells no higher than arm.FLAT above the floor are taken as flat at their highest: conservative."""
    rng = np.random.default_rng(3)
    z = scene_map(COLUMN)
    low = rng.random(SHAPE) < 0.2
    z[low & (z == FLOOR_Z)] = rng.uniform(0.0, 0.009, size=SHAPE)[low & (z == FLOOR_Z)]
    obs = obstacles(arm, z, BOX)
    qs = random_configurations(6, 4, spread=0.3)
    rows = arm.rows(qs, obs, jacobians=False)
    for m, q in enumerate(qs):
        assert (rows.lower[m] >= brute_lower(robot, spheres, q, z, BOX) - TOL).all()


def test_a_wall_at_the_map_edge_is_seen_from_beside_the_map(arm: ArmModel, robot: RobotModel,
                                                            spheres: SphereModel) -> None:
    """The map's first column of cells is a wall; the arm is just off the map beside it. The exact requirement
    counts those cells (they are within reach), so the rows must too: a wall is no less a wall at the map's edge.
    (The same wall with floor cells before it, as many as the fine spheres reach, is found.)"""
    owner = spheres.fine_owner()
    p = world(robot, tuple(spheres.frames[b] for b in owner), spheres.fine, Q0)
    k = int(np.argmax(p[:, 0]))  # the fine sphere farthest along +x
    r = spheres.delta + CLEARANCE
    gap = 0.003  # m from that sphere's centre to the wall's face
    top = p[k, 2] - np.sqrt(r * r - gap * gap) + 0.005  # the wall's top: that sphere 5 mm inside its clearance
    shape = (40, 20)
    for inset in (int(np.ceil(r / CELL)) + 1, 0):  # floor cells before the wall, in the map
        origin = np.array([p[k, 0] + gap + CELL / 2 - inset * CELL, p[k, 1] - 0.1])
        z = np.full(shape, FLOOR_Z)
        z[:, inset] = top
        obs = ObstacleModel(origin=origin, cell=CELL, req=np.zeros((0, 1, 1)), guide=np.zeros((0, 1, 1)),
                            boxes=NO_BOXES, clearance=CLEARANCE, ground=z, tops=block_tops(z),
                            robot_clearance=CLEARANCE, sphere_reach=r, sphere_own=sphere_field(z, r, CELL)[None])
        exact = brute_lower(robot, spheres, Q0, z, NO_BOXES, origin)
        assert exact.max() >= 0.005 - TOL  # the reference: inside the wall's clearance
        lower = arm.rows(Q0[None], obs, jacobians=False).lower[0]
        assert (lower >= exact - TOL).all(), (f"wall in map column {inset}: rows {lower.max() * 1000:.1f} mm, "
                                              f"exact {exact.max() * 1000:.1f} mm inside")


# --- (a) the Jacobian ----------------------------------------------------------------------------------------------


def lateral_slope(p: np.ndarray, radius: float, z: np.ndarray) -> np.ndarray:
    """(N,) the norm of the exact column depth's lateral gradient at p (N, 3), by central differences."""
    e = 1e-7
    gx = (column_depth(p + [e, 0, 0], radius, z, ORIGIN, CELL) - column_depth(p - [e, 0, 0], radius, z, ORIGIN, CELL))
    gy = (column_depth(p + [0, e, 0], radius, z, ORIGIN, CELL) - column_depth(p - [0, e, 0], radius, z, ORIGIN, CELL))
    return np.hypot(gx, gy) / (2 * e)


def test_coef_is_the_derivative_of_minus_lower(arm: ArmModel, robot: RobotModel, spheres: SphereModel) -> None:
    z = scene_map(COLUMN, BLOCK)
    obs = obstacles(arm, z, BOX)
    h = 1e-6
    r = spheres.delta + CLEARANCE
    owner = spheres.fine_owner()
    kinds = {"ball": 0, "map": 0, "map with slope": 0, "box": 0}
    for q in random_configurations(8, 5):
        base = arm.rows(q[None], obs)
        assert base.coef is not None and base.coef.shape == (1, arm.n_balls, 6)
        which = base.which[0]
        p = world(robot, tuple(spheres.frames[b] for b in owner), spheres.fine, q)[np.maximum(which, 0)]  # (B, 3)
        slope = lateral_slope(p, r, z)
        on_box = r - box_distance(p, BOX) >= base.lower[0] - 1e-12
        steps = np.eye(6) * h
        plus, minus = arm.rows(q + steps, obs, False), arm.rows(q - steps, obs, False)  # (6, B) each
        fd = -(plus.lower - minus.lower) / (2 * h)
        kinks = np.abs((plus.lower - base.lower) - (base.lower - minus.lower)) / h > 1e-4
        for b in range(arm.n_balls):
            # skip a row whose sphere switches, or what binds it (another cell, the floor, another face or box)
            keep = (plus.which[:, b] == which[b]) & (minus.which[:, b] == which[b]) & ~kinks[:, b]
            if not keep.any():
                continue
            if which[b] < 0:
                kinds["ball"] += 1
            else:
                kinds["box" if on_box[b] else ("map with slope" if slope[b] > 0.05 else "map")] += 1
            assert base.coef[0, b, keep] == pytest.approx(fd[keep, b], abs=1e-6), (b, which[b])
    assert all(n >= 6 for n in kinds.values()), kinds


def test_rows_without_jacobians_are_the_same_rows(arm: ArmModel) -> None:
    obs = obstacles(arm, scene_map(COLUMN, BLOCK), BOX)
    qs = random_configurations(4, 6)
    full, bare = arm.rows(qs, obs), arm.rows(qs, obs, jacobians=False)
    assert bare.coef is None
    assert np.array_equal(full.lower, bare.lower) and np.array_equal(full.which, bare.which)
    assert np.array_equal(arm.depth(qs, obs), full.lower.max(axis=1))


# --- (c) the forearm through a column ------------------------------------------------------------------------------


def test_the_forearm_through_a_tall_column_is_found_and_named(arm: ArmModel, robot: RobotModel,
                                                               spheres: SphereModel) -> None:
    owner = spheres.fine_owner()
    fore = np.array([spheres.labels[b] == "forearm_link" for b in owner])
    p = world(robot, tuple(spheres.frames[b] for b in owner), spheres.fine, Q0)
    mid = np.median(p[fore, :2], axis=0)
    top = float(p[fore, 2].max()) + 0.05  # through the whole forearm there
    z = scene_map((mid[0] - 0.01, mid[0] + 0.01, mid[1] - 0.01, mid[1] + 0.01, top))
    obs = obstacles(arm, z)
    depth = arm.depth(Q0[None], obs)
    assert depth[0] > 0.05
    worst, label = arm.worst(Q0[None], obs)
    assert label == "forearm_link"
    assert worst == pytest.approx(depth[0])
    assert worst == pytest.approx(brute_lower(robot, spheres, Q0, z, NO_BOXES).max(), abs=TOL)
    # the same arm over an empty table (every sphere well above its clearance) is clear
    assert p[:, 2].min() > spheres.delta + CLEARANCE + 0.005
    empty = obstacles(arm, np.full(SHAPE, FLOOR_Z))
    assert arm.depth(Q0[None], empty)[0] <= 0.0
    assert arm.depth(Q0[None], empty)[0] == pytest.approx(spheres.delta + CLEARANCE - p[:, 2].min(), abs=TOL)


# --- (d) the table alone -------------------------------------------------------------------------------------------


def test_without_a_map_the_table_is_the_obstacle(arm: ArmModel, robot: RobotModel, spheres: SphereModel) -> None:
    table = obstacles(arm, None)
    assert table.ground is None
    low = Q0 + np.array([0.0, 0.45, 0.0, 0.0, 0.0, 0.0])  # shoulder lowered: the gripper goes through the table
    for q, expect_inside in ((Q0, False), (low, True)):
        owner = spheres.fine_owner()
        p = world(robot, tuple(spheres.frames[b] for b in owner), spheres.fine, q)
        lowest = int(np.argmin(p[:, 2]))
        depth, label = arm.worst(q[None], table)
        assert depth == pytest.approx(spheres.delta + CLEARANCE - p[lowest, 2], abs=TOL)
        assert (depth > 0) == expect_inside
        if expect_inside:
            assert label == spheres.labels[owner[lowest]] == "gripper"


def test_without_a_map_a_link_below_the_clearance_is_reported(robot: RobotModel) -> None:
    """The arm alone (no gripper): lowered until its wrist 3 is nearer the table than the clearance."""
    arm_only = ArmModel(robot, load_spheres())
    table = obstacles(arm_only, None)
    q = Q0 + np.array([0.0, 0.45, 0.0, 0.0, 0.0, 0.0])
    s = arm_only.spheres
    owner = s.fine_owner()
    p = world(robot, tuple(s.frames[b] for b in owner), s.fine, q)
    lowest = int(np.argmin(p[:, 2]))
    assert s.labels[owner[lowest]] == "wrist_3_link"
    assert 0.0 < p[lowest, 2] - s.delta < CLEARANCE  # its surface is above the table, within the clearance
    depth, label = arm_only.worst(q[None], table)
    assert label == "wrist_3_link"
    assert depth == pytest.approx(s.delta + CLEARANCE - p[lowest, 2], abs=TOL)
    assert depth > 0
    # with a smaller clearance it is clear
    assert arm_only.depth(q[None], obstacles(arm_only, None, clearance=0.0))[0] < 0


def test_a_field_for_other_spheres_is_refused(arm: ArmModel) -> None:
    z = scene_map(COLUMN)
    obs = obstacles(arm, z)
    other = ObstacleModel(origin=ORIGIN, cell=CELL, req=obs.req, guide=obs.guide, boxes=obs.boxes,
                          clearance=CLEARANCE, ground=z, tops=obs.tops, robot_clearance=CLEARANCE,
                          sphere_reach=obs.sphere_reach + 0.001,
                          sphere_own=sphere_field(z, obs.sphere_reach + 0.001, CELL)[None])
    with pytest.raises(ValueError, match="sphere field is"):
        arm.rows(Q0[None], other)
