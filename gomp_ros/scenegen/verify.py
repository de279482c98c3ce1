"""Check a planned trajectory against a generated scene's ground truth (for tests and the benchmark).

Independent of the planner's own model: the true solids instead of the depth image, the picked object's
real size, and the tolerances of an acceptance check: limits as the controller interpolates within 2%
(velocity) and 10% (acceleration), clear of the true geometry within 5 mm, start and end within 2 mm and
2 degrees of their pose sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gomp_ros.geometry import pose_to_matrix, rot_x, rot_z
from gomp_ros.robot import RobotModel

from .model import SceneTruth

VEL_TOL = 1.02
ACC_TOL = 1.10
CLEAR_TOL = 0.005  # m
POS_TOL = 0.002  # m
ANGLE_TOL = np.deg2rad(2.0)
SAMPLES = 8  # per segment


@dataclass(frozen=True)
class TruthReport:
    ok: bool
    failures: tuple[str, ...] = ()
    velocity_ratio: float = 0.0
    acceleration_ratio: float = 0.0
    min_clearance: float = np.inf
    start_error: tuple[float, float] = (0.0, 0.0)
    goal_error: tuple[float, float] = (0.0, 0.0)
    extra: dict[str, float] = field(default_factory=dict)


def _hermite(q: np.ndarray, v: np.ndarray, dt: float, s: np.ndarray) -> tuple[np.ndarray, ...]:
    q0, q1, v0, v1 = q[:-1, None], q[1:, None], v[:-1, None] * dt, v[1:, None] * dt
    s = s[None, :, None]
    pos = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * v0 + (-2 * s**3 + 3 * s**2) * q1 \
        + (s**3 - s**2) * v1
    vel = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * q1
           + (3 * s**2 - 2 * s) * v1) / dt
    acc = ((12 * s - 6) * q0 + (6 * s - 4) * v0 + (-12 * s + 6) * q1 + (6 * s - 2) * v1) / dt**2
    return pos, vel, acc


def _set_error(tcp: np.ndarray, target: np.ndarray, axis: int, limit: float) -> tuple[float, float]:
    """Distance of a TCP pose to {target rotated about its own axis by |a| <= limit}: (m, rad)."""
    rot = (rot_x, None, rot_z)[axis]
    angles = np.linspace(-limit, limit, max(3, int(np.ceil(2 * limit / 0.002)) + 1)) if limit > 0 else [0.0]
    best = np.inf
    for a in angles:
        rel = (target[:3, :3] @ rot(a)).T @ tcp[:3, :3]
        best = min(best, float(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))))
    return float(np.linalg.norm(tcp[:3, 3] - target[:3, 3])), best


def verify(truth: SceneTruth, candidate: int, q: np.ndarray, v: np.ndarray, t_step: float, model: RobotModel,
           v_max: np.ndarray, a_max: np.ndarray, grasp_limit: float, place_limit: float,
           gripper_half_width: float = 0.045, finger_length: float = 0.05) -> TruthReport:
    """Check waypoints q, v (H+1, n) of the trajectory planned for ``candidate`` against the truth."""
    failures: list[str] = []
    pos, vel, acc = _hermite(q, v, t_step, np.arange(SAMPLES + 1) / SAMPLES)
    vr = float(np.max(np.abs(vel) / v_max))
    ar = float(np.max(np.abs(acc) / a_max))
    if vr > VEL_TOL:
        failures.append(f"velocity {vr:.3f}x the limit")
    if ar > ACC_TOL:
        failures.append(f"acceleration {ar:.3f}x the limit")
    if np.any(v[-1] != 0.0):
        failures.append("final velocity not zero")
    qs = pos.reshape(-1, q.shape[1])
    cand = truth.candidates[candidate]
    tcp0 = model.fk(q[0])
    down = tcp0[:3, :3].T @ np.array([0.0, 0.0, -cand.hang])
    w, fl = gripper_half_width, finger_length
    points = [("tcp", (0.0, 0.0, 0.0)), ("tcp", (w, 0.0, 0.0)), ("tcp", (-w, 0.0, 0.0)), ("tcp", (w, 0.0, -fl)),
              ("tcp", (-w, 0.0, -fl)), ("tool0", (0.0, 0.0, 0.0)), ("tcp", tuple(down))]
    p = model.point_positions(qs, points)
    ground = truth.true_height_excluding(p[..., 0], p[..., 1], cand.object_index)
    gap = p[..., 2] - ground
    clearance = float(gap.min())
    if clearance < -CLEAR_TOL:
        k = np.unravel_index(np.argmin(gap), gap.shape)
        failures.append(f"{points[k[1]]} {-clearance * 1000:.1f} mm into the true geometry at sample {k[0]}")
    grasp = cand.matrix()
    place = pose_to_matrix(truth.place_pose)
    se = _set_error(tcp0, grasp, 0, grasp_limit)
    ge = _set_error(model.fk(q[-1]), place, 2, place_limit)
    if se[0] > POS_TOL or se[1] > ANGLE_TOL:
        failures.append(f"start {se[0] * 1000:.2f} mm / {np.rad2deg(se[1]):.2f} deg from the grasp set")
    if ge[0] > POS_TOL or ge[1] > ANGLE_TOL:
        failures.append(f"end {ge[0] * 1000:.2f} mm / {np.rad2deg(ge[1]):.2f} deg from the place set")
    return TruthReport(not failures, tuple(failures), vr, ar, clearance, se, ge)
