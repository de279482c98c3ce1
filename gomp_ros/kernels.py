"""Compiled inner loops of the planner (numba): the obstacle model's required heights and box distances, the
batched point kinematics, the end-point pairs' 2pi-equivalents. The same arithmetic as the numpy they
replaced, point by point, without numpy's per-call cost on the planner's small arrays (a linearization
evaluates a few hundred points at a time, where each numpy call costs more than its work).

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(inline="always")
def _map_value(own: np.ndarray, shared: np.ndarray, has_shared: bool, p: int, iy: int, ix: int,
               w0: int, w1: int) -> float:
    """Point p's map value at cell (iy, ix): its own patch ``own`` (P, wy, wx), whose cell (0, 0) is the
    map's (w0, w1), where that covers the cell, else ``shared`` (ny, nx); without shared maps own is the
    whole map."""
    if not has_shared:
        return own[p, iy, ix]
    wy, wx = own.shape[1], own.shape[2]
    jy, jx = iy - w0, ix - w1
    if 0 <= jy < wy and 0 <= jx < wx:
        return own[p, jy, jx]
    return shared[iy, ix]


@numba.njit(cache=True, nogil=True)
def required_heights(pos: np.ndarray, ox: float, oy: float, cell: float, req: np.ndarray, guide: np.ndarray,
                     shared_req: np.ndarray, shared_guide: np.ndarray, has_shared: bool, w0: int, w1: int,
                     off_map: float, max_slope: float, r_out: np.ndarray, g_out: np.ndarray) -> None:
    """``ObstacleModel.required`` for points pos (M, P, 3): writes r_out (M, P) and g_out (M, P, 2).

    Each point takes the value of its own nearest cell of ``req`` and the bilinear gradient of ``guide``
    around it, capped at ``max_slope`` (the grid: origin (ox, oy), ``cell`` m); off the map, ``off_map`` and
    no slope."""
    if has_shared:
        ny, nx = shared_req.shape
    else:
        ny, nx = req.shape[1], req.shape[2]
    x_top, y_top = nx - 1.000001, ny - 1.000001
    for m in range(pos.shape[0]):
        for p in range(pos.shape[1]):
            fx_raw = (pos[m, p, 0] - ox) / cell
            fy_raw = (pos[m, p, 1] - oy) / cell
            fx = min(max(fx_raw, 0.0), x_top)
            fy = min(max(fy_raw, 0.0), y_top)
            ix, iy = int(math.floor(fx)), int(math.floor(fy))
            tx, ty = fx - ix, fy - iy
            r = _map_value(req, shared_req, has_shared, p, int(np.rint(fy)), int(np.rint(fx)), w0, w1)
            z00 = _map_value(guide, shared_guide, has_shared, p, iy, ix, w0, w1)
            z01 = _map_value(guide, shared_guide, has_shared, p, iy, ix + 1, w0, w1)
            z10 = _map_value(guide, shared_guide, has_shared, p, iy + 1, ix, w0, w1)
            z11 = _map_value(guide, shared_guide, has_shared, p, iy + 1, ix + 1, w0, w1)
            gx = ((1 - ty) * (z01 - z00) + ty * (z11 - z10)) / cell
            gy = ((1 - tx) * (z10 - z00) + tx * (z11 - z01)) / cell
            if 0 <= fx_raw <= nx - 1 and 0 <= fy_raw <= ny - 1:
                cap = min(1.0, max_slope / max(math.sqrt(gx * gx + gy * gy), 1e-12))
                r_out[m, p] = r
            else:
                cap = 0.0
                r_out[m, p] = off_map
            g_out[m, p, 0] = gx * cap
            g_out[m, p, 1] = gy * cap


@numba.njit(cache=True, nogil=True)
def box_distances(pos: np.ndarray, boxes: np.ndarray, near: float, sd_out: np.ndarray, n_out: np.ndarray) -> None:
    """``ObstacleModel.box_distance`` for points pos (N, 3) and boxes (K >= 1, 6) (centre, size): writes the
    signed distance to the nearest box sd_out (N,) and its outward normal n_out (N, 3).

    A point ``near`` m or more from the boxes' bounding box gets the distance to that bounding box (a lower
    bound); the others the nearest box's (the first of equally near ones): outside, the norm of the per-axis
    distances beyond its faces; inside, the largest of them (negative), its normal that of that face."""
    lo, hi = np.empty(3), np.empty(3)
    for a in range(3):
        lo[a] = boxes[0, a] - boxes[0, 3 + a] / 2
        hi[a] = boxes[0, a] + boxes[0, 3 + a] / 2
        for k in range(1, boxes.shape[0]):
            lo[a] = min(lo[a], boxes[k, a] - boxes[k, 3 + a] / 2)
            hi[a] = max(hi[a], boxes[k, a] + boxes[k, 3 + a] / 2)
    gap, rel, d, best_rel, best_d = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(pos.shape[0]):
        for a in range(3):
            gap[a] = max(max(lo[a] - pos[i, a], pos[i, a] - hi[a]), 0.0)
        sd = math.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])
        if sd >= near:
            scale = max(sd, 1e-12)
            sd_out[i] = sd
            for a in range(3):
                n_out[i, a] = (-1.0 if pos[i, a] < lo[a] else 1.0) * gap[a] / scale
            continue
        best = np.inf
        for k in range(boxes.shape[0]):
            for a in range(3):
                rel[a] = pos[i, a] - boxes[k, a]
                d[a] = abs(rel[a]) - boxes[k, 3 + a] / 2
            o0, o1, o2 = max(d[0], 0.0), max(d[1], 0.0), max(d[2], 0.0)
            norm_out = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
            s = norm_out if norm_out > 0 else max(max(d[0], d[1]), d[2])
            if k == 0 or s < best:
                best = s
                best_rel[:] = rel
                best_d[:] = d
        sd_out[i] = best
        if best > 0:
            o0, o1, o2 = max(best_d[0], 0.0), max(best_d[1], 0.0), max(best_d[2], 0.0)
            scale = max(math.sqrt(o0 * o0 + o1 * o1 + o2 * o2), 1e-12)
            n_out[i, 0] = (1.0 if best_rel[0] >= 0 else -1.0) * o0 / scale
            n_out[i, 1] = (1.0 if best_rel[1] >= 0 else -1.0) * o1 / scale
            n_out[i, 2] = (1.0 if best_rel[2] >= 0 else -1.0) * o2 / scale
        else:
            face = 0 if best_d[0] >= best_d[1] and best_d[0] >= best_d[2] else (1 if best_d[1] >= best_d[2] else 2)
            for a in range(3):
                n_out[i, a] = (1.0 if best_rel[a] >= 0 else -1.0) if a == face else 0.0


@numba.njit(inline="always")
def _link(coeffs: np.ndarray, i: int, theta: float, out: np.ndarray) -> None:
    """out (4, 4) = the DH link matrix (or its inverse) of joint i at theta from ``ik._link_coeffs``."""
    c, s = math.cos(theta), math.sin(theta)
    for e in range(16):
        out[e // 4, e % 4] = coeffs[i, 0, e] + c * coeffs[i, 1, e] + s * coeffs[i, 2, e]


@numba.njit(inline="always")
def _matmul4(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out (4, 4) = a @ b, the sum over k in order (numpy's own order for small matrices); out not a or b."""
    for i in range(4):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] + a[i, 3] * b[3, j]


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
            angle = q[m, col[k]]
            s, c = math.sin(angle), 1.0 - math.cos(angle)
            for i in range(4):
                for j in range(4):
                    local[i, j] = coeffs[k, 0, 4 * i + j] + s * coeffs[k, 1, 4 * i + j] + c * coeffs[k, 2, 4 * i + j]
            if parent[k] < 0:
                frames[k] = local
            else:
                _matmul4(frames[parent[k]], local, frames[k])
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
def nearest_equivalents(q: np.ndarray, ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
                        out: np.ndarray) -> None:
    """``planner._nearest_equivalent`` for every pair: out[s, g] (S, G, n) is, per joint, the 2pi-equivalent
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
