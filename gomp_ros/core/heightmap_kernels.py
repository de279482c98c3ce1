"""Compiled loops of the height map (numba): the depth image's back-projection, the max-pooling into cells,
the carving of the seen space and the running maxima of the envelope (``heightmap``).

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import numba
import numpy as np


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
