"""The run's config as one frozen value: built once from the embedded default, ``--config`` and
the flags (:func:`.cli.resolve`), then only read. Each node's ROS parameters are a method of it,
derived from its fields, so no function adds hidden keys to the config as the run goes."""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, Optional

from sm_msgs_py import graph

from .. import checks as launch_checks

NODE_MODULES = {n.key: n.module for n in graph.NODES}
# simulated arms behind the ros2_control interface (--robot with --nodes ...,fake_arm or mujoco_arm,...):
# seeded from the run seed, their scene translations recorded as ground truth
SIM_ARMS = ("fake_arm", "mujoco_arm")
# what a --config YAML may hold (the rest is derived by the launcher)
FILE_KEYS = ("world", "exploration", "seed", "transitions", "steps", "nodes", "namespace", "parameters")


@dataclass(frozen=True)
class LaunchConfig:
    world: str
    exploration: str
    seed: int
    transitions: int
    steps: int
    nodes: tuple[str, ...]
    parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)   # the user's per-node values
    remote_nodes: tuple[str, ...] = ()      # --wait-for: nodes of the graph running elsewhere
    namespace: str = "/"
    remaps: Mapping[str, tuple[str, ...]] = field(default_factory=dict)       # node -> rcl remap rules
    robot: Optional[str] = None             # --robot: the robot config's absolute path
    robot_topics: tuple[str, ...] = ()      # the arm's raw topics the bag records too
    ground_truth: bool = False              # the robot config names a ground-truth source
    dry_run: bool = False
    run_dir: Optional[Path] = None

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "LaunchConfig":
        """From the resolved mapping; an unknown key is a SystemExit naming it and the known ones."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SystemExit(f"run config: unknown key(s) {unknown}; a --config file holds {', '.join(FILE_KEYS)}")
        v = dict(values)
        v["nodes"] = tuple(v.get("nodes") or ())
        v["remote_nodes"] = tuple(v.get("remote_nodes") or ())
        v["robot_topics"] = tuple(v.get("robot_topics") or ())
        v["parameters"] = {node: dict(p or {}) for node, p in (v.get("parameters") or {}).items()}
        v["remaps"] = {node: tuple(rules) for node, rules in (v.get("remaps") or {}).items()}
        return cls(**v)

    def with_run_dir(self, run_dir: Path) -> "LaunchConfig":
        return replace(self, run_dir=Path(run_dir))

    @property
    def present(self) -> list[str]:
        """The nodes of the graph: started here, then those running elsewhere."""
        return list(self.nodes) + list(self.remote_nodes)

    def node_parameters(self) -> dict[str, dict[str, Any]]:
        """Each node's ROS parameters, a fresh copy: derived from the run's fields (seeds from the
        run seed), then the config's and the user's per-node values on top (they win)."""
        if self.run_dir is None:
            raise ValueError("node_parameters: the config has no run_dir yet (with_run_dir first)")
        seed = int(self.seed)
        derived = {"simulator": dict(world=self.world, exploration=self.exploration, seed=seed),
                   "explorer": dict(seed=seed + 1, transitions=int(self.transitions)),
                   "learner": dict(seed=seed, steps=int(self.steps))}
        params = {name: {**derived.get(name, {}), **copy.deepcopy(dict(self.parameters.get(name) or {}))}
                  for name in NODE_MODULES}
        params["learner"].setdefault("checkpoint", str(self.run_dir / "checkpoint.pt"))
        params["recorder"].setdefault("output", str(self.run_dir))  # the run folder is the rosbag2 bag folder
        if self.robot_topics:  # a robot session's bag also holds the arm's own streams (sm-replay --robot)
            from sm_msgs_py import topics
            params["recorder"].setdefault("topics", [t.name for t in topics.ALL_TOPICS] + list(self.robot_topics)
                                          + ([topics.ROBOT_SCENE] if set(SIM_ARMS) & set(self.nodes) else []))
        for arm in SIM_ARMS:  # the stand-in arms' rooms and scenes follow the run seed
            params[arm].setdefault("seed", seed)
        # the readers the explorer's command publisher waits for (the simulator and the recorder),
        # so the bag holds every command
        params["explorer"].setdefault("subscribers", launch_checks.explorer_readers(self.present))
        return params

    def as_dict(self) -> dict[str, Any]:
        """What summary.json records as the run's config (the robot's fields only on a robot run)."""
        out = asdict(self)
        out["nodes"], out["remote_nodes"] = list(self.nodes), list(self.remote_nodes)
        out["remaps"] = {k: list(v) for k, v in self.remaps.items()}
        out.pop("run_dir")                  # the summary names the run directory itself
        if self.robot is None:
            for key in ("robot", "robot_topics", "ground_truth"):
                out.pop(key)
        else:
            out["robot_topics"] = list(self.robot_topics)
        if not self.dry_run:
            out.pop("dry_run")
        return out
