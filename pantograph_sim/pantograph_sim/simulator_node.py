"""``simulator``: the servo driver node with the simulated backend, its clock and its services.

Topics, services, parameters and safety are the driver's (pantograph_driver.driver_node); the
``sim.*`` parameters configure the plant (defaults: the report's bench). The simulator adds its
clock (``parameters/simulator_node.yaml``), through the driver node's hooks: ``mode: realtime``
is the driver's loop; ``mode: lockstep`` (:mod:`pantograph_sim.lockstep`) ticks as soon as the
command answering the current tick arrives, stamps in simulated time (tick k at k periods),
published on ``/clock`` before each tick's joint_states, an unanswered tick repeated after
``lockstep_timeout`` and advanced after ``lockstep_retries`` repeats (``hold_lockstep`` holds the
loop between two ticks). In lockstep the commands may go through the timing faults
(``timing_faults.*``, :mod:`pantograph_sim.timing_faults`), counted on /diagnostics; they are
refused in real time. Extra services:

- ``sim/reset`` (pantograph_msgs/ResetSimulation): motors at rest at the given angles; the driver
  is disabled (0 V) and must be re-enabled.
- ``sim/set_disturbance`` (pantograph_msgs/SetDisturbance): disturbances and measurement noise of
  report 5.4.2 / 6.6; all zeros clear them. Non-finite, negative or implausible values (voltages
  beyond 100 V, angles beyond 2 pi rad, frequencies beyond 1e4 rad/s) are refused, nothing changes.

Every refused request is counted (``refused_requests`` on /diagnostics).
"""
from __future__ import annotations

import math
import time
from typing import Any

from rclpy.clock import Clock
from rosgraph_msgs.msg import Clock as ClockMsg

from pantograph_msgs.srv import ResetSimulation, SetDisturbance
from pantograph_driver.driver_node import ServoDriverNode, driver_node_schema
from pantograph_driver.loop_timing import TickClock
from pantograph_common.loop_codec import encode_clock
from pantograph_common.node_support import STREAM_QOS, plain, run_node
from pantograph_common.parameter_schema import Schema, package_schema

from .disturbance import Disturbance, Sinusoid
from .lockstep import LockstepClock, simulated_time
from .timing_faults import FIELDS as TIMING_FAULT_FIELDS, TimingFaults, simulator_timing_faults


#: Bounds of the SetDisturbance fields: far beyond any experiment, below what makes the plant
#: overflow (a 1e300 V step would leave the workspace in one tick and the numbers inf).
DISTURBANCE_BOUNDS = {
    "input_step": 100.0, "input_sine_amplitude": 100.0,  # [V]
    "output_sine_amplitude": 2 * math.pi, "noise_sine_amplitude": 2 * math.pi,
    "noise_std": 2 * math.pi,  # [rad]
    # [rad/s]
    "input_sine_frequency": 1e4, "output_sine_frequency": 1e4, "noise_sine_frequency": 1e4,
}


def disturbance_from_request(request: SetDisturbance.Request) -> Disturbance:
    """Translate a SetDisturbance request into a plant Disturbance (ValueError when invalid)."""
    values = {name: [float(v) for v in getattr(request, name)] for name in DISTURBANCE_BOUNDS}
    for name, pair in values.items():
        if not all(math.isfinite(v) for v in pair):
            raise ValueError(f"{name} must be finite, got {pair}")
        if ("frequency" in name or name == "noise_std") and any(v < 0 for v in pair):
            raise ValueError(f"{name} must be >= 0, got {pair}")
        bound = DISTURBANCE_BOUNDS[name]
        if any(abs(v) > bound for v in pair):
            raise ValueError(f"{name} must be within +-{bound:g}, got {pair}")
    if values["noise_std"][0] != values["noise_std"][1]:
        raise ValueError("noise_std must be the same on both joints (one noise level per plant)")

    def sines(amplitude: str, frequency: str) -> tuple[Sinusoid, ...]:
        out = []
        for joint in range(2):
            a = values[amplitude][joint]
            if a != 0.0:
                pair = (a, 0.0) if joint == 0 else (0.0, a)
                out.append(Sinusoid(amplitude=pair, frequency=values[frequency][joint]))
        return tuple(out)

    return Disturbance(
        input_step=tuple(values["input_step"]),
        input_sines=sines("input_sine_amplitude", "input_sine_frequency"),
        output_sines=sines("output_sine_amplitude", "output_sine_frequency"),
        measurement_sines=sines("noise_sine_amplitude", "noise_sine_frequency"),
        noise_std=values["noise_std"][0],
    )


