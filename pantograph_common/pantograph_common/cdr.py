"""Plain CDR (little endian) layout rules and helpers shared by the hand-written codecs.

The format is plain CDR, little endian (encapsulation ``00 01``), as Fast DDS and Cyclone DDS write
ROS 2 messages: primitives aligned to their size relative to the payload (after the 4-byte
encapsulation header), strings as uint32 length (with the NUL) + bytes, sequences as uint32 count
+ elements (no alignment for an empty sequence). Anything else (big endian, XCDR2) is handed to
rclpy's deserialiser (:func:`_decode`). Offsets in bytes, stamps in integer nanoseconds. Used by
:mod:`.loop_codec` and :mod:`.path_codec`; no ROS import at module level.
"""
from __future__ import annotations

import functools
import struct
from typing import Any

_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_BOOL = struct.Struct("<?")
_NS = 1_000_000_000


class CdrError(ValueError):
    """Raw bytes that are not a message of the expected type (truncated, wrong lengths)."""


# ------------------------------------------------------------------------------ layout helpers
def _pad(offset: int, size: int) -> int:
    """Return padding bytes before an item of alignment ``size`` at payload ``offset``."""
    return -offset % size


def _string_field(text: str, offset: int) -> tuple[str, int]:
    """Return the struct format of a CDR string at payload ``offset``.

    The format covers padding, length, bytes + NUL; also the offset after it. The length and the
    bytes are packed as arguments ``len, bytes``.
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
    """Return the struct arguments of a CDR string: its length with the NUL, its bytes."""
    data = text.encode()
    return len(data) + 1, data


def _header_field(frame_id: str, names: tuple[str, ...] | None = None) -> tuple[str, int]:
    """Return the struct format of the encapsulation and a ``std_msgs/Header`` (stamp, frame id).

    Then, when ``names`` is given, a string sequence (the joint names of JointState and
    JointTrajectory); also the payload offset after it. Packed with :func:`_header_args`.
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
    """Return the struct arguments of :func:`_header_field` after encapsulation and stamp."""
    args: list[Any] = [*_text_args(frame_id)]
    if names is not None:
        args.append(len(names))
        for name in names:
            args += _text_args(name)
    return tuple(args)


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
    """Return a float64 sequence or fixed array at payload ``off``.

    ``count`` None: a uint32 count comes first.
    """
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
    """Return a string sequence (joint names) at payload ``off`` and the offset after it.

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
    """Return what a decoder returns for ``raw``.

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
    """Return a message from a writer with another encoding: rclpy's deserialiser."""
    import importlib

    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(raw, getattr(importlib.import_module(module), name))
    except Exception as exc:  # noqa: BLE001 - rclpy raises plain exceptions for bad bytes
        raise CdrError(f"not a {name}: {exc}") from None


def _stamp_of(msg: Any) -> int:
    stamp = msg.header.stamp
    return stamp.sec * _NS + stamp.nanosec
