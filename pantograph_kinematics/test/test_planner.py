"""The job planner (issue 17 item 2).

Voltage bound along the plan, cycle time against the plan's own lower bound, exact stops and
blends, feed bound, the trajectory it hands to the stack, and the contour-error helper (item 4).
Pure core, no ROS.
"""

import math
import pathlib

import numpy as np
import pytest

from pantograph_common.model import JointModel, PlantModel
from pantograph_kinematics.job import (
    BLEND, EXACT_PATH, EXACT_STOP, Arc, Blend, Dwell, Job, JobError, Line, Source, ToolEvent,
    make_arc,
)
from pantograph_kinematics.job_input import load_placed_job
from pantograph_kinematics.plan_evaluation import ContourMeasure
from pantograph_kinematics.planner import contour_error, joint_voltages, plan_job

JOBS = sorted((pathlib.Path(__file__).resolve().parents[1] / "jobs").glob("*"))
#: |u| may exceed the planned bound between grid nodes by this much (V): the plan holds the bound
#: at both ends, a quarter and the middle of every constant-s'' interval; in between, s' and the
#: joint derivatives change over at most 0.5 mm (measured: <= 0.003 V on these jobs).
U_TOL = 0.01
MODEL = PlantModel()


def _dense_times(plan, n=60000):
    return np.unique(np.concatenate([np.linspace(0.0, plan.cycle_time, n), plan.t[:-1] + 1e-12]))


def _u_max(plan, model=MODEL):
    t = _dense_times(plan)
    f = [j.dead_zone for j in model.joints]
    return max(
        np.max(np.abs(joint_voltages(plan, t, model, friction_level=lv))) for lv in (f, [0.0, 0.0])
    )


@pytest.fixture(scope="module")
def shipped():
    return {
        p.name: (load_placed_job(str(p)).job, plan_job(load_placed_job(str(p)).job)) for p in JOBS
    }


def test_shipped_jobs_exist():
    assert {p.suffix for p in JOBS} >= {".ngc", ".svg", ".dxf"}


@pytest.mark.parametrize("name", [p.name for p in JOBS])
def test_voltage_bound_on_shipped_jobs(shipped, name):
    job, plan = shipped[name]
    assert plan.voltage_bound == pytest.approx(MODEL.joints[0].voltage_limit - 2.0)
    assert _u_max(plan) <= plan.voltage_bound + U_TOL


@pytest.mark.parametrize("name", [p.name for p in JOBS])
def test_cycle_time_within_10_percent_of_own_lower_bound(shipped, name):
    _, plan = shipped[name]
    # the bound is <= the cycle time up to rounding (a feed-limited plan runs along the envelope)
    assert 0.0 < plan.lower_bound <= plan.cycle_time * (1 + 1e-9)
    assert plan.cycle_time <= 1.10 * plan.lower_bound


@pytest.mark.parametrize("name", [p.name for p in JOBS])
def test_trajectory_follows_programmed_path(shipped, name):
    job, plan = shipped[name]
    tr = plan.trajectory
    assert tr.duration == pytest.approx(plan.cycle_time)
    t = np.linspace(0.0, tr.duration, 20000)
    xy = tr.sample_many(t).xy
    tol = max(plan.corner_deviation, 0.0) + 1e-6
    assert np.max(contour_error(xy, job)) <= tol
    np.testing.assert_allclose(tr.start, job.motions[0].start, atol=1e-9)
    np.testing.assert_allclose(tr.end, job.end, atol=1e-9)
    # rest at tool events, at the start and the end
    for ev in plan.events:
        v = tr.sample(ev.t).xy_velocity
        assert np.hypot(*v) <= 1e-9, ev
    # source intervals in time order, covering the motions
    starts = [iv.t_start for iv in plan.intervals]
    assert starts == sorted(starts)
    assert plan.intervals[0].t_start == 0.0 or plan.events
    mid = 0.5 * (plan.intervals[0].t_start + plan.intervals[0].t_end)
    assert plan.source_at(mid).item == plan.intervals[0].item


def test_feed_is_an_upper_bound_and_override_replans(shipped):
    job, plan = shipped["star.ngc"]
    feeds = [m.feed for m in job.motions if not m.rapid]
    smp = plan.trajectory.sample_many(np.linspace(0, plan.cycle_time, 20000))
    assert np.max(np.hypot(*smp.xy_velocity.T)) <= max(feeds) * (1 + 1e-9)
    fast = plan_job(job, feed_override=1.5)
    slow = plan_job(job, feed_override=0.5)
    assert fast.cycle_time < plan.cycle_time < slow.cycle_time
    assert np.max(fast.sd) <= 1.5 * max(feeds) * (1 + 1e-9)
    assert np.max(fast.sd) > 1.01 * max(feeds)
    assert _u_max(fast) <= fast.voltage_bound + U_TOL


