"""rosbag2 helpers of the stack (no rclpy import): typestore, writer, reader into numpy arrays.

DESIGN section 7, "Recording, checked here": bags are written with ``rosbags`` (rosbag2 format
version 9, MCAP by default, sqlite3 on request). The CDR bytes an rclpy ``raw=True``
subscription hands over go into the bag unchanged; the message definitions and RIHS01 type
hashes come from a ROS 2 Jazzy typestore in which our own types are registered from the
*installed* interface text (``share/pantograph_msgs/msg/*.msg`` and ``srv/*.srv``), so the hashes
equal the ones rosidl generated (``share/<pkg>/msg/<Type>.json``) and a real ``ros2 bag info`` /
``ros2 bag play`` accepts the bag.

Reading (:func:`read_bag`) turns every topic into a :class:`TopicData`: receive times, header
stamps and each numeric field as a numpy array (arrays of fixed length become 2-D columns), for
the analysis and identification tools. Times in s, everything else in the message's units.
"""
from __future__ import annotations

import functools
import os
import pathlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

__all__ = [
    "NAMESPACE",
    "STACK_TOPICS",
    "STORAGES",
    "INTERFACE_PACKAGES",
    "TopicData",
    "BagWriter",
    "make_typestore",
    "interface_share_dir",
    "make_qos",
    "contract_qos",
    "STREAM_DEPTH",
    "resolve_topic",
    "read_bag",
    "bag_summary",
]

NAMESPACE = "/pantograph"

