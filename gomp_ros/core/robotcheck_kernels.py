"""Compiled loops of the robot check (numba): the meshes' surface samples grouped into boxes, and each sample's
clearance from the map and the boxes along a trajectory (``robotcheck``).

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import math

import numba
import numpy as np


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
