"""One entry point for job input: a file or a text, G-code, SVG or DXF -> a placed, checked job.

Pure Python, no ROS import. :func:`load_job` reads (refusing a file larger than
:data:`~pantograph_kinematics.job.MAX_JOB_BYTES` from its size, before reading it) and parses;
:func:`load_placed_job` also places the job in the safe workspace
(:mod:`~pantograph_kinematics.placement`). Both return everything or raise
:class:`~pantograph_kinematics.job.JobError`.
"""
from __future__ import annotations

from typing import Optional

from .gcode import GcodeOptions, parse_gcode
from .job import (
    FORMATS, MAX_JOB_BYTES, Job, JobError, Source, decode_job_bytes, detect_format, read_job_text,
)
from .placement import PlacedJob, Placement, place_job
from .vector_jobs import VectorOptions, parse_dxf, parse_svg
from .workspace import Workspace


def parse_job(text, format: str, name: str = "", gcode_options: Optional[GcodeOptions] = None,
              vector_options: Optional[VectorOptions] = None) -> Job:
    """Return a job from its text (str or bytes) in ``format`` (gcode, svg, dxf)."""
    if format not in FORMATS:
        raise JobError(Source(), f"unknown job format {format!r} (known: {', '.join(FORMATS)})")
    if isinstance(text, (bytes, bytearray)):
        text = decode_job_bytes(bytes(text))
    if format == "gcode":
        return parse_gcode(text, gcode_options, name)
    if format == "svg":
        return parse_svg(text, vector_options, name)
    return parse_dxf(text, vector_options, name)


def load_job(
    path: str, format: Optional[str] = None, max_bytes: int = MAX_JOB_BYTES, **options
) -> Job:
    """Return a job from a file.

    ``format`` from the extension when not given (.ngc .nc .gcode .tap .gc .cnc, .svg, .dxf);
    ``options``: ``gcode_options``, ``vector_options``.
    """
    fmt = format or detect_format(path)
    return parse_job(read_job_text(path, max_bytes), fmt, name=path, **options)


def load_placed_job(path: str, format: Optional[str] = None, workspace: Optional[Workspace] = None,
                    placement: Optional[Placement] = None, **options) -> PlacedJob:
    """:func:`load_job`, then :func:`~pantograph_kinematics.placement.place_job`."""
    return place_job(load_job(path, format, **options), workspace, placement)


__all__ = ["load_job", "load_placed_job", "parse_job"]
