"""The shortened soak of bench/soak.py (issue 9; RELIABILITY.md).

The stack at the control rate (1 kHz, simulator in lockstep) following one long circle, 3 s of
warm-up then 5 s sampled every second: the memory Python holds does not grow, ticks advanced
without a command show no trend, the end state (tracking error, driver state) equals the start's.
The 10-minute soak is ``python bench/soak.py --duration 600``.
"""
from __future__ import annotations

import importlib.util
import sys

from ros_testing import ROOT


def load_soak():
    spec = importlib.util.spec_from_file_location("bench_soak", ROOT / "bench" / "soak.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_soak"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_short_soak_memory_deadlines_and_end_state(rclpy_context):
    soak = load_soak()
    # lockstep: the loop's dynamics (and its end state) do not depend on the shared machine's load
    result = soak.soak(duration=5.0, interval=1.0, rate=1000.0, warmup=3.0, mode="lockstep")
    assert len(result.samples) >= 4
    failed = {name: result.reasons[name] for name, ok in result.verdicts.items() if not ok}
    assert not failed, failed
