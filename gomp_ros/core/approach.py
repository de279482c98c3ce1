"""The approach: from where the robot stands down to the grasp, before the transport (the pick's first motion).

Two parts, one trajectory on the controller's grid: a GOMP motion from the start state to the pre-grasp
configuration (the grasp backed off along its approach axis, TCP z, by ``approach_distance``; the same IK
branch as the grasp), ending at rest; then a straight descent along the approach axis to the grasp, its TCP
speed at most ``approach_speed``, ending at rest exactly at the configuration the transport starts from.
Nothing is held: the whole robot (arm spheres, gripper, open fingers) clears the cell as it was seen, the
object to be picked included, but for the descent's last part, where the open jaws close in around it (that
part is checked against the map without the object, as the transport's start is).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from gomp_ros.core.check import CHECK_DILATE, CheckModel, check_trajectory, hermite
from gomp_ros.core.context import PlannerContext, envelope
from gomp_ros.core.endpoints import project_ends
from gomp_ros.core.guesses import guesses, vias
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.held import CAP_MARGIN, JAW_MARGIN, nominal_points
from gomp_ros.core.ik_kernels import nearest_chain, nearest_equivalents
from gomp_ros.core.obstacles import build_obstacles, without_picked
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import TIE, CheckReport, Status, Trajectory
from gomp_ros.core.robotcheck import Scene, check_robot
from gomp_ros.core.sqp import MotionProblem, SQPResult
from gomp_ros.core.timeopt import bang_bang_time, minimize_horizon, repair, to_controller_grid

DESCENT_ACCEL = 2.0  # m/s^2, the TCP's acceleration along the approach axis at the descent's ends
DESCENT_TRIES = 9  # profiles tried, each scaled to what the last asked of the joints
DESCENT_SLACK = 0.98  # and a little more (the steps' rounding moves the peaks)
SLOPE_TRIES = 3  # of those, the first that cut its acceleration alone while the joints' speeds are within
RATIO_SAMPLES = np.linspace(0.0, 1.0, 9)  # fractions of each controller step where the limits are looked at
DESCENT_JUMP = 0.05  # rad, the most a joint may change between two samples of the descent (else a singularity)
SAMPLE_SPACING = 0.002  # m, the descent's IK samples along its line (then interpolated to the controller's grid)
LIMIT_MARGIN = 0.99  # the descent's speed and acceleration stay within this share of the joint limits


@dataclass(frozen=True)
class ApproachOutcome:
    """The approach of one candidate: ``trajectory`` (start -> pre-grasp -> grasp, at rest at both ends and at the
    pre-grasp, ``descent_start`` s into it), or the status and reason why there is none."""

    status: Status
    message: str = ""
    trajectory: Trajectory | None = None
    descent_start: float = 0.0  # s
    lower_bound: float = 0.0  # s, the bang-bang bound of the motion to the pre-grasp
    planning_time: float = 0.0  # s
    check: CheckReport | None = None

    @property
    def ok(self) -> bool:
        return self.status == Status.SUCCESS and self.trajectory is not None

    @property
    def duration(self) -> float:
        return self.trajectory.duration if self.trajectory is not None else 0.0


def pre_grasp(grasp: np.ndarray, distance: float) -> np.ndarray:
    """(4, 4) the TCP pose ``distance`` m back along the approach axis (TCP z) of ``grasp`` (4, 4)."""
    out = grasp.copy()
    out[:3, 3] -= distance * grasp[:3, 2]
    return out


def _profile(distance: float, speed: float, accel: float, t_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc lengths (H+1,) m and speeds (H+1,) m/s at the controller's steps of a rest-to-rest trapezoidal profile
    over ``distance`` m, speed at most ``speed``, acceleration at most ``accel``, its acceleration constant over
    whole steps (trapezoidal data: the controller's cubic interpolation reproduces it exactly)."""
    n_a = max(1, math.ceil(speed / accel / t_step - 1e-9))  # steps to reach the top speed
    n_c = max(0, math.ceil((distance - speed * n_a * t_step) / (speed * t_step) - 1e-9))
    if n_c == 0:  # a triangle (or nearly): the top speed is not reached within the acceleration
        n_a = max(1, math.ceil(math.sqrt(distance / accel) / t_step - 1e-9))
    top = distance / ((n_a + n_c) * t_step)  # <= speed, and the acceleration top / (n_a t_step) <= accel
    k = np.arange(2 * n_a + n_c + 1)
    sdot = top * np.minimum(np.minimum(k, 2 * n_a + n_c - k) / n_a, 1.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sdot[1:] + sdot[:-1]) * t_step)])
    s[-1] = distance
    return s, sdot


