"""sm-launch's command line and run config: the embedded default YAML, ``--config``, the flags,
a robot config (``--robot``), the Foxglove relay; resolved into one config dict."""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import yaml

from sm_msgs_py import parameters, ros_env
from sm_sim.worlds import WORLDS

from .config import FILE_KEYS, LaunchConfig
from .params import NODE_MODULES, ROBOT_NODES, START_ORDER, merge_params_file

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "launch_default.yaml"
REPO_BAGS = Path.cwd() / "bags"


def load_config(path: str | None) -> dict[str, Any]:
    with open(DEFAULT_CONFIG) as fh:
        config = yaml.safe_load(fh)
    if path:
        with open(path) as fh:
            user = yaml.safe_load(fh) or {}
        if not isinstance(user, dict):
            raise SystemExit(f"--config {path}: expected a YAML mapping, got {type(user).__name__}")
        unknown = sorted(set(user) - set(FILE_KEYS))
        if unknown:
            raise SystemExit(f"--config {path}: unknown key(s) {unknown}; a run config holds {', '.join(FILE_KEYS)}")
        for key, value in user.items():
            if key == "parameters":
                for node, params in (value or {}).items():
                    config["parameters"].setdefault(node, {}).update(params or {})
            else:
                config[key] = value
    return config


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="sm-launch", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--config", help="YAML run config (defaults: sm_learner/experiment/launch_default.yaml)")
    ap.add_argument("--world", choices=WORLDS)
    ap.add_argument("--exploration", choices=("MTM", "MM", "MMT"))
    ap.add_argument("--seed", type=int, help="run seed; every node's seed derives from it")
    ap.add_argument("--transitions", type=int, help="valid transitions the explorer collects")
    ap.add_argument("--steps", type=int, help="training steps of the learner")
    ap.add_argument("--run-dir", help="run directory (default bags/<run-id>/)")
    ap.add_argument("--nodes", help="comma-separated nodes to start (default: all): " + ",".join(START_ORDER))
    ap.add_argument("--wait-for", default="", metavar="NODES",
                    help="nodes running elsewhere (e.g. learner,evaluator on another machine): wait for their "
                         "subscriptions before exploring, and end when the remote learner is done")
    ap.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID to use (default: a free private one)")
    ap.add_argument("--discovery", choices=ros_env.DISCOVERY_RANGES,
                    help="DDS discovery range (default LOCALHOST; SUBNET to span machines)")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NODE.NAME=VALUE",
                    help="extra node parameter, e.g. -p learner.dim_h=25, -p learner.checkpoint='' (YAML value; "
                         "repeatable)")
    ap.add_argument("--params-file", action="append", default=[], metavar="FILE",
                    help="ROS 2 parameters YAML (keys: node names such as sm_learner, /**/sm_learner or /**; "
                         "values under ros__parameters); merged into the nodes' parameters, -p wins (repeatable)")
    ap.add_argument("-r", "--remap", action="append", default=[], metavar="NODE:FROM:=TO",
                    help="remap a name of one node, e.g. -r evaluator:sm/metrics:=sm/metrics_eval (repeatable)")
    ap.add_argument("--namespace", default="", metavar="NS",
                    help="run every node (and the launcher's observer) under this ROS namespace, e.g. robot1")
    ap.add_argument("--timeout", type=float, default=0.0, help="stop after this many seconds (0: none)")
    ap.add_argument("--ready-timeout", type=float, default=120.0,
                    help="seconds to wait for the nodes' subscriptions before the explorer starts")
    ap.add_argument("--status-period", type=float, default=2.0, help="seconds between progress lines")
    ap.add_argument("--robot", metavar="FILE",
                    help="robot config YAML (README, 'Connect your arm'): start recorder, robot bridge, learner, "
                         "evaluator and explorer for a real arm instead of the simulator")
    ap.add_argument("--dry-run", action="store_true",
                    help="with --robot: the explorer prints its commands and sends nothing to the arm")
    ap.add_argument("--resume", action="store_true",
                    help="resume the paused explorer of a robot run on this ROS domain (--domain-id, else "
                         "ROS_DOMAIN_ID, else 0) and --namespace, then exit; a paused run says so on its console")
    add_foxglove_args(ap)
    ap.add_argument("--stall-timeout", type=float, default=60.0,
                    help="fail the run when no node made progress for this many seconds (0: never)")
    return ap.parse_args(argv)


