"""Branch and bound's lower bound on every motion of a candidate (gomp_ros.core.setbound, endpoints.motion_bound):
under the bang-bang time of every pair of configurations on the two pose sets, sampled where the bound's own
samples are not, and close to their least."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.endpoints import motion_bound
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.ik import kinematics_for
from gomp_ros.core.params import validate
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.setbound import (
    SetBoxes,
    added_time,
    box_layout,
    boxes_of,
    least_time,
    member_poses,
    set_angles,
    set_boxes,
)

CELL = {"camera.pose_in_base": [0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0], "place.pose": [0.0, 0.5, 0.25, 1.0, 0.0, 0.0, 0.0]}
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def ctx() -> PlannerContext:
    return PlannerContext.create(PlannerConfig.from_params(validate(CELL)))


def grasp_set(ctx: PlannerContext, x: float, y: float = -0.2, z: float = 0.05, yaw: float = 0.0) -> PoseSet:
    r = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    return PoseSet(r @ TOP_DOWN, np.array([x, y, z]), 0, ctx.cfg.grasp_rotation_limit)


def place_set(ctx: PlannerContext) -> PoseSet:
    place = pose_to_matrix(ctx.cfg.place_pose)
    return PoseSet(place[:3, :3], place[:3, 3], 2, ctx.cfg.place_rotation_limit)


def configurations(ctx: PlannerContext, pset: PoseSet, angles: np.ndarray) -> np.ndarray:
    """(K, n) every analytic IK branch at the set's members at ``angles``."""
    q, ok = kinematics_for(ctx.model).ik_branches_many(member_poses(pset, angles) @ ctx.tcp_to_tool0)
    return q[ok]


def least_pair_time(ctx: PlannerContext, starts: np.ndarray, goals: np.ndarray) -> float:
    """The least bang-bang time over pairs of configurations, each joint's distance taken modulo 2 pi (the
    nearest of its equivalents: no pair of the sets' configurations is faster)."""
    v, a = ctx.cfg.v_max, ctx.cfg.a_max
    best = math.inf
    for q0 in starts:
        d = np.abs(np.mod(goals - q0 + math.pi, 2 * math.pi) - math.pi)
        t = np.where(d <= v * v / a, 2 * np.sqrt(d / a), d / v + v / a).max(axis=1)
        best = min(best, float(t.min()))
    return best


@pytest.mark.parametrize(("x", "yaw", "partial"), [(0.5, 0.0, False), (0.4, 1.1, False), (0.65, 0.0, True),
                                                   (0.7, -0.6, True)])
def test_the_bound_is_under_every_pair_of_configurations_on_the_two_sets(
        ctx: PlannerContext, x: float, yaw: float, partial: bool) -> None:
    start, goal = grasp_set(ctx, x, yaw=yaw), place_set(ctx)
    # (the reach cases: some IK branches exist on part of the grasp set only, ending where the elbows meet)
    _, ok = kinematics_for(ctx.model).ik_branches_many(
        member_poses(start, set_angles(start)[0]) @ ctx.tcp_to_tool0)
    assert (ok.any(axis=0) & ~ok.all(axis=0)).any() == partial
    bound = motion_bound(ctx, start, goal)
    assert bound is not None
    rng = np.random.default_rng(3)
    lim = start.limit
    pick = np.concatenate([[-lim, 0.0, lim], rng.uniform(-lim, lim, 400)])
    place = rng.uniform(-math.pi, math.pi, 300)
    sampled = least_pair_time(ctx, configurations(ctx, start, pick), configurations(ctx, goal, place))
    assert bound <= sampled + 1e-12
    # and close to it: what the intervals' widening costs (about a controller step)
    assert bound >= sampled - 0.01, (bound, sampled)


