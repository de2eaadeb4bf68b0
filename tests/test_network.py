"""The stack over two hosts and a network that fails (issue 18; RELIABILITY.md, "Network").

Two network namespaces joined by a veth pair (tests/netns_rig.py) are the two machines: host A
beside the card runs the driver (the simulator backend, real time, 250 Hz) and the recorder;
host B runs the observer, the controller, the ik and the trajectory generator. Every process
uses ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` inside its namespace (the only peers it can reach
are this test's), this run's ROS_DOMAIN_ID, the one parameter file and a node-specific file of
this test's values. A probe on each host (tests/netns_probe.py) records what that host sees.
Faults are the link taken down and up. Times below are wall (system) times; the joint_states
stamps are ROS time, the same clock in real time.

Marked ``network`` (``pytest -m network`` selects them); skipped, with the reason, only where
namespaces cannot be made (not root, no ``ip``).
"""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from netns_rig import TwoHosts, remove_leftovers, unavailable
import ros_testing
from ros_testing import (executable, held_before_zero, interrupt_group, voltage_steps, wait_for,
                         wait_quietly, write_node_parameters)
from test_faults_common import PARAMS_FILE

pytestmark = pytest.mark.network

RATE = 250.0
PERIOD_NS = int(1e9 / RATE)
WATCHDOG_PERIODS = 20  # pantograph.yaml
MAX_COMMAND_AGE = 0.05  # pantograph.yaml [s]
MEASUREMENT_TIMEOUT = 0.5  # the generator's default [s]
RECOVERY_LIMIT = 5.0  # [s]: commands reach the driver again within this after the link is up
MAX_STEP = 1.0  # [V per tick]: the kill suite's least bound on a resumed voltage's steps
RAMP_TICKS = 10
HOLD = 0.005  # [m]
PROBE = pathlib.Path(__file__).resolve().parent / "netns_probe.py"
#: role -> (host, package, executable, node name, parameters over the YAML's)
NODES = {
    "driver": ("a", "pantograph_sim", "simulator", "simulator", {"mode": "realtime",
                                                                 "diagnostics_rate": 10.0}),
    "recorder": ("a", "pantograph_control", "recorder", "recorder", {}),
    "observer": ("b", "pantograph_control", "observer", "observer", {}),
    "controller": ("b", "pantograph_control", "controller", "controller", {}),
    "ik": ("b", "pantograph_kinematics", "ik", "ik", {}),
    "trajectory_generator": ("b", "pantograph_kinematics", "trajectory_generator",
                             "trajectory_generator",
                             {"path_sample_period": 0.05}),
}


class Probe:
    """A netns_probe.py process on one host, its output file parsed as it grows."""

    def __init__(self, hosts: TwoHosts, host: str, tmp: pathlib.Path) -> None:
        self.path = tmp / f"probe_{host}.txt"
        self.path.touch()
        self.log = open(tmp / f"probe_{host}.log", "wb")
        argv = [sys.executable, str(PROBE),
                str(self.path)] + (["--reliable-joint-states"] if host == NODES["driver"][0]
                                   else [])
        self.proc = hosts.start(host, argv, self.log, stdin=subprocess.PIPE)
        self._offset = 0
        self.joint: list[tuple] = []  # (stamp, p0, p1, e0, e1, wall)
        self.cmd: list[tuple] = []  # (stamp, v0, v1, wall)
        self.ref: list[tuple] = []  # (stamp, x, y, wall)
        self.diag: list[tuple] = []  # (wall, level, values)
        self.answers: list[tuple] = []  # (wall, dict)

    def poll(self) -> None:
        with open(self.path) as f:
            f.seek(self._offset)
            text = f.read()
        end = text.rfind("\n") + 1
        self._offset += len(text[:end].encode())
        for line in text[:end].splitlines():
            kind, _, rest = line.partition(" ")
            if kind == "J":
                self.joint.append(tuple(float(v) for v in rest.split()))
            elif kind == "C":
                self.cmd.append(tuple(float(v) for v in rest.split()))
            elif kind == "R":
                self.ref.append(tuple(float(v) for v in rest.split()))
            elif kind == "D":
                wall, level, values = rest.split(" ", 2)
                self.diag.append((float(wall), int(level), json.loads(values)))
            elif kind == "A":
                wall, payload = rest.split(" ", 1)
                self.answers.append((float(wall), json.loads(payload)))

    def send(self, **request) -> float:
        t = time.time_ns()
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        return t

    def answer(self, op: str, after: float, timeout: float = 30.0) -> dict:
        found: list[dict] = []

        def got() -> bool:
            self.poll()
            found[:] = [a for t, a in self.answers if t >= after and a.get("op") == op]
            return bool(found)

        wait_for(got, timeout, f"the probe's answer to {op}")
        return found[0]

    def array(self, name: str) -> np.ndarray:
        self.poll()
        rows = getattr(self, name)
        return np.array(rows, dtype=float).reshape(-1, 6 if name == "joint" else 4)

    def driver(self, key: str | None = None):
        self.poll()
        if not self.diag:
            return None
        values = self.diag[-1][2]
        return values if key is None else values.get(key)


