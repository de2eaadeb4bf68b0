"""SIGINT and SIGTERM of bringup (one process, the default) while a path runs.

The motors at 0 V first, the bag finalised with nothing lost (issue 9; RELIABILITY.md). And bringup
--processes passing its options to the nodes (the separate-process stack is killed node by node in
test_faults_kill.py).

bringup runs ``--plant quanser`` against the recording fake of the Quanser HIL API, put on the
child's PYTHONPATH as a ``quanser.hardware`` module that logs every card call with its time to a
JSON file at exit: so "0 V first" is checked on the card itself (the last analog write is 0 V,
made before the bag was finalised), not inferred from a topic.
"""
from __future__ import annotations

import json
import os
import pathlib
import signal
import textwrap
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from pantograph_msgs.msg import PathSpec
from pantograph_msgs.srv import StartTrajectory

from ros_testing import ROOT, executable
from test_faults_common import LOOP_QOS, PARAMS_FILE, Rig

SHIM = textwrap.dedent('''
    """quanser.hardware for tests: the recording fake (pantograph_driver/test/fake_quanser.py),
    every call logged with its time to $FAKE_QUANSER_LOG.<pid>.json at exit."""
    import atexit, json, os, sys, time
    sys.path.insert(0, os.environ["FAKE_QUANSER_DIR"])
    import fake_quanser

    board = fake_quanser.FakeBoard()
    _enter = board._enter
    timed = []

    def _logged_enter(name, **args):
        timed.append((time.time_ns(), name, args.get("buffer")))
        return _enter(name, **args)

    board._enter = _logged_enter
    HIL = fake_quanser.make_hil_class(board)
    HILError = fake_quanser.HILError
    EncoderQuadratureMode = fake_quanser.EncoderQuadratureMode
    Clock = fake_quanser.Clock

    @atexit.register
    def _dump():
        with open(f"{os.environ['FAKE_QUANSER_LOG']}.{os.getpid()}.json", "w") as f:
            json.dump({"calls": timed, "analog": board.analog}, f)
''')


