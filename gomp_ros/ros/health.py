"""What the node reports on ``/diagnostics``, as plain data (no ROS imports; ``convert.py`` builds the message).

Per input topic: its rate and the age of its latest message, the longest gap between two messages, the
messages the middleware reported lost, its publishers and the QoS each offers, the QoS the subscription
requests, and -- when no message or only a stale one is there -- why, in the words a refused request gets
(:meth:`TopicStats.problem`); the planning workers, alive, starting and replaced; the requests: latency
p50/p95 over the last minute and failures by status. Each becomes one :class:`Report` with a level: WARN or
ERROR when an input goes stale or a worker dies. Times are ``time.monotonic()`` seconds. QoS policies are
their ROS names in lower case (``reliable``, ``best_effort``, ``volatile``, ``transient_local``).
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

WINDOW = 60.0  # s of history behind the rates, latencies and gaps "over the last minute"


class Level(IntEnum):
    """The values of ``diagnostic_msgs/DiagnosticStatus``'s levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class Report:
    """One ``DiagnosticStatus``: name, level, a one-line message and key-value figures."""

    name: str
    level: Level
    message: str
    values: tuple[tuple[str, str], ...]


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0-100, linear interpolation); NaN for no values."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


def _fmt(x: float) -> str:
    return "nan" if not np.isfinite(x) else f"{x:.3f}"


@dataclass(frozen=True)
class Offer:
    """What one publisher of a topic offers: its node and its reliability and durability."""

    node: str
    reliability: str
    durability: str

    def __str__(self) -> str:
        return f"{self.node} ({self.reliability}, {self.durability})"


@dataclass(frozen=True)
class Requested:
    """What a subscription asks for, and why (``source``)."""

    reliability: str
    durability: str
    depth: int
    source: str  # "matched to the publishers", "qos_overrides: reliability", "no publisher yet: ..." ...

    def __str__(self) -> str:
        return f"{self.reliability}, {self.durability}, keep last {self.depth} ({self.source})"


def match_offers(offers: Sequence[Offer]) -> tuple[str, str]:
    """The reliability and durability a subscription takes to hear every publisher of ``offers`` with its own
    guarantees, as ``ros2 bag record`` and ``foxglove_bridge`` do: reliable when every publisher offers
    reliable, else best effort (it hears both kinds); transient local when every one offers it, else volatile.
    No publisher: best effort and volatile, which accept any."""
    if not offers:
        return "best_effort", "volatile"
    rel = "reliable" if all(o.reliability == "reliable" for o in offers) else "best_effort"
    dur = "transient_local" if all(o.durability == "transient_local" for o in offers) else "volatile"
    return rel, dur


def incompatible(offer: Offer, reliability: str, durability: str) -> list[str]:
    """The policies in which ``offer`` cannot serve a subscription asking for ``reliability`` and
    ``durability`` (DDS's request-offered rule: a publisher must offer at least what is asked)."""
    out = []
    if reliability == "reliable" and offer.reliability != "reliable":
        out.append("reliability")
    if durability == "transient_local" and offer.durability != "transient_local":
        out.append("durability")
    return out


