"""``make bench``'s arms: the bundled UR5, a UR5 calibrated as ``ur_calibration`` writes it, and
example-robot-data's UR3 and UR10, each from its own description, on the cells by class of both splits sized
for its reach (``scenegen.arms.for_reach``; the UR5s on the cells as they are).

Per arm and split: the cells' takeable grasps (by the ground truth, with that arm's meshes and kinematics),
how many are planned each alone through the worker pool, the returned trajectories (each grasp's alone and
each request's answer) that fail the ground truth with that arm (``invalid``), the TCP's largest distance
from the grasp at the motion's start by the description's own chain (mm and degrees about any axis but the
grasp axis, which the pick may turn about), each one-grasp request's planning time (median, p90) and its ratio
to the UR5's on the same cells, and the whole requests' median.

Then the start-up: how long a fresh interpreter takes to make each description ready (``assembly.prepare``:
parse, kinematics, meshes, spheres) and then to have its planning workers ready with it (``PlannerPool``, the
default number), the first time (spheres fitted: an empty cache) and the second (the cache), against the
bundled UR5's.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gomp_ros.core.description import RobotDescription, bundled, from_file
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import MapCache
from gomp_ros.core.robot import RobotModel
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, plan
from gomp_ros.scenegen import generate, render_scene_depth, scene_config
from gomp_ros.scenegen.arms import REACH, UR5_REACH, for_reach, ur_urdf, write_calibrated_ur5
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import takeable, verify

ARMS = ("ur5", "calibrated_ur5", "ur3", "ur10")
COLUMNS = ("arm", "split", "cells", "takeable", "alone", "invalid", "TCP off", "1-cand med", "1-cand p90",
           "vs UR5", "set t")
START_COLUMNS = ("arm", "first start", "second start", "bundled UR5 start")
CALIBRATION_SEED = 2  # the bench's own calibration (the tests use others)


@dataclass
class ArmFigures:
    cells: int = 0
    takeable: int = 0
    alone: int = 0
    returned: int = 0
    invalid: int = 0
    tcp_mm: float = 0.0
    tcp_deg: float = 0.0
    times: list[float] = field(default_factory=list)
    set_times: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)


def descriptions(root: Path) -> dict[str, tuple[RobotDescription, float]]:
    """Each arm's description and reach (m)."""
    cal = write_calibrated_ur5(root / "calibrated_ur5.urdf", CALIBRATION_SEED)
    return {"ur5": (bundled(), UR5_REACH), "calibrated_ur5": (from_file(cal), UR5_REACH),
            "ur3": (from_file(ur_urdf("ur3")), REACH["ur3"]), "ur10": (from_file(ur_urdf("ur10")), REACH["ur10"])}


def _tcp_error(model: RobotModel, q0: np.ndarray, grasp: np.ndarray) -> tuple[float, float]:
    """(mm, deg): the TCP's distance from the grasp and its grasp axis' angle to the grasp's."""
    tcp = model.fk(q0)
    return (1000 * float(np.linalg.norm(tcp[:3, 3] - grasp[:3, 3])),
            math.degrees(math.acos(min(1.0, float(tcp[:3, 0] @ grasp[:3, 0])))))


def run_arm(arm: str, description: RobotDescription, reach: float, split: str, workers: int | None,
            only: str | None) -> ArmFigures:
    """Every class of a split, one cell each, sized for ``reach``, planned with ``description``."""
    fig = ArmFigures()
    pool = None
    maps = MapCache()
    try:
        for spec in class_suite(split):
            if only and only not in spec.name:
                continue
            spec = for_reach(spec, reach, spec.name)
            truth = generate(spec, spec.seed)
            cfg = scene_config(spec, truth)
            cfg = dataclasses.replace(cfg, description=description)
            if pool is None:
                pool = PlannerPool(cfg, size=workers)
            model = RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset, description=description)
            depth = render_scene_depth(truth, spec)
            k = np.array(truth.intrinsics.k).reshape(3, 3)
            place = pose_to_matrix(cfg.place_pose)
            grasps = [pose_to_matrix(c.pose) for c in truth.candidates]
            fig.cells += 1

            def check(index: int, traj, cfg=cfg, truth=truth, model=model, spec=spec) -> None:
                fig.returned += 1
                report = verify(truth, index, traj.q, traj.v, cfg.t_step, model, cfg.v_max, cfg.a_max,
                                cfg.grasp_rotation_limit, cfg.place_rotation_limit, cfg.gripper_half_width,
                                cfg.finger_length, cfg.gripper_boxes)
                if not report.ok:
                    fig.invalid += 1
                    fig.failures.append(f"{arm} {spec.name} #{index}: {'; '.join(report.failures)}")
                mm, deg = _tcp_error(model, traj.q[0], truth.candidates[index].matrix())
                fig.tcp_mm, fig.tcp_deg = max(fig.tcp_mm, mm), max(fig.tcp_deg, deg)

            for i in range(len(grasps)):
                if not takeable(truth, i, model, cfg.grasp_rotation_limit, cfg.gripper_half_width,
                                cfg.gripper_boxes).ok:
                    continue
                fig.takeable += 1
                res = plan(pool, PlanRequest(depth, k, truth.camera_matrix(), [grasps[i]], place), cfg, maps=maps)
                fig.times.append(res.planning_time)
                c = res.candidates[0]
                if c.ok:
                    fig.alone += 1
                    check(i, c.trajectory)
            t0 = time.perf_counter()
            whole = plan(pool, PlanRequest(depth, k, truth.camera_matrix(), grasps, place), cfg, maps=maps)
            fig.set_times.append(time.perf_counter() - t0)
            if whole.best is not None:
                check(whole.best.index, whole.best.trajectory)
            print(f"arms {arm} {split} {spec.name}: {fig.alone}/{fig.takeable}", file=sys.stderr, flush=True)
    finally:
        if pool is not None:
            pool.close()
    return fig


