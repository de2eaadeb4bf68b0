"""The handshake of bringup and the main job with a recorder in a process of its own.

At the start, :func:`wait_for_recorder` waits until the recorder subscribes to joint_states, so
nothing the loop publishes goes unrecorded; at the stop, :func:`wait_for_acknowledgements` waits
until it has acknowledged what the nodes' publishers sent, and :func:`report_unacknowledged`
warns of the topics it had not. DESIGN section 7. Times in s.
"""
from __future__ import annotations

import subprocess
import sys
import time

__all__ = ["wait_for_recorder", "wait_for_acknowledgements", "report_unacknowledged"]


def wait_for_recorder(node, process: subprocess.Popen, timeout: float = 60.0) -> None:
    """Wait until the recorder ``process`` subscribes to joint_states.

    ``node`` looks at the graph; the recorder takes a topic once its publisher is seen, the others
    as they appear. RuntimeError if it exits or does not in ``timeout`` [s].
    """
    topic = node.resolve_topic_name("joint_states")
    deadline = time.monotonic() + timeout
    while not any(i.node_name == "recorder" for i in node.get_subscriptions_info_by_topic(topic)):
        if process.poll() is not None:
            raise RuntimeError(f"the recorder process exited with {process.returncode} before "
                               "recording")
        if time.monotonic() > deadline:
            raise RuntimeError(f"the recorder process did not subscribe to {topic} in "
                               f"{timeout:.0f} s")
        time.sleep(0.05)


def wait_for_acknowledgements(nodes, timeout: float = 2.0) -> list[str]:
    """Wait until every reliable reader (a recorder process) has acknowledged what was sent.

    What the publishers of ``nodes`` sent, at most ``timeout`` [s] in all; returns the topics
    whose readers had not by then (sorted; empty: all had).
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    missing = set()
    for node in nodes:
        for publisher in list(node.publishers):
            left = max(deadline - time.monotonic(), 0.0)
            if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                missing.add(publisher.topic_name)
    return sorted(missing)


def report_unacknowledged(who: str, nodes, timeout: float = 2.0) -> list[str]:
    """Run :func:`wait_for_acknowledgements` at the stop, and warn of what was not acknowledged.

    The WARN goes to stderr (``who``: the program) naming the topics the recorder had not
    acknowledged; returns those topics.
    """
    missing = wait_for_acknowledgements(nodes, timeout)
    if missing:
        print(f"{who}: WARN: the recorder had not acknowledged everything on {', '.join(missing)} "
              f"{timeout:g} s after the stop: the bag may lack their last messages",
              file=sys.stderr, flush=True)
    return missing
