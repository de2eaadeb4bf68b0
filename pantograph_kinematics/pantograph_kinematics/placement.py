"""Placing a job in the safe workspace: scale, rotate, translate, and check it.

Pure Python/numpy, no ROS import. Units: m, rad.

:func:`largest_safe_square` is the largest axis-aligned square inside the
:class:`~pantograph_kinematics.workspace.Workspace` (a grid search at ``resolution`` with a
summed-area table, then the half-size refined by bisection against the workspace's own check of
the square's border). :func:`place_job` maps a job by p -> s R(rotation) p + t:

* ``fit``: rotated, then scaled uniformly and centred so that its bounding box (travels
  included) fills the largest safe square less ``margin`` on each side;
* ``center``: rotated, scaled by ``scale``, centred in that square;
* ``explicit``: ``scale``, ``rotation`` (about the job's origin) and ``translation`` as given.

Then every motion, travels included, is checked with :meth:`Workspace.check_path` at
``spacing`` (default 0.2 mm) -- not only the bounding box. A job that leaves the workspace is
refused with a :class:`~pantograph_kinematics.job.JobError` naming the violated constraint
(``constraint``) and the line/element of the first sample outside; nothing is returned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Optional, Tuple

import numpy as np

from .job import Job, JobError
from .workspace import Workspace

Point = Tuple[float, float]
PLACEMENT_MODES = ("fit", "center", "explicit")
#: Most samples the workspace check of a placed job may take (a job longer than
#: MAX_CHECK_SAMPLES x spacing is refused: no drawing on this workspace is near that long).
MAX_CHECK_SAMPLES = 5_000_000


@dataclass(frozen=True)
class Square:
    """Axis-aligned square: centre (m) and side (m)."""

    center: Point
    side: float

    @property
    def bounds(self) -> Tuple[float, float, float, float]:
        h = 0.5 * self.side
        return (self.center[0] - h, self.center[1] - h, self.center[0] + h, self.center[1] + h)

    def border(self, spacing: float) -> np.ndarray:
        """Points (N, 2) m around the border at most ``spacing`` apart."""
        x0, y0, x1, y1 = self.bounds
        n = max(4, int(math.ceil(self.side / spacing)))
        t = np.linspace(0.0, 1.0, n, endpoint=False)
        return np.concatenate([
            np.stack([x0 + t * self.side, np.full(n, y0)], -1),
            np.stack([np.full(n, x1), y0 + t * self.side], -1),
            np.stack([x1 - t * self.side, np.full(n, y1)], -1),
            np.stack([np.full(n, x0), y1 - t * self.side], -1),
        ])


@lru_cache(maxsize=8)
def _largest_square(linkage, limits, resolution: float) -> Square:
    ws = Workspace(linkage, limits)
    X, Y, inside = ws.grid(resolution)
    ok = inside.astype(np.int32)
    sat = np.zeros((ok.shape[0] + 1, ok.shape[1] + 1), dtype=np.int64)
    sat[1:, 1:] = ok.cumsum(0).cumsum(1)

    def squares(k: int):
        """Boolean map of grid squares of k x k points all inside (index: top-left corner)."""
        s = sat[k:, k:] - sat[:-k, k:] - sat[k:, :-k] + sat[:-k, :-k]
        return s == k * k

    if not ok.any():
        raise ValueError("the workspace has no safe point on the grid")
    lo, hi = 1, min(ok.shape)
    while lo < hi:  # largest k with some k x k all-inside block
        mid = (lo + hi + 1) // 2
        if squares(mid).any():
            lo = mid
        else:
            hi = mid - 1
    k = lo
    found = np.argwhere(squares(k))
    # of the equal squares take the one whose centre has the largest workspace margin
    best, best_m = None, -np.inf
    for i, j in found[:: max(1, len(found) // 50)]:
        cx = X[i, j] + 0.5 * (k - 1) * resolution
        cy = Y[i, j] + 0.5 * (k - 1) * resolution
        m = float(ws.min_margin(cx, cy))
        if m > best_m:
            best, best_m = (cx, cy), m
    cx, cy = best
    step = min(resolution, 2e-4)

    def safe(h: float) -> bool:
        return not ws.check_path(Square((cx, cy), 2 * h).border(step))

    lo_h, hi_h = 0.0, 0.5 * (k + 1) * resolution
    if safe(hi_h):
        lo_h = hi_h
    else:
        for _ in range(40):
            mid = 0.5 * (lo_h + hi_h)
            if safe(mid):
                lo_h = mid
            else:
                hi_h = mid
            if hi_h - lo_h < 1e-6:
                break
    return Square((float(cx), float(cy)), 2.0 * lo_h)


def largest_safe_square(workspace: Optional[Workspace] = None, resolution: float = 1e-3) -> Square:
    """Return the largest axis-aligned square whose border lies in the safe workspace.

    To about ``resolution`` m in position, 2 um in size; its border checked at 0.2 mm.
    """
    ws = workspace or Workspace()
    return _largest_square(ws.linkage, ws.limits, float(resolution))


@dataclass(frozen=True)
class Placement:
    """How to place a job (see the module docstring): ``mode`` fit / center / explicit.

    ``scale`` (center, explicit); ``rotation`` rad; ``translation`` m (explicit); ``margin`` m
    (fit: kept free inside the square on each side).
    """

    mode: str = "fit"
    scale: float = 1.0
    rotation: float = 0.0
    translation: Point = (0.0, 0.0)
    margin: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in PLACEMENT_MODES:
            raise ValueError(
                f"placement mode must be one of {', '.join(PLACEMENT_MODES)}, got {self.mode!r}"
            )
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"placement scale must be finite and > 0, got {self.scale!r}")
        if not math.isfinite(self.rotation):
            raise ValueError(f"placement rotation must be finite, got {self.rotation!r}")
        if len(self.translation) != 2 or not all(
            math.isfinite(float(v)) for v in self.translation
        ):
            raise ValueError(
                f"placement translation must be two finite numbers (m), got {self.translation!r}"
            )
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"placement margin must be >= 0 m, got {self.margin!r}")


@dataclass(frozen=True)
class PlacedJob:
    """A job in the workspace frame and the transform that put it there.

    p_workspace = scale R(rotation) p_job + translation.
    """

    job: Job
    scale: float
    rotation: float
    translation: Point
    square: Square


def check_job(job: Job, workspace: Optional[Workspace] = None, spacing: float = 2e-4) -> None:
    """Raise :class:`JobError` if any motion of ``job`` leaves the safe workspace.

    Checked at points ``spacing`` m apart; the error (with ``constraint``) names the line or
    element of the first sample outside.
    """
    ws = workspace or Workspace()
    if job.length / spacing > MAX_CHECK_SAMPLES:
        raise JobError(None, f"job is {job.length:.3f} m long, too long to check at "
                             f"{spacing * 1e3:g} mm (more than {MAX_CHECK_SAMPLES} samples)")
    samples = job.sample(spacing)
    violations = ws.check_path(samples.xy)
    if not violations:
        return
    first = min(violations, key=lambda v: v.index)
    item = job.items[int(samples.item[first.index])]
    x, y = samples.xy[first.index]
    others = sorted({v.constraint for v in violations} - {first.constraint})
    more = f" (also violated: {', '.join(others)})" if others else ""
    raise JobError(item.source, f"the placed job leaves the safe workspace at x = {x * 1e3:.3f} "
                                f"mm, y = {y * 1e3:.3f} mm: {first.constraint} violated by "
                                f"{_margin(first)}{more}", constraint=first.constraint)


def _margin(v) -> str:
    if v.constraint == "unreachable":
        return f"{v.margin * 1e3:.3f} mm (out of reach)"
    if v.constraint == "not_finite":
        return "a non-finite coordinate"
    return f"{math.degrees(v.margin):.3f} deg"


def place_job(
    job: Job, workspace: Optional[Workspace] = None, placement: Optional[Placement] = None,
    spacing: float = 2e-4,
) -> PlacedJob:
    """``job`` placed in the workspace as ``placement`` says and checked along its path.

    :class:`JobError` if it does not fit (nothing is returned then).
    """
    ws = workspace or Workspace()
    pl = placement or Placement()
    square = largest_safe_square(ws)
    if pl.mode == "explicit":
        s, t = pl.scale, (float(pl.translation[0]), float(pl.translation[1]))
    else:
        x0, y0, x1, y1 = job.transformed(1.0, pl.rotation).bounds()
        size = max(x1 - x0, y1 - y0)
        if pl.mode == "fit":
            room = square.side - 2.0 * pl.margin
            if room <= 0:
                raise JobError(None, f"margin {pl.margin * 1e3:.3f} mm leaves no room in the "
                                     f"largest safe square (side {square.side * 1e3:.3f} mm)",
                               constraint="margin")
            s = room / size if size > 0 else 1.0
        else:
            s = pl.scale
        t = (square.center[0] - s * 0.5 * (x0 + x1), square.center[1] - s * 0.5 * (y0 + y1))
    placed = job.transformed(s, pl.rotation, t)
    check_job(placed, ws, spacing)
    return PlacedJob(placed, s, pl.rotation, t, square)


__all__ = ["MAX_CHECK_SAMPLES", "PLACEMENT_MODES", "PlacedJob", "Placement", "Square", "check_job",
           "largest_safe_square", "place_job"]
