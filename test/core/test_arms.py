"""Any UR arm from its own description: the UR3 and UR10 of example-robot-data and a UR5 calibrated as
``ur_calibration`` writes it (joint origins moved by millimetres and milliradians).

The kinematics' constants come from the description's joint origins; a calibrated chain is solved on its
nominal geometry and refined on the exact chain (checked here with pinocchio's own forward kinematics of the
description, not the planner's); the spheres are fitted once and cached; a description that is not a UR arm
is refused with what is wrong; each arm plans a cell sized for its reach, every motion valid by the cell's
ground truth with that arm's meshes and kinematics, the TCP at the grasp within 0.5 mm and 0.1 degrees.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin
import pytest

from gomp_ros.core import collision
from gomp_ros.core.assembly import prepare
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.context import PlannerContext
from gomp_ros.core.description import DescriptionError, RobotDescription, bundled, from_file, from_text
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.ik import UR3, UR5, UR10, kinematics_for, ur_params_of
from gomp_ros.core.params import UR_JOINTS, flatten
from gomp_ros.core.planner import plan_candidate
from gomp_ros.core.results import Status
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import generate, params_dict, scene_height_map
from gomp_ros.scenegen.arms import REACH, calibrated, for_reach, ur_urdf
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import takeable, verify
from gomp_ros.tools.bench_cells import grasps_received

TCP = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0)
CALIBRATION_SEED = 11
BUDGET = 20.0  # s: generous (a slower CI machine), the plans do not depend on it
TAKE = 3  # takeable grasps planned per arm


@pytest.fixture(scope="module", autouse=True)
def sphere_cache(tmp_path_factory: pytest.TempPathFactory):
    """A cache of fitted spheres of this module's own (a first start with each new arm fits)."""
    mp = pytest.MonkeyPatch()
    root = tmp_path_factory.mktemp("gomp_cache")
    mp.setenv(collision.CACHE_ENV, str(root))
    collision.arm_spheres.cache_clear()
    yield root
    mp.undo()
    collision.arm_spheres.cache_clear()


def calibrated_ur5() -> RobotDescription:
    return from_text(calibrated(bundled().xml, CALIBRATION_SEED), "a calibrated UR5")


def description(arm: str) -> RobotDescription:
    return calibrated_ur5() if arm == "calibrated_ur5" else from_file(ur_urdf(arm))


def _pin_tool0(xml: str, q: np.ndarray) -> np.ndarray:
    """tool0 in base_link at q (UR order) by pinocchio from the text alone (the planner's model not used)."""
    model = pin.buildModelFromXML(xml)
    data = model.createData()
    qp = pin.neutral(model)
    for name, value in zip(UR_JOINTS, q, strict=True):
        qp[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, qp)
    base = data.oMf[model.getFrameId("base_link")]
    return (base.inverse() * data.oMf[model.getFrameId("tool0")]).homogeneous


@pytest.mark.parametrize("arm, table", [("ur3", UR3), ("ur5", UR5), ("ur10", UR10)])
def test_the_kinematics_constants_come_from_the_description(arm: str, table) -> None:
    model = RobotModel(description=from_file(ur_urdf(arm)))
    got = ur_params_of(model)
    for name in ("d1", "a2", "a3", "d4", "d5", "d6"):
        assert getattr(got, name) == pytest.approx(getattr(table, name), abs=1e-9), name
    assert not kinematics_for(model).calibrated


def test_a_calibrated_arm_is_solved_exactly_on_its_own_chain() -> None:
    cal = calibrated_ur5()
    model = RobotModel(description=cal, tcp_offset=TCP)
    kin = kinematics_for(model)
    assert kin.calibrated
    rng = np.random.default_rng(5)
    q_true = rng.uniform(-math.pi, math.pi, (200, 6))
    targets = np.array([_pin_tool0(cal.xml, q) for q in q_true])
    q, ok = kin.ik_branches_many(targets)
    found = 0
    for m in range(len(q_true)):
        for branch in q[m, ok[m]]:
            t = _pin_tool0(cal.xml, branch)
            assert np.linalg.norm(t[:3, 3] - targets[m, :3, 3]) < 1e-6
            r = t[:3, :3].T @ targets[m, :3, :3]
            assert math.acos(min(1.0, (np.trace(r) - 1) / 2)) < 1e-6
        wrapped = np.abs((q[m, ok[m]] - q_true[m] + math.pi) % (2 * math.pi) - math.pi)
        hit = bool(len(wrapped)) and wrapped.max(axis=1).min() < 1e-6
        found += hit
        # away from a singular wrist or a straight or folded elbow every configuration is found again (near
        # them, branches merge: a seed of the nominal geometry may meet its twin's solution instead)
        assert hit or abs(math.sin(q_true[m, 4])) < 0.1 or abs(math.sin(q_true[m, 2])) < 0.3, q_true[m]
    assert found >= 0.9 * len(q_true)
    # the nominal UR5's IK on the same targets puts the calibrated arm's flange millimetres off
    nominal = kinematics_for(RobotModel(tcp_offset=TCP))
    qn, okn = nominal.ik_branches_many(targets[:50])
    off = [np.linalg.norm(_pin_tool0(cal.xml, b)[:3, 3] - targets[m, :3, 3])
           for m in range(50) for b in qn[m, okn[m]]]
    assert np.median(off) > 1e-3


