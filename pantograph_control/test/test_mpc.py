"""Tests of the MPC core (report 7).

pantograph_control.mpc, mpc_estimator, and the delay-state model of pantograph_common.model they
use.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from scipy.linalg import solve_discrete_are

from pantograph_common.loop import SubStepped, run_loop
from pantograph_common.model import JointModel
from pantograph_control.mpc import MpcConfig, MpcController, available_solvers
from pantograph_control.mpc_estimator import OffsetFreeEstimator, OffsetFreeEstimatorConfig

K, TAU, D = 1.53, 0.0439, 0.01  # report 4.3
STEP = math.radians(25.0)
BIG_BUDGET = 10.0  # s: no time-budget failures in functional tests (no timing assertions)


def build_delayed_joint_model(gain, tau, ts, dead_time):
    """Return the MPC's prediction model of one joint: delayed ZOH with u[k-1] always kept."""
    return JointModel(gain, tau, 0.0).delayed(ts, dead_time).delay_states(min_buffer=1)


def cfg(**kw) -> MpcConfig:
    kw.setdefault("time_budget_s", BIG_BUDGET)
    return MpcConfig(**kw)


# --------------------------------------------------------------------------- helpers
def continuous_response(x0, u_of_t, t_end, dt=1e-4):
    """Independent reference: lsim of K/(s(tau s+1)) (free of our matrices) on a fine ZOH grid.

    ``u_of_t(t)`` is the voltage reaching the motor at time t (delays already applied).
    """
    sys_ = scipy.signal.StateSpace(
        [[0, 1], [0, -1 / TAU]], [[0], [K / TAU]], [[1, 0], [0, 1]], [[0], [0]]
    )
    t = np.arange(0.0, t_end + dt / 2, dt)
    u = np.array([u_of_t(tt + dt / 2) for tt in t])  # value held over [t, t + dt)
    _, y, _ = scipy.signal.lsim(sys_, u, t, X0=x0, interp=False)
    return t, y


class TinyPlant:
    """Exact-ZOH two-joint plant (sub-step dt) with input delay and a static-friction dead zone.

    At rest (report 4.2.5) a joint stays put while |V| <= dead_zone, and a joint whose speed
    reverses within a sub-step under |V| <= dead_zone stops.
    """

    def __init__(self, dt=0.001, delay=D, dead_zone=0.25):
        a = np.array([[0, 1], [0, -1 / TAU]])
        b = np.array([[0], [K / TAU]])
        sysd = scipy.signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
        self.phi, self.gam = sysd[0], sysd[1][:, 0]
        self.nd = int(round(delay / dt))
        self.dz = dead_zone
        self.x = np.zeros((2, 2))
        self.fifo = [np.zeros(2)] * self.nd

    def step(self, u):
        self.fifo.append(np.asarray(u, dtype=float))
        ua = self.fifo.pop(0)
        for j in range(2):
            x = self.x[j]
            if self.dz > 0 and x[1] == 0.0 and abs(ua[j]) <= self.dz:
                continue
            xn = self.phi @ x + self.gam * ua[j]
            if self.dz > 0 and abs(ua[j]) <= self.dz and xn[1] * x[1] < 0:
                xn[1] = 0.0
            self.x[j] = xn


