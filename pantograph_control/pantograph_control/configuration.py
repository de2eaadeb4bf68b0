"""Run-time configuration of the controller and observer nodes, without ROS (report 5, 6, 7).

The nodes keep their settings as ROS parameters (flat names such as ``lq.kalman.r`` or
``place.kalman.poles``, declared from the plugins' schemas) and receive ``controller/configure``
requests as (name, values) pairs. This module routes both to the controller and observer plugins
(:mod:`pantograph_control.plugins`), builds the design (raising :class:`DesignError` with a clear
message when it is invalid or unstable, so the running one stays in charge) and summarises it
(gains, continuous closed-loop poles, phase margin) for the configure response and the logs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from pantograph_common import report
from pantograph_common.text import plain

from . import joint_designs as design
from . import plugins
from .joint_designs import DesignError
from .model import ServoModel

MPC_NAME = "mpc"


def controller_names() -> tuple[str, ...]:
    """Return the installed controller plugins (entry-point group ``pantograph.controllers``)."""
    return plugins.available(plugins.CONTROLLER_GROUP)


def observer_names() -> tuple[str, ...]:
    """Return the installed observer plugins (entry-point group ``pantograph.observers``)."""
    return plugins.available(plugins.OBSERVER_GROUP)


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
    # the node's dead-time predictor for the linear laws (model.DeadTimePredictor)
    delay_compensation: bool = True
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
            keys = plugins.observer_plugin(observer).accepted_keys()
            if key not in keys:
                accepted = ", ".join(sorted("observer_" + k for k in keys))
                raise DesignError(f"unknown parameter {name!r} for observer {observer!r}; "
                                  f"accepted: {accepted}")
            obs[key] = _value(values)
        else:
            keys = plugins.controller_plugin(controller).accepted_keys()
            if name not in keys:
                accepted = ", ".join(sorted(keys))
                raise DesignError(f"unknown parameter {name!r} for controller {controller!r}; "
                                  f"accepted: {accepted}")
            ctrl[name] = _value(values)
    return ctrl, obs


def check_names(controller: str, observer: str) -> None:
    """Raise DesignError when a controller or observer name is not installed.

    DesignError (:class:`~pantograph_control.plugins.UnknownPlugin`) naming the installed plugins
    when ``controller`` or ``observer`` is none of them.
    """
    plugins.controller_plugin(controller)
    plugins.observer_plugin(observer)


def build_linear_controller(settings: LoopSettings):
    """Return the controller of ``settings`` from its plugin.

    Return the controller of ``settings`` from its plugin, with ``settings.controller_params`` as
    its design (DesignError when invalid or unknown).
    """
    return plugins.controller_plugin(settings.controller).configure(
        dict(settings.controller_params), settings)


def build_observer(settings: LoopSettings):
    """Return the observer of ``settings`` from its plugin (``settings.observer_params``)."""
    check_names(settings.controller, settings.observer)
    return plugins.observer_plugin(settings.observer).configure(
        dict(settings.observer_params), settings)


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
                             f"mpc + {settings.observer}: N = {cfg.N} at {1.0 / cfg.Ts:.0f} Hz "
                             f"({cfg.solver}), "
                             f"|u| <= {cfg.clamp} V, soft box "
                             f"{cfg.position_lower}..{cfg.position_upper} rad")
    else:
        return DesignSummary(name, settings.observer, [], np.zeros(0), math.nan, f"{name}")
    pm = float(d.margins.phase_margin)
    poles = np.asarray(d.poles, dtype=complex)
    pole_text = ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" if abs(p.imag) > 1e-9 else f"{p.real:.2f}"
                          for p in poles)
    return DesignSummary(name, settings.observer, gains, poles, pm,
                         f"{name} + {settings.observer}: {text}; poles {pole_text}; PM {pm:.1f} "
                         f"deg")


def as_settings_update(settings: LoopSettings, **changes: Any) -> LoopSettings:
    """Return a copy of ``settings`` with ``changes`` (the running settings are never mutated)."""
    data = {**settings.__dict__, **changes}
    data["controller_params"] = dict(data["controller_params"])
    data["observer_params"] = dict(data["observer_params"])
    return LoopSettings(**data)


def models_from(gain: Sequence[float], time_constant: Sequence[float],
                delay: Sequence[float]) -> tuple[ServoModel, ServoModel]:
    """Per-joint models from parameter pairs (ValueError naming a bad value)."""
    for name, pair in (("gain", gain), ("time_constant", time_constant), ("delay", delay)):
        if len(pair) != 2:
            raise DesignError(f"model.{name} needs two values (servo_a, servo_b), got "
                              f"{plain(pair)}")
    return tuple(ServoModel(float(gain[i]), float(time_constant[i]),
                            float(delay[i])) for i in range(2))  # type: ignore[return-value]


def uses_prediction(controller, settings: LoopSettings) -> bool:
    """Return whether the node predicts the state over the loop's dead time.

    Whether the controller node runs ``controller`` on the state predicted over the loop's dead
    time (model.DeadTimePredictor, ``delay_compensation``): state feedback (report 6's designs,
    made for the delay-free plant, with integral action) with the derivative observer, and
    placement with the Luenberger observer (controllers.PREDICTED_PAIRS: not LQ + Luenberger, whose
    design keeps its margin without it and tracks the circle better so).

    Not P and PV (report 5: without an integrator their final error is where the static friction
    stops them, and the report's bench figures are for the current estimate), not the MPC (it
    predicts on its own), and not with the Kalman observer: with the report's single gain
    (``kalman.band_gain`` false) its velocity is barely corrected (gain 0.24 s^-2), its estimate
    runs ahead of a joint stuck in the dead zone, and predicted on over 11 ms that keeps the
    command below break-away; with the band gain the law tracks the 2 cm circle as well or better
    without the prediction.
    """
    from .controllers import PREDICTED_PAIRS

    return (settings.delay_compensation and hasattr(controller, "integrator")
            and (settings.controller, settings.observer) in PREDICTED_PAIRS)


def loop_delay_margin(controller, settings: LoopSettings, derivative_cutoff: float = 50.0,
                      derivative_damping: float = 0.9):
    """Return the delay margin of joint A's loop, or None.

    Return the :class:`~pantograph_control.loop_analysis.DelayMargin` of joint A's loop (the one
    sample of computation delay, DESIGN section 3, plus the model's delay d unless the dead-time
    predictor takes it out: ``delay_compensation``), or None for a controller without a linear loop
    (the MPC). The observer is the controller's design observer with its default gains (the
    observer node's own parameters are not known here), ``derivative_cutoff`` [rad/s] that of the
    derivative observer (report 5.4.2).
    """
    from . import loop_analysis as analysis

    model = settings.models[0]
    # with the dead-time predictor the law sees the plant as delay-free, one tick of computation
    # left
    loop_delay = 1.0 / settings.rate + (0.0 if uses_prediction(controller, settings)
                                        else model.delay)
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
            gain = design.design_luenberger_place(params.get("poles", (-400.0, -100.0)),
                                                  model=model).gain
        else:
            gain = design.design_kalman(params.get("q", 50.0), params.get("r", 0.1),
                                        model=model).gain

        def compensator(w):
            return analysis.observer_compensator_response(w, model, kx, ki, gain)
    return analysis.delay_margin(compensator, model, loop_delay)


def observer_in_parameter_event(event, node_name: str) -> str | None:
    """Return the ``observer`` value a /parameter_events message reports, or None.

    Return the ``observer`` value that a /parameter_events message (rcl_interfaces/ParameterEvent,
    read by its fields) reports for the node ``node_name`` (fully qualified), or None when the
    event is about another node or does not set that parameter to a string. The controller follows
    the observer node with it: one source of truth for which observer runs.
    """
    if getattr(event, "node", None) != node_name:
        return None
    for parameter in list(event.new_parameters) + list(event.changed_parameters):
        # ParameterType.PARAMETER_STRING
        if parameter.name == "observer" and parameter.value.type == 4:
            return parameter.value.string_value
    return None
