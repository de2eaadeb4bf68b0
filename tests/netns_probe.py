"""The test's eyes and hands on one "host" of tests/netns_rig.py (a process in a namespace).

    netns_probe.py OUT [--reliable-joint-states]

``--reliable-joint-states`` on the driver's host: joint_states subscribed reliably with a deep
queue, so a probe the machine starves (it runs at normal priority beside the loop's SCHED_FIFO
nodes) catches up from the driver's one-second history instead of losing the ticks a test judges.
Not across the link: a reliable reader there makes the writer repair the whole partition's
history when the link comes back (a burst that took the loop's own joint_states with it).

Writes, one line per event, to OUT (flushed every ``FLUSH_PERIOD``, 10 ms; ``wall`` =
time.time_ns() at reception):

    J stamp p0 p1 e0 e1 wall           joint_states (position [rad], effort = applied voltage [V])
    C stamp v0 v1 wall                 cmd_voltage as it reaches this host
    R stamp x y wall                   reference/ee
    E stamp x y wall                   end_effector
    D wall level {json key/values}     the servo driver's /diagnostics
    A wall {json}                      the answer to a command below

and takes commands on stdin, one JSON object a line:

    {"op": "start", "spec": {...}}     trajectory_generator/start with a PathSpec (fields by name)
    {"op": "follow", "spec": {...}}    a follow_path goal; answers "accepted", later its result
    {"op": "enable", "data": bool}     driver/enable
    {"op": "reset", "position": [a, b]} sim/reset (the plant at rest at these angles [rad])
    {"op": "late", "delay": s, "count": n, "voltage": [v0, v1]}
                                       for the next n joint_states, a cmd_voltage answering the
                                       tick received ``delay`` s before (older than
                                       max_command_age)
"""
from __future__ import annotations

import json
import sys
import threading
import time

#: How often the output is flushed [s]: a line per message flushed at once cost the two probes
#: 30-50 % of a core each at 250 Hz (measured with top), starving the rig's own nodes.
FLUSH_PERIOD = 0.01