def test_a_prefixed_description_is_the_same_robot() -> None:
    xml = bundled().xml
    for name in (*UR_JOINTS, "base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
                 "wrist_2_link", "wrist_3_link", "tool0", "ee_link", "world"):
        xml = xml.replace(f'"{name}"', f'"ur_{name}"')
    prefixed = from_text(xml, "a prefixed UR5")
    plain = prepare(bundled(), tcp_offset=TCP)
    ready = prepare(prefixed, UR_JOINTS, "ur_", TCP)
    q = np.array([0.3, -1.2, 1.4, -1.7, -1.5, 0.2])
    assert np.allclose(ready.model.fk(q), plain.model.fk(q), atol=1e-12)
    assert ready.arm_spheres is plain.arm_spheres  # the same meshes: the stored spheres
    assert [m.link for m in collision.collision_meshes(prefixed, collision.ARM_LINKS, "ur_")] == \
        list(collision.ARM_LINKS)


@pytest.mark.parametrize("edit, why", [
    (lambda x: "garbage bytes", "not a URDF"),
    (lambda x: '<robot name="empty"/>', "not a URDF pinocchio can read"),
    (lambda x: '<robot name="one"><link name="base_link"/></robot>', "not in the URDF"),
    (lambda x: x.replace('<joint name="wrist_2_joint" type="revolute">', '<joint name="wrist_2_joint" type="fixed">'),
     "wrist_2_joint"),
    (lambda x: x.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>',
                         '<origin rpy="0.3 0.0 0.0" xyz="0.0 -0.1197 0.425"/>'), "not a UR arm's chain"),
    (lambda x: x.replace("collision/forearm.stl", "collision/no_such_mesh.stl"), "no_such_mesh.stl could not be found"),
    (lambda x: x.replace('link="tool0"', 'link="flange"').replace('name="tool0"', 'name="flange"'), "tool0"),
])
def test_a_malformed_description_is_refused_with_what_is_wrong(edit, why: str) -> None:
    with pytest.raises(DescriptionError, match=why):
        prepare(from_text(edit(bundled().xml), "a broken UR5"))


def test_spheres_are_fitted_once_then_read_from_the_cache(sphere_cache) -> None:
    ur3 = description("ur3")
    collision.arm_spheres.cache_clear()
    t0 = time.monotonic()
    first, where = collision.arm_spheres(ur3)
    fit_time = time.monotonic() - t0
    assert where.startswith("fitted") and list((sphere_cache / "spheres").glob("*.npz"))
    collision.arm_spheres.cache_clear()
    second, where = collision.arm_spheres(ur3)
    assert where.startswith("cached")
    assert np.array_equal(first.fine, second.fine) and np.array_equal(first.radii, second.radii)
    assert set(first.labels) == set(collision.PLANNED_LINKS)
    print(f"UR3 spheres fitted in {fit_time:.1f} s")
    # a calibration moves joints, not meshes: the calibrated UR5 uses the stored spheres
    assert collision.arm_spheres(calibrated_ur5())[1].startswith("stored")


def _cell(arm: str):
    spec = for_reach({s.name: s for s in class_suite("dev")}["floored_bin"], REACH["ur5" if arm.endswith("ur5")
                                                                                  else arm])
    truth = generate(spec, spec.seed)
    p = flatten(params_dict(spec, truth)["gomp_planner"]["ros__parameters"])
    cfg = PlannerConfig.from_params(p)
    import dataclasses

    cfg = dataclasses.replace(cfg, description=description(arm))
    raw = scene_height_map(truth, spec)
    return spec, truth, cfg, raw


