"""``robustness``: every controller + observer under timing faults and plant mismatch.

The real nodes in one process on the lockstep simulator, as the main job runs them
(:class:`~pantograph_control.main_job.MainJob`, deterministic and seeded), at the shipped default
design (``pantograph.yaml``). For every controller (pv, state_feedback_place, state_feedback_lq,
mpc) with every observer (derivative, luenberger, kalman): a 25 deg step on both joints (A down, B
up) and the report's circle (the main job's ``tracking("circle", ...)``, 2 revolutions, RMS
end-effector error over the second), under each condition of :data:`CONDITIONS`:

* no fault (the bench of the report 4.3, pantograph_common.report: K, tau, 10 ms delay, dead zone);
* the issue's fault mix (``timing_faults.*`` of the simulator): commands 1, 2 or 3 ticks late,
  5 % of commands lost and 10 % one extra tick late (seed 14);
* each plant mismatch of the issue (``sim.*``): K +/- 20 %, tau -30 % / +30 %, tau pose-dependent
  (30 % lower at 45 deg instead of the bench's 16.5 %), delay 3 ms / 20 ms, Coulomb friction while
  moving 0.15 V, static friction 0.35 V, gain asymmetry 10 %, and the other lab's identification
  (K 1.74, tau 0.0435 s, delay 3.5 ms, Coulomb 0.13 V; DESIGN section 6).

Criteria: stable without e-stop (the driver still ENABLED at the end, no
limit trip), step |e_ss| <= 0.5 deg and overshoot <= 10 % on both joints, and under timing faults
the circle's RMS error <= 1.5x the fault-free value of the same combination. Output: a markdown
table (``--out``), the raw figures as JSON (``--json``); ``--only`` selects runs by text.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from pantograph_common import report
from pantograph_control.experiments import DEG, Experiment, joint_step, tracking
from pantograph_control.main_job import MainJob, Recorder

CONTROLLERS = ("pv", "state_feedback_place", "state_feedback_lq", "mpc")
OBSERVERS = ("derivative", "luenberger", "kalman")
SHORT = {"pv": "PV", "state_feedback_place": "PP", "state_feedback_lq": "LQ", "mpc": "MPC"}

#: The bench's plant (the simulator's defaults, report 4.3).
K0, TAU0 = report.GAIN, report.TIME_CONSTANT
#: Seed of the random timing faults.
FAULT_SEED = 14
#: The issue's fault mix besides the fixed latency: 5 % lost, 10 % one extra tick late.
FAULT_MIX = {"timing_faults.loss": 0.05, "timing_faults.jitter": 0.10,
             "timing_faults.jitter_ticks": 1,
             "timing_faults.seed": FAULT_SEED}

#: The 25 deg step, joint A down and joint B up from home: an overshoot of 10 % stays inside the
#: safe workspace there (up from home on both joints leaves it at 8 %, lambda_B max, so a loop
#: within the criterion could e-stop).
STEP_DEG = (-25.0, 25.0)
STEP_DURATION = 1.5  # [s] of simulated time
OVERSHOOT_MAX = 10.0  # [%]
E_SS_MAX = 0.5  # [deg]
RMS_RATIO_MAX = 1.5


def _pair(v: float) -> list[float]:
    return [float(v), float(v)]


#: name -> (kind, simulator parameter overrides). kind: "nominal", "faults" or "mismatch".
CONDITIONS: dict[str, tuple[str, dict]] = {
    "no fault": ("nominal", {}),
    **{f"faults L={L}": ("faults", {"timing_faults.latency_ticks": L, **FAULT_MIX})
       for L in (1, 2, 3)},
    "K +20 %": ("mismatch", {"sim.gain": _pair(K0 * 1.2)}),
    "K -20 %": ("mismatch", {"sim.gain": _pair(K0 * 0.8)}),
    "tau -30 %": ("mismatch", {"sim.time_constant": _pair(TAU0 * 0.7)}),
    "tau +30 %": ("mismatch", {"sim.time_constant": _pair(TAU0 * 1.3)}),
    "tau pose -30 %": ("mismatch", {"sim.tau_reduction_at_limit": 0.30}),
    "delay 3 ms": ("mismatch", {"sim.delay": _pair(0.003)}),
    "delay 20 ms": ("mismatch", {"sim.delay": _pair(0.020)}),
    "Coulomb 0.15 V": ("mismatch", {"sim.coulomb_voltage": _pair(0.15)}),
    "static 0.35 V": ("mismatch", {"sim.dead_zone": _pair(0.35)}),
    "asymmetry 10 %": ("mismatch", {"sim.asymmetry": _pair(0.10)}),
    "other lab": ("mismatch", {"sim.gain": _pair(1.74), "sim.time_constant": _pair(0.0435),
                               "sim.delay": _pair(0.0035), "sim.coulomb_voltage": _pair(0.13)}),
}


@dataclass
class Result:
    """One run: a condition, a combination, an experiment ("step" or "circle"), its figures."""

    condition: str
    controller: str
    observer: str
    experiment: str
    overshoot: float = math.nan  # [%], the larger of the two joints
    e_ss: float = math.nan  # [deg], the larger of the two joints
    rms: float = math.nan  # [mm], circle after the first revolution
    max_error: float = math.nan  # [mm], circle
    state: str = ""  # the driver's safety state at the end
    reason: str = ""
    driver: dict = field(default_factory=dict)  # safety-layer counters during the run
    controller_counters: dict = field(default_factory=dict)
    faults: dict = field(default_factory=dict)  # timing_faults counters during the run
    rms_reference: float = math.nan  # [mm] the fault-free circle of the same combination
    wall_s: float = math.nan

    @property
    def key(self) -> str:
        return f"{self.condition} / {SHORT[self.controller]} + {self.observer} / {self.experiment}"

    @property
    def stable(self) -> bool:
        """No e-stop, no limit trip, still enabled."""
        return (self.state == "ENABLED" and self.driver.get("limit_trips", 0) == 0
                and self.driver.get("estops", 0) == 0)

    def failures(self) -> list[str]:
        """Return what misses the criteria (empty: holds)."""
        reason = self.reason.split("workspace: ")[-1].split(" is above")[0].split(" is below")[0]
        out = [] if self.stable else [f"e-stop ({self.state}: {reason})"]
        if self.experiment == "step":
            if not self.e_ss <= E_SS_MAX:
                out.append(f"|e_ss| {self.e_ss:.2f} deg")
            if not self.overshoot <= OVERSHOOT_MAX:
                out.append(f"overshoot {self.overshoot:.1f} %")
        elif self.experiment == "circle":
            if not math.isfinite(self.rms):
                out.append("no circle RMS")
            elif math.isfinite(self.rms_reference) and self.condition != "no fault" \
                    and self.rms > RMS_RATIO_MAX * self.rms_reference:
                out.append(f"RMS {self.rms / self.rms_reference:.2f}x fault-free")
        return out

    @property
    def holds(self) -> bool:
        return not self.failures()


class RobustnessJob(MainJob):
    """The main job's stack with a mismatched plant or timing faults.

    It keeps the counters of each run.
    """

    def __init__(self, sim_overrides: dict, rate: float = 1000.0) -> None:
        super().__init__(pathlib.Path("."), rate=rate, record=False, sim_overrides=sim_overrides)
        self.controller_counters: dict = {}
        self.end_state: tuple[str, str] = ("", "")

    def stop_nodes(self) -> None:
        from pantograph_control.controller_node import ControllerNode

        for node in self.experiment_nodes:
            if isinstance(node, ControllerNode):
                self.controller_counters = dict(node.counters)
                # the MPC's LQ fallback on a solve over its wall-clock budget (load-dependent)
                self.controller_counters["mpc_fallbacks"] = int(
                    getattr(node.controller, "fallbacks", 0))
        self.end_state = (self.sim.safety.state.name, self.sim.safety.reason)
        super().stop_nodes()

    def fault_counters(self) -> dict:
        return self.sim.timing_faults.counters() if self.sim.timing_faults is not None else {}


def step_experiment(controller: str, observer: str) -> tuple[Experiment, np.ndarray]:
    """Return the 25 deg step on both joints from home.

    The reference is sent again on every tick until the fresh controller has it (a reference
    published before its subscription matched is lost).
    """
    _, target = joint_step(STEP_DEG)

    def drive(job: MainJob, t0: float, now: float | None = None, first: bool = False) -> None:
        if first or not job.controller_has_reference():
            job.publish_joint_reference(target)

    return Experiment(f"step with {observer} + {controller}", "robustness", STEP_DURATION,
                      controller=controller, observer=observer, drive=drive), target


def _diff(after: dict, before: dict) -> dict:
    return {k: after[k] - before.get(k, 0) for k in after if isinstance(after[k], (int, float))
            and after[k] - before.get(k, 0)}


def run_one(job: RobustnessJob, condition: str, controller: str, observer: str,
            experiment: str) -> Result:
    """One experiment on the job's stack; the figures and counters as a Result."""
    from pantograph_control.metrics import step_metrics

    result = Result(condition, controller, observer, experiment)
    wall = time.monotonic()
    safety_before, faults_before = job.sim.safety.counters, job.fault_counters()
    missed_before = job.sim.missed_ticks
    job.controller_counters = {}
    if experiment == "step":
        exp, target = step_experiment(controller, observer)
        job.run(exp)
        t0 = job._t0
        data = Recorder.window(job.segment.joint, t0, job._t1)
        os_, ess = [], []
        for j in (0, 1):
            try:
                m = step_metrics(data[:, 0], data[:, 1 + j], float(target[j]), t_step=t0,
                                 final_window=0.2)
                os_.append(m.overshoot)
                ess.append(abs(m.steady_state_error) / DEG)
            except ValueError:
                os_.append(math.nan)
                ess.append(math.nan)
        result.overshoot, result.e_ss = max(os_), max(ess)
    else:
        exp = tracking("circle", controller=controller, observer=observer)
        rows = job.run(exp)
        for row in rows:
            if row.metric.startswith("RMS"):
                result.rms = row.ours
            elif row.metric == "max error":
                result.max_error = row.ours
    result.state, result.reason = job.end_state
    result.driver = _diff(job.sim.safety.counters, safety_before)
    if job.sim.missed_ticks > missed_before:  # ticks advanced without their command: not lockstep
        result.driver["missed_ticks"] = job.sim.missed_ticks - missed_before
    result.controller_counters = {k: v for k, v in job.controller_counters.items() if v}
    result.faults = _diff(job.fault_counters(), faults_before)
    result.wall_s = time.monotonic() - wall
    # the recorder's copies are not needed after the run: keep memory flat over many runs
    for rows in (job.data.joint, job.data.state, job.data.ee, job.data.ref_ee):
        rows.clear()
    return result


