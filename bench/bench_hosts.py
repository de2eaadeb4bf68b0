#!/usr/bin/env python3
"""The loop split across two hosts (issue 18, item 5): command latency and in-time fraction.

Two network namespaces joined by a veth pair (tests/netns_rig.py) stand for the two machines:
the driver (bench_loop.py's BenchDriver, the simulator in real time, timestamps of every tick,
joint_states publish and cmd_voltage arrival) on host A; observer (Kalman), controller (LQ), ik and
trajectory_generator, each in its own process, on host B; a 2 cm circle runs. Beside it the same
configuration on one host (bench_loop.py ``processes`` mode, LOCALHOST discovery). Per rate
(250 / 500 / 1000 Hz): sensor-to-command latency (joint_states t_k published on A -> the command
stamped t_k reaching A's driver) median / p99, and the fraction of commands in time (before tick
k+1), bench_loop.py's definitions. Processes inside the namespaces use
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``; the namespaces are removed at the end.

Run (root, ``ip``):
    .venv/bin/python bench/bench_hosts.py                     # 3 rates x 2 placements x 5 s, ~2
    min .venv/bin/python bench/bench_hosts.py --rates 500 --duration 20
"""
from __future__ import annotations

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
import _common as C  # noqa: E402
import bench_loop  # noqa: E402
from netns_rig import TwoHosts, remove_leftovers, unavailable  # noqa: E402


def row(placement: str, r: dict) -> tuple:
    if "error" in r:
        return (placement, f"{r['rate']:g}", "error", "", "", "", "")
    cpu = r.get("cpu_cores", {})
    return (placement, f"{r['rate']:g}", f"{r['rate_achieved']:.1f}",
            f"{C.fmt(r['latency_median_ms'])} / {C.fmt(r['latency_p99_ms'])}",
            f"{100 * r['in_time_fraction']:.2f} %", f"{r['late']} / {r['missing']}",
            f"{sum(cpu.values()):.2f}", r.get("load", ""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=72)
    parser.add_argument("--rates", default="250,500,1000")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="measured seconds per configuration")
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--placements", default="one host,two hosts")
    parser.add_argument("--json", type=pathlib.Path)
    args = parser.parse_args(argv)
    why = unavailable()
    if why:
        raise SystemExit(f"bench_hosts: {why}")
    C.setup_environment(args)
    child = argparse.Namespace(duration=args.duration, warmup=args.warmup, domain=args.domain,
                               process_executor="events", controller="state_feedback_lq",
                               observer="kalman",
                               generator_rate=0.0, source=args.source, profile=False)
    print(C.header("The loop over two hosts (network namespaces) beside one host"))
    print(
        f"- {args.duration:g} s measured per configuration after {args.warmup:g} s warm-up; "
        "Kalman + LQ, 2 cm circle; every node in its own process (events executor); two hosts: "
        "driver in namespace A, the four other nodes in namespace B, a veth pair between, "
        "discovery SUBNET\n")
    remove_leftovers()
    results = []
    rows = []
    placements = [p.strip() for p in args.placements.split(",") if p.strip()]
    for rate in [float(r) for r in args.rates.split(",") if r]:
        for placement in placements:
            if placement == "one host":
                r = bench_loop.run_child("processes", rate, child)
            else:
                hosts = TwoHosts(args.domain)
                try:
                    r = bench_loop.run_child("processes", rate, child,
                                             wrap=tuple(hosts.command("a", [])),
                                             node_prefix=" ".join(hosts.command("b", [])))
                finally:
                    hosts.close()
            r["placement"] = placement
            results.append(r)
            rows.append(row(placement, r))
            print(
                f"<!-- {placement} {rate:g} Hz: {r.get('in_time_fraction', float('nan')):.4f} in "
                "time -->", flush=True)
    print(C.table(("placement", "rate [Hz]", "achieved [Hz]", "latency median / p99 [ms]",
                   "commands in time",
                   "late / missing", "CPU [cores]", "load (1/5/15 min)"), rows))
    for r in results:
        if "error" in r:
            print(f"\n- {r['placement']} {r['rate']:g} Hz failed:\n```\n{r['error'][-2000:]}\n```")
    return C.write_json(args.json, results)


if __name__ == "__main__":
    raise SystemExit(main())
