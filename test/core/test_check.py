"""The independent trajectory checker (gomp_ros.core.check) and the time helpers it relies on (gomp_ros.core.timeopt).

One valid pick-to-place motion of the UR5 is checked as is, then with one planted violation at a time.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import quintic_motion

from gomp_ros.core.check import CheckModel, check_trajectory, hermite
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.posesets import PoseSet, rot_axis
from gomp_ros.core.results import CheckReport, Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.timeopt import bang_bang_time, make_consistent

DT = 0.008
HORIZON = 200  # 1.6 s
Q_START = np.array([0.0, -1.2, 1.4, -1.77, -1.57, 0.0])  # TCP 17.5 cm above the table, pointing down
Q_GOAL = np.array([1.2, -1.4, 1.2, -1.37, -1.57, 0.3])
V_MAX = np.full(6, np.pi)
A_MAX = np.full(6, 10.0)
POINTS = (("tcp", (0.0, 0.0, 0.0)),)
CELL = 0.01
ORIGIN = np.array([-0.3, -0.4])
SHAPE = (150, 150)  # (ny, nx): x from -0.3 to 1.19 m, y from -0.4 to 1.09 m


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(tcp_offset=[0, 0, 0.15, 0, 0, 0, 1])




@pytest.fixture(scope="module")
def traj() -> Trajectory:
    return make_consistent(*quintic_motion(Q_START, Q_GOAL, HORIZON, DT), DT)


@pytest.fixture(scope="module")
def model(robot: RobotModel) -> CheckModel:
    t0, t1 = robot.fk(Q_START), robot.fk(Q_GOAL)
    # the start is the member at +0.3 rad about TCP x of its set, the goal the one at -0.4 rad about TCP z
    start = PoseSet(t0[:3, :3] @ rot_axis(0, -0.3), t0[:3, 3].copy(), 0, 0.5)
    goal = PoseSet(t1[:3, :3] @ rot_axis(2, 0.4), t1[:3, 3].copy(), 2, 0.5)
    height = HeightMap(ORIGIN.copy(), CELL, np.zeros(SHAPE), np.ones(SHAPE, dtype=bool))
    return CheckModel(model=robot, height=height, cleared=np.zeros(SHAPE, dtype=bool), caps=np.zeros(len(POINTS)),
                      boxes=np.zeros((0, 6)), points=POINTS, start=start, goal=goal, q_min=robot.q_min,
                      q_max=robot.q_max, v_max=V_MAX, a_max=A_MAX)


def with_(traj: Trajectory, q: np.ndarray | None = None, v: np.ndarray | None = None,
          t_step: float | None = None) -> Trajectory:
    return Trajectory(q=traj.q.copy() if q is None else q, v=traj.v.copy() if v is None else v,
                      t_step=traj.t_step if t_step is None else t_step)


def tcp_at(robot: RobotModel, traj: Trajectory, i: int) -> np.ndarray:
    return robot.fk(traj.q[i])[:3, 3]


def failed_with(report: CheckReport, *words: str) -> None:
    assert not report.ok
    assert report.message != "ok"
    text = report.message
    for w in words:
        assert w in text, text


# --- the valid motion ----------------------------------------------------------------------------------


def test_valid_trajectory_passes(traj: Trajectory, model: CheckModel, robot: RobotModel) -> None:
    report = check_trajectory(traj, model)
    assert report.ok, report.message
    assert report.failures == () and report.message == "ok"
    # the ratios are what the data says (trapezoidal data: the interpolated accelerations are the segments')
    assert report.max_acceleration_ratio == pytest.approx(np.max(np.abs(traj.accelerations) / A_MAX), rel=1e-9)
    assert 0.2 < report.max_acceleration_ratio < 0.5
    assert report.max_velocity_ratio == pytest.approx(np.max(np.abs(traj.v) / V_MAX), rel=1e-3)
    assert 0.3 < report.max_velocity_ratio < 0.6
    # the lowest point of the TCP is the start, 17.5 cm above the table
    assert report.min_clearance == pytest.approx(tcp_at(robot, traj, 0)[2], abs=1e-3)
    assert report.start_position_error < 1e-9 and report.start_angle_error < 1e-6
    assert report.goal_position_error < 1e-9 and report.goal_angle_error < 1e-6


def test_malformed_trajectory(traj: Trajectory, model: CheckModel) -> None:
    failed_with(check_trajectory(with_(traj, v=traj.v[:-1]), model), "malformed")
    failed_with(check_trajectory(with_(traj, q=traj.q[:1], v=traj.v[:1]), model), "malformed")
    failed_with(check_trajectory(with_(traj, q=traj.q[:, :5], v=traj.v[:, :5]), model), "malformed")


# --- limits --------------------------------------------------------------------------------------------


def test_velocity_three_percent_over_the_limit(traj: Trajectory, model: CheckModel) -> None:
    peak = np.max(np.abs(traj.v), axis=0)
    j = int(np.argmax(peak))
    v_max = V_MAX.copy()
    v_max[j] = peak[j] / 1.03
    report = check_trajectory(traj, dataclasses.replace(model, v_max=v_max))
    failed_with(report, "velocity")
    assert len(report.failures) == 1
    assert report.max_velocity_ratio == pytest.approx(1.03, rel=2e-3)
    # one percent under the limit passes
    v_max[j] = peak[j] / 0.99
    assert check_trajectory(traj, dataclasses.replace(model, v_max=v_max)).ok


def test_acceleration_over_the_limit_by_a_faster_time_scale(traj: Trajectory, model: CheckModel) -> None:
    ar = check_trajectory(traj, model).max_acceleration_ratio
    k = np.sqrt(1.1 / ar)  # the same path k times faster: accelerations x k^2, velocities x k
    fast = with_(traj, v=traj.v * k, t_step=traj.t_step / k)
    assert np.max(np.abs(fast.v) / V_MAX) < 0.99  # the velocities stay within their limit
    report = check_trajectory(fast, model)
    failed_with(report, "acceleration")
    assert len(report.failures) == 1
    assert report.max_acceleration_ratio == pytest.approx(1.1, rel=1e-6)


def test_inconsistent_data_overshoots_as_interpolated(traj: Trajectory, model: CheckModel) -> None:
    """Forward-Euler positions (q[i+1] = q[i] + v[i] dt) look fine per waypoint but the controller's cubic
    swings between them: the checker sees it, on the interpolated curve."""
    q = traj.q[0] + np.concatenate([np.zeros((1, 6)), np.cumsum(traj.v[:-1] * DT, axis=0)])
    ar = np.max(np.abs(np.diff(traj.v, axis=0) / DT) / A_MAX)
    assert ar < 0.5
    report = check_trajectory(with_(traj, q=q), model)
    assert not report.ok
    assert report.max_acceleration_ratio > 1.0
    assert "acceleration" in report.message


@pytest.mark.parametrize("end", [0, -1])
def test_non_zero_end_velocity(traj: Trajectory, model: CheckModel, end: int) -> None:
    v = traj.v.copy()
    v[end, 3] = 1e-3
    failed_with(check_trajectory(with_(traj, v=v), model), "velocity is not exactly zero")


@pytest.mark.parametrize("field", ["q", "v"])
def test_nan_waypoint(traj: Trajectory, model: CheckModel, field: str) -> None:
    q, v = traj.q.copy(), traj.v.copy()
    (q if field == "q" else v)[50, 2] = np.nan
    report = check_trajectory(with_(traj, q=q, v=v), model)
    failed_with(report, "non-finite")


def test_joint_position_limit(traj: Trajectory, model: CheckModel) -> None:
    q_max = model.q_max.copy()
    q_max[0] = 1.0  # the motion goes to 1.2 rad on the first joint
    failed_with(check_trajectory(traj, dataclasses.replace(model, q_max=q_max)), "position limit")


# --- clearance ---------------------------------------------------------------------------------------------


def raised(model: CheckModel, xy: np.ndarray, z: float, half: int = 2) -> HeightMap:
    """The model's height map with a (2 half + 1)^2 cell patch at height z around xy."""
    hm = model.height
    iy, ix, inside = hm.index(xy[None])
    assert inside[0]
    zz = hm.z.copy()
    zz[iy[0] - half: iy[0] + half + 1, ix[0] - half: ix[0] + half + 1] = z
    return HeightMap(hm.origin, hm.cell, zz, hm.observed)


