"""sm-launch: start the sensorimotor graph as separate OS processes, watch it, stop it cleanly.

The run is described by a YAML config (the embedded default, ``--config FILE``, then
command-line overrides). Each node's parameters (derived from the run's flags < the config's
``parameters`` < the user's ``--params-file`` < ``-p``) are written to
``<run>/params/<node>.yaml`` and each node runs as ``python -m <module> --ros-args
--params-file <that file> [-r __ns:=/NS] [-r FROM:=TO ...]`` in its own process and session, in a
private ROS domain (or the exported ``ROS_DOMAIN_ID``) with localhost discovery unless told
otherwise; ``<run>/params/commands.sh`` restarts a node from these files. The launcher itself is an observer (an rclpy node of its own): it shows
progress, detects a failed node (naming it) and stops the rest, and at the end writes
``summary.json``, ``metrics.csv`` and PNG plots in the run directory beside the bag.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sm_msgs_py import graph, ros_env, signals
from sm_sim.worlds import WORLDS

from . import checks as launch_checks
from .outputs import write_json

# Derived from the graph's one node table (sm_msgs_py/graph.py).
NODE_MODULES = {n.key: n.module for n in graph.NODES}
START_ORDER = tuple(n.key for n in graph.NODES)
NODE_NAMES = {n.key: n.ros_name for n in graph.NODES}
ROBOT_NODES = list(graph.ROBOT_NODES)
DEFAULT_CONFIG = Path(__file__).with_name("launch_default.yaml")
REPO_BAGS = Path.cwd() / "bags"
# simulated arms behind the ros2_control interface (--robot with --nodes ...,fake_arm or mujoco_arm,...):
# seeded from the run seed, their scene translations recorded as ground truth
SIM_ARMS = ("fake_arm", "mujoco_arm")


# ---------------------------------------------------------------------- configuration
def load_config(path: str | None) -> dict[str, Any]:
    with open(DEFAULT_CONFIG) as fh:
        config = yaml.safe_load(fh)
    if path:
        with open(path) as fh:
            user = yaml.safe_load(fh) or {}
        if not isinstance(user, dict):
            raise SystemExit(f"--config {path}: expected a YAML mapping, got {type(user).__name__}")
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
    # the arm's controller and the bridge, and the recorder (which subscribes once the explorer's
    # publisher shows up): no command goes out before all of them listen, so the bag holds every one
    params.setdefault("explorer", {}).setdefault("command_subscribers", 2 + ("recorder" in config["nodes"]))
    if not cfg.command_topic and "explorer" in config["nodes"]:
        raise SystemExit(f"--robot {config['robot']}: segmentation: stillness with no command.topic: nothing is "
                         f"commanded, so drop 'explorer' from --nodes (something else moves the arm)")
    raw = [t for t in (cfg.command_topic, cfg.joint_state_topic, cfg.sensation_topic) if t]
    if cfg.ground_truth:
        raw.append(cfg.ground_truth.topic)
    config["robot_topics"] = raw
    config["ground_truth"] = cfg.ground_truth is not None


def resolve(args: argparse.Namespace) -> dict[str, Any]:
    """The run's full config: defaults < --config < flags. Recorded in summary.json."""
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
    for path in args.params_file:
        merge_params_file(config["parameters"], path, config["namespace"])
    for item in args.param:
        node, name, value = parse_param(item)
        config["parameters"].setdefault(node, {})[name] = value
    config["remaps"] = parse_remaps(args.remap)
    for key in ("seed", "transitions", "steps"):
        if not isinstance(config[key], int) or config[key] < 0:
            raise SystemExit(f"{key}={config[key]!r}: must be a non-negative integer")
    return config


def parse_param(item: str) -> tuple[str, str, Any]:
    """``NODE.NAME=VALUE`` with VALUE read as YAML (``100`` int, ``1e-3`` float, ``''`` or nothing:
    the empty string, ``[a, b]`` a list): what the node's typed declaration then checks."""
    target, eq, text = item.partition("=")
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


def _key_matches(key: str, fqn: str) -> bool:
    """Whether a params-file key (``/**``, ``/**/sm_learner``, ``sm_learner``, ``/ns/sm_learner``)
    names the node ``fqn``, with rcl's wildcards (``**``: any tokens, ``*``: one token)."""
    def match(k: list[str], n: list[str]) -> bool:
        if not k:
            return not n
        if k[0] == "**":
            return any(match(k[1:], n[i:]) for i in range(len(n) + 1))
        return bool(n) and k[0] in ("*", n[0]) and match(k[1:], n[1:])
    return match([t for t in key.split("/") if t], [t for t in fqn.split("/") if t])


