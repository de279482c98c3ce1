#!/usr/bin/env python3
"""Fit the planner's sphere model of the arm to the URDF's collision meshes and store it.

Usage (from the repository root)::

    .venv/bin/python tools/fit_spheres.py [--urdf URDF] [--out FILE] [--delta M] [--max-radius M]

Defaults: example-robot-data's ``ur5_robot.urdf`` into ``gomp_ros/core/data/ur5_spheres.npz``. (The node fits
any other arm's spheres itself at its first start and caches them: ``collision.arm_spheres``.) Per link it prints the
fine spheres, the coarse balls and their radii. Deterministic: the same meshes give the same file. Re-run it
after changing the URDF's collision meshes (a test compares the stored hashes with the installed meshes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_REPO_ROOT))

from gomp_ros.core.collision import ARM_BALL_RADIUS, DELTA, PLANNED_LINKS, UR5_SPHERES, fit_arm, save_spheres  # noqa: E402
from gomp_ros.core.description import from_file  # noqa: E402
from gomp_ros.core.robot import default_urdf_path  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fit_spheres.py", description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", type=Path, default=None, help="the robot's URDF (default: example-robot-data's UR5)")
    parser.add_argument("--out", type=Path, default=UR5_SPHERES, help=f"output .npz (default {UR5_SPHERES})")
    parser.add_argument("--delta", type=float, default=DELTA, help=f"fine sphere radius, m (default {DELTA})")
    parser.add_argument("--max-radius", type=float, default=ARM_BALL_RADIUS,
                        help=f"largest coarse ball, m (default {ARM_BALL_RADIUS})")
    parser.add_argument("--links", default=",".join(PLANNED_LINKS),
                        help="comma-separated links (default: the UR arm from the upper arm on)")
    args = parser.parse_args(argv)
    urdf = args.urdf or default_urdf_path()
    t0 = time.perf_counter()
    model, meshes = fit_arm(from_file(urdf), tuple(args.links.split(",")), args.delta, args.max_radius)
    for link in dict.fromkeys(model.frames):
        balls = [b for b, f in enumerate(model.frames) if f == link]
        groups = range(model.group_start[balls[0]], model.group_start[balls[-1] + 1])
        fine = int(sum(model.fine_start[g + 1] - model.fine_start[g] for g in groups))
        radii = model.radii[balls]
        print(f"{link:16s} {fine:6d} fine spheres, {len(balls):3d} balls, radius {radii.min():.3f}-{radii.max():.3f} m")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_spheres(args.out, model, meshes, Path(urdf).name)
    print(f"{model.n_balls} balls, {len(model.group_radii)} groups, {len(model.fine)} fine spheres of "
          f"{model.delta * 1000:.1f} mm -> {args.out} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
