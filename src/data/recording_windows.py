"""Windows of the recordings read by src.data.recordings: pieces (partitions, the whole
grid, segments), windows cut inside them and labelled, and the split of the windows.

A window (or partition) lying inside one label takes it (src.data.segments.stretch_label);
the others are dropped and counted, or (straddle: majority) take the label of most of their
steps. balance: upstream BorealTC's per-class stride. Splits: by recording (stratified by
each recording's most frequent label), k-fold over recordings, or k-fold over windows /
partitions (window_kfold, which leaks: see src.data.recordings).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from src.data.segments import NONE, stretch_label
from src.data.series import DataError, stratified_split


@dataclass
class Kept:
    """A recording read: its id, grid (T, C) float64 (or the .npy it was spilled to), step
    label codes (T,) for segment labels, and its pieces (start, steps, code: None = label
    each window by its steps)."""

    id: str
    grid: np.ndarray | Path
    codes: np.ndarray | Path | None
    pieces: list[tuple[int, int, int | None]] = field(default_factory=list)


def to_steps(value: float | str | None, rate: float, key: str) -> int | None:
    """Grid steps of a duration: seconds (round(s * rate)) or "<n>steps"; None stays None."""
    if value is None:
        return None
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*steps\s*", value)
        if not m:
            raise DataError(f"dataset.{key}={value!r}: a number of seconds or '<n>steps'")
        n = int(m[1])
    else:
        n = int(round(float(value) * rate))
    if n < 1:
        raise DataError(f"dataset.{key}={value!r} at {rate:g} Hz is {n} steps; needs >= 1")
    return n


def pieces_of(n: int, part: int | None, win: int | None, code: int | None,
            codes: np.ndarray | None, segments: list | None, t0: float, rate: float,
            straddle: str, code_of: dict[str, int], dropped: dict[str, int]
            ) -> tuple[list[tuple[int, int, int | None]], str | None]:
    """(pieces (start, steps, code), why there are none) of a grid of n steps: partitions,
    the whole grid (windows labelled one by one when code is None), or (window null with
    segments) the steps of each segment."""
    if part is not None:
        pieces = []
        for k in range(n // part):
            c, why = (code, None) if codes is None else stretch_label(
                codes[k * part:(k + 1) * part], straddle)
            if why:
                dropped[why] += 1
            else:
                pieces.append((k * part, part, c))
        short = f"{n} fused steps, shorter than one partition of {part}"
        return pieces, short if n < part else "no partition inside one label"
    if win is not None:
        return ([(0, n, code)], None) if n >= win else \
            ([], f"{n} fused steps, shorter than one window of {win}")
    if segments is None:
        return ([(0, n, code)], None) if n else ([], "0 fused steps")
    grid = t0 + np.arange(n) / rate
    pieces = []
    for start, end, label in segments:
        idx = np.flatnonzero((grid >= start) & (grid < end))
        if idx.size:
            pieces.append((int(idx[0]), int(idx.size), code_of[label]))
    return pieces, "no grid step inside a segment"


@dataclass
class Cut:
    """The windows: (N,) recording index (into the kept recordings with a window, in
    order), piece index, start step, steps and label code (code_of's), and code -> label."""

    rec: np.ndarray
    piece: np.ndarray
    start: np.ndarray
    length: np.ndarray
    codes: np.ndarray
    label_names: dict[int, str]


def cut_windows(kept: list[Kept], code_of: dict[str, int], win: int | None, hop: int,
                part: int | None, balance: bool, straddle: str, dropped: dict[str, int],
                on_skip: Callable[[str, str], None], skipped: list[str]) -> Cut:
    """Windows of the kept recordings' pieces (module docstring); a recording left without
    one is removed from `kept` (on_skip)."""
    offsets: dict[int, list[int]] = {}
    if balance:  # upstream BorealTC's "homogeneous" augmentation: k_c windows per partition
        n_parts = np.bincount([c for r in kept for _, _, c in r.pieces], minlength=len(code_of))
        n_min = int(n_parts[n_parts > 0].min())
        for c in np.flatnonzero(n_parts):
            k = max(1, (part - win) // hop * n_min // int(n_parts[c]))
            offsets[int(c)] = [(part - win) // k * j for j in range(k)]
    rec, piece, start, length, codes = [], [], [], [], []
    n_piece, out = 0, []
    for r in kept:
        n_before = len(start)
        step = np.load(r.codes) if isinstance(r.codes, Path) else r.codes
        changes = None if step is None else np.concatenate(
            [[0], np.cumsum(step[1:] != step[:-1])])  # label changes before each step
        for p0, size, code in r.pieces:
            if win is None:
                ks, n = np.array([p0]), size
            elif balance:
                ks, n = p0 + np.array(offsets[code], dtype=np.int64), win
            else:
                ks, n = np.arange(p0, p0 + size - win + 1, hop, dtype=np.int64), win
            if code is not None:
                c = np.full(ks.size, code, dtype=np.int64)
            else:  # label each window by its steps (src.data.segments.stretch_label)
                c = step[ks].astype(np.int64)
                mixed = changes[ks + n - 1] != changes[ks]
                for j in np.flatnonzero(mixed):
                    c[j] = stretch_label(step[ks[j]:ks[j] + n], straddle)[0]
                dropped["straddle"] += int((mixed & (c == NONE)).sum()) if straddle == "drop" \
                    else 0
                dropped["outside"] += int(((c == NONE) & ~mixed).sum()) + (
                    int((mixed & (c == NONE)).sum()) if straddle == "majority" else 0)
                ks = ks[c != NONE]
                c = c[c != NONE]
            rec.append(np.full(ks.size, len(out), dtype=np.int64))
            piece.append(np.full(ks.size, n_piece, dtype=np.int64))
            start.append(ks)
            length.append(np.full(ks.size, n, dtype=np.int64))
            codes.append(c)
            n_piece += 1
        if sum(x.size for x in start[n_before:]) == 0:
            on_skip(r.id, "no window inside one label")
            skipped.append(r.id)
            del rec[n_before:], piece[n_before:], start[n_before:], length[n_before:]
            del codes[n_before:]
        else:
            out.append(r)
    kept[:] = out
    cat = lambda v: np.concatenate(v) if v else np.zeros(0, dtype=np.int64)  # noqa: E731
    return Cut(cat(rec), cat(piece), cat(start), cat(length), cat(codes),
               {c: name for name, c in code_of.items()})


def report_dropped(source: str, dropped: dict[str, int], straddle: str) -> None:
    """One printed line for the windows (or partitions) left out by their labels."""
    parts = []
    if dropped["straddle"]:
        parts.append(f"{dropped['straddle']} straddling two labels (dataset.straddle=majority "
                     "keeps them with the label of most of their steps)")
    if dropped["outside"]:
        parts.append(f"{dropped['outside']} outside every segment"
                     + (" (or mostly outside)" if straddle == "majority" else ""))
    if parts:
        print(f"{source}: dropped windows: {'; '.join(parts)}", flush=True)


def window_names(kept: list[Kept], cut: Cut, rate: float, whole: bool) -> Callable[[int], str]:
    """The name of window j: "<recording>" (whole recordings) or "<recording>@<s>s", s the
    seconds from the recording's first grid step."""
    ids = [r.id for r in kept]
    if whole:
        return lambda j: ids[cut.rec[j]]
    return lambda j: f"{ids[cut.rec[j]]}@{int(cut.start[j]) / rate:.2f}s"


def _group_labels(groups: np.ndarray, y: np.ndarray | None, n: int) -> np.ndarray | None:
    """(n,) most frequent label of each group's windows (lowest code on a tie)."""
    if y is None:
        return None
    counts = np.zeros((n, int(y.max()) + 1), dtype=np.int64)
    np.add.at(counts, (groups, y), 1)
    return counts.argmax(axis=1)


def _too_few(rec_labels: np.ndarray, kept: list[Kept], class_names: list[str], need: int,
             why: str) -> None:
    """DataError naming a class with fewer than `need` recordings, and its recordings."""
    for c in range(len(class_names)):
        members = np.flatnonzero(rec_labels == c)
        if 0 < members.size < need:
            raise DataError(f"class {class_names[c]!r} has {members.size} recording(s) "
                            f"({', '.join(kept[i].id for i in members[:5])}): {why} needs at "
                            f"least {need} per class; add recordings, or use "
                            "dataset.split=window_kfold (which leaks, see docs/data.md)")


def split_windows(cut: Cut, y: np.ndarray | None, class_names: list[str], split: str,
                  test_fraction: float, seed: int, fold: int, n_folds: int, partition: Any,
                  kept: list[Kept]) -> tuple[np.ndarray, np.ndarray, str]:
    """(train, test) window indices and how they were drawn (module docstring)."""
    n_rec = len(kept)
    rec_labels = _group_labels(cut.rec, y, n_rec)
    if split in ("recording", "run"):
        if rec_labels is not None:
            _too_few(rec_labels, kept, class_names, 2, "a split by recording")
        train_rec, test_rec = stratified_split(rec_labels, test_fraction, seed, n=n_rec)
        if test_rec.size == 0:
            raise DataError(f"{n_rec} recording(s) ({kept[0].id}): a split by recording needs "
                            "at least 2")
        in_train = np.isin(cut.rec, train_rec)
        return (np.flatnonzero(in_train), np.flatnonzero(~in_train),
                f"split by recording, test_fraction {test_fraction}, seed {seed}")
    from sklearn.model_selection import StratifiedKFold  # slow to import: only when used

    folds = StratifiedKFold(n_splits=n_folds, shuffle=True, random_state=seed)
    if split == "kfold":
        strata = rec_labels if rec_labels is not None else np.zeros(n_rec, dtype=np.int64)
        _too_few(strata, kept, class_names, n_folds, f"{n_folds}-fold over recordings")
        train_rec, _ = list(folds.split(np.zeros(n_rec), strata))[fold]
        in_train = np.isin(cut.rec, train_rec)
        return (np.flatnonzero(in_train), np.flatnonzero(~in_train),
                f"{n_folds}-fold over recordings, fold {fold}, seed {seed}")
    labels = y if y is not None else np.zeros(len(cut.rec), dtype=np.int64)
    if partition is None:
        train_idx, test_idx = list(folds.split(np.zeros(len(labels)), labels))[fold]
        return train_idx, test_idx, f"window {n_folds}-fold, fold {fold}, seed {seed}"
    _, piece = np.unique(cut.piece, return_inverse=True)  # the partitions holding a window
    n_piece = int(piece.max()) + 1  # upstream: the folds are drawn over partitions
    part_labels = np.zeros(n_piece, dtype=np.int64)
    part_labels[piece] = labels
    train_p, _ = list(folds.split(np.zeros(n_piece), part_labels))[fold]
    in_train = np.isin(piece, train_p)
    size = f"{partition:g} s" if isinstance(partition, (int, float)) else str(partition)
    return (np.flatnonzero(in_train), np.flatnonzero(~in_train),
            f"{n_folds}-fold over {size} partitions, fold {fold}, seed {seed}")