class Recorder:
    """Record (t, theta) after every plant sub-step of an MPC loop at period ``ts``.

    The plant runs at ``dt``.
    """

    def __init__(self, ts, dt, position=lambda p: p.x[:, 0].copy()):
        self.ts, self.dt, self.sub, self.position = ts, dt, int(round(ts / dt)), position
        self.t, self.th = [], []

    def __call__(self, plant):
        i = len(self.t)
        self.t.append((i // self.sub) * self.ts + (i % self.sub + 1) * self.dt)
        self.th.append(self.position(plant))


def true_state(plant):
    return plant.x.copy()


def run_tiny_step(mpc: MpcController, target, seconds=0.5, plant_dt=0.001, dead_zone=0.25):
    ts = mpc.config.Ts
    rec = Recorder(ts, plant_dt)
    plant = SubStepped(TinyPlant(dt=plant_dt, dead_zone=dead_zone), rec.sub, rec, true_state)
    results = []

    def solve(k, x, u_prev):
        results.append(mpc.solve(x, u_prev, target))
        return results[-1].u

    run_loop(plant, solve, int(round(seconds / ts)), finish=True)  # the loop at the MPC rate
    return np.array(rec.t), np.array(rec.th), results


def step_metrics(t, y, target):
    err = np.abs(y - target)
    out = np.nonzero(err > 0.01 * abs(target))[0]
    settle = t[out[-1] + 1] if out.size else 0.0
    overshoot = max(0.0, (np.max(np.sign(target) * y) - abs(target)) / abs(target))
    tail = t >= t[-1] - 0.1
    return settle, overshoot, math.degrees(abs(np.mean(y[tail]) - target))


# --------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(N=1), "N"),
        (dict(N=2.5), "N"),
        (dict(N=True), "N"),
        (dict(N=3), "too short"),  # 15 ms dead time = 3 samples
        (dict(Ts=0.0), "Ts"),
        (dict(Ts=float("nan")), "Ts"),
        (dict(clamp=-1.0), "clamp"),
        (dict(gain=(1.5, -1.0)), "gain"),
        (dict(tau=(0.04, 0.04, 0.04)), "tau"),
        (dict(input_delay_s=-0.01), "input_delay_s"),
        (dict(computation_delay_s=-1e-3), "computation_delay_s"),
        (dict(q_position=0.0), "q_position"),
        (dict(q_velocity=-1.0), "q_velocity"),
        (dict(r_input=0.0, r_rate=0.0), r"r_input \+ r_rate"),
        (dict(position_lower=(0.6, None), position_upper=(0.5, None)), "position_lower"),
        (dict(position_upper="high"), "position_upper"),
        (dict(slack_linear=0.0, slack_quadratic=0.0), "slack"),
        (dict(slack_quadratic=-1.0), "slack_quadratic"),
        (dict(solver="gurobi"), "solver"),
        (dict(solver_options=[1, 2]), "solver_options"),
        (dict(time_budget_s=0.0), "time_budget_s"),
        (dict(split_joints="yes"), "split_joints"),
        (dict(deadzone_compensation_v=20.0), "deadzone_compensation_v"),
        (dict(rest_velocity_rad_s=-1.0), "rest_velocity_rad_s"),
    ],
)
def test_bad_config_is_refused_with_a_named_value_error(kwargs, word):
    with pytest.raises(ValueError, match=word):
        MpcConfig(**kwargs)


def test_bad_solver_option_is_refused():
    with pytest.raises(ValueError, match="daqp"):
        MpcController(cfg(solver_options={"no_such_option": 1}))


def test_config_defaults_and_normalisation():
    c = MpcConfig()
    assert c.N >= 20 and c.Ts == 0.005 and c.clamp == 10.0
    assert c.computation_delay_s == c.Ts and c.time_budget_s == c.Ts
    assert (
        c.gain == (1.53, 1.53)
        and c.position_lower == (-0.1, -0.5)
        and c.position_upper == (0.5, 0.1)
    )
    assert "daqp" in available_solvers()


# --------------------------------------------------------------------------- model and prediction
@pytest.mark.parametrize("dead_time", [0.015, 0.011, 0.0])
def test_delayed_model_matches_continuous_simulation(dead_time):
    ts = 0.005
    mdl = build_delayed_joint_model(K, TAU, ts, dead_time)
    rng = np.random.default_rng(1)
    hist = rng.uniform(-3, 3, mdl.n_buffer)  # u_{k-1}, u_{k-2}, ...
    future = rng.uniform(-5, 5, 12)
    x0 = np.array([0.1, -0.5])
    z = np.concatenate([x0, hist])
    states = [z[:2].copy()]
    for u in future:
        z = mdl.a @ z + mdl.b[:, 0] * u
        states.append(z[:2].copy())
    states = np.array(states)

    def motor_voltage(t):  # command i is sent at i*ts and reaches the motor dead_time later
        i = math.floor((t - dead_time) / ts + 1e-12)
        if i >= 0:
            return future[i] if i < future.size else 0.0
        return hist[-i - 1] if -i - 1 < hist.size else 0.0

    t, y = continuous_response(x0, motor_voltage, ts * future.size)
    idx = np.round(np.arange(future.size + 1) * ts / 1e-4).astype(int)
    np.testing.assert_allclose(states, y[idx], atol=1e-7)


