"""Small helpers shared by several test modules (no ROS imports)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from gomp_ros.core.config import PlannerConfig


def console_script(name: str) -> str:
    """The ``name`` console script of the interpreter running the tests (the repo venv), else from PATH."""
    exe = Path(sys.executable).parent / name
    if exe.is_file():
        return str(exe)
    found = shutil.which(name)
    assert found, f"{name} console script not found next to {sys.executable} nor on PATH"
    return found


def with_boxes(cfg: PlannerConfig, boxes: np.ndarray) -> PlannerConfig:
    """cfg with ``boxes`` (K, 6) added to its ``obstacles.boxes`` parameter."""
    values = dict(cfg.extra)
    values["obstacles.boxes"] = [float(b) for b in np.concatenate([cfg.boxes.ravel(), np.ravel(boxes)])]
    out = PlannerConfig.from_params(values)
    assert len(out.boxes) == len(cfg.boxes) + len(np.reshape(boxes, (-1, 6)))
    return out


# the contract's joint names (INTERFACE.md), restated here rather than taken from the code under test
UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint"]


def quintic_motion(q0: np.ndarray, q1: np.ndarray, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Rest-to-rest minimum-jerk samples q (H+1, n), v (H+1, n) from q0 to q1 in horizon * dt seconds."""
    tau = np.linspace(0.0, 1.0, horizon + 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / (horizon * dt)
    return q0 + np.outer(s, q1 - q0), np.outer(ds, q1 - q0)


def sample_surface(tris: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points uniform on the triangles (T, 3, 3): a triangle by area, uniform barycentric coordinates."""
    a = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    idx = rng.choice(len(tris), size=n, p=a / a.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tris[idx]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
