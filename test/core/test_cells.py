"""The cells users have (``scenegen.suite.class_suite``, development split only: its seeds are the ones tests
and tuning use; the held-out split is ``make bench``'s alone): the grasps the robot can take, by the exact
ground truth, are planned, and the motions are valid by it with the whole robot; the same grasps given in the
camera's optical frame plan exactly as in the base frame."""

from __future__ import annotations

import itertools
import re
import time

import numpy as np
import pytest

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.planner import plan_candidate
from gomp_ros.core.results import DECIDED_BELOW, CandidateOutcome, Status
from gomp_ros.core.timeopt import GALLOP, search_factor
from gomp_ros.scenegen import (
    BASE_FRAME,
    OPTICAL_FRAME,
    SceneTruth,
    generate,
    scene_config,
    scene_height_map,
)
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import takeable, verify
from gomp_ros.tools.bench_cells import grasps_received

BUDGET = 20.0  # s: generous (a slower CI machine), the plans do not depend on it
TAKE = 4  # takeable grasps planned per cell
DEV = {s.name: s for s in class_suite("dev")}


def cell(name: str, offset: int = 0) -> tuple[SceneTruth, PlannerConfig, PlannerContext, HeightMap]:
    spec = DEV[name]
    truth = generate(spec, spec.seed + offset)
    cfg = scene_config(spec, truth)
    raw = scene_height_map(truth, spec)
    return truth, cfg, PlannerContext.create(cfg), raw


def valid(truth: SceneTruth, cfg: PlannerConfig, ctx: PlannerContext, c: CandidateOutcome) -> list[str]:
    t = c.trajectory
    assert t is not None
    return list(verify(truth, c.index, t.q, t.v, cfg.t_step, ctx.model, cfg.v_max, cfg.a_max,
                       cfg.grasp_rotation_limit, cfg.place_rotation_limit, cfg.gripper_half_width,
                       cfg.finger_length, cfg.gripper_boxes).failures)


def takeable_grasps(truth: SceneTruth, cfg: PlannerConfig, ctx: PlannerContext, n: int) -> list[int]:
    out = []
    for i in range(len(truth.candidates)):
        if takeable(truth, i, ctx.model, cfg.grasp_rotation_limit, cfg.gripper_half_width, cfg.gripper_boxes).ok:
            out.append(i)
            if len(out) == n:
                break
    return out


@pytest.mark.parametrize("name", sorted(DEV))
def test_the_grasps_the_robot_can_take_are_planned_and_valid(name: str) -> None:
    truth, cfg, ctx, raw = cell(name)
    spec = DEV[name]
    grasps = grasps_received(truth, spec.grasp_frame)
    place = pose_to_matrix(cfg.place_pose)
    take = takeable_grasps(truth, cfg, ctx, TAKE)
    assert len(take) == TAKE  # (the cell has that many)
    for i in take:
        c = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET)
        assert c.status == Status.SUCCESS, f"#{i}: {c.status.name} {c.message}"
        assert not valid(truth, cfg, ctx, c), f"#{i}: {valid(truth, cfg, ctx, c)}"
        assert c.duration <= 1.25 * c.lower_bound, f"#{i}: {c.duration:.3f} s, bound {c.lower_bound:.3f} s"


def test_a_held_object_dipped_between_its_side_points_is_repaired_at_its_motion() -> None:
    """A slow arm (UR's default speed, the place on the right): candidate 7's held object, its 5.9 cm sides' points
    2.9 cm apart, lifts 10 cm and moves 3.6 cm, and its bottom edge between two of them passes 7.8 mm into a 12 cm
    neighbour that the pick zone's envelope dilates by 1 cm only (the robot's check finds it). The repair re-solves
    with the sides sampled for that envelope (``planner``'s finer model): the search's motion kept (or the next
    horizon), not a longer one of its own (2.736 s: the repair without the finer model, after 1.8 s of
    controller-grid runs that did not converge), valid by the ground truth."""
    truth, cfg, ctx, raw = cell("place_right", 31501 - DEV["place_right"].seed)
    assert max(cfg.v_max) < 1.1  # (UR's default speed: the search's grid is 9 controller periods)
    grasps = grasps_received(truth, DEV["place_right"].grasp_frame)
    c = plan_candidate(ctx, raw, 7, grasps[7], pose_to_matrix(cfg.place_pose), time.monotonic() + BUDGET)
    assert c.status == Status.SUCCESS, c.message
    failed = re.search(r"the ([0-9.]+) s motion failed the check \(the held object", c.message)
    assert failed is not None, c.message  # (a repair of the held object's dip)
    assert c.duration <= float(failed.group(1)) * GALLOP + 1e-9, c.message
    assert not valid(truth, cfg, ctx, c)


