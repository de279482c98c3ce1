"""The repository as a colcon workspace: `colcon build` at the root builds both packages against the venv.

The sources are copied to a temporary workspace so that the build's outputs (build/, install/, log/ and the
egg-info that setup.py writes) never land in the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
COPIED = [
    "package.xml",
    "setup.py",
    "setup.cfg",
    "colcon_defaults.yaml",
    "resource",
    "config",
    "gomp_ros",
    "gomp_interfaces",
]
IGNORED = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "install", "log")


def _colcon_env(ws: Path) -> dict[str, str]:
    """The environment of a shell with the venv activated and nothing of ROS sourced."""
    env = dict(os.environ)
    for name in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH"):
        env.pop(name, None)
    env["COLCON_HOME"] = str(ws / ".colcon_home")  # no user-wide colcon defaults
    env["VIRTUAL_ENV"] = sys.prefix
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    return env


def _run(cmd: list[str], cwd: Path, timeout: float, env: dict[str, str] | None = None) -> str:
    proc = subprocess.run(
        cmd,
        cwd=cwd,
        env=env or _colcon_env(cwd),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("colcon_ws")
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, ws / name, ignore=IGNORED)
        else:
            shutil.copy2(src, ws / name)
    return ws


@pytest.fixture(scope="module")
def built(workspace) -> Path:
    colcon = VENV_BIN / "colcon"
    assert colcon.is_file(), f"{colcon} missing: colcon-common-extensions is a dev requirement"
    out = _run([str(colcon), "build"], cwd=workspace, timeout=900)
    assert "2 packages finished" in out, out
    return workspace / "install"


def test_colcon_finds_both_packages_with_their_build_types(workspace):
    out = _run([str(VENV_BIN / "colcon"), "list"], cwd=workspace, timeout=120)
    rows = {tuple(line.split("\t")) for line in out.splitlines() if line.strip()}
    assert rows == {
        ("gomp_ros", ".", "(ros.ament_python)"),
        ("gomp_interfaces", "gomp_interfaces", "(ros.ament_cmake)"),
    }, out


def test_colcon_build_installs_the_ament_layout(built):
    share = built / "gomp_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "gomp_ros").is_file()
    assert (share / "gomp_ros" / "package.xml").is_file()
    assert (share / "gomp_ros" / "config" / "gomp_planner.yaml").is_file()
    for exe in ("gomp_planner", "gomp_replay"):
        script = built / "gomp_ros" / "lib" / "gomp_ros" / exe  # where `ros2 run gomp_ros <exe>` looks
        assert script.is_file() and os.access(script, os.X_OK), script
        assert script.read_text().startswith(f"#!{sys.executable}"), script.read_text()[:200]
    lib = built / "gomp_interfaces" / "lib"
    assert (lib / "libgomp_interfaces__rosidl_typesupport_c.so").is_file()
    assert (built / "gomp_interfaces" / "share" / "gomp_interfaces" / "msg" / "PlanResult.msg").is_file()


CHECK = textwrap.dedent(
    """
    import json, os

    import gomp_interfaces
    import gomp_ros
    from ament_index_python.packages import get_package_share_directory
    from rclpy.serialization import deserialize_message, serialize_message

    from gomp_interfaces.msg import CandidateResult, PlanResult
    from gomp_interfaces.srv import PlanPick

    msg = PlanResult(grasp_index=2, candidates=[CandidateResult(index=2, message="ok")])
    copy = deserialize_message(serialize_message(msg), PlanResult)
    request = deserialize_message(serialize_message(PlanPick.Request(execute=True)), PlanPick.Request)
    with open("/proc/self/maps") as maps:
        libs = sorted({line.split()[-1] for line in maps if "libgomp_interfaces__" in line})
    print(json.dumps({
        "interfaces": gomp_interfaces.__file__,
        "gomp_ros": gomp_ros.__file__,
        "share": get_package_share_directory("gomp_ros"),
        "round_trip": copy == msg and request.execute,
        "libs": libs,
    }))
    """
)


def _check_in_sourced_install(install: Path, env: dict[str, str]) -> dict:
    probe = install.parent / "probe"  # not the workspace root, whose gomp_ros/ would shadow the install's
    probe.mkdir(exist_ok=True)
    script = probe / "check_install.py"
    script.write_text(CHECK)
    out = _run(
        ["bash", "-c", f'source "{install}/setup.bash" && python "{script}"'],
        cwd=probe,
        timeout=120,
        env=env,
    )
    return json.loads(out.strip().splitlines()[-1])


def test_install_space_provides_the_interfaces_and_the_package(built):
    # This process was started through the wheels' bootstrapper, which set LD_LIBRARY_PATH once; the
    # child keeps that order, with setup.bash's install/*/lib in front.
    env = _colcon_env(built.parent)
    assert env.get("_ROS_WHEELS_BOOTSTRAP_COMPLETE") == "1"
    got = _check_in_sourced_install(built, env)
    assert got["round_trip"] is True
    assert Path(got["interfaces"]).is_relative_to(built / "gomp_interfaces"), got
    assert Path(got["gomp_ros"]).is_relative_to(built / "gomp_ros"), got
    assert Path(got["share"]) == built / "gomp_ros" / "share" / "gomp_ros", got
    assert got["libs"], "no libgomp_interfaces__*.so was loaded"
    outside = [lib for lib in got["libs"] if not Path(lib).is_relative_to(built)]
    assert not outside, f"interface libraries loaded from outside the install space: {outside}"


def test_install_space_works_from_a_fresh_shell(built):
    """As a user would: a new shell, `source install/setup.bash`, the bootstrapper sets the library path."""
    env = _colcon_env(built.parent)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env.pop("LD_LIBRARY_PATH", None)
    got = _check_in_sourced_install(built, env)
    assert got["round_trip"] is True
    assert Path(got["interfaces"]).is_relative_to(built / "gomp_interfaces"), got
