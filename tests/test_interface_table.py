"""The README's interface table lists every topic, service and action the nodes offer (item 9).

Compared with the endpoints of a running stack (every node in this process, the simulator in
lockstep), both ways. The standard endpoints of every node (/rosout, /parameter_events, the
parameter services, /clock of use_sim_time) are outside the table.
"""
from __future__ import annotations

import pathlib
import re

from rclpy.action.graph import get_action_server_names_and_types_by_node

from test_faults_common import CLI, Rig, params

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"
STANDARD = re.compile(
    r"^/rosout$|^/parameter_events$|^/clock$|/(get|set|list|describe)_parameters(_atomically)?$"
                      r"|/get_parameter_types$|/get_type_description$")


def table_names() -> set[str]:
    """Return the names in the first column of the README's interface table, fully qualified."""
    text = README.read_text()
    section = text[text.index("## Interface"):]
    section = section[:section.index("\n## ", 5)]
    names = set()
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        first = line.split("|")[1]
        prefix = ""
        for name in re.findall(r"`([^`]+)`", first):
            if name.startswith(".../"):
                name = prefix + name[4:]
            prefix = name.rsplit("/", 1)[0] + "/" if "/" in name else ""
            names.add(name if name.startswith("/") else "/pantograph/" + name)
    return names


def stack_names(rig: Rig) -> set[str]:
    names = set()
    for node in rig.nodes.values():
        names.update(pub.topic_name for pub in node.publishers)
        names.update(sub.topic_name for sub in node.subscriptions)
        names.update(node.resolve_service_name(srv.srv_name) for srv in node.services)
    # actions: rclpy keeps no name on its ActionServer; the graph has them by node
    for node in rig.nodes.values():
        for name, _types in get_action_server_names_and_types_by_node(rig.probe, node.get_name(),
                                                                      node.get_namespace()):
            names.add(name)
    return {n for n in names if not STANDARD.search(n)}


def test_the_readme_table_lists_every_endpoint_of_the_running_stack(rclpy_context):
    from pantograph_control.controller_node import ControllerNode
    from pantograph_control.observer_node import ObserverNode
    from pantograph_kinematics.ik_node import IkNode
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode
    from pantograph_sim.simulator_node import SimulatorNode

    rig = Rig()
    try:
        rig.add("sim", SimulatorNode(cli_args=CLI, parameter_overrides=params(mode="lockstep")))
        rig.add("observer", ObserverNode(cli_args=CLI))
        rig.add("controller", ControllerNode(cli_args=CLI,
                                             parameter_overrides=params(controller="mpc")))
        rig.add("ik", IkNode(cli_args=CLI))
        rig.add("generator", TrajectoryGeneratorNode(cli_args=CLI))
        rig.spin_until(lambda: get_action_server_names_and_types_by_node(
            rig.probe, "trajectory_generator", "/pantograph"),
            10.0, "the follow_path action in the graph")
        offered = stack_names(rig)
    finally:
        rig.close()
    listed = table_names()
    assert "/pantograph/ik/compute" in listed, listed
    assert "/pantograph/trajectory_generator/stop" in listed, listed
    assert offered - listed == set(), (
        f"offered by the nodes, missing from the README's table: {sorted(offered - listed)}")
    assert listed - offered == set(), (
        f"in the README's table, offered by no node: {sorted(listed - offered)}")
