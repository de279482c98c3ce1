"""Initial guesses, retiming and the horizon search (gomp_ros.core.timeopt) over the SQP (gomp_ros.core.sqp).

The SQP runs on a free scene: a flat height map 1 m under the table over the UR5's whole reach, no boxes,
and a start and a goal TCP pose of the UR5 (both pointing down, 17.5 and 35 cm above the table) with
+-0.5 rad free about the grasp axis (start) and the approach axis (goal). The MotionProblem is built as
``gomp_ros.core.planner.plan_candidate`` builds it (projection onto the sets by analytic IK included).
"""

from __future__ import annotations

import dataclasses
import math
import time
from functools import partial

import numpy as np
import pytest

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.endpoints import project_ends
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.obstacles import build_obstacles
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.sqp import (
    ANGLE_TOL,
    FIRST_REACH,
    MAX_ITERATIONS,
    POS_TOL,
    PROJECT_ACCEPT,
    SCREEN,
    HorizonQP,
    MotionProblem,
    SQPResult,
    clear_path,
    linearize,
    solve_horizon,
    stage_layout,
    violations,
)
from gomp_ros.core.timeopt import (
    ABOVE_CAP_ITERATIONS,
    BLOCKED_GUESSES,
    GALLOP,
    MAX_DURATION,
    REPAIR_TRIES,
    STEP_TRAVEL,
    SearchResult,
    _Search,
    bang_bang_time,
    make_consistent,
    minimize_horizon,
    repair,
    retime,
    search_factor,
    smooth_path,
    upsample,
)

