"""Parameters from one schema per node (issue 16, item 4).

The schema format and its validation, the README's tables and the shipped pantograph.yaml against
the schemas, the plugins' defaults against the pure-core designs, and the controller and observer
nodes declaring and validating from them (renamed parameters refused with the new name).
"""
from __future__ import annotations

import math
import pathlib

import pytest
import yaml

from pantograph_common.parameter_schema import Schema, SchemaError

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _flatten(mapping, prefix=""):
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _flatten(value, name + ".")
        else:
            yield name, value


def schemas():
    from pantograph_control.node_schemas import (controller_node_schema, observer_node_schema,
                                                 open_loop_node_schema)
    from pantograph_driver.driver_node import driver_node_schema
    from pantograph_control.recorder_node import recorder_node_schema
    from pantograph_kinematics.ik_node import ik_node_schema
    from pantograph_kinematics.trajectory_generator_node import trajectory_generator_node_schema
    from pantograph_sim.simulator_node import simulator_node_schema

    return {"/pantograph/controller": controller_node_schema("pantograph_control"),
            "/pantograph/observer": observer_node_schema("pantograph_control"),
            "/pantograph/open_loop": open_loop_node_schema(),
            "/pantograph/driver": driver_node_schema(),
            "/pantograph/simulator": simulator_node_schema(),
            "/pantograph/ik": ik_node_schema(),
            "/pantograph/trajectory_generator": trajectory_generator_node_schema(),
            "/pantograph/recorder": recorder_node_schema()}


#: Parameters a node declares from its backend's constructor (not in its schema).
BACKEND_PREFIXES = {"/pantograph/driver": ("quanser.",), "/pantograph/simulator": ("sim.",)}


# ------------------------------------------------------------------------------ the format
SCHEMA = """
node:
  gain: {type: double, default_value: 1.0, description: "a gain",
         validation: {bounds<>: [0.0, 2.0]}}
  mode: {type: string, default_value: a, validation: {one_of<>: [[a, b]]}}
  pair: {type: double_array, default_value: [1.0, 2.0],
         validation: {fixed_size<>: [2], element_bounds<>: [0.0, 5.0]}}
  group:
    count: {type: int, default_value: 3, read_only: true, validation: {gt_eq<>: [1]}}
"""


def test_a_schema_names_its_parameters_by_their_path_and_validates_each_rule():
    schema = Schema.from_yaml(SCHEMA, "plugin")
    assert [s.name for s in schema] == ["plugin.gain", "plugin.mode", "plugin.pair",
                                        "plugin.group.count"]
    assert schema.defaults()["plugin.group.count"] == 3
    assert schema.specs["plugin.group.count"].read_only
    assert schema.check("plugin.gain", 1.5) is None
    bad = {"plugin.gain": (2.5, "must be in [0, 2]"), "plugin.mode": ("c", "must be one of a, b"),
           "plugin.pair": ([1.0], "must have 2 values"), "plugin.group.count": (0, "must be >= 1")}
    for name, (value, reason) in bad.items():
        assert reason in schema.check(name, value) and name in schema.check(name, value)
    assert "values must be in [0, 5]" in schema.check("plugin.pair", [1.0, 9.0])
    assert "must be finite" in schema.check("plugin.gain", math.nan)
    assert "must be a double" in schema.check("plugin.gain", "x")
    assert "unknown parameter" in schema.check("plugin.nothing", 1.0)


@pytest.mark.parametrize("text,reason", [
    ("n: {x: {type: float, default_value: 1.0}}", "type must be one of"),
    ("n: {x: {type: double}}", "default_value is required"),
    ("n: {x: {type: double, default_value: 1.0, validation: {between<>: [0, 1]}}}",
     "unknown validator"),
    ("n: {x: {type: double, default_value: 5.0, validation: {bounds<>: [0, 1]}}}",
     "default_value of x must be in"),
    ("n: {x: {type: double, default_value: 1.0, color: red}}", "unknown keys"),
])
def test_a_malformed_schema_is_refused_when_loaded(text, reason):
    with pytest.raises(SchemaError, match=reason):
        Schema.from_yaml(text)


# ------------------------------------------------------------------------------ README and YAML
def test_the_readme_tables_are_the_schemas():
    from pantograph_control.node_schemas import readme_tables, render_readme

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert render_readme(text, readme_tables()) == text, (
        "README parameter tables differ from the schemas: "
        "python -m pantograph_control.node_schemas README.md")


