"""What every way of running an experiment leaves behind, written one way: files replaced
atomically (a crash or a reader in between never sees half a summary)."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def write_atomic(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json(path: Path | str, obj: Any, **kwargs: Any) -> Path:
    """JSON through :func:`write_atomic` (``kwargs`` go to json.dumps; indent 2 by default)."""
    kwargs.setdefault("indent", 2)
    return write_atomic(path, json.dumps(obj, **kwargs) + "\n")
