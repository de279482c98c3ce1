"""``gomp_planner``: the planning node (a thin adapter around the core; see ``../shared/spec``).

Inputs: the depth image and camera info (sensor-data QoS), /joint_states, and /grasp_candidates (each
PoseArray plans once against the latest depth image). Service ~/plan_pick for an orchestrator. Outputs: the
chosen trajectory on the UR driver's topic (only when the robot is at its start), ~/result always,
~/markers for RViz. Every subscription takes raw bytes and deserializes them itself, so garbage on a topic
is a warning, not a crash.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from gomp_interfaces.msg import PlanResult
from gomp_interfaces.srv import PlanPick
from gomp_ros.config import PlannerConfig
from gomp_ros.convert import plan_request, plan_result_msg, stamp_ns, trajectory_msg
from gomp_ros.markers import plan_markers
from gomp_ros.params import NODE_NAME, ParameterError, validate
from gomp_ros.pool import PlannerPool
from gomp_ros.request import PlanRequest, failed, plan
from gomp_ros.results import InvalidInput, PlanOutcome, Status
from gomp_ros.robot import RobotModel
from gomp_ros.ros_params import current_values, declare_all, with_changes
from gomp_ros.rosmsg import ros_type

TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_INFO = "/camera/depth/camera_info"
TOPIC_GRASPS = "/grasp_candidates"
TOPIC_JOINTS = "/joint_states"
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
WARN_PERIOD = 2.0  # s between repeats of the same warning
EXECUTOR_THREADS = 6  # requests waiting for the planner each hold one; inputs and parameters use the rest


class _Latest:
    """The latest valid message of a topic and when it arrived (monotonic s)."""

    def __init__(self) -> None:
        self.msg: Any = None
        self.arrival = -np.inf
        self.lock = threading.Lock()

    def set(self, msg: Any) -> None:
        with self.lock:
            self.msg, self.arrival = msg, time.monotonic()

    def get(self) -> tuple[Any, float]:
        with self.lock:
            return self.msg, self.arrival


class GompPlanner(Node):
    """The planning node. Raises ParameterError at construction for invalid parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare_all(self)
        self.cfg = PlannerConfig.from_params(current_values(self))
        self.pool = PlannerPool(self.cfg)
        self.model = RobotModel(joint_names=self.cfg.joint_names, tcp_offset=self.cfg.tcp_offset)
        self._cfg_lock = threading.Lock()
        self._plan_lock = threading.Lock()
        self.depth, self.info, self.joints = _Latest(), _Latest(), _Latest()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # one reentrant group: a request's callback notes its arrival at once (depth age and budget count
        # from then) and waits for the planning lock itself, so inputs keep flowing meanwhile
        inputs = ReentrantCallbackGroup()
        raw = dict(raw=True, callback_group=inputs)
        self.create_subscription(Image, TOPIC_DEPTH, self._on_depth, qos_profile_sensor_data, **raw)
        self.create_subscription(CameraInfo, TOPIC_INFO, self._on_info, qos_profile_sensor_data, **raw)
        self.create_subscription(JointState, TOPIC_JOINTS, self._on_joints, qos_profile_sensor_data, **raw)
        self.create_subscription(PoseArray, TOPIC_GRASPS, self._on_grasps, QoSProfile(depth=10), **raw)
        self.traj_pub = self.create_publisher(JointTrajectory, TOPIC_TRAJECTORY, 10)
        self.result_pub = self.create_publisher(PlanResult, "~/result", 10)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 10)
        self.create_service(PlanPick, "~/plan_pick", self._on_plan_pick, callback_group=inputs)
        summary = ", ".join(f"{k}={v}" for k, v in sorted(current_values(self).items()))
        self.get_logger().info(f"ready: {self.pool.size} planning workers; parameters: {summary}")

    # --- parameters ---------------------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        try:
            cfg = PlannerConfig.from_params(validate(with_changes(self, params)))
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._cfg_lock:
            self.cfg = cfg
            self.model = RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset)
        return SetParametersResult(successful=True)

    # --- inputs ----------------------------------------------------------------------------------------
    def _decode(self, raw: bytes, cls: type, topic: str) -> Any:
        try:
            return deserialize_message(raw, cls)
        except Exception as exc:  # garbage bytes: rclpy raises several kinds
            self.get_logger().warn(f"{topic}: dropped a message that does not deserialize as {cls.__name__} "
                                   f"({len(raw)} bytes: {type(exc).__name__})",
                                   throttle_duration_sec=WARN_PERIOD)
            return None

    def _on_depth(self, raw: bytes) -> None:
        msg = self._decode(raw, Image, TOPIC_DEPTH)
        if msg is not None:
            self.depth.set(msg)

    def _on_info(self, raw: bytes) -> None:
        msg = self._decode(raw, CameraInfo, TOPIC_INFO)
        if msg is not None:
            self.info.set(msg)

    def _on_joints(self, raw: bytes) -> None:
        msg = self._decode(raw, JointState, TOPIC_JOINTS)
        if msg is not None:
            self.joints.set(msg)

    def _on_grasps(self, raw: bytes) -> None:
        arrival = time.monotonic()
        msg = self._decode(raw, PoseArray, TOPIC_GRASPS)
        cfg = self._config()
        if msg is None:
            outcome = failed(f"{TOPIC_GRASPS}: the message does not deserialize as a PoseArray", 0,
                             time.perf_counter())
            self._publish_result(outcome, cfg, 0, executed=False, message=None)
            return
        self._handle(msg, None, None, None, cfg.time_budget, True, arrival)

    def _on_plan_pick(self, request: PlanPick.Request, response: PlanPick.Response) -> PlanPick.Response:
        arrival = time.monotonic()
        cfg = self._config()
        budget = request.time_budget if np.isfinite(request.time_budget) and request.time_budget > 0 \
            else cfg.time_budget
        depth = request.depth if request.depth.width > 0 else None
        info = request.camera_info if request.camera_info.width > 0 else None
        place = request.place if request.place.header.frame_id else None
        response.result = self._handle(request.grasps, depth, info, place, budget, request.execute, arrival)
        return response

    def _config(self) -> PlannerConfig:
        with self._cfg_lock:
            return self.cfg

    # --- planning --------------------------------------------------------------------------------------
    def _scene(self, grasps: Any, depth: Any, info: Any, place: Any, cfg: PlannerConfig,
               arrival: float) -> PlanRequest:
        """The request's scene from its own data or the latest topic data; InvalidInput if unusable."""
        if depth is None:
            depth, when = self.depth.get()
            if depth is None:
                raise InvalidInput(f"no depth image received on {TOPIC_DEPTH}")
            age = arrival - when
            if age > cfg.max_depth_age:
                raise InvalidInput(f"the latest depth image is {age:.2f} s old (planner.max_depth_age "
                                   f"{cfg.max_depth_age:.2f} s)")
        if info is None:
            info, _ = self.info.get()
            if info is None:
                raise InvalidInput(f"no camera_info received on {TOPIC_INFO}")
        return plan_request(depth, info, grasps, cfg, place)

    def _handle(self, grasps: Any, depth: Any, info: Any, place: Any, budget: float, execute: bool,
                arrival: float) -> PlanResult:
        t0 = time.perf_counter() - (time.monotonic() - arrival)
        cfg = self._config()
        n = len(grasps.poses)
        req: PlanRequest | None = None
        try:
            req = self._scene(grasps, depth, info, place, cfg, arrival)
        except InvalidInput as exc:
            outcome = failed(str(exc), n, t0)
        except Exception as exc:  # anything else a malformed request trips over: still an answer
            outcome = failed(f"invalid request: {type(exc).__name__}: {exc}", n, t0)
        else:
            remaining = budget - (time.perf_counter() - t0)
            if remaining > 0 and self._plan_lock.acquire(timeout=remaining):
                try:
                    outcome = plan(self.pool, req, cfg, budget=budget, t0=t0)
                except Exception as exc:  # a core bug costs this request, not the node
                    self.get_logger().error(f"planning failed: {type(exc).__name__}: {exc}")
                    outcome = failed(f"internal error: {type(exc).__name__}: {exc}", n, t0, Status.WORKER_FAILED)
                finally:
                    self._plan_lock.release()
            else:
                outcome = failed("the time budget ran out waiting for the previous request", n, t0,
                                 Status.TIMED_OUT)
        grasp_list = req.grasps if req is not None else None
        executed, note = False, None
        if outcome.success and execute:
            executed, why = self._execute(outcome, cfg)
            note = f"{outcome.message}; executed" if executed else f"{outcome.message}; not executed: {why}"
        elif outcome.success:
            note = f"{outcome.message}; not executed (execute is false)"
        if not outcome.success:
            self.get_logger().warn(f"plan failed: {outcome.message}", throttle_duration_sec=WARN_PERIOD)
        return self._publish_result(outcome, cfg, stamp_ns(grasps.header), executed, note, grasp_list)

    def _execute(self, outcome: PlanOutcome, cfg: PlannerConfig) -> tuple[bool, str]:
        """Publish the chosen trajectory unless /joint_states puts the robot farther than
        ``planner.start_tolerance`` from its first point (or lacks its joints). Without any joint state
        there is nothing to compare with, and it is published."""
        traj = outcome.best.trajectory
        joints, _ = self.joints.get()
        if joints is None:
            # nothing to compare with (no driver publishing joint states): the controller decides
            self.traj_pub.publish(trajectory_msg(traj, cfg.prefixed_joint_names, ros_type))
            return True, ""
        names = cfg.prefixed_joint_names
        pos = dict(zip(joints.name, joints.position, strict=False))
        missing = [j for j in names if j not in pos]
        if missing:
            return False, f"{TOPIC_JOINTS} lacks joints {', '.join(missing)}"
        q = np.array([pos[j] for j in names])
        dist = float(np.max(np.abs(q - traj.q[0])))
        if not np.isfinite(dist) or dist > cfg.start_tolerance:
            return False, (f"the robot is {dist:.3f} rad from the trajectory's start "
                           f"(planner.start_tolerance {cfg.start_tolerance} rad)")
        self.traj_pub.publish(trajectory_msg(traj, names, ros_type))
        return True, ""

    def _publish_result(self, outcome: PlanOutcome, cfg: PlannerConfig, stamp: int, executed: bool,
                        message: str | None, grasps: list | None = None) -> PlanResult:
        result = plan_result_msg(outcome, cfg, stamp, ros_type, executed=executed, message=message)
        self.result_pub.publish(result)
        try:
            poses = [g if isinstance(g, np.ndarray) else None for g in grasps] if grasps else None
            self.marker_pub.publish(plan_markers(outcome, cfg, self.model, poses))
        except Exception as exc:  # markers are a view; never let them cost a result
            self.get_logger().warn(f"markers: {exc}", throttle_duration_sec=WARN_PERIOD)
        return result

    def close(self) -> None:
        self.pool.close()


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM; exit 0 then, 2 for invalid parameters.

    The signals are handled here, not by rclpy: the handler only sets an event that the spinning loop
    checks, so a stop is never lost in a busy executor, and it works when the shell started the node with
    SIGINT ignored (a background job).
    """
    args = sys.argv if argv is None else argv
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # e.g. an unparsable --params-file
        print(f"gomp_planner: cannot start ROS 2: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    code = 0
    try:
        node = GompPlanner()
        executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown(timeout_sec=5.0)
    except ParameterError as exc:
        print(f"gomp_planner: invalid parameter: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.get_logger().info("stopping: closing the planning workers")
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