def test_every_key_of_the_shipped_yaml_is_in_a_schema_and_valid():
    shipped = yaml.safe_load(
        (ROOT / "pantograph_control/config/pantograph.yaml").read_text(encoding="utf-8"))
    by_node = schemas()
    checked = 0
    for node, schema in by_node.items():
        for name, value in _flatten(shipped.get(node, {}).get("ros__parameters", {})):
            if name.startswith(BACKEND_PREFIXES.get(node, ())):
                continue
            assert name in schema, f"{node}: {name} is in pantograph.yaml but in no schema"
            assert schema.check(name, value) is None, schema.check(name, value)
            checked += 1
        # the keys for every node: validated where the node declares them
        for name, value in _flatten(shipped["/**"]["ros__parameters"]):
            if name in schema:
                assert schema.check(name, value) is None, schema.check(name, value)
    assert checked >= 10
    generator = shipped["/pantograph/trajectory_generator"]["ros__parameters"]
    assert {"rate", "max_velocity"} <= set(dict(_flatten(generator)))


def test_the_model_schema_and_the_shipped_yaml_carry_the_reports_model():
    """The servo model's defaults are written in the nodes' schema and in pantograph.yaml.

    In the nodes' schema and, for the simulated plant, in pantograph.yaml (YAML, for a person and
    for ``ros2 param``); pantograph_common.report is where the numbers live: both must say the same
    as report 4.3.
    """
    from pantograph_common import report

    want = {"gain": report.GAIN, "time_constant": report.TIME_CONSTANT, "delay": report.DELAY}
    model = yaml.safe_load((ROOT / "pantograph_control/pantograph_control/parameters/model.yaml")
                           .read_text(encoding="utf-8"))["model"]["model"]
    shipped = yaml.safe_load(
        (ROOT / "pantograph_control/config/pantograph.yaml").read_text(encoding="utf-8"))
    simulated = shipped["/pantograph/simulator"]["ros__parameters"]["sim"]  # the simulated plant
    for key, value in want.items():
        assert model[key]["default_value"] == [value, value], key
        assert simulated[key] == [value, value], key


# ------------------------------------------------------------------------------ plugins
def test_the_reports_controllers_and_observers_are_plugins_whose_defaults_are_the_designs():
    from pantograph_control import controllers, plugins
    from pantograph_control.mpc import MpcConfig

    assert {"p", "pv", "state_feedback_place", "state_feedback_lq",
            "mpc"} <= set(plugins.available(plugins.CONTROLLER_GROUP))
    assert {"derivative", "luenberger", "kalman"} <= set(plugins.available(plugins.OBSERVER_GROUP))
    d = schemas()["/pantograph/controller"].defaults()
    for obs in controllers.OBSERVER_NAMES:
        assert d[f"lq.{obs}.r"] == controllers.DEFAULT_LQ_R[obs]
        assert tuple(d[f"place.{obs}.poles"]) == controllers.DEFAULT_STATE_FEEDBACK_POLES[obs]
    assert MpcConfig().q_position == (d["mpc.tracking_weight"],
                                      ) * 2 and d["mpc.solver"] == MpcConfig().solver
    with pytest.raises(plugins.UnknownPlugin, match="available: .*kalman"):
        plugins.observer_plugin("particle_filter")


# ------------------------------------------------------------------------------ the nodes
def test_the_nodes_declare_every_schema_parameter_with_its_description_and_range(rclpy_context):
    from pantograph_control.controller_node import ControllerNode
    from pantograph_control.observer_node import ObserverNode
    from pantograph_control.open_loop_node import OpenLoopNode

    for node_type, key in ((ControllerNode, "/pantograph/controller"), (ObserverNode,
                                                                        "/pantograph/observer"),
                           (OpenLoopNode, "/pantograph/open_loop")):
        node = node_type()
        try:
            for spec in schemas()[key]:
                assert node.has_parameter(spec.name), spec.name
                descriptor = node.describe_parameter(spec.name)
                assert descriptor.description == spec.description
                assert descriptor.read_only == spec.read_only
                if spec.bounds() and spec.type == "double":
                    assert descriptor.floating_point_range[0].to_value == spec.bounds()[1]
        finally:
            node.destroy_node()


@pytest.mark.parametrize("old,new", [("lq.r", "lq.kalman.r"), ("place.poles",
                                                               "place.kalman.poles")])
def test_a_renamed_parameter_is_refused_with_its_new_name(rclpy_context, old, new):
    from rclpy.parameter import Parameter

    from pantograph_control.controller_node import ControllerNode

    with pytest.raises(ValueError, match=f"{old} was renamed: use .*{new}"):
        ControllerNode(parameter_overrides=[Parameter(old, value=5.0 if old == "lq.r"
                                                      else [-1.0, -2.0, -3.0])])
    node = ControllerNode()
    try:
        result = node.set_parameters([Parameter(old, value=3.0)])[0]
        assert not result.successful and new in result.reason
        assert node.set_parameters([Parameter(new,
                                              value=node.get_parameter(new).value)])[0].successful
    finally:
        node.destroy_node()


