"""The packaging: package.xml files, setup.py, the default parameter file, requirements and CI script."""

from __future__ import annotations

import importlib.metadata
import math
import os
import re
import runpy
import sys
from pathlib import Path
from unittest import mock

import pytest
import yaml
from catkin_pkg.package import parse_package
from helpers import UR_JOINTS

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "gomp_planner.yaml"


# The contract's parameter table (INTERFACE.md) and the planner's additions: name -> default.
# None: no default in the contract (the file has to give a value).
CONTRACT_PARAMETERS = {
    "robot.joint_names": UR_JOINTS,
    "robot.tf_prefix": "",
    "robot.tcp_offset": [0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0],
    "robot.velocity_limits": [math.pi] * 6,
    "robot.acceleration_limits": [10.0] * 6,
    "planner.t_step": 0.008,
    "planner.grasp_rotation_limit": 0.785,
    "planner.place_rotation_limit": math.pi,
    "planner.object_extent": 0.06,
    "planner.time_budget": 2.0,
    "planner.workers": 0,
    "camera.pose_in_base": None,
    "place.pose": None,
    "obstacles.boxes": None,  # default []; the file lists the camera's body
}
PLANNER_PARAMETERS = {
    "planner.clearance": 0.01,
    "planner.gripper_half_width": 0.045,
    "planner.finger_length": 0.05,
    "planner.max_depth_age": 1.0,
    "planner.start_tolerance": 0.01,
    "planner.qp_solver": "piqp",
}

RUN_DEPENDS = {
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "trajectory_msgs",
    "visualization_msgs",
    "builtin_interfaces",
    "gomp_interfaces",
    "python3-numpy",
    "python3-scipy",
    "python3-osqp",
    "pinocchio",
    "example-robot-data",
    "python3-yaml",
    "python3-matplotlib",
}