def test_exact_stop_at_g61_corners(shipped):
    job, plan = shipped["arcs.ngc"]
    tr = plan.trajectory
    # every motion ends at rest: the speed at the end of each motion's time interval is zero
    assert len(plan.intervals) == len(job.motions)
    for iv in plan.intervals:
        assert np.hypot(*tr.sample(iv.t_end - 1e-9).xy_velocity) <= 1e-3, iv.source
        assert np.hypot(*tr.sample(iv.t_start).xy_velocity) <= 1e-9, iv.source
        np.testing.assert_allclose(tr.sample(iv.t_end).xy, job.items[iv.item].end, atol=1e-9)


def _polyline_job(points, blend, feed=0.05, rapid=False):
    items = []
    for a, b in zip(points[:-1], points[1:]):
        items.append(
            Line(
                tuple(a), tuple(b), True, rapid, None if rapid else feed, blend,
                Source(len(items) + 1),
            )
        )
    return Job(tuple(items), tuple(points[0]))


def test_g64_blend_within_p_and_faster_than_exact_path():
    c = np.array([0.1778, 0.1778])
    pts = c + np.array(
        [[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02], [-0.02, -0.01]]
    )
    P = 2e-4
    blended = plan_job(_polyline_job(pts, Blend("blend", p=P)))
    exact = plan_job(_polyline_job(pts, EXACT_PATH))
    assert blended.corner_deviation <= P * (1 + 1e-9)
    assert blended.corner_deviation >= 0.5 * P  # the corners really are rounded
    xy = blended.trajectory.sample_many(np.linspace(0, blended.cycle_time, 20000)).xy
    err = contour_error(xy, _polyline_job(pts, BLEND))
    # the arc's midpoint is P from the corner, P cos(45 deg) from the lines of a square corner
    assert np.max(err) <= P + 1e-7
    assert np.max(err) >= 0.99 * P * math.cos(math.pi / 4)
    assert blended.cycle_time < exact.cycle_time
    # exact path: the corners are passed at rest
    for corner in pts[1:-1]:
        tt = np.linspace(0, exact.cycle_time, 200001)
        smp = exact.trajectory.sample_many(tt)
        k = np.argmin(np.hypot(*(smp.xy - corner).T))
        assert np.hypot(*smp.xy_velocity[k]) <= 1e-3


def test_g64_q_merges_collinear_runs():
    c = np.array([0.1778, 0.1778])
    xs = np.linspace(-0.03, 0.03, 31)
    rng = np.random.default_rng(3)
    pts = c + np.stack([xs, 2e-6 * rng.standard_normal(xs.size)], -1)
    merged = plan_job(_polyline_job(pts, Blend("blend", p=0.0, q=1e-5)))
    kinked = plan_job(_polyline_job(pts, Blend("blend", p=0.0, q=None)))
    assert len(merged.segments) == 1
    assert len(kinked.segments) == 30
    assert merged.cycle_time < kinked.cycle_time


def _random_job(seed):
    rng = np.random.default_rng(seed)
    c = np.array([0.1778, 0.1778])
    pos = c + rng.uniform(-0.02, 0.02, 2)
    items = [ToolEvent("pen", True, Source(1))]
    start = tuple(pos)
    for i in range(12):
        blend = [EXACT_STOP, EXACT_PATH, BLEND, Blend("blend", p=float(rng.uniform(0, 5e-4)))][
            rng.integers(4)
        ]
        rapid = bool(rng.random() < 0.2)
        feed = None if rapid else float(rng.uniform(0.005, 0.2))
        if rng.random() < 0.5:
            nxt = c + rng.uniform(-0.025, 0.025, 2)
            items.append(Line(tuple(pos), tuple(nxt), True, rapid, feed, blend, Source(i + 2)))
        else:
            r = float(rng.uniform(0.002, 0.012))
            ang = rng.uniform(0, 2 * np.pi)
            center = pos - r * np.array([np.cos(ang), np.sin(ang)])
            if np.any(np.abs(center - c) > 0.02):
                center = pos + r * np.array([np.cos(ang), np.sin(ang)])
            a0 = math.atan2(pos[1] - center[1], pos[0] - center[0])
            sweep = float(rng.uniform(0.3, 2 * np.pi) * rng.choice([-1, 1]))
            end = center + r * np.array([np.cos(a0 + sweep), np.sin(a0 + sweep)])
            nxt = end
            items.append(
                make_arc(
                    tuple(pos), tuple(end), tuple(center), sweep > 0, False, tool_down=True,
                    rapid=rapid, feed=feed, blend=blend, source=Source(i + 2),
                )
            )
        if rng.random() < 0.15:
            items.append(Dwell(float(rng.uniform(0.0, 0.3)), Source(i + 2)))
        pos = np.array(items[-1].end) if isinstance(items[-1], (Line, Arc)) else np.array(nxt)
    return Job(tuple(items), start)


