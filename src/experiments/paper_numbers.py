"""The published numbers of the TS-Rep paper (Somaiya et al. 2022), Tables 1, 2, 3, 5, 6, 7, 8,
transcribed as printed, for `python -m src.report <folder> --paper`.

Cells are (mean, std) over the paper's 10 seeds, std None where the paper gives none. As
printed: accuracies in %, training times in hours; `lookup` converts them to this project's
units (fractions, seconds). Datasets are the paper's columns; `PAPER_DATASET` maps this
project's dataset names (metrics.json "dataset") onto them. Rows are method names as in
conf/model (tsrep, tloss, ...), "ablation/<conf/ablation choice>",
"classification/<conf/classification choice>", or a published-only method (supervised rows).
"""

from __future__ import annotations

Cell = tuple[float, float | None]

PAPER_DATASET = {
    "manipulation_fixed": "manipulation", "manipulation_varying": "manipulation",
    "wmr_fixed": "wmr", "wmr_varying": "wmr",
    "qcat6_force_imu": "qcat6",
    "qcat_force": "qcat_force", "qcat_force_imu": "qcat_force_imu",
    "putany": "putany",
}

LABELS = {
    "incr_vae": "Incr-VAE", "tloss": "T-Loss", "tstcc": "TS-TCC", "ts2vec": "TS2Vec",
    "tsrep": "TS-Rep",
    "ablation/fixed_length": "TS-Rep (fixed length)",
    "ablation/varying_length": "TS-Rep (varying length)",
    "ablation/overlapping_positive": "W/o non-overlapping subseries",
    "ablation/train_negatives": "W/o batch negatives",
    "ablation/no_nn": "W/o NN",
    "classification/tsrep_l100": "TS-Rep (L=100)",
    "classification/tsrep_l512": "TS-Rep (L=512)",
    "classification/minirocket": "ROCKET (paper) / MiniRocket (here)",
    "classification/dtw_knn": "DTW-KNN",
    "haptr": "HAPTR (supervised)", "haptr2": "HAPTR2 (supervised)",
    "rnn_fcl": "RNN-FCL (supervised)", "tcn": "TCN (supervised)",
    "cnn_rnn": "CNN-RNN (supervised)", "iae": "IAE (L=512, unsupervised)",
}

# A row of ours that the paper printed under another row's name.
ALIASES = {"classification/tsrep_l100": "tsrep"}

CLUSTER = ("cluster/nmi", "cluster/silhouette", "cluster/dbi")
ANOMALY = ("anomaly/f1", "anomaly/auroc", "anomaly/fpr95")

# Table 1: clusterability of the train representations (NMI, Silhouette, DBI).
TABLE1: dict[str, dict[str, tuple[Cell, Cell, Cell]]] = {
    "manipulation": {
        "incr_vae": ((0.70, 0.05), (0.26, 0.04), (1.39, 0.15)),
        "tloss": ((0.45, 0.11), (0.11, 0.02), (2.34, 0.15)),
        "tstcc": ((0.20, 0.05), (0.17, 0.06), (1.70, 0.15)),
        "ts2vec": ((0.34, 0.09), (0.11, 0.02), (2.14, 0.11)),
        "tsrep": ((0.65, 0.06), (0.31, 0.05), (1.26, 0.22)),
    },
    "wmr": {
        "incr_vae": ((0.19, 0.17), (0.22, 0.05), (1.44, 0.13)),
        "tloss": ((0.84, 0.03), (0.25, 0.03), (1.72, 0.14)),
        "tstcc": ((0.97, 0.04), (0.67, 0.04), (0.83, 0.12)),
        "ts2vec": ((0.80, 0.06), (0.11, 0.01), (2.27, 0.10)),
        "tsrep": ((1.00, 0.00), (0.70, 0.04), (0.50, 0.07)),
    },
    "qcat6": {
        "incr_vae": ((0.65, 0.05), (0.16, 0.01), (2.14, 0.12)),
        "tloss": ((0.72, 0.06), (0.11, 0.01), (2.75, 0.15)),
        "tstcc": ((0.65, 0.06), (0.15, 0.01), (2.01, 0.06)),
        "ts2vec": ((0.48, 0.07), (0.07, 0.01), (2.75, 0.09)),
        "tsrep": ((0.80, 0.02), (0.41, 0.02), (1.10, 0.06)),
    },
}
# Table 1's "Training time (hrs)" column: the sum over the three datasets of Table 5.
TABLE1_TOTAL_HOURS = {"incr_vae": 0.86, "tloss": 4.83, "tstcc": 3.09, "ts2vec": 0.72,
                      "tsrep": 0.64}

