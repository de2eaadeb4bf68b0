"""The parameter schemas of the controller and observer nodes (no ROS import at module level).

Each node's parameters are its own schema (``parameters/controller_node.yaml``,
``parameters/observer_node.yaml``), the servo model's (``parameters/model.yaml``, both nodes) and
those of every installed plugin of its kind, under each plugin's prefix
(:mod:`pantograph_control.plugins`). Names that were renamed are declared as stubs that refuse a
value with the new name (``RENAMED``), so an old params file or ``ros2 param set`` says what to
use.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from pantograph_common.parameter_schema import Schema, package_schema

from . import plugins

#: Old parameter name -> what replaced it (a value given for the old name is refused with this).
RENAMED_CONTROLLER: dict[str, str] = {
    "lq.r": "lq.<observer>.r (lq.derivative.r, lq.luenberger.r, lq.kalman.r: the report's R per "
            "observer)",
    "place.poles": ("place.<observer>.poles (place.derivative.poles, place.luenberger.poles, "
                    "place.kalman.poles: the report's poles per observer)"),
    "mpc.rate": "mpc.period (the solve period [s], rounded to whole ticks of the loop; 0.005 = "
                "200 Hz at 1 kHz)",
}


def _own(name: str, prefix: str = "") -> Schema:
    return package_schema(__package__, name, prefix)


def controller_node_schema(package: str | None = None) -> Schema:
    """Return the controller node's parameters.

    Its own, the model's, every controller plugin's (those of the Python ``package`` only, when
    given).
    """
    return _own("controller_node").merged(
        _own("model"), *plugins.plugin_schemas(plugins.CONTROLLER_GROUP, package))


def observer_node_schema(package: str | None = None) -> Schema:
    """Return the observer node's parameters: its own, the model's, every observer plugin's."""
    return _own("observer_node").merged(_own("model"),
                                        *plugins.plugin_schemas(plugins.OBSERVER_GROUP, package))


def open_loop_node_schema() -> Schema:
    """Return the open_loop node's parameters."""
    return _own("open_loop_node")


def plugin_values(values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Return the values named ``<prefix>.<key>``, by ``key``."""
    start = len(prefix) + 1
    return {name[start:]: value for name, value in values.items() if name.startswith(prefix + ".")}


def refusals(schema: Schema, changes: Iterable[tuple[str, Any]],
             renamed: Mapping[str, str] | None = None) -> list[str]:
    """Return why each of the ``changes`` (name, value) is refused.

    Why each of the ``changes`` (name, value) is refused by ``schema`` or names a renamed
    parameter; names the schema does not know (rclpy's own, ``use_sim_time``) are left to rclpy.
    """
    out = []
    for name, value in changes:
        if renamed and name in renamed:
            out.append(f"{name} was renamed: use {renamed[name]}")
        elif name in schema:
            reason = schema.check(name, value)
            if reason is not None:
                out.append(reason)
    return out


def declare_renamed(node, renamed: Mapping[str, str]) -> None:
    """Declare each old name as an untyped stub.

    ValueError naming the new parameter when a params file or the command line gives it a value
    (the node does not start on a silently ignored one).
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.parameter import Parameter

    given = []
    for name, new in renamed.items():
        node.declare_parameter(name, None, ParameterDescriptor(
            description=f"renamed: use {new}", dynamic_typing=True))
        if node.get_parameter(name).type_ != Parameter.Type.NOT_SET:
            given.append(f"{name} was renamed: use {new}")
    if given:
        raise ValueError(f"{node.get_name()}: {'; '.join(given)}")


#: The README's parameter tables: (marker, schema) -- generated between ``<!-- parameters: NAME
#: -->`` and ``<!-- /parameters -->`` (``python -m pantograph_control.node_schemas README.md``
#: rewrites them; tests/test_parameter_schemas.py checks them).
def readme_tables() -> dict[str, str]:
    from pantograph_driver.driver_node import driver_node_schema
    from pantograph_kinematics.ik_node import ik_node_schema
    from pantograph_kinematics.trajectory_generator_node import trajectory_generator_node_schema

    from .recorder_node import recorder_node_schema

    return {"controller": controller_node_schema(__package__).markdown_table(),
            "observer": observer_node_schema(__package__).markdown_table(),
            "open_loop": open_loop_node_schema().markdown_table(),
            "driver": driver_node_schema().markdown_table(),
            # the simulator's own rows (the driver's others apply to it as well)
            "simulator": package_schema("pantograph_sim", "simulator_node").markdown_table(),
            "ik": ik_node_schema().markdown_table(),
            "trajectory_generator": trajectory_generator_node_schema().markdown_table(),
            "recorder": recorder_node_schema().markdown_table()}


def render_readme(text: str, tables: Mapping[str, str]) -> str:
    """Return ``text`` with each marked table replaced by ``tables[name]``.

    ValueError for a missing marker.
    """
    for name, table in tables.items():
        start, end = f"<!-- parameters: {name} -->", "<!-- /parameters -->"
        a = text.find(start)
        if a < 0:
            raise ValueError(f"README has no {start} marker")
        b = text.find(end, a)
        if b < 0:
            raise ValueError(f"README's {start} has no {end}")
        text = text[:a + len(start)] + "\n" + table + "\n" + text[b:]
    return text


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description="Rewrite the README's parameter tables from the "
                                                 "schemas.")
    parser.add_argument("readme")
    args = parser.parse_args(argv)
    with open(args.readme, encoding="utf-8") as f:
        text = render_readme(f.read(), readme_tables())  # before the file is opened for writing
    with open(args.readme, "w", encoding="utf-8") as f:
        f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