@dataclass(frozen=True)
class Run:
    condition: str
    controller: str
    observer: str
    experiment: str

    @property
    def key(self) -> str:
        return f"{self.condition} / {SHORT[self.controller]} + {self.observer} / {self.experiment}"


def all_runs(circles: str = "faults") -> list[Run]:
    """Return every step run, and the circle runs ``circles`` asks for.

    Circles under no fault and the fault mix (``circles="faults"``), under every condition
    (``"all"``) or none (``"none"``).
    """
    runs = []
    for condition, (kind, _) in CONDITIONS.items():
        for c in CONTROLLERS:
            for o in OBSERVERS:
                runs.append(Run(condition, c, o, "step"))
                if circles == "all" or (circles == "faults" and kind in ("nominal", "faults")):
                    runs.append(Run(condition, c, o, "circle"))
    return runs


def select(runs: list[Run], only: list[str] | None) -> list[Run]:
    """Return the runs whose key contains every text of ``only`` (case-insensitive).

    Fault-free circles of the selected combinations are added where a faulted circle needs them.
    """
    if not only:
        return runs
    keep = [r for r in runs if all(t.lower() in r.key.lower() for t in only)]
    needed = {Run("no fault", r.controller, r.observer, "circle") for r in keep
              if r.experiment == "circle" and r.condition != "no fault"}
    return [r for r in runs if r in keep or r in needed]


