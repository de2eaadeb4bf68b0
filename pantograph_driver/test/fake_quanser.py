"""Recording fake of Quanser's ``quanser.hardware`` Python HIL API, for tests only.

The Q2-USB card is absent on the development machines, so this is the one place
where a fake is right. It follows the documented API
(https://docs.quanser.com/quarc/documentation/python/hardware/ and the SDK's
``hil.py`` docstrings): ``HIL(card_type=None, card_identifier=None)``, ``open``,
``close``, ``read_encoder``, ``write_analog``, ``set_encoder_counts``,
``set_encoder_quadrature_mode``, ``watchdog_set_analog_expiration_state``,
``watchdog_start``, ``watchdog_reload``, ``watchdog_clear``, ``watchdog_stop``;
``HILError(...).get_error_message()``; ``EncoderQuadratureMode``.

It is strict where the real binding is dangerous: the SDK hands arrays to C via
``cffi.from_buffer``, which reinterprets the bytes of a wrongly typed array
instead of converting it, so the fake raises ``TypeError`` unless channels are
uint32, counts int32, voltages float64 and modes int32, and ``num_channels``
matches the arrays.

Error codes are the SDK's own (``quanser.common.ErrorCode`` in
``quanser/common/enumerations.py``; the C API returns ``-QERR_<NAME>`` and the
Python binding raises ``HILError(result)`` with that negative number, so
``error_code`` is negative), with the SDK's own message text. Two are not in the
SDK's table and are marked ``FAKE_ONLY_``: an injected failure, and the refusal of
a write after the watchdog expired (the HIL documentation says such a write "will
not succeed until the software has ... cleared the watchdog mode", but names no
code; the fake's number is outside the table so that no test can come to depend
on a meaning it does not have).

Watchdog semantics (Python HIL API docstrings of ``watchdog_*`` and the HIL C
API's "Watchdog" page): once expired, the card has set the expiration states and
refuses output writes (``write_analog``, ``read_write``) until ``watchdog_clear``;
``watchdog_stop`` does not clear that state; ``watchdog_reload`` returns False
after an expiry. The expired state belongs to the card, so it survives
``close()`` and a new ``open()`` (a process that crashed leaves it behind).
``watchdog_clear`` on a card whose watchdog has not expired fails with
``-QERR_HIL_WATCHDOG_CLEAR`` (599): QUARC's generated start-up code calls
``hil_watchdog_clear`` and ignores exactly that code
(``if (result < 0 && result != -QERR_HIL_WATCHDOG_CLEAR)``).

Optional motors (:meth:`FakeBoard.attach_motors`): each encoder then follows its
analog output through an integrator with a dead zone (speed = K * amplifier gain *
(DAC volts less the dead zone)), advanced by :meth:`FakeBoard.advance` on the
fake's own clock (``board.time``), so a bench check can be tested without waiting.

Usage::

    board = FakeBoard()
    install(monkeypatch, board)     # puts quanser / quanser.hardware in sys.modules
    ...                             # code under test does `from quanser.hardware import HIL`
    board.calls                     # [("open", {...}), ("write_analog", {...}), ...]
"""

from __future__ import annotations

import array
import math
import sys
import types
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

# quanser.common.ErrorCode values (positive in the table; the API reports them negated).
QERR_OUT_OF_RANGE = 3                 # "A value is outside the valid range."
QERR_INVALID_ARGUMENT = 4             # "One of the arguments is invalid."
QERR_INVALID_CARD_HANDLE = 88         # "The given t_card handle is not a valid card. ..."
# "An operating system specific kernel-level driver for the specified card could not be found. ..."
QERR_BOARD_NOT_FOUND = 108
# "The hil_watchdog_clear function is not supported by this particular card."
QERR_HIL_WATCHDOG_CLEAR = 599
QERR_DEVICE_NOT_CONNECTED = 1029      # "The device is not connected. ..."
QERR_BOARD_ALREADY_OPEN = 1073        # "The HIL board is already opened by another process. ..."

