"""CDR encoding and decoding of the loop's per-tick messages, for raw publishers and subscriptions.

The three messages every tick carries (DESIGN section 4): ``sensor_msgs/JointState``
(joint_states), ``pantograph_msgs/StateEstimate`` (state_estimate) and
``pantograph_msgs/VoltageCommand`` (cmd_voltage), plus ``rosgraph_msgs/Clock`` (/clock in lockstep)
and the MPC's ``trajectory_msgs/JointTrajectory`` (reference/preview, 20 points at 200 Hz: ~270 us
a message through rclpy's objects). Nodes subscribe to them with ``raw=True`` and publish the bytes
built here, so no Python message object is built on the hot path; on the wire and for every other
subscriber (``ros2 topic echo``, the recorder, a bag) they are the same CDR messages as rclpy's.

Written by hand because no library does this fast enough: rclpy's conversion between CDR and a
Python message costs tens of microseconds per message (the message classes' ``__init__`` and
checked setters), more than the loop's own work per message; these fixed layouts pack and unpack
with one ``struct`` call each. The format is plain CDR, little endian (encapsulation ``00 01``),
as Fast DDS and Cyclone DDS write ROS 2 messages: primitives aligned to their size relative to the
payload (after the 4-byte encapsulation header), strings as uint32 length (with the NUL) + bytes,
sequences as uint32 count + elements (no alignment for an empty sequence). Anything else (big
endian, XCDR2) is handed to rclpy's deserialiser, so a foreign writer still works, slower.
Tests compare both directions with ``rclpy.serialization`` on random contents.

Decoders return the fields the nodes read as plain floats, ``stamp_ns`` in integer nanoseconds,
and accept a ROS message object too (tests and tools call the callbacks with messages).
"""
from __future__ import annotations

import functools
import struct
from typing import Any, NamedTuple, Sequence

_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_BOOL = struct.Struct("<?")
_NS = 1_000_000_000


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


class CdrError(ValueError):
    """Raw bytes that are not a message of the expected type (truncated, wrong lengths)."""


# ------------------------------------------------------------------------------ layout helpers
def _pad(offset: int, size: int) -> int:
    """Padding bytes before an item of alignment ``size`` at payload ``offset``."""
    return -offset % size


def _string_field(text: str, offset: int) -> tuple[str, int]:
    """Struct format of a CDR string at payload ``offset`` (padding, length, bytes + NUL) and the
    offset after it; the length and the bytes are packed as arguments ``len, bytes``.
    """
    pad = _pad(offset, 4)
    n = len(text.encode()) + 1
    return f"{pad}xI{n}s", offset + pad + 4 + n


def _doubles_field(count: int, offset: int, sequence: bool) -> tuple[str, int]:
    """Struct format of ``count`` float64 at ``offset``.

    A sequence (uint32 count first) or a fixed array; returns the format and the offset after it.
    """
    fmt = ""
    if sequence:
        pad = _pad(offset, 4)
        fmt, offset = f"{pad}xI", offset + pad + 4
        if count == 0:
            return fmt, offset
    pad = _pad(offset, 8)
    return fmt + f"{pad}x{count}d", offset + pad + 8 * count


def _stamp_split(stamp_ns: int) -> tuple[int, int]:
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return sec, nanosec


def _text_args(text: str) -> tuple[int, bytes]:
    """The struct arguments of a CDR string: its length with the NUL, its bytes."""
    data = text.encode()
    return len(data) + 1, data


def _header_field(frame_id: str, names: tuple[str, ...] | None = None) -> tuple[str, int]:
    """Struct format of the encapsulation and a ``std_msgs/Header`` (stamp, frame id), then.

    When ``names`` is given, a string sequence (the joint names of JointState and JointTrajectory);
    returns the format and the payload offset after it. Packed with :func:`_header_args`.
    """
    part, off = _string_field(frame_id, 8)
    fmt = "<4siI" + part
    if names is not None:
        pad = _pad(off, 4)
        fmt, off = fmt + f"{pad}xI", off + pad + 4  # the name count
        for name in names:
            part, off = _string_field(name, off)
            fmt += part
    return fmt, off


