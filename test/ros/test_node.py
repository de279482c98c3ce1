"""End-to-end tests of the ``gomp_planner`` node (INTERFACE.md), with real processes.

The node runs once per module as a subprocess (``gomp_planner --ros-args --params-file params.yaml`` on a
generated scene); the test process holds one rclpy client node (its own context, spun by a background
thread) that publishes the scene's depth image, camera info and joint states (the bag's raw CDR bytes), calls
``/gomp_planner/plan_pick``, sets parameters and listens to ``~/result``, ``~/markers`` and the driver topic.
Successful trajectories are checked against the scene's ground truth with
:func:`gomp_ros.scenegen.verify.verify`. The shutdown test stops the module's node, so it comes last.

Normal requests pass their own ``time_budget`` (10 s) so that results do not depend on the machine's speed;
the deadline test passes 0.5 s.
"""

from __future__ import annotations

import array
import dataclasses
import math
import re
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from node_harness import Client, NodeProcess, node_env, planner_exe, running, wait_until
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from gomp_interfaces.msg import CandidateResult, PlanResult
from gomp_interfaces.srv import PlanPick
from gomp_ros.bags.bagio import read_bag
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.params import SCHEMA, SPECS
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import (
    BASE_FRAME,
    TOPIC_CAMERA_INFO,
    TOPIC_DEPTH,
    TOPIC_GRASPS,
    TOPIC_JOINT_STATES,
    SceneSpec,
    SceneTruth,
    generate,
    write_scene,
)
from gomp_ros.scenegen.verify import verify

SPEC = SceneSpec(n_candidates=(6, 6), n_objects=(3, 3))
SEED = 5
SERVICE = "/gomp_planner/plan_pick"
TOPIC_RESULT = "/gomp_planner/result"
TOPIC_MARKERS = "/gomp_planner/markers"
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
BUDGET = 10.0  # s, time_budget of normal requests: generous, machine-independent results
CALL_TIMEOUT = 30.0  # s to wait for an answer to a normal request
BAD_TIMEOUT = 5.0  # s within which a bad request must be answered
STARTUP_TIMEOUT = 90.0  # s for the node's service to appear
SETTLE = 0.3  # s after publishing sensor data before a request that uses it
S = CandidateResult


# --- the scene ------------------------------------------------------------------------------------------
@dataclass
class Scene:
    dir: Path
    truth: SceneTruth
    params: dict[str, Any]  # dotted names -> values, as in params.yaml
    depth_raw: bytes
    info_raw: bytes
    joints_raw: bytes

    def depth(self) -> Image:
        return deserialize_message(self.depth_raw, Image)

    def info(self) -> CameraInfo:
        return deserialize_message(self.info_raw, CameraInfo)

    def p(self, name: str) -> Any:
        return self.params.get(name, SPECS[name].default)

    @property
    def joint_names(self) -> list[str]:
        return [self.p("robot.tf_prefix") + n for n in self.p("robot.joint_names")]

    def model(self) -> RobotModel:
        return RobotModel(joint_names=self.p("robot.joint_names"), tcp_offset=self.p("robot.tcp_offset"))


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    root = tmp_path_factory.mktemp("node_scene")
    truth = generate(SPEC, SEED)
    write_scene(truth, SPEC, root)
    params = _flatten(yaml.safe_load((root / "params.yaml").read_text())["gomp_planner"]["ros__parameters"])
    raw: dict[str, bytes] = {}
    for m in read_bag(root / "bag"):
        if m.topic in (TOPIC_DEPTH, TOPIC_CAMERA_INFO, TOPIC_JOINT_STATES) and m.topic not in raw:
            raw[m.topic] = bytes(m.raw)
    assert set(raw) == {TOPIC_DEPTH, TOPIC_CAMERA_INFO, TOPIC_JOINT_STATES}
    return Scene(root, truth, params, raw[TOPIC_DEPTH], raw[TOPIC_CAMERA_INFO], raw[TOPIC_JOINT_STATES])


# --- the node and the client ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planner(scene: Scene) -> NodeProcess:
    node = NodeProcess(scene.dir / "params.yaml", scene.dir / "node.log")
    yield node
    node.kill()


