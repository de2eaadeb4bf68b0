"""analysis.delay_margin (numpy, exact delay) against python-control's margins.

The margins of the design report's loops with the delay as a 2nd-order Pade
(design_cli._combo_loop), and its meaning: that much more delay brings the loop to the stability
limit.
"""
import math

import numpy as np
import pytest

from pantograph_control import loop_analysis as analysis, joint_designs as design, design_cli
from pantograph_control.configuration import (LoopSettings, build_linear_controller,
                                              loop_delay_margin)
from pantograph_control.model import ServoModel

COMBOS = [("pv", "derivative"), ("state_feedback_place", "derivative"),
          ("state_feedback_lq", "derivative"),
          ("state_feedback_place", "luenberger"), ("state_feedback_lq", "luenberger"),
          ("state_feedback_place", "kalman"), ("state_feedback_lq", "kalman")]


@pytest.mark.parametrize("controller, observer", COMBOS)
def test_phase_margin_with_the_loop_delay_matches_the_design_report(controller, observer):
    model = ServoModel()
    settings = LoopSettings(controller=controller, observer=observer, delay_compensation=False)
    ours = loop_delay_margin(build_linear_controller(settings), settings)
    pv = design.design_pv(0.3, 0.2, model, filter_cutoff=50.0)
    reference = analysis.margins(design_cli._combo_loop(controller, observer, model, 1000.0, pv,
                                                        50.0, True))
    assert ours.phase_margin == pytest.approx(reference.phase_margin, abs=1.0)
    assert ours.crossover == pytest.approx(reference.w_phase_margin, rel=0.02)


def test_the_delay_margin_is_the_delay_that_closes_the_phase_margin():
    model = ServoModel()
    settings = LoopSettings(controller="state_feedback_place", observer="luenberger",
                            delay_compensation=False)
    controller = build_linear_controller(settings)
    dm = loop_delay_margin(controller, settings)
    assert (dm.phase_margin == pytest.approx(19.1, abs=0.3)
            and dm.crossover == pytest.approx(54.0, abs=1.0))
    gain = design.design_luenberger_place(model=model).gain
    comp = lambda w: analysis.observer_compensator_response(  # noqa: E731
        w, model, controller.kx[0], float(controller.ki[0]), gain)
    at_limit = analysis.delay_margin(comp, model, model.delay + 0.001 + dm.delay_margin)
    assert abs(at_limit.phase_margin) < 0.5
    assert math.isinf(analysis.delay_margin(lambda w: np.zeros(len(w), complex), model,
                                            0.01).delay_margin)