ERR_CARD_NOT_FOUND = -QERR_BOARD_NOT_FOUND
ERR_INVALID_CARD_HANDLE = -QERR_INVALID_CARD_HANDLE
ERR_DEVICE_REMOVED = -QERR_DEVICE_NOT_CONNECTED
ERR_WATCHDOG_NOT_EXPIRED = -QERR_HIL_WATCHDOG_CLEAR
ERR_OUT_OF_RANGE = -QERR_OUT_OF_RANGE
ERR_INVALID_ARGUMENT = -QERR_INVALID_ARGUMENT
#: Not in the SDK's table (see the module docstring).
FAKE_ONLY_WRITE_AFTER_EXPIRY = -100001
FAKE_ONLY_INJECTED = -100002
ERR_INJECTED = FAKE_ONLY_INJECTED
ERR_WATCHDOG_EXPIRED = FAKE_ONLY_WRITE_AFTER_EXPIRY

MESSAGES = {
    ERR_CARD_NOT_FOUND: "An operating system specific kernel-level driver for the specified card "
                        "could not be found. "
                        "The card or driver may not be installed.",
    ERR_INVALID_CARD_HANDLE: "The given t_card handle is not a valid card.",
    ERR_DEVICE_REMOVED: "The device is not connected. If the device was connected then somehow "
                        "that connection "
                        "has been lost.",
    ERR_WATCHDOG_NOT_EXPIRED: "The hil_watchdog_clear function is not supported by this "
                              "particular card.",
    ERR_OUT_OF_RANGE: "A value is outside the valid range.",
    ERR_INVALID_ARGUMENT: "One of the arguments is invalid.",
    FAKE_ONLY_WRITE_AFTER_EXPIRY: "fake HIL: the watchdog expired; outputs are refused until "
                                  "watchdog_clear.",
    FAKE_ONLY_INJECTED: "Injected failure.",
}


class HILError(Exception):
    """Fake of quanser.hardware.HILError: a (negative) code and ``get_error_message()``."""

    def __init__(self, error_code: int, message: Optional[str] = None) -> None:
        self.error_code = error_code
        self._message = message if message is not None else MESSAGES.get(error_code, "HIL error "
                                                                                     f"{error_code}")
        super().__init__(self._message)

    def get_error_message(self) -> str:
        return self._message


class EncoderQuadratureMode:
    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


class Clock:
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0


_KIND = {"uint32": ("I", np.uint32), "int32": ("i", np.int32), "float64": ("d", np.float64)}


def _as_list(name: str, buf: Any, kind: str) -> List[Any]:
    typecode, dtype = _KIND[kind]
    if isinstance(buf, np.ndarray):
        if buf.dtype != dtype:
            raise TypeError(f"fake HIL: {name} must be a {kind} buffer, got numpy {buf.dtype}")
        if not buf.flags.c_contiguous:
            raise TypeError(f"fake HIL: {name} must be contiguous")
        return buf.tolist()
    if isinstance(buf, array.array):
        if buf.typecode != typecode:
            raise TypeError(f"fake HIL: {name} must be array('{typecode}'), got "
                            f"array('{buf.typecode}')")
        return buf.tolist()
    raise TypeError(f"fake HIL: {name} must be a numpy array or array.array buffer, got "
                    f"{type(buf).__name__}")


