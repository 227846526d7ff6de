"""The paper's five datasets, read from the published .npz files (REFERENCE.md §5).

Each file holds `data` (N, T, C) and `labels` (N,). Varying-length files are NaN-padded
at the end; the padding is removed here. Zero-padded files are used as published.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from src.data.series import (
    DataError,
    MissingDataError,
    SeriesSet,
    Splits,
    encode_labels,
    label_strings,
    strip_trailing_nan,
)
from src.io.commands import python
from src.io.paths import PROJECT_ROOT as REPO

# dataset -> variant -> file stem; the first variant is the default.
STEMS = {
    "manipulation": {"fixed": "manipulation_std_resampled", "varying": "manipulation_std_nan_padded"},
    "wmr": {"fixed": "boat_std_zero_padded", "varying": "boat_std_nan_padded"},
    "qcat6": {"fixed": "qcat_std_zero_padded_speed_66"},
    "qcat": {"fixed": "qcat_std_zero_padded"},
    "putany": {"fixed": "putany_std"},
}
# Datasets whose archive also holds `{stem}_val_test_set.npz`.
HAS_VAL_TEST = {"qcat", "putany"}
# Datasets whose val_test file the reference reads (Qcat.py runs QCAT-6 too) but whose
# archive may lack it: the file when present, else the val and test files together.
VAL_TEST_IF_PRESENT = {"qcat6"}
# QCAT modalities: channel slices of the 22 published channels.
MODALITIES = {"force": slice(0, 12), "imu": slice(12, 22), "force_imu": slice(0, 22)}
QCAT_CHANNELS = 22


def resolve_root(root: str | Path) -> Path:
    """A relative root is looked up in the working directory, then in the repository."""
    root = Path(root).expanduser()
    if root.is_absolute() or (Path.cwd() / root).exists():
        return root if root.is_absolute() else Path.cwd() / root
    return REPO / root


def read_npz(path: Path, missing_hint: str, data_key: str = "data",
             labels_key: str | None = "labels") -> tuple[list[np.ndarray], np.ndarray | None]:
    """Series (trailing NaN steps removed, dtype as stored) and labels as strings (see
    src.data.series.label_strings: a missing label is refused) of one (N, T, C) .npz file.

    A missing file raises MissingDataError naming it, followed by `missing_hint`; a corrupt
    file, a missing key or an array of the wrong rank raise DataError naming the file.
    """
    if not path.is_file():
        raise MissingDataError(f"{path} not found: {missing_hint}")
    try:
        with np.load(path, allow_pickle=False) as f:
            keys = list(f.keys())
            for key in (data_key, labels_key):
                if key is not None and key not in keys:
                    raise DataError(f"{path}: no array {key!r} (the file holds {keys})")
            data = f[data_key]
            labels = f[labels_key] if labels_key is not None else None
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DataError(f"{path}: not a readable .npz file ({type(e).__name__}: {e})") from None
    if data.ndim != 3:
        raise DataError(f"{path}: {data_key!r} has shape {data.shape}; expected (N, T, C)")
    if not np.issubdtype(data.dtype, np.number):
        raise DataError(f"{path}: {data_key!r} is not numeric (dtype {data.dtype})")
    if np.iscomplexobj(data):
        raise DataError(f"{path}: {data_key!r} is complex (dtype {data.dtype}); sensor series "
                        "must be real: store the parts you mean (e.g. abs, angle) as channels")
    if labels is not None:
        if labels.ndim != 1 or labels.shape[0] != data.shape[0]:
            raise DataError(f"{path}: {labels_key!r} has shape {labels.shape} "
                            f"for {data.shape[0]} series; expected ({data.shape[0]},)")
        labels = label_strings(labels, str(path), [f"{path.name}[{i}]" for i in range(len(labels))])
    series = [strip_trailing_nan(x) for x in data]
    return series, labels


def load_published(dataset: str, eval_split: str, root: str | Path | None = None,
                   variant: str | None = None, modality: str | None = None) -> Splits:
    """Published train split and evaluation split of one of the paper's datasets.

    dataset:    manipulation | wmr | qcat6 | qcat | putany
    eval_split: test | val_test. val_test is the published val_test file (qcat, putany;
                qcat6 when its archive holds one, as the reference's Qcat.py reads it) or
                the val and test files together (the paper's Table 4 test counts).
    root:       folder of the .npz files; default data/<dataset>.
    variant:    fixed | varying (manipulation, wmr); others publish one variant.
    modality:   force | imu | force_imu (qcat, qcat6 only; channels 0-11, 12-21, all 22).
    """
    if dataset not in STEMS:
        raise DataError(f"unknown published dataset {dataset!r}; choose from {sorted(STEMS)}")
    variants = STEMS[dataset]
    variant = variant or next(iter(variants))
    if variant not in variants:
        raise DataError(f"{dataset}: no variant {variant!r}; choose from {sorted(variants)}")
    if modality is not None and dataset not in ("qcat", "qcat6"):
        raise DataError(f"{dataset}: modality {modality!r} applies to qcat and qcat6 only")
    if modality is not None and modality not in MODALITIES:
        raise DataError(f"{dataset}: no modality {modality!r}; choose from {sorted(MODALITIES)}")
    if eval_split not in ("test", "val_test"):
        raise DataError(f"{dataset}: eval_split must be 'test' or 'val_test', got {eval_split!r}")
    root = resolve_root(root if root is not None else f"data/{dataset}")
    stem = variants[variant]

    if eval_split == "test":
        eval_parts = ["test"]
    elif dataset in HAS_VAL_TEST or (dataset in VAL_TEST_IF_PRESENT
                                     and (root / f"{stem}_val_test_set.npz").is_file()):
        eval_parts = ["val_test"]
    else:
        eval_parts = ["val", "test"]
    parts = {}
    for part in ["training", *eval_parts]:
        path = root / f"{stem}_{part}_set.npz"
        series, labels = read_npz(
            path, f"download it with `{python()} -m src.data.download {dataset}` "
            "or point dataset.root at the folder that holds it")
        if modality is not None:
            if series[0].shape[1] != QCAT_CHANNELS:
                raise DataError(f"{path}: {series[0].shape[1]} channels; modality {modality!r} "
                                f"needs the {QCAT_CHANNELS} published QCAT channels")
            series = [s[:, MODALITIES[modality]] for s in series]
        parts[part] = (series, labels, path)

    # One class order for both splits: every label value seen, sorted numerically.
    all_labels = np.concatenate([labels for _, labels, _ in parts.values()])
    _, classes = encode_labels(all_labels, f"{root}/{stem}")
    sets = []
    for group in (["training"], eval_parts):
        series, labels, names = [], [], []
        for part in group:
            s, lab, path = parts[part]
            series += s
            labels.append(lab)
            names += [f"{path.name}[{i}]" for i in range(len(s))]
        source = " + ".join(str(parts[p][2]) for p in group)
        codes, _ = encode_labels(np.concatenate(labels), source, classes)
        sets.append(SeriesSet(series, codes, classes, source=source, names=names))
    return Splits(train=sets[0], test=sets[1])
