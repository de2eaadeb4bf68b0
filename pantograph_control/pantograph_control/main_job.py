"""The main job (README's first command): the report's experiments on the simulated stack.

Three modes, the same experiments and the same table (``--mode``, ``--processes``; ``--modes``
runs several, each in a child process, and prints one table with a column per mode and the ratio
of each figure to its lockstep value):

- ``lockstep`` (default): every node of the stack in this process on one EventsExecutor, the
  simulator in lockstep (deterministic, faster than real time where the machine allows; time is
  the simulator's tick count);
- ``realtime``: the same nodes in this process, the simulator on its steady-clock timer, as
  ``bringup`` runs them; time comes from the joint_states stamps (ROS time);
- ``processes`` (``--mode realtime --processes``): one process per node as ``ros2 run`` starts
  them (bringup's process machinery, the YAML and the overrides as params files).

The simulator, ik, trajectory_generator and the recorder run for the whole job (in processes mode
the generator runs only for the path experiments), and for each experiment a fresh observer and
controller (or the open-loop voltage node for identification), configured as the report's
experiment was. References go over the real topics (reference/joints, reference/ee) and paths
through the trajectory generator; in real time the plant is reset with ``sim/reset`` and
``driver/enable`` and paths start over ``trajectory_generator/start``. Every experiment is measured
on its own stamp window. At the end: one table (experiment, metric, the report's value, ours), a
bag of every topic, results.json and figures in the output folder (``OUT/<mode>/`` with
``--modes``).

Experiments (../shared/reference/experiments.md): identification square waves (4.2), PV 25 deg
step (5.3), the three end-effector points with PV (5.4), the six state-feedback + observer
combinations to (3, 3) in (6.1-6.3), the disturbance rejection on the pure core (5.4.2, 6.6; the
same in every mode), square (5.5) and circle (6.7) with KF + LQ, and with the MPC a 23.65 deg
step (7.2.1), the circle (7.2.2) and the 2.5 cm square (max corner error).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
from dataclasses import asdict

from pantograph_control.experiments import Experiment, Row, experiments
from pantograph_control.loop_capture import Recorder
from pantograph_control.main_job_stack import MODES, MainJob
from pantograph_control.params_file import (bar_length_in, bar_length_note, generator_rate_in,
                                            loop_rate_in)
from pantograph_control.figure_worker import FigureWorker
from pantograph_control.results_table import combined_table, format_table, write_figures

__all__ = ["MODES", "MainJob", "Recorder", "bar_length_in", "bar_length_note", "generator_rate_in",
           "main",
           "mode_name", "run_mode", "run_modes", "selected"]


def mode_name(mode: str, processes: bool) -> str:
    """``--mode realtime --processes`` is the mode ``processes``."""
    return "processes" if processes and mode == "realtime" else mode


def selected(runs: list[Experiment], only: list[str] | None, skip: list[str] | None,
             no_core: bool = False) -> list[Experiment]:
    """Return the experiments selected by ``only`` and ``skip``, in the main job's order.

    Return the experiments whose name contains one of ``only`` (all when none) and none of
    ``skip``, in the main job's order.
    """
    return [e for e in runs if (not only or any(text in e.name for text in only))
            and not any(text in e.name for text in skip or ())
            and not (no_core and e.core is not None)]


def run_mode(args: argparse.Namespace, mode: str) -> int:
    """One mode in this process: the table, results.json, the bag and figures in ``args.out``."""
    import shutil

    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    from pantograph_control.bringup import default_params_file

    params_file = default_params_file()
    bar_length = bar_length_in(params_file)
    runs = selected(experiments(bar_length=bar_length), args.only, args.skip, args.no_core)
    started = time.monotonic()
    load_start = os.getloadavg()
    job = MainJob(args.out, rate=args.rate, record=not args.no_bag, mode=mode)
    # lockstep: each experiment's figure drawn in a second process while the next one runs
    worker = job.figure_worker = FigureWorker(background=mode == "lockstep")
    rows: list[Row] = []
    spans = []
    failures: list[str] = []
    try:
        for k, experiment in enumerate(runs, 1):
            t_wall = time.monotonic()
            print(f"[{k}/{len(runs)}] {experiment.name} (report {experiment.section}, {mode}) ...",
                  end="", flush=True)
            try:
                new_rows = job.run(experiment)
            except (RuntimeError, ValueError) as exc:
                if mode == "lockstep":
                    raise
                # real time: an experiment the loop lost (a refused path, a node that did not
                # come up, data its measurement cannot use: an identification whose square wave
                # never reached the plant) is reported and the job goes on; its rows are missing
                print(f" FAILED: {exc}", flush=True)
                job.warnings.append(f"main_job: experiment {experiment.name} failed: {exc}")
                failures.append(experiment.name)
                continue
            for row in new_rows:
                row.mode_independent = experiment.core is not None
            rows += new_rows
            if experiment.core is None:
                spans.append((experiment.name, job._t0, job._t1, job.segment))
                if worker.background:
                    write_figures(spans[-1:], args.out / "figures", worker)
            print(f" {time.monotonic() - t_wall:.1f} s", flush=True)
    except BaseException:
        worker.close()
        raise
    finally:
        counts = job.close()
    print()
    print(bar_length_note(bar_length, params_file))
    print(format_table(rows))
    if not worker.background:  # real time: drawn once the stack is stopped
        write_figures(spans, args.out / "figures", worker)
    figures = worker.finish()
    simulated = sum(t1 - t0 for _, t0, t1, _ in spans)
    summary = {"mode": mode, "rate": args.rate, "bar_length_m": bar_length,
               "rows": [asdict(r) for r in rows],
               "bag": str(args.out / "bag") if not args.no_bag else None,
               "bag_counts": counts, "figures": [str(p) for p in figures],
               "wall_time_s": time.monotonic() - started, "experiment_time_s": simulated,
               "load_start": list(load_start), "load_end": list(os.getloadavg()),
               "diagnostics_warnings": job.warnings,
               "failed_experiments": failures,
               "windows": [{"experiment": name, "t0": t0, "t1": t1} for name, t0, t1, _ in spans]}
    (args.out / "results.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"\n{mode}: {simulated:.1f} s of experiments in {summary['wall_time_s']:.1f} s wall; "
          f"bag {summary['bag']} ({sum(counts.values()) if counts else 0} messages); "
          f"{len(figures)} figures in {args.out / 'figures'}; load "
          f"{'/'.join(f'{v:.2f}' for v in os.getloadavg())}")
    if job.warnings:
        print(f"{len(job.warnings)} WARN/ERROR line(s) from /diagnostics (results.json: "
              f"diagnostics_warnings)")
    failed = [r for r in rows if r.passed is False]
    if failed:
        print(f"{len(failed)} result(s) outside the report's spec", file=sys.stderr)
    return 0


def run_modes(args: argparse.Namespace, modes: list[str], argv: list[str]) -> int:
    """Run each mode in a child process of its own, then one table over all of them.

    Each mode in a child process of its own (own ROS_DOMAIN_ID from ``--domain-ids``, else this
    one's), its results in ``OUT/<mode>``; then one table over all of them in ``OUT/results.json``.
    """
    import shutil
    import subprocess

    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    domains = [int(d) for d in args.domain_ids.split(",")] if args.domain_ids else []
    if domains and len(domains) != len(modes):
        raise SystemExit(f"--domain-ids needs one id per mode ({len(modes)}), got "
                         f"{args.domain_ids}")
    passthrough = []
    for flag in ("only", "skip"):
        for text in getattr(args, flag) or ():
            passthrough += [f"--{flag}", text]
    passthrough += ["--rate", str(args.rate)] + (["--no-bag"] if args.no_bag else [])
    results: dict[str, dict] = {}
    codes = {}
    for k, mode in enumerate(modes):
        driver_mode, processes = MODES[mode]
        child = [sys.executable, "-m", "pantograph_control.main_job", "--mode", driver_mode,
                 *(["--processes"] if processes else []), "--out", str(args.out / mode),
                 *passthrough] + (["--no-core"] if k > 0 or args.no_core else [])
        env = dict(os.environ)
        if domains:
            env["ROS_DOMAIN_ID"] = str(domains[k])
        print(f"=== main job, mode {mode} (ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0')}, load "
              f"{'/'.join(f'{v:.2f}' for v in os.getloadavg())}) ===", flush=True)
        codes[mode] = subprocess.call(child, env=env)
        path = args.out / mode / "results.json"
        if path.is_file():
            results[mode] = json.loads(path.read_text())
        else:
            print(f"mode {mode}: no results (exit code {codes[mode]})", file=sys.stderr)
    print()
    print(combined_table(results))
    print()
    for mode, r in results.items():
        print(f"- {mode}: {r['experiment_time_s']:.1f} s of experiments in {r['wall_time_s']:.1f} "
              f"s wall, load "
              f"{'/'.join(f'{v:.2f}' for v in r['load_start'])} at start, "
              f"{'/'.join(f'{v:.2f}' for v in r['load_end'])} at the end; "
              f"{len(r['diagnostics_warnings'])} WARN/ERROR diagnostics lines")
    (args.out / "results.json").write_text(json.dumps({"modes": results, "exit_codes": codes},
                                                      indent=2, default=str))
    return 0 if all(c == 0 for c in codes.values()) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="main_job", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"),
                        help="output folder (replaced)")
    parser.add_argument("--rate", type=float, default=None,
                        help="control rate [Hz] (default: the params file's rate, 500 Hz in "
                             "pantograph.yaml)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (deterministic, default) or realtime (the simulator on its "
                             "timer)")
    parser.add_argument("--processes", action="store_true",
                        help="with --mode realtime: one process per node")
    parser.add_argument("--modes",
                        help="several modes in one run, comma-separated, of " + ", ".join(MODES)
                        + ": one table with a column per mode and the ratios to lockstep; "
                        "OUT/<mode>/ each")
    parser.add_argument("--domain-ids",
                        help="with --modes: the ROS_DOMAIN_ID of each mode's run, comma-separated")
    parser.add_argument("--only", action="append", metavar="TEXT",
                        help="run only experiments whose name contains this text (repeatable: any "
                             "of them)")
    parser.add_argument("--skip", action="append", metavar="TEXT",
                        help="skip experiments whose name contains this text (repeatable)")
    parser.add_argument("--no-bag", action="store_true", help="do not record a bag")
    parser.add_argument("--no-core", action="store_true",
                        help="skip the pure-core experiments (mode independent)")
    args = parser.parse_args(argv)
    if args.rate is None:
        from pantograph_control.bringup import default_params_file

        args.rate = loop_rate_in(default_params_file())
    if not (args.rate > 0 and args.rate < float("inf")):
        parser.error(f"--rate must be a positive number of Hz, got {args.rate}")
    if args.processes and args.mode != "realtime":
        parser.error("--processes needs --mode realtime (lockstep runs in one process)")
    if args.modes:
        modes = [m for m in args.modes.split(",") if m]
        unknown = [m for m in modes if m not in MODES]
        if unknown or not modes:
            parser.error(f"unknown mode(s) {unknown}; choose from {', '.join(MODES)}")
        return run_modes(args, modes, argv or [])
    return run_mode(args, mode_name(args.mode, args.processes))


if __name__ == "__main__":
    sys.exit(main())
