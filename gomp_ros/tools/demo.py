"""``make demo``: the node with the default configuration on the bundled sample scene.

Starts ``gomp_planner`` (``config/gomp_planner.yaml``, with the sample cell's ``planner.object_extent``: its
objects hang up to 10.5 cm below a grasp, more than the default 6 cm), waits for its ``~/plan_pick`` service,
sends it each request recorded in ``test/data/sample/bag`` with the depth image and camera info recorded
before it in the request itself (so nothing depends on the middleware delivering one sample on time, or on
how long the node takes to start on a busy machine), prints the candidates of the first request as a table
and the chosen grasp; then the whole pick of the first request against ``gomp_sim`` (a stand-in for the UR
driver's trajectory controller, started first, the robot standing above its base): the approach planned with
the transport and executed, the gripper closing, ``~/execute_transport``, the transport executed, the gripper
opening, with the timeline and the executed joint states against the planned ones. Writes plots to
``out/demo/`` and stops both processes with SIGINT.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "test" / "data" / "sample" / "bag"
CONFIG = REPO / "config" / "gomp_planner.yaml"
SAMPLE_PARAMS = REPO / "test" / "data" / "sample" / "params.yaml"
START_TIMEOUT = 300.0  # s for the node's service to appear (its workers load their model; a busy machine)
CALL_TIMEOUT = 120.0  # s for an answer, far beyond the budget: an answer always comes
STATUS = {0: "success", 1: "IK failed", 2: "start in collision", 3: "infeasible", 4: "timed out", 5: "pruned",
          6: "invalid input", 7: "check failed", 8: "place IK failed", 9: "worker failed"}


def _table(result) -> str:
    rows = [("cand", "status", "grasp rot (deg)", "motion (s)", "baseline (s)", "speed-up", "planning (s)")]
    for c in result.candidates:
        ok = c.status == 0
        rows.append((f"{c.index}{' *' if c.index == result.grasp_index else ''}", STATUS[int(c.status)],
                     f"{math.degrees(c.grasp_rotation):+.1f}" if ok else "-", f"{c.duration:.3f}" if ok else "-",
                     f"{c.baseline_duration:.3f}" if ok else "-",
                     f"{c.baseline_duration / c.duration:.1f}x" if ok and c.duration > 0 else "-",
                     f"{c.planning_time:.3f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _plots(result, out: Path, extent: float) -> list[Path]:
    """Fig. 4 of the paper for the chosen candidate (its horizon search, re-planned here in-process with
    its history, with the node's ``planner.object_extent`` ``extent``) and a top view of the height map with
    every candidate and the TCP path."""
    from gomp_ros.bags.bagio import read_bag
    from gomp_ros.core.config import PlannerConfig
    from gomp_ros.core.context import PlannerContext
    from gomp_ros.core.geometry import pose_to_matrix
    from gomp_ros.core.heightmap import build_height_map
    from gomp_ros.core.params import load_params_file
    from gomp_ros.core.planner import plan_candidate
    from gomp_ros.core.results import Status
    from gomp_ros.ros.convert import depth_from_image, grasps_from_pose_array, intrinsics
    from gomp_ros.tools.plots import plot_horizons, plot_top_view

    cfg = dataclasses.replace(PlannerConfig.from_params(load_params_file(CONFIG)), object_extent=extent)
    msgs = {m.topic: m.msg for m in read_bag(SAMPLE, topics=["/camera/depth/image_rect_raw",
                                                             "/camera/depth/camera_info"])}
    first = next(m.msg for m in read_bag(SAMPLE, topics=["/grasp_candidates"]))
    depth = depth_from_image(msgs["/camera/depth/image_rect_raw"])
    hmap = build_height_map(depth, intrinsics(msgs["/camera/depth/camera_info"], depth.shape),
                            pose_to_matrix(cfg.camera_pose))
    grasps = [g if isinstance(g, np.ndarray) else None for g in grasps_from_pose_array(first, cfg)]
    ctx = PlannerContext.create(cfg)
    paths = []
    k = result.grasp_index
    q = np.array([p.positions for p in result.trajectory.points])
    tcp = ctx.model.point_positions(q, [("tcp", (0.0, 0.0, 0.0))])[:, 0] if len(q) else None
    if k >= 0:
        replan = plan_candidate(ctx, hmap, k, grasps[k], pose_to_matrix(cfg.place_pose), time.monotonic() + 30,
                                keep_history=True)
        if replan.history:
            paths.append(plot_horizons(replan.history, cfg.v_max, cfg.a_max, out / "trajectory.png",
                                       f"candidate {k} planned again alone (no other candidate's motion to start "
                                       "from): feasible horizons of its search, shortest last"))
    statuses = [Status(int(c.status)) for c in result.candidates]
    arm = None
    if len(q):
        spheres = ctx.arm.spheres
        balls = list(zip(spheres.frames, (tuple(c) for c in spheres.centres), strict=True))
        arm = (ctx.model.point_positions(q[:1], balls)[0], spheres.radii)
    paths.append(plot_top_view(hmap, grasps, statuses, k, tcp, cfg.boxes, out / "top_view.png",
                               "height map from the depth image, candidates (green: planned), TCP path, "
                               "the arm at the pick", arm))
    return paths


def _sample_extent() -> float:
    """``planner.object_extent`` of the sample cell (m): how far its objects may hang below a grasp."""
    from gomp_ros.core.params import load_params_file

    return float(load_params_file(SAMPLE_PARAMS)["planner.object_extent"])


def requests_of(bag: Path) -> list:
    """A ``PlanPick`` request per ``/grasp_candidates`` message of ``bag``, in order, each with the depth image
    and camera info recorded before it (what the node, fed the bag on its topics, would plan against)."""
    from gomp_interfaces.srv import PlanPick
    from gomp_ros.bags.bagio import read_bag

    latest: dict[str, object] = {}
    out = []
    for m in read_bag(bag, topics=["/camera/depth/image_rect_raw", "/camera/depth/camera_info",
                                   "/grasp_candidates"]):
        if m.topic != "/grasp_candidates":
            latest[m.topic] = m.msg
            continue
        if len(latest) < 2:
            raise SystemExit(f"{bag}: a request before its depth image and camera info")
        out.append(PlanPick.Request(grasps=m.msg, depth=latest["/camera/depth/image_rect_raw"],
                                    camera_info=latest["/camera/depth/camera_info"], execute=False))
    return out


def _call(client, cli, req, timeout: float):
    """The service's response to ``req`` (None if none came within ``timeout`` s)."""
    done = threading.Event()
    future = cli.call_async(req)
    future.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout):
        cli.remove_pending_request(future)
        return None
    return future.result()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gomp_demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "out" / "demo")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from gomp_interfaces.srv import PlanPick
    from gomp_ros.core.params import load_params_file
    from gomp_ros.tools.pick import JointLog, plot_pick, timeline, whole_pick

    exe = Path(sys.executable).parent / "gomp_planner"
    sim_proc = subprocess.Popen([str(Path(sys.executable).parent / "gomp_sim")], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    sim_log: list[str] = []
    threading.Thread(target=lambda: sim_log.extend(sim_proc.stdout), daemon=True).start()
    extent = _sample_extent()
    requests = requests_of(SAMPLE)
    print(f"starting {exe.name} with {CONFIG.relative_to(REPO)} and the sample cell's planner.object_extent "
          f"{extent:.3f} m ...", flush=True)
    node_proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(CONFIG),
                                  "-p", f"planner.object_extent:={extent!r}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log: list[str] = []
    threading.Thread(target=lambda: log.extend(node_proc.stdout), daemon=True).start()
    rclpy.init()
    client = Node("gomp_demo")
    cli = client.create_client(PlanPick, "/gomp_planner/plan_pick")
    transport_cli = client.create_client(Trigger, "/gomp_planner/execute_transport")
    names = list(load_params_file(CONFIG)["robot.joint_names"])
    joints = JointLog(client, names)
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    code = 0
    try:
        end = time.monotonic() + START_TIMEOUT
        while not cli.wait_for_service(timeout_sec=0.5):
            if node_proc.poll() is not None or time.monotonic() > end:
                print("the node did not come up; its log:\n" + "".join(log), file=sys.stderr)
                return 1
        print(f"sending {SAMPLE.relative_to(REPO)}'s {len(requests)} requests to /gomp_planner/plan_pick, each with "
              "the depth image and camera info recorded before it", flush=True)
        results = []
        for i, req in enumerate(requests):
            response = _call(client, cli, req, CALL_TIMEOUT)
            result = response.result if response is not None else None
            if result is None:
                print(f"no answer to request {i} within {CALL_TIMEOUT:g} s; the node's log:\n" + "".join(log),
                      file=sys.stderr)
                return 1
            results.append(result)
        for i, r in enumerate(results):
            print(f"\nrequest {i}: {len(r.candidates)} candidates, {r.planning_time:.3f} s planning: {r.message}")
        first = results[0]
        print("\n" + _table(first))
        if first.success:
            p, q = first.grasp_pose.position, first.grasp_pose.orientation
            best = first.candidates[first.grasp_index]
            print(f"\nchosen grasp: candidate {first.grasp_index}, TCP at ({p.x:.3f}, {p.y:.3f}, {p.z:.3f}) m, "
                  f"quaternion ({q.x:.3f}, {q.y:.3f}, {q.z:.3f}, {q.w:.3f}), rotated "
                  f"{math.degrees(best.grasp_rotation):+.1f} deg about its grasp axis; motion {first.duration:.3f} s, "
                  f"{best.baseline_duration / first.duration:.1f}x faster than lift/move/lower at UR default speed")
        else:
            code = 1
        paths = _plots(first, args.out, extent)
        while joints.latest() is None and time.monotonic() < end:
            time.sleep(0.05)
        print(f"\nthe whole pick of request 0 against gomp_sim, from the robot's state on /joint_states "
              f"{np.round(joints.latest()[1], 3).tolist() if joints.latest() else '(none)'}:", flush=True)
        pick = whole_pick(client, cli, transport_cli, joints, requests[0], names, _call, CALL_TIMEOUT)
        print(f"  {pick.message}")
        if pick.ok:
            print(timeline(pick))
            print(f"  executed joint states against the planned ones, at every sample: approach within "
                  f"{pick.errors[0]:.1e} rad, transport within {pick.errors[1]:.1e} rad")
            paths.append(plot_pick(pick, names, args.out / "whole_pick.png"))
        if not pick.ok or max(pick.errors) > 0.01:
            print("the whole pick failed; gomp_sim's log:\n" + "".join(sim_log[-20:]), file=sys.stderr)
            code = 1
        print("\nplots:")
        for path in paths:
            print(f"  {path}")
    finally:
        sim_proc.send_signal(signal.SIGINT)
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node_proc.kill()
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=2.0)
        client.destroy_node()
        rclpy.try_shutdown()
        try:
            sim_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim_proc.kill()
        print(f"node stopped (exit status {node_proc.returncode}), gomp_sim stopped (exit status "
              f"{sim_proc.returncode})")
    return code


if __name__ == "__main__":
    sys.exit(main())
