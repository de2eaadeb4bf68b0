"""The node processes of the main job's ``processes`` mode.

One process per node as ``ros2 run`` starts them (bringup's process machinery, the params file and
the overrides as params files), each logging to ``<out>/logs/NN_<role>.log``, its parameter
overrides beside it (``bringup_<node>_*.yaml``).
"""
from __future__ import annotations

import pathlib
import subprocess


class FirstAnswer:
    """Whether an experiment's node processes answer yet (the processes mode).

    A cmd_voltage stamped at or after the instant they were launched (``launched``, ROS time [ns]).

    The driver stamps joint_states with ROS time, and the controller and the open-loop node stamp
    each command with the joint_states (through the estimate) it answers, so a command stamped at
    or after the launch answers a tick that came after it: it cannot come from the previous
    experiment's processes, which had exited before, even when it is taken late (queued while this
    process did not spin); and a publisher seen on the graph is not an answer (a node publishes
    nothing until it spins). :meth:`command` takes every cmd_voltage stamp [ns]; :attr:`ready`.
    """

    def __init__(self) -> None:
        self.launched: int | None = None
        self.newest = -1  # stamp of the newest cmd_voltage taken [ns]

    def launch(self, now_ns: int) -> None:
        """Note that the experiment's node processes are being started at ``now_ns``.

        ``now_ns``: ROS time [ns].
        """
        self.launched = int(now_ns)

    def command(self, stamp_ns: int) -> None:
        """Note that a cmd_voltage stamped ``stamp_ns`` [ns] was taken."""
        if stamp_ns > self.newest:
            self.newest = stamp_ns

    @property
    def ready(self) -> bool:
        """Whether a command stamped at or after the launch has been taken."""
        return self.launched is not None and self.newest >= self.launched


class NodeProcesses:
    """The job's node processes, role -> subprocess.Popen.

    The ``persistent`` ones for the whole job (``procs``) and those of the running experiment
    (``experiment_procs``).
    """

    def __init__(self, params: pathlib.Path, logs: pathlib.Path) -> None:
        self.params = params
        self.logs = logs
        self.procs: dict = {}
        self.experiment_procs: dict = {}
        self._count = 0

    def start(self, role: str, overrides: dict, persistent: bool = False) -> None:
        """Start the node of ``role`` with ``overrides``.

        ``role``: a bringup role, ``open_loop`` or ``recorder``.
        """
        from pantograph_control.stack_assembly import node_spec, process_argv

        spec = node_spec(role, **overrides)
        self.logs.mkdir(parents=True, exist_ok=True)
        self._count += 1
        log = open(self.logs / f"{self._count:02d}_{role}.log", "w")
        proc = subprocess.Popen(process_argv(spec, self.params, self.logs), stdout=log,
                                stderr=subprocess.STDOUT)
        log.close()
        (self.procs if persistent else self.experiment_procs)[role] = proc

    def check(self) -> None:
        """Raise RuntimeError if any node process has exited."""
        for role, proc in {**self.procs, **self.experiment_procs}.items():
            if proc.poll() is not None:
                raise RuntimeError(f"node process {role} exited with {proc.returncode} (logs in "
                                   f"{self.logs})")

    def stop_experiment(self) -> None:
        """Stop the running experiment's node processes."""
        from pantograph_control.bringup import stop_processes

        stop_processes(self.experiment_procs)
        self.experiment_procs = {}

    def stop_all(self) -> None:
        """Stop the experiment's node processes, then the persistent ones."""
        from pantograph_control.bringup import stop_processes

        self.stop_experiment()
        stop_processes(self.procs)
        self.procs = {}


__all__ = ["FirstAnswer", "NodeProcesses"]
