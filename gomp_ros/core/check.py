"""Independent check of a trajectory before it is returned.

It does not trust the optimizer's data model: it interpolates the waypoints the way
``joint_trajectory_controller`` does (cubic Hermite through positions and velocities), checks limits on
that curve, checks clearance of the sampled curve against the raw (un-smoothed) height map and the exact
boxes, and the end points against their pose sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.obstacle_kernels import least_box_distance, lowest_gap
from gomp_ros.core.obstacles import CAP_SLIDE
from gomp_ros.core.posesets import PoseSet
from gomp_ros.core.results import CheckReport, Trajectory
from gomp_ros.core.robot import RobotModel

LIMIT_TOL = 1e-6  # relative
POS_TOL = 5e-4  # m, end point to its pose set
ANGLE_TOL = np.deg2rad(0.1)  # rad
SUBSTEPS = 4  # samples per segment for clearance
HEIGHT_TOL = 0.003  # m below the raw height map (its noise); boxes are exact
CHECK_DILATE = 0.0  # m, the check takes the raw max-pooled cells (the planner's envelope is wider)


@dataclass(frozen=True)
class CheckModel:
    """What a trajectory is checked against.

    height: raw height map with the picked object removed (no clearance, no smoothing).
    cleared: (ny, nx) cells of the picked object; caps (P,) lowest height there per point.
    points: the collision points, as for the planner.
    slides: (P,) bool, the held object's points: they may also slide on what it stands on, cells at most
    CAP_SLIDE above their cap.
    """

    model: RobotModel
    height: HeightMap
    cleared: np.ndarray
    caps: np.ndarray
    boxes: np.ndarray
    points: tuple[tuple[str, tuple[float, float, float]], ...]
    start: PoseSet
    goal: PoseSet
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    slides: np.ndarray | None = None


def hermite(traj: Trajectory, s: np.ndarray, which: str = "qva") -> tuple[np.ndarray, ...]:
    """Cubic Hermite interpolation at fractions s (k,) of every segment.

    Returns q (H, k, n), v (H, k, n), a (H, k, n), or those of them that ``which`` names, in that order.
    """
    dt = traj.t_step
    q0, q1 = traj.q[:-1, None], traj.q[1:, None]
    v0, v1 = traj.v[:-1, None] * dt, traj.v[1:, None] * dt
    s = s[None, :, None]
    out = []
    if "q" in which:
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        out.append(h00 * q0 + h10 * v0 + h01 * q1 + h11 * v1)
    if "v" in which:
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        out.append((d00 * q0 + d10 * v0 + d01 * q1 + d11 * v1) / dt)
    if "a" in which:
        a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        out.append((a00 * q0 + a10 * v0 + a01 * q1 + a11 * v1) / dt**2)
    return tuple(out)


def _limit_failures(traj: Trajectory, cm: CheckModel, failures: list[str]) -> tuple[float, float]:
    if not (np.isfinite(traj.q).all() and np.isfinite(traj.v).all()):
        failures.append("non-finite waypoint")
        return np.inf, np.inf
    if np.any(traj.v[0] != 0.0) or np.any(traj.v[-1] != 0.0):
        failures.append("start or end velocity is not exactly zero")
    # acceleration of a cubic is linear: its extremes are at the segment ends
    (a,) = hermite(traj, np.array([0.0, 1.0]), "a")
    # velocity is quadratic: ends plus the vertex, sampled densely enough to catch it
    q, v = hermite(traj, np.linspace(0.0, 1.0, 9), "qv")
    vr = float(np.max(np.abs(v) / cm.v_max))
    ar = float(np.max(np.abs(a) / cm.a_max))
    if vr > 1 + LIMIT_TOL:
        failures.append(f"velocity {vr:.4f}x the limit as interpolated")
    if ar > 1 + LIMIT_TOL:
        failures.append(f"acceleration {ar:.4f}x the limit as interpolated")
    if np.any(q < cm.q_min - 1e-9) or np.any(q > cm.q_max + 1e-9):
        failures.append("joint position limit exceeded")
    return vr, ar


def _clearance(traj: Trajectory, cm: CheckModel, failures: list[str]) -> float:
    (q,) = hermite(traj, np.arange(SUBSTEPS) / SUBSTEPS, "q")
    qs = np.concatenate([q.reshape(-1, q.shape[-1]), traj.q[-1:]])
    pos = cm.model.point_positions(qs, cm.points)
    hm = cm.height
    slides = cm.slides if cm.slides is not None else np.zeros(len(cm.caps), dtype=bool)
    # each point over the raw map's cell nearest it (``obstacle_kernels.lowest_gap``)
    worst, s, p = lowest_gap(pos, np.ascontiguousarray(hm.z, dtype=float), float(hm.origin[0]),
                             float(hm.origin[1]), float(hm.cell), np.ascontiguousarray(cm.cleared, dtype=np.bool_),
                             np.ascontiguousarray(cm.caps, dtype=float), np.ascontiguousarray(slides, dtype=np.bool_),
                             CAP_SLIDE, FLOOR_Z)
    if worst < -HEIGHT_TOL:
        failures.append(f"point {cm.points[p][0]}{tuple(cm.points[p][1])} {-worst * 1000:.1f} mm below "
                        f"the height map at t={s / SUBSTEPS * traj.t_step:.3f} s")
    if len(cm.boxes):
        sd = least_box_distance(np.ascontiguousarray(pos.reshape(-1, 3)),
                                np.asarray(cm.boxes, dtype=float).reshape(-1, 6))
        if sd <= 0.0:
            failures.append(f"inside a static box by {-sd * 1000:.1f} mm")
        worst = min(worst, sd)
    return worst


def check_trajectory(traj: Trajectory, cm: CheckModel) -> CheckReport:
    """Check limits (as interpolated), clearance and end pose sets; never raises for a bad trajectory."""
    failures: list[str] = []
    if traj.q.shape != traj.v.shape or traj.q.shape[0] < 2 or traj.q.shape[1] != len(cm.v_max):
        return CheckReport(ok=False, failures=("malformed trajectory",))
    vr, ar = _limit_failures(traj, cm, failures)
    if failures and "non-finite waypoint" in failures:
        return CheckReport(ok=False, failures=tuple(failures))
    clearance = _clearance(traj, cm, failures)
    sp_, sa, _ = cm.start.errors(cm.model.fk(traj.q[0]))
    gp, ga, _ = cm.goal.errors(cm.model.fk(traj.q[-1]))
    if sp_ > POS_TOL or sa > ANGLE_TOL:
        failures.append(f"start {sp_ * 1000:.2f} mm / {np.rad2deg(sa):.2f} deg from the grasp set")
    if gp > POS_TOL or ga > ANGLE_TOL:
        failures.append(f"end {gp * 1000:.2f} mm / {np.rad2deg(ga):.2f} deg from the place set")
    return CheckReport(ok=not failures, failures=tuple(failures), max_velocity_ratio=vr,
                       max_acceleration_ratio=ar, min_clearance=clearance, start_position_error=sp_,
                       start_angle_error=sa, goal_position_error=gp, goal_angle_error=ga)
