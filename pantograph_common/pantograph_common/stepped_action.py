"""An action server whose goals run as steps of a timer, never as a waiting executor task.

A goal's execution is a generator function ``run(goal_handle)``: it does the goal's work between
its ``yield`` statements, each ``yield period`` waits ``period`` s of the node's clock (simulated
time when ``use_sim_time``), and ``return result`` ends the goal (the goal handle set to a terminal
state first, as with rclpy's execute callbacks). A timer of the node steps the generator; when it
returns, the goal completes through rclpy's own execute path with a callback that returns at once.

Why not an ``async`` execute callback that awaits a timer's future, as rclpy's examples do: rclpy
7.1.6's EventsExecutor (the one the stack spins) queues a task that is still waiting again at
once, so such a callback keeps the executor's thread busy -- a whole CPU -- for as long as its goal
runs (RELIABILITY 31). No library offers a stepped action server; this is the smallest one.
"""
from __future__ import annotations

import sys
import threading
import traceback
from typing import Any, Callable, Generator

from rclpy.action import ActionServer

#: A goal's execution: yields the period [s] until its next step, returns the result message.
GoalRun = Generator[float, None, Any]


class SteppedActionServer(ActionServer):
    """An rclpy ActionServer whose ``run(goal_handle)`` is a generator stepped by a node timer.

    ``run`` takes the place of ``execute_callback`` (module docstring); every other argument is
    ActionServer's. A step that raises aborts its goal with an empty result, logged at ERROR.
    """

    def __init__(self, node, action_type, action_name: str,
                 run: Callable[[Any], GoalRun], **kwargs) -> None:
        super().__init__(node, action_type, action_name, execute_callback=self._no_callback,
                         **kwargs)
        self._run = run
        self._timers: dict[bytes, Any] = {}  # goal id -> its step timer

    @staticmethod
    def _no_callback(goal_handle):  # pragma: no cover - notify_execute never schedules it
        raise RuntimeError("SteppedActionServer runs its goals through run()")

    def notify_execute(self, goal_handle, execute_callback) -> None:
        """Start ``goal_handle``'s run (rclpy calls this from ``goal_handle.execute()``)."""
        if execute_callback is not None:  # the end of a run (_finish) or a caller's own callback
            super().notify_execute(goal_handle, execute_callback)
            return
        try:
            steps = self._run(goal_handle)
        except Exception:  # noqa: BLE001 - reported and the goal aborted, as rclpy does
            self._failed(goal_handle)
            return
        self._step(goal_handle, steps, None)

    def _step(self, goal_handle, steps: GoalRun, period: float | None) -> None:
        """Run ``steps`` to its next ``yield``; (re)arm its timer or finish the goal."""
        key = bytes(goal_handle.goal_id.uuid)
        try:
            wanted = float(next(steps))
        except StopIteration as end:
            self._stop_timer(key)
            self._finish(goal_handle, end.value)
            return
        except Exception:  # noqa: BLE001 - reported and the goal aborted, as rclpy does
            self._stop_timer(key)
            self._failed(goal_handle)
            return
        if wanted == period:  # stepped by its timer, which already has this period
            return
        self._stop_timer(key)
        self._timers[key] = self._node.create_timer(
            wanted, lambda: self._step(goal_handle, steps, wanted))

    def _stop_timer(self, key: bytes) -> None:
        timer = self._timers.pop(key, None)
        if timer is not None:
            timer.cancel()
            self._node.destroy_timer(timer)

    def _finish(self, goal_handle, result) -> None:
        """Complete the goal with ``result`` through rclpy (a callback that returns at once)."""
        super().notify_execute(goal_handle, lambda _handle: result)

    def _failed(self, goal_handle) -> None:
        self._node.get_logger().error(f"action {self._action_type.__name__}: the goal's run "
                                      f"raised:\n{traceback.format_exc()}")
        self._finish(goal_handle, self._action_type.Result())

    def destroy(self) -> None:
        """Stop every running goal's timer, then destroy the server (rclpy)."""
        for key in list(self._timers):
            self._stop_timer(key)
        super().destroy()


#: Python's GIL switch interval while a worker thread runs [s]: the thread that waits for the GIL
#: (the executor's, the node's loop) gets it within this instead of the default 5 ms, which at a
#: 2 ms loop period made a planning thread cost whole ticks.
WORKER_SWITCH_INTERVAL = 0.0005


def in_thread(function: Callable[[], Any], period: float, name: str = "worker") -> GoalRun:
    """Run ``function`` in a thread, yielding ``period`` [s] until it ends (in a goal's run).

    ``result = yield from in_thread(...)``: its return value, or its exception raised there. While
    the thread runs, the process's GIL switch interval is WORKER_SWITCH_INTERVAL at most.
    """
    out: dict = {}

    def work() -> None:
        try:
            out["value"] = function()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            out["error"] = exc

    worker = threading.Thread(target=work, name=name, daemon=True)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(min(interval, WORKER_SWITCH_INTERVAL))
    try:
        worker.start()
        while worker.is_alive():
            yield period
    finally:
        sys.setswitchinterval(interval)
    if "error" in out:
        raise out["error"]
    return out["value"]
