"""``make bench``'s request time by size: each class of the development and the held-out splits (``bench_cells``)
with a scene of 28 and of 112 candidates (its first seed, as many grasps as that), sent as one request through
the worker pool ``--repeat`` times after one that warms the pool up; the median wall time of those requests
(``PlanResult.planning_time``, its image mapped already, as a running node has it) and the answer (the chosen
motion's time and candidate: the same every time, or ``differs``). The issue's targets are 0.25 s at 28 and 1.0 s
at 112; the figures are this machine's, at the time it ran (compare two versions alternated, not two runs).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys

import numpy as np

from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import MapCache
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, plan
from gomp_ros.scenegen import generate, render_scene_depth, scene_config
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.tools.bench_cells import grasps_received

SIZES = (28, 112)


def columns(sizes: tuple[int, ...]) -> tuple[str, ...]:
    return ("split", "class", *(f"{n} {what}" for n in sizes for what in ("t", "answer")))


def time_request(spec, n: int, repeat: int, workers: int | None) -> tuple[float, str]:
    """The median wall time (s) of ``repeat`` requests of the class's scene with ``n`` candidates on one pool (after
    one more that warms it), and the answer in words."""
    spec = dataclasses.replace(spec, n_candidates=(n, n))
    truth = generate(spec, spec.seed)
    depth = render_scene_depth(truth, spec)
    cfg = scene_config(spec, truth)
    k = np.array(truth.intrinsics.k).reshape(3, 3)
    req = PlanRequest(depth, k, truth.camera_matrix(), grasps_received(truth, spec.grasp_frame),
                      pose_to_matrix(cfg.place_pose))
    maps = MapCache()
    times, answers = [], set()
    with PlannerPool(cfg, size=workers) as pool:
        plan(pool, req, cfg, maps=maps)
        for _ in range(repeat):
            res = plan(pool, req, cfg, maps=maps)
            times.append(res.planning_time)
            answers.add(f"{res.best.total:.3f} s #{res.best.index}" if res.best is not None else "none")
    return statistics.median(times), answers.pop() if len(answers) == 1 else "differs"


def run_sizes(split: str, sizes: tuple[int, ...], repeat: int, workers: int | None,
              only: str | None = None) -> list[dict[str, str]]:
    """One row per class of the split: each size's median request time and answer."""
    rows = []
    for spec in class_suite(split):
        if only and only not in spec.name:
            continue
        r = {"split": split, "class": spec.name}
        for n in sizes:
            t, answer = time_request(spec, n, repeat, workers)
            r[f"{n} t"], r[f"{n} answer"] = f"{t:.3f}", answer
        print(f"{split} {spec.name}: " + ", ".join(f"{n}: {r[f'{n} t']} s" for n in sizes), file=sys.stderr,
              flush=True)
        rows.append(r)
    return rows
