"""The live ``gomp_planner`` on its defaults (a cell's params file, no ``qos_overrides``, no environment
variable) hears a camera in a process of its own, reliable or best effort, with large images.

The camera is ``make soak``'s (``gomp_ros.tools.soak.camera_main``): the recorded ``sample`` cell's depth
image upsampled to 640x480 ``32FC1`` (1.2 MB a frame) and its camera info, at 30 Hz, with Fast DDS's default
transports, as a camera driver publishes. The node's subscriptions follow its QoS (seen in the ROS graph and
on ``/diagnostics``), frames arrive (0.6.0 got 3 % of a reliable camera's and 10-20 % of a best-effort one's
at this size), requests against the topic image plan, and a request that finds no image says why: no
publisher, then, after the camera stopped, a stale image and no publisher now.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import pytest
from node_harness import Client, NodeProcess, wait_until
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from test_node_diagnostics import Diagnostics, _show, level, plan_service

from gomp_interfaces.srv import PlanPick
from gomp_ros.tools.soak import camera_main, load_cell

CELL = Path(__file__).resolve().parents[1] / "data" / "sample"
DEPTH, INFO = "/camera/depth/image_rect_raw", "/camera/depth/camera_info"
RATE = 30.0  # Hz
WINDOW = 3.0  # s of streaming over which the frames received are counted
RECEIVED = 0.8  # the least share of the frames sent in that window the node must get (measured here: 100 %)


class Camera:
    """``camera_main`` in a spawned process: reliable or best effort, at RATE Hz, until stopped."""

    def __init__(self, cell: Any, reliable: bool) -> None:
        ctx = mp.get_context("spawn")
        self.stop_event, self.sent = ctx.Event(), ctx.Value("l", 0)
        self.proc = ctx.Process(target=camera_main, args=(serialize_message(cell.depth), serialize_message(cell.info),
                                                          RATE, reliable, self.stop_event, self.sent), daemon=True)

    def __enter__(self) -> Camera:
        self.proc.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_event.set()
        self.proc.join(20)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5)


@pytest.fixture(scope="module")
def cell() -> Any:
    return load_cell(CELL, 2)


@pytest.fixture(scope="module")
def node(tmp_path_factory: pytest.TempPathFactory) -> NodeProcess:
    proc = NodeProcess(CELL / "params.yaml", tmp_path_factory.mktemp("qos") / "node.log")
    yield proc
    proc.kill()


@pytest.fixture(scope="module")
def rig(node: NodeProcess) -> tuple[Client, Diagnostics, Any]:
    client = Client("gomp_qos_test")
    try:
        diag = Diagnostics(client)
        yield client, diag, plan_service(client, node)
    finally:
        client.close()


def plan(rig: Any, cell: Any) -> Any:
    client, _, cli = rig
    resp, _ = client.call(cli, PlanPick.Request(grasps=cell.grasps, time_budget=10.0), 60.0)
    return resp.result


def values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def node_subscription(client: Client) -> Any:
    subs = [s for s in client.node.get_subscriptions_info_by_topic(DEPTH) if s.node_name == "gomp_planner"]
    return subs[0].qos_profile.reliability if len(subs) == 1 else None


def frames_received(diag: Diagnostics) -> tuple[int, float]:
    """(the node's depth messages received, when that figure was seen) over WINDOW s of streaming."""
    first = diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 0, "the depth input does not stream")
    t0, n0 = time.monotonic(), int(values(first)["messages"])
    time.sleep(WINDOW)
    last = diag.wait(f"input {DEPTH}", lambda s, v: True, "no depth status")
    return int(values(last)["messages"]) - n0, time.monotonic() - t0


def test_before_any_camera_a_request_says_there_is_no_publisher(rig: Any, cell: Any) -> None:
    _, diag, _ = rig
    result = plan(rig, cell)
    assert not result.success
    assert result.message.startswith(f"no depth image received on {DEPTH}: no publisher on {DEPTH}"), result.message
    depth = diag.wait(f"input {DEPTH}", lambda s, v: True, "no depth status")
    assert level(depth) == 2 and depth.message == result.message, _show(depth)
    assert values(depth)["subscription QoS"] == "best_effort, volatile, keep last 1 (no publisher yet: accepts any)"


@pytest.mark.parametrize("reliable", [True, False], ids=["reliable", "best_effort"])
def test_the_subscription_takes_the_cameras_qos_and_its_large_frames_arrive(rig: Any, cell: Any,
                                                                             reliable: bool) -> None:
    client, diag, _ = rig
    offered = "reliable" if reliable else "best_effort"
    with Camera(cell, reliable):
        # (the graph may know the camera's publisher a moment before its node's name)
        matched = diag.wait(f"input {DEPTH}", lambda s, v: v["publishers' QoS"] == f"/gomp_soak_camera ({offered}, "
                            "volatile)" and v["subscription QoS"] == f"{offered}, volatile, keep last 1 (matched to "
                            "the publishers)", "the subscription did not take the camera's QoS")
        assert values(matched)["publishers"] == "1", _show(matched)
        want = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
        assert wait_until(lambda: node_subscription(client) == want, 10.0), node_subscription(client)
        got, seconds = frames_received(diag)
        expected = RATE * seconds
        assert got >= RECEIVED * expected, f"{got} frames of about {expected:.0f} sent in {seconds:.1f} s"
        result = plan(rig, cell)  # against the streamed image
        assert result.success, result.message
        info = diag.wait(f"input {INFO}", lambda s, v: True, "no camera_info status")
        assert level(info) == 0 and f"{offered}, volatile" in values(info)["subscription QoS"], _show(info)


def test_two_cameras_that_differ_are_heard_best_effort(rig: Any, cell: Any) -> None:
    client, diag, _ = rig
    with Camera(cell, reliable=True), Camera(cell, reliable=False):
        both = diag.wait(f"input {DEPTH}", lambda s, v: v["publishers"] == "2" and v["subscription QoS"].startswith(
            "best_effort, volatile"), "two publishers that differ: not best effort")
        assert values(both)["incompatible QoS"] == "none", _show(both)
        assert wait_until(lambda: node_subscription(client) == ReliabilityPolicy.BEST_EFFORT, 10.0)
        assert plan(rig, cell).success


def test_after_the_camera_stopped_a_request_says_the_image_is_old_and_no_publisher_is_left(rig: Any,
                                                                                          cell: Any) -> None:
    _, diag, _ = rig
    with Camera(cell, reliable=True):
        diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 0, "the depth input does not stream")
    stale = diag.wait(f"input {DEPTH}", lambda s, v: level(s) == 2 and v["publishers"] == "0",
                      "the depth input did not go stale")
    result = plan(rig, cell)
    assert not result.success
    assert result.message.startswith("the latest depth image is "), result.message
    assert f"(planner.max_depth_age 1.00 s): no publisher on {DEPTH} now" in result.message, result.message
    assert stale.message.startswith("stale: the latest depth image is "), _show(stale)
