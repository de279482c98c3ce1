"""Other arms for tests and benchmarks: example-robot-data's UR3 and UR10, a UR5 calibrated as
``ur_calibration`` writes it (joint origins moved by millimetres and milliradians), and cells sized for each
arm's reach.

A calibration of our own making: each of the six arm joints' ``<origin>`` moved by up to ``mm`` in x, y, z and
``mrad`` in roll, pitch, yaw (seeded), as the factory calibration's deltas do; the links' meshes stay as
they are (calibration moves joints, not shapes).
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from .model import UR_JOINTS, SceneSpec

UR5_REACH = 0.425 + 0.39225  # m, |a2| + |a3| of the UR5: the cells of the suites are sized for it
REACH = {"ur3": 0.24365 + 0.21325, "ur5": UR5_REACH, "ur10": 0.612 + 0.5723}
_ORIGIN = re.compile(r'<origin\s+rpy="([^"]*)"\s+xyz="([^"]*)"\s*/>')


def ur_urdf(arm: str) -> Path:
    """example-robot-data's URDF of ``arm`` (``ur3``, ``ur5``, ``ur10``)."""
    from gomp_ros.core.description import bundled_urdf_path

    if arm not in REACH:
        raise ValueError(f"arm must be one of {', '.join(REACH)}, got {arm!r}")
    return bundled_urdf_path().with_name(f"{arm}_robot.urdf")


def calibrated(xml: str, seed: int, mm: float = 3.0, mrad: float = 2.0) -> str:
    """The URDF text ``xml`` with each UR joint's origin moved by up to ``mm`` mm and ``mrad`` mrad per axis."""
    rng = np.random.default_rng(seed)
    out = xml
    for joint in UR_JOINTS:
        start = out.index(f'<joint name="{joint}"')
        end = out.index("</joint>", start)
        block = out[start:end]
        m = _ORIGIN.search(block)
        if m is None:
            raise ValueError(f"joint {joint} has no <origin rpy=... xyz=...> to calibrate")
        rpy = np.array(m.group(1).split(), dtype=float) + rng.uniform(-mrad, mrad, 3) * 1e-3
        xyz = np.array(m.group(2).split(), dtype=float) + rng.uniform(-mm, mm, 3) * 1e-3
        origin = (f'<origin rpy="{" ".join(repr(float(v)) for v in rpy)}" '
                  f'xyz="{" ".join(repr(float(v)) for v in xyz)}"/>')
        out = out[:start] + block[:m.start()] + origin + block[m.end():] + out[end:]
    return out


def write_calibrated_ur5(path: Path, seed: int = 1, mm: float = 3.0, mrad: float = 2.0) -> Path:
    """A calibrated UR5's URDF (``calibrated`` of example-robot-data's) written to ``path``."""
    path.write_text(calibrated(ur_urdf("ur5").read_text(), seed, mm, mrad))
    return path


def _scaled(r: tuple[float, float], s: float) -> tuple[float, float]:
    return (r[0] * s, r[1] * s)


def for_reach(spec: SceneSpec, reach: float, name: str = "") -> SceneSpec:
    """``spec``'s cell sized for an arm of ``reach`` (m, |a2| + |a3|) instead of the UR5's: the bins' places,
    the pick bin's size and the camera's height scaled by reach / UR5_REACH (the bin no smaller than holds a
    few objects); the bins' walls, the objects' heights (and ``object_extent``) and the place's too, but never
    higher than for the UR5 (the gripper is the same); the objects' footprints as they were."""
    s = reach / UR5_REACH
    inner = (max(0.30, spec.pick_bin_inner[0] * s), max(0.24, spec.pick_bin_inner[1] * s))
    low = min(1.0, s)  # (walls no higher for a longer arm: the objects are as tall as they were)
    n = spec.n_objects if s >= 1.0 else (min(spec.n_objects[0], 3), min(spec.n_objects[1], 4))
    return dataclasses.replace(
        spec, name=name or f"{spec.name}_reach{reach:.2f}",
        pick_bin_centre=(spec.pick_bin_centre[0] * s, spec.pick_bin_centre[1] * s), pick_bin_inner=inner,
        pick_bin_wall_height=_scaled(spec.pick_bin_wall_height, low), place_bin_x=_scaled(spec.place_bin_x, s),
        place_bin_y=_scaled(spec.place_bin_y, s), place_bin_wall_height=_scaled(spec.place_bin_wall_height, low),
        place_height=_scaled(spec.place_height, low), object_height=_scaled(spec.object_height, low),
        object_extent=None if spec.object_extent is None else spec.object_extent * low,
        camera_height=_scaled(spec.camera_height, max(s, 0.7)), n_objects=n)


def ros2_style(d1: float, a2: float, a3: float, d4: float, d5: float, d6: float, name: str = "ur") -> str:
    """A kinematic URDF (no geometry) laid out as Universal_Robots_ROS2_Description's ``ur.urdf.xacro`` lays
    out an arm from its DH lengths (e-series among them): ``base_link_inertia`` turned by π, every joint about
    its own z, the wrists' frames turned by π/2, ``flange`` and ``tool0`` after ``wrist_3_link``."""
    pi, half = repr(math.pi), repr(math.pi / 2)
    joints = (
        ("shoulder_pan_joint", "base_link_inertia", "shoulder_link", f"0 0 {d1!r}", "0 0 0"),
        ("shoulder_lift_joint", "shoulder_link", "upper_arm_link", "0 0 0", f"{half} 0 0"),
        ("elbow_joint", "upper_arm_link", "forearm_link", f"{a2!r} 0 0", "0 0 0"),
        ("wrist_1_joint", "forearm_link", "wrist_1_link", f"{a3!r} 0 {d4!r}", "0 0 0"),
        ("wrist_2_joint", "wrist_1_link", "wrist_2_link", f"0 {-d5!r} 0", f"{half} 0 0"),
        ("wrist_3_joint", "wrist_2_link", "wrist_3_link", f"0 {d6!r} 0", f"{half} {pi} {pi}"),
    )
    fixed = (
        ("base_link-base_link_inertia", "base_link", "base_link_inertia", "0 0 0", f"0 0 {pi}"),
        ("wrist_3-flange", "wrist_3_link", "flange", "0 0 0", f"0 {-math.pi / 2!r} {-math.pi / 2!r}"),
        ("flange-tool0", "flange", "tool0", "0 0 0", f"{half} 0 {half}"),
        ("base_link-base_fixed_joint", "base_link", "base", "0 0 0", f"0 0 {pi}"),
    )
    links = ["base_link", "base_link_inertia", *(j[2] for j in joints), "flange", "tool0", "base"]
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">']
    out += [f'  <link name="{link}"/>' for link in links]
    for jname, parent, child, xyz, rpy in joints:
        out.append(f'  <joint name="{jname}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
                   f'<limit lower="{-2 * math.pi!r}" upper="{2 * math.pi!r}" effort="150" velocity="3.14"/></joint>')
    for jname, parent, child, xyz, rpy in fixed:
        out.append(f'  <joint name="{jname}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/></joint>')
    return "\n".join(out + ["</robot>\n"])
