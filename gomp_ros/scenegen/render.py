"""Depth rendering (REP 118) of a :class:`SceneTruth`, and depth image encoding / decoding.

Depth is the z coordinate in the optical frame (not the ray length). ``32FC1``: metres as float32, NaN
invalid. ``16UC1``: millimetres as uint16, 0 invalid. Both little endian, rows packed (``step`` = width x
bytes per pixel).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .geometry import FloatArray, ray_box, raycast
from .model import DepthEncoding, Intrinsics, SceneSpec, SceneTruth

if TYPE_CHECKING:
    from gomp_ros.core.heightmap import HeightMap

__all__ = [
    "BYTES_PER_PIXEL",
    "decode_depth",
    "encode_depth",
    "render_depth",
    "render_scene_depth",
    "scene_height_map",
    "sensor_depth",
]

BYTES_PER_PIXEL: dict[str, int] = {"32FC1": 4, "16UC1": 2}
_MAX_MM = 65535


def render_depth(truth: SceneTruth) -> FloatArray:
    """Noise-free depth image (height, width), m, NaN where a ray hits nothing.

    Every pixel centre's ray from the optical origin is cast against all solids and the table plane.
    """
    intr = truth.intrinsics
    cam = truth.camera_matrix()
    rot, origin = cam[:3, :3], cam[:3, 3]
    dirs = intr.rays() @ rot.T  # (h, w, 3) world directions; optical z = 1, so the ray parameter is depth
    depth = raycast(origin, dirs.reshape(-1, 3), (), table=True).reshape(intr.height, intr.width)
    for box in truth.solids:
        rows, cols = _pixel_window(box.corners(), origin, rot, intr)
        if rows.start >= rows.stop or cols.start >= cols.stop:
            continue
        window = dirs[rows, cols]
        hit = ray_box(origin, window.reshape(-1, 3), box).reshape(window.shape[:2])
        depth[rows, cols] = np.minimum(depth[rows, cols], hit)
    return np.where(np.isfinite(depth), depth, np.nan)


def _pixel_window(
    corners: FloatArray, origin: FloatArray, rot: FloatArray, intr: Intrinsics
) -> tuple[slice, slice]:
    """Pixel rows and columns that can see a convex solid: the bounding box of its projected corners
    (plus one pixel). A solid reaching behind the image plane may cover any pixel: the whole image."""
    p = (corners - origin) @ rot  # optical frame
    if (p[:, 2] <= 1e-6).any():
        return slice(0, intr.height), slice(0, intr.width)
    uv = intr.project(p)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 1
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 2
    return slice(max(v0, 0), min(v1, intr.height)), slice(max(u0, 0), min(u1, intr.width))


def sensor_depth(
    depth: FloatArray, noise_sigma: float, dropout: float, rng: np.random.Generator
) -> FloatArray:
    """``depth`` (m) with Gaussian noise of ``noise_sigma`` m and a ``dropout`` fraction of pixels set NaN."""
    out = depth + rng.normal(0.0, noise_sigma, size=depth.shape) if noise_sigma > 0 else depth.copy()
    if dropout > 0:
        out[rng.random(depth.shape) < dropout] = np.nan
    return out


def render_scene_depth(truth: SceneTruth, spec: SceneSpec) -> FloatArray:
    """The depth the recorded scene holds (m, NaN invalid): :func:`render_depth` plus the spec's noise.

    The noise is seeded by ``truth.seed``, so it is the same every time.
    """
    rng = np.random.default_rng([truth.seed, 0xDE9])
    return sensor_depth(render_depth(truth), spec.depth_noise, spec.dropout, rng)


def scene_height_map(truth: SceneTruth, spec: SceneSpec) -> HeightMap:
    """The raw height map the planner builds from the recorded depth (:func:`render_scene_depth`), with the
    scene's intrinsics and camera pose (``core.heightmap.build_height_map``)."""
    from gomp_ros.core.heightmap import build_height_map  # (here: the rest of the generator needs no compiled kernels)

    return build_height_map(render_scene_depth(truth, spec), np.array(truth.intrinsics.k).reshape(3, 3),
                            truth.camera_matrix())


def encode_depth(depth: FloatArray, encoding: DepthEncoding) -> tuple[bytes, int]:
    """Depth (height, width) m, NaN invalid -> (little-endian image bytes, step in bytes).

    ``16UC1`` rounds to the nearest millimetre; invalid, non-positive or out-of-range depths become 0.
    """
    d = np.asarray(depth, dtype=float)
    if d.ndim != 2:
        raise ValueError(f"depth must be 2-D, got shape {d.shape}")
    if encoding == "32FC1":
        data = np.where(np.isfinite(d), d, np.nan).astype("<f4")
    elif encoding == "16UC1":
        with np.errstate(invalid="ignore"):
            mm = np.rint(d * 1000.0)
            ok = np.isfinite(mm) & (mm > 0) & (mm <= _MAX_MM)
        data = np.where(ok, mm, 0).astype("<u2")
    else:
        raise ValueError(f"unsupported depth encoding {encoding!r}")
    return data.tobytes(), d.shape[1] * BYTES_PER_PIXEL[encoding]


def decode_depth(
    data: bytes | np.ndarray, encoding: str, width: int, height: int, step: int, is_bigendian: int = 0
) -> FloatArray:
    """Image bytes -> depth (height, width) m, NaN invalid (NaN/Inf for 32FC1, 0 for 16UC1).

    Honours ``step`` (row stride, may include padding) and ``is_bigendian``.
    """
    if encoding not in BYTES_PER_PIXEL:
        raise ValueError(f"unsupported depth encoding {encoding!r}")
    bpp = BYTES_PER_PIXEL[encoding]
    buf = np.frombuffer(bytes(data) if not isinstance(data, np.ndarray) else data.tobytes(), dtype=np.uint8)
    if step < width * bpp or buf.size < step * height:
        raise ValueError(f"image data too short: {buf.size} bytes for {height} rows of step {step}")
    rows = buf[: step * height].reshape(height, step)[:, : width * bpp]
    order = ">" if is_bigendian else "<"
    if encoding == "32FC1":
        d = rows.copy().view(f"{order}f4").astype(float)
        return np.where(np.isfinite(d), d, np.nan)
    mm = rows.copy().view(f"{order}u2").astype(float)
    return np.where(mm > 0, mm / 1000.0, np.nan)
