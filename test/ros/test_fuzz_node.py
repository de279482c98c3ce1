"""A seeded fuzz of the live ``gomp_planner`` node: hundreds of requests with 1-3 faults each.

Faults: non-finite and absurd (1e308) positions and quaternion components, frame ids, image encodings,
sizes, steps and data lengths, camera matrices that are not a pinhole's, an all-NaN image, an image without
its camera info, odd budgets and place poses; garbage on /joint_states and /grasp_candidates in between.
Every answer must have a message and a status per candidate, no request with a broken scene may plan, a
broken candidate is refused as invalid input, the node's log holds no ERROR line or traceback, and a plain
request afterwards plans.
"""

from __future__ import annotations

import array
import copy
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseArray, PoseStamped
from node_harness import Client, NodeProcess
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState

from gomp_interfaces.msg import CandidateResult
from gomp_interfaces.srv import PlanPick
from gomp_ros.bags.bagio import read_bag

CELL = Path(__file__).resolve().parents[1] / "data" / "sample"
SEED = 15
REQUESTS = 300
BUDGET = 1.0  # s, the node's planner.time_budget here (odd budgets fall back to it)
STATUSES = {v for k, v in vars(CandidateResult).items() if k.startswith("STATUS_")}
ABSURD = (math.nan, math.inf, -math.inf, 1e308, -1e308)
S = CandidateResult


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("fuzz")
    doc = yaml.safe_load((CELL / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["planner"]["time_budget"] = BUDGET
    (root / "params.yaml").write_text(yaml.safe_dump(doc))
    raw = {}
    for m in read_bag(CELL / "bag"):
        raw.setdefault(m.topic, bytes(m.raw))
    return {"dir": root, "raw": raw}


@pytest.fixture(scope="module")
def live(cell: dict[str, Any]) -> tuple[NodeProcess, Client, Any]:
    node = NodeProcess(cell["dir"] / "params.yaml", cell["dir"] / "node.log")
    client = Client("gomp_fuzz")
    try:
        cli = client.node.create_client(PlanPick, "/gomp_planner/plan_pick")
        end = time.monotonic() + 120
        while not cli.wait_for_service(timeout_sec=0.5):
            assert node.alive() and time.monotonic() < end, node.log()[-3000:]
        yield node, client, cli
    finally:
        client.close()
        node.kill()


class Fuzzer:
    """Builds requests from the cell's own data, each with faults drawn from ``rng``."""

    def __init__(self, raw: dict[str, bytes], rng: np.random.Generator) -> None:
        self.depth = deserialize_message(raw["/camera/depth/image_rect_raw"], Image)
        self.info = deserialize_message(raw["/camera/depth/camera_info"], CameraInfo)
        self.grasps = deserialize_message(raw["/grasp_candidates"], PoseArray)
        self.rng = rng

    def request(self) -> tuple[PlanPick.Request, list[str], bool, set[int]]:
        """(request, the faults, whether its scene is broken, the candidates that are)."""
        rng = self.rng
        req = PlanPick.Request(time_budget=BUDGET, execute=bool(rng.integers(2)))
        req.depth, req.camera_info = copy.deepcopy(self.depth), copy.deepcopy(self.info)
        pick = rng.choice(len(self.grasps.poses), size=int(rng.integers(1, 4)), replace=False)
        req.grasps = PoseArray(header=copy.deepcopy(self.grasps.header),
                               poses=[copy.deepcopy(self.grasps.poses[i]) for i in pick])
        faults, broken, bad = [], False, set()
        kinds = [f for f in dir(self) if f.startswith("_f_")]
        for name in rng.choice(kinds, size=int(rng.integers(1, 4))):
            what, scene, cand = getattr(self, name)(req)
            faults.append(what)
            broken |= scene
            if cand is not None:
                bad.add(cand)
        return req, faults, broken, bad

    # each fault: (what it did, the scene is broken, the candidate it broke or None)
    def _f_position(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        i = int(self.rng.integers(len(req.grasps.poses)))
        axis, v = str(self.rng.choice(list("xyz"))), float(self.rng.choice(ABSURD))
        setattr(req.grasps.poses[i].position, axis, v)
        return f"candidate {i} {axis}={v}", False, i

    def _f_quaternion(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        i = int(self.rng.integers(len(req.grasps.poses)))
        q = req.grasps.poses[i].orientation
        if self.rng.random() < 0.3:
            q.x = q.y = q.z = q.w = 0.0
            return f"candidate {i} zero quaternion", False, i
        comp, v = str(self.rng.choice(list("xyzw"))), float(self.rng.choice(ABSURD))
        setattr(q, comp, v)
        return f"candidate {i} q{comp}={v}", False, i

    def _f_frame(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        frame = str(self.rng.choice(["", "world", "base_link ", "/camera_link", "\u00e9t\u00e9", "x" * 300]))
        req.grasps.header.frame_id = frame
        return f"frame {frame!r}", True, None

    def _f_encoding(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.depth.encoding = str(self.rng.choice(["rgb8", "", "32FC3", "mono16", "bgr8", "32fc1", "64FC1"]))
        return f"encoding {req.depth.encoding!r}", True, None

    def _f_size(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        d = req.depth
        choice = int(self.rng.integers(5))
        if choice == 0:
            d.width = 0
            req.camera_info.width = 0  # a request's own image of width 0 means "use the topic's": none here
        elif choice == 1:
            d.height = 1 << 30
        elif choice == 2:
            d.width, d.height = d.height, d.width
        elif choice == 3:
            d.width += 1
        else:
            d.height += 1
        return f"size {d.width}x{d.height}", True, None

    def _f_step(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.depth.step = int(self.rng.choice([0, 1, req.depth.step - 1, 1 << 31, req.depth.step * 1000]))
        return f"step {req.depth.step}", True, None

    def _f_data(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        d = req.depth
        n = int(self.rng.choice([0, 1, len(d.data) // 2, len(d.data) - 1, len(d.data) + 4]))
        data = bytes(d.data)
        d.data = array.array("B", (data * 2)[:n])
        return f"data {n} bytes", True, None

    def _f_all_nan(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        d = req.depth
        d.encoding, d.width, d.height, d.step = "32FC1", self.depth.width, self.depth.height, self.depth.width * 4
        d.data = array.array("B", np.full((d.height, d.width), np.nan, "<f4").tobytes())
        return "all-NaN depth", True, None

    def _f_k(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        k = list(req.camera_info.k)
        i = int(self.rng.integers(9))
        bad = {0: (0.0, -300.0), 4: (0.0, -1.0), 2: (-1.0, 1e6), 5: (-5.0, 1e308), 8: (-5.0, 0.0, 2.0)}
        values = list(bad.get(i, (1.0, -2.5))) + [math.nan, math.inf, -math.inf]
        k[i] = float(self.rng.choice(values))
        req.camera_info.k = k
        return f"k[{i // 3}][{i % 3}]={k[i]}", True, None

    def _f_info_size(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.camera_info.width += int(self.rng.integers(1, 100))
        return f"camera_info width {req.camera_info.width}", True, None

    def _f_no_info(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.camera_info = CameraInfo()  # width 0: the topic's, and none was ever published
        return "depth without camera_info", True, None

    def _f_no_depth(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.depth = Image()  # width 0: the topic's, and none was ever published
        return "no depth", True, None

    def _f_budget(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        req.time_budget = float(self.rng.choice([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e-9, 1e-3, 0.05]))
        return f"budget {req.time_budget}", False, None

    def _f_place(self, req: PlanPick.Request) -> tuple[str, bool, int | None]:
        place = PoseStamped()
        place.header.frame_id = str(self.rng.choice(["base_link", "nowhere"]))
        place.pose.orientation.x = 1.0
        choice = int(self.rng.integers(4))
        if choice == 0:
            place.pose.position.z = float(self.rng.choice(ABSURD))
        elif choice == 1:
            place.pose.orientation.w = float(self.rng.choice(ABSURD))
        elif choice == 2:
            place.pose.orientation.x = 0.0  # zero quaternion
        else:
            place.pose.position.x = 7.5  # beyond the workspace
        req.place = place
        return f"place {place.header.frame_id} {choice}", True, None


def garbage(client: Client, pubs: dict[str, Any], rng: np.random.Generator) -> None:
    """Bytes that are no message, and messages that make no sense, on /joint_states and /grasp_candidates."""
    for topic in ("/joint_states", "/grasp_candidates"):
        pubs[topic].publish(rng.bytes(int(rng.integers(1, 300))))
    js = JointState(name=["nope"] * 3, position=[math.nan, math.inf, 1e308])
    pubs["/joint_states"].publish(serialize_message(js))
    empty = PoseArray()
    empty.header.frame_id = "base_link"
    pubs["/grasp_candidates"].publish(serialize_message(empty))


def test_fuzzed_requests_are_all_answered_and_the_node_stays_healthy(live: Any, cell: dict[str, Any]) -> None:
    node, client, cli = live
    rng = np.random.default_rng(SEED)
    fuzz = Fuzzer(cell["raw"], rng)
    pubs = {t: client.node.create_publisher(c, t, 10) for t, c in (("/joint_states", JointState),
                                                                   ("/grasp_candidates", PoseArray))}
    planned_broken, wrong, kinds = [], [], {"planned": 0, "refused": 0, "broken scene": 0}
    for n in range(REQUESTS):
        if n % 25 == 0:
            garbage(client, pubs, rng)
        req, faults, broken, bad = fuzz.request()
        resp, _ = client.call(cli, req, 60.0)
        r = resp.result
        assert r.message, f"request {n} ({faults}): no message"
        assert len(r.candidates) == len(req.grasps.poses), f"request {n} ({faults}): {len(r.candidates)} candidates"
        assert all(c.status in STATUSES and (c.status == S.STATUS_SUCCESS or c.message) for c in r.candidates), \
            f"request {n} ({faults}): {[(c.status, c.message) for c in r.candidates]}"
        assert not re.search(r"internal error|Traceback|OverflowError|negative dimensions", r.message), \
            f"request {n} ({faults}): {r.message}"
        kinds["planned" if r.success else "refused"] += 1
        kinds["broken scene"] += broken
        if broken and r.success:
            planned_broken.append((n, faults, r.message))
        for i in bad:
            if r.candidates[i].status != S.STATUS_INVALID_INPUT and not broken:
                wrong.append((n, faults, i, r.candidates[i].status, r.candidates[i].message))
        assert node.alive(), node.log()[-3000:]
    print(f"fuzz: {REQUESTS} requests, {kinds}")
    assert kinds["planned"] >= 5, kinds  # the faults leave some requests that can plan
    assert not planned_broken, f"planned from invalid input: {planned_broken[:5]}"
    assert not wrong, f"broken candidates not refused as invalid input: {wrong[:5]}"
    # healthy after: a plain request plans, and the log holds no error
    plain = PlanPick.Request(grasps=fuzz.grasps, depth=fuzz.depth, camera_info=fuzz.info, time_budget=5.0)
    resp, _ = client.call(cli, plain, 60.0)
    assert resp.result.success, resp.result.message
    log = node.log()
    bad_lines = [line for line in log.splitlines() if "ERROR" in line or "Traceback" in line]
    assert not bad_lines, "\n".join(bad_lines[:20])
