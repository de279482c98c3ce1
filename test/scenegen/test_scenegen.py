"""Synthetic scenes (gomp_ros.scenegen): depth against known geometry, candidates, params, JSON, the tool.

Expected values come from hand-computed geometry or from independent code in this file (scipy rotations,
brute-force ray marching, back-projection), not from the functions under test.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from gomp_ros.bags.bagio import BagError, bag_info
from gomp_ros.core.params import load_params_file
from gomp_ros.scenegen import (
    BASE_FRAME,
    OPTICAL_FRAME,
    UR_JOINTS,
    Bin,
    Box,
    Intrinsics,
    SceneError,
    SceneSpec,
    SceneTruth,
    decode_depth,
    encode_depth,
    generate,
    heights,
    load_scene,
    load_scene_spec,
    look_at,
    matrix_to_pose,
    raycast,
    render_depth,
    render_scene_depth,
    save_scene,
    scene_suite,
    write_params,
    write_scene,
)

ROOT = Path(__file__).resolve().parents[2]
SUITE = scene_suite()
SPECS = {spec.name: spec for spec in SUITE}
SUITE_IDS = [spec.name for spec in SUITE]
DOWN = np.array([0.0, 0.0, -1.0])


# ----------------------------------------------------------------------------------------------------
# Independent helpers


def _matrix(pose: tuple[float, ...]) -> np.ndarray:
    """(x, y, z, qx, qy, qz, qw) -> 4x4, with scipy (not the module's pose_to_matrix)."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(pose[3:]).as_matrix()
    t[:3, 3] = pose[:3]
    return t


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _back_project(truth: SceneTruth, depth: np.ndarray) -> np.ndarray:
    """(h, w, 3) world points of every pixel centre at its depth (optical z), pinhole model by hand."""
    intr = truth.intrinsics
    u, v = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    optical = np.stack([(u - intr.cx) / intr.fx * depth, (v - intr.cy) / intr.fy * depth, depth], axis=-1)
    cam = _matrix(truth.camera_pose)
    return optical @ cam[:3, :3].T + cam[:3, 3]


def _away_from_edges(truth: SceneTruth, x: np.ndarray, y: np.ndarray, radius: float = 0.003) -> np.ndarray:
    """Points whose true height is the same everywhere within ``radius`` (8 directions): not at a step."""
    h0 = truth.true_height(x, y)
    ok = np.ones(np.shape(x), dtype=bool)
    for angle in np.arange(8) * (math.pi / 4):
        h = truth.true_height(x + radius * math.cos(angle), y + radius * math.sin(angle))
        ok &= np.abs(h - h0) < 1e-9
    return ok


def _camera_tilt(truth: SceneTruth) -> float:
    """rad, angle of the optical axis from straight down."""
    z = _matrix(truth.camera_pose)[:3, 2]
    return math.acos(float(np.clip(z @ DOWN, -1.0, 1.0)))


def _hand_made_truth(objects: tuple[Box, ...], camera: np.ndarray, intr: Intrinsics) -> SceneTruth:
    """A scene of ``objects`` on the table; both bins are far outside the camera's view."""
    return SceneTruth(
        name="hand_made",
        seed=0,
        pick_bin=Bin((5.0, 5.0), (0.3, 0.2), 0.1),
        place_bin=Bin((-5.0, 5.0), (0.3, 0.2), 0.1),
        objects=objects,
        camera_pose=matrix_to_pose(camera),
        intrinsics=intr,
        candidates=(),
        requests=((),),
        place_pose=(-5.0, 5.0, 0.3, 1.0, 0.0, 0.0, 0.0),
        object_extent=0.05,
    )


# A straight-down camera 0.7321 m above the table over a 0.0834 m box: the top is 0.6487 m away, which 16UC1
# rounds to 649 mm (truncation would give 648). The image centre pixel (32, 24) looks straight down.
CAM_HEIGHT = 0.7321
BOX_HEIGHT = 0.0834
CAM_XY = (0.52, -0.13)
SMALL_INTR = Intrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)


