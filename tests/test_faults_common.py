"""Shared rig of the fault-injection tests (issue 9; RELIABILITY.md). No tests of its own.

The fault tests run the stack's nodes in the test process on one EventsExecutor, spun from the
test thread (``Rig.spin``), with the simulator in lockstep where a deterministic loop is wanted:
the driver then ticks only when the command for its newest ``joint_states`` arrives, so a test
can act as the controller, inject a bad message between two ticks and see exactly which tick it
affected. /diagnostics are checked as published: ``Rig.diagnostics`` triggers the node's own
publishing function (the one its timer calls) and returns the key/values of the status the probe
node received on ``/diagnostics``.

Only tests that need a SIGKILL start processes (test_faults_kill.py, test_faults_shutdown.py).
"""
from __future__ import annotations

import contextlib
import os
import time
from typing import Any, Callable, Iterator

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import VoltageCommand

from pantograph_control.bringup import default_params_file
from pantograph_common.node_support import DEFAULT_QOS, LOOP_QOS, NAMESPACE

PARAMS_FILE = default_params_file()
CLI = ["--ros-args", "--params-file", str(PARAMS_FILE)]
#: Counter names that mean "bad input refused" (any node): a refused input must raise one of them.
REFUSAL_WORDS = ("refus", "reject", "drop", "invalid", "malformed", "error")


def params(**values: Any) -> list[Parameter]:
    """Parameter overrides for a node constructor."""
    return [Parameter(name, value=value) for name, value in values.items()]


def refusal_total(values: dict[str, str]) -> int:
    """Sum of the integer diagnostics counters whose name says an input was refused."""
    total = 0
    for key, value in values.items():
        if any(word in key for word in REFUSAL_WORDS):
            try:
                total += int(value)
            except ValueError:
                continue
    return total


class Rig:
    """In-process nodes plus a probe node on one EventsExecutor spun from the test thread."""

    def __init__(self) -> None:
        self.probe: Node = rclpy.create_node(f"fault_probe_{os.getpid()}", namespace=NAMESPACE)
        from rclpy.experimental import EventsExecutor

        self.executor = EventsExecutor()
        self.executor.add_node(self.probe)
        self.nodes: dict[str, Node] = {}
        self._diagnostics: dict[str, dict[str, str]] = {}
        self._levels: dict[str, int] = {}
        self._messages: dict[str, str] = {}
        self.probe.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                       DEFAULT_QOS)
        self._clients: dict[str, Any] = {}

    # ------------------------------------------------------------------ nodes
    def add(self, key: str, node: Node) -> Node:
        self.nodes[key] = node
        self.executor.add_node(node)
        return node

    def remove(self, key: str) -> None:
        """Stop a node (its ``on_shutdown``/``close`` first) and destroy it.

        The executor is replaced by a fresh one: events it still queues for the node must not reach
        it after its destruction (the EventsExecutor would raise InvalidHandle).
        """
        from rclpy.experimental import EventsExecutor

        node = self.nodes.pop(key)
        for other in [self.probe, node, *self.nodes.values()]:
            self.executor.remove_node(other)
        self.executor.shutdown()
        self.executor = EventsExecutor()
        for other in [self.probe, *self.nodes.values()]:
            self.executor.add_node(other)
        hook = getattr(node, "on_shutdown", None) or getattr(node, "close", None)
        if hook is not None:
            hook()
        node.destroy_node()

    def close(self) -> None:
        self.executor.remove_node(self.probe)
        for node in self.nodes.values():
            self.executor.remove_node(node)
        self.executor.shutdown()
        # the driver first (0 V), as bringup does
        for key in sorted(self.nodes, key=lambda k: k not in ("sim", "driver")):
            node = self.nodes.pop(key)
            hook = getattr(node, "on_shutdown", None) or getattr(node, "close", None)
            if hook is not None:
                hook()
            node.destroy_node()
        self.probe.destroy_node()

    # ------------------------------------------------------------------ spinning
    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    # ------------------------------------------------------------------ services and actions
    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.probe.create_client(srv_type, name)
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the answer of {name}")
        return future.result()

    # ------------------------------------------------------------------ diagnostics
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self._diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
            level = status.level
            self._levels[status.name] = (int.from_bytes(level, "little")
                                         if isinstance(level, bytes) else int(level))
            self._messages[status.name] = status.message

    def diagnostics(self, key: str) -> tuple[dict[str, str], int, str]:
        """Fresh (values, level, message) of node ``key``'s status on /diagnostics."""
        node = self.nodes[key]
        prefix = node.get_fully_qualified_name() if key != "recorder" else node.get_name()
        for name in [n for n in self._diagnostics if n.startswith(prefix)]:
            del self._diagnostics[name]
        publish = getattr(node, "publish_diagnostics", None) or getattr(node,
                                                                        "_publish_diagnostics")
        publish()
        found: list[str] = []

        def received() -> bool:
            found[:] = [n for n in self._diagnostics if n.startswith(prefix)]
            return bool(found)

        self.spin_until(received, 5.0, f"/diagnostics of {prefix}")
        name = found[0]
        return self._diagnostics[name], self._levels[name], self._messages[name]


