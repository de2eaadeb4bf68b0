"""Real-time scheduling of the loop's node processes.

The module pantograph_common/realtime_scheduling.py: SCHED_FIFO for every thread once the node
is built, all or nothing, refused with the remedy, never on simulated time. The pytest process
itself never changes its scheduling: what sets a priority runs in a child process.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

from pantograph_common import realtime_scheduling as rs
from ros_testing import Process, executable, wait_for, write_node_parameters
from test_faults_common import PARAMS_FILE

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"),
                                reason="SCHED_FIFO is Linux's")


def run_child(code: str) -> str:
    """``code`` in a fresh interpreter with this environment; its stdout."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def fifo_permitted() -> bool:
    """Return whether a process of this user may take SCHED_FIFO (root, CAP_SYS_NICE, rtprio)."""
    return run_child("""
        from pantograph_common.realtime_scheduling import set_fifo_priority
        print(set_fifo_priority(1).applied)""").strip() == "True"


def policies(pid: int) -> dict[int, int]:
    """Scheduling policy of each thread of process ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = os.sched_getscheduler(int(tid))
        except ProcessLookupError:
            continue
    return out


# ------------------------------------------------------------------------------------ pure
@pytest.mark.parametrize("bad", [-1, 100, 1.5, "50", True, None])
def test_a_priority_outside_0_to_99_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="thread_priority must be an integer in \\[0, 99\\]"):
        rs.set_fifo_priority(bad)


def test_priority_0_keeps_the_normal_scheduler_and_touches_no_thread(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: calls.append(a))
    result = rs.set_fifo_priority(0)
    assert not result.applied and calls == [] and result.text == "normal (thread_priority 0)"


def test_a_refusal_on_one_thread_puts_the_others_back_and_names_the_remedy(monkeypatch):
    calls = []

    def fake(tid, policy, param):
        calls.append((tid, policy, param.sched_priority))
        if tid == 3 and policy == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", fake)
    result = rs.set_fifo_priority(50, threads=[1, 2, 3, 4])
    assert not result.applied
    assert "Operation not permitted" in result.reason and "thread_priority 0" in result.reason
    assert result.text.startswith("normal: SCHED_FIFO 50 refused")
    assert calls == [(1, os.SCHED_FIFO, 50), (2, os.SCHED_FIFO, 50), (3, os.SCHED_FIFO, 50),
                     (1, os.SCHED_OTHER, 0), (2, os.SCHED_OTHER, 0)]  # 4 never touched


def test_a_thread_that_ended_meanwhile_is_skipped(monkeypatch):
    def fake(tid, policy, param):
        if tid == 2:
            raise ProcessLookupError(3, "No such process")

    monkeypatch.setattr(os, "sched_setscheduler", fake)
    result = rs.set_fifo_priority(20, threads=[1, 2, 3])
    assert result.applied and result.threads == 2 and result.text == "SCHED_FIFO 20 (2 threads)"


def test_every_thread_of_a_process_gets_fifo_and_back():
    """In a child with a second thread.

    Every thread FIFO at the priority (where permitted; else every thread still normal and the
    refusal said), then normal again.
    """
    out = run_child("""
        import os, threading
        from pantograph_common.realtime_scheduling import (process_threads, set_fifo_priority,
                                                               set_normal)
        stop = threading.Event()
        threading.Thread(target=stop.wait, daemon=True).start()
        tids = process_threads()
        result = set_fifo_priority(7)
        during = sorted({(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
                         for t in tids})
        set_normal()
        after = sorted({os.sched_getscheduler(t) for t in tids})
        print(len(tids), result.applied, result.threads, during, after, result.reason)""")
    n, applied, threads, rest = out.split(" ", 3)
    assert int(n) >= 2
    if applied == "True":
        assert int(threads) == int(n)
        assert rest.startswith(f"[({os.SCHED_FIFO}, 7)] [{os.SCHED_OTHER}]"), out
    else:
        assert rest.startswith(
            f"[({os.SCHED_OTHER}, 0)] [{os.SCHED_OTHER}]") and "thread_priority 0" in rest, out


def test_the_realtime_budget_is_read_from_the_kernel_settings(tmp_path):
    (tmp_path / "sched_rt_period_us").write_text("1000000\n")
    (tmp_path / "sched_rt_runtime_us").write_text("950000\n")
    assert rs.realtime_budget(str(tmp_path)) == pytest.approx(0.95)
    (tmp_path / "sched_rt_runtime_us").write_text("-1\n")  # unlimited: no budget to keep to
    assert rs.realtime_budget(str(tmp_path)) is None
    assert rs.realtime_budget(str(tmp_path / "absent")) is None


def test_the_budget_watch_reports_the_first_second_beyond_the_margin():
    watch = rs.BudgetWatch(0.95)  # the limit: 0.8 x 0.95 = 0.76 CPUs
    assert watch.due(0.0) and watch.update(10.0, 0.0) is None  # the first window starts
    assert not watch.due(0.5)
    assert watch.update(10.9, 0.5) is None  # 0.9 CPUs, but the window has not run out
    assert watch.update(10.7, 1.0) is None  # 0.70 CPUs over the second: inside
    assert watch.due(2.0)
    assert watch.update(11.5, 2.0) == pytest.approx(0.8)  # 0.80 CPUs: beyond the margin
    assert watch.update(11.6, 3.0) is None  # a quiet second again


def test_giving_up_goes_back_to_the_normal_scheduler_and_says_why(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda tid, policy, param: calls.append(policy))
    fifo = rs.Scheduling(50, True, threads=3)
    given_up = fifo.give_up(0.97, 0.95)
    assert calls and set(calls) == {os.SCHED_OTHER}
    assert not given_up.applied
    assert given_up.text.startswith(
        "normal: SCHED_FIFO 50 given up (the process took 0.97 of a CPU over 1 s")
    assert "95% of each CPU" in given_up.text and "bringup --processes" in given_up.text


def test_a_fifo_process_that_takes_a_whole_cpu_goes_back_to_normal():
    """The kernel stops real-time threads that used their budget for the rest of the second.

    The budget is 95 % of each second: a process busy on one CPU at SCHED_FIFO gives it up within
    about a second (where SCHED_FIFO is permitted and the kernel has a budget; else it never had
    it).
    """
    out = run_child("""
        import os, time
        from pantograph_common.node_support import ProcessScheduling
        from pantograph_common.realtime_scheduling import realtime_budget, set_fifo_priority
        scheduling = ProcessScheduling(set_fifo_priority(1), [])
        before = os.sched_getscheduler(0)
        end = time.monotonic() + 3.0
        while time.monotonic() < end and scheduling.applied:
            sum(range(1000))
            scheduling.poll()
        print(before, os.sched_getscheduler(0), realtime_budget() is not None,
              time.monotonic() < end)
        print(scheduling.text)""")
    first, text = out.strip().split("\n")
    before, after, budgeted, early = first.split()
    if before != str(os.SCHED_FIFO) or budgeted != "True":
        assert after == before and "given up" not in text, out
        return
    assert after == str(os.SCHED_OTHER) and early == "True", out
    assert text.startswith("normal: SCHED_FIFO 1 given up (the process took"), text


# ------------------------------------------------------------------------------------ nodes
def start_simulator(tmp_path, name: str, **values) -> Process:
    """Start the simulator alone at 100 Hz, not enabled, with ``values`` over the stack's YAML."""
    overrides = write_node_parameters(tmp_path / f"{name}.yaml", "simulator",
                                      {"rate": 100.0, "auto_enable": False, **values})
    argv = [str(executable("pantograph_sim", "simulator")), "--ros-args", "--params-file",
            str(PARAMS_FILE),
            "--params-file", str(overrides)]
    return Process(argv, tmp_path / f"{name}.log")


def test_the_realtime_simulator_runs_fifo_on_every_thread_and_lockstep_stays_normal(tmp_path):
    permitted = fifo_permitted()
    realtime = start_simulator(tmp_path, "realtime", mode="realtime", thread_priority=11)
    lockstep = start_simulator(tmp_path, "lockstep", mode="lockstep")
    try:
        wait_for(lambda: "real-time scheduling:" in realtime.output(), 60,
                 "the real-time simulator's scheduling line")
        wait_for(lambda: "servo driver up" in lockstep.output(), 60, "the lockstep simulator up")
        assert "mode lockstep" in lockstep.output()
        time.sleep(1.0)  # the lockstep node spins by now (its scheduling would have been set)
        line = next(ln for ln in realtime.output().splitlines() if "real-time scheduling:" in ln)
        rt = policies(realtime.popen.pid)
        if permitted:
            assert "[INFO]" in line and "SCHED_FIFO 11 (" in line, line
            assert set(rt.values()) == {os.SCHED_FIFO}, rt  # a thread made later inherits it
            assert {os.sched_getparam(t).sched_priority for t in rt} == {11}
        else:
            assert "[WARN]" in line and "refused" in line and "thread_priority 0" in line, line
            assert set(rt.values()) == {os.SCHED_OTHER}, rt
        assert set(policies(lockstep.popen.pid).values()) == {os.SCHED_OTHER}
        assert "real-time scheduling" not in lockstep.output()
    finally:
        for proc in (realtime, lockstep):
            proc.interrupt()


def test_a_node_with_thread_priority_0_stays_normal(tmp_path):
    proc = start_simulator(tmp_path, "zero", mode="realtime", thread_priority=0)
    try:
        wait_for(lambda: "servo driver up" in proc.output(), 60, "the simulator up")
        time.sleep(1.0)
        assert set(policies(proc.popen.pid).values()) == {os.SCHED_OTHER}
        assert "real-time scheduling" not in proc.output()
    finally:
        proc.interrupt()


def test_thread_priority_outside_the_schema_is_refused_at_start(tmp_path):
    proc = start_simulator(tmp_path, "bad", mode="realtime", thread_priority=120)
    assert proc.popen.wait(timeout=60) != 0
    proc.interrupt()
    assert "thread_priority" in proc.output(), proc.output()[-2000:]