@pytest.fixture
def fake_card(tmp_path, monkeypatch):
    shim = tmp_path / "shim" / "quanser"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("")
    (shim / "hardware.py").write_text(SHIM)
    log = tmp_path / "card"
    monkeypatch.setenv("PYTHONPATH",
                       f"{shim.parent}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setenv("FAKE_QUANSER_DIR", str(ROOT / "pantograph_driver" / "test"))
    monkeypatch.setenv("FAKE_QUANSER_LOG", str(log))
    return log


def card_log(log: pathlib.Path) -> dict:
    files = list(log.parent.glob(log.name + ".*.json"))
    assert len(files) == 1, f"expected one process with the card open, got {files}"
    return json.loads(files[0].read_text())


def read_bag(bag: pathlib.Path):
    """Return (counts per topic from the index, joint_states stamps read) via rosbags."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    stamps = []
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        read = {}
        for conn, _t, raw in reader.messages():
            read[conn.topic] = read.get(conn.topic, 0) + 1
            if conn.topic == "/pantograph/joint_states":
                s = deserialize_message(raw, JointState).header.stamp
                stamps.append(s.sec * 10 ** 9 + s.nanosec)
    assert read == {t: n for t, n in counts.items()
                    if n}, "the bag's index and its messages differ"
    return counts, np.array(stamps)


def params_with_gain(tmp_path: pathlib.Path, gain: float = 1.0) -> pathlib.Path:
    """pantograph.yaml with the amplifier gain the hardware driver requires (it has no default)."""
    import yaml

    params = yaml.safe_load(PARAMS_FILE.read_text())
    params["/pantograph/driver"]["ros__parameters"].setdefault("quanser",
                                                               {})["amplifier_gain"] = gain
    path = tmp_path / "pantograph_with_gain.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def run_bringup_and_stop(start_process, tmp_path, sig: int, *options: str):
    bag = tmp_path / "bag"
    proc = start_process(str(executable("pantograph_control", "bringup")), "--plant", "quanser",
                         "--params", str(params_with_gain(tmp_path)), "--record", str(bag),
                         *options)
    rig = Rig()
    seen: list[int] = []
    powered: list[bool] = []

    def on_joint_states(m: JointState) -> None:
        seen.append(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec)
        powered.append(any(v != 0.0 for v in m.effort))

    rig.probe.create_subscription(JointState, "joint_states", on_joint_states, LOOP_QOS)
    try:
        def up() -> bool:
            assert proc.popen.poll() is None, proc.output()
            return len(seen) > 100

        rig.spin_until(up, 90.0, "bringup's driver to publish joint_states")
        assert rig.call(SetBool, "driver/enable", SetBool.Request(data=True), timeout=30).success
        request = StartTrajectory.Request(spec=PathSpec(shape="circle"))
        assert rig.call(StartTrajectory, "trajectory_generator/start", request, timeout=30).success
        # the loop drives the (unmoving) fake card: non-zero voltages for a while
        rig.spin_until(lambda: sum(powered[-200:]) == 200, 30.0,
                       "the motors powered for 200 ticks")
        t_signal = time.time_ns()
        proc.popen.send_signal(sig)
        code = proc.popen.wait(timeout=60)
        rig.spin_for(0.2)
    finally:
        rig.close()
    return proc, code, bag, t_signal, np.array(seen)


def check_stopped_safely(log: pathlib.Path, bag: pathlib.Path, t_signal: int, seen: np.ndarray,
                         output: str) -> None:
    card = card_log(log)
    writes = [(t, buf) for t, name, buf in card["calls"] if name in ("write_analog", "read_write")]
    assert any(any(v != 0.0 for v in buf) for t, buf in writes if t < t_signal), (
        "the motors were never powered")
    t_zero, last = writes[-1]
    assert last == [0.0, 0.0] and card["analog"] == [0.0, 0.0], f"the card's last write is {last}"
    assert t_zero > t_signal
    names = [name for t, name, _buf in card["calls"] if t > t_zero]
    assert names[-1] == "close", f"after the last 0 V: {names}"
    # the bag: finalised after the motors were at 0 V, readable, nothing the probe saw missing
    metadata = bag / "metadata.yaml"
    assert metadata.exists(), output[-3000:]
    assert metadata.stat().st_mtime_ns >= t_zero, (
        "the bag was finalised before the motors were at 0 V")
    counts, stamps = read_bag(bag)
    assert counts.get("/pantograph/joint_states", 0) > 100
    window = seen[(seen >= stamps.min()) & (seen <= stamps.max())]
    missing = np.setdiff1d(window, stamps)
    assert len(missing) == 0, f"{len(missing)} joint_states the probe received are not in the bag"
    assert stamps.max() >= seen[seen < t_signal].max(), "the bag ends before the signal"
    assert "lost" not in output.split("closed", 1)[-1], output[-2000:]


def bringup_stops_safely(start_process, tmp_path, fake_card, signum: int) -> None:
    proc, code, bag, t_signal, seen = run_bringup_and_stop(start_process, tmp_path, signum)
    assert code == 0, proc.output()[-3000:]
    check_stopped_safely(fake_card, bag, t_signal, seen, proc.output())


def test_sigint_of_bringup_stops_the_motors_first_and_finalises_the_bag(
        rclpy_context, start_process, tmp_path, fake_card):
    bringup_stops_safely(start_process, tmp_path, fake_card, signal.SIGINT)


def test_sigterm_of_bringup_stops_the_motors_first_and_finalises_the_bag(
        rclpy_context, start_process, tmp_path, fake_card):
    bringup_stops_safely(start_process, tmp_path, fake_card, signal.SIGTERM)


def test_bringup_processes_passes_its_options_to_the_nodes(rclpy_context):
    """Bringup --processes starts each node with the YAML and its options.

    The options (mode, controller, observer, ...) as command-line parameters; the node must end up
    with the option, also where the YAML sets the same parameter for that node.
    """
    from pantograph_control.bringup import BringupOptions, node_specs, process_argv

    options = BringupOptions(mode="lockstep", controller="pv", observer="derivative",
                             processes=True)
    wanted = {"driver": {"mode": "lockstep"}, "controller": {"controller": "pv",
                                                             "observer": "derivative"},
              "observer": {"observer": "derivative"},
              "trajectory_generator": {"use_sim_time": True}}  # the one timer that needs /clock
    for spec in node_specs(options):
        if spec.role not in wanted:
            continue
        argv = process_argv(spec, PARAMS_FILE)
        node = spec.factory(cli_args=argv[argv.index("--ros-args"):])
        try:
            got = {name: node.get_parameter(name).value for name in wanted[spec.role]}
        finally:
            if hasattr(node, "on_shutdown"):
                node.on_shutdown()
            node.destroy_node()
        assert got == wanted[spec.role], (
            f"{spec.role} started with {got}, bringup asked for {wanted[spec.role]}")
