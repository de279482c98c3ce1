"""End-to-end tests of ``gomp_replay IN_BAG OUT_BAG --params-file F`` (INTERFACE.md), run as a subprocess.

Scenes come from :mod:`gomp_ros.scenegen`; every successful trajectory is checked against the scene's ground
truth (true solids, true limits) with :func:`gomp_ros.scenegen.verify.verify`, not against the planner's own
model. Each scene is generated and replayed once (module-scoped fixtures); several tests assert on it.
Scenes are small (4-6 candidates) and ``planner.time_budget`` is raised to 30 s so that the results do not
depend on the speed of the machine.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from helpers import console_script
from scipy.spatial.transform import Rotation

from gomp_ros.bags.bagio import BagWriter, bag_info, make_typestore, read_bag
from gomp_ros.core.robot import RobotModel
from gomp_ros.scenegen import (
    BASE_FRAME,
    OPTICAL_FRAME,
    TOPIC_CAMERA_INFO,
    TOPIC_DEPTH,
    TOPIC_GRASPS,
    UR_JOINTS,
    SceneSpec,
    SceneTruth,
    generate,
    write_scene,
)
from gomp_ros.scenegen.verify import verify

TOPIC_RESULT = "/gomp_planner/result"
TOPIC_TRAJECTORY = "/scaled_joint_trajectory_controller/joint_trajectory"
STATUS_SUCCESS = 0
TIME_BUDGET = 30.0  # s per request: generous, so that no candidate times out on a slow machine
FINGER_LENGTH = 0.05  # m, planner.finger_length default (the scene params file leaves it out)
RUN_TIMEOUT = 240  # s per gomp_replay run
MS = 10**6


def run_replay(in_bag: Path, out_bag: Path, params: Path | None) -> subprocess.CompletedProcess[str]:
    cmd = [console_script("gomp_replay"), str(in_bag), str(out_bag)]
    if params is not None:
        cmd += ["--params-file", str(params)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT, check=False)


def _describe(proc: subprocess.CompletedProcess[str]) -> str:
    return f"exit {proc.returncode}\n--- stdout:\n{proc.stdout}\n--- stderr:\n{proc.stderr}"


def _set_time_budget(params: Path, budget: float) -> None:
    doc = yaml.safe_load(params.read_text())
    doc["gomp_planner"]["ros__parameters"]["planner"]["time_budget"] = float(budget)
    params.write_text(yaml.safe_dump(doc, sort_keys=False))


def _seconds(duration: Any) -> float:
    return int(duration.sec) + int(duration.nanosec) * 1e-9


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _pose7(pose: Any) -> np.ndarray:
    p, o = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], dtype=float)


def _one_line_reason(proc: subprocess.CompletedProcess[str]) -> str:
    """The stderr of a failed run: exactly one non-empty line, no traceback."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected a one-line reason on stderr\n{_describe(proc)}"
    assert "Traceback" not in proc.stderr, _describe(proc)
    return lines[0]


# ----------------------------------------------------------------------------------------------------
# Replayed scenes


@dataclass(frozen=True)
class SceneCase:
    spec: SceneSpec
    storage: str


CASES = {
    "32FC1_base_link_mcap": SceneCase(
        SceneSpec(
            name="replay_f32_base",
            seed=101,
            n_candidates=(4, 6),
            n_objects=(3, 4),
            depth_encoding="32FC1",
            grasp_frame=BASE_FRAME,
        ),
        "mcap",
    ),
    "16UC1_optical_tilted_sqlite3": SceneCase(
        SceneSpec(
            name="replay_u16_optical_tilted",
            seed=102,
            n_candidates=(4, 6),
            n_objects=(3, 4),
            depth_encoding="16UC1",
            grasp_frame=OPTICAL_FRAME,
            camera_height=(0.8, 0.9),
            camera_tilt=(math.radians(10), math.radians(15)),
        ),
        "sqlite3",
    ),
}


