"""Lower bounds on a candidate's whole pick over its pick set: its approach (from the robot's state down to the grasp,
``core.approach``) and its approach and transport together, wherever the transport's search puts the grasp's
rotation and IK branch (branch and bound's tests with an approach: ``planner``).

Both work on ``setbound``'s boxes over the pick set's sampled rotations: the pre-grasps' (the members backed off
along their approach axes) and the grasps'. Members without an IK solution at the pre-grasp have no approach (its
descent starts there), and those without one at the grasp no transport: where the set leaves the arm's reach, its
boxes end there (``setbound.boxes_of``' gaps). For each IK branch and interval between two samples, the approach
takes at least the bang-bang time from the start state to the pre-grasps' box and the descent's least from it
(``_approach_times``); the transport from a grasp of that interval at least the bang-bang time from its grasp box to
the place set's boxes; at one rotation both hold, so the whole pick takes at least the least over the intervals of
the two added (``pick_bounds``), more than the two sets' bounds added when their least lie at different rotations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gomp_ros.core.approach import descent_least
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.setbound import (
    SLACK,
    SetBoxes,
    added_time,
    box_layout,
    boxes_of,
    least_time,
    member_poses,
    set_angles,
)
from gomp_ros.core.timeopt import bang_bang_times


@dataclass
class PickBounds:
    """The bounds over a candidate's pick set (``pick_bounds``), s: no approach to it beats ``approach``; no transport
    from it to the place set beats ``transport(...)``, no approach and transport together beat ``total(...)`` (each
    worked out when first asked for, as far as asked; None: the sets give no such bound)."""

    approach: float
    grasps: SetBoxes | None = None  # (the pick set's boxes, its members out of reach left out)
    first: np.ndarray | None = None  # (per grasp box, the approach's bound at its interval)
    place: SetBoxes | None = None
    limits: tuple[np.ndarray, np.ndarray] | None = None  # (v_max, a_max)
    _known: dict[str, tuple[float, bool]] = field(default_factory=dict)  # (figure, exact) by name

    @property
    def boxed(self) -> bool:
        """Whether both sets have boxes (``transport`` and ``total`` can be worked out)."""
        return self.grasps is not None and self.place is not None and self.first is not None

    def transport(self, within: float = -math.inf) -> float | None:
        """s no transport from the pick set to the place set beats (``setbound.least_time``), or some time no greater
        than ``within`` once one reaches that."""
        return self._figure("transport", within)

    def total(self, within: float = -math.inf) -> float | None:
        """s no approach and transport together beat, rotation by rotation over the pick set (the least over the
        grasp boxes of the approach's bound at the box's interval plus the transport's from the box to the place
        set, ``setbound.added_time``), or some total no greater than ``within`` once one reaches that."""
        return self._figure("total", within)

    def _figure(self, name: str, within: float) -> float | None:
        if not self.boxed or self.limits is None:
            return None
        known = self._known.get(name)
        if known is None or not (known[1] or known[0] <= within):
            if name == "total":
                value = added_time(self.grasps, self.first, self.place, *self.limits, within)
            else:
                value = least_time(self.grasps, self.place, *self.limits, within)
            known = self._known[name] = (value, value > within)  # (above ``within``: the search did not stop)
        return known[0] if math.isfinite(known[0]) else None


def pick_bounds(ctx: PlannerContext, grasps: PoseSet, goal: PoseSet | None, start: np.ndarray) -> PickBounds:
    """The bounds over the pick set ``grasps`` of an approach from ``start`` (n,) and, with the place set ``goal``, of
    the transport to ``goal`` and of the two together. The approach: the least bang-bang time from ``start`` to
    the set's pre-grasp boxes (every branch) plus ``descent_least``, or the descent alone where the pre-grasps give
    no boxes; or, when more, the least over the boxes of each branch and interval of that time plus the descent's
    own there (``_approach_times``). The transport: from the set's grasp boxes to the place set's. The whole pick:
    the least over the intervals of the approach's there and the transport's from the interval's grasp boxes (any
    branch) to the place set's boxes."""
    from gomp_ros.core.endpoints import place_boxes

    cfg = ctx.cfg
    ik = ctx.robot.kinematics.ik_branches_many
    down = descent_least(ctx)
    angles, closed = set_angles(grasps)
    back = np.eye(4)
    back[2, 3] = -cfg.approach_distance
    members = member_poses(grasps, angles)
    q_pre, ok_pre = ik(members @ back @ ctx.tcp_to_tool0)
    pre = boxes_of(q_pre, ok_pre, closed, gaps=True)
    if pre is None:
        return PickBounds(down)
    c = np.asarray(start, float)[None]
    h = np.full_like(c, SLACK)
    loose = least_time(SetBoxes(c, h, c, h, np.arange(2)), pre, cfg.v_max, cfg.a_max, -math.inf) + down
    q_grasp, ok_grasp = ik(members @ ctx.tcp_to_tool0)
    grasp = boxes_of(q_grasp, ok_grasp, closed, gaps=True)
    if grasp is None:
        return PickBounds(loose)
    pre_at, grasp_at = box_layout(ok_pre, closed), box_layout(ok_grasp, closed)  # (branch, interval)
    times = _approach_times(ctx, pre, pre_at, grasp, grasp_at, start, down)  # (interval,)
    if not np.isfinite(times).any():  # (no interval has both: no bound beyond the loose one is claimed)
        return PickBounds(loose)
    # each grasp box's approach: its interval's
    first = np.full(len(grasp.centre), np.inf)
    has = grasp_at >= 0
    first[grasp_at[has]] = np.broadcast_to(np.maximum(times, loose), grasp_at.shape)[has]
    return PickBounds(max(loose, float(times.min())), grasp, first,
                      place_boxes(ctx, goal) if goal is not None else None,
                      (np.asarray(cfg.v_max, dtype=float), np.asarray(cfg.a_max, dtype=float)))