Q_START = np.array([0.0, -1.2, 1.4, -1.77, -1.57, 0.0])
Q_GOAL = np.array([1.2, -1.4, 1.2, -1.37, -1.57, 0.3])
Q_VIA = np.array([0.6, -1.6, 1.0, -1.0, -1.57, 0.1])
DT = 0.008
SQP_DT = 0.016  # the grid of the fixed-horizon SQP runs
FACTOR = search_factor(DT, np.full(6, np.pi))  # the search's grid, in controller periods
PARAMS = {"camera.pose_in_base": [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
          "place.pose": [0.1, 0.55, 0.35, 1.0, 0.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def ctx() -> PlannerContext:
    return PlannerContext.create(PlannerConfig.from_params(PARAMS))


def free_problem(ctx: PlannerContext, t_step: float, solver: str | None = None, floor: float = -1.0
                 ) -> MotionProblem:
    cfg, model = ctx.cfg, ctx.model
    t0, t1 = model.fk(Q_START), model.fk(Q_GOAL)
    n = 121  # 2.4 m square, 2 cm cells
    hm = HeightMap(np.array([-1.2, -1.2]), 0.02, np.full((n, n), floor), np.ones((n, n), dtype=bool))
    points = ctx.gripper_points
    obstacles = build_obstacles(hm, np.zeros((n, n), dtype=bool), t0, np.full(len(points), -1.0),
                                np.zeros((0, 6)), cfg.clearance, pick_radius=cfg.gripper_half_width + 0.03)
    start = PoseSet(t0[:3, :3], t0[:3, 3], 0, 0.5)
    goal = PoseSet(t1[:3, :3], t1[:3, 3], 2, 0.5)
    return MotionProblem(model, obstacles, points, start, goal, cfg.v_max, cfg.a_max, t_step, model.q_min,
                         model.q_max, solver or cfg.qp_solver, 0.0, partial(project_ends, ctx))


MOVING = (Q_GOAL != Q_START).astype(int)  # joint 5 (wrist 2) stays at -1.57


def fraction(q: np.ndarray) -> np.ndarray:
    """(H+1, moving joints) how far along Q_START -> Q_GOAL each moving joint of q (H+1, 6) is."""
    m = MOVING == 1
    return (q[:, m] - Q_START[m]) / (Q_GOAL[m] - Q_START[m])


def bound(ctx: PlannerContext) -> float:
    return bang_bang_time(Q_START, Q_GOAL, ctx.cfg.v_max, ctx.cfg.a_max)


def trapezoidal(q0: np.ndarray, q1: np.ndarray, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact trapezoidal data (H+1, n) of a quintic rest-to-rest motion q0 -> q1."""
    tau = np.linspace(0.0, 1.0, horizon + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / (horizon * dt)
    t = make_consistent(q0 + np.outer(s, q1 - q0), np.outer(ds, q1 - q0), dt)
    return t.q, t.v


# --- smooth_path, retime, upsample --------------------------------------------------------------------------


def test_smooth_path_is_rest_to_rest_through_its_vias() -> None:
    h = 400
    q, v = smooth_path([Q_START, Q_VIA, Q_GOAL], h, DT)
    assert q.shape == (h + 1, 6) and v.shape == (h + 1, 6)
    np.testing.assert_array_equal(q[0], Q_START)
    np.testing.assert_array_equal(q[-1], Q_GOAL)
    assert np.all(v[0] == 0.0) and np.all(v[-1] == 0.0)
    # it passes the via: the nearest sample is within one step's travel of it
    step = np.max(np.abs(np.diff(q, axis=0)))
    assert np.min(np.max(np.abs(q - Q_VIA), axis=1)) <= step
    # and the velocities are those of the samples (central differences)
    fd = (q[2:] - q[:-2]) / (2 * DT)
    np.testing.assert_allclose(v[1:-1], fd, atol=0.02 * np.max(np.abs(v)))
    # it starts and ends slowly (quintic time scaling): the first step is tiny next to the middle ones
    assert np.max(np.abs(q[1] - q[0])) < 1e-3 * np.max(np.abs(q[h // 2 + 1] - q[h // 2]))


def test_smooth_path_of_two_points_is_the_straight_line() -> None:
    q, v = smooth_path([Q_START, Q_GOAL], 50, DT)
    s = fraction(q)  # the same fraction of the way on every joint that moves
    np.testing.assert_allclose(s, np.repeat(s[:, :1], s.shape[1], axis=1), atol=1e-12)
    assert np.all(np.diff(s[:, 0]) >= 0.0)
    np.testing.assert_array_equal(q[:, MOVING == 0], np.broadcast_to(Q_START[MOVING == 0], (51, 1)))


def test_smooth_path_of_two_points_is_the_clamped_spline() -> None:
    # two vias take a closed form: the clamped cubic through them, as for more vias, to round-off
    from scipy.interpolate import CubicSpline

    h = 37
    q, v = smooth_path([Q_START, Q_GOAL], h, DT)
    total = np.abs(Q_GOAL - Q_START).max()
    tau = np.linspace(0.0, 1.0, h + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2) * total
    ds = 30 * tau**2 * (1 - tau) ** 2 / (h * DT) * total
    spline = CubicSpline([0.0, total], np.array([Q_START, Q_GOAL]), bc_type="clamped", axis=0)
    np.testing.assert_allclose(q, spline(s), atol=1e-12)
    np.testing.assert_allclose(v[1:-1], (spline(s, 1) * ds[:, None])[1:-1], atol=1e-12)


def test_smooth_path_drops_repeated_vias_and_stays_for_one_point() -> None:
    a, _ = smooth_path([Q_START, Q_START, Q_GOAL], 40, DT)
    b, _ = smooth_path([Q_START, Q_GOAL], 40, DT)
    np.testing.assert_allclose(a, b, atol=1e-12)
    q, v = smooth_path([Q_START, Q_START + 1e-9], 10, DT)
    assert q.shape == (11, 6)
    np.testing.assert_array_equal(q, np.repeat(Q_START[None], 11, axis=0))
    assert np.all(v == 0.0)


def test_retime_keeps_the_end_points_and_scales_the_velocities() -> None:
    q, v = trapezoidal(Q_START, Q_GOAL, 50, DT)
    # twice the steps of the same length: the same path twice as slowly
    q2, v2 = retime(q, v, DT, 100, DT)
    assert q2.shape == (101, 6)
    np.testing.assert_array_equal(q2[0], q[0])
    np.testing.assert_allclose(q2[-1], q[-1], atol=1e-15)
    assert np.all(v2[0] == 0.0) and np.all(v2[-1] == 0.0)
    np.testing.assert_allclose(q2[::2], q, atol=1e-15)  # the old waypoints, at the even steps
    np.testing.assert_allclose(v2[::2], v / 2, atol=1e-12)
    # the same steps on a coarser grid: positions unchanged, velocities scaled by the durations' ratio
    q3, v3 = retime(q, v, DT, 50, 1.6 * DT)
    np.testing.assert_allclose(q3, q, atol=1e-15)
    np.testing.assert_allclose(v3, v / 1.6, atol=1e-12)
    # fewer steps: faster, still from the start to the goal, on the path
    q4, v4 = retime(q, v, DT, 30, DT)
    np.testing.assert_allclose(q4[[0, -1]], q[[0, -1]], atol=1e-15)
    s = fraction(q4)
    np.testing.assert_allclose(s, np.repeat(s[:, :1], s.shape[1], axis=1), atol=1e-12)
    assert np.max(np.abs(v4)) == pytest.approx(np.max(np.abs(v)) * 50 / 30, rel=0.02)


def test_upsample_is_the_same_motion_on_the_half_grid() -> None:
    q, v = trapezoidal(Q_START, Q_GOAL, 40, 2 * DT)
    qf, vf = upsample(q, v, 2 * DT, 2)
    assert qf.shape == (81, 6) and vf.shape == (81, 6)
    np.testing.assert_allclose(qf[::2], q, atol=1e-12)
    np.testing.assert_array_equal(vf[::2], v)
    # the new midpoints: constant acceleration over each old segment
    a = np.diff(v, axis=0) / (2 * DT)
    np.testing.assert_allclose(qf[1::2], q[:-1] + v[:-1] * DT + 0.5 * a * DT**2, atol=1e-12)
    np.testing.assert_allclose(vf[1::2], (v[:-1] + v[1:]) / 2, atol=1e-12)
    # and the trapezoidal rule on the new grid
    np.testing.assert_allclose(qf[1:], qf[:-1] + (vf[:-1] + vf[1:]) * DT / 2, atol=1e-12)
    # the accelerations are the old segments', twice each
    np.testing.assert_allclose(np.diff(vf, axis=0) / DT, np.repeat(a, 2, axis=0), atol=1e-9)


def test_upsample_by_one_is_the_identity() -> None:
    q, v = trapezoidal(Q_START, Q_GOAL, 10, DT)
    qf, vf = upsample(q, v, DT, 1)
    np.testing.assert_array_equal(qf, q)
    np.testing.assert_array_equal(vf, v)


# --- the SQP at a fixed horizon -------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["osqp", "piqp"])
def test_sqp_far_below_the_bound_is_not_feasible(ctx: PlannerContext, solver: str) -> None:
    problem = free_problem(ctx, SQP_DT, solver)
    for factor in (0.3, 0.6):
        h = math.ceil(factor * bound(ctx) / SQP_DT)
        q0, v0 = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
        r = solve_horizon(problem, h, q0, v0)
        assert r.status in ("infeasible", "no_convergence"), (factor, r.status)
        assert not r.feasible
        assert r.horizon == h and r.iterations >= 1


@pytest.mark.parametrize("solver", ["osqp", "piqp"])
def test_sqp_at_one_and_a_half_times_the_bound_is_feasible(ctx: PlannerContext, solver: str) -> None:
    problem = free_problem(ctx, SQP_DT, solver)
    h = math.ceil(1.5 * bound(ctx) / SQP_DT)
    q0, v0 = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
    r = solve_horizon(problem, h, q0, v0)
    assert r.status == "feasible" and r.feasible
    assert r.q.shape == (h + 1, 6) and r.v.shape == (h + 1, 6) and r.t_step == SQP_DT
    np.testing.assert_allclose(r.v[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(r.v[-1], 0.0, atol=1e-6)
    model = ctx.model
    pos, ang, free = problem.start.errors(model.fk(r.q[0]))
    assert pos <= POS_TOL == 4e-4 and ang <= ANGLE_TOL == 1.5e-3 and abs(free) <= 0.5 + 1e-9
    pos, ang, free = problem.goal.errors(model.fk(r.q[-1]))
    assert pos <= 5e-4 and ang <= 2e-3 and abs(free) <= 0.5 + 1e-9
    # within the limits (at the planning margin) and consistent with the dynamics to the QP's tolerance
    assert np.all(np.abs(r.v) <= ctx.cfg.v_max * 1.001)
    assert np.all(np.abs(np.diff(r.v, axis=0)) / SQP_DT <= ctx.cfg.a_max * 1.01)
    # (the end waypoints may have been projected onto their sets after the QP, by at most PROJECT_ACCEPT)
    residual = np.abs(r.q[1:] - r.q[:-1] - (r.v[:-1] + r.v[1:]) * SQP_DT / 2)
    assert np.max(residual[1:-1]) < 1e-4
    assert np.max(residual) < PROJECT_ACCEPT + 1e-4
    assert np.all(r.q >= model.q_min - 1e-6) and np.all(r.q <= model.q_max + 1e-6)
    assert r.violations is not None and r.violations.ok


def test_an_obstacle_row_once_in_a_horizons_qp_stays_in_it(ctx: PlannerContext) -> None:
    # a floor the gripper passes 0.35-0.7 m above: the first QP has the rows within FIRST_REACH; later
    # steps are small (screening by how far the points moved would drop the far ones again)
    problem = free_problem(ctx, SQP_DT, floor=-0.2)
    h = math.ceil(1.5 * bound(ctx) / SQP_DT)
    q, _ = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
    hqp = HorizonQP(problem, h)
    first = linearize(problem, q)
    hqp.qp(q, 0.4, first)
    in_first = hqp.screened.copy()
    lower = (first.r - first.pos[:, : problem.n_points, 2]).ravel()
    assert in_first.any() and not in_first.all()
    assert np.array_equal(in_first, lower > -FIRST_REACH)
    assert (in_first & (lower < -SCREEN)).any()  # rows that plain screening would leave out
    q2 = q.copy()
    q2[1:-1] += 1e-4  # a tiny step: no row is within twice what the points moved
    hqp.qp(q2, 0.4)
    assert np.all(hqp.screened[in_first])
    # (in the QP: those of them that could bind within its bounds, ``test_a_qp_leaves_out_...``)
    assert 0 < hqp._ineq.shape[0] - hqp.st.n_fixed <= int(hqp.screened.sum())


def bumped_problem(ctx: PlannerContext, rise: float) -> tuple[MotionProblem, np.ndarray]:
    """``free_problem`` over a floor with a block under the middle of the straight path whose requirement is
    ``rise`` m above the gripper's lowest point there, and that path (a QP from it must lift the gripper)."""
    free = free_problem(ctx, SQP_DT, floor=-0.2)
    h = math.ceil(1.5 * bound(ctx) / SQP_DT)
    q, _ = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
    mid = ctx.model.point_positions(q[h // 2][None], ctx.gripper_points)[0]
    n = 121
    hm = HeightMap(np.array([-1.2, -1.2]), 0.02, np.full((n, n), -0.2), np.ones((n, n), dtype=bool))
    xs = hm.origin[0] + np.arange(n) * hm.cell
    near = np.hypot(xs[None, :] - mid[:, 0].mean(), xs[:, None] - mid[:, 1].mean()) < 0.15
    z = np.where(near, mid[:, 2].min() + rise - ctx.cfg.clearance, -0.2)
    hm = HeightMap(hm.origin, hm.cell, z, hm.observed)
    t0 = ctx.model.fk(Q_START)
    obstacles = build_obstacles(hm, np.zeros((n, n), dtype=bool), t0, np.full(len(ctx.gripper_points), -1.0),
                                np.zeros((0, 6)), ctx.cfg.clearance, pick_radius=ctx.cfg.gripper_half_width + 0.03)
    return dataclasses.replace(free, obstacles=obstacles), q


@pytest.mark.parametrize(("rise", "trust"), [(-0.3, 0.1), (-0.05, 0.05), (0.03, 0.4), (0.03, 0.2), (0.08, 0.4)])
def test_a_qp_leaves_out_only_rows_that_hold_wherever_its_bounds_let_the_arm_go(
        ctx: PlannerContext, rise: float, trust: float, monkeypatch: pytest.MonkeyPatch) -> None:
    # the same QP with every screened row and without the ones that hold at every point of its trust region
    # and joint limits: no more rows, the same solution, and that solution keeps every row left out (over a
    # block the path runs through, rows bind: the QP lifts the gripper over it)
    from gomp_ros.core import sqp
    from gomp_ros.core.qp import PIQPSolver

    problem, q = bumped_problem(ctx, rise)
    h = len(q) - 1
    lin = linearize(problem, q)
    solved, margins = {}, (sqp.IMPLIED_MARGIN, math.inf)  # (an infinite margin keeps every screened row)
    for margin in margins:
        monkeypatch.setattr(sqp, "IMPLIED_MARGIN", margin)
        data = HorizonQP(problem, h).qp(q, trust, lin)
        solver = PIQPSolver()
        solver.setup(data)
        sol = solver.solve()
        assert sol.solved
        solved[margin] = data, sol.x
    (few, x_few), (every, x_every) = (solved[m] for m in margins)
    n_fixed = HorizonQP(problem, h).st.n_fixed
    assert few.ineq.shape[0] <= every.ineq.shape[0]
    if rise < 0:
        assert few.ineq.shape[0] < every.ineq.shape[0]  # (rows far from binding within the trust region)
    np.testing.assert_allclose(x_few, x_every, atol=1e-4)
    rows = every.ineq.csc(every.ineq_data).tocsr()[n_fixed:]
    assert (rows @ x_few >= every.g_l[n_fixed:] - 1e-5).all()
    # the rows left out are exactly those whose least value over the QP's bounds meets them
    lo, hi = np.maximum(every.x_l, -1e9), np.minimum(every.x_u, 1e9)
    least = rows.maximum(0) @ lo + rows.minimum(0) @ hi
    assert few.ineq.shape[0] - n_fixed == int((least < every.g_l[n_fixed:] + 1e-6).sum())
    if rise > 0:
        assert (rows @ x_every - every.g_l[n_fixed:] < 1e-4).any()  # some row binds at the solution


def test_the_multistage_kkt_backend_solves_a_horizons_qp_as_the_general_one(ctx: PlannerContext) -> None:
    # PIQP's multistage backend relies on the stage-wise layout (a block-banded KKT system); on the same
    # QP (floor rows, pose rows, limits) it must find what the general sparse backend finds
    from gomp_ros.core.qp import PIQPSolver

    problem = free_problem(ctx, SQP_DT, floor=-0.2)
    h = math.ceil(1.2 * bound(ctx) / SQP_DT)
    q, v = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
    data = HorizonQP(problem, h).qp(q, 0.4, linearize(problem, q))
    solutions = []
    for kkt in ("sparse_multistage", "sparse_ldlt_cond"):
        solver = PIQPSolver(kkt=kkt)
        solver.setup(data)
        sol = solver.solve()
        assert sol.solved, kkt
        solutions.append(sol.x)
    np.testing.assert_allclose(solutions[0], solutions[1], atol=1e-4)
    qs, vs = stage_layout(solutions[0], problem.n)
    np.testing.assert_allclose(qs[0], q[0], atol=0.4)  # within the trust region
    assert np.abs(vs[0]).max() < 1e-6 and np.abs(vs[-1]).max() < 1e-6  # rest to rest


def test_sqp_past_its_deadline_times_out(ctx: PlannerContext) -> None:
    problem = free_problem(ctx, SQP_DT)
    h = math.ceil(1.5 * bound(ctx) / SQP_DT)
    q0, v0 = smooth_path([Q_START, Q_GOAL], h, SQP_DT)
    r = solve_horizon(problem, h, q0, v0, deadline=time.monotonic() - 1.0)
    assert r.status == "timed_out" and not r.feasible and r.q is None


# --- the horizon search ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def search(ctx: PlannerContext):
    return minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0)


def test_minimize_horizon_reaches_its_own_bound(ctx: PlannerContext, search) -> None:
    best = search.best
    assert best is not None and best.feasible and not search.timed_out
    assert best.t_step == pytest.approx(FACTOR * DT)  # the search grid, a multiple of the controller's
    duration = best.horizon * best.t_step
    own = bang_bang_time(best.q[0], best.q[-1], ctx.cfg.v_max, ctx.cfg.a_max)
    assert own <= duration <= 1.05 * own
    # not above the nominal end points' bound either (the free rotations can only help)
    assert duration <= 1.05 * bound(ctx)
    # that close to the bound the limits are active: met, not exceeded
    v_ratio = np.max(np.abs(best.v) / ctx.cfg.v_max)
    a_ratio = np.max(np.abs(np.diff(best.v, axis=0)) / best.t_step / ctx.cfg.a_max)
    assert 0.9 < max(v_ratio, a_ratio)
    assert v_ratio <= 1.0 and a_ratio <= 1.0 + 1e-3


def test_minimize_horizon_bookkeeping(search) -> None:
    best = search.best
    tried = search.tried
    assert tried and all(isinstance(h, int) and isinstance(ok, bool) for h, ok in tried)
    # horizons are reported on the controller's grid; the best is the shortest feasible one
    assert (FACTOR * best.horizon, True) in tried
    assert FACTOR * best.horizon == min(h for h, ok in tried if ok)
    assert all(h < FACTOR * best.horizon for h, ok in tried if not ok)
    assert len(search.history) == sum(ok for _, ok in tried)
    assert search.history[-1] is best
    assert search.stats["horizons"] == len(tried)


def test_bisection_stops_where_it_is_told(ctx: PlannerContext, search) -> None:
    problem = free_problem(ctx, DT)
    coarse = dataclasses.replace(problem, t_step=search.best.t_step)
    first = search.history[0]  # feasible, well above the bound
    lo = first.horizon // 2
    runs = _Search(time.monotonic() + 30.0, DT)
    best, got_lo = runs.bisect(coarse, first, lo, first.horizon, stop=lambda lo: True)
    assert best is first and got_lo == lo and not runs.out.tried
    # told to stop once the largest infeasible horizon passes a mark: it never bisects past it
    mark = (lo + first.horizon) // 2
    runs = _Search(time.monotonic() + 30.0, DT)
    best, got_lo = runs.bisect(coarse, first, lo, first.horizon, stop=lambda lo: lo >= mark)
    assert best.feasible and best.horizon <= first.horizon and (got_lo >= mark or best.horizon - got_lo <= 1)


def test_minimize_horizon_with_a_beat_it_can_reach_is_unchanged(ctx: PlannerContext, search) -> None:
    minimal = search.best.horizon * search.best.t_step
    same = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0,
                            beat=1.5 * minimal)
    assert same.tried == search.tried and "settled" not in same.stats
    np.testing.assert_array_equal(same.best.q, search.best.q)


def _copy(search: SearchResult) -> SearchResult:
    return dataclasses.replace(search, tried=list(search.tried), history=list(search.history),
                               stats=dict(search.stats))


def duration(r) -> float:
    return r.horizon * r.t_step


def test_repair_takes_the_shortest_longer_motion_the_check_accepts(ctx: PlannerContext, search) -> None:
    out = _copy(search)
    best = out.best
    # a check that takes nothing shorter than 3 % above the best (the best's own re-solve included)
    floor = 1.03 * duration(best)
    got = repair(free_problem(ctx, DT), out, time.monotonic() + 30.0, lambda r: duration(r) >= floor - 1e-9)
    assert got is not None and got.feasible and out.best is got
    assert duration(got) >= floor - 1e-9
    # the shortest such horizon on the search's grid: at most GALLOP (rounded up a step) above the best
    assert got.t_step == pytest.approx(best.t_step)
    assert got.horizon <= max(best.horizon + 1, math.ceil(GALLOP * best.horizon))
    # every run is in the bookkeeping: the re-solves at the best's duration first (the search's grid, then the
    # controller's)
    assert out.tried[: len(search.tried)] == search.tried
    assert [h for h, _ in out.tried[len(search.tried): len(search.tried) + 2]] == [FACTOR * best.horizon] * 2
    assert out.stats["horizons"] == len(out.tried)
    assert got in out.history and [duration(r) for r in out.history] == sorted(
        (duration(r) for r in out.history), reverse=True)


def test_repair_re_solves_with_swept_heights_on_the_search_grid_first(ctx: PlannerContext, search) -> None:
    out = _copy(search)
    best = out.best
    # a check that takes anything but the motion that failed: the first try, the same horizon on the search's
    # grid, re-solved with the heights between its waypoints (one run)
    got = repair(free_problem(ctx, DT), out, time.monotonic() + 30.0, lambda r: r is not best)
    assert got is not None and got is not best and out.best is got
    assert got.t_step == pytest.approx(best.t_step) and got.horizon == best.horizon
    assert len(out.tried) == len(search.tried) + 1


def test_repair_re_solves_on_the_controller_grid_next(ctx: PlannerContext, search) -> None:
    out = _copy(search)
    best = out.best
    # a check that only takes motions constrained at every controller step
    got = repair(free_problem(ctx, DT), out, time.monotonic() + 30.0, lambda r: r.t_step == pytest.approx(DT))
    assert got is not None and got.t_step == pytest.approx(DT)
    assert got.horizon == FACTOR * best.horizon  # the same duration
    assert len(out.tried) == len(search.tried) + 2
    # without the search's grid first (a failure of the robot's bodies, not of the planner's points): one run
    out = _copy(search)
    got = repair(free_problem(ctx, DT), out, time.monotonic() + 30.0, lambda r: r.t_step == pytest.approx(DT),
                 swept_grid=False)
    assert got is not None and got.t_step == pytest.approx(DT) and got.horizon == FACTOR * best.horizon
    assert len(out.tried) == len(search.tried) + 1


def test_repair_with_a_controller_as_coarse_as_the_search_grid(ctx: PlannerContext) -> None:
    # a 16 ms controller: the search runs on its grid, so the re-solve has the best's own horizon and step
    dt = 0.016
    out = minimize_horizon(free_problem(ctx, dt), Q_START, Q_GOAL, [], time.monotonic() + 30.0)
    best = out.best
    assert best.t_step == pytest.approx(dt)
    got = repair(free_problem(ctx, dt), out, time.monotonic() + 30.0, lambda r: r is not best)
    assert got is not None and got is not best and got.horizon == best.horizon
    assert sum(r is got for r in out.history) == 1


def test_repair_gives_up_after_a_bounded_number_of_runs(ctx: PlannerContext, search) -> None:
    out = _copy(search)
    best = out.best
    assert repair(free_problem(ctx, DT), out, time.monotonic() + 30.0, lambda r: False) is None
    assert out.best is best  # unchanged
    runs = len(out.tried) - len(search.tried)
    assert 2 <= runs <= 2 + 2 * REPAIR_TRIES


def test_minimize_horizon_past_its_deadline(ctx: PlannerContext) -> None:
    out = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() - 1.0)
    assert out.best is None and out.timed_out
    assert out.tried and not any(ok for _, ok in out.tried)


def test_the_search_grid_keeps_the_fastest_joints_step() -> None:
    assert search_factor(0.008, np.full(6, np.pi)) == 3  # 24 ms at the UR5's period and speed
    assert search_factor(0.008, np.full(6, 1.05)) == 9  # 72 ms at UR's default speed
    assert search_factor(0.002, np.full(6, np.pi)) == 12  # 24 ms at 500 Hz
    for dt, v in ((0.008, np.pi), (0.008, 1.05), (0.002, 2.0), (0.03, np.pi)):
        k = search_factor(dt, np.full(6, v))
        assert k == 1 or k * dt * v <= STEP_TRAVEL + 1e-12  # (a period longer than the step: the period)
        assert (k + 1) * dt * v > STEP_TRAVEL


def test_minimize_horizon_with_a_coarse_controller(ctx: PlannerContext) -> None:
    # a controller period so long that a multiple of it would pass STEP_TRAVEL: the search runs on it
    dt = 0.8 * STEP_TRAVEL / float(np.max(ctx.cfg.v_max))
    assert search_factor(dt, ctx.cfg.v_max) == 1
    problem = dataclasses.replace(free_problem(ctx, DT), t_step=dt)
    out = minimize_horizon(problem, Q_START, Q_GOAL, [], time.monotonic() + 30.0)
    assert out.best is not None and out.best.t_step == pytest.approx(dt)
    assert (out.best.horizon, True) in out.tried
    own = bang_bang_time(out.best.q[0], out.best.q[-1], ctx.cfg.v_max, ctx.cfg.a_max)
    assert own <= out.best.horizon * dt <= 1.05 * own


def test_adapt_bends_a_neighbouring_trajectory_onto_new_end_points():
    from gomp_ros.core.timeopt import ADAPT_REACH, adapt, smooth_path

    q, v = smooth_path([np.zeros(6), np.full(6, 1.0)], 40, 0.024)
    new_start, new_goal = np.full(6, 0.1), np.full(6, 0.8)
    qa, va, reach = adapt(q, v, 0.024, new_start, new_goal)
    assert reach == pytest.approx(0.2)
    np.testing.assert_allclose(qa[0], new_start)
    np.testing.assert_allclose(qa[-1], new_goal)
    assert np.all(va[0] == 0.0) and np.all(va[-1] == 0.0)
    # the shape survives: the bent path differs from the original by at most the end offsets
    assert np.abs(qa - q).max() <= 0.2 + 1e-12
    assert adapt(q, v, 0.024, np.zeros(6), np.full(6, 1.0 + ADAPT_REACH + 0.01)) is None


def test_adapt_shifts_joints_that_are_whole_turns_away():
    from gomp_ros.core.timeopt import adapt, smooth_path

    q, v = smooth_path([np.zeros(6), np.full(6, 1.0)], 40, 0.024)
    turn = np.zeros(6)
    turn[0] = 2 * np.pi
    lo, hi = np.full(6, -2 * np.pi), np.full(6, 3 * np.pi)
    qa, _, reach = adapt(q, v, 0.024, turn + 0.05, np.full(6, 1.0) + turn, lo, hi)
    assert reach == pytest.approx(0.05)
    np.testing.assert_allclose(qa[:, 0], q[:, 0] + 2 * np.pi + 0.05 * (1 - np.linspace(0, 1, len(q))), atol=1e-12)
    # a shift that would leave the limits is not made: then the ends are simply too far
    assert adapt(q, v, 0.024, turn + 0.05, np.full(6, 1.0) + turn, lo, np.full(6, 6.5)) is None
    # without limits nothing is shifted
    assert adapt(q, v, 0.024, turn + 0.05, np.full(6, 1.0) + turn) is None



def test_the_arm_comes_out_of_the_table(ctx: PlannerContext) -> None:
    """An initial guess that dips the wrist and the gripper's body into the table half way (through a via 32 cm
    lower than both ends): with the robot's spheres as rows, the SQP's motion keeps every fine sphere of the
    arm and the gripper the robot's clearance above the table (z = 0)."""
    from gomp_ros.core.endpoints import nearest_branch
    from gomp_ros.core.sqp import OBSTACLE_TOL

    down = np.diag([1.0, -1.0, -1.0])  # TCP z (the approach) down
    poses = []
    for y, z in ((-0.25, 0.2), (0.0, -0.12), (0.25, 0.2)):
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = down, (0.45, y, z)
        poses.append(t)
    ref = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
    ends = [nearest_branch(ctx, poses[0], ref)[0]]
    via = nearest_branch(ctx, poses[1], ends[0])[0]
    ends.append(nearest_branch(ctx, poses[2], via)[0])
    base = free_problem(ctx, SQP_DT)
    problem = dataclasses.replace(base, start=PoseSet(down, poses[0][:3, 3], 0, 0.5),
                                  goal=PoseSet(down, poses[2][:3, 3], 2, 0.5), arm=ctx.arm)
    assert ctx.arm.depth(np.array(ends), problem.obstacles).max() <= 0.0  # the ends are clear
    q0, v0 = smooth_path([ends[0], via, ends[1]], 60, SQP_DT)
    assert ctx.arm.depth(q0, problem.obstacles).max() > 0.05  # the guess is well into the table
    r = solve_horizon(problem, 60, q0, v0)
    assert r.feasible, r.status
    spheres = ctx.arm.spheres
    lowest = float(ctx.model.point_positions(r.q, spheres.fine_points())[..., 2].min()) - spheres.delta
    assert lowest >= problem.obstacles.sphere_clearance - OBSTACLE_TOL


def test_clear_path_says_what_the_violations_say(ctx: PlannerContext) -> None:
    """``sqp.clear_path`` (the search's test of the straight initial path, its parts in turn) is True exactly
    when ``violations`` has the obstacle, box and arm parts all <= 0: on a clear path, one whose gripper points
    go through a floor, one whose points pass through a static box, and one where only the forearm meets a box
    (the points clear: the robot's spheres decide)."""
    base = dataclasses.replace(free_problem(ctx, SQP_DT), arm=ctx.arm)
    q, _ = smooth_path([Q_START, Q_GOAL], 64, SQP_DT)
    mid = len(q) // 2
    tcp = ctx.model.fk(q[mid])[:3, 3]
    elbow = ctx.model.fk_frame(q[mid], "forearm_link")[:3, 3]
    cases = {
        "clear": base,
        "floor": free_problem(ctx, SQP_DT, floor=float(tcp[2]) + 0.05),
        "box at the TCP": dataclasses.replace(base, obstacles=dataclasses.replace(
            base.obstacles, boxes=np.array([[*tcp, 0.05, 0.05, 0.05]]))),
        "box at the elbow": dataclasses.replace(base, obstacles=dataclasses.replace(
            base.obstacles, boxes=np.array([[*elbow, 0.04, 0.04, 0.04]]))),
    }
    seen = {}
    for name, problem in cases.items():
        v = violations(problem, q)
        assert clear_path(problem, q) == (max(v.obstacle, v.box, v.arm) <= 0.0), name
        seen[name] = (v.obstacle <= 0.0, v.box <= 0.0, v.arm <= 0.0)
    assert seen["clear"] == (True, True, True)
    assert not seen["floor"][0] and not seen["box at the TCP"][1]
    assert seen["box at the elbow"] == (True, True, False)


def test_a_guess_whose_path_is_blocked_at_every_horizon_is_given_up(ctx: PlannerContext) -> None:
    """A floor far above the robot: the first QP is infeasible at the guess, at every horizon the bracket
    tries. A longer horizon follows the same path: after BLOCKED_GUESSES of them the search gives up, it does
    not grow the horizon to MAX_DURATION."""
    out = minimize_horizon(free_problem(ctx, DT, floor=2.0), Q_START, Q_GOAL, [], time.monotonic() + 30.0)
    assert out.best is None and not out.timed_out
    assert len(out.tried) == BLOCKED_GUESSES and not any(ok for _, ok in out.tried)
    assert out.stats["blocked_guess"] == 1.0
    assert max(h for h, _ in out.tried) * DT < 0.5 * MAX_DURATION


def test_when_a_guess_is_blocked_the_next_one_is_tried_at_the_same_horizon(ctx: PlannerContext) -> None:
    """Several initial guesses: the first through a via past a joint limit (its first QP is infeasible at the
    guess), the second the straight path. The search does not give up with the first: at the first horizon it
    tries the second, which gets out; a third is never worked out."""
    blocked = Q_START.copy()
    blocked[0] = ctx.model.q_max[0] + 1.0

    def guesses():
        yield [blocked]
        yield []
        raise AssertionError("a guess worked out though one before it got out")

    out = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, guesses, time.monotonic() + 30.0)
    assert out.best is not None and out.stats["guess"] == 1.0
    (h0, first), (h1, second) = out.tried[:2]
    assert h0 == h1 and not first and second
    alone = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0)
    assert out.best.horizon == alone.best.horizon  # the same search as with the straight path alone


def test_a_search_is_infeasible_only_when_no_guess_gets_out(ctx: PlannerContext) -> None:
    """Every guess blocked (a floor far above the robot): each is given up after BLOCKED_GUESSES horizons."""
    out = minimize_horizon(free_problem(ctx, DT, floor=2.0), Q_START, Q_GOAL, lambda: iter([[], [Q_START]]),
                           time.monotonic() + 30.0)
    assert out.best is None and out.stats["blocked_guess"] == 1.0
    assert len(out.tried) == 2 * BLOCKED_GUESSES


# a via 2 rad round the base joint from the start: the bracket's first horizons are too short for the path
# through it (infeasible), a longer one gets out
DETOUR = Q_START + np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_a_capped_bracket_does_not_grow_past_its_cap(ctx: PlannerContext) -> None:
    """``cap``: the bracket's growth stops at the longest horizon within it. Between its first two horizons
    (both infeasible without a cap), it tries the longest horizon within the cap after the first, and when
    that does not get out either the search ends with no result (``capped``); within a step of the first, it
    ends after the first. Its first horizon is the one tried without a cap."""
    def run(cap: float) -> SearchResult:
        return minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [DETOUR], time.monotonic() + 30.0,
                                cap=cap)

    full = run(math.inf)
    (h0, ok0), (h1, ok1) = full.tried[:2]
    assert not ok0 and not ok1 and full.best is not None and "capped" not in full.stats
    step = FACTOR * DT
    first = run(h0 * DT + 0.5 * step)  # (no horizon of the search's grid above the first within it)
    assert first.tried == full.tried[:1] and first.best is None
    assert first.stats["capped"] == pytest.approx(h0 * DT + 0.5 * step)
    cap = h1 * DT - 0.5 * step  # (the longest horizon within it is one step below the second)
    between = run(cap)
    assert between.tried[0] == full.tried[0] and between.tried[1][0] == h1 - FACTOR
    if between.best is None:
        assert between.stats["capped"] == pytest.approx(cap) and len(between.tried) == 2
    else:  # (got out there: searched on below it, as without the cap)
        assert between.tried[1][1] and duration(between.best) <= cap + 1e-9
    assert all(h * DT <= cap + 1e-9 for h, _ in between.tried)
    # a cap the bracket reaches before it gets out changes nothing
    same = run(max(h for h, _ in full.tried) * DT)
    assert same.tried == full.tried and "capped" not in same.stats


