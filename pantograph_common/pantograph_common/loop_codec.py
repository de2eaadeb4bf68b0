"""CDR encoding and decoding of the loop's per-tick messages, for raw publishers and subscriptions.

The three messages every tick carries (DESIGN section 4): ``sensor_msgs/JointState``
(joint_states), ``pantograph_msgs/StateEstimate`` (state_estimate) and
``pantograph_msgs/VoltageCommand`` (cmd_voltage), plus ``rosgraph_msgs/Clock`` (/clock in lockstep)
and the MPC's ``trajectory_msgs/JointTrajectory`` (reference/preview). Nodes subscribe to them
with ``raw=True`` and publish the bytes built here, so no Python message object is built on the
hot path; on the wire and for every other subscriber (``ros2 topic echo``, the recorder, a bag)
they are the same CDR messages as rclpy's.

Written by hand because rclpy's conversion between CDR and a Python message costs more than the
loop's own work per message; these fixed layouts pack and unpack with one ``struct`` call each.
The layout rules and shared helpers are in :mod:`.cdr` (re-exported here); other encodings go
through rclpy's deserialiser, so a foreign writer still works, slower. Tests compare both
directions with ``rclpy.serialization`` on random contents.

Decoders return the fields the nodes read as plain floats, ``stamp_ns`` in integer nanoseconds,
and accept a ROS message object too (tests and tools call the callbacks with messages).
"""
from __future__ import annotations

import functools
import struct
from typing import Any, NamedTuple, Sequence

from .cdr import (  # noqa: F401  (CdrError and the helpers are re-exported)
    _BOOL, _CDR_LE, _NS, _STAMP, _U32, CdrError, _after_string, _decode, _doubles_field,
    _doubles_struct, _fallback, _header_args, _header_field, _is_plain_le, _pad, _read_doubles,
    _read_names, _read_string, _stamp_of, _stamp_split, _string_field, _text_args,
)


class JointSample(NamedTuple):
    """What a node reads of a ``sensor_msgs/JointState``.

    Stamp [ns], angles [rad], velocities [rad/s], applied voltages [V] (the driver's ``effort``),
    each as long as the message says.
    """

    stamp_ns: int
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class EstimateSample(NamedTuple):
    """What a node reads of a ``pantograph_msgs/StateEstimate`` (units as the message's)."""

    stamp_ns: int
    position: tuple[float, float]
    velocity: tuple[float, float]
    innovation: tuple[float, float]
    observer: str
    has_measurement: bool
    measured_position: tuple[float, float]
    applied_voltage: tuple[float, float]


class CommandSample(NamedTuple):
    """What the driver reads of a ``pantograph_msgs/VoltageCommand``: stamp [ns], voltages [V]."""

    stamp_ns: int
    voltage: tuple[float, float]


# ------------------------------------------------------------------------------------- encoders
@functools.lru_cache(maxsize=64)
def _joint_state_struct(
    frame_id: str, names: tuple[str, ...], n_pos: int, n_vel: int, n_eff: int
) -> struct.Struct:
    fmt, off = _header_field(frame_id, names)
    for count in (n_pos, n_vel, n_eff):
        part, off = _doubles_field(count, off, sequence=True)
        fmt += part
    return struct.Struct(fmt)


class JointStateWriter:
    """Packs ``sensor_msgs/JointState`` messages of fixed joint names.

    Frame and array lengths (one position, velocity and effort per joint unless ``lengths`` says
    otherwise) with one ``struct`` call: the driver's per-tick message.
    """

    def __init__(
        self, names: Sequence[str], frame_id: str = "", lengths: tuple[int, int, int] | None = None
    ) -> None:
        names = tuple(names)
        self._lengths = lengths or (len(names),) * 3
        self._struct = _joint_state_struct(frame_id, names, *self._lengths)
        self._head = _header_args(frame_id, names)

    def pack(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
             effort: Sequence[float]) -> bytes:
        """CDR bytes of the message stamped ``stamp_ns`` [ns].

        Raises struct.error for arrays of other lengths than the writer's.
        """
        sec, nanosec = divmod(stamp_ns, _NS)
        n_pos, n_vel, n_eff = self._lengths
        return self._struct.pack(
            _CDR_LE, sec, nanosec, *self._head, n_pos, *position, n_vel, *velocity, n_eff, *effort
        )


def encode_joint_state(
    stamp_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
    effort: Sequence[float], frame_id: str = "",
) -> bytes:
    """CDR bytes of a ``sensor_msgs/JointState``."""
    writer = JointStateWriter(names, frame_id, (len(position), len(velocity), len(effort)))
    return writer.pack(int(stamp_ns), position, velocity, effort)


