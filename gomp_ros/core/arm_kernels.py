"""Compiled loops of the arm's spheres (numba): each sphere's depth into the map's columns and the boxes, and
its constraint rows with their Jacobians (``arm.ArmModel``).

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gomp_ros.core.obstacle_kernels import _bounds, _map_value, _nearest_box
from gomp_ros.core.robot_kernels import _chain_frame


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
            _chain_frame(coeffs, parent, k, q[m, col[k]], local, frames)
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
