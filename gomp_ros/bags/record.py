"""``python -m gomp_ros.bags.record OUT_BAG [--duration S]``: record the planner's input topics into a bag.

``ros2 bag record`` does the same where ros2cli is installed; this one needs only the pip wheels. It
writes what it receives as it arrives (raw CDR, MCAP storage) until SIGINT or ``--duration``; the bag
replays with ``gomp_replay`` or into a live node (``gomp_ros.bags.player``). Remap topics with ``--ros-args -r``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions

from gomp_ros.bags.bagio import BagWriter
from gomp_ros.ros.rosmsg import ros_type

TOPICS = {
    "/camera/depth/image_rect_raw": ("sensor_msgs/msg/Image", qos_profile_sensor_data),
    "/camera/depth/camera_info": ("sensor_msgs/msg/CameraInfo", qos_profile_sensor_data),
    "/joint_states": ("sensor_msgs/msg/JointState", qos_profile_sensor_data),
    "/grasp_candidates": ("geometry_msgs/msg/PoseArray", QoSProfile(depth=10)),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args_in = rclpy.utilities.remove_ros_args(argv)[1:]
    ap = argparse.ArgumentParser(prog="gomp_record", description=__doc__.splitlines()[0])
    ap.add_argument("out_bag", type=Path)
    ap.add_argument("--duration", type=float, default=0.0, help="seconds to record (0: until Ctrl-C)")
    args = ap.parse_args(args_in)
    if args.out_bag.exists():
        print(f"gomp_record: {args.out_bag} already exists", file=sys.stderr)
        return 2
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = Node("gomp_record")
    lock = threading.Lock()
    with BagWriter(args.out_bag) as bag:
        for topic, (msgtype, qos) in TOPICS.items():
            bag.add_topic(topic, msgtype)

            def write(raw: bytes, topic: str = topic) -> None:
                with lock:
                    bag.write(topic, raw, time.time_ns())

            node.create_subscription(ros_type(msgtype), topic, write, qos, raw=True)
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        while not stop.is_set() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        counts = dict(bag.counts)
    node.destroy_node()
    rclpy.try_shutdown()
    print("gomp_record: " + ", ".join(f"{t}: {n}" for t, n in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
