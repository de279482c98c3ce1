"""What a worker process plans with: the configuration and the robot (``PlannerContext``), and the caches its
candidates share (the request's envelope of the map, the place pose's IK branches). Imports no ROS."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gomp_ros.core.arm import ArmModel
from gomp_ros.core.assembly import Robot, robot_for
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.geometry import invert_transform
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.obstacles import Envelope, scene_envelope
from gomp_ros.core.robot import RobotModel
from gomp_ros.core.robotcheck import RobotGeometry
from gomp_ros.core.sqp import object_points


@dataclass(frozen=True)
class PlannerContext:
    """Per-process state: the configuration and the robot it plans for (``assembly.Robot``: the chain, its
    kinematics, its spheres and meshes, built once per worker and description)."""

    cfg: PlannerConfig
    robot: Robot
    cache: dict = field(default_factory=dict, compare=False)

    @classmethod
    def create(cls, cfg: PlannerConfig) -> PlannerContext:
        """A context for ``cfg``; the robot (seconds to build the first time) is shared with earlier contexts of
        the same description, TCP and gripper (a parameter change costs ~1 ms). DescriptionError when ``cfg``
        has no robot description (yet) or it is refused."""
        return cls(cfg, robot_for(cfg))

    @property
    def model(self) -> RobotModel:
        return self.robot.model

    @property
    def arm(self) -> ArmModel:
        return self.robot.arm

    @property
    def gripper_points(self) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Collision points of the gripper: TCP, fingertips, finger roots, flange."""
        w, length = self.cfg.gripper_half_width, self.cfg.finger_length
        return (("tcp", (0.0, 0.0, 0.0)), ("tcp", (w, 0.0, 0.0)), ("tcp", (-w, 0.0, 0.0)),
                ("tcp", (w, 0.0, -length)), ("tcp", (-w, 0.0, -length)), ("tool0", (0.0, 0.0, 0.0)))

    def points_holding(self, tcp_at_pick: np.ndarray, extent: float | None = None,
                       footprint: tuple[tuple[float, ...], ...] = ()
                       ) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Gripper points plus the held object's bottom, ``extent`` (default ``object_extent``) m below
        the TCP at ``tcp_at_pick`` (4, 4), and its corners (``sqp.object_points``)."""
        e = self.cfg.object_extent if extent is None else extent
        return object_points(self.gripper_points, e, tcp_at_pick, footprint)

    @property
    def geometry(self) -> RobotGeometry:
        """The robot's own geometry for the exact check (the description's meshes, the gripper's boxes)."""
        return self.robot.geometry

    @cached_property
    def tcp_to_tool0(self) -> np.ndarray:
        """(4, 4) the tool0 pose of a TCP pose t is t @ this (the TCP offset's inverse)."""
        return invert_transform(self.model.tcp_offset)

    @property
    def q_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.q_min, self.model.q_max


def envelope(ctx: PlannerContext, raw: HeightMap) -> Envelope:
    """The scene's envelope, computed once per raw map (every candidate of a request shares it)."""
    env = ctx.cache.get("envelope")
    reach = ctx.arm.fine_reach(ctx.cfg.robot_clearance)
    if env is None or env.raw is not raw or env.clearance != ctx.cfg.clearance or env.sphere_reach != reach:
        env = ctx.cache["envelope"] = scene_envelope(raw, ctx.cfg.clearance, reach)
    return env
