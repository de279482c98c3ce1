"""``gomp_planner``: the planning node (a thin adapter around the core; see ``../shared/spec``).

Inputs: the depth image and camera info, /joint_states, and /grasp_candidates (each PoseArray plans once
against the latest depth image). The depth image and camera info subscriptions take the QoS their
publishers offer (``inputs.py``) unless the standard ``qos_overrides.<topic>.subscription.*`` parameters
fix it, and the process's DDS participant is reached over UDP with large buffers (``transport.py``), so
that large images arrive whole; a request that finds no usable image says why.
Service ~/plan_pick for an orchestrator (with ``approach``: the whole pick, the approach from the start state
down to the grasp planned with the transport; executed, the approach is published and the transport kept
for ``~/execute_transport``, called once the gripper has closed). Outputs: the chosen trajectory on the UR
driver's topic (only when the robot is at its start), ~/result always, ~/markers for RViz, /diagnostics at
1 Hz. Every subscription takes raw bytes and deserializes them itself, so garbage on a topic is a warning,
not a crash.

Threads: one executor thread does only quick work (takes the inputs the moment they arrive, notes each
request with the inputs it will use, answers, parameters, diagnostics); one planning thread plans the
requests in their order of arrival (conversion, height map, the worker pool, the result); one more draws
the markers. A service call is a coroutine that waits for its plan without holding the executor.
"""

from __future__ import annotations

import dataclasses
import gc
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from gomp_interfaces.msg import PlanResult
from gomp_interfaces.srv import PlanPick
from gomp_ros.core.assembly import prepare
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.description import DESCRIPTION_TOPIC, TOPIC, DescriptionError, RobotDescription
from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import MapCache, build_height_map
from gomp_ros.core.params import NODE_NAME, ParameterError, validate
from gomp_ros.core.results import CandidateOutcome, InvalidInput, PlanOutcome, Status, Trajectory
from gomp_ros.core.robot import RobotModel
from gomp_ros.parallel.pool import GRACE, PlannerPool
from gomp_ros.parallel.request import failed, plan
from gomp_ros.ros.convert import diagnostics_msg, plan_request, plan_result_msg, premap, stamp_ns, trajectory_msg
from gomp_ros.ros.health import Level, Report, RequestStats, TopicStats, WorkerStats
from gomp_ros.ros.inputs import MatchedInput
from gomp_ros.ros.markers import plan_markers
from gomp_ros.ros.robot_input import DescriptionInput
from gomp_ros.ros.ros_params import current_values, declare_all, with_changes
from gomp_ros.ros.rosmsg import ros_type
from gomp_ros.ros.transport import Participant, configure

TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_INFO = "/camera/depth/camera_info"
TOPIC_GRASPS = "/grasp_candidates"
TOPIC_JOINTS = "/joint_states"
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
TOPIC_DIAGNOSTICS = "/diagnostics"
WARN_PERIOD = 2.0  # s between repeats of the same warning
DIAGNOSTICS_PERIOD = 1.0  # s
JOINTS_STALE = 1.0  # s without /joint_states before diagnostics warn
# s of a request's budget kept for what follows the plan: the pool's grace to collect answers, building
# and sending the result, the answer's way back (measured 10-100 ms together on the 2-core machine under load)
ANSWER_RESERVE = GRACE + 0.1
IDLE_POLL = 0.005  # s the planning thread waits for a request before it maps the latest depth image
GRAPH_PERIOD = 0.5  # s between looks at the inputs' publishers (their QoS: the subscriptions follow it)
MAINTAIN_PERIOD = 0.1  # s between the idle planning thread's looks at the workers (a dead one replaced)


def _sensor_qos(depth: int) -> QoSProfile:
    """Sensor-data QoS keeping the ``depth`` newest messages, a new profile for each subscription (the QoS
    overrides are applied to it in place). The images keep 1: an older one queued behind the newest is
    never what a request should plan against."""
    q = qos_profile_sensor_data
    return QoSProfile(history=q.history, depth=depth, reliability=q.reliability, durability=q.durability)


class _Latest:
    """The latest valid message of a topic and when it arrived (monotonic s)."""

    def __init__(self) -> None:
        self.msg: Any = None
        self.arrival = -np.inf
        self.lock = threading.Lock()

    def set(self, msg: Any, now: float) -> None:
        with self.lock:
            self.msg, self.arrival = msg, now

    def get(self) -> tuple[Any, float]:
        with self.lock:
            return self.msg, self.arrival


