"""Values the main job and the benches read from the stack's params file (pantograph.yaml).

The trajectory generator's rate [Hz] and the linkage bar length L_b [m].
"""
from __future__ import annotations

import pathlib


def generator_rate_in(params: pathlib.Path, loop_rate: float) -> float:
    """Return the trajectory generator's own rate in the params file, at most ``loop_rate`` [Hz].

    200 Hz in pantograph.yaml; the controller carries each reference forward to the loop's ticks.
    """
    import yaml

    own = yaml.safe_load(params.read_text()).get("/pantograph/trajectory_generator", {})
    return min(float(own.get("ros__parameters", {}).get("rate", loop_rate)), loop_rate)


def loop_rate_in(params: pathlib.Path) -> float:
    """Return the loop rate [Hz] of the driver, observer and controller in the params file.

    ``/**: rate``, 500 Hz in pantograph.yaml; 1000 Hz where the file sets none (the nodes' declared
    default).
    """
    import yaml

    common = yaml.safe_load(params.read_text()).get("/**", {}).get("ros__parameters", {})
    return float(common.get("rate", 1000.0))


def bar_length_in(params: pathlib.Path) -> float:
    """Return the linkage bar length L_b [m] of the params file.

    ``/**: bar_length``, which every node reads: the main job's IK targets, safe workspace and
    end-effector errors assume it.
    """
    import yaml

    common = yaml.safe_load(params.read_text()).get("/**", {}).get("ros__parameters", {})
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE

    return float(common.get("bar_length", DEFAULT_LINKAGE.bar_length))


def bar_length_note(bar_length: float, params: pathlib.Path) -> str:
    """One line naming the bar length the experiments assume (printed with the table)."""
    return (f"bar length L_b = {bar_length:.4f} m ({bar_length / 0.0254:.2f} in, bar_length in "
            f"{params.name}): "
            "the experiments' IK targets, safe workspace and end-effector errors assume it "
            "(0.1524 m puts the report's test points in the safe set; README 'Bar length')")


__all__ = ["bar_length_in", "bar_length_note", "generator_rate_in", "loop_rate_in"]
