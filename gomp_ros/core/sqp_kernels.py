"""Compiled loops of the SQP (numba): which of a linearization's obstacle rows go into its QP (``sqp.HorizonQP.qp``),
row by row instead of a dozen numpy passes over every row.

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where the
installation is read-only).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def select_rows(coef: np.ndarray, lower: np.ndarray, is_arm: np.ndarray, screened: np.ndarray, first: bool,
                moved: np.ndarray, row_wp: np.ndarray, margin: np.ndarray, q: np.ndarray, q_lo: np.ndarray,
                q_hi: np.ndarray, screen: float, arm_screen: float, reach: float, arm_reach: float, steps: float,
                still: float, implied: float, keep_out: np.ndarray, need_out: np.ndarray, data_out: np.ndarray) -> int:
    """The obstacle rows ``coef . dq >= lower`` (R, n), (R,) of a linearization at waypoints q (H+1, n) that its QP
    takes; returns how many, their bounds (need_out[:k], m: the requirement, ``margin`` of the row's waypoint
    row_wp[r] more where the joints can move it, at q) and coefficients (data_out[:k * n], row by row); keep_out (R,)
    says which. A row enters ``screened`` (updated here) once it is within ``screen`` (a robot's ball:
    ``arm_screen``) of binding; the first QP of a horizon (``first``) takes the rows within ``reach`` (a ball:
    ``arm_reach``, and the ball not screened by that), a later one the screened rows and those within ``steps`` times
    how far their point ``moved`` in the last step (each then screened). A row whose coefficients are all within
    ``still`` takes part only if it is violated (> 0); one that holds by ``implied`` wherever the QP's bounds
    q_lo..q_hi (H+1, n) let its waypoint go is left out (``sqp.HorizonQP.qp``)."""
    n = coef.shape[1]
    k = 0
    for r in range(coef.shape[0]):
        low = lower[r]
        arm = is_arm[r]
        if low > -(arm_screen if arm else screen):
            screened[r] = True
        if first:
            take = low > -(arm_reach if arm else reach)
            if take and not arm:
                screened[r] = True
        else:
            take = screened[r] or low > -steps * moved[r]
            if take:
                screened[r] = True
        big = 0.0
        for j in range(n):
            big = max(big, abs(coef[r, j]))
        movable = big > still
        keep_out[r] = False
        if not (take and (movable or low > 0.0)):
            continue
        w = row_wp[r]
        dot = 0.0
        for j in range(n):
            dot += coef[r, j] * q[w, j]
        need = low + (margin[w] if movable else 0.0) + dot
        least = 0.0
        for j in range(n):
            least += min(coef[r, j] * q_lo[w, j], coef[r, j] * q_hi[w, j])
        if least < need + implied:
            keep_out[r] = True
            need_out[k] = need
            for j in range(n):
                data_out[k * n + j] = coef[r, j]
            k += 1
    return k
