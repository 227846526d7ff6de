"""What every `key=value` command line shares (src.evaluate, src.encode, src.export; src.train
is Hydra's own): `--help` prints the module's documentation, which lists its keys; and the
`python` prefix that messages give for the commands they suggest."""

from __future__ import annotations

import sys
from pathlib import Path

HELP_FLAGS = ("-h", "--help")


def exit_on_help(argv: list[str], doc: str | None) -> None:
    """Print `doc` and exit 0 when argv asks for help."""
    if any(a in HELP_FLAGS for a in argv):
        print((doc or "").strip())
        raise SystemExit(0)


def python() -> str:
    """How a message should tell the user to run Python: `.venv/bin/python` when this process
    runs from the project's virtual environment (the docs' convention) and the current folder
    is the project, that interpreter's absolute path from another folder, else `python` (an
    activated or other environment)."""
    from src.io.paths import PROJECT_ROOT

    venv = PROJECT_ROOT / ".venv"
    try:
        ours = Path(sys.prefix).resolve() == venv.resolve()
    except OSError:
        ours = False
    if not ours:
        return "python"
    return ".venv/bin/python" if Path.cwd().resolve() == PROJECT_ROOT.resolve() else str(
        venv / "bin" / "python")


def command(args: str) -> str:
    """`<python> -m <args>` for a message: command("src.evaluate run_dir=x")."""
    return f"{python()} -m {args}"
