"""A packed ragged store read lazily: every step of every series of a split in one
memory-mapped array, for data larger than memory (`dataset=packed dataset.path=<dir>`).

Layout of a store (written by src.data.pack, atomically):

    <dir>/manifest.json        format, version, channels, dtype, per split: n_series,
                               n_steps, source, class_names, labelled, named, the train
                               statistics; the checksums of all of it (src.data.checksums)
    <dir>/<split>/values.npy   (sum_i T_i, C) float32 (or float64): all steps, series after series
    <dir>/<split>/offsets.npy  (N + 1,) int64: series i is values[offsets[i]:offsets[i + 1]]
    <dir>/<split>/labels.npy   (N,) int64 class codes into class_names (absent: unlabelled)
    <dir>/<split>/groups.npy   (N,) int64 group (recording) of each series (absent: none)
    <dir>/<split>/names.npy    (N,) bytes (UTF-8) series names (absent: named by index)

Each .npy file opens with np.load(mmap_mode="r"). PackedSeries reads the values with
os.pread (RowFile) rather than through a memory map: nothing is read until a series is
asked for, and a process's resident memory holds only the copies it makes (a batch, an
encoding chunk), never the file pages it touched (a map's pages, readahead included, count
in its RSS until the kernel drops them: ~7 MB per batch of 16 series measured here).
PackedSeries is the SeriesSet of one split: len, lengths, labels, class_names,
name(i), and `series[i]`, a (T_i, C) array read on demand (standardised on read once the
DataModule knows the train statistics). The DataModule computes those statistics in one
streaming float64 pass over the train split (PackedSeries.channel_stats), or takes them from
the manifest where src.data.pack stored them.

The dataset settings the data cannot tell (batch sizes, standardisation rules, evaluation
options: STORE_SETTINGS) are the source dataset config's, recorded in the manifest: the
`store` resolver of conf/dataset/packed.yaml reads them (source_setting), a command-line
override replaces them, and settle_store_settings writes them into a run's config.

Opening a store (load_packed) checks it before anything reads a series: the offsets, the
label codes (within the class names; labels.npy present exactly when the manifest says
labelled), the stored statistics (one value per channel, finite, std > 0 or a channel that
is constant), then the checksums src.data.pack recorded (`verify`: full, fast or off; see
src.data.checksums). Each failure is one DataError naming the store, the file and what does
not match, ending with how to repack. A version 1 store (written before the checksums) is
opened with a warning saying it is not verified.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from src.data import checksums
from src.data.checksums import VERIFY_DEFAULT, VERIFY_MODES
from src.data.series import DataError, MissingDataError, Splits
from src.data.standardise import check_float32, checked_stats, standardise_array, valid_length
from src.io.commands import python

FORMAT = "tsrep-packed"
VERSION = 2  # 2: with checksums (src.data.checksums); 1: without, read with a warning
READABLE = (1, 2)
MANIFEST = "manifest.json"
SPLITS = ("train", "test")
CHUNK_STEPS = 1 << 20  # rows per chunk of the streaming statistics (24 MiB of float32 x 6)


def stats_key(zero_padding: bool) -> str:
    """The manifest key of the train statistics computed with this zero_padding rule."""
    return "zero_padding" if zero_padding else "all_steps"


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of the store at `path`; MissingDataError / DataError naming the file
    when it is absent, unreadable, or of another format or version."""
    path = Path(path).expanduser()
    file = path / MANIFEST
    if not file.is_file():
        raise MissingDataError(f"{file} not found: dataset.path must be a folder written by "
                               f"`{python()} -m src.data.pack <dataset overrides> output=<dir>`")
    try:
        manifest = json.loads(file.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{file}: not a readable manifest ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or \
            manifest.get("version") not in READABLE:
        raise DataError(f"{file}: format {_get(manifest, 'format')!r} version "
                        f"{_get(manifest, 'version')!r}; this code reads {FORMAT!r} versions "
                        f"{', '.join(map(str, READABLE))}: {repack_hint(path)}")
    problem = _schema_problem(manifest)
    if problem is not None:
        raise DataError(f"{file}: {problem}; {repack_hint(path)}")
    return manifest


# The manifest keys the reader relies on, with their types (per split: SPLIT_KEYS).
MANIFEST_KEYS = {"channels": int, "dtype": str, "splits": dict}
SPLIT_KEYS = {"n_series": int, "n_steps": int, "source": str, "class_names": list}


def _schema_problem(manifest: dict[str, Any]) -> str | None:
    """What of the manifest's keys the reader needs is missing or of the wrong type."""
    for key, kind in MANIFEST_KEYS.items():
        if not isinstance(manifest.get(key), kind) or isinstance(manifest.get(key), bool):
            return f"{key!r} is {manifest.get(key)!r}; expected a {kind.__name__}"
    for split, info in manifest["splits"].items():
        if not isinstance(info, dict):
            return f"split {split!r} is {info!r}; expected an object"
        for key, kind in SPLIT_KEYS.items():
            if not isinstance(info.get(key), kind) or isinstance(info.get(key), bool):
                return (f"split {split!r}: {key!r} is {info.get(key)!r}; expected a "
                        f"{kind.__name__}")
        if not all(isinstance(c, str) for c in info["class_names"]):
            return f"split {split!r}: class_names {info['class_names']!r} are not all text"
        if not isinstance(info.get("stats", {}), dict):
            return f"split {split!r}: 'stats' is {info['stats']!r}; expected an object"
    return None


def _get(manifest: Any, key: str) -> Any:
    return manifest.get(key) if isinstance(manifest, dict) else None


def repack_hint(path: str | Path) -> str:
    """The end of every message about a damaged store: how to write it again."""
    return (f"pack the data again ({python()} -m src.data.pack <its dataset overrides> "
            f"output={Path(path).expanduser().absolute()} overwrite=true)")


# --- the source dataset's settings (conf/dataset/packed.yaml) --------------------------------

# The settings of a dataset config that the store's data cannot tell and packed.yaml cannot
# know. packed.yaml takes each from the source dataset config that src.data.pack recorded in
# the manifest, `${store:<dataset.path>,<key>,<default>}` (source_setting), unless the command
# line sets it; settle_store_settings writes the values into the run's config before it is saved.
STORE_SETTINGS = ("batch_size", "eval_batch_size", "standardise", "zero_padding",
                  "eval.nominal_class", "eval.classify", "eval.cv10")
RESOLVER = "store"
_ABSENT = object()
_SOURCES: dict[tuple[str, int, int], dict[str, Any]] = {}


def source_config(path: str | Path | None) -> dict[str, Any]:
    """The source dataset config recorded in the manifest of the store at `path` ({} when
    path is None, or no readable manifest is there: load_packed then says what is wrong).
    Cached per process by the manifest's path, size and modification time."""
    if path is None:
        return {}
    file = Path(str(path)).expanduser().absolute() / MANIFEST
    try:
        st = file.stat()
    except OSError:
        return {}
    key = (str(file), st.st_size, st.st_mtime_ns)
    if key not in _SOURCES:
        try:
            source = read_manifest(file.parent).get("dataset")
        except DataError:
            source = None
        _SOURCES[key] = source if isinstance(source, dict) else {}
    return _SOURCES[key]


def _select(config: dict[str, Any], key: str) -> Any:
    """config's value at a dotted key, or _ABSENT."""
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _ABSENT
        node = node[part]
    return node


def source_setting(path: str | Path | None, key: str, default: Any) -> Any:
    """The `store` resolver of conf/dataset/packed.yaml: the value of `key` (a dotted key of a
    dataset config, one of STORE_SETTINGS) in the source dataset config of the store at
    `path`, else `default` (no store there yet, or a source config without the key)."""
    value = _select(source_config(path), key)
    return default if value is _ABSENT else value


if not OmegaConf.has_resolver(RESOLVER):
    OmegaConf.register_new_resolver(RESOLVER, source_setting)


def _from_store(raw: Any) -> bool:
    """Whether a config value (unresolved) is a `${store:...}` interpolation."""
    return isinstance(raw, str) and raw.replace(" ", "").startswith("${" + RESOLVER + ":")


def _shown(value: Any) -> str:
    return "null" if value is None else str(value).lower() if isinstance(value, bool) \
        else str(value)


def store_settings_text(source: dict[str, Any], keys: Sequence[str] = STORE_SETTINGS) -> str:
    """"settings batch_size=8, eval.nominal_class=standing" of the `keys` that a source
    dataset config (source_config) sets; "" when it sets none."""
    given = [f"{key}={_shown(v)}" for key in keys if (v := _select(source, key)) is not _ABSENT]
    return f"settings {', '.join(given)}" if given else ""


def settle_store_settings(cfg: DictConfig) -> str | None:
    """For src.train before a run's config is checked and saved: replace, in place, each
    dataset setting that packed.yaml takes from the store (a `${store:...}` value that the
    command line did not override) by the value it resolves to, so that run_config.yaml holds
    the values the run trains with, whatever the store holds later. Returns the line to print,
    "dataset=packed: using the store's settings batch_size=8, ... (from <store>/manifest.json;
    ...)", naming every setting the store gave (None: another dataset, or none from it)."""
    dataset = cfg.get("dataset")
    if not isinstance(dataset, DictConfig):
        return None
    raw = OmegaConf.to_container(dataset, resolve=False)
    settled = {key: OmegaConf.select(dataset, key) for key in STORE_SETTINGS
               if _from_store(_select(raw, key))}
    for key, value in settled.items():
        OmegaConf.update(dataset, key, value, merge=False)
    text = store_settings_text(source_config(dataset.get("path")), list(settled))
    if not text:
        return None
    file = Path(str(dataset.path)).expanduser().absolute() / MANIFEST
    return (f"dataset=packed: using the store's {text} (from {file}; a dataset.<key>=... "
            "override replaces any of them)")


def verify_store(path: str | Path, manifest: dict[str, Any], mode: str = VERIFY_DEFAULT
                 ) -> None:
    """Check the store's files and manifest against the checksums src.data.pack recorded
    (mode full: every byte; fast: every file but values.npy, whose size and a 4 MiB sample
    are checked; off: nothing). DataError naming the store, the file or part, and what
    does not match; a version 1 store (no checksums) gets a warning instead."""
    path = Path(path).expanduser().absolute()
    if mode not in VERIFY_MODES:
        raise DataError(f"dataset.verify={mode!r}: choose {', '.join(VERIFY_MODES)}")
    if mode == "off":
        return
    if manifest.get("version") == 1:
        warnings.warn(f"packed store {path}: format version 1 has no checksums, so its files "
                      f"and statistics are not verified; {repack_hint(path)} to get them "
                      "(or dataset.verify=off to silence this)", stacklevel=2)
        return
    if not isinstance(manifest.get("checksums"), dict):
        raise DataError(f"packed store {path}: {MANIFEST} (version {VERSION}) has no "
                        f"checksums; {repack_hint(path)}")
    try:
        problem = checksums.mismatch(path, manifest, mode)
    except (KeyError, TypeError, AttributeError) as e:
        problem = f"the checksums in {MANIFEST} are malformed ({type(e).__name__}: {e})"
    if problem is not None:
        raise DataError(f"packed store {path}: {problem}; {repack_hint(path)}")


def stream_stats(values: np.ndarray, offsets: np.ndarray, zero_padding: bool = False,
                 chunk_steps: int = CHUNK_STEPS) -> tuple[np.ndarray, np.ndarray, int]:
    """float64 mean and std (C,) and the step count over the rows of `values` (S, C) in one
    streaming pass of chunks of whole series (about chunk_steps rows each, read as float64),
    combined with Chan et al.'s pairwise update; src.data.standardise.channel_stats' numbers
    to ~1e-13 relative (measured on 2e6 steps) without holding the data. offsets (N + 1,):
    the series bounds.

    zero_padding: each series' trailing all-zero steps are padding, left out (as
    channel_stats does). Raw numbers: the constant-channel rule is left to checked_stats.
    """
    n_series = len(offsets) - 1
    c = values.shape[1]
    count, mean, m2 = 0, np.zeros(c), np.zeros(c)
    lo = 0
    while lo < n_series:
        hi = int(np.searchsorted(offsets, offsets[lo] + chunk_steps, side="right")) - 1
        hi = min(max(hi, lo + 1), n_series)
        start = int(offsets[lo])
        x = np.asarray(values[start:int(offsets[hi])], dtype=np.float64)
        if zero_padding:
            x = x[_valid_rows(x, np.asarray(offsets[lo:hi + 1]) - start)]
        lo = hi
        n_b = x.shape[0]
        if n_b == 0:
            continue
        mean_b = x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        total = count + n_b
        delta = mean_b - mean
        mean = mean + delta * (n_b / total)
        m2 = m2 + m2_b + delta ** 2 * (count * n_b / total)
        count = total
    if count == 0:
        raise DataError("no valid steps in the train split (every series is all zeros, "
                        "zero_padding=true leaves nothing)")
    return mean, np.sqrt(m2 / count), count


def _valid_rows(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(S,) bool: the rows of x (S, C), series bounds (n + 1,) from 0, before each series'
    trailing all-zero rows (src.data.standardise.valid_length, for many series at once)."""
    rows = np.arange(x.shape[0])
    nonzero_pos = np.where((x != 0).any(axis=1), rows + 1, 0)  # 1 + row where nonzero
    starts = bounds[:-1]
    last = np.maximum.reduceat(nonzero_pos, starts)  # per series: 1 + its last nonzero row
    series_of_row = np.repeat(np.arange(len(starts)), np.diff(bounds))
    return rows < last[series_of_row]


class RowFile:
    """The rows of a 2-D .npy file, read with os.pread into fresh arrays: `rows[lo:hi]` is a
    (hi - lo, C) array; `shape`, `dtype`, `path`. Nothing is mapped, so the process holds
    only what it asked for; picklable (a DataLoader worker reopens the file)."""

    def __init__(self, path: Path):
        header = np.load(path, mmap_mode="r", allow_pickle=False)  # parses the header only
        if header.ndim != 2:
            raise DataError(f"{path}: shape {header.shape}; expected (steps, channels)")
        self.path, self.shape, self.dtype = path, header.shape, header.dtype
        self.offset = int(header.offset)
        del header
        self._fd: int | None = os.open(path, os.O_RDONLY)

    ndim = 2

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, rows: slice) -> np.ndarray:
        lo, hi, step = rows.indices(self.shape[0])
        if step != 1:
            raise ValueError("RowFile reads contiguous rows only")
        out = np.empty((max(hi - lo, 0), self.shape[1]), dtype=self.dtype)
        view, pos = memoryview(out).cast("B"), self.offset + lo * self.shape[1] * out.itemsize
        done = 0
        while done < len(view):
            got = os.preadv(self._fd, [view[done:]], pos + done)
            if got == 0:
                raise DataError(f"{self.path}: ends before row {hi} (truncated: pack again)")
            done += got
        return out

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "_fd"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._fd = os.open(self.path, os.O_RDONLY)

    def __del__(self) -> None:
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)
            self._fd = None


class _LazySeries(Sequence):
    """`PackedSeries.series`: item i is series i as a (T_i, C) array, read on demand."""

    def __init__(self, owner: PackedSeries):
        self.owner = owner

    def __len__(self) -> int:
        return len(self.owner)

    def __getitem__(self, i):  # an int: one array; a slice: a list of arrays
        if isinstance(i, slice):
            return [self.owner.read(j) for j in range(*i.indices(len(self)))]
        return self.owner.read(int(i))

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self.owner.read(i) for i in range(len(self)))

    def __add__(self, other: Sequence) -> list[np.ndarray]:
        """Both sets' series in memory (`train.series + test.series`, as DTW's CV does)."""
        return list(self) + list(other)


class _LazyNames(Sequence):
    """`PackedSeries.names`: item i is the name of series i (str)."""

    def __init__(self, owner: PackedSeries):
        self.owner = owner

    def __len__(self) -> int:
        return len(self.owner)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self.owner.name(j) for j in range(*i.indices(len(self)))]
        return self.owner.name(int(i))


class PackedSeries:
    """One split of a packed store, as a SeriesSet read lazily (the interface the
    DataModule, the view samplers, src.models.represent and the evaluation use).

    series[i]:   series i, (T_i, C): the stored values (mode "raw"), cast to float32
                 ("float32"), or standardised in float64 with the train mean/std (C,) and
                 cast to float32 ("standardised", src.data.standardise's arithmetic, so the
                 same numbers as the in-memory path). Every read is checked: a non-finite
                 or (cast to float32) out-of-range value raises DataError naming the store,
                 the series, the step and the channel.
    labels:      (N,) int64 codes into class_names (memory-mapped), or None.
    lengths:     (N,) int64; names: lazy names (None when the store has none).
    index:       the store rows this view shows (take()); None: all of the split.
    """

    def __init__(self, path: str | Path, split: str, manifest: dict[str, Any] | None = None,
                 index: np.ndarray | None = None, mode: str = "raw",
                 mean: np.ndarray | None = None, std: np.ndarray | None = None,
                 zero_padding: bool = False, opened: dict[str, Any] | None = None):
        self.path = Path(path).expanduser()
        self.split = split
        self.manifest = manifest if manifest is not None else read_manifest(self.path)
        if split not in self.manifest["splits"]:
            raise DataError(f"{self.path / MANIFEST}: no split {split!r} (it has "
                            f"{sorted(self.manifest['splits'])})")
        self.info = self.manifest["splits"][split]
        self.class_names: list[str] = list(self.info["class_names"])
        self.source = f"{self.path}:{split} (packed from {self.info['source']})"
        self.index = None if index is None else np.asarray(index, dtype=np.int64)
        if mode not in ("raw", "float32", "standardised"):
            raise ValueError(f"mode {mode!r}: raw, float32 or standardised")
        if mode == "standardised" and (mean is None or std is None):
            raise ValueError("mode standardised needs the train mean and std")
        self.mode, self.zero_padding = mode, zero_padding
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.std = None if std is None else np.asarray(std, dtype=np.float64)
        self._open(opened)

    # -- files -------------------------------------------------------------------------
    def _file(self, name: str) -> Path:
        return self.path / self.split / f"{name}.npy"

    def _load(self, name: str, required: bool = True, why: str = "") -> np.ndarray | None:
        """The split's `name`.npy, memory-mapped; None when absent and not required, else
        MissingDataError naming the file (and `why` it is required)."""
        file = self._file(name)
        if not file.is_file():
            if required:
                raise MissingDataError(f"{file} not found{why}: the packed store at "
                                       f"{self.path} is incomplete; {repack_hint(self.path)}")
            return None
        try:
            return np.load(file, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{file}: not a readable .npy array ({e})") from None

    def _open(self, opened: dict[str, Any] | None = None, check: bool = True) -> None:
        """Open the split's files (or share those of the view `opened` came from); check:
        the label codes too (a DataLoader worker reopening a checked store skips it)."""
        if opened is not None:
            self.values, self.offsets = opened["values"], opened["offsets"]
            self._labels, self._names = opened["labels"], opened["names"]
            self._groups = opened.get("groups")
            self._all_lengths = all_lengths = opened["lengths"]
            self._lengths = all_lengths if self.index is None else all_lengths[self.index]
            return
        if not self._file("values").is_file():
            self._load("values")  # the error naming the missing file
        try:
            self.values = RowFile(self._file("values"))
        except (OSError, ValueError) as e:
            raise DataError(f"{self._file('values')}: not a readable .npy array ({e})") from None
        self.offsets = np.array(self._load("offsets"))  # (N + 1,) int64 in memory
        n, c = int(self.info["n_series"]), int(self.manifest["channels"])
        if self.values.ndim != 2 or self.values.shape[1] != c:
            raise DataError(f"{self._file('values')}: shape {self.values.shape}; the manifest "
                            f"says (steps, {c})")
        if self.offsets.shape != (n + 1,) or int(self.offsets[-1]) != self.values.shape[0]:
            raise DataError(f"{self._file('offsets')}: shape {self.offsets.shape}, last "
                            f"{int(self.offsets[-1])}; the manifest says {n} series and the "
                            f"values hold {self.values.shape[0]} steps")
        all_lengths = np.diff(self.offsets)
        if (all_lengths < 1).any():
            i = int(np.flatnonzero(all_lengths < 1)[0])
            raise DataError(f"{self._file('offsets')}: series {i} has length "
                            f"{all_lengths[i]}; the offsets are corrupt")
        self._all_lengths = all_lengths
        self._lengths = all_lengths if self.index is None else all_lengths[self.index]
        says = f", but {MANIFEST} says split {self.split} is"
        self._names = self._load("names", self.info.get("named") is True, f"{says} named")
        labels = self._load("labels", self.info.get("labelled") is True, f"{says} labelled")
        self._labels = None if labels is None else np.asarray(labels)
        groups = self._load("groups", self.info.get("grouped") is True, f"{says} grouped")
        self._groups = None if groups is None else np.asarray(groups)
        if self._groups is not None and self._groups.shape != (n,):
            raise DataError(f"{self._file('groups')}: shape {self._groups.shape} for {n} "
                            "series")
        if check:
            self._check_labels(n)

    def _check_labels(self, n: int) -> None:
        """DataError naming the split, the series and the code when a label code is not
        one of the manifest's classes (or labels.npy is there for an unlabelled split)."""
        file, labels = self._file("labels"), self._labels
        if labels is None:
            return
        if self.info.get("labelled") is False:
            raise DataError(f"{file}: the manifest says split {self.split} is unlabelled, "
                            f"but the file is there; {repack_hint(self.path)}")
        if labels.shape != (n,):
            raise DataError(f"{file}: shape {labels.shape} for {n} series")
        if not np.issubdtype(labels.dtype, np.integer):
            raise DataError(f"{file}: label codes of dtype {labels.dtype}; the pack writes "
                            f"int64 codes; {repack_hint(self.path)}")
        k = len(self.class_names)
        bad = np.flatnonzero((labels < 0) | (labels >= k))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{file}: split {self.split}, {self._series_words(i)} has "
                            f"label code {int(labels[i])}, but the manifest names {k} classes "
                            f"(codes 0 to {k - 1}; {bad.size} series out of range); "
                            f"{repack_hint(self.path)}")

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers: reopen, never copy
        state = dict(self.__dict__)
        for key in ("values", "offsets", "_lengths", "_all_lengths", "_labels", "_names",
                    "_groups"):
            state.pop(key, None)
        # a worker never verifies: the checksums stay here (their size grows with files)
        state["manifest"] = {k: v for k, v in self.manifest.items() if k != "checksums"}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._open(check=False)

    # -- the SeriesSet interface --------------------------------------------------------
    def __len__(self) -> int:
        return len(self._lengths)

    @property
    def series(self) -> _LazySeries:
        return _LazySeries(self)

    @property
    def names(self) -> _LazyNames | None:
        return None if self._names is None else _LazyNames(self)

    @property
    def labels(self) -> np.ndarray | None:
        if self._labels is None:
            return None
        return self._labels if self.index is None else self._labels[self.index]

    @property
    def groups(self) -> np.ndarray | None:
        """(N,) int64 group of each series (the recording of a window), or None."""
        if self._groups is None:
            return None
        return self._groups if self.index is None else self._groups[self.index]

    @property
    def lengths(self) -> np.ndarray:
        """(N,) int64 series lengths."""
        return self._lengths

    @property
    def n_channels(self) -> int:
        return int(self.values.shape[1])

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    @property
    def dtype(self) -> np.dtype:
        """The stored dtype (float32 or float64)."""
        return self.values.dtype

    def row(self, i: int) -> int:
        """The store row of series i of this view."""
        return int(i) if self.index is None else int(self.index[i])

    def name(self, i: int) -> str:
        """Identifier of series i for messages: its stored name, else its store row."""
        return self._row_name(self.row(i))

    def _row_name(self, j: int) -> str:
        return str(j) if self._names is None else bytes(self._names[j]).decode("utf-8")

    def _series_words(self, j: int) -> str:
        """'series 3' or 'series 3 (run_3.csv)': store row j, by index and name."""
        return f"series {j}" if self._names is None else f"series {j} ({self._row_name(j)})"

    def raw(self, i: int) -> np.ndarray:
        """Series i as stored, (T_i, C), read from the file (a fresh array)."""
        j = self.row(i)
        return self.values[int(self.offsets[j]):int(self.offsets[j + 1])]

    def read(self, i: int) -> np.ndarray:
        """Series i, (T_i, C), in this view's mode (see the class), checked."""
        x = self.raw(i)
        bad = ~np.isfinite(x)
        if bad.any():
            t, c = np.argwhere(bad)[0]
            raise DataError(f"{self.source}: series {self.name(i)} holds a non-finite value "
                            f"{x[t, c]} at step {t}, channel {c} ({self._file('values')} is "
                            "corrupt: pack the data again)")
        if self.mode == "raw":
            return x
        if self.mode == "standardised":
            x = standardise_array(x, self.mean, self.std, self.zero_padding)
        check_float32(x, self.source, self.name(i))
        return x.astype(np.float32, copy=False)

    # -- views --------------------------------------------------------------------------
    def _view(self, **changes: Any) -> PackedSeries:
        opened = {"values": self.values, "offsets": self.offsets, "labels": self._labels,
                  "names": self._names, "groups": self._groups, "lengths": self._all_lengths}
        args = {"index": self.index, "mode": self.mode, "mean": self.mean, "std": self.std,
                "zero_padding": self.zero_padding, "opened": opened, **changes}
        return PackedSeries(self.path, self.split, self.manifest, **args)

    def take(self, idx: np.ndarray | Sequence[int]) -> PackedSeries:
        """The series `idx` (positions in this view) as a view: nothing is read."""
        idx = np.asarray(idx, dtype=np.int64)
        return self._view(index=idx if self.index is None else self.index[idx])

    def standardised(self, mean: np.ndarray, std: np.ndarray, zero_padding: bool = False
                     ) -> PackedSeries:
        """This view, each series read as float32 (x - mean) / std (mean, std (C,))."""
        return self._view(mode="standardised", mean=mean, std=std, zero_padding=zero_padding)

    def as_float32(self) -> PackedSeries:
        """This view, each series read as float32 (range-checked)."""
        return self._view(mode="float32")

    def channel_stats(self, zero_padding: bool = False, use_manifest: bool = True
                      ) -> tuple[np.ndarray, np.ndarray]:
        """float64 mean and std (C,) of the whole split, with channel_stats' rules (a
        constant channel gets std 1, warned about): from the manifest when src.data.pack
        stored them for this zero_padding rule (and use_manifest), else one streaming pass
        (stream_stats)."""
        if self.index is not None:
            raise ValueError("channel_stats of a take() view: use the whole split")
        stored = self.stored_stats(zero_padding) if use_manifest else None
        if stored is not None:
            mean, std = stored
        else:
            mean, std, _ = stream_stats(self.values, self.offsets, zero_padding)
        return checked_stats(mean, std, self.source, self.dtype)

    def stored_stats(self, zero_padding: bool = False
                     ) -> tuple[np.ndarray, np.ndarray] | None:
        """The manifest's float64 train mean and std (C,) for this zero_padding rule (None
        when the pack did not store them), sanity-checked whatever dataset.verify says:
        DataError naming the manifest, the statistic, the channel and the value for a list
        of the wrong length, a value that is not a finite number, a negative std, or a std
        of 0 for a channel that varies in the first or last series."""
        key = stats_key(zero_padding)
        stored = self.info.get("stats", {}).get(key)
        if stored is None:
            return None
        where = f"{self.path / MANIFEST}: the train"
        c = self.n_channels
        out = {}
        for stat in ("mean", "std"):
            values = stored.get(stat) if isinstance(stored, dict) else None
            if not isinstance(values, list) or len(values) != c:
                got = f"{len(values)} values" if isinstance(values, list) else repr(values)
                raise DataError(f"{where} {stat} ({key} statistics) has {got}; the store has "
                                f"{c} channels; {repack_hint(self.path)}")
            for ch, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                    raise DataError(f"{where} {stat} of channel {ch} is {v!r} ({key} "
                                    f"statistics), not a finite number; "
                                    f"{repack_hint(self.path)}")
            out[stat] = np.array(values, dtype=np.float64)
        mean, std = out["mean"], out["std"]
        negative = np.flatnonzero(std < 0)
        if negative.size:
            ch = int(negative[0])
            raise DataError(f"{where} std of channel {ch} is {float(std[ch])!r} ({key} statistics), "
                            f"negative; {repack_hint(self.path)}")
        for ch in np.flatnonzero(std == 0):
            self._check_constant(int(ch), float(mean[ch]), zero_padding, where, key)
        return mean, std

    def _check_constant(self, ch: int, mean: float, zero_padding: bool, where: str,
                        key: str) -> None:
        """A stored std of 0 says every step of channel ch equals the mean: DataError when
        the first or the last train series says otherwise."""
        for j in sorted({0, len(self._all_lengths) - 1}):
            x = self.values[int(self.offsets[j]):int(self.offsets[j + 1])]
            if zero_padding:
                x = x[:valid_length(x)]
            col = x[:, ch].astype(np.float64)
            if col.size and not np.allclose(col, mean, rtol=1e-9, atol=0):
                raise DataError(
                    f"{where} std of channel {ch} is 0.0 ({key} statistics), but "
                    f"{self._series_words(j)} varies in that channel (from {col.min():.6g} "
                    f"to {col.max():.6g}; the stored mean is {mean:.6g}); "
                    f"{repack_hint(self.path)}")