def _single_box_truth() -> SceneTruth:
    box = Box((CAM_XY[0] + 0.004, CAM_XY[1] - 0.003, 0.5 * BOX_HEIGHT), (0.09, 0.05, BOX_HEIGHT), yaw=0.4)
    camera = look_at((*CAM_XY, CAM_HEIGHT), (*CAM_XY, 0.0), (1.0, 0.0, 0.0))
    return _hand_made_truth((box,), camera, SMALL_INTR)


# ----------------------------------------------------------------------------------------------------
# Depth rendering against known geometry


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_single_box_centre_pixel_depth(encoding: str) -> None:
    truth = _single_box_truth()
    data, step = encode_depth(render_depth(truth), encoding)  # type: ignore[arg-type]
    bpp = 4 if encoding == "32FC1" else 2
    assert step == SMALL_INTR.width * bpp
    assert len(data) == step * SMALL_INTR.height
    depth = decode_depth(data, encoding, SMALL_INTR.width, SMALL_INTR.height, step)
    assert depth.shape == (48, 64)
    top, table = CAM_HEIGHT - BOX_HEIGHT, CAM_HEIGHT
    if encoding == "32FC1":
        assert depth[24, 32] == pytest.approx(top, abs=1e-6)
        assert depth[0, 0] == pytest.approx(table, abs=1e-6)
    else:
        assert depth[24, 32] == pytest.approx(0.649, abs=1e-9)
        assert depth[0, 0] == pytest.approx(0.732, abs=1e-9)


def test_depth_is_optical_z_not_ray_length() -> None:
    truth = _single_box_truth()
    depth = render_depth(truth)
    assert np.isfinite(depth).all()
    on_box = np.isclose(depth, CAM_HEIGHT - BOX_HEIGHT, atol=1e-9)
    on_table = np.isclose(depth, CAM_HEIGHT, atol=1e-9)
    # The table is parallel to the image plane: every pixel off the box has the same depth, also the
    # corners, whose rays are ~1.2x longer than the camera height.
    assert (on_box | on_table).all()
    assert on_table[0, 0] and on_table[-1, -1]
    # The box's top face projects to about (60 * 0.09 / 0.6487) x (60 * 0.05 / 0.6487) = 8.3 x 4.6 px.
    assert 25 <= on_box.sum() <= 55
    # Every box pixel back-projects onto the box's top face, every table pixel onto the bare table.
    points = _back_project(truth, depth)
    box = truth.objects[0]
    inside = box.covers(points[..., 0], points[..., 1], margin=1e-9)
    assert inside[on_box].all()
    assert not box.covers(points[..., 0], points[..., 1], margin=-1e-9)[on_table].any()


def test_tilted_camera_depth_matches_true_height() -> None:
    spec = SPECS["tilted_camera_frame"]
    truth = generate(spec)
    assert math.radians(15) - 1e-9 <= _camera_tilt(truth) <= math.radians(20) + 1e-9
    depth = render_depth(truth)
    assert np.isfinite(depth).all()  # the table is below every ray
    points = _back_project(truth, depth)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    ok = _away_from_edges(truth, x, y)
    assert ok.mean() > 0.8
    err = np.abs(z - truth.true_height(x, y))[ok]
    assert err.max() < 1e-3
    # The check covers the objects' tops, the bin floor and rim and the bare table.
    h = truth.true_height(x, y)[ok]
    assert (h == 0.0).sum() > 1000
    assert np.isclose(h, truth.pick_bin.floor_top).sum() > 1000
    assert np.isclose(h, truth.pick_bin.rim).sum() > 100
    for obj in truth.objects:
        assert np.isclose(h, obj.top).sum() > 0


