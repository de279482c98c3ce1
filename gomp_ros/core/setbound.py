"""A lower bound on every motion a candidate could have: branch and bound's test for leaving it unplanned.

A candidate's motion starts at rest at a configuration whose TCP is on its pick set (the grasp turned about
its grasp axis within the limit, any IK branch) and ends at rest at one on the place set, each joint within
its velocity and acceleration limits: it takes at least the bang-bang time of the two configurations, so no
motion of the candidate is faster than the least bang-bang time over the two sets. When that exceeds the
fastest motion another candidate already has, the candidate cannot be the answer and is not planned
(``Status.PRUNED``).

The sets are continua: each is sampled densely in its angle (``SPACING``) and each IK branch's joint values
between two neighbouring samples are bounded by the interval between them, widened by the larger of the
changes of that interval's step to its neighbours' steps (eight times the chord's own curvature allowance
for joint values smooth at the samples' scale; where they are not, near a singular wrist or shoulder, the
steps change fast and the widening grows with them) and by ``SLACK`` (the end points' tolerances on their
sets). A branch that exists at some samples of a set and not at others ends where it meets its other elbow
(the set leaves the arm's reach; ``setbound_kernels.branch_boxes``); a sample where no branch exists gives no
bound (such a candidate is always planned) unless the set's members without IK cannot be part of any motion
(``boxes_of``' gaps: the whole pick's bounds, ``pickbound``). Joint limits and collisions are left out: they could
only raise the bound. Distances are taken modulo 2 pi, which can only lower it.

The test compares boxes (an interval per joint): first groups of ``GROUP`` neighbouring intervals of a
branch (their hull), then, only for a pair of groups that could beat the bound, their intervals
(``setbound_kernels.set_pair_bound``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gomp_ros.core.posesets import PoseSet

SPACING = 0.025  # rad, the largest angle between two samples of a set
SLACK = 0.005  # rad, added to every joint interval (the end points' tolerances on their sets)
GROUP = 8  # neighbouring intervals of a branch whose hull is tested first


@dataclass(frozen=True)
class SetBoxes:
    """Joint intervals that hold every configuration of a pose set: fine boxes (K, n) by centre and half
    width, in groups of neighbours whose hulls are the coarse boxes (G, n); group g's fine boxes are
    ``starts[g]:starts[g + 1]``."""

    centre: np.ndarray
    half: np.ndarray
    group_centre: np.ndarray
    group_half: np.ndarray
    starts: np.ndarray


def set_angles(pset: PoseSet) -> tuple[np.ndarray, bool]:
    """The sampled angles of a set (rad) and whether they close a circle (an unlimited set)."""
    if pset.limit <= 0:
        return np.zeros(1), False
    if pset.unlimited:
        n = math.ceil(2 * math.pi / SPACING)
        return np.linspace(-math.pi, math.pi, n, endpoint=False), True
    n = math.ceil(2 * pset.limit / SPACING) + 1
    return np.linspace(-pset.limit, pset.limit, n), False


def member_poses(pset: PoseSet, angles: np.ndarray) -> np.ndarray:
    """(N, 4, 4) the set's members at ``angles`` (rad): ``PoseSet.member`` for many."""
    c, s = np.cos(angles), np.sin(angles)
    i, j = [(1, 2), (2, 0), (0, 1)][pset.axis]
    turn = np.zeros((len(angles), 3, 3))
    turn[:, pset.axis, pset.axis] = 1.0
    turn[:, i, i], turn[:, i, j], turn[:, j, i], turn[:, j, j] = c, -s, s, c
    out = np.zeros((len(angles), 4, 4))
    out[:, :3, :3] = pset.rotation @ turn
    out[:, :3, 3] = pset.position
    out[:, 3, 3] = 1.0
    return out


def set_boxes(ik_many, tool0_poses: np.ndarray, closed: bool) -> SetBoxes | None:
    """``SetBoxes`` of a set sampled at tool0 poses (N, 4, 4) (``set_angles``), ``ik_many`` the analytic IK
    (poses -> q (N, B, n), ok (N, B)): ``boxes_of`` its branches there."""
    return boxes_of(*ik_many(tool0_poses), closed)


