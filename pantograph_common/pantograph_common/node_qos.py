"""QoS profiles of the stack's interface contract (DESIGN section 4) and its naming constants.

Every topic is reliable for its writers, so a default ``ros2 topic echo`` or ``ros2 bag record``
sees everything. Publishers of the streams (the loop topics, ``/clock``, ``end_effector``,
``reference/ee``, ``reference/preview``) keep one second of history (:data:`STREAM_QOS`), so a
recorder starved of CPU for up to a second gets every message repaired; subscribers keep a smaller
queue (:data:`LOOP_QOS`, :data:`DEFAULT_QOS`); the loop nodes' own per-tick subscriptions are best
effort (:data:`CONTROL_QOS`); ``path`` is transient local (:data:`LATCHED_QOS`). Depths are in
messages; angles in rad.
"""
from __future__ import annotations

import math

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

NAMESPACE = "/pantograph"
JOINT_NAMES = ("servo_a", "servo_b")
#: Largest plausible joint angle in a message [rad]: beyond half a turn a message is corrupted, not
#: a pose of the linkage (its joints stay within +-1.2 rad); the nodes drop and count such input.
MAX_JOINT_ANGLE = math.pi


def keep_last(depth: int, reliable: bool = True, latched: bool = False) -> QoSProfile:
    """Return a keep-last profile of ``depth`` messages.

    Reliable or best effort, volatile or transient local (``latched``).
    """
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


#: Publishers of every recorded stream: joint_states, state_estimate, cmd_voltage,
#: reference/joints, controller/state, /clock, end_effector, reference/ee, reference/preview. A
#: reliable writer repairs a subscriber's gap only from its history, so the history bounds how long
#: the recorder (or any subscriber) may be starved -- its whole process stopped by a busy machine,
#: middleware threads included -- without losing a message: depth 1000 = 1 s at 1 kHz, 4 s at 250
#: Hz. Keep-last never blocks the publisher.
STREAM_QOS = keep_last(1000)
#: Subscriptions to the loop topics (joint_states, state_estimate, cmd_voltage, reference/joints,
#: controller/state): depth 100 (0.1 s at 1 kHz) of queue in the subscriber.
LOOP_QOS = keep_last(100)
#: The nodes' own subscriptions to the per-tick streams (the observer's and the ik's joint_states,
#: the controller's state_estimate, the driver's cmd_voltage): best effort, so a loop node takes
#: what is there and never waits for the repair of an old sample, which is worth nothing to a
#: control law (a stale command is refused by the driver anyway). The writers stay reliable (a
#: recorder or ``ros2 topic echo`` subscribes reliably and gets everything). It also avoids a late
#: joiner's wait: a reliable reader created while a writer with a long history (STREAM_QOS) is
#: publishing gets nothing until that history has turned over once. In one process delivery is
#: lossless either way.
CONTROL_QOS = keep_last(100, reliable=False)
#: A stream a node only watches for whether it still comes (:class:`PolledSubscription`): the
#: newest sample only, best effort as :data:`CONTROL_QOS`.
WATCH_QOS = keep_last(1, reliable=False)
#: /diagnostics and linkage_markers (publishers and subscribers), and the subscriptions to
#: end_effector, reference/ee and the generator's path_in.
DEFAULT_QOS = keep_last(10)
#: The path being followed: a late subscriber still gets it.
LATCHED_QOS = keep_last(1, latched=True)
