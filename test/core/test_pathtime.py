"""Initial guesses timed to the limits (gomp_ros.core.pathtime): rest to rest through the vias, within every
joint's velocity and acceleration limits once the horizon is at least the path's duration, and as fast as the
slowest joint allows along a straight segment (its bang-bang time)."""

from __future__ import annotations

import numpy as np
import pytest

from gomp_ros.core.pathtime import TimedPath
from gomp_ros.core.sqp import LIMIT_MARGIN
from gomp_ros.core.timeopt import bang_bang_time, smooth_path

V_MAX = np.array([3.0, 3.0, 3.0, 3.0, 3.0, 3.0])
A_MAX = np.array([10.0, 10.0, 10.0, 10.0, 10.0, 10.0])
SLOW_V, SLOW_A = np.full(6, 1.05), np.full(6, 1.4)  # UR's movej defaults
Q0 = np.array([0.3, -1.6, 1.5, -1.5, -1.57, 0.2])
Q1 = np.array([-2.4, -1.2, 1.1, -1.9, -1.57, 1.0])
VIA_A = np.array([0.1, -1.9, 1.2, -1.3, -1.57, 0.3])
VIA_B = np.array([-2.2, -1.5, 0.9, -1.7, -1.57, 0.9])


def limits_used(q: np.ndarray, v: np.ndarray, dt: float, v_max: np.ndarray, a_max: np.ndarray) -> tuple[float, float]:
    """The largest share of the velocity and of the acceleration limit the waypoints use (accelerations as the
    velocity's change over a step)."""
    return float((np.abs(v) / v_max).max()), float((np.abs(np.diff(v, axis=0)) / dt / a_max).max())


@pytest.mark.parametrize("vias,v_max,a_max", [
    ([Q0, Q1], V_MAX, A_MAX),
    ([Q0, VIA_A, VIA_B, Q1], V_MAX, A_MAX),
    ([Q0, VIA_A, VIA_B, Q1], SLOW_V, SLOW_A),
])
def test_a_timed_path_stays_within_the_limits_at_its_duration_and_longer(vias, v_max, a_max) -> None:
    path = TimedPath(vias, v_max, a_max)
    dt = 0.008
    for stretch in (1.0, 1.3, 2.0):
        h = int(np.ceil(stretch * path.duration / dt))
        q, v = path.at(h, dt)
        assert np.array_equal(q[0], vias[0]) and np.array_equal(q[-1], vias[-1])
        assert not v[0].any() and not v[-1].any()  # rest to rest
        vel, acc = limits_used(q, v, dt, v_max, a_max)
        assert vel <= LIMIT_MARGIN * 1.01 / min(stretch, 1.0)
        assert acc <= 1.05  # (a sampled parametrization: a few per cent at its switching points)
        if stretch > 1.0:
            assert vel < 1.0 and acc < 1.0


def test_over_the_same_horizon_a_quintic_guess_uses_more_of_the_limits() -> None:
    """What the timed path replaces: the same vias with a quintic timing, over the same horizons."""
    vias = [Q0, VIA_A, VIA_B, Q1]
    path = TimedPath(vias, SLOW_V, SLOW_A)
    dt = 0.024
    for stretch in (1.0, 1.3, 2.0):
        h = int(np.ceil(stretch * path.duration / dt))
        quintic = max(limits_used(*smooth_path(vias, h, dt), dt, SLOW_V, SLOW_A))
        timed = max(limits_used(*path.at(h, dt), dt, SLOW_V, SLOW_A))
        assert timed < quintic
        assert quintic > 1.0 / stretch + 0.1  # (it needs more than its horizon's share of the limits)


def test_along_a_straight_segment_it_takes_the_slowest_joints_bang_bang_time() -> None:
    for v_max, a_max in ((V_MAX, A_MAX), (SLOW_V, SLOW_A)):
        path = TimedPath([Q0, Q1], v_max, a_max)
        bound = bang_bang_time(Q0, Q1, v_max * LIMIT_MARGIN, a_max * LIMIT_MARGIN)
        assert path.duration == pytest.approx(bound, rel=0.02)
        q, _ = path.at(50, 0.02)
        # the joints move in proportion along the segment
        moves = np.abs(Q1 - Q0) > 0
        s = (q - Q0)[:, moves] / (Q1 - Q0)[moves]
        assert np.allclose(s, s[:, :1], atol=1e-9)


def test_the_path_goes_through_its_vias() -> None:
    path = TimedPath([Q0, VIA_A, VIA_B, Q1], V_MAX, A_MAX)
    q, _ = path.at(400, 0.004)
    for via in (VIA_A, VIA_B):
        assert np.abs(q - via).max(axis=1).min() < 0.01


def test_a_path_that_does_not_move_stays() -> None:
    path = TimedPath([Q0, Q0 + 1e-9], V_MAX, A_MAX)
    assert path.duration == 0.0
    q, v = path.at(10, 0.01)
    assert np.allclose(q, Q0) and not v.any()
