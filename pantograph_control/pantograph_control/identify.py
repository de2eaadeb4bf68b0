"""Model identification of the SRV02 servos from a bag, and its command ``identify`` (report 4.2).

The open-loop experiments found in the record, each identified by
:mod:`pantograph_control.square_wave_fit` (K, tau, d from square waves, 4.2.2-4.2.3) or
:mod:`pantograph_control.frequency_response` (Bode points from sines, 4.4.2); the excitations are
:mod:`pantograph_control.identification_signals`'. This module re-exports their names.

Model (report 4.2): G(s) = Theta(s) / V(s) = K e^{-d s} / (s (tau s + 1)), i.e. the speed answers
the voltage through K e^{-d s} / (tau s + 1).  Units: rad, rad/s, V, s.
"""
from __future__ import annotations

import json
import math
import pathlib
import sys
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pantograph_common.report import DELAY, GAIN, TIME_CONSTANT
from pantograph_control.bag_cli import (TIME_BASES, ProgressBar, add_time_argument,
                                        bag_argument_parser)
from pantograph_control.frequency_response import (FrequencyPoint, frequency_point,
                                                   frequency_point_detail,
                                                   model_phase, model_response)
from pantograph_control.identification_signals import (DERIVATIVE_SAMPLES, sine, sine_amplitude,
                                                       square_wave,
                                                       window_derivative)
from pantograph_control.square_wave_fit import SquareWaveFit, fit_square_wave, identify_square_wave

__all__ = [
    "DERIVATIVE_SAMPLES",
    "SquareWaveFit",
    "FrequencyPoint",
    "Experiment",
    "square_wave",
    "sine",
    "sine_amplitude",
    "window_derivative",
    "fit_square_wave",
    "identify_square_wave",
    "frequency_point",
    "frequency_point_detail",
    "model_phase",
    "model_response",
    "find_experiments",
    "identify_bag",
    "plot_bode",
    "main",
]


# ----------------------------------------------------------------------------- bags
@dataclass(frozen=True)
class Experiment:
    """An open-loop experiment found in a record.

    kind ``square`` or ``sine``, motor index (0 = servo_a), sample range [start, stop), amplitude
    [V], omega [rad/s] (sines) or the square-wave period [s].
    """

    kind: str
    motor: int
    start: int
    stop: int
    amplitude: float
    omega: float = math.nan
    period: float = math.nan


def _active_windows(v: np.ndarray, t: np.ndarray, gap: float,
                    min_length: float) -> list[tuple[int, int]]:
    active = np.abs(v) > 1e-6
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return []
    windows = []
    start = prev = int(idx[0])
    for i in idx[1:]:
        i = int(i)
        if t[i] - t[prev] > gap:
            windows.append((start, prev + 1))
            start = i
        prev = i
    windows.append((start, prev + 1))
    return [(a, b) for a, b in windows if t[b - 1] - t[a] >= min_length]


def _classify(t: np.ndarray, v: np.ndarray) -> tuple[str, float, float, float]:
    amp = float(np.max(np.abs(v)))
    levels = np.abs(np.abs(v) - amp) <= 1e-3 * amp + 1e-9
    # 85 %: ticks at 0 V (a late command, the watchdog) or slew-limited edges are tolerated; the
    # fit uses the voltage as applied
    if levels.mean() >= 0.85 and np.any(v > 0) and np.any(v < 0):
        edges = np.flatnonzero(np.diff(np.sign(v)) != 0)
        period = 2.0 * float(np.median(np.diff(t[edges]))) if edges.size >= 2 else math.nan
        return "square", amp, math.nan, period
    vc = v - v.mean()
    up = np.flatnonzero((vc[:-1] < 0) & (vc[1:] >= 0))
    if up.size >= 3:
        omega = 2.0 * math.pi / float(np.median(np.diff(t[up])))
        s = t - t[0]
        basis = np.column_stack([np.ones_like(s), np.cos(omega * s), np.sin(omega * s)])
        coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
        amp_fit = float(math.hypot(coef[1], coef[2]))
        rms = float(np.sqrt(np.mean((v - basis @ coef) ** 2)))
        if amp_fit > 0 and rms <= 0.02 * amp_fit:
            # refine omega from the phase drift of the fit over the window (zero crossings are
            # sample-quantised)
            def cost(om: float) -> float:
                b = np.column_stack([np.ones_like(s), np.cos(om * s), np.sin(om * s)])
                c, *_ = np.linalg.lstsq(b, v, rcond=None)
                return float(np.sum((v - b @ c) ** 2))
            from scipy.optimize import minimize_scalar

            res = minimize_scalar(cost, bounds=(0.98 * omega, 1.02 * omega), method="bounded",
                                  options={"xatol": 1e-7 * omega})
            return "sine", amp_fit, float(res.x), math.nan
    return "other", amp, math.nan, math.nan


