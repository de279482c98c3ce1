"""/diagnostics and the input QoS overrides of the live ``gomp_planner`` node, with real processes.

The node runs the recorded ``sample`` cell with its params file plus, the ROS way, a ``qos_overrides``
section that makes the depth image subscription reliable: a best-effort camera then never reaches it (and a
request says so: incompatible QoS, offered and requested), a reliable one does, and the camera info (no
override) follows its best-effort publisher. A real subscriber reads ``/diagnostics``: the inputs' levels
before, while and after they stream, a worker killed, requests. (``test_node_qos.py``: the defaults.)
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from node_harness import Client, NodeProcess, wait_until
from rcl_interfaces.srv import GetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image

from gomp_interfaces.srv import PlanPick
from gomp_ros.bags.bagio import read_bag
from gomp_ros.core.params import load_params_file

CELL = Path(__file__).resolve().parents[1] / "data" / "sample"
DEPTH, INFO = "/camera/depth/image_rect_raw", "/camera/depth/camera_info"
SERVICE = "/gomp_planner/plan_pick"
OVERRIDE = f"qos_overrides.{DEPTH}.subscription.reliability"
TIMEOUT = 30.0  # s for anything the node does at 1 Hz, generous for a loaded machine


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("diagnostics")
    doc = yaml.safe_load((CELL / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["qos_overrides"] = {
        DEPTH: {"subscription": {"reliability": "reliable", "depth": 2, "history": "keep_last"}}}
    (root / "params.yaml").write_text(yaml.safe_dump(doc))
    raw = {}
    for m in read_bag(CELL / "bag", topics=[DEPTH, INFO, "/grasp_candidates"]):
        raw.setdefault(m.topic, bytes(m.raw))
    return {"dir": root, "params": root / "params.yaml", "raw": raw}


@pytest.fixture(scope="module")
def node(cell: dict[str, Any]) -> NodeProcess:
    proc = NodeProcess(cell["params"], cell["dir"] / "node.log")
    yield proc
    proc.kill()


class Diagnostics:
    """Every DiagnosticArray on /diagnostics, by status name (the node's prefix dropped)."""

    def __init__(self, client: Client) -> None:
        self.arrays: list[tuple[float, dict[str, Any]]] = []
        self._lock = threading.Lock()
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)

    def _on(self, msg: DiagnosticArray) -> None:
        status = {s.name.removeprefix("gomp_planner: "): s for s in msg.status if s.hardware_id == "gomp_planner"}
        with self._lock:
            self.arrays.append((time.monotonic(), status))

    def latest(self, since: float) -> dict[str, Any] | None:
        with self._lock:
            fresh = [a for t, a in self.arrays if t > since]
        return fresh[-1] if fresh else None

    def wait(self, name: str, pred: Any, what: str) -> Any:
        """The first status ``name`` received from now on for which ``pred(status, values)`` holds."""
        since = time.monotonic()

        def ok() -> Any:
            a = self.latest(since)
            if a is None or name not in a:
                return None
            s = a[name]
            return s if pred(s, {kv.key: kv.value for kv in s.values}) else None
        found = wait_until(ok, TIMEOUT, period=0.2)
        last = self.latest(since)
        assert found, f"{what}: last {name}: {_show(last.get(name) if last else None)} ({len(self.arrays)} arrays)"
        return found


def _show(s: Any) -> str:
    return "none" if s is None else f"level {ord(s.level)} {s.message!r} {[(kv.key, kv.value) for kv in s.values]}"


def level(s: Any) -> int:
    return ord(s.level)


class Camera:
    """Publishes the cell's depth image (reliable or best effort) and camera info at 10 Hz while running."""

    def __init__(self, client: Client, raw: dict[str, bytes], reliable: bool) -> None:
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE) if reliable else qos_profile_sensor_data
        self.depth = client.node.create_publisher(Image, DEPTH, qos)
        self.info = client.node.create_publisher(CameraInfo, INFO, qos_profile_sensor_data)
        self.raw = raw
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.info.publish(self.raw[INFO])
            self.depth.publish(self.raw[DEPTH])
            time.sleep(0.1)

    def __enter__(self) -> Camera:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        # the publishers stay: destroying one while the client's executor waits on it breaks that executor
        # (rclpy's InvalidHandle in add_to_wait_set)
        self._stop.set()
        self._thread.join(5.0)


def plan_service(client: Client, node: NodeProcess, timeout: float = 120.0) -> Any:
    """A client of the node's ~/plan_pick, once the service is there (the node's start takes seconds)."""
    plan = client.node.create_client(PlanPick, SERVICE)
    end = time.monotonic() + timeout
    while not plan.wait_for_service(timeout_sec=0.5):
        assert node.alive() and time.monotonic() < end, node.log()[-3000:]
    return plan


@pytest.fixture(scope="module")
def rig(node: NodeProcess) -> tuple[Client, Diagnostics]:
    client = Client("gomp_diagnostics_test")
    try:
        diag = Diagnostics(client)
        client.plan = plan_service(client, node)
        yield client, diag
    finally:
        client.close()


def plan(client: Client, raw: dict[str, bytes]) -> Any:
    req = PlanPick.Request(grasps=deserialize_message(raw["/grasp_candidates"], PoseArray), time_budget=10.0)
    resp, _ = client.call(client.plan, req, 60.0)
    return resp.result


def test_the_params_file_with_qos_overrides_loads_for_gomp_replay_too(cell: dict[str, Any]) -> None:
    assert "planner.time_budget" in load_params_file(cell["params"])  # no "unknown parameter"