@pytest.mark.parametrize("seed", range(6))
def test_voltage_bound_and_lower_bound_on_random_jobs(seed):
    job = _random_job(seed)
    joints = (
        JointModel(gain=1.53 * (1 + 0.05 * seed)),
        JointModel(
            gain=1.45, time_constant=0.0439 * (1 + 0.05 * (seed - 2)), dead_zone=0.1 * seed
        ),
    )
    model = PlantModel(joints=joints)
    margin = [2.0, 1.0, 3.0][seed % 3]
    plan = plan_job(job, model, voltage_margin=margin)
    assert plan.voltage_bound == pytest.approx(10.0 - margin)
    assert _u_max(plan, model) <= plan.voltage_bound + U_TOL
    assert plan.lower_bound <= plan.cycle_time * (1 + 1e-9)
    assert plan.cycle_time <= 1.10 * plan.lower_bound
    dwell = sum(it.seconds for it in job.items if isinstance(it, Dwell))
    assert sum(e.duration for e in plan.events if e.kind == "dwell") == pytest.approx(dwell)


def test_voltage_constraint_is_active():
    """A rapid over 40 mm is voltage-limited: the plan reaches the bound (it is not slack)."""
    c = np.array([0.1778, 0.1778])
    job = _polyline_job(c + np.array([[-0.02, 0.0], [0.02, 0.0]]), EXACT_STOP, rapid=True)
    plan = plan_job(job)
    assert _u_max(plan) >= plan.voltage_bound - 0.05
    looser = plan_job(job, voltage_margin=0.5)
    assert looser.cycle_time < plan.cycle_time


def _casadi_time(job_curve_points, model, U, n):
    """Time-optimal rest-to-rest traversal of a sampled path by direct transcription (IPOPT).

    Variables s' at n+1 nodes, s'' constant per interval, the voltage model at both ends of each
    interval for friction levels 0 and the dead zone.
    """
    ca = pytest.importorskip("casadi")
    from pantograph_kinematics.differential import joint_references

    pos, d1, d2, ds = job_curve_points
    _, p, pp = joint_references(pos, d1, d2)
    K = np.array([j.gain for j in model.joints])
    tau = np.array([j.time_constant for j in model.joints])
    f = np.array([j.dead_zone for j in model.joints])
    opti = ca.Opti()
    v = opti.variable(n + 1)
    opti.subject_to(v >= 0)
    opti.subject_to(v[0] == 0)
    opti.subject_to(v[n] == 0)
    T = 0
    for i in range(n):
        a = (v[i + 1] ** 2 - v[i] ** 2) / (2 * ds)
        T = T + 2 * ds / (v[i] + v[i + 1] + 1e-9)
        for node in (i, i + 1):
            for j in range(2):
                w = (
                    tau[j] * (p[node, j] * a + pp[node, j] * v[node] ** 2) + p[node, j] * v[node]
                ) / K[j]
                sg = float(np.sign(p[node, j]))
                for lv in (0.0, f[j]):
                    opti.subject_to(opti.bounded(-U, w + sg * lv, U))
    opti.minimize(T)
    opti.set_initial(v, 0.05 * np.sin(np.linspace(0, np.pi, n + 1)) + 1e-3)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-10})
    sol = opti.solve()
    return float(sol.value(T))


@pytest.mark.parametrize("shape", ["line", "arc"])
def test_lower_bound_against_independent_time_optimal_solution(shape):
    """Check the plan's lower bound and cycle time against CasADi/IPOPT on a small path.

    One voltage-limited rapid, rest to rest: optimum x 0.95 <= bound <= optimum x 1.005 (the two
    grids differ: 120 intervals here, 0.5 mm in the plan) and the plan within 2 % of the optimum
    (measured: bound 2.2 % / 1.4 % below, plan 0.4 % / 0.2 % above, line / arc).
    """
    c = np.array([0.1778, 0.1778])
    if shape == "line":
        job = _polyline_job(c + np.array([[-0.015, -0.01], [0.015, 0.01]]), EXACT_STOP, rapid=True)
        m = job.motions[0]
        L = m.length
        n = 120
        s = np.linspace(0, L, n + 1)
        pos = m.points(s)
        d1 = np.broadcast_to(np.array(m.tangent()), pos.shape)
        d2 = np.zeros_like(pos)
    else:
        r = 0.012
        arc = make_arc(
            (c[0] + r, c[1]), (c[0], c[1] + r), tuple(c), True, False, tool_down=True, rapid=True,
            feed=None, blend=EXACT_STOP, source=Source(1),
        )
        job = Job((arc,), arc.start)
        L = arc.length
        n = 120
        s = np.linspace(0, L, n + 1)
        pos = arc.points(s)
        phi = arc.start_angle + s / r
        d1 = np.stack([-np.sin(phi), np.cos(phi)], -1)
        d2 = -np.stack([np.cos(phi), np.sin(phi)], -1) / r
    plan = plan_job(job)
    t_opt = _casadi_time((pos, d1, d2, L / n), MODEL, plan.voltage_bound, n)
    assert t_opt * 0.95 <= plan.lower_bound <= t_opt * 1.005
    assert plan.cycle_time <= t_opt * 1.02
    assert plan.cycle_time >= t_opt * 0.98


