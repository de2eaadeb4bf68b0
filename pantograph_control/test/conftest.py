"""Fixtures of the controller node tests that build a node in-process (callbacks called directly).

``context``: an rclpy context of the test's own, initialised and shut down around it. Discovery
stays on this machine (DESIGN section 7) for any test here that creates a node.
"""
import os

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture
def context():
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def fresh_python():
    """Run ``code`` in a fresh interpreter with this package first on the path.

    Return the JSON value its last printed line holds (the import checks: which heavy modules a
    path loads).
    """
    import json
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]

    def run(code: str):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root),
                                                           os.environ.get("PYTHONPATH", "")]))
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                             check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    return run