def test_delay_samples_and_first_influenced_step():
    m = build_delayed_joint_model(K, TAU, 0.005, 0.015)
    assert (m.delay_samples, m.n_buffer, m.first_influenced_step, m.delay_fraction_s) == (
        3,
        3,
        4,
        0.0,
    )
    m = build_delayed_joint_model(K, TAU, 0.005, 0.011)
    assert (m.delay_samples, m.n_buffer) == (2, 3) and m.delay_fraction_s == pytest.approx(0.001)
    dm = JointModel(K, TAU, 0.0).delayed(0.005, 0.011)
    g_full = JointModel(K, TAU, 0.0).delayed(0.005, 0.0).gamma0
    # the split keeps the full ZOH gain
    np.testing.assert_allclose(dm.gamma0 + dm.gamma1, g_full, rtol=1e-12)


@pytest.mark.parametrize("comp_delay", [None, 0.001])
def test_mpc_prediction_matches_forward_simulation_of_the_delayed_model(comp_delay):
    mpc = MpcController(
        cfg(
            computation_delay_s=comp_delay,
            position_lower=(None, None),
            position_upper=(None, None),
        )
    )
    c = mpc.config
    hist = np.array([[2.0, -1.0], [1.0, 0.5], [-0.5, 3.0]])[: mpc.delay_line.shape[0]]
    x0 = np.array([[0.05, 0.3], [-0.1, -0.2]])
    ref = np.linspace([0.3, -0.2], [0.35, -0.25], c.N)
    res = mpc.solve(x0, hist[0], ref, u_history=hist)
    assert res.success
    for j in range(2):
        dead = c.computation_delay_s + c.input_delay_s[j]

        def motor_voltage(t, j=j):
            i = math.floor((t - dead) / c.Ts + 1e-12)
            if i >= 0:
                return res.u_sequence[min(i, c.N - 1), j]
            return hist[-i - 1, j] if -i - 1 < hist.shape[0] else 0.0

        t, y = continuous_response(x0[j], motor_voltage, c.N * c.Ts)
        idx = np.round(np.arange(c.N + 1) * c.Ts / 1e-4).astype(int)
        np.testing.assert_allclose(res.predicted_position[:, j], y[idx, 0], atol=1e-7)
        np.testing.assert_allclose(res.predicted_velocity[:, j], y[idx, 1], atol=1e-6)


def test_unconstrained_first_move_is_the_riccati_lq_law():
    """Terminal cost = DARE solution: without active constraints MPC == infinite-horizon LQ."""
    mpc = MpcController(cfg(position_lower=(None, None), position_upper=(None, None)))
    a, b = mpc.augmented_model(0)
    c = mpc.config
    nz = a.shape[0]
    q = np.zeros((nz, nz))
    q[0, 0], q[1, 1], q[2, 2] = c.q_position[0], c.q_velocity[0], c.r_rate[0]
    s = np.zeros((nz, 1))
    s[2, 0] = -c.r_rate[0]
    p = solve_discrete_are(a, b, q, np.array([[c.r_input[0] + c.r_rate[0]]]), s=s)
    np.testing.assert_allclose(mpc.terminal_weight[0], p, rtol=1e-9)
    hist = np.array([[0.1, -0.1], [0.05, 0.0], [0.0, 0.02]])
    x0 = np.array([[0.2005, 0.01], [-0.1, -0.02]])  # small errors: no saturation
    ref = np.array([0.2, -0.1])
    res = mpc.solve(x0, hist[0], ref, u_history=hist)
    assert res.success and np.all(np.abs(res.u_sequence) < c.clamp - 1)
    np.testing.assert_allclose(res.u, mpc.lq_command(x0, ref, u_history=hist), atol=1e-6)


