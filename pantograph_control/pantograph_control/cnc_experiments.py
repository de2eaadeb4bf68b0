"""The main job's CNC section (issue 17 item 5).

Jobs of ``pantograph_kinematics/jobs`` drawn through the trajectory generator's ``execute_job``
action (pantograph_msgs/ExecuteJob) on the stack with its shipped controller, scored by what the
action reports: the contour error (distance of the end effector to the programmed path while the
tool is down) RMS / max, the cycle time against the planner's own lower bound, the corner deviation
against the blend tolerance, and the time in voltage saturation. A figure per job: the programmed
path against the drawn one, and the contour error over time (``run_job``'s figure).

Units: m and s in the results, mm and s in the table.
"""
from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pantograph_control.experiments import Experiment, Row, window

if TYPE_CHECKING:
    from pantograph_control.main_job import MainJob


@dataclass(frozen=True)
class ContourTargets:
    """Issue 17's contour targets at one feed: RMS and max [m] (max None: none at that feed)."""

    feed: str
    rms: float
    max: float | None


#: At F1500 (25 mm/s, the report's circle speed) and F6000 (100 mm/s, where the plan allows that
#: feed; issue 17 item 5).
F1500 = ContourTargets("F1500", 0.10e-3, 0.30e-3)
F6000 = ContourTargets("F6000", 0.25e-3, None)
#: Cycle time at most this times the planner's own lower bound.
CYCLE_TIME_TARGET = 1.10
#: Corner deviation at most the blend tolerance plus this [m].
CORNER_MARGIN = 0.1e-3
#: Time the experiment gives the job at most beyond its planned cycle time (the goal's planning,
#: which the generator does while the clock runs in real time -- the logo took 13 s of it under
#: slow_cpu --cores 0.7 --, the settling in position before the tool goes down, the result); the
#: experiment ends when the result comes [s].
SLACK = 30.0


def jobs_dir() -> pathlib.Path:
    """Return the folder of the job files shipped with pantograph_kinematics.

    Its share/ in the install space, the source tree's jobs/ otherwise.
    """
    try:
        from ament_index_python.packages import get_package_share_directory

        shared = pathlib.Path(get_package_share_directory("pantograph_kinematics")) / "jobs"
        if shared.is_dir():
            return shared
    except (ImportError, LookupError, ValueError):
        pass
    import pantograph_kinematics

    return pathlib.Path(pantograph_kinematics.__file__).resolve().parent.parent / "jobs"


def cnc_job(file_name: str, bar_length: float | None = None,
            targets: ContourTargets = F1500) -> Experiment:
    """Draw the job ``file_name`` (in :func:`jobs_dir`) placed by ``fit`` at its programmed feeds.

    With the stack's shipped controller and observer, starting where the job starts; judged
    against ``targets``.
    """
    from pantograph_kinematics.job_execution import make_goal, prepare_job
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE, Linkage, inverse_kinematics

    path = jobs_dir() / file_name
    linkage = DEFAULT_LINKAGE if bar_length is None else Linkage(bar_length=bar_length)
    prepared = prepare_job(make_goal(file=str(path)))  # what the generator will plan: its duration
    start = prepared.job.start
    start_pose = tuple(float(v) for v in inverse_kinematics(*start, linkage))
    name = f"CNC job {file_name}"
    state: dict = {}

    def drive(job: MainJob, t0: float, now: float | None = None, first: bool = False) -> None:
        if "sent" in state:
            return
        if not job.controller_has_reference():
            # hold at the job's start until the loop runs: once, then at most every 10 ms (in one
            # process each publish queues events for the ik and the recorder: one per call of
            # drive,
            # after every event, grew the queue faster than it drained and held the simulator's
            # timer back for 29 s once)
            if first or job.reference_unanswered(now):
                job.publish_ee_reference(*start)
            return
        if not job.reached(t0 + 0.05):
            return
        from pantograph_msgs.action import ExecuteJob
        from rclpy.action import ActionClient

        client = state.get("client") or ActionClient(job.probe, ExecuteJob, "execute_job")
        state["client"] = client
        if not client.server_is_ready():
            return
        goal = ExecuteJob.Goal(file=str(path), placement="fit")  # format from the extension
        state["sent"] = client.send_goal_async(goal)

    def result():
        sent = state.get("sent")
        if sent is None or not sent.done() or not sent.result().accepted:
            return None
        if "result" not in state:
            state["result"] = sent.result().get_result_async()
        future = state["result"]
        return future.result().result if future.done() else None

    def measure(job: MainJob, t0: float, t1: float) -> list[Row]:
        r = result()
        client = state.pop("client", None)
        if client is not None:
            client.destroy()
        rows = job_rows(name, r, targets)
        if r is not None and r.success:
            write_contour_figure(job, prepared.goal, r, t0, t1, name)
        return rows

    return Experiment(name, "CNC", prepared.plan.cycle_time + SLACK, start_pose=start_pose,
                      done=lambda job: result() is not None, drive=drive, measure=measure,
                      uses_generator=True,
                      bar_length=linkage.bar_length)


