"""Message conversion, in one module: ROS messages in, core types out, and back.

Inputs are read by attribute (``msg.encoding``, ``msg.data`` ...) so the same functions serve rclpy
messages in the node and rosbags messages in ``gomp_replay``. Outputs are built through a ``MsgTypes``
lookup (message type name -> class) with every field given, which both rclpy and rosbags classes accept.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.geometry import matrix_to_quat, pose_to_matrix, quat_to_matrix
from gomp_ros.core.heightmap import HeightMap, MapCache
from gomp_ros.core.results import CandidateOutcome, InvalidInput, PlanOutcome, Trajectory
from gomp_ros.parallel.request import PlanRequest
from gomp_ros.ros.health import Report

MsgTypes = Callable[[str], Any]
QUAT_TOL = 1e-3


def _bytes(data: Any) -> bytes:
    if isinstance(data, bytes | bytearray):
        return bytes(data)
    if isinstance(data, np.ndarray):
        return data.astype(np.uint8, copy=False).tobytes()
    return bytes(memoryview(data).cast("B")) if hasattr(data, "tobytes") else bytes(data)


MAX_SIDE = 8192  # px, the widest or tallest depth image accepted
MAX_PIXELS = 16_000_000
MAX_STEP_PADDING = 4096  # bytes a row may carry beyond its pixels
WORKSPACE = 5.0  # m: no coordinate of a pose, in its frame and in the base frame, beyond this
DEPTH_DTYPES = {"32FC1": np.dtype("f4"), "16UC1": np.dtype("u2")}


def _int_field(msg: Any, name: str, what: str) -> int:
    value = getattr(msg, name)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidInput(f"{what} {name} is not an integer ({value!r})")
    return int(value)


def image_geometry(msg: Any) -> tuple[int, int, int, np.dtype]:
    """(height, width, step, dtype) of a depth image, checked before anything is read: the encoding, the
    size within MAX_SIDE and MAX_PIXELS, the step (a whole row, at most MAX_STEP_PADDING more) and the
    data length (step x height). InvalidInput naming the field otherwise."""
    enc = msg.encoding
    if not isinstance(enc, str) or enc not in DEPTH_DTYPES:
        raise InvalidInput(f"depth image encoding {enc!r} is not supported (use 32FC1 or 16UC1)")
    h, w, step = (_int_field(msg, f, "depth image") for f in ("height", "width", "step"))
    if h <= 0 or w <= 0:
        raise InvalidInput(f"depth image has no pixels ({w}x{h})")
    if h > MAX_SIDE or w > MAX_SIDE or h * w > MAX_PIXELS:
        raise InvalidInput(f"depth image width x height {w}x{h} is too large (at most {MAX_SIDE} a side, "
                           f"{MAX_PIXELS} pixels)")
    dt = DEPTH_DTYPES[enc].newbyteorder(">" if msg.is_bigendian else "<")
    if step < w * dt.itemsize:
        raise InvalidInput(f"depth image step {step} is shorter than a row ({w} x {dt.itemsize} bytes)")
    if step > w * dt.itemsize + MAX_STEP_PADDING:
        raise InvalidInput(f"depth image step {step} is longer than a row of {w} x {dt.itemsize} bytes plus "
                           f"{MAX_STEP_PADDING} of padding")
    n = len(msg.data)
    if n < step * h:
        raise InvalidInput(f"depth image data is truncated: {n} bytes, expected step x height = {step * h}")
    if n > step * h:
        raise InvalidInput(f"depth image data is too long: {n} bytes, expected step x height = {step * h}")
    return h, w, step, dt


def depth_from_image(msg: Any) -> np.ndarray:
    """Depth (h, w) float64 m with NaN where invalid, from a sensor_msgs/Image (REP 118).

    32FC1 metres (NaN/inf invalid), 16UC1 millimetres (0 invalid); rows from ``step``. Raises InvalidInput
    naming the problem (:func:`image_geometry`) before reading any pixel.
    """
    h, w, step, dt = image_geometry(msg)
    raw = _bytes(msg.data)
    rows = np.frombuffer(raw, dtype=np.uint8, count=step * h).reshape(h, step)[:, : w * dt.itemsize]
    img = np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(np.float64)
    if msg.encoding == "16UC1":
        img = np.where(img > 0, img / 1000.0, np.nan)
    else:
        img[~np.isfinite(img) | (img <= 0)] = np.nan
    return img


def intrinsics(info: Any, shape: tuple[int, int]) -> np.ndarray:
    """K (3, 3) from a sensor_msgs/CameraInfo for an image of ``shape`` (h, w), checked as a pinhole camera
    matrix before any arithmetic: the size, 9 finite numbers, fx, fy > 0, zero skew and bottom row
    [0 0 1], the principal point within the image. InvalidInput naming the entry otherwise."""
    h, w = (_int_field(info, f, "camera_info") for f in ("height", "width"))
    if (h, w) != tuple(shape):
        raise InvalidInput(f"camera_info is for {w}x{h} but the image is {shape[1]}x{shape[0]}")
    values = list(info.k)
    if len(values) != 9 or not all(isinstance(v, numbers.Real) for v in values):
        raise InvalidInput("camera_info k must hold 9 finite numbers")
    k = np.array(values, dtype=float).reshape(3, 3)
    bad = [f"k[{i}][{j}]" for i in range(3) for j in range(3) if not np.isfinite(k[i, j])]
    if bad:
        raise InvalidInput(f"camera_info k must hold 9 finite numbers ({', '.join(bad)} not finite)")
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if not (fx > 0 and fy > 0):
        raise InvalidInput(f"camera_info k has no focal length (fx={fx}, fy={fy})")
    for (i, j), want in {(0, 1): 0.0, (1, 0): 0.0, (2, 0): 0.0, (2, 1): 0.0, (2, 2): 1.0}.items():
        if k[i, j] != want:
            raise InvalidInput(f"camera_info k[{i}][{j}] must be {want:g} for a pinhole camera, got {k[i, j]}")
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise InvalidInput(f"camera_info k's principal point ({cx}, {cy}) is outside the {w}x{h} image")
    return k


def pose_matrix(pose: Any, what: str = "pose") -> np.ndarray:
    """(4, 4) from a geometry_msgs/Pose; InvalidInput for a non-finite value, a position beyond WORKSPACE,
    a zero or a non-unit quaternion (checked before any arithmetic)."""
    p = [pose.position.x, pose.position.y, pose.position.z]
    q = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in p + q):
        raise InvalidInput(f"{what} has a non-finite value")
    far = [f"{axis}={v:g}" for axis, v in zip("xyz", p, strict=True) if abs(v) > WORKSPACE]
    if far:
        raise InvalidInput(f"{what} position {', '.join(far)} m is outside the workspace (|x|, |y|, |z| <= "
                           f"{WORKSPACE:g} m)")
    if any(abs(v) > 1.0 + QUAT_TOL for v in q):
        raise InvalidInput(f"{what} quaternion is not unit length (a component beyond 1)")
    norm = math.sqrt(math.fsum(v * v for v in q))
    if norm < 1e-9:
        raise InvalidInput(f"{what} has a zero quaternion")
    if abs(norm - 1.0) > QUAT_TOL:
        raise InvalidInput(f"{what} quaternion is not unit length (norm {norm:.4g})")
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(np.array(q) / norm)
    t[:3, 3] = p
    return t


def in_workspace(t: np.ndarray, what: str) -> np.ndarray:
    """``t`` (4, 4) in the base frame, or InvalidInput when its position is beyond WORKSPACE there."""
    if not np.all(np.abs(t[:3, 3]) <= WORKSPACE):
        raise InvalidInput(f"{what} is at {np.round(t[:3, 3], 3).tolist()} m in the base frame, outside the "
                           f"workspace (|x|, |y|, |z| <= {WORKSPACE:g} m)")
    return t


def frame_transform(frame_id: str, cfg: PlannerConfig) -> np.ndarray:
    """Pose (4, 4) of ``frame_id`` in the base frame: identity for the base, the camera pose for the
    depth optical frame; InvalidInput for any other frame."""
    if not isinstance(frame_id, str):
        raise InvalidInput(f"frame_id {frame_id!r} is not a string")
    f = frame_id.lstrip("/")
    if f == cfg.base_frame:
        return np.eye(4)
    if f == cfg.camera_frame:
        return pose_to_matrix(cfg.camera_pose)
    raise InvalidInput(f"unknown frame {frame_id!r} (expected {cfg.base_frame!r} or {cfg.camera_frame!r})")


def grasps_from_pose_array(msg: Any, cfg: PlannerConfig) -> list[np.ndarray | InvalidInput]:
    """Candidate TCP poses (4, 4) in the base frame, or the per-candidate error.

    Raises InvalidInput for the whole request (no candidates, unknown frame).
    """
    poses = list(msg.poses)
    if not poses:
        raise InvalidInput("the request has no grasp candidates")
    frame = frame_transform(str(msg.header.frame_id), cfg)
    out: list[np.ndarray | InvalidInput] = []
    for i, p in enumerate(poses):
        try:
            out.append(in_workspace(frame @ pose_matrix(p, f"candidate {i}"), f"candidate {i}"))
        except InvalidInput as exc:
            out.append(exc)
    return out


def premap(maps: MapCache, depth: Any, info: Any, cfg: PlannerConfig) -> HeightMap | None:
    """The height map of an Image (with its CameraInfo) into ``maps`` before a request plans against it, the
    image decoded as ``plan_request`` decodes it (so the request finds the map); returns it. A bad image or
    message is left to the request, which says why (nothing is kept: None)."""
    try:
        return maps.build(*_camera_inputs(depth, info, cfg))
    except Exception:  # (InvalidInput, a malformed message)
        return None


def _camera_inputs(depth: Any, info: Any, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An Image and its CameraInfo as a height map takes them: depth (h, w) m, K (3, 3), the camera's pose."""
    image = depth_from_image(depth)
    return image, intrinsics(info, image.shape), pose_to_matrix(cfg.camera_pose)