class FakeController:
    """Answers each joint_states with ``voltage`` (or nothing when ``answer`` is False)."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.pub = rig.probe.create_publisher(VoltageCommand, "cmd_voltage", LOOP_QOS)
        self.states: list[JointState] = []
        self.voltage = [2.0, -2.0]
        self.answer = True
        rig.probe.create_subscription(JointState, "joint_states", self._on_joint_states, LOOP_QOS)

    def _on_joint_states(self, msg: JointState) -> None:
        # a lockstep tick the driver publishes again (nobody answered yet) is not a new tick
        if not self.states or msg.header.stamp != self.states[-1].header.stamp:
            self.states.append(msg)
        if self.answer:
            self.send(self.voltage, msg.header.stamp)

    def send(self, voltage, stamp) -> None:
        command = VoltageCommand()
        command.header.stamp = stamp
        command.voltage = [float(v) for v in voltage]
        self.pub.publish(command)

    @property
    def last(self) -> JointState:
        return self.states[-1]

    def ticks(self, n: int, timeout: float = 10.0) -> list[JointState]:
        """Spin until ``n`` more joint_states arrived; return them."""
        start = len(self.states)
        self.rig.spin_until(lambda: len(self.states) >= start + n, timeout, f"{n} joint_states")
        return self.states[start:start + n]


@contextlib.contextmanager
def memory_cap(extra_gib: float = 2.0) -> Iterator[None]:
    """Cap this process's address space at its current size + ``extra_gib`` while the block runs.

    An allocation the machine cannot back then fails at once with MemoryError instead of being
    overcommitted and ending in the kernel's OOM killer (this machine is shared).
    """
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as f:
        size = int(f.read().split()[0]) * resource.getpagesize()
    cap = size + int(extra_gib * 2 ** 30)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def truncated_cdr(message, keep: int) -> bytes:
    """Return the CDR bytes of ``message`` cut to ``keep`` bytes.

    A wrongly sized array on the wire: fixed-size arrays carry no length in CDR, so the
    publisher-side check is the only one.
    """
    from rclpy.serialization import serialize_message

    return serialize_message(message)[:keep]


def stamp_msg(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


__all__ = ["CLI", "PARAMS_FILE", "Rig", "FakeController", "memory_cap", "params", "refusal_total",
           "truncated_cdr",
           "stamp_msg", "LOOP_QOS", "DEFAULT_QOS"]


def tell_end_effector(rig: Rig, generator, xy: tuple[float, float] = (0.1524, 0.1524)) -> None:
    """Play the ik for a trajectory generator running alone.

    Publish ``end_effector`` until the generator knows where the end effector is (it refuses a path
    before that).
    """
    from geometry_msgs.msg import PointStamped

    pub = rig.probe.create_publisher(PointStamped, "end_effector", DEFAULT_QOS)
    msg = PointStamped()
    msg.point.x, msg.point.y = xy

    def known() -> bool:
        pub.publish(msg)
        return generator.measured is not None

    rig.spin_until(known, 5.0, "the generator to receive end_effector")
