"""ROS 2 bag I/O without ROS (gomp_ros.bags.bagio): scene bags, the gomp_interfaces typestore, writer and errors."""

from __future__ import annotations

import dataclasses
import math
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from gomp_ros.bags.bagio import (
    GOMP_MSG_TYPES,
    BagError,
    BagMessage,
    BagWriter,
    bag_info,
    find_msg_dir,
    make_typestore,
    read_bag,
)
from gomp_ros.core.params import load_params_file
from gomp_ros.scenegen import (
    OPTICAL_FRAME,
    TOPIC_CAMERA_INFO,
    TOPIC_DEPTH,
    TOPIC_GRASPS,
    TOPIC_JOINT_STATES,
    UR_JOINTS,
    SceneSpec,
    SceneTruth,
    decode_depth,
    generate,
    render_scene_depth,
    scene_suite,
    write_scene,
    write_scene_bag,
)
from gomp_ros.scenegen.rosout import DEFAULT_START_NS

SPECS = {spec.name: spec for spec in scene_suite()}
MS = 10**6
STORAGES = ["mcap", "sqlite3"]

# The documented scene bag layout: (offset from the start, topic), in bag order.
SCENE_LAYOUT = [
    (0, TOPIC_CAMERA_INFO),
    (1 * MS, TOPIC_DEPTH),
    (50 * MS, TOPIC_JOINT_STATES),
    (150 * MS, TOPIC_JOINT_STATES),
    (200 * MS, TOPIC_GRASPS),
    (250 * MS, TOPIC_JOINT_STATES),
    (350 * MS, TOPIC_JOINT_STATES),
    (400 * MS, TOPIC_GRASPS),
    (450 * MS, TOPIC_JOINT_STATES),
    (550 * MS, TOPIC_JOINT_STATES),
]
TYPES = {
    TOPIC_CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    TOPIC_DEPTH: "sensor_msgs/msg/Image",
    TOPIC_JOINT_STATES: "sensor_msgs/msg/JointState",
    TOPIC_GRASPS: "geometry_msgs/msg/PoseArray",
}


# ----------------------------------------------------------------------------------------------------
# Helpers


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _pose_matrix(pose: Any) -> np.ndarray:
    """geometry_msgs/Pose -> 4x4 (scipy)."""
    q = pose.orientation
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    t[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return t


def _tuple_matrix(pose: tuple[float, ...] | list[float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(pose[3:]).as_matrix()
    t[:3, 3] = pose[:3]
    return t


def _assert_msg_equal(got: Any, want: Any, where: str = "msg") -> None:
    """Field-by-field equality of rosbags messages (nested messages, lists, numpy arrays with their dtype)."""
    if dataclasses.is_dataclass(want):
        assert type(got).__name__ == type(want).__name__, where
        for f in dataclasses.fields(want):
            if not f.name.startswith("__"):
                _assert_msg_equal(getattr(got, f.name), getattr(want, f.name), f"{where}.{f.name}")
    elif isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray), where
        assert got.dtype == want.dtype and got.shape == want.shape, where
        np.testing.assert_array_equal(got, want, err_msg=where)
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_msg_equal(g, w, f"{where}[{i}]")
    else:
        assert type(got) is type(want) and got == want, f"{where}: {got!r} != {want!r}"


def _plan_result(store: Any) -> Any:
    """A PlanResult with two CandidateResults and a 3-point trajectory without accelerations/effort."""
    t = store.types
    cand = t["gomp_interfaces/msg/CandidateResult"]

    def pose(x: float, y: float, z: float, q: tuple[float, float, float, float]) -> Any:
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    points = [
        t["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array([0.1 * k, -1.57, 1.57 - 0.01 * k, -1.57, -1.57, 0.003 * k]),
            velocities=np.full(6, 0.25 * k),
            accelerations=np.zeros(0, dtype=np.float64),
            effort=np.empty(0, dtype=np.float64),
            time_from_start=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=8_000_000 * k),
        )
        for k in range(3)
    ]
    trajectory = t["trajectory_msgs/msg/JointTrajectory"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        joint_names=list(UR_JOINTS),
        points=points,
    )
    candidates = [
        cand(
            index=0,
            status=cand.STATUS_SUCCESS,
            duration=0.616,
            planning_time=0.125,
            grasp_rotation=0.3,
            place_rotation=-1.25,
            baseline_duration=1.875,
            lower_bound=0.5,
            message="",
            approach_duration=0.784,
        ),
        cand(
            index=1,
            status=cand.STATUS_GOAL_IK_FAILED,
            duration=0.0,
            planning_time=0.0625,
            grasp_rotation=0.0,
            place_rotation=0.0,
            baseline_duration=0.0,
            lower_bound=0.0,
            message="no IK solution at the place pose",
            approach_duration=0.0,
        ),
    ]
    return t["gomp_interfaces/msg/PlanResult"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=200_000_000), frame_id="base_link"
        ),
        success=True,
        message="",
        grasp_index=0,
        grasp_pose=pose(0.5, -0.15, 0.07, (1.0, 0.0, 0.0, 0.0)),
        place_pose=pose(0.1, 0.55, 0.3, (0.0, 1.0, 0.0, 0.0)),
        duration=0.616,
        planning_time=0.25,
        executed=False,
        trajectory=trajectory,
        candidates=candidates,
        approach=trajectory,
        approach_duration=0.016,
    )