def plan_request(depth: Any, info: Any, grasps: Any, cfg: PlannerConfig, place: Any = None) -> PlanRequest:
    """A PlanRequest from an Image, its CameraInfo, a PoseArray of candidates and a PoseStamped place (None:
    the ``place.pose`` parameter); InvalidInput when the scene itself is unusable."""
    image, k, camera = _camera_inputs(depth, info, cfg)
    candidates = grasps_from_pose_array(grasps, cfg)
    if place is None:
        place_t = pose_to_matrix(cfg.place_pose)
    else:
        place_t = in_workspace(frame_transform(place.header.frame_id, cfg) @ pose_matrix(place.pose, "place pose"),
                               "place pose")
    return PlanRequest(image, k, camera, candidates, place_t)


def _pose_msg(t: np.ndarray | None, types: MsgTypes) -> Any:
    if t is None:
        t = np.eye(4)
    q = matrix_to_quat(t[:3, :3])
    point, quat, pose = types("geometry_msgs/msg/Point"), types("geometry_msgs/msg/Quaternion"), \
        types("geometry_msgs/msg/Pose")
    return pose(position=point(x=float(t[0, 3]), y=float(t[1, 3]), z=float(t[2, 3])),
                orientation=quat(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _duration(seconds: float, types: MsgTypes) -> Any:
    ns = int(round(seconds * 1e9))
    return types("builtin_interfaces/msg/Duration")(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _time(stamp_ns: int, types: MsgTypes) -> Any:
    return types("builtin_interfaces/msg/Time")(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def _header(stamp_ns: int, frame: str, types: MsgTypes) -> Any:
    return types("std_msgs/msg/Header")(stamp=_time(stamp_ns, types), frame_id=frame)


def trajectory_msg(traj: Trajectory | None, joint_names: Sequence[str], types: MsgTypes) -> Any:
    """trajectory_msgs/JointTrajectory for the controller: stamp zero (start now), times from 0 strictly
    increasing, positions and velocities at every point (final velocity exactly 0)."""
    point_t = types("trajectory_msgs/msg/JointTrajectoryPoint")
    empty = np.zeros(0, dtype=np.float64)
    points = []
    if traj is not None:
        for i in range(traj.horizon + 1):
            points.append(point_t(positions=np.asarray(traj.q[i], np.float64),
                                  velocities=np.asarray(traj.v[i], np.float64),
                                  accelerations=empty, effort=empty,
                                  time_from_start=_duration(i * traj.t_step, types)))
    return types("trajectory_msgs/msg/JointTrajectory")(header=_header(0, "", types), joint_names=list(joint_names),
                                                         points=points)


def candidate_msg(c: CandidateOutcome, types: MsgTypes) -> Any:
    return types("gomp_interfaces/msg/CandidateResult")(
        index=int(c.index), status=int(c.status), duration=float(c.duration), planning_time=float(c.planning_time),
        grasp_rotation=float(c.grasp_rotation), place_rotation=float(c.place_rotation),
        baseline_duration=float(c.baseline_duration), lower_bound=float(c.lower_bound), message=c.message,
        approach_duration=float(c.approach_duration))


def plan_result_msg(outcome: PlanOutcome, cfg: PlannerConfig, stamp_ns: int, types: MsgTypes,
                    executed: bool = False, message: str | None = None) -> Any:
    """gomp_interfaces/PlanResult for an outcome (always built, success or not)."""
    best = outcome.best
    return types("gomp_interfaces/msg/PlanResult")(
        header=_header(stamp_ns, cfg.base_frame, types),
        success=bool(outcome.success),
        message=outcome.message if message is None else message,
        grasp_index=int(outcome.chosen),
        grasp_pose=_pose_msg(best.grasp_pose if best else None, types),
        place_pose=_pose_msg(best.place_pose if best else None, types),
        duration=float(best.duration) if best else 0.0,
        planning_time=float(outcome.planning_time),
        executed=bool(executed),
        trajectory=trajectory_msg(best.trajectory if best else None, cfg.prefixed_joint_names, types),
        candidates=[candidate_msg(c, types) for c in outcome.candidates],
        approach=trajectory_msg(best.approach if best else None, cfg.prefixed_joint_names, types),
        approach_duration=float(best.approach_duration) if best else 0.0,
    )


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def diagnostics_msg(reports: Sequence[Report], stamp_ns: int, node_name: str, types: MsgTypes) -> Any:
    """diagnostic_msgs/DiagnosticArray of the node's reports (``health.py``), one status each, named
    ``<node>: <report>``."""
    status, kv = types("diagnostic_msgs/msg/DiagnosticStatus"), types("diagnostic_msgs/msg/KeyValue")
    return types("diagnostic_msgs/msg/DiagnosticArray")(
        header=_header(stamp_ns, "", types),
        status=[status(level=bytes([int(r.level)]), name=f"{node_name}: {r.name}", message=r.message,
                       hardware_id=node_name, values=[kv(key=k, value=v) for k, v in r.values])
                for r in reports])
