"""A candidate's end points: its pick and place pose sets, their IK branches (within the joint limits, the arm
above the table), which pair of grasp rotation, place rotation and branches the search starts from (clear of
the cell, able to lift, the least bang-bang time: ``choose_endpoints``), the projection of a motion's ends back
onto the sets, and the bound on every motion between the two sets (``motion_bound``). Imports no ROS."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext, envelope
from gomp_ros.core.geometry import canonical_pose
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.ik import ARM_FRAMES
from gomp_ros.core.ik_kernels import nearest_equivalents
from gomp_ros.core.obstacles import ObstacleModel
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import Status
from gomp_ros.core.setbound import SetBoxes, least_time, member_poses, set_angles, set_boxes
from gomp_ros.core.timeopt import bang_bang_times

# grasp rotations sampled, at least this often: first coarsely, then (when no start is clear or can lift) finely:
# a leaning approach's clear window can be narrower than the coarse step
GRASP_STEPS = (math.radians(15.0), math.radians(5.0))
PLACE_SAMPLES = 12
RISE_CHECK = 0.1  # m for a UR5 (in proportion for other arms), an end configuration must be able to move this far
# up in its own branch
RISE_JUMP = 0.6  # rad, largest joint change allowed for that rise
PROJECT_JUMP = 0.2  # rad, largest joint change accepted from projecting an end point onto its set
MAX_PAIRS = 64  # end point pairs tried, fastest first, for can_rise
ARM_BATCH = 4  # start configurations whose robot spheres are evaluated at a time (fastest pairs first)
TABLE_CLEARANCE = 0.005  # m, the arm's link origins above the table (a first filter of IK branches)
ROTATION_PENALTY = 0.02  # s per rad, prefer the nominal grasp when the bound ties
_NO_POINTS = np.zeros((0, 1, 1))  # an obstacle model for the robot's spheres alone has no points' maps


def nearest_equivalent(q: np.ndarray, ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """Per joint, the 2pi-equivalent of each row of q (K, n) nearest ref (n,) within the limits (NaN if none):
    ``ik_kernels.nearest_equivalents`` for one reference."""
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
    q = nearest_equivalent(q[ok], np.zeros(q.shape[-1]), q_min, q_max)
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
    return nearest_of(ctx, _analytic_branches(ctx, t), q)


def nearest_of(ctx: PlannerContext, branches: np.ndarray, q: np.ndarray, above_table: bool = False
               ) -> tuple[np.ndarray, float] | None:
    """Of IK branches (K, n), the 2pi-equivalent (within the joint limits) nearest q (n,), with the arm above
    the table (``above_table``: the branches are known to be), and its largest joint change (rad)."""
    if len(branches) == 0:
        return None
    q_min, q_max = ctx.q_limits
    near = nearest_equivalent(branches, q, q_min, q_max)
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
        near = nearest_of(ctx, branches[k, ok[k]], q[k])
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


def _set_key(pset: PoseSet) -> tuple[bytes, bytes, int, float]:
    """A pose set as a key of the worker's caches (its pose, free axis and limit)."""
    return pset.rotation.tobytes(), pset.position.tobytes(), pset.axis, pset.limit


def place_cache(ctx: PlannerContext, goal: PoseSet) -> _PlaceCache:
    key = _set_key(goal)
    cache = ctx.cache.setdefault("goals", {})
    if key not in cache:
        if len(cache) > 8:
            cache.clear()
        cache[key] = _PlaceCache(_member_branches(ctx, goal, PLACE_SAMPLES))
    return cache[key]


