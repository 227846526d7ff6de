"""Recordings of several sensors, merged on one time grid and cut into labelled windows:
`dataset=recordings` (conf/dataset/recordings.yaml; BorealTC is one configuration of it).

    root/<class>/<recording>/<sensor>.csv     files: "{recording}/{sensor}" (default)
    root/<class>/<sensor>_<recording>.csv     files: "{sensor}_{recording}" (BorealTC)
    root/<class>/<recording>.csv              sensors: null (one file per recording)

A recording's id is its path under root without the sensor part ("normal/run3"). Its
sensor files are read (src.data.recording_grid: strictly increasing times, no NaN cell, no
gap over max_gap) and merged on a grid at `rate` Hz; channels are named
"<sensor>.<column>". Labels come from the class folder (labels: folders), a CSV of
recording,label, or a CSV of segments recording,start,end,label (src.data.segments), or
are absent (labels: null).

Windows: `window` and `stride` in seconds (round(s * rate) steps), or in grid steps as a
string with the suffix "steps" ("128steps"); stride null = window (no overlap); the
incomplete last window is dropped; window null keeps each whole recording (each segment,
with segment labels) as one series. `partition` (upstream BorealTC) first cuts recordings
into partitions and windows inside them; `balance` gives each class its own stride.
Windows are named "<recording>@<s>s", s the seconds from the recording's first grid step.

Splits: recording (alias run): a split of the recordings, stratified by each one's most
frequent label, so that no recording has windows on both sides; kfold: StratifiedKFold
over the recordings, test = fold `fold`; window_kfold: StratifiedKFold over the windows
(over partitions when `partition` is set). window_kfold LEAKS: windows of one recording,
overlapping or seconds apart, land on both sides, so a test score measures how well the
model recognises a recording it has seen, not new data; it is there to reproduce
published protocols (BorealTC's) only. The train set carries each window's recording
(SeriesSet.groups), so that dataset.val_fraction splits by recording too.

pack=<dir>: the grids are spilled to disk one recording at a time and the windows written
to a packed store (src.data.pack) that training reads memory-mapped: memory bounded by one
recording whatever the archive's size. A store there that this loader wrote with the same
arguments is reused.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from src.data.published import resolve_root
from src.data.recording_grid import UNIT_RATIO, UNITS, merge, read_stream
from src.data.recording_windows import (
    Cut,
    Kept,
    cut_windows,
    pieces_of,
    report_dropped,
    split_windows,
    to_steps,
    window_names,
)
from src.data.segments import (
    STRADDLE,
    check_known,
    read_labels,
    step_codes,
)
from src.data.series import (
    DataError,
    MissingDataError,
    SeriesSet,
    Splits,
    encode_labels,
    subset,
)
from src.data.series_files import data_files

SPLIT_MODES = ("recording", "run", "kfold", "window_kfold")


class SkippedRecordingWarning(UserWarning):
    """A recording left out (a sensor file missing with missing=skip, too short, no window
    inside one label); its id is in Splits.skipped too."""


def find_recordings(root: Path, sensors: list[str] | None, files: str | None,
                    exclude: Path | None) -> tuple[dict[str, dict[str, Path]], list[str]]:
    """{recording id: {sensor: file}} of the data files under root matched by the `files`
    pattern, and the files it does not match (relative)."""
    pattern = files or ("{recording}/{sensor}" if sensors else "{recording}")
    if sensors and "{sensor}" not in pattern or "{recording}" not in pattern:
        raise DataError(f"dataset.files={pattern!r}: needs {{recording}}"
                        + (" and {sensor}" if sensors else ""))
    def regex(sensor: str) -> re.Pattern:
        body = re.escape(pattern).replace(re.escape("{recording}"), "(?P<recording>[^/]+)")
        return re.compile("(?:(?P<dir>.+)/)?" + body.replace(re.escape("{sensor}"),
                                                             f"(?P<sensor>{sensor})"))

    chosen = regex("|".join(re.escape(s) for s in sensors or []))
    other = regex("[^/]+?")  # a file of a sensor not chosen: left out on purpose
    found: dict[str, dict[str, Path]] = {}
    unmatched = []
    for p in data_files(root, exclude):
        rel = p.relative_to(root).with_suffix("").as_posix()
        m = chosen.fullmatch(rel)
        if m is None:
            if not (sensors and other.fullmatch(rel)):
                unmatched.append(p.relative_to(root).as_posix())
            continue
        rid = f"{m['dir']}/{m['recording']}" if m["dir"] else m["recording"]
        sensor = m["sensor"] if sensors else ""
        have = found.setdefault(rid, {})
        if sensor in have:
            raise DataError(f"{p}: a second file for sensor {sensor or 'of'} recording {rid} "
                            f"(first {have[sensor]})")
        have[sensor] = p
    return found, unmatched


def _order(found: dict[str, dict[str, Path]], root: Path, labels: str | None,
           classes: list[str] | None, download: str | None) -> list[str]:
    """The recording ids to read, in order: by class folder (classes' order) then id."""
    if labels != "folders":
        return sorted(found)
    if classes is None:
        classes = sorted({r.split("/")[0] for r in found if "/" in r})
    for c in classes:
        if not (root / c).is_dir():
            how = (f"download it with `python -m src.data.download {download}` or "
                   if download else "")
            raise MissingDataError(f"{root / c} not found: {how}point dataset.root at the "
                                   f"folder that holds the class folders {classes}")
    rank = {c: i for i, c in enumerate(classes)}
    ids = [r for r in found if "/" in r and r.split("/")[0] in rank]
    outside = sorted(r for r in found if "/" not in r)
    if outside:
        warnings.warn(f"{root}: ignored {len(outside)} recording(s) outside a class folder, "
                      f"first {outside[0]!r} (labels: folders takes each label from the "
                      "folder a recording sits in)", stacklevel=4)
    return sorted(ids, key=lambda r: (rank[r.split("/")[0]], r))


def _expected(root: Path, rid: str, pattern: str, sensor: str, suffix: str) -> Path:
    """The file that `pattern` names for `sensor` of recording `rid`."""
    folder, _, name = rid.rpartition("/")
    return root / folder / (pattern.format(sensor=sensor, recording=name) + suffix)


def _plain(value: Any) -> Any:
    """A config value as JSON types (Hydra's DictConfig / ListConfig as dict / list)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or type(value).__name__ == "ListConfig":
        return [_plain(v) for v in value]
    return value if value is None or isinstance(value, (str, int, float, bool)) else str(value)


def read_archive(root: str | Path | None, on_skip: Callable[[str, str], None],
                 sensors: list[str] | None = None, files: str | None = None,
                 columns: list[str] | dict[str, list[str]] | None = None,
                 time_column: str = "time", time_unit: str = "s", rate: float = 50.0,
                 window: float | str | None = 2.0, stride: float | str | None = None,
                 partition: float | str | None = None, balance: bool = False,
                 span: str = "common", max_gap: float | None = 1.0, hold: float = 1.0,
                 labels: str | None = "folders", classes: list[str] | None = None,
                 straddle: str = "drop", missing: str = "error", split: str = "recording",
                 test_fraction: float = 0.3, split_seed: int = 0, fold: int = 0,
                 n_folds: int = 5, pack: str | None = None, progress: bool = True,
                 download: str | None = None) -> Splits:
    """load_recordings, with `on_skip(recording, why)` called for each recording left out
    (the public loaders warn there, so that the warning names their own file)."""
    args = {k: _plain(v) for k, v in locals().items() if k not in ("on_skip", "progress")}
    if root is None:
        raise DataError("dataset=recordings needs dataset.root=<folder of recordings>")
    sensors = None if sensors is None else [str(s) for s in sensors]
    if sensors is not None and (not sensors or len(set(sensors)) < len(sensors)):
        raise DataError(f"dataset.sensors={sensors}: name each sensor once")
    for key, value, allowed in (("split", split, SPLIT_MODES), ("straddle", straddle, STRADDLE),
                                ("missing", missing, ("error", "skip")),
                                ("time_unit", time_unit, tuple(UNITS))):
        if value not in allowed:
            raise DataError(f"dataset.{key}={value!r}: choose one of {list(allowed)}")
    if split in ("kfold", "window_kfold") and not 0 <= fold < n_folds:
        raise DataError(f"dataset.fold: fold {fold} outside 0..{n_folds - 1}")
    if rate <= 0:
        raise DataError(f"dataset.rate must be positive, got {rate}")
    span_of = None
    if span != "common":
        if sensors is None or span not in sensors:
            raise DataError(f"span must be 'common' or one of the sensors {sensors}, got {span!r}")
        span_of = sensors.index(span)
    win, part = to_steps(window, rate, "window"), to_steps(partition, rate, "partition")
    hop = win if stride is None else to_steps(stride, rate, "stride")
    if part is not None and win is not None and win > part:
        raise DataError(f"partition {partition} at {rate:g} Hz is {part} steps, shorter than "
                        f"one window of {win}")
    if balance and (part is None or win is None):
        raise DataError("balance needs a partition and windows (upstream BorealTC: partition "
                        "5, windows 1.7, stride 0.1)")
    root = resolve_root(root)
    if not root.is_dir():
        raise MissingDataError(f"{root} not found: dataset.root must be a folder of recordings")
    table_path = None if labels in (None, "folders") else (
        Path(labels) if Path(labels).is_absolute() else root / labels)
    table = None if table_path is None else read_labels(table_path, UNITS[time_unit])
    found, unmatched = find_recordings(root, sensors, files, table_path)
    if unmatched:
        warnings.warn(f"{root}: ignored {len(unmatched)} file(s) that dataset.files does not "
                      f"match, first {unmatched[0]!r}", stacklevel=3)
    if table is not None:
        check_known(table, sorted(found), root)
    order = _order(found, root, labels, None if classes is None else list(classes), download)
    if not order:
        raise DataError(f"{root}: no recording" + (" in a class folder" if labels == "folders"
                                                   else ""))
    pattern = files or ("{recording}/{sensor}" if sensors else "{recording}")
    keys = sensors or [""]
    cols = {s: (columns.get(s) if isinstance(columns, Mapping) else columns) for s in keys}
    store = None if pack is None else Path(pack).expanduser().absolute()
    if store is not None:
        reused = _reuse(store, args)
        if reused is not None:
            return reused
        store.parent.mkdir(parents=True, exist_ok=True)
    spill = None if store is None else Path(tempfile.mkdtemp(prefix=f".{store.name}.spill-",
                                                              dir=store.parent))
    try:
        kept, skipped, code_of = [], [], {}
        dropped, channels, first = {"straddle": 0, "outside": 0}, None, None
        if progress:  # tqdm imported only when shown (BorealTC's loads show none)
            from tqdm.auto import tqdm

            order = tqdm(order, unit="recording", desc="read recordings", dynamic_ncols=True,
                         mininterval=0.5)
        for rid in order:
            paths = found[rid]
            absent = [s for s in keys if s not in paths]
            if absent:
                path = _expected(root, rid, pattern, absent[0], next(iter(paths.values())).suffix)
                if missing == "error":
                    raise DataError(f"{path} is missing: recording {rid} has no file of sensor "
                                    f"{absent[0]!r} (dataset.missing=skip leaves such "
                                    "recordings out)")
                on_skip(rid, f"{path} is missing")
                skipped.append(rid)
                continue
            streams = [read_stream(paths[s], time_column, cols[s], time_unit)
                       for s in keys]
            names = [f"{s}.{c}" if sensors else c for s, st in zip(keys, streams, strict=True)
                     for c in st.channels]
            if channels is None:
                channels, first = names, rid
            elif names != channels:
                raise DataError(f"{paths[keys[0]]}: recording {rid} has channels {names}; "
                                f"recording {first} has {channels}")
            grid, t0 = merge(streams, rid, rate, time_unit, span_of, hold, max_gap)
            del streams
            code, codes, segs = 0, None, None  # unlabelled: one code, no class
            if labels == "folders":
                code = code_of.setdefault(rid.split("/")[0], len(code_of))
            elif table is not None and table.labels is not None:
                if rid not in table.labels:
                    raise DataError(f"{table.path}: no label for recording {rid!r}")
                code = code_of.setdefault(table.labels[rid], len(code_of))
            elif table is not None:
                segs = table.segments.get(rid)
                if not segs:
                    on_skip(rid, f"no segment of {table.path.name} labels it")
                    skipped.append(rid)
                    continue
                t1 = t0 + (len(grid) - 1) / rate
                extent = max(e for _, e, _ in segs) - segs[0][0]
                if segs[0][0] > t1 or max(e for _, e, _ in segs) < t0 or \
                        t1 > t0 and extent >= UNIT_RATIO * (t1 - t0):
                    raise DataError(f"{table.path}: the segments of recording {rid} span "
                                    f"[{segs[0][0]:.6g}, {segs[0][0] + extent:.6g}] s, the "
                                    f"recording [{t0:.6g}, {t1:.6g}] s (mixed time units? "
                                    f"dataset.time_unit={time_unit} is for both)")
                code, codes = None, step_codes(segs, t0, len(grid), rate, code_of)
            pieces, why = pieces_of(len(grid), part, win, code, codes, segs, t0, rate, straddle,
                                  code_of, dropped)
            if not pieces:
                on_skip(rid, why)
                skipped.append(rid)
                continue
            if spill is not None:  # memory bounded by one recording: its arrays to disk
                np.save(spill / f"{len(kept)}.npy", grid)
                grid = spill / f"{len(kept)}.npy"
                if codes is not None:
                    np.save(spill / f"{len(kept)}.codes.npy", codes)
                    codes = spill / f"{len(kept)}.codes.npy"
            kept.append(Kept(rid, grid, codes, pieces))
        where = list(classes) if classes is not None else str(root)
        if not kept:
            raise DataError(f"{root}: no usable run in {where} (window {win} steps, partition "
                            f"{part} steps at {rate:g} Hz; skipped: {skipped[:5]}"
                            f"{' ...' if len(skipped) > 5 else ''})")
        cut = cut_windows(kept, code_of, win, hop, part, balance, straddle, dropped, on_skip,
                          skipped)
        source = f"{root} ({'+'.join(sensors)}, {rate:g} Hz)" if sensors else \
            f"{root} ({rate:g} Hz)"
        report_dropped(source, dropped, straddle)
        raw = [cut.label_names[c] for c in cut.codes] if labels is not None else None
        order_ = None if classes is None or raw is None else [
            c for c in map(str, classes) if c in set(raw)]
        y, class_names = encode_labels(raw, source, order_) if raw is not None else (None, [])
        train_idx, test_idx, how = split_windows(cut, y, class_names, split, test_fraction,
                                                 split_seed, fold, n_folds, partition, kept)
        name_of = window_names(kept, cut, rate, win is None and part is None and
                               (table is None or table.segments is None))
        if store is not None:
            return _write_pack(store, kept, cut, y, class_names, name_of, channels, source,
                               train_idx, test_idx, how, skipped, args, progress)
        series = [kept[r].grid[k:k + n] for r, k, n in zip(cut.rec.tolist(), cut.start.tolist(),
                                                             cut.length.tolist(), strict=True)]
        full = SeriesSet(series, y, class_names, source=source,
                         names=[name_of(j) for j in range(len(series))], channels=channels,
                         groups=cut.rec)
    finally:
        if spill is not None:
            shutil.rmtree(spill, ignore_errors=True)
    return Splits(train=subset(full, train_idx, f"{source} train ({how})"),
                  test=subset(full, test_idx, f"{source} test ({how})"), skipped=skipped)


class _Names:
    """The window names of one split, made on demand (a packed archive's millions)."""

    def __init__(self, names: Callable[[int], str], idx: np.ndarray):
        self._names, self._idx = names, idx

    def __len__(self) -> int:
        return len(self._idx)

    def __getitem__(self, i: int) -> str:
        return self._names(int(self._idx[i]))

    def __iter__(self) -> Iterator[str]:
        return (self._names(int(j)) for j in self._idx)


def _reuse(store: Path, args: dict[str, Any]) -> Splits | None:
    """The packed store at `store` when this loader wrote it from the same arguments."""
    from src.data.packed import MANIFEST, load_packed

    try:
        recorded = json.loads((store / MANIFEST).read_text())["dataset"].get("recordings")
    except (OSError, ValueError, KeyError, AttributeError):
        return None
    if recorded != args:
        return None
    print(f"{store}: reusing the packed windows of the same recordings options", flush=True)
    return load_packed(store)


def _write_pack(store: Path, kept: list[Kept], cut: Cut, y: np.ndarray | None,
                class_names: list[str], name_of: Callable[[int], str], channels: list[str], source: str,
                train_idx: np.ndarray, test_idx: np.ndarray, how: str, skipped: list[str],
                args: dict[str, Any], progress: bool) -> Splits:
    """Write the windows (read from the spilled grids, one recording at a time) to a packed
    store at `store` (overwriting one that this loader wrote) and open it."""
    from src.data.packed import MANIFEST, load_packed
    from src.data.store_writer import SplitSource, write_store

    def blocks(idx: np.ndarray) -> Iterator[np.ndarray]:
        current, grid = -1, None
        for j in idx.tolist():
            r = int(cut.rec[j])
            if r != current:
                current, grid = r, np.load(kept[r].grid, mmap_mode="r")
            k = int(cut.start[j])
            yield np.asarray(grid[k:k + int(cut.length[j])])

    def split(idx: np.ndarray, what: str) -> SplitSource:
        return SplitSource(cut.length[idx], lambda: blocks(idx), None if y is None else y[idx],
                           list(class_names), _Names(name_of, idx),
                           f"{source} {what} ({how})", np.asarray(cut.rec[idx], dtype=np.int64))

    overwrite = (store / MANIFEST).is_file() and "recordings" in json.loads(
        (store / MANIFEST).read_text()).get("dataset", {})
    write_store(store, {"train": split(train_idx, "train"), "test": split(test_idx, "test")},
                len(channels), dataset={"name": "recordings", "channels": channels,
                                        "recordings": args},
                skipped=skipped, overwrite=overwrite, progress=progress)
    return load_packed(store)


def load_recordings(root: str | Path | None = None, name: str = "recordings",
                    **options: Any) -> Splits:
    """Windows (or whole recordings) of the multi-sensor recordings under `root`, split
    without leaks (module docstring; the options and their defaults: read_archive, and
    conf/dataset/recordings.yaml). A recording left out warns "<name>: skipping run <id>:
    <why>" (SkippedRecordingWarning) and is listed in Splits.skipped."""
    def skip(recording: str, why: str) -> None:
        warnings.warn(f"{name}: skipping run {recording}: {why}", SkippedRecordingWarning,
                      stacklevel=1)

    return read_archive(root, skip, **options)
