"""Small helpers shared by several test modules (no ROS imports)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from gomp_ros.config import PlannerConfig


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