def _header_args(frame_id: str, names: tuple[str, ...] | None = None) -> tuple[Any, ...]:
    """The struct arguments of :func:`_header_field` after the encapsulation and the stamp."""
    args: list[Any] = [*_text_args(frame_id)]
    if names is not None:
        args.append(len(names))
        for name in names:
            args += _text_args(name)
    return tuple(args)


# ------------------------------------------------------------------------------------- encoders
@functools.lru_cache(maxsize=64)
def _joint_state_struct(frame_id: str, names: tuple[str, ...], n_pos: int, n_vel: int, n_eff: int) -> struct.Struct:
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

    def __init__(self, names: Sequence[str], frame_id: str = "", lengths: tuple[int, int, int] | None = None) -> None:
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
        return self._struct.pack(_CDR_LE, sec, nanosec, *self._head, n_pos, *position, n_vel, *velocity,
                                 n_eff, *effort)


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float], effort: Sequence[float], frame_id: str = "") -> bytes:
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
    return s.pack(_CDR_LE, *_stamp_split(stamp_ns), *_text_args(frame_id), *position, *velocity, *innovation,
                  *_text_args(observer), bool(has_measurement), *measured_position, *applied_voltage)


@functools.lru_cache(maxsize=4)
def _command_struct(frame_id: str) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    part, off = _doubles_field(2, off, sequence=False)
    return struct.Struct(fmt + part)


def encode_voltage_command(stamp_ns: int, voltage: Sequence[float], frame_id: str = "") -> bytes:
    """CDR bytes of a ``pantograph_msgs/VoltageCommand`` (2 voltages [V])."""
    return _command_struct(frame_id).pack(_CDR_LE, *_stamp_split(stamp_ns), *_text_args(frame_id), *voltage)


_CLOCK = struct.Struct("<4siI")


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a ``rosgraph_msgs/Clock``."""
    return _CLOCK.pack(_CDR_LE, *_stamp_split(stamp_ns))


# ------------------------------------------------------------------------------------- decoders
@functools.lru_cache(maxsize=8)
def _doubles_struct(count: int) -> struct.Struct:
    return struct.Struct(f"<{count}d")


def _is_plain_le(raw: bytes) -> bool:
    return raw[:2] == b"\x00\x01"


def _after_string(raw: bytes, off: int) -> int:
    """Payload offset after the CDR string at payload ``off``."""
    off += _pad(off, 4)
    (n,) = _U32.unpack_from(raw, off + 4)
    return off + 4 + n


def _read_string(raw: bytes, off: int) -> tuple[str, int]:
    off += _pad(off, 4)
    (n,) = _U32.unpack_from(raw, off + 4)
    if n == 0 or off + 8 + n - 1 > len(raw):
        raise CdrError("string past the end of the message")
    return raw[off + 8:off + 8 + n - 1].decode(), off + 4 + n


def _read_doubles(raw: bytes, off: int, count: int | None = None) -> tuple[tuple[float, ...], int]:
    """A float64 sequence (``count`` None: uint32 count first) or fixed array at payload ``off``."""
    if count is None:
        off += _pad(off, 4)
        (count,) = _U32.unpack_from(raw, off + 4)
        off += 4
        if count == 0:
            return (), off
        if 8 * count > len(raw):
            raise CdrError(f"sequence of {count} doubles in a {len(raw)}-byte message")
    off += _pad(off, 8)
    return _doubles_struct(count).unpack_from(raw, off + 4), off + 8 * count


def _read_names(raw: bytes, off: int, keep: bool = True) -> tuple[tuple[str, ...], int]:
    """A string sequence (joint names) at payload ``off`` and the offset after it.

    With ``keep`` False the names are skipped, not decoded (joint_states on the hot path), and ()
    returned.
    """
    off += _pad(off, 4)
    (count,) = _U32.unpack_from(raw, off + 4)
    off += 4
    if 4 * count > len(raw):
        raise CdrError(f"{count} joint names in a {len(raw)}-byte message")
    names = []
    for _ in range(count):
        if keep:
            name, off = _read_string(raw, off)
            names.append(name)
        else:
            off = _after_string(raw, off)
    return tuple(names), off


def _decode(raw: bytes | Any, parse, of_message, module: str, name: str):
    """What a decoder returns for ``raw``.

    CDR bytes by ``parse`` (plain CDR, little endian), other encodings through rclpy's
    deserialiser, and a message object by ``of_message``.
    """
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        return of_message(raw)
    if not _is_plain_le(raw):
        return of_message(_fallback(raw, module, name))
    try:
        return parse(raw)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise CdrError(f"not a {name}: {exc}") from None


def _fallback(raw: bytes, module: str, name: str):
    """A message from a writer with another encoding: rclpy's deserialiser."""
    import importlib

    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(raw, getattr(importlib.import_module(module), name))
    except Exception as exc:  # noqa: BLE001 - rclpy raises plain exceptions for bad bytes
        raise CdrError(f"not a {name}: {exc}") from None


