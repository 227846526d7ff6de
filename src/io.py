"""Atomic writes of run artefacts: a reader never sees a half-written file."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any


def _clean(v: Any) -> Any:
    """JSON-safe value: NaN/Inf become null (strict JSON has no NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:  # numpy / torch scalars
        return _clean(v.item())
    return v


def write_json_atomic(path: str | Path, obj: dict[str, Any]) -> None:
    """Write obj as pretty JSON to path through a temporary file and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump({k: _clean(v) for k, v in obj.items()}, f, indent=2, sort_keys=True)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def merge_json_atomic(path: str | Path, updates: dict[str, Any]) -> dict[str, Any]:
    """Merge `updates` into the JSON object at path (created if absent); returns the result."""
    path = Path(path)
    current = json.loads(path.read_text()) if path.exists() else {}
    current.update(updates)
    write_json_atomic(path, current)
    return current