def test_raised_height_map_patch_under_the_path(traj: Trajectory, model: CheckModel, robot: RobotModel) -> None:
    p = tcp_at(robot, traj, HORIZON // 2)
    report = check_trajectory(traj, dataclasses.replace(model, height=raised(model, p[:2], p[2] + 0.05)))
    failed_with(report, "below the height map", "tcp")
    assert report.min_clearance < -0.04
    # a patch 1 cm under the path is cleared, by about 1 cm
    report = check_trajectory(traj, dataclasses.replace(model, height=raised(model, p[:2], p[2] - 0.01)))
    assert report.ok, report.message
    assert 0.0 < report.min_clearance <= 0.0101


def test_patch_of_the_picked_object_is_capped(traj: Trajectory, model: CheckModel, robot: RobotModel) -> None:
    """Cells of the picked object count only up to the point's cap: the held object leaves with the TCP."""
    p = tcp_at(robot, traj, 0)
    hm = raised(model, p[:2], p[2] + 0.03)  # the object's sensed top, above the TCP at the grasp
    failed_with(check_trajectory(traj, dataclasses.replace(model, height=hm)), "below the height map")
    cleared = hm.z > 0.0
    capped = dataclasses.replace(model, height=hm, cleared=cleared, caps=np.array([p[2] - 0.02]))
    report = check_trajectory(traj, capped)
    assert report.ok, report.message
    assert report.min_clearance == pytest.approx(0.02, abs=1e-3)


def test_static_box_on_the_path(traj: Trajectory, model: CheckModel, robot: RobotModel) -> None:
    p = tcp_at(robot, traj, HORIZON // 2)
    box = np.array([[*p, 0.05, 0.05, 0.05]])
    report = check_trajectory(traj, dataclasses.replace(model, boxes=box))
    failed_with(report, "static box")
    assert report.min_clearance < 0.0
    # the same box 10 cm above the path is fine, and the clearance is its distance
    above = np.array([[p[0], p[1], p[2] + 0.125, 0.05, 0.05, 0.05]])
    report = check_trajectory(traj, dataclasses.replace(model, boxes=above))
    assert report.ok, report.message
    assert 0.0 < report.min_clearance <= 0.1 + 1e-6


# --- end poses ---------------------------------------------------------------------------------------------


def test_start_pose_five_mm_off_its_set(traj: Trajectory, model: CheckModel) -> None:
    s = model.start
    off = dataclasses.replace(s, position=s.position + np.array([0.0, 0.005, 0.0]))
    report = check_trajectory(traj, dataclasses.replace(model, start=off))
    failed_with(report, "start", "5.00 mm", "grasp set")
    assert report.start_position_error == pytest.approx(0.005, rel=1e-6)
    # 0.4 mm off is within the tolerance (0.5 mm)
    near = dataclasses.replace(s, position=s.position + np.array([0.0, 0.0004, 0.0]))
    assert check_trajectory(traj, dataclasses.replace(model, start=near)).ok


def test_goal_orientation_off_its_set(traj: Trajectory, model: CheckModel) -> None:
    g = model.goal
    tilted = dataclasses.replace(g, rotation=g.rotation @ rot_axis(0, np.deg2rad(1.0)))  # a tilt, not free
    report = check_trajectory(traj, dataclasses.replace(model, goal=tilted))
    failed_with(report, "end", "place set")
    assert report.goal_angle_error == pytest.approx(np.deg2rad(1.0), rel=1e-6)
    # rotating about the free axis within the limit is still in the set
    free = dataclasses.replace(g, rotation=g.rotation @ rot_axis(2, 0.05))  # the end at -0.45 rad
    assert check_trajectory(traj, dataclasses.replace(model, goal=free)).ok
    # beyond the limit it is not
    limited = dataclasses.replace(g, rotation=g.rotation @ rot_axis(2, 0.2))  # the end at -0.6 rad, limit 0.5
    failed_with(check_trajectory(traj, dataclasses.replace(model, goal=limited)), "place set")


# --- hermite, bang_bang_time, make_consistent ----------------------------------------------------------


def test_hermite_reproduces_the_knots(traj: Trajectory) -> None:
    q, v, _ = hermite(traj, np.array([0.0, 1.0]))
    assert q.shape == (HORIZON, 2, 6)
    np.testing.assert_allclose(q[:, 0], traj.q[:-1], atol=1e-14)
    np.testing.assert_allclose(q[:, 1], traj.q[1:], atol=1e-14)
    np.testing.assert_allclose(v[:, 0], traj.v[:-1], atol=1e-9)
    np.testing.assert_allclose(v[:, 1], traj.v[1:], atol=1e-9)


def test_hermite_is_exact_for_trapezoidal_data(traj: Trajectory) -> None:
    s = np.linspace(0.0, 1.0, 5)
    q, v, a = hermite(traj, s)
    acc = traj.accelerations  # (H, n), constant per segment
    np.testing.assert_allclose(a, np.repeat(acc[:, None], len(s), axis=1), atol=1e-6)
    t = s[None, :, None] * DT
    np.testing.assert_allclose(v, traj.v[:-1, None] + acc[:, None] * t, atol=1e-9)
    np.testing.assert_allclose(q, traj.q[:-1, None] + traj.v[:-1, None] * t + 0.5 * acc[:, None] * t**2,
                               atol=1e-12)


def test_hermite_of_inconsistent_data_is_not_constant_acceleration(traj: Trajectory) -> None:
    q = traj.q.copy()
    q[100] += 1e-4
    _, _, a = hermite(with_(traj, q=q), np.array([0.0, 1.0]))
    assert np.max(np.abs(a[99, 0] - a[99, 1])) > 1.0


def test_bang_bang_time_triangular_and_trapezoidal() -> None:
    one = np.ones(1)
    # triangular: 0.05 rad at 10 rad/s^2 never reaches 1 rad/s; half the way each: t = 2 sqrt(d / a)
    assert bang_bang_time([0.0], [0.05], one, 10 * one) == pytest.approx(2 * np.sqrt(0.005))
    # trapezoidal: 1 rad, 0.1 s ramps each way (0.05 rad each), 0.9 rad cruising at 1 rad/s: 0.2 + 0.9 s
    assert bang_bang_time([0.0], [1.0], one, 10 * one) == pytest.approx(1.1)
    # the two agree where the triangle just touches the velocity limit (d = v^2 / a)
    assert bang_bang_time([0.0], [0.1], one, 10 * one) == pytest.approx(0.2)
    assert bang_bang_time([0.0], [0.1 + 1e-9], one, 10 * one) == pytest.approx(0.2)
    # the slowest joint sets it, per-joint limits, either direction
    t = bang_bang_time([0.0, 0.0, 0.3], [0.05, -1.0, -0.2], np.array([1.0, 1.0, 0.2]), np.array([10.0, 10.0, 1.0]))
    assert t == pytest.approx(0.5 / 0.2 + 0.2)  # joint 3: 0.5 rad at 0.2 rad/s, 0.2 s ramps
    assert bang_bang_time(Q_START, Q_START, V_MAX, A_MAX) == 0.0


def test_make_consistent() -> None:
    q, v = quintic_motion(Q_START, Q_GOAL, 60, 0.016)
    rng = np.random.default_rng(8)
    q_noisy = q + rng.normal(scale=1e-4, size=q.shape)
    v_noisy = v + rng.normal(scale=1e-3, size=v.shape)
    v_noisy[0] = 0.02  # a QP's rest start met only to its tolerance
    t = make_consistent(q_noisy, v_noisy, 0.016)
    assert isinstance(t, Trajectory) and t.t_step == 0.016
    assert t.q.shape == q.shape and t.v.shape == v.shape
    assert np.all(t.v[0] == 0.0) and np.all(t.v[-1] == 0.0)
    np.testing.assert_allclose(t.q[1:], t.q[:-1] + (t.v[:-1] + t.v[1:]) * 0.016 / 2, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.q[0], q_noisy[0])
    np.testing.assert_allclose(t.q[-1], q_noisy[-1], atol=1e-12)
    # a small correction of the QP's data, not another motion
    assert np.max(np.abs(t.v - v_noisy)) < 0.05
    assert np.max(np.abs(t.q - q)) < 5e-3
    # the input is left alone
    assert v_noisy[0, 0] == 0.02


def test_the_checks_box_distance_is_the_least_signed_distance_of_all_pairs() -> None:
    from gomp_ros.core.obstacle_kernels import least_box_distance

    rng = np.random.default_rng(12)
    for k in range(300):
        n_boxes = int(rng.integers(1, 6))
        boxes = np.concatenate([rng.uniform(-0.5, 0.5, (n_boxes, 3)), rng.uniform(0.01, 0.6, (n_boxes, 3))], axis=1)
        pos = rng.uniform(-0.8, 0.8, (int(rng.integers(1, 30)), 4, 3)) * (3.0 if k % 2 else 1.0)
        d = np.abs(pos[..., None, :] - boxes[:, :3]) - boxes[:, 3:] / 2  # beyond each face pair, per axis
        inside = (d <= 0).all(axis=-1)
        signed = np.where(inside, d.max(axis=-1), np.sqrt((np.maximum(d, 0.0) ** 2).sum(axis=-1)))
        assert least_box_distance(pos.reshape(-1, 3), boxes) == pytest.approx(float(signed.min()), abs=1e-15)
