"""``gomp_sim``: a stand-in for the UR driver's ``scaled_joint_trajectory_controller`` (speed scaling 1), for
running a pick with a controller in the loop where there is no robot.

Subscribes to the driver topic (``/scaled_joint_trajectory_controller/joint_trajectory``), interpolates each
trajectory as ``joint_trajectory_controller`` does (cubic between points with positions and velocities,
quintic with accelerations, linear with positions only; from the current state to the first point when that
point's ``time_from_start`` is above 0), and publishes ``/joint_states`` at ``rate`` Hz (125, the UR's control
rate) from its own process. A new trajectory replaces the one running, as the controller's does. It rejects, with a
logged reason, a trajectory whose joints are not its own, whose times do not increase, whose values are not
finite, whose last velocity is not zero, or whose first point is further than ``state_tolerance`` (rad, 0.2:
the UR driver's ``trajectory`` tolerance) from the current state.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from gomp_ros.core.params import UR_JOINTS

HOME = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]  # rad: the arm above its base, elbow up, wrist down
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
TOPIC_JOINTS = "/joint_states"
VELOCITY_EPS = float(np.finfo(float).eps)  # the controller's test of a final velocity (rad/s)


@dataclass(frozen=True)
class Running:
    """A trajectory being executed: times (K,) s from ``start`` (s, the node's clock), positions, velocities,
    accelerations (K, n) (velocities and accelerations: None when the message has none)."""

    start: float
    times: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    a: np.ndarray | None

    @property
    def end(self) -> float:
        return self.start + float(self.times[-1])


def sample(run: Running, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity (n,) of ``run`` at ``t`` s after its start (held at the last point after it)."""
    times = run.times
    if t >= times[-1]:
        return run.q[-1].copy(), np.zeros(run.q.shape[1]) if run.v is None else run.v[-1].copy()
    t = max(t, float(times[0]))
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
    h = float(times[k + 1] - times[k])
    s = (t - float(times[k])) / h
    q0, q1 = run.q[k], run.q[k + 1]
    if run.v is None:  # positions only: linear
        return q0 + s * (q1 - q0), (q1 - q0) / h
    v0, v1 = run.v[k] * h, run.v[k + 1] * h
    if run.a is None:  # cubic Hermite
        pos = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * v0 + (-2 * s**3 + 3 * s**2) * q1 \
            + (s**3 - s**2) * v1
        vel = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * q1
               + (3 * s**2 - 2 * s) * v1) / h
        return pos, vel
    a0, a1 = run.a[k] * h * h, run.a[k + 1] * h * h  # quintic: positions, velocities and accelerations met
    c0, c1, c2 = q0, v0, a0 / 2
    c3 = 10 * (q1 - q0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * (q1 - q0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * (q1 - q0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    vel = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
    return pos, vel


def accept(msg, names: list[str], q_now: np.ndarray, v_now: np.ndarray, tolerance: float, now: float
           ) -> tuple[Running | None, str]:
    """The trajectory of a JointTrajectory message, in the order of ``names``, starting ``now`` (s), or why the
    controller rejects it."""
    if sorted(msg.joint_names) != sorted(names):
        return None, f"its joints {list(msg.joint_names)} are not the controller's {names}"
    if not msg.points:
        return None, "it has no points"
    order = [list(msg.joint_names).index(j) for j in names]
    n = len(names)
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    if np.any(np.diff(times) <= 0) or times[0] < 0:
        return None, "its points' time_from_start do not increase strictly"

    def field(name: str) -> np.ndarray | None:
        rows = [list(getattr(p, name)) for p in msg.points]
        if all(len(r) == 0 for r in rows):
            return None
        if any(len(r) != n for r in rows):
            raise ValueError(f"a point has {name} of another size than {n} joints")
        return np.array(rows, dtype=float)[:, order]

    try:
        q, v, a = field("positions"), field("velocities"), field("accelerations")
    except ValueError as exc:
        return None, str(exc)
    if q is None:
        return None, "its points have no positions"
    if a is not None and v is None:
        return None, "its points have accelerations but no velocities"
    if not all(np.all(np.isfinite(x)) for x in (q, v, a) if x is not None):
        return None, "a value is not finite"
    if v is not None and np.any(np.abs(v[-1]) > VELOCITY_EPS):
        return None, "its last point's velocity is not zero"
    if times[0] > 0:  # from the current state to the first point, as the controller does
        times = np.concatenate([[0.0], times])
        q = np.vstack([q_now, q])
        v = None if v is None else np.vstack([v_now, v])
        a = None if a is None else np.vstack([np.zeros(n), a])
    gap = float(np.max(np.abs(q[0] - q_now)))
    if gap > tolerance:
        return None, (f"its first point is {gap:.3f} rad from the current state (state tolerance "
                      f"{tolerance:g} rad)")
    return Running(now, times, q, v, a), ""


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    class GompSim(Node):
        def __init__(self) -> None:
            super().__init__("gomp_sim")
            prefix = self.declare_parameter("tf_prefix", "").value
            self.names = [prefix + j for j in self.declare_parameter("joint_names", list(UR_JOINTS)).value]
            q0 = np.array(self.declare_parameter("initial_positions", HOME).value, dtype=float)
            if len(q0) != len(self.names) or not np.all(np.isfinite(q0)):
                raise ValueError(f"initial_positions: {len(self.names)} finite values expected, got {list(q0)}")
            self.rate = float(self.declare_parameter("rate", 125.0).value)
            self.tolerance = float(self.declare_parameter("state_tolerance", 0.2).value)
            self.q, self.v = q0, np.zeros_like(q0)
            self.running: Running | None = None
            self.lock = threading.Lock()
            self.pub = self.create_publisher(JointState, TOPIC_JOINTS, QoSProfile(depth=10))
            self.create_subscription(JointTrajectory, TOPIC_TRAJECTORY, self.on_trajectory, QoSProfile(depth=10))
            self.create_timer(1.0 / self.rate, self.tick)
            self.get_logger().info(f"ready: {TOPIC_TRAJECTORY} -> {TOPIC_JOINTS} at {self.rate:g} Hz, "
                                   f"state tolerance {self.tolerance:g} rad, at {np.round(q0, 3).tolist()}")

        def now(self) -> tuple[float, Any]:
            """The node's clock now: s, and as a message (the joint states are stamped with the instant they
            are sampled at)."""
            t = self.get_clock().now()
            return t.nanoseconds * 1e-9, t.to_msg()

        def on_trajectory(self, msg: JointTrajectory) -> None:
            now, _ = self.now()
            with self.lock:
                run, why = accept(msg, self.names, self.q, self.v, self.tolerance, now)
                if run is None:
                    self.get_logger().error(f"trajectory rejected: {why}")
                    return
                self.running = run
            self.get_logger().info(f"executing a trajectory of {len(msg.points)} points, {run.times[-1]:.3f} s")

        def tick(self) -> None:
            now, stamp = self.now()
            with self.lock:
                if self.running is not None:
                    self.q, self.v = sample(self.running, now - self.running.start)
                    if now >= self.running.end:
                        self.get_logger().info("trajectory done")
                        self.running = None
                q, v = self.q.copy(), self.v.copy()
            msg = JointState(name=self.names, position=q.tolist(), velocity=v.tolist())
            msg.header.stamp = stamp
            self.pub.publish(msg)

    rclpy.init(args=sys.argv if argv is None else argv, signal_handler_options=SignalHandlerOptions.NO)
    import signal

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    try:
        node = GompSim()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except ValueError as exc:
        print(f"gomp_sim: invalid parameter: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
