"""Check a packed store as training would open it, and time it:

    python -m src.data.verify path=/data/store [verify=full|fast] [cold=false]

Runs src.data.packed.load_packed (the offsets, the label codes, the statistics' sanity
check, then the checksums under `verify`, default full) and prints one line: what was
checked, the bytes hashed and the seconds it took; a damaged store gives one "error: ..."
line naming the file and what does not match (exit status 1). cold=true first drops the
store's files from the page cache (posix_fadvise DONTNEED), to time an open after a reboot
or on another node; the default times what the page cache holds now.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from src.data.checksums import SAMPLE_BLOCKS, SAMPLE_BYTES, VERIFY_DEFAULT, drop_cache
from src.data.series import DataError
from src.io.commands import exit_on_help, python

ARGS = {"path": None, "verify": VERIFY_DEFAULT, "cold": "false"}


def parse(argv: list[str]) -> dict[str, str]:
    """The key=value arguments over ARGS; DataError for an unknown key or a missing path."""
    args = dict(ARGS)
    for a in argv:
        key, sep, value = a.partition("=")
        if not sep or key not in ARGS:
            raise DataError(f"argument {a!r}: expected one of {', '.join(f'{k}=' for k in ARGS)}")
        args[key] = value
    if args["path"] is None:
        raise DataError(f"missing path=<folder written by {python()} -m src.data.pack>")
    if args["cold"] not in ("true", "false"):
        raise DataError(f"cold={args['cold']!r}: must be true or false")
    return args


def hashed_bytes(path: Path, mode: str) -> int:
    """The bytes `mode` reads to hash the store's files (fast: all but a sample of values)."""
    total = 0
    for f in path.glob("*/*.npy"):
        size = f.stat().st_size
        sampled = mode == "fast" and f.name == "values.npy"
        total += min(size, SAMPLE_BLOCKS * SAMPLE_BYTES) if sampled else size
    return total if mode != "off" else 0


def verify(argv: list[str]) -> str:
    """Open the store as load_packed does; the line to print."""
    from src.data.packed import load_packed

    args = parse(argv)
    path = Path(args["path"]).expanduser().absolute()
    if args["cold"] == "true":
        for f in path.rglob("*"):
            if f.is_file():
                drop_cache(f)
    start = time.perf_counter()
    splits = load_packed(path, args["verify"])
    seconds = time.perf_counter() - start
    mode = args["verify"]
    read = hashed_bytes(path, mode)
    return (f"verified {path} (verify={mode}, {'cold' if args['cold'] == 'true' else 'warm'}"
            f" cache): {len(splits.train)} train and {len(splits.test)} test series, "
            f"{read / 2**20:.1f} MiB hashed in {seconds:.2f} s")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    try:
        print(verify(argv))
    except DataError as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