def test_a_search_stops_once_it_is_within_what_it_was_asked(ctx: PlannerContext) -> None:
    start, goal = grasp_set(ctx, 0.5), place_set(ctx)
    kin = kinematics_for(ctx.model).ik_branches_many
    boxes = [set_boxes(kin, member_poses(p, set_angles(p)[0]) @ ctx.tcp_to_tool0, set_angles(p)[1])
             for p in (start, goal)]
    full = least_time(*boxes, ctx.cfg.v_max, ctx.cfg.a_max, -math.inf)
    assert full == motion_bound(ctx, start, goal)
    assert least_time(*boxes, ctx.cfg.v_max, ctx.cfg.a_max, full - 1e-6) == full  # not reached: the least
    early = least_time(*boxes, ctx.cfg.v_max, ctx.cfg.a_max, full + 0.2)
    assert full <= early <= full + 0.2


def test_a_set_that_leaves_the_workspace_gives_no_bound(ctx: PlannerContext) -> None:
    # out of reach at some of its rotations (the candidate is planned; the planner tells what it finds)
    assert motion_bound(ctx, grasp_set(ctx, 0.85), place_set(ctx)) is None
    # and out of reach at all of them
    assert motion_bound(ctx, grasp_set(ctx, 1.2), place_set(ctx)) is None


def test_a_set_without_rotation_is_its_configurations(ctx: PlannerContext) -> None:
    start = PoseSet(TOP_DOWN, np.array([0.5, -0.2, 0.05]), 0, 0.0)
    goal = PoseSet(place_set(ctx).rotation, place_set(ctx).position, 2, 0.0)
    exact = least_pair_time(ctx, configurations(ctx, start, np.zeros(1)), configurations(ctx, goal, np.zeros(1)))
    bound = motion_bound(ctx, start, goal)
    assert exact - 0.01 < bound <= exact  # (each joint's interval is the configuration and the slack about it)


def in_some_box(boxes, q: np.ndarray) -> bool:
    """Configuration q (n,) lies in one of the boxes (per joint, modulo 2 pi)."""
    d = np.abs(np.mod(q - boxes.centre + math.pi, 2 * math.pi) - math.pi)
    return bool((d <= boxes.half + 1e-12).all(axis=1).any())


