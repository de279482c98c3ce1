"""The exact check of a trajectory with the robot's own geometry (gomp_ros.core.robotcheck).

One rest-to-rest UR5 motion well above an empty table passes; then one obstacle at a time, placed from the
bodies' own forward kinematics: the motion lowered through the table, a static box across the forearm's path
(not the TCP's), a tall column in the height map across it (which the point check with the TCP alone does not
see), the held object's box on a static box. The height-map test's sampling: a gripper box 1 mm into a flat
column (or over a single-cell spike anywhere under it) fails, 4 mm above passes (SAMPLE_DELTA 2.5 mm,
HEIGHT_TOL 3 mm); a wall in the map's first column of cells is no less a wall than one further in.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import quintic_motion

from gomp_ros.core.check import CheckModel, check_trajectory
from gomp_ros.core.collision import ARM_LINKS, GRIPPER
from gomp_ros.core.description import bundled
from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.robotcheck import (
    HEIGHT_TOL,
    HELD,
    SAMPLE_DELTA,
    HeldObject,
    RobotGeometry,
    RobotReport,
    Scene,
    check_robot,
)
from gomp_ros.core.timeopt import make_consistent

DT = 0.008
HORIZON = 150
MID = HORIZON // 2
Q_START = np.array([0.0, -1.2, 1.4, -1.77, -1.57, 0.0])  # TCP 17.5 cm above the table, pointing down
Q_GOAL = np.array([1.2, -1.4, 1.2, -1.37, -1.57, 0.3])
CELL = 0.005
ORIGIN = np.array([-0.3, -0.4])
SHAPE = (240, 220)  # (ny, nx): x -0.3 .. 0.795, y -0.4 .. 0.795 (the whole motion)
NO_BOXES = np.zeros((0, 6))
GRIPPER_BOX = np.array(DEFAULT_GRIPPER_BOXES)
HELD_BOX = HeldObject(centre=np.array([0.0, 0.0, 0.04]), rotation=np.eye(3), size=np.array([0.06, 0.05, 0.06]))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(tcp_offset=[0, 0, 0.15, 0, 0, 0, 1])


@pytest.fixture(scope="module")
def geom() -> RobotGeometry:
    return RobotGeometry(bundled(), GRIPPER_BOX)




@pytest.fixture(scope="module")
def traj() -> Trajectory:
    return make_consistent(*quintic_motion(Q_START, Q_GOAL, HORIZON, DT), DT)


def standing(q: np.ndarray) -> Trajectory:
    """The robot standing still at q (two periods)."""
    return Trajectory(np.tile(q, (3, 1)), np.zeros((3, len(q))), DT)


def flat_map(z: float = FLOOR_Z, origin: np.ndarray = ORIGIN, shape: tuple[int, int] = SHAPE) -> HeightMap:
    return HeightMap(origin.copy(), CELL, np.full(shape, z), np.ones(shape, dtype=bool))


def with_cells(hm: HeightMap, rect: tuple[float, float, float, float], top: float) -> HeightMap:
    """hm with the cells whose squares meet the rectangle (x0, x1, y0, y1) raised to ``top``."""
    x = hm.origin[0] + np.arange(hm.shape[1]) * CELL
    y = hm.origin[1] + np.arange(hm.shape[0]) * CELL
    x0, x1, y0, y1 = rect
    cells = ((y + CELL / 2 > y0) & (y - CELL / 2 < y1))[:, None] & ((x + CELL / 2 > x0) & (x - CELL / 2 < x1))[None]
    assert cells.any()
    z = hm.z.copy()
    z[cells] = top
    return HeightMap(hm.origin, hm.cell, z, hm.observed)


def body_corners(geom: RobotGeometry, robot: RobotModel, name: str, q: np.ndarray) -> np.ndarray:
    """(V, 3) the corners (mesh vertices or box corners) of body ``name`` in the base frame at q."""
    body = next(b for b in geom.bodies if b.name == name)
    t = robot.fk_frame(q, body.frame)
    return body.corners @ t[:3, :3].T + t[:3, 3]


def gripper_box_corners(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """(8, 3) the gripper box's corners in the base frame at q (from its centre and size in the TCP frame)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    local = GRIPPER_BOX[:3] + signs * GRIPPER_BOX[3:] / 2
    t = robot.fk(q)
    return local @ t[:3, :3].T + t[:3, 3]


