"""``trajectory_generator`` node.

Cartesian paths -> reference/ee at a fixed rate (report 5.5, 6.7).

Wiring of the pure core: :mod:`~pantograph_kinematics.path_spec` builds and validates a path,
:mod:`~pantograph_kinematics.path_following` streams it (start point, t0, hold, interruptions,
tracking error), :mod:`~pantograph_kinematics.job_execution` plans a CNC job and
:mod:`~pantograph_kinematics.job_run` runs its phases.

Paths: the ``trajectory_generator/start`` service (a PathSpec), the ``follow_path`` action (a
PathSpec; feedback: progress and the tracking error measured from ``end_effector``; result: RMS and
max error; cancel holds where the reference is), or a nav_msgs/Path on
``trajectory_generator/path_in`` (pose stamps give the timing; all-equal stamps: timed by the
limits). A refused path is answered with the reason and nothing is published; an accepted one is
published once on ``path`` (transient local, poses stamped with the time each is due), then
streamed on ``reference/ee`` every 1/rate s (the reference timer restarts at each path), then the
rest point for ``hold_time``, then nothing. ``trajectory_generator/stop`` holds where the
reference is. With ``use_sim_time`` a path requested before the first /clock is refused.
``joint_states`` are only watched, at the reference's rate (``measurement_timeout``).

CNC jobs (``execute_job``, pantograph_msgs/ExecuteJob): the goal is parsed, placed and planned in
a worker thread (the executor goes on), a refusal names the line and column and nothing moves;
each phase then runs as any other path, a stop spliced onto the moving reference. The job's tool
events go out on ``tool`` and ``tool/pen``, ``end_effector`` gives the contour-error samples and
``controller/state`` (subscribed from the first job on, decoded only during one) the saturation.
``execute_job/pause`` (std_srvs/SetBool) pauses (true) and resumes (false). Another path, another
job or a ``stop`` aborts the running job (tool off, pen up).
"""
from __future__ import annotations

import threading

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import CancelResponse, GoalResponse
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from pantograph_common.loop_codec import CdrError
from pantograph_common.model import PlantModel
from pantograph_common.monitor_codec import decode_point_stamped, encode_point_stamped
from pantograph_common.node_support import (CONTROL_QOS, DEFAULT_QOS, LATCHED_QOS, NAMESPACE,
                                            STREAM_QOS, WATCH_QOS, PolledSubscription, node_main,
                                            publish_diagnostics, stamp_ns)
from pantograph_common.parameter_schema import Schema, declare as declare_schema, package_schema
from pantograph_common.path_codec import decode_path, encode_path
from pantograph_common.stepped_action import SteppedActionServer
from pantograph_msgs.action import ExecuteJob, FollowPath
from pantograph_msgs.msg import PathSpec
from pantograph_msgs.srv import StartTrajectory

from .job_run import JobRun
from .kinematics import Linkage
from .trajectory_generator_jobs import CncJobs
from .path_following import ErrorStats, PathFollower
from .path_spec import PathRequest, build_trajectory
from .paths import PathLimits, Trajectory
from .workspace import Workspace, WorkspaceLimits

FRAME = "pantograph_base"


def declare_workspace_parameters(node: Node) -> Workspace:
    """Declare the bar length and safe-workspace limits as parameters; return the Workspace.

    Bar length and safe-workspace limits as parameters (report 3, DESIGN 6; the schema
    ``parameters/workspace.yaml``); the Workspace.
    """
    v = declare_schema(node, package_schema(__package__, "workspace"))
    limits = WorkspaceLimits(
        lambda_a_min=v["lambda_min"], lambda_a_max=v["lambda_max"], lambda_b_min=v["lambda_min"],
        lambda_b_max=v["lambda_max"], alpha_min=v["alpha_min"], theta_a_min=v["theta_a_min"],
        theta_a_max=v["theta_a_max"], theta_b_min=v["theta_b_min"], theta_b_max=v["theta_b_max"])
    return Workspace(Linkage(bar_length=v["bar_length"]), limits)


def trajectory_generator_node_schema() -> Schema:
    """Return the generator's parameters.

    Its own (``parameters/trajectory_generator_node.yaml``) and the workspace's.
    """
    return package_schema(__package__, "trajectory_generator_node").merged(
        package_schema(__package__, "workspace"))


