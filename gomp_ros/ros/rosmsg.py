"""rclpy message classes by ROS type name, for the builders in ``convert.py``."""

from __future__ import annotations

import importlib
from functools import cache
from typing import Any


@cache
def ros_type(name: str) -> Any:
    """The rclpy class of a ROS type name such as ``sensor_msgs/msg/Image``."""
    package, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), cls)
