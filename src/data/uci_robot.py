"""UCI Robot Execution Failures (Camarinha-Matos et al. 1999): force/torque after failures.

Files lp1.data ... lp5.data, one per learning problem. A sample is a line with its class
name, then 15 lines of 6 tab-separated integers (Fx Fy Fz Tx Ty Tz over 315 ms); blank
lines separate samples. 463 series of 6 channels x 15 steps in all.

Classes: the nominal class is "normal" (LP3 calls it "ok"; it is renamed "normal" so that
one nominal class serves every selection). With one problem the failure classes keep their
names ("collision"); with several they are prefixed by the problem ("lp1/collision",
"lp4/collision") since the same word names different failures in different problems,
while "normal" stays one class shared by all problems.

There is no published split: a stratified split with a fixed seed (per class,
round(test_fraction * n_class) series go to the test set).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from src.data.published import resolve_root
from src.data.series import (
    DataError,
    MissingDataError,
    SeriesSet,
    Splits,
    encode_labels,
    stratified_split,
    subset,
)
from src.io.commands import python

PROBLEMS = ("lp1", "lp2", "lp3", "lp4", "lp5")
NOMINAL = "normal"
STEPS, CHANNELS = 15, 6


def parse_lp(path: Path) -> tuple[list[np.ndarray], list[str], list[int]]:
    """Series (15, 6), class names and the line number of each sample of one lpX.data file."""
    if not path.is_file():
        raise MissingDataError(
            f"{path} not found: download it with `{python()} -m src.data.download uci_robot` "
            f"or point dataset.root at the folder that holds lp1.data ... lp5.data"
        )
    series, classes, starts = [], [], []
    rows: list[list[float]] = []

    def close() -> None:
        if classes and len(rows) != STEPS:
            raise DataError(f"{path}: sample {len(classes) - 1} ({classes[-1]!r}, line "
                            f"{starts[-1]}) has {len(rows)} rows; expected {STEPS}")
        if classes:
            series.append(np.array(rows, dtype=np.float64))

    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            try:
                values = [float(v) for v in fields]
            except ValueError:
                values = None
            if values is None:  # a class name starts a new sample
                if len(fields) != 1:
                    raise DataError(f"{path}: line {number} {line.strip()!r} is neither a "
                                    f"class name nor {CHANNELS} numbers")
                close()
                classes.append(fields[0])
                starts.append(number)
                rows = []
                continue
            if not classes:
                raise DataError(f"{path}: line {number} holds numbers before any class name")
            if len(values) != CHANNELS:
                raise DataError(f"{path}: sample {len(classes) - 1} ({classes[-1]!r}), line "
                                f"{number} has {len(values)} values; expected {CHANNELS}")
            rows.append(values)
    close()
    if not series:
        raise DataError(f"{path}: no samples (empty file?)")
    return series, classes, starts


def load_uci_robot(root: str | Path | None = None, problems: list[str] | None = None,
                   test_fraction: float = 0.3, split_seed: int = 0) -> Splits:
    """Stratified train/test split of the chosen learning problems (default all five).

    root:     folder holding lp1.data ... lp5.data; default data/uci_robot.
    problems: subset of lp1..lp5.
    """
    problems = list(problems) if problems is not None else list(PROBLEMS)
    unknown = [p for p in problems if p not in PROBLEMS]
    if unknown or not problems:
        raise DataError(f"uci_robot: problems {unknown or problems} not among {list(PROBLEMS)}")
    root = resolve_root(root if root is not None else "data/uci_robot")
    series, raw, names = [], [], []
    for p in problems:
        s, classes, starts = parse_lp(root / f"{p}.data")
        for k, (c, line) in enumerate(zip(classes, starts, strict=True)):
            c = NOMINAL if c in ("normal", "ok") else c
            raw.append(c if len(problems) == 1 or c == NOMINAL else f"{p}/{c}")
            names.append(f"{p}.data#{k} (line {line})")
        series += s
    source = f"{root} ({', '.join(problems)})"
    labels, class_names = encode_labels(raw, source)
    full = SeriesSet(series, labels, class_names, source=source, names=names)
    train_idx, test_idx = stratified_split(labels, test_fraction, split_seed)
    return Splits(train=subset(full, train_idx, f"{source} train"),
                  test=subset(full, test_idx, f"{source} test"))
