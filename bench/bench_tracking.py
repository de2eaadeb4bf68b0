#!/usr/bin/env python3
"""The report's 2 cm circle (6.7, 7.2.2) on the pure core, with the stack's timing (issue 14.6-7).

For each controller + observer pair: plant (``pantograph_sim.plant``, the main job's simulator:
dead zone 0.25 V with Stribeck friction, 4096-count encoders, pose-dependent tau) + observer +
controller at 1 kHz, deterministic (the lockstep stack without ROS). The timing is the stack's:

* the trajectory generator samples the path at 200 Hz and the controller carries the newest
  sample forward to its tick with its velocity and acceleration (controller_loop.reference_at;
  the stack before the ik's ``reference_lead``, which sends the samples ahead on a timed path for
  the controller to interpolate, controller_loop.ReferenceTrack: not modelled here);
* the MPC gets the ik's 20-point preview (5 ms apart) stamped with the generator's sample;
* the command computed at tick k is applied at tick k+1 (through the driver's 5 V/tick slew
  limit) and reaches the motor after the plant's 10 ms delay;
* the observer gets the angle read at tick k and the voltage applied at tick k; the MPC also
  gets the measured angle (``uses_measurement``).

Errors as the main job measures them: the end-effector distance between the path at t_k and the
FK of the encoder angles at t_k; RMS over the second half of the path (after the first lap), max
over all of it. TV: the applied voltage's total variation per second, both joints summed
(``metrics.total_variation``).

    .venv/bin/python bench/bench_tracking.py                          # the six SF pairs + MPC
    .venv/bin/python bench/bench_tracking.py --pairs state_feedback_lq:kalman mpc:kalman
    .venv/bin/python bench/bench_tracking.py --params '{"feedforward_lead": 0}'   # controller
    overrides .venv/bin/python bench/bench_tracking.py --pairs mpc:kalman --no-budget --step  #
    deterministic MPC
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("pantograph_control", "pantograph_sim", "pantograph_kinematics", "pantograph_driver",
             "pantograph_common"):
    _p = str(ROOT / _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

from pantograph_common.loop import observer_controller_law, run_loop  # noqa: E402

RATE = 1000.0
GENERATOR_RATE = 200.0
PREVIEW_POINTS, PREVIEW_PERIOD = 20, 0.005
SLEW = 5.0  # V per tick (simulator slew_rate 5000 V/s at 1 kHz)
MAX_EXTRAPOLATION = 0.02
SF_PAIRS = [(c, o) for o in ("derivative", "luenberger", "kalman")
            for c in ("state_feedback_place", "state_feedback_lq")]


def _without_budget(ctrl) -> None:
    """Take the MPC's wall-clock time budget away, as test_mpc_runtime does.

    Deterministic: a solve that overruns Ts on a loaded machine would otherwise hand that tick to
    the LQ fallback.
    """
    from dataclasses import replace

    from pantograph_control.mpc import MpcController

    if hasattr(ctrl, "mpc"):
        ctrl.config = replace(ctrl.config, time_budget_s=10.0)
        ctrl.mpc = MpcController(ctrl.config)


def _slew_limited(command, applied):
    """Return the driver's output: the newest command within +/- 10 V, at most SLEW per tick."""
    return applied + np.clip(np.clip(command, -10.0, 10.0) - applied, -SLEW, SLEW)


def _controller_and_observer(controller: str, observer: str, params: dict | None,
                             budget: bool) -> tuple:
    """Return the loop's controller (without its voltage budget unless ``budget``), observer."""
    from pantograph_control.configuration import (LoopSettings, build_linear_controller,
                                                  build_observer)

    settings = LoopSettings(controller=controller, observer=observer, rate=RATE,
                            controller_params=dict(params or {}))
    ctrl = build_linear_controller(settings)
    if not budget:
        _without_budget(ctrl)
    return ctrl, build_observer(settings)


