"""P and PV controller designs for one joint (report 5.1, 5.2; DESIGN section 5).

continuous time, on the delay-free model x = [theta, omega]. Gains in V/rad and V s/rad, poles in
rad/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


from . import loop_analysis as analysis
from . import design_numerics as ld
from .loop_analysis import Margins
from .model import ServoModel
from .design_checks import (DesignError, _finite, _model, _poles_json, _require_stable, _sorted)

# No python-control, scipy.signal or scipy.optimize here (the joint_designs docstring):
# importing this module and designing stay light.

__all__ = ["PDesign", "PVDesign", "design_p", "design_pv", "pv_from_gains",
           "second_order_from_spec"]


@dataclass(frozen=True)
class PDesign:
    """P control V = Kp (r - y) (report 5.1): kp in V/rad."""

    kp: float
    poles: np.ndarray
    margins: Margins
    name: str = "p"

    def as_dict(self) -> dict:
        return {"type": self.name, "kp": self.kp, "poles": _poles_json(self.poles),
                "margins": self.margins.as_dict()}


@dataclass(frozen=True)
class PVDesign:
    """PV control V = Kp (r - y) - Kv s y (report 5.2, eq. 22-24).

    kp V/rad, kv V s/rad; zeta, wn (rad/s) of the target second-order closed loop (eq. 19);
    poles of eq. 24; margins of eq. 23 (ideal derivative, no delay, as the report);
    margins_filtered: with the filtered derivative and the delay's 1st-order Pade form.
    """

    kp: float
    kv: float
    zeta: float
    wn: float
    poles: np.ndarray
    margins: Margins
    margins_filtered: Margins | None = None
    peak_time: float | None = None
    overshoot: float | None = None
    name: str = "pv"

    def as_dict(self) -> dict:
        return {"type": self.name, "kp": self.kp, "kv": self.kv, "zeta": self.zeta, "wn": self.wn,
                "peak_time": self.peak_time, "overshoot_percent": self.overshoot,
                "poles": _poles_json(self.poles), "margins": self.margins.as_dict(),
                "margins_filtered_delayed": None if self.margins_filtered is None
                else self.margins_filtered.as_dict()}


def second_order_from_spec(peak_time: float, overshoot_percent: float) -> tuple[float, float]:
    """Return (zeta, wn) from the overshoot PO and the peak time t_p (eq. 20).

    PO = 100 exp(-pi zeta / sqrt(1 - zeta^2)), t_p = pi / (wn sqrt(1 - zeta^2)).
    """
    tp = _finite("peak_time t_p", peak_time)
    po = _finite("overshoot PO", overshoot_percent)
    if tp <= 0:
        raise DesignError(f"peak_time t_p must be > 0 s, got {tp}")
    if not 0 < po < 100:
        raise DesignError(f"overshoot PO must be in (0, 100) percent, got {po}")
    ln = math.log(po / 100.0)
    zeta = -ln / math.sqrt(math.pi ** 2 + ln ** 2)
    wn = math.pi / (tp * math.sqrt(1.0 - zeta ** 2))
    return zeta, wn


def design_p(kp: float, model: ServoModel | None = None) -> PDesign:
    """P controller (report 5.1; the report tried Kp = 3, 10, 15 V/rad)."""
    m = _model(model)
    kp = _finite("kp", kp)
    if kp <= 0:
        raise DesignError(f"kp must be > 0 V/rad, got {kp}")
    num, den = analysis.p_loop_polynomials(m, kp)
    poles = ld.roots_sorted(np.polyadd(den, num))  # feedback(L, 1): tau s^2 + s + K Kp
    _require_stable(poles, "P design")
    return PDesign(kp=kp, poles=poles, margins=analysis.margins_of(num, den))


def pv_from_gains(kp: float, kv: float, model: ServoModel | None = None, *,
                  filter_cutoff: float = 50.0, filter_damping: float = 0.9,
                  zeta: float | None = None, wn: float | None = None,
                  peak_time: float | None = None, overshoot: float | None = None) -> PVDesign:
    """Return a PV design from given gains (checked for closed-loop stability, eq. 24)."""
    m = _model(model)
    kp = _finite("kp", kp)
    kv = _finite("kv", kv)
    if kp <= 0:
        raise DesignError(f"kp must be > 0 V/rad, got {kp}")
    loop = analysis.pv_loop_polynomials(m, kp, kv)
    # eq. 24: tau s^2 + (1 + K Kv) s + K Kp
    poles = _sorted(np.roots([m.time_constant, 1.0 + m.gain * kv, m.gain * kp]))
    _require_stable(poles, "PV design")
    if zeta is None:
        wn = math.sqrt(m.gain * kp / m.time_constant)
        zeta = (1.0 + m.gain * kv) / (2.0 * m.time_constant * wn)
    try:
        lf = analysis.pv_loop_polynomials(m, kp, kv, filter_cutoff=filter_cutoff,
                                          filter_damping=filter_damping,
                                          pade_order=1 if m.delay > 0 else None)
        mf = analysis.margins_of(*lf)
    except ValueError as exc:
        raise DesignError(f"PV design: bad derivative filter: {exc}") from None
    return PVDesign(kp=kp, kv=kv, zeta=float(zeta), wn=float(wn), poles=poles,
                    margins=analysis.margins_of(*loop), margins_filtered=mf,
                    peak_time=peak_time, overshoot=overshoot)


def design_pv(peak_time: float = 0.3, overshoot_percent: float = 0.2,
              model: ServoModel | None = None, *, filter_cutoff: float = 50.0,
              filter_damping: float = 0.9) -> PVDesign:
    """PV gains from (t_p, PO) (report 5.2): match eq. 24 to eq. 19.

    K Kp / tau = wn^2 and (1 + K Kv) / tau = 2 zeta wn, so Kp = wn^2 tau / K,
    Kv = (2 zeta wn tau - 1) / K.  t_p = 0.3 s, PO = 0.2 % give zeta 0.8924, wn 23.21 rad/s,
    Kp 15.459 V/rad, Kv 0.5352 V s/rad, poles -20.72 +/- 10.47j, PM 73.27 deg (report: 15.5,
    0.535, -20.7 +/- 10.5j, 73.2 deg).
    """
    m = _model(model)
    zeta, wn = second_order_from_spec(peak_time, overshoot_percent)
    kp = wn ** 2 * m.time_constant / m.gain
    kv = (2.0 * zeta * wn * m.time_constant - 1.0) / m.gain
    return pv_from_gains(kp, kv, m, filter_cutoff=filter_cutoff, filter_damping=filter_damping,
                         zeta=zeta, wn=wn, peak_time=float(peak_time),
                         overshoot=float(overshoot_percent))


