#!/usr/bin/env python3
"""Lockstep speed of the full pipeline over topics (issue 8): simulated seconds per wall second.

The simulator in ``mode: lockstep`` advances one period as soon as the command answering the
current tick arrives (DESIGN section 3), publishing ``/clock``; observer (Kalman) and controller
(LQ) run with ``rate`` = the tick rate, ik on message stamps, and trajectory_generator at its own
rate from the YAML (200 Hz, at most the tick rate; ``--generator-rate``) streaming a circle
(PathRequest('circle')) on ``use_sim_time`` (the other nodes work on message stamps), all in one
process on one executor, as bringup and the main job run them (``lockstep_timeout`` 0.02 s,
``lockstep_retries`` 50). Each configuration runs in a fresh child process for ``--duration``
wall seconds after a warm-up.

Reported: simulated s per wall s (target >= 2x real time at 1 kHz), simulated s per CPU s of the
process (what an idle core would give), wall time per tick, and the ticks that had to be
re-published or forced (``missed_ticks``: a lockstep timeout; should be 0).

Run:
    .venv/bin/python bench/bench_lockstep.py                 # 500 and 1000 Hz x 2 executors, ~40 s
    .venv/bin/python bench/bench_lockstep.py --duration 30 --rates 1000 --executors events
    --profile
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402

TARGET_SPEED = 2.0  # x real time at 1 kHz (issue 8)


def spin_function(exe, how: str, node, period: float = 0.05):
    """One turn of the executor loop.

    ``once`` = spin_once(timeout), as the main job spins in lockstep; ``slice`` = every event of a
    50 ms slice in one call, as node_support.spin_nodes (bringup) spins (``SliceSpinner``: a timer
    on ``node`` ends the slice); ``future`` = spin_until_future_complete on a future that never
    completes, with the timeout alone (it never returns here: the EventsExecutor checks the
    deadline only when its queue is empty).
    """
    if how == "once":
        return lambda: exe.spin_once(timeout_sec=period)
    if how == "slice":
        from pantograph_common.node_support import SliceSpinner

        return SliceSpinner(exe, node, period).spin
    if how == "future":
        from rclpy.task import Future

        never = Future()
        return lambda: exe.spin_until_future_complete(never, timeout_sec=period)
    raise ValueError(f"unknown spin {how!r}")


def child_run(args: argparse.Namespace) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import make_executor
    from pantograph_control.stack_assembly import stack_specs

    rate, kind = float(args.child_rate), args.child_executor
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    specs = {s.role: s for s in stack_specs(mode="lockstep", rate=rate, params=C.PARAMS_FILE)}
    sim = specs["driver"].build(C.PARAMS_FILE, auto_enable=True, lockstep_timeout=0.02,
                                lockstep_retries=50)

    def monitor(name: str) -> dict:
        return {name: args.monitor_rate} if args.monitor_rate is not None else {}

    # the generator at its own rate from the YAML (200 Hz), at most the loop's: as the main job
    # runs it
    generator = specs["trajectory_generator"]
    if args.generator_rate:
        generator.overrides["rate"] = args.generator_rate
    generator_rate = generator.overrides["rate"]
    gen = generator.build(C.PARAMS_FILE)
    # as bringup / main job: only the generator runs on /clock (the others work on message stamps)
    nodes = [sim,
             specs["observer"].build(C.PARAMS_FILE),
             specs["controller"].build(C.PARAMS_FILE, **monitor("state_publish_rate")),
             specs["ik"].build(C.PARAMS_FILE, **monitor("end_effector_rate")),
             gen]
    exe = make_executor(kind)
    for node in nodes:
        exe.add_node(node)
    result: dict = {"rate": rate, "executor": kind, "spin": args.spin,
                    "generator_rate": generator_rate,
                    "monitor_rate": nodes[2].get_parameter("state_publish_rate").value}
    spin = spin_function(exe, args.spin, sim)
    try:
        deadline = time.monotonic() + 20
        while sim.tick_count < 50 and time.monotonic() < deadline:
            spin()
        accepted, message = C.start_circle(gen, spin, 40.0)
        if not accepted:
            raise RuntimeError(f"circle refused: {message}")
        t_end = time.monotonic() + args.warmup
        while time.monotonic() < t_end:
            spin()
        profiler = C.make_profiler(args.profile)
        ticks0, missed0 = sim.tick_count, sim.missed_ticks
        snap = C.cpu_snapshot()
        cpu0, wall0 = time.process_time(), time.monotonic()
        C.spin_until(spin, wall0 + args.duration, profiler)
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        ticks = sim.tick_count - ticks0
        simulated = ticks / rate
        result.update({"ticks": ticks, "simulated_s": simulated, "wall_s": wall, "cpu_s": cpu,
                       "speed": simulated / wall, "cpu_speed": simulated / cpu if cpu > 0
                       else math.nan,
                       "us_per_tick": 1e6 * wall / max(ticks, 1), "missed": sim.missed_ticks
                       - missed0,
                       "controller_commands": nodes[2].counters["commands"],
                       "repeated": nodes[2].counters["repeated_stamps"], "load": C.load(),
                       "machine": C.machine_shares(snap)})
        if profiler is not None:
            result["profile_cumulative"] = C.profile_table(profiler, 25)
            result["profile_own"] = C.profile_table_by_own(profiler, 15)
    finally:
        sim.on_shutdown()
        for node in nodes:
            exe.remove_node(node)
        exe.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=182)
    parser.add_argument("--rates", default="500,1000")
    parser.add_argument("--executors", default="events,single_threaded")
    parser.add_argument("--duration", type=float, default=6.0,
                        help="measured wall seconds per configuration")
    parser.add_argument("--warmup", type=float, default=1.5)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--spin", default="once",
                        help="executor loop: once (spin_once(0.05), as the main job), slice (50 "
                             "ms slices, as spin_nodes), future "
                             "(spin_until_future_complete(never, 0.05): never returns with the "
                             "EventsExecutor); comma-separated for several")
    parser.add_argument("--generator-rate", type=float, default=None,
                        help="the trajectory generator's rate [Hz] (default: its own in the YAML, "
                             "at most the loop's)")
    parser.add_argument("--monitor-rate", type=float, default=None,
                        help="the controller's state_publish_rate and the ik's end_effector_rate "
                             "[Hz] (default: the YAML's, 100 Hz; 0 = every tick, as the main job "
                             "runs)")
    parser.add_argument("--json", type=pathlib.Path)
    parser.add_argument("--child-rate", help=argparse.SUPPRESS)
    parser.add_argument("--child-executor", help=argparse.SUPPRESS)
    args = C.parse_arguments(parser, argv)
    if args.child_rate:
        return C.print_child_result(child_run(args))
    _snap = C.cpu_snapshot()
    print(C.header("Lockstep pipeline (full stack over topics, one process)"))
    if not args.source and C.stale_install_files():
        print(
            "- warning: install/ differs from the source tree in "
            f"{', '.join(C.stale_install_files())}\n")
    results = []
    for spin in [s for s in args.spin.split(",") if s]:
        for kind in [k for k in args.executors.split(",") if k]:
            for rate in [float(r) for r in args.rates.split(",") if r]:
                argv_child = [sys.executable, os.path.abspath(__file__), "--child-rate", str(rate),
                              "--child-executor", kind, "--duration", str(args.duration),
                              "--warmup",
                              str(args.warmup), "--domain", str(args.domain), "--spin", spin] \
                    + (["--source"] if args.source else []) + (["--profile"] if args.profile
                                                               else []) \
                    + (["--generator-rate", str(args.generator_rate)] if args.generator_rate
                       else []) \
                    + (["--monitor-rate", str(args.monitor_rate)]
                       if args.monitor_rate is not None else [])
                code, out, err = C.run_child(argv_child, args.duration + 60)
                line = next((s for s in out.splitlines() if s.startswith("RESULT ")), None)
                why = (f"no result within {args.duration + 60:.0f} s (child killed)\n"
                       if code is None else "")
                results.append(json.loads(line[7:]) if line else
                               {"rate": rate, "executor": kind, "spin": spin, "error": why
                                + (err or out)[-2000:]})
    rows = []
    for r in results:
        if "error" in r:
            rows.append((r["executor"], r["spin"], f"{r['rate']:g}", "", "", "error", "", "", "",
                         "", "", ""))
            continue
        target = f"{r['speed'] / TARGET_SPEED:.2f}" if r["rate"] == 1000 else "-"
        rows.append((r["executor"], r["spin"], f"{r['rate']:g}", f"{r['generator_rate']:g}",
                     f"{r['monitor_rate']:g}" if r["monitor_rate"] else "every tick",
                     f"{r['speed']:.2f}x", target, f"{r['cpu_speed']:.2f}x",
                     f"{r['us_per_tick']:.0f}", f"{r['simulated_s']:.2f} s in {r['wall_s']:.1f} s",
                     str(r["missed"]), r["machine"]))
    print(C.table(("executor", "spin", "rate [Hz]", "generator [Hz]",
                   "controller/state, end_effector [Hz]", "sim s / wall s", "vs 2x (1 kHz)",
                   "sim s / CPU s", "wall us per tick",
                   "simulated", "lockstep timeouts", "machine busy / steal [%]"), rows))
    for r in results:
        if "error" in r:
            print(f"\n{r['executor']} {r['rate']:g} Hz failed:\n```\n{r['error']}\n```")
        if "profile_cumulative" in r:
            print(
                f"\n### cProfile, lockstep {r['executor']} {r['rate']:g} Hz, top by cumulative "
                "time\n")
            print(r["profile_cumulative"])
            print("\ntop by own time\n")
            print(r["profile_own"])
    print(f"\n{C.machine_state(_snap)}")
    return C.write_json(args.json, results)


if __name__ == "__main__":
    raise SystemExit(main())
