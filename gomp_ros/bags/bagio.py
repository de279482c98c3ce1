"""ROS 2 bag reading and writing with `rosbags` (no ROS installation needed).

Bags are rosbag2 directories (``metadata.yaml`` + one storage file) in MCAP or sqlite3 storage, as
``ros2 bag record`` and :class:`rosbags.rosbag2.Writer` make them. Messages are (de)serialized as CDR with a
ROS 2 Jazzy typestore that also knows ``gomp_interfaces/msg/CandidateResult`` and ``PlanResult``.

Every failure to read a bag (missing path, no ``metadata.yaml``, corrupt storage file, undecodable message)
raises :class:`BagError` with a one-line reason; nothing from rosbags leaks through.
"""

from __future__ import annotations

import functools
import logging
import shutil
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import yaml
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "GOMP_MSG_TYPES",
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagWriter",
    "Storage",
    "TopicSummary",
    "bag_info",
    "find_msg_dir",
    "make_typestore",
    "read_bag",
]

_log = logging.getLogger(__name__)

Storage = Literal["mcap", "sqlite3"]
"""Bag storage plugin names, as in ``metadata.yaml``'s ``storage_identifier``."""

GOMP_MSG_TYPES: tuple[str, ...] = ("CandidateResult", "PlanResult")
"""Message names of ``gomp_interfaces`` registered by :func:`make_typestore` (dependency order)."""

_PACKAGE = "gomp_interfaces"
_PLUGINS: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagError(Exception):
    """A bag cannot be read or written; ``str(err)`` is a one-line reason naming the bag."""


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag, in bag (receive-time) order.

    Attributes:
        topic: topic name, e.g. ``/grasp_candidates``.
        msgtype: ROS 2 type name, e.g. ``geometry_msgs/msg/PoseArray``.
        timestamp_ns: bag (receive) time, ns since the epoch.
        msg: the deserialized rosbags message object (dataclass-like, fields as in the .msg).
        raw: the CDR bytes as stored (with the 4-byte encapsulation header).
    """

    topic: str
    msgtype: str
    timestamp_ns: int
    msg: Any
    raw: bytes


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: its type and how many messages it has."""

    msgtype: str
    count: int


@dataclass(frozen=True)
class BagInfo:
    """What :func:`bag_info` reports about a bag.

    Attributes:
        path: the bag directory (or storage file).
        storage: ``'mcap'`` or ``'sqlite3'``.
        topics: topic name -> type and message count.
        message_count: total messages.
        start_ns: earliest bag timestamp, ns (0 for an empty bag).
        end_ns: latest bag timestamp, ns (0 for an empty bag).
    """

    path: Path
    storage: str
    topics: dict[str, TopicSummary]
    message_count: int
    start_ns: int
    end_ns: int


# ----------------------------------------------------------------------------------------------------
# Typestore


def find_msg_dir() -> Path:
    """Directory holding ``gomp_interfaces``' ``.msg`` files.

    The installed share directory ``sys.prefix/share/gomp_interfaces/msg`` wins when it exists (an installed
    package is what the rest of the system sees); otherwise the repository source ``gomp_interfaces/msg``.

    Raises:
        BagError: neither exists.
    """
    installed = Path(sys.prefix) / "share" / _PACKAGE / "msg"
    if installed.is_dir():
        return installed
    source = Path(__file__).resolve().parents[2] / _PACKAGE / "msg"
    if source.is_dir():
        return source
    raise BagError(f"cannot find the {_PACKAGE} .msg files (looked in {installed} and {source})")


