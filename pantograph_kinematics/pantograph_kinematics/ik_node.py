"""``ik`` node: end-effector references -> joint references; joint states -> end effector.

- ``reference/ee`` (PointStamped, m) -> ``reference/joints`` (JointReference: IK angles, and the
  velocity and acceleration feed-forward from backward differences over the stamps; a jump or a
  gap in the stream counts as a new set point, with zero feed-forward). A point outside the safe
  workspace (or NaN/inf) is refused with the violated constraint logged and counted, nothing is
  published, and the last safe reference stays in force.
- ``reference/preview`` (JointTrajectory): the coming joint references for the MPC, sampled every
  ``preview_period`` s over ``preview_horizon`` steps from the timed ``path`` the trajectory
  generator follows (a constant reference when there is none).
- ``joint_states`` -> ``end_effector`` (FK of the measured angles) and, at ``marker_rate``, the
  linkage as visualization_msgs markers on ``linkage_markers`` (for RViz).
- service ``ik/compute``: a point -> angles, or success=false with the violated constraint.
"""
from __future__ import annotations


import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from pantograph_msgs.msg import JointReference
from pantograph_msgs.srv import ComputeIK

from .kinematics import forward_kinematics, inverse_kinematics_nan, linkage_points
from .node_support import (DEFAULT_QOS, JOINT_NAMES, LATCHED_QOS, LOOP_QOS, MAX_JOINT_ANGLE, NAMESPACE, describe,
                           run_node, stamp_ns)
from .trajectory_generator_node import declare_workspace_parameters

FRAME = "pantograph_base"


class IkNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "ik", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        d = self.declare_parameter
        d("preview_horizon", 20, describe("reference/preview length [samples]", 1, 1000, integer=True))
        d("preview_period", 0.005, describe("reference/preview spacing [s] (the MPC period)", 1e-4, 1.0))
        d("max_step_gap", 0.01, describe("a reference later than this after the previous one is a new set point [s]", 1e-4, 10.0))
        d("max_joint_speed", 20.0, describe("faster implied joint motion is a set-point jump [rad/s]", 0.1, 1000.0))
        d("marker_rate", 20.0, describe("linkage marker rate [Hz] (0 = none)", 0.0, 100.0))
        d("executor", "events", describe("executor when run alone", read_only=True))
        self.workspace = declare_workspace_parameters(self)
        self.linkage = self.workspace.linkage
        self.joints_pub = self.create_publisher(JointReference, "reference/joints", LOOP_QOS)
        self.preview_pub = self.create_publisher(JointTrajectory, "reference/preview", DEFAULT_QOS)
        self.ee_pub = self.create_publisher(PointStamped, "end_effector", DEFAULT_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "linkage_markers", DEFAULT_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self.create_subscription(PointStamped, "reference/ee", self._on_reference, DEFAULT_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, LOOP_QOS)
        self.create_subscription(Path, "path", self._on_path, LATCHED_QOS)
        self.create_service(ComputeIK, "ik/compute", self._on_compute)
        self.create_timer(1.0, self._publish_diagnostics)
        marker_rate = self.get_parameter("marker_rate").value
        if marker_rate > 0:
            self.create_timer(1.0 / marker_rate, self._publish_markers)
        self._history: list[tuple[float, np.ndarray]] = []  # (t, q) of the last accepted references
        self._path_t: np.ndarray | None = None
        self._path_xy: np.ndarray | None = None
        self._measured: np.ndarray | None = None
        self._reference = JointReference()
        self._preview: JointTrajectory | None = None
        self._preview_spacing = 0.0
        self._last_preview_t: float | None = None
        self._ee = PointStamped()
        self._ee.header.frame_id = FRAME
        self.counters = {"references": 0, "refused": 0, "end_effector": 0, "previews": 0, "dropped_joint_states": 0,
                         "refused_compute": 0}
        self.last_refusal = ""

    # ------------------------------------------------------------ IK with the workspace check
    def solve(self, x: float, y: float) -> tuple[np.ndarray | None, str, str]:
        """(angles, constraint, message): angles None when refused."""
        violations = self.workspace.check_point(x, y)
        if violations:
            first = violations[0]
            return None, first.constraint, "; ".join(v.message for v in violations)
        ta, tb = inverse_kinematics_nan(x, y, self.linkage)
        q = np.array([float(ta), float(tb)])
        if not np.all(np.isfinite(q)):
            return None, "unreachable", f"({x}, {y}) m is out of reach"
        return q, "", ""

    def _on_reference(self, msg: PointStamped) -> None:
        x, y = msg.point.x, msg.point.y
        q, constraint, message = self.solve(x, y)
        if q is None:
            self.counters["refused"] += 1
            self.last_refusal = message
            self.get_logger().error(f"reference ({x:.4f}, {y:.4f}) m refused [{constraint}]: {message}",
                                    throttle_duration_sec=1.0)
            return
        t = stamp_ns(msg.header.stamp) * 1e-9
        velocity, acceleration = self._feedforward(t, q)
        ref = self._reference
        ref.header.stamp = msg.header.stamp
        ref.position = q.tolist()
        ref.velocity = velocity.tolist()
        ref.acceleration = acceleration.tolist()
        self.joints_pub.publish(ref)
        self.counters["references"] += 1
        self._publish_preview(msg.header.stamp, t, q)

    def _feedforward(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backward differences over the last three references (rad/s, rad/s^2)."""
        gap = self.get_parameter("max_step_gap").value
        history = self._history
        if history and (t - history[-1][0] > gap or t <= history[-1][0]):
            history.clear()
        history.append((t, q))
        del history[:-3]
        velocity = np.zeros(2)
        acceleration = np.zeros(2)
        if len(history) >= 2:
            (t1, q1), (t2, q2) = history[-2], history[-1]
            velocity = (q2 - q1) / (t2 - t1)
            if np.max(np.abs(velocity)) > self.get_parameter("max_joint_speed").value:
                history[:] = [(t, q)]  # a set-point jump: no feed-forward
                return np.zeros(2), np.zeros(2)
            if len(history) == 3:
                t0, q0 = history[0]
                v0 = (q1 - q0) / (t1 - t0)
                acceleration = (velocity - v0) / (0.5 * (t2 - t0))
        return velocity, acceleration

    def _on_path(self, msg: Path) -> None:
        if not msg.poses:
            self._path_t = self._path_xy = None
            return
        self._path_t = np.array([stamp_ns(p.header.stamp) * 1e-9 for p in msg.poses])
        self._path_xy = np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses])

    def _publish_preview(self, stamp, t: float, q: np.ndarray) -> None:
        """The coming joint references, once per preview_period (the MPC's rate); the message and
        its points are built once and only their positions change (this runs at the loop rate)."""
        n = self.get_parameter("preview_horizon").value
        period = self.get_parameter("preview_period").value
        if self._last_preview_t is not None and 0.0 <= t - self._last_preview_t < period - 1e-9:
            return
        self._last_preview_t = t
        times = t + period * np.arange(1, n + 1)
        future = None
        if self._path_t is not None and len(self._path_t) > 1 and self._path_t[0] <= t <= self._path_t[-1] + period * n:
            xs = np.interp(times, self._path_t, self._path_xy[:, 0])
            ys = np.interp(times, self._path_t, self._path_xy[:, 1])
            ta, tb = inverse_kinematics_nan(xs, ys, self.linkage)
            future = np.column_stack([ta, tb])
            if not np.all(np.isfinite(future)):
                future = None
        msg = self._preview_message(n, period)
        msg.header.stamp = stamp
        if future is None:
            constant = q.tolist()
            for point in msg.points:
                point.positions = constant
        else:
            for point, row in zip(msg.points, future.tolist()):
                point.positions = row
        self.preview_pub.publish(msg)
        self.counters["previews"] += 1

    def _preview_message(self, n: int, period: float) -> JointTrajectory:
        if self._preview is None or len(self._preview.points) != n or self._preview_spacing != period:
            msg = JointTrajectory()
            msg.joint_names = list(JOINT_NAMES)
            for i in range(n):
                point = JointTrajectoryPoint()
                dt = period * (i + 1)
                point.time_from_start = Duration(sec=int(dt), nanosec=int(round((dt - int(dt)) * 1e9)))
                msg.points.append(point)
            self._preview, self._preview_spacing = msg, period
        return self._preview

    # ------------------------------------------------------------ measured side
    def _on_joint_states(self, msg: JointState) -> None:
        if len(msg.position) != 2:
            self.counters["dropped_joint_states"] += 1
            return
        ta, tb = msg.position
        if not (abs(ta) <= MAX_JOINT_ANGLE and abs(tb) <= MAX_JOINT_ANGLE):  # also NaN/inf
            self.counters["dropped_joint_states"] += 1
            return
        try:
            x, y = forward_kinematics(ta, tb, self.linkage)
        except ValueError:  # the linkage cannot close at these angles
            self.counters["dropped_joint_states"] += 1
            return
        self._measured = np.array([ta, tb])
        ee = self._ee
        ee.header.stamp = msg.header.stamp
        ee.point.x, ee.point.y = float(x), float(y)
        self.ee_pub.publish(ee)
        self.counters["end_effector"] += 1

    def _publish_markers(self) -> None:
        if self._measured is None:
            return
        points = linkage_points(self._measured[0], self._measured[1], self.linkage)
        marker = Marker()
        marker.header.frame_id = FRAME
        marker.header.stamp = self.get_clock().now().to_msg()
        marker.ns, marker.id, marker.type, marker.action = "linkage", 0, Marker.LINE_LIST, Marker.ADD
        marker.scale.x = 0.004
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.1, 0.4, 0.9, 1.0
        marker.pose.orientation.w = 1.0
        a, b, c, dd, e = (np.asarray(p, float) for p in (points.A, points.B, points.C, points.D, points.E))
        for p, q in ((a, c), (c, e), (b, dd), (dd, e)):
            marker.points.append(Point(x=float(p[0]), y=float(p[1])))
            marker.points.append(Point(x=float(q[0]), y=float(q[1])))
        self.marker_pub.publish(MarkerArray(markers=[marker]))

    def _on_compute(self, request: ComputeIK.Request, response: ComputeIK.Response):
        q, constraint, message = self.solve(request.point.x, request.point.y)
        response.success = q is not None
        if q is None:
            self.counters["refused_compute"] += 1
        response.position = q.tolist() if q is not None else [0.0, 0.0]
        response.violated_constraint = constraint
        response.message = message or "inside the safe workspace"
        return response

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if self.counters["refused"] else DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: inverse kinematics",
            message=self.last_refusal or "ok",
            values=[KeyValue(key=k, value=str(v)) for k, v in self.counters.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    return run_node(IkNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
