"""Labels of recordings (src.data.recordings): a labels CSV read and checked, and the label
of a stretch of grid steps.

A labels CSV is either `recording,label` (one label per recording) or
`recording,start,end,label` (segments, times in the recordings' time unit, each the
half-open interval [start, end)). Segments are refused when one ends before it starts (or
where it starts), when two of one recording overlap, or when one names a recording that
is not in the archive; each error names the CSV, its data row and the value.

A stretch of steps (a window, a partition) lying inside one label takes it. One that
straddles two labels (or a label and a time no segment covers) is dropped by default;
straddle=majority keeps it with the label of most of its steps (a stretch mostly outside
every segment is still dropped; a tie goes to the label met first, in the order the
recordings are read).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from src.data.series import DataError, MissingDataError

NONE = -1  # the code of a step no segment covers
STRADDLE = ("drop", "majority")


@dataclass
class LabelTable:
    """A labels CSV read: `labels` recording -> label (recording-level) or `segments`
    recording -> [(start s, end s, label)] sorted by start (segment CSV)."""

    path: Path
    labels: dict[str, str] | None = None
    segments: dict[str, list[tuple[float, float, str]]] | None = None


def read_labels(path: Path, unit_per_s: float = 1.0) -> LabelTable:
    """Read a `recording,label` or `recording,start,end,label` CSV (see the module doc);
    segment times are divided by `unit_per_s` into seconds."""
    if not path.is_file():
        raise MissingDataError(f"{path} not found: the labels CSV named by dataset.labels "
                               "(columns recording,label or recording,start,end,label)")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty labels file") from None
    table.columns = [str(c).strip() for c in table.columns]
    cols = set(table.columns)
    if not {"recording", "label"} <= cols:
        raise DataError(f"{path}: a labels CSV needs columns recording,label or "
                        f"recording,start,end,label (it has {list(table.columns)})")
    recs = [r.strip() for r in table["recording"]]
    labels = [v.strip() for v in table["label"]]
    for row, (r, v) in enumerate(zip(recs, labels, strict=True)):
        if not r or not v:
            raise DataError(f"{path}: data row {row} has no {'recording' if not r else 'label'}")
    if not {"start", "end"} & cols:
        twice = sorted({r for r in recs if recs.count(r) > 1})
        if twice:
            raise DataError(f"{path}: recordings listed more than once: {twice[:5]} (a CSV "
                            "with start,end columns labels stretches of a recording)")
        return LabelTable(path, labels=dict(zip(recs, labels, strict=True)))
    if not {"start", "end"} <= cols:
        raise DataError(f"{path}: a segments CSV needs both start and end columns (it has "
                        f"{list(table.columns)})")
    segments: dict[str, list[tuple[float, float, str, int]]] = {}
    for row, (r, a, b, v) in enumerate(zip(recs, table["start"], table["end"], labels,
                                           strict=True)):
        try:
            start, end = float(a) / unit_per_s, float(b) / unit_per_s
        except ValueError:
            raise DataError(f"{path}: data row {row} ({r}): start {a!r} / end {b!r} are not "
                            "numbers") from None
        if not (np.isfinite(start) and np.isfinite(end)):
            raise DataError(f"{path}: data row {row} ({r}): start {a!r} / end {b!r} are not "
                            "finite numbers")
        if end <= start:
            raise DataError(f"{path}: data row {row} ({r}): the segment ends at {b} before it "
                            f"starts ({a})" if end < start else
                            f"{path}: data row {row} ({r}): the segment is empty (start = end "
                            f"= {a})")
        segments.setdefault(r, []).append((start, end, v, row))
    for r, segs in segments.items():
        segs.sort()
        for (_, e0, _, row0), (s1, _, _, row1) in zip(segs, segs[1:], strict=False):
            if s1 < e0:
                raise DataError(f"{path}: data row {row1} ({r}): the segment starting at "
                                f"{s1 * unit_per_s:g} overlaps the one of data row {row0} "
                                f"(until {e0 * unit_per_s:g})")
    return LabelTable(path, segments={r: [(a, b, v) for a, b, v, _ in s]
                                      for r, s in segments.items()})


def check_known(table: LabelTable, recordings: list[str], root: Path) -> None:
    """DataError for a recording of the labels CSV that the archive does not hold."""
    listed = table.labels if table.labels is not None else table.segments
    unknown = sorted(set(listed) - set(recordings))
    if unknown:
        raise DataError(f"{table.path}: recording {unknown[0]!r} is not in {root} "
                        f"({len(unknown)} unknown; the recordings are named like "
                        f"{recordings[:3]})")


def step_codes(segments: list[tuple[float, float, str]], t0: float, n: int, rate: float,
               code_of: dict[str, int]) -> np.ndarray:
    """(n,) int32 label code of each grid step t0 + k / rate (NONE outside every segment);
    new labels get the next code in `code_of`."""
    grid = t0 + np.arange(n) / rate
    codes = np.full(n, NONE, dtype=np.int32)
    for start, end, label in segments:
        code = code_of.setdefault(label, len(code_of))
        codes[(grid >= start) & (grid < end)] = code
    return codes


def stretch_label(codes: np.ndarray, straddle: str) -> tuple[int, str | None]:
    """(code, why dropped) of a stretch of step codes: its label when uniform (NONE and
    "outside" when outside every segment), else NONE and "straddle" (drop) or the majority
    label (majority; NONE and "outside" when most of it lies outside every segment)."""
    first = int(codes[0])
    if (codes == first).all():
        return (first, None) if first != NONE else (NONE, "outside")
    if straddle == "drop":
        return NONE, "straddle"
    counts = np.bincount(codes + 1)
    code = int(np.argmax(counts)) - 1
    return (code, None) if code != NONE else (NONE, "outside")
