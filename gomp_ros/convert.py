"""Message conversion, in one module: ROS messages in, core types out, and back.

Inputs are read by attribute (``msg.encoding``, ``msg.data`` ...) so the same functions serve rclpy
messages in the node and rosbags messages in ``gomp_replay``. Outputs are built through a ``MsgTypes``
lookup (message type name -> class) with every field given, which both rclpy and rosbags classes accept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gomp_ros.config import PlannerConfig
from gomp_ros.geometry import matrix_to_quat, pose_to_matrix, quat_to_matrix
from gomp_ros.request import PlanRequest
from gomp_ros.results import CandidateOutcome, InvalidInput, PlanOutcome, Trajectory

MsgTypes = Callable[[str], Any]
QUAT_TOL = 1e-3


def _bytes(data: Any) -> bytes:
    if isinstance(data, bytes | bytearray):
        return bytes(data)
    if isinstance(data, np.ndarray):
        return data.astype(np.uint8, copy=False).tobytes()
    return bytes(memoryview(data).cast("B")) if hasattr(data, "tobytes") else bytes(data)


def depth_from_image(msg: Any) -> np.ndarray:
    """Depth (h, w) float64 m with NaN where invalid, from a sensor_msgs/Image (REP 118).

    32FC1 metres (NaN/inf invalid), 16UC1 millimetres (0 invalid); rows from ``step``. Raises InvalidInput
    naming the problem for another encoding, a zero size, a short step or truncated data.
    """
    enc = str(msg.encoding)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dtypes = {"32FC1": np.dtype("f4"), "16UC1": np.dtype("u2")}
    if enc not in dtypes:
        raise InvalidInput(f"depth image encoding {enc!r} is not supported (use 32FC1 or 16UC1)")
    if h <= 0 or w <= 0:
        raise InvalidInput(f"depth image has no pixels ({w}x{h})")
    dt = dtypes[enc].newbyteorder(">" if msg.is_bigendian else "<")
    if step < w * dt.itemsize:
        raise InvalidInput(f"depth image step {step} is shorter than a row ({w} x {dt.itemsize} bytes)")
    raw = _bytes(msg.data)
    if len(raw) < step * h:
        raise InvalidInput(f"depth image data is truncated: {len(raw)} bytes, expected {step * h}")
    rows = np.frombuffer(raw, dtype=np.uint8, count=step * h).reshape(h, step)[:, : w * dt.itemsize]
    img = np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(np.float64)
    if enc == "16UC1":
        img = np.where(img > 0, img / 1000.0, np.nan)
    else:
        img[~np.isfinite(img) | (img <= 0)] = np.nan
    return img


def intrinsics(info: Any, shape: tuple[int, int]) -> np.ndarray:
    """K (3, 3) from a sensor_msgs/CameraInfo for an image of ``shape`` (h, w); InvalidInput if unusable."""
    k = np.asarray(list(info.k), dtype=float)
    if k.shape != (9,) or not np.isfinite(k).all():
        raise InvalidInput("camera_info k must hold 9 finite numbers")
    k = k.reshape(3, 3)
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise InvalidInput(f"camera_info k has no focal length (fx={k[0, 0]}, fy={k[1, 1]})")
    if (int(info.height), int(info.width)) != tuple(shape):
        raise InvalidInput(f"camera_info is for {info.width}x{info.height} but the image is {shape[1]}x{shape[0]}")
    return k


def pose_matrix(pose: Any, what: str = "pose") -> np.ndarray:
    """(4, 4) from a geometry_msgs/Pose; InvalidInput for NaN, a zero or a non-unit quaternion."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=float)
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=float)
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise InvalidInput(f"{what} has a non-finite value")
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise InvalidInput(f"{what} has a zero quaternion")
    if abs(norm - 1.0) > QUAT_TOL:
        raise InvalidInput(f"{what} quaternion is not unit length (norm {norm:.4g})")
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(q / norm)
    t[:3, 3] = p
    return t


def frame_transform(frame_id: str, cfg: PlannerConfig) -> np.ndarray:
    """Pose (4, 4) of ``frame_id`` in the base frame: identity for the base, the camera pose for the
    depth optical frame; InvalidInput for any other frame."""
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
            out.append(frame @ pose_matrix(p, f"candidate {i}"))
        except InvalidInput as exc:
            out.append(exc)
    return out


def plan_request(depth: Any, info: Any, grasps: Any, cfg: PlannerConfig, place: Any = None) -> PlanRequest:
    """A PlanRequest from an Image, its CameraInfo, a PoseArray of candidates and a PoseStamped place (None:
    the ``place.pose`` parameter); InvalidInput when the scene itself is unusable."""
    image = depth_from_image(depth)
    k = intrinsics(info, image.shape)
    candidates = grasps_from_pose_array(grasps, cfg)
    if place is None:
        place_t = pose_to_matrix(cfg.place_pose)
    else:
        place_t = frame_transform(place.header.frame_id, cfg) @ pose_matrix(place.pose, "place pose")
    return PlanRequest(image, k, pose_to_matrix(cfg.camera_pose), candidates, place_t)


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
        baseline_duration=float(c.baseline_duration), lower_bound=float(c.lower_bound), message=c.message)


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
    )


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
