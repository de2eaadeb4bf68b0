"""The controllers' per-tick code (Python floats per joint) against a plain numpy reference.

``controller_base._Base.compute`` and the laws are hand-written in floats for speed.  The reference
here is the vectorised form of the same laws (report 5.1, 5.2, 6), written from the documented
behaviour: feed-forward, dead-zone compensation, bumpless reset (decaying offset or integrator
preset), saturation flags and the three anti-windup rules.  Both run on the same random input
sequence (thousands of ticks, bumpless resets mid-run, often saturated, errors around the dead-zone
threshold) and must agree to 1e-12.
"""
import array
import math

import numpy as np
import pytest

from pantograph_control.controllers import (PController, PVController, StateFeedbackController,
                                            make_controller)
from pantograph_control.model import ServoModel

TS = 0.001
MODELS = (ServoModel(), ServoModel(gain=1.50, time_constant=0.045, delay=0.0105))
TOL = 1e-12


class Reference:
    """u[k] of a P / PV / state-feedback controller in numpy on (2,) arrays (same parameters)."""

    def __init__(self, c):
        self.c = c
        self.kind = ("sf" if isinstance(c, StateFeedbackController)
                     else ("pv" if isinstance(c, PVController) else "p"))
        self.decay = (math.exp(-c.ts / c.bumpless_time_constant)
                      if c.bumpless_time_constant > 0 else 0.0)
        self.pending = None
        self.offset = np.zeros(2)
        self.xi = np.zeros(2)

    def reset(self, last_command, position):
        self.pending = np.clip(np.asarray(last_command, float), -self.c.voltage_limit,
                               self.c.voltage_limit)
        self.offset = np.zeros(2)
        self.xi = np.zeros(2)
        self.previous = (np.asarray(position, float), np.zeros(2))  # reference and its velocity

    def absorb_jump(self, r, rv):
        """Error mode: a reference jump beyond reference_jump goes into the integrator."""
        c = self.c
        prev_r, prev_rv = self.previous
        self.previous = (r, rv)
        if self.kind != "sf" or c.reference_mode != "error" or c.reference_jump <= 0.0:
            return
        jump = r - (prev_r + c.ts * prev_rv)
        self.xi = self.xi + np.where(np.abs(jump) > c.reference_jump,
                                     c.kx[:, 0] * jump / c.ki, 0.0)

    def compute(self, r, rv, ra, y, v, lv=None, la=None):
        """Return the law's outputs on numpy arrays.

        ``lv``, ``la``: the reference's velocity and acceleration when the command acts (None:
        carried forward over the lead from now).
        """
        c = self.c
        r, rv, ra, y, v = (np.asarray(a, float) for a in (r, rv, ra, y, v))
        self.absorb_jump(r, rv)
        e = r - y
        vel_term = (rv - v) if c.feedforward else -v
        if self.kind == "p":
            u = c.kp * e
        elif self.kind == "pv":
            u = c.kp * e + vel_term * c.kv
        elif c.reference_mode == "integral":
            u = -(c.kx[:, 0] * y + c.kx[:, 1] * v) - c.ki * self.xi
        else:
            u = (c.kx[:, 0] * e + vel_term * c.kx[:, 1]) - c.ki * self.xi
        if c.feedforward:
            lead = c.feedforward_lead
            if lv is None:
                lv, la = rv + ra * lead, ra
            lv, la = np.asarray(lv, float), np.asarray(la, float)
            u = u + (c.tau * la + lv) / c.gain_k
            if c.friction is not None:  # friction at the estimated velocity carried over the lead,
                # in the direction of the reference's velocity then while that is not 0
                from pantograph_control.controllers import TRACKING_DIRECTION_SMOOTHING

                w, q = v + (lv - rv), lv
                u = u + np.where(q == 0.0, c.friction.voltage(w),
                                 c.friction.toward(w, q, TRACKING_DIRECTION_SMOOTHING))
        dz = c.dead_zone
        if self.pending is not None:
            target, self.pending = self.pending, None
            on = (dz > 0.0) & (np.abs(e) > c.dead_zone_threshold) & (np.abs(target) >= dz)
            comp = np.where(on, np.sign(target) * dz, 0.0)
            goal = target - comp
            if self.kind == "sf":  # the integrator takes the jump: first output = last command
                self.xi = self.xi + (u - goal) / c.ki
                u = goal
            else:  # a decaying offset takes it
                self.offset = goal - u if self.decay > 0.0 else np.zeros(2)
                u = u + self.offset
            u = u + comp
        else:
            u = u + self.offset
            if dz > 0.0:
                u = u + np.where(np.abs(e) > c.dead_zone_threshold, np.sign(u) * dz, 0.0)
        self.offset = self.offset * self.decay
        if np.abs(self.offset).sum() < 1e-12:
            self.offset = np.zeros(2)
        lim = c.voltage_limit
        saturated = np.abs(u) > lim
        u_sat = np.clip(u, -lim, lim)
        if self.kind == "sf":
            # the deadband at a set point, or the one while the reference moves (velocity or
            # acceleration)
            db = np.where((rv != 0.0) | (ra != 0.0), c.integrator_deadband_tracking,
                          c.integrator_deadband)
            ei = np.where(np.abs(e) < db, 0.0, e)
            if c.anti_windup == "conditional":
                ei = np.where(saturated & ((-c.ki * ei) * u > 0.0), 0.0, ei)
                self.xi = self.xi + ei * c.ts
            elif c.anti_windup == "back_calculation":
                self.xi = self.xi + (ei - (u_sat - u) * c.back_calculation_gain / c.ki) * c.ts
            else:
                self.xi = self.xi + ei * c.ts
        return u_sat, saturated, u, e


