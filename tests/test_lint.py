"""The whole tree passes the linter.

Ruff with ruff.toml: pycodestyle + pyflakes at 99 columns and pep257 docstrings, as ament_flake8
and ament_pep257 check ROS 2 Python packages.
"""
from __future__ import annotations

import subprocess
import sys

from ros_testing import ROOT


def test_the_tree_passes_the_linter():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format",
                           "concise", "."],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (
        "ruff check found problems (fix them, or `ruff check --fix`):\n"
        f"{done.stdout}{done.stderr}")
