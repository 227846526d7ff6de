"""The user's own data, without code: a folder of CSV/Parquet files, or (N, T, C) .npz arrays.

Folder: one file per series (rows = time steps, columns = channels, an optional time column
that is dropped). Labels come from the sub-folder names (`labels: folders`; files beside
the class folders, such as metadata CSVs, are ignored with one warning), from a CSV
file with columns `file,label` (paths relative to the root), or are absent (`labels: null`).
If the root holds `train/` and `test/` sub-folders, that split is used; otherwise a
stratified split with a fixed seed. Links to folders and files are followed (each real
folder walked once); column names are matched without surrounding spaces.

npz: `data` (N, T, C) with optional `labels` (N,), NaN padding at the end marking shorter
series; a second file for the test set, or a stratified seeded split.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from src.data.published import read_npz, resolve_root
from src.data.series import (
    DataError,
    MissingDataError,
    SeriesSet,
    Splits,
    encode_labels,
    stratified_split,
    strip_trailing_nan,
    subset,
)

SUFFIXES = (".csv", ".parquet", ".pq")


def read_table(path: Path, time_column: str | None, columns: list[str] | None,
               warned: set[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """(T, C) float64 values of one CSV/Parquet series and its channel names.

    The time column is dropped when present; `columns` selects channels (default: all).
    Trailing all-NaN rows are removed; any other NaN is refused later by SeriesSet.
    Names are matched without surrounding spaces (' Force Sensor 1' is 'Force Sensor 1'),
    with a warning naming each stripped column not yet in `warned` (a set shared by the
    files of one load, so that each is named once); two columns equal once stripped raise
    DataError.
    """
    try:
        df = pd.read_parquet(path) if path.suffix != ".csv" else pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file") from None
    except Exception as e:  # parquet/CSV readers raise many types for a corrupt file
        raise DataError(f"{path}: not a readable {path.suffix} file ({type(e).__name__}: {e})"
                        ) from None
    df.columns = _strip_names(path, [str(c) for c in df.columns], warned)
    time_column = None if time_column is None else str(time_column).strip()
    columns = None if columns is None else [str(c).strip() for c in columns]
    if time_column is not None and time_column in df.columns:
        df = df.drop(columns=time_column)
    if columns is not None:
        missing = [c for c in columns if c not in df.columns]
        if missing:
            raise DataError(f"{path}: no column {missing} (the columns are {list(df.columns)})")
        df = df[list(columns)]
    if df.shape[1] == 0:
        raise DataError(f"{path}: no channel column")
    if df.shape[0] == 0:
        raise DataError(f"{path}: no rows (empty series)")
    for c in df.columns:
        if not (pd.api.types.is_numeric_dtype(df[c]) or pd.api.types.is_bool_dtype(df[c])):
            numeric = pd.to_numeric(df[c], errors="coerce")
            row = int(np.flatnonzero(numeric.isna() & df[c].notna())[0])
            raise DataError(f"{path}: non-numeric value {df[c].iloc[row]!r} in column {c!r}, "
                            f"data row {row}")
    return strip_trailing_nan(df.to_numpy(dtype=np.float64)), list(df.columns)


def _strip_names(path: Path, names: list[str], warned: set[str] | None) -> list[str]:
    """Column names without surrounding spaces; warns naming each stripped one (once per
    name with a shared `warned` set); DataError when two become equal."""
    first: dict[str, str] = {}
    for name in names:
        if first.setdefault(name.strip(), name) != name:
            raise DataError(f"{path}: columns {first[name.strip()]!r} and {name!r} are both "
                            f"{name.strip()!r} once surrounding spaces are stripped")
    new = [n for n in names if n != n.strip() and (warned is None or n not in warned)]
    if new:
        warnings.warn(f"{path}: column names stripped of surrounding spaces: "
                      + ", ".join(f"{n!r} -> {n.strip()!r}" for n in new), stacklevel=3)
        if warned is not None:
            warned.update(new)
    return [n.strip() for n in names]


def data_files(folder: Path, exclude: Path | None = None) -> list[Path]:
    """Every CSV/Parquet file under `folder` (but `exclude`), sorted by path. Links to
    folders and files are followed; a folder reached twice by its real path (a link cycle,
    a second link) is walked once, the first time in sorted order."""
    seen, found = set(), []
    for top, dirs, names in os.walk(folder, followlinks=True):
        dirs.sort()
        real = os.path.realpath(top)
        if real in seen:
            dirs.clear()
            continue
        seen.add(real)
        found += [Path(top, n) for n in names if Path(n).suffix.lower() in SUFFIXES]
    skip = None if exclude is None else exclude.resolve()
    return sorted(p for p in found if p.is_file() and p.resolve() != skip)


def _labels_table(path: Path, root: Path) -> dict[str, str]:
    """file (relative to root, POSIX) -> label, from a CSV with columns file,label."""
    if not path.is_file():
        raise MissingDataError(f"{path} not found: the labels file (columns file,label) named "
                               "by dataset.labels")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty labels file") from None
    if not {"file", "label"} <= set(table.columns):
        raise DataError(f"{path}: the labels file needs columns 'file' and 'label' "
                        f"(it has {list(table.columns)})")
    keys = [Path(f).as_posix() for f in table["file"]]
    dupes = sorted({k for k in keys if keys.count(k) > 1})
    if dupes:
        raise DataError(f"{path}: files listed more than once: {dupes[:5]}")
    empty = [k for k, v in zip(keys, table["label"], strict=True) if v == ""]
    if empty:
        raise DataError(f"{path}: no label for {empty[:5]}")
    absent = [k for k in keys if not (root / k).is_file()]
    if absent:
        raise DataError(f"{path}: listed files not found under {root}: {absent[:5]}")
    return dict(zip(keys, table["label"], strict=True))


def load_folder(root: str | Path | None, labels: str | None = "folders", time_column: str | None = "time",
                columns: list[str] | None = None, test_fraction: float = 0.3,
                split_seed: int = 0) -> Splits:
    """One series per CSV/Parquet file under `root` (searched recursively following links,
    sorted by path: see data_files).

    labels:      "folders" (the name of each file's class sub-folder; files directly in
                 root, or in root/train and root/test, are ignored with one warning), a CSV
                 file `file,label` under root (or an absolute path), or None for unlabelled.
    time_column: dropped when a file has it.
    columns:     channel columns to keep, in this order; default all columns of the first
                 file, which every other file must have too.
    A root with train/ and test/ sub-folders gives the split; otherwise a stratified split
    (test_fraction, split_seed).
    """
    if root is None:
        raise DataError("dataset=folder needs dataset.root=<folder of CSV or Parquet files>")
    root = resolve_root(root)
    if not root.is_dir():
        raise MissingDataError(f"{root} not found: dataset.root must be a folder of CSV or "
                               "Parquet files, one per series")
    table_path = None
    if labels not in (None, "folders"):
        table_path = Path(labels) if Path(labels).is_absolute() else root / labels
    table = _labels_table(table_path, root) if table_path is not None else None

    has_split = (root / "train").is_dir() and (root / "test").is_dir()
    groups = {"train": root / "train", "test": root / "test"} if has_split else {"all": root}
    series, raw, names, group_of, outside, warned = [], [], [], [], [], set()
    channels = None
    for group, folder in groups.items():
        files = data_files(folder, table_path)
        if labels == "folders":
            outside += [p.relative_to(root).as_posix() for p in files if p.parent == folder]
            files = [p for p in files if p.parent != folder]
        if not files:
            raise DataError(f"{folder}: no {'/'.join(SUFFIXES)} files" + (
                " in class sub-folders (labels: folders takes each label from a sub-folder "
                "name)" if labels == "folders" else ""))
        for path in files:
            rel = path.relative_to(root).as_posix()
            values, cols = read_table(path, time_column, columns, warned)
            if channels is None:
                channels, first = cols, rel
            elif cols != channels:
                raise DataError(f"{path}: columns {cols} differ from those of {first}: {channels}")
            if labels == "folders":
                raw.append(path.parent.relative_to(folder).parts[0])
            elif table is not None:
                if rel not in table:
                    raise DataError(f"{path}: no label for {rel!r} in {table_path}")
                raw.append(table[rel])
            series.append(values)
            names.append(rel)
            group_of.append(group)
    if outside:
        warnings.warn(f"{root}: ignored {len(outside)} file(s) outside the class sub-folders, "
                      f"first {outside[0]!r} (labels: folders reads only files in a class "
                      "sub-folder)", stacklevel=2)
    return _split(series, raw if labels is not None else None, names, np.array(group_of),
                  str(root), test_fraction, split_seed)


def _split(series: list[np.ndarray], raw: list[str] | np.ndarray | None, names: list[str],
           group_of: np.ndarray, source: str, test_fraction: float, split_seed: int) -> Splits:
    """Train/test sets from given groups ("train"/"test") or a stratified split of "all"."""
    codes, classes = encode_labels(raw, source, names=names) if raw is not None else (None, [])
    full = SeriesSet(series, codes, classes, source=source, names=names)
    if (group_of == "all").all():
        train_idx, test_idx = stratified_split(codes, test_fraction, split_seed, n=len(series))
        how = f"stratified split, test_fraction {test_fraction}, seed {split_seed}"
    else:
        train_idx, test_idx = np.flatnonzero(group_of == "train"), np.flatnonzero(group_of == "test")
        how = "given split"
    return Splits(train=subset(full, train_idx, f"{source} train ({how})"),
                  test=subset(full, test_idx, f"{source} test ({how})"))


def load_npz(path: str | Path | None, test_path: str | Path | None = None, labels: str | None = "labels",
             data_key: str = "data", test_fraction: float = 0.3, split_seed: int = 0) -> Splits:
    """Series from `data_key` (N, T, C) of an .npz file; NaN end padding marks varying length.

    labels:    the labels array (N,) (strings or numbers), or None for unlabelled data.
    test_path: an .npz file in the same format for the test set; default a stratified split
               (test_fraction, split_seed).
    """
    if path is None:
        raise DataError("dataset=npz needs dataset.path=<file.npz holding data (N, T, C)>")
    hint = "set dataset.path (and dataset.test_path) to .npz files holding (N, T, C) arrays"
    paths = [resolve_root(path)] + ([resolve_root(test_path)] if test_path is not None else [])
    series, raw, names, group_of = [], [], [], []
    for path, group in zip(paths, ["train", "test"] if test_path is not None else ["all"],
                           strict=True):
        try:
            s, lab = read_npz(path, hint, data_key=data_key, labels_key=labels)
        except DataError as e:
            if labels is not None and f"no array {labels!r}" in str(e):
                raise DataError(f"{e}; for unlabelled data set dataset.labels=null") from None
            raise
        series += s
        names += [f"{path.name}[{i}]" for i in range(len(s))]
        group_of += [group] * len(s)
        if lab is not None:
            raw.append(lab)
    source = " + ".join(str(p) for p in paths)
    return _split(series, np.concatenate(raw) if labels is not None else None, names,
                  np.array(group_of), source, test_fraction, split_seed)
