"""The node's Fast DDS participant profile (gomp_ros.ros.transport): when the node sets it and when it leaves
the user's configuration alone; what it says of the receive buffer. The profile's effect on delivery is
tested live in ``test_node_qos.py``."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gomp_ros.ros.transport import ENOUGH, PROFILE, RECEIVE_BUFFER, configure, granted_buffer

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_is_udp_only_with_large_receive_buffers_for_every_participant() -> None:
    root = ET.fromstring(PROFILE)
    udp = root.find("p:transport_descriptors/p:transport_descriptor", NS)
    assert udp.find("p:type", NS).text == "UDPv4"
    assert int(udp.find("p:receiveBufferSize", NS).text) == RECEIVE_BUFFER
    part = root.find("p:participant", NS)
    assert part.get("is_default_profile") == "true"
    rtps = part.find("p:rtps", NS)
    assert rtps.find("p:useBuiltinTransports", NS).text == "false"  # no shared memory of its own
    used = [t.text for t in rtps.findall("p:userTransports/p:transport_id", NS)]
    assert used == [udp.find("p:transport_id", NS).text]
    # its endpoints announce UDPv4 locators only: writers of other processes send to it over UDP (in LOCALHOST
    # discovery rmw_fastrtps adds a shared-memory transport of its own, which this keeps from being announced)
    loc = rtps.findall("p:defaultUnicastLocatorList/p:locator", NS)
    assert len(loc) == 1 and loc[0].find("p:udpv4/p:address", NS).text == "0.0.0.0"


def test_configure_points_fast_dds_to_the_profile(tmp_path: Path) -> None:
    env: dict[str, str] = {}
    part = configure(env, cwd=tmp_path, directory=tmp_path)
    assert part.profile is not None and env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(part.profile)}
    assert part.profile.parent == tmp_path and part.profile.read_text() == PROFILE
    assert "UDP only" in part.reason
    again = configure({}, cwd=tmp_path, directory=tmp_path)  # the same file, not another
    assert again.profile == part.profile and sorted(p.name for p in tmp_path.iterdir()) == [part.profile.name]


@pytest.mark.parametrize("variable", ["FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                                      "FASTDDS_BUILTIN_TRANSPORTS"])
def test_a_users_fast_dds_configuration_is_left_alone(tmp_path: Path, variable: str) -> None:
    env = {variable: "/etc/mine.xml"}
    part = configure(env, cwd=tmp_path, directory=tmp_path)
    assert part.profile is None and variable in part.reason and env == {variable: "/etc/mine.xml"}
    assert list(tmp_path.iterdir()) == []


def test_another_middleware_or_a_profile_in_the_working_directory_is_left_alone(tmp_path: Path) -> None:
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert configure(env, cwd=tmp_path, directory=tmp_path).profile is None and "FASTRTPS" not in str(env)
    assert configure({"RMW_IMPLEMENTATION": "rmw_fastrtps_dynamic_cpp"}, cwd=tmp_path,
                     directory=tmp_path).profile is not None
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<profiles/>")
    env = {}
    assert configure(env, cwd=tmp_path, directory=tmp_path / "none").profile is None and env == {}


def test_the_granted_buffer_follows_rmem_max_and_a_small_one_is_named(tmp_path: Path) -> None:
    rmem = tmp_path / "rmem_max"
    rmem.write_text("4194304\n")
    assert granted_buffer(RECEIVE_BUFFER, rmem) == 2 * 4194304  # (Linux doubles what it grants)
    rmem.write_text("212992\n")  # a stock Ubuntu host
    assert granted_buffer(RECEIVE_BUFFER, rmem) == 2 * 212992 < ENOUGH
    assert granted_buffer(RECEIVE_BUFFER, tmp_path / "missing") is None
