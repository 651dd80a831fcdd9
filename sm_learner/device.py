"""Device selection: CUDA when available, CPU otherwise."""
from __future__ import annotations

import os
import sys

import torch

# torch's thread count when sm_learner was first imported: "nobody chose yet" is this value
_STARTUP_THREADS = torch.get_num_threads()
_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def select_device(device: "str | torch.device | None" = None) -> torch.device:
    """Return ``device`` as a torch.device; ``None``/"auto" -> cuda:0 if available else cpu."""
    if device is None or (isinstance(device, str) and device == "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def apply_thread_policy(threads: int | None = None) -> int:
    """One torch CPU thread per process unless someone chose otherwise; returns the count.

    Why: the Trainer's matrices are small, and two threads per process collapse as soon as
    anything else runs (measured 317 -> 37 model-steps/s); parallelism comes from one process
    per core.  ``threads`` given: use it.  None: switch to 1 only while torch is still at its
    start-up count and neither OMP_NUM_THREADS nor MKL_NUM_THREADS is set (a process that
    set its own count beforehand keeps it, unless it happened to pick the start-up value)."""
    if threads is not None:
        if int(threads) != torch.get_num_threads():
            torch.set_num_threads(int(threads))
        return torch.get_num_threads()
    if torch.get_num_threads() != 1 and torch.get_num_threads() == _STARTUP_THREADS \
            and not any(os.environ.get(v) for v in _THREAD_ENV):
        print(f"[sm_learner] torch threads {torch.get_num_threads()} -> 1 (one per process; "
              f"pass threads=N or set OMP_NUM_THREADS to choose)", file=sys.stderr, flush=True)
        torch.set_num_threads(1)
    return torch.get_num_threads()
