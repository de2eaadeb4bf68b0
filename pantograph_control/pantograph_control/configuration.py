"""Run-time configuration of the controller and observer nodes, without ROS (report 5, 6, 7).

The nodes keep their settings as ROS parameters (flat names such as ``lq.r`` or
``place.poles``) and receive ``controller/configure`` requests as (name, values) pairs. This module
turns both into the keyword arguments of :func:`controllers.make_controller` /
:func:`controllers.make_observer`, builds the design (raising :class:`DesignError` with a clear
message when it is invalid or unstable, so the running one stays in charge) and summarises it
(gains, continuous closed-loop poles, phase margin) for the configure response and the logs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pantograph_common import report
from pantograph_kinematics.text import plain

from . import design
from .controllers import CONTROLLER_NAMES, OBSERVER_NAMES, make_controller, make_observer
from .design import DesignError
from .model import ServoModel

MPC_NAME = "mpc"
ALL_CONTROLLERS = CONTROLLER_NAMES + (MPC_NAME,)

#: Controller design keys accepted per controller (besides the common ones).
CONTROLLER_KEYS: dict[str, set[str]] = {
    "p": {"kp"},
    "pv": {"kp", "kv", "peak_time", "overshoot"},
    "state_feedback_place": {"poles", "kx", "ki", "method", "anti_windup", "back_calculation_gain",
                             "integrator_deadband", "feedforward_lead", "friction_static", "friction_coulomb",
                             "friction_stribeck_velocity", "friction_smoothing"},
    "state_feedback_lq": {"r", "q", "kx", "ki", "anti_windup", "back_calculation_gain", "integrator_deadband",
                          "bandwidth", "alpha", "feedforward_lead", "friction_static", "friction_coulomb",
                          "friction_stribeck_velocity", "friction_smoothing"},
    MPC_NAME: {"horizon", "rate", "solver", "input_rate_weight", "tracking_weight", "soft_weight",
               "output_min", "output_max", "dead_zone_compensation", "friction_static", "friction_coulomb",
               "friction_stribeck_velocity", "friction_smoothing", "preview_delay"},
}
#: Observer design keys per observer (configure requests give them with an ``observer_`` prefix).
OBSERVER_KEYS: dict[str, set[str]] = {
    "derivative": {"cutoff", "damping"},
    "luenberger": {"poles", "method", "q", "r"},
    "kalman": {"q", "r"},
}


@dataclass(frozen=True)
class DesignSummary:
    """What a configure response reports: gains, continuous closed-loop poles [rad/s], PM [deg]."""

    controller: str
    observer: str
    gains: list[float]
    poles: np.ndarray
    phase_margin: float
    text: str


@dataclass
class LoopSettings:
    """Everything needed to build a controller + observer pair at a rate."""

    controller: str = "state_feedback_lq"
    observer: str = "kalman"
    rate: float = 1000.0
    models: tuple[ServoModel, ServoModel] = (ServoModel(), ServoModel())
    voltage_limit: float = report.VOLTAGE_LIMIT_V
    feedforward: bool = True
    delay_compensation: bool = True  # the node's dead-time predictor for the linear laws (model.DeadTimePredictor)
    dead_zone: float = 0.15
    dead_zone_threshold: float = math.radians(0.3)
    controller_params: dict[str, Any] = field(default_factory=dict)
    observer_params: dict[str, Any] = field(default_factory=dict)


def _value(values: Sequence[float]) -> Any:
    """One number stays a number; several become a list (poles, q matrices)."""
    values = [float(v) for v in values]
    if not values:
        raise DesignError("a design parameter needs at least one value")
    if not all(math.isfinite(v) for v in values):
        raise DesignError(f"design parameter values must be finite, got {values}")
    return values[0] if len(values) == 1 else values


def split_design_parameters(
    pairs: Iterable[tuple[str, Sequence[float]]], controller: str, observer: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Route (name, values) pairs of a configure request to controller and observer parameters.

    Names with an ``observer_`` prefix go to the observer (``observer_poles`` -> ``poles``); the
    others to the controller. Unknown names raise DesignError naming the accepted ones.
    """
    ctrl: dict[str, Any] = {}
    obs: dict[str, Any] = {}
    for name, values in pairs:
        if name.startswith("observer_"):
            key = name[len("observer_"):]
            if key not in OBSERVER_KEYS[observer]:
                accepted = ", ".join(sorted("observer_" + k for k in OBSERVER_KEYS[observer]))
                raise DesignError(f"unknown parameter {name!r} for observer {observer!r}; accepted: {accepted}")
            obs[key] = _value(values)
        else:
            if name not in CONTROLLER_KEYS[controller]:
                accepted = ", ".join(sorted(CONTROLLER_KEYS[controller]))
                raise DesignError(f"unknown parameter {name!r} for controller {controller!r}; accepted: {accepted}")
            ctrl[name] = _value(values)
    return ctrl, obs


