"""Light linear-design numerics: numpy + scipy.linalg only (no python-control, no scipy.signal).

Why this module exists (memory: each node alone stays small): the controller node designs its
controller at start-up and on every run-time ``configure`` / parameter change.  python-control
imports matplotlib and scipy.signal, and scipy.optimize is large too; ``scipy.linalg`` (Riccati
solvers, ``expm``) is already loaded by every node.  So the run-time design path
(:mod:`pantograph_control.joint_designs`) uses the functions here, and python-control stays the
reference for analysis and offline use (:mod:`pantograph_control.loop_analysis`, ``design_cli``,
the main job) and in the tests (``test_design_numerics.py`` checks every function here against it,
gains to 1e-9 relative).

What is library numerics and what is hand-written (and why):

* :func:`lqr` / :func:`lqe`: ``scipy.linalg.solve_continuous_are``, exactly what python-control's
  ``lqr`` / ``lqe`` call when slycot is not installed (it is not here);
* the ZOH discretisation is ``pantograph_common.model.zoh`` (the plant model's, written once);
* :func:`acker`: hand-written port of python-control's ``place_acker`` (Ackermann's formula,
  K = e_n' C^-1 phi(A)); no light library has it;
* :func:`place`: hand-written port of the single-input branch of ``scipy.signal.place_poles``
  (the eigenvector method python-control's ``place`` wraps; with one input nothing is iterated);
* :func:`margins`: hand-written port of python-control's polynomial ``stability_margins`` for a
  continuous SISO rational loop (crossings as real roots of polynomials in w, exact, no grid);
* :func:`brentq`: hand-written port of scipy's ``brentq`` (Brent 1973, as in scipy's
  ``Zeros/brentq.c``): the only thing the design needs from scipy.optimize.

Polynomials are numpy ``poly1d``-style coefficient arrays, highest power first.  Units as in the
callers (rad/s for frequencies, degrees for phase margins, absolute gain margins).
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import scipy.linalg

from pantograph_common.model import state_matrices as _square

__all__ = [
    "ctrb",
    "acker",
    "place",
    "lqr",
    "lqe",
    "margins",
    "feedback_tf",
    "strip_common_origin",
    "pade1",
    "brentq",
]


# ----------------------------------------------------------------------------- pole placement
def ctrb(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the controllability matrix [B, AB, ..., A^{n-1} B] (python-control ``ctrb``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    n, m = b.shape
    out = np.zeros((n, n * m))
    out[:, :m] = b
    for k in range(1, n):
        out[:, k * m:(k + 1) * m] = a @ out[:, (k - 1) * m:k * m]
    return out


def acker(a, b, poles) -> np.ndarray:
    """Gain K (1 x n) with eig(A - B K) = poles, by Ackermann's formula (single input).

    Port of python-control's ``place_acker`` (same steps, same error): ValueError
    "System not reachable; pole placement invalid" when the controllability matrix is rank
    deficient.  Hand-written because python-control loads matplotlib (module docstring).
    """
    a, b = _square(a, b)
    if b.shape[1] != 1:
        raise ValueError(f"acker needs a single input (B with one column), got shape {b.shape}")
    c = ctrb(a, b)
    if np.linalg.matrix_rank(c) != a.shape[0]:
        raise ValueError("System not reachable; pole placement invalid")
    p = np.real(np.poly(np.atleast_1d(np.asarray(poles))))
    n = np.size(p)
    pmat = p[n - 1] * np.linalg.matrix_power(a, 0)
    for i in np.arange(1, n):
        pmat = pmat + p[n - i - 1] * np.linalg.matrix_power(a, i)
    k = np.linalg.solve(c, pmat)
    return k[-1, :].reshape(1, -1)


def _order_complex_poles(poles: np.ndarray) -> np.ndarray:
    """Real poles sorted, then complex pairs (p, conj p) with Im p < 0 (scipy ``place_poles``)."""
    ordered = np.sort(poles[np.isreal(poles)])
    im = []
    for p in np.sort(poles[np.imag(poles) < 0]):
        if np.conj(p) in poles:
            im.extend((p, np.conj(p)))
    ordered = np.hstack((ordered, im))
    if poles.shape[0] != len(ordered):
        raise ValueError("Complex poles must come with their conjugates")
    return ordered


def place(a, b, poles) -> np.ndarray:
    """Gain K (1 x n) with eig(A - B K) = poles (single input), the eigenvector method.

    Port of the rank(B) = 1 branch of ``scipy.signal.place_poles`` (method 'YT', which python-
    control's ``place`` calls; with one input the Tits-Yang iteration has nothing to optimise),
    with its checks: conjugate pairs, n poles, no pole repeated more than rank(B) = 1 times, and
    "The poles you've chosen can't be placed" when the eigenvector matrix is singular (an
    uncontrollable pair).  Hand-written to avoid importing scipy.signal (module docstring).
    """
    a, b = _square(a, b)
    if b.shape[1] != 1:
        raise ValueError(f"place needs a single input (B with one column), got shape {b.shape}")
    poles = np.asarray(poles)
    if poles.ndim > 1:
        raise ValueError("Poles must be a 1D array like.")
    poles = _order_complex_poles(poles)
    n = a.shape[0]
    if len(poles) != n:
        raise ValueError(f"number of poles is {len(poles)} but you should provide {n}")
    rank_b = np.linalg.matrix_rank(b)
    for p in poles:
        if sum(p == poles) > rank_b:
            raise ValueError("at least one of the requested pole is repeated more than "
                             "rank(B) times")
    if rank_b != 1:
        raise ValueError("B is zero: nothing to place with")
    u, z = scipy.linalg.qr(b, mode="full")
    u0, u1, z = u[:, :1], u[:, 1:], z[:1, :]
    columns = []
    skip_conjugate = False
    for j in range(n):
        if skip_conjugate:
            skip_conjugate = False
            continue
        pole_space_j = (u1.T @ (a - poles[j] * np.eye(n))).T
        q, _ = scipy.linalg.qr(pole_space_j, mode="full")
        ker = q[:, pole_space_j.shape[1]:]
        t = np.sum(ker, axis=1)[:, np.newaxis]
        t = t / np.linalg.norm(t)
        if not np.isreal(poles[j]):
            columns.append(np.real(t))
            columns.append(np.imag(t))
            skip_conjugate = True
        else:
            columns.append(t)
    x = np.hstack(columns).astype(complex)
    idx = 0
    while idx < n - 1:
        if not np.isreal(poles[idx]):
            rel = x[:, idx].copy()
            img = x[:, idx + 1].copy()
            x[:, idx] = rel - 1j * img
            x[:, idx + 1] = rel + 1j * img
            idx += 1
        idx += 1
    try:
        m = np.linalg.solve(x.T, np.diag(poles) @ x.T).T
        gain = np.linalg.solve(z, u0.T @ (m - a))
    except np.linalg.LinAlgError as exc:
        raise ValueError("The poles you've chosen can't be placed. Check the controllability "
                         "matrix and try another set of poles") from exc
    return np.real(-gain).reshape(1, -1)


# ----------------------------------------------------------------------------- Riccati designs
def lqr(a, b, q, r) -> np.ndarray:
    """LQ gain K = R^-1 B' P, P from the CARE A'P + PA - PB R^-1 B'P + Q = 0 (scipy.linalg).

    The same numerics as python-control's ``lqr`` without slycot.  Raises ValueError /
    LinAlgError (from scipy) when no stabilising solution exists.
    """
    a, b = _square(a, b)
    qm = np.atleast_2d(np.asarray(q, dtype=float))
    rm = np.atleast_2d(np.asarray(r, dtype=float))
    p = scipy.linalg.solve_continuous_are(a, b, qm, rm)
    return np.linalg.solve(rm, b.T @ p)


def lqe(a, g, c, qn, rn) -> np.ndarray:
    """Kalman-Bucy gain L = P C' R^-1, P from the CARE of the dual (A', C', G Qn G', Rn).

    The same numerics as python-control's ``lqe`` without slycot; returns L (n x p).
    """
    a = np.asarray(a, dtype=float)
    g = np.asarray(g, dtype=float)
    c = np.atleast_2d(np.asarray(c, dtype=float))
    qm = np.atleast_2d(np.asarray(qn, dtype=float))
    rm = np.atleast_2d(np.asarray(rn, dtype=float))
    p = scipy.linalg.solve_continuous_are(a.T, c.T, g @ qm @ g.T, rm)
    return np.linalg.solve(rm, c @ p).T


def c2d_bilinear(a, b, c, d, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return (Ad, Bd, Cd, Dd) of the state-space system (A, B, C, D) by the bilinear transform.

    The Tustin transform at ``ts`` (s): with M = I - A ts / 2, Ad = M^-1 (I + A ts / 2), Bd = M^-1
    B ts, Cd = C M^-1, Dd = D + C Bd / 2 -- scipy.signal's ``cont2discrete(method='bilinear')``
    (generalised bilinear, alpha = 1/2), written out so the observer nodes need not import
    scipy.signal.
    """
    a, b = _square(a, b)
    c = np.atleast_2d(np.asarray(c, dtype=float))
    d = np.atleast_2d(np.asarray(d, dtype=float))
    if not (math.isfinite(ts) and ts > 0):
        raise ValueError(f"ts must be > 0 s, got {ts}")
    n = a.shape[0]
    ima = np.eye(n) - 0.5 * ts * a
    ad = np.linalg.solve(ima, np.eye(n) + 0.5 * ts * a)
    bd = np.linalg.solve(ima, ts * b)
    cd = np.linalg.solve(ima.T, c.T).T
    dd = d + 0.5 * (c @ bd)
    return ad, bd, cd, dd