class FakeBoard:
    """The simulated card plus the call log, shared by every ``HIL`` object."""

    def __init__(self, card_type: str = "q2_usb", card_identifier: str = "0",
                 num_encoders: int = 2, num_analog: int = 2) -> None:
        self.card_type = card_type
        self.card_identifier = card_identifier
        self.present = True
        self.unplugged = False
        self.is_open = False
        self.counts = [0] * num_encoders
        self.quadrature = [None] * num_encoders
        self.analog = [0.0] * num_analog
        self.expiration_state: Dict[int, float] = {}
        self.watchdog_timeout: Optional[float] = None
        self.watchdog_running = False
        self.watchdog_expired = False
        self.calls: List[Tuple[str, Dict[str, Any]]] = []
        self._failures: Dict[str, List[Any]] = {}
        self.open_count = 0
        self.close_count = 0
        #: the fake's clock [s], advanced only by advance()
        self.time = 0.0
        self._motors: Optional[Dict[str, Any]] = None

    # --- test controls -------------------------------------------------- #
    def fail(self, method: str, times: Optional[int] = 1, code: int = ERR_INJECTED,
             message: Optional[str] = None) -> None:
        """Make ``method`` raise HILError the next ``times`` calls (None = always)."""
        self._failures[method] = [times, code, message]

    def unplug(self) -> None:
        """Every later call fails as if the USB cable were pulled."""
        self.unplugged = True

    def expire_watchdog(self) -> None:
        """Set what the card does when the watchdog times out."""
        if not self.watchdog_running:
            raise AssertionError("fake: watchdog not running")
        self.watchdog_expired = True
        for ch, value in self.expiration_state.items():
            self.analog[ch] = value

    def crashed_process_left_expired_watchdog(self) -> None:
        """Put the card in the state it is in after a process died with its watchdog armed.

        Expired, outputs at the expiration state (0 V), the handle gone.
        """
        self.expiration_state = {ch: 0.0 for ch in range(len(self.analog))}
        self.watchdog_running = True
        self.expire_watchdog()
        self.is_open = False

    def attach_motors(self, speed_per_dac_volt: Sequence[float],
                      dead_zone_dac: Sequence[float] = (0.0, 0.0),
                      counts_per_rev: int = 4096) -> None:
        """Make encoder j move with the DAC voltage on analog channel j.

        At ``speed_per_dac_volt[j]`` rad/s per DAC volt beyond ``dead_zone_dac[j]`` (the sign says
        which way: Quanser's SRV02 example implies negative, a positive voltage decreasing the
        count). Advanced by :meth:`advance`.
        """
        self._motors = {"k": [float(v) for v in speed_per_dac_volt],
                        "dz": [float(v) for v in dead_zone_dac],
                        "cpr": int(counts_per_rev),
                        "angle": [c * 2 * math.pi / counts_per_rev for c in self.counts]}

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass on the fake's clock (the motors move under the held outputs)."""
        self.time += dt
        if self._motors is None:
            return
        m = self._motors
        for j, (k, dz) in enumerate(zip(m["k"], m["dz"])):
            v = self.analog[j]
            drive = math.copysign(max(abs(v) - dz, 0.0), v)
            m["angle"][j] += k * drive * dt
            self.counts[j] = int(math.floor(m["angle"][j] * m["cpr"] / (2 * math.pi)))

    def names(self) -> List[str]:
        return [name for name, _ in self.calls]

    def writes(self) -> List[List[float]]:
        """Every analog buffer written (write_analog and read_write), in order."""
        return [args["buffer"] for name,
                args in self.calls if name in ("write_analog", "read_write")]

    # --- internals ------------------------------------------------------ #
    def _enter(self, name: str, **args: Any) -> None:
        self.calls.append((name, args))
        if self.unplugged:
            raise HILError(ERR_DEVICE_REMOVED)
        entry = self._failures.get(name)
        if entry is not None:
            times, code, message = entry
            if times is not None:
                entry[0] -= 1
                if entry[0] <= 0:
                    del self._failures[name]
            raise HILError(code, message)

    def _set_counts(self, channels: List[int], values: List[int]) -> None:
        for c, value in zip(channels, values):
            self.counts[c] = value
            if self._motors is not None and c < len(self._motors["angle"]):
                self._motors["angle"][c] = value * 2 * math.pi / self._motors["cpr"]


def _channels_and_buffer(name: str, channels: Any, num_channels: Any, buffer: Any,
                         kind: str, limit: int) -> Tuple[List[int], List[Any]]:
    ch = _as_list("channels", channels, "uint32")
    buf = _as_list(name, buffer, kind)
    if not isinstance(num_channels, (int, np.integer)) or isinstance(num_channels, bool):
        raise TypeError(f"fake HIL: num_channels must be an int, got {num_channels!r}")
    if num_channels != len(ch) or len(buf) != num_channels:
        raise TypeError(f"fake HIL: num_channels={num_channels} but {len(ch)} channels and "
                        f"{len(buf)} values")
    if any(c >= limit for c in ch):
        raise HILError(ERR_OUT_OF_RANGE,
                       f"{MESSAGES[ERR_OUT_OF_RANGE]} (fake HIL: channel in {ch})")
    return ch, buf


