"""Bag helpers and the analysis.

Metrics on synthetic signals with known answers, bags written with pantograph_control.bag and read
back (MCAP and sqlite3), the ``analyze`` command.
"""
from __future__ import annotations

import io
import json
import math
import pathlib

import numpy as np
import pytest

from pantograph_control.bag_analysis import (ProgressBar, analyze_bag, analyze_data, ee_tracking,
                                        find_steps, format_table, joint_steps, main,
                                        voltage_usage, zoh)
from pantograph_control.bag import (STACK_TOPICS, BagWriter, bag_summary, interface_share_dir,
                                    make_qos, make_typestore, read_bag)
from pantograph_kinematics.kinematics import Linkage, forward_kinematics

RATE = 1000.0
DT = 1.0 / RATE


# ----------------------------------------------------------------------------- typestore
def test_typestore_hashes_equal_the_ones_rosidl_generated():
    store = make_typestore()
    share = interface_share_dir("pantograph_msgs")
    checked = 0
    for kind in ("msg", "srv"):
        for path in sorted((share / kind).glob("*.json")):
            for entry in json.loads(path.read_text())["type_hashes"]:
                name = entry["type_name"]
                if name.startswith("pantograph_msgs/") and name in store.fielddefs:
                    assert store.hash_rihs01(name) == entry["hash_string"], name
                    checked += 1
    # 6 messages and the request/response of 5 services
    assert checked >= 16
    for msgtype in STACK_TOPICS.values():
        assert msgtype in store.fielddefs


def test_qos_and_writer_refuse_bad_input(tmp_path):
    with pytest.raises(ValueError, match="reliability"):
        make_qos(reliability="sometimes")
    with pytest.raises(ValueError, match="depth"):
        make_qos(depth=-1)
    with pytest.raises(ValueError, match="storage"):
        BagWriter(tmp_path / "b", storage="rosbag1")
    (tmp_path / "exists").mkdir()
    with pytest.raises(ValueError, match="exists"):
        BagWriter(tmp_path / "exists")
    with BagWriter(tmp_path / "ok") as writer:
        with pytest.raises(ValueError, match="not in the typestore"):
            writer.add_topic("/x", "no_pkg/msg/Nothing")
        with pytest.raises(ValueError, match="not added"):
            writer.write_raw("/x", 0, b"")
        writer.add_topic("/pantograph/cmd_voltage", "pantograph_msgs/msg/VoltageCommand")
        with pytest.raises(ValueError, match="added already"):
            writer.add_topic("/pantograph/cmd_voltage", "pantograph_msgs/msg/VoltageCommand")
    with pytest.raises(ValueError, match="does not exist"):
        read_bag(tmp_path / "missing")


# ----------------------------------------------------------------------------- pure metrics
def test_zoh_holds_the_last_value():
    out = zoh([0.0, 1.0, 2.0], [[1, 10], [2, 20], [3, 30]], [-0.5, 0.0, 0.5, 1.0, 5.0])
    assert np.isnan(out[0]).all()
    assert out[1:].tolist() == [[1, 10], [1, 10], [2, 20], [3, 30]]


def piecewise_reference(t: np.ndarray) -> np.ndarray:
    r = np.zeros_like(t)
    r[(t >= 0.5) & (t < 1.5)] = 0.4
    ramp = (t >= 1.5) & (t < 1.8)
    r[ramp] = 0.4 - (t[ramp] - 1.5) / 0.3 * 0.3
    r[(t >= 1.8) & (t < 3.0)] = 0.1
    sine = (t >= 3.0) & (t < 4.5)
    r[sine] = 0.1 + 0.1 * np.sin(4.0 * (t[sine] - 3.0))
    r[t >= 4.5] = 0.2
    r[(t >= 5.2) & (t < 5.6)] = 0.2 + 0.001  # too small to count
    return r


