"""The SVM classification protocol of T-Loss / TS2Vec / TS-Rep (paper Tables 3, 6, 7; REFERENCE.md §4)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import accuracy_score
from sklearn.model_selection import KFold, StratifiedKFold, cross_val_score, train_test_split
from sklearn.svm import SVC
from tqdm.auto import tqdm

from src.io.console import stage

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


# sklearn's words when libsvm's solution is not finite (SVC.fit raises ValueError with them)
NOT_FINITE = "dual coefficients or intercepts are not finite"


class UnfittableC(ValueError):
    """An SVC fit whose solution is not finite: for C = inf (no training error allowed) on
    representations where points of different classes (nearly) coincide, libsvm's dual
    coefficients grow without bound. sklearn's message blames large input values; the
    values need not be large."""


def _why_unfittable(C: float) -> str:
    return (f"C={C}: libsvm's solution is not finite (sklearn: '{NOT_FINITE}'; the values "
            "need not be large: a margin this hard cannot part points of different classes "
            "that nearly coincide)")


def _fit(svm: SVC | PrecomputedRBFSVC, z: np.ndarray, y: np.ndarray, **fit_args
         ) -> tuple[SVC | PrecomputedRBFSVC, bool]:
    """Fit quietly; return (svm, converged): libsvm stopped before max_iter. UnfittableC
    when the solution is not finite."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            svm.fit(z, y, **fit_args)
        except ValueError as e:
            if NOT_FINITE in str(e):
                raise UnfittableC(_why_unfittable(svm.C)) from None
            raise
    return svm, bool(np.all(svm.n_iter_ < svm.max_iter))


# One grid fit: (fold score, converged, None) or (nan, True, why) for an UnfittableC.
FoldResult = tuple[float, bool, str | None]


def _scored(fit: Callable[[], tuple[SVC, bool]], k_score, y_score) -> FoldResult:
    try:
        svm, converged = fit()
    except UnfittableC as e:
        return float("nan"), True, str(e)
    return float(svm.score(k_score, y_score)), converged, None


def _fold_score(C: float, max_iter: int, z, y, fit_idx, score_idx) -> FoldResult:
    return _scored(lambda: _fit(_svc(C, max_iter, "libsvm"), z[fit_idx], y[fit_idx]),
                   z[score_idx], y[score_idx])


def _kernel_score(C: float, max_iter: int, k_fit, y_fit, k_score, y_score) -> FoldResult:
    return _scored(lambda: _fit(SVC(C=C, kernel="precomputed", max_iter=max_iter), k_fit,
                                y_fit), k_score, y_score)


