"""Disturbance and noise rejection, predicted and measured (report 5.4.2 and 6.6).

The report adds a sinusoidal disturbance of 0.5 rad/s at the plant output and a sinusoidal
"noise" of 50 rad/s on the measurement, and compares what the closed loop lets through with the
sensitivity S = 1/(1+L) at 0.5 rad/s and the complementary sensitivity T = L/(1+L) at 50 rad/s
(PV: 4 % and 18 % predicted; KF + LQ: about 4 % and < 1 %).

- :func:`predicted` evaluates |S(j w_d)| and |T(j w_n)| of the continuous loop (python-control,
  analysis.pv_open_loop / state_feedback_open_loop with the report's filter or observer gain).
- :func:`measured` runs the stack's discrete loop (pantograph_common.loop, one tick of computation
  delay) on the simulated bench (pantograph_sim's plant with its dead zone, delay and
  quantisation; the stack's observer and controller at ``rate``), holding
  both joints at 0, and fits sinusoids at the two frequencies: the disturbance's share of the
  measured angle (what S predicts) and the noise's share of the true angle (what T predicts).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_common.loop import observer_controller_law, run_loop

from . import joint_designs as design, loop_analysis as analysis
from .configuration import LoopSettings, build_linear_controller, build_observer
from .model import ServoModel

DISTURBANCE_FREQUENCY = 0.5  # rad/s (report 5.4.2)
NOISE_FREQUENCY = 50.0  # rad/s (report 5.4.2)


@dataclass(frozen=True)
class Attenuation:
    """Fractions of the injected amplitudes that reach the output (1 = none rejected)."""

    disturbance: float  # at the disturbance frequency, in the measured angle (S)
    noise: float  # at the noise frequency, in the true angle (T)


def sine_amplitude(t: np.ndarray, x: np.ndarray, omega: float) -> float:
    """Return the amplitude of the component of ``x`` at ``omega`` [rad/s].

    Least squares with an offset and a trend (the detrending of report 4.4.2); ``t`` should span
    whole periods.
    """
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), t - t.mean()])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


def predicted(controller: str, observer: str, model: ServoModel | None = None) -> Attenuation:
    """Return |S(j 0.5)| and |T(j 50)| of the report's continuous design.

    The design of ``controller`` + ``observer``.
    """
    model = model or ServoModel()
    if controller == "pv":
        d = design.design_pv(0.3, 0.2, model)
        loop = analysis.pv_open_loop(model, d.kp, d.kv, filter_cutoff=50.0, filter_damping=0.9)
    else:
        settings = LoopSettings(controller=controller, observer=observer, models=(model, model))
        ctrl = build_linear_controller(settings)
        kx, ki = ctrl.kx[0], float(ctrl.ki[0])
        if observer == "derivative":
            loop = analysis.state_feedback_open_loop(model, kx, ki, derivative_cutoff=50.0)
        elif observer == "kalman":
            gain = design.design_kalman(50.0, 0.1, model).gain
            loop = analysis.state_feedback_open_loop(model, kx, ki, observer_gain=gain)
        else:
            gain = design.design_luenberger_place((-400.0, -100.0), model).gain
            loop = analysis.state_feedback_open_loop(model, kx, ki, observer_gain=gain)
    s, t = analysis.sensitivity_functions(loop)
    return Attenuation(float(analysis.gain_at(s, DISTURBANCE_FREQUENCY)),
                       float(analysis.gain_at(t, NOISE_FREQUENCY)))


def measured(controller: str, observer: str, amplitude: float = 0.02, rate: float = 1000.0,
             periods: int = 2, seed: int = 0, dead_zone_compensation: float = 0.0,
             observer_params: dict | None = None) -> Attenuation:
    """Run the loop on the simulated bench with the 5.4.2 disturbance and noise; fit the shares.

    The dead-zone compensation is off by default, as in the report's experiment: it switches
    with the sign of an error that the noise keeps crossing, and so adds a 50 rad/s square wave.
    ``observer_params`` default to the filter :func:`predicted` is for: the Kalman observer with
    the report's single gain (``band_gain`` off; the band gain, a faster observer at low speed,
    lets more of the 50 rad/s noise through).
    """
    from pantograph_sim.disturbance import Disturbance
    from pantograph_sim.plant import PantographPlant, PlantConfig

    dt = 1.0 / rate
    plant = PantographPlant(PlantConfig(seed=seed), dt)
    plant.set_disturbance(Disturbance.report_5_4_2(amplitude=amplitude))
    if observer_params is None:
        observer_params = {"band_gain": False} if observer == "kalman" else {}
    settings = LoopSettings(controller=controller, observer=observer, rate=rate,
                            dead_zone=dead_zone_compensation,
                            observer_params=dict(observer_params))
    ctrl = build_linear_controller(settings)
    obs = build_observer(settings)
    y = plant.measure()
    obs.reset(y)
    ctrl.reset(y, (0.0, 0.0), (0.0, 0.0))
    zero = np.zeros(2)
    steps = int(round(periods * 2 * math.pi / DISTURBANCE_FREQUENCY * rate))
    measured_angle = np.empty(steps)
    true_angle = np.empty(steps)

    def record(k, y, applied, command):
        measured_angle[k] = y[0]
        true_angle[k] = plant.position[0]

    law = observer_controller_law(obs, ctrl, lambda k: (zero, zero, zero))
    run_loop(plant, law, steps, on_tick=record)
    t = dt * np.arange(steps)
    # the disturbance is in the measured angle; S says how much of it stays there
    disturbance_share = sine_amplitude(t, measured_angle, DISTURBANCE_FREQUENCY) / amplitude
    noise_share = sine_amplitude(t, true_angle, NOISE_FREQUENCY) / amplitude
    return Attenuation(disturbance_share, noise_share)