def test_the_override_is_a_declared_parameter_and_the_subscription_is_reliable(rig: Any) -> None:
    client, _ = rig
    names = [OVERRIDE, f"qos_overrides.{DEPTH}.subscription.depth", f"qos_overrides.{INFO}.subscription.reliability"]
    cli = client.node.create_client(GetParameters, "/gomp_planner/get_parameters")
    assert cli.wait_for_service(timeout_sec=20.0)
    resp, _ = client.call(cli, GetParameters.Request(names=names), 20.0)
    assert [v.string_value or v.integer_value for v in resp.values] == ["reliable", 2, "best_effort"]
    subs = wait_until(lambda: [s for s in client.node.get_subscriptions_info_by_topic(DEPTH)
                               if s.node_name == "gomp_planner"], TIMEOUT)
    assert subs and subs[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE


def test_inputs_errors_before_any_message_then_workers_and_requests(rig: Any) -> None:
    client, diag = rig
    depth = diag.wait(f"input {DEPTH}", lambda s, v: True, "no depth status")
    assert level(depth) == 2 and depth.message.startswith(f"no depth image received on {DEPTH}: no publisher"), \
        _show(depth)
    v = {kv.key: kv.value for kv in depth.values}
    assert v["publishers"] == "0" and v["subscription QoS"].startswith("reliable, volatile, keep last 2 "
                                                                       "(qos_overrides: reliability"), v
    workers = diag.wait("planning workers", lambda s, v: True, "no worker status")
    v = {kv.key: kv.value for kv in workers.values}
    assert level(workers) == 0 and v["alive"] == v["workers"] == v["ready"] and v["replaced"] == "0", \
        _show(workers)
    assert diag.wait("requests", lambda s, v: True, "no request status")


def test_a_best_effort_camera_does_not_reach_the_reliable_override(rig: Any, cell: dict[str, Any]) -> None:
    client, diag = rig
    with Camera(client, cell["raw"], reliable=False):
        info = diag.wait(f"input {INFO}", lambda s, v: int(v["messages"]) > 5, "camera_info (best effort) not seen")
        assert level(info) == 0, _show(info)
        depth = diag.wait(f"input {DEPTH}", lambda s, v: v["publishers' QoS"].startswith("/gomp_diagnostics_test "),
                          "the camera not seen")
        v = {kv.key: kv.value for kv in depth.values}
        assert v["messages"] == "0" and "best_effort, volatile" in v["publishers' QoS"], _show(depth)
        assert v["incompatible QoS"].endswith("offers best_effort, volatile: reliability"), v
        result = plan(client, cell["raw"])
        # the refusal says why: which publisher offers what, what the subscription requests and from where
        assert not result.success and result.message.startswith(
            f"no depth image received on {DEPTH}: incompatible QoS (reliability): /gomp_diagnostics_test offers "
            "best_effort, volatile; the subscription requests reliable, volatile (qos_overrides: reliability"), \
            result.message
        assert level(depth) == 2 and depth.message == diag.latest(0.0)[f"input {DEPTH}"].message


def test_a_reliable_camera_streams_then_goes_stale(rig: Any, cell: dict[str, Any]) -> None:
    client, diag = rig
    with Camera(client, cell["raw"], reliable=True):
        depth = diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 0 and float(v["rate (Hz)"]) > 1.0,
                          "the reliable camera did not reach the node")
        v = {kv.key: kv.value for kv in depth.values}
        assert float(v["age of the latest (s)"]) < 1.0 and int(v["messages"]) > 0
        result = plan(client, cell["raw"])
        assert result.success, result.message
        req = diag.wait("requests", lambda s, v: int(v["requests"]) >= 2, "requests not counted")
        v = {kv.key: kv.value for kv in req.values}
        assert float(v["latency p50 last minute (s)"]) > 0 and float(v["latency p95 last minute (s)"]) > 0
        assert "invalid_input 1" in v["failures by status"], v  # the request of the best-effort test
        assert 0.0 <= float(v["oldest depth image planned against since start (s)"]) < 1.0
        # the streamed image was mapped while the node waited: the request took that map
        assert int(v["requests whose height map was built before they came"]) >= 1, v
    stale = diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 2, "the depth input did not go stale")
    assert "stale" in stale.message, _show(stale)


def test_a_worker_that_dies_between_requests_is_replaced_at_once_a_warning(rig: Any, cell: dict[str, Any],
                                                                           node: NodeProcess) -> None:
    client, diag = rig
    workers = diag.wait("planning workers", lambda s, v: True, "no worker status")
    pid = int({kv.key: kv.value for kv in workers.values}["pids"].split()[0])
    assert pid in node.descendants()
    os.kill(pid, signal.SIGKILL)
    # the idle node notices it and starts a replacement in the background, no request needed
    replaced = diag.wait("planning workers", lambda s, v: v["replaced"] == "1", "the worker was not replaced")
    v = {kv.key: kv.value for kv in replaced.values}
    assert level(replaced) == 1 and "replaced" in replaced.message, _show(replaced)
    assert str(pid) not in v["pids"].split(), _show(replaced)
    ready = diag.wait("planning workers", lambda s, v: v["ready"] == v["workers"], "the replacement never got ready")
    assert level(ready) == 1, _show(ready)  # (a warning for a minute after the replacement)
    with Camera(client, cell["raw"], reliable=True):
        diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 0, "the camera did not come back")
        result = plan(client, cell["raw"])
    assert result.success, result.message
    assert not any(c.status == 9 for c in result.candidates)  # (no worker failed)
    assert node.alive()
