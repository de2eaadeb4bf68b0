"""The report's controllers and observers as plugins (:mod:`pantograph_control.plugins`).

The controllers P, PV, state feedback by pole placement and by LQ, MPC, and the observers
filtered derivative, Luenberger, Kalman, registered in ``setup.cfg`` like any other package's.

Each plugin's parameters are its schema in ``parameters/<name>.yaml`` (generate_parameter_library
format); :meth:`design` turns their values into the design keys of the pure-core builders
(:mod:`pantograph_control.law_factories`, :mod:`pantograph_control.mpc_runtime`), and
:meth:`configure` builds the law for the loop (models, rate, voltage limit, observer). Designs that
depend on the observer (report 6.1-6.3) have one parameter per observer, named by it
(``place.kalman.poles``, ``lq.luenberger.r``).
"""
from __future__ import annotations

from importlib import resources
from typing import Any, Mapping

from . import controller_defaults, law_factories
from .plugins import ControllerPlugin, ObserverPlugin


def _schema_text(name: str) -> str:
    return resources.files(__package__).joinpath("parameters",
                                                 f"{name}.yaml").read_text(encoding="utf-8")


#: Design keys ``controller/configure`` accepts per controller (its parameters' and the builders'
#: other options: given gains, anti-windup, friction compensation, ...).
_STATE_FEEDBACK_KEYS = {"kx", "ki", "anti_windup", "back_calculation_gain", "integrator_deadband",
                        "integrator_deadband_tracking", "feedforward_lead",
                        "friction_static", "friction_coulomb", "friction_stribeck_velocity",
                        "friction_smoothing"}


class _LinearPlugin(ControllerPlugin):
    """P, PV, state feedback: the linear laws.

    The node's common options (voltage limit, dead-zone compensation, feed-forward) are passed to
    the builder with the design.
    """

    builder = staticmethod(law_factories.build_p)
    law = "p"

    def __init__(self) -> None:
        self.parameters = _schema_text(self.law)

    def configure(self, design: Mapping[str, Any], loop):
        params = dict(design)
        params.update(voltage_limit=loop.voltage_limit, dead_zone=loop.dead_zone,
                      dead_zone_threshold=loop.dead_zone_threshold)
        self.loop_options(params, loop)
        params["feedforward"] = loop.feedforward
        return self.builder(self.law, params, loop.models, loop.rate, loop.observer)

    def loop_options(self, params: dict, loop) -> None:
        """Options that follow from the loop (state feedback: the reference mode and the lead)."""


class P(_LinearPlugin):
    """Proportional control (report 5.1)."""

    design_keys = frozenset({"kp"})

    def design(self, values, loop):
        return {"kp": values["kp"]}


class PV(_LinearPlugin):
    """Position-velocity control (report 5.2), from the specification or from given gains."""

    builder = staticmethod(law_factories.build_pv)
    law = "pv"
    design_keys = frozenset({"kp", "kv", "peak_time", "overshoot"})

    def design(self, values, loop):
        if values["design"] == "gains":
            return {"kp": values["kp"], "kv": values["kv"]}
        return {"peak_time": values["peak_time"], "overshoot": values["overshoot"]}


class _StateFeedback(_LinearPlugin):
    builder = staticmethod(law_factories.build_state_feedback)

    def loop_options(self, params, loop):
        params.setdefault("reference_mode", "error" if loop.feedforward else "integral")
        if loop.delay_compensation and (self.law,
                                        loop.observer) in controller_defaults.PREDICTED_PAIRS:
            # the node hands over the state predicted over the dead time and the reference there
            # (configuration.uses_prediction, model.DeadTimePredictor): the law must not lead again
            params.setdefault("feedforward_lead", 0.0)

    def _per_observer(self, values, loop, key: str) -> dict:
        name = f"{loop.observer}.{key}"
        return {key: values[name]} if name in values else {}


class StateFeedbackPlace(_StateFeedback):
    """State feedback with integral action by pole placement (report 6.1.1, 6.2.1, 6.3.1)."""

    law = "state_feedback_place"
    prefix = "place"
    design_keys = frozenset({"poles", "method"} | _STATE_FEEDBACK_KEYS)

    def design(self, values, loop):
        return self._per_observer(values, loop, "poles")


class StateFeedbackLQ(_StateFeedback):
    """State feedback with integral action by LQ (report 6.1.2, 6.2.2, 6.3.2)."""

    law = "state_feedback_lq"
    prefix = "lq"
    design_keys = frozenset({"r", "q", "bandwidth", "alpha"} | _STATE_FEEDBACK_KEYS)

    def design(self, values, loop):
        return self._per_observer(values, loop, "r")


class MPC(ControllerPlugin):
    """Model predictive control (report 7.2).

    With its offset-free estimator and friction feed-forward
    (:class:`~pantograph_control.mpc_runtime.MpcRuntime`).
    """

    design_keys = frozenset({"horizon", "rate", "solver", "input_rate_weight", "tracking_weight",
                             "velocity_weight",
                             "soft_weight", "output_min", "output_max", "dead_zone_compensation",
                             "friction_static",
                             "friction_coulomb", "friction_stribeck_velocity",
                             "friction_smoothing", "preview_delay",
                             "encoder_resolution", "time_budget"})
    #: parameters whose 0 leaves the runtime's own choice (the MPC period)
    _ZERO_FOLLOWS = ("time_budget",)

    def __init__(self) -> None:
        self.parameters = _schema_text("mpc")

    def design(self, values, loop):
        out = {k: v for k, v in values.items()
               if k not in ("period", "soft_bounds", "output_min", "output_max")}
        # the solve rate: the loop rate over the whole ticks nearest the period
        if "period" in values:
            out["rate"] = loop.rate / max(1, round(loop.rate * values["period"]))
        for key in self._ZERO_FOLLOWS:
            if out.get(key) == 0:
                out.pop(key)
        if values.get("soft_bounds"):
            out["output_min"] = list(values["output_min"])
            out["output_max"] = list(values["output_max"])
        return out

    def configure(self, design, loop):
        from .mpc_runtime import MpcRuntime

        params = dict(design)
        mpc_rate = params.pop("rate", None)
        return MpcRuntime(loop.models, loop.rate, None if mpc_rate is None else float(mpc_rate),
                          loop.voltage_limit, params)


class _BuiltinObserver(ObserverPlugin):
    builder = staticmethod(law_factories.build_derivative)
    keys: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.parameters = _schema_text(self.law)

    def design(self, values, loop):
        return {k: values[k] for k in self.keys}

    def configure(self, design, loop):
        return self.builder(design, loop.models, loop.rate)


class Derivative(_BuiltinObserver):
    """Filtered derivative of the encoder angle (report 5.2, 5.4.2)."""

    law = "derivative"
    keys = ("cutoff", "damping")
    design_keys = frozenset(keys)


class Luenberger(_BuiltinObserver):
    """Luenberger observer of the delayed servo model (report 6.2)."""

    builder = staticmethod(law_factories.build_luenberger)
    law = "luenberger"
    keys = ("poles",)
    design_keys = frozenset({"poles", "method", "q", "r"})


class Kalman(_BuiltinObserver):
    """Steady-state Kalman observer of the delayed servo model (report 6.3)."""

    builder = staticmethod(law_factories.build_kalman)
    law = "kalman"
    keys = ("q", "r", "band_gain", "band_velocity")
    design_keys = frozenset(keys)
