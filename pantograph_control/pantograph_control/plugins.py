"""Controllers and observers as plugins: the interface and the registry (no ROS).

A controller is a class registered in the Python entry-point group ``pantograph.controllers`` of
its package's ``setup.py`` (an observer: ``pantograph.observers``), under the name a user selects
it by::

    entry_points={"pantograph.controllers": ["my_controller = my_package.my_module:MyController"]}

    ros2 param set /pantograph/controller controller my_controller

The registry finds them with :mod:`importlib.metadata` (Python's plugin mechanism, here what
pluginlib is to C++ nodes), so a controller in another package needs no edit of ours. Ours are
registered the same way (``pantograph_control.builtin_plugins``).

A plugin class has:

* ``prefix`` (str): the namespace of its ROS parameters (default: its entry-point name);
* ``parameters`` (str or mapping): its parameters in generate_parameter_library's YAML format
  (:mod:`pantograph_common.parameter_schema`), names relative to ``prefix``; the node declares
  them under ``<prefix>.`` at start-up and validates every set against them;
* ``design_keys`` (set of str): the keys ``controller/configure`` accepts (default: the parameters'
  names);
* ``design(values, loop)``: the design keys from the declared parameter values (prefix taken off;
  default: the values as they are);
* ``configure(design, loop)``: the law (a controller: ``reset(position, velocity, last_command)``
  and ``compute(ref_position, ref_velocity, ref_acceleration, position, velocity) -> u [V] (2,)``;
  an observer: ``reset(position, velocity=None)`` and ``update(position, voltage)``, both returning
  an estimate with ``position``, ``velocity``, ``innovation`` (2,)), or :class:`DesignError` with
  the reason (the running law then stays in charge). ``loop`` is a
  :class:`~pantograph_control.configuration.LoopSettings`: the models (``loop.models``, one
  :class:`~pantograph_control.model.ServoModel` per joint), the rate [Hz], the voltage limit [V],
  the observer the design is for and the node's common options.

Optional attributes of a controller the node reads when present: ``saturated`` (2,) bool,
``solve_time`` [s], ``fallback`` (bool), ``uses_measurement`` (the encoder angle as ``position``),
``set_preview`` (the MPC's reference preview), ``friction_voltage``, ``integrator`` (state
feedback: the dead-time prediction applies), and the gains ``kp``, ``kv``, ``kx``, ``ki`` for the
design summary and the delay margin.
"""
from __future__ import annotations

import functools
from importlib import metadata
from typing import Any, Mapping

from pantograph_common.parameter_schema import Schema

from .joint_designs import DesignError

CONTROLLER_GROUP = "pantograph.controllers"
OBSERVER_GROUP = "pantograph.observers"
_KIND = {CONTROLLER_GROUP: "controller", OBSERVER_GROUP: "observer"}


class UnknownPlugin(DesignError):
    """No plugin of that name is installed (the message lists the ones that are)."""


class Plugin:
    """Base of a controller or observer plugin (see the module docstring).

    Subclasses set ``parameters`` and implement ``configure``.
    """

    name: str = ""
    prefix: str = ""
    parameters: str | Mapping[str, Any] = ""
    design_keys: frozenset[str] | None = None

    def schema(self) -> Schema:
        """Return the plugin's parameters as a schema, named ``<prefix>.<name>``."""
        source = self.parameters
        if not source:
            return Schema(self.prefix)
        if isinstance(source, str):
            return Schema.from_yaml(source, self.prefix)
        return Schema.from_mapping(source, self.prefix)

    def accepted_keys(self) -> frozenset[str]:
        """Return the design keys ``controller/configure`` accepts for this plugin."""
        if self.design_keys is not None:
            return frozenset(self.design_keys)
        start = len(self.prefix) + 1
        return frozenset(spec.name[start:] for spec in self.schema())

    def design(self, values: Mapping[str, Any], loop) -> dict[str, Any]:
        return dict(values)

    def configure(self, design: Mapping[str, Any], loop):
        raise NotImplementedError


class ControllerPlugin(Plugin):
    """A controller plugin (entry-point group ``pantograph.controllers``)."""


class ObserverPlugin(Plugin):
    """An observer plugin (entry-point group ``pantograph.observers``)."""


@functools.lru_cache(maxsize=None)
def _entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=group):
        found.setdefault(ep.name, ep)
    return found


def available(group: str) -> tuple[str, ...]:
    """Return the names of the installed plugins of ``group``, sorted."""
    return tuple(sorted(_entry_points(group)))


def refresh() -> None:
    """Forget the installed plugins found so far (the next lookup reads the metadata again)."""
    _entry_points.cache_clear()
    _load.cache_clear()


@functools.lru_cache(maxsize=None)
def _load(group: str, name: str) -> Plugin:
    ep = _entry_points(group)[name]
    try:
        cls = ep.load()
        plugin = cls()
    except Exception as exc:  # a broken third-party plugin: say which, keep the rest working
        raise DesignError(f"{_KIND[group]} plugin {name!r} ({ep.value}) failed to load: "
                          f"{exc}") from exc
    if not isinstance(plugin, Plugin):
        raise DesignError(f"{_KIND[group]} plugin {name!r} ({ep.value}) is not a "
                          "pantograph_control.plugins.Plugin")
    plugin.name = name
    plugin.prefix = plugin.prefix or name
    return plugin


def plugin(group: str, name: Any) -> Plugin:
    """Return the plugin ``name`` of ``group``, or raise :class:`UnknownPlugin` listing them."""
    names = available(group)
    if not isinstance(name, str) or name not in names:
        raise UnknownPlugin(f"unknown {_KIND[group]} {name!r}; "
                            f"available: {', '.join(names) or 'none installed'}")
    return _load(group, name)


def controller_plugin(name: Any) -> ControllerPlugin:
    return plugin(CONTROLLER_GROUP, name)  # type: ignore[return-value]


def observer_plugin(name: Any) -> ObserverPlugin:
    return plugin(OBSERVER_GROUP, name)  # type: ignore[return-value]


def plugin_schemas(group: str, package: str | None = None) -> list[Schema]:
    """Return the parameter schemas of every installed plugin of ``group``.

    Of the Python ``package`` only, when given. A plugin that fails to load is left out here;
    selecting it gives the reason.
    """
    out = []
    for name, ep in sorted(_entry_points(group).items()):
        if package is not None and not ep.value.startswith(package + "."):
            continue
        try:
            out.append(_load(group, name).schema())
        except DesignError:
            continue
    return out