# --------------------------------------------------------------------------- constraints
def test_input_bounds_hold_in_every_solve():
    mpc = MpcController(cfg(clamp=4.0))
    _, th, results = run_tiny_step(mpc, np.array([STEP, -0.4]), seconds=0.4)
    assert all(r.success for r in results)
    assert max(np.abs(r.u_sequence).max() for r in results) <= 4.0
    assert max(np.abs(r.u).max() for r in results) == pytest.approx(4.0)  # the bound is active
    assert abs(th[-1, 0] - STEP) < math.radians(0.25)  # and it still gets there


def test_soft_joint_box_is_kept_up_to_the_softness():
    """Report 7.2.3 / Fig. 56-57: a reference outside the box is followed inside it."""
    outside = np.array([0.7, -0.7])  # box: theta_A <= 0.5, theta_B >= -0.5

    def final_excess(**kw):
        _, th, res = run_tiny_step(MpcController(cfg(**kw)), outside, seconds=0.6, dead_zone=0.0)
        tail = th[-100:]
        return (
            max(tail[:, 0].max() - 0.5, -0.5 - tail[:, 1].min()),
            max(th[:, 0].max() - 0.5, 0.0),
            res,
        )

    hard, peak, res = final_excess()
    assert 0.0 <= peak < 0.005 and hard < 0.002  # default: nearly hard (a fraction of a degree)
    assert res[-1].slack.max() < 0.002
    soft, _, res_soft = final_excess(slack_linear=1e3, slack_quadratic=1e5)
    assert soft > 0.02 and res_soft[-1].slack.max() > 0.02  # softer weights: visibly softer
    free, _, _ = final_excess(position_lower=(None, None), position_upper=(None, None))
    assert free > 0.19  # no box: the reference (0.2 rad beyond) is reached


def test_only_one_sided_bound_is_used():
    mpc = MpcController(cfg(position_lower=(None, None), position_upper=(0.5, None)))
    _, th, _ = run_tiny_step(mpc, np.array([0.7, -0.7]), seconds=0.5, dead_zone=0.0)
    assert th[-1, 0] < 0.502 and th[-1, 1] < -0.69


# ------------------------------------------------------------------ warm start, layouts, solvers
def test_warm_start_gives_the_same_answers_as_cold_start():
    warm = MpcController(cfg(warm_start=True))
    cold = MpcController(cfg(warm_start=False))
    plant = SubStepped(TinyPlant(dead_zone=0.0), 5, measure=true_state)

    def solve(k, x, u_prev):
        ref = np.array([STEP, -STEP]) if k < 30 else np.array([0.6, -0.6])
        rw = warm.solve(x, u_prev, ref)
        rc = cold.solve(x, u_prev, ref)
        assert rw.success and rc.success
        np.testing.assert_allclose(rw.u_sequence, rc.u_sequence, atol=1e-6)
        np.testing.assert_allclose(rw.slack, rc.slack, atol=1e-7)
        return rw.u

    run_loop(plant, solve, 60, finish=True)


def test_split_and_joint_layouts_agree():
    a = MpcController(cfg(split_joints=True))
    b = MpcController(cfg(split_joints=False))
    x0 = np.array([[0.0, 0.0], [0.05, 0.1]])
    for ref in (np.array([STEP, -STEP]), np.array([0.7, -0.7])):
        ra, rb = a.solve(x0, [0.0, 0.0], ref), b.solve(x0, [0.0, 0.0], ref)
        assert ra.success and rb.success
        np.testing.assert_allclose(ra.u_sequence, rb.u_sequence, atol=1e-6)


