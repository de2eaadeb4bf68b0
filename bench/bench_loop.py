#!/usr/bin/env python3
"""The closed loop over real topics (issue 8): driver -> observer -> controller -> driver.

The simulator (the driver node with the sim backend, realtime mode: a steady-clock timer) ticks
at 250 / 500 / 1000 Hz; observer (Kalman), controller (LQ), ik and trajectory_generator run the
stack's default configuration (pantograph_control/config/pantograph.yaml) with ``rate`` set to the
tick rate, and the trajectory generator streams a circle (PathRequest('circle'), 2 cm, 1.25 rad/s,
enough revolutions for the whole run), so ik, the preview and the feed-forward are live.

Modes (each configuration runs in a fresh child process of this script):

- ``events`` / ``single_threaded``: all five nodes in one process on that executor (spun with
  50 ms slices in a loop (``node_support.SliceSpinner``), as ``node_support.spin_nodes`` does);
- ``processes``: the driver in this script's child process (EventsExecutor), the four other nodes
  each in its own process (``install/<pkg>/lib/<pkg>/<exe>``, or ``python -m`` with --source),
  each on its ``executor`` parameter (default events; ``--process-executor``).

Method. The driver is a subclass of SimulatorNode (``BenchDriver``) that only adds timestamps
(``time.perf_counter_ns``, the steady clock): at the start of every tick, just before each
``joint_states`` publish, and when each ``cmd_voltage`` reaches the driver's subscription callback
(before the safety layer sees it). Per tick k:

- tick period = start(k+1) - start(k): achieved rate, jitter (median / p99 / max);
- sensor-to-command latency = arrival of the cmd_voltage stamped t_k - publish of joint_states t_k;
- in time = that command reached the driver before tick k+1 started, so tick k+1 applies it
  (DESIGN section 3); a command that never arrives counts as not in time.

Statistics cover ``--duration`` seconds after a ``--warmup`` (discovery, approach to the circle).

Run:
    .venv/bin/python bench/bench_loop.py                       # 9 configurations x 5 s, ~2 min
    .venv/bin/python bench/bench_loop.py --duration 60         # the issue's 60 s figures
    .venv/bin/python bench/bench_loop.py --rates 1000 --modes events --profile
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402

MODES = ("events", "single_threaded", "processes")
ROLES = ("observer", "controller", "ik", "trajectory_generator")
TARGET_IN_TIME = 0.999
TARGET_P99_LATENCY_MS = 0.5


# ================================================================================ child side
def make_bench_driver_class():
    import numpy as np

    from pantograph_common.loop_codec import decode_voltage_command
    from pantograph_sim.simulator_node import SimulatorNode

    class TimedPublisher:
        """Wraps the driver's joint_states publisher: time just before each publish."""

        def __init__(self, inner, node) -> None:
            self._inner = inner
            self._node = node

        def publish(self, msg) -> None:
            node = self._node
            if node.bench_on:
                node.bench_pub_stamp.append(node._last_stamp_ns)
                node.bench_pub_t.append(time.perf_counter_ns())
            self._inner.publish(msg)

        def __getattr__(self, name):
            return getattr(self._inner, name)

    class BenchDriver(SimulatorNode):
        """SimulatorNode + timestamps of tick starts, joint_states publishes, command arrivals."""

        def __init__(self, **kwargs) -> None:
            self.bench_on = False
            self.bench_tick_t: list[int] = []
            self.bench_pub_stamp: list[int] = []
            self.bench_pub_t: list[int] = []
            self.bench_cmd_stamp: list[int] = []
            self.bench_cmd_t: list[int] = []
            super().__init__(**kwargs)
            self.joint_states_pub = TimedPublisher(self.joint_states_pub, self)

        def tick(self) -> None:
            if self.bench_on:
                self.bench_tick_t.append(time.perf_counter_ns())
            super().tick()

        def _on_command(self, msg) -> None:
            if self.bench_on:
                self.bench_cmd_t.append(time.perf_counter_ns())
                # CDR bytes (raw)
                self.bench_cmd_stamp.append(decode_voltage_command(msg).stamp_ns)
            super()._on_command(msg)

        def bench_start(self) -> None:
            for lst in (self.bench_tick_t, self.bench_pub_stamp, self.bench_pub_t,
                        self.bench_cmd_stamp,
                        self.bench_cmd_t):
                lst.clear()
            self.bench_missed0 = self.missed_ticks
            self.bench_on = True

        def bench_stop(self) -> None:
            self.bench_on = False

        def bench_result(self, period: float) -> dict:
            ticks = np.asarray(self.bench_tick_t, dtype=np.int64)
            pub_t = np.asarray(self.bench_pub_t, dtype=np.int64)
            pub_stamp = np.asarray(self.bench_pub_stamp, dtype=np.int64)
            arrivals: dict[int, int] = {}
            for stamp, t in zip(self.bench_cmd_stamp, self.bench_cmd_t):
                arrivals.setdefault(stamp, t)  # the first copy counts
            # pair each publish with the next tick start (tick k publishes after tick k starts)
            nxt = np.searchsorted(ticks, pub_t, side="right")
            lat, in_time, late, missing = [], 0, 0, 0
            usable = 0
            for i in range(len(pub_t)):
                if nxt[i] >= len(ticks):
                    break  # the window ended before the next tick: not judged
                usable += 1
                t_arr = arrivals.get(int(pub_stamp[i]))
                if t_arr is None:
                    missing += 1
                    continue
                lat.append((t_arr - pub_t[i]) * 1e-6)
                if t_arr < ticks[nxt[i]]:
                    in_time += 1
                else:
                    late += 1
            periods = np.diff(ticks) * 1e-6 if len(ticks) > 1 else np.zeros(0)
            span = (ticks[-1] - ticks[0]) * 1e-9 if len(ticks) > 1 else float("nan")
            pm, p99, px = C.summary(periods)
            lm, l99, lx = C.summary(lat)
            return {
                "ticks": int(len(ticks)), "expected_ticks": int(round(span / period)) + 1 if span
                    == span else 0,
                "rate_achieved": (len(ticks) - 1) / span if span and span == span
                    else float("nan"),
                "period_median_ms": pm, "period_p99_ms": p99, "period_max_ms": px,
                "long_periods": int(np.count_nonzero(periods > 1.5 * period * 1e3)),
                "latency_median_ms": lm, "latency_p99_ms": l99, "latency_max_ms": lx,
                "judged": usable, "in_time": in_time, "late": late, "missing": missing,
                "in_time_fraction": in_time / usable if usable else float("nan"),
                "driver_missed_ticks": int(self.missed_ticks - self.bench_missed0),
            }

    return BenchDriver


