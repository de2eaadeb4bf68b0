"""Closed loop on the simulator's plant core (pantograph_sim.plant): report 5.2-5.3 and 6.1-6.4.

The loop is the servo driver's (DESIGN section 3, pantograph_common.loop.run_loop: one sample of
computation delay).  1 kHz, dead zone on (the plant's
default bench: 0.25 V static friction, 10 ms delay, encoder quantisation, 10 V limit).
"""
import math

import numpy as np
import pytest

from pantograph_common.loop import clip_to
from pantograph_common.loop import run_loop as run_loop_core
from pantograph_control.controllers import make_controller, make_observer
from pantograph_control.design_cli import COMBINATIONS
from pantograph_control.metrics import step_metrics
from pantograph_control.model import ServoModel
from pantograph_sim.plant import PantographPlant, PlantConfig

RATE = 1000.0
TS = 1.0 / RATE
STEP = math.radians(25.0)  # 0.4363 rad
T_STEP = 0.02
DURATION = 1.2
SPEC = math.radians(0.5)

# report's results (simulation / bench) per combination, in COMBINATIONS' order, for the table
REPORT_RESULTS = dict(zip(COMBINATIONS, (
    "settling ~0.2 s (sim); bench final 24.69/24.52 deg, e_ss < 0.5 deg",  # PV, derivative
    "1 % settling ~0.6 s",  # derivative: placement, LQ
    "1 % settling ~0.45 s",
    "1 % settling ~0.4 s, small oscillations",  # Luenberger: placement, LQ
    "1 % settling ~0.4 s, no oscillation",
    "1 % settling ~0.4 s",  # Kalman: placement, LQ
    "1 % settling ~0.4 s, smoothest",
), strict=True))


def run_loop(controller, observer, ref_fn, duration, plant=None, start=(0.0, 0.0), on_tick=None):
    """Return t, true positions, applied voltages, estimates, controller (possibly switched)."""
    plant = plant or PantographPlant(PlantConfig(), TS)
    plant.reset(start)
    n = int(round(duration / TS))
    observer.reset(start, (0.0, 0.0))
    controller.reset(start, (0.0, 0.0), (0.0, 0.0))
    pos = np.zeros((n, 2))
    volts = np.zeros((n, 2))
    est = np.zeros((n, 2))
    z = np.zeros(2)
    parts = [controller, observer]

    def law(k, y, applied):
        out = parts[1].update(y, applied)
        if on_tick is not None:
            switched = on_tick(k, out, applied)
            if switched is not None:
                parts[:] = switched
                out = parts[1].update(y, applied)
        pos[k] = plant.position
        volts[k] = applied
        est[k] = out.position
        return parts[0].compute(ref_fn(k * TS), z, z, out.position, out.velocity)

    run_loop_core(plant, law, n, actuate=clip_to(10.0))
    return np.arange(n) * TS, pos, volts, est, parts[0]


def step_ref(a=STEP, b=-STEP):
    target = np.array([a, b])
    zero = np.zeros(2)
    return lambda t: target if t >= T_STEP else zero


@pytest.fixture(scope="module")
def step_results():
    res = {}
    for cname, oname in COMBINATIONS:
        obs = make_observer(oname, {}, ServoModel(), RATE)
        ctrl = make_controller(cname, {}, ServoModel(), RATE, observer=oname)
        t, pos, volts, _, _ = run_loop(ctrl, obs, step_ref(), DURATION)
        res[(cname, oname)] = (t, pos, volts)
    return res


@pytest.mark.parametrize("combo", COMBINATIONS, ids=[f"{c}-{o}" for c, o in COMBINATIONS])
def test_25_degree_step_reaches_spec_with_dead_zone(step_results, combo):
    t, pos, volts = step_results[combo]
    ref = np.array([STEP, -STEP])
    tail = t >= DURATION - 0.4
    err = ref - pos
    # steady state: within 0.5 deg over the whole last 0.4 s, on both joints
    assert np.abs(err[tail]).max() <= SPEC, np.degrees(np.abs(err[tail]).max(axis=0))
    assert np.abs(volts).max() <= 10.0
    for j, r in enumerate(ref):
        m = step_metrics(t, pos[:, j], r, initial=0.0, t_step=T_STEP)
        assert abs(m.steady_state_error) <= SPEC
        assert m.overshoot < 10.0
        assert m.rise_time < 0.5


