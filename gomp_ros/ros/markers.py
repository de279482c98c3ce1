"""RViz markers of a plan: every candidate coloured by status, the chosen grasp, the TCP path, the robot's
spheres at the chosen pick and place; with an approach, its TCP path and the robot at its start."""

from __future__ import annotations

import functools

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from gomp_ros.core.collision import SphereModel, robot_spheres
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.description import RobotDescription
from gomp_ros.core.geometry import matrix_to_quat
from gomp_ros.core.results import PlanOutcome, Status
from gomp_ros.core.robot import RobotModel

ROBOT = (0.6, 0.6, 0.65)  # the robot's spheres

COLOURS = {
    Status.SUCCESS: (0.1, 0.8, 0.2),
    Status.TIMED_OUT: (0.9, 0.7, 0.1),
    Status.PRUNED: (0.5, 0.5, 0.5),
}
FAILED = (0.9, 0.15, 0.1)
CHOSEN = (0.1, 0.4, 1.0)
APPROACH = (0.0, 0.75, 0.85)  # the approach's TCP path


def _pose(t: np.ndarray) -> Pose:
    q = matrix_to_quat(t[:3, :3])
    return Pose(position=Point(x=float(t[0, 3]), y=float(t[1, 3]), z=float(t[2, 3])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


@functools.lru_cache(maxsize=4)
def _spheres(gripper_boxes: bytes, description: RobotDescription | None, prefix: str) -> SphereModel:
    return robot_spheres(np.frombuffer(gripper_boxes).reshape(-1, 6), description, prefix)


def sphere_markers(spheres: SphereModel, model: RobotModel, q: np.ndarray, header: Header, ns: str) -> list[Marker]:
    """The robot's coarse balls (the planner's model of its links and the gripper's body) at configuration q
    (n,), one translucent SPHERE each (forward kinematics per frame: no compiled kernels in the node)."""
    poses = {f: model.fk_frame(q, f) for f in dict.fromkeys(spheres.frames)}
    out = []
    for b, (frame, centre, radius) in enumerate(zip(spheres.frames, spheres.centres, spheres.radii, strict=True)):
        t = poses[frame]
        c = t[:3, :3] @ centre + t[:3, 3]
        m = Marker(header=header, ns=ns, id=b, type=Marker.SPHERE, action=Marker.ADD, lifetime=Duration(sec=0))
        m.pose = Pose(position=Point(x=float(c[0]), y=float(c[1]), z=float(c[2])), orientation=Quaternion(w=1.0))
        m.scale = Vector3(x=2 * float(radius), y=2 * float(radius), z=2 * float(radius))
        m.color = _colour(ROBOT, 0.35)
        out.append(m)
    return out


def _path(model: RobotModel, q: np.ndarray, header: Header, ns: str, rgb: tuple[float, float, float]) -> Marker:
    """The TCP's path through configurations q (K, n) as a LINE_STRIP."""
    path = model.point_positions(q, [("tcp", (0.0, 0.0, 0.0))])[:, 0]
    line = Marker(header=header, ns=ns, id=0, type=Marker.LINE_STRIP, action=Marker.ADD, lifetime=Duration(sec=0))
    line.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in path]
    line.scale = Vector3(x=0.004, y=0.0, z=0.0)
    line.color = _colour(rgb, 0.9)
    return line


def plan_markers(outcome: PlanOutcome, cfg: PlannerConfig, model: RobotModel,
                 grasps: list[np.ndarray | None] | None = None) -> MarkerArray:
    """Markers in the base frame: arrows along each candidate's approach axis (at its planned start when it
    has one), a bigger arrow at the chosen grasp, the chosen trajectory's TCP path as a line strip, and the
    robot's spheres at the chosen pick and place (``robot_pick``, ``robot_place``); with an approach, its TCP
    path (``approach_path``) and the robot's spheres at its start (``robot_start``)."""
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
        markers.append(_path(model, best.trajectory.q, header, "tcp_path", CHOSEN))
        spheres = _spheres(np.ascontiguousarray(cfg.gripper_boxes, dtype=float).tobytes(), model.description,
                           model.prefix)
        markers += sphere_markers(spheres, model, best.trajectory.q[0], header, "robot_pick")
        markers += sphere_markers(spheres, model, best.trajectory.q[-1], header, "robot_place")
        if best.approach is not None:
            markers.append(_path(model, best.approach.q, header, "approach_path", APPROACH))
            markers += sphere_markers(spheres, model, best.approach.q[0], header, "robot_start")
    return MarkerArray(markers=markers)
