"""What the Quanser backend needs of Quanser's Python HIL API.

Its constants, its error text, the opening of a card, the checks of the channel and sign arguments,
and the timing of the per-tick card calls, for :mod:`pantograph_driver.quanser_backend`.
Units: V, s.

The vendor module ``quanser.hardware`` ships with the Quanser SDK and is not on
PyPI (the Q2-USB is supported by the SDK for Windows and by QUARC; the SDK for
Linux supports other Quanser devices, not the Q2-USB); it is imported lazily
inside :meth:`QuanserBackend.open`, so this module imports (and its tests run)
without it. Nothing here is specific to an operating system.

Vendor API used, with the documented signatures (Quanser "Python HIL API",
https://docs.quanser.com/quarc/documentation/python/hardware/; the same text is
in the docstrings of the SDK's ``quanser/hardware/hil.py``, which passes the
arrays to C through ``cffi.from_buffer``, so the dtypes below matter: a wrong
dtype is silently reinterpreted, not converted)::

    card = HIL()                                    # then
    card.open(card_type: str, card_identifier: str)
    card.write_analog(channels uint32[], num_channels, buffer float64[])
    card.read_encoder(channels uint32[], num_channels, buffer int32[])
    card.read_write(ai_ch, n, enc_ch uint32[], n, di_ch, n, oi_ch, n,
                    ao_ch uint32[], n, pwm_ch, n, do_ch, n, oo_ch, n,
                    ai_buf, enc_buf int32[], di_buf, oi_buf,
                    ao_buf float64[], pwm_buf, do_buf, oo_buf)  # unused: None, 0 / None
    card.set_encoder_counts(channels uint32[], num_channels, buffer int32[])
    card.set_encoder_quadrature_mode(channels uint32[], num_channels,
                                     modes int32[] of EncoderQuadratureMode)
    card.watchdog_set_analog_expiration_state(channels uint32[], num_channels,
                                              voltages float64[])
    card.watchdog_start(timeout: float seconds)
    card.watchdog_reload() -> bool   # False if it had already expired
    card.watchdog_is_expired() -> bool
    card.watchdog_clear()            # leave the "expired" protected state
    card.watchdog_stop()             # does not clear an expired state
    card.close()
    HILError(code).get_error_message()   # every call raises HILError on failure
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Any, Callable, Deque, Dict, Optional, Sequence, Tuple

import numpy as np

from .backend import BackendError

__all__ = ["AMPLIFIER_GAIN_HELP", "CallTimes", "HARD_MOTOR_VOLTAGE_LIMIT",
           "NOT_VERIFIED_ON_HARDWARE",
           "QERR_HIL_WATCHDOG_CLEAR", "STOCK_VOLTAGE_SIGNS", "import_hil", "open_card"]

#: The motors' rated input range (report §4.3: |V| <= 10 V). The backend never
#: sends more than this to the motor, whatever the driver asks.
HARD_MOTOR_VOLTAGE_LIMIT = 10.0
#: Q2-USB analog outputs are +/-10 V.
_DAC_RANGE = 10.0
#: hil.h: ENCODER_QUADRATURE_4X = 4 (used if the SDK does not export the enum).
_QUADRATURE_4X = 4

#: quanser.common.ErrorCode.HIL_WATCHDOG_CLEAR (the API returns it negated): what
#: ``watchdog_clear`` gives on a card whose watchdog had not expired; QUARC's generated
#: start-up code ignores exactly it (``result != -QERR_HIL_WATCHDOG_CLEAR``).
QERR_HIL_WATCHDOG_CLEAR = 599
#: voltage_signs that make K > 0 on a stock SRV02 with encoder_signs (1, 1) (module doc).
STOCK_VOLTAGE_SIGNS: Tuple[float, float] = (-1.0, -1.0)
#: What to tell a user who has not set the gain.
AMPLIFIER_GAIN_HELP = (
    "set quanser.amplifier_gain to the position of the VoltPAQ amplifier's gain switch [V/V] "
    "(Quanser's SRV02 setup uses 1: K_AMP = 1; check the switch on the front panel), e.g. "
    "--ros-args -p quanser.amplifier_gain:=1.0; the sign check (driver --check-signs) estimates it"
)
#: I/O calls timed for diagnostics (the last this many of each kind).
_IO_WINDOW = 2000

#: For the README: what the fake cannot prove.
NOT_VERIFIED_ON_HARDWARE: Tuple[str, ...] = (
    "that the Q2-USB accepts watchdog_set_analog_expiration_state(0 V) and really drives 0 V on "
    "expiry",
    "the error code a write gets after the watchdog expired, and that watchdog_clear on a card "
    "that had "
    "not expired gives -QERR_HIL_WATCHDOG_CLEAR (what QUARC's generated code ignores)",
    "the sign of each encoder and of each motor on the real wiring (the driver's --check-signs "
    "measures it)",
    "the exact vendor error codes/messages for an unplugged card",
    "the time of read_write and watchdog_reload over USB at 1 kHz (measured on /diagnostics as "
    "backend.*)",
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
    if len(values) != 2 or any(c < 0 for c in values) or any(c != float(o) for c,
                                                             o in zip(values, channels)):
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
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if upper is not None and value > upper:
        raise ValueError(f"{name} must be <= {upper}, got {value!r}")
    return float(value)



def _numeric(volts: Any) -> bool:
    """Tell whether ``volts`` can be read as a float array without raising.

    Strings and None cannot.
    """
    try:
        np.asarray(volts, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return True


def import_hil() -> Tuple[type, type, int]:
    """(HIL, HILError, the X4 quadrature mode) of the SDK; BackendError if it is missing."""
    try:
        from quanser.hardware import HIL, HILError  # type: ignore[import-not-found]
    except ImportError as exc:
        raise BackendError(
            "Quanser SDK (quanser.hardware) is not installed: "
            f"{exc}. Install the Quanser SDK and its Python packages "
            "(the Q2-USB needs the Quanser SDK for Windows or QUARC: "
            "https://github.com/quanser/quanser_sdk_win64), "
            "or run the simulator instead (ros2 run pantograph_sim simulator).",
            call="import quanser.hardware",
        ) from exc
    try:
        from quanser.hardware import EncoderQuadratureMode  # type: ignore[import-not-found]

        x4 = int(EncoderQuadratureMode.X4)
    except (ImportError, AttributeError):
        x4 = _QUADRATURE_4X
    return HIL, HILError, x4


def open_card(hil: type, hil_error: type, board_type: str, board_identifier: str) -> Any:
    """Open the card ``board_type`` ``board_identifier``; BackendError if it cannot be."""
    card = hil()
    try:
        card.open(board_type, board_identifier)
    except hil_error as exc:
        message, code = _vendor_text(exc)
        code_txt = f", error code {code}" if code is not None else ""
        raise BackendError(
            f"HIL.open({board_type!r}, {board_identifier!r}) failed: {message}{code_txt}. "
            "Is the card plugged in and powered, and is the Quanser driver/runtime installed?",
            call="HIL.open",
            vendor_message=message,
            error_code=code,
        ) from exc
    return card


class CallTimes:
    """Durations [s] of the per-tick card calls, by call.

    The last :data:`_IO_WINDOW` of each, and the number of calls.
    """

    def __init__(self) -> None:
        self.times: Dict[str, Deque[float]] = {}
        self.calls = 0

    def timed(self, call: str, fn: Callable[[], Any]) -> Any:
        """``fn()``, its duration kept under ``call``."""
        start = time.perf_counter()
        try:
            return fn()
        finally:
            times = self.times.get(call)
            if times is None:
                times = self.times[call] = deque(maxlen=_IO_WINDOW)
            times.append(time.perf_counter() - start)
            self.calls += 1

    def statistics(self) -> Dict[str, float]:
        """Per call, median / p99 / max in us as ``io_<call>_us_median`` etc."""
        out: Dict[str, float] = {}
        for call, times in self.times.items():
            if not times:
                continue
            a = np.fromiter(times, dtype=float) * 1e6
            key = call.replace("HIL.", "io_")
            out[f"{key}_us_median"] = round(float(np.median(a)), 1)
            out[f"{key}_us_p99"] = round(float(np.percentile(a, 99)), 1)
            out[f"{key}_us_max"] = round(float(a.max()), 1)
        return out