class Rig:
    """The client side: publishers of the node's inputs, listeners on its outputs, requests."""

    def __init__(self, scene: Scene, planner: NodeProcess) -> None:
        self.scene, self.planner = scene, planner
        self.client = Client()
        c = self.client
        self.pub_depth = c.publisher(Image, TOPIC_DEPTH)
        self.pub_info = c.publisher(CameraInfo, TOPIC_CAMERA_INFO)
        self.pub_joints = c.publisher(JointState, TOPIC_JOINT_STATES)
        self.pub_grasps = c.publisher(PoseArray, TOPIC_GRASPS)
        c.subscribe(PlanResult, TOPIC_RESULT)
        c.subscribe(MarkerArray, TOPIC_MARKERS)
        c.subscribe(JointTrajectory, TOPIC_TRAJECTORY)
        self.plan_cli = c.node.create_client(PlanPick, SERVICE)
        self._stamp = 1000

    def wait_ready(self) -> None:
        end = time.monotonic() + STARTUP_TIMEOUT
        while not self.plan_cli.wait_for_service(timeout_sec=0.5):
            assert self.planner.alive(), f"the node exited during start-up:\n{self.planner.log()[-4000:]}"
            assert time.monotonic() < end, f"{SERVICE} did not appear in {STARTUP_TIMEOUT} s:\n" \
                                           f"{self.planner.log()[-4000:]}"
        # discovery both ways: our publishers matched by the node's subscriptions, the node's topics seen
        for pub in (self.pub_depth, self.pub_info, self.pub_joints, self.pub_grasps):
            assert wait_until(lambda p=pub: p.get_subscription_count() > 0, 20.0), \
                f"the node did not subscribe to {pub.topic_name}"
        for topic in (TOPIC_RESULT, TOPIC_MARKERS, TOPIC_TRAJECTORY):
            assert wait_until(lambda t=topic: self.client.node.count_publishers(t) > 0, 20.0), \
                f"the node does not publish {topic}"
        time.sleep(0.5)  # let the matching settle on the node's side too

    def close(self) -> None:
        self.client.close()

    # --- inputs --------------------------------------------------------------------------------
    def feed(self, joints: JointState | None = None, depth: Any = None, info: Any = None) -> None:
        """Publish depth, camera info and joint states (the scene's unless given), then let them arrive."""
        depth = self.scene.depth_raw if depth is None else depth
        info = self.scene.info_raw if info is None else info
        js = self.scene.joints_raw if joints is None else joints
        for _ in range(2):
            self.pub_info.publish(info)
            self.pub_depth.publish(depth)
            self.pub_joints.publish(js)
            time.sleep(0.05)
        time.sleep(SETTLE)

    def next_stamp(self) -> int:
        self._stamp += 1
        return self._stamp

    def grasps(self, poses: list[Any] | None = None, frame: str = BASE_FRAME) -> PoseArray:
        """A PoseArray (all the scene's candidates unless given) with a fresh stamp (sec)."""
        if poses is None:
            poses = list(self.scene.truth.candidate_poses(BASE_FRAME))
        msg = PoseArray()
        msg.header.frame_id = frame
        msg.header.stamp.sec = self.next_stamp()
        msg.poses = [p if isinstance(p, Pose) else pose_msg(p) for p in poses]
        return msg

    def plan(self, grasps: PoseArray | None = None, depth: Image | None = None, info: CameraInfo | None = None,
             place: PoseStamped | None = None, execute: bool = False, budget: float = BUDGET,
             timeout: float = CALL_TIMEOUT) -> tuple[PlanResult, float]:
        req = PlanPick.Request()
        req.grasps = self.grasps() if grasps is None else grasps
        if depth is not None:
            req.depth = depth
        if info is not None:
            req.camera_info = info
        if place is not None:
            req.place = place
        req.execute = execute
        req.time_budget = float(budget)
        try:
            resp, dt = self.client.call(self.plan_cli, req, timeout)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; node alive: {self.planner.alive()}; log tail:\n"
                                 f"{self.planner.log()[-3000:]}") from None
        return resp.result, dt

    def plan_own_data(self, grasps: PoseArray | None = None, **kw: Any) -> tuple[PlanResult, float]:
        """A request that carries the scene's depth image and camera info itself."""
        return self.plan(grasps, depth=self.scene.depth(), info=self.scene.info(), **kw)