@dataclass
class _Job:
    """A request as it arrived, with the inputs it plans against (noted at its arrival)."""

    grasps: Any
    depth: Any
    info: Any
    place: Any
    budget: float  # s from arrival
    execute: bool
    arrival: float  # time.monotonic()
    depth_age: float | None  # s from the depth image's arrival to the request's; None: its own image
    error: str | None  # why it cannot be planned, decided at arrival (no or stale inputs)
    answer: Callable[[PlanResult], Any] | None  # the service call waiting for it
    start: np.ndarray | None = None  # rad, where the approach starts (a request for the whole pick)


class _MarkerView:
    """Draws the markers of the latest outcome on a thread of its own, so that no request waits for them;
    outcomes that come faster than they are drawn are skipped."""

    def __init__(self, node: GompPlanner) -> None:
        self._node = node
        self._cond = threading.Condition()
        self._latest: tuple | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="markers", daemon=True)
        self._thread.start()

    def show(self, outcome: PlanOutcome, cfg: PlannerConfig, grasps: list | None) -> None:
        with self._cond:
            self._latest = (outcome, cfg, grasps)
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(5.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._latest is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                outcome, cfg, grasps = self._latest
                self._latest = None
            try:
                poses = [g if isinstance(g, np.ndarray) else None for g in grasps] if grasps else None
                self._node.marker_pub.publish(plan_markers(outcome, cfg, self._node.model, poses))
            except Exception as exc:  # markers are a view; never let them cost anything else
                self._node.get_logger().warn(f"markers: {exc}", throttle_duration_sec=WARN_PERIOD)


class GompPlanner(Node):
    """The planning node. Raises ParameterError at construction for invalid parameters."""

    def __init__(self, participant: Participant | None = None, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare_all(self)
        self.cfg = PlannerConfig.from_params(current_values(self))
        self._robot_summary = ""
        # the robot: made ready before the workers start (a new arm's spheres are fitted once, here)
        self.model = self._robot_model(self.cfg, None)
        self.pool = PlannerPool(self.cfg)
        if self.model is not None:
            self.model.point_positions(np.zeros((2, len(self.cfg.joint_names))), [("tcp", (0.0, 0.0, 0.0))])  # warm
        _warm_height_map(self.cfg)
        self._cfg_lock = threading.Lock()
        self.started = time.monotonic()
        self.depth, self.info, self.joints = _Latest(), _Latest(), _Latest()
        self.input_stats = {TOPIC_DEPTH: TopicStats(TOPIC_DEPTH, self.cfg.max_depth_age, what="depth image"),
                            TOPIC_INFO: TopicStats(TOPIC_INFO, self.cfg.max_depth_age, what="camera_info"),
                            TOPIC_JOINTS: TopicStats(TOPIC_JOINTS, JOINTS_STALE, required=False)}
        self.participant = participant
        self.request_stats, self.worker_stats = RequestStats(), WorkerStats()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # reentrant: a service call waiting for its plan (a coroutine) must not keep the inputs out of the
        # wait set, as the node's default mutually exclusive group would
        group = ReentrantCallbackGroup()
        # the camera's topics: matched to their publishers' QoS (inputs.py); the images keep 1, as an older one
        # queued behind the newest is never what a request should plan against
        self.inputs = {topic: MatchedInput(self, cls, topic, callback, _sensor_qos(1), group, self.input_stats[topic])
                       for cls, topic, callback in ((Image, TOPIC_DEPTH, self._on_depth),
                                                    (CameraInfo, TOPIC_INFO, self._on_info))}
        hint = participant.warning if participant is not None else ""
        for topic, matched in self.inputs.items():
            self.input_stats[topic].name = matched.topic  # (as remapped)
            self.input_stats[topic].hint = hint
        joints = self.input_stats[TOPIC_JOINTS]
        events = SubscriptionEventCallbacks(message_lost=lambda info: joints.note_lost(info.total_count))
        for cls, topic, callback, qos, ev in ((JointState, TOPIC_JOINTS, self._on_joints, _sensor_qos(5), events),
                                              (PoseArray, TOPIC_GRASPS, self._on_grasps, QoSProfile(depth=10), None)):
            self.create_subscription(cls, topic, callback, qos, raw=True, event_callbacks=ev, callback_group=group,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.traj_pub = self.create_publisher(JointTrajectory, TOPIC_TRAJECTORY, 10)
        self.result_pub = self.create_publisher(PlanResult, "~/result", 10)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 10)
        self.diag_pub = self.create_publisher(ros_type("diagnostic_msgs/msg/DiagnosticArray"), TOPIC_DIAGNOSTICS, 10)
        self.create_service(PlanPick, "~/plan_pick", self._on_plan_pick, callback_group=group)
        self.description_input = DescriptionInput(self, group, self._robot_names, self._take_description) \
            if self.cfg.description_source == TOPIC else None
        self.create_service(Trigger, "~/execute_transport", self._on_execute_transport, callback_group=group)
        # the transport of the last approach executed, published by ~/execute_transport (once)
        self._kept: tuple[Trajectory, list[str]] | None = None
        self._kept_lock = threading.Lock()
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, callback_group=group)
        self.create_timer(GRAPH_PERIOD, self._refresh_inputs, callback_group=group)
        self._jobs: queue.Queue[_Job | None] = queue.Queue()
        self.maps = MapCache()  # height maps of the latest images: built while idle, taken by the requests
        self._premapped: Any = None  # the depth image last mapped while idle
        self._markers = _MarkerView(self)
        self._planner = threading.Thread(target=self._plan_loop, name="planning", daemon=True)
        self._planner.start()
        self._next_maintain = 0.0
        summary = ", ".join(f"{k}={v}" for k, v in sorted(current_values(self).items()))
        transport = f"; transport: {participant.reason}" if participant is not None else ""
        self.get_logger().info(f"ready: {self.pool.size} planning workers; parameters: {summary}{transport}")
        if participant is not None and participant.warning:
            self.get_logger().warn(participant.warning)

    # --- parameters ---------------------------------------------------------------------------------
    def _robot_model(self, cfg: PlannerConfig, current: RobotModel | None) -> RobotModel | None:
        """The model of ``cfg``'s robot (None without a description), its description made ready (``prepare``)
        and logged when new; ParameterError saying why when it is refused."""
        if cfg.description is None:
            return None
        if current is not None and current.description == cfg.description and current.prefix == cfg.tf_prefix \
                and current.joint_names == tuple(cfg.joint_names):
            return RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset, description=cfg.description,
                              prefix=cfg.tf_prefix)
        try:
            ready = prepare(cfg.description, tuple(cfg.joint_names), cfg.tf_prefix, cfg.tcp_offset)
        except DescriptionError as exc:
            raise ParameterError(f"robot.description_source {cfg.description_source}: {exc}") from exc
        self.get_logger().info(f"robot: {ready.summary}")
        self._robot_summary = ready.summary
        return ready.model

    def _robot_state(self) -> tuple[Level, str]:
        """How the robot stands: its level and what it is (or why there is none), in words."""
        cfg, inp = self._config(), self.description_input
        if cfg.description is not None:
            newer = f"; a newer one on {DESCRIPTION_TOPIC} was refused: {inp.refused}" if inp and inp.refused else ""
            return (Level.WARN if newer else Level.OK), f"{self._robot_summary}{newer}"
        if inp is not None and inp.preparing:
            return Level.WARN, (f"the description from {DESCRIPTION_TOPIC} is being made ready (a new arm's "
                                "spheres are fitted at its first start: seconds)")
        if inp is not None and inp.refused:
            return Level.ERROR, f"the one on {DESCRIPTION_TOPIC} was refused: {inp.refused}"
        return Level.WARN, (f"none yet: nothing has arrived on {DESCRIPTION_TOPIC} (robot.description_source "
                            "topic)")

    def _robot_names(self) -> tuple:
        cfg = self._config()
        return tuple(cfg.joint_names), cfg.tf_prefix, cfg.tcp_offset

    def _take_description(self, description: RobotDescription, ready: Any) -> None:
        """A description from /robot_description, made ready: the next request plans with it."""
        with self._cfg_lock:
            self.cfg = dataclasses.replace(self.cfg, description=description)
            self.model = ready.model
            self._robot_summary = ready.summary

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        current = self._config()
        try:
            cfg = PlannerConfig.from_params(validate(with_changes(self, params)))
            if cfg.description_source != current.description_source:
                raise ParameterError("robot.description_source: cannot change while the node runs (restart it)")
            if cfg.description_source == TOPIC:  # (the one received is kept)
                cfg = dataclasses.replace(cfg, description=current.description)
            model = self._robot_model(cfg, self.model)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._cfg_lock:
            self.cfg = cfg
            self.model = model
        for topic in (TOPIC_DEPTH, TOPIC_INFO):
            self.input_stats[topic].stale_after = cfg.max_depth_age
        return SetParametersResult(successful=True)

    def _config(self) -> PlannerConfig:
        with self._cfg_lock:
            return self.cfg

    # --- inputs (executor thread: quick work only) --------------------------------------------------
    def _decode(self, raw: bytes, cls: type, topic: str) -> Any:
        try:
            return deserialize_message(raw, cls)
        except Exception as exc:  # garbage bytes: rclpy raises several kinds
            self.get_logger().warn(f"{topic}: dropped a message that does not deserialize as {cls.__name__} "
                                   f"({len(raw)} bytes: {type(exc).__name__})",
                                   throttle_duration_sec=WARN_PERIOD)
            return None

    def _take(self, raw: bytes, cls: type, topic: str, latest: _Latest) -> None:
        now = time.monotonic()
        msg = self._decode(raw, cls, topic)
        if msg is not None:
            latest.set(msg, now)
            self.input_stats[topic].note(now)

    def _on_depth(self, raw: bytes) -> None:
        self._take(raw, Image, TOPIC_DEPTH, self.depth)

    def _on_info(self, raw: bytes) -> None:
        self._take(raw, CameraInfo, TOPIC_INFO, self.info)

    def _on_joints(self, raw: bytes) -> None:
        self._take(raw, JointState, TOPIC_JOINTS, self.joints)

    def _on_grasps(self, raw: bytes) -> None:
        arrival = time.monotonic()
        msg = self._decode(raw, PoseArray, TOPIC_GRASPS)
        cfg = self._config()
        if msg is None:
            outcome = failed(f"{TOPIC_GRASPS}: the message does not deserialize as a PoseArray", 0,
                             time.perf_counter())
            self.result_pub.publish(plan_result_msg(outcome, cfg, 0, ros_type))
            self.request_stats.note(time.monotonic(), time.monotonic() - arrival, Status.INVALID_INPUT.name.lower())
            return
        self._jobs.put(self._job(msg, None, None, None, cfg.time_budget, True, arrival, None))

    async def _on_plan_pick(self, request: PlanPick.Request, response: PlanPick.Response) -> PlanPick.Response:
        arrival = time.monotonic()
        cfg = self._config()
        budget = request.time_budget if np.isfinite(request.time_budget) and request.time_budget > 0 \
            else cfg.time_budget
        depth = request.depth if request.depth.width > 0 else None
        info = request.camera_info if request.camera_info.width > 0 else None
        place = request.place if request.place.header.frame_id else None
        answered = Future(executor=self.executor)
        answered.add_done_callback(lambda _f: None)  # its completion from the planning thread wakes the executor
        job = self._job(request.grasps, depth, info, place, budget, request.execute, arrival, answered.set_result)
        if request.approach and job.error is None:
            job.start, job.error = self._start_state(request.start, cfg, arrival)
        self._jobs.put(job)
        response.result = await answered
        return response

    def _start_state(self, given: JointState, cfg: PlannerConfig, now: float) -> tuple[np.ndarray | None, str | None]:
        """The configuration an approach starts from: the request's ``start`` (by joint name), or with no names
        the latest /joint_states if it is no older than ``planner.max_joint_state_age``; else why not."""
        where = "the request's start"
        if not given.name:
            given, when = self.joints.get()
            where = TOPIC_JOINTS
            if given is None:
                return None, f"no start state: the request gives none and nothing was received on {TOPIC_JOINTS}"
            if now - when > cfg.max_joint_state_age:
                return None, (f"no start state: the request gives none and the latest {TOPIC_JOINTS} is "
                              f"{now - when:.2f} s old (planner.max_joint_state_age {cfg.max_joint_state_age:g} s)")
        q, why = _joint_positions(given, cfg.prefixed_joint_names)
        if q is None:
            return None, f"{where}: {why}"
        model = self.model
        outside = [f"{name} {v:.3f} rad (limits {lo:.3f} to {hi:.3f})" for name, v, lo, hi
                   in zip(cfg.prefixed_joint_names, q, model.q_min, model.q_max, strict=True) if not lo <= v <= hi]
        if outside:
            return None, f"{where}: outside the joint limits: {', '.join(outside)}"
        return q, None

    def _job(self, grasps: Any, depth: Any, info: Any, place: Any, budget: float, execute: bool, arrival: float,
             answer: Callable[[PlanResult], Any] | None) -> _Job:
        """The request with the newest inputs that arrived before it, or why they cannot be used."""
        cfg = self._config()
        error, age = None, None
        if cfg.description is None:
            error = f"no robot description: {self._robot_state()[1]}"
        if depth is None:
            depth, when = self.depth.get()
            age = arrival - when
            if (depth is None or age > cfg.max_depth_age) and error is None:
                error = self._why_not(TOPIC_DEPTH, arrival)
        if info is None:
            info, _ = self.info.get()
            if info is None and error is None:
                error = self._why_not(TOPIC_INFO, arrival)
        return _Job(grasps, depth, info, place, budget, execute, arrival, age if error is None else None, error,
                    answer)

    def _why_not(self, topic: str, now: float) -> str:
        """Why the input of ``topic`` cannot serve a request arriving ``now``: its publishers looked at again
        first, so that the answer says what holds now."""
        self.inputs[topic].refresh()
        stats = self.input_stats[topic]
        return stats.problem(now) or f"no {stats.what} received on {stats.name}"

    def _refresh_inputs(self) -> None:
        for matched in self.inputs.values():
            try:
                matched.refresh()
            except Exception as exc:  # the graph is a view; a failure here must not stop the executor
                self.get_logger().warn(f"{matched.topic}: looking at its publishers failed: {exc}",
                                       throttle_duration_sec=WARN_PERIOD)

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        reports = [s.report(now, self.started) for s in self.input_stats.values()]
        reports.append(self.worker_stats.report(now, self.pool.worker_pids(), self.pool.size, self.pool.restarts,
                                                self.pool.ready_count))
        reports.append(self.request_stats.report(now))
        level, what = self._robot_state()
        cfg = self._config()
        values = [("source", cfg.description_source), ("tf_prefix", cfg.tf_prefix)]
        if cfg.description is not None:
            values += [("description", cfg.description.origin), ("sha256", cfg.description.sha256)]
        reports.append(Report("robot", level, what, tuple(values)))
        self.diag_pub.publish(diagnostics_msg(reports, self.get_clock().now().nanoseconds, NODE_NAME, ros_type))

    # --- planning (the planning thread) ---------------------------------------------------------------
    def _plan_loop(self) -> None:
        while True:
            try:
                job = self._jobs.get(timeout=IDLE_POLL)
            except queue.Empty:
                self._idle()
                continue
            if job is None:
                return
            try:
                self._run(job)
            except Exception as exc:  # a bug here must cost this request, never the planning thread
                self.get_logger().error(f"request failed: {type(exc).__name__}: {exc}")
                if job.answer is not None:
                    outcome = failed(f"internal error: {type(exc).__name__}: {exc}", len(job.grasps.poses),
                                     time.perf_counter(), Status.WORKER_FAILED)
                    job.answer(plan_result_msg(outcome, self._config(), 0, ros_type))

    def _idle(self) -> None:
        """While no request waits: a dead worker's replacement started and taken in, the next image mapped."""
        now = time.monotonic()
        if now >= self._next_maintain:
            self._next_maintain = now + MAINTAIN_PERIOD
            try:
                self.pool.maintain()
            except Exception as exc:  # never the planning thread
                self.get_logger().error(f"worker upkeep failed: {type(exc).__name__}: {exc}",
                                        throttle_duration_sec=WARN_PERIOD)
        cfg = self._config()
        if cfg.description is not None and cfg.description is not self.pool.cfg.description:
            self.pool.configure(cfg)  # a new robot: the workers load it now, not within the next request
        self._premap()

    def _premap(self) -> None:
        """While no request waits: the height map of the latest depth image, for the request that comes next
        (in a cell every request plans against a fresh image; mapping it then would be its latency), and what
        every candidate against it shares, worked out by the idle workers (``PlannerPool.prepare``: most of the
        8-10 ms a new map added to a request's first candidate)."""
        depth, _ = self.depth.get()
        info, _ = self.info.get()
        if depth is None or info is None or depth is self._premapped:
            return
        self._premapped = depth
        cfg = self._config()
        hmap = premap(self.maps, depth, info, cfg)
        if hmap is not None and cfg is self.pool.cfg:
            self.pool.prepare(hmap, pose_to_matrix(cfg.place_pose))

    def _run(self, job: _Job) -> None:
        t0 = time.perf_counter() - (time.monotonic() - job.arrival)
        cfg = self._config()
        n = len(job.grasps.poses)
        grasps = None
        hits = self.maps.hits
        if job.error is not None:
            outcome = failed(job.error, n, t0)
        else:
            outcome, grasps = self._plan(job, cfg, n, t0)
        executed, note = False, None
        if outcome.success and job.execute and outcome.best.approach is not None:
            executed, why = self._execute_approach(outcome, cfg)
            note = f"{outcome.message}; approach executed, the transport kept for ~/execute_transport" \
                if executed else f"{outcome.message}; not executed: {why}"
        elif outcome.success and job.execute:
            executed, why = self._execute(outcome, cfg)
            if executed:  # (a transport kept from an earlier approach starts where the robot no longer goes)
                with self._kept_lock:
                    self._kept = None
            note = f"{outcome.message}; executed" if executed else f"{outcome.message}; not executed: {why}"
        elif outcome.success:
            note = f"{outcome.message}; not executed (execute is false)"
        result = plan_result_msg(outcome, cfg, stamp_ns(job.grasps.header), ros_type, executed=executed,
                                 message=note)
        if job.answer is not None:
            job.answer(result)
        self.result_pub.publish(result)
        now = time.monotonic()
        failure = None if outcome.success else _failure(outcome)
        self.request_stats.note(now, now - job.arrival, failure, job.depth_age, self.maps.hits > hits)
        if not outcome.success:
            self.get_logger().warn(f"plan failed: {outcome.message}", throttle_duration_sec=WARN_PERIOD)
        self._markers.show(outcome, cfg, grasps)

    def _plan(self, job: _Job, cfg: PlannerConfig, n: int, t0: float) -> tuple[PlanOutcome, list | None]:
        try:
            req = plan_request(job.depth, job.info, job.grasps, cfg, job.place)
            if job.start is not None:
                req = dataclasses.replace(req, start=job.start)
        except InvalidInput as exc:
            return failed(str(exc), n, t0), None
        except Exception as exc:  # anything else a malformed request trips over: still an answer
            return failed(f"invalid request: {type(exc).__name__}: {exc}", n, t0), None
        reserve = min(ANSWER_RESERVE, job.budget / 2)
        waited = time.monotonic() - job.arrival
        if job.budget - waited <= reserve:
            why = f"the time budget ({job.budget:g} s) ran out before planning started" + (
                f" (the request waited {waited:.2f} s for earlier ones)" if waited > 0.01 else "")
            cands = tuple(CandidateOutcome(index=i, status=Status.INVALID_INPUT, message=str(g))
                          if isinstance(g, InvalidInput) else CandidateOutcome(index=i, status=Status.TIMED_OUT,
                                                                                message=why)
                          for i, g in enumerate(req.grasps))
            return PlanOutcome(False, why, -1, cands, time.perf_counter() - t0), req.grasps
        try:
            return plan(self.pool, req, cfg, budget=job.budget - reserve, t0=t0, maps=self.maps), req.grasps
        except Exception as exc:  # a core bug costs this request, not the node
            self.get_logger().error(f"planning failed: {type(exc).__name__}: {exc}")
            return failed(f"internal error: {type(exc).__name__}: {exc}", n, t0, Status.WORKER_FAILED), req.grasps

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
        why = self._robot_at(traj.q[0], cfg, "the trajectory's start")
        if why is not None:
            return False, why
        self.traj_pub.publish(trajectory_msg(traj, cfg.prefixed_joint_names, ros_type))
        return True, ""

    def _robot_at(self, q0: np.ndarray, cfg: PlannerConfig, what: str) -> str | None:
        """Why the robot, by the latest /joint_states, is not within ``planner.start_tolerance`` of ``q0``
        (None when it is)."""
        joints, _ = self.joints.get()
        if joints is None:
            return f"nothing received on {TOPIC_JOINTS}: the robot's state is unknown"
        q, why = _joint_positions(joints, cfg.prefixed_joint_names)
        if q is None:
            return f"{TOPIC_JOINTS}: {why}"
        dist = float(np.max(np.abs(q - q0)))
        if dist > cfg.start_tolerance:
            return f"the robot is {dist:.3f} rad from {what} (planner.start_tolerance {cfg.start_tolerance} rad)"
        return None

    def _execute_approach(self, outcome: PlanOutcome, cfg: PlannerConfig) -> tuple[bool, str]:
        """Publish the chosen approach when the robot is at its first point, and keep the transport for
        ``~/execute_transport``."""
        best = outcome.best
        why = self._robot_at(best.approach.q[0], cfg, "the approach's start")
        if why is not None:
            return False, why
        names = cfg.prefixed_joint_names
        with self._kept_lock:
            self._kept = (best.trajectory, names)
        self.traj_pub.publish(trajectory_msg(best.approach, names, ros_type))
        return True, ""

    def _on_execute_transport(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Publish the transport kept from the last approach executed, once, when the robot is at its start."""
        with self._kept_lock:
            kept = self._kept
            if kept is None:
                response.success = False
                response.message = "no transport kept: no approach was executed since the last transport"
                return response
            traj, names = kept
            why = self._robot_at(traj.q[0], self._config(), "the transport's start")
            if why is not None:
                response.success = False
                response.message = f"not executed: {why}"
                return response
            self._kept = None
        self.traj_pub.publish(trajectory_msg(traj, names, ros_type))
        response.success = True
        response.message = f"transport executed: {traj.duration:.3f} s motion"
        return response

    def close(self) -> None:
        if self.description_input is not None:
            self.description_input.close()
        self._jobs.put(None)
        self._planner.join(10.0)
        self._markers.close()
        self.pool.close()


def _warm_height_map(cfg: PlannerConfig) -> None:
    """Load the height map's compiled kernels now, before the node takes any input: the first map of a process
    loads them from numba's cache (0.4-0.5 s, the GIL held; the next 320x240 map 16 ms), and on the first image
    (the idle node maps it at once) the executor would wait as long, the frames behind it overwritten."""
    k = np.array([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]])
    try:
        build_height_map(np.full((8, 8), 0.5, np.float32), k, pose_to_matrix(cfg.camera_pose))
    except Exception:  # (a warm-up: a scene it cannot map costs nothing but the first image's wait)
        pass


def _joint_positions(state: Any, names: list[str]) -> tuple[np.ndarray | None, str]:
    """The positions (n,) of joints ``names`` in a JointState, or why there are none (a joint missing, the
    positions fewer than the names, a value not finite)."""
    if len(state.position) < len(state.name):
        return None, f"{len(state.name)} joint names but {len(state.position)} positions"
    pos = dict(zip(state.name, state.position, strict=False))
    missing = [j for j in names if j not in pos]
    if missing:
        return None, f"no position for {', '.join(missing)}"
    q = np.array([pos[j] for j in names], dtype=float)
    if not np.all(np.isfinite(q)):
        return None, "a joint position is not finite"
    return q, ""


def _failure(outcome: PlanOutcome) -> str:
    """A failed request's status for the statistics: the one most of its candidates have."""
    counts: dict[str, int] = {}
    for c in outcome.candidates:
        counts[c.status.name.lower()] = counts.get(c.status.name.lower(), 0) + 1
    return max(counts, key=lambda k: counts[k]) if counts else Status.INVALID_INPUT.name.lower()


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM; exit 0 then, 2 for invalid parameters.

    The signals are handled here, not by rclpy: the handler only sets an event that the spinning loop
    checks, so a stop is never lost in a busy executor, and it works when the shell started the node with
    SIGINT ignored (a background job).
    """
    args = sys.argv if argv is None else argv
    participant = configure()  # before rclpy.init: Fast DDS reads its profile when it makes the participant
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
        node = GompPlanner(participant)
        # what start-up made (the robot model, the middleware, the libraries: most of the heap) is kept for good:
        # a full collection then looks only at what came after it (one that went through all of it held the node
        # for ~90 ms while the camera streamed, a gap in the frames it receives)
        gc.collect()
        gc.freeze()
        executor = SingleThreadedExecutor()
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
