"""One recording's sensor files read and merged on a common time grid (src.data.recordings).

A sensor file is a CSV/Parquet table (src.data.series_files's reader) with a time column. Its
times must strictly increase (a repeated or a decreasing time is refused, naming the file,
the data row and both times), every cell must be a number (a NaN or empty cell is refused:
nothing is filled in); merging refuses a step between two samples longer than `max_gap`
seconds, and sensors of one recording whose durations differ 100-fold (mixed time units).

Grid: t0 + k / rate for k = 0 .. floor((t1 - t0) * rate), over the time [t0, t1] that every
sensor covers (span "common": no value is ever extrapolated), or over one sensor's own
span (span = that sensor's name), the others then held at their first / last value for at
most `hold` seconds past their own ends (more is refused). Each channel is linearly
interpolated between its two neighbouring samples (np.interp); across a gap up to
`max_gap` that is a straight line between the samples either side of it.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from src.data.series import DataError
from src.data.series_files import Table, _clash, _numbers

UNITS = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9}  # time column units, per second
UNIT_RATIO = 100.0  # sensors of one recording whose durations differ this much: mixed units


@dataclass
class Stream:
    """One sensor file read: (T,) strictly increasing times in seconds, (T, C) float64
    values, the C channel names (as in the file) and the file."""

    path: Path
    time: np.ndarray
    values: np.ndarray
    channels: list[str]


def read_stream(path: Path, time_column: str, columns: list[str] | None, unit: str = "s"
                ) -> Stream:
    """Read one sensor file (see the module docstring for what is refused).

    columns: the channel columns to keep, in this order; None: every column but the time.
    unit:    the time column's unit (UNITS); times are divided into seconds (unit s: as is).
    """
    time = str(time_column).strip()
    if path.suffix.lower() == ".csv":
        frame, cols = _csv_columns(path, time, columns)
        csv = True
    else:
        table = Table(path)
        names = table.channel_names(time) if columns is None else [str(c) for c in columns]
        idx, cols = table._select(None, [time, *names], None)
        frame, csv = table._read(idx), False
    if frame.shape[0] == 0:
        raise DataError(f"{path}: header only, no rows")
    if all(pd.api.types.is_numeric_dtype(d) and not pd.api.types.is_bool_dtype(d)
           for d in frame.dtypes):
        values = frame.to_numpy(dtype=np.float64, na_value=np.nan)
    else:  # the first cell that is not a number, named (src.data.series_files's reader)
        values = np.column_stack([_numbers(path, c, frame.iloc[:, j], csv)
                                  for j, c in enumerate(cols)])
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataError(f"{path}: value {values[row, col]} in column {cols[col]!r}, data row "
                        f"{row} ({int(bad.sum())} cells are not finite numbers; NaN cells are "
                        "refused, never filled in)")
    t = values[:, 0] if unit == "s" else values[:, 0] / UNITS[unit]
    step = np.diff(t)
    if (step <= 0).any():
        row = int(np.flatnonzero(step <= 0)[0]) + 1
        what = "a duplicated timestamp" if step[row - 1] == 0 else "time goes back"
        raise DataError(f"{path}: time {values[row, 0]} at data row {row} does not increase "
                        f"(previous {values[row - 1, 0]}: {what})")
    return Stream(path, t, values[:, 1:], cols[1:])


def _csv_columns(path: Path, time: str, columns: list[str] | None
                 ) -> tuple[pd.DataFrame, list[str]]:
    """The time column and the channel columns of a CSV file, parsed once (as
    src.data.series_files.Table parses it: names matched without surrounding spaces, a name used
    twice refused), and their names."""
    try:
        frame = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file") from None
    except Exception as e:  # the CSV reader raises many types for a corrupt file
        raise DataError(f"{path}: not a readable .csv file ({type(e).__name__}: {e})") from None
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
        header = next(csv.reader(f), [])
    parsed = [str(c) for c in frame.columns]
    names = ([h if h.strip() else p for h, p in zip(header, parsed, strict=True)]
             if len(header) == len(parsed) else parsed)
    stripped = [n.strip() for n in names]
    wanted = [time, *([n for n in stripped if n != time] if columns is None
                      else [str(c).strip() for c in columns])]
    missing = [c for c in wanted if c not in stripped]
    if missing:
        raise DataError(f"{path}: no column {missing} (the columns are {stripped})")
    for c in wanted:
        if stripped.count(c) > 1:
            raise DataError(_clash(path, [n for n in names if n.strip() == c], c))
    return frame.iloc[:, [stripped.index(c) for c in wanted]], wanted


def grid_size(t0: float, t1: float, rate: float) -> int:
    """Steps of the grid t0 + k / rate over [t0, t1] (0 when t1 < t0)."""
    return 0 if t1 < t0 else int(np.floor((t1 - t0) * rate + 1e-9)) + 1


def fuse(streams: list[tuple[np.ndarray, np.ndarray]], rate: float,
         span_of: int | None = None) -> np.ndarray:
    """(T, sum C) float64 channels of all (time (T_i,), values (T_i, C_i)) streams, linearly
    interpolated on a grid at `rate` Hz over the span that every stream covers
    (span_of=None), or over the span of stream `span_of` alone, the other streams held at
    their first / last value outside their own span. T = 0 when the streams do not overlap."""
    if span_of is None:
        t0 = max(t[0] for t, _ in streams)
        t1 = min(t[-1] for t, _ in streams)
    else:
        t0, t1 = streams[span_of][0][0], streams[span_of][0][-1]
    n = grid_size(t0, t1, rate)
    if n == 0:
        return np.zeros((0, sum(v.shape[1] for _, v in streams)), dtype=np.float64)
    grid = t0 + np.arange(n) / rate
    cols = [np.interp(grid, t, v[:, c]) for t, v in streams for c in range(v.shape[1])]
    return np.stack(cols, axis=1)


def check_streams(streams: list[Stream], recording: str, unit: str, span_of: int | None,
                  hold: float, max_gap: float | None = None) -> None:
    """DataError for sensors of one recording that cannot share a grid: durations that
    differ by UNIT_RATIO or more (mixed time units), a step longer than `max_gap` s, a
    sensor whose span does not overlap the others' (span common), or values held more than
    `hold` s past a sensor's ends (span of one sensor)."""
    dur = [float(s.time[-1] - s.time[0]) for s in streams]
    if len(streams) > 1 and min(dur) > 0 and max(dur) / min(dur) >= UNIT_RATIO:
        a, b = streams[int(np.argmax(dur))], streams[int(np.argmin(dur))]
        raise DataError(f"{a.path}: spans {max(dur):.6g} s but {b.path} spans {min(dur):.6g} s "
                        f"of the same recording {recording}: mixed time units? Write every "
                        f"time column in one unit (dataset.time_unit={unit})")
    for s in streams if max_gap is not None else []:
        step = np.diff(s.time)
        if step.size and step.max() > max_gap:
            row = int(np.argmax(step)) + 1
            raise DataError(f"{s.path}: a gap of {step[row - 1]:.6g} s before data row {row} "
                            f"(time {s.time[row]:.6g} s), longer than dataset.max_gap="
                            f"{max_gap:g} s: interpolation across it would invent the missing "
                            "stretch")
    if span_of is None:
        late = max(streams, key=lambda s: s.time[0])
        early = min(streams, key=lambda s: s.time[-1])
        if early.time[-1] < late.time[0]:
            raise DataError(f"{late.path}: its time span [{late.time[0]:.6g}, "
                            f"{late.time[-1]:.6g}] s does not overlap that of {early.path} "
                            f"[{early.time[0]:.6g}, {early.time[-1]:.6g}] s (recording "
                            f"{recording}): no common grid")
        return
    t0, t1 = streams[span_of].time[0], streams[span_of].time[-1]
    for s in streams:
        before, after = s.time[0] - t0, t1 - s.time[-1]
        if max(before, after) > hold:
            where = f"its first time {s.time[0]:.6g}" if before > after else \
                f"its last time {s.time[-1]:.6g}"
            raise DataError(f"{s.path}: the grid over {streams[span_of].path.name}'s span "
                            f"[{t0:.6g}, {t1:.6g}] s would hold its values "
                            f"{max(before, after):.6g} s past {where}, more than "
                            f"dataset.hold={hold:g} s")


def merge(streams: list[Stream], recording: str, rate: float, unit: str = "s",
          span_of: int | None = None, hold: float = 0.0, max_gap: float | None = None
          ) -> tuple[np.ndarray, float]:
    """(T, sum C) float64 grid values of one recording's streams (check_streams, then fuse)
    and the time of its first step in seconds."""
    check_streams(streams, recording, unit, span_of, hold, max_gap)
    t0 = (max(s.time[0] for s in streams) if span_of is None else streams[span_of].time[0])
    return fuse([(s.time, s.values) for s in streams], rate, span_of), float(t0)
