#!/usr/bin/env python3
"""Start-up of the whole stack in one process (issue 15, item 4).

Time to the first command, peak RSS, and what the imports cost.

1. ``first command``: a listener node (this process) subscribes to ``/pantograph/cmd_voltage``;
   then ``bringup`` (one process, the YAML's defaults, or ``--controller``/``--observer``) is
   started as a child. Figure: wall time from the child's start to the first ``cmd_voltage`` the
   listener receives (the controller answers every joint_states, with 0 V until a reference
   comes); the child's CPU time (user + system) by then, the steadier figure on a shared machine;
   and its peak RSS (VmHWM, sampled every 20 ms until it is stopped).
2. ``imports``: the child runs with ``python -X importtime``; the top-level packages that took
   most of the cumulative import time are listed (python-control, SciPy, CasADi, filterpy,
   matplotlib, rclpy, numpy, ours).

Each run is repeated ``--runs`` times (median and spread are printed). Own ROS_DOMAIN_ID
(``--domain``, default 187), loopback only.

Run:
    .venv/bin/python bench/bench_startup.py                      # 3 runs, ~40 s
    .venv/bin/python bench/bench_startup.py --controller mpc     # the MPC stack
    ../shared/tools/slow_cpu --cores 0.7 .venv/bin/python bench/bench_startup.py
"""
from __future__ import annotations

import argparse
import os
import pathlib
import re
import statistics
import subprocess
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402

TARGET_S = 3.0
TARGET_MB = 125.0
WATCH = ("control", "scipy", "casadi", "filterpy", "matplotlib", "rclpy", "numpy",
         "pantograph_control",
         "pantograph_sim", "pantograph_kinematics", "pantograph_driver", "pantograph_msgs", "yaml")


def parse_importtime(text: str) -> dict[str, float]:
    """Cumulative import time [ms] per top-level package.

    Each import whose parent belongs to another package (or that has none) is counted towards its
    own package (``python -X importtime`` prints children before their parent, one indentation
    level deeper).
    """
    entries = []
    for line in text.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S+)", line)
        if m:
            entries.append((len(m.group(3)) // 2, m.group(4).split(".")[0], int(m.group(2))
                            / 1000.0))
    out: dict[str, float] = {}
    for i, (depth, root, cum) in enumerate(entries):
        parent = next((e for e in entries[i + 1:] if e[0] < depth), None)
        if parent is None or parent[1] != root:
            out[root] = out.get(root, 0.0) + cum
    return out


def cpu_seconds(pid: int) -> float | None:
    """Utime + stime of a process [s] from /proc/<pid>/stat (clock ticks)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def one_run(args: argparse.Namespace, listener) -> dict:
    node, got = listener
    got.clear()
    cmd = [sys.executable, "-X", "importtime", "-m", "pantograph_control.bringup", "--duration",
           str(args.hold)]
    if args.controller:
        cmd += ["--controller", args.controller]
    if args.observer:
        cmd += ["--observer", args.observer]
    env = dict(os.environ)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    err_chunks: list[str] = []
    reader = threading.Thread(target=lambda: err_chunks.append(proc.stderr.read()), daemon=True)
    reader.start()
    peak = 0.0
    first = cpu_first = None
    while proc.poll() is None:
        st = C.proc_status(proc.pid)
        peak = max(peak, st.get("VmHWM", 0.0))
        if first is None and got:
            first = got[0] - t0
            cpu_first = cpu_seconds(proc.pid)  # (sampled up to 20 ms after the command)
        time.sleep(0.02)
    reader.join(timeout=5)
    if first is None and got:
        first = got[0] - t0
    return {"first_command_s": first, "cpu_s": cpu_first, "peak_mb": peak,
            "imports": parse_importtime("".join(err_chunks)),
            "rc": proc.returncode}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--hold", type=float, default=4.0,
                        help="seconds bringup runs (--duration) per run")
    parser.add_argument("--controller", default=None)
    parser.add_argument("--observer", default=None)
    C.add_common_arguments(parser, default_domain=187)
    args = C.parse_arguments(parser, argv)
    snap = C.cpu_snapshot()
    print(C.header("Start-up of the stack in one process (bringup)"))
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pantograph_msgs.msg import VoltageCommand

    rclpy.init()
    node = rclpy.create_node("bench_startup_listener")
    got: list[float] = []
    node.create_subscription(VoltageCommand, "/pantograph/cmd_voltage",
                             lambda msg: got.append(time.monotonic()) if not got else None, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.02)
                                               for _ in iter(stop.is_set, True)],
                               daemon=True)
    spinner.start()
    time.sleep(1.0)
    runs = []
    for i in range(args.runs):
        r = one_run(args, (node, got))
        runs.append(r)
        fc = "none" if r["first_command_s"] is None else f"{r['first_command_s']:.2f} s"
        cpu = "-" if r["cpu_s"] is None else f"{r['cpu_s']:.2f} s"
        print(
            f"- run {i + 1}: first command after {fc} (bringup's CPU time by then {cpu}), peak "
            f"RSS {r['peak_mb']:.1f} MB, exit {r['rc']}")
    stop.set()
    spinner.join(timeout=2)
    node.destroy_node()
    rclpy.try_shutdown()
    firsts = [r["first_command_s"] for r in runs if r["first_command_s"] is not None]
    peaks = [r["peak_mb"] for r in runs]
    cpus = [r["cpu_s"] for r in runs if r["cpu_s"] is not None]
    print()
    what = f"bringup{' --controller ' + args.controller if args.controller else ''}" \
           f"{' --observer ' + args.observer if args.observer else ''}"
    rows = [(what, f"{statistics.median(firsts):.2f} s ({min(firsts):.2f}-{max(firsts):.2f})"
             if firsts else "none",
             f"{statistics.median(firsts) / TARGET_S:.2f}" if firsts else "-",
             f"{statistics.median(cpus):.2f} s" if cpus else "-",
             f"{statistics.median(peaks):.1f} MB ({min(peaks):.1f}-{max(peaks):.1f})",
             f"{statistics.median(peaks) / TARGET_MB:.2f}")]
    print(C.table(("stack", "first command (median, range)", "/ target 3 s",
                   "CPU s by then (median)",
                   "peak RSS (median, range)",
                   "/ 125 MB"), rows))
    imports = {k: statistics.median([r["imports"].get(k, 0.0) for r in runs]) for k in WATCH}
    print(
        "\nCumulative import time per package (python -X importtime, median over the runs; a "
        "package's figure includes what it imports of other packages, e.g. numpy inside scipy "
        "when scipy imports it first):\n")
    print(C.table(("package", "ms"), [(k, f"{v:.0f}" if v else "not imported") for k, v in
                                     sorted(imports.items(), key=lambda kv: -kv[1])]))
    print(f"\n{C.machine_state(snap)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
