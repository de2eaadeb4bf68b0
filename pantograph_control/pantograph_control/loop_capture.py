"""In-memory copies of the loop topics that the main job measures its experiments on.

The topics joint_states, controller/state, end_effector, reference/ee, copied next to the rosbag
recorder.

Times in s (message stamps), angles in rad, voltages in V, positions in m.
"""
from __future__ import annotations

from pantograph_control.experiments import Segment, window


class Recorder:
    """In-memory copies of the loop topics (for the metrics), next to the rosbag recorder.

    Also the newest joint_states stamp (the time of the real-time modes) and the newest
    controller/state mode (whether the experiment's controller has a reference).
    """

    def __init__(self, node) -> None:
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState

        from pantograph_msgs.msg import ControllerState
        from pantograph_common.loop_codec import decode_joint_state
        from pantograph_common.monitor_codec import decode_controller_state, decode_point_stamped
        from pantograph_common.node_support import DEFAULT_QOS, LOOP_QOS

        self.joint: list[tuple] = []
        self.state: list[tuple] = []
        self.ee: list[tuple] = []
        self.ref_ee: list[tuple] = []
        self.last_joint_ns = 0  # stamp of the newest joint_states [ns]
        self.controller_mode = ""  # mode of the newest controller/state
        self.controller_stamp = 0.0  # its stamp [s]

        def seconds(ns: int) -> float:  # as sec + nanosec * 1e-9 of the message's stamp
            sec, nanosec = divmod(ns, 1_000_000_000)
            return sec + nanosec * 1e-9

        def on_joint(raw: bytes) -> None:
            ns, position, _velocity, effort = decode_joint_state(raw)
            if ns > self.last_joint_ns:
                self.last_joint_ns = ns
            self.joint.append((ns * 1e-9, *position, *effort))

        def on_state(raw: bytes) -> None:
            m = decode_controller_state(raw)
            t = seconds(m.stamp_ns)
            self.controller_mode, self.controller_stamp = m.mode, t
            self.state.append((t, *m.reference, *m.position, *m.command, m.solve_time))

        def points(into: list):
            def on_point(raw: bytes) -> None:
                ns, x, y, _z = decode_point_stamped(raw)
                into.append((seconds(ns), x, y))
            return on_point

        # raw, decoded by loop_codec / monitor_codec
        node.create_subscription(JointState, "joint_states", on_joint, LOOP_QOS, raw=True)
        node.create_subscription(ControllerState, "controller/state", on_state, LOOP_QOS,
                                 raw=True)
        node.create_subscription(PointStamped, "end_effector", points(self.ee), DEFAULT_QOS,
                                 raw=True)
        node.create_subscription(PointStamped, "reference/ee", points(self.ref_ee), DEFAULT_QOS,
                                 raw=True)

    STREAMS = ("joint", "state", "ee", "ref_ee")

    def mark(self) -> dict[str, int]:
        """How many messages each stream holds now: where an experiment's data begin or end."""
        return {name: len(getattr(self, name)) for name in self.STREAMS}

    def segment(self, since: dict[str, int], until: dict[str, int] | None = None) -> Segment:
        """Return the messages received between two marks, as a :class:`Segment`.

        ``until`` None: up to now.
        """
        until = until or self.mark()
        return Segment(**{name: getattr(self, name)[since[name]:until[name]]
                          for name in self.STREAMS})

    window = staticmethod(window)


__all__ = ["Recorder"]
