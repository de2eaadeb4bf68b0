"""The filtered-derivative observer (report 6.1, 5.2 appendix).

The velocity (rad/s) of each joint from the measured angle (rad) through
wc^2 s / (s^2 + 2 zeta wc s + wc^2) (cutoff wc in rad/s), at the period ``ts`` (s).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .joint_designs import DesignError
from .law_common import _check_ts, _load2, _vec2, _want_compiled
from .observer_base import ObserverOutput, _Compiled, _interleave

__all__ = ["DerivativeObserver"]


class DerivativeObserver(_Compiled):
    """Velocity from a filtered derivative of the measured angle (report 6.1, 5.2 appendix).

    omega_hat = H(s) y with H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2): cutoff ``cutoff`` wc
    (rad/s, report 50 rad/s) and damping ``damping`` (0.9), discretised at ``ts`` by Tustin
    (default; ``method='tustin'``) or exactly for a ZOH-held input (``method='zoh'``).  The
    position estimate is the measured angle.  The applied voltage is not used.
    """

    name = "derivative"
    _core_kind = "derivative"

    def __init__(self, ts: float, cutoff: float = 50.0, damping: float = 0.9,
                 method: str = "tustin", compiled: bool | None = None) -> None:
        self.ts = _check_ts(ts)
        try:
            cutoff = float(cutoff)
            damping = float(damping)
        except (TypeError, ValueError):
            raise DesignError("derivative observer cutoff and damping must be numbers") from None
        if not (math.isfinite(cutoff) and cutoff > 0):
            raise DesignError(f"derivative observer cutoff must be > 0 rad/s, got {cutoff}")
        if not (math.isfinite(damping) and damping > 0):
            raise DesignError(f"derivative observer damping must be > 0, got {damping}")
        if method not in ("tustin", "zoh"):
            raise DesignError("derivative observer method must be 'tustin' or 'zoh', "
                              f"got {method!r}")
        if method == "tustin" and cutoff * self.ts >= 2.0:
            raise DesignError(f"derivative cutoff {cutoff} rad/s is beyond the Nyquist range at "
                              f"ts = {self.ts} s")
        from pantograph_common.model import zoh

        # numpy + scipy.linalg (not scipy.signal, ~50 MB)
        from .design_numerics import c2d_bilinear

        self.cutoff, self.damping, self.method = cutoff, damping, method
        wc = cutoff
        a = np.array([[0.0, 1.0], [-wc * wc, -2.0 * damping * wc]])
        b = np.array([[0.0], [wc * wc]])
        # H(s) = wc^2 s / (...): output = z2 with z = [filtered y, its derivative]
        c = np.array([[0.0, 1.0]])
        d = np.zeros((1, 1))
        if method == "tustin":
            ad, bd, cd, dd = c2d_bilinear(a, b, c, d, self.ts)
        else:
            (ad, bd), cd, dd = zoh(a, b, self.ts), c, d
        self._ad1, self._bd1, self._cd1, self._dd1 = ad, bd, cd, dd
        self.a4 = _interleave([ad, ad])
        self.b4 = _interleave([bd, bd])
        self.c4 = _interleave([cd, cd])  # (2, 4)
        self.d4 = _interleave([dd, dd])  # (2, 2)
        # the same as floats for the update (both joints share the filter)
        self._a_f = tuple(float(v) for v in ad.ravel())
        self._b_f = tuple(float(v) for v in bd.ravel())
        self._c_f = tuple(float(v) for v in cd.ravel())
        self._d_f = float(dd[0, 0])
        self._z = [0.0, 0.0, 0.0, 0.0]  # filter state [z1_A, z1_B, z2_A, z2_B]
        self._in = np.zeros(2)
        self._pos = np.zeros(2)
        self._vel = np.zeros(2)
        self.output = ObserverOutput(self._pos, self._vel, np.zeros(2))
        # steady state for a constant input y0: z = (I - Ad)^-1 Bd y0  (output 0: H(0) = 0)
        self._zss = np.linalg.solve(np.eye(2) - ad, bd).ravel()
        # direction to add an initial velocity v0: least-norm dz with Cd dz = v0
        self._zv = np.linalg.pinv(cd).ravel()
        if _want_compiled(compiled):
            self._attach_core()

    def _core_coefficients(self) -> tuple:
        return (self.ts, self._a_f, self._b_f, self._c_f, self._d_f)

    def _core_arrays(self) -> tuple:
        return (self._pos, self._vel, self.output.innovation)

    def _core_attached(self, core) -> None:
        core.set_state(self._z)

    def _core_detach(self) -> None:
        self._z = self._core.get_state()

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              voltage: Sequence[float] = (0.0, 0.0)) -> ObserverOutput:
        p = _vec2("position", position)
        v = _vec2("velocity", velocity)
        _vec2("voltage", voltage)
        # the filter state continues the last sample: the first update then differentiates from p
        z = np.zeros(4)
        for j in range(2):
            z[j::2] = self._zss * p[j] + self._zv * v[j]
        self._z = z.tolist()
        if self._core is not None:
            self._core.set_state(self._z)
        self._pos[:] = p
        self._vel[:] = v
        self.output.innovation[:] = 0.0
        return self.output

    def update(self, measured_position: Sequence[float],
               applied_voltage: Sequence[float]) -> ObserverOutput:
        y0, y1, _u0, _u1 = _load2(self._in, measured_position, applied_voltage)
        pos, vel = self._pos, self._vel
        p0, p1 = pos.tolist()
        w0, w1 = vel.tolist()
        ts = self.ts
        inn = self.output.innovation
        # innovation: measured minus the constant-velocity prediction from the last estimate
        inn[0] = y0 - (w0 * ts + p0)
        inn[1] = y1 - (w1 * ts + p1)
        # output v = Cd z + Dd y ; state z <- Ad z + Bd y  (per joint, 2x2 filter)
        za0, zb0, za1, zb1 = self._z  # z1_A, z1_B, z2_A, z2_B
        a00, a01, a10, a11 = self._a_f
        b0, b1 = self._b_f
        c0, c1 = self._c_f
        d = self._d_f
        vel[0] = (c0 * za0 + c1 * za1) + d * y0
        vel[1] = (c0 * zb0 + c1 * zb1) + d * y1
        self._z = [b0 * y0 + (a00 * za0 + a01 * za1), b0 * y1 + (a00 * zb0 + a01 * zb1),
                   b1 * y0 + (a10 * za0 + a11 * za1), b1 * y1 + (a10 * zb0 + a11 * zb1)]
        pos[0] = y0
        pos[1] = y1
        return self.output

