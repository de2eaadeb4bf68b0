"""Pure-Python plant model of the 2-DOF pantograph's two SRV02 servos (no ROS import).

Report sections 4.1-4.5 (model, identification, dead zone, validation), 5.4.1 (static friction),
5.4.2 (disturbance and noise); DESIGN section 5. Units: rad, rad/s, V, s. Its configuration is
:class:`~pantograph_sim.plant_config.PlantConfig` (re-exported here).

Each servo is G(s) = K e^{-d s} / (s (tau s + 1)) from the voltage at the motor terminals to the
load-shaft angle, simulated exactly for a zero-order-held command (matrix exponential), with

* input delay d (a command history; a delay that is not a multiple of dt splits the step),
* amplifier saturation |V| <= voltage_limit,
* static friction / dead zone and a Stribeck friction branch with exact stop detection
  (see :mod:`pantograph_sim.motor`),
* optional gain asymmetry (4.4.2), coupling between the motors (Table 4), configuration-dependent
  tau (Table 3),
* a 4096-count encoder (quantised to 2 pi / 4096 rad = 0.0879 deg), Gaussian measurement noise,
* injected disturbances (:class:`~pantograph_sim.disturbance.Disturbance`).

The command convention is that of a zero-order hold: ``step(u)`` holds ``u`` at the amplifier input
over [t, t + dt); the motor sees it delayed by d.
"""

from __future__ import annotations

import math
import os
from collections import deque
from typing import Any

import numpy as np

from pantograph_common.model import JointModel, check_real as _check_real, split_delay, zoh

from .disturbance import Disturbance, Sinusoid, sum_sines
from .motor import (STUCK, MotorConstants, MotorParameters, advance,
                    identified_motor_parameters, initial_mode, nominal_motor_parameters)
from .open_loop import simulate_open_loop
from .plant_config import ENCODER_RESOLUTION, TAU_REDUCTION_AT_LIMIT, PlantConfig, _parse_pair

__all__ = [
    "MotorParameters",
    "PlantConfig",
    "PantographPlant",
    "Disturbance",
    "Sinusoid",
    "simulate_open_loop",
    "nominal_motor_parameters",
    "identified_motor_parameters",
    "TAU_REDUCTION_AT_LIMIT",
    "ENCODER_RESOLUTION",
]


_NOISE_BLOCK = 1024  # measurement-noise samples drawn per block (counter-based, see _noise_at)

# the compiled per-tick kernel (_cplant.c), built by setup.py; the Python code is the reference
try:
    from . import _cplant
except ImportError:  # a source tree without the build: the reference only
    _cplant = None


def compiled_core_available() -> bool:
    """Whether the compiled plant kernel is built and not switched off.

    ``PANTOGRAPH_PURE_PYTHON_CORE=1`` in the environment selects the Python reference everywhere.
    """
    return _cplant is not None and os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") in ("", "0")


