#!/usr/bin/env python3
"""CPU cost of the MPC on the controller node's per-tick path (issue 14 item 5), pure core, no ROS.

``pantograph_control.mpc_runtime.MpcRuntime`` as the controller node builds it (1 kHz driver, MPC
at 200 Hz, the node's declared MPC weights and friction compensation), in closed loop with
``pantograph_sim.plant`` (the simulator's plant: dead zone, 10 ms delay, 4096-count encoder) along
the 2 cm circle's joint motion with a 20-row preview every 5 ms, as in the lockstep stack. Measured
per call as thread CPU time (``time.thread_time_ns``, independent of the machine's other load):
``compute`` on the ticks that solve, on the ticks that hold, and ``MpcController.solve`` alone.

``--save FILE`` writes every tick's command (``.npy``); ``--compare FILE`` reports the largest
difference from such a file (the same law must give the same commands).

Run:  .venv/bin/python bench/bench_mpc_runtime.py [--seconds 6] [--save /tmp/ref.npy | --compare
/tmp/ref.npy]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ("pantograph_control", "pantograph_sim", "pantograph_kinematics"):
    _p = os.path.join(_ROOT, _pkg)
    if _p not in sys.path and "--source" in sys.argv:
        sys.path.insert(0, _p)

from pantograph_control.model import ServoModel  # noqa: E402
from pantograph_control.mpc_runtime import MpcRuntime  # noqa: E402
from pantograph_sim.plant import PantographPlant, PlantConfig  # noqa: E402

RATE = 1000.0
DT = 1.0 / RATE
PREVIEW = 0.005 * np.arange(1, 21)  # reference/preview points [s from its stamp] (ik node)
CENTER = (0.1, -0.1)  # rad
AMPLITUDE, OMEGA = 0.13, 1.25  # the 2 cm circle's joint motion
#: the controller node's declared MPC parameters (controller_node.py)
NODE_PARAMS = {"input_rate_weight": 0.5, "velocity_weight": 30.0, "friction_static": 0.25,
               "friction_coulomb": 0.0, "friction_stribeck_velocity": 0.1,
               "friction_smoothing": 0.02,
               "time_budget": 10.0}


def circle_joints(t):
    t = np.asarray(t, dtype=float)
    return np.stack([CENTER[0] + AMPLITUDE * np.cos(OMEGA * t), CENTER[1] + AMPLITUDE
                     * np.sin(OMEGA * t)], -1)


def run(seconds: float) -> dict:
    rt = MpcRuntime([ServoModel(), ServoModel()], RATE, None, 10.0, dict(NODE_PARAMS))
    plant = PantographPlant(PlantConfig(), dt=DT)
    t0 = 1.5
    plant.reset(tuple(circle_joints(t0)))
    rt.reset(plant.measure())
    solve = rt.mpc.solve
    solve_ns: list[int] = []

    def timed_solve(*a, **kw):
        s = time.thread_time_ns()
        r = solve(*a, **kw)
        solve_ns.append(time.thread_time_ns() - s)
        return r

    rt.mpc.solve = timed_solve
    written = np.zeros(2)
    cmd = np.zeros(2)
    cmds, solve_tick_ns, hold_tick_ns, err = [], [], [], []
    for k in range(int(round(seconds / DT))):
        t = t0 + k * DT
        if k > 0:
            plant.step(written)
        y = plant.measure()
        written = cmd
        t_ref = t - DT
        stamp = k * DT
        if k % rt.decimation == 0:
            rt.set_preview(PREVIEW, circle_joints(t_ref + PREVIEW), stamp=stamp - DT)
        n_before = rt.solves
        reference = circle_joints(t_ref)
        s = time.thread_time_ns()
        u = rt.compute(reference, (0.0, 0.0), (0.0, 0.0), y, (0.0, 0.0), stamp=stamp,
                       applied_voltage=written)
        el = time.thread_time_ns() - s
        (solve_tick_ns if rt.solves > n_before else hold_tick_ns).append(el)
        cmd = np.array(u)
        cmds.append(cmd)
        err.append(plant.position - circle_joints(t))
    return {"commands": np.array(cmds), "solve_tick_us": np.array(solve_tick_ns) / 1e3,
            "hold_tick_us": np.array(hold_tick_ns) / 1e3, "solve_us": np.array(solve_ns) / 1e3,
            "joint_error": np.array(err), "fallbacks": rt.fallbacks}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--save")
    ap.add_argument("--compare")
    ap.add_argument("--source", action="store_true", help="the source tree instead of install/")
    args = ap.parse_args(argv)
    c0 = time.process_time()
    r = run(args.seconds)
    cpu = time.process_time() - c0
    warm = 50
    st, ht = r["solve_tick_us"][warm // 5:], r["hold_tick_us"][warm:]
    sv = r["solve_us"][warm // 5:]
    per_tick = (st.sum() + ht.sum()) / (st.size + ht.size)
    print(
        f"{args.seconds:g} s at 1 kHz, MPC at 200 Hz; load {os.getloadavg()[0]:.2f}; process CPU "
        f"{cpu:.2f} s")
    for name, a in (("compute, solving tick", st), ("compute, holding tick", ht),
                    ("MpcController.solve", sv)):
        print(
            f"  {name:24s} mean {a.mean():7.1f} us  median {np.median(a):7.1f}  p99 "
            f"{np.percentile(a, 99):7.1f}  ({a.size} calls)")
    print(
        f"  compute, mean per tick   {per_tick:7.1f} us  (= {per_tick / 1e3:.3f} of a core at 1 "
        "kHz)")
    e = r["joint_error"][int(2 * np.pi / OMEGA / DT):]
    print(
        f"  joint RMS error after the first lap {1e3 * np.sqrt((e ** 2).mean()):.4f} mrad; "
        f"fallbacks {r['fallbacks']}")
    du = np.abs(np.diff(r["commands"], axis=0)).sum() / (args.seconds - DT)
    print(f"  command total variation (A + B) {du:.2f} V/s")
    if args.save:
        np.save(args.save, r["commands"])
    if args.compare:
        ref = np.load(args.compare)
        n = min(len(ref), len(r["commands"]))
        print(
            f"  max |command - reference| over {n} ticks: "
            f"{np.abs(ref[:n] - r['commands'][:n]).max():.3e} V")
    return 0


if __name__ == "__main__":
    sys.exit(main())
