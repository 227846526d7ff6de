"""BorealTC terrain classification (LaRocque et al., IROS 2024): Husky A200 proprioception.

Layout: one folder per terrain; a run is `imu_XX.csv` (time,wx,wy,wz,ax,ay,az; ~100 Hz) and
`pro_XX.csv` (time,curL,curR,velL,velR; ~6.5 Hz). The chosen sensors are fused on one time
grid at `rate` Hz over the time span that all of them cover, by linear interpolation of each
channel. Channels: wx wy wz ax ay az (imu), then curL curR velL velR (pro).

A run missing a file of a requested sensor is skipped: a warning names the file and the run
id goes to `Splits.skipped`. So is a run shorter than one window.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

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

CLASSES = ("ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW")
COLUMNS = {"imu": ["wx", "wy", "wz", "ax", "ay", "az"], "pro": ["curL", "curR", "velL", "velR"]}


def read_sensor_csv(path: Path, columns: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(T,) strictly increasing times and (T, C) values of one sensor file."""
    try:
        df = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not a readable CSV file ({e})") from None
    missing = [c for c in ["time", *columns] if c not in df.columns]
    if missing:
        raise DataError(f"{path}: no column {missing} (the header is {list(df.columns)})")
    df = df[["time", *columns]]
    if len(df) == 0:
        raise DataError(f"{path}: header only, no rows")
    for c in df.columns:
        if not pd.api.types.is_numeric_dtype(df[c]):
            numeric = pd.to_numeric(df[c], errors="coerce")
            row = int(np.flatnonzero(numeric.isna() & df[c].notna())[0])
            raise DataError(f"{path}: non-numeric value {df[c].iloc[row]!r} in column {c!r}, "
                            f"data row {row}")
    values = df.to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataError(f"{path}: value {values[row, col]} in column {df.columns[col]!r}, "
                        f"data row {row}")
    time = values[:, 0]
    step = np.diff(time)
    if (step <= 0).any():
        row = int(np.flatnonzero(step <= 0)[0]) + 1
        raise DataError(f"{path}: time {time[row]} at data row {row} does not increase "
                        f"(previous {time[row - 1]})")
    return time, values[:, 1:]


def fuse(streams: list[tuple[np.ndarray, np.ndarray]], rate: float) -> np.ndarray:
    """(T, sum C) float64 channels of all streams, linearly interpolated on a grid at `rate`
    Hz over the span that every stream covers. T = 0 when the streams do not overlap."""
    t0 = max(t[0] for t, _ in streams)
    t1 = min(t[-1] for t, _ in streams)
    if t1 < t0:
        return np.zeros((0, sum(v.shape[1] for _, v in streams)), dtype=np.float64)
    grid = t0 + np.arange(int(np.floor((t1 - t0) * rate + 1e-9)) + 1) / rate
    cols = [np.interp(grid, t, v[:, c]) for t, v in streams for c in range(v.shape[1])]
    return np.stack(cols, axis=1)


