"""Real-time scheduling of a node process: SCHED_FIFO for every one of its threads.

The nodes of the control loop (driver or simulator, observer, controller, open-loop) take the
parameter ``thread_priority`` (1-99, default 50 as ros2_control's controller_manager; 0 keeps the
normal scheduler). Once the nodes are built (their imports and designs run at normal priority),
every thread of the process gets SCHED_FIFO at that priority: the executor's and the DDS
middleware's receive threads, which deliver the loop's messages. A burst of other work on the
machine (another node starting, a command-line tool, a planning job, a test harness) then waits
for the loop's callbacks instead of delaying its ticks (RELIABILITY.md, item 27).

Linux keeps 5 % of each CPU for normal processes (``kernel.sched_rt_runtime_us``), so a loop
that runs away cannot lock the machine. Where real-time scheduling is refused (not root and no
``rtprio`` limit, a container without CAP_SYS_NICE, a cpu cgroup without real-time runtime --
``slow_cpu``'s), the process keeps the normal scheduler, and the node says so (a WARN with the
remedy). On a PREEMPT_RT kernel the same priority bounds the latency; on a generic kernel it
orders the loop before normal processes, which is what a shared machine needs.

No ROS import: the node side is :func:`pantograph_kinematics.node_support.apply_thread_priority`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Iterable

#: SCHED_FIFO priorities Linux accepts.
MIN_PRIORITY, MAX_PRIORITY = 1, 99
#: What to do where SCHED_FIFO is refused.
REMEDY = ("allow real-time scheduling (root or CAP_SYS_NICE; an 'rtprio' limit in "
          "/etc/security/limits.conf for a user; cpu.rt_runtime_us in a cpu cgroup) or set thread_priority 0")


@dataclass(frozen=True)
class Scheduling:
    """What a process got: ``priority`` asked for, ``applied`` on ``threads`` threads, or why not."""

    priority: int
    applied: bool
    threads: int = 0
    reason: str = ""

    @property
    def text(self) -> str:
        """One line for a log and /diagnostics."""
        if self.priority == 0:
            return "normal (thread_priority 0)"
        if self.applied:
            return f"SCHED_FIFO {self.priority} ({self.threads} threads)"
        return f"normal: SCHED_FIFO {self.priority} refused ({self.reason})"


def check_priority(priority: int) -> int:
    """``priority`` as an int in [0, 99] (0: the normal scheduler), or ValueError naming it."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"thread_priority must be an integer in [0, {MAX_PRIORITY}] (0 = the normal "
                         f"scheduler), got {priority!r}")
    return priority


def process_threads() -> list[int]:
    """Thread ids of this process (Linux ``/proc/self/task``); just this one elsewhere."""
    try:
        return sorted(int(tid) for tid in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def set_fifo_priority(priority: int, threads: Iterable[int] | None = None) -> Scheduling:
    """SCHED_FIFO at ``priority`` for ``threads`` (default: every thread of this process).

    All or nothing: if any thread is refused, those already set go back to the normal scheduler,
    so the process never runs half real-time. A thread that ended meanwhile is skipped."""
    priority = check_priority(priority)
    if priority == 0:
        return Scheduling(0, False)
    if not hasattr(os, "sched_setscheduler"):
        return Scheduling(priority, False, reason="no SCHED_FIFO on this platform")
    done: list[int] = []
    for tid in process_threads() if threads is None else threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue
        except OSError as exc:
            set_normal(done)
            return Scheduling(priority, False, reason=f"{exc.strerror or exc}; {REMEDY}")
        done.append(tid)
    return Scheduling(priority, True, threads=len(done))


def set_normal(threads: Iterable[int] | None = None) -> None:
    """The normal scheduler (SCHED_OTHER) again for ``threads`` (default: every thread)."""
    if not hasattr(os, "sched_setscheduler"):
        return
    for tid in process_threads() if threads is None else threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            continue
