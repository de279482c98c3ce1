"""``make soak``: the node on its defaults under a streaming camera and back-to-back picks, then a table.

Starts ``gomp_planner`` on a recorded cell (``test/data/<cell>``: its ``params.yaml`` and nothing else -- no
QoS override, no environment variable), streams the cell's depth image and camera info at ``--rate`` Hz
from a camera process of its own with Fast DDS's default transports, as a camera driver does
(``--size 640x480``: the recorded 320x240 image upsampled, pixels repeated, and padded with invalid pixels to
the size asked for, with the camera matrix to match), and from this process, the orchestrator, calls
``~/plan_pick`` with the cell's candidates the moment the previous answer arrives, for ``--seconds``.
``--camera`` picks the camera's QoS: ``reliable`` (as ``realsense2_camera`` publishes by default),
``best-effort`` (sensor data), or ``both`` (the default): one run each, a node of its own each.

Per run it prints one table: requests, failures by status (a request refused for a missing or stale image
counted apart, by the cause its message names), latency p50/p95/p99/max against the time budget, the memory
of the node and all its processes (PSS, and private: what tells a leak) after the warm-up and at the end,
and, from ``/diagnostics``, the frames the node received of those the camera sent while the requests ran,
the longest gap between two depth frames it received and the oldest depth image a request was planned
against; then the targets missed.
``--json`` writes every figure too.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gomp_ros.ros.health import percentile

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CELL = REPO / "test" / "data" / "crowded_tall"
TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_INFO = "/camera/depth/camera_info"
TOPIC_GRASPS = "/grasp_candidates"
SERVICE = "/gomp_planner/plan_pick"
STALE = re.compile(r"depth image is [\d.]+ s old|no depth image received|no camera_info received")
# the causes a refusal names (gomp_ros.ros.health.TopicStats.problem)
CAUSES = (("no publisher", "no publisher"), ("incompatible QoS", "incompatible QoS"),
          ("lost in transport", "lost in transport"), ("none reported lost", "nothing arrived"))
LATE_TARGET = 0.1  # s past the budget that counts as late in the table's verdict
RECEIVED_TARGET = 0.95  # the least share of the frames sent that the node must receive
GAP_TARGET = 0.2  # s, the longest gap between two frames the node receives
MEMORY_TARGET = 30.0  # MB of growth after the warm-up
CAMERAS = {"reliable": (True,), "best-effort": (False,), "both": (True, False)}


# --- the recorded cell --------------------------------------------------------------------------------------
@dataclass
class Cell:
    dir: Path
    params: Path
    depth: Any  # sensor_msgs/Image
    info: Any  # sensor_msgs/CameraInfo
    grasps: Any  # geometry_msgs/PoseArray
    budget: float  # s, planner.time_budget of the cell


def load_cell(path: Path, scale: int = 1, size: tuple[int, int] | None = None) -> Cell:
    """The cell's params file, its first depth image, camera info and grasp candidates (upsampled ``scale``
    times in each direction, or to fit ``size`` (width, height): see :func:`fit`)."""
    import yaml
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image

    from gomp_ros.bags.bagio import read_bag
    from gomp_ros.core.params import load_params_file

    raw: dict[str, bytes] = {}
    for m in read_bag(path / "bag", topics=[TOPIC_DEPTH, TOPIC_INFO, TOPIC_GRASPS]):
        raw.setdefault(m.topic, bytes(m.raw))
    missing = {TOPIC_DEPTH, TOPIC_INFO, TOPIC_GRASPS} - set(raw)
    if missing:
        raise SystemExit(f"soak: {path / 'bag'} lacks {', '.join(sorted(missing))}")
    depth = deserialize_message(raw[TOPIC_DEPTH], Image)
    info = deserialize_message(raw[TOPIC_INFO], CameraInfo)
    if size is not None:
        depth, info = fit(depth, info, *size)
    elif scale > 1:
        depth, info = upsample(depth, info, scale)
    params = load_params_file(path / "params.yaml")
    yaml.safe_load((path / "params.yaml").read_text())  # readable as plain YAML too (the node reads it)
    return Cell(path, path / "params.yaml", depth, info, deserialize_message(raw[TOPIC_GRASPS], PoseArray),
                float(params["planner.time_budget"]))


def _pixels(depth: Any) -> np.ndarray:
    """The image's pixels (h, w), in its own encoding's dtype (32FC1 or 16UC1) and byte order."""
    dt = np.dtype("f4" if depth.encoding == "32FC1" else "u2").newbyteorder(">" if depth.is_bigendian else "<")
    rows = np.frombuffer(bytes(depth.data), np.uint8).reshape(depth.height, depth.step)
    return np.ascontiguousarray(rows[:, : depth.width * dt.itemsize]).view(dt).reshape(depth.height, depth.width)


def upsample(depth: Any, info: Any, s: int) -> tuple[Any, Any]:
    """The same view at ``s`` times the resolution: every pixel repeated s x s, K scaled about pixel centres."""
    img = _pixels(depth)
    dt = img.dtype
    big = np.repeat(np.repeat(img, s, axis=0), s, axis=1)
    depth.height, depth.width = big.shape
    depth.step = big.shape[1] * dt.itemsize
    depth.data = big.tobytes()
    k = np.array(info.k, dtype=float).reshape(3, 3)
    k[0, 0] *= s
    k[1, 1] *= s
    k[0, 2] = k[0, 2] * s + (s - 1) / 2
    k[1, 2] = k[1, 2] * s + (s - 1) / 2
    p = np.array(info.p, dtype=float).reshape(3, 4)
    p[:2, :3] = k[:2, :3]
    info.k, info.p = k.ravel().tolist(), p.ravel().tolist()
    info.height, info.width = depth.height, depth.width
    return depth, info


def fit(depth: Any, info: Any, width: int, height: int) -> tuple[Any, Any]:
    """The same view in a ``width`` x ``height`` image: upsampled by the largest whole factor that fits, then
    padded on every side with invalid pixels (NaN, or 0 for 16UC1), the principal point moved to match."""
    s = min(width // depth.width, height // depth.height)
    if s < 1:
        raise SystemExit(f"soak: {width}x{height} is smaller than the recorded {depth.width}x{depth.height}")
    if s > 1:
        depth, info = upsample(depth, info, s)
    img = _pixels(depth)
    dt = img.dtype
    left, top = (width - depth.width) // 2, (height - depth.height) // 2
    big = np.full((height, width), np.nan if dt.kind == "f" else 0, dtype=dt)
    big[top:top + depth.height, left:left + depth.width] = img
    depth.height, depth.width, depth.step = height, width, width * dt.itemsize
    depth.data = big.tobytes()
    k = np.array(info.k, dtype=float).reshape(3, 3)
    k[0, 2] += left
    k[1, 2] += top
    p = np.array(info.p, dtype=float).reshape(3, 4)
    p[:2, :3] = k[:2, :3]
    info.k, info.p = k.ravel().tolist(), p.ravel().tolist()
    info.height, info.width = height, width
    return depth, info


# --- the camera process ---------------------------------------------------------------------------------------
def camera_main(depth_raw: bytes, info_raw: bytes, rate: float, reliable: bool, stop: Any, sent: Any) -> None:
    """Publish the image and its camera info at ``rate`` Hz, stamped now, until ``stop`` is set, as a camera
    driver does (its process's default Fast DDS configuration); ``sent`` counts the frames sent so far."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rclpy.serialization import deserialize_message
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import CameraInfo, Image

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the orchestrator stops us
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("gomp_soak_camera")
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE) if reliable else qos_profile_sensor_data
    pub_depth = node.create_publisher(Image, TOPIC_DEPTH, qos)
    pub_info = node.create_publisher(CameraInfo, TOPIC_INFO, qos)
    depth, info = deserialize_message(depth_raw, Image), deserialize_message(info_raw, CameraInfo)
    period, n = 1.0 / rate, 0
    t0 = time.monotonic()
    while not stop.is_set():
        now = node.get_clock().now().to_msg()
        depth.header.stamp = info.header.stamp = now
        pub_info.publish(info)
        pub_depth.publish(depth)
        n += 1
        sent.value = n
        time.sleep(max(0.0, t0 + n * period - time.monotonic()))
    node.destroy_node()
    rclpy.try_shutdown()