def request_from_spec(spec: PathSpec) -> PathRequest:
    """Copy a PathSpec message into the pure PathRequest."""
    path = spec.path
    return PathRequest(
        shape=spec.shape, waypoints=[(p.x, p.y) for p in spec.waypoints],
        center=(spec.center.x, spec.center.y),
        size=spec.size, angular_rate=spec.angular_rate, revolutions=spec.revolutions,
        max_velocity=spec.max_velocity, max_acceleration=spec.max_acceleration,
        stop_at_corners=spec.stop_at_corners,
        path_times=[stamp_ns(p.header.stamp) * 1e-9 for p in path.poses],
        path_xy=[(p.pose.position.x, p.pose.position.y) for p in path.poses])


def path_bytes(trajectory: Trajectory, t0: float) -> bytes:
    """Return the ``path`` message of ``trajectory`` as CDR bytes.

    Return the ``path`` message of ``trajectory`` as CDR bytes, stamped t0 (s), each pose with the
    time it is due (t0 + t); built by :mod:`.path_codec` (rclpy's pose objects cost ~0.1 s a path).
    """
    t0_ns = round(t0 * 1e9)
    return encode_path(t0_ns, t0_ns + np.round(trajectory.t * 1e9).astype(np.int64), trajectory.xy,
                       FRAME)