def run_against_reference(ctrl, steps=2000, seed=0):
    """Max |difference| over command, unclamped output, error and integrator; saturated ticks."""
    rng = np.random.default_rng(seed)
    ref = Reference(ctrl)
    worst = 0.0
    n_sat = n_reset = 0
    for k in range(steps):
        if k % 500 == 0:  # bumpless start / switch mid-run, sometimes from a clipped command
            position, velocity = rng.normal(0.0, 0.2, 2), rng.normal(0.0, 1.0, 2)
            last = rng.uniform(-1.5, 1.5, 2) * ctrl.voltage_limit
            ctrl.reset(position, velocity, last)
            ref.reset(last, position)
            n_reset += 1
        r = rng.normal(0.0, 0.3, 2)
        # errors from well inside the dead-zone threshold (0.005 rad) to large ones
        y = r - rng.normal(0.0, 1.0, 2) * 10.0 ** rng.uniform(-4.0, 0.0, 2)
        rv, ra, v = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 20.0, 2), rng.normal(0.0, 2.0, 2)
        # a set point on both joints (no reference velocity or acceleration), or on A alone
        if k % 3 == 0:
            rv[:], ra[:] = 0.0, 0.0
        elif k % 7 == 1:
            rv[0], ra[0] = 0.0, 0.0
        lead = ()
        if k % 4 == 2:  # the reference when the command acts, from the caller
            lead = (rng.normal(0.0, 2.0, 2), rng.normal(0.0, 20.0, 2))
            if k % 8 == 2:
                lead[0][1] = 0.0  # at rest then (the friction's static branch)
        u = ctrl.compute(r, rv, ra, y, v, *lead)
        u_ref, sat_ref, unsat_ref, e_ref = ref.compute(r, rv, ra, y, v, *lead)
        np.testing.assert_array_equal(ctrl.saturated, sat_ref)
        n_sat += int(sat_ref.any())
        diffs = [np.abs(u - u_ref).max(), np.abs(ctrl.unsaturated - unsat_ref).max(),
                 np.abs(ctrl.error - e_ref).max()]
        if isinstance(ctrl, StateFeedbackController):
            diffs.append(np.abs(ctrl.integrator - ref.xi).max())
        worst = max(worst, *diffs)
    return worst, n_sat, n_reset


COMMON = dict(voltage_limit=4.0, dead_zone_threshold=0.005)


def _cases():
    for dz in (0.0, 0.2):
        for ff in (False, True):
            yield f"p dz={dz} ff={ff}", lambda dz=dz, ff=ff: PController(
                [10.0, 7.5], TS, MODELS, feedforward=ff, dead_zone=dz, **COMMON)
            yield f"pv dz={dz} ff={ff}", lambda dz=dz, ff=ff: PVController(
                [15.46, 12.0], [0.535, 0.41], TS, MODELS, feedforward=ff, dead_zone=dz, **COMMON)
    from pantograph_control.friction import FrictionCompensation
    for kind in ("pv", "sf"):
        yield f"{kind} ff lead + friction", lambda kind=kind: (
            PVController([15.46, 12.0], [0.535, 0.41], TS, MODELS, feedforward=True, dead_zone=0.2,
                         feedforward_lead=[0.011, 0.0115], friction=FrictionCompensation(0.25,
                                                                                         0.05),
                         **COMMON)
            if kind == "pv" else
            StateFeedbackController([[117.6, 2.70], [50.1, 1.59]], [-1170.7, -344.9], TS, MODELS,
                                    reference_mode="error", feedforward=True, dead_zone=0.2,
                                    feedforward_lead=0.011,
                                    friction=FrictionCompensation(), **COMMON))
    yield "pv no bumpless offset", lambda: PVController(15.46, 0.535, TS,
                                                        bumpless_time_constant=0.0,
                                                        dead_zone=0.2, **COMMON)
    for aw in ("conditional", "back_calculation", "none"):
        for mode, ff in (("integral", False), ("error", False), ("error", True)):
            for db, dbt in ((0.0, None), (0.003, None), (0.003, 0.0), (0.0, 0.002)):
                yield (f"sf {aw} {mode} ff={ff} db={db} dbt={dbt}",
                       lambda aw=aw, mode=mode, ff=ff, db=db, dbt=dbt: StateFeedbackController(
                           [[117.64, 2.7035], [95.0, 2.1]], [-1170.7, -900.0], TS, MODELS,
                           reference_mode=mode, anti_windup=aw, feedforward=ff,
                           integrator_deadband=db, integrator_deadband_tracking=dbt,
                           dead_zone=0.2, **COMMON))
    # the factory designs as the nodes build them (report defaults, stiction handling on)
    for name in ("state_feedback_place", "state_feedback_lq"):
        yield f"{name} (factory)", lambda name=name: make_controller(
            name, {"feedforward": True, "reference_mode": "error", "voltage_limit": 4.0}, MODELS,
            1000.0, observer="kalman")
    yield "p (factory)", lambda: make_controller("p", {"voltage_limit": 4.0}, MODELS)


