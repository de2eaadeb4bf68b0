#!/usr/bin/env python3
"""Benchmark of the MPC core (issue 6; report 7; DESIGN §5): solver choice, timing, performance.

Pure core, no ROS: ``pantograph_control.mpc`` in closed loop with ``pantograph_sim.plant``
(dead zone / Stribeck friction, 10 ms delay, 4096-count encoder, configuration-dependent tau).

1. Solver table: for every CasADi conic plugin that loads, N in (10, 20, 30), both layouts
   (two per-joint QPs, or one block-diagonal QP), a closed-loop run of ``--solves`` ticks at
   200 Hz through steps with saturation, a circle with preview and a reference outside the
   7.2.3 joint box (soft constraints active); ``solve()`` wall time median / p99 / max and
   failures (each failure would be an LQ-fallback tick in the node).
2. Performance with the default configuration (N = 20, Ts = 5 ms): 25 deg step (settling 1 %,
   overshoot, |e_ss|), 2 cm circle at 1.25 rad/s (RMS end-effector error after the first
   revolution), 2.5 cm square (max corner error), soft box (violation).

Run:  .venv/bin/python bench/bench_mpc_solvers.py            (~3 min on a quiet 2-core machine; 10
under load)
      .venv/bin/python bench/bench_mpc_solvers.py --quick    (fewer solves, a smoke test)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ("pantograph_control", "pantograph_sim", "pantograph_kinematics", "pantograph_common"):
    _p = os.path.join(_ROOT, _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

from pantograph_common.loop import SubStepped, run_loop  # noqa: E402
from pantograph_control.mpc import MpcConfig, MpcController, available_solvers  # noqa: E402
from pantograph_control.mpc_estimator import OffsetFreeEstimator, OffsetFreeEstimatorConfig  # noqa: E402
from pantograph_kinematics.kinematics import forward_kinematics, inverse_kinematics  # noqa: E402
from pantograph_sim.plant import PantographPlant, PlantConfig  # noqa: E402

STEP = math.radians(25.0)
CIRCLE_CENTER_JOINTS = (0.2, -0.2)  # inside the 7.2.3 box with the whole 2 cm circle
NOISE_LEVELS = (2e-4, 5e-4)  # rad, Gaussian on top of the encoder quantisation ("noise on")


# --------------------------------------------------------------------------- references
def circle_reference(radius=0.02, omega=1.25, center=CIRCLE_CENTER_JOINTS):
    cx, cy = forward_kinematics(*center)

    def ref(t):
        t = np.asarray(t, dtype=float)
        x, y = cx + radius * np.cos(omega * t), cy + radius * np.sin(omega * t)
        a, b = inverse_kinematics(x, y)
        return np.stack([a, b], -1), np.stack([x, y], -1)

    return ref


def square_reference(side=0.025, period=2 * math.pi / 1.25, center=CIRCLE_CENTER_JOINTS):
    cx, cy = forward_kinematics(*center)
    h = side / 2
    corners = np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h],
                        [cx - h, cy - h]])

    def ref(t):
        s = (np.asarray(t, dtype=float) % period) / period * 4.0
        i = np.minimum(np.floor(s).astype(int), 3)
        f = (s - i)[..., None]
        p = corners[i] * (1 - f) + corners[i + 1] * f
        a, b = inverse_kinematics(p[..., 0], p[..., 1])
        return np.stack([a, b], -1), p

    return ref, corners


def dist_to_polyline(p, corners):
    d = np.full(p.shape[0], np.inf)
    for a, b in zip(corners[:-1], corners[1:]):
        ab = b - a
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
        d = np.minimum(d, np.linalg.norm(p - (a + t[:, None] * ab), axis=1))
    return d


def timing_reference(t):
    """Joint reference for the timing run: steps (saturating), circle, outside the box."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (2,))
    circ = circle_reference()
    seg = t % 10.0
    m1 = seg < 1.0
    m2 = (seg >= 1.0) & (seg < 2.0)
    m3 = (seg >= 2.0) & (seg < 8.0)
    m4 = seg >= 8.0
    out[m1] = (STEP, -STEP)
    out[m2] = (0.0, 0.0)
    if np.any(m3):
        out[m3] = circ(seg[m3] - 2.0)[0]
    out[m4] = (0.7, -0.7)  # outside theta_A <= 0.5, theta_B >= -0.5: soft constraints active
    return out