def forearm_underside(geom: RobotGeometry, robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """(3,) the lowest point of the forearm's mesh halfway along it (away from the elbow and the wrist)."""
    v = body_corners(geom, robot, "forearm_link", q)
    axis = np.linalg.svd(v - v.mean(axis=0), full_matrices=False)[2][0]
    t = (v - v.mean(axis=0)) @ axis
    middle = v[np.abs(t - np.median(t)) < 0.02]
    return middle[np.argmin(middle[:, 2])]


def failures_with(report: RobotReport, *words: str) -> list[str]:
    """The report's failures that name every one of ``words``."""
    return [f for f in report.failures if all(w in f for w in words)]


def tcp_only_check(robot: RobotModel, traj: Trajectory, height: HeightMap, boxes: np.ndarray = NO_BOXES
                   ) -> CheckModel:
    """The point check's model with the TCP as the only collision point."""
    t0, t1 = robot.fk(traj.q[0]), robot.fk(traj.q[-1])
    return CheckModel(model=robot, height=height, cleared=np.zeros(height.shape, dtype=bool), caps=np.zeros(1),
                      boxes=boxes, points=(("tcp", (0.0, 0.0, 0.0)),),
                      start=PoseSet(t0[:3, :3], t0[:3, 3].copy(), 0, 0.5),
                      goal=PoseSet(t1[:3, :3], t1[:3, 3].copy(), 2, 0.5),
                      q_min=robot.q_min, q_max=robot.q_max, v_max=np.full(6, np.pi), a_max=np.full(6, 10.0))


# --- the clear motion ----------------------------------------------------------------------------------------


def test_a_clear_motion_passes(traj: Trajectory, geom: RobotGeometry, robot: RobotModel) -> None:
    report = check_robot(traj, geom, robot, Scene(flat_map(), NO_BOXES))
    assert report.ok, report.failures
    assert report.bodies == len(ARM_LINKS) + 1
    lowest = min(float(body_corners(geom, robot, b.name, q)[:, 2].min()) for b in geom.bodies for q in traj.q)
    assert report.min_table == pytest.approx(lowest, abs=2e-3)  # (the check also looks between the waypoints)
    assert report.min_table > 0.01


def test_the_motion_lowered_through_the_table_fails_naming_the_link(traj: Trajectory, geom: RobotGeometry,
                                                                    robot: RobotModel) -> None:
    # shoulder and elbow lowered, wrist turned up: the forearm and wrists go through the table
    q = traj.q + np.array([0.0, 1.52, 1.25, 0.67, 0.0, 0.0])
    low = Trajectory(q, traj.v.copy(), traj.t_step)
    report = check_robot(low, geom, robot, Scene(flat_map(-1.0), NO_BOXES))  # a map far below: only the table
    assert not report.ok
    below = failures_with(report, "below the table")
    assert below, report.failures
    named = {link for link in ARM_LINKS if any(f"the {link} goes" in f for f in below)}
    assert named, below
    for link in named:  # each one named is below the table somewhere on the motion
        assert min(float(body_corners(geom, robot, link, qi)[:, 2].min()) for qi in q) < FLOOR_Z
    assert report.min_table < 0


# --- static boxes ------------------------------------------------------------------------------------------------


def test_a_static_box_across_the_forearms_path_fails_naming_it(traj: Trajectory, geom: RobotGeometry,
                                                               robot: RobotModel) -> None:
    low = forearm_underside(geom, robot, traj.q[MID])  # halfway through the motion
    box = np.array([[low[0], low[1], low[2], 0.03, 0.03, 0.03]])
    report = check_robot(traj, geom, robot, Scene(flat_map(), box))
    assert not report.ok
    assert failures_with(report, "forearm_link", "static box 0"), report.failures
    assert report.pairs > 0
    # the TCP is nowhere near it: the point check passes the same motion
    assert check_trajectory(traj, tcp_only_check(robot, traj, flat_map(), box)).ok
    # the same box 10 cm below is clear of every body
    below = box + np.array([0.0, 0.0, -0.1, 0.0, 0.0, 0.0])
    assert check_robot(traj, geom, robot, Scene(flat_map(), below)).ok


def test_the_held_object_on_a_static_box_fails_naming_it(traj: Trajectory, geom: RobotGeometry,
                                                         robot: RobotModel) -> None:
    t = robot.fk(traj.q[MID])
    held_bottom = t[:3, 3] + t[:3, :3] @ (HELD_BOX.centre + np.array([0.0, 0.0, HELD_BOX.size[2] / 2]))
    assert held_bottom[2] < t[2, 3]  # the TCP points down: the object hangs below it
    size = 0.04
    box = np.array([[held_bottom[0], held_bottom[1], held_bottom[2] - size / 2 + 0.005, size, size, size]])
    report = check_robot(traj, geom, robot, Scene(flat_map(), box, HELD_BOX))
    assert not report.ok
    assert failures_with(report, HELD, "static box 0"), report.failures
    assert not failures_with(report, GRIPPER), report.failures
    # nothing held: nothing reaches the box
    assert check_robot(traj, geom, robot, Scene(flat_map(), box)).ok


def test_the_held_object_may_rest_on_the_table_where_it_starts_not_go_lower(geom: RobotGeometry,
                                                                           robot: RobotModel) -> None:
    """An object lying on the table, its box's bottom at the table at the pick (within round-off of it, on
    either side): standing there, or lifting it, passes; lowering it 2 mm from there fails, naming it."""
    t0 = robot.fk(Q_START)
    assert t0[2, 2] < -0.99  # the TCP points down
    size = np.array([0.04, 0.03, 0.05])
    for off in (-1e-9, 0.0, 1e-9):
        # the box's centre in the TCP frame, so that its bottom is at the table (z = 0, plus off) at Q_START
        centre = np.linalg.solve(t0[:3, :3], np.array([t0[0, 3], t0[1, 3], off + size[2] / 2]) - t0[:3, 3])
        held = HeldObject(centre=centre, rotation=t0[:3, :3].T, size=size)
        assert check_robot(standing(Q_START), geom, robot, Scene(flat_map(), NO_BOXES, held)).ok
    # down by 2 mm: the TCP's z row of the Jacobian, least-squares
    _, jac = robot.tcp_pose_and_jacobian(Q_START)
    q_low = Q_START + np.linalg.lstsq(jac, np.array([0.0, 0.0, -0.002, 0.0, 0.0, 0.0]), rcond=None)[0]
    assert robot.fk(q_low)[2, 3] == pytest.approx(t0[2, 3] - 0.002, abs=2e-4)
    lowered = make_consistent(*quintic_motion(Q_START, q_low, 20, DT), DT)
    report = check_robot(lowered, geom, robot, Scene(flat_map(), NO_BOXES, held))
    assert failures_with(report, HELD, "below where it rests on the table"), report.failures
    q_high = Q_START + np.linalg.lstsq(jac, np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]), rcond=None)[0]
    lifted = make_consistent(*quintic_motion(Q_START, q_high, 20, DT), DT)
    assert check_robot(lifted, geom, robot, Scene(flat_map(), NO_BOXES, held)).ok


