"""The main job stack's plumbing.

Waiting with the executor, service calls, the processes mode's node processes per experiment,
lockstep's endpoint matching and draining, and the references the main job publishes
(:class:`StackPlumbing`, a base of :class:`~pantograph_control.main_job_stack.MainJob`).

Times in s (stamps in ns where named so), angles in rad, positions in m.
"""
from __future__ import annotations

import math
import time
from typing import Callable

from pantograph_control.endpoint_matching import expected_matches, unmatched_endpoints
from pantograph_control.experiments import SAME_INSTANT, Experiment

#: Real time: the shortest interval [s] between two of the experiments' repeated requests (a
#: set-point until the controller answers, a path start until the generator accepts it).
REPEAT_INTERVAL = 0.01


class StackPlumbing:
    """What MainJob does besides running experiments.

    What :class:`~pantograph_control.main_job_stack.MainJob` does besides running experiments (it
    holds the attributes these methods use: ``executor``, ``probe``, ``data``, ``sim``, ...).
    """

    # ------------------------------------------------------------------ processes
    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
            self.node_procs.check()
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, what: str, timeout: float = 20.0):
        """Make a service call, spinning this process's executor until the answer."""
        self.wait_for(client.service_is_ready, timeout, f"service {client.srv_name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"the answer of {client.srv_name} ({what})")
        return future.result()

    def wait_until_set_points_reach(self, experiment: Experiment, timeout: float = 30.0) -> None:
        """Wait until the set points' writer has matched the experiment's fresh controller.

        Wait (processes mode, a set-point experiment) until this process's reference/joints writer
        has matched the experiment's fresh controller (one more matched subscription than before
        its nodes started), then 50 ms more for the other side of the match and the ik's writer. A
        controller (process) matches the publishers some 0.1-0.7 s after it starts, and a set point
        published before is lost (volatile QoS), and the settling time with it. The first
        reference the controller sees stays the experiment's own, as in lockstep (a held start pose
        before it would make a step a jump of the reference instead of its first one).
        """
        if not self.processes or experiment.set_point is None or experiment.controller is None:
            return
        readers = self._set_point_readers
        self.wait_for(lambda: self.joint_ref_pub.get_subscription_count() > readers, timeout,
                      f"the controller of {experiment.name} to match the set points' writer")
        settle = time.monotonic() + 0.05
        self.wait_for(lambda: time.monotonic() >= settle, timeout, "the match's other side")

    def _start_experiment_processes(self, experiment: Experiment) -> None:
        ns = "/pantograph/"
        # the previous experiment's node processes gone from the graph first (what they sent has
        # been taken meanwhile), then its controller/state forgotten: the readiness below must be
        # the new controller's answer, not a late one of the old (a fresh controller whose
        # estimates never came would run a whole step at 0 V)
        writers = ("cmd_voltage", "controller/state", "state_estimate")
        self.wait_for(lambda: all(self.probe.count_publishers(ns + t) == 0 for t in writers), 10.0,
                      "the previous experiment's node processes to leave the graph")
        self.data.controller_mode, self.data.controller_stamp = "", 0.0
        self._set_point_readers = self.joint_ref_pub.get_subscription_count()
        # ready at the first command of the new processes: one stamped at or after their launch
        # (ROS time, as the driver stamps its ticks; the controller answers 0 V, idle, once the
        # observer's estimates reach it). A controller/state stamped after the newest joint_states
        # taken here is no such answer (the old controller's last ones, queued while
        # stop_experiment blocked, are newer than that), nor is a cmd_voltage publisher on the
        # graph (a node has one before it answers a tick).
        self.first_answer.launch(self.probe.get_clock().now().nanoseconds)
        if experiment.open_loop is not None:
            self.node_procs.start("open_loop", self.open_loop_params(experiment))
        else:
            for spec in self.loop_specs(experiment):
                self.node_procs.start(spec.role, spec.overrides)
        ready = lambda: self.first_answer.ready  # noqa: E731
        if experiment.uses_generator:
            self.node_procs.start("trajectory_generator", {"rate": self.generator_rate})
            ready_loop = ready
            ready = lambda: ready_loop() and self.start_client.service_is_ready()  # noqa: E731
        self.wait_for(ready, 60.0, f"the node processes of {experiment.name}")

    def drain(self, timeout: float = 2.0) -> None:
        """Lockstep.

        Hold the simulator (no further tick) and spin until what the last tick set off has been
        delivered: its joint_states and end_effector here, the command answering it at the
        simulator (when the experiment's nodes answer ticks), then two spins with nothing to do. A
        message still in flight when the executor is shut down stays unread in its reader, and a
        reader with a queue (the ik's joint_states, this process's recorder) then lags one message
        behind for the rest of the job: the recorded data of each later experiment lost its last
        ticks, one more per experiment.
        """
        self.sim.hold_lockstep(True)
        last = round((self.sim.tick_count - 1) * self.sim.period * 1e9)
        answered = bool(self.experiment_nodes)
        deadline = time.monotonic() + timeout
        idle = 0
        while time.monotonic() < deadline:
            started = time.monotonic()
            self.executor.spin_once(timeout_sec=0.01)
            idle = idle + 1 if time.monotonic() - started >= 0.009 else 0
            delivered = (self.data.last_joint_ns >= last and self.data.ee
                         and self.data.ee[-1][0] >= last * 1e-9 - SAME_INSTANT
                         and (not answered or self.sim.last_command_ns >= last))
            if delivered and idle >= 2:
                return

    def wait_until_matched(self, timeout: float = 30.0) -> None:
        """Lockstep.

        Wait (without spinning: no tick runs) until the endpoints of this process's nodes have
        matched each other (:func:`~pantograph_control.endpoint_matching.expected_matches`). A
        fresh node's endpoints match asynchronously, and a reference published before the
        controller's subscription matched is lost.
        """
        expected = expected_matches(self.persistent_nodes() + self.experiment_nodes)
        deadline = time.monotonic() + timeout
        while True:
            missing = unmatched_endpoints(expected)
            if not missing:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out after {timeout:.0f} s matching the experiment's "
                                   f"topics: "
                                   + ", ".join(missing))
            time.sleep(0.002)

    # ------------------------------------------------------------------ references
    def stamp(self):
        """Return the time of the last tick as a message stamp (the stamps of joint_states)."""
        from builtin_interfaces.msg import Time

        ns = round(self.now * 1e9) if self.lockstep else self.data.last_joint_ns
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def publish_joint_reference(self, position: tuple[float, float]) -> None:
        from pantograph_msgs.msg import JointReference

        msg = JointReference()
        msg.header.stamp = self.stamp()
        msg.position = [float(position[0]), float(position[1])]
        self.joint_ref_pub.publish(msg)

    def publish_ee_reference(self, x: float, y: float) -> None:
        from geometry_msgs.msg import PointStamped

        msg = PointStamped()
        msg.header.stamp = self.stamp()
        msg.point.x, msg.point.y = float(x), float(y)
        self.ee_ref_pub.publish(msg)

    def controller_has_reference(self) -> bool:
        """Return whether the experiment's controller has received a reference/joints.

        Whether the experiment's controller has received a reference/joints (lockstep: the node's
        own flag; real time: its controller/state says it runs).
        """
        if self.lockstep:
            from pantograph_control.controller_node import ControllerNode

            return any(node.has_reference for node in self.experiment_nodes
                       if isinstance(node, ControllerNode))
        return (self.data.controller_mode not in ("", "idle")
                and self.data.controller_stamp >= self._t0)

    def reference_unanswered(self, now: float | None) -> bool:
        """Real time.

        Whether a set-point should go out again at ``now`` [s] because the experiment's controller
        does not run yet (a fresh process may not have matched the publisher when the first one
        went out: volatile QoS loses it); at most every REPEAT_INTERVAL. Lockstep: never.
        """
        if self.lockstep or now is None or self.controller_has_reference():
            return False
        return self.repeat_due("set-point", now)

    def repeat_due(self, what: str, now: float) -> bool:
        """Return whether a request repeated until it is answered may go out again.

        Whether a request repeated until it is answered (``what``: a set-point, a path start) may
        go out again at ``now`` [s]: always in lockstep, at most every REPEAT_INTERVAL in real time
        (once per spin slice, each a publish or a service round trip, took the loop's CPU).
        """
        if self.lockstep:
            return True
        if now - self._last_repeat.get(what, -math.inf) < REPEAT_INTERVAL:
            return False
        self._last_repeat[what] = now
        return True

    def start_path(self, request) -> tuple[bool, str, float]:
        """Start a path on the trajectory generator.

        A direct call in lockstep, the ``trajectory_generator/start`` service in real time
        (accepted, message, duration [s]).
        """
        if self.lockstep:
            return self.generator.start(request)
        from pantograph_msgs.msg import PathSpec
        from pantograph_msgs.srv import StartTrajectory

        spec = PathSpec(shape=request.shape, revolutions=float(request.revolutions))
        answer = self.call(self.start_client, StartTrajectory.Request(spec=spec), "start a path")
        return answer.success, answer.message, answer.duration
