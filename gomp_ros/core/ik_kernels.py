"""Compiled loops of the UR kinematics (numba): a calibrated chain's refinement of the analytic branches.

``refine`` takes branches solved on a chain's nominal DH model and moves each by damped Newton steps on the
exact chain (its joint frames as ``robot._Chain`` has them) until its tool0 pose is the target's; the same
arithmetic ``ik.URKinematics`` would do in numpy, without numpy's per-call cost on one branch at a time.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gomp_ros.core.kernels import _joint_local, _matmul4


@numba.njit(inline="always")
def _tool_and_jacobian(q: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray, axis: np.ndarray,
                       tool_joint: int, placement: np.ndarray, frames: np.ndarray, local: np.ndarray,
                       tool: np.ndarray, jac: np.ndarray) -> None:
    """tool (4, 4): the tool frame at q (n,); jac (6, n): its Jacobian (linear rows first, base axes)."""
    for k in range(coeffs.shape[0]):
        _joint_local(coeffs, k, q[col[k]], local)
        if parent[k] < 0:
            frames[k] = local
        else:
            _matmul4(frames[parent[k]], local, frames[k])
    _matmul4(frames[tool_joint], placement, tool)
    jac[:, :] = 0.0
    k = tool_joint
    while k >= 0:
        f = frames[k]
        wx = f[0, 0] * axis[k, 0] + f[0, 1] * axis[k, 1] + f[0, 2] * axis[k, 2]
        wy = f[1, 0] * axis[k, 0] + f[1, 1] * axis[k, 1] + f[1, 2] * axis[k, 2]
        wz = f[2, 0] * axis[k, 0] + f[2, 1] * axis[k, 1] + f[2, 2] * axis[k, 2]
        rx, ry, rz = tool[0, 3] - f[0, 3], tool[1, 3] - f[1, 3], tool[2, 3] - f[2, 3]
        c = col[k]
        jac[0, c] = wy * rz - wz * ry
        jac[1, c] = wz * rx - wx * rz
        jac[2, c] = wx * ry - wy * rx
        jac[3, c], jac[4, c], jac[5, c] = wx, wy, wz
        k = parent[k]


@numba.njit(inline="always")
def _pose_error(target: np.ndarray, tool: np.ndarray, err: np.ndarray) -> float:
    """err (6,): position error, then the rotation error's axis times its sine (R_target R^T's skew part);
    returns the largest entry's size."""
    for i in range(3):
        err[i] = target[i, 3] - tool[i, 3]
    r = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            r[i, j] = target[i, 0] * tool[j, 0] + target[i, 1] * tool[j, 1] + target[i, 2] * tool[j, 2]
    err[3] = 0.5 * (r[2, 1] - r[1, 2])
    err[4] = 0.5 * (r[0, 2] - r[2, 0])
    err[5] = 0.5 * (r[1, 0] - r[0, 1])
    worst = 0.0
    for i in range(6):
        worst = max(worst, abs(err[i]))
    return worst


@numba.njit(inline="always")
def _solve(a: np.ndarray, b: np.ndarray) -> bool:
    """b = a^-1 b for a (m, m), Gaussian elimination with partial pivoting, in place; False if singular."""
    m = a.shape[0]
    for c in range(m):
        p = c
        for r in range(c + 1, m):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if a[p, c] == 0.0 or not math.isfinite(a[p, c]):
            return False
        if p != c:
            for j in range(m):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, m):
            f = a[r, c] / a[c, c]
            for j in range(c, m):
                a[r, j] -= f * a[c, j]
            b[r] -= f * b[c]
    for c in range(m - 1, -1, -1):
        s = b[c]
        for j in range(c + 1, m):
            s -= a[c, j] * b[j]
        b[c] = s / a[c, c]
    return True


@numba.njit(cache=True, nogil=True)
def refine(q: np.ndarray, target: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray,
           axis: np.ndarray, tool_joint: int, placement: np.ndarray, iterations: int, tolerance: float,
           damping: float, max_step: float, ok: np.ndarray) -> None:
    """Branches q (N, n) rad towards tool poses target (N, 4, 4), in place: damped Newton steps
    dq = J^T (J J^T + damping I)^-1 e until the pose error is below tolerance / 100 or ``iterations`` steps;
    ok (N,): the final pose within ``tolerance`` (m, and rad by the rotation's angle), the branch moved no
    more than ``max_step`` rad in any joint, every value finite. q comes back wrapped to [-pi, pi)."""
    n = q.shape[1]
    frames = np.empty((coeffs.shape[0], 4, 4))
    local, tool = np.empty((4, 4)), np.empty((4, 4))
    jac, jjt = np.empty((6, n)), np.empty((6, 6))
    err, start = np.empty(6), np.empty(n)
    two_pi = 2.0 * math.pi
    for b in range(q.shape[0]):
        for j in range(n):
            start[j] = q[b, j]
        good = True
        for _ in range(iterations):
            _tool_and_jacobian(q[b], col, parent, coeffs, axis, tool_joint, placement, frames, local, tool, jac)
            if _pose_error(target[b], tool, err) <= 0.01 * tolerance:
                break
            for i in range(6):
                for k in range(6):
                    s = 0.0
                    for j in range(n):
                        s += jac[i, j] * jac[k, j]
                    jjt[i, k] = s + (damping if i == k else 0.0)
            if not _solve(jjt, err):
                good = False
                break
            for j in range(n):
                s = 0.0
                for i in range(6):
                    s += jac[i, j] * err[i]
                q[b, j] += s
        _tool_and_jacobian(q[b], col, parent, coeffs, axis, tool_joint, placement, frames, local, tool, jac)
        _pose_error(target[b], tool, err)
        pos = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        sine = math.sqrt(err[3] ** 2 + err[4] ** 2 + err[5] ** 2)
        trace = 0.0
        for i in range(3):
            trace += target[b, i, 0] * tool[i, 0] + target[b, i, 1] * tool[i, 1] + target[b, i, 2] * tool[i, 2]
        angle = math.atan2(sine, 0.5 * (trace - 1.0))
        moved = 0.0
        for j in range(n):
            if not math.isfinite(q[b, j]):
                good = False
            moved = max(moved, abs(q[b, j] - start[j]))
            q[b, j] = (q[b, j] + math.pi) % two_pi - math.pi
        ok[b] = good and pos <= tolerance and angle <= tolerance and moved <= max_step