def load_packed(path: str | Path | None, verify: str = VERIFY_DEFAULT) -> Splits:
    """The train and test splits of the packed store at `path` (conf/dataset/packed.yaml),
    as PackedSeries in mode raw: the DataModule standardises them (src.data.packed.prepare).

    Opening checks the store (see the module docstring): the offsets, the label codes, the
    stored statistics, then the checksums under `verify` (full, fast or off: verify_store).
    """
    if path is None:
        raise DataError("dataset=packed needs dataset.path=<folder written by "
                        f"{python()} -m src.data.pack>")
    if verify not in VERIFY_MODES:
        raise DataError(f"dataset.verify={verify!r}: choose {', '.join(VERIFY_MODES)} "
                        "(full hashes every byte of the store; fast all but a sample of "
                        "the values; off trusts the files)")
    manifest = read_manifest(path)
    train, test = (PackedSeries(path, s, manifest) for s in SPLITS)
    for zero_padding in (False, True):
        train.stored_stats(zero_padding)
    verify_store(path, manifest, verify)
    return Splits(train, test, skipped=list(manifest.get("skipped", [])))


def is_packed(splits: Splits) -> bool:
    """Whether a loader's splits are a packed store's lazy sets."""
    return isinstance(splits.train, PackedSeries)


def prepare(raw: Splits, standardise: bool, zero_padding: bool
            ) -> tuple[Splits, np.ndarray | None, np.ndarray | None]:
    """What SeriesDataModule.setup does to in-memory splits, lazily: the train statistics
    (float64 (C,), PackedSeries.channel_stats) and views that standardise each series as it
    is read (or cast it to float32 when standardise is false). Returns (splits, mean, std)."""
    if not standardise:
        return Splits(raw.train.as_float32(), raw.test.as_float32(), raw.skipped), None, None
    mean, std = raw.train.channel_stats(zero_padding)
    return (Splits(raw.train.standardised(mean, std, zero_padding),
                   raw.test.standardised(mean, std, zero_padding), raw.skipped), mean, std)