def test_a_bracket_run_above_the_cap_gets_fewer_iterations(ctx: PlannerContext,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """A bracket horizon longer than ``cap`` (a motion found there loses to it) is tried with at most
    ABOVE_CAP_ITERATIONS SQP iterations a run; the one within the cap tried next, and every run without a cap,
    with the bracket's own (MAX_ITERATIONS)."""
    import gomp_ros.core.timeopt as timeopt

    runs: list[tuple[int, int, int]] = []  # (horizon, iterations allowed, iterations taken)

    def spy(problem, horizon, q0, v0, deadline=math.inf, max_iterations=MAX_ITERATIONS):
        r = solve_horizon(problem, horizon, q0, v0, deadline, max_iterations)
        runs.append((horizon, max_iterations, r.iterations))
        return r

    monkeypatch.setattr(timeopt, "solve_horizon", spy)
    assert ABOVE_CAP_ITERATIONS < MAX_ITERATIONS
    full = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [DETOUR], time.monotonic() + 30.0)
    assert all(allowed == MAX_ITERATIONS for _, allowed, _ in runs[:2])
    (h0, _), (h1, _) = full.tried[:2]
    runs.clear()
    cap = h1 * DT - 0.5 * FACTOR * DT  # (above the first horizon, below the second)
    minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [DETOUR], time.monotonic() + 30.0, cap=cap)
    coarse_step = FACTOR * DT
    first, second = runs[0], runs[1]
    assert first[0] * coarse_step == pytest.approx(h0 * DT) and first[1] == MAX_ITERATIONS  # (h0 within the cap)
    assert second[0] * coarse_step <= cap + 1e-9 and second[1] == MAX_ITERATIONS
    runs.clear()
    below = h0 * DT - 0.5 * FACTOR * DT  # (the first horizon already above it)
    out = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [DETOUR], time.monotonic() + 30.0, cap=below)
    assert runs[0][1] == ABOVE_CAP_ITERATIONS and runs[0][2] <= ABOVE_CAP_ITERATIONS
    assert out.best is None and out.stats["capped"] == pytest.approx(below)