def _none_pair(name: str, channels: Any, num: Any, buffer: Any) -> None:
    if channels is not None or buffer is not None or num != 0:
        raise TypeError(f"fake HIL: read_write: the fake supports no {name} channels (None, 0, "
                        "None expected)")


def make_hil_class(board: FakeBoard) -> type:
    """Return a ``HIL`` class bound to ``board``."""

    class HIL:
        INFINITE = -1

        def __init__(self, card_type: Optional[str] = None,
                     card_identifier: Optional[str] = None) -> None:
            self._card = None
            if card_type is not None or card_identifier is not None:
                self.open(card_type, card_identifier)

        def _need_card(self) -> None:
            if self._card is None:
                raise HILError(ERR_INVALID_CARD_HANDLE)

        def open(self, card_type: str, card_identifier: str) -> None:
            board._enter("open", card_type=card_type, card_identifier=card_identifier)
            if not board.present or card_type != board.card_type \
                    or card_identifier != board.card_identifier:
                raise HILError(ERR_CARD_NOT_FOUND)
            self._card = object()
            board.is_open = True
            board.open_count += 1

        def close(self) -> None:
            if self._card is None:
                return
            board._enter("close")
            self._card = None
            board.is_open = False
            board.close_count += 1
            if not board.watchdog_expired:
                board.watchdog_running = False

        def is_valid(self) -> bool:
            return self._card is not None

        def _take(self, call: str, what: str, channels: Any, num_channels: Any, values: Any,
                  dtype: str, size: int, record: bool = True) -> tuple:
            """Check and record the channel arguments of ``call``; the card must be open."""
            ch, buf = _channels_and_buffer(what, channels, num_channels, values, dtype, size)
            board._enter(call, channels=ch, **({what: buf} if record else {}))
            self._need_card()
            return ch, buf

        def read_encoder(self, channels: Any, num_channels: int, buffer: Any) -> None:
            ch, _ = self._take("read_encoder", "buffer", channels, num_channels, buffer, "int32",
                               len(board.counts), record=False)
            for i, c in enumerate(ch):
                buffer[i] = board.counts[c]

        def set_encoder_counts(self, channels: Any, num_channels: int, buffer: Any) -> None:
            ch, buf = self._take("set_encoder_counts", "buffer", channels, num_channels, buffer,
                                 "int32", len(board.counts))
            board._set_counts(ch, buf)

        def set_encoder_quadrature_mode(self, channels: Any, num_channels: int,
                                        modes: Any) -> None:
            ch, buf = self._take("set_encoder_quadrature_mode", "modes", channels, num_channels,
                                 modes, "int32", len(board.counts))
            for c, mode in zip(ch, buf):
                if mode not in (0, 1, 2, 4):
                    raise HILError(ERR_INVALID_ARGUMENT)
                board.quadrature[c] = mode

        def _write(self, ch: List[int], buf: List[float]) -> None:
            if board.watchdog_expired:
                raise HILError(FAKE_ONLY_WRITE_AFTER_EXPIRY)
            for value in buf:
                if not math.isfinite(value) or abs(value) > 10.0:
                    raise HILError(ERR_OUT_OF_RANGE, f"{MESSAGES[ERR_OUT_OF_RANGE]} "
                                   f"(fake HIL: analog value {value})")
            for c, value in zip(ch, buf):
                board.analog[c] = value

        def write_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
            ch, buf = self._take("write_analog", "buffer", channels, num_channels, buffer,
                                 "float64", len(board.analog))
            self._write(ch, buf)

        def read_write(self,
                       analog_input_channels: Any, num_analog_input_channels: int,
                       encoder_input_channels: Any, num_encoder_input_channels: int,
                       digital_input_channels: Any, num_digital_input_channels: int,
                       other_input_channels: Any, num_other_input_channels: int,
                       analog_output_channels: Any, num_analog_output_channels: int,
                       pwm_output_channels: Any, num_pwm_output_channels: int,
                       digital_output_channels: Any, num_digital_output_channels: int,
                       other_output_channels: Any, num_other_output_channels: int,
                       analog_input_buffer: Any, encoder_input_buffer: Any,
                       digital_input_buffer: Any, other_input_buffer: Any,
                       analog_output_buffer: Any, pwm_output_buffer: Any,
                       digital_output_buffer: Any, other_output_buffer: Any) -> None:
            """hil.py's ``HIL.read_write``.

            24 arguments, channel arrays then buffers; unused kinds as (None, 0) and a None buffer.
            The fake supports encoder inputs and analog outputs; the read comes first, then the
            write (the SDK: "The write operation occurs immediately following the read operation").
            """
            given = locals()
            for kind in ("analog input", "digital input", "other input", "PWM output",
                         "digital output", "other output"):
                name = kind.lower().replace(" ", "_")
                _none_pair(kind, given[f"{name}_channels"], given[f"num_{name}_channels"],
                           given[f"{name}_buffer"])
            enc, _ = _channels_and_buffer("encoder_input_buffer", encoder_input_channels,
                                          num_encoder_input_channels,
                                          encoder_input_buffer, "int32", len(board.counts))
            ao, buf = _channels_and_buffer("analog_output_buffer", analog_output_channels,
                                           num_analog_output_channels,
                                           analog_output_buffer, "float64", len(board.analog))
            board._enter("read_write", channels=ao, buffer=buf, encoder_channels=enc)
            self._need_card()
            for i, c in enumerate(enc):
                encoder_input_buffer[i] = board.counts[c]
            self._write(ao, buf)

        def watchdog_set_analog_expiration_state(self, channels: Any, num_channels: int,
                                                 voltages: Any) -> None:
            ch, buf = self._take("watchdog_set_analog_expiration_state", "voltages", channels,
                                 num_channels, voltages, "float64", len(board.analog))
            board.expiration_state.update(zip(ch, buf))

        def watchdog_start(self, timeout: float) -> None:
            board._enter("watchdog_start", timeout=timeout)
            self._need_card()
            if not isinstance(timeout, float) or not timeout > 0:
                raise TypeError("fake HIL: watchdog timeout must be a positive float, got "
                                f"{timeout!r}")
            board.watchdog_timeout = timeout
            board.watchdog_running = True

        def watchdog_reload(self) -> bool:
            board._enter("watchdog_reload")
            self._need_card()
            return not board.watchdog_expired

        def watchdog_is_expired(self) -> bool:
            board._enter("watchdog_is_expired")
            self._need_card()
            return board.watchdog_expired

        def watchdog_clear(self) -> None:
            board._enter("watchdog_clear")
            self._need_card()
            if not board.watchdog_expired:
                raise HILError(ERR_WATCHDOG_NOT_EXPIRED)
            board.watchdog_expired = False

        def watchdog_stop(self) -> None:
            board._enter("watchdog_stop")
            self._need_card()
            board.watchdog_running = False  # an expired state stays until watchdog_clear

    return HIL


def make_modules(board: FakeBoard) -> Tuple[types.ModuleType, types.ModuleType]:
    """(quanser, quanser.hardware) module objects wired to ``board``."""
    pkg = types.ModuleType("quanser")
    pkg.__path__ = []  # mark as a package
    hw = types.ModuleType("quanser.hardware")
    hw.HIL = make_hil_class(board)
    hw.HILError = HILError
    hw.EncoderQuadratureMode = EncoderQuadratureMode
    hw.Clock = Clock
    pkg.hardware = hw
    return pkg, hw


def install(monkeypatch: Any, board: FakeBoard) -> types.ModuleType:
    """Inject the fake into ``sys.modules`` for one test (undone by monkeypatch)."""
    pkg, hw = make_modules(board)
    monkeypatch.setitem(sys.modules, "quanser", pkg)
    monkeypatch.setitem(sys.modules, "quanser.hardware", hw)
    return hw
