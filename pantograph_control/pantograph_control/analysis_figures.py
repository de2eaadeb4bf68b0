"""The figures of a bag analysis (report sections 5, 6, 7; PNG, matplotlib Agg).

Joint angles vs reference, the end-effector path vs reference, motor voltages, tracking errors.
Angles in deg, end-effector positions and errors in mm, voltages in V, times in s.
"""
from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .bag_analysis import Analysis

__all__ = ["write_figures"]


def _stride(n: int, limit: int = 20000) -> int:
    return max(1, n // limit)


def _label(ax, ylabel: str) -> None:
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def _finish(axes, t0: float, title: str) -> None:
    """Return a column of joint axes: the time label under the last, ``title`` over the first."""
    axes[-1, 0].set_xlabel(f"time [s] from {t0:.3f}")
    axes[0, 0].set_title(title)


def write_figures(analysis: Analysis, out_dir, prefix: str = "") -> list[pathlib.Path]:
    """PNG figures of the report's kinds in ``out_dir``.

    Joints (angles vs reference), xy (path vs reference), voltages, errors. Returns the files
    written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = analysis.series
    t = s["t"]
    k = _stride(t.size)
    tt = t[::k] - t[0]
    names = analysis.joint_names
    files = []

    def save(fig, name):
        fig.tight_layout()
        path = out / f"{prefix}{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)

    nj = s["position"].shape[1]
    fig, axes = plt.subplots(nj, 1, sharex=True, figsize=(8, 2.6 * nj), squeeze=False)
    for j in range(nj):
        ax = axes[j, 0]
        ax.plot(tt, np.degrees(s["position"][::k, j]), label="measured")
        ax.plot(tt, np.degrees(s["reference"][::k, j]), "--", label="reference")
        _label(ax, f"{names[j]} [deg]")
    _finish(axes, t[0], "joint angles vs reference")
    save(fig, "joints")

    fig, ax = plt.subplots(figsize=(6, 6))
    if s["path"].size:
        ax.plot(s["path"][:, 0] * 1e3, s["path"][:, 1] * 1e3, ":", color="0.5", label="path")
    if np.isfinite(s["ee_ref"]).any():
        ax.plot(s["ee_ref"][::k, 0] * 1e3, s["ee_ref"][::k, 1] * 1e3, "--", label="reference")
    ax.plot(s["ee"][::k, 0] * 1e3, s["ee"][::k, 1] * 1e3, label="measured (FK)")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("end-effector path vs reference")
    save(fig, "xy")

    fig, axes = plt.subplots(nj, 1, sharex=True, figsize=(8, 2.4 * nj), squeeze=False)
    lim = float(s["voltage_limit"])
    for j in range(nj):
        ax = axes[j, 0]
        if np.isfinite(s["voltage_cmd"][:, j]).any():
            ax.plot(tt, s["voltage_cmd"][::k, j], label="commanded")
        if np.isfinite(s["voltage_applied"][:, j]).any():
            ax.plot(tt, s["voltage_applied"][::k, j], "--", label="applied")
        for sign in (-1, 1):
            ax.axhline(sign * lim, color="0.6", lw=0.8)
        _label(ax, f"{names[j]} [V]")
    _finish(axes, t[0], "motor voltages")
    save(fig, "voltages")

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for j in range(nj):
        ax1.plot(tt, np.degrees(s["reference"][::k, j] - s["position"][::k, j]), label=names[j])
    ax1.set_ylabel("joint error [deg]")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    err = np.hypot(s["ee_ref"][::k, 0] - s["ee"][::k, 0], s["ee_ref"][::k, 1] - s["ee"][::k, 1])
    ax2.plot(tt, err * 1e3, color="C2")
    ax2.set_ylabel("end-effector error [mm]")
    ax2.set_xlabel(f"time [s] from {t[0]:.3f}")
    ax2.grid(alpha=0.3)
    ax1.set_title("tracking errors")
    save(fig, "errors")
    return files

