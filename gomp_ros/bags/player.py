"""Play a recorded bag into live topics (rosbags -> rclpy raw publish), in recorded order and timing.

ros2 bag is not on PyPI; this is what the bag replay test and ``make demo`` use instead. The CDR bytes in
the bag go to the wire as they are.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import QoSProfile

from gomp_ros.bags.bagio import BagMessage, read_bag
from gomp_ros.ros.rosmsg import ros_type


class BagPlayer:
    """Publishers for a bag's topics on ``node``; ``play`` sends the messages."""

    def __init__(self, node: Node, bag: str | Path, topics: Iterable[str] | None = None) -> None:
        self.messages: list[BagMessage] = list(read_bag(bag, topics=topics))
        self.node = node
        self.publishers = {}
        for m in self.messages:
            if m.topic not in self.publishers:
                self.publishers[m.topic] = node.create_publisher(ros_type(m.msgtype), m.topic, QoSProfile(depth=50))

    def wait_for_subscribers(self, topics: Iterable[str], timeout: float = 20.0) -> bool:
        """Block until every topic in ``topics`` has a subscriber (DDS discovery), or ``timeout`` s."""
        end = time.monotonic() + timeout
        wanted = [t for t in topics if t in self.publishers]
        while time.monotonic() < end:
            if all(self.publishers[t].get_subscription_count() > 0 for t in wanted):
                return True
            time.sleep(0.05)
        return False

    def play(self, rate: float = 1.0, on_message: Callable[[int, BagMessage], None] | None = None) -> None:
        """Publish every message at its recorded time offset (divided by ``rate``)."""
        if not self.messages:
            return
        t_bag0 = self.messages[0].timestamp_ns
        t0 = time.monotonic()
        for i, m in enumerate(self.messages):
            due = t0 + (m.timestamp_ns - t_bag0) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.publishers[m.topic].publish(m.raw)
            if on_message is not None:
                on_message(i, m)
