"""Node parameters the ROS way: typed, described, ranged, read-only; impossible values refused at start.

The nodes are built in this process on a real rclpy context whose command line carries the
overrides exactly as ``--ros-args -p`` or a params file would; one node is started as a
process to see the refusal as a user does (exit code and the log line).
"""
from __future__ import annotations

import pytest
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from sm_msgs_py.node import ParameterError
from proc_util import start, reap, wait_for


def build(factory, *overrides: str):
    """Construct a node with ``-p`` overrides on a fresh context; returns it (caller destroys)."""
    args = ["test", "--ros-args"]
    for o in overrides:
        args += ["-p", o]
    rclpy.init(args=args)
    try:
        return factory()
    except BaseException:
        rclpy.try_shutdown()
        raise


def done(node) -> None:
    node.destroy_node()
    rclpy.try_shutdown()


def explorer():
    from sm_sim.nodes.explorer import ExplorerNode
    return ExplorerNode()


def simulator():
    from sm_sim.nodes.simulator import SimulatorNode
    return SimulatorNode()


def learner():
    from sm_learner.nodes.learner import LearnerNode
    return LearnerNode()


def test_integer_literals_are_taken_for_float_parameters():
    node = build(explorer, "rate:=100")
    try:
        assert node.rate == 100.0 and isinstance(node.get_parameter("rate").value, float)
        assert node.get_parameter("rate").type_ == Parameter.Type.DOUBLE
    finally:
        done(node)
    node = build(simulator, "flush_period:=1")
    try:
        assert node.get_parameter("flush_period").value == 1.0
    finally:
        done(node)
    node = build(learner, "lr_end:=0", "warmup:=10", "buffer_capacity:=100")
    try:
        assert node.network["lr_end"] == 0.0 and isinstance(node.network["lr_end"], float)
    finally:
        node.close()
        done(node)


@pytest.mark.parametrize("factory, override, name, shown", [
    (simulator, "transitions_per_message:=0", "transitions_per_message", "0"),
    (simulator, "flush_period:=0.0", "flush_period", "0.0"),
    (simulator, "world:=moon", "world", "'moon'"),
    (explorer, "window:=0", "window", "0"),
    (learner, "steps:=0", "steps", "0"),
    (learner, "activation:=tanh", "activation", "'tanh'"),
    (learner, "dim_h:=2.5", "dim_h", "2.5"),          # a float for an integer parameter: a type error
    (learner, "device:=7", "device", "7"),            # an integer for a string parameter
])
def test_impossible_values_are_refused_naming_node_parameter_value(factory, override, name, shown):
    with pytest.raises(ParameterError) as info:
        node = build(factory, override)
        done(node)
    rclpy.try_shutdown()
    text = str(info.value)
    assert text.startswith("sm_") and f"parameter {name}={shown}" in text, text


def test_descriptors_carry_type_range_description_and_read_only():
    node = build(explorer)
    try:
        d = node.describe_parameter("window")
        assert d.type == ParameterType.PARAMETER_INTEGER and d.description
        assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 10_000)
        assert not d.read_only  # the explorer acts on a change of its window
        rate = node.describe_parameter("rate")
        assert rate.floating_point_range[0].from_value == 0.0
        seed = node.describe_parameter("seed")
        assert seed.read_only
        # what `ros2 param set` does: a read-only parameter refuses, an out-of-range value too
        assert not node.set_parameters([Parameter("seed", value=5)])[0].successful
        assert node.get_parameter("seed").value == 1
        assert not node.set_parameters([Parameter("window", value=0)])[0].successful
        assert node.set_parameters([Parameter("window", value=7)])[0].successful and node.window == 7
    finally:
        done(node)
    node = build(learner, "warmup:=10", "buffer_capacity:=100")
    try:
        result = node.set_parameters([Parameter("steps", value=5)])[0]
        assert not result.successful and node.steps == 10000
        assert node.describe_parameter("activation").additional_constraints == "one of selu, relu"
    finally:
        node.close()
        done(node)


@pytest.mark.integration
def test_a_refused_parameter_stops_the_process_with_a_clear_line(tmp_path):
    log = tmp_path / "sim.log"
    p = start(["-m", "sm_sim.nodes.simulator", "--ros-args", "-p", "transitions_per_message:=0"], log)
    try:
        assert wait_for(lambda: p.poll() is not None, 60)
    finally:
        reap([p])
    text = log.read_text()
    assert p.returncode == 2, text
    assert "sm_simulator: parameter transitions_per_message=0: must be >= 1" in text, text
    assert "Traceback" not in text


def test_the_launcher_refuses_a_misspelt_parameter_naming_the_closest(tmp_path):
    """-p learner.warmpu=300 used to run with the default warm-up and record warmpu: 300 as a setting."""
    from sm_learner.experiment.launch.cli import parse_args, resolve
    with pytest.raises(SystemExit) as err:
        resolve(parse_args(["-p", "learner.warmpu=300", "-p", "explorer.rate:=50", "--run-dir", str(tmp_path)]))
    text = str(err.value)
    assert "learner.warmpu: not a parameter of the learner node (did you mean warmup?)" in text, text
    assert "explorer.rate" not in text   # declared, and ROS's := spelling accepted
    params = tmp_path / "p.yaml"
    params.write_text("sm_explorer:\n  ros__parameters:\n    windw: 5\n"
                      "/**:\n  ros__parameters:\n    anything_goes: 1\n")
    with pytest.raises(SystemExit) as err:
        resolve(parse_args(["--params-file", str(params), "--run-dir", str(tmp_path)]))
    assert "explorer.windw: not a parameter of the explorer node (did you mean window?)" in str(err.value)
    assert "anything_goes" not in str(err.value)   # /** goes to every node; each takes what it declares
    config = resolve(parse_args(["-p", "learner.warmup:=300", "--run-dir", str(tmp_path)]))
    assert config.parameters["learner"]["warmup"] == 300


def test_the_parameter_table_holds_every_nodes_declared_defaults():
    from sm_msgs_py import parameters
    assert parameters.default("learner", "warmup") == 2000
    assert parameters.unknown("learner", "use_sim_time") == ""
    with pytest.raises(KeyError, match="learner.nonesuch"):
        parameters.default("learner", "nonesuch")
