"""Compiled loops of the obstacle model (numba): the heights the collision points must keep above the map
(``obstacles.ObstacleModel``), their signed distances to the static boxes, the map's block maxima, and the
point check's lowest gap and box distance (``check``).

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


@numba.njit(cache=True, nogil=True)
def cliff_rows(pos: np.ndarray, jac: np.ndarray, dist: np.ndarray, top: np.ndarray, levels: np.ndarray, ox: float,
               oy: float, cell: float, w0: int, w1: int, tol: float, margin: float, use_out: np.ndarray,
               coef_out: np.ndarray, lower_out: np.ndarray) -> None:
    """``ObstacleModel.cliff_rows`` for points pos (M, P, 3) with Jacobians jac (M, P, 3, n): writes use_out (M, P),
    coef_out (M, P, n) and lower_out (M, P) (zero where no row applies).

    Point p takes row ``levels[p]`` of the distances to the step ``dist`` and the steps' heights ``top`` (L, wy, wx),
    whose cell (0, 0) is the map's (w0, w1) (origin (ox, oy), ``cell`` m): a row applies where its nearest cell is
    inside the window's border, over the free cells (distance > 0) and more than ``tol`` below the step; its
    coefficients are the distance's central-difference gradient times the point's xy Jacobian, its bound
    ``margin`` less the distance at the point (its cell's, moved along that gradient)."""
    wy, wx = dist.shape[1], dist.shape[2]
    n = jac.shape[3]
    two_cell = 2 * cell
    for m in range(pos.shape[0]):
        for p in range(pos.shape[1]):
            use_out[m, p] = False
            lower_out[m, p] = 0.0
            for j in range(n):
                coef_out[m, p, j] = 0.0
            fx = (pos[m, p, 0] - ox) / cell - w1
            fy = (pos[m, p, 1] - oy) / cell - w0
            ix, iy = int(np.rint(fx)), int(np.rint(fy))
            if not (1 <= ix < wx - 1 and 1 <= iy < wy - 1):
                continue
            k = levels[p]
            d = dist[k, iy, ix]
            if not (d > 0 and pos[m, p, 2] < top[k, iy, ix] - tol):
                continue
            use_out[m, p] = True
            gx = (dist[k, iy, ix + 1] - dist[k, iy, ix - 1]) / two_cell
            gy = (dist[k, iy + 1, ix] - dist[k, iy - 1, ix]) / two_cell
            lower_out[m, p] = margin - (d + gx * (fx - ix) * cell + gy * (fy - iy) * cell)
            for j in range(n):
                coef_out[m, p, j] = gx * jac[m, p, 0, j] + gy * jac[m, p, 1, j]
