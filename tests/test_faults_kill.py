"""SIGKILL of each node of the stack while a path runs (issue 9; RELIABILITY.md).

The stack runs as separate processes, as ``bringup --processes --mode lockstep`` starts them
(installed executables, the one parameter file, ``use_sim_time`` everywhere but the driver), plus
the recorder. Lockstep makes the loop's dynamics independent of the machine's load: the simulator
ticks when the command answering its newest ``joint_states`` arrives, or after
``lockstep_timeout`` (50 ms) without one -- so with a node dead the simulation goes on, one tick
per 50 ms, and the command watchdog counts those ticks as on hardware. All times below are
simulated (the stamps), except the waits.

Each test kills one node with SIGKILL while a circle is followed, checks what the driver does,
restarts the node and checks how control resumes (RELIABILITY.md says which and why):

- recorder: its bag recovers up to the last complete chunk (mcap's stream reader).
- ik / trajectory_generator: the controller keeps the last reference (no watchdog trip), the end
  effector holds there; after the restart the references resume / a new path starts where the end
  effector is.
- controller / observer: the commands stop; the driver applies 0 V from the
  ``watchdog_periods + 1``-th tick after the last command on; after the restart control resumes
  bumpless (the first command starts from the 0 V the driver applies), in the safe set.
- driver: the restarted simulator (a new plant at home, simulated time from 0) is answered again
  and control resumes bumpless.

A restart must not wait for Python to import numpy/scipy/CasADi again (seconds on this machine),
so every restarted node has a *warm spare*: a process started with the stack that loads the
executable's console-script entry point (the ``main`` the installed script calls, with its module
imports) and then blocks on stdin; the restart is one line on its stdin, after which it runs
``main()`` with the executable's argv. A spare makes its ROS context and DDS participant before
that line (with a hidden node that keeps it): a participant created right after SIGKILLs can hang
in Fast DDS's shared memory (RELIABILITY.md), and a spare that is not ready in time is replaced.
"""
from __future__ import annotations

import math
import os
import pathlib
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from pantograph_msgs.msg import ControllerState, JointReference, VoltageCommand
from pantograph_msgs.srv import ResetSimulation, StartTrajectory

import ros_testing
from ros_testing import (clean_stale_fastdds_shm, domain_apart, executable, held_before_zero,
                         voltage_steps, wait_for, wait_quietly, write_node_parameters)
from test_faults_common import PARAMS_FILE

RATE = 250.0
PERIOD_NS = int(1e9 / RATE)
#: The kill suite's own ROS domain (its nodes, spares and probe: ``ros_testing.domain_apart``)
KILL_DOMAIN = domain_apart(101)
WATCHDOG_PERIODS = 20  # pantograph.yaml
SIM = {"use_sim_time": True}
#: role -> (distribution, package, executable, node name, parameters over the YAML's)
NODES = {
    "recorder": ("pantograph-control", "pantograph_control", "recorder", "recorder", SIM),
    "driver": ("pantograph-sim", "pantograph_sim", "simulator", "simulator",
               {"mode": "lockstep", "lockstep_timeout": 0.05, "lockstep_retries": 0,
                "diagnostics_rate": 20.0}),
    "observer": ("pantograph-control", "pantograph_control", "observer", "observer", SIM),
    "controller": ("pantograph-control", "pantograph_control", "controller", "controller", SIM),
    "ik": ("pantograph-kinematics", "pantograph_kinematics", "ik", "ik", SIM),
    # path_sample_period 50 ms (the YAML: 5 ms): a `path` message 10x smaller, published 10x faster
    "trajectory_generator": ("pantograph-kinematics", "pantograph_kinematics",
                             "trajectory_generator",
                             "trajectory_generator", {**SIM, "path_sample_period": 0.05}),
}
#: Roles restarted after their kill (the recorder is not: its bag is what is checked).
RESTARTED = ("driver", "observer", "controller", "ik", "trajectory_generator")
#: joint_states silence after which ``recover`` takes the driver for wedged [ns] (the lockstep
#: driver ticks on its own within lockstep_timeout when no command comes)
DRIVER_SILENCE_NS = 2_000_000_000
#: How every node process is started: the executable's console-script entry point (the ``main`` the
#: installed script calls), run at once ("now") or, for a warm spare, after "go" on its stdin (its
#: ROS context and DDS participant made beforehand, with a hidden node that keeps it); SIGUSR1
#: prints every thread's Python stack to its log (for a node that hangs).
LAUNCHER = r"""
import faulthandler, signal
faulthandler.register(signal.SIGUSR1, all_threads=True)
import importlib.metadata as md, sys
dist, name, when = sys.argv[1], sys.argv[2], sys.argv[3]
entry = next(e for e in md.distribution(dist).entry_points
             if e.group == "console_scripts" and e.name == name)
main = entry.load()
if when == "spare":
    # the spare's DDS participant now, at the stack's start, not at the restart after a kill: a
    # participant created after SIGKILLs can hang in Fast DDS's shared memory (RELIABILITY.md); the
    # node's own rclpy.init then finds rclpy initialised (the same arguments) and is skipped
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=sys.argv[4:], signal_handler_options=SignalHandlerOptions.NO)
    keeper = rclpy.create_node(f"_spare_{name}", start_parameter_services=False,
                               enable_rosout=False)
    rclpy.init = lambda *args, **kwargs: None
    print("spare ready", flush=True)
    if sys.stdin.readline().strip() != "go":
        sys.exit(0)
# every node's main spins through node_spinning.run_node, which looks spin_nodes up there
import pantograph_common.node_spinning as spinning_module
spin_nodes = spinning_module.spin_nodes
def spinning(*args, **kwargs):
    print("node spinning", flush=True)  # the node is built: its participant and endpoints exist
    return spin_nodes(*args, **kwargs)
spinning_module.spin_nodes = spinning
sys.argv = sys.argv[4:]
sys.exit(main())
"""
MAX_TRACKING_ERROR = 0.01  # [m]: the precondition of a kill (on the circle, after its approach)
RESUMED_ERROR = 0.005  # [m]: tracking is back after a restart when it stays below this for 0.25 s
# [V per tick]: the least bound on the resumed voltage's steps (a jump would be the full state
# feedback at once, several V for the error the path built up while the loop was down)
MAX_STEP = 1.0
# the ticks after a restart the ramp is checked over (where a restart's jump would be; later the
# error the outage built up is being corrected, with larger steps)
RAMP_TICKS = 10
HOLD = 0.005  # [m]: end effector to the last reference while the reference stream is dead


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Child:
    """One child process in its own session, its output in a log file."""

    def __init__(self, argv: list[str], log: pathlib.Path, stdin: bool = False) -> None:
        self.log_path = log
        self.activated = False  # a spare told to run its node
        self._log = open(log, "ab")
        self.popen = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                      env={**os.environ, "ROS_DOMAIN_ID": str(KILL_DOMAIN)},
                                      stdin=subprocess.PIPE if stdin else None,
                                      start_new_session=True)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
        self.popen.wait(timeout=10)

    def stop(self) -> None:
        if self.popen.stdin is not None and not self.activated and self.popen.poll() is None:
            self.popen.stdin.close()  # an unused spare exits at the end of its input
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()
        self._log.close()


