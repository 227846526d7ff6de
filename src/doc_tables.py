"""Check (or rewrite) the report tables pasted into the docs against the records:
`python -m src.doc_tables [--write] [file.md ...]` (default: README.md and docs/results.md).

A pasted table is marked by the report command that builds it, in an HTML comment just above
it (blank lines between are allowed; the comment does not render):

    <!-- table: python -m src.report results/methods --where dataset=basicmotions -->
    | configuration | dataset | runs | ... |

or by `python -m src.tuned table --dataset <name>` (the tuned comparison, src.tuned).

The command is parsed with src.experiments.report's own command line (paths relative to the repository
root) and its table is rebuilt from the records alone, exactly as `src.experiments.report` writes it into
report.md. Every pasted line must equal the rebuilt one. A report table (a header starting
`| configuration | dataset | runs |`) without a marker is an error too, so no table escapes the
check. `--write` replaces each marked table by the rebuilt one (after a campaign adds runs).
Exit status 1 when a table differs or a marker is broken (without --write).
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from src.experiments import report, tuned

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FILES = ("README.md", "docs/results.md")
MARKER = re.compile(r"^<!--\s*table:\s*(.*?)\s*-->\s*$")
COMMAND = "python -m src.report"
TUNED = "python -m src.tuned table"  # the tuned comparison's tables (src.tuned)
REPORT_HEADER = "| configuration | dataset | runs |"


@dataclass
class Pasted:
    """One marked table of a markdown file: the marker's line (0-based), the command after
    `python -m src.report`, and the table's line span [start, stop)."""
    marker: int
    argv: list[str]
    start: int
    stop: int


def find_tables(lines: list[str], name: str) -> tuple[list[Pasted], list[str]]:
    """The marked tables of a file's lines and the problems found: a marker that is not a
    report command or not followed by a table, a report table without a marker."""
    found: list[Pasted] = []
    problems: list[str] = []
    marked: set[int] = set()
    for i, line in enumerate(lines):
        hit = MARKER.match(line.strip())
        if not hit:
            continue
        command = hit.group(1)
        if not command.startswith((COMMAND, TUNED)):
            problems.append(f"{name}:{i + 1}: the marker's command is not `{COMMAND} ...` "
                            f"or `{TUNED} ...`: {command!r}")
            continue
        start = i + 1
        while start < len(lines) and not lines[start].strip():
            start += 1
        if start == len(lines) or not lines[start].startswith("|"):
            problems.append(f"{name}:{i + 1}: no table follows the marker {command!r}")
            continue
        stop = start
        while stop < len(lines) and lines[stop].startswith("|"):
            stop += 1
        found.append(Pasted(i, shlex.split(command[len(COMMAND):]) if command.startswith(COMMAND)
                            else [TUNED, *shlex.split(command[len(TUNED):])], start, stop))
        marked.add(start)
    for i, line in enumerate(lines):
        if line.startswith(REPORT_HEADER) and i not in marked:
            problems.append(f"{name}:{i + 1}: a report table without a "
                            f"`<!-- table: {COMMAND} ... -->` marker above it")
    return found, problems


def rebuild(argv: list[str], root: Path = ROOT) -> list[str]:
    """The table lines that `python -m src.report <argv>` writes into report.md, built from
    the records (or run folders) alone, writing nothing. Folder paths are relative to root.
    argv starting with TUNED: the lines of `python -m src.tuned table <the rest>`."""
    if argv and argv[0] == TUNED:
        return tuned.table_lines(argv[1:], root)
    args = report.parser().parse_args(argv)
    folder = args.folder if args.folder.is_absolute() else root / args.folder
    if not folder.is_dir():
        raise SystemExit(f"error: {args.folder} is not a folder (under {root})")
    runs, _, _ = report.select(folder, args.where)
    rows = report.group(runs, folder, tuple(args.over))
    wanted = [m for m in args.metrics.split(",") if m] if args.metrics else None
    return report.table_lines(rows, report.select_metrics(runs, wanted), args.paper)


def _command(argv: list[str]) -> str:
    """The marker's command again, from a Pasted.argv."""
    if argv and argv[0] == TUNED:
        return f"{TUNED} {shlex.join(argv[1:])}"
    return f"{COMMAND} {shlex.join(argv)}"


def check_file(path: Path, write: bool = False, root: Path = ROOT) -> list[str]:
    """The differences between the marked tables of `path` and their rebuilt tables (one
    message each, with the first differing line), plus the marker problems. With write,
    the differing tables are replaced in the file and only the marker problems remain."""
    name = str(path)
    lines = path.read_text().splitlines()
    tables, problems = find_tables(lines, name)
    messages = list(problems)
    rewritten = False
    for pasted in reversed(tables):  # from the end: replacing keeps earlier line numbers
        try:
            fresh = rebuild(pasted.argv, root)
        except SystemExit as err:
            messages.append(f"{name}:{pasted.marker + 1}: {err}")
            continue
        old = lines[pasted.start:pasted.stop]
        if old == fresh:
            continue
        if write:
            lines[pasted.start:pasted.stop] = fresh
            rewritten = True
            print(f"{name}:{pasted.start + 1}: rewrote the table of "
                  f"{_command(pasted.argv)}", file=sys.stderr)
            continue
        k = next((j for j, (a, b) in enumerate(zip(old, fresh, strict=False)) if a != b),
                 min(len(old), len(fresh)))
        messages.append(
            f"{name}:{pasted.start + k + 1}: the table of {_command(pasted.argv)} "
            f"differs from its records ({len(old)} pasted lines, {len(fresh)} rebuilt)\n"
            f"  pasted:  {old[k] if k < len(old) else '(nothing)'}\n"
            f"  rebuilt: {fresh[k] if k < len(fresh) else '(nothing)'}")
    if rewritten:  # a file whose tables all match is left untouched
        path.write_text("\n".join(lines) + "\n")
    return messages


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m src.doc_tables",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="*", type=Path,
                        help=f"markdown files (default: {' '.join(DEFAULT_FILES)})")
    parser.add_argument("--write", action="store_true",
                        help="replace every differing table by the one rebuilt from the records")
    args = parser.parse_args(argv)
    files = args.files or [ROOT / f for f in DEFAULT_FILES]
    messages: list[str] = []
    count = 0
    for path in files:
        if not path.is_file():
            raise SystemExit(f"error: {path} is not a file")
        count += len(find_tables(path.read_text().splitlines(), str(path))[0])
        messages += check_file(path, write=args.write)
    for m in messages:
        print(m)
    if messages:
        raise SystemExit(1)
    print(f"{count} tables in {len(files)} files match their records")


if __name__ == "__main__":
    main()
