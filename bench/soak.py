#!/usr/bin/env python3
"""Soak of the stack at the control rate (issue 9; RELIABILITY.md).

Memory, deadline misses, end state.

The five nodes (simulator in realtime mode -- a steady-clock timer at ``rate`` -- observer,
controller, ik, trajectory_generator) run in this process on one EventsExecutor, with the stack's
parameter file, while the trajectory generator follows one long circle (as many revolutions as the
run needs, so the state of a path that runs for the whole soak is what is measured). Every
``--interval`` seconds the script samples:

- memory: the memory blocks Python holds (``sys.getallocatedblocks()``: one per small object, no
  overhead, so a list that gains an element per tick shows at once) and the resident set size
  (``/proc/self/statm``);
- deadline misses: the driver's ticks and missed ticks (a tick later than 1.5 periods) in the
  interval, and the p99 tick period;
- the end effector's tracking error (controller/state error, joint space, RMS and max [rad]).

Sampling starts after ``--warmup`` seconds of the circle; the driver's window of its last 5000
tick periods (bounded by design, one float per tick) is left out of the block count. Verdict:

- memory does not grow: the least-squares slope of the blocks held is below ``--max-growth``
  blocks/s (default 100: one object per tick at 1 kHz is 1000/s), and the resident set grows by
  less than 1 MiB per minute;
- deadline misses show no trend: the least-squares trend of the per-interval miss fraction over
  the run is below ``--miss-tolerance`` (absolute; default 5 %: on a shared machine the others'
  load moves the miss rate too);
- the end state equals a short run's: the tracking error RMS of the last interval is within
  ``2 x + 0.2 mrad`` of the first interval's, and the driver is still ENABLED.

Run (10 minutes, the issue's soak):  python bench/soak.py --duration 600
The CI form (tests/test_faults_soak.py) runs ``soak(duration=5, interval=1, warmup=3,
mode="lockstep")``: lockstep, so that the others' load on the shared CI machine cannot move the
loop's dynamics. Exit code 0 when every verdict holds. ``--json FILE`` writes the samples and the
verdicts.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time
from dataclasses import asdict, dataclass, field

ROOT = pathlib.Path(__file__).resolve().parents[1]
PARAMS_FILE = ROOT / "pantograph_control" / "config" / "pantograph.yaml"


@dataclass
class Sample:
    t: float  # s since the start
    rss: int  # bytes
    # memory blocks Python holds (sys.getallocatedblocks(): no overhead, one per small object)
    blocks: int
    ticks: int
    missed: int
    period_p99: float  # s
    error_rms: float  # rad
    error_max: float  # rad
    state: str


@dataclass
class Result:
    samples: list[Sample] = field(default_factory=list)
    memory_slope: float = math.nan  # bytes/s
    miss_first: float = math.nan
    miss_last: float = math.nan
    verdicts: dict[str, bool] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.verdicts) and all(self.verdicts.values())


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _slope(xs: list[float], ys: list[float]) -> float:
    import numpy as np

    if len(xs) < 2:
        return 0.0
    return float(np.polyfit(np.asarray(xs), np.asarray(ys, dtype=float), 1)[0])


def soak(duration: float = 600.0, interval: float = 10.0, rate: float = 1000.0,
         warmup: float = 20.0,
         max_growth: float = 100.0, miss_tolerance: float = 0.05, mode: str = "realtime",
         log=print) -> Result:
    """Run the soak for ``duration`` s after ``warmup`` s; see the module docstring.

    rclpy must be initialised by the caller. ``mode="lockstep"``: the simulator ticks when the
    command arrives (simulated time, the others on /clock): the loop's dynamics do not depend on
    the machine's load, a "missed tick" is one advanced without a command after
    ``lockstep_timeout``.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor

    from pantograph_common.node_support import LOOP_QOS
    from pantograph_control.stack_assembly import stack_specs
    from pantograph_kinematics.path_spec import PathRequest
    from pantograph_msgs.msg import ControllerState

    if mode not in ("realtime", "lockstep"):
        raise ValueError(f"mode must be realtime or lockstep, got {mode!r}")
    driver = dict(auto_enable=True)
    others: dict = {}
    if mode == "lockstep":
        driver.update(lockstep_timeout=0.05, lockstep_retries=0)
        others = {"use_sim_time": True}
    specs = stack_specs(mode=mode, rate=rate, params=PARAMS_FILE)
    extra = {"driver": driver, "observer": others, "controller": others,
             "ik": dict(marker_rate=0.0, **others), "trajectory_generator": others}
    nodes = [spec.build(PARAMS_FILE, **extra[spec.role]) for spec in specs]
    sim, generator = nodes[0], nodes[4]
    probe = rclpy.create_node(f"soak_probe_{os.getpid()}", namespace="/pantograph")
    errors: list[float] = []
    probe.create_subscription(ControllerState, "controller/state",
                              lambda m: errors.append(max(abs(e) for e in m.error)), LOOP_QOS)
    executor = EventsExecutor()
    for node in (*nodes, probe):
        executor.add_node(node)
    result = Result()
    try:
        def spin(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)

        spin(1.0)  # discovery; the loop holds the home pose
        # >= the wall time (lockstep: slower or faster)
        revolutions = max(1.0, math.ceil((duration + warmup + 5.0) / 5.0))
        if mode == "lockstep":
            revolutions *= 4
        accepted, message, _ = generator.start(PathRequest("circle", revolutions=revolutions))
        if not accepted:
            raise RuntimeError(f"the soak path was refused: {message}")
        spin(warmup)  # the approach to the circle; bounded buffers fill up
        t0 = time.monotonic()
        ticks, missed = sim.tick_count, sim.missed_ticks
        while time.monotonic() - t0 < duration:
            errors.clear()
            spin(interval)
            stats = sim.loop_statistics()
            e = errors or [math.nan]
            sample = Sample(
                t=time.monotonic() - t0, rss=_rss(),
                # the driver's window of the last 5000 tick periods (bounded by design) fills
                # during the first seconds at the control rate: its floats are not counted as
                # growth
                blocks=sys.getallocatedblocks() - len(getattr(sim, "_tick_periods", ())),
                ticks=sim.tick_count - ticks, missed=sim.missed_ticks - missed,
                period_p99=stats["period_p99_s"], error_rms=math.sqrt(sum(x * x for x in e)
                                                                      / len(e)),
                error_max=max(e), state=sim.safety.state.name)
            ticks, missed = sim.tick_count, sim.missed_ticks
            result.samples.append(sample)
            log(f"t={sample.t:7.1f} s  rss={sample.rss / 2**20:7.1f} MiB  blocks={sample.blocks}  "
                f"ticks={sample.ticks} missed={sample.missed}  p99={sample.period_p99 * 1e3:.2f} "
                f"ms  error rms={sample.error_rms * 1e3:.3f} mrad  {sample.state}")
    finally:
        for node in (*nodes, probe):
            executor.remove_node(node)
        executor.shutdown()
        sim.on_shutdown()
        for node in (*nodes, probe):
            node.destroy_node()
    return judge(result, max_growth, miss_tolerance)


