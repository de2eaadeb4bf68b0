"""The MPC as a controller of the node's loop: multi-rate, previewed, with LQ fallback (report 7).

:class:`MpcRuntime` gives :class:`pantograph_control.mpc.MpcController` the controller interface
the controller node drives every tick (``reset``, ``compute``, ``saturated``): the MPC solves every
``decimation`` ticks of the driver's rate (its own period Ts = decimation / rate) and the command
is held in between, which is what its zero-order-hold model assumes. The computation delay in the
prediction model is one driver period (the command answering tick k acts from tick k+1) and the
plant delay d is the model's. Units: rad, rad/s, V, s.

Reference preview: ``set_preview(times, positions)`` gives the coming joint references (from
``reference/preview``: seconds from the preview's stamp, rad); they are interpolated onto the MPC
grid t_k + (i+1) Ts measured from the preview's stamp. The preview the node holds at tick k was
stamped at an earlier tick (the ik node answers the trajectory generator's reference of the
previous tick), so row i is read at age + (i+1) Ts of the preview, age = ``stamp - preview
stamp`` when both stamps are given, else ``preview_delay`` (default one driver period) plus the
driver ticks since the preview arrived. A preview older than its own horizon is ignored
(constant reference). Without a preview the reference is held constant (as the report's MPC did).

State: the measured angle (joint_states of the tick; the controller node passes it) feeds the
MPC's offset-free estimator (mpc_estimator), which gives the velocity and a constant input
disturbance that the MPC plans around (integral action against the static friction the linear
model lacks). It is corrected every driver tick, with the encoder reading taken as a band of one
count (``encoder_resolution``, :class:`~pantograph_control.mpc_estimator.AppliedVoltageEstimator`).
The observer node's estimate is used when no measurement of the same tick is at hand.

Friction compensation (:class:`FrictionCompensation`, on by default): below the Stribeck
velocity the plant's friction falls from the 0.25 V dead zone (report 4.2.5) to the Coulomb level
as the speed rises; that negative damping makes the linear loop unstable at the velocity
reversals of a path and the joint stick-slips, which a constant disturbance estimate cannot
follow. The command sent is u = u_mpc + V_f(w), V_f the friction curve (sign(w) times static_v
falling linearly to coulomb_v at stribeck_velocity), evaluated at the MPC's *predicted* joint
velocity w at the middle of the interval over which this command acts (t_k + c + d + Ts/2, from
the solution's predicted_velocity), so the friction is cancelled where and when it will act; the
sign is smoothed over |w| < smoothing_velocity. The MPC's delay line and the estimator get the
linear part u - V_f(w), so both keep seeing the friction-free model and the disturbance estimate
only carries what the compensation misses. ``static_v = 0`` turns it off.

Fallback: when a solve fails, returns a non-finite value or exceeds its time budget, the MPC's
delay-aware LQ law (its terminal controller, computed by the same object) answers that tick
instead, along the same preview and with the same disturbance estimate (``lq_tracking_command``;
without friction compensation), ``fallback`` is set, and ``fallbacks`` counts it. When the
estimate itself is unusable the LQ towards the constant reference (or 0 V) answers. The output
is always finite and within the clamp.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from pantograph_common import report

from .joint_designs import DesignError
from .friction import FrictionCompensation, nonneg as _nonneg, without_compensation
from .model import ServoModel
from .mpc import MpcConfig, MpcController
from .mpc_estimator import AppliedVoltageEstimator, tick_config

#: ROS/configure parameter name -> MpcConfig field.
MPC_PARAMETERS = {
    "horizon": "N",
    "solver": "solver",
    "input_rate_weight": "r_rate",
    "tracking_weight": "q_position",
    "velocity_weight": "q_velocity",
    "soft_weight": "slack_linear",
    "output_min": "position_lower",
    "output_max": "position_upper",
    "dead_zone_compensation": "deadzone_compensation_v",
    "time_budget": "time_budget_s",
}

#: ROS/configure parameter name -> FrictionCompensation field (``friction_static`` 0 = off).
FRICTION_PARAMETERS = {
    "friction_static": "static_v",
    "friction_coulomb": "coulomb_v",
    "friction_stribeck_velocity": "stribeck_velocity",
    "friction_smoothing": "smoothing_velocity",
}

#: Other runtime parameters: ``preview_delay`` [s], the assumed age of a preview when it arrives;
#: ``encoder_resolution`` [rad], one count of the encoder (the estimator's reading band; 0 = none).
RUNTIME_PARAMETERS = ("preview_delay", "encoder_resolution")

#: The MPC period the designs were tuned for [s] (report 7.2 ran 50 ms; 5 ms here, N = 20).
MPC_PERIOD = 0.005


def default_mpc_rate(rate: float) -> float:
    """Return the MPC's solve rate [Hz] for a driver ``rate`` [Hz] when none is given.

    The driver rate over the whole number of ticks nearest MPC_PERIOD (200 Hz at 1 kHz, 250 Hz at
    500 Hz).
    """
    return rate / max(1, round(rate * MPC_PERIOD))


#: Most driver ticks one call may stand for (a longer gap of the stamps is a restart, the node's).
MAX_TICK_GAP = 100
#: Sent commands remembered to take the friction compensation out of an applied voltage (the
#: command latency real time brings stays well below this many MPC periods).
SENT_HISTORY = 8


class MpcRuntime:
    """The MPC as a controller of the node's loop (see the module docstring).

    ``rate``: driver rate [Hz]; ``mpc_rate``: solve rate [Hz], a divisor of ``rate`` (None:
    :func:`default_mpc_rate`).
    """

    name = "mpc"
    #: the node passes the measured angle (joint_states of the same tick) as ``position``
    uses_measurement = True

    def __init__(self, models: Sequence[ServoModel], rate: float, mpc_rate: float | None = None,
                 voltage_limit: float = report.VOLTAGE_LIMIT_V,
                 params: Mapping[str, Any] | None = None) -> None:
        if mpc_rate is None:
            mpc_rate = default_mpc_rate(rate)
        if not (
            math.isfinite(rate) and rate > 0 and math.isfinite(mpc_rate) and 0 < mpc_rate <= rate
        ):
            raise DesignError(f"mpc rate must be in (0, {rate}] Hz, got {mpc_rate}")
        decimation = rate / mpc_rate
        if abs(decimation - round(decimation)) > 1e-9:
            raise DesignError(
                f"the driver rate {rate} Hz must be a whole multiple of the MPC rate {mpc_rate} Hz"
            )
        self.decimation = int(round(decimation))
        self.ts = 1.0 / rate
        gain = tuple(m.gain for m in models)
        tau = tuple(m.time_constant for m in models)
        plant_delay = tuple(m.delay for m in models)
        params = dict(params or {})
        resolution = params.pop("encoder_resolution", report.ENCODER_RESOLUTION)
        # the estimator on the driver's ticks, fed with the applied voltages and corrected with
        # every reading; the MPC plans from its prediction over the dead time (whole ticks), so the
        # MPC itself only keeps the sub-tick rest
        try:
            resolution = _nonneg("encoder_resolution", resolution)
            self.estimator = AppliedVoltageEstimator(
                tick_config(gain, tau, plant_delay, self.ts, resolution), tick=self.ts,
                resolution=resolution)
        except (TypeError, ValueError) as exc:
            raise DesignError(f"mpc: {exc}") from None
        mpc_fields: dict[str, Any] = {
            "Ts": self.decimation / rate,
            "gain": gain,
            "tau": tau,
            "input_delay_s": self.estimator.delay_rest,
            "computation_delay_s": 0.0,
            "clamp": float(voltage_limit),
            "position_lower": (None, None),  # no soft box unless asked (report 7.2.3 used one)
            "position_upper": (None, None),
        }
        friction: dict[str, Any] = {}
        self.preview_delay = 1.0 / rate
        accepted = sorted([*MPC_PARAMETERS, *FRICTION_PARAMETERS, *RUNTIME_PARAMETERS])
        for key, value in params.items():
            if key in FRICTION_PARAMETERS:
                friction[FRICTION_PARAMETERS[key]] = value
                continue
            if key == "preview_delay":
                try:
                    self.preview_delay = _nonneg("preview_delay", value)
                except ValueError as exc:
                    raise DesignError(f"mpc: {exc}") from None
                continue
            if key not in MPC_PARAMETERS:
                raise DesignError(
                    f"unknown MPC parameter {key!r}; accepted: {', '.join(accepted)}"
                )
            target = MPC_PARAMETERS[key]
            if target in ("position_lower", "position_upper"):
                value = tuple(
                    None if (v is None or not math.isfinite(v)) else float(v)
                    for v in (value if isinstance(value, (list, tuple)) else (value, value))
                )
            elif target == "N":
                value = int(value)
            mpc_fields[target] = value
        try:
            self.friction = replace(FrictionCompensation(), **friction)
            self.config = MpcConfig(**mpc_fields)
            self.mpc = MpcController(self.config)
        except (TypeError, ValueError) as exc:
            raise DesignError(f"mpc: {exc}") from None
        self.voltage_limit = float(voltage_limit)
        self.saturated = np.zeros(2, dtype=bool)
        self.fallback = False
        self.fallbacks = 0
        self.solves = 0
        self.solve_time = 0.0
        self.last_status = ""
        #: friction compensation added at the last solve [V] (0 on a fallback tick)
        self.friction_voltage = np.zeros(2)
        self._u = np.zeros(2)
        self._u_linear = np.zeros(2)  # command minus friction compensation: what the models see
        self._applied = np.zeros(2)  # linear part of the voltage applied at the last tick [V]
        # recent (command, its friction part)
        self._sent: list[tuple[tuple[float, float], tuple[float, float]]] = []
        self._stamp: float | None = None  # the tick grid's origin [s] (_ticks_since)
        self._done = 0  # driver ticks counted on that grid
        self._since_solve = 0  # driver ticks since the last solve (decimation by stamps)
        self._tick = 0
        self._preview_times: np.ndarray | None = None
        self._preview_positions: np.ndarray | None = None
        self._preview_stamp: float | None = None
        self._ticks_since_preview = 0
        # the preview with one more point (its last step continued to the grid's end), per joint
        # contiguous, and that step's slope: kept from set_preview for _reference_rows
        self._ext_times = np.zeros(0)
        self._ext_positions = np.zeros((2, 0))
        self._ext_slope = (0.0, 0.0)
        cfg = self.config
        # the MPC's state is the one predicted at t_k + lead (the dead time in whole ticks): its
        # rows are the references at t_k + lead + (i+1) Ts, per joint
        self._lead = np.array(self.estimator.prediction_ticks, float) * self.ts
        self._grid = cfg.Ts * np.arange(1, cfg.N + 1)
        self._grid_end = float(self._grid[-1])
        self._lead_max = float(self._lead.max())
        self._lead_j = (float(self._lead[0]), float(self._lead[1]))
        self._prediction_grid = cfg.Ts * np.arange(cfg.N + 1)
        # the command of a solve acts over [rest, rest + Ts) of the prediction: friction taken
        # midway
        self._action_time = np.array([d + 0.5 * cfg.Ts for d in cfg.input_delay_s])
        self._action_time_j = (float(self._action_time[0]), float(self._action_time[1]))

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              last_command: Sequence[float] = (0.0, 0.0)) -> None:
        """Bumpless start: the delay line holds ``last_command``; the next tick solves."""
        self._u[:] = np.clip(
            np.asarray(last_command, float), -self.voltage_limit, self.voltage_limit
        )
        self._u_linear[:] = self._u
        self._applied[:] = self._u
        self._sent.clear()
        self.friction_voltage[:] = 0.0
        self.mpc.reset(self._u)
        self.estimator.reset(np.asarray(position, float), np.asarray(velocity, float), self._u)
        self._stamp = None
        self._since_solve = 0
        self._tick = 0

    def set_preview(
        self, times: np.ndarray, positions: np.ndarray, stamp: float | None = None
    ) -> None:
        """Take the coming references.

        ``times`` (K,) s from the preview's ``stamp`` [s] (finite, increasing), ``positions``
        (K, 2) rad. Without ``stamp`` (or without one in :meth:`compute`) the preview is taken as
        ``preview_delay`` old now and ageing by one driver period per tick.
        """
        times = np.asarray(times, float)
        positions = np.asarray(positions, float)
        if times.ndim != 1 or positions.shape != (times.size, 2) or times.size == 0:
            raise ValueError(f"preview needs times (K,) and positions (K, 2), got {times.shape}"
                             f" and {positions.shape}")
        k = times.size
        if not (np.isfinite(times).all() and np.isfinite(positions).all()) or (
            k > 1 and (times[1:] <= times[:-1]).any()
        ):
            raise ValueError("preview times must be finite and increasing, positions finite")
        if stamp is not None and not math.isfinite(stamp):
            raise ValueError(f"preview stamp must be finite, got {stamp!r}")
        self._preview_times, self._preview_positions = times.copy(), positions.copy()
        self._preview_stamp = None if stamp is None else float(stamp)
        self._ticks_since_preview = 0
        if self._ext_times.size != k + 1:
            self._ext_times = np.empty(k + 1)
            self._ext_positions = np.empty((2, k + 1))
        self._ext_times[:k] = times
        self._ext_positions[:, :k] = positions.T
        if k > 1:
            dt = float(times[-1]) - float(times[-2])
            self._ext_slope = ((float(positions[-1, 0]) - float(positions[-2, 0])) / dt,
                               (float(positions[-1, 1]) - float(positions[-2, 1])) / dt)

    def clear_preview(self) -> None:
        self._preview_times = self._preview_positions = self._preview_stamp = None

    def preview_age(self, stamp: float | None = None) -> float:
        """Age [s] of the held preview at the tick being computed (see the module docstring)."""
        if stamp is not None and self._preview_stamp is not None:
            return float(stamp) - self._preview_stamp
        return self.preview_delay + self._ticks_since_preview * self.ts

    def _reference_rows(self, reference: np.ndarray, stamp: float | None = None) -> np.ndarray:
        """Return the joint references on the MPC grid t_k + (i+1) Ts, (N, 2).

        The constant ``reference`` without a usable preview.
        """
        if self._preview_times is None:
            return reference
        t, p = self._preview_times, self._preview_positions
        age = self.preview_age(stamp)
        if age > t[-1]:  # stale beyond its own horizon: hold the reference
            return reference
        age = max(age, 0.0)  # a stamp a little after the tick's (clock jitter): read it as fresh
        end = self._grid_end + age + self._lead_max
        k = t.size
        t_last = float(t[-1])
        tx, px = self._ext_times, self._ext_positions
        # continue the last step linearly to the grid's end (the preview covers its horizon from
        # its stamp; the grid reaches the age and the dead time beyond)
        if k > 1 and end > t_last:
            for j in range(2):
                px[j, k] = float(p[-1, j]) + (end - t_last) * self._ext_slope[j]
            tx[k] = end
            k += 1
        rows = np.empty((self._grid.size, 2))
        for j in range(2):
            rows[:, j] = np.interp(self._grid + (age + self._lead_j[j]), tx[:k], px[j, :k])
        return rows

    def compute(self, ref_position, ref_velocity, ref_acceleration, position, velocity,
                stamp: float | None = None, applied_voltage=None) -> np.ndarray:
        """Return the command for this tick [V].

        A new solve every ``decimation`` driver ticks (counted by the stamps when given), else the
        hold. ``position``: the measured angles of this tick
        (rad); ``applied_voltage``: the voltage the driver applied at this tick (joint_states
        ``effort``, V), without it the previous command is taken as applied on time; ``stamp`` [s]:
        the tick's time, to count ticks and to age a preview stamped in :meth:`set_preview`.
        """
        ticks = self._ticks_since(stamp)
        applied = self._linear_part(applied_voltage)
        if self._tick > 0:  # to this tick, the ticks between under the voltage applied at the last
            self.estimator.advance(self._applied, applied, ticks)
        else:
            self.estimator.predictor.push(applied)
        self._applied[:] = applied
        self._since_solve += ticks
        if not (self._tick == 0 or self._since_solve >= self.decimation):
            try:  # every reading corrects the estimate (a solve tick's, below)
                self.estimator.correct(position)
            except ValueError:  # no usable reading at this tick: the prediction stands
                pass
        else:
            self._since_solve = 0
            reference = np.asarray(ref_position, float)
            started = time.perf_counter()
            f0 = f1 = 0.0  # friction compensation [V]
            try:
                self.estimator.correct(position)
                disturbance = self.estimator.disturbance
                x0 = self.estimator.predict()
                rows = self._reference_rows(reference, stamp)
                result = self.mpc.solve(x0, self._applied, rows, input_disturbance_v=disturbance)
                u = result.u
                ok = bool(result.success) and math.isfinite(u[0]) and math.isfinite(u[1])
                if ok:
                    if self.friction.enabled:
                        pv, grid = result.predicted_velocity, self._prediction_grid
                        f0 = self.friction.voltage_at(
                            float(np.interp(self._action_time_j[0], grid, pv[:, 0]))
                        )
                        f1 = self.friction.voltage_at(
                            float(np.interp(self._action_time_j[1], grid, pv[:, 1]))
                        )
                else:  # the LQ law along the same preview, with the same disturbance estimate
                    u = self.mpc.lq_tracking_command(x0, rows, input_disturbance_v=disturbance)
                self.last_status = result.status
            except ValueError as exc:  # bad estimate or reference: LQ towards the reference
                ok, self.last_status = False, f"solve refused: {exc}"
                x0 = np.array(
                    [[position[0], velocity[0]], [position[1], velocity[1]]], dtype=float
                )
                u = (
                    self.mpc.lq_command(x0, reference)
                    if np.isfinite(x0).all() and np.isfinite(reference).all()
                    else np.zeros(2)
                )
            if not (math.isfinite(f0) and math.isfinite(f1)):
                f0 = f1 = 0.0
            u0, u1 = float(u[0]) + f0, float(u[1]) + f1
            self.solve_time = time.perf_counter() - started
            self.solves += 1
            self.fallback = not ok
            self.fallbacks += 0 if ok else 1
            lim = self.voltage_limit
            c0, c1 = min(max(u0, -lim), lim), min(max(u1, -lim), lim)  # np.clip's order
            self._u[0], self._u[1] = c0, c1
            self.saturated[0], self.saturated[1] = abs(u0) >= lim - 1e-9, abs(u1) >= lim - 1e-9
            self.friction_voltage[0], self.friction_voltage[1] = f0, f1
            self._u_linear[0], self._u_linear[1] = c0 - f0, c1 - f1
            self._remember((c0, c1), (f0, f1))
        self._tick += 1
        self._ticks_since_preview += 1
        return self._u

    def _ticks_since(self, stamp: float | None) -> int:
        """Return the driver ticks since the last call.

        1 without stamps, else by the stamps (a tick whose estimate was lost counts), at least 1
        and at most MAX_TICK_GAP.

        The ticks are counted as the real-time driver counts its plant's periods (driver_node
        ``_periods_due``): each stamp is rounded on the grid of whole periods from the first stamp
        (``_stamp``), and a tick stands for at least one period; ``_done`` are the periods counted.
        A real-time tick, and its stamp, comes late by a fraction of a period: rounding the
        difference of two successive stamps instead counts a late tick followed by a prompt one as
        2 + 0 -> 1 periods where the driver simulated 2 + 1 or 1 + 1, and the estimator, corrected
        every tick, then runs a tick off the plant. A stamp beyond MAX_TICK_GAP ticks from the
        grid, or before it (the time went back), starts a new grid.
        """
        if stamp is None:
            return 1
        s = float(stamp)
        if self._stamp is None:
            self._stamp, self._done = s, 0
            return 1
        idx = round((s - self._stamp) / self.ts)
        if not -MAX_TICK_GAP <= idx - self._done <= MAX_TICK_GAP:
            self._stamp, self._done = s, 0
            return MAX_TICK_GAP if idx > self._done else 1
        ticks = max(1, idx - self._done)
        self._done += ticks
        return ticks

    def _remember(self, command: tuple[float, float], friction: tuple[float, float]) -> None:
        """Keep the last commands with their friction part (V).

        To take it out of an applied voltage.
        """
        self._sent.append((command, friction))
        del self._sent[:-SENT_HISTORY]

    def _linear_part(self, applied_voltage) -> np.ndarray:
        """Return the applied voltage (V) less the friction compensation it carries.

        :func:`~pantograph_control.friction.without_compensation`; without ``applied_voltage``: the
        last linear command.
        """
        if applied_voltage is None:
            return [float(self._u_linear[0]), float(self._u_linear[1])]
        if (
            isinstance(applied_voltage, np.ndarray)
            and applied_voltage.shape == (2,)
            and applied_voltage.dtype == float
        ):
            applied = (float(applied_voltage[0]), float(applied_voltage[1]))
        else:
            try:
                applied = tuple(
                    float(v) for v in np.array(applied_voltage, dtype=float).reshape(-1)
                )
            except (TypeError, ValueError):
                applied = ()
            if len(applied) != 2:
                return [float(self._u_linear[0]), float(self._u_linear[1])]
        if not (math.isfinite(applied[0]) and math.isfinite(applied[1])):
            return [float(self._u_linear[0]), float(self._u_linear[1])]
        return without_compensation(
            applied, self._sent, (float(self.friction_voltage[0]), float(self.friction_voltage[1]))
        )