#: Every topic of the stack (DESIGN section 4) and its type, fully qualified.
STACK_TOPICS: dict[str, str] = {
    "/pantograph/joint_states": "sensor_msgs/msg/JointState",
    "/pantograph/cmd_voltage": "pantograph_msgs/msg/VoltageCommand",
    "/pantograph/state_estimate": "pantograph_msgs/msg/StateEstimate",
    "/pantograph/reference/ee": "geometry_msgs/msg/PointStamped",
    "/pantograph/reference/joints": "pantograph_msgs/msg/JointReference",
    "/pantograph/reference/preview": "trajectory_msgs/msg/JointTrajectory",
    "/pantograph/end_effector": "geometry_msgs/msg/PointStamped",
    "/pantograph/path": "nav_msgs/msg/Path",
    "/pantograph/controller/state": "pantograph_msgs/msg/ControllerState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}

#: Topics published transient local (a late subscriber still gets the last message).
LATCHED_TOPICS = frozenset({"/pantograph/path"})

#: History depth of the stack's stream publishers: ``node_support.STREAM_QOS.depth`` (this module
#: imports no rclpy; a test checks the two agree). ``/diagnostics`` keeps the default 10.
STREAM_DEPTH = 1000

#: Storage plugin names (as ``ros2 bag record -s`` spells them).
STORAGES = ("mcap", "sqlite3")

#: Packages whose installed interface text is registered in the typestore.
INTERFACE_PACKAGES = ("pantograph_msgs",)


# ----------------------------------------------------------------------------- typestore
def interface_share_dir(package: str) -> pathlib.Path:
    """``share/<package>`` of an installed interface package.

    Looked up with ament_index_python when it is importable, else along ``AMENT_PREFIX_PATH``
    (``<prefix>/share/<package>``). Raises ValueError naming the package when it is not found.
    """
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - ament_index_python ships with the ROS wheels
        get_package_share_directory = None
        PackageNotFoundError = LookupError  # type: ignore[assignment,misc]
    if get_package_share_directory is not None:
        try:
            return pathlib.Path(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError, KeyError, LookupError):
            pass
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidate = pathlib.Path(prefix) / "share" / package
        if (candidate / "msg").is_dir() or (candidate / "srv").is_dir():
            return candidate
    raise ValueError(
        f"interface package {package!r} is not installed (not in the ament index nor under "
        "AMENT_PREFIX_PATH): build the workspace and source scripts/env.sh")


def _interface_types(package: str) -> dict[str, Any]:
    """Type definitions of ``package``'s installed .msg and .srv files (rosbags format)."""
    from rosbags.typesys import get_types_from_msg

    share = interface_share_dir(package)
    types: dict[str, Any] = {}
    for path in sorted((share / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    for path in sorted((share / "srv").glob("*.srv")):
        # a service is two messages, <Name>_Request and <Name>_Response, split at '---'
        text = path.read_text()
        request, _sep, response = text.partition("\n---")
        response = response.split("\n", 1)[1] if "\n" in response else ""
        for part, text_part in (("Request", request), ("Response", response)):
            # parsed as <pkg>/msg/... so that relative field types resolve to <pkg>/msg, then
            # filed under <pkg>/srv/<Name>_Request|_Response as rosidl names (and hashes) it
            parsed = get_types_from_msg(text_part, f"{package}/msg/{path.stem}_{part}")
            types.update({f"{package}/srv/{path.stem}_{part}": d for d in parsed.values()})
    if not types:
        raise ValueError(f"no .msg or .srv file found under {share}")
    return types


@functools.lru_cache(maxsize=8)
def make_typestore(packages: tuple[str, ...] = INTERFACE_PACKAGES):
    """A ROS 2 Jazzy typestore (``rosbags.typesys.Stores.ROS2_JAZZY``) with ``packages`` registered.

    Cached: the same typestore object is returned for the same packages. Raises ValueError when
    an interface package is not installed.
    """
    from rosbags.typesys import Stores, get_typestore

    if isinstance(packages, str):
        packages = (packages,)
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for package in packages:
        types.update(_interface_types(package))
    store.register(types)
    return store


# ----------------------------------------------------------------------------- QoS
def make_qos(reliability: str = "reliable", durability: str = "volatile", depth: int = 10,
             history: str = "keep_last"):
    """A rosbags ``Qos`` (offered-QoS metadata of a bag topic) from policy names.

    Names as rclpy / ``ros2 topic info -v`` spell them, case-insensitive: reliability
    ``reliable|best_effort|system_default|unknown``, durability ``volatile|transient_local|...``,
    history ``keep_last|keep_all|unknown``. Deadline, lifespan and lease duration are infinite
    (0 s), liveliness automatic.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def pick(enum, name: str, what: str):
        try:
            return enum[str(name).upper()]
        except KeyError:
            raise ValueError(f"unknown {what} {name!r}; choose one of "
                             f"{[m.name.lower() for m in enum]}") from None

    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 0:
        raise ValueError(f"depth must be an integer >= 0, got {depth!r}")
    zero = QosTime(0, 0)
    return Qos(pick(QosHistory, history, "history"), int(depth),
               pick(QosReliability, reliability, "reliability"),
               pick(QosDurability, durability, "durability"), zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def contract_qos(topic: str):
    """The QoS the stack's publishers offer on ``topic`` (DESIGN section 4): reliable and volatile,
    depth :data:`STREAM_DEPTH` on the stack's streams, 10 on ``/diagnostics`` and any other topic;
    ``path`` transient local, depth 1."""
    if topic in LATCHED_TOPICS:
        return make_qos(durability="transient_local", depth=1)
    if topic in STACK_TOPICS and topic != "/diagnostics":
        return make_qos(depth=STREAM_DEPTH)
    return make_qos()


def resolve_topic(name: str, namespace: str = NAMESPACE) -> str:
    """Fully qualified topic name: relative names are resolved in ``namespace``."""
    name = str(name).strip()
    if not name:
        raise ValueError("topic name must not be empty")
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name.lstrip("~/")


# ----------------------------------------------------------------------------- writer
class BagWriter:
    """A rosbag2 bag being written (rosbags ``Writer``, format version 9).

    ``storage`` is ``mcap`` (default) or ``sqlite3``. Topics are added with :meth:`add_topic`
    (message definition and RIHS01 hash from the typestore, offered QoS as given), messages
    written as CDR bytes with :meth:`write_raw` or as rosbags message objects with :meth:`write`.
    :meth:`close` finalises the bag (index, summary, ``metadata.yaml``); a bag not closed is not
    readable. Timestamps are integer nanoseconds.
    """

    def __init__(self, path: str | os.PathLike, storage: str = "mcap", typestore=None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise ValueError(f"unknown storage {storage!r}; choose one of {STORAGES}")
        self.path = pathlib.Path(path)
        if self.path.exists():
            raise ValueError(f"bag path {self.path} exists already; not overwriting")
        self.storage = storage
        self.typestore = typestore if typestore is not None else make_typestore()
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> type of every topic added so far."""
        return {t: c.msgtype for t, c in self._connections.items()}

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def type_hash(self, msgtype: str) -> str:
        """RIHS01 hash of ``msgtype`` as rosbags computes it (equal to rosidl's)."""
        return self.typestore.hash_rihs01(msgtype)

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Any] | Any | None = None) -> None:
        """Add ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``).

        ``qos``: a rosbags ``Qos`` or a list of them (the publishers' offered QoS); default the
        stack's contract QoS for the topic. Raises ValueError for an unknown type or a topic
        added twice.
        """
        self._check_open()
        if topic in self._connections:
            raise ValueError(f"topic {topic} was added already")
        if msgtype not in self.typestore.fielddefs:
            raise ValueError(f"message type {msgtype!r} of {topic} is not in the typestore")
        if qos is None:
            qos = [contract_qos(topic)]
        elif hasattr(qos, "_fields"):  # a single Qos (a NamedTuple)
            qos = [qos]
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos))
        self.counts[topic] = 0

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write CDR bytes ``data`` on ``topic`` (added before) at ``timestamp_ns``."""
        connection = self._connections.get(topic)
        if connection is None:
            raise ValueError(f"topic {topic} was not added to the bag")
        self._check_open()
        self._writer.write(connection, int(timestamp_ns), data)
        self.counts[topic] += 1

    def write(self, topic: str, timestamp_ns: int, message: Any) -> None:
        """Serialise a rosbags message object (``typestore.types[...]``) to CDR and write it."""
        connection = self._connections.get(topic)
        if connection is None:
            raise ValueError(f"topic {topic} was not added to the bag")
        self.write_raw(topic, timestamp_ns,
                       self.typestore.serialize_cdr(message, connection.msgtype))

    def close(self) -> None:
        """Finalise the bag (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._writer.close()

    def abort(self) -> None:
        """Stop without finalising (the bag is left unreadable)."""
        if not self.closed:
            self.closed = True
            self._writer.abort()

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f"bag {self.path} is closed")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


