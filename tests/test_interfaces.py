"""Every message, service and action of pantograph_msgs imports and round-trips.

Through rclpy serialisation; a message published in one process is received in another.
"""
from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from ros_testing import ROOT, wait_for

MSGS = ROOT / "pantograph_msgs"


def interface_names(kind: str) -> list[str]:
    return sorted(p.stem for p in (MSGS / kind).glob(f"*.{kind}"))


def test_every_interface_file_is_in_cmakelists():
    cmake = (MSGS / "CMakeLists.txt").read_text()
    for kind in ("msg", "srv", "action"):
        for name in interface_names(kind):
            assert f'"{kind}/{name}.{kind}"' in cmake, f"{kind}/{name}.{kind} is not generated"


def fill(message, seed: int):
    """Give every field of ``message`` a non-default value, recursively; return the message."""
    rng = np.random.default_rng(seed)
    for field, type_name in message.get_fields_and_field_types().items():
        value = getattr(message, field)
        if type_name in ("double", "float"):
            setattr(message, field, float(rng.normal()))
        elif type_name == "boolean":
            setattr(message, field, True)
        elif type_name == "string":
            setattr(message, field, f"{field}-{seed}")
        elif type_name.startswith(("double[", "float[")):
            size = len(value) if "[" in type_name and not type_name.endswith("[]") else 3
            setattr(message, field, rng.normal(size=size).tolist())
        elif type_name.startswith("boolean["):
            setattr(message, field, [True] * len(value))
        elif type_name.startswith("sequence<double>"):
            setattr(message, field, rng.normal(size=4).tolist())
        elif type_name.startswith("sequence<string>"):
            setattr(message, field, ["a", "b"])
        elif type_name.startswith("sequence<"):
            cls = _sequence_class(message, field)
            setattr(message, field, [fill(cls(), seed + 1), fill(cls(), seed + 2)])
        elif hasattr(value, "get_fields_and_field_types"):
            setattr(message, field, fill(value, seed + 1))
    return message


def _sequence_class(message, field):
    # rosidl exposes the element type in SLOT_TYPES as a NamespacedType
    index = list(message.get_fields_and_field_types()).index(field)
    slot = message.SLOT_TYPES[index]
    element = slot.value_type
    module = importlib.import_module(".".join(element.namespaces))
    return getattr(module, element.name)


def all_message_classes():
    classes = []
    for name in interface_names("msg"):
        classes.append(getattr(importlib.import_module("pantograph_msgs.msg"), name))
    for name in interface_names("srv"):
        srv = getattr(importlib.import_module("pantograph_msgs.srv"), name)
        classes += [srv.Request, srv.Response]
    for name in interface_names("action"):
        action = getattr(importlib.import_module("pantograph_msgs.action"), name)
        classes += [action.Goal, action.Result, action.Feedback]
    return classes


@pytest.mark.parametrize("cls", all_message_classes(), ids=lambda c: c.__qualname__
                         if hasattr(c, "__qualname__") else str(c))
def test_round_trip(cls):
    original = fill(cls(), seed=3)
    data = serialize_message(original)
    assert isinstance(data, bytes) and len(data) > 4
    copy = deserialize_message(data, cls)
    assert copy == original
    assert copy != cls(), "fill() must change something so the round trip is meaningful"


def test_constants_name_controllers_and_observers():
    from pantograph_msgs.msg import ControllerState, PathSpec, StateEstimate

    assert StateEstimate.OBSERVER_KALMAN == "kalman"
    assert {ControllerState.CONTROLLER_PV, ControllerState.CONTROLLER_MPC} == {"pv", "mpc"}
    assert PathSpec.SHAPE_CIRCLE == "circle"


PUBLISHER = """
import sys, time, rclpy
from pantograph_msgs.msg import VoltageCommand
rclpy.init()
node = rclpy.create_node('cross_process_publisher')
pub = node.create_publisher(VoltageCommand, '/pantograph/test_cross_process', 10)
deadline = time.monotonic() + 20
while time.monotonic() < deadline and pub.get_subscription_count() == 0:
    time.sleep(0.01)
for i in range(5):
    pub.publish(VoltageCommand(voltage=[float(i), -float(i)]))
    time.sleep(0.05)
time.sleep(0.5)
node.destroy_node(); rclpy.shutdown()
"""


def test_message_crosses_processes(test_node, start_process):
    import rclpy
    from pantograph_msgs.msg import VoltageCommand

    received = []
    test_node.create_subscription(VoltageCommand, "/pantograph/test_cross_process",
                                  received.append, 10)
    proc = start_process(sys.executable, "-c", PUBLISHER)
    wait_for(lambda: len(received) >= 5, 20.0, "5 messages from the other process",
             spin=lambda: rclpy.spin_once(test_node, timeout_sec=0.05))
    assert [list(m.voltage) for m in received[:5]] == [[float(i), -float(i)] for i in range(5)]
    assert proc.popen.wait(timeout=20) == 0, proc.output()
