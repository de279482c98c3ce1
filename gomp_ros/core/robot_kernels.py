"""Compiled loops of the robot's kinematics (numba): a chain's joint frames and its body points' positions
at many configurations at once (``robot.RobotModel``), and the 4x4 products the other kernels build on.

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(inline="always")
def _link(coeffs: np.ndarray, i: int, theta: float, out: np.ndarray) -> None:
    """out (4, 4) = the DH link matrix (or its inverse) of joint i at theta from ``ik._link_coeffs``."""
    c, s = math.cos(theta), math.sin(theta)
    for e in range(16):
        out[e // 4, e % 4] = coeffs[i, 0, e] + c * coeffs[i, 1, e] + s * coeffs[i, 2, e]


@numba.njit(inline="always")
def _joint_local(coeffs: np.ndarray, k: int, angle: float, out: np.ndarray) -> None:
    """out (4, 4) = chain joint k's frame in its parent's at ``angle`` (Rodrigues coefficients coeffs (J, 3, 16):
    constant, sin and 1 - cos parts, as ``robot._Chain`` has them)."""
    s, c = math.sin(angle), 1.0 - math.cos(angle)
    for i in range(4):
        for j in range(4):
            out[i, j] = coeffs[k, 0, 4 * i + j] + s * coeffs[k, 1, 4 * i + j] + c * coeffs[k, 2, 4 * i + j]


@numba.njit(inline="always")
def _matmul4(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out (4, 4) = a @ b, the sum over k in order (numpy's own order for small matrices); out not a or b."""
    for i in range(4):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] + a[i, 3] * b[3, j]


@numba.njit(inline="always")
def _chain_frame(coeffs: np.ndarray, parent: np.ndarray, k: int, angle: float, local: np.ndarray,
                 frames: np.ndarray) -> None:
    """frames[k] (4, 4) = chain joint k's frame in the base's at ``angle``, its parent's already in
    frames[parent[k]] (``local`` (4, 4) scratch)."""
    _joint_local(coeffs, k, angle, local)
    if parent[k] < 0:
        frames[k] = local
    else:
        _matmul4(frames[parent[k]], local, frames[k])


@numba.njit(cache=True, nogil=True)
def point_kinematics(q: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray, vectors: np.ndarray,
                     joint: np.ndarray, column: np.ndarray, support: np.ndarray, user_to_chain: np.ndarray,
                     pos_out: np.ndarray, jac_out: np.ndarray, jacobians: bool) -> None:
    """``RobotModel.point_positions`` / ``points_and_jacobians`` for configurations q (M, n): writes pos_out
    (M, P, 3) and, when ``jacobians``, jac_out (M, P, 3, n).

    The chain's data as in ``robot._Chain`` (chain joint k: q column col[k], parent, Rodrigues coefficients
    coeffs (J, 3, 16), support (J, n)); the points' as in ``robot._PointSpec`` (vectors (J, 4, K): column 0
    the joint axis, column 1 its origin, then the points; point p is column column[p] of joint joint[p]).
    A point's Jacobian column for q column j is a_j x (p - o_j) where q column j moves it, else 0."""
    n_j, n = coeffs.shape[0], q.shape[1]
    frames = np.empty((n_j, 4, 4))
    local = np.empty((4, 4))
    axes, origins = np.empty((n_j, 3)), np.empty((n_j, 3))
    for m in range(q.shape[0]):
        for k in range(n_j):
            _chain_frame(coeffs, parent, k, q[m, col[k]], local, frames)
            if jacobians:
                for i in range(3):
                    axes[k, i] = (frames[k, i, 0] * vectors[k, 0, 0] + frames[k, i, 1] * vectors[k, 1, 0]
                                  + frames[k, i, 2] * vectors[k, 2, 0])
                    origins[k, i] = frames[k, i, 3]
        for p in range(joint.shape[0]):
            k, v = joint[p], column[p]
            for i in range(3):
                pos_out[m, p, i] = (frames[k, i, 0] * vectors[k, 0, v] + frames[k, i, 1] * vectors[k, 1, v]
                                    + frames[k, i, 2] * vectors[k, 2, v] + frames[k, i, 3] * vectors[k, 3, v])
            if not jacobians:
                continue
            for j in range(n):
                if not support[k, j]:
                    jac_out[m, p, 0, j] = jac_out[m, p, 1, j] = jac_out[m, p, 2, j] = 0.0
                    continue
                kc = user_to_chain[j]
                a0, a1, a2 = axes[kc, 0], axes[kc, 1], axes[kc, 2]
                d0 = pos_out[m, p, 0] - origins[kc, 0]
                d1 = pos_out[m, p, 1] - origins[kc, 1]
                d2 = pos_out[m, p, 2] - origins[kc, 2]
                jac_out[m, p, 0, j] = a1 * d2 - a2 * d1
                jac_out[m, p, 1, j] = a2 * d0 - a0 * d2
                jac_out[m, p, 2, j] = a0 * d1 - a1 * d0


@numba.njit(cache=True, nogil=True)
def joint_frames(q: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray, out: np.ndarray) -> None:
    """``RobotModel._joint_transforms`` compiled: the chain's joint frames out (J, M, 4, 4) in the base frame
    at configurations q (M, n) (chain joint k: q column col[k], its parent, Rodrigues coefficients coeffs
    (J, 3, 16))."""
    n_j = coeffs.shape[0]
    local = np.empty((4, 4))
    for m in range(q.shape[0]):
        for k in range(n_j):
            _joint_local(coeffs, k, q[m, col[k]], local)
            if parent[k] < 0:
                out[k, m] = local
            else:
                _matmul4(out[parent[k], m], local, out[k, m])