# --- memory -----------------------------------------------------------------------------------------------------
def process_tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (from /proc)."""
    out, todo = [pid], [pid]
    while todo:
        for f in Path(f"/proc/{todo.pop()}/task").glob("*/children"):
            try:
                kids = [int(x) for x in f.read_text().split()]
            except OSError:
                continue
            out.extend(kids)
            todo.extend(kids)
    return out


def memory_by_process(pid: int) -> dict[int, tuple[float, float]]:
    """(PSS, private) of ``pid`` and of each of its descendants, MB (from /proc). PSS shares each page among
    every process that maps it, also processes outside this tree (another Python with the same libraries
    starting or exiting moves it by tens of MB in every process at once); private memory (USS: the pages only
    this process maps) moves only with what the process itself allocates: it is what tells a leak."""
    out = {}
    for p in process_tree(pid):
        try:
            text = Path(f"/proc/{p}/smaps_rollup").read_text()
        except OSError:
            continue
        kb = {k: int(v) for k, v in re.findall(r"^(Pss|Private_Clean|Private_Dirty):\s+(\d+) kB", text, re.M)}
        if "Pss" in kb:
            out[p] = (kb["Pss"] / 1024.0, (kb.get("Private_Clean", 0) + kb.get("Private_Dirty", 0)) / 1024.0)
    return out


def memory_mb(pid: int, detail: list | None = None, t: float = 0.0) -> tuple[float, int, float]:
    """(PSS of ``pid`` and its descendants summed, MB; how many processes; their private memory summed, MB);
    each process's to ``detail``."""
    each = memory_by_process(pid)
    if detail is not None:
        detail.append((round(t), {("node" if p == pid else str(p)): (round(a, 1), round(b, 1))
                                  for p, (a, b) in each.items()}))
    return sum(a for a, _ in each.values()), len(each), sum(b for _, b in each.values())


