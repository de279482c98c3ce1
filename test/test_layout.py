"""The folders are the architecture: a module's layer (its subpackage of gomp_ros) says what it may import.

core -> nothing of gomp_ros but itself, and no ROS; parallel -> core, no ROS; ros -> core, parallel; bags ->
core, ros (message classes); scenegen -> core, bags; tools -> anything. Checked in the source (every import
statement, the ones inside functions too) and, for the layers without ROS, by importing every module.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gomp_ros"
LAYERS = ("core", "parallel", "ros", "bags", "scenegen", "tools")
MAY_IMPORT = {
    "core": {"core"},
    "parallel": {"core", "parallel"},
    "ros": {"core", "parallel", "ros"},
    "bags": {"core", "ros", "bags"},
    "scenegen": {"core", "bags", "scenegen"},
    "tools": set(LAYERS),
}
WITHOUT_ROS = ("core", "parallel")


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return top in ("rclpy", "gomp_interfaces", "rosidl_runtime_py", "rosbags") or top.endswith("_msgs")


def imports(path: Path) -> list[str]:
    """Every module an import statement of the file names (absolute; relative ones resolved)."""
    here = path.relative_to(PACKAGE.parent).with_suffix("").parts
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*here[:len(here) - node.level], *([base] if base else [])])
            out += [base] if base != "gomp_ros" else [f"gomp_ros.{a.name}" for a in node.names]
    return out


def modules(layer: str) -> list[Path]:
    return sorted((PACKAGE / layer).rglob("*.py"))


def wrong_imports(layer: str) -> list[str]:
    wrong = []
    for path in modules(layer):
        for m in imports(path):
            parts = m.split(".")
            if parts[0] == "gomp_ros" and len(parts) > 1 and parts[1] not in MAY_IMPORT[layer]:
                wrong.append(f"{path.relative_to(PACKAGE)} imports {m}")
            if layer in WITHOUT_ROS and is_ros(m):
                wrong.append(f"{path.relative_to(PACKAGE)} imports {m} (ROS)")
    return wrong


def test_every_module_is_in_a_layer() -> None:
    assert sorted(p.name for p in PACKAGE.glob("*.py")) == ["__init__.py"]
    assert sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__") == sorted(LAYERS)
    assert not [m for m in imports(PACKAGE / "__init__.py") if m.startswith("gomp_ros")]


@pytest.mark.parametrize("layer", LAYERS)
def test_a_layer_imports_only_the_layers_below_it(layer: str) -> None:
    assert wrong_imports(layer) == []


def test_the_layout_check_sees_a_wrong_import() -> None:
    # the check above can fail: a made-up core module that imports rclpy, the pool and the node, in a function
    bad = PACKAGE / "core" / "_made_up.py"
    try:
        bad.write_text("def f():\n    import rclpy\n    from gomp_ros.parallel import pool\n"
                       "    from ..ros import node\n")
        assert imports(bad) == ["rclpy", "gomp_ros.parallel", "gomp_ros.ros"]
        assert wrong_imports("core") == ["core/_made_up.py imports rclpy (ROS)",
                                         "core/_made_up.py imports gomp_ros.parallel",
                                         "core/_made_up.py imports gomp_ros.ros"]
    finally:
        bad.unlink()


@pytest.mark.parametrize("layer", WITHOUT_ROS)
def test_importing_a_layer_without_ros_loads_none(layer: str) -> None:
    names = [".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
             for p in modules(layer)]
    code = ("import importlib, json, sys\n"
            f"for m in {names!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out.strip().splitlines()[-1])
    assert len([m for m in loaded if m.startswith(f"gomp_ros.{layer}.")]) >= len(names) - 1
    assert [m for m in loaded if is_ros(m)] == []


def test_the_node_does_import_ros() -> None:
    # the check above can fail: the node module itself pulls rclpy in
    code = "import sys, gomp_ros.ros.node; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "True"
