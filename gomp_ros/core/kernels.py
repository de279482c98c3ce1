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
                     levels: np.ndarray, shared_req: np.ndarray, shared_guide: np.ndarray, has_shared: bool, w0: int,
                     w1: int, off_map: float, max_slope: float, r_out: np.ndarray, g_out: np.ndarray) -> None:
    """``ObstacleModel.required`` for points pos (M, P, 3): writes r_out (M, P) and g_out (M, P, 2).

    Each point p takes the value of its nearest cell of ``req[levels[p]]`` and the bilinear gradient of
    ``guide[levels[p]]`` around it, capped at ``max_slope`` (the grid: origin (ox, oy), ``cell`` m); off the
    map, ``off_map`` and no slope."""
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
            lv = levels[p]
            r = _map_value(req, shared_req, has_shared, lv, int(np.rint(fy)), int(np.rint(fx)), w0, w1)
            z00 = _map_value(guide, shared_guide, has_shared, lv, iy, ix, w0, w1)
            z01 = _map_value(guide, shared_guide, has_shared, lv, iy, ix + 1, w0, w1)
            z10 = _map_value(guide, shared_guide, has_shared, lv, iy + 1, ix, w0, w1)
            z11 = _map_value(guide, shared_guide, has_shared, lv, iy + 1, ix + 1, w0, w1)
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


