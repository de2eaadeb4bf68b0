"""``observer`` node: joint_states -> state_estimate (report 5.2, 6.1-6.3).

Each joint_states message (stamp t_k; position = encoder angle, effort = the voltage applied from
t_k on) updates the selected observer, and the estimate is published with the same stamp. The
observer is chosen by the ``observer`` parameter (``derivative``, ``luenberger``, ``kalman``) and can
be switched at run time (``ros2 param set``, or the controller's ``controller/configure``); the new
one starts from the current estimate. An invalid design is refused and the running one stays.

A repeated stamp (the lockstep simulator asking again) is answered with the last estimate,
unchanged; a negative or older stamp, a non-finite or implausible measurement (|angle| > pi rad,
|voltage| > 100 V) is dropped and counted on /diagnostics. A stamp more than 1 s before or after
the last one means the clock restarted (a new simulator, ROS time stepped) or the loop stalled: the
observer re-initialises from that measurement (``restarts``). Each estimate passes on the encoder
angle and the applied voltage of its joint_states (``measured_position``, ``applied_voltage``).

Whether it sees the driver's rate (pantograph_kinematics.loop_health): a stamp more than 1.5
periods after the last counts the ticks in between as missing (``missing_samples``; the driver
missed them or they were lost); over each second, more than 1 % missing or out of order puts
/diagnostics at WARN with the figure, logged at most once per second, and an INFO when it is over.
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pantograph_common import report
from pantograph_msgs.msg import StateEstimate
from pantograph_kinematics.loop_codec import CdrError, decode_joint_state, encode_state_estimate
from pantograph_kinematics.loop_health import LoopHealth, Share, ThrottledReport
from pantograph_kinematics.node_support import (CONTROL_QOS, DEFAULT_QOS, STREAM_QOS, MAX_JOINT_ANGLE, NAMESPACE, StampSequence, describe,
                                                parameter_values, run_node)

from .configuration import LoopSettings, build_observer, models_from, params_from_mapping
from .controllers import OBSERVER_NAMES
from .design import DesignError

OBSERVER_PARAMETER_PREFIXES = ("derivative", "luenberger", "kalman")
#: Largest plausible applied voltage [V]: beyond the amplifier's reach a message is corrupted.
MAX_VOLTAGE = 100.0
#: The voltage [V] whose no-load speed (gain x V), doubled, bounds how far a joint can move between
#: two samples: the amplifier's +/-10 V. A measured jump beyond it (plus JUMP_MARGIN [rad]) is the
#: plant moved or the encoders re-zeroed, not motion: the observer starts again at the new angles.
VOLTAGE_FOR_SPEED_BOUND = 10.0
JUMP_MARGIN = 0.02


def declare_model_parameters(node: Node) -> None:
    """``model.gain``, ``model.time_constant``, ``model.delay`` per joint (report 4.3 defaults)."""
    node.declare_parameter("model.gain", [report.GAIN] * 2, describe("K per joint [rad/(V s)] (report 4.3)"))
    node.declare_parameter("model.time_constant", [report.TIME_CONSTANT] * 2, describe("tau per joint [s] (report 4.3)"))
    node.declare_parameter("model.delay", [report.DELAY] * 2, describe("input delay d per joint [s] (report 4.3)"))


def model_from_parameters(node: Node, overrides: dict | None = None):
    values = {name: node.get_parameter(name).value for name in ("model.gain", "model.time_constant", "model.delay")}
    values.update({k: v for k, v in (overrides or {}).items() if k.startswith("model.")})
    return models_from(values["model.gain"], values["model.time_constant"], values["model.delay"])


class ObserverNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "observer", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        self.declare_parameter("observer", "kalman", describe(f"observer: one of {', '.join(OBSERVER_NAMES)}"))
        self.declare_parameter("rate", 1000.0, describe("rate of joint_states [Hz] (the driver's rate)", 10.0, 2000.0, read_only=True))
        self.declare_parameter("executor", "events", describe("executor when run alone", read_only=True))
        declare_model_parameters(self)
        self.declare_parameter("derivative.cutoff", 50.0, describe("filtered-derivative cutoff [rad/s] (report 5.4.2)", 1.0, 5000.0))
        self.declare_parameter("derivative.damping", 0.9, describe("filtered-derivative damping (report 5.2)", 0.1, 2.0))
        self.declare_parameter("luenberger.poles", [-400.0, -100.0], describe("Luenberger poles [rad/s] (report 6.2.1)"))
        self.declare_parameter("kalman.q", 50.0, describe("Kalman process noise intensity Q = q I2 (report 6.3)", 1e-9, 1e9))
        self.declare_parameter("kalman.r", 0.1, describe("Kalman measurement noise R (report 6.3)", 1e-12, 1e9))

        self.settings = self._settings()
        self.observer = build_observer(self.settings)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.publisher = self.create_publisher(StateEstimate, "state_estimate", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # raw: the loop's messages are (de)coded by loop_codec, no Python message per tick
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS, raw=True)
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._estimate = b""  # the last state_estimate published (CDR), answered again to a repeat
        self._estimated = ((0.0, 0.0), (0.0, 0.0))  # its position [rad] and velocity [rad/s]
        self._stamps = StampSequence()
        self._initialised = False
        self._pending_switch = None
        self.counters = {"updates": 0, "repeated_stamps": 0, "dropped_old_stamps": 0, "dropped_nonfinite": 0,
                         "dropped_malformed": 0, "dropped_implausible": 0, "restarts": 0, "switches": 0,
                         "refused_configurations": 0, "missing_samples": 0, "reinitialised": 0}
        self._measured: tuple[float, float] | None = None  # the last angles taken [rad]
        self._gap_ns = round(1.5e9 / self.settings.rate)
        self._period_ns = round(1e9 / self.settings.rate)
        self.health = LoopHealth()
        self._health_log = ThrottledReport(f"{self.get_name()} (observer)")
        self.get_logger().info(f"observer up: {self.settings.observer} at {self.settings.rate:.0f} Hz")

    # ------------------------------------------------------------ parameters
    def _settings(self, overrides: dict | None = None) -> LoopSettings:
        values = {**parameter_values(self), **(overrides or {})}
        name = values["observer"]
        params = params_from_mapping(values, name) if name in OBSERVER_PARAMETER_PREFIXES else {}
        return LoopSettings(observer=name, rate=float(values["rate"]), models=model_from_parameters(self, overrides),
                            observer_params=params)

    def _on_set_parameters(self, params) -> SetParametersResult:
        overrides = {p.name: p.value for p in params}
        try:
            settings = self._settings(overrides)
            observer = build_observer(settings)
        except (DesignError, ValueError) as exc:
            self.counters["refused_configurations"] += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_switch = (settings, observer)  # applied between two updates
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ loop
    def _on_joint_states(self, msg: bytes | JointState) -> None:
        """A joint_states (CDR bytes from the raw subscription, or a message)."""
        try:
            stamp, position, _velocity, effort = decode_joint_state(msg)
        except CdrError:
            self.counters["dropped_malformed"] += 1
            return
        order = self._stamps.classify(stamp)
        if order == "repeat":
            self.counters["repeated_stamps"] += 1
            self.publisher.publish(self._estimate)
            return
        if order == "invalid":
            self.counters["dropped_old_stamps"] += 1
            return
        if len(position) != 2 or len(effort) != 2:
            self.counters["dropped_malformed"] += 1
            return
        p0, p1 = position
        e0, e1 = effort
        if not all(math.isfinite(v) for v in (p0, p1, e0, e1)):
            self.counters["dropped_nonfinite"] += 1
            return
        if abs(p0) > MAX_JOINT_ANGLE or abs(p1) > MAX_JOINT_ANGLE or abs(e0) > MAX_VOLTAGE or abs(e1) > MAX_VOLTAGE:
            self.counters["dropped_implausible"] += 1
            return
        last = self._stamps.last_ns
        if order == "next" and last is not None and stamp - last > self._gap_ns:
            self.counters["missing_samples"] += (stamp - last + self._period_ns // 2) // self._period_ns - 1
        if order == "restart" and self._initialised:
            self.counters["restarts"] += 1
            self._initialised = False
        if self._pending_switch is not None:
            self._switch()
        if not self._initialised:
            out = self.observer.reset(position)
            self._initialised = True
        elif self._impossible_jump(stamp, p0, p1):
            # the plant was moved (sim/reset) or the encoders re-zeroed (driver/zero_encoders):
            # start again there, at rest, instead of reading the jump as a velocity
            self.counters["reinitialised"] += 1
            out = self.observer.reset(position)
        else:
            out = self.observer.update(position, effort)
        self._measured = (p0, p1)
        self._stamps.accept(stamp)
        self.counters["updates"] += 1
        self._estimated = (out.position.tolist(), out.velocity.tolist())
        self._estimate = encode_state_estimate(stamp, *self._estimated, out.innovation.tolist(), self.settings.observer,
                                               True, position, effort)
        self.publisher.publish(self._estimate)

    def _impossible_jump(self, stamp: int, p0: float, p1: float) -> bool:
        """Whether the angles moved further since the last sample than the motors can: twice the
        no-load speed (gain x VOLTAGE_FOR_SPEED_BOUND) over the time between the stamps, plus
        JUMP_MARGIN for quantisation and noise."""
        last, last_ns = self._measured, self._stamps.last_ns
        if last is None or last_ns is None:
            return False
        dt = max(stamp - last_ns, self._period_ns) * 1e-9
        bound = [2.0 * m.gain * VOLTAGE_FOR_SPEED_BOUND * dt + JUMP_MARGIN for m in self.settings.models]
        return abs(p0 - last[0]) > bound[0] or abs(p1 - last[1]) > bound[1]

    def _switch(self) -> None:
        settings, observer = self._pending_switch
        self._pending_switch = None
        if self._initialised:
            observer.reset(np.asarray(self._estimated[0]), np.asarray(self._estimated[1]))
        self.settings, self.observer = settings, observer
        self.counters["switches"] += 1
        self.get_logger().info(f"observer switched to {settings.observer}")

    def _publish_diagnostics(self) -> None:
        c = self.counters
        now = time.monotonic()
        seen = c["updates"] + c["missing_samples"]
        verdict = self.health.judge(now, [Share("missing", "joint_states", c["missing_samples"], seen),
                                          Share("out of order", "joint_states", c["dropped_old_stamps"],
                                                c["updates"] + c["dropped_old_stamps"])])
        line = self._health_log.report(now, verdict)
        # one call site per severity: rclpy refuses another severity from the same line
        if line is not None and line[0] == "warn":
            self.get_logger().warning(line[1])
        elif line is not None:
            self.get_logger().info(line[1])
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if self._initialised and not verdict.warn else DiagnosticStatus.WARN,
            name=f"{self.get_fully_qualified_name()}: observer",
            message=f"{self.settings.observer}" + ("" if self._initialised else " (no joint_states yet)")
            + (f"; {verdict.message}" if verdict.warn else ""),
            values=[KeyValue(key=k, value=str(v)) for k, v in self.counters.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
