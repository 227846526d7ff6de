"""Checks made before the first training step: a config or a dataset that cannot give a
complete run is refused with one line, instead of failing after (or deep inside) training.

check_config(cfg): the values of the run config (batch size, steps, seed, threads,
    checkpoint interval), the keys of choices() (a fixed set of values), the keys of
    every `_target_` node (each must be a parameter of its class) and the view sampler's
    own bounds (the sampler is built: its constructor is the one definition of them).
    check_data(cfg, splits): the labels against what the dataset's eval config asks for
    (nominal class, classes, unlabelled data); a warning when the crop fractions ask for
    crops under 1 step on the shortest series, which the sampler clamps to 1 (check_crops).
Both raise ConfigError (a DataError, so every entry point reports it as one line).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from src.data.series import ConfigError, DataError, Splits, resolve_class  # noqa: F401 (re-exported)
from src.evaluation.metrics import eval_settings
from src.models.kinds import is_learned


@dataclass(frozen=True)
class Range:
    """What a numeric config value accepts: an integer or any real, in [low, high] ((low, high]
    when open_low; high None = no upper bound); `why` ends the error message."""

    integer: bool
    low: float
    high: float | None = None
    open_low: bool = False
    why: str = ""
    allow_none: bool = False
    trained_only: bool = True  # checked only for models that Lightning trains

    def problem(self, value: Any) -> str | None:
        """Why value is refused (None when accepted), without the key: 'must be ...'."""
        if value is None and self.allow_none:
            return None
        real = isinstance(value, (int, float, np.integer, np.floating))
        if isinstance(value, bool) or not real or (
                self.integer and not isinstance(value, (int, np.integer))):
            return "must be an integer" if self.integer else "must be a number"
        if not math.isfinite(value):
            return "must be finite"
        if self.integer and self.high is None:
            return f"must be at least {self.low}" if value < self.low else None
        if (value <= self.low if self.open_low else value < self.low) or (
                self.high is not None and value > self.high):
            high = self.high if self.high is not None else "inf"
            return f"must lie in {'(' if self.open_low else '['}{self.low}, {high}]"
        return None


# Every numeric config value that check_config refuses out of range: the one place for these
# limits (src/api.py's TSRep arguments are checked against the same table).
_SIZE = "an encoder size"
_FRAC = "a fraction of the shortest series"
RANGES: dict[str, Range] = {
    "seed": Range(True, 0, why="the seed of every random draw", trained_only=False),
    "threads": Range(True, 1, why="torch intra-op threads; null: the cores free of other "
                     "processes (src.machine.threads)",
                     allow_none=True, trained_only=False),
    "dataset.eval_batch_size": Range(True, 1, why="series per encoding batch",
                                     trained_only=False),
    "eval.svm_jobs": Range(True, 1, why="processes for the SVM grid", allow_none=True,
                           trained_only=False),
    "eval.svm_max_iter": Range(True, 1, why="libsvm iterations per fit", allow_none=True,
                               trained_only=False),
    "dataset.batch_size": Range(True, 2, why="the triplet and contrastive losses draw their "
                                "negatives from the other series of a batch"),
    "trainer.max_steps": Range(True, 1, why="the number of optimisation steps"),
    "checkpoint.every_n_steps": Range(True, 0, why="0 saves only at the end"),
    "checkpoint.every_minutes": Range(False, 0, why="minutes of training between checkpoints; "
                                      "0: by steps only", allow_none=True),
    "model.optimizer.lr": Range(False, 0, open_low=True, why="the learning rate"),
    "model.bank.p": Range(False, 0, 1, why="the probability of the nearest-neighbour positive"),
    "model.bank.warmup_epochs": Range(True, 0, why="epochs before the NN positive",
                                      allow_none=True),
    "model.bank.warmup_steps": Range(True, 0, why="steps before the NN positive; null: "
                                     "warmup_epochs", allow_none=True),
    "model.bank.refresh_every_n_steps": Range(True, 1, why="steps between bank refreshes; "
                                              "null: at epoch ends", allow_none=True),
    **{f"model.encoder.{size}": Range(True, 1, why=_SIZE)
       for size in ("out_dim", "channels", "depth", "reduced_size", "kernel_size",
                    "hidden_dim", "hidden_size")},
    "model.encoder.negative_slope": Range(False, 0, why="the LeakyReLU slope"),
    # numbers only here: their bounds are the sampler's own (check_sampler builds it)
    "model.sampler.min_frac": Range(False, -math.inf, why=_FRAC),
    "model.sampler.max_frac": Range(False, -math.inf, why=_FRAC),
}
_ABSENT = object()


def choices() -> dict[str, tuple[str, ...]]:
    """{config key: the values it accepts}, from the modules that define them (imported
    late: src.systems imports Lightning)."""
    from src.evaluation.classify import KERNELS
    from src.models.bank import BANK_MODES, SEARCHES
    from src.systems.triplet import WARMUP_RULES

    return {"model.bank.mode": BANK_MODES, "model.bank.search": SEARCHES,
            "model.bank.warmup": WARMUP_RULES, "eval.svm_kernel": KERNELS}


def check_choices(cfg: DictConfig) -> None:
    """ConfigError for a key of choices() whose value (if the config has it and it is not
    null) is not one of its accepted values."""
    for key, accepted in choices().items():
        value = OmegaConf.select(cfg, key, default=None)
        if value is not None and value not in accepted:
            raise ConfigError(f"{key}={value!r}: expected one of {', '.join(accepted)}")


HYDRA_KEYS = ("_target_", "_partial_", "_convert_", "_recursive_", "_args_")


def _parameters(target: str) -> list[str] | None:
    """The keyword parameters of the class or function `target` names; None when it takes
    **kwargs or cannot be imported here (instantiate then reports it)."""
    import inspect

    from hydra.utils import get_object

    try:
        params = inspect.signature(get_object(target)).parameters.values()
    except Exception:  # an absent optional package, a builtin without a signature
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _target_nodes(node: Any, key: str) -> list[tuple[str, dict[str, Any]]]:
    """(dotted key, node) of every mapping with a `_target_` in a plain config tree."""
    if isinstance(node, list):
        return [t for i, v in enumerate(node) for t in _target_nodes(v, f"{key}[{i}]")]
    if not isinstance(node, dict):
        return []
    found = [(key, node)] if isinstance(node.get("_target_"), str) else []
    return found + [t for k, v in node.items()
                    for t in _target_nodes(v, f"{key}.{k}" if key else str(k))]


def check_keys(cfg: DictConfig) -> None:
    """ConfigError naming a key of a `_target_` node that its class or function does not take
    (`+model.encoder.foo=1`), with the keys it does take."""
    tree = OmegaConf.to_container(cfg, resolve=False)
    for key, node in _target_nodes(tree, ""):
        accepted = _parameters(node["_target_"])
        if accepted is None:
            continue
        unknown = [k for k in node if k not in accepted and k not in HYDRA_KEYS]
        if unknown:
            raise ConfigError(f"{key}.{unknown[0]}: not a parameter of {node['_target_']}; "
                              f"{key} takes {', '.join(accepted)}")


def check_sampler(cfg: DictConfig) -> None:
    """Build the model's view sampler (if it has one): ConfigError with the sampler's own
    message when its constructor refuses the values (the one definition of its bounds)."""
    from hydra.errors import InstantiationException

    from src.run.build import build_sampler

    try:
        build_sampler(cfg)
    except (InstantiationException, ValueError, TypeError) as e:
        while e.__cause__ is not None:
            e = e.__cause__
        node = cfg.model.sampler
        values = ", ".join(f"{k}={v!r}" for k, v in node.items()
                           if k not in HYDRA_KEYS and isinstance(v, (int, float, str)))
        raise ConfigError(f"model.sampler ({values}): {str(node._target_).rsplit('.', 1)[-1]} "
                          f"refuses it: {e}") from None


def trains(cfg: DictConfig) -> bool:
    """Whether the model is trained by Lightning (src.models.kinds: kind learned)."""
    return is_learned(cfg)


def check_key(cfg: DictConfig, key: str) -> None:
    """ConfigError when the value at key (if the config has it) is outside RANGES[key]."""
    limits = RANGES[key]
    value = OmegaConf.select(cfg, key, default=_ABSENT)
    problem = None if value is _ABSENT else limits.problem(value)
    if problem:
        raise ConfigError(f"{key}={value!r}: {problem} ({limits.why})")


def check_config(cfg: DictConfig) -> None:
    """Refuse config values that cannot give a run, before any data is read: every key of
    RANGES that the config has (the training keys only for trained models)."""
    trained = trains(cfg)
    for key, limits in RANGES.items():
        if trained or not limits.trained_only:
            check_key(cfg, key)
    check_choices(cfg)
    check_keys(cfg)
    if not trained:
        return
    sampler = cfg.model.get("sampler") or {}
    if sampler.get("min_frac") is not None and sampler.get("max_frac") is not None \
            and sampler.min_frac > sampler.max_frac:
        raise ConfigError(f"model.sampler.min_frac={sampler.min_frac} exceeds "
                          f"model.sampler.max_frac={sampler.max_frac}")
    check_sampler(cfg)


def crop_warning(sampler: Any, train: Any) -> str | None:
    """The warning for a TS-Rep sampler whose crop fractions, on the shortest series of
    `train` (a SeriesSet), ask for crops under 1 step, which the sampler clamps up to 1
    (its positive_length_range); None when they do not (or the sampler has no such range)."""
    bounds = getattr(sampler, "positive_length_range", None)
    if bounds is None or getattr(sampler, "positive", "adjacent") != "adjacent" or not len(train):
        return None
    i = int(np.argmin(train.lengths))
    m = int(train.lengths[i])
    asked = (int(sampler.min_frac * m), int(sampler.max_frac * m))
    if asked[0] >= 1:
        return None
    low, high = bounds(m)
    return (f"model.sampler.min_frac={sampler.min_frac}, max_frac={sampler.max_frac} on the "
            f"shortest train series {train.name(i)} ({m} steps) ask for crops of "
            f"{asked[0]}..{asked[1]} steps: batches holding it crop {low}..{high} step(s) "
            "(clamped to at least 1); raise model.sampler.min_frac for crops the fractions "
            "describe")


def check_crops(cfg: DictConfig, train: Any) -> None:
    """Warn (crop_warning) when the model's crop fractions clamp to 1 step on `train`."""
    from src.run.build import build_sampler

    if not trains(cfg):
        return
    message = crop_warning(build_sampler(cfg), train)
    if message:
        warnings.warn(message, stacklevel=2)


