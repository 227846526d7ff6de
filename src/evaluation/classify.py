"""The SVM classification protocol of T-Loss / TS2Vec / TS-Rep (paper Tables 3, 6, 7; REFERENCE.md §4)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator, ClassifierMixin, clone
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
# How the RBF kernel values reach libsvm (eval.svm_kernel; null: KERNEL).
#   precomputed  the kernel matrix computed once by BLAS, shared by the grid's fits: the same
#                SVM problem, libsvm solves it to the same tolerance; 10-100x faster on wide
#                features (MiniRocket's 9,996), where libsvm spends its time on dot products.
#   libsvm       SVC(kernel="rbf"): libsvm computes each kernel value itself, as the reference.
KERNELS = ("precomputed", "libsvm")
KERNEL = "precomputed"


def sq_distances(a: np.ndarray, b: np.ndarray, centred: bool = False) -> np.ndarray:
    """Squared Euclidean distances (len(a), len(b)) of a (M, L) and b (N, L) by BLAS, as
    |a|^2 + |b|^2 - 2 a.b (libsvm's form) after shifting both by b's column means (distances
    do not change; features far from 0 do not cancel), clipped at 0 against rounding.
    centred: a and b are shifted already (no copies made)."""
    if not centred:
        shift = b.mean(axis=0)
        a, b = a - shift, b - shift
    d2 = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
    d2 -= 2.0 * (a @ b.T)
    return np.maximum(d2, 0.0, out=d2)


def rbf(d2: np.ndarray, gamma: float, in_place: bool = False) -> np.ndarray:
    """exp(-gamma * d2): in a new array (one temporary of d2's size, not two), or in d2."""
    k = np.multiply(d2, -gamma, out=d2 if in_place else None)
    return np.exp(k, out=k)


def scale_gamma(z: np.ndarray) -> float:
    """sklearn's gamma="scale" for fit data z (N, L): 1 / (L * z.var()), 1.0 if z.var() is 0."""
    var = float(z.var())
    return 1.0 / (z.shape[1] * var) if var != 0 else 1.0


class PrecomputedRBFSVC(ClassifierMixin, BaseEstimator):
    """SVC(C, kernel="rbf", gamma="scale", max_iter) fitted on its kernel matrix.

    fit(z (N, L), y (N,), d2=None): d2 (N, N), the squared distances of z if already known.
    predict(z (M, L)) -> (M,). Attributes as SVC's where the protocol reads them: C,
    max_iter, n_iter_, shape_fit_ (N, L), plus gamma_, svc_ (the precomputed SVC), shift_
    (L,) the fit data's column means and z_fit_ (N, L) the fit data minus them."""

    def __init__(self, C: float = np.inf, max_iter: int = MAX_ITER):
        self.C = C
        self.max_iter = max_iter

    def fit(self, z: np.ndarray, y: np.ndarray, d2: np.ndarray | None = None
            ) -> PrecomputedRBFSVC:
        z = np.asarray(z, dtype=np.float64)
        self.gamma_, self.shape_fit_ = scale_gamma(z), z.shape
        self.shift_ = z.mean(axis=0)
        self.z_fit_ = z - self.shift_  # centred once: predict's chunks reuse it
        d2 = sq_distances(self.z_fit_, self.z_fit_, centred=True) if d2 is None else d2
        self.svc_ = SVC(C=self.C, kernel="precomputed", max_iter=self.max_iter)
        self.svc_.fit(rbf(d2, self.gamma_), y)
        self.classes_, self.n_iter_ = self.svc_.classes_, self.svc_.n_iter_
        return self

    def kernel(self, z: np.ndarray) -> np.ndarray:
        """(M, N) RBF kernel values between z (M, L) and the fit data."""
        a = np.asarray(z, dtype=np.float64) - self.shift_
        return rbf(sq_distances(a, self.z_fit_, centred=True), self.gamma_, in_place=True)

    def predict(self, z: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """Labels (M,), kernels formed `chunk` rows at a time (memory: chunk x N floats)."""
        z = np.asarray(z, dtype=np.float64)
        parts = [self.svc_.predict(self.kernel(z[i:i + chunk])) for i in range(0, len(z), chunk)]
        return np.concatenate(parts) if parts else np.empty(0, dtype=self.classes_.dtype)


def _svc(C: float = np.inf, max_iter: int = MAX_ITER, kernel: str = KERNEL
         ) -> SVC | PrecomputedRBFSVC:
    if kernel not in KERNELS:
        raise ValueError(f"eval.svm_kernel={kernel!r}: expected one of {KERNELS}")
    if kernel == "precomputed":
        return PrecomputedRBFSVC(C=C, max_iter=max_iter)
    return SVC(C=C, kernel="rbf", gamma="scale", max_iter=max_iter)


def _fit(svm: SVC | PrecomputedRBFSVC, z: np.ndarray, y: np.ndarray, **fit_args
         ) -> tuple[SVC | PrecomputedRBFSVC, bool]:
    """Fit quietly; return (svm, converged): libsvm stopped before max_iter."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svm.fit(z, y, **fit_args)
    return svm, bool(np.all(svm.n_iter_ < svm.max_iter))


def _fold_score(C: float, max_iter: int, z, y, fit_idx, score_idx) -> tuple[float, bool]:
    svm, converged = _fit(_svc(C, max_iter, "libsvm"), z[fit_idx], y[fit_idx])
    return float(svm.score(z[score_idx], y[score_idx])), converged


def _kernel_score(C: float, max_iter: int, k_fit, y_fit, k_score, y_score
                  ) -> tuple[float, bool]:
    svm, converged = _fit(SVC(C=C, kernel="precomputed", max_iter=max_iter), k_fit, y_fit)
    return float(svm.score(k_score, y_score)), converged


def _precomputed_scores(z, y, folds, d2, max_iter: int, n_jobs: int
                        ) -> list[tuple[float, bool]]:
    """The grid's (score, converged) per (C, fold), in grid_search_c's order, from one
    distance matrix d2 (N, N): each fold's kernels are formed once and shared by its 10 C
    values, which run in `n_jobs` threads (libsvm releases the GIL)."""
    out: dict[tuple[int, int], tuple[float, bool]] = {}
    for j, (fit_idx, score_idx) in enumerate(folds):
        gamma = scale_gamma(z[fit_idx])
        k_fit = rbf(d2[np.ix_(fit_idx, fit_idx)], gamma, in_place=True)  # copies of d2's
        k_score = rbf(d2[np.ix_(score_idx, fit_idx)], gamma, in_place=True)
        res = Parallel(n_jobs=n_jobs, prefer="threads")(
            delayed(_kernel_score)(c, max_iter, k_fit, y[fit_idx], k_score, y[score_idx])
            for c in C_GRID)
        out.update({(i, j): r for i, r in enumerate(res)})
    return [out[i, j] for i in range(len(C_GRID)) for j in range(len(folds))]


def grid_search_c(z: np.ndarray, y: np.ndarray, max_iter: int = MAX_ITER, n_jobs: int = 1,
                  kernel: str = KERNEL, d2: np.ndarray | None = None
                  ) -> tuple[float, list[float], list[float]]:
    """GridSearchCV(SVC, C_GRID, cv=5) by hand: mean accuracy over StratifiedKFold(5) (no
    shuffling) per C; the best is the first C of the highest mean (GridSearchCV's choice).
    The 50 fits run in `n_jobs` joblib processes (kernel "libsvm") or threads (kernel
    "precomputed", from d2 (N, N), the squared distances of z, computed here if None).
    Returns (best C, mean score per C, the C values with at least one fit stopped at
    max_iter)."""
    _svc(kernel=kernel)  # refuses an unknown kernel
    folds = list(StratifiedKFold(n_splits=5).split(z, y))
    jobs = [(c, f) for c in C_GRID for f in folds]
    if kernel == "precomputed":
        d2 = sq_distances(z, z) if d2 is None else d2
        out = _precomputed_scores(z, y, folds, d2, max_iter, n_jobs)
    else:
        out = Parallel(n_jobs=n_jobs)(delayed(_fold_score)(c, max_iter, z, y, *f)
                                      for c, f in jobs)
    means = [float(np.mean([s for (s, _), (c2, _f) in zip(out, jobs, strict=True) if c2 == c]))
             for c in C_GRID]
    unconverged = sorted({c for (_, ok), (c, _f) in zip(out, jobs, strict=True) if not ok})
    return C_GRID[int(np.argmax(means))], means, unconverged


def fit_svm(z: np.ndarray, y: np.ndarray, n_jobs: int | None = None,
            max_iter: int = MAX_ITER, kernel: str = KERNEL
            ) -> tuple[SVC | PrecomputedRBFSVC, dict]:
    """Fit an RBF SVC by the protocol; return (fitted SVC, info). kernel: KERNELS (the
    fitted model predicts from features either way).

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
        svm, ok = _fit(_svc(np.inf, max_iter, kernel), z, y)
        return svm, {"path": "hard_margin", "C": float(np.inf), "n_fit": n,
                     "unconverged_C": [] if ok else [float(np.inf)]}
    if n > MAX_SAMPLES:
        z, _, y, _ = train_test_split(z, y, train_size=MAX_SAMPLES, random_state=0, stratify=y)
    d2 = sq_distances(z, z) if kernel == "precomputed" else None
    best_c, _, unconverged = grid_search_c(z, y, max_iter, n_jobs or 1, kernel, d2)
    svm, ok = _fit(_svc(best_c, max_iter, kernel), z, y, **({} if d2 is None else {"d2": d2}))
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


def cv10_accuracy(svm: SVC | PrecomputedRBFSVC, z: np.ndarray, y: np.ndarray) -> float:
    """Mean accuracy of `svm`'s hyper-parameters (refit per fold) over KFold(10), no shuffling."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return float(cross_val_score(clone(svm), z, y, cv=KFold(n_splits=10)).mean())


def classify(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray, y_test: np.ndarray,
             cv10: bool = False, n_jobs: int | None = None, max_iter: int = MAX_ITER,
             kernel: str = KERNEL) -> ClassifyResult:
    """Fit by `fit_svm` on train, score on test. cv10: also the reference's 10-fold protocol:
    the C chosen on train, KFold(10) over train + test stacked in that order."""
    svm, info = fit_svm(z_train, y_train, n_jobs=n_jobs, max_iter=max_iter, kernel=kernel)
    predicted = svm.predict(np.asarray(z_test, dtype=np.float64))
    result = ClassifyResult(acc=float(accuracy_score(y_test, predicted)), predicted=predicted,
                            info=info)
    if cv10:
        z_all = np.concatenate([z_train, z_test]).astype(np.float64)
        result.cv10_acc = cv10_accuracy(svm, z_all, np.concatenate([y_train, y_test]))
    return result