# --- the orchestrator ----------------------------------------------------------------------------------------------
@dataclass
class Answer:
    sent: float  # s since the soak started
    latency: float  # s from the call to the answer
    budget: float
    success: bool
    kind: str  # "ok", "stale input", or the status most of its candidates have
    message: str


@dataclass
class Soak:
    camera: str = "reliable"  # its QoS: reliable or best effort
    size: str = ""  # the image, e.g. "640x480 32FC1"
    answers: list[Answer] = field(default_factory=list)
    memory: list[tuple[float, float, int, float]] = field(default_factory=list)  # (t s, PSS MB, processes, private MB)
    memory_detail: list[tuple[float, dict[str, tuple[float, float]]]] = field(default_factory=list)  # (t, {p: PSS,
    # private})
    diagnostics: list[dict[str, dict[str, str]]] = field(default_factory=list)  # per array: name -> values
    sent_at: list[int] = field(default_factory=list)  # frames the camera had sent when each array came
    window: tuple[int, int] = (0, -1)  # the arrays from the first request's to the last's
    frames_sent: int = 0
    seconds: float = 0.0


def classify(result: Any) -> str:
    from gomp_interfaces.msg import CandidateResult

    if result.success:
        return "ok"
    if STALE.search(result.message):
        return "stale input: " + next((name for key, name in CAUSES if key in result.message), "no cause named")
    names = {v: k[len("STATUS_"):].lower() for k, v in vars(CandidateResult).items()
             if k.startswith("STATUS_") and isinstance(v, int)}
    counts = Counter(names.get(int(c.status), str(c.status)) for c in result.candidates)
    return counts.most_common(1)[0][0] if counts else "no candidates"


