"""The observers' per-tick code (Python floats per joint) against the matrix form; lazy imports.

The observers' ``update`` is hand-written in floats on the 2x2 blocks, for speed. The reference
here is the documented matrix form on the interleaved 4-state system, using the observer's own
public matrices (report 6.1-6.3):

* derivative: v = Cd z + Dd y, z <- Ad z + Bd y (a4, b4, c4, d4);
* Luenberger / steady-state Kalman: x- = Phi x + Gamma0 u[k-1-n] + Gamma1 u[k-2-n] with the
  static-friction input rule, x = x- + M (y - C x-) (phi, gamma0, gamma1, m4);
* propagated Kalman: filterpy's KalmanFilter built here from the same matrices.

Random sequences of thousands of ticks with resets mid-run, per-joint models with a fractional
delay, and voltages around the dead zone; agreement to 1e-12.
"""

import numpy as np
import pytest

from pantograph_control.model import ServoModel
from pantograph_control.observers import DerivativeObserver, KalmanObserver, LuenbergerObserver

TS = 0.001
TOL = 1e-12
#: joint B with a 10.5 ms delay: not a whole number of samples (Gamma1 != 0)
FRACTIONAL = (ServoModel(), ServoModel(gain=1.5, time_constant=0.045, delay=0.0105))


class MatrixReference:
    """The model-based update in matrix form (x: [theta_A, theta_B, omega_A, omega_B])."""

    def __init__(self, obs, propagate=False):
        self.o = obs
        self.x = np.zeros(4)
        self.hist = []  # applied voltages, newest last
        self.kf = None
        if propagate:
            from filterpy.kalman import KalmanFilter

            kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=4)
            kf.F, kf.B = obs.phi.copy(), np.hstack([obs.gamma0, obs.gamma1])
            kf.H = np.zeros((2, 4))
            kf.H[0, 0] = kf.H[1, 1] = 1.0
            kf.Q, kf.R = obs.q_discrete.copy(), obs.r_discrete.copy()
            self.kf = kf

    def reset(self, position, velocity):
        self.x = np.concatenate([position, velocity]).astype(float)
        self.hist = [np.zeros(2)] * (self.o.delay_line.n + 2)
        if self.kf is not None:
            self.kf.x = self.x.reshape(4, 1).copy()
            self.kf.P = self.o.p_post.copy()

    def update(self, y, u):
        n = self.o.delay_line.n
        u0, u1 = self.hist[-1 - n].copy(), self.hist[-2 - n].copy()
        # a joint at rest does not respond to a drive inside the dead zone
        if self.o.dead_zone > 0:
            rest = np.abs(self.x[2:]) <= self.o.stiction_velocity
            u0[rest & (np.abs(u0) <= self.o.dead_zone)] = 0.0
            u1[rest & (np.abs(u1) <= self.o.dead_zone)] = 0.0
        if self.kf is not None:
            self.kf.predict(u=np.concatenate([u0, u1]).reshape(4, 1))
            self.kf.update(np.asarray(y, float).reshape(2, 1))
            self.x = self.kf.x[:, 0].copy()
            innovation = self.kf.y[:, 0].copy()
        else:
            pred = self.o.phi @ self.x + self.o.gamma0 @ u0 + self.o.gamma1 @ u1
            innovation = y - pred[:2]
            self.x = pred + self.o.m4 @ innovation
        self.hist.append(np.asarray(u, float).copy())
        return self.x[:2], self.x[2:], innovation


class DerivativeReference:
    def __init__(self, obs):
        self.o = obs

    def reset(self, position, velocity):
        self.z = np.zeros(4)
        for j in range(2):
            self.z[j::2] = self.o._zss * position[j] + self.o._zv * velocity[j]
        self.pos, self.vel = np.array(position, float), np.array(velocity, float)

    def update(self, y, u):
        innovation = y - (self.pos + self.vel * self.o.ts)
        self.vel = self.o.c4 @ self.z + self.o.d4 @ y
        self.z = self.o.a4 @ self.z + self.o.b4 @ y
        self.pos = np.array(y, float)
        return self.pos, self.vel, innovation


