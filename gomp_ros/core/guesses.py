"""A search's initial paths: the vias above the end points at a safe height (the baseline's too), the back-out
from the pick straight up and from the place along its approach axis, and the order the horizon search tries
them in (``guesses``); the paper's lift/move/lower baseline from them. Imports no ROS."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from gomp_ros.core.baseline import Baseline, baseline_times
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.endpoints import goal_branches, nearest_branch, nearest_of
from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.sqp import MotionProblem, clear_path
from gomp_ros.core.timeopt import smooth_path

SAFE_MARGIN = 0.03  # m, baseline lift above everything plus the held object
VIA_JUMP = 1.0  # rad, largest joint change from an end point to its via that the initial guess goes through
RETREAT_RADIUS = 0.1  # m around the TCP whose highest cell an initial guess's first via backs out above
RETREAT_MARGIN = 0.03  # m above that cell
RETREAT_MIN = 0.03  # m, the shortest back-out along the approach axis
RETREAT_MAX = 0.2  # m, the longest


def vias(ctx: PlannerContext, raw: HeightMap, q_start: np.ndarray, q_goal: np.ndarray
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


def nominal_baseline(ctx: PlannerContext, raw: HeightMap, grasp: np.ndarray, goal: PoseSet,
                     q_pick: np.ndarray, q_place: np.ndarray) -> Baseline | None:
    """The paper's baseline: lift/move/lower from the grasp (4, 4) as the grasp planner gave it to the
    place pose as given (the goal set's member 0) -- no rotation about either free axis -- in the IK branches
    of the planned motion's ends q_pick, q_place (n,); None when either pose has no IK solution there."""
    pick = nearest_branch(ctx, grasp, q_pick)
    # the place pose's own branches are the goal set's unrotated members, solved once per worker
    placed = np.array([q for a, q, _ in goal_branches(ctx, goal) if a == 0.0])
    put = nearest_of(ctx, placed, q_place, above_table=True)
    if pick is None or put is None:
        return None
    q0, q1 = pick[0], put[0]
    q_lift, q_over, lift, lower = vias(ctx, raw, q0, q1)
    return baseline_times(q0, q_lift, q_over, q1, lift, lower, ctx.cfg.v_max, ctx.cfg.a_max)


def retreat(ctx: PlannerContext, raw: HeightMap, q_end: np.ndarray, holding: bool) -> np.ndarray | None:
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


def guesses(problem: MotionProblem, ctx: PlannerContext, raw: HeightMap, q_start: np.ndarray,
            q_goal: np.ndarray, q_lift: np.ndarray, q_over: np.ndarray) -> Iterator[list[np.ndarray]]:
    """The vias of a search's initial guesses, in the order tried, each worked out only when the search asks
    for it (none at all when a warm start ends the search first): none (the straight joint-space path) when
    that path is clear; up out of the pick, up to the safe height, over and down along the place's approach
    axis (``retreat``, ``vias``); up and over at the safe height in the end points' own orientations."""
    direct = clear_path(problem, smooth_path([q_start, q_goal], 64, problem.t_step)[0])
    given: list[list[np.ndarray]] = []

    def new(path: list[np.ndarray]) -> bool:
        if any(len(path) == len(p) and all(np.array_equal(a, b) for a, b in zip(path, p, strict=True))
               for p in given):
            return False
        given.append(path)
        return True

    if direct and new([]):
        yield []
    out_s, out_g = retreat(ctx, raw, q_start, holding=True), retreat(ctx, raw, q_goal, holding=False)
    if out_s is not None or out_g is not None:
        a = out_s if out_s is not None else q_start
        b = out_g if out_g is not None else q_goal
        up_a, up_b, _, _ = vias(ctx, raw, a, b)
        ups = [up for up, end in ((up_a, a), (up_b, b)) if np.abs(up - end).max() <= VIA_JUMP]
        path = [q for q in (out_s, *ups, out_g) if q is not None]
        if new(path):
            yield path
    # a via in another IK branch than its end point (the lift left the branch's reach) is no guide: the path
    # through it swings the arm around
    lifted = [via for via, end in ((q_lift, q_start), (q_over, q_goal)) if np.abs(via - end).max() <= VIA_JUMP]
    if new(lifted):
        yield lifted