# --------------------------------------------------------------------------- closed loop
def closed_loop(cfg, ref_fn, duration, *, estimator="offset-free", noise=0.0, plant_dt=None,
                x_init=(0.0, 0.0),
                preview=True):
    """Run MPC + estimator + plant.

    Returns dict of arrays (t, true position, u, solve times, fails).
    """
    ts, n = cfg.Ts, cfg.N
    pdt = plant_dt or ts
    sub = int(round(ts / pdt))
    plant = PantographPlant(PlantConfig(measurement_noise_std=noise), dt=pdt)
    plant.reset(x_init)
    mpc = MpcController(cfg)
    if estimator == "offset-free":
        est = OffsetFreeEstimator(OffsetFreeEstimatorConfig(
            Ts=ts, computation_delay_s=cfg.computation_delay_s))
        est.reset(x_init)
    elif estimator == "kalman":
        # the observer node's filter (report 6.3)
        from pantograph_control.observers import KalmanObserver

        est = KalmanObserver(ts)
        est.reset(x_init)
    steps = int(round(duration / ts))
    t_out = np.empty(steps)
    sub_pos = []
    us = np.empty((steps, 2))
    times = np.empty(steps)
    cpu = np.empty(steps)
    fails = [0]
    statuses = {}

    def law(k, y, u_prev):  # u_prev: the voltage applied over this tick (one-sample delay)
        t = k * ts
        dist = None
        if estimator == "offset-free":
            x, dist = est.update(y, u_prev)
        elif estimator == "kalman":
            o = est.update(y, u_prev)  # u_prev is the voltage applied over the last period
            x = np.column_stack([o.position, o.velocity])
        else:
            x = np.column_stack([plant.position, plant.velocity])
        grid = t + ts * np.arange(1, n + 1) if preview else np.array([t])
        preview_k = ref_fn(grid)
        c0 = time.thread_time()
        res = mpc.solve(x, u_prev, preview_k, input_disturbance_v=dist)
        cpu[k] = time.thread_time() - c0
        times[k] = res.solve_time_s
        if res.success:
            u = res.u
        else:
            fails[0] += 1
            statuses[res.status] = statuses.get(res.status, 0) + 1
            u = mpc.lq_command(x, ref_fn(np.array([t]))[0])  # the node's fallback
        t_out[k] = t + ts
        us[k] = u
        return u

    run_loop(SubStepped(plant, sub, lambda p: sub_pos.append(p.position)), law, steps, finish=True)
    pos = np.array(sub_pos)[sub - 1::sub]  # at the end of each tick
    fails = fails[0]
    return dict(t=t_out, pos=pos, u=us, times=times, cpu=cpu, fails=fails, statuses=statuses,
                sub_t=pdt * np.arange(1, len(sub_pos) + 1), sub_pos=np.array(sub_pos))


def step_metrics(t, y, target, tail_s=0.1):
    """Return the step's metrics.

    (1 % settling time s, overshoot %, |e_ss| deg = |mean error| over the last ``tail_s``, max
    |error| deg over that tail (ripple from noise / stick-slip)).
    """
    e = np.abs(y - target)
    out = np.nonzero(e > 0.01 * abs(target))[0]
    settle = 0.0 if out.size == 0 else (t[out[-1] + 1] if out[-1] + 1 < t.size else math.inf)
    over = max(0.0, (np.max(np.sign(target) * y) - abs(target)) / abs(target) * 100.0)
    tail = t >= t[-1] - tail_s
    return settle, over, math.degrees(abs(np.mean(y[tail] - target))), math.degrees(e[tail].max())


