"""Score runs on the downstream tasks their dataset config enables (the library side of
`python -m src.evaluate` and of the end of `python -m src.train`).

Encodes a run's train and test sets, runs clusterability (train and test), anomaly detection
and classification (src/evaluation/tasks.py), writes tsne.png / anomaly_roc.png /
confusion_matrix.png into the run folder, and merges the metrics into <run>/metrics.json
(atomically, with `skipped_metrics` for what could not be computed) and <run>/tb (scalars,
figures, the embedding projector).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from src.data.series import SeriesSet, Splits
from src.evaluation.extra_metrics import score_extra
from src.evaluation.metrics import BASE_KEYS, required_keys
from src.evaluation.plots import who_line
from src.evaluation.tasks import evaluate_predictor, evaluate_representations
from src.io.console import stage
from src.io.files import write_json_atomic
from src.models.kinds import FEATURIZER, LEARNED, PREDICTOR, is_learned, model_kind
from src.models.represent import encode_set
from src.run.build import build_datamodule
from src.run.layout import RunDir
from src.run.load import load_config, load_run, read_metrics

log = logging.getLogger(__name__)


def represent(representer: Any, s: SeriesSet, batch_size: int, kind: str = LEARNED
              ) -> np.ndarray:
    """(N, L) representations of s: a featurizer's transform (kind featurizer), else the
    `encoder` of a trained system, or an encoder itself (kind learned), through
    src.models.represent.encode_set."""
    if kind == FEATURIZER:
        return np.asarray(representer.transform(s))
    if kind != LEARNED:
        raise ValueError(f"a model of kind {kind!r} gives no representations")
    encoder = representer.encoder if isinstance(representer, L.LightningModule) else representer
    with stage(f"scoring: encode {len(s)} series of {s.source}", log):
        return encode_set(encoder, s, batch_size)


def evaluate_after_train(cfg: DictConfig, representer, splits: Splits, run_dir: str | Path
                         ) -> dict[str, Any]:
    """Score one run and merge the results into run_dir; return the merged metrics.json object.

    representer: a trained system (with `.encoder`), an encoder, a fitted featurizer with
    `transform`, or a fitted predictor with only `predict` (DTWKNN: classification only).
    splits: the datamodule's (standardised) splits. `model.cluster_dim`, if set, is passed to
    evaluate_representations (PCA before clusterability). The TensorBoard step is metrics.json's
    "steps" when present, else 0. metrics.json gets `eval_time_s` (encoding + every task) and
    `metric_notes` ({metric: caveat}, e.g. SVM fits stopped at `eval.svm_max_iter`).
    """
    from src.run.loggers import evaluation_writer

    run_dir = Path(run_dir)
    train, test = splits.train, splits.test
    metrics_path = RunDir(run_dir).metrics
    previous = read_metrics(metrics_path)  # before the work: a corrupt file fails at once
    step = int(previous.get("steps") or 0)
    eval_cfg = cfg.dataset.get("eval") or {}
    skipped: dict[str, str] = {}
    notes: dict[str, str] = {}
    metrics: dict[str, Any] = {}
    start = time.perf_counter()
    if train.labels is None or test.labels is None:
        reason = "unlabelled data: the downstream tasks need labels"
        skipped = dict.fromkeys(sorted(required_keys(cfg) - set(BASE_KEYS)), reason)
        print(f"{train.source}: {reason}; skipped {', '.join(skipped) or 'nothing'}",
              flush=True)
    else:
        log.info("scoring %s on %s: the tasks its dataset config enables", run_dir,
                 cfg.dataset.name)
        writer = evaluation_writer(cfg, run_dir)  # None without a TensorBoard logger
        who = who_line(cfg.model.get("name") or "model", cfg.dataset.name, int(cfg.seed))
        try:
            kind = model_kind(cfg)
            if kind == PREDICTOR:
                figures = svm_settings(cfg)["plots"]
                metrics = evaluate_predictor(representer, train, test, eval_cfg,
                                             out_dir=run_dir if figures else None,
                                             writer=writer if figures else None, step=step,
                                             who=who)
            else:
                batch = int(cfg.dataset.get("eval_batch_size") or cfg.dataset.batch_size)
                z_train = represent(representer, train, batch, kind)
                z_test = represent(representer, test, batch, kind)
                metrics = evaluate_representations(
                    z_train, train.labels, z_test, test.labels, train.class_names,
                    eval_cfg, seed=int(cfg.seed), out_dir=run_dir, writer=writer, step=step,
                    cluster_dim=cfg.model.get("cluster_dim"), skipped=skipped, notes=notes,
                    who=who, **svm_settings(cfg))
                metrics.update(score_extra(extra_metrics(cfg), z_train, train.labels, z_test,
                                           test.labels, train.class_names, skipped))
            # the cluster/* points extend the per-epoch curves of the Clusterability callback;
            # every other number reaches TensorBoard as a one-point final/<key>
            # (src.run.loggers.log_final), so Time Series opens on the curves
            for key, value in metrics.items() if writer is not None else ():
                if key.startswith("cluster/") and value is not None and np.isfinite(value):
                    writer.add_scalar(key, value, step)
        finally:
            if writer is not None:
                writer.close()
    metrics["eval_time_s"] = round(time.perf_counter() - start, 3)
    log.info("scoring: done in %.1f s", metrics["eval_time_s"])
    return merge_metrics(metrics_path, metrics, skipped, notes)


def extra_metrics(cfg: DictConfig) -> dict[str, Any]:
    """The functions of `eval.metrics` ({prefix: fn}; src.evaluation.extra_metrics)."""
    from hydra.utils import instantiate

    node = OmegaConf.select(cfg, "eval.metrics") or {}
    return {str(prefix): instantiate(fn) for prefix, fn in node.items()}


def svm_settings(cfg: DictConfig) -> dict[str, int | bool | str]:
    """The SVM grid's processes (`eval.svm_jobs`, null: `threads`, else torch's thread count),
    libsvm's `eval.svm_max_iter` (null: src.evaluation.classify.MAX_ITER), how the kernel
    reaches libsvm (`eval.svm_kernel`, null: src.evaluation.classify.KERNEL) and whether the
    figures are drawn (`eval.plots`, default true)."""
    from src.evaluation.classify import KERNEL, MAX_ITER

    ev = cfg.get("eval") or {}
    # null threads: the count src.machine.threads chose for this process (set before scoring)
    jobs = ev.get("svm_jobs") or cfg.get("threads") or torch.get_num_threads() or 1
    return {"svm_jobs": int(jobs), "svm_max_iter": int(ev.get("svm_max_iter") or MAX_ITER),
            "svm_kernel": str(ev.get("svm_kernel") or KERNEL),
            "plots": bool(ev.get("plots", True))}


def merge_metrics(path: Path, metrics: dict[str, Any], skipped: dict[str, str],
                  notes: dict[str, str] | None = None) -> dict[str, Any]:
    """Merge scores into metrics.json (atomically): `metrics` replace earlier values, and
    `skipped_metrics` maps every metric that could not be computed to its reason (a metric
    scored now leaves it; a metric skipped now leaves the scores). `metric_notes` holds the
    caveats of this scoring (replacing earlier ones). Returns the result."""
    current = read_metrics(path)
    current.pop("metric_notes", None)
    if notes:
        current["metric_notes"] = dict(sorted(notes.items()))
    reasons = {k: v for k, v in (current.get("skipped_metrics") or {}).items()
               if k not in metrics}
    reasons.update(skipped)
    updates = {k: v for k, v in metrics.items() if v is not None}
    reasons.update({k: "undefined" for k, v in metrics.items() if v is None})
    current = {k: v for k, v in current.items() if k not in reasons}
    current.update(updates)
    current["skipped_metrics"] = dict(sorted(reasons.items()))
    if not reasons:
        current.pop("skipped_metrics")
    write_json_atomic(path, current)
    return current


def evaluate_run(run_dir: str | Path, cfg: DictConfig | None = None, system=None,
                 datamodule=None) -> dict[str, Any]:
    """Score the run in run_dir; return its merged metrics.json object.

    Without cfg/system/datamodule, everything is loaded from the run folder (src.run.load.load_run).
    A featurizer or predictor model (src.models.kinds; `model.featurizer` in the config) is refit on the train set, which is
    deterministic, so a rerun gives the same numbers.
    """
    run_dir = Path(run_dir)
    if cfg is None:
        cfg = load_config(run_dir)
    if not is_learned(cfg):
        from hydra.utils import instantiate

        if datamodule is None:
            datamodule = build_datamodule(cfg)
        splits = Splits(datamodule.train_set, datamodule.test_set)
        with stage(f"scoring: fit the featurizer {cfg.model.get('name') or ''} on "
                   f"{len(splits.train)} train series", log):
            representer = instantiate(cfg.model.featurizer).fit(splits.train)
    elif system is None or datamodule is None:
        _, representer, datamodule = load_run(run_dir)  # cfg keeps the caller's overrides
        splits = Splits(datamodule.train_set, datamodule.test_set)
    else:
        splits, representer = Splits(datamodule.train_set, datamodule.test_set), system
    return evaluate_after_train(cfg, representer, splits, run_dir)
