"""Statuses, errors and result dataclasses of the core (no ROS types)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class Status(IntEnum):
    """Per-candidate status; the values are those of ``gomp_interfaces/msg/CandidateResult``."""

    SUCCESS = 0
    IK_FAILED = 1
    START_IN_COLLISION = 2
    INFEASIBLE = 3
    TIMED_OUT = 4
    PRUNED = 5
    INVALID_INPUT = 6
    CHECK_FAILED = 7
    GOAL_IK_FAILED = 8
    WORKER_FAILED = 9


class PlanningError(Exception):
    """Base of the core's errors; each maps to a status at the boundary."""

    status: Status = Status.INFEASIBLE


class InvalidInput(PlanningError):
    status = Status.INVALID_INPUT


# why a motion that could have been the answer is not one: it was not checked with the robot's geometry in time
LATE_CHECK = "the time budget ran out before the check of the robot's geometry"
# how a success whose motion was not checked yet says so (slower than another: checked only if it could be the answer)
NOT_CHECKED = "not checked yet"
TIE = 1e-6  # s: a motion this much faster than another is one that beats it, one as fast is not


def to_beat(motion: float, holder: int, index: int) -> float:
    """s, what candidate ``index`` must beat to win over candidate ``holder``'s ``motion`` s (of equal motions the
    lower index wins: a higher one must be TIE faster)."""
    return motion - TIE if holder < index else motion


# an outcome's stat (s): planned again against a fastest motion shorter than this (with an approach, a total), the
# candidate's outcome would be no faster (branch and bound stopped it: its bound over its pose sets, or the shortest
# horizon its search left open, ``timeopt.minimize_horizon``'s ``open_from``); absent when that is not known
DECIDED_BELOW = "decided_below"


@dataclass(frozen=True)
class Trajectory:
    """A trajectory on a uniform grid with piecewise-constant acceleration.

    q: (H+1, n) rad, v: (H+1, n) rad/s, t_step: s. Consecutive waypoints satisfy the trapezoidal rule
    q[i+1] = q[i] + (v[i] + v[i+1]) t_step / 2, so the controller's cubic interpolation reproduces it.
    """

    q: np.ndarray
    v: np.ndarray
    t_step: float

    @property
    def horizon(self) -> int:
        return self.q.shape[0] - 1

    @property
    def duration(self) -> float:
        return self.horizon * self.t_step

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.horizon + 1) * self.t_step

    @property
    def accelerations(self) -> np.ndarray:
        """(H, n) rad/s^2, constant over each segment."""
        return np.diff(self.v, axis=0) / self.t_step


@dataclass(frozen=True)
class CheckReport:
    """Outcome of the independent check of one trajectory."""

    ok: bool
    failures: tuple[str, ...] = ()
    max_velocity_ratio: float = 0.0  # max |v| / v_max as interpolated
    max_acceleration_ratio: float = 0.0  # max |a| / a_max as interpolated
    min_clearance: float = float("inf")  # m, over the checked points and obstacles
    start_position_error: float = 0.0  # m
    start_angle_error: float = 0.0  # rad
    goal_position_error: float = 0.0
    goal_angle_error: float = 0.0
    robot_checked: bool = False  # the robot's own geometry was checked too (``robotcheck``)

    @property
    def message(self) -> str:
        return "; ".join(self.failures) if self.failures else "ok"


@dataclass(frozen=True)
class CandidateOutcome:
    """Result of planning one candidate."""

    index: int
    status: Status
    message: str = ""
    trajectory: Trajectory | None = None
    planning_time: float = 0.0  # s
    grasp_rotation: float = 0.0  # rad about the grasp axis
    place_rotation: float = 0.0  # rad about the place approach axis
    grasp_pose: np.ndarray | None = None  # (4, 4) chosen TCP pose at the pick
    place_pose: np.ndarray | None = None  # (4, 4) chosen TCP pose at the place
    # the paper's baseline: lift/move/lower from the grasp and to the place pose as given (no rotation)
    baseline_duration: float = 0.0  # s, at UR default speed
    baseline_limits_duration: float = 0.0  # s, at the robot's limits
    baseline_own_ends_duration: float = 0.0  # s, at the limits from the trajectory's own end configurations
    lower_bound: float = 0.0  # s, bang-bang bound for the trajectory's own endpoints
    horizons: tuple[tuple[int, bool], ...] = ()  # (H, feasible) in the order tried
    history: tuple[Trajectory, ...] = ()  # feasible trajectories found, longest first (for plots: plan_candidate
    # keeps them when asked, ``keep_history``)
    check: CheckReport | None = None
    stats: dict[str, float] = field(default_factory=dict)
    # the search's motion before anything depended on the other candidates (``waves.warm_starts``)
    warm_source: Trajectory | None = None
    # the approach when the request asks for it (``core.approach``): from the start state to the pre-grasp, the
    # descent from ``approach_descent`` s on, ending at the trajectory's first point
    approach: Trajectory | None = None
    approach_descent: float = 0.0  # s
    approach_lower_bound: float = 0.0  # s, the bang-bang bound of its motion to the pre-grasp
    approach_planning_time: float = 0.0  # s (part of planning_time)

    @property
    def duration(self) -> float:
        return self.trajectory.duration if self.trajectory is not None else 0.0

    @property
    def approach_duration(self) -> float:
        return self.approach.duration if self.approach is not None else 0.0

    @property
    def total(self) -> float:
        """s, the approach (when there is one) and the transport: what the request's answer minimizes."""
        return self.approach_duration + self.duration

    @property
    def ok(self) -> bool:
        return self.status == Status.SUCCESS

    @property
    def robot_checked(self) -> bool:
        """Its motion passed the check with the robot's own geometry too (``robotcheck``)."""
        return self.check is not None and self.check.robot_checked

    def answer_order(self) -> tuple[int, int]:
        """Sort key of the successes as a request's answer: the fastest (approach and transport), of equal ones
        (within TIE: durations are whole controller steps, their sums' round-off is far below it) the lower index,
        whether it is checked with the robot's geometry yet or not (which one is depends on the order candidates
        finish: the pool checks the one this puts first before it answers)."""
        return round(self.total / TIE), self.index


@dataclass(frozen=True)
class PlanOutcome:
    """Result of one request over all its candidates."""

    success: bool
    message: str
    chosen: int  # candidate index, -1 when none
    candidates: tuple[CandidateOutcome, ...]
    planning_time: float  # s

    @property
    def best(self) -> CandidateOutcome | None:
        return self.candidates[self.chosen] if self.chosen >= 0 else None
