"""Repair the CMake export files of the ROS 2 Jazzy PyPI wheels (DESIGN section 7).

The message wheels were built on a manylinux host whose Python lives in /opt/python/cp311-cp311;
their exported ``*.cmake`` files name that host's Python include and numpy include directories,
which do not exist here and break CMake's generate step when a package (pantograph_msgs) depends on
them. This rewrites those paths to the local interpreter's include directory and numpy's include
directory. It is idempotent: a second run finds nothing to change.

Usage: python scripts/repair_cmake_paths.py VENV_DIR
"""
from __future__ import annotations

import pathlib
import sys
import sysconfig

BUILD_HOST_PREFIX = "/opt/python/cp311-cp311"


def local_replacements() -> dict[str, str]:
    """Map each build-host path found in the wheels to the path of this interpreter."""
    import numpy

    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = f"{BUILD_HOST_PREFIX}/lib/{version}/site-packages"
    return {
        f"{site}/numpy/_core/include": numpy.get_include(),
        f"{BUILD_HOST_PREFIX}/include/{version}": sysconfig.get_paths()["include"],
    }


def repair(venv: pathlib.Path) -> int:
    """Rewrite build-host paths in ``venv/share/**/*.cmake``; return how many files changed."""
    replacements = local_replacements()
    changed = 0
    for path in (venv / "share").rglob("*.cmake"):
        text = path.read_text()
        if BUILD_HOST_PREFIX not in text:
            continue
        new = text
        for old, local in replacements.items():
            new = new.replace(old, local)
        if BUILD_HOST_PREFIX in new:
            raise SystemExit(
                f"{path}: unknown build-host path left after repair; update {__file__}")
        path.write_text(new)
        changed += 1
    return changed


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    count = repair(pathlib.Path(sys.argv[1]))
    print(f"repair_cmake_paths: {count} file(s) rewritten")