def judge(result: Result, max_growth: float, miss_tolerance: float = 0.05) -> Result:
    s = result.samples
    if len(s) < 3:
        result.verdicts["enough samples"] = False
        result.reasons["enough samples"] = f"{len(s)} samples"
        return result
    t = [x.t for x in s]
    result.memory_slope = _slope(t, [x.blocks for x in s])
    rss_slope = _slope(t, [x.rss for x in s])
    grows = result.memory_slope < max_growth and rss_slope < 2 ** 20 / 60
    result.verdicts["memory does not grow"] = grows
    result.reasons["memory does not grow"] = (
        f"{result.memory_slope:.0f} blocks/s (limit {max_growth:.0f}), resident "
        f"{rss_slope * 60 / 2**20:.2f} MiB/min (limit 1)")
    third = max(1, len(s) // 3)

    def miss_fraction(rows: list[Sample]) -> float:
        return sum(r.missed for r in rows) / max(1, sum(r.ticks for r in rows))

    result.miss_first, result.miss_last = miss_fraction(s[:third]), miss_fraction(s[-third:])
    trend = _slope(t, [x.missed / max(1, x.ticks) for x in s]) * (t[-1] - t[0])
    result.verdicts["deadline misses show no trend"] = trend <= miss_tolerance
    result.reasons["deadline misses show no trend"] = (
        f"miss fraction trend {trend:+.2%} over the run (limit {miss_tolerance:.0%}); "
        f"{result.miss_first:.2%} in the first third, {result.miss_last:.2%} in the last")
    first, last = s[0], s[-1]
    same = last.error_rms <= 2 * first.error_rms + 2e-4 and last.state == "ENABLED"
    result.verdicts["end state equals a short run's"] = same
    result.reasons["end state equals a short run's"] = (
        f"tracking error rms {first.error_rms * 1e3:.3f} -> {last.error_rms * 1e3:.3f} mrad, "
        f"driver {last.state}")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=600.0,
                        help="seconds of soak (default 600)")
    parser.add_argument("--interval", type=float, default=10.0, help="seconds between samples")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                        help="driver clock (default realtime: the control rate on the steady "
                             "clock)")
    parser.add_argument("--warmup", type=float, default=20.0,
                        help="seconds on the circle before the first sample")
    parser.add_argument("--max-growth", type=float, default=100.0,
                        help="limit of the held-blocks slope [1/s]")
    parser.add_argument("--miss-tolerance", type=float, default=0.05,
                        help="limit of the miss-fraction trend")
    parser.add_argument("--domain", type=int, default=189, help="ROS_DOMAIN_ID (default 189)")
    parser.add_argument("--json", type=pathlib.Path, help="write samples and verdicts here")
    args = parser.parse_args(argv)
    # DESIGN section 7: never the network
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        result = soak(args.duration, args.interval, args.rate, args.warmup, args.max_growth,
                      args.miss_tolerance,
                      args.mode)
    finally:
        rclpy.try_shutdown()
    for name, ok in result.verdicts.items():
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {result.reasons[name]}")
    if args.json:
        args.json.write_text(json.dumps({"samples": [asdict(x) for x in result.samples],
                                         "verdicts": result.verdicts, "reasons": result.reasons},
                                        indent=1))
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