def merge_params_file(parameters: dict[str, dict[str, Any]], path: str, namespace: str = "/") -> None:
    """Merge a ROS 2 params YAML into the per-node parameters (later files win)."""
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise SystemExit(f"--params-file {path}: {exc}") from None
    if not isinstance(data, dict):
        raise SystemExit(f"--params-file {path}: expected a mapping of node names, got {type(data).__name__}")
    matched = False
    for key, body in data.items():
        values = (body or {}).get("ros__parameters") if isinstance(body, dict) else None
        if not isinstance(values, dict):
            raise SystemExit(f"--params-file {path}: entry {key!r} has no 'ros__parameters' mapping")
        for short, name in NODE_NAMES.items():
            if any(_key_matches(str(key), ns + name) for ns in ("/", f"{namespace.rstrip('/')}/")):
                parameters.setdefault(short, {}).update(values)
                matched = True
    if not matched:
        raise SystemExit(f"--params-file {path}: no entry names a node of the graph "
                         f"({', '.join(NODE_NAMES.values())})")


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


def node_parameters(config: dict[str, Any], run_dir: Path) -> dict[str, dict[str, Any]]:
    """Each node's ROS parameters, seeds derived from the run seed."""
    seed = int(config["seed"])
    derived = {"simulator": dict(world=config["world"], exploration=config["exploration"], seed=seed),
               "explorer": dict(seed=seed + 1, transitions=int(config["transitions"])),
               "learner": dict(seed=seed, steps=int(config["steps"]))}
    # derived from the run's flags, then the config's and -p's per-node values on top (they win)
    params = {name: {**derived.get(name, {}), **(config["parameters"].get(name) or {})} for name in NODE_MODULES}
    params["learner"].setdefault("checkpoint", str(run_dir / "checkpoint.pt"))
    params["recorder"].setdefault("output", str(run_dir))  # the run folder is the rosbag2 bag folder
    if config.get("robot_topics"):  # a robot session's bag also holds the arm's own streams (sm-replay --robot)
        from sm_msgs_py import topics
        params["recorder"].setdefault("topics", [t.name for t in topics.ALL_TOPICS] + config["robot_topics"]
                                      + ([topics.ROBOT_SCENE] if set(SIM_ARMS) & set(config["nodes"]) else []))
    for arm in SIM_ARMS:  # the stand-in arms' rooms and scenes follow the run seed
        params[arm].setdefault("seed", seed)
    return params


def write_params_file(name: str, params: dict[str, Any], params_dir: Path) -> Path:
    """``<run>/params/<name>.yaml`` in ROS 2's params-file form, for any namespace (``/**/node``)."""
    params_dir.mkdir(parents=True, exist_ok=True)
    path = params_dir / f"{name}.yaml"
    body = {f"/**/{NODE_NAMES[name]}": {"ros__parameters": {k: (list(v) if isinstance(v, tuple) else v)
                                                            for k, v in params.items()}}}
    path.write_text(f"# {name}: the parameters sm-launch gave this node; restart it with params/commands.sh\n"
                    + yaml.safe_dump(body, sort_keys=False, default_flow_style=False))
    return path


def ros_args(params_file: Path, namespace: str = "/", remaps: list[str] | None = None) -> list[str]:
    out = ["--ros-args", "--params-file", str(params_file)]
    if namespace != "/":
        out += ["-r", f"__ns:={namespace}"]
    for rule in remaps or []:
        out += ["-r", rule]
    return out


def node_command(name: str, config: dict[str, Any], run_dir: Path) -> list[str]:
    """The command line of one node: its module, its params file, namespace and remaps."""
    params_file = write_params_file(name, config["_params"][name], run_dir / "params")
    return [sys.executable, "-m", NODE_MODULES[name],
            *ros_args(params_file, config.get("namespace", "/"), config.get("remaps", {}).get(name))]


def write_commands(config: dict[str, Any], run_dir: Path, domain: int) -> Path:
    """``<run>/params/commands.sh``: the environment and one command line per node, to restart
    any of them by hand from the run's own files."""
    import shlex
    lines = ["#!/bin/sh", "# the node commands of this run (start the recorder first, the explorer last)",
             f"export ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')}"]
    for name in START_ORDER:
        if name in config["nodes"]:
            lines.append(shlex.join(node_command(name, config, run_dir)) + " &")
    lines.append("wait")
    path = run_dir / "params" / "commands.sh"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------- processes