# --------------------------------------------------------------------------- sections
def solver_table(solvers, horizons, n_solves, layouts):
    rows = []
    for solver in solvers:
        for n in horizons:
            for split in layouts:
                # the solver on every solve (not only when the unconstrained plan leaves a bound)
                cfg = MpcConfig(N=n, solver=solver, split_joints=split, time_budget_s=1.0,
                                explicit_unconstrained=False)
                run = closed_loop(cfg, timing_reference, n_solves * cfg.Ts)
                tt = run["times"][5:] * 1e3  # skip the first few (allocation)
                cc = run["cpu"][5:] * 1e3
                rows.append((solver, n, "2 x per joint" if split else "1 x joint", np.median(tt),
                             np.percentile(tt, 99), tt.max(), np.median(cc), np.percentile(cc, 99),
                             run["fails"], run["statuses"]))
                print(
                    f"  {solver:8s} N={n:2d} {'split' if split else 'joint'}: wall median "
                    f"{rows[-1][3]:.3f} ms"
                      f" p99 {rows[-1][4]:.3f} ms max {rows[-1][5]:.3f} ms; cpu median "
                      f"{rows[-1][6]:.3f} ms"
                      f" p99 {rows[-1][7]:.3f} ms; fails {run['fails']}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=2000, help="closed-loop solves per table row")
    ap.add_argument("--quick", action="store_true", help="300 solves, N=20 only")
    ap.add_argument("--solvers", nargs="*", default=None)
    args = ap.parse_args(argv)
    n_solves = 300 if args.quick else args.solves
    horizons = (20,) if args.quick else (10, 20, 30)
    # qrqp (CasADi's own active-set) also loads, but is not one of the candidates and is
    # pathologically slow on the soft-constrained problems (p99 > 100 ms measured): --solvers qrqp
    solvers = args.solvers or [s for s in available_solvers() if s != "qrqp"]
    print(f"command: {' '.join([os.path.relpath(sys.executable, _ROOT)] + sys.argv)}")
    print(f"solvers that load: {', '.join(available_solvers())}")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (wall-time "
          "tails include scheduling by other processes; CPU = thread time in solve())\n")

    print("1) solve time over a closed-loop run (Ts = 5 ms, dead zone, delay, quantisation)")
    rows = solver_table(solvers, horizons, n_solves, (True, False))
    period_ms = 5.0
    lines = [
        "| solver | N | QP layout | wall median ms | wall p99 ms | wall max ms | wall p99 / "
        f"period | CPU median ms | CPU p99 ms | failures / {n_solves} |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s, n, lay, med, p99, mx, cmed, cp99, fails, _ in rows:
        lines.append(
            f"| {s} | {n} | {lay} | {med:.3f} | {p99:.3f} | {mx:.3f} | "
            f"{p99 / period_ms * 100:.1f} % | {cmed:.3f} | {cp99:.3f} | {fails} |")
    table = "\n".join(lines)
    print(f"load average at end of table: {os.getloadavg()[0]:.2f}")
    print("\n" + table + "\n")
    fail_notes = [f"{s} N={n} {lay}: {st}" for s, n, lay, *_, st in rows if st]
    if fail_notes:
        print("failure statuses:")
        for f in fail_notes:
            print("  " + f)

    print(f"\n2) performance, default MpcConfig (N = 20, Ts = 5 ms, solver {MpcConfig().solver}), "
          "plant dt = 1 ms")
    cfg = MpcConfig(time_budget_s=1.0)
    perf = ["| scenario | estimate | noise | result |", "|---|---|---|---|"]
    step_ref = lambda t: np.tile([STEP, -STEP], (np.size(t), 1))  # noqa: E731
    for est in ("true state", "offset-free", "kalman"):
        for noise in (0.0,) + NOISE_LEVELS:
            if est == "true state" and noise:
                continue
            run = closed_loop(cfg, step_ref, 1.0, estimator=est, noise=noise, plant_dt=0.001)
            ma = step_metrics(run["sub_t"], run["sub_pos"][:, 0], STEP)
            mb = step_metrics(run["sub_t"], -run["sub_pos"][:, 1], STEP)
            res = (
                f"A: settle {ma[0] * 1e3:.0f} ms, overshoot {ma[1]:.2f} %, e_ss {ma[2]:.3f} deg "
                f"(tail max {ma[3]:.3f}); B: {mb[0] * 1e3:.0f} ms, {mb[1]:.2f} %, {mb[2]:.3f} deg "
                f"({mb[3]:.3f})")
            perf.append(
                f"| 25 deg step | {est} | {'encoder + %.1g rad' % noise if noise else 'encoder'} "
                f"| {res} |")
            print("  " + perf[-1], flush=True)
    period = 2 * math.pi / 1.25
    for name, (rf, corners) in (("circle 2 cm, 1.25 rad/s", (circle_reference(), None)),
                                ("square 2.5 cm, same period", square_reference())):
        for est in ("offset-free", "true state"):
            for prev in (True, False):
                x0 = tuple(rf(np.array([0.0]))[0][0])
                run = closed_loop(cfg, lambda t: rf(t)[0], 2 * period, estimator=est,
                                  plant_dt=0.001,
                                  x_init=x0, preview=prev)
                ee = np.column_stack(forward_kinematics(run["sub_pos"][:, 0], run["sub_pos"][:,
                                                                                             1]))
                want = rf(run["sub_t"])[1]
                err = np.linalg.norm(ee - want, axis=1)
                late = run["sub_t"] >= period
                if corners is None:
                    res = (
                        f"RMS {np.sqrt(np.mean(err[late] ** 2)) * 1e3:.3f} mm, max "
                        f"{err[late].max() * 1e3:.3f} mm (first revolution max "
                        f"{err[~late].max() * 1e3:.3f} mm)")
                else:
                    dev = dist_to_polyline(ee, corners)
                    res = (
                        f"max path deviation (corners) {dev[late].max() * 1e3:.3f} mm, RMS "
                        f"tracking {np.sqrt(np.mean(err[late] ** 2)) * 1e3:.3f} mm")
                perf.append(
                    f"| {name}, {'preview' if prev else 'constant ref'} | {est} | encoder | {res} "
                    "|")
                print("  " + perf[-1], flush=True)
    run = closed_loop(cfg, lambda t: np.tile([0.7, -0.7], (np.size(t), 1)), 1.0,
                      estimator="offset-free",
                      plant_dt=0.001)
    viol = max(run["sub_pos"][:, 0].max() - 0.5, -0.5 - run["sub_pos"][:, 1].min())
    perf.append(
        "| reference (0.7, -0.7) rad outside the box (0.5, -0.5) | offset-free | encoder | max "
        f"violation {viol * 1e3:.2f} mrad ({math.degrees(viol):.3f} deg) |")
    print("  " + perf[-1])
    print("\n" + "\n".join(perf))


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
