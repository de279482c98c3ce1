"""Analytic UR IK (gomp_ros.core.ik): round trips, branch counts, degenerate poses, limits, ranking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gomp_ros.core.geometry import invert_transform, pose_to_matrix, rot_x, rotation_angle_between
from gomp_ros.core.ik import (
    ARM_FRAMES,
    UR3,
    UR5,
    UR10,
    URKinematics,
    expand_within_limits,
    ik_all,
    kinematics_for,
    links_above_table,
    solve_ik,
    solve_ik_near,
)
from gomp_ros.core.params import UR_JOINTS
from gomp_ros.core.robot import RobotModel, default_urdf_path

TCP_OFFSET = [0.0, 0.01, 0.15, 0.0, 0.0, 0.3826834, 0.9238795]  # 45° about z: mistakes show
RNG = np.random.default_rng(5)
Q_RANDOM = RNG.uniform(-math.pi, math.pi, (200, 6))
Q_TYPICAL = np.array([0.3, -1.2, 1.4, -1.5, -1.3, 0.4])  # elbow up, wrist down: all 8 branches exist


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel(tcp_offset=TCP_OFFSET)


def _pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), rotation_angle_between(a[:3, :3], b[:3, :3])


def _wrapped_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + math.pi) % (2 * math.pi) - math.pi).max(axis=-1)


def test_dh_frames_against_the_urdf(model: RobotModel) -> None:
    """The DH base is UR's ``base`` frame: base_link turned by π about z; the DH flange is tool0."""
    kin = kinematics_for(model)
    assert kin.base_yaw == pytest.approx(math.pi)
    np.testing.assert_allclose(kin.flange, np.eye(4), atol=1e-10)
    for q in Q_RANDOM[:50]:
        np.testing.assert_allclose(kin.fk(q), model.tool0(q), atol=1e-10)


def test_round_trip_every_branch(model: RobotModel) -> None:
    kin = kinematics_for(model)
    worst_pos = worst_rot = 0.0
    for q in Q_RANDOM:
        target = model.tool0(q)
        sols = kin.ik_all(target)
        assert len(sols) >= 1
        assert np.all(np.isfinite(sols))
        assert np.all(sols >= model.q_min) and np.all(sols <= model.q_max)
        assert _wrapped_distance(sols, q).min() < 1e-7  # the configuration we started from is among them
        for reached in model.frame_poses(sols, "tool0"):  # every solution, 2π variants included
            pos_err, rot_err = _pose_error(reached, target)
            worst_pos, worst_rot = max(worst_pos, pos_err), max(worst_rot, rot_err)
        for s in kin.ik_branches(target)[:2]:  # and the pinocchio single-configuration path
            pos_err, rot_err = _pose_error(model.tool0(s), target)
            worst_pos, worst_rot = max(worst_pos, pos_err), max(worst_rot, rot_err)
    assert worst_pos < 1e-8
    assert worst_rot < 1e-8


def test_branch_count(model: RobotModel) -> None:
    kin = kinematics_for(model)
    target = model.tool0(Q_TYPICAL)
    branches = kin.ik_branches(target)
    assert branches.shape == (8, 6)
    assert np.all(np.abs(branches) <= math.pi)
    # pairwise distinct
    d = _wrapped_distance(branches[:, None], branches[None])
    assert np.all(d[~np.eye(8, dtype=bool)] > 1e-3)
    # UR5 limits: ±2π for five joints (two equivalents each), ±π for the elbow (one): 8 · 2^5
    assert ik_all(target, model).shape == (256, 6)


def test_module_ik_all_is_in_tool0(model: RobotModel) -> None:
    target = model.tool0(Q_TYPICAL)
    sols = ik_all(target, model)
    for s in sols[::37]:
        np.testing.assert_allclose(model.tool0(s), target, atol=1e-9)


