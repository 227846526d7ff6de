"""The online anomaly monitor: samples through the streaming encoder, windows scored by the
run's stored detector, alarms out (the library side of `python -m src.monitor`).

Scoring (context=full, the default): the streaming encoder with window=W
(src/models/streaming.py: Linear of the max over the last W steps' features, which see the
whole causal past) gives a representation after each sample, O(1) work per sample.
context=window (`crop`): each scored window is encoded alone, as the offline protocol
encodes a window (zero left context: the representation the stored detector was fit on
when W is the training window), O(W) work per scored window. Once W samples have arrived since the start (or since a reset at a gap), the
window ending at a sample is scored every `every` samples: anomaly score = -score_samples of
the stored OCSVM on the L2-normalised representation (src/evaluation/detector.py). An alarm
is a score outside the stored 3-sigma bounds [low, high] of the nominal train scores (the
rule of the offline evaluation), or with threshold=X a score above X.

Rows that cannot be scored, one policy each (docs/reliability.md, "The monitor"):
  another channel count (a CSV row with more or fewer cells)  error, naming the line
  a NaN, empty or non-numeric channel cell                    skipped and counted (bad_rows=
                                                              error: an error naming the
                                                              line, column and value)
  a timestamp not after the previous kept one                 skipped and counted
  a gap: a step of more than `gap` seconds                    the stream is reset (a new
                                                              series: the causal past is
                                                              broken) and counted; scoring
                                                              resumes W samples later
A skipped row never reaches the encoder, so no score is computed from a wrong value.

Labelled replay (label_column=...): a sample is anomalous when its label differs from the
nominal class (nominal=..., default the detector's). An anomaly is a maximal run of
anomalous samples [a, b]; it is detected by the first alarm at a sample t with
a <= t <= b + W - 1 (its window still holds anomalous samples), delay = t - a samples
(and seconds, from the time column or rate). A false alarm is an alarm whose window holds no
anomalous sample; false alarms per hour divide by the nominal samples' duration (samples x
period; the period from `rate`, else the median time step).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from src.data.series import DataError
from src.evaluation.detector import Detector
from src.models.streaming import BUFFER_STEPS, StreamingEncoder

BAD_ROWS = ("skip", "error")
GAP_PERIODS = 10  # default gap: this many periods
PERIOD_ROWS = 32  # time steps whose median is the period when no rate is given


@dataclass
class Rows:
    """A batch of input rows: values (n, C) float64 (NaN where a cell is bad), bad (n,) the
    first bad cell's description or "" (kept rows), times (n,) float64 or None, labels (n,)
    str or None, lines (n,) the rows' line numbers (1-based, the header is line 1) or
    indices."""

    values: np.ndarray
    bad: list[str]
    times: np.ndarray | None
    labels: list[str] | None
    lines: list[int]


@dataclass
class Counts:
    samples: int = 0  # rows read
    encoded: int = 0  # rows pushed to the encoder
    windows: int = 0  # windows scored
    alarms: int = 0
    skipped_bad_value: int = 0
    skipped_time_not_increasing: int = 0
    gaps: int = 0  # resets at gaps
    series: int = 0  # resets between series (.npz input)


@dataclass
class Monitor:
    """Feed rows (feed), get alarms through `emit` (one dict per alarm), then summary().

    stream: a StreamingEncoder with window=W (W = window); detector: the stored detector;
    every: score every this many samples; threshold: alarm above it (None: outside the
    detector's bounds); gap: seconds (None: GAP_PERIODS periods once a period is known);
    rate: samples per second (None: from the time column); bad_rows: BAD_ROWS;
    nominal: the label of nominal samples (labelled replay)."""

    stream: StreamingEncoder
    detector: Detector
    every: int = 1
    threshold: float | None = None
    gap: float | None = None
    rate: float | None = None
    bad_rows: str = "skip"
    nominal: str | None = None
    source: str = "input"
    emit: Callable[[dict[str, Any]], None] = print
    crop: Callable[[np.ndarray], np.ndarray] | None = None
    on_scores: Callable[[np.ndarray], None] | None = None  # gets every batch of scores
    calibrated: str | None = None  # the calibration replay the detector's bounds come from
    counts: Counts = field(default_factory=Counts)

    def __post_init__(self) -> None:
        if self.stream.window is None:
            raise ValueError("the monitor scores windows: make the stream with window=W")
        if self.bad_rows not in BAD_ROWS:
            raise DataError(f"bad_rows={self.bad_rows!r}: choose one of {list(BAD_ROWS)}")
        self.window = int(self.stream.window)
        self.since = 0  # samples since the start or the last reset
        self.last_time: float | None = None
        self.steps: list[float] = []  # the first time steps, for the period
        self.anomalous: list[bool] = []  # per encoded sample, labelled replay
        self.times: list[float] = []  # per encoded sample, when timed
        self.alarm_at: list[int] = []  # encoded-sample index of each alarm
        self.window_start: list[int] = []  # encoded-sample index where each alarm's window starts
        self.labelled = False
        self.recent = np.empty((0, self.stream.in_channels))  # context=window: last W - 1
        self.start = time.perf_counter()

    # ------------------------------------------------------------ rows in

    @property
    def period(self) -> float | None:
        if self.rate:
            return 1.0 / self.rate
        return float(np.median(self.steps)) if self.steps else None

    def _gap_limit(self) -> float | None:
        if self.gap is not None:
            return self.gap
        if self.rate or len(self.steps) >= PERIOD_ROWS:
            return GAP_PERIODS * self.period
        return None

    def new_series(self) -> None:
        """A new series (the next .npz array): reset the stream."""
        if self.since:
            self.counts.series += 1
        self._reset()

    def _reset(self) -> None:
        self.stream.reset()
        self.since = 0
        self.recent = self.recent[:0]

    def feed(self, rows: Rows) -> None:
        """Take a batch of rows: check each (policies above), encode the kept ones, score."""
        n = len(rows.lines)
        self.counts.samples += n
        if rows.labels is not None:
            self.labelled = True
        keep: list[int] = []
        for i in range(n):
            if rows.bad[i]:
                if self.bad_rows == "error":
                    self._flush(rows, keep)
                    raise DataError(f"{self.source} line {rows.lines[i]}: {rows.bad[i]} "
                                    "(bad_rows=skip skips such rows and counts them)")
                self.counts.skipped_bad_value += 1
                continue
            if rows.times is not None:
                t = float(rows.times[i])
                if self.last_time is not None:
                    step = t - self.last_time
                    if not step > 0:
                        self.counts.skipped_time_not_increasing += 1
                        continue
                    limit = self._gap_limit()
                    if limit is not None and step > limit:
                        self._flush(rows, keep)
                        keep = []
                        self.counts.gaps += 1
                        self._reset()
                    elif len(self.steps) < PERIOD_ROWS:
                        self.steps.append(step)
                self.last_time = t
            keep.append(i)
        self._flush(rows, keep)

    def _flush(self, rows: Rows, keep: list[int]) -> None:
        """Encode the kept rows (one series: no reset among them) and score their windows."""
        if not keep:
            return
        idx = np.asarray(keep)
        values = rows.values[idx]
        if rows.labels is not None:
            nominal = self.nominal if self.nominal is not None else self.detector.nominal_class
            self.anomalous.extend(rows.labels[i] != nominal for i in keep)
        if rows.times is not None:
            self.times.extend(float(rows.times[i]) for i in keep)
        for start in range(0, len(keep), BUFFER_STEPS):
            part = values[start:start + BUFFER_STEPS]
            since = self.since + np.arange(1, len(part) + 1)  # samples after each row
            score = (since >= self.window) & ((since - self.window) % self.every == 0)
            chosen = np.flatnonzero(score)
            if self.crop is None:
                z = self.stream.push(part)[chosen]  # (m, L) -> the scored rows
            else:  # context=window: each scored window encoded alone (zero left context)
                buf = np.concatenate([self.recent, part])
                r = len(self.recent)
                if len(chosen):
                    z = self.crop(np.stack([buf[r + j + 1 - self.window:r + j + 1]
                                            for j in chosen]))
                self.recent = buf[len(buf) - (self.window - 1):] if self.window > 1 \
                    else buf[:0]
            if len(chosen):
                self._score(z, [rows.lines[keep[start + j]] for j in chosen],
                            self.counts.encoded + chosen,
                            None if rows.times is None
                            else [float(rows.times[keep[start + j]]) for j in chosen])
            self.since += len(part)
            self.counts.encoded += len(part)

    def _score(self, z: np.ndarray, lines: list[int], encoded: np.ndarray,
               times: list[float] | None) -> None:
        scores = self.detector.score(z)
        if self.on_scores is not None:
            self.on_scores(scores)
        self.counts.windows += len(scores)
        low, high = self.detector.bounds
        alarm = scores > self.threshold if self.threshold is not None else \
            self.detector.is_anomalous(scores)
        for j in np.flatnonzero(alarm):
            self.counts.alarms += 1
            self.alarm_at.append(int(encoded[j]))
            self.window_start.append(int(encoded[j]) - self.window + 1)
            self.emit({"event": "alarm", "line": int(lines[j]), "sample": int(encoded[j]),
                       "time": None if times is None else times[j],
                       "score": round(float(scores[j]), 6),
                       **({"threshold": self.threshold} if self.threshold is not None
                          else {"low": round(low, 6), "high": round(high, 6)}),
                       "window": self.window})

    # ------------------------------------------------------------ summary

    def summary(self) -> dict[str, Any]:
        seconds = time.perf_counter() - self.start
        c = self.counts
        out: dict[str, Any] = {
            "event": "summary", "source": self.source, "samples": c.samples,
            "encoded": c.encoded, "windows_scored": c.windows, "alarms": c.alarms,
            "skipped": {"bad_value": c.skipped_bad_value,
                        "time_not_increasing": c.skipped_time_not_increasing},
            "gaps_reset": c.gaps, "series": c.series + (1 if c.encoded else 0),
            "window": self.window, "every": self.every,
            "rule": (f"score > {self.threshold}" if self.threshold is not None
                     else f"score outside the 3-sigma bounds of the calibration replay "
                          f"{self.calibrated}" if self.calibrated is not None
                     else "score outside the stored 3-sigma bounds"),
            "bounds": [round(b, 6) for b in self.detector.bounds],
            "seconds": round(seconds, 3),
            "samples_per_s": round(c.samples / seconds, 1) if seconds > 0 else None,
            "state_bytes": self.stream.state_bytes}
        if self.labelled:
            out.update(self._detection())
        return out

    def _detection(self) -> dict[str, Any]:
        """Detection delay and false alarms of a labelled replay (module docstring)."""
        flags = np.asarray(self.anomalous, dtype=bool)
        n = len(flags)
        alarms = np.asarray(self.alarm_at, dtype=int)
        starts = np.asarray(self.window_start, dtype=int)
        cum = np.concatenate([[0], np.cumsum(flags)])
        in_window = cum[alarms + 1] - cum[np.maximum(starts, 0)] if len(alarms) else alarms
        false = int((in_window == 0).sum()) if len(alarms) else 0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(int), [0]])))
        segments = list(zip(edges[::2], edges[1::2] - 1, strict=True))  # [a, b] inclusive
        delays, delays_s = [], []
        times = np.asarray(self.times) if len(self.times) == n else None
        for a, b in segments:
            hit = alarms[(alarms >= a) & (alarms <= b + self.window - 1)]
            if len(hit):
                t = int(hit.min())
                delays.append(t - int(a))
                if times is not None:
                    delays_s.append(float(times[t] - times[a]))
                elif self.rate:
                    delays_s.append((t - int(a)) / self.rate)
        period = self.period
        hours = (int((~flags).sum()) * period / 3600.0) if period else None
        return {"labelled": {
            "nominal": self.nominal if self.nominal is not None else self.detector.nominal_class,
            "anomalous_samples": int(flags.sum()), "nominal_samples": int((~flags).sum()),
            "anomalies": len(segments), "detected": len(delays),
            "missed": len(segments) - len(delays),
            "delay_samples": delays,
            "mean_delay_samples": round(float(np.mean(delays)), 2) if delays else None,
            "delay_s": [round(d, 4) for d in delays_s] if delays_s else None,
            "mean_delay_s": round(float(np.mean(delays_s)), 4) if delays_s else None,
            "false_alarms": false,
            "nominal_hours": round(hours, 5) if hours is not None else None,
            "false_alarms_per_hour": (round(false / hours, 3) if hours else None)}}


# ---------------------------------------------------------------- readers


@dataclass
class Columns:
    """Which input columns are the channels (indices into a row), the time and the label."""

    channels: list[int]
    names: list[str]
    time: int | None
    label: int | None


def pick_columns(header: list[str], n_channels: int, source: str,
                 run_channels: list[str] | None, columns: list[str] | None,
                 time_column: str | None, label_column: str | None) -> Columns:
    """The channel, time and label columns of a header (columns by name as src.encode takes
    them; by position, every column but the time and label ones, when the run has no
    names). DataError naming the source and the columns when they do not fit."""
    names = [str(h) for h in header]

    def find(name: str, what: str) -> int:
        if name not in names:
            raise DataError(f"{source}: no {what} column {name!r}; its columns are {names}")
        return names.index(name)

    label = find(label_column, "label") if label_column is not None else None
    timed = time_column if time_column in names else None
    tcol = names.index(timed) if timed is not None else None
    wanted = columns if columns is not None else run_channels
    if wanted is not None:
        channels = [find(c, "channel") for c in wanted]
        if columns is None:
            extra = [c for i, c in enumerate(names)
                     if i not in channels and i != tcol and i != label]
            if extra:
                raise DataError(f"{source}: columns {names} do not match the run's channels "
                                f"{run_channels} (not in the run: {extra}); columns=[...] "
                                "names the file's columns for the run's channels in order")
    else:
        channels = [i for i in range(len(names)) if i != tcol and i != label]
    if len(channels) != n_channels:
        raise DataError(f"{source}: {len(channels)} channel columns "
                        f"{[names[i] for i in channels]}; the run's encoder was trained on "
                        f"{n_channels}")
    return Columns(channels, [names[i] for i in channels], tcol, label)


def _cell(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v


def parse_rows(records: list[list[str]], lines: list[int], cols: Columns, width: int,
               source: str) -> Rows:
    """CSV records (lists of cells) and their line numbers -> Rows. A record of another cell count than the header
    (width) raises DataError naming the line (the channel count policy)."""
    n, c = len(records), len(cols.channels)
    values = np.empty((n, c), dtype=np.float64)
    bad = [""] * n
    times = np.empty(n) if cols.time is not None else None
    labels = [] if cols.label is not None else None
    for i, rec in enumerate(records):
        line = lines[i]
        if len(rec) != width:
            raise DataError(f"{source} line {line}: {len(rec)} cells, the header has {width} "
                            f"({c} channels{' + time' if cols.time is not None else ''}"
                            f"{' + label' if cols.label is not None else ''}): a row with "
                            "another channel count is refused")
        for j, k in enumerate(cols.channels):
            v = _cell(rec[k])
            values[i, j] = np.nan if v is None else v
            if not bad[i] and (v is None or not math.isfinite(v)):
                bad[i] = f"column {cols.names[j]!r} is {rec[k]!r}, not a finite number"
        if times is not None:
            v = _cell(rec[cols.time])
            if v is None or not math.isfinite(v):
                if not bad[i]:
                    bad[i] = f"time {rec[cols.time]!r} is not a finite number"
                v = np.nan
            times[i] = v
        if labels is not None:
            labels.append(_label(rec[cols.label]))
    return Rows(values, bad, times, labels, list(lines))


def _label(v: Any) -> str:
    """A label as text: 1.0 and 1 read the same."""
    if isinstance(v, str):
        try:
            f = float(v)
        except ValueError:
            return v.strip()
        v = f
    if isinstance(v, float | np.floating) and float(v).is_integer():
        return str(int(v))
    return str(v)


def read_csv(stream: IO[str], source: str, n_channels: int, batch: int = 4096,
             **pick: Any) -> Iterator[Rows]:
    """Rows of a CSV stream with a header line, `batch` records at a time (1 for standard
    input: each sample is scored as it arrives)."""
    reader = csv.reader(stream)
    header: list[str] = []
    while not header:
        try:
            header = next(reader)
        except StopIteration:
            raise DataError(f"{source}: empty input (no header line)") from None
    cols = pick_columns(header, n_channels, source, **pick)
    records: list[list[str]] = []
    lines: list[int] = []
    for rec in reader:
        if not rec:  # a blank line
            continue
        records.append(rec)
        lines.append(reader.line_num)
        if len(records) >= batch:
            yield parse_rows(records, lines, cols, len(header), source)
            records, lines = [], []
    if records:
        yield parse_rows(records, lines, cols, len(header), source)


def read_parquet(path: Path, n_channels: int, **pick: Any) -> Iterator[Rows]:
    import pandas as pd

    try:
        frame = pd.read_parquet(path)
    except Exception as e:  # pyarrow's errors have no common base
        raise DataError(f"{path}: cannot read as Parquet ({type(e).__name__}: {e})") from None
    cols = pick_columns(list(frame.columns), n_channels, str(path), **pick)
    values = frame.iloc[:, cols.channels].apply(pd.to_numeric, errors="coerce").to_numpy(
        dtype=np.float64)
    bad = ["" if ok else "a channel cell is not a finite number"
           for ok in np.isfinite(values).all(1)]
    times = None
    if cols.time is not None:
        times = pd.to_numeric(frame.iloc[:, cols.time], errors="coerce").to_numpy(np.float64)
        bad = [b or ("" if math.isfinite(t) else "time is not a finite number")
               for b, t in zip(bad, times, strict=True)]
    labels = ([_label(v) for v in frame.iloc[:, cols.label]] if cols.label is not None
              else None)
    yield Rows(values, bad, times, labels, list(range(len(frame))))


def read_npz(path: Path, n_channels: int, data_key: str = "data") -> Iterator[Rows | None]:
    """The series of an .npz (N, T, C) array (NaN end padding trimmed), one after another;
    None between series (the monitor resets). Labels (N,) of key "labels", when present,
    label every sample of their series."""
    from src.data.published import read_npz as read

    series, _ = read(path, "", data_key=data_key, labels_key=None)
    labels = None
    with np.load(path, allow_pickle=False) as f:
        if "labels" in f.files:
            labels = [_label(v) for v in np.asarray(f["labels"]).reshape(-1)]
    if series and series[0].shape[1] != n_channels:
        raise DataError(f"{path}: {data_key!r} has {series[0].shape[1]} channels; the run's "
                        f"encoder was trained on {n_channels}")
    for i, x in enumerate(series):
        if i:
            yield None
        x = np.asarray(x, dtype=np.float64)
        ok = np.isfinite(x).all(1)
        yield Rows(x, ["" if k else f"series {i}: a non-finite value" for k in ok], None,
                   None if labels is None else [labels[i]] * len(x),
                   list(range(len(x))))


def replay(monitor: Monitor, batches: Iterable[Rows | None]) -> dict[str, Any]:
    """Feed every batch (None: a new series) and return the summary."""
    for rows in batches:
        if rows is None:
            monitor.new_series()
        else:
            monitor.feed(rows)
    return monitor.summary()


def emit_json(event: dict[str, Any], out: IO[str] = sys.stdout) -> None:
    """One JSON line (flushed: a reader of the pipe sees each alarm at once)."""
    out.write(json.dumps(event) + "\n")
    out.flush()
