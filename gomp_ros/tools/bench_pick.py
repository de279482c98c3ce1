"""``make bench``'s whole pick: the cycle's motion time, approach + transport, on the cells by class of each split,
from start states above and beside the bin.

Per split and start state: each scene's whole request with the approach (``joint``: the grasp rotation and IK
branch chosen for both motions together, the answer the fastest total), every returned approach and transport
checked against the ground truth (``invalid``: the whole robot's meshes, the descent's line and speed, the
approach ending exactly at the transport's start); against the same scene planned apart (``apart``: the
transport-only request's answer, then an approach to its start) and the paper's baseline cycle at UR default
speed (``baseline``: movej from the start to above the grasp at the safe height, movel down to it, then the
transport's lift/move/lower). Motion times are means over the scenes both plan; ``x baseline`` is the median
of baseline / joint, ``apart / joint`` the median of that ratio; ``approach / bound`` the median of the
approach's motion to its pre-grasp over its bang-bang bound; ``plan t`` the requests' median wall time with
the approach and without.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from gomp_ros.core.approach import plan_approach
from gomp_ros.core.baseline import MOVEJ_A, MOVEJ_V, MOVEL_A, MOVEL_V, trapezoid_time
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.endpoints import nearest_branch
from gomp_ros.core.geometry import canonical_pose, pose_to_matrix
from gomp_ros.core.guesses import vias
from gomp_ros.core.heightmap import MapCache, build_height_map
from gomp_ros.core.planner import plan_candidate
from gomp_ros.core.results import CandidateOutcome
from gomp_ros.core.timeopt import bang_bang_time
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, plan
from gomp_ros.scenegen import generate, render_scene_depth, scene_config
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import takeable, verify, verify_approach

STARTS = {"above": np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]),
          "beside": np.array([1.0, -1.2, 1.3, -1.67, -1.57, 0.3])}
COLUMNS = ("split", "start", "scenes", "planned", "invalid", "joint", "apart", "apart / joint", "same cand apart",
           "baseline", "x baseline", "approach / bound", "plan t approach", "plan t transport", "takeable alone",
           "1-cand approach", "1-cand transport")


@dataclass
class CycleFigures:
    scenes: int = 0
    planned: int = 0
    invalid: int = 0
    returned: int = 0
    joint: list[float] = field(default_factory=list)  # s, approach + transport of the answer
    apart: list[float] = field(default_factory=list)
    same_apart: list[float] = field(default_factory=list)  # s, the joint answer's candidate planned apart
    same_joint: list[float] = field(default_factory=list)  # s, the joint answer where that could be planned
    baseline: list[float] = field(default_factory=list)
    bound_ratios: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # s, the request with the approach
    plain_times: list[float] = field(default_factory=list)  # s, without
    takeable: int = 0
    takeable_planned: int = 0  # takeable grasps planned with their approach, each alone
    one_times: list[float] = field(default_factory=list)  # s, planning_time of one grasp with its approach
    one_plain_times: list[float] = field(default_factory=list)  # s, the same grasp without
    failures: list[str] = field(default_factory=list)


def _baseline_cycle(ctx: PlannerContext, raw, best: CandidateOutcome, grasp: np.ndarray, start: np.ndarray) -> float:
    """The paper's cycle at UR default speed for the grasp as given: movej from ``start`` to above the grasp
    (the baseline's lift height), movel down, then the transport baseline (lift, move, lower)."""
    pick = nearest_branch(ctx, canonical_pose(grasp), best.trajectory.q[0])
    q0 = pick[0] if pick is not None else best.trajectory.q[0]
    q_lift, _, lift, _ = vias(ctx, raw, q0, best.trajectory.q[-1])
    over = bang_bang_time(start, q_lift, np.full(6, MOVEJ_V), np.full(6, MOVEJ_A))
    return over + trapezoid_time(lift, MOVEL_V, MOVEL_A) + best.baseline_duration


def run_scene(spec, seed: int, starts: dict[str, np.ndarray], workers: int | None, alone: str = "above"
              ) -> dict[str, CycleFigures]:
    """The scene's whole picks from each of ``starts``; from ``alone`` also each grasp alone, with and without
    its approach."""
    truth = generate(spec, seed)
    depth = render_scene_depth(truth, spec)
    cfg = scene_config(spec, truth)
    ctx = PlannerContext.create(cfg)
    k = np.array(truth.intrinsics.k).reshape(3, 3)
    grasps = list(truth.candidate_matrices())
    req = PlanRequest(depth, k, truth.camera_matrix(), grasps, pose_to_matrix(cfg.place_pose))
    raw = build_height_map(depth, k, truth.camera_matrix())
    out: dict[str, CycleFigures] = {}
    maps = MapCache()
    with PlannerPool(cfg, size=workers) as pool:
        t0 = time.perf_counter()
        plain = plan(pool, req, cfg, maps=maps)
        plain_time = time.perf_counter() - t0
        for name, q_start in starts.items():
            fig = out[name] = CycleFigures(scenes=1, plain_times=[plain_time])
            t0 = time.perf_counter()
            res = plan(pool, PlanRequest(req.depth, req.k, req.camera, req.grasps, req.place, q_start), cfg,
                       maps=maps)
            fig.times.append(time.perf_counter() - t0)
            best = res.best
            if best is None:
                fig.failures.append(f"{spec.name}/{seed} from {name}: {res.message}")
                continue
            fig.planned += 1
            fig.returned += 2
            a = best.approach
            down = float(np.nonzero(~a.v[:-1].any(axis=1))[0][-1]) * cfg.t_step
            ra = verify_approach(truth, best.index, a.q, a.v, cfg.t_step, down, best.trajectory.q[0], q_start,
                                 ctx.model, cfg.v_max, cfg.a_max, cfg.approach_speed, cfg.grasp_rotation_limit,
                                 cfg.gripper_half_width, cfg.finger_length, cfg.gripper_boxes)
            t = best.trajectory
            rt = verify(truth, best.index, t.q, t.v, cfg.t_step, ctx.model, cfg.v_max, cfg.a_max,
                        cfg.grasp_rotation_limit, cfg.place_rotation_limit, cfg.gripper_half_width, cfg.finger_length,
                        cfg.gripper_boxes)
            for what, r in (("approach", ra), ("transport", rt)):
                if not r.ok:
                    fig.invalid += 1
                    fig.failures.append(f"INVALID {what} {spec.name}/{seed} #{best.index} from {name}: "
                                        f"{'; '.join(r.failures)}")
            if best.approach_lower_bound > 0:
                fig.bound_ratios.append(best.approach_descent / best.approach_lower_bound)
            if plain.best is None:
                continue
            apart = plan_approach(ctx, raw, q_start, plain.best.trajectory.q[0], time.monotonic() + 10.0)
            if not apart.ok:
                fig.failures.append(f"apart {spec.name}/{seed} #{plain.best.index} from {name}: {apart.message}")
                continue
            fig.joint.append(best.total)
            fig.apart.append(apart.duration + plain.best.duration)
            fig.baseline.append(_baseline_cycle(ctx, raw, best, grasps[best.index], q_start))
            # the same candidate, its transport's rotation and branch first, then an approach to it
            alone_t = plan_candidate(ctx, raw, best.index, grasps[best.index], req.place, time.monotonic() + 10.0)
            if alone_t.ok:
                same = plan_approach(ctx, raw, q_start, alone_t.trajectory.q[0], time.monotonic() + 10.0)
                if same.ok:
                    fig.same_apart.append(same.duration + alone_t.duration)
                    fig.same_joint.append(best.total)
        if alone in starts:
            fig = out[alone]
            for i, g in enumerate(grasps):
                take = takeable(truth, i, ctx.model, cfg.grasp_rotation_limit, cfg.gripper_half_width,
                                cfg.gripper_boxes).ok
                one = PlanRequest(req.depth, req.k, req.camera, [g], req.place)
                without = plan(pool, one, cfg, maps=maps)
                res = plan(pool, PlanRequest(req.depth, req.k, req.camera, [g], req.place, starts[alone]), cfg,
                           maps=maps)
                fig.one_times.append(res.planning_time)
                fig.one_plain_times.append(without.planning_time)
                fig.takeable += take
                fig.takeable_planned += take and res.success
                if take and not res.success:
                    fig.failures.append(f"takeable, not planned with its approach: {spec.name}/{seed} #{i}: "
                                        f"{res.message}")
    return out


def _row(split: str, start: str, f: CycleFigures) -> dict[str, str]:
    def mean(xs: list[float]) -> str:
        return f"{statistics.fmean(xs):.3f}" if xs else "-"

    def med(xs: list[float], fmt: str = "{:.2f}") -> str:
        return fmt.format(statistics.median(xs)) if xs else "-"

    return {"split": split, "start": start, "scenes": str(f.scenes), "planned": f"{f.planned}/{f.scenes}",
            "invalid": f"{f.invalid}/{f.returned}", "joint": mean(f.joint), "apart": mean(f.apart),
            "apart / joint": med([a / j for a, j in zip(f.apart, f.joint, strict=True)], "{:.3f}"),
            "same cand apart": med([a / j for a, j in zip(f.same_apart, f.same_joint, strict=True)], "{:.3f}"),
            "baseline": mean(f.baseline),
            "x baseline": med([b / j for b, j in zip(f.baseline, f.joint, strict=True)]),
            "approach / bound": med(f.bound_ratios, "{:.3f}"),
            "plan t approach": med(f.times, "{:.2f} s"), "plan t transport": med(f.plain_times, "{:.2f} s"),
            "takeable alone": f"{f.takeable_planned}/{f.takeable}" if f.takeable else "-",
            "1-cand approach": med(f.one_times, "{:.3f} s"), "1-cand transport": med(f.one_plain_times, "{:.3f} s")}


def run_split(split: str, seeds: int, workers: int | None, only: str | None = None
              ) -> tuple[list[dict[str, str]], list[str]]:
    """The split's rows (one per start state) and what failed, in words."""
    total = {name: CycleFigures() for name in STARTS}
    notes: list[str] = []
    for spec in class_suite(split):
        if only and only not in spec.name:
            continue
        for k in range(seeds):
            for name, fig in run_scene(spec, spec.seed + k, STARTS, workers).items():
                for f in fig.__dataclass_fields__:
                    setattr(total[name], f, getattr(total[name], f) + getattr(fig, f))
        print(f"{split} {spec.name}: whole picks planned", file=sys.stderr, flush=True)
    for fig in total.values():
        notes += fig.failures
    return [_row(split, name, fig) for name, fig in total.items()], notes