def descent(ctx: PlannerContext, q_grasp: np.ndarray, distance: float, speed: float
            ) -> tuple[Trajectory | None, str]:
    """The straight descent to the grasp configuration ``q_grasp`` (n,) from ``distance`` m back along its
    approach axis, TCP speed at most ``speed`` m/s, rest to rest, ending exactly at ``q_grasp``; with the reason
    when there is none (the line leaves the IK branch, or the arm passes a singularity on it)."""
    cfg, model = ctx.cfg, ctx.model
    grasp = model.fk(q_grasp)
    axis = grasp[:3, 2]
    # IK along the line, from the grasp back up (the branch of the grasp, each sample nearest the one below it)
    n_s = max(2, math.ceil(distance / SAMPLE_SPACING))
    s_line = np.linspace(0.0, distance, n_s + 1)  # arc length from the pre-grasp (0) to the grasp (distance)
    qs, why = _along(ctx, grasp, axis, distance - s_line, q_grasp)
    if qs is None:
        return None, why
    dq_ds = np.gradient(qs, s_line, axis=0)
    # the joints' own limits along the line: |dq/ds| s' <= v_max first; then the profile built, and scaled down by
    # what the controller's interpolation of it asks of the joints until it is within the limits: while their
    # speeds are within, its acceleration alone (at the profile's ends, where the joints' accelerations peak, they
    # are dq/ds times it: on a slow arm the descent's joint accelerations bind long before its speed does), for
    # SLOPE_TRIES tries; then a uniform time scaling by f (it scales the joints' accelerations by f^2)
    top = min(speed, float(np.min(LIMIT_MARGIN * cfg.v_max / np.maximum(np.abs(dq_ds).max(axis=0), 1e-9))))
    acc = DESCENT_ACCEL
    for k in range(DESCENT_TRIES):
        traj, why = _timed(ctx, grasp, distance, s_line, qs, dq_ds, top, acc)
        if traj is None:
            return None, why
        _, vel, a = hermite(traj, RATIO_SAMPLES)
        rv = float(np.max(np.abs(vel) / cfg.v_max))
        ra = float(np.max(np.abs(a) / cfg.a_max))
        if rv <= LIMIT_MARGIN and ra <= LIMIT_MARGIN:
            break
        if rv <= LIMIT_MARGIN and k < SLOPE_TRIES:
            acc *= LIMIT_MARGIN / ra * DESCENT_SLACK
            continue
        f = min(1.0, LIMIT_MARGIN / rv, math.sqrt(LIMIT_MARGIN / ra)) * DESCENT_SLACK
        top, acc = top * f, acc * f * f
    return traj, ""


def _along(ctx: PlannerContext, grasp: np.ndarray, axis: np.ndarray, back: np.ndarray, q_grasp: np.ndarray
           ) -> tuple[np.ndarray | None, str]:
    """The configurations (K, n) with the TCP ``back`` (K,) m (decreasing to 0) back from ``grasp`` (4, 4) along
    ``axis``, in the grasp's branch: from the grasp up, each the IK solution (and 2pi-equivalent within the
    limits) nearest the one below it, the last exactly ``q_grasp``; None and why when a step has none within
    DESCENT_JUMP (the line leaves the branch's reach, or passes a singularity). The poses' IK in one call."""
    poses = np.repeat(grasp[None], len(back), axis=0)
    poses[:, :3, 3] -= back[:, None] * axis
    branches, ok = ctx.robot.kinematics.ik_branches_many(poses @ ctx.tcp_to_tool0)
    q_min, q_max = ctx.q_limits
    out = np.empty((len(back), len(q_grasp)))
    out[-1] = q_grasp
    k, has = nearest_chain(branches, ok, np.asarray(q_min, float), np.asarray(q_max, float), DESCENT_JUMP, out)
    if k >= 0:
        why = "passes a singularity" if has else "has no IK solution in the grasp's branch"
        return None, f"the descent {why} {back[k] * 1000:.0f} mm above the grasp"
    return out, ""


