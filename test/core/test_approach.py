"""The approach (gomp_ros.core.approach): from a start state down to the grasp the transport starts from.

A generated scene (3 objects, 4 candidates, its own seed), each candidate's transport planned first; every
approach is checked against the scene's ground truth (``scenegen.verify.verify_approach``: the whole robot's
meshes, nothing held, the descent's line and speed), not against the planner's own model.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from helpers import with_boxes

from gomp_ros.core.approach import (
    approach_bound,
    descent,
    descent_least,
    descent_of,
    plan_approach,
    pre_grasp,
)
from gomp_ros.core.check import hermite
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.endpoints import motion_bound, pose_sets
from gomp_ros.core.geometry import canonical_pose, pose_to_matrix
from gomp_ros.core.pickbound import pick_bounds
from gomp_ros.core.planner import plan_candidate
from gomp_ros.core.results import DECIDED_BELOW, Status
from gomp_ros.core.timeopt import bang_bang_time
from gomp_ros.scenegen import SceneSpec, generate, scene_config, scene_height_map
from gomp_ros.scenegen.verify import verify_approach

SEED = 3
BUDGET = 30.0  # s: generous, so that the outcomes do not depend on the machine's speed
# above the bin and beside it (the shoulder turned away), elbow up, wrist down
STARTS = {"above": np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]),
          "beside": np.array([1.0, -1.2, 1.3, -1.67, -1.57, 0.3])}


@pytest.fixture(scope="module")
def cell():
    spec = SceneSpec(n_candidates=(4, 4), n_objects=(3, 3))
    truth = generate(spec, SEED)
    cfg = scene_config(spec, truth)
    raw = scene_height_map(truth, spec)
    ctx = PlannerContext.create(cfg)
    place = pose_to_matrix(cfg.place_pose)
    transports = [plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET)
                  for i, g in enumerate(truth.candidate_matrices())]
    return truth, cfg, ctx, raw, transports


def _verify(cell, index, out, q_start):
    truth, cfg, ctx, _, transports = cell
    t = out.trajectory
    return verify_approach(truth, index, t.q, t.v, t.t_step, out.descent_start, transports[index].trajectory.q[0],
                           q_start, ctx.model, cfg.v_max, cfg.a_max, cfg.approach_speed, cfg.grasp_rotation_limit,
                           cfg.gripper_half_width, cfg.finger_length, cfg.gripper_boxes)


@pytest.mark.parametrize("start", sorted(STARTS))
def test_every_planned_transport_gets_an_approach_valid_by_the_ground_truth(cell, start) -> None:
    truth, cfg, ctx, raw, transports = cell
    planned = [i for i, o in enumerate(transports) if o.ok]
    assert len(planned) >= 3, [o.message for o in transports]
    for i in planned:
        q_grasp = transports[i].trajectory.q[0]
        out = plan_approach(ctx, raw, STARTS[start], q_grasp, time.monotonic() + BUDGET)
        assert out.ok, (i, out.status, out.message)
        report = _verify(cell, i, out, STARTS[start])
        assert report.ok, (i, report.failures)
        # the descent: the pre-grasp approach_distance back along the grasp's approach axis, at rest there
        k = round(out.descent_start / cfg.t_step)
        grasp = ctx.model.fk(q_grasp)
        pre = ctx.model.fk(out.trajectory.q[k])
        np.testing.assert_allclose(pre[:3, 3], pre_grasp(grasp, cfg.approach_distance)[:3, 3], atol=1e-6)
        assert not np.any(out.trajectory.v[k])
        # the motion to the pre-grasp is near its own bang-bang bound (GOMP's, not a cautious one)
        assert out.lower_bound <= out.descent_start <= 1.25 * out.lower_bound + 0.1, (i, out.descent_start)
        # branch and bound's bounds of the approach are bounds: never above the approach planned, the one over
        # the whole pick set no higher than the one for its grasp configuration
        assert approach_bound(ctx, STARTS[start], q_grasp) <= out.duration + 1e-9
        grasp_set, _ = pose_sets(cfg, canonical_pose(truth.candidate_matrices()[i]), pose_to_matrix(cfg.place_pose))
        over_set = pick_bounds(ctx, grasp_set, None, STARTS[start]).approach
        assert over_set <= approach_bound(ctx, STARTS[start], q_grasp) + 1e-9


@pytest.mark.parametrize("start", sorted(STARTS))
def test_the_pick_sets_approach_bound_counts_the_descents_joint_time_on_a_slow_arm(
        cell, start, monkeypatch: pytest.MonkeyPatch) -> None:
    """At UR's default joint speed (1.05 rad/s, 1.4 rad/s^2) the descent takes the joints longer than its
    Cartesian profile (``descent_least``): the bound over the pick set counts each stretch's descent joint by
    joint and is higher than with the Cartesian least alone, and still no higher than the bound of the
    approach to any sampled grasp of the set (every IK branch that has a descent)."""
    import gomp_ros.core.pickbound as pickbound

    truth, cfg, _, _, _ = cell
    slow = PlannerContext.create(dataclasses.replace(cfg, v_max=np.full(6, 1.05), a_max=np.full(6, 1.4)))
    tighter = 0
    for g in truth.candidate_matrices():
        grasp_set, _ = pose_sets(cfg, canonical_pose(g), pose_to_matrix(cfg.place_pose))
        bound = pick_bounds(slow, grasp_set, None, STARTS[start]).approach
        with monkeypatch.context() as m:
            m.setattr(pickbound, "_approach_times", lambda *a, **k: np.full(1, np.inf))
            loose = pick_bounds(slow, grasp_set, None, STARTS[start]).approach
        assert bound >= loose - 1e-12 and bound >= descent_least(slow)
        tighter += bound > loose + 0.05
        for a in np.linspace(-grasp_set.limit, grasp_set.limit, 61):
            qs, ok = slow.robot.kinematics.ik_branches_many((grasp_set.member(a) @ slow.tcp_to_tool0)[None])
            for q in qs[0, ok[0]]:
                if descent_of(slow, q)[0] is not None:
                    assert bound <= approach_bound(slow, STARTS[start], q) + 1e-9, (a, q)
    assert tighter > 0


@pytest.mark.parametrize("slow", [False, True])
def test_the_whole_picks_bound_is_under_every_transport_and_its_approach(cell, slow: bool) -> None:
    """``pick_bounds``' total (approach and transport together, rotation by rotation over the pick set) is no
    higher than any transport planned from its pick set with its approach's bound from the transport's start,
    and no lower than the approach's bound over the set and the transport's over both sets added (it is those
    two where their least lie at one rotation); asked only whether it is above some time, it says so."""
    truth, cfg, ctx, raw, _ = cell
    if slow:
        ctx = PlannerContext.create(dataclasses.replace(cfg, v_max=np.full(6, 1.05), a_max=np.full(6, 1.4)))
    place = pose_to_matrix(cfg.place_pose)
    gained = 0
    for start in STARTS.values():
        for i, g in enumerate(truth.candidate_matrices()):
            grasps, places = pose_sets(cfg, canonical_pose(g), place)
            bounds = pick_bounds(ctx, grasps, places, start)
            total = bounds.total()
            added = bounds.approach + motion_bound(ctx, grasps, places)
            assert total is not None and total >= added - 1e-9
            assert bounds.transport() == pytest.approx(motion_bound(ctx, grasps, places), abs=1e-12)
            gained += total > added + 0.01
            assert bounds.approach == pick_bounds(ctx, grasps, None, start).approach
            early = pick_bounds(ctx, grasps, places, start).total(within=total + 0.2)
            assert early is not None and total <= early <= total + 0.2
            assert bounds.total(within=total + 0.2) == total  # (known exactly: not worked out again)
            o = plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, approach_from=start)
            if o.ok and descent_of(ctx, o.trajectory.q[0])[0] is not None:
                assert total <= o.duration + approach_bound(ctx, start, o.trajectory.q[0]) + 1e-9, i
    assert gained > 0


def test_descent_follows_the_approach_line_at_the_approach_speed(cell) -> None:
    _, cfg, ctx, _, transports = cell
    o = next(o for o in transports if o.ok)
    q_grasp = o.trajectory.q[0]
    for speed in (0.25, 0.1):
        down, why = descent(ctx, q_grasp, 0.1, speed)
        assert down is not None, why
        assert np.array_equal(down.q[-1], q_grasp) and not down.v[0].any() and not down.v[-1].any()
        tcp = np.array([ctx.model.fk(q)[:3, 3] for q in down.q])
        end = ctx.model.fk(q_grasp)
        off = tcp - end[:3, 3]
        along = off @ end[:3, 2]
        assert np.abs(off - np.outer(along, end[:3, 2])).max() < 1e-6  # on the line at every step
        assert np.all(np.diff(along) >= -1e-9) and along[0] == pytest.approx(-0.1, abs=1e-6)
        speeds = np.abs(np.diff(along)) / cfg.t_step
        assert speeds.max() <= speed + 1e-9
        # no slower than needed: the top speed is reached (the joints allow it here) and held
        assert speeds.max() >= 0.9 * speed
        assert down.duration <= 0.1 / speed + 0.5


def test_on_a_slow_arm_the_descent_keeps_its_speed_and_cuts_only_its_slope(cell) -> None:
    """At UR's default joint speed (1.05 rad/s, 1.4 rad/s^2) the descent's joint accelerations bind, not its speed:
    every descent to the cell's pick sets (every sampled rotation and IK branch) is within the joint limits as the
    controller interpolates it, and they take about their joints' own bang-bang time (a descent slowed as if its
    speed bound too, by a uniform time scaling, takes a quarter longer)."""
    truth, cfg, _, _, _ = cell
    slow = PlannerContext.create(dataclasses.replace(cfg, v_max=np.full(6, 1.05), a_max=np.full(6, 1.4)))
    least = cfg.approach_distance / (0.99 * cfg.approach_speed)
    ratios = []
    for g in truth.candidate_matrices():
        grasp_set, _ = pose_sets(cfg, canonical_pose(g), pose_to_matrix(cfg.place_pose))
        for a in np.linspace(-grasp_set.limit, grasp_set.limit, 5):
            qs, ok = slow.robot.kinematics.ik_branches_many((grasp_set.member(a) @ slow.tcp_to_tool0)[None])
            for q in qs[0, ok[0]]:
                down, _ = descent(slow, q, cfg.approach_distance, 0.99 * cfg.approach_speed)
                if down is None:
                    continue
                _, vel, acc = hermite(down, np.linspace(0.0, 1.0, 9))
                assert np.abs(vel).max() <= 1.05 and np.abs(acc).max() <= 1.4
                bound = max(bang_bang_time(down.q[0], down.q[-1], slow.cfg.v_max, slow.cfg.a_max), least)
                ratios.append(down.duration / bound)
    assert len(ratios) > 20 and float(np.median(ratios)) <= 1.15, sorted(ratios)


def test_a_start_state_that_is_not_a_configuration_is_refused_with_a_reason(cell) -> None:
    _, _, ctx, raw, transports = cell
    q_grasp = next(o for o in transports if o.ok).trajectory.q[0]
    bad = STARTS["above"].copy()
    bad[2] = np.nan
    out = plan_approach(ctx, raw, bad, q_grasp, time.monotonic() + BUDGET)
    assert out.status == Status.INVALID_INPUT and "finite" in out.message and out.trajectory is None
    far = STARTS["above"].copy()
    far[0] = 9.0  # beyond the joint limits
    out = plan_approach(ctx, raw, far, q_grasp, time.monotonic() + BUDGET)
    assert out.status == Status.INVALID_INPUT and "limits" in out.message


def test_a_start_at_the_pre_grasp_is_only_the_descent(cell) -> None:
    _, cfg, ctx, raw, transports = cell
    q_grasp = next(o for o in transports if o.ok).trajectory.q[0]
    down, _ = descent(ctx, q_grasp, cfg.approach_distance, cfg.approach_speed * 0.99)
    out = plan_approach(ctx, raw, down.q[0], q_grasp, time.monotonic() + BUDGET)
    assert out.ok and out.descent_start == 0.0
    assert out.duration == pytest.approx(down.duration)


def test_a_box_on_the_approach_line_is_refused_not_returned(cell) -> None:
    # a static box halfway down the approach line: the descent runs through it, whatever the motion before it
    _, cfg, ctx, raw, transports = cell
    o = next(o for o in transports if o.ok)
    grasp = ctx.model.fk(o.trajectory.q[0])
    centre = pre_grasp(grasp, 0.5 * cfg.approach_distance)[:3, 3]
    boxed = with_boxes(cfg, np.array([[*centre, 0.02, 0.02, 0.02]]))
    out = plan_approach(PlannerContext.create(boxed), raw, STARTS["above"], o.trajectory.q[0],
                        time.monotonic() + BUDGET)
    assert out.status == Status.CHECK_FAILED and out.trajectory is None
    assert "descent" in out.message, out.message


def test_a_transport_whose_total_cannot_beat_the_fastest_is_pruned_before_its_check(cell) -> None:
    # branch and bound on the whole pick: a candidate whose approach and transport together cannot beat the fastest
    # total another candidate has is PRUNED, before its search when the whole pick's bound over its pick set says so
    # (``pick_bounds``), else once its transport is found, with that transport's own approach bound (its check,
    # which could only lengthen it, is not made); one that can is planned
    truth, cfg, ctx, raw, _ = cell
    place, start, dt = pose_to_matrix(cfg.place_pose), STARTS["above"], cfg.t_step
    grasps = truth.candidate_matrices()
    free = [(i, plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, approach_from=start))
            for i, g in enumerate(grasps)]
    after_search = by_pick = 0
    for i, alone in ((i, o) for i, o in free if o.ok and i > 0):
        least = alone.duration + approach_bound(ctx, start, alone.trajectory.q[0])
        bound = pick_bounds(ctx, *pose_sets(cfg, canonical_pose(grasps[i]), place), start).total()
        assert bound is not None and bound <= least + 1e-9
        out = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET, beat=bound - dt,
                             beat_index=0, approach_from=start)
        assert out.status == Status.PRUNED and not out.horizons, out.message
        if "pick_bound" in out.stats:
            by_pick += 1
            assert out.stats[DECIDED_BELOW] == bound and f"take {bound:.3f} s or more together" in out.message
        else:  # (the transport's own bound, on the search's grid at the planner's limits, said so first)
            assert bound - dt < out.stats[DECIDED_BELOW] <= least + 1e-9, out.message
            assert "every transport from its pick poses" in out.message
        # a total it could beat by that bound is no reason, whatever the waves before it had (a slower ``prune``)
        decided = out.stats[DECIDED_BELOW]
        out = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET, beat=decided + dt,
                             beat_index=0, prune=decided + 1.0, prune_index=0, approach_from=start)
        assert out.horizons and not any(why in out.message for why in (
            "or more together", "every transport from its pick poses")), out.message
        # one control period under its total planned alone: it cannot beat that either
        out = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET, beat=least - dt,
                             beat_index=0, approach_from=start)
        assert out.status == Status.PRUNED and out.trajectory is None and out.check is None, out.message
        after_search += "cannot beat" in out.message and bool(out.horizons)
        out = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET, beat=least + 1.0,
                             beat_index=0, approach_from=start)
        assert out.ok and out.robot_checked, (out.status, out.message)
    assert after_search > 0 and by_pick > 0


class _FoundAfterFirstRun:
    """A ``beat_now`` for the tests: no total known at the search's first SQP run, then (total, holder)."""

    def __init__(self, total: float, holder: int) -> None:
        self.total, self.holder, self.asked = total, holder, 0

    def __call__(self) -> tuple[float, int]:
        self.asked += 1
        return (self.total, self.holder) if self.asked > 1 else (float("inf"), -1)


