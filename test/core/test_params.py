"""Parameter schema (gomp_ros.core.params) and the typed config built from it (gomp_ros.core.config)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.params import (
    SCHEMA,
    SPECS,
    UR_JOINTS,
    ParameterError,
    flatten,
    load_params_file,
    validate,
)

REPO = Path(__file__).resolve().parents[2]
DEFAULT_FILE = REPO / "config" / "gomp_planner.yaml"

CAMERA = [0.5, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]
PLACE = [0.0, 0.55, 0.25, 1.0, 0.0, 0.0, 0.0]
REQUIRED = {"camera.pose_in_base": CAMERA, "place.pose": PLACE}

# The parameters of the node's contract (README "Parameters", config/gomp_planner.yaml).
CONTRACT = {
    "robot.joint_names": "string[]",
    "robot.tf_prefix": "string",
    "robot.description_source": "string",
    "robot.description_file": "string",
    "robot.tcp_offset": "double[]",
    "robot.velocity_limits": "double[]",
    "robot.acceleration_limits": "double[]",
    "robot.base_frame": "string",
    "robot.gripper_boxes": "double[]",
    "planner.t_step": "double",
    "planner.grasp_rotation_limit": "double",
    "planner.place_rotation_limit": "double",
    "planner.object_extent": "double",
    "planner.time_budget": "double",
    "planner.workers": "int",
    "planner.clearance": "double",
    "planner.robot_clearance": "double",
    "planner.gripper_half_width": "double",
    "planner.finger_length": "double",
    "planner.max_depth_age": "double",
    "planner.start_tolerance": "double",
    "planner.qp_solver": "string",
    "planner.approach_distance": "double",
    "planner.approach_speed": "double",
    "planner.max_joint_state_age": "double",
    "camera.pose_in_base": "double[]",
    "camera.frame_id": "string",
    "place.pose": "double[]",
    "obstacles.boxes": "double[]",
}


def with_required(**overrides: Any) -> dict[str, Any]:
    """The required parameters plus ``overrides`` (keys with '__' for '.')."""
    values: dict[str, Any] = dict(REQUIRED)
    values.update({k.replace("__", "."): v for k, v in overrides.items()})
    return values


def refused(values: dict[str, Any], name: str) -> str:
    """Assert validate() refuses ``values`` with a message that starts with ``name``; return it."""
    with pytest.raises(ParameterError) as info:
        validate(values)
    msg = str(info.value)
    assert msg.startswith(name + ":"), msg
    return msg


# --- schema and defaults -------------------------------------------------------------------------------


def test_schema_declares_every_contract_parameter_with_its_type() -> None:
    assert {s.name: s.kind for s in SCHEMA} == CONTRACT
    assert len(SPECS) == len(SCHEMA)  # no name declared twice
    for spec in SCHEMA:
        assert spec.description.strip(), spec.name


def test_default_params_file_sets_every_parameter_but_the_optional_boxes_default() -> None:
    doc = yaml.safe_load(DEFAULT_FILE.read_text())
    names = set(flatten(doc["gomp_planner"]["ros__parameters"]))
    assert names == set(CONTRACT)
    p = load_params_file(DEFAULT_FILE)
    assert set(p) == set(CONTRACT)


def test_defaults_fill_in() -> None:
    p = validate(REQUIRED)
    assert set(p) == set(CONTRACT)
    assert p["robot.joint_names"] == list(UR_JOINTS)
    assert p["robot.tcp_offset"] == [0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0]
    assert p["robot.velocity_limits"] == [math.pi] * 6
    assert p["planner.t_step"] == pytest.approx(0.008)
    assert p["planner.qp_solver"] == "piqp"
    assert p["planner.workers"] == 0
    assert p["obstacles.boxes"] == []
    assert p["camera.pose_in_base"] == CAMERA


def test_given_values_win_over_defaults_and_ints_become_floats() -> None:
    p = validate(with_required(planner__t_step=0.016, robot__acceleration_limits=[5, 5, 5, 5, 5, 5],
                               planner__qp_solver="osqp"))
    assert p["planner.t_step"] == 0.016
    assert p["robot.acceleration_limits"] == [5.0] * 6
    assert all(isinstance(v, float) for v in p["robot.acceleration_limits"])
    assert p["planner.qp_solver"] == "osqp"


# --- refusals name the parameter -----------------------------------------------------------------------


def test_wrong_array_length() -> None:
    msg = refused(with_required(robot__velocity_limits=[1.0] * 5), "robot.velocity_limits")
    assert "6" in msg and "5" in msg


def test_nan_in_a_list() -> None:
    msg = refused(with_required(robot__acceleration_limits=[1.0, 1.0, float("nan"), 1.0, 1.0, 1.0]),
                  "robot.acceleration_limits")
    assert "element 2" in msg


@pytest.mark.parametrize("name", ["robot.velocity_limits", "robot.acceleration_limits"])
@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_non_positive_limit(name: str, bad: float) -> None:
    refused(with_required(**{name: [1.0, 1.0, 1.0, bad, 1.0, 1.0]}), name)


def test_t_step_zero() -> None:
    refused(with_required(planner__t_step=0.0), "planner.t_step")


@pytest.mark.parametrize("name", ["robot.tcp_offset", "camera.pose_in_base", "place.pose"])
def test_non_unit_quaternion(name: str) -> None:
    msg = refused(with_required(**{name: [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 2.0]}), name)
    assert "quaternion" in msg


def test_nearly_unit_quaternion_is_accepted() -> None:
    s = math.sqrt(0.5) * (1 + 2e-4)
    p = validate(with_required(place__pose=[0.0, 0.5, 0.3, s, 0.0, 0.0, s]))
    assert p["place.pose"][3] == pytest.approx(s)


def test_boxes_not_a_multiple_of_six() -> None:
    refused(with_required(obstacles__boxes=[0.5, 0.0, 0.9, 0.1, 0.1]), "obstacles.boxes")


def test_box_with_a_zero_size() -> None:
    good = [0.5, 0.0, 0.9, 0.1, 0.1, 0.1]
    msg = refused(with_required(obstacles__boxes=good + [0.2, 0.2, 0.2, 0.1, 0.0, 0.1]), "obstacles.boxes")
    assert "box 1" in msg


@pytest.mark.parametrize("box", [[0.0, 0.0, -0.1, 0.08, 0.05], [0.0, 0.0, -0.1, 0.08, -0.05, 0.1],
                                 [0.0, 0.0, -0.6, 0.08, 0.05, 0.1], [0.0, 0.0, -0.1, 0.08, 0.05, 0.6],
                                 [0.0, 0.0, float("nan"), 0.08, 0.05, 0.1]])
def test_a_gripper_box_that_is_not_one_is_refused(box: list[float]) -> None:
    refused(with_required(robot__gripper_boxes=box), "robot.gripper_boxes")


def test_gripper_boxes_default_and_empty() -> None:
    assert validate(with_required())["robot.gripper_boxes"] == [0.0, 0.0, -0.10, 0.08, 0.05, 0.10]
    assert validate(with_required(robot__gripper_boxes=[]))["robot.gripper_boxes"] == []


def test_unknown_parameter_name() -> None:
    msg = refused(with_required(planner__tstep=0.01), "planner.tstep")
    assert "unknown" in msg


def test_qp_solver_not_in_choices() -> None:
    msg = refused(with_required(planner__qp_solver="gurobi"), "planner.qp_solver")
    assert "osqp" in msg and "piqp" in msg


@pytest.mark.parametrize("name", ["camera.pose_in_base", "place.pose"])
def test_missing_required_pose(name: str) -> None:
    values = dict(REQUIRED)
    del values[name]
    msg = refused(values, name)
    assert "required" in msg


def test_wrong_types_are_refused() -> None:
    refused(with_required(planner__workers=1.5), "planner.workers")
    refused(with_required(planner__workers=True), "planner.workers")
    refused(with_required(planner__t_step="0.008"), "planner.t_step")
    refused(with_required(robot__joint_names=["a", "b", "c", "d", "e", "a"]), "robot.joint_names")


# --- parameter files -----------------------------------------------------------------------------------


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


CAMERA_YAML = "[0.5, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]"
PLACE_YAML = "[0.0, 0.55, 0.25, 1.0, 0.0, 0.0, 0.0]"


def test_load_node_section_with_nested_yaml(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
gomp_planner:
  ros__parameters:
    camera:
      pose_in_base: {CAMERA_YAML}
    place:
      pose: {PLACE_YAML}
    planner:
      t_step: 0.016
      workers: 3
""")
    p = load_params_file(path)
    assert p["planner.t_step"] == 0.016
    assert p["planner.workers"] == 3
    assert p["camera.pose_in_base"] == CAMERA
    assert p["planner.clearance"] == pytest.approx(0.01)  # a default


