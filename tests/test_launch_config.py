"""sm-launch's run config: one frozen value, resolved from the default, --config and the flags;
each node's parameters a method of it (no hidden keys added as the run goes). No rclpy here."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sm_learner.experiment.launch.cli import parse_args, resolve
from sm_learner.experiment.launch.config import LaunchConfig
from sm_learner.experiment.launch.params import node_command


def test_the_resolved_config_is_frozen_and_derives_each_nodes_parameters(tmp_path):
    config = resolve(parse_args(["--seed", "7", "--transitions", "3000", "--steps", "900",
                                 "-p", "learner.dim_h=5", "-p", "explorer.window=9"]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.seed = 8
    with pytest.raises(ValueError, match="run_dir"):
        config.node_parameters()        # the checkpoint and the bag live in the run directory
    config = config.with_run_dir(tmp_path / "run")
    params = config.node_parameters()
    assert params["simulator"] == {"world": "discrete", "exploration": "MMT", "seed": 7, "block_size": 100,
                                   "transitions_per_message": 100}
    assert params["explorer"]["seed"] == 8 and params["explorer"]["transitions"] == 3000
    assert params["explorer"]["window"] == 9 and params["explorer"]["subscribers"] == 2   # simulator + recorder
    assert params["learner"]["seed"] == 7 and params["learner"]["steps"] == 900 and params["learner"]["dim_h"] == 5
    assert params["learner"]["checkpoint"] == str(tmp_path / "run" / "checkpoint.pt")
    assert params["recorder"]["output"] == str(tmp_path / "run")
    params["learner"]["dim_h"] = 99                 # a caller's copy: the config keeps its own
    assert config.node_parameters()["learner"]["dim_h"] == 5
    assert config.parameters["learner"]["dim_h"] == 5


def test_the_summary_records_the_config_as_it_was_and_the_robot_fields_only_on_a_robot_run(tmp_path):
    config = resolve(parse_args(["--nodes", "simulator,learner", "--wait-for", "evaluator"])).with_run_dir(tmp_path)
    d = config.as_dict()
    assert d["nodes"] == ["simulator", "learner"] and d["remote_nodes"] == ["evaluator"] and d["namespace"] == "/"
    assert not {"robot", "robot_topics", "ground_truth", "dry_run", "run_dir"} & set(d)
    assert config.present == ["simulator", "learner", "evaluator"]
    cmd = node_command("learner", config)
    assert cmd[1:3] == ["-m", "sm_learner.nodes.learner"] and (tmp_path / "params" / "learner.yaml").is_file()


def test_a_config_file_with_an_unknown_key_is_refused_naming_it(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("world: arm\nsteos: 100\n")
    with pytest.raises(SystemExit, match=r"--config .*run.yaml: unknown key\(s\) \['steos'\]; a run config holds "
                                         r"world, exploration, seed, transitions, steps"):
        resolve(parse_args(["--config", str(path)]))
    path.write_text("world: arm\nsteps: 100\nparameters: {learner: {warmup: 300}}\n")
    config = resolve(parse_args(["--config", str(path)]))
    assert (config.world, config.steps, config.parameters["learner"]["warmup"]) == ("arm", 100, 300)
    assert config.parameters["learner"]["dim_h"] == 3          # the default file's values stay under the user's
    with pytest.raises(SystemExit, match=r"unknown key\(s\) \['_params'\]"):
        LaunchConfig.from_mapping({**config.as_dict(), "_params": {}})


def test_a_robot_run_records_its_robot_fields(tmp_path):
    root = Path(__file__).resolve().parents[1]
    config = resolve(parse_args(["--robot", str(root / "sm_sim" / "robot" / "example_arm.yaml"), "--dry-run"]))
    d = config.with_run_dir(tmp_path).as_dict()
    assert d["robot"].endswith("example_arm.yaml") and d["dry_run"] is True and d["exploration"] == "robot"
    assert d["robot_topics"] and d["robot_topics"][0] == config.robot_topics[0]
    params = config.with_run_dir(tmp_path).node_parameters()
    assert params["explorer"]["dry_run"] is True and params["robot"]["config"] == config.robot
    assert set(config.robot_topics) <= set(params["recorder"]["topics"])