class TopicStats:
    """Arrivals of one input topic. ``note`` per message; ``note_lost`` from the middleware's count (per
    subscription: a subscription re-made for other publishers starts its own count); ``set_graph`` with its
    publishers and the QoS asked for."""

    def __init__(self, name: str, stale_after: float, required: bool = True, what: str = "message",
                 age_parameter: str = "planner.max_depth_age") -> None:
        self.name = name
        self.stale_after = stale_after  # s without a message before the input counts as stale
        self.required = required  # without it no request can be planned (else: a WARN only)
        self.what = what  # what a message is, in a refusal: "depth image", "camera_info"
        self.age_parameter = age_parameter  # the parameter behind ``stale_after``, named in a refusal
        self.count = 0
        self._lost: dict[int, int] = {}  # middleware's lost count per subscription
        self.lost_at_last = 0  # lost when the latest message arrived
        self.offers: tuple[Offer, ...] | None = None  # None: the graph is not watched for this topic
        self.requested: Requested | None = None
        self.incompatible_events = 0  # the middleware's count of publishers refused for their QoS
        self.incompatible_policy = ""  # the last policy it named
        self.hint = ""  # what to do about frames lost in transport on this machine (the node's transport)
        self.last = -np.inf
        self.longest_gap = 0.0
        self._times: deque[float] = deque()
        self._gaps: deque[tuple[float, float]] = deque()  # (end of the gap, its length)
        self._lock = threading.Lock()

    @property
    def lost(self) -> int:
        """Messages the middleware reported lost in transport since the start."""
        return sum(self._lost.values())

    def note(self, now: float) -> None:
        with self._lock:
            if self.count:
                gap = now - self.last
                self.longest_gap = max(self.longest_gap, gap)
                self._gaps.append((now, gap))
            self.count += 1
            self.last = now
            self.lost_at_last = self.lost
            self._times.append(now)
            self._trim(now)

    def note_lost(self, total: int, subscription: int = 0) -> None:
        """The middleware's running count of messages lost for one subscription (``subscription``)."""
        with self._lock:
            self._lost[subscription] = max(self._lost.get(subscription, 0), int(total))

    def note_incompatible(self, total: int, policy: str) -> None:
        with self._lock:
            self.incompatible_events = max(self.incompatible_events, int(total))
            self.incompatible_policy = policy

    def set_graph(self, offers: Sequence[Offer], requested: Requested) -> None:
        with self._lock:
            self.offers, self.requested = tuple(offers), requested

    def problem(self, now: float) -> str | None:
        """Why no request can use this input now, in words (None when its latest message is fresh): no
        message yet or the latest too old, and what the node knows of the cause -- no publisher, publishers
        whose QoS the subscription refuses (which, offered and requested), messages lost in transport (how
        many), or none of those."""
        with self._lock:
            if self.count and now - self.last <= self.stale_after:
                return None
            if not self.count:
                return f"no {self.what} received on {self.name}: {self._cause(self.lost)}"
            age = now - self.last
            return (f"the latest {self.what} is {age:.2f} s old ({self.age_parameter} {self.stale_after:.2f} s): "
                    f"{self._cause(self.lost - self.lost_at_last, since=True)}")

    def _cause(self, lost: int, since: bool = False) -> str:
        when = " since it came" if since else ""
        if self.offers is not None and self.requested is not None:
            req = self.requested
            if not self.offers:
                return (f"no publisher on {self.name}{' now' if since else ''} (is the camera driver running, and "
                        f"its topic remapped onto {self.name}?)")
            refused = [(o, incompatible(o, req.reliability, req.durability)) for o in self.offers]
            refused = [(o, p) for o, p in refused if p]
            if len(refused) == len(self.offers):
                which = "; ".join(f"{o.node} offers {o.reliability}, {o.durability}" for o, _ in refused)
                policies = sorted({p for _, ps in refused for p in ps})
                return (f"incompatible QoS ({', '.join(policies)}): {which}; the subscription requests "
                        f"{req.reliability}, {req.durability} ({req.source})")
        if lost > 0:
            return (f"{lost} message{'s' if lost != 1 else ''} lost in transport{when} (the middleware's count)"
                    + (f"; {self.hint}" if self.hint else ""))
        if self.offers:
            pubs = ", ".join(str(o) for o in self.offers)
            one = len(self.offers) == 1
            return (f"{len(self.offers)} publisher{'' if one else 's'} ({pubs}), none of {'its' if one else 'their'} "
                    f"messages arrived{when}, none reported lost")
        return f"nothing arrived{when}, none reported lost"

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] < now - WINDOW:
            self._times.popleft()
        while self._gaps and self._gaps[0][0] < now - WINDOW:
            self._gaps.popleft()

    def report(self, now: float, started: float) -> Report:
        with self._lock:
            self._trim(now)
            span = min(WINDOW, now - started)
            rate = len(self._times) / span if span > 0 else 0.0
            age = now - self.last
            # the gap still open counts too: a topic that stopped has a growing gap
            gaps = [g for _, g in self._gaps] + ([min(age, WINDOW)] if self.count else [])
            gap_min = max(gaps, default=0.0)
            lost = self.lost
            values = (("rate (Hz)", f"{rate:.2f}"), ("age of the latest (s)", _fmt(age) if self.count else "none"),
                      ("messages", str(self.count)), ("lost in transport", str(lost)),
                      ("longest gap last minute (s)", _fmt(gap_min)),
                      ("longest gap since start (s)", _fmt(max(self.longest_gap, age) if self.count else 0.0)),
                      ("stale after (s)", _fmt(self.stale_after)))
            if self.offers is not None and self.requested is not None:
                req = self.requested
                refused = [f"{o.node} offers {o.reliability}, {o.durability}: {', '.join(p)}"
                           for o in self.offers if (p := incompatible(o, req.reliability, req.durability))]
                values += (("publishers", str(len(self.offers))),
                           ("publishers' QoS", "; ".join(str(o) for o in self.offers) or "none"),
                           ("subscription QoS", str(req)),
                           ("incompatible QoS", "; ".join(refused) or "none"),
                           ("incompatible QoS events", str(self.incompatible_events)
                            + (f" (last: {self.incompatible_policy})" if self.incompatible_events else "")))
        problem = self.problem(now)
        if problem is not None:
            level = Level.ERROR if self.required else Level.WARN
            if not self.count:
                return Report(f"input {self.name}", level, problem if self.required else "no message received",
                              values)
            return Report(f"input {self.name}", level, f"stale: {problem}" if self.required else
                          f"stale: the latest is {age:.1f} s old", values)
        if lost > self.count:
            return Report(f"input {self.name}", Level.WARN, f"{lost} messages lost in transport, "
                          f"{self.count} received (QoS or middleware: see the README)"
                          + (f"; {self.hint}" if self.hint else ""), values)
        return Report(f"input {self.name}", Level.OK, f"{rate:.1f} Hz", values)