def test_contour_error_exact_against_dense_sampling():
    job = _random_job(11)
    rng = np.random.default_rng(5)
    lo, hi = np.array(job.bounds()[:2]), np.array(job.bounds()[2:])
    pts = rng.uniform(lo - 0.005, hi + 0.005, (400, 2))
    d = contour_error(pts, job)
    samp = job.sample(2e-6).xy
    brute = np.array([np.min(np.hypot(*(samp - q).T)) for q in pts])
    assert np.all(d <= brute + 1e-12)
    assert np.all(d >= brute - 1.5e-6)
    # points on the path are at distance 0; a point at the centre of a full circle at its radius
    on = job.sample(1e-3).xy
    assert np.max(contour_error(on, job)) <= 1e-12
    circ = make_arc(
        (0.2, 0.17), (0.2, 0.17), (0.19, 0.17), True, True, tool_down=True, rapid=False, feed=0.01,
        blend=BLEND, source=Source(1),
    )
    cj = Job((circ,), circ.start)
    assert contour_error(np.array([[0.19, 0.17]]), cj)[0] == pytest.approx(0.01)
    assert contour_error(np.array([[0.19, 0.195]]), cj)[0] == pytest.approx(0.015)


def test_contour_error_tool_down_only_and_bad_input():
    c = (0.1778, 0.1778)
    items = (
        Line(c, (c[0] + 0.01, c[1]), False, True, None, BLEND, Source(1)),
        Line((c[0] + 0.01, c[1]), (c[0] + 0.01, c[1] + 0.01), True, False, 0.01, BLEND, Source(2)),
    )
    job = Job(items, c)
    q = np.array([[c[0] + 0.005, c[1] + 0.001]])
    assert contour_error(q, job)[0] == pytest.approx(0.001)
    assert contour_error(q, job, tool_down_only=True)[0] == pytest.approx(0.005)
    with pytest.raises(ValueError, match="shape"):
        contour_error(np.zeros(3), job)


def test_one_contour_measure_serves_many_calls_as_contour_error_does():
    job = _random_job(11)
    rng = np.random.default_rng(7)
    lo, hi = np.array(job.bounds()[:2]), np.array(job.bounds()[2:])
    measure, drawn = ContourMeasure(job), ContourMeasure(job, tool_down_only=True)
    for n in (1, 3, 400):  # a running job's few samples per feedback period, and many
        pts = rng.uniform(lo - 0.005, hi + 0.005, (n, 2))
        assert np.array_equal(measure(pts), contour_error(pts, job))
        assert np.array_equal(drawn(pts), contour_error(pts, job, tool_down_only=True))
    assert np.array_equal(measure(pts, chunk=7), measure(pts))
    with pytest.raises(ValueError, match="shape"):
        measure(np.zeros(3))


def test_bad_arguments_are_refused():
    c = np.array([0.1778, 0.1778])
    job = _polyline_job(c + np.array([[0, 0], [0.01, 0]]), BLEND)
    with pytest.raises(ValueError, match="feed_override"):
        plan_job(job, feed_override=1.6)
    with pytest.raises(ValueError, match="feed_override"):
        plan_job(job, feed_override=0.0)
    with pytest.raises(ValueError, match="voltage"):
        plan_job(job, voltage_margin=10.0)
    with pytest.raises(ValueError, match="max_refinements"):
        plan_job(job, max_refinements=0)
    with pytest.raises(ValueError, match="refine_factor"):
        plan_job(job, refine_factor=1.0)
    with pytest.raises(ValueError, match="model"):
        plan_job(job, model="identified")
    with pytest.raises(JobError, match="no motion"):
        plan_job(Job((ToolEvent("pen", True, Source(1)),), (0.17, 0.17)))
