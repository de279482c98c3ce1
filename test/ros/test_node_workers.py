"""A planning worker of the live ``gomp_planner`` killed in the middle of a request costs its candidate, not
the request: the answer comes within the budget, with a plan of the other worker that passes the scene's
ground truth -- every time (0.6.0 answered ``success: false`` with 26 of 28 candidates timed out).

The node runs a generated 640x480 cell with 28 candidates; each request carries its own depth image and
camera info (no topic in the way) and a 2 s budget. A worker is killed with SIGKILL the moment it is seen
running (``/proc``: state R) after the request was sent; a trial whose kill came after the worker had given
its last candidate back (no candidate lost) is tried again.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from node_harness import Client, NodeProcess, cell_request, written_cell
from test_node_diagnostics import Diagnostics, plan_service

from gomp_interfaces.msg import CandidateResult
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import SceneSpec
from gomp_ros.scenegen.verify import verify

SPEC = SceneSpec(n_candidates=(28, 28), n_objects=(6, 6), image_size=(640, 480), focal_length=(600.0, 600.0))
SEED = 11
BUDGET = 2.0  # s
TRIALS = 3  # kills that cost a candidate
ATTEMPTS = 8  # at most, to get them
ANSWER_TOL = 0.1  # s the node's planning_time may pass the budget (its target: within budget + 0.1 s)
ROUND_TRIP_TOL = 0.5  # s more for the answer's way back to this process on a busy machine
S = CandidateResult


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return written_cell(tmp_path_factory.mktemp("workers"), SPEC, SEED)


@pytest.fixture(scope="module")
def live(cell: dict[str, Any]) -> tuple[NodeProcess, Client, Diagnostics, Any]:
    node = NodeProcess(cell["dir"] / "params.yaml", cell["dir"] / "node.log")
    client = Client("gomp_workers_test")
    try:
        diag = Diagnostics(client)
        yield node, client, diag, plan_service(client, node)
    finally:
        client.close()
        node.kill()


def state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def worker_pids(diag: Diagnostics, ready: bool) -> list[int]:
    """The node's worker pids from /diagnostics, once (``ready``) every one of them takes tasks."""
    s = diag.wait("planning workers", lambda s, v: not ready or v["ready"] == v["workers"] == v["alive"],
                  "the workers are not all ready")
    return [int(p) for p in {kv.key: kv.value for kv in s.values}["pids"].split()]


def check_valid(cell: dict[str, Any], result: Any) -> None:
    """The answer's trajectory against the scene's ground truth (limits, collisions, end poses)."""
    p = cell["params"]
    r, pl = p["robot"], p["planner"]
    q = np.array([pt.positions for pt in result.trajectory.points])
    v = np.array([pt.velocities for pt in result.trajectory.points])
    model = RobotModel(joint_names=r["joint_names"], tcp_offset=r.get("tcp_offset", [0, 0, 0.15, 0, 0, 0, 1]))
    report = verify(cell["truth"], result.grasp_index, q, v, pl.get("t_step", 0.008), model,
                    np.array(r["velocity_limits"]), np.array(r["acceleration_limits"]),
                    pl.get("grasp_rotation_limit", 0.785), pl.get("place_rotation_limit", np.pi),
                    pl.get("gripper_half_width", 0.045), pl.get("finger_length", 0.05))
    assert report.ok, f"candidate {result.grasp_index} fails the ground truth: {report.failures}"


def test_without_a_kill_the_cell_plans(live: Any, cell: dict[str, Any]) -> None:
    node, client, diag, cli = live
    worker_pids(diag, ready=True)
    # (the first request of a node pays for its first solves)
    resp, _ = client.call(cli, cell_request(cell, BUDGET), 60.0)
    assert resp.result.success, resp.result.message
    assert len(resp.result.candidates) == 28


def test_a_worker_killed_mid_request_costs_its_candidate_every_time(live: Any, cell: dict[str, Any]) -> None:
    node, client, diag, cli = live
    hits, seen = 0, []
    for attempt in range(ATTEMPTS):
        pids = worker_pids(diag, ready=True)
        victim = pids[attempt % len(pids)]
        sent = threading.Event()
        killed: list[float] = []

        def kill_when_running(victim: int = victim, sent: threading.Event = sent, killed: list = killed) -> None:
            sent.wait(30.0)
            end = time.monotonic() + 10.0
            while state(victim) != "R" and time.monotonic() < end:
                time.sleep(0.0005)
            os.kill(victim, signal.SIGKILL)
            killed.append(time.monotonic())

        killer = threading.Thread(target=kill_when_running)
        killer.start()
        req = cell_request(cell, BUDGET)
        t0 = time.monotonic()
        future = cli.call_async(req)
        sent.set()
        done = threading.Event()
        future.add_done_callback(lambda _f, done=done: done.set())
        assert done.wait(BUDGET + 30.0), "no answer"
        round_trip = time.monotonic() - t0
        killer.join()
        result = future.result().result
        statuses = [int(c.status) for c in result.candidates]
        detail = f"attempt {attempt}: {result.message}; " + "; ".join(
            f"{c.index} {c.status} {c.message}" for c in result.candidates if c.status not in (S.STATUS_SUCCESS,
                                                                                              S.STATUS_PRUNED))
        seen.append((round(killed[0] - t0, 3) if killed else None, statuses.count(S.STATUS_WORKER_FAILED),
                     round(result.planning_time, 3)))
        # whatever the kill hit: an answer within the budget, with a valid plan
        assert result.planning_time <= BUDGET + ANSWER_TOL, detail
        assert round_trip <= BUDGET + ANSWER_TOL + ROUND_TRIP_TOL, (round_trip, detail)
        assert result.success and result.grasp_index >= 0, detail
        assert result.candidates[result.grasp_index].status == S.STATUS_SUCCESS
        check_valid(cell, result)
        # its candidate, and one it had planned at most (the others it held went to the other worker; with one
        # worker, and the replacement starting beside it, the last may not fit in the budget: timed out)
        assert statuses.count(S.STATUS_WORKER_FAILED) <= 2, detail
        hits += S.STATUS_WORKER_FAILED in statuses
        if hits == TRIALS:
            break
    assert hits == TRIALS, f"only {hits} of {ATTEMPTS} kills landed on a candidate: {seen}"
    assert worker_pids(diag, ready=True) and node.alive()
