"""The robot's collision geometry (gomp_ros.core.collision): the stored UR5 sphere model and the gripper's.

- staleness: the stored model was fitted to the meshes installed now (their SHA-256, worked out here from the
  files themselves), for exactly the planned links;
- conservativeness of the stored model, link by link: random points of the link's collision mesh lie within
  delta of one of that link's fine sphere centres; the levels nest (fine sphere in its group, group in its
  coarse ball, fine sphere in its coarse ball);
- ``gripper_spheres``: the same covering of every box's surface, in the TCP frame, balls no larger than asked;
- ``SphereModel.__add__`` keeps every ball's groups and fine spheres with it; ``robot_spheres`` is the arm then
  the gripper; a saved model loads back the same; bad files and arrays are refused.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from helpers import sample_surface
from scipy.spatial import cKDTree

from gomp_ros.core.collision import (
    ARM_BALL_RADIUS,
    DELTA,
    GRIPPER,
    GRIPPER_BALL_RADIUS,
    PLANNED_LINKS,
    TCP_FRAME,
    LinkMesh,
    SphereModel,
    box_surface_grid,
    collision_meshes,
    gripper_spheres,
    load_spheres,
    robot_spheres,
    save_spheres,
    stored_mesh_hashes,
)
from gomp_ros.core.description import bundled
from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES
from gomp_ros.core.spherefit import box_triangles

NESTED_TOL = 1e-9  # m
TWO_BOXES = np.array([DEFAULT_GRIPPER_BOXES, [0.03, 0.0, -0.02, 0.02, 0.03, 0.04]])


@pytest.fixture(scope="module")
def stored() -> SphereModel:
    return load_spheres()


@pytest.fixture(scope="module")
def gripper() -> SphereModel:
    model = gripper_spheres(np.array(DEFAULT_GRIPPER_BOXES))
    assert model is not None
    return model


@pytest.fixture(scope="module")
def two_boxes() -> SphereModel:
    model = gripper_spheres(TWO_BOXES)
    assert model is not None
    return model


@pytest.fixture(scope="module")
def meshes() -> tuple[LinkMesh, ...]:
    return collision_meshes(bundled(), PLANNED_LINKS)




def fine_of(model: SphereModel, label: str) -> np.ndarray:
    """(F, 3) the fine sphere centres of the balls labelled ``label`` (in their frame)."""
    return model.fine[np.array([model.labels[b] == label for b in model.fine_owner()])]


def group_of_fine(model: SphereModel) -> np.ndarray:
    """(F,) the group of each fine sphere."""
    return np.repeat(np.arange(len(model.group_radii)), np.diff(model.fine_start))


def nesting_excess(model: SphereModel) -> tuple[float, float, float]:
    """m by which the worst fine sphere sticks out of its group, the worst group out of its ball, the worst fine
    sphere out of its ball (<= 0: nested)."""
    g = group_of_fine(model)
    fine_group = np.linalg.norm(model.fine - model.group_centres[g], axis=1) + model.delta - model.group_radii[g]
    go = model.group_owner()
    group_ball = np.linalg.norm(model.group_centres - model.centres[go], axis=1) + model.group_radii - model.radii[go]
    fo = model.fine_owner()
    fine_ball = np.linalg.norm(model.fine - model.centres[fo], axis=1) + model.delta - model.radii[fo]
    return float(fine_group.max()), float(group_ball.max()), float(fine_ball.max())


# --- the stored model and the installed meshes ---------------------------------------------------------------


def test_stored_spheres_were_fitted_to_the_installed_meshes(meshes: tuple[LinkMesh, ...]) -> None:
    """Fails when the URDF's collision meshes change: re-run tools/fit_spheres.py."""
    stored_hashes = stored_mesh_hashes()
    assert tuple(stored_hashes) == PLANNED_LINKS
    assert stored_hashes == {m.link: m.sha256 for m in meshes}
    # the hash is the files' own (one mesh file per UR5 link), worked out here
    for m in meshes:
        files = [Path(s.strip()) for s in m.source.split(",")]
        assert all(f.is_file() for f in files), m.source
        digest = hashlib.sha256()
        for f in files:
            digest.update(f.read_bytes())
        assert stored_hashes[m.link] == digest.hexdigest()


def test_stored_model_is_the_planned_links(stored: SphereModel) -> None:
    assert stored.delta == DELTA
    assert set(stored.frames) == set(PLANNED_LINKS)
    assert stored.labels == stored.frames
    assert stored.n_balls == len(stored.radii) == len(stored.centres)
    assert (np.diff(stored.group_start) > 0).all() and (np.diff(stored.fine_start) > 0).all()  # none empty
    assert load_spheres() is stored  # cached: one read per process


def test_stored_coarse_balls_are_no_larger_than_the_fitting_default(stored: SphereModel) -> None:
    """ARM_BALL_RADIUS is the fitting tool's default (``tools/fit_spheres.py``): a model it writes has no arm
    ball larger. Fails when the stored file was fitted with another radius than the one the code states (the
    tool run as documented would then change the planner's model)."""
    assert stored.radii.max() <= ARM_BALL_RADIUS


