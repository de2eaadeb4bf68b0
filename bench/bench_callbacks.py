#!/usr/bin/env python3
"""Cost of each node's hot callback, called directly (issue 8: where the loop's time goes).

All five nodes are built in one process (stack defaults, rate ``--rate``) and connected, but no
executor spins: each hot callback is called ``--calls`` times in a row with a realistic message:
wall time per call with ``time.perf_counter_ns`` (median / p99 / max) and the mean CPU time per
call of the calling thread (``time.thread_time_ns`` over all calls; preemption by other processes
is not in it, nor is the middleware threads' share of a publish). Publishing is real
(the in-process subscribers are matched; their queues overflow harmlessly, KEEP_LAST). This is the
per-tick CPU budget without executor overhead or scheduling: at 1 kHz the whole chain of a tick
must fit into 1 ms on one core, together with the executor's own work.

Also timed: one ``publish`` of each loop message type, message construction, and bench-side
prototypes of the fixes recommended in BENCHMARKS.md (a cached reference/preview message; the
trajectory generator sampling only the Cartesian position).

Run:  .venv/bin/python bench/bench_callbacks.py [--rate 1000] [--calls 3000]
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _common as C  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    C.add_common_arguments(parser, default_domain=185)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--profile", action="store_true", help="cProfile each callback run")
    args = C.parse_arguments(parser, argv)

    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PointStamped
    from rclpy.signals import SignalHandlerOptions
    from rclpy.time import Time
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pantograph_control.stack_assembly import stack_specs
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE
    from pantograph_common.loop_codec import encode_joint_state, encode_state_estimate
    from pantograph_common.node_support import JOINT_NAMES, make_executor
    from pantograph_kinematics.path_spec import PathRequest
    from pantograph_msgs.msg import StateEstimate

    _snap = C.cpu_snapshot()
    print(C.header("Hot callbacks called directly (no executor)"))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    rate = args.rate
    specs = stack_specs(mode="realtime", rate=rate, params=C.PARAMS_FILE)
    nodes = [spec.build(C.PARAMS_FILE, **({"auto_enable": True} if spec.role == "driver" else {}))
             for spec in specs]
    sim, obs, ctrl, ik, gen = nodes
    exe = make_executor("events")
    for node in nodes:
        exe.add_node(node)
    deadline = time.monotonic() + 20
    while sim.count_subscribers("/pantograph/joint_states") < 2 and time.monotonic() < deadline:
        exe.spin_once(timeout_sec=0.05)
    for node in nodes:  # stop spinning: callbacks are called by hand from here on
        exe.remove_node(node)
    n = args.calls
    rows = []
    profiles = []

    def run(part: str, what: str, fn) -> None:
        if args.profile:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
            for _ in range(min(n, 1000)):
                fn()
            prof.disable()
            profiles.append((f"{part}: {what}", prof))
        rows.append((part, what, *C.time_calls(fn, n)))

    # ---- driver tick (sim backend step, safety with the workspace guard, joint_states publish)
    clock = {"k": 0}

    def driver_tick():
        # a P law on the true angles keeps the simulated arm near home (inside the safe workspace)
        clock["k"] += 1
        pa, pb = sim.backend.plant.position
        sim.safety.submit_command((0.5 - 5.0 * pa, -0.5 - 5.0 * pb), sim._last_stamp_ns * 1e-9)
        sim.tick()

    run("driver", "ServoDriverNode.tick (1 tick, publishes joint_states)", driver_tick)
    if sim.safety.state.name != "ENABLED":
        print(
            f"- warning: the driver left ENABLED during the tick timing ({sim.safety.state.name}: "
            f"{sim.safety.status().get('reason')}); its figure includes the violation path\n")
    # ---- observer: fed CDR bytes, as its raw subscription delivers them (encoded beforehand)
    stamp = {"ns": time.time_ns()}

    def stamped_bytes(encode, *fields):
        """Return an iterator of messages 1 ms apart from now on.

        CDR, as the raw subscriptions get them.
        """
        first = stamp["ns"]
        count = n + 200 + (min(n, 1000) if args.profile else 0)  # the profiled calls come first
        stamp["ns"] += 1_000_000 * count
        return iter([encode(first + k * 1_000_000, *fields) for k in range(count)])

    joint_states = stamped_bytes(encode_joint_state, JOINT_NAMES, [0.01, -0.01], [0.0, 0.0],
                                 [0.3, -0.2])

    def observer_cb():
        obs._on_joint_states(next(joint_states))

    run("observer", "ObserverNode._on_joint_states (kalman, publishes state_estimate)",
        observer_cb)
    # ---- controller (with a reference)
    from pantograph_msgs.msg import JointReference

    ref = JointReference()
    ref.position, ref.velocity, ref.acceleration = [0.02, -0.02], [0.1, 0.1], [0.0, 0.0]
    ctrl._on_reference(ref)
    estimates = stamped_bytes(encode_state_estimate, [0.01, -0.01], [0.0, 0.0], [0.0, 0.0],
                              "kalman", True,
                              [0.01, -0.01], [0.3, -0.2])

    def controller_cb():
        ctrl._on_estimate(next(estimates))

    run("controller", "ControllerNode._on_estimate (LQ, publishes cmd_voltage + controller/state)",
        controller_cb)
    run("controller", "ControllerNode._on_reference", lambda: ctrl._on_reference(ref))
    # ---- ik
    cx, cy = DEFAULT_LINKAGE.home
    pt = PointStamped()
    pt.point.x, pt.point.y = cx, cy
    phase = {"k": 0}

    def ik_ref():
        phase["k"] += 1
        stamp["ns"] += 1_000_000
        pt.header.stamp = Time(nanoseconds=stamp["ns"]).to_msg()
        a = 1.25 * phase["k"] / rate
        pt.point.x, pt.point.y = cx + 0.02 * math.cos(a) - 0.02, cy + 0.02 * math.sin(a)
        ik._on_reference(pt)

    run("ik", "IkNode._on_reference (IK, publishes reference/joints + reference/preview)", ik_ref)
    joint_states = stamped_bytes(encode_joint_state, JOINT_NAMES, [0.01, -0.01], [0.0, 0.0],
                                 [0.3, -0.2])
    run("ik", "IkNode._on_joint_states (FK, publishes end_effector)",
        lambda: ik._on_joint_states(next(joint_states)))
    # ---- trajectory generator with a running circle
    gen._on_end_effector(pt)  # play the ik: the generator starts a path where the end effector is
    accepted, message, _ = gen.start(PathRequest(shape="circle", revolutions=3.0))
    if not accepted:
        raise SystemExit(f"circle refused: {message}")
    run("trajectory_generator", "_publish_reference (samples the path, publishes reference/ee)",
        gen._publish_reference)
    traj = gen.trajectory
    tnow = {"t": 1.0}

    def sample_full():
        tnow["t"] += 1.0 / rate
        traj.sample(tnow["t"] % traj.duration)

    def sample_xy():
        tnow["t"] += 1.0 / rate
        traj._cartesian(np.array([tnow["t"] % traj.duration]))

    run("trajectory_generator", "Trajectory.sample(t) (all fields, incl. joint_references)",
        sample_full)
    run("prototype", "Trajectory._cartesian([t]) (position only: what _publish_reference needs)",
        sample_xy)
    # ---- publish costs and message conversion: rclpy's message objects against the loop codec
    from rclpy.serialization import deserialize_message, serialize_message

    from pantograph_common import loop_codec
    from pantograph_msgs.msg import VoltageCommand

    js = JointState(name=list(JOINT_NAMES), position=[0.01, -0.01], velocity=[0.0, 0.0],
                    effort=[0.3, -0.2])
    js.header.stamp = Time(nanoseconds=stamp["ns"]).to_msg()
    est = deserialize_message(obs._estimate, StateEstimate)
    cmd = deserialize_message(ctrl._command, VoltageCommand)
    pub_js = sim.joint_states_pub
    for name, msg, pub, decode in (("JointState", js, pub_js, loop_codec.decode_joint_state),
                                   ("StateEstimate", est, obs.publisher,
                                    loop_codec.decode_state_estimate),
                                   ("VoltageCommand", cmd, ctrl.command_pub,
                                    loop_codec.decode_voltage_command)):
        raw = serialize_message(msg)
        run("rclpy", f"publish {name} (a message object; subscribers in-process)",
            lambda: pub.publish(msg))
        run("codec", f"publish {name} (CDR bytes, as the nodes do)", lambda: pub.publish(raw))
        run("rclpy", f"deserialize_message({name})", lambda: deserialize_message(raw, type(msg)))
        run("codec", f"loop_codec decode {name}", lambda: decode(raw))
    run("rclpy", "publish ControllerState", lambda: ctrl.state_pub.publish(ctrl._state))
    run("rclpy", "Time.from_msg(stamp).nanoseconds",
        lambda: Time.from_msg(js.header.stamp).nanoseconds)
    run("rclpy", "Time(nanoseconds=ns).to_msg()", lambda: Time(nanoseconds=stamp["ns"]).to_msg())
    run("rclpy", "Node.get_parameter(name).value", lambda: ik.get_parameter("max_step_gap").value)
    run("rclpy", "Node.get_clock().now()", lambda: gen.get_clock().now())
    horizon = ik.get_parameter("preview_horizon").value
    period = ik.get_parameter("preview_period").value
    future = np.tile([0.01, -0.01], (horizon, 1))

    def build_preview():
        msg = JointTrajectory()
        msg.header.stamp = js.header.stamp
        msg.joint_names = list(JOINT_NAMES)
        for i in range(horizon):
            point = JointTrajectoryPoint()
            point.positions = future[i].tolist()
            dt = period * (i + 1)
            point.time_from_start = Duration(sec=int(dt), nanosec=int(round((dt - int(dt)) * 1e9)))
            msg.points.append(point)
        return msg

    run("ik", f"build reference/preview as _publish_preview does ({horizon} points)",
        build_preview)
    preview = build_preview()
    run("rclpy", f"publish JointTrajectory ({horizon} points)",
        lambda: ik.preview_pub.publish(preview))
    cached = build_preview()

    def cached_preview():
        cached.header.stamp = js.header.stamp
        for point, row in zip(cached.points, future.tolist()):
            point.positions = row
        ik.preview_pub.publish(cached)

    run("prototype", "reference/preview from a cached message (positions only) + publish",
        cached_preview)
    from pantograph_kinematics.ik_node import preview_times_ns

    times_ns = preview_times_ns(horizon, period)
    rows_future = future.tolist()
    run("codec",
        f"reference/preview as CDR bytes, as the ik does ({horizon} points): encode + publish",
        lambda: ik.preview_pub.publish(loop_codec.encode_joint_trajectory(stamp["ns"], JOINT_NAMES,
                                                                          times_ns,
                                                                          rows_future)))
    raw_preview = serialize_message(preview)
    run("rclpy", f"deserialize_message(JointTrajectory) ({horizon} points)",
        lambda: deserialize_message(raw_preview, JointTrajectory))
    run("codec", f"loop_codec decode JointTrajectory ({horizon} points)",
        lambda: loop_codec.decode_joint_trajectory(raw_preview))

    print(
        f"- rate {rate:g} Hz (budget per tick {1e3 / rate:.2f} ms on one core); {n} calls each; "
        f"{C.machine_state(_snap)}\n")
    print(C.table(("node", "call", "CPU per call [us]", "wall median [us]", "wall p99 [us]",
                   "wall max [us]"),
                  [(a, b, C.fmt(c), C.fmt(m), C.fmt(p), C.fmt(x)) for a, b, m, p, x, c in rows]))
    chain = [r for r in rows if r[0] in ("driver", "observer", "controller", "ik",
                                         "trajectory_generator")
             and ("tick" in r[1] or "_on_joint_states" in r[1] or "_on_estimate" in r[1]
                  or "IkNode._on_reference" in r[1] or "_publish_reference" in r[1])]
    total = sum(r[5] for r in chain)
    total_wall = sum(r[2] for r in chain)
    print("\nSum over the callbacks that run once per tick at the stack rate "
          f"({', '.join(r[1].split(' ')[0] for r in chain)}): {total:.0f} us CPU "
          f"({total_wall:.0f} us by the wall medians) = {100 * total * rate / 1e6:.0f} % of one "
          f"core at {rate:g} Hz, before executor and middleware overhead.")
    for title, prof in profiles:
        print(f"\n### cProfile: {title}\n")
        print(C.profile_table(prof, 12))
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