@pytest.mark.parametrize("arm", ["ur3", "ur10", "calibrated_ur5"])
def test_each_arm_plans_a_cell_sized_for_its_reach(arm: str) -> None:
    spec, truth, cfg, raw = _cell(arm)
    ctx = PlannerContext.create(cfg)
    model = ctx.model
    grasps = grasps_received(truth, spec.grasp_frame)
    place = pose_to_matrix(cfg.place_pose)
    take = [i for i in range(len(truth.candidates))
            if takeable(truth, i, model, cfg.grasp_rotation_limit, cfg.gripper_half_width, cfg.gripper_boxes).ok]
    assert len(take) >= TAKE
    nominal = RobotModel(tcp_offset=cfg.tcp_offset)
    for i in take[:TAKE]:
        c = plan_candidate(ctx, raw, i, grasps[i], place, time.monotonic() + BUDGET)
        assert c.status == Status.SUCCESS, f"#{i}: {c.status.name} {c.message}"
        t = c.trajectory
        report = verify(truth, i, t.q, t.v, cfg.t_step, model, cfg.v_max, cfg.a_max, cfg.grasp_rotation_limit,
                        cfg.place_rotation_limit, cfg.gripper_half_width, cfg.finger_length, cfg.gripper_boxes)
        assert report.ok, f"#{i}: {report.failures}"
        # the TCP at the grasp, by the description's own kinematics (pinocchio, not the planner's model)
        tcp = _pin_tool0(cfg.description.xml, t.q[0]) @ pose_to_matrix(cfg.tcp_offset)
        grasp = truth.candidates[i].matrix()
        assert np.linalg.norm(tcp[:3, 3] - grasp[:3, 3]) < 5e-4
        assert math.degrees(math.acos(min(1.0, float(tcp[:3, 0] @ grasp[:3, 0])))) < 0.1  # (free about it)
        if arm == "calibrated_ur5":  # the nominal constants would grasp beside the object
            assert np.linalg.norm(nominal.fk(t.q[0])[:3, 3] - grasp[:3, 3]) > 1e-3


E_SERIES = {  # UR's published DH lengths (d1, a2, a3, d4, d5, d6), m
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}


@pytest.mark.parametrize("arm", sorted(E_SERIES))
def test_an_e_series_arm_laid_out_as_the_ros2_description_is_solved_exactly(arm: str) -> None:
    """The kinematics of Universal_Robots_ROS2_Description's layout (frames turned differently from
    example-robot-data's, the same joint angles as the controller's) come out of the description."""
    from gomp_ros.scenegen.arms import ros2_style

    model = RobotModel(description=from_text(ros2_style(*E_SERIES[arm], name=arm), arm), tcp_offset=TCP)
    got = ur_params_of(model)
    assert np.allclose([got.d1, got.a2, got.a3, got.d4, got.d5, got.d6], E_SERIES[arm], atol=1e-9)
    kin = kinematics_for(model)
    assert not kin.calibrated and kin.base_yaw == pytest.approx(math.pi)  # the DH base is UR's `base`
    q_true = np.random.default_rng(2).uniform(-math.pi, math.pi, (50, 6))
    targets = np.array([model.tool0(q) for q in q_true])
    q, ok = kin.ik_branches_many(targets)
    for m in range(len(q_true)):
        assert ok[m].any()
        assert max(np.abs(model.tool0(b) - targets[m]).max() for b in q[m, ok[m]]) < 1e-9
        wrapped = np.abs((q[m, ok[m]] - q_true[m] + math.pi) % (2 * math.pi) - math.pi)
        assert wrapped.max(axis=1).min() < 1e-7


def test_package_meshes_resolve_through_the_ament_prefix_and_ros_package_path(tmp_path, monkeypatch) -> None:
    """``package://`` as ROS tools resolve it: <prefix>/share/<pkg> for AMENT_PREFIX_PATH's prefixes, <dir>/<pkg>
    for ROS_PACKAGE_PATH's directories."""
    import shutil

    src = "package://example-robot-data/robots/ur_description/meshes/ur5/collision/"
    meshes = tmp_path / "prefix" / "share" / "my_ur_description" / "meshes"
    meshes.mkdir(parents=True)
    for f in bundled_collision_dir().glob("*.stl"):
        shutil.copy(f, meshes / f.name)
    own = from_text(bundled().xml.replace(src, "package://my_ur_description/meshes/"), "my UR5")
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    collision._link_meshes.cache_clear()
    with pytest.raises(DescriptionError, match="my_ur_description"):
        collision.collision_meshes(own)
    reference = collision.collision_meshes(bundled())
    for var, value in (("AMENT_PREFIX_PATH", tmp_path / "prefix"), ("ROS_PACKAGE_PATH", tmp_path / "prefix" / "share")):
        collision._link_meshes.cache_clear()
        with monkeypatch.context() as m:
            m.setenv(var, str(value))
            got = collision.collision_meshes(own)
        assert [g.link for g in got] == [r.link for r in reference]
        assert all(np.array_equal(g.vertices, r.vertices) for g, r in zip(got, reference, strict=True))
    collision._link_meshes.cache_clear()


def bundled_collision_dir():
    from gomp_ros.core.description import bundled_urdf_path

    return bundled_urdf_path().parents[1] / "meshes" / "ur5" / "collision"
