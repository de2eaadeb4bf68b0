"""The checks shared by the controller and observer designs (:mod:`.joint_designs`).

The designs' error, numbers, pole sets, weight matrices, the model argument. Units: SI.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from pantograph_common.model import check_real
from pantograph_common.text import plain

from .model import ServoModel

# No python-control, scipy.signal or scipy.optimize here (the joint_designs docstring):
# importing this module and designing stay light.

__all__ = ["DesignError", "check_poles", "design_number"]


class DesignError(ValueError):
    """A design specification is invalid, or the resulting design is unusable.

    Unusable: unstable or non-finite.
    """



def design_number(name: str, value: Any, lo: float | None = None, lo_open: bool = False) -> float:
    """Return ``value`` as a finite float (>= or > ``lo`` when given).

    Else DesignError naming ``name`` (the model's ``check_real``, raised as the designs' error).
    """
    try:
        return check_real(name, value, low=lo, low_open=lo_open)
    except ValueError as exc:
        raise DesignError(str(exc)) from None


def _finite(name: str, value: Any) -> float:
    return design_number(name, value)


def gain_pair(name: str, value: Any, unit: str = "") -> np.ndarray:
    """Return two finite gains as a float array (shape (2,)).

    Else DesignError naming ``name`` (``unit``: e.g. `` [V/rad, V s/rad]``).
    """
    try:
        pair = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise DesignError(f"{name} must be 2 numbers{unit}, got {value!r}") from None
    if not np.all(np.isfinite(pair)):
        raise DesignError(f"{name} must be finite, got {pair.tolist()}")
    return pair


def check_poles(poles: Sequence[complex] | np.ndarray, n: int, what: str) -> np.ndarray:
    """Validate a set of desired continuous-time poles.

    n finite values, Re < 0, conjugate pairs.
    """
    try:
        p = np.asarray(poles, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise DesignError(f"{what}: poles must be numbers, got {poles!r}") from None
    if p.size != n:
        raise DesignError(f"{what}: expected {n} poles, got {p.size} ({plain(poles)})")
    if not np.all(np.isfinite(p)):
        raise DesignError(f"{what}: poles must be finite, got {p.tolist()}")
    if np.any(p.real >= 0):
        raise DesignError(f"{what}: poles must have negative real part (stable), got {p.tolist()}")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj()), rtol=1e-9, atol=1e-9):
        raise DesignError(f"{what}: complex poles must come in conjugate pairs, got {p.tolist()}")
    return p


def _sorted(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


def _require_stable(poles: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(poles)):
        raise DesignError(f"{what}: closed-loop poles are not finite ({poles.tolist()})")
    if np.any(poles.real >= 0):
        raise DesignError(f"{what}: closed loop is unstable, poles {np.round(poles, 4).tolist()}")


def _model(model: ServoModel | None) -> ServoModel:
    if model is None:
        return ServoModel()
    if not isinstance(model, ServoModel):
        raise DesignError(f"model must be a ServoModel, got {type(model).__name__}")
    return model



def _weight_matrix(q: Any, n: int, what: str) -> np.ndarray:
    if q is None:
        return np.eye(n)
    try:
        qa = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be numeric, got {q!r}") from None
    if qa.ndim == 0:
        qa = qa * np.eye(n)
    elif qa.ndim == 1 and qa.size == n:
        qa = np.diag(qa)
    if qa.shape != (n, n):
        raise DesignError(f"{what} must be a scalar, {n} diagonal entries or {n}x{n}, got shape "
                          f"{qa.shape}")
    if not np.all(np.isfinite(qa)):
        raise DesignError(f"{what} must be finite")
    if not np.allclose(qa, qa.T):
        raise DesignError(f"{what} must be symmetric")
    if np.min(np.linalg.eigvalsh(qa)) < -1e-12:
        raise DesignError(f"{what} must be positive semi-definite")
    return qa



def _poles_json(p: np.ndarray) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(p, dtype=complex)]