class Monitor:
    """The test's view of the running stack: the loop topics, spun in a background thread."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=KILL_DOMAIN)
        self.node = rclpy.create_node(f"kill_probe_{os.getpid()}", namespace="/pantograph",
                                      context=self.context)
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.joint: list[tuple] = []  # (stamp ns, p0, p1, e0, e1, wall ns)
        self.cmd: list[tuple] = []  # (stamp ns, v0, v1, wall ns)
        self.ref: list[tuple] = []  # (stamp ns, x, y, wall ns)
        self.driver_diag: list[tuple] = []  # (wall ns, values)
        # wall ns of the generator's statuses (its ROS-time timer)
        self.generator_diag: list[int] = []
        sub = self.node.create_subscription
        sub(JointState, "joint_states",
            lambda m: self.joint.append((ns(m.header.stamp), *m.position, *m.effort,
                                         time.time_ns())), deep)
        sub(VoltageCommand, "cmd_voltage",
            lambda m: self.cmd.append((ns(m.header.stamp), *m.voltage, time.time_ns())), deep)
        sub(PointStamped, "reference/ee",
            lambda m: self.ref.append((ns(m.header.stamp), m.point.x, m.point.y, time.time_ns())),
            deep)
        self.controller_diag: dict[str, str] = {}  # the newest controller /diagnostics values
        self.joint_ref: list[int] = []  # wall ns of each reference/joints
        # (stamp ns, angle a, angle b [rad]) of each reference/joints
        self.joint_refs: list[tuple] = []
        sub(JointReference, "reference/joints", self._on_joint_ref, deep)
        # (stamp ns, reference a, reference b [rad]) from controller/state
        self.held: list[tuple] = []
        sub(ControllerState, "controller/state",
            lambda m: self.held.append((ns(m.header.stamp), *m.reference)), deep)
        self._clients: dict[str, object] = {}  # one per service, kept (see call)
        # name -> (rows converted, array): see array
        self._arrays: dict[str, tuple[int, np.ndarray]] = {}
        self.spin_errors: list[str] = []  # what the spin thread caught (printed with a failure)
        sub(DiagnosticArray, "/diagnostics", self._on_diagnostics, deep)
        from rclpy.experimental import EventsExecutor

        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        """Spin until closed.

        An exception in one callback or event is recorded and spinning goes on: a dead spin thread
        would leave the probe deaf (no simulated time, no /diagnostics) for every later case of the
        module, which then fail for it.
        """
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 -- recorded, printed with the failing test's report
                self.spin_errors.append(traceback.format_exc())
                del self.spin_errors[:-100]

    def _on_joint_ref(self, msg: JointReference) -> None:
        self.joint_refs.append((ns(msg.header.stamp), msg.position[0], msg.position[1]))
        self.joint_ref.append(time.time_ns())

    def sync(self) -> float:
        """Wait until the probe has taken every joint_states the driver published; return [s].

        Every joint_states published before the driver answers a request; return the wall time it
        took [s]. A starved probe's spin thread lags the stack (a
        backlog of the loop's topics, which its depth-5000 readers keep): its newest joint_states,
        its ``sim_now``, is then that far behind the simulated time (5 s, 1.4 s of wall time, seen
        with both cores loaded beside the lockstep stack). The answer of the driver's
        get_parameters comes through the same transport, after the joint_states published before
        it. (A marker the probe sends itself does not: Fast DDS hands it over within the process.)
        """
        started = time.monotonic()
        self.call(GetParameters, "simulator/get_parameters", GetParameters.Request())
        return time.monotonic() - started

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "servo driver" in status.name:
                self.driver_diag.append((time.time_ns(), {kv.key: kv.value
                                                          for kv in status.values}))
            elif "trajectory generator" in status.name:
                self.generator_diag.append(time.time_ns())
            elif status.name.endswith(": controller"):
                self.controller_diag = {kv.key: kv.value for kv in status.values}

    def call(self, srv_type, name: str, request, timeout: float = 30.0):
        """Call a service; re-send every 3 s.

        A killed server stays in the graph for a while, and a request sent before the client
        matched the restarted one is not delivered.

        One client per service for the module, never destroyed while the spin thread runs: the
        EventsExecutor raises InvalidHandle on an event (a late answer to a re-sent request) for
        a client destroyed meanwhile, and its spin thread died of that.
        """
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        deadline = time.monotonic() + timeout
        while True:
            wait_for(client.service_is_ready, timeout, f"service {name}")
            future = client.call_async(request)
            try:
                wait_for(future.done, min(3.0, max(deadline - time.monotonic(), 0.1)),
                         f"the answer of {name}")
                return future.result()
            except AssertionError:
                client.remove_pending_request(future)
                if time.monotonic() > deadline:
                    raise

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5)
        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    # ---------------------------------------------------------------- views
    def array(self, name: str) -> np.ndarray:
        """Return the rows of ``name`` received so far as a float array, converted incrementally.

        The whole list converted on every poll of a wait cost the test process a growing share of a
        core (tens of thousands of rows), CPU the stack in lockstep beside it lacked.
        """
        rows = getattr(self, name)
        width = {"joint": 6}.get(name, 4)
        done, converted = self._arrays.get(name, (0, np.zeros((0, width))))
        n = len(rows)
        if n < done:  # the list was replaced
            done, converted = 0, np.zeros((0, width))
        if n > done:
            converted = np.concatenate([converted, np.array(rows[done:n],
                                                            dtype=float).reshape(-1, width)])
            converted.flags.writeable = False  # shared by the callers: none may change it
            self._arrays[name] = (n, converted)
        return converted

    def end_effector(self) -> np.ndarray:
        """(stamp, x, y, wall) of the measured end effector.

        FK of joint_states (the ik, which publishes end_effector, is one of the nodes killed).
        """
        from pantograph_kinematics.kinematics import forward_kinematics

        js = self.since_clock_restart(self.array("joint"))
        x, y = forward_kinematics(js[:, 1], js[:, 2], nan_on_invalid=True)
        return np.column_stack([js[:, 0], x, y, js[:, 5]])

    def sim_now(self) -> int:
        """Return the simulated time of the newest joint_states [ns]."""
        return int(self.joint[-1][0]) if self.joint else 0

    @staticmethod
    def since_clock_restart(rows: np.ndarray) -> np.ndarray:
        """Return the rows after the last backward jump of the stamps (a restarted simulator)."""
        back = np.nonzero(np.diff(rows[:, 0]) < -1e9)[0]
        return rows[back[-1] + 1:] if len(back) else rows

    def tracking_error(self, t_from: float, t_to: float) -> np.ndarray:
        """|end effector - reference| [m] at the end-effector stamps in [t_from, t_to] (sim ns)."""
        ee = self.end_effector()
        ref = self.since_clock_restart(self.array("ref"))
        ee = ee[(ee[:, 0] >= t_from) & (ee[:, 0] <= t_to)]
        if len(ee) == 0 or len(ref) < 2:
            return np.zeros(0)
        rx = np.interp(ee[:, 0], ref[:, 0], ref[:, 1])
        ry = np.interp(ee[:, 0], ref[:, 0], ref[:, 2])
        return np.hypot(ee[:, 1] - rx, ee[:, 2] - ry)

    def wait_sim(self, seconds: float, timeout: float = 30.0) -> None:
        """Wait until ``seconds`` of simulated time have passed."""
        target = self.sim_now() + seconds * 1e9
        wait_for(lambda: self.sim_now() >= target, timeout, f"{seconds} s of simulated time")

    def driver(self, key: str):
        return self.driver_diag[-1][1].get(key) if self.driver_diag else None

    def driver_report(self) -> str:
        """Describe the driver's newest /diagnostics, its age and its states over the last 5 s.

        For failure messages.
        """
        if not self.driver_diag:
            return "no /diagnostics from the driver"
        t, values = self.driver_diag[-1]
        states = [(round((tt - t) * 1e-9, 2), v.get("state")) for tt, v in list(self.driver_diag)
                  if tt > t - 5e9]
        changes = [s for i, s in enumerate(states) if i == 0 or s[1] != states[i - 1][1]]
        return (
            f"newest {(time.time_ns() - t) * 1e-9:.2f} s ago: {values}; states over the 5 s "
            f"before it (s, state): {changes}; newest joint_states (stamp s, effort V): "
            f"{[(round(j[0] * 1e-9, 3), j[3], j[4]) for j in self.joint[-3:]]}")

    def driver_states_since(self, wall_ns: float) -> set[str]:
        return {values["state"] for t, values in list(self.driver_diag) if t >= wall_ns}


class Stack:
    """The stack's processes, a warm spare per restarted node, and the monitor."""

    def __init__(self, tmp: pathlib.Path) -> None:
        self.tmp = tmp
        self.bag = tmp / "bag"
        self.path_end = 0  # simulated time the running path ends [ns]
        self.children: dict[str, Child] = {}
        self.dead: dict[str, Child] = {}
        self.spares: dict[str, Child] = {}
        # the first process of each role logs to <role>.1.log
        self.generation = {role: 1 for role in NODES}
        self.monitor = Monitor()

    def start_nodes(self) -> None:
        for role in NODES:
            self.children[role] = Child(self.launcher(role, "now"), self.tmp / f"{role}.1.log")

    def launcher(self, role: str, when: str) -> list[str]:
        dist, _, exe, _, _ = NODES[role]
        return [sys.executable, "-c", LAUNCHER, dist, exe, when, *self.argv(role)]

    def stacks(self) -> str:
        """Every running node's Python stacks (SIGUSR1) and the tail of its log."""
        for child in self.children.values():
            if child.popen.poll() is None:
                os.kill(child.popen.pid, signal.SIGUSR1)
        time.sleep(1.0)
        errors = self.monitor.spin_errors
        probe = f"--- the probe's spin thread caught {len(errors)} exceptions" + (
            f", the last:\n{errors[-1]}" if errors else "")
        return "\n".join([*(f"--- {role}:\n{child.output()[-4000:]}" for role,
                            child in self.children.items()), probe])

    def argv(self, role: str) -> list[str]:
        """Return the executable with the YAML and, after it.

        A node-specific file of this test's values (a ``-p`` on the command line loses against the
        YAML's node-specific entries).
        """
        _, package, exe, node, values = NODES[role]
        overrides = self.tmp / f"{role}.yaml"
        if not overrides.exists():  # written once: a starting node may be reading it
            values = {"rate": RATE, **values, **({"path": str(self.bag)} if role == "recorder"
                                                 else {})}
            write_node_parameters(overrides, node, values)
        return [str(executable(package, exe)), "--ros-args", "--params-file", str(PARAMS_FILE),
                "--params-file", str(overrides)]

    def _spare(self, role: str) -> Child:
        self.generation[role] += 1
        return Child(self.launcher(role, "spare"), self.tmp
                     / f"{role}.{self.generation[role]}.log", stdin=True)

    def start_spares(self) -> None:
        for role in RESTARTED:
            self.spares[role] = self._spare(role)

    def kill(self, role: str) -> None:
        self.children[role].kill()
        self.dead[role] = self.children.pop(role)

    def restart(self, role: str) -> None:
        """Make the warm spare the node (its main() runs now) and start a new spare.

        As a supervisor would: a spare that is not ready in 30 s, or a node that is not spinning 20
        s after "go" (hung in Fast DDS making its participant or an endpoint: RELIABILITY.md), has
        its Python stacks written to its log, is killed, the domain's stale shared-memory files are
        removed, and another spare takes its place (3 attempts).
        """
        spare = self.spares.pop(role)
        for attempt in range(3):
            ready = ("spare ready" in spare.output()
                     or wait_quietly(lambda: "spare ready" in spare.output(), 30))
            if ready:
                spare.popen.stdin.write(b"go\n")
                spare.popen.stdin.flush()
                spare.activated = True
                if wait_quietly(lambda: "node spinning" in spare.output(), 20):
                    break
            if attempt == 2:
                raise AssertionError(
                    f"the {role} did not come up in 3 attempts:\n{spare.output()[-4000:]}")
            os.kill(spare.popen.pid, signal.SIGUSR1)
            time.sleep(1.0)
            spare.kill()
            self.dead[f"{role} attempt {attempt + 1}"] = spare
            clean_stale_fastdds_shm(KILL_DOMAIN)
            spare = self._spare(role)
        if role == "driver":  # judge the driver by the new process's /diagnostics only
            self.monitor.driver_diag = []
        self.children[role] = spare
        self.spares[role] = self._spare(role)

    def alive(self) -> None:
        for role, child in self.children.items():
            assert child.popen.poll() is None, f"{role} died:\n{child.output()[-3000:]}"

    def close(self) -> None:
        self.monitor.close()
        for spare in self.spares.values():  # unused spares exit at the end of their input
            if spare.popen.stdin is not None and spare.popen.poll() is None:
                spare.popen.stdin.close()
        if "driver" in self.children:  # the driver first (0 V), then the others together
            self.children["driver"].stop()
        for child in [c for r, c in self.children.items() if r
                      != "driver"] + list(self.dead.values()):
            if child.popen.poll() is None:
                child.popen.send_signal(signal.SIGINT)
        for child in [c for r, c in self.children.items() if r
                      != "driver"] + list(self.dead.values()) \
                + list(self.spares.values()):
            child.stop()


