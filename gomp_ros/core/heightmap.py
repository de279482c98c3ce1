"""Height map of the bin in ``base_link`` from a depth image (REP 118).

The raw map holds, per 5 mm cell, the highest back-projected point; cells the camera did not see take the
highest value around them (an occluded cell is at most as high as what hid it). Planning uses an upper
envelope: the raw map dilated by a disk, then smoothed so that a linearized constraint has a useful lateral
gradient near walls instead of a cliff (a plain max-pooled map sat 5-8 cm below object edges on a few cells).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gomp_ros.core.heightmap_kernels import back_project, carve, max_pool, run_max
from gomp_ros.core.results import InvalidInput

CELL = 0.005  # m
MAX_RANGE = 10.0  # m, depth beyond this is treated as invalid
FLOOR_Z = 0.0  # m, the table under everything the camera does not see
PERCENTILE_POINTS = 200_000  # points a map's extent is taken from (every s-th of a bigger image's)


@dataclass(frozen=True)
class HeightMap:
    """Heights z (m, base_link) on a grid: cell (iy, ix) has its centre at origin + (ix, iy) * cell."""

    origin: np.ndarray  # (2,) m, centre of cell (0, 0)
    cell: float  # m
    z: np.ndarray  # (ny, nx) m
    observed: np.ndarray  # (ny, nx) bool, the camera saw the cell
    top_xy: np.ndarray | None = None  # (ny, nx, 2) m, where in an observed cell its highest point lies (NaN: none)

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape  # type: ignore[return-value]

    def cell_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates: X (ny, nx), Y (ny, nx) m."""
        ny, nx = self.shape
        xs = self.origin[0] + np.arange(nx) * self.cell
        ys = self.origin[1] + np.arange(ny) * self.cell
        return np.meshgrid(xs, ys)

    def crop(self, window: tuple[slice, slice]) -> HeightMap:
        """The cells of ``window`` (row and column slices, with starts) as a map of their own."""
        rows, cols = window
        origin = self.origin + np.array([cols.start, rows.start]) * self.cell
        top = None if self.top_xy is None else self.top_xy[window]
        return HeightMap(origin, self.cell, self.z[window], self.observed[window], top)

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest cell of points xy (..., 2): (iy, ix, inside)."""
        f = (xy - self.origin) / self.cell
        ix = np.rint(f[..., 0]).astype(int)
        iy = np.rint(f[..., 1]).astype(int)
        ny, nx = self.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.minimum(np.maximum(iy, 0), ny - 1), np.minimum(np.maximum(ix, 0), nx - 1), inside

    def max_in_disk(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """Highest cell within ``radius`` of each point xy (N, 2); FLOOR_Z where the disk is off the map."""
        out = np.full(len(xy), FLOOR_Z)
        r = int(np.ceil(radius / self.cell))
        offs = np.array([(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
                         if (dy * dy + dx * dx) * self.cell**2 <= radius**2 + 1e-12])
        iy, ix, _ = self.index(xy)
        f = (xy - self.origin) / self.cell
        ny, nx = self.shape
        jy, jx = iy[:, None] + offs[:, 0], ix[:, None] + offs[:, 1]  # (N, K) the cells around each point
        ok = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
        # a cell counts when its nearest corner is within the radius of the point
        cy = np.abs(jy - f[:, 1:2]) - 0.5
        cx = np.abs(jx - f[:, 0:1]) - 0.5
        near = (np.maximum(cy, 0) ** 2 + np.maximum(cx, 0) ** 2) * self.cell**2 <= radius**2
        z = np.where(ok & near, self.z[np.minimum(np.maximum(jy, 0), ny - 1), np.minimum(np.maximum(jx, 0), nx - 1)],
                     FLOOR_Z)
        return np.maximum(out, z.max(axis=1))

    def dilated(self, radius: float) -> HeightMap:
        """Each cell takes the maximum over a disk of ``radius`` m (an upper envelope)."""
        r = int(np.ceil(radius / self.cell))
        if r <= 0:
            return self
        yy, xx = np.mgrid[-r: r + 1, -r: r + 1]
        disk = (yy**2 + xx**2) <= (radius / self.cell) ** 2 + 1e-9
        z = grey_dilation(self.z, disk, None, "nearest")
        return HeightMap(self.origin, self.cell, z, self.observed)

    def smoothed(self, radius: float) -> HeightMap:
        """Box mean over a (2r+1) cell square; below the input by at most the input's variation there."""
        z = box_mean(self.z, radius, self.cell)
        return self if z is self.z else HeightMap(self.origin, self.cell, z, self.observed)