@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    expected_exit: bool = False  # the explorer ends by itself when its target is reached

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def start_node(name: str, config: dict[str, Any], run_dir: Path, env: dict[str, str]) -> Proc:
    """Start one node process. No ``preexec_fn`` (Python code between fork and exec can deadlock
    on the launcher's DDS threads): the node binds itself to this process (``SM_PARENT_PID``,
    :func:`sm_msgs_py.ros_env.bind_to_parent`) before it initialises rclpy."""
    log = run_dir / "logs" / f"{name}.log"
    cmd = node_command(name, config, run_dir)
    handle = open(log, "wb")
    with signals.spawn_blocked():  # a stop sent while the node imports waits for its handlers
        popen = subprocess.Popen(cmd, env={**env, ros_env.PARENT_PID_VAR: str(os.getpid())}, stdout=handle,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    handle.close()
    params = config["_params"][name]
    ends_itself = name == "explorer" or (name == "learner" and bool(params.get("exit_when_done")))
    return Proc(name, popen, log, expected_exit=ends_itself)


HURRY_GRACE_S = 3.0


def stop_all(procs: list[Proc], grace: float = 15.0, idle=None, hurried=lambda: False,
             before_stage=lambda stage: None) -> None:
    """SIGINT the nodes stage by stage, upstream first (the explorer, then the simulator, which
    publishes its last partial batch, then learner and evaluator, the recorder last, so it keeps
    the final messages); SIGKILL any that outlive ``grace``. ``idle()`` runs while waiting (the
    observer takes the nodes' final counters). Once ``hurried()`` (the user signalled again during
    the stop) each stage's nodes get a second SIGINT (they cut their waits short) and at most
    ``HURRY_GRACE_S``; the order stays, so the recorder still closes its bag last."""
    stages = graph.stop_stages()
    for stage in stages:
        before_stage(stage)
        group = [p for p in procs if p.name in stage and p.popen.poll() is None]
        for p in group:
            p.popen.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        hurry_sent = False
        while idle is not None and any(p.popen.poll() is None for p in group) and time.monotonic() < deadline:
            if hurried() and not hurry_sent:
                hurry_sent = True
                deadline = min(deadline, time.monotonic() + HURRY_GRACE_S)
                for p in group:
                    if p.popen.poll() is None:
                        p.popen.send_signal(signal.SIGINT)
            idle()
        for p in group:
            try:
                p.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()


# ---------------------------------------------------------------------- observer
@dataclass
class Observed:
    metrics: list[dict[str, float]] = field(default_factory=list)
    learner: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, dict[str, float]] = field(default_factory=dict)
    waiting: dict[str, str] = field(default_factory=dict)  # what each node says it waits for
    fatal: dict[str, str] = field(default_factory=dict)    # why a node stopped the run (its final counters)
    # remote nodes' counters as they were when the recorder was asked to stop: what they published
    # later (a remote learner's 1 Hz diagnostics go on) cannot be in the bag
    at_recorder_stop: dict[str, dict[str, float]] = field(default_factory=dict)
    encoding: Any = None
    positions: Any = None


def make_observer(observed: Observed, namespace: str = "/"):
    """The launcher's own rclpy node (in the run's namespace): it watches metrics, status and diagnostics."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float32MultiArray

    from sm_msgs_py import codecs, topics
    from sm_msgs_py.errors import ContractError

    node = rclpy.create_node(graph.LAUNCHER, namespace=namespace)

    def safe(fn):
        def cb(msg):
            try:
                fn(msg)
            except ContractError as exc:
                node.get_logger().warning(f"ignored a malformed message: {exc}")
        return cb

    def on_diag(msg):
        for status in msg.status:
            values = {}
            for kv in status.values:
                try:
                    values[kv.key] = float(kv.value)
                except ValueError:
                    pass
            observed.diagnostics[status.name] = values
            if values.get("final") == 1.0:
                if status.message:
                    observed.fatal[status.name] = status.message
                observed.waiting[status.name] = ""
            else:
                observed.waiting[status.name] = status.message if status.name != "sm_recorder" else ""

    node.create_subscription(DiagnosticArray, topics.METRICS.name,
                             safe(lambda m: observed.metrics.append({**codecs.decode_metrics(m), "_received": time.time()})),
                             topics.METRICS.qos)
    node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                             safe(lambda m: observed.learner.update(codecs.decode_metrics(m))),
                             topics.LEARNER_STATUS.subscription_qos())
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, safe(on_diag), topics.DIAGNOSTICS.qos)
    node.create_subscription(Float32MultiArray, topics.ENCODING.name,
                             safe(lambda m: setattr(observed, "encoding", codecs.decode_matrix(m, "probe", "encoding"))),
                             topics.ENCODING.subscription_qos())
    node.create_subscription(Float32MultiArray, topics.PROBE_POSITION.name,
                             safe(lambda m: setattr(observed, "positions",
                                                    codecs.decode_matrix(m, "probe", "position"))), topics.LATCHED_QOS)
    return node


def _observed_topics() -> set[str]:
    from sm_msgs_py import topics
    return {topics.ENCODING.name, topics.LEARNER_STATUS.name}


def readiness(nodes: list[str]) -> dict[str, int]:
    """Subscriber counts that must be matched before the explorer may start (volatile
    streams are lost on subscribers that join late)."""
    from sm_msgs_py import topics
    need: dict[str, int] = {}
    def add(topic: str, *who: str) -> None:
        n = sum(1 for w in who if w in nodes)
        if n:
            need[topic] = n
    add(topics.MOTOR_COMMAND_BATCH.name, "simulator")
    add(topics.TRANSITIONS.name, "learner", "recorder")
    add(topics.ENCODING.name, "evaluator", "recorder")
    add(topics.LEARNER_STATUS.name, "evaluator", "recorder")
    if "simulator" in nodes:  # the robot bridge publishes no sm/sensation (the arm's own topic is recorded)
        add(topics.SENSATION.name, "recorder")
    for topic in _observed_topics() & set(need):  # the launcher's own observer subscribes there too
        need[topic] += 1
    return need


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def source_counters(obs: Observed) -> dict[str, float]:
    """The transition source's counters: the simulator's, or the robot bridge's."""
    return obs.diagnostics.get("sm_simulator") or obs.diagnostics.get("sm_robot") or {}


