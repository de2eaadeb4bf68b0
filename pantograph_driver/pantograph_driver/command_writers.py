"""One writer of ``cmd_voltage`` at a time: the rule and its bookkeeping.

Two controllers (a second one started in another terminal or on another host, the open-loop
node beside a controller) both answer every ``joint_states``: two loops fight over the motors.
The driver cannot tell which one is meant (the first may be a forgotten terminal, the second the
one the user wants), so it refuses both:

* **Evidence**: one tick answered by two commands with different voltages (the same stamp: each
  command carries the stamp of the ``joint_states`` it answers, DESIGN section 4). One writer
  answers a tick once (a lockstep repeat is answered with the same voltages), so a second,
  different answer can only come from a second writer. To start a conflict only commands that
  could still act count: stamped within ``max_command_age`` of the newest tick and not after it
  (older or newer ones are rejected by the safety layer anyway, and never drive the motors). While
  it lasts, a second answer to any tick of the last ``HISTORY`` second counts, a late one too (on
  a loaded machine or network one writer's commands may all come late; it is still there), and
  so do answers alike beyond one per time the driver published the tick (a lockstep repeat is
  answered again by the one writer: that alone must not keep a conflict going).
* **Confirmation**: evidence on ``CONFIRM_TICKS`` different ticks within ``HISTORY``, and the ROS
  graph lists at least two publishers of ``cmd_voltage`` (their node names go into the reason). A
  killed writer's endpoint lingers in the graph until its lease expires, and the tick it answered
  last may be answered again by the controller restarted in its place (a lockstep driver repeats
  a tick whose answer came late): a restarted controller is not a second writer, while a second
  one answers every tick and confirms itself within a few ticks.
* **While in conflict** every command is refused and the motors get 0 V (the safety layer's
  ``inhibit``; not a latch, the state stays).
* **Over** when no second answer (while in conflict: with the same voltages too) came for
  ``timeout`` seconds (one writer left, or both silent): the next valid command acts again. The
  controller that is left has seen 0 V applied for longer than its stop detection and restarts from
  0 V, so the resumption is bumpless.

What counts as a writer: any publisher of ``cmd_voltage`` -- a controller, the ``open_loop``
node, a test's or a user's script. A command typed with ``ros2 topic pub`` carries a stamp that
answers no tick (0, or the time it was typed) and is refused as stale or from the future before
it could conflict; the driver's ``--check-signs`` pulses run before the loop starts and write to
the backend directly, not on ``cmd_voltage``.

Times are the caller's steady clock in s; stamps in ns. Pure Python, no ROS import.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from typing import Callable, Optional, Sequence, Tuple

__all__ = ["WriterGuard"]

#: Ticks whose answers are remembered, at most (a bound on the memory: 1 s at 2 kHz).
MEMORY = 2048
#: How far back [ns] a second answer counts while a conflict lasts, and the window in which
#: ``CONFIRM_TICKS`` ticks with evidence start one.
HISTORY = 1_000_000_000
#: Different ticks with evidence that start a conflict (a killed writer leaves at most one).
CONFIRM_TICKS = 3


class WriterGuard:
    """Detects two writers answering the same ticks; see the module docstring.

    ``timeout`` [s]: a conflict is over this long after its last evidence.
    ``graph_interval`` [s]: the least time between two looks at the graph while not in conflict.
    """

    def __init__(self, timeout: float = 0.5, graph_interval: float = 0.05) -> None:
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) \
                or not math.isfinite(timeout) or timeout <= 0.0:
            raise ValueError(f"WriterGuard.timeout must be a finite time > 0 s, got {timeout!r}")
        self.timeout = float(timeout)
        self.graph_interval = float(graph_interval)
        self._answers: "OrderedDict[int, list]" = OrderedDict()  # stamp -> [first answer, answers]
        self._last_evidence = -math.inf
        self._last_graph = -math.inf
        self._evidence_ticks: "OrderedDict[int, None]" = OrderedDict()  # stamps [ns] with evidence
        # times each tick was published
        self._publications: "OrderedDict[int, int]" = OrderedDict()
        self.active = False
        self.reason = ""
        self.conflicts = 0  # conflict events (each logged once)
        self.evidence = 0  # second, different answers to a tick seen
        self.unconfirmed = 0  # evidence while the graph listed fewer than two writers
        self.writers: Tuple[str, ...] = ()  # the graph's writers at the last look
        # (stamp, first, second)
        self.last_evidence: Optional[Tuple[int, Tuple[float, ...], Tuple[float, ...]]] = None

    def published(self, stamp_ns: int) -> None:
        """Note that the driver published the tick stamped ``stamp_ns``.

        Once more, for a lockstep repeat.

        One writer answers each publication, so as many answers alike are no evidence.
        """
        publications = self._publications
        publications[stamp_ns] = publications.get(stamp_ns, 0) + 1
        while len(publications) > MEMORY:
            publications.popitem(last=False)

    def observe(self, stamp_ns: int, voltage: Sequence[float], newest_ns: int,
                max_age_ns: int) -> bool:
        """Record a decoded command (``voltage`` [V]) answering the tick stamped ``stamp_ns``.

        ``newest_ns`` is the newest tick's stamp, ``max_age_ns`` the safety layer's
        ``max_command_age``. Returns whether it is a second answer, with other voltages, to a tick
        already answered (evidence). While a conflict lasts, answers alike beyond one per
        publication of the tick (``published``) are evidence too: two writers in the same state
        answer alike (two controllers restarted from 0 V on the same tick) and are still two.
        """
        if stamp_ns > newest_ns or (stamp_ns < newest_ns - max_age_ns and not self.active):
            return False  # refused by the safety layer as from the future or stale: cannot act
        answer = tuple(voltage)
        if not all(math.isfinite(v) for v in answer):
            return False  # refused by the safety layer as non-finite: cannot act
        answers = self._answers
        record = answers.get(stamp_ns)
        if record is None:
            answers[stamp_ns] = [answer, 1]
            oldest = newest_ns - max(max_age_ns, HISTORY)
            while answers and (len(answers) > MEMORY or next(iter(answers)) < oldest):
                answers.popitem(last=False)
            return False
        seen = record[0]
        record[1] += 1
        if seen == answer:
            if not self.active:
                return False  # the same answer again (a lockstep repeat)
            if record[1] <= self._publications.get(stamp_ns, 1):
                return False  # one answer per time the tick was published: one writer's repeats
        self.evidence += 1
        self.last_evidence = (stamp_ns, seen, answer)
        return True

    def update(self, now: float, evidence: bool, writers: Callable[[], Sequence[str]],
               stamp_ns: Optional[int] = None) -> Optional[Tuple[str, str]]:
        """Advance the rule at steady time ``now`` [s].

        ``writers()`` lists the graph's publishers of cmd_voltage (called only on evidence outside
        a conflict, at most every ``graph_interval``) and ``stamp_ns`` is the evidence's tick
        (None: a tick of its own). Returns ``("conflict", reason)`` when a conflict starts,
        ``("conflict over", reason)`` when it ends, else None.
        """
        if evidence:
            if self.active:
                self._last_evidence = now
            elif not self._confirmed(stamp_ns):
                self.unconfirmed += 1
            elif now - self._last_graph >= self.graph_interval:
                self._last_graph = now
                names = tuple(writers())
                self.writers = names
                if len(names) >= 2:
                    self._last_evidence = now
                    self.active = True
                    self.conflicts += 1
                    tick = "" if stamp_ns is None else f" stamped {stamp_ns * 1e-9:.6f} s"
                    if self.last_evidence is not None and self.last_evidence[0] == stamp_ns:
                        first, second = (", ".join(f"{v:.3f}" for v in a)
                                         for a in self.last_evidence[1:])
                        tick += f" answered ({first}) V and ({second}) V"
                    self.reason = (f"{len(names)} writers on cmd_voltage ({', '.join(names)}) "
                                   "answer the same "
                                   f"ticks with different voltages (the tick{tick}): motors at 0 "
                                   "V, every command "
                                   f"refused until only one is left")
                    return "conflict", self.reason
                self.unconfirmed += 1
            else:
                self.unconfirmed += 1
        if self.active and now - self._last_evidence > self.timeout:
            self.active = False
            self._evidence_ticks.clear()  # a new conflict is confirmed afresh
            over = (f"one writer on cmd_voltage again (no second answer for {self.timeout:g} s): "
                    "commands "
                    f"accepted again (was: {self.reason})")
            self.reason = ""
            return "conflict over", over
        return None

    def _confirmed(self, stamp_ns: Optional[int]) -> bool:
        """Record a tick with evidence.

        Whether ``CONFIRM_TICKS`` different ticks within ``HISTORY`` of this one had evidence.
        """
        ticks = self._evidence_ticks
        if stamp_ns is None:  # no stamp given: a tick of its own, after the newest recorded
            stamp_ns = (next(reversed(ticks)) + 1) if ticks else 0
        ticks[stamp_ns] = None
        ticks.move_to_end(stamp_ns)
        while ticks and (len(ticks) > MEMORY or next(iter(ticks)) < stamp_ns - HISTORY):
            ticks.popitem(last=False)
        return sum(1 for t in ticks if abs(t - stamp_ns) <= HISTORY) >= CONFIRM_TICKS

    def reset(self) -> None:
        """Forget the answers (the driver's time restarted: a new simulated plant)."""
        self._answers.clear()
        self._evidence_ticks.clear()
        self._publications.clear()

    def status(self) -> dict:
        """Diagnostics: ``writer_conflict`` (the reason, empty when none), the counters."""
        return {"writer_conflict": self.reason, "writer_conflicts": self.conflicts,
                "writer_conflict_evidence": self.evidence,
                "cmd_voltage_writers": list(self.writers)}
