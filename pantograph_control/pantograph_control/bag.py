"""rosbag2 helpers of the stack (no rclpy import).

Typestore, writer, reader into numpy arrays (:mod:`.bag_types`, :mod:`.bag_writer`,
:mod:`.bag_reader`; their names re-exported here).

DESIGN section 7, "Recording, checked here": bags are written with ``rosbags`` (rosbag2 format
version 9, MCAP by default, sqlite3 on request). The CDR bytes an rclpy ``raw=True``
subscription hands over go into the bag unchanged; the message definitions and RIHS01 type
hashes come from a ROS 2 Jazzy typestore in which our own types are registered from the
*installed* interface text (``share/pantograph_msgs/msg/*.msg`` and ``srv/*.srv``), so the hashes
equal the ones rosidl generated (``share/<pkg>/msg/<Type>.json``) and a real ``ros2 bag info`` /
``ros2 bag play`` accepts the bag.

Reading (:func:`read_bag`) turns every topic into a :class:`TopicData`: receive times, header
stamps and each numeric field as a numpy array (arrays of fixed length become 2-D columns), for
the analysis and identification tools. Times in s, everything else in the message's units.
"""
from __future__ import annotations

from .bag_reader import TopicData, bag_summary, read_bag
from .bag_types import (INTERFACE_PACKAGES, LATCHED_TOPICS, NAMESPACE, STACK_TOPICS, STORAGES,
                        STREAM_DEPTH,
                        contract_qos, interface_share_dir, make_qos, make_typestore, resolve_topic)
from .bag_writer import BagWriter

__all__ = [
    "NAMESPACE",
    "LATCHED_TOPICS",
    "STACK_TOPICS",
    "STORAGES",
    "INTERFACE_PACKAGES",
    "TopicData",
    "BagWriter",
    "make_typestore",
    "interface_share_dir",
    "make_qos",
    "contract_qos",
    "STREAM_DEPTH",
    "resolve_topic",
    "read_bag",
    "bag_summary",
]
