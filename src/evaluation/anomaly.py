"""Anomaly detection on representations (paper Table 2, REFERENCE.md §4).

One class is nominal, every other class anomalous (the positive class). A OneClassSVM is fit on
the L2-normalised train representations of the nominal class; score = -score_samples (higher
is more anomalous).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.metrics import f1_score, roc_auc_score, roc_curve
from sklearn.preprocessing import normalize
from sklearn.svm import OneClassSVM

from src.data.series import DataError

# three_sigma_bounds lives with the stored detector (which holds the bounds); imported here
# for the callers of this module.
from src.evaluation.detector import Detector, three_sigma_bounds


@dataclass
class AnomalyResult:
    """Metrics and the per-sample arrays behind them (test set order).

    is_anomalous: (N_test,) bool ground truth (label != nominal).
    scores:       (N_test,) float anomaly scores.
    predicted:    (N_test,) bool 3-sigma decisions.
    bounds:       (low, high) = mean -/+ 3 std of the nominal train scores.
    fpr, tpr:     the ROC curve (every threshold, drop_intermediate=False).
    detector:     the fitted detector (src.evaluation.detector.Detector; None unless
                  detect_anomalies made this result), what a run folder stores.
    """

    f1: float
    auroc: float
    fpr95: float
    is_anomalous: np.ndarray
    scores: np.ndarray
    predicted: np.ndarray
    bounds: tuple[float, float]
    fpr: np.ndarray
    tpr: np.ndarray
    detector: Any = None

    def metrics(self) -> dict[str, float]:
        return {"anomaly/f1": self.f1, "anomaly/auroc": self.auroc, "anomaly/fpr95": self.fpr95}


def three_sigma_predict(train_scores: np.ndarray, test_scores: np.ndarray) -> np.ndarray:
    """(N_test,) bool: a test score strictly outside mean +- 3 std of the train scores is anomalous."""
    low, high = three_sigma_bounds(train_scores)
    test_scores = np.asarray(test_scores)
    return (test_scores < low) | (test_scores > high)


def fpr_at_tpr(fpr: np.ndarray, tpr: np.ndarray, level: float = 0.95) -> float:
    """FPR where the ROC curve first reaches TPR = level, interpolating linearly between the two
    ROC points around it. fpr, tpr: an ROC curve ordered by decreasing threshold.

    If a ROC point lies exactly at the level, its (smallest) FPR is returned. The reference
    implementation searches for TPR > level instead, which differs only when some points lie
    exactly at the level (it then returns the largest FPR among them).
    """
    fpr, tpr = np.asarray(fpr, dtype=float), np.asarray(tpr, dtype=float)
    hi = int(np.argmax(tpr >= level))  # first point at or above the level
    if tpr[hi] < level:
        raise ValueError(f"the ROC curve never reaches TPR {level}")
    if tpr[hi] == level or hi == 0:
        return float(fpr[hi])
    lo = hi - 1
    w = (level - tpr[lo]) / (tpr[hi] - tpr[lo])
    return float(fpr[lo] + w * (fpr[hi] - fpr[lo]))


def anomaly_metrics(is_anomalous: np.ndarray, scores: np.ndarray, train_scores: np.ndarray
                    ) -> AnomalyResult:
    """F1 of the 3-sigma rule, AUROC and FPR at 95 % TPR of given scores (positive = anomalous)."""
    is_anomalous = np.asarray(is_anomalous, dtype=bool)
    scores = np.asarray(scores, dtype=float)
    predicted = three_sigma_predict(train_scores, scores)
    fpr, tpr, _ = roc_curve(is_anomalous, scores, drop_intermediate=False)
    return AnomalyResult(
        f1=float(f1_score(is_anomalous, predicted, zero_division=0.0)),
        auroc=float(roc_auc_score(is_anomalous, scores)),
        fpr95=fpr_at_tpr(fpr, tpr, 0.95),
        is_anomalous=is_anomalous,
        scores=scores,
        predicted=predicted,
        bounds=three_sigma_bounds(train_scores),
        fpr=fpr,
        tpr=tpr,
    )


def detect_anomalies(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray,
                     y_test: np.ndarray, nominal: int) -> AnomalyResult:
    """OCSVM(rbf, gamma 'scale', nu 0.5) on the L2-normalised nominal train representations.

    z_train (N, L), y_train (N,), z_test (M, L), y_test (M,); nominal: class index.
    The OCSVM is deterministic (libsvm without shuffling), so no seed is needed.
    """
    y_train, y_test = np.asarray(y_train), np.asarray(y_test)
    nominal_train = np.asarray(z_train)[y_train == nominal]
    if len(nominal_train) < 2:
        raise DataError(f"anomaly detection: {len(nominal_train)} train samples of the nominal "
                        f"class {nominal}; need at least 2")
    is_anomalous = y_test != nominal
    if is_anomalous.all() or not is_anomalous.any():
        raise DataError(f"anomaly detection: the test set needs both nominal (class {nominal}) "
                        f"and anomalous samples; it has {int((~is_anomalous).sum())} nominal and "
                        f"{int(is_anomalous.sum())} anomalous")
    nominal_train = normalize(nominal_train.astype(np.float64))  # L2 per row
    ocsvm = OneClassSVM(kernel="rbf", gamma="scale", nu=0.5).fit(nominal_train)
    train_scores = -ocsvm.score_samples(nominal_train)
    scores = -ocsvm.score_samples(normalize(np.asarray(z_test, dtype=np.float64)))
    result = anomaly_metrics(is_anomalous, scores, train_scores)
    result.detector = Detector.from_ocsvm(ocsvm, train_scores, nominal_index=nominal)
    return result
