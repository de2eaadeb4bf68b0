"""The Luenberger observer (report 6.2).

The model-based current estimator with a fixed gain placed from continuous poles (rad/s), on the
delayed discrete model of each joint (rad, rad/s, V).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .joint_designs import DesignError, check_poles
from .law_common import _load2, _want_compiled
from .model import ServoModel
from .observer_base import ObserverOutput, _interleave, _ModelBased

__all__ = ["LuenbergerObserver"]


class LuenbergerObserver(_ModelBased):
    """Luenberger observer in discrete time, current-estimator form (report 6.2).

    predict  x- = Phi x + Gamma0 u[k-1-n] + Gamma1 u[k-2-n]   (applied voltages, plant delay)
    correct  x  = x- + M (y - C x-)

    Designed in discrete time from the continuous poles (default (-400, -100) rad/s, report
    6.2.1) mapped by z = exp(p ts): M = acker(Phi', (C Phi)')' so eig(Phi - M C Phi) = z.  A
    continuous gain ``gain`` (L, e.g. from the LQ-duality design) can be given instead: its
    observer poles eig(A - L C) are mapped the same way.
    ``dead_zone`` (V, 0 = off) / ``stiction_velocity`` (rad/s): model the static friction in the
    prediction (see :meth:`_ModelBased._inputs`).
    """

    name = "luenberger"

    def __init__(self, ts: float, model: ServoModel | Sequence[ServoModel] | None = None,
                 poles: Sequence[complex] | None = (-400.0, -100.0),
                 gain: Sequence[float] | None = None,
                 delay_compensation: bool = True, dead_zone: float = 0.0,
                 stiction_velocity: float = 0.2, friction_stribeck_velocity: float = 0.0,
                 compiled: bool | None = None) -> None:
        # python-control's acker, without its import (matplotlib, ~30 MB)
        from .design_numerics import acker

        super().__init__(model, ts, delay_compensation, dead_zone, stiction_velocity,
                         friction_stribeck_velocity)
        if gain is not None:
            lg = np.asarray(gain, dtype=float).ravel()
            if lg.shape != (2,) or not np.isfinite(lg).all():
                raise DesignError(f"Luenberger gain must be 2 finite numbers, got {gain!r}")
            a, _b, c, _d = self.models[0].matrices()
            cont = np.linalg.eigvals(a - lg.reshape(2, 1) @ c)
            if np.any(cont.real >= 0):
                raise DesignError(f"Luenberger gain {lg.tolist()} gives unstable observer poles "
                                  f"{cont.tolist()}")
            poles = cont
        cont_poles = check_poles(poles, 2, "Luenberger observer poles")
        self.continuous_poles = cont_poles
        z = np.exp(cont_poles * self.ts)
        ms = []
        for dm in self.discrete:
            c = np.array([[1.0, 0.0]])
            m = np.asarray(acker(dm.phi.T, (c @ dm.phi).T, z), dtype=float).reshape(2)
            ms.append(m.reshape(2, 1))
            eig = np.linalg.eigvals(dm.phi - m.reshape(2, 1) @ c @ dm.phi)
            if not np.all(np.abs(eig) < 1.0) or not np.all(np.isfinite(m)):
                raise DesignError("Luenberger observer unstable in discrete time "
                                  f"(|z| = {np.abs(eig).tolist()})")
        self.gain_discrete = np.hstack([m.ravel()[:, None] for m in ms])  # (2 states, 2 joints)
        self.m4 = _interleave(ms)  # (4, 2)
        self._m_f = tuple((float(m[0, 0]), float(m[1, 0])) for m in ms)
        if _want_compiled(compiled):
            self._attach_core()

    def update(self, measured_position: Sequence[float],
               applied_voltage: Sequence[float]) -> ObserverOutput:
        y0, y1, u0, u1 = _load2(self._in, measured_position, applied_voltage)
        return self._fixed_gain_update(y0, y1, u0, u1, self._m_f)