def test_print_step_metrics_table(step_results, capsys):
    lines = ["", "25 deg step, 1 kHz, dead zone on (joint A; B mirrored)",
             f"{'controller':22s} {'observer':11s} {'rise s':>7s} {'1% set s':>8s} {'OS %':>6s} "
             f"{'e_ss deg':>9s} {'|V|max':>6s}   report"]
    for combo in COMBINATIONS:
        t, pos, volts = step_results[combo]
        m = step_metrics(t, pos[:, 0], STEP, initial=0.0, t_step=T_STEP)
        lines.append(f"{combo[0]:22s} {combo[1]:11s} {m.rise_time:7.3f} {m.settling_time:8.3f} "
                     f"{m.overshoot:6.2f} {math.degrees(m.steady_state_error):+9.3f} "
                     f"{np.abs(volts).max():6.2f}   {REPORT_RESULTS[combo]}")
    with capsys.disabled():
        print("\n".join(lines))
    assert len(lines) == 3 + len(COMBINATIONS)


def test_anti_windup_limits_overshoot_on_a_saturating_step():
    """57 deg step with the reference in the proportional path (reference_mode 'error').

    The output saturates at 10 V for ~0.2 s; without anti-windup the integrator overshoots ~70 %.
    """
    ref = step_ref(1.0, -1.0)

    def overshoot(anti_windup):
        # the jump through the proportional path (reference_jump off), which is what saturates
        ctrl = make_controller("state_feedback_place", {"anti_windup": anti_windup,
                                                        "reference_mode": "error",
                                                        "reference_jump": 0.0},
                               ServoModel(), RATE, observer="luenberger")
        obs = make_observer("luenberger", {}, ServoModel(), RATE)
        t, pos, volts, _, _ = run_loop(ctrl, obs, ref, 0.8)
        assert np.abs(volts).max() == 10.0
        assert ctrl.saturated.dtype == bool
        return step_metrics(t, pos[:, 0], 1.0, initial=0.0, t_step=T_STEP).overshoot

    without = overshoot("none")
    assert without > 30.0
    for aw in ("conditional", "back_calculation"):
        assert overshoot(aw) < 10.0


def test_switching_controller_mid_run_is_bumpless():
    """PV + derivative, switched to Kalman + LQ in the middle of the move (command of several V).

    As the controller node would: the new observer starts from the old estimate and the applied
    voltage, the new controller from the last command (the voltage applied at this tick).
    """
    model = ServoModel()
    k_switch = int(0.06 / TS)
    seen = {}

    def on_tick(k, out, applied):
        if k != k_switch:
            return None
        new_obs = make_observer("kalman", {}, model, RATE)
        new_ctrl = make_controller("state_feedback_lq", {}, model, RATE, observer="kalman")
        new_obs.reset(out.position.copy(), out.velocity.copy(), voltage=applied)
        new_ctrl.reset(out.position.copy(), out.velocity.copy(), last_command=applied)
        seen["estimate"] = (out.position.copy(), out.velocity.copy())
        return new_ctrl, new_obs

    obs = make_observer("derivative", {}, model, RATE)
    ctrl = make_controller("pv", {}, model, RATE)
    ref = step_ref()
    t, pos, volts, est, final_ctrl = run_loop(ctrl, obs, ref, 1.2, on_tick=on_tick)
    assert final_ctrl.name == "state_feedback_lq"
    dv = np.abs(np.diff(volts, axis=0))
    jump = dv[k_switch:k_switch + 3].max()
    typical = dv[k_switch - 10:k_switch].max()
    assert abs(volts[k_switch, 0]) > 2.0  # the switch happens mid-move
    assert jump <= max(0.05, 2.0 * typical)
    # a freshly reset controller (no bumpless start: last command 0) would have jumped by volts
    fresh = make_controller("state_feedback_lq", {}, model, RATE, observer="kalman")
    p, v = seen["estimate"]
    fresh.reset(p, v, (0.0, 0.0))
    u_fresh = fresh.compute(ref(k_switch * TS), np.zeros(2), np.zeros(2), p, v)
    assert np.abs(u_fresh - volts[k_switch]).max() > 1.0
    # and the new loop still reaches the spec
    err = np.array([STEP, -STEP]) - pos
    assert np.abs(err[t >= 0.9]).max() <= SPEC


def test_a_set_point_change_while_running_is_answered_without_the_proportional_kick():
    """A set-point change while running is answered without the proportional kick.

    State feedback with the reference in the proportional path (the node's default with
    feed-forward, reference_mode 'error'): a 25 deg step of a loop that was already holding kicks
    the output by Kx1 times the jump (measured: 12 % overshoot, Luenberger + placement); the jump
    taken into the integrator answers it as the report's structure does.
    """
    def overshoot(jump):
        ctrl = make_controller("state_feedback_place", {"reference_mode": "error",
                                                        "feedforward": True,
                                                        "reference_jump": jump},
                               ServoModel(), RATE, observer="luenberger")
        obs = make_observer("luenberger", {}, ServoModel(), RATE)
        t, pos, volts, _, _ = run_loop(ctrl, obs, step_ref(), 1.0)
        return step_metrics(t, pos[:, 0], STEP, initial=0.0, t_step=T_STEP).overshoot

    assert overshoot(0.0) > 8.0
    assert overshoot(math.radians(0.5)) < 2.0
