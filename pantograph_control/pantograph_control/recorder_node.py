"""Node ``recorder``: writes the stack's topics to a rosbag2 bag (DESIGN sections 4 and 7).

The rosbag2 recorder (``ros2 bag record``) is not on PyPI, so this node does its job with
``rosbags``: every recorded topic has an rclpy subscription with ``raw=True``, whose CDR bytes go
unchanged into a :class:`pantograph_control.bag.BagWriter` (rosbag2 format 9, MCAP by default,
sqlite3 with ``storage:=sqlite3``); nothing is deserialised on the hot path. The bag carries each
type's full message definition and RIHS01 hash from a Jazzy typestore with our interfaces
registered from their installed text, and the QoS the publishers offer (read from the graph when a
topic's first message arrives), so a real ``ros2 bag info`` / ``ros2 bag play`` accepts it.

Lossless at the control rate: subscriptions are reliable with a deep queue (``depth``, default
1000 messages = 1 s at 1 kHz), so a slow executor turn never drops a message; at shutdown
(:meth:`RecorderNode.close`, called by ``run_node`` on SIGINT and SIGTERM) the messages still
queued in the middleware are taken and written before the bag is finalised.

Parameters: the schema ``parameters/recorder_node.yaml`` (README "Node parameters"), all
read-only (read once, when the bag is opened).
Topics whose type is known (:data:`pantograph_control.bag.STACK_TOPICS`) are subscribed at once;
others when they appear in the graph. Messages are stamped with the node's clock at reception
(system time, or ``/clock`` with ``use_sim_time``), as ``ros2 bag record`` does.
"""
from __future__ import annotations

import datetime
import importlib
import threading
import time
from typing import Any, Callable, Iterable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pantograph_common.node_support import DEFAULT_QOS, NAMESPACE, run_node
from pantograph_common.parameter_schema import (Schema, declare as declare_schema,
                                                    package_schema)

from .bag import STACK_TOPICS, BagWriter, contract_qos, make_typestore, resolve_topic

__all__ = ["RecorderNode", "DEFAULT_TOPICS", "default_bag_path", "recorder_node_schema", "main"]

#: Topics recorded by default: every topic of the stack (DESIGN section 4).
DEFAULT_TOPICS: tuple[str, ...] = tuple(STACK_TOPICS)
#: Topics ``record_all`` leaves out (ROS infrastructure, not data).
IGNORED_WITH_ALL = frozenset({"/rosout", "/parameter_events"})


