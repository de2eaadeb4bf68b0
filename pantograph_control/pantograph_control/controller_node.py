"""``controller`` node: state_estimate + reference/joints -> cmd_voltage and controller/state.

Each state_estimate (stamp t_k) is answered with a VoltageCommand stamped t_k, which the driver
applies at tick k+1 (DESIGN section 3). The controller (``p``, ``pv``, ``state_feedback_place``,
``state_feedback_lq``, ``mpc``) and the observer whose defaults it designs for are parameters; they
change at run time with ``ros2 param set`` or the ``controller/configure`` service, which also asks
the observer node to switch. A design that is invalid or unstable is refused with the reason and
the running controller stays in charge; an accepted one takes over at the next tick, bumplessly
(it starts from the last command).

Between two references (the trajectory generator runs at its own rate, 200 Hz, below the loop's)
the reference is carried forward to each estimate's stamp with its velocity and acceleration, for
at most ``MAX_EXTRAPOLATION`` (20 ms); an older or unstamped reference is held as it is.

Until a reference arrives the node answers with 0 V (mode ``idle``). A non-finite, malformed or
implausible (|angle| > pi rad, |velocity| > 1e3 rad/s) reference or estimate is dropped (the last
valid reference is held) and counted on /diagnostics, as is a negative or older estimate stamp; a
repeated estimate stamp (the lockstep simulator asking again) is answered with the last command,
unchanged.

No wind-up while the driver does not apply the commands. The estimate passes on the voltage the
driver applied (``applied_voltage``, from joint_states): 0 V on both joints while the last command
was not 0 means the motors are stopped (disabled, e-stopped, command watchdog), so the controller
restarts from 0 V (``restarts_from_0V``) and resumes bumplessly when the driver powers the motors
again. A stamp more than 1 s before or after the last one (a restarted simulator, a clock step, a
stall) restarts it the same way (``restarts``).

``controller/state`` (monitoring: reference, estimate, error, command, saturation, solve time) is
published at ``state_publish_rate`` (default 100 Hz, as ros2_control's controllers publish their
state at a monitoring rate) by the state_estimate stamps (so lockstep runs stay deterministic;
every 10th tick of a 1 kHz loop), and also whenever the mode changes (idle / running / fallback):
one message less per tick on the hot path (BENCHMARKS.md fix 5c; lockstep at 1 kHz 1.9x -> 2.3x).
``state_publish_rate`` 0 publishes it on every tick (the main job does, for its step metrics and
MPC solve-time statistics). cmd_voltage is published on every tick regardless; the counters
(saturated ticks, ...) on /diagnostics count every tick.
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from pantograph_msgs.msg import ControllerState, JointReference, StateEstimate, VoltageCommand
from pantograph_msgs.srv import ConfigureController
from pantograph_kinematics.node_support import (DEFAULT_QOS, LOOP_QOS, STREAM_QOS, MAX_JOINT_ANGLE, NAMESPACE, StampSequence, describe,
                                                parameter_values, run_node, stamp_ns)

from .configuration import (ALL_CONTROLLERS, LoopSettings, as_settings_update, build_linear_controller, build_observer,
                            check_names, split_design_parameters, summarize)
from .controllers import OBSERVER_NAMES
from .design import DesignError
from .observer_node import declare_model_parameters, model_from_parameters

#: Largest plausible joint velocity in an estimate / reference [rad/s] (the joints stay below
#: ~60 rad/s at 10 V); angles: node_support.MAX_JOINT_ANGLE.
MAX_VELOCITY = 1e3

#: Parameters applied without rebuilding the controller (no design depends on them).
MONITORING_PARAMETERS = ("state_publish_rate",)
#: Upper bound of ``state_publish_rate`` [Hz] (the ``rate`` parameter's).
MAX_STATE_PUBLISH_RATE = 2000.0

#: ROS parameter -> (controller it belongs to, design key); 0 or [] means "the default design".
DESIGN_PARAMETERS = {
    "p.kp": ("p", "kp"),
    "pv.kp": ("pv", "kp"),
    "pv.kv": ("pv", "kv"),
    "pv.peak_time": ("pv", "peak_time"),
    "pv.overshoot": ("pv", "overshoot"),
    "place.poles": ("state_feedback_place", "poles"),
    "lq.r": ("state_feedback_lq", "r"),
    "mpc.rate": ("mpc", "rate"),
    "mpc.horizon": ("mpc", "horizon"),
    "mpc.solver": ("mpc", "solver"),
    "mpc.input_rate_weight": ("mpc", "input_rate_weight"),
    "mpc.output_min": ("mpc", "output_min"),
    "mpc.output_max": ("mpc", "output_max"),
    "mpc.dead_zone_compensation": ("mpc", "dead_zone_compensation"),
    "mpc.friction_static": ("mpc", "friction_static"),
    "mpc.friction_coulomb": ("mpc", "friction_coulomb"),
    "mpc.friction_stribeck_velocity": ("mpc", "friction_stribeck_velocity"),
    "mpc.friction_smoothing": ("mpc", "friction_smoothing"),
}
#: Design parameters whose 0 is a value ("off"), not "the default".
ZERO_IS_A_VALUE = ("mpc.friction_static", "mpc.friction_coulomb")


def design_params_from_values(values: dict, controller: str) -> dict:
    """The design keys of ``controller`` from flat ROS parameter values (0 / [] = default)."""
    params = {}
    for name, (owner, key) in DESIGN_PARAMETERS.items():
        value = values.get(name)
        if owner != controller or value is None:
            continue
        if isinstance(value, (list, tuple)):
            if len(value) == 0 or all(v == 0 for v in value):
                continue
            value = [float(v) for v in value]
        elif (value == 0 and name not in ZERO_IS_A_VALUE) or value == "":
            continue
        params[key] = value
    if controller == "pv" and ("kp" in params) != ("kv" in params):
        raise DesignError("pv.kp and pv.kv must be given together (or both 0 for the peak_time/overshoot design)")
    if controller == "pv" and "kp" in params:
        params.pop("peak_time", None)
        params.pop("overshoot", None)
    return params


class ControllerNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "controller", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        d = self.declare_parameter
        d("controller", "state_feedback_lq", describe(f"controller: one of {', '.join(ALL_CONTROLLERS)}"))
        d("observer", "kalman", describe(f"observer the design is for: one of {', '.join(OBSERVER_NAMES)}"))
        d("observer_node", "observer", describe("name of the observer node to switch on configure", read_only=True))
        d("rate", 1000.0, describe("rate of state_estimate [Hz] (the driver's rate)", 10.0, 2000.0, read_only=True))
        d("executor", "events", describe("executor when run alone", read_only=True))
        d("state_publish_rate", 100.0, describe("controller/state publishing rate [Hz] by the state_estimate stamps "
                                              "(and on mode changes); 0 = every tick", 0.0, MAX_STATE_PUBLISH_RATE))
        d("voltage_limit", 10.0, describe("command bound [V]", 0.1, 10.0))
        d("feedforward", True, describe("feed-forward from the reference velocity and acceleration"))
        d("dead_zone_compensation", 0.15, describe("voltage added against static friction [V] (report 4.2.5: the dead zone is 0.25 V; 0 = off)", 0.0, 2.0))
        d("dead_zone_threshold", math.radians(0.3), describe("error above which it is added [rad]", 0.0, 0.5))
        declare_model_parameters(self)
        d("p.kp", 10.0, describe("P gain [V/rad] (report 5.1)", 0.0, 1000.0))
        d("pv.kp", 0.0, describe("PV position gain [V/rad]; 0 = design from peak_time/overshoot", 0.0, 1000.0))
        d("pv.kv", 0.0, describe("PV velocity gain [V s/rad]; 0 = design from peak_time/overshoot", 0.0, 100.0))
        d("pv.peak_time", 0.3, describe("PV design peak time [s] (report 5.2)", 0.01, 10.0))
        d("pv.overshoot", 0.2, describe("PV design overshoot [%] (report 5.2)", 0.001, 90.0))
        d("place.poles", [0.0], describe("state-feedback poles [rad/s] (3 values; [0] = report's per observer)"))
        d("lq.r", 0.0, describe("LQ input weight R (Q = I3); 0 = report's per observer", 0.0, 1e6))
        d("mpc.rate", 200.0, describe("MPC solve rate [Hz] (a divisor of rate)", 1.0, 2000.0))
        d("mpc.horizon", 20, describe("MPC horizon N [samples]", 2, 200, integer=True))
        d("mpc.solver", "", describe("CasADi conic plugin (daqp, qpoases, osqp, proxqp, highs); empty = default"))
        d("mpc.input_rate_weight", 0.0, describe("weight on input changes; 0 = default", 0.0, 1e6))
        d("mpc.output_min", [0.0], describe("soft lower joint bounds [rad] (2 values; [0] = none; report 7.2.3: [-0.1, -0.5])"))
        d("mpc.output_max", [0.0], describe("soft upper joint bounds [rad] (2 values; [0] = none; report 7.2.3: [0.5, 0.1])"))
        d("mpc.dead_zone_compensation", 0.0, describe("break-away voltage added at rest [V]; 0 = off", 0.0, 2.0))
        # friction feed-forward of the MPC (mpc_runtime.FrictionCompensation): the simulator's curve by
        # default; on the bench identify it (the dead zone, report 4.2.5) or set friction_static 0
        d("mpc.friction_static", 0.25, describe("MPC friction compensation at rest [V] (0 = off)", 0.0, 2.0))
        d("mpc.friction_coulomb", 0.0, describe("MPC friction compensation above the Stribeck velocity [V]", 0.0, 2.0))
        d("mpc.friction_stribeck_velocity", 0.1, describe("velocity where the friction reaches its Coulomb level [rad/s]", 1e-3, 10.0))
        d("mpc.friction_smoothing", 0.02, describe("velocity band smoothing the friction's sign [rad/s]", 1e-4, 1.0))

        self._state_period_ns = state_period_ns(self.get_parameter("state_publish_rate").value)
        self._last_state_ns: int | None = None  # stamp of the last controller/state published
        self._last_state_mode = ""
        self.settings = self._settings()
        self.controller = build_linear_controller(self.settings)
        self.summary = summarize(self.controller, self.settings)
        self._pending = None
        self._syncing_parameters = False
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.command_pub = self.create_publisher(VoltageCommand, "cmd_voltage", STREAM_QOS)
        self.state_pub = self.create_publisher(ControllerState, "controller/state", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self.create_subscription(StateEstimate, "state_estimate", self._on_estimate, LOOP_QOS)
        self.create_subscription(JointReference, "reference/joints", self._on_reference, LOOP_QOS)
        self._preview_sub = None
        self._subscribe_preview_if_needed()
        self.create_service(ConfigureController, "controller/configure", self._on_configure)
        observer_node = self.get_parameter("observer_node").value
        self._observer_client = self.create_client(SetParameters, f"{observer_node}/set_parameters")
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._reference = None  # (position, velocity, acceleration) arrays
        self._reference_stamp = 0  # its stamp [ns]
        self.preview = None  # latest reference/preview (for MPC)
        self._command = VoltageCommand()
        self._state = ControllerState()
        self._stamps = StampSequence()
        self._last_u = np.zeros(2)
        self._started = False
        self.counters = {"commands": 0, "repeated_stamps": 0, "dropped_old_stamps": 0, "dropped_estimates": 0,
                         "dropped_references": 0, "saturated_ticks": 0, "restarts_from_0V": 0, "restarts": 0,
                         "switches": 0, "refused_configurations": 0}
        self.get_logger().info(f"controller up: {self.summary.text}")

    # ------------------------------------------------------------ configuration
    def _values(self, overrides: dict | None = None) -> dict:
        return {**parameter_values(self), **(overrides or {})}

    def _settings(self, overrides: dict | None = None, design: dict | None = None) -> LoopSettings:
        values = self._values(overrides)
        controller, observer = values["controller"], values["observer"]
        check_names(controller, observer)
        return LoopSettings(
            controller=controller, observer=observer, rate=float(values["rate"]),
            models=model_from_parameters(self, overrides), voltage_limit=float(values["voltage_limit"]),
            feedforward=bool(values["feedforward"]), dead_zone=float(values["dead_zone_compensation"]),
            dead_zone_threshold=float(values["dead_zone_threshold"]),
            controller_params=design if design is not None else design_params_from_values(values, controller),
        )

    def _build(self, settings: LoopSettings):
        controller = build_linear_controller(settings)
        return controller, summarize(controller, settings)

    def _on_set_parameters(self, params) -> SetParametersResult:
        if self._syncing_parameters:
            return SetParametersResult(successful=True)
        monitoring = {p.name: p.value for p in params if p.name in MONITORING_PARAMETERS}
        try:
            period = state_period_ns(monitoring["state_publish_rate"]) if "state_publish_rate" in monitoring else None
        except ValueError as exc:
            self.counters["refused_configurations"] += 1
            return SetParametersResult(successful=False, reason=str(exc))
        if len(monitoring) == len(params):  # nothing the design depends on: no rebuild, no switch
            if period is not None:
                self._state_period_ns = period
            return SetParametersResult(successful=True)
        try:
            settings = self._settings({p.name: p.value for p in params})
            controller, summary = self._build(settings)
        except (DesignError, ValueError) as exc:
            self.counters["refused_configurations"] += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (settings, controller, summary)
        if period is not None:
            self._state_period_ns = period
        return SetParametersResult(successful=True)

    def _on_configure(self, request: ConfigureController.Request, response: ConfigureController.Response):
        name = request.controller or self.settings.controller
        observer = request.observer or self.settings.observer
        try:
            check_names(name, observer)
            design, observer_params = split_design_parameters(
                ((p.name, p.values) for p in request.parameters), name, observer)
            settings = self._settings({"controller": name, "observer": observer}, design=design)
            controller, summary = self._build(settings)
            if observer_params or observer != self.settings.observer:
                build_observer(as_settings_update(settings, observer_params=observer_params))
        except (DesignError, ValueError) as exc:
            self.counters["refused_configurations"] += 1
            response.success = False
            response.message = f"refused, {self.settings.controller} + {self.settings.observer} stays in charge: {exc}"
            response.phase_margin = math.nan
            return response
        self._pending = (settings, controller, summary)
        if observer != self.settings.observer or observer_params:
            self._request_observer(observer, observer_params)
        self._syncing_parameters = True
        try:
            self.set_parameters([rclpy_parameter("controller", name), rclpy_parameter("observer", observer)])
        finally:
            self._syncing_parameters = False
        response.success = True
        response.message = f"accepted: {summary.text}"
        response.gains = summary.gains
        response.poles_real = [float(p.real) for p in summary.poles]
        response.poles_imag = [float(p.imag) for p in summary.poles]
        response.phase_margin = summary.phase_margin
        return response

    def _request_observer(self, observer: str, params: dict) -> None:
        """Ask the observer node (asynchronously) to switch; its own validation has the last word."""
        prefix = observer
        request = SetParameters.Request()
        request.parameters = [parameter_msg("observer", observer)] + [
            parameter_msg(f"{prefix}.{key}", value) for key, value in params.items()]
        if not self._observer_client.service_is_ready():
            self.get_logger().warning("observer node not reachable: its observer was not switched")
            return
        future = self._observer_client.call_async(request)
        future.add_done_callback(self._observer_switched)

    def _observer_switched(self, future) -> None:
        results = future.result().results if future.result() else []
        refused = [r.reason for r in results if not r.successful]
        if refused:
            self.get_logger().error(f"observer node refused the switch: {'; '.join(refused)}")

    # ------------------------------------------------------------ loop
    def _on_reference(self, msg: JointReference) -> None:
        values = (*msg.position, *msg.velocity, *msg.acceleration)
        if len(values) != 6 or not all(math.isfinite(v) for v in values) or not plausible(msg.position, msg.velocity):
            self.counters["dropped_references"] += 1
            return
        self._reference = (np.array(msg.position, float), np.array(msg.velocity, float),
                           np.array(msg.acceleration, float))
        self._reference_stamp = stamp_ns(msg.header.stamp)

    def _reference_at(self, stamp: int) -> tuple:
        """The reference carried forward to the estimate's stamp ``stamp`` [ns]: the trajectory
        generator publishes at its own rate (200 Hz) below the loop's, so between two references
        the position goes on with its velocity and acceleration (q + v dt + a dt^2 / 2, v + a dt).
        A reference older than MAX_EXTRAPOLATION, newer than the estimate or unstamped (a user's
        set-point) is used as it is."""
        position, velocity, acceleration = self._reference
        dt = (stamp - self._reference_stamp) * 1e-9
        if not 0.0 < dt <= MAX_EXTRAPOLATION or self._reference_stamp <= 0:
            return position, velocity, acceleration
        return position + dt * (velocity + (0.5 * dt) * acceleration), velocity + dt * acceleration, acceleration

    def _subscribe_preview_if_needed(self) -> None:
        """reference/preview only while the controller in charge takes a preview (the MPC's
        ``set_preview``): deserialising the 20-point JointTrajectory costs ~270 us a message
        (BENCHMARKS.md hot spot 5b), for nothing with the linear controllers."""
        # created once and kept after a switch away from the MPC: destroying a subscription under
        # the EventsExecutor has been reported to crash (rclpy issue 1644), and switches are rare
        if self._preview_sub is None and getattr(self.controller, "set_preview", None) is not None:
            self._preview_sub = self.create_subscription(JointTrajectory, "reference/preview", self._on_preview,
                                                         DEFAULT_QOS)

    def _on_preview(self, msg: JointTrajectory) -> None:
        self.preview = msg
        set_preview = getattr(self.controller, "set_preview", None)
        if set_preview is None or not msg.points:
            return
        times = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points])
        try:
            set_preview(times, np.array([p.positions for p in msg.points], dtype=float),
                        stamp=stamp_ns(msg.header.stamp) * 1e-9)
        except ValueError:
            self.counters["dropped_references"] += 1

    def _on_estimate(self, msg: StateEstimate) -> None:
        started = time.perf_counter()
        stamp = stamp_ns(msg.header.stamp)
        order = self._stamps.classify(stamp)
        if order == "repeat":
            self.counters["repeated_stamps"] += 1
            self.command_pub.publish(self._command)
            return
        if order == "invalid":
            self.counters["dropped_old_stamps"] += 1
            return
        position, velocity = msg.position, msg.velocity
        if (len(position) != 2 or len(velocity) != 2 or not all(math.isfinite(v) for v in (*position, *velocity))
                or not plausible(position, velocity)):
            self.counters["dropped_estimates"] += 1
            return
        self._stamps.accept(stamp)
        last_u = self._last_u
        if order == "restart" and self._started:
            self.counters["restarts"] += 1
            self._restart_from_0V()
        elif msg.has_measurement and self._started and (last_u[0] != 0.0 or last_u[1] != 0.0):
            applied = msg.applied_voltage
            if applied[0] == 0.0 and applied[1] == 0.0:
                self.counters["restarts_from_0V"] += 1
                self._restart_from_0V()
        if self._pending is not None:
            self._switch(position, velocity)
        state = self._state
        if self._reference is None:
            u = np.zeros(2)
            state.mode = ControllerState.MODE_IDLE
            reference = np.asarray(position, float)
        else:
            reference, ref_velocity, ref_acceleration = self._reference_at(stamp)
            if not self._started:
                self.controller.reset(position, velocity, self._last_u)
                self._started = True
            feedback = position
            if msg.has_measurement and getattr(self.controller, "uses_measurement", False):
                feedback = msg.measured_position
            if self._preview_sub is not None and hasattr(self.controller, "set_preview"):  # the MPC ages its preview
                u = self.controller.compute(reference, ref_velocity, ref_acceleration, feedback, velocity,
                                            stamp=stamp * 1e-9)
            else:
                u = self.controller.compute(reference, ref_velocity, ref_acceleration, feedback, velocity)
            state.mode = (ControllerState.MODE_FALLBACK if getattr(self.controller, "fallback", False)
                          else ControllerState.MODE_RUNNING)
        self._last_u[:] = u
        command = self._command
        command.header.stamp = msg.header.stamp
        command.voltage = self._last_u.tolist()
        self.command_pub.publish(command)
        self.counters["commands"] += 1
        saturated = [bool(s) for s in getattr(self.controller, "saturated", (False, False))] if self._started else [False, False]
        if any(saturated):
            self.counters["saturated_ticks"] += 1
        if not self._state_due(stamp, state.mode):
            return
        state.header.stamp = msg.header.stamp
        state.controller = self.settings.controller
        state.observer = msg.observer or self.settings.observer
        state.reference = reference.tolist()
        state.position = list(position)
        state.velocity = list(velocity)
        state.error = (reference - np.asarray(position)).tolist()
        state.command = command.voltage
        state.saturated = saturated
        state.solve_time = getattr(self.controller, "solve_time", time.perf_counter() - started)
        self.state_pub.publish(state)

    def _state_due(self, stamp: int, mode: str) -> bool:
        """Whether the tick stamped ``stamp`` [ns] publishes controller/state: always with
        ``state_publish_rate`` 0; else one period since the last published stamp, less half the
        tick spacing (1 kHz and 100 Hz give exactly every 10th tick), a mode change, or a stamp
        older than the last (a restarted clock).  Records the tick when it is due."""
        period = self._state_period_ns
        last = self._last_state_ns
        if period and last is not None and mode == self._last_state_mode and stamp >= last:
            spacing = round(1e9 / self.settings.rate)
            if stamp - last < period - min(spacing, period) // 2:
                return False
        self._last_state_ns = stamp
        self._last_state_mode = mode
        return True

    @property
    def has_reference(self) -> bool:
        """Whether a reference/joints has been received (before it, the controller commands 0 V)."""
        return self._reference is not None

    def _switch(self, position, velocity) -> None:
        settings, controller, summary = self._pending
        self._pending = None
        controller.reset(position, velocity, self._last_u)
        self.settings, self.controller, self.summary = settings, controller, summary
        self._subscribe_preview_if_needed()
        self._started = self._reference is not None
        self.counters["switches"] += 1
        self.get_logger().info(f"controller switched: {summary.text}")

    def _restart_from_0V(self) -> None:
        """The driver applies 0 V (or the loop restarted): forget the state the controller built
        up, so the next computation starts bumplessly from the 0 V really applied."""
        self._started = False
        self._last_u[:] = 0.0

    def _publish_diagnostics(self) -> None:
        # WARN (and a log line at most once per second, an INFO when over) when over the last
        # second more than 1 % of the estimates came out of order, or more than 1 % of the
        # commands restarted from 0 V (the driver did not apply them: the loop is being lost)
        from pantograph_kinematics.loop_health import LoopHealth, Share, ThrottledReport

        if getattr(self, "_health", None) is None:
            self._health = LoopHealth()
            self._health_log = ThrottledReport(f"{self.get_name()} (controller)")
        c = self.counters
        now = time.monotonic()
        verdict = self._health.judge(now, [
            Share("out of order", "estimates", c["dropped_old_stamps"], c["commands"] + c["dropped_old_stamps"]),
            Share("restarted from 0 V (commands not applied)", "commands", c["restarts_from_0V"], c["commands"])])
        line = self._health_log.report(now, verdict)
        # one call site per severity: rclpy refuses another severity from the same line
        if line is not None and line[0] == "warn":
            self.get_logger().warning(line[1])
        elif line is not None:
            self.get_logger().info(line[1])
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if verdict.warn else DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: controller",
            message=self.summary.text + (f"; {verdict.message}" if verdict.warn else ""),
            values=[KeyValue(key=k, value=str(v)) for k, v in self.counters.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


def state_period_ns(rate) -> int:
    """controller/state period [ns] from ``state_publish_rate`` [Hz]; 0 = every tick.

    ValueError naming the parameter for a non-number, NaN, a negative or a rate above
    MAX_STATE_PUBLISH_RATE (the descriptor's range, checked again here: a NaN passes a range)."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise ValueError(f"state_publish_rate must be a number [Hz], got {rate!r}") from None
    if not (math.isfinite(value) and 0.0 <= value <= MAX_STATE_PUBLISH_RATE):
        raise ValueError(f"state_publish_rate must be in [0, {MAX_STATE_PUBLISH_RATE:g}] Hz (0 = every tick), "
                         f"got {value}")
    return round(1e9 / value) if value > 0.0 else 0


#: Longest time a reference is carried forward with its velocity and acceleration [s]: 4 periods of
#: the trajectory generator's 200 Hz (a reference stream that stopped is then held, not extrapolated).
MAX_EXTRAPOLATION = 0.02


def plausible(position, velocity) -> bool:
    """Angles and velocities within what the linkage can do (MAX_JOINT_ANGLE, MAX_VELOCITY)."""
    return (abs(position[0]) <= MAX_JOINT_ANGLE and abs(position[1]) <= MAX_JOINT_ANGLE
            and abs(velocity[0]) <= MAX_VELOCITY and abs(velocity[1]) <= MAX_VELOCITY)


def rclpy_parameter(name: str, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


def parameter_msg(name: str, value) -> ParameterMsg:
    """An rcl_interfaces Parameter message for a string, number or list of numbers."""
    pv = ParameterValue()
    if isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, (list, tuple)):
        pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, [float(v) for v in value]
    else:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    return ParameterMsg(name=name, value=pv)


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