def test_raycast_slab_matches_brute_force() -> None:
    rng = np.random.default_rng(11)
    box = Box((0.3, -0.1, 0.2), (0.2, 0.08, 0.12), yaw=0.7)
    origin = np.array([0.25, 0.05, 0.6])
    dirs = np.array(box.centre) + rng.uniform(-0.2, 0.2, size=(300, 3)) - origin  # not unit length
    got = raycast(origin, dirs, [box], table=False)
    # March each ray in steps of 0.0005 (t units); |dir| < 0.75, so < 0.4 mm apart.
    step = 0.0005
    ts = np.arange(0.0, 2.0, step)
    pts = origin + ts[:, None, None] * dirs[None, :, :]  # (T, N, 3)
    local = (pts - np.array(box.centre)) @ _yaw_matrix(box.yaw)
    inside = (np.abs(local) <= 0.5 * np.array(box.size)).all(axis=-1)
    hit = inside.any(axis=0)
    first = ts[np.argmax(inside, axis=0)]
    assert 50 < hit.sum() < 250
    assert np.isfinite(got[hit]).all()
    assert np.all(got[hit] <= first[hit] + 1e-12) and np.all(got[hit] > first[hit] - step - 1e-12)
    grazing = np.isfinite(got) & ~hit  # hits thinner than a march step
    assert grazing.sum() <= 3
    # With the table: a ray that misses the box stops at z = 0.
    with_table = raycast(origin, dirs, [box], table=True)
    down = dirs[:, 2] < 0
    table_t = np.where(down, -origin[2] / np.where(down, dirs[:, 2], -1.0), np.inf)
    np.testing.assert_allclose(with_table, np.minimum(got, table_t), rtol=1e-12)
    assert np.isfinite(with_table[~hit & down]).all()


# ----------------------------------------------------------------------------------------------------
# Candidates


@pytest.mark.parametrize("spec", SUITE, ids=SUITE_IDS)
def test_candidates_are_top_down_across_the_short_side(spec: SceneSpec) -> None:
    truth = generate(spec)
    # At most the drawn count (an object whose grasps all collide may be left out), never none.
    assert 1 <= len(truth.candidates) <= spec.n_candidates[1]
    for cand in truth.candidates:
        m = _matrix(cand.pose)
        r = m[:3, :3]
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(r[:, 2], DOWN, atol=1e-9)
        np.testing.assert_allclose(r[:, 1], np.cross(r[:, 2], r[:, 0]), atol=1e-9)
        obj = truth.objects[cand.object_index]
        assert obj.size[1] <= obj.size[0]
        short_axis = _yaw_matrix(obj.yaw)[:, 1]
        assert abs(float(r[:, 0] @ short_axis)) == pytest.approx(1.0, abs=1e-9)
        assert cand.width == obj.size[1] <= spec.max_grasp_width
        assert cand.object_height == obj.size[2]
        assert 0.0 < cand.depth <= min(spec.grasp_depth[1], 0.5 * obj.size[2]) + 1e-12
        assert m[2, 3] == pytest.approx(obj.top - cand.depth, abs=1e-9)
        assert cand.hang == pytest.approx(obj.size[2] - cand.depth)
        # The jaws close across the object: just inside +-width/2 along TCP x is the object, just outside not.
        for sign in (1.0, -1.0):
            p_in = m[:3, 3] + sign * (0.5 * cand.width - 0.001) * r[:, 0]
            p_out = m[:3, 3] + sign * (0.5 * cand.width + 0.001) * r[:, 0]
            assert obj.covers(p_in[0], p_in[1])
            assert not obj.covers(p_out[0], p_out[1])
            # nothing else (a wall, a neighbour) stands in the jaw's way as it closes from its open fingertip
            path = m[:3, 3, None] + sign * r[:, 0, None] * np.linspace(0.5 * cand.width + 0.001,
                                                                      spec.gripper_half_width, 50)
            others = tuple(b for b in truth.solids if b is not obj)
            assert heights(path[0], path[1], others).max() <= m[2, 3]
    # The first request holds every candidate; a second one the candidates of a single object.
    assert truth.requests[0] == tuple(range(len(truth.candidates)))
    for request in truth.requests[1:]:
        assert request and len({truth.candidates[i].object_index for i in request}) == 1


def test_candidate_grasp_axis_sign_is_random() -> None:
    signs = []
    for spec in SUITE:
        truth = generate(spec)
        for cand in truth.candidates:
            x_axis = _matrix(cand.pose)[:3, 0]
            signs.append(np.sign(x_axis @ _yaw_matrix(truth.objects[cand.object_index].yaw)[:, 1]))
    assert signs.count(1.0) > 10 and signs.count(-1.0) > 10


