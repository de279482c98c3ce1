"""Compile the planner's kernels into numba's cache once, before anything has a deadline.

``python -m gomp_ros.core.precompile`` (``make venv`` runs it after the install and whenever the kernels change): a
height map is built from a made-up depth image and a planner context plans and checks a made-up pick with no
time limit, which compiles every kernel the height map, the planner and its check use and caches them next to
the ``gomp_ros/core/*_kernels.py`` modules (or in ``NUMBA_CACHE_DIR``). Without it the first process to plan after
an install compiles them itself, about a minute on a 2-core machine, inside the first request's time budget and its
workers' start-up.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.params import validate

#: A camera 0.8 m above x = 0.5 m looking down, a place 0.5 m to the robot's left: any valid cell will do.
_CELL = {"camera.pose_in_base": [0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0],
         "place.pose": [0.0, 0.5, 0.25, 1.0, 0.0, 0.0, 0.0]}


def compile_kernels() -> float:
    """Plan and check a made-up pick with no deadline (every kernel compiled or loaded); returns seconds."""
    from gomp_ros.core.context import PlannerContext
    from gomp_ros.core.heightmap import HeightMap, build_height_map
    from gomp_ros.core.planner import bounds_and_descent, check_holding, plan_candidate

    t0 = time.perf_counter()
    # a flat depth image 0.8 m under a camera looking down: the height map's kernels
    cam = np.eye(4)
    cam[:3, :3] = np.diag([1.0, -1.0, -1.0])
    cam[:3, 3] = (0.5, 0.0, 0.8)
    depth = np.full((48, 64), 0.8)
    depth[20:28, 28:36] = 0.75
    build_height_map(depth, np.array([[60.0, 0.0, 32.0], [0.0, 60.0, 24.0], [0.0, 0.0, 1.0]]), cam)
    cfg = PlannerConfig.from_params(validate(_CELL))
    ctx = PlannerContext.create(cfg)
    # a box on a table under the grasp, so that the held object's kernels run too
    n = 41
    z = np.zeros((n, n))
    z[18:23, 18:23] = 0.05
    table = HeightMap(np.array([0.3, -0.1]), 0.005, z, np.ones((n, n), dtype=bool))
    grasp = np.eye(4)
    grasp[:3, :3] = np.diag([1.0, -1.0, -1.0])
    grasp[:3, 3] = (0.4, 0.0, 0.05)
    place = np.eye(4)
    place[:3, :3] = np.diag([1.0, -1.0, -1.0])
    place[:3, 3] = (0.0, 0.5, 0.25)
    plan_candidate(ctx, table, 0, grasp, place, time.monotonic() + 600.0)
    check_holding(ctx, table)
    bounds_and_descent(ctx, grasp, place)
    # and with a static box (its array comes read-only from the configuration: other compiled signatures)
    boxed = PlannerConfig.from_params(validate({**_CELL, "obstacles.boxes": [1.5, 1.5, 0.1, 0.1, 0.1, 0.1]}))
    plan_candidate(PlannerContext.create(boxed), table, 0, grasp, place, time.monotonic() + 600.0)
    return time.perf_counter() - t0


def main() -> int:
    print(f"gomp_ros: planner kernels compiled and cached ({compile_kernels():.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
