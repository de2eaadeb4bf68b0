"""Seeded, deterministic timing faults between the controller and the driver (pure core, no ROS).

A test tool of the lockstep simulator (its ``timing_faults.*`` parameters): it models how the
commands reach the driver. Normally the command answering tick k (stamped t_k) is applied from
tick k + 1 (DESIGN section 3). With faults, the command answering tick k is handed to the safety
layer at

* tick k + 1 + ``latency_ticks`` (a fixed extra latency of L ticks), plus
* ``jitter_ticks`` more for a fraction ``jitter`` of the commands (random extra latency), or
* never, for a fraction ``loss`` of the commands (lost), or
* in a burst at the end of a stall: a controller stalled for ``stall_ticks`` ticks from
  ``stall_start`` [s of simulated time] answers every tick of the stall late, all at once, when it
  resumes -- as a real process that was not scheduled works off its queue. The commands answering
  ticks ks .. ks + n - 1 (ks the first stalled tick) therefore all arrive at tick ks + n + 1 + L,
  the tick at which the last of them would have arrived anyway; the safety layer sees them in stamp
  order (the oldest may be refused as stale, the newest drives the motors). Stalled commands are
  neither lost nor jittered.

The fate of the command answering tick k is a pure function of (seed, k) (counter-based blocks of
a numpy Generator), so the same seed gives the same faults whatever the order or the number of
calls (a repeated lockstep tick repeats its fate). Units: ticks, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["TimingFaultConfig", "TimingFaults", "FIELDS", "simulator_timing_faults"]

#: The configuration fields, in the order of the simulator's ``timing_faults.*`` parameters.
FIELDS = ("latency_ticks", "loss", "jitter", "jitter_ticks", "stall_start", "stall_ticks", "seed")

_BLOCK = 1024  # fates drawn per block of ticks


def _integer(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"timing_faults.{name} must be an integer, got {value!r}")
    if not low <= int(value) <= high:
        raise ValueError(f"timing_faults.{name} must be in [{low}, {high}], got {value!r}")
    return int(value)


def _real(name: str, value: Any, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"timing_faults.{name} must be a real number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and low <= v <= high):
        raise ValueError(f"timing_faults.{name} must be finite and in [{low}, {high}], got "
                         f"{value!r}")
    return v


@dataclass(frozen=True)
class TimingFaultConfig:
    """Timing faults (see the module docstring); the defaults inject nothing.

    Attributes:
        latency_ticks: fixed extra latency L [ticks], 0..100: the command answering tick k is
        applied
            from tick k + 1 + L.
        loss: fraction of commands lost [-], 0 <= loss < 1.
        jitter: fraction of commands with ``jitter_ticks`` of extra latency [-], 0..1.
        jitter_ticks: the extra latency of a jittered command [ticks], 1..100.
        stall_start: simulated time at which the controller stalls [s], >= 0.
        stall_ticks: length of the stall [ticks], 0 (no stall) .. 100000.
        seed: seed of the random faults (loss, jitter), >= 0.
    """

    latency_ticks: int = 0
    loss: float = 0.0
    jitter: float = 0.0
    jitter_ticks: int = 1
    stall_start: float = 0.0
    stall_ticks: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "latency_ticks",
                           _integer("latency_ticks", self.latency_ticks, 0, 100))
        loss = _real("loss", self.loss, 0.0, 1.0)
        if loss >= 1.0:
            raise ValueError("timing_faults.loss must be < 1 (every command lost is no loop), "
                             f"got {loss!r}")
        object.__setattr__(self, "loss", loss)
        object.__setattr__(self, "jitter", _real("jitter", self.jitter, 0.0, 1.0))
        object.__setattr__(self, "jitter_ticks",
                           _integer("jitter_ticks", self.jitter_ticks, 1, 100))
        object.__setattr__(self, "stall_start", _real("stall_start", self.stall_start, 0.0, 1e9))
        object.__setattr__(self, "stall_ticks",
                           _integer("stall_ticks", self.stall_ticks, 0, 100000))
        object.__setattr__(self, "seed", _integer("seed", self.seed, 0, 2**63 - 1))

    @property
    def active(self) -> bool:
        """Whether any fault is injected."""
        return bool(self.latency_ticks or self.loss or self.jitter or self.stall_ticks)

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "TimingFaultConfig":
        """From ``{field: value}`` (e.g. the simulator's parameters without the prefix).

        ValueError names an unknown field.
        """
        unknown = sorted(set(values) - set(FIELDS))
        if unknown:
            raise ValueError(f"unknown timing_faults field(s) {unknown}; known: {list(FIELDS)}")
        return cls(**values)


class TimingFaults:
    """The command queue of the faulty transport for a driver ticking every ``period`` seconds.

    ``submit(k, payload)`` queues the command answering tick k; ``due(m)`` returns, in order of the
    ticks they answer, the payloads to hand to the safety layer before computing tick m's output.
    Counters: ``commands`` (distinct ticks answered), ``lost``, ``jittered``, ``stalled``,
    ``delayed`` (commands applied later than tick k + 1), ``delivered``.
    """

    def __init__(self, config: TimingFaultConfig, period: float) -> None:
        if not isinstance(config, TimingFaultConfig):
            raise ValueError(f"TimingFaults needs a TimingFaultConfig, got {config!r}")
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be a finite number > 0 s, got {period!r}")
        self.config = config
        self.period = float(period)
        c = config
        self._stall_first = round(c.stall_start / self.period) if c.stall_ticks else -1
        self._stall_end = self._stall_first + c.stall_ticks  # first tick answered normally again
        self._block_index = -1
        self._block: np.ndarray = np.zeros((0, 2))
        self._queue: dict[int, list[tuple[int, int, Any]]] = {}
        self._arrivals = 0
        self._last_answered = -1
        self._origin = 0  # the tick the fault sequence counts from (restart)
        self.commands = self.lost = self.jittered = 0
        self.stalled = self.delayed = self.delivered = 0

    def restart(self, origin: int) -> None:
        """Start the fault sequence again at tick ``origin`` (a reset plant).

        The faults of tick origin + i are those of tick i of a fresh model (``stall_start`` counts
        from it too), and the commands still queued are dropped (they answer ticks before the
        reset). Counters kept.
        """
        if isinstance(origin, bool) or not isinstance(origin, (int, np.integer)) or origin < 0:
            raise ValueError(f"origin must be a tick >= 0, got {origin!r}")
        self._origin = int(origin)
        self._queue.clear()
        self._last_answered = -1

    # ---------------------------------------------------------------- fate
    def _uniforms(self, k: int) -> tuple[float, float]:
        j = k // _BLOCK
        if j != self._block_index:
            self._block = np.random.default_rng([self.config.seed, j]).random((_BLOCK, 2))
            self._block_index = j
        u = self._block[k - j * _BLOCK]
        return float(u[0]), float(u[1])

    def stalled_tick(self, k: int) -> bool:
        """Whether tick k falls in the stall (its command comes in the burst)."""
        return self._stall_first <= k - self._origin < self._stall_end

    def fate(self, k: int) -> int | None:
        """Return the tick from which the command answering tick k is applied (None: lost)."""
        if k < 0:
            raise ValueError(f"tick must be >= 0, got {k}")
        c = self.config
        if k < self._origin:  # answers a tick before the restart: never applied
            return None
        if self.stalled_tick(k):
            return self._origin + self._stall_end + 1 + c.latency_ticks
        u_loss, u_jitter = self._uniforms(k - self._origin) if (c.loss or c.jitter) else (1.0, 1.0)
        if u_loss < c.loss:
            return None
        extra = c.jitter_ticks if u_jitter < c.jitter else 0
        return k + 1 + c.latency_ticks + extra

    # ---------------------------------------------------------------- queue
    def submit(self, k: int, payload: Any) -> int | None:
        """Queue the command answering tick k.

        Returns the tick it will be applied from (None: lost). A repeated command for the same tick
        shares its fate and is counted once.
        """
        at = self.fate(k)
        if k != self._last_answered:
            self._last_answered = k
            self.commands += 1
            if at is None:
                self.lost += 1
            else:
                if self.stalled_tick(k):
                    self.stalled += 1
                elif at > k + 1 + self.config.latency_ticks:
                    self.jittered += 1
                if at > k + 1:
                    self.delayed += 1
        if at is not None:
            self._arrivals += 1
            self._queue.setdefault(at, []).append((k, self._arrivals, payload))
        return at

    def due(self, m: int) -> list[Any]:
        """Return the payloads to apply before tick m, oldest first.

        Also any left over from earlier ticks.
        """
        ready = [key for key in self._queue if key <= m]
        if not ready:
            return []
        items = []
        for key in ready:
            items += self._queue.pop(key)
        items.sort(key=lambda item: (item[0], item[1]))
        self.delivered += len(items)
        return [payload for _, _, payload in items]

    def pending(self) -> int:
        """Commands queued and not yet due."""
        return sum(len(v) for v in self._queue.values())

    def counters(self) -> dict[str, int]:
        return {"commands": self.commands, "lost": self.lost, "jittered": self.jittered,
                "stalled": self.stalled, "delayed": self.delayed, "delivered": self.delivered,
                "pending": self.pending()}


def simulator_timing_faults(values: dict[str, Any], period: float,
                            mode: str) -> TimingFaults | None:
    """Return the fault model of the simulator's ``timing_faults.*`` parameters.

    ``values`` by field; whole numbers of the real fields taken as floats. None when they inject
    nothing; ValueError (naming the field) when invalid, or set outside ``mode`` lockstep.
    """
    values = dict(values)
    for name in ("loss", "jitter", "stall_start"):
        if isinstance(values[name], int) and not isinstance(values[name], bool):
            values[name] = float(values[name])
    config = TimingFaultConfig.from_mapping(values)
    if not config.active:
        return None
    if mode != "lockstep":
        raise ValueError(
            "timing_faults.* are a test tool of the simulator's mode 'lockstep' "
            f"(here mode {mode!r}): the real machine brings its own; "
            f"unset them ({', '.join(f'{k}={v}' for k, v in values.items())})")
    return TimingFaults(config, period)
