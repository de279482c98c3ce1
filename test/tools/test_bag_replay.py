"""The recorded scenes in test/data through the live node and through gomp_replay; both must agree with
each other, with the figures recorded with the scenes, and with the scenes' ground truth.

The live path: ``gomp_planner`` in its own process, the bag played into its topics in recorded order and
timing (rosbags -> rclpy raw publish), ``~/result`` and the driver topic collected here.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from gomp_interfaces.msg import PlanResult
from gomp_ros.bags.bagio import read_bag
from gomp_ros.bags.player import BagPlayer
from gomp_ros.core.config import PlannerConfig
from gomp_ros.core.params import load_params_file
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import load_scene
from gomp_ros.scenegen.verify import verify

DATA = Path(__file__).resolve().parents[1] / "data"
SCENES = sorted(p.name for p in DATA.iterdir() if (p / "bag" / "metadata.yaml").is_file())
BUDGET = 30.0  # s: generous, so that outcomes do not depend on this machine's speed
DURATION_TOL = 0.05  # relative, chosen motion time against the recorded figure
BIN = Path(sys.executable).parent


def _params(scene: str, tmp: Path) -> Path:
    doc = yaml.safe_load((DATA / scene / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["planner"]["time_budget"] = BUDGET
    out = tmp / "params.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


@pytest.fixture(scope="module")
def client():
    rclpy.init()
    node = Node("bag_replay_test")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown(timeout_sec=2.0)
    thread.join(timeout=2.0)
    node.destroy_node()
    rclpy.try_shutdown()


def _live(client: Node, scene: str, params: Path) -> tuple[list, list, str]:
    """Play the scene into a fresh node; returns (results, driver trajectories, node log)."""
    results: list = []
    driver: list = []
    subs = [client.create_subscription(PlanResult, "/gomp_planner/result", results.append, 10),
            client.create_subscription(JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory",
                                       driver.append, 10)]
    proc = subprocess.Popen([str(BIN / "gomp_planner"), "--ros-args", "--params-file", str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        player = BagPlayer(client, DATA / scene / "bag")
        n_requests = sum(m.topic == "/grasp_candidates" for m in player.messages)
        topics = ["/camera/depth/image_rect_raw", "/camera/depth/camera_info", "/grasp_candidates"]
        assert player.wait_for_subscribers(topics, timeout=60), "the node's subscriptions never appeared"
        end = time.monotonic() + 30
        while client.count_publishers("/gomp_planner/result") == 0 and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)  # let the result subscription match too
        player.play()
        end = time.monotonic() + 60 + BUDGET * n_requests
        while len(results) < n_requests and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        for s in subs:
            client.destroy_subscription(s)
    assert proc.returncode == 0, f"node exited with {proc.returncode}:\n{out[-3000:]}"
    return results, driver, out


def _offline(scene: str, params: Path, tmp: Path) -> list[dict]:
    run = subprocess.run([str(BIN / "gomp_replay"), str(DATA / scene / "bag"), str(tmp / "out"),
                          "--params-file", str(params)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    return [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]


STATUS_NAMES = {0: "success", 1: "ik_failed", 2: "start_in_collision", 3: "infeasible", 4: "timed_out",
                5: "pruned", 6: "invalid_input", 7: "check_failed", 8: "goal_ik_failed", 9: "worker_failed"}


def same_outcomes(got: list[str], recorded: list[str], answer: int | None = None) -> bool:
    """Per candidate the same status, or success against check_failed (see the test below), or -- for a candidate
    other than the recorded ``answer`` (its index) -- pruned against either: branch and bound leaves unplanned what
    cannot beat a motion known when it starts (in the last wave, what another worker found meanwhile too, so that
    depends on the order the workers finish in), and its bounds have grown tighter since some scenes were recorded;
    the answer itself is compared apart."""
    planned = {"success", "check_failed"}
    return len(got) == len(recorded) and all(
        a == b or {a, b} <= planned or (answer not in (None, i) and {a, b} <= planned | {"pruned"})
        for i, (a, b) in enumerate(zip(got, recorded, strict=True)))


def test_same_outcomes_allows_only_the_check_order_and_the_pruning_differences() -> None:
    assert same_outcomes(["success", "check_failed"], ["check_failed", "success"])
    assert not same_outcomes(["success", "infeasible"], ["success", "success"])
    assert not same_outcomes(["success"], ["success", "success"])
    assert not same_outcomes(["timed_out"], ["check_failed"])
    assert same_outcomes(["success", "pruned", "success"], ["success", "success", "pruned"], answer=0)
    assert not same_outcomes(["pruned", "success"], ["success", "success"], answer=0)  # (the answer is planned)
    assert not same_outcomes(["success", "pruned"], ["success", "success"])  # (no answer recorded: nothing pruned)
    assert not same_outcomes(["success", "pruned"], ["success", "infeasible"], answer=0)


@pytest.mark.parametrize("scene", SCENES)
def test_scene_through_live_node_and_replay(client, scene, tmp_path):
    params = _params(scene, tmp_path)
    cfg = PlannerConfig.from_params(load_params_file(params))
    expected = json.loads((DATA / scene / "expected.json").read_text())["requests"]
    truth = load_scene(DATA / scene / "scene.json")
    requests = [m.msg for m in read_bag(DATA / scene / "bag", topics=["/grasp_candidates"])]
    results, driver, log = _live(client, scene, params)
    offline = _offline(scene, params, tmp_path)

    assert len(results) == len(requests) == len(expected) == len(offline), log[-2000:]
    model = RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset)
    for r, (res, req, exp, off) in enumerate(zip(results, requests, expected, offline, strict=True)):
        assert (res.header.stamp.sec, res.header.stamp.nanosec) == (req.header.stamp.sec, req.header.stamp.nanosec)
        live_status = [STATUS_NAMES[c.status] for c in res.candidates]
        # the regression guard: what planned when the scene was recorded still plans, live and offline. A
        # motion slower than one already planned is not checked with the robot's meshes (it cannot be the
        # answer), so which candidates meet that check depends on the order the workers finish in: one that
        # is `success` (unchecked) in one run can be `check_failed` in another; one that is not the answer can be
        # `pruned` (``same_outcomes``); never anything else
        answer = exp["grasp_index"] if exp["success"] else None
        assert same_outcomes(live_status, exp["statuses"], answer), (r, live_status, exp["statuses"], res.message)
        assert same_outcomes([c["status"] for c in off["candidates"]], exp["statuses"], answer), r
        assert res.success == exp["success"] == off["success"]
        if not res.success:
            continue
        assert res.duration == pytest.approx(exp["duration"], rel=DURATION_TOL), (r, res.grasp_index)
        assert off["duration"] == pytest.approx(res.duration, rel=DURATION_TOL)
        durations = [c.duration for c in res.candidates if c.status == 0]
        assert res.duration == pytest.approx(min(durations), abs=1e-9)
        pts = res.trajectory.points
        q = np.array([p.positions for p in pts])
        v = np.array([p.velocities for p in pts])
        times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in pts])
        assert times[0] == 0.0 and np.all(np.diff(times) > 0)
        assert np.all(v[-1] == 0.0)
        report = verify(truth, truth.requests[r][res.grasp_index], q, v, cfg.t_step, model, cfg.v_max, cfg.a_max,
                        cfg.grasp_rotation_limit, cfg.place_rotation_limit, cfg.gripper_half_width,
                        cfg.finger_length)
        assert report.ok, (r, report.failures)
        # the recorded robot stands at its home position, not at the grasp: nothing goes to the driver
        assert not res.executed and "not executed" in res.message
    assert driver == []
    assert "ready" in log


def test_bags_have_the_contract_topics():
    for scene in SCENES:
        topics = {m.topic: m.msgtype for m in read_bag(DATA / scene / "bag")}
        assert topics == {"/camera/depth/image_rect_raw": "sensor_msgs/msg/Image",
                          "/camera/depth/camera_info": "sensor_msgs/msg/CameraInfo",
                          "/joint_states": "sensor_msgs/msg/JointState",
                          "/grasp_candidates": "geometry_msgs/msg/PoseArray"}, scene
    assert len(SCENES) >= 4
    storages = {(DATA / s / "bag" / "metadata.yaml").read_text().count("sqlite3") > 0 for s in SCENES}
    assert storages == {True, False}, "both MCAP and sqlite3 bags"
    assert sum(f.stat().st_size for f in DATA.rglob("*") if f.is_file()) < 8_000_000