def test_an_invalid_override_stops_the_node_with_the_reason(rclpy_context):
    from rclpy.parameter import Parameter

    from pantograph_control.observer_node import ObserverNode

    from pantograph_control.open_loop_node import OpenLoopNode

    with pytest.raises(ValueError, match="luenberger.poles must have 2 values"):
        ObserverNode(parameter_overrides=[Parameter("luenberger.poles", value=[-400.0, -100.0,
                                                                               -50.0])])
    with pytest.raises(ValueError, match=r"amplitude values must be in \[-10, 10\]"):
        OpenLoopNode(parameter_overrides=[Parameter("amplitude", value=[12.0, 0.0])])
    with pytest.raises(ValueError, match="profile must be one of square, sine, zero"):
        OpenLoopNode(parameter_overrides=[Parameter("profile", value="triangle")])


def test_the_driver_schema_carries_the_safety_and_sign_check_constants_and_the_simulator_defaults_to_sim():  # noqa: E501
    """The driver's YAML says what the code's constants say.

    The hard voltage limit, the sign check's pulse, the linkage's bar length; the simulator is the
    same schema with backend sim.
    """
    from pantograph_driver.driver_node import driver_node_schema
    from pantograph_driver.safety import HARD_VOLTAGE_LIMIT
    from pantograph_driver.sign_check import SignCheckConfig
    from pantograph_kinematics.kinematics import Linkage

    d = driver_node_schema().defaults()
    assert d["voltage_limit"] == HARD_VOLTAGE_LIMIT
    assert driver_node_schema().specs["voltage_limit"].bounds() == (0.1, HARD_VOLTAGE_LIMIT)
    assert (d["sign_check.pulse_voltage"],
            d["sign_check.pulse_time"]) == (SignCheckConfig.pulse_voltage,
                                                                            SignCheckConfig.pulse_time)
    assert d["bar_length"] == Linkage().bar_length
    assert d["backend"] == "quanser" and driver_node_schema("sim").defaults()["backend"] == "sim"


def test_the_driver_refuses_a_bad_parameter_set_with_the_schemas_reason_and_keeps_the_value(
        rclpy_context):
    from rclpy.parameter import Parameter

    from pantograph_sim.simulator_node import SimulatorNode

    node = SimulatorNode(parameter_overrides=[Parameter("mode", value="lockstep")])
    try:
        before = node.get_parameter("voltage_limit").value
        for bad in (math.nan, 11.0, 0.0):
            result = node.set_parameters([Parameter("voltage_limit", value=bad)])[0]
            assert not result.successful and "voltage_limit" in result.reason, (bad, result.reason)
        result = node.set_parameters([Parameter("joint_min", value=[-1.0])])[0]
        assert not result.successful and "joint_min" in result.reason
        assert node.get_parameter("voltage_limit").value == before
        assert node.set_parameters([Parameter("voltage_limit", value=6.0)])[0].successful
        assert node.safety.config.voltage_limit == 6.0
        with pytest.raises(ValueError, match="mode"):
            SimulatorNode(node_name="simulator_bad", parameter_overrides=[Parameter("mode",
                                                                                    value="fast")])
    finally:
        node.destroy_node()


def test_the_workspace_schema_carries_the_workspace_limits_defaults():
    from pantograph_kinematics.ik_node import ik_node_schema
    from pantograph_kinematics.kinematics import Linkage
    from pantograph_kinematics.workspace import WorkspaceLimits

    d, limits = ik_node_schema().defaults(), WorkspaceLimits()
    assert d["bar_length"] == Linkage().bar_length
    want = {"lambda_min": limits.lambda_a_min, "lambda_max": limits.lambda_a_max,
            "alpha_min": limits.alpha_min,
            "theta_a_min": limits.theta_a_min, "theta_a_max": limits.theta_a_max,
            "theta_b_min": limits.theta_b_min, "theta_b_max": limits.theta_b_max}
    for name, value in want.items():
        assert d[name] == pytest.approx(value, rel=1e-15), name


