"""The user's own data, without code: a folder of CSV/Parquet files, or (N, T, C) .npz arrays.

Folder: one file per series (rows = time steps, columns = channels, an optional time column
that is dropped). Labels come from the sub-folder names (`labels: folders`; files beside
the class folders, such as metadata CSVs, are ignored with one warning), from a CSV
file with columns `file,label` (paths relative to the root), or are absent (`labels: null`).
If the root holds `train/` and `test/` sub-folders, that split is used; otherwise a
stratified split with a fixed seed. Links to folders and files are followed (each real
folder walked once); column names (and labels) are matched without surrounding spaces; the
header is read as written, and a name it repeats, or two names equal once stripped, are
refused only among the columns used. The sets carry the channel names (SeriesSet.channels),
which the checkpoint records for src.encode.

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


class Table:
    """One CSV/Parquet series file opened: its header as written (`names`, read by this
    class, never pandas' invented `a.1` for a repeated `a`) and its columns on demand.

    CSV: the file is parsed once on opening (a header cell left empty keeps pandas' name
    `Unnamed: <i>`); header=False reads a CSV without a header row, its columns named
    "0", "1", ... by position. Parquet: the schema is read on opening, the selected columns
    by `values`. A corrupt or empty file raises DataError naming it.
    """

    def __init__(self, path: Path, header: bool = True):
        self.path = path
        self.csv = path.suffix.lower() == ".csv"
        if not header and not self.csv:
            raise DataError(f"{path}: header=false is for CSV files without a header row; a "
                            f"{path.suffix} file names its columns")
        try:
            if not header:  # every column a channel, named by its position
                self._frame = pd.read_csv(path, header=None)
                self.names = [str(i) for i in range(self._frame.shape[1])]
            elif self.csv:
                self._frame = pd.read_csv(path)
                header = pd.read_csv(path, header=None, nrows=1, dtype=str,
                                     keep_default_na=False).iloc[0].tolist()
                parsed = [str(c) for c in self._frame.columns]
                self.names = ([h if h.strip() else p for h, p in zip(header, parsed, strict=True)]
                              if len(header) == len(parsed) else parsed)
            else:
                import pyarrow.parquet as pq

                schema = pq.read_schema(path)
                index = {c for c in (schema.pandas_metadata or {}).get("index_columns", [])
                         if isinstance(c, str)}
                self.names = [n for n in schema.names if n not in index]
        except pd.errors.EmptyDataError:
            raise DataError(f"{path}: empty file") from None
        except Exception as e:  # parquet/CSV readers raise many types for a corrupt file
            raise DataError(f"{path}: not a readable {path.suffix} file "
                            f"({type(e).__name__}: {e})") from None

    def channel_names(self, time_column: str | None) -> list[str]:
        """The header's names without surrounding spaces, the time column left out."""
        time = None if time_column is None else str(time_column).strip()
        return [n.strip() for n in self.names if n.strip() != time]

    def values(self, time_column: str | None, columns: list[str] | None,
               warned: set[str] | None = None) -> tuple[np.ndarray, list[str]]:
        """(T, C) float64 values of the selected channels and their names (see read_table)."""
        idx, cols = self._select(time_column, columns, warned)
        if not idx:
            raise DataError(f"{self.path}: no channel column")
        frame = self._read(idx)
        if frame.shape[0] == 0:
            raise DataError(f"{self.path}: no rows (empty series)")
        x = np.column_stack([_numbers(self.path, c, frame.iloc[:, j], self.csv)
                             for j, c in enumerate(cols)])
        return strip_trailing_nan(x), cols

    def _read(self, idx: list[int]) -> pd.DataFrame:
        """The columns `idx` (positions in `names`), in that order."""
        if self.csv:
            return self._frame.iloc[:, idx]
        try:
            return pd.read_parquet(self.path, columns=[self.names[i] for i in idx])
        except Exception as e:
            raise DataError(f"{self.path}: not a readable {self.path.suffix} file "
                            f"({type(e).__name__}: {e})") from None

    def _select(self, time_column: str | None, columns: list[str] | None,
                warned: set[str] | None) -> tuple[list[int], list[str]]:
        """Positions and stripped names of the channels used: `columns` in their order, or
        every column but the time column. Only the columns used must be unambiguous."""
        time = None if time_column is None else str(time_column).strip()
        stripped = [n.strip() for n in self.names]
        where: dict[str, list[int]] = {}
        for i, n in enumerate(stripped):
            if n != time:
                where.setdefault(n, []).append(i)
        if columns is None:
            wanted = list(where)
        else:
            wanted = [str(c).strip() for c in columns]
            missing = [c for c in wanted if c not in where]
            if missing:
                raise DataError(f"{self.path}: no column {missing} (the columns are "
                                f"{self.channel_names(time)})")
            twice = sorted({c for c in wanted if wanted.count(c) > 1})
            if twice:
                raise DataError(f"{self.path}: columns {wanted} name {twice} more than once")
        for c in wanted:
            if len(where[c]) > 1:
                raise DataError(_clash(self.path, [self.names[i] for i in where[c]], c))
        idx = [where[c][0] for c in wanted]
        _warn_stripped(self.path, [self.names[i] for i in idx], warned)
        return idx, wanted


def read_table(path: Path, time_column: str | None, columns: list[str] | None,
               warned: set[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """(T, C) float64 values of one CSV/Parquet series and its channel names.

    The time column is dropped when present; `columns` selects channels (default: all).
    Trailing all-NaN rows are removed; any other NaN is refused later by SeriesSet.
    Names are matched without surrounding spaces (' Force Sensor 1' is 'Force Sensor 1'),
    with a warning naming each stripped column used not yet in `warned` (a set shared by
    the files of one load, so that each is named once). Two used columns of one name (a
    repeated header name, or equal once stripped) raise DataError; a clash among columns
    that `columns` leaves out does not matter. A value that is not a number (text, a
    True/False column) raises DataError naming the file, column, data row and value.
    """
    return Table(path).values(time_column, columns, warned)


def _clash(path: Path, names: list[str], name: str) -> str:
    """The message for the header cells `names` that are all `name` once stripped."""
    if len(set(names)) == 1:
        return f"{path}: column {name!r} appears {len(names)} times in the header"
    a, b = names[0], next(n for n in names if n != names[0])
    return (f"{path}: columns {a!r} and {b!r} are both {name!r} once surrounding spaces are "
            "stripped")


def _warn_stripped(path: Path, names: list[str], warned: set[str] | None) -> None:
    """One warning naming each name of `names` with surrounding spaces not yet in `warned`."""
    new = [n for n in names if n != n.strip() and (warned is None or n not in warned)]
    if new:
        warnings.warn(f"{path}: column names stripped of surrounding spaces: "
                      + ", ".join(f"{n!r} -> {n.strip()!r}" for n in new), stacklevel=4)
        if warned is not None:
            warned.update(new)


def _numbers(path: Path, name: str, col: pd.Series, csv: bool) -> np.ndarray:
    """(T,) float64 values of one column; DataError naming the file, column, data row and
    value of the first cell that is not a number: text (CSV text that parses as a number is
    one), or a True/False value (pandas reads a CSV column of True/False text as booleans:
    they are not measurements, and are refused rather than read as 1.0 and 0.0)."""
    if pd.api.types.is_numeric_dtype(col.dtype) and not pd.api.types.is_bool_dtype(col.dtype):
        return col.to_numpy(dtype=np.float64, na_value=np.nan)
    out = np.empty(len(col), dtype=np.float64)
    for row, v in enumerate(col.tolist()):
        x = _number(v, csv)
        if x is None:
            truth = isinstance(v, (bool, np.bool_)) or str(v).strip().lower() in ("true",
                                                                                    "false")
            why = ("; True/False values are not read as 1/0: write them as numbers or leave "
                   "the column out" if truth else
                   "; a text column: store the numbers as numbers" if isinstance(v, str)
                   and not csv else "")
            raise DataError(f"{path}: non-numeric value {str(v)!r} in column {name!r}, "
                            f"data row {row}{why}")
        out[row] = x
    return out


def _number(v: object, text: bool) -> float | None:
    """float(v) for a number, NaN for a missing cell, None for anything else (booleans,
    text unless `text` and it parses as a number)."""
    if isinstance(v, (bool, np.bool_)):
        return None
    if isinstance(v, (int, float, np.integer, np.floating)):
        return float(v)
    if v is None or v is pd.NA or v is pd.NaT:
        return np.nan
    if text and isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    return None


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


def _groups(root: Path) -> dict[str, Path]:
    """{"train": root/train, "test": root/test} when both are folders, else {"all": root}."""
    if (root / "train").is_dir() and (root / "test").is_dir():
        return {"train": root / "train", "test": root / "test"}
    return {"all": root}


def _series_files(folder: Path, labels: str | None, table_path: Path | None
                  ) -> tuple[list[Path], list[Path]]:
    """(series files, files beside the class folders) of one group folder: with labels
    "folders" only files in a class sub-folder are series."""
    files = data_files(folder, table_path)
    if labels != "folders":
        return files, []
    return [p for p in files if p.parent != folder], [p for p in files if p.parent == folder]


def _table_path(root: Path, labels: str | None) -> Path | None:
    """The labels CSV named by `labels` (relative to root, or absolute), None for folders/None."""
    if labels in (None, "folders"):
        return None
    return Path(labels) if Path(labels).is_absolute() else root / labels


def folder_channels(root: str | Path | None, labels: str | None = "folders",
                    time_column: str | None = "time", columns: list[str] | None = None
                    ) -> list[str] | None:
    """The channel names load_folder gives for these arguments: `columns` (stripped) when
    given, else the header of the first file it reads (no data read); None when the root
    holds no such file. For runs whose checkpoint records no names (src.encode)."""
    if columns is not None:
        return [str(c).strip() for c in columns]
    if root is None or not resolve_root(root).is_dir():
        return None
    root = resolve_root(root)
    files, _ = _series_files(next(iter(_groups(root).values())), labels,
                             _table_path(root, labels))
    return Table(files[0]).channel_names(time_column) if files else None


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
                 file, which every other file must have too. The names are the sets'
                 `channels`.
    A root with train/ and test/ sub-folders gives the split; otherwise a stratified split
    (test_fraction, split_seed).
    """
    if root is None:
        raise DataError("dataset=folder needs dataset.root=<folder of CSV or Parquet files>")
    root = resolve_root(root)
    if not root.is_dir():
        raise MissingDataError(f"{root} not found: dataset.root must be a folder of CSV or "
                               "Parquet files, one per series")
    table_path = _table_path(root, labels)
    table = _labels_table(table_path, root) if table_path is not None else None

    series, raw, names, group_of, outside, warned = [], [], [], [], [], set()
    channels = None
    for group, folder in _groups(root).items():
        files, beside = _series_files(folder, labels, table_path)
        outside += [p.relative_to(root).as_posix() for p in beside]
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
                  str(root), test_fraction, split_seed, channels)


def _split(series: list[np.ndarray], raw: list[str] | np.ndarray | None, names: list[str],
           group_of: np.ndarray, source: str, test_fraction: float, split_seed: int,
           channels: list[str] | None = None) -> Splits:
    """Train/test sets from given groups ("train"/"test") or a stratified split of "all";
    `channels`: the channel names (CSV/Parquet columns), None for arrays."""
    codes, classes = encode_labels(raw, source, names=names) if raw is not None else (None, [])
    full = SeriesSet(series, codes, classes, source=source, names=names, channels=channels)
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
