"""Other arms for tests and benchmarks: example-robot-data's UR3 and UR10, a UR5 calibrated as
``ur_calibration`` writes it (joint origins moved by millimetres and milliradians), and cells sized for each
arm's reach.

A calibration of our own making: each of the six arm joints' ``<origin>`` moved by up to ``mm`` in x, y, z and
``mrad`` in roll, pitch, yaw (seeded), as the factory calibration's deltas do; the links' meshes stay as
they are (calibration moves joints, not shapes).
"""

from __future__ import annotations

import dataclasses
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
    few objects); the bins' walls, the objects' heights and the place's too, but never higher than for the
    UR5 (the gripper is the same); the objects' footprints as they were."""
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
        camera_height=_scaled(spec.camera_height, max(s, 0.7)), n_objects=n)
