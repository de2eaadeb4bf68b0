"""The MPC's fast forms against their references.

The compiled kernel (``_cmpc``) and the stacked numpy form of ``MpcController.solve`` against the
per-joint form ``_solve_reference``, and the runtime's per-tick helpers against the numpy code
they replace. Same inputs, same sequence of calls: every result within 1e-9 (the products sum in
another order).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from pantograph_control import mpc as mpc_module
from pantograph_control.model import ServoModel
from pantograph_control.mpc import MpcConfig, MpcController
from pantograph_control.mpc_runtime import MpcRuntime

#: the compiled kernel is tested unless PANTOGRAPH_PURE_PYTHON_CORE switches the compiled core off
PURE = os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") not in ("", "0")
FIELDS = ("u", "u_sequence", "predicted_position", "predicted_velocity", "slack")
NO_BOX = dict(position_lower=(None, None), position_upper=(None, None))
CONFIGS = [
    dict(),  # the report's soft box
    NO_BOX,
    dict(NO_BOX, computation_delay_s=0.0, input_delay_s=0.0),  # the runtime's layout
    dict(NO_BOX, split_joints=False),
    dict(NO_BOX, input_delay_s=(0.01, 0.0123), tau=(0.04, 0.05)),  # joints of different sizes
    dict(explicit_unconstrained=False),
]
KERNEL = [False] if PURE else [False, True]


@pytest.mark.skipif(
    PURE, reason="PANTOGRAPH_PURE_PYTHON_CORE is set: the compiled core is switched off"
)
def test_the_kernel_is_built_and_used_by_the_node_s_mpc():
    assert (
        mpc_module._cmpc is not None
    ), "pantograph_control._cmpc is not built (colcon build runs setup.py)"
    rt = MpcRuntime([ServoModel(), ServoModel()], 1000.0)
    assert rt.mpc._kernel is not None
    assert MpcController(MpcConfig(**NO_BOX), compiled=False)._kernel is None


def inputs(seed: int, k: int):
    """Yield a sequence of solve inputs.

    Small errors (unconstrained plans), steps that saturate, a soft box that binds, changing
    disturbances, constant references and short previews.
    """
    rng = np.random.default_rng(seed)
    for i in range(k):
        x0 = np.array([[0.1, 0.0], [-0.1, 0.0]]) + 0.01 * rng.standard_normal((2, 2))
        big = i % 25 == 0
        rows = 1 if i % 7 == 0 else (5 if i % 11 == 0 else 20)
        ref = np.array([0.1, -0.1]) + (0.6 if big else 0.002) * rng.standard_normal((rows, 2))
        if i % 13 == 0:
            ref = ref[0]  # (2,) constant reference
        dist = None if i % 3 == 0 else 0.2 * rng.standard_normal(2)
        yield x0, ref, dist


def compare(
    a: MpcController, b: MpcController, seed: int = 0, k: int = 250, **solve_kwargs
) -> int:
    """Feed a.solve and b._solve_reference the same inputs.

    Return how many solves had no bound active.
    """
    up_a = up_b = np.zeros(2)
    unconstrained = 0
    for x0, ref, dist in inputs(seed, k):
        ra = a.solve(x0, up_a, ref, input_disturbance_v=dist, **solve_kwargs)
        rb = b._solve_reference(x0, up_b, ref, input_disturbance_v=dist, **solve_kwargs)
        assert ra.success == rb.success and ra.status == rb.status
        for f in FIELDS:
            np.testing.assert_allclose(
                getattr(ra, f), getattr(rb, f), rtol=0, atol=1e-9, err_msg=f
            )
        np.testing.assert_allclose(a.delay_line, b.delay_line, rtol=0, atol=1e-9)
        unconstrained += bool(
            np.abs(ra.u_sequence).max() < a.config.clamp - 1e-6 and ra.slack.max() == 0.0
        )
        up_a, up_b = ra.u, rb.u
    return unconstrained


@pytest.mark.parametrize("kernel", KERNEL)
@pytest.mark.parametrize("kw", CONFIGS)
def test_fast_solve_agrees_with_the_per_joint_reference(kw, kernel):
    cfg = MpcConfig(time_budget_s=10.0, **kw)
    a = MpcController(cfg, compiled=kernel)
    assert (a._kernel is not None) == (
        kernel and cfg.explicit_unconstrained and cfg.position_lower == (None, None)
    )
    free = compare(a, MpcController(cfg))
    assert 100 < free < 250  # both the unconstrained plan and the QP solver were exercised


@pytest.mark.parametrize("kernel", KERNEL)
def test_fast_solve_agrees_with_history_velocity_and_list_inputs(kernel):
    cfg = MpcConfig(time_budget_s=10.0, **NO_BOX)
    a, b = MpcController(cfg, compiled=kernel), MpcController(cfg)
    x0 = [[0.1, 0.2], [-0.1, 0.0]]
    hist = np.array([[1.0, -1.0], [0.5, 0.0], [0.0, 0.0]])
    vel = 0.1 * np.ones((20, 2))
    ref = 0.1 * np.arange(20)[:, None] * 0.005 + np.array([0.1, -0.1])
    for kwargs in (dict(u_history=hist), dict(reference_velocity=vel), {}):
        u_prev = list(hist[0])
        ra = a.solve(x0, u_prev, ref, **kwargs)
        rb = b._solve_reference(x0, u_prev, ref, **kwargs)
        for f in FIELDS:
            np.testing.assert_allclose(getattr(ra, f), getattr(rb, f), rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.delay_line, b.delay_line, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kernel", KERNEL)
@pytest.mark.parametrize("bad, word", [
    (dict(x0_estimate=np.full((2, 2), np.nan)), "x0_estimate"),
    (dict(u_prev=np.array([np.inf, 0.0])), "u_prev"),
    (dict(reference_preview=np.array([[0.0, np.nan]] * 30)), "reference_preview"),
    (dict(input_disturbance_v=np.array([0.0, np.nan])), "input_disturbance_v"),
])
def test_fast_solve_refuses_what_the_reference_refuses_and_changes_nothing(bad, word, kernel):
    mpc = MpcController(MpcConfig(**NO_BOX), compiled=kernel)
    good = dict(
        x0_estimate=np.zeros((2, 2)),
        u_prev=np.array([1.0, -1.0]),
        reference_preview=np.array([0.1, -0.1]),
        input_disturbance_v=np.array([0.1, 0.2]),
    )
    first = mpc.solve(**good)
    line = mpc.delay_line
    with pytest.raises(ValueError, match=word):
        mpc.solve(**{**good, **bad})
    np.testing.assert_array_equal(mpc.delay_line, line)
    again = MpcController(MpcConfig(**NO_BOX), compiled=kernel).solve(**good)
    np.testing.assert_array_equal(first.u, again.u)


# --------------------------------------------------------------------------- the runtime's helpers
def reference_rows_reference(rt: MpcRuntime, reference, stamp):
    """Compute MpcRuntime._reference_rows as it was written in numpy.

    With np.vstack / np.append / column_stack.
    """
    if rt._preview_times is None:
        return reference
    t, p = rt._preview_times, rt._preview_positions
    age = rt.preview_age(stamp)
    if age > t[-1]:
        return reference
    age = max(age, 0.0)
    end = rt._grid[-1] + age + float(rt._lead.max())
    if t.size > 1 and end > t[-1]:
        slope = (p[-1] - p[-2]) / (t[-1] - t[-2])
        p = np.vstack([p, p[-1] + (end - t[-1]) * slope])
        t = np.append(t, end)
    return np.column_stack(
        [np.interp(rt._grid + (age + rt._lead[j]), t, p[:, j]) for j in range(2)]
    )


def test_reference_rows_are_bit_identical_to_the_numpy_form():
    rt = MpcRuntime([ServoModel(), ServoModel()], 1000.0)
    rng = np.random.default_rng(3)
    for k in (1, 2, 5, 20, 20, 7):
        times = np.cumsum(0.001 + 0.01 * rng.random(k))
        positions = rng.standard_normal((k, 2))
        rt.set_preview(times, positions, stamp=10.0)
        for stamp in (9.999, 10.0, 10.0037, 10.0 + 0.5 * times[-1], 10.0 + times[-1] + 1e-3):
            np.testing.assert_array_equal(
                rt._reference_rows(np.array([0.3, 0.4]), stamp),
                reference_rows_reference(rt, np.array([0.3, 0.4]), stamp),
            )


def test_friction_at_a_velocity_is_bit_identical_to_the_array_form():
    rt = MpcRuntime([ServoModel(), ServoModel()], 1000.0)
    for w in np.concatenate([np.linspace(-0.3, 0.3, 601), [0.0, 0.02, -0.02, 0.1, -0.1, 1e-9]]):
        assert rt.friction.voltage_at(float(w)) == float(rt.friction.voltage(np.array([w]))[0])


@pytest.mark.parametrize("kernel", KERNEL)
def test_runtime_commands_agree_with_the_reference_solve_in_closed_loop(kernel):
    """The node's MPC on the simulator's plant along a circle-like joint motion.

    1 kHz, 200 Hz solves, friction compensation: the commands of the fast forms and of
    _solve_reference agree.
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    def run(rt):
        plant = PantographPlant(PlantConfig(), dt=1e-3)
        ref = lambda t: np.stack(  # noqa: E731
            [0.1 + 0.13 * np.cos(1.25 * t), -0.1 + 0.13 * np.sin(1.25 * t)], -1)
        plant.reset(tuple(ref(1.5)))
        rt.reset(plant.measure())
        written, cmd, out = np.zeros(2), np.zeros(2), []
        grid = 0.005 * np.arange(1, 21)
        for k in range(1500):
            t = 1.5 + k * 1e-3
            if k:
                plant.step(written)
            y = plant.measure()
            written = cmd
            if k % rt.decimation == 0:
                rt.set_preview(grid, ref(t - 1e-3 + grid), stamp=k * 1e-3 - 1e-3)
            cmd = np.array(
                rt.compute(
                    ref(t - 1e-3),
                    (0, 0),
                    (0, 0),
                    y,
                    (0, 0),
                    stamp=k * 1e-3,
                    applied_voltage=written,
                )
            )
            out.append(cmd)
        return np.array(out)

    # encoder_resolution 0: with the estimator's reading band the estimate runs on the model
    # between counts, and the loop then grows a rounding difference of the two forms at the
    # friction band's rate (measured: 1e-14 V at tick 5, 1e-9 V at tick 415), which says nothing
    # about the forms
    params = {
        "input_rate_weight": 0.5,
        "velocity_weight": 30.0,
        "time_budget": 10.0,
        "encoder_resolution": 0.0,
    }
    fast = MpcRuntime([ServoModel(), ServoModel()], 1000.0, None, 10.0, dict(params))
    fast.mpc = MpcController(fast.config, compiled=kernel)
    slow = MpcRuntime([ServoModel(), ServoModel()], 1000.0, None, 10.0, dict(params))
    slow.mpc.solve = slow.mpc._solve_reference
    a, b = run(fast), run(slow)
    assert np.abs(a).max() > 0.5 and fast.fallbacks == slow.fallbacks == 0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert not math.isnan(a.sum())
