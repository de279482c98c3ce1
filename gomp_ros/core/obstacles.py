"""Obstacle model of one candidate: a required-height field over the bin and the static boxes.

Each collision point p (TCP, fingertips, finger roots, flange, the held object's bottom) must satisfy
``z(p) >= r(x(p), y(p))`` and lie outside every box by the clearance. r is the height map with the picked
object removed, dilated (a bigger disk away from the grasp than beside it, where the fingers go down between
objects), smoothed and raised by the clearance. The rows are linearized with r's lateral gradient:
``(J_z - r_x J_x - r_y J_y) dq >= r - z`` so that a point near a wall is pushed away from it, not only up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gomp_ros.core.heightmap import FLOOR_Z, HeightMap, box_mean, grey_dilation
from gomp_ros.core.obstacle_kernels import block_maxima, box_distances, required_heights
from gomp_ros.core.obstacle_kernels import cliff_rows as cliff_kernel

DILATE_FAR = 0.02  # m, envelope radius away from the grasp
DILATE_NEAR = 0.01  # m, envelope radius in the pick zone (fingers go between objects)
SMOOTH = 0.005  # m, box-filter half width of the envelope
TOP_TOLERANCE = 0.012  # m, height band of the picked object's top face
OBJECT_RADIUS = 0.12  # m, the picked object's region is searched within this radius
MAX_SLOPE = 3.0  # largest lateral gradient used in a linearized row
JAW_SHADOW = 0.012  # m past the jaw line that an unseen cell next to the object counts as its shadow
BOX_NEAR = 0.1  # m: farther than this from every box, only the boxes' bounding box is looked at
EDGE = 0.005  # m, dilation and smoothing that turn the edge of a point's free cells into a slope
CLIFF_MARGIN = 0.003  # m a point over its free cells keeps from the cell where its requirement steps up
CLIFF_TOL = 0.005  # m: a point less than this below a step is as good as above it (the step's height row applies)
CAP_SLIDE = 0.012  # m above its start that the floor may be for the held object to slide on it (a noisy floor)
BLOCK = 4  # cells per side of the blocks whose maxima bound the ground map for the robot's spheres
TOP_LEVELS = 6  # the block maxima grown by 0 to 5 blocks (``block_tops``)
_NO_MAP = np.zeros((1, 1))  # the compiled lookup's stand-in for absent shared maps
_TABLE = np.full((1, 1), FLOOR_Z)  # a ground map of the bare table
_TABLE_TOPS = np.full((TOP_LEVELS, 1, 1), FLOOR_Z)


def sphere_field(z: np.ndarray, reach: float, cell: float) -> np.ndarray:
    """(ny, nx) m, for each cell the lowest height of the centre of a ball of radius ``reach`` anywhere over
    its square that clears the cells of z (ny, nx) taken as columns (with the floor under them): the largest
    h + sqrt(reach^2 - d^2) over the cells whose square is d < reach from this cell's square (the nearest
    points of the two squares: a bound for every point of the cell), and at least the floor's FLOOR_Z +
    reach."""
    k = _field_support(reach, cell)
    di = np.arange(-k, k + 1)
    gap = np.maximum(np.abs(di) - 1, 0) * cell
    d2 = gap[:, None] ** 2 + gap[None, :] ** 2
    footprint = d2 < reach * reach
    structure = np.where(footprint, np.sqrt(np.maximum(reach * reach - d2, 0.0)), 0.0)
    out = grey_dilation(z, footprint, structure, "constant", FLOOR_Z)
    return np.maximum(out, FLOOR_Z + reach)


def block_tops(z: np.ndarray, block: int = BLOCK, levels: int = TOP_LEVELS) -> np.ndarray:
    """(levels, ceil(ny / block), ceil(nx / block)): level 0 the maxima of z (ny, nx) over blocks of
    block x block cells, level k the maxima of level 0 over the (2k + 1) x (2k + 1) blocks around each."""
    ny, nx = z.shape
    tops = np.empty((levels, -(-ny // block), -(-nx // block)))
    block_maxima(np.ascontiguousarray(z, dtype=float), block, tops)
    return tops


@dataclass(frozen=True)
class ObstacleModel:
    """Required heights and boxes for one candidate.

    origin, cell: the grid (as the height map's).
    req: (P, ny, nx) m, the height each collision point must keep (clearance included). It is the
    envelope of the map everywhere, except over the point's *free* cells, where it only has to stay
    above caps[j] (its height at the nominal grasp, a little less): the picked object's cells, and in the
    pick zone the cells sensed below caps[j] -- the gripper may be wherever it is at the grasp (the grasp
    planner put it there) and leave upwards, not sideways into anything above its own start height.
    The edge of a point's free cells is a cliff: the rows take the value of the point's cell from ``req``
    (never below the envelope outside the free cells) and the slope from ``guide``, a smoothed copy, so
    that a point next to the edge is told which way is up.
    boxes: (K, 6) centre xyz, size xyz (m).
    shared_req, shared_guide: when given, (ny, nx) values every point has outside its own ``req``/``guide``,
    which are then (P, wy, wx) patches whose cell (0, 0) is the map's cell ``window`` (iy, ix): a
    candidate's maps differ from the scene's envelope only around its grasp, so only that part is its own.
    ground: (ny, nx) m, the cells the robot's spheres keep clear of (the raw map without the picked object,
    ``arm.ArmModel``); tops: (TOP_LEVELS, by, bx) m, ``block_tops`` of ground (or upper bounds of them).
    Without them the robot's spheres see only the table. cliff_dist, cliff_top: (P, wy, wx) over ``window``
    (or the whole map), for each point's free cells the distance (m) to the nearest cell where its requirement
    steps up and that step's height (``cliff_rows``); 0 elsewhere. robot_clearance: m the robot's spheres keep (None:
    ``clearance``). sphere_reach: m, the fine spheres' radius with that clearance; sphere_own (1, wy, wx) over
    ``window`` and sphere_shared (ny, nx) elsewhere (or sphere_own (1, ny, nx) alone): ``sphere_field`` of
    ground for that reach, the height a fine sphere's centre must keep anywhere in a cell. levels: (P,) int, the
    row of req, guide, cliff_dist and cliff_top that each point takes (points that share them share a row;
    None: point p row p).
    """

    origin: np.ndarray
    cell: float
    req: np.ndarray
    guide: np.ndarray
    boxes: np.ndarray
    clearance: float
    shared_req: np.ndarray | None = None
    shared_guide: np.ndarray | None = None
    window: tuple[int, int] = (0, 0)
    ground: np.ndarray | None = None
    tops: np.ndarray | None = None
    cliff_dist: np.ndarray | None = None
    cliff_top: np.ndarray | None = None
    robot_clearance: float | None = None
    sphere_reach: float = 0.0
    sphere_own: np.ndarray | None = None
    sphere_shared: np.ndarray | None = None
    levels: np.ndarray | None = None

    def point_levels(self, p: int) -> np.ndarray:
        """(p,) int64, the map row of each of the first p points."""
        if self.levels is None:
            return np.arange(p, dtype=np.int64)
        return np.ascontiguousarray(self.levels[:p], dtype=np.int64)

    @property
    def grid_shape(self) -> tuple[int, int]:
        return self.req.shape[1:] if self.shared_req is None else self.shared_req.shape  # type: ignore[return-value]

    def __post_init__(self) -> None:
        # the compiled lookups take C-ordered maps (a sliced map would be a second compilation)
        for name in ("req", "guide", "shared_req", "shared_guide", "ground", "tops", "sphere_own", "sphere_shared",
                     "cliff_dist", "cliff_top"):
            value = getattr(self, name)
            if value is not None and not value.flags.c_contiguous:
                object.__setattr__(self, name, np.ascontiguousarray(value))

    @property
    def sphere_clearance(self) -> float:
        """m, the clearance the robot's spheres keep."""
        return self.clearance if self.robot_clearance is None else self.robot_clearance

    def ground_map(self, reach: float) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]:
        """(ground (ny, nx) m, tops (TOP_LEVELS, by, bx) m, block cells, the fine spheres' field: own
        (1, wy, wx), shared (ny, nx) or a stand-in) for the robot's spheres whose fine spheres have ``reach``
        (their radius with the clearance); without a ground map, a single table-level cell. ValueError when
        the model's field is for another reach."""
        if self.ground is None or self.tops is None or self.sphere_own is None:
            return _TABLE, _TABLE_TOPS, 1, np.full((1, 1, 1), FLOOR_Z + reach), _NO_MAP
        if abs(self.sphere_reach - reach) > 1e-12:
            raise ValueError(f"the obstacle model's sphere field is for a reach of {self.sphere_reach} m, not {reach}")
        return self.ground, self.tops, BLOCK, self.sphere_own, \
            self.sphere_shared if self.sphere_shared is not None else _NO_MAP

    def required(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Required height and its gradient at points pos (..., P, 3) (the first P collision points).

        Returns r (..., P) m and g (..., P, 2). Each point takes the value of its own cell of its map (the
        map already holds the envelope, and interpolating across the edge of its free cells would invent a
        slope there: at the grasp, a fingertip one cell from a neighbour would look buried) and the slope
        of its guide, bilinear over the four cells around it, capped at MAX_SLOPE (a wall's slope is a poor
        linear model over a step). Off the map: the table plus clearance, flat. (``obstacle_kernels.required_heights``)
        """
        shape = pos.shape[:-1]
        pts = np.ascontiguousarray(pos, dtype=float).reshape(-1, pos.shape[-2], 3)
        r = np.empty(pts.shape[:2])
        g = np.empty((*pts.shape[:2], 2))
        shared = self.shared_req is not None
        required_heights(pts, float(self.origin[0]), float(self.origin[1]), float(self.cell), self.req, self.guide,
                         self.point_levels(pts.shape[1]), self.shared_req if shared else _NO_MAP,
                         self.shared_guide if shared else _NO_MAP, shared,
                         int(self.window[0]), int(self.window[1]), FLOOR_Z + self.clearance, MAX_SLOPE, r, g)
        return r.reshape(shape), g.reshape(*shape, 2)

    def height_rows(self, pos: np.ndarray, jac: np.ndarray,
                    required: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Linearized height constraints ``coef . dq >= lower``.

        pos: (M, P, 3) m, jac: (M, P, 3, n) m/rad; required: ``self.required(pos)`` when already known.
        Returns coef (M, P, n), lower (M, P) m.
        """
        r, g = self.required(pos) if required is None else required
        coef = jac[..., 2, :] - g[..., 0:1] * jac[..., 0, :] - g[..., 1:2] * jac[..., 1, :]
        return coef, r - pos[..., 2]

    def cliff_rows(self, pos: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows that keep a point over its free cells off the edge where its requirement steps up, while it is
        below that step: ``coef . dq >= lower`` with coef the distance's lateral gradient times the point's
        xy Jacobian, lower = CLIFF_MARGIN - distance. (Across such an edge a height row's slope promises too
        little: the step is a cliff, and the next linearization would find the point deep inside it.)

        pos: (M, P, 3) m, jac: (M, P, 3, n). Returns use (M, P) bool (where such a row applies), coef (M, P, n),
        lower (M, P)."""
        m, p = pos.shape[:2]
        if self.cliff_dist is None or self.cliff_dist.size == 0:
            return np.zeros((m, p), dtype=bool), np.zeros((m, p, jac.shape[-1])), np.zeros((m, p))
        # (the kernel writes every entry: zero where no row applies)
        use, coef, lower = np.empty((m, p), dtype=bool), np.empty((m, p, jac.shape[-1])), np.empty((m, p))
        w0, w1 = self.window if self.shared_req is not None else (0, 0)
        cliff_kernel(np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(jac, dtype=float), self.cliff_dist,
                     self.cliff_top, self.point_levels(p), float(self.origin[0]), float(self.origin[1]),
                     float(self.cell), int(w0), int(w1), CLIFF_TOL, CLIFF_MARGIN, use, coef, lower)
        return use, coef, lower

    def box_distance(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m) to the nearest box and its gradient, at points pos (..., 3).

        Returns sd (...) and n (..., 3); +inf and 0 when there are no boxes. Points farther than BOX_NEAR
        from the boxes' bounding box get the distance to that bounding box (a lower bound, far above any
        clearance), which saves the per-box work for most of a trajectory. (``obstacle_kernels.box_distances``)
        """
        if len(self.boxes) == 0:
            return np.full(pos.shape[:-1], np.inf), np.zeros(pos.shape)
        shape = pos.shape[:-1]
        pts = np.ascontiguousarray(pos, dtype=float).reshape(-1, 3)
        sd = np.empty(len(pts))
        n = np.empty((len(pts), 3))
        box_distances(pts, np.array(self.boxes, dtype=float), BOX_NEAR, sd, n)  # (a writable copy: one compilation)
        return sd.reshape(shape), n.reshape(*shape, 3)

    def box_rows(self, pos: np.ndarray, jac: np.ndarray,
                 distance: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Linearized box constraints ``coef . dq >= lower`` (M, P, n), (M, P) for the nearest box;
        distance: ``self.box_distance(pos)`` when already known."""
        sd, n = self.box_distance(pos) if distance is None else distance
        coef = np.einsum("mpk,mpkj->mpj", n, jac)
        return coef, self.clearance - sd


def picked_region(raw: HeightMap, grasp: np.ndarray, jaw_half_width: float) -> np.ndarray:
    """Cells of the object under the grasp (4, 4): its connected top face, grown by one cell for the edges.

    The top is the highest cell within 1.5 cm of the TCP (which is a little below it). The object lies
    between the jaws, so the face is searched only in the slab |(p - tcp) . x| < jaw_half_width across the
    grasp axis (x) and within OBJECT_RADIUS along it: a neighbour at the same height that touches the face
    in the height map (occlusion fill, a tilted camera) is not erased with it.
    Everything happens within OBJECT_RADIUS of the grasp, so it is worked out on that part of the map.
    """
    mask = np.zeros(raw.shape, dtype=bool)
    f = (grasp[:2, 3] - raw.origin) / raw.cell
    cell = (slice(int(np.floor(f[1])), int(np.ceil(f[1])) + 1), slice(int(np.floor(f[0])), int(np.ceil(f[0])) + 1))
    disk = _grow(cell, int(np.ceil(OBJECT_RADIUS / raw.cell)) + 3, raw.shape)
    if disk[0].start >= disk[0].stop or disk[1].start >= disk[1].stop:
        return mask
    mask[disk] = _picked_region_on(raw.crop(disk), grasp, jaw_half_width)
    return mask


def _picked_region_on(raw: HeightMap, grasp: np.ndarray, jaw_half_width: float) -> np.ndarray:
    """``picked_region`` on a map that holds the whole OBJECT_RADIUS disk around the grasp."""
    xy = grasp[:2, 3]
    iy, ix, inside = raw.index(xy[None])
    mask = np.zeros(raw.shape, dtype=bool)
    if not inside[0]:
        return mask
    top = float(raw.max_in_disk(xy[None], 0.015)[0])
    if top < grasp[2, 3] - 0.05:
        return mask  # nothing sensed at the grasp: nothing to remove
    X, Y = raw.cell_xy()
    dx, dy = X - xy[0], Y - xy[1]
    near = dx**2 + dy**2 <= OBJECT_RADIUS**2
    axis = grasp[:2, 0]
    jaws = near.copy()
    if np.linalg.norm(axis) > 0.3:
        axis = axis / np.linalg.norm(axis)
        across = np.abs(dx * axis[0] + dy * axis[1])
        between = across <= jaw_half_width
        if raw.top_xy is not None:
            # a cell on the jaw line also belongs when its highest sensed point is between the jaws (the rim
            # of an object the fingers go down beside); a neighbour's cell there has its points beyond
            tx, ty = raw.top_xy[..., 0] - xy[0], raw.top_xy[..., 1] - xy[1]
            with np.errstate(invalid="ignore"):
                between |= np.abs(tx * axis[0] + ty * axis[1]) <= jaw_half_width
        near &= between
        jaws &= across <= jaw_half_width + JAW_SHADOW
    band = near & (np.abs(raw.z - top) <= TOP_TOLERANCE)
    labels, _ = ndimage.label(band)
    r = 3
    window = labels[max(iy[0] - r, 0): iy[0] + r + 1, max(ix[0] - r, 0): ix[0] + r + 1]
    ids = window[window > 0]
    if len(ids) == 0:
        return mask
    mask = labels == np.bincount(ids).argmax()
    mask = ndimage.binary_dilation(mask, iterations=1) & near
    # the shadow the object casts (beside it, out to where the jaws go down) was filled from the object
    # itself: it goes too
    hidden = jaws & ~raw.observed
    grown = ndimage.binary_dilation(mask, iterations=1)
    labels, _ = ndimage.label(hidden | mask)
    ids = np.unique(labels[grown & (hidden | mask)])
    return mask | (np.isin(labels, ids[ids > 0]) & hidden)


def without_picked(raw: HeightMap, grasp: np.ndarray, jaw_half_width: float
                   ) -> tuple[HeightMap, np.ndarray, float]:
    """The raw map with the object under the grasp (4, 4) lowered to the floor around it, its cells, and
    that floor height (m; the lowest cell in a ring around the object, at most the TCP's height)."""
    region = picked_region(raw, grasp, jaw_half_width)
    z = raw.z.copy()
    floor = FLOOR_Z
    win = _window(region, 4)
    if win is not None:
        ring = ndimage.binary_dilation(region[win], iterations=3) & ~region[win]
        floor = float(np.min(z[win][ring])) if ring.any() else FLOOR_Z
    floor = min(floor, float(grasp[2, 3]))
    z[region] = floor
    return HeightMap(raw.origin, raw.cell, z, raw.observed), region, floor


@dataclass(frozen=True)
class Envelope:
    """The envelope of a raw map away from any grasp (the far disk, smoothed, plus the clearance) and its
    smoothed guide: the same for every candidate of a request, so computed once (``scene_envelope``); a
    candidate recomputes only the window around its grasp and picked object."""

    raw: HeightMap
    clearance: float
    env: np.ndarray  # (ny, nx) m
    guide: np.ndarray  # (ny, nx) m
    tops: np.ndarray  # (TOP_LEVELS, by, bx) m, the raw map's ``block_tops`` (bounds of every candidate's ground)
    sphere_reach: float = 0.0  # m, the robot's fine spheres' radius with the clearance
    sphere: np.ndarray | None = None  # (ny, nx) m, ``sphere_field`` of the raw map for that reach


def scene_envelope(raw: HeightMap, clearance: float, sphere_reach: float = 0.0) -> Envelope:
    env = raw.dilated(DILATE_FAR).smoothed(SMOOTH).z + clearance
    guide = HeightMap(raw.origin, raw.cell, env, raw.observed).smoothed(2 * EDGE).z
    field = sphere_field(raw.z, sphere_reach, raw.cell) if sphere_reach > 0 else None
    return Envelope(raw, clearance, env, guide, block_tops(raw.z), sphere_reach, field)


def _disk(hmap: HeightMap, xy: np.ndarray, radius: float) -> np.ndarray:
    """(ny, nx) bool: the cells whose centres are within ``radius`` m of xy (2,), worked out only over the
    disk's bounding box (the same test as over the whole map's ``cell_xy``)."""
    ny, nx = hmap.shape
    lo = np.floor((xy - radius - hmap.origin) / hmap.cell).astype(int) - 1
    hi = np.ceil((xy + radius - hmap.origin) / hmap.cell).astype(int) + 2
    x0, x1 = max(int(lo[0]), 0), min(int(hi[0]), nx)
    y0, y1 = max(int(lo[1]), 0), min(int(hi[1]), ny)
    mask = np.zeros((ny, nx), dtype=bool)
    if x0 < x1 and y0 < y1:
        xs = hmap.origin[0] + np.arange(x0, x1) * hmap.cell
        ys = hmap.origin[1] + np.arange(y0, y1) * hmap.cell
        mask[y0:y1, x0:x1] = (xs[None, :] - xy[0]) ** 2 + (ys[:, None] - xy[1]) ** 2 <= radius**2
    return mask


def _field_support(reach: float, cell: float) -> int:
    """Cells over which ``sphere_field`` reaches."""
    return int(np.ceil(reach / cell)) + 1


def _support(cell: float) -> int:
    """Cells over which the envelope's filters reach (dilation, smoothing, guide smoothing, erosion)."""
    return (int(np.ceil(DILATE_FAR / cell)) + int(round(SMOOTH / cell)) + int(round(2 * EDGE / cell)) + 2)


def _grow(window: tuple[slice, slice], grow: int, shape: tuple[int, int]) -> tuple[slice, slice]:
    """``window`` (row and column slices) grown by ``grow`` cells on every side, clipped to a map of shape."""
    return tuple(slice(max(0, w.start - grow), min(n, w.stop + grow)) for w, n in zip(window, shape, strict=True))


def _window(mask: np.ndarray, grow: int) -> tuple[slice, slice] | None:
    """Bounding box of mask's cells grown by ``grow`` cells, clipped to the map (None when mask is empty)."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    return _grow((slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1)), grow, mask.shape)


def build_obstacles(base: HeightMap, region: np.ndarray, grasp: np.ndarray, caps: np.ndarray,
                    boxes: np.ndarray, clearance: float, pick_radius: float,
                    envelope: Envelope | None = None, sphere_reach: float = 0.0,
                    robot_clearance: float | None = None, slides: np.ndarray | None = None,
                    starts: np.ndarray | None = None) -> ObstacleModel:
    """The obstacle model for a candidate whose TCP pose at the pick is ``grasp`` (4, 4).

    base, region: the map without the picked object and its cells (``without_picked``).
    caps: (P,) heights of the collision points at the nominal grasp, a little less.
    pick_radius: m, radius of the zone around the grasp where the smaller envelope applies and points may
    stay at their grasp height.
    envelope: ``scene_envelope`` of the raw map ``base`` was made from, with the same clearance: only the
    window around the grasp zone and the picked object is computed here, the rest is taken from it (the
    result is the same as without it). sphere_reach: m, the robot's fine spheres' radius with their
    clearance ``robot_clearance`` (0: no sphere field; the envelope's must be for the same reach). slides:
    (P,) bool, the points of the held object (they may slide on what it stands on); starts: (P, 2) m, the
    points' xy at the grasp: a held point's own cell there stays free (it starts there).
    """
    zone = _disk(base, grasp[:2, 3], pick_radius)
    caps = np.asarray(caps, float)
    boxes = np.asarray(boxes, float).reshape(-1, 6)
    lowest = float(base.z[region].min()) if region.any() else float(base.z.min())  # the picked object's floor
    if envelope is None:
        maps, guides, dists, tops = _envelope_maps(base, region, zone, caps, clearance, lowest, slides,
                                                   starts=_start_cells(base, starts))
        field = sphere_field(base.z, sphere_reach, base.cell)[None] if sphere_reach > 0 else None
        return ObstacleModel(origin=base.origin, cell=base.cell, req=maps, guide=guides, boxes=boxes,
                             clearance=clearance, ground=base.z, tops=block_tops(base.z), cliff_dist=dists,
                             cliff_top=tops,
                             robot_clearance=robot_clearance, sphere_reach=sphere_reach, sphere_own=field)
    if sphere_reach > 0 and envelope.sphere_reach != sphere_reach:
        raise ValueError("the envelope's sphere field is for another reach")
    inner = _window(zone | region, _support(base.cell))
    maps = guides = dists = cliffs = np.zeros((len(caps), 0, 0))
    lv = np.arange(len(caps))
    field = np.zeros((1, 0, 0)) if sphere_reach > 0 else None
    window = (0, 0)
    if inner is not None:
        # the window, computed on a crop that reaches the filters' support further (exact inside it)
        crop = _grow(inner, max(_support(base.cell), _field_support(sphere_reach, base.cell)), base.shape)
        inside = tuple(slice(i.start - c.start, i.stop - c.start) for i, c in zip(inner, crop, strict=True))
        cropped = base.crop(crop)
        *levels, lv = _envelope_maps(cropped, region[crop], zone[crop], caps, clearance, lowest, slides,
                                     per_point=False, starts=_start_cells(cropped, starts))
        # each level's window once (C-ordered, as the lookups take it); each point takes its level's
        maps, guides, dists, cliffs = (np.ascontiguousarray(a[(slice(None), *inside)]) for a in levels)
        if sphere_reach > 0:
            field = sphere_field(base.z[crop], sphere_reach, base.cell)[(None, *inside)]
        window = (inner[0].start, inner[1].start)
    return ObstacleModel(origin=base.origin, cell=base.cell, req=maps, guide=guides, boxes=boxes,
                         clearance=clearance, shared_req=envelope.env, shared_guide=envelope.guide, window=window,
                         ground=base.z, tops=envelope.tops, cliff_dist=dists, cliff_top=cliffs,
                         robot_clearance=robot_clearance,
                         sphere_reach=sphere_reach, sphere_own=field, sphere_shared=envelope.sphere, levels=lv)


def _start_cells(hmap: HeightMap, starts: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The (row, column) of each point's cell (P,) each, -1 off the map; None without ``starts``."""
    if starts is None:
        return None
    iy, ix, inside = hmap.index(np.asarray(starts, dtype=float).reshape(-1, 2))
    return np.where(inside, iy, -1), np.where(inside, ix, -1)


def _envelope_maps(base: HeightMap, region: np.ndarray, zone: np.ndarray, caps: np.ndarray, clearance: float,
                   lowest: float, slides: np.ndarray | None = None, per_point: bool = True,
                   starts: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, ...]:
    """Per collision point, the required-height map, its guide and its cliffs (distance, height) over ``base``
    (see ObstacleModel); lowest: m, the floor the picked object stands on; slides: (P,) bool, the held
    object's points. per_point False: the four per level of points that share them (L, ny, nx) and each
    point's level (P,) instead."""
    far = base.dilated(DILATE_FAR).z
    near = base.dilated(DILATE_NEAR).z
    env = HeightMap(base.origin, base.cell, np.where(zone, near, far), base.observed).smoothed(SMOOTH).z
    env = env + clearance
    # points at the same height that slide alike (the held object's bottom and its corners) have the same maps
    keys = np.column_stack([caps, slides]) if slides is not None else np.column_stack([caps, np.zeros(len(caps))])
    levels, point_level = np.unique(keys, axis=0, return_inverse=True)
    maps = np.empty((len(levels), *env.shape))
    dists, tops = np.zeros_like(maps), np.full_like(maps, -np.inf)
    for k, (cap, slide) in enumerate(levels):
        # the held object may slide on what it stands on (cells no higher than its bottom and the map's noise),
        # not into anything higher
        free = region | (zone & (base.z <= cap + (CAP_SLIDE if slide else 0.0)))
        if cap < lowest:
            # below the floor it stands on (the held object's bottom): the edge of its free cells is a cliff,
            # which it must not cut between waypoints: they shrink by a cell
            free = ndimage.binary_erosion(free, iterations=1)
        if slide and starts is not None:
            # (but a held point's own cell at the grasp: it starts there, resting where it lies)
            mine = (point_level.ravel() == k) & (starts[0] >= 0)
            free[starts[0][mine], starts[1][mine]] = True
        lowered = free & (env > cap)
        maps[k] = np.where(lowered, cap, env)
        # over the lowered cells: how far the nearest cell is where the requirement steps up, and how high
        step = ~lowered & (env > cap + CLIFF_TOL)
        if lowered.any() and step.any():
            # the distance everywhere off the steps (its gradient at the rim of the lowered cells is then the
            # true one), the step's height only over the lowered cells (where rows apply)
            dist, (sy, sx) = ndimage.distance_transform_edt(~step, return_indices=True)
            dists[k] = dist * base.cell
            tops[k] = np.where(lowered, env[sy, sx], -np.inf)
    guides = box_mean(maps, 2 * EDGE, base.cell)  # each level's guide, all in one filter call
    lv = point_level.ravel()
    if not per_point:
        return maps, guides, dists, tops, lv
    return maps[lv], guides[lv], dists[lv], tops[lv]
