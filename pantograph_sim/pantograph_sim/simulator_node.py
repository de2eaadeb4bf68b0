"""``simulator``: the servo driver node with the simulated backend, plus the simulator's services.

Topics, services, parameters and safety are the driver's (pantograph_driver.driver_node); the
``sim.*`` parameters configure the plant (defaults: the report's bench). Extra services:

- ``sim/reset`` (pantograph_msgs/ResetSimulation): motors at rest at the given angles; the driver
  is disabled (0 V) and must be re-enabled.
- ``sim/set_disturbance`` (pantograph_msgs/SetDisturbance): disturbances and measurement noise of
  report 5.4.2 / 6.6; all zeros clear them. Non-finite, negative or implausible values (voltages
  beyond 100 V, angles beyond 2 pi rad, frequencies beyond 1e4 rad/s) are refused, nothing changes.

Every refused request is counted (``refused_requests`` on /diagnostics).
"""
from __future__ import annotations

import math

from pantograph_msgs.srv import ResetSimulation, SetDisturbance
from pantograph_driver.driver_node import ServoDriverNode
from pantograph_common.node_support import plain, run_node

from .disturbance import Disturbance, Sinusoid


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


class SimulatorNode(ServoDriverNode):
    """The driver with backend ``sim``; see the module docstring."""

    def __init__(self, node_name: str = "simulator", **kwargs) -> None:
        super().__init__(node_name, default_backend="sim", **kwargs)
        if not self.simulated:
            raise ValueError("the simulator node needs backend 'sim'; run the driver for hardware")
        self.refused_requests = 0
        self.create_service(ResetSimulation, "sim/reset", self._on_reset)
        self.create_service(SetDisturbance, "sim/set_disturbance", self._on_set_disturbance)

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
