"""Write a loader's splits as a packed store (src.data.packed): `write_store` / `pack_splits`,
the checks of the output folder, and the cleanup of killed packs' partial folders. The store
is written into a temporary sibling folder (`.<name>.partial-<pid>@<host>`) and moved into
place with os.replace, so a killed pack never leaves a half store at `output`; the next pack
to the same output removes the partial folders of packs whose process is gone (one line says
so). The manifest records the sha256 of every file and of the statistics
(src.data.checksums), verified when the store is opened. The command line is src.data.pack.
"""


from __future__ import annotations

import json
import os
import re
import shutil
import socket
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from src.data import checksums
from src.data.packed import (
    FORMAT,
    MANIFEST,
    SPLITS,
    VERSION,
    source_config,
    stats_key,
    store_settings_text,
    stream_stats,
)
from src.data.series import DataError, SeriesSet, Splits
from src.data.standardise import FLOAT32_MAX
from src.io.commands import python

ARGS: dict[str, Any] = {"output": None, "overwrite": False, "dtype": "float32",
                        "progress": True}
DTYPES = ("float32", "float64")


@dataclass
class SplitSource:
    """What write_store writes for one split.

    lengths:     (N,) int64 series lengths (>= 1).
    blocks:      a function giving an iterable of (rows, C) numeric arrays, all the steps of
                 all series in order (any block sizes: a block per series, or many series).
    labels:      (N,) int64 codes into class_names, or None.
    names:       N series names, or None (series named by their index).
    groups:      (N,) int64 group of each series (the recording a window was cut from,
                 SeriesSet.groups), or None; kept so that a validation split carved from
                 the store keeps each group on one side (src.data.val_split).
    """

    lengths: np.ndarray
    blocks: Callable[[], Iterable[np.ndarray]]
    labels: np.ndarray | None
    class_names: list[str]
    names: Any
    source: str
    groups: np.ndarray | None = None

    @classmethod
    def of(cls, s: SeriesSet) -> SplitSource:
        """A loader's (validated) set, or a packed store's split (repacking)."""
        return cls(np.asarray(s.lengths, dtype=np.int64), lambda: iter(s.series),
                   None if s.labels is None else np.asarray(s.labels, dtype=np.int64),
                   list(s.class_names), s.names, s.source, getattr(s, "groups", None))


def check_output(output: Path, overwrite: bool) -> None:
    """DataError, before any data is read, when `output` cannot take a store: a file, or a
    non-empty folder without overwrite=true, or (with it) one that is not a packed store."""
    if output.is_file():
        raise DataError(f"output {output} is a file; name a folder for the packed store")
    if output.is_dir() and any(output.iterdir()):
        if not overwrite:
            raise DataError(f"output {output} exists and is not empty; pass overwrite=true to "
                            "replace the packed store there, or name another folder")
        if not (output / MANIFEST).is_file():
            raise DataError(f"output {output} is a non-empty folder without {MANIFEST}: not a "
                            "packed store, so overwrite=true does not delete it")


