"""SVG and DXF drawings -> :class:`~pantograph_kinematics.job.Job` (pure Python, no ROS import).

Units: m in the job, m/s feeds.

* SVG (``svgelements``): every shape element -- ``path`` (lines, arcs, quadratic and cubic
  Beziers, close), ``line``, ``polyline``, ``polygon``, ``rect`` (rounded too), ``circle``,
  ``ellipse`` -- with its transforms, in document order. Lengths: the document's
  ``width``/``height`` with their physical units map its ``viewBox``; without them a user unit
  is a CSS px (1/96 in). The SVG's y axis points down; the job's points up (y -> -y), so the
  drawing is seen as on the screen. ``text`` and ``image`` are refused (convert text to paths).
* DXF (``ezdxf``, text DXF): ``LINE``, ``ARC``, ``CIRCLE``, ``LWPOLYLINE`` (with bulges) and
  ``SPLINE`` of the model space, in file order; any other entity is refused with its handle.
  Lengths from ``$INSUNITS`` (in, ft, mm, cm, m; unitless is read as ``dxf_unitless`` m,
  default mm). Z is ignored: the drawing is projected onto XY; an ARC, CIRCLE or LWPOLYLINE in
  a plane tilted out of XY is refused, one seen from below (extrusion -Z) is mirrored correctly.

Circular arcs stay exact :class:`~pantograph_kinematics.job.Arc` (a circle under a uniform
transform, an SVG ``A`` with rx = ry, DXF ARC/CIRCLE/bulges; never the libraries' display
Beziers). Beziers, splines and elliptical arcs are flattened into lines whose distance from the
curve is at most ``tolerance`` (default 1e-5 m = 0.01 mm), by bounds that hold, not by sampling:
Beziers by de Casteljau subdivision until the control points lie within the tolerance of the
chord (the curve lies in their convex hull); elliptical arcs with chords no longer than
sqrt(8 tolerance rho_min) (rho_min the smallest radius of curvature). Non-cubic or rational
splines use ezdxf's adaptive flattening at the same distance.

Each drawn figure (an SVG subpath, a chain of DXF entities that meet end to start) becomes:
a rapid travel with the tool up to its start (none before the first: the job starts there),
the pen-down tool event, its motions at ``feed``, the pen-up tool event. Every item names its
element: the SVG ``id`` or ``<tag> #k`` (k-th element, 1-based), the DXF ``TYPE #handle``.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .job import (
    BLEND,
    Blend,
    Item,
    Job,
    JobError,
    Line,
    MIN_SEGMENT_LENGTH,
    Source,
    ToolEvent,
    decode_job_bytes,
    make_arc,
)

Point = Tuple[float, float]
_JOIN = 1e-7  # m: figures whose ends are closer are drawn without lifting the tool


@dataclass(frozen=True)
class VectorOptions:
    """``feed`` (m/s, default 0.025 = F1500 mm/min) of the drawn motions.

    ``blend`` their path-control mode; ``tolerance`` (m) of the flattening; ``ppi`` of an SVG px;
    ``dxf_unitless`` (m per drawing unit) when a DXF has no $INSUNITS.
    """

    feed: float = 0.025
    blend: Blend = BLEND
    tolerance: float = 1e-5
    ppi: float = 96.0
    dxf_unitless: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("feed", "tolerance", "ppi", "dxf_unitless"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v <= 0
            ):
                raise ValueError(f"VectorOptions.{name} must be finite and > 0, got {v!r}")


# ------------------------------------------------------------------------------------------
# flattening with a guaranteed bound

def flatten_cubic(p0, p1, p2, p3, tolerance: float, _depth: int = 0) -> List[Point]:
    """Return the points of lines within ``tolerance`` of the cubic Bezier p0..p3.

    The points come after ``p0`` and end with ``p3`` (de Casteljau subdivision until both inner
    control points are within the tolerance of the chord; the curve lies in the control points'
    convex hull).
    """
    p0, p1, p2, p3 = (np.asarray(p, dtype=float) for p in (p0, p1, p2, p3))
    chord = p3 - p0
    L = math.hypot(chord[0], chord[1])
    if L > 0:
        n = np.array([-chord[1], chord[0]]) / L
        d = max(abs(float(np.dot(p1 - p0, n))), abs(float(np.dot(p2 - p0, n))))
        # control points beyond the chord's ends also bound the distance to the segment
        t1, t2 = float(np.dot(p1 - p0, chord)) / L, float(np.dot(p2 - p0, chord)) / L
        d = max(d, -t1, -t2, t1 - L, t2 - L)
    else:
        d = max(math.hypot(*(p1 - p0)), math.hypot(*(p2 - p0)))
    if d <= tolerance or _depth >= 24:
        return [(float(p3[0]), float(p3[1]))]
    q0, q1, q2 = 0.5 * (p0 + p1), 0.5 * (p1 + p2), 0.5 * (p2 + p3)
    r0, r1 = 0.5 * (q0 + q1), 0.5 * (q1 + q2)
    m = 0.5 * (r0 + r1)
    return flatten_cubic(p0, q0, r0, m, tolerance, _depth + 1) + flatten_cubic(
        m, r1, q2, p3, tolerance, _depth + 1
    )


def ellipse_steps(sigma_max: float, sigma_min: float, sweep_t: float, tolerance: float) -> int:
    """Return the number of equal parameter steps over ``sweep_t`` within ``tolerance``.

    ``sweep_t`` in rad of the ellipse parameter: the chords stay within ``tolerance`` of an ellipse
    with semi-axes sigma_max >= sigma_min: each chord is at most sigma_max dt long and deviates at
    most chord^2 / (8 rho_min), rho_min = sigma_min^2 / sigma_max.
    """
    rho_min = sigma_min * sigma_min / sigma_max
    max_chord = math.sqrt(8.0 * tolerance * rho_min)
    return max(1, int(math.ceil(sigma_max * abs(sweep_t) / max_chord)))


# ------------------------------------------------------------------------------------------
# figures -> job

class _Figures:
    """Collects motions per figure and writes the job items (travels, pen events)."""

    def __init__(self, options: VectorOptions, fmt: str, name: str) -> None:
        self.opt = options
        self.fmt = fmt
        self.name = name
        self.items: List[Item] = []
        self.pos: Optional[Point] = None
        self.start: Optional[Point] = None
        self.down = False

    def _travel_to(self, p: Point, src: Source) -> None:
        if self.pos is None:
            self.start = p
            self.pos = p
        elif math.hypot(p[0] - self.pos[0], p[1] - self.pos[1]) > _JOIN:
            if self.down:
                self.items.append(ToolEvent("pen", False, src))
                self.down = False
            self.items.append(Line(self.pos, p, False, True, None, self.opt.blend, src))
            self.pos = p
        if not self.down:
            self.items.append(ToolEvent("pen", True, src))
            self.down = True

    def line(self, a: Point, b: Point, src: Source) -> None:
        if math.hypot(b[0] - a[0], b[1] - a[1]) <= MIN_SEGMENT_LENGTH:
            return
        self._travel_to(a, src)
        self.items.append(Line(self.pos, b, True, False, self.opt.feed, self.opt.blend, src))
        self.pos = b

    def polyline(self, pts: Sequence[Point], src: Source) -> None:
        for a, b in zip(pts[:-1], pts[1:]):
            self.line(a, b, src)

    def arc(self, a: Point, b: Point, center: Point, ccw: bool, full: bool, src: Source) -> None:
        r = math.hypot(a[0] - center[0], a[1] - center[1])
        if r <= MIN_SEGMENT_LENGTH:
            return
        self._travel_to(a, src)
        start = self.pos
        end = start if full else b
        self.items.append(
            make_arc(
                start, end, center, ccw, full, tool_down=True, rapid=False, feed=self.opt.feed,
                blend=self.opt.blend, source=src,
            )
        )
        self.pos = end

    def job(self, what: str) -> Job:
        if self.down:
            self.items.append(ToolEvent("pen", False, self.items[-1].source))
            self.down = False
        if self.start is None:
            raise JobError(Source(), f"empty job: the {what} has nothing to draw")
        return Job(tuple(self.items), self.start, self.fmt, self.name)


def _arc_dir(center, a, b, mid) -> bool:
    """Return True when the arc from a to b through mid runs counter-clockwise.

    All three are seen from center.
    """
    a0 = math.atan2(a[1] - center[1], a[0] - center[0])
    a1 = math.atan2(b[1] - center[1], b[0] - center[0])
    am = math.atan2(mid[1] - center[1], mid[0] - center[0])
    ccw_sweep = (a1 - a0) % (2 * math.pi) or 2 * math.pi
    return ((am - a0) % (2 * math.pi)) <= ccw_sweep


# ------------------------------------------------------------------------------------------
# SVG

def parse_svg(data, options: Optional[VectorOptions] = None, name: str = "") -> Job:
    """Return an SVG document (str or bytes) as a :class:`Job`.

    Or :class:`JobError` naming the element (or the line and column of malformed XML).
    """
    import svgelements as se  # imported here: only SVG jobs need it
    from xml.etree.ElementTree import ParseError

    opt = options or VectorOptions()
    text = decode_job_bytes(
        data if isinstance(data, (bytes, bytearray)) else str(data).encode("utf-8")
    )
    try:
        doc = se.SVG.parse(io.StringIO(text), reify=True, ppi=opt.ppi)
    except ParseError as exc:
        line, col = getattr(exc, "position", (None, None))
        raise JobError(
            Source(line, None if col is None else col + 1), f"not a valid SVG (XML): {exc}"
        ) from None
    except Exception as exc:  # svgelements raises plain exceptions on malformed attributes
        raise JobError(Source(), f"not a valid SVG: {type(exc).__name__}: {exc}") from None
    if not isinstance(doc, se.SVG):
        raise JobError(Source(), "not an SVG document (no <svg> root element)")
    m_per_px = 0.0254 / opt.ppi
    tol_px = opt.tolerance / m_per_px
    fig = _Figures(opt, "svg", name)

    def to_m(p) -> Point:
        return (float(p[0]) * m_per_px, -float(p[1]) * m_per_px)

    count = 0
    for el in doc.elements():
        if isinstance(el, (se.SVG, se.Group)) or not isinstance(el, (se.Shape, se.Text, se.Image)):
            continue
        count += 1
        tag = (
            el.values.get("tag", type(el).__name__.lower())
            if hasattr(el, "values")
            else type(el).__name__.lower()
        )
        src = Source(element=(f"'{el.id}'" if getattr(el, "id", None) else f"<{tag}> #{count}"))
        if isinstance(el, (se.Text, se.Image)):
            raise JobError(
                src, f"<{tag}> elements cannot be drawn: convert text and images to paths"
            )
        try:
            path = el if isinstance(el, se.Path) else se.Path(el)
            segments = list(path.segments())
        except Exception as exc:
            raise JobError(src, f"cannot read its geometry: {type(exc).__name__}: {exc}") from None
        for seg in segments:
            if isinstance(seg, se.Move) or seg.start is None or seg.end is None:
                continue
            a, b = to_m(seg.start), to_m(seg.end)
            if isinstance(seg, (se.Line, se.Close)):
                fig.line(a, b, src)
            elif isinstance(seg, se.Arc):
                c = np.array([seg.center.x, seg.center.y])
                M = np.array(
                    [[seg.prx.x - c[0], seg.pry.x - c[0]], [seg.prx.y - c[1], seg.pry.y - c[1]]]
                )
                sv = np.linalg.svd(M, compute_uv=False)
                if sv[1] <= 0:
                    fig.line(a, b, src)
                elif sv[0] - sv[1] <= 1e-9 * sv[0]:
                    center = to_m(c)
                    full = (
                        math.hypot(b[0] - a[0], b[1] - a[1]) <= MIN_SEGMENT_LENGTH
                        and abs(seg.sweep) > math.pi
                    )
                    mid = to_m(seg.point(0.5))
                    if full:
                        q = to_m(seg.point(0.25))
                        fig.arc(
                            a, a, center, _arc_dir(center, a, to_m(seg.point(0.5)), q), True, src
                        )
                    else:
                        fig.arc(a, b, center, _arc_dir(center, a, b, mid), False, src)
                else:
                    n = ellipse_steps(float(sv[0]), float(sv[1]), float(seg.sweep), tol_px)
                    pts = seg.npoint(np.linspace(0.0, 1.0, n + 1))
                    fig.polyline([a] + [to_m(p) for p in pts[1:-1]] + [b], src)
            elif isinstance(seg, (se.CubicBezier, se.QuadraticBezier)):
                if isinstance(seg, se.QuadraticBezier):
                    q0, q1, q2 = (np.array([p.x, p.y]) for p in (seg.start, seg.control, seg.end))
                    ctrl = (q0, q0 + 2.0 / 3.0 * (q1 - q0), q2 + 2.0 / 3.0 * (q1 - q2), q2)
                else:
                    ctrl = tuple(
                        np.array([p.x, p.y])
                        for p in (seg.start, seg.control1, seg.control2, seg.end)
                    )
                pts = flatten_cubic(*ctrl, tol_px)
                fig.polyline([a] + [to_m(p) for p in pts[:-1]] + [b], src)
            else:
                raise JobError(src, f"unsupported path segment {type(seg).__name__}")
    return fig.job("SVG")


# ------------------------------------------------------------------------------------------
# DXF

_DXF_UNITS = {1: 0.0254, 2: 0.3048, 4: 1e-3, 5: 1e-2, 6: 1.0}
_DXF_TYPES = ("LINE", "ARC", "CIRCLE", "LWPOLYLINE", "SPLINE")


def parse_dxf(data, options: Optional[VectorOptions] = None, name: str = "") -> Job:
    """Return a text DXF (str or bytes) as a :class:`Job`.

    Or raise :class:`JobError` naming the entity.
    """
    import ezdxf  # imported here: only DXF jobs need it
    from ezdxf.math import bulge_to_arc

    opt = options or VectorOptions()
    text = decode_job_bytes(
        data if isinstance(data, (bytes, bytearray)) else str(data).encode("utf-8")
    )
    try:
        doc = ezdxf.read(io.StringIO(text))
    except Exception as exc:  # DXFStructureError, DXFVersionError, ValueError on bad tags
        raise JobError(Source(), f"not a valid DXF: {type(exc).__name__}: {exc}") from None
    code = int(doc.header.get("$INSUNITS", 0) or 0)
    if code == 0:
        unit = opt.dxf_unitless
    elif code in _DXF_UNITS:
        unit = _DXF_UNITS[code]
    else:
        raise JobError(
            Source(),
            f"unsupported DXF drawing unit $INSUNITS = {code} (in, ft, mm, cm, m are read)",
        )
    tol = opt.tolerance / unit
    fig = _Figures(opt, "dxf", name)

    def to_m(p) -> Point:
        return (float(p[0]) * unit, float(p[1]) * unit)

    for e in doc.modelspace():
        kind = e.dxftype()
        src = Source(element=f"{kind} #{e.dxf.handle}")
        if kind not in _DXF_TYPES:
            raise JobError(src, f"unsupported DXF entity {kind} (read: {', '.join(_DXF_TYPES)})")
        extrusion = (
            tuple(e.dxf.get("extrusion", (0.0, 0.0, 1.0)))
            if kind in ("ARC", "CIRCLE", "LWPOLYLINE")
            else (0.0, 0.0, 1.0)
        )  # LINE and SPLINE are in world coordinates
        if abs(extrusion[0]) > 1e-12 or abs(extrusion[1]) > 1e-12:
            raise JobError(src, f"entity not in the XY plane (extrusion {extrusion})")
        flip = extrusion[2] < 0  # OCS with -Z: x mirrored, arcs run clockwise in the WCS
        try:
            if kind == "LINE":
                fig.line(to_m(e.dxf.start), to_m(e.dxf.end), src)
            elif kind in ("ARC", "CIRCLE"):
                ocs = e.ocs()
                c = to_m(ocs.to_wcs(e.dxf.center))
                r = float(e.dxf.radius) * unit
                if kind == "CIRCLE":
                    a = (c[0] + r, c[1])
                    fig.arc(a, a, c, not flip, True, src)
                else:
                    a, b = to_m(e.start_point), to_m(e.end_point)
                    full = math.hypot(b[0] - a[0], b[1] - a[1]) <= MIN_SEGMENT_LENGTH
                    fig.arc(a, b, c, not flip, full, src)
            elif kind == "LWPOLYLINE":
                ocs = e.ocs()
                pts = [(float(x), float(y), float(bu)) for x, y, bu in e.get_points("xyb")]
                if e.closed and pts:
                    pts.append(pts[0])
                for (x0, y0, bulge), (x1, y1, _) in zip(pts[:-1], pts[1:]):
                    a = to_m(ocs.to_wcs((x0, y0, e.dxf.elevation)))
                    b = to_m(ocs.to_wcs((x1, y1, e.dxf.elevation)))
                    if abs(bulge) < 1e-12:
                        fig.line(a, b, src)
                    else:
                        center, _, _, _ = bulge_to_arc((x0, y0), (x1, y1), bulge)
                        cw = to_m(ocs.to_wcs((center[0], center[1], e.dxf.elevation)))
                        fig.arc(a, b, cw, (bulge > 0) != flip, False, src)
            else:  # SPLINE
                bs = e.construction_tool()
                if bs.degree == 3 and not bs.is_rational and bs.is_clamped:
                    pts: List[Point] = []
                    for bez in bs.bezier_decomposition():
                        ctrl = [(p[0], p[1]) for p in bez]
                        if not pts:
                            pts.append(ctrl[0])
                        pts += flatten_cubic(*ctrl, tol)
                else:
                    pts = [(p[0], p[1]) for p in bs.flattening(tol, segments=8)]
                fig.polyline([to_m(p) for p in pts], src)
        except JobError:
            raise
        except Exception as exc:
            raise JobError(src, f"cannot read its geometry: {type(exc).__name__}: {exc}") from None
    return fig.job("DXF")


__all__ = ["VectorOptions", "ellipse_steps", "flatten_cubic", "parse_dxf", "parse_svg"]
