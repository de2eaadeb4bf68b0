"""Fixtures for the cross-package and end-to-end tests (helpers live in ros_testing.py)."""
from __future__ import annotations

import os
from typing import Callable, Iterator

import pytest

from ros_testing import Process


@pytest.fixture(scope="session")
def rclpy_context() -> Iterator[None]:
    import rclpy

    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture
def test_node(rclpy_context):
    import rclpy

    node = rclpy.create_node(f"test_probe_{os.getpid()}", namespace="/pantograph")
    yield node
    node.destroy_node()


@pytest.fixture
def start_process(tmp_path) -> Iterator[Callable[..., Process]]:
    started: list[Process] = []

    def start(*argv: str) -> Process:
        process = Process(list(argv), tmp_path / f"proc{len(started)}.log")
        started.append(process)
        return process

    yield start
    for process in started:
        process.kill()




@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the test item (``item.rep_call``).

    For fixtures that add context after a failure (test_faults_kill.py prints the nodes' Python
    stacks).
    """
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)