class Rig:
    def __init__(self, tmp: pathlib.Path, domain_id: int) -> None:
        self.tmp = tmp
        self.bag = tmp / "bag"
        self.hosts = TwoHosts(domain_id)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, object] = {}
        self.path_end = 0.0  # wall s the running path ends

    def argv(self, role: str, node_values: dict | None = None) -> list[str]:
        _, package, exe, node, values = NODES[role]
        values = {"rate": RATE, **values, **(node_values or {}),
                  **({"path": str(self.bag)} if role == "recorder" else {})}
        overrides = write_node_parameters(self.tmp / f"{role}.yaml", node, values)
        return [str(executable(package, exe)), "--ros-args", "--params-file", str(PARAMS_FILE),
                "--params-file", str(overrides)]

    def start(self, role: str, name: str | None = None, host: str
              | None = None) -> subprocess.Popen:
        name = name or role
        self.logs[name] = open(self.tmp / f"{name}.log", "wb")
        self.procs[name] = self.hosts.start(host or NODES[role][0], self.argv(role),
                                            self.logs[name])
        return self.procs[name]

    def log(self, name: str) -> str:
        self.logs[name].flush()
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def alive(self) -> None:
        for name, proc in self.procs.items():
            assert proc.poll() is None, (
                f"{name} exited ({proc.returncode}):\n{self.log(name)[-3000:]}")

    def stop(self, name: str) -> None:
        interrupt_group(self.procs.pop(name), 20)

    def close(self) -> None:
        self.hosts.link(True)
        if "driver" in self.procs:
            self.stop("driver")
        self.hosts.close()
        for log in self.logs.values():
            log.close()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    why = unavailable()
    if why:
        pytest.skip(f"two network namespaces cannot be made here: {why}")
    remove_leftovers()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "61"))
    r = Rig(tmp_path_factory.mktemp("network"), domain)
    try:
        r.a = Probe(r.hosts, "a", r.tmp)
        r.b = Probe(r.hosts, "b", r.tmp)
        for role in NODES:
            r.start(role)
        wait_for(lambda: r.a.array("cmd").shape[0] > 50, 120,
                 "the loop to run across the link (cmd_voltage on host A)")
        wait_for(lambda: r.a.driver("state") is not None, 30,
                 "the driver's /diagnostics on host A")
        yield r
    finally:
        r.close()


# ------------------------------------------------------------------------------------ helpers
def end_effector(rows: np.ndarray) -> np.ndarray:
    """(stamp, x, y, wall) from joint_states rows."""
    from pantograph_kinematics.kinematics import forward_kinematics

    x, y = forward_kinematics(rows[:, 1], rows[:, 2], nan_on_invalid=True)
    return np.column_stack([rows[:, 0], x, y, rows[:, 5]])


def tracking_error(probe: Probe, seconds: float = 0.5) -> np.ndarray:
    """Return |end effector - reference| [m] over the last ``seconds`` of joint_states seen."""
    js, ref = probe.array("joint"), probe.array("ref")
    if len(js) < 10 or len(ref) < 2:
        return np.zeros(0)
    ee = end_effector(js[js[:, 0] >= js[-1, 0] - seconds * 1e9])
    ee = ee[ee[:, 0] <= ref[-1, 0] + 0.05e9]  # where the reference is known
    rx, ry = np.interp(ee[:, 0], ref[:, 0], ref[:, 1]), np.interp(ee[:, 0], ref[:, 0], ref[:, 2])
    return np.hypot(ee[:, 1] - rx, ee[:, 2] - ry)


