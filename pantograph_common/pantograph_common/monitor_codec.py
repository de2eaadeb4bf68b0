"""CDR decoding of the monitoring topics' messages, for raw subscriptions.

``pantograph_msgs/ControllerState`` (controller/state) and ``geometry_msgs/PointStamped``
(end_effector, reference/ee): what the trajectory generator (a CNC job's saturation time and
contour error) and the main job's recorder read of every message, without building rclpy's Python
message (a ControllerState costs ~50 us that way, more than the reader's own work). Same rules and
fallback as :mod:`.loop_codec` (plain little-endian CDR unpacked here, other encodings through
rclpy's deserialiser, a message object accepted too); tests compare with ``rclpy.serialization``.

Stamps in integer ns; angles [rad], velocities [rad/s], voltages [V], positions [m], solve time
[s].
"""
from __future__ import annotations

import struct
from typing import Any, NamedTuple

from .cdr import _NS, _STAMP, _after_string, _decode, _pad, _read_doubles, _read_string, _stamp_of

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