def _write_split(folder: Path, src: SplitSource, channels: int, dtype: np.dtype,
                 progress: bool, rounded: list[float]) -> dict[str, Any]:
    """Write one split's files into `folder`; returns its manifest entry. Appends to
    `rounded` the largest relative change of the float32 rounding (when any)."""
    folder.mkdir(parents=True)
    lengths = np.asarray(src.lengths, dtype=np.int64)
    n = lengths.size
    if n == 0:
        raise DataError(f"{src.source}: no series")
    if (lengths < 1).any():
        i = int(np.flatnonzero(lengths < 1)[0])
        raise DataError(f"{src.source}: series {_name(src, i)} is empty (length 0)")
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    total = int(offsets[-1])
    values = np.lib.format.open_memmap(folder / "values.npy", mode="w+", dtype=dtype,
                                       shape=(total, channels))
    row, changed, biggest = 0, 0, 0.0
    with tqdm(total=n, unit="series", desc=f"pack {folder.name}", disable=not progress,
              dynamic_ncols=True, mininterval=0.5) as bar:
        done = 0
        for block in src.blocks():
            block = np.asarray(block)
            if block.ndim != 2 or block.shape[1] != channels:
                raise DataError(f"{src.source}: a block of shape {block.shape} at series "
                                f"{_name(src, _series_at(offsets, row))}; expected (steps, "
                                f"{channels})")
            if row + block.shape[0] > total:
                raise DataError(f"{src.source}: more steps than the lengths say ({total})")
            _check_block(block, src, offsets, row, dtype)
            out = block.astype(dtype, copy=False)
            if dtype == np.float32 and block.dtype != np.float32:
                diff = out.astype(np.float64) != block
                if diff.any():
                    changed += int(diff.sum())
                    rel = np.abs(out[diff] - block[diff]) / np.abs(block[diff])
                    biggest = max(biggest, float(rel.max()))
            values[row:row + block.shape[0]] = out
            row += block.shape[0]
            now = int(np.searchsorted(offsets, row, side="right")) - 1
            bar.update(now - done)
            done = now
    if row != total:
        raise DataError(f"{src.source}: {row} steps written; the lengths say {total}")
    values.flush()
    del values
    np.save(folder / "offsets.npy", offsets)
    if src.labels is not None:
        labels = np.asarray(src.labels, dtype=np.int64)
        if labels.shape != (n,):
            raise DataError(f"{src.source}: {labels.size} labels for {n} series")
        k = len(src.class_names)
        bad = np.flatnonzero((labels < 0) | (labels >= k))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{src.source}: series {_name(src, i)} has label code "
                            f"{int(labels[i])}; there are {k} class names (codes 0 to {k - 1})")
        np.save(folder / "labels.npy", labels)
    if src.groups is not None:
        groups = np.asarray(src.groups, dtype=np.int64)
        if groups.shape != (n,):
            raise DataError(f"{src.source}: {groups.size} groups for {n} series")
        np.save(folder / "groups.npy", groups)
    if src.names is not None:
        np.save(folder / "names.npy", np.array([str(s).encode("utf-8") for s in src.names],
                                               dtype=np.bytes_))
    if changed:
        rounded.append(biggest)
    return {"n_series": n, "n_steps": total, "source": src.source,
            "class_names": list(src.class_names), "labelled": src.labels is not None,
            "named": src.names is not None, "grouped": src.groups is not None,
            "rounded_to_float32": changed}


def _name(src: SplitSource, i: int) -> str:
    return str(i) if src.names is None else str(src.names[i])


def _series_at(offsets: np.ndarray, row: int) -> int:
    return int(np.searchsorted(offsets, row, side="right")) - 1


def _check_block(block: np.ndarray, src: SplitSource, offsets: np.ndarray, row: int,
                 dtype: np.dtype) -> None:
    """The in-memory path's value checks on a block starting at store row `row`: DataError
    naming the series, step, channel and value for a non-finite value, or (float32) one
    beyond float32's range."""
    if not np.issubdtype(block.dtype, np.number):
        raise DataError(f"{src.source}: series {_name(src, _series_at(offsets, row))} is not "
                        f"numeric (dtype {block.dtype})")
    for bad, what in ((~np.isfinite(block), "a non-finite value"),
                      (np.abs(block) > FLOAT32_MAX if dtype == np.float32 else None,
                       "beyond float32's range")):
        if bad is None or not bad.any():
            continue
        r, c = np.argwhere(bad)[0]
        i = _series_at(offsets, row + r)
        t = row + r - int(offsets[i])
        if what.startswith("a non"):
            raise DataError(f"{src.source}: series {_name(src, i)} holds a non-finite value "
                            f"{block[r, c]} at step {t}, channel {c} (trailing NaN padding "
                            "is removed by the loaders; NaN inside a series is refused)")
        raise DataError(f"{src.source}: series {_name(src, i)} holds {block[r, c]:.6g} at step "
                        f"{t}, channel {c}, beyond float32's range (+-{FLOAT32_MAX:.4g}); "
                        "pack with dtype=float64")