CASES = list(_cases())


@pytest.mark.parametrize("make", [m for _, m in CASES], ids=[n for n, _ in CASES])
def test_float_code_equals_numpy_reference(make):
    ctrl = make()
    worst, n_sat, n_reset = run_against_reference(ctrl)
    assert worst <= TOL, f"float code differs from the numpy reference by {worst:.3g}"
    assert n_sat > 100 and n_reset >= 4  # the sequence does exercise saturation and resets


def test_input_types_give_the_same_command():
    """ndarray, list, tuple, array('d'), float32 arrays and scalars are read as before."""
    base = StateFeedbackController([19.25, 0.6376], -95.12, TS, reference_mode="error",
                                   feedforward=True, dead_zone=0.15)
    others = [StateFeedbackController([19.25, 0.6376], -95.12, TS, reference_mode="error",
                                      feedforward=True, dead_zone=0.15) for _ in range(5)]
    rng = np.random.default_rng(3)
    for _ in range(200):
        vals = [rng.normal(0.0, 0.5, 2) for _ in range(5)]
        vals[2] = np.full(2, 0.7)  # a scalar reference acceleration below
        u = base.compute(*vals).copy()
        forms = [
            [v.tolist() for v in vals],
            [tuple(v.tolist()) for v in vals],
            [array.array("d", v.tolist()) for v in vals],
            [vals[0], vals[1], 0.7, vals[3], vals[4]],
            [vals[0], vals[1], np.float64(0.7), vals[3], [np.float64(vals[4][0]),
                                                          float(vals[4][1])]],
        ]
        for ctrl, form in zip(others, forms):
            np.testing.assert_array_equal(ctrl.compute(*form), u)
    f32 = PController(10.0, TS)
    np.testing.assert_array_equal(f32.compute(np.float32([0.25, -0.5]), 0.0, 0.0, (0, 0), 0.0),
                                  10.0 * np.float32([0.25, -0.5]).astype(float))


def test_bad_inputs_are_named_in_argument_order_and_change_nothing():
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS)
    c.compute((0.1, 0.1), (0, 0), (0, 0), (0.0, 0.0), (0, 0))
    xi, last = c.integrator.copy(), c.last_command.copy()
    z = (0.0, 0.0)
    # a shape error wins over an earlier non-finite value (shapes are checked first)
    with pytest.raises(ValueError, match=r"^velocity must have shape \(2,\)"):
        c.compute((math.nan, 0.0), z, z, z, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match=r"^ref_velocity must be finite, got \[0.0, inf\]"):
        c.compute(z, (0.0, math.inf), z, (math.nan, 0.0), z)
    with pytest.raises(ValueError, match=r"^position must have shape"):
        c.compute(z, z, z, np.zeros((2, 1)), z)
    with pytest.raises(ValueError, match=r"^ref_acceleration must have shape"):
        c.compute(z, z, "ab", z, z)
    with pytest.raises(ValueError, match=r"^ref_position must be finite, got \[nan, 1.0\]"):
        c.compute([None, 1.0], z, z, z, z)  # numpy reads None as nan, as the array code did
    np.testing.assert_array_equal(c.integrator, xi)
    np.testing.assert_array_equal(c.last_command, last)


def test_gains_are_read_only_and_the_integrator_is_live():
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS)
    for gain in (c.kx, c.ki, c.tau, c.gain_k):
        with pytest.raises(ValueError):
            # cached as floats: an in-place change would be ignored, so it is refused
            gain[0] = 1.0
    c.integrator[:] = [0.01, -0.02]  # the integrator array is the state (read at every call)
    u = c.compute((0.0, 0.0), (0, 0), (0, 0), (0.0, 0.0), (0, 0))
    np.testing.assert_allclose(u, [95.12 * 0.01, -95.12 * 0.02], rtol=1e-15)
    kp = np.array([10.0, 5.0])
    p = PController(kp, TS)
    kp[0] = 1.0  # the caller's array is copied, not aliased
    assert p.kp[0] == 10.0