def test_a_bracket_that_got_out_above_its_cap_tries_nothing_above_it(ctx: PlannerContext,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A bracket whose first horizon got out above ``cap`` (a motion there loses to it): after the try at its
    motion's own end points' bound fails, the tries a step and a few percent above that bound are made only within
    ``cap``; told a ``beat`` within ``cap`` too (as a request's later waves are), the search then ends at the
    bracket's motion, settled, the step above the bound what it left open. A cap that takes in the step above
    the bound changes nothing: it is tried, and found, as without a cap."""
    import gomp_ros.core.timeopt as timeopt

    blocked: set[int] = set()  # (horizons made infeasible: a cell whose bound is a step too tight)

    def spy(problem, horizon, q0, v0, deadline=math.inf, max_iterations=MAX_ITERATIONS):
        if horizon in blocked:
            return SQPResult("infeasible", horizon, problem.t_step, iterations=1)
        return solve_horizon(problem, horizon, q0, v0, deadline, max_iterations)

    monkeypatch.setattr(timeopt, "solve_horizon", spy)

    def run(**kw) -> SearchResult:
        return minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0, **kw)

    step = FACTOR * DT
    alone = run()
    assert alone.best is not None and len(alone.tried) == 2 and all(ok for _, ok in alone.tried)
    own = alone.best.horizon  # (the bracket's first horizon got out; its own end points' bound was feasible)
    first = alone.tried[0][0]
    assert first > (own + 2) * FACTOR
    blocked.add(own)
    tight = run()  # (the bound fails: the step above it is tried and found)
    assert tight.tried == [(first, True), (own * FACTOR, False), ((own + 1) * FACTOR, True)]
    cap = (own + 0.5) * step  # (the bound within it, the step above not)
    capped = run(cap=cap, beat=cap)
    assert capped.tried == [(first, True), (own * FACTOR, False)]
    assert capped.best is not None and capped.best.horizon * FACTOR == first
    assert capped.stats.get("settled") and capped.stats["open_from"] == pytest.approx((own + 1) * step)
    wider = (own + 1.5) * step  # (the step above the bound within it)
    same = run(cap=wider, beat=wider)
    assert same.tried == tight.tried and same.best.horizon == own + 1 and not same.stats.get("settled")


def test_a_bisection_whose_middle_is_above_the_cap_tries_the_longest_horizon_within_it(
        ctx: PlannerContext) -> None:
    """``_Search.bisect``'s ``top`` (a search's ``cap``): while the gap's middle is above it, it is tried instead of
    the middle. Between the bound (feasible) and the bracket's motion, with ``top`` the bound and ``stop`` a beat
    half a step above it: one run, at the bound, where halving takes two or more (the middle first, then down to
    the bound), the same motion; a ``top`` at the gap's lower end changes nothing."""
    alone = minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0)
    assert alone.best is not None and len(alone.history) == 2
    bracket, own = alone.history[0], alone.best.horizon  # (the bracket's first motion, then its own bound's)
    assert bracket.horizon >= own + 3
    coarse = dataclasses.replace(free_problem(ctx, DT), t_step=FACTOR * DT)
    beat = (own + 0.5) * coarse.t_step

    def halve(top: int | None) -> tuple[list[int], int, int]:
        search = _Search(time.monotonic() + 30.0, DT)
        best, lo = search.bisect(coarse, bracket, own - 1, bracket.horizon, top=top,
                                 stop=lambda lo: (lo + 1) * coarse.t_step > beat + 1e-9)
        return [h // FACTOR for h, _ in search.out.tried], best.horizon, lo

    plain = halve(None)
    assert plain[0][0] == (own - 1 + bracket.horizon) // 2 and plain[0][-1] == own and len(plain[0]) >= 2
    assert halve(own) == ([own], own, own - 1) and plain[1:] == (own, own - 1)
    assert halve(own - 1) == plain  # (no horizon above it: as without one)


def test_the_same_search_gives_the_same_answer(ctx: PlannerContext, search) -> None:
    """No choice of the search depends on a clock: with a warm start (a neighbour's motion, bent) and a bound
    to beat, twice the same horizons tried and the same motion."""
    src = search.best
    shifted = src.q + np.linspace(0.0, 0.05, len(src.q))[:, None]
    warm = [(shifted, src.v, src.t_step)]
    runs = [minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0, warm=warm,
                             beat=src.horizon * src.t_step) for _ in range(2)]
    assert runs[0].stats.get("warm") == 1.0
    assert runs[0].tried == runs[1].tried
    np.testing.assert_array_equal(runs[0].best.q, runs[1].best.q)


