"""Start and goal pose sets: a TCP pose free to rotate about one of its own axes within a limit.

G = { (R_t Rot_a(theta), p_t) : |theta| <= limit }. At an iterate with TCP pose (R, p) the nearest member
R_s = R_t Rot_a(theta*) defines a rotated frame in which one row of the angular Jacobian is the free degree
of freedom (the paper's R0 J form): position and the two tilt components are equalities, the free angle is
an inequality ``-limit <= theta* + e_a + (R_s^T J_w)_a dq <= limit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gomp_ros.core.geometry import rot_x, rot_y, rot_z, rotation_log


def rot_axis(axis: int, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about coordinate axis 0 (x), 1 (y) or 2 (z)."""
    return (rot_x, rot_y, rot_z)[axis](angle)


@dataclass(frozen=True)
class PoseSet:
    """TCP poses R_t Rot_axis(theta), p_t with |theta| <= limit (rad); axis 0 = x (grasp), 2 = z (place)."""

    rotation: np.ndarray  # (3, 3)
    position: np.ndarray  # (3,) m
    axis: int
    limit: float

    @property
    def unlimited(self) -> bool:
        return self.limit >= math.pi - 1e-9

    def nearest_angle(self, r: np.ndarray) -> float:
        """The member angle (rad, clamped to the limit) closest to rotation r (3, 3)."""
        m = self.rotation.T @ r
        i, j = [(1, 2), (2, 0), (0, 1)][self.axis]
        theta = math.atan2(m[j, i] - m[i, j], m[i, i] + m[j, j])
        return float(min(max(theta, -self.limit), self.limit))

    def member(self, theta: float) -> np.ndarray:
        """(4, 4) the member pose at angle theta."""
        t = np.eye(4)
        t[:3, :3] = self.member_rotation(theta)
        t[:3, 3] = self.position
        return t

    def member_rotation(self, theta: float) -> np.ndarray:
        """(3, 3) the member's rotation at angle theta."""
        return self.rotation @ rot_axis(self.axis, theta)

    def errors(self, tcp: np.ndarray) -> tuple[float, float, float]:
        """Distance of TCP pose tcp (4, 4) to the set: position (m), angle (rad), free angle (rad)."""
        theta = self.nearest_angle(tcp[:3, :3])
        e = rotation_log(self.member_rotation(theta).T @ tcp[:3, :3])
        d = tcp[:3, 3] - self.position
        return math.sqrt(d.dot(d)), math.sqrt(e.dot(e)), theta  # (np.linalg.norm's arithmetic)

    def rows(self, tcp: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                               np.ndarray, float, float]:
        """Linearization at TCP pose tcp (4, 4) with Jacobian jac (6, n) (world-aligned, linear first).

        Returns (A_eq (5, n), b_eq (5,), a_free (n,), value_free, lower_free, upper_free) such that
        A_eq dq = b_eq and lower_free <= value_free + a_free dq <= upper_free.
        """
        theta = self.nearest_angle(tcp[:3, :3])
        rs = self.member_rotation(theta)
        e = rotation_log(rs.T @ tcp[:3, :3])
        jw = rs.T @ jac[3:6]
        tilt = [k for k in range(3) if k != self.axis]
        a_eq = np.vstack([jac[0:3], jw[tilt]])
        b_eq = np.concatenate([self.position - tcp[:3, 3], -e[tilt]])
        lim = 100.0 if self.unlimited else self.limit  # a never-active bound (PIQP warns on free rows)
        return a_eq, b_eq, jw[self.axis], theta + float(e[self.axis]), -lim, lim
