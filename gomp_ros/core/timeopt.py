"""Time minimization: the shortest horizon H for which the SQP is feasible (paper, IV-E), found by
bracketing from the bang-bang bound and bisecting, each horizon warm-started from the best trajectory so far
time-scaled to it. Anytime: the best feasible trajectory is kept and returned when the deadline comes.
Branch and bound: given the fastest motion another candidate already has, the bisection stops once it could
only end above it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from gomp_ros.core.pathtime import TimedPath, path_knots
from gomp_ros.core.results import Trajectory
from gomp_ros.core.sqp import LIMIT_MARGIN, MAX_ITERATIONS, MotionProblem, SQPResult, solve_horizon

MAX_DURATION = 6.0  # s, longest motion searched
GROW = 1.3  # bracket growth when the first horizon is infeasible
FIRST = 1.1  # first horizon, times the bang-bang bound (then GROW times longer until one is feasible)
GALLOP = 1.04  # after the own-bound horizon fails, the next one tried, times that bound
BLOCKED_GUESSES = 3  # brackets in a row whose first QP is infeasible at the guess: the guess's path is given up
LOWEST = 0.95  # horizon assumed infeasible, times the bound
STEP_TRAVEL = 0.08  # rad: the most the fastest joint moves in a step of the search grid (``search_factor``)
REPAIR_GROWTHS = 2  # horizons, each GALLOP times longer than the last, that a repair may add
REPAIR_TRIES = 3  # longer horizons a repair tries
WARM_ITERATIONS = 4  # SQP iterations a warm start gets at its first horizon (a near one converges in 1-3)
BOUND_TRY = 2.0  # times the warm run's SQP iterations that the try at the bound of its end points may take
ADAPT_REACH = 0.5  # rad, how far another candidate's end points may be for its trajectory to warm-start
# SQP iterations a bracket run may take at a horizon longer than ``cap`` (a motion found there loses to it, and
# only the retime to its own end points' bound could still beat it): a path that does not converge in these is
# given up as at a blocked guess (on the development cells at 28 and 112 candidates, 627 of the 636 feasible bracket
# runs took 1-5; a tall clutter candidate spent 120 ms on two paths of 13-15 iterations at its first horizon, above
# its cap, and was pruned for the cap anyway)
ABOVE_CAP_ITERATIONS = 5


def search_factor(t_step: float, v_max: np.ndarray) -> int:
    """The search grid, in controller periods of ``t_step`` s: as many as keep the fastest joint (v_max, rad/s)
    within STEP_TRAVEL a step: 3 (24 ms) at the UR5's 125 Hz and pi rad/s, 9 (72 ms) at UR's default movej
    speed. A slower robot takes as many of the search's steps for a motion as a fast one (its QPs as small)
    and moves as far in each of them (as close to the obstacles between two waypoints)."""
    return max(1, int(STEP_TRAVEL / (float(np.max(v_max)) * t_step) + 1e-9))


def search_step(t_step: float, v_max: np.ndarray) -> float:
    """s, the search grid's step (``search_factor`` controller periods of ``t_step`` s): every motion the search
    finds is a whole number of them, and a repair only lengthens one."""
    return t_step * search_factor(t_step, v_max)


def bang_bang_times(q0: np.ndarray, q1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> np.ndarray:
    """Lower bounds (s) on rest-to-rest motions q0 -> q1 (..., n), broadcast: the slowest joint alone at its
    limits. Returns (...)."""
    d = np.abs(np.asarray(q1) - np.asarray(q0))
    t_ramp = v_max / a_max
    tri = 2.0 * np.sqrt(d / a_max)
    trap = d / v_max + t_ramp
    return np.max(np.where(d <= v_max * t_ramp, tri, trap), axis=-1)


def bang_bang_time(q0: np.ndarray, q1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """Lower bound (s) on a rest-to-rest motion q0 -> q1 (n,) rad."""
    return float(bang_bang_times(q0, q1, v_max, a_max))


def smooth_path(vias: list[np.ndarray], horizon: int, t_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints through joint-space vias, rest to rest over ``horizon`` steps (an initial guess).

    A C2 cubic spline through the vias, parametrized by chord length (max-norm) with zero end
    derivatives, followed with a quintic time scaling. Returns q (H+1, n), v (H+1, n).
    """
    pts, seg = path_knots(vias)
    if len(pts) < 2:
        q = np.repeat(pts[:1], horizon + 1, axis=0)
        return q, np.zeros_like(q)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    tau = np.linspace(0.0, 1.0, horizon + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2) * total
    ds = 30 * tau**2 * (1 - tau) ** 2 / (horizon * t_step) * total
    if len(pts) == 2:
        # the clamped spline through two points is the cubic smoothstep along the segment (exactly)
        u = s / total
        q = pts[0] + np.outer(u * u * (3.0 - 2.0 * u), pts[1] - pts[0])
        v = np.outer(6.0 * u * (1.0 - u) / total * ds, pts[1] - pts[0])
    else:
        spline = CubicSpline(cum, pts, bc_type="clamped", axis=0)
        q = spline(s)
        v = spline(s, 1) * ds[:, None]
    q[0], q[-1] = pts[0], pts[-1]
    v[0] = v[-1] = 0.0
    return q, v