_START = ("import dataclasses, sys, time; t0 = time.perf_counter(); "
          "from gomp_ros.core.assembly import prepare; from gomp_ros.core.config import PlannerConfig; "
          "from gomp_ros.core.description import bundled, from_file; "
          "from gomp_ros.core.params import load_params_file; from gomp_ros.parallel.pool import PlannerPool; "
          "from gomp_ros.tools.replay import default_params_file; "
          "d = bundled() if sys.argv[1] == 'bundled' else from_file(sys.argv[1]); "
          "cfg = dataclasses.replace(PlannerConfig.from_params(load_params_file(default_params_file())), "
          "description=d); "
          "prepare(d); t1 = time.perf_counter(); pool = PlannerPool(cfg); "
          "print(t1 - t0, time.perf_counter() - t0); pool.close()")


def _start_time(urdf: str, cache: Path) -> tuple[float, float]:
    """s for a fresh interpreter to import the core and make a description ready (``prepare``), and until the
    planning workers (the default number) are ready with it too, with ``cache``."""
    env = {**os.environ, "GOMP_ROS_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", _START, urdf], capture_output=True, text=True, check=True, env=env)
    ready, workers = out.stdout.strip().splitlines()[-1].split()
    return float(ready), float(workers)


def start_rows(root: Path) -> list[dict[str, str]]:
    """First and second start of each arm (a cache of its own, empty at first) against the bundled UR5's."""
    cal = str(write_calibrated_ur5(root / "calibrated_start.urdf", CALIBRATION_SEED))
    rows = []
    for arm, urdf in (("calibrated_ur5", cal), ("ur3", str(ur_urdf("ur3"))), ("ur10", str(ur_urdf("ur10")))):
        cache = root / f"cache_{arm}"
        first, second, today = _start_time(urdf, cache), _start_time(urdf, cache), _start_time("bundled", cache)
        rows.append({"arm": arm, "first start": f"{first[0]:.1f} / {first[1]:.1f} s",
                     "second start": f"{second[0]:.2f} / {second[1]:.1f} s",
                     "bundled UR5 start": f"{today[0]:.2f} / {today[1]:.1f} s"})
    return rows


def run(workers: int | None, only: str | None = None) -> tuple[list[dict[str, str]], list[dict[str, str]],
                                                                 list[str]]:
    """The arms' rows (both splits), the start-up rows, and the invalid trajectories in words."""
    rows, notes = [], []
    with tempfile.TemporaryDirectory(prefix="gomp_bench_arms_") as tmp:
        root = Path(tmp)
        arms = descriptions(root)
        for split in ("dev", "heldout"):
            reference: float | None = None
            for arm in ARMS:
                description, reach = arms[arm]
                f = run_arm(arm, description, reach, split, workers, only)
                med = statistics.median(f.times) if f.times else math.nan
                if arm == "ur5":
                    reference = med
                rows.append({
                    "arm": arm, "split": split, "cells": str(f.cells), "takeable": str(f.takeable),
                    "alone": f"{f.alone}/{f.takeable}" + (f" ({100 * f.alone / f.takeable:.0f} %)" if f.takeable
                                                          else ""),
                    "invalid": f"{f.invalid}/{f.returned}", "TCP off": f"{f.tcp_mm:.2f} mm {f.tcp_deg:.3f} deg",
                    "1-cand med": f"{1000 * med:.0f} ms",
                    "1-cand p90": f"{1000 * np.percentile(f.times, 90):.0f} ms" if f.times else "-",
                    "vs UR5": f"{med / reference:.2f}x" if reference else "-",
                    "set t": f"{statistics.median(f.set_times):.2f}" if f.set_times else "-"})
                notes += [f"INVALID: {x}" for x in f.failures]
        starts = start_rows(root)
    return rows, starts, notes
