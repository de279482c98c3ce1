"""The one parameter schema, shared by the node and ``gomp_replay``.

Every parameter of the contract is declared here once, with its type, default, range and description.
``validate`` refuses wrong lengths, NaN, non-positive limits and non-unit quaternions with a message that
names the parameter; ``load_params_file`` reads the ``gomp_planner: ros__parameters:`` YAML the node takes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

UR_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

NODE_NAME = "gomp_planner"
#: The gripper's body in the TCP frame (centre xyz, size xyz, m): flange (z = -0.15 with the default TCP offset)
#: to the finger roots (z = -finger_length), 8 cm across the jaws and 5 cm deep, the size of a common
#: parallel-jaw gripper's housing.
DEFAULT_GRIPPER_BOXES = [0.0, 0.0, -0.10, 0.08, 0.05, 0.10]
GRIPPER_REACH = 0.5  # m, the largest centre distance from the TCP and side of a gripper box
BOX_LISTS = ("obstacles.boxes", "robot.gripper_boxes")  # flat lists of boxes, 6 numbers each
QOS_OVERRIDES = "qos_overrides."  # prefix of the standard QoS override parameters (rclpy reads them)


class ParameterError(ValueError):
    """A parameter value was refused; the message names the parameter."""


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    kind: 'double', 'int', 'string', 'bool', 'double[]', 'string[]'.
    length: required length of an array (None = any).
    """

    name: str
    kind: str
    default: Any
    description: str
    length: int | None = None
    positive: bool = False
    min_value: float | None = None
    max_value: float | None = None
    pose: bool = False
    required: bool = False
    choices: tuple[str, ...] | None = None


SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec("robot.joint_names", "string[]", list(UR_JOINTS), "joint order of the published trajectory",
              length=6),
    ParamSpec("robot.tf_prefix", "string", "", "prefix prepended to the joint names"),
    ParamSpec("robot.description_source", "string", "bundled",
              "where the robot comes from: bundled (example-robot-data's UR5), topic (/robot_description) or "
              "file (robot.description_file)", choices=("bundled", "topic", "file")),
    ParamSpec("robot.description_file", "string", "", "the robot's URDF when robot.description_source is file"),
    ParamSpec("robot.tcp_offset", "double[]", [0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0],
              "TCP pose in tool0 [x y z qx qy qz qw] (m, unit quaternion)", length=7, pose=True),
    ParamSpec("robot.velocity_limits", "double[]", [math.pi] * 6, "joint velocity limits (rad/s)",
              length=6, positive=True),
    ParamSpec("robot.acceleration_limits", "double[]", [10.0] * 6, "joint acceleration limits (rad/s^2)",
              length=6, positive=True),
    ParamSpec("robot.gripper_boxes", "double[]", DEFAULT_GRIPPER_BOXES,
              "the gripper's body as boxes in the TCP frame, 6 numbers each: centre, size (m)"),
    ParamSpec("planner.t_step", "double", 0.008, "trajectory time step (s), the controller period",
              positive=True, max_value=0.1),
    ParamSpec("planner.grasp_rotation_limit", "double", 0.785,
              "rotation allowed either way about the grasp axis (rad)", min_value=0.0, max_value=math.pi),
    ParamSpec("planner.place_rotation_limit", "double", math.pi,
              "rotation allowed either way about the place approach axis (rad)", min_value=0.0,
              max_value=math.pi),
    ParamSpec("planner.object_extent", "double", 0.06, "how far the held object hangs below the TCP (m)",
              min_value=0.0, max_value=0.5),
    ParamSpec("planner.time_budget", "double", 2.0, "wall time per request (s)", positive=True),
    ParamSpec("planner.workers", "int", 0, "worker processes; 0 = one per CPU core", min_value=0,
              max_value=64),
    ParamSpec("planner.clearance", "double", 0.01, "margin kept above obstacles (m)", min_value=0.0,
              max_value=0.2),
    ParamSpec("planner.robot_clearance", "double", 0.005,
              "margin kept by the arm's links and the gripper's body from obstacles (m)", min_value=0.0,
              max_value=0.1),
    ParamSpec("planner.gripper_half_width", "double", 0.045,
              "fingertip offset from the TCP along the grasp axis (m)", min_value=0.0, max_value=0.3),
    ParamSpec("planner.finger_length", "double", 0.05, "finger length above the TCP (m)", min_value=0.0,
              max_value=0.3),
    ParamSpec("planner.max_depth_age", "double", 1.0, "oldest depth frame a plan may use (s)",
              positive=True),
    ParamSpec("planner.start_tolerance", "double", 0.01,
              "largest joint distance (rad) from /joint_states to the trajectory start to publish it",
              positive=True),
    ParamSpec("planner.qp_solver", "string", "piqp", "QP backend", choices=("osqp", "piqp")),
    ParamSpec("planner.approach_distance", "double", 0.10,
              "the approach's pre-grasp: how far back along the grasp's approach axis (m)", positive=True,
              max_value=0.5),
    ParamSpec("planner.approach_speed", "double", 0.25, "the TCP's top speed on the straight descent (m/s)",
              positive=True, max_value=2.0),
    ParamSpec("planner.max_joint_state_age", "double", 0.5,
              "oldest /joint_states an approach may start from when the request gives no start state (s)",
              positive=True),
    ParamSpec("camera.pose_in_base", "double[]", None,
              "depth optical frame pose in base_link [x y z qx qy qz qw]", length=7, pose=True,
              required=True),
    ParamSpec("camera.frame_id", "string", "camera_depth_optical_frame",
              "frame_id of the depth image's optical frame"),
    ParamSpec("robot.base_frame", "string", "base_link", "planning frame"),
    ParamSpec("place.pose", "double[]", None, "TCP pose at placement in base_link [x y z qx qy qz qw]",
              length=7, pose=True, required=True),
    ParamSpec("obstacles.boxes", "double[]", [], "static axis-aligned boxes, 6 numbers each: centre, size (m)"),
)

