"""The controller node's link to the observer node: one source of truth for which observer runs.

A change of the controller's ``observer`` asks the observer node to switch (over its
``set_parameters`` service; refused there, the controller goes back to the one it runs), and a
change of the observer node's ``observer`` (seen on /parameter_events) redesigns the controller
for it. :class:`ObserverLink` is a mixin of
:class:`~pantograph_control.controller_node.ControllerNode` (it uses the node's
``_observer_client``, ``_observer_fqn`` and ``_following_observer``).
"""
from __future__ import annotations

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from . import plugins
from .configuration import observer_in_parameter_event
from .joint_designs import DesignError


class ObserverLink:
    """The observer-following half of the controller node (module docstring)."""

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """Follow the observer node's switch of its observer.

        Follow the observer node's switch of its observer (``ros2 param set`` on it, or our
        request): the controller's design follows it (one source of truth for which observer runs).
        """
        observer = observer_in_parameter_event(event, self._observer_fqn)
        if observer is None or observer == self.get_parameter("observer").value:
            return
        self._following_observer = True
        try:
            result = self.set_parameters([rclpy_parameter("observer", observer)])[0]
        finally:
            self._following_observer = False
        if result.successful:
            self.get_logger().info(f"the observer node runs {observer}: controller redesigned for "
                                   f"it")
        else:
            self.get_logger().error(f"the observer node runs {observer}, but the controller "
                                    f"cannot be designed for it "
                                    f"(it stays designed for "
                                    f"{self.get_parameter('observer').value}): {result.reason}")

    def _request_observer(self, observer: str, params: dict, previous: str | None = None) -> None:
        """Ask the observer node (asynchronously) to switch.

        Its own validation has the last word (refused, and ``previous`` given: the controller goes
        back to ``previous``).
        """
        try:
            prefix = plugins.observer_plugin(observer).prefix
        except DesignError:
            prefix = observer
        request = SetParameters.Request()
        request.parameters = [parameter_msg("observer", observer)] + [
            parameter_msg(f"{prefix}.{key}", value) for key, value in params.items()]
        if not self._observer_client.service_is_ready():
            self.get_logger().warning("observer node not reachable: its observer was not switched")
            return
        future = self._observer_client.call_async(request)
        future.add_done_callback(lambda done: self._observer_switched(done, previous))

    def _observer_switched(self, future, previous: str | None = None) -> None:
        results = future.result().results if future.result() else []
        refused = [r.reason for r in results if not r.successful]
        if refused:
            back = f"; the controller goes back to {previous}" if previous else ""
            self.get_logger().error(
                f"observer node refused the switch: {'; '.join(refused)}{back}")
            if previous:
                self._following_observer = True
                try:
                    self.set_parameters([rclpy_parameter("observer", previous)])
                finally:
                    self._following_observer = False


def rclpy_parameter(name: str, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


def parameter_msg(name: str, value) -> ParameterMsg:
    """Return an rcl_interfaces Parameter message for a string, number or list of numbers."""
    pv = ParameterValue()
    if isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, (list, tuple)):
        pv.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        pv.double_array_value = [float(v) for v in value]
    else:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    return ParameterMsg(name=name, value=pv)
