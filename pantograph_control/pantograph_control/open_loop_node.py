"""``open_loop`` node: open-loop voltage experiments for identification (report 4.2, 4.4).

Answers every joint_states message (stamp t_k) with a VoltageCommand stamped t_k, like the
controller does, whose voltage follows a profile of the time since the first joint_states:

- ``profile: square``: per joint, ``amplitude`` [V] square wave of ``period`` [s] (report 4.2:
  0.6 / 1 / 1.5 V), starting positive, so the joint swings out and back;
- ``profile: sine``: per joint, ``amplitude`` [V] sine of ``omega`` [rad/s] (report 4.4);
- ``profile: zero``: 0 V.

After ``duration`` s the command is 0 V. Run it instead of the controller (both publish
cmd_voltage). ``identify <bag>`` turns the recording into K, tau, d and frequency-response points.
"""
from __future__ import annotations

import math

from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import VoltageCommand
from pantograph_common.node_support import CONTROL_QOS, NAMESPACE, STREAM_QOS, run_node
from pantograph_common.parameter_schema import declare

from .node_schemas import open_loop_node_schema


def profile_voltage(profile: str, t: float, amplitude: float, period: float, omega: float,
                    duration: float) -> float:
    """Voltage [V] of one joint's profile at time ``t`` [s] since the start."""
    if t < 0 or t >= duration or amplitude == 0.0:
        return 0.0
    if profile == "square":
        return amplitude if (t % period) < 0.5 * period else -amplitude
    if profile == "sine":
        return amplitude * math.sin(omega * t)
    return 0.0


class OpenLoopNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "open_loop", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        # every parameter from the schema (parameters/open_loop_node.yaml): declared, and refused
        # at start-up with the reason when a value fails its validation
        values = declare(self, open_loop_node_schema())
        self.values = values
        self.t_start: float | None = None
        self.publisher = self.create_publisher(VoltageCommand, "cmd_voltage", STREAM_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS)
        self._command = VoltageCommand()

    def voltage(self, t: float) -> list[float]:
        v = self.values
        return [profile_voltage(v["profile"], t, v["amplitude"][j], v["period"][j], v["omega"][j],
                                v["duration"])
                for j in range(2)]

    def _on_joint_states(self, msg: JointState) -> None:
        t = Time.from_msg(msg.header.stamp).nanoseconds * 1e-9
        if self.t_start is None:
            self.t_start = t
        self._command.header.stamp = msg.header.stamp
        self._command.voltage = self.voltage(t - self.t_start)
        self.publisher.publish(self._command)


def main(args: list[str] | None = None) -> int:
    return run_node(OpenLoopNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
