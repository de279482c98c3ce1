"""The paper's comparison motion: lift to a safe height, move over the place bin, lower; stop-and-go.

Two timings of the same via points: at UR's default speeds (movel 0.25 m/s, 1.2 m/s^2 for the vertical
moves, movej 1.05 rad/s, 1.4 rad/s^2 for the transfer), as the paper ran it, and at the robot's own joint
limits (each segment a synchronized rest-to-rest joint move at the limits), the fair comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gomp_ros.core.timeopt import bang_bang_time

MOVEL_V, MOVEL_A = 0.25, 1.2  # m/s, m/s^2
MOVEJ_V, MOVEJ_A = 1.05, 1.4  # rad/s, rad/s^2


def trapezoid_time(distance: float, v_max: float, a_max: float) -> float:
    """Rest-to-rest time (s) over ``distance`` with a trapezoidal profile."""
    d = abs(distance)
    if d <= v_max * v_max / a_max:
        return 2.0 * float(np.sqrt(d / a_max))
    return d / v_max + v_max / a_max


@dataclass(frozen=True)
class Baseline:
    """Via configurations and the two timings (s)."""

    q_lift: np.ndarray  # (n,) above the grasp at the safe height
    q_over: np.ndarray  # (n,) above the place pose at the safe height
    default_speed: float
    at_limits: float


def baseline_times(q_start: np.ndarray, q_lift: np.ndarray, q_over: np.ndarray, q_goal: np.ndarray,
                   lift: float, lower: float, v_max: np.ndarray, a_max: np.ndarray) -> Baseline:
    """Timings of start -> lift -> over -> goal; lift and lower are the vertical distances (m)."""
    default = (trapezoid_time(lift, MOVEL_V, MOVEL_A)
               + bang_bang_time(q_lift, q_over, np.full_like(v_max, MOVEJ_V), np.full_like(a_max, MOVEJ_A))
               + trapezoid_time(lower, MOVEL_V, MOVEL_A))
    limits = (bang_bang_time(q_start, q_lift, v_max, a_max) + bang_bang_time(q_lift, q_over, v_max, a_max)
              + bang_bang_time(q_over, q_goal, v_max, a_max))
    return Baseline(q_lift, q_over, float(default), float(limits))
