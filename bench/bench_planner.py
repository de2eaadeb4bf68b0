#!/usr/bin/env python3
"""CPU time of the CNC job planner (issue 17 item 2): a 1000-segment job plans in under 1 s.

The job is G-code written here: ``--segments`` motions (default 1000) along a closed wavy ring
of G1 lines with a G2/G3 arc every ``--arc-every`` motions, G64 P0.05 (blended corners), F1500,
placed with ``fit``; plus each shipped job of ``pantograph_kinematics/jobs``. For each, the CPU
time of ``plan_job`` (time.process_time, this process, one thread) over ``--runs`` runs: median
and max, and the plan's size, cycle time and lower bound. No rclpy import. Run:

    .venv/bin/python bench/bench_planner.py               # ~30 s
    .venv/bin/python bench/bench_planner.py --segments 5000 --runs 3
    .venv/bin/python bench/bench_planner.py --profile     # + cProfile of one 1000-segment plan
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = pathlib.Path(__file__).resolve().parents[1]
_SOURCE = "--source" in sys.argv
try:
    import importlib.util as _ilu

    # not the submodule: that would import the package
    _spec = _ilu.find_spec("pantograph_kinematics")
    _installed = _spec is not None and any(
        (pathlib.Path(d) / "planner.py").exists()
        for d in (_spec.submodule_search_locations or []))
except (ImportError, ValueError):
    _installed = False
if _SOURCE or not _installed:
    for _pkg in ("pantograph_common", "pantograph_kinematics"):
        _p = str(ROOT / _pkg)
        if _p not in sys.path:
            sys.path.insert(0, _p)
sys.path.insert(0, str(ROOT / "bench"))

import _common as C  # noqa: E402

TARGET_S = 1.0  # CPU s for a 1000-segment job (issue 17)


def wavy_ring_gcode(segments: int, arc_every: int = 10) -> str:
    """G-code of ``segments`` motions around a ring of radius 40 mm with a 3 mm wave (mm, G21)."""
    lines = ["(bench: wavy ring)", "G21 G90 G17 G94 G64 P0.05", "G0 Z1"]
    pts = []
    for i in range(segments + 1):
        phi = 2.0 * math.pi * i / segments
        r = 40.0 + 3.0 * math.sin(12.0 * phi)
        pts.append((r * math.cos(phi), r * math.sin(phi)))
    lines.append(f"G0 X{pts[0][0]:.4f} Y{pts[0][1]:.4f}")
    lines.append("G1 Z-0.2 F600")
    lines.append("F1500")
    for i in range(1, segments + 1):
        x, y = pts[i]
        if arc_every and i % arc_every == 0:
            # an arc through the next point: centre on the chord's perpendicular, radius 1.5 chord
            x0, y0 = pts[i - 1]
            R = 1.5 * math.hypot(x - x0, y - y0)
            lines.append(f"G3 X{x:.4f} Y{y:.4f} R{R:.4f}")
        else:
            lines.append(f"G1 X{x:.4f} Y{y:.4f}")
    lines += ["G0 Z1", "M2"]
    return "\n".join(lines) + "\n"


def measure(job, runs: int, **kw):
    from pantograph_kinematics.planner import plan_job

    cpu = []
    plan = None
    for _ in range(runs):
        t0 = time.process_time()
        plan = plan_job(job, **kw)
        cpu.append(time.process_time() - t0)
    return plan, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=1000)
    ap.add_argument("--arc-every", type=int, default=10)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--source", action="store_true",
                    help="measure the source tree instead of install/")
    args = ap.parse_args()

    from pantograph_kinematics.job_input import parse_job
    from pantograph_kinematics.placement import place_job

    print(C.header("CNC job planner: CPU time of plan_job", ros=False))
    cpu0 = C.cpu_snapshot()
    rows = []
    job = place_job(parse_job(wavy_ring_gcode(args.segments, args.arc_every), "gcode",
                              "wavy ring")).job
    jobs = [(f"wavy ring, {len(job.motions)} motions", job)]
    for path in sorted((ROOT / "pantograph_kinematics" / "jobs").glob("*")):
        from pantograph_kinematics.job_input import load_placed_job

        jobs.append((path.name, load_placed_job(str(path)).job))
    for name, jb in jobs:
        plan, cpu = measure(jb, args.runs)
        med, _, mx = C.summary(cpu)
        rows.append([name, len(jb.motions), len(plan.segments), plan.s.size, C.fmt(med), C.fmt(mx),
                     C.fmt(plan.cycle_time, 4), C.fmt(plan.lower_bound, 4),
                     C.fmt(plan.cycle_time / plan.lower_bound, 4)])
    print(C.table(["job", "motions", "planned curves", "grid nodes", "CPU s median", "CPU s max",
                   "cycle s", "lower bound s", "cycle / bound"], rows))
    print(
        f"\nmachine during the runs: {C.machine_state(cpu0)}; load average at the end {C.load()}")
    med = float(rows[0][4])
    print(
        f"target: {args.segments}-segment job in < {TARGET_S} s CPU: "
        f"{'met' if med < TARGET_S else 'NOT met'} ({med} s median)")
    if args.profile:
        import cProfile

        from pantograph_kinematics.planner import plan_job

        prof = cProfile.Profile()
        prof.enable()
        plan_job(job)
        prof.disable()
        print(C.profile_table(prof, 15))
    return 0


if __name__ == "__main__":
    sys.exit(main())
