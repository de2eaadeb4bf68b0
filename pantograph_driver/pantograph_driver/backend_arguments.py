"""The constructor arguments of a servo backend class (pure core, no ROS).

The driver declares them as parameters ``<backend>.<argument>``.
"""
from __future__ import annotations

import inspect
from typing import Any


def backend_arguments(cls) -> tuple[dict[str, type], list[tuple[str, Any, bool]]]:
    """Return the (required, optional) arguments of the backend class ``cls``.

    ``required``: ``cls.required_parameters`` (name -> float, int or str), which have no default.
    ``optional``: (name, default, tuple) in the constructor's order for every keyword argument
    with a default that is not None nor an empty sequence; the default as a parameter value
    (tuples as lists, their numbers as floats), ``tuple`` whether the constructor takes a tuple.
    The ``period`` argument is listed with the default None: a simulated plant steps at the
    driver's period.
    """
    required = dict(getattr(cls, "required_parameters", {}))
    optional: list[tuple[str, Any, bool]] = []
    for arg in inspect.signature(cls).parameters.values():
        if arg.name in required:
            continue
        if arg.default is inspect.Parameter.empty or arg.kind not in (arg.KEYWORD_ONLY,
                                                                      arg.POSITIONAL_OR_KEYWORD):
            continue
        if arg.name == "period":
            optional.append(("period", None, False))
            continue
        default = list(arg.default) if isinstance(arg.default, tuple) else arg.default
        if default is None or (isinstance(default, list) and not default):
            continue
        if isinstance(default, list):
            default = [float(v) if isinstance(v, (int, float))
                       and not isinstance(v, bool) else v for v in default]
        optional.append((arg.name, default, isinstance(arg.default, tuple)))
    return required, optional


__all__ = ["backend_arguments"]