@pytest.fixture(scope="module")
def stack(rclpy_context, tmp_path_factory):
    # what earlier kills of this domain left (none on a fresh machine)
    clean_stale_fastdds_shm(KILL_DOMAIN)
    s = Stack(tmp_path_factory.mktemp("kill"))
    try:
        # the spares first: their imports and participants load both cores for seconds, and a
        # recorder starved meanwhile loses what the publishers' history no longer holds
        s.start_spares()
        for role, spare in s.spares.items():
            wait_for(lambda: "spare ready" in spare.output(), 120, f"the spare {role}")
        s.start_nodes()
        try:
            wait_for(lambda: len(s.monitor.cmd) > 50, 120, "the loop to run (cmd_voltage flowing)")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the nodes:\n{s.stacks()}") from None
        yield s
    finally:
        s.close()


@pytest.fixture(autouse=True)
def stacks_on_failure(request, stack):
    """After a failing test: every running node's Python stacks and log tail (SIGUSR1).

    Printed into the test's report (a node hanging in Fast DDS shows there; see RELIABILITY.md).
    """
    yield
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed:
        print(f"the nodes after the failure:\n{stack.stacks()}")


# -------------------------------------------------------------------------------- helpers
def recover(stack: Stack) -> None:
    """After a test that left the stack broken (a failing test: see RELIABILITY.md).

    Acknowledge, put the plant at rest at the default centre, enable, and give the observer, the
    controller the generator and the ik fresh processes (their state is stale after the fault, or
    their data did not flow after a restart).
    """
    from pantograph_kinematics.kinematics import inverse_kinematics

    m = stack.monitor
    # a driver that ticks no more is wedged in a publish (a Fast DDS shared-memory port whose lock
    # a SIGKILLed node held: RELIABILITY 25; CI at 1a24c3c, its stacks in publisher.publish): it
    # cannot answer the services below, so it gets a fresh process first
    if not m.joint or m.joint[-1][5] < time.time_ns() - DRIVER_SILENCE_NS:
        print(
            "recover: no joint_states for "
            f"{(time.time_ns() - (m.joint[-1][5] if m.joint else 0)) * 1e-9:.1f} s: a fresh "
            f"driver process\n{stack.stacks()}")
        if "driver" in stack.children:
            stack.kill("driver")
        stack.restart("driver")
        t_restart = time.time_ns()
        wait_for(lambda: m.joint and m.joint[-1][5] > t_restart, 60,
                 "joint_states from the fresh driver")
    reset = ResetSimulation.Request(position=[float(a) for a in inverse_kinematics(0.1524,
                                                                                   0.1524)])
    for srv, name, request in ((SetBool, "driver/enable", SetBool.Request(data=False)),
                               (ResetSimulation, "sim/reset", reset),
                               (SetBool, "driver/enable", SetBool.Request(data=True))):
        reply = m.call(srv, name, request)
        assert reply.success, reply.message
    t_wall = time.time_ns()
    for role in ("observer", "controller", "trajectory_generator", "ik"):
        if role in stack.children:
            stack.kill(role)
        stack.restart(role)
    wait_for(lambda: m.cmd and m.cmd[-1][3] > t_wall, 60, "commands from the fresh controller")
    wait_for(lambda: m.generator_diag and m.generator_diag[-1] > t_wall, 60,
             "the fresh generator's clock")