# ----------------------------------------------------------------------------- reader
@dataclass
class TopicData:
    """One topic of a bag as arrays.

    t: receive (bag) time of each message [s], shape (N,); stamp: ``header.stamp`` [s] (or the
    ``clock`` field of rosgraph_msgs/Clock), NaN when the type has no header; fields: every
    numeric field by dotted name (``position``, ``point.x``, ``header.stamp.sec``...), shape (N,)
    for scalars and (N, k) for arrays of a constant length k (variable lengths: an object array of
    1-D arrays); strings as object arrays. ``messages``: the deserialised messages when asked for.
    """

    topic: str
    msgtype: str
    t: np.ndarray
    stamp: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    messages: list[Any] | None = None

    def __len__(self) -> int:
        return int(self.t.size)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(f"{self.topic} has no field {name!r}; fields: {sorted(self.fields)}") from None

    @property
    def time(self) -> np.ndarray:
        """Header stamps where every message has one, else receive times [s]."""
        if self.stamp.size and np.all(np.isfinite(self.stamp)):
            return self.stamp
        return self.t


# CDR primitive types: numpy dtype (little endian) and size = alignment [bytes]
_PRIMITIVES = {
    "bool": ("?", 1), "byte": ("u1", 1), "char": ("u1", 1), "octet": ("u1", 1),
    "int8": ("i1", 1), "uint8": ("u1", 1), "int16": ("<i2", 2), "uint16": ("<u2", 2),
    "int32": ("<i4", 4), "uint32": ("<u4", 4), "int64": ("<i8", 8), "uint64": ("<u8", 8),
    "float32": ("<f4", 4), "float64": ("<f8", 8),
}


class _Unsupported(Exception):
    """A message the fast CDR path cannot lay out (it is deserialised by rosbags instead)."""