def q_unavailable(config: dict[str, Any]) -> bool:
    """A robot without a ground-truth source: the evaluator cannot compute Q_p, Q_h."""
    return bool(config.get("robot")) and not config.get("ground_truth")


def progress_line(config: dict[str, Any], obs: Observed, elapsed: float) -> str:
    sim = source_counters(obs)
    last = obs.metrics[-1] if obs.metrics else {}
    return (f"[sm-launch] {elapsed:6.0f}s  transitions {int(sim.get('valid', 0))}/{config['transitions']}"
            f" (discarded {int(sim.get('discarded', 0))})  step {int(obs.learner.get('step', 0))}/{config['steps']}"
            f"  loss {_fmt(obs.learner.get('loss'), '.4g')}  Q_p {_fmt(last.get('Q_p'))}  Q_h {_fmt(last.get('Q_h'))}")


# ---------------------------------------------------------------------- outputs
def write_outputs(config: dict[str, Any], run_dir: Path, obs: Observed, procs: list[Proc], status: str,
                  failed: list[str], elapsed: float, stalled: str = "") -> dict[str, Any]:
    from sm_learner.history import History

    metrics_csv = run_dir / "metrics.csv"  # the columns every history has (sm_learner.history.COLUMNS)
    t0 = obs.metrics[0].get("_received", 0.0) if obs.metrics else 0.0
    with History(metrics_csv, append=False) as history:
        for m in obs.metrics:
            history.log(int(m.get("step", -1)), 0, m.get("loss"), m.get("Q_p"), m.get("Q_h"), m.get("lr"),
                        wall_s=m.get("_received", t0) - t0)
    plots: dict[str, str] = {}
    try:
        from sm_learner.plots import plot_curves, plot_projection
        if obs.metrics:
            plots["curves"] = str(plot_curves(str(metrics_csv), run_dir / "curves.png",
                                              title=f"{config['world']} {config['exploration']} seed {config['seed']}"))
        if obs.encoding is not None and obs.positions is not None and len(obs.encoding) == len(obs.positions):
            plots["projection"] = str(plot_projection(obs.encoding, obs.positions, run_dir / "projection.png",
                                                      title="probe grid: h projected into P vs p"))
    except Exception as exc:  # plots are a convenience; a failure must not lose the summary
        plots["error"] = str(exc)
    bag_path = Path(config["_params"]["recorder"]["output"])
    bag_info: dict[str, Any] = {"path": str(bag_path)}
    if bag_path.exists():
        try:
            from sm_msgs_py.bag import bag_summary
            s = bag_summary(bag_path)
            bag_info.update(indexed=s.get("indexed"), message_counts=s.get("message_counts"))
        except Exception as exc:
            bag_info["error"] = str(exc)
    sim = source_counters(obs)
    rejected = {name: int(v.get("rejected", 0)) for name, v in obs.diagnostics.items()}
    final = dict(obs.metrics[-1]) if obs.metrics else {}
    checkpoint_param = str(config["_params"]["learner"].get("checkpoint") or "")
    present = config["nodes"] + config.get("remote_nodes", [])
    checks = launch_checks.run_checks(present, final, len(obs.metrics), bag_path, obs.diagnostics,
                                      config.get("namespace", "/"), tuple(config.get("remote_nodes", [])),
                                      obs.at_recorder_stop)
    if status == "completed" and launch_checks.failed_checks(checks):
        status = "incomplete"  # it ran to the end, but a check failed: never reported as success
    summary = {
        "status": status,
        "checks": checks,
        "failed_nodes": failed,
        # each node's own reason for stopping the run, whole (SmNode.fail: the bridge's reason and fix)
        "failure_reasons": {k: obs.fatal[NODE_NAMES[k]] for k in NODE_NAMES if NODE_NAMES[k] in obs.fatal},
        "stalled": stalled or None,
        "exit_codes": {p.name: p.popen.returncode for p in procs},
        "elapsed_s": round(elapsed, 2),
        "run_dir": str(run_dir),
        "config": {k: v for k, v in config.items() if not k.startswith("_")},
        "node_parameters": config["_params"],
        "final": {"step": int(final.get("step", obs.learner.get("step", 0))),
                  "loss": final.get("loss", obs.learner.get("loss")),
                  "Q_p": final.get("Q_p"), "Q_h": final.get("Q_h")},
        "transitions": {"collected": int(sim.get("valid", 0)), "discarded": int(sim.get("discarded", 0)),
                        "attempted": int(sim.get("attempted", 0)), "commands": int(sim.get("commands", 0)),
                        "received_by_learner": int(max(obs.learner.get("received", 0),
                                                       obs.diagnostics.get("sm_learner", {}).get("received", 0))),
                        "rejected": sum(rejected.values()), "rejected_by_node": rejected},
        "sequence_gaps": launch_checks.gaps_by_node(obs.diagnostics),
        # nodes outside this run that published on its topics: reported, not counted as the run's loss
        "foreign_publishers": checks["bag_complete"].get("foreign_publishers") or {},
        "node_counters": obs.diagnostics,
        "unexpected_errors": {n: int(v.get("unexpected", 0)) for n, v in obs.diagnostics.items() if v.get("unexpected")},
        "latched_conflicts": {n: int(v.get("conflicts", 0)) for n, v in obs.diagnostics.items() if v.get("conflicts")},
        "paths": {"bag": str(bag_path), "checkpoint": (checkpoint_param if checkpoint_param and Path(checkpoint_param).is_file()
                                                else None),
                  "metrics": str(metrics_csv), "plots": plots, "logs": {p.name: str(p.log) for p in procs}},
        "bag": bag_info,
    }
    if config.get("robot"):
        summary["robot"] = robot_summary(config, sim)
        summary["robot"]["failure_reason"] = obs.fatal.get(NODE_NAMES["robot"], "")
        if config.get("dry_run"):  # nothing reached the arm: not a completed run
            printed = int(obs.diagnostics.get("sm_explorer", {}).get("sent_commands", 0))
            summary["dry_run"] = {"commands_printed": printed, "sent_to_arm": 0}
            if summary["status"] == "completed":
                summary["status"] = "dry run"
        if q_unavailable(config):
            summary["final"]["Q"] = "unavailable: the robot config names no ground-truth source"
    write_json(run_dir / "summary.json", summary, default=float)
    return summary


