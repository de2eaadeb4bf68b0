"""The trajectory generator node's CNC jobs (``execute_job``, pantograph_msgs/ExecuteJob).

The trajectory generator node's CNC jobs (``execute_job``, pantograph_msgs/ExecuteJob): the
action's callbacks around the pure :mod:`~pantograph_kinematics.job_execution` (plan) and
:mod:`~pantograph_kinematics.job_run` (phases), the tool outputs and the pause service.

:class:`CncJobs` is a mixin of
:class:`~pantograph_kinematics.trajectory_generator_node.TrajectoryGeneratorNode` (it uses the
node's publishers, lock, follower and ``_run``). Times in s, positions in m.
"""
from __future__ import annotations

from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from pantograph_common.loop_codec import CdrError
from pantograph_common.monitor_codec import decode_controller_state
from pantograph_common.node_support import CONTROL_QOS
from pantograph_common.stepped_action import in_thread
from pantograph_msgs.action import ExecuteJob
from pantograph_msgs.msg import ControllerState

from .job import JobError
from .job_execution import JobExecution, Phase, approach_plan, make_goal, prepare_job
from .job_run import JobRun


class CncJobs:
    """The ``execute_job`` half of the trajectory generator node (module docstring)."""

    # ------------------------------------------------------------ CNC jobs (execute_job)
    def _publish_tool(self, output: str, on: bool) -> None:
        """Publish a tool output when it changes.

        Publish a tool output (``spindle``: M3 on / M5 off on ``tool``; ``pen``: down / up on
        ``tool/pen``) when it changes.
        """
        if self._tool_state.get(output) is on:
            return
        self._tool_state[output] = on
        (self.tool_pub if output == "spindle" else self.pen_pub).publish(Bool(data=bool(on)))

    def _set_job(self, job: JobRun | None) -> None:
        """Set the running job (None: none).

        Controller/state is subscribed from the first job on (kept after it, as the controller
        keeps its preview subscription: destroying a subscription under the EventsExecutor has been
        reported to crash, rclpy issue 1644).
        """
        self._job = job
        if job is not None and self._saturation_sub is None:
            self._saturation_sub = self.create_subscription(ControllerState, "controller/state",
                                                            self._on_controller_state, CONTROL_QOS,
                                                            raw=True)

    def _on_controller_state(self, raw: bytes) -> None:
        job = self._job
        if job is None or not job.wants_saturation():
            return
        try:
            state = decode_controller_state(raw)
        except CdrError as exc:  # as the generator's end_effector reader
            self.get_logger().error(f"controller/state unreadable: {exc}",
                                    throttle_duration_sec=1.0)
            return
        job.saturation.append((state.stamp_ns * 1e-9, state.saturated[0] or state.saturated[1]))

    def _start_phase(self, job: JobRun, phase: Phase, splice_t0: float | None = None) -> None:
        """Run ``phase`` (a splice continues the moving reference at ``splice_t0``)."""
        self._run(phase.trajectory, splice_t0)
        with self._lock:
            job.began(phase, self.follower.t0)

    def _stop_job_phase(self, job: JobRun, state: str) -> str:
        """Decelerate the running phase along its path (re-planned from where it is now)."""
        with self._lock:
            now = self._now()
        stop = job.stop(now, state)
        self._start_phase(job, stop, splice_t0=now)
        return f"stopping along the path within {stop.trajectory.duration:.3f} s"

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        job = self._job
        response.success = False
        if job is None:
            response.message = "no job running"
        elif request.data:
            if job.state == "running" and job.phase is not None and job.phase.is_job:
                response.success = True
                response.message = "pausing: " + self._stop_job_phase(job, "pausing")
            else:
                response.message = f"cannot pause while {job.state}"
        elif job.state == "paused":
            self._start_phase(job, job.resume())
            response.success = True
            response.message = f"resumed at {job.execution.progress(job.stop_tau):.1%}"
        else:
            response.message = f"not paused ({job.state})"
        return response

    def _job_result(self, goal_end, job: JobRun, result, success: bool, message: str, end: float):
        goal_end()
        for name, value in job.outcome(end).items():
            if name == "offset":
                result.offset.x, result.offset.y = value
            else:
                setattr(result, name, value)
        result.success, result.message = success, message
        if not success:  # the tool off and up when the job does not end as programmed
            self._publish_tool("spindle", False)
            self._publish_tool("pen", False)
        if self._job is job:
            self._set_job(None)
        return result

    def _prepare_job(self, req):
        """Return the goal's JobExecution: parsed, placed, planned, its phases built, the approach.

        A generator of the goal's run (:mod:`pantograph_common.stepped_action`): it yields while
        the planner's thread runs. JobError when refused.
        """
        sample_period = self._values["path_sample_period"]
        goal = make_goal(req.text, req.file, req.format, req.placement, req.scale, req.rotation,
                         (req.offset.x, req.offset.y), req.margin, req.feed_override,
                         req.path_tolerance)
        def plan():
            execution = JobExecution(prepare_job(goal, self.workspace, self._model,
                                                 sample_period),
                                     None, self._model, sample_period)
            execution.build_phases()  # its parts' trajectories too: none is built on a tick
            return execution

        if self.get_parameter("use_sim_time").value:
            # simulated time (lockstep): planned at once, so that the job starts at a simulated
            # time that does not depend on how long the planner took in wall time (in a thread,
            # the ticks while it ran would be as many as the machine's speed gave)
            execution = plan()
        else:
            # planning takes ~1 s per 1000 motions: in a thread, the executor goes on
            execution = yield from in_thread(plan, self._values["job.feedback_period"],
                                             "execute_job planner")
        if self._no_clock():
            raise JobError(None, "no /clock received yet (use_sim_time is true): "
                                 "send the job once time runs")
        try:
            start = self._start_point()
        except ValueError as exc:
            raise JobError(None, str(exc)) from exc
        execution.approach = approach_plan(start, execution.job.start, self.workspace,
                                           self._model, sample_period)
        return execution

    def _execute_job(self, goal_handle):
        """Run one goal of ``execute_job``: a generator (stepped_action.SteppedActionServer)."""
        result = ExecuteJob.Result()
        try:
            execution = yield from self._prepare_job(goal_handle.request)
        except (JobError, ValueError, MemoryError) as exc:
            source = getattr(exc, "source", None)
            reason = (str(exc) if not isinstance(exc, MemoryError)
                      else "job too large: out of memory")
            result.success, result.message = False, f"refused: {reason}"
            if source is not None:
                result.error_line, result.error_column = source.line or 0, source.column or 0
                result.error_element = source.element or ""
            self.counters["refused"] += 1
            self.last_refusal = reason
            self.get_logger().error(f"job refused: {reason}")
            goal_handle.abort()
            return result
        job = JobRun(execution)
        self._set_job(job)  # a job running before sees its path replaced and aborts
        first = execution.first_phase()
        job.state = "approach" if not first.is_job else "running"
        self._start_phase(job, first)
        plan = execution.plan
        self.get_logger().info(f"job {execution.job.name}: {len(execution.job.motions)} motions, "
                               f"planned "
                               f"{plan.cycle_time:.3f} s (lower bound {plan.lower_bound:.3f} s)")
        feedback = ExecuteJob.Feedback()
        v = self._values
        while True:
            yield v["job.feedback_period"]
            with self._lock:
                now = self._now()
                replaced = self._job is not job or self.follower.trajectory is not job.trajectory
            interrupted = self.follower.interrupted
            if interrupted is not None and interrupted[0] is job.trajectory:
                return self._job_result(goal_handle.abort, job, result, False, interrupted[1], now)
            if replaced:
                return self._job_result(goal_handle.abort, job, result, False,
                                        "aborted: another path, another "
                                        "job or trajectory_generator/stop took over", now)
            if goal_handle.is_cancel_requested and not job.cancelling:
                job.cancelling = True
                if job.state == "paused":
                    return self._job_result(goal_handle.canceled, job, result, False,
                                            "cancelled while paused (at rest on the path)", now)
                self._stop_job_phase(job, "stopping")
                continue
            step = job.advance(now, self.follower.measured, v["job.approach_tolerance"],
                               v["job.approach_timeout"])
            for event in step.events:
                self._publish_tool(event.output, event.on)
            if step.kind == "start":
                self._start_phase(job, step.phase)
                continue
            if step.kind in ("done", "canceled"):
                end_goal = goal_handle.succeed if step.kind == "done" else goal_handle.canceled
                return self._job_result(end_goal, job, result, step.kind == "done", step.message,
                                        step.end)
            if step.log:
                self.get_logger().info(step.log)
            for name, value in job.feedback(now).items():
                if name == "reference":
                    feedback.reference.x, feedback.reference.y = value
                else:
                    setattr(feedback, name, value)
            goal_handle.publish_feedback(feedback)
