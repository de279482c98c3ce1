"""A handful of varied scene specs for tests and benchmarks (:func:`scene_suite`)."""

from __future__ import annotations

import dataclasses
import math

from .model import OPTICAL_FRAME, SceneSpec

__all__ = ["class_suite", "scene_suite"]

_UR_DEFAULT_VEL = (1.05,) * 6  # rad/s, UR movej default speed
_UR_DEFAULT_ACC = (1.4,) * 6  # rad/s^2


def scene_suite() -> tuple[SceneSpec, ...]:
    """Varied specs: bin positions, 8-28 candidates, both depth encodings, tilted camera, camera-frame
    grasps, different limits and rotation freedoms, tall walls with objects against them and in corners. Each
    spec's ``seed`` differs; names are unique."""
    return (
        SceneSpec(name="basic", seed=1, n_objects=(4, 4), n_candidates=(12, 12), camera_height=(0.7, 0.7)),
        SceneSpec(
            name="mm_depth",
            seed=2,
            pick_bin_centre=(0.45, -0.25),
            image_size=(424, 240),
            depth_encoding="16UC1",
            depth_noise=0.002,
            dropout=0.02,
            n_objects=(6, 6),
            n_candidates=(20, 20),
            camera_height=(0.8, 0.8),
        ),
        SceneSpec(
            name="tilted_camera_frame",
            seed=3,
            camera_height=(0.85, 0.9),
            camera_tilt=(math.radians(15), math.radians(20)),
            grasp_frame=OPTICAL_FRAME,
            n_objects=(5, 5),
            n_candidates=(16, 16),
        ),
        SceneSpec(
            name="crowded_mm_camera_frame",
            seed=4,
            depth_encoding="16UC1",
            grasp_frame=OPTICAL_FRAME,
            camera_height=(0.75, 0.85),
            camera_tilt=(0.0, math.radians(10)),
            n_objects=(8, 8),
            n_candidates=(28, 28),
            object_long_side=(0.03, 0.08),
        ),
        SceneSpec(
            name="few_grasps_slow_fixed",
            seed=5,
            n_objects=(3, 3),
            n_candidates=(8, 8),
            velocity_limits=_UR_DEFAULT_VEL,
            acceleration_limits=_UR_DEFAULT_ACC,
            grasp_rotation_limit=0.0,
            place_rotation_limit=0.0,
            place_yaw=(0.0, 0.0),
        ),
        SceneSpec(
            name="mirrored_turned_bin",
            seed=6,
            pick_bin_centre=(0.5, 0.15),
            pick_bin_yaw=0.3,
            place_bin_x=(0.05, 0.15),
            place_bin_y=(-0.6, -0.5),
            camera_height=(0.8, 0.8),
            n_candidates=(10, 24),
            grasp_rotation_limit=1.2,
            place_rotation_limit=math.pi / 2,
            velocity_limits=(2.0, 2.0, 3.0, 3.0, 3.0, 3.0),
            acceleration_limits=(6.0, 6.0, 8.0, 10.0, 10.0, 10.0),
        ),
        SceneSpec(
            name="deep_place_clean",
            seed=7,
            place_bin_wall_height=(0.15, 0.15),
            place_height=(-0.04, -0.02),
            depth_noise=0.0,
            dropout=0.0,
            n_objects=(5, 5),
            n_candidates=(14, 14),
            object_extent=0.12,
        ),
        SceneSpec(
            name="tall_walls_against",
            seed=8,
            pick_bin_wall_height=(0.16, 0.20),
            wall_objects=0.7,
            n_objects=(5, 6),
            n_candidates=(16, 20),
            camera_height=(0.8, 0.85),
        ),
    )