def test_a_total_found_while_a_transport_is_searched_stops_the_search(cell) -> None:
    """A whole-pick candidate whose search is under way when another worker finds a total that its pick bounds say it
    cannot beat (``beat_now``, asked before each SQP run) stops at once, PRUNED, saying so; a total it could beat, or
    its own, stops nothing: the same motion as without ``beat_now``."""
    truth, cfg, ctx, raw, _ = cell
    place, start, dt = pose_to_matrix(cfg.place_pose), STARTS["above"], cfg.t_step
    grasps = truth.candidate_matrices()
    stopped = 0
    for i, g in enumerate(grasps):
        alone = plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, approach_from=start)
        if not alone.ok or len(alone.horizons) < 2:
            continue
        bound = pick_bounds(ctx, *pose_sets(cfg, canonical_pose(g), place), start).total()
        found = _FoundAfterFirstRun(bound - dt, i + 1)
        out = plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, approach_from=start, beat_now=found)
        assert out.status == Status.PRUNED and out.trajectory is None, out.message
        assert "(a total found while it was searched)" in out.message and out.stats["stopped"] == 1.0
        assert 1 <= len(out.horizons) < len(alone.horizons) and found.asked == 2  # (one run, then stopped)
        stopped += 1
        for total, holder in ((bound + 1.0, i + 1), (bound - dt, i)):  # (one it could beat; its own)
            found = _FoundAfterFirstRun(total, holder)
            again = plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, approach_from=start,
                                   beat_now=found)
            assert again.ok and again.horizons == alone.horizons and again.duration == alone.duration
            assert found.asked >= 2
    assert stopped >= 1