@pytest.mark.parametrize("name", ["tilted_camera_frame", "crowded_mm_camera_frame"])
def test_camera_frame_candidates_transform_back_to_base(name: str) -> None:
    spec = SPECS[name]
    assert spec.grasp_frame == OPTICAL_FRAME
    truth = generate(spec)
    camera = _matrix(truth.camera_pose)
    base = [_matrix(c.pose) for c in truth.candidates]
    optical = [_matrix(p) for p in truth.candidate_poses(OPTICAL_FRAME)]
    assert len(optical) == len(base) == len(truth.candidates)
    for b, o in zip(base, optical, strict=True):
        np.testing.assert_allclose(camera @ o, b, atol=1e-9)
        assert np.linalg.norm(o[:3, 3] - b[:3, 3]) > 0.1  # really another frame
    # In the optical frame the grasps lie in front of the camera and inside the image.
    points = np.array([o[:3, 3] for o in optical])
    assert (points[:, 2] > 0.3).all()
    uv = truth.intrinsics.project(points)
    assert (uv >= 0).all() and (uv[:, 0] <= truth.intrinsics.width - 1).all()
    assert (uv[:, 1] <= truth.intrinsics.height - 1).all()
    # base_link poses are the default frame.
    np.testing.assert_allclose(
        np.array(truth.candidate_poses(BASE_FRAME)), np.array([c.pose for c in truth.candidates]), atol=1e-12
    )


# ----------------------------------------------------------------------------------------------------
# Scene contents


