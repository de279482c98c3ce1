"""The whole pick against a controller in the loop (``make demo``'s second part, and the tests'): a
``~/plan_pick`` request with ``approach`` and ``execute``, the approach executed by ``gomp_sim``, the gripper
closing, ``~/execute_transport``, the transport executed, the gripper opening; the timeline, and the executed
joint states against the planned trajectories at every sample.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gomp_ros.ros.sim import Running, accept, sample

GRIPPER_CLOSE = 0.28  # s, the paper's pipeline (d): the gripper closing
GRIPPER_OPEN = 0.28  # s, (f): opening it at the place
ARRIVED = 1e-4  # rad from a trajectory's last point, at rest: the motion is done
SETTLE_TIMEOUT = 10.0  # s beyond a motion's duration for the robot to be at its end
OFFSET_SPAN = 0.1  # s either side of the first moving sample searched for when the controller started


class JointLog:
    """Every /joint_states message a node receives: (header stamp s, positions (n,), velocities (n,))."""

    def __init__(self, node: Any, names: list[str]) -> None:
        from sensor_msgs.msg import JointState

        self.names = names
        self.samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.cond = threading.Condition()
        node.create_subscription(JointState, "/joint_states", self._on, 100)

    def _on(self, msg: Any) -> None:
        pos = dict(zip(msg.name, msg.position, strict=False))
        vel = dict(zip(msg.name, msg.velocity, strict=False))
        if not all(j in pos for j in self.names):
            return
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self.cond:
            self.samples.append((stamp, np.array([pos[j] for j in self.names]),
                                 np.array([vel.get(j, 0.0) for j in self.names])))
            self.cond.notify_all()

    def latest(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        with self.cond:
            return self.samples[-1] if self.samples else None

    def wait_at(self, q: np.ndarray, timeout: float) -> float | None:
        """The stamp (s) of the first sample from now on at ``q`` (n,) and at rest, None after ``timeout`` s."""
        end = time.monotonic() + timeout
        with self.cond:
            seen = len(self.samples)
            while True:
                for stamp, pos, vel in self.samples[seen:]:
                    if np.max(np.abs(pos - q)) <= ARRIVED and np.max(np.abs(vel)) <= 1e-6:
                        return stamp
                seen = len(self.samples)
                left = end - time.monotonic()
                if left <= 0 or not self.cond.wait(left):
                    return None

    def since(self, stamp: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
        with self.cond:
            return [s for s in self.samples if s[0] >= stamp]


def planned(traj_msg: Any, names: list[str]) -> Running:
    """A planned JointTrajectory as the controller interpolates it."""
    q0 = np.array(traj_msg.points[0].positions)
    run, why = accept(traj_msg, names, q0, np.zeros_like(q0), np.inf, 0.0)
    if run is None:
        raise ValueError(f"the planned trajectory is not one the controller takes: {why}")
    return run


def tracking_error(run: Running, samples: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """The largest joint distance (rad) of the executed ``samples`` from ``run`` over its duration, with the
    start (stamp s) that fits them best (the controller's start is not published: searched about the first
    sample that moved), and that start."""
    if not samples:
        return np.inf, 0.0
    stamps = np.array([s[0] for s in samples])
    qs = np.array([s[1] for s in samples])
    moved = np.nonzero(np.max(np.abs(qs - run.q[0]), axis=1) > 1e-9)[0]
    if not len(moved):
        return np.inf, 0.0
    first = stamps[moved[0]]

    def error(t0: float) -> float:
        inside = (stamps >= t0) & (stamps <= t0 + run.times[-1])
        if not inside.any():
            return np.inf
        return max(float(np.max(np.abs(sample(run, t - t0)[0] - q))) for t, q in zip(stamps[inside], qs[inside],
                                                                                       strict=True))

    grid = np.arange(first - OFFSET_SPAN, first + 1e-9, 0.0005)
    errors = [error(t0) for t0 in grid]
    best = float(grid[int(np.argmin(errors))])
    fine = np.linspace(best - 0.0005, best + 0.0005, 21)
    errors = [error(t0) for t0 in fine]
    k = int(np.argmin(errors))
    return float(errors[k]), float(fine[k])


@dataclass
class PickReport:
    ok: bool
    message: str
    planning_time: float = 0.0  # s, the node's
    approach: float = 0.0  # s, planned
    transport: float = 0.0  # s, planned
    approach_executed: float = 0.0  # s, from the approach's publication (the answer) to the robot at its end
    transport_executed: float = 0.0  # s, from ~/execute_transport's answer to the robot at its end
    cycle: float = 0.0  # s, from the request to the gripper open at the place
    errors: tuple[float, float] = (np.inf, np.inf)  # rad, executed against planned, approach and transport
    samples: dict[str, list] = field(default_factory=dict)
    result: Any = None


def whole_pick(client: Any, plan_cli: Any, transport_cli: Any, log: JointLog, request: Any, names: list[str],
               call: Any, timeout: float = 120.0) -> PickReport:
    """Plan ``request`` (approach and execute set here) through ``plan_cli``, let the controller execute the
    approach, close the gripper, ``~/execute_transport``, execute the transport, open the gripper; ``call``
    (client, cli, request, timeout) -> the service's response (or None)."""
    from std_srvs.srv import Trigger

    request.approach, request.execute = True, True
    t0 = time.monotonic()
    response = call(client, plan_cli, request, timeout)
    if response is None:
        return PickReport(False, "no answer to the request")
    result = response.result
    report = PickReport(False, result.message, result.planning_time, result.approach_duration, result.duration,
                        result=result)
    if not result.success or not result.executed:
        return report
    approach, transport = planned(result.approach, names), planned(result.trajectory, names)
    if not _executed(log, approach, "approach", log.latest()[0] if log.latest() else 0.0, report):
        return report
    time.sleep(GRIPPER_CLOSE)  # (the gripper closing)
    answer = call(client, transport_cli, Trigger.Request(), timeout)
    if answer is None or not answer.success:
        report.message = f"~/execute_transport: {answer.message if answer is not None else 'no answer'}"
        return report
    if not _executed(log, transport, "transport", log.latest()[0], report):
        return report
    time.sleep(GRIPPER_OPEN)  # (the gripper opening)
    report.cycle = time.monotonic() - t0
    report.errors = (tracking_error(approach, report.samples["approach"])[0],
                     tracking_error(transport, report.samples["transport"])[0])
    report.ok = True
    return report