def echo_dry_run(explorer: "Proc", seen: int) -> int:
    """Print the explorer's new ``dry run:`` lines (each command, its duration and peak joint
    velocity) on the console; returns the log offset read so far."""
    try:
        with open(explorer.log, "rb") as f:
            f.seek(seen)
            chunk = f.read()
    except OSError:
        return seen
    end = chunk.rfind(b"\n") + 1
    for line in chunk[:end].decode(errors="replace").splitlines():
        if "dry run" in line:
            print("[sm-launch] " + line.split("]: ", 1)[-1], flush=True)
    return seen + end


FINAL_COUNTERS_WAIT_S = 3.0


def await_final_counters(procs: list[Proc], obs: "Observed", idle, timeout: float = FINAL_COUNTERS_WAIT_S) -> list[str]:
    """Wait (at most ``timeout`` s) until every node that exited has its last counters (``final``
    = 1) in ``obs``: a node that ended on its own (the bridge's fail_after, the explorer at its
    target) published them as it went, and they could still be in flight when the summary was
    written (its section, e.g. the bridge's ``robot``, then came out empty). A node killed by a
    signal sends none and is not waited for. Returns the nodes whose final counters never came."""
    names = [NODE_NAMES.get(p.name) for p in procs if p.popen.returncode is not None and p.popen.returncode >= 0]
    names = [n for n in names if n]
    missing = lambda: [n for n in names if obs.diagnostics.get(n, {}).get("final") != 1.0]  # noqa: E731
    deadline = time.monotonic() + timeout
    while missing() and time.monotonic() < deadline:
        idle()
    return missing()


def robot_summary(config: dict[str, Any], sim: dict[str, float]) -> dict[str, Any]:
    """The bridge's accounting: commands, samples, discarded pairs and rejected messages by reason."""
    by = lambda prefix: {k[len(prefix):]: int(v) for k, v in sim.items() if k.startswith(prefix) and v}  # noqa: E731
    return {"config": config["robot"], "ground_truth": bool(config.get("ground_truth")),
            "commands": int(sim.get("received_commands", 0)), "samples_ok": int(sim.get("samples_ok", 0)),
            "held_out": int(sim.get("held_out", 0)), "discarded_by_reason": by("discarded."),
            "failed_samples_by_reason": by("failed."), "rejected_messages_by_reason": by("rejected.")}


# ---------------------------------------------------------------------- main
def choose_domain(requested: int | None) -> int:
    """``--domain-id``, else an exported ROS_DOMAIN_ID (the user's own tools are in it), else a
    free private one."""
    if requested is not None:
        return requested
    exported = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if exported:
        if not exported.isdigit() or not 0 <= int(exported) <= 232:
            raise SystemExit(f"ROS_DOMAIN_ID={exported!r}: must be an integer in 0..232")
        return int(exported)
    return ros_env.claim_domain_id()


