"""Helpers for the end-to-end tests of the ``gomp_planner`` node (``test_node.py``).

The node runs as a real subprocess (its console script in the repo venv) with its output in a log file; the
test talks to it through one rclpy client node, in a context of its own, spun by a background thread.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from helpers import console_script
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

NODE = "gomp_planner"


def written_cell(root: Path, spec: Any, seed: int) -> dict[str, Any]:
    """A generated cell (``scenegen``: ``spec``, ``seed``) written to ``root`` (its bag and params.yaml): the
    directory, the ground truth, the bag's first raw message of each topic and the node's parameter tree."""
    import yaml

    from gomp_ros.bags.bagio import read_bag
    from gomp_ros.scenegen import generate, write_scene

    truth = generate(spec, seed)
    write_scene(truth, spec, root)
    raw: dict[str, bytes] = {}
    for m in read_bag(root / "bag"):
        raw.setdefault(m.topic, bytes(m.raw))
    params = yaml.safe_load((root / "params.yaml").read_text())["gomp_planner"]["ros__parameters"]
    return {"dir": root, "truth": truth, "raw": raw, "params": params}


def cell_request(cell: dict[str, Any], budget: float) -> Any:
    """A ``~/plan_pick`` request of a ``written_cell``'s first grasps, depth image and camera info."""
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image

    from gomp_interfaces.srv import PlanPick

    raw = cell["raw"]
    return PlanPick.Request(grasps=deserialize_message(raw["/grasp_candidates"], PoseArray),
                            depth=deserialize_message(raw["/camera/depth/image_rect_raw"], Image),
                            camera_info=deserialize_message(raw["/camera/depth/camera_info"], CameraInfo),
                            time_budget=budget)


def planner_exe() -> str:
    """The ``gomp_planner`` console script of the interpreter running the tests (the repo venv)."""
    return console_script("gomp_planner")


def node_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


class NodeProcess:
    """``gomp_planner --ros-args --params-file F`` as a subprocess (or ``command``, another node's); stdout and
    stderr go to ``log_path``."""

    def __init__(self, params_file: Path | None, log_path: Path, extra_args: Sequence[str] = (),
                 command: Sequence[str] | None = None) -> None:
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        # SIGINT must reach the node even if this test runs with SIGINT ignored (a background job): an
        # ignored disposition is inherited across exec, a handled one is reset to the default.
        if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        self.proc = subprocess.Popen(
            list(command) if command is not None else
            [planner_exe(), "--ros-args", "--params-file", str(params_file), *extra_args],
            stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=node_env(),
        )
        self.pid = self.proc.pid

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for_log(self, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log():
                return True
            if not self.alive():
                return text in self.log()
            time.sleep(0.1)
        return False

    def descendants(self) -> set[int]:
        return descendants(self.pid)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Send ``sig``; the exit status, or None if it did not exit within ``timeout`` (then killed)."""
        if self.alive():
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill(self) -> None:
        """Clean-up: make sure the node and its workers are gone (by their own pids)."""
        kids = self.descendants() if self.alive() else set()
        if self.alive():
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for pid in kids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self._log.close()


def children(pid: int) -> set[int]:
    out: set[int] = set()
    for f in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out.update(int(x) for x in f.read_text().split())
        except OSError:
            pass
    return out


def descendants(pid: int) -> set[int]:
    todo, seen = [pid], set()
    while todo:
        for c in children(todo.pop()):
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


def running(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_until(pred: Callable[[], Any], timeout: float, period: float = 0.05) -> Any:
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value or time.monotonic() >= end:
            return value
        time.sleep(period)


class Client:
    """One rclpy node in its own context, spun by a background thread; helpers for calls and topics."""

    def __init__(self, name: str = "gomp_test_client") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._received: dict[str, list[Any]] = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # shutdown while spinning
            pass

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(5.0)

    # --- topics ----------------------------------------------------------------------------------
    def publisher(self, msg_type: type, topic: str, depth: int = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, depth)

    def subscribe(self, msg_type: type, topic: str) -> None:
        """Collect every message of ``topic`` (reliable, deep queue)."""
        self._received.setdefault(topic, [])

        def on_msg(msg: Any) -> None:
            with self._lock:
                self._received[topic].append((time.monotonic(), msg))

        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(msg_type, topic, on_msg, qos)

    def received(self, topic: str, since: float = -1.0) -> list[Any]:
        with self._lock:
            return [m for t, m in self._received.get(topic, []) if t >= since]

    # --- services --------------------------------------------------------------------------------
    def call(self, client: Any, request: Any, timeout: float) -> tuple[Any, float]:
        """(response, seconds from the call to the response); AssertionError if none came in time."""
        done = threading.Event()
        t0 = time.perf_counter()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise AssertionError(f"no answer from {client.srv_name} within {timeout} s")
        return future.result(), time.perf_counter() - t0

    def set_parameters(self, params: list[Parameter], timeout: float = 10.0) -> list[SetParametersResult]:
        cli = self._service(SetParameters, f"/{NODE}/set_parameters")
        req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
        resp, _ = self.call(cli, req, timeout)
        return list(resp.results)

    def get_parameters(self, names: list[str], timeout: float = 10.0) -> list[Any]:
        cli = self._service(GetParameters, f"/{NODE}/get_parameters")
        resp, _ = self.call(cli, GetParameters.Request(names=names), timeout)
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, resp.values, strict=True)]

    def _service(self, srv_type: type, name: str) -> Any:
        attr = f"_cli_{name}"
        if not hasattr(self, attr):
            cli = self.node.create_client(srv_type, name)
            assert cli.wait_for_service(timeout_sec=20.0), f"{name} did not appear"
            setattr(self, attr, cli)
        return getattr(self, attr)
