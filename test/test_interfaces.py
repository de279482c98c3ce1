"""gomp_interfaces as built by make venv: the contract's fields, CDR round trips and a real service call."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import pytest
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Pose, PoseArray
from helpers import UR_JOINTS
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from gomp_interfaces.msg import CandidateResult, PlanResult
from gomp_interfaces.srv import PlanPick

INTERFACES = Path(__file__).resolve().parents[1] / "gomp_interfaces"

# The minimum fields of INTERFACE.md, as rosidl names their types.
PLAN_RESULT_FIELDS = {
    "header": "std_msgs/Header",
    "success": "boolean",
    "message": "string",
    "grasp_index": "int32",
    "grasp_pose": "geometry_msgs/Pose",
    "duration": "double",
    "planning_time": "double",
    "executed": "boolean",
    "trajectory": "trajectory_msgs/JointTrajectory",
    "candidates": "sequence<gomp_interfaces/CandidateResult>",
    "approach": "trajectory_msgs/JointTrajectory",
    "approach_duration": "double",
}
CANDIDATE_RESULT_FIELDS = {
    "index": "int32",
    "status": "uint8",
    "duration": "double",
    "planning_time": "double",
    "grasp_rotation": "double",
    "message": "string",
    "approach_duration": "double",
}
PLAN_PICK_REQUEST_FIELDS = {
    "grasps": "geometry_msgs/PoseArray",
    "depth": "sensor_msgs/Image",
    "camera_info": "sensor_msgs/CameraInfo",
    "place": "geometry_msgs/PoseStamped",
    "execute": "boolean",
    "time_budget": "double",
    "start": "sensor_msgs/JointState",
    "approach": "boolean",
}
PLAN_PICK_RESPONSE_FIELDS = {"result": "gomp_interfaces/PlanResult"}

# success, IK failed, start in collision, infeasible, timed out, pruned, invalid input
STATUS_NAMES = (
    "STATUS_SUCCESS",
    "STATUS_IK_FAILED",
    "STATUS_START_IN_COLLISION",
    "STATUS_INFEASIBLE",
    "STATUS_TIMED_OUT",
    "STATUS_PRUNED",
    "STATUS_INVALID_INPUT",
)



@pytest.mark.parametrize(
    ("msg_type", "expected"),
    [
        (PlanResult, PLAN_RESULT_FIELDS),
        (CandidateResult, CANDIDATE_RESULT_FIELDS),
        (PlanPick.Request, PLAN_PICK_REQUEST_FIELDS),
        (PlanPick.Response, PLAN_PICK_RESPONSE_FIELDS),
    ],
    ids=["PlanResult", "CandidateResult", "PlanPick.Request", "PlanPick.Response"],
)
def test_contract_fields_have_their_types(msg_type, expected):
    fields = msg_type.get_fields_and_field_types()
    wrong = {name: fields.get(name) for name, kind in expected.items() if fields.get(name) != kind}
    assert not wrong, f"{msg_type.__name__}: fields missing or of another type: {wrong}"


def test_status_constants_are_distinct_uint8():
    values = {}
    for name in STATUS_NAMES:
        assert hasattr(CandidateResult, name), f"CandidateResult has no constant {name}"
        values[name] = getattr(CandidateResult, name)
    assert all(isinstance(v, int) and 0 <= v <= 255 for v in values.values()), values
    assert len(set(values.values())) == len(values), f"status constants collide: {values}"
    assert CandidateResult.STATUS_SUCCESS == 0, "success is the zero-initialized status"


def test_message_files_are_the_installed_ones():
    """The venv's gomp_interfaces was built from these sources (make venv re-runs when they change)."""
    import gomp_interfaces

    share = Path(sys.prefix) / "share" / "gomp_interfaces"
    for rel in ("msg/PlanResult.msg", "msg/CandidateResult.msg", "srv/PlanPick.srv"):
        installed = share / rel
        assert installed.is_file(), f"{installed} missing: gomp_interfaces is not installed in {sys.prefix}"
        assert installed.read_text() == (INTERFACES / rel).read_text(), f"{rel} changed: run make venv"
    assert Path(gomp_interfaces.__file__).is_relative_to(Path(sys.prefix)), gomp_interfaces.__file__


def _sample_result(n_candidates: int = 3) -> PlanResult:
    result = PlanResult()
    result.header.stamp.sec = 12
    result.header.stamp.nanosec = 345_000_000
    result.header.frame_id = "base_link"
    result.success = True
    result.message = ""
    result.grasp_index = 1
    result.grasp_pose = Pose()
    result.grasp_pose.position.x = 0.5
    result.grasp_pose.position.z = 0.05
    result.grasp_pose.orientation.x = 1.0
    result.grasp_pose.orientation.w = 0.0
    result.duration = 0.72
    result.planning_time = 0.35
    result.executed = False
    traj = JointTrajectory()
    traj.joint_names = list(UR_JOINTS)
    for i in range(3):
        point = JointTrajectoryPoint()
        point.positions = [0.1 * i + 0.01 * j for j in range(6)]
        point.velocities = [0.0 if i in (0, 2) else 0.5] * 6
        point.accelerations = [1.0 - i] * 6
        point.time_from_start = Duration(sec=0, nanosec=8_000_000 * i)
        traj.points.append(point)
    result.trajectory = traj
    for i in range(n_candidates):
        cand = CandidateResult()
        cand.index = i
        cand.status = CandidateResult.STATUS_SUCCESS if i == 1 else CandidateResult.STATUS_INFEASIBLE
        cand.duration = 0.72 if i == 1 else 0.0
        cand.planning_time = 0.1 * (i + 1)
        cand.grasp_rotation = -0.3 + 0.2 * i
        cand.message = "" if i == 1 else f"candidate {i}: no feasible horizon"
        result.candidates.append(cand)
    return result


