"""Worker processes that plan candidates in parallel; started once, model loaded once per worker.

Each worker has its own task queue, so the parent always knows which candidate a worker holds: a worker
that dies is replaced and its candidate reported as WORKER_FAILED, the others go on. Processes are
started with 'spawn' (never fork a process that may run DDS threads).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import queue
import signal
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gomp_ros.config import PlannerConfig
from gomp_ros.heightmap import HeightMap
from gomp_ros.results import CandidateOutcome, Status

log = logging.getLogger(__name__)

GRACE = 0.05  # s past the deadline to collect answers from workers that are finishing
MIN_SHARE = 0.05  # s, the least a candidate is given while the request has time


@dataclass(frozen=True)
class Task:
    request: int
    index: int
    grasp: np.ndarray  # (4, 4)
    place: np.ndarray  # (4, 4)
    deadline: float  # time.monotonic()


def _worker_main(cfg: PlannerConfig, tasks: mp.Queue, results: mp.Queue) -> None:
    # imported here so the parent does not pay for what only workers use
    from gomp_ros.planner import PlannerContext, plan_candidate

    # Ctrl-C in a terminal reaches the whole process group: the parent decides when workers stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING)
    ctx = PlannerContext.create(cfg)
    results.put(("ready", None, None))
    maps: dict[int, HeightMap] = {}
    while True:
        item = tasks.get()
        if item is None:
            return
        kind, payload = item
        if kind == "map":
            request, hmap, new_cfg = payload
            maps = {request: hmap}
            if new_cfg is not None:
                ctx = PlannerContext.create(new_cfg)  # parameters changed: model and limits anew (~1 ms)
            continue
        task: Task = payload
        t0 = time.perf_counter()
        try:
            out = plan_candidate(ctx, maps[task.request], task.index, task.grasp, task.place, task.deadline)
        except Exception as exc:  # a bug must cost one candidate, not the request
            log.error("candidate %d failed: %s", task.index, traceback.format_exc())
            out = CandidateOutcome(index=task.index, status=Status.WORKER_FAILED,
                                   message=f"planner error: {type(exc).__name__}: {exc}",
                                   planning_time=time.perf_counter() - t0)
        results.put(("done", task.request, out))


class _Worker:
    def __init__(self, ctx: mp.context.SpawnContext, cfg: PlannerConfig, results: mp.Queue) -> None:
        self.tasks: mp.Queue = ctx.Queue()
        self.proc = ctx.Process(target=_worker_main, args=(cfg, self.tasks, results), daemon=True)
        self.proc.start()
        self.busy: Task | None = None
        self.map_request = -1
        self.cfg_version = 0


class PlannerPool:
    """A pool of ``size`` planning processes for one configuration."""

    def __init__(self, cfg: PlannerConfig, size: int | None = None, wait_ready: bool = True) -> None:
        self.cfg = cfg
        self._ctx = mp.get_context("spawn")
        self._results: mp.Queue = self._ctx.Queue()
        self._workers = [_Worker(self._ctx, cfg, self._results) for _ in range(size or cfg.n_workers)]
        self._request = 0
        self._cfg_version = 0
        self.restarts = 0
        if wait_ready:
            self._wait_ready(len(self._workers), timeout=120.0)

    @property
    def size(self) -> int:
        return len(self._workers)

    def _wait_ready(self, count: int, timeout: float) -> None:
        """Wait for ``count`` workers to load their model; RuntimeError if one dies or time runs out."""
        end = time.monotonic() + timeout
        while count > 0:
            try:
                kind, _, _ = self._results.get(timeout=0.2)
            except queue.Empty:
                dead = [w.proc.exitcode for w in self._workers if not w.proc.is_alive()]
                if dead:
                    self.close()
                    raise RuntimeError(f"a planner worker exited while starting (exit code {dead[0]})") from None
                if time.monotonic() > end:
                    self.close()
                    raise RuntimeError(f"planner workers did not start within {timeout:.0f} s") from None
                continue
            if kind == "ready":
                count -= 1

    def plan(self, hmap: HeightMap, grasps: Sequence[np.ndarray | None], place: np.ndarray, deadline: float,
             on_result: Callable[[CandidateOutcome], None] | None = None,
             skip: dict[int, CandidateOutcome] | None = None,
             cfg: PlannerConfig | None = None) -> list[CandidateOutcome]:
        """Plan every candidate; returns one outcome per grasp in order, by ``deadline`` (+ a grace).

        grasps[i] None means the candidate was already decided (its outcome is in ``skip``). ``cfg``: a
        changed configuration for this and later requests (workers rebuild their context, not restart).
        """
        if cfg is not None and cfg is not self.cfg:
            self.cfg = cfg
            self._cfg_version += 1
        self._request += 1
        req = self._request
        out: dict[int, CandidateOutcome] = dict(skip or {})
        pending = [i for i, g in enumerate(grasps) if g is not None and i not in out]
        pending.reverse()
        while pending or any(w.busy is not None for w in self._workers):
            self._assign(req, hmap, pending, grasps, place, deadline)
            timeout = deadline + GRACE - time.monotonic()
            if timeout <= 0:
                break
            try:
                kind, r, outcome = self._results.get(timeout=min(timeout, 0.1))
            except queue.Empty:
                self._reap(req, out)
                continue
            if kind == "ready":
                continue
            for w in self._workers:
                if w.busy is not None and w.busy.request == r and w.busy.index == outcome.index:
                    w.busy = None
            if r == req:
                out[outcome.index] = outcome
                if on_result is not None:
                    on_result(outcome)
        for i in pending:
            out[i] = CandidateOutcome(index=i, status=Status.TIMED_OUT, message="not started before the deadline")
        for w in self._workers:
            if w.busy is not None and w.busy.request == req and w.busy.index not in out:
                out[w.busy.index] = CandidateOutcome(index=w.busy.index, status=Status.TIMED_OUT,
                                                     message="still planning at the deadline")
        return [out[i] for i in range(len(grasps))]

    def _assign(self, req: int, hmap: HeightMap, pending: list[int], grasps: Sequence[np.ndarray | None],
                place: np.ndarray, deadline: float) -> None:
        for w in self._workers:
            if not pending:
                return
            if w.busy is not None or not w.proc.is_alive():
                continue
            if w.map_request != req:
                new_cfg = self.cfg if w.cfg_version != self._cfg_version else None
                w.tasks.put(("map", (req, hmap, new_cfg)))
                w.map_request, w.cfg_version = req, self._cfg_version
            # a fair share of what is left, so one slow candidate cannot starve the others; each stops
            # at its share with the best trajectory it has
            now = time.monotonic()
            share = (deadline - now) * self.size / max(1, len(pending))
            i = pending.pop()
            w.busy = Task(req, i, grasps[i], place, min(deadline, now + max(share, MIN_SHARE)))
            w.tasks.put(("task", w.busy))

    def _reap(self, req: int, out: dict[int, CandidateOutcome]) -> None:
        """Replace dead workers; report the candidate a dead worker held."""
        for k, w in enumerate(self._workers):
            if w.proc.is_alive():
                continue
            if w.busy is not None and w.busy.request == req:
                out[w.busy.index] = CandidateOutcome(
                    index=w.busy.index, status=Status.WORKER_FAILED,
                    message=f"worker process died (exit code {w.proc.exitcode}); it was replaced")
            log.warning("worker %d died with exit code %s; starting a new one", k, w.proc.exitcode)
            self._workers[k] = _Worker(self._ctx, self.cfg, self._results)
            self._workers[k].cfg_version = self._cfg_version
            self.restarts += 1

    def worker_pids(self) -> list[int]:
        return [w.proc.pid for w in self._workers if w.proc.pid is not None]

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker (politely, then by force)."""
        for w in self._workers:
            if w.proc.is_alive():
                try:
                    w.tasks.put(None)
                except (OSError, ValueError):
                    pass
        end = time.monotonic() + timeout
        for w in self._workers:
            w.proc.join(max(0.0, end - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join(1.0)
        self._workers = []

    def __enter__(self) -> PlannerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
