"""``trajectory_generator`` node: Cartesian paths -> reference/ee at a fixed rate (report 5.5, 6.7).

A path comes from the ``trajectory_generator/start`` service (a PathSpec), the ``follow_path``
action (a PathSpec; feedback: progress and the tracking error measured from ``end_effector``;
result: RMS and max error; cancel brings the reference to rest where it is), or a nav_msgs/Path
published on ``trajectory_generator/path_in`` (pose stamps give the timing; all-equal stamps: timed
by the limits). Every path is validated against the safe workspace before it starts; a refused
path is answered with the violated constraint and nothing is published. An accepted one is
published once on ``path`` (transient local, poses stamped with the time each is due) and then
streamed on ``reference/ee`` every 1/rate s until its end (the generator's own ``rate``: 200 Hz
in pantograph.yaml, below the loop rate; the ik takes the feed-forward along ``path``).

The generator publishes only while it has something to say: after a path's end, a ``stop``, a
cancelled ``follow_path`` goal or a clock jump, it publishes the point where the reference came to
rest for ``hold_time`` (0.05 s: the ik's feed-forward comes to rest with it) and then nothing. The
controller holds the last reference it received (it needs no stream), so a point published by hand
on ``reference/ee`` (``ros2 topic pub --once``) is followed as on a fresh stack until the next path
starts, and the next path starts at the measured end effector.
Each sample is the exact time law at that instant in Python floats (``Trajectory.position_xy``).
The tracking error of ``follow_path`` is taken on each ``end_effector`` message, against the
path at that message's stamp, so it does not depend on the rates of either stream (the node's
clock instead when the stamp is more than ``STAMP_WINDOW`` away from it: another time base).
Paths start where the reference is (or,
before any, at the measured end effector), so the reference never jumps; before the first
``end_effector`` message (the ik node not yet discovered) a path is refused.

Timing: the path's clock t0 is set after the (slow, for long paths) building of the ``path``
message, a little ahead of the time it is published (the reference holds the start point until
t0), so the poses' stamps and the reference stream agree and the first reference is the start
point. The reference timer restarts at each accepted path: the stream's instants are the request's
time plus whole periods, wherever the timer stood before. If the first reference is due after t0 anyway (a loaded machine, a lagging /clock), t0 moves
to it and the path is published again with the new stamps. With ``use_sim_time`` a path requested before the first /clock is refused. A path longer
than ``path_spec.MAX_SAMPLES`` samples is refused before it is sampled.

If ROS time jumps back while a path runs (a restarted simulator: a new plant, its time from 0),
the path's timeline is gone: the path stops and the reference holds where it was (counted as
``clock_jumps``; a ``follow_path`` goal is aborted), instead of jumping to the path's start.

If no ``joint_states`` arrives for ``measurement_timeout`` seconds of node time while a path runs
(the driver, or the network between it and this node, is down: the driver has long applied 0 V
by its watchdog), the path stops and the reference holds where the end effector was last
measured (counted as ``measurement_losses``; a ``follow_path`` goal is aborted with the reason).
The plant went on for the driver's watchdog time after that measurement (the last command held),
so when the measurements come back (the first ``end_effector`` after the loss) the reference is
set to where the end effector is then: nothing moves until the next path. With ``use_sim_time`` node time stops with the simulator's /clock, so a dead simulator
is a clock jump at its restart instead.

CNC jobs (``execute_job``, pantograph_msgs/ExecuteJob; issue 17 item 3) are wired here to the pure
core :mod:`~pantograph_kinematics.job_execution`: the goal is checked, parsed, placed and planned
in a worker thread (the executor goes on), a refusal names the line and column and nothing
moves; then each phase of the job (the approach, the plan between program stops, a stop along
the path, a resume) runs as any other path (``path``, ``reference/ee``), a stop spliced onto the
moving reference at the instant it is computed (no lead, no hold). The reference timer hands the
phase time to the job (its tool events go out on ``tool`` and ``tool/pen``), ``end_effector``
gives the contour-error samples and ``controller/state`` (decoded only during a job) the
saturation. Feedback and the checks for cancel, pause, replacement and the phase's end run every
``job.feedback_period`` of node time. ``execute_job/pause`` (std_srvs/SetBool) pauses (true) and
resumes (false). Another path, another job or a ``stop`` aborts the running job (tool off, pen up).
"""
from __future__ import annotations

import math
import threading

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from builtin_interfaces.msg import Time as TimeMsg
from sensor_msgs.msg import JointState
from rclpy.serialization import deserialize_message
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from pantograph_common.model import PlantModel

