"""Frequency-domain analysis of the servo model and of closed loops (report 4.5, 5.2, 5.4.2, 6).

Everything here wraps python-control (``stability_margins``, ``feedback``, ``poles``); the
conventions are: an open loop ``L`` is the loop gain for *negative* unit feedback, gain margins
are absolute (not dB) as the report prints them, phase margins in degrees, frequencies in rad/s.

The run-time design path (controller node start-up and ``configure``) must not import
python-control (it loads matplotlib), so the loops it checks also exist as numpy polynomials
(``*_loop_polynomials``) with :func:`margins_of` (the polynomial margin method of python-control,
ported in :mod:`.design_numerics`); test_design_numerics.py checks them against the python-control
loops and ``stability_margins`` here, which stay the reference.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable, Sequence

import numpy as np

if TYPE_CHECKING:  # python-control is imported where it is used (it loads matplotlib)
    import control as ct

from . import design_numerics as ld
from .model import ServoModel

__all__ = [
    "TEST_VECTOR", "Margins", "SweepResult", "ModelAnalysis", "margins", "closed_loop_poles",
    "sensitivity_functions", "gain_at", "sensitivity_sweep", "analyse_model", "pv_open_loop",
    "derivative_filter_tf", "state_feedback_open_loop", "discrete_closed_loop_poles", "margins_of",
    "p_loop_polynomials", "pv_loop_polynomials", "state_feedback_loop_polynomials",
]

#: Parameter factors of the sensitivity analysis (report 4.5.4).
TEST_VECTOR: tuple[float, ...] = (0.95, 0.9, 0.8, 0.75, 1.1, 1.2, 1.25)


@dataclass(frozen=True)
class Margins:
    """Stability margins of an open loop L (negative feedback).

    gain_margin: absolute (inf when the phase never crosses -180 deg);
    phase_margin: deg; w_gain_margin: phase-crossover frequency (rad/s, nan if none);
    w_phase_margin: gain-crossover ("cutoff") frequency (rad/s, nan if none).
    """

    gain_margin: float
    phase_margin: float
    w_gain_margin: float
    w_phase_margin: float

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if self.gain_margin > 0 else -math.inf

    def as_dict(self) -> dict:
        def f(x: float):
            return None if not math.isfinite(x) else float(x)
        return {"gain_margin": f(self.gain_margin), "gain_margin_db": f(self.gain_margin_db),
                "phase_margin_deg": f(self.phase_margin), "w_gain_margin": f(self.w_gain_margin),
                "w_phase_margin": f(self.w_phase_margin)}


def margins(loop: ct.LTI) -> Margins:
    """Return the gain and phase margins of the SISO open loop ``loop``.

    They are python-control's ``stability_margins``.

    python-control's stability_margins returns inf / nan when a crossover does not exist; those
    are kept.  Only the crossovers are reported (not the stability/Nyquist margin).
    """
    import control as ct  # lazy (see the imports)
    gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(loop)
    return Margins(float(gm), float(pm), float(wpc), float(wgc))


def margins_of(num: Sequence[float], den: Sequence[float]) -> Margins:
    """Return the :class:`Margins` of the loop num(s)/den(s) without python-control.

    num and den are numpy polynomials, highest power first; :func:`design_numerics.margins`, equal
    to :func:`margins` of the same loop.
    """
    num, den = ld.strip_common_origin(num, den)
    return Margins(*ld.margins(num, den))


def closed_loop_poles(loop: ct.LTI) -> np.ndarray:
    """Poles of feedback(L, 1), sorted by real part then imaginary part."""
    import control as ct  # lazy (see the imports)
    p = np.asarray(ct.poles(ct.feedback(loop, 1)), dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


def sensitivity_functions(loop: ct.LTI) -> tuple[ct.LTI, ct.LTI]:
    """(S, T) = (1/(1+L), L/(1+L)) (report 5.4.2: disturbance and noise transfer functions)."""
    import control as ct  # lazy (see the imports)
    s = ct.feedback(1, loop)
    t = ct.feedback(loop, 1)
    return ct.minreal(s, verbose=False), ct.minreal(t, verbose=False)


def gain_at(sys: ct.LTI, w: float | Sequence[float]) -> np.ndarray | float:
    """|sys(j w)| at frequencies ``w`` (rad/s) (for discrete systems at e^{j w Ts})."""
    w_arr = np.atleast_1d(np.asarray(w, dtype=float))
    mag = np.abs(np.asarray(sys(1j * w_arr if sys.isctime()
                                else np.exp(1j * w_arr * sys.dt))).ravel())
    return float(mag[0]) if np.ndim(w) == 0 else mag


# ----------------------------------------------------------------------------- loops
def derivative_filter_tf(cutoff: float = 50.0, damping: float = 0.9) -> ct.TransferFunction:
    """Return the filtered derivative H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2).

    Report 5.2 appendix, 6.1.

    ``cutoff`` wc in rad/s (the report says 50 rad/s in 5.4.2 and "50 Hz" in its appendix;
    DESIGN 6 errata: a parameter).
    """
    import control as ct  # lazy (see the imports)
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ValueError(f"derivative filter cutoff must be > 0 rad/s, got {cutoff}")
    if not (math.isfinite(damping) and damping > 0):
        raise ValueError(f"derivative filter damping must be > 0, got {damping}")
    return ct.tf([cutoff ** 2, 0.0], [1.0, 2.0 * damping * cutoff, cutoff ** 2])


def pv_open_loop(model: ServoModel, kp: float, kv: float, *, filter_cutoff: float | None = None,
                 filter_damping: float = 0.9, pade_order: int | None = None) -> ct.LTI:
    """Open loop of the PV controller V = Kp (r - y) - Kv s y, broken at the error (report eq. 23).

    L(s) = Kp P / (1 + Kv D(s) P) where D(s) = s (ideal) or the filtered derivative, P the plant
    (delay-free, or with its delay as a Pade approximation of ``pade_order``).  For Kp > 0 its
    crossovers coincide with those of the loop broken at the plant input.
    """
    import control as ct  # lazy (see the imports)
    p = model.pade_tf(pade_order) if pade_order else model.tf()
    d = (ct.tf([1.0, 0.0], [1.0]) if filter_cutoff is None
         else derivative_filter_tf(filter_cutoff, filter_damping))
    loop = kp * ct.feedback(p, kv * d)
    return ct.minreal(loop, verbose=False)


def state_feedback_open_loop(model: ServoModel, kx: Sequence[float], ki: float, *,
                             observer_gain: Sequence[float] | None = None,
                             derivative_cutoff: float | None = None,
                             derivative_damping: float = 0.9,
                             pade_order: int | None = None) -> ct.LTI:
    """Loop gain at the plant input of u = -Kx x_hat - Ki xi, xi' = r - y (report 6).

    The state estimate is the true state (default), a Luenberger/Kalman observer with gain
    ``observer_gain`` (x_hat' = A x_hat + B u + L (y - C x_hat)), or [y, H(s) y] with the filtered
    derivative of cutoff ``derivative_cutoff``.  Returned with the negative-feedback convention.
    """
    import control as ct  # lazy (see the imports)
    kx = np.asarray(kx, dtype=float).reshape(2)
    a, b, c, _ = model.matrices()
    plant = model.pade_tf(pade_order) if pade_order else model.tf()
    integ = ct.tf([1.0], [1.0, 0.0])
    if observer_gain is None and derivative_cutoff is None:
        # full state: the loop cut at u sees the map u -> Kx x + Ki xi with xi = -y/s
        ss = model.state_space()
        kss = ct.ss(ss.A, ss.B, kx.reshape(1, 2), 0.0)
        if pade_order:
            kss = kss * model.pade(pade_order)
        loop = kss + (-ki) * integ * plant
        return ct.minreal(ct.tf(loop), verbose=False)
    if derivative_cutoff is not None:
        h = derivative_filter_tf(derivative_cutoff, derivative_damping)
        comp = kx[0] + kx[1] * h + (-ki) * integ
        return ct.minreal(comp * plant, verbose=False)
    lgain = np.asarray(observer_gain, dtype=float).reshape(2, 1)
    # compensator y -> -u with the estimator state and the integrator (r = 0)
    ac = np.zeros((3, 3))
    ac[:2, :2] = a - b @ kx.reshape(1, 2) - lgain @ c
    ac[:2, 2:3] = -b * ki
    bc = np.vstack([lgain, [[-1.0]]])
    cc = np.hstack([kx.reshape(1, 2), [[ki]]])  # -u = Kx x_hat + Ki xi
    comp = ct.ss(ac, bc, cc, 0.0)
    return ct.minreal(ct.tf(comp) * plant, verbose=False)


# ---------------------------------------------------------------------------- loops as polynomials
# The same loops as above as (num, den) numpy polynomials, for the run-time design path (no
# python-control; module docstring).  Delay-free unless ``pade_order`` is 1 (the only order the
# designs use).
def _plant_polynomials(model: ServoModel, pade_order: int | None) -> tuple[np.ndarray, np.ndarray]:
    num, den = np.array([model.gain]), np.array([model.time_constant, 1.0, 0.0])
    if pade_order:
        if pade_order != 1:
            raise ValueError(f"the polynomial loops take pade_order 1 or None, got {pade_order!r}")
        pn, pd = ld.pade1(model.delay)
        num, den = np.polymul(num, pn), np.polymul(den, pd)
    return num, den


def p_loop_polynomials(model: ServoModel, kp: float) -> tuple[np.ndarray, np.ndarray]:
    """L(s) = Kp K / (s (tau s + 1)) (report 5.1), delay-free."""
    num, den = _plant_polynomials(model, None)
    return float(kp) * num, den


def pv_loop_polynomials(model: ServoModel, kp: float, kv: float, *,
                        filter_cutoff: float | None = None,
                        filter_damping: float = 0.9,
                        pade_order: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`pv_open_loop` as polynomials.

    Kp P / (1 + Kv D P), D = s or the filtered derivative.
    """
    pn, pd = _plant_polynomials(model, pade_order)
    if filter_cutoff is None:
        dn, dd = np.array([1.0, 0.0]), np.array([1.0])
    else:
        if not (math.isfinite(filter_cutoff) and filter_cutoff > 0):
            raise ValueError(f"derivative filter cutoff must be > 0 rad/s, got {filter_cutoff}")
        if not (math.isfinite(filter_damping) and filter_damping > 0):
            raise ValueError(f"derivative filter damping must be > 0, got {filter_damping}")
        wc = float(filter_cutoff)
        dn, dd = np.array([wc ** 2, 0.0]), np.array([1.0, 2.0 * filter_damping * wc, wc ** 2])
    num, den = ld.feedback_tf(pn, pd, float(kv) * dn, dd)
    return ld.strip_common_origin(float(kp) * num, den)


def state_feedback_loop_polynomials(model: ServoModel, kx: Sequence[float],
                                    ki: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`state_feedback_open_loop` with the full state, as polynomials (report 6).

    Kx (sI - A)^-1 B - Ki K / s^2 / (tau s + 1) = K (Kx2 s^2 + Kx1 s - Ki) / (s^2 (tau s + 1)).
    """
    k1, k2 = (float(v) for v in np.asarray(kx, dtype=float).reshape(2))
    num = model.gain * np.array([k2, k1, -float(ki)])
    den = np.array([model.time_constant, 1.0, 0.0, 0.0])
    return ld.strip_common_origin(num, den)


# ----------------------------------------------------------------------------- model analysis
@dataclass(frozen=True)
class SweepResult:
    """Worst case of the parameter sweep of report 4.5.4.

    min_phase_margin (deg) and min_gain_margin (absolute) over every combination of the
    factors on (K, tau, d); ``*_factors`` the (K, tau, d) factors where each minimum occurs.
    """

    min_phase_margin: float
    min_gain_margin: float
    phase_margin_factors: tuple[float, float, float]
    gain_margin_factors: tuple[float, float, float]
    n_cases: int


def sensitivity_sweep(model: ServoModel, factors: Iterable[float] = TEST_VECTOR,
                      pade_order: int = 1) -> SweepResult:
    """Report 4.5.4: every combination (7^3 = 343) of the factors on K, tau and d.

    For each, the open loop L = G_pade (unit feedback) is analysed and the smallest phase and
    gain margins kept; with the identified model this gives PM 82.68 deg, GM 44.08 (report:
    82.67, 44.08), both at the corner (1.25, 1.25, 1.25).
    """
    fac = [float(f) for f in factors]
    if not fac or any(not math.isfinite(f) or f <= 0 for f in fac):
        raise ValueError(f"sweep factors must be finite and > 0, got {fac}")
    best_pm, best_gm = math.inf, math.inf
    pm_at = gm_at = (1.0, 1.0, 1.0)
    n = 0
    for fk, ft, fd in itertools.product(fac, repeat=3):
        m = margins(model.scaled(fk, ft, fd).pade_tf(pade_order))
        n += 1
        if m.phase_margin < best_pm:
            best_pm, pm_at = m.phase_margin, (fk, ft, fd)
        if m.gain_margin < best_gm:
            best_gm, gm_at = m.gain_margin, (fk, ft, fd)
    return SweepResult(best_pm, best_gm, pm_at, gm_at, n)


@dataclass(frozen=True)
class ModelAnalysis:
    """Report 4.5: poles and margins of G without delay and with its 1st-order Pade form."""

    pole: float
    margins: Margins
    pade_margins: Margins
    pade_num: tuple[float, ...]
    pade_den: tuple[float, ...]
    sweep: SweepResult | None = field(default=None)


def analyse_model(model: ServoModel, sweep: bool = True, pade_order: int = 1) -> ModelAnalysis:
    """Report 4.5.1-4.5.4 for ``model`` (unit feedback of the open-loop plant)."""
    gp = model.pade_tf(pade_order)
    return ModelAnalysis(
        pole=model.pole,
        margins=margins(model.tf()),
        pade_margins=margins(gp),
        pade_num=tuple(float(v) for v in np.asarray(gp.num[0][0])),
        pade_den=tuple(float(v) for v in np.asarray(gp.den[0][0])),
        sweep=sensitivity_sweep(model, pade_order=pade_order) if sweep else None,
    )


def discrete_closed_loop_poles(model: ServoModel, ts: float, kx: Sequence[float], ki: float = 0.0,
                               computation_delay: bool = True,
                               plant_delay: bool = True) -> np.ndarray:
    """Poles (z-plane) of u[k] = -Kx x[k] - Ki xi[k], xi[k+1] = xi[k] + ts (r - y[k]).

    The plant is ``model.discrete_ss`` (ZOH at ``ts``, one sample of computation delay and the
    plant delay as delay states), the state x[k] is taken as measured exactly: this checks that
    a continuous design survives sampling and the loop delays.  With ki = 0 the integrator
    state is dropped (P / PV).
    """
    kx = np.asarray(kx, dtype=float).reshape(2)
    # (no python-control)
    a, b, _c, _d = model.discrete_matrices(ts, computation_delay, plant_delay)
    n = a.shape[0]
    kfull = np.zeros((1, n))
    kfull[0, :2] = kx
    if ki == 0.0:
        acl = a - b @ kfull
    else:
        acl = np.zeros((n + 1, n + 1))
        acl[:n, :n] = a - b @ kfull
        acl[:n, n:] = -b * ki
        acl[n, 0] = -ts
        acl[n, n] = 1.0
    return np.linalg.eigvals(acl)


# ---------------------------------------------------------------------------- delay margin (numpy)
@dataclass(frozen=True)
class DelayMargin:
    """How much more loop delay a design takes before it is unstable.

    Report 4.5's margins with the loop's own delay d + one sample, evaluated with the exact
    e^{-j w D}.

    phase_margin: deg at the gain crossover ``crossover`` (rad/s) of the loop with the delay;
    delay_margin: the extra delay [s] that uses that phase margin up, min over crossovers of
    PM / w_c (0 when the loop is already unstable, inf without a crossover).
    """

    phase_margin: float
    crossover: float
    delay_margin: float


#: Frequency grid of :func:`delay_margin` [rad/s] (log-spaced; crossovers are refined on it).
_MARGIN_GRID = np.logspace(-1.0, 4.0, 4000)


def delay_margin(compensator: Callable[[np.ndarray], np.ndarray], model: ServoModel,
                 loop_delay: float) -> DelayMargin:
    """Return the :class:`DelayMargin` of the loop L(jw) = C(jw) G(jw) e^{-j w loop_delay}.

    G = K / (s (tau s + 1)) without its delay, C the compensator's frequency response
    (``compensator(w)`` -> complex array, negative-feedback convention), ``loop_delay`` [s] (plant
    delay + computation delay).

    Numpy only (the controller node calls it; no python-control). Crossovers are found on a
    log grid (0.1-10^4 rad/s) and refined linearly in log w.
    """
    w = _MARGIN_GRID
    s = 1j * w
    loop = (compensator(w) * model.gain / (s * (model.time_constant * s + 1.0))
            * np.exp(-s * loop_delay))
    with np.errstate(divide="ignore"):  # a zero compensator: no crossover
        mag = np.log(np.abs(loop))
    cross = np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))
    if cross.size == 0:
        return DelayMargin(math.inf, math.nan, math.inf)
    best = DelayMargin(math.inf, math.nan, math.inf)
    phase = np.unwrap(np.angle(loop))
    for i in cross:
        f = mag[i] / (mag[i] - mag[i + 1])
        wc = float(np.exp(np.log(w[i]) + f * (np.log(w[i + 1]) - np.log(w[i]))))
        ph = float(phase[i] + f * (phase[i + 1] - phase[i]))
        pm = math.degrees(math.remainder(ph + math.pi, 2.0 * math.pi))
        dm = max(math.radians(pm), 0.0) / wc
        if dm < best.delay_margin:
            best = DelayMargin(pm, wc, dm)
    return best


def filtered_derivative_response(w: np.ndarray, cutoff: float, damping: float = 0.9) -> np.ndarray:
    """H(jw) of the filtered derivative wc^2 s / (s^2 + 2 zeta wc s + wc^2) (report 5.2, 5.4.2)."""
    s = 1j * np.asarray(w, float)
    return cutoff ** 2 * s / (s * s + 2.0 * damping * cutoff * s + cutoff ** 2)


def observer_compensator_response(w: np.ndarray, model: ServoModel, kx: Sequence[float],
                                  ki: float | None,
                                  observer_gain: Sequence[float]) -> np.ndarray:
    """Return the frequency response Y -> -u of a state feedback on an observer's estimate.

    u = -Kx x_hat (- Ki xi, xi' = -y) with x_hat' = A x_hat + B u + L (y - C x_hat) (as
    :func:`state_feedback_open_loop`; ``ki`` None: no integrator, the PV law on the estimate).
    """
    a, b, c, _ = model.matrices()
    kx = np.asarray(kx, float).reshape(1, 2)
    lg = np.asarray(observer_gain, float).reshape(2, 1)
    if ki is None:
        ac, bc, cc = a - b @ kx - lg @ c, lg, kx
    else:
        ac = np.zeros((3, 3))
        ac[:2, :2] = a - b @ kx - lg @ c
        ac[:2, 2:3] = -b * ki
        bc = np.vstack([lg, [[-1.0]]])
        cc = np.hstack([kx, [[ki]]])
    w = np.asarray(w, float)
    pencil = 1j * w[:, None, None] * np.eye(ac.shape[0]) - ac
    return (cc @ np.linalg.solve(pencil, np.broadcast_to(bc, (len(w),) + bc.shape)))[:, 0, 0]