def run_all(runs: list[Run], rate: float = 1000.0, log=print) -> list[Result]:
    """Run ``runs``, each on a stack of its own.

    A fresh MainJob per run: its simulator parameters are read-only, and a run then does not
    depend on the ones before it. The fault-free circle RMS is filled in as each circle's
    reference.
    """
    results: list[Result] = []
    for run in runs:
        job = RobustnessJob(CONDITIONS[run.condition][1], rate=rate)
        try:
            result = run_one(job, run.condition, run.controller, run.observer, run.experiment)
        finally:
            job.close()
        results.append(result)
        log(f"{result.key}: {summary(result)} ({result.wall_s:.1f} s)")
    reference = {(r.controller, r.observer): r.rms for r in results
                 if r.condition == "no fault" and r.experiment == "circle"}
    for r in results:
        if r.experiment == "circle":
            r.rms_reference = reference.get((r.controller, r.observer), math.nan)
    return results


def summary(r: Result) -> str:
    if r.experiment == "step":
        text = f"overshoot {r.overshoot:.2f} %, |e_ss| {r.e_ss:.3f} deg"
    else:
        text = f"RMS {r.rms:.3f} mm, max {r.max_error:.2f} mm"
    text += f", {r.state}"
    extra = {k: r.controller_counters[k] for k in ("restarts_from_0V", "saturated_ticks",
                                                   "mpc_fallbacks")
             if k in r.controller_counters}
    if extra:
        text += ", " + ", ".join(f"{k} {v}" for k, v in extra.items())
    return text


