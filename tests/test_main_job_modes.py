"""The main job's modes (issue 14 item 1).

Lockstep, realtime (one process) and processes, and the one table over several modes with the
ratios to lockstep.

The run is short (the PV step only) and judged on what it must hold whatever the machine's load:
every mode writes its table, each experiment is measured on its own stamp window (simulated time
in lockstep, ROS time in the real-time modes), and the combined results hold every mode. Control
quality in real time is not asserted (that is a benchmark: BENCHMARKS.md).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest


def test_combined_table_has_a_column_per_mode_ratios_to_lockstep_and_core_rows_once():
    from pantograph_control.results_table import combined_table

    def row(experiment, metric, ours, passed=None, core=False):
        return {"experiment": experiment, "section": "5.3", "metric": metric, "report": "r",
                "ours": ours,
                "unit": "s", "passed": passed, "mode_independent": core}

    results = {
        "lockstep": {"rows": [row("step", "settling", 0.5, True), row("step", "overshoot", 0.0),
                              row("noise", "measured", 2.0, True, core=True)]},
        "realtime": {"rows": [row("step", "settling", 0.6, True), row("step", "overshoot", 3.0)]},
        "processes": {"rows": [row("step", "settling", 1.0, False), row("step", "overshoot",
                                                                        math.nan)]},
    }
    lines = combined_table(results).splitlines()
    header = lines[0].split()
    assert header[5:10] == ["lockstep", "realtime", "realtime/lockstep", "processes",
                            "processes/lockstep"]
    settling = lines[2].split()
    assert settling[5:10] == ["0.5", "0.6", "1.20", "1", "2.00"]
    assert settling[-3:] == ["ok", "ok", "FAIL"]
    overshoot = lines[3].split()
    assert overshoot[5:10] == ["0", "3", "-", "n/a", "-"]  # no ratio to a zero or to n/a
    noise = lines[4].split()
    assert noise[5:] == ["2", "ok"]  # mode independent: once, no ratio


def test_processes_start_only_on_a_command_of_the_new_processes_not_on_the_old_ones_queued():
    """The previous controller's last commands, taken late, do not make the new processes ready.

    The previous experiment's controller's last commands, taken late (queued in the job's process
    while it stopped that controller), are stamped after the newest joint_states the job had taken
    but before the new processes' launch: they do not make the new processes ready.
    """
    from pantograph_control.node_processes import FirstAnswer

    ms = 1_000_000
    newest_joint_taken = 1000 * ms  # the job's "now" when the old rule took its start
    old_answers = [1002 * ms, 1100 * ms, 1500 * ms]  # the old controller's, up to its exit
    launched = 1700 * ms  # after the old processes exited
    watch = FirstAnswer()
    watch.launch(launched)
    for stamp in old_answers:
        assert stamp > newest_joint_taken  # what fooled "a stamp after the job's now"
        watch.command(stamp)
        assert not watch.ready
    watch.command(launched + 2 * ms)  # the new controller answers a tick after its launch
    assert watch.ready


def test_processes_start_not_on_a_publisher_seen_but_on_its_first_command():
    """A node's cmd_voltage publisher is on the graph before the node answers any joint_states.

    The new processes are ready at their first command stamped at or after the launch, and an
    answer to the previous launch does not carry over to the next.
    """
    from pantograph_control.node_processes import FirstAnswer

    watch = FirstAnswer()
    assert not watch.ready  # nothing launched
    watch.command(5)
    assert not watch.ready
    watch.launch(10)
    assert not watch.ready  # launched, publisher or not: no command yet
    watch.command(9)
    assert not watch.ready
    watch.command(10)
    assert watch.ready  # a command answering the tick stamped at the launch instant
    watch.command(3)  # an older stamp taken late changes nothing
    assert watch.ready
    watch.launch(20)  # the next experiment
    assert not watch.ready
    watch.command(25)
    assert watch.ready


@pytest.mark.parametrize("modes", ["lockstep,realtime,processes"])
def test_every_mode_runs_the_experiment_on_its_own_stamp_window(tmp_path, modes):
    out = tmp_path / "results"
    env = dict(os.environ, MPLBACKEND="Agg")
    domain = int(os.environ.get("PANTOGRAPH_TEST_DOMAIN_ID", os.environ.get("ROS_DOMAIN_ID",
                                                                            "63")))
    ids = ",".join(str((domain + 100 * k) % 232) for k in range(3))
    proc = subprocess.run([sys.executable, "-m", "pantograph_control.main_job", "--modes", modes,
                           "--domain-ids", ids,
                           "--only", "PV step", "--no-bag", "--out", str(out)], env=env,
                          capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    combined = json.loads((out / "results.json").read_text())
    assert list(combined["modes"]) == ["lockstep", "realtime", "processes"]
    metrics = None
    for mode, result in combined["modes"].items():
        assert (out / mode / "results.json").is_file() and result["mode"] == mode
        assert [w["experiment"] for w in result["windows"]] == ["PV step 25 deg"]
        window = result["windows"][0]
        assert window["t1"] - window["t0"] >= 1.5  # the experiment's duration, on the stamps
        if mode == "lockstep":
            assert window["t0"] < 100.0  # simulated time from 0
        else:
            assert window["t0"] > 1e9  # ROS time (the joint_states stamps)
        these = [(r["experiment"], r["metric"]) for r in result["rows"]]
        assert metrics is None or these == metrics
        metrics = these
    assert ("PV step 25 deg", "|e_ss|, joint A") in metrics
    assert "realtime/lockstep" in proc.stdout and "processes/lockstep" in proc.stdout
