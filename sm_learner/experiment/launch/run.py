"""One launcher run: start, wait until ready, watch, stop, report. SIGINT/SIGTERM are a request
the loops check (:mod:`sm_msgs_py.signals`), never an exception raised inside an rclpy call."""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from sm_msgs_py import ros_env, signals

from .. import checks as launch_checks
from ..operator import Console, call_resume
from .cli import REPO_BAGS, parse_args, resolve, run_id
from .observer import Observed, await_remote_learner, graph_unready, make_observer, progress_line, readiness
from .config import LaunchConfig
from .params import NODE_NAMES, START_ORDER, drop_remapped, write_commands
from .processes import Proc, await_final_counters, echo_dry_run, report_failed_node, start_node, stop_all
from .summary import report, write_outputs


def choose_domain(requested: int | None, robot: bool = False) -> int:
    """``--domain-id``, else an exported ROS_DOMAIN_ID (the user's own tools are in it), else, with
    a real arm, 0 (where its driver runs when started the usual way, as every ROS tool assumes),
    else a free private one."""
    if requested is not None:
        return requested
    exported = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if exported:
        if not exported.isdigit() or not 0 <= int(exported) <= 232:
            raise SystemExit(f"ROS_DOMAIN_ID={exported!r}: must be an integer in 0..232")
        return int(exported)
    return 0 if robot else ros_env.claim_domain_id()


def robot_graph_line(domain: int, exported: bool, requested: bool) -> str:
    """Where a robot run looks for its arm, and how to change it."""
    why = ("--domain-id" if requested else "ROS_DOMAIN_ID" if exported else "ROS_DOMAIN_ID unset: 0, as every ROS tool")
    return (f"[sm-launch] robot mode: looking for the arm on ROS domain {domain} ({why}), discovery "
            f"{os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} (--discovery, or ROS_AUTOMATIC_DISCOVERY_RANGE; ROS's "
            f"default SUBNET); the arm's driver must be on the same ones: change with --domain-id N / --discovery "
            f"RANGE. Open discovery trusts every host on the network: README, 'Connect your arm'")


def join_line(domain: int) -> str:
    """What a user types so that ``ros2 topic echo`` and friends see this run's graph."""
    return (f"export ROS_DOMAIN_ID={domain} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')}")


@dataclass
class Outcome:
    """How the run ended, as the watch decided it: the summary's status, the nodes to blame."""
    status: str = "completed"
    failed: list[str] = field(default_factory=list)
    stalled: str = ""


def start_graph(config: LaunchConfig, env: dict[str, str], args: argparse.Namespace,
                observer, obs: Observed, procs: list[Proc], stop: signals.StopRequest, out: Outcome) -> None:
    """Start every node but the explorer, wait until the graph is ready (its subscriptions seen,
    its publishers matched as the nodes report), then start the explorer. A stop request, a dead
    node or the ready timeout ends the wait; the explorer is then not started."""
    import rclpy
    for name in START_ORDER:
        if name in config.nodes and name != "explorer" and not stop.requested:
            procs.append(start_node(name, config, env))
    present = config.present  # local and remote nodes of the graph
    need = readiness(present) if "explorer" in config.nodes else {}
    publishers = (launch_checks.publisher_readiness(present, config.namespace)
                  if "explorer" in config.nodes else {})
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
    if "explorer" in config.nodes and not out.failed and not stop.requested:
        procs.append(start_node("explorer", config, env))
    (config.run_dir / "pids.json").write_text(json.dumps({p.name: p.popen.pid for p in procs}))


def run_is_done(config: LaunchConfig, obs: Observed, procs: list[Proc], now: float, done_since: list) -> bool:
    """The run reached its end: the learner is done and its last step evaluated (or 10 s passed
    since it was done), or every process ended, or a robot run without a learner has its explorer
    finished. ``done_since`` holds the moment the learner was first seen done."""
    present = config.present
    explorer = next((p for p in procs if p.name == "explorer"), None)
    target = int(config.node_parameters()["explorer"].get("transitions", 0) or 0)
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
    return bool(config.robot) and explorer is not None and explorer.popen.poll() == 0


