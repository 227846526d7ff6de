"""All downstream tasks of one method on one dataset, as the dataset's `eval` config enables them.

Flat metric keys (src/evaluation/metrics.py, the schema): cluster/{nmi,silhouette,dbi} (train
representations), cluster_test/* (test representations), anomaly/{f1,auroc,fpr95},
classify/acc, classify/cv10_acc. One function per task; evaluate_representations runs those
the eval config enables (EVAL_DEFAULTS fills the toggles a dataset leaves out).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.decomposition import PCA
from sklearn.metrics import accuracy_score
from sklearn.model_selection import KFold
from threadpoolctl import threadpool_limits

from src.data.series import SeriesSet, class_index, subset
from src.evaluation import plots
from src.evaluation.anomaly import detect_anomalies
from src.evaluation.classify import KERNEL, MAX_ITER, classify
from src.evaluation.metrics import ANOMALY_KEYS, CLASSIFY_KEY, CV10_KEY, eval_settings
from src.io.console import stage

log = logging.getLogger(__name__)

TSNE_PNG = "tsne.png"
ROC_PNG = "anomaly_roc.png"
CONFUSION_PNG = "confusion_matrix.png"


def evaluate_representations(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray,
                             y_test: np.ndarray, class_names: list[str], eval_cfg: Mapping,
                             seed: int, out_dir: str | Path | None = None, writer=None,
                             step: int = 0, cluster_dim: int | None = None,
                             skipped: dict[str, str] | None = None,
                             notes: dict[str, str] | None = None, svm_jobs: int = 1,
                             svm_max_iter: int = MAX_ITER, plots: bool = True,
                             svm_kernel: str = KERNEL, who: str | None = None,
                             detector_dir: str | Path | None = None) -> dict[str, float]:
    """Run clusterability (train and test), then anomaly detection and classification where
    eval_cfg enables them; return the flat metrics.

    z_train (N, L), y_train (N,), z_test (M, L), y_test (M,) int class indices.
    eval_cfg: {nominal_class: class name or None, classify: bool, cv10: bool}; a toggle left
    out takes its src.evaluation.metrics.EVAL_DEFAULTS value.
    out_dir: where to write tsne.png, anomaly_roc.png, confusion_matrix.png (None: no files).
    writer: a torch.utils.tensorboard.SummaryWriter for the figures and the embedding projector.
    cluster_dim: if set and z has more columns, clusterability runs on the first cluster_dim
    principal components (PCA fit on train, seeded) -- a full-covariance GMM on thousands of
    features (raw values, MiniRocket) is infeasible. The other tasks use z as it is.
    skipped: filled with {metric key: reason} for every enabled metric that could not be
    computed (too few samples, one test class, ...); such a metric is absent from the result,
    never NaN. Train clusterability fits one component per class present in train, test
    clusterability one per class of the dataset.
    notes: filled with {metric key: warning} for a metric computed with a caveat (SVM fits
    that libsvm stopped at svm_max_iter). svm_jobs: processes for the SVM grid's 50 fits.
    svm_kernel: how the RBF kernel reaches libsvm (src.evaluation.classify.KERNELS).
    plots: False skips the figures and the embedding projector (t-SNE is most of a small
    dataset's scoring time); the metrics are the same.
    who: the figures' title, "method · dataset · seed N" (src.evaluation.plots.who_line).
    detector_dir: where the fitted anomaly detector is stored (src.evaluation.detector, read
    by src.monitor); default out_dir, with plots or not; none without a nominal class.

    BLAS and OpenMP run single-threaded here: the matrices are small (L x L covariances), and
    on busy cores threads only add overhead (measured on 2 busy cores: GMM fits 16x, t-SNE 5x
    slower with 2 threads); one thread also makes the numbers independent of the machine.
    """
    out = _Outputs(Path(out_dir) if plots and out_dir is not None else None,
                   writer if plots else None, step, who,
                   {} if skipped is None else skipped, {} if notes is None else notes)
    ev = eval_settings(eval_cfg)
    y_train, y_test = np.asarray(y_train), np.asarray(y_test)
    z_train, z_test = np.asarray(z_train), np.asarray(z_test)
    with threadpool_limits(limits=1):
        metrics = _clusterability(z_train, y_train, z_test, y_test, len(class_names), seed,
                                  cluster_dim, out)
        if ev["nominal_class"] is not None:
            metrics.update(_anomaly(z_train, y_train, z_test, y_test, class_names,
                                    ev["nominal_class"], out, detector_dir or out_dir))
        if ev["classify"]:
            metrics.update(_classification(z_train, y_train, z_test, y_test, class_names,
                                           bool(ev["cv10"]), svm_jobs, svm_max_iter,
                                           svm_kernel, out))
        if out.drawing:
            _tsne_and_write(z_train, y_train, z_test, y_test, class_names, seed, out)
    return metrics


@dataclass
class _Outputs:
    """Where one scoring's figures go and what it reports beside the metrics: out_dir (the
    PNGs; None: none), writer (TensorBoard; None: none), its step, the figures' title
    (`who`), and the skipped ({key: reason}) and notes ({key: caveat}) it fills."""

    out_dir: Path | None
    writer: Any
    step: int
    who: str | None
    skipped: dict[str, str]
    notes: dict[str, str]
    figures: dict[str, tuple[str, object]] = field(default_factory=dict)

    @property
    def drawing(self) -> bool:
        return self.out_dir is not None or self.writer is not None


def _clusterability(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray,
                    y_test: np.ndarray, n_classes: int, seed: int, cluster_dim: int | None,
                    out: _Outputs) -> dict[str, float]:
    """cluster/* on train (one GMM component per class present in train) and cluster_test/*
    on test (one per class of the dataset), after the optional PCA to cluster_dim."""
    from src.evaluation.cluster import clusterability

    metrics: dict[str, float] = {}
    c_train, c_test = _reduce(z_train, z_test, cluster_dim, seed)
    for prefix, z, y, n_clusters in (
            ("cluster", c_train, y_train, len(np.unique(y_train))),
            ("cluster_test", c_test, y_test, n_classes)):
        with stage(f"scoring: {prefix} ({len(y)} series, {n_clusters} clusters)", log):
            scores, undefined = clusterability(z, y, n_clusters=n_clusters, seed=seed)
        metrics.update({f"{prefix}/{k}": v for k, v in scores.items()})
        out.skipped.update({f"{prefix}/{k}": v for k, v in undefined.items()})
    return metrics


def _anomaly(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray, y_test: np.ndarray,
             class_names: list[str], nominal: str, out: _Outputs,
             detector_dir: str | Path | None) -> dict[str, float]:
    """anomaly/* against the nominal class (src.evaluation.anomaly), its ROC figure, and the
    fitted detector stored in detector_dir (src.evaluation.detector; None: not stored)."""
    k = class_index(class_names, nominal, "eval.nominal_class")
    try:
        with stage(f"scoring: anomaly detection (nominal class {class_names[k]})", log):
            result = detect_anomalies(z_train, y_train, z_test, y_test, k)
    except ValueError as e:  # DataError too: one nominal class in test, too few samples
        _skip(out.skipped, ANOMALY_KEYS, e)
        return {}
    if detector_dir is not None:
        result.detector.nominal_class = str(class_names[k])
        result.detector.save(detector_dir)
    if out.drawing:
        out.figures["anomaly_roc"] = (ROC_PNG, plots.roc_figure(
            result.fpr, result.tpr, result.auroc, result.fpr95,
            title=f"Anomaly detection ROC (test), nominal class {class_names[k]}", who=out.who))
    return result.metrics()


def _classification(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray,
                    y_test: np.ndarray, class_names: list[str], cv10: bool, svm_jobs: int,
                    svm_max_iter: int, svm_kernel: str, out: _Outputs) -> dict[str, float]:
    """classify/acc (and classify/cv10_acc) of the RBF SVM protocol, its notes (skipped or
    unconverged C) and the confusion matrix."""
    try:
        with stage(f"scoring: classification ({len(y_train)} train, {len(y_test)} test "
                   "series)", log):
            result = classify(z_train, y_train, z_test, y_test, cv10=cv10, n_jobs=svm_jobs,
                              max_iter=svm_max_iter, kernel=svm_kernel)
    except ValueError as e:  # e.g. fewer series than folds
        _skip(out.skipped, [CLASSIFY_KEY] + ([CV10_KEY] if cv10 else []), e)
        return {}
    log.info("SVM: %s", result.info)
    for key, text in result.notes(svm_max_iter).items():  # skipped / unconverged C
        out.notes[key] = text
        log.warning("%s: %s", key, text)
    if out.drawing:
        out.figures["confusion_matrix"] = (CONFUSION_PNG, plots.confusion_figure(
            y_test, result.predicted, class_names, who=out.who))
    return result.metrics()


def _tsne_and_write(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray,
                    y_test: np.ndarray, class_names: list[str], seed: int,
                    out: _Outputs) -> None:
    """The t-SNE figure, then every figure to out_dir / the writer, and the embedding
    projector of the test representations."""
    try:
        with stage(f"scoring: t-SNE plot ({len(y_train) + len(y_test)} series)", log):
            out.figures["tsne"] = (TSNE_PNG, plots.tsne_figure(
                z_train, y_train, z_test, y_test, class_names, seed, who=out.who))
    except ValueError as e:  # t-SNE needs more samples than its perplexity
        log.warning("t-SNE plot skipped: %s", e)
    with stage(f"scoring: write {len(out.figures)} figures"
               + (" and the embedding projector" if out.writer is not None else ""), log):
        _emit(out.figures, out.out_dir, out.writer, out.step)
        if out.writer is not None:
            plots.log_embedding(out.writer, z_test, y_test, class_names, step=out.step)


def _skip(skipped: dict[str, str], keys, error: Exception) -> None:
    reason = str(error).splitlines()[0] if str(error) else type(error).__name__
    log.warning("%s skipped: %s", ", ".join(keys), reason)
    skipped.update(dict.fromkeys(keys, reason))


def evaluate_predictor(predictor, train: SeriesSet, test: SeriesSet, eval_cfg: Mapping,
                       out_dir: str | Path | None = None, writer=None, step: int = 0,
                       who: str | None = None) -> dict[str, float]:
    """Classification only, for a method that predicts labels without representations (DTWKNN).

    predictor: fitted on `train`; predict(SeriesSet) -> (N,), clone() -> an unfitted copy with
    fit(SeriesSet) -> self. cv10: a clone refit on each of KFold(10) (no shuffling) over
    train + test in that order. who: the confusion matrix's title (plots.who_line).
    """
    metrics: dict[str, float] = {}
    ev = eval_settings(eval_cfg)
    if not ev["classify"]:
        return metrics
    with stage(f"scoring: predict {len(test)} test series", log):
        predicted = predictor.predict(test)
    metrics[CLASSIFY_KEY] = float(accuracy_score(test.labels, predicted))
    if ev["cv10"]:
        both = SeriesSet(train.series + test.series, np.concatenate([train.labels, test.labels]),
                         train.class_names, source=f"{train.source} + {test.source}")
        scores = []
        with stage(f"scoring: cv10 (10 refits on {len(both)} series)", log):
            for fit_idx, score_idx in KFold(n_splits=10).split(np.arange(len(both))):
                fold = predictor.clone().fit(subset(both, fit_idx))
                part = subset(both, score_idx)
                scores.append(accuracy_score(part.labels, fold.predict(part)))
        metrics[CV10_KEY] = float(np.mean(scores))
    if out_dir is not None or writer is not None:
        fig = plots.confusion_figure(test.labels, predicted, test.class_names, who=who)
        _emit({"confusion_matrix": (CONFUSION_PNG, fig)}, out_dir, writer, step)
    return metrics


def _reduce(z_train: np.ndarray, z_test: np.ndarray, dim: int | None, seed: int
            ) -> tuple[np.ndarray, np.ndarray]:
    if dim is None or z_train.shape[1] <= dim:
        return z_train, z_test
    pca = PCA(n_components=min(dim, *z_train.shape), random_state=seed).fit(z_train)
    return pca.transform(z_train), pca.transform(z_test)


def _emit(figures: dict, out_dir, writer, step: int) -> None:
    for tag, (filename, fig) in figures.items():
        if out_dir is not None:
            plots.save_figure(fig, Path(out_dir) / filename)
        if writer is not None:
            plots.log_figure(writer, f"eval/{tag}", fig, step)
