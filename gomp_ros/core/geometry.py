"""Small pure-numpy helpers for poses, rotations and rigid transforms.

Conventions: a pose is ``[x, y, z, qx, qy, qz, qw]`` (m, unit quaternion, scalar last, as in
``geometry_msgs/Pose``); a transform ``T`` is a (4, 4) homogeneous matrix mapping child-frame coordinates to
parent-frame coordinates; rotations are (3, 3) matrices. Quaternions returned here have ``w >= 0``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: How far a quaternion's norm may stray from 1 before it is refused rather than normalised.
QUAT_NORM_TOLERANCE = 1e-3


def _finite_array(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """Return ``value`` as a float array of ``shape``; raise ValueError for a wrong shape or NaN/Inf."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def normalize_quat(quat: ArrayLike) -> FloatArray:
    """Check and normalise a quaternion.

    quat: (4,) ``[qx, qy, qz, qw]``. Returns it scaled to unit norm. Raises ValueError when it is not
    finite, has zero norm or a norm further than ``QUAT_NORM_TOLERANCE`` from 1.
    """
    q = _finite_array(quat, (4,), "quaternion")
    norm = float(np.linalg.norm(q))
    if norm == 0.0:
        raise ValueError("quaternion has zero norm")
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise ValueError(f"quaternion is not unit: norm {norm:.6g} (tolerance {QUAT_NORM_TOLERANCE})")
    return q / norm


def quat_to_matrix(quat: ArrayLike) -> FloatArray:
    """Rotation matrix of a quaternion.

    quat: (4,) ``[qx, qy, qz, qw]`` (validated and normalised by ``normalize_quat``). Returns (3, 3).
    """
    x, y, z, w = normalize_quat(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(rot: ArrayLike) -> FloatArray:
    """Quaternion ``[qx, qy, qz, qw]`` (4,) of a rotation matrix (3, 3), with ``qw >= 0``.

    Shepperd's method: the largest of the four squared components is taken from the diagonal, so the
    result stays accurate for every rotation, including half turns.
    """
    r = np.asarray(rot, dtype=float)
    if r.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {r.shape}")
    # (plain floats: this runs for every pose error the planner evaluates, numpy's per-element cost dominated)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows = r.tolist()
    if not all(math.isfinite(x) for row in rows for x in row):
        raise ValueError(f"rotation must be finite, got {rows}")
    tr = r00 + r11 + r22
    diag = (tr, r00, r11, r22)
    k = max(range(4), key=diag.__getitem__)  # the first of equal ones, as argmax
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4]
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        q = [s / 4, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - r00 + r11 - r22, 0.0))
        q = [(r01 + r10) / s, s / 4, (r12 + r21) / s, (r02 - r20) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - r00 - r11 + r22, 0.0))
        q = [(r02 + r20) / s, (r12 + r21) / s, s / 4, (r10 - r01) / s]
    quat = np.asarray(q)
    quat /= math.sqrt(quat.dot(quat))  # (np.linalg.norm's own arithmetic, without its overhead)
    return -quat if quat[3] < 0 else quat


def make_transform(rot: ArrayLike, pos: ArrayLike) -> FloatArray:
    """Homogeneous transform (4, 4) from a rotation (3, 3) and a translation (3,) in m."""
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def invert_transform(t: ArrayLike) -> FloatArray:
    """Inverse of a rigid transform (4, 4), using the transpose of its rotation."""
    t = np.asarray(t, dtype=float)
    rt = t[:3, :3].T
    return make_transform(rt, -rt @ t[:3, 3])


def pose_to_matrix(pose: ArrayLike) -> FloatArray:
    """Transform (4, 4) of a pose (7,) ``[x, y, z, qx, qy, qz, qw]`` (m, quaternion).

    Raises ValueError for a wrong length, NaN/Inf, or a quaternion of zero norm or a norm further than
    ``QUAT_NORM_TOLERANCE`` from 1; a nearly unit quaternion is normalised.
    """
    p = _finite_array(pose, (7,), "pose")
    return make_transform(quat_to_matrix(p[3:]), p[:3])


def matrix_to_pose(t: ArrayLike) -> FloatArray:
    """Pose (7,) ``[x, y, z, qx, qy, qz, qw]`` of a transform (4, 4); ``qw >= 0``."""
    t = _finite_array(t, (4, 4), "transform")
    return np.concatenate([t[:3, 3], matrix_to_quat(t[:3, :3])])


POSE_GRID = 2.0**-26  # m and rotation-matrix entries: poses are taken to this grid (``canonical_pose``)


def canonical_pose(t: ArrayLike) -> FloatArray:
    """The rigid transform t (4, 4) taken to a fixed grid: its position and the entries of its first two
    rotation columns rounded to POSE_GRID (1.5e-8 m), the rotation made orthonormal again (Gram-Schmidt). The
    same pose computed two ways (in the base frame, or in the camera's and moved into the base frame) differs
    by round-off, and the planner's search, like any nonconvex one, can turn 1e-16 into another motion; taken
    to the grid both are the same numbers (but where an entry lies within round-off of a grid boundary: about
    one pose in 10^8), at most 4e-8 m and 1e-7 rad from the pose given."""
    m = np.asarray(t, dtype=float)
    x = np.round(m[:3, 0] / POSE_GRID) * POSE_GRID
    y = np.round(m[:3, 1] / POSE_GRID) * POSE_GRID
    x = x / np.linalg.norm(x)
    y = y - (y @ x) * x
    y = y / np.linalg.norm(y)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2] = x, y, np.cross(x, y)
    out[:3, 3] = np.round(m[:3, 3] / POSE_GRID) * POSE_GRID
    return out


def rot_x(angle: float) -> FloatArray:
    """Rotation (3, 3) by ``angle`` rad about x."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation (3, 3) by ``angle`` rad about y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation (3, 3) by ``angle`` rad about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix (3, 3) of v (3,): ``skew(v) @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_angle_between(r1: ArrayLike, r2: ArrayLike) -> float:
    """Angle (rad, in [0, π]) of the rotation taking r1 (3, 3) to r2 (3, 3).

    Uses ``atan2(|sin|, cos)`` of the relative rotation, accurate near 0 and near π alike.
    """
    rel = np.asarray(r1, dtype=float).T @ np.asarray(r2, dtype=float)
    cos = (np.trace(rel) - 1.0) / 2.0
    sin = 0.5 * np.linalg.norm([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    return math.atan2(sin, cos)


def rotation_log(rot: ArrayLike) -> FloatArray:
    """Rotation vector (3,) (axis × angle, rad) of a rotation (3, 3), the inverse of Rodrigues' formula."""
    quat = matrix_to_quat(rot)
    vec = quat[:3]
    vec_norm = math.sqrt(vec.dot(vec))
    if vec_norm < 1e-300:
        return np.zeros(3)
    angle = 2.0 * math.atan2(vec_norm, quat[3])
    return quat[:3] * (angle / vec_norm)


def transform_points(t: ArrayLike, pts: ArrayLike) -> FloatArray:
    """Apply a transform (4, 4) to points (N, 3) in m; returns (N, 3)."""
    t = np.asarray(t, dtype=float)
    p = np.asarray(pts, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p @ t[:3, :3].T + t[:3, 3]
