"""One candidate from grasp pose to checked trajectory: pruned by the bound, end points (``endpoints``), the held
object (``held``), obstacle model, horizon search from its initial paths (``guesses``), the independent check and
its repair, baselines. Runs in a worker process; imports no ROS.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from gomp_ros.core.approach import cannot_beat, descent_of
from gomp_ros.core.baseline import baseline_times
from gomp_ros.core.check import CHECK_DILATE, CheckModel, check_trajectory
from gomp_ros.core.context import PlannerContext, envelope
from gomp_ros.core.endpoints import branch_class, choose_endpoints, motion_bound, pose_sets, project_ends
from gomp_ros.core.geometry import canonical_pose, pose_to_matrix
from gomp_ros.core.guesses import guesses, nominal_baseline, vias
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.held import CAP_MARGIN, JAW_MARGIN, held_object, nominal_points, object_footprint
from gomp_ros.core.obstacles import DILATE_NEAR, ObstacleModel, build_obstacles, without_picked
from gomp_ros.core.pickbound import PickBounds, pick_bounds
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import (
    DECIDED_BELOW,
    LATE_CHECK,
    NOT_CHECKED,
    CandidateOutcome,
    CheckReport,
    Status,
    Trajectory,
    to_beat,
)
from gomp_ros.core.robotcheck import HELD, HeldObject, Scene, check_robot
from gomp_ros.core.sqp import LIMIT_MARGIN, MAX_ITERATIONS, MotionProblem, SQPResult
from gomp_ros.core.timeopt import (
    Stopped,
    bang_bang_time,
    longest_bound,
    minimize_horizon,
    repair,
    search_step,
    shortest_motion,
    shortest_search,
    to_controller_grid,
)

log = logging.getLogger(__name__)


# with an approach: the horizons the bracket of the pair of least approach and transport together tries (the first,
# ~1.15x its bound) before the transport's own pair is searched instead
JOINT_BRACKETS = 1
JOINT_ITERATIONS = 5  # and the SQP iterations each of its runs may take (on the suite and the development cells
# from above, 96 % of its feasible runs took 1-5; one that does not converge in 15 at an awkward rotation cost ~90 ms)
BRANCH_TRIES = 3  # end point pairs of different IK branches searched when the first has no feasible horizon
ADDED_STATS = ("qp_time", "qp_iterations", "sqp_iterations", "horizons")  # summed over those searches


def _pruned(ctx: PlannerContext, start: PoseSet, goal: PoseSet, index: int, prune: float,
            prune_index: int | None, pick: PickBounds | None = None) -> tuple[str, dict[str, float]] | None:
    """Why candidate ``index`` cannot be the answer when candidate ``prune_index`` has a ``prune`` s motion
    (of equal motions the lower index wins; a transport is a whole number of the search's steps, an approach of
    controller steps; None: a motion already planned, whose index is not known), and its stats: the bound that
    says so (``set_bound``, the transport's over both pose sets; ``pick_bound``, the whole pick's) and the least
    time (s) it could take (``DECIDED_BELOW``; with an approach, a total); None when it could be. ``pick``: the
    candidate's bounds of its approach and its whole pick (``pickbound``: ``prune`` is the other's total of
    approach and transport)."""
    whose = f"candidate {prune_index}'s" if prune_index is not None else "the fastest"
    approach = pick.approach if pick is not None else 0.0
    if approach > 0 and approach >= prune:  # (every transport takes some time: the approach alone loses)
        return (f"cannot be faster than the {prune:.3f} s of {whose} approach and transport: "
                f"every approach to its pick poses takes {approach:.3f} s or more"), \
            {"set_bound": 0.0, DECIDED_BELOW: approach}
    dt = ctx.cfg.t_step
    limit = prune if prune_index is None else to_beat(prune, prune_index, index)
    # the largest bound whose transport could still be the answer: the search's motions are whole steps of its grid,
    # planned within LIMIT_MARGIN of the limits, so a bound a little under ``limit`` loses too (a tie with a lower
    # index; ``timeopt.shortest_motion``)
    within = longest_bound(limit - approach, dt, ctx.cfg.v_max)
    # (with an approach, the transport's bound from the pick set's boxes, its members out of reach left out)
    bound = pick.transport(within) if pick is not None and pick.boxed else motion_bound(ctx, start, goal, within)
    if pick is not None and bound is not None and bound <= within + 1e-9:
        # (approach and transport are whole controller steps each: a total that could still be the answer is too)
        longest = math.floor(limit / dt + 1e-9) * dt
        total = pick.total(longest)
        if total is None or total <= longest + 1e-9:
            return None
        return (f"cannot be faster than the {prune:.3f} s of {whose} approach and transport: every approach "
                f"to its pick poses and transport from there to the place poses take {total:.3f} s or "
                "more together (the bang-bang bounds of the two, rotation by rotation over its pick poses)"), \
            {"pick_bound": total, DECIDED_BELOW: total}
    if bound is None or bound <= within + 1e-9:
        return None
    shortest = shortest_motion(bound, dt, ctx.cfg.v_max)  # (the shortest transport the search could end at)
    grid = (f", {bound:.3f} s at the limits, planned at {100 * LIMIT_MARGIN:.1f} % of them on the search's "
            f"{1000 * search_step(dt, ctx.cfg.v_max):.0f} ms grid")
    if approach > 0:
        return (f"cannot be faster than the {prune:.3f} s of {whose} approach and "
                f"transport: every transport from its pick poses to the place poses takes {shortest:.3f} s or more "
                f"(the bang-bang bound over both pose sets{grid}) and every approach {approach:.3f} s or more"), \
            {"set_bound": bound, DECIDED_BELOW: shortest + approach}
    of = f"candidate {prune_index}" if prune_index is not None else "the fastest candidate"
    return (f"cannot be faster than the {prune:.3f} s motion of {of}: every motion from its "
            f"pick poses to the place poses takes {shortest:.3f} s or more (the bang-bang bound over both pose "
            f"sets{grid})"), {"set_bound": bound, DECIDED_BELOW: shortest}


def plan_candidate(ctx: PlannerContext, raw: HeightMap, index: int, grasp: np.ndarray, place: np.ndarray,
                   deadline: float, beat: float = math.inf, robot_check: bool = True,
                   warm: Sequence[Trajectory] = (), beat_index: int | None = None,
                   keep_history: bool = False, prune: float = math.inf, prune_index: int | None = None,
                   approach_from: np.ndarray | None = None,
                   beat_now: Callable[[], tuple[float, int]] | None = None,
                   warm_source: bool = True) -> CandidateOutcome:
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
    could beat it (``motion_bound`` over both pose sets), it is not planned (PRUNED), and its search's bracket does
    not grow past it (``minimize_horizon``'s ``cap``: a bracket that found no motion within it ends the candidate,
    PRUNED). Unlike ``beat`` this decides what the outcome is (and what its warm source is), so a pool passes only
    what does not depend on the order candidates finish.
    approach_from: the state (n,) the candidate's approach will start from (``core.approach``): its end points
    are chosen for the least approach and transport together (``choose_endpoints``), and ``beat`` is then a
    total of approach and transport: the transport must beat it less the approach's bound over the whole pick set
    (``pickbound.pick_bounds``: wherever the search's rotations take the transport's start).
    beat_now: with an approach, the fastest total of the request known now and its candidate (s, index; index -1:
    none), asked before each of the search's SQP runs: once the whole pick's bounds say this candidate cannot beat
    it, the search stops there and the candidate is PRUNED (what another worker found meanwhile, as ``beat``).
    warm_source: whether another candidate may warm-start from this one's motion (its search's ``seed``, the outcome's
    ``warm_source``). When not (a request's last wave), the search's tries at its own end points' bound are cut by
    ``beat`` too (``minimize_horizon``'s ``strict``, as with an approach): a motion that cannot beat it is nobody's
    answer and nobody's warm start; and ``beat`` prunes it as ``prune`` does (PRUNED when its bounds say it cannot
    beat it: the reason holds whatever order the candidates finished in, and decides no other one's outcome).
    """
    t0 = time.perf_counter()
    cfg, model = ctx.cfg, ctx.model
    bound = beat if beat_index is None else to_beat(beat, beat_index, index)  # what the search must beat
    # (the same grasp given in another frame differs by round-off: taken to a grid, it is the same numbers)
    grasp, place = canonical_pose(grasp), canonical_pose(place)

    def done(status: Status, message: str, **kw) -> CandidateOutcome:
        return CandidateOutcome(index=index, status=status, message=message,
                                planning_time=time.perf_counter() - t0, **kw)

    start, goal = pose_sets(cfg, grasp, place)
    # with an approach, ``prune`` and ``beat`` are totals: the approach's bound over the whole pick set comes off
    # (wherever the search's rotations take the transport's start, its approach takes at least this; ~1 ms, not
    # worked out when neither is known)
    least, pick = 0.0, None
    if approach_from is not None and (math.isfinite(bound) or (prune_index is not None and math.isfinite(prune))):
        pick = pick_bounds(ctx, start, goal, approach_from)
        least = pick.approach
    if prune_index is not None and math.isfinite(prune):
        pruned = _pruned(ctx, start, goal, index, prune, prune_index, pick)
        if pruned is not None:
            return done(Status.PRUNED, pruned[0], stats=pruned[1])
    # the whole pick: a transport whose total with its approach cannot beat the fastest total known is pruned
    # after its search whatever it finds (``cannot_beat``, below); when the bounds over the pose sets already say
    # so, before it (unlike ``prune``, ``beat`` depends on the order candidates finish, as that prune does). So is
    # a candidate of the request's last wave: nobody's warm start, what it is pruned for decides no other outcome
    whole_beat = math.isfinite(bound) and (approach_from is not None or not warm_source)
    if whole_beat and bound < prune:
        pruned = _pruned(ctx, start, goal, index, beat, beat_index, pick)
        if pruned is not None:
            return done(Status.PRUNED, pruned[0], stats=pruned[1])
    base_map, region, floor = without_picked(raw, grasp, cfg.gripper_half_width - JAW_MARGIN)
    # the picked object rests on what is under it: it cannot hang lower than that at the pick
    extent = float(np.clip(grasp[2, 3] - floor, 0.0, cfg.object_extent))
    footprint = object_footprint(raw, region, grasp, cfg.gripper_half_width - JAW_MARGIN, extent)

    def held_model(fp: tuple[tuple[float, ...], ...]) -> tuple[np.ndarray, np.ndarray, ObstacleModel]:
        """The held points (bool per collision point), their heights' caps and the obstacle model, with the held
        object's bottom outline ``fp``."""
        slides = np.arange(len(ctx.points_holding(grasp, extent, fp))) >= len(ctx.gripper_points)  # held
        # the held object rests on what is under it: its points may not go below where they start
        nominal = nominal_points(ctx, grasp, extent, fp)
        caps = nominal[:, 2] - np.where(slides, 0.0, CAP_MARGIN)
        return slides, caps, build_obstacles(base_map, region, grasp, caps, cfg.boxes, cfg.clearance,
                                             pick_radius=cfg.gripper_half_width + 0.03, envelope=envelope(ctx, raw),
                                             sphere_reach=ctx.arm.fine_reach(cfg.robot_clearance),
                                             robot_clearance=cfg.robot_clearance, slides=slides,
                                             starts=nominal[:, :2])

    slides, caps, obstacles = held_model(footprint)
    q_min, q_max = ctx.q_limits
    problem = MotionProblem(model, obstacles, ctx.gripper_points, start, goal, cfg.v_max, cfg.a_max, cfg.t_step,
                            q_min, q_max, cfg.qp_solver, extent, partial(project_ends, ctx), ctx.arm,
                            object_footprint=footprint)

    finest: list[MotionProblem | None] = []  # (made when a repair first asks for it)

    def finer() -> MotionProblem | None:
        """For a repair (``timeopt.repair``, which tries it first) of a motion whose held object failed the robot's
        check: the problem with the held object's bottom sides sampled for the pick zone's smaller envelope
        (``object_footprint``'s spacing DILATE_NEAR), None when that adds no point or something else failed (the
        points cannot help there). (The search without them: every candidate would pay for the points, 10-20 % of a
        median grasp's time.)"""
        failed = checked.get(id(search.best))
        if failed is None or not any(HELD in f for f in failed[1].failures):
            return None
        if not finest:
            fp = object_footprint(raw, region, grasp, cfg.gripper_half_width - JAW_MARGIN, extent,
                                  spacing=DILATE_NEAR)
            finest.append(None if len(fp) == len(footprint) else
                          dataclasses.replace(problem, obstacles=held_model(fp)[2], object_footprint=fp))
        return finest[0]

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
    own = bound - least  # (what the transport must beat)
    # a search ends no lower than the horizon it assumes infeasible (``shortest_search``): when that, with the
    # approach's bound, already loses to ``prune``, it is not run, and when the search from the transport's own
    # fastest end points is not, the candidate is pruned (``prune`` does not depend on the order of finishing)
    prunes = prune_index is not None and math.isfinite(prune)
    to_prune = to_beat(prune, prune_index, index) if prunes else math.inf  # (what the candidate must beat)
    limit = to_prune + 1e-9
    by_beat = whole_beat and bound + 1e-9 < limit  # (``beat`` prunes the search too: see above)
    if by_beat:
        limit = bound + 1e-9
    joint_lowest = math.inf  # (the joint pair's, when its search was left out: planned again, it could be run)
    cap = to_prune - least  # (what the transport's bracket may reach)
    stop, beaten = None, []  # (with an approach and ``beat_now``: why a total found meanwhile prunes it)
    if approach_from is not None and beat_now is not None:
        seen = bound  # (the total it was last tested against)

        def stop() -> bool:
            nonlocal pick, seen
            now, holder = beat_now()
            if holder < 0 or holder == index or now >= seen:
                return False
            seen = now
            if pick is None:
                pick = pick_bounds(ctx, start, goal, approach_from)
            why = _pruned(ctx, start, goal, index, now, holder, pick)
            if why is not None:
                beaten.append(why)
            return why is not None
    while True:
        q_start, q_goal, th, ph, status, msg = choose_endpoints(ctx, start, goal, obstacles, extent, footprint,
                                                                frozenset(searched),
                                                                approach_from if joint else None)
        if q_start is None or q_goal is None:
            if not searched:
                return done(status, msg)
            break
        lowest = least + shortest_search(problem, q_start, q_goal) if (prunes or by_beat) and not searched \
            else math.inf
        if joint and (own < bang_bang_time(q_start, q_goal, cfg.v_max, cfg.a_max) or lowest > limit):
            joint = False  # (its transport's own bound, or its search's, already loses to a total known: not searched)
            joint_lowest = lowest
            continue
        if not joint and not searched and min(lowest, joint_lowest) > limit:
            lowest = min(lowest, joint_lowest)
            ends = f"search from its fastest end points ends at {lowest - least:.3f} s or more"
            total, holder = (beat, beat_index) if by_beat else (prune, prune_index)
            whose = f"candidate {holder}'s" if holder is not None else "the fastest"
            of = f"candidate {holder}" if holder is not None else "the fastest candidate"
            why = f"the {total:.3f} s motion of {of}: its {ends}" if approach_from is None else \
                f"the {total:.3f} s of {whose} approach and transport: its transport's {ends} " \
                f"and every approach takes {least:.3f} s or more"
            return done(Status.PRUNED, f"cannot be faster than {why}",
                        stats={"search_bound": lowest, DECIDED_BELOW: lowest})
        pair = branch_class(q_start, q_goal)
        searched.add(pair)
        q_lift, q_over, lift, lower = vias(ctx, raw, q_start, q_goal)
        try:
            search = minimize_horizon(problem, q_start, q_goal,
                                      partial(guesses, problem, ctx, raw, q_start, q_goal, q_lift, q_over),
                                      deadline, [(t.q, t.v, t.t_step) for t in warm], own,
                                      brackets=JOINT_BRACKETS if joint else None,
                                      strict=approach_from is not None or not warm_source,
                                      bracket_iterations=JOINT_ITERATIONS if joint else MAX_ITERATIONS, stop=stop,
                                      cap=cap)
        except Stopped as stopped:
            why, figures = beaten[-1]
            return done(Status.PRUNED, f"{why} (a total found while it was searched)",
                        horizons=(*tried, *stopped.args[0].tried), stats={**stats, **figures, "stopped": 1.0})
        tried += search.tried
        for k, v in search.stats.items():
            stats[k] = stats.get(k, 0.0) + v if k in ADDED_STATS else v
        if search.best is not None or search.timed_out:
            break
        if "capped" in search.stats and not joint:  # (as a search that found a slower motion: no other pair)
            whose = "approach and transport" if approach_from is not None else "motion"
            return done(Status.PRUNED, f"cannot be faster than the {prune:.3f} s {whose} of candidate {prune_index}: "
                        f"its search found no transport within {cap:.3f} s",
                        horizons=tuple(tried), stats={**stats, DECIDED_BELOW: prune})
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

    def own_points(r: SQPResult) -> bool:
        """Whether r failed the check of the planner's own points (not the robot's bodies after it)."""
        return not checked[id(r)][1].robot_checked

    def finish(first: SQPResult, elapsed: float) -> CandidateOutcome:
        """The outcome of search.best (``checked``; not checked yet when it is not there), ``first`` the one the
        search or the check started from."""
        repaired = ""
        if search.best is not first:
            # a point dipped into an obstacle between waypoints: constrained at every controller step, or longer
            (old, why), (new, _) = checked[id(first)], checked[id(search.best)]
            grid = "with the heights between its waypoints" if search.best.t_step == first.t_step else \
                "at every controller step"
            how = "this longer one passes" if new.duration > old.duration else \
                f"re-solved {grid}, the same duration passes"
            repaired = f"the {old.duration:.3f} s motion failed the check ({why.message}); {how}"
            search.stats["repaired"] = 1.0
        traj, report = checked.get(id(search.best)) or (to_controller_grid(search.best, cfg.t_step), None)
        if id(search.best) not in ends:  # (the motion's end figures: the same when its check comes later)
            t_start, t_goal = model.fk(traj.q[0]), model.fk(traj.q[-1])
            own = baseline_times(traj.q[0], q_lift, q_over, traj.q[-1], lift, lower, cfg.v_max, cfg.a_max)
            base = nominal_baseline(ctx, raw, grasp, goal, traj.q[0], traj.q[-1]) or own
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
        settled = (f"stopped at {traj.duration:.3f} s: no shorter horizon left could beat the {beat:.3f} s motion "
                   "already planned" if search.stats.get("settled") else "")
        if report is None:  # (``lazy``: its check waits in ``pending_checks`` until it could be the answer)
            later = f"{NOT_CHECKED}: no faster than the {beat:.3f} s motion already planned"
            return out(status=Status.SUCCESS, message="; ".join(m for m in (settled, later) if m), trajectory=traj)
        if not report.ok and LATE_CHECK in report.failures:
            return out(status=Status.TIMED_OUT, message=f"{LATE_CHECK} of its {traj.duration:.3f} s motion")
        if not report.ok:
            return out(status=Status.CHECK_FAILED, message=f"trajectory failed the check: {report.message}")
        # a motion slower than one already planned cannot be the answer: the robot's own geometry was not checked
        unchecked = "" if report.robot_checked or not robot_check else \
            f"not checked with the robot's meshes: slower than the {beat:.3f} s motion already planned"
        return out(status=Status.SUCCESS, message="; ".join(m for m in (settled, repaired, unchecked) if m),
                   trajectory=traj)

    first = search.best
    search.stats["search_runs"] = float(len(search.tried))  # (the horizons of the search, before any repair's)
    if approach_from is None and "open_from" in search.stats:  # (with an approach, the pairs tried depend on it too)
        search.stats[DECIDED_BELOW] = search.stats["open_from"]
    if approach_from is not None and math.isfinite(bound):
        # the whole pick: a transport whose total with its approach's bound cannot beat the fastest total known is
        # pruned (as ``pool.with_approach`` would) whatever its check finds (a repair only lengthens it): not checked
        why = cannot_beat(ctx, approach_from, first.q[0], first.horizon * first.t_step, beat, beat_index, index)
        if why is not None:
            return done(Status.PRUNED, why, horizons=tuple(search.tried), stats=search.stats)
    # a motion slower than one already planned cannot be the answer: in a request's pool (``robot_check`` False)
    # its check, and the repair a failed one needs, wait until it could be (``pending_checks``: after the faster
    # ones have failed theirs); on cells where the held object leaves the table, most of those motions have a
    # mm-deep dip to repair
    lazy = not robot_check and first.horizon * first.t_step > own + 1e-9
    if not lazy and not passes(first, robot_check, deadline, beat):
        repair(problem, search, deadline, partial(passes, robot=robot_check, until=deadline, slowest=beat),
               swept_grid=own_points(first), finer=finer)
    outcome = finish(first, time.perf_counter() - t0)
    if robot_check or not outcome.ok:
        return outcome

    def check_later(until: float) -> CandidateOutcome:
        """This candidate's motion checked with the robot's own geometry by ``until`` (monotonic s), and
        repaired (``timeopt.repair``) when it fails: the outcome anew."""
        t1 = time.perf_counter()
        before = search.best
        if not passes(before, True, until, math.inf):
            repair(problem, search, until, partial(passes, robot=True, until=until, slowest=math.inf),
                   swept_grid=own_points(before), finer=finer)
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