def test_load_wildcard_section(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
/**:
  ros__parameters:
    camera: {{pose_in_base: {CAMERA_YAML}}}
    place: {{pose: {PLACE_YAML}}}
    planner: {{qp_solver: osqp}}
""")
    assert load_params_file(path)["planner.qp_solver"] == "osqp"


def test_load_merges_wildcard_and_node_sections_node_wins(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
/**:
  ros__parameters:
    camera: {{pose_in_base: {CAMERA_YAML}}}
    planner: {{t_step: 0.004, workers: 2}}
gomp_planner:
  ros__parameters:
    place: {{pose: {PLACE_YAML}}}
    planner: {{t_step: 0.016}}
other_node:
  ros__parameters:
    planner: {{t_step: 0.05}}
""")
    p = load_params_file(path)
    assert p["planner.t_step"] == 0.016  # node section wins
    assert p["planner.workers"] == 2  # from '/**'
    assert p["camera.pose_in_base"] == CAMERA
    assert p["place.pose"] == PLACE


def test_load_validates_the_file_values(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
gomp_planner:
  ros__parameters:
    camera: {{pose_in_base: {CAMERA_YAML}}}
    place: {{pose: {PLACE_YAML}}}
    robot: {{velocity_limits: [1.0, 1.0, 1.0, 1.0, 1.0]}}
""")
    with pytest.raises(ParameterError, match=r"^robot\.velocity_limits:"):
        load_params_file(path)


def test_unreadable_file(tmp_path: Path) -> None:
    path = tmp_path / "missing.yaml"
    with pytest.raises(ParameterError) as info:
        load_params_file(path)
    assert str(path) in str(info.value)


def test_path_that_is_a_directory(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="cannot be read") as info:
        load_params_file(tmp_path)
    assert str(tmp_path) in str(info.value)


def test_bad_yaml(tmp_path: Path) -> None:
    path = write(tmp_path, "gomp_planner:\n  ros__parameters: [unclosed\n")
    with pytest.raises(ParameterError, match="YAML") as info:
        load_params_file(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("text", ["other_node:\n  ros__parameters: {planner: {t_step: 0.01}}\n", "- a list\n", ""])
def test_no_section_for_the_node(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        load_params_file(path)
    assert str(path) in str(info.value)


def test_section_without_ros_parameters(tmp_path: Path) -> None:
    path = write(tmp_path, "gomp_planner:\n  planner: {t_step: 0.01}\n")
    with pytest.raises(ParameterError, match="ros__parameters") as info:
        load_params_file(path)
    assert str(path) in str(info.value)


# --- PlannerConfig -------------------------------------------------------------------------------------


def test_config_from_params_builds_read_only_arrays() -> None:
    cfg = PlannerConfig.from_params(with_required(robot__velocity_limits=[1, 2, 3, 4, 5, 6]))
    np.testing.assert_array_equal(cfg.v_max, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert cfg.v_max.dtype == np.float64
    np.testing.assert_array_equal(cfg.a_max, [10.0] * 6)
    np.testing.assert_array_equal(cfg.camera_pose, CAMERA)
    np.testing.assert_array_equal(cfg.place_pose, PLACE)
    np.testing.assert_array_equal(cfg.tcp_offset, [0, 0, 0.15, 0, 0, 0, 1])
    for a in (cfg.v_max, cfg.a_max, cfg.tcp_offset, cfg.camera_pose, cfg.place_pose, cfg.boxes):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 1.0
    assert cfg.joint_names == UR_JOINTS
    assert cfg.t_step == pytest.approx(0.008)
    assert cfg.qp_solver == "piqp"
    assert cfg.camera_frame == "camera_depth_optical_frame"
    assert cfg.base_frame == "base_link"


def test_config_boxes_reshaped() -> None:
    boxes = [0.5, 0.0, 0.95, 0.12, 0.12, 0.1, 0.3, -0.2, 0.1, 0.05, 0.06, 0.07]
    cfg = PlannerConfig.from_params(with_required(obstacles__boxes=boxes))
    assert cfg.boxes.shape == (2, 6)
    np.testing.assert_array_equal(cfg.boxes[1], [0.3, -0.2, 0.1, 0.05, 0.06, 0.07])
    assert PlannerConfig.from_params(REQUIRED).boxes.shape == (0, 6)


def test_config_refuses_what_validate_refuses() -> None:
    with pytest.raises(ParameterError, match=r"^planner\.t_step:"):
        PlannerConfig.from_params(with_required(planner__t_step=0))


def test_config_n_workers() -> None:
    assert PlannerConfig.from_params(with_required(planner__workers=3)).n_workers == 3
    auto = PlannerConfig.from_params(with_required(planner__workers=0)).n_workers
    assert auto == max(1, os.cpu_count() or 1)
    assert auto >= 1


def test_config_prefixed_joint_names() -> None:
    cfg = PlannerConfig.from_params(with_required(robot__tf_prefix="ur_"))
    assert cfg.prefixed_joint_names == ["ur_" + n for n in UR_JOINTS]
