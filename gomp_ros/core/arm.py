"""The robot's spheres on its kinematic chain: the SQP's rows for the arm and the gripper's body, and how far a
configuration puts them into the obstacles (``arm_kernels.arm_rows``).

One row per coarse ball and waypoint (``collision.SphereModel``): a ball clear of the height map and the boxes
by more than NEAR (its cheap bounds say so) gives its own row; a ball nearer than that gives the row of its
worst fine sphere, each evaluated exactly against the height map's cells taken as columns (over a column it
must rise; beside one, below its top, move off it: ``arm_kernels._column_depth``) and against the boxes. Every
sphere keeps the obstacle model's ``sphere_clearance``; the table (z = 0) is the floor under the map and
everywhere off it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from gomp_ros.core.arm_kernels import arm_rows
from gomp_ros.core.collision import SphereModel
from gomp_ros.core.heightmap import FLOOR_Z
from gomp_ros.core.obstacles import ObstacleModel
from gomp_ros.core.robot import RobotModel

NEAR = 0.015  # m: a ball farther than this from every obstacle (by its bounds) needs no look at its fine spheres
FLAT = 0.01  # m: cells no higher than this above the floor under a ball are taken as flat at their highest
_NO_BOXES = np.zeros((0, 6))


@dataclass(frozen=True, eq=False)
class ArmRows:
    """The arm's rows at waypoints q (M, n): coef (M, B, n) (None without Jacobians), lower (M, B) m (the
    worst sphere of each ball inside the obstacles, clearance included; <= 0 clear), centres (M, B, 3) m of
    the coarse balls, which (M, B) the fine sphere that made each row (-1: the ball itself)."""

    coef: np.ndarray | None
    lower: np.ndarray
    centres: np.ndarray
    which: np.ndarray


def _hull_corners(spheres: SphereModel) -> tuple[np.ndarray, np.ndarray]:
    """(B + 1,) starts and the indices of each ball's fine spheres whose centres are corners of their convex
    hull, ascending: the lowest sphere of a ball in any pose is among them (all of them where the hull is
    degenerate)."""
    starts, corners = [0], []
    for b in range(spheres.n_balls):
        lo, hi = spheres.fine_start[spheres.group_start[b]], spheres.fine_start[spheres.group_start[b + 1]]
        idx = np.arange(lo, hi)
        if hi - lo > 4:
            try:
                idx = lo + np.sort(ConvexHull(spheres.fine[lo:hi]).vertices)
            except QhullError:
                pass  # flat or too few: every sphere
        corners.append(idx)
        starts.append(starts[-1] + len(idx))
    return np.asarray(starts, dtype=np.int64), np.ascontiguousarray(np.concatenate(corners), dtype=np.int64)


class ArmModel:
    """A ``SphereModel`` fixed to a ``RobotModel``'s chain (the model's joint order)."""

    def __init__(self, model: RobotModel, spheres: SphereModel) -> None:
        self.spheres = spheres
        self.n = model.n_joints
        self.chain = model.chain_arrays()
        self.ball_joint, self.ball_pt = model.joint_points(spheres.frames, spheres.centres)
        _, self.group_pt = model.joint_points([spheres.frames[b] for b in spheres.group_owner()],
                                              spheres.group_centres)
        _, self.fine_pt = model.joint_points([spheres.frames[b] for b in spheres.fine_owner()], spheres.fine)
        self.radii = np.ascontiguousarray(spheres.radii, dtype=float)
        self.group_r = np.ascontiguousarray(spheres.group_radii, dtype=float)
        self.group_start = np.ascontiguousarray(spheres.group_start, dtype=np.int64)
        self.fine_start = np.ascontiguousarray(spheres.fine_start, dtype=np.int64)
        self.hull_start, self.hull = _hull_corners(spheres)

    def fine_reach(self, clearance: float) -> float:
        """m, the fine spheres' radius with ``clearance``: the reach of the obstacle model's sphere field."""
        return self.spheres.delta + clearance

    @property
    def n_balls(self) -> int:
        return self.spheres.n_balls

    @property
    def labels(self) -> tuple[str, ...]:
        return self.spheres.labels

    def rows(self, q: np.ndarray, obstacles: ObstacleModel, jacobians: bool = True) -> ArmRows:
        """The rows at waypoints q (M, n) against ``obstacles`` (its ground map, block tops, boxes, clearance)."""
        q = np.ascontiguousarray(q, dtype=float).reshape(-1, self.n)
        m, b = len(q), self.n_balls
        clearance = obstacles.sphere_clearance
        ground, tops, block, field_own, field_shared = obstacles.ground_map(self.fine_reach(clearance))
        lower = np.empty((m, b))
        centres = np.empty((m, b, 3))
        which = np.empty((m, b), dtype=np.int64)
        coef = np.empty((m, b, self.n)) if jacobians else np.empty((0, 0, self.n))
        boxes = np.ascontiguousarray(obstacles.boxes, dtype=float) if len(obstacles.boxes) else _NO_BOXES
        col, parent, coeffs, axis, support, user_to_chain = self.chain
        arm_rows(q, col, parent, coeffs, axis, support, user_to_chain, self.ball_joint, self.ball_pt, self.radii,
                 self.group_start, self.group_pt, self.group_r, self.fine_start, self.fine_pt, self.hull_start,
                 self.hull, float(self.spheres.delta), ground, float(obstacles.origin[0]),
                 float(obstacles.origin[1]), float(obstacles.cell), tops, block, field_own, field_shared,
                 obstacles.sphere_shared is not None, int(obstacles.window[0]), int(obstacles.window[1]), boxes,
                 float(clearance), FLOOR_Z, NEAR, FLAT, jacobians, coef, lower, centres, which)
        return ArmRows(coef if jacobians else None, lower, centres, which)

    def depth(self, q: np.ndarray, obstacles: ObstacleModel) -> np.ndarray:
        """(M,) how far (m) the worst sphere at each configuration q (M, n) is inside the obstacles with its
        clearance; <= 0 clear."""
        return self.rows(q, obstacles, jacobians=False).lower.max(axis=1)

    def worst(self, q: np.ndarray, obstacles: ObstacleModel) -> tuple[float, str]:
        """The deepest sphere over configurations q (M, n): how far (m) inside, and what it belongs to."""
        lower = self.rows(q, obstacles, jacobians=False).lower
        k = np.unravel_index(int(np.argmax(lower)), lower.shape)
        return float(lower[k]), self.labels[k[1]]
