"""Spinning the pantograph nodes: executors, the slice loop, signals, real-time scheduling.

Executor (DESIGN section 7): the EventsExecutor keeps 1 kHz loops in time, but its ``spin()``
without a timeout spins at 100 % CPU, runs no callback and ignores SIGTERM. :func:`spin_nodes`
spins it a slice at a time (:class:`SliceSpinner`, slices in s) in a loop and stops on
SIGINT/SIGTERM explicitly (:class:`StopFlag`). :func:`run_node` is a node executable's whole entry
point; :func:`node_main` makes one from a node class.
"""
from __future__ import annotations

import gc
import signal
import sys
import threading
import time
from typing import Callable, Sequence

import rclpy
from rclpy.node import Node
from rclpy.task import Future

from .realtime_scheduling import (BudgetWatch, Scheduling, process_cpu_time, realtime_budget,
                                  set_fifo_priority, set_normal)

EXECUTORS = ("events", "single_threaded")


def make_executor(kind: str = "events"):
    """Return an executor by name: ``events`` (default, lighter) or ``single_threaded``."""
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
    (its control loop) for tens of milliseconds at a random tick.
    Called once the nodes are built, before they spin: later collections only walk what the loop
    allocates since. Objects alive now are still freed by reference counting when released; only
    reference cycles among them stay (``gc.freeze``).
    """
    gc.collect()
    gc.freeze()


def on_simulated_time(node: Node) -> bool:
    """Whether ``node`` runs on simulated time: ``use_sim_time``, or the lockstep simulator."""
    return bool((node.has_parameter("use_sim_time") and node.get_parameter("use_sim_time").value)
                or (node.has_parameter("mode") and node.get_parameter("mode").value == "lockstep"))


def scheduling_of(node: Node) -> str:
    """Return what :func:`apply_thread_priority` gave ``node``'s process, for its /diagnostics."""
    return getattr(node, "scheduling", "normal")


class ProcessScheduling:
    """This process's real-time scheduling and its watch on the real-time budget.

    This process's real-time scheduling, as :func:`apply_thread_priority` set it, and its watch on
    the kernel's real-time budget
    (:class:`~pantograph_common.realtime_scheduling.BudgetWatch`): the spin loops call
    :meth:`poll`; once the process takes too much CPU for SCHED_FIFO it goes back to the normal
    scheduler, with a WARN and the figure, for good. Every node that asked keeps the current
    outcome's text in ``scheduling`` (its /diagnostics show it).
    """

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
        """Show the outcome on nodes built later in this process too.

        Nodes built later in this process show the outcome too (the main job's, per experiment:
        those of the experiment before are gone).
        """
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
        """Return to the normal scheduler (what follows runs without real-time priority)."""
        if self.result.applied:
            set_normal()
        self._watch = None


def apply_thread_priority(nodes: Sequence[Node]) -> ProcessScheduling | None:
    """Real-time scheduling for this process (:mod:`pantograph_common.realtime_scheduling`).

    The highest ``thread_priority`` of ``nodes``, once they are built. None where no node asks for
    it, or where one runs on simulated time (lockstep runs as fast as it can: at SCHED_FIFO it
    would take the CPU from everything else, its recorder among them). Logged by the first node
    that asks (INFO, or WARN with the remedy when refused); the spin loop keeps polling the result
    (:meth:`ProcessScheduling.poll`).
    """
    asking = [n for n in nodes
              if n.has_parameter("thread_priority") and n.get_parameter("thread_priority").value]
    if not asking or any(on_simulated_time(n) for n in nodes):
        return None
    result = set_fifo_priority(max(int(n.get_parameter("thread_priority").value) for n in asking))
    logger = asking[0].get_logger()
    if result.applied:
        logger.info(f"real-time scheduling: {result.text}")
    else:
        logger.warning(f"real-time scheduling: {result.text}; the loop competes with every other "
                       f"process for the CPU")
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
        """Make SIGINT and SIGTERM (and on Windows SIGBREAK) set the flag.

        Make SIGINT and SIGTERM (and on Windows SIGBREAK, Ctrl-Break) set the flag (only possible
        from the main thread). Python accepts SIGINT and SIGTERM on Windows too, so a driver host
        on Windows (the Q2-USB's SDK) stops the same way.
        """
        if threading.current_thread() is not threading.main_thread():
            return
        for name in ("SIGINT", "SIGTERM", "SIGBREAK"):
            sig = getattr(signal, name, None)
            if sig is not None:
                signal.signal(sig, lambda signum, _frame: self.set(signal.Signals(signum).name))


class SliceSpinner:
    """Spin an executor a slice of ``period`` seconds at a time.

    Spins an executor a slice of ``period`` seconds at a time, every event of the slice in one call
    (:meth:`spin`).

    ``spin_once`` returns after each event, and the Python around each return (the caller's checks,
    rclpy's ``Context.ok``) costs more per event than a small callback.
    ``spin_until_future_complete`` runs many events in one call, but its timeout alone does not end
    it: the EventsExecutor looks at the deadline only when its queue is empty (rclpy 7.1,
    ``EventsQueue::RunUntil``), and a queue that never empties (lockstep; real time beyond the CPU)
    would keep it forever. So a steady-clock timer on ``node`` completes each slice's future: the
    executor stops after the event at hand. Call :meth:`destroy` before the node goes.
    """

    def __init__(self, executor, node: Node, period: float) -> None:
        from rclpy.clock import Clock, ClockType

        self.executor = executor
        self.period = float(period)
        self._node = node
        self._future = Future()
        self._timer = node.create_timer(self.period, self._end_slice,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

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
    """Spin ``nodes`` in one executor until told to stop.

    Spin ``nodes`` in one executor until ``stop`` is set, ``until()`` is true or rclpy shuts down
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


def node_main(node_class: Callable[[], Node]) -> Callable[[Sequence[str] | None], int]:
    """Return the ``main(args)`` entry point of a node executable that runs ``node_class``."""
    def main(args: Sequence[str] | None = None) -> int:
        return run_node(node_class, args)

    main.__doc__ = f"Run {getattr(node_class, '__name__', 'the node')} until SIGINT/SIGTERM."
    return main
