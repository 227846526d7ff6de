"""Checks made before the first training step: a config or a dataset that cannot give a
complete run is refused with one line, instead of failing after (or deep inside) training.

check_config(cfg): the values of the run config (batch size, steps, seed, threads,
    checkpoint interval). check_data(cfg, splits): the labels against what the dataset's
    eval config asks for (nominal class, classes, unlabelled data).
Both raise ConfigError (a DataError, so every entry point reports it as one line).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from src.data.series import DataError, Splits, resolve_class
from src.kinds import is_learned


class ConfigError(DataError):
    """A config value that cannot give a run; the message names the key and the value."""


def _int(cfg: DictConfig, key: str, minimum: int, why: str, allow_none: bool = False) -> None:
    value = OmegaConf.select(cfg, key, default=None)
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}={value!r}: must be an integer ({why})")
    if value < minimum:
        raise ConfigError(f"{key}={value}: must be at least {minimum} ({why})")


def _real(cfg: DictConfig, key: str, low: float, high: float | None, why: str,
          open_low: bool = False) -> None:
    """ConfigError unless the value at key (when the config has it) is a number in range."""
    value = OmegaConf.select(cfg, key, default=None)
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}={value!r}: must be a number ({why})")
    if (value <= low if open_low else value < low) or (high is not None and value > high):
        bounds = f"{'(' if open_low else '['}{low}, {high if high is not None else 'inf'}]"
        raise ConfigError(f"{key}={value}: must lie in {bounds} ({why})")


# Encoder sizes that must be positive integers, where a model's encoder has them.
ENCODER_SIZES = ("out_dim", "channels", "depth", "reduced_size", "kernel_size", "hidden_dim",
                 "hidden_size")


def trains(cfg: DictConfig) -> bool:
    """Whether the model is trained by Lightning (src.kinds: kind learned)."""
    return is_learned(cfg)


def check_config(cfg: DictConfig) -> None:
    """Refuse config values that cannot give a run, before any data is read."""
    _int(cfg, "seed", 0, "the seed of every random draw")
    _int(cfg, "threads", 1, "torch intra-op threads; null keeps torch's default",
         allow_none=True)
    _int(cfg, "dataset.eval_batch_size", 1, "series per encoding batch")
    _int(cfg, "eval.svm_jobs", 1, "processes for the SVM grid", allow_none=True)
    _int(cfg, "eval.svm_max_iter", 1, "libsvm iterations per fit", allow_none=True)
    if not trains(cfg):
        return
    _int(cfg, "dataset.batch_size", 2, "the triplet and contrastive losses draw their "
         "negatives from the other series of a batch")
    _int(cfg, "trainer.max_steps", 1, "the number of optimisation steps")
    _int(cfg, "checkpoint.every_n_steps", 0, "0 saves only at the end")
    _real(cfg, "model.optimizer.lr", 0, None, "the learning rate", open_low=True)
    _real(cfg, "model.bank.p", 0, 1, "the probability of the nearest-neighbour positive")
    _int(cfg, "model.bank.warmup_epochs", 0, "epochs before the NN positive", allow_none=True)
    _int(cfg, "model.bank.warmup_steps", 0, "steps before the NN positive; null: warmup_epochs",
         allow_none=True)
    _int(cfg, "model.bank.refresh_every_n_steps", 1, "steps between bank refreshes; null: at "
         "epoch ends", allow_none=True)
    encoder = cfg.model.get("encoder") or {}
    for size in ENCODER_SIZES:
        if size in encoder:
            _int(cfg, f"model.encoder.{size}", 1, "an encoder size")
    sampler = cfg.model.get("sampler") or {}
    for key in ("min_frac", "max_frac"):
        _real(cfg, f"model.sampler.{key}", 0, 1, "a fraction of the shortest series",
              open_low=True)
    if sampler.get("min_frac") is not None and sampler.get("max_frac") is not None \
            and sampler.min_frac > sampler.max_frac:
        raise ConfigError(f"model.sampler.min_frac={sampler.min_frac} exceeds "
                          f"model.sampler.max_frac={sampler.max_frac}")


def check_data(cfg: DictConfig, splits: Splits) -> list[str]:
    """Refuse (ConfigError) labels that the enabled downstream tasks cannot use; warn about
    classes that only the test set has. Returns the notes to print: what will be skipped
    for unlabelled data."""
    train, test = splits.train, splits.test
    ev = cfg.dataset.eval
    if trains(cfg) and len(train) < 2:
        raise ConfigError(f"{train.source}: {len(train)} train series; training needs at least 2 "
                          "(negatives come from the other series of a batch)")
    scored = bool(cfg.eval.after_train) or not trains(cfg)
    if train.labels is None or test.labels is None:
        if not scored:
            return []
        if ev.get("nominal_class") is not None:
            raise ConfigError(f"{train.source}: the data is unlabelled, so "
                              f"dataset.eval.nominal_class={ev.nominal_class!r} cannot be used; "
                              "set dataset.eval.nominal_class=null")
        if not trains(cfg):
            raise ConfigError(f"{train.source}: model={cfg.model.name} is scored on labelled data "
                              "only; the data is unlabelled")
        return [f"{train.source}: unlabelled data: clusterability, anomaly detection and "
                "classification need labels and are skipped (listed in metrics.json "
                "skipped_metrics); src.encode works on the run"]
    if not scored:
        return []
    present = np.unique(train.labels)
    if present.size < 2:
        raise ConfigError(
            f"{train.source}: the train set holds one class ({train.class_names[present[0]]!r}); "
            "clusterability, anomaly detection and classification need two or more. To train "
            "on it anyway, set dataset.labels=null (or eval.after_train=false)")
    if ev.get("nominal_class") is not None:
        resolve_class(train, ev.nominal_class)  # DataError listing the classes
    test_only = sorted(set(np.unique(test.labels).tolist()) - set(present.tolist()))
    if test_only:
        names = [train.class_names[i] for i in test_only]
        warnings.warn(f"{test.source}: classes {names} appear only in the test set; train "
                      f"clusterability uses the {present.size} train classes", stacklevel=2)
    return []


RESUME_ALLOWED = ("trainer.max_steps", "threads", "eval.after_train", "eval.svm_jobs",
                  "eval.svm_max_iter", "eval.plots", "results", "results_root")


def as_plain(value: Any) -> Any:
    """A config node as plain containers (interpolations kept), any other value as it is."""
    return OmegaConf.to_container(value, resolve=False) if OmegaConf.is_config(value) else value


def resume_overrides(given: list[str], cfg: DictConfig, saved: DictConfig) -> dict[str, Any]:
    """For `resume=true`: the command-line overrides that may change (RESUME_ALLOWED), as
    {key: new value}; ConfigError listing every other override whose value differs from the
    saved run config (they would be silently ignored, the saved config wins)."""
    allowed: dict[str, Any] = {}
    ignored = []
    for override in given:
        key = override.split("=", 1)[0].lstrip("+~")
        if key in ("resume", "overwrite") or key.startswith(("hydra", "paths")):
            continue
        new = OmegaConf.select(cfg, key, default=None)
        old = OmegaConf.select(saved, key, default=None)
        if as_plain(new) == as_plain(old):
            continue
        if key in RESUME_ALLOWED:
            allowed[key] = new
        else:
            ignored.append(f"{key} ({as_plain(old)!r} in the run, {as_plain(new)!r} given)"
                           if not OmegaConf.is_config(new) else key)
    if ignored:
        raise ConfigError(f"resume=true continues the run with its saved config; these overrides "
                          f"would change it and are refused: {', '.join(ignored)}. Only "
                          f"{', '.join(RESUME_ALLOWED)} may change on resume; start a new run "
                          "(another hydra.run.dir) for the rest")
    if "trainer.max_steps" in allowed:
        _int(cfg, "trainer.max_steps", 1, "the number of optimisation steps")
    return allowed