def grey_dilation(z: np.ndarray, footprint: np.ndarray, structure: np.ndarray | None, mode: str,
                  cval: float = 0.0) -> np.ndarray:
    """``ndimage.grey_dilation(z, footprint=footprint, structure=structure, mode=mode, cval=cval)`` (without a
    structure: ``ndimage.maximum_filter``), the same numbers, in a compiled pass per row of the footprint and
    value of the structure there (``heightmap_kernels.run_max``): for a footprint of odd size whose rows are each one
    run about its centre column, and whose structure in each row is no lower nearer that column (a disk, a
    rounded square; 4-5x faster than scipy's filters, which visit every cell of the footprint at every cell).
    Any other footprint or mode goes to scipy as it is."""
    fp = np.asarray(footprint, dtype=bool)
    values = None if structure is None else np.asarray(structure, dtype=float)
    terms = _run_terms(fp.tobytes(), fp.shape, None if values is None else values.tobytes()) \
        if mode in ("nearest", "constant") else None
    if terms is None:
        if structure is None:
            return ndimage.maximum_filter(z, footprint=fp, mode=mode, cval=cval)
        return ndimage.grey_dilation(z, footprint=fp, structure=structure, mode=mode, cval=cval)
    r = max(fp.shape) // 2
    pad = ((r, r), (r, r))
    z = np.asarray(z, dtype=float)
    padded = np.pad(z, pad, mode="edge") if mode == "nearest" else \
        np.pad(z, pad, mode="constant", constant_values=cval)
    rows, widths, adds = terms
    out = np.empty(z.shape)
    run_max(padded, r, rows + (r - fp.shape[0] // 2), widths, adds, out)
    return out


@functools.lru_cache(maxsize=32)
def _run_terms(footprint: bytes, shape: tuple[int, ...], structure: bytes | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``heightmap_kernels.run_max``'s terms for a footprint of ``shape`` (and structure), as bytes (the few the
    planner uses are cached): per row, per value of the structure in it, the run of the cells whose value
    is at least that (row, half width, value); None when a row's run is not centred or contiguous, or the
    footprint's size is even or it is empty."""
    fp = np.frombuffer(footprint, dtype=bool).reshape(shape)
    if fp.ndim != 2 or fp.shape[0] % 2 == 0 or fp.shape[1] % 2 == 0 or not fp.any():
        return None
    cx = fp.shape[1] // 2
    values = np.zeros(fp.shape) if structure is None else np.frombuffer(structure).reshape(shape)
    rows, widths, adds = [], [], []
    for k in range(fp.shape[0]):
        for v in np.unique(values[k][fp[k]]):
            cols = np.flatnonzero(fp[k] & (values[k] >= v)) - cx
            w = int(cols.max())
            if cols.min() != -w or len(cols) != 2 * w + 1:
                return None
            rows.append(k)
            widths.append(w)
            adds.append(float(v))
    return np.array(rows, dtype=np.int64), np.array(widths, dtype=np.int64), np.array(adds)


def box_mean(z: np.ndarray, radius: float, cell: float) -> np.ndarray:
    """Mean of each map of z (..., ny, nx) over a (2r+1)-cell square, r = radius / cell rounded, edges
    repeated (``HeightMap.smoothed``; a stack of maps in one filter call); z itself when r is 0."""
    size = 2 * int(round(radius / cell)) + 1
    if size <= 1:
        return z
    return ndimage.uniform_filter(z, size=(1,) * (z.ndim - 2) + (size, size), mode="nearest")


def depth_to_points(depth: np.ndarray, k: np.ndarray, cam_pose: np.ndarray, stride: int = 1) -> np.ndarray:
    """Back-project valid depth pixels to base_link.

    depth: (h, w) m, NaN/inf/<=0 invalid; k: (3, 3) intrinsics; cam_pose: (4, 4) optical frame in base_link.
    Returns (N, 3) m.
    """
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise InvalidInput(f"camera intrinsics are unusable (fx={fx}, fy={fy})")
    d = np.ascontiguousarray(depth[::stride, ::stride], dtype=float)
    # (a stride samples every stride-th pixel: the same as the full image at stride times the pixel size)
    return back_project(d, fx / stride, fy / stride, cx / stride, cy / stride,
                        np.ascontiguousarray(cam_pose[:3, :3], dtype=float),
                        np.ascontiguousarray(cam_pose[:3, 3], dtype=float), MAX_RANGE)


def build_height_map(depth: np.ndarray, k: np.ndarray, cam_pose: np.ndarray, cell: float = CELL,
                     pad: float = 0.06) -> HeightMap:
    """Raw max-pooled height map of the valid pixels; unseen cells filled from their neighbours.

    Raises InvalidInput when fewer than 1% of the pixels are valid.
    """
    pts = depth_to_points(depth, k, cam_pose)
    if len(pts) < max(16, 0.01 * depth.size):
        raise InvalidInput(f"depth image has too few valid pixels ({len(pts)} of {depth.size})")
    # the map's extent: the points' 0.1 and 99.9 percentiles (one partition for both; of every s-th point
    # of a big image, PERCENTILE_POINTS at most)
    lo, hi = np.percentile(pts[:: -(-len(pts) // PERCENTILE_POINTS), :2], [0.1, 99.9], axis=0)
    lo, hi = lo - pad, hi + pad
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    if n.prod() > 4_000_000:
        raise InvalidInput(f"depth image spans {hi - lo} m, too large for a bin height map")
    z = np.full((n[1], n[0]), -np.inf)
    # each cell's highest point, and where it is (of several as high, the last)
    top_xy = np.full((n[1], n[0], 2), np.nan)
    on = max_pool(pts, float(lo[0]), float(lo[1]), cell, z, top_xy)
    observed = np.isfinite(z)
    z = _fill_unobserved(z, observed)
    bound = _visibility_bound(pts, cam_pose[:3, 3], lo, cell, ~observed, float(z.max()), on)
    z = np.where(observed, z, np.minimum(z, bound))
    return HeightMap(lo.copy(), cell, np.maximum(z, FLOOR_Z), observed, top_xy)


def _visibility_bound(pts: np.ndarray, eye: np.ndarray, lo: np.ndarray, cell: float, wanted: np.ndarray,
                      z_top: float, on: np.ndarray, max_rays: int = 20000) -> np.ndarray:
    """Upper bound on each cell's height from free space: every ray from the camera to a sensed point
    passed above the cells under it (space carving). +inf where no ray passed.

    pts: (N, 3) sensed points, those ``on`` (N,) bool the map; eye: (3,) camera centre, both base_link m. Only
    ray samples below ``z_top`` (the highest sensed cell) can bound anything. wanted: (ny, nx) bool, the cells
    whose bound is needed (the others stay +inf).
    """
    shape = wanted.shape
    bound = np.full(shape, np.inf)
    kept = np.flatnonzero(on)
    if len(kept) > max_rays:
        kept = kept[:: int(np.ceil(len(kept) / max_rays))]
    pts = pts[kept]
    d = pts - eye
    # from where the ray comes down to z_top, to just short of the surface it hit
    t0 = np.clip((z_top - eye[2]) / np.where(np.abs(d[:, 2]) > 1e-9, d[:, 2], -1e-9), 0.0, 1.0)
    horizontal = np.linalg.norm(d[:, :2], axis=1) * (1.0 - t0)
    steps = np.clip(np.ceil(horizontal / (0.5 * cell)).astype(int), 1, 400)
    keep = steps > 1
    if not keep.any():
        return bound
    d, t0, steps = d[keep], t0[keep], steps[keep]
    # stop 1.5 cells short of the hit point (its own cell holds the surface): samples k = 0 .. steps - 2 of
    # t = t0 + (stop - t0) k / (steps - 1) lie before it (none when the ray ends above z_top)
    stop = 1.0 - 1.5 * cell / np.maximum(np.linalg.norm(d[:, :2], axis=1), 1e-9)
    count = np.where(stop > t0, steps - 1, 0)
    rate = (stop - t0) / (steps - 1)
    # per ray, each coordinate is affine in the sample k: start + k * slope (x, y in cells from the map's
    # origin); ``heightmap_kernels.carve`` walks them
    start = eye + t0[:, None] * d
    slope = rate[:, None] * d
    c = np.ascontiguousarray
    carve(c((start[:, 0] - lo[0]) / cell), c((start[:, 1] - lo[1]) / cell), c(start[:, 2]), c(slope[:, 0] / cell),
          c(slope[:, 1] / cell), c(slope[:, 2]), c(count.astype(np.int64)), c(wanted), bound)
    return bound


def _fill_unobserved(z: np.ndarray, observed: np.ndarray, rounds: int = 200) -> np.ndarray:
    """Fill -inf cells with the maximum of the observed cells around them, growing until none is left.

    Round i fills the cells i steps (chessboard) from the observed ones with the largest of their eight
    neighbours filled in round i - 1; done level by level on just those cells. Cells farther than
    ``rounds`` take the highest value of the map.
    """
    z = z.copy()
    if observed.all():
        return z
    level = ndimage.distance_transform_cdt(~observed, metric="chessboard")
    ny, nx = z.shape
    padded = np.full((ny + 2, nx + 2), -np.inf)
    padded[1:-1, 1:-1] = z
    flat = padded.ravel()
    order = np.argsort(level, axis=None, kind="stable")
    counts = np.bincount(level.ravel())
    ends = np.cumsum(counts)
    offsets = np.array([dy * (nx + 2) + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx])
    for i in range(1, min(len(counts), rounds + 1)):
        cells = order[ends[i - 1]: ends[i]]
        if len(cells) == 0:
            continue
        at = (cells // nx + 1) * (nx + 2) + cells % nx + 1
        flat[at] = flat[at[:, None] + offsets].max(axis=1)
    z = padded[1:-1, 1:-1].copy()
    far = ~np.isfinite(z)
    if far.any():
        z[far] = np.nanmax(np.where(np.isfinite(z), z, np.nan))
    return z


class MapCache:
    """The height maps of the last ``size`` depth images, by content (the image, its intrinsics and the
    camera's pose): a request against an image already mapped -- the node maps the latest image while it is
    idle, an orchestrator may send several requests per frame -- does not build it again (the image compared
    with the kept copy of each, byte for byte: ~0.1 ms at 640x480, where a hash of it took 0.8 ms and building
    the map 10-16 ms). A map is never changed once built: the cached one is shared."""

    def __init__(self, size: int = 2) -> None:
        self.size = size
        self.hits = 0
        self._maps: list[tuple[np.ndarray, bytes, HeightMap]] = []  # (image, intrinsics and pose, map), newest last

    @staticmethod
    def _bits(a: np.ndarray) -> np.ndarray:
        """The array's bytes as unsigned integers of its item size (NaN payloads compare as they are)."""
        a = np.ascontiguousarray(a)
        return a.view(f"u{a.itemsize}") if a.itemsize in (1, 2, 4, 8) else a.view(np.uint8)

    def build(self, depth: np.ndarray, k: np.ndarray, cam_pose: np.ndarray) -> HeightMap:
        """``build_height_map(depth, k, cam_pose)``, or the map already built for the same inputs."""
        camera = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (k, cam_pose))
        bits = self._bits(depth)
        for n, (image, cam, hm) in enumerate(self._maps):
            if cam == camera and image.dtype == depth.dtype and image.shape == depth.shape \
                    and np.array_equal(self._bits(image), bits):
                self._maps.append(self._maps.pop(n))
                self.hits += 1
                return hm
        hm = build_height_map(depth, k, cam_pose)  # (InvalidInput: nothing is cached)
        self._maps.append((np.array(depth, copy=True), camera, hm))
        del self._maps[: max(0, len(self._maps) - self.size)]
        return hm
