"""``make bench``'s cells by class: what users have (objects on the table, bins with floors, tilted cameras,
leaning approaches, tall clutter, the place on either side), in a development split (the seeds the tests and
any tuning use) and a held-out split (seeds and two classes nothing else ever plans), reported apart.

Per class: the scenes' candidates, how many the robot can take by the exact ground truth
(``scenegen.verify.takeable``: the jaws, the fingertips, and at some grasp rotation and IK branch the arm's
meshes and the gripper's body clear of every solid), how many of those are planned when each is sent alone
(``alone``) and in the scene's whole request (``set``: planned, or pruned by branch and bound for a faster
one), the returned trajectories (each grasp's alone, in either frame, and the request's answer) that fail the
ground truth with the whole robot (``invalid``), the median motion over its bang-bang bound, each one-grasp
request's ``planning_time`` (its wall time, as ``PlanResult`` reports it: median, p90) and the whole
request's, and how many grasps given in the camera's optical frame plan the same as in the base frame
(``frames``: status, and motion within one control period; the classes whose grasps come in the base frame are
sent in the optical frame too, and the others in the base frame).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import MapCache
from gomp_ros.core.results import CandidateOutcome, Status
from gomp_ros.core.robot import RobotModel
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, plan
from gomp_ros.scenegen import (
    BASE_FRAME,
    OPTICAL_FRAME,
    SceneTruth,
    generate,
    render_scene_depth,
    scene_config,
)
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import takeable, verify

COLUMNS = ("split", "class", "scenes", "cands", "takeable", "alone", "set", "invalid", "/ bound", "1-cand med",
           "1-cand p90", "set t", "frames")


@dataclass
class ClassFigures:
    """What one class's scenes gave."""

    scenes: int = 0
    cands: int = 0
    takeable: int = 0
    alone: int = 0  # takeable and planned alone
    in_set: int = 0  # takeable and planned (or pruned) in the whole request
    invalid: int = 0
    returned: int = 0
    ratios: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # s, planning_time of each grasp alone
    set_times: list[float] = field(default_factory=list)  # s, wall time of each whole request
    frames_same: int = 0
    frames_total: int = 0
    refused: list[str] = field(default_factory=list)  # takeable grasps not planned alone, why
    failures: list[str] = field(default_factory=list)  # returned trajectories that fail the ground truth, why

    def add(self, other: ClassFigures) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            setattr(self, f.name, value + getattr(other, f.name))


def grasps_received(truth: SceneTruth, frame: str) -> list[np.ndarray]:
    """The candidates as the node receives them in ``frame`` and moves them to the base frame: each pose as
    7 numbers in that frame (as a PoseArray carries it), then by ``camera.pose_in_base`` (the same round-off)."""
    cam = pose_to_matrix(truth.camera_pose)
    poses = [pose_to_matrix(p) for p in truth.candidate_poses(frame)]  # type: ignore[arg-type]
    return [cam @ p for p in poses] if frame == OPTICAL_FRAME else poses


def _same(a: CandidateOutcome, b: CandidateOutcome, t_step: float) -> bool:
    return a.status == b.status and abs(a.duration - b.duration) <= t_step + 1e-9


