"""The P and PV joint controllers (report 5.1, 5.2): gains in V/rad and V s/rad, commands in V."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .controller_base import _Base, _floats, _gain2, _readonly
from .joint_designs import DesignError

__all__ = ["PController", "PVController"]


class PController(_Base):
    """u = Kp (r - y) (report 5.1; the report tried Kp = 3, 10, 15 V/rad)."""

    name = "p"

    def __init__(self, kp: float | Sequence[float], ts: float, model=None, **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        self.kp = _readonly(_gain2("kp", kp))
        if np.any(self.kp <= 0):
            raise DesignError(f"kp must be > 0 V/rad, got {self.kp.tolist()}")
        self._kp = _floats(self.kp)
        self._maybe_attach_core()

    def _core_law(self):
        return "p", (self._kp,)

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        kp = self._kp
        return kp[0] * e0, kp[1] * e1


class PVController(_Base):
    """u = Kp (r - y) - Kv omega (report 5.2, eq. 22); with feed-forward Kv (r_dot - omega) + u_ff.

    omega comes from the observer (the report's filtered derivative, 50 rad/s, damping 0.9); y is
    the measured angle (``uses_measurement``: the node passes the encoder angle of the tick). With
    no integral action the joint stops where the static friction holds it against Kp (r - y); a
    model-based estimate that runs ahead of a stuck joint (the report's Kalman filter, 0.7 deg
    with Coulomb friction) would stop it that much shorter.
    """

    name = "pv"
    #: the node passes the measured angle (joint_states of the same tick) as ``position``
    uses_measurement = True

    def __init__(self, kp: float | Sequence[float], kv: float | Sequence[float], ts: float,
                 model=None, **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        self.kp = _readonly(_gain2("kp", kp))
        self.kv = _readonly(_gain2("kv", kv))
        if np.any(self.kp <= 0):
            raise DesignError(f"kp must be > 0 V/rad, got {self.kp.tolist()}")
        self._kp = _floats(self.kp)
        self._kv = _floats(self.kv)
        self._maybe_attach_core()

    def _core_law(self):
        return "pv", (self._kp, self._kv)

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        kp, kv = self._kp, self._kv
        if self.feedforward:
            return kp[0] * e0 + (rv0 - v0) * kv[0], kp[1] * e1 + (rv1 - v1) * kv[1]
        return kp[0] * e0 + (-v0) * kv[0], kp[1] * e1 + (-v1) * kv[1]
