"""Worker processes that plan candidates in parallel; started once, model loaded once per worker.

Each worker has its own task queue, so the parent always knows which candidate a worker holds: a worker
that dies is replaced and its candidate reported as WORKER_FAILED, the others go on. Processes are
started with 'spawn' (never fork a process that may run DDS threads).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait

import numpy as np

from gomp_ros.config import PlannerConfig
from gomp_ros.heightmap import HeightMap
from gomp_ros.results import CandidateOutcome, Status

log = logging.getLogger(__name__)

GRACE = 0.05  # s past the deadline to collect answers from workers that are finishing
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
MIN_SHARE = 0.12  # s, the least a candidate is given (a typical plan): better some planned than all cut


@dataclass(frozen=True)
class Task:
    request: int
    index: int
    grasp: np.ndarray  # (4, 4)
    place: np.ndarray  # (4, 4)
    deadline: float  # time.monotonic()


def _worker_main(cfg: PlannerConfig, conn: Connection) -> None:
    # imported here so the parent does not pay for what only workers use
    from gomp_ros.planner import PlannerContext, plan_candidate, warm_up

    # Ctrl-C in a terminal reaches the whole process group: the parent decides when workers stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING)
    ctx = PlannerContext.create(cfg)
    warm_up(ctx)
    conn.send(("ready", None, None))
    maps: dict[int, HeightMap] = {}
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if item is None:
            return
        kind, payload = item
        if kind == "map":
            request, hmap, new_cfg = payload
            maps = {request: hmap}
            ctx.cache.pop("warm", None)  # another scene: its trajectories are no warm start here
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
        conn.send(("done", task.request, out))


@contextlib.contextmanager
def _one_thread_per_worker() -> Iterator[None]:
    """Start processes whose BLAS/OpenMP use one thread (unless the user chose): each worker is one core's
    work already, more threads in it only compete with the other workers."""
    added = [k for k in THREAD_VARIABLES if k not in os.environ]
    for k in added:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


class _Worker:
    """One process and its own pipe: a worker killed mid-message breaks nothing but its own pipe."""

    def __init__(self, ctx: mp.context.SpawnContext, cfg: PlannerConfig, cfg_version: int = 0) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(cfg, child), daemon=True)
        with _one_thread_per_worker():
            self.proc.start()
        child.close()
        self.busy: Task | None = None
        self.ready = False
        self.map_request = -1
        self.cfg_version = cfg_version

    def send(self, item: object) -> bool:
        try:
            self.conn.send(item)
            return True
        except (OSError, ValueError):
            return False


class PlannerPool:
    """A pool of ``size`` planning processes for one configuration."""

    def __init__(self, cfg: PlannerConfig, size: int | None = None, wait_ready: bool = True) -> None:
        self.cfg = cfg
        self._ctx = mp.get_context("spawn")
        self._workers = [_Worker(self._ctx, cfg) for _ in range(size or cfg.n_workers)]
        self._request = 0
        self._cfg_version = 0
        self.restarts = 0
        if wait_ready:
            self._wait_ready(timeout=120.0)

    @property
    def size(self) -> int:
        return len(self._workers)

    def _wait_ready(self, timeout: float) -> None:
        """Wait for every worker to load its model; RuntimeError if one dies or time runs out."""
        end = time.monotonic() + timeout
        while not all(w.ready for w in self._workers):
            if time.monotonic() > end:
                self.close()
                raise RuntimeError(f"planner workers did not start within {timeout:.0f} s")
            for w in self._workers:
                if w.ready:
                    continue
                if w.conn.poll(0.05):
                    try:
                        kind, _, _ = w.conn.recv()
                    except (EOFError, OSError):
                        code = w.proc.exitcode
                        self.close()
                        raise RuntimeError(f"a planner worker exited while starting (exit code {code})") from None
                    w.ready = w.ready or kind == "ready"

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
            by_conn = {id(w.conn): w for w in self._workers}
            for conn in wait([w.conn for w in self._workers], timeout=min(timeout, 0.1)):
                w = by_conn[id(conn)]
                if w not in self._workers:
                    continue
                try:
                    kind, r, outcome = conn.recv()
                except (EOFError, OSError):
                    self._replace(w, req, out)
                    continue
                if kind == "ready":
                    w.ready = True
                    continue
                if w.busy is not None and w.busy.request == r and w.busy.index == outcome.index:
                    w.busy = None
                if r == req:
                    out[outcome.index] = outcome
                    if on_result is not None:
                        on_result(outcome)
            for w in list(self._workers):
                if not w.proc.is_alive() and not w.conn.poll():
                    self._replace(w, req, out)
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
                if not w.send(("map", (req, hmap, new_cfg))):
                    continue
                w.map_request, w.cfg_version = req, self._cfg_version
            # a fair share of what is left, so one slow candidate cannot starve the others; each stops
            # at its share with the best trajectory it has
            now = time.monotonic()
            share = (deadline - now) * self.size / max(1, len(pending))
            task = Task(req, pending[-1], grasps[pending[-1]], place, min(deadline, now + max(share, MIN_SHARE)))
            if w.send(("task", task)):
                pending.pop()
                w.busy = task

    def _replace(self, w: _Worker, req: int, out: dict[int, CandidateOutcome]) -> None:
        """A dead worker: report the candidate it held and start a new one in its place."""
        if w not in self._workers:
            return
        w.proc.join(1.0)
        if w.busy is not None and w.busy.request == req:
            out[w.busy.index] = CandidateOutcome(
                index=w.busy.index, status=Status.WORKER_FAILED,
                message=f"worker process died (exit code {w.proc.exitcode}); it was replaced")
        k = self._workers.index(w)
        log.warning("worker %d died with exit code %s; starting a new one", k, w.proc.exitcode)
        w.conn.close()
        self._workers[k] = _Worker(self._ctx, self.cfg, self._cfg_version)
        self.restarts += 1

    def worker_pids(self) -> list[int]:
        return [w.proc.pid for w in self._workers if w.proc.pid is not None]

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker (politely, then by force)."""
        for w in self._workers:
            if w.proc.is_alive():
                w.send(None)
        end = time.monotonic() + timeout
        for w in self._workers:
            w.proc.join(max(0.0, end - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join(1.0)
            w.conn.close()
        self._workers = []

    def __enter__(self) -> PlannerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