@pytest.mark.parametrize("solver", [s for s in available_solvers() if s != "daqp"])
def test_every_loadable_solver_finds_the_same_optimum(solver):
    ref_mpc = MpcController(cfg(N=10))
    mpc = MpcController(cfg(N=10, solver=solver))
    x0 = np.array([[0.1, 0.0], [-0.05, 0.2]])
    hist = np.array([[1.0, -1.0], [0.5, 0.0], [0.0, 0.0]])
    # unconstrained-ish, soft box active
    for ref in (np.array([0.2, -0.1]), np.array([0.7, -0.7])):
        r0 = ref_mpc.solve(x0, hist[0], ref, u_history=hist)
        r1 = mpc.solve(x0, hist[0], ref, u_history=hist)
        assert r0.success and r1.success, r1.status
        np.testing.assert_allclose(r1.u, r0.u, atol=2e-3)


# --------------------------------------------------------------------------- failure handling
def test_solver_failure_returns_a_finite_lq_command_and_success_false():
    mpc = MpcController(cfg(solver="qpoases", solver_options={"nWSR": 1}))
    x0 = np.array([[0.0, 0.0], [0.0, 0.0]])
    res = mpc.solve(x0, [0.0, 0.0], np.array([0.7, -0.7]))
    assert not res.success and res.status != "ok"
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= 10.0)
    assert np.all(np.isfinite(res.predicted_position)) and np.all(np.isfinite(res.u_sequence))
    np.testing.assert_allclose(res.u, mpc.lq_command(x0, [0.7, -0.7], u_history=mpc.delay_line))


def test_time_budget_overrun_is_reported():
    mpc = MpcController(MpcConfig(time_budget_s=1e-9))
    res = mpc.solve(np.zeros((2, 2)), [0.0, 0.0], [0.2, -0.2])
    assert not res.success and "time budget" in res.status
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= 10.0)


@pytest.mark.parametrize(
    "x0, u_prev, ref, word",
    [
        (np.zeros(2), [0, 0], [0, 0], "x0_estimate"),
        (np.full((2, 2), np.nan), [0, 0], [0, 0], "x0_estimate"),
        (np.zeros((2, 2)), [0, 0, 0], [0, 0], "u_prev"),
        (np.zeros((2, 2)), [np.inf, 0], [0, 0], "u_prev"),
        (np.zeros((2, 2)), [0, 0], np.zeros((5, 3)), "reference_preview"),
        (np.zeros((2, 2)), [0, 0], [[0, np.nan]], "reference_preview"),
        (np.zeros((2, 2)), [0, 0], "up", "reference_preview"),
    ],
)
def test_bad_solve_input_raises_and_changes_no_state(x0, u_prev, ref, word):
    mpc = MpcController(cfg())
    mpc.solve(np.zeros((2, 2)), [1.0, -1.0], [0.1, -0.1])
    line = mpc.delay_line
    with pytest.raises(ValueError, match=word):
        mpc.solve(x0, u_prev, ref)
    np.testing.assert_array_equal(mpc.delay_line, line)
    with pytest.raises(ValueError, match="u_history"):
        mpc.solve(np.zeros((2, 2)), [0.0, 0.0], [0, 0], u_history=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="u_prev must equal"):
        mpc.solve(np.zeros((2, 2)), [1.0, 0.0], [0, 0], u_history=np.zeros_like(line))
    np.testing.assert_array_equal(mpc.delay_line, line)


