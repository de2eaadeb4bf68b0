"""``bringup``: start the whole stack from one YAML file (launch is not on PyPI, DESIGN section 7).

    bringup [--plant sim|quanser] [--controller NAME] [--observer NAME] [--params FILE]
            [--mode realtime|lockstep] [--processes] [--record [BAG]] [--storage mcap|sqlite3]
            [--executor events|single_threaded] [--duration SECONDS] [--only ROLE,ROLE,...]

The five nodes (servo driver or simulator, observer, controller, ik, trajectory_generator, and
the recorder with ``--record``) run in one process on one executor (default; in real time the
recorder in a process of its own beside it), or each in its own process (``--processes``), exactly
as ``ros2 run <pkg> <node> --ros-args --params-file FILE`` would start them. Ctrl-C (SIGINT) or
SIGTERM stops everything cleanly, the motors first (0 V), the recorder last (the bag is finalised).
If a node process dies, bringup says which, stops the others (motors first) and exits non-zero.
bringup listens to /diagnostics and prints every WARN or ERROR status it sees (a node that cannot
hold its rate, an e-stop, a fault), at most once per ``DiagnosticsPrinter.interval`` per status
unless its level changes, and once when it is OK again.

``--only`` starts one host's share of the stack (README, "Two hosts"): e.g. ``--only
driver,recorder`` beside the card and ``--only observer,controller,ik,trajectory_generator`` on the
other machine (the roles of :data:`ROLES` and ``recorder``; ``recorder`` in it records without
``--record``). An unknown role is refused with the list of the known ones. Times in s.
"""
from __future__ import annotations

import argparse
import pathlib
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Callable

from .recorder_handshake import report_unacknowledged, wait_for_recorder
from .recorder_handshake import wait_for_acknowledgements as wait_for_acknowledgements
from .stack_assembly import ROLES, NodeSpec, stack_specs
from .stack_assembly import install_prefix as install_prefix
from .stack_assembly import process_argv as process_argv

#: What ``--only`` accepts: the stack's roles and the recorder.
ONLY_ROLES = ROLES + ("recorder",)