def test_find_steps_instantaneous_ramped_and_not_a_step():
    t = np.arange(0, 6.0, DT)
    steps = find_steps(t, piecewise_reference(t), max_transition=1.0)
    assert len(steps) == 2
    a, b = steps
    assert (a.t_step, a.t_reached, a.r_from, a.r_to) == pytest.approx((0.5, 0.5, 0.0, 0.4))
    assert a.t_end == pytest.approx(1.5)  # the ramp starts at 0.4 at t = 1.5
    # the ramp: timed from when the reference left 0.4 until the end of the hold at 0.1
    assert (b.t_step, b.t_reached, b.r_from, b.r_to) == pytest.approx((1.501, 1.8, 0.4, 0.1))
    assert b.t_end == pytest.approx(3.0)
    # the default 2 s limit on the transition counts the 1.5 s sine segment as a move as well;
    # the 0.001 rad bump is below min_step either way
    third = find_steps(t, piecewise_reference(t))[2:]
    assert ([(s.t_step, s.t_reached, s.r_from, s.r_to) for s in third]
            == [pytest.approx((3.001, 4.5, 0.1, 0.2))])
    with pytest.raises(ValueError, match="min_step"):
        find_steps(t, t, min_step=0)


def test_first_hold_counts_as_a_step_from_the_measured_start():
    t = np.arange(0, 1.0, DT)
    r = np.full_like(t, np.nan)
    r[100:] = 0.3
    (s,) = find_steps(t, r, y=np.zeros_like(t))
    assert (s.t_step, s.r_from, s.r_to) == pytest.approx((0.1, 0.0, 0.3))
    assert find_steps(t, r) == []


def first_order(t: np.ndarray, t0: float, r_from: float, r_to: float, tc: float) -> np.ndarray:
    y = np.full_like(t, r_from)
    on = t >= t0
    y[on] = r_to + (r_from - r_to) * np.exp(-(t[on] - t0) / tc)
    return y


def test_step_metrics_of_a_first_order_response():
    """Rise 10-90 % = T ln 9, 1 % settling = T ln 100, no overshoot, e_ss = 0."""
    t = np.arange(0, 2.0, DT)
    r = np.where(t >= 0.5, 0.4363, 0.0)
    tc = 0.05
    (res,) = joint_steps(t, first_order(t, 0.5, 0.0, 0.4363, tc), r, name="servo_a")
    m = res.metrics
    assert m.rise_time == pytest.approx(tc * math.log(9), abs=DT)
    assert m.settling_time == pytest.approx(tc * math.log(100), abs=DT)
    assert m.overshoot == 0.0
    assert abs(m.steady_state_error) < 1e-9
    assert res.name == "servo_a" and res.step.r_to == pytest.approx(0.4363)


def test_step_metrics_of_a_second_order_response():
    """Overshoot exp(-zeta pi / sqrt(1 - zeta^2)) and peak time pi / (wn sqrt(1 - zeta^2))."""
    zeta, wn = 0.5, 20.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    t = np.arange(0, 2.0, DT)
    s = np.clip(t - 0.3, 0, None)
    y = -0.2 * (1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta * wn / wd * np.sin(wd * s)))
    r = np.where(t >= 0.3, -0.2, 0.0)
    (res,) = joint_steps(t, y, r)
    assert res.metrics.overshoot == pytest.approx(
        100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-3)
    assert res.metrics.peak_time == pytest.approx(math.pi / wd, abs=DT)
    assert res.metrics.peak == pytest.approx(-0.2 * (1 + res.metrics.overshoot / 100), rel=1e-6)


def test_voltage_usage():
    u = voltage_usage([10.0, -10.0, 5.0, 0.0], limit=10.0)
    assert ((u.max_abs, u.rms, u.mean_abs, u.at_limit, u.samples)
            == pytest.approx((10, 7.5, 6.25, 0.5, 4)))
    with pytest.raises(ValueError):
        voltage_usage([np.nan])


