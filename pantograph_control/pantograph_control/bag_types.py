"""What a rosbag2 bag of the stack holds (no rclpy import).

Its topics and their types, the ROS 2 Jazzy typestore with our own interfaces registered from their
*installed* text (``share/pantograph_msgs/msg/*.msg`` and ``srv/*.srv``, so the RIHS01 hashes equal
the ones rosidl generated), and the contract's QoS of each topic (DESIGN sections 4 and 7).
"""
from __future__ import annotations

import functools
import os
import pathlib
from typing import Any

import numpy as np

__all__ = ["INTERFACE_PACKAGES", "LATCHED_TOPICS", "NAMESPACE", "STACK_TOPICS", "STORAGES",
           "STREAM_DEPTH",
           "contract_qos", "interface_share_dir", "make_qos", "make_typestore", "resolve_topic"]

NAMESPACE = "/pantograph"

#: Every topic of the stack (DESIGN section 4) and its type, fully qualified.
STACK_TOPICS: dict[str, str] = {
    "/pantograph/joint_states": "sensor_msgs/msg/JointState",
    "/pantograph/cmd_voltage": "pantograph_msgs/msg/VoltageCommand",
    "/pantograph/state_estimate": "pantograph_msgs/msg/StateEstimate",
    "/pantograph/reference/ee": "geometry_msgs/msg/PointStamped",
    "/pantograph/reference/joints": "pantograph_msgs/msg/JointReference",
    "/pantograph/reference/preview": "trajectory_msgs/msg/JointTrajectory",
    "/pantograph/end_effector": "geometry_msgs/msg/PointStamped",
    "/pantograph/path": "nav_msgs/msg/Path",
    "/pantograph/controller/state": "pantograph_msgs/msg/ControllerState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}

#: Topics published transient local (a late subscriber still gets the last message).
LATCHED_TOPICS = frozenset({"/pantograph/path"})

#: History depth of the stack's stream publishers: ``node_support.STREAM_QOS.depth`` (this module
#: imports no rclpy; a test checks the two agree). ``/diagnostics`` keeps the default 10.
STREAM_DEPTH = 1000

#: Storage plugin names (as ``ros2 bag record -s`` spells them).
STORAGES = ("mcap", "sqlite3")

#: Packages whose installed interface text is registered in the typestore.
INTERFACE_PACKAGES = ("pantograph_msgs",)


# ----------------------------------------------------------------------------- typestore
def interface_share_dir(package: str) -> pathlib.Path:
    """``share/<package>`` of an installed interface package.

    Looked up with ament_index_python when it is importable, else along ``AMENT_PREFIX_PATH``
    (``<prefix>/share/<package>``). Raises ValueError naming the package when it is not found.
    """
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - ament_index_python ships with the ROS wheels
        get_package_share_directory = None
        PackageNotFoundError = LookupError  # type: ignore[assignment,misc]
    if get_package_share_directory is not None:
        try:
            return pathlib.Path(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError, KeyError, LookupError):
            pass
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidate = pathlib.Path(prefix) / "share" / package
        if (candidate / "msg").is_dir() or (candidate / "srv").is_dir():
            return candidate
    raise ValueError(
        f"interface package {package!r} is not installed (not in the ament index nor under "
        "AMENT_PREFIX_PATH): build the workspace and source scripts/env.sh")


def _interface_types(package: str) -> dict[str, Any]:
    """Type definitions of ``package``'s installed .msg and .srv files (rosbags format)."""
    from rosbags.typesys import get_types_from_msg

    share = interface_share_dir(package)
    types: dict[str, Any] = {}
    for path in sorted((share / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    for path in sorted((share / "srv").glob("*.srv")):
        # a service is two messages, <Name>_Request and <Name>_Response, split at '---'
        text = path.read_text()
        request, _sep, response = text.partition("\n---")
        response = response.split("\n", 1)[1] if "\n" in response else ""
        for part, text_part in (("Request", request), ("Response", response)):
            # parsed as <pkg>/msg/... so that relative field types resolve to <pkg>/msg, then
            # filed under <pkg>/srv/<Name>_Request|_Response as rosidl names (and hashes) it
            parsed = get_types_from_msg(text_part, f"{package}/msg/{path.stem}_{part}")
            types.update({f"{package}/srv/{path.stem}_{part}": d for d in parsed.values()})
    if not types:
        raise ValueError(f"no .msg or .srv file found under {share}")
    return types


@functools.lru_cache(maxsize=8)
def make_typestore(packages: tuple[str, ...] = INTERFACE_PACKAGES):
    """Return a ROS 2 Jazzy typestore with ``packages`` registered.

    The base is ``rosbags.typesys.Stores.ROS2_JAZZY``.

    Cached: the same typestore object is returned for the same packages. Raises ValueError when
    an interface package is not installed.
    """
    from rosbags.typesys import Stores, get_typestore

    if isinstance(packages, str):
        packages = (packages,)
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for package in packages:
        types.update(_interface_types(package))
    store.register(types)
    return store


# ----------------------------------------------------------------------------- QoS
def make_qos(reliability: str = "reliable", durability: str = "volatile", depth: int = 10,
             history: str = "keep_last"):
    """Return a rosbags ``Qos`` (offered-QoS metadata of a bag topic) from policy names.

    Names as rclpy / ``ros2 topic info -v`` spell them, case-insensitive: reliability
    ``reliable|best_effort|system_default|unknown``, durability ``volatile|transient_local|...``,
    history ``keep_last|keep_all|unknown``. Deadline, lifespan and lease duration are infinite
    (0 s), liveliness automatic.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def pick(enum, name: str, what: str):
        try:
            return enum[str(name).upper()]
        except KeyError:
            raise ValueError(f"unknown {what} {name!r}; choose one of "
                             f"{[m.name.lower() for m in enum]}") from None

    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 0:
        raise ValueError(f"depth must be an integer >= 0, got {depth!r}")
    zero = QosTime(0, 0)
    return Qos(pick(QosHistory, history, "history"), int(depth),
               pick(QosReliability, reliability, "reliability"),
               pick(QosDurability, durability, "durability"), zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def contract_qos(topic: str):
    """Return the QoS the stack's publishers offer on ``topic`` (DESIGN section 4).

    Reliable and volatile, depth :data:`STREAM_DEPTH` on the stack's streams, 10 on
    ``/diagnostics`` and any other topic; ``path`` transient local, depth 1.
    """
    if topic in LATCHED_TOPICS:
        return make_qos(durability="transient_local", depth=1)
    if topic in STACK_TOPICS and topic != "/diagnostics":
        return make_qos(depth=STREAM_DEPTH)
    return make_qos()


def resolve_topic(name: str, namespace: str = NAMESPACE) -> str:
    """Fully qualified topic name: relative names are resolved in ``namespace``."""
    name = str(name).strip()
    if not name:
        raise ValueError("topic name must not be empty")
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name.lstrip("~/")

