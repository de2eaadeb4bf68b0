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
from pantograph_kinematics.node_support import CONTROL_QOS, NAMESPACE, STREAM_QOS, describe, plain, run_node

PROFILES = ("square", "sine", "zero")


def profile_voltage(profile: str, t: float, amplitude: float, period: float, omega: float, duration: float) -> float:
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
        d = self.declare_parameter
        d("profile", "square", describe(f"voltage profile: one of {', '.join(PROFILES)}", read_only=True))
        d("amplitude", [1.0, 0.0], describe("amplitude per joint [V] (|V| <= 10)", read_only=True))
        d("period", [0.5, 0.5], describe("square-wave period per joint [s]", read_only=True))
        d("omega", [1.53, 1.53], describe("sine angular frequency per joint [rad/s]", read_only=True))
        d("duration", 4.0, describe("length of the experiment [s]; 0 V afterwards", 0.0, 3600.0, read_only=True))
        d("executor", "events", describe("executor when run alone", read_only=True))
        values = {name: self.get_parameter(name).value for name in ("profile", "amplitude", "period", "omega", "duration")}
        if values["profile"] not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {values['profile']!r}")
        for name in ("amplitude", "period", "omega"):
            pair = values[name]
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
                raise ValueError(f"{name} needs two finite values (servo_a, servo_b), got {plain(pair)}")
        if any(abs(a) > 10.0 for a in values["amplitude"]):
            raise ValueError(f"amplitude must be within 10 V, got {plain(values['amplitude'])}")
        if any(p <= 0 for p in values["period"]):
            raise ValueError(f"period must be > 0 s, got {plain(values['period'])}")
        self.values = values
        self.t_start: float | None = None
        self.publisher = self.create_publisher(VoltageCommand, "cmd_voltage", STREAM_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS)
        self._command = VoltageCommand()

    def voltage(self, t: float) -> list[float]:
        v = self.values
        return [profile_voltage(v["profile"], t, v["amplitude"][j], v["period"][j], v["omega"][j], v["duration"])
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
