"""The robot as one value: built once per description (and TCP, gripper), carried to the planner, the check,
the markers and the workers.

``Robot`` holds the chain (``RobotModel``, from the description), its UR kinematics (the DH lengths of its own
geometry, refined on the exact chain when calibrated: ``ik.URKinematics``), the planner's spheres (fitted to
the description's meshes, or read from the bundled file or the cache: ``collision.arm_spheres``), the check's
meshes and the gripper. A new arm is one input: its description.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gomp_ros.core.collision import (
    ARM_LINKS,
    SphereModel,
    arm_spheres,
    collision_meshes,
    geometry_key,
    gripper_spheres,
)
from gomp_ros.core.description import DescriptionError, RobotDescription
from gomp_ros.core.geometry import FloatArray
from gomp_ros.core.ik import UR5, URKinematics, kinematics_for
from gomp_ros.core.params import UR_JOINTS
from gomp_ros.core.robot import RobotModel

if TYPE_CHECKING:
    from gomp_ros.core.arm import ArmModel
    from gomp_ros.core.config import PlannerConfig
    from gomp_ros.core.robotcheck import RobotGeometry


@dataclass(frozen=True, eq=False)
class Robot:
    """One arm with its gripper. model: the chain (one pinocchio Data: this process's planning thread; another
    thread takes ``new_model``); kinematics: its IK; spheres: the planner's spheres (arm, then gripper) on
    ``arm``; spheres_from: where the arm's came from (stored, cached, fitted in so many s); build_time: s."""

    description: RobotDescription
    prefix: str
    joint_names: tuple[str, ...]
    tcp_offset: FloatArray
    gripper_boxes: FloatArray
    model: RobotModel
    kinematics: URKinematics
    arm: ArmModel
    spheres_from: str
    build_time: float

    @property
    def spheres(self) -> SphereModel:
        return self.arm.spheres

    @property
    def scale(self) -> float:
        """The arm's size against the UR5's, |a2| + |a3| over the UR5's (lengths the planner was tuned with on
        the UR5 that are about the arm's own workspace scale with it)."""
        p = self.kinematics.params
        return (abs(p.a2) + abs(p.a3)) / (abs(UR5.a2) + abs(UR5.a3))

    def new_model(self) -> RobotModel:
        """Another model of the same chain (for another thread)."""
        return RobotModel(joint_names=self.joint_names, tcp_offset=self.tcp_offset, description=self.description,
                          prefix=self.prefix)

    @functools.cached_property
    def geometry(self) -> RobotGeometry:
        """The robot's own geometry for the exact check (the description's meshes, the gripper's boxes)."""
        from gomp_ros.core.robotcheck import RobotGeometry

        return RobotGeometry(self.description, self.gripper_boxes, prefix=self.prefix)


@dataclass(frozen=True, eq=False)
class Prepared:
    """What a description gives before the planner's compiled parts are needed (the node builds this much to
    accept a description): its model, kinematics, arm spheres (fitted and cached if new) and a summary."""

    model: RobotModel
    kinematics: URKinematics
    arm_spheres: SphereModel
    spheres_from: str
    summary: str


def prepare(description: RobotDescription, joint_names: tuple[str, ...] = UR_JOINTS, prefix: str = "",
            tcp_offset: FloatArray = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0)) -> Prepared:
    """A description made ready to plan with; DescriptionError saying what is wrong when it is not a six-joint
    UR-like arm with collision meshes for every link (shoulder to wrist 3), a ``base_link`` and a ``tool0``."""
    t0 = time.monotonic()
    where = description.origin or "the description"
    try:
        model = RobotModel(joint_names=joint_names, tcp_offset=tcp_offset, description=description, prefix=prefix)
    except DescriptionError:
        raise  # (it names the description)
    except ValueError as exc:  # missing joints or frames, a joint that is not revolute
        raise DescriptionError(f"{where}: {exc}") from exc
    try:
        kinematics = kinematics_for(model)
    except ValueError as exc:  # a chain that is no UR arm's
        raise DescriptionError(f"{where}: {exc}") from exc
    collision_meshes(description, ARM_LINKS, prefix)  # every link's meshes load (the check needs them)
    spheres, spheres_from = arm_spheres(description, prefix)
    _sample_meshes(description, prefix)
    p = kinematics.params
    chain = "calibrated (solved on its DH model, refined on its chain)" if kinematics.calibrated else "nominal"
    summary = (f"{where}: DH d1 {p.d1:.4f} a2 {p.a2:.4f} a3 {p.a3:.4f} d4 {p.d4:.4f} d5 {p.d5:.4f} "
               f"d6 {p.d6:.4f} m, {chain}; {spheres.n_balls} arm spheres ({spheres_from}); "
               f"prepared in {time.monotonic() - t0:.2f} s")
    return Prepared(model, kinematics, spheres, spheres_from, summary)


@functools.lru_cache(maxsize=8)
def _sample_meshes(description: RobotDescription, prefix: str) -> None:
    """The check's surface samples of every link, kept on disk (``robotcheck``): a new arm's are made here, once,
    not by each worker at its first check, within a request's budget."""
    from gomp_ros.core.robotcheck import surface_groups

    for mesh in collision_meshes(description, ARM_LINKS, prefix):
        surface_groups(mesh.triangles, geometry_key([mesh]))


def build_robot(description: RobotDescription, joint_names: tuple[str, ...] = UR_JOINTS, prefix: str = "",
                tcp_offset: FloatArray = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0),
                gripper_boxes: FloatArray = ()) -> Robot:
    """The robot of a description (``prepare``) with its gripper and the planner's sphere rows."""
    from gomp_ros.core.arm import ArmModel  # (compiled kernels: only where the robot plans)

    t0 = time.monotonic()
    tcp = np.asarray(tcp_offset, dtype=float).copy()
    boxes = np.asarray(gripper_boxes, dtype=float).reshape(-1, 6).copy()
    ready = prepare(description, joint_names, prefix, tcp)
    grip = gripper_spheres(boxes, ready.arm_spheres.delta)
    arm = ArmModel(ready.model, ready.arm_spheres if grip is None else ready.arm_spheres + grip)
    for a in (tcp, boxes):
        a.setflags(write=False)
    return Robot(description, prefix, tuple(joint_names), tcp, boxes, ready.model, ready.kinematics, arm,
                 ready.spheres_from, time.monotonic() - t0)


@functools.lru_cache(maxsize=4)
def _robot(description: RobotDescription, joint_names: tuple[str, ...], prefix: str, tcp_offset: bytes,
           gripper_boxes: bytes) -> Robot:
    return build_robot(description, joint_names, prefix, np.frombuffer(tcp_offset),
                       np.frombuffer(gripper_boxes).reshape(-1, 6))


def robot_for(cfg: PlannerConfig) -> Robot:
    """The robot a configuration plans for, built once per process for each (description, joints, prefix,
    TCP, gripper); DescriptionError when the configuration has no description yet (``topic`` before one
    arrived) or it is refused."""
    if cfg.description is None:
        raise DescriptionError("no robot description yet (robot.description_source is 'topic' and nothing "
                               "has arrived on /robot_description)")
    return _robot(cfg.description, tuple(cfg.joint_names), cfg.tf_prefix,
                  np.asarray(cfg.tcp_offset, dtype=float).tobytes(),
                  np.asarray(cfg.gripper_boxes, dtype=float).tobytes())
