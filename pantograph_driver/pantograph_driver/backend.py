"""Servo backend interface and factory (DESIGN §2, §3).

The servo driver node owns the loop clock and talks to exactly one backend, registered
through the ``pantograph.backends`` entry points: the Quanser Q2-USB card (``quanser``)
here, a simulated plant from the package that provides it. Each implements
:class:`ServoBackend`, so topics, services, parameters and the
safety layer are identical and the rest of the stack cannot tell them apart.

Units are SI: angles in rad, voltages in V (at the motor, i.e. after the
amplifier), time in s. Joint order is always ``(servo_a, servo_b)``.

No ROS import here: this is the pure core the node is built on.
"""

from __future__ import annotations

import abc
import importlib
import inspect
import math
from importlib.metadata import entry_points
from typing import Any, Dict, Optional, Tuple, Type, Union

import numpy as np

__all__ = [
    "BackendError",
    "ServoBackend",
    "JOINT_NAMES",
    "available_backends",
    "register_backend",
    "make_backend",
]

#: Joint names in the order every backend uses (DESIGN §4).
JOINT_NAMES: Tuple[str, str] = ("servo_a", "servo_b")


class BackendError(RuntimeError):
    """A backend could not do what was asked (missing SDK, card error, ...).

    The driver node turns this into a FAULT (outputs to 0 V) or, at start-up,
    into a clear message and a non-zero exit.

    Attributes
    ----------
    call:
        The operation that failed (e.g. ``"HIL.read_encoder"``), if known.
    vendor_message:
        The vendor's own error text, if any.
    error_code:
        The vendor's numeric error code, if any.
    """

    def __init__(
        self,
        message: str,
        *,
        call: Optional[str] = None,
        vendor_message: Optional[str] = None,
        error_code: Optional[int] = None,
    ) -> None:
        super().__init__(message)
        self.call = call
        self.vendor_message = vendor_message
        self.error_code = error_code


class ServoBackend(abc.ABC):
    """Servo I/O for the two pantograph motors.

    Life cycle: ``open()`` -> per tick ``write_voltages()`` / ``advance(dt)`` /
    ``read_positions()`` (and ``kick_watchdog()``) -> ``close()``. A backend may
    also be used as a context manager (``with backend: ...``), which closes it
    (0 V first) on any exit.

    Implementations must:

    * never raise anything but :class:`BackendError` for device/plant failures
      (``ValueError`` for bad arguments);
    * make ``close()`` idempotent and write 0 V before releasing the device;
    * keep ``read_positions()`` and ``write_voltages()`` cheap (called at up to
      1 kHz).
    """

    #: Short backend name ("quanser", ...), used in diagnostics.
    name: str = "abstract"
    #: True if :meth:`arm_watchdog` / :meth:`kick_watchdog` do something real.
    supports_watchdog: bool = False
    #: Joint names in the order of every array this backend takes or returns.
    joint_names: Tuple[str, str] = JOINT_NAMES
    #: True if :meth:`exchange` writes and reads in one device call (the driver then writes the
    #: voltage decided on the previous read and checks the new pose right after; see
    #: :meth:`exchange`). False: the driver reads, decides, then writes, as a simulated plant
    #: needs.
    combined_io: bool = False
    #: True if the backend's time is its own: :meth:`advance` integrates a model, which moves
    #: only when advanced (a late real-time tick advances it once per period that passed).
    simulated: bool = False
    #: Constructor arguments without a default that the driver must still declare as parameters
    #: (``<backend>.<name>``), with their type: a required choice of the user (no silent default).
    required_parameters: Dict[str, type] = {}

    @abc.abstractmethod
    def open(self) -> None:
        """Acquire the device / build the plant. Raises :class:`BackendError`."""

    @abc.abstractmethod
    def close(self) -> None:
        """Set the outputs to 0 V, then release the device. Idempotent."""

    @abc.abstractmethod
    def read_positions(self) -> np.ndarray:
        """Joint angles (servo_a, servo_b) in rad, shape (2,), float64."""

    @abc.abstractmethod
    def write_voltages(self, volts: np.ndarray) -> None:
        """Apply motor voltages in V, shape (2,).

        The driver's :class:`~pantograph_driver.safety.SafetyLayer` has already
        made them safe (finite, clamped, slew-limited); a backend may still
        apply its own hard bound as a last line of defence.
        """

    @abc.abstractmethod
    def zero_encoders(self) -> None:
        """Make the current pose read as (0, 0) rad."""

    def advance(self, dt: float) -> None:
        """Let one period of ``dt`` seconds pass.

        A simulated plant integrates its model over ``dt`` here (whatever the node's
        clock, once per plant period). On hardware time passes by
        itself, so the default does nothing beyond checking ``dt``.
        """
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"advance: dt must be a finite number > 0 s, got {dt!r}")

    def arm_watchdog(self, timeout_s: float) -> None:
        """Arm a device watchdog that sets 0 V if not kicked within ``timeout_s``.

        Default: no device watchdog (the driver's own command watchdog in the
        safety layer still applies). Check :attr:`supports_watchdog`.
        """
        if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s)
                and timeout_s > 0.0):
            raise ValueError("arm_watchdog: timeout_s must be a finite number > 0 s, got "
                             f"{timeout_s!r}")

    def kick_watchdog(self) -> None:
        """Reload the device watchdog (call once per tick). Default: no-op."""

    def disarm_watchdog(self) -> None:
        """Stop the device watchdog (it will not expire until armed again). Default: no-op."""

    def exchange(self, volts: np.ndarray) -> np.ndarray:
        """Write ``volts`` and read the joint angles, in one device call where :attr:`combined_io`.

        The write and the read happen together, so the voltage written cannot depend on the angles
        returned: the caller decides it on the previous read. Default: ``write_voltages`` then
        ``read_positions`` (two calls).
        """
        self.write_voltages(volts)
        return self.read_positions()

    def diagnostics(self) -> Dict[str, Any]:
        """Key/values for /diagnostics (e.g. the device's per-tick I/O cost). Default: none."""
        return {}

    # Context-manager sugar: ``with make_backend(name) as b: ...``
    def __enter__(self) -> "ServoBackend":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


