"""Pose and rotation helpers (gomp_ros.core.geometry), checked against scipy and by round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gomp_ros.core.geometry import (
    invert_transform,
    make_transform,
    matrix_to_pose,
    matrix_to_quat,
    normalize_quat,
    pose_to_matrix,
    quat_to_matrix,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle_between,
    rotation_log,
    skew,
    transform_points,
)

RNG = np.random.default_rng(7)
RANDOM_QUATS = Rotation.random(200, random_state=3).as_quat()  # scalar last, like ours


def _half_turns() -> list[np.ndarray]:
    """Rotations by π (and near π), where naive quaternion extraction divides by ~0."""
    axes = [np.array(a, dtype=float) for a in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3])]
    out = []
    for a in axes:
        for angle in (math.pi, math.pi - 1e-9, -math.pi + 1e-7):
            out.append(Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix())
    return out


@pytest.mark.parametrize("quat", RANDOM_QUATS[:50])
def test_quat_to_matrix_matches_scipy(quat: np.ndarray) -> None:
    np.testing.assert_allclose(quat_to_matrix(quat), Rotation.from_quat(quat).as_matrix(), atol=1e-14)


def test_quaternion_round_trip_keeps_w_non_negative() -> None:
    for quat in RANDOM_QUATS:
        back = matrix_to_quat(quat_to_matrix(quat))
        assert back[3] >= 0.0
        expected = quat if quat[3] >= 0 else -quat
        np.testing.assert_allclose(back, expected, atol=1e-12)


@pytest.mark.parametrize("rot", _half_turns())
def test_matrix_to_quat_is_robust_near_half_turns(rot: np.ndarray) -> None:
    quat = matrix_to_quat(rot)
    assert abs(np.linalg.norm(quat) - 1.0) < 1e-14
    assert quat[3] >= 0.0
    np.testing.assert_allclose(quat_to_matrix(quat), rot, atol=1e-12)


def test_pose_round_trip() -> None:
    for quat in RANDOM_QUATS[:50]:
        pose = np.concatenate([RNG.uniform(-2, 2, 3), quat if quat[3] >= 0 else -quat])
        t = pose_to_matrix(pose)
        np.testing.assert_allclose(t[3], [0, 0, 0, 1])
        np.testing.assert_allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(matrix_to_pose(t), pose, atol=1e-12)


def test_identity_pose() -> None:
    np.testing.assert_array_equal(pose_to_matrix([1, 2, 3, 0, 0, 0, 1]), make_transform(np.eye(3), [1, 2, 3]))


@pytest.mark.parametrize("scale", [1.0 + 1e-4, 1.0 - 9e-4, 1.0 + 1e-9])
def test_nearly_unit_quaternion_is_normalised(scale: float) -> None:
    quat = RANDOM_QUATS[0] * scale
    np.testing.assert_allclose(np.linalg.norm(normalize_quat(quat)), 1.0, atol=1e-15)
    np.testing.assert_allclose(pose_to_matrix([0, 0, 0, *quat]), pose_to_matrix([0, 0, 0, *RANDOM_QUATS[0]]),
                               atol=1e-15)


@pytest.mark.parametrize(
    "quat, words",
    [
        ([0.0, 0.0, 0.0, 0.0], "zero norm"),
        ([0.0, 0.0, 0.0, 1.002], "not unit"),
        ([0.0, 0.0, 0.7, 0.7], "not unit"),
        ([0.0, 0.0, 0.0, 2.0], "not unit"),
        ([0.0, np.nan, 0.0, 1.0], "finite"),
        ([0.0, np.inf, 0.0, 1.0], "finite"),
    ],
)
def test_bad_quaternion_is_refused(quat: list[float], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        pose_to_matrix([0.1, 0.2, 0.3, *quat])
    with pytest.raises(ValueError, match=words):
        quat_to_matrix(quat)


@pytest.mark.parametrize("pose", [[0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0, 1, 0], [[0, 0, 0, 0, 0, 0, 1]]])
def test_pose_of_wrong_shape_is_refused(pose: list) -> None:
    with pytest.raises(ValueError, match="shape"):
        pose_to_matrix(pose)


def test_pose_with_nan_position_is_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        pose_to_matrix([np.nan, 0, 0, 0, 0, 0, 1])


def test_elementary_rotations() -> None:
    ex, ey, ez = np.eye(3)
    np.testing.assert_allclose(rot_z(math.pi / 2) @ ex, ey, atol=1e-15)
    np.testing.assert_allclose(rot_x(math.pi / 2) @ ey, ez, atol=1e-15)
    np.testing.assert_allclose(rot_y(math.pi / 2) @ ez, ex, atol=1e-15)
    for angle in RNG.uniform(-4, 4, 10):
        np.testing.assert_allclose(rot_x(angle), Rotation.from_rotvec(angle * ex).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(rot_z(angle), Rotation.from_rotvec(angle * ez).as_matrix(), atol=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, math.pi - 1e-6, math.pi])
def test_rotation_angle_between(angle: float) -> None:
    base = Rotation.from_quat(RANDOM_QUATS[5]).as_matrix()
    axis = np.array([0.3, -0.4, 0.866])
    other = base @ Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    assert rotation_angle_between(base, other) == pytest.approx(angle, abs=1e-12, rel=1e-6)
    assert rotation_angle_between(other, base) == pytest.approx(angle, abs=1e-12, rel=1e-6)


def test_rotation_log_matches_scipy() -> None:
    for quat in RANDOM_QUATS[:50]:
        rot = Rotation.from_quat(quat)
        np.testing.assert_allclose(rotation_log(rot.as_matrix()), rot.as_rotvec(), atol=1e-10)
    np.testing.assert_array_equal(rotation_log(np.eye(3)), np.zeros(3))


def test_transform_points_and_inverse() -> None:
    t = pose_to_matrix([0.4, -0.2, 1.0, *RANDOM_QUATS[9]])
    pts = RNG.uniform(-1, 1, (20, 3))
    moved = transform_points(t, pts)
    np.testing.assert_allclose(moved, [t[:3, :3] @ p + t[:3, 3] for p in pts], atol=1e-15)
    np.testing.assert_allclose(transform_points(invert_transform(t), moved), pts, atol=1e-14)
    np.testing.assert_allclose(invert_transform(t) @ t, np.eye(4), atol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        transform_points(t, pts[0])


def test_skew_is_the_cross_product() -> None:
    a, b = RNG.normal(size=3), RNG.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)