def _write_scene(tmp_path: Path, name: str, storage: str) -> tuple[SceneSpec, SceneTruth, Path]:
    spec = SPECS[name]
    truth = generate(spec)
    bag = write_scene_bag(truth, spec, tmp_path / f"{name}_{storage}", storage=storage)  # type: ignore[arg-type]
    return spec, truth, bag


def _joint_state(store: Any, position: float) -> Any:
    t = store.types
    return t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id=""),
        name=list(UR_JOINTS),
        position=np.full(6, position),
        velocity=np.zeros(6),
        effort=np.zeros(0),
    )


# ----------------------------------------------------------------------------------------------------
# Scene bags


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize(
    "name", ["basic", "crowded_mm_camera_frame"], ids=["32FC1_base", "16UC1_camera"]
)
def test_scene_bag_round_trip(tmp_path: Path, name: str, storage: str) -> None:
    spec, truth, bag = _write_scene(tmp_path, name, storage)
    messages = list(read_bag(bag))
    assert all(isinstance(m, BagMessage) for m in messages)
    # Topics, types, order and bag timestamps.
    assert [(m.timestamp_ns - DEFAULT_START_NS, m.topic) for m in messages] == SCENE_LAYOUT
    assert all(m.msgtype == TYPES[m.topic] for m in messages)
    assert all(m.raw[:4] == b"\x00\x01\x00\x00" for m in messages)  # little-endian CDR

    info, image = messages[0].msg, messages[1].msg
    intr = truth.intrinsics
    assert _stamp_ns(info.header.stamp) == _stamp_ns(image.header.stamp) == DEFAULT_START_NS
    assert info.header.frame_id == image.header.frame_id == OPTICAL_FRAME
    assert (info.width, info.height) == (image.width, image.height) == (intr.width, intr.height)
    np.testing.assert_array_equal(info.k, [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(info.p, [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(info.r, np.eye(3).reshape(9))
    assert info.distortion_model == "plumb_bob" and not np.any(info.d)

    # The image holds the rendered depth: float32 metres, or millimetres rounded to the nearest.
    assert image.encoding == spec.depth_encoding and image.is_bigendian == 0
    bpp = 4 if spec.depth_encoding == "32FC1" else 2
    assert image.step == intr.width * bpp and len(image.data) == image.step * intr.height
    got = decode_depth(image.data, image.encoding, image.width, image.height, image.step, image.is_bigendian)
    rendered = render_scene_depth(truth, spec)
    if spec.depth_encoding == "32FC1":
        want = rendered.astype(np.float32).astype(float)
    else:
        with np.errstate(invalid="ignore"):
            want = np.where(np.rint(rendered * 1000.0) > 0, np.rint(rendered * 1000.0) / 1000.0, np.nan)
    assert np.isnan(want).sum() > 0  # the spec drops pixels
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, equal_nan=True)

    # Joint states: header stamp = bag time, the recorded joint positions.
    states = [m for m in messages if m.topic == TOPIC_JOINT_STATES]
    for m in states:
        assert _stamp_ns(m.msg.header.stamp) == m.timestamp_ns
        assert list(m.msg.name) == list(UR_JOINTS)
        np.testing.assert_array_equal(m.msg.position, truth.joint_positions)

    # Grasp requests: one PoseArray per request, in spec.grasp_frame, the requested candidates in order.
    grasps = [m for m in messages if m.topic == TOPIC_GRASPS]
    assert len(grasps) == len(truth.requests) == 2
    camera = _tuple_matrix(truth.camera_pose)
    to_frame = np.linalg.inv(camera) if spec.grasp_frame == OPTICAL_FRAME else np.eye(4)
    for m, request in zip(grasps, truth.requests, strict=True):
        assert _stamp_ns(m.msg.header.stamp) == m.timestamp_ns
        assert m.msg.header.frame_id == spec.grasp_frame
        assert len(m.msg.poses) == len(request)
        for pose, i in zip(m.msg.poses, request, strict=True):
            want_m = to_frame @ _tuple_matrix(truth.candidates[i].pose)
            np.testing.assert_allclose(_pose_matrix(pose), want_m, atol=1e-9)


def test_bag_info_and_topic_filter(tmp_path: Path) -> None:
    _, truth, bag = _write_scene(tmp_path, "basic", "mcap")
    info = bag_info(bag)
    assert info.path == bag and info.storage == "mcap"
    assert {k: (v.msgtype, v.count) for k, v in info.topics.items()} == {
        TOPIC_CAMERA_INFO: (TYPES[TOPIC_CAMERA_INFO], 1),
        TOPIC_DEPTH: (TYPES[TOPIC_DEPTH], 1),
        TOPIC_JOINT_STATES: (TYPES[TOPIC_JOINT_STATES], 6),
        TOPIC_GRASPS: (TYPES[TOPIC_GRASPS], 2),
    }
    assert info.message_count == len(SCENE_LAYOUT) == 10
    assert info.start_ns == DEFAULT_START_NS
    assert info.end_ns == DEFAULT_START_NS + 550 * MS

    only = list(read_bag(bag, topics=[TOPIC_GRASPS]))
    assert [m.topic for m in only] == [TOPIC_GRASPS, TOPIC_GRASPS]
    assert [len(m.msg.poses) for m in only] == [len(r) for r in truth.requests]
    assert list(read_bag(bag, topics=["/no_such_topic"])) == []

    sqlite_bag = write_scene_bag(truth, SPECS["basic"], tmp_path / "sqlite", storage="sqlite3")
    sqlite_info = bag_info(sqlite_bag)
    assert sqlite_info.storage == "sqlite3"
    assert sqlite_info.topics == info.topics
    assert (sqlite_info.start_ns, sqlite_info.end_ns) == (info.start_ns, info.end_ns)


def test_camera_frame_bag_poses_match_params_file(tmp_path: Path) -> None:
    """What the planner sees: camera-frame grasps and params.yaml's camera pose give the base-frame grasps."""
    spec = SPECS["tilted_camera_frame"]
    truth = generate(spec)
    scene = write_scene(truth, spec, tmp_path / "scene")
    camera = _tuple_matrix(load_params_file(scene / "params.yaml")["camera.pose_in_base"])
    grasps = list(read_bag(scene / "bag", topics=[TOPIC_GRASPS]))
    assert grasps[0].msg.header.frame_id == OPTICAL_FRAME
    for pose, cand in zip(grasps[0].msg.poses, truth.candidates, strict=True):
        base = camera @ _pose_matrix(pose)
        np.testing.assert_allclose(base, _tuple_matrix(cand.pose), atol=1e-9)
        np.testing.assert_allclose(base[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)


# ----------------------------------------------------------------------------------------------------
# Typestore


def test_msg_dir_is_found() -> None:
    msg_dir = find_msg_dir()
    assert GOMP_MSG_TYPES == ("CandidateResult", "PlanResult")
    store = make_typestore()
    for name in GOMP_MSG_TYPES:
        text = (msg_dir / f"{name}.msg").read_text()
        # Field names of the .msg (not constants, not comments) are the typestore's, in order.
        fields = []
        for line in text.splitlines():
            words = line.split("#", 1)[0].split()
            if len(words) == 2 and "=" not in line.split("#", 1)[0]:
                fields.append(words[1])
        assert [f[0] for f in store.fielddefs[f"gomp_interfaces/msg/{name}"][1]] == fields
    assert make_typestore() is store  # cached


def test_typestore_round_trips_plan_result() -> None:
    store = make_typestore()
    cand = store.types["gomp_interfaces/msg/CandidateResult"]
    assert (cand.STATUS_SUCCESS, cand.STATUS_PRUNED, cand.STATUS_WORKER_FAILED) == (0, 5, 9)
    msg = _plan_result(store)
    raw = store.serialize_cdr(msg, "gomp_interfaces/msg/PlanResult")
    assert bytes(raw[:4]) == b"\x00\x01\x00\x00"
    back = store.deserialize_cdr(raw, "gomp_interfaces/msg/PlanResult")
    _assert_msg_equal(back, msg)
    # Spot checks, should the generic comparison miss something.
    assert [c.message for c in back.candidates] == ["", "no IK solution at the place pose"]
    assert back.candidates[1].status == cand.STATUS_GOAL_IK_FAILED
    assert [p.accelerations.size for p in back.trajectory.points] == [0, 0, 0]
    assert back.trajectory.points[2].time_from_start.nanosec == 16_000_000
    np.testing.assert_array_equal(back.trajectory.points[1].velocities, np.full(6, 0.25))
    assert back.header.frame_id == "base_link" and back.grasp_pose.orientation.x == 1.0
    # A changed field shows: the comparison is not vacuous.
    other = store.deserialize_cdr(raw, "gomp_interfaces/msg/PlanResult")
    other.candidates[0].lower_bound = 0.75
    with pytest.raises(AssertionError):
        _assert_msg_equal(other, msg)


@pytest.mark.parametrize("storage", STORAGES)
def test_plan_result_bag_round_trip(tmp_path: Path, storage: str) -> None:
    store = make_typestore()
    msg = _plan_result(store)
    path = tmp_path / "results"
    with BagWriter(path, storage=storage) as bag:  # type: ignore[arg-type]
        bag.write("/gomp_planner/result", msg, 1_000)  # topic added from the message type
        bag.write("/gomp_planner/result", msg, 2_000)
        assert bag.counts == {"/gomp_planner/result": 2}
    messages = list(read_bag(path))
    assert [(m.topic, m.msgtype, m.timestamp_ns) for m in messages] == [
        ("/gomp_planner/result", "gomp_interfaces/msg/PlanResult", 1_000),
        ("/gomp_planner/result", "gomp_interfaces/msg/PlanResult", 2_000),
    ]
    for m in messages:
        _assert_msg_equal(m.msg, msg)
        assert m.raw == bytes(store.serialize_cdr(msg, "gomp_interfaces/msg/PlanResult"))
    assert bag_info(path).storage == storage


def test_raw_cdr_round_trip(tmp_path: Path) -> None:
    store = make_typestore()
    msgs = [_joint_state(store, 0.1 * k) for k in range(3)]
    raws = [bytes(store.serialize_cdr(m, "sensor_msgs/msg/JointState")) for m in msgs]
    path = tmp_path / "raw"
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")  # again: no-op
        bag.write("/joint_states", raws[0], 10)
        bag.write("/joint_states", bytearray(raws[1]), 20)
        bag.write("/joint_states", memoryview(raws[2]), 30)
    back = list(read_bag(path))
    assert [m.raw for m in back] == raws
    assert [m.timestamp_ns for m in back] == [10, 20, 30]
    for got, want in zip(back, msgs, strict=True):
        _assert_msg_equal(got.msg, want)


@pytest.mark.parametrize("storage", STORAGES)
def test_unknown_types_come_from_the_bag(tmp_path: Path, storage: str) -> None:
    """A type the default typestore lacks is read with the definition the bag carries."""
    custom = get_typestore(Stores.ROS2_JAZZY)
    custom.register(get_types_from_msg("float64 value\nstring label\nint32[] counts", "test_pkg/msg/Sample"))
    sample = custom.types["test_pkg/msg/Sample"](value=2.5, label="hello", counts=np.array([3, 1, 4], np.int32))
    path = tmp_path / "custom"
    with BagWriter(path, storage=storage, typestore=custom) as bag:  # type: ignore[arg-type]
        bag.write("/sample", sample, 5)
    assert "test_pkg/msg/Sample" not in make_typestore().fielddefs
    [m] = list(read_bag(path))
    assert m.msgtype == "test_pkg/msg/Sample"
    assert (m.msg.value, m.msg.label) == (2.5, "hello")
    np.testing.assert_array_equal(m.msg.counts, [3, 1, 4])
    assert "test_pkg/msg/Sample" not in make_typestore().fielddefs  # the shared store stays untouched


# ----------------------------------------------------------------------------------------------------
# Writer


def test_writer_refuses_an_existing_path_unless_overwrite(tmp_path: Path) -> None:
    store = make_typestore()
    path = tmp_path / "bag"
    with BagWriter(path) as bag:
        bag.write("/joint_states", _joint_state(store, 1.0), 1)
    writer = BagWriter(path)
    with pytest.raises(BagError, match=re.escape(str(path))):
        writer.open()
    assert [m.msg.position[0] for m in read_bag(path)] == [1.0]  # left alone
    with BagWriter(path, overwrite=True, storage="sqlite3") as bag:
        bag.write("/joint_states", _joint_state(store, 2.0), 1)
        bag.write("/joint_states", _joint_state(store, 3.0), 2)
    assert [m.msg.position[0] for m in read_bag(path)] == [2.0, 3.0]
    assert bag_info(path).storage == "sqlite3"
    # overwrite only replaces a bag directory.
    not_a_bag = tmp_path / "data"
    (not_a_bag / "sub").mkdir(parents=True)
    (not_a_bag / "metadata.yaml").write_text("x: 1\n")
    with pytest.raises(BagError, match="not a bag directory"):
        BagWriter(not_a_bag, overwrite=True).open()
    assert (not_a_bag / "sub").is_dir()
    a_file = tmp_path / "file.txt"
    a_file.write_text("keep me")
    with pytest.raises(BagError, match="file.txt"):
        BagWriter(a_file, overwrite=True).open()
    assert a_file.read_text() == "keep me"
    # Nothing is created before open.
    BagWriter(tmp_path / "later")
    assert not (tmp_path / "later").exists()


def test_writer_refusals(tmp_path: Path) -> None:
    store = make_typestore()
    with pytest.raises(BagError, match="storage"):
        BagWriter(tmp_path / "x", storage="rosbag1")  # type: ignore[arg-type]
    writer = BagWriter(tmp_path / "bag")
    with pytest.raises(BagError, match="not open"):
        writer.write("/joint_states", _joint_state(store, 0.0), 1)
    with pytest.raises(BagError, match="not open"):
        writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    with writer as bag:
        with pytest.raises(BagError, match="already open"):
            bag.open()
        with pytest.raises(BagError, match="not in the typestore"):
            bag.add_topic("/x", "nonexistent_msgs/msg/Thing")
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        with pytest.raises(BagError, match="already has type"):
            bag.add_topic("/joint_states", "geometry_msgs/msg/PoseArray")
        pose_array = store.types["geometry_msgs/msg/PoseArray"](
            header=store.types["std_msgs/msg/Header"](
                stamp=store.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
            ),
            poses=[],
        )
        with pytest.raises(BagError, match="has type sensor_msgs/msg/JointState"):
            bag.write("/joint_states", pose_array, 1)
        with pytest.raises(BagError, match="add_topic"):
            bag.write("/undeclared", b"\x00\x01\x00\x00", 1)
        for bad in (-1, True, 1.5):
            with pytest.raises(BagError, match="timestamp_ns"):
                bag.write("/joint_states", _joint_state(store, 0.0), bad)  # type: ignore[arg-type]
        bag.write("/joint_states", _joint_state(store, 0.0), 7)
        assert bag.counts == {"/joint_states": 1}
    writer.close()  # a second close does nothing
    assert bag_info(tmp_path / "bag").message_count == 1


def test_writer_finalizes_on_error(tmp_path: Path) -> None:
    store = make_typestore()
    path = tmp_path / "bag"
    with pytest.raises(RuntimeError, match="boom"), BagWriter(path) as bag:
        bag.write("/joint_states", _joint_state(store, 0.5), 1)
        bag.write("/joint_states", _joint_state(store, 0.6), 2)
        raise RuntimeError("boom")
    assert (path / "metadata.yaml").is_file()
    assert bag_info(path).message_count == 2
    assert [m.msg.position[0] for m in read_bag(path)] == [0.5, 0.6]


# ----------------------------------------------------------------------------------------------------
# Reading errors: always BagError naming the path


def _storage_file(bag: Path) -> Path:
    [path] = [p for p in bag.iterdir() if p.name != "metadata.yaml"]
    return path


def test_read_bag_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_bag"
    with pytest.raises(BagError, match=re.escape(str(missing))):
        read_bag(missing)  # raises on the call, not on the first next()
    with pytest.raises(BagError, match="does not exist"):
        bag_info(missing)


def test_read_bag_garbage_files(tmp_path: Path) -> None:
    no_metadata = tmp_path / "not_a_bag"
    no_metadata.mkdir()
    (no_metadata / "data.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagError, match=re.escape(str(no_metadata))):
        read_bag(no_metadata)
    with pytest.raises(BagError, match="metadata.yaml"):
        bag_info(no_metadata)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file\n" * 40)
    with pytest.raises(BagError, match=re.escape(str(garbage))):
        list(read_bag(garbage))
    with pytest.raises(BagError, match=re.escape(str(garbage))):
        bag_info(garbage)


@pytest.mark.parametrize("storage", STORAGES)
def test_read_bag_corrupt_storage(tmp_path: Path, storage: str) -> None:
    _, _, bag = _write_scene(tmp_path, "basic", storage)
    storage_file = _storage_file(bag)
    storage_file.write_bytes(b"\x00garbage" * 512)
    with pytest.raises(BagError, match=re.escape(str(bag))) as err:
        list(read_bag(bag))
    assert "\n" not in str(err.value)


def test_read_bag_truncated_mcap(tmp_path: Path) -> None:
    _, _, bag = _write_scene(tmp_path, "basic", "mcap")
    storage_file = _storage_file(bag)
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=re.escape(str(bag))):
        list(read_bag(bag))


def test_read_bag_corrupt_message_record(tmp_path: Path) -> None:
    """A bag that opens (intact summary) but whose message record is broken fails while iterating."""
    _, _, bag = _write_scene(tmp_path, "basic", "mcap")
    last = list(read_bag(bag))[-1].raw
    storage_file = _storage_file(bag)
    data = bytearray(storage_file.read_bytes())
    assert data.count(last) == 1
    # MCAP message record: opcode 0x05, u64 record length, u16 channel, u32 sequence, 2 x u64 times, data.
    record = data.find(last) - (2 + 4 + 8 + 8) - 8 - 1
    assert data[record] == 0x05
    data[record + 1 : record + 9] = struct.pack("<Q", 2**40)
    storage_file.write_bytes(bytes(data))
    stream = read_bag(bag)  # opens fine
    with pytest.raises(BagError, match="corrupt bag " + re.escape(repr(str(bag)))):
        list(stream)


def test_undecodable_message_raises_bag_error(tmp_path: Path) -> None:
    store = make_typestore()
    path = tmp_path / "bad"
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.write("/joint_states", _joint_state(store, 0.0), 1)
        bag.write("/joint_states", b"\x00\x01\x00\x00\x07", 2)  # a header, then one byte
    stream = read_bag(path)
    first = next(stream)
    assert first.timestamp_ns == 1 and math.isclose(first.msg.position[0], 0.0)
    with pytest.raises(BagError, match="cannot deserialize sensor_msgs/msg/JointState") as err:
        next(stream)
    assert str(path) in str(err.value)
