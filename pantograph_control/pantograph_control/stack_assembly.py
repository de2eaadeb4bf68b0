"""The stack's assembly: per role the package, executable, node module and class, node name.

:data:`NODES` is the one table of the stack's nodes (the driver or simulator, observer,
controller, ik, trajectory generator, recorder and the open-loop node); :func:`node_spec` gives
one role's :class:`NodeSpec`, :func:`stack_specs` the stack's for a plant, a clock mode, a loop
rate and an observer/controller choice (the parameters the stack sets: the driver's ``mode``,
``use_sim_time`` on the generator and recorder in lockstep, ``rate`` on the loop's nodes and the
generator's own rate, ``observer`` / ``controller``). A caller adds its own overrides to a spec's
:attr:`NodeSpec.overrides` (or passes them to :meth:`NodeSpec.build`), builds the node in this
process (:meth:`NodeSpec.build`, the params file as ``--params-file``) or starts it as
``ros2 run`` would (:meth:`NodeSpec.argv`). Used by bringup, the main job and the benches.
Rates in Hz.
"""
from __future__ import annotations

import importlib
import os
import pathlib
import tempfile
from dataclasses import dataclass, field
from typing import Callable

#: role -> (package, executable, node module, node class, node name)
NODES = {
    "driver": ("pantograph_sim", "simulator", "pantograph_sim.simulator_node", "SimulatorNode",
               "simulator"),
    "quanser_driver": ("pantograph_driver", "driver", "pantograph_driver.driver_node",
                       "ServoDriverNode", "driver"),
    "observer": ("pantograph_control", "observer", "pantograph_control.observer_node",
                 "ObserverNode", "observer"),
    "controller": ("pantograph_control", "controller", "pantograph_control.controller_node",
                   "ControllerNode", "controller"),
    "ik": ("pantograph_kinematics", "ik", "pantograph_kinematics.ik_node", "IkNode", "ik"),
    "trajectory_generator": ("pantograph_kinematics", "trajectory_generator",
                             "pantograph_kinematics.trajectory_generator_node",
                             "TrajectoryGeneratorNode", "trajectory_generator"),
    "recorder": ("pantograph_control", "recorder", "pantograph_control.recorder_node",
                 "RecorderNode", "recorder"),
    "open_loop": ("pantograph_control", "open_loop", "pantograph_control.open_loop_node",
                  "OpenLoopNode", "open_loop"),
}
#: The stack's roles, in the order it builds them (the driver first).
ROLES = ("driver", "observer", "controller", "ik", "trajectory_generator")


def node_factory(module: str, cls: str) -> Callable:
    """Return a callable building ``module.cls(**kwargs)``, importing the module when called."""

    def make(**kwargs):
        return getattr(importlib.import_module(module), cls)(**kwargs)

    return make


@dataclass
class NodeSpec:
    """How to start one role: (package, executable) for a process, a factory for in-process."""

    role: str
    package: str
    executable: str
    node_name: str
    factory: Callable | None = None
    overrides: dict = field(default_factory=dict)
    module: str | None = None  # the node's module (``python -m``)

    def build(self, params: pathlib.Path | str | None = None, **more):
        """Build the node in this process.

        ``params``: the params file (``--params-file``; None: none), then :attr:`overrides` and
        ``more`` as parameter overrides (``more`` wins).
        """
        from rclpy.parameter import Parameter

        kwargs = {}
        if params is not None:
            kwargs["cli_args"] = ["--ros-args", "--params-file", str(params)]
        values = {**self.overrides, **more}
        if values:
            kwargs["parameter_overrides"] = [Parameter(k, value=v) for k, v in values.items()]
        return self.factory(**kwargs)

    def argv(self, params: pathlib.Path | str,
             folder: pathlib.Path | str | None = None) -> list[str]:
        """Return the command line of this node's process (see :func:`process_argv`)."""
        return process_argv(self, params, folder)


def node_spec(role: str, **overrides) -> NodeSpec:
    """Return the spec of ``role`` (a key of :data:`NODES`) with ``overrides``."""
    package, executable, module, cls, name = NODES[role]
    return NodeSpec(role.removeprefix("quanser_"), package, executable, name,
                    node_factory(module, cls), dict(overrides), module)


