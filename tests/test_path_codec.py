"""The ``path`` topic's hand-written CDR codec against rclpy's serialisation, both ways."""
from __future__ import annotations

import random

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message

from pantograph_common.loop_codec import CdrError
from pantograph_common.path_codec import decode_path, encode_path

RNG = random.Random(20261221)
TEXTS = ["", "a", "ab", "abc", "abcd", "base", "pantograph_base", "ünï"]


def _stamp() -> int:
    return RNG.randrange(0, 2**31) * 10**9 + RNG.randrange(0, 10**9)


def _set_stamp(header, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, 10**9)
    header.frame_id = frame_id


def _message(stamp: int, stamps: list[int], xy: np.ndarray, frames: list[str], frame: str) -> Path:
    msg = Path()
    _set_stamp(msg.header, stamp, frame)
    for ns, (x, y), pose_frame in zip(stamps, xy.tolist(), frames):
        pose = PoseStamped()
        _set_stamp(pose.header, ns, pose_frame)
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


@pytest.mark.parametrize("case", range(40))
def test_path_matches_rclpy_both_ways(case):
    n = [0, 1, 2, 1009][case] if case < 4 else RNG.randrange(0, 60)
    frame = RNG.choice(TEXTS)
    stamp = _stamp()
    stamps = sorted(_stamp() for _ in range(n))
    xy = np.array([[RNG.uniform(-0.3, 0.3), RNG.uniform(-0.3, 0.3)] for _ in range(n)]).reshape(-1,
                                                                                                2)
    msg = _message(stamp, stamps, xy, [frame] * n, frame)

    ours = encode_path(stamp, stamps, xy, frame)
    assert deserialize_message(ours, Path) == msg
    # bytes, and a message object (tests and tools)
    for source in (ours, serialize_message(msg), msg):
        decoded = decode_path(source)
        assert decoded.stamp_ns == stamp and decoded.frame_id == frame
        assert decoded.stamps_ns.dtype == np.int64 and decoded.stamps_ns.tolist() == stamps
        assert decoded.xy.shape == (n, 2) and np.array_equal(decoded.xy, xy)


@pytest.mark.parametrize("case", range(20))
def test_a_foreign_path_with_frames_per_pose_decodes_pose_by_pose(case):
    n = RNG.randrange(2, 30)
    frames = [RNG.choice(TEXTS) for _ in range(n)]
    stamps = [_stamp() for _ in range(n)]
    xy = np.array([[RNG.uniform(-1, 1), RNG.uniform(-1, 1)] for _ in range(n)])
    msg = _message(_stamp(), stamps, xy, frames, RNG.choice(TEXTS))
    msg.poses[0].pose.orientation.z = 0.5  # not ours: read all the same (x, y only)
    decoded = decode_path(serialize_message(msg))
    assert decoded.stamps_ns.tolist() == stamps and np.array_equal(decoded.xy, xy)


def test_truncated_or_corrupt_paths_are_refused():
    good = encode_path(5 * 10**9, [10**9, 2 * 10**9], [[0.1, 0.2], [0.3, 0.4]], "base")
    for bad in (good[:-9], good[:20], good[:12] + b"\xff\xff\xff\x7f" + good[16:]):
        with pytest.raises(CdrError):
            decode_path(bad)
    count_at = 4 + 20  # the pose count: after the stamp (8), "base" (4 + 5) and 3 bytes of padding
    huge = good[:count_at] + (10**6).to_bytes(4, "little") + good[count_at + 4:]
    with pytest.raises(CdrError):
        decode_path(huge)


def test_bad_input_to_the_encoder_is_refused():
    with pytest.raises(ValueError, match="one stamp per pose"):
        encode_path(0, [1, 2, 3], [[0.0, 0.0], [1.0, 1.0]], "base")
