"""The one output file a command writes (src.encode, src.export), checked before any work."""

from __future__ import annotations

import os
from pathlib import Path

from src.data.series import DataError


def check_output_path(path: str | Path, suffixes: tuple[str, ...]) -> None:
    """DataError when `path` cannot take an output file: a suffix not in `suffixes`, an
    existing folder, a parent that is a file, or a folder that is not writable. For the
    commands that write one file (src.encode, src.export), before any work is done."""
    path = Path(path)
    if path.suffix not in suffixes:
        raise DataError(f"output {path}: use a {' or '.join(suffixes)} file")
    if path.is_dir():
        raise DataError(f"output {path} is a folder; name a {' or '.join(suffixes)} file")
    parent = path.absolute().parent
    while not parent.exists():  # the folders that the writer will create
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"output {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"output {path}: the folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise DataError(f"output {path} exists and is not writable")