def add_foxglove_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--foxglove", action="store_true",
                    help="also start sm-foxglove: the graph live in Foxglove (WebSocket on 127.0.0.1)")
    ap.add_argument("--foxglove-port", type=int, default=None, metavar="PORT",
                    help="port of sm-foxglove's WebSocket server (default 8765; 0 = any free port, see its log)")


def apply_foxglove(args: argparse.Namespace, config: dict[str, Any]) -> None:
    """``--foxglove`` adds the relay node to the run; ``--foxglove-port`` sets its port."""
    if getattr(args, "foxglove", False) and "foxglove" not in config["nodes"]:
        config["nodes"].append("foxglove")
    if getattr(args, "foxglove_port", None) is not None:
        config["parameters"].setdefault("foxglove", {})["port"] = int(args.foxglove_port)


def resolve_robot(config: dict[str, Any], args: argparse.Namespace) -> None:
    """--robot FILE: the bridge replaces the simulator; the config's raw topics are recorded too."""
    from sm_sim.robot import RobotConfigError, load_robot_config
    if not args.robot:
        if args.dry_run:
            raise SystemExit("--dry-run needs --robot FILE")
        return
    try:
        cfg = load_robot_config(args.robot)
    except RobotConfigError as exc:
        raise SystemExit(f"--robot {args.robot}: {exc}") from None
    config["robot"] = str(Path(args.robot).resolve())
    config["world"] = f"robot-{cfg.name}"
    config["exploration"] = "robot"
    if not args.nodes:
        config["nodes"] = list(ROBOT_NODES)
    if "simulator" in config["nodes"]:
        raise SystemExit("--robot: the robot bridge takes the simulator's place; drop 'simulator' from --nodes")
    params = config["parameters"]
    params.setdefault("robot", {}).setdefault("config", config["robot"])
    params.setdefault("evaluator", {}).setdefault("ground_truth", cfg.ground_truth is not None)
    if args.dry_run:
        params.setdefault("explorer", {})["dry_run"] = True
        config["dry_run"] = True
    # the arm's controller and the bridge (with segmentation: stillness it reads no command), and
    # the recorder (which subscribes once the explorer's publisher shows up): no command goes out
    # before all of them listen, so the bag holds every one
    bridge = int("robot" in config["nodes"] and cfg.segmentation == "command")
    params.setdefault("explorer", {}).setdefault("command_subscribers", 1 + bridge + ("recorder" in config["nodes"]))
    if not cfg.command_topic and "explorer" in config["nodes"]:
        raise SystemExit(f"--robot {config['robot']}: segmentation: stillness with no command.topic: nothing is "
                         f"commanded, so drop 'explorer' from --nodes (something else moves the arm)")
    raw = [t for t in (cfg.command_topic, cfg.joint_state_topic, cfg.sensation_topic) if t]
    if cfg.ground_truth:
        raw.append(cfg.ground_truth.topic)
    config["robot_topics"] = raw
    config["ground_truth"] = cfg.ground_truth is not None