def start_path(m: Monitor, request: StartTrajectory.Request) -> StartTrajectory.Response:
    """Start a path, asking again while a (re)started generator refuses.

    It refuses until it has heard /clock and the ik's end_effector (discovery between processes
    takes a moment).
    """
    replies = []

    def accepted() -> bool:
        replies.append(m.call(StartTrajectory, "trajectory_generator/start", request))
        if not replies[-1].success and ("end_effector" in replies[-1].message
                                        or "/clock" in replies[-1].message):
            time.sleep(0.1)
            return False
        return True

    wait_for(accepted, 20, "the generator to know the end effector")
    assert replies[-1].success, replies[-1].message
    return replies[-1]


def ensure_tracking(stack: Stack) -> None:
    """Precondition of every kill.

    The driver ENABLED, commands flowing, a circle tracked within 10 mm with >= 8 s of simulated
    time to go. A test that left the stack broken is cleaned up by ``recover``.
    """
    m = stack.monitor
    for role in RESTARTED:  # a test that failed before its restart
        if role not in stack.children:
            stack.restart(role)
    stack.alive()
    now = m.sim_now()
    error = m.tracking_error(now - 5e8, now)
    tracked = len(error) > 0 and error.max() <= MAX_TRACKING_ERROR
    commanding = bool(m.cmd) and m.cmd[-1][3] > time.time_ns() - 5e8
    broken = m.driver("state") != "ENABLED" or (stack.path_end > 0 and not (tracked
                                                                            and commanding))
    if broken:
        recover(stack)
    if broken or stack.path_end < m.sim_now() + 8e9:
        request = StartTrajectory.Request()
        request.spec.shape = "circle"
        request.spec.revolutions = 8.0
        reply = start_path(m, request)
        stack.path_end = m.sim_now() + int(reply.duration * 1e9)

    def tracking() -> bool:  # the approach to the circle done, the circle tracked
        now = m.sim_now()
        error = m.tracking_error(now - 5e8, now)
        return (len(error) > 20 and error.max() < MAX_TRACKING_ERROR
                and m.driver("state") == "ENABLED")

    try:
        wait_for(tracking, 30, "the stack to track the circle")
    except AssertionError:
        now = m.sim_now()
        error = m.tracking_error(now - 5e8, now)
        raise AssertionError(
            "precondition: the stack does not track the circle before the kill (max error "
            f"{error.max() if len(error) else math.nan:.4f} m, driver {m.driver('state')}: "
            f"{m.driver_diag[-1][1] if m.driver_diag else None})") from None