def stack_specs(plant: str = "sim", mode: str | None = None, rate: float | None = None,
                observer: str | None = None, controller: str | None = None,
                params: pathlib.Path | str | None = None, record: str | None = None,
                storage: str = "mcap", roles=ROLES) -> list[NodeSpec]:
    """Return the specs of ``roles`` (of :data:`ROLES` and ``recorder``), in :data:`ROLES` order.

    ``plant``: sim or quanser (the driver with the ``quanser`` backend); ``mode``: the driver's
    clock (None: the params file's; lockstep: the generator and the recorder on /clock too, sim
    only); ``rate``: the loop rate of the driver, observer and controller (None: the params
    file's), and the generator's own rate in ``params`` at most it; ``observer`` /
    ``controller``: the choice (the observer's on the controller too); ``record``: the bag's path
    ("" the recorder's default); ``storage``: the bag's. ValueError for an unknown plant or
    lockstep on the card.
    """
    lockstep = mode == "lockstep"
    sim_time = {"use_sim_time": True} if lockstep else {}
    loop_rate = {} if rate is None else {"rate": rate}
    if plant == "sim":
        driver = node_spec("driver", **loop_rate)
    elif plant == "quanser":
        driver = node_spec("quanser_driver", backend="quanser", **loop_rate)
        if lockstep:
            raise ValueError("--mode lockstep needs --plant sim")
    else:
        raise ValueError(f"unknown plant {plant!r}; choose sim or quanser")
    if mode:
        driver.overrides["mode"] = mode
    chosen = {} if observer is None else {"observer": observer}
    law = {} if controller is None else {"controller": controller}
    generator_rate = {}
    if rate is not None and "trajectory_generator" in roles:
        from pantograph_control.params_file import generator_rate_in

        generator_rate = {"rate": generator_rate_in(pathlib.Path(params), rate)}
    # observer, controller and ik work on message stamps: only the generator's timer needs /clock
    specs = [driver,
             node_spec("observer", **loop_rate, **chosen),
             node_spec("controller", **loop_rate, **chosen, **law),
             node_spec("ik"),
             node_spec("trajectory_generator", **sim_time, **generator_rate)]
    recorder = {"storage": storage, **sim_time}
    if record:
        recorder["path"] = record
    specs.append(node_spec("recorder", **recorder))
    return [spec for spec in specs if spec.role in roles]


def install_prefix() -> pathlib.Path:
    """Return the colcon install space this package runs from."""
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "pantograph_control" / "lib" / "pantograph_control").is_dir():
            return parent
    return pathlib.Path(os.environ.get("PANTOGRAPH_INSTALL", "install")).resolve()


def executable_path(spec: NodeSpec, prefix: pathlib.Path | None = None) -> pathlib.Path:
    """Return the installed executable of ``spec`` under ``prefix`` (default: this install)."""
    return (prefix or install_prefix()) / spec.package / "lib" / spec.package / spec.executable


def process_argv(spec: NodeSpec, params: pathlib.Path | str,
                 folder: pathlib.Path | str | None = None) -> list[str]:
    """Return the command line of one node process.

    The shared YAML, then the spec's overrides as a second, node-specific params file (a ``-p
    key:=value`` would lose against the YAML's node-specific entries, so ``--mode`` or
    ``--controller`` would be ignored), written in ``folder`` (whoever starts the processes owns it
    and removes it; default: the system's temporary folder, left there).
    """
    import json

    argv = [str(executable_path(spec)), "--ros-args", "--params-file", str(params)]
    if spec.overrides:
        # JSON is YAML: one file per node
        content = {f"/pantograph/{spec.node_name}": {"ros__parameters": dict(spec.overrides)}}
        handle = tempfile.NamedTemporaryFile("w", prefix=f"bringup_{spec.node_name}_",
                                             suffix=".yaml", delete=False,
                                             dir=folder)
        with handle:
            json.dump(content, handle)
        argv += ["--params-file", handle.name]
    return argv


__all__ = ["NODES", "ROLES", "NodeSpec", "executable_path", "install_prefix", "node_factory",
           "node_spec", "process_argv", "stack_specs"]