def default_params_file() -> pathlib.Path:
    """Return the installed pantograph.yaml, or the source tree's when run from a checkout."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = pathlib.Path(get_package_share_directory("pantograph_control"))
        path = share / "config" / "pantograph.yaml"
        if path.is_file():
            return path
    except (ImportError, LookupError, ValueError):
        pass
    return pathlib.Path(__file__).resolve().parents[1] / "config" / "pantograph.yaml"


@dataclass
class BringupOptions:
    plant: str = "sim"
    controller: str | None = None
    observer: str | None = None
    params: pathlib.Path = field(default_factory=default_params_file)
    mode: str | None = None
    processes: bool = False
    record: str | None = None
    storage: str = "mcap"
    executor: str = "events"
    duration: float | None = None
    only: tuple[str, ...] | None = None  # the roles to start (None: all; see parse_only)


def parse_only(text: str) -> tuple[str, ...]:
    """``--only`` text (comma-separated roles) -> the roles.

    ValueError naming an unknown or repeated one, or an empty list.
    """
    roles = tuple(r.strip() for r in text.split(",") if r.strip())
    if not roles:
        raise ValueError(f"--only needs at least one role of {', '.join(ONLY_ROLES)}")
    for role in roles:
        if role not in ONLY_ROLES:
            raise ValueError(f"unknown role {role!r} in --only; choose from "
                             f"{', '.join(ONLY_ROLES)}")
    repeated = sorted({r for r in roles if roles.count(r) > 1})
    if repeated:
        raise ValueError(f"--only names {', '.join(repeated)} more than once")
    return roles


def node_specs(options: BringupOptions) -> list[NodeSpec]:
    """Return the nodes of the stack for ``options`` (factories import lazily)."""
    roles = options.only
    if roles is None:
        roles = ROLES + (("recorder",) if options.record is not None else ())
    return stack_specs(options.plant, options.mode, observer=options.observer,
                       controller=options.controller, record=options.record,
                       storage=options.storage, roles=roles)


# ------------------------------------------------------------------------------------ diagnostics
class DiagnosticsPrinter:
    """Prints the WARN / ERROR statuses of /diagnostics (see the module docstring).

    ``attach(node)`` subscribes, ``on_status(name, level, message, now)`` decides (returns the line
    printed or None).
    """

    interval = 5.0  # [s] between two prints of the same status at the same level
    LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}

    def __init__(self, out: Callable[[str], None] | None = None, prefix: str = "bringup") -> None:
        self.out = out or (lambda line: print(line, file=sys.stderr, flush=True))
        self.prefix = prefix
        self._last: dict[str, tuple[int, float]] = {}  # name -> (level, time printed)

    def attach(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from pantograph_common.node_support import DEFAULT_QOS

        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                 DEFAULT_QOS)

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for status in msg.status:
            level = status.level[0] if isinstance(status.level,
                                                  (bytes, bytearray)) else int(status.level)
            self.on_status(status.name, level, status.message, now)

    def on_status(self, name: str, level: int, message: str, now: float) -> str | None:
        previous = self._last.get(name)
        if level == 0:
            if previous is None or previous[0] == 0:
                return None
            self._last[name] = (0, now)
            line = f"{self.prefix}: OK again: {name}: {message}"
        else:
            if previous is not None and previous[0] == level and now - previous[1] < self.interval:
                return None
            self._last[name] = (level, now)
            line = f"{self.prefix}: {self.LEVELS.get(level, level)}: {name}: {message}"
        self.out(line)
        return line


# ------------------------------------------------------------------------------------ one process
class InProcessStack:
    """All nodes in this process, on one executor; ``close()`` stops the motors first.

    In real time the recorder runs in a process of its own (``recorder_process``): its bag writes
    and the deliveries to it would take a share of the one thread the loop runs on; in lockstep it
    stays in, where the loop waits for it anyway.
    """

    def __init__(self, options: BringupOptions) -> None:
        self.options = options
        self.nodes = {}
        self.recorder_process: subprocess.Popen | None = None
        # the recorder process's parameters
        self._files = tempfile.TemporaryDirectory(prefix="bringup_")
        specs = node_specs(options)
        beside = (None if options.mode == "lockstep"
                  else next((s for s in specs if s.role == "recorder"), None))
        try:
            # the recorder process first: its start overlaps the nodes' designs
            if beside is not None:
                self.recorder_process = subprocess.Popen(process_argv(beside, options.params,
                                                                      self._files.name))
            for spec in specs:
                if spec is beside:
                    continue
                self.nodes[spec.role] = spec.build(options.params)
            import rclpy

            self.printer = DiagnosticsPrinter()
            self.nodes["bringup"] = rclpy.create_node("bringup", namespace="/pantograph")
            self.printer.attach(self.nodes["bringup"])
            if self.recorder_process is not None:  # nothing the loop publishes goes unrecorded
                wait_for_recorder(self.nodes["bringup"], self.recorder_process)
        except Exception:
            self.close()
            raise

    def spin(self, stop, until: Callable[[], bool] | None = None) -> None:
        """Spin until ``stop``, ``until()`` or the recorder process dies (``recorder_died``)."""
        from pantograph_common.node_support import spin_nodes

        def ended() -> bool:
            return bool(until and until()) or self.recorder_died() is not None

        spin_nodes(list(self.nodes.values()), executor=self.options.executor, stop=stop,
                   until=ended)

    def recorder_died(self) -> int | None:
        """Return the exit code of the recorder process if it ended, else None."""
        return None if self.recorder_process is None else self.recorder_process.poll()

    def close(self) -> None:
        """Motors to 0 V first, then every other node; the recorder last (bag finalised).

        A recorder process gets everything the nodes published before it is stopped (their writers
        wait for its acknowledgements), and the nodes are destroyed after it: a writer destroyed
        first takes what it had not yet delivered with it.
        """
        order = (["driver"] + [r for r in self.nodes if r not in ("driver", "recorder")]
                 + ["recorder"])
        nodes = [self.nodes.pop(role) for role in order if role in self.nodes]
        for node in nodes:
            for hook in ("on_shutdown", "close"):
                if hasattr(node, hook):
                    getattr(node, hook)()
                    break
        if self.recorder_process is not None:
            report_unacknowledged("bringup", nodes)
            stop_processes({"recorder": self.recorder_process})
        for node in nodes:
            node.destroy_node()
        self._files.cleanup()


def say_died(role: str, code: int) -> int:
    """Say on stderr that the node of ``role`` died (exit ``code``); return exit code 2."""
    print(f"bringup: node '{role}' died (exit code {code}); stopping the others, motors first",
          file=sys.stderr, flush=True)
    return 2


def say_stopping(stop) -> int:
    """Say that bringup stops on ``stop``'s signal (or done), motors first; return exit code 0."""
    print(f"bringup: stopping ({stop.signal_name or 'done'}): motors to 0 V first", flush=True)
    return 0


