"""Atomic writes of run artefacts: a reader never sees a half-written file."""

from __future__ import annotations

import json
import math
import os
import stat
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


def _umask() -> int:
    """The process's umask: from /proc/self/status where Linux gives it, else read the only
    other way there is, by setting it and setting it straight back."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _open_mode(path: Path) -> int:
    """The permission bits open(path, "w") would leave: an existing file keeps its own, a new
    one gets 0o666 less the umask (0644 under the usual umask 022)."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return 0o666 & ~_umask()


def write_json_atomic(path: str | Path, obj: dict[str, Any]) -> None:
    """Write obj as pretty JSON to path through a temporary file and os.replace.

    The file gets the mode a plain open() would give it (`_open_mode`: 0644 under the usual
    umask 022), not mkstemp's private 0600, so a lab mate can read metrics.json as every
    other output of a run.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            os.chmod(tmp, _open_mode(path))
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
