"""Message conversion (gomp_ros.ros.convert) with real rclpy message classes and with rosbags' typestore classes.

The same functions read both (by attribute) and build both (through a type-name lookup).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from gomp_ros.bags.bagio import make_typestore
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.geometry import pose_to_matrix, quat_to_matrix, rot_x
from gomp_ros.core.results import (
    CandidateOutcome,
    CheckReport,
    InvalidInput,
    PlanOutcome,
    Status,
    Trajectory,
)
from gomp_ros.core.timeopt import make_consistent
from gomp_ros.ros.convert import (
    depth_from_image,
    grasps_from_pose_array,
    intrinsics,
    plan_result_msg,
    pose_matrix,
    trajectory_msg,
)

CAMERA = [0.5, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]  # 0.9 m up, looking straight down
PLACE = [0.0, 0.55, 0.25, 1.0, 0.0, 0.0, 0.0]
CFG = PlannerConfig.from_params({"camera.pose_in_base": CAMERA, "place.pose": PLACE})
CFG_PREFIX = PlannerConfig.from_params({"camera.pose_in_base": CAMERA, "place.pose": PLACE,
                                        "robot.tf_prefix": "ur_"})
K = [300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0]


def rclpy_types(name: str) -> Any:
    """'sensor_msgs/msg/Image' -> sensor_msgs.msg.Image."""
    pkg, sub, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), cls)


def rosbags_types(name: str) -> Any:
    return make_typestore().types[name]


BACKENDS: dict[str, Callable[[str], Any]] = {"rclpy": rclpy_types, "rosbags": rosbags_types}


class Msgs:
    """Builds input messages with one backend's classes (every field given, as rosbags needs)."""

    def __init__(self, types: Callable[[str], Any], rosbags: bool) -> None:
        self.t = types
        self.rosbags = rosbags

    def header(self, frame: str = "") -> Any:
        return self.t("std_msgs/msg/Header")(stamp=self.t("builtin_interfaces/msg/Time")(sec=12, nanosec=5),
                                             frame_id=frame)

    def image(self, data: bytes, height: int, width: int, encoding: str, step: int, big: bool = False) -> Any:
        payload = np.frombuffer(data, dtype=np.uint8).copy() if self.rosbags else data
        return self.t("sensor_msgs/msg/Image")(header=self.header("camera_depth_optical_frame"), height=height,
                                               width=width, encoding=encoding, is_bigendian=int(big), step=step,
                                               data=payload)

    def camera_info(self, height: int, width: int, k: list[float]) -> Any:
        roi = self.t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0,
                                                         do_rectify=False)
        return self.t("sensor_msgs/msg/CameraInfo")(
            header=self.header("camera_depth_optical_frame"), height=height, width=width,
            distortion_model="plumb_bob", d=np.zeros(5), k=np.array(k, dtype=float), r=np.eye(3).ravel(),
            p=np.zeros(12), binning_x=0, binning_y=0, roi=roi)

    def pose(self, p: list[float], q: list[float]) -> Any:
        point = self.t("geometry_msgs/msg/Point")(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        quat = self.t("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
        return self.t("geometry_msgs/msg/Pose")(position=point, orientation=quat)

    def pose_array(self, frame: str, poses: list[Any]) -> Any:
        return self.t("geometry_msgs/msg/PoseArray")(header=self.header(frame), poses=poses)


@pytest.fixture(params=list(BACKENDS))
def msgs(request: pytest.FixtureRequest) -> Msgs:
    return Msgs(BACKENDS[request.param], request.param == "rosbags")


# --- depth images ------------------------------------------------------------------------------------------


def test_depth_32fc1(msgs: Msgs) -> None:
    img = np.array([[0.5, 1.25, np.nan], [np.inf, 0.0, -1.0]], dtype="<f4")
    depth = depth_from_image(msgs.image(img.tobytes(), 2, 3, "32FC1", 12))
    assert depth.shape == (2, 3) and depth.dtype == np.float64
    np.testing.assert_array_equal(depth[0, :2], [0.5, 1.25])
    assert np.all(np.isnan(depth[0, 2:])) and np.all(np.isnan(depth[1]))  # NaN, inf, 0 and < 0 are invalid


def test_depth_16uc1_is_millimetres_and_zero_is_invalid(msgs: Msgs) -> None:
    img = np.array([[1500, 0, 1], [65535, 800, 0]], dtype="<u2")
    depth = depth_from_image(msgs.image(img.tobytes(), 2, 3, "16UC1", 6))
    np.testing.assert_allclose(depth, [[1.5, np.nan, 0.001], [65.535, 0.8, np.nan]])


def test_depth_rows_from_step_with_padding(msgs: Msgs) -> None:
    img = np.arange(1, 13, dtype="<f4").reshape(3, 4) / 10
    pad = np.full((3, 8), 0xFF, dtype=np.uint8)  # 8 bytes of padding after each 16-byte row
    data = np.hstack([img.view(np.uint8).reshape(3, 16), pad]).tobytes()
    depth = depth_from_image(msgs.image(data, 3, 4, "32FC1", 24))
    np.testing.assert_allclose(depth, img, rtol=1e-7)
    # 16UC1 with an odd padding
    mm = np.array([[100, 200, 300], [400, 500, 600]], dtype="<u2")
    data = np.hstack([mm.view(np.uint8).reshape(2, 6), np.full((2, 3), 7, np.uint8)]).tobytes()
    np.testing.assert_allclose(depth_from_image(msgs.image(data, 2, 3, "16UC1", 9)), mm / 1000.0)


@pytest.mark.parametrize("encoding,dtype", [("32FC1", ">f4"), ("16UC1", ">u2")])
def test_depth_big_endian(msgs: Msgs, encoding: str, dtype: str) -> None:
    img = np.array([[1000, 2500], [300, 4000]], dtype=float)
    if encoding == "32FC1":
        img = img / 1000
    raw = img.astype(dtype)
    depth = depth_from_image(msgs.image(raw.tobytes(), 2, 2, encoding, 2 * raw.itemsize, big=True))
    expected = img / 1000 if encoding == "16UC1" else img
    np.testing.assert_allclose(depth, expected, rtol=1e-7)
    # read as little-endian the same bytes are something else: the flag matters
    wrong = depth_from_image(msgs.image(raw.tobytes(), 2, 2, encoding, 2 * raw.itemsize, big=False))
    assert not np.allclose(np.nan_to_num(wrong), expected)


def test_depth_errors(msgs: Msgs) -> None:
    good = np.ones((2, 3), dtype="<f4").tobytes()
    with pytest.raises(InvalidInput, match="rgb8"):
        depth_from_image(msgs.image(bytes(18), 2, 3, "rgb8", 9))
    with pytest.raises(InvalidInput, match="truncated"):
        depth_from_image(msgs.image(good[:-4], 2, 3, "32FC1", 12))
    with pytest.raises(InvalidInput, match="step 8 is shorter than a row"):
        depth_from_image(msgs.image(good, 2, 3, "32FC1", 8))
    with pytest.raises(InvalidInput, match="no pixels"):
        depth_from_image(msgs.image(b"", 2, 0, "32FC1", 0))
    with pytest.raises(InvalidInput, match="no pixels"):
        depth_from_image(msgs.image(b"", 0, 3, "32FC1", 12))


# --- camera info -------------------------------------------------------------------------------------------


def test_intrinsics(msgs: Msgs) -> None:
    k = intrinsics(msgs.camera_info(240, 320, K), (240, 320))
    np.testing.assert_array_equal(k, np.array(K).reshape(3, 3))


def test_intrinsics_errors(msgs: Msgs) -> None:
    with pytest.raises(InvalidInput, match="focal length"):
        intrinsics(msgs.camera_info(240, 320, [0.0] * 9), (240, 320))
    with pytest.raises(InvalidInput, match="320x240"):
        intrinsics(msgs.camera_info(240, 320, K), (480, 640))
    bad = list(K)
    bad[4] = math.nan
    with pytest.raises(InvalidInput, match="finite"):
        intrinsics(msgs.camera_info(240, 320, bad), (240, 320))


# --- poses -------------------------------------------------------------------------------------------------


def test_pose_matrix(msgs: Msgs) -> None:
    q = [0.1, -0.2, 0.3, math.sqrt(1 - 0.14)]
    t = pose_matrix(msgs.pose([0.4, -0.5, 0.6], q))
    np.testing.assert_allclose(t[:3, :3], quat_to_matrix(q), atol=1e-15)
    np.testing.assert_array_equal(t[:3, 3], [0.4, -0.5, 0.6])
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])
    # within the tolerance a quaternion is normalised
    t = pose_matrix(msgs.pose([0, 0, 0], [0.0, 0.0, 0.0, 1.0005]))
    np.testing.assert_allclose(t[:3, :3], np.eye(3), atol=1e-15)


