"""The robot's description: a URDF's text, where it came from, and where its ``package://`` meshes resolve.

Three sources (``robot.description_source``): ``bundled`` (example-robot-data's UR5, the robot of earlier
releases), ``file`` (``robot.description_file``) and ``topic`` (``/robot_description``, handed in by the node as
text). A description is a value: two with the same text are equal, whatever their source, and every cache of
what is built from one (the model, the spheres, the check's meshes) is keyed by its text's hash.

``package://pkg/path`` resolves as ROS tools do: ``<prefix>/share/pkg/path`` for every prefix in
``AMENT_PREFIX_PATH``, ``<dir>/pkg/path`` for every directory in ``ROS_PACKAGE_PATH`` (and the directory itself
when it is the package), then example-robot-data's share directory (its own robots' meshes); a relative mesh
path resolves against the URDF file's directory.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

BUNDLED = "bundled"
TOPIC = "topic"
FILE = "file"
SOURCES = (BUNDLED, TOPIC, FILE)
DESCRIPTION_TOPIC = "/robot_description"
_BUNDLED_URDF = Path("share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")


class DescriptionError(ValueError):
    """A description that cannot be used, with what is wrong in words."""


@dataclass(frozen=True)
class RobotDescription:
    """A robot's URDF text; ``origin`` says where it came from (in words, for messages), ``base_dir`` is the
    directory relative mesh paths resolve against ("" for none). Equality and hash are the text's and the
    base directory's: the origin is only a label."""

    xml: str
    origin: str = field(default="", compare=False)
    base_dir: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.xml, str) or "<robot" not in self.xml:
            raise DescriptionError(f"{self.origin or 'the description'} is not a URDF (no <robot> element)")

    @functools.cached_property
    def sha256(self) -> str:
        """Hex SHA-256 of the text (what the on-disk caches are keyed by, with the meshes' own hashes)."""
        return hashlib.sha256(self.xml.encode()).hexdigest()

    def package_dirs(self) -> list[str]:
        """Directories pinocchio looks in for ``package://`` meshes (see the module's docstring)."""
        return package_dirs(self.base_dir)


def _cmeel_share() -> list[Path]:
    """example-robot-data's (and pinocchio's) share directory in the cmeel prefix."""
    dirs = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"]
    try:
        import pinocchio as pin

        dirs.append(Path(pin.__file__).resolve().parents[4] / "share")
    except ImportError:  # pragma: no cover - pinocchio is a dependency
        pass
    return dirs


def package_dirs(base_dir: str = "") -> list[str]:
    """Where ``package://`` paths resolve, in order: AMENT_PREFIX_PATH's share/, ROS_PACKAGE_PATH's entries and
    their parents, the cmeel prefix's share/, then ``base_dir``; each existing directory once."""
    found: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            found.append(Path(prefix) / "share")
    for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if entry:  # an entry is a directory of packages or a package itself
            found += [Path(entry), Path(entry).parent]
    found += _cmeel_share()
    if base_dir:
        found.append(Path(base_dir))
    out: list[str] = []
    for d in found:
        if d.is_dir() and str(d) not in out:
            out.append(str(d))
    return out


def bundled_urdf_path() -> Path:
    """Path of example-robot-data's UR5 URDF (in pinocchio's cmeel prefix); FileNotFoundError if missing."""
    candidates = [d.parent / _BUNDLED_URDF for d in _cmeel_share()]
    for path in candidates:
        if path.is_file():
            return path
    looked = ", ".join(str(c) for c in candidates)
    raise FileNotFoundError(f"example-robot-data's UR5 URDF not found (looked in {looked})")


@functools.cache
def bundled() -> RobotDescription:
    """The bundled robot: example-robot-data's CB3 UR5."""
    path = bundled_urdf_path()
    return RobotDescription(path.read_text(), "the bundled UR5 (example-robot-data)", str(path.parent))


def from_file(path: str | Path) -> RobotDescription:
    """The description in a URDF file; DescriptionError (naming the file) when it cannot be read."""
    p = Path(path).expanduser()
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"cannot read the robot description {p}: {exc}") from exc
    return RobotDescription(text, f"the file {p}", str(p.resolve().parent))


def from_text(xml: str, origin: str = DESCRIPTION_TOPIC) -> RobotDescription:
    """A description received as text (``/robot_description``); its relative meshes do not resolve."""
    return RobotDescription(xml, origin)


def from_source(source: str, file: str = "") -> RobotDescription | None:
    """The description a ``robot.description_source`` names: ``bundled``, ``file`` (read now), or None for
    ``topic`` (it arrives later). DescriptionError when the source is unknown or the file unreadable."""
    if source == BUNDLED:
        return bundled()
    if source == FILE:
        if not file:
            raise DescriptionError("robot.description_source is 'file' but robot.description_file is empty")
        return from_file(file)
    if source == TOPIC:
        return None
    raise DescriptionError(f"robot.description_source must be one of {', '.join(SOURCES)}, got {source!r}")
