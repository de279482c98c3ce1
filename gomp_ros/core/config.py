"""Typed planner configuration built from the validated parameters (see ``params.py``)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gomp_ros.core.description import DescriptionError, RobotDescription, from_source
from gomp_ros.core.params import ParameterError, validate


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the core needs; arrays are read-only copies.

    Units: metres, radians, seconds. Poses are [x y z qx qy qz qw].
    """

    joint_names: tuple[str, ...]
    tf_prefix: str
    tcp_offset: np.ndarray  # (7,)
    v_max: np.ndarray  # (n,) rad/s
    a_max: np.ndarray  # (n,) rad/s^2
    t_step: float
    grasp_rotation_limit: float
    place_rotation_limit: float
    object_extent: float
    time_budget: float
    workers: int
    clearance: float
    gripper_half_width: float
    finger_length: float
    max_depth_age: float
    start_tolerance: float
    qp_solver: str
    camera_pose: np.ndarray  # (7,)
    camera_frame: str
    base_frame: str
    place_pose: np.ndarray  # (7,)
    boxes: np.ndarray  # (K, 6) centre xyz, size xyz
    gripper_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # (G, 6) in the TCP frame
    robot_clearance: float = 0.005  # m, kept by the arm's links and the gripper's body
    approach_distance: float = 0.10  # m, the pre-grasp back along the approach axis
    approach_speed: float = 0.25  # m/s, the descent's TCP speed at most
    max_joint_state_age: float = 0.5  # s, the oldest /joint_states an approach starts from
    description_source: str = "bundled"  # robot.description_source
    #: the robot; None while ``topic`` has not delivered one (the node refuses requests until it has)
    description: RobotDescription | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> PlannerConfig:
        """Validate ``values`` (dotted parameter names; defaults filled in) and build the config."""
        p = validate(values)

        def arr(name: str) -> np.ndarray:
            a = np.array(p[name], dtype=float)
            a.setflags(write=False)
            return a

        boxes = np.array(p["obstacles.boxes"], dtype=float).reshape(-1, 6)
        boxes.setflags(write=False)
        gripper = np.array(p["robot.gripper_boxes"], dtype=float).reshape(-1, 6)
        gripper.setflags(write=False)
        try:
            description = from_source(p["robot.description_source"], p["robot.description_file"])
        except DescriptionError as exc:
            raise ParameterError(f"robot.description_file: {exc}") from exc
        return cls(
            joint_names=tuple(p["robot.joint_names"]),
            tf_prefix=p["robot.tf_prefix"],
            tcp_offset=arr("robot.tcp_offset"),
            v_max=arr("robot.velocity_limits"),
            a_max=arr("robot.acceleration_limits"),
            t_step=p["planner.t_step"],
            grasp_rotation_limit=p["planner.grasp_rotation_limit"],
            place_rotation_limit=p["planner.place_rotation_limit"],
            object_extent=p["planner.object_extent"],
            time_budget=p["planner.time_budget"],
            workers=p["planner.workers"],
            clearance=p["planner.clearance"],
            gripper_half_width=p["planner.gripper_half_width"],
            finger_length=p["planner.finger_length"],
            max_depth_age=p["planner.max_depth_age"],
            start_tolerance=p["planner.start_tolerance"],
            qp_solver=p["planner.qp_solver"],
            camera_pose=arr("camera.pose_in_base"),
            camera_frame=p["camera.frame_id"],
            base_frame=p["robot.base_frame"],
            place_pose=arr("place.pose"),
            boxes=boxes,
            gripper_boxes=gripper,
            robot_clearance=p["planner.robot_clearance"],
            approach_distance=p["planner.approach_distance"],
            approach_speed=p["planner.approach_speed"],
            max_joint_state_age=p["planner.max_joint_state_age"],
            description_source=p["robot.description_source"],
            description=description,
            extra=dict(p),
        )

    @property
    def n_workers(self) -> int:
        """Worker processes to start: ``workers``, or one per CPU core when 0."""
        return self.workers if self.workers > 0 else max(1, os.cpu_count() or 1)

    @property
    def prefixed_joint_names(self) -> list[str]:
        return [self.tf_prefix + n for n in self.joint_names]
