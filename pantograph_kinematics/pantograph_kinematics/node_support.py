"""Shared ROS 2 plumbing of the pantograph nodes: QoS of the interface contract, the executor loop.

This is the one place with ROS imports that every node package uses. It lives in
``pantograph_kinematics`` because that package is the root of the stack's dependency graph
(DESIGN section 2: every other package of ours depends on it), so no sixth package is needed.

QoS (DESIGN section 4): every topic is reliable, so a default ``ros2 topic echo`` or ``ros2 bag
record`` sees everything. Publishers of the streams (the loop topics, ``/clock``, ``end_effector``,
``reference/ee``, ``reference/preview``) keep one second of history (:data:`STREAM_QOS`), so a
recorder starved of CPU for up to a second gets every message repaired; subscribers keep a smaller
queue (:data:`LOOP_QOS`, :data:`DEFAULT_QOS`); ``path`` is transient local.

Executor (DESIGN section 7): the EventsExecutor keeps 1 kHz loops in time here, but its ``spin()``
without a timeout spins at 100 % CPU, runs no callback and ignores SIGTERM. ``spin_nodes`` spins it
a slice at a time (:class:`SliceSpinner`) in a loop and stops on SIGINT/SIGTERM explicitly.
"""
from __future__ import annotations

import gc
import math
import signal
import sys
import threading
import time
from typing import Callable, Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from .realtime_scheduling import BudgetWatch, Scheduling, process_cpu_time, realtime_budget, set_fifo_priority, set_normal
from .text import plain  # noqa: F401  (re-exported for the nodes)

NAMESPACE = "/pantograph"
JOINT_NAMES = ("servo_a", "servo_b")
#: Largest plausible joint angle in a message [rad]: beyond half a turn a message is corrupted, not
#: a pose of the linkage (its joints stay within +-1.2 rad); the nodes drop and count such input.
MAX_JOINT_ANGLE = math.pi