class PantographPlant:
    """Simulation of both servos of the pantograph (report 4, 5.4.1, 5.4.2).

    Args:
        config: plant configuration (default ``PlantConfig()``: the bench).
        dt: step [s] over which each command is held (zero-order hold), > 0.
        compiled: run ``step``/``measure`` in the compiled kernel (``_cplant.c``: the same
            arithmetic on the coefficients computed here, bit for bit); None (default) = when it is
            built and ``PANTOGRAPH_PURE_PYTHON_CORE`` is not set; False = the Python reference.

    State after construction: both motors at rest at angle 0, time 0, command history 0 V.
    """

    _core = None  # the compiled kernel (holds the dynamic state while attached)

    def __init__(self, config: PlantConfig | None = None, dt: float = 0.001,
                 compiled: bool | None = None) -> None:
        cfg = PlantConfig() if config is None else config
        if not isinstance(cfg, PlantConfig):
            raise ValueError(f"config must be a PlantConfig, got {cfg!r}")
        dt = _check_real("dt", dt, low=0.0, high=10.0, low_open=True)
        self._config = cfg
        self._dt = dt
        self._ca = MotorConstants(cfg.motor_a)
        self._cb = MotorConstants(cfg.motor_b)
        self._lim_a = cfg.motor_a.voltage_limit
        self._lim_b = cfg.motor_b.voltage_limit
        self._ma, self._fa = split_delay(cfg.motor_a.delay, dt)
        self._mb, self._fb = split_delay(cfg.motor_b.delay, dt)
        self._coupling = cfg.coupling
        self._cfg_tau = cfg.configuration_dependent_tau and cfg.tau_reduction_at_limit > 0.0
        self._tau_r = cfg.tau_reduction_at_limit
        self._inv_lim2 = 1.0 / cfg.limit_angle ** 2
        self._res = cfg.encoder_resolution
        self._quantise = cfg.quantise
        # Exact ZOH coefficients for the fixed-tau case, from the matrix exponential.
        self._coef_cache: dict[tuple[float, float], tuple[float, float]] = {}
        # Sub-steps from the delay split: (start offset, length, old-command flag a, b,
        # precomputed ZOH coefficients a, b or None when tau varies with the configuration).
        cuts = sorted({0.0, self._fa * dt, self._fb * dt, dt})
        self._base_schedule = self._schedule_from_cuts(cuts)
        self._disturbance = Disturbance()
        self._dist_has_input = False
        self._dist_t0 = 0.0
        self._noise_std = cfg.measurement_noise_std
        self.reset()
        if compiled is None:
            compiled = compiled_core_available()
        if compiled:
            if _cplant is None:
                raise RuntimeError("the compiled plant kernel (pantograph_sim._cplant) is not "
                                   "built")
            self._attach_core()

    # ------------------------------------------------------------------ compiled kernel
    @property
    def compiled(self) -> bool:
        """Whether ``step``/``measure`` run in the compiled kernel."""
        return self._core is not None

    def _core_coefficients(self) -> tuple:
        """Everything the kernel evaluates, computed here (one model: no constant lives in C)."""
        def motor(c: MotorConstants) -> tuple:
            return (c.k_pos, c.k_neg, c.v_static, c.v_kinetic, c.w_s, c.slope, c.tau0)

        return (self._dt, self._lim_a, self._lim_b, self._coupling, self._cfg_tau, self._tau_r,
                self._inv_lim2, self._res, self._quantise, self._ma, self._mb, motor(self._ca),
                motor(self._cb), self._base_schedule)

    def _attach_core(self) -> None:
        core = _cplant.PlantCore(self, self._core_coefficients())
        self._core = core
        self._push()
        self._push_disturbance()
        self.step = core.step  # instance attributes: the per-tick calls go straight to C
        self.measure = core.measure

    def use_reference(self) -> None:
        """Detach the compiled kernel (its state carried over).

        From now on the Python reference runs.
        """
        if self._core is not None:
            self._pull()
            self._core = None
            del self.step, self.measure

    def _push(self) -> None:
        """Python state -> kernel (after reset / zero_encoders)."""
        if self._core is not None:
            self._core.set_state(self._tha, self._wa, self._mode_a, self._sg_a, self._thb,
                                 self._wb,
                                 self._mode_b, self._sg_b, self._k, self._offset_a, self._offset_b,
                                 list(self._hist_a), list(self._hist_b))

    def _pull(self) -> None:
        """Kernel state -> Python attributes (before anything but step/measure reads them)."""
        if self._core is not None:
            (self._tha, self._wa, self._mode_a, self._sg_a, self._thb, self._wb, self._mode_b,
             self._sg_b, self._k, self._offset_a, self._offset_b, ha, hb) = self._core.get_state()
            self._hist_a = deque(ha, maxlen=self._ma + 2)
            self._hist_b = deque(hb, maxlen=self._mb + 2)

    def _push_disturbance(self) -> None:
        if self._core is not None:
            d = self._disturbance

            def sines(ss: tuple) -> list:
                return [(x.frequency, x.amplitude[0], x.amplitude[1], x.phase[0],
                         x.phase[1]) for x in ss]

            self._core.set_disturbance(self._dist_has_input, self._dist_t0, d.input_step_time,
                                       d.input_step[0], d.input_step[1], sines(d.input_sines),
                                       sines(d.output_sines), sines(d.measurement_sines),
                                       self._noise_std)

    def _parse_voltage(self, voltage: Any) -> tuple[float, float]:
        """Take the kernel's slow path for an unusual ``voltage``.

        The reference's parser and errors.
        """
        return _parse_pair("voltage", voltage)

    # ------------------------------------------------------------------ configuration helpers
    def _schedule_from_cuts(self, cuts: list[float]) -> list[tuple[Any, ...]]:
        fa, fb = self._fa * self._dt, self._fb * self._dt
        out = []
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            h = s1 - s0
            if h <= 0.0:
                continue
            if self._cfg_tau:
                fca = fcb = None
            else:
                fca = self._fast_coeffs(self._ca.tau0, h)
                fcb = self._fast_coeffs(self._cb.tau0, h)
            out.append((s0, h, s0 < fa, s0 < fb, fca, fcb))
        return out

    def _fast_coeffs(self, tau: float, h: float) -> tuple[float, float]:
        """(phi1, phi2) of a = -1/tau over h, extracted from the expm-based ZOH matrices."""
        key = (tau, h)
        c = self._coef_cache.get(key)
        if c is None:
            _, gam = zoh(*JointModel(1.0, tau, 0.0).continuous(), h)
            # Gamma = K [phi2, phi1] / tau with K = 1 (see motor.py): recover phi1, phi2.
            c = (float(gam[1, 0]) * tau, float(gam[0, 0]) * tau)
            if len(self._coef_cache) > 256:
                self._coef_cache.clear()
            self._coef_cache[key] = c
        return c

    # ------------------------------------------------------------------ public API
    @property
    def config(self) -> PlantConfig:
        """The plant configuration."""
        return self._config

    @property
    def dt(self) -> float:
        """Step length [s]."""
        return self._dt

    @property
    def time(self) -> float:
        """Plant time [s] (number of steps since reset times dt)."""
        self._pull()
        return self._k * self._dt

    @property
    def steps(self) -> int:
        """Number of steps since reset."""
        self._pull()
        return self._k

    @property
    def position(self) -> np.ndarray:
        """True load-shaft angles (theta_A, theta_B) [rad]."""
        self._pull()
        return np.array((self._tha, self._thb))

    @property
    def velocity(self) -> np.ndarray:
        """True angular velocities [rad/s]."""
        self._pull()
        return np.array((self._wa, self._wb))

    @property
    def output(self) -> np.ndarray:
        """Plant output y = theta + output disturbance [rad] (unquantised, noise-free; 5.4.2)."""
        self._pull()
        oa, ob = self._output_dist(self.time)
        return np.array((self._tha + oa, self._thb + ob))

    @property
    def applied_voltage(self) -> np.ndarray:
        """Voltage reaching each motor at the end of the last step [V].

        The command delayed by d and saturated (disturbances excluded). 0 before the first command
        has arrived.
        """
        self._pull()
        return np.array((self._hist_a[-1 - self._ma], self._hist_b[-1 - self._mb]))

    @property
    def stuck(self) -> tuple[bool, bool]:
        """Whether each motor is held by static friction (velocity exactly 0)."""
        self._pull()
        return self._mode_a == STUCK, self._mode_b == STUCK

    @property
    def time_constants(self) -> np.ndarray:
        """Tau of each motor [s] in the current configuration (Table 3 if enabled)."""
        self._pull()
        return np.array(self._taus())

    @property
    def disturbance(self) -> Disturbance:
        """The active disturbance description."""
        return self._disturbance

    def _taus(self) -> tuple[float, float]:
        ta, tb = self._ca.tau0, self._cb.tau0
        if self._cfg_tau:
            s = (self._tha * self._tha + self._thb * self._thb) * self._inv_lim2
            f = 1.0 - self._tau_r * (s if s < 1.0 else 1.0)
            return ta * f, tb * f
        return ta, tb

    def reset(self, position: Any = (0.0, 0.0), velocity: Any = (0.0, 0.0),
              seed: int | None = None) -> None:
        """Restart at time 0 with the given angles [rad] and velocities [rad/s].

        The command history is cleared to 0 V, the encoders read ``position`` (no offset), and the
        noise generator restarts from ``seed`` (default: the config's seed), so a reset plant
        repeats its samples. The disturbance is kept; one set without a start time restarts at 0.
        A motor given zero velocity starts at rest (held by static friction).
        """
        p = _parse_pair("position", position)
        v = _parse_pair("velocity", velocity)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self._seed = self._config.seed if seed is None else int(seed)
        self._k = 0
        self._tha, self._thb = p
        self._wa, self._wb = v
        self._mode_a, self._sg_a = initial_mode(self._wa, self._ca)
        self._mode_b, self._sg_b = initial_mode(self._wb, self._cb)
        self._hist_a: deque[float] = deque([0.0] * (self._ma + 2), maxlen=self._ma + 2)
        self._hist_b: deque[float] = deque([0.0] * (self._mb + 2), maxlen=self._mb + 2)
        self._offset_a = self._offset_b = 0.0
        self._noise_block_index = -1
        self._noise_block: list[list[float]] = []
        if self._disturbance.start_time is None:
            self._dist_t0 = 0.0
        if self._core is not None:
            self._push()
            self._push_disturbance()

    def zero_encoders(self) -> None:
        """Set both encoder counts to 0 at the current angles (as HIL set_encoder_counts does)."""
        self._pull()
        self._offset_a, self._offset_b = self._tha, self._thb
        self._push()

    def set_disturbance(self, disturbance: Disturbance | None = None, **fields: Any) -> None:
        """Inject a disturbance: a :class:`Disturbance`, or its fields as keywords.

        Replaces the previous disturbance. A disturbance without ``start_time`` starts now.
        Raises ValueError (state unchanged) on a bad description.
        """
        if disturbance is not None and fields:
            raise ValueError("set_disturbance takes a Disturbance or keyword fields, not both")
        if disturbance is None:
            try:
                disturbance = Disturbance(**fields)
            except TypeError as exc:  # unknown field name
                raise ValueError(f"bad disturbance field: {exc}") from None
        if not isinstance(disturbance, Disturbance):
            raise ValueError(f"disturbance must be a Disturbance, got {disturbance!r}")
        self._pull()
        self._disturbance = disturbance
        self._dist_has_input = disturbance.has_input
        self._dist_t0 = self.time if disturbance.start_time is None else disturbance.start_time
        self._noise_std = math.hypot(self._config.measurement_noise_std, disturbance.noise_std)
        self._push_disturbance()

    def clear_disturbance(self) -> None:
        """Remove every injected disturbance and the extra noise."""
        self.set_disturbance(Disturbance())

    # ------------------------------------------------------------------ stepping
    def step(self, voltage: Any) -> None:
        """Advance by dt holding ``voltage`` (V, shape (2,): servo_a, servo_b) at the amplifier.

        Raises ValueError, leaving the state unchanged, for NaN/inf or a wrong shape.
        """
        va, vb = _parse_pair("voltage", voltage)
        la, lb = self._lim_a, self._lim_b
        va = la if va > la else (-la if va < -la else va)
        vb = lb if vb > lb else (-lb if vb < -lb else vb)
        ha, hb = self._hist_a, self._hist_b
        ha.append(va)
        hb.append(vb)
        ia, ib = -1 - self._ma, -1 - self._mb
        ca, cb = self._ca, self._cb
        c = self._coupling
        t0 = self._k * self._dt
        if self._cfg_tau:
            ta, tb = self._taus()
        else:
            ta, tb = ca.tau0, cb.tau0
        schedule = self._base_schedule
        dist_in = self._dist_has_input and t0 + self._dt > self._dist_t0
        if dist_in:
            schedule = self._schedule_with_disturbance(t0)
        tha, wa, mda, sga = self._tha, self._wa, self._mode_a, self._sg_a
        thb, wb, mdb, sgb = self._thb, self._wb, self._mode_b, self._sg_b
        for s0, h, old_a, old_b, fca, fcb in schedule:
            ua = ha[ia - 1] if old_a else ha[ia]
            ub = hb[ib - 1] if old_b else hb[ib]
            na = ua + c * ub
            nb = ub + c * ua
            if dist_in:
                da, db = self._input_dist(t0 + s0 + 0.5 * h)
                na += da
                nb += db
            tha, wa, mda, sga = advance(tha, wa, mda, sga, na, h, ca, ta, fca)
            thb, wb, mdb, sgb = advance(thb, wb, mdb, sgb, nb, h, cb, tb, fcb)
        self._tha, self._wa, self._mode_a, self._sg_a = tha, wa, mda, sga
        self._thb, self._wb, self._mode_b, self._sg_b = thb, wb, mdb, sgb
        self._k += 1

    def _schedule_with_disturbance(self, t0: float) -> list[tuple[Any, ...]]:
        """Sub-steps split also where the input disturbance switches on (exact for steps)."""
        cuts = {0.0, self._fa * self._dt, self._fb * self._dt, self._dt}
        for tb in (self._dist_t0, self._dist_t0 + self._disturbance.input_step_time):
            if t0 < tb < t0 + self._dt:
                cuts.add(tb - t0)
        return self._schedule_from_cuts(sorted(cuts))

    def _input_dist(self, t: float) -> tuple[float, float]:
        """Return the input disturbance [V] at plant time t.

        Held over a sub-step at its midpoint: exact for steps, error ~ (w h)^2 / 24 of the
        amplitude for a sinusoid of w rad/s.
        """
        d = self._disturbance
        tr = t - self._dist_t0
        if tr < 0.0:
            return 0.0, 0.0
        a = b = 0.0
        if tr >= d.input_step_time:
            a, b = d.input_step
        if d.input_sines:
            sa, sb = sum_sines(d.input_sines, tr)
            a += sa
            b += sb
        return a, b

    def _output_dist(self, t: float) -> tuple[float, float]:
        d = self._disturbance
        if not d.output_sines:
            return 0.0, 0.0
        tr = t - self._dist_t0
        if tr < 0.0:
            return 0.0, 0.0
        return sum_sines(d.output_sines, tr)

    # ------------------------------------------------------------------ measurement
    def _noise_at(self, k: int) -> list[float]:
        """Standard-normal pair for step k: a pure function of (seed, k) (counter-based blocks)."""
        j = k // _NOISE_BLOCK
        if j != self._noise_block_index:
            rng = np.random.default_rng([self._seed, j])
            self._noise_block = rng.standard_normal((_NOISE_BLOCK, 2)).tolist()
            self._noise_block_index = j
        return self._noise_block[k - j * _NOISE_BLOCK]

    def measure(self) -> np.ndarray:
        """Return the encoder angles [rad], shape (2,).

        The plant output (angle relative to the encoder zero plus output disturbance) quantised to
        2 pi / encoder_counts (round to nearest count), plus measurement sinusoids and Gaussian
        noise. Repeatable: the same (seed, step) gives the same value, however often it is called.
        """
        t = self.time
        oa, ob = self._output_dist(t)
        ya = self._tha - self._offset_a + oa
        yb = self._thb - self._offset_b + ob
        if self._quantise:
            r = self._res
            ya = math.floor(ya / r + 0.5) * r
            yb = math.floor(yb / r + 0.5) * r
        d = self._disturbance
        if d.measurement_sines:
            tr = t - self._dist_t0
            if tr >= 0.0:
                ma, mb = sum_sines(d.measurement_sines, tr)
                ya += ma
                yb += mb
        if self._noise_std > 0.0:
            na, nb = self._noise_at(self._k)
            ya += self._noise_std * na
            yb += self._noise_std * nb
        return np.array((ya, yb))