def test_ee_tracking_error_is_the_distance_to_the_fk():
    theta = np.column_stack([np.linspace(-0.3, 0.3, 50), np.linspace(0.2, -0.2, 50)])
    x, y = forward_kinematics(theta[:, 0], theta[:, 1], Linkage())
    xy, err = ee_tracking(theta, np.column_stack([x + 0.003, y + 0.004]))
    assert np.allclose(xy, np.column_stack([x, y]))
    assert np.allclose(err, 0.005)


def test_progress_bar_draws_only_for_long_runs():
    stream = io.StringIO()
    bar = ProgressBar("reading", stream=stream, min_total=100)
    bar(5, 10)
    assert stream.getvalue() == ""
    for done in range(0, 1001, 50):
        bar(done, 1000)
    bar.close()
    text = stream.getvalue()
    assert "100 % (1000/1000)" in text and text.endswith("\n") and "[###" in text


# ----------------------------------------------------------------------------- bags
TC = (0.05, 0.08)
STEPS = ((0.5, 0.0, 0.4363), (1.5, 0.0, -0.2))  # (t, from, to) per joint


def synthetic_run():
    """Return a 3 s 'closed loop': each joint answers its reference step as a first-order lag."""
    t = np.arange(0, 3.0, DT)
    ref = np.column_stack([np.where(t >= t0, r1, r0) for t0, r0, r1 in STEPS])
    pos = np.column_stack([first_order(t, t0, r0, r1, tc) for (t0, r0, r1), tc in zip(STEPS, TC)])
    cmd = np.clip(15.5 * (ref - pos), -10.0, 10.0)
    return t, ref, pos, cmd


ALL_TOPICS = ("/pantograph/joint_states", "/pantograph/reference/joints",
              "/pantograph/cmd_voltage",
              "/pantograph/reference/ee", "/pantograph/controller/state", "/pantograph/path")


def late_ticks(t: np.ndarray) -> np.ndarray:
    """Wall-clock stamps of ticks of which every 25th runs 2 ms late (the real-time simulator)."""
    late = np.where(np.arange(t.size) % 25 == 0, 3.0, 1.0)
    return np.concatenate([[0.0], np.cumsum(late[1:] * DT)])


def write_synthetic_bag(path: pathlib.Path, storage: str = "mcap", ref_clock_offset: float = 0.0,
                        topics: tuple[str, ...] = ALL_TOPICS, late: bool = False):
    store = make_typestore()
    T = store.types
    t, ref, pos, cmd = synthetic_run()
    wall = dict(zip(np.round(t, 9), late_ticks(t) if late else t))

    def header(sec: float):
        sec = wall.get(round(sec - ref_clock_offset, 9), sec - ref_clock_offset) + ref_clock_offset
        ns = int(round(sec * 1e9))
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                                               nanosec=ns % 10**9),
                                        frame_id="")

    link = Linkage()
    with BagWriter(path, storage=storage, typestore=store) as w:
        for topic in topics:
            w.add_topic(topic, STACK_TOPICS[topic])
        write = w.write

        def w_write(topic, stamp, msg):
            if topic in topics:
                write(topic, stamp, msg)

        w.write = w_write
        poses = [T["geometry_msgs/msg/PoseStamped"](
            header=header(0.0), pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.15 + 0.001 * i, y=0.15, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
            for i in range(5)]
        w.write("/pantograph/path", 0, T["nav_msgs/msg/Path"](header=header(0.0), poses=poses))
        for k in range(t.size):
            recv = int(round(wall[round(t[k], 9)] * 1e9)) + 200_000  # 0.2 ms after the stamp
            if k % 10 == 0:  # references at 100 Hz
                w.write("/pantograph/reference/joints", recv - 100_000,
                        T["pantograph_msgs/msg/JointReference"](
                    header=header(t[k] + ref_clock_offset), position=ref[k].copy(),
                    velocity=np.zeros(2), acceleration=np.zeros(2)))
                x, y = forward_kinematics(ref[k, 0], ref[k, 1], link)
                w.write("/pantograph/reference/ee", recv - 100_000,
                        T["geometry_msgs/msg/PointStamped"](
                    header=header(t[k] + ref_clock_offset),
                    point=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0)))
            w.write("/pantograph/joint_states", recv, T["sensor_msgs/msg/JointState"](
                header=header(t[k]), name=["servo_a", "servo_b"], position=pos[k].copy(),
                velocity=np.zeros(2), effort=cmd[k].copy()))
            w.write("/pantograph/cmd_voltage", recv + 100_000,
                    T["pantograph_msgs/msg/VoltageCommand"](
                header=header(t[k]), voltage=cmd[k].copy()))
            w.write("/pantograph/controller/state", recv + 100_000,
                    T["pantograph_msgs/msg/ControllerState"](
                header=header(t[k]), controller="pv", observer="derivative", mode="running",
                reference=ref[k].copy(), position=pos[k].copy(), velocity=np.zeros(2),
                error=(ref[k] - pos[k]).copy(), command=cmd[k].copy(),
                saturated=np.abs(cmd[k]) >= 10.0, solve_time=1e-5 * (k % 7)))
    return t, ref, pos, cmd


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    """Return the synthetic run in an MCAP bag.

    Written once for the tests below (they only read it).
    """
    bag = tmp_path_factory.mktemp("bags") / "run"
    return bag, write_synthetic_bag(bag)