def _timed(ctx: PlannerContext, grasp: np.ndarray, distance: float, s_line: np.ndarray, qs: np.ndarray,
           dq_ds: np.ndarray, top: float, acc: float) -> tuple[Trajectory | None, str]:
    """The descent along the samples ``qs`` (K, n) at arc lengths ``s_line`` (K,) of the line ending at ``grasp``
    (4, 4), with the trapezoidal speed profile ``top`` m/s, ``acc`` m/s^2 (``_profile``): exact IK at each
    controller step, velocities from the line's tangent ``dq_ds`` (K, n)."""
    cfg = ctx.cfg
    axis = grasp[:3, 2]
    s, sdot = _profile(distance, top, acc, cfg.t_step)
    # exact IK at the controller's steps (interpolated samples would be a few micrometres off the line)
    q, why = _along(ctx, grasp, axis, distance - s, qs[-1])
    if q is None:
        return None, why
    v = np.column_stack([np.interp(s, s_line, dq_ds[:, j]) for j in range(qs.shape[1])]) * sdot[:, None]
    v[0] = v[-1] = 0.0
    return Trajectory(q=q, v=v, t_step=cfg.t_step), ""


DESCENTS_KEPT = 256  # a worker's descents by grasp configuration (``descent_of``), dropped all at once beyond


def descent_of(ctx: PlannerContext, q_grasp: np.ndarray) -> tuple[Trajectory | None, str]:
    """``descent`` to ``q_grasp`` (n,) with the configured approach distance and speed, kept per worker: branch
    and bound's ``approach_bound`` and the approach itself ask for the same one."""
    cfg = ctx.cfg
    kept = ctx.cache.setdefault("descents", {})
    key = (np.asarray(q_grasp, float).tobytes(), cfg.approach_distance, cfg.approach_speed, cfg.t_step,
           cfg.v_max.tobytes(), cfg.a_max.tobytes())
    if key not in kept:
        if len(kept) >= DESCENTS_KEPT:
            kept.clear()
        kept[key] = descent(ctx, np.asarray(q_grasp, float), cfg.approach_distance,
                            LIMIT_MARGIN * cfg.approach_speed)
    return kept[key]


def approach_bound(ctx: PlannerContext, start: np.ndarray, q_grasp: np.ndarray) -> float:
    """s no approach from ``start`` (n,) to the grasp configuration ``q_grasp`` (n,) can beat: its descent
    (``descent_of``: the descent is fixed by the grasp configuration) and the bang-bang time from ``start`` to the
    descent's first configuration (its nearest whole turns); without a descent, the bang-bang time to the grasp
    itself (each joint's rest-to-rest time is subadditive in its distance) or the approach distance at the
    approach speed, whichever is longer."""
    cfg = ctx.cfg
    down, _ = descent_of(ctx, q_grasp)
    target, extra = (down.q[0], down.duration) if down is not None else (np.asarray(q_grasp, float), 0.0)
    q_min, q_max = ctx.q_limits
    near = np.empty((1, 1, len(target)))
    nearest_equivalents(np.asarray(target, float)[None], np.asarray(start, float)[None], q_min, q_max, near)
    least = cfg.approach_distance / cfg.approach_speed
    if np.isnan(near).any():
        return least
    return max(bang_bang_time(np.asarray(start, float), near[0, 0], cfg.v_max, cfg.a_max) + extra, least)