def test_wrist_singularity_gives_finite_solutions(model: RobotModel) -> None:
    kin = kinematics_for(model)
    for q5 in (0.0, math.pi, -math.pi):
        q = np.array([0.4, -1.0, 1.2, -0.3, q5, 0.7])
        target = model.tool0(q)
        branches = kin.ik_branches(target, q6_ref=0.25)
        assert len(branches) >= 1
        assert np.all(np.isfinite(branches))
        singular = np.abs(np.sin(branches[:, 4])) < 1e-6
        assert singular.any()
        for s in branches:
            pos_err, rot_err = _pose_error(model.tool0(s), target)
            assert pos_err < 1e-9 and rot_err < 1e-9
        np.testing.assert_allclose(branches[singular, 5], 0.25)  # q6 is free: the reference value is taken


def test_boundary_of_reach_and_elbow_straight(model: RobotModel) -> None:
    kin = kinematics_for(model)
    for q in ([0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.5, 0.0], [1.0, -0.5, 0.0, 0.3, -1.0, 2.0]):
        target = model.tool0(np.array(q))
        branches = kin.ik_branches(target)
        assert len(branches) >= 1 and np.all(np.isfinite(branches))
        for s in branches:
            assert _pose_error(model.tool0(s), target)[0] < 1e-8


@pytest.mark.parametrize(
    "position",
    [
        (2.0, 0.0, 0.3),  # beyond the arm's reach
        (0.0, 0.0, 1.5),  # straight up, too far
        (0.01, 0.0, 0.3),  # wrist centre inside the d4 cylinder about the base axis
    ],
)
def test_unreachable_pose(model: RobotModel, position: tuple[float, float, float]) -> None:
    target = np.eye(4)
    target[:3, :3] = rot_x(math.pi)
    target[:3, 3] = position
    assert kinematics_for(model).ik_all(target).shape == (0, 6)
    result = solve_ik(target, model)
    assert not result.ok
    assert result.q is None and result.branches.shape == (0, 6)
    assert "reach" in result.message


def test_solve_ik_applies_the_tcp_offset(model: RobotModel) -> None:
    for q in Q_RANDOM[:20]:
        target = model.fk(q)
        result = solve_ik(target, model, q_ref=q)
        assert result.ok, result.message
        np.testing.assert_allclose(result.q, q, atol=1e-7)
        assert _pose_error(model.fk(result.q), target)[0] < 1e-9
        for s in result.branches[::25]:
            pos_err, rot_err = _pose_error(model.fk(s), target)
            assert pos_err < 1e-8 and rot_err < 1e-8
    # tool0 would be 0.15 m off if the offset were ignored
    assert np.linalg.norm(model.fk(Q_TYPICAL)[:3, 3] - model.tool0(Q_TYPICAL)[:3, 3]) > 0.14


def test_q_ref_picks_the_nearest(model: RobotModel) -> None:
    vmax = model.urdf_velocity_limits
    for q in Q_RANDOM[:30]:
        ref = q + RNG.uniform(-0.3, 0.3, 6)
        result = solve_ik(model.fk(q), model, q_ref=ref)
        cost = (np.abs(result.branches - ref) / vmax).max(axis=1)
        assert cost[0] == pytest.approx(cost.min(), abs=1e-9)
        assert np.all(np.diff(cost) >= -1e-9)  # sorted by the time to reach the reference
        np.testing.assert_allclose(result.q, q, atol=1e-7)


def test_q_ref_respects_2pi_equivalents(model: RobotModel) -> None:
    q = Q_TYPICAL.copy()
    shift = np.array([-2 * math.pi, 0.0, 0.0, 2 * math.pi, 0.0, -2 * math.pi])
    result = solve_ik(model.fk(q), model, q_ref=q + shift + 0.01)
    np.testing.assert_allclose(result.q, q + shift, atol=1e-7)


def test_without_reference_elbow_up_comes_first(model: RobotModel) -> None:
    kin = kinematics_for(model)
    result = solve_ik(model.fk(Q_TYPICAL), model)
    assert result.ok
    up = kin.elbow_up(result.branches)
    assert up[0]
    assert np.all(up[: up.sum()]) and not np.any(up[up.sum():])  # all elbow-up rows before the others


