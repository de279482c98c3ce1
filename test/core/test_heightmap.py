"""Height map from a depth image (gomp_ros.core.heightmap), on depth images rendered analytically.

The scene: a flat floor at z = 0 and a 10 x 10 x 10 cm box centred at (0.5, 0, 0.05), seen by a pinhole
camera 0.8 m up, straight down or tilted by 15 degrees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from gomp_ros.core.geometry import rot_x, rot_y
from gomp_ros.core.heightmap import FLOOR_Z, HeightMap, MapCache, build_height_map, grey_dilation
from gomp_ros.core.results import InvalidInput

BOX_LO = np.array([0.45, -0.05, 0.0])
BOX_HI = np.array([0.55, 0.05, 0.10])
BOX_TOP = 0.10
HEIGHT = 0.8  # m, camera above the floor
W, H = 320, 240
FX, FY = 300.0, 250.0  # px: 2.7 and 3.2 mm per pixel on the floor, finer than the 5 mm cells
TILT = math.radians(15.0)


def intrinsics() -> np.ndarray:
    return np.array([[FX, 0.0, (W - 1) / 2], [0.0, FY, (H - 1) / 2], [0.0, 0.0, 1.0]])


def camera_pose(tilt: float = 0.0) -> np.ndarray:
    """Optical frame (z forward, x right, y down) in base_link, looking down at the floor under the box
    centre; tilted about base y so that the camera sits on the -x side of the box."""
    t = np.eye(4)
    t[:3, :3] = rot_y(-tilt) @ rot_x(math.pi)
    t[:3, 3] = [0.5 - HEIGHT * math.tan(tilt), 0.0, HEIGHT]
    return t


def render_depth(k: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Depth (H, W) m along the optical axis: each pixel's ray hits the box (slab test) or the floor."""
    vv, uu = np.mgrid[0:H, 0:W]
    ray_opt = np.stack([(uu - k[0, 2]) / k[0, 0], (vv - k[1, 2]) / k[1, 1], np.ones((H, W))], axis=-1)
    d = ray_opt.reshape(-1, 3) @ pose[:3, :3].T  # scaled so that the parameter t is the depth
    eye = pose[:3, 3]
    t_floor = np.full(len(d), np.inf)
    down = d[:, 2] < 0
    t_floor[down] = -eye[2] / d[down, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (BOX_LO - eye) / d, (BOX_HI - eye) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_near <= t_far) & (t_far > 0)
    t = np.where(hit, np.minimum(np.maximum(t_near, 0.0), t_floor), t_floor)
    return t.reshape(H, W)


def at(hm: HeightMap, x: float, y: float) -> tuple[float, bool]:
    """Height and observed flag of the cell nearest (x, y); the point must be on the map."""
    iy, ix, inside = hm.index(np.array([[x, y]]))
    assert inside[0], (x, y)
    return float(hm.z[iy[0], ix[0]]), bool(hm.observed[iy[0], ix[0]])


@pytest.fixture(scope="module")
def straight() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k, pose = intrinsics(), camera_pose()
    return render_depth(k, pose), k, pose


