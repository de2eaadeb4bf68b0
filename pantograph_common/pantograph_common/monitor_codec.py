"""CDR encoding and decoding of the monitoring topics' messages, for raw publishers and readers.

``pantograph_msgs/ControllerState`` (controller/state) and ``geometry_msgs/PointStamped``
(end_effector, reference/ee): what the controller, the ik and the trajectory generator publish and
the generator (a CNC job's saturation time and contour error) and the main job's recorder read,
without rclpy's Python message (a ControllerState costs ~50 us each way, more than the node's own
work). Same rules and fallback as :mod:`.loop_codec` (plain little-endian CDR packed and unpacked
here, other encodings through rclpy's deserialiser, a message object accepted by the decoders);
tests compare with ``rclpy.serialization``.

Stamps in integer ns; angles [rad], velocities [rad/s], voltages [V], positions [m], solve time
[s].
"""
from __future__ import annotations

import functools
import struct
from typing import Any, NamedTuple, Sequence

from .cdr import (_CDR_LE, _NS, _STAMP, _after_string, _decode, _doubles_field, _header_field,
                  _pad, _read_doubles, _read_string, _stamp_of, _stamp_split, _string_field,
                  _text_args)

_TWO_BOOLS = struct.Struct("<??")
_DOUBLE = struct.Struct("<d")


class ControllerSample(NamedTuple):
    """What a reader takes of a ``pantograph_msgs/ControllerState`` (units as the message's)."""

    stamp_ns: int
    controller: str
    observer: str
    mode: str
    reference: tuple[float, float]
    position: tuple[float, float]
    velocity: tuple[float, float]
    error: tuple[float, float]
    command: tuple[float, float]
    saturated: tuple[bool, bool]
    solve_time: float


class PointSample(NamedTuple):
    """What a reader takes of a ``geometry_msgs/PointStamped``: stamp [ns], x, y, z [m]."""

    stamp_ns: int
    x: float
    y: float
    z: float


def _parse_controller_state(raw: bytes) -> ControllerSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    off = _after_string(raw, 8)
    controller, off = _read_string(raw, off)
    observer, off = _read_string(raw, off)
    mode, off = _read_string(raw, off)
    arrays = []
    for _ in range(5):  # reference, position, velocity, error, command
        values, off = _read_doubles(raw, off, 2)
        arrays.append(values)
    saturated = _TWO_BOOLS.unpack_from(raw, off + 4)
    off += 2
    off += _pad(off, 8)
    (solve_time,) = _DOUBLE.unpack_from(raw, off + 4)
    return ControllerSample(sec * _NS + nanosec, controller, observer, mode, *arrays, saturated,
                            solve_time)


def _controller_state_of(msg: Any) -> ControllerSample:
    return ControllerSample(
        _stamp_of(msg), msg.controller, msg.observer, msg.mode, tuple(msg.reference),
        tuple(msg.position), tuple(msg.velocity), tuple(msg.error), tuple(msg.command),
        tuple(bool(v) for v in msg.saturated), msg.solve_time,
    )


def decode_controller_state(raw: bytes | Any) -> ControllerSample:
    """Return the :class:`ControllerSample` of CDR bytes, or of a ControllerState message."""
    return _decode(raw, _parse_controller_state, _controller_state_of, "pantograph_msgs.msg",
                   "ControllerState")


def _parse_point_stamped(raw: bytes) -> PointSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    (x, y, z), _off = _read_doubles(raw, _after_string(raw, 8), 3)
    return PointSample(sec * _NS + nanosec, x, y, z)


def decode_point_stamped(raw: bytes | Any) -> PointSample:
    """Return the :class:`PointSample` of CDR bytes, or of a PointStamped message."""
    return _decode(raw, _parse_point_stamped,
                   lambda msg: PointSample(_stamp_of(msg), msg.point.x, msg.point.y, msg.point.z),
                   "geometry_msgs.msg", "PointStamped")


# ------------------------------------------------------------------------------------- encoders
@functools.lru_cache(maxsize=32)
def _controller_state_struct(frame_id: str, controller: str, observer: str,
                             mode: str) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    for text in (controller, observer, mode):
        part, off = _string_field(text, off)
        fmt += part
    part, off = _doubles_field(10, off, sequence=False)  # reference .. command, 2 each
    fmt, off = fmt + part + "??", off + 2
    part, off = _doubles_field(1, off, sequence=False)
    return struct.Struct(fmt + part)


def encode_controller_state(stamp_ns: int, controller: str, observer: str, mode: str,
                            reference: Sequence[float], position: Sequence[float],
                            velocity: Sequence[float], error: Sequence[float],
                            command: Sequence[float], saturated: Sequence[bool],
                            solve_time: float, frame_id: str = "") -> bytes:
    """CDR bytes of a ``pantograph_msgs/ControllerState`` (each array exactly 2 long)."""
    return _controller_state_struct(frame_id, controller, observer, mode).pack(
        _CDR_LE, *_stamp_split(stamp_ns), *_text_args(frame_id), *_text_args(controller),
        *_text_args(observer), *_text_args(mode), *reference, *position, *velocity, *error,
        *command, bool(saturated[0]), bool(saturated[1]), float(solve_time),
    )


@functools.lru_cache(maxsize=8)
def _point_stamped_struct(frame_id: str) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    part, _off = _doubles_field(3, off, sequence=False)
    return struct.Struct(fmt + part)


def encode_point_stamped(stamp_ns: int, x: float, y: float, z: float = 0.0,
                         frame_id: str = "") -> bytes:
    """CDR bytes of a ``geometry_msgs/PointStamped`` [m]."""
    return _point_stamped_struct(frame_id).pack(_CDR_LE, *_stamp_split(stamp_ns),
                                                *_text_args(frame_id), x, y, z)
