"""The servo driver's I/O with its backend through the safety layer (pure core, no ROS).

One tick (advance, read, the safe voltage, write), the card's own watchdog, the bench sign check.
Units: rad, V, s.

The card's own watchdog is armed at the first tick, when the loop starts, not when the driver is
built (bringup builds the other nodes before anything spins, longer than the watchdog's 40 ms);
after a backend error the first enable call (the acknowledgement) re-arms it. A backend whose one
call writes and reads (``combined_io``: the Quanser card's ``HIL.read_write``) gets, at tick k,
the voltage decided on the pose read at tick k-1, and the new pose is checked at once (0 V written
in the same tick if it left the safe set).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .backend import BackendError, ServoBackend
from .safety import SafetyLayer, SafetyState
from .sign_check import SignCheck, SignCheckConfig, run_sign_check


class ServoIO:
    """The backend and the safety layer of one driver.

    ``hardware_watchdog`` [s]: the card watchdog's time (0: not used); ``on_error(exc)`` is told of
    every backend error, after the safety layer latched FAULT and before 0 V is written. ``errors``
    counts them; ``applied`` is the voltage of the last tick [V].
    """

    def __init__(self, backend: ServoBackend, safety: SafetyLayer, period: float,
                 hardware_watchdog: float,
                 on_error: Callable[[BackendError], None]) -> None:
        self.backend = backend
        self.safety = safety
        self.period = period
        self.simulated = bool(getattr(backend, "simulated", False))
        self.hardware_watchdog = hardware_watchdog
        self.on_error = on_error
        self.card_watchdog_armed = False
        self.rearm_card_watchdog = False
        self.last_read: np.ndarray | None = None  # pose of the last tick (combined_io backends)
        self.applied = np.zeros(2)
        self.errors = 0

    def failed(self, exc: BackendError) -> None:
        """Handle a backend error: FAULT latched, 0 V written where the backend still takes it."""
        self.errors += 1
        self.rearm_card_watchdog = True
        self.safety.fault(f"backend error: {exc}")
        self.on_error(exc)
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError:
            pass

    def tick(self, now: float, steps: int, first: bool,
             submit_due: Callable[[], None] | None) -> np.ndarray | None:
        """One tick at time ``now`` [s].

        The plant advances ``steps`` periods (one on hardware; none at the first tick),
        ``submit_due`` hands the commands due to the safety layer, then the safe voltage is written
        and the pose read; the angles [rad], or None after a backend error.
        """
        try:
            if self.hardware_watchdog and not self.card_watchdog_armed:
                # the loop starts: arm the card watchdog now, right before the first write (tried
                # once: after a failure the FAULT's acknowledgement, driver/enable, re-arms it)
                self.card_watchdog_armed = True
                self.backend.arm_watchdog(self.hardware_watchdog)
            if not first:
                # a late tick: the simulated plant moves on under the held voltage for every
                # period that passed (the hardware does by itself: one advance is enough)
                for _ in range(steps if self.simulated else 1):
                    self.backend.advance(self.period)
            if submit_due is not None:
                submit_due()
            if self.backend.combined_io and self.last_read is not None:
                # one card call writes the voltage decided on the last pose and reads the new one
                volts = self.safety.output(now, self.last_read)
                positions = self.backend.exchange(volts)
                # left the safe set: 0 V now, not next tick
                if not self.safety.check_pose(positions):
                    volts = np.zeros(2)
                    self.backend.write_voltages(volts)
            else:
                positions, volts = self._read_then_write(now)
            self.backend.kick_watchdog()
        except BackendError as exc:
            self.failed(exc)
            return None
        return self._took(positions, volts)

    def refresh(self, now: float) -> np.ndarray | None:
        """Read the pose again and write the safe voltage for it at time ``now`` [s], no advance.

        The angles [rad], or None after a backend error.
        """
        try:
            positions, volts = self._read_then_write(now)
        except BackendError as exc:
            self.failed(exc)
            return None
        return self._took(positions, volts)

    def _took(self, positions: np.ndarray, volts: np.ndarray) -> np.ndarray:
        """Keep the pose read and the voltage written at this tick; the pose."""
        self.last_read = positions
        self.applied[:] = volts
        return positions

    def _read_then_write(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Read the pose, then write the safe voltage for it at time ``now`` [s]."""
        positions = self.backend.read_positions()
        volts = self.safety.output(now, positions)
        self.backend.write_voltages(volts)
        return positions, volts

    def show_pose(self, now: float) -> bool:
        """Let the safety layer see the pose at time ``now`` [s] (before an enable).

        False after a backend error.
        """
        try:
            positions = self.backend.read_positions()
        except BackendError as exc:
            self.failed(exc)
            return False
        self.safety.output(now, positions)
        return True

    def zero_volts(self) -> None:
        """0 V now (an e-stop); a backend error is handled as :meth:`failed`."""
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError as exc:
            self.failed(exc)

    def zero_encoders(self) -> str | None:
        """Make the current pose read (0, 0) rad.

        None when done, else why not (refused while ENABLED, or the backend's error).
        """
        if self.safety.state is SafetyState.ENABLED:
            return "refused while enabled: disable the motors first (driver/enable false)"
        try:
            self.backend.zero_encoders()
        except BackendError as exc:
            return f"zero_encoders failed: {exc}"
        return None

    def rearm_if_needed(self) -> None:
        """After a backend error the card's own watchdog may have expired.

        It refuses every write (even the 0 V of a disabled driver, which would latch FAULT again)
        until re-armed. Re-arm it if so (BackendError if that fails; it is tried again at the next
        call).
        """
        if self.rearm_card_watchdog and self.backend.supports_watchdog and self.hardware_watchdog:
            self.backend.arm_watchdog(self.hardware_watchdog)
            self.rearm_card_watchdog = False

    def check_signs(self, config: SignCheckConfig) -> SignCheck:
        """Run the bench check of the signs and the gain before the loop (:mod:`.sign_check`).

        A simulated plant is advanced in whole periods instead of waiting.
        """
        # the card's watchdog guards the pulses too (reloaded each sample)
        if self.hardware_watchdog:
            self.backend.arm_watchdog(self.hardware_watchdog)
        try:
            if self.simulated:  # a simulated plant moves only when advanced
                clock = [0.0]

                def sleep(dt: float) -> None:  # whole plant periods
                    for _ in range(max(1, round(dt / self.period))):
                        self.backend.advance(self.period)
                        clock[0] += self.period

                return run_sign_check(self.backend, config, sleep=sleep, clock=lambda: clock[0])
            return run_sign_check(self.backend, config)
        finally:
            if self.hardware_watchdog:  # armed again when the loop starts
                self.backend.disarm_watchdog()

    def close(self) -> None:
        """0 V and the backend released (BackendError from the release propagates)."""
        try:
            self.backend.write_voltages(np.zeros(2))
        except BackendError:
            pass
        self.backend.close()


__all__ = ["ServoIO"]