# Table 2: anomaly detection on the test set (F1, AUROC, FPR at 95 % TPR).
TABLE2: dict[str, dict[str, tuple[Cell, Cell, Cell]]] = {
    "manipulation": {
        "incr_vae": ((0.83, 0.25), (0.99, 0.02), (0.02, 0.06)),
        "tloss": ((0.77, 0.12), (0.90, 0.06), (0.37, 0.21)),
        "tstcc": ((0.39, 0.05), (0.58, 0.05), (0.69, 0.15)),
        "ts2vec": ((0.76, 0.03), (0.75, 0.04), (0.50, 0.13)),
        "tsrep": ((0.81, 0.05), (0.85, 0.05), (0.33, 0.05)),
    },
    "wmr": {
        "incr_vae": ((0.33, 0.41), (0.80, 0.13), (0.56, 0.24)),
        "tloss": ((1.00, 0.00), (1.00, 0.00), (0.00, 0.00)),
        "tstcc": ((1.00, 0.00), (1.00, 0.00), (0.00, 0.00)),
        "ts2vec": ((0.99, 0.01), (1.00, 0.00), (0.00, 0.00)),
        "tsrep": ((1.00, 0.00), (1.00, 0.00), (0.00, 0.00)),
    },
    "qcat6": {
        "incr_vae": ((0.99, 0.01), (1.00, 0.00), (0.01, 0.02)),
        "tloss": ((1.00, 0.00), (1.00, 0.00), (0.00, 0.00)),
        "tstcc": ((0.92, 0.09), (0.97, 0.04), (0.10, 0.08)),
        "ts2vec": ((0.96, 0.01), (0.98, 0.01), (0.09, 0.06)),
        "tsrep": ((0.98, 0.02), (1.00, 0.00), (0.01, 0.03)),
    },
}

# Table 3: QCAT terrain classification, 10-fold CV accuracy (%), force / force + IMU.
TABLE3: dict[str, dict[str, Cell]] = {
    "qcat_force": {"haptr2": (97.33, 1.21), "rnn_fcl": (96.60, 0.89), "tsrep": (94.14, 0.47)},
    "qcat_force_imu": {"rnn_fcl": (97.64, 1.03), "tsrep": (98.31, 0.33)},
}

# Table 5: training time (hours) per dataset.
TABLE5: dict[str, dict[str, float]] = {
    "manipulation": {"incr_vae": 0.14, "tloss": 0.40, "tstcc": 1.03, "ts2vec": 0.12, "tsrep": 0.05},
    "wmr": {"incr_vae": 0.50, "tloss": 2.28, "tstcc": 1.03, "ts2vec": 0.31, "tsrep": 0.29},
    "qcat6": {"incr_vae": 0.22, "tloss": 2.14, "tstcc": 1.03, "ts2vec": 0.29, "tsrep": 0.30},
}

# Table 6: PUTany hold-out test accuracy (%), no std published.
TABLE6: dict[str, float] = {
    "classification/dtw_knn": 74.0, "classification/minirocket": 84.9, "tcn": 87.5,
    "haptr": 91.7, "haptr2": 92.7, "cnn_rnn": 93.0, "iae": 74.2,
    "tsrep": 87.4, "classification/tsrep_l512": 90.2,
}

# Table 7: PUTany 10-fold CV accuracy (%).
TABLE7: dict[str, Cell] = {
    "haptr2": (93.85, 0.82), "rnn_fcl": (93.20, 0.89), "tsrep": (89.49, 0.49),
    "classification/tsrep_l512": (92.01, 0.41),
}

