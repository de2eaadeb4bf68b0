"""Draw the safe workspace (Cartesian) and its joint-space map, like report Figures 8-9.

Usage::

    python -m pantograph_kinematics.workspace_map --bar-length 0.1524 --out figures/

writes ``workspace_cartesian.png`` and ``workspace_joints.png`` into ``--out``. The safe set
is the one of :class:`~pantograph_kinematics.workspace.Workspace` (report section 3 with the
DESIGN section 6 errata); the home pose, the three test points of report 5.4 and the default
shapes (square of 5.5, circle of 6.7, figure eight) are drawn on top. No ROS import.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .kinematics import Linkage, inverse_kinematics, linkage_points
from .workspace import Workspace, WorkspaceLimits, report_test_points

_BOUNDARY_STYLE = {
    "lambda_a_min": ("tab:orange", "lambda_A = min"),
    "lambda_a_max": ("tab:red", "lambda_A = max"),
    "lambda_b_min": ("tab:purple", "lambda_B = min"),
    "lambda_b_max": ("tab:brown", "lambda_B = max"),
    "alpha_min": ("tab:green", "alpha = min"),
    "theta_a_min": ("tab:gray", "theta_a limits"),
    "theta_a_max": ("tab:gray", None),
    "theta_b_min": ("tab:olive", "theta_b limits"),
    "theta_b_max": ("tab:olive", None),
}
_SHAPE_STYLES = ("k--", "m-.", "c-")


def _shapes(ws: Workspace) -> List[tuple]:
    """(label, xy (N, 2)) of the default shapes that fit the workspace."""
    from . import paths

    out = []
    for label, make in (
        ("square 2.5 cm (5.5)", lambda: paths.square(workspace=ws)),
        ("circle r = 2 cm (6.7)", lambda: paths.circle(workspace=ws)),
        ("figure eight", lambda: paths.lissajous(workspace=ws)),
    ):
        try:
            out.append((label, make().xy))
        except ValueError:
            pass  # a shape that does not fit this linkage is simply not drawn
    return out


def _save(plt, fig, ax, labels: Tuple[str, str, str], path: str) -> str:
    """Label (x label, y label, title), grid and legend ``ax``, write ``fig`` to ``path``."""
    xlabel, ylabel, title = labels
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def draw(
    linkage: Linkage, limits: WorkspaceLimits, out_dir: str, resolution: Optional[float] = None
) -> List[str]:
    """Write the two PNG maps into ``out_dir`` and return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ws = Workspace(linkage, limits)
    L = linkage.bar_length
    res = resolution if resolution is not None else L / 300.0
    os.makedirs(out_dir, exist_ok=True)
    files = []

    # ---------------- Cartesian workspace (Figure 8 left / 9b)
    xs = np.arange(-0.5 * L, 2.5 * L + res, res)
    ys = np.arange(-0.5 * L, 2.0 * L + res, res)
    X, Y = np.meshgrid(xs, ys)
    inside = ws.contains(X, Y)
    margins = ws.margins(X, Y)
    fig, ax = plt.subplots(figsize=(8, 6.5))
    ax.contourf(X, Y, inside.astype(float), levels=[0.5, 1.5], colors=["#9ec5ff"])
    for name, m in margins.items():
        # draw each constraint's zero line only where all the others hold: the active
        # part of the boundary (like the report's red outline), free of angle-wrap artefacts
        others = np.ones_like(inside)
        for other, mo in margins.items():
            if other != name:
                others &= mo >= 0
        masked = np.where(others, m, np.nan)
        color, label = _BOUNDARY_STYLE[name]
        if np.any(masked < 0) and np.any(masked > 0):
            ax.contour(X, Y, masked, levels=[0.0], colors=[color], linewidths=2.0)
            if label:
                ax.plot([], [], color=color, lw=2, label=f"boundary: {label}")
    pts = linkage_points(0.0, 0.0, linkage)
    chain = np.stack([pts.A, pts.C, pts.E, pts.D, pts.B])
    ax.plot(chain[:, 0], chain[:, 1], "k-o", lw=2, ms=4, label="linkage at home")
    ax.plot(*pts.E, "k*", ms=12, label=f"home ({L:.4f}, {L:.4f}) m")
    tp = report_test_points()
    ax.plot(tp[:, 0], tp[:, 1], "rx", ms=9, mew=2, label="report 5.4 test points")
    shapes = _shapes(ws)
    for (label, xy), style in zip(shapes, _SHAPE_STYLES):
        ax.plot(xy[:, 0], xy[:, 1], style, lw=1.2, label=label)
    ax.set_aspect("equal")
    files.append(_save(plt, fig, ax, ("x [m]", "y [m]", f"Safe workspace (blue), L_b = {L:.4f} m"),
                       os.path.join(out_dir, "workspace_cartesian.png")))

    # ---------------- joint space (Figure 8 right / 9a)
    span = math.radians(1.0)
    ta = np.arange(limits.theta_a_min - 10 * span, limits.theta_a_max + 10 * span, span / 4)
    tb = np.arange(limits.theta_b_min - 10 * span, limits.theta_b_max + 10 * span, span / 4)
    TA, TB = np.meshgrid(ta, tb)
    ok = ws.contains_joints(TA, TB)
    fig, ax = plt.subplots(figsize=(7, 6.5))
    ax.contourf(
        np.degrees(TA), np.degrees(TB), ok.astype(float), levels=[0.5, 1.5], colors=["#9ec5ff"]
    )
    box = np.array([
        [limits.theta_a_min, limits.theta_b_min], [limits.theta_a_max, limits.theta_b_min],
        [limits.theta_a_max, limits.theta_b_max], [limits.theta_a_min, limits.theta_b_max],
        [limits.theta_a_min, limits.theta_b_min],
    ])
    ax.plot(np.degrees(box[:, 0]), np.degrees(box[:, 1]), "r-", lw=1, label="joint limits")
    ax.plot(0, 0, "k*", ms=12, label="home (0, 0)")
    qa, qb = inverse_kinematics(tp[:, 0], tp[:, 1], linkage, nan_on_invalid=True)
    ax.plot(np.degrees(qa), np.degrees(qb), "rx", ms=9, mew=2, label="report 5.4 test points")
    for (label, xy), style in zip(shapes, _SHAPE_STYLES):
        qa, qb = inverse_kinematics(xy[:, 0], xy[:, 1], linkage)
        ax.plot(np.degrees(qa), np.degrees(qb), style, lw=1.2, label=label)
    files.append(_save(plt, fig, ax, ("theta_a [deg]", "theta_b [deg]", "Safe joint set (blue)"),
                       os.path.join(out_dir, "workspace_joints.png")))
    return files


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="workspace_map",
        description="Draw the pantograph's safe workspace and joint-space map (report Figures "
                    "8-9) to PNG.",
    )
    parser.add_argument(
        "--bar-length", type=float, default=Linkage().bar_length, help="L_b in m (default 0.1524)"
    )
    parser.add_argument("--out", default=".", help="output directory (created if missing)")
    parser.add_argument(
        "--resolution", type=float, default=None, help="Cartesian grid step in m (default L_b/300)"
    )
    for side in ("a", "b"):
        parser.add_argument(
            f"--theta-{side}-min", type=float, default=-90.0, help=f"theta_{side} lower limit, deg"
        )
        parser.add_argument(
            f"--theta-{side}-max", type=float, default=90.0, help=f"theta_{side} upper limit, deg"
        )
    args = parser.parse_args(argv)
    try:
        linkage = Linkage(args.bar_length)
        limits = WorkspaceLimits.from_degrees(
            theta_a_min=args.theta_a_min, theta_a_max=args.theta_a_max,
            theta_b_min=args.theta_b_min, theta_b_max=args.theta_b_max,
        )
        if args.resolution is not None and not (
            math.isfinite(args.resolution) and args.resolution > 0
        ):
            raise ValueError(f"--resolution must be a positive length in m, got {args.resolution}")
    except ValueError as exc:
        parser.error(str(exc))
    for path in draw(linkage, limits, args.out, args.resolution):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
