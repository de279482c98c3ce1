"""The order in which a request's candidates warm-start each other: in waves, so that an outcome does not
depend on which worker planned what, or when.

A request's candidates are planned in waves -- 0 1 | 2-5 | 6-13 | 14-29 | ... (WAVE candidates, then each
wave twice all before it and WAVE more) -- each candidate warm-started only from the motions of the waves
before its own. A wave is planned in parallel without waiting; only its end is a barrier (a worker that
finishes first waits for the others' last candidates of the wave), a few per request.
"""

from __future__ import annotations

from collections.abc import Iterable

from gomp_ros.core.results import CandidateOutcome, Trajectory

WAVE = 2  # a request's first candidates, planned without warm starts


def _wave(index: int) -> tuple[int, int]:
    """Candidate ``index``'s wave: its first index and the next wave's."""
    lo, hi = 0, WAVE
    while hi <= index:
        lo, hi = hi, 2 * hi + WAVE
    return lo, hi


def wave_start(index: int) -> int:
    """The first index of candidate ``index``'s wave: the candidates below it are its warm starts."""
    return _wave(index)[0]


def wave_end(index: int) -> int:
    """The first index of the wave after candidate ``index``'s: only the candidates from there on warm-start from
    this one's motion (a request of no more candidates has none that does)."""
    return _wave(index)[1]


def warm_starts(outcomes: Iterable[CandidateOutcome], index: int) -> list[Trajectory]:
    """The motions of candidate ``index``'s earlier waves, by index: its warm starts. Each is its search's
    ``warm_source``, the motion it had before any choice that depends on the other candidates (branch and
    bound's bound), so that the warm starts are the same however the workers shared the candidates out."""
    done = sorted((c for c in outcomes if c.index < wave_start(index) and c.ok and c.warm_source is not None),
                  key=lambda c: c.index)
    return [c.warm_source for c in done]
