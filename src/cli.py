"""What every `key=value` command line shares (src.evaluate, src.encode, src.export; src.train
is Hydra's own): `--help` prints the module's documentation, which lists its keys."""

from __future__ import annotations

HELP_FLAGS = ("-h", "--help")


def exit_on_help(argv: list[str], doc: str | None) -> None:
    """Print `doc` and exit 0 when argv asks for help."""
    if any(a in HELP_FLAGS for a in argv):
        print((doc or "").strip())
        raise SystemExit(0)
