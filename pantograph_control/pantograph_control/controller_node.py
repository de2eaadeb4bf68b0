"""``controller`` node: state_estimate + reference/joints -> cmd_voltage and controller/state.

Wiring (parameters, topics, services) around the pure loop logic of
:mod:`pantograph_control.controller_loop` and the laws of :mod:`pantograph_control.plugins`
(report section 6). Stamps in ns, voltages in V, angles in rad.

Each state_estimate (stamp t_k) is answered with a VoltageCommand stamped t_k, which the driver
applies at tick k+1 (DESIGN section 3). The controller (a plugin,
:mod:`pantograph_control.plugins`: ours are ``p``, ``pv``, ``state_feedback_place``,
``state_feedback_lq``, ``mpc``) and the observer whose defaults it designs for are parameters; they
change at run time with ``ros2 param set`` or the ``controller/configure`` service. Every parameter
is declared from the schemas (:mod:`pantograph_control.node_schemas`: the node's, the model's, each
installed controller plugin's under its prefix), and a value that fails them is refused with the
reason. Which observer runs has one source of truth, the observer node: a change of the
controller's ``observer`` (by either way) asks the observer node to switch (refused there: the
controller goes back to the one it runs, with an ERROR), and a change of the observer node's
``observer`` (``ros2 param set /pantograph/observer observer ...``, seen on /parameter_events)
redesigns the controller for it. A design that is invalid or unstable is refused with the reason
and the running controller stays in charge; an accepted one takes over at the next tick, bumplessly
(it starts from the last command).

The references are kept by the stamps they are valid for (controller_loop.ReferenceTrack; the
trajectory generator runs at its own rate, 200 Hz, below the loop's, and on its timed path the ik
sends each reference ``reference_lead`` ahead). The reference at an estimate's stamp is the cubic
Hermite between the references either side of it; after the newest, the newest carried forward with
its velocity and acceleration, for at most ``MAX_EXTRAPOLATION`` (20 ms); an older or unstamped
reference is held as it is. A law with a feed-forward lead (``feedforward_lead``: the tick and the
model's delay, until its command acts) takes its feed-forward from the reference at that time, so
it brakes and turns for a corner when its command reaches the motor, not a lead too late.

Until a reference arrives the node answers with 0 V (mode ``idle``). A non-finite, malformed or
implausible (|angle| > pi rad, |velocity| > 1e3 rad/s) reference or estimate is dropped (the last
valid reference is held) and counted on /diagnostics, as is a negative or older estimate stamp; a
repeated estimate stamp (the lockstep simulator asking again) is answered with the last command,
unchanged.

No wind-up while the driver does not apply the commands. The estimate passes on the voltage the
driver applied (``applied_voltage``, from joint_states): 0 V on both joints for
``STOP_DETECTION_TIME`` (10 ms) while the controller commands a voltage means the motors are
stopped (disabled, e-stopped, command watchdog), so the controller restarts from 0 V
(``restarts_from_0V`` counts the stops) and resumes bumplessly when the driver powers the motors
again. A shorter 0 V is a command that is late (real time: the applied voltage lags the command by
a tick or more) and changes nothing. A stamp more than 1 s before or after the last one (a
restarted simulator, a clock step, a stall) restarts it the same way (``restarts``).

After a gap in the estimates of more than ``ESTIMATE_GAP`` (0.25 s: the measurements stopped, say
the network to the driver was down, and the driver applied 0 V meanwhile; also a gap beyond 1 s,
which counts as a restart as well) the reference held from before is stale: the controller holds
where the joints are (``stale_references``) until the next reference arrives (at once while a path
runs; the trajectory generator sets one where the end effector is when the measurements come back
after it stopped a path for their loss), instead of driving the plant to a point set before the
gap.

``controller/state`` (monitoring: reference, estimate, error, command, saturation, solve time) is
published at ``state_publish_rate`` (default 100 Hz, as ros2_control's controllers publish their
state at a monitoring rate) by the state_estimate stamps (so lockstep runs stay deterministic;
every 10th tick of a 1 kHz loop), and also whenever the mode changes (idle / running / fallback):
one message less per tick on the hot path.
``state_publish_rate`` 0 publishes it on every tick (the main job does, for its step metrics and
MPC solve-time statistics). cmd_voltage is published on every tick regardless; the counters
(saturated ticks, ...) on /diagnostics count every tick.
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from pantograph_msgs.msg import ControllerState, JointReference, StateEstimate, VoltageCommand
from pantograph_common.loop_codec import (CdrError, decode_joint_trajectory,
                                              decode_state_estimate, encode_voltage_command)
from pantograph_msgs.srv import ConfigureController
from pantograph_common.monitor_codec import encode_controller_state
from pantograph_common.loop_health import Event, LoopHealth, Share, ThrottledReport, Verdict
from pantograph_common.node_support import (CONTROL_QOS, DEFAULT_QOS, LOOP_QOS, NAMESPACE,
                                                STREAM_QOS, StampSequence, count_unordered,
                                                log_report, node_main, parameter_values,
                                                publish_diagnostics, scheduling_of, stamp_ns)
from pantograph_common.parameter_schema import declare

from . import plugins
from .configuration import (LoopSettings, as_settings_update, build_linear_controller,
                            build_observer, check_names, loop_delay_margin,
                            split_design_parameters, summarize)
from .controller_loop import (ESTIMATE_GAP, FALLBACK_SHARE, LATENCY_HISTORY,  # noqa: F401
                              LATENCY_MARGIN_SHARE, MAX_EXTRAPOLATION, MAX_PREDICTOR_GAP,
                              MAX_STATE_PUBLISH_RATE, MAX_VELOCITY, MONITORING_PARAMETERS,
                              STOP_DETECTION_NS, STOP_DETECTION_TIME, CommandLatency, Prediction,
                              ReferenceTrack, StateSchedule, StopDetector, fallback_problem,
                              latency_problems, plausible, state_period_ns)
from .joint_designs import DesignError
from .node_schemas import (RENAMED_CONTROLLER, controller_node_schema, declare_renamed,
                           plugin_values, refusals)
from .controller_observer_link import ObserverLink, parameter_msg, rclpy_parameter  # noqa: F401
from .observer_node import model_from_parameters


class ControllerNode(ObserverLink, Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "controller", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        # every parameter from the schemas: the node's, the model's, each controller plugin's
        # under its prefix (parameters/*.yaml; node_schemas)
        self.schema = controller_node_schema()
        declare(self, self.schema)
        declare_renamed(self, RENAMED_CONTROLLER)

        self._schedule = StateSchedule(
            state_period_ns(self.get_parameter("state_publish_rate").value))
        self.settings = self._settings()
        self.controller = build_linear_controller(self.settings)
        self.summary = summarize(self.controller, self.settings)
        self.margin = loop_delay_margin(self.controller, self.settings)
        self._pending = None
        self._syncing_parameters = False
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.command_pub = self.create_publisher(VoltageCommand, "cmd_voltage", STREAM_QOS)
        self.state_pub = self.create_publisher(ControllerState, "controller/state", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # raw: the loop's messages are (de)coded by loop_codec, no Python message per tick
        self.create_subscription(StateEstimate, "state_estimate", self._on_estimate, CONTROL_QOS,
                                 raw=True)
        self.create_subscription(JointReference, "reference/joints", self._on_reference, LOOP_QOS)
        self._preview_sub = None
        self._subscribe_preview_if_needed()
        self.create_service(ConfigureController, "controller/configure", self._on_configure)
        observer_node = self.get_parameter("observer_node").value
        self._observer_client = self.create_client(SetParameters,
                                                   f"{observer_node}/set_parameters")
        self._observer_fqn = f"{self.get_namespace().rstrip('/')}/{observer_node}"
        self._following_observer = False  # a change that follows the observer node: not sent back
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event,
                                 DEFAULT_QOS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._references = ReferenceTrack()  # the references/joints by their stamps
        self.preview = None  # latest reference/preview (for MPC)
        self._command = b""  # the last cmd_voltage published (CDR), answered again to a repeat
        self._stamps = StampSequence()
        self._last_u = np.zeros(2)
        self._started = False
        self._answered_ns: int | None = None  # stamp of the last estimate answered with a command
        self.counters = {"commands": 0, "repeated_stamps": 0, "dropped_old_stamps": 0,
                         "dropped_estimates": 0, "dropped_references": 0, "saturated_ticks": 0,
                         "restarts_from_0V": 0, "restarts": 0, "stale_references": 0,
                         "switches": 0, "refused_configurations": 0}
        self._stops = StopDetector(self.counters)
        self._period_ns = round(1e9 / self.settings.rate)  # the loop's tick [ns]
        self._latency = CommandLatency(self._period_ns)
        self._sent = self._latency.sent  # the last commands (CommandLatency)
        self._window_counters = dict(self.counters)  # the counters at the last diagnostics
        self._health = LoopHealth()  # estimates out of order, motor stops: over the last second
        self._health_log = ThrottledReport(f"{self.get_name()} (controller)")
        self._verdict = Verdict(warn=False)  # the last judgement (latency and MPC checks included)
        self._last_solves = (0, 0)  # MPC (solves, fallbacks) at the last diagnostics
        self._prediction = Prediction(self.controller, self.settings)
        self.get_logger().info(f"controller up: {self.summary.text}")

    @property
    def _state_period_ns(self) -> int:
        """The controller/state period [ns] (0: every tick)."""
        return self._schedule.period_ns

    @_state_period_ns.setter
    def _state_period_ns(self, period: int) -> None:
        self._schedule.period_ns = period

    # ------------------------------------------------------------ configuration
    def _values(self, overrides: dict | None = None) -> dict:
        return {**parameter_values(self), **(overrides or {})}

    def _settings(self, overrides: dict | None = None, design: dict | None = None) -> LoopSettings:
        """Return the loop settings of the parameters (with ``overrides``).

        The design is the controller plugin's from its parameters, or ``design`` (a configure
        request's).
        """
        values = self._values(overrides)
        controller, observer = values["controller"], values["observer"]
        check_names(controller, observer)
        settings = LoopSettings(
            controller=controller, observer=observer, rate=float(values["rate"]),
            models=model_from_parameters(self, overrides),
            voltage_limit=float(values["voltage_limit"]),
            feedforward=bool(values["feedforward"]),
            delay_compensation=bool(values["delay_compensation"]),
            dead_zone=float(values["dead_zone_compensation"]),
            dead_zone_threshold=float(values["dead_zone_threshold"]),
        )
        plugin = plugins.controller_plugin(controller)
        settings.controller_params = (
            dict(design) if design is not None
            else plugin.design(plugin_values(values, plugin.prefix), settings))
        return settings

    def _build(self, settings: LoopSettings):
        controller = build_linear_controller(settings)
        return controller, summarize(controller, settings)

    def _on_set_parameters(self, params) -> SetParametersResult:
        if self._syncing_parameters:
            return SetParametersResult(successful=True)
        refused = refusals(self.schema, ((p.name, p.value) for p in params), RENAMED_CONTROLLER)
        if refused:
            self.counters["refused_configurations"] += 1
            return SetParametersResult(successful=False, reason="; ".join(refused))
        monitoring = {p.name: p.value for p in params if p.name in MONITORING_PARAMETERS}
        try:
            period = (state_period_ns(monitoring["state_publish_rate"])
                      if "state_publish_rate" in monitoring else None)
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
        observer = next((p.value for p in params if p.name == "observer"), None)
        if (observer is not None and not self._following_observer
                and observer != self.get_parameter("observer").value):
            self._request_observer(observer, {}, previous=self.get_parameter("observer").value)
        return SetParametersResult(successful=True)

    def _on_configure(self, request: ConfigureController.Request,
                      response: ConfigureController.Response):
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
            response.message = (f"refused, {self.settings.controller} + {self.settings.observer} "
                                f"stays in charge: {exc}")
            response.phase_margin = math.nan
            return response
        self._pending = (settings, controller, summary)
        if observer != self.settings.observer or observer_params:
            self._request_observer(observer, observer_params)
        self._syncing_parameters = True
        try:
            self.set_parameters([rclpy_parameter("controller", name),
                                 rclpy_parameter("observer", observer)])
        finally:
            self._syncing_parameters = False
        response.success = True
        response.message = f"accepted: {summary.text}"
        response.gains = summary.gains
        response.poles_real = [float(p.real) for p in summary.poles]
        response.poles_imag = [float(p.imag) for p in summary.poles]
        response.phase_margin = summary.phase_margin
        return response

    # ------------------------------------------------------------ loop
    def _on_reference(self, msg: JointReference) -> None:
        values = (*msg.position, *msg.velocity, *msg.acceleration)
        if (len(values) != 6 or not all(math.isfinite(v) for v in values)
                or not plausible(msg.position, msg.velocity)):
            self.counters["dropped_references"] += 1
            return
        self._references.add(stamp_ns(msg.header.stamp),
                             (np.array(msg.position, float), np.array(msg.velocity, float),
                              np.array(msg.acceleration, float)))

    def _subscribe_preview_if_needed(self) -> None:
        """Subscribe to reference/preview while the controller in charge takes a preview.

        Subscribe to reference/preview only while the controller in charge takes a preview (the
        MPC's ``set_preview``): deserialising the 20-point JointTrajectory costs more than a linear
        controller's whole tick, for nothing with the linear controllers.
        """
        # created once and kept after a switch away from the MPC: destroying a subscription under
        # the EventsExecutor has been reported to crash (rclpy issue 1644), and switches are rare
        if self._preview_sub is None and getattr(self.controller, "set_preview", None) is not None:
            # raw: decoded by loop_codec
            self._preview_sub = self.create_subscription(JointTrajectory, "reference/preview",
                                                         self._on_preview, DEFAULT_QOS, raw=True)

    def _on_preview(self, msg: bytes | JointTrajectory) -> None:
        """Handle a reference/preview (CDR bytes from the raw subscription, or a message)."""
        try:
            preview = decode_joint_trajectory(msg)
        except CdrError:
            self.counters["dropped_references"] += 1
            return
        self.preview = preview
        set_preview = getattr(self.controller, "set_preview", None)
        if set_preview is None or not preview.times:
            return
        try:
            set_preview(np.array(preview.times), np.array(preview.positions, dtype=float),
                        stamp=preview.stamp_ns * 1e-9)
        except ValueError:
            self.counters["dropped_references"] += 1


    def _on_estimate(self, msg: bytes | StateEstimate) -> None:
        """Handle a state_estimate (CDR bytes from the raw subscription, or a message)."""
        started = time.perf_counter()
        try:
            est = decode_state_estimate(msg)
        except CdrError:
            self.counters["dropped_estimates"] += 1
            return
        stamp = est.stamp_ns
        order = self._stamps.classify(stamp)
        if order == "repeat" or order == "invalid":  # answered again / dropped
            count_unordered(order, self.counters, self.command_pub.publish, self._command)
            return
        # checked as floats, then arrays for the laws
        position, velocity = est.position, est.velocity
        if not (all(math.isfinite(v) for v in (*position, *velocity))
                and plausible(position, velocity)):
            self.counters["dropped_estimates"] += 1
            return
        position, velocity = np.array(position), np.array(velocity)
        has_measurement = est.has_measurement
        applied = np.array(est.applied_voltage)
        previous = self._stamps.last_ns
        self._stamps.accept(stamp)
        if order == "restart" and self._started:
            self.counters["restarts"] += 1
            self._restart_from_0V()
        if (previous is not None and stamp - previous > ESTIMATE_GAP * 1e9
                and self._reference is not None):
            # also a gap long enough to count as a restart (a partition of more than 1 s): the
            # reference from before it is stale either way
            self.counters["stale_references"] += 1
            self._references.hold(position)
            self._restart_from_0V()
        elif (order != "restart" and has_measurement and self._started
              and self._stops.check(stamp, est.applied_voltage, self._last_u, self._answered_ns)):
            self._restart_from_0V()
        if has_measurement:
            self._latency.observe(stamp, est.applied_voltage)
        if self._prediction.predictor is not None:
            self._prediction.push(stamp, applied if has_measurement else self._last_u,
                                  self.controller, self._sent, self._period_ns)
        if self._pending is not None:
            self._switch(position, velocity)
        if self._reference is None:
            u = np.zeros(2)
            mode = ControllerState.MODE_IDLE
            reference = np.asarray(position, float)
        else:
            reference, ref_velocity, ref_acceleration = self._references.at(stamp)
            if not self._started:
                self.controller.reset(position, velocity, self._last_u)
                self._started = True
            feedback = position
            if has_measurement and getattr(self.controller, "uses_measurement", False):
                feedback = np.array(est.measured_position)
            predictor = self._prediction.predictor
            # the MPC ages its preview
            if self._preview_sub is not None and hasattr(self.controller, "set_preview"):
                u = self.controller.compute(reference, ref_velocity, ref_acceleration, feedback,
                                            velocity, stamp=stamp * 1e-9,
                                            applied_voltage=applied if has_measurement else None)
            elif predictor is not None:  # the state and the reference when the command acts
                predicted_position, predicted_velocity = predictor.predict(position, velocity)
                u = self.controller.compute(*self._references.ahead(stamp,
                                                                    self._prediction.lead_ns),
                                            predicted_position, predicted_velocity)
            elif self._prediction.feedforward_lead_ns is not None:
                # the feed-forward from the reference when the command acts
                _, lead_velocity, lead_acceleration = self._references.ahead(
                    stamp, self._prediction.feedforward_lead_ns)
                u = self.controller.compute(reference, ref_velocity, ref_acceleration, feedback,
                                            velocity, lead_velocity, lead_acceleration)
            else:
                u = self.controller.compute(reference, ref_velocity, ref_acceleration, feedback,
                                            velocity)
            mode = (ControllerState.MODE_FALLBACK if getattr(self.controller, "fallback", False)
                    else ControllerState.MODE_RUNNING)
        self._last_u[:] = u
        voltage = self._last_u.tolist()
        self._command = encode_voltage_command(stamp, voltage)
        self.command_pub.publish(self._command)
        self._answered_ns = stamp
        friction = getattr(self.controller, "friction_voltage", None)
        self._sent.append(((voltage[0], voltage[1]),
                           (0.0, 0.0) if friction is None else (friction[0], friction[1]), stamp))
        self.counters["commands"] += 1
        saturated = ([bool(s) for s in getattr(self.controller, "saturated", (False, False))]
                     if self._started else [False, False])
        if any(saturated):
            self.counters["saturated_ticks"] += 1
        if not self._schedule.due(stamp, mode, self.settings.rate):
            return
        self.state_pub.publish(encode_controller_state(
            stamp, self.settings.controller, est.observer or self.settings.observer, mode,
            reference.tolist(), position, velocity, (reference - np.asarray(position)).tolist(),
            voltage, saturated,
            getattr(self.controller, "solve_time", time.perf_counter() - started)))

    @property
    def _reference(self) -> tuple | None:
        """The newest reference/joints (position, velocity, acceleration); None before one."""
        return self._references.latest

    @property
    def has_reference(self) -> bool:
        """Whether a reference/joints has come (before it, the controller commands 0 V)."""
        return self._reference is not None

    def _switch(self, position, velocity) -> None:
        settings, controller, summary = self._pending
        self._pending = None
        controller.reset(position, velocity, self._last_u)
        self.settings, self.controller, self.summary = settings, controller, summary
        self.margin = loop_delay_margin(controller, settings)
        self._last_solves = (0, 0)
        self._prediction = Prediction(controller, settings, self._prediction)
        self._subscribe_preview_if_needed()
        self._started = self._reference is not None
        self.counters["switches"] += 1
        self.get_logger().info(f"controller switched: {summary.text}")


    def _restart_from_0V(self) -> None:
        """Forget the state the controller built up (the driver applies 0 V, or a restart).

        Forget, when the driver applies 0 V (or the loop restarted), the state the controller built
        up, so the next computation starts bumplessly from the 0 V really applied.
        """
        self._started = False
        self._last_u[:] = 0.0

    def loop_health(self, now: float | None = None) -> tuple[str, dict]:
        """Return what went wrong over the last diagnostics period, and the figures.

        Return what went wrong over the last diagnostics period (about a second) as a WARN text (""
        when nothing did) and the figures behind it: estimates out of order (more than 1 %), stops
        of the motors by the driver, the command latency the loop measured against the design's
        delay margin (PM / crossover of the loop with its own delay; the MPC: against its period),
        MPC fallbacks (more than 1 % of the solves). ``now``: a monotonic time [s] (default the
        clock's). Each call starts the next period.
        """
        c = self.counters
        now = time.monotonic() if now is None else now
        verdict = self._health.judge(now, [
            Share("out of order", "estimates", c["dropped_old_stamps"],
                  c["commands"] + c["dropped_old_stamps"]),
            Event("the driver stopped the motors while commanding", c["restarts_from_0V"])])
        problems = list(verdict.problems)
        latencies = self._latency.take()
        figures: dict = {"latency_samples": len(latencies)}
        problems += latency_problems(latencies, self.margin, self.controller, figures)
        fallback, self._last_solves = fallback_problem(self.controller, self._last_solves)
        if fallback:
            problems.append(fallback)
        warn = bool(problems)
        self._verdict = Verdict(warn=warn, problems=problems, window=verdict.window,
                                changed=warn != self._verdict.warn)
        return self._verdict.message, figures

    def _publish_diagnostics(self) -> None:
        # WARN on /diagnostics with the figures, and a log line at most once per second while it
        # lasts and an INFO when it is over (pantograph_common.loop_health, as every node)
        now = time.monotonic()
        warning, figures = self.loop_health(now)
        log_report(self.get_logger(), self._health_log.report(now, self._verdict))
        values = {**self.counters, **figures, "scheduling": scheduling_of(self)}
        publish_diagnostics(self, self.diagnostics_pub, DiagnosticStatus(
            level=DiagnosticStatus.WARN if warning else DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: controller",
            message=self.summary.text + (f"; {warning}" if warning else ""),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        ))

main = node_main(ControllerNode)


if __name__ == "__main__":
    raise SystemExit(main())