@pytest.fixture(scope="module")
def rig(scene: Scene, planner: NodeProcess) -> Rig:
    r = Rig(scene, planner)
    try:
        r.wait_ready()
        yield r
    finally:
        r.close()


# --- helpers --------------------------------------------------------------------------------------------
def pose_msg(p: Any) -> Pose:
    return Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(p[3]), y=float(p[4]), z=float(p[5]), w=float(p[6])))


def seconds(d: Any) -> float:
    return d.sec + d.nanosec * 1e-9


def arrays(traj: JointTrajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.array([list(p.positions) for p in traj.points], dtype=float)
    v = np.array([list(p.velocities) for p in traj.points], dtype=float)
    t = np.array([seconds(p.time_from_start) for p in traj.points])
    return q, v, t


def why(result: PlanResult) -> str:
    cands = [(c.index, c.status, c.message) for c in result.candidates]
    return f"success={result.success} message={result.message!r} grasp_index={result.grasp_index} cands={cands}"


def check_trajectory(scene: Scene, traj: JointTrajectory, truth: SceneTruth | None = None,
                     candidate: int | None = None) -> np.ndarray:
    """Controller rules (names, times, final velocity, finite) and, for ``candidate``, the ground truth."""
    assert list(traj.joint_names) == scene.joint_names
    assert seconds(traj.header.stamp) == 0.0
    q, v, t = arrays(traj)
    assert len(traj.points) >= 2
    assert q.shape == v.shape == (len(traj.points), 6), "positions and velocities at every point"
    assert np.isfinite(q).all() and np.isfinite(v).all()
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0), "time_from_start must increase strictly"
    assert np.allclose(np.diff(t), scene.p("planner.t_step"), atol=1e-6)
    assert np.all(v[-1] == 0.0), f"final velocity must be exactly 0, got {v[-1]}"
    if candidate is not None:
        report = verify(truth or scene.truth, candidate, q, v, scene.p("planner.t_step"), scene.model(),
                        np.array(scene.p("robot.velocity_limits")), np.array(scene.p("robot.acceleration_limits")),
                        scene.p("planner.grasp_rotation_limit"), scene.p("planner.place_rotation_limit"),
                        scene.p("planner.gripper_half_width"), scene.p("planner.finger_length"))
        assert report.ok, f"candidate {candidate} fails the ground-truth check: {report.failures}"
    return q


def assert_alive(rig: Rig) -> None:
    assert rig.planner.alive(), f"the node died (exit {rig.planner.proc.returncode}):\n{rig.planner.log()[-4000:]}"


def good_request(rig: Rig) -> PlanResult:
    """Fresh topic data and a request over all candidates that must succeed and pass the truth check."""
    rig.feed()
    result, _ = rig.plan()
    assert result.success, why(result)
    check_trajectory(rig.scene, result.trajectory, candidate=result.grasp_index)
    return result


# --- 1. start-up ------------------------------------------------------------------------------------------
def test_startup_logs_ready_with_parameters_and_offers_service(rig: Rig) -> None:
    log = rig.planner.log()
    ready = [line for line in log.splitlines() if "ready" in line.lower()]
    assert ready, f"no ready line in the node's log:\n{log[-3000:]}"
    missing = [s.name for s in SCHEMA if s.name not in ready[0]]
    assert not missing, f"the ready line does not name {missing}: {ready[0]}"
    services = dict(rig.client.node.get_service_names_and_types())
    assert SERVICE in services and "gomp_interfaces/srv/PlanPick" in services[SERVICE]


