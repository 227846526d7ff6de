"""Bad-input rows of issue 34: multi-sensor recordings (dataset=recordings, src.data.recordings;
tests/test_bad_input.py runs them), and the synthetic archive tests/test_recordings.py uses.

The archive: recordings rec0..rec<n-1>, each a folder of three sensors over [0, 20] s,
imu.csv (50 Hz: a = t, b = -t), motor.csv (15 Hz: x = 2 t) and force.csv (100 Hz: x = 3 t),
and segments.csv labelling [0, 8.25) s "normal" and [8.25, 20) s "fault" in each.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tests.bad_input.kit import Case, Ctx, _data_error, api

SENSORS = {"imu": (50, ["a", "b"]), "motor": (15, ["x"]), "force": (100, ["x"])}
SLOPES = {"imu": (1.0, -1.0), "motor": (2.0,), "force": (3.0,)}
SEGMENTS = "recording,start,end,label\n"


def sensor_csv(path: Path, times: np.ndarray, columns: list[str], slopes: tuple[float, ...],
               unit: float = 1.0) -> None:
    """time,<columns> rows: the time written times `unit`, column i = slopes[i] * time (s)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{t * unit!r}," + ",".join(repr(s * t) for s in slopes) + "\n"
                   for t in np.asarray(times, dtype=float).tolist())
    path.write_text("time," + ",".join(columns) + "\n" + rows)


def archive(root: Path, n: int = 6, seconds: float = 20.0, boundary: float = 8.25,
            unit: float = 1.0) -> Path:
    """The archive of the module docstring under root (times written times `unit`)."""
    for r in range(n):
        for sensor, (hz, columns) in SENSORS.items():
            times = np.arange(int(round(seconds * hz)) + 1) / hz
            sensor_csv(root / f"rec{r}" / f"{sensor}.csv", times, columns, SLOPES[sensor],
                       unit)
    (root / "segments.csv").write_text(SEGMENTS + "".join(
        f"rec{r},0,{boundary * unit},normal\nrec{r},{boundary * unit},{seconds * unit},fault\n"
        for r in range(n)))
    return root


def load(root: Path, **kw: Any):
    """load_recordings of the archive: the 3 sensors, segment labels, 2 s windows every 1 s
    at 10 Hz (no progress bar)."""
    from src.data.recordings import load_recordings

    return load_recordings(root, **{"sensors": list(SENSORS), "labels": "segments.csv",
                                    "rate": 10.0, "window": 2.0, "stride": 1.0,
                                    "progress": False, **kw})


def _edit(ctx: Ctx, change: Callable[[Path], Any], n: int = 4) -> Path:
    root = archive(ctx.tmp / "logs", n=n, seconds=6.0, boundary=3.0)
    change(root)
    return root


def _rewrite(rel: str, text: str) -> Callable[[Path], None]:
    return lambda root: (root / rel).write_text(text)


def _times(rel: str, times: list[float]) -> Callable[[Path], None]:
    sensor = rel.split("/")[1].split(".")[0]
    return lambda root: sensor_csv(root / rel, np.array(times), SENSORS[sensor][1],
                                   SLOPES[sensor])


def _row(ctx: Ctx, change: Callable[[Path], Any], **kw: Any) -> Callable[[], Any]:
    return lambda: load(_edit(ctx, change), **kw)


def _segments(text: str) -> Callable[[Path], None]:
    return _rewrite("segments.csv", SEGMENTS + text)