@pytest.mark.parametrize("closed", [False, True])
def test_the_boxes_hold_each_branch_between_samples_and_where_two_elbows_meet(closed: bool) -> None:
    # made-up branches over a set's angle: two smooth ones (one crossing the +-pi seam), and an elbow pair
    # q = m +- c sqrt(end - theta) that ends between two samples, where its two elbows meet
    n_s, end = 24, 0.64
    theta = np.linspace(0.0, 1.0, n_s, endpoint=not closed)
    fine = np.linspace(0.0, 1.0, 2001, endpoint=not closed)
    m, c, s = np.array([0.3, -1.0, 0.0, 2.0, 1.0, -2.5]), np.array([0.8, 0.5, 1.5, 0.4, 0.2, 0.1]), 0.7

    def branches(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        root = np.sqrt(np.clip(end - t, 0.0, None))[:, None]
        smooth = np.stack([np.sin(3 * t + k) + 0.5 * k for k in range(6)], axis=1)
        q = np.stack([m + c * root + s * t[:, None], m - c * root + s * t[:, None],
                      smooth, np.mod(smooth * 2 + 3.0 + math.pi, 2 * math.pi) - math.pi], axis=1)
        ok = np.ones((len(t), 4), dtype=bool)
        ok[:, :2] = (t <= end)[:, None]
        return q, ok

    q, ok = branches(theta)
    boxes = set_boxes(lambda _poses: (q, ok), np.zeros((n_s, 4, 4)), closed)
    assert boxes is not None
    q_fine, ok_fine = branches(fine)
    held = [in_some_box(boxes, q_fine[i, b]) for i in range(len(fine)) for b in range(4) if ok_fine[i, b]]
    assert all(held), held.count(False)
    # the groups hold their boxes
    for g in range(len(boxes.group_centre)):
        lo = boxes.group_centre[g] - boxes.group_half[g]
        for k in range(boxes.starts[g], boxes.starts[g + 1]):
            off = np.mod(boxes.centre[k] - boxes.group_centre[g] + math.pi, 2 * math.pi) - math.pi
            assert (off - boxes.half[k] >= -boxes.group_half[g] - 1e-12).all()
            assert (off + boxes.half[k] <= boxes.group_half[g] + 1e-12).all()
        assert np.isfinite(lo).all()
    # a branch that ends without its other elbow gives no bound
    lone = ok.copy()
    lone[-3:, 1] = True
    assert set_boxes(lambda _poses: (q, lone), np.zeros((n_s, 4, 4)), closed) is None


def test_a_set_that_leaves_the_reach_at_every_branch_has_boxes_where_it_is_within_when_gaps_are_allowed() -> None:
    # made-up: one elbow pair q = m +- c sqrt(end - theta), no other branch: beyond ``end`` no sample has any
    # branch (the set leaves the arm's reach). That is no bound of a set every member of which could be a motion's
    # end, and boxes over the members within reach (where a member out of reach cannot be: ``gaps``)
    n_s, end = 24, 0.64
    theta, fine = np.linspace(0.0, 1.0, n_s), np.linspace(0.0, 1.0, 2001)
    m, c = np.array([0.3, -1.0, 0.0, 2.0, 1.0, -2.5]), np.array([0.8, 0.5, 1.5, 0.4, 0.2, 0.1])

    def branches(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        root = np.sqrt(np.clip(end - t, 0.0, None))[:, None]
        q = np.stack([m + c * root + 0.7 * t[:, None], m - c * root + 0.7 * t[:, None]], axis=1)
        return q, np.repeat((t <= end)[:, None], 2, axis=1)

    q, ok = branches(theta)
    assert not ok.any(axis=1).all()
    assert boxes_of(q, ok, False) is None
    boxes = boxes_of(q, ok, False, gaps=True)
    assert boxes is not None
    q_fine, ok_fine = branches(fine)
    assert all(in_some_box(boxes, q_fine[i, b]) for i in range(len(fine)) for b in range(2) if ok_fine[i, b])
    # laid out branch by branch, interval by interval: each branch's box of an interval holds its ends there
    at = box_layout(ok, False)
    assert at.shape == (2, n_s - 1) and sorted(at[at >= 0]) == list(range(len(boxes.centre)))
    for b in range(2):
        for i in range(n_s - 1):
            assert (at[b, i] >= 0) == (ok[i, b] or ok[i + 1, b])
            for k in (i, i + 1):
                if ok[k, b]:
                    one = SetBoxes(boxes.centre[at[b, i]][None], boxes.half[at[b, i]][None], boxes.centre[:1],
                                   boxes.half[:1], np.arange(2))
                    assert in_some_box(one, q[k, b])
    assert boxes_of(q, np.zeros_like(ok), False, gaps=True) is None  # (no branch anywhere: none)


def test_the_added_time_is_the_least_of_each_boxs_own_time_and_its_motion(ctx: PlannerContext) -> None:
    kin = kinematics_for(ctx.model).ik_branches_many
    start, goal = [set_boxes(kin, member_poses(p, set_angles(p)[0]) @ ctx.tcp_to_tool0, set_angles(p)[1])
                   for p in (grasp_set(ctx, 0.5), place_set(ctx))]
    v, a = ctx.cfg.v_max, ctx.cfg.a_max
    rng = np.random.default_rng(5)
    first = rng.uniform(0.0, 1.0, len(start.centre))
    first[rng.uniform(size=len(first)) < 0.3] = np.inf  # (left out)

    def one(k: int) -> SetBoxes:
        return SetBoxes(start.centre[k:k + 1], start.half[k:k + 1], start.centre[k:k + 1], start.half[k:k + 1],
                        np.arange(2))

    brute = min(first[k] + least_time(one(k), goal, v, a, -math.inf) for k in range(len(first))
                if np.isfinite(first[k]))
    full = added_time(start, first, goal, v, a, -math.inf)
    assert full == pytest.approx(brute, abs=1e-12)
    assert full >= least_time(start, goal, v, a, -math.inf) + first[np.isfinite(first)].min() - 1e-12
    early = added_time(start, first, goal, v, a, full + 0.2)
    assert full <= early <= full + 0.2
    assert added_time(start, np.full(len(first), np.inf), goal, v, a, -math.inf) == math.inf
