"""Writing a generated scene as the planner sees it: a ROS 2 bag, a parameter file and ``scene.json``.

Bag layout (bag time = header stamp, offsets from ``start_ns``):

- ``/camera/depth/camera_info`` (``sensor_msgs/msg/CameraInfo``) at 0 ms;
- ``/camera/depth/image_rect_raw`` (``sensor_msgs/msg/Image``) at 1 ms, header stamp 0 ms like the info;
- ``/joint_states`` (``sensor_msgs/msg/JointState``) at 50, 150, ..., 550 ms (10 Hz);
- ``/grasp_candidates`` (``geometry_msgs/msg/PoseArray``) at 200 ms (every candidate) and, when the scene
  has a second request, at 400 ms (the candidates of one object).

No two messages share a timestamp, so bag order is the same for MCAP and sqlite3.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..bags.bagio import BagWriter, Storage, make_typestore
from ..core.config import PlannerConfig
from ..core.params import flatten
from .geometry import Pose7
from .model import OPTICAL_FRAME, UR_JOINTS, SceneSpec, SceneTruth, save_scene
from .render import encode_depth, render_scene_depth

__all__ = [
    "DEFAULT_START_NS",
    "TOPIC_CAMERA_INFO",
    "TOPIC_DEPTH",
    "TOPIC_GRASPS",
    "TOPIC_JOINT_STATES",
    "params_dict",
    "write_params",
    "write_scene",
    "write_scene_bag",
]

TOPIC_CAMERA_INFO = "/camera/depth/camera_info"
TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_JOINT_STATES = "/joint_states"
TOPIC_GRASPS = "/grasp_candidates"
DEFAULT_START_NS = 1_700_000_000 * 10**9
_MS = 10**6
_JOINT_STATE_TIMES_MS = (50, 150, 250, 350, 450, 550)
_REQUEST_TIMES_MS = (200, 400)


def _stamp(store: Any, t_ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def _header(store: Any, t_ns: int, frame_id: str) -> Any:
    return store.types["std_msgs/msg/Header"](stamp=_stamp(store, t_ns), frame_id=frame_id)


def _pose_msg(store: Any, pose: Pose7) -> Any:
    t = store.types
    return t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=pose[0], y=pose[1], z=pose[2]),
        orientation=t["geometry_msgs/msg/Quaternion"](x=pose[3], y=pose[4], z=pose[5], w=pose[6]),
    )


def _camera_info(store: Any, truth: SceneTruth, t_ns: int) -> Any:
    t = store.types
    intr = truth.intrinsics
    return t["sensor_msgs/msg/CameraInfo"](
        header=_header(store, t_ns, OPTICAL_FRAME),
        height=intr.height,
        width=intr.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array(intr.k),
        r=np.eye(3).reshape(9),
        p=np.array(intr.p),
        binning_x=0,
        binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def _image(store: Any, truth: SceneTruth, spec: SceneSpec, t_ns: int) -> Any:
    data, step = encode_depth(render_scene_depth(truth, spec), spec.depth_encoding)
    return store.types["sensor_msgs/msg/Image"](
        header=_header(store, t_ns, OPTICAL_FRAME),
        height=truth.intrinsics.height,
        width=truth.intrinsics.width,
        encoding=spec.depth_encoding,
        is_bigendian=0,
        step=step,
        data=np.frombuffer(data, dtype=np.uint8),
    )


def _joint_state(store: Any, truth: SceneTruth, t_ns: int) -> Any:
    return store.types["sensor_msgs/msg/JointState"](
        header=_header(store, t_ns, ""),
        name=list(UR_JOINTS),
        position=np.array(truth.joint_positions, dtype=float),
        velocity=np.zeros(len(UR_JOINTS)),
        effort=np.zeros(0),
    )


def _grasps(store: Any, truth: SceneTruth, spec: SceneSpec, indices: tuple[int, ...], t_ns: int) -> Any:
    poses = truth.candidate_poses(spec.grasp_frame)
    return store.types["geometry_msgs/msg/PoseArray"](
        header=_header(store, t_ns, spec.grasp_frame),
        poses=[_pose_msg(store, poses[i]) for i in indices],
    )


def write_scene_bag(
    truth: SceneTruth,
    spec: SceneSpec,
    out_dir: str | Path,
    storage: Storage = "mcap",
    start_ns: int = DEFAULT_START_NS,
) -> Path:
    """Write the scene as a ROS 2 bag directory ``out_dir`` (which must not exist); returns it.

    One depth image + camera info, joint states at 10 Hz and one ``PoseArray`` per entry of
    ``truth.requests`` (see the module docstring for the timing). Grasp poses are in ``spec.grasp_frame``.
    """
    if len(truth.requests) > len(_REQUEST_TIMES_MS):
        raise ValueError(f"at most {len(_REQUEST_TIMES_MS)} requests per scene bag")
    store = make_typestore()
    items: list[tuple[int, str, Any]] = [
        (0, TOPIC_CAMERA_INFO, _camera_info(store, truth, start_ns)),
        (1 * _MS, TOPIC_DEPTH, _image(store, truth, spec, start_ns)),
    ]
    for ms in _JOINT_STATE_TIMES_MS:
        items.append((ms * _MS, TOPIC_JOINT_STATES, _joint_state(store, truth, start_ns + ms * _MS)))
    for ms, indices in zip(_REQUEST_TIMES_MS, truth.requests, strict=False):
        items.append((ms * _MS, TOPIC_GRASPS, _grasps(store, truth, spec, indices, start_ns + ms * _MS)))
    items.sort(key=lambda item: item[0])
    out = Path(out_dir)
    with BagWriter(out, storage=storage, typestore=store) as bag:
        for topic, msgtype in (
            (TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo"),
            (TOPIC_DEPTH, "sensor_msgs/msg/Image"),
            (TOPIC_JOINT_STATES, "sensor_msgs/msg/JointState"),
            (TOPIC_GRASPS, "geometry_msgs/msg/PoseArray"),
        ):
            bag.add_topic(topic, msgtype)
        for offset, topic, msg in items:
            bag.write(topic, msg, start_ns + offset)
    return out


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def params_dict(spec: SceneSpec, truth: SceneTruth) -> dict[str, Any]:
    """The ``gomp_planner: ros__parameters:`` document for this scene (nested by the dotted names)."""
    boxes: list[float] = []
    for box in truth.static_obstacles:
        boxes.extend(_floats(box.as_obstacle()))
    params = {
        "robot": {
            "joint_names": list(UR_JOINTS),
            "tf_prefix": "",
            "tcp_offset": _floats(spec.tcp_offset),
            "velocity_limits": _floats(spec.velocity_limits),
            "acceleration_limits": _floats(spec.acceleration_limits),
        },
        "planner": {
            "t_step": float(spec.t_step),
            "grasp_rotation_limit": float(spec.grasp_rotation_limit),
            "place_rotation_limit": float(spec.place_rotation_limit),
            "object_extent": float(truth.object_extent),
            "time_budget": float(spec.time_budget),
            "workers": 0,
        },
        "camera": {"pose_in_base": _floats(truth.camera_pose)},
        "place": {"pose": _floats(truth.place_pose)},
        "obstacles": {"boxes": boxes},
    }
    for value in _floats(boxes) + _floats(truth.camera_pose) + _floats(truth.place_pose):
        if not math.isfinite(value):
            raise ValueError("non-finite value in the scene parameters")
    return {"gomp_planner": {"ros__parameters": params}}


class _ParamsDumper(yaml.SafeDumper):
    """Block mappings, flow (one-line) lists: the layout of hand-written ROS 2 parameter files."""


_ParamsDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def scene_config(spec: SceneSpec, truth: SceneTruth) -> PlannerConfig:
    """The planner's configuration from this scene's parameters (``params_dict``), as the node reads them."""
    return PlannerConfig.from_params(flatten(params_dict(spec, truth)["gomp_planner"]["ros__parameters"]))


def write_params(spec: SceneSpec, truth: SceneTruth, path: str | Path) -> Path:
    """Write the scene's parameter file (``params.yaml``) for the node and ``gomp_replay``; returns it.

    Doubles are always written as YAML floats (``10.0``), as rclpy's typed parameters require.
    """
    out = Path(path)
    text = yaml.dump(params_dict(spec, truth), Dumper=_ParamsDumper, sort_keys=False, width=100000)
    out.write_text(f"# generated by gomp_ros.scenegen for scene {truth.name!r} seed {truth.seed}\n{text}")
    return out


def write_scene(truth: SceneTruth, spec: SceneSpec, scene_dir: str | Path, storage: Storage = "mcap") -> Path:
    """Write ``scene_dir/bag`` (ROS 2 bag), ``scene_dir/params.yaml`` and ``scene_dir/scene.json``.

    ``scene_dir`` may exist but must not hold a ``bag`` yet. Returns ``scene_dir``.
    """
    root = Path(scene_dir)
    root.mkdir(parents=True, exist_ok=True)
    write_scene_bag(truth, spec, root / "bag", storage=storage)
    write_params(spec, truth, root / "params.yaml")
    save_scene(root / "scene.json", truth, spec)
    return root
