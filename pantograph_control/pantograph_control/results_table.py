"""The main job's output: the results table and each experiment's figure.

The table has one mode, or a column per mode with the ratio to lockstep; each figure shows the
joint angles, the applied voltage and the end effector against its reference (deg, V, cm; time in
s). The rows carry their own units.
"""
from __future__ import annotations

import math
import pathlib
from typing import TYPE_CHECKING

from pantograph_control.experiments import DEG, Row, window

if TYPE_CHECKING:
    from pantograph_control.experiments import Segment
    from pantograph_control.figure_worker import FigureWorker


def aligned(lines: list) -> str:
    """Return rows of cells (the first the header) as left-aligned text columns.

    A rule goes under the header.
    """
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(lines[0]))]
    out = []
    for k, line in enumerate(lines):
        out.append("  ".join(str(c).ljust(w) for c, w in zip(line, widths)).rstrip())
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def format_table(rows: list[Row]) -> str:
    header = ("experiment", "section", "metric", "report", "ours", "unit", "spec")
    lines = [header] + [(r.experiment, r.section, r.metric, r.report, r.format_ours(), r.unit,
                         "" if r.passed is None else ("ok" if r.passed else "FAIL")) for r in rows]
    return aligned(lines)


def write_figures(spans: list[tuple[str, float, float, Segment]], out: pathlib.Path,
                  worker: FigureWorker) -> None:
    """One figure per experiment (name, t0, t1, its Segment), drawn by ``worker``.

    Joint angles (and references), voltages; XY for paths. Each shows its own experiment's messages
    only (an experiment without joint_states gets none).
    """
    out.mkdir(parents=True, exist_ok=True)
    for name, t0, t1, data in spans:
        joint = window(data.joint, t0, t1)
        if len(joint) == 0:
            continue
        path = out / (name.replace(" ", "_").replace("(", "").replace(")", "").replace(",", "")
                      .replace("+", "").replace("__", "_") + ".png")
        worker.submit(experiment_figure, path, name, t0, joint, window(data.state, t0, t1),
                      window(data.ref_ee, t0, t1), window(data.ee, t0, t1))


def experiment_figure(path: pathlib.Path, name: str, t0: float, joint, state, ref_ee,
                      ee) -> pathlib.Path:
    """Draw one experiment's figure (its Segment's windows as arrays) to ``path``; return it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if len(ref_ee) > 10 else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 3.8))
    ax = axes[0]
    for j, color in ((0, "tab:blue"), (1, "tab:orange")):
        ax.plot(joint[:, 0] - t0, joint[:, 1 + j] / DEG, color=color, label=f"theta_{'AB'[j]}")
        if len(state):
            ax.plot(state[:, 0] - t0, state[:, 1 + j] / DEG, "--", color=color, alpha=0.7,
                    label=f"ref {'AB'[j]}")
    ax.set_xlabel("t [s]"), ax.set_ylabel("angle [deg]")
    ax.grid(alpha=0.3), ax.legend(fontsize=7)
    ax = axes[1]
    ax.plot(joint[:, 0] - t0, joint[:, 3], label="V_A")
    ax.plot(joint[:, 0] - t0, joint[:, 4], label="V_B")
    ax.set_xlabel("t [s]"), ax.set_ylabel("applied voltage [V]")
    ax.grid(alpha=0.3), ax.legend(fontsize=7)
    if panels == 3:
        ax = axes[2]
        ax.plot(ref_ee[:, 1] * 100, ref_ee[:, 2] * 100, "k--", label="reference")
        ax.plot(ee[:, 1] * 100, ee[:, 2] * 100, label="end effector")
        ax.set_aspect("equal"), ax.set_xlabel("x [cm]"), ax.set_ylabel("y [cm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ratio_text(value: float, base: float) -> str:
    if not (math.isfinite(value) and math.isfinite(base)) or base == 0.0:
        return "-"
    return f"{value / base:.2f}"


def combined_table(results: dict[str, dict]) -> str:
    """One table over several modes.

    A column per mode and, beside each real-time mode, the ratio of its figure to the lockstep one;
    mode-independent rows (the pure core) show once.
    """
    modes = list(results)
    base_mode = "lockstep" if "lockstep" in results else None
    keyed: dict[tuple[str, str], dict[str, dict]] = {}
    order: list[tuple[str, str]] = []
    for mode in modes:
        for row in results[mode]["rows"]:
            key = (row["experiment"], row["metric"])
            if key not in keyed:
                keyed[key] = {}
                order.append(key)
            keyed[key][mode] = row
    header = ["experiment", "section", "metric", "report", "unit"]
    for mode in modes:
        header.append(mode)
        if base_mode and mode != base_mode:
            header.append(f"{mode}/{base_mode}")
    header.append("spec (" + " ".join(modes) + ")")
    lines = [header]
    for key in order:
        by_mode = keyed[key]
        first = next(iter(by_mode.values()))
        line = [first["experiment"], first["section"], first["metric"], first["report"],
                first["unit"]]
        independent = first.get("mode_independent", False)
        specs = []
        for mode in modes:
            row = by_mode.get(mode)
            value = row["ours"] if row else math.nan
            if row is None and independent:
                line.append("")  # shown once, in the mode that ran it
            else:
                line.append("n/a" if row is None or not math.isfinite(value) else f"{value:.4g}")
            if base_mode and mode != base_mode:
                base = by_mode.get(base_mode)
                line.append("" if independent or row is None or base is None
                            else ratio_text(value, base["ours"]))
            if row is not None and row["passed"] is not None:
                specs.append("ok" if row["passed"] else "FAIL")
            elif row is not None:
                specs.append("")
        line.append(" ".join(s or "-" for s in specs) if any(specs) else "")
        lines.append(line)
    return aligned(lines)
