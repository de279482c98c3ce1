"""Analytic inverse kinematics for Universal Robots arms (classic DH model), and branch selection.

The closed form (Hawkins, "Analytic Inverse Kinematics for the Universal Robots UR-5/UR-10 Arms") works in
UR's DH frames. ``URKinematics.from_model`` relates them to a ``RobotModel`` by matching its ``tool0``: for
example-robot-data's UR3/UR5/UR10 URDFs the DH base is UR's controller frame ``base`` (base_link turned by
π about z), the DH flange is ``tool0`` and the joint angles are the same (no offsets); the URDF's rounded
π/2 (1.57079632679) leaves ~1e-11 between the two models. A URDF that does not fit is refused.

All joint vectors here are in the model's ``joint_names`` order, in rad.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gomp_ros.core.geometry import FloatArray, invert_transform, rot_z
from gomp_ros.core.params import UR_JOINTS
from gomp_ros.core.robot import RobotModel

TWO_PI = 2.0 * math.pi
#: |sin q5| below this is a wrist singularity: q6 is free and set to the reference value (the pose error
#: this costs, < 1e-10 · d6, stays far below ``IK_TOLERANCE``).
WRIST_SINGULAR_EPS = 1e-10
#: How far a cosine may leave [-1, 1] from round-off before the branch counts as out of reach.
COS_TOLERANCE = 1e-9
#: Branches whose forward kinematics misses the target by more than this (m, and rotation-matrix entries)
#: are dropped, so a returned branch is always a true solution.
IK_TOLERANCE = 1e-9
#: Slack (rad) when testing joint limits; a value this close outside is clipped onto the limit.
LIMIT_TOLERANCE = 1e-9
_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class URParams:
    """Classic UR DH lengths in m (``a1 = a4 = a5 = a6 = 0``, ``d2 = d3 = 0``). Defaults: UR5 (CB3)."""

    d1: float = 0.089159
    a2: float = -0.425
    a3: float = -0.39225
    d4: float = 0.10915
    d5: float = 0.09465
    d6: float = 0.0823

    def a(self) -> tuple[float, ...]:
        """DH a_i (6,) m."""
        return (0.0, self.a2, self.a3, 0.0, 0.0, 0.0)

    def d(self) -> tuple[float, ...]:
        """DH d_i (6,) m."""
        return (self.d1, 0.0, 0.0, self.d4, self.d5, self.d6)


UR5 = URParams()
UR3 = URParams(d1=0.1519, a2=-0.24365, a3=-0.21325, d4=0.11235, d5=0.08535, d6=0.0819)
UR10 = URParams(d1=0.1273, a2=-0.612, a3=-0.5723, d4=0.163941, d5=0.1157, d6=0.0922)


def dh_fk_link(params: URParams, i: int, theta: float) -> FloatArray:
    """DH link transform A_i (4, 4) of joint i (0-based) at angle theta rad."""
    c, s = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(_ALPHA[i]), math.sin(_ALPHA[i])
    a, d = params.a()[i], params.d()[i]
    return np.array(
        [[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


@functools.cache
def _link_coeffs(params: URParams) -> tuple[FloatArray, FloatArray]:
    """Coefficients (6, 3, 16) of A_i(θ) and of A_i(θ)^-1, flattened: both are [1, cos θ, sin θ] @ C[i].

    Both matrices are affine in (cos θ, sin θ) (the inverse's translation -R^T p = (-a, -d sin α, -d cos α)
    does not depend on θ), so three samples θ = 0, π/2, π give the coefficients exactly.
    """
    fwd, inv = np.empty((6, 3, 16)), np.empty((6, 3, 16))
    for i in range(6):
        for out, inverse in ((fwd, False), (inv, True)):
            at0, at90, at180 = (_sample_link(params, i, t, inverse) for t in (0.0, math.pi / 2, math.pi))
            const = 0.5 * (at0 + at180)
            out[i] = const, 0.5 * (at0 - at180), at90 - const
    return fwd, inv


def _sample_link(params: URParams, i: int, theta: float, inverse: bool) -> FloatArray:
    """A_i(θ) or its inverse, flattened (16,)."""
    link = dh_fk_link(params, i, theta)
    return (invert_transform(link) if inverse else link).ravel()


def dh_fk(params: URParams, q: ArrayLike) -> FloatArray:
    """DH flange pose in the DH base at q (K, 6) rad in UR order (shoulder_pan … wrist_3); (K, 4, 4)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    coef = np.stack([np.ones_like(q), np.cos(q), np.sin(q)], axis=-1).transpose(1, 0, 2)  # (6, K, 3)
    links = (coef @ _link_coeffs(params)[0]).reshape(6, -1, 4, 4)
    out = links[0]
    for i in range(1, 6):
        out = out @ links[i]
    return out