@functools.cache
def make_typestore() -> Typestore:
    """ROS 2 Jazzy typestore with ``gomp_interfaces/msg/CandidateResult`` and ``PlanResult`` registered.

    Built once and cached: callers share one store, so do not register conflicting types into it.

    Raises:
        BagError: the .msg files are missing or do not parse.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = find_msg_dir()
    types: dict[str, Any] = {}
    for name in GOMP_MSG_TYPES:
        path = msg_dir / f"{name}.msg"
        try:
            types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{_PACKAGE}/msg/{name}"))
        except Exception as exc:
            raise BagError(f"cannot load {path}: {_one_line(exc)}") from exc
    store.register(types)
    return store


def _store_for(connections: Iterable[Connection], store: Typestore) -> Typestore:
    """``store``, or a fresh copy extended with the definitions a bag carries for types ``store`` lacks."""
    missing = [c for c in connections if c.msgtype not in store.fielddefs]
    if not missing:
        return store
    extended = get_typestore(Stores.ROS2_JAZZY)
    extended.register({k: v for k, v in store.fielddefs.items() if k not in extended.fielddefs})
    for conn in missing:
        if conn.msgtype in extended.fielddefs or conn.msgdef.format != MessageDefinitionFormat.MSG:
            continue
        try:
            extended.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        except Exception as exc:
            _log.warning("cannot register %s from the bag's definition: %s", conn.msgtype, _one_line(exc))
    return extended


# ----------------------------------------------------------------------------------------------------
# Reading


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _open_reader(path: Path) -> Reader:
    """An opened :class:`Reader`; every failure becomes a :class:`BagError`."""
    if not path.exists():
        raise BagError(f"bag {str(path)!r} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"bag {str(path)!r} is not a rosbag2 directory (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:
        raise BagError(f"cannot open bag {str(path)!r}: {_one_line(exc)}") from exc
    return reader


def _storage_of(path: Path) -> str:
    """``'mcap'`` or ``'sqlite3'`` (from ``metadata.yaml``, or the suffix of a bare storage file)."""
    if path.is_file():
        return "mcap" if path.suffix == ".mcap" else "sqlite3"
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        return str(meta["rosbag2_bagfile_information"]["storage_identifier"])
    except Exception:
        return "unknown"


def bag_info(path: str | Path) -> BagInfo:
    """Topics, counts and time span of a bag, without reading its messages.

    Raises:
        BagError: missing or unreadable bag.
    """
    bag = Path(path)
    reader = _open_reader(bag)
    try:
        topics = {
            name: TopicSummary(msgtype=info.msgtype or "", count=int(info.msgcount))
            for name, info in reader.topics.items()
        }
        count = int(reader.message_count)
        start = int(reader.start_time) if count else 0
        end = int(reader.end_time) - 1 if count else 0
        return BagInfo(bag, _storage_of(bag), topics, count, start, end)
    except Exception as exc:
        raise BagError(f"cannot read bag {str(bag)!r}: {_one_line(exc)}") from exc
    finally:
        reader.close()


def read_bag(
    path: str | Path,
    topics: Iterable[str] | None = None,
    typestore: Typestore | None = None,
) -> Iterator[BagMessage]:
    """Messages of a bag in bag order (timestamp order), deserialized.

    The bag is opened and checked before this returns, so a missing or unreadable bag raises here, not on
    the first ``next()``. Message types unknown to the typestore are registered from the definitions the bag
    carries (MCAP schemas, sqlite3 ``message_definitions``).

    Args:
        path: a rosbag2 directory, or a bare ``.mcap`` / ``.db3`` file.
        topics: only these topics (all when ``None``).
        typestore: defaults to :func:`make_typestore`.

    Raises:
        BagError: missing path, not a bag, corrupt storage, or a message that does not deserialize (the
            latter while iterating).
    """
    bag = Path(path)
    store = typestore if typestore is not None else make_typestore()
    reader = _open_reader(bag)
    try:
        wanted = None if topics is None else set(topics)
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        store = _store_for(connections, store)
    except BaseException:
        reader.close()
        raise
    reader.close()
    return _iterate(bag, wanted, store)


def _iterate(bag: Path, wanted: set[str] | None, store: Typestore) -> Iterator[BagMessage]:
    reader = _open_reader(bag)
    try:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        stream = reader.messages(connections=connections)
        while True:
            try:
                item = next(stream, None)
            except Exception as exc:
                raise BagError(f"corrupt bag {str(bag)!r}: {_one_line(exc)}") from exc
            if item is None:
                return
            conn, timestamp, data = item
            try:
                msg = store.deserialize_cdr(data, conn.msgtype)
            except Exception as exc:
                raise BagError(
                    f"bag {str(bag)!r}: cannot deserialize {conn.msgtype} on {conn.topic} at {timestamp} ns: "
                    f"{_one_line(exc)}"
                ) from exc
            yield BagMessage(conn.topic, conn.msgtype, int(timestamp), msg, bytes(data))
    finally:
        reader.close()


# ----------------------------------------------------------------------------------------------------
# Writing


def _looks_like_bag(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file() and all(p.is_file() for p in path.iterdir())


class BagWriter:
    """Writes a rosbag2 directory (MCAP by default, bag format version 9), serializing with a typestore.

    Use as a context manager::

        with BagWriter(out_dir) as bag:
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            bag.write("/joint_states", msg, timestamp_ns)

    ``write`` accepts a rosbags message object (serialized here as little-endian CDR) or CDR bytes. A topic
    written without ``add_topic`` is added from the message's ``__msgtype__``. The bag is finalized
    (``metadata.yaml`` written) on exit, also when the block raised, so what was written stays readable.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: Storage = "mcap",
        typestore: Typestore | None = None,
        overwrite: bool = False,
    ) -> None:
        """Prepare a writer; nothing is created before :meth:`open` / ``__enter__``.

        Args:
            path: the bag directory to create; it must not exist (unless ``overwrite``).
            storage: ``'mcap'`` or ``'sqlite3'``.
            typestore: defaults to :func:`make_typestore`.
            overwrite: remove an existing bag directory at ``path`` first (only one that holds
                ``metadata.yaml`` and plain files; anything else is refused).

        Raises:
            BagError: unknown storage, or ``path`` exists (and may not or cannot be replaced).
        """
        if storage not in _PLUGINS:
            raise BagError(f"unknown bag storage {storage!r}; expected one of {sorted(_PLUGINS)}")
        self.path = Path(path)
        self.storage: Storage = storage
        self.typestore = typestore if typestore is not None else make_typestore()
        self._overwrite = overwrite
        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._counts: dict[str, int] = {}

    # context management -------------------------------------------------------------------------------------
    def open(self) -> BagWriter:
        """Create the bag directory and storage file.

        Raises:
            BagError: the path exists (see ``overwrite``) or cannot be created.
        """
        if self._writer is not None:
            raise BagError(f"bag {str(self.path)!r} is already open")
        if self.path.exists():
            if not self._overwrite:
                raise BagError(f"bag {str(self.path)!r} exists already")
            if not _looks_like_bag(self.path):
                raise BagError(f"refusing to overwrite {str(self.path)!r}: not a bag directory")
            shutil.rmtree(self.path)
        try:
            writer = Writer(self.path, version=9, storage_plugin=_PLUGINS[self.storage])
            writer.open()
        except Exception as exc:
            raise BagError(f"cannot create bag {str(self.path)!r}: {_one_line(exc)}") from exc
        self._writer = writer
        return self

    def close(self) -> None:
        """Finalize the bag (writes ``metadata.yaml``); a second call does nothing."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except Exception as exc:
            raise BagError(f"cannot finalize bag {str(self.path)!r}: {_one_line(exc)}") from exc

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # writing ----------------------------------------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return dict(self._counts)

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic and its type (e.g. ``sensor_msgs/msg/Image``); again with the same type is a no-op.

        Raises:
            BagError: bag not open, type unknown to the typestore, or the topic has another type already.
        """
        writer = self._require_open()
        if (have := self._connections.get(topic)) is not None:
            if have.msgtype != msgtype:
                raise BagError(f"topic {topic} already has type {have.msgtype}, not {msgtype}")
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"message type {msgtype!r} is not in the typestore")
        try:
            conn = writer.add_connection(topic, msgtype, typestore=self.typestore)
        except Exception as exc:
            raise BagError(f"cannot add topic {topic} to {str(self.path)!r}: {_one_line(exc)}") from exc
        self._connections[topic] = conn
        self._counts[topic] = 0

    def write(self, topic: str, msg: object, timestamp_ns: int) -> None:
        """Write one message.

        Args:
            topic: the topic; added from ``msg.__msgtype__`` when not declared yet.
            msg: a rosbags message object of the topic's type, or its CDR bytes (``bytes``/``memoryview``).
            timestamp_ns: bag (receive) time, ns since the epoch, >= 0.

        Raises:
            BagError: bag not open, undeclared topic with raw bytes, wrong type, bad timestamp.
        """
        writer = self._require_open()
        if isinstance(timestamp_ns, bool) or not isinstance(timestamp_ns, int) or timestamp_ns < 0:
            raise BagError(f"timestamp_ns must be a non-negative int, got {timestamp_ns!r}")
        raw_input = isinstance(msg, bytes | bytearray | memoryview)
        if topic not in self._connections:
            msgtype = getattr(msg, "__msgtype__", None)
            if raw_input or not isinstance(msgtype, str):
                raise BagError(f"topic {topic} was not added; call add_topic(topic, msgtype) first")
            self.add_topic(topic, msgtype)
        conn = self._connections[topic]
        if raw_input:
            data = bytes(msg)  # type: ignore[arg-type]
        else:
            got = getattr(msg, "__msgtype__", type(msg).__name__)
            if got != conn.msgtype:
                raise BagError(f"topic {topic} has type {conn.msgtype}, got a {got}")
            try:
                data = bytes(self.typestore.serialize_cdr(msg, conn.msgtype))
            except Exception as exc:
                raise BagError(f"cannot serialize {conn.msgtype} for {topic}: {_one_line(exc)}") from exc
        writer.write(conn, timestamp_ns, data)
        self._counts[topic] += 1

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag {str(self.path)!r} is not open")
        return self._writer
