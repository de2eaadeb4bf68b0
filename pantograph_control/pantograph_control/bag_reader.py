"""Reading a rosbag2 bag into numpy arrays (no rclpy import).

Every topic as a :class:`TopicData` of receive times, header stamps and each numeric field (arrays
of fixed length as 2-D columns), for the analysis and identification tools; the bag's summary from
its metadata. Times in s, everything else in the message's units.
"""
from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .bag_types import make_typestore

__all__ = ["TopicData", "bag_summary", "read_bag"]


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
            raise KeyError(f"{self.topic} has no field {name!r}; "
                           f"fields: {sorted(self.fields)}") from None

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
    the characters, length) or ``"strs"`` (a list of (offset, length)); checks are (offset, value)
    of every length prefix read: messages of the same size whose prefixes have the same values have
    the same layout (the walk reads nothing else). Sequences and arrays of messages are walked but
    not flattened. Raises _Unsupported for types the walk does not know (wstring, big endian).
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
                        leaves.append((key, kind, [] if kind == "strs" else pos,
                                       0 if kind == "strs" else -1))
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
                chars = np.ascontiguousarray(
                    rows[:, offset:offset + count]).view(f"S{count}")[:, 0]
                out[key] = np.array([c.decode(errors="replace") for c in chars.tolist()],
                                    dtype=object)
        elif kind == "strs":
            cols = []
            for off, length in offset:
                if length == 0:
                    cols.append([""] * n)
                else:
                    chars = np.ascontiguousarray(
                        rows[:, off:off + length]).view(f"S{length}")[:, 0]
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
    """Return the numeric and string leaves of a rosbags message, by dotted name.

    Sequences of messages are skipped: keep the messages for those. The slow path, for what
    :func:`_cdr_layout` refuses.
    """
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
