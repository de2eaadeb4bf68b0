"""The stack's closed loop on a pure plant, without ROS.

Plant -> observer -> controller (DESIGN 3).

The servo driver owns the clock. At tick k (k >= 1) the plant has advanced one period under the
voltage applied at tick k-1; the encoders are read (y_k); the newest command, computed at tick
k-1, is applied from now on (and reported as the joint_states effort); the observer updates with
(y_k, applied_k) and the controller computes the command that the driver applies at tick k+1: one
tick of computation delay. :func:`run_loop` is that loop, written once; the tests, benches and
the disturbance experiment give it their plant, their law and what they record. Units: rad, V.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

import numpy as np

__all__ = ["Plant", "run_loop", "clip_to", "observer_controller_law", "SubStepped"]


class Plant(Protocol):
    """What the loop needs of a plant: hold a voltage pair over one tick, read the angles."""

    def step(self, voltage: Any) -> Any: ...

    def measure(self) -> Any: ...


def clip_to(limit: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Return an actuator that applies the newest command clipped to +/- ``limit`` [V]."""
    return lambda command, applied: np.clip(command, -limit, limit)


def run_loop(plant: Plant, law: Callable[[int, Any, np.ndarray], Any], ticks: int, *,
             actuate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
             initial: Sequence[float] = (0.0, 0.0),
             on_tick: Callable[[int, Any, np.ndarray, np.ndarray], None] | None = None,
             finish: bool = False) -> np.ndarray:
    """Run ``ticks`` ticks of the stack's loop (module docstring); returns the last command.

    ``law(k, y, applied)`` is the observer and the controller at tick k: the measurement, the
    voltage applied from tick k on, and it returns the command for tick k+1. ``actuate(command,
    applied)`` is what the driver applies of the newest command (default: the command as is; e.g.
    :func:`clip_to`, a slew limit, or a queue of late commands). ``initial`` is the command and
    the applied voltage before tick 0 [V]. ``on_tick(k, y, applied, command)`` records a tick.
    ``finish`` steps the plant over the last tick too (under the voltage applied at it).
    """
    command = np.array(initial, dtype=float)
    applied = command.copy()
    for k in range(int(ticks)):
        if k > 0:
            plant.step(applied)
        y = plant.measure()
        applied = command if actuate is None else actuate(command, applied)
        command = np.array(law(k, y, applied), dtype=float)
        if on_tick is not None:
            on_tick(k, y, applied, command)
    if finish and ticks > 0:
        plant.step(applied)
    return command


class SubStepped:
    """A plant seen at a slower loop rate.

    Each ``step`` holds the voltage over ``sub`` steps of ``plant`` (a controller at 1 / (sub dt)
    on a plant stepped at dt). ``on_substep(plant)`` is called after each plant step; ``measure``
    is ``measure(plant)`` (default ``plant.measure()``).
    """

    def __init__(self, plant: Plant, sub: int, on_substep: Callable[[Any], None] | None = None,
                 measure: Callable[[Any], Any] | None = None) -> None:
        if isinstance(sub, bool) or not isinstance(sub, (int, np.integer)) or sub < 1:
            raise ValueError(f"sub must be an integer >= 1, got {sub!r}")
        self.plant, self.sub = plant, int(sub)
        self._on_substep = on_substep
        self._measure = measure

    def step(self, voltage: Any) -> None:
        for _ in range(self.sub):
            self.plant.step(voltage)
            if self._on_substep is not None:
                self._on_substep(self.plant)

    def measure(self) -> Any:
        return self.plant.measure() if self._measure is None else self._measure(self.plant)


def observer_controller_law(observer: Any, controller: Any,
                            reference: Callable[[int], tuple[Any, Any, Any]],
                            estimates: list
                            | None = None) -> Callable[[int, Any, np.ndarray], Any]:
    """Return the law of the observer and controller nodes.

    ``observer.update(y, applied)``, then ``controller.compute(r, r', r'', position, velocity)``
    with ``reference(k)`` = (r, r', r'') (a controller with ``uses_measurement`` gets the measured
    angle as its position). The estimates are appended to ``estimates`` when given.
    """
    uses_measurement = getattr(controller, "uses_measurement", False)

    def law(k: int, y: Any, applied: np.ndarray) -> Any:
        out = observer.update(y, applied)
        if estimates is not None:
            estimates.append(out)
        rq, rv, ra = reference(k)
        return controller.compute(rq, rv, ra, y if uses_measurement else out.position,
                                  out.velocity)

    return law
