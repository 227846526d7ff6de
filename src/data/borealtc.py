"""BorealTC terrain classification (LaRocque et al., IROS 2024): Husky A200 proprioception,
as one configuration of src.data.recordings (conf/dataset/borealtc.yaml).

Layout: one folder per terrain; a run is `imu_XX.csv` (time,wx,wy,wz,ax,ay,az; ~100 Hz) and
`pro_XX.csv` (time,curL,curR,velL,velR; ~6.5 Hz): files "{sensor}_{recording}". The chosen
sensors are fused on one time grid at `rate` Hz over the time span that all of them cover,
by linear interpolation of each channel. Channels: imu.wx .. imu.az, then pro.curL ..
pro.velR.

A run missing a file of a requested sensor is skipped (missing: skip): a warning names the
file and the run id goes to `Splits.skipped`. So is a run shorter than one window (or one
partition).

Upstream's own pipeline (norlab-ulaval/BorealTC, `utils/preprocessing.py`) does not cut 1.7 s
windows from whole runs: `partition_data` first cuts each run into non-overlapping 5 s
partitions of IMU samples (the per-class counts it reports, 111 / 423 / 450 / 126 / 281, are
these partitions), draws the stratified 5 folds over the partitions, and `augment_data` then
slides 1.7 s windows inside each partition with a per-class stride that balances the classes
("homogeneous" augmentation). `partition`, `balance` and `span` reproduce that as options of
the recordings loader. What is left here is BorealTC's own: its classes, columns and files.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from src.data.recording_grid import fuse  # noqa: F401  (re-exported: src.data.borealtc.fuse)
from src.data.recordings import SkippedRecordingWarning, read_archive
from src.data.series import DataError, Splits

CLASSES = ("ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW")
COLUMNS = {"imu": ["wx", "wy", "wz", "ax", "ay", "az"], "pro": ["curL", "curR", "velL", "velR"]}
FILES = "{sensor}_{recording}"
HOLD = 1.5  # s: span=imu holds the wheel channels up to 1.32 s past their last sample

SkippedRunWarning = SkippedRecordingWarning  # the name this module gave it first


def load_borealtc(root: str | Path | None = None, classes: list[str] | None = None,
                  sensors: list[str] | None = None, rate: float = 50.0,
                  windows: float | None = 1.7, stride: float | None = None,
                  split: str = "run", test_fraction: float = 0.3, split_seed: int = 0,
                  fold: int = 0, n_folds: int = 5, partition: float | None = None,
                  balance: bool = False, span: str = "common") -> Splits:
    """BorealTC windows (or whole runs) with a split by run or the upstream window k-fold:
    src.data.recordings.load_recordings with BorealTC's files, columns and classes.

    root:      folder with one sub-folder per terrain; default data/borealtc.
    classes:   terrain folders to use (default the five of BorealTC; MIXED is left out).
    sensors:   subset of [imu, pro]; default both.
    rate:      Hz of the common time grid (50: the upstream IMU rate after downsampling).
    windows:   window duration in s (1.7 upstream; round(windows * rate) steps, incomplete
               last windows dropped); null = each whole run (or each partition) is one series.
    stride:    s between window starts; null = windows (non-overlapping).
    split:     run: a stratified split of the runs (test_fraction, split_seed), every window
               of a run on the same side; kfold: StratifiedKFold(n_folds) over the runs, test
               = fold `fold`; window_kfold: upstream stratified k-fold
               (StratifiedKFold(n_folds, shuffle, random_state=split_seed)) over windows, or
               over partitions when `partition` is set (as upstream), test set = fold `fold`.
    partition: null (default): windows are cut from the whole run. A duration in s (5
               upstream): each run is first cut into non-overlapping partitions of
               round(partition * rate) steps (an incomplete last one dropped) and windows are
               cut inside each partition, never across two.
    balance:   with `partition`: upstream's "homogeneous" augmentation. With P partition
               steps, W window steps and H stride steps, class c (n_c partitions, n_min in
               the smallest class) gets k_c = floor((P - W) // H * n_min / n_c) windows per
               partition (at least 1), started every (P - W) // k_c steps from 0.
    span:      common (default): the time every chosen sensor covers. imu: the IMU's own
               span, the wheel channels held at their first / last value outside theirs
               (upstream partitions the IMU record and looks the wheels up by nearest time).
    """
    sensors = list(sensors) if sensors is not None else ["imu", "pro"]
    if not sensors or any(s not in COLUMNS for s in sensors) or len(set(sensors)) < len(sensors):
        raise DataError(f"borealtc: sensors {sensors}; choose a subset of {list(COLUMNS)}")
    if split not in ("run", "kfold", "window_kfold"):
        raise DataError(f"borealtc: split must be 'run', 'kfold' or 'window_kfold', got "
                        f"{split!r}")
    if span not in ("common", "imu") or (span == "imu" and "imu" not in sensors):
        raise DataError(f"borealtc: span must be 'common' or 'imu' (with imu among the sensors), "
                        f"got {span!r} with sensors {sensors}")

    def skip(run: str, why: str) -> None:
        warnings.warn(f"borealtc: skipping run {run}: {why}", SkippedRunWarning, stacklevel=1)

    return read_archive(
        root if root is not None else "data/borealtc", skip, sensors=sensors, files=FILES,
        columns={s: COLUMNS[s] for s in sensors}, rate=rate, window=windows, stride=stride,
        partition=partition, balance=balance, span=span, hold=HOLD, labels="folders",
        classes=list(classes) if classes is not None else list(CLASSES), missing="skip",
        split=split, test_fraction=test_fraction, split_seed=split_seed, fold=fold,
        n_folds=n_folds, progress=False, download="borealtc")