def boxes_of(q: np.ndarray, ok: np.ndarray, closed: bool, gaps: bool = False) -> SetBoxes | None:
    """``SetBoxes`` of a set's IK branches q (N, B, n) where they exist (ok (N, B)) at its N sampled angles; None
    when there is no bound: no branch at some sample (the TCP leaves the workspace, or its wrist centre comes
    near the base axis) or a branch that ends without the other elbow's ending with it
    (``setbound_kernels.branch_boxes``). ``gaps``: samples with no branch at all are allowed, where every branch
    ends with its elbow's as anywhere else (the set leaves the arm's reach: for a set whose members without IK
    cannot be part of any motion, as the approach's pre-grasps); no branch anywhere is still None. The boxes are
    laid out as ``box_layout`` says."""
    from gomp_ros.core.setbound_kernels import branch_boxes  # (compiled kernels load with the planner, not this module)

    if not (ok.any() if gaps else ok.any(axis=1).all()) or (ok != ok[:, np.arange(ok.shape[1]) ^ 1]).any():
        return None
    n_s, n_b, n = q.shape
    if n_s == 1:
        c = np.ascontiguousarray(q[0, ok[0]])
        h = np.full_like(c, SLACK)
        return SetBoxes(c, h, c, h, np.arange(len(c) + 1))
    centre, half = np.empty((n_b * n_s, n)), np.empty((n_b * n_s, n))
    g_centre, g_half = np.empty((n_b * n_s, n)), np.empty((n_b * n_s, n))
    starts = np.empty(n_b * n_s + 1, dtype=np.int64)
    k, g = branch_boxes(np.ascontiguousarray(q), np.ascontiguousarray(ok), closed, SLACK, GROUP, centre, half,
                        g_centre, g_half, starts)
    return SetBoxes(centre[:k], half[:k], g_centre[:g], g_half[:g], starts[:g + 1])


def box_layout(ok: np.ndarray, closed: bool) -> np.ndarray:
    """(B, I) the index of each IK branch's box of each interval between neighbouring samples of a set in its
    ``boxes_of`` (ok (N, B): where the branches exist at the N samples; I intervals, one when N is 1), -1
    where there is none (neither end of the interval has that branch)."""
    n_s, n_b = ok.shape
    if n_s == 1:
        has = ok[0][:, None]
    else:
        n_i = n_s if closed else n_s - 1
        has = (ok[:n_i] | ok[(np.arange(n_i) + 1) % n_s]).T
    return np.where(has, np.cumsum(has.ravel()).reshape(has.shape) - 1, -1)


def least_time(start: SetBoxes, goal: SetBoxes, v_max: np.ndarray, a_max: np.ndarray, within: float) -> float:
    """The least bang-bang time (s) between the boxes of two sets, or some time no greater than ``within`` as
    soon as a pair of boxes reaches that (the search stops there)."""
    from gomp_ros.core.setbound_kernels import (
        set_pair_bound,  # (compiled kernels load with the planner, not this module)
    )

    return set_pair_bound(start.centre, start.half, start.group_centre, start.group_half, start.starts,
                          goal.centre, goal.half, goal.group_centre, goal.group_half, goal.starts,
                          np.asarray(v_max, dtype=float), np.asarray(a_max, dtype=float), float(within))


def added_time(start: SetBoxes, first: np.ndarray, goal: SetBoxes, v_max: np.ndarray, a_max: np.ndarray,
               within: float) -> float:
    """The least over the fine boxes of ``start`` (K of them) of ``first`` (K,) s (each box's own time before the
    motion: inf leaves it out) plus the least bang-bang time from the box to a box of ``goal``, or some time no
    greater than ``within`` once one reaches that."""
    from gomp_ros.core.setbound_kernels import added_set_bound  # (compiled kernels load with the planner)

    order = np.argsort(first, kind="stable")
    order = order[np.isfinite(first[order])]
    return added_set_bound(np.ascontiguousarray(start.centre[order]), np.ascontiguousarray(start.half[order]),
                           np.ascontiguousarray(first[order], dtype=float), goal.centre, goal.half,
                           goal.group_centre, goal.group_half, goal.starts, np.asarray(v_max, dtype=float),
                           np.asarray(a_max, dtype=float), float(within))
