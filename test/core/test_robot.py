"""RobotModel (gomp_ros.core.robot): frames, joint order, TCP offset, batched points and Jacobians."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from gomp_ros.core.geometry import pose_to_matrix, rot_z, rotation_log
from gomp_ros.core.params import UR_JOINTS
from gomp_ros.core.robot import RobotModel, default_urdf_path

TCP_OFFSET = [0.01, -0.02, 0.15, 0.1, -0.2, 0.3, math.sqrt(1 - 0.14)]  # rotated, so mistakes show
POINTS = [
    ("tcp", (0.0, 0.0, 0.0)),
    ("tcp", (0.045, 0.0, -0.05)),
    ("tool0", (0.0, 0.0, 0.0)),
    ("wrist_1_link", (0.02, 0.0, 0.01)),
    ("forearm_link", (0.0, 0.0, 0.2)),
    ("upper_arm_link", (0.0, 0.05, 0.3)),
]
RNG = np.random.default_rng(11)
Q_BATCH = RNG.uniform(-math.pi, math.pi, (25, 6))


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel(tcp_offset=TCP_OFFSET)


def test_default_urdf_is_example_robot_data_ur5() -> None:
    path = default_urdf_path()
    assert path.name == "ur5_robot.urdf" and path.is_file()
    assert "example-robot-data" in str(path)


def test_description_from_urdf(model: RobotModel) -> None:
    assert model.n_joints == 6
    assert model.joint_names == UR_JOINTS
    two_pi = 2 * math.pi
    np.testing.assert_allclose(model.q_min, [-two_pi, -two_pi, -math.pi] + [-two_pi] * 3, atol=1e-9)
    np.testing.assert_allclose(model.q_max, -model.q_min)
    np.testing.assert_allclose(model.urdf_velocity_limits, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    np.testing.assert_allclose(model.tcp_offset, pose_to_matrix(TCP_OFFSET))


def test_base_link_is_ur_base_turned_half_a_turn(model: RobotModel) -> None:
    """The URDF root is ``world`` = base_link; UR's controller frame ``base`` is base_link turned by π
    about z. At q = 0 the arm points along +x of base_link (along -x of ``base``)."""
    q0 = np.zeros(6)
    base = model.fk_frame(q0, "base")
    np.testing.assert_allclose(base[:3, :3], rot_z(math.pi), atol=1e-12)
    np.testing.assert_allclose(base[:3, 3], 0.0)
    np.testing.assert_allclose(model.fk_frame(q0, "base_link"), np.eye(4))
    np.testing.assert_allclose(model.tool0(q0)[:3, 3], [0.81725, 0.19145, -0.005491], atol=1e-9)
    np.testing.assert_allclose(model.tool0(q0)[:3, 2], [0.0, 1.0, 0.0], atol=1e-9)  # approach axis


def test_results_in_another_base_frame(model: RobotModel) -> None:
    """With base_frame="base" (UR's controller frame) every result is turned by -π about z."""
    in_base = RobotModel(tcp_offset=TCP_OFFSET, base_frame="base")
    turn = np.eye(4)
    turn[:3, :3] = rot_z(math.pi)
    turn_inv = np.linalg.inv(turn)
    pos, jac = model.points_and_jacobians(Q_BATCH, POINTS)
    pos_b, jac_b = in_base.points_and_jacobians(Q_BATCH, POINTS)
    np.testing.assert_allclose(pos_b, pos @ turn_inv[:3, :3].T, atol=1e-12)
    np.testing.assert_allclose(jac_b, np.einsum("ab,mpbj->mpaj", turn_inv[:3, :3], jac), atol=1e-12)
    q = Q_BATCH[0]
    np.testing.assert_allclose(in_base.fk(q), turn_inv @ model.fk(q), atol=1e-12)
    np.testing.assert_allclose(in_base.frame_poses(Q_BATCH[:2], "tcp")[0], turn_inv @ model.fk(q), atol=1e-12)
    np.testing.assert_allclose(in_base.fk_frame(q, "base"), np.eye(4), atol=1e-12)
    _, jac6 = model.tcp_pose_and_jacobian(q)
    _, jac6_b = in_base.tcp_pose_and_jacobian(q)
    np.testing.assert_allclose(jac6_b[:3], turn_inv[:3, :3] @ jac6[:3], atol=1e-12)
    np.testing.assert_allclose(jac6_b[3:], turn_inv[:3, :3] @ jac6[3:], atol=1e-12)
    with pytest.raises(ValueError, match="must not move"):
        RobotModel(base_frame="wrist_1_link")


def test_fk_is_tool0_times_tcp_offset(model: RobotModel) -> None:
    offset = pose_to_matrix(TCP_OFFSET)
    for q in Q_BATCH:
        np.testing.assert_allclose(model.fk(q), model.tool0(q) @ offset, atol=1e-14)
    plain = RobotModel()
    np.testing.assert_allclose(plain.fk(Q_BATCH[0]), plain.tool0(Q_BATCH[0]), atol=1e-15)


def test_tcp_jacobian_matches_finite_differences(model: RobotModel) -> None:
    eps = 1e-6
    for q in Q_BATCH[:8]:
        pose, jac = model.tcp_pose_and_jacobian(q)
        np.testing.assert_allclose(pose, model.fk(q), atol=1e-14)
        assert jac.shape == (6, 6)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            plus, minus = model.fk(q + dq), model.fk(q - dq)
            lin = (plus[:3, 3] - minus[:3, 3]) / (2 * eps)
            ang = rotation_log(plus[:3, :3] @ minus[:3, :3].T) / (2 * eps)  # world-aligned angular velocity
            np.testing.assert_allclose(jac[:3, j], lin, atol=1e-8)
            np.testing.assert_allclose(jac[3:, j], ang, atol=1e-8)


def test_points_match_frames(model: RobotModel) -> None:
    pos = model.point_positions(Q_BATCH, POINTS)
    pos2, _ = model.points_and_jacobians(Q_BATCH, POINTS)
    assert pos.shape == (len(Q_BATCH), len(POINTS), 3)
    np.testing.assert_array_equal(pos, pos2)
    for m, q in enumerate(Q_BATCH):
        for p, (frame, offset) in enumerate(POINTS):
            t = model.fk_frame(q, frame)
            np.testing.assert_allclose(pos[m, p], t[:3, :3] @ offset + t[:3, 3], atol=1e-13)


def test_point_jacobians_match_finite_differences(model: RobotModel) -> None:
    eps = 1e-6
    q = Q_BATCH[:6]
    _, jac = model.points_and_jacobians(q, POINTS)
    assert jac.shape == (6, len(POINTS), 3, 6)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        fd = (model.point_positions(q + dq, POINTS) - model.point_positions(q - dq, POINTS)) / (2 * eps)
        np.testing.assert_allclose(jac[..., j], fd, atol=1e-8)


def test_point_jacobians_match_pinocchio(model: RobotModel) -> None:
    _, jac = model.points_and_jacobians(Q_BATCH, [("tcp", (0.0, 0.0, 0.0))])
    for m, q in enumerate(Q_BATCH):
        np.testing.assert_allclose(jac[m, 0], model.tcp_pose_and_jacobian(q)[1][:3], atol=1e-13)


def test_joints_after_a_point_do_not_move_it(model: RobotModel) -> None:
    _, jac = model.points_and_jacobians(Q_BATCH, [("forearm_link", (0.1, 0.1, 0.1))])
    np.testing.assert_array_equal(jac[:, 0, :, 3:], 0.0)  # wrist joints
    assert np.all(np.abs(jac[:, 0, :, :3]).max(axis=1) > 0)


def test_batched_equals_one_at_a_time(model: RobotModel) -> None:
    pos, jac = model.points_and_jacobians(Q_BATCH, POINTS)
    for m, q in enumerate(Q_BATCH):
        pos1, jac1 = model.points_and_jacobians(q[None], POINTS)
        np.testing.assert_allclose(pos1[0], pos[m], atol=1e-15)
        np.testing.assert_allclose(jac1[0], jac[m], atol=1e-15)


def test_frame_poses_batched(model: RobotModel) -> None:
    for frame in ("tcp", "tool0", "wrist_2_link", "base"):
        poses = model.frame_poses(Q_BATCH, frame)
        for m, q in enumerate(Q_BATCH):
            np.testing.assert_allclose(poses[m], model.fk_frame(q, frame), atol=1e-13)


def test_several_frames_at_once_are_each_frames_poses(model: RobotModel) -> None:
    names = ["tcp", "base", "upper_arm_link", "wrist_2_link", "tool0"]
    together = model.frames_poses(Q_BATCH, names)
    assert list(together) == names
    for name in names:
        np.testing.assert_array_equal(together[name], model.frame_poses(Q_BATCH, name))
        # the compiled chain (the check's) gives the same poses, to round-off
        for m, q in enumerate(Q_BATCH):
            np.testing.assert_allclose(model.frames_poses(Q_BATCH, names, compiled=True)[name][m],
                                       model.fk_frame(q, name), atol=1e-13)


def test_joint_order_is_the_given_one(model: RobotModel) -> None:
    order = [4, 2, 0, 5, 1, 3]
    names = [UR_JOINTS[i] for i in order]
    shuffled = RobotModel(joint_names=names, tcp_offset=TCP_OFFSET)
    assert shuffled.joint_names == tuple(names)
    np.testing.assert_allclose(shuffled.q_min, model.q_min[order])
    np.testing.assert_allclose(shuffled.urdf_velocity_limits, model.urdf_velocity_limits[order])
    q_shuffled = Q_BATCH[:, order]
    pos, jac = model.points_and_jacobians(Q_BATCH, POINTS)
    pos_s, jac_s = shuffled.points_and_jacobians(q_shuffled, POINTS)
    np.testing.assert_allclose(pos_s, pos, atol=1e-14)
    np.testing.assert_allclose(jac_s, jac[..., order], atol=1e-14)
    for q, qs in zip(Q_BATCH[:5], q_shuffled[:5], strict=True):
        np.testing.assert_allclose(shuffled.fk(qs), model.fk(q), atol=1e-14)
        jac_s, jac = shuffled.tcp_pose_and_jacobian(qs)[1], model.tcp_pose_and_jacobian(q)[1]
        np.testing.assert_allclose(jac_s, jac[:, order], atol=1e-14)


def test_unlisted_joints_are_locked_at_zero(model: RobotModel) -> None:
    five = RobotModel(joint_names=UR_JOINTS[:5], tcp_offset=TCP_OFFSET)
    assert five.n_joints == 5
    q5 = Q_BATCH[:4, :5]
    full = np.column_stack([q5, np.zeros(len(q5))])
    pos, jac = five.points_and_jacobians(q5, POINTS)
    pos_f, jac_f = model.points_and_jacobians(full, POINTS)
    np.testing.assert_allclose(pos, pos_f, atol=1e-14)
    np.testing.assert_allclose(jac, jac_f[..., :5], atol=1e-14)


def test_custom_limits_replace_the_urdf_ones() -> None:
    lo, hi = -np.arange(1, 7) * 0.1, np.arange(1, 7) * 0.2
    limited = RobotModel(q_min=lo, q_max=hi)
    np.testing.assert_allclose(limited.q_min, lo)
    np.testing.assert_allclose(limited.q_max, hi)
    with pytest.raises(ValueError, match="q_min < q_max"):
        RobotModel(q_min=hi, q_max=lo)
    with pytest.raises(ValueError, match="q_max"):
        RobotModel(q_max=[1.0, 2.0])


def test_bad_inputs_are_refused(model: RobotModel) -> None:
    with pytest.raises(ValueError, match="shape"):
        model.fk(np.zeros(5))
    with pytest.raises(ValueError, match="shape"):
        model.points_and_jacobians(np.zeros(6), POINTS)
    with pytest.raises(ValueError, match="no frame"):
        model.point_positions(Q_BATCH, [("gripper", (0.0, 0.0, 0.0))])
    with pytest.raises(ValueError, match="does not move"):
        model.point_positions(Q_BATCH, [("base_link", (0.0, 0.0, 0.0))])
    with pytest.raises(ValueError, match="not in the URDF"):
        RobotModel(joint_names=["shoulder_pan_joint", "finger_joint"])
    with pytest.raises(ValueError, match="duplicate"):
        RobotModel(joint_names=["elbow_joint", "elbow_joint"])
    with pytest.raises(ValueError, match="not unit"):
        RobotModel(tcp_offset=[0, 0, 0.1, 0, 0, 0, 2])
    with pytest.raises(ValueError, match="already exists"):
        model.add_frame("tcp", "tool0", np.eye(4))


def test_added_frame_follows_its_parent() -> None:
    robot = RobotModel()
    placement = pose_to_matrix([0.0, 0.03, 0.1, 0.0, 0.0, 0.0, 1.0])
    robot.add_frame("camera", "wrist_3_link", placement)
    for q in Q_BATCH[:3]:
        np.testing.assert_allclose(robot.fk_frame(q, "camera"), robot.fk_frame(q, "wrist_3_link") @ placement,
                                   atol=1e-14)
    pos = robot.point_positions(Q_BATCH[:3], [("camera", (0.0, 0.0, 0.0))])
    np.testing.assert_allclose(pos[:, 0], robot.frame_poses(Q_BATCH[:3], "camera")[:, :3, 3], atol=1e-14)


def test_other_arm_urdf(model: RobotModel) -> None:
    ur10 = RobotModel(Path(default_urdf_path()).with_name("ur10_robot.urdf"))
    assert ur10.n_joints == 6
    assert not np.allclose(ur10.tool0(np.zeros(6)), model.tool0(np.zeros(6)))
    reference = pin.buildModelFromXML(ur10.description.xml)
    data = reference.createData()
    q = Q_BATCH[0]
    pin.framesForwardKinematics(reference, data, q)
    np.testing.assert_allclose(ur10.tool0(q), data.oMf[reference.getFrameId("tool0")].homogeneous, atol=1e-14)



def test_empty_batch(model: RobotModel) -> None:
    pos, jac = model.points_and_jacobians(np.zeros((0, 6)), POINTS)
    assert pos.shape == (0, len(POINTS), 3) and jac.shape == (0, len(POINTS), 3, 6)
    assert model.frame_poses(np.zeros((0, 6)), "tcp").shape == (0, 4, 4)
