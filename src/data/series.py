"""In-memory labelled sets of multivariate, varying-length series, validated on construction."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np


class DataError(ValueError):
    """Bad input data. The message names the file, the series and the value at fault."""


class ConfigError(DataError):
    """A config value that cannot give a run; the message names the key and the value
    (src.run.config_checks re-exports it; defined here, beside DataError, so that any layer can raise
    it without importing the config checks)."""


@dataclass
class SeriesSet:
    """N multivariate series of possibly different lengths, with optional labels.

    series:      list of N arrays, each (T_i, C), C the same for all, T_i >= 1. float32
                 input stays float32; every other numeric dtype (float64, float16, integers)
                 is stored as float64, so that statistics and standardisation
                 (src.data.standardise, which returns float32) see full precision.
    labels:      (N,) int64 class indices into `class_names`, or None when unlabelled.
    class_names: names of the classes, index = label value.
    source:      where the data came from (file or dataset name), used in error messages.
    names:       optional per-series identifiers (file path, run id) for error messages.
    channels:    optional (C,) channel names (the CSV/Parquet columns), None when the data
                 has none (.npz arrays): recorded in the checkpoint, so that src.encode
                 selects a new file's columns by name.
    groups:      optional (N,) int64 group of each series (the recording a window was cut
                 from, src.data.recordings): a validation split carved from this set keeps
                 each group on one side (src.data.val_split). None: every series alone.

    Complex series and series of 0 channels are refused (never cast to real, never
    "length 0").
    """

    series: list[np.ndarray]
    labels: np.ndarray | None
    class_names: list[str]
    source: str
    names: list[str] | None = None
    channels: list[str] | None = None
    groups: np.ndarray | None = None

    def __post_init__(self) -> None:
        if len(self.series) == 0:
            raise DataError(f"{self.source}: no series")
        if self.names is not None and len(self.names) != len(self.series):
            raise DataError(f"{self.source}: {len(self.names)} names for {len(self.series)} series")
        channels = None
        checked = []
        for i, s in enumerate(self.series):
            where = f"{self.source}: series {self.name(i)}"
            s = np.asarray(s)
            if s.ndim != 2:
                raise DataError(f"{where} has shape {s.shape}; expected (T, C)")
            if not np.issubdtype(s.dtype, np.number):
                raise DataError(f"{where} is not numeric (dtype {s.dtype})")
            if np.iscomplexobj(s):
                raise DataError(f"{where} is complex (dtype {s.dtype}); expected real numbers")
            if s.shape[1] < 1:
                raise DataError(f"{where} has 0 channels (shape {s.shape}); expected (T, C) "
                                "with C >= 1")
            if s.shape[0] < 1:
                raise DataError(f"{where} is empty (length 0)")
            if channels is None:
                channels = s.shape[1]
            elif s.shape[1] != channels:
                raise DataError(
                    f"{where} has {s.shape[1]} channels; the first series has {channels}"
                )
            bad = ~np.isfinite(s)
            if bad.any():
                t, c = np.argwhere(bad)[0]
                raise DataError(
                    f"{where} holds a non-finite value {s[t, c]} at step {t}, channel {c} "
                    "(trailing NaN padding is removed by the loaders; NaN inside a series is refused)"
                )
            checked.append(np.ascontiguousarray(
                s, dtype=np.float32 if s.dtype == np.float32 else np.float64))
        self.series = checked
        if self.channels is not None:
            self.channels = [str(c) for c in self.channels]
            if len(self.channels) != channels:
                raise DataError(f"{self.source}: {len(self.channels)} channel names "
                                f"{self.channels} for {channels} channels")
        if self.labels is not None:
            labels = np.asarray(self.labels)
            if labels.shape != (len(self.series),):
                raise DataError(
                    f"{self.source}: {labels.size} labels (shape {labels.shape}) "
                    f"for {len(self.series)} series"
                )
            if labels.size and (labels.min() < 0 or labels.max() >= len(self.class_names)):
                raise DataError(
                    f"{self.source}: label values {labels.min()}..{labels.max()} outside "
                    f"0..{len(self.class_names) - 1} ({len(self.class_names)} class names)"
                )
            self.labels = labels.astype(np.int64)
        if self.groups is not None:
            groups = np.asarray(self.groups)
            if groups.shape != (len(self.series),):
                raise DataError(f"{self.source}: {groups.size} groups for {len(self.series)} "
                                "series")
            self.groups = groups.astype(np.int64)

    def name(self, i: int) -> str:
        """Identifier of series i for messages: its name if known, else its index."""
        return self.names[i] if self.names is not None else str(i)

    def __len__(self) -> int:
        return len(self.series)

    @property
    def n_channels(self) -> int:
        return self.series[0].shape[1]

    @property
    def lengths(self) -> np.ndarray:
        """(N,) int64 series lengths."""
        return np.array([s.shape[0] for s in self.series], dtype=np.int64)

    @property
    def n_classes(self) -> int:
        return len(self.class_names)


@dataclass
class Splits:
    """A dataset's train and evaluation sets, as published, plus what a loader skipped.

    skipped: identifiers of inputs skipped by design (e.g. a run with a missing file);
             every loader also warns about each one. Counted in metrics.json.
    """

    train: SeriesSet
    test: SeriesSet
    skipped: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.train.n_channels != self.test.n_channels:
            raise DataError(
                f"{self.test.source}: test series have {self.test.n_channels} channels, "
                f"train series ({self.train.source}) have {self.train.n_channels}"
            )


def missing_labels(raw: np.ndarray) -> np.ndarray:
    """(N,) bool, True where a label of `raw` (N,) is missing: NaN, None, pandas NA/NaT,
    masked, or the text "nan" or "" (what a NaN or an empty cell becomes as a string)."""
    data = np.ma.getdata(raw)
    missing = np.ma.getmaskarray(raw) | np.isin(
        np.char.lower(np.char.strip(data.astype(str))), ["nan", ""])
    if data.dtype == object:
        import pandas as pd

        missing |= pd.isna(data)
    return missing


def label_strings(raw: np.ndarray | list, source: str, names: list[str] | None = None
                  ) -> np.ndarray:
    """(N,) labels as strings; integral floats (2.0) become "2"; text is stripped of
    surrounding spaces, as column names are (" a" is the class "a"), with one warning naming
    each changed label and the labels it now equals (see strip_labels).

    A missing label (see missing_labels) raises DataError naming the first series without
    one (by `names`, else its index) and how many lack one: it is never made a class.
    """
    raw = raw if np.ma.isMaskedArray(raw) else np.asarray(raw)
    missing = missing_labels(raw)
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        v = raw[i]
        shown = "masked" if v is np.ma.masked else repr(str(v)) if isinstance(v, str) else str(v)
        raise DataError(f"{source}: series {names[i] if names is not None else i} has no label "
                        f"({shown}); {int(missing.sum())} of {raw.size} series lack a label: "
                        "label every series, or set dataset.labels=null for unlabelled data")
    raw = np.ma.getdata(raw)
    if np.issubdtype(raw.dtype, np.floating) and np.all(np.isfinite(raw)) \
            and np.all(raw == np.round(raw)):
        raw = raw.astype(np.int64)
    if raw.dtype.kind in "biuf":  # numbers have no surrounding spaces
        return raw.astype(str)
    return strip_labels(raw.astype(str), source)


def strip_labels(labels: np.ndarray, source: str) -> np.ndarray:
    """(N,) string labels without surrounding spaces. One warning names each changed label
    (" a" -> "a") and each class that spellings now share (" a" and "a" are one class "a")."""
    stripped = np.char.strip(labels)
    if (labels != stripped).any():
        spellings: dict[str, list[str]] = {}
        for a in np.unique(labels).tolist():  # the distinct spellings, sorted
            spellings.setdefault(a.strip(), []).append(a)
        changed = [a for v in spellings.values() for a in v if a != a.strip()]
        merged = [f"{b!r} ({' and '.join(map(repr, v))})"
                  for b, v in sorted(spellings.items()) if len(v) > 1]
        warnings.warn(f"{source}: labels stripped of surrounding spaces (as column names are): "
                      + ", ".join(f"{a!r} -> {a.strip()!r}" for a in sorted(changed))
                      + (f"; now one class each: {', '.join(merged)}" if merged else ""),
                      stacklevel=4)
    return stripped


def encode_labels(raw: np.ndarray | list, source: str, classes: list[str] | None = None,
                  names: list[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """Map raw labels (N,) (strings or numbers) to int64 indices.

    classes: the class order to use (e.g. fixed by the train split); by default the sorted
    unique values of `raw`. A value not in `classes` raises DataError naming it; a missing
    label raises DataError naming the first series (by `names`) without one.
    """
    raw = label_strings(raw, source, names)
    if classes is None:
        uniq = np.unique(raw)
        try:  # numeric class names sort numerically ("2" before "10")
            uniq = uniq[np.argsort(uniq.astype(float), kind="stable")]
        except ValueError:
            pass
        classes = [str(c) for c in uniq]
    index = {c: i for i, c in enumerate(classes)}
    unknown = sorted(set(raw) - set(index))
    if unknown:
        raise DataError(f"{source}: labels {unknown[:5]} are not among the classes {classes}")
    return np.array([index[v] for v in raw], dtype=np.int64), list(classes)


def strip_trailing_nan(x: np.ndarray) -> np.ndarray:
    """Remove trailing all-NaN steps (end padding) of a (T, C) array; NaN inside is kept.
    An array of 0 channels is returned as it is (SeriesSet refuses it, naming the channels)."""
    if x.shape[1] == 0:
        return x
    valid = ~np.isnan(x).all(axis=1)
    if not valid.any():
        return x[:0]
    return x[: int(np.nonzero(valid)[0][-1]) + 1]


class MissingDataError(DataError, FileNotFoundError):
    """A dataset file is absent. The one-line message names the file and how to get it."""


def class_index(class_names: list[str], name: str | int, source: str) -> int:
    """Index of the class called `name` (compared as a string, so YAML `2` matches "2").

    Raises DataError naming `source` and listing the classes when there is no such class.
    """
    names = [str(c) for c in class_names]
    name = str(name).strip()  # class names are stripped (label_strings)
    if name not in names:
        raise DataError(f"{source}: no class named {name!r}; the classes are {names}")
    return names.index(name)


def resolve_class(set: SeriesSet, name: str | int) -> int:
    """Index of the class called `name` in a set (class_index with the set as source)."""
    return class_index(set.class_names, name, set.source)


def check_min_length(set: SeriesSet, min_len: int) -> None:
    """Raise DataError naming the first series shorter than `min_len` steps, and its length."""
    lengths = set.lengths
    short = np.flatnonzero(lengths < min_len)
    if short.size:
        i = int(short[0])
        raise DataError(
            f"{set.source}: series {set.name(i)} has length {lengths[i]}, shorter than the "
            f"minimum {min_len} ({short.size} series of {len(set)} are too short)"
        )


def stratified_split(labels: np.ndarray | None, test_fraction: float, seed: int, n: int | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic train/test indices: per class, round(test_fraction * n_class) to test.

    Each class keeps at least one train member. labels None: one random split of `n` items.
    Returns sorted (train_idx, test_idx) int64 arrays.
    """
    if not 0.0 < test_fraction < 1.0:
        raise DataError(f"test_fraction must lie strictly between 0 and 1, got {test_fraction}")
    rng = np.random.default_rng(seed)
    if labels is None:
        labels = np.zeros(n, dtype=np.int64)
    labels = np.asarray(labels)
    test = []
    for c in np.unique(labels):
        members = rng.permutation(np.flatnonzero(labels == c))
        k = min(int(round(test_fraction * members.size)), members.size - 1)
        test.extend(members[:k].tolist())
    test_idx = np.sort(np.array(test, dtype=np.int64))
    train_idx = np.setdiff1d(np.arange(labels.size), test_idx).astype(np.int64)
    return train_idx, test_idx


def subset(set: SeriesSet, idx: np.ndarray, source: str | None = None) -> SeriesSet:
    """The series `idx` of a set, same classes (so label indices stay comparable)."""
    return SeriesSet(
        [set.series[i] for i in idx],
        None if set.labels is None else set.labels[idx],
        list(set.class_names),
        source=source or set.source,
        names=None if set.names is None else [set.names[i] for i in idx],
        channels=set.channels,
        groups=None if set.groups is None else set.groups[idx],
    )