def test_pose_matrix_errors(msgs: Msgs) -> None:
    with pytest.raises(InvalidInput, match="grasp 3 has a non-finite value"):
        pose_matrix(msgs.pose([0, math.nan, 0], [0, 0, 0, 1]), "grasp 3")
    with pytest.raises(InvalidInput, match="non-finite"):
        pose_matrix(msgs.pose([0, 0, 0], [0, 0, math.inf, 1]))
    with pytest.raises(InvalidInput, match="zero quaternion"):
        pose_matrix(msgs.pose([0, 0, 0], [0, 0, 0, 0]))
    with pytest.raises(InvalidInput, match="not unit length"):
        pose_matrix(msgs.pose([0, 0, 0], [0, 0, 0, 2.0]))


def test_grasps_in_the_base_frame(msgs: Msgs) -> None:
    arr = msgs.pose_array("base_link", [msgs.pose([0.5, 0.1, 0.05], [1, 0, 0, 0])])
    (t,) = grasps_from_pose_array(arr, CFG)
    np.testing.assert_allclose(t, pose_to_matrix([0.5, 0.1, 0.05, 1, 0, 0, 0]), atol=1e-15)


@pytest.mark.parametrize("frame", ["camera_depth_optical_frame", "/camera_depth_optical_frame"])
def test_grasps_in_the_camera_frame_are_moved_to_base(msgs: Msgs, frame: str) -> None:
    arr = msgs.pose_array(frame, [msgs.pose([0.1, 0.2, 0.7], [0, 0, 0, 1])])
    (t,) = grasps_from_pose_array(arr, CFG)
    # the camera is at (0.5, 0, 0.9) turned by pi about x: optical y = -base y, optical z = -base z
    np.testing.assert_allclose(t[:3, 3], [0.6, -0.2, 0.2], atol=1e-12)
    np.testing.assert_allclose(t[:3, :3], rot_x(math.pi), atol=1e-12)