# --------------------------------------------------------------------------- #
# Registry / factory
# --------------------------------------------------------------------------- #

#: The entry-point group through which packages register backends (our pluginlib): an entry
#: ``name = package.module:ClassName`` in a package's setup.py; the driver package registers
#: ``quanser``, other packages their own.
ENTRY_POINT_GROUP = "pantograph.backends"

# name -> "dotted.module:ClassName" (imported lazily) or an already imported class; filled from
# the installed entry points on first use, then by register_backend.
_REGISTRY: Dict[str, Union[str, Type[ServoBackend]]] = {}
_LOADED = False


def _registry() -> Dict[str, Union[str, Type[ServoBackend]]]:
    global _LOADED
    if not _LOADED:
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            _REGISTRY.setdefault(ep.name, ep.value)
        _LOADED = True
    return _REGISTRY


def available_backends() -> Tuple[str, ...]:
    """Names :func:`make_backend` accepts (their modules are not imported)."""
    return tuple(sorted(_registry()))


def register_backend(name: str, target: Union[str, Type[ServoBackend]]) -> None:
    """Register (or replace) a backend under ``name``.

    ``target`` is either ``"package.module:ClassName"`` (imported lazily by
    :func:`make_backend`) or a :class:`ServoBackend` subclass.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"register_backend: name must be a non-empty string, got {name!r}")
    if isinstance(target, str):
        if target.count(":") != 1 or not all(target.split(":")):
            raise ValueError(
                "register_backend: target must look like 'package.module:ClassName', got "
                f"{target!r}"
            )
    elif not (isinstance(target, type) and issubclass(target, ServoBackend)):
        raise ValueError(
            "register_backend: target must be a dotted path or a ServoBackend subclass, got "
            f"{target!r}"
        )
    _registry()[name] = target


def _resolve(name: str) -> Type[ServoBackend]:
    target = _registry()[name]
    if isinstance(target, type):
        return target
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:  # includes ModuleNotFoundError
        raise BackendError(
            f"backend {name!r} needs module {module_name!r}, which could not be imported "
            f"({type(exc).__name__}: {exc}). Is the package that provides it installed and "
            "sourced?",
            call=f"import {module_name}",
        ) from exc
    cls = getattr(module, class_name, None)
    if cls is None:
        raise BackendError(
            f"backend {name!r}: module {module_name!r} has no class {class_name!r}",
            call=f"import {module_name}",
        )
    if not (isinstance(cls, type) and issubclass(cls, ServoBackend)):
        raise BackendError(
            f"backend {name!r}: {module_name}.{class_name} is not a ServoBackend subclass",
            call=f"import {module_name}",
        )
    return cls


def make_backend(name: str, **params: Any) -> ServoBackend:
    """Build the backend called ``name`` with keyword ``params`` (not opened).

    The names are the installed ``pantograph.backends`` entry points (``quanser``
    from this package, the others from theirs) and those given to
    :func:`register_backend`. The implementation module is imported only here,
    so the driver package never needs another package or the Quanser SDK unless
    that backend is chosen.

    Raises
    ------
    ValueError
        Unknown ``name``, or ``params`` the backend's constructor does not take.
    BackendError
        The implementation module cannot be imported or is not a backend.
    """
    if name not in _registry():
        raise ValueError(
            f"unknown backend {name!r}; known backends: {', '.join(available_backends())}"
        )
    cls = _resolve(name)
    try:
        inspect.signature(cls).bind(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for backend {name!r}: {exc}") from exc
    return cls(**params)