def main() -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Point, PointStamped
    from rclpy.action import ActionClient
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pantograph_msgs.action import FollowPath
    from pantograph_msgs.msg import PathSpec, VoltageCommand
    from pantograph_msgs.srv import ResetSimulation, StartTrajectory
    from std_srvs.srv import SetBool

    out = open(sys.argv[1], "a", buffering=1 << 16)
    lock = threading.Lock()
    flushed = [time.monotonic()]

    def flush(now: float) -> None:
        if now - flushed[0] >= FLUSH_PERIOD:
            with lock:
                out.flush()
            flushed[0] = now

    def write(line: str) -> None:
        with lock:
            out.write(line + "\n")
        flush(time.monotonic())

    rclpy.init()
    node = rclpy.create_node(f"netns_probe_{sys.argv[1].split('/')[-1].split('.')[0]}",
                             namespace="/pantograph")
    best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    joint_qos = (QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
                 if "--reliable-joint-states" in sys.argv[2:] else best_effort)  # module docstring
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    ns = lambda st: st.sec * 1_000_000_000 + st.nanosec  # noqa: E731
    recent: list[tuple[int, float]] = []  # (stamp, wall s) of the joint_states received
    late = {"left": 0}
    late_pub = node.create_publisher(VoltageCommand, "cmd_voltage", 10)

    def on_joint(m: JointState) -> None:
        stamp = ns(m.header.stamp)
        write(
            f"J {stamp} {float(m.position[0])!r} {float(m.position[1])!r} {float(m.effort[0])!r} "
            f"{float(m.effort[1])!r} {time.time_ns()}")
        now = time.monotonic()
        recent.append((stamp, now))
        del recent[:-2000]
        if late["left"] > 0:
            old = [s for s, t in recent if t <= now - late["delay"]]
            if old:
                cmd = VoltageCommand()
                cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(old[-1], 1_000_000_000)
                cmd.voltage = [float(v) for v in late["voltage"]]
                late_pub.publish(cmd)
                late["left"] -= 1
                if late["left"] == 0:
                    write(f"A {time.time_ns()} " + json.dumps({"op": "late", "done": True}))

    def on_diag(m: DiagnosticArray) -> None:
        for status in m.status:
            if "servo driver" in status.name:
                level = status.level[0] if isinstance(status.level,
                                                      (bytes, bytearray)) else int(status.level)
                values = {kv.key: kv.value for kv in status.values}
                values["_message"] = status.message
                write(f"D {time.time_ns()} {level} " + json.dumps(values))

    node.create_subscription(JointState, "joint_states", on_joint, joint_qos)
    node.create_subscription(VoltageCommand, "cmd_voltage",
                             lambda m: write(
                                 f"C {ns(m.header.stamp)} {float(m.voltage[0])!r} "
                                 f"{float(m.voltage[1])!r} {time.time_ns()}"),
                             best_effort)
    node.create_subscription(PointStamped, "reference/ee",
                             lambda m: write(
                                 f"R {ns(m.header.stamp)} {m.point.x!r} {m.point.y!r} "
                                 f"{time.time_ns()}"),
                             reliable)
    node.create_subscription(PointStamped, "end_effector",
                             lambda m: write(
                                 f"E {ns(m.header.stamp)} {m.point.x!r} {m.point.y!r} "
                                 f"{time.time_ns()}"),
                             reliable)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, reliable)
    start_client = node.create_client(StartTrajectory, "trajectory_generator/start")
    enable_client = node.create_client(SetBool, "driver/enable")
    reset_client = node.create_client(ResetSimulation, "sim/reset")
    follow_client = ActionClient(node, FollowPath, "follow_path")

    def spec_of(fields: dict) -> PathSpec:
        spec = PathSpec()
        for key, value in fields.items():
            if key in ("center",):
                setattr(spec, key, Point(x=value[0], y=value[1]))
            else:
                setattr(spec, key, value)
        return spec

    def answer(payload: dict) -> None:
        write(f"A {time.time_ns()} " + json.dumps(payload))

    def handle(request: dict) -> None:
        op = request["op"]
        if op == "start":
            if not start_client.wait_for_service(timeout_sec=10.0):
                answer({"op": op, "success": False, "message": "service not available"})
                return
            future = start_client.call_async(
                StartTrajectory.Request(spec=spec_of(request["spec"])))
            future.add_done_callback(lambda f: answer({"op": op, "success": f.result().success,
                                                       "message": f.result().message,
                                                       "duration": f.result().duration}))
        elif op == "follow":
            if not follow_client.wait_for_server(timeout_sec=10.0):
                answer({"op": op, "accepted": False, "message": "action server not available"})
                return
            goal = FollowPath.Goal(spec=spec_of(request["spec"]))
            sent = follow_client.send_goal_async(goal)

            def on_goal(f) -> None:
                handle_ = f.result()
                answer({"op": op, "accepted": bool(handle_.accepted)})
                if handle_.accepted:
                    handle_.get_result_async().add_done_callback(
                        lambda r: answer({"op": "result", "success": r.result().result.success,
                                          "message": r.result().result.message,
                                          "duration": r.result().result.duration}))

            sent.add_done_callback(on_goal)
        elif op in ("enable", "reset"):
            client = enable_client if op == "enable" else reset_client
            request_ = (SetBool.Request(data=bool(request["data"])) if op == "enable"
                        else ResetSimulation.Request(position=[float(a)
                                                               for a in request["position"]]))
            if not client.wait_for_service(timeout_sec=10.0):
                answer({"op": op, "success": False, "message": "service not available"})
                return
            client.call_async(request_).add_done_callback(
                lambda f: answer({"op": op, "success": f.result().success,
                                  "message": f.result().message}))
        elif op == "late":
            late.update(delay=float(request["delay"]), voltage=request["voltage"],
                        left=int(request["count"]))
        else:
            answer({"op": op, "error": "unknown op"})

    requests: list[dict] = []

    def read_stdin() -> None:
        for line in sys.stdin:
            if line.strip():
                with lock:
                    requests.append(json.loads(line))

    threading.Thread(target=read_stdin, daemon=True).start()
    executor = EventsExecutor()
    executor.add_node(node)
    write(f"A {time.time_ns()} " + json.dumps({"op": "ready"}))
    out.flush()
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=FLUSH_PERIOD)
            flush(time.monotonic())
            with lock:
                pending, requests[:] = list(requests), []
            for request in pending:
                handle(request)
    except KeyboardInterrupt:
        pass
    finally:
        out.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
