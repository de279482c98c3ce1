"""Initial guesses timed to the robot's limits: a joint-space path through vias, followed as fast as every
joint's velocity and acceleration limits allow, then stretched to the horizon a search asks for.

A guess over a horizon at least the path's ``duration`` long is then within the limits, and the SQP has only the
obstacles to mend: a quintic timing of a long move needs up to 1.9x its mean speed, and the corners of a spline
through vias several times the acceleration limit, more than a QP's trust region lets it take out (a
rest-to-rest move of 4 s at UR's default speeds had every horizon's first QP infeasible up to 6 s).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.interpolate import CubicSpline

from gomp_ros.core.sqp import LIMIT_MARGIN

PATH_SAMPLES = 200  # points of a path at which its timing is worked out


def path_knots(vias: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The vias (k, n) without repeats (a via within 1e-6 rad, max-norm, of the one before it is dropped) and
    each segment's chord (k - 1,), max-norm: the knots of a path's spline by chord length."""
    pts = np.asarray(vias, float)
    seg = np.max(np.abs(np.diff(pts, axis=0)), axis=1) if len(pts) > 1 else np.zeros(0)
    keep = np.concatenate([[True], seg > 1e-6])
    return pts[keep], seg[keep[1:]]


class TimedPath:
    """A rest-to-rest guess along joint-space vias (n,) each: the path of ``timeopt.smooth_path`` (a clamped
    spline by chord length, max-norm; the straight segment for two points) followed at the fastest path speed
    the joint limits v_max, a_max (rad/s, rad/s^2; LIMIT_MARGIN of them) allow: a forward and a backward pass
    over PATH_SAMPLES points of it (time-optimal path parametrization, numerically), worked out the first time
    it is asked for (``at``)."""

    def __init__(self, vias: list[np.ndarray], v_max: np.ndarray, a_max: np.ndarray) -> None:
        self.pts, self.seg = path_knots(vias)
        self.total = float(self.seg.sum())
        self.v_max = np.asarray(v_max, float) * LIMIT_MARGIN
        self.a_max = np.asarray(a_max, float) * LIMIT_MARGIN
        self.spline: CubicSpline | None = None
        self._timing: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def duration(self) -> float:
        """s, the fastest traversal within the limits (0 for a path that does not move)."""
        return float(self._timed()[1][-1]) if len(self.pts) > 1 else 0.0

    def _timed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s (K,) path parameter, t (K,) s, ds/dt (K,)) at PATH_SAMPLES points, worked out once."""
        if self._timing is None:
            if len(self.pts) > 2:
                self.spline = CubicSpline(np.concatenate([[0.0], np.cumsum(self.seg)]), self.pts, bc_type="clamped",
                                          axis=0)
            s = np.linspace(0.0, self.total, PATH_SAMPLES)
            d1, d2 = self._derivatives(s)
            u = np.empty(len(s))
            path_speed(np.ascontiguousarray(d1), np.ascontiguousarray(d2), self.v_max, self.a_max,
                       float(s[1] - s[0]), u)
            rate = np.sqrt(np.maximum(u, 0.0))
            dt = 2 * (s[1] - s[0]) / np.maximum(rate[1:] + rate[:-1], 1e-12)
            self._timing = s, np.concatenate([[0.0], np.cumsum(dt)]), rate
        return self._timing

    def _derivatives(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.spline is None:
            line = (self.pts[-1] - self.pts[0]) / self.total
            return np.tile(line, (len(s), 1)), np.zeros((len(s), len(line)))
        return self.spline(s, 1), self.spline(s, 2)

    def _q(self, s: np.ndarray) -> np.ndarray:
        if self.spline is None:
            return self.pts[0] + np.outer(s / self.total, self.pts[-1] - self.pts[0])
        return self.spline(s)

    def at(self, horizon: int, t_step: float) -> tuple[np.ndarray, np.ndarray]:
        """q (H+1, n), v (H+1, n) rad, rad/s: the timed path stretched (or squeezed) to ``horizon`` steps of
        ``t_step`` s, from rest at the first via to rest at the last."""
        if len(self.pts) < 2:
            q = np.repeat(self.pts[:1], horizon + 1, axis=0)
            return q, np.zeros_like(q)
        s_k, t_k, rate = self._timed()
        scale = float(t_k[-1]) / (horizon * t_step)
        t = np.arange(horizon + 1) * t_step * scale
        s = np.interp(t, t_k, s_k)
        q = self._q(s)
        v = self._derivatives(s)[0] * (np.interp(t, t_k, rate) * scale)[:, None]
        q[0], q[-1] = self.pts[0], self.pts[-1]
        v[0] = v[-1] = 0.0
        return q, v


@numba.njit(cache=True, nogil=True)
def path_speed(d1: np.ndarray, d2: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, ds: float,
               u_out: np.ndarray) -> None:
    """The squared path speed u = (ds/dt)^2 (K,) at K points a distance ds apart along a path whose
    derivatives there are d1, d2 (K, n) (dq/ds, d^2q/ds^2): at rest at both ends, below every joint's velocity
    limit (and, where a joint only turns with the path's curvature, its acceleration limit), and changing no
    faster than the joints' accelerations q'' = d1 s'' + d2 u within +-a_max allow: a forward pass (speeding
    up as fast as allowed) and a backward one (able to stop)."""
    k_n, n = d1.shape
    for i in range(k_n):
        cap = math.inf
        for j in range(n):
            if abs(d1[i, j]) > 1e-12:
                cap = min(cap, (v_max[j] / abs(d1[i, j])) ** 2)
            if abs(d2[i, j]) > 1e-12:
                cap = min(cap, a_max[j] / abs(d2[i, j]))
        u_out[i] = cap
    u_out[0] = 0.0
    u_out[k_n - 1] = 0.0
    for i in range(k_n - 1):
        lo, hi = _accel_range(d1, d2, i, u_out[i], a_max)
        u_out[i + 1] = min(u_out[i + 1], u_out[i] + 2.0 * ds * max(hi, 0.0))
    for i in range(k_n - 1, 0, -1):
        lo, hi = _accel_range(d1, d2, i, u_out[i], a_max)
        u_out[i - 1] = min(u_out[i - 1], u_out[i] - 2.0 * ds * min(lo, 0.0))


@numba.njit(inline="always")
def _accel_range(d1: np.ndarray, d2: np.ndarray, i: int, u: float, a_max: np.ndarray) -> tuple[float, float]:
    """The path accelerations (lo, hi) at point i that keep every joint within +-a_max at squared speed u."""
    lo, hi = -math.inf, math.inf
    for j in range(d1.shape[1]):
        if abs(d1[i, j]) < 1e-9:
            continue
        b1 = (-a_max[j] - d2[i, j] * u) / d1[i, j]
        b2 = (a_max[j] - d2[i, j] * u) / d1[i, j]
        lo, hi = max(lo, min(b1, b2)), min(hi, max(b1, b2))
    return lo, hi
