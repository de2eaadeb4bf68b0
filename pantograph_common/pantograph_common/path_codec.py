"""CDR encoding and decoding of ``nav_msgs/Path``, the trajectory generator's ``path`` topic.

A path carries one ``geometry_msgs/PoseStamped`` per sample of the trajectory (a thousand for the
report's 10 s circle at the default 10 ms sample period). Through rclpy's message objects each
pose is built, serialised and deserialised one by one, which in a one-process stack stalls the
control loop at every path start. Written by hand for the same reason as :mod:`.loop_codec`, with
the layout rules and helpers of :mod:`.cdr`. Encoding is one ``struct`` call; decoding one
``struct`` call for the layout the generator writes (one frame id for every pose) and a walk pose
by pose otherwise. Tests compare both directions with ``rclpy.serialization``.

The generator's poses have z = 0 and the identity orientation; decoding returns the stamps and
the (x, y) positions only (what the ik reads), in ns and m.
"""
from __future__ import annotations

import functools
import struct
from typing import Any, NamedTuple, Sequence

import numpy as np

from .cdr import (
    _CDR_LE, _NS, _STAMP, _U32, CdrError, _decode, _header_args, _header_field, _pad,
    _read_doubles, _read_string, _stamp_of, _stamp_split, _string_field, _text_args,
)

__all__ = ["PathSample", "encode_path", "decode_path"]

#: Values :func:`_path_struct` unpacks before the first pose (encapsulation, stamp (2), frame id
#: (length, bytes), pose count) and per pose (stamp (2), frame id (length, bytes), position (3),
#: orientation (4)).
_HEAD_VALUES, _POSE_VALUES = 6, 11


class PathSample(NamedTuple):
    """What the ik reads of a ``nav_msgs/Path``.

    The path's stamp [ns] and frame, each pose's stamp [ns] (int64, shape (N,)) and position [m]
    (shape (N, 2)).
    """

    stamp_ns: int
    frame_id: str
    stamps_ns: np.ndarray
    xy: np.ndarray


@functools.lru_cache(maxsize=8)
def _path_struct(frame_id: str, pose_frame_id: str, n_poses: int) -> struct.Struct:
    fmt, off = _header_field(frame_id)
    pad = _pad(off, 4)
    fmt, off = fmt + f"{pad}xI", off + pad + 4  # the pose count
    for _ in range(n_poses):
        pad = _pad(off, 4)
        fmt, off = fmt + f"{pad}xiI", off + pad + 8  # the pose's stamp
        part, off = _string_field(pose_frame_id, off)
        pad = _pad(off, 8)
        fmt, off = fmt + part + f"{pad}x7d", off + pad + 56  # position and orientation
    return struct.Struct(fmt)


def encode_path(
    stamp_ns: int, stamps_ns: Sequence[int], xy: Sequence[Sequence[float]], frame_id: str
) -> bytes:
    """Return the CDR bytes of a ``nav_msgs/Path`` of the trajectory's samples.

    Stamped ``stamp_ns``; its poses have frame ``frame_id``, stamps ``stamps_ns`` [ns], positions
    ``xy`` [m], z = 0 and identity orientation.
    """
    stamps = [int(v) for v in stamps_ns]
    points = np.asarray(xy, dtype=float).reshape(-1, 2).tolist()
    if len(stamps) != len(points):
        raise ValueError(f"one stamp per pose: {len(stamps)} stamps, {len(points)} positions")
    s = _path_struct(frame_id, frame_id, len(points))
    text = _text_args(frame_id)
    args: list[Any] = [_CDR_LE, *_stamp_split(stamp_ns), *_header_args(frame_id), len(points)]
    for ns, (x, y) in zip(stamps, points):
        args += (*divmod(ns, _NS), *text, x, y, 0.0, 0.0, 0.0, 0.0, 1.0)
    return s.pack(*args)


def _parse_path(raw: bytes) -> PathSample:
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    frame_id, off = _read_string(raw, 8)
    off += _pad(off, 4)
    (n_poses,) = _U32.unpack_from(raw, off + 4)
    off += 4
    if 68 * n_poses > len(raw):
        raise CdrError(f"{n_poses} poses in a {len(raw)}-byte message")
    if n_poses == 0:
        return PathSample(
            sec * _NS + nanosec, frame_id, np.zeros(0, dtype=np.int64), np.zeros((0, 2))
        )
    pose_frame, _ = _read_string(raw, off + _pad(off, 4) + 8)
    s = _path_struct(frame_id, pose_frame, n_poses)
    if s.size == len(raw):  # the generator's layout (one frame id): one unpack
        poses = s.unpack(raw)[_HEAD_VALUES:]
        field = lambda k: poses[k::_POSE_VALUES]  # noqa: E731 - the k-th value of every pose
        if len(set(field(2))) == 1 and len(set(field(3))) == 1:  # one frame id for every pose
            stamps = np.array(field(0), dtype=np.int64) * _NS + np.array(field(1), dtype=np.int64)
            return PathSample(
                sec * _NS + nanosec, frame_id, stamps, np.column_stack((field(4), field(5)))
            )
    stamps_list, xy_list = [], []
    for _ in range(n_poses):
        off += _pad(off, 4)
        p_sec, p_nanosec = _STAMP.unpack_from(raw, off + 4)
        _frame, off = _read_string(raw, off + 8)
        (x, y, *_rest), off = _read_doubles(raw, off, 7)  # position, orientation
        stamps_list.append(p_sec * _NS + p_nanosec)
        xy_list.append((x, y))
    return PathSample(sec * _NS + nanosec, frame_id, np.array(stamps_list, dtype=np.int64),
                      np.array(xy_list, dtype=float).reshape(-1, 2))


def _path_of(msg: Any) -> PathSample:
    return PathSample(
        _stamp_of(msg),
        msg.header.frame_id,
        np.array([_stamp_of(p) for p in msg.poses], dtype=np.int64),
        np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses], dtype=float).reshape(
            -1, 2
        ),
    )


def decode_path(raw: bytes | Any) -> PathSample:
    """Return the :class:`PathSample` of CDR bytes (or of a ``nav_msgs/Path``)."""
    return _decode(raw, _parse_path, _path_of, "nav_msgs.msg", "Path")
