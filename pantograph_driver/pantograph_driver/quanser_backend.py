"""Quanser Q2-USB backend through Quanser's Python HIL API (DESIGN §7; issue 4).

Hardware chain per servo (SRV02 + VoltPAQ-X2 amplifier + Q2-USB card):

* analog output channel -> amplifier (gain ``amplifier_gain`` V/V, 3 for the
  VoltPAQ-X2) -> motor. So DAC volts = motor volts / amplifier gain.
* quadrature encoder (1024 lines, X4 decoding -> 4096 counts/rev, report §4.1;
  one count = 0.0879 deg, DESIGN §5) -> encoder channel. rad = counts * 2 pi / 4096.

The vendor module ``quanser.hardware`` ships with the Quanser SDK and is not on
PyPI; it is imported lazily inside :meth:`QuanserBackend.open`, so this module
imports (and its tests run) without it.

Vendor API used, with the documented signatures (Quanser "Python HIL API",
https://docs.quanser.com/quarc/documentation/python/hardware/ -- pages
"Functions/Immediate IO/read_functions", ".../write_functions",
"Functions/Configuration", "Functions/Watchdog/watchdog.html"; the same text is
in the docstrings of the SDK's ``quanser/hardware/hil.py``, which passes the
arrays to C through ``cffi.from_buffer``, so the dtypes below matter: a wrong
dtype is silently reinterpreted, not converted)::

    card = HIL()                                    # then
    card.open(card_type: str, card_identifier: str)
    card.write_analog(channels uint32[], num_channels, buffer float64[])
    card.read_encoder(channels uint32[], num_channels, buffer int32[])
    card.set_encoder_counts(channels uint32[], num_channels, buffer int32[])
    card.set_encoder_quadrature_mode(channels uint32[], num_channels,
                                     modes int32[] of EncoderQuadratureMode)
    card.watchdog_set_analog_expiration_state(channels uint32[], num_channels,
                                              voltages float64[])
    card.watchdog_start(timeout: float seconds)
    card.watchdog_reload() -> bool   # False if it had already expired
    card.watchdog_clear()            # leave the "expired" protected state
    card.watchdog_stop()
    card.close()
    HILError(...).get_error_message()   # every call raises HILError on failure

Not run on hardware here (no card on the development machines): the whole
module is tested against a recording fake of the API above
(``test/fake_quanser.py``). What a bench session must still confirm is listed
in :data:`NOT_VERIFIED_ON_HARDWARE`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from .backend import BackendError, ServoBackend

__all__ = ["QuanserBackend", "NOT_VERIFIED_ON_HARDWARE", "HARD_MOTOR_VOLTAGE_LIMIT"]

#: The motors' rated input range (report §4.3: |V| <= 10 V). The backend never
#: sends more than this to the motor, whatever the driver asks.
HARD_MOTOR_VOLTAGE_LIMIT = 10.0
#: Q2-USB analog outputs are +/-10 V.
_DAC_RANGE = 10.0
#: hil.h: ENCODER_QUADRATURE_4X = 4 (used if the SDK does not export the enum).
_QUADRATURE_4X = 4

#: For the README: what the fake cannot prove.
NOT_VERIFIED_ON_HARDWARE: Tuple[str, ...] = (
    "that the Q2-USB accepts watchdog_set_analog_expiration_state(0 V) and really drives 0 V on expiry",
    "the sign of each encoder and of each motor (encoder_signs / voltage_signs) on the real wiring",
    "the exact vendor error codes/messages for an unplugged card",
    "read/write latency of the immediate I/O calls at 1 kHz over USB",
)


def _vendor_text(exc: BaseException) -> Tuple[str, Optional[int]]:
    """(message, code) from a HILError, robust to SDK versions."""
    message: Optional[str] = None
    getter = getattr(exc, "get_error_message", None)
    if callable(getter):
        try:
            message = str(getter())
        except Exception:  # a broken error object must not hide the original failure
            message = None
    if not message:
        message = str(exc) or type(exc).__name__
    code = getattr(exc, "error_code", None)
    try:
        code = int(code) if code is not None else None
    except (TypeError, ValueError):
        code = None
    return message, code


def _check_channels(name: str, channels: Sequence[int]) -> np.ndarray:
    try:
        values = [int(c) for c in channels]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be two non-negative integers, got {channels!r}") from exc
    if len(values) != 2 or any(c < 0 for c in values) or any(c != float(o) for c, o in zip(values, channels)):
        raise ValueError(f"{name} must be two non-negative integers, got {channels!r}")
    if values[0] == values[1]:
        raise ValueError(f"{name} must name two different channels, got {channels!r}")
    return np.array(values, dtype=np.uint32)


def _check_signs(name: str, signs: Sequence[float]) -> np.ndarray:
    try:
        values = [float(s) for s in signs]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be two values, each +1 or -1, got {signs!r}") from exc
    if len(values) != 2 or any(s not in (1.0, -1.0) for s in values):
        raise ValueError(f"{name} must be two values, each +1 or -1, got {signs!r}")
    return np.array(values, dtype=np.float64)


def _check_positive(name: str, value: float, upper: Optional[float] = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if upper is not None and value > upper:
        raise ValueError(f"{name} must be <= {upper}, got {value!r}")
    return float(value)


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
        Amplifier gain in V/V (VoltPAQ-X2: 3). DAC volts = motor volts / gain.
    encoder_signs, voltage_signs:
        +1/-1 per joint, to make positive angle and positive voltage agree with
        the kinematics' convention on the real wiring (K > 0 in every design).
    dac_limit:
        Clamp of the DAC output in V (card range +/-10 V).
    motor_voltage_limit:
        Last-line clamp of the motor voltage in V (<= 10 V). Together with
        ``dac_limit`` the DAC is clamped to ``min(dac_limit, motor_voltage_limit / gain)``.
    watchdog_timeout:
        Card watchdog timeout in s, armed by :meth:`open`; if the driver does
        not call :meth:`kick_watchdog` within it, the card sets 0 V itself.
    zero_on_open:
        Zero both encoders in :meth:`open` (the pose at start-up is (0, 0) rad).
    """

    name = "quanser"
    supports_watchdog = True

    def __init__(
        self,
        board_type: str = "q2_usb",
        board_identifier: str = "0",
        encoder_channels: Sequence[int] = (0, 1),
        analog_channels: Sequence[int] = (0, 1),
        counts_per_rev: int = 4096,
        amplifier_gain: float = 3.0,
        encoder_signs: Sequence[float] = (1, 1),
        dac_limit: float = 10.0,
        watchdog_timeout: float = 0.1,
        voltage_signs: Sequence[float] = (1, 1),
        motor_voltage_limit: float = HARD_MOTOR_VOLTAGE_LIMIT,
        zero_on_open: bool = True,
    ) -> None:
        if not isinstance(board_type, str) or not board_type:
            raise ValueError(f"board_type must be a non-empty string, got {board_type!r}")
        if not isinstance(board_identifier, str) or not board_identifier:
            raise ValueError(f"board_identifier must be a non-empty string, got {board_identifier!r}")
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, (int, np.integer)) or counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
        self.board_type = board_type
        self.board_identifier = board_identifier
        self._enc_ch = _check_channels("encoder_channels", encoder_channels)
        self._ao_ch = _check_channels("analog_channels", analog_channels)
        self.counts_per_rev = int(counts_per_rev)
        self.amplifier_gain = _check_positive("amplifier_gain", amplifier_gain)
        self._enc_sign = _check_signs("encoder_signs", encoder_signs)
        self._volt_sign = _check_signs("voltage_signs", voltage_signs)
        self.dac_limit = _check_positive("dac_limit", dac_limit, _DAC_RANGE)
        self.motor_voltage_limit = _check_positive(
            "motor_voltage_limit", motor_voltage_limit, HARD_MOTOR_VOLTAGE_LIMIT
        )
        self.watchdog_timeout = _check_positive("watchdog_timeout", watchdog_timeout)
        self.zero_on_open = bool(zero_on_open)

        #: Effective DAC clamp in V.
        self.dac_clamp = min(self.dac_limit, self.motor_voltage_limit / self.amplifier_gain)
        # rad per count, with the sign of each encoder folded in.
        self._rad_per_count = self._enc_sign * (2.0 * math.pi / self.counts_per_rev)
        # DAC volts per motor volt, with the sign of each motor folded in.
        self._dac_per_volt = self._volt_sign / self.amplifier_gain

        self._volt_per_dac = self._volt_sign * self.amplifier_gain

        # Preallocated buffers in the dtypes the C API expects (see module doc).
        self._counts = np.zeros(2, dtype=np.int32)
        self._dac = np.zeros(2, dtype=np.float64)
        self._zeros_f64 = np.zeros(2, dtype=np.float64)
        self._zeros_i32 = np.zeros(2, dtype=np.int32)

        self._card: Any = None
        self._hil_error: Tuple[type, ...] = ()
        self._watchdog_running = False
        self._watchdog_expired = False
        #: Motor volts and DAC volts last written (for diagnostics).
        self.last_motor_volts = np.zeros(2)
        self.last_dac_volts = np.zeros(2)
        #: Number of writes whose DAC value had to be clamped.
        self.dac_clamped = 0

    # ------------------------------------------------------------------ #
    @property
    def is_open(self) -> bool:
        return self._card is not None

    @property
    def encoder_channels(self) -> Tuple[int, int]:
        return tuple(int(c) for c in self._enc_ch)  # type: ignore[return-value]

    @property
    def analog_channels(self) -> Tuple[int, int]:
        return tuple(int(c) for c in self._ao_ch)  # type: ignore[return-value]

    def _where(self) -> str:
        return f"{self.board_type!r} board {self.board_identifier!r}"

    def _require_open(self, what: str) -> None:
        if self._card is None:
            raise BackendError(f"{what}: the Quanser card is not open (call open() first)", call=what)

    def _vendor_error(self, call: str, detail: str, exc: BaseException, extra: str = "") -> BackendError:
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

    # ------------------------------------------------------------------ #
    def open(self) -> None:
        """Open the card, 0 V, X4 quadrature, zero the encoders, arm the watchdog.

        Raises :class:`BackendError` if the SDK is missing, the card cannot be
        opened or configured. On a configuration failure the card is set to
        0 V and closed again. Calling ``open()`` on an open backend does nothing.
        """
        if self._card is not None:
            return
        try:
            from quanser.hardware import HIL, HILError  # type: ignore[import-not-found]
        except ImportError as exc:
            raise BackendError(
                "Quanser SDK (quanser.hardware) is not installed: "
                f"{exc}. Install the Quanser SDK and its Python packages "
                "(https://docs.quanser.com/quarc/documentation/python/installation.html), "
                "or run the driver with backend 'sim'.",
                call="import quanser.hardware",
            ) from exc
        try:
            from quanser.hardware import EncoderQuadratureMode  # type: ignore[import-not-found]

            x4 = int(EncoderQuadratureMode.X4)
        except (ImportError, AttributeError):
            x4 = _QUADRATURE_4X
        self._hil_error = (HILError,)

        card = HIL()
        try:
            card.open(self.board_type, self.board_identifier)
        except HILError as exc:
            message, code = _vendor_text(exc)
            code_txt = f", error code {code}" if code is not None else ""
            raise BackendError(
                f"HIL.open({self.board_type!r}, {self.board_identifier!r}) failed: {message}{code_txt}. "
                "Is the card plugged in and powered, and is the Quanser driver/runtime installed?",
                call="HIL.open",
                vendor_message=message,
                error_code=code,
            ) from exc
        self._card = card
        self._watchdog_running = False
        self._watchdog_expired = False
        ch = self.encoder_channels
        try:
            # Make sure the motors get 0 V before anything else (as the vendor's
            # SRV02 example does).
            self._call("HIL.write_analog", f"channels {list(self.analog_channels)}, 0 V",
                       lambda: card.write_analog(self._ao_ch, 2, self._zeros_f64))
            modes = np.array([x4, x4], dtype=np.int32)
            self._call("HIL.set_encoder_quadrature_mode", f"channels {list(ch)}, X4",
                       lambda: card.set_encoder_quadrature_mode(self._enc_ch, 2, modes))
            if self.zero_on_open:
                self._call("HIL.set_encoder_counts", f"channels {list(ch)}, 0",
                           lambda: card.set_encoder_counts(self._enc_ch, 2, self._zeros_i32))
            self._start_watchdog(self.watchdog_timeout)
        except BaseException:
            self._release_after_failure()
            raise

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
                   lambda: card.watchdog_set_analog_expiration_state(self._ao_ch, 2, self._zeros_f64))
        self._call("HIL.watchdog_start", f"timeout {timeout_s} s", lambda: card.watchdog_start(timeout_s))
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
        self._call("HIL.read_encoder", f"channels {list(self.encoder_channels)}",
                   lambda: card.read_encoder(self._enc_ch, 2, self._counts))
        return self._counts * self._rad_per_count

    def write_voltages(self, volts: np.ndarray) -> None:
        """Write motor volts: DAC = clamp(volts * sign / gain, +/- dac_clamp).

        Non-finite or wrongly sized input is a driver bug: the card gets 0 V and
        :class:`ValueError` is raised.
        """
        self._require_open("write_voltages")
        v = np.asarray(volts, dtype=np.float64)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            zero_failure = self._try_zero_outputs()
            note = "" if zero_failure is None else f" (and 0 V failed: {zero_failure})"
            raise ValueError(
                f"write_voltages: need 2 finite motor voltages in V, got {volts!r}; wrote 0 V instead{note}"
            )
        np.multiply(v, self._dac_per_volt, out=self._dac)
        if np.any(np.abs(self._dac) > self.dac_clamp):
            np.clip(self._dac, -self.dac_clamp, self.dac_clamp, out=self._dac)
            self.dac_clamped += 1
        card = self._card
        self._call("HIL.write_analog",
                   f"channels {list(self.analog_channels)}, DAC {self._dac.tolist()} V",
                   lambda: card.write_analog(self._ao_ch, 2, self._dac))
        np.copyto(self.last_dac_volts, self._dac)
        np.multiply(self._dac, self._volt_per_dac, out=self.last_motor_volts)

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
        # ask the card too: an expiry may first show as a failed write (error -1145), not in reload
        if self._watchdog_expired or self._call("HIL.watchdog_is_expired", "", card.watchdog_is_expired):
            self._call("HIL.watchdog_clear", "", card.watchdog_clear)
            self._watchdog_expired = False
        self._start_watchdog(float(timeout_s))
        self.watchdog_timeout = float(timeout_s)

    def kick_watchdog(self) -> None:
        """Reload the card watchdog; call once per tick.

        Raises :class:`BackendError` if the watchdog had already expired (the
        card has set 0 V and refuses writes until :meth:`arm_watchdog`).
        """
        self._require_open("kick_watchdog")
        if not self._watchdog_running:
            return
        card = self._card
        reloaded = self._call("HIL.watchdog_reload", "", card.watchdog_reload)
        if not reloaded:
            self._watchdog_expired = True
            raise BackendError(
                f"the watchdog of {self._where()} expired (not reloaded within "
                f"{self.watchdog_timeout} s): the card set the outputs to 0 V and blocks writes "
                "until the watchdog is re-armed",
                call="HIL.watchdog_reload",
            )