def _flatten(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


@pytest.fixture(scope="module")
def params() -> dict:
    data = yaml.safe_load(CONFIG.read_text())
    assert list(data) == ["gomp_planner"], "the file configures the gomp_planner node"
    assert list(data["gomp_planner"]) == ["ros__parameters"]
    return _flatten(data["gomp_planner"]["ros__parameters"])


@pytest.fixture(scope="module")
def setup_kwargs() -> dict:
    """What setup.py passes to setuptools.setup(), read without building anything."""
    cwd = os.getcwd()
    os.chdir(ROOT)  # setup.py globs config/ relative to its folder, as pip and colcon run it
    try:
        with mock.patch("setuptools.setup") as setup:
            runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    finally:
        os.chdir(cwd)
    assert setup.call_count == 1
    return setup.call_args.kwargs


def test_package_xml_is_a_valid_ament_python_package():
    pkg = parse_package(ROOT)  # validates: a bad e-mail or missing field raises
    assert pkg.name == "gomp_ros"
    assert pkg.package_format == 3
    assert pkg.get_build_type() == "ament_python"
    assert pkg.maintainers and all(m.email for m in pkg.maintainers)
    run = {d.name for d in pkg.exec_depends}
    assert RUN_DEPENDS <= run, f"package.xml lacks run dependencies: {sorted(RUN_DEPENDS - run)}"
    assert "python3-pytest" in {d.name for d in pkg.test_depends}


def test_interfaces_package_xml_is_a_rosidl_package():
    pkg = parse_package(ROOT / "gomp_interfaces")
    assert pkg.name == "gomp_interfaces"
    assert pkg.package_format == 3
    assert pkg.get_build_type() == "ament_cmake"
    assert "rosidl_interface_packages" in {g.name for g in pkg.member_of_groups}
    assert {"ament_cmake", "rosidl_default_generators"} <= {d.name for d in pkg.buildtool_depends}
    assert "rosidl_default_runtime" in {d.name for d in pkg.exec_depends}
    msgs = {"std_msgs", "geometry_msgs", "sensor_msgs", "trajectory_msgs", "builtin_interfaces"}
    assert msgs <= {d.name for d in pkg.build_depends}
    assert msgs <= {d.name for d in pkg.exec_depends}
    cmake = (ROOT / "gomp_interfaces" / "CMakeLists.txt").read_text()
    for rel in ("msg/CandidateResult.msg", "msg/PlanResult.msg", "srv/PlanPick.srv"):
        assert (ROOT / "gomp_interfaces" / rel).is_file()
        assert f'"{rel}"' in cmake, f"CMakeLists.txt does not generate {rel}"


def test_setup_py_matches_package_xml_and_installs_ament_files(setup_kwargs):
    pkg = parse_package(ROOT)
    assert setup_kwargs["name"] == pkg.name
    assert setup_kwargs["version"] == pkg.version
    assert "gomp_ros" in setup_kwargs["packages"]
    data = {dest: list(files) for dest, files in setup_kwargs["data_files"]}
    assert data["share/ament_index/resource_index/packages"] == ["resource/gomp_ros"]
    assert data["share/gomp_ros"] == ["package.xml"]
    assert "config/gomp_planner.yaml" in data["share/gomp_ros/config"]
    for files in data.values():
        for rel in files:
            assert (ROOT / rel).is_file(), f"setup.py installs {rel}, which does not exist"
    scripts = {
        s.split("=")[0].strip(): s.split("=")[1].strip()
        for s in setup_kwargs["entry_points"]["console_scripts"]
    }
    assert scripts == {"gomp_planner": "gomp_ros.ros.node:main", "gomp_replay": "gomp_ros.tools.replay:main",
                       "gomp_sim": "gomp_ros.ros.sim:main"}


def test_setup_cfg_puts_executables_where_ros2_run_looks():
    text = (ROOT / "setup.cfg").read_text()
    assert re.search(r"^\[develop\]\s*\nscript_dir\s*=\s*\$base/lib/gomp_ros\s*$", text, re.M), text
    assert re.search(r"^\[install\]\s*\ninstall_scripts\s*=\s*\$base/lib/gomp_ros\s*$", text, re.M), text


def test_console_scripts_are_installed_in_the_environment():
    scripts = {
        ep.name: ep.value
        for ep in importlib.metadata.entry_points(group="console_scripts")
        if ep.dist is not None and ep.dist.metadata["Name"] == "gomp_ros"
    }
    assert scripts == {"gomp_planner": "gomp_ros.ros.node:main", "gomp_replay": "gomp_ros.tools.replay:main",
                       "gomp_sim": "gomp_ros.ros.sim:main"}
    for name in scripts:
        assert (Path(os.path.dirname(sys.executable)) / name).is_file(), f"{name} not in the venv's bin/"


def test_default_parameter_file_has_every_contract_parameter(params):
    expected = {**CONTRACT_PARAMETERS, **PLANNER_PARAMETERS}
    missing = sorted(set(expected) - set(params))
    assert not missing, f"config/gomp_planner.yaml lacks {missing}"
    for name, default in expected.items():
        if default is not None:
            assert _same(params[name], default), f"{name}: {params[name]!r} is not the default {default!r}"


def _same(value, default) -> bool:
    """Equal, floats within 1e-12, and of the same kind (a float stays a float, an int an int)."""
    if isinstance(default, list):
        return isinstance(value, list) and len(value) == len(default) and all(map(_same, value, default))
    if isinstance(default, float):
        return isinstance(value, float) and math.isclose(value, default, rel_tol=1e-12)
    return type(value) is type(default) and value == default


@pytest.mark.parametrize("name", ["camera.pose_in_base", "place.pose", "robot.tcp_offset"])
def test_default_poses_are_seven_floats_with_a_unit_quaternion(params, name):
    pose = params[name]
    assert len(pose) == 7 and all(isinstance(v, float) for v in pose), pose
    assert math.isclose(math.fsum(q * q for q in pose[3:]), 1.0, abs_tol=1e-9), (
        f"{name}: not a unit quaternion"
    )


def test_default_camera_looks_down_and_place_tcp_points_down(params):
    # quaternion [1, 0, 0, 0]: a rotation of pi about x, so the optical/TCP z axis is base -z
    camera, place = params["camera.pose_in_base"], params["place.pose"]
    assert camera[2] > 0.5 and camera[3:] == [1.0, 0.0, 0.0, 0.0]
    assert place[2] > 0.0 and place[3:] == [1.0, 0.0, 0.0, 0.0]
    boxes = params["obstacles.boxes"]
    assert boxes and len(boxes) % 6 == 0 and all(isinstance(v, float) for v in boxes), boxes
    assert all(size > 0 for i in range(0, len(boxes), 6) for size in boxes[i + 3 : i + 6]), boxes


def test_rcl_reads_the_default_parameter_file_with_the_right_types():
    """The node takes the file through `--ros-args --params-file`, parsed by rcl, not PyYAML."""
    import rclpy
    from rclpy.parameter import Parameter

    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(CONFIG)], context=context)
    try:
        node = rclpy.create_node(
            "gomp_planner", context=context, automatically_declare_parameters_from_overrides=True
        )
        got = {
            p.name: p.type_
            for p in node.get_parameters(sorted({**CONTRACT_PARAMETERS, **PLANNER_PARAMETERS}))
        }
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    t = Parameter.Type
    expected = {
        "robot.joint_names": t.STRING_ARRAY,
        "robot.tf_prefix": t.STRING,
        "robot.tcp_offset": t.DOUBLE_ARRAY,
        "robot.velocity_limits": t.DOUBLE_ARRAY,
        "robot.acceleration_limits": t.DOUBLE_ARRAY,
        "planner.workers": t.INTEGER,
        "planner.qp_solver": t.STRING,
        "camera.pose_in_base": t.DOUBLE_ARRAY,
        "place.pose": t.DOUBLE_ARRAY,
        # not [] in the file: rcl reads an empty list as NOT_SET, which declaring a double[] refuses
        "obstacles.boxes": t.DOUBLE_ARRAY,
    }
    for name in {**CONTRACT_PARAMETERS, **PLANNER_PARAMETERS}:
        expected.setdefault(name, t.DOUBLE)
    wrong = {name: (got.get(name), kind) for name, kind in expected.items() if got.get(name) != kind}
    assert not wrong, f"(got, expected) parameter types: {wrong}"