SPECS: dict[str, ParamSpec] = {s.name: s for s in SCHEMA}


def _check_number(spec: ParamSpec, value: float, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{spec.name}: {where}expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ParameterError(f"{spec.name}: {where}must be finite, got {value}")
    if spec.positive and value <= 0.0:
        raise ParameterError(f"{spec.name}: {where}must be positive, got {value}")
    if spec.min_value is not None and value < spec.min_value:
        raise ParameterError(f"{spec.name}: {where}must be >= {spec.min_value}, got {value}")
    if spec.max_value is not None and value > spec.max_value:
        raise ParameterError(f"{spec.name}: {where}must be <= {spec.max_value}, got {value}")


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` normalised to the spec's type, or raise ParameterError naming the parameter."""
    if value is None:
        raise ParameterError(f"{spec.name}: is required and was not set")
    if spec.kind == "double":
        _check_number(spec, value, "")
        return float(value)
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{spec.name}: expected an integer, got {value!r}")
        _check_number(spec, value, "")
        return int(value)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{spec.name}: expected true/false, got {value!r}")
        return value
    if spec.kind == "string":
        if not isinstance(value, str):
            raise ParameterError(f"{spec.name}: expected a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ParameterError(f"{spec.name}: must be one of {', '.join(spec.choices)}, got {value!r}")
        return value
    if not isinstance(value, list | tuple):
        raise ParameterError(f"{spec.name}: expected a list, got {value!r}")
    if spec.length is not None and len(value) != spec.length:
        raise ParameterError(f"{spec.name}: expected {spec.length} values, got {len(value)}")
    if spec.kind == "string[]":
        if not all(isinstance(v, str) and v for v in value):
            raise ParameterError(f"{spec.name}: expected non-empty strings, got {value!r}")
        if len(set(value)) != len(value):
            raise ParameterError(f"{spec.name}: names must be distinct, got {value!r}")
        return list(value)
    out = []
    for i, v in enumerate(value):
        _check_number(spec, v, f"element {i} ")
        out.append(float(v))
    if spec.pose:
        norm = math.sqrt(sum(c * c for c in out[3:7]))
        if abs(norm - 1.0) > 1e-3:
            raise ParameterError(f"{spec.name}: quaternion [qx qy qz qw] must be unit length, norm is {norm:.6g}")
    if spec.name in BOX_LISTS:
        if len(out) % 6 != 0:
            raise ParameterError(f"{spec.name}: needs 6 numbers per box, got {len(out)} values")
        for b in range(len(out) // 6):
            if min(out[6 * b + 3: 6 * b + 6]) <= 0.0:
                raise ParameterError(f"{spec.name}: box {b} has a non-positive size")
            far = max(math.dist(out[6 * b: 6 * b + 3], (0.0, 0.0, 0.0)), *out[6 * b + 3: 6 * b + 6])
            if spec.name == "robot.gripper_boxes" and far > GRIPPER_REACH:
                raise ParameterError(f"{spec.name}: box {b} is not a gripper's (centre or a side over "
                                     f"{GRIPPER_REACH} m from the TCP)")
    return out


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Complete ``values`` with defaults and validate every parameter.

    Unknown names are refused (a typo must not silently fall back to a default).
    """
    unknown = sorted(set(values) - set(SPECS))
    if unknown:
        raise ParameterError(f"{unknown[0]}: unknown parameter")
    out: dict[str, Any] = {}
    for spec in SCHEMA:
        value = values.get(spec.name, spec.default)
        out[spec.name] = validate_value(spec, value)
    return out


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML mappings -> dotted parameter names (as rclpy does)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def load_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """Read a ROS 2 parameter file and return the validated parameters of ``node_name``.

    Accepts the node's own section, ``/node``, and the ``/**`` wildcard section (merged, node wins).
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ParameterError(f"params file {path}: cannot be read ({exc.strerror})") from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"params file {path}: not valid YAML ({exc})") from exc
    if not isinstance(doc, Mapping):
        raise ParameterError(f"params file {path}: expected a mapping of node names")
    merged: dict[str, Any] = {}
    found = False
    for key in ("/**", node_name, "/" + node_name):
        section = doc.get(key)
        if section is None:
            continue
        params = section.get("ros__parameters") if isinstance(section, Mapping) else None
        if not isinstance(params, Mapping):
            raise ParameterError(f"params file {path}: section {key!r} has no ros__parameters mapping")
        # rclpy's own: QoS overrides are declared and read by the subscriptions themselves
        merged.update({k: v for k, v in flatten(params).items() if not k.startswith(QOS_OVERRIDES)})
        found = True
    if not found:
        raise ParameterError(f"params file {path}: no section for node {node_name!r} (or '/**')")
    return validate(merged)

