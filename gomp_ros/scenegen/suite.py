"""A handful of varied scene specs for tests and benchmarks (:func:`scene_suite`)."""

from __future__ import annotations

import math

from .model import OPTICAL_FRAME, SceneSpec

__all__ = ["scene_suite"]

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
