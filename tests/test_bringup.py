"""Bringup --processes when the controller process is killed.

Killing it puts the motors at 0 V within the watchdog time, and bringup names the node that died
and exits non-zero.
"""
from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import subprocess
import time

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import JointReference
from pantograph_common.node_support import LOOP_QOS
from ros_testing import (clean_stale_fastdds_shm, domain_apart, executable, interrupt_group,
                         wait_for)

WATCHDOG_PERIODS = 20  # pantograph.yaml
REFERENCE_AMPLITUDE = 0.25  # [rad]: joints (a, -a) within the driver's safe set
# [Hz]: 2.4 rad/s at the zero crossings, about 1.5 V of the feed-forward alone
REFERENCE_FREQUENCY = 1.5
#: This test's own ROS domain (bringup's nodes and the probe: ``ros_testing.domain_apart``)
KILL_DOMAIN = domain_apart(103)


@contextlib.contextmanager
def probe_in_kill_domain():
    """Return a node on an rclpy context of its own in KILL_DOMAIN, and a function spinning it."""
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=KILL_DOMAIN)
    node = rclpy.create_node(f"bringup_kill_probe_{os.getpid()}", namespace="/pantograph",
                             context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, lambda timeout=0.02: executor.spin_once(timeout_sec=timeout)
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        clean_stale_fastdds_shm(KILL_DOMAIN)


def test_killing_the_controller_stops_the_motors_and_bringup_says_so(tmp_path):
    with probe_in_kill_domain() as (test_node, spin_once):
        _kill_the_controller(test_node, spin_once, tmp_path)


def _kill_the_controller(test_node, spin_once, tmp_path):
    log = open(tmp_path / "bringup.log", "w+")
    bringup = subprocess.Popen([str(executable("pantograph_control", "bringup")), "--processes"],
                               stdout=log, stderr=subprocess.STDOUT,
                               env={**os.environ, "ROS_DOMAIN_ID": str(KILL_DOMAIN)},
                               start_new_session=True)
    efforts: list[tuple[float, float, float]] = []
    test_node.create_subscription(JointState, "joint_states",
                                  lambda m: efforts.append((
                                      m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                                            *m.effort)),
                                  LOOP_QOS)
    pub = test_node.create_publisher(JointReference, "reference/joints", LOOP_QOS)
    spin = spin_once
    try:
        wait_for(lambda: "running" in open(log.name).read(), 60.0, "bringup started")
        pid = int(re.search(r"controller \(pid (\d+)\)", open(log.name).read()).group(1))
        wait_for(lambda: pub.get_subscription_count() > 0 and len(efforts) > 100, 90.0,
                 "the controller and joint_states", spin=spin)
        # a moving reference inside the safe set keeps the commands away from 0 V (a far step is
        # over in 0.3 s, or leaves the safe set: [0.6, -0.6] e-stopped the driver at lambda_A 150
        # deg when a loaded machine delayed the first joint_states here); sent on every spin
        # (volatile: a copy published before the controller's reader matched ours is lost, and the
        # subscriber counted above may be the recorder's)
        started = time.monotonic()

        def publish_and_spin() -> None:
            a = REFERENCE_AMPLITUDE * math.sin(2.0 * math.pi * REFERENCE_FREQUENCY
                                               * (time.monotonic() - started))
            pub.publish(JointReference(position=[a, -a]))
            spin()

        try:
            wait_for(lambda: efforts and abs(efforts[-1][1]) > 1.0, 30.0, "a non-zero command",
                     spin=publish_and_spin)
        # what the stack said (a loop that cannot hold its rate says so)
        except AssertionError as exc:
            raise AssertionError(
                f"{exc}; last joint_states efforts {efforts[-3:]}; bringup's "
                f"output:\n{open(log.name).read()[-6000:]}") from None
        os.kill(pid, signal.SIGKILL)
        killed = time.time()  # joint_states stamps are ROS (system) time in realtime mode
        wait_for(lambda: bringup.poll() is not None, 60.0, "bringup to exit", spin=spin)
        for _ in range(200):  # drain what the driver published before it stopped
            spin_once(0.0)
        output = open(log.name).read()
        assert bringup.returncode != 0
        assert "node 'controller' died" in output, output
        after = np.array([e for e in efforts if e[0] > killed])
        assert len(after) > 0, "no joint_states after the kill"
        # the watchdog counts driver ticks: after the kill at most WATCHDOG_PERIODS ticks (plus the
        # commands still in flight) hold the last command, and every later tick is at 0 V (bringup
        # may stop the driver sooner, which also writes 0 V)
        nonzero = np.flatnonzero(np.any(after[:, 1:3] != 0.0, axis=1))
        in_flight = 5
        assert len(nonzero) <= WATCHDOG_PERIODS + in_flight, (
            f"{len(nonzero)} ticks kept a command after the kill")
        if len(nonzero):
            assert np.all(after[nonzero[-1] + 1:, 1:3] == 0.0)
            assert nonzero[-1] < WATCHDOG_PERIODS + in_flight
    finally:
        interrupt_group(bringup, 30)
        log.close()


def test_only_starts_one_hosts_share_and_refuses_unknown_roles(capsys):
    """``bringup --only``: the roles named (the recorder among them records without --record).

    In the stack's order; an unknown, repeated or empty role list is an error naming the known
    roles.
    """
    import pytest

    from pantograph_control.bringup import ONLY_ROLES, node_specs, parse_args

    options = parse_args(["--only", "recorder,driver"])
    assert [s.role for s in node_specs(options)] == ["driver", "recorder"]
    options = parse_args(["--only", "observer, controller,ik,trajectory_generator", "--processes"])
    assert [s.role for s in node_specs(options)] == ["observer", "controller", "ik",
                                                     "trajectory_generator"]
    # no --only: the whole stack
    assert [s.role for s in node_specs(parse_args([]))] == list(ONLY_ROLES[:-1])
    for bad, why in (("driver,plotter", "unknown role 'plotter'"), ("driver,driver",
                                                                    "more than once"),
                     (",", "at least one role")):
        with pytest.raises(SystemExit) as exit_info:
            parse_args(["--only", bad])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert why in err, err
        assert "trajectory_generator" in err or why == "more than once", err


def test_one_process_real_time_records_in_a_process_beside_it_and_finalises_the_bag(tmp_path):
    """``bringup --record`` in one process, real time.

    The recorder runs in a child process of its own (not on the loop's thread), the bag it leaves
    is finalised with the loop's topics, and no parameter file is left behind.
    """
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "bag"
    # bringup's temporary folder: the recorder's parameters, removed at the end
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    log = open(tmp_path / "bringup.log", "w+")
    bringup = subprocess.Popen([str(executable("pantograph_control", "bringup")), "--record",
                                str(bag), "--duration", "8"],
                               stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                               env={**os.environ, "ROS_DOMAIN_ID": str(domain_apart(104)),
                                    "TMPDIR": str(scratch)})
    try:
        wait_for(lambda: "running in one process" in open(log.name).read(), 60.0,
                 "bringup started")
        output = open(log.name).read()
        match = re.search(r"recorder \(pid (\d+)\) beside it", output)
        assert match, output
        recorder = int(match.group(1))
        assert recorder != bringup.pid
        with open(f"/proc/{recorder}/stat") as f:
            parent = int(f.read().rsplit(")", 1)[1].split()[1])
        assert parent == bringup.pid, "the recorder is not bringup's child"
        assert bringup.wait(timeout=60) == 0, open(log.name).read()[-3000:]
    finally:
        if bringup.poll() is None:
            os.killpg(bringup.pid, signal.SIGKILL)
            bringup.wait()
        log.close()
    assert not list(scratch.iterdir()), "bringup left its temporary files"
    with Reader(bag) as reader:  # metadata.yaml written: the recorder was stopped cleanly
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get("/pantograph/joint_states", 0) > 100, counts