def bounds_and_descent(ctx: PlannerContext, grasp: np.ndarray, place: np.ndarray) -> None:
    """Branch and bound's pose-set bound (its kernels, and the place set's boxes, cached, for ``place``), the whole
    pick's bounds and an approach's descent to ``grasp`` (the IK chain along its line), each used once
    (``warm_up``, ``precompile``)."""
    sets = pose_sets(ctx.cfg, grasp, place)
    motion_bound(ctx, *sets)
    whole = pick_bounds(ctx, *sets, np.zeros(ctx.model.n_joints))
    whole.transport(), whole.total()
    q, ok = ctx.robot.kinematics.ik_branches_many((grasp @ ctx.tcp_to_tool0)[None])
    if ok[0].any():
        descent_of(ctx, q[0, ok[0]][0])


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
        bounds_and_descent(ctx, grasp, place)
        # (that plan holds nothing: else a worker's first request loads the held object's kernel within its deadline)
        check_holding(ctx, table)
    except Exception as exc:  # a warm-up must never keep a worker from starting
        log.debug("warm-up failed: %s", exc)
    for body in ctx.geometry.bodies:  # the check's surface samples, whether or not that plan reached the check
        body.groups()
    for key in ("envelope", "lifted", "goal_arm", "pending_checks", "descents", "pick_boxes"):
        ctx.cache.pop(key, None)
