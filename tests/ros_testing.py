"""Helpers for the cross-package and end-to-end tests (imported by conftest and tests).

Every ROS process these tests start runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the test
run's own ROS_DOMAIN_ID (set by scripts/run-tests; DESIGN section 7). Tests wait for graph
conditions, never for fixed sleeps.
"""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time
from typing import Callable

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
PACKAGES = ("pantograph_common", "pantograph_kinematics", "pantograph_sim", "pantograph_driver",
            "pantograph_control")

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(110 + os.getpid() % 90))


def domain_apart(offset: int) -> int:
    """Return a ROS domain of its own for a test that SIGKILLs nodes.

    The run's ROS_DOMAIN_ID + ``offset``.

    A node SIGKILLed while it held a Fast DDS shared-memory port's mutex leaves it locked, and a
    participant of the same domain that later publishes through that port blocks for ever (seen:
    pytest's main thread in ``SharedMemManager::Port::regenerate_port`` after the kill suite, with
    no child left; RELIABILITY 23, 25). The ports are per domain, so in a domain apart such a
    test's kills never reach the rest of the suite.
    """
    return (int(os.environ.get("ROS_DOMAIN_ID", "0")) + offset) % 232


def clean_stale_fastdds_shm(domain_id: int | None = None) -> list[str]:
    """Remove what SIGKILLed Fast DDS participants of this domain left in /dev/shm.

    Return the names of the files removed.

    A participant killed while it held a shared-memory port leaves the port's files behind, and a
    participant created later that opens one of them may wait forever in Fast DDS (seen: a node
    hanging in ``SharedMemGlobal::open_port_internal`` before its first log line;
    eProsima/Fast-DDS#1144, #5053). ``fastdds shm clean`` (Fast DDS's own tool) removes the ports
    and segments whose lock files no live process holds; a port file without a lock file (opened by
    a writer) is removed here when no live process has it mapped or open. Only this domain's ports
    (7400 + 250 * domain + ...) are touched, so other users' participants are left alone.
    """
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") if domain_id is None else domain_id)
    shm = pathlib.Path("/dev/shm")
    if not shm.is_dir():
        return []
    tool = pathlib.Path(sys.executable).parent / "fastdds"
    if tool.exists():
        subprocess.run([str(tool), "shm", "clean"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=60,
                       check=False)
    in_use: set[str] = set()
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            in_use.update(line.split()[-1] for line in (proc / "maps").read_text().splitlines()
                          if "/dev/shm/" in line)
            in_use.update(os.readlink(fd) for fd in (proc / "fd").iterdir())
        except OSError:  # gone, or not ours to read
            continue
    low, high = 7400 + 250 * domain, 7400 + 250 * (domain + 1)
    removed = []
    for path in shm.glob("fastrtps_port*"):
        digits = path.name[len("fastrtps_port"):].split("_")[0]
        if not digits.isdigit() or not low <= int(digits) < high or path.name.endswith(("_el",
                                                                                        "_sl")):
            continue
        group = [path, shm / f"{path.name}_el", shm / f"{path.name}_sl", shm
                 / f"sem.{path.name}_mutex"]
        if any(str(f) in in_use for f in group):
            continue
        for f in group:
            try:
                f.unlink()
                removed.append(f.name)
            except FileNotFoundError:
                pass
    return removed


def wait_for(condition: Callable[[], bool], timeout: float, what: str, spin: Callable[[], None]
             | None = None) -> None:
    """Poll ``condition`` (spinning ``spin`` between polls) until true; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        if spin is not None:
            spin()
        else:
            time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def interrupt_group(proc: subprocess.Popen, timeout: float) -> None:
    """SIGINT the process group of ``proc`` if it still runs; SIGKILL it after ``timeout`` s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def close_stack(executor, stack, node) -> None:
    """Take the stack's nodes and ``node`` off ``executor``, shut it down, close the stack."""
    for n in list(stack.nodes.values()) + [node]:
        executor.remove_node(n)
    executor.shutdown()
    stack.close()


def retried_once(prepare: Callable[[object], None],
                 describe: Callable[[object], str] | None = None) -> Callable:
    """Make a decorator that runs a case again if its first attempt fails.

    The case's first argument is its fixture: ``prepare(fixture)`` makes a fresh precondition
    before the second attempt. The first failure (and ``describe(fixture)``) is printed into the
    report.
    """
    import functools
    import inspect

    def decorate(test):
        name = next(iter(inspect.signature(test).parameters))  # pytest passes fixtures by name

        @functools.wraps(test)
        def wrapper(*args, **kwargs):
            fixture = args[0] if args else kwargs[name]
            try:
                return test(*args, **kwargs)
            except AssertionError as first:
                more = f"\n{describe(fixture)}" if describe is not None else ""
                print(f"first attempt failed, retried once:\n{first}{more}")
                prepare(fixture)
                return test(*args, **kwargs)
        return wrapper
    return decorate


def wait_quietly(condition: Callable[[], bool], timeout: float) -> bool:
    """Poll ``condition`` for up to ``timeout`` s; whether it became true (no failure)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return bool(condition())


def voltage_steps(rows, period_ns: float):
    """Per-tick change of the applied voltage [V per tick] of (stamp, e0, e1) rows.

    Ticks ``period_ns`` apart: each change divided by the ticks since the voltage last changed
    (ticks the probe did not see, and ticks on which the driver held the last command -- a lockstep
    tick that timed out waiting for a late command on a loaded machine -- let a ramp go on
    meanwhile).
    """
    import numpy as np

    changed = np.r_[True, np.any(np.diff(rows[:, 1:3], axis=0) != 0.0, axis=1)]
    changed[-1] = True
    rows = rows[changed]
    gaps = np.maximum(np.round(np.diff(rows[:, 0]) / period_ns), 1.0)
    return np.abs(np.diff(rows[:, 1:3], axis=0)).max(axis=1) / gaps



def held_before_zero(rows, last_command_ns: float) -> tuple[int, int]:
    """(r, z) of (stamp, e0, e1) rows, one per driver tick in order, that end in a run of 0 V.

    Z is the first tick of that run, r the first tick on which the driver held the voltage it
    applied just before it (the last command). r is the start of the run of equal voltages before
    z, but not earlier than the first tick stamped after ``last_command_ns`` (the stamp of the last
    command the probe saw, which the driver applies from the next tick on): a loop at rest commands
    bit-equal voltages for many ticks before its commands stop, and those ticks are not a hold.
    """
    import numpy as np

    nonzero = np.flatnonzero(np.any(rows[:, 1:3] != 0.0, axis=1))
    z = int(nonzero[-1] + 1) if len(nonzero) else 0
    if z == 0:
        return 0, 0
    held = rows[z - 1, 1:3]
    r = z - 1
    while r > 0 and np.array_equal(rows[r - 1, 1:3], held):
        r -= 1
    after = int(np.searchsorted(rows[:, 0], last_command_ns, side="right"))
    return max(r, min(after, z - 1)), z


class Process:
    """A node executable run as a child process, stopped with SIGINT at teardown."""

    def __init__(self, argv: list[str], log_path: pathlib.Path) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.popen = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                      env=os.environ.copy(), start_new_session=True)

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def interrupt(self, timeout: float = 30.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        try:
            return self.popen.wait(timeout=timeout)
        finally:
            self._log.close()

    def kill(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait(timeout=5)
        self._log.close()


def write_node_parameters(path: pathlib.Path, node: str, values: dict) -> pathlib.Path:
    """Write a params file giving ``/pantograph/<node>`` ``values`` (JSON scalars and lists).

    To pass after the stack's YAML: a ``-p`` on the command line loses against the YAML's
    node-specific entries. ``path``, written.
    """
    lines = [f"/pantograph/{node}:", "  ros__parameters:"] + [f"    {k}: {json.dumps(v)}" for k,
                                                              v in values.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def executable(package: str, name: str) -> pathlib.Path:
    """Path of an installed executable, as ``ros2 run package name`` would find it."""
    return INSTALL / package / "lib" / package / name


def lockstep_step_response(test_node, rate: float, ticks: int, controller: dict | None = None,
                           observer: dict | None = None, simulator: dict | None = None,
                           check=None):
    """Run the closed loop over real topics in one process for ``ticks`` ticks at ``rate`` [Hz].

    Simulator in lockstep, observer, controller; ``test_node`` publishes a 25/-15 deg
    reference/joints before the first tick, so every run starts alike; the nodes take their
    parameter overrides; ``check(sim)`` runs before the nodes are destroyed. Return one row per
    tick (a repeated tick keeps its last message): (sec, nanosec, position a, b, velocity a, b,
    effort a, b).
    """
    import math

    import numpy as np
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pantograph_control.controller_node import ControllerNode
    from pantograph_control.observer_node import ObserverNode
    from pantograph_common.node_support import LOOP_QOS, make_executor
    from pantograph_msgs.msg import JointReference
    from pantograph_sim.simulator_node import SimulatorNode

    def P(**kw):
        return [Parameter(k, value=v) for k, v in kw.items()]

    controller_node = ControllerNode(parameter_overrides=P(rate=rate, **(controller or {})))
    observer_node = ObserverNode(parameter_overrides=P(rate=rate, **(observer or {})))
    samples: list[tuple] = []
    sub = test_node.create_subscription(
        JointState, "joint_states",
        lambda m: samples.append((m.header.stamp.sec, m.header.stamp.nanosec, *m.position,
                                  *m.velocity, *m.effort)),
        LOOP_QOS)
    pub = test_node.create_publisher(JointReference, "reference/joints", LOOP_QOS)
    executor = make_executor("events")
    for node in (controller_node, observer_node, test_node):
        executor.add_node(node)

    def spin() -> None:
        executor.spin_once(timeout_sec=0.05)

    sim = None
    try:
        wait_for(lambda: pub.get_subscription_count() > 0, 10.0, "controller subscription",
                 spin=spin)
        pub.publish(JointReference(position=[math.radians(25.0), math.radians(-15.0)]))
        wait_for(lambda: controller_node._reference is not None, 10.0,
                 "the reference at the controller", spin=spin)
        sim = SimulatorNode(parameter_overrides=P(rate=rate, mode="lockstep", auto_enable=True,
                                                  lockstep_timeout=0.05,
                                                  lockstep_retries=1000, **(simulator or {})))
        executor.add_node(sim)
        wait_for(lambda: sim.tick_count >= ticks + 5 and len(samples) >= ticks + 5, 120.0,
                 f"{ticks} lockstep ticks",
                 spin=spin)
        assert sim.missed_ticks == 0, (
            "a tick advanced without its command: the run is not lockstep")
        if check is not None:
            check(sim)
    finally:
        for node in (controller_node, observer_node, test_node) + ((sim,) if sim is not None
                                                                   else ()):
            executor.remove_node(node)
        executor.shutdown()
        test_node.destroy_subscription(sub)
        test_node.destroy_publisher(pub)
        for node in (controller_node, observer_node):
            node.destroy_node()
        if sim is not None:
            sim.on_shutdown()
            sim.destroy_node()
    data = np.array(samples, dtype=float)
    _, last = np.unique((data[::-1, 0] * 1e9 + data[::-1, 1]), return_index=True)
    return data[::-1][last][:ticks]