# --- the height map ---------------------------------------------------------------------------------------------------


def test_a_column_across_the_forearms_path_fails_while_the_tcp_check_passes(traj: Trajectory, geom: RobotGeometry,
                                                                            robot: RobotModel) -> None:
    low = forearm_underside(geom, robot, traj.q[MID])
    hm = with_cells(flat_map(), (low[0] - 0.01, low[0] + 0.01, low[1] - 0.01, low[1] + 0.01), low[2] + 0.02)
    report = check_robot(traj, geom, robot, Scene(hm, NO_BOXES))
    assert not report.ok
    assert failures_with(report, "forearm_link", "into the height map"), report.failures
    # the old check looked at points only: the TCP never comes near the column
    point_report = check_trajectory(traj, tcp_only_check(robot, traj, hm))
    assert point_report.ok, point_report.message
    # the same column 10 cm high is below every body that passes over it
    short = with_cells(flat_map(), (low[0] - 0.01, low[0] + 0.01, low[1] - 0.01, low[1] + 0.01), 0.1)
    assert check_robot(traj, geom, robot, Scene(short, NO_BOXES)).ok


def test_a_gripper_box_1_mm_into_a_flat_column_fails_and_4_mm_above_passes(geom: RobotGeometry,
                                                                           robot: RobotModel) -> None:
    assert SAMPLE_DELTA == 0.0025 and HEIGHT_TOL == 0.003  # the margins the numbers below are made for
    corners = gripper_box_corners(robot, Q_START)
    bottom = float(corners[:, 2].min())
    assert robot.fk(Q_START)[2, 2] < -0.999  # the TCP points down: the box's bottom face is level
    lo, hi = corners[:, :2].min(axis=0), corners[:, :2].max(axis=0)
    under = (lo[0] - 0.01, hi[0] + 0.01, lo[1] - 0.01, hi[1] + 0.01)  # a column a little wider than the box
    for offset, ok in ((0.001, False), (-0.004, True)):
        hm = with_cells(flat_map(), under, bottom + offset)
        report = check_robot(standing(Q_START), geom, robot, Scene(hm, NO_BOXES))
        assert report.ok == ok, (offset, report.failures)
        if not ok:
            assert failures_with(report, GRIPPER, "into the height map"), report.failures
            assert all(GRIPPER in f for f in report.failures)  # only the gripper reaches it