# ---------------------------------------------------------------------------------- the table
def _cell(r: Result | None) -> str:
    if r is None:
        return ""
    if r.experiment == "step":
        text = f"{r.overshoot:.1f} / {r.e_ss:.2f}"
    else:
        text = f"{r.rms:.2f}" + (f" ({r.rms / r.rms_reference:.2f}x)"
                                 if r.condition != "no fault" and math.isfinite(r.rms_reference)
                                 and r.rms_reference > 0 else "")
    if r.driver.get("missed_ticks"):
        text += f" ({r.driver['missed_ticks']} missed ticks)"
    if not r.stable:
        text += " **E-STOP**"
    elif not r.holds:
        text += " **FAIL**"
    return text


def markdown(results: list[Result]) -> str:
    """Return the markdown tables of ``results``.

    Steps (overshoot % / |e_ss| deg) and circles (RMS mm, ratio to fault-free) per combination and
    condition, what fails, and the counters of the failing runs.
    """
    by = {(r.condition, r.controller, r.observer, r.experiment): r for r in results}
    conditions = [c for c in CONDITIONS if any(r.condition == c for r in results)]
    combos = [(c, o) for c in CONTROLLERS for o in OBSERVERS
               if any(r.controller == c and r.observer == o for r in results)]
    out = []
    for experiment, title in (("step", "25 deg step on both joints: overshoot [%] / |e_ss| [deg] "
                               f"(the worse joint; criteria <= {OVERSHOOT_MAX:g} % and <= "
                               f"{E_SS_MAX:g} deg)"),
                              ("circle", "circle: RMS end-effector error after the first "
                               "revolution [mm] (ratio to fault-free; criterion <= "
                               f"{RMS_RATIO_MAX:g}x)")):
        cols = [c for c in conditions if any((c, *k, experiment) in by for k in combos)]
        if not cols:
            continue
        out += [f"**{title}**", "", "| combination | " + " | ".join(cols) + " |",
                "|---" * (len(cols) + 1) + "|"]
        for c, o in combos:
            cells = [_cell(by.get((cond, c, o, experiment))) for cond in cols]
            if any(cells):
                out.append(f"| {SHORT[c]} + {o} | " + " | ".join(cells) + " |")
        held = sum(1 for r in results if r.experiment == experiment and r.holds)
        total = sum(1 for r in results if r.experiment == experiment)
        out += ["", f"{held} of {total} runs hold the criteria.", ""]
    failing = [r for r in results if not r.holds]
    if failing:
        out += ["**What fails, and the counters** (driver: safety-layer counters during the run; "
                "controller: its /diagnostics counters; after an e-stop the controller counts a "
                "restart from 0 V on every tick, and the driver refuses every command as not "
                "enabled)", "",
                "| run | fails | controller | driver |", "|---|---|---|---|"]
        for r in failing:
            ctrl = ", ".join(f"{k} {v}" for k, v in r.controller_counters.items()
                             if k in ("restarts_from_0V", "saturated_ticks", "mpc_fallbacks",
                                      "restarts", "dropped_references"))
            drv = ", ".join(f"{k} {v}" for k, v in r.driver.items()
                            if k not in ("ticks", "accepted") and not k.startswith("slew"))
            fails = "; ".join(r.failures()).replace("|", "\\|")
            out.append(f"| {r.key} | {fails} | {ctrl} | {drv} |")
        out.append("")
    return "\n".join(out)


