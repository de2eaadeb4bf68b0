#!/usr/bin/env python3
"""Recorder throughput (issue 8): every stack topic at 1 kHz for N s, recorded == published.

A publisher (its own process by default) publishes every topic of ``bag.STACK_TOPICS`` with the
stack's publisher QoS (node_support.STREAM_QOS, depth 1000; ``/diagnostics`` DEFAULT_QOS, depth 10;
``path`` transient local, depth 1; all reliable, keep last) and realistic
messages (JointState of 2 joints, a 20-point reference/preview, a 10-value DiagnosticArray, ...)
at ``--rate`` (1 kHz) for ``--duration`` s, paced on the steady clock without skipping (a late
tick publishes at once, so the count is exact; the achieved rate is reported). ``path`` goes out
at ``--path-rate`` (default 1 Hz: a 1000-pose Path at 1 kHz would be 60 MB/s and the stack sends
one per path). The recorder node (``pantograph_control recorder``: raw CDR, MCAP) runs in its own
process on its default EventsExecutor; after the publisher is done it gets SIGINT (it drains what
the middleware still queues and closes the bag). The bag's metadata (rosbags Reader) then gives
the recorded count per topic, compared with the published count: zero loss = every row equal.
The recorder runs with ``diagnostics_period:=0`` (else it would record its own /diagnostics too).

``--inprocess``: publisher (one 1/rate timer) and RecorderNode in one process on one
EventsExecutor.

Run:
    .venv/bin/python bench/bench_recorder.py                  # 10 s, ~30 s in all
    .venv/bin/python bench/bench_recorder.py --duration 60    # the issue's 60 s figure
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402


def build_messages(depth: int | None = None):
    """Topic -> (message class, message, QoS) with realistic content."""
    import importlib

    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped
    from trajectory_msgs.msg import JointTrajectoryPoint

    from pantograph_control.bag import STACK_TOPICS
    from pantograph_common.node_support import DEFAULT_QOS, LATCHED_QOS, STREAM_QOS

    out = {}
    for topic, msgtype in STACK_TOPICS.items():
        pkg, _, name = msgtype.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
        msg = cls()
        if name == "JointState":
            msg.name = ["servo_a", "servo_b"]
            msg.position, msg.velocity, msg.effort = [0.1, -0.1], [0.2, 0.3], [1.5, -1.0]
        elif name in ("VoltageCommand",):
            msg.voltage = [1.5, -1.0]
        elif name == "StateEstimate":
            msg.position, msg.velocity, msg.innovation, msg.observer = [0.1, -0.1], [0.2, 0.3], [
                0.0, 0.0], "kalman"
        elif name == "JointReference":
            msg.position, msg.velocity, msg.acceleration = [0.1, -0.1], [0.2, 0.3], [0.0, 0.0]
        elif name == "JointTrajectory":
            msg.joint_names = ["servo_a", "servo_b"]
            for i in range(20):
                p = JointTrajectoryPoint()
                p.positions = [0.1, -0.1]
                p.time_from_start = Duration(sec=0, nanosec=5_000_000 * (i + 1))
                msg.points.append(p)
        elif name == "ControllerState":
            msg.controller, msg.observer = "state_feedback_lq", "kalman"
            msg.reference = msg.position = msg.velocity = msg.error = msg.command = [0.1, -0.1]
            msg.saturated = [False, False]
        elif name == "DiagnosticArray":
            msg.status = [DiagnosticStatus(name="/pantograph/simulator: servo driver (sim)",
                                           message="ENABLED: ok",
                                           values=[KeyValue(key=f"key{i}", value=str(i * 1.5))
                                                   for i in range(10)])]
        elif name == "Path":
            msg.header.frame_id = "pantograph_base"
            for i in range(1000):
                pose = PoseStamped()
                pose.pose.position.x, pose.pose.position.y = 0.15 + 1e-5 * i, 0.15
                pose.pose.orientation.w = 1.0
                msg.poses.append(pose)
        elif name == "PointStamped":
            msg.header.frame_id = "pantograph_base"
            msg.point.x, msg.point.y = 0.15, 0.16
        qos = LATCHED_QOS if topic == "/pantograph/path" else (
            STREAM_QOS if "diagnostics" not in topic else DEFAULT_QOS)
        if depth is not None and topic != "/pantograph/path":
            from rclpy.qos import QoSProfile

            qos = QoSProfile(depth=depth, history=qos.history, reliability=qos.reliability,
                             durability=qos.durability)
        out[topic] = (cls, msg, qos)
    return out


def stamp_of(msg):
    return msg.header if hasattr(msg, "header") else None


class Publisher:
    def __init__(self, node, rate: float, path_rate: float, depth: int | None = None,
                 diagnostics_rate: float | None = None) -> None:
        self.node = node
        self.msgs = build_messages(depth)
        self.pubs = {t: node.create_publisher(cls, t, qos) for t, (cls, _m,
                                                                   qos) in self.msgs.items()}
        self.counts = {t: 0 for t in self.msgs}
        every = lambda r: max(1, int(round(rate / r))) if r > 0 else 0  # noqa: E731
        self.every = {"/pantograph/path": every(path_rate),
                      "/diagnostics": every(diagnostics_rate) if diagnostics_rate is not None
                      else 1}
        self.k = 0

    def matched(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in self.pubs.values())

    def publish_all(self) -> None:
        now = self.node.get_clock().now().to_msg()
        for topic, (_cls, msg, _q) in self.msgs.items():
            every = self.every.get(topic, 1)
            if not every or self.k % every:
                continue
            if topic == "/clock":
                msg.clock = now
            else:
                h = stamp_of(msg)
                if h is not None:
                    h.stamp = now
            self.pubs[topic].publish(msg)
            self.counts[topic] += 1
        self.k += 1


def child_publisher(args: argparse.Namespace) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_recorder_publisher", namespace="/pantograph")
    pub = Publisher(node, args.rate, args.path_rate, args.publisher_depth, args.diagnostics_rate)
    deadline = time.monotonic() + 30
    while not pub.matched():
        if time.monotonic() > deadline:
            raise SystemExit("recorder subscriptions not matched within 30 s")
        time.sleep(0.05)
    time.sleep(0.5)
    period = 1.0 / args.rate
    n = int(round(args.duration * args.rate))
    t0 = time.monotonic()
    cpu0 = time.process_time()
    late = 0
    t_start = t0
    for k in range(n):
        due = t0 + k * period
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -period:
            late += 1
        pub.publish_all()
    t_end = time.monotonic()
    wall = t_end - t0
    cpu = time.process_time() - cpu0
    time.sleep(0.5)  # let reliable retransmissions finish before the writers go away
    node.destroy_node()
    rclpy.try_shutdown()
    return {"counts": pub.counts, "ticks": n, "wall": wall, "cpu": cpu, "late_ticks": late,
            "t_start": t_start,
            "t_end": t_end}


def run_processes(args: argparse.Namespace, bag: pathlib.Path) -> dict:
    import threading

    # diagnostics_period 0: the recorder would otherwise record its own /diagnostics too
    rec_argv = C.node_command("recorder", ["-p", f"path:={bag}", "-p", f"storage:={args.storage}",
                                           "-p", "diagnostics_period:=0.0"]
                              + (["-p", f"depth:={args.recorder_depth}"] if args.recorder_depth
                                 else []), args.source)
    recorder = subprocess.Popen(rec_argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
    samples: list[tuple[float, float, float]] = []  # (monotonic, recorder CPU s, RSS MB)
    done = threading.Event()

    def sample() -> None:
        while not done.is_set() and recorder.poll() is None:
            samples.append((time.monotonic(), C.proc_cpu_seconds(recorder.pid),
                            C.proc_status(recorder.pid).get("VmRSS", float("nan"))))
            time.sleep(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stalls: list[float] = []

    def stall() -> None:
        # the recorder process stopped whole (all its threads, the middleware's too), as a machine
        # that starves it does: what the publishers' history must cover
        if not done.wait(args.stall_after) and recorder.poll() is None:
            t = time.monotonic()
            os.kill(recorder.pid, signal.SIGSTOP)
            done.wait(args.stall)
            os.kill(recorder.pid, signal.SIGCONT)
            stalls.append(time.monotonic() - t)

    if args.stall > 0:
        threading.Thread(target=stall, daemon=True).start()
    try:
        pub_argv = [sys.executable, os.path.abspath(__file__), "--child-publisher", "--rate",
                    str(args.rate),
                    "--duration", str(args.duration), "--path-rate", str(args.path_rate),
                    "--diagnostics-rate", str(args.diagnostics_rate
                                              if args.diagnostics_rate is not None else args.rate),
                    "--domain", str(args.domain)] + (["--publisher-depth",
                                                      str(args.publisher_depth)]
                                                     if args.publisher_depth
                                                     else []) + (["--source"] if args.source
                                                                 else [])
        code, out, err = C.run_child(pub_argv, args.duration + 90)
        line = next((s for s in out.splitlines() if s.startswith("RESULT ")), None)
        if line is None:
            raise SystemExit(f"publisher failed:\n{err[-3000:]}")
        published = json.loads(line[7:])
        time.sleep(0.3)
        published["recorder_rss_mb"] = C.proc_status(recorder.pid).get("VmHWM", float("nan"))
        done.set()
        sampler.join()
        t0, t1 = published["t_start"], published["t_end"] + 0.3
        window = [s for s in samples if t0 <= s[0] <= t1]
        if len(window) >= 2:
            published["recorder_cpu_s"] = window[-1][1] - window[0][1]
            published["recorder_wall_s"] = window[-1][0] - window[0][0]
    finally:
        done.set()
        if recorder.poll() is None:
            recorder.send_signal(signal.SIGINT)
        t_close = time.monotonic()
        try:
            log, _ = recorder.communicate(timeout=60 + 3 * args.duration)
        except subprocess.TimeoutExpired:
            recorder.kill()
            log, _ = recorder.communicate()
            log += (f"\n[bench] recorder killed: not closed {60 + 3 * args.duration:.0f} s "
                    "after SIGINT")
    published["stalls"] = stalls
    published["recorder_log"] = log[-1500:]
    published["recorder_close_s"] = time.monotonic() - t_close
    published["recorder_returncode"] = recorder.returncode
    return published


def run_inprocess(args: argparse.Namespace, bag: pathlib.Path) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import make_executor
    from pantograph_control.stack_assembly import node_spec

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    depth = {"depth": args.recorder_depth} if args.recorder_depth else {}
    recorder = node_spec("recorder").build(path=str(bag), storage=args.storage,
                                           diagnostics_period=0.0, **depth)
    node = rclpy.create_node("bench_recorder_publisher", namespace="/pantograph")
    pub = Publisher(node, args.rate, args.path_rate, args.publisher_depth, args.diagnostics_rate)
    exe = make_executor("events")
    exe.add_node(recorder)
    exe.add_node(node)
    deadline = time.monotonic() + 30
    while not pub.matched() and time.monotonic() < deadline:
        exe.spin_once(timeout_sec=0.05)
    n = int(round(args.duration * args.rate))
    state = {"k": 0}

    def on_timer():
        if state["k"] < n:
            pub.publish_all()
            state["k"] += 1

    from rclpy.clock import Clock, ClockType

    node.create_timer(1.0 / args.rate, on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
    profiler = C.make_profiler(args.profile)
    if profiler is not None:
        profiler.enable()
    t0, cpu0 = time.monotonic(), time.process_time()
    while state["k"] < n and time.monotonic() < t0 + args.duration * 3 + 10:
        exe.spin_once(timeout_sec=0.05)
    wall, cpu = time.monotonic() - t0, time.process_time() - cpu0
    if profiler is not None:
        profiler.disable()
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        exe.spin_once(timeout_sec=0.05)
    exe.remove_node(recorder)
    exe.remove_node(node)
    exe.shutdown()
    recorder.close()
    recorder.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown()
    out = {"counts": pub.counts, "ticks": state["k"], "wall": wall, "cpu": cpu, "late_ticks": n
           - state["k"],
           "recorder_rss_mb": C.proc_status().get("VmHWM", float("nan"))}
    if profiler is not None:
        out["profile"] = (C.profile_table(profiler, 20) + "\n\ntop by own time\n\n"
                          + C.profile_table_by_own(profiler, 12))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=183)
    parser.add_argument("--rate", type=float, default=1000.0,
                        help="publish rate of every topic [Hz]")
    parser.add_argument("--duration", type=float, default=10.0, help="publishing time [s]")
    parser.add_argument("--path-rate", type=float, default=1.0,
                        help="rate of the 1000-pose path topic [Hz]")
    parser.add_argument("--diagnostics-rate", type=float, default=None,
                        help="rate of /diagnostics [Hz] (default --rate; the stack's nodes send "
                             "~1 Hz, depth 10)")
    parser.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    parser.add_argument("--inprocess", action="store_true",
                        help="publisher and recorder in one process")
    parser.add_argument("--recorder-depth", type=int, default=None,
                        help="the recorder's subscription depth (its parameter depth; default "
                             "1000)")
    parser.add_argument("--publisher-depth", type=int, default=None,
                        help="history depth of the bench publishers but path's (default: the "
                             "stack's, node_support.STREAM_QOS and DEFAULT_QOS)")
    parser.add_argument("--stall", type=float, default=0.0,
                        help="SIGSTOP the recorder process for this long [s] (starvation), then "
                             "SIGCONT")
    parser.add_argument("--stall-after", type=float, default=5.0,
                        help="when the stall starts, after the publisher process started [s]")
    parser.add_argument("--keep", action="store_true", help="keep the bag (printed path)")
    parser.add_argument("--profile", action="store_true", help="cProfile (with --inprocess)")
    parser.add_argument("--child-publisher", action="store_true", help=argparse.SUPPRESS)
    args = C.parse_arguments(parser, argv)
    if args.child_publisher:
        return C.print_child_result(child_publisher(args))
    _snap = C.cpu_snapshot()
    print(C.header("Recorder throughput"))
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    bag = tmp / "bag"
    try:
        result = run_inprocess(args, bag) if args.inprocess else run_processes(args, bag)
        from pantograph_control.bag import bag_summary

        try:
            summary = bag_summary(bag)
        except (OSError, ValueError) as exc:
            print(
                f"**the bag could not be read** ({exc}); recorder exit code "
                f"{result.get('recorder_returncode')}, log "
                f"tail:\n```\n{result.get('recorder_log', '')}\n```")
            return 1
        size_mb = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) / 1e6
        rows = []
        lost_total = 0
        for topic, published in result["counts"].items():
            recorded = summary.get(topic, {}).get("count", 0)
            lost_total += published - recorded
            rows.append((f"`{topic}`", published, recorded, published - recorded,
                         "ok" if recorded == published else "LOSS"))
        total_pub = sum(result["counts"].values())
        mode = "publisher and recorder in one process (events)" if args.inprocess else \
            "publisher process -> recorder process (events)"
        from pantograph_common.node_support import DEFAULT_QOS, STREAM_QOS

        depth = (f"{args.publisher_depth}" if args.publisher_depth else
                 f"{STREAM_QOS.depth} ({DEFAULT_QOS.depth} on /diagnostics: the stack's QoS)")
        diagnostics = ("" if args.diagnostics_rate is None
                       else f", diagnostics {args.diagnostics_rate:g} Hz")
        print(f"- {mode}; {args.storage}; publisher depth {depth}, recorder depth "
              f"{args.recorder_depth or 1000}; every topic at {args.rate:g} Hz (path "
              f"{args.path_rate:g} Hz{diagnostics}) for {args.duration:g} s: publisher ticks "
              f"{result['ticks']} in {result['wall']:.2f} s (achieved "
              f"{result['ticks'] / result['wall']:.0f} Hz, {result['late_ticks']} ticks > 1 "
              f"period late), {total_pub} messages = {total_pub / result['wall']:.0f} msg/s; bag "
              f"{size_mb:.1f} MB")
        if result.get("stalls"):
            print(f"- the recorder process was stopped (SIGSTOP) for {result['stalls'][0]:.2f} s, "
                  f"{args.stall_after:g} s after the publisher started")
        elif args.stall > 0:
            print("- **the stall did not happen** (the run ended first)")
        if "recorder_cpu_s" in result:
            recorded = sum(summary.get(t, {}).get("count", 0) for t in result["counts"])
            print(
                f"- recorder process while publishing: {result['recorder_cpu_s']:.1f} CPU s over "
                f"{result['recorder_wall_s']:.1f} s = "
                f"{result['recorder_cpu_s'] / result['recorder_wall_s']:.2f} cores, "
                f"{1e6 * result['recorder_cpu_s'] / max(recorded, 1):.0f} CPU us per recorded "
                f"message; peak RSS {result['recorder_rss_mb']:.0f} MB; publisher "
                f"{result['cpu'] / result['wall']:.2f} cores; SIGINT to closed bag "
                f"{result['recorder_close_s']:.1f} s")
        else:
            print(
                f"- process CPU {result['cpu'] / result['wall']:.2f} cores; peak RSS "
                f"{result['recorder_rss_mb']:.0f} MB")
        print()
        print(C.table(("topic", "published", "recorded", "lost", ""), rows))
        print(f"\n**{'zero loss' if lost_total == 0 else f'{lost_total} messages lost'}** "
              f"({sum(r[2] for r in rows)} of {total_pub} recorded); {C.machine_state(_snap)}")
        if "recorder_log" in result and lost_total:
            print(f"\nrecorder log tail:\n```\n{result['recorder_log']}\n```")
        if "profile" in result:
            print(f"\n### cProfile (publisher + recorder in one process)\n\n{result['profile']}")
        if args.keep:
            print(f"\nbag kept at {bag}")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
