"""Scene description (:class:`SceneSpec`: what to draw) and ground truth (:class:`SceneTruth`: what was).

A spec holds fixed values and ``(lo, hi)`` ranges that :func:`gomp_ros.scenegen.generate` samples uniformly
(a range with ``lo == hi`` is a fixed value). The truth holds every solid, the camera, the candidates and the
place pose, and answers height queries; both go to ``scene.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from gomp_ros.core.params import UR_JOINTS as PARAM_UR_JOINTS

from .geometry import Bin, Box, FloatArray, Pose7, heights, matrix_to_pose, pose_to_matrix

__all__ = [
    "BASE_FRAME",
    "OPTICAL_FRAME",
    "UR_JOINTS",
    "Candidate",
    "DepthEncoding",
    "GraspFrame",
    "Intrinsics",
    "SceneError",
    "SceneSpec",
    "SceneTruth",
    "load_scene",
    "load_scene_spec",
    "save_scene",
]

BASE_FRAME = "base_link"
OPTICAL_FRAME = "camera_depth_optical_frame"
UR_JOINTS: tuple[str, ...] = PARAM_UR_JOINTS  # the planner's default joint order
SCENE_FORMAT = "gomp_scene/1"

DepthEncoding = Literal["32FC1", "16UC1"]
GraspFrame = Literal["base_link", "camera_depth_optical_frame"]
Range = tuple[float, float]
IntRange = tuple[int, int]
Six = tuple[float, float, float, float, float, float]


class SceneError(ValueError):
    """A spec that cannot be realised (bad value, objects that do not fit, camera that misses the bin)."""


def _range(value: Any, name: str, lo_min: float = -math.inf) -> None:
    if len(value) != 2 or not all(math.isfinite(float(v)) for v in value):
        raise SceneError(f"SceneSpec.{name} must be a finite (lo, hi) pair, got {value!r}")
    if float(value[0]) > float(value[1]) or float(value[0]) < lo_min:
        raise SceneError(f"SceneSpec.{name} must have {lo_min} <= lo <= hi, got {value!r}")


@dataclass(frozen=True)
class SceneSpec:
    """What kind of scene to generate; every field has a default. Lengths m, angles rad, times s.

    Ranges ``(lo, hi)`` are sampled uniformly per scene (integers inclusive). The pick bin is seen by the
    camera and is not a static obstacle; the place bin is axis aligned and its solids go to
    ``obstacles.boxes``.
    """

    name: str = "scene"
    seed: int = 0
    # pick bin
    pick_bin_centre: tuple[float, float] = (0.5, -0.15)
    pick_bin_inner: tuple[float, float] = (0.40, 0.30)
    pick_bin_wall_height: Range = (0.12, 0.15)
    pick_bin_yaw: float = 0.0
    pick_floor_thickness: Range | None = None  # the pick bin's floor (0: none, its objects lie on the table)
    wall_thickness: float = 0.01
    floor_thickness: float = 0.01  # both bins' floor (the pick bin's unless pick_floor_thickness says)
    # place bin and place pose
    place_bin_x: Range = (0.0, 0.2)
    place_bin_y: Range = (0.5, 0.6)
    place_bin_inner: tuple[float, float] = (0.30, 0.25)
    place_bin_wall_height: Range = (0.10, 0.15)
    place_height: Range = (0.03, 0.08)  # held object's lowest point above the place bin rim (< 0: inside)
    place_yaw: Range = (-math.pi, math.pi)  # TCP x axis direction at the place pose
    # objects (boxes resting on the pick bin floor)
    n_objects: IntRange = (3, 8)
    object_short_side: Range = (0.03, 0.08)  # the grasp width
    object_long_side: Range = (0.03, 0.10)  # sampled at least as long as the short side
    object_height: Range = (0.02, 0.12)
    object_gap: float = 0.015  # min clearance between objects and to the inner walls
    wall_objects: float = 0.0  # fraction of the objects placed against a wall (half of them in a corner)
    wall_contact: float = 0.001  # m between such an object and the wall(s) it is against
    # camera (pinhole, principal point at the image centre)
    camera_height: Range = (0.6, 0.9)  # optical centre above the table
    camera_tilt: Range = (0.0, 0.0)  # optical axis from straight down, towards a random azimuth
    image_size: tuple[int, int] = (320, 240)  # width, height px
    focal_length: tuple[float, float] = (300.0, 300.0)  # fx, fy px
    depth_encoding: DepthEncoding = "32FC1"
    depth_noise: float = 0.001  # Gaussian sigma on depth
    dropout: float = 0.01  # fraction of pixels made invalid
    # grasp candidates
    grasp_frame: GraspFrame = "base_link"
    n_candidates: IntRange = (8, 28)
    grasp_depth: Range = (0.01, 0.02)  # TCP below the object's top face
    grasp_offset: float = 0.3  # max offset along the long side, as a fraction of its free half length
    max_grasp_width: float = 0.08  # jaws must close on a side no wider than this
    approach_lean: Range = (0.0, 0.0)  # rad, each grasp's approach turned about its grasp axis by this, either way
    gripper_half_width: float = 0.045  # fingertip offset from the TCP along the grasp axis
    finger_length: float = 0.05  # m from the fingertip up the approach axis to the finger's root
    finger_clearance: float = 0.012  # jaws keep this far from neighbours and walls at the grasp
    second_request: bool = True  # also send the candidates of one object as a second request
    # robot and planner parameters (params.yaml)
    joint_positions: Six = (0.0, -1.57, 1.57, -1.57, -1.57, 0.0)
    velocity_limits: Six = (math.pi,) * 6
    acceleration_limits: Six = (10.0,) * 6
    tcp_offset: Pose7 = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0)
    grasp_rotation_limit: float = 0.785
    place_rotation_limit: float = math.pi
    object_extent: float | None = None  # None: the largest hang of a grasped object below the TCP + 5 mm
    t_step: float = 0.008
    time_budget: float = 2.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):  # from JSON
                object.__setattr__(self, f.name, tuple(value))
        for name in (
            "pick_bin_wall_height",
            "place_bin_x",
            "place_bin_y",
            "place_bin_wall_height",
            "place_height",
            "place_yaw",
            "camera_tilt",
            "grasp_depth",
        ):
            _range(getattr(self, name), name)
        _range(self.approach_lean, "approach_lean", lo_min=0.0)
        if self.approach_lean[1] > math.radians(60):
            raise SceneError("SceneSpec.approach_lean must stay within 60 degrees")
        if self.pick_floor_thickness is not None:
            _range(self.pick_floor_thickness, "pick_floor_thickness", lo_min=0.0)
            if self.pick_floor_thickness[1] >= self.pick_bin_wall_height[0]:
                raise SceneError("SceneSpec.pick_floor_thickness must stay below the pick bin's walls")
        for name in ("object_short_side", "object_long_side", "object_height", "camera_height"):
            _range(getattr(self, name), name, lo_min=1e-3)
        for name in ("n_objects", "n_candidates"):
            _range(getattr(self, name), name, lo_min=1)
        if self.depth_encoding not in get_args(DepthEncoding):
            raise SceneError(f"SceneSpec.depth_encoding must be one of {get_args(DepthEncoding)}")
        if self.grasp_frame not in get_args(GraspFrame):
            raise SceneError(f"SceneSpec.grasp_frame must be one of {get_args(GraspFrame)}")
        if self.object_short_side[1] > self.max_grasp_width:
            raise SceneError("SceneSpec.object_short_side must not exceed max_grasp_width")
        if not (0.0 <= self.wall_objects <= 1.0 and self.wall_contact >= 0.0):
            raise SceneError("SceneSpec.wall_objects must be in [0, 1] and wall_contact >= 0")
        if not (0.0 <= self.dropout < 1.0 and self.depth_noise >= 0.0):
            raise SceneError("SceneSpec.dropout must be in [0, 1) and depth_noise >= 0")
        if max(abs(self.camera_tilt[0]), abs(self.camera_tilt[1])) > math.radians(45):
            raise SceneError("SceneSpec.camera_tilt must stay within 45 degrees")
        if self.grasp_depth[0] <= 0:
            raise SceneError("SceneSpec.grasp_depth must be positive")
        for name in ("velocity_limits", "acceleration_limits", "joint_positions"):
            if len(getattr(self, name)) != 6:
                raise SceneError(f"SceneSpec.{name} must have 6 values")
        if min(self.velocity_limits) <= 0 or min(self.acceleration_limits) <= 0:
            raise SceneError("SceneSpec limits must be positive")
        if self.object_extent is not None and self.object_extent <= 0:
            raise SceneError("SceneSpec.object_extent must be positive (or None)")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SceneSpec:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera model (no distortion). Pixel (u, v) has its centre at integer coordinates (OpenCV).

    Attributes:
        width, height: px.
        fx, fy: px, focal lengths.
        cx, cy: px, principal point.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def k(self) -> tuple[float, ...]:
        """Row-major 3x3 camera matrix, as ``CameraInfo.k``."""
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)

    @property
    def p(self) -> tuple[float, ...]:
        """Row-major 3x4 projection matrix, as ``CameraInfo.p`` (monocular: no baseline)."""
        return (self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0)

    def rays(self) -> FloatArray:
        """(height, width, 3) optical-frame directions with z = 1, so ray parameter = depth."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)

    def project(self, points_optical: ArrayLike) -> FloatArray:
        """(N, 3) optical-frame points -> (N, 2) pixel coordinates (u, v)."""
        p = np.asarray(points_optical, dtype=float).reshape(-1, 3)
        return np.column_stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy])