@functools.lru_cache(maxsize=16)
def _estimate_struct(frame_id: str, observer: str) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    for _ in range(3):
        part, off = _doubles_field(2, off, sequence=False)
        fmt += part
    part, off = _string_field(observer, off)
    fmt, off = fmt + part + "?", off + 1
    for _ in range(2):
        part, off = _doubles_field(2, off, sequence=False)
        fmt += part
    return struct.Struct(fmt)


def encode_state_estimate(stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
                          innovation: Sequence[float], observer: str, has_measurement: bool,
                          measured_position: Sequence[float], applied_voltage: Sequence[float],
                          frame_id: str = "") -> bytes:
    """CDR bytes of a ``pantograph_msgs/StateEstimate`` (each array exactly 2 long)."""
    s = _estimate_struct(frame_id, observer)
    return s.pack(
        _CDR_LE, *_stamp_split(stamp_ns), *_text_args(frame_id), *position, *velocity, *innovation,
        *_text_args(observer), bool(has_measurement), *measured_position, *applied_voltage,
    )


@functools.lru_cache(maxsize=4)
def _command_struct(frame_id: str) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    part, off = _doubles_field(2, off, sequence=False)
    return struct.Struct(fmt + part)


def encode_voltage_command(stamp_ns: int, voltage: Sequence[float], frame_id: str = "") -> bytes:
    """CDR bytes of a ``pantograph_msgs/VoltageCommand`` (2 voltages [V])."""
    return _command_struct(frame_id).pack(
        _CDR_LE, *_stamp_split(stamp_ns), *_text_args(frame_id), *voltage
    )


