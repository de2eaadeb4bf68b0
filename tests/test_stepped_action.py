"""stepped_action.SteppedActionServer: goals run as timer steps, the executor idle in between.

rclpy 7.1.6's EventsExecutor queues a waiting task again at once: an ``async`` execute callback
that awaits a timer's future keeps the executor busy for as long as its goal runs (measured: 3 s
of CPU in 3 s of wall with one such goal). The stepped server's goal wakes the executor only at
its steps, with either executor.
"""
from __future__ import annotations

import time
import uuid

import pytest
from rclpy.action import ActionClient, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle

from pantograph_common.node_support import make_executor
from pantograph_common.stepped_action import SteppedActionServer, in_thread
from pantograph_msgs.action import FollowPath

PERIOD = 0.02  # [s] between two steps of a goal


@pytest.fixture(params=["events", "single_threaded"])
def rig(request, rclpy_context):
    """Yield a node with a stepped FollowPath server (``runs`` picks the run), client, executor."""
    import rclpy

    node = rclpy.create_node(f"stepped_{uuid.uuid4().hex[:8]}")
    name = f"fib_{uuid.uuid4().hex[:8]}"
    runs: dict = {}
    server = SteppedActionServer(node, FollowPath, name, lambda gh: runs["run"](gh),
                                 goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                 cancel_callback=lambda _goal: CancelResponse.ACCEPT)
    client = ActionClient(node, FollowPath, name)
    executor = make_executor(request.param)
    executor.add_node(node)
    deadline = time.monotonic() + 10.0
    while not client.server_is_ready():
        assert time.monotonic() < deadline, "the action server was not discovered"
        executor.spin_once(timeout_sec=0.05)
    yield node, executor, client, runs
    client.destroy()
    server.destroy()
    executor.shutdown()
    node.destroy_node()


def counted_run(steps: list, n: int):
    """Return a goal's run: ``n`` steps of PERIOD with feedback (progress k), then success."""
    def run(goal_handle: ServerGoalHandle):
        for k in range(n):
            steps.append(k)
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                return FollowPath.Result(message="cancelled")
            goal_handle.publish_feedback(FollowPath.Feedback(progress=float(k)))
            yield PERIOD
        goal_handle.succeed()
        return FollowPath.Result(success=True, message=f"{n} steps")
    return run


def send(executor, client, feedback: list | None = None):
    sent = client.send_goal_async(FollowPath.Goal(),
                                  feedback_callback=(None if feedback is None else
                                                     lambda msg: feedback.append(msg)))
    executor.spin_until_future_complete(sent, timeout_sec=10.0)
    assert sent.done() and sent.result().accepted
    return sent.result()


def test_a_goal_runs_its_steps_and_returns_its_result(rig):
    node, executor, client, runs = rig
    steps: list = []
    runs["run"] = counted_run(steps, 5)
    feedback: list = []
    handle = send(executor, client, feedback=feedback)
    result = handle.get_result_async()
    executor.spin_until_future_complete(result, timeout_sec=10.0)
    assert result.done()
    assert result.result().result.success and result.result().result.message == "5 steps"
    assert result.result().status == 4  # GoalStatus.STATUS_SUCCEEDED
    assert steps == [0, 1, 2, 3, 4]
    deadline = time.monotonic() + 2.0
    while len(feedback) < 5 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert [f.feedback.progress for f in feedback] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_the_executor_idles_between_the_steps_of_a_running_goal(rig):
    """0.5 s of a running goal: the executor returns from spin_once about once per step.

    A waiting task of the EventsExecutor (an async execute callback) made it return every few
    microseconds instead: tens of thousands of returns in 0.5 s.
    """
    node, executor, client, runs = rig
    steps: list = []
    runs["run"] = counted_run(steps, 1_000_000)
    send(executor, client)
    returns = 0
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
        returns += 1
    assert len(steps) >= 5, "the goal did not step"
    # each step: its timer, and the feedback the client receives; a few status messages besides
    assert returns <= 4 * len(steps) + 20, (returns, len(steps))


def test_a_cancelled_goal_ends_at_its_next_step(rig):
    node, executor, client, runs = rig
    steps: list = []
    runs["run"] = counted_run(steps, 1_000_000)
    handle = send(executor, client)
    while len(steps) < 3:
        executor.spin_once(timeout_sec=0.1)
    cancel = handle.cancel_goal_async()
    executor.spin_until_future_complete(cancel, timeout_sec=10.0)
    result = handle.get_result_async()
    executor.spin_until_future_complete(result, timeout_sec=10.0)
    assert result.result().status == 5  # GoalStatus.STATUS_CANCELED
    assert result.result().result.message == "cancelled"


@pytest.mark.parametrize("where", ["at its start", "in a step"])
def test_a_run_that_raises_aborts_its_goal_with_an_empty_result(rig, where):
    node, executor, client, runs = rig

    def run(goal_handle):
        if where == "at its start":
            raise ValueError("bad goal")
        yield PERIOD
        raise ValueError("bad step")

    runs["run"] = run
    handle = send(executor, client)
    result = handle.get_result_async()
    executor.spin_until_future_complete(result, timeout_sec=10.0)
    assert result.result().status == 6  # GoalStatus.STATUS_ABORTED
    assert result.result().result == FollowPath.Result()


def test_in_thread_yields_until_the_function_returns_or_raises():
    import threading

    import sys

    from pantograph_common.stepped_action import WORKER_SWITCH_INTERVAL

    before = sys.getswitchinterval()
    release = threading.Event()
    steps = in_thread(lambda: release.wait(5.0) and 42, 0.01)
    assert next(steps) == 0.01  # the thread is waiting: the run yields its period
    # the node's thread gets the GIL back within the short interval while the worker computes
    assert sys.getswitchinterval() == pytest.approx(min(before, WORKER_SWITCH_INTERVAL))
    release.set()
    with pytest.raises(StopIteration) as done:
        while True:
            next(steps)
    assert done.value.value == 42
    assert sys.getswitchinterval() == before

    def fail():
        raise RuntimeError("planner failed")

    steps = in_thread(fail, 0.01)
    with pytest.raises(RuntimeError, match="planner failed"):
        while True:
            next(steps)