class TrajectoryGeneratorNode(CncJobs, Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "trajectory_generator", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        self._schema = trajectory_generator_node_schema()
        own = package_schema(__package__, "trajectory_generator_node")
        # read where they are used (kept by _on_parameters_set)
        self._values = declare_schema(self, own)
        self.workspace = declare_workspace_parameters(self)
        self.follower = PathFollower(self.workspace)
        self._lock = threading.Lock()
        self.counters = {"accepted": 0, "refused": 0, "published": 0, "stopped": 0,
                         "clock_jumps": 0,
                         "measurement_losses": 0}
        self.last_refusal = ""
        self.reference_pub = self.create_publisher(PointStamped, "reference/ee", STREAM_QOS)
        self.path_pub = self.create_publisher(Path, "path", LATCHED_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # best effort, as the loop nodes take the per-tick streams: only the newest one counts, and
        # a reliable reader created while the ik's writer (history 1000) publishes got nothing
        # until that history had turned over once (node_support.CONTROL_QOS)
        self.create_subscription(PointStamped, "end_effector", self._on_end_effector, CONTROL_QOS,
                                 raw=True)  # monitor_codec
        # whether the measurements still come: taken at the reference's rate, never dispatched (a
        # callback per joint_states, at the loop's rate, cost more than the generator's own work)
        self._joint_states = PolledSubscription(self, JointState, "joint_states", WATCH_QOS)
        # raw: a user's path is read by path_codec (rclpy's pose objects cost ~60-90 ms a 1000-pose
        # path)
        self.create_subscription(Path, "trajectory_generator/path_in", self._on_path_in,
                                 DEFAULT_QOS, raw=True)
        self.create_service(StartTrajectory, "trajectory_generator/start", self._on_start)
        self.create_service(Trigger, "trajectory_generator/stop", self._on_stop)
        self._action = SteppedActionServer(self, FollowPath, "follow_path", self._execute,
                                           goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                           cancel_callback=lambda _goal: CancelResponse.ACCEPT)
        self._reference_timer = self.create_timer(1.0 / self._values["rate"],
                                                  self._publish_reference)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # CNC jobs (execute_job): the job's tool outputs, the one job running, the planner's model
        self._job: JobRun | None = None
        self._model = PlantModel()
        self.tool_pub = self.create_publisher(Bool, "tool", LATCHED_QOS)
        self.pen_pub = self.create_publisher(Bool, "tool/pen", LATCHED_QOS)
        self._tool_state = {"spindle": None, "pen": None}
        self._publish_tool("spindle", False)
        self._publish_tool("pen", False)
        # whether the command was saturated: subscribed (raw) once a job runs (_set_job)
        self._saturation_sub = None
        self.create_service(SetBool, "execute_job/pause", self._on_pause)
        self._job_action = SteppedActionServer(self, ExecuteJob, "execute_job", self._execute_job,
                                               goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                               cancel_callback=lambda _goal: CancelResponse.ACCEPT)

    # the follower's state, as the node's (tests, the main job)
    trajectory = property(lambda self: self.follower.trajectory)
    measured = property(lambda self: self.follower.measured)
    _errors = property(lambda self: self.follower.errors)  # (bench/bench_memory.py)

    # ------------------------------------------------------------ parameters
    def _check_parameters(self, params) -> SetParametersResult:
        """Refuse a change the schema refuses, with the reason (nothing changes)."""
        problems = self._schema.check_all((p.name, p.value) for p in params
                                          if p.name in self._schema)
        return SetParametersResult(successful=not problems, reason="; ".join(problems))

    def _on_parameters_set(self, params) -> None:
        """Apply an accepted change from the next path, job, tick or check."""
        self._values.update({p.name: p.value for p in params if p.name in self._values})

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _limits(self) -> PathLimits:
        return PathLimits(self._values["max_velocity"], self._values["max_acceleration"])

    def _no_clock(self) -> bool:
        return self.get_parameter("use_sim_time").value and self.get_clock().now().nanoseconds == 0

    # ------------------------------------------------------------ paths
    def _start_point(self) -> np.ndarray:
        with self._lock:
            return self.follower.start_point(self._now())

    def clear(self) -> None:
        """Forget the path and the last reference (idle; nothing is published)."""
        with self._lock:
            self.follower.clear()

    def start(self, request: PathRequest) -> tuple[bool, str, float]:
        """Validate and start a path; (accepted, message, duration). Refused: nothing changes."""
        try:
            if self._no_clock():
                raise ValueError(
                    "no /clock received yet (use_sim_time is true): start the path once time runs"
                )
            start = self._start_point()
            trajectory = build_trajectory(request, start, self.workspace, self._limits(),
                                          self._values["path_sample_period"])
        except (ValueError, MemoryError) as exc:
            reason = (str(exc) if isinstance(exc, ValueError)
                      else "path too long: out of memory while sampling it")
            self.counters["refused"] += 1
            self.last_refusal = reason
            self.get_logger().error(f"path refused: {reason}")
            return False, f"refused: {reason}", 0.0
        self._run(trajectory)
        return (True, f"following a {trajectory.kind} of {trajectory.duration:.3f} s from "
                f"({start[0]:.4f}, {start[1]:.4f}) m", trajectory.duration)

    def _run(self, trajectory: Trajectory, splice_t0: float | None = None) -> None:
        """Follow ``trajectory`` (validated) from now on, published once on ``path``.

        ``splice_t0`` (node time, s): its time 0 is that instant, exactly (no lead).
        """
        begin = self._now()
        if splice_t0 is None:  # the stream's instants from the request on (begin + k / rate)
            self._reference_timer.reset()
            t0 = self.follower.origin(begin, len(trajectory.t))
        else:
            t0 = splice_t0
        path = path_bytes(trajectory, t0)
        with self._lock:
            self.follower.begin(trajectory, t0, self._values["hold_time"],
                                splice=splice_t0 is not None)
        self.path_pub.publish(path)
        self.follower.learn_pose_cost(len(trajectory.t), self._now() - begin)
        self.counters["accepted"] += 1

    def stop(self) -> str:
        """Hold the reference where it is now: published for ``hold_time``, then nothing."""
        with self._lock:
            here = self.follower.stop(self._now(), self._values["hold_time"])
        if here is None:
            return "no path running"
        self.counters["stopped"] += 1
        return f"stopped; holding ({here[0]:.4f}, {here[1]:.4f}) m"

    def _on_start(self, request: StartTrajectory.Request, response: StartTrajectory.Response):
        response.success, response.message, response.duration = self.start(
            request_from_spec(request.spec)
        )
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = True, self.stop()
        return response

    def _on_path_in(self, msg: bytes | Path) -> None:
        try:
            path = decode_path(msg)
        except CdrError as exc:
            self.counters["refused"] += 1
            self.last_refusal = f"path_in unreadable: {exc}"
            self.get_logger().error(f"path refused: {self.last_refusal}")
            return
        self.start(PathRequest(shape=PathSpec.SHAPE_PATH,
                               path_times=(path.stamps_ns * 1e-9).tolist(),
                               path_xy=path.xy.tolist()))

    def _on_end_effector(self, raw: bytes) -> None:
        try:
            ns, x, y, _z = decode_point_stamped(raw)
        except CdrError as exc:
            self.get_logger().error(f"end_effector unreadable: {exc}", throttle_duration_sec=1.0)
            return
        with self._lock:
            held, t = self.follower.on_end_effector(x, y, ns * 1e-9,
                                                    self._now(),
                                                    self._values["hold_time"])
            job = self._job
            if t is not None and job is not None:
                job.add_sample(self.follower.trajectory, t, x, y)
        if held:
            self.get_logger().info(
                f"measurements back: holding ({held[0]:.4f}, {held[1]:.4f}) m, measured ({x:.4f}, "
                f"{y:.4f}) m"
            )

    def _publish_reference(self) -> None:
        if self._joint_states.take_all():
            self.follower.joint_states += 1
        if not self.follower.active:
            return
        now = self.get_clock().now()
        with self._lock:
            tick = self.follower.tick(now.nanoseconds * 1e-9, self._values["measurement_timeout"],
                                      self._values["hold_time"])
        if tick is None:
            return
        job = self._job
        if job is not None and tick.trajectory is job.trajectory:
            for event in job.due_events(tick.t):
                self._publish_tool(event.output, event.on)
        self.reference_pub.publish(encode_point_stamped(now.nanoseconds, *tick.xy, frame_id=FRAME))
        self.counters["published"] += 1
        if tick.lost:
            self.counters["measurement_losses"] += 1
            self.get_logger().warning(self.follower.interrupted[1])
        if tick.jumped:
            self.counters["clock_jumps"] += 1
            self.get_logger().warning(
                self.follower.interrupted[1] + f" ({tick.xy[0]:.4f}, {tick.xy[1]:.4f}) m"
            )
        # the path's stamps must agree with the reference stream (the MPC preview)
        if tick.late > 0.0:
            self.get_logger().warning(
                f"path started {tick.late * 1e3:.1f} ms after its planned time: republishing it"
            )
            self.path_pub.publish(path_bytes(tick.trajectory, self.follower.t0))

    def _execute(self, goal_handle):
        """Run one goal of ``follow_path``: a generator (stepped_action.SteppedActionServer)."""
        result = FollowPath.Result()
        accepted, message, duration = self.start(request_from_spec(goal_handle.request.spec))
        if not accepted:
            result.success, result.message = False, message
            goal_handle.abort()
            return result
        follower = self.follower
        mine = follower.trajectory
        feedback = FollowPath.Feedback()
        while True:
            yield 0.1
            with self._lock:
                replaced = follower.trajectory is not mine and not follower.finished.is_set()
                t = self._now() - follower.t0
                errors = follower.errors
            interrupted = follower.interrupted
            if interrupted is not None and interrupted[0] is mine:
                return self._path_result(goal_handle.abort, result, False, interrupted[1], errors,
                                         t)
            if goal_handle.is_cancel_requested:
                self.stop()
                return self._path_result(goal_handle.canceled, result, False,
                                         "cancelled: holding where the reference was", errors, t)
            if replaced:
                return self._path_result(goal_handle.abort, result, False,
                                         "aborted: another path replaced this one",
                                         errors, t)
            feedback.progress = mine.progress(t)
            feedback.tracking_error = errors.last
            feedback.reference.x, feedback.reference.y = mine.position_xy(t)
            goal_handle.publish_feedback(feedback)
            if follower.finished.is_set() and t > duration:
                return self._path_result(goal_handle.succeed, result, True,
                                         f"followed {mine.kind} in {t:.3f} s",
                                         errors, t)

    @staticmethod
    def _path_result(end_goal, result, success: bool, message: str, errors: ErrorStats, t: float):
        result.success, result.message = success, message
        result.rms_error, result.max_error, result.duration = errors.rms, errors.max, float(t)
        end_goal()
        return result

    def destroy_node(self) -> None:
        self._joint_states.destroy()
        super().destroy_node()

    def _publish_diagnostics(self) -> None:
        trajectory = self.follower.trajectory
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: trajectory generator",
            message=(
                "idle"
                if trajectory is None or self.follower.quiet
                else "following " + trajectory.kind
            ),
            values=[KeyValue(key=k, value=str(v)) for k, v in self.counters.items()]
            + [KeyValue(key="last_refusal", value=self.last_refusal)],
        )
        publish_diagnostics(self, self.diagnostics_pub, status)


main = node_main(TrajectoryGeneratorNode)


if __name__ == "__main__":
    raise SystemExit(main())