def load_borealtc(root: str | Path | None = None, classes: list[str] | None = None,
                  sensors: list[str] | None = None, rate: float = 50.0,
                  windows: float | None = 1.7, stride: float | None = None,
                  split: str = "run", test_fraction: float = 0.3, split_seed: int = 0,
                  fold: int = 0, n_folds: int = 5) -> Splits:
    """BorealTC windows (or whole runs) with a split by run or the upstream window k-fold.

    root:      folder with one sub-folder per terrain; default data/borealtc.
    classes:   terrain folders to use (default the five of BorealTC; MIXED is left out).
    sensors:   subset of [imu, pro]; default both.
    rate:      Hz of the common time grid (50: the upstream IMU rate after downsampling).
    windows:   window duration in s (1.7 upstream; round(windows * rate) steps, incomplete
               last windows dropped); null = each whole run is one varying-length series.
    stride:    s between window starts; null = windows (non-overlapping).
    split:     run: a stratified split of the runs (test_fraction, split_seed), every window
               of a run on the same side; window_kfold: upstream stratified k-fold over
               windows (StratifiedKFold(n_folds, shuffle, random_state=split_seed)), test
               set = fold `fold`.
    """
    classes = list(classes) if classes is not None else list(CLASSES)
    sensors = list(sensors) if sensors is not None else ["imu", "pro"]
    if not sensors or any(s not in COLUMNS for s in sensors) or len(set(sensors)) < len(sensors):
        raise DataError(f"borealtc: sensors {sensors}; choose a subset of {list(COLUMNS)}")
    if split not in ("run", "window_kfold"):
        raise DataError(f"borealtc: split must be 'run' or 'window_kfold', got {split!r}")
    if split == "window_kfold" and not 0 <= fold < n_folds:
        raise DataError(f"borealtc: fold {fold} outside 0..{n_folds - 1}")
    if rate <= 0:
        raise DataError(f"borealtc: rate must be positive, got {rate}")
    root = resolve_root(root if root is not None else "data/borealtc")
    win = None if windows is None else int(round(windows * rate))
    hop = win if stride is None else int(round(stride * rate))
    if win is not None and (win < 1 or hop < 1):
        raise DataError(f"borealtc: windows {windows} s / stride {stride} s at {rate} Hz "
                        "give less than one step")

    series, raw, names, run_of, skipped = [], [], [], [], []
    n_runs = 0
    for terrain in classes:
        folder = root / terrain
        if not folder.is_dir():
            raise MissingDataError(
                f"{folder} not found: download BorealTC with `python -m src.data.download "
                f"borealtc` or point dataset.root at the folder that holds {classes}")
        ids = sorted({p.stem.split("_", 1)[1] for s in sensors for p in folder.glob(f"{s}_*.csv")})
        for run in ids:
            run_id = f"{terrain}/{run}"
            paths = {s: folder / f"{s}_{run}.csv" for s in sensors}
            absent = [p for p in paths.values() if not p.is_file()]
            if absent:
                warnings.warn(f"borealtc: skipping run {run_id}: {absent[0]} is missing",
                              stacklevel=2)
                skipped.append(run_id)
                continue
            fused = fuse([read_sensor_csv(paths[s], COLUMNS[s]) for s in sensors], rate)
            if win is None:
                starts = [0] if len(fused) else []
                length = len(fused)
            else:
                starts = list(range(0, len(fused) - win + 1, hop))
                length = win
            if not starts:
                warnings.warn(f"borealtc: skipping run {run_id}: {len(fused)} fused steps, "
                              f"shorter than one window of {win}", stacklevel=2)
                skipped.append(run_id)
                continue
            for k in starts:
                series.append(fused[k:k + length])
                raw.append(terrain)
                names.append(run_id if win is None else f"{run_id}@{k / rate:.2f}s")
                run_of.append(n_runs)
            n_runs += 1
    if not series:
        raise DataError(f"{root}: no usable run in {classes} (skipped: {skipped})")
    source = f"{root} ({'+'.join(sensors)}, {rate:g} Hz)"
    labels, class_names = encode_labels(raw, source, [c for c in classes if c in set(raw)])
    full = SeriesSet(series, labels, class_names, source=source, names=names)
    run_of = np.array(run_of)

    if split == "run":
        run_labels = np.zeros(n_runs, dtype=np.int64)
        run_labels[run_of] = labels
        train_runs, _ = stratified_split(run_labels, test_fraction, split_seed)
        in_train = np.isin(run_of, train_runs)
        train_idx, test_idx = np.flatnonzero(in_train), np.flatnonzero(~in_train)
        how = f"split by run, test_fraction {test_fraction}, seed {split_seed}"
    else:
        from sklearn.model_selection import StratifiedKFold

        folds = StratifiedKFold(n_splits=n_folds, shuffle=True, random_state=split_seed)
        train_idx, test_idx = list(folds.split(np.zeros(len(labels)), labels))[fold]
        how = f"window {n_folds}-fold, fold {fold}, seed {split_seed}"
    return Splits(train=subset(full, train_idx, f"{source} train ({how})"),
                  test=subset(full, test_idx, f"{source} test ({how})"),
                  skipped=skipped)
