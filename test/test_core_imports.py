"""The core imports no ROS: the node and the message conversion for rclpy are the only places that do."""

from __future__ import annotations

import json
import subprocess
import sys

CORE = ["gomp_ros.params", "gomp_ros.config", "gomp_ros.heightmap", "gomp_ros.obstacles", "gomp_ros.posesets",
        "gomp_ros.qp", "gomp_ros.sqp", "gomp_ros.timeopt", "gomp_ros.check", "gomp_ros.baseline",
        "gomp_ros.planner", "gomp_ros.pool", "gomp_ros.request", "gomp_ros.convert", "gomp_ros.replay",
        "gomp_ros.bench", "gomp_ros.waves"]


def test_core_modules_import_no_ros():
    code = ("import importlib, json, sys\n"
            f"for m in {CORE!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out.strip().splitlines()[-1])
    ros = [m for m in loaded if m.split(".")[0] in ("rclpy", "gomp_interfaces", "rosidl_runtime_py")
           or m.split(".")[0].endswith("_msgs")]
    assert ros == [], ros


def test_the_node_does_import_ros():
    # the check above can fail: the node module itself pulls rclpy in
    code = "import sys, gomp_ros.node; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "True"