def _cdr_layout(fielddefs: Mapping[str, Any], msgtype: str, raw: bytes):
    """Byte layout of one little-endian CDR message of ``msgtype``.

    Returns (leaves, checks, end): leaves are (dotted name, kind, offset, count) with kind a numpy
    dtype string (count elements; 0 for a scalar, -1 for an empty sequence), ``"str"`` (offset of
    the characters, length) or ``"strs"`` (a list of (offset, length)); checks are (offset, value) of every length prefix
    read: messages of the same size whose prefixes have the same values have the same layout
    (the walk reads nothing else). Sequences and arrays of messages are walked but not flattened.
    Raises _Unsupported for types the walk does not know (wstring, big endian).
    """
    from rosbags.interfaces import Nodetype

    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise _Unsupported("not little-endian CDR")
    leaves: list[tuple[str, str, Any, int]] = []
    checks: list[tuple[int, int]] = []
    pos = 4
    size = len(raw)

    def align(n: int) -> None:
        nonlocal pos
        pos = 4 + (pos - 4 + n - 1) // n * n

    def u32() -> int:
        nonlocal pos
        align(4)
        if pos + 4 > size:
            raise _Unsupported("truncated")
        value = int.from_bytes(raw[pos:pos + 4], "little")
        checks.append((pos, value))
        pos += 4
        return value

    def string() -> tuple[int, int]:
        nonlocal pos
        length = u32()
        start = pos
        pos += length
        if length < 1 or pos > size:
            raise _Unsupported("bad string")
        return start, length - 1

    def element(spec, key: str, count: int, emit: bool) -> None:
        nonlocal pos
        nt, sub = spec
        if nt == Nodetype.BASE:
            typ = sub[0]
            if typ == "string":
                strs = [string() for _ in range(count)]
                if emit:
                    leaves.append((key, "strs", strs, count))
                return
            if typ not in _PRIMITIVES:
                raise _Unsupported(typ)
            dtype, width = _PRIMITIVES[typ]
            align(width)
            if emit:
                leaves.append((key, dtype, pos, count))
            pos += width * count
            return
        if nt == Nodetype.NAME:
            for _ in range(count):
                walk(sub, key + ".", False)
            return
        raise _Unsupported(f"nested array {spec}")

    def walk(name: str, prefix: str, emit: bool) -> None:
        nonlocal pos
        for field_name, (nt, spec) in fielddefs[name][1]:
            key = prefix + field_name
            if nt == Nodetype.BASE:
                typ = spec[0]
                if typ == "string":
                    start, length = string()
                    if emit:
                        leaves.append((key, "str", start, length))
                elif typ in _PRIMITIVES:
                    dtype, width = _PRIMITIVES[typ]
                    align(width)
                    if emit:
                        leaves.append((key, dtype, pos, 0))
                    pos += width
                else:
                    raise _Unsupported(typ)
            elif nt == Nodetype.NAME:
                walk(spec, key + ".", emit)
            elif nt == Nodetype.ARRAY:
                element(spec[0], key, int(spec[1]), emit)
            elif nt == Nodetype.SEQUENCE:
                count = u32()
                if count == 0:
                    if emit and spec[0][0] == Nodetype.BASE:
                        typ = spec[0][1][0]
                        kind = "strs" if typ == "string" else _PRIMITIVES.get(typ, ("<f8",))[0]
                        leaves.append((key, kind, [] if kind == "strs" else pos, 0 if kind == "strs" else -1))
                    continue
                element(spec[0], key, count, emit)
            else:  # pragma: no cover - no other node type exists
                raise _Unsupported(str(nt))
            if pos > size:
                raise _Unsupported("truncated")

    walk(msgtype, "", True)
    if not pos <= size <= pos + 8:
        raise _Unsupported("size mismatch")
    return leaves, checks, pos