# Table 8: ablations, clusterability (no std published); "-": QCAT-6 has no varying length.
TABLE8: dict[str, dict[str, tuple[float, float, float]]] = {
    "manipulation": {
        "fixed_length": (0.65, 0.31, 1.26), "varying_length": (0.68, 0.30, 1.26),
        "overlapping_positive": (0.52, 0.20, 1.83), "train_negatives": (0.66, 0.31, 1.24),
        "no_nn": (0.63, 0.24, 1.51),
    },
    "wmr": {
        "fixed_length": (1.00, 0.70, 0.50), "varying_length": (1.00, 0.73, 0.50),
        "overlapping_positive": (0.85, 0.35, 1.26), "train_negatives": (1.00, 0.68, 0.53),
        "no_nn": (1.00, 0.67, 0.55),
    },
    "qcat6": {
        "fixed_length": (0.80, 0.41, 1.10),
        "overlapping_positive": (0.76, 0.19, 2.10), "train_negatives": (0.81, 0.43, 1.09),
        "no_nn": (0.79, 0.36, 1.17),
    },
}
# Table 8's "Training time (hrs)": the sum over the three datasets.
TABLE8_TOTAL_HOURS = {"fixed_length": 0.64, "varying_length": 0.95, "overlapping_positive": 0.71,
                      "train_negatives": 4.93, "no_nn": 0.71}


def _build() -> dict[tuple[str, str, str], tuple[Cell, str]]:
    """(paper dataset, row, metric) -> ((mean, std), table) in this project's units."""
    out: dict[tuple[str, str, str], tuple[Cell, str]] = {}
    for table, keys, numbers in (("Table 1", CLUSTER, TABLE1), ("Table 2", ANOMALY, TABLE2)):
        for dataset, rows in numbers.items():
            for row, cells in rows.items():
                for key, cell in zip(keys, cells, strict=True):
                    out[dataset, row, key] = (cell, table)
    for dataset, rows in TABLE3.items():
        for row, (m, s) in rows.items():
            out[dataset, row, "classify/cv10_acc"] = ((m / 100, s / 100), "Table 3")
    for dataset, hours in TABLE5.items():
        for row, h in hours.items():
            out[dataset, row, "train_time_s"] = ((h * 3600, None), "Table 5")
    for row, m in TABLE6.items():
        out["putany", row, "classify/acc"] = ((m / 100, None), "Table 6")
    for row, (m, s) in TABLE7.items():
        out["putany", row, "classify/cv10_acc"] = ((m / 100, s / 100), "Table 7")
    for dataset, rows in TABLE8.items():
        for row, cells in rows.items():
            for key, m in zip(CLUSTER, cells, strict=True):
                out[dataset, f"ablation/{row}", key] = ((m, None), "Table 8")
    return out


NUMBERS = _build()


def paper_dataset(dataset: str) -> str | None:
    """The paper's column for one of this project's dataset names, or None."""
    return PAPER_DATASET.get(dataset)


def lookup(dataset: str, row: str, metric: str) -> tuple[Cell, str] | None:
    """((mean, std or None), table) published for our `dataset` name, `row` and `metric`
    (fractions, seconds), or None when the paper has no such number. A varying-length
    variant (wmr_varying, ...) matches only Table 8's rows."""
    column = paper_dataset(dataset)
    if column is None or (dataset.endswith("_varying") and not row.startswith("ablation/")):
        return None  # the paper's method tables are on the fixed-length files
    hit = NUMBERS.get((column, row, metric))
    if hit is None and row in ALIASES:
        hit = NUMBERS.get((column, ALIASES[row], metric))
    return hit


def published_rows(dataset: str, metric: str) -> dict[str, tuple[Cell, str]]:
    """Every published row for our `dataset` name and `metric`: {row: ((mean, std), table)}."""
    column = paper_dataset(dataset)
    return {row: hit for (d, row, m), hit in NUMBERS.items() if d == column and m == metric}


def label(row: str) -> str:
    """The paper's name of a row."""
    return LABELS.get(row, row)
