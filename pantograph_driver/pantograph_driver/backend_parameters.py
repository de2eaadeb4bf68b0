"""The driver node's backend, built from ROS parameters ``<backend>.<argument>``.

Every keyword argument of the backend constructor (:mod:`pantograph_driver.backend_arguments`)
is declared read-only on the node, with the constructor's default; the arguments the backend
lists in ``required_parameters`` are declared by type without a default (None unless set).
Units are the constructor's.
"""
from __future__ import annotations

from typing import Any

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from pantograph_common.node_support import describe

from .backend import ServoBackend, _resolve, available_backends, make_backend
from .backend_arguments import backend_arguments


def declare_backend(node: Node, name: str, period: float) -> ServoBackend:
    """Build the backend ``name``, its constructor's keyword arguments declared on ``node``.

    A simulated plant steps at the driver's ``period`` [s]. Any registered backend
    (:data:`pantograph_driver.backend.ENTRY_POINT_GROUP`); an unknown name is make_backend's
    ValueError.
    """
    if name not in available_backends():
        return make_backend(name)
    cls = _resolve(name)
    required, optional = backend_arguments(cls)
    kwargs: dict[str, Any] = {}
    for arg_name, kind in required.items():
        # no default: declared by type, unset unless the user sets it (the backend says what to do)
        ptype = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER,
                 str: Parameter.Type.STRING}[kind]
        node.declare_parameter(f"{name}.{arg_name}", ptype,
                               describe(f"{name} backend: {arg_name} (required, no default)",
                                        read_only=True))
        try:
            kwargs[arg_name] = node.get_parameter(f"{name}.{arg_name}").value
        except ParameterUninitializedException:
            kwargs[arg_name] = None
    for arg_name, default, as_tuple in optional:
        if arg_name == "period":
            kwargs["period"] = period
            continue
        value = node.declare_parameter(f"{name}.{arg_name}", default,
                                       describe(f"{name} backend: {arg_name}",
                                                read_only=True)).value
        kwargs[arg_name] = tuple(value) if as_tuple else value
    return make_backend(name, **kwargs)


__all__ = ["declare_backend"]
