"""Quanser Q2-USB backend through Quanser's Python HIL API (DESIGN §7).

Hardware chain per servo (SRV02 + VoltPAQ amplifier + Q2-USB card):

* analog output channel -> amplifier (gain ``amplifier_gain`` V/V: the VoltPAQ's
  gain switch; Quanser's SRV02 setup scripts use 1, ``K_AMP = 1``) -> motor.
  So DAC volts = motor volts / amplifier gain. There is no default: a wrong gain
  scales the plant, so the user states it (``quanser.amplifier_gain``).
* quadrature encoder (1024 lines, X4 decoding -> 4096 counts/rev, report §4.1;
  one count = 0.0879 deg, DESIGN §5) -> encoder channel. rad = counts * 2 pi / 4096.
* signs: on a stock SRV02 a positive DAC voltage decreases the encoder count
  (Quanser's SRV-02 position-control example for the ``q2_usb``,
  quanser_sdk_examples ``python/hardware/position_control_example``, applies
  ``voltage = -gain * (command - position)``), so the defaults are
  ``encoder_signs = (1, 1)`` (the encoder defines the angle) and
  ``voltage_signs = (-1, -1)``: a positive motor voltage of ours then raises the
  angle (K > 0 in every design). :mod:`pantograph_driver.sign_check` checks this
  on the bench.

The vendor module ``quanser.hardware`` (the Quanser SDK, not on PyPI) is imported lazily when
the card is opened, so this module imports (and its tests run) without it; the vendor API used,
its error handling and the card-call timing are :mod:`pantograph_driver.quanser_hil`'s.

Per tick the driver makes two card calls: :meth:`QuanserBackend.exchange`
(``read_write``: the encoders in, the analog outputs out, one USB round trip
instead of ``read_encoder`` + ``write_analog``) and :meth:`kick_watchdog`
(``watchdog_reload``). Their cost is measured (:meth:`QuanserBackend.diagnostics`,
on /diagnostics as ``backend.*``).

The card watchdog is armed by the driver when its loop starts
(:meth:`arm_watchdog`), not by :meth:`open`, which instead stops and clears one a
crashed process may have left expired (as QUARC's generated start-up code and
mahi-daq do).

Not run on hardware here (no card on the development machines): the whole
module is tested against a fake of the vendor API (``test/fake_quanser.py``)
that uses the SDK's error codes and watchdog semantics. What a bench session
must still confirm is listed in :data:`NOT_VERIFIED_ON_HARDWARE`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from pantograph_common import report

from .backend import BackendError, ServoBackend
from .quanser_hil import (_DAC_RANGE, AMPLIFIER_GAIN_HELP, HARD_MOTOR_VOLTAGE_LIMIT,
                          NOT_VERIFIED_ON_HARDWARE,
                          QERR_HIL_WATCHDOG_CLEAR, STOCK_VOLTAGE_SIGNS, CallTimes, _check_channels,
                          _check_positive,
                          _check_signs, _numeric, _vendor_text, import_hil, open_card)

__all__ = ["QuanserBackend", "NOT_VERIFIED_ON_HARDWARE", "HARD_MOTOR_VOLTAGE_LIMIT",
           "QERR_HIL_WATCHDOG_CLEAR",
           "STOCK_VOLTAGE_SIGNS", "AMPLIFIER_GAIN_HELP"]


def _pair_property(attribute: str, kind: type) -> property:
    """Return a read-only property: the array ``attribute`` as a tuple of two ``kind``."""
    return property(lambda self: tuple(kind(v) for v in getattr(self, attribute)))


class QuanserBackend(ServoBackend):
    """Two SRV02 servos on a Quanser Q2-USB through the HIL API.

    Parameters
    ----------
    board_type, board_identifier:
        HIL card type and identifier (``"q2_usb"``, ``"0"`` = first such card).
    encoder_channels, analog_channels:
        Card channels of (servo_a, servo_b).
    counts_per_rev:
        Encoder counts per output-shaft revolution in X4 mode (SRV02: 4096).
    amplifier_gain:
        Amplifier gain in V/V: the VoltPAQ's gain switch (Quanser's SRV02 convention: 1).
        DAC volts = motor volts / gain. Required before :meth:`open` (None: not chosen).
    encoder_signs, voltage_signs:
        +1/-1 per joint, to make positive angle and positive voltage agree with
        the kinematics' convention on the real wiring (K > 0 in every design).
        Defaults: stock SRV02 wiring (module doc).
    dac_limit:
        Clamp of the DAC output in V (card range +/-10 V).
    motor_voltage_limit:
        Last-line clamp of the motor voltage in V (<= 10 V). Together with
        ``dac_limit`` the DAC is clamped to ``min(dac_limit, motor_voltage_limit / gain)``.
    zero_on_open:
        Zero both encoders in :meth:`open` (the pose at start-up is (0, 0) rad).
    """

    name = "quanser"
    supports_watchdog = True
    combined_io = True
    required_parameters = {"amplifier_gain": float}

    def __init__(
        self,
        board_type: str = "q2_usb",
        board_identifier: str = "0",
        encoder_channels: Sequence[int] = (0, 1),
        analog_channels: Sequence[int] = (0, 1),
        counts_per_rev: int = report.ENCODER_COUNTS_PER_REV,
        amplifier_gain: Optional[float] = None,
        encoder_signs: Sequence[float] = (1, 1),
        dac_limit: float = 10.0,
        voltage_signs: Sequence[float] = STOCK_VOLTAGE_SIGNS,
        motor_voltage_limit: float = HARD_MOTOR_VOLTAGE_LIMIT,
        zero_on_open: bool = True,
    ) -> None:
        if not isinstance(board_type, str) or not board_type:
            raise ValueError(f"board_type must be a non-empty string, got {board_type!r}")
        if not isinstance(board_identifier, str) or not board_identifier:
            raise ValueError("board_identifier must be a non-empty string, got "
                             f"{board_identifier!r}")
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, (int, np.integer)) \
                or counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
        self.board_type = board_type
        self.board_identifier = board_identifier
        self._enc_ch = _check_channels("encoder_channels", encoder_channels)
        self._ao_ch = _check_channels("analog_channels", analog_channels)
        self.counts_per_rev = int(counts_per_rev)
        self.amplifier_gain: Optional[float] = (
            None if amplifier_gain is None else _check_positive("amplifier_gain", amplifier_gain))
        self._enc_sign = _check_signs("encoder_signs", encoder_signs)
        self._volt_sign = _check_signs("voltage_signs", voltage_signs)
        self.dac_limit = _check_positive("dac_limit", dac_limit, _DAC_RANGE)
        self.motor_voltage_limit = _check_positive(
            "motor_voltage_limit", motor_voltage_limit, HARD_MOTOR_VOLTAGE_LIMIT
        )
        self.watchdog_timeout: Optional[float] = None  # set by arm_watchdog
        self.zero_on_open = bool(zero_on_open)

        # rad per count, with the sign of each encoder folded in.
        self._rad_per_count = self._enc_sign * (2.0 * math.pi / self.counts_per_rev)
        # gain-dependent factors: set by _set_gain (open() refuses to run without a gain)
        self.dac_clamp = 0.0
        self._dac_per_volt = np.zeros(2)
        self._volt_per_dac = np.zeros(2)
        if self.amplifier_gain is not None:
            self._set_gain(self.amplifier_gain)

        # Preallocated buffers in the dtypes the C API expects (see module doc).
        self._counts = np.zeros(2, dtype=np.int32)
        self._dac = np.zeros(2, dtype=np.float64)
        self._zeros_f64 = np.zeros(2, dtype=np.float64)
        self._zeros_i32 = np.zeros(2, dtype=np.int32)

        self._card: Any = None
        self._hil_error: Tuple[type, ...] = ()
        self._watchdog_running = False
        self._watchdog_expired = False
        #: What open() found of a watchdog left behind: "expired, cleared" / "none" / ...
        self.stale_watchdog = "not opened"
        #: Motor volts and DAC volts last written (for diagnostics).
        self.last_motor_volts = np.zeros(2)
        self.last_dac_volts = np.zeros(2)
        #: Number of writes whose DAC value had to be clamped.
        self.dac_clamped = 0
        #: Durations [s] of the per-tick card calls (diagnostics).
        self._io_times = CallTimes()

    def _set_gain(self, gain: float) -> None:
        self.amplifier_gain = gain
        #: Effective DAC clamp in V.
        self.dac_clamp = min(self.dac_limit, self.motor_voltage_limit / gain)
        # DAC volts per motor volt, with the sign of each motor folded in.
        self._dac_per_volt = self._volt_sign / gain
        self._volt_per_dac = self._volt_sign * gain

    #: (servo_a, servo_b) encoder and voltage signs, +/-1.0 (read-only)
    encoder_signs = _pair_property("_enc_sign", float)
    voltage_signs = _pair_property("_volt_sign", float)

    # ------------------------------------------------------------------ #
    @property
    def is_open(self) -> bool:
        return self._card is not None

    #: (servo_a, servo_b) encoder and analog-output channels of the card (read-only)
    encoder_channels = _pair_property("_enc_ch", int)
    analog_channels = _pair_property("_ao_ch", int)

    def _where(self) -> str:
        return f"{self.board_type!r} board {self.board_identifier!r}"

    def _require_open(self, what: str) -> None:
        if self._card is None:
            raise BackendError(f"{what}: the Quanser card is not open (call open() first)",
                               call=what)

    def _vendor_error(self, call: str, detail: str, exc: BaseException,
                      extra: str = "") -> BackendError:
        message, code = _vendor_text(exc)
        code_txt = f", error code {code}" if code is not None else ""
        return BackendError(
            f"{call}({detail}) on {self._where()} failed: {message}{code_txt}{extra}",
            call=call,
            vendor_message=message,
            error_code=code,
        )

    def _try_zero_outputs(self) -> Optional[str]:
        """Best effort 0 V on both motors. Returns the failure text, or None."""
        if self._card is None:
            return "card not open"
        try:
            self._card.write_analog(self._ao_ch, 2, self._zeros_f64)
        except Exception as exc:  # any failure: we are already on an error path
            return _vendor_text(exc)[0]
        self.last_motor_volts.fill(0.0)
        self.last_dac_volts.fill(0.0)
        return None

    def _fail(self, call: str, detail: str, exc: BaseException) -> BackendError:
        """Error path of every per-tick call: try 0 V, then build the error."""
        zero_failure = self._try_zero_outputs()
        extra = (
            "; outputs set to 0 V"
            if zero_failure is None
            else f"; setting the outputs to 0 V also failed ({zero_failure}) -- "
            "the card's watchdog is the remaining protection"
        )
        return self._vendor_error(call, detail, exc, extra)

    def _call(self, call: str, detail: str, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except self._hil_error as exc:
            raise self._fail(call, detail, exc) from exc
        except Exception:
            self._try_zero_outputs()
            raise

    def _timed(self, call: str, detail: str, fn: Callable[[], Any]) -> Any:
        """:meth:`_call` of a per-tick card call, its duration kept for :meth:`diagnostics`."""
        return self._io_times.timed(call, lambda: self._call(call, detail, fn))

    @property
    def io_calls(self) -> int:
        """Card calls timed so far."""
        return self._io_times.calls

    # ------------------------------------------------------------------ #
    def open(self) -> None:
        """Open the card, clear a watchdog left expired, 0 V, X4 quadrature, zero the encoders.

        The card watchdog is not armed here: the driver arms it when its loop starts
        (:meth:`arm_watchdog`), so that building the rest of the stack after open() cannot let
        it expire before the first tick.

        Raises :class:`BackendError` if the SDK is missing, the amplifier gain was not chosen, the
        card cannot be opened or configured. On a configuration failure the card is set to 0 V
        and closed again. Calling ``open()`` on an open backend does nothing.
        """
        if self._card is not None:
            return
        HIL, HILError, x4 = import_hil()
        if self.amplifier_gain is None:
            raise BackendError(f"the amplifier gain is not set: {AMPLIFIER_GAIN_HELP}",
                               call="configuration")
        self._hil_error = (HILError,)
        card = open_card(HIL, HILError, self.board_type, self.board_identifier)
        self._card = card
        self._watchdog_running = False
        self._watchdog_expired = False
        ch = self.encoder_channels
        try:
            self._clear_stale_watchdog(HILError)
            # Make sure the motors get 0 V before anything else (as the vendor's
            # SRV02 example does); an expired watchdog would refuse it, hence after the clear.
            self._call("HIL.write_analog", f"channels {list(self.analog_channels)}, 0 V",
                       lambda: card.write_analog(self._ao_ch, 2, self._zeros_f64))
            modes = np.array([x4, x4], dtype=np.int32)
            self._call("HIL.set_encoder_quadrature_mode", f"channels {list(ch)}, X4",
                       lambda: card.set_encoder_quadrature_mode(self._enc_ch, 2, modes))
            if self.zero_on_open:
                self._call("HIL.set_encoder_counts", f"channels {list(ch)}, 0",
                           lambda: card.set_encoder_counts(self._enc_ch, 2, self._zeros_i32))
        except BaseException:
            self._release_after_failure()
            raise

    def _clear_stale_watchdog(self, hil_error: type) -> None:
        """Stop and clear a watchdog another (crashed) process left on the card.

        As mahi-daq does on open (stop, then clear, both "precautionary, ok if fails") and as
        QUARC's generated start-up code does for the clear (``hil_watchdog_clear``, ignoring
        ``-QERR_HIL_WATCHDOG_CLEAR``): a stop that fails is ignored; a clear that fails with
        ``-QERR_HIL_WATCHDOG_CLEAR`` means nothing had expired; any other error fails open().
        """
        card = self._card
        try:
            card.watchdog_stop()
        except hil_error:
            pass  # nothing was running, or this card cannot stop it: the clear below decides
        try:
            card.watchdog_clear()
        except hil_error as exc:
            if _vendor_text(exc)[1] == -QERR_HIL_WATCHDOG_CLEAR:
                self.stale_watchdog = "none (nothing had expired)"
                return
            raise self._vendor_error("HIL.watchdog_clear", "on open, after a possible crash",
                                     exc) from exc
        self.stale_watchdog = "expired, cleared on open"

    def _release_after_failure(self) -> None:
        card, self._card = self._card, None
        if card is None:
            return
        for step in (lambda: card.write_analog(self._ao_ch, 2, self._zeros_f64),
                     card.watchdog_stop, card.close):
            try:
                step()
            except Exception:
                pass  # already failing; the original error is what the user needs
        self._watchdog_running = False

    def _start_watchdog(self, timeout_s: float) -> None:
        card = self._card
        self._call("HIL.watchdog_set_analog_expiration_state",
                   f"channels {list(self.analog_channels)}, 0 V",
                   lambda: card.watchdog_set_analog_expiration_state(self._ao_ch, 2,
                                                                     self._zeros_f64))
        self._call("HIL.watchdog_start", f"timeout {timeout_s} s",
                   lambda: card.watchdog_start(timeout_s))
        self._watchdog_running = True
        self._watchdog_expired = False

    def close(self) -> None:
        """0 V on both motors, stop the watchdog, close the card. Idempotent.

        Every step is attempted even if an earlier one fails; the backend is
        closed afterwards in any case. Raises :class:`BackendError` listing the
        failed steps (e.g. the card was unplugged) so the user knows 0 V could
        not be confirmed.
        """
        card, self._card = self._card, None
        if card is None:
            return
        failures: List[str] = []
        try:
            card.write_analog(self._ao_ch, 2, self._zeros_f64)
            self.last_motor_volts.fill(0.0)
            self.last_dac_volts.fill(0.0)
        except Exception as exc:
            failures.append(f"HIL.write_analog(0 V): {_vendor_text(exc)[0]}")
        if self._watchdog_running:
            try:
                card.watchdog_stop()
            except Exception as exc:
                failures.append(f"HIL.watchdog_stop: {_vendor_text(exc)[0]}")
        self._watchdog_running = False
        try:
            card.close()
        except Exception as exc:
            failures.append(f"HIL.close: {_vendor_text(exc)[0]}")
        if failures:
            raise BackendError(
                f"closing {self._where()}: " + "; ".join(failures)
                + " (the card's watchdog sets 0 V on expiry if it was armed)",
                call="close",
            )

    def read_positions(self) -> np.ndarray:
        """Joint angles in rad from the encoder counts (counts * sign * 2 pi / counts_per_rev)."""
        self._require_open("read_positions")
        card = self._card
        self._timed("HIL.read_encoder", f"channels {list(self.encoder_channels)}",
                    lambda: card.read_encoder(self._enc_ch, 2, self._counts))
        return self._counts * self._rad_per_count

    def _to_dac(self, volts: Any, what: str) -> None:
        """Motor volts -> ``self._dac`` (sign, gain, clamp); bad input: 0 V written, ValueError."""
        v = np.asarray(volts, dtype=np.float64) if _numeric(volts) else None
        if v is None or v.shape != (2,) or not np.all(np.isfinite(v)):
            zero_failure = self._try_zero_outputs()
            note = "" if zero_failure is None else f" (and 0 V failed: {zero_failure})"
            raise ValueError(
                f"{what}: need 2 finite motor voltages in V, got {volts!r}; wrote 0 V "
                f"instead{note}"
            )
        np.multiply(v, self._dac_per_volt, out=self._dac)
        if np.any(np.abs(self._dac) > self.dac_clamp):
            np.clip(self._dac, -self.dac_clamp, self.dac_clamp, out=self._dac)
            self.dac_clamped += 1

    def _written(self) -> None:
        np.copyto(self.last_dac_volts, self._dac)
        np.multiply(self._dac, self._volt_per_dac, out=self.last_motor_volts)

    def write_voltages(self, volts: np.ndarray) -> None:
        """Write motor volts: DAC = clamp(volts * sign / gain, +/- dac_clamp).

        Non-finite or wrongly sized input is a driver bug: the card gets 0 V and
        :class:`ValueError` is raised.
        """
        self._require_open("write_voltages")
        self._to_dac(volts, "write_voltages")
        card = self._card
        self._timed("HIL.write_analog",
                    f"channels {list(self.analog_channels)}, DAC {self._dac.tolist()} V",
                    lambda: card.write_analog(self._ao_ch, 2, self._dac))
        self._written()

    def exchange(self, volts: np.ndarray) -> np.ndarray:
        """One ``HIL.read_write``.

        Read both encoders, then write the motor volts (as :meth:`write_voltages`); returns the
        joint angles read. One USB round trip for what ``read_encoder`` + ``write_analog`` did in
        two.
        """
        self._require_open("exchange")
        self._to_dac(volts, "exchange")
        card = self._card
        enc, ao, counts, dac = self._enc_ch, self._ao_ch, self._counts, self._dac
        self._timed("HIL.read_write",
                    f"encoders {list(self.encoder_channels)} in, analog "
                    f"{list(self.analog_channels)} "
                    f"out DAC {dac.tolist()} V",
                    lambda: card.read_write(None, 0, enc, 2, None, 0, None, 0,
                                            ao, 2, None, 0, None, 0, None, 0,
                                            None, counts, None, None,
                                            dac, None, None, None))
        self._written()
        return counts * self._rad_per_count

    def zero_encoders(self) -> None:
        """Set both encoder counters to 0 (the current pose becomes (0, 0) rad)."""
        self._require_open("zero_encoders")
        card = self._card
        self._call("HIL.set_encoder_counts", f"channels {list(self.encoder_channels)}, 0",
                   lambda: card.set_encoder_counts(self._enc_ch, 2, self._zeros_i32))

    def arm_watchdog(self, timeout_s: float) -> None:
        """(Re-)arm the card watchdog: 0 V expiration state, then start(timeout_s).

        Also the way back after an expiry: it stops the watchdog, clears the
        card's protected "expired" state and starts it again.
        """
        super().arm_watchdog(timeout_s)
        self._require_open("arm_watchdog")
        card = self._card
        if self._watchdog_running:
            self._call("HIL.watchdog_stop", "", card.watchdog_stop)
            self._watchdog_running = False
        # ask the card too: an expiry may first show as a failed write, not in reload
        if self._watchdog_expired or self._call("HIL.watchdog_is_expired", "",
                                                card.watchdog_is_expired):
            self._call("HIL.watchdog_clear", "", card.watchdog_clear)
            self._watchdog_expired = False
        self._start_watchdog(float(timeout_s))
        self.watchdog_timeout = float(timeout_s)

    def disarm_watchdog(self) -> None:
        """Stop the card watchdog (an expired state stays until :meth:`arm_watchdog` clears it)."""
        self._require_open("disarm_watchdog")
        if self._watchdog_running:
            self._call("HIL.watchdog_stop", "", self._card.watchdog_stop)
            self._watchdog_running = False

    def kick_watchdog(self) -> None:
        """Reload the card watchdog; call once per tick.

        Raises :class:`BackendError` if the watchdog had already expired (the
        card has set 0 V and refuses writes until :meth:`arm_watchdog`).
        """
        self._require_open("kick_watchdog")
        if not self._watchdog_running:
            return
        card = self._card
        reloaded = self._timed("HIL.watchdog_reload", "", card.watchdog_reload)
        if not reloaded:
            self._watchdog_expired = True
            raise BackendError(
                f"the watchdog of {self._where()} expired (not reloaded within "
                f"{self.watchdog_timeout} s): the card set the outputs to 0 V and blocks writes "
                "until the watchdog is re-armed",
                call="HIL.watchdog_reload",
            )

    def diagnostics(self) -> Dict[str, Any]:
        """Return the card's per-tick I/O cost.

        Per call, median / p99 / max in us over the last calls, and the total number of card calls
        (the driver divides by its ticks).
        """
        out: Dict[str, Any] = {"io_calls": self.io_calls, "dac_clamped": self.dac_clamped,
                               "amplifier_gain": self.amplifier_gain,
                               "voltage_signs": list(self.voltage_signs),
                               "encoder_signs": list(self.encoder_signs),
                               "stale_watchdog": self.stale_watchdog}
        out.update(self._io_times.statistics())
        return out


