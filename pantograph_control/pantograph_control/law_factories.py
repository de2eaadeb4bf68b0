"""The controllers' and observers' builders by name (report 5.1-5.2, 6.1-6.3).

Parameters in, checked designs out (:func:`make_controller`, :func:`make_observer` and the
per-law builders the plugins call). Rates in Hz, gains and poles as the laws take them,
:class:`DesignError` naming any problem.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from . import loop_analysis as analysis, joint_designs as design
from .controller_base import _gain2, _num
from .controller_defaults import (CONTROLLER_NAMES, DEFAULT_LQ_BANDWIDTH, DEFAULT_LQ_R,
                                  DEFAULT_STATE_FEEDBACK_POLES, FRICTION_DEFAULTS, FRICTION_KEYS,
                                  KALMAN_BAND_GAIN, OBSERVER_FRICTION, OBSERVER_NAMES,
                                  STICTION_DEFAULTS, TRACKING_INTEGRATOR_DEADBAND)
from .derivative_observer import DerivativeObserver
from .joint_designs import DesignError
from .friction import FrictionCompensation
from .kalman_observer import KalmanObserver
from .law_common import as_joint_models
from .luenberger_observer import LuenbergerObserver
from .model import ServoModel
from .observer_base import Observer
from .pv_controllers import PController, PVController
from .state_feedback_controller import StateFeedbackController

__all__ = ["make_controller", "make_observer", "build_p", "build_pv", "build_state_feedback",
           "build_derivative", "build_luenberger", "build_kalman"]


def _split_params(params: Mapping[str, Any] | None, allowed: set[str],
                  what: str) -> dict[str, Any]:
    if params is None:
        return {}
    if not isinstance(params, Mapping):
        raise DesignError(f"{what} parameters must be a mapping, got {type(params).__name__}")
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise DesignError(f"unknown {what} parameter(s) {unknown}; allowed: {sorted(allowed)}")
    return dict(params)


_COMMON = {"voltage_limit", "feedforward", "dead_zone", "dead_zone_threshold",
           "bumpless_time_constant",
           "check_discrete", "feedforward_lead", "friction_static", "friction_coulomb",
           "friction_stribeck_velocity", "friction_smoothing", "friction"}


def _per_joint(models: tuple[ServoModel, ServoModel], fn):
    """[fn(model_A), fn(model_B)], designing once when both joints share the model."""
    first = fn(models[0])
    return [first, first if models[1] == models[0] else fn(models[1])]


def _rate(rate: float) -> float:
    r = _num("rate", rate, 0.0, lo_open=True)
    return 1.0 / r


def _check_discrete(models: tuple[ServoModel, ServoModel], ts: float, kx: np.ndarray,
                    ki: np.ndarray, what: str) -> None:
    """Refuse gains whose sampled loop (computation + plant delay, exact state) is unstable."""
    for j, m in enumerate(models):
        z = analysis.discrete_closed_loop_poles(m, ts, kx[j], float(ki[j]))
        if not np.all(np.abs(z) < 1.0):
            raise DesignError(f"{what}: unstable at {1.0 / ts:g} Hz with the one-sample "
                              f"computation delay and the {m.delay * 1e3:g} ms plant delay "
                              f"(max |z| = {np.abs(z).max():.4f})")


def make_controller(name: str, params: Mapping[str, Any] | None = None,
                    model: ServoModel | Sequence[ServoModel] | None = None, rate: float = 1000.0,
                    observer: str | None = None):
    """Build a controller by name (:data:`CONTROLLER_NAMES`) at ``rate`` (Hz).

    Parameters (all optional; common: voltage_limit, feedforward, dead_zone, dead_zone_threshold,
    bumpless_time_constant, check_discrete):

    * 'p': kp (V/rad, default 10);
    * 'pv': kp, kv (V/rad, V s/rad) or peak_time, overshoot (s, %) (default 0.3 s, 0.2 %:
      report 5.2);
    * 'state_feedback_place': poles (3 rad/s values; default per ``observer`` as report 6.1-6.3)
      or kx, ki; method ('acker' | 'place'); reference_mode; anti_windup; back_calculation_gain;
    * 'state_feedback_lq': r (default per observer: 10 / 1 / 5), q (default I3), and either
      bandwidth (closed-loop r -> y, rad/s; default per observer 6 / 10 / 13, the report's "cutoff
      frequency"; 0 for the plain LQ design) or alpha (degree of stability, rad/s; 0 = the plain
      LQ design); and the above.

    dead_zone, dead_zone_threshold and (state feedback) integrator_deadband default to
    :data:`STICTION_DEFAULTS`.  ``observer`` (or params['observer']) picks the report's defaults
    for the state-feedback designs (default 'kalman').  The designs are checked continuous
    (closed-loop poles) and, unless check_discrete is False, sampled at ``rate`` with the loop
    delays.  Any problem raises :class:`DesignError` naming it.  The controller node builds them
    through their plugins (:mod:`pantograph_control.builtin_plugins`), which call the same
    builders.
    """
    if not isinstance(name, str) or name not in CONTROLLER_NAMES:
        raise DesignError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}")
    return _BUILDERS[name](name, params, model, rate, observer)


def _prepare(name: str, params: Mapping[str, Any] | None, model, rate: float,
             observer: str | None):
    """Return what every linear law shares.

    The models, the period, the observer the defaults are for, the stiction and friction defaults
    and the feed-forward lead.
    """
    if not isinstance(params, (Mapping, type(None))):
        raise DesignError(f"controller parameters must be a mapping, got {type(params).__name__}")
    models = as_joint_models(model)
    ts = _rate(rate)
    p = dict(params or {})
    obs = observer if observer is not None else p.pop("observer", None)
    p.pop("observer", None)
    if obs is None:
        obs = "kalman"
    if obs not in OBSERVER_NAMES:
        raise DesignError(f"unknown observer {obs!r}; valid: {', '.join(OBSERVER_NAMES)}")
    for key in ("dead_zone", "dead_zone_threshold"):
        p.setdefault(key, STICTION_DEFAULTS[key])
    # P and PV stay the report's laws; the derivative observer's velocity lags ~2 zeta / cutoff (36
    # ms), longer than the compensation looks ahead, so with it the friction is not compensated by
    # default
    if name.startswith("state_feedback") and obs != "derivative":
        for key, value in FRICTION_DEFAULTS.items():
            p.setdefault(key, value)
    p.setdefault("friction_static", 0.0)
    friction_fields = {FRICTION_KEYS[k]: p.pop(k) for k in list(p) if k in FRICTION_KEYS}
    try:
        p["friction"] = FrictionCompensation(**friction_fields)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name}: {exc}") from None
    if "feedforward_lead" not in p:
        p["feedforward_lead"] = [ts + m.delay for m in models]
    return models, ts, p, obs


def build_p(name: str, params: Mapping[str, Any] | None, model=None, rate: float = 1000.0,
            observer: str | None = None) -> "PController":
    """Build the P controller (report 5.1): kp [V/rad] (default 10)."""
    models, ts, p, _ = _prepare(name, params, model, rate, observer)
    p = _split_params(p, _COMMON | {"kp"}, "p controller")
    check = bool(p.pop("check_discrete", True))
    kp = _gain2("kp", p.pop("kp", 10.0))
    for j, m in enumerate(models):
        design.design_p(float(kp[j]), m)
    if check:
        _check_discrete(models, ts, np.column_stack([kp, np.zeros(2)]), np.zeros(2),
                        "P controller")
    return PController(kp, ts, models, **p)


def build_pv(name: str, params: Mapping[str, Any] | None, model=None, rate: float = 1000.0,
             observer: str | None = None) -> "PVController":
    """Build the PV controller (report 5.2): kp, kv, or peak_time and overshoot.

    Default: peak_time 0.3 s, overshoot 0.2 %.
    """
    models, ts, p, _ = _prepare(name, params, model, rate, observer)
    # (the derivative filter of the report's PV is the 'derivative' observer's cutoff)
    p = _split_params(p, _COMMON | {"kp", "kv", "peak_time", "overshoot"}, "pv controller")
    check = bool(p.pop("check_discrete", True))
    if ("kp" in p) != ("kv" in p):
        raise DesignError("pv controller: give both kp and kv, or neither "
                          "(then peak_time/overshoot)")
    if "kp" in p:
        if "peak_time" in p or "overshoot" in p:
            raise DesignError("pv controller: give either kp/kv or peak_time/overshoot, not both")
        kp, kv = _gain2("kp", p.pop("kp")), _gain2("kv", p.pop("kv"))
        for j, m in enumerate(models):
            design.pv_from_gains(float(kp[j]), float(kv[j]), m)
    else:
        tp = p.pop("peak_time", 0.3)
        po = p.pop("overshoot", 0.2)
        ds = _per_joint(models, lambda m: design.design_pv(tp, po, m))
        kp = np.array([d.kp for d in ds])
        kv = np.array([d.kv for d in ds])
    if check:
        _check_discrete(models, ts, np.column_stack([kp, kv]), np.zeros(2), "PV controller")
    return PVController(kp, kv, ts, models, **p)


def build_state_feedback(name: str, params: Mapping[str, Any] | None, model=None,
                         rate: float = 1000.0,
                         observer: str | None = None) -> "StateFeedbackController":
    """Build state feedback with integral action (report 6).

    By pole placement (``state_feedback_place``) or LQ (``state_feedback_lq``), or from given
    gains kx, ki.
    """
    models, ts, p, obs = _prepare(name, params, model, rate, observer)
    sf_keys = _COMMON | {"kx", "ki", "method", "reference_mode", "anti_windup",
                         "back_calculation_gain",
                         "integrator_deadband", "integrator_deadband_tracking", "reference_jump"}
    if name == "state_feedback_place":
        p = _split_params(p, sf_keys | {"poles"}, "state_feedback_place controller")
    else:
        p = _split_params(p, sf_keys | {"q", "r", "alpha", "bandwidth"},
                          "state_feedback_lq controller")
    check = bool(p.pop("check_discrete", True))
    p.setdefault("integrator_deadband", STICTION_DEFAULTS["integrator_deadband"])
    p.setdefault("integrator_deadband_tracking", TRACKING_INTEGRATOR_DEADBAND[obs])
    runtime = {k: v for k, v in p.items() if k not in {"kx", "ki", "method", "poles", "q", "r",
                                                       "alpha", "bandwidth"}}
    # cheap check of the runtime options first
    StateFeedbackController([1.0, 1.0], -1.0, ts, models, **runtime)
    if "kx" in p or "ki" in p:
        if "kx" not in p or "ki" not in p:
            raise DesignError(f"{name}: give both kx and ki, or neither")
        if {"poles", "q", "r", "alpha", "bandwidth"} & set(p):
            raise DesignError(f"{name}: give either gains (kx, ki) or design parameters, not both")
        kx_in, ki_in = p.pop("kx"), p.pop("ki")
        try:
            kx = np.asarray(kx_in, dtype=float)
            kx = np.vstack([kx, kx]) if kx.shape == (2,) else kx
        except (TypeError, ValueError):
            raise DesignError(f"kx must be numeric, got {kx_in!r}") from None
        if kx.shape != (2, 2):
            raise DesignError(f"kx must be [Kx1, Kx2] or per joint, got shape {kx.shape}")
        ki = _gain2("ki", ki_in)
        for j, m in enumerate(models):
            design.state_feedback_from_gains(kx[j], float(ki[j]), m)
        p.pop("method", None)
    elif name == "state_feedback_place":
        poles = p.pop("poles", DEFAULT_STATE_FEEDBACK_POLES[obs])
        method = p.pop("method", "acker")
        ds = _per_joint(models, lambda m: design.design_state_feedback_place(poles, m,
                                                                             method=method))
        kx = np.vstack([d.kx for d in ds])
        ki = np.array([d.ki for d in ds])
    else:
        if "method" in p and p.pop("method") != "lq":
            raise DesignError("state_feedback_lq: method can only be 'lq'")
        r = p.pop("r", DEFAULT_LQ_R[obs])
        q = p.pop("q", None)
        if "alpha" in p:
            if "bandwidth" in p:
                raise DesignError("state_feedback_lq: give alpha or bandwidth, not both")
            alpha, bw = p.pop("alpha"), None
        else:
            alpha, bw = 0.0, p.pop("bandwidth", DEFAULT_LQ_BANDWIDTH[obs])
            bw = None if bw in (None, 0, 0.0) else bw
        ds = _per_joint(models, lambda m: design.design_state_feedback_lq(r, q, m, alpha=alpha,
                                                                          bandwidth=bw))
        kx = np.vstack([d.kx for d in ds])
        ki = np.array([d.ki for d in ds])
    if check:
        _check_discrete(models, ts, kx, ki, name)
    ctrl = StateFeedbackController(kx, ki, ts, models, **p)
    ctrl.name = name
    return ctrl



_BUILDERS = {"p": build_p, "pv": build_pv, "state_feedback_place": build_state_feedback,
             "state_feedback_lq": build_state_feedback}


def make_observer(name: str, params: Mapping[str, Any] | None = None,
                  model: ServoModel | Sequence[ServoModel] | None = None,
                  rate: float = 1000.0) -> Observer:
    """Build an observer by name (:data:`OBSERVER_NAMES`) at ``rate`` (Hz).

    * 'derivative': cutoff (rad/s, default 50), damping (0.9), method ('tustin' | 'zoh');
    * 'luenberger': poles (default (-400, -100) rad/s, report 6.2.1) or gain (continuous L), or
      method='lq' with q (default 50) and r (default 1) (LQ duality, report 6.2.2);
      delay_compensation (default True);
    * 'kalman': q (default 50), r (default 0.1), noise ('continuous' | 'discrete'),
      steady_state (False), delay_compensation (True).
    """
    if not isinstance(name, str) or name not in OBSERVER_NAMES:
        raise DesignError(f"unknown observer {name!r}; valid: {', '.join(OBSERVER_NAMES)}")
    return _OBSERVER_BUILDERS[name](params, model, rate)


def build_derivative(params: Mapping[str, Any] | None, model=None,
                     rate: float = 1000.0) -> Observer:
    """Build the filtered-derivative observer: cutoff [rad/s], damping, method."""
    p = _split_params(params, {"cutoff", "damping", "method"}, "derivative observer")
    return DerivativeObserver(_rate(rate), **p)


def build_luenberger(params: Mapping[str, Any] | None, model=None,
                     rate: float = 1000.0) -> Observer:
    """Build the Luenberger observer: poles, gain, or method 'lq' with q and r (report 6.2)."""
    ts = _rate(rate)
    p = _split_params(params, {"poles", "gain", "method", "q", "r", "delay_compensation",
                               "dead_zone", "stiction_velocity", "friction_stribeck_velocity"},
                      "luenberger observer")
    for key, value in OBSERVER_FRICTION.items():
        p.setdefault(key, value)
    method = p.pop("method", "place")
    if method not in ("place", "acker", "lq"):
        raise DesignError(f"luenberger method must be 'place' or 'lq', got {method!r}")
    if method == "lq":
        if "poles" in p or "gain" in p:
            raise DesignError("luenberger method 'lq' takes q and r, not poles or gain")
        m0 = as_joint_models(model)[0]
        d = design.design_luenberger_lq(p.pop("q", 50.0), p.pop("r", 1.0), m0)
        return LuenbergerObserver(ts, model, poles=None, gain=d.gain, **p)
    if "q" in p or "r" in p:
        raise DesignError("luenberger q and r need method='lq'")
    if "gain" in p:
        if "poles" in p:
            raise DesignError("luenberger: give poles or gain, not both")
        return LuenbergerObserver(ts, model, poles=None, gain=p.pop("gain"), **p)
    return LuenbergerObserver(ts, model, poles=p.pop("poles", (-400.0, -100.0)), **p)


def build_kalman(params: Mapping[str, Any] | None, model=None, rate: float = 1000.0) -> Observer:
    """Build the Kalman observer (report 6.3).

    Parameters: q, r, noise, steady_state, delay_compensation, band_gain, band_velocity.
    ``band_gain`` defaults to on (:data:`KALMAN_BAND_GAIN`) where it applies: the
    steady-state filter with the friction model.
    """
    p = _split_params(params, {"q", "r", "noise", "steady_state", "delay_compensation",
                               "band_gain", "band_velocity",
                               "dead_zone", "stiction_velocity", "friction_stribeck_velocity"},
                      "kalman observer")
    for key, value in OBSERVER_FRICTION.items():
        p.setdefault(key, value)
    # the filter starts at the steady-state covariance, so propagating P changes nothing (but
    # rounding) and costs more than the update
    p.setdefault("steady_state", True)
    if "band_gain" not in p:
        p["band_gain"] = (KALMAN_BAND_GAIN and bool(p["steady_state"])
                          and float(p["dead_zone"]) > 0.0
                          and float(p["friction_stribeck_velocity"]) > 0.0)
    return KalmanObserver(_rate(rate), model, **p)


_OBSERVER_BUILDERS = {"derivative": build_derivative, "luenberger": build_luenberger,
                      "kalman": build_kalman}