#: Publishers of every recorded stream: joint_states, state_estimate, cmd_voltage, reference/joints,
#: controller/state, /clock, end_effector, reference/ee, reference/preview. A reliable writer
#: repairs a subscriber's gap only from its history, so the history bounds how long the recorder
#: (or any subscriber) may be starved -- its whole process stopped by a busy machine, middleware
#: threads included -- without losing a message: depth 1000 = 1 s at 1 kHz, 4 s at 250 Hz.
#: Measured (bench/bench_recorder.py --stall 0.5, every topic at 1 kHz): depth 100 lost 363 of
#: 10 000 per topic, depth 1000 none. Keep-last never blocks the publisher.
STREAM_QOS = QoSProfile(
    depth=1000,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Subscriptions to the loop topics (joint_states, state_estimate, cmd_voltage, reference/joints,
#: controller/state). Depth 100 (0.1 s at 1 kHz) of queue in the subscriber; depth 10 lost samples
#: under load (measured).
LOOP_QOS = QoSProfile(
    depth=100,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: The nodes' own subscriptions to the per-tick streams (the observer's and the ik's joint_states,
#: the controller's state_estimate, the driver's cmd_voltage): best effort, so a loop node takes
#: what is there and never waits for the repair of an old sample, which is worth nothing to a
#: control law (a stale command is refused by the driver anyway). The writers stay reliable (a
#: recorder or ``ros2 topic echo`` subscribes reliably and gets everything). It also avoids a late
#: joiner's wait: a reliable reader created while a writer with a long history (STREAM_QOS) is
#: publishing got nothing until that history had turned over once (1000 samples; in lockstep, where
#: the driver repeats a tick every 20 ms, 33-36 s in 5 of 17 main-job experiments, measured). In one
#: process delivery is lossless either way.
CONTROL_QOS = QoSProfile(
    depth=100,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: A stream a node only watches for whether it still comes (:class:`PolledSubscription`): the
#: newest sample only, best effort as :data:`CONTROL_QOS`.
WATCH_QOS = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: /diagnostics and linkage_markers (publishers and subscribers), and the subscriptions to
#: end_effector, reference/ee and the generator's path_in.
DEFAULT_QOS = QoSProfile(
    depth=10,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: The path being followed: a late subscriber still gets it.
LATCHED_QOS = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

EXECUTORS = ("events", "single_threaded")


def make_executor(kind: str = "events"):
    """Return an executor by name: ``events`` (default, the lighter per tick) or ``single_threaded``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single_threaded":
        return rclpy.executors.SingleThreadedExecutor()
    raise ValueError(f"unknown executor {kind!r}; choose one of {EXECUTORS}")


def freeze_garbage_collector() -> None:
    """Collect once, then exempt every object alive now from the cyclic garbage collector.

    A full collection walks every tracked object: after the imports of SciPy, python-control and
    CasADi and a stack's nodes that is hundreds of thousands, and a collection stalls the process
    (its control loop) for 20-90 ms at a random tick (measured in a one-process stack at 500 Hz).
    Called once the nodes are built, before they spin: later collections only walk what the loop
    allocates since. Objects alive now are still freed by reference counting when released; only
    reference cycles among them stay (``gc.freeze``)."""
    gc.collect()
    gc.freeze()


def on_simulated_time(node: Node) -> bool:
    """Whether ``node`` runs on simulated time: ``use_sim_time``, or the lockstep simulator."""
    return bool((node.has_parameter("use_sim_time") and node.get_parameter("use_sim_time").value)
                or (node.has_parameter("mode") and node.get_parameter("mode").value == "lockstep"))


def scheduling_of(node: Node) -> str:
    """What :func:`apply_thread_priority` gave ``node``'s process, for its /diagnostics."""
    return getattr(node, "scheduling", "normal")


class ProcessScheduling:
    """This process's real-time scheduling, as :func:`apply_thread_priority` set it, and its watch on
    the kernel's real-time budget (:class:`~pantograph_kinematics.realtime_scheduling.BudgetWatch`):
    the spin loops call :meth:`poll`; once the process takes too much CPU for SCHED_FIFO it goes back
    to the normal scheduler, with a WARN and the figure, for good. Every node that asked keeps the
    current outcome's text in ``scheduling`` (its /diagnostics show it)."""

    def __init__(self, result: Scheduling, nodes: Sequence[Node]) -> None:
        self.result = result
        self._first = list(nodes)
        self.nodes = list(nodes)
        self.budget = realtime_budget() if result.applied else None
        self._watch = BudgetWatch(self.budget) if self.budget is not None else None
        self._show()

    @property
    def applied(self) -> bool:
        return self.result.applied

    @property
    def text(self) -> str:
        return self.result.text

    def adopt(self, nodes: Sequence[Node]) -> None:
        """Nodes built later in this process show the outcome too (the main job's, per experiment:
        those of the experiment before are gone)."""
        self.nodes = self._first + list(nodes)
        self._show()

    def _show(self) -> None:
        for node in self.nodes:
            node.scheduling = self.result.text

    def poll(self, now: float | None = None) -> None:
        """At most one check a second of the process's CPU share; cheap otherwise."""
        if self._watch is None:
            return
        now = time.monotonic() if now is None else now
        if not self._watch.due(now):
            return
        share = self._watch.update(process_cpu_time(), now)
        if share is None:
            return
        self.result = self.result.give_up(share, self.budget)
        self._watch = None
        self._show()
        if self.nodes:
            self.nodes[0].get_logger().warning(f"real-time scheduling: {self.result.text}")

    def release(self) -> None:
        """The normal scheduler again (what follows runs without real-time priority)."""
        if self.result.applied:
            set_normal()
        self._watch = None


def apply_thread_priority(nodes: Sequence[Node]) -> ProcessScheduling | None:
    """Real-time scheduling for this process (:mod:`pantograph_kinematics.realtime_scheduling`):
    the highest ``thread_priority`` of ``nodes``, once they are built. None where no node asks for
    it, or where one runs on simulated time (lockstep runs as fast as it can: at SCHED_FIFO it would
    take the CPU from everything else, its recorder among them). Logged by the first node that
    asks (INFO, or WARN with the remedy when refused); the spin loop keeps polling the result
    (:meth:`ProcessScheduling.poll`)."""
    asking = [n for n in nodes if n.has_parameter("thread_priority") and n.get_parameter("thread_priority").value]
    if not asking or any(on_simulated_time(n) for n in nodes):
        return None
    result = set_fifo_priority(max(int(n.get_parameter("thread_priority").value) for n in asking))
    logger = asking[0].get_logger()
    if result.applied:
        logger.info(f"real-time scheduling: {result.text}")
    else:
        logger.warning(f"real-time scheduling: {result.text}; the loop competes with every other process for the CPU")
    return ProcessScheduling(result, asking)


class StopFlag:
    """Set by SIGINT/SIGTERM (or by anyone) to end ``spin_nodes``."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signal_name = ""

    def set(self, signal_name: str = "") -> None:
        self.signal_name = signal_name or self.signal_name
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def install_signal_handlers(self) -> None:
        """Make SIGINT and SIGTERM (and on Windows SIGBREAK, Ctrl-Break) set the flag (only possible
        from the main thread). Python accepts SIGINT and SIGTERM on Windows too, so a driver host
        on Windows (the Q2-USB's SDK) stops the same way."""
        if threading.current_thread() is not threading.main_thread():
            return
        for name in ("SIGINT", "SIGTERM", "SIGBREAK"):
            sig = getattr(signal, name, None)
            if sig is not None:
                signal.signal(sig, lambda signum, _frame: self.set(signal.Signals(signum).name))


class SliceSpinner:
    """Spins an executor a slice of ``period`` seconds at a time, every event of the slice in one
    call (:meth:`spin`).

    ``spin_once`` returns after each event, and the Python around each return (the caller's checks,
    rclpy's ``Context.ok``) costs more per event than a small callback.
    ``spin_until_future_complete`` runs many events in one call, but its timeout alone does not end
    it: the EventsExecutor looks at the deadline only when its queue is empty (rclpy 7.1,
    ``EventsQueue::RunUntil``), and a queue that never empties (lockstep; real time beyond the CPU)
    would keep it forever. So a steady-clock timer on ``node`` completes each slice's future: the
    executor stops after the event at hand. Call :meth:`destroy` before the node goes."""

    def __init__(self, executor, node: Node, period: float) -> None:
        from rclpy.clock import Clock, ClockType

        self.executor = executor
        self.period = float(period)
        self._node = node
        self._future = Future()
        self._timer = node.create_timer(self.period, self._end_slice, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _end_slice(self) -> None:
        if not self._future.done():
            self._future.set_result(True)

    def spin(self) -> None:
        """One slice: until the timer's next call (the timeout ends it when nothing is ready)."""
        self._future = Future()
        self.executor.spin_until_future_complete(self._future, timeout_sec=self.period)

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)


def spin_nodes(
    nodes: Sequence[Node],
    executor: str = "events",
    stop: StopFlag | None = None,
    until: Callable[[], bool] | None = None,
    period: float = 0.05,
) -> None:
    """Spin ``nodes`` in one executor until ``stop`` is set, ``until()`` is true or rclpy shuts down
    (checked every ``period`` s).

    A timeout on every spin avoids the EventsExecutor ``spin()`` trap (module docstring).
    """
    exe = make_executor(executor)
    for node in nodes:
        exe.add_node(node)
    stop = stop or StopFlag()
    freeze_garbage_collector()
    scheduling = apply_thread_priority(nodes)
    spinner = SliceSpinner(exe, nodes[0], period)
    try:
        while rclpy.ok() and not stop.is_set() and not (until and until()):
            spinner.spin()
            if scheduling is not None:
                scheduling.poll()
    finally:
        spinner.destroy()
        # the teardown that follows (the nodes' shutdown hooks, DDS entities, the context) runs
        # at normal priority: at SCHED_FIFO, Fast DDS's teardown waiting on another process's
        # shared-memory port could keep that process from the CPU it needs to answer
        if scheduling is not None:
            scheduling.release()
        for node in nodes:
            exe.remove_node(node)
        exe.shutdown()


def run_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Entry point body of a node executable: init, spin until SIGINT/SIGTERM, shut down cleanly.

    A node may define ``on_shutdown()`` (the driver puts the motors at 0 V there); it runs before
    the node is destroyed. A ``ValueError``/``RuntimeError`` raised while building the node (bad
    parameter, missing vendor SDK) is printed as one clear line and the process exits with 1.
    """
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = StopFlag()
    stop.install_signal_handlers()
    node = None
    code = 0
    try:
        node = node_factory()
        spin_nodes([node], executor=_executor_parameter(node), stop=stop)
    except (ValueError, RuntimeError) as exc:
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] error: {exc}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            shutdown_hook = getattr(node, "on_shutdown", None)
            if shutdown_hook is not None:
                shutdown_hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _executor_parameter(node: Node) -> str:
    if node.has_parameter("executor"):
        return node.get_parameter("executor").value
    return "events"


class PolledSubscription:
    """A subscription that no executor dispatches: its node takes from it at its own pace.

    For a node that only needs to know whether a stream still comes (the generator's watch on
    ``joint_states``): a callback per message costs an executor event per message however little
    it does, at 1 kHz more than the node's own work. rclpy has no public take (rclcpp has
    ``Subscription::take``), so this makes rclpy's own subscription handle and takes raw CDR with
    the call its executors use (``Executor._take_subscription``); the subscription is not in the
    node's list, so no executor sees it. With :data:`WATCH_QOS` (keep-last, depth 1) the reader
    holds at most the newest sample between takes. Destroy it before its node (:meth:`destroy`)."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)  # imports the type support
        self.msg_type = msg_type
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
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


async def sleep_for(node: Node, seconds: float) -> None:
    """Await ``seconds`` of ``node``'s time without blocking the executor (in an action's coroutine)."""
    future = Future()
    timer = node.create_timer(seconds, lambda: future.done() or future.set_result(True))
    try:
        await future
    finally:
        timer.cancel()
        node.destroy_timer(timer)


async def in_thread(node: Node, function: Callable[[], object], poll: float, name: str = "worker"):
    """Run ``function`` in a thread while the executor goes on (polled every ``poll`` s of node
    time); its result, or its exception raised here."""
    out: dict = {}

    def work() -> None:
        try:
            out["value"] = function()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            out["error"] = exc

    worker = threading.Thread(target=work, name=name, daemon=True)
    worker.start()
    while worker.is_alive():
        await sleep_for(node, poll)
    if "error" in out:
        raise out["error"]
    return out["value"]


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
    """A ParameterDescriptor with an optional numeric range (so ``ros2 param set`` is validated)."""
    descriptor = ParameterDescriptor(
        description=description, read_only=read_only, additional_constraints=additional_constraints
    )
    if low is not None and high is not None:
        if integer:
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            descriptor.floating_point_range = [float_range(low, high)]
    return descriptor


def parameter_values(node: Node) -> dict:
    """Every declared parameter of ``node`` by name (rclpy has no public call for all of them)."""
    return {name: parameter.value for name, parameter in node._parameters.items()}


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds.

    ``rclpy.time.Time.from_msg`` raises for ``sec < 0`` (a valid int32 on the wire), which would
    take a callback -- and in one process the whole stack -- down; this cannot raise, and the
    callers refuse a negative result like any other out-of-order stamp.
    """
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class StampSequence:
    """Orders the stamps of one input stream (joint_states for the observer, state_estimate for
    the controller): each stamp is classified against the last accepted one.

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