def _polygon_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest vertex-to-edge distance between two polygons (their distance when they are disjoint)."""
    best = math.inf
    for p, q in ((a, b), (b, a)):
        for s0, s1 in zip(q, np.roll(q, -1, axis=0), strict=True):
            d = s1 - s0
            t = np.clip(((p - s0) @ d) / (d @ d), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(p - (s0 + t[:, None] * d), axis=1).min()))
    return best


@pytest.mark.parametrize("spec", SUITE, ids=SUITE_IDS)
def test_objects_rest_in_the_bin_apart(spec: SceneSpec) -> None:
    truth = generate(spec)
    pick = truth.pick_bin
    assert spec.n_objects[0] <= len(truth.objects) <= spec.n_objects[1]
    to_bin = _yaw_matrix(pick.yaw)[:2, :2]
    hx, hy = 0.5 * pick.inner_size[0] - spec.object_gap, 0.5 * pick.inner_size[1] - spec.object_gap
    against = 0
    for obj in truth.objects:
        assert obj.bottom == pytest.approx(pick.floor_top, abs=1e-12)
        assert spec.object_short_side[0] - 1e-12 <= obj.size[1] <= spec.object_short_side[1] + 1e-12
        assert obj.size[1] <= obj.size[0] <= max(obj.size[1], spec.object_long_side[1]) + 1e-12
        assert spec.object_height[0] - 1e-12 <= obj.size[2] <= spec.object_height[1] + 1e-12
        local = (obj.footprint() - np.array(pick.centre)) @ to_bin
        if (np.abs(local[:, 0]) <= hx + 1e-9).all() and (np.abs(local[:, 1]) <= hy + 1e-9).all():
            continue
        # an object against a wall (spec.wall_objects): inside the walls, wall_contact from one or two of them
        assert spec.wall_objects > 0
        gaps = np.array([0.5 * pick.inner_size[0] - np.abs(local[:, 0]),
                         0.5 * pick.inner_size[1] - np.abs(local[:, 1])])
        assert gaps.min() == pytest.approx(spec.wall_contact, abs=1e-9)
        against += 1
    if spec.wall_objects >= 0.5:
        assert against >= 1
    # Disjoint (no grid point in two footprints), then at least object_gap apart.
    xs = np.arange(-0.3, 0.3, 0.001) + pick.centre[0]
    ys = np.arange(-0.3, 0.3, 0.001) + pick.centre[1]
    gx, gy = np.meshgrid(xs, ys)
    cover = sum(obj.covers(gx, gy).astype(int) for obj in truth.objects)
    assert cover.max() == 1
    for a, b in itertools.combinations(truth.objects, 2):
        assert _polygon_distance(a.footprint(), b.footprint()) >= spec.object_gap - 1e-9


def test_true_height_queries() -> None:
    truth = generate(SPECS["basic"])
    pick, place = truth.pick_bin, truth.place_bin
    gx, gy = np.meshgrid(
        np.arange(-0.25, 0.25, 0.002) + pick.centre[0], np.arange(-0.2, 0.2, 0.002) + pick.centre[1]
    )
    full = truth.true_height(gx, gy)
    assert full.shape == gx.shape
    for i, obj in enumerate(truth.objects):
        without = truth.true_height_excluding(gx, gy, i)
        covered = obj.covers(gx, gy)
        assert covered.sum() > 50
        np.testing.assert_array_equal(without[~covered], full[~covered])
        np.testing.assert_allclose(full[covered], obj.top)
        np.testing.assert_allclose(without[covered], pick.floor_top)
        assert float(truth.true_height_excluding(obj.centre[0], obj.centre[1], i)) == pick.floor_top
        for j, other in enumerate(truth.objects):
            if j != i:
                assert float(truth.true_height_excluding(other.centre[0], other.centre[1], i)) == other.top
    for bad in (-1, len(truth.objects)):
        with pytest.raises(IndexError):
            truth.true_height_excluding(0.0, 0.0, bad)
    # Bare table, place bin floor and wall, pick bin wall.
    assert float(truth.true_height(3.0, -3.0)) == 0.0
    assert float(truth.true_height(*place.centre)) == place.floor_top
    wall_x = place.centre[0] + 0.5 * place.inner_size[0] + 0.5 * place.wall_thickness
    assert float(truth.true_height(wall_x, place.centre[1])) == place.rim
    wall_y = pick.centre[1] - 0.5 * pick.inner_size[1] - 0.5 * pick.wall_thickness
    assert float(truth.true_height(pick.centre[0], wall_y)) == pick.rim


def test_place_pose_is_top_down_above_the_place_bin() -> None:
    for spec in SUITE:
        truth = generate(spec)
        m = _matrix(truth.place_pose)
        assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(m[:3, 2], DOWN, atol=1e-9)
        np.testing.assert_allclose(m[:2, 3], truth.place_bin.centre, atol=1e-12)
        lowest = m[2, 3] - truth.object_extent
        above_rim = lowest - truth.place_bin.rim
        assert spec.place_height[0] - 1e-9 <= above_rim <= spec.place_height[1] + 1e-9, spec.name
        assert lowest > truth.place_bin.floor_top
        hang = max(c.hang for c in truth.candidates)
        if spec.object_extent is None:
            assert hang + 0.005 <= truth.object_extent < hang + 0.006 + 1e-12
        else:
            assert truth.object_extent == spec.object_extent
        if spec.place_yaw[0] == spec.place_yaw[1]:
            yaw = spec.place_yaw[0]
            np.testing.assert_allclose(m[:3, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-9)
    assert SPECS["deep_place_clean"].place_height[1] < 0  # one spec places inside the bin


def test_noise_and_dropout_follow_the_spec() -> None:
    spec = SPECS["mm_depth"]
    truth = generate(spec)
    clean = render_depth(truth)
    noisy = render_scene_depth(truth, spec)
    assert np.isfinite(clean).all()
    dropped = np.isnan(noisy)
    assert abs(dropped.mean() - spec.dropout) < 0.005
    diff = (noisy - clean)[~dropped]
    assert abs(diff.std() - spec.depth_noise) < 0.05 * spec.depth_noise
    assert abs(diff.mean()) < 1e-4
    np.testing.assert_array_equal(render_scene_depth(truth, spec), noisy)  # seeded by the scene
    clean_spec = SPECS["deep_place_clean"]
    assert clean_spec.depth_noise == 0.0 and clean_spec.dropout == 0.0
    clean_truth = generate(clean_spec)
    np.testing.assert_array_equal(render_scene_depth(clean_truth, clean_spec), render_depth(clean_truth))


def test_encodings_mark_invalid_pixels() -> None:
    d = np.array([[0.5, np.nan, -0.1], [0.0, 70.0, 1.2346]])
    data, step = encode_depth(d, "16UC1")
    assert step == 6
    np.testing.assert_array_equal(np.frombuffer(data, "<u2").reshape(2, 3), [[500, 0, 0], [0, 0, 1235]])
    np.testing.assert_array_equal(
        decode_depth(data, "16UC1", 3, 2, step), [[0.5, np.nan, np.nan], [np.nan, np.nan, 1.235]]
    )
    data, step = encode_depth(d, "32FC1")
    assert step == 12
    back = decode_depth(data, "32FC1", 3, 2, step)
    assert np.isnan(back[0, 1])
    np.testing.assert_allclose(back[1], d[1].astype(np.float32), rtol=0)
    # Inf is invalid too; rows with padding and big-endian data decode the same.
    values = np.array([[1.0, np.inf], [2.5, 0.75]])
    padded = b"".join(row.astype(">f4").tobytes() + b"\xff" * 4 for row in values)
    np.testing.assert_array_equal(decode_depth(padded, "32FC1", 2, 2, 12, is_bigendian=1), [[1.0, np.nan], [2.5, 0.75]])
    mm = np.array([[1000, 0], [2500, 750]]).astype(">u2").tobytes()
    np.testing.assert_array_equal(decode_depth(mm, "16UC1", 2, 2, 4, is_bigendian=1), [[1.0, np.nan], [2.5, 0.75]])
    with pytest.raises(ValueError, match="too short"):
        decode_depth(mm[:-1], "16UC1", 2, 2, 4)
    with pytest.raises(ValueError, match="encoding"):
        decode_depth(mm, "mono8", 2, 2, 4)
    with pytest.raises(ValueError, match="encoding"):
        encode_depth(values, "mono16")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------------
# Specs and the suite


def test_scene_suite_is_varied() -> None:
    assert len({s.name for s in SUITE}) == len(SUITE) >= 5
    assert len({s.seed for s in SUITE}) == len(SUITE)
    truths = {(s.name, seed): generate(s, seed) for s in SUITE for seed in range(3)}
    assert {s.depth_encoding for s in SUITE} == {"32FC1", "16UC1"}
    assert {s.grasp_frame for s in SUITE} == {BASE_FRAME, OPTICAL_FRAME}
    assert max(_camera_tilt(t) for t in truths.values()) > math.radians(14)
    assert min(_camera_tilt(t) for t in truths.values()) < 1e-9  # and straight-down ones
    counts = {len(t.candidates) for t in truths.values()}
    assert 8 in counts and 28 in counts and max(counts) == 28
    for (name, seed), truth in truths.items():
        assert truth.name == name and truth.seed == seed
        # a second request (one object's candidates) when asked for and the candidates are on two objects or more
        owners = {c.object_index for c in truth.candidates}
        assert len(truth.requests) == (2 if SPECS[name].second_request and len(owners) > 1 else 1)
    assert sum(len(t.requests) == 2 for t in truths.values()) >= len(truths) // 2


def test_generate_is_deterministic() -> None:
    spec = SPECS["mirrored_turned_bin"]
    assert generate(spec, 11) == generate(spec, 11)
    assert generate(spec) == generate(spec, spec.seed)
    assert generate(spec, 11) != generate(spec, 12)
    assert generate(spec, 11).objects != generate(spec, 12).objects


def test_impossible_specs_are_refused() -> None:
    with pytest.raises(SceneError, match="cannot fit"):
        generate(SceneSpec(name="too_long", object_long_side=(0.5, 0.5)))
    with pytest.raises(SceneError, match="camera"):
        generate(SceneSpec(name="too_low", camera_height=(0.2, 0.2)))
    with pytest.raises(SceneError, match="overlap"):
        generate(SceneSpec(name="bins_overlap", place_bin_x=(0.5, 0.5), place_bin_y=(-0.1, -0.1)))
    with pytest.raises(SceneError, match="max_grasp_width"):
        SceneSpec(object_short_side=(0.03, 0.09))
    with pytest.raises(SceneError, match="depth_encoding"):
        SceneSpec(depth_encoding="mono8")  # type: ignore[arg-type]
    with pytest.raises(SceneError, match="camera_tilt"):
        SceneSpec(camera_tilt=(0.0, math.radians(60)))
    with pytest.raises(SceneError, match="n_objects"):
        SceneSpec(n_objects=(5, 3))


# ----------------------------------------------------------------------------------------------------
# Files: params.yaml, scene.json, write_scene and the tool


@pytest.mark.parametrize("name", ["basic", "mirrored_turned_bin", "deep_place_clean"])
def test_params_file_loads_with_the_project_schema(tmp_path: Path, name: str) -> None:
    spec = SPECS[name]
    truth = generate(spec)
    params = load_params_file(write_params(spec, truth, tmp_path / "params.yaml"))
    np.testing.assert_allclose(params["camera.pose_in_base"], truth.camera_pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(params["place.pose"], truth.place_pose, rtol=0, atol=1e-12)
    assert params["robot.joint_names"] == list(UR_JOINTS)
    assert params["robot.velocity_limits"] == pytest.approx(list(spec.velocity_limits))
    assert params["robot.acceleration_limits"] == pytest.approx(list(spec.acceleration_limits))
    assert params["robot.tcp_offset"] == pytest.approx(list(spec.tcp_offset))
    assert params["planner.object_extent"] == pytest.approx(truth.object_extent)
    assert params["planner.grasp_rotation_limit"] == pytest.approx(spec.grasp_rotation_limit)
    assert params["planner.place_rotation_limit"] == pytest.approx(spec.place_rotation_limit)
    assert params["planner.t_step"] == pytest.approx(spec.t_step)
    # obstacles.boxes: the place bin's five solids, six numbers each, as axis-aligned boxes.
    boxes = np.array(params["obstacles.boxes"]).reshape(-1, 6)
    solids = truth.place_bin.solids()
    assert len(boxes) == len(solids) == 5
    obstacles = [Box(tuple(b[:3]), tuple(b[3:])) for b in boxes]
    place = truth.place_bin
    gx, gy = np.meshgrid(
        np.linspace(place.centre[0] - 0.25, place.centre[0] + 0.25, 201),
        np.linspace(place.centre[1] - 0.2, place.centre[1] + 0.2, 161),
    )
    np.testing.assert_allclose(heights(gx, gy, obstacles), heights(gx, gy, solids), atol=1e-12)
    np.testing.assert_allclose(
        sorted((o.bottom, o.top) for o in obstacles), sorted((s.bottom, s.top) for s in solids), atol=1e-12
    )
    assert heights(gx, gy, obstacles).max() == pytest.approx(place.rim)


def test_params_file_follows_the_contract(tmp_path: Path) -> None:
    """rclpy's typed parameters: doubles written as YAML floats (10.0, 0.0), workers an int, names strings."""
    for spec in SUITE:
        truth = generate(spec)
        path = write_params(spec, truth, tmp_path / f"{spec.name}.yaml")
        text = path.read_text()
        assert text.startswith("#")
        doc = yaml.safe_load(text)
        assert list(doc) == ["gomp_planner"]
        params = doc["gomp_planner"]["ros__parameters"]
        assert set(params) == {"robot", "planner", "camera", "place", "obstacles"}
        floats = [
            *params["robot"]["tcp_offset"],
            *params["robot"]["velocity_limits"],
            *params["robot"]["acceleration_limits"],
            *params["camera"]["pose_in_base"],
            *params["place"]["pose"],
            *params["obstacles"]["boxes"],
        ] + [v for k, v in params["planner"].items() if k != "workers"]
        assert floats and all(type(v) is float for v in floats), spec.name
        assert type(params["planner"]["workers"]) is int
        assert params["robot"]["joint_names"] == list(UR_JOINTS)
        assert params["robot"]["tf_prefix"] == ""