def test_the_searchs_seed_does_not_depend_on_beat(ctx: PlannerContext, search) -> None:
    """``seed``, what later candidates warm-start from, is the motion the search had before any choice that
    depends on ``beat``: the same whether the bound lets the warm start try its end points' bound or not."""
    src = search.best
    warm = [(src.q + np.linspace(0.0, 0.05, len(src.q))[:, None], src.v, src.t_step)]
    bounds = (math.inf, 1.5 * src.horizon * src.t_step, 0.5 * src.horizon * src.t_step)
    runs = [minimize_horizon(free_problem(ctx, DT), Q_START, Q_GOAL, [], time.monotonic() + 30.0, warm=warm,
                             beat=b) for b in bounds]
    assert all(r.stats.get("warm") == 1.0 for r in runs)
    assert len(runs[2].tried) < len(runs[0].tried)  # the bound changed what was tried
    for r in runs:
        assert r.seed is not None
        np.testing.assert_array_equal(r.seed.q, runs[0].seed.q)


@pytest.mark.parametrize("warmed", [False, True])
def test_a_search_stopped_for_beat_stops_the_same_against_any_beat_below_what_it_left_open(
        ctx: PlannerContext, search, warmed: bool) -> None:
    """``stats['open_from']``: the shortest horizon a search stopped for ``beat`` left open. Against any beat
    below it the same search makes the same runs and ends at the same motion (what lets a pool keep such an
    outcome when the motion that stopped it fails its check and a slower one becomes the fastest); against one
    above it, it goes on. Without a warm start: over a block 30 cm high whose own end points' bound is
    infeasible (the bisection is cut); with one: the try at its end points' bound is left out."""
    src = search.best
    if warmed:
        problem, warm = free_problem(ctx, DT), [(src.q + np.linspace(0.0, 0.05, len(src.q))[:, None], src.v,
                                                 src.t_step)]
    else:
        problem, warm = dataclasses.replace(bumped_problem(ctx, 0.3)[0], t_step=DT), None

    def run(beat: float) -> SearchResult:
        return minimize_horizon(problem, Q_START, Q_GOAL, [], time.monotonic() + 30.0, warm=warm, beat=beat)

    full = run(math.inf)
    stopped = run(0.8 * duration(full.best))
    assert stopped.stats.get("settled") == 1.0 and bool(stopped.stats.get("warm")) == warmed
    assert "settled" not in full.stats and "open_from" not in full.stats
    open_from = stopped.stats["open_from"]
    assert 0.8 * duration(full.best) < open_from <= duration(full.best) + 1e-9 < duration(stopped.best)
    for beat in (0.5 * duration(full.best), open_from - 1e-3):
        same = run(beat)
        assert same.tried == stopped.tried and same.stats["open_from"] == open_from
        np.testing.assert_array_equal(same.best.q, stopped.best.q)
    further = run(open_from)  # (a motion as fast as the one left open could tie it: searched for)
    assert len(further.tried) > len(stopped.tried) and duration(further.best) < duration(stopped.best)