def test_bag_round_trip(synthetic_bag):
    bag, (t, ref, pos, cmd) = synthetic_bag
    summary = bag_summary(bag)
    assert summary["/pantograph/joint_states"]["count"] == t.size
    assert summary["/pantograph/reference/joints"]["count"] == t.size // 10
    assert (summary["/pantograph/joint_states"]["hash"]
            == make_typestore().hash_rihs01("sensor_msgs/msg/JointState"))
    data = read_bag(bag, keep_messages=["/pantograph/path"])
    js = data["/pantograph/joint_states"]
    assert np.allclose(js.stamp, t) and np.allclose(js.t, t + 2e-4)
    assert np.array_equal(js["position"], pos)
    assert np.array_equal(js["effort"], cmd)
    assert js["name"][0].tolist() == ["servo_a", "servo_b"]
    assert np.array_equal(data["/pantograph/cmd_voltage"]["voltage"], cmd)
    st = data["/pantograph/controller/state"]
    assert st["mode"][0] == "running" and st["saturated"].dtype == bool
    assert len(data["/pantograph/path"].messages) == 1
    assert len(data["/pantograph/path"].messages[0].poses) == 5
    with pytest.raises(KeyError, match="no field"):
        js["nothing"]


def test_sqlite3_bag_round_trip(tmp_path):
    bag = tmp_path / "run"
    t, ref, pos, cmd = write_synthetic_bag(bag, "sqlite3", topics=ALL_TOPICS[:3])
    assert list(bag.glob("*.db3"))
    data = read_bag(bag)
    assert sorted(data) == sorted(ALL_TOPICS[:3])
    assert np.array_equal(data["/pantograph/joint_states"]["position"], pos)
    assert np.array_equal(data["/pantograph/reference/joints"]["position"], ref[::10])
    assert np.array_equal(data["/pantograph/cmd_voltage"]["voltage"], cmd)


