"""Bench-only monkeypatches that emulate hot-spot fixes before they land in the stack.

``--patched`` (bench_loop, bench_lockstep, bench_callbacks) applies what is listed here to the
running process only, so a benchmark can show what a recommended fix would buy before anyone
edits the stack. Every fix recommended in BENCHMARKS.md so far has landed (BENCHMARKS.md, "Fixes
applied"; the last, the ik's cached parameters, in 3127a61), so there is nothing to apply: the
flag is kept for the next recommendation, and ``--patched`` runs measure the stack as it is.
"""
from __future__ import annotations

APPLIED: list[str] = []


def apply() -> list[str]:
    """Apply every patch once (idempotent); returns their descriptions (none at present)."""
    return list(APPLIED)