# ------------------------------------------------------------------------------ generator and
# recorder
def test_the_generator_and_recorder_schemas_carry_the_codes_constants():
    """The recorder's default topics and storages are bag.STACK_TOPICS and bag.STORAGES.

    The generator's default path limits are PathLimits'.
    """
    from pantograph_control.bag import STACK_TOPICS, STORAGES
    from pantograph_control.recorder_node import recorder_node_schema
    from pantograph_kinematics.paths import PathLimits
    from pantograph_kinematics.trajectory_generator_node import trajectory_generator_node_schema

    recorder = recorder_node_schema()
    assert recorder.defaults()["topics"] == list(STACK_TOPICS)
    assert dict(recorder.specs["storage"].validation)["one_of"] == (list(STORAGES),)
    assert all(spec.read_only for spec in recorder)  # read once, when the bag is opened
    d = trajectory_generator_node_schema().defaults()
    assert (d["max_velocity"], d["max_acceleration"]) == (PathLimits().max_velocity,
                                                          PathLimits().max_acceleration)


def test_the_generator_declares_its_schema_and_refuses_a_bad_set_with_the_reason(rclpy_context):
    from rclpy.parameter import Parameter

    from pantograph_kinematics.trajectory_generator_node import (TrajectoryGeneratorNode,
                                                                 trajectory_generator_node_schema)

    node = TrajectoryGeneratorNode()
    try:
        assert node._check_parameters([Parameter("max_velocity", value=math.nan)]).reason == \
            "max_velocity must be finite, got nan"  # the schema's check, behind rclpy's range
        for spec in trajectory_generator_node_schema():
            descriptor = node.describe_parameter(spec.name)
            assert descriptor.description == spec.description, spec.name
            assert descriptor.read_only == spec.read_only, spec.name
            assert node.get_parameter(spec.name).value == spec.default, spec.name
        before = {name: node.get_parameter(name).value for name in ("max_velocity", "hold_time",
                                                                    "job.approach_tolerance")}
        bad = [("max_velocity", math.nan, "max_velocity"),
               ("max_velocity", 5.0, "max_velocity"),
               ("hold_time", -1.0, "hold_time"),
               ("job.approach_tolerance", 0.5, "job.approach_tolerance"),
               ("rate", 100.0, "read-only"),
               ("lambda_min", 0.3, "read-only")]
        for name, value, reason in bad:
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and reason in result.reason, (name, value, result.reason)
        # one bad value in a batch refuses the whole batch
        result = node.set_parameters_atomically([Parameter("max_velocity", value=0.2),
                                                 Parameter("hold_time", value=math.inf)])
        assert not result.successful and "hold_time" in result.reason
        assert {name: node.get_parameter(name).value for name in before} == before
        assert node.get_parameter("rate").value == 1000.0
        assert node.set_parameters([Parameter("max_velocity", value=0.2)])[0].successful
        assert node._limits().max_velocity == 0.2  # read where it is used: the next path's limit
    finally:
        node.destroy_node()
    # rclpy's range, from the schema's bounds
    from rclpy.exceptions import InvalidParameterValueException

    with pytest.raises(InvalidParameterValueException, match="measurement_timeout out of range"):
        TrajectoryGeneratorNode(parameter_overrides=[Parameter("measurement_timeout", value=-1.0)])
    with pytest.raises(ValueError, match="executor must be one of events, single_threaded"):
        TrajectoryGeneratorNode(parameter_overrides=[Parameter("executor", value="multi")])


def test_the_recorder_declares_its_schema_and_refuses_bad_values_with_the_reason(rclpy_context,
                                                                                 tmp_path):
    from rclpy.parameter import Parameter

    from rclpy.exceptions import InvalidParameterValueException

    from pantograph_control.recorder_node import RecorderNode, recorder_node_schema

    node = RecorderNode(path=str(tmp_path / "bag"), topics=["joint_states"], storage="sqlite3",
                        parameter_overrides=[Parameter("depth", value=50)])
    try:
        for spec in recorder_node_schema():
            descriptor = node.describe_parameter(spec.name)
            assert descriptor.description == spec.description and descriptor.read_only, spec.name
        # the keyword arguments are the node's parameters, as a params file's would be
        assert node.get_parameter("path").value == str(tmp_path / "bag")
        assert list(node.get_parameter("topics").value) == ["joint_states"]
        assert node.get_parameter("storage").value == "sqlite3" and node.depth == 50
        result = node.set_parameters([Parameter("depth", value=10)])[0]
        assert not result.successful and "read-only" in result.reason
        assert node.get_parameter("depth").value == 50
    finally:
        node.destroy_node()
    for kwargs, reason in (({"storage": "zip"}, "storage must be one of mcap, sqlite3"),
                           ({"parameter_overrides": [Parameter("depth", value=0)]},
                            "depth out of range"),
                           ({"parameter_overrides": [Parameter("discovery_period",
                                                               value=math.nan)]},
                            "discovery_period out of range")):
        with pytest.raises((ValueError, InvalidParameterValueException), match=reason):
            RecorderNode(path=str(tmp_path / "refused"), **kwargs)
        assert not (tmp_path / "refused").exists()  # nothing was created