@dataclass
class Replayed:
    """One scene replayed through gomp_replay, and everything read back."""

    spec: SceneSpec
    truth: SceneTruth
    storage: str
    in_bag: Path
    out_bag: Path
    proc: subprocess.CompletedProcess[str]
    requests: list[Any]  # the PoseArray messages, bag order
    lines: list[dict[str, Any]]  # parsed stdout JSON lines
    results: list[Any]  # PlanResult messages, bag order
    trajectories: list[Any]  # JointTrajectory messages on the driver topic, bag order
    out_topics: dict[str, str]  # topic -> type of OUT_BAG

    def successful(self) -> list[tuple[int, Any, Any]]:
        """(request number, PlanResult, published JointTrajectory) of every successful result."""
        ok = [(i, r) for i, r in enumerate(self.results) if r.success]
        assert len(ok) == len(self.trajectories)
        return [(i, r, t) for (i, r), t in zip(ok, self.trajectories, strict=True)]


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def replayed(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Replayed:
    case = CASES[request.param]
    truth = generate(case.spec)
    scene_dir = write_scene(truth, case.spec, tmp_path_factory.mktemp(case.spec.name), storage=case.storage)
    params = scene_dir / "params.yaml"
    _set_time_budget(params, TIME_BUDGET)
    out_bag = scene_dir / "out"
    proc = run_replay(scene_dir / "bag", out_bag, params)
    assert proc.returncode == 0, _describe(proc)
    requests = [m.msg for m in read_bag(scene_dir / "bag", topics=[TOPIC_GRASPS])]
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    out = list(read_bag(out_bag, typestore=make_typestore()))
    return Replayed(
        spec=case.spec,
        truth=truth,
        storage=case.storage,
        in_bag=scene_dir / "bag",
        out_bag=out_bag,
        proc=proc,
        requests=requests,
        lines=lines,
        results=[m.msg for m in out if m.topic == TOPIC_RESULT],
        trajectories=[m.msg for m in out if m.topic == TOPIC_TRAJECTORY],
        out_topics={name: t.msgtype for name, t in bag_info(out_bag).topics.items()},
    )


@pytest.fixture(scope="module")
def model() -> RobotModel:
    """Kinematics for the ground-truth check; every scene here uses the default TCP offset."""
    tcp = {case.spec.tcp_offset for case in CASES.values()}
    assert len(tcp) == 1
    return RobotModel(joint_names=UR_JOINTS, tcp_offset=tcp.pop())


def test_scene_is_the_intended_one(replayed: Replayed) -> None:
    """Preconditions: the bag really has the encoding, grasp frame, storage and camera tilt of its case."""
    info = bag_info(replayed.in_bag)
    assert info.storage == replayed.storage
    image = next(m.msg for m in read_bag(replayed.in_bag, topics=[TOPIC_DEPTH]))
    assert image.encoding == replayed.spec.depth_encoding
    assert [r.header.frame_id for r in replayed.requests] == [replayed.spec.grasp_frame] * len(replayed.requests)
    assert len(replayed.requests) == len(replayed.truth.requests) >= 1
    z = Rotation.from_quat(replayed.truth.camera_pose[3:]).as_matrix()[:, 2]
    tilt = math.degrees(math.acos(float(np.clip(-z[2], -1.0, 1.0))))
    lo, hi = (math.degrees(a) for a in replayed.spec.camera_tilt)
    assert lo - 1e-6 <= tilt <= hi + 1e-6


def test_stdout_has_one_json_line_per_request(replayed: Replayed) -> None:
    assert len(replayed.lines) == len(replayed.requests), _describe(replayed.proc)
    assert all(isinstance(line, dict) for line in replayed.lines)


def test_out_bag_is_mcap_with_the_result_and_driver_topics(replayed: Replayed) -> None:
    assert bag_info(replayed.out_bag).storage == "mcap"
    assert replayed.out_topics[TOPIC_RESULT] == "gomp_interfaces/msg/PlanResult"
    if replayed.trajectories:
        assert replayed.out_topics[TOPIC_TRAJECTORY] == "trajectory_msgs/msg/JointTrajectory"


def test_one_result_per_request_stamped_like_it(replayed: Replayed) -> None:
    assert len(replayed.results) == len(replayed.requests)
    for req, res in zip(replayed.requests, replayed.results, strict=True):
        assert _stamp_ns(res.header) == _stamp_ns(req.header)
        assert res.header.frame_id == BASE_FRAME


def test_one_trajectory_per_successful_result(replayed: Replayed) -> None:
    n_ok = sum(bool(r.success) for r in replayed.results)
    assert n_ok >= 1, [r.message for r in replayed.results]
    assert len(replayed.trajectories) == n_ok


def test_candidates_one_per_pose_in_request_order(replayed: Replayed) -> None:
    for req, res in zip(replayed.requests, replayed.results, strict=True):
        assert [c.index for c in res.candidates] == list(range(len(req.poses)))


def test_most_candidates_succeed(replayed: Replayed) -> None:
    """Generated grasps are valid and reachable: at least 75% of them must be planned."""
    statuses = [c.status for res in replayed.results for c in res.candidates]
    n_ok = statuses.count(STATUS_SUCCESS)
    failures = [(c.index, c.status, c.message) for res in replayed.results for c in res.candidates
                if c.status != STATUS_SUCCESS]
    assert n_ok >= 0.75 * len(statuses), failures


def test_chosen_candidate_is_the_fastest_successful(replayed: Replayed) -> None:
    for res in replayed.results:
        ok = [c for c in res.candidates if c.status == STATUS_SUCCESS]
        if not res.success:
            assert res.grasp_index == -1
            assert not ok
            continue
        assert 0 <= res.grasp_index < len(res.candidates)
        chosen = res.candidates[res.grasp_index]
        assert chosen.status == STATUS_SUCCESS
        fastest = min(c.duration for c in ok)
        assert chosen.duration == pytest.approx(fastest, abs=1e-9)
        assert res.duration == pytest.approx(chosen.duration, abs=1e-9)


def test_trajectory_is_controller_ready(replayed: Replayed) -> None:
    t_step = replayed.spec.t_step
    for _, res, traj in replayed.successful():
        assert list(traj.joint_names) == list(UR_JOINTS)
        assert _stamp_ns(traj.header) == 0
        times = np.array([_seconds(p.time_from_start) for p in traj.points])
        assert len(times) >= 2
        assert times[0] == 0.0
        assert np.all(np.diff(times) > 0)
        # verify() interpolates with one step for every segment: the control period
        assert times == pytest.approx(np.arange(len(times)) * t_step, abs=1e-9)
        for p in traj.points:
            assert len(p.positions) == len(p.velocities) == len(UR_JOINTS)
            assert np.all(np.isfinite(p.positions)) and np.all(np.isfinite(p.velocities))
        assert np.all(np.asarray(traj.points[-1].velocities) == 0.0)
        assert res.duration == pytest.approx(times[-1], abs=1e-9)


def test_result_carries_the_published_trajectory(replayed: Replayed) -> None:
    for _, res, traj in replayed.successful():
        assert list(res.trajectory.joint_names) == list(traj.joint_names)
        assert len(res.trajectory.points) == len(traj.points)
        for a, b in zip(res.trajectory.points, traj.points, strict=True):
            assert np.array_equal(a.positions, b.positions)
            assert np.array_equal(a.velocities, b.velocities)
            assert _seconds(a.time_from_start) == _seconds(b.time_from_start)


def test_trajectories_pass_the_ground_truth(replayed: Replayed, model: RobotModel) -> None:
    spec, truth = replayed.spec, replayed.truth
    for r, res, traj in replayed.successful():
        q = np.array([p.positions for p in traj.points], dtype=float)
        v = np.array([p.velocities for p in traj.points], dtype=float)
        candidate = truth.requests[r][res.grasp_index]
        report = verify(
            truth, candidate, q, v, spec.t_step, model,
            np.asarray(spec.velocity_limits), np.asarray(spec.acceleration_limits),
            spec.grasp_rotation_limit, spec.place_rotation_limit,
            gripper_half_width=spec.gripper_half_width, finger_length=FINGER_LENGTH,
        )
        assert report.ok, f"request {r}, grasp {res.grasp_index} (scene candidate {candidate}): {report.failures}"


def test_grasp_pose_is_where_the_trajectory_starts(replayed: Replayed, model: RobotModel) -> None:
    for r, res, traj in replayed.successful():
        tcp = model.fk(np.asarray(traj.points[0].positions, dtype=float))
        pose = _pose7(res.grasp_pose)
        assert np.linalg.norm(pose[:3] - tcp[:3, 3]) < 0.002
        rel = Rotation.from_quat(pose[3:]).inv() * Rotation.from_matrix(tcp[:3, :3])
        assert rel.magnitude() < math.radians(2.0)
        truth_pose = replayed.truth.candidates[replayed.truth.requests[r][res.grasp_index]].pose
        assert np.linalg.norm(pose[:3] - np.asarray(truth_pose[:3])) < 0.002
        chosen = res.candidates[res.grasp_index]
        assert abs(chosen.grasp_rotation) <= replayed.spec.grasp_rotation_limit + 1e-6


# ----------------------------------------------------------------------------------------------------
# Failure exits and requests without a depth image


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small written scene (bag, params.yaml) that is not replayed here; failure tests derive from it."""
    spec = SceneSpec(name="replay_small", seed=103, n_candidates=(4, 4), n_objects=(3, 3), second_request=False)
    root = write_scene(generate(spec), spec, tmp_path_factory.mktemp("small"))
    _set_time_budget(root / "params.yaml", TIME_BUDGET)
    return root


def _scene_messages(scene: Path) -> dict[str, Any]:
    """The first CameraInfo, Image and PoseArray of a scene bag."""
    found: dict[str, Any] = {}
    for m in read_bag(scene / "bag", topics=[TOPIC_CAMERA_INFO, TOPIC_DEPTH, TOPIC_GRASPS]):
        found.setdefault(m.topic, m.msg)
    return found


def _write_bag(path: Path, items: list[tuple[int, str, Any]]) -> Path:
    """A bag of (offset ms, topic, message) items, with bag time = 1.7e18 ns + offset."""
    with BagWriter(path) as bag:
        for offset, topic, msg in items:
            bag.write(topic, msg, 1_700_000_000 * 10**9 + offset * MS)
    return path


def test_missing_in_bag_fails_naming_it(small_scene: Path, tmp_path: Path) -> None:
    missing = tmp_path / "no_such_bag"
    proc = run_replay(missing, tmp_path / "out", small_scene / "params.yaml")
    assert proc.returncode != 0, _describe(proc)
    assert str(missing) in _one_line_reason(proc)


def test_bad_params_file_fails_naming_the_parameter(small_scene: Path, tmp_path: Path) -> None:
    doc = yaml.safe_load((small_scene / "params.yaml").read_text())
    doc["gomp_planner"]["ros__parameters"]["robot"]["velocity_limits"] = [3.0, 3.0, 3.0, 3.0, 3.0]
    params = tmp_path / "bad.yaml"
    params.write_text(yaml.safe_dump(doc, sort_keys=False))
    proc = run_replay(small_scene / "bag", tmp_path / "out", params)
    assert proc.returncode != 0, _describe(proc)
    assert "robot.velocity_limits" in _one_line_reason(proc)


def test_bag_without_grasp_candidates_fails_naming_the_topic(small_scene: Path, tmp_path: Path) -> None:
    msgs = _scene_messages(small_scene)
    in_bag = _write_bag(tmp_path / "info_only", [(0, TOPIC_CAMERA_INFO, msgs[TOPIC_CAMERA_INFO])])
    proc = run_replay(in_bag, tmp_path / "out", small_scene / "params.yaml")
    assert proc.returncode != 0, _describe(proc)
    assert TOPIC_GRASPS in _one_line_reason(proc)


@pytest.mark.parametrize("kind", ["bag", "empty_dir", "file"])
def test_existing_out_bag_is_refused_and_left_alone(small_scene: Path, tmp_path: Path, kind: str) -> None:
    out = tmp_path / "out"
    if kind == "bag":
        _write_bag(out, [(0, TOPIC_CAMERA_INFO, _scene_messages(small_scene)[TOPIC_CAMERA_INFO])])
    elif kind == "empty_dir":
        out.mkdir()
    else:
        out.write_text("keep me\n")
    before = sorted((p.name, p.read_bytes()) for p in out.iterdir()) if out.is_dir() else out.read_bytes()
    proc = run_replay(small_scene / "bag", out, small_scene / "params.yaml")
    assert proc.returncode != 0, _describe(proc)
    assert str(out) in _one_line_reason(proc)
    after = sorted((p.name, p.read_bytes()) for p in out.iterdir()) if out.is_dir() else out.read_bytes()
    assert after == before


def test_request_before_any_depth_image_fails_cleanly(small_scene: Path, tmp_path: Path) -> None:
    msgs = _scene_messages(small_scene)
    grasps = msgs[TOPIC_GRASPS]
    in_bag = _write_bag(tmp_path / "late_depth", [
        (0, TOPIC_CAMERA_INFO, msgs[TOPIC_CAMERA_INFO]),
        (100, TOPIC_GRASPS, grasps),
        (200, TOPIC_DEPTH, msgs[TOPIC_DEPTH]),
    ])
    out = tmp_path / "out"
    proc = run_replay(in_bag, out, small_scene / "params.yaml")
    assert proc.returncode == 0, _describe(proc)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 1
    got = list(read_bag(out))
    results = [m.msg for m in got if m.topic == TOPIC_RESULT]
    assert len(results) == 1
    res = results[0]
    assert not res.success
    assert "depth image" in res.message.lower()
    assert res.grasp_index == -1
    assert _stamp_ns(res.header) == _stamp_ns(grasps.header)
    assert [c.index for c in res.candidates] == list(range(len(grasps.poses)))
    assert all(c.status != STATUS_SUCCESS for c in res.candidates)
    assert not [m for m in got if m.topic == TOPIC_TRAJECTORY]


def test_each_request_uses_the_depth_image_recorded_before_it(small_scene: Path, tmp_path: Path) -> None:
    """A request before the image fails; the same request after it succeeds (one trajectory, its own)."""
    msgs = _scene_messages(small_scene)
    grasps = msgs[TOPIC_GRASPS]
    types = make_typestore().types
    stamp = types["builtin_interfaces/msg/Time"](sec=grasps.header.stamp.sec + 1, nanosec=grasps.header.stamp.nanosec)
    later = types["geometry_msgs/msg/PoseArray"](
        header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=grasps.header.frame_id), poses=grasps.poses
    )
    in_bag = _write_bag(tmp_path / "two_requests", [
        (0, TOPIC_CAMERA_INFO, msgs[TOPIC_CAMERA_INFO]),
        (100, TOPIC_GRASPS, grasps),
        (200, TOPIC_DEPTH, msgs[TOPIC_DEPTH]),
        (300, TOPIC_GRASPS, later),
    ])
    out = tmp_path / "out"
    proc = run_replay(in_bag, out, small_scene / "params.yaml")
    assert proc.returncode == 0, _describe(proc)
    assert len([line for line in proc.stdout.splitlines() if line.strip()]) == 2
    got = list(read_bag(out))
    results = [m.msg for m in got if m.topic == TOPIC_RESULT]
    assert [_stamp_ns(r.header) for r in results] == [_stamp_ns(grasps.header), _stamp_ns(later.header)]
    assert [bool(r.success) for r in results] == [False, True], [r.message for r in results]
    trajectories = [m.msg for m in got if m.topic == TOPIC_TRAJECTORY]
    assert len(trajectories) == 1
    assert len(trajectories[0].points) == len(results[1].trajectory.points)


# ----------------------------------------------------------------------------------------------------
# The robot from a description file (robot.description_source: file)


def _with_description(params: Path, out: Path, source: str, file: str) -> Path:
    doc = yaml.safe_load(params.read_text())
    robot = doc["gomp_planner"]["ros__parameters"]["robot"]
    robot["description_source"], robot["description_file"] = source, file
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def test_a_calibrated_arm_from_its_file_is_planned_with_its_own_chain(small_scene: Path, tmp_path: Path) -> None:
    """A UR5 calibrated as ur_calibration writes it: every trajectory valid by the ground truth with that
    arm's meshes and kinematics, its TCP at the grasp within 0.5 mm and 0.1 degrees; the nominal UR5's
    constants would put it millimetres off."""
    from gomp_ros.core.description import from_file
    from gomp_ros.scenegen import load_scene
    from gomp_ros.scenegen.arms import write_calibrated_ur5

    urdf = write_calibrated_ur5(tmp_path / "calibrated_ur5.urdf", seed=3)
    params = _with_description(small_scene / "params.yaml", tmp_path / "params.yaml", "file", str(urdf))
    proc = run_replay(small_scene / "bag", tmp_path / "out", params)
    assert proc.returncode == 0, _describe(proc)
    truth = load_scene(small_scene / "scene.json")
    out = list(read_bag(tmp_path / "out", typestore=make_typestore()))
    results = [m.msg for m in out if m.topic == TOPIC_RESULT]
    assert results and all(r.success for r in results), [r.message for r in results]
    doc = yaml.safe_load(params.read_text())["gomp_planner"]["ros__parameters"]
    tcp_offset = doc["robot"]["tcp_offset"]
    arm = RobotModel(tcp_offset=tcp_offset, description=from_file(urdf))
    nominal = RobotModel(tcp_offset=tcp_offset)
    spec = SceneSpec()
    for r, res in enumerate(results):
        q = np.array([p.positions for p in res.trajectory.points], dtype=float)
        v = np.array([p.velocities for p in res.trajectory.points], dtype=float)
        candidate = truth.requests[r][res.grasp_index]
        report = verify(truth, candidate, q, v, spec.t_step, arm, np.asarray(doc["robot"]["velocity_limits"]),
                        np.asarray(doc["robot"]["acceleration_limits"]), spec.grasp_rotation_limit,
                        spec.place_rotation_limit, finger_length=FINGER_LENGTH)
        assert report.ok, report.failures
        grasp = truth.candidates[candidate].matrix()
        tcp = arm.fk(q[0])
        assert np.linalg.norm(tcp[:3, 3] - grasp[:3, 3]) < 5e-4
        assert math.degrees(math.acos(min(1.0, float(tcp[:3, 0] @ grasp[:3, 0])))) < 0.1
        assert np.linalg.norm(nominal.fk(q[0])[:3, 3] - grasp[:3, 3]) > 1e-3


@pytest.mark.parametrize("source, file, why", [
    ("file", "/no/such/robot.urdf", "/no/such/robot.urdf"),
    ("file", "", "robot.description_file is empty"),
    ("topic", "", "robot.description_source is 'topic'"),
])
def test_a_description_that_cannot_be_used_fails_naming_it(small_scene: Path, tmp_path: Path, source: str,
                                                           file: str, why: str) -> None:
    params = _with_description(small_scene / "params.yaml", tmp_path / "params.yaml", source, file)
    proc = run_replay(small_scene / "bag", tmp_path / "out", params)
    assert proc.returncode == 2, _describe(proc)
    assert why in _one_line_reason(proc)
    assert not (tmp_path / "out").exists()


def test_a_description_that_is_no_ur_arm_fails_saying_what_is_wrong(small_scene: Path, tmp_path: Path) -> None:
    from gomp_ros.core.description import bundled

    urdf = tmp_path / "bent.urdf"
    urdf.write_text(bundled().xml.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>',
                                          '<origin rpy="0.3 0.0 0.0" xyz="0.0 -0.1197 0.425"/>'))
    params = _with_description(small_scene / "params.yaml", tmp_path / "params.yaml", "file", str(urdf))
    proc = run_replay(small_scene / "bag", tmp_path / "out", params)
    assert proc.returncode == 2, _describe(proc)
    assert "not a UR arm's chain" in _one_line_reason(proc)


def test_an_image_whose_camera_info_comes_after_it_is_mapped_before_the_request(
        small_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A driver's CameraInfo may be recorded just after its Image: the image is mapped once the info is there (as
    it is when the info comes first), not by the request that follows (in process, the real pool)."""
    from gomp_ros.core.config import PlannerConfig
    from gomp_ros.core.heightmap import MapCache
    from gomp_ros.core.params import load_params_file
    from gomp_ros.tools import replay as replay_tool

    builds: list[bool] = []  # per MapCache.build: whether it found the map already built

    class Spy(MapCache):
        def build(self, depth, k, cam_pose):
            hits = self.hits
            hm = super().build(depth, k, cam_pose)
            builds.append(self.hits > hits)
            return hm

    monkeypatch.setattr(replay_tool, "MapCache", Spy)
    msgs = _scene_messages(small_scene)
    in_bag = _write_bag(tmp_path / "late_info", [
        (0, TOPIC_DEPTH, msgs[TOPIC_DEPTH]),
        (100, TOPIC_CAMERA_INFO, msgs[TOPIC_CAMERA_INFO]),
        (200, TOPIC_GRASPS, msgs[TOPIC_GRASPS]),
    ])
    cfg = PlannerConfig.from_params(load_params_file(small_scene / "params.yaml"))
    replay_tool.prepare(cfg.description, tuple(cfg.joint_names), cfg.tf_prefix, cfg.tcp_offset)
    out = io.StringIO()
    assert replay_tool.replay(in_bag, tmp_path / "out", cfg, out=out) == 1
    assert builds == [False, True]  # (built as the info came, found by the request)
    assert json.loads(out.getvalue().splitlines()[0])["success"], out.getvalue()