def cannot_beat(ctx: PlannerContext, start: np.ndarray, q_grasp: np.ndarray, transport: float, beat: float,
                beat_index: int | None, index: int) -> str | None:
    """Why candidate ``index``'s transport of ``transport`` s from ``q_grasp`` (n,), with its approach's bound from
    ``start`` (``approach_bound``), cannot beat the fastest total ``beat`` s (candidate ``beat_index``'s; of equal
    totals the lower index wins); None when it could."""
    total = transport + approach_bound(ctx, start, q_grasp)
    if total < (beat - TIE if beat_index is not None and beat_index < index else beat + TIE):
        return None
    whose = f"of candidate {beat_index}" if beat_index is not None else "already planned"
    return (f"its {transport:.3f} s transport and an approach of at least {total - transport:.3f} s cannot beat the "
            f"{beat:.3f} s {whose}")


def descent_least(ctx: PlannerContext) -> float:
    """s no descent takes less than (``descent``: its profile's top speed is at most the approach speed's
    LIMIT_MARGIN and its acceleration at most DESCENT_ACCEL, both only ever scaled down)."""
    cfg = ctx.cfg
    d = cfg.approach_distance
    top = min(LIMIT_MARGIN * cfg.approach_speed, math.sqrt(d * DESCENT_ACCEL))
    return d / top + top / DESCENT_ACCEL


def _fixed(t: np.ndarray) -> PoseSet:
    """The pose set of the one TCP pose t (4, 4)."""
    return PoseSet(t[:3, :3].copy(), t[:3, 3].copy(), 0, 0.0)


def _joined(a: Trajectory, b: Trajectory) -> Trajectory:
    """a then b (b starts where a ends, both at rest there)."""
    return Trajectory(np.vstack([a.q, b.q[1:]]), np.vstack([a.v, b.v[1:]]), a.t_step)


def plan_approach(ctx: PlannerContext, raw: HeightMap, q_start: np.ndarray, q_grasp: np.ndarray,
                  deadline: float) -> ApproachOutcome:
    """The approach from the robot's state ``q_start`` (n,) to the grasp configuration ``q_grasp`` (n,) (the
    transport's first point) over the raw map ``raw``, by ``deadline`` (monotonic s), checked: limits as the
    controller interpolates them, the gripper's points against the map, the robot's own geometry (nothing
    held) against the map and the boxes."""
    t0 = time.perf_counter()
    cfg, model = ctx.cfg, ctx.model

    def done(status: Status, message: str, **kw) -> ApproachOutcome:
        return ApproachOutcome(status=status, message=message, planning_time=time.perf_counter() - t0, **kw)

    q_start, q_grasp = np.asarray(q_start, float), np.asarray(q_grasp, float)
    q_min, q_max = ctx.q_limits
    if q_start.shape != q_grasp.shape or not np.all(np.isfinite(q_start)):
        return done(Status.INVALID_INPUT, "the start state is not a finite configuration of the arm's joints")
    if np.any(q_start < q_min - 1e-9) or np.any(q_start > q_max + 1e-9):
        return done(Status.INVALID_INPUT, "the start state is outside the joint limits")
    down, why = descent_of(ctx, q_grasp)
    if down is None:
        return done(Status.IK_FAILED, why)
    q_pre = down.q[0]
    grasp = model.fk(q_grasp)
    pre = model.fk(q_pre)
    start_set, pre_set = _fixed(model.fk(q_start)), _fixed(pre)
    # the motion to the pre-grasp: the cell as seen (the object not picked yet), its points free to stay where
    # they start and where they end (caps at the pre-grasp, the zone around it)
    nominal = nominal_points(ctx, pre, 0.0)
    obstacles = build_obstacles(raw, np.zeros(raw.shape, dtype=bool), pre, nominal[:, 2] - CAP_MARGIN, cfg.boxes,
                                cfg.clearance, pick_radius=cfg.gripper_half_width + 0.03,
                                envelope=envelope(ctx, raw), sphere_reach=ctx.arm.fine_reach(cfg.robot_clearance),
                                robot_clearance=cfg.robot_clearance)
    problem = MotionProblem(model, obstacles, ctx.gripper_points, start_set, pre_set, cfg.v_max, cfg.a_max,
                            cfg.t_step, q_min, q_max, cfg.qp_solver, 0.0, partial(project_ends, ctx), ctx.arm)
    bound = bang_bang_time(q_start, q_pre, cfg.v_max, cfg.a_max)
    if bound < cfg.t_step:  # already at the pre-grasp
        return _finish(ctx, raw, grasp, None, down, t0, 0.0)
    q_lift, q_over, _, _ = vias(ctx, raw, q_start, q_pre)
    search = minimize_horizon(problem, q_start, q_pre,
                              partial(guesses, problem, ctx, raw, q_start, q_pre, q_lift, q_over), deadline)
    if search.best is None:
        status = Status.TIMED_OUT if search.timed_out else Status.INFEASIBLE
        why = "the time budget ran out before a feasible approach" if search.timed_out else \
            f"no feasible motion to the pre-grasp up to {max(h for h, _ in search.tried) * cfg.t_step:.2f} s"
        return done(status, why, lower_bound=bound)
    cm = CheckModel(model, raw.dilated(CHECK_DILATE), np.zeros(raw.shape, dtype=bool), nominal[:, 2] - 0.001,
                    cfg.boxes, ctx.gripper_points, start_set, pre_set, q_min, q_max, cfg.v_max, cfg.a_max)
    scene = Scene(raw, cfg.boxes, None, None)
    reports: dict[int, tuple[Trajectory, CheckReport]] = {}

    def passes(r: SQPResult) -> bool:
        t = to_controller_grid(r, cfg.t_step)
        # (its first point is the start state's IK round trip, within micro-radians: the state itself)
        q = t.q.copy()
        q[0] = q_start
        t = Trajectory(q, t.v, t.t_step)
        reports[id(r)] = t, _checked(ctx, t, cm, scene)
        return reports[id(r)][1].ok

    if not passes(search.best) and repair(problem, search, deadline, passes) is None:
        _, report = reports[id(search.best)]
        return done(Status.CHECK_FAILED, f"the motion to the pre-grasp failed the check: {report.message}",
                    lower_bound=bound, check=report)
    motion, _ = reports[id(search.best)]
    return _finish(ctx, raw, grasp, motion, down, t0, bound)