def job_rows(name: str, r, targets: ContourTargets = F1500) -> list[Row]:
    """Return the table's rows of one job from its ExecuteJob result ``r``.

    ``r`` None: no result came. Each row is judged against issue 17's target (``targets``: the
    contour's at the job's feed).
    """
    section = "CNC"
    feed = "" if targets is F1500 else f" at {targets.feed}"
    rms_spec = f"<= {targets.rms * 1e3:.2f}{feed} (issue 17)"
    if r is None or not r.success:
        why = "no result within the experiment" if r is None else r.message
        return [Row(name, section, f"contour error RMS ({why})", rms_spec, math.nan, "mm", False)]
    corner_bound = r.planned_corner_deviation + CORNER_MARGIN
    has_max = targets.max is not None
    return [
        Row(name, section, "contour error RMS", rms_spec, r.contour_error_rms * 1e3, "mm",
            r.contour_error_rms <= targets.rms),
        Row(name, section, "contour error max",
            f"<= {targets.max * 1e3:.2f} (issue 17)" if has_max else "",
            r.contour_error_max * 1e3, "mm",
            r.contour_error_max <= targets.max if has_max else None),
        Row(name, section, "cycle time / planner's lower bound", "<= 1.10 (issue 17)",
            r.cycle_time / r.lower_bound if r.lower_bound > 0 else math.nan, "",
            r.lower_bound > 0 and r.cycle_time <= CYCLE_TIME_TARGET * r.lower_bound),
        Row(name, section, "corner deviation",
            f"<= P + 0.1 = {corner_bound * 1e3:.2f} (issue 17; P: the plan's)",
            r.corner_deviation * 1e3, "mm", r.corner_deviation <= corner_bound),
        Row(name, section, "time in voltage saturation", "", r.saturation_time, "s"),
    ]


def write_contour_figure(job: MainJob, goal, r, t0: float, t1: float, name: str) -> None:
    """``run_job``'s figure of one job, drawn by the job's figure worker.

    The programmed path as the generator placed it (the result's placement) against the end
    effector the main job received during the job.
    """
    out = job.out / "figures"
    out.mkdir(parents=True, exist_ok=True)
    slug = "".join(c if c.isalnum() else "_" for c in name).strip("_")
    title = (f"{name}: {r.cycle_time:.2f} s, contour RMS {r.contour_error_rms * 1e3:.3f} mm "
             "(tool down)")
    job.figure_worker.submit(contour_figure, out / f"{slug}_contour.png", goal.file,
                             (r.scale, r.rotation, r.offset.x, r.offset.y),
                             window(job.segment.ee, t0, t1), title)


def contour_figure(path: pathlib.Path, file: str, placement: tuple[float, float, float, float],
                   ee: np.ndarray, title: str) -> pathlib.Path:
    """Draw the job ``file`` placed by (scale, rotation, offset x, y) against ``ee``; return path.

    ``ee``: the end_effector samples (t, x, y) [s, m]; the contour error of each is computed here.
    """
    from pantograph_kinematics.job import detect_format, read_job_text
    from pantograph_kinematics.job_input import parse_job
    from pantograph_kinematics.planner import contour_error
    from pantograph_kinematics.run_job import write_figure

    scale, rotation, x, y = placement
    placed = parse_job(read_job_text(file), detect_format(file), name=file)
    placed = placed.transformed(scale, rotation, (x, y))
    drawn = ee[:, 1:3] if len(ee) else np.zeros((0, 2))
    errors = contour_error(drawn, placed) if len(drawn) else np.zeros(0)
    write_figure(str(path), placed, drawn, ee[:, 0] if len(ee) else [], errors, title)
    return path


def cnc_experiments(bar_length: float | None = None) -> list[Experiment]:
    """Return the CNC section: a G-code drawing at F1500 and at F6000, and an SVG (issue 17)."""
    return [cnc_job("star.ngc", bar_length), cnc_job("star_f6000.ngc", bar_length, F6000),
            cnc_job("logo.svg", bar_length)]