# --- 2. a good request, executed only at the start -----------------------------------------------------------
def test_plan_checks_start_then_executes(rig: Rig, scene: Scene) -> None:
    t_before = time.monotonic()
    rig.feed()  # the scene's joint state: the robot is far from any grasp
    grasps = rig.grasps()
    result, dt = rig.plan(grasps, execute=True)
    assert result.success, why(result)
    n = len(scene.truth.candidates)
    assert len(result.candidates) == n and [c.index for c in result.candidates] == list(range(n))
    assert 0 <= result.grasp_index < n
    assert result.candidates[result.grasp_index].status == S.STATUS_SUCCESS
    assert result.header.stamp.sec == grasps.header.stamp.sec and result.header.frame_id == BASE_FRAME
    q = check_trajectory(scene, result.trajectory, candidate=result.grasp_index)
    assert result.duration == pytest.approx(seconds(result.trajectory.points[-1].time_from_start), abs=1e-6)
    assert result.executed is False
    assert re.search(r"not executed", result.message) and re.search(r"start", result.message), result.message
    time.sleep(1.0)
    assert rig.client.received(TOPIC_TRAJECTORY, since=t_before) == [], \
        "a trajectory reached the driver topic while the robot was not at its start"

    # the robot at the trajectory's first point: the same request now executes
    at_start = JointState(name=scene.joint_names, position=[float(x) for x in q[0]])
    t_exec = time.monotonic()
    rig.feed(joints=at_start)
    grasps2 = rig.grasps()
    result2, _ = rig.plan(grasps2, execute=True)
    assert result2.success, why(result2)
    assert result2.executed is True, f"not executed at the start: {result2.message!r}"
    sent = wait_until(lambda: rig.client.received(TOPIC_TRAJECTORY, since=t_exec), 5.0)
    assert sent and len(sent) == 1, f"expected one trajectory on the driver topic, got {len(sent or [])}"
    check_trajectory(scene, sent[0])
    q2, v2, t2 = arrays(result2.trajectory)
    qs, vs, ts = arrays(sent[0])
    assert list(sent[0].joint_names) == list(result2.trajectory.joint_names)
    np.testing.assert_array_equal(qs, q2)
    np.testing.assert_array_equal(vs, v2)
    np.testing.assert_array_equal(ts, t2)

    # ~/result: one PlanResult per request; ~/markers: a MarkerArray
    def results_for(stamp: int) -> list[PlanResult]:
        return [r for r in rig.client.received(TOPIC_RESULT, since=t_before) if r.header.stamp.sec == stamp]

    for g, r in ((grasps, result), (grasps2, result2)):
        got = wait_until(lambda s=g.header.stamp.sec: results_for(s), 5.0)
        assert got and len(got) == 1, f"expected one PlanResult on {TOPIC_RESULT} for stamp {g.header.stamp.sec}"
        assert got[0].success and got[0].grasp_index == r.grasp_index and got[0].executed == r.executed
    markers = wait_until(lambda: rig.client.received(TOPIC_MARKERS, since=t_before), 5.0)
    assert markers and any(len(m.markers) > 0 for m in markers), f"no MarkerArray on {TOPIC_MARKERS}"


# --- 3. the request's own data and place ---------------------------------------------------------------------
def test_request_with_own_depth_and_place(rig: Rig, scene: Scene) -> None:
    # make the topic data unusable: an rgb8 image and a camera info without focal length
    bad = scene.depth()
    bad.encoding, bad.step = "rgb8", bad.width * 3
    bad.data = array.array("B", bytes(bad.width * bad.height * 3))
    bad_info = scene.info()
    bad_info.k = [0.0] * 9
    rig.feed(depth=bad, info=bad_info)
    topic_result, _ = rig.plan(timeout=BAD_TIMEOUT)
    assert not topic_result.success, "planned on an rgb8 topic image"
    assert re.search(r"rgb8|encoding", topic_result.message, re.I), topic_result.message

    place_param = np.array(scene.p("place.pose"), dtype=float)
    target = place_param.copy()
    target[:3] += (0.03, -0.03, 0.02)  # still above the place bin
    place = PoseStamped(pose=pose_msg(target))
    place.header.frame_id = BASE_FRAME
    result, _ = rig.plan_own_data(place=place)
    assert result.success, why(result)
    truth = dataclasses.replace(scene.truth, place_pose=tuple(float(x) for x in target))
    q = check_trajectory(scene, result.trajectory, truth=truth, candidate=result.grasp_index)
    end = scene.model().fk(q[-1])
    want = pose_to_matrix(target)
    err = float(np.linalg.norm(end[:3, 3] - want[:3, 3]))
    assert err < 0.002, f"trajectory ends {err * 1000:.1f} mm from the requested place"
    tilt = math.degrees(math.acos(np.clip(end[:3, 2] @ want[:3, 2], -1.0, 1.0)))
    assert tilt < 2.0, f"approach axis at the place is {tilt:.2f} deg off"
    rig.feed()  # good topic data again for the tests that follow