def run(args: argparse.Namespace, reliable: bool) -> Soak:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions

    from gomp_interfaces.srv import PlanPick

    cell = load_cell(args.cell, size=args.size)
    budget = args.budget if args.budget > 0 else cell.budget
    kind = "reliable" if reliable else "best-effort"
    out = Soak(camera=kind, size=f"{cell.depth.width}x{cell.depth.height} {cell.depth.encoding}")
    args.out.mkdir(parents=True, exist_ok=True)
    log_path = args.out / f"node-{kind}.log"
    exe = args.node_exe or Path(sys.executable).parent / "gomp_planner"
    # the node as a user starts it: a params file, no QoS override, no Fast DDS variable of ours
    env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    with open(log_path, "wb") as log:
        node = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(cell.params), *args.node_args],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
    ctx = mp.get_context("spawn")
    stop, sent = ctx.Event(), ctx.Value("l", 0)
    camera = ctx.Process(target=camera_main, args=(serialize_message(cell.depth), serialize_message(cell.info),
                                                   args.rate, reliable, stop, sent), daemon=True)
    # a context of its own per run (``--camera both`` runs twice in this process), spun by a thread that is
    # joined before the context goes
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    client = rclpy.create_node("gomp_soak", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    spinner = threading.Thread(target=_spin, args=(executor,), daemon=True)
    spinner.start()
    _listen_diagnostics(client, out, sent)
    cli = client.create_client(PlanPick, SERVICE)
    try:
        print(f"soak: {cell.dir.name}, {kind} camera, {out.size} at {args.rate:g} Hz, "
              f"{len(cell.grasps.poses)} candidates per request, budget {budget:g} s, {args.seconds:g} s "
              f"(warm-up {args.warmup:g} s); node log {log_path}", flush=True)
        end = time.monotonic() + 180
        while not cli.wait_for_service(timeout_sec=0.5):
            if node.poll() is not None or time.monotonic() > end:
                raise SystemExit(f"soak: the node did not come up; its log:\n{log_path.read_text()[-3000:]}")
        camera.start()
        _wait_for_stream(out, node, log_path)  # the camera streaming to the node before the first request
        _orchestrate(cli, PlanPick, cell, budget, args, node.pid, out)
    finally:
        stop.set()
        if camera.pid is not None:
            camera.join(10)
        out.frames_sent = int(sent.value)
        node.send_signal(signal.SIGINT)
        try:
            node.wait(30)
        except subprocess.TimeoutExpired:
            node.kill()
        executor.shutdown(timeout_sec=2.0)
        spinner.join(5.0)
        client.destroy_node()
        rclpy.try_shutdown(context=context)
    return out


def _spin(executor: Any) -> None:
    try:
        executor.spin()
    except Exception:  # (shut down while spinning)
        pass


def _listen_diagnostics(client: Any, out: Soak, sent: Any) -> None:
    try:
        from diagnostic_msgs.msg import DiagnosticArray
    except ImportError:  # an environment without the diagnostics messages: the table says n/a
        return

    def on_array(msg: Any) -> None:
        out.sent_at.append(int(sent.value))  # (the camera's count as the node's figures arrive)
        out.diagnostics.append({s.name: {kv.key: kv.value for kv in s.values}
                                | {"_level": str(ord(s.level)), "_message": s.message} for s in msg.status})

    client.create_subscription(DiagnosticArray, "/diagnostics", on_array, 10)


def _wait_for_stream(out: Soak, node: subprocess.Popen, log_path: Path, timeout: float = 60.0) -> None:
    """Until the node's /diagnostics say its depth input streams (not stale; losses in transport may warn)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and node.poll() is None:
        last = out.diagnostics[-1] if out.diagnostics else {}
        depth = next((v for k, v in last.items() if k.endswith(TOPIC_DEPTH)), None)
        if depth is not None and depth["_level"] in ("0", "1") and int(depth["messages"]) > 0:
            return
        time.sleep(0.2)
    if not out.diagnostics and node.poll() is None:
        return
    raise SystemExit(f"soak: the node's depth input did not come up in {timeout:g} s; its log:\n"
                     f"{log_path.read_text()[-3000:]}")


def _orchestrate(cli: Any, srv: Any, cell: Cell, budget: float, args: argparse.Namespace, node_pid: int,
                 out: Soak) -> None:
    t0 = time.monotonic()
    warm_done = False
    next_mem = 0.0
    first = len(out.diagnostics)  # (the frames are counted from the first array after the requests start)
    while (now := time.monotonic() - t0) < args.seconds:
        if not warm_done and now >= args.warmup:
            out.memory.append((now, *memory_mb(node_pid, out.memory_detail, now)))
            warm_done, next_mem = True, now + 10.0
        elif warm_done and now >= next_mem:
            out.memory.append((now, *memory_mb(node_pid, out.memory_detail, now)))
            next_mem = now + 10.0
        req = srv.Request()
        req.grasps = cell.grasps
        req.time_budget = float(budget)
        done = threading.Event()
        t_call = time.perf_counter()
        ns = time.monotonic_ns()  # the stamp says when it was sent (the system's monotonic clock)
        req.grasps.header.stamp.sec, req.grasps.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        future = cli.call_async(req)
        future.add_done_callback(lambda _f, d=done: d.set())
        if not done.wait(budget + 30.0):
            cli.remove_pending_request(future)
            raise SystemExit(f"soak: no answer within {budget + 30:g} s (request {len(out.answers)})")
        latency = time.perf_counter() - t_call
        result = future.result().result
        out.answers.append(Answer(now, latency, budget, result.success, classify(result), result.message))
        if args.verbose:
            print(f"{now:7.1f} s  {latency:6.3f} s  {classify(result):12s} {result.message[:100]}", flush=True)
    out.seconds = time.monotonic() - t0
    out.memory.append((out.seconds, *memory_mb(node_pid, out.memory_detail, out.seconds)))
    last = len(out.diagnostics)
    time.sleep(1.5)  # one more /diagnostics array covering the end
    out.window = (first, max(first, last))


# --- the table -------------------------------------------------------------------------------------------------------
def _depth(array: dict[str, dict[str, str]]) -> dict[str, str]:
    return next((v for k, v in array.items() if k.endswith(TOPIC_DEPTH)), {})


def frames_in_window(s: Soak) -> tuple[int, int] | None:
    """(frames the camera sent, frames the node received) between the first /diagnostics array after the
    requests started and the first after they ended; None without two such arrays."""
    a, b = s.window
    if b >= len(s.diagnostics) or b <= a or "messages" not in _depth(s.diagnostics[a]) \
            or "messages" not in _depth(s.diagnostics[b]):
        return None
    got = int(_depth(s.diagnostics[b])["messages"]) - int(_depth(s.diagnostics[a])["messages"])
    return s.sent_at[b] - s.sent_at[a], got


def figures(s: Soak, warmup: float) -> dict[str, Any]:
    lat = [a.latency for a in s.answers]
    budget = s.answers[0].budget if s.answers else float("nan")
    kinds = Counter(a.kind for a in s.answers if a.kind != "ok")
    over = [a.latency - a.budget for a in s.answers]
    last = s.diagnostics[-1] if s.diagnostics else {}
    depth = _depth(last)
    req = next((v for k, v in last.items() if k.endswith("requests")), {})
    mem_warm = s.memory[0][1] if s.memory else float("nan")
    mem_end = s.memory[-1][1] if s.memory else float("nan")
    own_warm = s.memory[0][3] if s.memory else float("nan")
    own_end = s.memory[-1][3] if s.memory else float("nan")
    window = frames_in_window(s)
    refused = {k.removeprefix("stale input: "): v for k, v in kinds.items() if k.startswith("stale input")}
    return {
        "camera": s.camera, "image": s.size,
        "seconds": round(s.seconds, 1),
        "requests": len(s.answers),
        "succeeded": sum(a.success for a in s.answers),
        "failures": dict(kinds),
        "stale_input": sum(refused.values()),
        "stale_input_by_cause": refused,
        "stale_input_without_cause": refused.get("no cause named", 0),
        "budget_s": budget,
        "latency_p50_s": percentile(lat, 50), "latency_p95_s": percentile(lat, 95),
        "latency_p99_s": percentile(lat, 99), "latency_max_s": max(lat, default=float("nan")),
        "later_than_budget_50ms": sum(o > 0.05 for o in over),
        "later_than_budget_100ms": sum(o > LATE_TARGET for o in over),
        "memory_after_warmup_mb": mem_warm, "memory_end_mb": mem_end, "memory_growth_mb": mem_end - mem_warm,
        "private_after_warmup_mb": own_warm, "private_end_mb": own_end, "private_growth_mb": own_end - own_warm,
        "memory_processes": s.memory[-1][2] if s.memory else 0,
        "memory_trace_mb": [(round(t), round(m, 1), round(u, 1)) for t, m, _, u in s.memory],
        "memory_by_process_mb": s.memory_detail,
        "frames_sent": s.frames_sent,
        "frames_received": depth.get("messages", "n/a"),
        "frames_sent_while_planning": window[0] if window else "n/a",
        "frames_received_while_planning": window[1] if window else "n/a",
        "frames_received_share": window[1] / window[0] if window and window[0] > 0 else float("nan"),
        "frames_lost_in_transport": depth.get("lost in transport", "n/a"),
        "longest_frame_gap_s": depth.get("longest gap since start (s)", "n/a"),
        "oldest_depth_at_request_s": req.get("oldest depth image planned against since start (s)", "n/a"),
        "subscription_qos": depth.get("subscription QoS", "n/a"),
        "publishers_qos": depth.get("publishers' QoS", "n/a"),
        "warmup_s": warmup,
    }


def table(f: dict[str, Any]) -> str:
    b = f["budget_s"]
    fail = ", ".join(f"{k} {v}" for k, v in sorted(f["failures"].items())) or "none"
    causes = ", ".join(f"{k} {v}" for k, v in sorted(f["stale_input_by_cause"].items()))

    def sec(x: float) -> str:
        return f"{x:.3f} s ({x - b:+.3f})"

    share = f["frames_received_share"]
    rows = [
        ("camera", f"{f['camera']}, {f['image']}"),
        ("the node's subscription", str(f["subscription_qos"])),
        ("duration", f"{f['seconds']:.0f} s"),
        ("requests", f"{f['requests']} ({f['succeeded']} succeeded)"),
        ("failures by status", fail),
        ("refused for a missing or stale image", str(f["stale_input"]) + (f" ({causes})" if causes else "")),
        ("time budget", f"{b:g} s"),
        ("latency p50 (vs budget)", sec(f["latency_p50_s"])),
        ("latency p95", sec(f["latency_p95_s"])),
        ("latency p99", sec(f["latency_p99_s"])),
        ("latency max", sec(f["latency_max_s"])),
        ("answers later than budget + 0.05 s", str(f["later_than_budget_50ms"])),
        ("answers later than budget + 0.1 s", str(f["later_than_budget_100ms"])),
        (f"memory after warm-up ({f['warmup_s']:g} s; PSS, private)",
         f"{f['memory_after_warmup_mb']:.1f} MB, {f['private_after_warmup_mb']:.1f} MB"),
        (f"memory at the end ({f['memory_processes']} processes)",
         f"{f['memory_end_mb']:.1f} MB, {f['private_end_mb']:.1f} MB"),
        ("memory growth after warm-up (PSS, private)",
         f"{f['memory_growth_mb']:+.1f} MB, {f['private_growth_mb']:+.1f} MB"),
        ("depth frames sent / received while planning",
         f"{f['frames_sent_while_planning']} / {f['frames_received_while_planning']}"
         + (f" ({100 * share:.1f} %)" if share == share else "")),
        ("depth frames sent / received since the start", f"{f['frames_sent']} / {f['frames_received']}"),
        ("lost in transport (the middleware's count)", str(f["frames_lost_in_transport"])),
        ("longest gap between frames the node saw", _s(f["longest_frame_gap_s"])),
        ("oldest depth image a request was planned against", _s(f["oldest_depth_at_request_s"])),
    ]
    w = max(len(k) for k, _ in rows)
    v = max(len(x) for _, x in rows)
    lines = [f"| {'figure':{w}} | {'value':{v}} |", f"|{'-' * (w + 2)}|{'-' * (v + 2)}|"]
    lines += [f"| {k:{w}} | {x:{v}} |" for k, x in rows]
    return "\n".join(lines)


def _s(x: Any) -> str:
    try:
        return f"{float(x):.3f} s"
    except (TypeError, ValueError):
        return str(x)


def verdict(f: dict[str, Any]) -> list[str]:
    """The targets missed (empty: all met)."""
    missed = []
    cam = f"{f['camera']} camera: "
    if f["stale_input"]:
        missed.append(f"{cam}{f['stale_input']} requests refused for a missing or stale image")
    if f["stale_input_without_cause"]:
        missed.append(f"{cam}{f['stale_input_without_cause']} refusals name no cause")
    if f["later_than_budget_100ms"]:
        missed.append(f"{cam}{f['later_than_budget_100ms']} answers later than budget + {LATE_TARGET:g} s")
    if not f["private_growth_mb"] < MEMORY_TARGET:  # (PSS moves with processes outside the node's: see memory_mb)
        missed.append(f"{cam}private memory grew {f['private_growth_mb']:.1f} MB after the warm-up")
    share = f["frames_received_share"]
    if not share >= RECEIVED_TARGET:
        missed.append(f"{cam}{100 * share:.1f} % of the frames received (target {100 * RECEIVED_TARGET:.0f} %)")
    try:
        gap = float(f["longest_frame_gap_s"])
    except (TypeError, ValueError):
        gap = float("nan")
    if not gap <= GAP_TARGET:
        missed.append(f"{cam}longest gap between frames {gap:.3f} s (target {GAP_TARGET:g} s)")
    return missed


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not WIDTHxHEIGHT: {text!r}") from None
    return w, h


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gomp_ros.tools.soak", description=__doc__.splitlines()[0])
    ap.add_argument("--cell", type=Path, default=DEFAULT_CELL, help="a recorded cell: bag/ and params.yaml")
    ap.add_argument("--seconds", type=float, default=float(os.environ.get("SOAK_S", 600)),
                    help="how long to send requests, per camera (default $SOAK_S or 600)")
    ap.add_argument("--warmup", type=float, default=None, help="s before the first memory figure "
                    "(default a tenth of --seconds, at most 60)")
    ap.add_argument("--rate", type=float, default=30.0, help="camera frames per second (default 30)")
    ap.add_argument("--size", type=_size, default=(640, 480), metavar="WxH",
                    help="the camera's image: the recorded one upsampled and padded to fit (default 640x480)")
    ap.add_argument("--budget", type=float, default=0.0, help="s per request (default the cell's time_budget)")
    ap.add_argument("--camera", choices=sorted(CAMERAS), default="both",
                    help="the camera's QoS: reliable (as realsense2_camera publishes by default), best-effort "
                    "(sensor data), or both, one run each (default); the node keeps its defaults either way")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "soak", help="node logs and figures (default out/soak)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here (a list, one per run)")
    ap.add_argument("--verbose", action="store_true", help="one line per request")
    ap.add_argument("--node-exe", type=Path, default=None, help="the node's executable (default the venv's "
                    "gomp_planner)")
    ap.add_argument("--node-arg", dest="node_args", action="append", default=[],
                    help="extra --ros-args argument for the node (repeatable)")
    args = ap.parse_args(argv)
    if args.warmup is None:
        args.warmup = min(60.0, args.seconds / 10)
    runs, missed = [], []
    for reliable in CAMERAS[args.camera]:
        f = figures(run(args, reliable), args.warmup)
        print(table(f), flush=True)
        runs.append(f)
        missed += verdict(f)
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1, default=str))
    print("targets met" if not missed else "targets missed: " + "; ".join(missed))
    return 0 if not missed else 1


if __name__ == "__main__":
    sys.exit(main())