def check_names(controller: str, observer: str) -> None:
    if controller not in ALL_CONTROLLERS:
        raise DesignError(f"unknown controller {controller!r}; valid: {', '.join(ALL_CONTROLLERS)}")
    if observer not in OBSERVER_NAMES:
        raise DesignError(f"unknown observer {observer!r}; valid: {', '.join(OBSERVER_NAMES)}")


def _common(settings: LoopSettings) -> dict[str, Any]:
    common: dict[str, Any] = {"voltage_limit": settings.voltage_limit, "dead_zone": settings.dead_zone,
                              "dead_zone_threshold": settings.dead_zone_threshold}
    return common


def build_linear_controller(settings: LoopSettings, name: str | None = None):
    """The controller of ``settings``: P / PV / state feedback, or the MPC (DesignError when invalid)."""
    name = name or settings.controller
    params = dict(settings.controller_params) if name == settings.controller else {}
    if name == MPC_NAME:
        from .mpc_runtime import MpcRuntime

        mpc_rate = params.pop("rate", None)
        return MpcRuntime(settings.models, settings.rate, None if mpc_rate is None else float(mpc_rate),
                          settings.voltage_limit, params)
    params.update(_common(settings))
    if name.startswith("state_feedback"):
        params.setdefault("reference_mode", "error" if settings.feedforward else "integral")
        if settings.delay_compensation and settings.observer in ("derivative", "luenberger"):
            # the node hands over the state predicted over the dead time and the reference there
            # (uses_prediction, model.DeadTimePredictor): the law must not lead again
            params.setdefault("feedforward_lead", 0.0)
    params["feedforward"] = settings.feedforward
    return make_controller(name, params, settings.models, settings.rate, observer=settings.observer)


def build_observer(settings: LoopSettings):
    check_names(settings.controller, settings.observer)
    return make_observer(settings.observer, settings.observer_params, settings.models, settings.rate)


def summarize(controller, settings: LoopSettings) -> DesignSummary:
    """Gains, continuous closed-loop poles and phase margin of joint A's design."""
    model = settings.models[0]
    name = getattr(controller, "name", settings.controller)
    if hasattr(controller, "kx"):
        kx, ki = controller.kx[0], float(controller.ki[0])
        d = design.state_feedback_from_gains(kx, ki, model)
        gains = [float(kx[0]), float(kx[1]), ki]
        text = f"Kx = [{kx[0]:.4f}, {kx[1]:.4f}], Ki = {ki:.4f}"
    elif hasattr(controller, "kv"):
        kp, kv = float(controller.kp[0]), float(controller.kv[0])
        d = design.pv_from_gains(kp, kv, model)
        gains = [kp, kv]
        text = f"Kp = {kp:.4f} V/rad, Kv = {kv:.4f} V s/rad"
    elif hasattr(controller, "kp"):
        kp = float(controller.kp[0])
        d = design.design_p(kp, model)
        gains = [kp]
        text = f"Kp = {kp:.4f} V/rad"
    elif hasattr(controller, "mpc"):
        cfg = controller.config
        return DesignSummary(name, settings.observer, [], np.zeros(0), math.nan,
                             f"mpc + {settings.observer}: N = {cfg.N} at {1.0 / cfg.Ts:.0f} Hz ({cfg.solver}), "
                             f"|u| <= {cfg.clamp} V, soft box {cfg.position_lower}..{cfg.position_upper} rad")
    else:
        return DesignSummary(name, settings.observer, [], np.zeros(0), math.nan, f"{name}")
    pm = float(d.margins.phase_margin)
    poles = np.asarray(d.poles, dtype=complex)
    pole_text = ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" if abs(p.imag) > 1e-9 else f"{p.real:.2f}" for p in poles)
    return DesignSummary(name, settings.observer, gains, poles, pm,
                         f"{name} + {settings.observer}: {text}; poles {pole_text}; PM {pm:.1f} deg")


def as_settings_update(settings: LoopSettings, **changes: Any) -> LoopSettings:
    """A copy of ``settings`` with ``changes`` (the running settings are never mutated)."""
    data = {**settings.__dict__, **changes}
    data["controller_params"] = dict(data["controller_params"])
    data["observer_params"] = dict(data["observer_params"])
    return LoopSettings(**data)