def _stamp_of(msg: Any) -> int:
    stamp = msg.header.stamp
    return stamp.sec * _NS + stamp.nanosec


def _parse_joint_state(raw: bytes) -> JointSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    _names, off = _read_names(raw, _after_string(raw, 8), keep=False)
    position, off = _read_doubles(raw, off)
    velocity, off = _read_doubles(raw, off)
    effort, off = _read_doubles(raw, off)
    return JointSample(sec * _NS + nanosec, position, velocity, effort)


def decode_joint_state(raw: bytes | Any) -> JointSample:
    """The :class:`JointSample` of CDR bytes (or of a ``sensor_msgs/JointState``).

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
    return EstimateSample(sec * _NS + nanosec, position, velocity, innovation, observer, has_measurement,
                          measured, applied)


def decode_state_estimate(raw: bytes | Any) -> EstimateSample:
    """The :class:`EstimateSample` of CDR bytes (or of a ``pantograph_msgs/StateEstimate``)."""
    return _decode(raw, _parse_estimate, _estimate_of, "pantograph_msgs.msg", "StateEstimate")


def _estimate_of(msg: Any) -> EstimateSample:
    return EstimateSample(_stamp_of(msg), tuple(msg.position), tuple(msg.velocity), tuple(msg.innovation),
                          msg.observer, bool(msg.has_measurement), tuple(msg.measured_position),
                          tuple(msg.applied_voltage))


def _parse_command(raw: bytes) -> CommandSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    off = _after_string(raw, 8)
    voltage, _off = _read_doubles(raw, off, 2)
    return CommandSample(sec * _NS + nanosec, voltage)


def decode_voltage_command(raw: bytes | Any) -> CommandSample:
    """The :class:`CommandSample` of CDR bytes (or of a ``pantograph_msgs/VoltageCommand``)."""
    return _decode(raw, _parse_command, lambda msg: CommandSample(_stamp_of(msg), tuple(msg.voltage)),
                   "pantograph_msgs.msg", "VoltageCommand")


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
def _trajectory_struct(frame_id: str, names: tuple[str, ...], n_points: int, n_positions: int) -> struct.Struct:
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
    """CDR bytes of a ``trajectory_msgs/JointTrajectory`` whose points carry positions [rad] and
    ``time_from_start`` (``times_ns`` [ns], non-negative) only.
    """
    names = tuple(joint_names)
    n_positions = len(positions[0]) if len(positions) else 0
    if len(times_ns) != len(positions) or any(len(row) != n_positions for row in positions):
        raise ValueError("one time per point and the same number of positions in every point")
    s = _trajectory_struct(frame_id, names, len(positions), n_positions)
    args: list[Any] = [_CDR_LE, *_stamp_split(stamp_ns), *_header_args(frame_id, names), len(positions)]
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
    """The :class:`TrajectorySample` of CDR bytes (or of a ``trajectory_msgs/JointTrajectory``)."""
    return _decode(raw, _parse_trajectory, _trajectory_of, "trajectory_msgs.msg", "JointTrajectory")


def _trajectory_of(msg: Any) -> TrajectorySample:
    return TrajectorySample(_stamp_of(msg), tuple(msg.joint_names),
                            tuple(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points),
                            tuple(tuple(p.positions) for p in msg.points))
