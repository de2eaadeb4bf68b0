"""The loop's hand-written CDR codec against rclpy's serialisation, both ways, random contents."""
from __future__ import annotations

import math
import random

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from pantograph_common import loop_codec as codec
from pantograph_msgs.msg import StateEstimate, VoltageCommand

RNG = random.Random(20261220)
TEXTS = ["", "a", "ab", "abc", "abcd", "servo_a", "base_link_frame", "ünï"]


def _floats(n: int) -> list[float]:
    return [RNG.choice([0.0, -0.0, 1e-300, -2.5, math.pi, 1e300, RNG.uniform(-10, 10)])
            for _ in range(n)]


def _stamp() -> int:
    return RNG.randrange(0, 2**31) * 10**9 + RNG.randrange(0, 10**9)


def _header(msg, stamp_ns: int, frame_id: str):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.header.frame_id = frame_id
    return msg


@pytest.mark.parametrize("case", range(60))
def test_joint_state_matches_rclpy_both_ways(case):
    names = RNG.sample(TEXTS, RNG.randrange(0, 4))
    n = [RNG.randrange(0, 4) for _ in range(3)]
    if case < 3:  # the driver's own shape, and the empty edge cases
        names, n = (["servo_a", "servo_b"], [2, 2, 2]) if case == 0 else ([], [0, 0, 0] if case
                                                                          == 1 else [0, 1, 0])
    values = [_floats(k) for k in n]
    stamp, frame = _stamp(), RNG.choice(TEXTS)
    msg = _header(JointState(name=names, position=values[0], velocity=values[1], effort=values[2]),
                  stamp, frame)

    ours = codec.encode_joint_state(stamp, names, *values, frame_id=frame)
    assert deserialize_message(ours, JointState) == msg
    decoded = codec.decode_joint_state(serialize_message(msg))
    assert decoded == (stamp, *map(tuple, values))
    assert codec.decode_joint_state(ours) == decoded
    assert codec.decode_joint_state(msg) == decoded  # a message object reads the same


@pytest.mark.parametrize("case", range(30))
def test_state_estimate_matches_rclpy_both_ways(case):
    stamp, frame, observer = _stamp(), RNG.choice(TEXTS), RNG.choice(TEXTS + ["kalman",
                                                                              "luenberger"])
    fields = dict(position=_floats(2), velocity=_floats(2), innovation=_floats(2),
                  observer=observer,
                  has_measurement=RNG.random() < 0.5, measured_position=_floats(2),
                  applied_voltage=_floats(2))
    msg = _header(StateEstimate(**fields), stamp, frame)

    ours = codec.encode_state_estimate(stamp, frame_id=frame, **fields)
    assert deserialize_message(ours, StateEstimate) == msg
    expected = codec.EstimateSample(stamp, *(tuple(v) if isinstance(v, list) else v
                                             for v in fields.values()))
    assert codec.decode_state_estimate(serialize_message(msg)) == expected
    assert codec.decode_state_estimate(ours) == expected
    assert codec.decode_state_estimate(msg) == expected


@pytest.mark.parametrize("frame", TEXTS)
def test_voltage_command_and_clock_match_rclpy(frame):
    stamp, volts = _stamp(), _floats(2)
    msg = _header(VoltageCommand(voltage=volts), stamp, frame)
    ours = codec.encode_voltage_command(stamp, volts, frame_id=frame)
    assert deserialize_message(ours, VoltageCommand) == msg
    assert codec.decode_voltage_command(serialize_message(msg)) == (stamp, tuple(volts))
    assert codec.decode_voltage_command(msg) == (stamp, tuple(volts))
    clock = deserialize_message(codec.encode_clock(stamp), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == divmod(stamp, 10**9)


def test_other_encodings_go_through_rclpy():
    """A big-endian writer (encapsulation 00 00): rclpy's deserialiser reads it."""
    msg = _header(VoltageCommand(voltage=[1.5, -2.0]), 3 * 10**9 + 5, "")
    big_endian = (b"\x00\x00\x00\x00" + (3).to_bytes(4, "big") + (5).to_bytes(4, "big")
                  + (1).to_bytes(4, "big")
                  + b"\x00\x00\x00\x00" + bytes.fromhex("3ff8000000000000")
                  + bytes.fromhex("c000000000000000"))
    assert deserialize_message(big_endian, VoltageCommand) == msg
    assert codec.decode_voltage_command(big_endian) == (3 * 10**9 + 5, (1.5, -2.0))


@pytest.mark.parametrize("decode,good", [
    (codec.decode_joint_state, codec.encode_joint_state(1, ["a", "b"], [1.0, 2.0], [0.0, 0.0],
                                                        [0.5, 0.5])),
    (codec.decode_state_estimate, codec.encode_state_estimate(1, [0, 0], [0, 0], [0, 0], "kalman",
                                                              True, [0, 0], [0, 0])),
    (codec.decode_voltage_command, codec.encode_voltage_command(1, [1.0, 2.0])),
])
def test_truncated_or_corrupt_bytes_are_refused(decode, good):
    for cut in (5, 12, len(good) // 2, len(good) - 1):
        with pytest.raises(codec.CdrError):
            decode(good[:cut])
    huge_count = good[:20] + (2**31).to_bytes(4, "little") + good[24:]  # the name count
    if decode is codec.decode_joint_state:
        with pytest.raises(codec.CdrError):
            decode(huge_count)


@pytest.mark.parametrize("case", range(20))
def test_joint_trajectory_matches_rclpy_both_ways(case):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    names = ["servo_a", "servo_b"] if case == 0 else RNG.sample(TEXTS, RNG.randrange(0, 3))
    n_points, n_pos = (20, 2) if case == 0 else (RNG.randrange(0, 5), RNG.randrange(0, 3))
    times_ns = sorted(RNG.randrange(0, 3 * 10**9) for _ in range(n_points))
    rows = [_floats(n_pos) for _ in range(n_points)]
    stamp, frame = _stamp(), RNG.choice(TEXTS)
    msg = _header(JointTrajectory(joint_names=names), stamp, frame)
    for t_ns, row in zip(times_ns, rows):
        sec, nsec = divmod(t_ns, 10**9)
        msg.points.append(JointTrajectoryPoint(positions=row,
                                               time_from_start=Duration(sec=sec, nanosec=nsec)))

    ours = codec.encode_joint_trajectory(stamp, names, times_ns, rows, frame_id=frame)
    assert deserialize_message(ours, JointTrajectory) == msg
    expected = (stamp, tuple(names), tuple(t * 1e-9 for t in times_ns), tuple(map(tuple, rows)))
    decoded = codec.decode_joint_trajectory(ours)
    assert decoded.stamp_ns == stamp and decoded.joint_names == tuple(
        names) and decoded.positions == expected[3]
    assert decoded.times == pytest.approx(expected[2], abs=1e-12)
    # a writer that also fills velocities, accelerations and effort: skipped, positions read
    for point in msg.points:
        point.velocities, point.accelerations, point.effort = _floats(n_pos), _floats(1), []
    assert codec.decode_joint_trajectory(serialize_message(msg)) == decoded
    assert codec.decode_joint_trajectory(msg) == decoded
    # our bytes end with the last point's time_from_start (rclpy's buffer may be longer)
    if n_points:
        with pytest.raises(codec.CdrError):
            codec.decode_joint_trajectory(ours[:-1])