def _decode_group(leaves, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of a group of same-layout messages (``rows``: (n, size) uint8)."""
    n = rows.shape[0]
    out: dict[str, np.ndarray] = {}
    for key, kind, offset, count in leaves:
        if kind == "str":
            if count == 0:
                out[key] = np.full(n, "", dtype=object)
            else:
                chars = np.ascontiguousarray(rows[:, offset:offset + count]).view(f"S{count}")[:, 0]
                out[key] = np.array([c.decode(errors="replace") for c in chars.tolist()], dtype=object)
        elif kind == "strs":
            cols = []
            for off, length in offset:
                if length == 0:
                    cols.append([""] * n)
                else:
                    chars = np.ascontiguousarray(rows[:, off:off + length]).view(f"S{length}")[:, 0]
                    cols.append([c.decode(errors="replace") for c in chars.tolist()])
            arr = np.empty((n, len(cols)), dtype=object)
            for j, col in enumerate(cols):
                arr[:, j] = col
            out[key] = arr
        else:
            dt = np.dtype(kind)
            if count < 0:  # empty sequence
                out[key] = np.empty((n, 0), dtype=dt)
                continue
            width = dt.itemsize * max(count, 1)
            block = np.ascontiguousarray(rows[:, offset:offset + width]).view(dt)
            out[key] = block[:, 0].copy() if count == 0 else block.reshape(n, count).copy()
    return out


def _flatten(msg: Any, prefix: str, out: dict[str, Any], fielddefs: Mapping[str, Any]) -> None:
    """Numeric and string leaves of a rosbags message, by dotted name (sequences of messages are
    skipped: keep the messages for those). The slow path, for what :func:`_cdr_layout` refuses."""
    from rosbags.interfaces import Nodetype

    string_elements = (Nodetype.BASE, ("string", 0))
    for name, (nodetype, spec) in fielddefs[msg.__msgtype__][1]:  # fields, not constants
        value = getattr(msg, name)
        key = f"{prefix}{name}"
        if isinstance(value, np.ndarray):
            out[key] = value
        elif isinstance(value, (bool, int, float, np.number, str)):
            out[key] = value
        elif hasattr(value, "__msgtype__"):
            _flatten(value, key + ".", out, fielddefs)
        elif (isinstance(value, list) and nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE)
              and spec[0] == string_elements):
            out[key] = np.array(value, dtype=object)  # array / sequence of strings


def _rows_of(values: list[Any]) -> np.ndarray:
    """Per-message values (scalars, strings or 1-D arrays) as one column array."""
    first = values[0]
    if isinstance(first, np.ndarray):
        if len({v.shape for v in values}) == 1:
            return np.stack(values)
        out = np.empty(len(values), dtype=object)
        for i, v in enumerate(values):
            out[i] = v
        return out
    if isinstance(first, str):
        return np.array(values, dtype=object)
    return np.asarray(values)


def _assemble(chunks: list[tuple[np.ndarray, np.ndarray]], n: int) -> np.ndarray:
    """One column from (message indices, values) chunks, in message order."""
    if len(chunks) == 1 and chunks[0][0].size == n:
        idx, values = chunks[0]
        order = np.argsort(idx, kind="stable")
        return values[order]
    shapes = {c[1].shape[1:] for c in chunks}
    kinds = {c[1].dtype.kind for c in chunks}
    idx = np.concatenate([c[0] for c in chunks])
    order = np.argsort(idx, kind="stable")
    if len(shapes) == 1 and (kinds == {"O"} or "O" not in kinds):
        return np.concatenate([c[1] for c in chunks])[order]
    rows = np.empty(idx.size, dtype=object)  # varying lengths: one array per message
    k = 0
    for _, values in chunks:
        for v in values:
            rows[k] = v
            k += 1
    return rows[order]


class _TopicReader:
    """Collects one topic's raw messages; decodes them in groups of equal layout at the end."""

    def __init__(self, msgtype: str, keep: bool) -> None:
        self.msgtype = msgtype
        self.keep = keep
        self.times: list[int] = []
        self.raws: list[bytes] = []

    def decode(self, deserialize, fielddefs) -> tuple[dict[str, np.ndarray], list[Any] | None]:
        n = len(self.raws)
        by_size: dict[int, list[int]] = {}
        for i, raw in enumerate(self.raws):
            by_size.setdefault(len(raw), []).append(i)
        chunks: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        slow: list[int] = []
        for size, members in by_size.items():
            pending = np.asarray(members)
            while pending.size:
                first = self.raws[int(pending[0])]
                try:
                    leaves, checks, _ = _cdr_layout(fielddefs, self.msgtype, first)
                except _Unsupported:
                    slow.extend(pending.tolist())
                    break
                rows = np.frombuffer(b"".join(self.raws[int(i)] for i in pending), np.uint8)
                rows = rows.reshape(pending.size, size)
                same = (rows[:, 0] == 0) & (rows[:, 1] == 1)
                for off, value in checks:
                    same &= np.ascontiguousarray(rows[:, off:off + 4]).view("<u4")[:, 0] == value
                for key, values in _decode_group(leaves, rows[same]).items():
                    chunks.setdefault(key, []).append((pending[same], values))
                pending = pending[~same]
        if slow:
            flats = []
            for i in slow:
                flat: dict[str, Any] = {}
                _flatten(deserialize(self.raws[i], self.msgtype), "", flat, fielddefs)
                flats.append(flat)
            idx = np.asarray(slow)
            for key in flats[0]:
                if all(key in f for f in flats):
                    chunks.setdefault(key, []).append((idx, _rows_of([f[key] for f in flats])))
        fields = {k: _assemble(v, n) for k, v in chunks.items() if sum(c[0].size for c in v) == n}
        messages = [deserialize(raw, self.msgtype) for raw in self.raws] if self.keep else None
        return fields, messages


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None,
             keep_messages: Iterable[str] = (),
             progress: Callable[[int, int], None] | None = None,
             typestore=None) -> dict[str, TopicData]:
    """Read a rosbag2 bag (MCAP or sqlite3) into :class:`TopicData` per topic.

    ``topics``: the topics to read (default all); ``keep_messages``: topics whose deserialised
    messages are kept as well (e.g. ``/pantograph/path``); ``progress(done, total)`` is called
    while reading. Types unknown to the typestore are read from the definitions stored in the bag
    (rosbags ``AnyReader``). Raises ValueError if the bag does not exist or is not a bag.

    Speed: messages are not deserialised one by one. Messages of a topic with the same size and
    the same length prefixes have the same byte layout, which is worked out once from the type
    definition (:func:`_cdr_layout`); their numeric fields are then sliced out of all of them at
    once with numpy. Anything else is deserialised by rosbags.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError

    bag = pathlib.Path(path)
    if not bag.exists():
        raise ValueError(f"bag {bag} does not exist")
    keep = set(keep_messages)
    wanted = None if topics is None else set(topics)
    readers: dict[str, _TopicReader] = {}
    try:
        with AnyReader([bag], default_typestore=typestore or make_typestore()) as reader:
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            total = sum(c.msgcount for c in connections)
            step = max(1, min(5000, total // 100 or 1))
            for conn in connections:
                readers.setdefault(conn.topic, _TopicReader(conn.msgtype, conn.topic in keep))
            done = 0
            for conn, timestamp, raw in reader.messages(connections=connections):
                r = readers[conn.topic]
                r.times.append(timestamp)
                r.raws.append(bytes(raw))
                done += 1
                if progress is not None and done % step == 0:
                    progress(done, total)
            if progress is not None:
                progress(done, total)
            result: dict[str, TopicData] = {}
            for topic, r in readers.items():
                fields, messages = r.decode(reader.deserialize, reader.typestore.fielddefs)
                stamp = np.full(len(r.times), np.nan)
                for prefix in ("header.stamp.", "clock."):
                    if prefix + "sec" in fields and prefix + "nanosec" in fields:
                        stamp = (fields[prefix + "sec"].astype(float)
                                 + fields[prefix + "nanosec"].astype(float) * 1e-9)
                        break
                result[topic] = TopicData(topic=topic, msgtype=r.msgtype,
                                          t=np.asarray(r.times, dtype=np.int64) * 1e-9,
                                          stamp=stamp, fields=fields, messages=messages)
                r.raws = []
    except AnyReaderError as exc:
        raise ValueError(f"cannot read bag {bag}: {exc}") from None
    return result


def bag_summary(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Topic -> {type, count, hash, qos} from the bag's metadata (no message is read)."""
    from rosbags.rosbag2 import Reader

    bag = pathlib.Path(path)
    if not bag.exists():
        raise ValueError(f"bag {bag} does not exist")
    out: dict[str, dict[str, Any]] = {}
    with Reader(bag) as reader:
        for conn in reader.connections:
            entry = out.setdefault(conn.topic, {"type": conn.msgtype, "count": 0,
                                                "hash": conn.digest, "qos": []})
            entry["count"] += conn.msgcount
            entry["qos"].extend(getattr(conn.ext, "offered_qos_profiles", []))
    return out


def topic_map(data: Mapping[str, TopicData], name: str, namespace: str = NAMESPACE) -> TopicData | None:
    """``data[name]`` with ``name`` resolved in ``namespace`` (None when absent or empty)."""
    entry = data.get(resolve_topic(name, namespace))
    return entry if entry is not None and len(entry) else None