def test_default_parameter_file_passes_the_planner_schema():
    params_mod = pytest.importorskip("gomp_ros.core.params", reason="gomp_ros.core.params not written yet")
    values = params_mod.load_params_file(CONFIG)
    params_mod.validate(values)
    declared = {spec.name for spec in params_mod.SCHEMA}
    assert declared <= set(values), (
        f"the default file lacks declared parameters {sorted(declared - set(values))}"
    )


def _requirement_names(path: Path) -> set[str]:
    names = set()
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line and not line.startswith("-"):
            names.add(re.sub(r"[-_.]+", "-", re.split(r"[<>=!~; \[]", line)[0]).lower())
    return names


def test_every_requirement_is_pinned_in_the_constraints():
    pins = {}
    for line in (ROOT / "requirements" / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    direct = set()
    for name in ("base.txt", "build.txt", "dev.txt"):
        direct |= _requirement_names(ROOT / "requirements" / name)
    assert {"ros-jazzy-rclpy", "osqp", "pin", "colcon-common-extensions", "scikit-build-core"} <= direct
    unpinned = sorted(n for n in direct if not pins.get(n))
    assert not unpinned, f"not in requirements/constraints.txt (run make constraints): {unpinned}"
    for name, version in pins.items():
        installed = importlib.metadata.version(name)
        assert installed == version, f"{name}: {installed} installed, {version} pinned: run make venv"


def test_the_venv_has_every_isolated_build_requirement_of_the_interfaces():
    """make venv builds gomp_interfaces unisolated: the venv needs all its build-system.requires."""
    import tomllib

    pyproject = tomllib.loads((ROOT / "gomp_interfaces" / "pyproject.toml").read_text())
    requires = {
        re.sub(r"[-_.]+", "-", re.split(r"[<>=!~; ]", r)[0]).lower()
        for r in pyproject["build-system"]["requires"]
    }
    missing = []
    for name in sorted(requires):
        try:
            importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            missing.append(name)
    assert not missing, (
        f"in gomp_interfaces/pyproject.toml but not in the venv (requirements/build.txt): {missing}"
    )
    build_txt = _requirement_names(ROOT / "requirements" / "build.txt")
    # ninja and setuptools serve the venv build and colcon; scikit-build-core adds ninja itself when isolated
    assert build_txt - {"ninja", "setuptools"} <= requires, sorted(build_txt - requires)
    assert pyproject["tool"]["scikit-build"]["wheel"]["install-dir"] == "/data"


def test_ci_script_runs_make_test_and_is_executable():
    script = ROOT / ".ci" / "run"
    assert os.access(script, os.X_OK)
    text = script.read_text()
    assert "make test" in text and "set -euo pipefail" in text


def test_gitignore_keeps_build_outputs_out():
    lines = set((ROOT / ".gitignore").read_text().split())
    assert {".venv/", "build/", "install/", "log/", "out/", "__pycache__/", "*.egg-info/"} <= lines


def test_one_version_read_from_package_xml():
    # package.xml is the one place; setup.py, the interfaces' build and gomp_ros.__version__ read it, and the
    # interfaces' own package.xml (a ROS package's version is literal there) is kept the same
    import gomp_ros

    version = parse_package(ROOT).version
    assert parse_package(ROOT / "gomp_interfaces").version == version
    assert gomp_ros.__version__ == version
    assert importlib.metadata.version("gomp-interfaces") == version
    assert "version =" not in (ROOT / "gomp_interfaces" / "pyproject.toml").read_text().split("[tool.")[0]
    assert re.search(r"version\s*=\s*[\"']", (ROOT / "setup.py").read_text()) is None