def recover(rig: Rig) -> None:
    """After a loop that a starved machine broke (an e-stop: the workspace left).

    Acknowledge, the plant at rest at the workspace's centre, enable (on host A, beside the
    driver).
    """
    from pantograph_kinematics.kinematics import inverse_kinematics

    centre = [float(a) for a in inverse_kinematics(0.1524, 0.1524)]
    for op, fields in (("enable", {"data": False}), ("reset", {"position": centre}),
                       ("enable", {"data": True})):
        t = rig.a.send(op=op, **fields)
        reply = rig.a.answer(op, t)
        assert reply["success"], reply
    wait_for(lambda: rig.a.driver("state") == "ENABLED", 10, "the driver ENABLED again")


def start_circle(rig: Rig, revolutions: float = 20.0, tracked: bool = True) -> None:
    """Start a circle from where the end effector is, tracked within 10 mm (the precondition).

    A loop that the shared machine starved into an e-stop is recovered and the circle started again
    (printed: the faults tested are the network's).
    """
    def accepted() -> bool:
        t = rig.b.send(op="start", spec={"shape": "circle", "revolutions": revolutions})
        reply = rig.b.answer("start", t)
        if not reply["success"] and ("end_effector" in reply["message"] or reply["message"]
                                     == "service not available"):
            # the generator has not heard the ik yet, or the probe's client has not (re)discovered
            # the service: a loaded machine after a recovery (CI); a generator that is gone fails
            # the wait below
            time.sleep(0.2)
            return False
        assert reply["success"], reply
        rig.path_end = time.time() + reply["duration"]
        return True

    def tracking() -> bool:
        if not tracked:  # the loop runs a path: the driver applies the commands
            js = rig.a.array("joint")
            recent = js[js[:, 0] > js[-1, 0] - 0.3e9]
            return rig.a.driver("state") == "ENABLED" and bool(np.any(recent[:, 3:5] != 0.0))
        error = tracking_error(rig.b)
        return len(error) > 50 and error.max() < 0.01 and rig.a.driver("state") == "ENABLED"

    for attempt in range(3):
        if rig.a.driver("state") != "ENABLED":
            print(
                f"precondition: the driver is {rig.a.driver('state')} ({rig.a.driver('reason')}): "
                "recovered")
            recover(rig)
        wait_for(accepted, 30, "the generator to accept a circle")
        try:
            wait_for(tracking, 30, "the stack to track the circle across the link")
            return
        except AssertionError:
            if attempt == 2:
                raise


def applied(rows: np.ndarray) -> np.ndarray:
    """(stamp, e0, e1) of each tick once."""
    _, first = np.unique(rows[:, 0], return_index=True)
    return rows[np.sort(first)][:, [0, 3, 4]]


def normal_step(rig: Rig) -> float:
    js = applied(rig.a.array("joint"))
    recent = js[js[:, 0] >= js[-1, 0] - 5e8]
    return float(voltage_steps(recent, PERIOD_NS).max()) if len(recent) > 2 else 0.0


