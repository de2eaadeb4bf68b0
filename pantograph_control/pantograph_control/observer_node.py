"""``observer`` node: joint_states -> state_estimate (report 5.2, 6.1-6.3).

Each joint_states message (stamp t_k; position = encoder angle, effort = the voltage applied from
t_k on) updates the selected observer, and the estimate is published with the same stamp. The
observer is chosen by the ``observer`` parameter (a plugin, :mod:`pantograph_control.plugins`: ours
are ``derivative``, ``luenberger``, ``kalman``; the parameters are declared and validated from the
schemas of :mod:`pantograph_control.node_schemas`) and can be switched at run time (``ros2 param
set``, or the controller's ``controller/configure``); the new one starts from the current estimate.
An invalid design is refused and the running one stays.

A repeated stamp (the lockstep simulator asking again) is answered with the last estimate,
unchanged; a negative or older stamp, a non-finite or implausible measurement (|angle| > pi rad,
|voltage| > 100 V) is dropped and counted on /diagnostics. A stamp more than 1 s before or after
the last one means the clock restarted (a new simulator, ROS time stepped) or the loop stalled: the
observer re-initialises from that measurement (``restarts``). A gap of more than
``MEASUREMENT_GAP`` (0.25 s: the link to the driver was down, longer than the driver's command
watchdog, so the motors had 0 V meanwhile) re-initialises it too, at the new angles and at rest
(``reinitialised``): the filter would otherwise take the gap for one tick and keep the velocity the
joints had before it. Each estimate passes on the encoder angle and the applied voltage of its
joint_states (``measured_position``, ``applied_voltage``).

Whether it sees the driver's rate (pantograph_common.loop_health): a stamp more than 1.5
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

from pantograph_msgs.msg import StateEstimate
from pantograph_common.loop_codec import CdrError, decode_joint_state, encode_state_estimate
from pantograph_common.loop_health import LoopHealth, Share, ThrottledReport
from pantograph_common.node_support import (CONTROL_QOS, DEFAULT_QOS, STREAM_QOS,
                                                MAX_JOINT_ANGLE, NAMESPACE, StampSequence,
                                                parameter_values, node_main, publish_diagnostics,
                                                scheduling_of,
                                                count_unordered, log_report)
from pantograph_common.parameter_schema import declare

from . import plugins
from .configuration import LoopSettings, build_observer, models_from
from .joint_designs import DesignError
from .node_schemas import observer_node_schema, plugin_values, refusals
from .observer_checks import (JUMP_MARGIN, MAX_VOLTAGE, MEASUREMENT_GAP,  # noqa: F401
                              VOLTAGE_FOR_SPEED_BOUND, impossible_jump)

def model_from_parameters(node: Node, overrides: dict | None = None):
    values = {name: node.get_parameter(name).value for name in ("model.gain",
                                                                "model.time_constant",
                                                                "model.delay")}
    values.update({k: v for k, v in (overrides or {}).items() if k.startswith("model.")})
    return models_from(values["model.gain"], values["model.time_constant"], values["model.delay"])


class ObserverNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "observer", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        # every parameter from the schemas: the node's, the model's, each observer plugin's under
        # its prefix (parameters/*.yaml; node_schemas)
        self.schema = observer_node_schema()
        declare(self, self.schema)

        self.settings = self._settings()
        self.observer = build_observer(self.settings)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.publisher = self.create_publisher(StateEstimate, "state_estimate", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # raw: the loop's messages are (de)coded by loop_codec, no Python message per tick
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS,
                                 raw=True)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._estimate = b""  # the last state_estimate published (CDR), answered again to a repeat
        self._estimated = ((0.0, 0.0), (0.0, 0.0))  # its position [rad] and velocity [rad/s]
        self._stamps = StampSequence()
        self._initialised = False
        self._pending_switch = None
        self.counters = {"updates": 0, "repeated_stamps": 0, "dropped_old_stamps": 0,
                         "dropped_nonfinite": 0,
                         "dropped_malformed": 0, "dropped_implausible": 0, "restarts": 0,
                         "switches": 0,
                         "refused_configurations": 0, "missing_samples": 0, "reinitialised": 0}
        self._measured: tuple[float, float] | None = None  # the last angles taken [rad]
        # |difference| of the last two angles taken / their dt [rad/s]
        self._measured_speed = (0.0, 0.0)
        self._gap_ns = round(1.5e9 / self.settings.rate)
        self._period_ns = round(1e9 / self.settings.rate)
        self.health = LoopHealth()
        self._health_log = ThrottledReport(f"{self.get_name()} (observer)")
        self.get_logger().info(f"observer up: {self.settings.observer} at "
                               f"{self.settings.rate:.0f} Hz")

    # ------------------------------------------------------------ parameters
    def _settings(self, overrides: dict | None = None) -> LoopSettings:
        values = {**parameter_values(self), **(overrides or {})}
        plugin = plugins.observer_plugin(values["observer"])
        settings = LoopSettings(observer=values["observer"], rate=float(values["rate"]),
                                models=model_from_parameters(self, overrides))
        settings.observer_params = plugin.design(plugin_values(values, plugin.prefix), settings)
        return settings

    def _on_set_parameters(self, params) -> SetParametersResult:
        refused = refusals(self.schema, ((p.name, p.value) for p in params))
        if refused:
            self.counters["refused_configurations"] += 1
            return SetParametersResult(successful=False, reason="; ".join(refused))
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
        """Handle a joint_states (CDR bytes from the raw subscription, or a message)."""
        try:
            stamp, position, _velocity, effort = decode_joint_state(msg)
        except CdrError:
            self.counters["dropped_malformed"] += 1
            return
        order = self._stamps.classify(stamp)
        # a repeated stamp with other angles is the driver reading its encoders again after the
        # plant was moved (sim/reset) or re-zeroed (``refresh``): the observer starts again there,
        # below; the same angles again are answered with the last estimate
        if order == "invalid" or (order == "repeat" and (self._measured is None
                                                         or tuple(position) == self._measured)):
            count_unordered(order, self.counters, self.publisher.publish, self._estimate)
            return
        if len(position) != 2 or len(effort) != 2:
            self.counters["dropped_malformed"] += 1
            return
        p0, p1 = position
        e0, e1 = effort
        if not all(math.isfinite(v) for v in (p0, p1, e0, e1)):
            self.counters["dropped_nonfinite"] += 1
            return
        if (abs(p0) > MAX_JOINT_ANGLE or abs(p1) > MAX_JOINT_ANGLE or abs(e0) > MAX_VOLTAGE
                or abs(e1) > MAX_VOLTAGE):
            self.counters["dropped_implausible"] += 1
            return
        last = self._stamps.last_ns
        if order == "next" and last is not None and stamp - last > self._gap_ns:
            self.counters["missing_samples"] += ((stamp - last + self._period_ns // 2)
                                                 // self._period_ns - 1)
        if order == "restart" and self._initialised:
            self.counters["restarts"] += 1
            self._initialised = False
        if self._pending_switch is not None:
            self._switch()
        reinit = True
        if not self._initialised:
            out = self.observer.reset(position)
            self._initialised = True
        elif (order == "repeat"
              or impossible_jump(stamp, p0, p1, self._measured, last, self._period_ns,
                                 self._estimated[1], self._measured_speed, self.settings.models)
              or (last is not None and stamp - last > MEASUREMENT_GAP * 1e9)):
            # the plant was moved (sim/reset) or the encoders re-zeroed (driver/zero_encoders), or
            # the measurements stopped for longer than the watchdog: start again there, at rest,
            # instead of reading the jump as a velocity or the gap as one tick
            self.counters["reinitialised"] += 1
            out = self.observer.reset(position)
        else:
            out = self.observer.update(position, effort)
            reinit = False
        if not reinit and self._measured is not None and last is not None and stamp > last:
            dt = (stamp - last) * 1e-9
            self._measured_speed = (abs(p0 - self._measured[0]) / dt,
                                    abs(p1 - self._measured[1]) / dt)
        else:
            self._measured_speed = (0.0, 0.0)
        self._measured = (p0, p1)
        self._stamps.accept(stamp)
        self.counters["updates"] += 1
        self._estimated = (out.position.tolist(), out.velocity.tolist())
        self._estimate = encode_state_estimate(stamp, *self._estimated, out.innovation.tolist(),
                                               self.settings.observer,
                                               True, position, effort)
        self.publisher.publish(self._estimate)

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
        verdict = self.health.judge(now,
                                    [Share("missing", "joint_states", c["missing_samples"], seen),
                                          Share("out of order", "joint_states",
                                                c["dropped_old_stamps"],
                                                c["updates"] + c["dropped_old_stamps"])])
        log_report(self.get_logger(), self._health_log.report(now, verdict))
        status = DiagnosticStatus(
            level=(DiagnosticStatus.OK if self._initialised and not verdict.warn
                   else DiagnosticStatus.WARN),
            name=f"{self.get_fully_qualified_name()}: observer",
            message=f"{self.settings.observer}"
            + ("" if self._initialised else " (no joint_states yet)")
            + (f"; {verdict.message}" if verdict.warn else ""),
            values=[KeyValue(key=k, value=str(v)) for k, v in
                    {**self.counters, "scheduling": scheduling_of(self)}.items()],
        )
        publish_diagnostics(self, self.diagnostics_pub, status)


main = node_main(ObserverNode)


if __name__ == "__main__":
    raise SystemExit(main())
