"""Time minimization: the shortest horizon H for which the SQP is feasible (paper, IV-E), found by
bracketing from the bang-bang bound and bisecting, each horizon warm-started from the best trajectory so far
time-scaled to it. Anytime: the best feasible trajectory is kept and returned when the deadline comes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from gomp_ros.results import Trajectory
from gomp_ros.sqp import MotionProblem, SQPResult, solve_horizon

MAX_DURATION = 6.0  # s, longest motion searched
GROW = 1.5


def bang_bang_time(q0: np.ndarray, q1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """Lower bound (s) on a rest-to-rest motion q0 -> q1: the slowest joint alone at its limits."""
    d = np.abs(np.asarray(q1) - np.asarray(q0))
    t_ramp = v_max / a_max
    tri = 2.0 * np.sqrt(d / a_max)
    trap = d / v_max + t_ramp
    return float(np.max(np.where(d <= v_max * t_ramp, tri, trap)))


def smooth_path(vias: list[np.ndarray], horizon: int, t_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints through joint-space vias, rest to rest over ``horizon`` steps (an initial guess).

    A C2 cubic spline through the vias, parametrized by chord length (max-norm) with zero end
    derivatives, followed with a quintic time scaling. Returns q (H+1, n), v (H+1, n).
    """
    pts = np.asarray(vias, float)
    seg = np.max(np.abs(np.diff(pts, axis=0)), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    pts, seg = pts[keep], seg[keep[1:]]
    if len(pts) < 2:
        q = np.repeat(pts[:1], horizon + 1, axis=0)
        return q, np.zeros_like(q)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    tau = np.linspace(0.0, 1.0, horizon + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2) * total
    ds = 30 * tau**2 * (1 - tau) ** 2 / (horizon * t_step) * total
    spline = CubicSpline(cum, pts, bc_type="clamped", axis=0)
    q = spline(s)
    v = spline(s, 1) * ds[:, None]
    q[0], q[-1] = pts[0], pts[-1]
    v[0] = v[-1] = 0.0
    return q, v


def retime(q: np.ndarray, v: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Time-scale a trajectory (H+1, n) to ``horizon`` steps, keeping its path and end points."""
    h_old = q.shape[0] - 1
    s = np.linspace(0.0, h_old, horizon + 1)
    i0 = np.clip(np.floor(s).astype(int), 0, h_old - 1)
    f = (s - i0)[:, None]
    qn = (1 - f) * q[i0] + f * q[i0 + 1]
    vn = ((1 - f) * v[i0] + f * v[i0 + 1]) * (h_old / horizon)
    vn[0] = 0.0
    vn[-1] = 0.0
    return qn, vn


def make_consistent(q: np.ndarray, v: np.ndarray, t_step: float) -> Trajectory:
    """Exact trapezoidal data from a QP solution (which meets the dynamics only to its tolerance).

    Sets v_0 = v_H = 0 exactly, nudges the interior velocities by a sine bump so the integrated end
    point equals the QP's q_H, and integrates q from q_0. The change is of the order of the QP tolerance.
    """
    v = v.copy()
    v[0] = 0.0
    v[-1] = 0.0
    h = q.shape[0] - 1
    if h >= 2:
        err = q[-1] - (q[0] + t_step * v[1:-1].sum(axis=0))
        w = np.sin(np.pi * np.arange(1, h) / h)
        v[1:-1] += np.outer(w, err / (t_step * w.sum()))
    qi = np.empty_like(q)
    qi[0] = q[0]
    qi[1:] = q[0] + np.cumsum((v[:-1] + v[1:]) * (t_step / 2), axis=0)
    return Trajectory(q=qi, v=v, t_step=t_step)


@dataclass
class SearchResult:
    """best: shortest feasible SQP result (or None); tried: (H, feasible) in order; history: feasible ones."""

    best: SQPResult | None
    tried: list[tuple[int, bool]] = field(default_factory=list)
    history: list[SQPResult] = field(default_factory=list)
    timed_out: bool = False
    stats: dict[str, float] = field(default_factory=dict)


def minimize_horizon(problem: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray,
                     vias: list[np.ndarray], deadline: float) -> SearchResult:
    """Find the shortest feasible horizon from the IK end points, within ``deadline`` (monotonic s).

    vias: joint-space waypoints between q_start and q_goal for the first initial guess.
    """
    dt = problem.t_step
    t_lb = bang_bang_time(q_start, q_goal, problem.v_max, problem.a_max)
    h_lb = max(2, math.ceil(t_lb / dt))
    h_max = max(h_lb + 2, math.ceil(MAX_DURATION / dt))
    out = SearchResult(best=None)
    stats = out.stats
    stats.update(qp_time=0.0, qp_iterations=0.0, sqp_iterations=0.0, horizons=0.0)

    def run(h: int, q0: np.ndarray, v0: np.ndarray) -> SQPResult:
        r = solve_horizon(problem, h, q0, v0, deadline)
        stats["qp_time"] += r.qp_time
        stats["qp_iterations"] += r.qp_iterations
        stats["sqp_iterations"] += r.iterations
        stats["horizons"] += 1
        out.tried.append((h, r.feasible))
        if r.status == "timed_out":
            out.timed_out = True
        if r.feasible:
            out.history.append(r)
        return r

    # bracket: grow from ~1.5x the bound until feasible
    h = min(h_max, max(h_lb + 8, math.ceil(1.5 * h_lb)))
    lo = max(1, math.floor(0.8 * h_lb))  # assumed infeasible: the free end rotations rarely gain 20%
    q0, v0 = smooth_path([q_start, *vias, q_goal], h, dt)
    while True:
        r = run(h, q0, v0)
        if r.feasible:
            out.best = r
            break
        if out.timed_out or h >= h_max:
            return out
        lo = max(lo, h)
        h = min(h_max, math.ceil(h * GROW))
        q0, v0 = smooth_path([q_start, *vias, q_goal], h, dt)
    hi = h
    # bisect between the assumed-infeasible lo and the feasible hi
    while hi - lo > 1 and not out.timed_out:
        mid = (lo + hi) // 2
        qb, vb = retime(out.best.q, out.best.v, mid)
        r = run(mid, qb, vb)
        if r.feasible:
            hi, out.best = mid, r
        else:
            lo = mid
    return out
