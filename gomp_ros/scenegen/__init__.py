"""Synthetic bin-picking scenes for tests and benchmarks: geometry, depth rendering, candidates, bags.

``generate(spec, seed)`` samples a :class:`SceneTruth`; ``write_scene`` writes it as the planner sees it (a
ROS 2 bag with depth, camera info, joint states and grasp requests, a ``params.yaml`` and ``scene.json``).
No ROS imports: bags are written with ``rosbags``.

Conventions: ``base_link`` z up, the table is z = 0; poses are ``(x, y, z, qx, qy, qz, qw)``; the camera pose
is the optical frame's (REP 103: z forward, x right, y down); depth is optical z (REP 118). An object box's
own x is its long side and y its short side (the grasp width); a candidate's TCP has z = (0, 0, -1) and x
along the object's short side (either sign), y = z x x.
"""

from .generate import generate, make_intrinsics
from .geometry import Bin, Box, Pose7, heights, look_at, matrix_to_pose, pose_to_matrix, raycast
from .model import (
    BASE_FRAME,
    OPTICAL_FRAME,
    UR_JOINTS,
    Candidate,
    DepthEncoding,
    GraspFrame,
    Intrinsics,
    SceneError,
    SceneSpec,
    SceneTruth,
    load_scene,
    load_scene_spec,
    save_scene,
)
from .render import decode_depth, encode_depth, render_depth, render_scene_depth, scene_height_map, sensor_depth
from .rosout import (
    TOPIC_CAMERA_INFO,
    TOPIC_DEPTH,
    TOPIC_GRASPS,
    TOPIC_JOINT_STATES,
    params_dict,
    scene_config,
    write_params,
    write_scene,
    write_scene_bag,
)
from .suite import scene_suite

__all__ = [
    "BASE_FRAME",
    "OPTICAL_FRAME",
    "TOPIC_CAMERA_INFO",
    "TOPIC_DEPTH",
    "TOPIC_GRASPS",
    "TOPIC_JOINT_STATES",
    "UR_JOINTS",
    "Bin",
    "Box",
    "Candidate",
    "DepthEncoding",
    "GraspFrame",
    "Intrinsics",
    "Pose7",
    "SceneError",
    "SceneSpec",
    "SceneTruth",
    "decode_depth",
    "encode_depth",
    "generate",
    "heights",
    "load_scene",
    "load_scene_spec",
    "look_at",
    "make_intrinsics",
    "matrix_to_pose",
    "params_dict",
    "pose_to_matrix",
    "raycast",
    "render_depth",
    "render_scene_depth",
    "scene_height_map",
    "save_scene",
    "scene_config",
    "scene_suite",
    "sensor_depth",
    "write_params",
    "write_scene",
    "write_scene_bag",
]