def test_an_object_lying_on_the_table_is_picked_from_where_it_rests() -> None:
    """The bin has no floor: the objects lie on the table, and planner.object_extent is more than they are
    tall. The held object starts on the table: the check of its first motion finds nothing where it rests (no
    'below the table', nothing at t = 0; a dip between two waypoints later in the lift is repaired as any other
    is), and the motion is valid by the ground truth."""
    truth, cfg, ctx, raw = cell("table_objects")
    assert truth.pick_bin.floor_thickness == 0.0
    assert all(o.bottom == 0.0 and o.size[2] < cfg.object_extent for o in truth.objects)
    place = pose_to_matrix(cfg.place_pose)
    for i in takeable_grasps(truth, cfg, ctx, 3):
        c = plan_candidate(ctx, raw, i, truth.candidate_matrices()[i], place, time.monotonic() + BUDGET)
        assert c.status == Status.SUCCESS, c.message
        assert "table" not in c.message and "t=0.000 s" not in c.message, c.message
        assert not valid(truth, cfg, ctx, c)


@pytest.mark.parametrize("name", ["tilted_camera", "leaning_grasps"])
def test_the_same_grasps_plan_the_same_in_either_frame(name: str) -> None:
    """The cell's grasps as the node gets them from a PoseArray in the base frame and in the camera's optical
    frame (then moved by camera.pose_in_base: other round-off): the same outcome, the same motion."""
    truth, cfg, ctx, raw = cell(name)
    place = pose_to_matrix(cfg.place_pose)
    base, optical = grasps_received(truth, BASE_FRAME), grasps_received(truth, OPTICAL_FRAME)
    assert max(np.abs(a - b).max() for a, b in zip(base, optical, strict=True)) > 0.0  # (they differ)
    for i in range(min(8, len(base))):
        a = plan_candidate(ctx, raw, i, base[i], place, time.monotonic() + BUDGET)
        b = plan_candidate(ctx, raw, i, optical[i], place, time.monotonic() + BUDGET)
        assert a.status == b.status and a.horizons == b.horizons, (i, a.message, b.message)
        if a.ok:
            assert np.array_equal(a.trajectory.q, b.trajectory.q)


def test_a_search_that_cannot_get_out_within_a_faster_motion_known_is_not_grown_past_it() -> None:
    """Tall clutter: the first horizon of some candidates' brackets is infeasible from every initial path (alone,
    their brackets grow past it, GROW times longer). Told of a faster motion of an earlier wave (``prune``) within
    a step of that horizon, such a candidate's bracket is not grown: PRUNED after the runs at its first horizon,
    with the reason, and decided below that motion (planned again only if it fails)."""
    truth, cfg, ctx, raw = cell("tall_clutter")
    place = pose_to_matrix(cfg.place_pose)
    grasps = truth.candidate_matrices()
    dt = cfg.t_step
    stuck = 0
    for i in range(1, min(12, len(grasps))):
        alone = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET)
        h0 = alone.horizons[0][0] if alone.horizons else 0
        first = tuple(itertools.takewhile(lambda h, h0=h0: h[0] == h0, alone.horizons))  # (each path's run there)
        if not alone.ok or "warm" in alone.stats or any(ok for _, ok in first) or len(first) == len(alone.horizons):
            continue
        stuck += 1
        prune = h0 * dt + 0.5 * dt
        c = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET, prune=prune, prune_index=0)
        assert c.status == Status.PRUNED, (i, c.status.name, c.message)
        assert c.horizons == first and "found no transport within" in c.message, (i, c.horizons, c.message)
        assert c.stats[DECIDED_BELOW] == prune
    assert stuck, "no candidate's bracket was stuck at its first horizon"


def test_after_its_own_bound_a_search_tries_one_step_above_it_next() -> None:
    """Objects on the table: many grasps' motions, once feasible (the bracket), are retimed to their own end points'
    bound and are infeasible there by a step. The horizon tried next is one step of the search's grid above that
    bound, from the bracket's motion; when it is feasible the search ends there (no horizon between is left), and
    the motion is the shortest feasible one the search tried."""
    truth, cfg, ctx, raw = cell("table_objects")
    place = pose_to_matrix(cfg.place_pose)
    step = search_factor(cfg.t_step, cfg.v_max)
    grasps = grasps_received(truth, DEV["table_objects"].grasp_frame)
    above = ended = 0
    for i in takeable_grasps(truth, cfg, ctx, 10):
        c = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET)
        assert c.status == Status.SUCCESS, (i, c.message)
        tried = c.horizons
        if len(tried) < 3 or not tried[0][1] or tried[1][1] or tried[1][0] >= tried[0][0]:
            continue  # (not a bracket's motion retimed to a bound that was infeasible)
        above += 1
        assert tried[2][0] == tried[1][0] + step, (i, tried)
        if tried[2][1] and "failed the check" not in c.message:  # (a repair's runs come after the search's)
            ended += 1
            assert len(tried) == 3 and round(c.duration / cfg.t_step) == tried[2][0], (i, tried, c.duration)
    assert above >= 2 and ended >= 1, (above, ended)
