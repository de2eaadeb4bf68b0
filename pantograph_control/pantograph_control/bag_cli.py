"""What the bag commands ``analyze`` and ``identify`` share.

The progress bar of a long read, the time bases of a record, and the arguments every bag command
takes.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

__all__ = ["ProgressBar", "TIME_BASES", "add_time_argument", "bag_argument_parser"]

#: Time axes of a record: the joint_states header stamps, or the tick index times the period.
TIME_BASES = ("stamp", "ticks")


class ProgressBar:
    """A plain progress bar on stderr, ``label [#####-----]  50 % (n/total)``.

    Called as ``bar(done, total)``; draws only when ``total >= min_total`` (long bags), redraws at
    most once per percent. :meth:`close` ends the line.
    """

    def __init__(self, label: str, stream=None, min_total: int = 20000, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.min_total = int(min_total)
        self.width = int(width)
        self._last = -1
        self._drawn = False

    def __call__(self, done: int, total: int) -> None:
        if total < self.min_total or total <= 0:
            return
        pct = int(100 * done / total)
        if pct == self._last:
            return
        self._last = pct
        filled = int(self.width * done / total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'-' * (self.width - filled)}] "
                          f"{pct:3d} % ({done}/{total})")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


def bag_argument_parser(prog: str, description: str, out_help: str) -> argparse.ArgumentParser:
    """Return a parser with the arguments of every bag command.

    The bag, ``--out`` (``out_help``) and ``--json``.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("bag", type=pathlib.Path, help="rosbag2 directory (MCAP or sqlite3)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help=out_help)
    parser.add_argument("--json", type=pathlib.Path, default=None,
                        help="write the results as JSON")
    return parser


def add_time_argument(parser: argparse.ArgumentParser) -> None:
    """``--time stamp|ticks`` (:data:`TIME_BASES`)."""
    parser.add_argument("--time", choices=TIME_BASES, default="stamp",
                        help="time axis: header stamps (default; hardware, lockstep simulator) or "
                             "ticks (the simulator in real-time mode)")
