"""Where the main job draws its figures: in a process of its own beside lockstep, or at once.

In lockstep the experiments' time is the simulator's ticks, so a second process drawing the
figures (matplotlib: 0.2-1.5 s of CPU each) while the next experiment runs changes no figure and
takes the drawing off the job's wall time on a machine with a second core. In real time the
drawing would take CPU from the stack the job measures: there :class:`FigureWorker` draws in the
calling thread, when the job asks for it (after the experiments).

A figure is a module-level function and picklable arguments (numpy arrays, paths, strings); it
returns the path it wrote. The process is spawned, so it imports the caller's ``__main__`` again
(multiprocessing's rule: a script that runs the main job keeps its work under ``if __name__ ==
"__main__"``); if the process dies, the figures left are drawn in the caller.
"""
from __future__ import annotations

import pathlib
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Callable


class FigureWorker:
    """Draw figures in one background process (``background``) or in the caller's thread."""

    def __init__(self, background: bool) -> None:
        self.background = background
        self._pool: ProcessPoolExecutor | None = None
        self._pending: list[tuple[Future, Callable, tuple]] = []
        self._written: list[pathlib.Path] = []

    def submit(self, draw: Callable[..., pathlib.Path], *args) -> None:
        """Draw ``draw(*args)``: queued to the background process, or now."""
        if not self.background:
            self._written.append(draw(*args))
            return
        if self._pool is None:
            import multiprocessing

            # spawn: a fork of a process whose DDS and executor threads run copies their locks
            self._pool = ProcessPoolExecutor(max_workers=1,
                                             mp_context=multiprocessing.get_context("spawn"))
        try:
            self._pending.append((self._pool.submit(draw, *args), draw, args))
        except BrokenProcessPool:
            self._pending.append((None, draw, args))

    def finish(self) -> list[pathlib.Path]:
        """Wait for every queued figure (a drawing's error raised here); return paths in order."""
        try:
            for future, draw, args in self._pending:
                try:
                    self._written.append(future.result() if future is not None else draw(*args))
                except BrokenProcessPool:  # the process died: drawn here
                    self._written.append(draw(*args))
        finally:
            self.close()
        return list(self._written)

    def close(self) -> None:
        """Stop the background process (figures queued and not yet drawn are dropped)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
