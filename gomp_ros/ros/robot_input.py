"""The robot's description from ``/robot_description`` (``robot.description_source: topic``).

``robot_state_publisher`` (and the UR driver's launch) publish the description once, transient-local; the
subscription is transient-local too, so a description published before the node started arrives. Each new
text is made ready (``assembly.prepare``: the chain, its kinematics, its spheres fitted and cached if new) on a
thread of its own, then handed to the node, which takes it up for the next request; one that is refused is
logged with its reason and kept as the reason requests are refused until a good one comes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from gomp_ros.core.assembly import Prepared, prepare
from gomp_ros.core.description import DESCRIPTION_TOPIC, DescriptionError, RobotDescription, from_text

#: what ``robot_state_publisher`` offers: reliable, transient local, the latest one
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


class DescriptionInput:
    """Subscribes to ``/robot_description`` and prepares each new description off the executor.

    names: () -> (joint names, prefix, TCP offset) the description is prepared for (the current parameters);
    accept(description, prepared): called (from this input's thread) with each good one.
    """

    def __init__(self, node: Node, group: CallbackGroup, names: Callable[[], tuple],
                 accept: Callable[[RobotDescription, Prepared], None]) -> None:
        self._node, self._names, self._accept = node, names, accept
        self._wake = threading.Condition()
        self._text: str | None = None  # the newest text received, not prepared yet
        self._done: str | None = None  # the last text prepared (accepted or refused)
        self._closed = False
        self.refused: str | None = None  # why the latest description was refused (None: it was not)
        self.preparing = False  # a description is being made ready (a new arm's spheres: seconds)
        self.received = 0
        self.topic = node.resolve_topic_name(DESCRIPTION_TOPIC)
        node.create_subscription(String, DESCRIPTION_TOPIC, self._on_message, DESCRIPTION_QOS, callback_group=group)
        self._thread = threading.Thread(target=self._run, name="robot_description", daemon=True)
        self._thread.start()

    def _on_message(self, msg: String) -> None:
        with self._wake:
            self.received += 1
            self._text = msg.data
            self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                while self._text is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                text, self._text = self._text, None
            if text == self._done:
                continue  # the same description again (a late joiner's transient-local copy)
            self._done = text
            self.preparing = True
            try:
                self._take(text)
            finally:
                self.preparing = False

    def _take(self, text: str) -> None:
        log = self._node.get_logger()
        try:
            description = from_text(text, self.topic)
            joints, prefix, tcp = self._names()
            ready = prepare(description, tuple(joints), prefix, tcp)
        except DescriptionError as exc:
            self.refused = str(exc)
            log.error(f"robot description refused: {exc}")
            return
        except Exception as exc:  # a description must never take the node down
            self.refused = f"{type(exc).__name__}: {exc}"
            log.error(f"robot description refused: {self.refused}")
            return
        self.refused = None
        self._accept(description, ready)
        log.info(f"robot description taken up: {ready.summary}")

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()