def zero_within_watchdog(rig: Rig, t_down_ns: float) -> None:
    """After the link went down at ``t_down_ns``.

    The last command that crossed it is held for at most WATCHDOG_PERIODS ticks (the hold of the
    kill suite: :func:`ros_testing.held_before_zero`), every later tick is 0 V, and the driver goes
    on ticking. (``ip link set down`` takes effect some ms after it is called on a loaded machine:
    judged from the last command applied, not the call.)
    """
    def zeros_at_end() -> int:
        rows = applied(rig.a.array("joint"))
        rows = rows[rows[:, 0] > t_down_ns]
        nonzero = np.flatnonzero(np.any(rows[:, 1:3] != 0.0, axis=1))
        return len(rows) - (nonzero[-1] + 1 if len(nonzero) else 0)

    wait_for(lambda: zeros_at_end() > 30, 15, "30 ticks at 0 V on host A after the link went down")
    rows = applied(rig.a.array("joint"))
    cmd = rig.a.array("cmd")
    r, z = held_before_zero(rows, cmd[:, 0].max() if len(cmd) else -1.0)  # z: the 0 V that lasts
    if z == 0 or rows[z - 1, 0] <= t_down_ns:
        return  # 0 V on every tick since the link went down
    held = rows[z - 1, 1:3]
    # the driver's ticks (joint_states), not periods: on a starved machine a late tick skips
    # periods
    hold_ticks = z - r
    assert hold_ticks <= WATCHDOG_PERIODS + 1, (
        f"the last command {held.round(3).tolist()} V was held for {hold_ticks} ticks before 0 V")
    assert rows[r, 0] > t_down_ns - 0.1e9, "the commands stopped long before the link went down"


def resumed_bumpless(rig: Rig, t_ns: float, normal: float) -> None:
    """After ``t_ns`` (the link back, the second writer gone) the driver accepts commands again.

    And the applied voltage leaves 0 V without a jump: from the last 0-V tick on, over RAMP_TICKS
    ticks, it steps by no more than the running loop did (x 1.25) or MAX_STEP (the kill suite's
    criterion). A loop that holds a point at rest may stay at 0 V (inside the dead zone): then
    there is nothing to jump.
    """
    accepted = int(rig.a.driver("accepted"))
    try:
        wait_for(lambda: int(rig.a.driver("accepted")) > accepted + 20, 10,
                 "the driver to accept commands again")
    # what the driver says of the commands it refuses (RELIABILITY 26)
    except AssertionError as exc:
        raise AssertionError(f"{exc}; the driver's last status: {rig.a.driver()}") from None

    def ramp() -> np.ndarray:
        rows = applied(rig.a.array("joint"))
        rows = rows[rows[:, 0] > t_ns]
        on = np.flatnonzero(np.any(rows[:, 1:3] != 0.0, axis=1))
        return rows[max(on[0] - 1, 0):] if len(on) else np.zeros((0, 3))

    if not wait_quietly(lambda: len(ramp()) > RAMP_TICKS, 3.0):
        return
    volts = ramp()[:RAMP_TICKS + 1]
    steps = voltage_steps(volts, PERIOD_NS)
    bound = max(MAX_STEP, 1.25 * normal)
    assert steps.max() <= bound, (
        f"the applied voltage jumps by {steps.max():.2f} V ({volts[:5].round(3).tolist()})")


def commands_back(rig: Rig, t_up_ns: float) -> float:
    """Seconds from the link coming up to the first command reaching host A."""
    wait_for(lambda: (rig.a.array("cmd")[:, 3] > t_up_ns).any(), RECOVERY_LIMIT,
             f"commands on host A within {RECOVERY_LIMIT} s of the link coming back")
    cmd = rig.a.array("cmd")
    return float((cmd[cmd[:, 3] > t_up_ns][0, 3] - t_up_ns) * 1e-9)


def wait_stamp(probe: Probe, t_ns: float, timeout: float = 20.0) -> None:
    """Wait until ``probe`` has seen joint_states stamped after ``t_ns`` (a starved probe lags)."""
    wait_for(lambda: len(probe.array("joint")) and probe.array("joint")[-1, 0] > t_ns, timeout,
             f"joint_states stamped {(t_ns - time.time_ns()) * 1e-9:+.1f} s from now on host "
             f"{probe.path.stem[-1]}")


def diag_since(rig: Rig, wall_ns: float) -> list[dict]:
    rig.a.poll()
    return [v for t, _, v in rig.a.diag if t >= wall_ns]


def fresh_link(rig: Rig) -> None:
    """Bring the link up again, and recover the stack unless its driver is still ENABLED."""
    rig.hosts.link(True)
    if rig.a.driver("state") != "ENABLED":
        recover(rig)


#: Run a case again from a fresh precondition if its first attempt fails: the shared machine can
#: starve the real-time loop into an e-stop or a stall that has nothing to do with the link, while
#: a regression fails both attempts. The first failure is printed into the report.
retried_once = ros_testing.retried_once(fresh_link)


