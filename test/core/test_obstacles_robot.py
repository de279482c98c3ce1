"""The obstacle model's parts for the robot's spheres and the cliff rows (gomp_ros.core.obstacles), against brute force.

- ``sphere_field``: for every point of a cell, an upper bound of the exact requirement of a ball of ``reach``
  over the map's cells taken as columns (and exactly its largest value over the cell's square), never below
  the floor's FLOOR_Z + reach, equal to it over a bare floor;
- ``block_tops``: level 0 the block maxima, level k the maxima over the blocks within k (so at least every cell
  of them), for maps that are not whole blocks;
- ``ObstacleModel.cliff_rows`` on a synthetic candidate (a picked object's cells next to a tall neighbour, low
  caps, a held-object point that slides): rows only over a point's free cells while below the step, the stored
  distance that to the nearest step, the coefficient the distance's numeric gradient times the xy Jacobian.
"""

from __future__ import annotations

import numpy as np
import pytest

from gomp_ros.core.heightmap import FLOOR_Z, HeightMap
from gomp_ros.core.obstacles import CLIFF_MARGIN, CLIFF_TOL, ObstacleModel, block_tops, build_obstacles, sphere_field

CELL = 0.005


def exact_requirement(xy: np.ndarray, reach: float, z: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(N,) m, the lowest centre height of a ball of ``reach`` at xy (N, 2) clear of every cell of z (ny, nx)
    taken as a column (its square up to its height) and of the floor: max(FLOOR_Z + reach, h + sqrt(reach^2 -
    d^2) over the cells whose square is d < reach from the point)."""
    ny, nx = z.shape
    iy, ix = np.mgrid[0:ny, 0:nx]
    cx, cy = origin[0] + ix.ravel() * CELL, origin[1] + iy.ravel() * CELL
    gx = np.maximum(np.abs(xy[:, 0:1] - cx[None]) - CELL / 2, 0.0)
    gy = np.maximum(np.abs(xy[:, 1:2] - cy[None]) - CELL / 2, 0.0)
    d2 = gx * gx + gy * gy
    need = np.where(d2 < reach * reach, z.ravel()[None] + np.sqrt(np.maximum(reach * reach - d2, 0.0)), -np.inf)
    return np.maximum(FLOOR_Z + reach, need.max(axis=1))


def bumpy_map(seed: int, shape: tuple[int, int] = (14, 17)) -> np.ndarray:
    """(ny, nx) m: mostly floor, some cells a few mm to 10 cm up, one tall column at the map's edge."""
    rng = np.random.default_rng(seed)
    z = np.where(rng.random(shape) < 0.3, rng.uniform(0.0, 0.1, size=shape), FLOOR_Z)
    z[0, 5] = 0.2
    return z


# --- sphere_field ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("reach", [0.004, 0.017, 0.031])
def test_sphere_field_bounds_the_exact_requirement_everywhere_in_each_cell(reach: float) -> None:
    z = bumpy_map(0)
    origin = np.array([0.31, -0.07])
    field = sphere_field(z, reach, CELL)
    assert field.shape == z.shape
    rng = np.random.default_rng(1)
    ny, nx = z.shape
    # random points anywhere in the cells' squares, and each cell's corners
    f = np.column_stack([rng.uniform(-0.5, nx - 0.5, 20000), rng.uniform(-0.5, ny - 0.5, 20000)])
    xy = origin + f * CELL
    ix, iy = np.clip(np.rint(f[:, 0]).astype(int), 0, nx - 1), np.clip(np.rint(f[:, 1]).astype(int), 0, ny - 1)
    assert (field[iy, ix] >= exact_requirement(xy, reach, z, origin) - 1e-12).all()


@pytest.mark.parametrize("reach", [0.004, 0.017, 0.031])
def test_sphere_field_is_the_largest_requirement_over_the_cell(reach: float) -> None:
    """The largest exact requirement over a cell's square is met at its centre, an edge's midpoint or a corner
    (the nearest points to the other squares): the field is no looser than it has to be."""
    z = bumpy_map(2)
    origin = np.array([-0.2, 0.4])
    field = sphere_field(z, reach, CELL)
    ny, nx = z.shape
    iy, ix = (a.ravel() for a in np.mgrid[0:ny, 0:nx])
    centres = origin + np.column_stack([ix, iy]) * CELL
    offsets = np.array([(a, b) for a in (-0.5, 0.0, 0.5) for b in (-0.5, 0.0, 0.5)]) * CELL
    at = np.stack([exact_requirement(centres + o, reach, z, origin) for o in offsets])  # (9, cells)
    assert field[iy, ix] == pytest.approx(at.max(axis=0), abs=1e-12)


def test_sphere_field_is_the_floor_over_a_bare_floor_and_never_below_it() -> None:
    reach = 0.017
    bare = sphere_field(np.full((9, 11), FLOOR_Z), reach, CELL)
    assert np.array_equal(bare, np.full((9, 11), FLOOR_Z + reach))
    # a map below the floor (a noisy table) still asks for the floor
    assert np.array_equal(sphere_field(np.full((9, 11), FLOOR_Z - 0.01), reach, CELL), bare)
    field = sphere_field(bumpy_map(3), reach, CELL)
    assert (field >= FLOOR_Z + reach).all()
    # one raised cell: its own cell asks for its top plus the reach; a cell two away (a gap of one cell) less
    z = np.full((9, 11), FLOOR_Z)
    z[4, 5] = 0.05
    one = sphere_field(z, reach, CELL)
    assert one[4, 5] == pytest.approx(0.05 + reach)
    assert one[4, 7] == pytest.approx(0.05 + np.sqrt(reach**2 - CELL**2))
    assert one[4, 5 + int(np.ceil(reach / CELL)) + 1] == FLOOR_Z + reach  # out of reach


# --- block_tops ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("shape", "block"), [((13, 10), 4), ((16, 16), 4), ((7, 23), 3)])
def test_block_tops_are_the_maxima_over_blocks_and_their_neighbourhoods(shape: tuple[int, int], block: int) -> None:
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    z = rng.uniform(-0.01, 0.2, size=shape)
    levels = 4
    tops = block_tops(z, block, levels)
    by, bx = -(-shape[0] // block), -(-shape[1] // block)
    assert tops.shape == (levels, by, bx)
    assert np.isfinite(tops).all()  # blocks cut by the map's edge hold only the map's cells
    for jy in range(by):
        for jx in range(bx):
            cells = z[jy * block:(jy + 1) * block, jx * block:(jx + 1) * block]
            assert tops[0, jy, jx] == cells.max()
            for k in range(1, levels):
                near = z[max(jy - k, 0) * block:(jy + k + 1) * block, max(jx - k, 0) * block:(jx + k + 1) * block]
                assert tops[k, jy, jx] == near.max()  # (so at least every cell within k blocks)
    assert (np.diff(tops, axis=0) >= 0).all()


def test_block_tops_level_k_covers_every_cell_within_k_blocks_of_a_point() -> None:
    """What the kernels use it for: a point's block at level k bounds every cell within k * block cells."""
    rng = np.random.default_rng(4)
    z = rng.uniform(0.0, 0.1, size=(30, 26))
    z[rng.integers(30), rng.integers(26)] = 0.5
    block = 4
    tops = block_tops(z, block, 4)
    for _ in range(200):
        iy, ix = rng.integers(30), rng.integers(26)
        for k in range(1, 4):
            r = k * block
            near = z[max(iy - r, 0):iy + r + 1, max(ix - r, 0):ix + r + 1]
            assert tops[k, iy // block, ix // block] >= near.max()


# --- cliff rows ---------------------------------------------------------------------------------------------------

NX = NY = 60
ORIGIN = np.array([0.3525, -0.1475])  # cell centres 0.3525 .. 0.6475, -0.1475 .. 0.1475
FLOOR = 0.01
GRASP_XY = np.array([0.5, 0.0])
OBJECT = (0.48, 0.52, -0.03, 0.03)  # the picked object's cells (already at the floor in the base map)
NEIGHBOUR = (0.545, 0.615, -0.03, 0.03)  # 2.5 cm beyond the object, top 9 cm
NEIGHBOUR_TOP = 0.09
TCP_Z = 0.045
CAPS = np.array([TCP_Z - 0.002, FLOOR - 0.002])  # the TCP, the held object's bottom
SLIDES = np.array([False, True])
CLEARANCE = 0.01
PICK_RADIUS = 0.075


def cells_in(rect: tuple[float, float, float, float]) -> np.ndarray:
    x = ORIGIN[0] + np.arange(NX) * CELL
    y = ORIGIN[1] + np.arange(NY) * CELL
    x0, x1, y0, y1 = rect
    return ((y > y0) & (y < y1))[:, None] & ((x > x0) & (x < x1))[None, :]


def grasp_pose() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0])  # top-down, grasp axis x
    t[:3, 3] = [*GRASP_XY, TCP_Z]
    return t


def candidate(slides: np.ndarray | None = SLIDES) -> ObstacleModel:
    z = np.full((NY, NX), FLOOR)
    z[cells_in(NEIGHBOUR)] = NEIGHBOUR_TOP
    base = HeightMap(ORIGIN.copy(), CELL, z, np.ones((NY, NX), dtype=bool))
    return build_obstacles(base, cells_in(OBJECT), grasp_pose(), CAPS, np.zeros((0, 6)), CLEARANCE, PICK_RADIUS,
                           slides=slides)


@pytest.fixture(scope="module")
def obs() -> ObstacleModel:
    return candidate()


def cell_centres() -> np.ndarray:
    """(NY, NX, 2) m."""
    x = ORIGIN[0] + np.arange(NX) * CELL
    y = ORIGIN[1] + np.arange(NY) * CELL
    return np.stack(np.meshgrid(x, y), axis=-1)


def test_cliff_distance_is_the_distance_to_the_nearest_step(obs: ObstacleModel) -> None:
    """The distance to the nearest cell where a point's requirement steps up past its cap (0 on the steps),
    and over its lowered free cells (its requirement down at its cap) that cell's requirement (-inf
    elsewhere)."""
    assert obs.cliff_dist is not None and obs.cliff_top is not None
    assert obs.cliff_dist.shape == obs.req.shape == (len(CAPS), NY, NX)
    xy = cell_centres().reshape(-1, 2)
    for p, cap in enumerate(CAPS):
        req = obs.req[p].ravel()
        lowered = req == cap
        step = req > cap + CLIFF_TOL
        assert lowered.sum() >= 10 and step.any(), p  # the scene has cliffs for this point
        d = np.sqrt(((xy[lowered, None, :] - xy[None, step, :]) ** 2).sum(axis=-1))  # (lowered, steps)
        dist = obs.cliff_dist[p].ravel()
        assert dist[lowered] == pytest.approx(d.min(axis=1), abs=1e-12)
        off = ~lowered & ~step
        d_off = np.sqrt(((xy[off, None, :] - xy[None, step, :]) ** 2).sum(axis=-1))
        assert dist[off] == pytest.approx(d_off.min(axis=1), abs=1e-12)
        assert (dist[step] == 0).all()
        assert np.isneginf(obs.cliff_top[p].ravel()[~lowered]).all()
        # the top is the requirement at one of the nearest steps
        top = obs.cliff_top[p].ravel()[lowered]
        nearest = np.isclose(d, d.min(axis=1)[:, None], atol=1e-12)
        assert (np.isclose(req[step][None, :], top[:, None], atol=1e-12) & nearest).any(axis=1).all()
        assert (top > cap + CLIFF_TOL).all()


def test_cliff_rows_only_over_free_cells_below_the_step(obs: ObstacleModel) -> None:
    xy = cell_centres()[1:-1, 1:-1].reshape(-1, 2)  # (the border cells have no central difference)
    rng = np.random.default_rng(5)
    xy = xy + rng.uniform(-0.45, 0.45, size=xy.shape) * CELL  # anywhere in the cells
    n = len(xy)
    iy, ix = np.rint((xy[:, 1] - ORIGIN[1]) / CELL).astype(int), np.rint((xy[:, 0] - ORIGIN[0]) / CELL).astype(int)
    jac = rng.normal(size=(n, 2, 3, 6))
    for p in range(len(CAPS)):
        dist, top = obs.cliff_dist[p, iy, ix], obs.cliff_top[p, iy, ix]
        free = np.isfinite(top) & (dist > 0)
        below_z = np.where(free, top - CLIFF_TOL - 0.002, 0.02)  # below the step (anything elsewhere)
        above_z = np.where(free, top - CLIFF_TOL + 0.002, 0.02)  # about as high as it
        for z, expect in ((below_z, free), (above_z, np.zeros(n, dtype=bool)), (np.full(n, CAPS[p]), free)):
            pos = np.zeros((n, 2, 3))
            pos[:, p, :2], pos[:, p, 2] = xy, z
            pos[:, 1 - p] = [0.0, 0.0, 1.0]  # the other point far off the map
            use, _, _ = obs.cliff_rows(pos, jac)
            assert np.array_equal(use[:, p], expect), p
            assert not use[:, 1 - p].any()
        assert free.sum() >= 10


def test_cliff_row_is_the_distance_gradient_times_the_xy_jacobian(obs: ObstacleModel) -> None:
    rng = np.random.default_rng(6)
    for p in range(len(CAPS)):
        iy, ix = np.nonzero(np.isfinite(obs.cliff_top[p][1:-1, 1:-1]) & (obs.cliff_dist[p][1:-1, 1:-1] > 0))
        iy, ix = iy + 1, ix + 1
        off = rng.uniform(-0.45, 0.45, size=(len(iy), 2)) * CELL
        xy = ORIGIN + np.column_stack([ix, iy]) * CELL + off
        n = len(xy)
        pos = np.zeros((n, 2, 3))
        pos[:, 1 - p] = [0.0, 0.0, 1.0]
        pos[:, p, :2], pos[:, p, 2] = xy, CAPS[p]
        jac = rng.normal(size=(n, 2, 3, 6))
        use, coef, lower = obs.cliff_rows(pos, jac)
        assert use[:, p].all()
        # the distance map's numeric gradient (central differences) at the point's cell
        gy_map, gx_map = np.gradient(obs.cliff_dist[p], CELL)
        gx, gy = gx_map[iy, ix], gy_map[iy, ix]
        expect = gx[:, None] * jac[:, p, 0, :] + gy[:, None] * jac[:, p, 1, :]
        assert coef[:, p] == pytest.approx(expect, abs=1e-12)
        # the row keeps the point CLIFF_MARGIN from the step: lower is the margin less the distance at the point
        dist = obs.cliff_dist[p, iy, ix] + gx * off[:, 0] + gy * off[:, 1]
        assert lower[:, p] == pytest.approx(CLIFF_MARGIN - dist, abs=1e-12)


def test_cliff_rows_point_away_from_the_step_across_the_free_cells(obs: ObstacleModel) -> None:
    """Along the grasp's row of cells (y = 0) the nearest step of both points is straight along +x (the
    neighbour's face): in every cell of a point's free band before it (up to 5 cells from the step) the row's
    gradient must point along -x, away from the step (moving towards the step brings the distance down). For the
    TCP the band is 3 cells wide, between the neighbour and the bin floor it may go down to (cells that are
    neither free nor a step)."""
    iy = int(np.rint((0.0 - ORIGIN[1]) / CELL))
    grasp = int(np.rint((GRASP_XY[0] - ORIGIN[0]) / CELL))
    jac = np.zeros((1, 2, 3, 2))
    jac[0, :, 0, 0] = jac[0, :, 1, 1] = 1.0  # joint 0 moves the point along x, joint 1 along y
    for p in range(len(CAPS)):
        # the point's step along +x from the grasp: at the neighbour's face, or the cell before it (the held
        # object's free cells shrink by a cell)
        face = grasp + int(np.argmax(obs.req[p, iy, grasp:] > CAPS[p] + CLIFF_TOL))
        assert face > grasp and cells_in(NEIGHBOUR)[iy, face:face + 2].any()
        band = [ix for ix in range(face - 5, face) if np.isfinite(obs.cliff_top[p, iy, ix])]
        assert len(band) >= 3
        for ix in band:
            assert obs.cliff_dist[p, iy, ix] == pytest.approx((face - ix) * CELL)
            pos = np.zeros((1, 2, 3))
            pos[0, 1 - p] = [0.0, 0.0, 1.0]
            pos[0, p] = [ORIGIN[0] + ix * CELL, ORIGIN[1] + iy * CELL, CAPS[p]]
            use, coef, _ = obs.cliff_rows(pos, jac)
            assert use[0, p]
            assert coef[0, p, 0] < 0, (f"point {p}, {face - ix} cells before the step: the row's x gradient is "
                                       f"{coef[0, p, 0]:+.2f} (towards the step)")


def test_the_held_objects_point_slides_so_its_free_cells_grow() -> None:
    """With ``slides`` the held object's bottom may move over the floor it stands on (within CAP_SLIDE):
    its free cells (where it has cliff rows) hold more than the picked object's own."""
    sliding, fixed = candidate(SLIDES), candidate(np.array([False, False]))
    free_sliding, free_fixed = sliding.cliff_dist[1] > 0, fixed.cliff_dist[1] > 0
    assert (free_fixed <= free_sliding).all()
    assert free_sliding.sum() > free_fixed.sum()
    # the TCP's point does not slide: the same either way
    assert np.array_equal(sliding.cliff_dist[0], fixed.cliff_dist[0])


def test_no_cliffs_no_rows() -> None:
    model = ObstacleModel(origin=np.zeros(2), cell=CELL, req=np.zeros((1, 4, 4)), guide=np.zeros((1, 4, 4)),
                          boxes=np.zeros((0, 6)), clearance=0.0)
    pos, jac = np.zeros((3, 1, 3)), np.ones((3, 1, 3, 6))
    use, coef, lower = model.cliff_rows(pos, jac)
    assert not use.any() and (coef == 0).all() and (lower == 0).all()
