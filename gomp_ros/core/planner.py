"""One candidate from grasp pose to checked trajectory: IK end points, obstacle model, horizon search,
consistent data, independent check, baselines. Runs in a worker process; imports no ROS.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property, partial

import numpy as np
from scipy import ndimage

from gomp_ros.core.arm import ArmModel
from gomp_ros.core.assembly import Robot, robot_for
from gomp_ros.core.baseline import Baseline, baseline_times
from gomp_ros.core.check import CheckModel, check_trajectory
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.geometry import canonical_pose, invert_transform, pose_to_matrix
from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.ik import ARM_FRAMES
from gomp_ros.core.kernels import nearest_equivalents
from gomp_ros.core.obstacles import (
    CAP_SLIDE,
    DILATE_FAR,
    DILATE_NEAR,
    Envelope,
    ObstacleModel,
    build_obstacles,
    scene_envelope,
    without_picked,
)
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import LATE_CHECK, CandidateOutcome, CheckReport, Status, Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.robotcheck import HeldObject, RobotGeometry, Scene, check_robot
from gomp_ros.core.setbound import SetBoxes, least_time, member_poses, set_angles, set_boxes
from gomp_ros.core.sqp import MAX_ITERATIONS, MotionProblem, SQPResult, object_points, violations
from gomp_ros.core.timeopt import (
    bang_bang_time,
    bang_bang_times,
    minimize_horizon,
    repair,
    smooth_path,
    to_controller_grid,
)

log = logging.getLogger(__name__)

JAW_MARGIN = 0.003  # m, the picked object ends at least this far inside the jaws
TALL_HELD = 0.03  # m: a held object taller than this has its box's top corners as collision points too (tilted
# 20 degrees, its top swings 1 cm more than its bottom: the envelope's dilation beside the grasp)
CAP_MARGIN = 0.002  # m, how far below its nominal start height a gripper point in the picked cells may go
SAFE_MARGIN = 0.03  # m, baseline lift above everything plus the held object
# grasp rotations sampled, at least this often: first coarsely, then (when no start is clear or can lift) finely:
# a leaning approach's clear window can be narrower than the coarse step
GRASP_STEPS = (math.radians(15.0), math.radians(5.0))
PLACE_SAMPLES = 12
CHECK_DILATE = 0.0  # m, the check takes the raw max-pooled cells (the planner's envelope is wider)
RISE_CHECK = 0.1  # m for a UR5 (in proportion for other arms), an end configuration must be able to move this far
# up in its own branch
RISE_JUMP = 0.6  # rad, largest joint change allowed for that rise
VIA_JUMP = 1.0  # rad, largest joint change from an end point to its via that the initial guess goes through
RETREAT_RADIUS = 0.1  # m around the TCP whose highest cell an initial guess's first via backs out above
RETREAT_MARGIN = 0.03  # m above that cell
RETREAT_MIN = 0.03  # m, the shortest back-out along the approach axis
RETREAT_MAX = 0.2  # m, the longest
PROJECT_JUMP = 0.2  # rad, largest joint change accepted from projecting an end point onto its set
MAX_PAIRS = 64  # end point pairs tried, fastest first, for can_rise
ARM_BATCH = 4  # start configurations whose robot spheres are evaluated at a time (fastest pairs first)
TABLE_CLEARANCE = 0.005  # m, the arm's link origins above the table (a first filter of IK branches)
TIE = 1e-6  # s: a motion this much faster than ``beat`` is one that beats it, one as fast is not
ROTATION_PENALTY = 0.02  # s per rad, prefer the nominal grasp when the bound ties
# with an approach: the horizons the bracket of the pair of least approach and transport together tries (the first,
# ~1.15x its bound) before the transport's own pair is searched instead
JOINT_BRACKETS = 1
JOINT_ITERATIONS = 5  # and the SQP iterations each of its runs may take (on the suite and the development cells
# from above, 96 % of its feasible runs took 1-5; one that does not converge in 15 at an awkward rotation cost ~90 ms)
BRANCH_TRIES = 3  # end point pairs of different IK branches searched when the first has no feasible horizon
ADDED_STATS = ("qp_time", "qp_iterations", "sqp_iterations", "horizons")  # summed over those searches
_NO_POINTS = np.zeros((0, 1, 1))  # an obstacle model for the robot's spheres alone has no points' maps


@dataclass(frozen=True)
class PlannerContext:
    """Per-process state: the configuration and the robot it plans for (``assembly.Robot``: the chain, its
    kinematics, its spheres and meshes, built once per worker and description)."""

    cfg: PlannerConfig
    robot: Robot
    cache: dict = field(default_factory=dict, compare=False)

    @classmethod
    def create(cls, cfg: PlannerConfig) -> PlannerContext:
        """A context for ``cfg``; the robot (seconds to build the first time) is shared with earlier contexts of
        the same description, TCP and gripper (a parameter change costs ~1 ms). DescriptionError when ``cfg``
        has no robot description (yet) or it is refused."""
        return cls(cfg, robot_for(cfg))

    @property
    def model(self) -> RobotModel:
        return self.robot.model

    @property
    def arm(self) -> ArmModel:
        return self.robot.arm

    @property
    def gripper_points(self) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Collision points of the gripper: TCP, fingertips, finger roots, flange."""
        w, length = self.cfg.gripper_half_width, self.cfg.finger_length
        return (("tcp", (0.0, 0.0, 0.0)), ("tcp", (w, 0.0, 0.0)), ("tcp", (-w, 0.0, 0.0)),
                ("tcp", (w, 0.0, -length)), ("tcp", (-w, 0.0, -length)), ("tool0", (0.0, 0.0, 0.0)))

    def points_holding(self, tcp_at_pick: np.ndarray, extent: float | None = None,
                       footprint: tuple[tuple[float, ...], ...] = ()
                       ) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Gripper points plus the held object's bottom, ``extent`` (default ``object_extent``) m below
        the TCP at ``tcp_at_pick`` (4, 4), and its corners (``sqp.object_points``)."""
        e = self.cfg.object_extent if extent is None else extent
        return object_points(self.gripper_points, e, tcp_at_pick, footprint)

    @property
    def geometry(self) -> RobotGeometry:
        """The robot's own geometry for the exact check (the description's meshes, the gripper's boxes)."""
        return self.robot.geometry

    @cached_property
    def tcp_to_tool0(self) -> np.ndarray:
        """(4, 4) the tool0 pose of a TCP pose t is t @ this (the TCP offset's inverse)."""
        return invert_transform(self.model.tcp_offset)

    @property
    def q_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.q_min, self.model.q_max


