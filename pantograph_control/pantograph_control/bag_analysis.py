"""Bag analysis and the command ``analyze <bag>``: the figures and numbers of report 5, 6, 7.

From a bag of the stack's topics (:mod:`pantograph_control.recorder_node`) this computes

* step metrics per joint for every step of the joint reference (rise 10-90 %, peak, 1 % settling
  time, overshoot, steady-state error; :func:`pantograph_control.metrics.step_metrics`). A *step*
  is a change between two holds of the reference (each held for at least ``min_hold`` s) that takes
  at most ``max_transition`` s: an instantaneous step as in 5.2-5.3 and 7.2.1, or a short
  point-to-point move from the trajectory generator (5.4); times are measured from the moment the
  reference left its previous value;
* tracking RMS and maximum error in joint space (reference/joints vs the encoder angles of
  joint_states) and in end-effector space (reference/ee vs the forward kinematics of the encoder
  angles, ``pantograph_kinematics.kinematics.forward_kinematics``);
* voltage use per joint (commanded and applied: max |V|, RMS, share of ticks at the limit);
* controller statistics from controller/state (solve time, saturation, fallback ticks);

and draws the report's kinds of figure (PNG, matplotlib Agg): joint angles vs reference, XY path
vs reference, voltages, errors.

Time base: the joint_states header stamps (t_k of the driver, DESIGN 3). A topic whose stamps are
on another clock (a node not on sim time in a lockstep run) is mapped onto it through the
reception times. References are held (zero-order hold) between their messages. For the
simulator in real-time mode, whose plant advances one period per tick however late the tick runs
(wall-clock stamps then overstate its time), ``time_base="ticks"`` / ``--time ticks`` uses the
sample index times the period instead.
Units in the returned values: rad, m, V, s; the printed table uses deg and mm.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .analysis_figures import write_figures
from .bag import TopicData, read_bag
from .bag_cli import TIME_BASES, ProgressBar, add_time_argument, bag_argument_parser
from .metrics import TrackingMetrics
from .record_metrics import (Step, StepResult, VoltageUsage, _clean, _tracking, ee_tracking,
                             find_steps,
                             joint_steps, voltage_usage, zoh)

__all__ = [
    "ProgressBar",
    "Step",
    "StepResult",
    "VoltageUsage",
    "Analysis",
    "zoh",
    "find_steps",
    "joint_steps",
    "voltage_usage",
    "ee_tracking",
    "analyze_data",
    "analyze_bag",
    "write_figures",
    "format_table",
    "main",
]

JOINT_STATES = "/pantograph/joint_states"
REFERENCE_JOINTS = "/pantograph/reference/joints"
REFERENCE_EE = "/pantograph/reference/ee"
CMD_VOLTAGE = "/pantograph/cmd_voltage"
CONTROLLER_STATE = "/pantograph/controller/state"
END_EFFECTOR = "/pantograph/end_effector"
PATH = "/pantograph/path"
TOPICS = (JOINT_STATES, REFERENCE_JOINTS, REFERENCE_EE, CMD_VOLTAGE, CONTROLLER_STATE,
          END_EFFECTOR, PATH)

# ----------------------------------------------------------------------------- analysis
@dataclass
class Analysis:
    """Everything :func:`analyze_data` found (SI units).

    ``series`` holds the aligned signals for the figures: t, position (N,2), reference (N,2),
    voltage_cmd (N,2), voltage_applied (N,2), ee (N,2), ee_ref (N,2), path (M,2).
    """

    window: tuple[float, float]
    counts: dict[str, int]
    joint_names: list[str]
    steps: list[StepResult] = field(default_factory=list)
    joint_tracking: dict[str, TrackingMetrics] = field(default_factory=dict)
    ee_tracking: TrackingMetrics | None = None
    voltage_command: dict[str, VoltageUsage] = field(default_factory=dict)
    voltage_applied: dict[str, VoltageUsage] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict:
        return _clean({
            "window": list(self.window),
            "counts": self.counts,
            "joint_names": self.joint_names,
            "steps": [s.as_dict() for s in self.steps],
            "joint_tracking": {k: asdict(v) for k, v in self.joint_tracking.items()},
            "ee_tracking": asdict(self.ee_tracking) if self.ee_tracking else None,
            "voltage_command": {k: asdict(v) for k, v in self.voltage_command.items()},
            "voltage_applied": {k: asdict(v) for k, v in self.voltage_applied.items()},
            "controller": self.controller,
        })


def _aligned_time(data: TopicData, js: TopicData) -> np.ndarray:
    """Return the times of ``data``'s messages on the joint_states clock (module docstring)."""
    stamps = data.stamp
    js_t = js.time
    if stamps.size and np.all(np.isfinite(stamps)) and js_t.size:
        span = max(js_t[-1] - js_t[0], 1.0)
        inside = (stamps >= js_t[0] - span) & (stamps <= js_t[-1] + span)
        if inside.mean() > 0.9 and np.any(stamps > 0):
            return stamps
    order = np.argsort(js.t, kind="stable")
    return np.interp(data.t, js.t[order], js_t[order])