@pytest.fixture(scope="module")
def straight_map(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> HeightMap:
    return build_height_map(*straight)


def test_rendered_depth_is_what_the_scene_says(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, _, _ = straight
    assert depth[H // 2, W // 2] == pytest.approx(HEIGHT - BOX_TOP)
    assert depth[0, 0] == pytest.approx(HEIGHT)
    np.testing.assert_allclose(np.unique(np.round(depth, 9)), [HEIGHT - BOX_TOP, HEIGHT])
    # the box top: 10 cm seen from 0.7 m is about 43 x 36 px
    assert 40 * 33 < np.sum(depth < HEIGHT - 0.05) < 46 * 39


def test_raw_map_heights(straight_map: HeightMap) -> None:
    hm = straight_map
    assert hm.cell == pytest.approx(0.005)
    z, seen = at(hm, 0.5, 0.0)
    assert seen and z == pytest.approx(BOX_TOP, abs=0.002)
    for x, y in [(0.3, 0.0), (0.7, 0.15), (0.5, -0.2), (0.25, 0.25)]:
        z, seen = at(hm, x, y)
        assert seen and z == pytest.approx(0.0, abs=0.002), (x, y)
    # the whole box top and nothing well outside the box
    X, Y = hm.cell_xy()
    top = (np.abs(X - 0.5) < 0.04) & (np.abs(Y) < 0.04)
    away = (np.abs(X - 0.5) > 0.06) | (np.abs(Y) > 0.06)
    assert np.all(np.abs(hm.z[top] - BOX_TOP) < 0.002)
    assert np.all(np.abs(hm.z[away]) < 0.002)
    assert np.all(np.isfinite(hm.z))
    # the edges are where they are, in x and in y, to about a cell
    for dx, dy in [(1, 0), (-1, 0), (0, 1), (0, -1)]:
        assert at(hm, 0.5 + 0.045 * dx, 0.045 * dy)[0] == pytest.approx(BOX_TOP, abs=0.002), (dx, dy)
        assert at(hm, 0.5 + 0.058 * dx, 0.058 * dy)[0] == pytest.approx(0.0, abs=0.002), (dx, dy)


def test_each_observed_cell_knows_where_its_highest_point_is(straight_map: HeightMap) -> None:
    hm = straight_map
    top = hm.top_xy
    assert top is not None and top.shape == (*hm.shape, 2)
    seen = hm.observed
    assert np.all(np.isfinite(top[seen])) and np.all(np.isnan(top[~seen]))
    # the point lies in its own cell
    X, Y = hm.cell_xy()
    assert np.all(np.abs(top[seen][:, 0] - X[seen]) <= hm.cell / 2 + 1e-9)
    assert np.all(np.abs(top[seen][:, 1] - Y[seen]) <= hm.cell / 2 + 1e-9)
    # in a cell on the box's edge the highest point is on the box (within 5 cm of its centre), not the floor
    edge = seen & (np.abs(hm.z - BOX_TOP) < 0.002) & (np.abs(X - 0.5) > 0.045)
    assert edge.any()
    assert np.all(np.abs(top[edge][:, 0] - 0.5) <= 0.05 + 1e-9)
    # a crop keeps them
    window = (slice(3, 20), slice(5, 30))
    np.testing.assert_array_equal(hm.crop(window).top_xy, top[window])


def test_map_covers_the_image_footprint(straight_map: HeightMap) -> None:
    X, Y = straight_map.cell_xy()
    half_x, half_y = HEIGHT * (W / 2) / FX, HEIGHT * (H / 2) / FY
    assert X.min() < 0.5 - half_x + 0.01 and X.max() > 0.5 + half_x - 0.01
    assert Y.min() < -half_y + 0.01 and Y.max() > half_y - 0.01


def test_dropouts_are_filled(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    depth = depth.copy()
    rng = np.random.default_rng(3)
    depth[rng.random(depth.shape) < 0.2] = np.nan  # scattered dropouts
    depth[150:170, 40:60] = np.nan  # a hole in the floor (about 5 x 5 cm)
    depth[112:128, 152:168] = np.nan  # a hole in the box top (about 3.7 cm square)
    depth[10, 10] = np.inf
    depth[11, 11] = 0.0
    hm = build_height_map(depth, k, pose)
    assert np.all(np.isfinite(hm.z))
    # the floor hole, centred on pixel (160, 50)
    x_floor = 0.5 + (50 - k[0, 2]) / FX * HEIGHT
    y_floor = -(160 - k[1, 2]) / FY * HEIGHT
    z, seen = at(hm, x_floor, y_floor)
    assert not seen and z == pytest.approx(0.0, abs=0.002)
    # the box-top hole: filled from its neighbours, all at the box top
    z, seen = at(hm, 0.5, 0.0)
    assert not seen and z == pytest.approx(BOX_TOP, abs=0.002)
    z, _ = at(hm, 0.3, 0.05)
    assert z == pytest.approx(0.0, abs=0.002)


def test_dilated_is_an_upper_envelope_reaching_r_from_the_edge(straight_map: HeightMap) -> None:
    hm = straight_map
    r = 0.03
    d = hm.dilated(r)
    assert d.shape == hm.shape
    assert np.all(d.z >= hm.z)
    # straight out from the +x face: raised up to r from it, not beyond
    assert at(hm, 0.55 + r - hm.cell, 0.0)[0] < 0.002
    assert at(d, 0.55 + r - hm.cell, 0.0)[0] == pytest.approx(BOX_TOP, abs=1e-9)
    assert at(d, 0.55 + r + 2 * hm.cell, 0.0)[0] < 0.002
    assert at(d, 0.5, -0.05 - r + hm.cell)[0] == pytest.approx(BOX_TOP, abs=1e-9)
    # a disk, not a square: diagonally off the corner it reaches about r, not r * sqrt(2)
    assert at(d, 0.55 + 0.5 * r, 0.05 + 0.5 * r)[0] == pytest.approx(BOX_TOP, abs=1e-9)
    assert at(d, 0.55 + 0.9 * r, 0.05 + 0.9 * r)[0] < 0.002
    assert hm.dilated(0.0) is hm


def test_smoothed_stays_within_the_input_range(straight_map: HeightMap) -> None:
    hm = straight_map
    s = hm.smoothed(0.02)
    assert s.shape == hm.shape
    assert np.all(s.z >= hm.z.min() - 1e-12)
    assert np.all(s.z <= hm.z.max() + 1e-12)
    # it does smooth: the step at the box edge becomes a ramp
    edge = at(s, 0.55, 0.0)[0]
    assert 0.01 < edge < 0.09
    assert at(s, 0.5, 0.0)[0] == pytest.approx(BOX_TOP, abs=1e-9)
    assert at(s, 0.3, 0.0)[0] == pytest.approx(0.0, abs=1e-9)


def test_too_few_valid_pixels(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    sparse = np.full_like(depth, np.nan)
    keep = np.random.default_rng(1).choice(depth.size, size=int(0.005 * depth.size), replace=False)
    sparse.flat[keep] = depth.flat[keep]
    with pytest.raises(InvalidInput, match="valid pixels"):
        build_height_map(sparse, k, pose)
    # 2% valid is enough
    enough = np.full_like(depth, np.nan)
    keep = np.random.default_rng(1).choice(depth.size, size=int(0.02 * depth.size), replace=False)
    enough.flat[keep] = depth.flat[keep]
    assert np.all(np.isfinite(build_height_map(enough, k, pose).z))


def test_all_invalid_depth(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    with pytest.raises(InvalidInput):
        build_height_map(np.zeros_like(depth), k, pose)


@pytest.mark.parametrize("which", [(0, 0), (1, 1)])
def test_zero_focal_length(straight: tuple[np.ndarray, np.ndarray, np.ndarray], which: tuple[int, int]) -> None:
    depth, k, pose = straight
    k = k.copy()
    k[which] = 0.0
    with pytest.raises(InvalidInput, match="intrinsics"):
        build_height_map(depth, k, pose)


def test_tilted_camera_occlusion_shadow_is_bounded_by_visibility() -> None:
    k, pose = intrinsics(), camera_pose(TILT)
    hm = build_height_map(render_depth(k, pose), k, pose)
    eye = pose[:3, 3]
    # the box top and the floor are still where they are
    assert at(hm, 0.5, 0.0)[0] == pytest.approx(BOX_TOP, abs=0.002)
    assert at(hm, 0.7, 0.0)[0] == pytest.approx(0.0, abs=0.002)
    X, Y = hm.cell_xy()
    # the camera sees the -x side face too; each cell keeps its highest point, so the cells of that face are
    # as high as the top
    footprint = (X >= BOX_LO[0]) & (X <= BOX_HI[0]) & (np.abs(Y) <= BOX_HI[1])
    assert footprint.sum() >= 300
    assert np.all(hm.z[footprint] > BOX_TOP - 0.002)
    # behind the far (+x) top edge the camera sees nothing for about 10 cm * tan(angle of the grazing ray)
    slope = (BOX_HI[0] - eye[0]) / (eye[2] - BOX_TOP)  # horizontal m per vertical m of the grazing ray
    shadow = BOX_TOP * slope
    assert 0.03 < shadow < 0.045
    behind = X - BOX_HI[0]
    in_shadow = (~hm.observed) & (np.abs(Y) < 0.04) & (behind > 0.0) & (behind < shadow)
    assert in_shadow.sum() >= 20
    # every unseen cell stays within what was seen, and above the true surface (the floor)
    assert np.all(hm.z[~hm.observed] <= BOX_TOP + 1e-9)
    assert np.all(hm.z >= 0.0)
    # the grazing ray passes over a shadow cell at BOX_TOP - behind / slope: space carving bounds the cell
    # by about that (up to a cell and a half of sampling), instead of the 10 cm a plain fill gives
    far = in_shadow & (behind > 0.015)
    assert far.any()
    assert np.all(hm.z[far] < 0.08)
    grazing = BOX_TOP - np.maximum(behind - 1.5 * hm.cell, 0.0) / slope
    assert np.all(hm.z[in_shadow] <= grazing[in_shadow] + 1e-9)
    # and it falls off away from the box
    near = in_shadow & (behind < 0.008)
    assert hm.z[far].mean() < hm.z[near].mean()


def test_max_in_disk_is_the_highest_cell_whose_nearest_corner_is_within_the_radius() -> None:
    rng = np.random.default_rng(8)
    cell = 0.005
    z = rng.uniform(0.0, 0.2, (23, 31))
    hm = HeightMap(np.array([0.1, -0.2]), cell, z, np.ones(z.shape, dtype=bool))
    xy = hm.origin + rng.uniform(-0.03, 0.18, (40, 2))  # some near or off the edges of the map
    radius = 0.0137
    got = hm.max_in_disk(xy, radius)
    iy, ix = np.mgrid[0: z.shape[0], 0: z.shape[1]]
    for p, value in zip(xy, got, strict=True):
        f = (p - hm.origin) / cell
        # every cell whose square (side one cell, centred on the cell) comes within the radius of p
        gap = np.hypot(np.maximum(np.abs(ix - f[0]) - 0.5, 0.0), np.maximum(np.abs(iy - f[1]) - 0.5, 0.0))
        near = gap * cell <= radius
        # (the disk of cells is centred on the point's nearest cell, whose offsets reach the radius)
        reach = np.hypot(iy - np.clip(np.rint(f[1]), 0, z.shape[0] - 1),
                         ix - np.clip(np.rint(f[0]), 0, z.shape[1] - 1)) * cell <= radius + 1e-12
        cells = z[near & reach]
        assert value == (max(FLOOR_Z, cells.max()) if len(cells) else FLOOR_Z)
    assert np.all(hm.max_in_disk(np.array([[5.0, 5.0]]), radius) == FLOOR_Z)  # off the map


@pytest.mark.parametrize("tilt", [0.0, TILT])
def test_each_cell_holds_the_highest_of_its_back_projected_pixels(tilt: float) -> None:
    """The compiled back-projection and max-pooling against the pinhole model written out in numpy: every
    cell's height is the highest of the pixels that fall in it, and a cell is observed exactly when one does."""
    k, pose = intrinsics(), camera_pose(tilt)
    depth = render_depth(k, pose)
    depth[::7, ::5] = np.nan  # dropouts
    hm = build_height_map(depth, k, pose)
    vv, uu = np.nonzero(np.isfinite(depth))
    z = depth[vv, uu]
    opt = np.stack([(uu - k[0, 2]) * z / k[0, 0], (vv - k[1, 2]) * z / k[1, 1], z], axis=1)
    pts = opt @ pose[:3, :3].T + pose[:3, 3]
    ix = np.rint((pts[:, 0] - hm.origin[0]) / hm.cell).astype(int)
    iy = np.rint((pts[:, 1] - hm.origin[1]) / hm.cell).astype(int)
    on = (ix >= 0) & (ix < hm.shape[1]) & (iy >= 0) & (iy < hm.shape[0])
    ref = np.full(hm.shape, -np.inf)
    np.maximum.at(ref, (iy[on], ix[on]), pts[on, 2])
    # a point within 1e-9 of a cell's edge may fall on either side of it in either computation: the cells
    # around such points are left out (the rest is most of the map)
    edge = (np.abs((pts[:, :2] - hm.origin) / hm.cell % 1.0 - 0.5) < 1e-9).any(axis=1) & on
    unsure = np.zeros(hm.shape, dtype=bool)
    unsure[iy[edge], ix[edge]] = True
    unsure = ndimage.binary_dilation(unsure)
    sure = ~unsure
    assert sure.mean() > 0.5
    assert np.array_equal(hm.observed[sure], np.isfinite(ref)[sure])
    both = sure & hm.observed
    assert np.allclose(hm.z[both], np.maximum(ref[both], FLOOR_Z), atol=1e-12)


def test_a_big_image_gives_the_map_of_its_pixels() -> None:
    """An image with more valid pixels than the extent is taken from (PERCENTILE_POINTS) still covers its
    whole footprint and holds the same heights as the image at a quarter of the pixels."""
    from gomp_ros.core.heightmap import PERCENTILE_POINTS

    k, pose = intrinsics(), camera_pose()
    small = render_depth(k, pose)
    big = np.kron(small, np.ones((2, 2)))
    kb = k.copy()
    kb[:2] *= 2
    kb[:2, 2] += 0.5  # pixel centres of the doubled image
    assert np.isfinite(big).sum() > PERCENTILE_POINTS
    a, b = build_height_map(small, k, pose), build_height_map(big, kb, pose)
    assert np.all(np.abs(a.origin - b.origin) < 2 * a.cell)
    box_top, observed = at(b, 0.5, 0.0)
    assert observed and box_top == pytest.approx(BOX_TOP, abs=1e-9)
    floor, _ = at(b, 0.5 + 0.1, 0.1)
    assert floor == pytest.approx(0.0, abs=1e-9)


def test_the_map_cache_builds_an_image_once_and_tells_images_apart(
        straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    maps = MapCache(size=2)
    first = maps.build(depth, k, pose)
    assert maps.hits == 0
    np.testing.assert_array_equal(first.z, build_height_map(depth, k, pose).z)
    # the same image again, as another array (a request decodes its image anew): the same map, not rebuilt
    assert maps.build(depth.copy(), k, pose) is first and maps.hits == 1
    # one pixel changed, other intrinsics, another camera pose, another dtype: each a map of its own
    other = depth.copy()
    other[10, 10] += 0.01
    assert maps.build(other, k, pose) is not first
    shifted = pose.copy()
    shifted[0, 3] += 0.001
    for args in ((depth, k * 1.001, pose), (depth, k, shifted), (depth.astype(np.float64), k, pose)):
        assert maps.build(*args) is not first
    assert maps.hits == 1
    # the oldest went (two are kept)
    assert maps.build(depth, k, pose) is not first


def test_the_map_cache_takes_pixels_without_a_return_as_part_of_the_image(
        straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    holes = depth.copy()
    holes[::7, ::5] = np.nan  # no return there
    maps = MapCache()
    first = maps.build(holes, k, pose)
    assert maps.build(holes.copy(), k, pose) is first and maps.hits == 1
    # the same holes elsewhere are another image; the image changed in place after it was mapped is too
    moved = depth.copy()
    moved[1::7, ::5] = np.nan
    assert maps.build(moved, k, pose) is not first
    holes[0, 0] = 0.5
    assert maps.build(holes, k, pose) is not first and maps.hits == 1


def test_the_map_cache_keeps_no_invalid_image(straight: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    depth, k, pose = straight
    maps = MapCache()
    bad = np.full_like(depth, np.nan)
    for _ in range(2):
        with pytest.raises(InvalidInput):
            maps.build(bad, k, pose)
    assert maps.hits == 0


@pytest.mark.parametrize("seed", range(4))
def test_grey_dilation_gives_scipys_numbers_for_disks_and_rounded_squares(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(25):
        ny, nx = (int(n) for n in rng.integers(1, 40, 2))
        z = rng.normal(0.05, 0.05, (ny, nx)) * (rng.random((ny, nx)) < 0.7)
        r = float(rng.uniform(0.0, 6.0))
        half = int(np.ceil(r))
        yy, xx = np.mgrid[-half: half + 1, -half: half + 1]
        disk = yy**2 + xx**2 <= r * r + 1e-9
        for mode, cval in (("nearest", 0.0), ("constant", -0.2)):
            assert np.array_equal(grey_dilation(z, disk, None, mode, cval),
                                  ndimage.maximum_filter(z, footprint=disk, mode=mode, cval=cval))
        # a structure falling with the distance to the centre square (as the robot's sphere field has)
        gap = np.maximum(np.abs(np.arange(-half, half + 1)) - 1, 0) * 0.005
        d2 = gap[:, None] ** 2 + gap[None, :] ** 2
        reach = 0.005 * max(r, 0.5)
        fp = d2 < reach**2
        structure = np.where(fp, np.sqrt(np.maximum(reach**2 - d2, 0.0)), 0.0)
        want = ndimage.grey_dilation(z, footprint=fp, structure=structure, mode="constant", cval=FLOOR_Z)
        assert np.array_equal(grey_dilation(z, fp, structure, "constant", FLOOR_Z), want)


def test_grey_dilation_leaves_other_footprints_to_scipy() -> None:
    z = np.random.default_rng(9).normal(size=(12, 15))
    ring = np.ones((3, 3), dtype=bool)
    ring[1, 1] = False  # not one run about the centre
    for fp in (ring, np.eye(3, dtype=bool), np.ones((2, 3), dtype=bool)):
        want = ndimage.maximum_filter(z, footprint=fp, mode="nearest")
        assert np.array_equal(grey_dilation(z, fp, None, "nearest"), want)
    square = np.ones((3, 3), dtype=bool)
    want = ndimage.maximum_filter(z, footprint=square, mode="reflect")
    assert np.array_equal(grey_dilation(z, square, None, "reflect"), want)