@dataclass(frozen=True)
class Candidate:
    """One grasp candidate: a top-down TCP pose across the grasped object's short side.

    Attributes:
        pose: TCP pose in ``base_link`` (z down into the object, x the grasp axis).
        object_index: index into :attr:`SceneTruth.objects`.
        object_height: m, height of that object (its size z).
        width: m, the object's extent along the grasp axis (the jaw opening it needs).
        depth: m, how far the TCP is below the object's top face.
    """

    pose: Pose7
    object_index: int
    object_height: float
    width: float
    depth: float

    def matrix(self) -> FloatArray:
        """(4, 4) TCP pose in ``base_link``."""
        return pose_to_matrix(self.pose)

    @property
    def hang(self) -> float:
        """m, how far the grasped object hangs below the TCP."""
        return self.object_height - self.depth


@dataclass(frozen=True)
class SceneTruth:
    """Ground truth of a generated scene (the table, plane z = 0, is implicit).

    Attributes:
        name, seed: the spec name and the seed used.
        pick_bin, place_bin: the bins (the place bin is axis aligned).
        objects: boxes resting on the pick bin floor; each box's own x is its long side, its y the short
            side (the grasp width, at most ``max_grasp_width``).
        camera_pose: optical frame (z forward, x right, y down) in ``base_link``.
        intrinsics: the depth camera model.
        candidates: in request order.
        requests: candidate indices of each ``/grasp_candidates`` message, in bag order.
        place_pose: TCP pose at placement in ``base_link``.
        object_extent: m, the ``planner.object_extent`` written to params.yaml.
        joint_positions: (6,) rad, the recorded joint state.
    """

    name: str
    seed: int
    pick_bin: Bin
    place_bin: Bin
    objects: tuple[Box, ...]
    camera_pose: Pose7
    intrinsics: Intrinsics
    candidates: tuple[Candidate, ...]
    requests: tuple[tuple[int, ...], ...]
    place_pose: Pose7
    object_extent: float
    joint_positions: tuple[float, ...] = (0.0, -1.57, 1.57, -1.57, -1.57, 0.0)

    @property
    def solids(self) -> tuple[Box, ...]:
        """Every solid: pick bin, place bin, then the objects."""
        return self.pick_bin.solids() + self.place_bin.solids() + self.objects

    @property
    def static_obstacles(self) -> tuple[Box, ...]:
        """The place bin's axis-aligned solids, as written to ``obstacles.boxes``."""
        return self.place_bin.solids()

    def camera_matrix(self) -> FloatArray:
        """(4, 4) optical frame in ``base_link``."""
        return pose_to_matrix(self.camera_pose)

    def true_height(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """m, top of the highest solid covering each (x, y); 0 on the bare table. Broadcasts x and y."""
        return heights(x, y, self.solids)

    def true_height_excluding(self, x: ArrayLike, y: ArrayLike, object_index: int) -> FloatArray:
        """Like :meth:`true_height` with ``objects[object_index]`` removed (the held object)."""
        if not 0 <= object_index < len(self.objects):
            raise IndexError(f"object_index {object_index} out of range 0..{len(self.objects) - 1}")
        keep = self.objects[:object_index] + self.objects[object_index + 1 :]
        return heights(x, y, self.pick_bin.solids() + self.place_bin.solids() + keep)

    def candidate_matrices(self, frame: GraspFrame = "base_link") -> FloatArray:
        """(N, 4, 4) candidate TCP poses in ``base_link`` or in the optical frame."""
        mats = np.array([c.matrix() for c in self.candidates]).reshape(-1, 4, 4)
        if frame == OPTICAL_FRAME:
            mats = np.linalg.inv(self.camera_matrix()) @ mats
        return mats

    def candidate_poses(self, frame: GraspFrame = "base_link") -> tuple[Pose7, ...]:
        """Candidate TCP poses as ``(x, y, z, qx, qy, qz, qw)`` in ``frame``."""
        return tuple(matrix_to_pose(m) for m in self.candidate_matrices(frame))

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": self.seed,
            "pick_bin": self.pick_bin.to_dict(),
            "place_bin": self.place_bin.to_dict(),
            "objects": [o.to_dict() for o in self.objects],
            "camera_pose": list(self.camera_pose),
            "intrinsics": dataclasses.asdict(self.intrinsics),
            "candidates": [dataclasses.asdict(c) for c in self.candidates],
            "requests": [list(r) for r in self.requests],
            "place_pose": list(self.place_pose),
            "object_extent": self.object_extent,
            "joint_positions": list(self.joint_positions),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SceneTruth:
        return cls(
            name=str(d["name"]),
            seed=int(d["seed"]),
            pick_bin=Bin.from_dict(d["pick_bin"]),
            place_bin=Bin.from_dict(d["place_bin"]),
            objects=tuple(Box.from_dict(o) for o in d["objects"]),
            camera_pose=tuple(float(v) for v in d["camera_pose"]),  # type: ignore[arg-type]
            intrinsics=Intrinsics(**d["intrinsics"]),
            candidates=tuple(
                Candidate(
                    pose=tuple(float(v) for v in c["pose"]),  # type: ignore[arg-type]
                    object_index=int(c["object_index"]),
                    object_height=float(c["object_height"]),
                    width=float(c["width"]),
                    depth=float(c["depth"]),
                )
                for c in d["candidates"]
            ),
            requests=tuple(tuple(int(i) for i in r) for r in d["requests"]),
            place_pose=tuple(float(v) for v in d["place_pose"]),  # type: ignore[arg-type]
            object_extent=float(d["object_extent"]),
            joint_positions=tuple(float(v) for v in d["joint_positions"]),
        )


def save_scene(path: str | Path, truth: SceneTruth, spec: SceneSpec | None = None) -> Path:
    """Write ``scene.json`` (ground truth, and the spec when given); returns the path."""
    out = Path(path)
    doc: dict[str, Any] = {"format": SCENE_FORMAT, "truth": truth.to_dict()}
    if spec is not None:
        doc["spec"] = spec.to_dict()
    out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return out


def _load(path: str | Path) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SceneError(f"cannot read scene file {path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != SCENE_FORMAT:
        raise SceneError(f"{path} is not a {SCENE_FORMAT} scene file")
    return doc


def load_scene(path: str | Path) -> SceneTruth:
    """Read the ground truth from ``scene.json``."""
    return SceneTruth.from_dict(_load(path)["truth"])


def load_scene_spec(path: str | Path) -> SceneSpec:
    """Read the spec stored in ``scene.json``."""
    doc = _load(path)
    if "spec" not in doc:
        raise SceneError(f"{path} holds no spec")
    return SceneSpec.from_dict(doc["spec"])