def models_from(gain: Sequence[float], time_constant: Sequence[float], delay: Sequence[float]) -> tuple[ServoModel, ServoModel]:
    """Per-joint models from parameter pairs (ValueError naming a bad value)."""
    for name, pair in (("gain", gain), ("time_constant", time_constant), ("delay", delay)):
        if len(pair) != 2:
            raise DesignError(f"model.{name} needs two values (servo_a, servo_b), got {plain(pair)}")
    return tuple(ServoModel(float(gain[i]), float(time_constant[i]), float(delay[i])) for i in range(2))  # type: ignore[return-value]


def params_from_mapping(mapping: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """``{'lq.r': 5.0, 'lq.q': []}`` with prefix ``lq`` -> ``{'r': 5.0}`` (empty lists and 0 = default)."""
    out = {}
    for key, value in mapping.items():
        if key.startswith(prefix + "."):
            if isinstance(value, (list, tuple)) and len(value) == 0:
                continue
            if isinstance(value, (list, tuple)) and len(value) == 1:
                value = value[0]
            out[key[len(prefix) + 1:]] = value
    return out


def uses_prediction(controller, settings: LoopSettings) -> bool:
    """Whether the controller node runs ``controller`` on the state predicted over the loop's dead
    time (model.DeadTimePredictor, ``delay_compensation``): state feedback (report 6's designs, made
    for the delay-free plant, with integral action) with the derivative or the Luenberger observer.

    Not P and PV (report 5: without an integrator their final error is where the static friction
    stops them, and the report's bench figures are for the current estimate), not the MPC (it
    predicts on its own), and not with the Kalman observer: the report's Kalman filter barely
    corrects its velocity (gain 0.24 s^-2), its estimate runs up to 0.7 deg ahead of a joint stuck
    in the dead zone, and predicted on over 11 ms that keeps the command below break-away (measured
    on the 2 cm circle: 0.30 -> 1.97 mm RMS with LQ, 0.32 -> 1.98 mm with placement)."""
    return (settings.delay_compensation and hasattr(controller, "integrator")
            and settings.observer in ("derivative", "luenberger"))


def loop_delay_margin(controller, settings: LoopSettings, derivative_cutoff: float = 50.0,
                      derivative_damping: float = 0.9):
    """The :class:`~pantograph_control.analysis.DelayMargin` of joint A's loop (the one sample of
    computation delay, DESIGN section 3, plus the model's delay d unless the dead-time predictor
    takes it out: ``delay_compensation``), or None for a controller without a linear loop (the MPC). The observer is the controller's design observer with its default gains
    (the observer node's own parameters are not known here), ``derivative_cutoff`` [rad/s] that of
    the derivative observer (report 5.4.2)."""
    from . import analysis

    model = settings.models[0]
    # with the dead-time predictor the law sees the plant as delay-free, one tick of computation left
    loop_delay = 1.0 / settings.rate + (0.0 if uses_prediction(controller, settings) else model.delay)
    if hasattr(controller, "kx"):
        kx, ki = np.asarray(controller.kx[0], float), float(controller.ki[0])
    elif hasattr(controller, "kv"):
        kx, ki = np.array([float(controller.kp[0]), float(controller.kv[0])]), None
    elif hasattr(controller, "kp"):
        kp = float(controller.kp[0])
        return analysis.delay_margin(lambda w: np.full(len(w), kp, complex), model, loop_delay)
    else:
        return None
    observer = settings.observer
    if observer == "derivative":
        def compensator(w):
            h = analysis.filtered_derivative_response(w, derivative_cutoff, derivative_damping)
            c = kx[0] + kx[1] * h
            return c if ki is None else c - ki / (1j * np.asarray(w, float))
    else:
        params = settings.observer_params
        if observer == "luenberger":
            gain = design.design_luenberger_place(params.get("poles", (-400.0, -100.0)), model=model).gain
        else:
            gain = design.design_kalman(params.get("q", 50.0), params.get("r", 0.1), model=model).gain

        def compensator(w):
            return analysis.observer_compensator_response(w, model, kx, ki, gain)
    return analysis.delay_margin(compensator, model, loop_delay)


def observer_in_parameter_event(event, node_name: str) -> str | None:
    """The ``observer`` value that a /parameter_events message (rcl_interfaces/ParameterEvent, read
    by its fields) reports for the node ``node_name`` (fully qualified), or None when the event is
    about another node or does not set that parameter to a string. The controller follows the
    observer node with it: one source of truth for which observer runs."""
    if getattr(event, "node", None) != node_name:
        return None
    for parameter in list(event.new_parameters) + list(event.changed_parameters):
        if parameter.name == "observer" and parameter.value.type == 4:  # ParameterType.PARAMETER_STRING
            return parameter.value.string_value
    return None
