"""The robot from ``/robot_description`` (``robot.description_source: topic``): the node and a publisher as real
processes, the description published after the node started (transient local, as ``robot_state_publisher``
offers it).

Before a description: requests are refused with the reason. A malformed one: refused with what is wrong, the
node keeps running and keeps refusing. A calibrated UR5's: taken up for the next request, whose motion is
valid by the cell's ground truth with that arm's meshes and kinematics and puts the TCP at the grasp by the
calibrated chain (the nominal UR5's constants would put it millimetres off).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from node_harness import Client, NodeProcess, cell_request, wait_until, written_cell
from std_msgs.msg import String

from gomp_interfaces.srv import PlanPick
from gomp_ros.core.description import bundled, from_text
from gomp_ros.core.robot import RobotModel
from gomp_ros.ros.robot_input import DESCRIPTION_QOS
from gomp_ros.scenegen import SceneSpec
from gomp_ros.scenegen.arms import calibrated
from gomp_ros.scenegen.verify import verify

SPEC = SceneSpec(n_candidates=(4, 4), n_objects=(3, 3))
SEED = 31
BUDGET = 10.0
STARTUP_TIMEOUT = 90.0
CALL_TIMEOUT = 60.0


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    c = written_cell(tmp_path_factory.mktemp("description"), SPEC, SEED)
    doc = yaml.safe_load((c["dir"] / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["robot"]["description_source"] = "topic"
    doc["gomp_planner"]["ros__parameters"]["planner"]["workers"] = 2
    (c["dir"] / "topic.yaml").write_text(yaml.safe_dump(doc))
    return c


def _robot_status(client: Client, since: float) -> Any:
    """The node's latest ``robot`` status on /diagnostics received after ``since`` (None: none yet)."""
    for msg in reversed(client.received("/diagnostics", since)):
        for status in msg.status:
            if status.name == "gomp_planner: robot":
                return status
    return None


def _plan(client: Client, cli: Any, cell: dict[str, Any]) -> Any:
    resp, _ = client.call(cli, cell_request(cell, BUDGET), CALL_TIMEOUT)
    assert resp is not None, "no answer from ~/plan_pick"
    return resp.result


def test_the_robot_comes_from_robot_description(cell: dict[str, Any], tmp_path: Path) -> None:
    node = NodeProcess(cell["dir"] / "topic.yaml", tmp_path / "node.log")
    client = Client("gomp_description_test")
    try:
        cli = client.node.create_client(PlanPick, "/gomp_planner/plan_pick")
        client.subscribe(DiagnosticArray, "/diagnostics")
        end = time.monotonic() + STARTUP_TIMEOUT
        while not cli.wait_for_service(timeout_sec=0.5):
            assert node.alive() and time.monotonic() < end, node.log()[-3000:]
        waiting = wait_until(lambda: _robot_status(client, -1.0), 10.0)
        assert waiting is not None and waiting.level == DiagnosticStatus.WARN and "nothing has arrived" in \
            waiting.message, waiting
        # nothing published yet: refused with the reason
        r = _plan(client, cli, cell)
        assert not r.success and "no robot description" in r.message, r.message
        assert "nothing has arrived on /robot_description" in r.message, r.message
        pub = client.node.create_publisher(String, "/robot_description", DESCRIPTION_QOS)
        # a malformed description: refused with what is wrong, the node runs on and says why it refuses
        broken = bundled().xml.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>',
                                       '<origin rpy="0.3 0.0 0.0" xyz="0.0 -0.1197 0.425"/>')
        pub.publish(String(data=broken))
        assert node.wait_for_log("robot description refused", 30.0), node.log()[-3000:]
        r = _plan(client, cli, cell)
        assert not r.success and "was refused" in r.message and "not a UR arm's chain" in r.message, r.message
        # a calibrated UR5: taken up for the next request
        text = calibrated(bundled().xml, 7)
        pub.publish(String(data=text))
        assert node.wait_for_log("robot description taken up", 30.0), node.log()[-3000:]
        assert "calibrated" in node.log()
        since = time.monotonic()
        ok = wait_until(lambda: (s := _robot_status(client, since)) is not None and s.level == DiagnosticStatus.OK
                        and s, 10.0)  # (the status of a taken-up description)
        assert ok and "calibrated" in ok.message, ok
        r = _plan(client, cli, cell)
        assert r.success, r.message
        assert node.alive()
    finally:
        client.close()
        node.kill()
    p = cell["params"]
    rp, pl = p["robot"], p.get("planner", {})
    model = RobotModel(tcp_offset=rp["tcp_offset"], description=from_text(text))
    q = np.array([pt.positions for pt in r.trajectory.points])
    v = np.array([pt.velocities for pt in r.trajectory.points])
    report = verify(cell["truth"], r.grasp_index, q, v, 0.008, model, np.array(rp["velocity_limits"]),
                    np.array(rp["acceleration_limits"]), pl.get("grasp_rotation_limit", 0.785),
                    pl.get("place_rotation_limit", math.pi), pl.get("gripper_half_width", 0.045),
                    pl.get("finger_length", 0.05))
    assert report.ok, report.failures
    grasp = cell["truth"].candidates[r.grasp_index].matrix()
    tcp = model.fk(q[0])
    assert np.linalg.norm(tcp[:3, 3] - grasp[:3, 3]) < 5e-4
    assert math.degrees(math.acos(min(1.0, float(tcp[:3, 0] @ grasp[:3, 0])))) < 0.1
    nominal = RobotModel(tcp_offset=rp["tcp_offset"]).fk(q[0])
    assert np.linalg.norm(nominal[:3, 3] - grasp[:3, 3]) > 1e-3


