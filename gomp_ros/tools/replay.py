"""``gomp_replay IN_BAG OUT_BAG [--params-file F]``: plan every recorded request offline.

For each PoseArray on /grasp_candidates (bag order) it plans against the latest depth image and camera info
recorded before it (each image mapped as it is read, or as its camera info is when that comes after it, as the
node maps the latest image while it waits), writes a PlanResult on /gomp_planner/result (always) and, on
success, the trajectory on the driver topic, and prints one JSON line per request. Exit 0 when the bag was
processed; non-zero with a one-line reason for an unreadable bag, a bad params file or missing topics.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from gomp_ros.bags.bagio import BagError, BagWriter, bag_info, make_typestore, read_bag
from gomp_ros.core.assembly import prepare
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.description import DescriptionError
from gomp_ros.core.heightmap import MapCache
from gomp_ros.core.params import ParameterError, load_params_file
from gomp_ros.core.results import InvalidInput, PlanOutcome
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, failed, plan
from gomp_ros.ros.convert import plan_request, plan_result_msg, premap, stamp_ns, trajectory_msg

TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_INFO = "/camera/depth/camera_info"
TOPIC_GRASPS = "/grasp_candidates"
TOPIC_RESULT = "/gomp_planner/result"
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
DEFAULT_PARAMS = Path(__file__).resolve().parents[2] / "config" / "gomp_planner.yaml"


class ReplayError(Exception):
    """Stops the replay with a one-line reason (non-zero exit)."""


def default_params_file() -> Path:
    """The package's default parameter file (source tree or installed share directory)."""
    if DEFAULT_PARAMS.is_file():
        return DEFAULT_PARAMS
    return Path(sys.prefix) / "share" / "gomp_ros" / "config" / "gomp_planner.yaml"


def build_request(depth_msg: Any, info_msg: Any, grasps_msg: Any, cfg: PlannerConfig) -> PlanRequest:
    """A PlanRequest from the three messages; InvalidInput when the scene itself is unusable."""
    if depth_msg is None:
        raise InvalidInput("no depth image was recorded before this request")
    if info_msg is None:
        raise InvalidInput("no camera_info was recorded before this request")
    return plan_request(depth_msg, info_msg, grasps_msg, cfg)


def summary_line(index: int, stamp: int, outcome: PlanOutcome) -> str:
    best = outcome.best
    return json.dumps({
        "request": index, "stamp_ns": stamp, "success": outcome.success, "message": outcome.message,
        "grasp_index": outcome.chosen, "duration": round(best.duration, 6) if best else 0.0,
        "planning_time": round(outcome.planning_time, 4),
        "candidates": [{"index": c.index, "status": c.status.name.lower(), "duration": round(c.duration, 6),
                        "planning_time": round(c.planning_time, 4), "message": c.message}
                       for c in outcome.candidates],
    })


def replay(in_bag: Path, out_bag: Path, cfg: PlannerConfig, out=sys.stdout) -> int:
    """Replay ``in_bag`` into ``out_bag``; returns the number of requests planned."""
    try:
        info = bag_info(in_bag)
    except BagError as exc:
        raise ReplayError(str(exc)) from exc
    if TOPIC_GRASPS not in info.topics:
        raise ReplayError(f"{in_bag}: no {TOPIC_GRASPS} topic (found {', '.join(sorted(info.topics)) or 'none'})")
    missing = [t for t in (TOPIC_DEPTH, TOPIC_INFO) if t not in info.topics]
    if missing:
        raise ReplayError(f"{in_bag}: missing topics {', '.join(missing)}")
    store = make_typestore()
    types = store.types.__getitem__
    depth = cam = mapped = None
    n = 0
    maps = MapCache()
    with PlannerPool(cfg) as pool, BagWriter(out_bag, typestore=store) as writer:
        writer.add_topic(TOPIC_RESULT, "gomp_interfaces/msg/PlanResult")
        writer.add_topic(TOPIC_TRAJECTORY, "trajectory_msgs/msg/JointTrajectory")
        try:
            for m in read_bag(in_bag, topics=[TOPIC_DEPTH, TOPIC_INFO, TOPIC_GRASPS], typestore=store):
                if m.topic in (TOPIC_DEPTH, TOPIC_INFO):
                    if m.topic == TOPIC_DEPTH:
                        depth = m.msg
                    else:
                        cam = m.msg
                    # an image is mapped once it and a camera info are both there, whichever came first (a
                    # driver's info may be recorded just after its image: the next request finds the map built)
                    if depth is not None and cam is not None and depth is not mapped:
                        premap(maps, depth, cam, cfg)
                        mapped = depth
                else:
                    t0 = time.perf_counter()
                    try:
                        req = build_request(depth, cam, m.msg, cfg)
                        outcome = plan(pool, req, cfg, t0=t0, maps=maps)
                    except InvalidInput as exc:
                        outcome = failed(str(exc), len(m.msg.poses), t0)
                    stamp = stamp_ns(m.msg.header)
                    writer.write(TOPIC_RESULT, plan_result_msg(outcome, cfg, stamp, types), m.timestamp_ns)
                    if outcome.success:
                        best = outcome.best
                        writer.write(TOPIC_TRAJECTORY,
                                     trajectory_msg(best.trajectory, cfg.prefixed_joint_names, types),
                                     m.timestamp_ns)
                    print(summary_line(n, stamp, outcome), file=out, flush=True)
                    n += 1
        except BagError as exc:
            raise ReplayError(str(exc)) from exc
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gomp_replay", description=__doc__.splitlines()[0])
    ap.add_argument("in_bag", type=Path)
    ap.add_argument("out_bag", type=Path)
    ap.add_argument("--params-file", type=Path, default=None,
                    help="ROS 2 parameter file (gomp_planner: ros__parameters:); default: the package's")
    args = ap.parse_args(argv)
    try:
        params = load_params_file(args.params_file or default_params_file())
        cfg = PlannerConfig.from_params(params)
    except ParameterError as exc:
        print(f"gomp_replay: {exc}", file=sys.stderr)
        return 2
    if args.out_bag.exists():
        print(f"gomp_replay: {args.out_bag} already exists", file=sys.stderr)
        return 2
    if cfg.description is None:
        print("gomp_replay: robot.description_source is 'topic': a replay takes its robot from "
              "robot.description_file (source 'file') or the bundled one", file=sys.stderr)
        return 2
    try:
        prepare(cfg.description, tuple(cfg.joint_names), cfg.tf_prefix, cfg.tcp_offset)
    except DescriptionError as exc:
        print(f"gomp_replay: the robot description is refused: {exc}", file=sys.stderr)
        return 2
    try:
        replay(args.in_bag, args.out_bag, cfg)
    except (ReplayError, BagError) as exc:
        print(f"gomp_replay: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
