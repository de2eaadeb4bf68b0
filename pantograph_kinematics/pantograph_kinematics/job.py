"""A CNC job: the ordered segments a planner drives, in m in the robot's workspace frame.

Pure Python/numpy, no ROS import. Units: m, m/s, rad, s.

A :class:`Job` is an ordered tuple of items, each carrying its :class:`Source` (G-code line and
column, or SVG/DXF element):

* :class:`Line` and :class:`Arc` -- motions. An arc is exact: centre, radius, signed sweep
  (> 0 counter-clockwise), start and end points. Each motion says whether the tool is down
  (drawing) or up (a travel), whether it is a rapid (G0: no programmed feed, the planner's
  fastest) and otherwise its programmed feed in m/s, and its :class:`Blend` (G61 exact stop,
  G61.1 exact path, G64 P Q).
* :class:`ToolEvent` -- a tool output switched between motions: ``output="spindle"`` (M3 on,
  M5 off) or ``output="pen"`` (the tool lowered or raised, from Z in G-code; from the start and
  end of each drawn figure in SVG/DXF).
* :class:`Dwell` (G4) and :class:`ProgramStop` (M0, M1).

Consecutive motions are continuous: each starts where the previous one ended, and
:attr:`Job.start` is where the first one starts (the planner approaches it from wherever the tool
is). :meth:`Job.sample` gives points at a spacing for checks and figures; :meth:`Job.transformed`
applies a similarity (uniform scale, rotation, translation) that keeps arcs exact.

Bad input raises :class:`JobError` (a ValueError) whose message starts with where the problem
is; the parsers return a whole job or nothing. :func:`read_job_text` refuses, before reading a
file, anything larger than :data:`MAX_JOB_BYTES`, and refuses binary content.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from typing import List, Optional, Tuple, Union

import numpy as np

Point = Tuple[float, float]

#: Largest job file accepted (bytes): 10 MB, about 300 000 lines of G-code. A larger file is
#: refused from its size before any of it is read.
MAX_JOB_BYTES = 10_000_000
#: Shortest motion kept (m); shorter moves (repeated points) are dropped.
MIN_SEGMENT_LENGTH = 1e-9

FORMATS = ("gcode", "svg", "dxf")
_EXTENSIONS = {
    ".gcode": "gcode", ".nc": "gcode", ".ngc": "gcode", ".tap": "gcode", ".gc": "gcode",
    ".cnc": "gcode", ".svg": "svg", ".dxf": "dxf",
}


@dataclass(frozen=True)
class Source:
    """Where an item or an error comes from.

    A G-code line and column (1-based), or an SVG/DXF element (its id, or tag and position), and
    the G-code ``N`` word if the line had one.
    """

    line: Optional[int] = None
    column: Optional[int] = None
    element: Optional[str] = None
    n: Optional[int] = None

    def __str__(self) -> str:
        parts = []
        if self.line is not None:
            parts.append(f"line {self.line}")
            if self.column is not None:
                parts.append(f"column {self.column}")
        if self.element is not None:
            parts.append(f"element {self.element}")
        return ", ".join(parts) if parts else "job"


class JobError(ValueError):
    """A job that cannot be run.

    ``source`` says where (line/column or element), ``reason`` what, ``constraint`` the violated
    workspace constraint (placement); ``str()`` is ``"<source>: <reason>"``.
    """

    def __init__(
        self, source: Optional[Source], reason: str, constraint: Optional[str] = None
    ) -> None:
        self.source = source if source is not None else Source()
        self.reason = reason
        # the violated workspace constraint, for a job that does not fit
        self.constraint = constraint
        super().__init__(f"{self.source}: {reason}")


@dataclass(frozen=True)
class Blend:
    """Path-control mode of a motion's end corner (LinuxCNC's meaning).

    ``mode``: ``"exact_stop"`` (G61: stop at the end of the motion), ``"exact_path"`` (G61.1:
    follow the programmed corner exactly, without a stop if the plan allows) or ``"blend"``
    (G64: round the corner within ``p`` m of it; ``p`` None = as fast as possible, the
    planner's choice; ``q`` m: consecutive motions within ``q`` of a line may be merged).
    """

    mode: str = "blend"
    p: Optional[float] = None
    q: Optional[float] = None

    def __post_init__(self) -> None:
        if self.mode not in ("exact_stop", "exact_path", "blend"):
            raise ValueError(
                f"Blend.mode must be exact_stop, exact_path or blend, got {self.mode!r}"
            )
        for name in ("p", "q"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"Blend.{name} must be a length >= 0 m, got {v!r}")


EXACT_STOP = Blend("exact_stop")
EXACT_PATH = Blend("exact_path")
BLEND = Blend("blend")


def _pt(p) -> Point:
    return (float(p[0]), float(p[1]))


@dataclass(frozen=True)
class Line:
    """Straight motion from ``start`` to ``end`` (m)."""

    start: Point
    end: Point
    tool_down: bool
    rapid: bool
    feed: Optional[float]  # m/s; None for a rapid
    blend: Blend
    source: Source

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    def points(self, s: np.ndarray) -> np.ndarray:
        """Positions (N, 2) m at arc lengths s (m) from the start."""
        L = self.length
        u = np.asarray(s, dtype=float) / L if L > 0 else np.zeros_like(np.asarray(s, dtype=float))
        p0, p1 = np.array(self.start), np.array(self.end)
        return p0 + u[:, None] * (p1 - p0)

    def tangent(self, s: float = 0.0) -> Point:
        L = self.length
        return ((self.end[0] - self.start[0]) / L, (self.end[1] - self.start[1]) / L)

    def _mapped(self, f) -> "Line":
        return replace(self, start=f(self.start), end=f(self.end))


@dataclass(frozen=True)
class Arc:
    """Exact circular arc: ``center`` (m), ``radius`` (m).

    ``start_angle`` (rad, of the start point seen from the centre) and signed ``sweep`` (rad, > 0
    counter-clockwise, |sweep| <= 2 pi; 2 pi is a full circle). ``start`` and ``end`` are the end
    points (m).
    """

    start: Point
    end: Point
    center: Point
    radius: float
    start_angle: float
    sweep: float
    tool_down: bool
    rapid: bool
    feed: Optional[float]
    blend: Blend
    source: Source

    @property
    def ccw(self) -> bool:
        return self.sweep > 0.0

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    def points(self, s: np.ndarray) -> np.ndarray:
        phi = (
            self.start_angle
            + math.copysign(1.0, self.sweep) * np.asarray(s, dtype=float) / self.radius
        )
        return np.stack(
            [
                self.center[0] + self.radius * np.cos(phi),
                self.center[1] + self.radius * np.sin(phi),
            ],
            -1,
        )

    def tangent(self, s: float = 0.0) -> Point:
        sg = math.copysign(1.0, self.sweep)
        phi = self.start_angle + sg * s / self.radius
        return (-sg * math.sin(phi), sg * math.cos(phi))

    def _mapped(self, f, scale: float, rotation: float) -> "Arc":
        return replace(
            self, start=f(self.start), end=f(self.end), center=f(self.center),
            radius=self.radius * scale, start_angle=self.start_angle + rotation,
        )


@dataclass(frozen=True)
class ToolEvent:
    """A tool output switched between motions.

    ``output`` "spindle" (M3 on / M5 off) or "pen" (tool down / up).
    """

    output: str
    on: bool
    source: Source


@dataclass(frozen=True)
class Dwell:
    """G4: wait ``seconds`` (s) at rest."""

    seconds: float
    source: Source


@dataclass(frozen=True)
class ProgramStop:
    """M0 (``optional`` False) or M1 (``optional`` True): stop at rest until resumed."""

    optional: bool
    source: Source


Motion = Union[Line, Arc]
Item = Union[Line, Arc, ToolEvent, Dwell, ProgramStop]


@dataclass(frozen=True)
class JobSamples:
    """Points along a job's motions: ``xy`` (N, 2) m.

    ``item`` (N,) the index in :attr:`Job.items` of the motion each point lies on; ``tool_down``
    (N,) bool; ``s`` (N,) arc length from the job's start (m).
    """

    xy: np.ndarray
    item: np.ndarray
    tool_down: np.ndarray
    s: np.ndarray


@dataclass(frozen=True)
class Job:
    """An ordered job (see the module docstring).

    ``format``: gcode, svg or dxf; ``name``: the file or a label; ``start``: where the first motion
    starts (m).
    """

    items: Tuple[Item, ...]
    start: Point
    format: str = "gcode"
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", tuple(self.items))
        pos = self.start
        for it in self.items:
            if isinstance(it, (Line, Arc)):
                if math.hypot(it.start[0] - pos[0], it.start[1] - pos[1]) > 1e-9:
                    raise ValueError(
                        f"{it.source}: motion starts at {it.start}, not where the previous one "
                        f"ended {pos}"
                    )
                pos = it.end

    @property
    def motions(self) -> List[Motion]:
        return [it for it in self.items if isinstance(it, (Line, Arc))]

    @property
    def tool_events(self) -> List[Tuple[int, ToolEvent]]:
        """(index in :attr:`items`, event) for every tool output switch."""
        return [(i, it) for i, it in enumerate(self.items) if isinstance(it, ToolEvent)]

    @property
    def end(self) -> Point:
        m = self.motions
        return m[-1].end if m else self.start

    @property
    def length(self) -> float:
        """Total length of the motions (m), travels included."""
        return float(sum(m.length for m in self.motions))

    @property
    def drawn_length(self) -> float:
        """Length of the motions with the tool down (m)."""
        return float(sum(m.length for m in self.motions if m.tool_down))

    def bounds(self) -> Tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) m of every motion, arcs by their exact extremes."""
        xs: List[float] = [self.start[0]]
        ys: List[float] = [self.start[1]]
        for m in self.motions:
            xs += [m.start[0], m.end[0]]
            ys += [m.start[1], m.end[1]]
            if isinstance(m, Arc):
                for k in range(4):  # axis extremes the arc passes through
                    phi = k * 0.5 * math.pi
                    rel = (phi - m.start_angle) * math.copysign(1.0, m.sweep) % (2.0 * math.pi)
                    if rel <= abs(m.sweep):
                        xs.append(m.center[0] + m.radius * math.cos(phi))
                        ys.append(m.center[1] + m.radius * math.sin(phi))
        return (min(xs), min(ys), max(xs), max(ys))

    def sample(self, spacing: float = 1e-4) -> JobSamples:
        """Points along every motion at most ``spacing`` m apart (arc length).

        Each motion's end points included.
        """
        if not (isinstance(spacing, (int, float)) and math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be a positive length in m, got {spacing!r}")
        xy = [np.array([self.start], dtype=float)]
        idx = [np.array([-1])]
        down = [np.array([False])]
        s_all = [np.zeros(1)]
        s0 = 0.0
        for i, it in enumerate(self.items):
            if not isinstance(it, (Line, Arc)):
                continue
            L = it.length
            n = max(1, int(math.ceil(L / spacing)))
            s = np.linspace(0.0, L, n + 1)[1:]
            xy.append(it.points(s))
            idx.append(np.full(n, i))
            down.append(np.full(n, it.tool_down))
            s_all.append(s0 + s)
            s0 += L
        first = next((i for i, it in enumerate(self.items) if isinstance(it, (Line, Arc))), -1)
        idx[0][0] = first
        return JobSamples(
            np.concatenate(xy), np.concatenate(idx), np.concatenate(down), np.concatenate(s_all)
        )

    def transformed(
        self, scale: float = 1.0, rotation: float = 0.0, translation: Point = (0.0, 0.0)
    ) -> "Job":
        """Return the job mapped by p -> scale R(rotation) p + translation.

        scale > 0, rotation rad, translation m. Arcs stay exact arcs with the same direction;
        feeds, dwells and blend tolerances (tool-space quantities) are unchanged.
        """
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be finite and > 0, got {scale!r}")
        if not math.isfinite(rotation) or not all(math.isfinite(t) for t in translation):
            raise ValueError("rotation and translation must be finite")
        c, sn = math.cos(rotation), math.sin(rotation)
        tx, ty = float(translation[0]), float(translation[1])

        def f(p: Point) -> Point:
            return (scale * (c * p[0] - sn * p[1]) + tx, scale * (sn * p[0] + c * p[1]) + ty)

        items: List[Item] = []
        for it in self.items:
            if isinstance(it, Line):
                items.append(it._mapped(f))
            elif isinstance(it, Arc):
                items.append(it._mapped(f, scale, rotation))
            else:
                items.append(it)
        return Job(tuple(items), f(self.start), self.format, self.name)


def make_arc(
    start: Point, end: Point, center: Point, ccw: bool, full: bool, *, tool_down: bool,
    rapid: bool, feed: Optional[float], blend: Blend, source: Source,
) -> Arc:
    """Return an :class:`Arc` from its end points, centre and direction.

    The radius is the start's; ``full``: a whole circle, start = end.
    """
    r = math.hypot(start[0] - center[0], start[1] - center[1])
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    two_pi = 2.0 * math.pi
    if full:
        sweep = two_pi
    else:
        a1 = math.atan2(end[1] - center[1], end[0] - center[0])
        d = (a1 - a0) % two_pi  # counter-clockwise angle from start to end, in [0, 2 pi)
        sweep = d if ccw else (two_pi - d) % two_pi
        if sweep == 0.0:
            sweep = two_pi
    if not ccw:
        sweep = -sweep
    return Arc(
        _pt(start), _pt(end), _pt(center), r, a0, sweep, tool_down, rapid, feed, blend, source
    )


def detect_format(name: str) -> str:
    """Gcode / svg / dxf from a file name's extension."""
    ext = os.path.splitext(name)[1].lower()
    if ext not in _EXTENSIONS:
        raise JobError(Source(), f"cannot tell the format of {name!r} from its extension "
                                 f"(known: {', '.join(sorted(_EXTENSIONS))}); give the format")
    return _EXTENSIONS[ext]


def decode_job_bytes(data: bytes, max_bytes: int = MAX_JOB_BYTES) -> str:
    """Job bytes as text (UTF-8, a BOM allowed), refusing too large, empty.

    NUL-containing or non-UTF-8 input with the line and column of the first bad byte.
    """
    if len(data) > max_bytes:
        raise JobError(
            Source(), f"job is {len(data)} bytes, larger than the limit of {max_bytes} bytes"
        )
    if not data.strip():
        raise JobError(Source(), "empty job")
    bad = data.find(b"\x00")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        bad = exc.start if bad < 0 else min(bad, exc.start)
        text = None
    if bad >= 0:
        line = data.count(b"\n", 0, bad) + 1
        col = bad - (data.rfind(b"\n", 0, bad) + 1) + 1
        raise JobError(
            Source(line, col), f"binary content (byte 0x{data[bad]:02x}): not a text job"
        )
    for i, ch in enumerate(text):
        if ch < " " and ch not in "\t\r\n\f\v":
            line = text.count("\n", 0, i) + 1
            col = i - (text.rfind("\n", 0, i) + 1) + 1
            raise JobError(
                Source(line, col),
                f"binary content (control character 0x{ord(ch):02x}): not a text job",
            )
    return text


def read_job_text(path: str, max_bytes: int = MAX_JOB_BYTES) -> str:
    """Return a job file's text; its size is checked (os.stat) before anything is read."""
    try:
        size = os.stat(path).st_size
    except OSError as exc:
        raise JobError(Source(), f"cannot read job file {path!r}: {exc.strerror}") from exc
    if size > max_bytes:
        raise JobError(
            Source(),
            f"job file {path!r} is {size} bytes, larger than the limit of {max_bytes} bytes",
        )
    with open(path, "rb") as fh:
        data = fh.read(max_bytes + 1)
    return decode_job_bytes(data, max_bytes)


__all__ = [
    "Arc", "BLEND", "Blend", "Dwell", "EXACT_PATH", "EXACT_STOP", "FORMATS", "Item", "Job",
    "JobError", "JobSamples", "Line", "MAX_JOB_BYTES", "Motion", "ProgramStop", "Source",
    "ToolEvent", "decode_job_bytes", "detect_format", "make_arc", "read_job_text",
]