@numba.njit(inline="always")
def _bounds(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box (lo (3,), hi (3,)) of boxes (K >= 1, 6) (centre, size)."""
    lo, hi = np.empty(3), np.empty(3)
    for a in range(3):
        lo[a] = boxes[0, a] - boxes[0, 3 + a] / 2
        hi[a] = boxes[0, a] + boxes[0, 3 + a] / 2
        for k in range(1, boxes.shape[0]):
            lo[a] = min(lo[a], boxes[k, a] - boxes[k, 3 + a] / 2)
            hi[a] = max(hi[a], boxes[k, a] + boxes[k, 3 + a] / 2)
    return lo, hi


@numba.njit(inline="always")
def _nearest_box(px: float, py: float, pz: float, boxes: np.ndarray, lo: np.ndarray, hi: np.ndarray, near: float,
                 n_out: np.ndarray) -> float:
    """Signed distance of point (px, py, pz) to the nearest of boxes (K >= 1, 6), its outward normal in n_out
    (3,). A point ``near`` m or more from the boxes' bounding box (lo, hi) gets the distance to that bounding
    box (a lower bound); the others the nearest box's (the first of equally near ones): outside, the norm of
    the per-axis distances beyond its faces; inside, the largest of them (negative), its normal that of that
    face."""
    p = (px, py, pz)
    g0 = max(max(lo[0] - px, px - hi[0]), 0.0)
    g1 = max(max(lo[1] - py, py - hi[1]), 0.0)
    g2 = max(max(lo[2] - pz, pz - hi[2]), 0.0)
    sd = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if sd >= near:
        scale = max(sd, 1e-12)
        n_out[0] = (-1.0 if px < lo[0] else 1.0) * g0 / scale
        n_out[1] = (-1.0 if py < lo[1] else 1.0) * g1 / scale
        n_out[2] = (-1.0 if pz < lo[2] else 1.0) * g2 / scale
        return sd
    best = np.inf
    br0 = br1 = br2 = bd0 = bd1 = bd2 = 0.0
    for k in range(boxes.shape[0]):
        r0, r1, r2 = p[0] - boxes[k, 0], p[1] - boxes[k, 1], p[2] - boxes[k, 2]
        d0, d1, d2 = abs(r0) - boxes[k, 3] / 2, abs(r1) - boxes[k, 4] / 2, abs(r2) - boxes[k, 5] / 2
        o0, o1, o2 = max(d0, 0.0), max(d1, 0.0), max(d2, 0.0)
        norm_out = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        s = norm_out if norm_out > 0 else max(max(d0, d1), d2)
        if k == 0 or s < best:
            best = s
            br0, br1, br2, bd0, bd1, bd2 = r0, r1, r2, d0, d1, d2
    if best > 0:
        o0, o1, o2 = max(bd0, 0.0), max(bd1, 0.0), max(bd2, 0.0)
        scale = max(math.sqrt(o0 * o0 + o1 * o1 + o2 * o2), 1e-12)
        n_out[0] = (1.0 if br0 >= 0 else -1.0) * o0 / scale
        n_out[1] = (1.0 if br1 >= 0 else -1.0) * o1 / scale
        n_out[2] = (1.0 if br2 >= 0 else -1.0) * o2 / scale
    else:
        face = 0 if bd0 >= bd1 and bd0 >= bd2 else (1 if bd1 >= bd2 else 2)
        n_out[0] = ((1.0 if br0 >= 0 else -1.0) if face == 0 else 0.0)
        n_out[1] = ((1.0 if br1 >= 0 else -1.0) if face == 1 else 0.0)
        n_out[2] = ((1.0 if br2 >= 0 else -1.0) if face == 2 else 0.0)
    return best


@numba.njit(cache=True, nogil=True)
def box_distances(pos: np.ndarray, boxes: np.ndarray, near: float, sd_out: np.ndarray, n_out: np.ndarray) -> None:
    """``ObstacleModel.box_distance`` for points pos (N, 3) and boxes (K >= 1, 6) (centre, size): writes the
    signed distance to the nearest box sd_out (N,) and its outward normal n_out (N, 3) (``_nearest_box``)."""
    lo, hi = _bounds(boxes)
    for i in range(pos.shape[0]):
        sd_out[i] = _nearest_box(pos[i, 0], pos[i, 1], pos[i, 2], boxes, lo, hi, near, n_out[i])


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
            _joint_local(coeffs, k, q[m, col[k]], local)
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


@numba.njit(inline="always")
def _block_top(x: float, y: float, reach: float, ox: float, oy: float, cell: float, ny: int, nx: int,
               tops: np.ndarray, block: int, floor_z: float) -> float:
    """An upper bound on the cells within ``reach`` m of (x, y) (the floor when none is on the map): level k of
    ``obstacles.block_tops`` at the block of (x, y) (clamped to the map: its neighbourhood then holds every map
    block the point's would), k blocks being at least reach and a cell; the blocks' own maxima over the square
    around the point when reach is beyond the levels."""
    levels, by, bx = tops.shape
    jx = int(math.floor((x - ox) / cell + 0.5))
    jy = int(math.floor((y - oy) / cell + 0.5))
    k = int(math.ceil((reach + cell) / (block * cell)))
    if k < levels:
        kx, ky = jx // block, jy // block  # (floor division, also for negative indices)
        if kx < -k or kx > bx - 1 + k or ky < -k or ky > by - 1 + k:
            return floor_z
        return max(floor_z, tops[k, min(max(ky, 0), by - 1), min(max(kx, 0), bx - 1)])
    ix0 = max(int(math.floor((x - reach - ox) / cell + 0.5)), 0)
    ix1 = min(int(math.floor((x + reach - ox) / cell + 0.5)), nx - 1)
    iy0 = max(int(math.floor((y - reach - oy) / cell + 0.5)), 0)
    iy1 = min(int(math.floor((y + reach - oy) / cell + 0.5)), ny - 1)
    top = floor_z
    if ix0 > ix1 or iy0 > iy1:
        return top
    for b_y in range(iy0 // block, iy1 // block + 1):
        for b_x in range(ix0 // block, ix1 // block + 1):
            top = max(top, tops[0, b_y, b_x])
    return top


@numba.njit(inline="always")
def _field(x: float, y: float, own: np.ndarray, shared: np.ndarray, has_shared: bool, w0: int, w1: int, ox: float,
           oy: float, cell: float, ny: int, nx: int, off_map: float) -> float:
    """A field on the map's grid (its own patch ``own`` (1, wy, wx) from cell (w0, w1), ``shared`` (ny, nx)
    elsewhere; ``_map_value``) at the nearest cell of (x, y), off the map ``off_map``."""
    ix, iy = int(np.rint((x - ox) / cell)), int(np.rint((y - oy) / cell))
    if not (0 <= ix < nx and 0 <= iy < ny):
        return off_map
    return _map_value(own, shared, has_shared, 0, iy, ix, w0, w1)


@numba.njit(inline="always")
def _column_depth(x: float, y: float, pz: float, reach: float, z: np.ndarray, ox: float, oy: float, cell: float,
                  floor_z: float, c_out: np.ndarray) -> float:
    """How far (m) a ball of radius ``reach`` centred at (x, y, pz) is inside the height map's cells taken as
    columns (each cell's square up to its height, the floor under everything; <= 0 clear), and the direction of
    its row (c_out (3,): the row is c . J dq >= depth). Over a column's square (or the floor) it is how far the
    ball must rise, c = (0, 0, 1); beside a column, the ball's reach less its distance to the column (to the
    top edge from above the top, to the side from below it), c the unit vector from the column's nearest point
    to the centre: a ball beside a wall is told to move off it, not to rise its whole height. (The ball is clear
    of a column exactly when it would be at h + sqrt(reach^2 - d^2), d its lateral distance.)"""
    ny, nx = z.shape
    best = floor_z + reach - pz
    c_out[0] = c_out[1] = 0.0
    c_out[2] = 1.0
    half = cell / 2
    ix0 = max(int(math.floor((x - reach - ox) / cell + 0.5)), 0)
    ix1 = min(int(math.floor((x + reach - ox) / cell + 0.5)), nx - 1)
    iy0 = max(int(math.floor((y - reach - oy) / cell + 0.5)), 0)
    iy1 = min(int(math.floor((y + reach - oy) / cell + 0.5)), ny - 1)
    r2 = reach * reach
    for iy in range(iy0, iy1 + 1):
        ry = y - (oy + iy * cell)
        dy = max(abs(ry) - half, 0.0)
        if dy >= reach:
            continue
        for ix in range(ix0, ix1 + 1):
            h = z[iy, ix]
            if h + reach - pz <= best:  # (every value of this column is at most that)
                continue
            rx = x - (ox + ix * cell)
            dx = max(abs(rx) - half, 0.0)
            d2 = dx * dx + dy * dy
            if d2 >= r2:
                continue
            if d2 == 0.0:
                best = h + reach - pz
                c_out[0] = c_out[1] = 0.0
                c_out[2] = 1.0
                continue
            e = max(pz - h, 0.0)
            dist = math.sqrt(d2 + e * e)
            if reach - dist > best:
                best = reach - dist
                c_out[0] = math.copysign(dx, rx) / dist
                c_out[1] = math.copysign(dy, ry) / dist
                c_out[2] = e / dist
    return best


@numba.njit(inline="always")
def _apply(f: np.ndarray, p: np.ndarray, i: int, row: int) -> float:
    """Coordinate ``row`` of point p[i] (a (N, 3) array, in a joint's frame) moved by the joint's frame f."""
    return f[row, 0] * p[i, 0] + f[row, 1] * p[i, 1] + f[row, 2] * p[i, 2] + f[row, 3]


@numba.njit(cache=True, nogil=True)
def arm_rows(q: np.ndarray, col: np.ndarray, parent: np.ndarray, coeffs: np.ndarray, axis: np.ndarray,
             support: np.ndarray, user_to_chain: np.ndarray, ball_joint: np.ndarray, ball_pt: np.ndarray,
             ball_r: np.ndarray, group_start: np.ndarray, group_pt: np.ndarray, group_r: np.ndarray,
             fine_start: np.ndarray, fine_pt: np.ndarray, hull_start: np.ndarray, hull: np.ndarray, delta: float,
             z: np.ndarray, ox: float, oy: float,
             cell: float, tops: np.ndarray, block: int, field_own: np.ndarray, field_shared: np.ndarray,
             has_shared: bool, w0: int, w1: int, boxes: np.ndarray, clearance: float, floor_z: float,
             near: float, flat: float, jacobians: bool, coef_out: np.ndarray, lower_out: np.ndarray,
             centre_out: np.ndarray, which_out: np.ndarray) -> None:
    """The arm's obstacle rows ``coef . dq >= lower`` at configurations q (M, n), one per coarse ball: writes
    lower_out (M, B) (m the ball's worst sphere is inside the obstacles with the clearance; <= 0 clear),
    centre_out (M, B, 3) (the ball's centre), which_out (M, B) (the fine sphere that made the row, -1 the ball
    itself) and, when ``jacobians``, coef_out (M, B, n).

    The chain's data as in ``robot._Chain`` (axis (J, 3) in each joint's frame). Ball b is fixed to chain joint
    ball_joint[b] at ball_pt[b] (that joint's frame) with radius ball_r[b]; it holds the groups
    group_start[b]:group_start[b + 1] (group_pt, group_r), group g the fine spheres (radius delta)
    fine_pt[fine_start[g]:fine_start[g + 1]]; hull[hull_start[b]:hull_start[b + 1]] those of ball b's fine spheres
    whose centres are corners of their convex hull, ascending (the lowest of them is a lowest of all).
    Obstacles: the height map z (ny, nx) (origin (ox, oy), ``cell``) as columns with the floor under it, tops
    its ``block_tops``, and the fine spheres' field (``obstacles.sphere_field`` for delta + clearance: field_own
    (1, wy, wx) from cell (w0, w1), field_shared (ny, nx) elsewhere when has_shared); boxes (K, 6) (K may be 0).
    Every sphere keeps ``clearance`` from them.
    A ball more than ``near`` clear of both by its bounds gives its own row; otherwise its fine spheres are
    evaluated (a group only when its bound could beat the worst so far, a sphere exactly against the columns
    only when the field says it could; over cells no more than ``flat`` above the floor, the map taken as flat
    at their highest) and the worst gives the row: a height row's coefficient is c . J with the direction c of
    ``_column_depth`` (up over a column, off it beside one), a box row's n . J with the box's outward normal
    n."""
    n_j, n = coeffs.shape[0], q.shape[1]
    ny, nx = z.shape
    has_boxes = boxes.shape[0] > 0
    lo, hi = _bounds(boxes) if has_boxes else (np.zeros(3), np.zeros(3))
    frames = np.empty((n_j, 4, 4))
    local = np.empty((4, 4))
    axes, origins = np.empty((n_j, 3)), np.empty((n_j, 3))
    g, nrm = np.empty(3), np.empty(3)
    best_g, best_n, best_p = np.empty(3), np.empty(3), np.empty(3)  # (best_g: a map row's direction, xyz)
    fine_r = delta + clearance
    most = 1
    for b in range(ball_joint.shape[0]):
        most = max(most, group_start[b + 1] - group_start[b])
    u_map, u_box = np.empty(most), np.empty(most)
    highest = floor_z
    for by in range(tops.shape[1]):
        for bx in range(tops.shape[2]):
            highest = max(highest, tops[0, by, bx])
    for m in range(q.shape[0]):
        for k in range(n_j):
            _joint_local(coeffs, k, q[m, col[k]], local)
            if parent[k] < 0:
                frames[k] = local
            else:
                _matmul4(frames[parent[k]], local, frames[k])
            for i in range(3):
                axes[k, i] = frames[k, i, 0] * axis[k, 0] + frames[k, i, 1] * axis[k, 1] + frames[k, i, 2] * axis[k, 2]
                origins[k, i] = frames[k, i, 3]
        for b in range(ball_joint.shape[0]):
            k = ball_joint[b]
            f = frames[k]
            cx, cy, cz = _apply(f, ball_pt, b, 0), _apply(f, ball_pt, b, 1), _apply(f, ball_pt, b, 2)
            centre_out[m, b, 0], centre_out[m, b, 1], centre_out[m, b, 2] = cx, cy, cz
            reach = ball_r[b] + clearance
            # above the highest cell of the map by more than ``near``: that bound will do
            top = highest if cz - reach - highest > near else \
                _block_top(cx, cy, reach, ox, oy, cell, ny, nx, tops, block, floor_z)
            v_map = top + reach - cz
            v_box = -np.inf
            if has_boxes:
                v_box = reach - _nearest_box(cx, cy, cz, boxes, lo, hi, reach + near, nrm)
            # the coarse ball's own row: the more binding of its two bounds
            best_p[0], best_p[1], best_p[2] = cx, cy, cz
            kind = 1 if v_box > v_map else 0
            best = max(v_map, v_box)
            best_g[0] = best_g[1] = 0.0
            best_g[2] = 1.0
            best_n[:] = nrm
            which = -1
            if best >= -near:
                map_near, box_near = v_map >= -near, v_box >= -near
                # a bound that is not near stays the row unless a fine sphere is worse
                if map_near and box_near:
                    best = -np.inf
                elif map_near:
                    best, kind = v_box, 1
                else:
                    best, kind = v_map, 0
                g0, g1 = group_start[b], group_start[b + 1]
                if map_near and top <= floor_z + flat:
                    # nothing under the ball but the floor (within ``flat``): the lowest fine sphere is the worst
                    map_near = False
                    for h in range(hull_start[b], hull_start[b + 1]):
                        fi = hull[h]
                        v = top + fine_r - _apply(f, fine_pt, fi, 2)
                        if v > best:
                            best, kind, which = v, 0, fi
                    if kind == 0 and which >= 0:
                        best_g[0] = best_g[1] = 0.0
                        best_g[2] = 1.0
                        best_p[0], best_p[1] = _apply(f, fine_pt, which, 0), _apply(f, fine_pt, which, 1)
                        best_p[2] = _apply(f, fine_pt, which, 2)
                # groups by their bound, highest first: once a group's bound is below the worst found, so are the
                # rest (every sphere of a group lies in it); the map's and the boxes'
                # bounds apart, so a group near one does not pay for the other
                for gi in range(g0, g1 if map_near or box_near else g0):
                    gx, gy, gz = _apply(f, group_pt, gi, 0), _apply(f, group_pt, gi, 1), _apply(f, group_pt, gi, 2)
                    g_reach = group_r[gi] + clearance
                    u_map[gi - g0] = -np.inf
                    u_box[gi - g0] = -np.inf
                    if map_near:
                        u_map[gi - g0] = _block_top(gx, gy, g_reach, ox, oy, cell, ny, nx, tops, block, floor_z) \
                            + g_reach - gz
                    if box_near:
                        u_box[gi - g0] = g_reach - _nearest_box(gx, gy, gz, boxes, lo, hi, g_reach + near, nrm)
                while map_near or box_near:
                    j, top_bound = -1, best
                    for jj in range(g1 - g0):
                        u = max(u_map[jj], u_box[jj])
                        if u > top_bound:
                            j, top_bound = jj, u
                    if j < 0:
                        break
                    gi = g0 + j
                    test_map, test_box = u_map[j] > best, u_box[j] > best
                    u_map[j] = u_box[j] = -np.inf
                    for fi in range(fine_start[gi], fine_start[gi + 1]):
                        px, py, pz = _apply(f, fine_pt, fi, 0), _apply(f, fine_pt, fi, 1), _apply(f, fine_pt, fi, 2)
                        # the field bounds a sphere anywhere in its cell; only one that could be the worst is
                        # taken exactly against the columns
                        # (off the map the field is no bound: the map's edge cells may be within reach)
                        if test_map and _field(px, py, field_own, field_shared, has_shared, w0, w1, ox, oy, cell,
                                               ny, nx, highest + fine_r) - pz > best:
                            v = _column_depth(px, py, pz, fine_r, z, ox, oy, cell, floor_z, g)
                            if v > best:
                                best, kind, which = v, 0, fi
                                best_g[:] = g
                                best_p[0], best_p[1], best_p[2] = px, py, pz
                        if test_box:
                            v = fine_r - _nearest_box(px, py, pz, boxes, lo, hi, fine_r + near, nrm)
                            if v > best:
                                best, kind, which = v, 1, fi
                                best_n[:] = nrm
                                best_p[0], best_p[1], best_p[2] = px, py, pz
            lower_out[m, b] = best
            which_out[m, b] = which
            if not jacobians:
                continue
            for j in range(n):
                if not support[k, j]:
                    coef_out[m, b, j] = 0.0
                    continue
                kc = user_to_chain[j]
                a0, a1, a2 = axes[kc, 0], axes[kc, 1], axes[kc, 2]
                d0, d1, d2 = best_p[0] - origins[kc, 0], best_p[1] - origins[kc, 1], best_p[2] - origins[kc, 2]
                jx, jy, jz = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
                if kind == 0:
                    coef_out[m, b, j] = best_g[0] * jx + best_g[1] * jy + best_g[2] * jz
                else:
                    coef_out[m, b, j] = best_n[0] * jx + best_n[1] * jy + best_n[2] * jz


@numba.njit(inline="always")
def _highest_near(x: float, y: float, radius: float, z: np.ndarray, ox: float, oy: float, cell: float,
                  floor_z: float) -> float:
    """The highest cell (or the floor) whose square is within ``radius`` (at most half a cell) of (x, y): its
    own cell and the neighbours across the sides and the corner it is near."""
    ny, nx = z.shape
    fx, fy = (x - ox) / cell, (y - oy) / cell
    ix, iy = int(np.rint(fx)), int(np.rint(fy))
    rx, ry = fx - ix, fy - iy  # in [-0.5, 0.5]
    sx, sy = (1 if rx >= 0 else -1), (1 if ry >= 0 else -1)
    r = radius / cell
    near_x, near_y = 0.5 - abs(rx) < r, 0.5 - abs(ry) < r
    corner = (0.5 - abs(rx)) ** 2 + (0.5 - abs(ry)) ** 2 < r * r
    top = floor_z
    for dx in range(2):
        for dy in range(2):
            if (dx and not near_x) or (dy and not near_y) or (dx and dy and not corner):
                continue
            jx, jy = ix + dx * sx, iy + dy * sy
            if 0 <= jx < nx and 0 <= jy < ny:
                top = max(top, z[jy, jx])
    return top


@numba.njit(inline="always")
def _box_over(f: np.ndarray, c0: float, c1: float, c2: float, h0: float, h1: float, h2: float, ny: int, nx: int,
              ox: float, oy: float, cell: float) -> tuple[float, float, float, int, int, int, int]:
    """A box (centre c, half sizes h in a body's frame) at pose f (4, 4): its centre's x, y and its lowest z in
    the world, and the cells (x0 .. x1, y0 .. y1, clipped to the map: empty when it is off it) under it and a
    cell around it, every cell ``_highest_near`` reads for a sample inside it."""
    cx = f[0, 0] * c0 + f[0, 1] * c1 + f[0, 2] * c2 + f[0, 3]
    cy = f[1, 0] * c0 + f[1, 1] * c1 + f[1, 2] * c2 + f[1, 3]
    cz = f[2, 0] * c0 + f[2, 1] * c1 + f[2, 2] * c2 + f[2, 3]
    low = cz - abs(f[2, 0]) * h0 - abs(f[2, 1]) * h1 - abs(f[2, 2]) * h2
    ex = abs(f[0, 0]) * h0 + abs(f[0, 1]) * h1 + abs(f[0, 2]) * h2
    ey = abs(f[1, 0]) * h0 + abs(f[1, 1]) * h1 + abs(f[1, 2]) * h2
    x0 = max(0, int(math.floor((cx - ex - ox) / cell + 0.5)) - 1)
    x1 = min(nx - 1, int(math.floor((cx + ex - ox) / cell + 0.5)) + 1)
    y0 = max(0, int(math.floor((cy - ey - oy) / cell + 0.5)) - 1)
    y1 = min(ny - 1, int(math.floor((cy + ey - oy) / cell + 0.5)) + 1)
    return cx, cy, low, x0, x1, y0, y1


@numba.njit(inline="always")
def _outer_clear(f: np.ndarray, box: np.ndarray, ny: int, nx: int, ox: float, oy: float, cell: float,
                 tops0: np.ndarray, block: int, floor_z: float, delta: float, tol: float) -> bool:
    """Whether every sample inside ``box`` (6,) (centre, half sizes in the body's frame) at pose f (4, 4) is
    above every cell that its test reads (the blocks' maxima tops0 under the box, a cell around it, or the
    floor), by a margin over the round-off between this bound and a sample's own transform: then none of its
    samples could fail."""
    _, _, low, x0, x1, y0, y1 = _box_over(f, box[0], box[1], box[2], box[3], box[4], box[5], ny, nx, ox, oy, cell)
    top = floor_z
    if x0 <= x1 and y0 <= y1:  # (else it is off the map: only the floor is under it)
        for by in range(y0 // block, y1 // block + 1):
            for bx in range(x0 // block, x1 // block + 1):
                top = max(top, tops0[by, bx])
    return low - delta >= top - tol + 1e-9


@numba.njit(inline="always")
def _group_clear(f: np.ndarray, centres: np.ndarray, half: np.ndarray, g: int, z: np.ndarray, ox: float, oy: float,
                 cell: float, reach_tops: np.ndarray, block: int, reach_blocks: int, floor_z: float, delta: float,
                 tol: float) -> bool:
    """Whether group g of a body at pose f (4, 4) (its bounding box: centres[g], half[g] in the body's frame)
    passes whole without a look at its samples: its box's lowest point, less delta, is above the blocks near
    it (reach_tops); or only the table is in its reach, off the map or over cells all the table within tol,
    where the exact test of the body's lowest corner decides (a block off the map but within reach of it:
    the nearest map block's bound holds its cells too); or, when the blocks are too coarse to tell, it is
    above the highest of the cells under its box."""
    by, bx = reach_tops.shape
    ny, nx = z.shape
    cx, cy, low, x0, x1, y0, y1 = _box_over(f, centres[g, 0], centres[g, 1], centres[g, 2], half[g, 0], half[g, 1],
                                            half[g, 2], ny, nx, ox, oy, cell)
    jx = int(math.floor((cx - ox) / cell + 0.5)) // block
    jy = int(math.floor((cy - oy) / cell + 0.5)) // block
    if not (-reach_blocks <= jx < bx + reach_blocks and -reach_blocks <= jy < by + reach_blocks):
        return True
    top = max(floor_z, reach_tops[min(max(jy, 0), by - 1), min(max(jx, 0), bx - 1)])
    if low - delta >= top + 1e-12 or top <= floor_z + tol:
        return True
    # the cells under its box: every sample is at least ``low`` high, every cell near it at most ``top``, so
    # none can fail (by a margin over the round-off between this bound and a sample's own transform)
    top = floor_z
    for iy in range(y0, y1 + 1):
        for ix in range(x0, x1 + 1):
            top = max(top, z[iy, ix])
    return low - delta >= top - tol + 1e-9


@numba.njit(cache=True, nogil=True)
def surface_hits(world: np.ndarray, steps: np.ndarray, centres: np.ndarray, half: np.ndarray, start: np.ndarray,
                 pts: np.ndarray, outer: np.ndarray, outer_start: np.ndarray, z: np.ndarray, ox: float, oy: float,
                 cell: float, tops: np.ndarray, block: int, reach_blocks: int, floor_z: float, delta: float,
                 tol: float) -> tuple[int, float, int]:
    """``robotcheck``'s height-map test of one body: at each pose world[s] (S, 4, 4) of the steps, the groups
    (their bounding boxes' centres (G, 3) and half sizes (G, 3), samples pts[start[g]:start[g + 1]] (N, 3),
    all in the body's frame; in outer groups, ``robotcheck.Groups``) whose box reaches below the blocks near
    them (tops[reach_blocks] (by, bx), block cells each), and whose outer group's box reaches below the blocks
    under it (tops[0]), have every sample tested: it must be above every cell within ``delta`` of it
    (``_highest_near``), lowered by delta and ``tol``. Groups out of the map's reach, or over cells that are
    all the table within ``tol``, are not: there the table is the body's lowest corner's exact test. Returns
    (the first step with a failing sample or -1, how deep its worst sample is, m; how many samples were
    tested)."""
    ny, nx = z.shape
    reach_tops = tops[reach_blocks]
    tested = 0
    for s in steps:
        f = world[s]
        worst = 0.0
        for o in range(outer.shape[0]):
            if _outer_clear(f, outer[o], ny, nx, ox, oy, cell, tops[0], block, floor_z, delta, tol):
                continue
            for g in range(outer_start[o], outer_start[o + 1]):
                if _group_clear(f, centres, half, g, z, ox, oy, cell, reach_tops, block, reach_blocks, floor_z,
                                delta, tol):
                    continue
                for k in range(start[g], start[g + 1]):
                    px = f[0, 0] * pts[k, 0] + f[0, 1] * pts[k, 1] + f[0, 2] * pts[k, 2] + f[0, 3]
                    py = f[1, 0] * pts[k, 0] + f[1, 1] * pts[k, 1] + f[1, 2] * pts[k, 2] + f[1, 3]
                    pz = f[2, 0] * pts[k, 0] + f[2, 1] * pts[k, 1] + f[2, 2] * pts[k, 2] + f[2, 3]
                    tested += 1
                    depth = _highest_near(px, py, delta, z, ox, oy, cell, floor_z) - tol - (pz - delta)
                    worst = max(worst, depth)
        if worst > 0.0:
            return s, worst, tested
    return -1, 0.0, tested


@numba.njit(cache=True, nogil=True)
def held_hits(world: np.ndarray, steps: np.ndarray, centres: np.ndarray, half: np.ndarray, start: np.ndarray,
              pts: np.ndarray, outer: np.ndarray, outer_start: np.ndarray, z: np.ndarray, ox: float, oy: float,
              cell: float, cleared: np.ndarray, slide: float, tops: np.ndarray, block: int, reach_blocks: int,
              floor_z: float, delta: float, tol: float) -> tuple[int, float, int]:
    """``robotcheck``'s height-map test of the held object's box (samples pts (N, 3) in the TCP frame in groups
    as for ``surface_hits``, whose poses world (S, 4, 4) start where it lies, at world[0]): ``surface_hits``
    for each sample, except that over its own cells (``cleared`` (ny, nx), and cells no more than ``slide``
    above where the sample started: what it stands on) a sample may stay as low as it started; samples that
    start inside the map (the box bounds the sensed object, which cannot be in what it touches) are left out.
    A group above the blocks near it, or an outer group above the blocks under it, passes whole (its samples'
    floors are at most those blocks' tops).
    Returns (the first of the steps with a failing sample or -1, how deep, m; how many samples were
    tested)."""
    ny, nx = z.shape
    n = pts.shape[0]
    z0 = np.empty(n)
    keep = np.zeros(n, dtype=np.bool_)
    f = world[0]
    for k in range(n):
        px = f[0, 0] * pts[k, 0] + f[0, 1] * pts[k, 1] + f[0, 2] * pts[k, 2] + f[0, 3]
        py = f[1, 0] * pts[k, 0] + f[1, 1] * pts[k, 1] + f[1, 2] * pts[k, 2] + f[1, 3]
        pz = f[2, 0] * pts[k, 0] + f[2, 1] * pts[k, 1] + f[2, 2] * pts[k, 2] + f[2, 3]
        z0[k] = pz
        ix, iy = int(np.rint((px - ox) / cell)), int(np.rint((py - oy) / cell))
        own = 0 <= ix < nx and 0 <= iy < ny and (cleared[iy, ix] or z[iy, ix] <= pz + slide)
        keep[k] = own or pz - delta >= _highest_near(px, py, delta, z, ox, oy, cell, floor_z) - tol
    reach_tops = tops[reach_blocks]
    tested = 0
    for s in steps:
        f = world[s]
        worst = 0.0
        for o in range(outer.shape[0]):
            if _outer_clear(f, outer[o], ny, nx, ox, oy, cell, tops[0], block, floor_z, delta, tol):
                continue
            for g in range(outer_start[o], outer_start[o + 1]):
                if _group_clear(f, centres, half, g, z, ox, oy, cell, reach_tops, block, reach_blocks, floor_z,
                                delta, tol):
                    continue
                for k in range(start[g], start[g + 1]):
                    if not keep[k]:
                        continue
                    px = f[0, 0] * pts[k, 0] + f[0, 1] * pts[k, 1] + f[0, 2] * pts[k, 2] + f[0, 3]
                    py = f[1, 0] * pts[k, 0] + f[1, 1] * pts[k, 1] + f[1, 2] * pts[k, 2] + f[1, 3]
                    pz = f[2, 0] * pts[k, 0] + f[2, 1] * pts[k, 1] + f[2, 2] * pts[k, 2] + f[2, 3]
                    tested += 1
                    floor = _highest_near(px, py, delta, z, ox, oy, cell, floor_z) - tol
                    ix, iy = int(np.rint((px - ox) / cell)), int(np.rint((py - oy) / cell))
                    if 0 <= ix < nx and 0 <= iy < ny and (cleared[iy, ix] or z[iy, ix] <= z0[k] + slide):
                        floor = min(floor, z0[k] - delta - 0.001)
                    worst = max(worst, floor - (pz - delta))
        if worst > 0.0:
            return s, worst, tested
    return -1, 0.0, tested


@numba.njit(cache=True, nogil=True)
def max_pool(pts: np.ndarray, ox: float, oy: float, cell: float, z: np.ndarray, top_xy: np.ndarray) -> np.ndarray:
    """Each point of pts (N, 3) into its nearest cell of the grid z (ny, nx) (origin (ox, oy), ``cell`` m): z
    the highest z of a cell's points (left as it is where none is higher), top_xy (ny, nx, 2) the x, y of that
    point (of equals, the last). Returns (N,) bool, the points on the grid."""
    ny, nx = z.shape
    on = np.zeros(pts.shape[0], dtype=np.bool_)
    for i in range(pts.shape[0]):
        ix = int(np.rint((pts[i, 0] - ox) / cell))
        iy = int(np.rint((pts[i, 1] - oy) / cell))
        if not (0 <= ix < nx and 0 <= iy < ny):
            continue
        on[i] = True
        h = pts[i, 2]
        if h >= z[iy, ix]:
            z[iy, ix] = h
            top_xy[iy, ix, 0] = pts[i, 0]
            top_xy[iy, ix, 1] = pts[i, 1]
    return on


@numba.njit(cache=True, nogil=True)
def carve(cx: np.ndarray, cy: np.ndarray, cz: np.ndarray, sx: np.ndarray, sy: np.ndarray, sz: np.ndarray,
          count: np.ndarray, wanted: np.ndarray, bound: np.ndarray) -> None:
    """Space carving along rays: ray r's samples k = 0 .. count[r] - 1 at (cx + k sx, cy + k sy) in cells
    (rounded to the nearest) and height cz + k sz (m) lower ``bound`` (ny, nx) to that height where it is
    ``wanted`` (ny, nx)."""
    ny, nx = bound.shape
    for r in range(cx.shape[0]):
        for k in range(count[r]):
            ix = int(np.rint(cx[r] + k * sx[r]))
            iy = int(np.rint(cy[r] + k * sy[r]))
            if 0 <= ix < nx and 0 <= iy < ny and wanted[iy, ix]:
                h = cz[r] + k * sz[r]
                if h < bound[iy, ix]:
                    bound[iy, ix] = h


@numba.njit(cache=True, nogil=True)
def back_project(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, rot: np.ndarray, shift: np.ndarray,
                 max_range: float) -> np.ndarray:
    """(N, 3) m, the valid pixels of depth (h, w) m (finite, in (0, max_range)) back-projected with the
    intrinsics and moved by rot (3, 3), shift (3,) (the optical frame in base_link), in row-major order."""
    h, w = depth.shape
    n = 0
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if np.isfinite(d) and 0.0 < d < max_range:
                n += 1
    out = np.empty((n, 3))
    i = 0
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if np.isfinite(d) and 0.0 < d < max_range:
                x, y = (u - cx) * d / fx, (v - cy) * d / fy
                for j in range(3):
                    out[i, j] = rot[j, 0] * x + rot[j, 1] * y + rot[j, 2] * d + shift[j]
                i += 1
    return out


@numba.njit(cache=True, nogil=True)
def run_max(padded: np.ndarray, r: int, rows: np.ndarray, widths: np.ndarray, adds: np.ndarray,
            out: np.ndarray) -> None:
    """A grey dilation whose footprint is one run about the centre column per row: out (ny, nx)[y, x] = the
    largest, over terms t, of padded[y + rows[t], x + r + d] + adds[t] for |d| <= widths[t] (rows[t] in
    0 .. 2r, widths[t] <= r). padded (ny + 2r, nx + 2r): the input extended by r cells on every side as the
    filter's mode extends it. The runs' maxima of every width are built one cell wider at a time (two
    comparisons a cell each), then each term is one pass: the same sums and maxima as a grey dilation's."""
    py, px = padded.shape
    ny, nx = out.shape
    wmax = 0
    for t in range(widths.shape[0]):
        wmax = max(wmax, widths[t])
    # level[w, y, x]: the largest of padded[y, x + r - w .. x + r + w]
    level = np.empty((wmax + 1, py, nx))
    prev = padded.copy()
    cur = padded.copy()
    for y in range(py):
        for x in range(nx):
            level[0, y, x] = padded[y, x + r]
    for w in range(1, wmax + 1):
        for y in range(py):
            for c in range(w, px - w):
                a = prev[y, c - 1]
                b = prev[y, c + 1]
                m = a if a > b else b
                if w == 1:
                    e = prev[y, c]
                    m = m if m > e else e
                cur[y, c] = m
            for x in range(nx):
                level[w, y, x] = cur[y, x + r]
        prev, cur = cur, prev
    for t in range(rows.shape[0]):
        k, w, add = rows[t], widths[t], adds[t]
        for y in range(ny):
            for x in range(nx):
                v = level[w, y + k, x] + add
                if t == 0 or v > out[y, x]:
                    out[y, x] = v


@numba.njit(cache=True, nogil=True)
def block_maxima(z: np.ndarray, block: int, out: np.ndarray) -> None:
    """out (levels, by, bx): level 0 the maxima of z (ny, nx) over blocks of block x block cells (the last
    blocks cut at the map's edge), level k the maxima of level k - 1 over the 3 x 3 blocks around each (cut at
    the edge): those of level 0 over the (2k + 1) x (2k + 1) blocks around each."""
    ny, nx = z.shape
    levels, by, bx = out.shape
    for i in range(by):
        for j in range(bx):
            m = -np.inf
            for y in range(i * block, min(ny, (i + 1) * block)):
                for x in range(j * block, min(nx, (j + 1) * block)):
                    if z[y, x] > m:
                        m = z[y, x]
            out[0, i, j] = m
    for k in range(1, levels):
        for i in range(by):
            for j in range(bx):
                m = -np.inf
                for a in range(max(0, i - 1), min(by, i + 2)):
                    for b in range(max(0, j - 1), min(bx, j + 2)):
                        if out[k - 1, a, b] > m:
                            m = out[k - 1, a, b]
                out[k, i, j] = m


@numba.njit(inline="always")
def _row_key(c0: int, c1: int, c2: int, m0: int, m1: int, m2: int, s1: int, s2: int) -> int:
    return ((c0 - m0) * s1 + (c1 - m1)) * s2 + (c2 - m2)


@numba.njit(cache=True, nogil=True)
def group_samples(pts: np.ndarray, size: float, outer: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                      np.ndarray, np.ndarray, np.ndarray]:
    """Samples pts (N, 3) in groups of the cubes of ``size`` m they fall in (floor(p / size)), those in outer
    groups of ``outer`` cubes a side: the samples ordered by outer group, then group, then as given, and per
    group g samples start[g]:start[g + 1] with their bounds lo[g], hi[g] (3,), per outer group o groups
    outer_start[o]:outer_start[o + 1]. Returns (order, start, lo, hi, outer_start, outer_bounds (O, 6): lo, hi)."""
    n = pts.shape[0]
    cells = np.empty((n, 3), dtype=np.int64)
    outs = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for a in range(3):
            c = int(math.floor(pts[i, a] / size))
            cells[i, a] = c
            outs[i, a] = c // outer
    key = np.empty(n, dtype=np.int64)
    okey = np.empty(n, dtype=np.int64)
    for arr, out in ((cells, key), (outs, okey)):
        m0, m1, m2 = arr[:, 0].min(), arr[:, 1].min(), arr[:, 2].min()
        s1, s2 = arr[:, 1].max() - m1 + 1, arr[:, 2].max() - m2 + 1
        for i in range(n):
            out[i] = _row_key(arr[i, 0], arr[i, 1], arr[i, 2], m0, m1, m2, s1, s2)
    span = key.max() + 1
    order = np.argsort(okey * span + key, kind="mergesort")
    starts = [0]
    for i in range(1, n):
        if key[order[i]] != key[order[i - 1]]:
            starts.append(i)
    starts.append(n)
    start = np.array(starts, dtype=np.int64)
    g = start.shape[0] - 1
    lo = np.empty((g, 3))
    hi = np.empty((g, 3))
    ostarts = [0]
    for k in range(g):
        for a in range(3):
            lo[k, a] = pts[order[start[k]], a]
            hi[k, a] = pts[order[start[k]], a]
        for i in range(start[k] + 1, start[k + 1]):
            for a in range(3):
                lo[k, a] = min(lo[k, a], pts[order[i], a])
                hi[k, a] = max(hi[k, a], pts[order[i], a])
        if k > 0 and okey[order[start[k]]] != okey[order[start[k - 1]]]:
            ostarts.append(k)
    ostarts.append(g)
    outer_start = np.array(ostarts, dtype=np.int64)
    o = outer_start.shape[0] - 1
    bounds = np.empty((o, 6))
    for k in range(o):
        for a in range(3):
            bounds[k, a] = lo[outer_start[k], a]
            bounds[k, 3 + a] = hi[outer_start[k], a]
        for j in range(outer_start[k] + 1, outer_start[k + 1]):
            for a in range(3):
                bounds[k, a] = min(bounds[k, a], lo[j, a])
                bounds[k, 3 + a] = max(bounds[k, 3 + a], hi[j, a])
    return order, start, lo, hi, outer_start, bounds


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


@numba.njit(cache=True, nogil=True)
def lowest_gap(pos: np.ndarray, z: np.ndarray, ox: float, oy: float, cell: float, cleared: np.ndarray,
               caps: np.ndarray, slides: np.ndarray, cap_slide: float, floor_z: float) -> tuple[float, int, int]:
    """``check._clearance``'s height test: for points pos (S, P, 3), each point's height over the raw map's cell
    nearest it (the floor off the map; at most its cap ``caps[p]`` over the picked object's ``cleared`` cells,
    and for a point that ``slides``, over cells no more than ``cap_slide`` above its cap): the least of those
    gaps and where (sample, point), the first of equals in order."""
    ny, nx = z.shape
    worst, ws, wp = np.inf, -1, -1
    for s in range(pos.shape[0]):
        for p in range(pos.shape[1]):
            ix = int(np.rint((pos[s, p, 0] - ox) / cell))
            iy = int(np.rint((pos[s, p, 1] - oy) / cell))
            inside = 0 <= ix < nx and 0 <= iy < ny
            floor = floor_z
            if inside:
                floor = z[iy, ix]
                if cleared[iy, ix] or (slides[p] and floor <= caps[p] + cap_slide):
                    floor = min(floor, caps[p])
            gap = pos[s, p, 2] - floor
            if gap < worst:
                worst, ws, wp = gap, s, p
    return worst, ws, wp


@numba.njit(cache=True, nogil=True)
def least_box_distance(pos: np.ndarray, boxes: np.ndarray) -> float:
    """The smallest signed distance (m) of any point pos (N, 3) to any box (K, 6) (centre, size), negative
    inside one: per pair max(d) inside and ||max(d, 0)|| outside, d the per-axis distances beyond the box's
    faces (the check's distance to the static boxes)."""
    best = np.inf
    for i in range(pos.shape[0]):
        for k in range(boxes.shape[0]):
            d0 = abs(pos[i, 0] - boxes[k, 0]) - boxes[k, 3] / 2
            d1 = abs(pos[i, 1] - boxes[k, 1]) - boxes[k, 4] / 2
            d2 = abs(pos[i, 2] - boxes[k, 2]) - boxes[k, 5] / 2
            d_max = max(max(d0, d1), d2)
            if d_max <= 0.0:
                sd = d_max
            else:
                o0, o1, o2 = max(d0, 0.0), max(d1, 0.0), max(d2, 0.0)
                sd = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
            if sd < best:
                best = sd
    return best


@numba.njit(inline="always")
def _wrapped(a: float) -> float:
    """An angle difference (rad) wrapped into [-pi, pi)."""
    return np.mod(a + math.pi, 2 * math.pi) - math.pi


@numba.njit(inline="always")
def _box_pair_time(sc: np.ndarray, sh: np.ndarray, i: int, gc: np.ndarray, gh: np.ndarray, j: int,
                   v_max: np.ndarray, a_max: np.ndarray, stop: float) -> float:
    """The bang-bang time between the nearest points of box i of (sc, sh) and box j of (gc, gh) (per joint
    centre and half width, distances modulo 2pi), or a time above ``stop`` once one joint takes longer."""
    worst = 0.0
    for k in range(sc.shape[1]):
        d = abs(_wrapped(gc[j, k] - sc[i, k])) - sh[i, k] - gh[j, k]
        if d <= 0.0:
            continue
        v, a = v_max[k], a_max[k]
        t = 2.0 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a
        if t > worst:
            worst = t
            if worst > stop:
                return worst
    return worst


@numba.njit(cache=True, nogil=True)
def set_pair_bound(sc: np.ndarray, sh: np.ndarray, sgc: np.ndarray, sgh: np.ndarray, s_starts: np.ndarray,
                   gc: np.ndarray, gh: np.ndarray, ggc: np.ndarray, ggh: np.ndarray, g_starts: np.ndarray,
                   v_max: np.ndarray, a_max: np.ndarray, within: float) -> float:
    """``setbound.least_time``: the least bang-bang time over pairs of a start box and a goal box, each pair
    of groups (their hulls) first and their boxes only when the groups could beat the least so far; stops
    with it once it is ``within`` or less."""
    best = math.inf
    for i in range(sgc.shape[0]):
        for j in range(ggc.shape[0]):
            if _box_pair_time(sgc, sgh, i, ggc, ggh, j, v_max, a_max, best) >= best:
                continue
            for fi in range(s_starts[i], s_starts[i + 1]):
                for fj in range(g_starts[j], g_starts[j + 1]):
                    t = _box_pair_time(sc, sh, fi, gc, gh, fj, v_max, a_max, best)
                    if t < best:
                        best = t
                        if best <= within:
                            return best
    return best


@numba.njit(cache=True, nogil=True)
def branch_boxes(q: np.ndarray, ok: np.ndarray, closed: bool, slack: float, group: int, centre: np.ndarray,
                 half: np.ndarray, g_centre: np.ndarray, g_half: np.ndarray, starts: np.ndarray) -> tuple[int, int]:
    """``setbound.set_boxes``' boxes of IK branches q (N, B, n) rad sampled at a set's N angles (``ok`` (N, B):
    where each exists; closed: the angles close a circle): per branch and interval between neighbouring
    samples, a box (centre, half width) per joint, written to centre/half (B * N, n); the hull of each
    ``group`` boxes of a branch in a row to g_centre/g_half, group g's boxes being starts[g]:starts[g + 1].
    Returns (boxes, groups).

    Both ends exist: the interval widened by the larger change of its step to its neighbours' (the step
    itself without one) and ``slack``. One end exists (the branch ends inside the interval where it meets the
    branch of the other elbow, ``b ^ 1``): the hull of the two there, widened by half their distance, the
    neighbouring interval's step and widening, and ``slack``; pi when it has no neighbour."""
    n_s, n_b, n = q.shape
    n_i = n_s if closed else n_s - 1
    k = 0
    n_g = 0
    starts[0] = 0
    step = np.empty(n)
    for b in range(n_b):
        first = k
        for i in range(n_i):
            i1 = (i + 1) % n_s
            if not ok[i, b] and not ok[i1, b]:
                continue
            if ok[i, b] and ok[i1, b]:
                for j in range(n):
                    step[j] = _wrapped(q[i1, b, j] - q[i, b, j])
                    bend = -1.0
                    for nb in (i - 1, i + 1):  # neighbouring intervals whose both ends exist
                        if not closed and (nb < 0 or nb >= n_i):
                            continue
                        a0, a1 = nb % n_s, (nb + 1) % n_s
                        if ok[a0, b] and ok[a1, b]:
                            bend = max(bend, abs(_wrapped(q[a1, b, j] - q[a0, b, j]) - step[j]))
                    if bend < 0.0:
                        bend = abs(step[j])
                    centre[k, j] = q[i, b, j] + step[j] / 2
                    half[k, j] = abs(step[j]) / 2 + bend + slack
            else:
                s, away = (i, i - 1) if ok[i, b] else (i1, i1 + 1)  # the end that exists, the interval beyond it
                if not closed and (away < 0 or away >= n_i):
                    away = -1
                away = away % n_s if away >= 0 else -1
                a1 = (away + 1) % n_s if away >= 0 else -1
                has_next = away >= 0 and ok[away, b] and ok[a1, b]
                for j in range(n):
                    other = q[s, b, j] + _wrapped(q[s, b ^ 1, j] - q[s, b, j])
                    lo, hi = min(q[s, b, j], other), max(q[s, b, j], other)
                    if has_next:
                        drift = abs(_wrapped(q[a1, b, j] - q[away, b, j]))
                        grow = (hi - lo) / 2 + 2 * drift + slack
                    else:
                        grow = math.pi
                    centre[k, j] = (lo + hi) / 2
                    half[k, j] = (hi - lo) / 2 + grow
            k += 1
        # the branch's groups: hulls of ``group`` boxes in a row, about the first one's centre
        for g0 in range(first, k, group):
            g1 = min(g0 + group, k)
            for j in range(n):
                lo, hi = math.inf, -math.inf
                for m in range(g0, g1):
                    off = _wrapped(centre[m, j] - centre[g0, j])
                    lo = min(lo, off - half[m, j])
                    hi = max(hi, off + half[m, j])
                g_centre[n_g, j] = centre[g0, j] + (lo + hi) / 2
                g_half[n_g, j] = (hi - lo) / 2
            n_g += 1
            starts[n_g] = g1
    return k, n_g
