"""pantograph_control: model analysis, controller/observer design and runtime cores (no ROS here).

Pure-Python core (report sections 4.3, 4.5, 5, 6; DESIGN section 5):

* :mod:`.model` - the servo model G(s) = K e^{-ds} / (s (tau s + 1)), state space, Pade,
  discretisation;
* :mod:`.loop_analysis` - margins, the 4.5.4 parameter sweep, closed loops, S and T;
* :mod:`.joint_designs` - P, PV, state feedback (pole placement, LQ), Luenberger and Kalman gains,
  on the light numerics of :mod:`.design_numerics`;
* :mod:`.observers` / :mod:`.controllers` - discrete runtime cores for both joints, factories;
* :mod:`.metrics` - step and tracking metrics; :mod:`.design_cli` - the ``design`` command;
* :mod:`.bag_analysis` - the metrics and figures of a recorded bag, the ``analyze`` command.

Node modules (ROS) live in their own modules and are not imported here.
"""
__all__ = ["DesignError", "ServoModel"]


def __getattr__(name: str):
    # lazy: python-control and scipy.signal cost seconds to import, which every node of this
    # package (recorder, open_loop) would pay at start-up otherwise
    if name == "DesignError":
        from .joint_designs import DesignError

        return DesignError
    if name == "ServoModel":
        from .model import ServoModel

        return ServoModel
    raise AttributeError(f"module 'pantograph_control' has no attribute {name!r}")
