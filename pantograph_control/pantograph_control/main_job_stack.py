"""The main job's stack for one mode and the running of one experiment on it.

The main job's stack for one mode (lockstep, realtime, processes) and the running of one experiment
on it: :class:`MainJob` (:mod:`pantograph_control.main_job` is its command line).

Times in s, angles in rad, voltages in V, positions in m.
"""
from __future__ import annotations

import pathlib
import sys
import time
from typing import Callable

from pantograph_control.experiments import Experiment, Row, Segment
from pantograph_control.figure_worker import FigureWorker
from pantograph_control.loop_capture import Recorder
from pantograph_control.main_job_plumbing import REPEAT_INTERVAL, StackPlumbing  # noqa: F401
from pantograph_control.node_processes import FirstAnswer, NodeProcesses
from pantograph_control.params_file import generator_rate_in
from pantograph_control.stack_assembly import node_spec, stack_specs
from pantograph_common.text import plain


#: The main job's modes: name -> (driver mode, one process per node)
MODES = {"lockstep": ("lockstep", False), "realtime": ("realtime", False),
         "processes": ("realtime", True)}
#: Real time: wall time [s] the main job's spin loop runs events between two checks of the
#: experiment, in one executor call (node_support.SliceSpinner; a drive's finest step: a path
#: starts, a reference is asked again, an experiment ends within it).
SPIN_SLICE = 0.005


class TickFuture:
    """Futures completed at the lockstep simulator's next tick (its ``on_stamp`` hook).

    The hook the simulator's clock uses, wrapped: its clock first, then the armed future. Only an
    armed future is completed: one that an executor gave up waiting for and completed later would
    schedule its executor's done callback as an event of its own, and move the events after it.
    """

    def __init__(self, sim) -> None:
        from rclpy.task import Future

        self._future_type = Future
        self._armed = None
        clock = sim.on_stamp

        def on_stamp(ns: int) -> None:
            if clock is not None:
                clock(ns)
            future, self._armed = self._armed, None
            if future is not None:
                future.set_result(ns)

        sim.on_stamp = on_stamp

    def arm(self):
        """Return a fresh future that the next tick completes (the one armed before, never)."""
        self._armed = self._future_type()
        return self._armed

    def disarm(self) -> None:
        """Complete no future at the next tick."""
        self._armed = None