# --------------------------------------------------------------------------- delay line, preview
def test_delay_line_tracks_the_commands_sent():
    mpc = MpcController(cfg())
    x0 = np.zeros((2, 2))
    for u in ([1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [4.0, -4.0]):
        mpc.solve(x0, u, [0.0, 0.0])
    np.testing.assert_array_equal(mpc.delay_line, [[4, -4], [3, -3], [2, -2]])
    mpc.reset([0.5, 0.5])
    np.testing.assert_array_equal(mpc.delay_line, np.full((3, 2), 0.5))
    # Commands in flight matter: the same state with 10 V on its way needs a braking plan.
    a = MpcController(cfg()).solve(x0, [0, 0], [0.05, 0.0], u_history=np.zeros((3, 2)))
    b = MpcController(cfg()).solve(
        x0, [10, 0], [0.05, 0.0], u_history=np.array([[10, 0], [10, 0], [10, 0]])
    )
    assert a.u[0] > 5.0 and b.u[0] < 0.0


def test_constant_reference_forms_are_equivalent_and_preview_is_used():
    x0 = np.array([[0.0, 0.0], [0.0, 0.0]])
    single = MpcController(cfg()).solve(x0, [0, 0], [0.1, -0.1])
    row = MpcController(cfg()).solve(x0, [0, 0], [[0.1, -0.1]])
    full = MpcController(cfg()).solve(x0, [0, 0], np.tile([0.1, -0.1], (20, 1)))
    longer = MpcController(cfg()).solve(x0, [0, 0], np.tile([0.1, -0.1], (50, 1)))
    for r in (row, full, longer):
        np.testing.assert_allclose(r.u_sequence, single.u_sequence, atol=1e-8)
    # A step that comes later in the preview: the MPC waits, then anticipates it.
    preview = np.zeros((20, 2))
    preview[10:] = [0.1, -0.1]
    later = MpcController(cfg()).solve(x0, [0, 0], preview)
    assert abs(later.u[0]) < abs(single.u[0])
    assert np.max(np.abs(later.u_sequence[:10, 0])) > 1.0  # starts before the step (delay-aware)


def test_ramp_is_tracked_without_lag_thanks_to_preview():
    ts, v = 0.005, 0.5  # rad/s
    rec = Recorder(ts, 0.001)
    plant = SubStepped(TinyPlant(dead_zone=0.0), 5, rec, true_state)
    mpc = MpcController(cfg())

    def solve(k, x, u_prev):
        t = k * ts
        preview = v * (t + ts * np.arange(1, 21))[:, None] * np.array([1.0, -1.0])
        return mpc.solve(x, u_prev, preview).u

    u_prev = run_loop(plant, solve, 120, finish=True)
    errs = [rec.th[5 * k + 4][0] - v * (k * ts + ts) for k in range(120)]  # at t_{k+1}
    assert abs(np.mean(errs[-40:])) < 1e-4  # rad: no steady ramp lag
    assert u_prev[0] == pytest.approx(v / K, rel=0.02)  # feed-forward u = w / K


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("split", [True, False])
def test_closed_loop_25_deg_step_meets_targets_on_exact_zoh_plant(split):
    """Exact ZOH plant, 10 ms delay, dead zone at rest, one-sample computation delay."""
    mpc = MpcController(cfg(split_joints=split))
    t, th, results = run_tiny_step(mpc, np.array([STEP, -STEP]), seconds=0.5)
    assert all(r.success for r in results)
    for j, target in ((0, STEP), (1, -STEP)):
        settle, overshoot, e_ss = step_metrics(t, th[:, j], target)
        assert settle <= 0.127  # 1.5 x the 84.7 ms time-optimal bound (DESIGN §5)
        assert overshoot <= 0.01
        assert e_ss <= 0.1


def test_closed_loop_step_on_the_simulator_plant_with_offset_free_estimator():
    """Run the pantograph_sim plant, measured angle only -> offset-free estimator -> MPC.

    The plant has a dead zone + Stribeck friction, a delay, a 4096-count encoder and tau varying
    with the configuration.
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    c = cfg()
    plant = PantographPlant(PlantConfig(), dt=0.001)
    mpc = MpcController(c)
    est = OffsetFreeEstimator(OffsetFreeEstimatorConfig())
    rec = Recorder(c.Ts, 0.001, position=lambda p: p.position)
    loop_plant = SubStepped(plant, 5, rec)

    def solve(k, y, u_prev):
        x, d = est.update(y, u_prev)
        res = mpc.solve(x, u_prev, [STEP, -STEP], input_disturbance_v=d)
        assert res.success
        return res.u

    run_loop(loop_plant, solve, 160, finish=True)
    t, th = np.array(rec.t), np.array(rec.th)
    for j, target in ((0, STEP), (1, -STEP)):
        settle, overshoot, e_ss = step_metrics(t, th[:, j], target)
        assert settle <= 0.127 and overshoot <= 0.01 and e_ss <= 0.1


# --------------------------------------------------------------------------- estimator
def test_offset_free_estimator_recovers_state_and_input_disturbance():
    """Plant = the MPC's delayed model with a constant input offset of -0.2 V (friction-like)."""
    est = OffsetFreeEstimator(OffsetFreeEstimatorConfig(q_disturbance=1e-3))
    mdl = build_delayed_joint_model(K, TAU, 0.005, 0.015)
    dist = np.array([-0.2, 0.15])
    z = [np.zeros(mdl.nz), np.zeros(mdl.nz)]
    u_prev = np.zeros(2)
    rng = np.random.default_rng(3)
    for k in range(400):
        y = np.array([z[0][0], z[1][0]])
        x, d = est.update(y, u_prev)
        u = rng.uniform(-1, 1, 2)
        for j in range(2):  # plant: the command u acts (with the offset) after the dead time
            z[j] = mdl.a @ z[j] + mdl.b[:, 0] * (u[j] + dist[j])
        u_prev = u
    np.testing.assert_allclose(d, dist, atol=0.01)
    np.testing.assert_allclose(x[:, 0], y, atol=1e-4)


def test_estimator_rejects_bad_input_and_config():
    est = OffsetFreeEstimator()
    with pytest.raises(ValueError, match="measured_position"):
        est.update([np.nan, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="u_prev"):
        est.update([0.0, 0.0], [0.0])
    with pytest.raises(ValueError, match="q_disturbance"):
        OffsetFreeEstimatorConfig(q_disturbance=0.0)
    with pytest.raises(ValueError, match="Ts"):
        OffsetFreeEstimatorConfig(Ts=-1.0)


def test_input_disturbance_is_compensated_in_the_command():
    """With a known -0.5 V offset the planned command is higher by 0.5 V (same effective input)."""
    x0 = np.array([[0.0, 0.0], [0.0, 0.0]])
    hist = np.zeros((3, 2))
    a = MpcController(cfg()).solve(x0, [0, 0], [0.01, -0.01], u_history=hist)
    b = MpcController(cfg()).solve(x0, [0, 0], [0.01, -0.01], u_history=hist - 0.0,
                                   input_disturbance_v=[0.0, 0.0])
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)
    c = MpcController(cfg()).solve(x0, [0.5, 0.5], [0.01, -0.01], u_history=np.full((3, 2), 0.5),
                                   input_disturbance_v=[-0.5, -0.5])
    np.testing.assert_allclose(c.u_sequence, a.u_sequence + 0.5, atol=1e-6)
    np.testing.assert_allclose(c.predicted_position, a.predicted_position, atol=1e-9)


def test_deadzone_compensation_raises_a_small_command_at_rest_only():
    """Heuristic option: at rest 0.01 rad short, the command is lifted to break-away voltage."""
    hist = np.zeros((3, 2))
    at_rest = np.array([[0.29, 0.0], [0.0, 0.0]])
    plain = MpcController(cfg()).solve(at_rest, [0, 0], [0.2901, 0.0], u_history=hist)
    comp = MpcController(cfg(deadzone_compensation_v=0.3, deadzone_error_threshold_rad=5e-5))
    lifted = comp.solve(at_rest, [0, 0], [0.2901, 0.0], u_history=hist)
    assert 0.0 < plain.u[0] < 0.3 and lifted.u[0] == pytest.approx(0.3)
    assert lifted.u[1] == pytest.approx(plain.u[1])  # joint B has no error: untouched
    moving = np.array([[0.29, 0.5], [0.0, 0.0]])
    r = comp.solve(moving, [0, 0], [0.2901, 0.0], u_history=hist)
    r0 = MpcController(cfg()).solve(moving, [0, 0], [0.2901, 0.0], u_history=hist)
    assert r.u[0] == pytest.approx(r0.u[0])  # not at rest: no change
