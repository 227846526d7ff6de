"""What a long step says on the console and in <run>/train.log: `stage`, a start and an end
line (with its time) around each long step outside training (featurizer fit, SVM grid,
scoring, export), logged through `logging`; and `cli_logging`, which sends those lines to
stderr and a run's train.log for the command lines outside Hydra."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


def duration(seconds: float) -> str:
    """'40 s', '12 min', '3.5 h'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


@contextmanager
def stage(what: str, logger: logging.Logger = log) -> Iterator[None]:
    """Log `what ...` at INFO before the block and `what ... 12.3 s` after it (`what ...
    failed after 12.3 s` if it raises; the exception goes on). Cheap: two log records."""
    logger.info("%s ...", what)
    start = time.perf_counter()
    try:
        yield
    except BaseException:
        logger.info("%s ... failed after %.1f s", what, time.perf_counter() - start)
        raise
    logger.info("%s ... %.1f s", what, time.perf_counter() - start)


def cli_logging(log_file: str | None = None) -> None:
    """For a command line outside Hydra (src.evaluate, src.export): INFO lines of `src`
    to stderr and, if `log_file` is given, appended to it (a run's train.log), in Hydra's
    file format. Does nothing to a logger that already has handlers (Hydra's job logging,
    a caller's own setup) or under pytest's log capture."""
    root, pkg = logging.getLogger(), logging.getLogger("src")
    if root.handlers or pkg.handlers:
        return
    console = logging.StreamHandler(sys.stderr)
    console.setFormatter(logging.Formatter("%(message)s"))
    pkg.addHandler(console)
    if log_file is not None:
        try:
            file = logging.FileHandler(log_file, mode="a", encoding="utf-8")
        except OSError as e:  # a read-only run folder: the console still gets the lines
            pkg.warning("%s: not writable (%s); stage lines on the console only", log_file,
                        e.strerror)
        else:
            file.setFormatter(logging.Formatter(
                "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
            pkg.addHandler(file)
    pkg.setLevel(logging.INFO)