def test_analysis_of_a_bag_recovers_the_known_answers(synthetic_bag):
    bag, (t, ref, pos, cmd) = synthetic_bag
    a = analyze_bag(bag)
    assert a.joint_names == ["servo_a", "servo_b"]
    assert [(s.name, s.step.t_step) for s in a.steps] == [("servo_a", 0.5), ("servo_b", 1.5)]
    for s, tc in zip(a.steps, TC):
        assert s.metrics.settling_time == pytest.approx(tc * math.log(100), abs=DT)
        assert s.metrics.rise_time == pytest.approx(tc * math.log(9), abs=DT)
        assert s.metrics.overshoot == 0.0
    e = ref - pos
    for j, name in enumerate(a.joint_names):
        assert a.joint_tracking[name].rms == pytest.approx(math.sqrt(np.mean(e[:, j] ** 2)),
                                                           rel=1e-9)
        assert a.joint_tracking[name].max == pytest.approx(np.max(np.abs(e[:, j])))
        assert a.voltage_command[name] == voltage_usage(cmd[:, j])
        assert a.voltage_applied[name] == voltage_usage(cmd[:, j])
    xr, yr = forward_kinematics(ref[:, 0], ref[:, 1], Linkage())
    xm, ym = forward_kinematics(pos[:, 0], pos[:, 1], Linkage())
    err = np.hypot(xr - xm, yr - ym)
    assert a.ee_tracking.max == pytest.approx(err.max(), rel=1e-9)
    assert a.ee_tracking.rms == pytest.approx(math.sqrt(np.mean(err ** 2)), rel=1e-9)
    assert a.controller["solve_time_max"] == pytest.approx(6e-5)
    assert a.controller["mode"] == {"running": t.size}
    assert a.controller["saturated_share"][0] == pytest.approx(np.mean(np.abs(cmd[:, 0]) >= 10.0))
    # a window: only the second step
    b = analyze_bag(bag, start=1.0, end=3.0)
    assert [s.name for s in b.steps] == ["servo_b"]
    table = format_table(a)
    assert "servo_a" in table and "end effector [mm]" in table
    json.dumps(a.as_dict())  # JSON-safe


def test_references_on_another_clock_are_mapped_through_reception_times(tmp_path):
    """A reference node not on sim time stamps with another clock.

    The reception times place its messages on the joint_states clock (to within the 0.1 ms
    reception offsets).
    """
    bag = tmp_path / "run"
    write_synthetic_bag(bag, ref_clock_offset=1.7e9, topics=ALL_TOPICS[:2])
    a = analyze_bag(bag)
    assert [s.name for s in a.steps] == ["servo_a", "servo_b"]
    assert a.steps[0].step.t_step == pytest.approx(0.5, abs=DT)


def test_ticks_time_base_for_the_real_time_simulator(tmp_path):
    """Late ticks stretch the wall-clock stamps (8 %), not the plant's time.

    On the ticks time base the settling time is the plant's own again.
    """
    bag = tmp_path / "rt"
    write_synthetic_bag(bag, topics=ALL_TOPICS[:2], late=True)
    ticks = analyze_bag(bag, time_base="ticks")
    assert [s.name for s in ticks.steps] == ["servo_a", "servo_b"]
    for s, tc in zip(ticks.steps, TC):
        assert s.metrics.settling_time == pytest.approx(tc * math.log(100), abs=2 * DT)
    stamped = analyze_bag(bag)
    assert stamped.steps[0].metrics.settling_time > 1.05 * TC[0] * math.log(100)
    with pytest.raises(ValueError, match="time_base"):
        analyze_bag(bag, time_base="wall")


def test_analyze_command(synthetic_bag, tmp_path, capsys):
    bag, _ = synthetic_bag
    out = tmp_path / "figs"
    report = tmp_path / "a.json"
    assert main([str(bag), "--out", str(out), "--json", str(report), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "steps" in text and "tracking error" in text and "voltage" in text
    for name in ("joints", "xy", "voltages", "errors"):
        assert (out / f"{name}.png").stat().st_size > 10000
    result = json.loads(report.read_text())
    assert result["steps"][0]["settling_time"] == pytest.approx(TC[0] * math.log(100), abs=DT)
    assert main([str(tmp_path / "nothing"), "--no-progress"]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_analysis_needs_joint_states():
    with pytest.raises(ValueError, match="joint_states"):
        analyze_data({})
