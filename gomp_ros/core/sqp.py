"""GOMP's sequential QP at a fixed horizon H (paper, section IV).

x = [q_0 ... q_H, v_0 ... v_H] (row-major, n joints each). The objective is the sum of squared
accelerations scaled by the limits, (v_{i+1} - v_i) / (a_max t_step), so OSQP sees O(1) numbers. Dynamics
use the trapezoidal rule q_{i+1} = q_i + (v_i + v_{i+1}) t_step / 2 (piecewise-constant acceleration), which
the controller's cubic interpolation reproduces exactly (forward Euler overshoots 4x there). Pose-set and
obstacle rows are re-linearized each iteration inside a trust region on q.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from gomp_ros.core.arm import ArmModel, ArmRows
from gomp_ros.core.obstacles import ObstacleModel
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.qp import INF, Pattern, QPData, make_solver
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.sqp_kernels import select_rows

LIMIT_MARGIN = 0.995  # plan at 99.5% of the limits; the check is at 100%
POS_TOL = 4e-4  # m (within the check's 0.5 mm: the TCP at the grasp as the candidate asks)
ANGLE_TOL = 1.5e-3  # rad (within the check's 0.1 deg)
OBSTACLE_TOL = 1e-3  # m below the required height (which includes the clearance)
ROW_MARGIN = 2e-3  # m more than the requirement that a QP's obstacle rows ask for (see ``HorizonQP.qp``)
MARGIN_LEVER = 0.5  # m, the lever of the slowest joint's acceleration that sets how soon a motion can give it
TRUST_INIT = 0.4  # rad
TRUST_MAX = 1.0
TRUST_ENDS = 0.05  # rad, at q_0 and q_H
TRUST_MIN = 1e-3
# an obstacle row with more slack at the linearization point than SCREEN (m) and than SCREEN_STEPS times
# how far the points moved in the last step is left out of the QP (the first QP of a horizon: FIRST_REACH),
# until it has been in one of the horizon's QPs
SCREEN = 0.03
SCREEN_STEPS = 2.0
ARM_REACH = 0.05  # m: a ball of the arm this far clear of the obstacles has no row in a horizon's first QP
ARM_SCREEN = 0.01  # m, SCREEN for the robot's balls (dozens a waypoint, most never near binding)
STILL = 1e-4  # m/rad: a row whose coefficients are all smaller cannot be moved by the joints
IMPLIED_MARGIN = 1e-6  # m: a row that holds by this much at every point of its QP's bounds is left out
FIRST_REACH = 0.5  # m: a collision point this far above what it must clear has no row in the first QP
MAX_ITERATIONS = 15
PROJECT_ACCEPT = 5e-3  # rad, an end point projected by at most this counts as on its set


@dataclass(frozen=True)
class MotionProblem:
    """Everything fixed for one candidate: robot, obstacles, pose sets, limits.

    points: gripper collision points as (frame name, offset (3,) m in that frame).
    project: optional exact projection of configurations (K, n) onto pose sets, one each (analytic IK of
    the nearest member, in the same branch; None where there is none); the end waypoints of every QP step
    are moved onto their sets with it, so the pose rows' linearization error does not have to be iterated
    away.
    object_extent: m; the held object's bottom hangs this far straight down from the TCP at the pick and is
    rigid in the gripper from then on, so its offset follows the start configuration (``points_for``).
    object_footprint: (x, y) m offsets in the base frame from the TCP at the pick of the held object's bottom
    corners (or (x, y, z), z the point's own height over the TCP: its top's corners), collision points like its
    centre.
    arm: the robot's spheres (the arm's links and the gripper's body), kept clear of the obstacles with their
    clearance (``arm.ArmModel``: one row per coarse ball and waypoint).
    swept: each waypoint also keeps the required height halfway to its neighbours (a point crossing the
    cliff at the edge of its free cells between two waypoints must already be up at both).
    """

    model: RobotModel
    obstacles: ObstacleModel
    points: tuple[tuple[str, tuple[float, float, float]], ...]
    start: PoseSet
    goal: PoseSet
    v_max: np.ndarray  # (n,) rad/s
    a_max: np.ndarray  # (n,) rad/s^2
    t_step: float  # s
    q_min: np.ndarray
    q_max: np.ndarray
    solver: str = "osqp"
    object_extent: float = 0.0
    project: Callable[[np.ndarray, tuple[PoseSet, ...]], list[np.ndarray | None]] | None = None
    arm: ArmModel | None = None
    swept: bool = False
    object_footprint: tuple[tuple[float, ...], ...] = ()

    @property
    def n(self) -> int:
        return len(self.v_max)

    @property
    def n_points(self) -> int:
        """Collision points (gripper and held object), each kept above the obstacle model."""
        return len(self.points) + (1 + len(self.object_footprint) if self.object_extent > 0 else 0)

    @property
    def n_balls(self) -> int:
        """Coarse balls of the robot's sphere model (0 without one)."""
        return self.arm.n_balls if self.arm is not None else 0

    @property
    def n_rows(self) -> int:
        """Constraint rows per waypoint: the collision points', then the robot's balls'."""
        return self.n_points + self.n_balls

    def points_for(self, q_start: np.ndarray) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Collision points with the held object as grasped at start configuration q_start (n,)."""
        return object_points(self.points, self.object_extent, self.model.fk(q_start), self.object_footprint)


def object_points(gripper: tuple, extent: float, tcp_at_pick: np.ndarray,
                  footprint: tuple[tuple[float, ...], ...] = ()) -> tuple:
    """Gripper points plus the held object's: its bottom's centre ``extent`` m straight down from the TCP at
    the pick (4, 4), then its outline (footprint: (x, y) m offsets in the base frame from the TCP, at the
    bottom, or (x, y, z) with their own height z over the TCP), all fixed to the TCP from then on."""
    if extent <= 0:
        return tuple(gripper)
    to_tcp = tcp_at_pick[:3, :3].T
    out = []
    for p in ((0.0, 0.0), *footprint):
        d = to_tcp @ np.array([p[0], p[1], p[2] if len(p) > 2 else -extent])
        out.append(("tcp", (float(d[0]), float(d[1]), float(d[2]))))
    return (*gripper, *out)


@dataclass(frozen=True)
class Violations:
    """Nonlinear constraint violations of a trajectory."""

    start_pos: float
    start_angle: float
    goal_pos: float
    goal_angle: float
    obstacle: float  # m below the required height (<= 0 is clear)
    box: float  # m inside the clearance of a box (<= 0 is clear)
    arm: float = -np.inf  # m the robot's worst sphere is inside the obstacles with the clearance (<= 0 is clear)

    @property
    def ok(self) -> bool:
        return (_on_sets(self.start_pos, self.start_angle, self.goal_pos, self.goal_angle)
                and max(self.obstacle, self.box, self.arm) <= OBSTACLE_TOL)

    @property
    def merit(self) -> float:
        """A scalar, 1 at the tolerances."""
        return (max(self.start_pos, self.goal_pos) / POS_TOL
                + max(self.start_angle, self.goal_angle) / ANGLE_TOL
                + max(self.obstacle, self.box, self.arm, 0.0) / OBSTACLE_TOL)


@dataclass
class SQPResult:
    """status: 'feasible', 'infeasible' (a QP was), 'no_convergence', 'timed_out'."""

    status: str
    horizon: int
    t_step: float
    q: np.ndarray | None = None  # (H+1, n)
    v: np.ndarray | None = None
    iterations: int = 0
    qp_time: float = 0.0
    qp_iterations: int = 0
    violations: Violations | None = None
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"


@dataclass(frozen=True, eq=False)
class Linearization:
    """The nonlinear constraints at waypoints q (H+1, n): their violations and what the QP rows need.

    pos (H+1, P, 3) m, jac (H+1, P, 3, n) m/rad (None when not asked for) of the P collision points; r (H+1, P)
    m required heights and g (H+1, P, 2) their lateral gradients, sd (H+1, P) m distance to the nearest box and
    its normal nrm (H+1, P, 3); arm: the robot's sphere rows (None without a sphere model).
    """

    q: np.ndarray
    violations: Violations
    pos: np.ndarray
    jac: np.ndarray | None
    r: np.ndarray
    g: np.ndarray
    sd: np.ndarray
    nrm: np.ndarray
    arm: ArmRows | None = None


def _on_sets(start_pos: float, start_angle: float, goal_pos: float, goal_angle: float) -> bool:
    """End-pose errors (m, rad) within the tolerances."""
    return max(start_pos, goal_pos) <= POS_TOL and max(start_angle, goal_angle) <= ANGLE_TOL


def _pose_errors(problem: MotionProblem, q: np.ndarray) -> tuple[np.ndarray, float, float, float, float]:
    """The TCP pose at q[0] (4, 4) and the end waypoints' distances to their sets: start position (m) and
    angle (rad), goal position and angle."""
    t0 = problem.model.fk(q[0])
    sp_, sa, _ = problem.start.errors(t0)
    gp, ga, _ = problem.goal.errors(problem.model.fk(q[-1]))
    return t0, sp_, sa, gp, ga


def linearize(problem: MotionProblem, q: np.ndarray, jacobians: bool = True,
              pose_errors: tuple[np.ndarray, float, float, float, float] | None = None) -> Linearization:
    """Evaluate the nonlinear constraints at waypoints q (H+1, n) once, for the check and the next QP;
    pose_errors: ``_pose_errors(problem, q)`` when already known."""
    t0, sp_, sa, gp, ga = _pose_errors(problem, q) if pose_errors is None else pose_errors
    pos, jac, r, g = _point_heights(problem, q, t0, jacobians)
    sd, nrm = problem.obstacles.box_distance(pos)
    arm = problem.arm.rows(q, problem.obstacles, jacobians) if problem.arm is not None else None
    viol = Violations(sp_, sa, gp, ga, float(np.max(r - pos[..., 2])), _box_depth(problem.obstacles, sd),
                      float(arm.lower.max()) if arm is not None else -np.inf)
    return Linearization(q, viol, pos, jac, r, g, sd, nrm, arm)


def _point_heights(problem: MotionProblem, q: np.ndarray, t0: np.ndarray, jacobians: bool
                   ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """The collision points (the held object's as grasped with the TCP at t0 (4, 4), the pose at q[0]) at
    waypoints q (H+1, n): positions, Jacobians (None unless asked for), required heights and their gradients
    (``Linearization``; with the swept heights when the problem asks for them)."""
    points = object_points(problem.points, problem.object_extent, t0, problem.object_footprint)
    if jacobians:
        pos, jac = problem.model.points_and_jacobians(q, points)
    else:
        pos, jac = problem.model.point_positions(q, points), None
    r, g = problem.obstacles.required(pos)
    if problem.swept and len(q) > 1:
        r, g = _swept(problem.obstacles, pos, r, g)
    return pos, jac, r, g


def _box_depth(obstacles: ObstacleModel, sd: np.ndarray) -> float:
    """m, how far the worst point is inside a box's clearance, from its distances sd (``box_distance``); -inf
    without boxes."""
    return float(np.max(obstacles.clearance - sd)) if np.isfinite(sd).any() else -np.inf


def _swept(obstacles: ObstacleModel, pos: np.ndarray, r: np.ndarray, g: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Required heights (H+1, P) and gradients (H+1, P, 2) at points pos (H+1, P, 3), each raised to the
    largest of its own and those halfway to the previous and the next waypoint (gradient of the largest)."""
    r_mid, g_mid = obstacles.required(0.5 * (pos[1:] + pos[:-1]))
    r, g = r.copy(), g.copy()
    for own in (slice(1, None), slice(None, -1)):  # midpoint k raises waypoints k + 1 and k
        higher = r_mid > r[own]
        r[own] = np.where(higher, r_mid, r[own])
        g[own] = np.where(higher[..., None], g_mid, g[own])
    return r, g


def violations(problem: MotionProblem, q: np.ndarray) -> Violations:
    """Nonlinear violations of waypoints q (H+1, n)."""
    return linearize(problem, q, jacobians=False).violations


def clear_path(problem: MotionProblem, q: np.ndarray) -> bool:
    """Whether waypoints q (H+1, n) are clear of every obstacle (``violations``' obstacle, box and arm parts all
    <= 0, the same numbers), the cheap parts first: the collision points, then the boxes, the robot's spheres
    last (most of the cost; an initial path that drags the held object through a wall needs none of it)."""
    pos, _, r, _ = _point_heights(problem, q, problem.model.fk(q[0]), jacobians=False)
    if float(np.max(r - pos[..., 2])) > 0.0:
        return False
    if _box_depth(problem.obstacles, problem.obstacles.box_distance(pos)[0]) > 0.0:
        return False
    return problem.arm is None or float(problem.arm.rows(q, problem.obstacles, False).lower.max()) <= 0.0


@dataclass(frozen=True, eq=False)
class _Structure:
    """What a horizon's QP has before any linearization: patterns, constant rows, objective, bounds.
    Shared (read-only) by every HorizonQP of the same size and limits."""

    eq: Pattern
    eq_data: np.ndarray
    eq_pose0: int
    eq_dyn_nnz: int
    n_eq: int
    fixed: Pattern  # the fixed rows' structure, which every linearization's obstacle rows extend
    fixed_data: np.ndarray
    n_fixed: int
    in_free0: int
    acc_nnz: int
    g_l: np.ndarray
    g_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray
    p: sp.csc_matrix  # the objective's upper triangle
    obs_wp: np.ndarray


@functools.lru_cache(maxsize=64)
def _structure(n: int, h: int, n_rows: int, dt: float, a_max: tuple, v_max: tuple, q_min: tuple,
               q_max: tuple) -> _Structure:
    nq = (h + 1) * n
    nx = 2 * nq
    a = np.asarray(a_max) * LIMIT_MARGIN

    # stage-wise layout (``stage_layout``): waypoint i's q, then its v
    def qi(i: int | np.ndarray, j: int | np.ndarray) -> np.ndarray:
        return np.asarray(i) * 2 * n + np.asarray(j)

    def vi(i: int | np.ndarray, j: int | np.ndarray) -> np.ndarray:
        return np.asarray(i) * 2 * n + n + np.asarray(j)

    ii, jj = np.meshgrid(np.arange(h), np.arange(n), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    # --- equalities: dynamics (scaled by 1/dt), v_0 = v_H = 0, 5 pose rows at each end
    r_dyn = np.arange(h * n)
    eq_rows = [np.repeat(r_dyn, 4)]
    eq_cols = [np.stack([qi(ii + 1, jj), qi(ii, jj), vi(ii, jj), vi(ii + 1, jj)], 1).ravel()]
    eq_vals = [np.tile([1.0 / dt, -1.0 / dt, -0.5, -0.5], h * n)]
    base = h * n
    eq_rows.append(base + np.arange(2 * n))
    eq_cols.append(np.concatenate([vi(0, np.arange(n)), vi(h, np.arange(n))]))
    eq_vals.append(np.ones(2 * n))
    base += 2 * n
    eq_pose0 = base
    for k, wp in enumerate((0, h)):
        eq_rows.append(base + 5 * k + np.repeat(np.arange(5), n))
        eq_cols.append(np.tile(qi(wp, np.arange(n)), 5))
        eq_vals.append(np.zeros(5 * n))
    n_eq = base + 10
    # --- inequalities: acceleration, free angles; the obstacle rows are added per linearization
    in_rows = [np.repeat(np.arange(h * n), 2)]
    in_cols = [np.stack([vi(ii + 1, jj), vi(ii, jj)], 1).ravel()]
    scale = 1.0 / (a[jj] * dt)
    in_vals = [np.stack([scale, -scale], 1).ravel()]
    base = h * n
    in_free0 = base
    for k, wp in enumerate((0, h)):
        in_rows.append(np.full(n, base + k))
        in_cols.append(qi(wp, np.arange(n)))
        in_vals.append(np.zeros(n))
    n_fixed = base + 2
    g_l = np.full(n_fixed, -INF)
    g_u = np.full(n_fixed, INF)
    g_l[: h * n] = -1.0
    g_u[: h * n] = 1.0
    vmax = np.asarray(v_max) * LIMIT_MARGIN
    x_l = np.tile(np.concatenate([q_min, -vmax]), h + 1)
    x_u = np.tile(np.concatenate([q_max, vmax]), h + 1)
    # objective: sum over joints of ((v_{i+1} - v_i) / (a dt))^2 = x'Px with P = kron(D'D, W) on the v block
    # (D the (h, h+1) difference matrix, W = diag(1 / (a dt)^2)); the solvers minimize 1/2 x'Px
    p = _objective_upper(n, h, 1.0 / (a * dt) ** 2)
    # obstacle rows, one per (waypoint, point): the height map's or the nearest box's, whichever binds;
    # then one per (waypoint, link) above the table
    # (each over its waypoint's q: ``Pattern.stacked``)
    obs_wp = np.repeat(np.arange(h + 1), n_rows)
    return _Structure(Pattern(np.concatenate(eq_rows), np.concatenate(eq_cols), (n_eq, nx)),
                      np.concatenate(eq_vals), eq_pose0, 4 * h * n + 2 * n, n_eq,
                      Pattern(np.concatenate(in_rows), np.concatenate(in_cols), (n_fixed, nx)),
                      np.concatenate(in_vals), n_fixed, in_free0, 2 * h * n, g_l, g_u, x_l, x_u, p, obs_wp)


def _objective_upper(n: int, h: int, w: np.ndarray) -> sp.csc_matrix:
    """Upper triangle (CSC, sorted) of the objective's P for h steps of n joints in the stage-wise layout,
    weights w (n,) per joint: per v column (k, j) the entry of v_{k-1, j} (k > 0), then the diagonal."""
    k = np.repeat(np.arange(h + 1), n)
    j = np.tile(np.arange(n), h + 1)
    col = k * 2 * n + n + j  # v_{k, j}
    dtd = np.where((k == 0) | (k == h), 1.0, 2.0)  # diagonal of D'D; its off-diagonals are -1
    above = k > 0
    rows = np.concatenate([col[above] - 2 * n, col])
    cols = np.concatenate([col[above], col])
    data = np.concatenate([-w[j[above]], dtd * w[j]])
    nx = 2 * (h + 1) * n
    upper = sp.csc_matrix((data, (rows, cols)), shape=(nx, nx))
    upper.sort_indices()
    return upper


def stage_layout(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """q (H+1, n) and v (H+1, n) of a QP solution x in the stage-wise layout (waypoint i's q, then its v:
    the KKT system is block-banded in this order, which PIQP's multistage backend factors fastest)."""
    x = x.reshape(-1, 2 * n)
    return np.ascontiguousarray(x[:, :n]), np.ascontiguousarray(x[:, n:])


class HorizonQP:
    """The QP at horizon H: fixed rows from a shared ``_Structure``; ``qp`` linearizes the varying ones."""

    def __init__(self, problem: MotionProblem, horizon: int) -> None:
        self.pb = problem
        self.h = horizon
        n, h = problem.n, horizon
        self.nx = 2 * (h + 1) * n
        self.has_boxes = len(problem.obstacles.boxes) > 0
        self.st = st = _structure(n, h, problem.n_rows, float(problem.t_step), tuple(problem.a_max),
                                  tuple(problem.v_max), tuple(problem.q_min), tuple(problem.q_max))
        # the rows a linearization writes into are this QP's own
        self.eq_data = st.eq_data.copy()
        self.fixed_data = st.fixed_data.copy()
        self.g_l, self.g_u = st.g_l.copy(), st.g_u.copy()
        self.b = np.zeros(st.n_eq)
        self.c = np.zeros(self.nx)
        self.screened = np.zeros(len(st.obs_wp), dtype=bool)
        self.is_arm = np.tile(np.arange(problem.n_rows) >= problem.n_points, h + 1)
        # each waypoint's ROW_MARGIN: near the ends, where the motion starts from rest (and a point may rest on
        # what it must keep clear of: the held object), no more than the slowest joint's acceleration can give
        # there in time (on MARGIN_LEVER); a margin it cannot give makes the QP infeasible
        t_end = np.minimum(np.arange(h + 1), h - np.arange(h + 1)) * float(problem.t_step)
        t_full = math.sqrt(2.0 * ROW_MARGIN / (float(np.min(problem.a_max)) * MARGIN_LEVER))
        self.margin = ROW_MARGIN * np.minimum(1.0, (t_end / t_full) ** 2)
        self._pattern_key: bytes | None = None
        self._last_pos: np.ndarray | None = None
        self._ineq: Pattern | None = None
        self.solver = make_solver(problem.solver)
        self._set_up = False

    def _rows(self, keep: np.ndarray) -> Pattern:
        """The inequality pattern with the obstacle rows ``keep`` (bool per row); cached while unchanged."""
        key = keep.tobytes()
        if key != self._pattern_key or self._ineq is None:
            # (the fixed rows' structure with each kept row over its waypoint's q: rows come waypoint by waypoint)
            self._ineq = Pattern.stacked(self.st.fixed, self.st.obs_wp[keep], self.pb.n, 2 * self.pb.n)
            self._pattern_key = key
            self._set_up = False  # a new structure: the solver sets up anew
        return self._ineq

    def qp(self, q_k: np.ndarray, trust: float, lin: Linearization | None = None) -> QPData:
        """The QP linearized at waypoints q_k (H+1, n) with trust radius ``trust`` rad; ``lin``: the
        constraints already evaluated there (``linearize(problem, q_k)``), else they are here."""
        pb, st, n, h = self.pb, self.st, self.pb.n, self.h
        eq_data, b = self.eq_data, self.b
        ineq_data, g_l, g_u = self.fixed_data, self.g_l, self.g_u
        for k, (wp, pset) in enumerate(((0, pb.start), (h, pb.goal))):
            tcp, jac = pb.model.tcp_pose_and_jacobian(q_k[wp])
            a_eq, b_eq, a_free, val, lo, hi = pset.rows(tcp, jac)
            o = st.eq_dyn_nnz + 5 * n * k
            eq_data[o: o + 5 * n] = a_eq.ravel()
            b[st.eq_pose0 + 5 * k: st.eq_pose0 + 5 * k + 5] = b_eq + a_eq @ q_k[wp]
            o = st.acc_nnz + n * k
            ineq_data[o: o + n] = a_free
            row = st.in_free0 + k
            g_l[row] = lo - val + a_free @ q_k[wp]
            g_u[row] = hi - val + a_free @ q_k[wp]
        if lin is None or lin.q is not q_k or lin.jac is None:
            lin = linearize(pb, q_k)
        pos, jac = lin.pos, lin.jac
        coef, lower = pb.obstacles.height_rows(pos, jac, (lin.r, lin.g))
        cliff, coef_c, lower_c = pb.obstacles.cliff_rows(pos, jac)
        coef = np.where(cliff[..., None], coef_c, coef)
        lower = np.where(cliff, lower_c, lower)
        if self.has_boxes:
            coef_b, lower_b = pb.obstacles.box_rows(pos, jac, (lin.sd, lin.nrm))
            boxed = lower_b > lower
            coef = np.where(boxed[..., None], coef_b, coef)
            lower = np.where(boxed, lower_b, lower)
        if lin.arm is not None:
            # the robot's spheres: their rows as the sphere model gives them (``arm.ArmModel.rows``)
            coef = np.concatenate([coef, lin.arm.coef], axis=1)
            lower = np.concatenate([lower, lin.arm.lower], axis=1)
            pos = np.concatenate([pos, lin.arm.centres], axis=1)
        # how far each row's point moved in the last step: the collision points together (the gripper's
        # points move alike), each ball of the robot at each waypoint on its own (the elbow swings far more
        # than the shoulder, the middle of a motion more than its ends)
        moved = np.zeros(pos.shape[:2])
        if self._last_pos is not None:
            step = np.abs(pos - self._last_pos).max(axis=2)
            moved[:, : pb.n_points] = step[:, : pb.n_points].max(initial=0.0)
            moved[:, pb.n_points:] = step[:, pb.n_points:]
        coef = np.ascontiguousarray(coef.reshape(-1, n))
        lower = np.ascontiguousarray(lower.ravel())
        x_l = st.x_l.copy()
        x_u = st.x_u.copy()
        # the pose-set rows are the most nonlinear: the end waypoints get a tighter region
        radius = np.full((h + 1, 1), trust)
        radius[[0, h]] = min(trust, TRUST_ENDS)
        xl_q, xu_q = x_l.reshape(h + 1, 2 * n)[:, :n], x_u.reshape(h + 1, 2 * n)[:, :n]  # views
        np.maximum(xl_q, q_k - radius, out=xl_q)
        np.minimum(xu_q, q_k + radius, out=xu_q)
        # a row far from binding at q_k stays out: farther than twice its point moved in the last step (the
        # first QP of a horizon: FIRST_REACH, ARM_REACH); once in, it stays for this horizon. (Letting the
        # first QP's wide rows go again once the steps got small let the next step push those points into
        # what they had cleared, and the SQP circled: 15 iterations at each of four horizons, then a motion
        # 3.9x its bound.) A row that no joint can change (a ball on a joint's axis, turning in place) and
        # that holds is no constraint at all. The robot's balls stay out of the first QP unless they come near
        # (dozens a waypoint, some always a little above the table: the upper arm's shoulder end).
        # A row the joints can move asks for ROW_MARGIN more than the requirement: a step's linearization
        # error over the top of a wall or a neighbour (a few mm where the requirement steps up) then leaves
        # the next iterate within the check's tolerance instead of just below it, and a QP is saved (on the
        # scene suite: a fifth fewer SQP iterations, motions no slower).
        # A row that holds wherever this QP's bounds (the trust region, the joint limits) let its waypoint go
        # cannot bind: it is left out of this QP, which has the same solution without it (the next QP looks at
        # it again; on the suite's QPs a quarter of the obstacle rows, 8 % of the solver's time)
        keep = np.empty(len(lower), dtype=bool)
        need = np.empty(len(lower))
        kept = np.empty(coef.size)  # (the kept rows' coefficients, row by row)
        k = select_rows(coef, lower, self.is_arm, self.screened, self._last_pos is None, moved.ravel(), st.obs_wp,
                        self.margin, np.ascontiguousarray(q_k, dtype=float), xl_q, xu_q, SCREEN, ARM_SCREEN,
                        FIRST_REACH, ARM_REACH, SCREEN_STEPS, STILL, IMPLIED_MARGIN, keep, need, kept)
        self._last_pos = pos
        ineq = self._rows(keep)
        data = np.concatenate([ineq_data, kept[: k * n]])
        lo = np.concatenate([g_l, need[:k]])
        hi = np.concatenate([g_u, np.full(k, INF)])
        return QPData(st.p, self.c, st.eq, eq_data, b, ineq, data, lo, hi, x_l, x_u, p_upper=True)

    def solve(self, q_k: np.ndarray, v_k: np.ndarray, trust: float, lin: Linearization | None = None):
        data = self.qp(q_k, trust, lin)
        if not self._set_up:
            self.solver.setup(data)
            self._set_up = True
        else:
            self.solver.update(data)
        return self.solver.solve(np.concatenate([q_k, v_k], axis=1).ravel())

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return stage_layout(x, self.pb.n)


def solve_horizon(problem: MotionProblem, horizon: int, q_init: np.ndarray, v_init: np.ndarray,
                  deadline: float = np.inf, max_iterations: int = MAX_ITERATIONS) -> SQPResult:
    """Run the SQP at ``horizon`` from the initial guess (q_init, v_init), each (H+1, n).

    Stops as soon as the nonlinear constraints are within tolerance ('feasible'), when a QP is
    infeasible ('infeasible'), when the trust region collapses or the ``max_iterations`` run out
    ('no_convergence'), or at ``deadline`` (time.monotonic(), 'timed_out').
    """
    hqp = HorizonQP(problem, horizon)
    q_k, v_k = q_init.copy(), v_init.copy()
    lin_k = linearize(problem, q_k)
    best = (q_k, v_k, lin_k)
    trust = TRUST_INIT
    res = SQPResult("no_convergence", horizon, problem.t_step)
    for it in range(max_iterations):
        if time.monotonic() > deadline:
            res.status = "timed_out"
            return res
        sol = hqp.solve(q_k, v_k, trust, lin_k)
        res.iterations = it + 1
        res.qp_time += sol.solve_time
        res.qp_iterations += sol.iterations
        if not sol.solved:
            if sol.status == "infeasible" and q_k is best[0]:
                res.status = "infeasible"
                return res
            # infeasible from a worse iterate (its linearization), or the solver gave up: step back
            q_k, v_k, lin_k = best
            trust *= 0.5
            if trust < TRUST_MIN:
                break
            continue
        q_raw, v_new = hqp.split(sol.x)
        errors = _pose_errors(problem, q_raw)
        if problem.project is None or _on_sets(*errors[1:]):
            # (the whole check only when the cheap part of it passes: the ends are on their sets, and then
            # the next QP is linearized here, with no projection: its pose rows start within tolerance)
            lin_raw = linearize(problem, q_raw, pose_errors=errors)
            if lin_raw.violations.ok:
                # the QP's own solution: consistent with its dynamics rows to the solver's tolerance
                res.status, res.q, res.v, res.violations = "feasible", q_raw, v_new, lin_raw.violations
                return res
            q_new, lin_new = q_raw, lin_raw
        elif problem.project is not None:
            # put the end waypoints exactly on their sets and linearize there next: the pose rows then
            # start from zero error and the next (small) step meets them to second order
            q_new = q_raw.copy()
            for k, q_proj in zip((0, -1), problem.project(q_raw[[0, -1]], (problem.start, problem.goal)),
                                 strict=True):
                if q_proj is not None:
                    q_new[k] = q_proj
            lin_new = linearize(problem, q_new)
            if lin_new.violations.ok and float(np.abs(q_new - q_raw).max()) <= PROJECT_ACCEPT:
                # a projection this small changes the motion far less than the limits' margin
                res.status, res.q, res.v, res.violations = "feasible", q_new, v_new, lin_new.violations
                return res
        # the paper's SQP takes every solved step; the trust region only adapts to how well the
        # linearization predicted it (a worse merit halves it, a better one grows it)
        if lin_new.violations.merit < lin_k.violations.merit:
            trust = min(trust * 1.5, TRUST_MAX)
        else:
            trust = max(trust * 0.5, TRUST_MIN)
        q_k, v_k, lin_k = q_new, v_new, lin_new
        if lin_k.violations.merit < best[2].violations.merit:
            best = (q_k, v_k, lin_k)
    res.violations = best[2].violations
    return res