def test_the_transport_of_a_whole_pick_stays_near_its_bound_in_a_crowded_cell() -> None:
    # the end points of least approach and transport together can put the transport's path into the cell (a grasp
    # rotation at its limit that shortens the approach); searched at its first horizon only, such a pair gives way
    # to the transport's own pair, instead of a transport 2.6x its bound after seconds of growing horizons
    from gomp_ros.scenegen import scene_suite

    spec = next(s for s in scene_suite() if s.name == "crowded_mm_camera_frame")
    truth = generate(spec, spec.seed)
    cfg = scene_config(spec, truth)
    ctx = PlannerContext.create(cfg)
    raw = scene_height_map(truth, spec)
    place = pose_to_matrix(cfg.place_pose)
    ratios = {}
    for i, g in enumerate(truth.candidate_matrices()):
        out = plan_candidate(ctx, raw, i, g, place, time.monotonic() + BUDGET, robot_check=False,
                             approach_from=STARTS["above"])
        if out.ok:
            ratios[i] = out.duration / out.lower_bound
    assert len(ratios) >= 20, ratios
    assert max(ratios.values()) <= 1.25, ratios


@pytest.mark.parametrize(("x", "tilt"), [(0.75, 0.4), (0.8, 0.0), (0.85, 0.4)])
def test_the_whole_picks_bounds_leave_out_the_pick_poses_out_of_reach(x: float, tilt: float) -> None:
    """A grasp near the arm's reach: at some of its rotations the pre-grasp (and at some the grasp) has no IK
    solution, so no approach (nor transport) there. The bounds over the pick set leave those rotations out
    (the set's boxes end where the elbows meet) instead of falling back to the descent alone: close under the
    least approach bound of the sampled rotations that have a descent, and the whole pick's under each of those
    plus the least bang-bang time to the sampled place configurations."""
    from gomp_ros.core.params import validate
    from gomp_ros.core.posesets import PoseSet
    from gomp_ros.core.setbound import boxes_of, member_poses, set_angles
    from gomp_ros.core.timeopt import bang_bang_times

    cfg = PlannerConfig.from_params(validate({"camera.pose_in_base": [0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0],
                                              "place.pose": [0.0, 0.5, 0.25, 1.0, 0.0, 0.0, 0.0]}))
    ctx = PlannerContext.create(cfg)
    ik = ctx.robot.kinematics.ik_branches_many
    turn = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(tilt), -np.sin(tilt)], [0.0, np.sin(tilt), np.cos(tilt)]])
    grasps = PoseSet(turn @ np.diag([1.0, -1.0, -1.0]), np.array([x, -0.2, 0.05]), 0, cfg.grasp_rotation_limit)
    _, places = pose_sets(cfg, np.eye(4), pose_to_matrix(cfg.place_pose))
    angles, closed = set_angles(grasps)
    q_pre, ok_pre = ik(member_poses(grasps, angles) @ pre_grasp(np.eye(4), cfg.approach_distance) @ ctx.tcp_to_tool0)
    assert not ok_pre.any(axis=1).all() and ok_pre.any() and boxes_of(q_pre, ok_pre, closed) is None
    start = STARTS["above"]
    bounds = pick_bounds(ctx, grasps, places, start)
    total = bounds.total()
    assert bounds.approach > descent_least(ctx) + 0.5 and total is not None
    q_place, ok_place = ik(member_poses(places, np.linspace(-np.pi, np.pi, 61)) @ ctx.tcp_to_tool0)
    q_place = q_place[ok_place]
    least, whole = np.inf, np.inf
    for a in np.linspace(-grasps.limit, grasps.limit, 61):
        qs, ok = ik((grasps.member(a) @ ctx.tcp_to_tool0)[None])
        for q in qs[0, ok[0]]:
            if descent_of(ctx, q)[0] is None:
                continue
            here = approach_bound(ctx, start, q)
            d = np.abs(np.remainder(q_place - q + np.pi, 2 * np.pi) - np.pi)
            least = min(least, here)
            whole = min(whole, here + float(bang_bang_times(np.zeros_like(d), d, cfg.v_max, cfg.a_max).min()))
    assert least - 0.05 <= bounds.approach <= least + 1e-9
    assert bounds.approach + bounds.transport() - 1e-9 <= total <= whole + 1e-9