def run_cell(spec, seed: int, workers: int | None) -> ClassFigures:
    """One scene of a class: every candidate alone in the scene's own frame and in the other, then the whole
    request; every returned trajectory checked against the ground truth."""
    truth = generate(spec, seed)
    depth = render_scene_depth(truth, spec)
    cfg = scene_config(spec, truth)
    model = RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset)
    other = BASE_FRAME if spec.grasp_frame == OPTICAL_FRAME else OPTICAL_FRAME
    own, alt = grasps_received(truth, spec.grasp_frame), grasps_received(truth, other)
    k = np.array(truth.intrinsics.k).reshape(3, 3)
    place = pose_to_matrix(cfg.place_pose)
    fig = ClassFigures(scenes=1, cands=len(own))
    take = [takeable(truth, i, model, cfg.grasp_rotation_limit, cfg.gripper_half_width, cfg.gripper_boxes).ok
            for i in range(len(own))]
    fig.takeable = sum(take)

    def valid(c: CandidateOutcome) -> bool:
        t = c.trajectory
        assert t is not None
        report = verify(truth, c.index, t.q, t.v, cfg.t_step, model, cfg.v_max, cfg.a_max, cfg.grasp_rotation_limit,
                        cfg.place_rotation_limit, cfg.gripper_half_width, cfg.finger_length, cfg.gripper_boxes)
        if not report.ok:
            fig.failures.append(f"{spec.name}/{seed} #{c.index}: {'; '.join(report.failures)}")
        return report.ok

    maps = MapCache()
    with PlannerPool(cfg, size=workers) as pool:
        for i in range(len(own)):
            outs, times = [], []
            for grasps in (own, alt):
                res = plan(pool, PlanRequest(depth, k, truth.camera_matrix(), [grasps[i]], place), cfg, maps=maps)
                c = dataclasses.replace(res.candidates[0], index=i)
                outs.append(c)
                times.append(res.planning_time)
                if c.ok:
                    fig.returned += 1
                    fig.invalid += not valid(c)
            c = outs[0]
            fig.times.append(times[0])
            fig.frames_total += 1
            fig.frames_same += _same(outs[0], outs[1], cfg.t_step)
            if c.ok:
                fig.ratios.append(c.duration / c.lower_bound)
            if take[i]:
                fig.alone += c.ok
                if not c.ok:
                    fig.refused.append(f"{spec.name}/{seed} #{i}: {c.status.name} {c.message}")
        t0 = time.perf_counter()
        whole = plan(pool, PlanRequest(depth, k, truth.camera_matrix(), list(own), place), cfg, maps=maps)
        fig.set_times.append(time.perf_counter() - t0)
    if whole.best is not None:  # (the answer: the only trajectory a request returns)
        fig.returned += 1
        fig.invalid += not valid(whole.best)
    for c in whole.candidates:
        if take[c.index]:
            fig.in_set += c.status in (Status.SUCCESS, Status.PRUNED)
    return fig


def row(split: str, name: str, f: ClassFigures) -> dict[str, str]:
    def pct(a: int, b: int) -> str:
        return f"{a}/{b}" + (f" ({100 * a / b:.0f} %)" if b else "")

    return {
        "split": split, "class": name, "scenes": str(f.scenes), "cands": str(f.cands), "takeable": str(f.takeable),
        "alone": pct(f.alone, f.takeable), "set": pct(f.in_set, f.takeable), "invalid": f"{f.invalid}/{f.returned}",
        "/ bound": f"{statistics.median(f.ratios):.3f}" if f.ratios else "-",
        "1-cand med": f"{1000 * statistics.median(f.times):.0f} ms" if f.times else "-",
        "1-cand p90": f"{1000 * np.percentile(f.times, 90):.0f} ms" if f.times else "-",
        "set t": f"{statistics.median(f.set_times):.2f}" if f.set_times else "-",
        "frames": f"{f.frames_same}/{f.frames_total}",
    }


def run_split(split: str, seeds: int, workers: int | None, only: str | None = None
              ) -> tuple[list[dict[str, str]], list[str]]:
    """Every class of a split (``seeds`` scenes each): its rows (one per class, then the split's ALL), and the
    takeable grasps refused alone and the invalid trajectories, in words."""
    rows, refused = [], []
    total = ClassFigures()
    for spec in class_suite(split):
        if only and only not in spec.name:
            continue
        fig = ClassFigures()
        for k in range(seeds):
            fig.add(run_cell(spec, spec.seed + k, workers))
        print(f"{split} {spec.name}: {fig.alone}/{fig.takeable} takeable planned alone", file=sys.stderr, flush=True)
        rows.append(row(split, spec.name, fig))
        refused += [f"refused alone, takeable: {x}" for x in fig.refused]
        refused += [f"INVALID: {x}" for x in fig.failures]
        total.add(fig)
    rows.append(row(split, "ALL", total))
    return rows, refused
