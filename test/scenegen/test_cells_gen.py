"""The cells users have, as the generator draws them (``SceneSpec.pick_floor_thickness``, ``approach_lean``,
``suite.class_suite``), and the ground truth of what the robot can take (``verify.takeable``), against geometry
worked out here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gomp_ros.core.geometry import rot_x
from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import Bin, Box, SceneSpec, SceneTruth, generate, heights, matrix_to_pose, render_depth
from gomp_ros.scenegen.model import Candidate, Intrinsics
from gomp_ros.scenegen.suite import class_suite
from gomp_ros.scenegen.verify import BODY_KEEP, FINGER_KEEP, takeable

DOWN = np.array([0.0, 0.0, -1.0])


def test_a_bin_without_a_floor_has_its_objects_on_the_table() -> None:
    spec = SceneSpec(name="t", seed=3, pick_floor_thickness=(0.0, 0.0), n_objects=(5, 5), n_candidates=(8, 8))
    truth = generate(spec)
    assert truth.pick_bin.floor_thickness == 0.0 and len(truth.pick_bin.solids()) == 4  # the walls alone
    for o in truth.objects:
        assert o.bottom == 0.0
    # between the objects inside the bin: the table, and the camera sees it there
    centre = np.array(truth.pick_bin.centre)
    xs, ys = np.meshgrid(np.linspace(-0.18, 0.18, 37) + centre[0], np.linspace(-0.13, 0.13, 27) + centre[1])
    free = ~np.any([o.covers(xs, ys, margin=0.003) for o in truth.objects], axis=0)
    assert free.sum() > 100 and np.all(truth.true_height(xs[free], ys[free]) == 0.0)
    assert np.isfinite(render_depth(truth)).all()


def test_floors_and_default_bins_are_what_they_were() -> None:
    """A spec that does not ask for the new draws gives the same scene as before them (the suite and the test
    data stay what they are)."""
    spec = SceneSpec(name="same", seed=11)
    a = generate(spec)
    b = generate(dataclasses.replace(spec, pick_floor_thickness=None, approach_lean=(0.0, 0.0)))
    assert a.to_dict() == b.to_dict()
    thick = generate(dataclasses.replace(spec, pick_floor_thickness=(0.05, 0.05), pick_bin_wall_height=(0.17, 0.17)))
    assert thick.pick_bin.floor_top == 0.05 and all(o.bottom == pytest.approx(0.05) for o in thick.objects)


def test_leaning_approaches_turn_about_the_jaw_axis_within_the_lean() -> None:
    lean = math.radians(30)
    spec = SceneSpec(name="lean", seed=5, approach_lean=(0.0, lean), n_objects=(5, 5), n_candidates=(20, 20))
    truth = generate(spec)
    angles = []
    for c in truth.candidates:
        t = c.matrix()
        assert abs(t[2, 0]) < 1e-12  # the jaw axis stays horizontal (the same contacts)
        obj = truth.objects[c.object_index]
        assert abs(t[:2, 0] @ obj.rotation[:2, 0]) < 1e-9  # across the object's short side
        # the approach turned about the jaw axis: the signed angle from straight down
        angles.append(math.atan2(float(np.cross(DOWN, t[:3, 2]) @ t[:3, 0]), float(DOWN @ t[:3, 2])))
    angles = np.array(angles)
    assert np.abs(angles).max() <= lean + 1e-9
    assert (angles > math.radians(5)).any() and (angles < -math.radians(5)).any()


def test_a_leaning_finger_keeps_its_clearance_all_the_way_up() -> None:
    """Every sample up each finger (tip to root, ``finger_length`` along the approach) has nothing of the
    other solids within finger_clearance above it (the generator's rule, checked by brute force)."""
    spec = SceneSpec(name="lean2", seed=8, approach_lean=(0.3, 0.5), n_objects=(6, 6), n_candidates=(16, 16))
    truth = generate(spec)
    r = spec.finger_clearance
    for c in truth.candidates:
        t = c.matrix()
        others = truth.pick_bin.solids() + truth.objects[:c.object_index] + truth.objects[c.object_index + 1:]
        for side in (1.0, -1.0):
            for up in np.linspace(0.0, spec.finger_length, 11):
                p = t[:3, 3] + side * spec.gripper_half_width * t[:3, 0] - up * t[:3, 2]
                ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
                for rad in (0.0, 0.5 * r, 0.95 * r):
                    xs, ys = p[0] + rad * np.cos(ang), p[1] + rad * np.sin(ang)
                    assert heights(xs, ys, others).max() <= p[2] - r + 1e-9


def test_the_splits_are_apart() -> None:
    dev, held = class_suite("dev"), class_suite("heldout")
    dev_seeds = {s.seed + k for s in dev for k in range(50)}
    held_seeds = {s.seed + k for s in held for k in range(50)}
    assert not dev_seeds & held_seeds
    assert {s.name for s in dev} < {s.name for s in held}  # the held-out split has classes of its own too
    with pytest.raises(ValueError):
        class_suite("test")


# --- takeable, on hand-made cells -------------------------------------------------------------------------------

ROBOT = RobotModel(tcp_offset=[0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0])
BODY = np.array(DEFAULT_GRIPPER_BOXES)  # the gripper's body: x +-0.04, y +-0.025, z -0.15 .. -0.05 (TCP frame)


def one_object_cell(neighbours: tuple[Box, ...] = (), lean: float = 0.0) -> SceneTruth:
    """An object 5 cm wide across the jaws on the bare table 0.5 m out, grasped top-down 1.5 cm below its top
    (leaning ``lean`` about the jaw axis), and ``neighbours``; the bins far away."""
    obj = Box((0.5, 0.0, 0.03), (0.04, 0.05, 0.06), yaw=math.pi / 2)  # its short side (y) along the world x
    t = np.eye(4)
    t[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]) @ rot_x(lean)
    t[:3, 3] = (0.5, 0.0, 0.045)
    cand = Candidate(matrix_to_pose(t), 0, 0.06, 0.05, 0.015)
    return SceneTruth(name="hand", seed=0, pick_bin=Bin((5.0, 5.0), (0.3, 0.2), 0.1),
                      place_bin=Bin((-5.0, 5.0), (0.3, 0.2), 0.1), objects=(obj, *neighbours),
                      camera_pose=(0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0), intrinsics=Intrinsics(64, 48, 60, 60, 32, 24),
                      candidates=(cand,), requests=((0,),), place_pose=(-5.0, 5.0, 0.3, 1.0, 0.0, 0.0, 0.0),
                      object_extent=0.05)