@pytest.mark.parametrize("name", ["tilted_camera_frame", "deep_place_clean"])
def test_scene_json_round_trip(tmp_path: Path, name: str) -> None:
    spec = SPECS[name]
    truth = generate(spec, 21)
    path = save_scene(tmp_path / "scene.json", truth, spec)
    doc = json.loads(path.read_text())
    assert doc["format"] == "gomp_scene/1"
    assert doc["truth"]["seed"] == 21
    back = load_scene(path)
    assert back == truth
    assert load_scene_spec(path) == spec
    assert back.true_height(0.5, -0.15) == truth.true_height(0.5, -0.15)
    # Without a spec, unreadable, or not a scene file.
    save_scene(tmp_path / "truth_only.json", truth)
    assert load_scene(tmp_path / "truth_only.json") == truth
    with pytest.raises(SceneError, match="no spec"):
        load_scene_spec(tmp_path / "truth_only.json")
    (tmp_path / "garbage.json").write_text("{not json")
    with pytest.raises(SceneError, match="garbage.json"):
        load_scene(tmp_path / "garbage.json")
    (tmp_path / "other.json").write_text('{"format": "something/2"}')
    with pytest.raises(SceneError, match="other.json"):
        load_scene(tmp_path / "other.json")
    with pytest.raises(SceneError, match="missing.json"):
        load_scene(tmp_path / "missing.json")


