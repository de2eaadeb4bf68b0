"""The servo model as the control package uses it, and the dead-time predictor (report 4.1-4.5, 6).

The model itself is :class:`pantograph_common.model.JointModel` (here ``ServoModel``): K, tau, d,
friction and limits of one SRV02 joint, its (A, B), python-control forms and the one delayed-ZOH
discretisation with delay states. :class:`DeadTimePredictor` propagates it over the dead time.
"""
from __future__ import annotations

import numpy as np

from pantograph_common.model import (IDENTIFIED, NOMINAL, DelayedDiscreteModel, JointModel,
                                     check_real, delayed_zoh)

__all__ = [
    "ServoModel",
    "DelayedDiscreteModel",
    "NOMINAL_MODEL",
    "IDENTIFIED_MODEL",
    "delayed_zoh",
    "DeadTimePredictor",
]

#: One joint of the plant model (K, tau, d, friction, limits; pantograph_common.model).
ServoModel = JointModel
#: Nominal model from the SRV02 data sheet as printed in report 4.1 (no delay).
NOMINAL_MODEL = NOMINAL
#: Identified model of report 4.3.
IDENTIFIED_MODEL = IDENTIFIED


class DeadTimePredictor:
    """The state of both joints when the next command starts to act on the motors.

    A Smith predictor on the measured voltage history; report 4.3's model.

    The command computed at tick k is applied from tick k+1 (DESIGN section 3) and reaches the
    motor after the plant delay d = n ts + r: over [t_k, t_{k+1+n}) the motor is driven by voltages
    already applied (joint_states ``effort`` of ticks k-n-1 .. k). From the estimate at t_k,
    :meth:`predict` propagates each joint exactly (ZOH, :func:`delayed_zoh`) over those 1 + n
    ticks:

        x(t_{k+1+n}) = Phi^{n+1} x_k + sum_j M_j u_{k-j},   j = 0 .. n+1

    so that a state-feedback law acts on the state its command will meet, and the loop's delay
    is only the tick of computation: the report's designs were made for the delay-free plant
    (6.1-6.3) and lose much of their delay margin to the 10 ms.
    :attr:`lead` [s] is how far ahead each joint is predicted (the reference is to be read there).
    The voltages are the ones really applied, so a command that came late or not at all is
    accounted for. Pure numpy; ``push`` and ``predict`` are hand-written in Python floats (numpy's
    dispatch dominates on 2-vectors, as in the observers).
    """

    def __init__(self, models, ts: float) -> None:
        ts = check_real("ts", ts, low=0.0, low_open=True)
        self.ts = ts
        self._phi, self._m, self._n = [], [], []
        for model, m in zip(models, self._m_arrays(models, ts)):
            dm = model.delayed(ts, model.delay)
            n = dm.n_delay
            phi = np.linalg.matrix_power(dm.phi, n + 1)
            self._phi.append(tuple(float(v) for v in phi.ravel()))
            self._m.append((tuple(m[0]), tuple(m[1])))
            self._n.append(n)
        self.lead = tuple((n + 1) * ts for n in self._n)
        #: per joint, the change of the prediction per volt added to every voltage in the window
        #: (an input disturbance estimate, the MPC's): sum of M_j [rad/V, rad/s/V]
        self.input_offset_gain = tuple((float(m[0].sum()), float(m[1].sum()))
                                       for m in self._m_arrays(models, ts))
        # applied voltages, newest first (one row more than the prediction reads: the MPC's
        # estimator propagates the tick that just ended from it)
        self._hist = [[0.0, 0.0] for _ in range(max(self._n) + 3)]

    @staticmethod
    def _m_arrays(models, ts: float) -> list[np.ndarray]:
        """Per joint the (2, n + 2) weights M of the voltages u_{k-j}, j = 0 .. n+1."""
        out = []
        for model in models:
            dm = model.delayed(ts, model.delay)
            n = dm.n_delay
            m = np.zeros((2, n + 2))
            # step i (t_{k+i} -> t_{k+i+1}) is driven by u_{k+i-n}, u_{k+i-n-1}
            for i in range(n + 1):
                power = np.linalg.matrix_power(dm.phi, n - i)
                m[:, n - i] += (power @ dm.gamma0)[:, 0]
                m[:, n - i + 1] += (power @ dm.gamma1)[:, 0]
            out.append(m)
        return out

    @property
    def history(self) -> list[list[float]]:
        """The applied voltages, newest first (rows [A, B], V); read only."""
        return self._hist

    def reset(self, applied=(0.0, 0.0)) -> None:
        """Every voltage in flight ``applied`` (V)."""
        a, b = float(applied[0]), float(applied[1])
        for row in self._hist:
            row[0], row[1] = a, b

    def push(self, applied, ticks: int = 1) -> None:
        """Record the voltage applied at this tick (V), ``ticks`` driver ticks after the last push.

        The ticks between took the last voltage held: their joint_states were lost.
        """
        hist = self._hist
        last = hist[0]
        for _ in range(max(1, int(ticks)) - 1):
            hist.insert(0, [last[0], last[1]])
        hist.insert(0, [float(applied[0]), float(applied[1])])
        del hist[max(self._n) + 3:]

    def predict(self, position, velocity) -> tuple[list[float], list[float]]:
        """(position, velocity) of both joints ``lead`` ahead of the estimate (rad, rad/s)."""
        pos, vel = [0.0, 0.0], [0.0, 0.0]
        hist = self._hist
        for j in range(2):
            p00, p01, p10, p11 = self._phi[j]
            m0, m1 = self._m[j]
            x0, x1 = float(position[j]), float(velocity[j])
            s0 = p00 * x0 + p01 * x1
            s1 = p10 * x0 + p11 * x1
            for i in range(len(m0)):
                u = hist[i][j]
                s0 += m0[i] * u
                s1 += m1[i] * u
            pos[j], vel[j] = s0, s1
        return pos, vel
