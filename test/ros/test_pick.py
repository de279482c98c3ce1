"""The whole pick with a controller in the loop: ``gomp_sim`` (the stand-in for the UR driver's trajectory
controller) and ``gomp_planner`` as real processes on a generated cell, a client calling ``~/plan_pick`` with
``approach`` and ``~/execute_transport``.

Both motions are checked against the cell's ground truth (``verify_approach`` and ``verify``: the UR5's
meshes, the descent's line and speed); the executed joint states against the planned trajectories.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from helpers import console_script
from node_harness import Client, NodeProcess, wait_until, written_cell
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from gomp_interfaces.srv import PlanPick
from gomp_ros.core.params import SPECS
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import SceneSpec
from gomp_ros.scenegen.verify import verify, verify_approach
from gomp_ros.tools.pick import JointLog, planned, tracking_error

SPEC = SceneSpec(n_candidates=(5, 5), n_objects=(3, 3))
SEED = 23
START = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]  # the sim's: above the robot's base, the bin in front
BESIDE = [1.0, -1.2, 1.3, -1.67, -1.57, 0.3]  # a start given in the request, the shoulder turned away
BUDGET = 10.0  # s: generous, machine-independent outcomes
CALL_TIMEOUT = 60.0
STARTUP_TIMEOUT = 90.0
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"


def sim_process(log_path: Path, initial: list[float]) -> NodeProcess:
    """``gomp_sim`` as a subprocess, standing at ``initial``, its output in ``log_path``."""
    return NodeProcess(None, log_path, command=[console_script("gomp_sim"), "--ros-args", "-p",
                                                f"initial_positions:={initial!r}"])


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return written_cell(tmp_path_factory.mktemp("pick"), SPEC, SEED)


@pytest.fixture(scope="module")
def rig(cell: dict[str, Any]):
    sim = sim_process(cell["dir"] / "sim.log", START)
    node = NodeProcess(cell["dir"] / "params.yaml", cell["dir"] / "node.log")
    client = Client("gomp_pick_test")
    try:
        names = list(SPECS["robot.joint_names"].default)
        log = JointLog(client.node, names)
        plan_cli = client.node.create_client(PlanPick, "/gomp_planner/plan_pick")
        transport_cli = client.node.create_client(Trigger, "/gomp_planner/execute_transport")
        traj_pub = client.publisher(JointTrajectory, TOPIC_TRAJECTORY)
        end = time.monotonic() + STARTUP_TIMEOUT
        while not (plan_cli.wait_for_service(timeout_sec=0.5) and transport_cli.wait_for_service(timeout_sec=0.1)):
            assert node.alive() and sim.alive(), node.log()[-3000:] + sim.log()[-2000:]
            assert time.monotonic() < end, node.log()[-3000:]
        assert wait_until(lambda: log.latest() is not None, 20.0), f"no /joint_states from gomp_sim:\n{sim.log()}"
        assert wait_until(lambda: traj_pub.get_subscription_count() > 0, 20.0)
        yield {"sim": sim, "node": node, "client": client, "log": log, "plan": plan_cli,
               "transport": transport_cli, "pub": traj_pub, "names": names}
    finally:
        client.close()
        node.kill()
        sim.kill()


def _request(cell: dict[str, Any], approach: bool, execute: bool, start: list[float] | None = None,
             names: list[str] | None = None) -> PlanPick.Request:
    raw = cell["raw"]
    req = PlanPick.Request(grasps=deserialize_message(raw["/grasp_candidates"], PoseArray),
                           depth=deserialize_message(raw["/camera/depth/image_rect_raw"], Image),
                           camera_info=deserialize_message(raw["/camera/depth/camera_info"], CameraInfo),
                           time_budget=BUDGET, approach=approach, execute=execute)
    if start is not None:
        req.start = JointState(name=names, position=[float(x) for x in start])
    return req


def _arrays(msg: JointTrajectory) -> tuple[np.ndarray, np.ndarray]:
    return np.array([p.positions for p in msg.points]), np.array([p.velocities for p in msg.points])


def _check_both(cell: dict[str, Any], result: Any, q_start: np.ndarray) -> None:
    """Both motions of ``result`` against the ground truth; the approach ends exactly where the transport starts."""
    p = cell["params"]
    r, pl = p["robot"], p.get("planner", {})
    model = RobotModel(joint_names=r["joint_names"], tcp_offset=r.get("tcp_offset", SPECS["robot.tcp_offset"].default))
    v_max, a_max = np.array(r["velocity_limits"]), np.array(r["acceleration_limits"])
    qa, va = _arrays(result.approach)
    qt, vt = _arrays(result.trajectory)
    assert np.array_equal(qa[-1], qt[0]) and not va[-1].any()
    # the descent starts where the approach stands still at the pre-grasp: its last rest before the end
    rests = np.nonzero(~va[:-1].any(axis=1))[0]
    k = int(rests[-1])
    report = verify_approach(cell["truth"], result.grasp_index, qa, va, 0.008, k * 0.008, qt[0], q_start, model,
                             v_max, a_max, pl.get("approach_speed", 0.25), pl.get("grasp_rotation_limit", 0.785),
                             pl.get("gripper_half_width", 0.045), pl.get("finger_length", 0.05))
    assert report.ok, report.failures
    t = verify(cell["truth"], result.grasp_index, qt, vt, 0.008, model, v_max, a_max,
               pl.get("grasp_rotation_limit", 0.785), pl.get("place_rotation_limit", np.pi),
               pl.get("gripper_half_width", 0.045), pl.get("finger_length", 0.05))
    assert t.ok, t.failures


def test_gomp_sim_rejects_a_trajectory_away_from_its_state_and_follows_one_from_it(rig) -> None:
    log, pub, names, sim = rig["log"], rig["pub"], rig["names"], rig["sim"]
    _, q_now, _ = log.latest()
    far = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=list(q_now + 0.5), velocities=[0.0] * 6),
        JointTrajectoryPoint(positions=list(q_now + 0.6), velocities=[0.0] * 6,
                             time_from_start=_dur(0.5))])
    pub.publish(far)
    assert sim.wait_for_log("trajectory rejected: its first point is 0.500 rad from the current state", 10.0), \
        sim.log()
    time.sleep(0.2)
    assert np.max(np.abs(log.latest()[1] - q_now)) < 1e-12  # it did not move
    # a small motion from where it stands, cubic with velocities: followed sample by sample
    t = np.linspace(0.0, 0.4, 51)
    s = 10 * (t / 0.4) ** 3 - 15 * (t / 0.4) ** 4 + 6 * (t / 0.4) ** 5
    ds = (30 * (t / 0.4) ** 2 - 60 * (t / 0.4) ** 3 + 30 * (t / 0.4) ** 4) / 0.4
    goal = q_now + np.array([0.05, -0.03, 0.02, 0.0, 0.04, -0.05])
    msg = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=list(q_now + si * (goal - q_now)), velocities=list(dsi * (goal - q_now)),
                             time_from_start=_dur(ti)) for ti, si, dsi in zip(t, s, ds, strict=True)])
    msg.points[-1].velocities = [0.0] * 6
    stamp = log.latest()[0]
    pub.publish(msg)
    assert log.wait_at(goal, 10.0) is not None, sim.log()
    err, _ = tracking_error(planned(msg, names), log.since(stamp))
    assert err < 1e-3, err
    # back where it was, for the picks below
    back = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=list(goal), velocities=[0.0] * 6),
        JointTrajectoryPoint(positions=list(q_now), velocities=[0.0] * 6, time_from_start=_dur(0.5))])
    pub.publish(back)
    assert log.wait_at(q_now, 10.0) is not None


def _dur(seconds: float):
    from builtin_interfaces.msg import Duration

    return Duration(sec=int(seconds), nanosec=int(round((seconds - int(seconds)) * 1e9)))


def test_a_request_without_approach_is_as_before(rig, cell) -> None:
    resp, _ = rig["client"].call(rig["plan"], _request(cell, approach=False, execute=False), CALL_TIMEOUT)
    r = resp.result
    assert r.success, r.message
    assert not r.approach.points and r.approach_duration == 0.0
    assert all(c.approach_duration == 0.0 for c in r.candidates)


def test_an_approach_from_a_given_start_is_valid_and_chosen_by_the_total(rig, cell) -> None:
    names = rig["names"]
    resp, _ = rig["client"].call(rig["plan"], _request(cell, True, False, BESIDE, names), CALL_TIMEOUT)
    r = resp.result
    assert r.success, r.message
    qa, _ = _arrays(r.approach)
    assert np.array_equal(qa[0], np.array(BESIDE))  # from the given start exactly, not /joint_states
    assert r.approach_duration == pytest.approx((len(qa) - 1) * 0.008)
    _check_both(cell, r, np.array(BESIDE))
    # the answer is the fastest of approach and transport together among the candidates with both
    totals = {c.index: c.approach_duration + c.duration for c in r.candidates if c.status == 0}
    assert r.candidates[r.grasp_index].approach_duration == pytest.approx(r.approach_duration)
    assert totals[r.grasp_index] == pytest.approx(min(totals.values()))
    assert not r.executed


@pytest.mark.parametrize(("start", "why"), [
    ("missing", "no position for wrist_3_joint"),
    ("nan", "not finite"),
    ("outside", "outside the joint limits: shoulder_pan_joint 7.000 rad"),
])
def test_a_bad_start_state_is_refused_with_a_reason(rig, cell, start, why) -> None:
    names = rig["names"]
    if start == "missing":
        req = _request(cell, True, False, BESIDE[:5], names[:5])
    elif start == "outside":
        req = _request(cell, True, False, [7.0, *BESIDE[1:]], names)
    else:
        req = _request(cell, True, False, [*BESIDE[:5], float("nan")], names)
    resp, _ = rig["client"].call(rig["plan"], req, CALL_TIMEOUT)
    assert not resp.result.success and why in resp.result.message, resp.result.message
    assert not resp.result.approach.points


def test_the_whole_pick_runs_against_the_controller(rig, cell) -> None:
    client, log, names = rig["client"], rig["log"], rig["names"]
    _, q_here, _ = log.latest()
    nothing, _ = client.call(rig["transport"], Trigger.Request(), CALL_TIMEOUT)
    assert not nothing.success and "no transport kept" in nothing.message
    stamp = log.latest()[0]
    resp, _ = client.call(rig["plan"], _request(cell, approach=True, execute=True), CALL_TIMEOUT)
    r = resp.result
    assert r.success and r.executed, r.message
    qa, _ = _arrays(r.approach)
    assert np.max(np.abs(qa[0] - q_here)) < 1e-9  # from the latest /joint_states
    _check_both(cell, r, qa[0])
    # before the robot is at the transport's start (the approach takes its descent's 0.4 s at least; this call
    # milliseconds): refused, with the reason; the transport is still kept
    early, _ = client.call(rig["transport"], Trigger.Request(), CALL_TIMEOUT)
    assert np.max(np.abs(log.latest()[1] - qa[-1])) > 0.01
    assert not early.success and "from the transport's start" in early.message, early.message
    at = log.wait_at(qa[-1], r.approach_duration + 10.0)
    assert at is not None, rig["sim"].log()[-2000:]
    err, _ = tracking_error(planned(r.approach, names), [s for s in log.since(stamp) if s[0] <= at])
    assert err <= 0.01, err
    go, _ = client.call(rig["transport"], Trigger.Request(), CALL_TIMEOUT)
    assert go.success, go.message
    sent = log.latest()[0]
    qt, _ = _arrays(r.trajectory)
    done = log.wait_at(qt[-1], r.duration + 10.0)
    assert done is not None, rig["sim"].log()[-2000:]
    err, _ = tracking_error(planned(r.trajectory, names), [s for s in log.since(sent - 0.05) if s[0] <= done])
    assert err <= 0.01, err
    again, _ = client.call(rig["transport"], Trigger.Request(), CALL_TIMEOUT)
    assert not again.success and "no transport kept" in again.message
    # the robot now stands at the place: an approach executed from there is refused when it is not there
    # (a start given away from the robot), and nothing is published
    resp, _ = client.call(rig["plan"], _request(cell, True, True, BESIDE, names), CALL_TIMEOUT)
    assert resp.result.success and not resp.result.executed
    assert "from the approach's start" in resp.result.message, resp.result.message


def test_without_a_start_state_an_old_joint_state_is_refused_with_a_reason(rig, cell) -> None:
    from rclpy.parameter import Parameter

    client = rig["client"]
    # gomp_sim publishes every 8 ms: no joint state is as young as a nanosecond when a request arrives
    assert all(r.successful for r in client.set_parameters([Parameter("planner.max_joint_state_age",
                                                                      Parameter.Type.DOUBLE, 1e-9)]))
    try:
        resp, _ = client.call(rig["plan"], _request(cell, approach=True, execute=False), CALL_TIMEOUT)
        r = resp.result
        assert not r.success and not r.approach.points
        assert "/joint_states is" in r.message and "planner.max_joint_state_age" in r.message, r.message
    finally:
        client.set_parameters([Parameter("planner.max_joint_state_age", Parameter.Type.DOUBLE, 0.5)])
    resp, _ = client.call(rig["plan"], _request(cell, approach=True, execute=False), CALL_TIMEOUT)
    assert resp.result.success, resp.result.message