def dh_ik(params: URParams, t06: ArrayLike, q6_ref: float = 0.0) -> FloatArray:
    """All analytic IK branches (K, 6) rad, K <= 8, UR order, wrapped to [-π, π), for the DH flange pose
    t06 (4, 4) in the DH base. K = 0 when the pose is out of reach. At a wrist singularity (sin q5 ≈ 0) q6
    is set to q6_ref (rad). Every branch is checked by forward kinematics (``IK_TOLERANCE``)."""
    q, ok = dh_ik_many(params, np.asarray(t06, dtype=float)[None], q6_ref)
    return q[0, ok[0]]


def dh_ik_many(params: URParams, t06: ArrayLike, q6_ref: float = 0.0) -> tuple[FloatArray, np.ndarray]:
    """``dh_ik`` for M poses t06 (M, 4, 4) at once: q (M, 8, 6) rad and ok (M, 8) bool; pose m's branches
    are q[m, ok[m]], in the order shoulder, then wrist, then elbow choice. Rows not ok mean nothing.

    Per pose (compiled: ``kernels.ur_ik``): the wrist centre p05 = p06 - d6 z6 must lie outside the
    cylinder of radius d4 about the base axis, which gives q1's two roots; |sin q5| comes from the data
    (z1 in frame 6 is (s5 c6, -s5 s6, c5)) and q5 from atan2(|s5|, c5), exactly 0 or pi at a singular wrist
    (acos alone is ill-conditioned there), where q6 is q6_ref; q2-q4 from the planar 2-link problem in
    frame 1 -> 4. A branch whose cosine leaves [-1, 1] by more than ``COS_TOLERANCE`` is out of reach; the
    second root of an angle that is exactly 0 or pi is the first one again and is dropped; every branch is
    checked by forward kinematics (``IK_TOLERANCE``).
    """
    from gomp_ros.core.kernels import ur_ik  # here: importing ik needs no numba until an IK is solved

    t = np.ascontiguousarray(np.asarray(t06, dtype=float).reshape(-1, 4, 4))
    fwd, inv = _link_coeffs(params)
    q = np.empty((len(t), 8, 6))
    ok = np.empty((len(t), 8), dtype=bool)
    ur_ik(t, params.d4, params.d6, params.a2, params.a3, fwd, inv, float(q6_ref), WRIST_SINGULAR_EPS,
          COS_TOLERANCE, IK_TOLERANCE, q, ok)
    return q, ok