@pytest.mark.parametrize("link", PLANNED_LINKS)
def test_stored_fine_spheres_cover_the_link_mesh(link: str, stored: SphereModel, meshes: tuple[LinkMesh, ...]
                                                 ) -> None:
    mesh = next(m for m in meshes if m.link == link)
    rng = np.random.default_rng(PLANNED_LINKS.index(link))
    pts = sample_surface(mesh.triangles, 20000, rng)
    pts = np.concatenate([pts, mesh.vertices])
    mine = fine_of(stored, link)
    assert len(mine) > 100
    dist = cKDTree(mine).query(pts)[0]
    assert dist.max() <= stored.delta
    # the fine spheres are on that surface, not somewhere else inside their balls
    back = cKDTree(sample_surface(mesh.triangles, 200000, rng)).query(mine)[0]
    assert np.percentile(back, 99) < 0.5 * stored.delta


def test_stored_fine_spheres_lie_in_their_groups(stored: SphereModel) -> None:
    assert nesting_excess(stored)[0] <= NESTED_TOL


def test_stored_fine_spheres_lie_in_their_coarse_balls(stored: SphereModel) -> None:
    assert nesting_excess(stored)[2] <= NESTED_TOL


def test_stored_fine_spheres_lie_in_their_groups_and_balls(stored: SphereModel) -> None:
    """SphereModel: every fine sphere lies whole in its group and in its ball (what the kernel's bounds
    rest on; a group itself may stick out of its ball)."""
    fine_group, _, fine_ball = nesting_excess(stored)
    assert fine_group <= NESTED_TOL and fine_ball <= NESTED_TOL, (fine_group, fine_ball)


# --- the gripper's boxes -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["default", "two"])
def test_gripper_spheres_cover_every_box_surface(which: str, gripper: SphereModel, two_boxes: SphereModel) -> None:
    model, boxes = (gripper, np.array(DEFAULT_GRIPPER_BOXES)) if which == "default" else (two_boxes, TWO_BOXES)
    assert set(model.frames) == {TCP_FRAME} and set(model.labels) == {GRIPPER}
    assert model.delta == DELTA
    assert (model.radii <= GRIPPER_BALL_RADIUS).all()
    rng = np.random.default_rng(7)
    tree = cKDTree(model.fine)
    for box in boxes.reshape(-1, 6):
        tris = box_triangles(box[:3], box[3:])
        pts = np.concatenate([sample_surface(tris, 20000, rng), tris.reshape(-1, 3)])
        assert tree.query(pts)[0].max() <= DELTA
    # every fine centre is on some box's surface
    on = np.zeros(len(model.fine), dtype=bool)
    for box in boxes.reshape(-1, 6):
        rel = np.abs(model.fine - box[:3]) / (box[3:] / 2)
        on |= np.isclose(rel.max(axis=1), 1.0, atol=1e-6)
    assert on.all()
    fine_group, _, fine_ball = nesting_excess(model)
    assert fine_group <= NESTED_TOL and fine_ball <= NESTED_TOL


def test_gripper_fine_spheres_lie_in_their_groups_and_balls(gripper: SphereModel) -> None:
    fine_group, _, fine_ball = nesting_excess(gripper)
    assert fine_group <= NESTED_TOL and fine_ball <= NESTED_TOL, (fine_group, fine_ball)


def test_no_gripper_boxes_no_spheres() -> None:
    assert gripper_spheres(np.zeros((0, 6))) is None
    assert gripper_spheres([]) is None


# --- joining models, the robot's model --------------------------------------------------------------------------


def per_ball(model: SphereModel, b: int) -> tuple:
    """Ball b's frame, label, centre, radius, groups (centres, radii) and fine spheres, as plain values."""
    g0, g1 = model.group_start[b], model.group_start[b + 1]
    f0, f1 = model.fine_start[g0], model.fine_start[g1]
    fines = [model.fine[model.fine_start[g]:model.fine_start[g + 1]].tolist() for g in range(g0, g1)]
    return (model.frames[b], model.labels[b], model.centres[b].tolist(), float(model.radii[b]),
            model.group_centres[g0:g1].tolist(), model.group_radii[g0:g1].tolist(), fines,
            model.fine[f0:f1].tolist())


