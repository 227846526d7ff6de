"""The SVM classification protocol of T-Loss / TS2Vec / TS-Rep (paper Tables 3, 6, 7; REFERENCE.md §4)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import accuracy_score
from sklearn.model_selection import KFold, StratifiedKFold, cross_val_score, train_test_split
from sklearn.svm import SVC

C_GRID = (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0, np.inf)
MAX_SAMPLES = 10_000
# libsvm iterations per fit. The reference's 10^7 lets one C = inf fit on data that is not
# separable (identical points, different labels) run ~100 s before it stops unconverged; at
# 10^6 it stops 10x sooner. Where such a fit is the grid's choice its accuracy depends on
# max_iter (UCI, raw values: 0.479 at 10^7, 0.471 at 10^6; docs/fidelity.md): metric_notes
# says so in metrics.json.
MAX_ITER = 1_000_000


def _svc(C: float = np.inf, max_iter: int = MAX_ITER) -> SVC:
    return SVC(C=C, kernel="rbf", gamma="scale", max_iter=max_iter)


def _fit(svm: SVC, z: np.ndarray, y: np.ndarray) -> tuple[SVC, bool]:
    """Fit quietly; return (svm, converged): libsvm stopped before max_iter."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svm.fit(z, y)
    return svm, bool(np.all(svm.n_iter_ < svm.max_iter))


def _fold_score(C: float, max_iter: int, z, y, fit_idx, score_idx) -> tuple[float, bool]:
    svm, converged = _fit(_svc(C, max_iter), z[fit_idx], y[fit_idx])
    return float(svm.score(z[score_idx], y[score_idx])), converged


def grid_search_c(z: np.ndarray, y: np.ndarray, max_iter: int = MAX_ITER, n_jobs: int = 1
                  ) -> tuple[float, list[float], list[float]]:
    """GridSearchCV(SVC, C_GRID, cv=5) by hand: mean accuracy over StratifiedKFold(5) (no
    shuffling) per C; the best is the first C of the highest mean (GridSearchCV's choice).
    The 50 fits run in `n_jobs` joblib processes. Returns (best C, mean score per C, the C
    values with at least one fit stopped at max_iter)."""
    folds = list(StratifiedKFold(n_splits=5).split(z, y))
    jobs = [(c, f) for c in C_GRID for f in folds]
    out = Parallel(n_jobs=n_jobs)(delayed(_fold_score)(c, max_iter, z, y, *f) for c, f in jobs)
    means = [float(np.mean([s for (s, _), (c2, _f) in zip(out, jobs, strict=True) if c2 == c]))
             for c in C_GRID]
    unconverged = sorted({c for (_, ok), (c, _f) in zip(out, jobs, strict=True) if not ok})
    return C_GRID[int(np.argmax(means))], means, unconverged


def fit_svm(z: np.ndarray, y: np.ndarray, n_jobs: int | None = None,
            max_iter: int = MAX_ITER) -> tuple[SVC, dict]:
    """Fit an RBF SVC by the protocol; return (fitted SVC, info).

    Tiny data (N // n_classes < 5, as in the reference, or N < 50): C = inf directly, i.e. a
    hard margin (sklearn accepts np.inf). Otherwise the grid over C_GRID with 5 stratified
    folds (no shuffling; `grid_search_c`), on a stratified subsample of MAX_SAMPLES
    (random_state 0) when N is larger; the best C is refit on that (sub)sample.

    info: {"path": "hard_margin" | "grid", "C": chosen C, "n_fit": samples used,
    "unconverged_C": the C values of fits libsvm stopped at max_iter (grid folds or the final
    fit; empty when every fit converged)}.
    """
    z, y = np.asarray(z, dtype=np.float64), np.asarray(y)
    n, n_classes = len(y), len(np.unique(y))
    if n // n_classes < 5 or n < 50:
        svm, ok = _fit(_svc(np.inf, max_iter), z, y)
        return svm, {"path": "hard_margin", "C": float(np.inf), "n_fit": n,
                     "unconverged_C": [] if ok else [float(np.inf)]}
    if n > MAX_SAMPLES:
        z, _, y, _ = train_test_split(z, y, train_size=MAX_SAMPLES, random_state=0, stratify=y)
    best_c, _, unconverged = grid_search_c(z, y, max_iter, n_jobs or 1)
    svm, ok = _fit(_svc(best_c, max_iter), z, y)
    unconverged = sorted(set(unconverged) | (set() if ok else {best_c}))
    return svm, {"path": "grid", "C": float(best_c), "n_fit": len(y),
                 "unconverged_C": [float(c) for c in unconverged]}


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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return float(cross_val_score(clone(svm), z, y, cv=KFold(n_splits=10)).mean())


def classify(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray, y_test: np.ndarray,
             cv10: bool = False, n_jobs: int | None = None, max_iter: int = MAX_ITER
             ) -> ClassifyResult:
    """Fit by `fit_svm` on train, score on test. cv10: also the reference's 10-fold protocol:
    the C chosen on train, KFold(10) over train + test stacked in that order."""
    svm, info = fit_svm(z_train, y_train, n_jobs=n_jobs, max_iter=max_iter)
    predicted = svm.predict(np.asarray(z_test, dtype=np.float64))
    result = ClassifyResult(acc=float(accuracy_score(y_test, predicted)), predicted=predicted,
                            info=info)
    if cv10:
        z_all = np.concatenate([z_train, z_test]).astype(np.float64)
        result.cv10_acc = cv10_accuracy(svm, z_all, np.concatenate([y_train, y_test]))
    return result