def circle_revolutions(seconds: float, angular_rate: float = 1.25) -> float:
    return float(math.ceil((seconds + 10.0) * angular_rate / (2 * math.pi)) + 1)


def controller_parameters(controller: str, observer: str, rate: float) -> dict:
    """Return the controller / observer overrides.

    The MPC solves at rate / round(rate / 200) (a divisor of the rate: its default ``mpc.period`` 5
    ms).
    """
    out = {"controller": controller, "observer": observer}
    if controller == "mpc":
        out["mpc.period"] = 0.005
    return out


def wait_for(cond, timeout: float, spin, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
        spin()


def child_run(args: argparse.Namespace) -> dict:
    """One configuration (runs in a child process); returns the result dict."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import (SliceSpinner, freeze_garbage_collector,
                                                    make_executor)

    mode, rate = args.child_mode, float(args.child_rate)
    period = 1.0 / rate
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    cli = ["--ros-args", "--params-file", str(C.PARAMS_FILE)]
    P = lambda **kw: [Parameter(k, value=v) for k, v in kw.items()]  # noqa: E731
    BenchDriver = make_bench_driver_class()
    procs: dict[str, subprocess.Popen] = {}
    nodes = []
    result: dict = {"mode": mode, "rate": rate}
    revolutions = circle_revolutions(args.warmup + args.duration)
    from pantograph_control.bringup import stop_processes
    from pantograph_control.main_job import generator_rate_in

    # the generator at its own rate from the YAML (200 Hz), at most the loop's, as the stack runs
    # it
    generator_rate = args.generator_rate or generator_rate_in(C.PARAMS_FILE, rate)
    result["generator_rate"] = generator_rate
    try:
        driver = BenchDriver(node_name="simulator", cli_args=cli,
                             parameter_overrides=P(rate=rate, mode="realtime", auto_enable=True))
        nodes.append(driver)
        exe_kind = "events" if mode == "processes" else mode
        exe = make_executor(exe_kind)
        if mode == "processes":
            ctrl = controller_parameters(args.controller, args.observer, rate)
            for role in ROLES:
                extra = []
                if role == "trajectory_generator":
                    # after the loop's rate:= below: wins
                    extra = ["-p", f"rate:={generator_rate}"]
                if role == "controller":
                    extra = [a for k, v in ctrl.items() for a in ("-p", f"{k}:={v}")]
                elif role == "observer":
                    extra = ["-p", f"observer:={args.observer}"]
                argv = C.node_command(role, ["--params-file", str(C.PARAMS_FILE), "-p",
                                             f"rate:={rate}",
                                             "-p", f"executor:={args.process_executor}", *extra],
                                      args.source)
                # bench_hosts.py: the nodes on the other host
                argv = args.node_prefix.split() + argv
                procs[role] = subprocess.Popen(argv, stdout=subprocess.DEVNULL,
                                               stderr=subprocess.PIPE)
            from pantograph_msgs.msg import PathSpec
            from pantograph_msgs.srv import StartTrajectory

            client_node = rclpy.create_node("bench_loop_client", namespace="/pantograph")
            nodes.append(client_node)
            start_client = client_node.create_client(StartTrajectory, "trajectory_generator/start")
        else:
            from pantograph_control.stack_assembly import node_spec

            ctrl = controller_parameters(args.controller, args.observer, rate)
            specs = [node_spec("observer", rate=rate, observer=args.observer),
                     node_spec("controller", rate=rate, **ctrl), node_spec("ik"),
                     node_spec("trajectory_generator", rate=generator_rate)]
            nodes += [spec.build(C.PARAMS_FILE) for spec in specs]
        for node in nodes:
            exe.add_node(node)
        # as node_support.spin_nodes does once a process's nodes are built
        freeze_garbage_collector()
        spin = SliceSpinner(exe, driver, 0.05).spin
        ns = "/pantograph/"
        wait_for(lambda: (driver.count_publishers(ns + "cmd_voltage") >= 1
                          and driver.count_subscribers(ns + "joint_states") >= 2
                          and driver.count_subscribers(ns + "state_estimate") >= 1
                          and driver.count_subscribers(ns + "reference/joints") >= 1
                          and driver.count_subscribers(ns + "reference/ee") >= 1),
                 30.0, spin, "the stack's topics to connect")
        for role, proc in procs.items():
            if proc.poll() is not None:
                raise RuntimeError(f"node {role} exited: {proc.stderr.read().decode()[-2000:]}")
        if mode == "processes":
            wait_for(start_client.service_is_ready, 30.0, spin, "trajectory_generator/start")
            request = StartTrajectory.Request()
            request.spec = PathSpec(shape="circle", revolutions=revolutions)

            def ask() -> tuple[bool, str]:
                future = start_client.call_async(request)
                wait_for(future.done, 10.0, spin, "the circle to start")
                return future.result().success, future.result().message

            accepted, message = C.ask_until_it_knows_the_end_effector(ask, spin)
            exe.remove_node(client_node)
            client_node.destroy_node()
            nodes.remove(client_node)
        else:
            generator = nodes[-1]
            accepted, message = C.start_circle(generator, spin, revolutions)
        if not accepted:
            raise RuntimeError(f"circle refused: {message}")
        t_end = time.monotonic() + args.warmup
        while time.monotonic() < t_end:
            spin()
        profiler = C.make_profiler(args.profile and mode != "processes")
        cpu0 = {role: C.proc_cpu_seconds(p.pid) for role, p in procs.items()}
        cpu0["self"] = time.process_time()
        snap = C.cpu_snapshot()
        driver.bench_start()
        wall0 = time.monotonic()
        C.spin_until(spin, wall0 + args.duration, profiler)
        wall = time.monotonic() - wall0
        cpu = {"self": (time.process_time() - cpu0["self"]) / wall}
        for role, p in procs.items():
            cpu[role] = (C.proc_cpu_seconds(p.pid) - cpu0[role]) / wall
        driver.bench_stop()
        result.update(driver.bench_result(period))
        result["cpu_cores"] = cpu
        result["safety_state"] = driver.safety.state.name
        result["load"] = C.load()
        result["machine"] = C.machine_shares(snap)
        if profiler is not None:
            result["profile_cumulative"] = C.profile_table(profiler, 25)
            result["profile_own"] = C.profile_table_by_own(profiler, 15)
        for role, proc in procs.items():
            if proc.poll() is not None:
                result.setdefault("errors", []).append(f"{role} exited with {proc.returncode}")
    finally:
        for node in nodes:
            if hasattr(node, "on_shutdown"):
                node.on_shutdown()
        stop_processes(procs)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return result


# =============================================================================== parent side
def run_child(mode: str, rate: float, args: argparse.Namespace, wrap: tuple[str, ...] = (),
              node_prefix: str = "") -> dict:
    """One configuration in a child process.

    ``wrap`` prefixes the child's command and ``node_prefix`` its node processes' (bench_hosts.py:
    ``ip netns exec``, discovery SUBNET).
    """
    argv = [*wrap, sys.executable, os.path.abspath(__file__), "--child-mode", mode, "--child-rate",
            str(rate),
            "--duration", str(args.duration), "--warmup", str(args.warmup), "--domain",
            str(args.domain),
            "--process-executor", args.process_executor, "--controller", args.controller,
            "--observer", args.observer, "--generator-rate", str(args.generator_rate)]
    argv += ["--source"] if args.source else []
    argv += ["--profile"] if args.profile else []
    argv += ["--node-prefix", node_prefix, "--subnet"] if wrap or node_prefix else []
    timeout = args.duration + args.warmup + 120
    code, out, err = C.run_child(argv, timeout)
    for line in out.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    why = f"no result within {timeout:.0f} s (child killed)\n" if code is None else ""
    return {"mode": mode, "rate": rate, "error": why + (err or out)[-3000:]}


def print_tables(results: list[dict], args: argparse.Namespace) -> None:
    rows = []
    for r in results:
        label = r["mode"] if r["mode"] != "processes" else f"processes ({args.process_executor})"
        if "error" in r:
            rows.append((label, f"{r['rate']:g}", "error", *([""] * 8)))
            continue
        cpu = r["cpu_cores"]
        cpu_text = f"{sum(cpu.values()):.2f}" + (f" (driver {cpu['self']:.2f})" if len(cpu) > 1
                                                 else "")
        in_time = r["in_time_fraction"]
        target = TARGET_IN_TIME
        rows.append((
            label, f"{r['rate']:g}", f"{r['rate_achieved']:.1f}",
            f"{C.fmt(r['period_median_ms'])} / {C.fmt(r['period_p99_ms'])} / "
            f"{C.fmt(r['period_max_ms'])}",
            f"{r['long_periods']}",
            f"{C.fmt(r['latency_median_ms'])} / {C.fmt(r['latency_p99_ms'])} / "
            f"{C.fmt(r['latency_max_ms'])}",
            f"{100 * in_time:.2f} %", f"{r['late']} / {r['missing']}",
            f"{in_time / target:.3f}", cpu_text, r.get("machine", "")))
    print(C.table(("mode", "rate [Hz]", "achieved [Hz]", "tick period median / p99 / max [ms]",
                   "periods > 1.5 T", "latency median / p99 / max [ms]", "commands in time",
                   "late / missing", "in time / 99.9 %", "CPU [cores]",
                   "machine busy / steal [%]"), rows))
    print()
    for r in results:
        cpu = r.get("cpu_cores", {})
        if len(cpu) > 1:
            print(f"- CPU per process, {r['rate']:g} Hz: " + ", ".join(
                f"{'driver' if k == 'self' else k} {v:.2f}" for k, v in cpu.items()) + " cores")
    for r in results:
        if r.get("errors"):
            print(f"- {r['mode']} {r['rate']:g} Hz: {'; '.join(r['errors'])}")
        if "error" in r:
            print(f"- {r['mode']} {r['rate']:g} Hz failed:\n```\n{r['error']}\n```")
    for r in results:
        if "profile_cumulative" in r:
            print(
                f"\n### cProfile, {r['mode']} at {r['rate']:g} Hz ({args.duration:g} s), top by "
                "cumulative time\n")
            print(r["profile_cumulative"])
            print("\ntop by own time\n")
            print(r["profile_own"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=181)
    parser.add_argument("--rates", default="250,500,1000", help="comma-separated tick rates [Hz]")
    parser.add_argument("--modes", default=",".join(MODES), help=f"comma-separated, of {MODES}")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="measured seconds per configuration")
    parser.add_argument("--warmup", type=float, default=1.5,
                        help="seconds after the circle starts, not measured")
    parser.add_argument("--process-executor", default="events", choices=("events",
                                                                         "single_threaded"),
                        help="executor of the node processes in mode 'processes'")
    parser.add_argument("--profile", action="store_true",
                        help="cProfile the in-process runs (slows them)")
    parser.add_argument("--controller", default="state_feedback_lq",
                        help="controller of the loop (mpc: solved at rate / round(rate / 200))")
    parser.add_argument("--observer", default="kalman")
    parser.add_argument("--generator-rate", type=float, default=0.0,
                        help="rate of the trajectory generator (reference/ee, hence ik's "
                             "reference/joints) [Hz]; default: its own in the YAML (200 Hz), at "
                             "most the tick rate, as the stack runs it")
    parser.add_argument("--json", type=pathlib.Path, help="also write the results here")
    parser.add_argument("--child-mode", help=argparse.SUPPRESS)
    parser.add_argument("--node-prefix", default="", help=argparse.SUPPRESS)
    parser.add_argument("--subnet", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--child-rate", help=argparse.SUPPRESS)
    args = C.parse_arguments(parser, argv)
    if args.subnet:  # bench_hosts.py: inside its own network namespaces only
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    if args.child_mode:
        result = child_run(args)
        return C.print_child_result(result)
    modes = [m for m in args.modes.split(",") if m]
    for m in modes:
        if m not in MODES:
            parser.error(f"unknown mode {m!r}; choose from {MODES}")
    rates = [float(r) for r in args.rates.split(",") if r]
    _snap = C.cpu_snapshot()
    print(C.header("Closed loop over topics (driver -> observer -> controller -> driver)"))
    if not args.source:
        stale = C.stale_install_files()
        if stale:
            print(
                f"- warning: install/ differs from the source tree in {', '.join(stale)} "
                "(rebuild, or --source)\n")
    generator = (f"{args.generator_rate:g} Hz" if args.generator_rate
                 else "its own rate (the YAML: 200 Hz, at most the loop rate)")
    print(
        f"- {args.duration:g} s measured per configuration after {args.warmup:g} s warm-up; "
        f"observer {args.observer}, controller {args.controller}, 2 cm circle at 1.25 rad/s, "
        f"trajectory generator at {generator}; targets: >= 99.9 % in time, "
        f"p99 latency <= {TARGET_P99_LATENCY_MS} ms (1 kHz in one process)\n")
    results = []
    for mode in modes:
        for rate in rates:
            r = run_child(mode, rate, args)
            results.append(r)
            if "error" not in r:
                print(f"<!-- {mode} {rate:g} Hz: {100 * r['in_time_fraction']:.2f} % in time -->",
                      flush=True)
    print()
    print_tables(results, args)
    print(f"\n{C.machine_state(_snap)}")
    return C.write_json(args.json, results)


if __name__ == "__main__":
    raise SystemExit(main())
