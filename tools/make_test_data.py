#!/usr/bin/env python3
"""Regenerate the recorded scenes in ``test/data/`` and the figures recorded with them.

Usage (from the repository root, in the venv)::

    .venv/bin/python tools/make_test_data.py [--only NAME] [--figures-only]

Each scene is a directory ``test/data/<name>/`` with ``bag/`` (a ROS 2 bag as ``ros2 bag record`` writes
it), ``params.yaml`` (the node's parameters for that cell), ``scene.json`` (ground truth) and
``expected.json``: per request, what ``gomp_replay`` planned when the scene was made (success, chosen
candidate, motion time, per-candidate statuses). The tests replay the bags and compare with these figures
(a regression guard), with tolerances, since planning depends on timing.

The ``sample`` scene is the demo's and matches ``config/gomp_planner.yaml`` (camera, place, boxes); this
script rewrites those values in the config when the sample changes.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from gomp_ros.scenegen import OPTICAL_FRAME, SceneSpec, generate, write_scene

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "test" / "data"
CONFIG = REPO / "config" / "gomp_planner.yaml"
BUDGET = 30.0  # s, planner.time_budget for the recorded figures (so they do not depend on speed)

SCENES: dict[str, tuple[str, SceneSpec, int]] = {
    # name: (what it tests, spec, seed)
    "sample": ("the demo's cell: straight-down camera over a bin at x = 0.5 m, 32FC1, base_link grasps, "
               "a place bin to the left; matches config/gomp_planner.yaml",
               SceneSpec(name="sample", pick_bin_centre=(0.5, -0.1), camera_height=(0.8, 0.8), n_objects=(5, 5),
                         n_candidates=(12, 12), place_bin_x=(0.1, 0.1), place_bin_y=(0.55, 0.55),
                         place_yaw=(0.0, 0.0), place_height=(0.04, 0.04)), 11),
    "tilted_mm_optical": ("16UC1 millimetres, camera tilted 15-20 deg (occlusion shadows), grasps in the "
                          "camera's optical frame",
                          SceneSpec(name="tilted_mm_optical", depth_encoding="16UC1", camera_height=(0.85, 0.9),
                                    camera_tilt=(math.radians(15), math.radians(20)), grasp_frame=OPTICAL_FRAME,
                                    n_objects=(5, 5), n_candidates=(10, 10), depth_noise=0.002), 12),
    "crowded_tall": ("8 objects up to 12 cm tall, 16 candidates, a bin further right and a place bin "
                     "behind the robot's left",
                     SceneSpec(name="crowded_tall", pick_bin_centre=(0.45, -0.25), n_objects=(8, 8),
                               n_candidates=(16, 16), object_height=(0.06, 0.12),
                               object_long_side=(0.03, 0.08), place_bin_x=(-0.1, -0.05),
                               place_bin_y=(0.5, 0.55)), 13),
    "slow_fixed_sqlite": ("sqlite3 storage; UR default joint speeds (1.05 rad/s, 1.4 rad/s^2) and no grasp "
                          "or place rotation allowed",
                          SceneSpec(name="slow_fixed_sqlite", n_objects=(3, 3), n_candidates=(6, 6),
                                    velocity_limits=(1.05,) * 6, acceleration_limits=(1.4,) * 6,
                                    grasp_rotation_limit=0.0, place_rotation_limit=0.0, place_yaw=(0.0, 0.0)),
                          16),
    "deep_place_right": ("place inside a deep bin on the robot's right (the held object goes below its "
                         "rim), turned pick bin, uneven joint limits",
                         SceneSpec(name="deep_place_right", pick_bin_centre=(0.5, 0.15), pick_bin_yaw=0.3,
                                   place_bin_x=(0.05, 0.1), place_bin_y=(-0.6, -0.55),
                                   place_bin_wall_height=(0.15, 0.15), place_height=(-0.04, -0.03),
                                   n_objects=(4, 4), n_candidates=(8, 8),
                                   velocity_limits=(2.0, 2.0, 3.0, 3.0, 3.0, 3.0),
                                   acceleration_limits=(6.0, 6.0, 8.0, 10.0, 10.0, 10.0)), 15),
    "walls_corners": ("a bin with 18 cm walls, most objects against a wall or in a corner: grasps beside tall "
                      "walls, where the gripper's body and the wrist come near them",
                      SceneSpec(name="walls_corners", pick_bin_wall_height=(0.18, 0.18), wall_objects=0.8,
                                n_objects=(5, 5), n_candidates=(10, 10), camera_height=(0.85, 0.85)), 16),
}
STORAGE = {"slow_fixed_sqlite": "sqlite3"}


def record(name: str, figures_only: bool = False) -> dict:
    """Write scene ``name`` (unless ``figures_only``: its bag as it is) and replay it once; returns its
    expected figures."""
    what, spec, seed = SCENES[name]
    out = DATA / name
    if not figures_only:
        if out.exists():
            shutil.rmtree(out)
        truth = generate(spec, seed)
        write_scene(truth, spec, out, storage=STORAGE.get(name, "mcap"))
    params = yaml.safe_load((out / "params.yaml").read_text())
    params["gomp_planner"]["ros__parameters"]["planner"]["time_budget"] = BUDGET
    with tempfile.TemporaryDirectory() as tmp:
        pfile = Path(tmp) / "params.yaml"
        pfile.write_text(yaml.safe_dump(params))
        run = subprocess.run([sys.executable, "-m", "gomp_ros.tools.replay", str(out / "bag"), str(Path(tmp) / "out"),
                              "--params-file", str(pfile)], capture_output=True, text=True, check=True)
    requests = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    expected = {"what": what, "seed": seed, "time_budget": BUDGET, "requests": [
        {"success": r["success"], "grasp_index": r["grasp_index"], "duration": r["duration"],
         "statuses": [c["status"] for c in r["candidates"]], "durations": [c["duration"] for c in r["candidates"]]}
        for r in requests]}
    (out / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    return expected


def _float(v: float) -> str:
    """A YAML float rcl reads as a double (rcl refuses lists mixing 1 and 0.5)."""
    text = f"{float(v):.6g}"
    return text if any(c in text for c in ".en") else text + ".0"


def sync_config() -> None:
    """Make config/gomp_planner.yaml describe the sample cell (camera, place, boxes), comments kept."""
    params = yaml.safe_load((DATA / "sample" / "params.yaml").read_text())["gomp_planner"]["ros__parameters"]
    text = CONFIG.read_text()
    for key, value in (("pose_in_base", params["camera"]["pose_in_base"]), ("pose", params["place"]["pose"]),
                       ("boxes", params["obstacles"]["boxes"])):
        flow = "[" + ", ".join(_float(v) for v in value) + "]"
        text, n = re.subn(rf"(\n\s+{key}: )\[[^\]]*\]", lambda m, f=flow: m.group(1) + f, text, count=1)
        if n != 1:
            raise SystemExit(f"make_test_data: no '{key}:' list in {CONFIG}")
    CONFIG.write_text(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None)
    ap.add_argument("--figures-only", action="store_true",
                    help="keep the bags and scenes, record only what the planner makes of them (expected.json)")
    args = ap.parse_args()
    names = [n for n in SCENES if args.only in (None, n)]
    for name in names:
        exp = record(name, args.figures_only)
        ok = sum(s == "success" for r in exp["requests"] for s in r["statuses"])
        total = sum(len(r["statuses"]) for r in exp["requests"])
        print(f"{name}: {len(exp['requests'])} requests, {ok}/{total} candidates planned, chosen "
              f"{[r['duration'] for r in exp['requests']]} s")
    if "sample" in names and not args.figures_only:
        sync_config()
    return 0


if __name__ == "__main__":
    sys.exit(main())
