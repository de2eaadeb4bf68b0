"""figure_worker.FigureWorker (figures beside lockstep) and main_job_stack.TickFuture."""
from __future__ import annotations

import os

import numpy as np
import pytest

from pantograph_control.figure_worker import FigureWorker
from pantograph_control.results_table import experiment_figure


def _figure_args(path):
    t = np.linspace(0.0, 1.0, 50)
    joint = np.column_stack([t, np.sin(t), np.cos(t), t, -t])
    state = np.column_stack([t, np.sin(t), np.cos(t), t, t, t, t, t])
    ee = np.column_stack([t, 0.1 + 0.01 * t, 0.15 + 0.01 * t])
    return path, "an experiment", 0.0, joint, state, ee, ee


def _pid_figure(path):
    path.write_text(str(os.getpid()))
    return path


def _failing(path):
    raise ValueError("no data")


@pytest.mark.parametrize("background", [False, True])
def test_figures_are_drawn_in_order_in_the_caller_or_in_a_process_of_their_own(tmp_path,
                                                                              background):
    worker = FigureWorker(background=background)
    worker.submit(experiment_figure, *_figure_args(tmp_path / "a.png"))
    worker.submit(_pid_figure, tmp_path / "pid.txt")
    if not background:  # drawn at once
        assert (tmp_path / "a.png").stat().st_size > 1000
    written = worker.finish()
    assert written == [tmp_path / "a.png", tmp_path / "pid.txt"]
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    drawn_by = int((tmp_path / "pid.txt").read_text())
    assert (drawn_by != os.getpid()) == background


def test_a_failing_figure_is_raised_by_finish_and_the_process_stops(tmp_path):
    worker = FigureWorker(background=True)
    worker.submit(_failing, tmp_path / "x.png")
    with pytest.raises(ValueError, match="no data"):
        worker.finish()
    assert worker._pool is None


def test_the_tick_future_completes_only_when_armed_and_keeps_the_clock():
    from pantograph_control.main_job_stack import TickFuture

    class Sim:
        def __init__(self):
            self.clock = []
            self.on_stamp = self.clock.append

    sim = Sim()
    ticks = TickFuture(sim)
    first = ticks.arm()
    sim.on_stamp(10)
    assert first.done() and first.result() == 10
    stale = ticks.arm()
    ticks.disarm()
    sim.on_stamp(20)
    assert not stale.done()  # given up: never completed later
    fresh = ticks.arm()
    sim.on_stamp(30)
    assert fresh.done() and fresh.result() == 30
    assert sim.clock == [10, 20, 30]  # the simulator's own clock hook on every tick