def goal_branches(ctx: PlannerContext, goal: PoseSet) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(angle, q, member pose) for every sampled member of the place set and IK branch; the place is the
    same for every candidate of a request, so this is cached per place pose."""
    return place_cache(ctx, goal).branches


def goal_positions(ctx: PlannerContext, goal: PoseSet, points: tuple[tuple[str, tuple[float, float, float]], ...]
                   ) -> np.ndarray:
    """Positions (G, P, 3) m of body points at every configuration of ``goal_branches(ctx, goal)``; the
    frames' poses there are computed once per worker and place pose, the points (the held object's differ
    by candidate) placed in them."""
    place = place_cache(ctx, goal)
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


def pose_sets(cfg: PlannerConfig, grasp: np.ndarray, place: np.ndarray) -> tuple[PoseSet, PoseSet]:
    """A candidate's pick and place pose sets: the grasp (4, 4) turned about its grasp axis, the place (4, 4)
    about its approach axis, within the configured limits (both taken to ``geometry.canonical_pose``'s grid:
    the same poses in another frame give the same sets)."""
    grasp, place = canonical_pose(grasp), canonical_pose(place)
    return (PoseSet(grasp[:3, :3], grasp[:3, 3], 0, cfg.grasp_rotation_limit),
            PoseSet(place[:3, :3], place[:3, 3], 2, cfg.place_rotation_limit))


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

    goals = goal_branches(ctx, goal)
    if not goals:
        failed = blocked_starts() or (Status.GOAL_IK_FAILED, "no IK solution for the place pose within joint limits")
        return None, None, 0.0, 0.0, *failed
    g_depth = _depth(obstacles, goal_positions(ctx, goal, ctx.points_holding(start.member(0.0), extent, footprint)))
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


def _deepest(ctx: PlannerContext, depth: np.ndarray, candidates: np.ndarray) -> str:
    """Words for the configuration whose deepest sphere is least deep, of depth (K, B) m and the rows
    ``candidates`` (K,) bool: what it is and how far in."""
    worst = np.where(candidates, depth.max(axis=1), np.inf)
    k = int(np.argmin(worst))
    b = int(np.argmax(depth[k]))
    return (f"at best the {ctx.arm.labels[b]} {1000 * depth[k, b]:.1f} mm into the obstacles "
            f"(planner.robot_clearance {1000 * ctx.cfg.robot_clearance:.0f} mm included)")


def _goal_arm(ctx: PlannerContext, goal: PoseSet, obstacles: ObstacleModel | None) -> np.ndarray:
    """(G, B) m how far each ball's worst sphere is into the scene at every configuration of
    ``goal_branches(ctx, goal)``: once per request and place pose, against the raw map (every object still
    in it, a bound for every candidate) and the boxes; against ``obstacles`` when no request's envelope is
    known."""
    q = np.array([g[1] for g in goal_branches(ctx, goal)]).reshape(-1, ctx.model.n_joints)
    env = ctx.cache.get("envelope")
    if env is None:
        assert obstacles is not None
        return ctx.arm.rows(q, obstacles, jacobians=False).lower
    cache = ctx.cache.setdefault("goal_arm", {})
    if cache.get("envelope") is not env:
        cache.clear()
        cache["envelope"] = env
    key = _set_key(goal)
    if key not in cache:
        raw = env.raw
        scene = ObstacleModel(origin=raw.origin, cell=raw.cell, req=_NO_POINTS, guide=_NO_POINTS,
                              boxes=ctx.cfg.boxes, clearance=ctx.cfg.clearance, ground=raw.z, tops=env.tops,
                              robot_clearance=ctx.cfg.robot_clearance, sphere_reach=env.sphere_reach,
                              sphere_own=env.sphere[None])
        cache[key] = ctx.arm.rows(q, scene, jacobians=False).lower
    return cache[key]


def prepare_map(ctx: PlannerContext, raw: HeightMap, place: np.ndarray) -> None:
    """What every candidate of a request against the raw map ``raw`` shares, worked out before the request comes
    (a worker waiting between requests: ``pool.PlannerPool.prepare``): the scene's envelope and, for ``place``
    (4, 4), the place set's arm against it (``_goal_arm``). A request then finds them kept, and its outcomes are
    the same as without (a request on an image mapped 50 ms before it, on the development cells: 10.5-10.8 ms more
    than on a map already used, 2.1-2.8 ms prepared)."""
    envelope(ctx, raw)
    _goal_arm(ctx, pose_sets(ctx.cfg, place, place)[1], None)


def _set_boxes(ctx: PlannerContext, pset: PoseSet) -> SetBoxes | None:
    angles, closed = set_angles(pset)
    return set_boxes(ctx.robot.kinematics.ik_branches_many, member_poses(pset, angles) @ ctx.tcp_to_tool0,
                     closed)


def place_boxes(ctx: PlannerContext, goal: PoseSet) -> SetBoxes | None:
    """The place set's ``setbound`` boxes (None: it gives none), kept per worker with its other shared figures
    (``place_cache``)."""
    shared = place_cache(ctx, goal)
    if not shared.boxes_known:
        shared.boxes, shared.boxes_known = _set_boxes(ctx, goal), True
    return shared.boxes


def _pick_boxes(ctx: PlannerContext, start: PoseSet) -> SetBoxes | None:
    """The pick set's ``setbound`` boxes, kept for the last pick set asked for (a candidate's bound is asked for
    against the waves' fastest motion and again against the request's: the same boxes)."""
    key = _set_key(start)
    kept = ctx.cache.get("pick_boxes")
    if kept is None or kept[0] != key:
        kept = ctx.cache["pick_boxes"] = (key, _set_boxes(ctx, start))
    return kept[1]


def motion_bound(ctx: PlannerContext, start: PoseSet, goal: PoseSet, within: float = -math.inf) -> float | None:
    """A lower bound (s) on every motion from the pick set ``start`` to the place set ``goal`` (``setbound``),
    or some time no greater than ``within`` once the search finds one; None when a set gives no bound
    (``place_boxes``)."""
    place = place_boxes(ctx, goal)
    pick = _pick_boxes(ctx, start) if place is not None else None
    if pick is None or place is None:
        return None
    return least_time(pick, place, ctx.cfg.v_max, ctx.cfg.a_max, within)