def test_a_single_cell_spike_anywhere_under_the_gripper_box_is_found(geom: RobotGeometry, robot: RobotModel) -> None:
    """Wherever a one-cell spike pokes 1 mm into the box's bottom, some sample is near enough to see it."""
    corners = gripper_box_corners(robot, Q_START)
    bottom = float(corners[:, 2].min())
    lo, hi = corners[:, :2].min(axis=0), corners[:, :2].max(axis=0)
    rng = np.random.default_rng(0)
    # maps shifted by a random fraction of a cell, so the spike's square falls anywhere under the box
    for _ in range(12):
        origin = lo - 0.02 + rng.uniform(0, CELL, size=2)
        hm = flat_map(origin=origin, shape=(40, 40))
        xs, ys = origin[0] + np.arange(40) * CELL, origin[1] + np.arange(40) * CELL
        ix = int(rng.choice(np.nonzero((xs - CELL / 2 > lo[0]) & (xs + CELL / 2 < hi[0]))[0]))
        iy = int(rng.choice(np.nonzero((ys - CELL / 2 > lo[1]) & (ys + CELL / 2 < hi[1]))[0]))
        for offset, ok in ((0.001, False), (-0.004, True)):
            z = hm.z.copy()
            z[iy, ix] = bottom + offset
            report = check_robot(standing(Q_START), geom, robot, Scene(HeightMap(origin, CELL, z, hm.observed),
                                                                       NO_BOXES))
            assert report.ok == ok, (iy, ix, offset, report.failures)


def test_a_wall_at_the_map_edge_is_no_less_a_wall(geom: RobotGeometry, robot: RobotModel) -> None:
    """A wall in the map's first column of cells, 3 mm into the outermost body (wrist 3, just off the map's
    edge): it must fail as the same wall does with floor cells before it in a larger map."""
    outer = max(((b.name, body_corners(geom, robot, b.name, Q_START)) for b in geom.bodies),
                key=lambda item: float(item[1][:, 0].max()))
    name, pts = outer
    xmax = float(pts[:, 0].max())
    for inset in (10, 0):  # floor cells before the wall in the map
        origin = np.array([xmax - 0.003 + CELL / 2 - inset * CELL, -0.2])  # the wall's square from xmax - 3 mm
        z = np.full((80, inset + 10), FLOOR_Z)
        z[:, inset] = 0.6  # far above the arm
        report = check_robot(standing(Q_START), geom, robot,
                             Scene(HeightMap(origin, CELL, z, np.ones(z.shape, dtype=bool)), NO_BOXES))
        assert failures_with(report, name, "into the height map"), (inset, report.failures)


@pytest.mark.parametrize("link", ARM_LINKS)
def test_a_single_cell_spike_under_any_links_lowest_point_is_found(link: str, geom: RobotGeometry,
                                                                   robot: RobotModel) -> None:
    """A one-cell spike 6 mm into a link's lowest point fails naming the link, wherever the map's cells fall
    (random sub-cell offsets of its origin); 6 mm below it, the link passes. (The long links are where the
    height-map test skips the most: whole outer groups of their samples at once.)"""
    pts = body_corners(geom, robot, link, Q_START)
    low = pts[np.argmin(pts[:, 2])]
    if low[2] < FLOOR_Z + 0.02:
        pytest.skip(f"{link} stands on the table at this pose")
    rng = np.random.default_rng(1)
    for _ in range(6):
        origin = ORIGIN + rng.uniform(0, CELL, size=2)
        for offset, hits in ((0.006, True), (-0.006, False)):
            hm = with_cells(flat_map(origin=origin), (low[0] - 1e-4, low[0] + 1e-4, low[1] - 1e-4, low[1] + 1e-4),
                            low[2] + offset)
            assert int(np.count_nonzero(hm.z > FLOOR_Z)) <= 4  # (the cells whose squares meet the point)
            report = check_robot(standing(Q_START), geom, robot, Scene(hm, NO_BOXES))
            assert bool(failures_with(report, link, "into the height map")) == hits, (origin, offset, report.failures)
