"""The main job names the bar length its experiments assume (issue: the Quanser path, item 8).

L_b is not in the report: 0.1524 m (6 in) is the smallest half-inch value that puts the report's
three test points of 5.4 in the safe set; a public Simscape model of this Quanser robot, built from
its CAD, has 0.127 m (5 in), with which (5.5, 2) in violates alpha_min. The main job reads L_b from
the params file every node reads, aims its IK targets with it and prints it with the table.
"""
import pathlib

import numpy as np
import pytest

from pantograph_control.bringup import default_params_file
from pantograph_control.experiments import experiments
from pantograph_control.main_job import bar_length_in, bar_length_note
from pantograph_kinematics.kinematics import Linkage, inches_to_m, inverse_kinematics
from pantograph_kinematics.workspace import Workspace


def test_the_shipped_params_file_assumes_six_inches():
    params = default_params_file()
    assert bar_length_in(params) == pytest.approx(0.1524)
    note = bar_length_note(0.1524, params)
    assert "0.1524 m" in note and "6.00 in" in note and params.name in note


def test_bar_length_is_read_from_the_params_file(tmp_path: pathlib.Path):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    bar_length: 0.127\n")
    assert bar_length_in(params) == pytest.approx(0.127)
    params.write_text("/pantograph/driver:\n  ros__parameters:\n    rate: 500.0\n")
    assert bar_length_in(params) == pytest.approx(0.1524)  # not set: the stack's default


def test_experiments_name_and_aim_with_the_bar_length_they_are_given():
    """The default reproduces the report's numbers unchanged; another L_b moves the IK targets."""
    default = experiments()
    aimed = [e for e in default if e.uses_generator or e.target is not None]
    assert len(aimed) >= 13 and all(e.bar_length == pytest.approx(0.1524) for e in aimed)
    five = {e.name: e for e in experiments(bar_length=0.127)}
    assert [e.name for e in default] == list(five)  # same rows, same table
    x, y = inches_to_m(3.0), inches_to_m(3.0)
    for e in default:
        if e.target is None:
            continue
        assert five[e.name].bar_length == pytest.approx(0.127)
        assert not np.allclose(e.target, five[e.name].target)
    point = next(e for e in default if e.name.startswith("EE point (3.0, 3.0)"))
    np.testing.assert_allclose(point.target, inverse_kinematics(x, y, Linkage(bar_length=0.1524)))


def test_with_five_inch_bars_the_reports_first_test_point_leaves_the_safe_set():
    """Why the default is 6 in, and why a real robot's L_b must be measured (README)."""
    x, y = inches_to_m(5.5), inches_to_m(2.0)
    assert Workspace(Linkage(bar_length=0.1524)).check_point(x, y) == []
    violated = [v.message for v in Workspace(Linkage(bar_length=0.127)).check_point(x, y)]
    assert any("alpha" in m for m in violated), violated