def test_write_scene_layout(tmp_path: Path) -> None:
    spec = SPECS["few_grasps_slow_fixed"]
    truth = generate(spec)
    scene_dir = write_scene(truth, spec, tmp_path / "scene", storage="sqlite3")
    assert scene_dir == tmp_path / "scene"
    assert sorted(p.name for p in scene_dir.iterdir()) == ["bag", "params.yaml", "scene.json"]
    assert (scene_dir / "bag" / "metadata.yaml").is_file()
    assert bag_info(scene_dir / "bag").storage == "sqlite3"
    assert load_scene(scene_dir / "scene.json") == truth
    assert load_scene_spec(scene_dir / "scene.json") == spec
    assert load_params_file(scene_dir / "params.yaml")["place.pose"] == pytest.approx(list(truth.place_pose))
    with pytest.raises(BagError, match="exists"):
        write_scene(truth, spec, scene_dir)


def test_scenegen_and_bagio_import_no_ros() -> None:
    code = (
        "import sys\n"
        "import gomp_ros.scenegen, gomp_ros.bags.bagio\n"
        "top = {m.split('.')[0] for m in sys.modules}\n"
        "bad = sorted(m for m in top if m in ('rclpy', 'gomp_interfaces') or m.endswith('_msgs')"
        " or m.startswith('rosidl'))\n"
        "print(repr(bad))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def _run_tool(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the tool as documented; the checkout is taken off PYTHONPATH (the tool must find it itself)."""
    env = dict(os.environ)
    kept = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != ROOT]
    env.pop("PYTHONPATH", None)
    if kept:
        env["PYTHONPATH"] = os.pathsep.join(kept)
    return subprocess.run(
        [sys.executable, "tools/make_scenes.py", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_make_scenes_tool(tmp_path: Path) -> None:
    out = tmp_path / "scenes"
    n = len(SUITE) + 1  # the last scene wraps around to the first spec
    proc = _run_tool(str(out), "--n", str(n), "--seed", "40", "--storage", "sqlite3")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == n
    expected = [f"{i:03d}_{SUITE[i % len(SUITE)].name}" for i in range(n)]
    assert sorted(p.name for p in out.iterdir()) == expected
    for i, (line, dirname) in enumerate(zip(lines, expected, strict=True)):
        scene_dir = out / dirname
        assert dirname in line
        spec = SUITE[i % len(SUITE)]
        truth = load_scene(scene_dir / "scene.json")
        assert truth.seed == 40 + i
        assert truth == generate(spec, 40 + i)
        assert load_scene_spec(scene_dir / "scene.json") == spec
        assert (scene_dir / "params.yaml").is_file()
        assert bag_info(scene_dir / "bag").storage == "sqlite3"

    # An existing scene directory is refused, with one line, and left alone.
    first = out / expected[0] / "scene.json"
    before = first.read_bytes()
    proc = _run_tool(str(out), "--n", "1", "--seed", "99")
    assert proc.returncode != 0
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and expected[0] in proc.stderr
    assert first.read_bytes() == before

    # --force replaces it (and its bag, now in MCAP).
    proc = _run_tool(str(out), "--n", "1", "--seed", "99", "--force")
    assert proc.returncode == 0, proc.stderr
    assert len(proc.stdout.splitlines()) == 1
    assert load_scene(first).seed == 99
    assert bag_info(out / expected[0] / "bag").storage == "mcap"
