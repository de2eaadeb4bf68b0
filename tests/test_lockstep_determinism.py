"""Lockstep is deterministic: the same closed loop over topics, run twice, gives identical samples.

Equal seeds give identical plant samples (pantograph_sim tests); here the whole loop (simulator,
observer, controller over real topics) is run twice in lockstep from the same start, and every
joint_states sample must be bit-identical. (Its speed is a benchmark: BENCHMARKS.md, lockstep.)
"""
from __future__ import annotations

import math

import numpy as np

from ros_testing import lockstep_step_response

RATE = 500.0
TICKS = 1000  # 2 s of simulated time


def run_once(test_node) -> np.ndarray:
    return lockstep_step_response(test_node, RATE, TICKS)


def test_lockstep_closed_loop_is_reproducible(test_node):
    first = run_once(test_node)
    second = run_once(test_node)
    assert len(first) == TICKS and len(second) == TICKS
    assert np.abs(first[:, 2]).max() > math.radians(20.0), (
        "the joints did not move: nothing was compared")
    assert np.array_equal(first, second), "two lockstep runs differ"