def test_grasps_errors_for_the_whole_request(msgs: Msgs) -> None:
    with pytest.raises(InvalidInput, match="no grasp candidates"):
        grasps_from_pose_array(msgs.pose_array("base_link", []), CFG)
    with pytest.raises(InvalidInput, match="unknown frame 'tool0'"):
        grasps_from_pose_array(msgs.pose_array("tool0", [msgs.pose([0, 0, 0], [0, 0, 0, 1])]), CFG)


def test_a_bad_candidate_among_good_ones(msgs: Msgs) -> None:
    poses = [msgs.pose([0.5, 0.0, 0.1], [1, 0, 0, 0]), msgs.pose([0.5, 0.0, 0.1], [0, 0, 0, 0]),
             msgs.pose([0.4, 0.1, 0.1], [0, 1, 0, 0])]
    out = grasps_from_pose_array(msgs.pose_array("base_link", poses), CFG)
    assert len(out) == 3
    assert isinstance(out[1], InvalidInput) and "candidate 1" in str(out[1])
    assert out[1].status == Status.INVALID_INPUT
    assert isinstance(out[0], np.ndarray) and isinstance(out[2], np.ndarray)
    np.testing.assert_allclose(out[2][:3, 3], [0.4, 0.1, 0.1])


# --- output messages ---------------------------------------------------------------------------------------


def motion() -> Trajectory:
    q0 = np.array([0.0, -1.2, 1.4, -1.77, -1.57, 0.0])
    q1 = np.array([1.2, -1.4, 1.2, -1.37, -1.57, 0.3])
    h, dt = 100, 0.008
    tau = np.linspace(0.0, 1.0, h + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / (h * dt)
    return make_consistent(q0 + np.outer(s, q1 - q0), np.outer(ds, q1 - q0), dt)


def seconds(d: Any) -> float:
    return d.sec + d.nanosec * 1e-9


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_trajectory_msg(backend: str) -> None:
    traj = motion()
    msg = trajectory_msg(traj, CFG_PREFIX.prefixed_joint_names, BACKENDS[backend])
    assert list(msg.joint_names) == ["ur_shoulder_pan_joint", "ur_shoulder_lift_joint", "ur_elbow_joint",
                                     "ur_wrist_1_joint", "ur_wrist_2_joint", "ur_wrist_3_joint"]
    assert seconds(msg.header.stamp) == 0.0  # start now
    assert len(msg.points) == traj.horizon + 1
    times = np.array([seconds(p.time_from_start) for p in msg.points])
    assert times[0] == 0.0
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times, traj.times, atol=1e-9)
    assert times[-1] == pytest.approx(0.8)
    for i in (0, 37, traj.horizon):
        np.testing.assert_array_equal(np.asarray(msg.points[i].positions), traj.q[i])
        np.testing.assert_array_equal(np.asarray(msg.points[i].velocities), traj.v[i])
    assert np.all(np.asarray(msg.points[-1].velocities) == 0.0)
    assert len(msg.points[-1].accelerations) == 0


