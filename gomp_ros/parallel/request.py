"""A planning request over all its candidates: scene -> height map -> per-candidate plans -> the fastest.

Shared by the node and ``gomp_replay``; no ROS imports.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.heightmap import MapCache, build_height_map
from gomp_ros.core.results import CandidateOutcome, InvalidInput, PlanOutcome, Status
from gomp_ros.parallel.pool import PlannerPool


@dataclass(frozen=True)
class PlanRequest:
    """depth (h, w) m with NaN invalid; k (3, 3); camera (4, 4) optical frame in base_link;
    grasps: per candidate a TCP pose (4, 4) in base_link or the error that made it invalid;
    place (4, 4) TCP pose at placement in base_link; start (n,) rad: the state an approach starts from, when
    the request asks for the approaches too (``core.approach``)."""

    depth: np.ndarray
    k: np.ndarray
    camera: np.ndarray
    grasps: list[np.ndarray | InvalidInput]
    place: np.ndarray
    start: np.ndarray | None = None


def choose(candidates: list[CandidateOutcome]) -> int:
    """Index of the fastest successful candidate (ties: the lower index, ``CandidateOutcome.answer_order``), -1
    when none succeeded."""
    ok = [c for c in candidates if c.status == Status.SUCCESS and c.trajectory is not None]
    if not ok:
        return -1
    return min(ok, key=CandidateOutcome.answer_order).index


def summarize(candidates: list[CandidateOutcome]) -> str:
    """Why no candidate succeeded, counted by status."""
    counts: dict[str, int] = {}
    for c in candidates:
        counts[c.status.name.lower()] = counts.get(c.status.name.lower(), 0) + 1
    detail = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    first = next((c.message for c in candidates if c.message), "")
    return f"no candidate could be planned ({detail})" + (f"; first: {first}" if first else "")


def failed(message: str, n: int, t0: float, status: Status = Status.INVALID_INPUT) -> PlanOutcome:
    cands = tuple(CandidateOutcome(index=i, status=status, message=message) for i in range(n))
    return PlanOutcome(False, message, -1, cands, time.perf_counter() - t0)


def plan(pool: PlannerPool, req: PlanRequest, cfg: PlannerConfig, budget: float | None = None,
         t0: float | None = None, maps: MapCache | None = None) -> PlanOutcome:
    """Plan every candidate of ``req`` within ``budget`` s (default ``planner.time_budget``); ``maps``: the
    height maps already built (a map of the same image is taken from there, a new one kept there)."""
    t0 = time.perf_counter() if t0 is None else t0
    budget = cfg.time_budget if budget is None or budget <= 0 else budget
    deadline = time.monotonic() + budget - (time.perf_counter() - t0)
    try:
        hmap = maps.build(req.depth, req.k, req.camera) if maps is not None else \
            build_height_map(req.depth, req.k, req.camera)
    except InvalidInput as exc:
        return failed(str(exc), len(req.grasps), t0)
    skip = {i: CandidateOutcome(index=i, status=Status.INVALID_INPUT, message=str(g))
            for i, g in enumerate(req.grasps) if isinstance(g, InvalidInput)}
    grasps = [None if isinstance(g, InvalidInput) else g for g in req.grasps]
    cands = pool.plan(hmap, grasps, req.place, deadline, skip=skip, cfg=cfg, start=req.start)
    chosen = choose(cands)
    elapsed = time.perf_counter() - t0
    if chosen < 0:
        return PlanOutcome(False, summarize(cands), -1, tuple(cands), elapsed)
    c = cands[chosen]
    msg = f"candidate {chosen}: {c.duration:.3f} s motion" if c.approach is None else \
        f"candidate {chosen}: {c.approach_duration:.3f} s approach, {c.duration:.3f} s motion"
    return PlanOutcome(True, msg, chosen, tuple(cands), elapsed)
