"""Compiled loops of the UR kinematics (numba): the analytic branches (``ur_ik``), a calibrated chain's
refinement of them, the 2pi-equivalents of joint values nearest a reference within the limits, and the branches
along a path of poses each nearest the next (``nearest_chain``).

``refine`` takes branches solved on a chain's nominal DH model and moves each by damped Newton steps on the
exact chain (its joint frames as ``robot._Chain`` has them) until its tool0 pose is the target's; the same
arithmetic ``ik.URKinematics`` would do in numpy, without numpy's per-call cost on one branch at a time.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gomp_ros.core.robot_kernels import _chain_frame, _link, _matmul4


@numba.njit(inline="always")
def _tool_and_jacobian(q: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray, axis: np.ndarray,
                       tool_joint: int, placement: np.ndarray, frames: np.ndarray, local: np.ndarray,
                       tool: np.ndarray, jac: np.ndarray) -> None:
    """tool (4, 4): the tool frame at q (n,); jac (6, n): its Jacobian (linear rows first, base axes)."""
    for k in range(coeffs.shape[0]):
        _chain_frame(coeffs, parent, k, q[col[k]], local, frames)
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


@numba.njit(cache=True, nogil=True)
def nearest_equivalents(q: np.ndarray, ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
                        out: np.ndarray) -> None:
    """``endpoints.nearest_equivalent`` for every pair: out[s, g] (S, G, n) is, per joint, the 2pi-equivalent
    of q[g] (G, n) nearest ref[s] (S, n) within [q_min, q_max] (1e-9 of slack, clipped to them), else the
    first of it plus -2pi, 2pi, -4pi, 4pi that is, else NaN."""
    two_pi = 2 * math.pi
    for s in range(ref.shape[0]):
        for g in range(q.shape[0]):
            for j in range(q.shape[1]):
                base = ref[s, j] + np.mod(q[g, j] - ref[s, j] + math.pi, two_pi) - math.pi
                value = np.nan
                for k in (0.0, -1.0, 1.0, -2.0, 2.0):
                    c = base + k * two_pi if k != 0.0 else base
                    if c >= q_min[j] - 1e-9 and c <= q_max[j] + 1e-9:
                        value = min(max(c, q_min[j]), q_max[j])
                        break
                out[s, g, j] = value


@numba.njit(cache=True, nogil=True)
def nearest_chain(branches: np.ndarray, ok: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, jump: float,
                  out: np.ndarray) -> tuple[int, bool]:
    """Along a path of poses whose IK branches are branches (K, B, n), ok (K, B), from its end back: out[k]
    (K, n; out[K - 1] given) the branch of pose k (its 2pi-equivalent within [q_min, q_max] by 1e-9, clipped to
    them) nearest out[k + 1] (the largest joint change; the first of equals). Returns (-1, False) when every pose
    has one no more than ``jump`` rad from the next, else the first k (from the end) that has not and whether it
    has one at all within the limits."""
    two_pi = 2 * math.pi
    n = out.shape[1]
    near = np.empty(n)
    for k in range(out.shape[0] - 2, -1, -1):
        best, best_jump = -1, np.inf
        for b in range(branches.shape[1]):
            if not ok[k, b]:
                continue
            worst, inside = 0.0, True
            for j in range(n):
                d = np.mod(branches[k, b, j] - out[k + 1, j] + math.pi, two_pi) - math.pi
                c = out[k + 1, j] + d
                if c < q_min[j] - 1e-9 or c > q_max[j] + 1e-9:
                    inside = False
                    break
                worst = max(worst, abs(d))
            if inside and worst < best_jump:
                best, best_jump = b, worst
        if best < 0 or best_jump > jump:
            return k, best >= 0
        for j in range(n):
            d = np.mod(branches[k, best, j] - out[k + 1, j] + math.pi, two_pi) - math.pi
            near[j] = min(max(out[k + 1, j] + d, q_min[j]), q_max[j])
        out[k] = near
    return -1, False


@numba.njit(cache=True, nogil=True)
def ur_ik(t: np.ndarray, d4: float, d6: float, a2: float, a3: float, fwd: np.ndarray, inv: np.ndarray,
          q6_ref: float, singular_eps: float, cos_tol: float, ik_tol: float, q_out: np.ndarray,
          ok_out: np.ndarray) -> None:
    """``ik.dh_ik_many``, pose by pose: the 8 analytic branches q_out (M, 8, 6) of DH flange poses t
    (M, 4, 4) and which are solutions ok_out (M, 8) (shoulder, then wrist, then elbow choice; every branch
    checked by forward kinematics to ``ik_tol``). fwd, inv: ``ik._link_coeffs``."""
    two_pi = 2.0 * math.pi
    a1i, a5i, a6i, m1, m2 = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    t14, link, fk = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    q = np.empty(6)
    for m in range(t.shape[0]):
        px6, py6 = t[m, 0, 3], t[m, 1, 3]
        p05x, p05y = px6 - d6 * t[m, 0, 2], py6 - d6 * t[m, 1, 2]
        radius = math.hypot(p05x, p05y)
        reach = radius >= 1e-12 and abs(d4) <= radius * (1.0 + cos_tol)
        beta = math.asin(min(1.0, d4 / (radius if reach else 1.0)))
        phi = math.atan2(p05y, p05x)
        for a in range(2):
            q1 = phi + beta if a == 0 else phi + math.pi - beta
            ok1 = reach if a == 0 else reach and beta != math.pi / 2
            s1, c1 = math.sin(q1), math.cos(q1)
            c5 = (px6 * s1 - py6 * c1 - d4) / d6
            vx = t[m, 0, 0] * s1 - t[m, 1, 0] * c1
            vy = t[m, 0, 1] * s1 - t[m, 1, 1] * c1
            s5 = math.hypot(vx, vy)
            singular = s5 < singular_eps
            q5_abs = (math.pi if c5 < 0.0 else 0.0) if singular else math.atan2(s5, c5)
            ok15 = ok1 and abs(c5) <= 1.0 + cos_tol
            _link(inv, 0, q1, a1i)
            _matmul4(a1i, t[m], m1)
            for b in range(2):
                q5 = q5_abs if b == 0 else -q5_abs
                ok5 = ok15 if b == 0 else ok15 and not singular
                sign = math.copysign(1.0, math.sin(q5))
                q6 = q6_ref if singular else math.atan2(-vy * sign, vx * sign)
                _link(inv, 5, q6, a6i)
                _link(inv, 4, q5, a5i)
                _matmul4(m1, a6i, m2)
                _matmul4(m2, a5i, t14)
                px, py = t14[0, 3], t14[1, 3]
                c3 = (px * px + py * py - a2 ** 2 - a3 ** 2) / (2.0 * a2 * a3)
                q3_abs = math.acos(min(max(c3, -1.0), 1.0))
                ok3 = ok5 and abs(c3) <= 1.0 + cos_tol
                coincide = q3_abs == 0.0 or q3_abs == math.pi
                for e in range(2):
                    k = 4 * a + 2 * b + e
                    q3 = q3_abs if e == 0 else -q3_abs
                    ok = ok3 if e == 0 else ok3 and not coincide
                    q2 = math.atan2(py, px) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                    q[0], q[1], q[2] = q1, q2, q3
                    q[3] = math.atan2(t14[1, 0], t14[0, 0]) - q2 - q3
                    q[4], q[5] = q5, q6
                    for j in range(6):
                        q[j] = (q[j] + math.pi) % two_pi - math.pi
                        q_out[m, k, j] = q[j]
                    # forward kinematics of the branch: A_0 ... A_5
                    _link(fwd, 0, q[0], fk)
                    for j in range(1, 6):
                        _link(fwd, j, q[j], link)
                        _matmul4(fk, link, m2)
                        fk[:, :] = m2
                    within = True  # (a NaN anywhere fails it)
                    for e2 in range(16):
                        within = within and abs(fk[e2 // 4, e2 % 4] - t[m, e2 // 4, e2 % 4]) <= ik_tol
                    ok_out[m, k] = ok and within