class MainJob(StackPlumbing):
    """The stack for one mode; :meth:`run` runs one experiment.

    - ``lockstep`` (default): every node in this process on one EventsExecutor, the simulator in
      lockstep; time is the simulator's tick count, the plant is reset and enabled and the
      generator started by direct calls (deterministic).
    - ``realtime``: the same nodes in this process, the simulator on its steady-clock timer (as
      ``bringup`` runs them); time is the newest joint_states stamp (ROS time); the plant is reset
      with ``sim/reset`` and ``driver/enable``, paths started over ``trajectory_generator/start``.
    - ``processes``: one process per node as ``ros2 run`` (bringup's process machinery, the YAML
      and the overrides as params files); the simulator and the ik for the whole job, a fresh
      observer and controller process (or the open-loop node) per experiment, and a trajectory
      generator process for the path experiments (so no held reference of the last path reaches
      the next experiment's controller). This process keeps the probe.

    The bag: in lockstep the recorder node in this process; in real time a recorder process beside
    the stack, as bringup runs it (its writes took a share of the one-process loop's thread).
    """

    def __init__(self, out: pathlib.Path, rate: float = 1000.0, record: bool = True,
                 mode: str = "lockstep",
                 sim_overrides: dict | None = None) -> None:
        """``sim_overrides``: further parameters of the simulator node by name (e.g.

        ``sim.gain``, ``timing_faults.latency_ticks``): a mismatched plant or timing faults for
        every experiment.
        """
        import rclpy
        from geometry_msgs.msg import PointStamped
        from rclpy.signals import SignalHandlerOptions

        from pantograph_msgs.msg import JointReference
        from pantograph_control.bringup import default_params_file
        from pantograph_common.node_support import NAMESPACE, STREAM_QOS, make_executor

        if mode not in MODES:
            raise ValueError(f"mode must be one of {tuple(MODES)}, got {mode!r}")
        self.mode = mode
        self.lockstep = mode == "lockstep"
        self.processes = MODES[mode][1]
        self.out = out
        self.figure_worker = FigureWorker(background=False)  # the main job sets its own
        self.rate = rate
        self.period = 1.0 / rate
        self.params = default_params_file()
        self.generator_rate = generator_rate_in(self.params, rate)
        self.node_procs = NodeProcesses(self.params, out / "logs")  # processes mode
        self.warnings: list[str] = []
        self._last_repeat: dict[str, float] = {}  # repeat_due: when each request last went out [s]
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.sim = self.ik = self.generator = None
        if not self.processes:
            # the persistent nodes, built in this order: the simulator, the ik, the generator
            self.specs = {spec.role: spec for spec in stack_specs(
                mode=MODES[mode][0], rate=rate, params=self.params,
                roles=("driver", "ik", "trajectory_generator"))}
            if self.lockstep:
                # a tick whose command does not come is asked for again every 20 ms for up to 200 s
                # before the plant advances without it: a tick advanced without its command changes
                # the figures, a slow delivery only costs wall time
                sim = dict(lockstep_timeout=0.02, lockstep_retries=10000)
            else:
                sim = {}
            self.sim = self.specs["driver"].build(self.params, auto_enable=True, **sim,
                                                  **(sim_overrides or {}))
            if self.lockstep:
                self.sim.hold_lockstep(True)  # until the first experiment starts (start_loop)
                self._ticked = TickFuture(self.sim)
            self.ik = self.specs["ik"].build(self.params, **self.monitoring("end_effector_rate"))
            # in lockstep only the trajectory generator needs simulated time (its timer): the other
            # nodes work on message stamps, and each /clock subscription costs a callback per tick
            self.generator = self.specs["trajectory_generator"].build(self.params)
        else:
            self.node_procs.start("driver",
                                  {"rate": rate, "mode": "realtime", "auto_enable": True,
                                   **(sim_overrides or {})},
                                persistent=True)
            self.node_procs.start("ik", self.monitoring("end_effector_rate"), persistent=True)
        self.probe = rclpy.create_node("main_job", namespace=NAMESPACE)
        self.data = Recorder(self.probe)
        self.joint_ref_pub = self.probe.create_publisher(JointReference, "reference/joints",
                                                         STREAM_QOS)
        self.ee_ref_pub = self.probe.create_publisher(PointStamped, "reference/ee", STREAM_QOS)
        if not self.lockstep:
            from std_srvs.srv import SetBool

            from pantograph_msgs.srv import ResetSimulation, StartTrajectory
            from pantograph_control.bringup import DiagnosticsPrinter

            self.reset_client = self.probe.create_client(ResetSimulation, "sim/reset")
            self.enable_client = self.probe.create_client(SetBool, "driver/enable")
            self.start_client = self.probe.create_client(StartTrajectory,
                                                         "trajectory_generator/start")

            def keep(line: str) -> None:
                self.warnings.append(line)
                print(line, file=sys.stderr, flush=True)

            DiagnosticsPrinter(out=keep, prefix="main_job").attach(self.probe)
        # processes mode: whether the experiment's processes answer
        self.first_answer = FirstAnswer()
        if self.processes:
            from pantograph_msgs.msg import VoltageCommand
            from pantograph_common.loop_codec import decode_voltage_command
            from pantograph_common.node_support import CONTROL_QOS

            self.probe.create_subscription(
                VoltageCommand, "cmd_voltage",
                lambda raw: self.first_answer.command(decode_voltage_command(raw).stamp_ns),
                CONTROL_QOS, raw=True)
        self.bag_recorder = None  # lockstep: the recorder node in this process
        self.bag = out / "bag" if record else None
        if record and self.lockstep:
            self.bag_recorder = node_spec("recorder").build(path=str(self.bag))
        elif record:  # real time: beside the stack, as bringup records (InProcessStack)
            from pantograph_control.bringup import wait_for_recorder

            self.node_procs.start("recorder", {"path": str(self.bag)}, persistent=True)
            wait_for_recorder(self.probe, self.node_procs.procs["recorder"])
        self.executor = None
        self._slices = None  # real time: the SliceSpinner of _spin_until, on the probe node
        self.experiment_nodes: list = []
        self.scheduling = None  # one process, real time: the SCHED_FIFO of apply_thread_priority
        # processes mode: reference/joints readers matched before an experiment's nodes
        self._set_point_readers = 0
        if self.processes:
            # no node of this process is ever destroyed before the end: one executor for the job
            self.executor = make_executor("events")
            for node in self.persistent_nodes():
                self.executor.add_node(node)
            self.wait_for(lambda: (self.reset_client.service_is_ready()
                                   and self.enable_client.service_is_ready()
                                   and self.data.last_joint_ns > 0), 60.0, "the simulator process")

    def monitoring(self, name: str) -> dict:
        """Return the monitoring rate overrides of ``name`` for this mode.

        In lockstep end_effector and controller/state on every tick (the YAML's 100 Hz is for
        monitoring): the tracking errors, step metrics and solve-time statistics read every tick.
        In real time the YAML's rates, so that the stack measured is the stack users run.
        """
        return {name: 0.0} if self.lockstep else {}

    def solve_budget(self) -> dict:
        """Return the MPC solve budget overrides for this mode.

        In lockstep the MPC's solves have all the wall time they need (time waits for them: a busy
        machine must not turn solves into LQ fallbacks and change the figures); in real time the
        shipped budget, the MPC period.
        """
        return {"mpc.time_budget": 10.0} if self.lockstep else {}

    def loop_specs(self, experiment: Experiment) -> list:
        """Return the observer's and the controller's specs for ``experiment``, in that order."""
        observer, controller = stack_specs(rate=self.rate, observer=experiment.observer,
                                           controller=experiment.controller,
                                           roles=("observer", "controller"))
        controller.overrides.update(**self.monitoring("state_publish_rate"),
                                    **self.solve_budget(), **experiment.controller_params)
        return [observer, controller]

    def persistent_nodes(self) -> list:
        nodes = [n for n in (self.sim, self.ik, self.generator) if n is not None] + [self.probe]
        return nodes + ([self.bag_recorder] if self.bag_recorder is not None else [])

    @property
    def now(self) -> float:
        """Time of the last tick [s]: simulated in lockstep, the newest joint_states stamp else."""
        if self.lockstep:
            return self.sim.tick_count * self.sim.period
        return self.data.last_joint_ns * 1e-9

    def reached(self, t: float) -> bool:
        """Whether the last tick is at or after ``t`` [s].

        In lockstep half a period early counts: time is whole ticks, and a sum such as ``t0 +
        0.05`` rounds below the tick it means at some absolute times (so what happens at it would
        depend on what ran before).
        """
        return self.now >= (t - 0.5 * self.period if self.lockstep else t)

    # ------------------------------------------------------------------ experiment plumbing
    def reset_plant(self, pose: tuple[float, float]) -> None:
        if self.lockstep:
            self.sim.reset_plant(pose)
            if not self.sim.safety.enable(True):
                raise RuntimeError(f"simulator refused to enable at {plain(pose)}: "
                                   f"{self.sim.safety.last_refusal}")
            return
        from std_srvs.srv import SetBool

        from pantograph_msgs.srv import ResetSimulation

        answer = self.call(self.reset_client,
                           ResetSimulation.Request(position=[float(v) for v in pose]), "reset")
        if not answer.success:
            raise RuntimeError(f"sim/reset refused {plain(pose)}: {answer.message}")
        answer = self.call(self.enable_client, SetBool.Request(data=True), "enable")
        if not answer.success:
            raise RuntimeError(f"driver/enable refused at {plain(pose)}: {answer.message}")
        # the experiment starts with the first tick after the enable
        enabled_after = self.data.last_joint_ns
        self.wait_for(lambda: self.data.last_joint_ns > enabled_after, 10.0,
                      "a tick after driver/enable")

    def disable_plant(self) -> None:
        """Real time.

        Motors off at the end of an experiment (before its controller stops, so the command
        watchdog does not trip).
        """
        from std_srvs.srv import SetBool

        if not self.lockstep:
            self.call(self.enable_client, SetBool.Request(data=False), "disable")

    def start_nodes(self, experiment: Experiment) -> None:
        if self.processes:
            self._start_experiment_processes(experiment)
            return
        if experiment.open_loop is not None:
            nodes = [node_spec("open_loop").build(use_sim_time=self.lockstep,
                                                  **self.open_loop_params(experiment))]
        else:
            nodes = [spec.build(self.params) for spec in self.loop_specs(experiment)]
        # a fresh executor per experiment: events queued for the previous experiment's nodes die
        # with their executor instead of reaching destroyed nodes
        from pantograph_common.node_support import (apply_thread_priority,
                                                        freeze_garbage_collector, make_executor)

        self.executor = make_executor("events")
        for node in self.persistent_nodes() + nodes:
            self.executor.add_node(node)
        self.experiment_nodes = nodes
        freeze_garbage_collector()
        # real time: SCHED_FIFO for this process, once (its nodes' thread_priority)
        if self.scheduling is None:
            self.scheduling = apply_thread_priority(self.persistent_nodes() + nodes)
        else:
            self.scheduling.adopt(nodes)

    def start_loop(self, experiment: Experiment) -> float:
        """Reset the plant at the experiment's start pose and start its loop.

        The experiment's t0 [s].

        Lockstep: the first reference is published and delivered to the experiment's controller
        first, while the simulator is held (``hold_lockstep``: no tick, no lockstep repeat of the
        last one can run), then the simulator is released, the plant is reset and its tick goes
        out. Topics give no order between two streams: with the reference published after the
        reset's tick, the fresh controller could take it before or after that tick's estimate, and
        the experiment started a tick earlier or later.
        """
        if not self.lockstep:
            self.reset_plant(experiment.start_pose)
            self.wait_until_set_points_reach(experiment)
            t0 = self.now
            if experiment.drive is not None:
                experiment.drive(self, t0, first=True)
            return t0
        t0 = self.now  # the reset publishes the last tick again: the time stays
        if experiment.drive is not None:
            experiment.drive(self, t0, first=True)
            if experiment.controller is not None:
                self.wait_for(self.controller_has_reference, 30.0,
                              f"the first reference of {experiment.name} at its controller")
        self.sim.hold_lockstep(False)
        self.reset_plant(experiment.start_pose)
        return t0

    def open_loop_params(self, experiment: Experiment) -> dict:
        params = dict(experiment.open_loop)
        if not self.lockstep:
            # the profile starts at the first joint_states the node sees, before the plant is
            # enabled: long enough to cover the experiment's window whatever the start-up took
            params["duration"] = float(params.get("duration", experiment.duration)) + 60.0
        return params

    def stop_nodes(self) -> None:
        if self.processes:
            self.node_procs.stop_experiment()
            return
        if self.executor is not None:
            # the path stops, and a few more ticks let every node take what is still queued for it
            # (the generator's last references, in the ik's subscription): an EventsExecutor only
            # learns of data that arrived while it spins, so the next experiment's executor would
            # deliver them late, and its fresh controller would take the ik's answer as its first
            # reference -- a jump back to this path
            self.generator.clear()
            t_end = self.now + 5 * self.period
            deadline = time.monotonic() + 2.0
            while not self.reached(t_end) and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=0.05)
            if self.lockstep:
                self.drain()
            for node in self.persistent_nodes() + self.experiment_nodes:
                self.executor.remove_node(node)
            self.executor.shutdown()
            self.executor = None
        for node in self.experiment_nodes:
            node.destroy_node()
        self.experiment_nodes = []

    def spin_until(self, t_end: float, drive: Callable | None = None,
                   done: Callable | None = None) -> None:
        """Spin until ``t_end`` [s] or ``done(self)``, calling ``drive(self, now)`` between events.

        In lockstep once per tick, as soon as the simulator has ticked and before any node has the
        tick's messages (one executor call per tick, not one per event: time only moves at a tick,
        so this is where a call after every event first saw each new time), in real time after the
        events of each SPIN_SLICE (:meth:`_slice_spinner`) -- the experiment's checks after every
        event (a goal future's lock, the clock, the set-points) took an eighth of the one-process
        stack's thread.
        """
        try:
            self._spin_until(t_end, drive, done)
        finally:
            if self.lockstep:
                self._ticked.disarm()

    def _spin_until(self, t_end: float, drive: Callable | None, done: Callable | None) -> None:
        while not self.reached(t_end) and not (done is not None and done(self)):
            if self.lockstep:
                self.executor.spin_until_future_complete(self._ticked.arm(), timeout_sec=0.05)
            else:
                self._slice_spinner().spin()
            if self.scheduling is not None:
                self.scheduling.poll()
            if drive is not None:
                drive(self, self.now)
            if self.processes and not self.lockstep:
                self.node_procs.check()

    def _slice_spinner(self):
        """Return the real-time SliceSpinner, on the executor of the moment (one per experiment).

        Its steady timer on the probe node ends each slice: the events of SPIN_SLICE in one
        executor call, as bringup spins (``spin_once`` returns to Python after every event, about
        a dozen per tick, each with rclpy's ``Context.ok`` and this loop's checks).
        """
        if self._slices is None:
            from pantograph_common.node_support import SliceSpinner

            self._slices = SliceSpinner(self.executor, self.probe, SPIN_SLICE)
        self._slices.executor = self.executor
        return self._slices

    def run(self, experiment: Experiment) -> list[Row]:
        """One experiment from the same state whatever ran before.

        The persistent nodes are reset (:meth:`reset_persistent_nodes`); in lockstep the
        experiment's fresh nodes are first matched with every node they talk to
        (:meth:`wait_until_matched`, no tick runs meanwhile), then the first reference reaches the
        controller and the plant is reset (:meth:`start_loop`); the experiment starts at that tick.
        Its data are the messages received while it ran (``self.segment``), within its stamps [t0,
        t1].
        """
        if experiment.core is not None:
            return experiment.core()
        self.reset_persistent_nodes()
        self._last_repeat.clear()  # each experiment's requests from its start
        # real time: the nodes first (building a design takes a while)
        self.start_nodes(experiment)
        since = self.data.mark()
        try:
            if self.lockstep:
                self.wait_until_matched()
            t0 = self._t0 = self.start_loop(experiment)
            self.spin_until(t0 + experiment.duration,
                            drive=(lambda job,
                                   now: experiment.drive(job, t0,
                                                         now=now)) if experiment.drive else None,
                            done=experiment.done)
            t1 = self._t1 = self.now
            self.disable_plant()
        finally:
            self.stop_nodes()
        # after stop_nodes: its last spins deliver what is still queued for this process (the last
        # ticks' messages); the window [t0, t1] cuts the ticks it ran beyond t1
        self.segment = self.data.segment(since)
        return experiment.measure(self, t0, t1) if experiment.measure else []

    def reset_persistent_nodes(self) -> None:
        """Reset the nodes that live for the whole job to a fresh node's state.

        The ik (no path, no feed-forward history, decimators restarted) and the trajectory
        generator (a fresh node once it has published: a kept generator whose reference/ee writer's
        history is full slows the whole process's loop; with --processes each path experiment has a
        generator process of its own). The simulator's plant, its noise and its timing faults
        restart with reset_plant.
        """
        if self.ik is not None:
            self.ik.reset()
        if self.generator is not None and self.generator.counters["published"]:
            self.generator.destroy_node()
            self.generator = self.specs["trajectory_generator"].build(self.params)

    _t0 = 0.0
    _t1 = 0.0
    segment = Segment()

    def close(self) -> dict:
        import rclpy

        try:
            self.stop_nodes()
        finally:
            if self.scheduling is not None:
                # what follows the experiments (tables, plots) runs at normal priority
                self.scheduling.release()
            if self.sim is not None:
                self.sim.on_shutdown()
            # the recorder process has it all
            if self.bag is not None and self.bag_recorder is None:
                from pantograph_control.bringup import report_unacknowledged

                report_unacknowledged("main_job", self.persistent_nodes())
            self.node_procs.stop_all()
            if self.processes and self.executor is not None:
                for node in self.persistent_nodes():
                    self.executor.remove_node(node)
                self.executor.shutdown()
                self.executor = None
        counts = {}
        if self.bag_recorder is not None:
            counts = self.bag_recorder.close()
        # the recorder process's
        elif self.bag is not None and (self.bag / "metadata.yaml").exists():
            from pantograph_control.bag_reader import bag_summary

            counts = {topic: entry["count"] for topic, entry in bag_summary(self.bag).items()}
        for node in self.persistent_nodes():
            node.destroy_node()
        rclpy.try_shutdown()
        return counts


__all__ = ["MODES", "MainJob"]