# ----------------------------------------------------------------------------- transfer functions
def _poly(p) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    nz = np.flatnonzero(p)
    return p[nz[0]:] if nz.size else np.zeros(1)


def feedback_tf(n1, d1, n2=(1.0,), d2=(1.0,)) -> tuple[np.ndarray, np.ndarray]:
    """Return n1/d1 with n2/d2 in negative feedback: n1 d2 / (d1 d2 + n1 n2).

    As python-control's ``feedback``.
    """
    return (np.polymul(n1, d2), np.polyadd(np.polymul(d1, d2), np.polymul(n1, n2)))


def strip_common_origin(num, den) -> tuple[np.ndarray, np.ndarray]:
    """Cancel the factors s common to num and den (trailing zero coefficients of both).

    The only cancellation the margins need: a common factor with roots off the imaginary axis
    scales |L(jw)| and Im L(jw) by a positive |f(jw)|^2 and adds no crossing, but one at s = 0
    (a PV loop closed around an integrating plant) would add a spurious crossing at w = 0.
    (python-control does this, and more, with ``minreal``.)
    """
    num, den = _poly(num), _poly(den)
    while num.size > 1 and den.size > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    return num, den


def pade1(delay: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order Pade form of e^{-d s}: (1 - d s/2) / (1 + d s/2), as [num], [den]."""
    if delay == 0.0:
        return np.array([1.0]), np.array([1.0])
    return np.array([-delay / 2.0, 1.0]), np.array([delay / 2.0, 1.0])


def _eval(num: np.ndarray, den: np.ndarray, s: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(num, s) / np.polyval(den, s)


def _real_roots(coeffs: np.ndarray) -> np.ndarray:
    r = np.roots(coeffs)
    return np.real(r[np.isreal(r)])


def margins(num, den) -> tuple[float, float, float, float]:
    """Return (gain margin, phase margin, w_pc, w_gc) of the continuous loop num/den.

    Gain margin absolute, phase margin in deg, w_pc and w_gc in rad/s.

    Port of python-control's ``stability_margins(method='poly')`` for a continuous SISO transfer
    function (the default method for one), for the negative-feedback loop L = num/den:
    phase crossovers are the real w >= 0 where Im L(jw) = 0 and L(jw) lies on the negative real
    axis, gain crossovers the real w > 0 where |num(jw)|^2 - |den(jw)|^2 = 0, both as roots of
    polynomials in w.  The gain margin kept is the one closest to 1 (|log GM| smallest), the phase
    margin the smallest |PM|; inf / nan when a crossover does not exist, as python-control.  The
    caller passes a loop without common factors at s = 0 (:func:`strip_common_origin`).
    """
    num, den = _poly(num), _poly(den)
    num_iw = (1j) ** np.arange(len(num) - 1, -1, -1) * num
    den_iw = (1j) ** np.arange(len(den) - 1, -1, -1) * den
    # phase crossover: imag(L(jw)) == 0
    test_w = np.polysub(np.polymul(num_iw.imag, den_iw.real), np.polymul(num_iw.real, den_iw.imag))
    w_180 = _real_roots(test_w)
    w_180 = w_180[w_180 >= 0.0]
    resp_180 = _eval(num, den, 1j * w_180)
    # python-control's test: numpy orders complex numbers lexicographically (real, then imaginary;
    # False with a NaN part, e.g. -inf+nanj at w = 0 for a double integrator)
    keep = resp_180 <= 0.0
    w_180, resp_180 = w_180[keep], resp_180[keep]
    order = np.argsort(w_180)
    w_180, resp_180 = w_180[order], resp_180[order]
    # gain crossover: |L(jw)| == 1
    sq = lambda p: np.real(np.polymul(p, p.conj()))  # noqa: E731
    wc = _real_roots(np.polysub(sq(num_iw), sq(den_iw)))
    wc = np.sort(wc[wc > 0.0])
    resp_c = _eval(num, den, 1j * wc)
    with np.errstate(all="ignore"):
        gm_all = 1.0 / np.abs(resp_180)
    pm_all = np.remainder(np.angle(resp_c, deg=True), 360.0) - 180.0
    if gm_all.size and not np.isinf(gm_all).all():
        with np.errstate(all="ignore"):
            dist = np.abs(np.log(gm_all))
        i = int(np.flatnonzero(dist == np.min(dist))[0])
        gm, wpc = float(gm_all[i]), float(w_180[i])
    else:
        gm, wpc = math.inf, math.nan
    if pm_all.size:
        i = int(np.flatnonzero(np.abs(pm_all) == np.amin(np.abs(pm_all)))[0])
        pm, wgc = float(pm_all[i]), float(wc[i])
    else:
        pm, wgc = math.inf, math.nan
    return gm, pm, wpc, wgc


# ----------------------------------------------------------------------------- root finding
def brentq(f: Callable[[float], float], xa: float, xb: float, xtol: float = 2e-12,
           rtol: float = 4 * np.finfo(float).eps, maxiter: int = 100) -> float:
    """Return a root of f in [xa, xb] (f(xa), f(xb) of opposite signs), Brent's method.

    Port of scipy's ``brentq`` (``scipy/optimize/Zeros/brentq.c``, same steps and stopping rule
    |step| < (xtol + rtol |x|) / 2), to avoid importing scipy.optimize (module
    docstring).  ValueError when the bracket has no sign change or the iteration does not converge.
    """
    xpre, xcur = float(xa), float(xb)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = float(f(xpre)), float(f(xcur))
    if not (math.isfinite(fpre) and math.isfinite(fcur)):
        raise ValueError(f"brentq: f is not finite at the bracket ends ({fpre}, {fcur})")
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(maxiter):
        if fpre != 0.0 and fcur != 0.0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):  # good short step
                spre, scur = scur, stry
            else:  # bisect
                spre = scur = sbis
        else:  # bisect
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = float(f(xcur))
    raise ValueError(f"brentq: no convergence in {maxiter} iterations")


def roots_sorted(coeffs: Sequence[float]) -> np.ndarray:
    """Roots of a polynomial sorted by real part, then imaginary part."""
    p = np.asarray(np.roots(coeffs), dtype=complex)
    return p[np.lexsort((p.imag, p.real))]