def run(controller: str, observer: str, params: dict | None = None, revolutions: float = 2.0,
        plant_config=None, shape: str = "circle", budget: bool = True) -> dict:
    from pantograph_control.metrics import total_variation
    from pantograph_kinematics import paths
    from pantograph_kinematics.kinematics import forward_kinematics
    from pantograph_sim.plant import PantographPlant, PlantConfig

    traj = paths.circle(revolutions=revolutions) if shape == "circle" else paths.square()
    ctrl, obs = _controller_and_observer(controller, observer, params, budget)
    ts = 1.0 / RATE
    hold = 0.2  # s at the start pose before the path starts, as the main job's hold
    duration = traj.duration + hold + 0.4
    n = int(round(duration * RATE))
    t_all = np.arange(n) * ts
    gen_period = 1.0 / GENERATOR_RATE
    t_gen = np.floor(t_all / gen_period + 1e-9) * gen_period  # the newest generator sample
    samples = traj.sample_many(np.maximum(t_all - hold, -1.0))
    gen = traj.sample_many(t_gen - hold)
    start = tuple(float(v) for v in samples.q[0])
    plant = PantographPlant(plant_config or PlantConfig(), ts)
    plant.reset(start)
    obs.reset(start, (0.0, 0.0))
    ctrl.reset(start, (0.0, 0.0), (0.0, 0.0))
    uses_measurement = getattr(ctrl, "uses_measurement", False)
    has_preview = hasattr(ctrl, "set_preview")
    preview_steps = PREVIEW_PERIOD * np.arange(1, PREVIEW_POINTS + 1)
    meas = np.zeros((n, 2))
    true = np.zeros((n, 2))
    est = np.zeros((n, 2))
    volts = np.zeros((n, 2))
    last_gen = [-1.0]

    def law(k, y, applied):
        t = t_all[k]
        out = obs.update(y, applied)
        tg = t_gen[k]
        if has_preview and tg != last_gen[0]:
            future = traj.sample_many(tg - hold + preview_steps).q
            ctrl.set_preview(preview_steps, future, stamp=tg)
        last_gen[0] = tg
        dt = t - tg
        rq, rv, ra = gen.q[k], gen.qd[k], gen.qdd[k]
        if 0.0 < dt <= MAX_EXTRAPOLATION:
            rq, rv = rq + dt * (rv + 0.5 * dt * ra), rv + dt * ra
        feedback = y if uses_measurement else out.position
        meas[k] = y
        true[k] = plant.position
        est[k] = out.position
        volts[k] = applied
        if has_preview:
            return ctrl.compute(rq, rv, ra, feedback, out.velocity, stamp=t)
        return ctrl.compute(rq, rv, ra, feedback, out.velocity)

    started = time.perf_counter()
    run_loop(plant, law, n, actuate=_slew_limited)
    wall = time.perf_counter() - started
    ex, ey = forward_kinematics(meas[:, 0], meas[:, 1])
    err = np.hypot(samples.xy[:, 0] - ex, samples.xy[:, 1] - ey)
    second = t_all >= hold + 0.5 * traj.duration
    on_path = t_all >= hold
    return {
        "controller": controller, "observer": observer,
        "rms_mm": float(np.sqrt(np.mean(err[second] ** 2)) * 1e3),
        "max_mm": float(err[on_path].max() * 1e3),
        "tv": float(total_variation(t_all[on_path], volts[on_path]).sum()),
        "wall_s": wall,
        "t": t_all, "err": err, "volts": volts, "true": true, "est": est, "ref": samples.q,
        "second": second,
    }


def step(controller: str, observer: str, target_deg=(23.65, 0.0), params: dict | None = None,
         duration: float = 1.0, plant_config=None, budget: bool = True) -> dict:
    """Run a joint step from rest at 0 to ``target_deg``, same loop as :func:`run`.

    The main job's MPC step 7.2.1: a constant reference/joints, no preview; 1 % settling,
    overshoot and |e_ss| of joint A as the main job computes them (on the encoder angle).
    """
    from pantograph_control.metrics import step_metrics, total_variation
    from pantograph_sim.plant import PantographPlant, PlantConfig

    ctrl, obs = _controller_and_observer(controller, observer, params, budget)
    ts = 1.0 / RATE
    n = int(round(duration * RATE))
    target = np.radians(target_deg)
    plant = PantographPlant(plant_config or PlantConfig(), ts)
    plant.reset((0.0, 0.0))
    obs.reset((0.0, 0.0), (0.0, 0.0))
    ctrl.reset((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    meas = np.zeros((n, 2))
    volts = np.zeros((n, 2))
    z = np.zeros(2)

    def record(k, y, applied, command):
        meas[k] = y
        volts[k] = applied

    run_loop(plant, observer_controller_law(obs, ctrl, lambda k: (target, z, z)), n,
             actuate=_slew_limited, on_tick=record)
    t = np.arange(n) * ts
    m = step_metrics(t, meas[:, 0], float(target[0]), t_step=0.0, final_window=0.2)
    return {"settling_s": m.settling_time, "overshoot_pct": m.overshoot,
            "e_ss_deg": abs(math.degrees(m.steady_state_error)),
            "tv": float(total_variation(t, volts).sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="*",
                    help="controller:observer pairs (default: the six SF pairs + mpc:kalman)")
    ap.add_argument("--params", default="{}", help="controller parameters (JSON) for every pair")
    ap.add_argument("--revolutions", type=float, default=2.0)
    ap.add_argument("--shape", default="circle", choices=("circle", "square"))
    ap.add_argument("--no-budget", action="store_true",
                    help="MPC without its time budget (deterministic)")
    ap.add_argument("--step", action="store_true",
                    help="also the 23.65 deg joint-A step of each pair")
    args = ap.parse_args(argv)
    pairs = [tuple(p.split(":")) for p in args.pairs] if args.pairs else SF_PAIRS + [("mpc",
                                                                                      "kalman")]
    params = json.loads(args.params)
    print(f"{'controller':22s} {'observer':11s} {'RMS mm':>7s} {'max mm':>7s} {'TV V/s':>8s}")
    for c, o in pairs:
        r = run(c, o, params, args.revolutions, shape=args.shape, budget=not args.no_budget)
        line = f"{c:22s} {o:11s} {r['rms_mm']:7.3f} {r['max_mm']:7.3f} {r['tv']:8.1f}"
        if args.step:
            s = step(c, o, params=params, budget=not args.no_budget)
            line += (f"   step {s['settling_s'] * 1e3:.0f} ms {s['overshoot_pct']:.2f} % "
                     f"{s['e_ss_deg']:.3f} deg TV {s['tv']:.1f}")
        print(line + f"   ({r['wall_s']:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
