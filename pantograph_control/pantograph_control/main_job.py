"""The main job (README's first command): the report's experiments on the simulated stack.

Three modes, the same experiments and the same table (``--mode``, ``--processes``; ``--modes``
runs several, each in a child process, and prints one table with a column per mode and the ratio
of each figure to its lockstep value):

- ``lockstep`` (default): every node of the stack in this process on one EventsExecutor, the
  simulator in lockstep (deterministic, faster than real time where the machine allows; time is
  the simulator's tick count);
- ``realtime``: the same nodes in this process, the simulator on its steady-clock timer, as
  ``bringup`` runs them; time comes from the joint_states stamps (ROS time);
- ``processes`` (``--mode realtime --processes``): one process per node as ``ros2 run`` starts
  them (bringup's process machinery, the YAML and the overrides as params files).

The simulator, ik, trajectory_generator and the recorder run for the whole job (in processes mode
the generator runs only for the path experiments), and for each experiment a fresh observer and
controller (or the open-loop voltage node for identification), configured as the report's
experiment was. References go over the real topics (reference/joints, reference/ee) and paths
through the trajectory generator; in real time the plant is reset with ``sim/reset`` and
``driver/enable`` and paths start over ``trajectory_generator/start``. Every experiment is measured
on its own stamp window. At the end: one table (experiment, metric, the report's value, ours), a
bag of every topic, results.json and figures in the output folder (``OUT/<mode>/`` with ``--modes``).

Experiments (../shared/reference/experiments.md): identification square waves (4.2), PV 25 deg
step (5.3), the three end-effector points with PV (5.4), the six state-feedback + observer
combinations to (3, 3) in (6.1-6.3), the disturbance rejection on the pure core (5.4.2, 6.6; the
same in every mode), square (5.5) and circle (6.7) with KF + LQ, and with the MPC a 23.65 deg
step (7.2.1), the circle (7.2.2) and the 2.5 cm square (max corner error).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
from dataclasses import asdict
from typing import Callable


from pantograph_control.experiments import SAME_INSTANT, Experiment, Row, Segment, experiments, window
from pantograph_control.results_table import combined_table, format_table, write_figures
from pantograph_kinematics.text import plain




class Recorder:
    """In-memory copies of the loop topics (for the metrics), next to the rosbag recorder; also
    the newest joint_states stamp (the time of the real-time modes) and the newest controller/state
    mode (whether the experiment's controller has a reference)."""

    def __init__(self, node) -> None:
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState

        from pantograph_msgs.msg import ControllerState
        from pantograph_kinematics.loop_codec import decode_joint_state
        from pantograph_kinematics.node_support import DEFAULT_QOS, LOOP_QOS

        self.joint: list[tuple] = []
        self.state: list[tuple] = []
        self.ee: list[tuple] = []
        self.ref_ee: list[tuple] = []
        self.last_joint_ns = 0  # stamp of the newest joint_states [ns]
        self.controller_mode = ""  # mode of the newest controller/state
        self.controller_stamp = 0.0  # its stamp [s]

        def stamp(msg) -> float:
            return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

        def on_joint(raw: bytes) -> None:
            ns, position, _velocity, effort = decode_joint_state(raw)
            if ns > self.last_joint_ns:
                self.last_joint_ns = ns
            self.joint.append((ns * 1e-9, *position, *effort))

        def on_state(m) -> None:
            t = stamp(m)
            self.controller_mode, self.controller_stamp = m.mode, t
            self.state.append((t, *m.reference, *m.position, *m.command, m.solve_time))

        node.create_subscription(JointState, "joint_states", on_joint, LOOP_QOS, raw=True)  # loop_codec
        node.create_subscription(ControllerState, "controller/state", on_state, LOOP_QOS)
        node.create_subscription(PointStamped, "end_effector", lambda m: self.ee.append((stamp(m), m.point.x, m.point.y)),
                                 DEFAULT_QOS)
        node.create_subscription(PointStamped, "reference/ee",
                                 lambda m: self.ref_ee.append((stamp(m), m.point.x, m.point.y)), DEFAULT_QOS)

    STREAMS = ("joint", "state", "ee", "ref_ee")

    def mark(self) -> dict[str, int]:
        """How many messages each stream holds now: where an experiment's data begin or end."""
        return {name: len(getattr(self, name)) for name in self.STREAMS}

    def segment(self, since: dict[str, int], until: dict[str, int] | None = None) -> Segment:
        """The messages received between two marks (``until`` None: up to now), as a :class:`Segment`."""
        until = until or self.mark()
        return Segment(**{name: getattr(self, name)[since[name]:until[name]] for name in self.STREAMS})

    window = staticmethod(window)




def generator_rate_in(params: pathlib.Path, loop_rate: float) -> float:
    """The trajectory generator's own rate in the params file (200 Hz in pantograph.yaml; the
    controller carries each reference forward to the loop's ticks), at most ``loop_rate`` [Hz]."""
    import yaml

    own = yaml.safe_load(params.read_text()).get("/pantograph/trajectory_generator", {})
    return min(float(own.get("ros__parameters", {}).get("rate", loop_rate)), loop_rate)


def bar_length_in(params: pathlib.Path) -> float:
    """The linkage bar length L_b [m] of the params file (``/**: bar_length``, which every node
    reads): the main job's IK targets, safe workspace and end-effector errors assume it."""
    import yaml

    common = yaml.safe_load(params.read_text()).get("/**", {}).get("ros__parameters", {})
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE

    return float(common.get("bar_length", DEFAULT_LINKAGE.bar_length))


def bar_length_note(bar_length: float, params: pathlib.Path) -> str:
    """One line naming the bar length the experiments assume (printed with the table)."""
    return (f"bar length L_b = {bar_length:.4f} m ({bar_length / 0.0254:.2f} in, bar_length in {params.name}): "
            "the experiments' IK targets, safe workspace and end-effector errors assume it "
            "(0.1524 m puts the report's test points in the safe set; README 'Bar length')")


#: The main job's modes: name -> (driver mode, one process per node)
MODES = {"lockstep": ("lockstep", False), "realtime": ("realtime", False), "processes": ("realtime", True)}


class MainJob:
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
      the next experiment's controller). This process keeps the probe and the bag recorder.
    """

    def __init__(self, out: pathlib.Path, rate: float = 1000.0, record: bool = True, mode: str = "lockstep",
                 sim_overrides: dict | None = None) -> None:
        """``sim_overrides``: further parameters of the simulator node by name (e.g. ``sim.gain``,
        ``timing_faults.latency_ticks``): a mismatched plant or timing faults for every experiment."""
        import rclpy
        from geometry_msgs.msg import PointStamped
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        from pantograph_msgs.msg import JointReference
        from pantograph_control.bringup import default_params_file
        from pantograph_kinematics.node_support import NAMESPACE, STREAM_QOS, make_executor

        if mode not in MODES:
            raise ValueError(f"mode must be one of {tuple(MODES)}, got {mode!r}")
        self.mode = mode
        self.lockstep = mode == "lockstep"
        self.processes = MODES[mode][1]
        self.out = out
        self.rate = rate
        self.period = 1.0 / rate
        self.params = default_params_file()
        self.cli = ["--ros-args", "--params-file", str(self.params)]
        P = lambda **kw: [Parameter(k, value=v) for k, v in kw.items()]  # noqa: E731
        self.P = P
        self.generator_rate = generator_rate_in(self.params, rate)
        self.procs: dict = {}  # role -> subprocess.Popen (processes mode)
        self.experiment_procs: dict = {}
        self.warnings: list[str] = []
        self._proc_count = 0
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.sim = self.ik = self.generator = None
        if not self.processes:
            from pantograph_kinematics.ik_node import IkNode
            from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode
            from pantograph_sim.simulator_node import SimulatorNode

            if self.lockstep:
                # a tick whose command does not come is asked for again every 20 ms for up to 200 s
                # before the plant advances without it: a tick advanced without its command changes the
                # figures (issue 6: the PV step after the LQ circle, 19 such ticks, settled in 0.502
                # s instead of 0.486 s), a slow delivery only costs wall time
                sim = dict(mode="lockstep", lockstep_timeout=0.02, lockstep_retries=10000)
            else:
                sim = dict(mode="realtime")
            self.sim = SimulatorNode(cli_args=self.cli, parameter_overrides=P(rate=rate, auto_enable=True, **sim,
                                                                               **(sim_overrides or {})))
            if self.lockstep:
                self.sim.hold_lockstep(True)  # until the first experiment starts (start_loop)
            self.ik = IkNode(cli_args=self.cli, parameter_overrides=P(**self.monitoring("end_effector_rate")))
            # in lockstep only the trajectory generator needs simulated time (its timer): the other
            # nodes work on message stamps, and each /clock subscription costs a callback per tick
            self.generator = TrajectoryGeneratorNode(cli_args=self.cli, parameter_overrides=P(
                use_sim_time=self.lockstep, rate=self.generator_rate))
        else:
            self._start_process("driver", {"rate": rate, "mode": "realtime", "auto_enable": True, **(sim_overrides or {})},
                                persistent=True)
            self._start_process("ik", self.monitoring("end_effector_rate"), persistent=True)
        self.probe = rclpy.create_node("main_job", namespace=NAMESPACE)
        self.data = Recorder(self.probe)
        self.joint_ref_pub = self.probe.create_publisher(JointReference, "reference/joints", STREAM_QOS)
        self.ee_ref_pub = self.probe.create_publisher(PointStamped, "reference/ee", STREAM_QOS)
        if not self.lockstep:
            from std_srvs.srv import SetBool

            from pantograph_msgs.srv import ResetSimulation, StartTrajectory
            from pantograph_control.bringup import DiagnosticsPrinter

            self.reset_client = self.probe.create_client(ResetSimulation, "sim/reset")
            self.enable_client = self.probe.create_client(SetBool, "driver/enable")
            self.start_client = self.probe.create_client(StartTrajectory, "trajectory_generator/start")

            def keep(line: str) -> None:
                self.warnings.append(line)
                print(line, file=sys.stderr, flush=True)

            DiagnosticsPrinter(out=keep, prefix="main_job").attach(self.probe)
        self.bag_recorder = None
        if record:
            from pantograph_control.recorder_node import RecorderNode

            self.bag_recorder = RecorderNode(path=str(out / "bag"))
        self.executor = None
        self.experiment_nodes: list = []
        if self.processes:
            # no node of this process is ever destroyed before the end: one executor for the job
            self.executor = make_executor("events")
            for node in self.persistent_nodes():
                self.executor.add_node(node)
            self.wait_for(lambda: self.reset_client.service_is_ready() and self.enable_client.service_is_ready()
                          and self.data.last_joint_ns > 0, 60.0, "the simulator process")

    def monitoring(self, name: str) -> dict:
        """In lockstep end_effector and controller/state on every tick (the YAML's 100 Hz is for
        monitoring): the tracking errors, step metrics and solve-time statistics read every tick.
        In real time the YAML's rates, so that the stack measured is the stack users run."""
        return {name: 0.0} if self.lockstep else {}

    def solve_budget(self) -> dict:
        """In lockstep the MPC's solves have all the wall time they need (time waits for them: a
        busy machine must not turn solves into LQ fallbacks and change the figures); in real time
        the shipped budget, the MPC period."""
        return {"mpc.time_budget": 10.0} if self.lockstep else {}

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
        """Whether the last tick is at or after ``t`` [s]. In lockstep half a period early counts:
        time is whole ticks, and a sum such as ``t0 + 0.05`` rounds below the tick it means at some
        absolute times (so what happens at it would depend on what ran before)."""
        return self.now >= (t - 0.5 * self.period if self.lockstep else t)

    # ------------------------------------------------------------------ processes
    def _start_process(self, role: str, overrides: dict, persistent: bool = False) -> None:
        import subprocess

        from pantograph_control.bringup import BringupOptions, NodeSpec, node_specs, process_argv

        if role == "open_loop":
            spec = NodeSpec("open_loop", "pantograph_control", "open_loop", "open_loop", None)
        else:
            spec = {s.role: s for s in node_specs(BringupOptions(mode="realtime"))}[role]
            spec.overrides = {k: v for k, v in spec.overrides.items() if k != "mode"}
        spec.overrides.update(overrides)
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        self._proc_count += 1
        log = open(logs / f"{self._proc_count:02d}_{role}.log", "w")
        proc = subprocess.Popen(process_argv(spec, self.params), stdout=log, stderr=subprocess.STDOUT)
        log.close()
        (self.procs if persistent else self.experiment_procs)[role] = proc

    def _check_processes(self) -> None:
        for role, proc in {**self.procs, **self.experiment_procs}.items():
            if proc.poll() is not None:
                raise RuntimeError(f"node process {role} exited with {proc.returncode} (logs in {self.out / 'logs'})")

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
            self._check_processes()
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, what: str, timeout: float = 20.0):
        """A service call, spinning this process's executor until the answer."""
        self.wait_for(client.service_is_ready, timeout, f"service {client.srv_name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"the answer of {client.srv_name} ({what})")
        return future.result()

    # ------------------------------------------------------------------ experiment plumbing
    def reset_plant(self, pose: tuple[float, float]) -> None:
        if self.lockstep:
            self.sim.reset_plant(pose)
            if not self.sim.safety.enable(True):
                raise RuntimeError(f"simulator refused to enable at {plain(pose)}: {self.sim.safety.last_refusal}")
            return
        from std_srvs.srv import SetBool

        from pantograph_msgs.srv import ResetSimulation

        answer = self.call(self.reset_client, ResetSimulation.Request(position=[float(v) for v in pose]), "reset")
        if not answer.success:
            raise RuntimeError(f"sim/reset refused {plain(pose)}: {answer.message}")
        answer = self.call(self.enable_client, SetBool.Request(data=True), "enable")
        if not answer.success:
            raise RuntimeError(f"driver/enable refused at {plain(pose)}: {answer.message}")
        # the experiment starts with the first tick after the enable
        enabled_after = self.data.last_joint_ns
        self.wait_for(lambda: self.data.last_joint_ns > enabled_after, 10.0, "a tick after driver/enable")

    def disable_plant(self) -> None:
        """Real time: motors off at the end of an experiment (before its controller stops, so the
        command watchdog does not trip)."""
        from std_srvs.srv import SetBool

        if not self.lockstep:
            self.call(self.enable_client, SetBool.Request(data=False), "disable")

    def start_nodes(self, experiment: Experiment) -> None:
        if self.processes:
            self._start_experiment_processes(experiment)
            return
        from pantograph_control.controller_node import ControllerNode
        from pantograph_control.observer_node import ObserverNode
        from pantograph_control.open_loop_node import OpenLoopNode

        P = self.P
        if experiment.open_loop is not None:
            nodes = [OpenLoopNode(parameter_overrides=P(use_sim_time=self.lockstep, **self.open_loop_params(experiment)))]
        else:
            params = dict(experiment.controller_params)
            nodes = [
                ObserverNode(cli_args=self.cli, parameter_overrides=P(rate=self.rate, observer=experiment.observer)),
                ControllerNode(cli_args=self.cli, parameter_overrides=P(rate=self.rate,
                                                                         **self.monitoring("state_publish_rate"),
                                                                         **self.solve_budget(),
                                                                         controller=experiment.controller,
                                                                         observer=experiment.observer, **params)),
            ]
        # a fresh executor per experiment: events queued for the previous experiment's nodes die
        # with their executor instead of reaching destroyed nodes
        from pantograph_kinematics.node_support import make_executor

        self.executor = make_executor("events")
        for node in self.persistent_nodes() + nodes:
            self.executor.add_node(node)
        self.experiment_nodes = nodes

    def start_loop(self, experiment: Experiment) -> float:
        """Reset the plant at the experiment's start pose and start its loop; the experiment's t0 [s].

        Lockstep: the first reference is published and delivered to the experiment's controller
        first, while the simulator is held (``hold_lockstep``: no tick, no lockstep repeat of the last
        one can run), then the simulator is released, the plant is reset and its tick goes out. Topics give
        no order between two streams: with the reference published after the reset's tick, the fresh
        controller could take it before or after that tick's estimate, and the experiment started a
        tick earlier or later."""
        if not self.lockstep:
            self.reset_plant(experiment.start_pose)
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

    def _start_experiment_processes(self, experiment: Experiment) -> None:
        ns = "/pantograph/"
        # the previous experiment's node processes gone from the graph first (what they sent has
        # been taken meanwhile), then its controller/state forgotten: the readiness below must be
        # the new controller's answer, not a late one of the old (a fresh controller whose estimates
        # never came ran a whole step at 0 V, seen as "107.8 mm" in processes runs at load 15)
        writers = ("cmd_voltage", "controller/state", "state_estimate")
        self.wait_for(lambda: all(self.probe.count_publishers(ns + t) == 0 for t in writers), 10.0,
                      "the previous experiment's node processes to leave the graph")
        self.data.controller_mode, self.data.controller_stamp = "", 0.0
        started = self.now
        if experiment.open_loop is not None:
            self._start_process("open_loop", self.open_loop_params(experiment))
            ready = lambda: self.probe.count_publishers(ns + "cmd_voltage") >= 1  # noqa: E731
        else:
            self._start_process("observer", {"rate": self.rate, "observer": experiment.observer})
            self._start_process("controller", {"rate": self.rate, **self.monitoring("state_publish_rate"),
                                               "controller": experiment.controller, "observer": experiment.observer,
                                               **experiment.controller_params})
            # the controller answers (0 V, idle) once the observer's estimates reach it
            ready = lambda: self.data.controller_stamp * 1e9 > started * 1e9 + 1  # noqa: E731
        if experiment.uses_generator:
            self._start_process("trajectory_generator", {"rate": self.generator_rate})
            ready_loop = ready
            ready = lambda: ready_loop() and self.start_client.service_is_ready()  # noqa: E731
        self.wait_for(ready, 60.0, f"the node processes of {experiment.name}")

    def stop_nodes(self) -> None:
        if self.processes:
            from pantograph_control.bringup import stop_processes

            stop_processes(self.experiment_procs)
            self.experiment_procs = {}
            return
        if self.executor is not None:
            # the path stops, and a few more ticks let every node take what is still queued for it
            # (the generator's last references, in the ik's subscription): an EventsExecutor only
            # learns of data that arrived while it spins, so the next experiment's executor would
            # deliver them late, and its fresh controller would take the ik's answer as its first
            # reference -- a jump back to this path (seen: 5-7 V and 13-21 mm at the start of the
            # LQ circle, 4 mm at the MPC square's)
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

    def drain(self, timeout: float = 2.0) -> None:
        """Lockstep: hold the simulator (no further tick) and spin until what the last tick set off
        has been delivered: its joint_states and end_effector here, the command answering it at the
        simulator (when the experiment's nodes answer ticks), then two spins with nothing to do.
        A message still in flight when the executor is shut down stays unread in its reader, and a
        reader with a queue (the ik's joint_states, this process's recorder) then lags one message
        behind for the rest of the job: the recorded data of each later experiment lost its last
        ticks, one more per experiment."""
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

    def controller_has_reference(self) -> bool:
        """Whether the experiment's controller has received a reference/joints (lockstep: the
        node's own flag; real time: its controller/state says it runs)."""
        if self.lockstep:
            from pantograph_control.controller_node import ControllerNode

            return any(node.has_reference for node in self.experiment_nodes if isinstance(node, ControllerNode))
        return self.data.controller_mode not in ("", "idle") and self.data.controller_stamp >= self._t0

    def reference_unanswered(self, now: float | None) -> bool:
        """Real time: whether a set-point should go out again at ``now`` [s] because the experiment's
        controller does not run yet (a fresh process may not have matched the publisher when the
        first one went out: volatile QoS loses it); at most every 10 ms. Lockstep: never."""
        if self.lockstep or now is None or self.controller_has_reference():
            return False
        if now - self._last_republish < 0.01:
            return False
        self._last_republish = now
        return True

    _last_republish = 0.0

    def start_path(self, request) -> tuple[bool, str, float]:
        """Start a path on the trajectory generator: a direct call in lockstep, the
        ``trajectory_generator/start`` service in real time (accepted, message, duration [s])."""
        if self.lockstep:
            return self.generator.start(request)
        from pantograph_msgs.msg import PathSpec
        from pantograph_msgs.srv import StartTrajectory

        spec = PathSpec(shape=request.shape, revolutions=float(request.revolutions))
        answer = self.call(self.start_client, StartTrajectory.Request(spec=spec), "start a path")
        return answer.success, answer.message, answer.duration

    def spin_until(self, t_end: float, drive: Callable | None = None, done: Callable | None = None) -> None:
        while not self.reached(t_end) and not (done is not None and done(self)):
            self.executor.spin_once(timeout_sec=0.05)
            if drive is not None:
                drive(self, self.now)
            if self.processes and not self.lockstep:
                self._check_processes()

    def run(self, experiment: Experiment) -> list[Row]:
        """One experiment from the same state whatever ran before (issue 6): the persistent nodes are
        reset (:meth:`reset_persistent_nodes`); in lockstep the experiment's fresh nodes are first
        matched with every node they talk to (:meth:`wait_until_matched`, no tick runs meanwhile),
        then the first reference reaches the controller and the plant is reset (:meth:`start_loop`);
        the experiment starts at that tick. Its data are the messages
        received while it ran (``self.segment``), within its stamps [t0, t1]."""
        if experiment.core is not None:
            return experiment.core()
        self.reset_persistent_nodes()
        self.start_nodes(experiment)  # real time: the nodes first (building a design takes a while)
        since = self.data.mark()
        try:
            if self.lockstep:
                self.wait_until_matched()
            t0 = self._t0 = self.start_loop(experiment)
            self.spin_until(t0 + experiment.duration,
                            drive=(lambda job, now: experiment.drive(job, t0, now=now)) if experiment.drive else None,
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
        """The nodes that live for the whole job back to a fresh node's state: the ik (no path, no
        feed-forward history, decimators restarted) and the trajectory generator (a fresh node once
        it has published; with --processes each path experiment has a generator process of its own). The simulator's plant, its noise and its timing faults restart with
        reset_plant.

        Why a fresh generator: after a path of more than 1000 references (its reference/ee
        writer's history full: the 10 s LQ circle at 200 Hz) the generator's writer, kept, slowed
        the whole process's loop (lockstep: the next experiment's PV step took 36 s of wall time
        instead of 2-4 s, and 19 of its ticks advanced without a command, so its figures changed:
        settling 0.486 -> 0.502 s). A new node removed it; the cause inside Fast DDS is not pinned
        down (the MPC step after 10 s of other experiments is still slow: the lockstep retries keep
        its figures)."""
        if self.ik is not None:
            self.ik.reset()
        if self.generator is not None and self.generator.counters["published"]:
            from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

            self.generator.destroy_node()
            self.generator = TrajectoryGeneratorNode(cli_args=self.cli, parameter_overrides=self.P(
                use_sim_time=self.lockstep, rate=self.generator_rate))

    def wait_until_matched(self, timeout: float = 30.0) -> None:
        """Lockstep: wait (without spinning: no tick runs) until every publisher of this process's
        nodes is matched with every compatible subscription of theirs on its topic, and every
        subscription with every compatible publisher (each side learns of a match on its own). A fresh node's
        endpoints match asynchronously; a reference published before the controller's subscription
        matched was lost, so the step started when a later one came (seen: 16 ticks late after the
        LQ circle, the MPC step's settling 137 -> 160 ms)."""
        from rclpy.qos import QoSCompatibility, qos_check_compatible

        nodes = self.persistent_nodes() + self.experiment_nodes
        subscriptions: dict[str, list] = {}
        for node in nodes:
            for sub in node.subscriptions:
                subscriptions.setdefault(sub.topic_name, []).append(sub.qos_profile)
        expected = []
        for node in nodes:
            for pub in node.publishers:
                n = sum(1 for qos in subscriptions.get(pub.topic_name, ())
                        if qos_check_compatible(pub.qos_profile, qos)[0] != QoSCompatibility.ERROR)
                if n:
                    expected.append((pub, n))
        publishers: dict[str, list] = {}
        for node in nodes:
            for pub in node.publishers:
                publishers.setdefault(pub.topic_name, []).append(pub.qos_profile)
        for node in nodes:
            for sub in node.subscriptions:
                n = sum(1 for qos in publishers.get(sub.topic_name, ())
                        if qos_check_compatible(qos, sub.qos_profile)[0] != QoSCompatibility.ERROR)
                if n:
                    expected.append((sub, n))
        count = lambda endpoint: (endpoint.get_subscription_count() if hasattr(endpoint, "get_subscription_count")  # noqa: E731
                                  else endpoint.get_publisher_count())
        deadline = time.monotonic() + timeout
        while True:
            missing = [f"{e.topic_name} ({count(e)} of {n})" for e, n in expected if count(e) < n]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out after {timeout:.0f} s matching the experiment's topics: "
                                   + ", ".join(missing))
            time.sleep(0.002)

    _t0 = 0.0
    _t1 = 0.0
    segment = Segment()

    # ------------------------------------------------------------------ references
    def stamp(self):
        """The time of the last tick as a message stamp (the stamps of joint_states)."""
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

    def close(self) -> dict:
        import rclpy

        from pantograph_control.bringup import stop_processes

        try:
            self.stop_nodes()
        finally:
            if self.sim is not None:
                self.sim.on_shutdown()
            stop_processes(self.procs)
            if self.processes and self.executor is not None:
                for node in self.persistent_nodes():
                    self.executor.remove_node(node)
                self.executor.shutdown()
                self.executor = None
        counts = {}
        if self.bag_recorder is not None:
            counts = self.bag_recorder.close()
        for node in self.persistent_nodes():
            node.destroy_node()
        rclpy.try_shutdown()
        return counts


def mode_name(mode: str, processes: bool) -> str:
    """``--mode realtime --processes`` is the mode ``processes``."""
    return "processes" if processes and mode == "realtime" else mode


def selected(runs: list[Experiment], only: list[str] | None, skip: list[str] | None,
             no_core: bool = False) -> list[Experiment]:
    """The experiments whose name contains one of ``only`` (all when none) and none of ``skip``,
    in the main job's order."""
    return [e for e in runs if (not only or any(text in e.name for text in only))
            and not any(text in e.name for text in skip or ()) and not (no_core and e.core is not None)]


def run_mode(args: argparse.Namespace, mode: str) -> int:
    """One mode in this process: the table, results.json, the bag and figures in ``args.out``."""
    import shutil

    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    from pantograph_control.bringup import default_params_file

    params_file = default_params_file()
    bar_length = bar_length_in(params_file)
    runs = selected(experiments(bar_length=bar_length), args.only, args.skip, args.no_core)
    started = time.monotonic()
    load_start = os.getloadavg()
    job = MainJob(args.out, rate=args.rate, record=not args.no_bag, mode=mode)
    rows: list[Row] = []
    spans = []
    failures: list[str] = []
    try:
        for k, experiment in enumerate(runs, 1):
            t_wall = time.monotonic()
            print(f"[{k}/{len(runs)}] {experiment.name} (report {experiment.section}, {mode}) ...", end="", flush=True)
            try:
                new_rows = job.run(experiment)
            except (RuntimeError, ValueError) as exc:
                if mode == "lockstep":
                    raise
                # real time: an experiment the loop lost (a refused path, a node that did not
                # come up, data its measurement cannot use: an identification whose square wave
                # never reached the plant) is reported and the job goes on; its rows are missing
                print(f" FAILED: {exc}", flush=True)
                job.warnings.append(f"main_job: experiment {experiment.name} failed: {exc}")
                failures.append(experiment.name)
                continue
            for row in new_rows:
                row.mode_independent = experiment.core is not None
            rows += new_rows
            if experiment.core is None:
                spans.append((experiment.name, job._t0, job._t1, job.segment))
            print(f" {time.monotonic() - t_wall:.1f} s", flush=True)
    finally:
        counts = job.close()
    print()
    print(bar_length_note(bar_length, params_file))
    print(format_table(rows))
    figures = write_figures(job, spans, args.out / "figures")
    simulated = sum(t1 - t0 for _, t0, t1, _ in spans)
    summary = {"mode": mode, "rate": args.rate, "bar_length_m": bar_length, "rows": [asdict(r) for r in rows],
               "bag": str(args.out / "bag") if not args.no_bag else None,
               "bag_counts": counts, "figures": [str(p) for p in figures],
               "wall_time_s": time.monotonic() - started, "experiment_time_s": simulated,
               "load_start": list(load_start), "load_end": list(os.getloadavg()),
               "diagnostics_warnings": job.warnings,
               "failed_experiments": failures,
               "windows": [{"experiment": name, "t0": t0, "t1": t1} for name, t0, t1, _ in spans]}
    (args.out / "results.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"\n{mode}: {simulated:.1f} s of experiments in {summary['wall_time_s']:.1f} s wall; "
          f"bag {summary['bag']} ({sum(counts.values()) if counts else 0} messages); "
          f"{len(figures)} figures in {args.out / 'figures'}; load {'/'.join(f'{v:.2f}' for v in os.getloadavg())}")
    if job.warnings:
        print(f"{len(job.warnings)} WARN/ERROR line(s) from /diagnostics (results.json: diagnostics_warnings)")
    failed = [r for r in rows if r.passed is False]
    if failed:
        print(f"{len(failed)} result(s) outside the report's spec", file=sys.stderr)
    return 0


def run_modes(args: argparse.Namespace, modes: list[str], argv: list[str]) -> int:
    """Each mode in a child process of its own (own ROS_DOMAIN_ID from ``--domain-ids``, else this
    one's), its results in ``OUT/<mode>``; then one table over all of them in ``OUT/results.json``."""
    import shutil
    import subprocess

    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    domains = [int(d) for d in args.domain_ids.split(",")] if args.domain_ids else []
    if domains and len(domains) != len(modes):
        raise SystemExit(f"--domain-ids needs one id per mode ({len(modes)}), got {args.domain_ids}")
    passthrough = []
    for flag in ("only", "skip"):
        for text in getattr(args, flag) or ():
            passthrough += [f"--{flag}", text]
    passthrough += ["--rate", str(args.rate)] + (["--no-bag"] if args.no_bag else [])
    results: dict[str, dict] = {}
    codes = {}
    for k, mode in enumerate(modes):
        driver_mode, processes = MODES[mode]
        child = [sys.executable, "-m", "pantograph_control.main_job", "--mode", driver_mode,
                 *(["--processes"] if processes else []), "--out", str(args.out / mode), *passthrough] + (["--no-core"] if k > 0 or args.no_core else [])
        env = dict(os.environ)
        if domains:
            env["ROS_DOMAIN_ID"] = str(domains[k])
        print(f"=== main job, mode {mode} (ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0')}, load "
              f"{'/'.join(f'{v:.2f}' for v in os.getloadavg())}) ===", flush=True)
        codes[mode] = subprocess.call(child, env=env)
        path = args.out / mode / "results.json"
        if path.is_file():
            results[mode] = json.loads(path.read_text())
        else:
            print(f"mode {mode}: no results (exit code {codes[mode]})", file=sys.stderr)
    print()
    print(combined_table(results))
    print()
    for mode, r in results.items():
        print(f"- {mode}: {r['experiment_time_s']:.1f} s of experiments in {r['wall_time_s']:.1f} s wall, load "
              f"{'/'.join(f'{v:.2f}' for v in r['load_start'])} at start, "
              f"{'/'.join(f'{v:.2f}' for v in r['load_end'])} at the end; "
              f"{len(r['diagnostics_warnings'])} WARN/ERROR diagnostics lines")
    (args.out / "results.json").write_text(json.dumps({"modes": results, "exit_codes": codes}, indent=2, default=str))
    return 0 if all(c == 0 for c in codes.values()) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="main_job", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"), help="output folder (replaced)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (deterministic, default) or realtime (the simulator on its timer)")
    parser.add_argument("--processes", action="store_true", help="with --mode realtime: one process per node")
    parser.add_argument("--modes", help="several modes in one run, comma-separated, of " + ", ".join(MODES)
                        + ": one table with a column per mode and the ratios to lockstep; OUT/<mode>/ each")
    parser.add_argument("--domain-ids", help="with --modes: the ROS_DOMAIN_ID of each mode's run, comma-separated")
    parser.add_argument("--only", action="append", metavar="TEXT",
                        help="run only experiments whose name contains this text (repeatable: any of them)")
    parser.add_argument("--skip", action="append", metavar="TEXT",
                        help="skip experiments whose name contains this text (repeatable)")
    parser.add_argument("--no-bag", action="store_true", help="do not record a bag")
    parser.add_argument("--no-core", action="store_true", help="skip the pure-core experiments (mode independent)")
    args = parser.parse_args(argv)
    if args.processes and args.mode != "realtime":
        parser.error("--processes needs --mode realtime (lockstep runs in one process)")
    if args.modes:
        modes = [m for m in args.modes.split(",") if m]
        unknown = [m for m in modes if m not in MODES]
        if unknown or not modes:
            parser.error(f"unknown mode(s) {unknown}; choose from {', '.join(MODES)}")
        return run_modes(args, modes, argv or [])
    return run_mode(args, mode_name(args.mode, args.processes))


if __name__ == "__main__":
    sys.exit(main())
