"""The servo driver node: the one node that owns servo I/O (DESIGN sections 3 and 4).

Each tick k of its rate it lets the backend advance one period (the simulator integrates; on
hardware time passes by itself), reads the encoders, asks the safety layer for the voltage to
apply (the newest valid ``cmd_voltage``, clamped, slew-limited, 0 V on watchdog, e-stop or a
joint-limit/workspace violation), writes it, and publishes ``joint_states`` stamped t_k with
position = encoder angle [rad], velocity = filtered difference [rad/s], effort = applied voltage
[V]. The controller answers with a command stamped t_k, applied at tick k+1.

Two clocks:

- ``mode: realtime``: a timer on the steady clock; stamps are ROS time. A simulated plant
  advances by the whole periods elapsed on the steady clock since the last tick (several plant
  steps under the held voltage, as real motors keep moving when a tick comes late; at most
  ``max_catch_up_periods``, the time beyond is lost), so a late tick does not slow the simulated
  plant down against the wall clock the references and stamps follow. Each period beyond the
  first is a missed tick.
- ``mode: lockstep`` (simulated backends only): the next tick runs as soon as the command that
  answers the current tick arrives, or after ``lockstep_timeout`` wall seconds without one (so the
  simulation never stalls); time is simulated, published on ``/clock``, so a closed loop over topics
  is deterministic and can run faster than real time.

Whether the loop holds its rate (pantograph_kinematics.loop_health): over each second, more than
1 % of the ticks due missed (real time only), or more than 1 % of the commands received late (the
command answering tick k arriving after tick k+1 ran) or rejected while enabled, or any command
watchdog trip, puts /diagnostics at WARN with the figures (e.g. ``missed 27 % of 1000 ticks in the
last 1.0 s (period p99 4.5 ms)``) and logs a WARN (at most once per second while it lasts) and an
INFO when it is over.

Backend parameters are declared from the backend constructor's keyword arguments as
``<backend>.<argument>`` (for example ``sim.dead_zone``, ``quanser.amplifier_gain``); those the
backend lists in ``required_parameters`` have no default (``quanser.amplifier_gain``: the user
states the amplifier's gain switch).

The card's own watchdog (``arm_hardware_watchdog``) is armed at the first tick, when the loop
starts, not when the node is built: bringup builds the other nodes after this one before anything
spins, longer than the watchdog's 40 ms. A backend whose one call writes and reads
(``combined_io``: the Quanser card's ``HIL.read_write``) gets, at tick k, the voltage decided on
the pose read at tick k-1, and the new pose is checked at once (0 V written in the same tick if it
left the safe set); /diagnostics show the backend's I/O cost per tick (``backend.*``).

``--check-signs`` (parameter ``check_signs``): before the loop starts, a small voltage pulse per
joint checks that a positive voltage raises the angle and estimates the amplifier gain
(:mod:`pantograph_driver.sign_check`); the result is printed, and if the signs disagree with the
parameters ``driver/enable`` is refused for the life of the node.

Timing faults (``timing_faults.*``: ``latency_ticks``, ``loss``, ``jitter``, ``jitter_ticks``,
``stall_start`` [s of simulated time], ``stall_ticks``, ``seed``; all off by default;
:mod:`pantograph_driver.timing_faults`) are a test tool of ``mode: lockstep`` with a simulated
backend, refused otherwise (the real machine brings its own). The tick still advances as soon as
the command answering the current tick arrives (deterministic), but the command is handed to the
safety layer at the tick the fault model says, or never; ``effort`` stays the voltage applied.
The injected faults are counted on /diagnostics (``timing_faults.*``).

One writer of ``cmd_voltage`` at a time (:mod:`pantograph_driver.command_writers`): when two
writers answer the same ticks with different voltages, every command is refused and the motors
get 0 V until one is left (``writer_timeout`` after the last second answer); logged at WARN once
per conflict (INFO when over), on /diagnostics at WARN with the writers' node names.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from pantograph_msgs.msg import VoltageCommand
from pantograph_kinematics.loop_codec import CdrError, JointStateWriter, decode_voltage_command, encode_clock
from pantograph_kinematics.loop_health import Event, LoopHealth, Share, ThrottledReport
from pantograph_kinematics.node_support import CONTROL_QOS, JOINT_NAMES, NAMESPACE, DEFAULT_QOS, STREAM_QOS, describe, run_node
from pantograph_kinematics.parameter_schema import Schema, declare as declare_schema, package_schema

from .backend import BackendError, ServoBackend, _resolve, make_backend
from .command_writers import WriterGuard
from .safety import SafetyConfig, SafetyLayer, SafetyState
from .sign_check import SignCheck, SignCheckConfig, run_sign_check
from .timing_faults import TimingFaultConfig, TimingFaults

MODES = ("realtime", "lockstep")
#: Safety parameters that may change at run time (validated by SafetyConfig).
SAFETY_PARAMETERS = ("voltage_limit", "slew_rate", "watchdog_periods", "max_command_age", "joint_min", "joint_max")


def workspace_guard(bar_length: float):
    """The safe-workspace check of pantograph_kinematics as a safety-layer guard (angles -> reasons)."""
    from pantograph_kinematics.kinematics import Linkage
    from pantograph_kinematics.workspace import Workspace

    workspace = Workspace(Linkage(bar_length=bar_length))

    def guard(theta_a: float, theta_b: float) -> list[str]:
        return [v.message for v in workspace.check_joints(theta_a, theta_b)]

    return guard


def driver_node_schema(default_backend: str = "quanser") -> Schema:
    """The driver's parameters (``parameters/driver_node.yaml``), ``backend`` defaulting to
    ``default_backend`` (the simulator's: ``sim``)."""
    schema = package_schema(__package__, "driver_node")
    schema.specs["backend"] = dataclasses.replace(schema.specs["backend"], default=default_backend)
    return schema


class ServoDriverNode(Node):
    """Owns the servo loop; see the module docstring. ``backend`` defaults to the parameter."""

    def __init__(self, node_name: str = "driver", default_backend: str = "quanser", **kwargs: Any) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        p = self._declare_loop_parameters(default_backend)
        self.period = 1.0 / p["rate"]
        self.backend: ServoBackend = self._make_backend(p["backend"])
        self.simulated = bool(getattr(self.backend, "simulated", False))
        self.mode = p["mode"]
        if self.mode == "lockstep" and not self.simulated:
            raise ValueError("mode 'lockstep' needs a simulated backend; the hardware runs in 'realtime'")
        self.timing_faults = self._timing_faults()
        self.safety = SafetyLayer(self._safety_config())
        self.safety.on_event = self._log_safety_event
        self.writer_guard = WriterGuard(timeout=float(self.get_parameter("writer_timeout").value))
        self.backend.open()
        # the card's own watchdog: 0 V if the node stops ticking (twice the command watchdog time);
        # armed at the first tick (module docstring)
        self._hardware_watchdog = (self.get_parameter("watchdog_periods").value * self.period * 2.0
                                   if p["arm_hardware_watchdog"] and self.backend.supports_watchdog else 0.0)
        self._card_watchdog_armed = False
        self._last_read: np.ndarray | None = None  # pose of the last tick (combined_io backends)
        self.sign_check: SignCheck | None = None
        self._sign_refusal: str | None = None
        if p["check_signs"]:
            try:
                self._check_signs()
            except BaseException:
                self.backend.close()  # 0 V and the card released: the node is not built
                raise

        self._velocity_alpha = 1.0 - math.exp(-p["velocity_filter_cutoff"] * self.period)
        self._last_positions: tuple[float, float] | None = None
        self._velocity = [0.0, 0.0]  # [rad/s], low-passed backward difference
        self._applied = np.zeros(2)
        self.tick_count = 0
        self.sim_time = 0.0
        self._last_stamp_ns = -1
        self._wall_last_tick = time.monotonic()
        self._tick_periods: list[float] = []
        self.missed_ticks = 0
        self.plant_time_lost = 0.0  # [s] beyond max_catch_up_periods, never simulated
        self._max_catch_up = p["max_catch_up_periods"]
        self._rt_origin = 0.0  # steady time of tick 0 (real time) [s]
        self._periods_done = 0  # plant periods advanced since tick 0 (real time)
        self.commands_received = 0
        self.bad_commands = 0  # late (answering a tick older than the last) or rejected while enabled
        self._last_command_ns = -1
        self.health = LoopHealth()
        self._health_log = ThrottledReport(f"{self.get_name()} (servo driver)")
        self._ticks_at_judge = 0
        self.backend_errors = 0
        self._rearm_card_watchdog = False
        self._closed = False
        self._io_calls_at_judge = 0
        self._io_ticks_at_judge = 0
        self._io_calls_per_tick = float("nan")
        self._lockstep_timeout = p["lockstep_timeout"]
        self._lockstep_retries = p["lockstep_retries"]
        self._lockstep_repeats = 0
        self._lockstep_held = False

        self.joint_states_pub = self.create_publisher(JointState, "joint_states", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", STREAM_QOS) if self.mode == "lockstep" else None
        # raw: the loop's messages are (de)coded by loop_codec, no Python message per tick
        self.create_subscription(VoltageCommand, "cmd_voltage", self._on_command, CONTROL_QOS, raw=True)
        self.create_service(SetBool, "driver/enable", self._on_enable)
        self.create_service(Trigger, "driver/estop", self._on_estop)
        self.create_service(Trigger, "driver/zero_encoders", self._on_zero_encoders)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._joint_state_writer = JointStateWriter(JOINT_NAMES)
        self._joint_state = self._joint_state_writer.pack(0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "realtime":
            self.create_timer(self.period, self.tick, clock=steady)
        else:
            self.create_timer(min(p["lockstep_timeout"], 0.05), self._lockstep_watch, clock=steady)
        self.create_timer(1.0 / p["diagnostics_rate"], self.publish_diagnostics, clock=steady)
        if p["auto_enable"]:
            self._first_read_then_enable()
        self.get_logger().info(
            f"servo driver up: backend {self.backend.name}, {p['rate']:.0f} Hz, mode {self.mode}, "
            f"safety {self.safety.state.name}"
        )
        if self.mode == "lockstep":
            self.tick()  # tick 0: the first joint_states, which the controller answers

    # ---------------------------------------------------------------- parameters
    def _declare_loop_parameters(self, default_backend: str) -> dict[str, Any]:
        """Declare the schema's parameters (parameters/driver_node.yaml), ``backend`` defaulting to
        ``default_backend``; ValueError with every reason when an override fails its validation."""
        schema = driver_node_schema(default_backend)
        self._schema = schema
        return declare_schema(self, schema)

    def _make_backend(self, name: str) -> ServoBackend:
        """Build the backend, its constructor's keyword arguments declared as parameters."""
        cls = _resolve(name) if name in ("sim", "quanser") else None
        if cls is None:
            return make_backend(name)
        kwargs: dict[str, Any] = {}
        for arg_name, kind in getattr(cls, "required_parameters", {}).items():
            # no default: declared by type, unset unless the user sets it (the backend says what to do)
            ptype = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER, str: Parameter.Type.STRING}[kind]
            self.declare_parameter(f"{name}.{arg_name}", ptype,
                                   describe(f"{name} backend: {arg_name} (required, no default)", read_only=True))
            try:
                kwargs[arg_name] = self.get_parameter(f"{name}.{arg_name}").value
            except ParameterUninitializedException:
                kwargs[arg_name] = None
        for arg in inspect.signature(cls).parameters.values():
            if arg.name in kwargs:
                continue
            if arg.default is inspect.Parameter.empty or arg.kind not in (arg.KEYWORD_ONLY, arg.POSITIONAL_OR_KEYWORD):
                continue
            if arg.name == "period":  # a simulated plant steps at the driver's period
                kwargs["period"] = self.period
                continue
            default = list(arg.default) if isinstance(arg.default, tuple) else arg.default
            if default is None or (isinstance(default, list) and not default):
                continue
            if isinstance(default, list):
                default = [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in default]
            value = self.declare_parameter(f"{name}.{arg.name}", default,
                                           describe(f"{name} backend: {arg.name}", read_only=True)).value
            kwargs[arg.name] = tuple(value) if isinstance(arg.default, tuple) else value
        return make_backend(name, **kwargs)

    def _timing_faults(self) -> TimingFaults | None:
        """The fault model of the ``timing_faults.*`` parameters, None when they inject nothing;
        ValueError (naming the field) when invalid, or set outside lockstep with a simulated backend."""
        values = {name: self.get_parameter(f"timing_faults.{name}").value
                  for name in ("latency_ticks", "loss", "jitter", "jitter_ticks", "stall_start", "stall_ticks", "seed")}
        for name in ("loss", "jitter", "stall_start"):
            if isinstance(values[name], int) and not isinstance(values[name], bool):
                values[name] = float(values[name])
        config = TimingFaultConfig.from_mapping(values)
        if not config.active:
            return None
        if self.mode != "lockstep" or not self.simulated:
            raise ValueError(
                "timing_faults.* are a test tool of mode 'lockstep' with a simulated backend "
                f"(here mode {self.mode!r}, backend {self.backend.name!r}): the real machine brings its own; "
                f"unset them ({', '.join(f'{k}={v}' for k, v in values.items())})")
        return TimingFaults(config, self.period)

    def _safety_config(self, overrides: dict[str, Any] | None = None) -> SafetyConfig:
        values = {name: self.get_parameter(name).value for name in SAFETY_PARAMETERS}
        values.update(overrides or {})
        guard = workspace_guard(self.get_parameter("bar_length").value) if self.get_parameter("workspace_guard").value else None
        return SafetyConfig(
            voltage_limit=float(values["voltage_limit"]),
            slew_rate=float(values["slew_rate"]),
            watchdog_periods=int(values["watchdog_periods"]),
            max_command_age=float(values["max_command_age"]),
            period=self.period,
            joint_min=tuple(values["joint_min"]),
            joint_max=tuple(values["joint_max"]),
            workspace_guard=guard,
        )

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        problems = self._schema.check_all((p.name, p.value) for p in params if p.name in self._schema)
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
    def _now(self) -> tuple[float, int]:
        """Time of this tick: simulated in lockstep, ROS time otherwise (s, ns)."""
        if self.mode == "lockstep":
            ns = round(self.tick_count * self.period * 1e9)
            return ns * 1e-9, ns
        ns = self.get_clock().now().nanoseconds
        return ns * 1e-9, ns

    def tick(self) -> None:
        """One period: advance, read, apply the safe command, publish joint_states."""
        if self._closed:
            return
        wall = time.monotonic()
        steps = 1
        if self.tick_count > 0:
            self._tick_periods.append(wall - self._wall_last_tick)
            if self.mode == "realtime":
                steps = self._periods_due(wall)
        elif self.mode == "realtime":
            self._rt_origin, self._periods_done = wall, 0
        self._wall_last_tick = wall
        self._lockstep_repeats = 0
        now, ns = self._now()
        try:
            if self._hardware_watchdog and not self._card_watchdog_armed:
                # the loop starts: arm the card watchdog now, right before the first write (tried
                # once: after a failure the FAULT's acknowledgement, driver/enable, re-arms it)
                self._card_watchdog_armed = True
                self.backend.arm_watchdog(self._hardware_watchdog)
            if self.tick_count > 0:
                # a late tick: the simulated plant moves on under the held voltage for every
                # period that passed (the hardware does by itself: one advance is enough)
                for _ in range(steps if self.simulated else 1):
                    self.backend.advance(self.period)
            if self.timing_faults is not None:
                for volts, stamp in self.timing_faults.due(self.tick_count):
                    self.safety.submit_command(volts, stamp)
            if self.backend.combined_io and self._last_read is not None:
                # one card call writes the voltage decided on the last pose and reads the new one
                volts = self.safety.output(now, self._last_read)
                positions = self.backend.exchange(volts)
                if not self.safety.check_pose(positions):  # left the safe set: 0 V now, not next tick
                    volts = np.zeros(2)
                    self.backend.write_voltages(volts)
            else:
                positions = self.backend.read_positions()
                volts = self.safety.output(now, positions)
                self.backend.write_voltages(volts)
            self.backend.kick_watchdog()
        except BackendError as exc:
            self._backend_failed(exc)
            return
        self._last_read = positions
        self._update_velocity(positions)
        self._applied[:] = volts
        self.tick_count += 1
        if ns < self._last_stamp_ns:  # the time restarted (sim/reset): the answers remembered are another run's
            self.writer_guard.reset()
        self._last_stamp_ns = ns
        if self.clock_pub is not None:
            self.clock_pub.publish(encode_clock(ns))
        self._publish_joint_states(ns, positions)

    def _periods_due(self, wall: float) -> int:
        """Real time: the plant periods to advance at this tick (>= 1), from the steady time since
        tick 0; the periods beyond the first count as missed ticks, those beyond
        ``max_catch_up_periods`` are lost (not simulated; ``plant_time_lost``)."""
        due = round((wall - self._rt_origin) / self.period) - self._periods_done
        steps = max(1, due)
        if steps > self._max_catch_up:
            lost = steps - self._max_catch_up
            self._rt_origin += lost * self.period
            self.plant_time_lost += lost * self.period
            steps = self._max_catch_up
            self.missed_ticks += lost
        self.missed_ticks += steps - 1
        self._periods_done += steps
        return steps

    def refresh(self) -> None:
        """Read the encoders again and publish this tick's joint_states anew (same stamp, no
        advance), e.g. after the simulated plant was reset; the safety layer sees the new pose."""
        now = self._last_stamp_ns * 1e-9 if self._last_stamp_ns >= 0 else self._now()[0]
        try:
            positions = self.backend.read_positions()
            volts = self.safety.output(now, positions)
            self.backend.write_voltages(volts)
        except BackendError as exc:
            self._backend_failed(exc)
            return
        self._last_read = positions
        self._last_positions = None
        self._velocity = [0.0, 0.0]
        self._applied[:] = volts
        self._publish_joint_states(max(self._last_stamp_ns, 0), positions)

    def _publish_joint_states(self, ns: int, positions: np.ndarray) -> None:
        """Publish (and keep, for a lockstep repeat) this tick's joint_states stamped ``ns``."""
        self._joint_state = self._joint_state_writer.pack(ns, positions.tolist(), self._velocity,
                                                          self._applied.tolist())
        self.joint_states_pub.publish(self._joint_state)
        self.writer_guard.published(ns)

    def _update_velocity(self, positions: np.ndarray) -> None:
        # First-order low-pass of the backward difference (the observers do the real estimation).
        p0, p1 = float(positions[0]), float(positions[1])
        last = self._last_positions
        self._last_positions = (p0, p1)
        if last is None:
            return
        alpha, period, (v0, v1) = self._velocity_alpha, self.period, self._velocity
        self._velocity = [v0 + alpha * ((p0 - last[0]) / period - v0), v1 + alpha * ((p1 - last[1]) / period - v1)]

    def _check_signs(self) -> None:
        """The bench check of the signs and the gain, before the loop (module docstring)."""
        config = SignCheckConfig(pulse_voltage=float(self.get_parameter("sign_check.pulse_voltage").value),
                                 pulse_time=float(self.get_parameter("sign_check.pulse_time").value))
        if self._hardware_watchdog:  # the card's watchdog guards the pulses too (reloaded each sample)
            self.backend.arm_watchdog(self._hardware_watchdog)
        try:
            if self.simulated:  # a simulated plant moves only when advanced
                clock = [0.0]

                def sleep(dt: float) -> None:  # whole plant periods
                    for _ in range(max(1, round(dt / self.period))):
                        self.backend.advance(self.period)
                        clock[0] += self.period

                check = run_sign_check(self.backend, config, sleep=sleep, clock=lambda: clock[0])
            else:
                check = run_sign_check(self.backend, config)
        finally:
            if self._hardware_watchdog:  # armed again when the loop starts
                self.backend.disarm_watchdog()
        self.sign_check = check
        self._sign_refusal = check.refusal()
        print(check.report(), flush=True)
        for warning in check.gain_warnings:
            self.get_logger().warning(warning)
        if self._sign_refusal:
            self.get_logger().error(f"{self._sign_refusal}: driver/enable refused until the parameters are "
                                    "corrected and the driver restarted")
        else:
            self.get_logger().info("sign check: signs agree with the parameters")

    def _backend_failed(self, exc: BackendError) -> None:
        self.backend_errors += 1
        self._rearm_card_watchdog = True
        self.safety.fault(f"backend error: {exc}")
        # a persistent error (card unplugged) fails every tick: one line per second, not 1000
        self.get_logger().error(f"backend error, outputs to 0 V, FAULT latched: {exc}", throttle_duration_sec=1.0)
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError:
            pass

    def _on_command(self, msg: bytes | VoltageCommand) -> None:
        """A cmd_voltage (CDR bytes from the raw subscription, or a message)."""
        self.commands_received += 1
        try:
            ns, voltage = decode_voltage_command(msg)
        except CdrError:
            self.bad_commands += 1
            return
        guard = self.writer_guard
        evidence = guard.observe(ns, voltage, self._last_stamp_ns,
                                 round(self.safety.config.max_command_age * 1e9))
        if evidence or guard.active:
            self._on_writer_event(guard.update(time.monotonic(), evidence, self._cmd_voltage_writers, ns))
        if self.timing_faults is None:
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        elif ns <= self._last_stamp_ns and ns >= 0:
            # through the faulty transport: the command answering tick k, applied when it says
            self.timing_faults.submit(round(ns * 1e-9 / self.period), (list(voltage), ns * 1e-9))
            accepted = True
        else:  # from the future or negative: the safety layer refuses and counts it as without faults
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        # late: it answers a tick older than the last (a second copy of the held command, the
        # answer to a lockstep repeat, is not)
        if ((ns < self._last_stamp_ns and ns != self._last_command_ns)
                or (not accepted and self.safety.state is SafetyState.ENABLED)):
            self.bad_commands += 1
        self._last_command_ns = ns
        if self.mode == "lockstep" and ns == self._last_stamp_ns and not self._lockstep_held:
            self.tick()

    def _cmd_voltage_writers(self) -> list[str]:
        """The graph's publishers of cmd_voltage, by node name."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name("cmd_voltage"))
        return sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)

    def _on_writer_event(self, event: tuple[str, str] | None) -> None:
        """A conflict of writers starts (0 V, commands refused; WARN) or ends (INFO)."""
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
        return self._last_command_ns

    def hold_lockstep(self, held: bool) -> None:
        """Lockstep: while held, the command answering the last tick is taken (the safety layer
        holds it) but no tick follows, and the watch neither repeats nor advances a tick: the loop
        stops between two ticks, and what is in flight can be delivered before nodes are changed
        (the main job between experiments). Released, the loop goes on at the next answer."""
        self._lockstep_held = bool(held)
        self._wall_last_tick = time.monotonic()

    def _lockstep_watch(self) -> None:
        """No answer for lockstep_timeout: publish the same tick again (the observer and the
        controller answer a repeated stamp with their last output, unchanged), and after
        lockstep_retries repeats advance anyway, so a dead controller never stalls the simulation
        (the command watchdog then brings the motors to 0 V)."""
        if self._lockstep_held or time.monotonic() - self._wall_last_tick < self._lockstep_timeout:
            return
        self._lockstep_repeats += 1
        if self._lockstep_repeats <= self._lockstep_retries:
            self._wall_last_tick = time.monotonic()
            self.joint_states_pub.publish(self._joint_state)
            self.writer_guard.published(self._last_stamp_ns)
        else:
            self.missed_ticks += 1
            self.tick()

    def _first_read_then_enable(self) -> None:
        try:
            positions = self.backend.read_positions()
        except BackendError as exc:
            self._backend_failed(exc)
            return
        now, _ = self._now()
        self.safety.output(now, positions)  # so enable() sees the pose
        if self._sign_refusal:
            self.get_logger().warning(f"auto_enable refused: {self._sign_refusal}")
        else:
            self.safety.enable(True)  # a refusal is logged by _log_safety_event

    def _log_safety_event(self, kind: str, reason: str) -> None:
        """One log line per safety event (SafetyLayer.on_event): an e-stop or fault latched, an
        enable refused, the command watchdog's 0 V at WARN with the reason; an acknowledgement at INFO."""
        if kind == "acknowledged":
            self.get_logger().info(f"safety: {reason}; motors disabled")
        elif kind == "watchdog":
            self.get_logger().warning(f"command watchdog tripped: {reason}")
        elif kind == "enable refused":
            self.get_logger().warning(f"enable refused: {reason}")
        else:
            self.get_logger().warning(f"{kind} latched, motors at 0 V: {reason}")

    # ---------------------------------------------------------------- services
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data and self._sign_refusal:
            response.success = False
            response.message = f"refused: {self._sign_refusal}"
            return response
        response.success = self.safety.enable(bool(request.data))
        if (response.success and self._rearm_card_watchdog and self.backend.supports_watchdog
                and self._hardware_watchdog):
            # after a backend error the card's own watchdog may have expired: it refuses every write
            # (even the 0 V of a disabled driver, which would latch FAULT again) until re-armed, so
            # the first enable call after the fault -- the acknowledgement -- re-arms it
            try:
                self.backend.arm_watchdog(self._hardware_watchdog)
                self._rearm_card_watchdog = False
            except BackendError as exc:
                if request.data:
                    self._backend_failed(exc)
                    response.success = False
                    response.message = f"refused: re-arming the card watchdog failed: {exc}"
                else:  # acknowledged (DISABLED, 0 V); enable true will try again and refuse
                    self.get_logger().error(f"acknowledged, but re-arming the card watchdog failed: {exc}")
                    response.message = f"safety state DISABLED; re-arming the card watchdog failed: {exc}"
                return response
        response.message = (f"safety state {self.safety.state.name}" if response.success
                            else f"refused: {self.safety.last_refusal}")
        return response

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.safety.estop("e-stop requested on driver/estop")
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError as exc:
            self._backend_failed(exc)
        response.success = True
        response.message = "ESTOPPED: 0 V; acknowledge with driver/enable false, then enable true"
        return response

    def _on_zero_encoders(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.safety.state is SafetyState.ENABLED:
            response.success = False
            response.message = "refused while enabled: disable the motors first (driver/enable false)"
            return response
        try:
            self.backend.zero_encoders()
        except BackendError as exc:
            response.success = False
            response.message = f"zero_encoders failed: {exc}"
            return response
        self._last_positions = None
        response.success = True
        response.message = "encoders zeroed: the current pose reads (0, 0) rad"
        return response

    # ---------------------------------------------------------------- diagnostics
    def judge_health(self, now: float | None = None):
        """The loop's health over the last second (pantograph_kinematics.loop_health.Verdict);
        called by publish_diagnostics, which logs it."""
        now = time.monotonic() if now is None else now
        new = self.tick_count - self._ticks_at_judge
        self._ticks_at_judge = self.tick_count
        window = self._tick_periods[-new:] if new > 0 else []
        detail = f"period p99 {1e3 * float(np.percentile(window, 99)):.1f} ms" if window else ""
        checks = []
        if self.mode == "realtime":
            checks.append(Share("missed", "ticks", self.missed_ticks, self.tick_count + self.missed_ticks, detail))
        checks += [Share("late or rejected", "commands", self.bad_commands, self.commands_received),
                   Event("command watchdog tripped", self.safety.watchdog_trips)]
        return self.health.judge(now, checks)

    def loop_statistics(self) -> dict[str, float]:
        periods = np.asarray(self._tick_periods[-5000:]) if self._tick_periods else np.zeros(1)
        del self._tick_periods[:-5000]
        return {
            "ticks": self.tick_count,
            "missed_ticks": self.missed_ticks,
            "period_median_s": float(np.median(periods)),
            "period_p99_s": float(np.percentile(periods, 99)),
            "backend_errors": self.backend_errors,
            "plant_time_lost_s": round(self.plant_time_lost, 6),
            "commands_received": self.commands_received,
            "late_or_rejected_commands": self.bad_commands,
        }

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        if self.writer_guard.active:  # over also when no command comes at all
            self._on_writer_event(self.writer_guard.update(now, False, self._cmd_voltage_writers))
        verdict = self.judge_health(now)
        status = self.safety.status()
        level = {"ENABLED": DiagnosticStatus.OK, "DISABLED": DiagnosticStatus.OK,
                 "ESTOPPED": DiagnosticStatus.WARN, "FAULT": DiagnosticStatus.ERROR}[status["state"]]
        message = f"{status['state']}: {status['reason']}"
        if verdict.warn:
            level = max(level, DiagnosticStatus.WARN)
            message += f"; {verdict.message}"
        if self.writer_guard.active:
            level = max(level, DiagnosticStatus.WARN)
            message += f"; {self.writer_guard.reason}"
        line = self._health_log.report(now, verdict)
        # one call site per severity: rclpy refuses another severity from the same line
        if line is not None and line[0] == "warn":
            self.get_logger().warning(line[1])
        elif line is not None:
            self.get_logger().info(line[1])
        values = {**status, **self.writer_guard.status(), **self.loop_statistics(), **self.fault_statistics(), **self.backend_statistics(),
                  **self.extra_diagnostics()}
        diag = DiagnosticStatus(
            level=level,
            name=f"{self.get_fully_qualified_name()}: servo driver ({self.backend.name})",
            hardware_id=self.backend.name,
            message=message,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[diag])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def backend_statistics(self) -> dict[str, Any]:
        """The backend's own figures as ``backend.*`` (the card: time of each per-tick call), the
        card calls per tick since the last report, and the sign check's verdict."""
        values = {f"backend.{k}": v for k, v in self.backend.diagnostics().items()}
        calls = values.get("backend.io_calls")
        if calls is not None:
            ticks = self.tick_count - self._io_ticks_at_judge
            if ticks > 0:
                self._io_calls_per_tick = round((int(calls) - self._io_calls_at_judge) / ticks, 2)
            self._io_calls_at_judge, self._io_ticks_at_judge = int(calls), self.tick_count
            values["backend.io_calls_per_tick"] = self._io_calls_per_tick
        if self.sign_check is not None:
            values["sign_check"] = "agrees" if self._sign_refusal is None else self._sign_refusal
            values["sign_check.implied_voltage_signs"] = list(self.sign_check.implied_voltage_signs)
            values["sign_check.gain_ratios"] = [None if j.gain_ratio is None else round(j.gain_ratio, 3)
                                                 for j in self.sign_check.joints]
        return values

    def fault_statistics(self) -> dict[str, Any]:
        """The injected timing faults (``timing_faults.*`` counters), empty when none are set."""
        if self.timing_faults is None:
            return {}
        return {f"timing_faults.{k}": v for k, v in self.timing_faults.counters().items()}

    def extra_diagnostics(self) -> dict[str, Any]:
        """Key/values a subclass adds to /diagnostics (the simulator: its refused requests)."""
        return {}

    def on_shutdown(self) -> None:
        """Motors to 0 V and release the backend (run_node calls this before destroying the node)."""
        if self._closed:
            return
        self._closed = True
        self.safety.enable(False)
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError:
            pass
        try:
            self.backend.close()
        except BackendError as exc:  # e.g. the card unplugged: nothing more can be done for it
            self.get_logger().error(f"closing the backend failed (outputs not confirmed at 0 V): {exc}")


def main(args: list[str] | None = None) -> int:
    """``driver [--check-signs] [--ros-args ...]``: the servo driver with the Quanser backend."""
    import sys

    argv = list(sys.argv if args is None else args)
    ros_start = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    check = "--check-signs" in argv[:ros_start]
    if check:
        argv.remove("--check-signs")
    overrides = [Parameter("check_signs", value=True)] if check else []
    return run_node(lambda: ServoDriverNode("driver", default_backend="quanser", parameter_overrides=overrides), argv)


if __name__ == "__main__":
    raise SystemExit(main())