def default_bag_path() -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` (the name ``ros2 bag record`` picks)."""
    return datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def recorder_node_schema() -> Schema:
    """Return the recorder's parameters (``parameters/recorder_node.yaml``)."""
    return package_schema(__package__, "recorder_node")


def _message_class(msgtype: str):
    """Return the rclpy message class of ``pkg/msg/Name``.

    ValueError when it cannot be imported.
    """
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise ValueError(f"bad message type name {msgtype!r} (expected package/msg/Name)")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"message type {msgtype} is not importable in this environment") from None


def _to_bag_qos(profile: Any):
    """Rclpy QoSProfile (as offered by a publisher, from the graph) -> rosbags Qos."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def enum(kind, policy):
        name = getattr(policy, "name", str(policy)).upper()
        return kind.__members__.get(name, kind.UNKNOWN)

    def duration(value) -> QosTime:
        ns = int(getattr(value, "nanoseconds", 0))
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(enum(QosHistory, profile.history), int(profile.depth),
               enum(QosReliability, profile.reliability), enum(QosDurability, profile.durability),
               duration(profile.deadline), duration(profile.lifespan),
               enum(QosLiveliness, profile.liveliness),
               duration(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    """The recorder; see the module docstring.

    Keyword arguments override the parameters (for embedding, e.g. in bringup): ``path``,
    ``topics``, ``storage``, ``record_all`` (validated by the schema as any override). In-process
    use: spin it in any executor, then call :meth:`close` (after the executor stopped spinning it)
    to finalise the bag; :attr:`counts` gives the messages written per topic.
    """

    def __init__(self, path: str | None = None, topics: Sequence[str] | None = None,
                 storage: str | None = None, record_all: bool | None = None,
                 node_name: str = "recorder", **kwargs: Any) -> None:
        given = {"path": path, "topics": list(topics) if topics is not None else None,
                 "storage": storage,
                 "record_all": record_all}
        kinds = {"path": Parameter.Type.STRING, "topics": Parameter.Type.STRING_ARRAY,
                 "storage": Parameter.Type.STRING, "record_all": Parameter.Type.BOOL}
        overrides = [Parameter(name, kinds[name], value) for name,
                     value in given.items() if value is not None]
        kwargs["parameter_overrides"] = list(kwargs.get("parameter_overrides") or ()) + overrides
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        values = declare_schema(self, recorder_node_schema())  # ValueError with the reasons
        param = self.get_parameter
        storage = values["storage"]
        path = values["path"] or default_bag_path()
        topic_list = list(values["topics"])
        self.record_all = bool(values["record_all"])
        self.depth = int(values["depth"])
        self.typestore = make_typestore()
        self.topics = list(dict.fromkeys(resolve_topic(t, NAMESPACE) for t in topic_list))
        if not self.topics and not self.record_all:
            raise ValueError("nothing to record: topics is empty and record_all is false")
        self.writer = BagWriter(path, storage=storage, typestore=self.typestore)
        self.bag_path = self.writer.path
        self.storage = storage
        self._rec_lock = threading.Lock()
        self._rec_closed = False
        self._recorded_subs: dict[str, Any] = {}
        self._rec_types: dict[str, str] = {}
        self._rec_pending: set[str] = set()
        self._rec_warned: set[str] = set()
        self._rec_matched: dict[str, int] = {}
        self._rec_lost: dict[str, int] = {}
        self.dropped_after_close = 0
        if self.get_parameter("use_sim_time").value:
            clock = self.get_clock()
            self._rec_now_ns: Callable[[], int] = lambda: clock.now().nanoseconds
        else:
            self._rec_now_ns = time.time_ns  # ROS time without /clock is the system time
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        for topic in self.topics:
            msgtype = STACK_TOPICS.get(topic)
            if msgtype is None:
                self._rec_pending.add(topic)
            else:
                self._subscribe(topic, msgtype)
        if self._rec_pending or self.record_all:
            self._discover()
            self._rec_discovery_timer = self.create_timer(
                param("discovery_period").value, self._discover, clock=steady)
        period = float(param("diagnostics_period").value)
        self._rec_diagnostics = None
        if period > 0.0:
            self._rec_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics",
                                                          DEFAULT_QOS)
            self.create_timer(period, self.publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"recording {len(self._recorded_subs)} topic(s)"
            f"{f' (+{len(self._rec_pending)} awaited)' if self._rec_pending else ''}"
            f"{' and every new topic' if self.record_all else ''} to {self.bag_path} ({storage})")

    # ------------------------------------------------------------------ public API
    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far (topics that received nothing are absent)."""
        with self._rec_lock:
            return dict(self.writer.counts)

    @property
    def subscribed(self) -> dict[str, str]:
        """Topic -> type of every topic with a subscription."""
        return dict(self._rec_types)

    @property
    def matched(self) -> dict[str, int]:
        """Topic -> number of publishers matched to its subscription (middleware events)."""
        return dict(self._rec_matched)

    @property
    def lost(self) -> dict[str, int]:
        """Topic -> messages the middleware reported lost (0 everywhere when lossless)."""
        return dict(self._rec_lost)

    @property
    def closed(self) -> bool:
        return self._rec_closed

    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus ``recorder``.

        Per topic the messages written, publishers matched and messages lost; WARN when any was
        lost.
        """
        if self._rec_diagnostics is None or self._rec_closed:
            return
        counts = self.counts
        lost = sum(self._rec_lost.values())
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if lost else DiagnosticStatus.OK,
            name=f"{self.get_name()}", hardware_id=str(self.bag_path),
            message=(f"{sum(counts.values())} messages to {self.bag_path}"
                     + (f", {lost} lost" if lost else "")))
        for topic in sorted(self._rec_types):
            status.values.append(KeyValue(key=f"count {topic}", value=str(counts.get(topic, 0))))
            status.values.append(KeyValue(key=f"publishers {topic}",
                                          value=str(self._rec_matched.get(topic, 0))))
            if self._rec_lost.get(topic):
                status.values.append(KeyValue(key=f"lost {topic}",
                                              value=str(self._rec_lost[topic])))
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._rec_diagnostics.publish(array)

    def close(self) -> dict[str, int]:
        """Take what the middleware still queues, finalise the bag, return the counts.

        Idempotent.
        """
        with self._rec_lock:
            if self._rec_closed:
                return dict(self.writer.counts)
            drained = self._drain()
            self._rec_closed = True
            self.writer.close()
            counts = dict(self.writer.counts)
        for sub in list(self._recorded_subs.values()):
            try:
                self.destroy_subscription(sub)
            except Exception:  # noqa: BLE001 - node already being destroyed
                pass
        self._recorded_subs.clear()
        total = sum(counts.values())
        summary = ", ".join(f"{t}: {n}" for t, n in sorted(counts.items())) or "nothing"
        self.get_logger().info(f"bag {self.bag_path} closed: {total} messages "
                               f"({drained} taken at shutdown); {summary}")
        return counts

    def on_shutdown(self) -> None:
        """Finalise the bag (``run_node`` calls it on SIGINT/SIGTERM)."""
        self.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()

    # ------------------------------------------------------------------ subscriptions
    def _offered_qos(self, topic: str) -> list[Any]:
        infos = self.get_publishers_info_by_topic(topic)
        return [_to_bag_qos(info.qos_profile) for info in infos]

    def _subscription_qos(self, topic: str) -> QoSProfile:
        """Reliable unless a publisher is best effort.

        Transient local if every publisher is (rosbag2's adaptive choice); the contract QoS when no
        publisher is known yet.
        """
        infos = self.get_publishers_info_by_topic(topic)
        if infos:
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for i in infos)
        else:
            c = contract_qos(topic)
            reliable = c.reliability.name == "RELIABLE"
            latched = c.durability.name == "TRANSIENT_LOCAL"
        return QoSProfile(
            depth=self.depth, history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _subscribe(self, topic: str, msgtype: str) -> bool:
        if msgtype not in self.typestore.fielddefs:
            self._warn_once(topic,
                            f"not recording {topic}: type {msgtype} is unknown to the typestore")
            return False
        try:
            cls = _message_class(msgtype)
        except ValueError as exc:
            self._warn_once(topic, f"not recording {topic}: {exc}")
            return False
        self._rec_types[topic] = msgtype
        self._rec_matched[topic] = 0
        self._rec_lost[topic] = 0

        def on_matched(status) -> None:
            self._rec_matched[topic] = int(status.current_count)

        def on_lost(status) -> None:
            self._rec_lost[topic] += int(status.total_count_change)
            self._warn_once(f"lost:{topic}", f"{topic}: the middleware reports lost messages "
                            f"({self._rec_lost[topic]} so far)")

        events = SubscriptionEventCallbacks(matched=on_matched, message_lost=on_lost)
        self._recorded_subs[topic] = self.create_subscription(
            cls, topic, self._callback(topic, msgtype), self._subscription_qos(topic), raw=True,
            event_callbacks=events)
        return True

    def _callback(self, topic: str, msgtype: str) -> Callable[[bytes], None]:
        writer, lock, now = self.writer, self._rec_lock, self._rec_now_ns

        def on_message(data: bytes) -> None:
            stamp = now()
            with lock:
                if self._rec_closed:
                    self.dropped_after_close += 1
                    return
                if not writer.has_topic(topic):
                    self._add_topic(topic, msgtype)
                writer.write_raw(topic, stamp, data)

        return on_message

    def _add_topic(self, topic: str, msgtype: str) -> None:
        """Bag connection of ``topic`` with the QoS its publishers offer (first message)."""
        infos = self.get_publishers_info_by_topic(topic)
        want = self.writer.type_hash(msgtype)
        for info in infos:
            got = str(info.topic_type_hash)
            if got.startswith("RIHS01_") and got != want:
                self._warn_once(f"hash:{topic}", f"{topic}: publisher {info.node_name} offers "
                                f"{msgtype} with hash {got}, the typestore has {want}")
        qos = [_to_bag_qos(i.qos_profile) for i in infos] or [contract_qos(topic)]
        self.writer.add_topic(topic, msgtype, qos)

    def _drain(self) -> int:
        """Take every message still queued in the subscriptions (called with the lock held)."""
        n = 0
        for topic, sub in self._recorded_subs.items():
            msgtype = self._rec_types[topic]
            while True:
                try:
                    taken = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # noqa: BLE001 - subscription already gone
                    break
                if taken is None:
                    break
                data = taken[0] if isinstance(taken, tuple) else taken
                if data is None:
                    break
                if not self.writer.has_topic(topic):
                    self._add_topic(topic, msgtype)
                self.writer.write_raw(topic, self._rec_now_ns(), data)
                n += 1
        return n

    def _discover(self) -> None:
        """Subscribe to awaited (and, with record_all, new) topics that appeared in the graph."""
        if self._rec_closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded_subs:
                continue
            if topic not in self._rec_pending and not (self.record_all
                                                       and topic not in IGNORED_WITH_ALL):
                continue
            if len(types) != 1:
                self._warn_once(topic, f"not recording {topic}: several types {types}")
                continue
            msgtype = STACK_TOPICS.get(topic, types[0])
            if self._subscribe(topic, msgtype):
                self._rec_pending.discard(topic)
                self.get_logger().info(f"recording {topic} ({msgtype})")

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._rec_warned:
            self._rec_warned.add(key)
            self.get_logger().warning(text)


def main(args: Iterable[str] | None = None) -> int:
    """``ros2 run pantograph_control recorder [--ros-args -p path:=... -p storage:=sqlite3]``."""
    return run_node(RecorderNode, args=list(args) if args is not None else None)


if __name__ == "__main__":
    raise SystemExit(main())