def _nearest_equivalent(q: np.ndarray, ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """Per joint, the 2pi-equivalent of each row of q (K, n) nearest ref (n,) within the limits (NaN if none):
    ``kernels.nearest_equivalents`` for one reference."""
    out = np.empty(q.shape)
    nearest_equivalents(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(ref, dtype=float).reshape(1, -1),
                        q_min, q_max, out[None])
    return out


def _arm_above_table(ctx: PlannerContext, q: np.ndarray) -> np.ndarray:
    """(K,) bool: every arm frame of configurations q (K, n) is TABLE_CLEARANCE above the table."""
    pos = ctx.model.point_positions(q, [(f, (0.0, 0.0, 0.0)) for f in ARM_FRAMES])
    return (pos[..., 2] > TABLE_CLEARANCE).all(axis=1)


def _analytic_branches(ctx: PlannerContext, t_tcp: np.ndarray) -> np.ndarray:
    """The analytic IK branches (K, n) for a TCP pose (4, 4), wrapped, limits not applied."""
    return ctx.robot.kinematics.ik_branches(t_tcp @ ctx.tcp_to_tool0)


def ik_branches_many(ctx: PlannerContext, t_tcp: np.ndarray) -> list[np.ndarray]:
    """IK solutions of M TCP poses (M, 4, 4), one (K_m, n) array per pose: each analytic branch, every joint
    taken at its 2pi-equivalent nearest 0 within the joint limits, with the arm above the table."""
    q, ok = ctx.robot.kinematics.ik_branches_many(t_tcp @ ctx.tcp_to_tool0)
    owner = np.nonzero(ok)[0]
    q_min, q_max = ctx.q_limits
    q = _nearest_equivalent(q[ok], np.zeros(q.shape[-1]), q_min, q_max)
    keep = ~np.isnan(q).any(axis=1)
    q, owner = q[keep], owner[keep]
    if len(q):
        keep = _arm_above_table(ctx, q)
        q, owner = q[keep], owner[keep]
    return [q[owner == m] for m in range(len(t_tcp))]


def _members(pset: PoseSet, samples: int) -> list[tuple[float, np.ndarray]]:
    if pset.limit <= 0:
        return [(0.0, pset.member(0.0))]
    if pset.unlimited:
        angles = np.linspace(-math.pi, math.pi, samples, endpoint=False)
    else:
        angles = np.linspace(-pset.limit, pset.limit, samples)
    angles = sorted(set(np.round(np.concatenate([[0.0], angles]), 12)), key=abs)
    return [(float(a), pset.member(float(a))) for a in angles]


def _member_branches(ctx: PlannerContext, pset: PoseSet, samples: int) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(angle, q, member pose) for every sampled member of a pose set and each of its ``ik_branches_many``."""
    members = _members(pset, samples)
    branches = ik_branches_many(ctx, np.array([t for _, t in members]))
    return [(a, q, t) for (a, t), qs in zip(members, branches, strict=True) for q in qs]


def clear_of(problem_obstacles: ObstacleModel, ctx: PlannerContext, q: np.ndarray,
             points: tuple[tuple[str, tuple[float, float, float]], ...]) -> np.ndarray:
    """(M,) how far (m) the worst collision point is inside the obstacle model at each q (M, n); <= 0 clear."""
    return _depth(problem_obstacles, ctx.model.point_positions(q, points))


def _depth(obstacles: ObstacleModel, pos: np.ndarray) -> np.ndarray:
    """(M,) how far (m) the worst of the points pos (M, P, 3) is inside the obstacle model; <= 0 clear."""
    r, _ = obstacles.required(pos)
    worst = (r - pos[..., 2]).max(axis=1)
    sd, _ = obstacles.box_distance(pos)
    if np.isfinite(sd).any():
        worst = np.maximum(worst, (obstacles.clearance - sd).max(axis=1))
    return worst


def nearest_branch(ctx: PlannerContext, t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The IK solution for TCP pose t (4, 4) nearest q (n,), and its largest joint change (rad); None when
    the pose has no valid solution (within the joint limits, the arm above the table)."""
    return _nearest_of(ctx, _analytic_branches(ctx, t), q)


def _nearest_of(ctx: PlannerContext, branches: np.ndarray, q: np.ndarray, above_table: bool = False
                ) -> tuple[np.ndarray, float] | None:
    """Of IK branches (K, n), the 2pi-equivalent (within the joint limits) nearest q (n,), with the arm above
    the table (``above_table``: the branches are known to be), and its largest joint change (rad)."""
    if len(branches) == 0:
        return None
    q_min, q_max = ctx.q_limits
    near = _nearest_equivalent(branches, q, q_min, q_max)
    jumps = np.where(np.isnan(near).any(axis=1), np.inf, np.abs(near - q).max(axis=1))
    # nearest first; the arm-above-table test (forward kinematics) only as far as needed
    for k in np.argsort(jumps, kind="stable"):
        if not np.isfinite(jumps[k]):
            return None
        if above_table or _arm_above_table(ctx, near[k][None])[0]:
            return near[k], float(jumps[k])
    return None


def can_rise(ctx: PlannerContext, q: np.ndarray, t: np.ndarray, rise: float | None = None) -> bool:
    """The branch of q (n,) at TCP pose t (4, 4) still reaches ``rise`` m higher nearby (default RISE_CHECK
    scaled to the arm: ``Robot.scale``): not at the edge of the workspace or a branch that only exists at that
    height, from which the arm could not lift."""
    up = t.copy()
    up[2, 3] += RISE_CHECK * ctx.robot.scale if rise is None else rise
    near = nearest_branch(ctx, up, q)
    return near is not None and near[1] <= RISE_JUMP


def project_ends(ctx: PlannerContext, q: np.ndarray, psets: tuple[PoseSet, ...]) -> list[np.ndarray | None]:
    """For each configuration q[k] (K, n), the configuration in its IK branch whose TCP is exactly on the
    member of psets[k] nearest its TCP pose (None when that member has no IK solution near it); the K poses'
    IK in one batched call."""
    members = np.array([p.member(p.nearest_angle(ctx.model.fk(qk)[:3, :3])) for qk, p in zip(q, psets, strict=True)])
    branches, ok = ctx.robot.kinematics.ik_branches_many(members @ ctx.tcp_to_tool0)
    out: list[np.ndarray | None] = []
    for k in range(len(q)):
        near = _nearest_of(ctx, branches[k, ok[k]], q[k])
        out.append(near[0] if near is not None and near[1] <= PROJECT_JUMP else None)
    return out


@dataclass
class _PlaceCache:
    """What every candidate of a place pose shares, per worker: (angle, q, member pose) for every sampled
    member of the place set and IK branch, the frames' poses at those configurations, by frame name, and the
    set's boxes for ``motion_bound`` (None until first asked for: ``boxes_known``)."""

    branches: list[tuple[float, np.ndarray, np.ndarray]]
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    boxes: SetBoxes | None = None
    boxes_known: bool = False


def _place_cache(ctx: PlannerContext, goal: PoseSet) -> _PlaceCache:
    key = (goal.rotation.tobytes(), goal.position.tobytes(), goal.axis, goal.limit)
    cache = ctx.cache.setdefault("goals", {})
    if key not in cache:
        if len(cache) > 8:
            cache.clear()
        cache[key] = _PlaceCache(_member_branches(ctx, goal, PLACE_SAMPLES))
    return cache[key]


def _goal_branches(ctx: PlannerContext, goal: PoseSet) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(angle, q, member pose) for every sampled member of the place set and IK branch; the place is the
    same for every candidate of a request, so this is cached per place pose."""
    return _place_cache(ctx, goal).branches


def _goal_positions(ctx: PlannerContext, goal: PoseSet, points: tuple[tuple[str, tuple[float, float, float]], ...]
                    ) -> np.ndarray:
    """Positions (G, P, 3) m of body points at every configuration of ``_goal_branches(ctx, goal)``; the
    frames' poses there are computed once per worker and place pose, the points (the held object's differ
    by candidate) placed in them."""
    place = _place_cache(ctx, goal)
    out = np.empty((len(place.branches), len(points), 3))
    for k, (name, offset) in enumerate(points):
        if name not in place.frames:
            place.frames[name] = ctx.model.frame_poses(np.array([g[1] for g in place.branches]), name)
        pose = place.frames[name]
        out[:, k] = pose[:, :3, :3] @ np.asarray(offset, dtype=float) + pose[:, :3, 3]
    return out


def branch_class(q_start: np.ndarray, q_goal: np.ndarray) -> tuple[bool, ...]:
    """The IK branches of an end point pair: elbow up or down, wrist flipped or not, at each end."""
    return (bool(q_start[2] > 0), bool(np.sin(q_start[4]) > 0), bool(q_goal[2] > 0), bool(np.sin(q_goal[4]) > 0))


def choose_endpoints(ctx: PlannerContext, start: PoseSet, goal: PoseSet, obstacles: ObstacleModel,
                     extent: float, footprint: tuple[tuple[float, ...], ...] = (),
                     exclude: frozenset[tuple[bool, ...]] = frozenset(), approach_from: np.ndarray | None = None
                     ) -> tuple[np.ndarray | None, np.ndarray | None, float, float, Status, str]:
    """``_choose_endpoints`` with the grasp set sampled every GRASP_STEPS[0], and when no start is clear or
    none can lift (START_IN_COLLISION, IK_FAILED), every GRASP_STEPS[1]: most grasps have a clear start at
    the coarse samples, and the fine ones (three times the IK, spheres and pairs) only cost the few whose
    clear window is narrow."""
    for step in GRASP_STEPS:
        samples = 2 * math.ceil(start.limit / step - 1e-9) + 1
        out = _choose_endpoints(ctx, start, goal, obstacles, extent, footprint, exclude, samples, approach_from)
        if out[4] not in (Status.START_IN_COLLISION, Status.IK_FAILED):
            break
    return out


def _choose_endpoints(ctx: PlannerContext, start: PoseSet, goal: PoseSet, obstacles: ObstacleModel,
                      extent: float, footprint: tuple[tuple[float, ...], ...], exclude: frozenset[tuple[bool, ...]],
                      samples: int, approach_from: np.ndarray | None = None
                      ) -> tuple[np.ndarray | None, np.ndarray | None, float, float, Status, str]:
    """Pick IK end points: over ``samples`` members of the grasp set, sampled members of the place set and
    every IK branch (within limits, arm above
    the table) whose gripper points and robot spheres are clear of the obstacles (the held object's points
    too at the place), the pair with the smallest bang-bang time (a small penalty on rotating away from the
    nominal grasp breaks ties) whose two configurations can also rise in their own branch (``can_rise``: not
    at the edge of the workspace). At the place the spheres are checked against the raw map (``_goal_arm``).
    exclude: the ``branch_class`` of pairs already searched without a feasible horizon, not taken again.
    approach_from: the state (n,) an approach to the grasp starts from (the whole pick): each pair's time is
    the approach's too, the bang-bang time from there to the start configuration (its nearest whole turns),
    so that the grasp rotation and branch are the ones of the least total.

    Returns (q_start, q_goal, grasp angle, place angle, status, message); q None when none is valid.
    """
    cfg = ctx.cfg
    starts = _member_branches(ctx, start, samples)
    if not starts:
        return None, None, 0.0, 0.0, Status.IK_FAILED, \
            "no IK solution for the grasp within joint limits with the arm above the table"
    # the held object hangs under the TCP at the pick whatever the rotation: the gripper's points and the
    # robot's spheres are checked
    q_starts = np.array([s[1] for s in starts])
    depth = clear_of(obstacles, ctx, q_starts, ctx.gripper_points)
    if depth.min() > 0.0:
        return None, None, 0.0, 0.0, Status.START_IN_COLLISION, \
            f"every grasp rotation puts the gripper {1000 * depth.min():.1f} mm or more into obstacles " \
            "(clearance included)"
    # the robot's spheres at a start are looked at only when a pair with it comes up, fastest first (most
    # candidates take one of their first few): a batch of the next fastest starts at a time
    gripper_clear = depth <= 0.0
    qs = q_starts[gripper_clear]
    arm_depth: dict[int, float] = {}  # by index into qs: how far the robot's worst sphere is in at that start

    def blocked_starts() -> tuple[Status, str] | None:
        """START_IN_COLLISION when the robot is in the cell at every start the gripper clears (the starts not
        looked at yet in one batch; the message from the least deep one's spheres)."""
        missing = [k for k in range(len(qs)) if k not in arm_depth]
        if missing:
            worst = ctx.arm.rows(qs[missing], obstacles, jacobians=False).lower.max(axis=1)
            arm_depth.update(zip(missing, worst.tolist(), strict=True))
        best = min(range(len(qs)), key=lambda k: arm_depth[k])
        if arm_depth[best] <= 0.0:
            return None
        arm = ctx.arm.rows(qs[best][None], obstacles, jacobians=False).lower
        return Status.START_IN_COLLISION, \
            f"every grasp rotation and IK branch puts the robot into the cell: {_deepest(ctx, arm, np.ones(1, bool))}"

    goals = _goal_branches(ctx, goal)
    if not goals:
        failed = blocked_starts() or (Status.GOAL_IK_FAILED, "no IK solution for the place pose within joint limits")
        return None, None, 0.0, 0.0, *failed
    g_depth = _depth(obstacles, _goal_positions(ctx, goal, ctx.points_holding(start.member(0.0), extent, footprint)))
    if g_depth.min() > 0.0:
        failed = blocked_starts() or (Status.INFEASIBLE, "the held object at the place pose is "
                                      f"{1000 * g_depth.min():.1f} mm or more into obstacles")
        return None, None, 0.0, 0.0, *failed
    arm = _goal_arm(ctx, goal, obstacles)
    clear = (g_depth <= 0.0) & (arm.max(axis=1) <= 0.0)
    if not clear.any():
        failed = blocked_starts() or (Status.INFEASIBLE, "every place rotation and IK branch puts the robot into "
                                      f"the cell: {_deepest(ctx, arm, g_depth <= 0.0)}")
        return None, None, 0.0, 0.0, *failed
    goals = [g for g, c in zip(goals, clear, strict=True) if c]
    starts = [s for s, c in zip(starts, gripper_clear, strict=True) if c]
    q_min, q_max = ctx.q_limits
    qg = np.empty((len(qs), len(goals), qs.shape[1]))
    nearest_equivalents(np.array([g[1] for g in goals]), np.ascontiguousarray(qs), q_min, q_max, qg)
    t = bang_bang_times(qs[:, None, :], np.where(np.isnan(qg), np.inf, qg), cfg.v_max, cfg.a_max)
    t += ROTATION_PENALTY * np.abs(np.array([s[0] for s in starts]))[:, None]
    if approach_from is not None:
        near = np.empty((1, len(qs), qs.shape[1]))
        nearest_equivalents(np.ascontiguousarray(qs), np.asarray(approach_from, float)[None], q_min, q_max, near)
        t += bang_bang_times(np.asarray(approach_from, float)[None], near[0], cfg.v_max, cfg.a_max)[:, None]
    rises: dict[tuple[str, int], bool] = {}
    # the place configurations are the same for every candidate: their answers are kept per worker
    goal_rises = ctx.cache.setdefault("goal_rises", {})

    def rises_ok(kind: str, k: int, q: np.ndarray, pose: np.ndarray) -> bool:
        if kind == "g":
            key = (q.tobytes(), pose.tobytes())
            if key not in goal_rises:
                if len(goal_rises) > 512:
                    goal_rises.clear()
                goal_rises[key] = can_rise(ctx, q, pose)
            return goal_rises[key]
        if (kind, k) not in rises:
            rises[(kind, k)] = can_rise(ctx, q, pose)
        return rises[(kind, k)]

    order = np.argsort(t, axis=None)
    rows = order // t.shape[1]
    by_start = rows[np.sort(np.unique(rows, return_index=True)[1])].tolist()  # starts by their fastest pair

    n_goals = t.shape[1]
    tried = pos = 0
    while pos < len(order) and tried < MAX_PAIRS:
        i, j = divmod(int(order[pos]), n_goals)
        if not np.isfinite(t[i, j]):
            break
        if i not in arm_depth:
            # the robot's spheres at the next ARM_BATCH starts by their fastest pair (start i among them); every
            # pair left of a start they put into the cell goes
            batch = [k for k in by_start if k not in arm_depth][:ARM_BATCH]
            worst = ctx.arm.rows(qs[batch], obstacles, jacobians=False).lower.max(axis=1)
            arm_depth.update(zip(batch, worst.tolist(), strict=True))
            blocked = [k for k, w in zip(batch, worst.tolist(), strict=True) if w > 0.0]
            if blocked:
                rest = order[pos:]
                order = np.concatenate([order[:pos], rest[~np.isin(rest // n_goals, blocked)]])
            continue
        pos += 1
        tried += 1
        if branch_class(qs[i], qg[i, j]) in exclude:
            continue
        if rises_ok("s", i, qs[i], starts[i][2]) and rises_ok("g", j, goals[j][1], goals[j][2]):
            return qs[i], qg[i, j], starts[i][0], goals[j][0], Status.SUCCESS, ""
    failed = blocked_starts() or (Status.IK_FAILED,
                                  "no pair of grasp and place configurations from which the arm can lift straight up")
    return None, None, 0.0, 0.0, *failed


def pose_sets(cfg: PlannerConfig, grasp: np.ndarray, place: np.ndarray) -> tuple[PoseSet, PoseSet]:
    """A candidate's pick and place pose sets: the grasp (4, 4) turned about its grasp axis, the place (4, 4)
    about its approach axis, within the configured limits (both taken to ``geometry.canonical_pose``'s grid:
    the same poses in another frame give the same sets)."""
    grasp, place = canonical_pose(grasp), canonical_pose(place)
    return (PoseSet(grasp[:3, :3], grasp[:3, 3], 0, cfg.grasp_rotation_limit),
            PoseSet(place[:3, :3], place[:3, 3], 2, cfg.place_rotation_limit))


def _set_boxes(ctx: PlannerContext, pset: PoseSet) -> SetBoxes | None:
    angles, closed = set_angles(pset)
    return set_boxes(ctx.robot.kinematics.ik_branches_many, member_poses(pset, angles) @ ctx.tcp_to_tool0,
                     closed)


def motion_bound(ctx: PlannerContext, start: PoseSet, goal: PoseSet, within: float = -math.inf) -> float | None:
    """A lower bound (s) on every motion from the pick set ``start`` to the place set ``goal`` (``setbound``),
    or some time no greater than ``within`` once the search finds one; None when a set gives no bound. The
    place set's boxes are kept per worker with its other shared figures (``_place_cache``)."""
    shared = _place_cache(ctx, goal)
    if not shared.boxes_known:
        shared.boxes, shared.boxes_known = _set_boxes(ctx, goal), True
    place = shared.boxes
    pick = _set_boxes(ctx, start) if place is not None else None
    if pick is None or place is None:
        return None
    return least_time(pick, place, ctx.cfg.v_max, ctx.cfg.a_max, within)


def _pruned(ctx: PlannerContext, start: PoseSet, goal: PoseSet, index: int, prune: float,
            prune_index: int, approach: float = 0.0) -> tuple[str, float] | None:
    """Why candidate ``index`` cannot be the answer when candidate ``prune_index`` has a ``prune`` s motion
    (of equal motions the lower index wins; durations are whole controller steps), and its bound; None when
    it could be. ``approach``: s the candidate's approach takes at least (the whole pick: ``prune`` is the other's
    total of approach and transport, and the transport must beat it less this)."""
    if approach > 0 and approach >= prune:  # (every transport takes some time: the approach alone loses)
        return (f"cannot be faster than the {prune:.3f} s of candidate {prune_index}'s approach and transport: "
                f"every approach to its pick poses takes {approach:.3f} s or more"), approach
    dt = ctx.cfg.t_step
    limit = prune - approach - TIE if prune_index < index else prune - approach
    within = math.floor(limit / dt + 1e-9) * dt  # the longest motion that could still be the answer
    bound = motion_bound(ctx, start, goal, within)
    if bound is None or bound <= within + 1e-9:
        return None
    if approach > 0:
        return (f"cannot be faster than the {prune:.3f} s of candidate {prune_index}'s approach and "
                f"transport: every transport from its pick poses to the place poses takes {bound:.3f} s or more "
                f"(the bang-bang bound over both pose sets) and every approach {approach:.3f} s or more"), bound
    return (f"cannot be faster than the {prune:.3f} s motion of candidate {prune_index}: every motion from its "
            f"pick poses to the place poses takes {bound:.3f} s or more (the bang-bang bound over both pose "
            "sets)"), bound


def _deepest(ctx: PlannerContext, depth: np.ndarray, candidates: np.ndarray) -> str:
    """Words for the configuration whose deepest sphere is least deep, of depth (K, B) m and the rows
    ``candidates`` (K,) bool: what it is and how far in."""
    worst = np.where(candidates, depth.max(axis=1), np.inf)
    k = int(np.argmin(worst))
    b = int(np.argmax(depth[k]))
    return (f"at best the {ctx.arm.labels[b]} {1000 * depth[k, b]:.1f} mm into the obstacles "
            f"(planner.robot_clearance {1000 * ctx.cfg.robot_clearance:.0f} mm included)")


def _goal_arm(ctx: PlannerContext, goal: PoseSet, obstacles: ObstacleModel) -> np.ndarray:
    """(G, B) m how far each ball's worst sphere is into the scene at every configuration of
    ``_goal_branches(ctx, goal)``: once per request and place pose, against the raw map (every object still
    in it, a bound for every candidate) and the boxes; against ``obstacles`` when no request's envelope is
    known."""
    q = np.array([g[1] for g in _goal_branches(ctx, goal)]).reshape(-1, ctx.model.n_joints)
    env = ctx.cache.get("envelope")
    if env is None:
        return ctx.arm.rows(q, obstacles, jacobians=False).lower
    cache = ctx.cache.setdefault("goal_arm", {})
    if cache.get("envelope") is not env:
        cache.clear()
        cache["envelope"] = env
    key = (goal.rotation.tobytes(), goal.position.tobytes(), goal.axis, goal.limit)
    if key not in cache:
        raw = env.raw
        scene = ObstacleModel(origin=raw.origin, cell=raw.cell, req=_NO_POINTS, guide=_NO_POINTS,
                              boxes=ctx.cfg.boxes, clearance=ctx.cfg.clearance, ground=raw.z, tops=env.tops,
                              robot_clearance=ctx.cfg.robot_clearance, sphere_reach=env.sphere_reach,
                              sphere_own=env.sphere[None])
        cache[key] = ctx.arm.rows(q, scene, jacobians=False).lower
    return cache[key]


_FaceBox = tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float], tuple[float, float], np.ndarray]


def _face_box(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float) -> _FaceBox | None:
    """The picked object's box in the plane, as the planner's outline (``object_footprint``) and the check's
    held object (``held_object``) both take it: the grasp axis a (2,) (horizontal, unit), the top face's cell
    centres' offsets from the TCP of the grasp (4, 4) along it (u) and its normal (w), their extents (lo, hi)
    (u's no farther than ``jaw`` m either way across the jaws), and the face (ny, nx) bool. None for an empty
    face or a grasp axis that is not near horizontal."""
    axis = grasp[:2, 0]
    norm = float(np.hypot(axis[0], axis[1]))
    face = _top_face(raw, region)
    ys, xs = np.nonzero(face)
    if len(ys) == 0 or norm < 0.3:
        return None
    a = axis / norm
    dx = raw.origin[0] + xs * raw.cell - grasp[0, 3]
    dy = raw.origin[1] + ys * raw.cell - grasp[1, 3]
    u, w = dx * a[0] + dy * a[1], -dx * a[1] + dy * a[0]
    return (a, u, w, (max(float(u.min()), -jaw), min(float(u.max()), jaw)), (float(w.min()), float(w.max())),
            face)


def object_footprint(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float, extent: float = 0.0
                     ) -> tuple[tuple[float, ...], ...]:
    """The picked object's bottom outline as (x, y) m offsets in the base frame from the TCP of the grasp
    (4, 4), and, when something taller than TALL_HELD is held, the outline's four corners at the box's top too, as
    (x, y, z) with z the top's height over the TCP (a tall object tilting as the gripper turns swings its top
    corners wider than its bottom's), and points along the bottom outline's sides no farther apart than twice
    DILATE_FAR (most objects need none): in each of the eight directions of the grasp axis and its normal
    (horizontal) and their diagonals:
    the corner or side's middle of the box that ``held_object`` (and so the check) takes for it (the extent
    of its top face's cells along the axis, no farther than ``jaw`` m across the jaws, and along the normal);
    where that point is over a neighbour at the pick (a cell off the object within DILATE_NEAR higher than
    CAP_SLIDE above its bottom, ``extent`` m under the TCP: the box is larger than an object turned against
    the jaws, and the check passes what starts inside), the face's own farthest cell in that direction.
    Empty for a grasp whose axis is not near horizontal or an empty region."""
    box = _face_box(raw, region, grasp, jaw)
    if box is None:
        return ()
    a, u, w, us, ws, _ = box
    others = np.where(region, -np.inf, raw.z)
    reach = int(np.ceil(DILATE_NEAR / raw.cell))
    bottom = float(grasp[2, 3]) - extent

    def over_neighbour(x: float, y: float) -> bool:
        ix = int(round((grasp[0, 3] + x - raw.origin[0]) / raw.cell))
        iy = int(round((grasp[1, 3] + y - raw.origin[1]) / raw.cell))
        near = others[max(iy - reach, 0): iy + reach + 1, max(ix - reach, 0): ix + reach + 1]
        return near.size > 0 and float(near.max()) > bottom + CAP_SLIDE

    out: list[tuple[float, ...]] = []
    tops: list[tuple[float, ...]] = []
    rise = float(raw.z[box[5]].max()) - float(grasp[2, 3])  # the box's top (its face's highest cell) over the TCP
    for su, sw in ((1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1)):
        uk = us[1] if su > 0 else us[0] if su < 0 else (us[0] + us[1]) / 2
        wk = ws[1] if sw > 0 else ws[0] if sw < 0 else (ws[0] + ws[1]) / 2
        corner = (uk * a[0] - wk * a[1], uk * a[1] + wk * a[0])
        if extent > 0 and over_neighbour(*corner):
            k = int(np.argmax(su * u + sw * w))
            uk, wk = min(max(float(u[k]), -jaw), jaw), float(w[k])
            corner = (uk * a[0] - wk * a[1], uk * a[1] + wk * a[0])
        if corner not in out:
            out.append(corner)
            if su and sw and extent > 0 and rise + extent > TALL_HELD:
                tops.append((*corner, rise))
    if extent <= 0 or len(out) < 2:
        return (*out, *tops)
    # along the outline's sides, as many more as keep every point of them within DILATE_FAR of one (the map's
    # envelope, dilated by that away from the grasp, then holds the whole bottom edge clear, not only its points)
    ring = np.array(out + out[:1])
    sides: list[tuple[float, ...]] = []
    for p0, p1 in zip(ring[:-1], ring[1:], strict=True):
        n = int(np.ceil(np.linalg.norm(p1 - p0) / (2 * DILATE_FAR) - 1e-9))
        sides += [tuple(float(v) for v in p0 + (p1 - p0) * k / n) for k in range(1, n)]
    return (*out, *sides, *tops)


def _top_face(raw: HeightMap, region: np.ndarray) -> np.ndarray:
    """The picked object's top face: its cells (``obstacles.picked_region``, grown by a cell for its edges and
    with its shadow) less a cell all round, and only those the camera saw (a filled shadow between the object
    and a wall looks like more of its top); the region itself when nothing is left."""
    inner = ndimage.binary_erosion(region, iterations=1) & raw.observed
    return inner if inner.any() else region


def held_object(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float, extent: float,
                tcp_start: np.ndarray) -> HeldObject | None:
    """The held object as a box fixed to the TCP, from its sensed top face at the grasp (4, 4): across the
    grasp axis (horizontal) and along its normal the extent of the face's cell centres (max-pooled cells at
    its edges hold its top wherever it covers them: the centres are within half a cell of its sides; at most
    ``jaw`` m either way across the jaws), from ``extent`` m below the TCP up to the face's highest cell;
    placed in the TCP frame of the motion's start tcp_start (4, 4). None when nothing is held or sensed, or
    the grasp axis is not near horizontal."""
    box = _face_box(raw, region, grasp, jaw) if extent > 0 else None
    if box is None:
        return None
    a2, _, _, (u_lo, u_hi), (w_lo, w_hi), face = box
    a = np.array([a2[0], a2[1], 0.0])
    b = np.array([-a[1], a[0], 0.0])
    bottom = float(grasp[2, 3]) - extent
    top = max(float(raw.z[face].max()), bottom + raw.cell)
    centre = grasp[:3, 3] + (u_lo + u_hi) / 2 * a + (w_lo + w_hi) / 2 * b
    centre[2] = (bottom + top) / 2
    size = np.array([max(u_hi - u_lo, raw.cell), w_hi - w_lo, top - bottom])
    rot = tcp_start[:3, :3].T
    return HeldObject(rot @ (centre - tcp_start[:3, 3]), rot @ np.column_stack([a, b, [0.0, 0.0, 1.0]]), size)


def nominal_points(ctx: PlannerContext, tcp: np.ndarray, extent: float,
                   footprint: tuple[tuple[float, float], ...] = ()) -> np.ndarray:
    """(P, 3) m, the collision points with the TCP at pose tcp (4, 4), whatever the IK branch."""
    tool0 = tcp @ invert_transform(ctx.model.tcp_offset)
    frames = {"tcp": tcp, "tool0": tool0}
    return np.array([frames[f][:3, :3] @ np.asarray(o) + frames[f][:3, 3]
                     for f, o in ctx.points_holding(tcp, extent, footprint)])


def _vias(ctx: PlannerContext, raw: HeightMap, q_start: np.ndarray, q_goal: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Configurations above the start and the goal at a safe height, same orientations (the baseline's
    via points, and the initial guess when the direct path collides): (q_lift, q_over, lift m, lower m).

    A via that needs no raise, or has no IK solution, is its end point itself."""
    cfg = ctx.cfg
    tops = [float(raw.z.max())]
    if len(cfg.boxes):
        tops.append(float((cfg.boxes[:, 2] + cfg.boxes[:, 5] / 2).max()))
    safe = max(tops) + cfg.object_extent + cfg.clearance + SAFE_MARGIN
    out = []
    lifted = ctx.cache.setdefault("lifted", {})  # the place end is often the same configuration
    for q_end in (q_start, q_goal):
        key = (q_end.tobytes(), safe)
        if key not in lifted:
            if len(lifted) > 256:
                lifted.clear()
            up = ctx.model.fk(q_end)
            rise = max(0.0, safe - up[2, 3])
            up[2, 3] += rise
            near = nearest_branch(ctx, up, q_end) if rise > 0.01 else None
            lifted[key] = (near[0], rise) if near is not None else (q_end, 0.0)
        out.append(lifted[key])
    return out[0][0], out[1][0], out[0][1], out[1][1]


def _nominal_baseline(ctx: PlannerContext, raw: HeightMap, grasp: np.ndarray, goal: PoseSet,
                      q_pick: np.ndarray, q_place: np.ndarray) -> Baseline | None:
    """The paper's baseline: lift/move/lower from the grasp (4, 4) as the grasp planner gave it to the
    place pose as given (the goal set's member 0) -- no rotation about either free axis -- in the IK branches
    of the planned motion's ends q_pick, q_place (n,); None when either pose has no IK solution there."""
    pick = nearest_branch(ctx, grasp, q_pick)
    # the place pose's own branches are the goal set's unrotated members, solved once per worker
    placed = np.array([q for a, q, _ in _goal_branches(ctx, goal) if a == 0.0])
    put = _nearest_of(ctx, placed, q_place, above_table=True)
    if pick is None or put is None:
        return None
    q0, q1 = pick[0], put[0]
    q_lift, q_over, lift, lower = _vias(ctx, raw, q0, q1)
    return baseline_times(q0, q_lift, q_over, q1, lift, lower, ctx.cfg.v_max, ctx.cfg.a_max)


def _envelope(ctx: PlannerContext, raw: HeightMap) -> Envelope:
    """The scene's envelope, computed once per raw map (every candidate of a request shares it)."""
    env = ctx.cache.get("envelope")
    reach = ctx.arm.fine_reach(ctx.cfg.robot_clearance)
    if env is None or env.raw is not raw or env.clearance != ctx.cfg.clearance or env.sphere_reach != reach:
        env = ctx.cache["envelope"] = scene_envelope(raw, ctx.cfg.clearance, reach)
    return env


def _retreat(ctx: PlannerContext, raw: HeightMap, q_end: np.ndarray, holding: bool) -> np.ndarray | None:
    """The configuration of q_end's IK branch with the TCP backed out until it is RETREAT_MARGIN above
    everything within RETREAT_RADIUS of it (a square of cells; at least RETREAT_MIN, at most RETREAT_MAX m):
    straight up when ``holding`` an object where it lay (the pick: the object leaves what it rests on, its
    neighbours beside it, upwards, whatever the gripper's tilt), else back along the approach axis (TCP z:
    the place, the way the object is lowered onto it). None when that pose has no IK solution near q_end."""
    tcp = ctx.model.fk(q_end)
    axis = np.array([0.0, 0.0, -1.0]) if holding else tcp[:3, 2]
    # (the square around the disk: a bound, and a slice's maximum costs microseconds)
    lo = np.floor((tcp[:2, 3] - RETREAT_RADIUS - raw.origin) / raw.cell).astype(int)
    hi = np.ceil((tcp[:2, 3] + RETREAT_RADIUS - raw.origin) / raw.cell).astype(int) + 1
    near = raw.z[max(lo[1], 0): max(hi[1], 0), max(lo[0], 0): max(hi[0], 0)]
    top = max(float(near.max()) if near.size else FLOOR_Z, FLOOR_Z)
    rise = max(top + RETREAT_MARGIN - float(tcp[2, 3]), 0.0) / max(-float(axis[2]), 0.5)
    back = tcp.copy()
    back[:3, 3] -= min(max(rise, RETREAT_MIN), RETREAT_MAX) * axis
    found = nearest_branch(ctx, back, q_end)
    return found[0] if found is not None and found[1] <= VIA_JUMP else None


def _guesses(problem: MotionProblem, ctx: PlannerContext, raw: HeightMap, q_start: np.ndarray,
             q_goal: np.ndarray, q_lift: np.ndarray, q_over: np.ndarray) -> Iterator[list[np.ndarray]]:
    """The vias of a search's initial guesses, in the order tried, each worked out only when the search asks
    for it (none at all when a warm start ends the search first): none (the straight joint-space path) when
    that path is clear; up out of the pick, up to the safe height, over and down along the place's approach
    axis (``_retreat``, ``_vias``); up and over at the safe height in the end points' own orientations."""
    v_direct = violations(problem, smooth_path([q_start, q_goal], 64, problem.t_step)[0])
    given: list[list[np.ndarray]] = []

    def new(path: list[np.ndarray]) -> bool:
        if any(len(path) == len(p) and all(np.array_equal(a, b) for a, b in zip(path, p, strict=True))
               for p in given):
            return False
        given.append(path)
        return True

    if max(v_direct.obstacle, v_direct.box, v_direct.arm) <= 0.0 and new([]):
        yield []
    out_s, out_g = _retreat(ctx, raw, q_start, holding=True), _retreat(ctx, raw, q_goal, holding=False)
    if out_s is not None or out_g is not None:
        a = out_s if out_s is not None else q_start
        b = out_g if out_g is not None else q_goal
        up_a, up_b, _, _ = _vias(ctx, raw, a, b)
        ups = [up for up, end in ((up_a, a), (up_b, b)) if np.abs(up - end).max() <= VIA_JUMP]
        path = [q for q in (out_s, *ups, out_g) if q is not None]
        if new(path):
            yield path
    # a via in another IK branch than its end point (the lift left the branch's reach) is no guide: the path
    # through it swings the arm around
    lifted = [via for via, end in ((q_lift, q_start), (q_over, q_goal)) if np.abs(via - end).max() <= VIA_JUMP]
    if new(lifted):
        yield lifted


def plan_candidate(ctx: PlannerContext, raw: HeightMap, index: int, grasp: np.ndarray, place: np.ndarray,
                   deadline: float, beat: float = math.inf, robot_check: bool = True,
                   warm: Sequence[Trajectory] = (), beat_index: int | None = None,
                   keep_history: bool = False, prune: float = math.inf, prune_index: int | None = None,
                   approach_from: np.ndarray | None = None) -> CandidateOutcome:
    """Plan candidate ``index`` whose TCP pose at the pick is ``grasp`` (4, 4) to ``place`` (4, 4) (both taken
    to ``geometry.canonical_pose``'s grid first: the same poses in another frame plan the same).

    deadline: time.monotonic() by which to return (the best trajectory found by then is kept).
    beat: the fastest motion (s) another candidate of the request already has; once this one provably
    cannot be faster, its horizon is not shortened further (branch and bound: it is still planned and
    checked, its motion is feasible but not minimal, and the message says so).
    warm: motions of other candidates of the scene (``waves.warm_starts``); the nearest is this one's first guess
    (``minimize_horizon``). The outcome depends on these inputs alone (but for ``deadline``).
    beat_index: the candidate whose motion ``beat`` is: when it is below ``index`` a motion as fast as
    ``beat`` could not be the answer either (of equal motions the lower index wins), and is not searched.
    robot_check: check a motion no slower than ``beat`` with the robot's own geometry (``robotcheck``) here;
    when False, the outcome is not robot-checked and its check waits in ``pending_checks`` (a request's pool
    checks only the motions that can be its answer, after planning).
    keep_history: the outcome's ``history`` holds every feasible motion of the search (for plots; otherwise
    empty: each is converted to the controller's grid for it).
    prune, prune_index: a motion (s) another candidate has and that candidate: when no motion of this one
    could beat it (``motion_bound`` over both pose sets), it is not planned (PRUNED). Unlike ``beat`` this
    decides what the outcome is, so a pool passes only what does not depend on the order candidates finish.
    approach_from: the state (n,) the candidate's approach will start from (``core.approach``): its end points
    are chosen for the least approach and transport together (``choose_endpoints``), and ``beat`` is then a
    total of approach and transport: the transport must beat it less the approach's bound over the whole pick set
    (``approach_set_bound``: wherever the search's rotations take the transport's start).
    """
    t0 = time.perf_counter()
    cfg, model = ctx.cfg, ctx.model
    bound = beat - TIE if beat_index is not None and beat_index < index else beat  # what the search must beat
    # (the same grasp given in another frame differs by round-off: taken to a grid, it is the same numbers)
    grasp, place = canonical_pose(grasp), canonical_pose(place)

    def done(status: Status, message: str, **kw) -> CandidateOutcome:
        return CandidateOutcome(index=index, status=status, message=message,
                                planning_time=time.perf_counter() - t0, **kw)

    start, goal = pose_sets(cfg, grasp, place)
    # with an approach, ``prune`` and ``beat`` are totals: the approach's bound over the whole pick set comes off
    # (wherever the search's rotations take the transport's start, its approach takes at least this; ~1 ms, not
    # worked out when neither is known)
    least = 0.0
    if approach_from is not None and (math.isfinite(bound) or (prune_index is not None and math.isfinite(prune))):
        from gomp_ros.core.approach import approach_set_bound  # (it builds on this module)

        least = approach_set_bound(ctx, start, approach_from)
    if prune_index is not None and math.isfinite(prune):
        pruned = _pruned(ctx, start, goal, index, prune, prune_index, least)
        if pruned is not None:
            return done(Status.PRUNED, pruned[0], stats={"set_bound": pruned[1]})
    base_map, region, floor = without_picked(raw, grasp, cfg.gripper_half_width - JAW_MARGIN)
    # the picked object rests on what is under it: it cannot hang lower than that at the pick
    extent = float(np.clip(grasp[2, 3] - floor, 0.0, cfg.object_extent))
    footprint = object_footprint(raw, region, grasp, cfg.gripper_half_width - JAW_MARGIN, extent)
    slides = np.arange(len(ctx.points_holding(grasp, extent, footprint))) >= len(ctx.gripper_points)  # held
    # the held object rests on what is under it: its points may not go below where they start
    nominal = nominal_points(ctx, grasp, extent, footprint)
    caps = nominal[:, 2] - np.where(slides, 0.0, CAP_MARGIN)
    obstacles = build_obstacles(base_map, region, grasp, caps, cfg.boxes, cfg.clearance,
                                pick_radius=cfg.gripper_half_width + 0.03, envelope=_envelope(ctx, raw),
                                sphere_reach=ctx.arm.fine_reach(cfg.robot_clearance),
                                robot_clearance=cfg.robot_clearance, slides=slides,
                                starts=nominal[:, :2])
    q_min, q_max = ctx.q_limits
    problem = MotionProblem(model, obstacles, ctx.gripper_points, start, goal, cfg.v_max, cfg.a_max, cfg.t_step,
                            q_min, q_max, cfg.qp_solver, extent, partial(project_ends, ctx), ctx.arm,
                            object_footprint=footprint)
    # the fastest pair of end points first; when its search finds no feasible horizon (the pair changes the
    # elbow or the wrist branch and every path between them sweeps the arm through the cell), the fastest pair
    # of other branches, BRANCH_TRIES pairs at most
    searched: set[tuple[bool, ...]] = set()
    tried: list[tuple[int, bool]] = []
    stats: dict[str, float] = {}
    # with an approach, the pair of least approach and transport together first, its transport's bracket only at
    # its first horizon (JOINT_BRACKETS): a rotation or branch that shortens the approach can put the transport's
    # path into the cell (its bracket then grows the horizon for the rest of the candidate's share, to a motion
    # slower than the whole pick it saved); then the transport's own pair, as without an approach
    joint = approach_from is not None
    while True:
        q_start, q_goal, th, ph, status, msg = choose_endpoints(ctx, start, goal, obstacles, extent, footprint,
                                                                frozenset(searched),
                                                                approach_from if joint else None)
        if q_start is None or q_goal is None:
            if not searched:
                return done(status, msg)
            break
        pair = branch_class(q_start, q_goal)
        searched.add(pair)
        q_lift, q_over, lift, lower = _vias(ctx, raw, q_start, q_goal)
        own = bound - least  # (what the transport must beat)
        if joint and own < bang_bang_time(q_start, q_goal, cfg.v_max, cfg.a_max):
            joint = False  # (its transport's own bound already loses to the fastest total known: not searched)
            searched.discard(pair)
            continue
        search = minimize_horizon(problem, q_start, q_goal,
                                  partial(_guesses, problem, ctx, raw, q_start, q_goal, q_lift, q_over),
                                  deadline, [(t.q, t.v, t.t_step) for t in warm], own,
                                  brackets=JOINT_BRACKETS if joint else None, strict=approach_from is not None,
                                  bracket_iterations=JOINT_ITERATIONS if joint else MAX_ITERATIONS)
        tried += search.tried
        for k, v in search.stats.items():
            stats[k] = stats.get(k, 0.0) + v if k in ADDED_STATS else v
        if search.best is not None or search.timed_out:
            break
        if joint:  # (the same branches may still get out by the transport's own pair: not excluded yet)
            joint = False
            searched.discard(pair)
            stats["joint_given_up"] = 1.0
            continue
        if len(searched) >= BRANCH_TRIES:
            break
    if search.best is None:
        status = Status.TIMED_OUT if search.timed_out else Status.INFEASIBLE
        pairs = f" from {len(searched)} pairs of IK branches" if len(searched) > 1 else ""
        blocked = " (the initial path runs too deep into the cell at every horizon tried)" \
            if stats.get("blocked_guess") else ""
        why = "the time budget ran out before a feasible horizon" if search.timed_out else \
            f"no feasible trajectory up to {max(h for h, _ in tried) * cfg.t_step:.2f} s{pairs}{blocked}"
        return done(status, why, horizons=tuple(tried), stats=stats)
    search.tried[:0] = tried[:len(tried) - len(search.tried)]
    search.stats.update({k: stats[k] for k in ADDED_STATS if k in stats}, branch_pairs=float(len(searched)))
    cm = CheckModel(model, base_map.dilated(CHECK_DILATE), region, caps - 0.001, cfg.boxes, (), start, goal,
                    q_min, q_max, cfg.v_max, cfg.a_max, slides)
    checked: dict[int, tuple[Trajectory, CheckReport]] = {}
    ends: dict[int, dict] = {}  # ``finish``'s figures of a motion's end points, by the SQP result's id
    held_at = partial(held_object, raw, region, grasp, cfg.gripper_half_width - JAW_MARGIN, extent)

    def passes(r: SQPResult, robot: bool, until: float, slowest: float) -> bool:
        """r on the controller's grid passes the check (the held object as grasped at its start); with
        ``robot``, a motion no slower than ``slowest`` (the others cannot be chosen: they need not pay for
        it) is checked with the robot's own geometry too, unless ``until`` (monotonic s) has passed."""
        prior = checked.get(id(r))
        if prior is not None and prior[1].ok and not prior[1].robot_checked:
            t, report = prior  # (passed without the robot's geometry while planning)
        else:
            t = to_controller_grid(r, cfg.t_step)
            report = check_trajectory(t, dataclasses.replace(cm, points=problem.points_for(t.q[0])))
        if report.ok and robot and t.duration <= slowest + 1e-9 and time.monotonic() > until:
            # (the answer is being sent without this candidate: its check would only hold the core up)
            report = dataclasses.replace(report, ok=False, failures=(*report.failures, LATE_CHECK))
        elif report.ok and robot and t.duration <= slowest + 1e-9:
            scene = Scene(base_map, cfg.boxes, held_at(model.fk(t.q[0])), region)
            found = check_robot(t, ctx.geometry, model, scene)
            report = dataclasses.replace(report, ok=found.ok, failures=report.failures + found.failures,
                                         robot_checked=True)
        checked[id(r)] = t, report
        return report.ok

    def finish(first: SQPResult, elapsed: float) -> CandidateOutcome:
        """The outcome of search.best (``checked``), ``first`` the one the search or the check started from."""
        repaired = ""
        if search.best is not first:
            # a point dipped into an obstacle between waypoints: constrained at every controller step, or longer
            (old, why), (new, _) = checked[id(first)], checked[id(search.best)]
            how = "this longer one passes" if new.duration > old.duration else \
                "re-solved at every controller step, the same duration passes"
            repaired = f"the {old.duration:.3f} s motion failed the check ({why.message}); {how}"
            search.stats["repaired"] = 1.0
        traj, report = checked[id(search.best)]
        if id(search.best) not in ends:  # (the motion's end figures: the same when its check comes later)
            t_start, t_goal = model.fk(traj.q[0]), model.fk(traj.q[-1])
            own = baseline_times(traj.q[0], q_lift, q_over, traj.q[-1], lift, lower, cfg.v_max, cfg.a_max)
            base = _nominal_baseline(ctx, raw, grasp, goal, traj.q[0], traj.q[-1]) or own
            ends[id(search.best)] = dict(
                grasp_rotation=start.nearest_angle(t_start[:3, :3]),
                place_rotation=goal.nearest_angle(t_goal[:3, :3]),
                grasp_pose=t_start, place_pose=t_goal,
                baseline_duration=base.default_speed, baseline_limits_duration=base.at_limits,
                baseline_own_ends_duration=own.at_limits,
                lower_bound=bang_bang_time(traj.q[0], traj.q[-1], cfg.v_max, cfg.a_max))
        common = dict(
            **ends[id(search.best)],
            horizons=tuple(search.tried),
            history=tuple(checked[id(r)][0] if id(r) in checked else to_controller_grid(r, cfg.t_step)
                          for r in search.history) if keep_history else (),
            warm_source=None if search.seed is None else Trajectory(search.seed.q, search.seed.v, search.seed.t_step),
            check=report, stats={**search.stats, "initial_grasp_rotation": th, "initial_place_rotation": ph,
                                  "initial_lower_bound": bang_bang_time(q_start, q_goal, cfg.v_max, cfg.a_max)},
        )
        out = partial(CandidateOutcome, index=index, planning_time=elapsed, **common)
        if not report.ok and LATE_CHECK in report.failures:
            return out(status=Status.TIMED_OUT, message=f"{LATE_CHECK} of its {traj.duration:.3f} s motion")
        if not report.ok:
            return out(status=Status.CHECK_FAILED, message=f"trajectory failed the check: {report.message}")
        settled = (f"stopped at {traj.duration:.3f} s: no shorter horizon left could beat the {beat:.3f} s motion "
                   "already planned" if search.stats.get("settled") else "")
        # a motion slower than one already planned cannot be the answer: the robot's own geometry was not checked
        unchecked = "" if report.robot_checked or not robot_check else \
            f"not checked with the robot's meshes: slower than the {beat:.3f} s motion already planned"
        return out(status=Status.SUCCESS, message="; ".join(m for m in (settled, repaired, unchecked) if m),
                   trajectory=traj)

    first = search.best
    search.stats["search_runs"] = float(len(search.tried))  # (the horizons of the search, before any repair's)
    if approach_from is not None and math.isfinite(bound):
        # the whole pick: a transport whose total with its approach's bound cannot beat the fastest total known is
        # pruned (as ``pool.with_approach`` would) whatever its check finds (a repair only lengthens it): not checked
        from gomp_ros.core.approach import cannot_beat

        why = cannot_beat(ctx, approach_from, first.q[0], first.horizon * first.t_step, beat, beat_index, index)
        if why is not None:
            return done(Status.PRUNED, why, horizons=tuple(search.tried), stats=search.stats)
    if not passes(first, robot_check, deadline, beat):
        repair(problem, search, deadline, partial(passes, robot=robot_check, until=deadline, slowest=beat))
    outcome = finish(first, time.perf_counter() - t0)
    if robot_check or not outcome.ok:
        return outcome

    def check_later(until: float) -> CandidateOutcome:
        """This candidate's motion checked with the robot's own geometry by ``until`` (monotonic s), and
        repaired (``timeopt.repair``) when it fails: the outcome anew."""
        t1 = time.perf_counter()
        before = search.best
        if not passes(before, True, until, math.inf):
            repair(problem, search, until, partial(passes, robot=True, until=until, slowest=math.inf))
        # (the message tells of the last repair: the check's, or the one made while planning)
        done = finish(before if search.best is not before else first, outcome.planning_time)
        done.stats["robot_check_time"] = time.perf_counter() - t1
        return done

    pending_checks(ctx)[index] = check_later
    return outcome


def pending_checks(ctx: PlannerContext) -> dict[int, Callable[[float], CandidateOutcome]]:
    """The candidates of the current request planned without the robot's geometry (``plan_candidate``'s
    ``robot_check=False``), by index: each a function that checks it by a deadline (monotonic s), repairs
    it when it fails, and gives its outcome anew. A worker drops them with its request's map."""
    return ctx.cache.setdefault("pending_checks", {})


def check_pending(ctx: PlannerContext, index: int, until: float) -> CandidateOutcome:
    """Candidate ``index``'s deferred check (``pending_checks``), by ``until`` (monotonic s)."""
    later = pending_checks(ctx).pop(index, None)
    if later is None:
        return CandidateOutcome(index=index, status=Status.WORKER_FAILED,
                                message="its plan is no longer held by the worker that made it")
    return later(until)


def check_holding(ctx: PlannerContext, hm: HeightMap) -> None:
    """The robot check of the arm standing still over ``hm`` with a held object: every kernel of the check
    used once (``warm_up``, ``precompile``)."""
    q = np.zeros((2, ctx.model.n_joints))
    held = HeldObject(np.array([0.0, 0.0, -0.03]), np.eye(3), np.array([0.03, 0.03, 0.05]))
    check_robot(Trajectory(q, np.zeros_like(q), ctx.cfg.t_step), ctx.geometry, ctx.model,
                Scene(hm, ctx.cfg.boxes, held, np.zeros(hm.shape, dtype=bool)))


def warm_up(ctx: PlannerContext) -> None:
    """Plan one made-up candidate (a grasp 10 cm above the place pose, over an empty table) so that a
    worker's first real request does not pay for first calls: the place pose's IK branches and their lift
    checks (cached), its pose set's bound boxes (cached), the solvers' and filters' first use. What it leaves
    in the caches for the made-up scene is dropped."""
    place = pose_to_matrix(ctx.cfg.place_pose)
    grasp = place.copy()
    grasp[2, 3] += 0.1
    n = 41
    origin = place[:2, 3] - 0.1
    table = HeightMap(origin, 0.005, np.zeros((n, n)), np.ones((n, n), dtype=bool))
    try:
        plan_candidate(ctx, table, 0, grasp, place, time.monotonic() + 1.0)
        # branch and bound's pose-set bound: its kernels, and the place set's boxes (cached) for the place pose
        motion_bound(ctx, *pose_sets(ctx.cfg, grasp, place))
        # (that plan holds nothing: else a worker's first request loads the held object's kernel within its deadline)
        check_holding(ctx, table)
    except Exception as exc:  # a warm-up must never keep a worker from starting
        log.debug("warm-up failed: %s", exc)
    for body in ctx.geometry.bodies:  # the check's surface samples, whether or not that plan reached the check
        body.groups()
    for key in ("envelope", "lifted", "goal_arm", "pending_checks"):
        ctx.cache.pop(key, None)