def test_adding_models_keeps_each_balls_data_with_it(gripper: SphereModel) -> None:
    a = gripper
    b = gripper_spheres(np.array([0.03, 0.0, -0.02, 0.02, 0.03, 0.04]))
    b = SphereModel(("wrist_3_link",) * b.n_balls, ("other",) * b.n_balls, b.centres, b.radii, b.group_start,
                    b.group_centres, b.group_radii, b.fine_start, b.fine, b.delta)
    ab = a + b
    assert ab.n_balls == a.n_balls + b.n_balls
    assert len(ab.group_radii) == len(a.group_radii) + len(b.group_radii)
    assert len(ab.fine) == len(a.fine) + len(b.fine)
    for k in range(a.n_balls):
        assert per_ball(ab, k) == per_ball(a, k)
    for k in range(b.n_balls):
        assert per_ball(ab, a.n_balls + k) == per_ball(b, k)
    assert np.array_equal(ab.fine_owner(), np.concatenate([a.fine_owner(), b.fine_owner() + a.n_balls]))
    assert ab.fine_points() == a.fine_points() + b.fine_points()
    with pytest.raises(ValueError, match="different fine radii"):
        a + gripper_spheres(np.array([0.0, 0.0, 0.0, 0.02, 0.02, 0.02]), delta=0.005)


def test_robot_spheres_are_the_arm_then_the_gripper(stored: SphereModel, two_boxes: SphereModel) -> None:
    grip = two_boxes
    robot = robot_spheres(TWO_BOXES)
    assert robot.n_balls == stored.n_balls + grip.n_balls
    assert robot.frames == stored.frames + grip.frames and robot.labels == stored.labels + grip.labels
    for k in range(stored.n_balls):
        assert per_ball(robot, k) == per_ball(stored, k)
    for k in range(grip.n_balls):
        assert per_ball(robot, stored.n_balls + k) == per_ball(grip, k)
    arm_only = robot_spheres(np.zeros((0, 6)))
    assert arm_only.frames == stored.frames
    assert [per_ball(arm_only, k) for k in range(arm_only.n_balls)] == [per_ball(stored, k)
                                                                         for k in range(stored.n_balls)]


def test_saved_model_loads_back(tmp_path: Path, stored: SphereModel, gripper: SphereModel,
                                meshes: tuple[LinkMesh, ...]) -> None:
    path = tmp_path / "spheres.npz"
    model = stored + gripper
    save_spheres(path, model, meshes, "ur5_robot.urdf")
    back = load_spheres(path)
    assert back is not model
    assert [per_ball(back, k) for k in range(back.n_balls)] == [per_ball(model, k) for k in range(model.n_balls)]
    assert back.delta == model.delta
    assert stored_mesh_hashes(path) == stored_mesh_hashes()


def test_bad_files_and_arrays_are_refused(tmp_path: Path, stored: SphereModel) -> None:
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("something/2"))
    with pytest.raises(ValueError, match="is not a"):
        load_spheres(other)
    with pytest.raises(ValueError, match="cannot read"):
        load_spheres(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="inconsistent"):
        SphereModel(stored.frames, stored.labels, stored.centres, stored.radii, stored.group_start,
                    stored.group_centres, stored.group_radii, stored.fine_start, stored.fine[:-1], stored.delta)
    with pytest.raises(ValueError, match="inconsistent"):
        SphereModel(stored.frames[:-1], stored.labels[:-1], stored.centres, stored.radii, stored.group_start,
                    stored.group_centres, stored.group_radii, stored.fine_start, stored.fine, stored.delta)


@pytest.mark.parametrize("size", [(0.08, 0.06, 0.05), (0.003, 0.2, 0.01), (0.1, 0.1, 0.0), (0.0, 0.0, 0.04)])
def test_a_box_surface_grid_has_each_face_point_once_and_covers_the_faces(size: tuple[float, float, float]) -> None:
    """``box_surface_grid``: every point on the box's surface, none twice (the faces' shared edges and corners
    once), the same points as every face's whole grid has (with a flat box's coinciding faces), and every point of
    every face within delta of one of them."""
    centre, delta = np.array([0.3, -0.2, 0.1]), 0.0025
    h = np.asarray(size) / 2
    pts = box_surface_grid(centre, np.asarray(size), delta)
    local = pts - centre
    assert np.all(np.abs(local) <= h + 1e-12)
    assert np.all(np.isclose(np.abs(local), h, atol=1e-12).any(axis=1))  # on a face
    keys = {tuple(k) for k in np.round(local * 1e6).astype(np.int64)}
    assert len(keys) == len(pts)  # none twice
    ticks = [np.linspace(-h[a], h[a], max(2, int(np.ceil(2 * h[a] / (delta * np.sqrt(2)))) + 1)) for a in range(3)]
    whole = {tuple(np.round(np.array([x, y, z]) * 1e6).astype(np.int64))
             for a in range(3) for side in (-1, 1) for x in (ticks[0] if a != 0 else [side * h[0]])
             for y in (ticks[1] if a != 1 else [side * h[1]]) for z in (ticks[2] if a != 2 else [side * h[2]])}
    assert keys == whole
    rng = np.random.default_rng(3)
    face = rng.uniform(-h, h, (2000, 3))
    axis = rng.integers(0, 3, 2000)
    face[np.arange(2000), axis] = np.where(rng.random(2000) < 0.5, -1, 1) * h[axis]
    d, _ = cKDTree(local).query(face)
    assert d.max() <= delta + 1e-9
