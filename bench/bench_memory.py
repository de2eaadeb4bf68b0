#!/usr/bin/env python3
"""Resident memory of the stack (issue 8): whole stack in one process, each node alone, growth.

Measured from /proc/<pid>/status: VmHWM (peak resident set) and VmRSS (current), in MB.

1. ``baseline``: Python + rclpy.init + one empty node (the floor every node process pays).
2. ``stack``: the five nodes in one process on one EventsExecutor (realtime simulator at
   ``--rate``, Kalman + LQ, ik, trajectory_generator streaming a circle), run for ``--duration`` s;
   ``stack+recorder``: the same plus the recorder (MCAP to a temporary bag). RSS is sampled every
   ``--sample`` s by this (parent) process; growth = least-squares slope of the samples after the
   first (MB/min), next to the sizes of the stack's growing Python lists, read in the child.
3. ``processes``: every node (and the recorder, MCAP to a temporary bag) in its own process
   (installed executables, or ``python -m`` with --source), the circle started over
   ``trajectory_generator/start``; peak and current RSS per process after ``--duration`` s (target:
   each under 120 MB).

Run:
    .venv/bin/python bench/bench_memory.py                             # 25 s per run, ~2 min
    .venv/bin/python bench/bench_memory.py --duration 600 --sample 60 --only stack   # 10 min at 1
    kHz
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
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402

TARGET_STACK_MB = 300.0
TARGET_NODE_MB = 120.0
ROLES = ("driver", "observer", "controller", "ik", "trajectory_generator", "recorder")


# ------------------------------------------------------------------------------- child side
def child_baseline() -> dict:
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_memory_baseline")
    time.sleep(1.0)
    out = C.proc_status()
    node.destroy_node()
    rclpy.try_shutdown()
    return out


def child_stack(args: argparse.Namespace) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import StopFlag, make_executor
    from pantograph_control.stack_assembly import node_spec, stack_specs

    rate = args.rate
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag()
    stop.install_signal_handlers()
    after_import = C.proc_status()
    specs = {s.role: s for s in stack_specs(mode="realtime", rate=rate, params=C.PARAMS_FILE)}
    sim = specs["driver"].build(C.PARAMS_FILE, auto_enable=True)
    gen = specs["trajectory_generator"].build(C.PARAMS_FILE)
    nodes = [sim, specs["observer"].build(C.PARAMS_FILE), specs["controller"].build(C.PARAMS_FILE),
             specs["ik"].build(C.PARAMS_FILE), gen]
    recorder = None
    tmp = None
    if args.child == "stack+recorder":
        tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_memory_"))
        recorder = node_spec("recorder").build(path=str(tmp / "bag"))
        nodes.append(recorder)
    after_nodes = C.proc_status()
    exe = make_executor("events")
    for node in nodes:
        exe.add_node(node)
    revolutions = float(int(args.duration * 1.25 / 6.28) + 3)
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        exe.spin_once(timeout_sec=0.05)
    accepted, message = C.start_circle(gen, lambda: exe.spin_once(timeout_sec=0.05), revolutions)
    print(f"READY {time.monotonic()}", flush=True)
    t_end = time.monotonic() + args.duration
    ticks0 = sim.tick_count
    while time.monotonic() < t_end and not stop.is_set():
        exe.spin_once(timeout_sec=0.05)
    out = {"after_import": after_import, "after_nodes": after_nodes, "end": C.proc_status(),
           "ticks": sim.tick_count - ticks0, "circle": accepted,
           "generator_errors_count": gen._errors.count,  # running sums (constant memory)
           "driver_tick_periods_len": len(sim._tick_periods),
           "ik_history_len": len(nodes[3]._feedforward._history)}
    for node in nodes:
        exe.remove_node(node)
    exe.shutdown()
    sim.on_shutdown()
    if recorder is not None:
        out["recorded"] = sum(recorder.close().values())
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


# ------------------------------------------------------------------------------ parent side
def slope_mb_per_min(samples: list[tuple[float, float]]) -> float:
    import numpy as np

    if len(samples) < 3:
        return float("nan")
    t = np.array([s[0] for s in samples[1:]])
    m = np.array([s[1] for s in samples[1:]])
    return float(np.polyfit(t / 60.0, m, 1)[0])


def run_stack(kind: str, args: argparse.Namespace) -> dict:
    argv = [sys.executable, os.path.abspath(__file__), "--child", kind, "--rate", str(args.rate),
            "--duration", str(args.duration), "--domain",
            str(args.domain)] + (["--source"] if args.source else [])
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    samples: list[tuple[float, float]] = []
    ready = threading.Event()
    lines: list[str] = []

    def reader() -> None:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("READY"):
                ready.set()

    threading.Thread(target=reader, daemon=True).start()
    deadline = time.monotonic() + 60
    while not ready.is_set() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    t0 = time.monotonic()
    next_sample = t0
    while proc.poll() is None:
        now = time.monotonic()
        if now >= next_sample:
            st = C.proc_status(proc.pid)
            if "VmRSS" in st:
                samples.append((now - t0, st["VmRSS"]))
            next_sample += args.sample
        if now > t0 + args.duration + 120:
            os.killpg(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait()
    err = proc.stderr.read()
    result = next((json.loads(s[7:]) for s in lines if s.startswith("RESULT ")), None)
    if result is None:
        return {"kind": kind, "error": err[-2000:]}
    result.update({"kind": kind, "samples": samples, "slope": slope_mb_per_min(samples)})
    return result


def run_processes(args: argparse.Namespace) -> dict:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_control.bringup import stop_processes
    from pantograph_msgs.msg import PathSpec
    from pantograph_msgs.srv import StartTrajectory

    procs = {}
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_memory_"))
    for role in ROLES:
        extra = ["-p", f"rate:={args.rate}"] + (["-p", "mode:=realtime", "-p", "auto_enable:=true"]
                                                 if role == "driver" else [])
        if role == "recorder":
            extra = ["-p", f"path:={tmp / 'bag'}"]
        procs[role] = subprocess.Popen(C.node_command(role, ["--params-file", str(C.PARAMS_FILE),
                                                             *extra],
                                                      args.source),
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    samples: dict[str, list[float]] = {r: [] for r in procs}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_memory_client", namespace="/pantograph")
    try:
        client = node.create_client(StartTrajectory, "trajectory_generator/start")
        if not client.wait_for_service(timeout_sec=60.0):
            raise RuntimeError("trajectory_generator/start not available within 60 s")
        # every node up (imports done) before sampling: the loop's publishers and the three
        # joint_states subscribers (observer, ik, recorder) are in the graph
        deadline = time.monotonic() + 60
        ns = "/pantograph/"
        while not (node.count_publishers(ns + "cmd_voltage") >= 1
                   and node.count_publishers(ns + "state_estimate") >= 1
                   and node.count_subscribers(ns + "joint_states") >= 3):
            if time.monotonic() > deadline:
                raise RuntimeError("the node processes did not all come up within 60 s")
            rclpy.spin_once(node, timeout_sec=0.1)
        time.sleep(2.0)
        request = StartTrajectory.Request()
        request.spec = PathSpec(shape="circle", revolutions=float(int(args.duration * 1.25
                                                                      / 6.28) + 3))
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        t0 = time.monotonic()
        next_sample = t0
        while time.monotonic() < t0 + args.duration:
            if time.monotonic() >= next_sample:
                for role, p in procs.items():
                    samples[role].append(C.proc_status(p.pid).get("VmRSS", float("nan")))
                next_sample += args.sample
            time.sleep(0.1)
        out = {role: {**C.proc_status(p.pid), "alive": p.poll() is None, "samples": samples[role]}
               for role, p in procs.items()}
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        stop_processes(procs)
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=184)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--duration", type=float, default=25.0, help="seconds per run")
    parser.add_argument("--sample", type=float, default=5.0, help="RSS sampling period [s]")
    parser.add_argument("--only",
                        help="comma-separated subset of baseline,stack,stack+recorder,processes")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = C.parse_arguments(parser, argv)
    if args.child == "baseline":
        return C.print_child_result(child_baseline())
    if args.child:
        C.print_child_result(child_stack(args))
        return 0
    runs = (args.only or "baseline,stack,stack+recorder,processes").split(",")
    _snap = C.cpu_snapshot()
    print(C.header("Resident memory"))
    print(
        f"- stack at {args.rate:g} Hz (realtime simulator), {args.duration:g} s per run, RSS "
        f"sampled every {args.sample:g} s; targets: whole stack < {TARGET_STACK_MB:.0f} MB peak, "
        f"each node alone < {TARGET_NODE_MB:.0f} MB, no growth\n")
    rows = []
    growth_rows = []
    if "baseline" in runs:
        code, out, err = C.run_child([sys.executable, os.path.abspath(__file__), "--child",
                                      "baseline",
                                      "--domain", str(args.domain)], 60)
        r = next((json.loads(s[7:]) for s in out.splitlines() if s.startswith("RESULT ")), {})
        rows.append(("baseline: Python + rclpy + 1 empty node", "1", C.fmt(r.get("VmHWM")),
                     C.fmt(r.get("VmRSS")),
                     "-", "-"))
    for kind in ("stack", "stack+recorder"):
        if kind not in runs:
            continue
        r = run_stack(kind, args)
        if "error" in r:
            rows.append((kind, "1", "error", "", "", r["error"][-300:].replace("\n", " ")))
            continue
        hwm, rss = r["end"]["VmHWM"], r["end"]["VmRSS"]
        rows.append((f"{kind}: {'6' if 'recorder' in kind else '5'} nodes in one process", "1",
                     C.fmt(hwm),
                     C.fmt(rss), f"{hwm / TARGET_STACK_MB:.2f} of {TARGET_STACK_MB:.0f} MB",
                     f"after imports {C.fmt(r['after_import'].get('VmRSS'))} MB, after building "
                     f"the nodes {C.fmt(r['after_nodes'].get('VmRSS'))} MB; {r['ticks']} ticks"))
        samples = r["samples"]
        growth_rows.append((kind, f"{args.duration:g} s", " ".join(f"{m:.0f}" for _t,
                                                                   m in samples),
                            f"{samples[-1][1] - samples[0][1]:+.1f}" if samples else "n/a",
                            C.fmt(r["slope"]),
                            f"generator._errors: running sums over {r['generator_errors_count']} "
                            f"errors; driver._tick_periods {r['driver_tick_periods_len']}; ik "
                            f"feed-forward history {r['ik_history_len']}"))
    if "processes" in runs:
        procs = run_processes(args)
        for role, st in procs.items():
            hwm = st.get("VmHWM", float("nan"))
            rows.append((f"{role} alone (own process, stack running)", "1", C.fmt(hwm),
                         C.fmt(st.get("VmRSS")),
                         f"{hwm / TARGET_NODE_MB:.2f} of {TARGET_NODE_MB:.0f} MB",
                         "" if st["alive"] else "process had exited"))
            s = st["samples"]
            growth_rows.append((f"{role} (process)", f"{args.duration:g} s", " ".join(f"{m:.0f}"
                                                                                      for m in s),
                                f"{s[-1] - s[0]:+.1f}" if s else "n/a", "-", ""))
    print(C.table(("what", "processes", "peak VmHWM [MB]", "VmRSS at end [MB]", "vs target",
                   "notes"), rows))
    if growth_rows:
        print(f"\n### Growth (RSS samples every {args.sample:g} s, MB)\n")
        print(C.table(("run", "length", "VmRSS samples [MB]", "last - first [MB]",
                       "slope after the first [MB/min]",
                       "growing state at the end"), growth_rows))
    print(f"\n{C.machine_state(_snap)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
