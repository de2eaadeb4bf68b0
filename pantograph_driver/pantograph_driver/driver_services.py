"""The servo driver node's services: a mixin of ``driver_node.ServoDriverNode``.

``driver/enable`` (SetBool: true enables the safety layer, false acknowledges a latch and
disables; refused while the sign check disagreed), ``driver/estop`` (Trigger: e-stop latched,
0 V at once) and ``driver/zero_encoders`` (Trigger: the current pose reads (0, 0) rad). The
node's ``safety`` (:class:`~pantograph_driver.safety.SafetyLayer`), ``io``
(:class:`~pantograph_driver.servo_io.ServoIO`) and ``velocity`` are the mixin's state.
"""
from __future__ import annotations

from std_srvs.srv import SetBool, Trigger

from .backend import BackendError


class DriverServices:
    """The service callbacks of the driver node (created by the node's constructor)."""

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data and self._sign_refusal:
            response.success = False
            response.message = f"refused: {self._sign_refusal}"
            return response
        response.success = self.safety.enable(bool(request.data))
        if response.success:
            # the first enable call after a fault (the acknowledgement) re-arms the card watchdog
            try:
                self.io.rearm_if_needed()
            except BackendError as exc:
                if request.data:
                    self.io.failed(exc)
                    response.success = False
                    response.message = f"refused: re-arming the card watchdog failed: {exc}"
                else:  # acknowledged (DISABLED, 0 V); enable true will try again and refuse
                    self.get_logger().error("acknowledged, but re-arming the card watchdog "
                                            f"failed: {exc}")
                    response.message = ("safety state DISABLED; re-arming the card watchdog "
                                        f"failed: {exc}")
                return response
        response.message = (f"safety state {self.safety.state.name}" if response.success
                            else f"refused: {self.safety.last_refusal}")
        return response

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.safety.estop("e-stop requested on driver/estop")
        self.io.zero_volts()
        response.success = True
        response.message = "ESTOPPED: 0 V; acknowledge with driver/enable false, then enable true"
        return response

    def _on_zero_encoders(self, request: Trigger.Request,
                          response: Trigger.Response) -> Trigger.Response:
        refusal = self.io.zero_encoders()
        if refusal is not None:
            response.success, response.message = False, refusal
            return response
        self.velocity.forget_pose()
        response.success = True
        response.message = "encoders zeroed: the current pose reads (0, 0) rad"
        return response


__all__ = ["DriverServices"]
