"""Real-time scheduling of the loop's node processes (pantograph_kinematics/realtime_scheduling.py):
SCHED_FIFO for every thread once the node is built, all or nothing, refused with the remedy, never
on simulated time. The pytest process itself never changes its scheduling: what sets a priority
runs in a child process."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

from pantograph_kinematics import realtime_scheduling as rs
from ros_testing import Process, executable, wait_for, write_node_parameters
from test_faults_common import PARAMS_FILE

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="SCHED_FIFO is Linux's")


def run_child(code: str) -> str:
    """``code`` in a fresh interpreter with this environment; its stdout."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def fifo_permitted() -> bool:
    """Whether this machine lets a process of this user take SCHED_FIFO (root, CAP_SYS_NICE, rtprio)."""
    return run_child("""
        from pantograph_kinematics.realtime_scheduling import set_fifo_priority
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
    """In a child with a second thread: every thread FIFO at the priority (where permitted; else
    every thread still normal and the refusal said), then normal again."""
    out = run_child("""
        import os, threading
        from pantograph_kinematics.realtime_scheduling import process_threads, set_fifo_priority, set_normal
        stop = threading.Event()
        threading.Thread(target=stop.wait, daemon=True).start()
        tids = process_threads()
        result = set_fifo_priority(7)
        during = sorted({(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in tids})
        set_normal()
        after = sorted({os.sched_getscheduler(t) for t in tids})
        print(len(tids), result.applied, result.threads, during, after, result.reason)""")
    n, applied, threads, rest = out.split(" ", 3)
    assert int(n) >= 2
    if applied == "True":
        assert int(threads) == int(n)
        assert rest.startswith(f"[({os.SCHED_FIFO}, 7)] [{os.SCHED_OTHER}]"), out
    else:
        assert rest.startswith(f"[({os.SCHED_OTHER}, 0)] [{os.SCHED_OTHER}]") and "thread_priority 0" in rest, out


# ------------------------------------------------------------------------------------ nodes
def start_simulator(tmp_path, name: str, **values) -> Process:
    """The simulator alone at 100 Hz, not enabled, with ``values`` over the stack's YAML."""
    overrides = write_node_parameters(tmp_path / f"{name}.yaml", "simulator",
                                      {"rate": 100.0, "auto_enable": False, **values})
    argv = [str(executable("pantograph_sim", "simulator")), "--ros-args", "--params-file", str(PARAMS_FILE),
            "--params-file", str(overrides)]
    return Process(argv, tmp_path / f"{name}.log")


def test_the_realtime_simulator_runs_fifo_on_every_thread_and_lockstep_stays_normal(tmp_path):
    permitted = fifo_permitted()
    realtime = start_simulator(tmp_path, "realtime", mode="realtime", thread_priority=11)
    lockstep = start_simulator(tmp_path, "lockstep", mode="lockstep")
    try:
        wait_for(lambda: "real-time scheduling:" in realtime.output(), 60, "the real-time simulator's scheduling line")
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