def watch(config: LaunchConfig, args: argparse.Namespace, observer, obs: Observed, procs: list[Proc],
          stop: signals.StopRequest, out: Outcome, t0: float) -> None:
    """Until the run ends: show progress, and decide why it ends (done, a failed node, a stall,
    the timeout, or a stop request)."""
    import rclpy
    next_status, dry_seen, done_since = 0.0, 0, []
    console = Console(observer, config.namespace, lambda text: print(f"[sm-launch] {text}", flush=True))
    shown_pause = ""
    stall = launch_checks.StallWatch(args.stall_timeout, time.monotonic(),
                                     tuple(NODE_NAMES[n] for n in config.nodes if n in NODE_NAMES))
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
        console.poll()
        pause = obs.waiting.get(NODE_NAMES["explorer"], "")
        pause = pause if pause.startswith("paused:") else ""
        if pause != shown_pause:
            shown_pause = pause
            print(f"[sm-launch] the explorer is {pause.upper()[:7]}{pause[7:]}; type 'resume' here, or run "
                  f"`sm-launch --resume{'' if config.namespace == '/' else ' --namespace ' + config.namespace}` "
                  "in another shell" if pause else "[sm-launch] the explorer goes on", flush=True)
        if config.dry_run and explorer is not None:  # the commands on the console, not only in the log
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
    if config.remote_nodes:
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end and not stop.requested:
            rclpy.spin_once(observer, timeout_sec=0.05)


def stop_graph(config: LaunchConfig, observer, obs: Observed, procs: list[Proc], stop: signals.StopRequest,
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
    remote = {NODE_NAMES[n] for n in config.remote_nodes if n in NODE_NAMES}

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


def resume(args: argparse.Namespace) -> int:
    """``sm-launch --resume``: ask a paused robot run's explorer to go on (an explicit, human act)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from .cli import normalize_namespace
    if args.discovery:
        os.environ["SM_DISCOVERY"] = args.discovery
    elif not os.environ.get("SM_DISCOVERY"):
        os.environ["SM_DISCOVERY"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "SUBNET"
    domain = choose_domain(args.domain_id, robot=True)
    ros_env.configure(os.environ, domain)
    rclpy.init(args=["sm_resume"], signal_handler_options=SignalHandlerOptions.NO)
    try:
        ok, message = call_resume(normalize_namespace(args.namespace))
    finally:
        rclpy.try_shutdown()
    print(f"[sm-launch] resume on domain {domain}: {'accepted' if ok else 'refused'}: {message}", flush=True)
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    """Start, wait until ready, watch, stop, report. SIGINT/SIGTERM are a request the loops check
    (:mod:`sm_msgs_py.signals`); they never raise inside an rclpy call."""
    stop = signals.install(kill_after=None)  # the launcher never dies half way: it stops its nodes
    args = parse_args(argv)
    if args.resume:
        return resume(args)
    config = resolve(args)
    config = config.with_run_dir(Path(args.run_dir or (REPO_BAGS / run_id(config))).resolve())
    run_dir = config.run_dir
    # impossible settings are refused before anything is created or started
    launch_checks.refuse_impossible(config.node_parameters(), config.transitions, config.present)
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)

    robot = bool(config.robot)
    exported = bool(os.environ.get("ROS_DOMAIN_ID", "").strip())
    if args.discovery:
        os.environ["SM_DISCOVERY"] = args.discovery
    elif robot and not os.environ.get("SM_DISCOVERY"):   # the arm's graph: the user's range, else ROS's default
        os.environ["SM_DISCOVERY"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "SUBNET"
    domain = choose_domain(args.domain_id, robot)
    env = ros_env.child_env(domain)
    ros_env.configure(os.environ, domain)
    write_commands(config, domain)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # rclpy's own handlers would invalidate the context at once; the observer must still take the
    # nodes' final counters while they stop.
    rclpy.init(args=["sm_launch"], signal_handler_options=SignalHandlerOptions.NO)
    obs = Observed()
    observer = make_observer(obs, config.namespace)
    procs: list[Proc] = []
    out = Outcome()
    t0 = time.monotonic()
    print(f"[sm-launch] run {run_dir}  domain {domain}  discovery {os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
          f"  namespace {config.namespace}  nodes {','.join(config.nodes)}", flush=True)
    print(f"[sm-launch] to join this graph from another shell: {join_line(domain)}", flush=True)
    if robot:
        print(robot_graph_line(domain, exported, args.domain_id is not None), flush=True)
    try:
        start_graph(config, env, args, observer, obs, procs, stop, out)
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