class RequestStats:
    """Answered requests: latency (s from arrival to answer) over the last minute, failures by status, how
    old the depth image each was planned against was (s from its arrival to the request's), and how many
    found their image's height map built already (while the node waited)."""

    def __init__(self) -> None:
        self.count = 0
        self.premapped = 0
        self.failures: Counter[str] = Counter()
        self.oldest_depth = 0.0
        self._recent: deque[tuple[float, float, str | None]] = deque()  # (answered at, latency, failure)
        self._depth_ages: deque[tuple[float, float]] = deque()
        self._lock = threading.Lock()

    def note(self, now: float, latency: float, failure: str | None, depth_age: float | None = None,
             premapped: bool = False) -> None:
        """One answer; ``failure`` the status name when it failed, ``depth_age`` None for a request that
        brought its own image, ``premapped`` when its image's height map was built before it came."""
        with self._lock:
            self.count += 1
            self.premapped += premapped
            if failure is not None:
                self.failures[failure] += 1
            self._recent.append((now, latency, failure))
            if depth_age is not None:
                self.oldest_depth = max(self.oldest_depth, depth_age)
                self._depth_ages.append((now, depth_age))
            while self._recent and self._recent[0][0] < now - WINDOW:
                self._recent.popleft()
            while self._depth_ages and self._depth_ages[0][0] < now - WINDOW:
                self._depth_ages.popleft()

    def report(self, now: float) -> Report:
        with self._lock:
            recent = [r for r in self._recent if r[0] >= now - WINDOW]
            lat = [r[1] for r in recent]
            failed = Counter(r[2] for r in recent if r[2] is not None)
            ages = [a for t, a in self._depth_ages if t >= now - WINDOW]
            values = (("requests", str(self.count)), ("requests last minute", str(len(recent))),
                      ("latency p50 last minute (s)", _fmt(percentile(lat, 50))),
                      ("latency p95 last minute (s)", _fmt(percentile(lat, 95))),
                      ("latency max last minute (s)", _fmt(max(lat, default=float("nan")))),
                      ("failures", str(sum(self.failures.values()))),
                      ("failures by status", _counts(self.failures)),
                      ("failures by status last minute", _counts(failed)),
                      ("oldest depth image planned against last minute (s)", _fmt(max(ages, default=float("nan")))),
                      ("oldest depth image planned against since start (s)", _fmt(self.oldest_depth)),
                      ("requests whose height map was built before they came", str(self.premapped)))
            msg = f"{len(recent)} in the last minute, {sum(failed.values())} failed" if recent else "no request yet" \
                if not self.count else "none in the last minute"
            return Report("requests", Level.OK, msg, values)


def _counts(c: Counter[str]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "none"


class WorkerStats:
    """The planning workers: alive (by their pids), ready (taking tasks) and how many were replaced, and when."""

    def __init__(self) -> None:
        self._restarts = 0
        self._replaced_at: deque[float] = deque()

    def report(self, now: float, pids: Iterable[int], expected: int, restarts: int, ready: int | None = None
               ) -> Report:
        """``ready``: the workers that take tasks (None: all that are alive); the others are starting."""
        if restarts > self._restarts:
            self._replaced_at.extend([now] * (restarts - self._restarts))
            self._restarts = restarts
        while self._replaced_at and self._replaced_at[0] < now - WINDOW:
            self._replaced_at.popleft()
        pids = list(pids)
        alive = sum(process_alive(p) for p in pids)
        ready = alive if ready is None else min(ready, alive)
        values = (("workers", str(expected)), ("alive", str(alive)), ("ready", str(ready)),
                  ("starting", str(max(0, alive - ready))), ("replaced", str(restarts)),
                  ("replaced last minute", str(len(self._replaced_at))),
                  ("pids", " ".join(str(p) for p in pids)))
        if alive < expected:
            return Report("planning workers", Level.ERROR, f"{expected - alive} of {expected} workers not running",
                          values)
        if self._replaced_at or ready < alive:
            starting = f", {alive - ready} starting" if ready < alive else ""
            return Report("planning workers", Level.WARN,
                          f"{len(self._replaced_at)} worker(s) died and were replaced in the last minute{starting}",
                          values)
        return Report("planning workers", Level.OK, f"{alive} alive, {restarts} replaced since start", values)


def process_alive(pid: int) -> bool:
    """The process exists and is neither a zombie nor dead (Linux /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
