"""Trajectory.position_xy (one sample in Python floats) equals the vectorised sampling."""


import numpy as np
import pytest

from pantograph_kinematics import paths
from pantograph_kinematics.paths import PathLimits, _Parametric

C = np.array(paths.default_center())


def trajectories():
    lim = PathLimits(max_velocity=0.1, max_acceleration=1.0)
    jerk = PathLimits(max_velocity=0.1, max_acceleration=1.0, max_jerk=30.0)
    square_blend = paths.square(stop_at_corners=False, laps=2)
    timed = paths.from_timed_points(
        [10.0, 10.5, 11.0, 11.6, 12.0],
        C + np.array([(0.0, 0.0), (0.008, -0.004), (0.01, 0.006), (-0.004, 0.008), (0.0, 0.0)]),
    )
    return {
        "circle": paths.circle(revolutions=2.0),
        "circle clockwise, start angle": paths.circle(
            C, 0.015, 1.0, 1.5, lim, start_angle=0.7, clockwise=True
        ),
        "circle, jerk limited": paths.circle(C, 0.02, 1.25, 1.0, jerk),
        "lissajous": paths.lissajous(),
        "lissajous (2, 3), phase": paths.lissajous(C, 0.02, 0.01, (2, 3), 0.4, 0.8, 1.0),
        "square, stops": paths.square(),
        "square, blended corners": square_blend,
        "polyline, blended": paths.polyline(
            C + np.array([(0, 0), (0.01, 0), (0.01, 0.01), (0.0, 0.0)]), lim, False
        ),
        "point to point": paths.point_to_point(C, C + (0.02, -0.01)),
        "point to point, jerk limited": paths.point_to_point(C, C + (0.02, -0.01), jerk),
        "timed spline": timed,
        "concatenated": paths.concatenate(
            [paths.point_to_point(C + (0.02, 0.0), C), paths.circle(C + (-0.02, 0.0))]
        ),
        "with approach": paths.with_approach(C + (0.01, 0.01), paths.circle()),
        "hold": paths.hold(C),
    }


TRAJECTORIES = trajectories()


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_position_xy_equals_the_vectorised_path_to_1e_12(name):
    tr = TRAJECTORIES[name]
    boundaries = np.asarray(tr._starts, float)
    times = np.concatenate([
        np.linspace(-0.2, tr.duration + 0.2, 4001),
        boundaries, boundaries - 1e-9, boundaries + 1e-9,  # segment boundaries and next to them
        [0.0, tr.duration, np.nextafter(tr.duration, 0.0), -1e-12, tr.duration + 5.0],
        np.random.default_rng(7).uniform(0.0, max(tr.duration, 1e-3), 2000),
    ])
    vectorised = tr.sample_many(times).xy
    scalar = np.array([tr.position_xy(t) for t in times.tolist()])
    assert np.max(np.abs(scalar - vectorised)) <= 1e-12
    # position(): the same as an array
    for t in times[::97].tolist():
        p = tr.position(t)
        assert isinstance(p, np.ndarray) and p.shape == (2,)
        np.testing.assert_array_equal(p, tr.position_xy(t))


def test_position_xy_returns_python_floats_and_holds_the_end_points():
    tr = TRAJECTORIES["square, blended corners"]
    for t in (-1.0, 0.3, tr.duration, tr.duration + 1.0):
        x, y = tr.position_xy(t)
        assert type(x) is float and type(y) is float
    assert tr.position_xy(-3.0) == tuple(tr.start.tolist())
    assert tr.position_xy(tr.duration + 3.0) == tuple(tr.end.tolist())
    assert tr.position_xy(0.0) == pytest.approx(tuple(tr.start.tolist()), abs=1e-15)


def test_position_xy_accepts_numpy_and_int_times_like_sample():
    tr = TRAJECTORIES["circle"]
    for t in (np.float64(1.25), np.int64(2), 3):
        np.testing.assert_allclose(tr.position_xy(t), tr.sample(float(t)).xy, atol=1e-12)


def test_parametric_curve_without_a_scalar_formula_falls_back_to_the_array_one():
    def f(s):
        return np.stack([0.15 + 0.01 * np.cos(s), 0.15 + 0.02 * np.sin(s)], axis=-1)

    curve = _Parametric(f, f, f)
    for s in (0.0, 0.3, 2.0):
        x, y = curve.point(s)
        assert type(x) is float
        np.testing.assert_allclose((x, y), f(np.array([s]))[0], atol=0)


def test_the_stored_samples_agree_with_position_xy():
    tr = TRAJECTORIES["lissajous"]
    scalar = np.array([tr.position_xy(t) for t in tr.t.tolist()])
    assert np.max(np.abs(scalar - tr.xy)) <= 1e-12
