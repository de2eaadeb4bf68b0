"""Real-time scheduling of a node process: SCHED_FIFO for every one of its threads.

The nodes of the control loop (driver or simulator, observer, controller, open-loop) take the
parameter ``thread_priority`` (1-99, default 50 as ros2_control's controller_manager; 0 keeps the
normal scheduler). Once the nodes are built (their imports and designs run at normal priority),
every thread of the process gets SCHED_FIFO at that priority: the executor's and the DDS
middleware's receive threads, which deliver the loop's messages. A burst of other work on the
machine (another node starting, a command-line tool, a planning job, a test harness) then waits
for the loop's callbacks instead of delaying its ticks (RELIABILITY.md, item 27).

Linux keeps 5 % of each CPU for normal processes (``kernel.sched_rt_runtime_us`` of
``kernel.sched_rt_period_us``), so a loop that runs away cannot lock the machine: once the
real-time threads of a CPU have used their budget, the kernel stops them for the rest of the
second (50 ms by default). A process that needs that much CPU -- the whole stack in one process at
500 Hz on a slow machine, with its recorder -- would stall its loop for 50 ms every second, so
:class:`BudgetWatch` measures the process's CPU share over each second and the process goes back
to the normal scheduler, with a WARN, when it comes within ``BUDGET_MARGIN`` of the budget
(RELIABILITY.md, item 29). Where real-time scheduling is refused (not root and no
``rtprio`` limit, a container without CAP_SYS_NICE, a cpu cgroup without real-time runtime --
``slow_cpu``'s), the process keeps the normal scheduler, and the node says so (a WARN with the
remedy). On a PREEMPT_RT kernel the same priority bounds the latency; on a generic kernel it
orders the loop before normal processes, which is what a shared machine needs.

No ROS import: the node side is :func:`pantograph_common.node_support.apply_thread_priority`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Iterable

#: SCHED_FIFO priorities Linux accepts.
MIN_PRIORITY, MAX_PRIORITY = 1, 99
#: What to do where SCHED_FIFO is refused.
REMEDY = ("allow real-time scheduling (root or CAP_SYS_NICE; an 'rtprio' limit in "
          "/etc/security/limits.conf for a user; cpu.rt_runtime_us in a cpu cgroup) or set "
          "thread_priority 0")


#: The share of the kernel's real-time budget a SCHED_FIFO process may take (its CPU over a second,
#: all threads) before it goes back to the normal scheduler: short of the budget, where the kernel
#: would stop it.
BUDGET_MARGIN = 0.8
#: What to do where the process takes too much of the budget.
BUDGET_REMEDY = ("run the loop's nodes as separate processes (bringup --processes), lower the "
                 "rate, or raise kernel.sched_rt_runtime_us")


def realtime_budget(proc: str = "/proc/sys/kernel") -> float | None:
    """Return the share of each CPU that real-time threads may take per period.

    ``sched_rt_runtime_us`` / ``sched_rt_period_us``, 0.95 by default; None when unlimited (-1) or
    unknown.
    """
    try:
        with open(f"{proc}/sched_rt_runtime_us") as f:
            runtime = int(f.read())
        with open(f"{proc}/sched_rt_period_us") as f:
            period = int(f.read())
    except (OSError, ValueError):
        return None
    return runtime / period if runtime >= 0 and period > 0 else None


class BudgetWatch:
    """Whether a SCHED_FIFO process stays short of the kernel's real-time budget.

    Fed the process's CPU time and a monotonic time [s], it measures the CPU share (in CPUs) over
    each ``window`` [s] and reports the first window above ``margin`` x ``budget``.
    """

    def __init__(self, budget: float, margin: float = BUDGET_MARGIN, window: float = 1.0) -> None:
        self.limit = margin * budget
        self.window = window
        self._start: tuple[float, float] | None = None  # (cpu s, wall s) at the window's start

    def due(self, wall: float) -> bool:
        """Whether the window has run out at ``wall`` (or not begun).

        Then :meth:`update` is to be fed.
        """
        return self._start is None or wall - self._start[1] >= self.window

    def update(self, cpu: float, wall: float) -> float | None:
        """Return the CPU share of the window that ended at ``wall`` when above the limit.

        Else None (also while the window runs).
        """
        if self._start is None:
            self._start = (cpu, wall)
            return None
        cpu0, wall0 = self._start
        if wall - wall0 < self.window:
            return None
        self._start = (cpu, wall)
        share = (cpu - cpu0) / (wall - wall0)
        return share if share > self.limit else None


def process_cpu_time() -> float:
    """CPU time of this process, every thread, user + system [s]."""
    t = os.times()
    return t.user + t.system


@dataclass(frozen=True)
class Scheduling:
    """What a process got.

    ``priority`` asked for, ``applied`` on ``threads`` threads, or why not.
    """

    priority: int
    applied: bool
    threads: int = 0
    reason: str = ""
    given_up: str = ""  # why the process went back to the normal scheduler after it had SCHED_FIFO

    @property
    def text(self) -> str:
        """One line for a log and /diagnostics."""
        if self.priority == 0:
            return "normal (thread_priority 0)"
        if self.given_up:
            return f"normal: SCHED_FIFO {self.priority} given up ({self.given_up})"
        if self.applied:
            return f"SCHED_FIFO {self.priority} ({self.threads} threads)"
        return f"normal: SCHED_FIFO {self.priority} refused ({self.reason})"

    def give_up(self, share: float, budget: float) -> Scheduling:
        """Return to the normal scheduler (every thread) and report the outcome.

        The outcome of taking ``share`` CPUs over a second against the kernel's ``budget``.
        """
        set_normal()
        why = (f"the process took {share:.2f} of a CPU over 1 s, beyond {BUDGET_MARGIN:.0%} of "
               f"the kernel's real-time budget ({budget:.0%} of each CPU), where the kernel would "
               f"stop every real-time thread for the rest of each second; {BUDGET_REMEDY}")
        return Scheduling(self.priority, False, self.threads, self.reason, why)


def check_priority(priority: int) -> int:
    """``priority`` as an int in [0, 99] (0: the normal scheduler), or ValueError naming it."""
    if (
        isinstance(priority, bool)
        or not isinstance(priority, int)
        or not 0 <= priority <= MAX_PRIORITY
    ):
        raise ValueError(f"thread_priority must be an integer in [0, {MAX_PRIORITY}] (0 = the "
                         f"normal scheduler), got {priority!r}")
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
    so the process never runs half real-time. A thread that ended meanwhile is skipped.
    """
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
    """Restore the normal scheduler (SCHED_OTHER) for ``threads`` (default: every thread)."""
    if not hasattr(os, "sched_setscheduler"):
        return
    for tid in process_threads() if threads is None else threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            continue