def retime(q: np.ndarray, v: np.ndarray, t_step: float, horizon: int, new_t_step: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Time-scale a trajectory (H+1, n) on a ``t_step`` grid to ``horizon`` steps of ``new_t_step``,
    keeping its path and end points."""
    h_old = q.shape[0] - 1
    s = np.linspace(0.0, h_old, horizon + 1)
    i0 = np.clip(np.floor(s).astype(int), 0, h_old - 1)
    f = (s - i0)[:, None]
    qn = (1 - f) * q[i0] + f * q[i0 + 1]
    vn = ((1 - f) * v[i0] + f * v[i0 + 1]) * (h_old * t_step / (horizon * new_t_step))
    vn[0] = 0.0
    vn[-1] = 0.0
    return qn, vn


def upsample(q: np.ndarray, v: np.ndarray, t_step: float, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """The same piecewise-constant-acceleration motion on a grid ``factor`` times finer (exact).

    q, v: (H+1, n) on a ``t_step`` grid; returns (factor*H+1, n) arrays on the t_step/factor grid.
    """
    if factor == 1:
        return q, v
    acc = np.diff(v, axis=0) / t_step  # (H, n)
    tau = (np.arange(factor) / factor * t_step)[None, :, None]  # time into each segment
    qf = q[:-1, None] + v[:-1, None] * tau + 0.5 * acc[:, None] * tau**2
    vf = v[:-1, None] + acc[:, None] * tau
    n = q.shape[1]
    return (np.concatenate([qf.reshape(-1, n), q[-1:]]), np.concatenate([vf.reshape(-1, n), v[-1:]]))


def to_controller_grid(r: SQPResult, t_step: float) -> Trajectory:
    """A feasible SQP result (on its own grid) as exact trapezoidal data on the controller's ``t_step``."""
    factor = max(1, int(round(r.t_step / t_step)))
    q, v = upsample(r.q, r.v, r.t_step, factor)
    return make_consistent(q, v, t_step)


def make_consistent(q: np.ndarray, v: np.ndarray, t_step: float) -> Trajectory:
    """Exact trapezoidal data from a QP solution (which meets the dynamics only to its tolerance).

    Sets v_0 = v_H = 0 exactly, nudges the interior velocities by a sine bump so the integrated end
    point equals the QP's q_H, and integrates q from q_0. The change is of the order of the QP tolerance.
    """
    h = q.shape[0] - 1
    if h < 2:
        raise ValueError(f"a trajectory needs at least 2 steps, got {h}")
    v = v.copy()
    v[0] = 0.0
    v[-1] = 0.0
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
    # the best motion the search had before any choice that depends on ``beat``: the same whatever the other
    # candidates' motions are (the warm start's first horizon, or the search alone up to its bisection)
    seed: SQPResult | None = None


class Stopped(Exception):
    """A search's ``stop`` said so before an SQP run: what it found so far (``args[0]``, its ``SearchResult``) is of
    no use to its caller."""


class _Search:
    """Bookkeeping of one candidate's horizon search: every SQP run, the best feasible one, the deadline."""

    def __init__(self, deadline: float, fine_step: float, out: SearchResult | None = None,
                 stop: Callable[[], bool] | None = None) -> None:
        """fine_step: the controller's period s, in whose steps ``tried`` records every horizon; ``stop``: asked
        before each SQP run, True raises ``Stopped``."""
        self.deadline = deadline
        self.fine_step = fine_step
        self.stop = stop
        if out is None:
            out = SearchResult(best=None)
            out.stats.update(qp_time=0.0, qp_iterations=0.0, sqp_iterations=0.0, horizons=0.0)
        self.out = out

    def run(self, problem: MotionProblem, h: int, q0: np.ndarray, v0: np.ndarray,
            max_iterations: int = MAX_ITERATIONS) -> SQPResult:
        """One SQP run at horizon h from (q0, v0), by the search's deadline, of at most ``max_iterations``."""
        if self.stop is not None and self.stop():
            raise Stopped(self.out)
        r = solve_horizon(problem, h, q0, v0, self.deadline, max_iterations)
        st = self.out.stats
        st["qp_time"] += r.qp_time
        st["qp_iterations"] += r.qp_iterations
        st["sqp_iterations"] += r.iterations
        st["horizons"] += 1
        self.out.tried.append((h * int(round(problem.t_step / self.fine_step)), r.feasible))
        if r.status == "timed_out":
            self.out.timed_out = True
        if r.feasible:
            self.out.history.append(r)
        return r

    def retimed(self, problem: MotionProblem, src: SQPResult, h: int,
                max_iterations: int = MAX_ITERATIONS) -> SQPResult:
        """Run horizon h warm-started from the feasible ``src`` time-scaled to it (see ``run``)."""
        q0, v0 = retime(src.q, src.v, src.t_step, h, problem.t_step)
        return self.run(problem, h, q0, v0, max_iterations)

    def bisect(self, problem: MotionProblem, best: SQPResult, lo: int, hi: int, max_runs: int = 99,
               stop: Callable[[int], bool] | None = None, top: int | None = None) -> tuple[SQPResult, int]:
        """Shortest feasible horizon in (lo, hi], hi feasible with ``best``; warm starts retimed from the best.
        ``stop(lo)``: end early when it says so. ``top``: the longest horizon whose motion is of use (a ``cap``):
        while the gap's middle is above it, it is tried instead of the middle (a motion found above it would be of
        no use but as the next one's warm start, and one found infeasible there ends a search that ``stop`` cuts at
        it in fewer runs). Returns the best result and the largest horizon found infeasible."""
        runs = 0
        while hi - lo > 1 and not self.out.timed_out and runs < max_runs and not (stop and stop(lo)):
            mid = (lo + hi) // 2
            if top is not None and lo < top < mid:
                mid = top
            r = self.retimed(problem, best, mid)
            runs += 1
            if r.feasible:
                hi, best = mid, r
            else:
                lo = mid
        return best, lo


def adapt(q: np.ndarray, v: np.ndarray, t_step: float, q_start: np.ndarray, q_goal: np.ndarray,
          q_min: np.ndarray | None = None, q_max: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Another candidate's trajectory bent to new end points (a linear blend of the end offsets), and how
    far they are (rad); None when more than ADAPT_REACH: neighbouring grasps have neighbouring solutions.

    A joint whose both ends are the same whole number of turns away is shifted by those turns first (a
    revolute joint's 2pi equivalents move the arm the same way), when the shifted path stays in [q_min, q_max].
    """
    turns = np.round((q_start - q[0]) / (2 * math.pi))
    if q_min is not None and q_max is not None and np.any(turns != 0):
        shift = np.where(turns == np.round((q_goal - q[-1]) / (2 * math.pi)), turns, 0.0) * 2 * math.pi
        inside = ((q + shift).min(axis=0) >= q_min) & ((q + shift).max(axis=0) <= q_max)
        q = q + np.where(inside, shift, 0.0)
    d0, d1 = q_start - q[0], q_goal - q[-1]
    reach = max(float(np.abs(d0).max()), float(np.abs(d1).max()))
    if reach > ADAPT_REACH:
        return None
    s = np.linspace(0.0, 1.0, q.shape[0])[:, None]
    qa = q + (1 - s) * d0 + s * d1
    va = v + (d1 - d0) / ((q.shape[0] - 1) * t_step)
    va[0] = va[-1] = 0.0
    return qa, va, reach


def minimize_horizon(problem: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray,
                     vias: list[np.ndarray] | Callable[[], Iterable[list[np.ndarray]]], deadline: float,
                     warm: list[tuple[np.ndarray, np.ndarray, float]] | None = None,
                     beat: float = math.inf, brackets: int | None = None, strict: bool = False,
                     bracket_iterations: int = MAX_ITERATIONS, stop: Callable[[], bool] | None = None,
                     cap: float = math.inf) -> SearchResult:
    """Find the shortest feasible horizon from the IK end points, within ``deadline`` (monotonic s).

    The search runs on a grid ``search_factor`` times the controller's period (a QP as many times smaller),
    bracketing from the bang-bang bound of the end points, trying the bound of the first solution's own end points, and
    bisecting. The result is exact on the controller's grid (``to_controller_grid``); ``repair`` re-solves
    it there (or takes a longer one) when the check finds it too close between waypoints. Every feasible
    trajectory is kept (anytime).
    vias: joint-space waypoints between q_start and q_goal for the initial guess, or a function that gives
    the vias of several initial guesses (an iterable of such lists, taken from only as far as needed), called
    only when the search gets that far: at each horizon of the bracket each guess not given up is tried in
    turn until one is feasible (``pathtime.TimedPath``: each timed to the limits).
    warm: (q, v, t_step) of solved candidates of the same scene: the one whose end points are nearest (after
    whole-turn shifts; the first of equals), if within ADAPT_REACH, is bent to these and tried first one step
    above the bound of the end points, then at the bound. When that does not end at the bound, the search
    without the warm start runs too, for what could beat the warm start's motion: a warm start never leaves
    the answer slower than the search alone (``stats['cold_after_warm']``) -- unless the bound of the end
    points and that of the warm start's own end points already lose to ``beat``: what the search without it
    could find then is below both, where it does not end (``stats['settled']``, ``open_from`` the lower).
    beat: a motion time (s) already planned for another candidate of the request. Once every horizon still
    open to this search is longer, the search stops with the feasible trajectory it has
    (``stats['settled']``): shortening it further could not make it the fastest candidate (one of equal
    duration still can: ties are searched). ``stats['open_from']`` (s) is then the shortest horizon it left
    open: the same search against any ``beat`` below that stops at the same point with the same result (every
    choice before the stop is the same; ``inf``: its result does not depend on ``beat`` at all).
    brackets: the most horizons the bracket tries without the warm start (each with every initial path; None: as
    many as it takes, up to MAX_DURATION): no feasible one among them is no result; ``bracket_iterations`` the SQP
    iterations each of its runs may take.
    strict: the tries at the own end points' bound are cut by ``beat`` too (the search's ``seed`` then depends on
    it: for a search whose motion, when it cannot beat ``beat``, is no one's warm start).
    Every choice depends on the problem, ``warm`` and ``beat`` alone (an SQP run is capped by its iterations,
    not by a clock), so the same inputs give the same answer, but for ``deadline``.
    stop: asked before each SQP run; once it says True the search raises ``Stopped`` (its caller learnt that
    nothing it could find is of use, as a request's faster total found by another worker meanwhile).
    cap: a motion time (s) that, unlike ``beat``, does not depend on the order candidates finish (a request's
    earlier waves' fastest): the bracket does not grow past it. When the horizon after one found infeasible would
    be longer, the longest horizon within ``cap`` is tried instead, and when that one was tried already the search
    ends with no result (``stats['capped']``: ``cap``): a motion found further up could only beat ``cap`` through
    its own end points' bound, and a bracket that has not got out by then rarely does. Its first horizon is the
    same whatever ``cap`` is; the ``seed`` depends on it (hence only what does not depend on the order of
    finishing). The search without a warm start, run after one, caps its bracket at the warm start's motion too.
    A bracket horizon longer than ``cap`` (its first may be) gets ABOVE_CAP_ITERATIONS SQP iterations a run; when
    it got out there, the tries a step and a few percent above its motion's own end points' bound are made only
    within ``cap``, and the bisection tries the longest horizon within ``cap`` while the gap's middle is above it.
    """
    fine_dt = problem.t_step
    coarse = _coarse(problem)
    dt = coarse.t_step
    search = _Search(deadline, fine_dt, stop=stop)
    out = search.out
    h_lb, lo = _lowest(coarse, q_start, q_goal)
    h_max = max(h_lb + 2, math.ceil(MAX_DURATION / dt))

    warmed = _warm_search(search, coarse, q_start, q_goal, warm or [], h_lb, h_max, lo, beat)
    limit = beat
    if warmed is not None:
        best_w, lo_w, out.seed, untried = warmed
        out.stats["warm"] = 1.0
        # the search without the warm start, for what could beat its motion (it ends no lower than lo + 1)
        cap = (best_w.horizon - 1) * dt + 1e-9
        limit = min(beat, cap)
        # (at the bound it started from, and at its own end points' bound: the search without it would end
        # there too)
        own = math.ceil(bang_bang_time(best_w.q[0], best_w.q[-1], problem.v_max, problem.a_max) / dt - 1e-9)
        # nor when the bound of its end points (the fastest pair of the candidate's pose sets' samples) and that of
        # the warm start's own end points both lose to ``beat``: the search without it would have to end below
        # both, where a search rarely ends (below the bound of the end points it starts from: 10 of 358 motions
        # of the development classes' grasps alone, one step each; the searches after a warm start in their
        # requests of 28 and 112 candidates: none of 329 faster than the warm start)
        ends = min(h_lb, own)  # (the lower of the two bounds, on the search's grid)
        lost = ends * dt > beat + 1e-9
        at_bound = best_w.horizon <= ends
        if at_bound or out.timed_out or (lo + 1) * dt > limit + 1e-9 or lost:
            out.best = best_w
            out.stats["coarse_lo"] = float(lo_w)
            if math.isfinite(untried) or (not out.timed_out and (
                    (lost and not at_bound) or (best_w.horizon > h_lb and beat < cap))):
                out.stats["settled"] = 1.0
                out.stats["open_from"] = min(untried, (ends if lost else lo + 1) * dt)  # (what stopped it)
            return out
        out.stats["cold_after_warm"] = 1.0
    cold = _cold_search(search, coarse, q_start, q_goal, vias, h_lb, h_max, lo, limit,
                        strict=strict or warmed is not None, brackets=brackets, seed=warmed is None,
                        bracket_iterations=bracket_iterations,
                        cap=cap if warmed is None else min(cap, (warmed[0].horizon - 1) * dt))
    if warmed is not None and (cold is None or cold[0].horizon >= warmed[0].horizon):
        out.best = warmed[0]
        out.stats["coarse_lo"] = float(warmed[1])
        if (beat < cap or math.isfinite(untried)) and not out.timed_out:  # (it may have stopped for ``beat``)
            out.stats["settled"] = 1.0
            out.stats["open_from"] = min(untried, math.inf if cold is None else (cold[1] + 1) * dt)
        return out
    if cold is None:
        return out
    out.best, lo = cold
    # (with a warm start, a try it left out for ``beat`` could have ended below this one too)
    untried = untried if warmed is not None and untried < out.best.horizon * dt - 1e-9 else math.inf
    if warmed is not None:
        out.stats["cold_won"] = 1.0
    stopped = (lo + 1) * dt > beat + 1e-9 and out.best.horizon - lo > 1  # stopped short for ``beat``
    if stopped or (math.isfinite(untried) and not out.timed_out):
        out.stats["settled"] = 1.0
        out.stats["open_from"] = min(untried, (lo + 1) * dt if stopped else math.inf)
    out.stats["coarse_lo"] = float(lo)
    return out


def _coarse(problem: MotionProblem) -> MotionProblem:
    """The problem on the search's grid (``search_factor`` times the controller's period)."""
    return dataclasses.replace(problem, t_step=search_step(problem.t_step, problem.v_max))


def _lowest(coarse: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray) -> tuple[int, int]:
    """The search's grid horizons: the bang-bang bound of the end points, and the largest horizon assumed
    infeasible (LOWEST times that: end rotations rarely gain more; no horizon of the search is this short)."""
    t_lb = bang_bang_time(q_start, q_goal, coarse.v_max, coarse.a_max)
    h_lb = max(2, math.ceil(t_lb / coarse.t_step))
    return h_lb, max(1, math.floor(LOWEST * h_lb))


def shortest_search(problem: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray) -> float:
    """s, the shortest motion ``minimize_horizon`` could end at from these end points, whatever its inputs
    (the horizon above the one it assumes infeasible, on its grid): a bound that does not depend on ``beat``."""
    coarse = _coarse(problem)
    return (_lowest(coarse, q_start, q_goal)[1] + 1) * coarse.t_step


def shortest_motion(bound: float, t_step: float, v_max: np.ndarray) -> float:
    """s, the shortest motion the search could end at between end points whose bang-bang time at the limits is at
    least ``bound`` s: it plans within LIMIT_MARGIN of them (a bang-bang time there is at least the bound over
    sqrt(LIMIT_MARGIN): exactly that where the acceleration binds, more where the speed does) and its motions are
    whole steps of its grid (``search_step``; a repair only lengthens one)."""
    step = search_step(t_step, v_max)
    return math.ceil(bound / math.sqrt(LIMIT_MARGIN) / step - 1e-9) * step


def longest_bound(motion: float, t_step: float, v_max: np.ndarray) -> float:
    """s, the largest bound whose search could still end at ``motion`` s or less (``shortest_motion`` of a bound
    above it is longer)."""
    step = search_step(t_step, v_max)
    return math.floor(motion / step + 1e-9) * step * math.sqrt(LIMIT_MARGIN)


def _warm_search(search: _Search, coarse: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray,
                 warm: list[tuple[np.ndarray, np.ndarray, float]], h_lb: int, h_max: int, lo: int,
                 beat: float) -> tuple[SQPResult, int, SQPResult, float] | None:
    """The nearest of the ``warm`` trajectories bent to the end points, solved one step above their bound
    h_lb (in WARM_ITERATIONS: a guess that needs more is a poor one) and, when that is feasible and some
    horizon the search could end at (above lo) could tie ``beat``, at the bound (capped at BOUND_TRY times the
    first run's SQP iterations: a feasible bound converges about as fast; when the bound itself cannot tie
    ``beat``, the search without the warm start would run anyway, and a warm start that ends at the bound
    spares it). Returns the best, the largest horizon found infeasible, the first run, and the shortest horizon
    (s) left untried for ``beat`` (inf: none, the bound included); None when no warm start is near or its first
    run is infeasible."""
    bent, bent_dt = None, coarse.t_step
    for wq, wv, wdt in warm:
        b = adapt(wq, wv, wdt, q_start, q_goal, coarse.q_min, coarse.q_max)
        if b is not None and (bent is None or b[2] < bent[2]):
            bent, bent_dt = b, wdt
    if bent is None:
        return None
    dt = coarse.t_step
    h = min(h_max, h_lb + 1)
    q0, v0 = retime(bent[0], bent[1], bent_dt, h, dt)
    r = search.run(coarse, h, q0, v0, max_iterations=WARM_ITERATIONS)
    if not r.feasible:
        return None
    if not (lo < h_lb < h) or search.out.timed_out:
        return r, max(lo, h - 2), r, math.inf
    if (lo + 1) * dt > beat + 1e-9:  # (lo < h_lb: then the bound cannot tie it either)
        return r, max(lo, h - 2), r, (lo + 1) * dt
    r2 = search.retimed(coarse, r, h_lb, max_iterations=max(2, math.ceil(BOUND_TRY * r.iterations)))
    if not r2.feasible:
        return r, h_lb, r, math.inf
    # at the bound of the end points it started from; its own end points (the rotations moved them) may have a
    # lower one, as the search without it would find: tried there too, when that could tie ``beat``
    own = math.ceil(bang_bang_time(r2.q[0], r2.q[-1], coarse.v_max, coarse.a_max) / dt - 1e-9)
    untried = math.inf
    if lo < own < h_lb and not search.out.timed_out:
        if own * dt <= beat + 1e-9:
            r3 = search.retimed(coarse, r2, own, max_iterations=max(2, math.ceil(BOUND_TRY * r.iterations)))
            if r3.feasible:
                return r3, max(lo, own - 1), r, untried
        else:
            untried = own * dt
    return r2, max(lo, h_lb - 2), r, untried


def _cold_search(search: _Search, coarse: MotionProblem, q_start: np.ndarray, q_goal: np.ndarray,
                 vias: list[np.ndarray] | Callable[[], Iterable[list[np.ndarray]]], h_lb: int, h_max: int,
                 lo: int, beat: float, strict: bool = False, brackets: int | None = None,
                 seed: bool = True, bracket_iterations: int = MAX_ITERATIONS, cap: float = math.inf
                 ) -> tuple[SQPResult, int] | None:
    """The search from a smooth path between the end points: bracket, the own end points' bound, bisection
    (see ``minimize_horizon``); the bisection stops once no horizon left can be shorter than ``beat``, and with
    ``strict`` so do the tries at the own bound. Returns the best and the largest horizon found infeasible,
    None when no horizon is feasible (or the search ran out of time first). With ``seed`` the best before the
    bisection is the search's ``seed``.
    ``brackets``: the most horizons the bracket tries, each run of at most ``bracket_iterations``; ``cap`` (s): the
    longest horizon its growth may try (see ``minimize_horizon``)."""
    out = search.out
    dt = coarse.t_step

    def settled(lo: int) -> bool:
        """No horizon above lo (the search's answer is always one) can be shorter than ``beat``."""
        return (lo + 1) * dt > beat + 1e-9

    def over_cap(x: int) -> bool:
        """A motion at horizon x could only lose to ``cap``."""
        return x * dt > cap + 1e-9

    top = math.floor((cap + 1e-9) / dt) if math.isfinite(cap) else None  # (the longest horizon within ``cap``)
    # bracket: from a little above the bound, growing until feasible; at each horizon every initial path that
    # is not given up, in order, until one gets out
    h = min(h_max, math.ceil(FIRST * h_lb) + 1)
    proven = lo  # what only the assumption rules out; ``lo`` adds what the initial paths could not reach
    source = iter(vias() if callable(vias) else [vias])
    paths: list[TimedPath | None] = []  # (taken from ``source`` only when the ones before have not got out)
    blocked: list[int] = []
    r = None
    bracketed = 0  # horizons of the bracket found infeasible
    above_cap = min(bracket_iterations, ABOVE_CAP_ITERATIONS)
    while True:
        stuck = False
        for k in itertools.count():
            if k == len(paths):
                nxt = next(source, None)
                if nxt is None:
                    break
                paths.append(TimedPath([q_start, *nxt, q_goal], coarse.v_max, coarse.a_max))
                blocked.append(0)
            path = paths[k]
            if path is None:
                continue
            q0, v0 = path.at(h, dt)
            r = search.run(coarse, h, q0, v0, above_cap if over_cap(h) else bracket_iterations)
            if r.feasible:
                out.stats["guess"] = float(k)
                break
            if out.timed_out:
                return None
            if r.status == "infeasible" and r.iterations <= 1:
                # (a first QP infeasible at the guess itself says little of the horizon: the guess put the arm
                # too deep into something for one step to bring it out; the horizon is not ruled out. A longer
                # horizon follows the same path, as deep: after BLOCKED_GUESSES of them the path is given up)
                blocked[k] += 1
                if blocked[k] >= BLOCKED_GUESSES:
                    paths[k] = None
            else:
                blocked[k] = 0
                stuck = True
        if r is not None and r.feasible:
            break
        if all(p is None for p in paths):
            out.stats["blocked_guess"] = 1.0
            return None
        bracketed += 1
        if h >= h_max or (brackets is not None and bracketed >= brackets):
            return None
        if stuck:
            lo = max(lo, h)
        grown = min(h_max, math.ceil(h * GROW))
        if over_cap(grown):
            # (a motion found there could not beat ``cap``: its own end points' bound could still, from a motion
            # within it)
            assert top is not None
            if top <= h:
                out.stats["capped"] = cap
                return None
            grown = top
        h = grown
    # the optimum sits just above the bang-bang bound of its own end points (the rotations move them):
    # try right there first, then bisect what is left (these two runs are made even when ``beat`` is out
    # of reach, unless ``strict``: cheap, they usually end the search near the optimum; the bisection is what
    # ``beat`` cuts)
    # The tries above the bound are not made at a horizon longer than ``cap`` (the bracket got out above it: only
    # its first horizon can be): a motion there could only lose to it; the bisection, cut by ``beat`` (no more than
    # ``cap`` in a request), then leaves the search settled at the bracket's motion. (In the development classes'
    # requests of 28 and 112 candidates, 127 searches whose bracket got out above ``cap`` tried above a failed bound
    # and ended above ``cap`` all the same; with the bisection's ``top``, 8-9 % fewer runs, the same answers.)
    own = math.ceil(bang_bang_time(r.q[0], r.q[-1], coarse.v_max, coarse.a_max) / dt)
    if proven + 1 < own <= lo and not (strict and settled(own - 1)) and not out.timed_out:
        # an initial path that did not converge at a shorter horizon says little of that horizon: a feasible
        # motion retimed to it often does (the bracket failed from its paths at 1.1x, got out at 1.43x, and
        # the motion retimed to its own bound was feasible in one iteration). One try, capped
        r2 = search.retimed(coarse, r, own, max_iterations=max(3, math.ceil(BOUND_TRY * r.iterations)))
        if r2.feasible:
            r, h, lo = r2, own, own - 1
    if strict and settled(max(lo, own - 1) if lo + 1 < own < h else lo):
        return r, max(lo, own - 1) if lo + 1 < own < h else lo
    if lo + 1 < own < h:
        r2 = search.retimed(coarse, r, own)
        if r2.feasible:
            # below its own end points' bound a trajectory cannot go; other end points rarely gain a step
            r, h, lo = r2, own, own - 1
        else:
            lo = own
            # the optimum is usually one step above that bound: one try there, retimed from the bracket's motion
            # (on the development cells, most motions that do not end at the bound end there)
            if own + 1 < h and not (strict and settled(own)) and not over_cap(own + 1):
                r1 = search.retimed(coarse, r, own + 1)
                if r1.feasible:
                    r, h = r1, own + 1
            # else a few percent above the bound before halving the gap: from a motion that near, the step above
            # is tried again (the bisection), as a retime from there often converges where the bracket's did not
            near = max(own + 2, math.ceil(own * GALLOP))
            if near < h and not (strict and settled(near - 1)) and not over_cap(near):
                r3 = search.retimed(coarse, r, near)
                if r3.feasible:
                    r, h = r3, near
                else:
                    lo = near
    if seed:
        out.seed = r  # (the bracket and these tries are made whatever ``beat`` is, unless ``strict``)
    # (nor the bisection's above ``cap``: the longest horizon within it instead, while the gap's middle is above it)
    return search.bisect(coarse, r, lo, h, stop=settled, top=top)


def repair(problem: MotionProblem, out: SearchResult, deadline: float,
           accept: Callable[[SQPResult], bool], swept_grid: bool = True,
           finer: Callable[[], MotionProblem | None] | None = None) -> SQPResult | None:
    """A trajectory ``accept`` (the independent check) takes, for when the best of ``out`` fails it:
    feasible at its waypoints, a point dipped into an obstacle between them (the cliff at the edge of its
    free cells, crossed in one step). Tried in order: with ``finer`` (it gives a problem with a finer model of the
    held object, or None: ``planner``), the best re-solved with its swept heights (``MotionProblem.swept``) on the
    search's grid and, when that is feasible, on the controller's; the best re-solved with the problem's swept
    heights on the search's grid (as many waypoints: a third of the cost of the next; with ``swept_grid``, for a dip
    of the planner's own points), then on the controller's; then the REPAIR_TRIES shortest longer horizons among the
    search's feasible ones and REPAIR_GROWTHS horizons each GALLOP times longer than the last, on the search's grid,
    each as it is, then re-solved. Returns the first accepted (it becomes ``out.best``), or None; every run is
    recorded in ``out`` (``tried``, ``stats``, the feasible ones in ``history``)."""
    search = _Search(deadline, problem.t_step, out)
    found = out.history.copy()  # the search's own, before the repair's runs add to it
    best = out.best
    factor = max(1, int(round(best.t_step / problem.t_step)))

    def take(r: SQPResult) -> bool:
        if not accept(r):
            return False
        out.best = r
        out.history.sort(key=lambda x: -x.horizon * x.t_step)  # (it is there: every feasible run is)
        return True

    def resolve(src: SQPResult, model: MotionProblem) -> SQPResult | None:
        """src (on the search's grid) re-solved on the controller's grid with ``model``'s swept heights, same
        duration; None if infeasible."""
        q0, v0 = upsample(src.q, src.v, src.t_step, factor)
        r = search.run(dataclasses.replace(model, swept=True), src.horizon * factor, q0, v0)
        return r if r.feasible else None

    def on_grid(model: MotionProblem) -> SQPResult:
        """The best re-solved with ``model``'s swept heights on the search's grid."""
        return search.run(dataclasses.replace(model, t_step=best.t_step, swept=True), best.horizon, best.q, best.v)

    # first with the finer held object on the search's grid and, when that is feasible but fails the check between
    # its waypoints, on the controller's: the box's bottom edge between the coarser model's points is what it adds;
    # otherwise the repair goes on as without it (in the crowded suite cell, a box that starts beside a neighbour
    # passes the check re-solved with the coarser points at a longer horizon, and not with the finer ones; the
    # controller's grid after a search-grid run that did not converge got no motion the repair without it would not)
    finest = finer() if finer is not None else None
    if finest is not None:
        r = on_grid(finest)
        if r.feasible and take(r):
            return r
        if r.feasible and factor > 1:
            r = resolve(best, finest)
            if r is not None and take(r):
                return r
    # (the search's grid with the heights between its waypoints, at a third of the cost of the controller's: 4 of
    # the 7 dips of the planner's points of the held-out and development grasps planned alone end there, 4 of the
    # 18 failures of the robot's bodies and the held object's box)
    if factor > 1 and swept_grid:
        r = on_grid(problem)
        if r.feasible and take(r):
            return r
    r = resolve(best, problem)
    if r is not None and take(r):
        return r
    # longer: the search's own feasible trajectories and horizons GALLOP times longer on its grid (their
    # waypoints fall elsewhere), shortest first, each as it is and then re-solved
    options: dict[int, SQPResult | None] = {}
    for x in found:
        if x.t_step == best.t_step and x.horizon > best.horizon:
            options[x.horizon] = x
    h = best.horizon
    for _ in range(REPAIR_GROWTHS):
        h = max(h + 1, math.ceil(h * GALLOP))
        options.setdefault(h, None)
    coarse = dataclasses.replace(problem, t_step=best.t_step)
    src = best
    for h in sorted(options)[:REPAIR_TRIES]:
        if out.timed_out or time.monotonic() > deadline:
            return None
        r = options[h] or search.retimed(coarse, src, h)
        if not r.feasible:
            continue
        if take(r):
            return r
        src = r
        r = resolve(src, problem)
        if r is not None and take(r):
            return r
    return None
