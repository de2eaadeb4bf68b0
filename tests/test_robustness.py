"""Issue 14's acceptance criteria under timing faults and plant mismatch, in lockstep (seeded).

The ``robustness`` executable (pantograph_control.robustness) runs the real nodes in one process on
the lockstep simulator at the shipped default design; here it runs once, as a subprocess, the CI
selection below, and each run is one test asserting the criteria: stable without e-stop (driver
ENABLED, no limit trip), 25 deg step on both joints (A down, B up) |e_ss| <= 0.5 deg and overshoot
<= 10 %, circle RMS <= 1.5x the fault-free value of the same combination. The runs that miss them
at the shipped designs are listed in ``KNOWN_MISSES`` with their figures (strict xfail: each must
still miss, so that a fix shows).

What CI runs (25 steps of ~2.5 s and two circles of ~16 s, each on a fresh stack: 3 min of wall
time measured on the shared 2-core machine at load average 8; not measured on a quiet one):

- the step of every controller + observer (12) under the issue's fault mix at its worst latency:
  commands 3 ticks late, 5 % lost, 10 % one more tick late (seed 14);
- the step of every controller with the Kalman observer (the YAML's) on three mismatch extremes:
  K -20 %, delay 20 ms, Coulomb friction while moving 0.15 V;
- the circle of Kalman + MPC under the fault mix at L = 3 (and, as its reference, fault-free).

The executable covers the rest (``robustness --out table.md``; the README's table): every
combination under no fault, the fault mix at L = 1, 2, 3 (steps and circles) and all eleven
mismatch variants (K +/- 20 %, tau -30 % / +30 % / pose-dependent, delay 3 / 20 ms, Coulomb
0.15 V, static 0.35 V, asymmetry 10 %, the other lab's identification).
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from pantograph_control.robustness import (CONTROLLERS, OBSERVERS, SHORT, Result, Run,
                                           load_results, summary)

FAULT_STEPS = [Run("faults L=3", c, o, "step") for c in CONTROLLERS for o in OBSERVERS]
MISMATCH_STEPS = [Run(m, c, "kalman", "step") for m in ("K -20 %", "delay 20 ms",
                                                        "Coulomb 0.15 V") for c in CONTROLLERS]
CIRCLES = [Run("faults L=3", "mpc", "kalman", "circle")]
CI_RUNS = FAULT_STEPS + MISMATCH_STEPS + CIRCLES

#: Runs known to miss the criteria at the shipped designs, with what was measured (the README's
#: table has every figure): each must still fail (strict), so that a fix shows and the list
#: shrinks.
KNOWN_MISSES = {
    "faults L=3 / PP + kalman / step": "|e_ss| 0.52 deg (overshoot 9.0 %): the report's Kalman "
                                       "filter takes no dead-time prediction "
                                       "(configuration.uses_prediction)",
    "Coulomb 0.15 V / LQ + kalman / step": "|e_ss| 0.83 deg: the report's Kalman filter's "
                                           "estimate runs ahead of a joint held by Coulomb "
                                           "friction",
    "delay 20 ms / MPC + kalman / step": "overshoot 15.7 %: a plant delay twice the model's; "
                                         "mpc.velocity_weight 60 holds it (7.9 %, pure core) at "
                                         "0.23 mm on the circle",
    "Coulomb 0.15 V / PV + kalman / step": "|e_ss| 0.65 deg: PV has no integral action against "
                                           "the Coulomb friction",
}


def marked(runs: list[Run]) -> list:
    return [pytest.param(r, marks=pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[r.key]))
            if r.key in KNOWN_MISSES else r for r in runs]


def run_id(run: Run) -> str:
    name = f"{run.condition}-{SHORT[run.controller]}-{run.observer}-{run.experiment}"
    return name.replace(" ", "").replace("%", "pc")


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, Result]:
    out = tmp_path_factory.mktemp("robustness") / "results.json"
    argv = [sys.executable, "-m", "pantograph_control.robustness", "--json", str(out)]
    for run in CI_RUNS:
        argv += ["--run", run.key]
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0 and out.exists(), (
        f"robustness failed ({done.returncode}):\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}")
    return {r.key: r for r in load_results(out)}


def check(results: dict[str, Result], run: Run) -> None:
    assert run.key in results, f"{run.key} was not run"
    r = results[run.key]
    assert not r.failures(), (
        f"{run.key}: {'; '.join(r.failures())} ({summary(r)}; controller {r.controller_counters}; "
        f"driver {r.driver}; faults {r.faults})")


@pytest.mark.parametrize("run", marked(FAULT_STEPS), ids=run_id)
def test_step_under_the_fault_mix(results, run):
    check(results, run)


@pytest.mark.parametrize("run", marked(MISMATCH_STEPS), ids=run_id)
def test_step_on_a_mismatched_plant(results, run):
    check(results, run)


@pytest.mark.parametrize("run", CIRCLES, ids=run_id)
def test_circle_under_the_fault_mix(results, run):
    reference = results[f"no fault / {SHORT[run.controller]} + {run.observer} / circle"]
    assert reference.stable and reference.rms > 0, (
        f"the fault-free circle failed: {summary(reference)}")
    check(results, run)
