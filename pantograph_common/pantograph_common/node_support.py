"""Shared ROS 2 plumbing of the pantograph nodes, one import for all of them.

It lives in ``pantograph_kinematics`` because that package is the root of the stack's dependency
graph (DESIGN section 2: every other package of ours depends on it). This module holds the
polled subscription, the coroutine helpers, parameter descriptors, stamp ordering (stamps in ns)
and the /diagnostics helpers; it re-exports the QoS profiles and constants of
:mod:`~pantograph_common.node_qos` (DESIGN section 4) and the executor loop of
:mod:`~pantograph_common.node_spinning` (DESIGN section 7), so that
``from pantograph_common.node_support import X`` serves every node.
"""
from __future__ import annotations

import math
from typing import Callable, Iterable

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from .node_qos import (CONTROL_QOS, DEFAULT_QOS, JOINT_NAMES, LATCHED_QOS, LOOP_QOS,  # noqa: F401
                       MAX_JOINT_ANGLE, NAMESPACE, STREAM_QOS, WATCH_QOS, keep_last)
from .node_spinning import (EXECUTORS, ProcessScheduling, SliceSpinner, StopFlag,  # noqa: F401
                            apply_thread_priority, freeze_garbage_collector, make_executor,
                            node_main, on_simulated_time, run_node, scheduling_of, spin_nodes)
from .text import plain  # noqa: F401  (re-exported for the nodes)



class PolledSubscription:
    """A subscription that no executor dispatches: its node takes from it at its own pace.

    For a node that only needs to know whether a stream still comes (the generator's watch on
    ``joint_states``): a callback per message costs an executor event per message however little
    it does, at 1 kHz more than the node's own work. rclpy has no public take (rclcpp has
    ``Subscription::take``), so this makes rclpy's own subscription handle and takes raw CDR with
    the call its executors use (``Executor._take_subscription``); the subscription is not in the
    node's list, so no executor sees it. With :data:`WATCH_QOS` (keep-last, depth 1) the reader
    holds at most the newest sample between takes. Destroy it before its node (:meth:`destroy`).
    """

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)  # imports the type support
        self.msg_type = msg_type
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                               qos.get_c_qos_profile())
        self.topic_name = self._handle.get_topic_name()

    def take_all(self) -> int:
        """How many messages came since the last call (at most the depth: older ones are gone)."""
        taken = 0
        with self._handle:
            while self._handle.take_message(self.msg_type, True) is not None:
                taken += 1
        return taken

    def get_publisher_count(self) -> int:
        with self._handle:
            return self._handle.get_publisher_count()

    def destroy(self) -> None:
        self._handle.destroy_when_not_in_use()


def float_range(low: float, high: float, step: float = 0.0) -> FloatingPointRange:
    return FloatingPointRange(from_value=float(low), to_value=float(high), step=float(step))


def describe(
    description: str,
    low: float | None = None,
    high: float | None = None,
    integer: bool = False,
    read_only: bool = False,
    additional_constraints: str = "",
) -> ParameterDescriptor:
    """Return a ParameterDescriptor with an optional numeric range (checked by rclpy)."""
    descriptor = ParameterDescriptor(
        description=description, read_only=read_only, additional_constraints=additional_constraints
    )
    if low is not None and high is not None:
        if integer:
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=1)]
        else:
            descriptor.floating_point_range = [float_range(low, high)]
    return descriptor


def parameter_values(node: Node) -> dict:
    """Every declared parameter of ``node`` by name (rclpy has no public call for all of them)."""
    return {name: parameter.value for name, parameter in node._parameters.items()}


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def stamp_ns(stamp) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds.

    ``rclpy.time.Time.from_msg`` raises for ``sec < 0`` (a valid int32 on the wire), which would
    take a callback -- and in one process the whole stack -- down; this cannot raise, and the
    callers refuse a negative result like any other out-of-order stamp.
    """
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class StampSequence:
    """Order the stamps of one input stream.

    Orders the stamps of one input stream (joint_states for the observer, state_estimate for the
    controller): each stamp is classified against the last accepted one.

    - ``"repeat"``: the same stamp again (the lockstep simulator asking again);
    - ``"invalid"``: negative, or older than the last (out of order): drop it;
    - ``"restart"``: take it, and re-initialise whatever assumed continuity. Either the stamp is
      more than ``restart_gap`` older (the clock restarted: a new simulator, ROS time stepped back)
      or newer (a stall, a clock step forward, a stray far-future stamp) than the last, or it is
      the ``restart_run``-th older stamp in a row, each newer than the one before (a clock that
      restarted less than ``restart_gap`` ago, e.g. a simulator restarted 0.8 s into its run, or
      the genuine stream after a stray far-future stamp). A single out-of-order stamp is dropped;
      a stray stamp can never stall the stream for more than ``restart_run`` messages;
    - ``"next"``: the normal case.

    ``accept(ns)`` records a stamp that was taken. No clock is consulted: in lockstep the stamps
    are simulated time while the node's clock is the system's.
    """

    def __init__(self, restart_gap: float = 1.0, restart_run: int = 5) -> None:
        self.restart_gap_ns = int(restart_gap * 1e9)
        self.restart_run = restart_run
        self.last_ns: int | None = None
        self._old_run = 0
        self._last_old_ns = -1

    def classify(self, ns: int) -> str:
        last = self.last_ns
        if ns < 0:
            return "invalid"
        if last is None:
            return "next"
        if ns == last:
            return "repeat"
        if ns < last:
            if last - ns > self.restart_gap_ns:
                return "restart"
            self._old_run = self._old_run + 1 if ns > self._last_old_ns else 1
            self._last_old_ns = ns
            return "restart" if self._old_run >= self.restart_run else "invalid"
        return "restart" if ns - last > self.restart_gap_ns else "next"

    def accept(self, ns: int) -> None:
        self.last_ns = ns
        self._old_run = 0
        self._last_old_ns = -1


def publish_diagnostics(node: Node, publisher, status) -> None:
    """Publish ``status`` (a DiagnosticStatus) on ``publisher`` in an array stamped now."""
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(array)


def log_report(logger, line: tuple[str, str] | None) -> None:
    """Log a :class:`~pantograph_common.loop_health.ThrottledReport` line: WARN or INFO."""
    # one call site per severity: rclpy refuses another severity from the same line
    if line is not None and line[0] == "warn":
        logger.warning(line[1])
    elif line is not None:
        logger.info(line[1])


def count_unordered(order: str, counters: dict, publish: Callable, last) -> None:
    """Count an input whose stamp :class:`StampSequence` did not take.

    Count an input whose stamp :class:`StampSequence` did not take (``order`` "repeat" or
    "invalid"): a repeat is answered with ``last`` (``publish(last)``), an invalid one dropped.
    """
    if order == "repeat":
        counters["repeated_stamps"] += 1
        publish(last)
    else:
        counters["dropped_old_stamps"] += 1
