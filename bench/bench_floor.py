#!/usr/bin/env python3
"""The rclpy floor under the closed loop (issue 8): the same 3-hop loop with no work in it.

Three nodes relay the stack's own message types with nothing else: a steady-clock timer in node
``tick`` publishes a JointState stamped t_k; node ``relay_a`` answers each with a StateEstimate,
``relay_b`` each StateEstimate with a VoltageCommand (same stamp), which returns to ``tick``. That
is the driver -> observer -> controller -> driver path with zero computation, so it shows what the
executor and the middleware alone cost and allow on this machine. Same metrics and method as
bench_loop.py (timestamps with time.perf_counter_ns at tick start, before the publish, at arrival).

Modes: ``events`` / ``single_threaded`` (one process), ``processes`` (three processes, events).

Run:  .venv/bin/python bench/bench_floor.py [--rates 250,500,1000] [--duration 5]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402

MODES = ("events", "single_threaded", "processes")


def make_nodes(which: tuple[str, ...], rate: float):
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from pantograph_common.node_support import LOOP_QOS
    from pantograph_msgs.msg import StateEstimate, VoltageCommand

    nodes = []
    if "tick" in which:
        class Tick(Node):
            def __init__(self) -> None:
                super().__init__("floor_tick", namespace="/pantograph")
                self.pub = self.create_publisher(JointState, "joint_states", LOOP_QOS)
                self.create_subscription(VoltageCommand, "cmd_voltage", self.on_cmd, LOOP_QOS)
                self.msg = JointState()
                self.msg.name = ["servo_a", "servo_b"]
                self.on = False
                self.ticks, self.pub_t, self.pub_stamp = [], [], []
                self.cmd_t, self.cmd_stamp = [], []
                self.create_timer(1.0 / rate, self.tick,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))

            def tick(self) -> None:
                t = time.perf_counter_ns()
                ns = time.time_ns()
                msg = self.msg
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                msg.position = [0.1, -0.1]
                msg.velocity = [0.0, 0.0]
                msg.effort = [0.5, -0.5]
                if self.on:
                    self.ticks.append(t)
                    self.pub_stamp.append(ns)
                    self.pub_t.append(time.perf_counter_ns())
                self.pub.publish(msg)

            def on_cmd(self, msg) -> None:
                if self.on:
                    self.cmd_t.append(time.perf_counter_ns())
                    self.cmd_stamp.append(msg.header.stamp.sec * 1_000_000_000
                                          + msg.header.stamp.nanosec)

        nodes.append(Tick())
    class Relay(Node):
        """Republish each message it receives, with its stamp, as one of ``out_type``."""

        def __init__(self, name: str, in_type, in_topic: str, out_type, out_topic: str,
                     fill) -> None:
            super().__init__(name, namespace="/pantograph")
            self.pub = self.create_publisher(out_type, out_topic, LOOP_QOS)
            self.create_subscription(in_type, in_topic, self.cb, LOOP_QOS)
            self.out = out_type()
            self.fill = fill

        def cb(self, msg) -> None:
            self.out.header.stamp = msg.header.stamp
            self.fill(self.out, msg)
            self.pub.publish(self.out)

    if "relay_a" in which:
        def position(out, msg) -> None:
            out.position = msg.position

        nodes.append(Relay("floor_relay_a", JointState, "joint_states", StateEstimate,
                           "state_estimate", position))
    if "relay_b" in which:
        def voltage(out, msg) -> None:
            out.voltage = [0.5, -0.5]

        nodes.append(Relay("floor_relay_b", StateEstimate, "state_estimate", VoltageCommand,
                           "cmd_voltage", voltage))
    del rclpy
    return nodes


def stats(node, period: float) -> dict:
    import numpy as np

    ticks = np.asarray(node.ticks, dtype=np.int64)
    pub_t = np.asarray(node.pub_t, dtype=np.int64)
    arrivals = {}
    for s, t in zip(node.cmd_stamp, node.cmd_t):
        arrivals.setdefault(s, t)
    nxt = np.searchsorted(ticks, pub_t, side="right")
    lat, in_time, judged, missing = [], 0, 0, 0
    for i in range(len(pub_t)):
        if nxt[i] >= len(ticks):
            break
        judged += 1
        t = arrivals.get(node.pub_stamp[i])
        if t is None:
            missing += 1
            continue
        lat.append((t - pub_t[i]) * 1e-6)
        in_time += t < ticks[nxt[i]]
    periods = np.diff(ticks) * 1e-6
    span = (ticks[-1] - ticks[0]) * 1e-9
    return {"rate_achieved": (len(ticks) - 1) / span, "period": C.summary(periods),
            "latency": C.summary(lat),
            "in_time_fraction": in_time / judged if judged else float("nan"), "missing": missing,
            "long_periods": int((periods > 1.5e3 * period).sum())}


def child(args: argparse.Namespace) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import (SliceSpinner, freeze_garbage_collector,
                                                    make_executor)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    rate, mode = float(args.child_rate), args.child_mode
    which = tuple(args.child_nodes.split(","))
    nodes = make_nodes(which, rate)
    exe = make_executor("events" if mode == "processes" else mode)
    for n in nodes:
        exe.add_node(n)
    freeze_garbage_collector()  # as node_support.spin_nodes does once a process's nodes are built
    spin = SliceSpinner(exe, nodes[0], 0.05).spin  # as spin_nodes spins
    procs = []
    try:
        if "tick" not in which:  # a relay process: spin until SIGINT
            stop = {"v": False}
            signal.signal(signal.SIGINT, lambda *_: stop.__setitem__("v", True))
            while not stop["v"]:
                spin()
            return {}
        if mode == "processes":
            for relay in ("relay_a", "relay_b"):
                procs.append(subprocess.Popen([sys.executable, os.path.abspath(__file__),
                                               "--child-mode", mode,
                                               "--child-rate", str(rate), "--child-nodes", relay,
                                               "--domain", str(args.domain)]))
        tick = nodes[0]
        deadline = time.monotonic() + 30
        while not (tick.count_subscribers("/pantograph/joint_states")
                   and tick.count_publishers("/pantograph/cmd_voltage")):
            spin()
            if time.monotonic() > deadline:
                raise RuntimeError("relays not connected within 30 s")
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            spin()
        snap = C.cpu_snapshot()
        cpu0 = time.process_time()
        tick.on = True
        t0 = time.monotonic()
        while time.monotonic() < t0 + args.duration:
            spin()
        tick.on = False
        out = stats(tick, 1.0 / rate)
        out.update({"mode": mode, "rate": rate, "cpu": (time.process_time() - cpu0)
                    / args.duration,
                    "machine": C.machine_shares(snap)})
        return out
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=186)
    parser.add_argument("--rates", default="250,500,1000")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--child-mode", help=argparse.SUPPRESS)
    parser.add_argument("--child-rate", help=argparse.SUPPRESS)
    parser.add_argument("--child-nodes", default="tick,relay_a,relay_b", help=argparse.SUPPRESS)
    args = C.parse_arguments(parser, argv)
    if args.child_mode:
        if args.child_mode == "processes" and args.child_nodes == "tick,relay_a,relay_b":
            args.child_nodes = "tick"
        r = child(args)
        if r:
            C.print_child_result(r)
        return 0
    _snap = C.cpu_snapshot()
    print(C.header("rclpy floor: the 3-hop loop with no work"))
    rows = []
    for mode in args.modes.split(","):
        for rate in [float(r) for r in args.rates.split(",")]:
            code, out, err = C.run_child([sys.executable, os.path.abspath(__file__),
                                          "--child-mode", mode,
                                          "--child-rate", str(rate), "--duration",
                                          str(args.duration),
                                          "--domain", str(args.domain)], args.duration + 90)
            line = next((s for s in out.splitlines() if s.startswith("RESULT ")), None)
            if line is None:
                rows.append((mode, f"{rate:g}", "error: "
                             + (err or "timeout")[-200:].replace("\n", " "), *[""] * 6))
                continue
            r = json.loads(line[7:])
            p, lat = r["period"], r["latency"]
            rows.append((mode, f"{rate:g}", f"{r['rate_achieved']:.1f}", " / ".join(C.fmt(v)
                                                                                    for v in p),
                         str(r["long_periods"]), " / ".join(C.fmt(v) for v in lat),
                         f"{100 * r['in_time_fraction']:.2f} %", f"{r['cpu']:.2f}", r["machine"]))
    print(C.table(("mode", "rate [Hz]", "achieved [Hz]", "period median / p99 / max [ms]",
                   "periods > 1.5 T",
                   "latency median / p99 / max [ms]", "in time", "CPU of the tick process [cores]",
                   "machine busy / steal [%]"), rows))
    print(f"\n{C.machine_state(_snap)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