def _approach_times(ctx: PlannerContext, pre: SetBoxes, pre_at: np.ndarray, grasp: SetBoxes, grasp_at: np.ndarray,
                    start: np.ndarray, down: float) -> np.ndarray:
    """(I,) per interval between two of the pick set's samples, the least over its IK branches of the bang-bang
    time from ``start`` (n,) to the pre-grasps' box (``pre``, laid out by ``pre_at`` (B, I), ``setbound.box_layout``)
    and the descent's least from it, ``down`` (Cartesian: ``descent_least``) or, when longer, the slowest joint's
    bang-bang time over the least distance from that box to a grasp box of the same interval, any branch
    (``grasp``, ``grasp_at``: the descent keeps the grasp's rotation; it is a rest-to-rest motion within the joint
    limits, ``approach.descent``); inf where the interval has no pre-grasp box or no grasp box to descend to."""
    cfg = ctx.cfg
    n = pre.centre.shape[1]

    def dense(boxes: SetBoxes, at: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The boxes by (branch, interval): centres, half widths (B, I, n), and where there is one (B, I)."""
        has = at >= 0
        centre, half = np.zeros((*at.shape, n)), np.zeros((*at.shape, n))
        centre[has], half[has] = boxes.centre[at[has]], boxes.half[at[has]]
        return centre, half, has

    def least(a: np.ndarray, ha: np.ndarray, b: np.ndarray, hb: np.ndarray) -> np.ndarray:
        """The slowest joint's bang-bang time over the least distance (modulo 2 pi) between boxes, broadcast."""
        d = np.maximum(np.abs(np.remainder(b - a + math.pi, 2 * math.pi) - math.pi) - ha - hb, 0.0)
        return bang_bang_times(np.zeros_like(d), d, cfg.v_max, cfg.a_max)

    pc, ph, p_has = dense(pre, pre_at)
    gc, gh, g_has = dense(grasp, grasp_at)
    to_pre = np.where(p_has, least(np.asarray(start, float), SLACK, pc, ph), np.inf)  # (branch, interval)
    # (pre-grasp branch, grasp branch, interval): from each pre-grasp box to the nearest grasp box of its interval
    descend = np.where(g_has[None], least(pc[:, None], ph[:, None], gc[None], gh[None]), np.inf).min(axis=1)
    return (to_pre + np.maximum(descend, down)).min(axis=0)
