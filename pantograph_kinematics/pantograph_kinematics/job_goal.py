"""A CNC job goal and its preparation (issue 17 item 3).

:func:`make_goal` checks the goal's fields (format, placement, feed override in percent, path
tolerance) and :func:`prepare_job` parses, places and plans the job, or raises
:class:`~pantograph_kinematics.job.JobError` naming the line and column (or element): nothing is
returned and nothing moves. The path tolerance bounds every blended corner: a G64 P larger than it
(or G64 without P) is planned with it. :func:`approach_plan` plans the tool-up rapid from where the
end effector is to the job's start.

Pure Python/numpy, no ROS import. Units: m, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence, Tuple


from pantograph_common.model import PlantModel

from .job import (
    EXACT_STOP, FORMATS, Arc, Job, JobError, Line, Source, read_job_text, detect_format,
)
from .job_input import parse_job
from .placement import PLACEMENT_MODES, Placement, place_job
from .planner import JobPlan, plan_job
from .workspace import Workspace

__all__ = [
    "APPROACH_MIN_LENGTH", "DEFAULT_PATH_TOLERANCE", "JobGoal", "PreparedJob", "approach_plan",
    "limit_blends", "make_goal", "prepare_job",
]

#: Path tolerance of a goal that gives none [m] (the planner's default corner tolerance).
DEFAULT_PATH_TOLERANCE = 1e-4
#: Approaches shorter than this are skipped [m].
APPROACH_MIN_LENGTH = 1e-6


@dataclass(frozen=True)
class JobGoal:
    """A checked job goal: the text (or, empty, ``file`` to read).

    ``format`` (gcode, svg, dxf or auto), ``placement``, ``feed_override`` (a fraction, (0, 1.5])
    and ``path_tolerance`` m.
    """

    text: str
    file: str
    format: str
    placement: Placement
    feed_override: float
    path_tolerance: float


def make_goal(
    text: str = "", file: str = "", format: str = "", placement: str = "", scale: float = 0.0,
    rotation: float = 0.0, offset: Tuple[float, float] = (0.0, 0.0), margin: float = 0.0,
    feed_override: float = 0.0, path_tolerance: float = 0.0,
) -> JobGoal:
    """Return a :class:`JobGoal` from the action's fields.

    Their conventions: empty format = auto, empty placement = fit, scale 0 = 1, feed_override in
    percent with 0 = 100, path_tolerance 0 = the default; :class:`JobError` naming the field if one
    is bad.
    """
    fmt = (format or "auto").strip().lower()
    if fmt not in FORMATS + ("auto",):
        raise JobError(Source(), f"unknown format {format!r} (known: auto, {', '.join(FORMATS)})")
    if not text and not file:
        raise JobError(Source(), "the goal has neither a job text nor a file")
    mode = (placement or "fit").strip().lower()
    if mode not in PLACEMENT_MODES:
        raise JobError(
            Source(), f"unknown placement {placement!r} (known: {', '.join(PLACEMENT_MODES)})"
        )
    for name, value in (
        ("scale", scale), ("rotation", rotation), ("margin", margin),
        ("feed_override", feed_override), ("path_tolerance", path_tolerance),
        ("offset.x", offset[0]), ("offset.y", offset[1]),
    ):
        if not math.isfinite(value):
            raise JobError(Source(), f"{name} must be finite, got {value!r}")
    if not 0.0 <= feed_override <= 150.0:
        raise JobError(
            Source(), f"feed_override must be in (0, 150] % (0 = 100 %), got {feed_override:g} %"
        )
    if path_tolerance < 0.0:
        raise JobError(
            Source(),
            f"path_tolerance must be >= 0 m (0 = {DEFAULT_PATH_TOLERANCE} m), got "
            f"{path_tolerance!r}",
        )
    if scale < 0.0:
        raise JobError(Source(), f"scale must be > 0 (0 = 1), got {scale!r}")
    try:
        pl = Placement(mode=mode, scale=scale or 1.0, rotation=rotation,
                       translation=(float(offset[0]), float(offset[1])), margin=margin)
    except ValueError as exc:
        raise JobError(Source(), str(exc)) from exc
    return JobGoal(text=text, file=file, format=fmt, placement=pl,
                   feed_override=(feed_override or 100.0) / 100.0,
                   path_tolerance=path_tolerance or DEFAULT_PATH_TOLERANCE)


def limit_blends(job: Job, tolerance: float) -> Job:
    """Return ``job`` with every G64 corner tolerance P at most ``tolerance`` m.

    None, the planner's choice, becomes ``tolerance``.
    """
    items = []
    for it in job.items:
        if isinstance(it, (Line, Arc)) and it.blend.mode == "blend":
            p = tolerance if it.blend.p is None else min(it.blend.p, tolerance)
            it = replace(it, blend=replace(it.blend, p=p))
        items.append(it)
    return Job(tuple(items), job.start, job.format, job.name)


@dataclass(frozen=True)
class PreparedJob:
    """A goal's job placed in the workspace (``job``, blends limited to the goal's tolerance).

    Its ``plan``, and the placement's ``scale``, ``rotation``, ``translation``.
    """

    goal: JobGoal
    job: Job
    plan: JobPlan
    scale: float
    rotation: float
    translation: Tuple[float, float]


def prepare_job(
    goal: JobGoal, workspace: Optional[Workspace] = None, model: Optional[PlantModel] = None,
    sample_period: float = 0.005, voltage_margin: float = 2.0,
) -> PreparedJob:
    """Read, parse, place and plan ``goal``'s job.

    :class:`JobError` (where, and what) if any step refuses it.
    """
    ws = workspace or Workspace()
    if goal.text:
        fmt = "gcode" if goal.format == "auto" else goal.format
        job = parse_job(goal.text, fmt, name="goal text")
    else:
        fmt = detect_format(goal.file) if goal.format == "auto" else goal.format
        job = parse_job(read_job_text(goal.file), fmt, name=goal.file)
    if not job.motions:
        raise JobError(Source(), "the job has no motion")
    placed = place_job(job, ws, goal.placement)
    limited = limit_blends(placed.job, goal.path_tolerance)
    try:
        plan = plan_job(
            limited, model, voltage_margin=voltage_margin, feed_override=goal.feed_override,
            default_blend_tolerance=goal.path_tolerance, workspace=ws, sample_period=sample_period,
        )
    except JobError:
        raise
    except ValueError as exc:  # the planned trajectory's own workspace check
        raise JobError(Source(), f"planning failed: {exc}") from exc
    return PreparedJob(goal, limited, plan, placed.scale, placed.rotation, placed.translation)


def approach_plan(
    start: Sequence[float], target: Sequence[float], workspace: Optional[Workspace] = None,
    model: Optional[PlantModel] = None, sample_period: float = 0.005, voltage_margin: float = 2.0,
) -> Optional[JobPlan]:
    """Return the plan of the tool-up rapid from ``start`` to ``target`` (m).

    None when they coincide.

    :class:`JobError` (element "approach") if the straight line leaves the safe workspace.
    """
    a = (float(start[0]), float(start[1]))
    b = (float(target[0]), float(target[1]))
    if math.hypot(b[0] - a[0], b[1] - a[1]) < APPROACH_MIN_LENGTH:
        return None
    where = Source(element="approach")
    line = Line(a, b, tool_down=False, rapid=True, feed=None, blend=EXACT_STOP, source=where)
    ws = workspace or Workspace()
    violations = ws.check_path(Job((line,), a).sample(2e-4).xy)
    if violations:
        v = violations[0]
        raise JobError(where, f"the straight approach from ({a[0]:.4f}, {a[1]:.4f}) m to the "
                              f"job's start ({b[0]:.4f}, {b[1]:.4f}) m leaves the safe workspace "
                              f"({v.constraint}); move the end effector nearer first",
                       constraint=v.constraint)
    return plan_job(
        Job((line,), a, name="approach"), model, voltage_margin=voltage_margin, workspace=ws,
        sample_period=sample_period,
    )

