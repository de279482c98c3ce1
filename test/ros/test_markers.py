"""RViz markers of a plan (gomp_ros.ros.markers): the robot's spheres at the chosen pick and place."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from visualization_msgs.msg import Marker

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES
from gomp_ros.core.results import CandidateOutcome, PlanOutcome, Status, Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.ros.markers import plan_markers

Q_PICK = np.array([-0.3, -1.2, 1.5, -1.87, -1.57, 0.2])
Q_PLACE = np.array([1.1, -1.4, 1.2, -1.37, -1.57, 0.5])
PARAMS = {"camera.pose_in_base": [0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0],
          "place.pose": [0.1, 0.55, 0.3, 1.0, 0.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def cfg() -> PlannerConfig:
    return PlannerConfig.from_params(PARAMS)


@pytest.fixture(scope="module")
def model(cfg: PlannerConfig) -> RobotModel:
    return RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset)


def outcome(model: RobotModel) -> PlanOutcome:
    q = np.linspace(Q_PICK, Q_PLACE, 11)
    traj = Trajectory(q=q, v=np.zeros_like(q), t_step=0.008)
    best = CandidateOutcome(index=0, status=Status.SUCCESS, trajectory=traj, grasp_pose=model.fk(Q_PICK),
                            place_pose=model.fk(Q_PLACE))
    return PlanOutcome(True, "ok", 0, (best,), 0.1)


def by_ns(markers: list[Marker], ns: str) -> list[Marker]:
    return sorted((m for m in markers if m.ns == ns), key=lambda m: m.id)


def test_the_robots_spheres_at_the_chosen_pick_and_place(cfg: PlannerConfig, model: RobotModel) -> None:
    from gomp_ros.core.collision import robot_spheres

    spheres = robot_spheres(np.array(DEFAULT_GRIPPER_BOXES))
    markers = plan_markers(outcome(model), cfg, model).markers
    points = list(zip(spheres.frames, (tuple(c) for c in spheres.centres), strict=True))
    for ns, q in (("robot_pick", Q_PICK), ("robot_place", Q_PLACE)):
        got = by_ns(markers, ns)
        assert len(got) == spheres.n_balls
        expect = model.point_positions(q[None], points)[0]
        for m, centre, radius in zip(got, expect, spheres.radii, strict=True):
            assert m.type == Marker.SPHERE and m.action == Marker.ADD
            p = m.pose.position
            assert (p.x, p.y, p.z) == pytest.approx(tuple(centre), abs=1e-9)
            assert m.scale.x == m.scale.y == m.scale.z == pytest.approx(2 * radius)
            assert 0.0 < m.color.a < 1.0  # translucent: the arm shows through
    # the gripper's balls are where its box is: around the TCP at the pick, 5-15 cm behind it
    tcp = model.fk(Q_PICK)
    grip = [m for m, label in zip(by_ns(markers, "robot_pick"), spheres.labels, strict=True) if label == "gripper"]
    assert grip
    for m in grip:
        local = tcp[:3, :3].T @ (np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]) - tcp[:3, 3])
        assert -0.15 <= local[2] <= -0.05


def test_no_robot_spheres_without_a_chosen_trajectory(cfg: PlannerConfig, model: RobotModel) -> None:
    failed = PlanOutcome(False, "none", -1, (CandidateOutcome(index=0, status=Status.INFEASIBLE),), 0.1)
    markers = plan_markers(failed, cfg, model).markers
    assert not [m for m in markers if m.ns.startswith("robot_")]


def test_an_approach_shows_its_tcp_path_and_the_robot_at_its_start(cfg: PlannerConfig, model: RobotModel) -> None:
    plain = plan_markers(outcome(model), cfg, model).markers
    assert not by_ns(plain, "approach_path") and not by_ns(plain, "robot_start")
    q_start = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    q = np.linspace(q_start, Q_PICK, 7)
    base = outcome(model)
    best = dataclasses.replace(base.best, approach=Trajectory(q=q, v=np.zeros_like(q), t_step=0.008))
    markers = plan_markers(dataclasses.replace(base, candidates=(best,)), cfg, model).markers
    (line,) = by_ns(markers, "approach_path")
    assert line.type == Marker.LINE_STRIP and len(line.points) == len(q)
    end = model.fk(Q_PICK)[:3, 3]
    assert (line.points[-1].x, line.points[-1].y, line.points[-1].z) == pytest.approx(tuple(end), abs=1e-9)
    assert len(by_ns(markers, "robot_start")) == len(by_ns(markers, "robot_pick")) > 0