def join_line(domain: int) -> str:
    """What a user types so that ``ros2 topic echo`` and friends see this run's graph."""
    return (f"export ROS_DOMAIN_ID={domain} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')}")


def prepare_reliability(config: dict[str, Any]) -> None:
    """Refuse impossible settings before anything starts; tell the explorer how many command
    readers to wait for (the simulator and the recorder), so the bag holds every command."""
    present = config["nodes"] + config["remote_nodes"]
    launch_checks.refuse_impossible(config, present)
    config["_params"]["explorer"].setdefault("subscribers", launch_checks.explorer_readers(present))


def remapped_topics(config: dict[str, Any]) -> set[str]:
    """Absolute names some node's ``-r FROM:=TO`` moves away: where that data goes is the user's
    choice, so the launcher cannot count its readers."""
    from sm_msgs_py import topics
    out: set[str] = set()
    for rules in config.get("remaps", {}).values():
        for rule in rules:
            src = rule.split(":=", 1)[0]
            if not src.startswith("__"):
                out.add(topics.resolve(src, config.get("namespace", "/")))
    return out


def drop_remapped(need: dict[str, int], publishers: dict, config: dict[str, Any]) -> tuple[dict, dict]:
    """The readiness conditions without those on remapped topics (see :func:`remapped_topics`)."""
    from sm_msgs_py import topics
    gone = remapped_topics(config)
    if not gone:
        return need, publishers
    ns = config.get("namespace", "/")
    return ({t: n for t, n in need.items() if topics.resolve(t, ns) not in gone},
            {k: n for k, n in publishers.items() if k[1] not in gone})


def graph_unready(observer, obs: Observed, need: dict[str, int], publishers: dict) -> dict[str, Any]:
    """Subscriptions not yet seen on the graph, and publishers (as the nodes report) not yet matched."""
    missing: dict[str, Any] = {t: n for t, n in need.items() if observer.count_subscribers(t) < n}
    missing.update(launch_checks.unmatched(publishers, obs.diagnostics))
    return missing


def await_remote_learner(config: dict[str, Any], obs: Observed, idle, timeout: float = 10.0) -> None:
    """A learner on another machine is not stopped from here: give its counters a moment to show
    the simulator's last batches (flushed while this side stopped) before the checks compare them."""
    if "learner" not in config.get("remote_nodes", []) or "simulator" not in config["nodes"]:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        published = obs.diagnostics.get("sm_simulator", {}).get("published", 0)
        if obs.diagnostics.get("sm_learner", {}).get("received", -1) >= published:
            return
        idle()


def final_report(summary: dict[str, Any]) -> str:
    """The launcher's last line: every check of summary.json, failed ones with their reason."""
    parts = []
    for name, c in summary["checks"].items():
        parts.append(f"{name} {c['status']}" + (f" ({c['detail']})" if c["status"] == "failed" else ""))
    if summary.get("stalled"):
        parts.append(f"stalled: {summary['stalled']}")
    foreign = summary.get("foreign_publishers") or {}
    if foreign:
        rejected = sum(summary.get("transitions", {}).get("rejected_by_node", {}).values())
        conflicts = sum((summary.get("latched_conflicts") or {}).values())
        parts.append("foreign publishers (not this run's; see summary.json): " + ", ".join(
            f"{t} from {'/'.join(sorted({p['node'] for p in v['publishers']}))} "
            f"({v['messages_seen']} recorded, {v['gaps']} gaps)" for t, v in sorted(foreign.items()))
            + f"; the nodes rejected {rejected} message(s) and {conflicts} conflicting latched input(s)")
    return f"[sm-launch] {summary['status']}; checks: " + "; ".join(parts)


def run_id(config: dict[str, Any]) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{config['world']}-{config['exploration']}-s{config['seed']}"


@dataclass
class Outcome:
    """How the run ended, as the watch decided it: the summary's status, the nodes to blame."""
    status: str = "completed"
    failed: list[str] = field(default_factory=list)
    stalled: str = ""


def wrap(text: str, indent: str = "    ", width: int = 100) -> str:
    """A long reason on several lines, every word kept (never cut to a width)."""
    import textwrap
    return "\n".join(textwrap.wrap(text, width=width, initial_indent=indent, subsequent_indent=indent,
                                    break_long_words=False, break_on_hyphens=False)) or indent


def report_failed_node(p: Proc, obs: Observed, idle) -> None:
    """A node ended the run: wait (at most FINAL_COUNTERS_WAIT_S) for its final counters, which
    carry its reason whole, then show the reason (wrapped, never cut) and the end of its log,
    read only now that the process is gone and its log complete."""
    await_final_counters([p], obs, idle)
    reason = obs.fatal.get(NODE_NAMES.get(p.name, ""), "")
    print(f"[sm-launch] node '{p.name}' exited with code {p.popen.returncode}; stopping the rest."
          + (f" Its reason:\n{wrap(reason)}" if reason else "")
          + f"\n[sm-launch] last lines of {p.log}:\n{p.tail()}", file=sys.stderr, flush=True)