def simulator_node_schema() -> Schema:
    """Return the simulator's parameters.

    The driver's (``backend`` defaulting to ``sim``) with its own
    (``parameters/simulator_node.yaml``: ``backend`` and ``mode`` replace the driver's).
    """
    schema = driver_node_schema("sim")
    specs = dict(schema.specs)
    specs.update(package_schema(__package__, "simulator_node").specs)
    return Schema(schema.namespace, specs)


class SimulatorNode(ServoDriverNode):
    """The driver with backend ``sim`` and the simulator's clock; see the module docstring."""

    def __init__(self, node_name: str = "simulator", **kwargs) -> None:
        self.timing_faults: TimingFaults | None = None
        self.clock_pub = None
        super().__init__(node_name, default_backend="sim", **kwargs)
        self.refused_requests = 0
        self.create_service(ResetSimulation, "sim/reset", self._on_reset)
        self.create_service(SetDisturbance, "sim/set_disturbance", self._on_set_disturbance)

    # ---------------------------------------------------------------- the driver's clock hooks
    @classmethod
    def node_schema(cls, default_backend: str) -> Schema:
        return simulator_node_schema()

    def _check_overrides(self, overrides: dict[str, Any], backend: str) -> None:
        """Take every override: the simulator's parameters are its own."""

    def _configure_time(self, p: dict[str, Any]) -> None:
        """Set the timing faults and, in lockstep, simulated time on /clock (ValueError if bad)."""
        if not self.simulated:
            raise ValueError("the simulator node needs backend 'sim'; run the driver for hardware")
        self.timing_faults = simulator_timing_faults(
            {name: p[f"timing_faults.{name}"] for name in TIMING_FAULT_FIELDS}, self.period,
            self.mode)
        if self.timing_faults is not None:
            self.command_transport = self.timing_faults
            self.before_output = self._submit_due_commands
        if self.mode == "lockstep":
            self._now = self._simulated_time
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", STREAM_QOS)
            self.on_stamp = self._publish_clock
            self.on_answer = self._answered

    def _tick_clock(self, p: dict[str, Any], wall: float) -> TickClock:
        if self.mode != "lockstep":
            return super()._tick_clock(p, wall)
        return LockstepClock(self.period, p["max_catch_up_periods"], p["lockstep_timeout"],
                             p["lockstep_retries"], wall)

    def _start_ticking(self, p: dict[str, Any], steady: Clock) -> None:
        """Real time: the driver's timer. Lockstep: the watch of unanswered ticks."""
        if self.mode != "lockstep":
            super()._start_ticking(p, steady)
            return
        self.create_timer(min(p["lockstep_timeout"], 0.05), self._lockstep_watch, clock=steady)

    def _started(self) -> None:
        if self.mode == "lockstep":
            self.tick()  # tick 0: the first joint_states, which the controller answers

    # ---------------------------------------------------------------- lockstep
    def _simulated_time(self) -> tuple[float, int]:
        """Time of this tick in lockstep: simulated (s, ns)."""
        return simulated_time(self.tick_count, self.period)

    def _publish_clock(self, ns: int) -> None:
        self.clock_pub.publish(encode_clock(ns))

    def _answered(self, ns: int) -> None:
        """Tick on when the command stamped ``ns`` answers the current tick (and not held)."""
        if ns == self._last_stamp_ns and not self.clock.held:
            self.tick()

    def _submit_due_commands(self) -> None:
        """Submit the commands the timing-fault model delivers at this tick to the safety layer."""
        for volts, stamp in self.timing_faults.due(self.tick_count):
            self.safety.submit_command(volts, stamp)

    def hold_lockstep(self, held: bool) -> None:
        """Lockstep: hold the loop between two ticks, or release it (in real time: nothing).

        While held, the command answering the last tick is taken (the safety layer holds it) but no
        tick follows, and the watch neither repeats nor advances a tick: the loop stops between two
        ticks, and what is in flight can be delivered before nodes are changed (the main job
        between experiments). Released, the loop goes on at the next answer.
        """
        if isinstance(self.clock, LockstepClock):
            self.clock.hold(held, time.monotonic())

    def _lockstep_watch(self) -> None:
        """No answer for lockstep_timeout.

        Publish the same tick again (the observer and the controller answer a repeated stamp with
        their last output, unchanged), and after lockstep_retries repeats advance anyway, so a dead
        controller never stalls the simulation (the command watchdog then brings the motors to 0
        V).
        """
        action = self.clock.watch(time.monotonic())
        if action == "repeat":
            self.joint_states_pub.publish(self._joint_state)
            self.writer_guard.published(self._last_stamp_ns)
        elif action == "advance":
            self.tick()

    # ---------------------------------------------------------------- diagnostics
    def fault_statistics(self) -> dict[str, Any]:
        """Return the injected timing faults (``timing_faults.*`` counters).

        Empty when none are set.
        """
        if self.timing_faults is None:
            return {}
        return {f"timing_faults.{k}": v for k, v in self.timing_faults.counters().items()}

    def extra_diagnostics(self) -> dict:
        return {"refused_requests": self.refused_requests}

    def reset_plant(self, position) -> None:
        """Motors at rest at ``position`` [rad] within the joint limits.

        The driver is disabled (ValueError if invalid, and nothing changes). The plant restarts as
        a fresh one (its noise from its seed, friction at rest, 0 V in its delay line) and so do
        the timing faults (their ticks count from this one), so that a run after a reset repeats
        whatever ran before.
        """
        position = tuple(float(v) for v in position)
        if len(position) != 2 or not all(math.isfinite(v) for v in position):
            raise ValueError(f"position must be two finite angles [rad], got {plain(position)}")
        low, high = self.safety.config.joint_min, self.safety.config.joint_max
        for joint, (v, lo, hi) in enumerate(zip(position, low, high)):
            if not lo <= v <= hi:
                raise ValueError(f"position[{joint}] = {v} rad is outside the joint limits [{lo}, "
                                 f"{hi}] rad")
        self.safety.enable(False)
        self.backend.reset(position)
        if self.timing_faults is not None:
            self.timing_faults.restart(self.tick_count)
        self.refresh()

    def _on_reset(self, request: ResetSimulation.Request, response: ResetSimulation.Response):
        try:
            self.reset_plant(request.position)
        except ValueError as exc:
            self.refused_requests += 1
            response.success, response.message = False, f"refused: {exc}"
            return response
        response.success = True
        response.message = (f"plant at rest at {plain(request.position)} rad; driver disabled: "
                            "call driver/enable")
        return response

    def _on_set_disturbance(self, request: SetDisturbance.Request,
                            response: SetDisturbance.Response):
        try:
            disturbance = disturbance_from_request(request)
            self.backend.set_disturbance(disturbance)
        except ValueError as exc:
            self.refused_requests += 1
            response.success, response.message = False, f"refused: {exc}"
            return response
        response.success = True
        response.message = ("disturbance cleared" if disturbance.is_empty
                            else f"disturbance set: {disturbance}")
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(SimulatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
