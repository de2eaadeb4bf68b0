"""controller node: reference/preview is subscribed only once an MPC (set_preview) takes charge.

Deserialising the 20-point preview costs more than a linear controller's tick, for nothing with
the linear controllers.  Needs rclpy and the message packages (source scripts/env.sh).
"""
import time

import rclpy
import rclpy.executors
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pantograph_control.controller_node import ControllerNode

PREVIEW = "/pantograph/reference/preview"



def preview_subscribed(node) -> bool:
    return any(s.topic_name == PREVIEW for s in node.subscriptions)


def switch(node, controller: str) -> None:
    """Set the parameter (design built and checked) and apply it as the next estimate would."""
    result = node.set_parameters([Parameter("controller", value=controller)])[0]
    assert result.successful, result.reason
    node._switch((0.0, 0.0), (0.0, 0.0))


def test_preview_subscription_follows_the_controller_in_charge(context):
    node = ControllerNode(context=context)
    try:
        assert node.controller.name == "state_feedback_lq"
        assert not preview_subscribed(node)
        switch(node, "mpc")
        assert hasattr(node.controller, "set_preview") and preview_subscribed(node)
        # the preview reaches the MPC through the new subscription
        pub_node = rclpy.create_node("preview_probe", namespace="/pantograph", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(pub_node)
        pub = pub_node.create_publisher(JointTrajectory, "reference/preview", 10)
        msg = JointTrajectory(points=[JointTrajectoryPoint(positions=[0.01 * i, -0.01 * i])
                                      for i in range(20)])
        for i, p in enumerate(msg.points):
            p.time_from_start.nanosec = 5_000_000 * (i + 1)
        deadline = time.monotonic() + 20.0
        while node.preview is None and time.monotonic() < deadline:
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert node.preview is not None, "the MPC's preview subscription received nothing"
        executor.remove_node(pub_node)
        executor.remove_node(node)
        pub_node.destroy_node()
        switch(node, "pv")
        # kept after a switch away from the MPC (destroying it under the EventsExecutor is risky:
        # rclpy issue 1644); the PV controller ignores the previews
        assert not hasattr(node.controller, "set_preview") and preview_subscribed(node)
        switch(node, "mpc")
        assert preview_subscribed(node)
        assert sum(s.topic_name == PREVIEW for s in node.subscriptions) == 1
    finally:
        node.destroy_node()


def test_mpc_at_start_up_subscribes_the_preview(context):
    node = ControllerNode(context=context,
                          parameter_overrides=[Parameter("controller", value="mpc")])
    try:
        assert hasattr(node.controller, "set_preview") and preview_subscribed(node)
    finally:
        node.destroy_node()