def test_elbow_up_matches_the_urdf_frames(model: RobotModel) -> None:
    kin = kinematics_for(model)
    pos = model.point_positions(Q_RANDOM, [("upper_arm_link", (0, 0, 0)), ("forearm_link", (0, 0, 0))])
    np.testing.assert_array_equal(kin.elbow_up(Q_RANDOM), pos[:, 1, 2] > pos[:, 0, 2])


def test_pose_only_reachable_outside_joint_limits() -> None:
    q0 = Q_TYPICAL
    narrow = RobotModel(tcp_offset=TCP_OFFSET, q_min=q0 - 0.1, q_max=q0 + 0.1)
    inside = solve_ik(narrow.fk(q0 + 0.05), narrow)
    assert inside.ok
    np.testing.assert_allclose(inside.q, q0 + 0.05, atol=1e-7)
    assert len(inside.branches) == 1
    outside = solve_ik(narrow.fk(q0 + np.array([0.0, 0.3, -0.3, 0.0, 0.0, 0.0])), narrow)
    assert not outside.ok
    assert outside.q is None
    assert "joint limits" in outside.message


def test_limits_clip_values_a_hair_outside() -> None:
    two_pi = 2 * math.pi
    rows, origin = expand_within_limits([[0.5, math.pi + 1e-12]], [-two_pi, -math.pi], [two_pi, math.pi])
    assert rows.shape == (4, 2)
    assert sorted(set(rows[:, 0].tolist())) == pytest.approx([0.5 - two_pi, 0.5], abs=1e-15)
    assert set(rows[:, 1].tolist()) == {math.pi, math.pi + 1e-12 - two_pi}  # the first clipped onto the limit
    np.testing.assert_array_equal(origin, [0, 0, 0, 0])
    rows, origin = expand_within_limits([[0.5, 3.0], [0.1, 0.2]], [0.0, 0.0], [1.0, 1.0])
    np.testing.assert_allclose(rows, [[0.1, 0.2]])
    np.testing.assert_array_equal(origin, [1])


def test_checker_filters_and_explains(model: RobotModel) -> None:
    target = model.fk(Q_TYPICAL)
    calls: list[np.ndarray] = []

    def reject_all(q: np.ndarray) -> bool:
        calls.append(q)
        return False

    result = solve_ik(target, model, checker=reject_all)
    assert not result.ok and "checker" in result.message
    assert len(calls) == 8  # once per analytic branch, not once per 2π variant

    def only_typical(q: np.ndarray) -> bool:
        return bool(_wrapped_distance(q, Q_TYPICAL) < 1e-6)

    result = solve_ik(target, model, checker=only_typical)
    assert result.ok
    assert len(result.branches) == 32
    assert np.all(_wrapped_distance(result.branches, Q_TYPICAL) < 1e-6)


def test_links_above_table(model: RobotModel) -> None:
    assert links_above_table(model, Q_TYPICAL)
    assert links_above_table(model, Q_TYPICAL, z_min=-0.5)
    # shoulder lift +π/2 swings the arm down below the base
    assert not links_above_table(model, np.array([0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0]))
    reaching_down = np.array([0.3, -1.0, 1.8, -2.4, -1.57, 0.4])
    heights = np.array([model.fk_frame(reaching_down, f)[2, 3] for f in ARM_FRAMES])
    assert np.argmin(heights) == ARM_FRAMES.index("tool0")  # the flange is lowest, below the shoulder
    between = 0.5 * (heights.min() + np.sort(heights)[1])
    assert not links_above_table(model, reaching_down, z_min=between)  # only tool0 is below
    assert links_above_table(model, reaching_down, z_min=heights.min() - 1e-3)


def test_checker_with_links_above_table(model: RobotModel) -> None:
    target = np.eye(4)
    target[:3, :3] = rot_x(math.pi)  # top-down pick just above the table
    target[:3, 3] = (0.45, 0.1, 0.03)
    result = solve_ik(target, model, checker=lambda q: links_above_table(model, q))
    assert result.ok
    all_branches = solve_ik(target, model)
    assert 0 < len(result.branches) < len(all_branches.branches)
    assert all(links_above_table(model, q) for q in result.branches)


