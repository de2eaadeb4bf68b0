"""Writing a rosbag2 bag of the stack with ``rosbags`` (no rclpy import; DESIGN section 7).

Format version 9, MCAP by default, sqlite3 on request. The CDR bytes an rclpy ``raw=True``
subscription hands over go into the bag unchanged; message definitions and type hashes come from
:func:`~pantograph_control.bag_types.make_typestore`, so a real ``ros2 bag info`` / ``ros2 bag
play`` accepts the bag. Timestamps in integer ns.
"""
from __future__ import annotations

import os
import pathlib
from typing import Any, Sequence


from .bag_types import STORAGES, contract_qos, make_typestore

__all__ = ["BagWriter"]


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

