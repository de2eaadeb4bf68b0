"""The servo driver node: the one node that owns servo I/O (DESIGN sections 3 and 4).

Each tick k of its rate it lets the backend advance one period (a simulated plant integrates; on
hardware time passes by itself), reads the encoders, asks the safety layer for the voltage to
apply (the newest valid ``cmd_voltage``, clamped, slew-limited, 0 V on watchdog, e-stop or a
joint-limit/workspace violation), writes it, and publishes ``joint_states`` stamped t_k with
position = encoder angle [rad], velocity = filtered difference [rad/s], effort = applied voltage
[V]. The controller answers with a command stamped t_k, applied at tick k+1.

The loop runs in real time (:mod:`pantograph_driver.loop_timing`): a timer on the steady clock,
stamps in ROS time; the simulator's parameters of simulated time (``mode: lockstep``,
``lockstep_*``, ``timing_faults.*``) are refused. The hooks a node of another clock overrides (the
simulator's lockstep, pantograph_sim): :meth:`ServoDriverNode.node_schema`, ``_check_overrides``,
``_configure_time`` (the tick's time ``_now``, the commands' ``command_transport``, the
``before_output``, ``on_stamp`` and ``on_answer`` callbacks), ``_tick_clock``, ``_start_ticking``
and ``_started``. The I/O of a tick, the card's own watchdog (``arm_hardware_watchdog``) and the
combined read/write of the Quanser card are :mod:`pantograph_driver.servo_io`'s.

Whether the loop holds its rate, and what /diagnostics show:
:mod:`pantograph_driver.driver_diagnostics`.

Backend parameters are declared from the backend constructor's keyword arguments as
``<backend>.<argument>`` (:mod:`pantograph_driver.backend_parameters`; for example
``quanser.amplifier_gain``); those the backend lists in ``required_parameters`` have no default.

``--check-signs`` (parameter ``check_signs``): before the loop starts, the bench check of the
signs and the amplifier gain (:mod:`pantograph_driver.sign_check`); if the signs disagree with
the parameters ``driver/enable`` is refused for the life of the node.

One writer of ``cmd_voltage`` at a time (:mod:`pantograph_driver.command_writers`): while two
writers answer the same ticks with different voltages, every command is refused and the motors get
0 V; logged at WARN once per conflict (INFO when over), on /diagnostics at WARN.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from pantograph_msgs.msg import VoltageCommand
from pantograph_common.loop_codec import CdrError, JointStateWriter
from pantograph_common.loop_codec import decode_voltage_command
from pantograph_common.loop_health import LoopHealth, ThrottledReport
from pantograph_common.node_support import CONTROL_QOS, DEFAULT_QOS, JOINT_NAMES, NAMESPACE
from pantograph_common.node_support import STREAM_QOS, log_report, run_node, scheduling_of
from pantograph_common.parameter_schema import Schema, package_schema
from pantograph_common.parameter_schema import declare as declare_schema

from .backend import BackendError, ServoBackend
from .backend_parameters import declare_backend
from .command_intake import CommandIntake
from .command_writers import WriterGuard
from .driver_services import DriverServices
from .driver_diagnostics import IoCallRate, driver_summary, health_checks, sign_check_values
from .safety import SafetyConfig, SafetyLayer
from .safety_config import SAFETY_PARAMETERS, workspace_guard
from .loop_timing import TickClock, VelocityFilter, period_p99_detail, period_statistics
from .loop_timing import refuse_simulated_time
from .servo_io import ServoIO
from .sign_check import SignCheck, SignCheckConfig


def driver_node_schema(default_backend: str = "quanser") -> Schema:
    """Return the driver's parameters (``parameters/driver_node.yaml``).

    ``backend`` defaults to ``default_backend``.
    """
    schema = package_schema(__package__, "driver_node")
    schema.specs["backend"] = dataclasses.replace(schema.specs["backend"], default=default_backend)
    return schema


class ServoDriverNode(DriverServices, Node):
    """Owns the servo loop; see the module docstring. ``backend`` defaults to the parameter."""

    def __init__(self, node_name: str = "driver", default_backend: str = "quanser",
                 **kwargs: Any) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        # the schema's parameters (parameters/driver_node.yaml); ValueError with every reason
        self._schema = self.node_schema(default_backend)
        overrides = {name: param.value for name, param in self._parameter_overrides.items()}
        self._check_overrides(overrides, overrides.get("backend", default_backend))
        p = declare_schema(self, self._schema)
        self.period = 1.0 / p["rate"]
        self.backend: ServoBackend = declare_backend(self, p["backend"], self.period)
        self.simulated = bool(getattr(self.backend, "simulated", False))
        self.mode = p["mode"]
        # the clock's hooks (module docstring): real time here
        self._now: Callable[[], tuple[float, int]] = self._ros_time
        self.command_transport: Any = None
        self.before_output: Callable[[], None] | None = None
        self.on_stamp: Callable[[int], None] | None = None
        self.on_answer: Callable[[int], None] | None = None
        self._configure_time(p)
        self.safety = SafetyLayer(self._safety_config())
        self.safety.on_event = self._log_safety_event
        self.writer_guard = WriterGuard(timeout=float(self.get_parameter("writer_timeout").value))
        self.backend.open()
        # the card's own watchdog: 0 V if the node stops ticking (twice the command watchdog time);
        # armed at the first tick (module docstring)
        hardware_watchdog = (self.get_parameter("watchdog_periods").value * self.period * 2.0
                             if p["arm_hardware_watchdog"]
                             and self.backend.supports_watchdog else 0.0)
        self.io = ServoIO(self.backend, self.safety, self.period, hardware_watchdog,
                          self._log_backend_error)
        self.sign_check: SignCheck | None = None
        self._sign_refusal: str | None = None
        if p["check_signs"]:
            try:
                self._check_signs()
            except BaseException:
                self.backend.close()  # 0 V and the card released: the node is not built
                raise

        self.velocity = VelocityFilter(p["velocity_filter_cutoff"], self.period)
        self.tick_count = 0
        self._last_stamp_ns = -1
        self.clock = self._tick_clock(p, time.monotonic())
        self.commands = CommandIntake(self.safety, self.period, self.command_transport)
        self.health = LoopHealth()
        self._health_log = ThrottledReport(f"{self.get_name()} (servo driver)")
        self._ticks_at_judge = 0
        self._closed = False
        self._io_rate = IoCallRate()

        self.joint_states_pub = self.create_publisher(JointState, "joint_states", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # raw: the loop's messages are (de)coded by loop_codec, no Python message per tick
        self.create_subscription(VoltageCommand, "cmd_voltage", self._on_command, CONTROL_QOS,
                                 raw=True)
        self.create_service(SetBool, "driver/enable", self._on_enable)
        self.create_service(Trigger, "driver/estop", self._on_estop)
        self.create_service(Trigger, "driver/zero_encoders", self._on_zero_encoders)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._joint_state_writer = JointStateWriter(JOINT_NAMES)
        self._joint_state = self._joint_state_writer.pack(0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._start_ticking(p, steady)
        self.create_timer(1.0 / p["diagnostics_rate"], self.publish_diagnostics, clock=steady)
        if p["auto_enable"]:
            self._first_read_then_enable()
        self.get_logger().info(
            f"servo driver up: backend {self.backend.name}, {p['rate']:.0f} Hz, mode {self.mode}, "
            f"safety {self.safety.state.name}"
        )
        self._started()

    # ---------------------------------------------------------------- the clock's hooks
    @classmethod
    def node_schema(cls, default_backend: str) -> Schema:
        """Return the node's parameters, ``backend`` defaulting to ``default_backend``."""
        return driver_node_schema(default_backend)

    def _check_overrides(self, overrides: dict[str, Any], backend: str) -> None:
        """Refuse the overrides (name -> value) this node does not run with (ValueError)."""
        refuse_simulated_time(overrides, backend)

    def _configure_time(self, p: dict[str, Any]) -> None:
        """Set the clock's hooks from the parameters ``p`` (module docstring): none here."""

    def _tick_clock(self, p: dict[str, Any], wall: float) -> TickClock:
        """Return the tick clock, built at steady time ``wall`` [s]: real time."""
        return TickClock(self.period, p["max_catch_up_periods"], wall)

    def _start_ticking(self, p: dict[str, Any], steady: Clock) -> None:
        """Create what triggers the ticks: a timer of the period on the ``steady`` clock."""
        self.create_timer(self.period, self.tick, clock=steady)

    def _started(self) -> None:
        """Run once the node is built (nothing here: the timer ticks)."""

    def _safety_config(self, overrides: dict[str, Any] | None = None) -> SafetyConfig:
        values = {name: self.get_parameter(name).value for name in SAFETY_PARAMETERS}
        values.update(overrides or {})
        guard = (workspace_guard(self.get_parameter("bar_length").value)
                 if self.get_parameter("workspace_guard").value else None)
        return SafetyConfig.from_parameters(values, self.period, guard)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        problems = self._schema.check_all((p.name, p.value) for p in params
                                          if p.name in self._schema)
        if problems:
            return SetParametersResult(successful=False, reason="; ".join(problems))
        overrides = {p.name: p.value for p in params if p.name in SAFETY_PARAMETERS}
        if not overrides:
            return SetParametersResult(successful=True)
        try:
            config = self._safety_config(overrides)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.safety.reconfigure(config)
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- loop
    def _ros_time(self) -> tuple[float, int]:
        """Time of this tick: ROS time (s, ns)."""
        ns = self.get_clock().now().nanoseconds
        return ns * 1e-9, ns

    def tick(self) -> None:
        """One period: advance, read, apply the safe command, publish joint_states."""
        if self._closed:
            return
        steps = self.clock.begin_tick(time.monotonic(), self.tick_count == 0)
        now, ns = self._now()
        positions = self.io.tick(now, steps, self.tick_count == 0, self.before_output)
        if positions is None:
            return
        self.velocity.update(positions)
        self.tick_count += 1
        # the time restarted (a plant reset): the answers remembered are another run's
        if ns < self._last_stamp_ns:
            self.writer_guard.reset()
        self._last_stamp_ns = ns
        if self.on_stamp is not None:
            self.on_stamp(ns)
        self._publish_joint_states(ns, positions)

    @property
    def missed_ticks(self) -> int:
        """Ticks missed.

        Periods beyond the first at a late real-time tick (another clock counts its own: the
        simulator's lockstep, ticks advanced without their command).
        """
        return self.clock.missed

    @property
    def plant_time_lost(self) -> float:
        """Real time: plant time [s] beyond max_catch_up_periods, never simulated."""
        return self.clock.time_lost

    @property
    def _tick_periods(self) -> list[float]:
        return self.clock.periods

    def refresh(self) -> None:
        """Read the encoders again and publish this tick's joint_states anew.

        Same stamp, no advance, e.g. after the plant was reset; the safety layer sees the new pose.
        """
        now = self._last_stamp_ns * 1e-9 if self._last_stamp_ns >= 0 else self._now()[0]
        positions = self.io.refresh(now)
        if positions is None:
            return
        self.velocity.reset()
        self._publish_joint_states(max(self._last_stamp_ns, 0), positions)

    def _publish_joint_states(self, ns: int, positions: np.ndarray) -> None:
        """Publish (and keep, for a repeat) this tick's joint_states stamped ``ns``."""
        self._joint_state = self._joint_state_writer.pack(ns, positions.tolist(),
                                                          self.velocity.value,
                                                          self.io.applied.tolist())
        self.joint_states_pub.publish(self._joint_state)
        self.writer_guard.published(ns)

    def _check_signs(self) -> None:
        """Run the bench check of the signs and the gain, before the loop (module docstring)."""
        config = SignCheckConfig(
            pulse_voltage=float(self.get_parameter("sign_check.pulse_voltage").value),
            pulse_time=float(self.get_parameter("sign_check.pulse_time").value))
        check = self.io.check_signs(config)
        self.sign_check = check
        self._sign_refusal = check.refusal()
        print(check.report(), flush=True)
        for warning in check.gain_warnings:
            self.get_logger().warning(warning)
        if self._sign_refusal:
            self.get_logger().error(f"{self._sign_refusal}: driver/enable refused until the "
                                    "parameters are "
                                    "corrected and the driver restarted")
        else:
            self.get_logger().info("sign check: signs agree with the parameters")

    def _log_backend_error(self, exc: BackendError) -> None:
        # a persistent error (card unplugged) fails every tick: one line per second, not 1000
        self.get_logger().error(f"backend error, outputs to 0 V, FAULT latched: {exc}",
                                throttle_duration_sec=1.0)

    @property
    def backend_errors(self) -> int:
        """Backend errors since the start (each latched FAULT)."""
        return self.io.errors

    def _on_command(self, msg: bytes | VoltageCommand) -> None:
        """Take a cmd_voltage (CDR bytes from the raw subscription, or a message)."""
        self.commands.received += 1
        try:
            ns, voltage = decode_voltage_command(msg)
        except CdrError:
            self.commands.bad += 1
            return
        guard = self.writer_guard
        evidence = guard.observe(ns, voltage, self._last_stamp_ns,
                                 round(self.safety.config.max_command_age * 1e9))
        if evidence or guard.active:
            self._on_writer_event(guard.update(time.monotonic(), evidence,
                                               self._cmd_voltage_writers, ns))
        self.commands.take(ns, voltage, self._last_stamp_ns)
        if self.on_answer is not None:
            self.on_answer(ns)

    def _cmd_voltage_writers(self) -> list[str]:
        """Return the graph's publishers of cmd_voltage, by node name."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name("cmd_voltage"))
        return sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)

    def _on_writer_event(self, event: tuple[str, str] | None) -> None:
        """Act on a conflict of writers that starts or ends.

        Start: 0 V, commands refused; WARN. End: INFO.
        """
        if event is None:
            return
        kind, reason = event
        if kind == "conflict":
            self.safety.inhibit(reason)
            self.get_logger().warning(f"command writers: {reason}")
        else:
            self.safety.inhibit(None)
            self.get_logger().info(f"command writers: {reason}")

    @property
    def last_command_ns(self) -> int:
        """Stamp of the last cmd_voltage received [ns] (-1 before any)."""
        return self.commands.last_ns

    def _first_read_then_enable(self) -> None:
        if not self.io.show_pose(self._now()[0]):  # so enable() sees the pose
            return
        if self._sign_refusal:
            self.get_logger().warning(f"auto_enable refused: {self._sign_refusal}")
        else:
            self.safety.enable(True)  # a refusal is logged by _log_safety_event

    def _log_safety_event(self, kind: str, reason: str) -> None:
        """One log line per safety event (SafetyLayer.on_event).

        An e-stop or fault latched, an enable refused, the command watchdog's 0 V at WARN with the
        reason; an acknowledgement at INFO.
        """
        if kind == "acknowledged":
            self.get_logger().info(f"safety: {reason}; motors disabled")
        else:
            what = {"watchdog": "command watchdog tripped", "enable refused": "enable refused"}
            self.get_logger().warning(f"{what.get(kind, f'{kind} latched, motors at 0 V')}: "
                                      f"{reason}")

    # ---------------------------------------------------------------- diagnostics
    def judge_health(self, now: float | None = None):
        """Judge the loop's health over the last second (a ``loop_health.Verdict``).

        Called by publish_diagnostics, which logs it.
        """
        now = time.monotonic() if now is None else now
        new = self.tick_count - self._ticks_at_judge
        self._ticks_at_judge = self.tick_count
        checks = health_checks(self.mode == "realtime", self.tick_count, self.missed_ticks,
                               self.commands.bad,
                               self.commands.received, self.safety.watchdog_trips,
                               period_p99_detail(self._tick_periods, new))
        return self.health.judge(now, checks)

    def loop_statistics(self) -> dict[str, float]:
        return {
            "ticks": self.tick_count,
            "missed_ticks": self.missed_ticks,
            **period_statistics(self._tick_periods),
            "backend_errors": self.backend_errors,
            "plant_time_lost_s": round(self.plant_time_lost, 6),
            "commands_received": self.commands.received,
            "late_or_rejected_commands": self.commands.bad,
        }

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        if self.writer_guard.active:  # over also when no command comes at all
            self._on_writer_event(self.writer_guard.update(now, False, self._cmd_voltage_writers))
        verdict = self.judge_health(now)
        status = self.safety.status()
        level, message = driver_summary(status, verdict, self.writer_guard)
        log_report(self.get_logger(), self._health_log.report(now, verdict))
        values = {**status, **self.writer_guard.status(), **self.loop_statistics(),
                  **self.fault_statistics(), **self.backend_statistics(),
                  **self.extra_diagnostics(), "scheduling": scheduling_of(self)}
        diag = DiagnosticStatus(
            level=bytes([level]),
            name=f"{self.get_fully_qualified_name()}: servo driver ({self.backend.name})",
            hardware_id=self.backend.name,
            message=message,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[diag])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def backend_statistics(self) -> dict[str, Any]:
        """Return the backend's own figures as ``backend.*``.

        The card: time of each per-tick call; the card calls per tick since the last report, and
        the sign check's verdict.
        """
        return {**self._io_rate.values(self.backend.diagnostics(), self.tick_count),
                **sign_check_values(self.sign_check, self._sign_refusal)}

    def fault_statistics(self) -> dict[str, Any]:
        """Return the counters of the faults a subclass injects (none here)."""
        return {}

    def extra_diagnostics(self) -> dict[str, Any]:
        """Key/values a subclass adds to /diagnostics (the simulator: its refused requests)."""
        return {}

    def on_shutdown(self) -> None:
        """Bring the motors to 0 V and release the backend.

        run_node calls this before destroying the node.
        """
        if self._closed:
            return
        self._closed = True
        self.safety.enable(False)
        try:
            self.io.close()
        except BackendError as exc:  # e.g. the card unplugged: nothing more can be done for it
            self.get_logger().error("closing the backend failed (outputs not confirmed at 0 V): "
                                    f"{exc}")


def main(args: list[str] | None = None) -> int:
    """``driver [--check-signs] [--ros-args ...]``: the servo driver with the Quanser backend."""
    import sys

    argv = list(sys.argv if args is None else args)
    ros_start = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    check = "--check-signs" in argv[:ros_start]
    if check:
        argv.remove("--check-signs")
    overrides = [Parameter("check_signs", value=True)] if check else []
    return run_node(lambda: ServoDriverNode("driver", default_backend="quanser",
                                            parameter_overrides=overrides), argv)


if __name__ == "__main__":
    raise SystemExit(main())
