"""Compiled loops of the pose sets' bound (numba): each IK branch's box of joint values over a set, and the
least bang-bang time over pairs of boxes (``setbound``).

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where
the installation is read-only), so a worker loads them in well under a second, during its warm-up.
"""

from __future__ import annotations

import math

import numba
import numpy as np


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


@numba.njit(cache=True, nogil=True)
def added_set_bound(sc: np.ndarray, sh: np.ndarray, first: np.ndarray, gc: np.ndarray, gh: np.ndarray,
                    ggc: np.ndarray, ggh: np.ndarray, g_starts: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                    within: float) -> float:
    """``setbound.added_time``: the least over the start boxes i of (sc, sh) (K, n) of first[i] (K,), taken in
    order (non-decreasing), plus the least bang-bang time from box i to a goal box (gc, gh), each group of goal
    boxes (its hull ggc, ggh; group g's boxes being g_starts[g]:g_starts[g + 1]) first and its boxes only when
    it could beat the least so far; stops with it once it is ``within`` or less, or once no box left could beat
    it (first[i] alone does not)."""
    best = math.inf
    for i in range(sc.shape[0]):
        if first[i] >= best:
            break
        b = best - first[i]
        for j in range(ggc.shape[0]):
            if _box_pair_time(sc, sh, i, ggc, ggh, j, v_max, a_max, b) >= b:
                continue
            for fj in range(g_starts[j], g_starts[j + 1]):
                t = _box_pair_time(sc, sh, i, gc, gh, fj, v_max, a_max, b)
                if t < b:
                    b = t
        if first[i] + b < best:
            best = first[i] + b
            if best <= within:
                return best
    return best
