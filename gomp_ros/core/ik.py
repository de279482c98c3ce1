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

from gomp_ros.core.description import DescriptionError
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
#: How far (rad) axes that a UR arm has parallel or perpendicular may be from it in a description.
AXIS_TOLERANCE = 0.05
#: The largest difference (m, and rotation-matrix entries) between a description's chain and the DH model of
#: its nominal geometry that the analytic solution's refinement on the exact chain takes up (a calibration
#: moves joint frames by millimetres and milliradians); beyond it the chain is not a UR arm's.
CALIBRATION_LIMIT = 0.03
#: A refined branch reaches its target to this (m and rad) on the exact chain, or it is dropped.
REFINE_TOLERANCE = 1e-9
#: How far a seed's cosines may leave [-1, 1] (clamped; c5 is a distance over d6): the chain decides.
SEED_COS_TOLERANCE = 0.5
SEED_TOLERANCE = 1.0  # a seed's own forward kinematics need not reach the target: its refinement must
REFINE_ITERATIONS = 12
REFINE_DAMPING = 1e-9  # damped least squares: a step stays finite at a singular wrist
REFINE_MAX_STEP = math.pi  # rad, the most refinement may move a branch (near a singular wrist, q4 and q6 far)


def _feet(p: FloatArray, u: FloatArray, r: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The feet of the common perpendicular of the lines p + s u and r + t v (unit u, v, not parallel)."""
    w = p - r
    b, d, e = u @ v, u @ w, v @ w
    den = 1.0 - b * b
    s, t = (b * e - d) / den, (e - b * d) / den
    return p + s * u, r + t * v


def _angle(u: FloatArray, v: FloatArray) -> float:
    """rad between two unit directions, as lines (0 for parallel or anti-parallel)."""
    return math.acos(min(1.0, abs(float(u @ v))))


def ur_params_of(model: RobotModel, ur_joint_names: Sequence[str] = UR_JOINTS) -> URParams:
    """The DH lengths of a UR-like chain from its joint axes at q = 0 (base frame): d1 the second axis' height
    above the base along the first, a2 and a3 the distances between the three parallel axes, d4 the offset
    along them from the first common normal to the fourth axis' one with the fifth, d5 and d6 along the
    fifth and sixth axes, to the tool frame's origin for d6. A calibrated chain gives its nominal geometry to
    within its offsets. DescriptionError (``description``) saying what is wrong when the axes are not a UR
    arm's (first ⊥ second ∥ third ∥ fourth ⊥ fifth ⊥ sixth)."""
    order = [model.joint_names.index(name) for name in ur_joint_names]
    origins, axes = model.joint_lines(np.zeros(model.n_joints))
    p, z = origins[order], axes[order]
    rules = ((0, 1, "perpendicular"), (1, 2, "parallel"), (2, 3, "parallel"), (3, 4, "perpendicular"),
             (4, 5, "perpendicular"))
    for i, j, want in rules:
        off = _angle(z[i], z[j]) if want == "parallel" else abs(math.pi / 2 - _angle(z[i], z[j]))
        if off > AXIS_TOLERANCE:
            raise DescriptionError(
                f"not a UR arm's chain: the axes of {ur_joint_names[i]} and {ur_joint_names[j]} are "
                f"{math.degrees(off):.1f} deg from {want} at q = 0")
    f12_on1, f12_on2 = _feet(p[0], z[0], p[1], z[1])
    f45_on4, f45_on5 = _feet(p[3], z[3], p[4], z[4])
    f56_on5, f56_on6 = _feet(p[4], z[4], p[5], z[5])
    tool0 = model.tool0(np.zeros(model.n_joints))[:3, 3]

    def across(a: int, b: int) -> float:  # distance between two (nearly) parallel axes
        w = p[b] - p[a]
        return float(np.linalg.norm(w - (w @ z[a]) * z[a]))

    return URParams(d1=abs(float(f12_on1 @ z[0])), a2=-across(1, 2), a3=-across(2, 3),
                    d4=abs(float((f45_on4 - f12_on2) @ z[1])), d5=abs(float((f56_on5 - f45_on5) @ z[4])),
                    d6=abs(float((tool0 - f56_on6) @ z[5])))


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


def dh_ik_many(params: URParams, t06: ArrayLike, q6_ref: float = 0.0, seeds: bool = False
               ) -> tuple[FloatArray, np.ndarray]:
    """``dh_ik`` for M poses t06 (M, 4, 4) at once: q (M, 8, 6) rad and ok (M, 8) bool; pose m's branches
    are q[m, ok[m]], in the order shoulder, then wrist, then elbow choice. Rows not ok mean nothing.

    Per pose (compiled: ``ik_kernels.ur_ik``): the wrist centre p05 = p06 - d6 z6 must lie outside the
    cylinder of radius d4 about the base axis, which gives q1's two roots; |sin q5| comes from the data
    (z1 in frame 6 is (s5 c6, -s5 s6, c5)) and q5 from atan2(|s5|, c5), exactly 0 or pi at a singular wrist
    (acos alone is ill-conditioned there), where q6 is q6_ref; q2-q4 from the planar 2-link problem in
    frame 1 -> 4. A branch whose cosine leaves [-1, 1] by more than ``COS_TOLERANCE`` is out of reach; the
    second root of an angle that is exactly 0 or pi is the first one again and is dropped; every branch is
    checked by forward kinematics (``IK_TOLERANCE``). seeds: the branches are seeds for a refinement on a
    chain near this DH model (``SEED_COS_TOLERANCE``, ``CALIBRATION_LIMIT``): a pose just beyond the DH
    model's reach, which the chain may reach, still gives its (clamped) branches.
    """
    from gomp_ros.core.ik_kernels import ur_ik  # here: importing ik needs no numba until an IK is solved

    t = np.ascontiguousarray(np.asarray(t06, dtype=float).reshape(-1, 4, 4))
    fwd, inv = _link_coeffs(params)
    q = np.empty((len(t), 8, 6))
    ok = np.empty((len(t), 8), dtype=bool)
    ur_ik(t, params.d4, params.d6, params.a2, params.a3, fwd, inv, float(q6_ref), WRIST_SINGULAR_EPS,
          SEED_COS_TOLERANCE if seeds else COS_TOLERANCE, SEED_TOLERANCE if seeds else IK_TOLERANCE, q, ok)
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

    #: the exact chain, for the refinement when the DH model is not exact (a calibrated arm): its arrays
    #: (col, parent, coeffs, axis, ``RobotModel.chain_arrays``), tool0's chain joint and placement there;
    #: None when the DH model is exact
    chain: tuple | None = None

    @classmethod
    def from_model(
        cls, model: RobotModel, params: URParams | None = None, ur_joint_names: Sequence[str] = UR_JOINTS
    ) -> URKinematics:
        """Match the DH model to ``model.tool0``: try base yaws π, 0, ±π/2 (DH base in base_link), take the
        flange offset from q = 0 and keep the yaw that reproduces tool0 best at random q.

        params: the DH lengths; None: ``ur_params_of`` the model (its nominal geometry). With given params
        the fit must be exact (1e-9 m/entry). With derived ones a chain within ``CALIBRATION_LIMIT`` of its
        DH model (a calibrated arm) is solved analytically on the DH model, then refined on the exact chain.
        Raises ValueError when the model's joints are not ``ur_joint_names`` or no yaw fits.
        """
        if sorted(model.joint_names) != sorted(ur_joint_names):
            names = ", ".join(ur_joint_names)
            raise ValueError(f"model joints {model.joint_names} are not the UR joints ({names})")
        derived = params is None
        if params is None:
            params = ur_params_of(model, ur_joint_names)
        to_model = tuple(list(ur_joint_names).index(name) for name in model.joint_names)
        rng = np.random.default_rng(0)
        q_test = rng.uniform(-math.pi, math.pi, (8, 6))
        expected = np.array([model.tool0(q[list(to_model)]) for q in q_test])
        best = (np.inf, 0.0, np.eye(4))
        for yaw in (math.pi, 0.0, math.pi / 2, -math.pi / 2):
            base = np.eye(4)
            base[:3, :3] = rot_z(yaw)
            flange = invert_transform(base @ dh_fk(params, np.zeros(6))[0]) @ model.tool0(np.zeros(6))
            err = float(np.abs(base @ dh_fk(params, q_test) @ flange - expected).max())
            best = min(best, (err, yaw, flange), key=lambda b: b[0])
        err, yaw, flange = best
        if err < 1e-9:
            return cls(params, yaw, flange, to_model, model.q_min, model.q_max)
        if derived and err < CALIBRATION_LIMIT:
            col, parent, coeffs, axis, _, _ = model.chain_arrays()
            tool_joint, placement = model.tool_placement()
            return cls(params, yaw, flange, to_model, model.q_min, model.q_max,
                       (col, parent, coeffs, axis, tool_joint, placement))
        where = model.description.origin or "the description"
        raise ValueError(f"{where} does not match the DH parameters {params} (off by {err:.3g})")

    @property
    def calibrated(self) -> bool:
        """The chain differs from its DH model (a calibrated arm): every branch is refined on the chain."""
        return self.chain is not None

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
        """tool0 pose (4, 4) in base_link at q (6,) rad (model order): the DH model's, or the exact chain's
        when it differs from it."""
        if self.chain is not None:
            from gomp_ros.core.robot_kernels import joint_frames

            col, parent, coeffs, _, tool_joint, placement = self.chain
            frames = np.empty((len(parent), 1, 4, 4))
            joint_frames(np.ascontiguousarray(q, dtype=float).reshape(1, -1), col, parent, coeffs, frames)
            return frames[tool_joint, 0] @ placement
        q_ur = np.asarray(q, dtype=float)[np.argsort(self.to_model)]
        return self._base() @ dh_fk(self.params, q_ur)[0] @ self.flange

    def _refine(self, q: FloatArray, target: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """Damped Newton steps on the exact chain from branches q (N, 6) towards tool0 poses target (N, 4, 4)
        (``ik_kernels.refine``): the refined q (N, 6), wrapped to [-π, π), and which reached their target to
        ``REFINE_TOLERANCE`` without moving more than ``REFINE_MAX_STEP``."""
        from gomp_ros.core.ik_kernels import refine

        col, parent, coeffs, axis, tool_joint, placement = self.chain
        q = np.ascontiguousarray(q, dtype=float)
        ok = np.empty(len(q), dtype=bool)
        refine(q, np.ascontiguousarray(target, dtype=float), col, parent, coeffs, axis, int(tool_joint), placement,
               REFINE_ITERATIONS, REFINE_TOLERANCE, REFINE_DAMPING, REFINE_MAX_STEP, ok)
        return q, ok

    def ik_branches(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> FloatArray:
        """The analytic branches (K, 6) rad, K <= 8, model order, wrapped to [-π, π), limits not applied,
        for a tool0 pose t_tool0 (4, 4) in base_link. q6_ref: wrist_3 value (rad) at a wrist singularity."""
        q, ok = self.ik_branches_many(np.asarray(t_tool0, dtype=float)[None], q6_ref)
        return q[0, ok[0]]

    def ik_branches_many(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> tuple[FloatArray, np.ndarray]:
        """``ik_branches`` for M tool0 poses (M, 4, 4) at once: q (M, 8, 6) rad (model order) and ok (M, 8)
        bool, pose m's branches being q[m, ok[m]] (``dh_ik_many``)."""
        inv_base, inv_flange = self._to_dh
        t_tool0 = np.asarray(t_tool0, dtype=float).reshape(-1, 4, 4)
        q, ok = dh_ik_many(self.params, inv_base @ t_tool0 @ inv_flange, q6_ref, seeds=self.chain is not None)
        q = q[..., list(self.to_model)]
        if self.chain is not None and ok.any():
            m, k = np.nonzero(ok)
            q[m, k], ok[m, k] = self._refine(q[m, k], t_tool0[m])
            # two seeds that met at one solution (branches merge at a singular wrist or a straight elbow)
            d = np.abs((q[:, :, None] - q[:, None, :] + math.pi) % TWO_PI - math.pi).max(axis=-1)  # (M, 8, 8)
            twin = (d < 1e-6) & ok[:, None, :] & np.tri(8, k=-1, dtype=bool)[None]
            ok &= ~twin.any(axis=2)
        return q, ok

    def ik_all(self, t_tool0: ArrayLike, q6_ref: float = 0.0) -> FloatArray:
        """All solutions (K, 6) rad (model order) for a tool0 pose (4, 4) in base_link: each analytic branch
        and each of its joints' ±2π shifts that stay within [q_min, q_max]; K may exceed 8."""
        return expand_within_limits(self.ik_branches(t_tool0, q6_ref), self.q_min, self.q_max)[0]


_KINEMATICS: weakref.WeakKeyDictionary[RobotModel, dict[URParams | None, URKinematics]] = (
    weakref.WeakKeyDictionary())


def kinematics_for(model: RobotModel, params: URParams | None = None) -> URKinematics:
    """The ``URKinematics`` of a model, built once per (model, params) and cached; params None: the DH lengths
    of the model's own geometry (``ur_params_of``), refined on its exact chain when calibrated."""
    per_model = _KINEMATICS.setdefault(model, {})
    if params not in per_model:
        per_model[params] = URKinematics.from_model(model, params)
    return per_model[params]


def ik_all(t_tool0: ArrayLike, model: RobotModel, params: URParams | None = None, q6_ref: float = 0.0) -> FloatArray:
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
    params: URParams | None = None,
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
    params: URParams | None = None,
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