def outcome() -> PlanOutcome:
    traj = motion()
    grasp = pose_to_matrix([0.5, 0.1, 0.05, 1.0, 0.0, 0.0, 0.0])
    place = pose_to_matrix([0.0, 0.55, 0.25, 0.0, 1.0, 0.0, 0.0])
    good = CandidateOutcome(index=1, status=Status.SUCCESS, trajectory=traj, planning_time=0.3,
                            grasp_rotation=0.2, place_rotation=-1.0, grasp_pose=grasp, place_pose=place,
                            baseline_duration=2.5, lower_bound=0.6, check=CheckReport(ok=True))
    bad = CandidateOutcome(index=0, status=Status.IK_FAILED, message="no IK solution for the grasp",
                           planning_time=0.01)
    return PlanOutcome(success=True, message="planned", chosen=1, candidates=(bad, good), planning_time=0.42)


def check_plan_result(msg: Any, executed: bool = False, message: str = "planned") -> None:
    assert bool(msg.success) is True
    assert msg.message == message
    assert msg.grasp_index == 1
    assert msg.header.frame_id == "base_link"
    assert msg.header.stamp.sec == 1_700_000_000 and msg.header.stamp.nanosec == 250_000_000
    assert msg.grasp_pose.position.x == pytest.approx(0.5)
    assert msg.grasp_pose.orientation.x == pytest.approx(1.0)
    assert msg.place_pose.position.y == pytest.approx(0.55)
    assert msg.place_pose.orientation.y == pytest.approx(1.0)
    assert msg.duration == pytest.approx(0.8)
    assert msg.planning_time == pytest.approx(0.42)
    assert bool(msg.executed) is executed
    assert len(msg.trajectory.points) == 101
    assert msg.trajectory.joint_names[0] == "ur_shoulder_pan_joint"
    assert np.all(np.asarray(msg.trajectory.points[-1].velocities) == 0.0)
    assert [c.index for c in msg.candidates] == [0, 1]
    assert [c.status for c in msg.candidates] == [Status.IK_FAILED, Status.SUCCESS]
    assert msg.candidates[0].message == "no IK solution for the grasp"
    assert msg.candidates[0].duration == 0.0
    assert msg.candidates[1].duration == pytest.approx(0.8)
    assert msg.candidates[1].place_rotation == pytest.approx(-1.0)
    assert msg.candidates[1].baseline_duration == pytest.approx(2.5)
    assert msg.candidates[1].lower_bound == pytest.approx(0.6)


STAMP = 1_700_000_000_250_000_000


def test_plan_result_msg_with_rclpy_classes() -> None:
    from gomp_interfaces.msg import PlanResult

    msg = plan_result_msg(outcome(), CFG_PREFIX, STAMP, rclpy_types)
    assert isinstance(msg, PlanResult)
    check_plan_result(msg)
    back = deserialize_message(serialize_message(msg), PlanResult)
    check_plan_result(back)


