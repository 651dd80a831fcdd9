"""Device selection: CUDA when available, CPU otherwise."""
from __future__ import annotations

import torch


def select_device(device: "str | torch.device | None" = None) -> torch.device:
    """Return ``device`` as a torch.device; ``None``/"auto" -> cuda:0 if available else cpu."""
    if device is None or (isinstance(device, str) and device == "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)