def test_solve_ik_near_unwraps_to_the_seed(model: RobotModel) -> None:
    q = Q_TYPICAL
    shift = np.array([-2 * math.pi, 0.0, 0.0, 2 * math.pi, 2 * math.pi, 0.0])
    seed = q + shift + RNG.uniform(-0.2, 0.2, 6)
    result = solve_ik_near(model.fk(q), model, seed)
    assert result.ok
    np.testing.assert_allclose(result.q, q + shift, atol=1e-7)
    assert result.branches.shape == (8, 6)
    for shift_back in (-2 * math.pi, 2 * math.pi):  # no other equivalent within the limits is nearer
        other = result.branches + shift_back
        allowed = (other >= model.q_min) & (other <= model.q_max)
        assert np.all(~allowed | (np.abs(other - seed) >= np.abs(result.branches - seed)))


def test_solve_ik_near_fails_like_solve_ik(model: RobotModel) -> None:
    target = np.eye(4)
    target[:3, 3] = (3.0, 0.0, 0.0)
    result = solve_ik_near(target, model, Q_TYPICAL)
    assert not result.ok and "reach" in result.message


def test_reordered_joints(model: RobotModel) -> None:
    order = [5, 3, 1, 0, 2, 4]
    shuffled = RobotModel(joint_names=[UR_JOINTS[i] for i in order], tcp_offset=TCP_OFFSET)
    for q in Q_RANDOM[:20]:
        target = model.fk(q)
        result = solve_ik(target, shuffled, q_ref=q[order])
        assert result.ok
        np.testing.assert_allclose(result.q, q[order], atol=1e-7)
        assert _pose_error(shuffled.fk(result.q), target)[0] < 1e-9
    singular = np.array([0.4, -1.0, 1.2, -0.3, 0.0, 0.7])
    near = solve_ik_near(model.fk(singular), shuffled, singular[order])
    np.testing.assert_allclose(near.q, singular[order], atol=1e-7)  # q6 taken from the seed's wrist_3


@pytest.mark.parametrize("urdf, params", [("ur10_robot.urdf", UR10), ("ur3_robot.urdf", UR3)])
def test_other_ur_arms(urdf: str, params) -> None:
    robot = RobotModel(default_urdf_path().with_name(urdf), tcp_offset=TCP_OFFSET)
    kin = URKinematics.from_model(robot, params)
    for q in Q_RANDOM[:40]:
        target = robot.fk(q)
        result = solve_ik(target, robot, q_ref=q, params=params)
        assert result.ok
        np.testing.assert_allclose(result.q, q, atol=1e-7)
        assert _pose_error(robot.fk(result.q), target)[0] < 1e-9
    assert kin.base_yaw == pytest.approx(math.pi)


def test_wrong_dh_parameters_are_refused() -> None:
    ur10 = RobotModel(default_urdf_path().with_name("ur10_robot.urdf"))
    with pytest.raises(ValueError, match="does not match"):
        URKinematics.from_model(ur10, UR5)


def test_non_ur_joints_are_refused() -> None:
    five = RobotModel(joint_names=UR_JOINTS[:5])
    with pytest.raises(ValueError, match="UR joints"):
        URKinematics.from_model(five)


def test_only_true_solutions_come_back(model: RobotModel) -> None:
    """Every branch is checked by forward kinematics: a target no configuration reaches exactly (here a
    rotation sheared by 1e-6) gives no branch instead of approximate ones."""
    kin = kinematics_for(model)
    target = model.tool0(Q_TYPICAL)
    assert len(kin.ik_branches(target)) == 8
    target[:3, :3] = target[:3, :3] @ (np.eye(3) + np.array([[0, 1e-6, 0], [0, 0, 0], [0, 0, 0]]))
    assert kin.ik_branches(target).shape == (0, 6)


