"""A one-process stack spins its loop nodes apart from the others (node_support.spin_nodes with
``background``, bringup's InProcessStack): a long callback of a background node does not hold
the loop's callbacks, stop ends both, and an error in the background thread is not swallowed."""
from __future__ import annotations

import threading
import time

import pytest

from pantograph_kinematics.node_support import BackgroundSpinner, StopFlag, spin_nodes


def _timer_node(name: str, period: float, callback):
    import rclpy

    node = rclpy.create_node(name, namespace="/pantograph_spin_test")
    node.create_timer(period, callback)
    return node


def test_a_blocking_background_callback_does_not_hold_the_loop_nodes(rclpy_context):
    loop_threads, background_threads = set(), set()
    loop_ticks: list[float] = []
    release = threading.Event()
    stop = StopFlag()

    def on_loop_tick() -> None:
        loop_threads.add(threading.current_thread().name)
        loop_ticks.append(time.monotonic())
        if release.is_set() and len(loop_ticks) > 5:
            stop.set()

    def on_background() -> None:  # a path's planning that never ends until the loop has ticked on
        background_threads.add(threading.current_thread().name)
        seen, deadline = len(loop_ticks), time.monotonic() + 10.0
        while len(loop_ticks) < seen + 20 and time.monotonic() < deadline:
            time.sleep(0.001)  # sleeping releases the GIL, as numpy and I/O do
        if len(loop_ticks) >= seen + 20:
            release.set()

    loop = _timer_node("loop", 0.002, on_loop_tick)
    other = _timer_node("other", 0.01, on_background)
    try:
        spin_nodes([loop], stop=stop, until=lambda: len(loop_ticks) > 5000, background=[other])
    finally:
        loop.destroy_node()
        other.destroy_node()
    assert release.is_set(), "the loop's timer did not tick while a background callback blocked"
    assert stop.is_set() and len(loop_ticks) < 5000
    assert loop_threads == {threading.main_thread().name}
    assert background_threads and not background_threads & loop_threads


def test_an_error_in_the_background_thread_ends_the_spin_and_is_raised(rclpy_context):
    def fail() -> None:
        raise RuntimeError("background callback failed")

    loop = _timer_node("loop2", 0.005, lambda: None)
    other = _timer_node("other2", 0.005, fail)
    started = time.monotonic()
    try:
        with pytest.raises(RuntimeError, match="background callback failed"):
            spin_nodes([loop], until=lambda: time.monotonic() - started > 30.0, background=[other])
    finally:
        loop.destroy_node()
        other.destroy_node()
    assert time.monotonic() - started < 30.0


def test_a_stopped_spinner_releases_its_nodes_for_another_executor(rclpy_context):
    ticks: list[str] = []
    node = _timer_node("reused", 0.005, lambda: ticks.append(threading.current_thread().name))
    try:
        spinner = BackgroundSpinner([node], name="first").start()
        deadline = time.monotonic() + 10.0
        while not ticks and time.monotonic() < deadline:
            time.sleep(0.01)
        spinner.stop()
        assert not spinner.running and ticks and set(ticks) == {"first"}
        ticks.clear()
        spin_nodes([node], until=lambda: len(ticks) >= 3)  # the node is free to join another executor
        assert set(ticks) == {threading.main_thread().name}
    finally:
        node.destroy_node()