def resolve(args: argparse.Namespace) -> LaunchConfig:
    """The run's full config: defaults < --config < flags, built here and then frozen. Recorded
    in summary.json."""
    config = load_config(args.config)
    if args.robot and (args.world or args.exploration):
        raise SystemExit("--robot: --world and --exploration belong to the simulator")
    for key in ("world", "exploration", "seed", "transitions", "steps"):
        value = getattr(args, key)
        if value is not None:
            config[key] = value
    if args.nodes:
        config["nodes"] = [n.strip() for n in args.nodes.split(",") if n.strip()]
    config["remote_nodes"] = [n.strip() for n in args.wait_for.split(",") if n.strip()]
    apply_foxglove(args, config)
    resolve_robot(config, args)
    for flag, names in (("--nodes", config["nodes"]), ("--wait-for", config["remote_nodes"])):
        unknown = [n for n in names if n not in NODE_MODULES]
        if unknown:
            raise SystemExit(f"{flag}: unknown node(s) {unknown}; known: {', '.join(START_ORDER)}")
    config["namespace"] = normalize_namespace(args.namespace or str(config.get("namespace") or ""))
    # the config file's per-node values must name declared parameters (a params file's /** entries
    # go to every node, which takes what it declares; its node-specific ones are checked by it)
    problems = [parameters.unknown(node, name) for node, values in (config.get("parameters") or {}).items()
                for name in (values or {})]
    for path in args.params_file:
        problems += merge_params_file(config["parameters"], path, config["namespace"])
    for item in args.param:
        node, name, value = parse_param(item)
        problems.append(parameters.unknown(node, name))
        config["parameters"].setdefault(node, {})[name] = value
    problems = [p for p in problems if p]
    if problems:
        raise SystemExit("sm-launch: refused before starting anything:\n  " + "\n  ".join(problems))
    config["remaps"] = parse_remaps(args.remap)
    for key in ("seed", "transitions", "steps"):
        if not isinstance(config[key], int) or config[key] < 0:
            raise SystemExit(f"{key}={config[key]!r}: must be a non-negative integer")
    return LaunchConfig.from_mapping(config)


def parse_param(item: str) -> tuple[str, str, Any]:
    """``NODE.NAME=VALUE`` (or ROS's ``NODE.NAME:=VALUE``) with VALUE read as YAML (``100`` int,
    ``1e-3`` float, ``''`` or nothing: the empty string, ``[a, b]`` a list): what the node's typed
    declaration then checks."""
    target, eq, text = item.partition("=")
    target = target[:-1] if target.endswith(":") else target   # NAME:=VALUE, as ros2 run takes it
    node, dot, name = target.partition(".")
    if not (eq and dot and node in NODE_MODULES and name):
        raise SystemExit(f"-p {item!r}: expected NODE.NAME=VALUE with NODE in {', '.join(START_ORDER)}")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError as exc:
        raise SystemExit(f"-p {item!r}: value {text!r} is not valid YAML: {exc}") from None
    if value is None:
        value = ""
    if isinstance(value, dict):
        raise SystemExit(f"-p {item!r}: value {text!r} is a mapping; a parameter takes a scalar or a list")
    return node, name, value


def normalize_namespace(ns: str) -> str:
    """``robot1`` / ``/robot1/`` -> ``/robot1``; empty -> ``/``. Checked by rcl's own rules."""
    ns = "/" + ns.strip().strip("/") if ns.strip().strip("/") else "/"
    import re
    if not re.fullmatch(r"/|(/[A-Za-z_][A-Za-z0-9_]*)+", ns) or "__" in ns:
        raise SystemExit(f"--namespace {ns!r}: a ROS namespace is /-separated tokens of letters, digits and _ "
                         "(not starting with a digit, no '__')")
    return ns


def parse_remaps(items: list[str]) -> dict[str, list[str]]:
    """``NODE:FROM:=TO`` -> {node: ["FROM:=TO", ...]} (rcl's own remap syntax per node process)."""
    out: dict[str, list[str]] = {}
    for item in items:
        node, colon, rule = item.partition(":")
        src, assign, dst = rule.partition(":=")
        if not (colon and assign and node in NODE_MODULES and src and dst):
            raise SystemExit(f"-r {item!r}: expected NODE:FROM:=TO with NODE in {', '.join(START_ORDER)}")
        out.setdefault(node, []).append(f"{src}:={dst}")
    return out


def run_id(config: LaunchConfig) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{config.world}-{config.exploration}-s{config.seed}"