def find_experiments(t, voltages, gap: float = 0.3, min_length: float = 0.5) -> list[Experiment]:
    """Open-loop experiments in a record.

    Windows in which one motor's voltage is non-zero (separated by more than ``gap`` s of 0 V, at
    least ``min_length`` s long) and is a clean square wave (two levels +/-A) or a clean sine (RMS
    deviation from a fitted sine < 2 %). Anything else (closed-loop commands) is left out.
    ``voltages``: (N, 2) [V].
    """
    ta = np.asarray(t, dtype=float).ravel()
    va = np.asarray(voltages, dtype=float)
    if va.ndim != 2 or va.shape[0] != ta.size:
        raise ValueError(f"voltages must have shape (N, motors) with N = len(t), got {va.shape}")
    found = []
    for motor in range(va.shape[1]):
        for a, b in _active_windows(va[:, motor], ta, gap, min_length):
            kind, amp, omega, period = _classify(ta[a:b], va[a:b, motor])
            if kind != "other":
                found.append(Experiment(kind, motor, a, b, amp, omega, period))
    return sorted(found, key=lambda e: (e.start, e.motor))


def identify_bag(path, lead: float = 0.1, progress=None, time_base: str = "stamp") -> dict:
    """Identify every square-wave and sine experiment of a bag's ``joint_states``.

    Effort = applied voltage; position = encoder angle. Returns a dict with ``square`` (per
    experiment: motor, amplitude, K, tau, d, classical), ``sine`` (frequency points), ``models``
    (mean K, tau, d per motor) and ``joint_names``.

    ``time_base``: ``stamp`` (the header stamps: the real plant, or the simulator in lockstep) or
    ``ticks`` (sample index times the median period: the simulator in real-time mode, whose plant
    advances one period per tick however late the tick comes).
    """
    from .bag import read_bag

    data = read_bag(path, topics=["/pantograph/joint_states", "/pantograph/controller/state"],
                    progress=progress)
    js = data.get("/pantograph/joint_states")
    if js is None or len(js) < 10:
        raise ValueError(f"bag {path} has no /pantograph/joint_states to identify from")
    if time_base not in TIME_BASES:
        raise ValueError(f"time_base must be one of {TIME_BASES}, got {time_base!r}")
    t = js.time
    if time_base == "ticks":
        t = t[0] + float(np.median(np.diff(t))) * np.arange(t.size)
    pos = np.asarray(js["position"], dtype=float)
    volts = np.asarray(js["effort"], dtype=float)
    if pos.ndim != 2 or volts.ndim != 2 or volts.shape != pos.shape:
        raise ValueError("joint_states needs position and effort (applied voltage) for every "
                         "joint")
    names = (list(js["name"][0]) if "name" in js.fields and len(js["name"])
             else ["servo_a", "servo_b"])
    running = _closed_loop_mask(data.get("/pantograph/controller/state"), js)
    out: dict = {"square": [], "sine": [], "models": {}, "joint_names": names}
    dt = float(np.median(np.diff(t)))
    n_lead = int(round(lead / dt))
    for exp in find_experiments(t, volts):
        if running is not None and running[exp.start:exp.stop].any():
            continue
        a = max(0, exp.start - n_lead)
        sl = slice(a, exp.stop)
        if exp.kind == "square":
            fit = fit_square_wave(t[sl], volts[sl, exp.motor], pos[sl, exp.motor])
            out["square"].append({"motor": names[exp.motor], "amplitude": exp.amplitude,
                                  "period": exp.period, "t_start": float(t[exp.start]),
                                  "K": fit.gain, "tau": fit.time_constant, "d": fit.delay,
                                  "classical": list(fit.classical),
                                  "rms_residual": fit.rms_residual, "edges": fit.edges})
        else:
            try:
                p = frequency_point_detail(t[sl], volts[sl, exp.motor], pos[sl, exp.motor],
                                           exp.omega)
            except ValueError:
                continue
            out["sine"].append({"motor": names[exp.motor], "amplitude": exp.amplitude,
                                **p.as_dict()})
    for name in names:
        rows = [r for r in out["square"] if r["motor"] == name]
        if rows:
            out["models"][name] = {k: float(np.mean([r[k] for r in rows])) for k in ("K", "tau",
                                                                                     "d")}
    return out


def _closed_loop_mask(state, js) -> np.ndarray | None:
    """Return True at joint_states samples while a controller reported mode 'running'."""
    if state is None or len(state) == 0 or "mode" not in state.fields:
        return None
    running = np.asarray([m == "running" for m in state["mode"]])
    if not running.any():
        return None
    # map by receive time: the state in force at each joint_states reception
    idx = np.searchsorted(state.t, js.t, side="right") - 1
    mask = np.zeros(len(js), dtype=bool)
    ok = idx >= 0
    mask[ok] = running[idx[ok]]
    return mask


