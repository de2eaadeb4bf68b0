"""``design`` command: every design of report 4.5, 5 and 6 with the report's numbers beside.

    design [--gain K] [--time-constant TAU] [--delay D] [--rate HZ] [--json PATH]

Prints a table (model analysis, P, PV, state feedback by pole placement and LQ, observers, the
seven controller/observer loops with their delays, S and T of 5.4.2 / 6.6) and optionally writes
the same numbers as JSON.  Units: V, rad, s; margins: absolute gain, degrees.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Sequence

import numpy as np

from pantograph_common import report

from . import joint_designs as design, loop_analysis as analysis
from .controllers import (DEFAULT_LQ_BANDWIDTH, DEFAULT_LQ_R, DEFAULT_STATE_FEEDBACK_POLES,
                          make_observer)
from .joint_designs import REPORT, DesignError
from .model import ServoModel

__all__ = ["design_report", "format_report", "main", "COMBINATIONS"]

#: The seven controller/observer combinations the report ran (5.2-5.3, 6.1-6.3).
COMBINATIONS: tuple[tuple[str, str], ...] = (
    ("pv", "derivative"),
    ("state_feedback_place", "derivative"), ("state_feedback_lq", "derivative"),
    ("state_feedback_place", "luenberger"), ("state_feedback_lq", "luenberger"),
    ("state_feedback_place", "kalman"), ("state_feedback_lq", "kalman"),
)


def _c(z: complex) -> list[float]:
    return [float(np.real(z)), float(np.imag(z))]


def _fmt_poles(p: Sequence[complex]) -> str:
    out = []
    for z in p:
        z = complex(z)
        if abs(z.imag) < 1e-9:
            out.append(f"{z.real:.4g}")
        elif z.imag > 0:
            out.append(f"{z.real:.4g}±{z.imag:.4g}j")
    return ", ".join(out)


def _m(m: analysis.Margins) -> str:
    gm = "inf" if not math.isfinite(m.gain_margin) else f"{m.gain_margin:.4g}"
    return f"PM {m.phase_margin:.2f} deg @ {m.w_phase_margin:.4g} rad/s, GM {gm}"


_SF_CACHE: dict[tuple, design.StateFeedbackDesign] = {}


def _sf_design(kind: str, observer: str, model: ServoModel,
               plain: bool = False) -> design.StateFeedbackDesign:
    key = (kind, observer, model, plain)
    if key not in _SF_CACHE:
        if len(_SF_CACHE) > 64:
            _SF_CACHE.clear()
        _SF_CACHE[key] = _sf_design_uncached(kind, observer, model, plain)
    return _SF_CACHE[key]


def _sf_design_uncached(kind: str, observer: str, model: ServoModel,
                        plain: bool) -> design.StateFeedbackDesign:
    if kind == "state_feedback_place":
        return design.design_state_feedback_place(DEFAULT_STATE_FEEDBACK_POLES[observer], model)
    if plain:
        return design.design_state_feedback_lq(DEFAULT_LQ_R[observer], None, model)
    return design.design_state_feedback_lq(DEFAULT_LQ_R[observer], None, model,
                                           bandwidth=DEFAULT_LQ_BANDWIDTH[observer])


def _combo_loop(kind: str, observer: str, model: ServoModel, rate: float, pv: design.PVDesign,
                derivative_cutoff: float, with_delay: bool):
    """Loop gain at the plant input of one combination; with the delay d + 1/rate (Pade 2)."""
    m = ServoModel(model.gain, model.time_constant,
                   model.delay + 1.0 / rate) if with_delay else model
    order = 2 if with_delay and m.delay > 0 else None
    if kind == "pv":
        # u = -Kp y - Kv H(s) y (r = 0) -> L = (Kp + Kv H) P
        h = analysis.derivative_filter_tf(derivative_cutoff)
        p = m.pade_tf(order) if order else m.tf()
        return (pv.kp + pv.kv * h) * p
    d = _sf_design(kind, observer, model)
    if observer == "derivative":
        return analysis.state_feedback_open_loop(m, d.kx, d.ki,
                                                 derivative_cutoff=derivative_cutoff,
                                                 pade_order=order)
    gain = (design.design_luenberger_place(model=model).gain if observer == "luenberger"
            else design.design_kalman(model=model).gain)
    return analysis.state_feedback_open_loop(m, d.kx, d.ki, observer_gain=gain, pade_order=order)


def design_report(model: ServoModel | None = None, rate: float = 1000.0,
                  derivative_cutoff: float = 50.0, sweep: bool = True) -> dict[str, Any]:
    """All designs and analyses as a JSON-ready dict (each entry: computed and report values).

    ``sweep=False`` skips the 343-case parameter sweep of 4.5.4 (the slowest part).
    """
    m = model or ServoModel()
    if not (math.isfinite(rate) and rate > 0):
        raise DesignError(f"rate must be > 0 Hz, got {rate}")
    out: dict[str, Any] = {"model": {"gain": m.gain, "time_constant": m.time_constant,
                                     "delay": m.delay,
                                     "rate": rate, "derivative_cutoff": derivative_cutoff}}
    ana = analysis.analyse_model(m, sweep=sweep)
    out["analysis"] = {
        "pole": ana.pole, "margins": ana.margins.as_dict(),
        "pade1": {"num": list(ana.pade_num), "den": list(ana.pade_den),
                  "margins": ana.pade_margins.as_dict()},
        "sweep": None if ana.sweep is None else {
            "min_phase_margin": ana.sweep.min_phase_margin,
            "min_gain_margin": ana.sweep.min_gain_margin,
            "phase_margin_factors": ana.sweep.phase_margin_factors,
            "gain_margin_factors": ana.sweep.gain_margin_factors, "cases": ana.sweep.n_cases},
        "report": {"model": REPORT["model"], "pade1": REPORT["pade1"], "sweep": REPORT["sweep"]},
    }
    out["p"] = [design.design_p(kp, m).as_dict() for kp in (3.0, 10.0, 15.0)]
    pv = design.design_pv(0.3, 0.2, m, filter_cutoff=derivative_cutoff)
    pv_printed = design.pv_from_gains(REPORT["pv"]["kp"], REPORT["pv"]["kv"], m,
                                      filter_cutoff=derivative_cutoff)
    sens = {}
    for label, d in (("computed", pv), ("printed", pv_printed)):
        s, t = analysis.sensitivity_functions(analysis.pv_open_loop(m, d.kp, d.kv))
        sens[label] = {"S(0.5j)": analysis.gain_at(s, 0.5), "T(50j)": analysis.gain_at(t, 50.0)}
    out["pv"] = {"computed": pv.as_dict(), "printed_gains": pv_printed.as_dict(),
                 "sensitivity": sens,
                 "report": {k: (v if not isinstance(v, tuple) else [_c(z) for z in v])
                            for k, v in REPORT["pv"].items()}
                 | {"sensitivity": REPORT["pv_sensitivity"]}}
    sf: dict[str, Any] = {}
    for obs in ("derivative", "luenberger", "kalman"):
        sf[f"place_{obs}"] = _sf_design("state_feedback_place", obs, m).as_dict()
        lq = _sf_design("state_feedback_lq", obs, m)
        sf[f"lq_{obs}"] = lq.as_dict() | {
            "bandwidth": design.closed_loop_bandwidth(lq.kx, lq.ki, m)}
        sf[f"lq_plain_{obs}"] = _sf_design("state_feedback_lq", obs, m, plain=True).as_dict()
    pl = design.design_state_feedback_place((-17.0, -40.0, -60.0), m)
    sf["place_luenberger"]["bandwidth"] = design.closed_loop_bandwidth(pl.kx, pl.ki, m)
    sf["report"] = {"place_derivative": REPORT["sf_place_derivative"],
                    "place_luenberger": REPORT["sf_place_luenberger"],
                    "place_luenberger_bandwidth": 14.0}
    out["state_feedback"] = sf
    lp = design.design_luenberger_place(model=m)
    llq = design.design_luenberger_lq(model=m)
    kal = design.design_kalman(model=m)
    kd = make_observer("kalman", {}, m, rate)
    ld = make_observer("luenberger", {}, m, rate)
    out["observers"] = {
        "luenberger_place": lp.as_dict() | {"discrete_gain": ld.gain_discrete[:, 0].tolist()},
        "luenberger_lq": llq.as_dict(),
        "kalman": kal.as_dict() | {"discrete_gain": kd.gain_discrete[:, 0].tolist()},
        "report": {"luenberger_place": REPORT["luenberger_place"],
                   "luenberger_lq": REPORT["luenberger_lq"]},
    }
    loops = []
    for kind, obs in COMBINATIONS:
        row: dict[str, Any] = {"controller": kind, "observer": obs}
        for tag, wd in (("no_delay", False), ("with_delay", True)):
            loop = _combo_loop(kind, obs, m, rate, pv, derivative_cutoff, wd)
            mm = analysis.margins(loop)
            s, t = analysis.sensitivity_functions(loop)
            row[tag] = {"margins": mm.as_dict(), "S(0.5j)": analysis.gain_at(s, 0.5),
                        "T(50j)": analysis.gain_at(t, 50.0)}
        loops.append(row)
    out["loops"] = loops
    return out


def format_report(rep: dict[str, Any]) -> str:
    """Human-readable table of :func:`design_report`."""
    L: list[str] = []
    md = rep["model"]
    L.append(f"Model: K = {md['gain']:.4g} rad/(V s), tau = {md['time_constant']:.4g} s, d = "
             f"{md['delay']:.4g} s, "
             f"control rate {md['rate']:g} Hz, "
             f"derivative filter {md['derivative_cutoff']:g} rad/s")
    L.append("")
    L.append(f"{'item':44s} {'computed':44s} report")
    a = rep["analysis"]
    mg = a["margins"]
    L.append(f"{'4.5 pole -1/tau':44s} {a['pole']:<44.4f} -22.77 (nominal tau 0.043: -23.256)")
    L.append(f"{'4.5.2 PM / crossover (no delay)':44s} {mg['phase_margin_deg']:.2f} deg @ "
             f"{mg['w_phase_margin']:.4g} rad/s{'':17s} 86.166 deg @ 1.53 rad/s, GM inf")
    pm = a["pade1"]["margins"]
    num = " ".join(f"{v:.4g}" for v in a["pade1"]["num"])
    den = " ".join(f"{v:.4g}" for v in a["pade1"]["den"])
    L.append(f"{'4.5.2 Pade(1) num / den':44s} [{num}] / [{den}]{'':4s} [-1.53 306] / "
             f"[{report.TIME_CONSTANT} 9.78 200 0]")
    L.append(f"{'4.5.2 Pade(1) PM / GM':44s} {pm['phase_margin_deg']:.2f} deg / "
             f"{pm['gain_margin']:.2f}{'':27s} 85.292 deg / 68.88")
    sw = a["sweep"]
    if sw is not None:
        L.append(f"{'4.5.4 sweep worst PM / GM (343 cases)':44s} {sw['min_phase_margin']:.2f} deg "
                 f"/ {sw['min_gain_margin']:.2f} at (K,tau,d) "
                 f"x{tuple(sw['phase_margin_factors'])}   82.67 deg / 44.08")
    L.append("")
    for p in rep["p"]:
        mm = p["margins"]
        L.append(f"{'5.1 P Kp = %g' % p['kp']:44s} poles "
                 f"{_fmt_poles(complex(*z) for z in p['poles'])}; "
                 f"PM {mm['phase_margin_deg']:.1f} deg")
    pv = rep["pv"]["computed"]
    pvp = rep["pv"]["printed_gains"]
    L.append(f"{'5.2 PV zeta / wn (t_p 0.3 s, PO 0.2 %)':44s} "
             f"{pv['zeta']:.4f} / {pv['wn']:.4g} rad/s")
    L.append(f"{'5.2 PV Kp / Kv':44s} {pv['kp']:.5g} V/rad / {pv['kv']:.4g} V s/rad{'':14s} "
             "15.5 / 0.535")
    L.append(f"{'5.2 PV poles':44s} {_fmt_poles(complex(*z) for z in pv['poles']):44s} "
             "-20.7±10.5j")
    L.append(f"{'5.2 PV PM (eq. 23) computed / printed gains':44s} "
             f"{pv['margins']['phase_margin_deg']:.2f} / {pvp['margins']['phase_margin_deg']:.2f} "
             f"deg{'':26s} 73.2 deg, GM inf")
    s = rep["pv"]["sensitivity"]
    L.append(f"{'5.4.2 PV |S(0.5j)| / |T(50j)|':44s} {100 * s['printed']['S(0.5j)']:.1f} % / "
             f"{100 * s['printed']['T(50j)']:.1f} %{'':29s} ~4 % / ~18 %")
    L.append("")
    sf = rep["state_feedback"]
    for key, label in (("place_derivative", "6.1.1 PP (-13,-15,-17)"),
                       ("place_luenberger", "6.2.1 PP (-17,-40,-60)")):
        d = sf[key]
        rv = sf["report"][key]
        L.append(f"{label + ' Kx / Ki':44s} [{d['kx'][0]:.6g}, {d['kx'][1]:.4f}] / "
                 f"{d['ki']:.7g}{'':9s} [{rv['kx'][0]}, {rv['kx'][1]}] / {rv['ki']}")
    L.append(f"{'6.2.1 PP (-17,-40,-60) closed-loop bandwidth':44s} "
             f"{sf['place_luenberger']['bandwidth']:.2f} rad/s{'':34s} 14 rad/s")
    for obs in ("derivative", "luenberger", "kalman"):
        d = sf[f"lq_{obs}"]
        dp = sf[f"lq_plain_{obs}"]
        L.append(f"{'6 LQ %s Q=I R=%g plain: Kx / Ki' % (obs, dp['r']):44s} [{dp['kx'][0]:.4g}, "
                 f"{dp['kx'][1]:.4g}] / {dp['ki']:.4g}; poles "
                 f"{_fmt_poles(complex(*z) for z in dp['poles'])}")
        head = "   bandwidth %g rad/s (alpha %.3g): Kx / Ki" % (d["bandwidth"], d["alpha"])
        L.append(f"{head:44s} [{d['kx'][0]:.4g}, {d['kx'][1]:.4g}] / {d['ki']:.4g}; "
                 f"poles {_fmt_poles(complex(*z) for z in d['poles'])}")
    L.append("")
    ob = rep["observers"]
    lp = ob["luenberger_place"]
    L.append(f"{'6.2.1 Luenberger (-400,-100) L':44s} [{lp['gain'][0]:.5g}, "
             f"{lp['gain'][1]:.6g}]{'':25s} [477.21, 29127]")
    L.append(f"{'   discrete (mapped poles) M':44s} [{lp['discrete_gain'][0]:.4g}, "
             f"{lp['discrete_gain'][1]:.4g}]")
    ll = ob["luenberger_lq"]
    L.append(f"{'6.2.2 Luenberger LQ (Q=50 I, R=1) L':44s} [{ll['gain'][0]:.4g}, "
             f"{ll['gain'][1]:.4g}] (not the report's){'':6s} [854.9463, 10.7643]")
    kf = ob["kalman"]
    L.append(f"{'6.3 Kalman (Q=50 I, R=0.1) L / poles':44s} [{kf['gain'][0]:.4g}, "
             f"{kf['gain'][1]:.4g}] / {_fmt_poles(complex(*z) for z in kf['poles'])}")
    L.append(f"{'   discrete gain (Qd Van Loan, Rd = R/Ts)':44s} [{kf['discrete_gain'][0]:.4g}, "
             f"{kf['discrete_gain'][1]:.4g}]")
    L.append("")
    L.append("Loops at the plant input (observer in the loop); 'delay' = plant delay + one "
             "sample, Pade(2)")
    L.append(f"  {'controller':22s} {'observer':11s} {'no delay':40s} {'with delay':40s} "
             "|S(0.5j)| |T(50j)|")
    for row in rep["loops"]:
        a0 = row["no_delay"]["margins"]
        a1 = row["with_delay"]["margins"]

        def mm(x: dict) -> str:
            gm = "inf" if x["gain_margin"] is None else f"{x['gain_margin']:.3g}"
            return f"PM {x['phase_margin_deg']:.1f} @ {x['w_phase_margin']:.3g}, GM {gm}"
        wd = row["with_delay"]
        L.append(f"  {row['controller']:22s} {row['observer']:11s} {mm(a0):40s} {mm(a1):40s} "
                 f"{100 * wd['S(0.5j)']:6.2f} % {100 * wd['T(50j)']:6.1f} %")
    L.append("  report: PV S 4 %, T 18 % (5.4.2); "
             "Kalman + LQ: disturbance to ~4 %, noise < 1 % (6.6)")
    return "\n".join(L)


def _json_default(o: Any):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """Replace non-finite floats by None (strict JSON)."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="design", description=__doc__.split("\n\n")[0])
    ap.add_argument("--gain", type=float, default=report.GAIN,
                    help=f"K [rad/(V s)] (default {report.GAIN})")
    ap.add_argument("--time-constant", "--tau", dest="tau", type=float,
                    default=report.TIME_CONSTANT,
                    help=f"tau [s] (default {report.TIME_CONSTANT})")
    ap.add_argument("--delay", type=float, default=report.DELAY,
                    help=f"plant delay d [s] (default {report.DELAY})")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz] (default 1000)")
    ap.add_argument("--derivative-cutoff", type=float, default=50.0,
                    help="derivative filter cutoff [rad/s] (default 50)")
    ap.add_argument("--json", metavar="PATH",
                    help="also write the numbers as JSON to PATH ('-' for stdout)")
    ap.add_argument("--quiet", action="store_true", help="no table")
    ap.add_argument("--no-sweep", action="store_true",
                    help="skip the parameter sweep of 4.5.4 (faster)")
    args = ap.parse_args(argv)
    try:
        model = ServoModel(args.gain, args.tau, args.delay)
        rep = design_report(model, args.rate, args.derivative_cutoff, sweep=not args.no_sweep)
    except (DesignError, ValueError) as exc:
        print(f"design: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(format_report(rep))
    if args.json:
        text = json.dumps(_clean(json.loads(json.dumps(rep, default=_json_default))), indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
