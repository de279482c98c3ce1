"""RViz markers of a plan: every candidate coloured by status, the chosen grasp, the TCP path."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from gomp_ros.config import PlannerConfig
from gomp_ros.geometry import matrix_to_quat
from gomp_ros.results import PlanOutcome, Status
from gomp_ros.robot import RobotModel

COLOURS = {
    Status.SUCCESS: (0.1, 0.8, 0.2),
    Status.TIMED_OUT: (0.9, 0.7, 0.1),
    Status.PRUNED: (0.5, 0.5, 0.5),
}
FAILED = (0.9, 0.15, 0.1)
CHOSEN = (0.1, 0.4, 1.0)


def _pose(t: np.ndarray) -> Pose:
    q = matrix_to_quat(t[:3, :3])
    return Pose(position=Point(x=float(t[0, 3]), y=float(t[1, 3]), z=float(t[2, 3])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def plan_markers(outcome: PlanOutcome, cfg: PlannerConfig, model: RobotModel,
                 grasps: list[np.ndarray | None] | None = None) -> MarkerArray:
    """Markers in the base frame: arrows along each candidate's approach axis (at its planned start when it
    has one), a bigger arrow at the chosen grasp, and the chosen trajectory's TCP path as a line strip."""
    header = Header(frame_id=cfg.base_frame)
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    life = Duration(sec=0)
    for c in outcome.candidates:
        t = c.grasp_pose if c.grasp_pose is not None else (grasps[c.index] if grasps else None)
        if t is None:
            continue
        m = Marker(header=header, ns="candidates", id=int(c.index), type=Marker.ARROW, action=Marker.ADD,
                   lifetime=life)
        start = t[:3, 3] - 0.08 * t[:3, 2]
        m.points = [Point(x=float(start[0]), y=float(start[1]), z=float(start[2])),
                    Point(x=float(t[0, 3]), y=float(t[1, 3]), z=float(t[2, 3]))]
        m.scale = Vector3(x=0.006, y=0.012, z=0.015)
        m.color = _colour(COLOURS.get(c.status, FAILED), 0.8)
        markers.append(m)
    best = outcome.best
    if best is not None and best.trajectory is not None:
        g = Marker(header=header, ns="chosen", id=0, type=Marker.ARROW, action=Marker.ADD, lifetime=life)
        g.pose = _pose(best.grasp_pose)  # an ARROW with a pose points along its x: the grasp axis
        g.scale = Vector3(x=0.1, y=0.015, z=0.015)
        g.color = _colour(CHOSEN)
        markers.append(g)
        path = model.point_positions(best.trajectory.q, [("tcp", (0.0, 0.0, 0.0))])[:, 0]
        line = Marker(header=header, ns="tcp_path", id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
                      lifetime=life)
        line.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in path]
        line.scale = Vector3(x=0.004, y=0.0, z=0.0)
        line.color = _colour(CHOSEN, 0.9)
        markers.append(line)
    return MarkerArray(markers=markers)
