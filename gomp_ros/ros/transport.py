"""The node's own DDS participant: a Fast DDS profile under which large depth images arrive whole.

Measured on this stack (README "Large images and QoS"): with Fast DDS's default transports a 640x480
``32FC1`` image (1.2 MB) from another process on the same machine reaches a best-effort subscriber 20-35 %
of the time, with nothing else running. The loss is on the writer's side: a sample sent over shared memory
is cut into pieces allocated from the *writer's* segment (512 KB by default), which it reuses before a
reader has taken them. A larger segment on the reader's side changes nothing (measured: 6 of 450 frames),
and UDP with the default socket buffer (208 KB) loses as much. What the reader can choose is to be reached
over UDP only -- its endpoints announce UDPv4 locators, so every writer sends to it over the loopback or
the network -- into a receive buffer that holds a few frames: 450 of 450 frames at 640x480 and at 1280x720,
best effort and reliable, with both cores busy. The kernel caps the buffer at ``net.core.rmem_max`` (and
doubles what it grants): on a host where that is the stock 208 KB, best-effort frames of this size are lost
again, and the node says so (:attr:`Participant.warning`).

:func:`configure` sets ``FASTRTPS_DEFAULT_PROFILES_FILE`` in this process's environment, before
``rclpy.init`` (Fast DDS reads it when it creates the participant), to a profile it writes once to the
temporary directory -- unless the user configured Fast DDS already (a profiles file, the builtin transports,
or ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory) or runs another middleware. Only this
process (and the planning workers it starts, which use no DDS) sees it.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import MutableMapping
from dataclasses import dataclass
from pathlib import Path

PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
USER_VARIABLES = (*PROFILE_VARIABLES, "FASTDDS_BUILTIN_TRANSPORTS")
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
RECEIVE_BUFFER = 16 * 1024 * 1024  # bytes asked for each UDP socket; the kernel grants up to net.core.rmem_max
ENOUGH = 2 * 640 * 480 * 4  # bytes granted below which two 640x480 32FC1 frames do not fit: say so
RMEM_MAX = Path("/proc/sys/net/core/rmem_max")

PROFILE = f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- gomp_planner's own participant (gomp_ros/ros/transport.py): reached over UDP only, into large receive
     buffers, so that a large image from a writer with Fast DDS's default 512 KB shared-memory segment
     arrives whole. Give the camera driver's process a larger segment instead, or as well, where you can. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>gomp_udp_large</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>{RECEIVE_BUFFER}</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="gomp_planner_large_images" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>0.0.0.0</address></udpv4></locator>
      </defaultUnicastLocatorList>
      <userTransports><transport_id>gomp_udp_large</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


@dataclass(frozen=True)
class Participant:
    """What :func:`configure` did: ``profile`` the file it pointed Fast DDS to (None: it left the middleware's
    own configuration, for ``reason``), ``receive_buffer`` the bytes the kernel grants each UDP socket (None
    when unknown), ``warning`` a line to log when that is too small for large images."""

    profile: Path | None
    reason: str
    receive_buffer: int | None = None
    warning: str = ""


def granted_buffer(requested: int = RECEIVE_BUFFER, rmem_max: Path = RMEM_MAX) -> int | None:
    """Bytes Linux grants a socket that asks for ``requested`` (twice the request, capped at rmem_max)."""
    try:
        cap = int(rmem_max.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return 2 * min(requested, cap)


def configure(environ: MutableMapping[str, str] | None = None, cwd: Path | None = None,
              directory: Path | None = None) -> Participant:
    """Point Fast DDS to the node's profile in ``environ`` (default ``os.environ``) unless the user has
    configured Fast DDS or chosen another middleware; call it before ``rclpy.init``."""
    env = os.environ if environ is None else environ
    rmw = env.get("RMW_IMPLEMENTATION") or FASTDDS_RMWS[0]
    if rmw not in FASTDDS_RMWS:
        return Participant(None, f"RMW_IMPLEMENTATION is {rmw}: its own transports")
    for name in USER_VARIABLES:
        if env.get(name):
            return Participant(None, f"{name} is set: the user's Fast DDS configuration")
    if ((cwd or Path.cwd()) / "DEFAULT_FASTRTPS_PROFILES.xml").is_file():
        return Participant(None, "DEFAULT_FASTRTPS_PROFILES.xml in the working directory: the user's profile")
    try:
        path = _write_profile(directory or Path(tempfile.gettempdir()))
    except OSError as exc:
        return Participant(None, f"could not write the node's Fast DDS profile ({exc}): the middleware's defaults")
    env[PROFILE_VARIABLES[0]] = str(path)
    granted = granted_buffer()
    warning = ""
    if granted is not None and granted < ENOUGH:
        warning = (f"the node's UDP receive buffer is {granted / 2**20:.1f} MB (net.core.rmem_max "
                   f"{granted // 2} bytes), less than two 640x480 depth frames: best-effort images will be lost; "
                   f"raise it (sysctl -w net.core.rmem_max={RECEIVE_BUFFER}) or give the camera driver a Fast DDS "
                   "profile with a larger shared-memory segment (README \"Large images and QoS\")")
    size = f"{granted / 2**20:.0f} MB" if granted is not None else "size unknown"
    return Participant(path, f"Fast DDS profile {path}: reached over UDP only, receive buffers {size}", granted,
                       warning)


def _write_profile(directory: Path) -> Path:
    """The profile as a file of its own in ``directory`` (named by user and content; written once, atomically)."""
    digest = hashlib.sha256(PROFILE.encode()).hexdigest()[:12]
    path = directory / f"gomp_planner_fastdds_{os.getuid()}_{digest}.xml"
    if path.is_file() and path.read_text() == PROFILE:
        return path
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(PROFILE)
    os.replace(tmp, path)
    return path