def _executed(log: JointLog, run: Running, name: str, sent: float, report: PickReport) -> bool:
    """Wait for the robot at the end of ``run`` (published at stamp ``sent`` s), and note in ``report`` how long
    it took and the samples on the way (``name``: approach or transport); False when it does not get there."""
    at = log.wait_at(run.q[-1], run.times[-1] + SETTLE_TIMEOUT)
    if at is None:
        report.message = f"the robot did not reach the end of the {name}"
        return False
    setattr(report, f"{name}_executed", at - sent)
    report.samples[name] = [s for s in log.since(sent - 0.05) if s[0] <= at]
    return True


def timeline(r: PickReport) -> str:
    """The pick's timeline as printed lines."""
    rows = [("planning (node)", r.planning_time, ""),
            ("approach", r.approach_executed, f"planned {r.approach:.3f} s"),
            ("gripper closing", GRIPPER_CLOSE, ""),
            ("transport", r.transport_executed, f"planned {r.transport:.3f} s"),
            ("gripper opening", GRIPPER_OPEN, ""),
            ("cycle", r.cycle, "request to gripper open, the calls between included")]
    return "\n".join(f"  {name:<16} {t:7.3f} s  {note}" for name, t, note in rows)


def plot_pick(r: PickReport, names: list[str], path: Path) -> Path:
    """Joint positions of both motions, planned (lines) and executed (dots), side by side."""
    from gomp_ros.tools.plots import plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), squeeze=False)
    for ax, key, msg in ((axes[0, 0], "approach", r.result.approach), (axes[0, 1], "transport", r.result.trajectory)):
        run = planned(msg, names)
        err, t0 = tracking_error(run, r.samples.get(key, []))
        t = np.linspace(0.0, run.times[-1], 400)
        q = np.array([sample(run, x)[0] for x in t])
        for j in range(q.shape[1]):
            line, = ax.plot(t, q[:, j], lw=1.2, label=names[j])
            done = [(s[0] - t0, s[1][j]) for s in r.samples.get(key, []) if 0 <= s[0] - t0 <= run.times[-1]]
            if done:
                ax.plot(*zip(*done, strict=True), ".", ms=2.5, color=line.get_color())
        ax.set_title(f"{key}: {run.times[-1]:.3f} s planned, executed within {err:.1e} rad")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("joint position (rad)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