def start_graph(config: dict[str, Any], run_dir: Path, env: dict[str, str], args: argparse.Namespace,
                observer, obs: Observed, procs: list[Proc], stop: signals.StopRequest, out: Outcome) -> None:
    """Start every node but the explorer, wait until the graph is ready (its subscriptions seen,
    its publishers matched as the nodes report), then start the explorer. A stop request, a dead
    node or the ready timeout ends the wait; the explorer is then not started."""
    import rclpy
    for name in START_ORDER:
        if name in config["nodes"] and name != "explorer" and not stop.requested:
            procs.append(start_node(name, config, run_dir, env))
    present = config["nodes"] + config["remote_nodes"]  # local and remote nodes of the graph
    need = readiness(present) if "explorer" in config["nodes"] else {}
    publishers = (launch_checks.publisher_readiness(present, config["namespace"])
                  if "explorer" in config["nodes"] else {})
    need, publishers = drop_remapped(need, publishers, config)
    deadline = time.monotonic() + args.ready_timeout
    while (need or publishers) and not stop.requested:
        rclpy.spin_once(observer, timeout_sec=0.1)
        missing = graph_unready(observer, obs, need, publishers)
        if not missing or any(p.popen.poll() is not None for p in procs):
            break
        if time.monotonic() > deadline:
            out.failed.append("startup")
            print(f"[sm-launch] graph not ready after {args.ready_timeout:.0f}s; unmatched subscriptions: "
                  f"{missing}", file=sys.stderr, flush=True)
            break
    if "explorer" in config["nodes"] and not out.failed and not stop.requested:
        procs.append(start_node("explorer", config, run_dir, env))
    (run_dir / "pids.json").write_text(json.dumps({p.name: p.popen.pid for p in procs}))


def run_is_done(config: dict[str, Any], obs: Observed, procs: list[Proc], now: float, done_since: list) -> bool:
    """The run reached its end: the learner is done and its last step evaluated (or 10 s passed
    since it was done), or every process ended, or a robot run without a learner has its explorer
    finished. ``done_since`` holds the moment the learner was first seen done."""
    present = config["nodes"] + config["remote_nodes"]
    explorer = next((p for p in procs if p.name == "explorer"), None)
    target = int(config["_params"]["explorer"].get("transitions", 0) or 0)
    collecting = explorer is not None and target > 0 and explorer.popen.poll() is None
    if "learner" in present and not collecting:
        learner_done = obs.learner.get("done") == 1.0
        evaluated = ("evaluator" not in present or
                     (obs.metrics and obs.metrics[-1].get("step") == obs.learner.get("step")))
        if learner_done and evaluated:
            return True
        if learner_done:  # wait a little for the last evaluation
            done_since[:] = done_since or [now]
            return now - done_since[0] > 10
        return False
    if all(p.popen.poll() is not None for p in procs):
        return True
    # a robot run without a learner (a dry run, a recording): done when the explorer is
    return bool(config.get("robot")) and explorer is not None and explorer.popen.poll() == 0


def watch(config: dict[str, Any], args: argparse.Namespace, observer, obs: Observed, procs: list[Proc],
          stop: signals.StopRequest, out: Outcome, t0: float) -> None:
    """Until the run ends: show progress, and decide why it ends (done, a failed node, a stall,
    the timeout, or a stop request)."""
    import rclpy
    next_status, dry_seen, done_since = 0.0, 0, []
    stall = launch_checks.StallWatch(args.stall_timeout, time.monotonic(),
                                     tuple(NODE_NAMES[n] for n in config["nodes"] if n in NODE_NAMES))
    explorer = next((p for p in procs if p.name == "explorer"), None)
    while not stop.requested:
        rclpy.spin_once(observer, timeout_sec=0.1)
        now = time.monotonic()
        for p in procs:
            rc = p.popen.poll()
            if rc is not None and not (p.expected_exit and rc == 0) and p.name not in out.failed:
                out.failed.append(p.name)
                report_failed_node(p, obs, lambda: rclpy.spin_once(observer, timeout_sec=0.05))
        if out.failed:
            out.status = "failed"
            return
        stuck = stall.check(obs.diagnostics, obs.waiting, now)
        if stuck is not None:
            out.stalled = stuck[1]
            out.failed.append(stuck[0])
            out.status = "stalled"
            print(f"[sm-launch] stalled: {out.stalled}; stopping the graph", file=sys.stderr, flush=True)
            return
        if now >= next_status:
            print(progress_line(config, obs, now - t0), flush=True)
            next_status = now + args.status_period
        if config.get("dry_run") and explorer is not None:  # the commands on the console, not only in the log
            dry_seen = echo_dry_run(explorer, dry_seen)
        if run_is_done(config, obs, procs, now, done_since):
            break
        if args.timeout and now - t0 > args.timeout:
            out.status = "timeout"
            return
    if stop.requested:
        return
    # a remote node's 1 Hz counters: take a fresh set before stopping (this launcher's own nodes
    # send their final counters as they stop, and those are awaited below)
    if config["remote_nodes"]:
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end and not stop.requested:
            rclpy.spin_once(observer, timeout_sec=0.05)