def run_in_process(options: BringupOptions) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import StopFlag

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag()
    stop.install_signal_handlers()
    stack = None
    try:
        stack = InProcessStack(options)
        beside = (f"; recorder (pid {stack.recorder_process.pid}) beside it"
                  if stack.recorder_process is not None
                  else "")
        print(f"bringup: {', '.join(stack.nodes)} running in one process ({options.executor} "
              f"executor){beside}; Ctrl-C stops", flush=True)
        deadline = None if options.duration is None else time.monotonic() + options.duration
        stack.spin(stop, until=(lambda: time.monotonic() >= deadline) if deadline else None)
        code = stack.recorder_died()
        if code is not None:
            return say_died("recorder", code)
        return say_stopping(stop)
    except (ValueError, RuntimeError) as exc:
        print(f"bringup: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if stack is not None:
            stack.close()
        rclpy.try_shutdown()


# ------------------------------------------------------------------------------------ processes
def run_processes(options: BringupOptions) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pantograph_common.node_support import StopFlag, make_executor

    stop = StopFlag()
    stop.install_signal_handlers()
    specs = node_specs(options)
    procs: dict[str, subprocess.Popen] = {}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    listener = rclpy.create_node("bringup", namespace="/pantograph")
    DiagnosticsPrinter().attach(listener)
    executor = make_executor("single_threaded")
    executor.add_node(listener)
    files = tempfile.TemporaryDirectory(prefix="bringup_")  # the node processes' parameters
    try:
        for spec in specs:
            procs[spec.role] = subprocess.Popen(process_argv(spec, options.params, files.name))
        print(f"bringup: {', '.join(f'{r} (pid {p.pid})' for r, p in procs.items())} running; "
              "Ctrl-C stops", flush=True)
        deadline = None if options.duration is None else time.monotonic() + options.duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            for role, proc in procs.items():
                code = proc.poll()
                if code is not None:
                    return say_died(role, code)
            executor.spin_once(timeout_sec=0.05)
        return say_stopping(stop)
    finally:
        stop_processes(procs)
        files.cleanup()
        executor.remove_node(listener)
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown()


def stop_processes(procs: dict[str, subprocess.Popen], timeout: float = 10.0) -> None:
    """SIGINT the driver and wait for it (0 V), then the others, the recorder last.

    Stragglers get SIGKILL.
    """
    order = ["driver"] + [r for r in procs if r not in ("driver", "recorder")] + ["recorder"]
    for group in (order[:1], order[1:-1], order[-1:]):
        running = [procs[r] for r in group if r in procs and procs[r].poll() is None]
        for proc in running:
            proc.send_signal(signal.SIGINT)
        for proc in running:
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def parse_args(argv: list[str] | None) -> BringupOptions:
    parser = argparse.ArgumentParser(prog="bringup",
                                     description="Start the pantograph stack from one YAML file.")
    parser.add_argument("--plant", choices=("sim", "quanser"), default="sim",
                        help="simulator or the Quanser card")
    parser.add_argument("--controller",
                        help="controller (p, pv, state_feedback_place, state_feedback_lq, mpc)")
    parser.add_argument("--observer", help="observer (derivative, luenberger, kalman)")
    parser.add_argument("--params", type=pathlib.Path, default=None,
                        help="parameter YAML (default: the installed pantograph.yaml)")
    parser.add_argument("--mode", choices=("realtime", "lockstep"),
                        help="driver clock (lockstep: sim only)")
    parser.add_argument("--processes", action="store_true",
                        help="one process per node instead of one executor")
    parser.add_argument("--record", nargs="?", const="", default=None, metavar="BAG",
                        help="record every topic to a bag")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                        help="bag storage")
    parser.add_argument("--executor", choices=("events", "single_threaded"), default="events")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--only", metavar="ROLES",
                        help=f"start only these roles, comma-separated, of {','.join(ONLY_ROLES)} "
                             "(one host's share: e.g. driver,recorder beside the card)")
    args = parser.parse_args(argv)
    options = BringupOptions(plant=args.plant, controller=args.controller, observer=args.observer,
                             mode=args.mode, processes=args.processes, record=args.record,
                             storage=args.storage,
                             executor=args.executor, duration=args.duration)
    if args.only is not None:
        try:
            options.only = parse_only(args.only)
        except ValueError as exc:
            parser.error(str(exc))
    if args.params is not None:
        options.params = args.params
    if not options.params.is_file():
        parser.error(f"parameter file {options.params} does not exist")
    return options


def main(argv: list[str] | None = None) -> int:
    options = parse_args(argv)
    return run_processes(options) if options.processes else run_in_process(options)


if __name__ == "__main__":
    raise SystemExit(main())