def check_data(cfg: DictConfig, splits: Splits) -> list[str]:
    """Refuse (ConfigError) labels that the enabled downstream tasks cannot use; warn about
    classes that only the test set has. Returns the notes to print: what will be skipped
    for unlabelled data."""
    train, test = splits.train, splits.test
    ev = eval_settings(cfg.dataset.get("eval"))
    if trains(cfg) and len(train) < 2:
        raise ConfigError(f"{train.source}: {len(train)} train series; training needs at least 2 "
                          "(negatives come from the other series of a batch)")
    check_crops(cfg, train)
    scored = bool(cfg.eval.after_train) or not trains(cfg)
    if train.labels is None or test.labels is None:
        if not scored:
            return []
        if ev.get("nominal_class") is not None:
            raise ConfigError(f"{train.source}: the data is unlabelled, so "
                              f"dataset.eval.nominal_class={ev['nominal_class']!r} cannot be used; "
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
        resolve_class(train, ev["nominal_class"])  # DataError listing the classes
    test_only = sorted(set(np.unique(test.labels).tolist()) - set(present.tolist()))
    if test_only:
        names = [train.class_names[i] for i in test_only]
        warnings.warn(f"{test.source}: classes {names} appear only in the test set; train "
                      f"clusterability uses the {present.size} train classes", stacklevel=2)
    return []


RESUME_ALLOWED = ("trainer.max_steps", "threads", "eval.after_train", "eval.svm_jobs",
                  "eval.svm_max_iter", "eval.svm_kernel", "eval.plots", "results", "results_root",
                  "checkpoint.every_n_steps", "checkpoint.every_minutes")


def resume_accepts() -> str:
    """What a `resume=true` command line may carry, in words (for its error messages)."""
    return (f"a resume may change only {', '.join(RESUME_ALLOWED)}; any other override must "
            "equal the run's saved value")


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
        check_key(cfg, "trainer.max_steps")
    return allowed