def plot_bode(points: Sequence[dict], path, gain: float = GAIN,
              time_constant: float = TIME_CONSTANT,
              delay: float = DELAY, title: str = "") -> pathlib.Path:
    """Write a PNG of the model's Bode diagram (magnitude dB, phase deg) and return its path.

    The measured ``points`` (dicts with omega, gain, phase [rad]) are drawn over it (report
    Fig. 19).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = pathlib.Path(path)
    oms = [p["omega"] for p in points] or [1.0]
    w = np.logspace(math.log10(min(min(oms) / 3, 0.5)), math.log10(max(max(oms) * 3, 100.0)), 400)
    g = model_response(w, gain, time_constant, delay)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    ax_m.semilogx(w, 20 * np.log10(np.abs(g)),
                  label=f"model K={gain:.3f}, tau={time_constant:.4f}, d={delay:.3f}")
    ax_p.semilogx(w, np.degrees(model_phase(w, time_constant, delay)))
    if points:
        ax_m.semilogx([p["omega"] for p in points], [20 * math.log10(p["gain"]) for p in points],
                      "o", color="C3", label="measured (sine, detrended, cut)")
        ax_p.semilogx([p["omega"] for p in points], [math.degrees(p["phase"]) for p in points],
                      "o", color="C3")
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    ax_m.grid(True, which="both", alpha=0.3)
    ax_p.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    ax_m.set_title(title or "frequency validation (report 4.4.2)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _progress_printer(label: str):
    return ProgressBar(label)


def main(argv: Sequence[str] | None = None) -> int:
    """``identify <bag> [--out DIR] [--json FILE]``: K, tau, d per motor and Bode points."""
    parser = bag_argument_parser(
        "identify",
        "Identify K, tau, d per motor from open-loop square-wave experiments (report 4.2) and "
        "frequency-response points from sine experiments (4.4.2) in a bag.",
        "folder for the Bode figures (default: <bag>_identify)")
    add_time_argument(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    bar = None if args.no_progress else _progress_printer("reading bag")
    try:
        result = identify_bag(args.bag, progress=bar, time_base=args.time)
    except ValueError as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    if not result["square"] and not result["sine"]:
        print("identify: no open-loop square-wave or sine experiment found in the bag",
              file=sys.stderr)
        return 1
    print(_format(result))
    out = args.out or args.bag.with_name(args.bag.name + "_identify")
    figures = []
    for name in result["joint_names"]:
        pts = [p for p in result["sine"] if p["motor"] == name]
        model = result["models"].get(name, {"K": GAIN, "tau": TIME_CONSTANT, "d": DELAY})
        if pts:
            figures.append(str(plot_bode(pts, out / f"bode_{name}.png", model["K"], model["tau"],
                                         model["d"], title=f"{name}: frequency validation")))
    result["figures"] = figures
    for f in figures:
        print(f"figure: {f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, default=float))
    return 0


def _format(result: dict) -> str:
    lines = []
    if result["square"]:
        lines.append("square-wave identification (report 4.2; fit of the 10-sample derivative)")
        lines.append(f"{'motor':<10}{'amp [V]':>9}{'K':>9}{'tau [s]':>10}{'d [s]':>9}")
        for r in result["square"]:
            lines.append(f"{r['motor']:<10}{r['amplitude']:>9.3f}{r['K']:>9.4f}{r['tau']:>10.5f}{r['d']:>9.4f}")
        for name, m in result["models"].items():
            lines.append(f"{name + ' mean':<19}{m['K']:>9.4f}{m['tau']:>10.5f}{m['d']:>9.4f}")
    if result["sine"]:
        lines.append("")
        lines.append("frequency points (report 4.4.2; detrended, cut to whole periods, FFT)")
        lines.append(f"{'motor':<10}{'w [rad/s]':>10}{'gain dB':>9}{'model dB':>9}"
                     f"{'phase':>9}{'model':>9}")
        for p in result["sine"]:
            m = result["models"].get(p["motor"], {"K": GAIN, "tau": TIME_CONSTANT, "d": DELAY})
            g = model_response(p["omega"], m["K"], m["tau"], m["d"])
            ph = math.degrees(float(model_phase(p["omega"], m["tau"], m["d"])))
            lines.append(f"{p['motor']:<10}{p['omega']:>10.3f}{p['gain_db']:>9.2f}"
                         f"{20 * math.log10(abs(g)):>9.2f}{p['phase_deg']:>9.1f}{ph:>9.1f}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
