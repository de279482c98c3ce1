"""What the node reports on ``/diagnostics``, as plain data (no ROS imports; ``convert.py`` builds the message).

Per input topic: its rate and the age of its latest message, the longest gap between two messages, and
the messages the middleware reported lost; the planning workers, alive and replaced; the requests: latency
p50/p95 over the last minute and failures by status. Each becomes one :class:`Report` with a level: WARN or
ERROR when an input goes stale or a worker dies. Times are ``time.monotonic()`` seconds.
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


class TopicStats:
    """Arrivals of one input topic. ``note`` per message; ``lost`` from the middleware's count."""

    def __init__(self, name: str, stale_after: float, required: bool = True) -> None:
        self.name = name
        self.stale_after = stale_after  # s without a message before the input counts as stale
        self.required = required  # without it no request can be planned (else: a WARN only)
        self.count = 0
        self.lost = 0
        self.last = -np.inf
        self.longest_gap = 0.0
        self._times: deque[float] = deque()
        self._gaps: deque[tuple[float, float]] = deque()  # (end of the gap, its length)
        self._lock = threading.Lock()

    def note(self, now: float) -> None:
        with self._lock:
            if self.count:
                gap = now - self.last
                self.longest_gap = max(self.longest_gap, gap)
                self._gaps.append((now, gap))
            self.count += 1
            self.last = now
            self._times.append(now)
            self._trim(now)

    def note_lost(self, total: int) -> None:
        with self._lock:
            self.lost = max(self.lost, int(total))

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
            values = (("rate (Hz)", f"{rate:.2f}"), ("age of the latest (s)", _fmt(age) if self.count else "none"),
                      ("messages", str(self.count)), ("lost in transport", str(self.lost)),
                      ("longest gap last minute (s)", _fmt(gap_min)),
                      ("longest gap since start (s)", _fmt(max(self.longest_gap, age) if self.count else 0.0)),
                      ("stale after (s)", _fmt(self.stale_after)))
            if not self.count:
                level = Level.ERROR if self.required else Level.WARN
                return Report(f"input {self.name}", level, "no message received", values)
            if age > self.stale_after:
                level = Level.ERROR if self.required else Level.WARN
                return Report(f"input {self.name}", level, f"stale: the latest is {age:.1f} s old", values)
            if self.lost > self.count:
                return Report(f"input {self.name}", Level.WARN, f"{self.lost} messages lost in transport, "
                              f"{self.count} received (QoS or middleware: see the README)", values)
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
    """The planning workers: alive (by their pids) and how many were replaced, and when."""

    def __init__(self) -> None:
        self._restarts = 0
        self._replaced_at: deque[float] = deque()

    def report(self, now: float, pids: Iterable[int], expected: int, restarts: int) -> Report:
        if restarts > self._restarts:
            self._replaced_at.extend([now] * (restarts - self._restarts))
            self._restarts = restarts
        while self._replaced_at and self._replaced_at[0] < now - WINDOW:
            self._replaced_at.popleft()
        pids = list(pids)
        alive = sum(process_alive(p) for p in pids)
        values = (("workers", str(expected)), ("alive", str(alive)), ("replaced", str(restarts)),
                  ("replaced last minute", str(len(self._replaced_at))),
                  ("pids", " ".join(str(p) for p in pids)))
        if alive < expected:
            return Report("planning workers", Level.ERROR, f"{expected - alive} of {expected} workers not running",
                          values)
        if self._replaced_at:
            return Report("planning workers", Level.WARN,
                          f"{len(self._replaced_at)} worker(s) died and were replaced in the last minute", values)
        return Report("planning workers", Level.OK, f"{alive} alive, {restarts} replaced since start", values)


def process_alive(pid: int) -> bool:
    """The process exists and is neither a zombie nor dead (Linux /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
