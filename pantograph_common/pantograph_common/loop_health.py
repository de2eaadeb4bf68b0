"""Whether a node holds its rate: cumulative event counters judged over a sliding window.

Pure (no ROS): the nodes count in their callbacks (no per-tick cost here) and call
:meth:`LoopHealth.judge` from their diagnostics timer (1 Hz) with the running totals. A check is
a share ("missed ticks out of the ticks due", "late commands out of the commands received") that
must stay at or below ``threshold`` (1 %) over the last ``window`` seconds (1 s), or an event that
must not happen at all in the window (a watchdog trip). The verdict carries the figures, e.g.
``missed 27 % of 1000 ticks in the last 1.0 s (period p99 4.5 ms)``.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Share:
    """``bad`` events out of ``total`` (both cumulative counts).

    ``detail`` is appended to the text.
    """

    label: str  # e.g. "missed"
    noun: str  # e.g. "ticks"
    bad: int
    total: int
    detail: str = ""


@dataclass(frozen=True)
class Event:
    """Cumulative count of an event that should not happen (any in the window is a problem)."""

    text: str  # e.g. "watchdog tripped"
    count: int


@dataclass
class Verdict:
    """The judgement of one window: ``warn`` with ``problems`` (texts with the figures)."""

    warn: bool
    problems: list[str] = field(default_factory=list)
    window: float = 0.0
    changed: bool = False  # the warn state differs from the previous judgement's

    @property
    def message(self) -> str:
        return "; ".join(self.problems)


class LoopHealth:
    """Sliding-window judge of cumulative counters (see the module docstring).

    ``judge(now, checks)`` takes the time [s, any monotonic clock] and the totals as
    :class:`Share` / :class:`Event` items, keyed by their labels; the window is the span from the
    newest snapshot about ``window`` seconds old (or the oldest one kept) to now.
    """

    def __init__(self, window: float = 1.0, threshold: float = 0.01) -> None:
        if not window > 0.0 or not 0.0 <= threshold < 1.0:
            raise ValueError(
                f"window must be > 0 s and threshold in [0, 1), got {window}, {threshold}"
            )
        self.window = float(window)
        self.threshold = float(threshold)
        self._history: deque[tuple[float, dict[str, tuple[int, int]]]] = deque()
        self.warn = False

    def judge(self, now: float, checks: list[Share | Event]) -> Verdict:
        totals = {}
        for c in checks:
            totals[c.label + c.noun if isinstance(c, Share) else c.text] = (
                (c.bad, c.total) if isinstance(c, Share) else (c.count, 0))
        # the newest snapshot about a window old (10 % tolerance for the timer's jitter)
        old_enough = 0.9 * self.window
        while len(self._history) > 1 and now - self._history[1][0] >= old_enough:
            self._history.popleft()
        base_time, base = self._history[0] if self._history else (None, None)
        self._history.append((now, totals))
        problems = []
        span = 0.0 if base_time is None else now - base_time
        if base is not None:
            for c in checks:
                key = c.label + c.noun if isinstance(c, Share) else c.text
                old = base.get(key, (0, 0))
                if isinstance(c, Share):
                    bad, total = c.bad - old[0], c.total - old[1]
                    if total > 0 and bad > self.threshold * total:
                        text = (f"{c.label} {100.0 * bad / total:.0f} % of {total} {c.noun} "
                                f"in the last {span:.1f} s")
                        problems.append(text + (f" ({c.detail})" if c.detail else ""))
                else:
                    count = c.count - old[0]
                    if count > 0:
                        problems.append(
                            f"{c.text} {count} time{'s' if count > 1 else ''} in the last "
                            f"{span:.1f} s"
                        )
        warn = bool(problems)
        verdict = Verdict(warn=warn, problems=problems, window=span, changed=warn != self.warn)
        self.warn = warn
        return verdict


class ThrottledReport:
    """Turns verdicts into log lines.

    A WARN at most once per ``interval`` seconds while a problem lasts, and an INFO when it is
    over, no sooner than ``interval`` after the last WARN (a rate at the threshold, judged bad and
    good by turns, gives a line or two per interval, not one per judgement: an rclpy log line costs
    ~0.5 ms of CPU here). ``report(now, verdict)`` returns (level, text) or None.
    """

    def __init__(self, what: str, interval: float = 1.0) -> None:
        self.what = what
        self.interval = float(interval)
        self._last_warn: float | None = None
        self._warned = False  # a WARN was logged and its INFO not yet

    def report(self, now: float, verdict: Verdict) -> tuple[str, str] | None:
        due = self._last_warn is None or now - self._last_warn >= self.interval - 1e-3
        if verdict.warn:
            if not due:
                return None
            self._last_warn, self._warned = now, True
            return "warn", f"{self.what} cannot hold its rate: {verdict.message}"
        if self._warned and due:
            self._warned = False
            return "info", f"{self.what} holds its rate again"
        return None
