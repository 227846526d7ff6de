"""BasicMotions and JapaneseVowels, read from the files that the aeon package ships."""

from __future__ import annotations

import numpy as np

from src.data.series import SeriesSet, Splits, encode_labels

_LOADERS = {"BasicMotions": "load_basic_motions", "JapaneseVowels": "load_japanese_vowels"}


def load_aeon(name: str) -> Splits:
    """Published train/test split of a dataset bundled with aeon (no network).

    name: "BasicMotions" (6 channels x 100, 4 classes) or "JapaneseVowels"
          (12 channels, lengths 7-29, 9 classes).
    """
    import aeon.datasets

    if name not in _LOADERS:
        raise ValueError(f"unknown bundled aeon dataset {name!r}; choose from {sorted(_LOADERS)}")
    load = getattr(aeon.datasets, _LOADERS[name])
    sets = {}
    classes = None
    for split in ("train", "test"):
        X, y = load(split=split)
        # aeon returns (N, C, T) for equal length, a list of (C, T_i) otherwise.
        series = [np.asarray(x).T for x in X]  # native dtype: standardised in float64
        labels, classes = encode_labels(y, f"aeon {name} {split}", classes)
        sets[split] = SeriesSet(series, labels, classes, source=f"aeon:{name}/{split}")
    return Splits(train=sets["train"], test=sets["test"])
