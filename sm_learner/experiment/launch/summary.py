"""What a run leaves: summary.json (every check, the counters, the failure reasons), metrics.csv
and the plots; and the console's last lines."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .. import checks as launch_checks
from .config import LaunchConfig
from ..outputs import write_json
from .observer import Observed, _fmt, q_unavailable, source_counters
from .params import NODE_NAMES
from .processes import Proc


def write_outputs(config: LaunchConfig, run_dir: Path, obs: Observed, procs: list[Proc], status: str,
                  failed: list[str], elapsed: float, stalled: str = "") -> dict[str, Any]:
    """summary.json (returned), metrics.csv and the plots of a finished run."""
    metrics_csv = write_metrics(run_dir, obs)
    plots = write_plots(config, run_dir, obs, metrics_csv)
    bag_path = Path(config.node_parameters()["recorder"]["output"])
    summary = build_summary(config, run_dir, obs, procs, status, failed, elapsed, stalled, bag_path)
    summary["paths"].update(metrics=str(metrics_csv), plots=plots)
    write_json(run_dir / "summary.json", summary, default=float)
    return summary


def write_metrics(run_dir: Path, obs: Observed) -> Path:
    """The evaluator's metrics in the columns every history has (sm_learner.history.COLUMNS)."""
    from sm_learner.history import History

    metrics_csv = run_dir / "metrics.csv"
    t0 = obs.metrics[0].get("_received", 0.0) if obs.metrics else 0.0
    with History(metrics_csv, append=False) as history:
        for m in obs.metrics:
            history.log(int(m.get("step", -1)), 0, m.get("loss"), m.get("Q_p"), m.get("Q_h"), m.get("lr"),
                        wall_s=m.get("_received", t0) - t0)
    return metrics_csv


def write_plots(config: LaunchConfig, run_dir: Path, obs: Observed, metrics_csv: Path) -> dict[str, str]:
    """The curves and the probe grid's projection; a failure is reported, never loses the summary."""
    plots: dict[str, str] = {}
    try:
        from sm_learner.plots import plot_curves, plot_projection
        if obs.metrics:
            plots["curves"] = str(plot_curves(str(metrics_csv), run_dir / "curves.png",
                                              title=f"{config.world} {config.exploration} seed {config.seed}"))
        if obs.encoding is not None and obs.positions is not None and len(obs.encoding) == len(obs.positions):
            plots["projection"] = str(plot_projection(obs.encoding, obs.positions, run_dir / "projection.png",
                                                      title="probe grid: h projected into P vs p"))
    except Exception as exc:  # plots are a convenience
        plots["error"] = str(exc)
    return plots


def bag_report(bag_path: Path) -> dict[str, Any]:
    bag_info: dict[str, Any] = {"path": str(bag_path)}
    if bag_path.exists():
        try:
            from sm_msgs_py.bag import bag_summary
            s = bag_summary(bag_path)
            bag_info.update(indexed=s.get("indexed"), message_counts=s.get("message_counts"))
        except Exception as exc:
            bag_info["error"] = str(exc)
    return bag_info


def build_summary(config: LaunchConfig, run_dir: Path, obs: Observed, procs: list[Proc], status: str,
                  failed: list[str], elapsed: float, stalled: str, bag_path: Path) -> dict[str, Any]:
    """Every check, the counters and the failure reasons; a failed check makes 'completed' 'incomplete'."""
    sim = source_counters(obs)
    rejected = {name: int(v.get("rejected", 0)) for name, v in obs.diagnostics.items()}
    final = dict(obs.metrics[-1]) if obs.metrics else {}
    node_params = config.node_parameters()
    checkpoint_param = str(node_params["learner"].get("checkpoint") or "")
    checks = launch_checks.run_checks(config.present, final, len(obs.metrics), bag_path, obs.diagnostics,
                                      config.namespace, config.remote_nodes,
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
        "config": config.as_dict(),
        "node_parameters": node_params,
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
                  "logs": {p.name: str(p.log) for p in procs}},
        "bag": bag_report(bag_path),
    }
    if config.robot:
        summary["robot"] = robot_summary(config, sim)
        summary["robot"]["failure_reason"] = obs.fatal.get(NODE_NAMES["robot"], "")
        if config.dry_run:  # nothing reached the arm: not a completed run
            printed = int(obs.diagnostics.get("sm_explorer", {}).get("sent_commands", 0))
            summary["dry_run"] = {"commands_printed": printed, "sent_to_arm": 0}
            if summary["status"] == "completed":
                summary["status"] = "dry run"
        if q_unavailable(config):
            summary["final"]["Q"] = "unavailable: the robot config names no ground-truth source"
    return summary


def robot_summary(config: LaunchConfig, sim: dict[str, float]) -> dict[str, Any]:
    """The bridge's accounting: commands, samples, discarded pairs and rejected messages by reason."""
    by = lambda prefix: {k[len(prefix):]: int(v) for k, v in sim.items() if k.startswith(prefix) and v}  # noqa: E731
    return {"config": config.robot, "ground_truth": bool(config.ground_truth),
            "commands": int(sim.get("received_commands", 0)), "samples_ok": int(sim.get("samples_ok", 0)),
            "held_out": int(sim.get("held_out", 0)), "discarded_by_reason": by("discarded."),
            "failed_samples_by_reason": by("failed."), "rejected_messages_by_reason": by("rejected.")}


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


def report(summary: dict[str, Any], config: LaunchConfig, run_dir: Path, failed: list[str]) -> None:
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