# --- 4. bad input --------------------------------------------------------------------------------------------
TOP_DOWN = (1.0, 0.0, 0.0, 0.0)  # TCP z straight down


def _poses(scene: Scene) -> list[tuple[float, ...]]:
    return list(scene.truth.candidate_poses(BASE_FRAME))


def _case_empty(rig: Rig, s: Scene) -> dict[str, Any]:
    return dict(grasps=rig.grasps([]))


def _case_nan(rig: Rig, s: Scene) -> dict[str, Any]:
    p = list(_poses(s)[0])
    p[0] = math.nan
    return dict(grasps=rig.grasps([p]))


def _case_zero_quat(rig: Rig, s: Scene) -> dict[str, Any]:
    return dict(grasps=rig.grasps([list(_poses(s)[0][:3]) + [0.0, 0.0, 0.0, 0.0]]))


def _case_non_unit_quat(rig: Rig, s: Scene) -> dict[str, Any]:
    p = np.array(_poses(s)[0])
    p[3:] *= 1.5
    return dict(grasps=rig.grasps([p]))


def _case_frame(rig: Rig, s: Scene) -> dict[str, Any]:
    return dict(grasps=rig.grasps(_poses(s)[:2], frame="no_such_frame"))


def _case_unreachable(rig: Rig, s: Scene) -> dict[str, Any]:
    return dict(grasps=rig.grasps([(2.0, 0.0, 0.3, *TOP_DOWN)]))


def _case_rgb8(rig: Rig, s: Scene) -> dict[str, Any]:
    d = s.depth()
    d.encoding, d.step = "rgb8", d.width * 3
    d.data = array.array("B", bytes(d.width * d.height * 3))
    return dict(depth=d)