from pantograph_msgs.action import ExecuteJob, FollowPath
from pantograph_msgs.msg import ControllerState, PathSpec
from pantograph_msgs.srv import StartTrajectory

from .job import JobError
from .job_execution import JobExecution, Phase, approach_plan, make_goal, prepare_job
from .kinematics import Linkage
from .node_support import CONTROL_QOS, DEFAULT_QOS, LATCHED_QOS, NAMESPACE, STREAM_QOS, run_node, stamp_ns
from .parameter_schema import Schema, declare as declare_schema, package_schema
from .path_spec import PathRequest, build_trajectory
from .paths import PathLimits, Trajectory, hold
from .workspace import Workspace, WorkspaceLimits

#: Fixed part of the lead of a path's t0 over its publishing [s] (TrajectoryGeneratorNode.start).
PUBLISH_LEAD = 0.005
#: Initial estimate of the time to stamp and publish one pose of ``path`` [s] (measured here: 6-8 us).
POSE_COST = 12e-6
#: end_effector stamps further than this from the node's clock [s] are another time base (say a
#: lockstep simulator while this node is not on use_sim_time): its error is taken at "now" instead.
STAMP_WINDOW = 1.0
WORKSPACE_PARAMETERS = ("lambda_min", "lambda_max", "alpha_min", "theta_a_min", "theta_a_max", "theta_b_min", "theta_b_max")


def declare_workspace_parameters(node: Node) -> Workspace:
    """Bar length and safe-workspace limits as parameters (report 3, DESIGN 6; the schema
    ``parameters/workspace.yaml``); the Workspace."""
    v = declare_schema(node, package_schema(__package__, "workspace"))
    limits = WorkspaceLimits(
        lambda_a_min=v["lambda_min"], lambda_a_max=v["lambda_max"], lambda_b_min=v["lambda_min"],
        lambda_b_max=v["lambda_max"], alpha_min=v["alpha_min"], theta_a_min=v["theta_a_min"],
        theta_a_max=v["theta_a_max"], theta_b_min=v["theta_b_min"], theta_b_max=v["theta_b_max"])
    return Workspace(Linkage(bar_length=v["bar_length"]), limits)


def request_from_spec(spec: PathSpec) -> PathRequest:
    """Copy a PathSpec message into the pure PathRequest."""
    path = spec.path
    return PathRequest(
        shape=spec.shape,
        waypoints=[(p.x, p.y) for p in spec.waypoints],
        center=(spec.center.x, spec.center.y),
        size=spec.size,
        angular_rate=spec.angular_rate,
        revolutions=spec.revolutions,
        max_velocity=spec.max_velocity,
        max_acceleration=spec.max_acceleration,
        stop_at_corners=spec.stop_at_corners,
        path_times=[stamp_ns(p.header.stamp) * 1e-9 for p in path.poses],
        path_xy=[(p.pose.position.x, p.pose.position.y) for p in path.poses],
    )


def trajectory_generator_node_schema() -> Schema:
    """The generator's parameters: its own (``parameters/trajectory_generator_node.yaml``) and the
    workspace's."""
    return package_schema(__package__, "trajectory_generator_node").merged(package_schema(__package__, "workspace"))


class ErrorStats:
    """Running RMS, maximum and last tracking error [m] (constant memory at any rate)."""

    def __init__(self) -> None:
        self.count = 0
        self.sum_squares = 0.0
        self.max = math.nan
        self.last = math.nan

    def add(self, error: float) -> None:
        self.count += 1
        self.sum_squares += error * error
        self.max = error if self.count == 1 else max(self.max, error)
        self.last = error

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_squares / self.count) if self.count else math.nan


