"""What the per-tick laws (controllers and observers) share, without ROS.

The switch of the compiled kernels (``_ccore``, the Python code being the reference), the joint
models argument (one :class:`~pantograph_control.model.ServoModel` or one per joint), and the
checks that turn both joints' (2,) inputs into Python floats. Units: rad, rad/s, V, s. Report
sections 5-6 (the laws that use them).
"""
from __future__ import annotations

import math
import os
from typing import Any, Callable, Sequence

import numpy as np

from .design_checks import DesignError
from .model import ServoModel

# the compiled per-tick kernels (_ccore.c), built by setup.py; the Python code is the reference
try:
    from . import _ccore
except ImportError:  # a source tree without the build: the reference only
    _ccore = None


def compiled_core_available() -> bool:
    """Tell whether the compiled observer/controller kernels are built and switched on.

    The environment switches them off: ``PANTOGRAPH_PURE_PYTHON_CORE=1`` selects the Python
    reference everywhere.
    """
    return _ccore is not None and os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") in ("", "0")


def _want_compiled(compiled: bool | None) -> bool:
    if compiled is None:
        return compiled_core_available()
    if compiled and _ccore is None:
        raise RuntimeError("the compiled core (pantograph_control._ccore) is not built")
    return bool(compiled)


def positive_number(name: str, value: Any, error: type[Exception] = ValueError, *,
                    kind: str = "a number", bound: str = "> 0",
                    shown: Callable[[Any], str] = repr) -> float:
    """Return ``value`` as a finite float > 0, or raise ``error`` naming ``name``.

    The message says "<name> must be <kind>, got <value!r>" when ``float`` refuses the value, and
    "<name> must be <bound>, got <shown(value)>" when it is not finite or not positive.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be {kind}, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise error(f"{name} must be {bound}, got {shown(value)}")
    return v


def as_joint_models(
        model: ServoModel | Sequence[ServoModel] | None) -> tuple[ServoModel, ServoModel]:
    """One model for both joints, or one per joint (A, B)."""
    if model is None:
        return ServoModel(), ServoModel()
    if isinstance(model, ServoModel):
        return model, model
    try:
        ms = tuple(model)
    except TypeError:
        raise DesignError("model must be a ServoModel or two of them, "
                          f"got {type(model).__name__}") from None
    if len(ms) != 2 or not all(isinstance(m, ServoModel) for m in ms):
        raise DesignError("model must be a ServoModel or a pair (joint A, joint B) of ServoModel")
    return ms[0], ms[1]



def _check_ts(ts: float) -> float:
    return positive_number("ts", ts, DesignError, kind="a number of seconds", bound="> 0 s",
                           shown=str)


def _vec2(name: str, value: Sequence[float]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (2,):
        if a.ndim == 0:
            a = np.full(2, float(a))
        else:
            raise ValueError(f"{name} must have shape (2,) (joint A, joint B), "
                             f"got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


#: Element types whose float() is exactly what storing them in a float64 array gives.
_PLAIN = frozenset((float, int, np.float64))



def stored_pair(buf: np.ndarray, val: Any) -> tuple[float, float] | None:
    """Store ``val`` into ``buf`` (2,) as numpy converts it and return it as two floats.

    A scalar fills both joints. Return None when ``val`` is not two numbers (the caller names the
    input in its error).
    """
    try:
        n = len(val)
    except TypeError:  # a scalar: the same value for both joints
        n = 2
    try:
        if n != 2:
            raise ValueError
        buf[:] = val
    except (TypeError, ValueError):
        return None
    return float(buf[0]), float(buf[1])


def _pair(buf: np.ndarray, name: str, val) -> tuple[float, float]:
    """One (2,) input of ``update`` as two Python floats (not checked for finiteness).

    Plain numbers take a fast path; anything else is stored into ``buf`` (2,) as numpy does it.
    Raises ValueError naming the input when it is not two numbers.
    """
    tv = type(val)
    if tv in _PLAIN:
        a = float(val)
        return a, a
    try:
        a, b = val.tolist() if tv is np.ndarray else val  # (iterating an ndarray is 10x slower)
    except (TypeError, ValueError):
        a = b = None
    if type(a) is float and type(b) is float:
        return a, b
    if type(a) in _PLAIN and type(b) in _PLAIN:
        return float(a), float(b)
    pair = stored_pair(buf, val)
    if pair is None:
        raise ValueError(f"{name} must have shape (2,) (joint A, joint B), got {val!r}")
    return pair


def _load2(buf: np.ndarray, measured_position: Sequence[float],
           applied_voltage: Sequence[float]) -> tuple[float, float, float, float]:
    """Return the two (2,) inputs of ``update`` as (y_A, y_B, u_A, u_B) floats, checked.

    Raises ValueError naming the bad input; the observer's state is not touched.
    """
    y0, y1 = _pair(buf, "measured_position", measured_position)
    u0, u1 = _pair(buf, "applied_voltage", applied_voltage)
    if not math.isfinite(y0 + y1 + u0 + u1):  # (a finite sum proves every value finite)
        if not (math.isfinite(y0) and math.isfinite(y1)):
            raise ValueError(f"measured_position must be finite, got {[y0, y1]}")
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise ValueError(f"applied_voltage must be finite, got {[u0, u1]}")
    return y0, y1, u0, u1