def write_store(output: str | Path, splits: dict[str, SplitSource], channels: int,
                dataset: dict[str, Any] | None = None, skipped: list[str] | None = None,
                zero_padding: bool = False, dtype: str = "float32", overwrite: bool = False,
                progress: bool = True) -> Path:
    """Write a packed store (src.data.packed's layout) of `splits` ({"train", "test"} ->
    SplitSource) to `output`, through a temporary sibling folder and os.replace.

    The train statistics for `zero_padding` (the dataset's rule) are computed from the
    written values (one streaming float64 pass) and stored in the manifest, so that no
    training process (no DDP rank) has to read the whole train split for them.
    dataset: the source dataset config, recorded in the manifest. Returns the store path.
    """
    output = Path(output).expanduser().absolute()
    if dtype not in DTYPES:
        raise DataError(f"dtype={dtype!r}: choose {' or '.join(DTYPES)}")
    if sorted(splits) != sorted(SPLITS):
        raise ValueError(f"splits {sorted(splits)}; write_store needs {list(SPLITS)}")
    check_output(output, overwrite)
    output.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(output, ("partial",))  # before: the space they hold may be needed
    tmp = output.parent / f".{output.name}.partial-{os.getpid()}@{HOST}"
    if tmp.exists():
        shutil.rmtree(tmp)
    rounded: list[float] = []
    try:
        entries = {name: _write_split(tmp / name, splits[name], channels, np.dtype(dtype),
                                      progress, rounded) for name in SPLITS}
        train = np.load(tmp / "train" / "values.npy", mmap_mode="r")
        mean, std, count = stream_stats(train, np.load(tmp / "train" / "offsets.npy"),
                                        zero_padding)
        del train
        entries["train"]["stats"] = {stats_key(zero_padding): {
            "mean": mean.tolist(), "std": std.tolist(), "count": count}}
        manifest = {"format": FORMAT, "version": VERSION, "channels": channels,
                    "dtype": dtype, "splits": entries, "skipped": list(skipped or []),
                    "dataset": dataset or {}}
        manifest["checksums"] = checksums.record(tmp, manifest)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        if output.is_dir() and any(output.iterdir()):  # overwrite=true, checked above
            old = output.parent / f".{output.name}.old-{os.getpid()}@{HOST}"
            os.replace(output, old)
            os.replace(tmp, output)
            shutil.rmtree(old)
        else:
            os.replace(tmp, output)  # onto an absent or empty folder
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    remove_stale(output)  # the store is whole: an old copy a killed overwrite left can go
    if rounded:
        warnings.warn(f"{output}: {sum(e['rounded_to_float32'] for e in entries.values())} "
                      f"values were rounded to float32 (largest relative change "
                      f"{max(rounded):.2g}); dtype=float64 keeps them exactly", stacklevel=2)
    return output


HOST = socket.gethostname()


def _process_gone(pid: int) -> bool:
    """Whether no live process has this pid on this machine (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # another user's live process
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


def leftovers(output: Path) -> list[tuple[Path, str]]:
    """The folders that killed packs of `output` left beside it, with what each is:
    ".<name>.partial-<pid>[@<host>]" (a store being written) and ".<name>.old-<pid>[@<host>]"
    (the store an overwrite was replacing), of this machine's processes that are gone
    (another machine's pid cannot be checked here: left alone)."""
    pattern = re.compile(rf"\.{re.escape(output.name)}\.(partial|old)-(\d+)(?:@(.+))?")
    found = []
    for p in sorted(output.parent.iterdir()) if output.parent.is_dir() else []:
        m = pattern.fullmatch(p.name)
        if m and p.is_dir() and m[3] in (None, HOST) and _process_gone(int(m[2])):
            found.append((p, m[1]))
    return found


def remove_stale(output: Path, kinds: tuple[str, ...] = ("partial", "old")) -> list[Path]:
    """Remove the folders of `kinds` that killed packs of `output` left (leftovers): the
    partial ones, and the "old" ones once `output` holds a store again (before that, an old
    folder is the only copy of the previous store: kept, and named in the warning). One
    warning says what was removed. Returns the removed folders."""
    removed, kept = [], []
    whole = (output / MANIFEST).is_file()
    for p, kind in leftovers(output):
        if kind not in kinds:
            continue
        if kind == "old" and not whole:
            kept.append(p)
            continue
        size = sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
        shutil.rmtree(p)
        removed.append((p, size))
    if removed or kept:
        parts = []
        if removed:
            names = ", ".join(p.name for p, _ in removed)
            parts.append(f"removed {len(removed)} folder(s) left by killed packs beside "
                         f"{output} ({names}; {sum(s for _, s in removed) / 2**20:.1f} MiB)")
        if kept:
            parts.append(f"kept {kept[0]}: the store a killed overwrite was replacing (move "
                         f"it back to {output} to use it)")
        warnings.warn("; ".join(parts), stacklevel=3)
    return [p for p, _ in removed]


def pack_splits(splits: Splits, output: str | Path, **kwargs: Any) -> Path:
    """write_store of a loader's Splits (see write_store for the keyword arguments)."""
    return write_store(output, {"train": SplitSource.of(splits.train),
                                "test": SplitSource.of(splits.test)},
                       splits.train.n_channels, skipped=list(splits.skipped), **kwargs)


def train_command(output: Path) -> str:
    """The src.train command for the store, and (a second line) the settings dataset=packed
    takes from it: the source dataset config's STORE_SETTINGS (src.data.packed), recorded in
    the manifest, so none has to be repeated on the command line."""
    settings = store_settings_text(source_config(output))
    taken = f"\n(dataset=packed takes the store's {settings})" if settings else ""
    return f"{python()} -m src.train dataset=packed dataset.path={output}{taken}"
