"""The parameter schema (``params.py``) as ROS 2 parameters: descriptors, declaration, reading back."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from gomp_ros.core.params import SCHEMA, SPECS, ParamSpec


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Description, type and range of one parameter, as ``ros2 param describe`` shows them.

    Declared with dynamic typing so that ``time_budget: 2`` (an integer in YAML) is accepted for a double;
    the schema checks and normalises the type itself, and refuses a wrong one naming the parameter.
    """
    d = ParameterDescriptor(name=spec.name, description=spec.description, dynamic_typing=True)
    notes = [f"type {spec.kind}"]
    if spec.length is not None:
        notes.append(f"{spec.length} values")
    if spec.positive:
        notes.append("> 0")
    if spec.pose:
        notes.append("[x y z qx qy qz qw], unit quaternion")
    if spec.choices:
        notes.append("one of " + ", ".join(spec.choices))
    if spec.required:
        notes.append("required")
    d.additional_constraints = "; ".join(notes)
    lo = spec.min_value if spec.min_value is not None else (0.0 if spec.positive else None)
    if spec.kind == "double" and (lo is not None or spec.max_value is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(lo if lo is not None else -1e300),
                                                     to_value=float(spec.max_value if spec.max_value is not None
                                                                    else 1e300), step=0.0)]
    if spec.kind == "int" and (spec.min_value is not None or spec.max_value is not None):
        d.integer_range = [IntegerRange(from_value=int(spec.min_value or 0), to_value=int(spec.max_value or 2**31 - 1),
                                        step=1)]
    return d


def declare_all(node: Node) -> None:
    """Declare every schema parameter (defaults from the schema; required ones without a value)."""
    for spec in SCHEMA:
        value: Any = spec.default
        if isinstance(value, list) and not value:
            value = None  # an empty list has no element type; unset means the schema's default
        node.declare_parameter(spec.name, value, descriptor(spec))


def current_values(node: Node) -> dict[str, Any]:
    """The declared parameters as plain Python values; unset ones are left out (the schema default
    applies, or the schema reports a required one missing)."""
    out: dict[str, Any] = {}
    for spec in SCHEMA:
        try:
            value = node.get_parameter(spec.name).value
        except ParameterUninitializedException:
            continue
        if value is None:
            continue
        out[spec.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, list | tuple):
        return list(value)
    return value


def with_changes(node: Node, params: list[Parameter]) -> dict[str, Any]:
    """The current values with ``params`` applied (what the node would hold if they were accepted)."""
    values = current_values(node)
    for p in params:
        if p.name not in SPECS:
            continue
        if p.type_ == Parameter.Type.NOT_SET:
            values.pop(p.name, None)
        else:
            values[p.name] = _plain(p.value)
    return values
