"""The waves (gomp_ros.parallel.waves), on made-up outcomes."""

from __future__ import annotations

import numpy as np

from gomp_ros.core.results import CandidateOutcome, Status, Trajectory
from gomp_ros.parallel.waves import warm_starts, wave_end, wave_start


def test_waves_grow_as_twice_all_before_and_two_more() -> None:
    assert [wave_start(i) for i in range(16)] == [0, 0, 2, 2, 2, 2, 6, 6, 6, 6, 6, 6, 6, 6, 14, 14]
    # the next wave's first: every candidate below it is of its wave or before
    assert [wave_end(i) for i in range(16)] == [2, 2, 6, 6, 6, 6, 14, 14, 14, 14, 14, 14, 14, 14, 30, 30]
    assert all(wave_start(wave_end(i)) == wave_end(i) > i for i in range(200))


def test_a_candidate_is_warm_started_from_the_motions_of_the_waves_before_its_own() -> None:
    def done(i: int, ok: bool = True) -> CandidateOutcome:
        t = Trajectory(np.full((2, 6), float(i)), np.zeros((2, 6)), 0.008)
        return CandidateOutcome(index=i, status=Status.SUCCESS if ok else Status.PRUNED,
                                trajectory=t if ok else None, warm_source=t if ok else None)

    outcomes = [done(4), done(0), done(1), done(3, ok=False), done(2)]  # (in the order they finished)
    assert warm_starts(outcomes, 1) == []  # the first wave has none
    assert [float(t.q[0, 0]) for t in warm_starts(outcomes, 5)] == [0.0, 1.0]
    # the waves 0-1 and 2-5, by index whatever order they finished in; 3 was pruned (no motion)
    assert [float(t.q[0, 0]) for t in warm_starts(outcomes, 6)] == [0.0, 1.0, 2.0, 4.0]