def assert_zero_volts_within_watchdog(m: Monitor, trips_before: int) -> None:
    """Check the commands stopped at the kill.

    The driver held the last one for at most ``watchdog_periods`` ticks, then applied 0 V on every
    tick, went on ticking and counted a watchdog trip. The hold starts at the tick after the last
    command the probe saw, or later where the applied voltage changed after it
    (:func:`ros_testing.held_before_zero`).

    Judged on the driver's applied voltage (joint_states effort) and its stamps, not on the
    commands the probe received: a probe starved of CPU for longer than the publishers' history can
    miss the last commands (seen: it took an earlier command for the last one).
    """
    def applied() -> np.ndarray:  # (stamp, e0, e1), one row per tick
        js = m.since_clock_restart(m.array("joint"))
        _, first = np.unique(js[:, 0], return_index=True)
        return js[np.sort(first)][:, [0, 3, 4]]

    def zeros_at_end(rows: np.ndarray) -> int:
        nonzero = np.nonzero(np.any(rows[:, 1:3] != 0.0, axis=1))[0]
        return len(rows) - (nonzero[-1] + 1 if len(nonzero) else 0)

    seen: dict[str, np.ndarray] = {}

    # the rows judged are the ones that met it (ticks go on arriving)
    def ten_zero_ticks() -> bool:
        seen["rows"] = applied()
        return zeros_at_end(seen["rows"]) >= 10

    wait_for(ten_zero_ticks, 30, "the driver to apply 0 V on 10 ticks in a row")
    rows = seen["rows"]
    r, z = held_before_zero(rows, m.since_clock_restart(m.array("cmd"))[:, 0].max())
    held = rows[z - 1, 1:3]
    hold_ticks = int(round((rows[z, 0] - rows[r, 0]) / PERIOD_NS))
    assert hold_ticks <= WATCHDOG_PERIODS + 1, (
        f"the last command {held.round(3).tolist()} V was held for {hold_ticks} ticks before 0 V "
        f"(the watchdog allows {WATCHDOG_PERIODS}); applied "
        f"{rows[max(r - 3, 0):z + 3].round(3).tolist()}")
    # (the zero-order hold tick by tick is checked in test_faults_driver.py)
    try:
        wait_for(lambda: int(m.driver("watchdog_trips")) > trips_before, 15,
                 "a watchdog trip on /diagnostics")
    except AssertionError:
        raise AssertionError(
            f"no watchdog trip on /diagnostics within 15 s: {m.driver_report()}") from None