def expand_within_limits(
    q: ArrayLike, q_min: ArrayLike, q_max: ArrayLike
) -> tuple[FloatArray, np.ndarray]:
    """Every 2π-equivalent of each row of q (K, n) rad within [q_min, q_max] (n,) rad.

    Returns the rows (K', n) rad and, for each, the index (K',) of the row of q it came from. A value within
    ``LIMIT_TOLERANCE`` outside a limit is clipped onto it; a row with a joint that has no equivalent within
    its limits yields nothing.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lo, hi = np.asarray(q_min, dtype=float), np.asarray(q_max, dtype=float)
    k_lo = np.ceil((lo - LIMIT_TOLERANCE - q) / TWO_PI).astype(np.int64)
    n_k = np.maximum(np.floor((hi + LIMIT_TOLERANCE - q) / TWO_PI).astype(np.int64) - k_lo + 1, 0)
    totals = n_k.prod(axis=1)  # size of each row's Cartesian product of choices
    origin = np.repeat(np.arange(len(q)), totals)
    rest = np.arange(len(origin)) - np.repeat(np.cumsum(totals) - totals, totals)
    radix = n_k[origin]
    digits = np.empty_like(radix)
    for j in range(q.shape[1]):  # mixed-radix digits of each row's index within its product
        digits[:, j] = rest % radix[:, j]
        rest //= radix[:, j]
    rows = np.minimum(np.maximum(q[origin] + TWO_PI * (k_lo[origin] + digits), lo), hi)
    return rows, origin


@dataclass(frozen=True, eq=False)
class URKinematics:
    """Analytic IK of a UR arm in a ``RobotModel``'s frames and joint order.

    tool0(q) = rot_z(base_yaw) · dh_fk(q) · flange, with q in UR order; ``to_model`` (6,) gives, for each
    model joint, its index in UR order. Build it with ``from_model``.
    """

    params: URParams
    base_yaw: float
    flange: FloatArray
    to_model: tuple[int, ...]
    q_min: FloatArray
    q_max: FloatArray

    @classmethod
    def from_model(
        cls, model: RobotModel, params: URParams = UR5, ur_joint_names: Sequence[str] = UR_JOINTS
    ) -> URKinematics:
        """Match the DH model to ``model.tool0``: try base yaws π, 0, ±π/2 (DH base in base_link), take the
        flange offset from q = 0 and keep the yaw that reproduces tool0 at random q to 1e-9 m/entry.

        Raises ValueError when the model's joints are not ``ur_joint_names`` or no yaw fits (wrong params).
        """
        if sorted(model.joint_names) != sorted(ur_joint_names):
            names = ", ".join(ur_joint_names)
            raise ValueError(f"model joints {model.joint_names} are not the UR joints ({names})")
        to_model = tuple(list(ur_joint_names).index(name) for name in model.joint_names)
        rng = np.random.default_rng(0)
        q_test = rng.uniform(-math.pi, math.pi, (8, 6))
        expected = np.array([model.tool0(q[list(to_model)]) for q in q_test])
        for yaw in (math.pi, 0.0, math.pi / 2, -math.pi / 2):
            base = np.eye(4)
            base[:3, :3] = rot_z(yaw)
            flange = invert_transform(base @ dh_fk(params, np.zeros(6))[0]) @ model.tool0(np.zeros(6))
            if np.abs(base @ dh_fk(params, q_test) @ flange - expected).max() < 1e-9:
                return cls(params, yaw, flange, to_model, model.q_min, model.q_max)
        raise ValueError(f"{model.urdf_path.name} does not match the DH parameters {params}")

    @property
    def wrist_3_column(self) -> int:
        """Column of wrist_3 (the last UR joint) in the model's q."""
        return self.to_model.index(5)

    def elbow_up(self, q: ArrayLike) -> np.ndarray:
        """(K,) bool: the elbow is above the shoulder at q (K, 6) rad (model order).

        The DH frame 1's y axis is base z, so the elbow's height above the shoulder is a2·sin(q2).
        """
        q2 = np.atleast_2d(np.asarray(q, dtype=float))[:, self.to_model.index(1)]
        return self.params.a2 * np.sin(q2) > 0.0

    def _base(self) -> FloatArray:
        base = np.eye(4)
        base[:3, :3] = rot_z(self.base_yaw)
        return base

    @functools.cached_property
    def _to_dh(self) -> tuple[FloatArray, FloatArray]:
        """(base^-1, flange^-1): a tool0 pose in base_link to the DH flange pose in the DH base."""
        return invert_transform(self._base()), invert_transform(self.flange)

    def fk(self, q: ArrayLike) -> FloatArray:
        """tool0 pose (4, 4) in base_link at q (6,) rad (model order), from the DH model."""
        q_ur = np.asarray(q, dtype=float)[np.argsort(self.to_model)]
        return self._base() @ dh_fk(self.params, q_ur)[0] @ self.flange

    def ik_branches(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> FloatArray:
        """The analytic branches (K, 6) rad, K <= 8, model order, wrapped to [-π, π), limits not applied,
        for a tool0 pose t_tool0 (4, 4) in base_link. q6_ref: wrist_3 value (rad) at a wrist singularity."""
        q, ok = self.ik_branches_many(np.asarray(t_tool0, dtype=float)[None], q6_ref)
        return q[0, ok[0]]

    def ik_branches_many(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> tuple[FloatArray, np.ndarray]:
        """``ik_branches`` for M tool0 poses (M, 4, 4) at once: q (M, 8, 6) rad (model order) and ok (M, 8)
        bool, pose m's branches being q[m, ok[m]] (``dh_ik_many``)."""
        inv_base, inv_flange = self._to_dh
        q, ok = dh_ik_many(self.params, inv_base @ np.asarray(t_tool0, dtype=float) @ inv_flange, q6_ref)
        return q[..., list(self.to_model)], ok

    def ik_all(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> FloatArray:
        """All solutions (K, 6) rad (model order) for a tool0 pose (4, 4) in base_link: each analytic branch
        and each of its joints' ±2π shifts that stay within [q_min, q_max]; K may exceed 8."""
        return expand_within_limits(self.ik_branches(t_tool0, q6_ref), self.q_min, self.q_max)[0]


_KINEMATICS: weakref.WeakKeyDictionary[RobotModel, dict[URParams, URKinematics]] = weakref.WeakKeyDictionary()


def kinematics_for(model: RobotModel, params: URParams = UR5) -> URKinematics:
    """The ``URKinematics`` of a model, built once per (model, params) and cached."""
    per_model = _KINEMATICS.setdefault(model, {})
    if params not in per_model:
        per_model[params] = URKinematics.from_model(model, params)
    return per_model[params]


def ik_all(t_tool0: ArrayLike, model: RobotModel, params: URParams = UR5, q6_ref: float = 0.0) -> FloatArray:
    """All IK solutions (K, 6) rad within the model's joint limits for a tool0 pose (4, 4) in base_link."""
    return kinematics_for(model, params).ik_all(t_tool0, q6_ref)


# --- choosing a branch ---------------------------------------------------------------------------------
#: Frames whose origins ``links_above_table`` keeps above the table.
ARM_FRAMES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
              "wrist_3_link", "tool0")


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of ``solve_ik``.

    ok: a valid solution exists. q: (6,) rad, the preferred one (``branches[0]``), None when not ok.
    branches: (K, 6) rad, every valid candidate (within limits, accepted by the checker), best first.
    message: why not, in words, when not ok; a short summary otherwise.
    """

    ok: bool
    q: FloatArray | None
    branches: FloatArray
    message: str


def links_above_table(model: RobotModel, q: ArrayLike, z_min: float = 0.0) -> bool:
    """True when the origins of ``ARM_FRAMES`` (shoulder, elbow, wrists, tool0) are above z_min (m) in
    base_link at q (6,) rad. Depends only on the pose, so it is a valid ``solve_ik`` checker."""
    pos = model.point_positions(np.asarray(q, dtype=float)[None], [(f, (0.0, 0.0, 0.0)) for f in ARM_FRAMES])
    return bool(np.all(pos[0, :, 2] > z_min))


def solve_ik(
    t_tcp: ArrayLike,
    model: RobotModel,
    q_ref: ArrayLike | None = None,
    checker: Callable[[FloatArray], bool] | None = None,
    params: URParams = UR5,
    velocity_limits: ArrayLike | None = None,
) -> IKResult:
    """Every joint solution for a TCP pose, best first.

    t_tcp: (4, 4) TCP pose in base_link (converted to tool0 with ``model.tcp_offset``). q_ref: (6,) rad,
    e.g. the other end of the motion. checker: ``checker(q) -> bool`` on a branch wrapped to [-π, π); it is
    called once per analytic branch and its verdict holds for all that branch's 2π shifts, so it must depend
    only on the arm's pose (collisions, heights such as ``links_above_table``), not on the angles' 2π
    representation. velocity_limits: (6,) rad/s for the ranking (default: the URDF's).

    Candidates are the analytic branches and their ±2π shifts within the model's joint limits. Ranking,
    with q_ref: (a) the time to reach it at the velocity limits, max_j |q_j - q_ref_j| / v_j, the bound a
    time-optimal motion starts from; (b) on a tie (to 1 ns), elbow above the shoulder first; (c) the L2
    norm of the same scaled differences. Without q_ref: elbow above the shoulder first, then the L2
    distance to the middle of the joint ranges.
    """
    result, _ = _ranked(t_tcp, model, q_ref, checker, params, velocity_limits)
    return result


def solve_ik_near(
    t_tcp: ArrayLike,
    model: RobotModel,
    q_seed: ArrayLike,
    checker: Callable[[FloatArray], bool] | None = None,
    params: URParams = UR5,
    velocity_limits: ArrayLike | None = None,
) -> IKResult:
    """The branch nearest q_seed (6,) rad, each of its angles the 2π equivalent nearest the seed within the
    limits; ranked as ``solve_ik`` with q_ref = q_seed. ``branches`` holds each analytic branch once (its
    nearest variant, at most 8 rows), best first."""
    result, origin = _ranked(t_tcp, model, q_seed, checker, params, velocity_limits)
    if not result.ok:
        return result
    _, first = np.unique(origin, return_index=True)  # rows are ranked: a branch's first row is its nearest
    branches = result.branches[np.sort(first)]
    return IKResult(True, branches[0], branches, f"nearest of {len(branches)} branches")


def _ranked(
    t_tcp: ArrayLike,
    model: RobotModel,
    q_ref: ArrayLike | None,
    checker: Callable[[FloatArray], bool] | None,
    params: URParams,
    velocity_limits: ArrayLike | None,
) -> tuple[IKResult, np.ndarray]:
    """``solve_ik``'s result and, for each of its rows, the index of the analytic branch it came from."""
    kin = kinematics_for(model, params)
    ref = None if q_ref is None else np.asarray(q_ref, dtype=float).reshape(6)
    t_tool0 = _rigid(t_tcp) @ invert_transform(model.tcp_offset)
    base = kin.ik_branches(t_tool0, 0.0 if ref is None else float(ref[kin.wrist_3_column]))
    if len(base) == 0:
        return _failure("out of reach: no IK solution for this pose")
    cand, origin = expand_within_limits(base, kin.q_min, kin.q_max)
    if len(cand) == 0:
        return _failure(f"outside joint limits: all {len(base)} IK branches need joints beyond the limits")
    if checker is not None:
        in_limits = np.unique(origin)
        accepted = [i for i in in_limits if checker(base[i])]
        if not accepted:
            return _failure(f"rejected by checker: all {len(in_limits)} IK branches within joint limits")
        keep = np.isin(origin, accepted)
        cand, origin = cand[keep], origin[keep]
    vmax = model.urdf_velocity_limits if velocity_limits is None else np.asarray(velocity_limits, dtype=float)
    order = _ranking(kin, model, cand, ref, vmax)
    msg = f"{len(cand)} solutions from {len(np.unique(origin))} of {len(base)} IK branches"
    return IKResult(True, cand[order[0]], cand[order], msg), origin[order]


def _rigid(t: ArrayLike) -> FloatArray:
    """t as a (4, 4) float array; ValueError unless it is a finite rigid transform (to 1e-6)."""
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"target pose must have shape (4, 4), got {t.shape}")
    rot = t[:3, :3]
    rigid = np.abs(rot.T @ rot - np.eye(3)).max() < 1e-6 and np.linalg.det(rot) > 0
    if not (np.all(np.isfinite(t)) and rigid and np.allclose(t[3], [0.0, 0.0, 0.0, 1.0])):
        raise ValueError(f"target pose is not a finite rigid transform: {t.tolist()}")
    return t


def _failure(message: str) -> tuple[IKResult, np.ndarray]:
    return IKResult(False, None, np.empty((0, 6)), message), np.empty(0, dtype=np.int64)


def _ranking(
    kin: URKinematics, model: RobotModel, q: FloatArray, q_ref: FloatArray | None, velocity_limits: FloatArray
) -> np.ndarray:
    """Indices (K,) ordering candidates q (K, 6) rad best first, by the rule in ``solve_ik``."""
    down = ~kin.elbow_up(q)
    if q_ref is None:
        centre = 0.5 * (model.q_min + model.q_max)
        return np.lexsort((np.linalg.norm(q - centre, axis=1), down))
    scaled = np.abs(q - q_ref) / velocity_limits  # s at the velocity limits
    t_max = np.round(scaled.max(axis=1), 9)
    return np.lexsort((np.linalg.norm(scaled, axis=1), down, t_max))
