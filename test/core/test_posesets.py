"""Start and goal pose sets (gomp_ros.core.posesets): the nearest member, the distance to the set, and the
linearized rows the SQP uses, checked against the real UR5 kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gomp_ros.core.geometry import rot_y, rotation_angle_between, rotation_log
from gomp_ros.core.posesets import PoseSet, rot_axis
from gomp_ros.core.robot import RobotModel

R_T = Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()  # an arbitrary target orientation
P_T = np.array([0.5, -0.1, 0.2])
Q0 = np.array([0.3, -1.6, 1.8, -1.8, -1.57, 0.2])


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(tcp_offset=[0, 0, 0.15, 0, 0, 0, 1])


def pose(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("angle", [0.3, -0.3, 0.0, 0.49])
def test_nearest_angle_of_a_member(axis: int, angle: float) -> None:
    s = PoseSet(R_T, P_T, axis, 0.5)
    assert s.nearest_angle(R_T @ rot_axis(axis, angle)) == pytest.approx(angle, abs=1e-12)
    np.testing.assert_allclose(s.member(angle)[:3, :3], R_T @ rot_axis(axis, angle), atol=1e-15)
    np.testing.assert_array_equal(s.member(angle)[:3, 3], P_T)


@pytest.mark.parametrize("axis", [0, 2])
def test_nearest_angle_clamps_to_the_limit(axis: int) -> None:
    s = PoseSet(R_T, P_T, axis, 0.5)
    assert s.nearest_angle(R_T @ rot_axis(axis, 0.7)) == pytest.approx(0.5)
    assert s.nearest_angle(R_T @ rot_axis(axis, -1.2)) == pytest.approx(-0.5)
    free = PoseSet(R_T, P_T, axis, math.pi)
    assert free.unlimited and not s.unlimited
    assert free.nearest_angle(R_T @ rot_axis(axis, 2.5)) == pytest.approx(2.5)


@pytest.mark.parametrize("axis", [0, 2])
def test_nearest_angle_minimizes_the_rotation_distance(axis: int) -> None:
    s = PoseSet(R_T, P_T, axis, math.pi)
    grid = np.linspace(-math.pi, math.pi, 721)
    members = np.array([s.member(t)[:3, :3] for t in grid])
    for r in Rotation.random(10, random_state=5).as_matrix():
        theta = s.nearest_angle(r)
        # angle between rotations from the trace of the relative rotation
        cos = (np.einsum("kij,ij->k", members, r) - 1.0) / 2.0
        grid_best = float(np.arccos(np.clip(cos, -1.0, 1.0)).min())
        assert rotation_angle_between(s.member(theta)[:3, :3], r) <= grid_best + 1e-9


def test_errors_zero_for_a_member_and_position_error() -> None:
    s = PoseSet(R_T, P_T, 0, 0.5)
    pos_err, ang_err, free = s.errors(s.member(0.3))
    assert pos_err == pytest.approx(0.0, abs=1e-12)
    assert ang_err == pytest.approx(0.0, abs=1e-9)
    assert free == pytest.approx(0.3)
    pos_err, ang_err, _ = s.errors(pose(R_T @ rot_axis(0, 0.3), P_T + [0.003, -0.004, 0.0]))
    assert pos_err == pytest.approx(0.005)
    assert ang_err == pytest.approx(0.0, abs=1e-9)


def test_errors_angle_is_the_tilt_off_the_set() -> None:
    s = PoseSet(R_T, P_T, 0, 0.5)
    # rotated about the free axis by 0.2, then tilted by 0.1 about y: the nearest member is still 0.2
    _, ang_err, free = s.errors(pose(R_T @ rot_axis(0, 0.2) @ rot_y(0.1), P_T))
    assert free == pytest.approx(0.2, abs=1e-12)
    assert ang_err == pytest.approx(0.1, abs=1e-12)
    # beyond the limit: the rest of the free rotation counts as angle error
    _, ang_err, free = s.errors(pose(R_T @ rot_axis(0, 0.7), P_T))
    assert free == pytest.approx(0.5)
    assert ang_err == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize("axis", [0, 2])
def test_rows_predict_the_errors_to_first_order(robot: RobotModel, axis: int) -> None:
    tcp0, jac0 = robot.tcp_pose_and_jacobian(Q0)
    # a set the TCP at Q0 is a member of (free angle 0.2), up to a 2.5 mm position offset
    offset = np.array([0.002, -0.001, 0.0015])
    s = PoseSet(tcp0[:3, :3] @ rot_axis(axis, -0.2), tcp0[:3, 3] + offset, axis, 0.5)
    a_eq, b_eq, a_free, value_free, lower, upper = s.rows(tcp0, jac0)
    assert a_eq.shape == (5, 6) and b_eq.shape == (5,) and a_free.shape == (6,)
    np.testing.assert_allclose(b_eq[:3], offset, atol=1e-12)
    np.testing.assert_allclose(b_eq[3:], 0.0, atol=1e-9)
    assert value_free == pytest.approx(0.2, abs=1e-9)
    assert (lower, upper) == (-0.5, 0.5)
    rs = s.member(0.2)[:3, :3]  # the nearest member at Q0, held fixed for the comparison
    tilt = [k for k in range(3) if k != axis]
    rng = np.random.default_rng(11)
    worst = {}
    for size in (1e-2, 1e-3):
        err = 0.0
        for _ in range(8):
            dq = rng.normal(size=6)
            dq *= size / np.linalg.norm(dq)
            tcp = robot.fk(Q0 + dq)
            e = rotation_log(rs.T @ tcp[:3, :3])
            predicted = a_eq @ dq - b_eq  # residual of the equalities after the step
            actual = np.concatenate([tcp[:3, 3] - s.position, e[tilt]])
            free_pred = value_free + a_free @ dq
            pos_err, ang_err, free = s.errors(tcp)
            err = max(err, float(np.max(np.abs(predicted - actual))), abs(free_pred - free),
                      abs(np.linalg.norm(predicted[:3]) - pos_err), abs(np.linalg.norm(predicted[3:]) - ang_err))
            # the step really moves things at first order, so the check is not vacuous
            assert np.linalg.norm(actual[3:]) + abs(free - 0.2) > 0.05 * size
        assert err < 3.0 * size**2, (size, err)
        worst[size] = err
    # second order: ten times smaller steps, about a hundred times smaller error
    assert worst[1e-3] < worst[1e-2] / 30


@pytest.mark.parametrize("axis", [0, 2])
def test_rows_step_onto_the_set_from_off_it(robot: RobotModel, axis: int) -> None:
    """Off the set by 5 mm and a 0.05 rad tilt: b_eq holds those errors, and the least-squares step of
    A_eq dq = b_eq lands on the set up to second order."""
    tcp0, jac0 = robot.tcp_pose_and_jacobian(Q0)
    tilt_axis = 1  # y: a tilt for both x- and z-sets
    target = tcp0[:3, :3] @ rot_y(-0.05) @ rot_axis(axis, -0.2)
    s = PoseSet(target, tcp0[:3, 3] + np.array([0.003, 0.0, -0.004]), axis, 0.5)
    pos_err, ang_err, free = s.errors(tcp0)
    assert pos_err == pytest.approx(0.005)
    assert ang_err == pytest.approx(0.05, rel=0.05)
    a_eq, b_eq, a_free, value_free, _, _ = s.rows(tcp0, jac0)
    e = rotation_log(s.member(free)[:3, :3].T @ tcp0[:3, :3])
    tilt = [k for k in range(3) if k != axis]
    np.testing.assert_allclose(b_eq[3:], -e[tilt], atol=1e-12)
    assert abs(b_eq[3 + tilt.index(tilt_axis)]) > 0.04
    assert value_free == pytest.approx(free + e[axis], abs=1e-12)
    dq = np.linalg.lstsq(a_eq, b_eq, rcond=None)[0]
    pos_after, ang_after, _ = s.errors(robot.fk(Q0 + dq))
    assert pos_after < 0.1 * pos_err
    assert ang_after < 0.1 * ang_err


def test_rows_of_an_unlimited_set_have_an_inactive_free_bound(robot: RobotModel) -> None:
    tcp0, jac0 = robot.tcp_pose_and_jacobian(Q0)
    s = PoseSet(tcp0[:3, :3], tcp0[:3, 3], 2, math.pi)
    *_, value_free, lower, upper = s.rows(tcp0, jac0)
    assert lower < -math.pi and upper > math.pi
    assert value_free == pytest.approx(0.0, abs=1e-9)
