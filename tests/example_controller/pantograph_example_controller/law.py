"""A proportional law on both joints, u = kp (r - theta) + voltage_offset [V].

Clamped to the loop's voltage limit: the smallest controller plugin (pantograph_control.plugins).
"""
from __future__ import annotations

from importlib import resources

import numpy as np

from pantograph_control.plugins import ControllerPlugin


class ExampleLaw:
    """The law the plugin builds; ``reset`` and ``compute`` are what the controller node calls.

    (Attributes named ``kp``, ``kv``, ``kx``, ``ki`` would be read as the per-joint gains of a
    linear law, for the node's design summary: not used here.)
    """

    name = "example_p"

    def __init__(self, kp: float, offset: float, limit: float) -> None:
        self.gain, self.offset, self.limit = kp, offset, limit
        self.saturated = np.zeros(2, dtype=bool)

    def reset(self, position, velocity, last_command) -> None:
        """Nothing to reset (no state)."""

    def compute(self, ref_position, ref_velocity, ref_acceleration, position,
                velocity) -> np.ndarray:
        u = self.gain * (np.asarray(ref_position, float) - np.asarray(position,
                                                                      float)) + self.offset
        self.saturated = np.abs(u) >= self.limit
        return np.clip(u, -self.limit, self.limit)


class ExampleP(ControllerPlugin):
    """Registered in setup.py under ``pantograph.controllers`` as ``example_p``."""

    parameters = resources.files(__package__).joinpath("parameters.yaml").read_text(
        encoding="utf-8")

    def configure(self, design, loop) -> ExampleLaw:
        # design: this plugin's parameters (prefix taken off), or a controller/configure request's
        return ExampleLaw(float(design.get("kp", 5.0)), float(design.get("voltage_offset", 0.0)),
                          loop.voltage_limit)