def reference_timeline(m: Monitor, kill: tuple[int, int]) -> str:
    """Describe the references around the kill, for a failure message.

    The last reference/joints the probe received and every change of the reference the
    controller reported from 0.1 s before the kill, as (simulated s after the
    probe's view of the kill, x, y [mm]), with the controller's /diagnostics.
    """
    from pantograph_kinematics.kinematics import forward_kinematics

    t_before, t_after = kill

    def rows(name: str) -> np.ndarray:
        a = m.since_clock_restart(np.array(list(getattr(m, name)), dtype=float).reshape(-1, 3))
        xy = np.column_stack(forward_kinematics(a[:, 1], a[:, 2])) * 1e3
        return np.column_stack([(a[:, 0] - t_before) * 1e-9, xy]).round(3)

    refs = rows("joint_refs")
    held = rows("held")
    held = held[held[:, 0] > -0.1]
    changes = held[np.r_[True, np.hypot(*np.diff(held[:, 1:], axis=0).T)
                         > 1e-3]] if len(held) else held
    return (f"killed between {(t_after - t_before) * 1e-9:.3f} s of simulated time, the probe now "
            f"{(m.sim_now() - t_before) * 1e-9:.3f} s after; last reference/joints "
            f"{refs[-3:].tolist()}; controller/state reference changes {changes[:12].tolist()} "
            f"({len(changes)}); controller {m.controller_diag}")


def assert_holds_last_reference(m: Monitor, kill: tuple[int, int]) -> None:
    """No watchdog trip: the controller keeps commanding and holds one reference.

    One of the last reference/joints it was sent before the kill, and the end effector holds there.
    ``kill``: the simulated times [ns] the probe was at, caught up (``Monitor.sync``), just before
    and just after the kill.
    """
    t_before, t_after = kill
    trips = int(m.driver("watchdog_trips"))
    commanded = m.since_clock_restart(m.array("cmd"))[:, 0].max()
    m.wait_sim(0.6)
    m.sync()  # the window below by the simulated time now, not by a lagging view of it
    # lockstep: the simulated time runs on only while commands answer the ticks
    assert m.since_clock_restart(m.array("cmd"))[:, 0].max() >= commanded + 5e8, (
        "the controller stopped commanding")
    assert int(m.driver("watchdog_trips")) == trips
    from pantograph_kinematics.kinematics import forward_kinematics

    # the reference the controller holds, as it reports it on controller/state: judged there, not
    # against the probe's last reference/joints (a starved probe's reliable reader loses what the
    # killed ik had not yet delivered to it: 5.4 mm, 0.2 s of the circle, in CI)
    window = m.sim_now() - 2e8
    assert window > t_after, "less than 0.2 s of simulated time after the kill"
    held = m.since_clock_restart(np.array(list(m.held), dtype=float).reshape(-1, 3))
    held = held[held[:, 0] > window]
    assert len(held) > 10, f"{len(held)} controller/state in the last 0.2 s of simulated time"
    held_xy = np.column_stack(forward_kinematics(held[:, 1], held[:, 2]))
    spread = np.hypot(*(held_xy - held_xy[0]).T).max()
    assert spread < 1e-4, (
        f"the controller's reference moves by {spread * 1e3:.2f} mm while the stream is dead; "
        f"{reference_timeline(m, kill)}")
    # what the controller was following before the kill: the reference/joints the probe received
    # and the references the controller reported on controller/state (carried forward by at most
    # MAX_EXTRAPOLATION, 20 ms: 0.5 mm on the circle), stamped in the simulated second before it
    # (the probe may not have every reference/joints of a node restarted by an earlier case: CI)
    before = []
    for rows in (m.joint_refs, m.held):
        rows = m.since_clock_restart(np.array(list(rows), dtype=float).reshape(-1, 3))
        before.append(rows[(rows[:, 0] > t_before - 1e9) & (rows[:, 0] <= t_after + 1e8)])
    before = np.concatenate(before)
    assert len(before), (
        "neither reference/joints nor controller/state in the simulated second before the kill")
    before_xy = np.column_stack(forward_kinematics(before[:, 1], before[:, 2]))
    apart = np.hypot(*(before_xy - held_xy[0]).T).min()
    assert apart < 1e-3, (
        f"the held reference is {apart * 1e3:.2f} mm from every reference followed before the "
        f"kill; {reference_timeline(m, kill)}")
    ee = m.end_effector()
    ee = ee[ee[:, 0] > window, 1:3]
    assert len(ee) > 10
    drift = np.hypot(*(ee - held_xy[0]).T).max()
    assert drift < HOLD, f"the end effector is {drift * 1e3:.1f} mm from the held reference"


def assert_tracking_resumes(m: Monitor, t_restart_wall: int) -> None:
    """Tracking back below 5 mm (over 0.25 s of simulated time) after the restart.

    And the driver ENABLED all the while (no e-stop).
    """
    def back() -> bool:
        now = m.sim_now()
        error = m.tracking_error(now - 2.5e8, now)
        return len(error) > 10 and error.max() < RESUMED_ERROR

    wait_for(back, 15, "the tracking error to come back below 5 mm")
    # the driver's /diagnostics (20 Hz) since the restart: at least one, all ENABLED
    wait_for(lambda: m.driver_states_since(t_restart_wall), 10,
             "the driver's /diagnostics after the restart")
    states = m.driver_states_since(t_restart_wall)
    assert states == {
        "ENABLED"}, f"driver states after the restart: {states}: {m.driver('reason')}"


def normal_voltage_step(m: Monitor) -> float:
    """Return the largest per-tick voltage change of the running loop.

    Over the last 0.5 s (simulated) of joint_states, the window in which the tracking was just
    checked: what tracking with encoder quantisation, the dead-zone compensation and the Kalman
    velocity makes anyway (0.4-0.7 V).
    """
    js = m.since_clock_restart(m.array("joint"))
    _, first = np.unique(js[:, 0], return_index=True)
    js = js[np.sort(first)]
    recent = js[js[:, 0] >= js[-1, 0] - 5e8][:, [0, 3, 4]]
    return float(voltage_steps(recent, PERIOD_NS).max()) if len(recent) > 2 else 0.0


