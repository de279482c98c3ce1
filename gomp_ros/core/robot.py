"""Robot kinematics from a URDF: forward kinematics, batched body-point positions and their Jacobians.

Everything is expressed in the base frame (``base_link`` for the UR arms, z up) and every joint vector is in
the order of the ``joint_names`` given to ``RobotModel``, whatever the URDF's own order is. The pinocchio
model serves the single-configuration queries; the planner's hot path (``points_and_jacobians``, many
configurations at once) runs the same joint placements through a compiled loop
(``robot_kernels.point_kinematics``; ``frame_poses`` in numpy), which needs only revolute joints and is checked
against pinocchio in the tests. A model holds one pinocchio ``Data``: use one model per thread.

example-robot-data's UR URDFs: the root link is ``world``, fixed to ``base_link`` at identity; UR's
controller frame ``base`` is ``base_link`` turned by π about z; ``tool0`` has z along the flange's approach
axis (``ee_link`` is the same point with x along it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from gomp_ros.core.description import DescriptionError, RobotDescription, bundled, bundled_urdf_path, from_file
from gomp_ros.core.geometry import FloatArray, invert_transform, pose_to_matrix, skew
from gomp_ros.core.params import UR_JOINTS

BASE_FRAME = "base_link"
TOOL_FRAME = "tool0"
TCP_FRAME = "tcp"
IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
_REVOLUTE = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}

#: A body-fixed point: (frame name, offset (3,) m in that frame).
BodyPoint = tuple[str, ArrayLike]


def default_urdf_path() -> Path:
    """Path of the UR5 URDF shipped by example-robot-data (in pinocchio's cmeel prefix)."""
    return bundled_urdf_path()


@dataclass(frozen=True)
class _Chain:
    """Constant data of the kinematic tree for the batched numpy forward kinematics.

    Chain joint k is pinocchio joint k + 1 (topological order); J = n since other joints are locked.
    ``parent`` (J,): chain index of the parent joint, -1 for the root. ``coeffs`` (J, 3, 16): the flattened
    4×4 matrices H, H·K, H·K² with H the joint placement and K the skew matrix of the unit axis (padded to
    4×4 with zeros), so that the joint's transform in its parent is [1, sin q, 1 - cos q] · coeffs
    (Rodrigues); roots have the base pose folded in. ``axis`` (J, 3): unit axis in the joint frame.
    ``col`` (J,): q column of chain joint k; ``user_to_chain`` (n,): its inverse. ``support`` (J, n):
    q column j moves chain joint k's body.
    """

    parent: NDArray[np.int64]
    coeffs: FloatArray
    axis: FloatArray
    col: NDArray[np.int64]
    user_to_chain: NDArray[np.int64]
    support: NDArray[np.bool_]


@dataclass(frozen=True)
class _PointSpec:
    """Precomputed body points for one ``points`` list.

    ``vectors`` (J, 4, K): homogeneous vectors in each joint frame, each multiplied by its joint's
    transform: column 0 the axis [a, 0], column 1 the origin [0, 0, 0, 1], then the points [l, 1] fixed to
    that joint. Point p is column ``column[p]`` of joint ``joint[p]``.
    """

    vectors: FloatArray
    joint: NDArray[np.int64]
    column: NDArray[np.int64]


_NO_JACOBIAN = np.empty((0, 0, 3, 0))  # the compiled kinematics' stand-in when no Jacobian is asked for
_MAX_POINT_SPECS = 64


class RobotModel:
    """Kinematics of a revolute arm from a URDF, in the base frame and in the given joint order.

    urdf_path: a URDF file, or description: its text (``description.RobotDescription``); neither:
    example-robot-data's UR5. joint_names: the n joints that form q, in q's order, without ``prefix`` (the
    description's names are ``prefix`` + name, as ``robot.tf_prefix`` makes them; every prefixed frame is also
    reachable by its name without the prefix); other movable joints of the URDF are locked at their neutral
    value. tool_frame: the flange frame
    (``tool0``). tcp_offset: (7,) TCP pose in the tool frame ``[x, y, z, qx, qy, qz, qw]``; the TCP is added
    as frame ``"tcp"``. base_frame: the frame all results are expressed in. q_min, q_max: (n,) rad position
    limits replacing the URDF's (e.g. tighter ones for the cell).
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        joint_names: Sequence[str] = UR_JOINTS,
        tool_frame: str = TOOL_FRAME,
        tcp_offset: ArrayLike = IDENTITY_POSE,
        base_frame: str = BASE_FRAME,
        q_min: ArrayLike | None = None,
        q_max: ArrayLike | None = None,
        description: RobotDescription | None = None,
        prefix: str = "",
    ) -> None:
        if description is None:
            description = from_file(urdf_path) if urdf_path is not None else bundled()
        self._description = description
        self._prefix = prefix
        self._joint_names = tuple(joint_names)
        if len(set(self._joint_names)) != len(self._joint_names):
            raise ValueError(f"duplicate joint names: {self._joint_names}")
        named = tuple(prefix + name for name in self._joint_names)
        self._model = _reduced_model(_parse(description), named)
        if prefix:
            _add_aliases(self._model, prefix)
        self._frame_ids: dict[str, int] = {}  # frames are only ever added: an id once found stays valid
        self._idx = _joint_indices(self._model, named)
        self._set_limits(q_min, q_max)
        self._tool_frame = tool_frame
        self._base_frame = base_frame
        self._tcp_offset = pose_to_matrix(tcp_offset)
        self.add_frame(TCP_FRAME, tool_frame, self._tcp_offset)
        base_id = self.frame_id(base_frame)
        if self._model.frames[base_id].parentJoint != 0:
            raise ValueError(f"base frame {base_frame!r} must not move with a joint")
        self._base_inv = invert_transform(self._model.frames[base_id].placement.homogeneous)
        self._chain = _build_chain(self._model, self._idx, self._base_inv)
        self._point_specs: dict[tuple[tuple[str, tuple[float, ...]], ...], _PointSpec] = {}
        self._point_layouts: dict[tuple[str, ...], tuple] = {}

    def _set_limits(self, q_min: ArrayLike | None, q_max: ArrayLike | None) -> None:
        """Write position-limit overrides (n,) rad into the pinocchio model; ValueError if malformed."""
        lo = self._model.lowerPositionLimit.copy()
        hi = self._model.upperPositionLimit.copy()
        for name, value, target in (("q_min", q_min, lo), ("q_max", q_max, hi)):
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (self.n_joints,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be {self.n_joints} finite values, got {value!r}")
            target[self._idx] = arr
        if np.any(lo[self._idx] >= hi[self._idx]):
            raise ValueError(f"joint limits must have q_min < q_max, got {lo[self._idx]} and {hi[self._idx]}")
        self._model.lowerPositionLimit = lo
        self._model.upperPositionLimit = hi

    # --- description -------------------------------------------------------------------------------------
    @property
    def description(self) -> RobotDescription:
        """The description this model was built from."""
        return self._description

    @property
    def prefix(self) -> str:
        """What the description's joint and link names start with (``robot.tf_prefix``)."""
        return self._prefix

    @property
    def n_joints(self) -> int:
        """Number of joints n in q."""
        return len(self._joint_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names in q's order."""
        return self._joint_names

    @property
    def q_min(self) -> FloatArray:
        """Lower position limits (n,) rad: the URDF's, or the constructor's override."""
        return self._model.lowerPositionLimit[self._idx].copy()

    @property
    def q_max(self) -> FloatArray:
        """Upper position limits (n,) rad: the URDF's, or the constructor's override."""
        return self._model.upperPositionLimit[self._idx].copy()

    @property
    def urdf_velocity_limits(self) -> FloatArray:
        """Velocity limits (n,) rad/s from the URDF."""
        return self._model.velocityLimit[self._idx].copy()

    @property
    def tcp_offset(self) -> FloatArray:
        """TCP pose in the tool frame, (4, 4)."""
        return self._tcp_offset.copy()

    @property
    def tool_frame(self) -> str:
        """Name of the flange frame (``tool0``)."""
        return self._tool_frame

    @property
    def pinocchio_model(self) -> pin.Model:
        """The underlying pinocchio model (its q order is pinocchio's, not ``joint_names``)."""
        return self._model

    def frame_id(self, frame_name: str) -> int:
        """Pinocchio id of a frame; ValueError when the model has no such frame."""
        fid = self._frame_ids.get(frame_name)
        if fid is None:
            if not self._model.existFrame(frame_name):
                raise ValueError(f"no frame {frame_name!r} in {self._description.origin or 'the description'}")
            fid = self._frame_ids[frame_name] = self._model.getFrameId(frame_name)
        return fid

    def add_frame(self, name: str, parent_frame: str, placement: ArrayLike) -> None:
        """Add a frame rigidly attached to ``parent_frame`` at ``placement`` (4, 4) in it.

        Body points can then be given relative to ``name`` (the constructor adds the TCP this way).
        """
        if self._model.existFrame(name):
            raise ValueError(f"frame {name!r} already exists")
        parent = self._model.frames[self.frame_id(parent_frame)]
        placement_in_joint = parent.placement * pin.SE3(np.asarray(placement, dtype=float))
        frame = pin.Frame(name, parent.parentJoint, self.frame_id(parent_frame), placement_in_joint,
                          pin.FrameType.OP_FRAME)
        self._model.addFrame(frame)
        self._data = self._model.createData()

    # --- single configuration (pinocchio) ---------------------------------------------------------------
    def _q_pin(self, q: ArrayLike) -> FloatArray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f"q must have shape ({self.n_joints},), got {q.shape}")
        q_pin = pin.neutral(self._model)
        q_pin[self._idx] = q
        return q_pin

    def fk_frame(self, q: ArrayLike, frame_name: str) -> FloatArray:
        """Pose (4, 4) of ``frame_name`` in the base frame at q (n,) rad."""
        fid = self.frame_id(frame_name)
        pin.forwardKinematics(self._model, self._data, self._q_pin(q))
        return self._base_inv @ pin.updateFramePlacement(self._model, self._data, fid).homogeneous

    def fk(self, q: ArrayLike) -> FloatArray:
        """TCP pose (4, 4) in the base frame at q (n,) rad."""
        return self.fk_frame(q, TCP_FRAME)

    def tool0(self, q: ArrayLike) -> FloatArray:
        """Flange (``tool0``) pose (4, 4) in the base frame at q (n,) rad."""
        return self.fk_frame(q, self._tool_frame)

    def tcp_pose_and_jacobian(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """TCP pose T (4, 4) and its Jacobian J (6, n) at q (n,) rad, both in the base frame.

        J is LOCAL_WORLD_ALIGNED: rows 0-2 the TCP origin's linear velocity (m/s per rad/s), rows 3-5 the
        angular velocity (rad/s per rad/s), both in base-frame axes.
        """
        fid = self.frame_id(TCP_FRAME)
        jac = pin.computeFrameJacobian(self._model, self._data, self._q_pin(q), fid, pin.LOCAL_WORLD_ALIGNED)
        pose = self._base_inv @ pin.updateFramePlacement(self._model, self._data, fid).homogeneous
        rot = self._base_inv[:3, :3]
        jac = jac[:, self._idx]
        return pose, np.vstack([rot @ jac[:3], rot @ jac[3:]])

    def joint_points(self, frames: Sequence[str], offsets: ArrayLike) -> tuple[NDArray[np.int64], FloatArray]:
        """Body points fixed to ``frames`` (P,) at ``offsets`` (P, 3) m, as the chain joint (P,) each moves with
        and its offset (P, 3) m in that joint's frame (what the compiled kernels take)."""
        offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
        joint = np.empty(len(offsets), dtype=np.int64)
        out = np.empty_like(offsets)
        for p, name in enumerate(frames):
            frame = self._model.frames[self.frame_id(name)]
            if frame.parentJoint == 0:
                raise ValueError(f"frame {name!r} does not move with any joint")
            joint[p] = frame.parentJoint - 1
            out[p] = frame.placement.rotation @ offsets[p] + frame.placement.translation
        return joint, out

    def chain_arrays(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray, NDArray[np.bool_],
                                    NDArray[np.int64]]:
        """The kinematic chain as the compiled kernels take it: (col, parent, coeffs, axis, support,
        user_to_chain), see ``_Chain``."""
        ch = self._chain
        return ch.col, ch.parent, ch.coeffs, ch.axis, ch.support, ch.user_to_chain

    def joint_lines(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Each joint's axis line at q (n,) rad in the base frame, q's order: origins (n, 3) m (the joint frames'
        origins, points on the lines) and unit directions (n, 3)."""
        frames = self._joint_transforms(np.asarray(q, dtype=float)[None])[:, 0]  # (J, 4, 4), chain order
        ch = self._chain
        k = ch.user_to_chain
        return frames[k, :3, 3].copy(), np.einsum("kij,kj->ki", frames[k, :3, :3], ch.axis[k])

    def tool_placement(self) -> tuple[int, FloatArray]:
        """The chain joint the tool frame moves with and its placement (4, 4) in that joint's frame."""
        frame = self._model.frames[self.frame_id(self._tool_frame)]
        if frame.parentJoint == 0:
            raise ValueError(f"tool frame {self._tool_frame!r} does not move with any joint")
        return frame.parentJoint - 1, frame.placement.homogeneous.copy()

    # --- batched (compiled), the planner's hot path --------------------------------------------------------
    def frame_poses(self, q_batch: ArrayLike, frame_name: str) -> FloatArray:
        """Poses (M, 4, 4) of ``frame_name`` in the base frame at q_batch (M, n) rad."""
        return self.frames_poses(q_batch, [frame_name])[frame_name]

    def frames_poses(self, q_batch: ArrayLike, frame_names: Sequence[str], compiled: bool = False
                     ) -> dict[str, FloatArray]:
        """``frame_poses`` of several frames at once (the chain's transforms computed once): name -> (M, 4, 4).
        compiled: the chain's transforms in a compiled loop (``robot_kernels.joint_frames``; the check's hundreds of
        configurations), else with numpy (no numba needed: a node that only draws markers)."""
        q = self._as_batch(q_batch)
        joints: FloatArray | None = None
        out: dict[str, FloatArray] = {}
        for name in frame_names:
            frame = self._model.frames[self.frame_id(name)]
            placement = frame.placement.homogeneous
            if frame.parentJoint == 0:
                out[name] = np.broadcast_to(self._base_inv @ placement, (len(q), 4, 4)).copy()
                continue
            if joints is None:
                joints = self._joint_frames(q) if compiled else self._joint_transforms(q)
            out[name] = joints[frame.parentJoint - 1] @ placement
        return out

    def _joint_frames(self, q_batch: ArrayLike) -> FloatArray:
        """``_joint_transforms`` compiled (``robot_kernels.joint_frames``)."""
        from gomp_ros.core.robot_kernels import joint_frames

        ch = self._chain
        q = np.ascontiguousarray(self._as_batch(q_batch))
        out = np.empty((len(ch.parent), len(q), 4, 4))
        joint_frames(q, ch.col, ch.parent, ch.coeffs, out)
        return out

    def point_positions(self, q_batch: ArrayLike, points: Sequence[BodyPoint]) -> FloatArray:
        """Base-frame positions (M, P, 3) m of P body-fixed points at M configurations q_batch (M, n) rad."""
        return self._kinematics(q_batch, points, jacobians=False)[0]

    def points_and_jacobians(
        self, q_batch: ArrayLike, points: Sequence[BodyPoint]
    ) -> tuple[FloatArray, FloatArray]:
        """Positions and translational Jacobians of body-fixed points at many configurations.

        q_batch: (M, n) rad. points: P pairs (frame name, offset (3,) m in that frame), e.g.
        ``("tcp", [0, 0, 0.05])``. Returns pos (M, P, 3) m in the base frame and jac (M, P, 3, n) m/rad,
        ``jac[m, p] = d pos[m, p] / d q[m]`` (LOCAL_WORLD_ALIGNED: the point's velocity in base axes):
        column j is a_j × (p - o_j) for the joints that move the point (axis a_j through o_j), else 0.
        """
        return self._kinematics(q_batch, points, jacobians=True)  # type: ignore[return-value]

    def _kinematics(self, q_batch: ArrayLike, points: Sequence[BodyPoint], jacobians: bool
                    ) -> tuple[FloatArray, FloatArray | None]:
        """The chain's transforms and the points in them, compiled (``robot_kernels.point_kinematics``)."""
        from gomp_ros.core.robot_kernels import point_kinematics  # here: a node that only draws markers needs no numba

        spec = self._point_spec(points)
        q = np.ascontiguousarray(self._as_batch(q_batch))
        ch = self._chain
        pos = np.empty((len(q), len(spec.joint), 3))
        jac = np.empty((len(q), len(spec.joint), 3, self.n_joints)) if jacobians else _NO_JACOBIAN
        point_kinematics(q, ch.col, ch.parent, ch.coeffs, spec.vectors, spec.joint, spec.column, ch.support,
                         ch.user_to_chain, pos, jac, jacobians)
        return pos, jac if jacobians else None

    def _as_batch(self, q_batch: ArrayLike) -> FloatArray:
        q = np.asarray(q_batch, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"q_batch must have shape (M, {self.n_joints}), got {q.shape}")
        return q

    def _joint_transforms(self, q_batch: ArrayLike) -> FloatArray:
        """Joint frames (J, M, 4, 4) in the base frame, in chain order, at q_batch (M, n) rad."""
        ch = self._chain
        qc = self._as_batch(q_batch)[:, ch.col].T  # (J, M)
        coef = np.empty(qc.shape + (3,))
        coef[..., 0] = 1.0
        coef[..., 1] = np.sin(qc)
        coef[..., 2] = 1.0 - np.cos(qc)
        local = (coef @ ch.coeffs).reshape(qc.shape + (4, 4))  # each joint in its parent (root: in base)
        transforms = np.empty_like(local)
        for k, parent in enumerate(ch.parent):
            if parent < 0:
                transforms[k] = local[k]
            else:
                np.matmul(transforms[parent], local[k], out=transforms[k])
        return transforms

    def _point_spec(self, points: Sequence[BodyPoint]) -> _PointSpec:
        try:  # points given as tuples of floats are their own key (the planner's always are)
            spec = self._point_specs.get(points if isinstance(points, tuple) else tuple(points))
        except TypeError:  # an offset given as an array or a list
            spec = None
        if spec is not None:
            return spec
        key = tuple((name, tuple(np.asarray(off, dtype=float).reshape(3).tolist())) for name, off in points)
        spec = self._point_specs.get(key)
        if spec is None:
            if len(self._point_specs) >= _MAX_POINT_SPECS:  # callers varying offsets must not grow it forever
                self._point_specs.clear()
            spec = self._make_point_spec(key)
            self._point_specs[key] = spec
        return spec

    def _make_point_spec(self, key: tuple[tuple[str, tuple[float, ...]], ...]) -> _PointSpec:
        if not key:
            raise ValueError("points must not be empty")
        names = tuple(name for name, _ in key)
        layout = self._point_layouts.get(names)
        if layout is None:
            if len(self._point_layouts) >= _MAX_POINT_SPECS:
                self._point_layouts.clear()
            layout = self._point_layouts[names] = self._make_point_layout(names)
        joint, column, rot, trans, template = layout
        offsets = np.array([offset for _, offset in key], dtype=float)  # (P, 3)
        vectors = template.copy()
        vectors[joint, :3, column] = np.einsum("pij,pj->pi", rot, offsets) + trans
        vectors[joint, 3, column] = 1.0
        return _PointSpec(vectors=vectors, joint=joint, column=column)

    def _make_point_layout(self, names: tuple[str, ...]) -> tuple:
        """What a points list's spec has whatever its offsets: per point its joint, its column, its frame's
        placement in the joint (rotation (P, 3, 3), translation (P, 3)); the vectors' axis and origin
        columns."""
        ch = self._chain
        joint, rot, trans = [], [], []
        for name in names:
            frame = self._model.frames[self.frame_id(name)]
            if frame.parentJoint == 0:
                raise ValueError(f"frame {name!r} does not move with any joint")
            joint.append(frame.parentJoint - 1)
            rot.append(frame.placement.rotation.copy())
            trans.append(frame.placement.translation.copy())
        counts = np.bincount(joint, minlength=len(ch.parent))
        template = np.zeros((len(ch.parent), 4, 2 + int(counts.max())))
        template[:, :3, 0] = ch.axis
        template[:, 3, 1] = 1.0
        column = np.empty(len(names), dtype=np.int64)
        used = np.full(len(ch.parent), 2)
        for p, k in enumerate(joint):
            column[p] = used[k]
            used[k] += 1
        return np.array(joint, dtype=np.int64), column, np.array(rot), np.array(trans), template


def _parse(description: RobotDescription) -> pin.Model:
    """The pinocchio model of a description's URDF; DescriptionError (with pinocchio's reason) when it is not
    one."""
    try:
        return pin.buildModelFromXML(description.xml)
    except (RuntimeError, ValueError) as exc:
        raise DescriptionError(f"{description.origin or 'the description'} is not a URDF pinocchio can read: "
                               f"{exc}") from exc


def _add_aliases(model: pin.Model, prefix: str) -> None:
    """Every frame named ``prefix`` + name also as name (the same frame), unless the model has one already."""
    # (copied first: adding frames reallocates the model's frame list under its Python references)
    frames = [(f.name, f.parentJoint, f.parentFrame, pin.SE3(f.placement)) for f in model.frames]
    for name, joint, parent, placement in frames:
        if name.startswith(prefix) and not model.existFrame(name[len(prefix):]):
            model.addFrame(pin.Frame(name[len(prefix):], joint, parent, placement, pin.FrameType.OP_FRAME))


def _reduced_model(model: pin.Model, joint_names: Sequence[str]) -> pin.Model:
    """The model with every movable joint not in ``joint_names`` locked at its neutral value."""
    missing = [name for name in joint_names if not model.existJointName(name)]
    if missing:
        raise ValueError(f"joints {missing} not in the URDF (it has {list(model.names)[1:]})")
    locked = [jid for jid in range(1, model.njoints) if model.names[jid] not in joint_names]
    if not locked:
        return model
    return pin.buildReducedModel(model, locked, pin.neutral(model))


def _joint_indices(model: pin.Model, joint_names: Sequence[str]) -> NDArray[np.int64]:
    """Index (n,) in pinocchio's q (and v) of each named joint; only 1-DOF revolute joints are accepted."""
    idx = []
    for name in joint_names:
        joint = model.joints[model.getJointId(name)]
        if joint.nq != 1 or joint.nv != 1 or not _is_revolute(joint):
            kind = joint.shortname()
            raise ValueError(f"joint {name!r} is {kind}: only bounded revolute joints are supported")
        idx.append(joint.idx_q)
    return np.array(idx, dtype=np.int64)


def _is_revolute(joint: pin.JointModel) -> bool:
    return joint.shortname() in _REVOLUTE or joint.shortname() == "JointModelRevoluteUnaligned"


def _joint_axis(joint: pin.JointModel) -> FloatArray:
    """Unit rotation axis (3,) of a revolute joint, in its own frame."""
    name = joint.shortname()
    if name in _REVOLUTE:
        return np.array(_REVOLUTE[name])
    axis = np.asarray(joint.extract().axis, dtype=float)
    return axis / np.linalg.norm(axis)


def _build_chain(model: pin.Model, idx_q: NDArray[np.int64], base: FloatArray) -> _Chain:
    """Constant per-joint data for ``RobotModel._joint_transforms`` (see ``_Chain``)."""
    n_j = model.njoints - 1
    user_cols = {int(q_index): user_col for user_col, q_index in enumerate(idx_q)}
    col = np.array([user_cols[model.joints[k + 1].idx_q] for k in range(n_j)], dtype=np.int64)
    parent = np.array([p - 1 for p in model.parents[1:]], dtype=np.int64)
    coeffs = np.empty((n_j, 3, 4, 4))
    axes = np.empty((n_j, 3))
    support = np.zeros((n_j, len(idx_q)), dtype=bool)
    for k in range(n_j):
        axes[k] = _joint_axis(model.joints[k + 1])
        kmat = np.zeros((4, 4))
        kmat[:3, :3] = skew(axes[k])
        placement = model.jointPlacements[k + 1].homogeneous
        if parent[k] < 0:
            placement = base @ placement
        coeffs[k] = placement, placement @ kmat, placement @ kmat @ kmat
        for jid in model.supports[k + 1][1:]:
            support[k, col[jid - 1]] = True
    return _Chain(parent=parent, coeffs=coeffs.reshape(n_j, 3, 16), axis=axes, col=col,
                  user_to_chain=np.argsort(col), support=support)