def load_results(path: pathlib.Path) -> list[Result]:
    """Results from a ``--json`` file."""
    names = set(Result.__dataclass_fields__)
    return [Result(**{k: v for k, v in row.items() if k in names})
            for row in json.loads(path.read_text())]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robustness", description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append",
                        help="run only runs whose 'condition / controller + observer / "
                             "experiment' contains this text (repeatable: all must match), e.g. "
                             "--only 'faults L=3' --only step")
    parser.add_argument("--run", action="append", metavar="KEY",
                        help="run exactly this run (repeatable), e.g. 'faults L=3 / MPC + kalman "
                             "/ step' (see --list)")
    parser.add_argument("--circles", choices=("faults", "all", "none"), default="faults",
                        help="circles under no fault and the fault mix (default), every "
                             "condition, or none")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    parser.add_argument("--out", type=pathlib.Path, help="write the markdown table here")
    parser.add_argument("--json", type=pathlib.Path, help="write every result here")
    parser.add_argument("--list", action="store_true", help="list the runs and exit")
    parser.add_argument("--from-json", type=pathlib.Path,
                        help="only print (and --out) the table of a --json file")
    args = parser.parse_args(argv)
    if args.from_json:
        table = markdown(load_results(args.from_json))
        print(table)
        if args.out:
            args.out.write_text(table + "\n")
        return 0
    runs = select(all_runs(args.circles), args.only)
    if args.run:
        known = {r.key: r for r in all_runs("all")}
        unknown = [k for k in args.run if k not in known]
        if unknown:
            print(f"unknown run(s) {unknown}; see --list --circles all", file=sys.stderr)
            return 2
        wanted = {known[k] for k in args.run}
        wanted |= {Run("no fault", r.controller, r.observer, "circle") for r in wanted
                   if r.experiment == "circle" and r.condition != "no fault"}
        runs = [r for r in all_runs("all") if r in wanted]  # grouped by condition, in table order
    if args.list:
        print("\n".join(r.key for r in runs))
        return 0
    if not runs:
        print("no run matches --only", file=sys.stderr)
        return 2
    started = time.monotonic()
    results = run_all(runs, rate=args.rate, log=lambda line: print(line, flush=True))
    table = markdown(results)
    print()
    print(table)
    print(f"{len(results)} runs in {time.monotonic() - started:.0f} s wall")
    if args.out:
        args.out.write_text(table + "\n")
    if args.json:
        args.json.write_text(json.dumps([{**asdict(r), "holds": r.holds,
                                          "failures": r.failures()} for r in results],
                                        indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