def assert_resumes_bumpless(m: Monitor, t_restart_wall: int, normal_step: float) -> None:
    """Commands again; the voltage the driver applies resumes without a jump.

    The voltage (joint_states effort) resumes from the 0 V it applied while the loop was down: from
    the last 0-V tick on, over RAMP_TICKS ticks, it changes per tick by no more than the running
    loop did before the kill (x 1.25) or MAX_STEP, whichever is larger (a jump is the full state
    feedback of the error the path built up while the loop was down: several volts at once); no
    e-stop; tracking back within 5 mm.

    Judged on the driver's applied voltage, not on the commands the probe receives: a restarted
    controller's publisher matches the driver before it matches the probe, so the probe may miss
    its first commands (and the ramp seen from the third command on looks like a step). The first
    command after a restart is exactly 0 V (bumpless from the 0 V applied), so the first non-zero
    voltage is already the ramp's second step.
    """
    wait_for(lambda: m.cmd and m.cmd[-1][3] > t_restart_wall, 30, "commands after the restart")

    # (stamp, e0, e1) from the last 0-V tick before a command is applied on
    def applied() -> np.ndarray:
        js = m.since_clock_restart(m.array("joint"))
        js = js[js[:, 5] > t_restart_wall]
        _, first = np.unique(js[:, 0], return_index=True)  # a repeated lockstep tick counts once
        js = js[np.sort(first)]
        on = np.nonzero(np.any(js[:, 3:5] != 0.0, axis=1))[0]
        return js[max(on[0] - 1, 0):, [0, 3, 4]] if len(on) else np.zeros((0, 3))

    wait_for(lambda: len(applied()) > RAMP_TICKS, 15,
             f"{RAMP_TICKS} ticks of applied voltage after the restart")
    volts = applied()[:RAMP_TICKS + 1]
    if np.any(volts[0, 1:3] != 0.0):  # the probe saw no 0-V tick first (a restarted driver's early
        # ticks missed): the ramp went on for the ticks before the first one seen
        volts = np.vstack([[0.0, 0.0, 0.0], volts])
    steps = voltage_steps(volts, PERIOD_NS)
    bound = max(MAX_STEP, 1.25 * normal_step)
    cmd = m.array("cmd")
    context = (
        f"applied {volts[:5].round(3).tolist()}; steps {steps.round(2).tolist()}; the running "
        f"loop's largest step before the kill {normal_step:.2f} V; commands after the restart "
        f"{cmd[cmd[:, 3] > t_restart_wall][:3, :3].round(3).tolist()}; controller "
        f"{m.controller_diag}")
    assert steps.max() <= bound, (
        f"the applied voltage steps by {steps.max():.2f} V in one tick after the restart "
        f"({context})")
    assert_tracking_resumes(m, t_restart_wall)


def fresh_precondition(stack: Stack) -> None:
    """Fresh processes for every node but the driver, and a new path.

    A restarted node whose data never flowed passed ensure_tracking's checks once, as the driver
    stayed ENABLED, and failed the second attempt the same way.
    """
    recover(stack)
    stack.path_end = 0


#: Run a kill case again (from a fresh precondition: ``ensure_tracking`` recovers a broken stack)
#: if its first attempt fails: a starved machine or a Fast DDS hang after the kills
#: (RELIABILITY.md) can fail an attempt without the stack being at fault, while a regression fails
#: both. The first attempt's failure and every node's stacks are printed into the report.
retried_once = ros_testing.retried_once(fresh_precondition,
                                        lambda stack: f"the nodes:\n{stack.stacks()}")