def _precomputed_scores(z, y, folds, d2, max_iter: int, n_jobs: int
                        ) -> list[FoldResult]:
    """The grid's FoldResult per (C, fold), in grid_search_c's order, from one
    distance matrix d2 (N, N): each fold's kernels are formed once and shared by its 10 C
    values, which run in `n_jobs` threads (libsvm releases the GIL)."""
    out: dict[tuple[int, int], tuple[float, bool]] = {}
    for j, (fit_idx, score_idx) in enumerate(tqdm(folds, desc="SVM grid", unit="fold",
                                                  disable=None, mininterval=1.0)):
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
                  ) -> tuple[float, list[float], list[float], dict[float, str]]:
    """GridSearchCV(SVC, C_GRID, cv=5) by hand: mean accuracy over StratifiedKFold(5) (no
    shuffling) per C; the best is the first C of the highest mean (GridSearchCV's choice).
    A C whose fit is not finite in some fold (UnfittableC) gets the mean NaN and is not
    chosen, as GridSearchCV's error_score=nan (the reference's setting) ranks it last.
    The 50 fits run in `n_jobs` joblib processes (kernel "libsvm") or threads (kernel
    "precomputed", from d2 (N, N), the squared distances of z, computed here if None).
    Returns (best C, mean score per C, the C values with at least one fit stopped at
    max_iter, {C: why} for the C values that could not be fitted). UnfittableC when no C
    of the grid can be fitted."""
    _svc(kernel=kernel)  # refuses an unknown kernel
    folds = list(StratifiedKFold(n_splits=5).split(z, y))
    jobs = [(c, f) for c in C_GRID for f in folds]
    with stage(f"SVM grid: {len(jobs)} fits ({len(folds)} folds x {len(C_GRID)} C) on "
               f"{len(y)} x {z.shape[1]} features, kernel {kernel}, {n_jobs} jobs"):
        if kernel == "precomputed":
            d2 = sq_distances(z, z) if d2 is None else d2
            out = _precomputed_scores(z, y, folds, d2, max_iter, n_jobs)
        else:
            out = Parallel(n_jobs=n_jobs)(delayed(_fold_score)(c, max_iter, z, y, *f)
                                          for c, f in jobs)
    means = [float(np.mean([s for (s, _, _), (c2, _f) in zip(out, jobs, strict=True)
                            if c2 == c])) for c in C_GRID]
    unconverged = sorted({c for (_, ok, _), (c, _f) in zip(out, jobs, strict=True) if not ok})
    failed: dict[float, str] = {}
    for c in C_GRID:
        whys = [w for (_, _, w), (c2, _f) in zip(out, jobs, strict=True) if c2 == c and w]
        if whys:
            failed[float(c)] = f"{whys[0]}, in {len(whys)} of {len(folds)} folds"
    if all(np.isnan(means)):
        raise UnfittableC(f"no C of the SVM grid can be fitted: {next(iter(failed.values()))}")
    return C_GRID[int(np.nanargmax(means))], means, unconverged, failed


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
    fit; empty when every fit converged), "failed_C": {str(C): why} for the grid's C values
    that could not be fitted (skipped; the grid chooses among the rest)}. UnfittableC (a
    ValueError) when the hard margin, or every C of the grid, cannot be fitted.
    """
    z, y = np.asarray(z, dtype=np.float64), np.asarray(y)
    n, n_classes = len(y), len(np.unique(y))
    if n // n_classes < 5 or n < 50:
        try:
            with stage(f"SVM: hard-margin fit (C = inf) on {n} series"):
                svm, ok = _fit(_svc(np.inf, max_iter, kernel), z, y)
        except UnfittableC as e:
            raise UnfittableC(f"the hard margin (C = inf, the protocol's fit for fewer than 5 "
                              f"series per class or 50 in all) cannot be fitted: {e}") from None
        return svm, {"path": "hard_margin", "C": float(np.inf), "n_fit": n,
                     "unconverged_C": [] if ok else [float(np.inf)], "failed_C": {}}
    if n > MAX_SAMPLES:
        z, _, y, _ = train_test_split(z, y, train_size=MAX_SAMPLES, random_state=0, stratify=y)
    d2 = sq_distances(z, z) if kernel == "precomputed" else None
    _, means, unconverged, failed = grid_search_c(z, y, max_iter, n_jobs or 1, kernel, d2)
    svm, best_c, ok = _refit_best(z, y, means, failed, max_iter, kernel, d2)
    unconverged = sorted(set(unconverged) | (set() if ok else {best_c}))
    return svm, {"path": "grid", "C": float(best_c), "n_fit": len(y),
                 "unconverged_C": [float(c) for c in unconverged],
                 "failed_C": {str(c): why for c, why in failed.items()}}


def _refit_best(z: np.ndarray, y: np.ndarray, means: list[float], failed: dict[float, str],
                max_iter: int, kernel: str, d2: np.ndarray | None
                ) -> tuple[SVC | PrecomputedRBFSVC, float, bool]:
    """Refit the best C of the grid (the first of the highest mean score) on all of z; if
    that fit is not finite, the next best (recorded in `failed`). (svm, C, converged)."""
    order = sorted((i for i, m in enumerate(means) if not np.isnan(m)),
                   key=lambda i: (-means[i], i))
    for i in order:
        c = C_GRID[i]
        try:
            with stage(f"SVM: final fit, C = {c}, on {len(y)} series"):
                svm, ok = _fit(_svc(c, max_iter, kernel), z, y,
                               **({} if d2 is None else {"d2": d2}))
        except UnfittableC as e:
            failed[float(c)] = f"{e}, in the final fit on all {len(y)} series"
            continue
        return svm, float(c), ok
    raise UnfittableC(f"no C of the SVM grid can be fitted: {next(iter(failed.values()))}")


@dataclass
class ClassifyResult:
    """acc: test accuracy; predicted: (N_test,) labels; cv10_acc: None unless asked for."""

    acc: float
    predicted: np.ndarray
    info: dict = field(default_factory=dict)
    cv10_acc: float | None = None

    def notes(self, max_iter: int = MAX_ITER) -> dict[str, str]:
        """{"classify/acc": caveat} for metrics.json metric_notes: the grid's C values that
        could not be fitted (skipped) and those that libsvm stopped at max_iter; {} if none."""
        parts = []
        failed = self.info.get("failed_C") or {}
        if failed:
            parts.append(f"SVM grid: C in [{', '.join(failed)}] skipped ("
                         + "; ".join(failed.values()) + f"); chosen among the rest: C "
                         f"{self.info['C']}")
        unconverged = self.info.get("unconverged_C") or []
        if unconverged:
            chosen = self.info["C"] in unconverged
            parts.append(f"libsvm stopped at max_iter={max_iter} without converging for C in "
                         f"{unconverged}; chosen C {self.info['C']}"
                         + (" (not converged: the accuracy depends on eval.svm_max_iter)"
                            if chosen else " (converged)"))
        return {"classify/acc": ". ".join(parts)} if parts else {}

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
        with stage(f"SVM: cv10 (10 fits on {len(z_all)} train + test series)"):
            result.cv10_acc = cv10_accuracy(svm, z_all, np.concatenate([y_train, y_test]))
    return result
