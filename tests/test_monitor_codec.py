"""monitor_codec: ControllerState and PointStamped by hand against rclpy, both ways (random)."""
from __future__ import annotations

import math
import random

import pytest
from geometry_msgs.msg import PointStamped
from rclpy.serialization import deserialize_message, serialize_message

from pantograph_common import monitor_codec as codec
from pantograph_common.cdr import CdrError
from pantograph_msgs.msg import ControllerState

RNG = random.Random(20261221)
TEXTS = ["", "a", "ab", "abc", "abcd", "kalman", "state_feedback_lq", "running", "ünï"]


def _floats(n: int) -> list[float]:
    return [RNG.choice([0.0, -0.0, 1e-300, -2.5, math.pi, 1e300, RNG.uniform(-10, 10)])
            for _ in range(n)]


def _header(msg, stamp_ns: int, frame_id: str):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = frame_id
    return msg


def _stamp() -> int:
    return RNG.randrange(0, 2**31) * 10**9 + RNG.randrange(0, 10**9)


@pytest.mark.parametrize("case", range(40))
def test_controller_state_matches_rclpy(case):
    stamp = _stamp()
    fields = dict(controller=RNG.choice(TEXTS), observer=RNG.choice(TEXTS), mode=RNG.choice(TEXTS),
                  reference=_floats(2), position=_floats(2), velocity=_floats(2),
                  error=_floats(2), command=_floats(2),
                  saturated=[RNG.random() < 0.5, RNG.random() < 0.5],
                  solve_time=_floats(1)[0])
    frame = RNG.choice(TEXTS)
    msg = _header(ControllerState(**fields), stamp, frame)
    expected = codec.ControllerSample(stamp, *(tuple(v) if isinstance(v, list) else v
                                               for v in fields.values()))
    ours = codec.encode_controller_state(stamp, frame_id=frame, **fields)
    assert deserialize_message(ours, ControllerState) == msg  # rclpy reads ours as the message
    assert codec.decode_controller_state(serialize_message(msg)) == expected
    assert codec.decode_controller_state(msg) == expected  # a message object reads the same


@pytest.mark.parametrize("case", range(20))
def test_point_stamped_matches_rclpy(case):
    stamp, (x, y, z), frame = _stamp(), _floats(3), RNG.choice(TEXTS)
    msg = _header(PointStamped(), stamp, frame)
    msg.point.x, msg.point.y, msg.point.z = x, y, z
    ours = codec.encode_point_stamped(stamp, x, y, z, frame_id=frame)
    assert deserialize_message(ours, PointStamped) == msg
    assert codec.decode_point_stamped(serialize_message(msg)) == (stamp, x, y, z)
    assert codec.decode_point_stamped(msg) == (stamp, x, y, z)


@pytest.mark.parametrize("decode,message", [
    (codec.decode_controller_state, ControllerState(controller="mpc", mode="running")),
    (codec.decode_point_stamped, PointStamped()),
])
def test_truncated_bytes_are_refused(decode, message):
    good = serialize_message(message)
    decode(good)
    for cut in (5, 12, len(good) // 2, len(good) - 1):
        with pytest.raises(CdrError):
            decode(good[:cut])
