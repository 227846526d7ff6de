"""The SVM classification protocol of T-Loss / TS2Vec / TS-Rep (paper Tables 3, 6, 7; REFERENCE.md §4)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from sklearn.base import clone
from sklearn.metrics import accuracy_score
from sklearn.model_selection import GridSearchCV, KFold, cross_val_score, train_test_split
from sklearn.svm import SVC

C_GRID = (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0, np.inf)
MAX_SAMPLES = 10_000


def _svc(C: float = np.inf) -> SVC:
    # max_iter as in the reference: bounds libsvm on data that is hard to separate.
    return SVC(C=C, kernel="rbf", gamma="scale", max_iter=10_000_000)


def fit_svm(z: np.ndarray, y: np.ndarray, n_jobs: int | None = None) -> tuple[SVC, dict]:
    """Fit an RBF SVC by the protocol; return (fitted SVC, info).

    Tiny data (N // n_classes < 5, as in the reference, or N < 50): C = inf directly, i.e. a
    hard margin (sklearn accepts np.inf). Otherwise GridSearchCV over C_GRID with 5 stratified
    folds (no shuffling), on a stratified subsample of MAX_SAMPLES (random_state 0) when N is
    larger; the best C is refit on that (sub)sample.

    info: {"path": "hard_margin" | "grid", "C": chosen C, "n_fit": samples used}.
    """
    z, y = np.asarray(z, dtype=np.float64), np.asarray(y)
    n, n_classes = len(y), len(np.unique(y))
    if n // n_classes < 5 or n < 50:
        return _svc(np.inf).fit(z, y), {"path": "hard_margin", "C": float(np.inf), "n_fit": n}
    if n > MAX_SAMPLES:
        z, _, y, _ = train_test_split(z, y, train_size=MAX_SAMPLES, random_state=0, stratify=y)
    grid = GridSearchCV(_svc(), {"C": list(C_GRID)}, cv=5, n_jobs=n_jobs).fit(z, y)
    best = grid.best_estimator_
    return best, {"path": "grid", "C": float(best.C), "n_fit": len(y)}


@dataclass
class ClassifyResult:
    """acc: test accuracy; predicted: (N_test,) labels; cv10_acc: None unless asked for."""

    acc: float
    predicted: np.ndarray
    info: dict = field(default_factory=dict)
    cv10_acc: float | None = None

    def metrics(self) -> dict[str, float]:
        out = {"classify/acc": self.acc}
        if self.cv10_acc is not None:
            out["classify/cv10_acc"] = self.cv10_acc
        return out


def cv10_accuracy(svm: SVC, z: np.ndarray, y: np.ndarray) -> float:
    """Mean accuracy of `svm`'s hyper-parameters (refit per fold) over KFold(10), no shuffling."""
    return float(cross_val_score(clone(svm), z, y, cv=KFold(n_splits=10)).mean())


def classify(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray, y_test: np.ndarray,
             cv10: bool = False, n_jobs: int | None = None) -> ClassifyResult:
    """Fit by `fit_svm` on train, score on test. cv10: also the reference's 10-fold protocol:
    the C chosen on train, KFold(10) over train + test stacked in that order."""
    svm, info = fit_svm(z_train, y_train, n_jobs=n_jobs)
    predicted = svm.predict(np.asarray(z_test, dtype=np.float64))
    result = ClassifyResult(acc=float(accuracy_score(y_test, predicted)), predicted=predicted,
                            info=info)
    if cv10:
        z_all = np.concatenate([z_train, z_test]).astype(np.float64)
        result.cv10_acc = cv10_accuracy(svm, z_all, np.concatenate([y_train, y_test]))
    return result
