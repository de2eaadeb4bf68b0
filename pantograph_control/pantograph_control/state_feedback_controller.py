"""State feedback with integral action (report 6, 6.1-6.3): u = -Kx x - Ki xi.

Gains in V/rad, V s/rad and V/(rad s), the integrator xi in rad s, commands in V.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .controller_base import _Base, _floats, _gain2, _num, _readonly
from .joint_designs import DesignError

__all__ = ["StateFeedbackController"]


class StateFeedbackController(_Base):
    """u = -Kx x - Ki xi with xi[k+1] = xi[k] + ts (r - y) (report 6, forward Euler).

    ``reference_mode='integral'`` (default, the report's structure): the reference enters
    only through the integrator, u = -Kx1 y - Kx2 omega - Ki xi (no proportional kick on
    steps).  ``reference_mode='error'``: u = Kx1 (r - y) + Kx2 (r_dot - omega) - Ki xi, which
    with ``feedforward`` tracks a smooth reference with zero error on the nominal model.
    ``feedforward`` requires ``reference_mode='error'``.

    Anti-windup (``anti_windup``): 'conditional' (default) freezes a joint's integrator while
    its output is saturated and the error would push it further into saturation;
    'back_calculation' feeds (u_sat - u) back into the integrator with gain
    ``back_calculation_gain`` (1/s); 'none'.

    ``integrator`` (rad s, (2,)) is the state: it is read at the start of every ``compute`` and
    written back at its end, so setting it in place takes effect at the next call.

    Reference jumps (``reference_mode='error'``): a reference that moves by more than
    ``reference_jump`` (rad) from where its previous value and velocity put it (a set point
    published by hand, not a timed path) would kick the output by Kx1 times the jump and overshoot
    (25 deg: 12-27 % with the report's gains); the jump is taken into the integrator instead
    (xi += Kx1 jump / Ki), so a set-point change is answered as in ``'integral'`` mode while a
    smooth reference is still tracked with the full state error. 0 = off.
    """

    name = "state_feedback"

    def __init__(self, kx: Sequence[float] | np.ndarray, ki: float | Sequence[float], ts: float,
                 model=None, *, reference_mode: str = "integral", anti_windup: str = "conditional",
                 back_calculation_gain: float = 20.0, integrator_deadband: float = 0.0,
                 integrator_deadband_tracking: float | None = None,
                 reference_jump: float = math.radians(0.5), **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        kx_arr = np.asarray(kx, dtype=float)
        if kx_arr.shape == (2,):
            kx_arr = np.vstack([kx_arr, kx_arr])  # same gains on both joints
        if kx_arr.shape != (2, 2) or not np.isfinite(kx_arr).all():
            raise DesignError("kx must be [Kx1, Kx2] or per joint [[..], [..]] (finite), "
                              f"got {kx!r}")
        self.kx = _readonly(kx_arr)  # rows: joints; columns: [V/rad, V s/rad]
        self.ki = _readonly(_gain2("ki", ki))
        if np.any(self.ki == 0):
            raise DesignError("ki must be non-zero (use 'p' or 'pv' for no integral action)")
        if reference_mode not in ("integral", "error"):
            raise DesignError("reference_mode must be 'integral' or 'error', "
                              f"got {reference_mode!r}")
        if self.feedforward and reference_mode != "error":
            raise DesignError("feedforward needs reference_mode='error' (with 'integral' the "
                              "reference only enters through the integrator)")
        if anti_windup not in ("conditional", "back_calculation", "none"):
            raise DesignError("anti_windup must be 'conditional', 'back_calculation' or 'none', "
                              f"got {anti_windup!r}")
        self.reference_mode = reference_mode
        self.anti_windup = anti_windup
        self.back_calculation_gain = _num("back_calculation_gain", back_calculation_gain, 0.0)
        self.integrator_deadband = _num("integrator_deadband", integrator_deadband, 0.0)
        self.integrator_deadband_tracking = (self.integrator_deadband
                                             if integrator_deadband_tracking is None else
                                             _num("integrator_deadband_tracking",
                                                  integrator_deadband_tracking, 0.0))
        self.reference_jump = _num("reference_jump", reference_jump, 0.0)
        self._reference_prev: tuple[float, float, float, float] | None = None  # r_A, r_B, w_A, w_B
        self.integrator = np.zeros(2)  # xi (rad s)
        self._k1 = _readonly(self.kx[:, 0])
        self._k2 = _readonly(self.kx[:, 1])
        self._neg_ki = _readonly(-self.ki)
        self._k1f = _floats(self._k1)
        self._k2f = _floats(self._k2)
        self._kif = _floats(self.ki)
        self._xi = [0.0, 0.0]  # the integrator during one compute
        self._maybe_attach_core()

    def _core_law(self):
        aw = ("conditional", "back_calculation", "none").index(self.anti_windup)
        return "sf", (self._k1f, self._k2f, self._kif, self.reference_mode == "integral", aw,
                      self.back_calculation_gain, self.integrator_deadband, self.reference_jump,
                      self.integrator_deadband_tracking)

    def _reset_extra(self) -> None:
        self.integrator[:] = 0.0
        self._reference_prev = None

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              last_command: Sequence[float] = (0.0, 0.0)) -> None:
        super().reset(position, velocity, last_command)
        # until a reference comes, the loop holds where it is
        self._reference_prev = (float(position[0]), float(position[1]), 0.0, 0.0)
        self._core_push()

    def compute(self, ref_position: Sequence[float], ref_velocity: Sequence[float],
                ref_acceleration: Sequence[float], position: Sequence[float],
                velocity: Sequence[float], lead_velocity: Sequence[float] | None = None,
                lead_acceleration: Sequence[float] | None = None) -> np.ndarray:
        if self.reference_mode == "error" and self.reference_jump > 0.0:
            self._absorb_reference_jump(ref_position, ref_velocity)
        return super().compute(ref_position, ref_velocity, ref_acceleration, position, velocity,
                               lead_velocity, lead_acceleration)

    def _absorb_reference_jump(self, ref_position: Sequence[float],
                               ref_velocity: Sequence[float]) -> None:
        """Take a jump of the reference into the integrator (see the class docstring).

        Inputs that are not two finite numbers each change nothing here (``compute`` refuses
        them).
        """
        try:
            r0, r1 = float(ref_position[0]), float(ref_position[1])
            w0, w1 = float(ref_velocity[0]), float(ref_velocity[1])
        except (TypeError, ValueError, IndexError, KeyError):
            return
        if not (math.isfinite(r0) and math.isfinite(r1) and math.isfinite(w0)
                and math.isfinite(w1)):
            return
        prev, self._reference_prev = self._reference_prev, (r0, r1, w0, w1)
        if prev is None:
            return
        ts, thr = self.ts, self.reference_jump
        d0 = r0 - (prev[0] + ts * prev[2])
        d1 = r1 - (prev[1] + ts * prev[3])
        if abs(d0) > thr:
            self.integrator[0] += self._k1f[0] * d0 / self._kif[0]
        if abs(d1) > thr:
            self.integrator[1] += self._k1f[1] * d1 / self._kif[1]

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        k1, k2, ki = self._k1f, self._k2f, self._kif
        xi = self._xi
        xi[0], xi[1] = self.integrator.tolist()
        if self.reference_mode == "integral":
            return (-(k1[0] * y0 + k2[0] * v0) - ki[0] * xi[0],
                    -(k1[1] * y1 + k2[1] * v1) - ki[1] * xi[1])
        if self.feedforward:
            return ((k1[0] * e0 + (rv0 - v0) * k2[0]) - ki[0] * xi[0],
                    (k1[1] * e1 + (rv1 - v1) * k2[1]) - ki[1] * xi[1])
        return ((k1[0] * e0 + (-v0) * k2[0]) - ki[0] * xi[0],
                (k1[1] * e1 + (-v1) * k2[1]) - ki[1] * xi[1])

    def _bumpless(self, t0, t1, u0, u1):
        # u = rest - Ki xi: choose xi so that u equals target now (exact; no decaying offset)
        xi, ki = self._xi, self._kif
        xi[0] += (u0 - t0) / ki[0]
        xi[1] += (u1 - t1) / ki[1]
        self._off0 = self._off1 = 0.0
        return t0, t1

    def _post(self, e0, e1, us0, us1, un0, un1, s0, s1):
        db, dbt = self.integrator_deadband, self.integrator_deadband_tracking
        moving = self._moving
        # the deadband at a set point, or the one while the reference moves
        if db > 0.0 or dbt > 0.0:
            if abs(e0) < (dbt if moving[0] else db):
                e0 = 0.0
            if abs(e1) < (dbt if moving[1] else db):
                e1 = 0.0
        xi, ts = self._xi, self.ts
        aw = self.anti_windup
        if aw == "conditional":
            # integrating e changes u by -Ki e ts: skip where saturated and that pushes further out
            ki = self._kif
            if s0 and (-ki[0] * e0) * un0 > 0.0:
                e0 = 0.0
            if s1 and (-ki[1] * e1) * un1 > 0.0:
                e1 = 0.0
            x0 = xi[0] + e0 * ts
            x1 = xi[1] + e1 * ts
        elif aw == "back_calculation":
            # u_i' = -Ki e + kb (u_sat - u): xi' = e - kb (u_sat - u) / Ki
            ki, kb = self._kif, self.back_calculation_gain
            x0 = xi[0] + (e0 - ((us0 - un0) * kb) / ki[0]) * ts
            x1 = xi[1] + (e1 - ((us1 - un1) * kb) / ki[1]) * ts
        else:
            x0 = xi[0] + e0 * ts
            x1 = xi[1] + e1 * ts
        integ = self.integrator
        integ[0] = x0
        integ[1] = x1
