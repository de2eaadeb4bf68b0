"""``run_job FILE``: run a CNC job on a running stack from a terminal (issue 17 item 3).

Reads the file here (G-code .ngc/.nc/.gcode/..., .svg, .dxf; the size and binary checks of
:func:`~pantograph_kinematics.job.read_job_text`), sends its text as an ``execute_job`` goal to
the trajectory generator, shows a progress bar (line, progress, live contour error), prints the
result (cycle time against the planner's lower bound, contour error RMS / p95 / max, saturation
time, corner deviation) and writes a figure (matplotlib, Agg) of the programmed path against the
drawn one (``end_effector``) with the contour error over time. Ctrl-C cancels the job: the end
effector decelerates along the path and stops on it. Exit status 0 when the job ran to its end,
1 when it was refused, cancelled or aborted, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run_job", description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="job file (G-code, SVG or DXF)")
    p.add_argument("--format", default="auto", choices=("auto", "gcode", "svg", "dxf"))
    p.add_argument("--placement", default="fit", choices=("fit", "center", "explicit"))
    p.add_argument(
        "--scale", type=float, default=0.0, help="uniform scale (center, explicit); 0 = 1"
    )
    p.add_argument(
        "--rotation", type=float, default=0.0, help="rotation [deg] about the job's origin"
    )
    p.add_argument("--offset", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="translation [m] (explicit)")
    p.add_argument(
        "--margin", type=float, default=0.0, help="free border in the safe square [m] (fit)"
    )
    p.add_argument("--feed", type=float, default=100.0, help="feed override [%%], (0, 150]")
    p.add_argument(
        "--tolerance", type=float, default=0.0, help="path tolerance at the tip [m]; 0 = default"
    )
    p.add_argument(
        "--figure", default=None,
        help="figure path (default: FILE's name + .png in the current directory)",
    )
    p.add_argument(
        "--timeout", type=float, default=600.0, help="give up after this long without a result [s]"
    )
    return p


def _bar(progress: float, width: int = 30) -> str:
    n = int(round(max(0.0, min(1.0, progress)) * width))
    return "[" + "#" * n + "." * (width - n) + "]"


def _mm(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value * 1e3:.3f} mm"


def write_figure(path: str, job, drawn, times, errors, title: str) -> None:
    """Draw the programmed path of ``job`` against the ``drawn`` points and the contour error.

    Tool down solid, travels dashed; ``drawn`` (N, 2) m; the contour error (m) over ``times`` (s).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.2, 1]})
    for m in job.motions:
        pts = m.points(np.linspace(0.0, m.length, max(2, int(m.length / 2e-4) + 1))) * 1e3
        ax.plot(
            pts[:, 0], pts[:, 1], "-" if m.tool_down else ":",
            color="0.3" if m.tool_down else "0.7", lw=1.2,
        )
    if len(drawn):
        d = np.asarray(drawn) * 1e3
        ax.plot(
            d[:, 0], d[:, 1], "-", color="tab:red", lw=0.8, alpha=0.8, label="drawn (end_effector)"
        )
    ax.plot([], [], "-", color="0.3", label="programmed (tool down)")
    ax.plot([], [], ":", color="0.7", label="programmed travel")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=9)
    if len(times):
        ax2.plot(np.asarray(times) - times[0], np.asarray(errors) * 1e3, lw=0.8)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("contour error [mm]")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .job import JobError, detect_format, read_job_text

    try:
        fmt = detect_format(args.file) if args.format == "auto" else args.format
        text = read_job_text(args.file)
    except JobError as exc:
        print(f"run_job: {args.file}: {exc}", file=sys.stderr)
        return 2

    import numpy as np
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.action import ActionClient

    from pantograph_common.node_support import CONTROL_QOS, NAMESPACE
    from pantograph_msgs.action import ExecuteJob

    from .job_input import parse_job
    from .planner import contour_error

    from rclpy.signals import SignalHandlerOptions

    # Ctrl-C: KeyboardInterrupt, a cancel
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    # also when started with SIGINT ignored (a script's &)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    node = rclpy.create_node("run_job", namespace=NAMESPACE)
    drawn: list = []
    stamps: list = []
    recording = {"on": False}

    def on_end_effector(msg: PointStamped) -> None:
        if recording["on"]:
            drawn.append((msg.point.x, msg.point.y))
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    node.create_subscription(PointStamped, "end_effector", on_end_effector, CONTROL_QOS)
    client = ActionClient(node, ExecuteJob, "execute_job")
    tty = sys.stdout.isatty()
    status = 1
    try:
        deadline = time.monotonic() + 30.0
        while not client.server_is_ready():
            if time.monotonic() > deadline:
                print(
                    "run_job: no execute_job server (is the stack running, on this "
                    "ROS_DOMAIN_ID?)",
                    file=sys.stderr,
                )
                return 1
            rclpy.spin_once(node, timeout_sec=0.1)
        goal = ExecuteJob.Goal(
            text=text, format=fmt, placement=args.placement, scale=args.scale,
            rotation=math.radians(args.rotation), margin=args.margin, feed_override=args.feed,
            path_tolerance=args.tolerance,
        )
        goal.offset.x, goal.offset.y = args.offset
        shown = {"last": -1.0}

        def on_feedback(msg) -> None:
            f = msg.feedback
            recording["on"] = f.phase != "approach"
            where = f"line {f.line}" if f.line else (f.element or "-")
            if tty:
                sys.stdout.write(f"\r{_bar(f.progress)} {f.progress:6.1%} {f.phase:9s} "
                                 f"{where:18.18s} contour {_mm(f.contour_error):>10s}")
                sys.stdout.flush()
            elif f.progress >= shown["last"] + 0.1 or f.phase != shown.get("phase"):
                shown["last"], shown["phase"] = f.progress, f.phase
                print(
                    f"{f.progress:6.1%} {f.phase} {where} contour {_mm(f.contour_error)}",
                    flush=True,
                )

        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        while not sent.done():
            rclpy.spin_once(node, timeout_sec=0.1)
        handle = sent.result()
        if not handle.accepted:
            print("run_job: the goal was rejected", file=sys.stderr)
            return 1
        result_future = handle.get_result_async()
        deadline = time.monotonic() + args.timeout
        cancelled = False
        while not result_future.done():
            try:
                rclpy.spin_once(node, timeout_sec=0.1)
            except KeyboardInterrupt:
                if not cancelled:
                    cancelled = True
                    print("\nrun_job: cancelling (decelerating along the path)...", flush=True)
                    handle.cancel_goal_async()
            if time.monotonic() > deadline:
                print("\nrun_job: no result in time; cancelling", file=sys.stderr)
                handle.cancel_goal_async()
                deadline = time.monotonic() + 30.0
        r = result_future.result().result
        if tty:
            print()
        print(r.message)
        if r.message.startswith("refused"):
            return 1
        print(f"cycle time      {r.cycle_time:.3f} s (planned {r.planned_cycle_time:.3f} s, "
              f"lower bound {r.lower_bound:.3f} s)")
        print(f"contour error   RMS {_mm(r.contour_error_rms)}, p95 {_mm(r.contour_error_p95)}, "
              f"max {_mm(r.contour_error_max)} ({r.samples} samples, tool down)")
        sat = (
            "n/a (no controller/state)"
            if not math.isfinite(r.saturation_time)
            else f"{r.saturation_time:.3f} s"
        )
        print(f"saturation      {sat}")
        print(
            f"corner dev.     {_mm(r.corner_deviation)} (planned "
            f"{_mm(r.planned_corner_deviation)})"
        )
        status = 0 if r.success else 1
        # the figure: the job placed as the generator placed it, against the drawn samples
        job = parse_job(text, fmt, name=args.file).transformed(
            r.scale, r.rotation, (r.offset.x, r.offset.y)
        )
        xy = np.array(drawn).reshape(-1, 2)
        errors = contour_error(xy, job) if len(xy) else np.zeros(0)
        figure = args.figure or os.path.splitext(os.path.basename(args.file))[0] + ".png"
        write_figure(
            figure, job, xy, stamps, errors,
            f"{os.path.basename(args.file)}: {r.cycle_time:.2f} s, contour RMS "
            f"{_mm(r.contour_error_rms)}",
        )
        print(f"figure          {figure}")
        return status
    finally:
        client.destroy()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