def test_non_rigid_target_is_refused(model: RobotModel) -> None:
    target = model.fk(Q_TYPICAL)
    target[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="rigid"):
        solve_ik(target, model)
    with pytest.raises(ValueError, match="shape"):
        solve_ik(target[:3], model)


def test_flange_target_conversion_matches_tool0(model: RobotModel) -> None:
    """solve_ik's TCP→tool0 conversion: T_tool0 = T_tcp · offset⁻¹."""
    target_tcp = model.fk(Q_TYPICAL)
    t_tool0 = target_tcp @ invert_transform(pose_to_matrix(TCP_OFFSET))
    np.testing.assert_allclose(t_tool0, model.tool0(Q_TYPICAL), atol=1e-14)


def test_many_poses_at_once_give_each_poses_branches(model: RobotModel) -> None:
    """The batched IK (one call for every sampled rotation of a grasp) answers each pose as the one-pose
    call does, in the same order, with unreachable and singular poses among them."""
    kin = kinematics_for(model)
    q = np.concatenate([Q_RANDOM[:40], [Q_TYPICAL, [0.4, -1.0, 1.2, -0.3, 0.0, 0.7],
                                        [0.4, -1.0, 1.2, -0.3, math.pi, 0.7]]])
    targets = np.array([model.tool0(x) for x in q])
    far = np.arange(0, 40, 7)
    targets[far, 0, 3] += 2.0  # out of reach
    many, ok = kin.ik_branches_many(targets, q6_ref=0.25)
    assert many.shape == (len(q), 8, 6) and ok.shape == (len(q), 8)
    assert not ok[far].any() and np.delete(ok, far, axis=0).any(axis=1).all()
    for target, rows, valid in zip(targets, many, ok, strict=True):
        np.testing.assert_array_equal(rows[valid], kin.ik_branches(target, q6_ref=0.25))
        for s in rows[valid]:
            pos_err, rot_err = _pose_error(model.tool0(s), target)
            assert pos_err < 1e-9 and rot_err < 1e-9
    # the wrist-singular poses keep their singular branches (q5 exactly 0 or π, q6 the reference)
    for k in (-2, -1):
        singular = many[k][ok[k]]
        assert np.isclose(np.abs(np.sin(singular[:, model.joint_names.index("wrist_2_joint")])), 0.0).any()


def test_nearest_chain_follows_the_branch_nearest_the_next_pose() -> None:
    """Along a path of poses from its end back, each pose's branch nearest the next one's (modulo 2pi, within the
    limits, clipped to them); the first pose without one within the jump is reported, and whether it has one
    within the limits at all."""
    from gomp_ros.core.ik_kernels import nearest_chain

    two_pi = 2 * math.pi
    q_min, q_max = np.full(2, -two_pi), np.full(2, two_pi)
    # 4 poses, 3 branches each: the first near the path, the second 1 rad off, the third never a solution
    branches = np.zeros((4, 3, 2))
    branches[:, 0] = [[0.03, 0.0], [0.012 + two_pi, 0.0], [0.005, 0.0], [9.0, 9.0]]  # (pose 1's: 2pi away)
    branches[:, 1] = 1.0
    ok = np.ones((4, 3), dtype=bool)
    ok[:, 2] = False  # (its zeros would be nearest)

    def chain(jump: float, hi: np.ndarray = q_max) -> tuple[int, bool, np.ndarray]:
        out = np.zeros((4, 2))  # (the path's end, given: 0, 0)
        k, has = nearest_chain(branches, ok, q_min, hi, jump, out)
        return k, has, out

    k, has, out = chain(0.05)
    assert k == -1
    np.testing.assert_allclose(out[:3], [[0.03, 0.0], [0.012, 0.0], [0.005, 0.0]], atol=1e-12)
    # pose 0 is 18 mrad from pose 1: a larger jump than allowed, reported there
    assert chain(0.01)[:2] == (0, True)
    # pose 1's branches all beyond a limit of 0.01 rad on the first joint: none within the limits there
    assert chain(0.05, np.array([0.01, two_pi]))[:2] == (1, False)