def _sorted(t: np.ndarray, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    order = np.argsort(t, kind="stable")
    return (t[order], *(v[order] for v in values))



def analyze_data(data: Mapping[str, TopicData], start: float | None = None,
                 end: float | None = None,
                 bar_length: float = 0.1524, voltage_limit: float = 10.0, min_step: float = 0.005,
                 min_hold: float = 0.2, max_transition: float = 2.0, band: float = 0.01,
                 time_base: str = "stamp") -> Analysis:
    """Analyse topics read with :func:`pantograph_control.bag.read_bag` over [start, end] s.

    Times are on the joint_states clock (default: everything). See the module docstring for the
    definitions.

    ``time_base``: ``stamp`` (joint_states header stamps) or ``ticks`` (sample index times the
    median period, the plant's own time for the simulator in real-time mode, whose plant advances
    one period per tick however late the tick runs); other topics follow through their stamps.
    """
    if time_base not in TIME_BASES:
        raise ValueError(f"time_base must be one of {TIME_BASES}, got {time_base!r}")
    js = data.get(JOINT_STATES)
    if js is None or len(js) < 2:
        raise ValueError("the bag has no /pantograph/joint_states to analyse")
    t_all = js.time
    pos_all = np.asarray(js["position"], dtype=float)
    if pos_all.ndim != 2:
        raise ValueError("joint_states positions have a varying number of joints")
    effort = js.fields.get("effort")
    if effort is not None and np.asarray(effort).shape == pos_all.shape:
        eff_all = np.asarray(effort, dtype=float)
    else:  # no applied voltage in the record
        eff_all = np.full_like(pos_all, np.nan)
    t_all, pos_all, eff_all = _sorted(t_all, pos_all, eff_all)
    stamps_all = t_all
    if time_base == "ticks":
        t_all = t_all[0] + float(np.median(np.diff(t_all))) * np.arange(t_all.size)
    lo = t_all[0] if start is None else float(start)
    hi = t_all[-1] if end is None else float(end)
    if not hi > lo:
        raise ValueError(f"empty analysis window [{lo}, {hi}] s")
    sel = (t_all >= lo) & (t_all <= hi)
    if sel.sum() < 2:
        raise ValueError(f"fewer than two joint_states samples in [{lo}, {hi}] s")
    t = t_all[sel]
    pos = pos_all[sel]
    applied = eff_all[sel]
    names = [str(n) for n in js["name"][0]] if "name" in js.fields and len(js["name"]) else []
    if len(names) != pos.shape[1]:
        names = [f"joint{i}" for i in range(pos.shape[1])]
    nj = pos.shape[1]

    def held(topic: str, field_name: str, width: int) -> np.ndarray:
        td = data.get(topic)
        if td is None or len(td) == 0 or field_name not in td.fields:
            return np.full((t.size, width), np.nan)
        values = np.asarray(td[field_name], dtype=float).reshape(len(td), -1)[:, :width]
        tt = _aligned_time(td, js)
        if time_base == "ticks":
            tt = np.interp(tt, stamps_all, t_all)
        tt, vv = _sorted(tt, values)
        return zoh(tt, vv, t)

    reference = held(REFERENCE_JOINTS, "position", nj)
    if not np.isfinite(reference).any() and CONTROLLER_STATE in data:
        reference = held(CONTROLLER_STATE, "reference", nj)
    command = held(CMD_VOLTAGE, "voltage", nj)
    ee_ref = np.column_stack([held(REFERENCE_EE, "point.x", 1)[:, 0],
                              held(REFERENCE_EE, "point.y", 1)[:, 0]])

    counts = {topic: len(td) for topic, td in data.items()}
    result = Analysis(window=(float(t[0]), float(t[-1])), counts=counts, joint_names=names)
    for j in range(nj):
        if np.isfinite(reference[:, j]).any():
            result.steps.extend(joint_steps(t, pos[:, j], reference[:, j], joint=j, name=names[j],
                                            band=band, min_step=min_step, min_hold=min_hold,
                                            max_transition=max_transition))
            tr = _tracking(t, pos[:, j], reference[:, j])
            if tr is not None:
                result.joint_tracking[names[j]] = tr
        cmd = command[:, j]
        if np.isfinite(cmd).any():
            result.voltage_command[names[j]] = voltage_usage(cmd, voltage_limit)
        if np.isfinite(applied[:, j]).any():
            result.voltage_applied[names[j]] = voltage_usage(applied[:, j], voltage_limit)
    result.steps.sort(key=lambda s: (s.step.t_step, s.joint))
    ee = np.full((t.size, 2), np.nan)
    if nj == 2:
        ee, err = ee_tracking(pos, np.where(np.isfinite(ee_ref), ee_ref, np.nan), bar_length)
        ok = np.isfinite(err)
        if ok.sum() >= 2:
            result.ee_tracking = TrackingMetrics(rms=float(np.sqrt(np.mean(err[ok] ** 2))),
                                                 max=float(np.max(err[ok])), samples=int(ok.sum()))
    result.controller = _controller_stats(data.get(CONTROLLER_STATE), js,
                                          float(np.interp(lo, t_all, stamps_all)),
                                          float(np.interp(hi, t_all, stamps_all)))
    path_xy = np.empty((0, 2))
    path = data.get(PATH)
    if path is not None and path.messages:
        poses = path.messages[-1].poses
        path_xy = np.array([[p.pose.position.x, p.pose.position.y] for p in poses]).reshape(-1, 2)
    result.series = {"t": t, "position": pos, "reference": reference, "voltage_cmd": command,
                     "voltage_applied": applied, "ee": ee, "ee_ref": ee_ref, "path": path_xy,
                     "voltage_limit": np.array(voltage_limit)}
    return result


def _controller_stats(state: TopicData | None, js: TopicData, lo: float, hi: float) -> dict:
    if state is None or len(state) == 0:
        return {}
    t = _aligned_time(state, js)
    sel = (t >= lo) & (t <= hi)
    if not sel.any():
        return {}
    out: dict[str, Any] = {"ticks": int(sel.sum())}
    if "solve_time" in state.fields:
        st = np.asarray(state["solve_time"], dtype=float)[sel]
        out["solve_time_median"] = float(np.median(st))
        out["solve_time_p99"] = float(np.percentile(st, 99))
        out["solve_time_max"] = float(np.max(st))
    if "saturated" in state.fields:
        sat = np.asarray(state["saturated"], dtype=float).reshape(len(state), -1)[sel]
        out["saturated_share"] = [float(v) for v in sat.mean(axis=0)]
    for key in ("controller", "observer", "mode"):
        if key in state.fields:
            values, n = np.unique(np.asarray(state[key], dtype=object)[sel].astype(str),
                                  return_counts=True)
            out[key] = {str(v): int(c) for v, c in zip(values, n)}
    return out


def analyze_bag(path, start: float | None = None, end: float | None = None, progress=None,
                **kwargs: Any) -> Analysis:
    """:func:`analyze_data` of a bag (MCAP or sqlite3); ``progress(done, total)`` while reading."""
    data = read_bag(path, topics=TOPICS, keep_messages=(PATH,), progress=progress)
    return analyze_data(data, start, end, **kwargs)


# ----------------------------------------------------------------------------- table
def _f(v: float | None, fmt: str, scale: float = 1.0) -> str:
    if v is None or not math.isfinite(v):
        return "-" if v is None or math.isnan(v) else "inf"
    return format(v * scale, fmt)


def format_table(analysis: Analysis) -> str:
    """Return the analysis as a printable table (angles in deg, lengths in mm)."""
    deg = 180.0 / math.pi
    lines = [f"window {analysis.window[0]:.3f} .. {analysis.window[1]:.3f} s; messages: "
             + ", ".join(f"{k.rsplit('/pantograph/', 1)[-1]} {v}" for k,
                         v in sorted(analysis.counts.items()))]
    if analysis.steps:
        t0 = analysis.window[0]
        lines += ["", "steps (t from the window start; rise, peak, 1 % settling from the step)",
                  f"{'joint':<9}{'t [s]':>9}{'from':>8}{'to [deg]':>9}{'rise':>8}{'peak t':>8}"
                  f"{'settle':>8}{'OS [%]':>8}{'e_ss [deg]':>11}"]
        for s in analysis.steps:
            m = s.metrics
            lines.append(f"{s.name:<9}{s.step.t_step - t0:>9.3f}{s.step.r_from * deg:>8.2f}"
                         f"{s.step.r_to * deg:>9.2f}"
                         f"{_f(m.rise_time, '.3f'):>8}{_f(m.peak_time, '.3f'):>8}"
                         f"{_f(m.settling_time, '.3f'):>8}"
                         f"{_f(m.overshoot, '.2f'):>8}{_f(m.steady_state_error, '.3f', deg):>11}")
    if analysis.joint_tracking or analysis.ee_tracking:
        lines += ["", "tracking error             RMS        max"]
        for name, tr in analysis.joint_tracking.items():
            lines.append(f"{name + ' [deg]':<22}{tr.rms * deg:>9.4f}{tr.max * deg:>11.4f}")
        if analysis.ee_tracking:
            tr = analysis.ee_tracking
            lines.append(f"{'end effector [mm]':<22}{tr.rms * 1e3:>9.4f}{tr.max * 1e3:>11.4f}")
    if analysis.voltage_command or analysis.voltage_applied:
        lines += ["", f"{'voltage [V]':<22}{'max|V|':>9}{'RMS':>9}{'mean|V|':>9}{'at limit':>10}"]
        for label, table in (("cmd", analysis.voltage_command),
                             ("applied", analysis.voltage_applied)):
            for name, u in table.items():
                lines.append(f"{name + ' ' + label:<22}{u.max_abs:>9.3f}{u.rms:>9.3f}"
                             f"{u.mean_abs:>9.3f}"
                             f"{100 * u.at_limit:>9.2f}%")
    c = analysis.controller
    if c.get("ticks"):
        lines += ["", f"controller: {c.get('controller', {})}, observer {c.get('observer', {})}, "
                      f"modes {c.get('mode', {})}"]
        if "solve_time_median" in c:
            lines.append(f"solve time median {c['solve_time_median'] * 1e3:.3f} ms, p99 "
                         f"{c['solve_time_p99'] * 1e3:.3f} ms, max "
                         f"{c['solve_time_max'] * 1e3:.3f} ms")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``analyze <bag> [--out DIR] [--json FILE] [--start S] [--end S]``."""
    parser = bag_argument_parser(
        "analyze",
        "Step metrics, tracking errors, voltage use and the report's figures from a bag of the "
        "pantograph stack.", "folder for the PNG figures (default: <bag>_analysis)")
    parser.add_argument("--start", type=float, default=None,
                        help="window start [s, joint_states clock]")
    parser.add_argument("--end", type=float, default=None, help="window end [s]")
    parser.add_argument("--bar-length", type=float, default=0.1524, help="L_b [m] for the FK")
    parser.add_argument("--voltage-limit", type=float, default=10.0, help="amplifier limit [V]")
    parser.add_argument("--min-step", type=float, default=0.005,
                        help="smallest reference step [rad]")
    add_time_argument(parser)
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    bar = None if args.no_progress else ProgressBar("reading bag")
    started = time.monotonic()
    try:
        analysis = analyze_bag(args.bag, args.start, args.end, progress=bar,
                               bar_length=args.bar_length,
                               voltage_limit=args.voltage_limit, min_step=args.min_step,
                               time_base=args.time)
    except ValueError as exc:
        if bar is not None:
            bar.close()
        print(f"analyze: error: {exc}", file=sys.stderr)
        return 1
    if bar is not None:
        bar.close()
    print(format_table(analysis))
    if not args.no_figures:
        out = args.out or args.bag.with_name(args.bag.name + "_analysis")
        for path in write_figures(analysis, out):
            print(f"figure: {path}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(analysis.as_dict(), indent=2))
        print(f"json: {args.json}")
    print(f"analysed in {time.monotonic() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
