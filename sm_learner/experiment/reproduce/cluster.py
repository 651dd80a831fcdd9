"""sm-reproduce's parts as Ray tasks, for users who outgrow one machine (``--ray ADDRESS``).

Each part (one regime of one case: one batched Trainer) runs as one Ray task with one CPU (and a
GPU share when asked), training with one torch thread, in a scratch folder on whichever machine
Ray picks. The task returns its result and its files (history CSV, final encodings, result JSON);
they are written where the run was started, under ``--out``, exactly as a local part writes them.
So figures, ``results.md`` and resuming work as in a local run: a finished part (its result file
with the same config) is not sent again. A part interrupted on a remote machine restarts from its
beginning (its checkpoints stay in the remote scratch folder); Ray retries a task whose worker
died. The numbers are those of a local run with the same seed: the same code, seeds and one
thread per part.

Every machine of the cluster needs this project installed (``pip install .[cluster]``) with the
same torch build; ``ray start --head`` on one, ``ray start --address HEAD:6379`` on the others,
then ``sm-reproduce --ray HEAD:6379`` (``--ray local`` starts a one-machine cluster here).
"""
from __future__ import annotations

import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .cases import longest_first
from .part import load_result


def _import_ray():
    try:
        import ray
    except ImportError as exc:  # an optional extra
        raise RuntimeError("--ray needs Ray: pip install '.[cluster]' (or pip install ray)") from exc
    return ray


def run_part_task(unit: dict[str, Any], seed: int, device: str | None) -> dict[str, Any]:
    """One part, run in a scratch folder; returns its result and its files (name -> bytes)."""
    import torch

    from .cases import Case
    from .part import Progress, run_case

    torch.set_num_threads(1)  # one CPU per task: never oversubscribe the worker's machine
    case = Case(**{**unit, "regimes": tuple(unit["regimes"])})
    with tempfile.TemporaryDirectory(prefix="sm_reproduce_") as tmp:
        result = run_case(case, Path(tmp), seed, Progress([case], enabled=True), device, resume=False)
        folder = Path(tmp) / case.name
        files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    return {"result": result, "files": files}


def _check_reachable(address: str, timeout: float = 10.0) -> None:
    """Ray keeps retrying an address nobody answers on: say so at once instead."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise RuntimeError(f"--ray {address!r}: expected HOST:PORT (the head's GCS address, e.g. 10.0.0.5:6379) or 'local'")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise RuntimeError(f"--ray {address}: no Ray head answers there ({exc}); start one with "
                           f"`ray start --head --port {port}` on {host}") from exc


def _finished(unit, out: Path, seed: int) -> bool:
    return load_result(unit, out, seed) is not None


def run_parts(units: list, out: Path, seed: int, progress, device: str | None, resume: bool, address: str,
              gpus_per_part: float = 0.0, cpus: int | None = None) -> None:
    """Run every unfinished part on the Ray cluster at ``address`` ("local": start one here) and
    write each part's files under ``out`` as it finishes. A failed part fails the run, naming it."""
    ray = _import_ray()
    pending = longest_first([u for u in units if not (resume and _finished(u, out, seed))])
    if not pending:
        return
    started_here = not ray.is_initialized()
    if started_here:
        if address == "local":
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        else:
            _check_reachable(address)
            ray.init(address=address, log_to_driver=False)
    try:
        resources = ray.cluster_resources()
        progress.say(f"ray: {len(pending)} part(s) on a cluster of {resources.get('CPU', 0):.0f} CPU(s)"
                     + (f", {resources.get('GPU', 0):.0f} GPU(s)" if resources.get("GPU") else ""))
        task = ray.remote(run_part_task).options(num_cpus=1, num_gpus=gpus_per_part, max_retries=2)
        refs = {task.remote(asdict(u), seed, device): u for u in pending}
        failed = []
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            unit = refs.pop(ready[0])
            try:
                payload = ray.get(ready[0])
            except Exception as exc:  # noqa: BLE001 - a part's failure is reported, the others go on
                failed.append(f"{unit.name}/{unit.tag} ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})")
                continue
            folder = out / unit.name
            folder.mkdir(parents=True, exist_ok=True)
            for name, data in payload["files"].items():
                tmp = folder / f".{name}.ray"
                tmp.write_bytes(data)
                tmp.replace(folder / name)
            result = payload["result"]
            progress.finish(unit)
            progress.say(f"{unit.name}/{unit.tag}: done on the cluster in {result['wall_s']:.0f} s")
        if failed:
            raise RuntimeError(f"part(s) failed on the cluster: {', '.join(failed)}")
    finally:
        if started_here:
            ray.shutdown()