def _prefixed(xml: str, prefix: str) -> str:
    """The description as the UR driver's launch writes it with ``tf_prefix``: every joint and link named
    ``prefix`` + name."""
    import re

    names = set(re.findall(r'<(?:joint|link) name="([^"]+)"', xml))
    for name in sorted(names, key=len, reverse=True):
        xml = xml.replace(f'"{name}"', f'"{prefix}{name}"')
    return xml


def test_a_description_published_before_the_node_started_with_a_prefix(cell: dict[str, Any],
                                                                         tmp_path: Path) -> None:
    """Transient local: a description published before the node started arrives; ``robot.tf_prefix`` applies
    to its joint and link names and to the published trajectory's joints."""
    doc = yaml.safe_load((cell["dir"] / "topic.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["robot"]["tf_prefix"] = "ur_"
    params = tmp_path / "prefixed.yaml"
    params.write_text(yaml.safe_dump(doc))
    client = Client("gomp_description_early")
    node = None
    try:
        pub = client.node.create_publisher(String, "/robot_description", DESCRIPTION_QOS)
        pub.publish(String(data=_prefixed(calibrated(bundled().xml, 9), "ur_")))
        node = NodeProcess(params, tmp_path / "node.log")
        cli = client.node.create_client(PlanPick, "/gomp_planner/plan_pick")
        end = time.monotonic() + STARTUP_TIMEOUT
        while not cli.wait_for_service(timeout_sec=0.5):
            assert node.alive() and time.monotonic() < end, node.log()[-3000:]
        assert node.wait_for_log("robot description taken up", 30.0), node.log()[-3000:]
        r = _plan(client, cli, cell)
        assert r.success, r.message
        assert list(r.trajectory.joint_names) == ["ur_" + n for n in doc["gomp_planner"]["ros__parameters"]
                                                  ["robot"]["joint_names"]]
    finally:
        client.close()
        if node is not None:
            node.kill()


@pytest.mark.parametrize("text, why", [
    (None, "cannot read the robot description"),
    ("bent", "not a UR arm's chain"),
])
def test_a_description_file_that_cannot_be_used_stops_the_node_with_the_reason(cell: dict[str, Any],
                                                                               tmp_path: Path, text: str | None,
                                                                               why: str) -> None:
    urdf = tmp_path / "robot.urdf"
    if text == "bent":
        urdf.write_text(bundled().xml.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>',
                                              '<origin rpy="0.3 0.0 0.0" xyz="0.0 -0.1197 0.425"/>'))
    doc = yaml.safe_load((cell["dir"] / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["robot"].update(description_source="file", description_file=str(urdf))
    params = tmp_path / "file.yaml"
    params.write_text(yaml.safe_dump(doc))
    node = NodeProcess(params, tmp_path / "node.log")
    try:
        assert wait_until(lambda: not node.alive(), STARTUP_TIMEOUT), node.log()[-3000:]
        assert node.proc.returncode == 2, node.log()[-3000:]
        assert "invalid parameter" in node.log() and why in node.log(), node.log()[-3000:]
    finally:
        node.kill()