def _checked(ctx: PlannerContext, traj: Trajectory, cm: CheckModel, scene: Scene) -> CheckReport:
    """``check_trajectory`` of ``traj`` against ``cm``, and when it passes, the robot's own geometry against
    ``scene`` (``check_robot``) too: one report of both."""
    report = check_trajectory(traj, cm)
    if not report.ok:
        return report
    found = check_robot(traj, ctx.geometry, ctx.model, scene)
    return dataclasses.replace(report, ok=found.ok, failures=report.failures + found.failures, robot_checked=True)


def _finish(ctx: PlannerContext, raw: HeightMap, grasp: np.ndarray, motion: Trajectory | None, down: Trajectory,
            t0: float, bound: float) -> ApproachOutcome:
    """The motion to the pre-grasp (already checked; None when the start is the pre-grasp) then the descent,
    the descent checked against the map without the picked object (its open jaws go down around it). Both
    are at rest where they meet."""
    cfg, model = ctx.cfg, ctx.model
    base_map, region, _ = without_picked(raw, grasp, cfg.gripper_half_width - JAW_MARGIN)
    nominal = nominal_points(ctx, grasp, 0.0)
    q_min, q_max = ctx.q_limits
    cm = CheckModel(model, base_map.dilated(CHECK_DILATE), region, nominal[:, 2] - CAP_MARGIN - 0.001, cfg.boxes,
                    ctx.gripper_points, _fixed(model.fk(down.q[0])), _fixed(grasp), q_min, q_max,
                    cfg.v_max, cfg.a_max)
    report = _checked(ctx, down, cm, Scene(base_map, cfg.boxes, None, region))
    elapsed = time.perf_counter() - t0
    if not report.ok:
        return ApproachOutcome(Status.CHECK_FAILED, f"the descent failed the check: {report.message}",
                               lower_bound=bound, planning_time=elapsed, check=report)
    whole = down if motion is None else _joined(motion, down)
    return ApproachOutcome(Status.SUCCESS, "", whole, motion.duration if motion is not None else 0.0, bound,
                           elapsed, report)