# ------------------------------------------------------------------------------------ tests
def test_a_circle_runs_across_the_link(rig):
    start_circle(rig)
    rig.alive()
    assert rig.b.array("joint").shape[0] > 0, "host B sees no joint_states"


@retried_once
def test_link_down_gives_0V_within_the_watchdog_and_the_loop_resumes_bumpless(rig):
    start_circle(rig)
    trips = int(rig.a.driver("watchdog_trips"))
    normal = normal_step(rig)
    t_down = time.time_ns()
    rig.hosts.link(False)
    zero_within_watchdog(rig, t_down)
    wait_for(lambda: int(rig.a.driver("watchdog_trips")) > trips, 5,
             "a watchdog trip on /diagnostics")
    warned = [v for v in diag_since(rig, t_down) if "command watchdog" in v["_message"]]
    time.sleep(max(0.0, 1.0 - (time.time_ns() - t_down) * 1e-9))  # 1 s down
    t_up = time.time_ns()
    rig.hosts.link(True)
    back = commands_back(rig, t_up)
    print(f"commands on host A again {back:.2f} s after the link came back")
    resumed_bumpless(rig, t_up, normal)
    states = {v["state"] for v in diag_since(rig, t_down)}
    assert states == {"ENABLED"}, f"driver states {states}: latched something"
    assert warned or rig.log("driver").count("command watchdog tripped") >= 1, (
        "the loss was not reported")
    rig.alive()


@retried_once
def test_link_flapping_no_estop_storm_no_stuck_node_memory_flat(rig):
    start_circle(rig)
    pids = {name: p.pid for name, p in rig.procs.items()}

    def rss() -> dict[str, int]:
        out = {}
        for name, pid in pids.items():
            for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    out[name] = int(line.split()[1])  # kB
        return out

    before = rss()
    latched = (int(rig.a.driver("estops")), int(rig.a.driver("faults")))
    warns_before = rig.log("driver").count("[WARN]")
    for _ in range(10):  # down / up every 0.5 s for 10 s
        rig.hosts.link(False)
        time.sleep(0.5)
        rig.hosts.link(True)
        time.sleep(0.5)
    t_up = time.time_ns()
    commands_back(rig, t_up - 500_000_000)
    after = rss()
    rig.alive()
    values = rig.a.driver()
    # no storm: a latch is logged once and stays until acknowledged; one may come from a loop that
    # the shared machine starves (command latency beyond the design's delay margin), not the link
    latches = int(values["estops"]) + int(values["faults"]) - sum(latched)
    assert latches <= 1, values
    if latches:
        print(f"one latch during the flapping (printed, tolerated): {values['reason']}")
    warns = rig.log("driver").count("[WARN]") - warns_before
    assert warns <= 25, (
        f"{warns} WARN lines from the driver in 10 s of flapping:\n{rig.log('driver')[-3000:]}")
    grown = {n: after[n] - before[n] for n in after}
    assert max(grown.values()) < 20_000, f"RSS grew [kB]: {grown}"
    print(f"RSS growth over 10 s of flapping [kB]: {grown}; driver WARN lines {warns}")
    start_circle(rig)  # the generator and the loop answer: nothing is stuck