_CLOCK = struct.Struct("<4siI")


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a ``rosgraph_msgs/Clock``."""
    return _CLOCK.pack(_CDR_LE, *_stamp_split(stamp_ns))


# ------------------------------------------------------------------------------------- decoders

def _parse_joint_state(raw: bytes) -> JointSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    _names, off = _read_names(raw, _after_string(raw, 8), keep=False)
    position, off = _read_doubles(raw, off)
    velocity, off = _read_doubles(raw, off)
    effort, off = _read_doubles(raw, off)
    return JointSample(sec * _NS + nanosec, position, velocity, effort)


def decode_joint_state(raw: bytes | Any) -> JointSample:
    """Return the :class:`JointSample` of CDR bytes (or of a ``sensor_msgs/JointState``).

    Raises :class:`CdrError` for bytes that are not one.
    """
    return _decode(raw, _parse_joint_state, _joint_state_of, "sensor_msgs.msg", "JointState")


def _joint_state_of(msg: Any) -> JointSample:
    return JointSample(_stamp_of(msg), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


def _parse_estimate(raw: bytes) -> EstimateSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    off = _after_string(raw, 8)
    position, off = _read_doubles(raw, off, 2)
    velocity, off = _read_doubles(raw, off, 2)
    innovation, off = _read_doubles(raw, off, 2)
    observer, off = _read_string(raw, off)
    (has_measurement,) = _BOOL.unpack_from(raw, off + 4)
    measured, off = _read_doubles(raw, off + 1, 2)
    applied, off = _read_doubles(raw, off, 2)
    return EstimateSample(
        sec * _NS + nanosec, position, velocity, innovation, observer, has_measurement, measured,
        applied,
    )


def decode_state_estimate(raw: bytes | Any) -> EstimateSample:
    """Return the :class:`EstimateSample` of CDR bytes.

    Or of a ``pantograph_msgs/StateEstimate`` message.
    """
    return _decode(raw, _parse_estimate, _estimate_of, "pantograph_msgs.msg", "StateEstimate")


def _estimate_of(msg: Any) -> EstimateSample:
    return EstimateSample(
        _stamp_of(msg), tuple(msg.position), tuple(msg.velocity), tuple(msg.innovation),
        msg.observer, bool(msg.has_measurement), tuple(msg.measured_position),
        tuple(msg.applied_voltage),
    )


def _parse_command(raw: bytes) -> CommandSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    off = _after_string(raw, 8)
    voltage, _off = _read_doubles(raw, off, 2)
    return CommandSample(sec * _NS + nanosec, voltage)


def decode_voltage_command(raw: bytes | Any) -> CommandSample:
    """Return the :class:`CommandSample` of CDR bytes.

    Or of a ``pantograph_msgs/VoltageCommand`` message.
    """
    return _decode(
        raw, _parse_command, lambda msg: CommandSample(_stamp_of(msg), tuple(msg.voltage)),
        "pantograph_msgs.msg", "VoltageCommand",
    )


# ------------------------------------------------------------------------- reference/preview
class TrajectorySample(NamedTuple):
    """What the controller reads of a ``trajectory_msgs/JointTrajectory`` (reference/preview).

    Stamp [ns], joint names, each point's ``time_from_start`` [s] and positions [rad].
    """

    stamp_ns: int
    joint_names: tuple[str, ...]
    times: tuple[float, ...]
    positions: tuple[tuple[float, ...], ...]


@functools.lru_cache(maxsize=16)
def _trajectory_struct(
    frame_id: str, names: tuple[str, ...], n_points: int, n_positions: int
) -> struct.Struct:
    fmt, off = _header_field(frame_id, names)
    pad = _pad(off, 4)
    fmt, off = fmt + f"{pad}xI", off + pad + 4  # the point count
    for _ in range(n_points):
        part, off = _doubles_field(n_positions, off, sequence=True)  # positions
        fmt += part
        for _ in range(3):  # velocities, accelerations, effort: empty
            part, off = _doubles_field(0, off, sequence=True)
            fmt += part
        pad = _pad(off, 4)
        fmt, off = fmt + f"{pad}xiI", off + pad + 8  # time_from_start (Duration)
    return struct.Struct(fmt)


def encode_joint_trajectory(stamp_ns: int, joint_names: Sequence[str], times_ns: Sequence[int],
                            positions: Sequence[Sequence[float]], frame_id: str = "") -> bytes:
    """Return the CDR bytes of a ``trajectory_msgs/JointTrajectory``.

    Its points carry positions [rad] and ``time_from_start`` (``times_ns`` [ns], non-negative)
    only.
    """
    names = tuple(joint_names)
    n_positions = len(positions[0]) if len(positions) else 0
    if len(times_ns) != len(positions) or any(len(row) != n_positions for row in positions):
        raise ValueError("one time per point and the same number of positions in every point")
    s = _trajectory_struct(frame_id, names, len(positions), n_positions)
    args: list[Any] = [
        _CDR_LE, *_stamp_split(stamp_ns), *_header_args(frame_id, names), len(positions),
    ]
    for t_ns, row in zip(times_ns, positions):
        args += (n_positions, *row, 0, 0, 0, *divmod(int(t_ns), _NS))
    return s.pack(*args)


_DURATION = struct.Struct("<iI")


def _parse_trajectory(raw: bytes) -> TrajectorySample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    frame_id, off = _read_string(raw, 8)
    names, off = _read_names(raw, off)
    off += _pad(off, 4)
    (n_points,) = _U32.unpack_from(raw, off + 4)
    off += 4
    if 20 * n_points > len(raw):
        raise CdrError(f"{n_points} trajectory points in a {len(raw)}-byte message")
    # the layout encode_joint_trajectory writes (positions and times only): one unpack
    if n_points:
        (n_positions,) = _U32.unpack_from(raw, off + _pad(off, 4) + 4)
        if 8 * n_positions <= len(raw):
            s = _trajectory_struct(frame_id, names, n_points, n_positions)
            if s.size == len(raw):
                values = s.unpack(raw)
                head, step = 7 + 2 * len(names), n_positions + 6
                points = [values[i:i + step] for i in range(head, head + step * n_points, step)]
                if all(p[0] == n_positions and p[-5] == p[-4] == p[-3] == 0 for p in points):
                    return TrajectorySample(sec * _NS + nanosec, names,
                                            tuple(p[-2] + p[-1] * 1e-9 for p in points),
                                            tuple(p[1:1 + n_positions] for p in points))
    times, positions = [], []
    for _ in range(n_points):
        row, off = _read_doubles(raw, off)
        for _ in range(3):  # velocities, accelerations, effort
            _values, off = _read_doubles(raw, off)
        off += _pad(off, 4)
        t_sec, t_nsec = _DURATION.unpack_from(raw, off + 4)
        off += 8
        times.append(t_sec + t_nsec * 1e-9)
        positions.append(row)
    return TrajectorySample(sec * _NS + nanosec, names, tuple(times), tuple(positions))


def decode_joint_trajectory(raw: bytes | Any) -> TrajectorySample:
    """Return the :class:`TrajectorySample` of CDR bytes.

    Or of a ``trajectory_msgs/JointTrajectory`` message.
    """
    return _decode(
        raw, _parse_trajectory, _trajectory_of, "trajectory_msgs.msg", "JointTrajectory"
    )


def _trajectory_of(msg: Any) -> TrajectorySample:
    return TrajectorySample(
        _stamp_of(msg), tuple(msg.joint_names),
        tuple(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points),
        tuple(tuple(p.positions) for p in msg.points),
    )
