"""The main job's experiments (report sections 4-7, ../shared/reference/experiments.md) as data.

Each an :class:`Experiment` with how to set it up, drive its references and score it in
:class:`Row` s of the results table; ``experiments()`` is the catalogue in the order the main job
runs it. The runner is :mod:`pantograph_control.main_job`.

Units: rad, m, V, s in the measurements; the rows in the units the report prints (deg, mm, s, %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from pantograph_common import report as report_numbers

if TYPE_CHECKING:
    from pantograph_control.main_job import MainJob

DEG = math.pi / 180.0

#: Stamps and times closer than this are the same instant [s] (far below a tick; above the float
#: rounding of whole-ns stamps and tick times at any absolute time of a run).
SAME_INSTANT = 1e-7


def window(rows: list[tuple], t0: float, t1: float) -> np.ndarray:
    """Return the rows (stamp first [s]) after ``t0`` up to ``t1``, one per stamp."""
    data = np.asarray(rows, dtype=float) if rows else np.zeros((0, 1))
    if data.size == 0:
        return data
    # after t0: the message stamped t0 is the reset's republication of the tick before the
    # experiment (and a late copy of the previous experiment's last tick has that stamp too).
    # A stamp within SAME_INSTANT of a bound is at the bound: stamps are whole ns, bounds are
    # tick counts times the period, and the two round apart by 1e-15 s at some absolute times
    t = data[:, 0]
    data = data[(t > t0 + SAME_INSTANT) & (t <= t1 + SAME_INSTANT)]
    # a repeated stamp (the simulator republishing a tick) keeps its last message
    _, last = np.unique(data[::-1, 0], return_index=True)
    return data[::-1][last]


@dataclass
class Segment:
    """One experiment's copies of the loop topics (Recorder.segment).

    Only what arrived while the experiment ran, so that its figures and metrics hold nothing of the
    experiments around it (the next experiment's sim/reset republishes the last tick's stamp with
    the new start pose).
    """

    joint: list = field(default_factory=list)
    state: list = field(default_factory=list)
    ee: list = field(default_factory=list)
    ref_ee: list = field(default_factory=list)


@dataclass
class Row:
    """One line of the results table."""

    experiment: str
    section: str
    metric: str
    report: str
    ours: float
    unit: str
    passed: bool | None = None  # against a spec, where the report gives one
    mode_independent: bool = False  # a pure-core result (the same in every mode)

    def format_ours(self) -> str:
        if not math.isfinite(self.ours):
            return "n/a"
        return f"{self.ours:.4g}"


@dataclass
class Experiment:
    """A named run of the main job.

    ``setup`` configures nodes, ``drive`` publishes references, ``measure`` scores.
    """

    name: str
    section: str
    duration: float
    start_pose: tuple[float, float] = (0.0, 0.0)
    controller: str | None = "state_feedback_lq"
    observer: str = "kalman"
    controller_params: dict = field(default_factory=dict)
    open_loop: dict | None = None
    drive: Callable | None = None
    measure: Callable | None = None
    core: Callable | None = None  # a pure-core run (no nodes): () -> rows
    uses_generator: bool = False  # follows a path of the trajectory generator
    bar_length: float | None = None  # the linkage's L_b [m] its IK (targets, path start) assumes
    target: tuple[float, float] | None = None  # joint target [rad] of an end-effector point
    done: Callable | None = None  # (job) -> True: it ended before ``duration`` (its upper bound)
    #: the topic its set points go on, "joints" (reference/joints) or "ee" (reference/ee, through
    #: the ik): with --processes t0 waits until the fresh controller has matched the set points'
    #: writers (:meth:`MainJob.wait_until_set_points_reach`)
    set_point: str | None = None


def step_rows(job: MainJob, t0: float, t1: float, name: str, section: str, target: np.ndarray,
              report: dict[str, str], joints=(0, 1)) -> list[Row]:
    """Step metrics per joint from controller/state (reference columns 1-2, estimate 3-4)."""
    from pantograph_control.metrics import step_metrics

    joint = window(job.segment.joint, t0, t1)
    rows = []
    for j in joints:
        m = step_metrics(joint[:, 0], joint[:, 1 + j], float(target[j]), t_step=t0,
                         final_window=0.2)
        label = "AB"[j]
        rows += [
            Row(name, section, f"1% settling, joint {label}", report.get("settling", ""),
                m.settling_time, "s"),
            Row(name, section, f"overshoot, joint {label}", report.get("overshoot", ""),
                m.overshoot, "%"),
            Row(name, section, f"final angle, joint {label}", report.get(f"final_{label}", ""),
                m.final_value / DEG, "deg"),
            Row(name, section, f"|e_ss|, joint {label}", report.get("e_ss", "<= 0.5 deg"),
                abs(m.steady_state_error) / DEG, "deg",
                abs(m.steady_state_error) / DEG <= report.get("e_ss_max", 0.5)),
        ]
    return rows


def joint_step(target_deg: tuple[float, float]):
    target = np.radians(target_deg)

    def drive(job: MainJob, t0: float, now: float | None = None, first: bool = False) -> None:
        if first or job.reference_unanswered(now):
            job.publish_joint_reference(target)

    return drive, target


def command_variation_row(job: MainJob, t0: float, t1: float, name: str, section: str) -> Row:
    """Return the row of the applied voltage's total variation per second over [t0, t1].

    The voltage: joint_states effort, joints A + B (issue 14.7: how much the command chatters).
    """
    from pantograph_control.metrics import total_variation

    joint = window(job.segment.joint, t0, t1)
    tv = float(total_variation(joint[:, 0], joint[:, 3:5]).sum()) if len(joint) > 1 else math.nan
    return Row(name, section, "command total variation (A + B)", "", tv, "V/s")


def identification(motor: int) -> Experiment:
    amplitude = [0.0, 0.0]
    amplitude[motor] = 1.0

    def measure(job: MainJob, t0: float, t1: float) -> list[Row]:
        from pantograph_control.identify import identify_square_wave

        data = window(job.segment.joint, t0, t1)
        # the fit on the experiment's own time: on absolute stamps its result moved by 1e-8 with t0
        t, angle, volts = data[:, 0] - t0, data[:, 1 + motor], data[:, 3 + motor]
        fit = identify_square_wave(t, volts, angle)
        gain, tau, delay = fit[0], fit[1], fit[2]
        label = "AB"[motor]
        reported = tuple(f"{v:g}" for v in (report_numbers.IDENTIFIED_A,
                                            report_numbers.IDENTIFIED_B)[motor][:2])
        return [
            Row("identification", "4.2", f"K_{label}", reported[0], gain, "rad/(V s)"),
            Row("identification", "4.2", f"tau_{label}", reported[1], tau, "s"),
            Row("identification", "4.2", f"d_{label}", "0.01", delay, "s"),
        ]

    return Experiment(f"identification {'AB'[motor]}", "4.2", 2.0, controller=None,
                      open_loop={"profile": "square", "amplitude": amplitude, "period": [0.5, 0.5],
                                 "duration": 2.0},
                      measure=measure)


def pv_step() -> Experiment:
    drive, target = joint_step((25.0, 25.0))
    report = {"settling": "~0.2 (sim)", "final_A": "24.69 (bench)", "final_B": "24.52 (bench)",
              "overshoot": "0 (bench)"}
    return Experiment("PV step 25 deg", "5.3", 1.5, controller="pv", observer="derivative",
                      drive=drive,
                      measure=lambda job, t0, t1: step_rows(job, t0, t1, "PV step 25 deg", "5.3",
                                                            target, report),
                      set_point="joints")


def ee_point(point_in: tuple[float, float], controller: str = "pv", observer: str = "derivative",
             name: str | None = None, report: dict | None = None, section: str = "5.4",
             params: dict | None = None, bar_length: float | None = None) -> Experiment:
    from pantograph_kinematics.kinematics import (DEFAULT_LINKAGE, Linkage, inches_to_m,
                                                  inverse_kinematics)

    linkage = DEFAULT_LINKAGE if bar_length is None else Linkage(bar_length=bar_length)
    x, y = inches_to_m(point_in[0]), inches_to_m(point_in[1])
    target = np.array(inverse_kinematics(x, y, linkage))
    label = name or (f"EE point ({point_in[0]}, {point_in[1]}) in"
                     + (" (dead-zone comp.)" if params else ""))

    def drive(job: MainJob, t0: float, now: float | None = None, first: bool = False) -> None:
        if first or job.reference_unanswered(now):
            job.publish_ee_reference(x, y)

    def measure(job: MainJob, t0: float, t1: float) -> list[Row]:
        rows = step_rows(job, t0, t1, label, section, target, report or {"e_ss": "small error"})
        ee = window(job.segment.ee, t1 - 0.2, t1)
        error = float(np.mean(np.hypot(ee[:, 1] - x, ee[:, 2] - y))) if len(ee) else math.nan
        rows.append(Row(label, section, "end-effector error at the end", "small", error * 1e3,
                        "mm"))
        return [r for r in rows if "overshoot" not in r.metric or section != "5.4"]

    return Experiment(label, section, 2.0, controller=controller, observer=observer, drive=drive,
                      measure=measure,
                      controller_params=dict(params or {}), bar_length=linkage.bar_length,
                      target=(float(target[0]), float(target[1])), set_point="ee")


STATE_FEEDBACK_REPORT = {
    ("state_feedback_place", "derivative"): "0.6",
    ("state_feedback_lq", "derivative"): "0.45",
    ("state_feedback_place", "luenberger"): "~0.4",
    ("state_feedback_lq", "luenberger"): "~0.4",
    ("state_feedback_place", "kalman"): "~0.4",
    ("state_feedback_lq", "kalman"): "~0.4",
}


def state_feedback(controller: str, observer: str, bar_length: float | None = None) -> Experiment:
    short = {"state_feedback_place": "PP", "state_feedback_lq": "LQ"}[controller]
    name = f"{observer} + {short} to (3, 3) in"
    exp = ee_point((3.0, 3.0), controller, observer, name=name, section="6.1-6.3",
                   report={"settling": STATE_FEEDBACK_REPORT[(controller, observer)]},
                   bar_length=bar_length)
    inner = exp.measure
    exp.measure = lambda job, t0, t1: [r for r in inner(job, t0,
                                                        t1) if "final angle" not in r.metric]
    return exp


def tracking(shape: str, controller: str = "state_feedback_lq", observer: str = "kalman",
             section: str = "6.7",
             report: str = "almost perfect", revolutions: float = 2.0,
             bar_length: float | None = None) -> Experiment:
    """Return a path from the trajectory generator, started where the path starts.

    No approach move.

    Errors are end-effector distances between reference/ee and end_effector at the reference's
    stamps; the RMS is taken over the second half (after the first revolution / lap), the maximum
    over the whole path. For the MPC's square also the largest error near a corner
    (:func:`corner_error`).
    """
    from pantograph_kinematics import paths
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE, Linkage, inverse_kinematics
    from pantograph_kinematics.path_spec import PathRequest

    linkage = DEFAULT_LINKAGE if bar_length is None else Linkage(bar_length=bar_length)
    request = PathRequest(shape=shape, revolutions=revolutions)
    probe = paths.circle(revolutions=revolutions) if shape == "circle" else paths.square()
    start_pose = tuple(float(v) for v in inverse_kinematics(*probe.start, linkage))
    name = f"{shape} with {observer} + {controller}".replace("state_feedback_lq", "LQ")
    holder: dict = {}

    def drive(job: MainJob, t0: float, now: float | None = None, first: bool = False) -> None:
        if "duration" in holder:
            return
        if now is None:  # the first call, at t0
            now = t0
        if not job.controller_has_reference():
            # the experiment's fresh controller matches the ik's reference/joints ~0.1 s after it
            # starts, and the references published before are lost (volatile QoS): hold at the
            # path's start (once per tick) until it has one, then start the path
            if holder.get("held") != now:
                holder["held"] = now
                job.publish_ee_reference(*probe.start)
            return
        # start once the loop runs (the generator then starts at the measured end effector); a
        # refused start is asked again (each a service round trip and an ERROR line of the
        # generator's)
        if job.reached(t0 + 0.05):
            if not job.repeat_due("path start", now):
                return
            accepted, message, duration = job.start_path(request)
            if not accepted and "end_effector" in message:
                return  # a fresh generator process has not heard the ik yet: ask again next tick
            if not accepted and not job.lockstep and not job.reached(t0 + 0.5):
                # real time: the generator may still hold an end_effector from before sim/reset
                # (the path would start where the plant was): ask again for half a second
                return
            if not accepted:
                raise RuntimeError(f"{name}: {message}")
            holder["duration"], holder["start"] = duration, now

    def measure(job: MainJob, t0: float, t1: float) -> list[Row]:
        ref = window(job.segment.ref_ee, t0, t1)
        ee = window(job.segment.ee, t0, t1)
        if len(ref) < 10 or len(ee) < 10:
            return [Row(name, section, "RMS end-effector error", report, math.nan, "mm")]
        ex = np.interp(ref[:, 0], ee[:, 0], ee[:, 1])
        ey = np.interp(ref[:, 0], ee[:, 0], ee[:, 2])
        err = np.hypot(ref[:, 1] - ex, ref[:, 2] - ey)
        second_half = (ref[:, 0] >= holder.get("start", t0)
                       + 0.5 * holder.get("duration", 0.0) - SAME_INSTANT)
        rms = float(np.sqrt(np.mean(err[second_half] ** 2))) if np.any(second_half) else math.nan
        # issue 6 target for the MPC circle (the square's corners are reported, no target)
        target = 0.2e-3 if controller == "mpc" and shape == "circle" else None
        rows = [Row(name, section, "RMS error after the first lap",
                    report + (" (target <= 0.2)" if target else ""),
                    rms * 1e3, "mm", None if target is None else rms <= target),
                Row(name, section, "max error", report, float(err.max()) * 1e3, "mm")]
        if shape == "square" and controller == "mpc":
            rows.append(Row(name, section, "max corner error", report,
                            corner_error(ref[:, 1:3], err, probe.xy) * 1e3, "mm"))
        rows.append(command_variation_row(job, holder.get("start", t0), t1, name, section))
        return rows

    duration = probe.duration * (1.0 if shape == "circle" else revolutions) + 0.4
    return Experiment(name, section, duration, start_pose=start_pose, controller=controller,
                      observer=observer,
                      drive=drive, measure=measure, uses_generator=True,
                      bar_length=linkage.bar_length)


#: Half-width of the corner zone of the square: errors count as corner errors while the
#: reference is within this distance of a corner (10 % of the 2.5 cm side) [m].
CORNER_ZONE = 0.0025


def corner_error(reference: np.ndarray, error: np.ndarray, path_xy: np.ndarray,
                 zone: float = CORNER_ZONE) -> float:
    """Return the largest end-effector error [m] while the reference is near a corner.

    Near: the reference (K, 2) is within ``zone`` of a corner of the axis-aligned square spanned
    by ``path_xy`` (its bounding box); nan when never near one.
    """
    lo, hi = path_xy.min(axis=0), path_xy.max(axis=0)
    corners = np.array([(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])])
    near = np.min(np.linalg.norm(reference[:, None, :] - corners[None, :, :], axis=2),
                  axis=1) <= zone
    return float(error[near].max()) if np.any(near) else math.nan


def mpc_step() -> Experiment:
    drive, target = joint_step((23.65, 0.0))
    report = {"settling": "0.26", "overshoot": "< 0.5", "e_ss": "0.3 % (0.07 deg)",
              "e_ss_max": 0.1}
    name = "MPC step 23.65 deg"

    def measure(job: MainJob, t0: float, t1: float) -> list[Row]:
        rows = [r for r in step_rows(job, t0, t1, name, "7.2.1", target, report, joints=(0,))
                if "final angle" not in r.metric]
        # targets: 1 % settling within the report's 0.26 s, overshoot <= 1 %. The shipped velocity
        # weight (mpc.velocity_weight 30, issue 14: a plant that is not the model) costs ~30 ms
        # against the design's weights, which met 1.5x the time-optimal bound (127 ms, issue 6)
        for row in rows:
            if row.metric.startswith("1% settling"):
                row.report = "0.26 (target <= 0.26; 0.127 with mpc.velocity_weight 6)"
                row.passed = row.ours <= 0.26
            elif row.metric.startswith("overshoot"):
                row.report, row.passed = "< 0.5 (target <= 1)", row.ours <= 1.0
        rows.append(command_variation_row(job, t0, t1, name, "7.2.1"))
        states = window(job.segment.state, t0, t1)
        if len(states):
            solve = states[:, 7] * 1e3
            rows.append(Row(name, "7.2.1", "solve time median / p99", "(20 Hz, N = 3)",
                            float(np.median(solve)), f"ms (p99 {np.percentile(solve, 99):.3f})"))
        return rows

    return Experiment(name, "7.2.1", 1.0, controller="mpc", observer="kalman", drive=drive,
                      measure=measure,
                      set_point="joints")


#: Tolerances between measured and predicted rejection (stated in the README): the continuous
#: prediction has neither the static friction nor the sampling, so the disturbance share is
#: compared within 3 percentage points and the noise share within a factor of 2.5.
DISTURBANCE_TOLERANCE = 0.03
NOISE_FACTOR = 2.5


def disturbance_rejection(controller: str, observer: str, section: str,
                          report: tuple[str, str]) -> Experiment:
    """Report 5.4.2 / 6.6 on the pure core (25 s of simulated bench; see disturbance_response)."""
    from pantograph_control import disturbance_response as dr

    name = f"disturbance and noise, {observer} + {controller}".replace("state_feedback_lq", "LQ")

    def core() -> list[Row]:
        pred = dr.predicted(controller, observer)
        meas = dr.measured(controller, observer)
        ok_d = abs(meas.disturbance - pred.disturbance) <= DISTURBANCE_TOLERANCE
        ok_n = pred.noise / NOISE_FACTOR <= meas.noise <= pred.noise * NOISE_FACTOR
        return [
            Row(name, section, "disturbance 0.5 rad/s left, predicted |S|", report[0],
                100 * pred.disturbance, "%"),
            Row(name, section, "disturbance 0.5 rad/s left, measured", report[0],
                100 * meas.disturbance, "%", ok_d),
            Row(name, section, "noise 50 rad/s passed, predicted |T|", report[1], 100 * pred.noise,
                "%"),
            Row(name, section, "noise 50 rad/s passed, measured", report[1], 100 * meas.noise, "%",
                ok_n),
        ]

    return Experiment(name, section, 0.0, core=core)


def experiments(include_mpc: bool = True, bar_length: float | None = None) -> list[Experiment]:
    """Return the report's experiments.

    ``bar_length`` [m] is the L_b they assume (None: the default 0.1524 m; the main job passes the
    params file's, :func:`bar_length_in`).
    """
    L = bar_length
    runs = [identification(0), identification(1), pv_step()]
    # PV as the report ran it (no dead-zone compensation): on the far points the P action alone
    # stalls 0.5-0.7 deg short against the 0.25 V static friction, as the bench did on servo B at
    # (2, 4); the compensation (controller parameter dead_zone_compensation) makes PV hunt instead
    runs += [ee_point(p, bar_length=L) for p in ((5.5, 2.0), (3.0, 3.0), (2.0, 4.0))]
    runs += [state_feedback(c, o, bar_length=L) for o in ("derivative", "luenberger", "kalman")
             for c in ("state_feedback_place", "state_feedback_lq")]
    runs += [disturbance_rejection("pv", "derivative", "5.4.2",
                                   ("4 pred., 5-7.5 meas.", "18 pred., ~1 meas.")),
             disturbance_rejection("state_feedback_lq", "kalman", "6.6", ("~4", "< 1"))]
    runs += [tracking("square", report="corners deviate", bar_length=L),
             tracking("circle", bar_length=L)]
    if include_mpc:
        runs += [mpc_step(), tracking("circle", controller="mpc", section="7.2.2",
                                      report="start-up oscillation, small errors", bar_length=L),
                 tracking("square", controller="mpc", section="7.2.2",
                          report="corners deviate (5.5, 6.7)",
                          bar_length=L)]
    # it builds on this module's types
    from pantograph_control.cnc_experiments import cnc_experiments

    runs += cnc_experiments(bar_length=L)
    return runs