def stop_graph(config: dict[str, Any], observer, obs: Observed, procs: list[Proc], stop: signals.StopRequest,
               out: Outcome) -> None:
    """Stop the nodes in order (a signal now hurries the stop, see :func:`stop_all`), take their
    final counters, and blame every node that did not exit 0."""
    import rclpy
    signals_before = stop.count

    def idle() -> None:
        if rclpy.ok():
            rclpy.spin_once(observer, timeout_sec=0.05)
        else:
            time.sleep(0.05)
    remote = {NODE_NAMES[n] for n in config.get("remote_nodes", []) if n in NODE_NAMES}

    def before_stage(stage) -> None:
        if "recorder" in stage:
            obs.at_recorder_stop = {n: dict(v) for n, v in obs.diagnostics.items() if n in remote}
    stop_all(procs, idle=idle, hurried=lambda: stop.count > signals_before, before_stage=before_stage)
    for _ in range(10):  # counters still queued
        idle()
    await_final_counters(procs, obs, idle)
    await_remote_learner(config, obs, idle)
    for p in procs:
        rc = p.popen.returncode
        if rc not in (0, None) and p.name not in out.failed:  # every node exits 0 on SIGINT
            out.failed.append(p.name)


def report(summary: dict[str, Any], config: dict[str, Any], run_dir: Path, failed: list[str]) -> None:
    f = summary["final"]
    q_text = ("Q unavailable (no ground truth)" if q_unavailable(config)
              else f"Q_p {_fmt(f['Q_p'])}  Q_h {_fmt(f['Q_h'])}")
    print(f"[sm-launch] {summary['status']}: step {f['step']}  loss {_fmt(f['loss'], '.4g')}  {q_text}"
          f"  transitions {summary['transitions']['collected']}"
          f"  (discarded {summary['transitions']['discarded']}, rejected {summary['transitions']['rejected']})")
    print(f"[sm-launch] run directory: {run_dir}")
    if failed:
        print(f"[sm-launch] failed node(s): {', '.join(failed)}", file=sys.stderr, flush=True)
    print(final_report(summary), flush=True)


def main(argv: list[str] | None = None) -> int:
    """Start, wait until ready, watch, stop, report. SIGINT/SIGTERM are a request the loops check
    (:mod:`sm_msgs_py.signals`); they never raise inside an rclpy call."""
    stop = signals.install(kill_after=None)  # the launcher never dies half way: it stops its nodes
    args = parse_args(argv)
    config = resolve(args)
    run_dir = Path(args.run_dir or (REPO_BAGS / run_id(config))).resolve()
    config["_params"] = node_parameters(config, run_dir)
    prepare_reliability(config)  # refuses impossible settings before anything is created or started
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)

    if args.discovery:
        os.environ["SM_DISCOVERY"] = args.discovery
    domain = choose_domain(args.domain_id)
    env = ros_env.child_env(domain)
    ros_env.configure(os.environ, domain)
    write_commands(config, run_dir, domain)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # rclpy's own handlers would invalidate the context at once; the observer must still take the
    # nodes' final counters while they stop.
    rclpy.init(args=["sm_launch"], signal_handler_options=SignalHandlerOptions.NO)
    obs = Observed()
    observer = make_observer(obs, config["namespace"])
    procs: list[Proc] = []
    out = Outcome()
    t0 = time.monotonic()
    print(f"[sm-launch] run {run_dir}  domain {domain}  discovery {os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
          f"  namespace {config['namespace']}  nodes {','.join(config['nodes'])}", flush=True)
    print(f"[sm-launch] to join this graph from another shell: {join_line(domain)}", flush=True)
    try:
        start_graph(config, run_dir, env, args, observer, obs, procs, stop, out)
        if not out.failed:
            watch(config, args, observer, obs, procs, stop, out, t0)
        if stop.requested:
            out.status = "interrupted"
            print(f"\n[sm-launch] {signal.Signals(stop.signum).name}: stopping the graph in order "
                  "(a second signal hurries the stop)", flush=True)
    finally:
        stop_graph(config, observer, obs, procs, stop, out)
        elapsed = time.monotonic() - t0
        try:
            observer.destroy_node()
        finally:
            rclpy.try_shutdown()
    if out.failed and out.status == "completed":
        out.status = "failed"
    summary = write_outputs(config, run_dir, obs, procs, out.status, out.failed, elapsed, out.stalled)
    report(summary, config, run_dir, out.failed)
    if out.failed:
        return 1
    return {"interrupted": 130, "timeout": 2, "incomplete": 3}.get(summary["status"], 0)


if __name__ == "__main__":
    raise SystemExit(main())