def test_a_free_grasp_is_takeable_where_its_configuration_says() -> None:
    report = takeable(one_object_cell(), 0, ROBOT, 0.785, 0.045, BODY)
    assert report.ok and report.rotation == 0.0  # the nominal grasp first
    expect = one_object_cell().candidates[0].matrix()
    assert np.allclose(ROBOT.fk(report.q), expect, atol=1e-9)


def test_jaws_too_narrow_and_a_neighbour_at_a_fingertip_are_not_takeable() -> None:
    assert "wide" in takeable(one_object_cell(), 0, ROBOT, 0.785, 0.027, BODY).reason  # 54 mm jaws, 50 mm object
    # a neighbour whose face is 12 mm from the +x fingertip (at x 0.545): within FINGER_KEEP
    near = Box((0.545 + 0.012 + 0.01, 0.0, 0.04), (0.02, 0.1, 0.08))
    report = takeable(one_object_cell((near,)), 0, ROBOT, 0.785, 0.045, BODY)
    assert not report.ok and "fingertip" in report.reason
    far = Box((0.545 + FINGER_KEEP + 0.001 + 0.01, 0.0, 0.03), (0.02, 0.1, 0.06))  # 16 mm: takeable
    assert takeable(one_object_cell((far,)), 0, ROBOT, 0.785, 0.045, BODY).ok


def test_a_leaning_grasp_is_taken_upright_when_the_body_would_hit_a_neighbour() -> None:
    """Leaning 30 degrees about the jaw axis, the gripper's body swings 5 cm to the side over a tall neighbour
    there; turned back towards upright (the rotation of -30 degrees) it clears it: takeable there, at the
    smallest such rotation, not at the nominal."""
    lean = math.radians(30)
    t = one_object_cell(lean=lean).candidates[0].matrix()
    body_side = float(np.sign((t[:3, :3] @ np.array([0.0, 0.0, -0.1]))[1]))  # where the body leans (world y)
    # a neighbour 3 cm from the object on that side, 14 cm tall: the leaning body is over it, the upright one
    # keeps 2.5 cm + 1 mm of it beside the body's 2.5 cm half depth
    wall = Box((0.5, body_side * (0.025 + BODY_KEEP + 0.026 + 0.01), 0.07), (0.1, 0.02, 0.14))
    cell = one_object_cell((wall,), lean=lean)
    nominal = takeable(cell, 0, ROBOT, 0.0, 0.045, BODY)
    assert not nominal.ok
    report = takeable(cell, 0, ROBOT, 0.785, 0.045, BODY)
    assert report.ok and -lean - 1e-9 <= report.rotation < -math.radians(5), report
    smaller = takeable(cell, 0, ROBOT, abs(report.rotation) - math.radians(2.5) + 1e-9, 0.045, BODY)
    assert not smaller.ok