CASES: list[Case] = [
    Case("recordings-time-repeats", "load_recordings", lambda c: _row(
        c, _times("rec1/imu.csv", [0.0, 0.02, 0.02, 0.04])),
         ("rec1/imu.csv: time 0.02 at data row 2 does not increase (previous 0.02: a "
          "duplicated timestamp)",), raises=_data_error()),
    Case("recordings-time-goes-back", "load_recordings", lambda c: _row(
        c, _times("rec1/imu.csv", [0.0, 0.02, 0.01, 0.04])),
         ("rec1/imu.csv: time 0.01 at data row 2 does not increase (previous 0.02: time goes "
          "back)",), raises=_data_error()),
    Case("recordings-sensor-not-overlapping", "load_recordings", lambda c: _row(
        c, _times("rec2/force.csv", list(10.0 + np.arange(300) / 100))),
         ("rec2/force.csv: its time span [10, 12.99] s does not overlap that of",
          "(recording rec2): no common grid"), raises=_data_error()),
    Case("recordings-gap-over-max-gap", "load_recordings", lambda c: _row(
        c, _times("rec0/motor.csv", [0.0, 0.5, *(2.0 + np.arange(9) / 2)])),
         ("rec0/motor.csv: a gap of 1.5 s before data row 2 (time 2 s), longer than "
          "dataset.max_gap=1 s",), raises=_data_error()),
    Case("recordings-segment-ends-before-start", "load_recordings", lambda c: _row(
        c, _segments("rec0,0,3,normal\nrec0,5,4,fault\n")),
         ("segments.csv: data row 1 (rec0): the segment ends at 4 before it starts (5)",),
         raises=_data_error()),
    Case("recordings-segments-overlap", "load_recordings", lambda c: _row(
        c, _segments("rec0,0,3.5,normal\nrec0,3,6,fault\n")),
         ("segments.csv: data row 1 (rec0): the segment starting at 3 overlaps the one of "
          "data row 0 (until 3.5)",), raises=_data_error()),
    Case("recordings-segment-unknown-recording", "load_recordings", lambda c: _row(
        c, _segments("rec0,0,3,normal\nrec9,0,3,fault\n")),
         ("segments.csv: recording 'rec9' is not in",), raises=_data_error()),
    Case("recordings-mixed-time-units", "load_recordings", lambda c: _row(
        c, _times("rec3/motor.csv", list(np.arange(91) / 15 * 1000))),
         ("rec3/motor.csv: spans 6000 s but", "rec3/imu.csv spans 6 s of the same "
          "recording rec3: mixed time units? Write every time column in one unit "
          "(dataset.time_unit=s)"), raises=_data_error()),
    Case("recordings-segments-in-another-unit", "load_recordings", lambda c: _row(
        c, _segments("".join(f"rec{r},0,3000,normal\nrec{r},3000,6000,fault\n"
                             for r in range(4)))),
         ("segments.csv: the segments of recording rec0 span [0, 6000] s, the recording [0, 6] "
          "s (mixed time units? dataset.time_unit=s is for both)",),
         raises=_data_error()),
    Case("recordings-window-longer-than-every-recording", "load_recordings",
         lambda c: _row(c, lambda root: None, window=10.0),
         ("no usable run in", "(window 100 steps, partition None steps at 10 Hz; skipped: "
          "['rec0', 'rec1', 'rec2', 'rec3'])"), raises=_data_error(),
         warns="recordings: skipping run rec0: 61 fused steps, shorter than one window of 100"),
    Case("recordings-sensor-file-missing", "load_recordings", lambda c: _row(
        c, lambda root: (root / "rec2" / "force.csv").unlink()),
         ("rec2/force.csv is missing: recording rec2 has no file of sensor 'force' "
          "(dataset.missing=skip leaves such recordings out)",), raises=_data_error()),
    Case("recordings-sensor-file-missing-skip", "load_recordings", lambda c: _row(
        c, lambda root: (root / "rec2" / "force.csv").unlink(), missing="skip", split="kfold",
        n_folds=3), raises=None, warns="recordings: skipping run rec2: ",
         check=lambda c, s: _skipped(s, ["rec2"])),
    Case("recordings-nan-cell", "load_recordings", lambda c: _row(
        c, _rewrite("rec1/motor.csv", "time,x\n0,0\n1,\n2,4\n6,12\n")),
         ("rec1/motor.csv: value nan in column 'x', data row 1 (1 cells are not finite "
          "numbers; NaN cells are refused, never filled in)",), raises=_data_error()),
    Case("recordings-class-of-one-recording", "load_recordings", lambda c: _row(
        c, _segments("".join(f"rec{r},0,6,{'fault' if r == 3 else 'normal'}\n"
                             for r in range(4)))),
         ("class 'fault' has 1 recording(s) (rec3): a split by recording needs at least 2 per "
          "class",), raises=_data_error()),
    Case("recordings-unknown-split", "load_recordings", api(lambda c: load(
        _edit(c, lambda root: None), split="windows")),
         ("dataset.split='windows': choose one of ['recording', 'run', 'kfold', "
          "'window_kfold']",), raises=_data_error()),
]


def _skipped(splits: Any, expected: list[str]) -> None:
    assert splits.skipped == expected
    names = {n.split("@")[0] for n in [*splits.train.names, *splits.test.names]}
    assert names == {"rec0", "rec1", "rec3"}
