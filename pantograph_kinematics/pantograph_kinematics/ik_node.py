"""``ik`` node: end-effector references -> joint references; joint states -> end effector.

- ``reference/ee`` (PointStamped, m) -> ``reference/joints`` (JointReference, one per reference:
  IK angles, and the velocity and acceleration feed-forward at the reference's stamp from the
  quadratic through the last three references; with two, the backward difference; while the
  reference lies on the timed ``path``, centred differences along the path instead, which do not
  lag at the generator's 200 Hz: streams.TimedPath; a jump or a gap in the stream counts as a new
  set point, with zero feed-forward). While the stream is on the timed path, the reference sent is
  the path's ``reference_lead`` (default 25 ms) later, stamped with that time (the stamp is the
  time a reference is valid for): the controller then has the references on both sides of the
  time its command acts, and interpolates between them (controller_loop.ReferenceTrack) instead
  of carrying the last one forward across a corner (``references_ahead`` on /diagnostics counts
  them). A point outside the safe
  workspace (or NaN/inf) is refused with the violated constraint logged and counted, nothing is
  published, and the last safe reference stays in force.
- ``reference/preview`` (JointTrajectory): the coming joint references for the MPC, sampled every
  ``preview_period`` s over ``preview_horizon`` steps from the timed ``path`` the trajectory
  generator follows (a constant reference when there is none).
- ``joint_states`` -> ``end_effector`` (FK of the measured angles) at ``end_effector_rate``
  (default 100 Hz, monitoring; 0 = on every joint_states) by the joint_states stamps, every
  message still checked and counted when unusable; and, at ``marker_rate``, the linkage as
  visualization_msgs markers on ``linkage_markers`` (for RViz).
- service ``ik/compute``: a point -> angles, or success=false with the violated constraint.

The parameters read on the hot paths are cached; the parameter callbacks validate a change and
update the cache.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from pantograph_common.loop_codec import CdrError, decode_joint_state, encode_joint_trajectory
from pantograph_common.monitor_codec import encode_point_stamped
from pantograph_common.node_support import (CONTROL_QOS, DEFAULT_QOS, JOINT_NAMES, LATCHED_QOS,
                                            MAX_JOINT_ANGLE, NAMESPACE, STREAM_QOS, node_main,
                                            publish_diagnostics, stamp_ns)
from pantograph_common.parameter_schema import Schema, declare as declare_schema, package_schema
from pantograph_common.path_codec import decode_path
from pantograph_msgs.msg import JointReference
from pantograph_msgs.srv import ComputeIK

from .ik_core import preview_rows, preview_times_ns, solve_xy
from .kinematics import forward_kinematics, linkage_points
from .streams import JointFeedForward, StampDecimator, TimedPath
from .trajectory_generator_node import declare_workspace_parameters

FRAME = "pantograph_base"
#: How close a reference must stay to the timed path at its stamp, once it was on it (within the
#: path's own tolerance), for the ik to go on sending the path's reference ``reference_lead``
#: ahead [m, each axis]: the generator samples its exact trajectory, which at a corner is off the
#: path's straight lines between poses by more than the feed-forward's 20 um.
LEAD_TOLERANCE = 5e-4

#: Parameters read on the hot paths, cached in the node (see ``IkNode._cache_parameters``).
CACHED_PARAMETERS = ("preview_horizon", "preview_period", "max_step_gap", "max_joint_speed",
                     "end_effector_rate", "reference_lead")


def ik_node_schema() -> Schema:
    """Return the ik's parameters: its own (``parameters/ik_node.yaml``) and the workspace's."""
    return package_schema(__package__, "ik_node").merged(package_schema(__package__, "workspace"))


class IkNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "ik", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        self._schema = ik_node_schema()
        # its own, then the workspace's
        declare_schema(self, package_schema(__package__, "ik_node"))
        self.workspace = declare_workspace_parameters(self)
        self.linkage = self.workspace.linkage
        self.joints_pub = self.create_publisher(JointReference, "reference/joints", STREAM_QOS)
        self.preview_pub = self.create_publisher(JointTrajectory, "reference/preview", STREAM_QOS)
        self.ee_pub = self.create_publisher(PointStamped, "end_effector", STREAM_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "linkage_markers", DEFAULT_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self.create_subscription(PointStamped, "reference/ee", self._on_reference, DEFAULT_QOS)
        # raw: joint_states is decoded by loop_codec, no Python message per tick
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS,
                                 raw=True)
        self.create_subscription(Path, "path", self._on_path, LATCHED_QOS, raw=True)
        self.create_service(ComputeIK, "ik/compute", self._on_compute)
        self.create_timer(1.0, self._publish_diagnostics)
        marker_rate = self.get_parameter("marker_rate").value
        if marker_rate > 0:
            self.create_timer(1.0 / marker_rate, self._publish_markers)
        self._feedforward = JointFeedForward()
        self._preview_due = StampDecimator()  # by the references' stamps [s]
        self._end_effector_due = StampDecimator()  # by the joint_states stamps [ns]
        self._path_t: np.ndarray | None = None
        self._path_xy: np.ndarray | None = None
        self._timed_path: TimedPath | None = None  # the same path, for the feed-forward
        self._leading = False  # the reference stream is on the timed path: reference_lead ahead
        # the last usable joint_states angles [rad]
        self._measured: tuple[float, float] | None = None
        self._reference = JointReference()
        self._cache_parameters()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(lambda _params: self._cache_parameters())
        self.counters = {"references": 0, "references_ahead": 0, "refused": 0,
                         "end_effector": 0, "previews": 0,
                         "dropped_joint_states": 0,
                         "refused_compute": 0}
        self.last_refusal = ""

    def reset(self) -> None:
        """Back to a fresh node's state (counters kept).

        No path, no feed-forward history, the decimators restarted, nothing measured; the main job
        calls it before each experiment, so that what one does does not depend on the paths before
        it.
        """
        self._feedforward = JointFeedForward()
        self._preview_due = StampDecimator()
        self._end_effector_due = StampDecimator()
        self._path_t = self._path_xy = None
        self._timed_path = None
        self._leading = False
        self._measured = None
        self._cache_parameters()

    # ------------------------------------------------------------ parameters
    def _cache_parameters(self) -> None:
        """Read the hot paths' parameters once (after every accepted change)."""
        get = self.get_parameter
        self._preview_horizon = int(get("preview_horizon").value)
        self._reference_lead = float(get("reference_lead").value)
        self._preview_period = float(get("preview_period").value)
        self._preview_steps = self._preview_period * np.arange(1, self._preview_horizon + 1)
        self._preview_due.configure(self._preview_period)
        self._feedforward.configure(get("max_step_gap").value, get("max_joint_speed").value)
        rate = float(get("end_effector_rate").value)
        self._ee_period_ns = round(1e9 / rate) if rate > 0.0 else 0
        self._end_effector_due.configure(self._ee_period_ns)

    def _check_parameters(self, params) -> SetParametersResult:
        """Validate a change of the cached parameters before rclpy applies it.

        Validate a change of the cached parameters before rclpy applies it (the descriptors' ranges
        and types are checked before this): the new values must configure the stream helpers
        (finite, > 0); on a refusal nothing changes.
        """
        problems = self._schema.check_all((p.name, p.value) for p in params
                                          if p.name in self._schema)
        if problems:
            return SetParametersResult(successful=False, reason="; ".join(problems))
        values = {name: self.get_parameter(name).value for name in CACHED_PARAMETERS}
        changed = False
        for param in params:
            if param.name in CACHED_PARAMETERS:
                values[param.name], changed = param.value, True
        if not changed:
            return SetParametersResult(successful=True)
        try:
            horizon, period = values["preview_horizon"], values["preview_period"]
            rate = values["end_effector_rate"]
            if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
                raise ValueError(f"preview_horizon must be an integer >= 1, got {horizon!r}")
            if (isinstance(rate, bool) or not isinstance(rate, (int, float))
                    or not math.isfinite(rate) or rate < 0):
                raise ValueError(f"end_effector_rate must be a finite rate >= 0 Hz, got {rate!r}")
            JointFeedForward(values["max_step_gap"], values["max_joint_speed"])
            StampDecimator(period)
            if isinstance(period, bool) or not period > 0:
                raise ValueError(f"preview_period must be > 0 s, got {period!r}")
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ IK with the workspace check
    def solve(self, x: float, y: float) -> tuple[np.ndarray | None, str, str]:
        """(angles, constraint, message): angles (2,) rad, None when refused."""
        q, constraint, message = solve_xy(self.workspace, self.linkage, x, y)
        return (None if q is None else np.array(q)), constraint, message

    def _on_reference(self, msg: PointStamped) -> None:
        x, y = msg.point.x, msg.point.y
        q, constraint, message = solve_xy(self.workspace, self.linkage, x, y)
        if q is None:
            self.counters["refused"] += 1
            self.last_refusal = message
            self.get_logger().error(f"reference ({x:.4f}, {y:.4f}) m refused [{constraint}]: "
                                    f"{message}",
                                    throttle_duration_sec=1.0)
            return
        t = stamp_ns(msg.header.stamp) * 1e-9
        qa, qb = q
        va, vb, aa, ab = self._feedforward.update(t, qa, qb)  # streams.JointFeedForward
        ref = self._reference
        ref.header.stamp = msg.header.stamp
        # on the generator's path: centred differences, and the reference reference_lead ahead
        ahead = None
        if self._timed_path is not None and self._feedforward.continuing:
            along = self._timed_path.feedforward(t, x, y)
            if along is not None:
                va, vb, aa, ab = along
            ahead = self._ahead(t, x, y, along is not None)
            if ahead is not None:
                (qa, qb, va, vb, aa, ab), ref.header.stamp = ahead
                self.counters["references_ahead"] += 1
        self._leading = ahead is not None
        ref.position = [qa, qb]
        ref.velocity = [va, vb]
        ref.acceleration = [aa, ab]
        self.joints_pub.publish(ref)
        self.counters["references"] += 1
        self._publish_preview(msg.header.stamp, t, q, x, y)

    def _ahead(self, t: float, x: float, y: float, on_path: bool):
        """Return the joint reference on the timed path ``reference_lead`` after ``t`` s, stamped.

        Once the reference (x, y) m stamped ``t`` is on the path (``on_path``: within the path's
        own tolerance), as long as it stays within LEAD_TOLERANCE of it. A path whose start came
        late (stamped ahead of the stream until the generator republishes it) is never on it: its
        reference would be the lateness ahead. None when the lead is 0, the reference is not (or no
        longer) on the path or the path's point then is refused: the reference at ``t`` goes out
        instead.
        """
        lead = self._reference_lead
        if not lead > 0.0 or not (on_path or (self._leading and self._timed_path.follows(
                t, x, y, LEAD_TOLERANCE))):
            return None
        ahead = t + lead
        sample = self._timed_path.sample(ahead)  # None: out of reach
        if sample is None or self.workspace.check_point(*self._timed_path.position(ahead)):
            return None
        ns = round(ahead * 1e9)
        return sample, Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _on_path(self, msg: bytes | Path) -> None:
        self._timed_path = None
        self._leading = False
        try:
            path = decode_path(msg)
        except CdrError as exc:
            self.get_logger().error(f"path dropped: {exc}")
            path = None
        if path is None or not len(path.stamps_ns):
            self._path_t = self._path_xy = None
            return
        self._path_t = path.stamps_ns * 1e-9
        self._path_xy = path.xy
        try:
            self._timed_path = TimedPath(self._path_t.tolist(), self._path_xy.tolist(),
                                         self.linkage)
        # fewer than 2 poses, or stamps not increasing: the stream's differences only
        except ValueError:
            self._timed_path = None

    def _publish_preview(self, stamp, t: float, q: tuple[float, float], x: float,
                         y: float) -> None:
        """Publish the coming joint references, once per preview_period, as CDR bytes.

        Publish the coming joint references, once per preview_period (the MPC's rate), as CDR bytes
        (loop_codec; this runs per reference): the path's, while the reference (x, y) m stamped
        ``t`` s is on it (:meth:`streams.TimedPath.follows`), else the reference ``q`` held. A path
        whose start came late is stamped ahead of the reference stream until the generator
        republishes it: previewing it then would show the MPC a reference up to the lateness
        ahead.

        Due (streams.StampDecimator) when ``preview_period`` has passed since the last preview,
        less half the spacing of the references: a stream at or below the MPC's rate (the
        generator's 200 Hz) gets a preview per reference even when its stamps jitter, a 1 kHz
        stream one every 5th reference for a 5 ms period.

        Nothing is computed while no one subscribes (the MPC controller and a recorder do): the 20
        IK solutions and the 20-point message cost a good part of a 1 kHz tick on every
        reference. The matched count is the middleware's (no graph query).
        """
        if not self.preview_pub.get_subscription_count() or not self._preview_due.due(t):
            return
        n, period = self._preview_horizon, self._preview_period
        rows = preview_rows(t, t + self._preview_steps, n, period, q, x, y, self._path_t,
                            self._path_xy, self._timed_path, self.linkage)
        # CDR bytes (loop_codec): the 20-point message through rclpy's objects cost ~0.2 ms a
        # preview
        self.preview_pub.publish(encode_joint_trajectory(stamp_ns(stamp), JOINT_NAMES,
                                                         preview_times_ns(n, period),
                                                         rows))
        self.counters["previews"] += 1

    # ------------------------------------------------------------ measured side
    def _on_joint_states(self, msg: bytes | JointState) -> None:
        """Handle a joint_states (CDR bytes from the raw subscription, or a message)."""
        try:
            stamp, position, _velocity, _effort = decode_joint_state(msg)
        except CdrError:
            position = ()
        if len(position) != 2:
            self.counters["dropped_joint_states"] += 1
            return
        ta, tb = position
        if not (abs(ta) <= MAX_JOINT_ANGLE and abs(tb) <= MAX_JOINT_ANGLE):  # also NaN/inf
            self.counters["dropped_joint_states"] += 1
            return
        try:  # every message (scalar FK, ~2 us): an unusable one is counted whatever the rate
            x, y = forward_kinematics(ta, tb, self.linkage)
        except ValueError:  # the linkage cannot close at these angles
            self.counters["dropped_joint_states"] += 1
            return
        self._measured = (ta, tb)
        if self._ee_period_ns and not self._end_effector_due.due(stamp):
            return  # not due at end_effector_rate (streams.StampDecimator)
        self.ee_pub.publish(encode_point_stamped(stamp, float(x), float(y), frame_id=FRAME))
        self.counters["end_effector"] += 1

    def _publish_markers(self) -> None:
        if self._measured is None or self.marker_pub.get_subscription_count() == 0:
            return  # nothing to draw, or nobody (RViz, a recorder) to draw it for
        points = linkage_points(self._measured[0], self._measured[1], self.linkage)
        marker = Marker()
        marker.header.frame_id = FRAME
        marker.header.stamp = self.get_clock().now().to_msg()
        marker.ns, marker.id = "linkage", 0
        marker.type, marker.action = Marker.LINE_LIST, Marker.ADD
        marker.scale.x = 0.004
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.1, 0.4, 0.9, 1.0
        marker.pose.orientation.w = 1.0
        a, b, c, dd, e = (np.asarray(p, float) for p in (points.A, points.B, points.C, points.D,
                                                         points.E))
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
        publish_diagnostics(self, self.diagnostics_pub, status)


main = node_main(IkNode)


if __name__ == "__main__":
    raise SystemExit(main())