class TrajectoryGeneratorNode(Node):
    """See the module docstring."""

    def __init__(self, node_name: str = "trajectory_generator", **kwargs) -> None:
        super().__init__(node_name, namespace=NAMESPACE, **kwargs)
        self._schema = trajectory_generator_node_schema()
        declare_schema(self, package_schema(__package__, "trajectory_generator_node"))  # then the workspace's
        self.workspace = declare_workspace_parameters(self)
        self.reference_pub = self.create_publisher(PointStamped, "reference/ee", STREAM_QOS)
        self.path_pub = self.create_publisher(Path, "path", LATCHED_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        # best effort, as the loop nodes take the per-tick streams: only the newest one counts, and a
        # reliable reader created while the ik's writer (history 1000) publishes got nothing until
        # that history had turned over once (node_support.CONTROL_QOS)
        self.create_subscription(PointStamped, "end_effector", self._on_end_effector, CONTROL_QOS)
        # raw, and only counted: whether the measurements still come (not decoded)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROL_QOS, raw=True)
        self.create_subscription(Path, "trajectory_generator/path_in", self._on_path_in, DEFAULT_QOS)
        self.create_service(StartTrajectory, "trajectory_generator/start", self._on_start)
        self.create_service(Trigger, "trajectory_generator/stop", self._on_stop)
        self._action = ActionServer(self, FollowPath, "follow_path", execute_callback=self._execute,
                                    goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _goal: CancelResponse.ACCEPT)
        self._reference_timer = self.create_timer(1.0 / self.get_parameter("rate").value, self._publish_reference)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.trajectory: Trajectory | None = None
        self.t0 = 0.0
        self.measured: np.ndarray | None = None
        self.last_reference: tuple[float, float] | None = None  # (x, y) m of the last reference/ee
        self._errors = ErrorStats()
        self._pose_cost = POSE_COST
        self._path: Path | None = None  # the path just published, until its first reference
        self._first_reference = False
        self._reference_msg = PointStamped()
        self._reference_msg.header.frame_id = "pantograph_base"
        self._finished = threading.Event()
        self._lock = threading.Lock()
        self.counters = {"accepted": 0, "refused": 0, "published": 0, "stopped": 0, "clock_jumps": 0,
                         "measurement_losses": 0}
        self._joint_states = 0  # joint_states received
        self._joint_states_seen = -1  # the count at the last reference
        self._measured_at = -math.inf  # node time the count last changed [s]
        self._rehold = False  # measurements lost: hold where the end effector is when they are back
        self._last_published = -math.inf  # ROS time of the last reference [s]
        self._quiet_from = math.inf  # ROS time from which nothing is published [s] (end or stop + hold_time)
        self._quiet = True  # idle: nothing is published until the next path
        self._interrupted: tuple | None = None  # (the trajectory a clock jump stopped, why)
        self.last_refusal = ""
        self._splice = False  # the running path continues a moving reference (no late start)
        # CNC jobs (execute_job): the job's tool outputs, the one job running, the planner's model
        self._job: _JobRun | None = None
        self._model = PlantModel()
        self.tool_pub = self.create_publisher(Bool, "tool", LATCHED_QOS)
        self.pen_pub = self.create_publisher(Bool, "tool/pen", LATCHED_QOS)
        self._tool_state = {"spindle": None, "pen": None}
        self._publish_tool("spindle", False)
        self._publish_tool("pen", False)
        # raw, decoded only while a job runs: whether the command was saturated
        self.create_subscription(ControllerState, "controller/state", self._on_controller_state, CONTROL_QOS, raw=True)
        self.create_service(SetBool, "execute_job/pause", self._on_pause)
        self._job_action = ActionServer(self, ExecuteJob, "execute_job", execute_callback=self._execute_job,
                                        goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                        cancel_callback=lambda _goal: CancelResponse.ACCEPT)

    def _check_parameters(self, params) -> SetParametersResult:
        """Refuse a change the schema refuses, with the reason (nothing changes); the values are
        read where they are used, so an accepted one applies from the next path, job or check."""
        problems = self._schema.check_all((p.name, p.value) for p in params if p.name in self._schema)
        return SetParametersResult(successful=not problems, reason="; ".join(problems))

    # ------------------------------------------------------------ building paths
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _hold_time(self) -> float:
        return float(self.get_parameter("hold_time").value)

    def _limits(self) -> PathLimits:
        return PathLimits(self.get_parameter("max_velocity").value, self.get_parameter("max_acceleration").value)

    def _start_point(self) -> np.ndarray:
        """Where a new path starts: the running path's reference now; when idle, the measured end
        effector (else the last reference, else the default centre)."""
        if self.trajectory is not None and not self._finished.is_set():
            return self.trajectory.position(self._now() - self.t0)
        for point in (self.measured, self.last_reference):
            if point is not None:
                return np.array(point, dtype=float)
        # starting anywhere else (say the workspace's centre) would be a jump of the reference
        raise ValueError("no end_effector received yet, so where the path would start is unknown "
                         "(is the ik node running and discovered?); try again in a moment")

    def clear(self) -> None:
        """Forget the path and the last reference (idle; nothing is published)."""
        with self._lock:
            self.trajectory = None
            self.last_reference = None
            self._finished.set()
            self._quiet = True

    def start(self, request: PathRequest) -> tuple[bool, str, float]:
        """Validate and start a path; (accepted, message, duration). Refused: nothing changes."""
        try:
            if self.get_parameter("use_sim_time").value and self.get_clock().now().nanoseconds == 0:
                raise ValueError("no /clock received yet (use_sim_time is true): start the path once time runs")
            start = self._start_point()
            trajectory = build_trajectory(request, start, self.workspace, self._limits(),
                                          self.get_parameter("path_sample_period").value)
            path = self._path_message(trajectory)
        except (ValueError, MemoryError) as exc:
            reason = str(exc) if isinstance(exc, ValueError) else "path too long: out of memory while sampling it"
            self.counters["refused"] += 1
            self.last_refusal = reason
            self.get_logger().error(f"path refused: {reason}")
            return False, f"refused: {reason}", 0.0
        self._run(trajectory, path)
        return (True, f"following a {trajectory.kind} of {trajectory.duration:.3f} s from "
                f"({start[0]:.4f}, {start[1]:.4f}) m", trajectory.duration)

    def _run(self, trajectory: Trajectory, path: Path, splice_t0: float | None = None) -> None:
        """Follow ``trajectory`` (validated) from now on, published once on ``path``.
        ``splice_t0`` (node time, s): its time 0 is that instant, exactly (it continues a moving
        reference: no lead, no late start); else t0 leads the publishing (module docstring)."""
        # t0 ahead by the time stamping and publishing the poses takes (rclpy converts each pose:
        # ~7 us here), learnt from the previous paths with a margin
        n = len(path.poses)
        begin = self._now()
        # the stream's instants from the request on (begin + k / rate), so the times at which the
        # path is sampled do not depend on the timer's phase when the request came
        if splice_t0 is None:
            self._reference_timer.reset()
            t0 = begin + PUBLISH_LEAD + self._pose_cost * n
        else:
            t0 = splice_t0
        self._stamp_path(path, trajectory, t0)
        with self._lock:
            self._splice = splice_t0 is not None
            self._rehold = False
            self.trajectory = trajectory
            self.t0 = t0
            self._path = path
            self._first_reference = True
            self._errors = ErrorStats()
            self._finished.clear()
            self._quiet = False
            self._quiet_from = t0 + trajectory.duration + self._hold_time()
        self.path_pub.publish(path)
        end = self._now()
        if n > 100 and end > begin:
            self._pose_cost = max(POSE_COST, 1.5 * (end - begin) / n)
        self.counters["accepted"] += 1

    @staticmethod
    def _path_message(trajectory: Trajectory) -> Path:
        """The ``path`` message of ``trajectory``, poses not yet stamped (building the pose objects
        is what takes time: ~14 us each)."""
        msg = Path()
        msg.header.frame_id = "pantograph_base"
        for x, y in trajectory.xy.tolist():
            pose = PoseStamped()
            pose.header.frame_id = msg.header.frame_id
            pose.pose.position.x, pose.pose.position.y = x, y
            pose.pose.orientation.w = 1.0
            msg.poses.append(pose)
        return msg

    @staticmethod
    def _stamp_path(msg: Path, trajectory: Trajectory, t0: float) -> None:
        """Stamp the path with t0 and each pose with the time it is due (t0 + t)."""
        t0_ns = round(t0 * 1e9)
        msg.header.stamp = TimeMsg(sec=t0_ns // 1_000_000_000, nanosec=t0_ns % 1_000_000_000)
        for pose, ns in zip(msg.poses, (t0_ns + np.round(trajectory.t * 1e9).astype(np.int64)).tolist()):
            stamp = pose.header.stamp
            stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000

    def stop(self) -> str:
        """Hold the reference where it is now (the end effector comes to rest there): published for
        ``hold_time``, then nothing (the controller holds it)."""
        with self._lock:
            if self.trajectory is None:
                return "no path running"
            now = self._now()
            here = self.trajectory.position(now - self.t0)
            self._hold(here, now)
        self.counters["stopped"] += 1
        return f"stopped; holding ({here[0]:.4f}, {here[1]:.4f}) m"

    def _hold(self, point, now: float) -> Trajectory:
        """Replace the path by a hold at ``point`` (m) from ``now`` (s) on, published for
        ``hold_time``; with the lock held."""
        self.trajectory = hold(np.asarray(point, float), workspace=self.workspace)
        self.t0 = now
        self._quiet = False
        self._quiet_from = now + self._hold_time()
        self._first_reference = False
        self._path = None
        self._finished.set()
        return self.trajectory

    # ------------------------------------------------------------ interfaces
    def _on_start(self, request: StartTrajectory.Request, response: StartTrajectory.Response):
        response.success, response.message, response.duration = self.start(request_from_spec(request.spec))
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = True, self.stop()
        return response

    def _on_path_in(self, msg: Path) -> None:
        spec = PathSpec(shape=PathSpec.SHAPE_PATH, path=msg)
        self.start(request_from_spec(spec))

    def _on_end_effector(self, msg: PointStamped) -> None:
        x, y = msg.point.x, msg.point.y
        self.measured = np.array([x, y])
        if self._rehold:
            with self._lock:
                self._rehold = False
                self._hold(self.measured, self._now())
            self.get_logger().info(f"measurements back: holding where the end effector is ({x:.4f}, {y:.4f}) m")
            return
        with self._lock:
            trajectory = self.trajectory
            if trajectory is None or self._first_reference:  # idle, or t0 not final before the first reference
                return
            now = self._now()
            at = stamp_ns(msg.header.stamp) * 1e-9
            t = (at if abs(at - now) <= STAMP_WINDOW else now) - self.t0
            if t >= 0.0:
                rx, ry = trajectory.position_xy(t)
                self._errors.add(math.hypot(rx - x, ry - y))
            job = self._job
            # not after a run's end (at a planned rest: the in-position wait before the tool goes
            # down, whose plan time is already the next drawn motion's)
            if (job is not None and trajectory is job.trajectory and job.phase.is_job
                    and not (t > trajectory.duration and job.phase.kind != "stop")):
                job.samples.append((x, y, job.phase.tau(t)))

    def _on_joint_states(self, _msg: bytes) -> None:
        self._joint_states += 1

    def _measurement_lost(self, now_s: float) -> float:
        """Seconds without joint_states if more than ``measurement_timeout`` (while a path runs,
        the lock held), else 0."""
        if self._joint_states != self._joint_states_seen:
            self._joint_states_seen = self._joint_states
            self._measured_at = now_s
            return 0.0
        timeout = self.get_parameter("measurement_timeout").value
        quiet = now_s - max(self._measured_at, self.t0)  # a path's start gives it the timeout again
        return quiet if 0.0 < timeout < quiet and not self._finished.is_set() else 0.0

    def _publish_reference(self) -> None:
        late = 0.0
        jumped = 0.0
        lost = 0.0
        with self._lock:
            trajectory = self.trajectory
            if trajectory is None or self._quiet:
                return
            now = self.get_clock().now()
            now_s = now.nanoseconds * 1e-9
            lost = self._measurement_lost(now_s)
            if lost and self.last_reference is not None:
                point = self.measured if self.measured is not None else self.last_reference
                self._interrupted = (trajectory, f"aborted: no joint_states for {lost:.2f} s (the driver or the "
                                                 "network to it is down); holding where the end effector was "
                                                 f"last measured ({point[0]:.4f}, {point[1]:.4f}) m")
                trajectory = self._hold(point, now_s)
                self._rehold = True
            elif now_s < self._last_published - 1e-3 and self.last_reference is not None:
                # ROS time went back (a restarted simulator): sampling the path at now - t0 would
                # put the reference at the path's start, a jump; hold the last reference instead
                jumped = self._last_published - now_s
                self._interrupted = (trajectory, f"aborted: ROS time jumped back by {jumped:.3f} s "
                                                 "(a restarted simulator?); holding the last reference")
                trajectory = self._hold(self.last_reference, now_s)
            elif now_s > self._quiet_from and not self._first_reference:
                # the path ended (or was stopped) hold_time ago: the reference is at rest and the
                # controller holds it; from now on nothing is published (a hand-published reference
                # is not overwritten) until the next path
                self._quiet = True
                self._finished.set()
                return
            self._last_published = now_s
            t = now_s - self.t0
            path = None
            if self._first_reference:
                self._first_reference = False
                path, self._path = self._path, None  # kept only until now: ~1 kB per pose
                if t > 0.0 and not self._splice:  # the lead was too short (or this node's /clock lagged): start now
                    late, t = t, 0.0
                    self.t0 += late
                    self._quiet_from += late
            xy = trajectory.position_xy(t)
            if t > trajectory.duration:
                self._finished.set()
        self.last_reference = xy
        job = self._job
        if job is not None and trajectory is job.trajectory:
            self._job_tick(job, t)
        msg = self._reference_msg
        msg.header.stamp = now.to_msg()
        msg.point.x, msg.point.y = xy
        self.reference_pub.publish(msg)
        self.counters["published"] += 1
        if lost:
            self.counters["measurement_losses"] += 1
            self.get_logger().warning(self._interrupted[1])
        if jumped:
            self.counters["clock_jumps"] += 1
            self.get_logger().warning(self._interrupted[1] + f" ({xy[0]:.4f}, {xy[1]:.4f}) m")
        if late > 0.0:  # the path's stamps must agree with the reference stream (the MPC preview)
            self.get_logger().warning(f"path started {late * 1e3:.1f} ms after its planned time: republishing it")
            self._stamp_path(path, trajectory, self.t0)
            self.path_pub.publish(path)

    async def _execute(self, goal_handle):
        result = FollowPath.Result()
        accepted, message, duration = self.start(request_from_spec(goal_handle.request.spec))
        if not accepted:
            result.success, result.message = False, message
            goal_handle.abort()
            return result
        my_trajectory = self.trajectory
        feedback = FollowPath.Feedback()
        period = 0.1
        while True:
            await self._sleep(period)
            with self._lock:
                replaced = self.trajectory is not my_trajectory and not self._finished.is_set()
                t = self._now() - self.t0
                errors = self._errors
            interrupted = self._interrupted
            if interrupted is not None and interrupted[0] is my_trajectory:
                result.success, result.message = False, interrupted[1]
                self._fill_errors(result, errors, t)
                goal_handle.abort()
                return result
            if goal_handle.is_cancel_requested:
                self.stop()
                result.success, result.message = False, "cancelled: holding where the reference was"
                self._fill_errors(result, errors, t)
                goal_handle.canceled()
                return result
            if replaced:
                result.success, result.message = False, "aborted: another path replaced this one"
                self._fill_errors(result, errors, t)
                goal_handle.abort()
                return result
            feedback.progress = my_trajectory.progress(t)
            feedback.tracking_error = errors.last
            feedback.reference.x, feedback.reference.y = my_trajectory.position_xy(t)
            goal_handle.publish_feedback(feedback)
            if self._finished.is_set() and t > duration:
                result.success, result.message = True, f"followed {my_trajectory.kind} in {t:.3f} s"
                self._fill_errors(result, errors, t)
                goal_handle.succeed()
                return result

    @staticmethod
    def _fill_errors(result, errors: "ErrorStats", t: float) -> None:
        result.rms_error = errors.rms
        result.max_error = errors.max
        result.duration = float(t)

    # ------------------------------------------------------------ CNC jobs (execute_job)
    def _publish_tool(self, output: str, on: bool) -> None:
        """Publish a tool output (``spindle``: M3 on / M5 off on ``tool``; ``pen``: down / up on
        ``tool/pen``) when it changes."""
        if self._tool_state.get(output) is on:
            return
        self._tool_state[output] = on
        (self.tool_pub if output == "spindle" else self.pen_pub).publish(Bool(data=bool(on)))

    def _job_tick(self, job: _JobRun, t: float) -> None:
        """On each reference of a job's phase at phase time ``t`` (s): its tool events now due."""
        phase = job.phase
        if phase is not None and phase.is_job:
            for event in job.execution.due_events(phase.tau(t)):
                self._publish_tool(event.output, event.on)

    def _on_controller_state(self, raw: bytes) -> None:
        job = self._job
        if job is None or job.phase is None or not job.phase.is_job or job.state == "paused":
            return
        msg = deserialize_message(raw, ControllerState)
        job.saturation.append((stamp_ns(msg.header.stamp) * 1e-9, bool(msg.saturated[0] or msg.saturated[1])))

    def _start_phase(self, job: _JobRun, phase: Phase, splice_t0: float | None = None) -> None:
        """Run ``phase`` (a splice continues the moving reference at ``splice_t0``)."""
        self._run(phase.trajectory, self._path_message(phase.trajectory), splice_t0)
        with self._lock:
            job.phase, job.trajectory, job.t0 = phase, phase.trajectory, self.t0
        if phase.is_job and job.job_start is None:
            job.job_start = self.t0
        if job.paused_at is not None:
            job.paused_total += self.t0 - job.paused_at
            job.paused_at = None

    def _stop_job_phase(self, job: _JobRun, state: str) -> str:
        """Decelerate the running phase along its path (re-planned from where it is now)."""
        with self._lock:
            now = self._now()
            phase, t = job.phase, now - job.t0
        stop = job.execution.stop(phase, t)
        job.state = state
        self._start_phase(job, stop, splice_t0=now)
        return f"stopping along the path within {stop.trajectory.duration:.3f} s"

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        job = self._job
        response.success = False
        if job is None:
            response.message = "no job running"
        elif request.data:
            if job.state in ("running",) and job.phase is not None and job.phase.is_job:
                response.success, response.message = True, "pausing: " + self._stop_job_phase(job, "pausing")
            else:
                response.message = f"cannot pause while {job.state}"
        elif job.state == "paused":
            phase = job.execution.resume(job.stop_tau)
            job.state = "running"
            self._start_phase(job, phase)
            response.success, response.message = True, f"resumed at {job.execution.progress(job.stop_tau):.1%}"
        else:
            response.message = f"not paused ({job.state})"
        return response

    def _settled(self, start, waited: float) -> bool:
        """Whether the end effector is within ``job.approach_tolerance`` of ``start`` (m: in
        position, as a CNC waits after a rapid before the tool goes down), or
        ``job.approach_timeout`` has passed."""
        here = self.measured
        near = (here is not None and math.hypot(here[0] - start[0], here[1] - start[1])
                <= self.get_parameter("job.approach_tolerance").value)
        return near or waited >= self.get_parameter("job.approach_timeout").value

    def _drain_samples(self, job: _JobRun) -> None:
        samples, job.samples = job.samples, []
        if samples:
            arr = np.array(samples)
            job.execution.add_samples(arr[:, :2], arr[:, 2])
        saturation, job.saturation = job.saturation, []
        for stamp, saturated in saturation:
            job.execution.add_saturation(stamp, saturated)

    def _job_result(self, job: _JobRun, result, success: bool, message: str, end: float):
        self._drain_samples(job)
        ex = job.execution
        cycle = (end - job.job_start - job.paused_total) if job.job_start is not None else 0.0
        fig = ex.figures(cycle)
        result.success, result.message = success, message
        result.cycle_time = fig.cycle_time
        result.lower_bound = ex.plan.lower_bound
        result.planned_cycle_time = ex.plan.cycle_time
        result.contour_error_rms, result.contour_error_p95 = fig.contour_error_rms, fig.contour_error_p95
        result.contour_error_max, result.samples = fig.contour_error_max, fig.samples
        result.saturation_time, result.corner_deviation = fig.saturation_time, fig.corner_deviation
        result.planned_corner_deviation = ex.plan.corner_deviation
        placed = ex.prepared
        result.scale, result.rotation = placed.scale, placed.rotation
        result.offset.x, result.offset.y = placed.translation
        if not success:  # the tool off and up when the job does not end as programmed
            self._publish_tool("spindle", False)
            self._publish_tool("pen", False)
        if self._job is job:
            self._job = None
        return result

    async def _in_worker(self, function):
        """Run ``function`` in a thread (planning takes ~1 s per 1000 motions) while the executor
        goes on; its result, or its exception raised here."""
        out: dict = {}

        def work() -> None:
            try:
                out["value"] = function()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                out["error"] = exc

        worker = threading.Thread(target=work, name="execute_job planner", daemon=True)
        worker.start()
        while worker.is_alive():
            await self._sleep(self.get_parameter("job.feedback_period").value)
        if "error" in out:
            raise out["error"]
        return out["value"]

    async def _execute_job(self, goal_handle):
        result = ExecuteJob.Result()
        req = goal_handle.request
        sample_period = self.get_parameter("path_sample_period").value
        try:
            goal = make_goal(req.text, req.file, req.format, req.placement, req.scale, req.rotation,
                             (req.offset.x, req.offset.y), req.margin, req.feed_override, req.path_tolerance)
            prepared = await self._in_worker(lambda: prepare_job(goal, self.workspace, self._model, sample_period))
            if self.get_parameter("use_sim_time").value and self.get_clock().now().nanoseconds == 0:
                raise JobError(None, "no /clock received yet (use_sim_time is true): send the job once time runs")
            try:
                start = self._start_point()
            except ValueError as exc:
                raise JobError(None, str(exc)) from exc
            approach = approach_plan(start, prepared.job.start, self.workspace, self._model, sample_period)
        except (JobError, ValueError, MemoryError) as exc:
            source = getattr(exc, "source", None)
            reason = str(exc) if not isinstance(exc, MemoryError) else "job too large: out of memory"
            result.success, result.message = False, f"refused: {reason}"
            if source is not None:
                result.error_line, result.error_column = source.line or 0, source.column or 0
                result.error_element = source.element or ""
            self.counters["refused"] += 1
            self.last_refusal = reason
            self.get_logger().error(f"job refused: {reason}")
            goal_handle.abort()
            return result
        job = _JobRun(JobExecution(prepared, approach, self._model, sample_period))
        self._job = job  # a job running before sees its path replaced and aborts
        first = job.execution.first_phase()
        job.state = "approach" if not first.is_job else "running"
        self._start_phase(job, first)
        plan = job.execution.plan
        self.get_logger().info(f"job {prepared.job.name}: {len(prepared.job.motions)} motions, planned "
                               f"{plan.cycle_time:.3f} s (lower bound {plan.lower_bound:.3f} s)")
        feedback = ExecuteJob.Feedback()
        while True:
            await self._sleep(self.get_parameter("job.feedback_period").value)
            with self._lock:
                now = self._now()
                replaced = self._job is not job or self.trajectory is not job.trajectory
                t = now - job.t0
            interrupted = self._interrupted
            if interrupted is not None and interrupted[0] is job.trajectory:
                goal_handle.abort()
                return self._job_result(job, result, False, interrupted[1], now)
            if replaced:
                goal_handle.abort()
                return self._job_result(job, result, False, "aborted: another path, another job or "
                                        "trajectory_generator/stop took over", now)
            if goal_handle.is_cancel_requested and not job.cancelling:
                job.cancelling = True
                if job.state == "paused":
                    goal_handle.canceled()
                    return self._job_result(job, result, False, "cancelled while paused (at rest on the path)", now)
                self._stop_job_phase(job, "stopping")
                continue
            phase = job.phase
            self._drain_samples(job)
            tau = phase.tau(t)
            ended = t >= phase.trajectory.duration and job.state not in ("paused", "settling")
            if job.state == "settling" and self._settled(job.execution.rest_point(job.stop_tau), now - job.settle_since):
                job.state = "running"
                self._start_phase(job, job.execution.resume(job.stop_tau))
                continue
            if ended:
                end = job.t0 + phase.trajectory.duration
                if job.cancelling:
                    goal_handle.canceled()
                    return self._job_result(job, result, False, "cancelled: decelerated along the path and stopped "
                                            f"on it at {job.execution.progress(tau):.1%}", end)
                if phase.kind == "stop":  # a pause came to rest
                    job.stop_tau, job.state, job.paused_at = tau, "paused", end
                    if tau >= plan.cycle_time:
                        job.state = "running"
                elif phase.is_job or self._settled(job.execution.job.start, now - end):
                    # (after the approach: once the end effector is in position at the job's start)
                    nxt, why = job.execution.next_phase(phase)
                    if nxt is not None:
                        job.state = "running"
                        self._start_phase(job, nxt)
                        continue
                    if why == "done":
                        for event in job.execution.due_events(math.inf):
                            self._publish_tool(event.output, event.on)
                        goal_handle.succeed()
                        fig_msg = f"job done in {end - job.job_start - job.paused_total:.3f} s"
                        return self._job_result(job, result, True, fig_msg, end)
                    job.stop_tau = tau
                    if why == "settle":  # the tool goes down once the end effector is in position (a
                        job.state, job.settle_since = "settling", end  # part of the cycle time)
                    else:
                        job.state, job.paused_at = "paused", end  # a program stop (M0/M1)
                        self.get_logger().info(f"program stop at {job.execution.source(tau)}: paused; resume "
                                               "with execute_job/pause false")
                if phase.kind == "stop" and job.state != "paused":  # a pause that came to rest at the job's end
                    goal_handle.succeed()
                    return self._job_result(job, result, True, "job done", end)
            source = job.execution.source(tau) if phase.is_job else None
            feedback.line = int(source.line or 0) if source is not None else 0
            feedback.n = int(source.n) if source is not None and source.n is not None else -1
            feedback.element = (source.element or "") if source is not None else ""
            feedback.phase = job.state
            feedback.progress = job.execution.progress(tau) if phase.is_job else 0.0
            feedback.contour_error = job.execution.last_error if phase.is_job else math.nan
            feedback.reference.x, feedback.reference.y = phase.trajectory.position_xy(t)
            goal_handle.publish_feedback(feedback)

    async def _sleep(self, seconds: float) -> None:
        """Await ``seconds`` of node time without blocking the executor."""
        from rclpy.task import Future

        future = Future()
        timer = self.create_timer(seconds, lambda: future.done() or future.set_result(True))
        try:
            await future
        finally:
            timer.cancel()
            self.destroy_timer(timer)

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: trajectory generator",
            message=("idle" if self.trajectory is None or self._quiet else "following " + self.trajectory.kind),
            values=[KeyValue(key=k, value=str(v)) for k, v in self.counters.items()]
            + [KeyValue(key="last_refusal", value=self.last_refusal)],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


class _JobRun:
    """One execute_job goal's run: the pure :class:`JobExecution`, the phase the generator runs
    (``phase``, ``trajectory``, its node-time start ``t0``), and what the callbacks collect for
    it (end-effector samples as (x, y, plan time), controller/state saturation)."""

    def __init__(self, execution: JobExecution) -> None:
        self.execution = execution
        self.phase: Phase | None = None
        self.trajectory: Trajectory | None = None
        self.t0 = 0.0
        self.samples: list = []
        self.saturation: list = []
        self.state = "approach"  # approach, running, settling, stopping, pausing, paused
        self.cancelling = False
        self.job_start: float | None = None  # node time the job's first motion started [s]
        self.paused_at: float | None = None
        self.paused_total = 0.0
        self.settle_since = 0.0  # node time an in-position wait began [s]
        self.stop_tau = 0.0  # plan time where the last stop came to rest [s]


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryGeneratorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