def _case_truncated(rig: Rig, s: Scene) -> dict[str, Any]:
    d = s.depth()
    d.data = d.data[: len(d.data) // 2]
    return dict(depth=d)


def _case_zero_k(rig: Rig, s: Scene) -> dict[str, Any]:
    info = s.info()
    info.k = [0.0] * 9
    return dict(info=info)


def _case_info_size(rig: Rig, s: Scene) -> dict[str, Any]:
    info = s.info()
    info.width, info.height = info.width * 2, info.height * 2
    return dict(info=info)


BAD_CASES = {
    # name: (request builder, regex the message must match, status of every candidate or None)
    "empty_pose_array": (_case_empty, r"no (grasp )?candidates|empty", None),
    "nan_pose": (_case_nan, r"nan|finite", S.STATUS_INVALID_INPUT),
    "zero_quaternion": (_case_zero_quat, r"zero quaternion|quaternion.*zero", S.STATUS_INVALID_INPUT),
    "non_unit_quaternion": (_case_non_unit_quat, r"quaternion.*(unit|normali)|(unit|normali).*quaternion",
                            S.STATUS_INVALID_INPUT),
    "unknown_frame": (_case_frame, r"no_such_frame", None),
    "unreachable_grasp": (_case_unreachable, r"\bik\b|ik_failed|reach|inverse kinematics", S.STATUS_IK_FAILED),
    "rgb8_image": (_case_rgb8, r"rgb8", None),
    "truncated_image": (_case_truncated, r"truncat|short", None),
    "camera_info_zero_k": (_case_zero_k, r"camera_info|focal|intrinsic", None),
    "camera_info_other_size": (_case_info_size, r"camera_info.*\d+ ?x ?\d+|size", None),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_input_is_refused_naming_the_problem(rig: Rig, scene: Scene, case: str) -> None:
    build, pattern, status = BAD_CASES[case]
    kw = build(rig, scene)
    kw.setdefault("depth", scene.depth())
    kw.setdefault("info", scene.info())
    kw.setdefault("grasps", rig.grasps())
    result, dt = rig.plan(timeout=BAD_TIMEOUT, **kw)
    assert not result.success, f"{case}: {why(result)}"
    assert result.grasp_index == -1
    assert re.search(pattern, result.message, re.I), f"{case}: message {result.message!r} !~ {pattern!r}"
    assert dt < BAD_TIMEOUT
    assert len(result.candidates) == len(kw["grasps"].poses)
    if status is not None:
        assert [c.status for c in result.candidates] == [status] * len(result.candidates), why(result)
    assert len(result.trajectory.points) == 0
    assert_alive(rig)


def test_mixed_request_plans_the_good_candidates(rig: Rig, scene: Scene) -> None:
    poses = _poses(scene)
    nan = list(poses[0])
    nan[2] = math.nan
    request = [(2.0, 0.0, 0.3, *TOP_DOWN), *poses[:3], nan, *poses[3:], (0.0, -2.0, 0.2, *TOP_DOWN)]
    truth_index = {1 + i: i for i in range(3)} | {5 + i: 3 + i for i in range(len(poses) - 3)}
    result, _ = rig.plan_own_data(rig.grasps(request))
    assert result.success, why(result)
    assert result.candidates[0].status == S.STATUS_IK_FAILED, why(result)
    assert result.candidates[-1].status == S.STATUS_IK_FAILED, why(result)
    assert result.candidates[4].status == S.STATUS_INVALID_INPUT, why(result)
    assert result.grasp_index in truth_index, f"chose a bad candidate: {why(result)}"
    assert any(result.candidates[i].status == S.STATUS_SUCCESS for i in truth_index)
    check_trajectory(scene, result.trajectory, candidate=truth_index[result.grasp_index])


def test_stale_depth_image_is_refused(rig: Rig, scene: Scene) -> None:
    (old,) = rig.client.get_parameters(["planner.max_depth_age"])
    try:
        res = rig.client.set_parameters([Parameter("planner.max_depth_age", value=0.25)])
        assert res[0].successful, res[0].reason
        rig.feed()
        time.sleep(0.6)
        result, _ = rig.plan(timeout=BAD_TIMEOUT)
        assert not result.success, why(result)
        assert re.search(r"old|age", result.message, re.I), result.message
    finally:
        res = rig.client.set_parameters([Parameter("planner.max_depth_age", value=float(old))])
        assert res[0].successful, res[0].reason
    good_request(rig)  # still answering, and with fresh data it plans


# --- 5. garbage on the topics --------------------------------------------------------------------------------
def test_garbage_on_topics_does_not_hurt(rig: Rig, scene: Scene) -> None:
    rng = np.random.default_rng(0)
    payloads = [bytes([0]), rng.bytes(7), rng.bytes(64), b"\x00\x01\x00\x00" + rng.bytes(60),
                b"\x00\x01\x00\x00" + b"\xff" * 64, rng.bytes(5000), rng.bytes(200_000)]
    t0 = time.monotonic()
    for pub in (rig.pub_depth, rig.pub_info, rig.pub_joints, rig.pub_grasps):
        for p in payloads:
            pub.publish(p)
            time.sleep(0.02)
    time.sleep(1.0)
    assert_alive(rig)
    results = wait_until(lambda: rig.client.received(TOPIC_RESULT, since=t0), 5.0)
    assert results, f"garbage on {TOPIC_GRASPS} gave no PlanResult on {TOPIC_RESULT}"
    assert all(not r.success for r in results), [r.message for r in results]
    assert any(re.search(r"deserializ|PoseArray|CDR|garbage", r.message, re.I) for r in results), \
        [r.message for r in results]
    good_request(rig)
    assert_alive(rig)


# --- 6. parameters -------------------------------------------------------------------------------------------
BAD_PARAMS = {
    "velocity_limits_length_5": ("robot.velocity_limits", [1.0] * 5),
    "acceleration_limit_nan": ("robot.acceleration_limits", [math.nan] + [10.0] * 5),
    "t_step_zero": ("planner.t_step", 0.0),
    "t_step_negative": ("planner.t_step", -0.008),
    "place_pose_non_unit_quaternion": ("place.pose", None),
}


@pytest.mark.parametrize("case", list(BAD_PARAMS))
def test_invalid_parameter_change_is_refused(rig: Rig, scene: Scene, case: str) -> None:
    name, value = BAD_PARAMS[case]
    if value is None:
        value = list(scene.p("place.pose"))[:3] + [0.0, 0.0, 0.0, 2.0]
    (before,) = rig.client.get_parameters([name])
    (res,) = rig.client.set_parameters([Parameter(name, value=value)])
    assert not res.successful, f"{name}={value} was accepted"
    assert name in res.reason, f"the reason does not name {name}: {res.reason!r}"
    (after,) = rig.client.get_parameters([name])
    assert np.array_equal(np.asarray(after, dtype=float), np.asarray(before, dtype=float))


def test_valid_parameter_change_is_accepted(rig: Rig) -> None:
    (old,) = rig.client.get_parameters(["planner.time_budget"])
    try:
        (res,) = rig.client.set_parameters([Parameter("planner.time_budget", value=1.5)])
        assert res.successful, res.reason
        assert rig.client.get_parameters(["planner.time_budget"]) == [1.5]
    finally:
        (res,) = rig.client.set_parameters([Parameter("planner.time_budget", value=float(old))])
        assert res.successful, res.reason


# --- 7. deadline ---------------------------------------------------------------------------------------------
def test_deadline_with_many_candidates(rig: Rig, scene: Scene) -> None:
    poses = _poses(scene)
    many = (poses * (200 // len(poses) + 1))[:200]
    result, dt = rig.plan_own_data(rig.grasps(many), budget=0.5, timeout=10.0)
    assert dt < 1.5, f"a 0.5 s budget was answered after {dt:.2f} s"
    assert len(result.candidates) == 200
    assert [c.index for c in result.candidates] == list(range(200))
    if result.success:
        check_trajectory(scene, result.trajectory, candidate=result.grasp_index % len(poses))
    assert_alive(rig)
    good_request(rig)


# --- 9. invalid params file ------------------------------------------------------------------------------------
def test_invalid_params_file_exits_naming_the_parameter(scene: Scene, tmp_path: Path) -> None:
    doc = yaml.safe_load((scene.dir / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["robot"]["velocity_limits"] = [3.0] * 5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    t0 = time.monotonic()
    proc = subprocess.run([planner_exe(), "--ros-args", "--params-file", str(bad)], capture_output=True,
                          text=True, timeout=60, env=node_env(), stdin=subprocess.DEVNULL)
    dt = time.monotonic() - t0
    assert proc.returncode != 0, f"exit 0 with an invalid params file:\n{proc.stderr[-2000:]}"
    assert "robot.velocity_limits" in proc.stderr, proc.stderr[-2000:]
    assert dt < 20.0, f"took {dt:.1f} s to refuse the params file"


# --- 8. shutdown (last: stops the module's node) -------------------------------------------------------------
def _stop_and_check(node: NodeProcess, sig: int) -> None:
    kids = node.descendants()
    assert kids, "the node has no worker processes"
    code = node.stop(sig, timeout=10.0)
    assert code is not None, f"the node did not exit within 10 s of {signal.Signals(sig).name}:\n{node.log()[-3000:]}"
    assert code == 0, f"exit status {code} after {signal.Signals(sig).name}:\n{node.log()[-3000:]}"
    left = wait_until(lambda: not any(running(k) for k in kids), 3.0)
    assert left, f"child processes left behind: {sorted(k for k in kids if running(k))}"


def test_shutdown_sigint_then_sigterm(rig: Rig, planner: NodeProcess, scene: Scene, tmp_path: Path) -> None:
    good_request(rig)  # the workers have done real work
    _stop_and_check(planner, signal.SIGINT)
    second = NodeProcess(scene.dir / "params.yaml", tmp_path / "node2.log")
    try:
        assert second.wait_for_log("ready", STARTUP_TIMEOUT), f"second node not ready:\n{second.log()[-3000:]}"
        assert wait_until(second.descendants, 10.0)
        # this node has never seen /joint_states: nothing to compare with, so execute publishes
        assert wait_until(lambda: rig.plan_cli.service_is_ready(), 20.0)
        t_exec = time.monotonic()
        result, _ = rig.plan_own_data(execute=True)
        assert result.success and result.executed, why(result)
        sent = wait_until(lambda: rig.client.received(TOPIC_TRAJECTORY, since=t_exec), 5.0)
        assert sent and len(sent[-1].points) == len(result.trajectory.points)
        _stop_and_check(second, signal.SIGTERM)
    finally:
        second.kill()