def test_plan_result_round_trips_through_cdr():
    original = _sample_result()
    data = serialize_message(original)
    assert isinstance(data, bytes) and len(data) > 200
    copy = deserialize_message(data, PlanResult)
    assert copy == original
    assert [c.index for c in copy.candidates] == [0, 1, 2]
    assert copy.candidates[2].message == "candidate 2: no feasible horizon"
    assert list(copy.trajectory.points[1].velocities) == [0.5] * 6
    assert copy.trajectory.points[2].time_from_start.nanosec == 16_000_000
    # and the comparison is not vacuous
    copy.candidates[0].status = CandidateResult.STATUS_PRUNED
    assert copy != original


def test_rosbags_reads_what_rclpy_writes_with_the_msg_definitions():
    """gomp_replay writes bags with rosbags from these .msg files; rclpy and rosbags must agree on CDR."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ("CandidateResult", "PlanResult"):
        text = (INTERFACES / "msg" / f"{name}.msg").read_text()
        types.update(get_types_from_msg(text, f"gomp_interfaces/msg/{name}"))
    store.register(types)

    original = _sample_result()
    # rosbags 0.11 misreads rclpy's CDR of an empty float64[] (alignment padding, see NOTES.md): fill them.
    for point in original.trajectory.points:
        point.effort = [0.0] * 6
    decoded = store.deserialize_cdr(serialize_message(original), "gomp_interfaces/msg/PlanResult")
    assert decoded.grasp_index == 1 and decoded.success is True
    assert [c.status for c in decoded.candidates] == [c.status for c in original.candidates]
    assert math.isclose(decoded.candidates[2].grasp_rotation, 0.1)
    assert decoded.trajectory.joint_names == UR_JOINTS
    expected = list(original.trajectory.points[1].positions)
    assert decoded.trajectory.points[1].positions.tolist() == pytest.approx(expected)
    # and back: rosbags' bytes deserialize in rclpy to the same message
    raw = store.serialize_cdr(decoded, "gomp_interfaces/msg/PlanResult")
    assert deserialize_message(bytes(raw), PlanResult) == original


SERVER = textwrap.dedent(
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from gomp_interfaces.msg import CandidateResult
    from gomp_interfaces.srv import PlanPick


    def handle(request, response):
        n = len(request.grasps.poses)
        response.result.header = request.grasps.header
        response.result.success = n > 0
        response.result.message = f"{n} grasps, execute={request.execute}, budget={request.time_budget}"
        response.result.grasp_index = n - 1
        if n:
            response.result.grasp_pose = request.grasps.poses[-1]
        for i in range(n):
            response.result.candidates.append(
                CandidateResult(index=i, status=CandidateResult.STATUS_PRUNED, message=f"cand {i}"))
        return response


    def main():
        rclpy.init(args=sys.argv)
        node = Node("plan_pick_test_server")
        node.create_service(PlanPick, sys.argv[1], handle)
        print("READY", flush=True)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()


    main()
    """
)


def test_plan_pick_service_call_between_two_processes(tmp_path):
    script = tmp_path / "plan_pick_server.py"
    script.write_text(SERVER)
    service = f"/plan_pick_test_{uuid.uuid4().hex[:8]}"
    server = subprocess.Popen(
        [sys.executable, str(script), service],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        ready = server.stdout.readline()
        assert ready.strip() == "READY", f"server did not start: {ready!r} {server.stderr.read()}"
        node = rclpy.create_node("plan_pick_test_client", context=context)
        client = node.create_client(PlanPick, service)
        assert client.wait_for_service(timeout_sec=20.0), "PlanPick service not discovered in 20 s"

        request = PlanPick.Request()
        request.grasps = PoseArray()
        request.grasps.header.frame_id = "camera_depth_optical_frame"
        request.grasps.header.stamp.sec = 42
        for x in (0.1, 0.2, 0.3):
            pose = Pose()
            pose.position.x = x
            pose.orientation.w = 1.0
            request.grasps.poses.append(pose)
        request.execute = True
        request.time_budget = 1.5

        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=20.0)
        assert future.done(), "no PlanPick response in 20 s"
        result = future.result().result
        assert result.success is True
        assert result.message == "3 grasps, execute=True, budget=1.5"
        assert result.grasp_index == 2
        assert result.grasp_pose.position.x == pytest.approx(0.3)
        assert result.header.stamp.sec == 42
        assert result.header.frame_id == "camera_depth_optical_frame"
        assert [(c.index, c.status, c.message) for c in result.candidates] == [
            (i, CandidateResult.STATUS_PRUNED, f"cand {i}") for i in range(3)
        ]
        executor.shutdown()
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if server.poll() is None:
            server.send_signal(signal.SIGINT)
        try:
            code = server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
            pytest.fail("server ignored SIGINT for 15 s")
    stderr = server.stderr.read()
    assert code == 0, f"server exited {code} after SIGINT: {stderr}"