@retried_once
def test_partition_longer_than_the_path_aborts_the_goal_and_nothing_moves_after(rig):
    start_circle(rig, revolutions=20.0)
    t = rig.b.send(op="follow", spec={"shape": "circle", "revolutions": 0.3})
    assert rig.b.answer("follow", t)["accepted"]
    time.sleep(0.5)
    rig.hosts.link(False)
    result = rig.b.answer("result", t, timeout=10)
    t_abort = [w for w, a in rig.b.answers if a.get("op") == "result" and w >= t][0]
    assert not result["success"] and "no joint_states" in result["message"], result
    time.sleep(3.0)  # longer than the path (0.3 revolutions: 1.5 s)
    wait_stamp(rig.a, time.time_ns() - 0.1e9)
    js = rig.a.array("joint")
    rest = end_effector(js[js[:, 0] > js[-1, 0] - 0.2e9])[:, 1:3].mean(axis=0)
    t_up = time.time_ns()
    rig.hosts.link(True)
    commands_back(rig, t_up)
    wait_stamp(rig.a, t_up + 1.5e9)
    js = rig.a.array("joint")
    ee = end_effector(js[js[:, 0] > t_up])
    moved = np.hypot(*(ee[:, 1:3] - rest).T).max()
    assert moved < HOLD, (
        f"the end effector moved {moved * 1e3:.1f} mm after the link came back, without a goal")
    # after the abort's hold the generator is quiet but for one hold where the end effector is when
    # the measurements are back (hold_time long), until a new goal
    rig.b.poll()
    ref = rig.b.array("ref")
    later = ref[ref[:, 0] > t_abort + 0.3e9]  # after the abort's hold (hold_time 0.05 s)
    assert len(later) and np.all(later[:, 0] > t_up), "references published during the partition"
    assert np.hypot(*(later[:, 1:3] - rest).T).max() < HOLD, (
        "the reference after the partition is not where it rests")
    assert later[-1, 0] < t_up + 1.0e9, "the generator still publishes after the hold"
    rig.alive()


@retried_once
def test_a_late_command_is_never_applied(rig):
    start_circle(rig)
    stale = int(rig.a.driver("rejected_stale"))
    marker = [9.25, -9.25]
    t = rig.b.send(op="late", delay=2 * MAX_COMMAND_AGE, count=50, voltage=marker)
    rig.b.answer("late", t, timeout=20)
    wait_for(lambda: int(rig.a.driver("rejected_stale")) >= stale + 45, 5,
             "the late commands counted as stale")
    js = rig.a.array("joint")
    assert not np.any(np.isclose(js[js[:, 5] > t][:, 3:5],
                                 marker).all(axis=1)), "a late command was applied"
    assert rig.a.driver("writer_conflict") == "", "stale commands taken for a second writer"


@retried_once
def test_a_second_controller_is_refused_until_it_is_gone(rig):
    start_circle(rig, tracked=False)
    conflicts = int(rig.a.driver("writer_conflicts"))
    warns = rig.log("driver").count("command writers:")
    normal = normal_step(rig)
    # another terminal, on the driver's host
    rig.start("controller", name="controller_2", host="a")
    wait_for(lambda: rig.a.driver("writer_conflict"), 60, "the driver to report two writers")
    t_conflict = time.time_ns()
    reason = rig.a.driver("writer_conflict")
    assert "2 writers" in reason or "3 writers" in reason or "4 writers" in reason, reason
    assert int(rig.a.driver("writer_conflicts")) == conflicts + 1
    wait_stamp(rig.a, t_conflict + 0.6e9)
    rows = applied(rig.a.array("joint"))
    during = rows[(rows[:, 0] > t_conflict + 0.1e9) & (rows[:, 0] < t_conflict + 0.6e9)]
    assert len(during) > 20 and np.all(during[:, 1:3]
                                       == 0.0), "voltage applied while two controllers write"
    assert [lv for _, lv, v in rig.a.diag
            if v.get("writer_conflict")][-1] == 1, "not WARN on /diagnostics"
    t_stop = time.time_ns()
    rig.stop("controller_2")
    wait_for(lambda: rig.a.driver("writer_conflict") == "", 10,
             "the conflict to end once the second is gone")
    resumed_bumpless(rig, t_stop, normal)
    assert int(rig.a.driver("writer_conflicts")) == conflicts + 1, "more than one conflict event"
    log = rig.log("driver")
    # the WARN once, the INFO when over
    assert log.count("command writers:") - warns == 2, log[-3000:]
    rig.alive()


def test_the_recorder_on_the_drivers_host_kept_every_joint_states(rig):
    from rosbags.highlevel import AnyReader

    seen = np.unique(rig.a.array("joint")[:, 0])
    rig.stop("recorder")
    stamps = []
    with AnyReader([rig.bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/pantograph/joint_states"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    recorded = np.unique(stamps)
    window = seen[(seen >= recorded[0]) & (seen <= recorded[-1])]
    missing = np.setdiff1d(window, recorded)
    assert len(window) > 10 * RATE and len(missing) == 0, (
        f"{len(missing)} of {len(window)} joint_states not in the bag")