def run_against_reference(obs, ref, steps=4000, seed=0):
    rng = np.random.default_rng(seed)
    worst = 0.0
    y = np.zeros(2)
    u = np.zeros(2)
    for k in range(steps):
        if k % 1300 == 0:  # reset (start / switch) mid-run
            position, velocity = rng.normal(0.0, 0.2, 2), rng.normal(0.0, 0.5, 2)
            obs.reset(position, velocity)
            ref.reset(position, velocity)
            y = position.copy()
        # voltages from inside the 0.25 V dead zone to several volts; a slowly moving angle
        u = rng.normal(0.0, 1.0, 2) * 10.0 ** rng.uniform(-2.0, 0.7,
                                                          2) if k % 50 < 40 else np.zeros(2)
        y = y + rng.normal(0.0, 2e-4, 2)
        out = obs.update(y, u)
        p_ref, v_ref, i_ref = ref.update(y, u)
        worst = max(worst, np.abs(out.position - p_ref).max(), np.abs(out.velocity - v_ref).max(),
                    np.abs(out.innovation - i_ref).max())
    return worst


CASES = {
    "derivative tustin": lambda: (lambda o: (o, DerivativeReference(o)))(DerivativeObserver(TS)),
    "derivative zoh":
        lambda: (lambda o: (o, DerivativeReference(o)))(DerivativeObserver(TS, 80.0, 0.7, "zoh")),
    "luenberger": lambda: (lambda o: (o, MatrixReference(o)))(LuenbergerObserver(TS)),
    "luenberger dead zone, per-joint fractional delay":
        lambda: (lambda o: (o, MatrixReference(o)))(
            LuenbergerObserver(TS, FRACTIONAL, dead_zone=0.25)),
    "kalman steady state, dead zone": lambda: (lambda o: (o, MatrixReference(o)))(
        KalmanObserver(TS, steady_state=True, dead_zone=0.25)),
    "kalman steady state, dead zone, per-joint fractional delay":
        lambda: (lambda o: (o, MatrixReference(o)))(
            KalmanObserver(TS, FRACTIONAL, steady_state=True, dead_zone=0.25)),
    "kalman filterpy, dead zone, per-joint fractional delay":
        lambda: (lambda o: (o, MatrixReference(o, True)))(
            KalmanObserver(TS, FRACTIONAL, steady_state=False, dead_zone=0.25, q=80.0, r=0.05)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_float_update_equals_matrix_form(name):
    obs, ref = CASES[name]()
    worst = run_against_reference(obs, ref)
    assert worst <= TOL, f"{name}: float update differs from the matrix form by {worst:.3g}"


def test_input_forms_and_errors_of_update():
    import array

    a, b = KalmanObserver(TS, steady_state=True), KalmanObserver(TS, steady_state=True)
    for o in (a, b):
        o.reset((0.1, -0.1))
    rng = np.random.default_rng(5)
    for _ in range(100):
        y, u = rng.normal(0.0, 0.1, 2), rng.normal(0.0, 1.0, 2)
        pa = a.update(y, u).position.copy()
        pb = b.update(array.array("d", y.tolist()), u.tolist()).position
        np.testing.assert_array_equal(pa, pb)
    x = a.output.position.copy()
    with pytest.raises(ValueError, match=r"^measured_position must have shape"):
        a.update((0.1, 0.2, 0.3), (0.0, 0.0))
    with pytest.raises(ValueError, match=r"^applied_voltage must be finite"):
        a.update((0.1, 0.2), (np.inf, 0.0))
    with pytest.raises(ValueError, match=r"^measured_position must be finite"):
        a.update((np.nan, 0.2), (np.inf, 0.0))
    np.testing.assert_array_equal(a.output.position, x)


def test_default_observer_does_not_load_python_control_scipy_signal_or_filterpy(fresh_python):
    """The observer node's run-time path (configuration -> default Kalman) stays light.

    Steady state: python-control (+ matplotlib), scipy.signal and filterpy are imported only where
    needed.
    """
    code = (
        "import sys, json\n"
        "from pantograph_control.configuration import LoopSettings, build_observer\n"
        "build_observer(LoopSettings())\n"
        "heavy = ['control', 'matplotlib', 'scipy.signal', 'scipy.optimize', 'filterpy']\n"
        "before = [m for m in heavy if m in sys.modules]\n"
        "from pantograph_control.observers import DerivativeObserver, KalmanObserver\n"
        "DerivativeObserver(0.001)\n"
        "KalmanObserver(0.001, steady_state=False)\n"
        "print(json.dumps({'default': before, 'after': [m for m in heavy if m in sys.modules]}))\n"
    )
    loaded = fresh_python(code)
    assert loaded["default"] == []
    # the derivative observer discretises with design_numerics (no scipy.signal any more); filterpy
    # is imported where it is needed, by the propagated Kalman filter
    assert "scipy.signal" not in loaded["after"] and "control" not in loaded["after"]
    assert "filterpy" in loaded["after"]