# -------------------------------------------------------------------------------- tests
def test_sigkill_recorder_bag_recovers_up_to_the_last_chunk(stack):
    """MCAP without footer and summary.

    Mcap's StreamReader yields every record up to the last complete chunk (then EndOfFile at the
    torn one); rosbags cannot open it (no metadata.yaml).
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    from rclpy.serialization import deserialize_message

    m = stack.monitor
    ensure_tracking(stack)
    # at least one complete chunk (1 MiB) on disk before the kill
    wait_for(lambda: any(f.stat().st_size > 1.2 * 2 ** 20 for f in stack.bag.glob("*.mcap")), 180,
             "the recorder's first chunk")
    stack.kill("recorder")
    t_kill = m.sim_now()
    files = list(stack.bag.glob("*.mcap"))
    assert len(files) == 1 and not (stack.bag / "metadata.yaml").exists()
    size = files[0].stat().st_size
    channels: dict[int, str] = {}
    stamps: list[int] = []
    torn = False
    with open(files[0], "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif (isinstance(record, Message)
                      and channels.get(record.channel_id) == "/pantograph/joint_states"):
                    stamps.append(ns(deserialize_message(record.data, JointState).header.stamp))
        # the torn end: inside a record header or inside its body
        except (EndOfFile, struct.error):
            torn = True
    assert torn, "the killed recorder's MCAP file has a footer"
    recovered = np.unique(stamps)  # lockstep: a repeated tick is republished with its stamp
    assert len(recovered) > RATE, "less than 1 s of joint_states recovered"
    seen = np.unique(m.array("joint")[:, 0])
    window = seen[(seen >= recovered[0]) & (seen <= recovered[-1])]
    missing = np.setdiff1d(window, recovered)
    # every joint_states up to the last chunk is there, except where the recorder was starved of
    # CPU for longer than the publishers' history: with LOOP_QOS's depth 100 (0.4 s at 250 Hz,
    # ~0.15 s of wall time in lockstep) as the publishers' history, 12 processes on 2 cores and
    # other jobs beside them lost 6 of ~3000 once, one run of 18 ticks another time, and 92 of
    # 1896 in CI; since the stream publishers keep STREAM_QOS's 1000 (4 s at 250 Hz) the stall
    # must be ten times longer (RELIABILITY.md; test_recorder.py stops a recorder 0.3 s at 1 kHz
    # and loses nothing). Recovery after the kill is what is checked here: up to 1 % in stalls.
    stalls = np.split(missing, np.nonzero(np.diff(missing) > 1.5 * PERIOD_NS)[0]
                      + 1) if len(missing) else []
    assert len(missing) <= 0.01 * len(window), (
        f"{len(missing)} of {len(window)} joint_states the probe saw are missing from the "
        f"recovered bag, in {len(stalls)} runs of {[len(r) for r in stalls]} ticks")
    # the torn tail is at most about one chunk (rosbags closes a chunk at 1 MiB) of recording
    seconds_per_byte = (t_kill - min(seen[0], recovered[0])) / size
    assert recovered[-1] >= t_kill - 1.5 * 2 ** 20 * seconds_per_byte, "more than one chunk lost"
    from rosbags.rosbag2 import Reader

    with pytest.raises(Exception, match="metadata"):
        Reader(stack.bag).open()


def kill_and_hold(stack: Stack, role: str) -> None:
    """Kill ``role`` while the circle is tracked; the controller holds the last reference."""
    ensure_tracking(stack)
    m = stack.monitor
    m.sync()  # the probe may lag the lockstep stack by seconds of simulated time
    t_before = m.sim_now()
    stack.kill(role)
    m.sync()
    assert_holds_last_reference(m, (t_before, m.sim_now()))


@retried_once
def test_sigkill_ik_holds_then_resumes(stack):
    m = stack.monitor
    kill_and_hold(stack, "ik")
    t_restart = time.time_ns()
    stack.restart("ik")
    wait_for(lambda: m.joint_ref and m.joint_ref[-1] > t_restart, 30,
             "reference/joints from the restarted ik")
    assert_tracking_resumes(m, t_restart)


@pytest.mark.parametrize("role", ["controller", "observer"])
@retried_once
def test_sigkill_loop_node_gives_0V_within_the_watchdog_then_resumes_bumpless(stack, role):
    m = stack.monitor
    ensure_tracking(stack)
    trips = int(m.driver("watchdog_trips"))
    normal = normal_voltage_step(m)
    stack.kill(role)
    assert_zero_volts_within_watchdog(m, trips)
    t_restart = time.time_ns()
    stack.restart(role)
    assert_resumes_bumpless(m, t_restart, normal)


@retried_once
def test_sigkill_driver_then_restart_resumes_bumpless(stack):
    """The restarted simulator starts a new plant at home with its time from 0.

    The observer and the controller must answer it (not drop its stamps as old) and resume
    bumpless.
    """
    m = stack.monitor
    ensure_tracking(stack)
    normal = normal_voltage_step(m)
    stack.kill("driver")
    # no command after those in flight at the kill: the count stays put from 0.5 s after the kill
    # on, and no command answers a tick after the last joint_states the probe saw (+ the few the
    # kill may have cut off on their way to the probe but not to the observer)
    time.sleep(0.5)
    in_flight = len(m.cmd)
    time.sleep(0.5)
    assert len(m.cmd) == in_flight, f"{len(m.cmd) - in_flight} commands without a driver"
    assert m.array("cmd")[:, 0].max() <= m.array("joint")[:, 0].max() + 5 * PERIOD_NS, (
        "commands without a driver")
    t_restart = time.time_ns()
    stack.restart("driver")
    try:
        wait_for(lambda: m.joint[-1][5] > t_restart, 30, "joint_states from the restarted driver")
    except AssertionError as exc:
        raise AssertionError(f"{exc}; the nodes:\n{stack.stacks()}") from None
    assert_resumes_bumpless(m, t_restart, normal)
    stack.path_end = 0  # its clock restarted: the next test starts a new path


@retried_once
def test_sigkill_trajectory_generator_holds_then_a_new_path_starts_where_it_is(stack):
    m = stack.monitor
    kill_and_hold(stack, "trajectory_generator")
    # judged by the stamps, not by when the probe received them (on a loaded machine the probe lags
    # the loop by a varying amount): the killed generator's last reference, long delivered by now
    # (its hold took 0.6 s of simulated time), is the newest one until a new path starts
    last_dead = m.since_clock_restart(m.array("ref"))[:, 0].max()

    def published_since() -> int:
        return int(np.count_nonzero(m.since_clock_restart(m.array("ref"))[:, 0] > last_dead))

    stack.restart("trajectory_generator")
    t_restart = time.time_ns()
    # its /diagnostics come from a timer on its ROS clock: once one arrives, /clock reached it
    wait_for(lambda: m.generator_diag and m.generator_diag[-1] > t_restart, 30,
             "the restarted generator's clock (/clock) to run")
    assert published_since() == 0, "the restarted generator published before a path"
    request = StartTrajectory.Request()
    request.spec.shape = "circle"
    request.spec.revolutions = 6.0

    def at_rest() -> bool:  # the generator knows the end effector through the ik, which may lag
        ee = m.end_effector()
        recent = ee[ee[:, 0] > m.sim_now() - 3e8, 1:3]
        return len(recent) > 10 and float(np.ptp(recent, axis=0).max()) < 3e-4

    wait_for(at_rest, 20, "the end effector to come to rest at the held reference")
    here = m.end_effector()[-1, 1:3]
    t_new = time.time_ns()
    reply = start_path(m, request)
    stack.path_end = m.sim_now() + int(reply.duration * 1e9)
    wait_for(lambda: m.ref[-1][3] > t_new, 10, "the new path's references")
    ref = m.array("ref")
    first = ref[ref[:, 3] > t_new][0, 1:3]
    planned = np.array([float(v)
                        for v in reply.message.split("from (")[1].split(")")[0].split(",")])
    assert np.hypot(*(first - planned)) < 1e-3, (
        f"the first reference is {np.hypot(*(first - planned)) * 1e3:.1f} mm from the start the "
        "path was planned from")
    assert np.hypot(*(first
                      - here)) < HOLD, "the new path does not start where the end effector is"