def test_plan_result_msg_with_the_rosbags_typestore() -> None:
    store = make_typestore()
    msg = plan_result_msg(outcome(), CFG_PREFIX, STAMP, rosbags_types, executed=True, message="sent")
    check_plan_result(msg, executed=True, message="sent")
    raw = store.serialize_cdr(msg, "gomp_interfaces/msg/PlanResult")
    back = store.deserialize_cdr(raw, "gomp_interfaces/msg/PlanResult")
    check_plan_result(back, executed=True, message="sent")
    # the bag's bytes are what the live node's classes read
    from gomp_interfaces.msg import PlanResult

    live = deserialize_message(bytes(raw), PlanResult)
    check_plan_result(live, executed=True, message="sent")
    np.testing.assert_array_equal(np.asarray(live.trajectory.points[50].positions),
                                  np.asarray(back.trajectory.points[50].positions))


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_plan_result_msg_for_a_failure(backend: str) -> None:
    bad = CandidateOutcome(index=0, status=Status.INFEASIBLE, message="no feasible horizon")
    failed = PlanOutcome(success=False, message="no candidate planned", chosen=-1, candidates=(bad,),
                         planning_time=2.0)
    msg = plan_result_msg(failed, CFG, 0, BACKENDS[backend])
    assert not msg.success
    assert msg.grasp_index == -1
    assert msg.duration == 0.0
    assert len(msg.trajectory.points) == 0
    assert msg.grasp_pose.orientation.w == 1.0
    assert [c.status for c in msg.candidates] == [Status.INFEASIBLE]
    assert msg.candidates[0].message == "no feasible horizon"


# --- bad input refused up front, naming the field ------------------------------------------------------------


@pytest.mark.parametrize("index,value,pattern", [
    (2, math.inf, r"k\[0\]\[2\] not finite"), (5, math.inf, r"k\[1\]\[2\] not finite"),
    (5, -math.inf, r"k\[1\]\[2\] not finite"), (1, -math.inf, r"k\[0\]\[1\] not finite"),
    (8, -5.0, r"k\[2\]\[2\] must be 1"), (8, 0.0, r"k\[2\]\[2\] must be 1"), (1, 3.0, r"k\[0\]\[1\] must be 0"),
    (3, 0.5, r"k\[1\]\[0\] must be 0"), (6, 1.0, r"k\[2\]\[0\] must be 0"), (7, -1.0, r"k\[2\]\[1\] must be 0"),
    (0, -300.0, "focal length"), (4, 0.0, "focal length"), (2, 1e6, "principal point"),
    (5, -1.0, "principal point"), (5, 1e308, "principal point"),
])
def test_intrinsics_refuse_what_is_not_a_pinhole_matrix(msgs: Msgs, index: int, value: float, pattern: str) -> None:
    k = list(K)
    k[index] = value
    with pytest.raises(InvalidInput, match=pattern):
        intrinsics(msgs.camera_info(240, 320, k), (240, 320))


def test_image_geometry_is_checked_before_any_pixel(msgs: Msgs) -> None:
    good = np.ones((2, 3), dtype="<f4").tobytes()
    with pytest.raises(InvalidInput, match="too long"):
        depth_from_image(msgs.image(good + bytes(4), 2, 3, "32FC1", 12))
    with pytest.raises(InvalidInput, match="step 100000 is longer than a row"):
        depth_from_image(msgs.image(good, 2, 3, "32FC1", 100000))
    with pytest.raises(InvalidInput, match="too large"):
        depth_from_image(msgs.image(good, 2, 10_000_000, "32FC1", 12))
    with pytest.raises(InvalidInput, match="too large"):
        depth_from_image(msgs.image(good, 5000, 5000, "32FC1", 20000))
    with pytest.raises(InvalidInput, match="encoding ''"):
        depth_from_image(msgs.image(good, 2, 3, "", 12))


@pytest.mark.parametrize("p,q,pattern", [
    ([1e308, 0, 0], [0, 0, 0, 1], r"x=1e\+308 m is outside the workspace"),
    ([0, -6.0, 0], [0, 0, 0, 1], "y=-6 m is outside the workspace"),
    ([0, 0, 0], [1e308, 0, 0, 1], "not unit length"),
    ([0, 0, 0], [0, 0, -1e308, 1e308], "not unit length"),
    ([0, 0, -math.inf], [0, 0, 0, 1], "non-finite"),
])
def test_poses_beyond_the_workspace_or_absurd_are_refused(msgs: Msgs, p: list, q: list, pattern: str) -> None:
    with pytest.raises(InvalidInput, match=pattern):
        pose_matrix(msgs.pose(p, q), "candidate 0")


def test_a_camera_frame_grasp_beyond_the_workspace_in_base_is_refused(msgs: Msgs) -> None:
    # 4.9 m along the optical x axis is within the bound in the camera frame, x = 5.4 m in base
    arr = msgs.pose_array("camera_depth_optical_frame", [msgs.pose([4.9, 0.0, 0.5], [1, 0, 0, 0])])
    (err,) = grasps_from_pose_array(arr, CFG)
    assert isinstance(err, InvalidInput) and "outside the workspace" in str(err)
