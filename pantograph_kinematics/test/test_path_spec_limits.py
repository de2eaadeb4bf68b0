"""build_trajectory refuses, before sampling anything.

Requests too long to sample and values far beyond the workspace or the motors, naming the field
(issue 9, RELIABILITY.md bugs 9 and 10).
"""
import pytest

from pantograph_kinematics.kinematics import Linkage
from pantograph_kinematics.path_spec import MAX_SAMPLES, PathRequest, build_trajectory
from pantograph_kinematics.paths import PathLimits
from pantograph_kinematics.workspace import Workspace

WS = Workspace(Linkage())
START = (0.1524, 0.1524)
LIMITS = PathLimits(0.1, 1.0)


def build(**fields):
    return build_trajectory(PathRequest(**fields), START, WS, LIMITS, 0.005)


@pytest.mark.parametrize("fields, word", [
    (dict(shape="circle", revolutions=1e6), "revolutions"),
    (dict(shape="circle", angular_rate=1e-12), "angular_rate"),
    (dict(shape="lissajous", revolutions=1e7), "revolutions"),
    (dict(shape="point", waypoints=[(0.16, 0.15)], max_velocity=1e-300), "max_velocity"),
    (dict(shape="path", path_times=[0.0, 3e8], path_xy=[START, (0.16, 0.15)]), "stamps"),
])
def test_too_long_to_sample_is_refused_naming_the_cause(fields, word):
    with pytest.raises(ValueError, match="too long") as info:
        build(**fields)
    assert word in str(info.value) and str(MAX_SAMPLES) in str(info.value)


@pytest.mark.parametrize("fields, word", [
    (dict(shape="point", waypoints=[(1e300, 0.15)]), "waypoint"),
    (dict(shape="circle", center=(0.15, 1e300)), "center"),
    (dict(shape="circle", size=1e300), "size"),
    (dict(shape="circle", max_velocity=1e300), "max_velocity"),
    (dict(shape="circle", max_acceleration=1e300), "max_acceleration"),
])
def test_huge_values_are_refused_naming_the_field(fields, word):
    with pytest.raises(ValueError, match=word):
        build(**fields)


def test_a_long_but_sampleable_circle_is_built():
    trajectory = build(shape="circle", revolutions=30.0)  # 150 s, 30 000 samples
    assert trajectory.duration > 150.0
