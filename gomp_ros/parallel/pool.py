"""Worker processes that plan candidates in parallel; started once, model loaded once per worker.

Each worker has its own task queue, so the parent always knows which candidates a worker holds: a worker
that dies costs the candidate it was planning (WORKER_FAILED; the ones queued behind it go to the others),
the others go on, and the request is answered within its deadline with the best of the rest. Its
replacement is started on a thread of its own and gets no task before it has loaded its model and said so
("ready"): a process that starts takes seconds (the wheels' bootstrapper re-executes Python, then the
model and the compiled kernels load), far longer than a request's budget, and a candidate queued to it
would hold up its wave and every wave after it. Processes are started with 'spawn' (never fork a process
that may run DDS threads).

A request's candidates are handed out in index order and in waves (``waves``): a candidate is
sent once every candidate of the waves before its own is decided, with their motions as its warm starts,
so its outcome does not depend on which worker plans it or when (with any number of workers the same request
gets the same answer; branch and bound's ``beat`` only stops searches that cannot be the answer). Within a wave
a worker never waits idle between two candidates: while more of the wave are left than workers, each holds the
next one queued behind the one it plans, and after an answer it polls for the next task for a few milliseconds
before blocking. On this project's machines a process that sleeps even 0.2 ms between
candidates plans the next one 15-20 % slower (measured: the same candidates, the same process, with and
without a sleep between them). The last of a wave are not queued: one queued behind a slow candidate would keep
the wave's end waiting while the other workers, done with the rest, had nothing to plan.
A candidate of a request's last wave is nobody's warm start: its search does not make the tries that only its warm
start could use (``plan_candidate``'s ``warm_source``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING

import numpy as np

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.results import DECIDED_BELOW, LATE_CHECK, CandidateOutcome, Status, Trajectory, to_beat
from gomp_ros.parallel.waves import wave_end, wave_start

if TYPE_CHECKING:
    from gomp_ros.core.approach import ApproachOutcome
    from gomp_ros.core.context import PlannerContext

log = logging.getLogger(__name__)

GRACE = 0.05  # s past the deadline to collect answers from workers that are finishing
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
MIN_SHARE = 0.3  # s, the least a candidate is given: better some planned than all cut (a 2.4 s transport's first
# wave, without warm starts, takes 0.13-0.15 s on a slow core: at 0.12 s it was cut to a slower motion or none,
# depending on the machine's speed, and the rest of the request searched without its bound: 0.21 -> 0.4-0.7 s)
NONE_YET = (math.inf, -1)  # (s, candidate) of the fastest motion of a request before any is planned
QUEUE = 2  # candidates a worker holds while more of the wave are pending than workers: the one it plans, the next
SPIN = 0.005  # s a worker polls for its next task before it blocks
CHECK_RESERVE = 0.1  # s of a request's budget kept for the robot check of its answer (a quarter at most)
#: the share of a request's budget left from which the fastest motion is checked even while candidates are still to
#: be handed out: a request that takes its whole budget (112 candidates of a development cell on two workers) had
#: its answer's check only in the last CHECK_RESERVE, and a check that failed and was repaired there (a held
#: object's mm dip, 0.1-0.5 s) left no time for the next fastest: every motion planned, none checked, no answer
EARLY_CHECK = 0.2
# the workers' niceness above their parent's: when the cores are busy, the node's own threads (taking each
# camera frame the moment it arrives) and the camera driver's run first; alone, a worker runs as fast as before
WORKER_NICE = 5


@dataclass(frozen=True)
class Task:
    request: int
    index: int
    grasp: np.ndarray  # (4, 4)
    place: np.ndarray  # (4, 4)
    deadline: float  # time.monotonic(), the request's
    share: float  # s, the most this candidate may take from when its worker starts it
    beat: tuple[float, int] = NONE_YET  # the fastest motion of the request known when the task was sent (s)
    # and the candidate that has it (of equal motions the lower index wins)
    warm_below: int = 0  # the candidates below this index warm-start it (sent to the worker before it)
    again: bool = False  # planned again after the answer failed its check: ``beat`` replaces what the worker knew
    round: int = 0  # the request's answers that had failed their check when it was sent
    # the request's only candidate: its motion, the answer if it has one, checked with the robot's geometry
    # right after it is planned, by this (monotonic s), as the parent would ask for once it is planned (the same
    # check, without a message each way)
    check_until: float | None = None
    # the fastest motion (s, candidate) of the waves before this candidate's (what does not depend on the order
    # candidates finish): when no motion of this one could beat it, it is not planned (PRUNED)
    prune: tuple[float, int] = NONE_YET
    # the state (n,) rad the approach starts from, when the request asks for one: the candidate's approach is
    # planned after its transport, and what is chosen is the fastest of the two together (``CandidateOutcome.total``)
    start: np.ndarray | None = None
    # whether a later candidate warm-starts from its motion (not in the request's last wave: ``waves.wave_end``)
    warm_source: bool = True


def with_approach(ctx: PlannerContext, hmap: HeightMap, out: CandidateOutcome, start: np.ndarray, deadline: float,
                  kept: dict[int, ApproachOutcome], beat: tuple[float, int] = NONE_YET) -> CandidateOutcome:
    """``out`` (a transport) with its approach from ``start`` (n,) planned (``core.approach``; the one in ``kept``
    by candidate when it ends where this transport starts, as after a check that did not change its motion's
    start): a failed approach fails the candidate, with its status and reason. ``beat``: the fastest total of
    the request known (s, candidate): when this transport and the approach's bound (``approach_bound``) cannot
    beat it, the approach is not planned (PRUNED: branch and bound; planned again when that total fails)."""
    from gomp_ros.core.approach import cannot_beat, plan_approach

    if not out.ok or out.trajectory is None:
        return out
    out = _nearest_turns(ctx, out, start)
    q_grasp = out.trajectory.q[0]
    if beat[1] >= 0 and beat[1] != out.index and out.index not in kept:
        why = cannot_beat(ctx, start, q_grasp, out.duration, beat[0], beat[1], out.index)
        if why is not None:
            return dataclasses.replace(out, status=Status.PRUNED, trajectory=None, message=why)
    a = kept.get(out.index)
    if a is None or not np.array_equal(a.trajectory.q[-1], q_grasp):
        a = kept[out.index] = plan_approach(ctx, hmap, start, q_grasp, deadline)
    elapsed = out.planning_time + a.planning_time
    if not a.ok:
        kept.pop(out.index, None)
        return dataclasses.replace(out, status=a.status, message=f"its approach: {a.message}", trajectory=None,
                                   planning_time=elapsed, approach_planning_time=a.planning_time)
    return dataclasses.replace(out, approach=a.trajectory, approach_descent=a.descent_start,
                               approach_lower_bound=a.lower_bound, approach_planning_time=a.planning_time,
                               planning_time=elapsed)


def _nearest_turns(ctx: PlannerContext, out: CandidateOutcome, start: np.ndarray) -> CandidateOutcome:
    """``out`` with its transport shifted by whole turns, joint by joint, so that it starts as near ``start`` as
    the joint limits allow (the same motion: an approach from there need not turn a joint all the way round)."""
    q_min, q_max = ctx.q_limits
    traj = out.trajectory
    turns = np.round((start - traj.q[0]) / (2 * np.pi))
    for j in np.nonzero(turns)[0]:
        while turns[j] != 0:
            shifted = traj.q[:, j] + 2 * np.pi * turns[j]
            if shifted.min() >= q_min[j] and shifted.max() <= q_max[j]:
                break
            turns[j] -= np.sign(turns[j])
    if not turns.any():
        return out
    q = traj.q + 2 * np.pi * turns
    return dataclasses.replace(out, trajectory=Trajectory(q, traj.v, traj.t_step))


def _worker_main(cfg: PlannerConfig, conn: Connection) -> None:
    # imported here so the parent does not pay for what only workers use
    from gomp_ros.core.context import PlannerContext
    from gomp_ros.core.endpoints import prepare_map
    from gomp_ros.core.planner import check_pending, plan_candidate, warm_up

    # Ctrl-C in a terminal reaches the whole process group: the parent decides when workers stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    logging.basicConfig(level=logging.WARNING)
    if cfg.description is None:  # (``topic`` before a description came: warm up with the bundled arm)
        from gomp_ros.core.description import bundled

        cfg = dataclasses.replace(cfg, description=bundled(), tf_prefix="")
    ctx = PlannerContext.create(cfg)
    warm_up(ctx)
    conn.send(("ready", None, None))
    maps: dict[int, HeightMap] = {}
    fastest: dict[int, tuple[float, int]] = {}  # per request, the fastest motion known to this worker (s, index)
    library: dict[int, Trajectory] = {}  # the request's motions sent as warm starts, by candidate index
    inbox: deque = deque()  # messages read, not handled yet
    starts: dict[int, np.ndarray] = {}  # per request that asks for approaches, their start state
    approaches: dict[int, ApproachOutcome] = {}  # the current request's approaches, by candidate (``with_approach``)

    def note_beat(request: int, best: tuple[float, int]) -> None:
        if request in fastest:
            fastest[request] = min(fastest[request], best)

    def take_beats(request: int) -> None:
        """Note the beats for ``request`` waiting in the inbox (branch and bound's bound); every other message stays
        in order for later (a later request's beats follow its map, which registers that request)."""
        for other in [m for m in inbox if m is not None and m[0] == "beat" and m[1][0] == request]:
            inbox.remove(other)
            note_beat(*other[1])

    def beat_now(task: Task) -> tuple[float, int]:
        """The fastest total of ``task``'s request known now, with the beats the parent has sent since the task
        started."""
        try:
            while conn.poll():
                inbox.append(conn.recv())
        except (EOFError, OSError):
            pass  # (the parent is gone: the loop ends after this task)
        take_beats(task.request)
        return min(task.beat, fastest.get(task.request, NONE_YET))

    while True:
        try:
            if not inbox:
                _spin_until_readable(conn, SPIN)
                inbox.append(conn.recv())
            while conn.poll():  # (a task queued behind the one just planned may have a faster motion behind it)
                inbox.append(conn.recv())
        except (EOFError, OSError):
            return  # the parent is gone
        item = inbox.popleft()
        if item is None:
            return
        kind, payload = item
        if kind == "beat":
            note_beat(*payload)
            continue
        if kind == "task":
            # the fastest motions the parent learnt of since it queued this task: branch and bound's bound
            take_beats(payload.request)
            if payload.again and payload.request in fastest:  # (the fastest it knew failed its check)
                fastest[payload.request] = payload.beat
        if kind in ("map", "prepare"):
            # "prepare": between requests, the map the next one is expected to plan against (request -1, which a
            # request's "map" without one then takes), with the place to work out what its candidates share now
            request, hmap, new_cfg, place = payload if kind == "prepare" else (*payload, None)
            if hmap is None:  # the same map as the last request's (its envelope, cached, stays good)
                hmap = next(iter(maps.values()))
            maps = {request: hmap}
            fastest = {request: NONE_YET}
            starts, approaches = {}, {}
            library = {}  # another scene: its trajectories are no warm start here
            ctx.cache.pop("pending_checks", None)  # the last request's plans waiting for their check
            if new_cfg is not None:
                ctx = PlannerContext.create(new_cfg)  # parameters changed: model and limits anew (~1 ms)
            if place is not None:
                try:
                    prepare_map(ctx, hmap, place)
                except Exception:  # (the request works it out itself then)
                    log.error("a map could not be prepared: %s", traceback.format_exc())
            continue
        if kind == "config":  # between requests: a new configuration now, its robot loaded and warmed if new
            try:
                new_ctx = PlannerContext.create(payload)
                if new_ctx.robot is not ctx.robot:
                    warm_up(new_ctx)
                ctx = new_ctx
            except Exception:
                log.error("a new configuration could not be taken: %s", traceback.format_exc())
            continue
        if kind == "warm":
            request, motions = payload
            if request in maps:
                library.update(motions)
            continue
        if kind == "check":
            request, index, until = payload
            t0 = time.perf_counter()
            try:
                out = check_pending(ctx, index, until) if request in maps else CandidateOutcome(
                    index=index, status=Status.WORKER_FAILED, message="its request is no longer held")
                if request in starts:
                    out = with_approach(ctx, maps[request], out, starts[request], until, approaches)
            except Exception as exc:
                log.error("check of candidate %d failed: %s", index, traceback.format_exc())
                out = CandidateOutcome(index=index, status=Status.WORKER_FAILED,
                                       message=f"planner error in the check: {type(exc).__name__}: {exc}",
                                       planning_time=time.perf_counter() - t0)
            conn.send(("checked", request, out))
            continue
        task: Task = payload
        if time.monotonic() >= task.deadline:  # queued behind others past the plans' deadline: not started
            conn.send(("done", task.request, CandidateOutcome(
                index=task.index, status=Status.TIMED_OUT, message="queued, not started before the deadline")))
            continue
        t0 = time.perf_counter()
        deadline = min(task.deadline, time.monotonic() + task.share)
        try:
            beat, beat_index = min(task.beat, fastest.get(task.request, NONE_YET))
            if task.start is not None:  # (the beats are totals of approach and transport then)
                starts[task.request] = task.start
            warm = [library[i] for i in sorted(library) if i < task.warm_below]
            out = plan_candidate(ctx, maps[task.request], task.index, task.grasp, task.place, deadline, beat,
                                 robot_check=False, warm=warm, beat_index=beat_index, prune=task.prune[0],
                                 prune_index=task.prune[1] if task.prune[1] >= 0 else None, approach_from=task.start,
                                 warm_source=task.warm_source,
                                 beat_now=partial(beat_now, task) if task.start is not None else None)
            if out.ok and task.check_until is not None:
                out = check_pending(ctx, task.index, task.check_until)
            if task.start is not None:
                # (the approach is planned by the request's deadline: the candidate's share went to its transport)
                out = with_approach(ctx, maps[task.request], out, task.start,
                                    task.check_until if task.check_until is not None else task.deadline, approaches,
                                    min(task.beat, fastest.get(task.request, NONE_YET)))
            if out.ok:
                fastest[task.request] = min((out.total, out.index), fastest.get(task.request, NONE_YET))
        except Exception as exc:  # a bug must cost one candidate, not the request
            log.error("candidate %d failed: %s", task.index, traceback.format_exc())
            out = CandidateOutcome(index=task.index, status=Status.WORKER_FAILED,
                                   message=f"planner error: {type(exc).__name__}: {exc}",
                                   planning_time=time.perf_counter() - t0)
        conn.send(("done", task.request, out))


def _bounded(c: CandidateOutcome) -> bool:
    """Branch and bound decided the outcome: its search stopped short of its own optimum, or it was not planned
    (a bound that fails its check later frees it: planned again)."""
    return (c.ok and bool(c.stats.get("settled"))) or c.status == Status.PRUNED


def _could_beat(c: CandidateOutcome, out: dict[int, CandidateOutcome]) -> bool:
    """Whether candidate c, planned again, could beat the fastest motion of ``out`` (of equal ones the lower index
    wins): not when its outcome was decided below that (``results.DECIDED_BELOW``)."""
    best = min(((o.total, o.index) for o in out.values() if o.ok and o.index != c.index), default=None)
    return best is None or c.stats.get(DECIDED_BELOW, -math.inf) <= to_beat(*best, c.index) + 1e-9


def _settle_unchecked(out: dict[int, CandidateOutcome]) -> None:
    """At the end of a request: a success not checked with the robot's geometry is TIMED_OUT when it comes
    before the fastest checked one in the answer's order (it would have been the answer: faster, or as fast with
    a lower index), and says it was not checked when not."""
    checked = [c for c in out.values() if c.ok and c.robot_checked]
    first = min(checked, key=CandidateOutcome.answer_order, default=None)
    fastest = first.total if first is not None else math.inf
    for i, c in list(out.items()):
        if not c.ok or c.robot_checked:
            continue
        if first is None or c.answer_order() < first.answer_order():
            out[i] = dataclasses.replace(c, status=Status.TIMED_OUT, trajectory=None,
                                         message=f"{LATE_CHECK} of its {c.duration:.3f} s motion")
        elif c.check is not None:  # (one not checked at all says so already: ``NOT_CHECKED``)
            note = f"not checked with the robot's meshes: not faster than the {fastest:.3f} s motion chosen"
            out[i] = dataclasses.replace(c, message="; ".join(m for m in (c.message, note) if m))


def _reaped(w: _Worker) -> bool:
    """Reap a dead worker's process if it has exited (without waiting)."""
    w.proc.join(0)
    return w.proc.exitcode is not None


def _spin_until_readable(conn: Connection, seconds: float) -> None:
    """Poll ``conn`` without sleeping for up to ``seconds`` (then the caller's recv blocks)."""
    end = time.perf_counter() + seconds
    while not conn.poll() and time.perf_counter() < end:
        pass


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
        self.held: list[Task] = []  # sent and not answered, in the order the worker takes them
        self.checks: list[int] = []  # candidates of the current request sent to it for their robot check
        self.ready = False
        self.map_request = -1
        self.map: HeightMap | None = None  # the last map sent (a request with the same one sends none)
        self.warm_sent: set[int] = set()  # candidates of map_request whose motions it has
        self.cfg_version = cfg_version

    def send(self, item: object) -> bool:
        try:
            self.conn.send(item)
            return True
        except (OSError, ValueError):
            return False


class PlannerPool:
    """A pool of ``size`` planning processes for one configuration.

    Not thread-safe: ``plan`` and ``maintain`` are called from one thread (the node's planning thread);
    ``worker_pids``, ``ready_count`` and ``restarts`` may be read from any.
    """

    def __init__(self, cfg: PlannerConfig, size: int | None = None, wait_ready: bool = True) -> None:
        self.cfg = cfg
        if cfg.description is not None:  # (fitted here once, if new, not by every worker at once)
            from gomp_ros.core.assembly import prepare

            prepare(cfg.description, tuple(cfg.joint_names), cfg.tf_prefix, cfg.tcp_offset)
        self._ctx = mp.get_context("spawn")
        self._size = size or cfg.n_workers
        self._workers = [_Worker(self._ctx, cfg) for _ in range(self._size)]
        self._request = 0
        self._cfg_version = 0
        self.restarts = 0
        # replacements being started on threads of their own, and those started, not yet in ``_workers``
        self._starting: list[threading.Thread] = []
        self._started: list[_Worker] = []
        self._started_lock = threading.Lock()
        self._dead: list[_Worker] = []  # replaced, not reaped yet
        self._owed = 0  # replacements of workers lost during the current request, started once it has ended
        self._closed = False
        if wait_ready:
            self._wait_ready(timeout=120.0)

    def configure(self, cfg: PlannerConfig) -> None:
        """Give the ready workers ``cfg`` now (each loads a new robot and warms up with it at once) rather than
        with the next request's map. Call it only between requests, from the thread that makes them."""
        if cfg is self.cfg:
            return
        self.cfg = cfg
        self._cfg_version += 1
        for w in self._workers:
            if w.ready and w.send(("config", cfg)):
                w.cfg_version = self._cfg_version

    def prepare(self, hmap: HeightMap, place: np.ndarray) -> None:
        """Give the idle workers ``hmap``, the map the next request is expected to plan against (the latest image,
        mapped), with ``place`` (4, 4): each works out what every candidate against it shares while it waits
        (``endpoints.prepare_map``), and a request on that map then sends none. A request on another map plans as it
        would without. Call it only between requests, from the thread that makes them."""
        for w in self._workers:
            if w.ready and w.map is not hmap and w.cfg_version == self._cfg_version and not w.held \
                    and w.send(("prepare", (-1, hmap, None, place))):
                w.map_request, w.map, w.warm_sent = -1, hmap, set()

    @property
    def size(self) -> int:
        """The workers the pool keeps (a dead one's replacement counts while it starts)."""
        return self._size

    @property
    def ready_count(self) -> int:
        """Workers that have loaded their model and take tasks."""
        return sum(w.ready and w.proc.is_alive() for w in list(self._workers))

    def _ready(self) -> list[_Worker]:
        return [w for w in self._workers if w.ready]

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

    def maintain(self) -> None:
        """Between requests: take in the replacements started, note those that have become ready, and replace
        (in the background) a worker that died. Cheap (no waiting); the node calls it while idle, so that a
        worker lost between requests is back by the next one."""
        self._start_owed()
        self._adopt()
        for w in list(self._workers):
            if w.ready:
                if not w.proc.is_alive():
                    self._replace(w, -1, {}, [])
                continue
            try:
                while w.conn.poll():
                    kind, _, _ = w.conn.recv()
                    w.ready = w.ready or kind == "ready"
            except (EOFError, OSError):
                self._replace(w, -1, {}, [])
        self._dead = [w for w in self._dead if not _reaped(w)]

    def plan(self, hmap: HeightMap, grasps: Sequence[np.ndarray | None], place: np.ndarray, deadline: float,
             on_result: Callable[[CandidateOutcome], None] | None = None,
             skip: dict[int, CandidateOutcome] | None = None,
             cfg: PlannerConfig | None = None, start: np.ndarray | None = None) -> list[CandidateOutcome]:
        """Plan every candidate; returns one outcome per grasp in order, by ``deadline`` (+ a grace).

        grasps[i] None means the candidate was already decided (its outcome is in ``skip``). ``cfg``: a
        changed configuration for this and later requests (workers rebuild their context, not restart).

        Workers plan without the robot's own geometry; once every candidate is handed out (or EARLY_CHECK of
        the budget is left, for a request that takes all of it), the fastest motion is checked with it
        (``robotcheck``) by the worker that planned it (which repairs it when it fails), then the next fastest
        if it failed, until the fastest planned motion has passed. A motion
        faster than the fastest checked one that could not be checked by the deadline is TIMED_OUT; the
        slower ones stay successes, not checked with the robot's meshes (they cannot be the answer).
        ``on_result`` sees every outcome as it comes, a checked one again.

        ``start`` (n,) rad: plan each candidate's approach from there too (``with_approach``) and choose by the
        two motions together; branch and bound's bounds and beats are totals of approach and transport then.
        """
        if cfg is not None and cfg is not self.cfg:
            self.cfg = cfg
            self._cfg_version += 1
        self._request += 1
        req = self._request
        out: dict[int, CandidateOutcome] = dict(skip or {})
        owner: dict[int, _Worker] = {}  # who planned each candidate (and holds it for its check)
        planned: dict[int, Trajectory] = {}  # the planned candidates' warm sources (``waves.warm_starts``)
        planned_best = NONE_YET  # the fastest planned motion (s, index), sent to the workers
        # an answer that fails its robot check (or is repaired to a longer motion) frees the bound that stopped
        # other candidates' searches short: those are planned again against the new one (``again``), once per
        # such failure (``failures``; ``round_of``: the failures counted when each outcome was planned)
        failures, round_of, again = 0, {}, set()
        # those are held back until the fastest motion left has passed its own check (or none is left): a check
        # costs far less than a round of plans, and a round against a motion that then fails is one more round
        held_back: set[int] = set()
        pending = [i for i, g in enumerate(grasps) if g is not None and i not in out]
        pending.reverse()
        alone = len(pending) == 1  # (its worker checks its motion as it plans it: ``Task.check_until``)
        # the plans end early enough for the answer's check to fit in the budget
        left = max(0.0, deadline - time.monotonic())
        plan_deadline = deadline - min(CHECK_RESERVE, 0.25 * left)
        # (from here the fastest is checked with candidates still pending; twice the plans' reserve at least)
        check_from = deadline - max(EARLY_CHECK * left, 2 * (deadline - plan_deadline))

        def take(outcome: CandidateOutcome) -> None:
            out[outcome.index] = outcome
            if on_result is not None:
                on_result(outcome)

        while True:
            self._adopt()
            if pending and time.monotonic() >= plan_deadline:
                for i in pending:
                    if i not in out:  # (one to be planned again keeps the outcome it has)
                        out[i] = CandidateOutcome(index=i, status=Status.TIMED_OUT,
                                                  message="not started before the deadline")
                pending.clear()
                again.clear()
                held_back.clear()
            unchecked = self._to_check(out, owner, take, again)
            if unchecked is None and held_back and not any(w.checks for w in self._workers):
                # those that branch and bound stopped against a motion shorter than what is the fastest now would
                # stop there again, no faster (``results.DECIDED_BELOW``): they keep their outcomes
                released = {i for i in held_back if _could_beat(out[i], out)}
                again.update(released)
                pending.extend(sorted(released, reverse=True))
                held_back.clear()
            if not (pending or unchecked is not None or any(w.held or w.checks for w in self._workers)):
                break
            # branch and bound: every task carries the fastest motion planned so far (see plan_candidate)
            beat = min(((c.total, c.index) for c in out.values() if c.ok), default=NONE_YET)
            self._assign(req, hmap, pending, grasps, place, plan_deadline, beat, out, planned, again, failures,
                         deadline if alone else None, start)
            if unchecked is not None and (not pending or time.monotonic() >= check_from) \
                    and unchecked not in owner[unchecked].checks:
                if owner[unchecked].send(("check", (req, unchecked, deadline))):
                    owner[unchecked].checks.append(unchecked)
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
                    self._replace(w, req, out, pending)
                    continue
                if kind == "ready":
                    w.ready = True
                    continue
                if kind == "checked":
                    w.checks = [i for i in w.checks if i != outcome.index]
                    before = out.get(outcome.index)
                    if r == req and before is not None and (
                            not outcome.ok or outcome.total > before.total + 1e-9):
                        failures += 1
                        held_back.update(i for i, c in out.items() if _bounded(c) and i not in again
                                         and round_of.get(i, 0) < failures and i != outcome.index)
                else:
                    if r == req:  # (its search stopped against the bounds known when it was sent)
                        sent = [t for t in w.held if (t.request, t.index) == (r, outcome.index)]
                        round_of[outcome.index] = sent[0].round if sent else failures
                        again.discard(outcome.index)
                        if _bounded(outcome) and round_of[outcome.index] < failures:
                            held_back.add(outcome.index)  # stopped against a bound that has failed since
                    w.held = [t for t in w.held if (t.request, t.index) != (r, outcome.index)]
                    if r == req and outcome.ok and outcome.trajectory is not None:
                        if outcome.warm_source is not None:  # (see waves.warm_starts)
                            planned[outcome.index] = outcome.warm_source
                        if (outcome.total, outcome.index) < planned_best:
                            planned_best = (outcome.total, outcome.index)
                            for other in self._workers:  # for the tasks they hold (branch and bound)
                                if other is not w and other.held:
                                    other.send(("beat", (req, planned_best)))
                if r == req:
                    owner[outcome.index] = w
                    take(outcome)
            for w in list(self._workers):
                if not w.proc.is_alive() and not w.conn.poll():
                    self._replace(w, req, out, pending)
        for i in pending:
            if i not in out:
                out[i] = CandidateOutcome(index=i, status=Status.TIMED_OUT, message="not started before the deadline")
        for w in self._workers:
            for k, t in enumerate(w.held):  # the worker plans its first; the others wait behind it
                if t.request == req and t.index not in out:
                    why = "still planning at the deadline" if k == 0 else "queued, not started before the deadline"
                    out[t.index] = CandidateOutcome(index=t.index, status=Status.TIMED_OUT, message=why)
            w.checks = []  # (an answer to a check still running is for a request that has ended: dropped)
        _settle_unchecked(out)
        self._start_owed()
        return [out[i] for i in range(len(grasps))]

    def _start_owed(self) -> None:
        """Start the replacements of the workers lost during the request that has just ended (a worker
        loading its model takes a core for seconds: during the request it would slow the workers left more
        than it could help them, as it is ready only after the budget)."""
        owed, self._owed = self._owed, 0
        for _ in range(owed):
            self._start_replacement()

    def _to_check(self, out: dict[int, CandidateOutcome], owner: dict[int, _Worker],
                  take: Callable[[CandidateOutcome], None], busy: set[int] | None = None) -> int | None:
        """The fastest successful candidate when it is not checked with the robot's geometry yet (None when
        it is, or none succeeded, or it is ``busy``: being planned again); one whose worker has died since
        cannot be: WORKER_FAILED."""
        while True:
            ok = [c for c in out.values() if c.ok and c.trajectory is not None]
            if not ok:
                return None
            best = min(ok, key=CandidateOutcome.answer_order)  # the one request.choose would take
            if best.robot_checked or best.index in (busy or ()):
                return None
            if owner.get(best.index) in self._workers:
                return best.index
            take(dataclasses.replace(best, status=Status.WORKER_FAILED,
                                     message="the worker that planned it died before its robot check"))

    def _assign(self, req: int, hmap: HeightMap, pending: list[int], grasps: Sequence[np.ndarray | None],
                place: np.ndarray, deadline: float, beat: tuple[float, int], out: dict[int, CandidateOutcome],
                planned: dict[int, Trajectory], again: set[int], failures: int, check_until: float | None = None,
                start: np.ndarray | None = None) -> None:
        # first every free worker one candidate, then (while more of its wave are left than workers) one queued each;
        # none after the deadline, none before the waves before its own are decided, none to a worker that
        # has not loaded its model yet (a replacement starting)
        if time.monotonic() >= deadline:
            return
        ready = self._ready()
        for depth in range(1, QUEUE + 1):
            for w in ready:
                if not pending:
                    return
                below = wave_start(pending[-1])
                # (one queued behind a slow candidate, while the other workers have finished the rest of its wave,
                # would wait for it at the wave's end: queued only while more of its wave are left than workers)
                if depth > 1 and sum(wave_start(i) == below for i in pending) <= len(ready):
                    return
                if any(j not in out or j in again for j in range(below)):  # (one planned again: not decided)
                    return
                if len(w.held) < depth and w.proc.is_alive():
                    self._send_task(w, req, hmap, pending, grasps, place, deadline, beat, below, planned, again,
                                    failures, out, check_until, start)

    def _send_task(self, w: _Worker, req: int, hmap: HeightMap, pending: list[int],
                   grasps: Sequence[np.ndarray | None], place: np.ndarray, deadline: float, beat: tuple[float, int],
                   below: int, planned: dict[int, Trajectory], again: set[int], failures: int,
                   out: dict[int, CandidateOutcome], check_until: float | None = None,
                   start: np.ndarray | None = None) -> None:
        """Send worker ``w`` the next pending candidate (the request's map first, once -- just a mark when it
        is the map the worker has already -- and the motions of the candidates below ``below`` it lacks)."""
        if w.map_request != req:
            new_cfg = self.cfg if w.cfg_version != self._cfg_version else None
            if not w.send(("map", (req, None if hmap is w.map else hmap, new_cfg))):
                return
            w.map_request, w.map, w.cfg_version, w.warm_sent = req, hmap, self._cfg_version, set()
        motions = {i: t for i, t in planned.items() if i < below and i not in w.warm_sent}
        if motions:
            if not w.send(("warm", (req, motions))):
                return
            w.warm_sent.update(motions)
        # a fair share of what is left, so one slow candidate cannot starve the others; each stops at its
        # share (counted from when its worker starts it) with the best trajectory it has
        share = (deadline - time.monotonic()) * max(1, len(self._ready())) / max(1, len(pending))
        prune = min(((c.total, c.index) for c in out.values() if c.ok and c.index < below), default=NONE_YET)
        task = Task(req, pending[-1], grasps[pending[-1]], place, deadline, max(share, MIN_SHARE), beat, below,
                    again=pending[-1] in again, round=failures, check_until=check_until, prune=prune, start=start,
                    warm_source=wave_end(pending[-1]) < len(grasps))
        if w.send(("task", task)):
            pending.pop()
            w.held.append(task)

    def _replace(self, w: _Worker, req: int, out: dict[int, CandidateOutcome], pending: list[int]) -> None:
        """A dead worker: report the candidate it was planning, give back the ones queued behind it, and
        start a new worker in its place on a thread of its own (it takes tasks once it says it is ready): at
        once between requests (``req`` -1), after the request otherwise (``_start_owed``)."""
        if w not in self._workers:
            return
        self._workers.remove(w)
        if w.proc.is_alive():  # (its pipe broke: it cannot be told anything any more)
            w.proc.kill()
        w.proc.join(0.05)  # reaped now or by maintain(): never wait here, a request's budget is running
        mine = [t for t in w.held if t.request == req and t.index not in out]
        if mine:
            out[mine[0].index] = CandidateOutcome(
                index=mine[0].index, status=Status.WORKER_FAILED,
                message=f"worker process died (exit code {w.proc.exitcode}); it was replaced")
            pending.extend(t.index for t in reversed(mine[1:]))  # queued behind it: planned by the others
        log.warning("a planning worker (pid %s) died with exit code %s; starting a new one", w.proc.pid,
                    w.proc.exitcode)
        w.conn.close()
        self._dead.append(w)
        self.restarts += 1
        if req < 0:
            self._start_replacement()
        else:
            self._owed += 1

    def _start_replacement(self) -> None:
        cfg, version = self.cfg, self._cfg_version

        def start() -> None:
            try:
                w = _Worker(self._ctx, cfg, version)
            except Exception as exc:  # (no process: the next maintain() or request goes on without it)
                log.error("could not start a planning worker: %s", exc)
                return
            with self._started_lock:
                if not self._closed:
                    self._started.append(w)
                    return
            w.proc.kill()
            w.proc.join(5.0)
            w.conn.close()

        t = threading.Thread(target=start, name="gomp-worker-start", daemon=True)
        self._starting.append(t)
        t.start()

    def _adopt(self) -> None:
        """The replacements started since: into the pool, not ready yet."""
        with self._started_lock:
            started, self._started = self._started, []
        self._workers.extend(started)
        self._starting = [t for t in self._starting if t.is_alive()]

    def worker_pids(self) -> list[int]:
        """Every worker process the pool has, ready or starting."""
        with self._started_lock:
            workers = list(self._workers) + list(self._started)
        return [w.proc.pid for w in workers if w.proc.pid is not None]

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker (politely, then by force), a replacement being started too."""
        with self._started_lock:
            self._closed = True
        for t in self._starting:
            t.join(timeout)
        self._adopt()
        for w in self._workers:
            if w.proc.is_alive():
                w.send(None)
        end = time.monotonic() + timeout
        for w in self._workers + self._dead:
            w.proc.join(max(0.0, end - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join(1.0)
            w.conn.close()
        self._workers, self._dead = [], []

    def __enter__(self) -> PlannerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