# --- the cells users have, by class --------------------------------------------------------------------------
# Each class is a spec; ``class_suite("dev")`` gives them with the seeds that tests and tuning use,
# ``class_suite("heldout")`` with seeds that nothing but ``make bench`` ever plans, and two classes of its own
# (combinations the development split does not have). A class's scenes are ``spec.seed + k`` for k < count.
DEV_SEED = 7100  # development scenes: seeds DEV_SEED + 100 * class + k
HELDOUT_SEED = 9300  # held-out scenes: seeds HELDOUT_SEED + 100 * class + k (no test or tuning uses them)
_VGA = dict(image_size=(640, 480), focal_length=(600.0, 600.0))
_HD = dict(image_size=(1280, 720), focal_length=(900.0, 900.0))


def _classes() -> tuple[SceneSpec, ...]:
    """The classes of issue-sized cells, development and held-out alike (names are the classes')."""
    common = dict(n_objects=(4, 7), n_candidates=(10, 28), pick_bin_wall_height=(0.12, 0.17), **_VGA)
    return (
        # objects lying on the table itself (the bin has no floor), the object extent set for the tallest
        SceneSpec(name="table_objects", pick_floor_thickness=(0.0, 0.0), object_height=(0.02, 0.08),
                  object_extent=0.12, **common),
        # a bin with a floor of its own, 4-6 cm thick, 12 cm of wall above it
        SceneSpec(name="floored_bin", pick_floor_thickness=(0.04, 0.06),
                  **{**common, "pick_bin_wall_height": (0.16, 0.18)}),
        # a camera tilted up to 25 degrees, grasps in its optical frame
        SceneSpec(name="tilted_camera", camera_tilt=(0.0, math.radians(25)), camera_height=(0.8, 0.95),
                  grasp_frame=OPTICAL_FRAME, **common),
        # approaches leaning 0-30 degrees about the jaw axis (a 6-DoF grasp planner's)
        SceneSpec(name="leaning_grasps", approach_lean=(0.0, math.radians(30)), **common),
        # tall clutter: objects up to 12 cm among 16 cm walls
        SceneSpec(name="tall_clutter", object_height=(0.06, 0.12), depth_encoding="16UC1",
                  **{**common, "pick_bin_wall_height": (0.16, 0.16), "n_objects": (6, 7)}),
        # the place bin on the robot's right, the pick bin on its left, slow limits
        SceneSpec(name="place_right", pick_bin_centre=(0.45, 0.2), place_bin_x=(0.0, 0.15),
                  place_bin_y=(-0.6, -0.5), velocity_limits=_UR_DEFAULT_VEL, acceleration_limits=_UR_DEFAULT_ACC,
                  **common),
    )


def _heldout_classes() -> tuple[SceneSpec, ...]:
    """Combinations only the held-out split has."""
    return (
        SceneSpec(name="table_lean_tilt", pick_floor_thickness=(0.0, 0.0), object_height=(0.02, 0.09),
                  object_extent=0.11, approach_lean=(0.0, math.radians(30)), camera_tilt=(0.0, math.radians(20)),
                  camera_height=(0.8, 0.95), grasp_frame=OPTICAL_FRAME, depth_encoding="16UC1",
                  n_objects=(4, 6), n_candidates=(10, 24), pick_bin_wall_height=(0.12, 0.16), **_HD),
        SceneSpec(name="floor_tall_right", pick_floor_thickness=(0.05, 0.05), pick_bin_wall_height=(0.17, 0.17),
                  object_height=(0.05, 0.12), approach_lean=(0.0, math.radians(15)), pick_bin_centre=(0.5, 0.15),
                  place_bin_x=(0.05, 0.15), place_bin_y=(-0.6, -0.5), n_objects=(5, 7), n_candidates=(12, 28),
                  **_VGA),
    )


def class_suite(split: str = "dev") -> tuple[SceneSpec, ...]:
    """The class specs of a split (``dev``: the seeds tests and tuning use; ``heldout``: seeds nothing else
    uses, and the held-out classes too), each with its first seed."""
    if split not in ("dev", "heldout"):
        raise ValueError(f"split must be 'dev' or 'heldout', not {split!r}")
    base = DEV_SEED if split == "dev" else HELDOUT_SEED
    specs = _classes() + (_heldout_classes() if split == "heldout" else ())
    return tuple(dataclasses.replace(s, seed=base + 100 * k) for k, s in enumerate(specs))
