"""Every executable declared in a setup.py is installed where ``ros2 run`` looks for it.

That is install/<pkg>/lib/<pkg>/<name>, and it starts: a node comes up in the ROS graph and shuts
down cleanly on SIGINT; a command-line tool answers --help.
"""
from __future__ import annotations

import ast
import configparser
import tempfile
import subprocess
import uuid

import pytest

from ros_testing import PACKAGES, ROOT, executable, wait_for

#: Executables that are ROS nodes: name -> (node name in the graph, extra --ros-args).
NODES = {
    "simulator": ("/pantograph/simulator", ["-p", "auto_enable:=true"]),
    "ik": ("/pantograph/ik", []),
    "trajectory_generator": ("/pantograph/trajectory_generator", []),
    "observer": ("/pantograph/observer", []),
    "controller": ("/pantograph/controller", []),
    "recorder": ("/pantograph/recorder", ["-p",
                                          f"path:={tempfile.mkdtemp(prefix='pantograph_test_')}/bag"]),
    "open_loop": ("/pantograph/open_loop", []),
}
#: Command-line tools (not nodes): they must answer --help with exit code 0.
TOOLS = {"design", "workspace_map", "analyze", "identify", "bringup", "main_job", "robustness",
         "run_job"}
#: The hardware driver: without the Quanser SDK it must refuse to start with a clear message.
HARDWARE = {"driver"}


def declared_executables() -> list[tuple[str, str]]:
    """(package, name) of every console script a package declares.

    In setup.cfg (``[options.entry_points]``) or in setup.py's ``entry_points`` (the other
    entry-point groups are plugins, not executables).
    """
    found = []
    for package in PACKAGES:
        cfg = configparser.ConfigParser()
        cfg.read(ROOT / package / "setup.cfg")
        scripts = cfg.get("options.entry_points", "console_scripts", fallback="")
        found += [(package, line.split("=")[0].strip()) for line in scripts.splitlines()
                  if "=" in line]
        tree = ast.parse((ROOT / package / "setup.py").read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.Dict):
                continue
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    for item in ast.walk(value):
                        if isinstance(item,
                                      ast.Constant) and isinstance(item.value,
                                                                   str) and " = " in item.value:
                            found.append((package, item.value.split(" = ")[0].strip()))
    return found


DECLARED = declared_executables()


def test_every_executable_is_classified():
    names = {name for _, name in DECLARED}
    # every package's executables are found, wherever they are declared
    assert {"ik", "trajectory_generator", "driver", "simulator", "controller", "bringup"} <= names
    assert names, "no executable declared"
    unknown = names - set(NODES) - TOOLS - HARDWARE
    assert not unknown, f"executables without a start-up test: {unknown}"


@pytest.mark.parametrize("package,name", DECLARED, ids=[n for _, n in DECLARED])
def test_installed_where_ros2_run_looks(package, name):
    path = executable(package, name)
    assert path.is_file(), f"{path} is missing: rebuild with scripts/bootstrap"
    assert path.stat().st_mode & 0o111, f"{path} is not executable"


NODE_CASES = [(p, n) for p, n in DECLARED if n in NODES]


@pytest.mark.parametrize("package,name", NODE_CASES, ids=[n for _, n in NODE_CASES])
def test_node_starts_and_stops_on_sigint(package, name, test_node, start_process):
    node_name, extra = NODES[name]
    # a name of this run's own (``-r __node:=``): a node of that name left in the graph by an
    # earlier process (its participant not yet gone) must not pass for this one; seen once: the
    # SIGINT reached the trajectory generator while it was still importing rclpy.action
    unique = f"{node_name.rsplit('/', 1)[1]}_{uuid.uuid4().hex[:8]}"
    node_name = f"{node_name.rsplit('/', 1)[0]}/{unique}"
    proc = start_process(str(executable(package, name)), "--ros-args", *extra, "-r",
                         f"__node:={unique}")

    def node_listed() -> bool:
        assert proc.popen.poll() is None, f"{name} exited early:\n{proc.output()}"
        listed = {f"{ns.rstrip('/')}/{n}" for n, ns in test_node.get_node_names_and_namespaces()}
        return node_name in listed

    wait_for(node_listed, 20.0, f"{node_name} in the graph")
    assert proc.interrupt() == 0, proc.output()


TOOL_CASES = [(p, n) for p, n in DECLARED if n in TOOLS]


@pytest.mark.parametrize("package,name", TOOL_CASES, ids=[n for _, n in TOOL_CASES])
def test_tool_answers_help(package, name):
    done = subprocess.run([str(executable(package, name)), "--help"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage" in done.stdout.lower()


@pytest.mark.parametrize("package,name", [(p, n) for p, n in DECLARED if n in HARDWARE])
def test_hardware_driver_without_sdk_fails_clearly(package, name):
    done = subprocess.run([str(executable(package, name))], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode != 0
    assert "Quanser" in done.stderr and "not installed" in done.stderr, done.stderr
