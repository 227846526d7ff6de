"""TSRep: a scikit-learn transformer that trains a TS-Rep encoder on arrays and encodes series.

    from src import TSRep
    z = TSRep(max_steps=200).fit_transform(X)     # X (N, T, C) -> z (N, L)

Training goes through the real conf/ (composed with `dataset=npz`, the group for one's own
arrays) and the real SeriesDataModule, view sampler and TripletSystem, so every constructor
argument left None takes its config default; `TSRep().config()` shows the composed config.
"""

from __future__ import annotations

import copy
import functools
import os
import tempfile
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, TransformerMixin
from sklearn.utils.validation import check_is_fitted
from torch import nn

from src.data.series import SeriesSet, Splits, strip_trailing_nan
from src.data.standardise import standardise, to_float32
from src.io.paths import CONF
from src.models.bank import BANK_MODES
from src.run.config_checks import RANGES, ConfigError, check_crops, check_sampler

if TYPE_CHECKING:
    from src.models.streaming import StreamingEncoder

SAVE_FORMAT = "tsrep-api/1"

# Constructor argument -> the config key it sets (None: keep the config's value).
PARAMS: dict[str, str] = {
    "max_steps": "trainer.max_steps",
    "out_dim": "model.encoder.out_dim",
    "channels": "model.encoder.channels",
    "depth": "model.encoder.depth",
    "reduced_size": "model.encoder.reduced_size",
    "kernel_size": "model.encoder.kernel_size",
    "negative_slope": "model.encoder.negative_slope",
    "min_frac": "model.sampler.min_frac",
    "max_frac": "model.sampler.max_frac",
    "lr": "model.optimizer.lr",
    "nn_enabled": "model.bank.enabled",
    "nn_p": "model.bank.p",
    "nn_warmup_epochs": "model.bank.warmup_epochs",
    "bank_mode": "model.bank.mode",
    "batch_size": "dataset.batch_size",
    "eval_batch_size": "dataset.eval_batch_size",
    "standardise": "dataset.standardise",
    "seed": "seed",
    "threads": "threads",
    "accelerator": "trainer.accelerator",
}
_ABSENT = object()

# The arguments that are not numbers; every numeric one is checked against the range of the
# config key it sets (src/run/config_checks.py RANGES, the one place for those limits).
TYPES: dict[str, type] = {"nn_enabled": bool, "standardise": bool, "bank_mode": str,
                          "accelerator": str}
CHOICES = {"bank_mode": BANK_MODES}


def check_param(name: str, value: Any) -> None:
    """ValueError naming the TSRep argument when `value` is of the wrong type or range."""
    if name in TYPES:
        if not isinstance(value, TYPES[name]):
            raise ValueError(f"TSRep({name}={value!r}): expected {TYPES[name].__name__}")
        if name in CHOICES and value not in CHOICES[name]:
            raise ValueError(f"TSRep({name}={value!r}): choose one of {list(CHOICES[name])}")
        return
    limits = RANGES[PARAMS[name]]
    problem = limits.problem(value)
    if problem:
        raise ValueError(f"TSRep({name}={value!r}): {problem} ({limits.why})")


@functools.lru_cache(maxsize=16)
def _compose(overrides: tuple[str, ...]) -> DictConfig:
    """conf/config.yaml composed with overrides, outside of (and without disturbing) any
    Hydra app that is running."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.initialize import get_gh_backup, restore_gh_from_backup

    backup = get_gh_backup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))
    except Exception as e:  # Hydra raises several types for a bad override
        raise ValueError(f"cannot compose conf/ with overrides {list(overrides)}: {e}") from None
    finally:
        restore_gh_from_backup(backup)


def _plain(value: Any) -> Any:
    """numpy scalars -> Python scalars, tuples -> lists (what OmegaConf and torch.save take)."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


def _numeric(x: Any, name: str) -> np.ndarray:
    """x as a float32 (if it is float32) or float64 array: never cast down before the
    float64 standardisation, so 1e8 + N(0, 1) keeps its variance."""
    x = np.asarray(x)
    if np.iscomplexobj(x):
        raise ValueError(f"Complex data not supported: {name} has dtype {x.dtype}")
    text = _first_text(x)
    if text is not None:
        raise ValueError(f"{name} is not numeric: it holds text ({str(text)!r}, dtype {x.dtype}); "
                         "numbers written as text are refused, as by the npz loader: convert "
                         "them first (np.asarray(X, dtype=float))")
    try:
        return x.astype(np.float32 if x.dtype == np.float32 else np.float64, copy=False)
    except (TypeError, ValueError) as e:
        raise type(e)(f"{name} is not numeric (dtype {x.dtype}): {e}") from None


def _first_text(x: np.ndarray) -> str | bytes | None:
    """The first string of a text (or object) array, else None: numpy would parse "1.5"."""
    if x.dtype.kind in "US":
        return x.flat[0] if x.size else ""
    if x.dtype.kind == "O":
        return next((v for v in x.flat if isinstance(v, (str, bytes))), None)
    return None


def as_series_set(X: Any, source: str = "X", min_length: int = 1) -> SeriesSet:
    """Validate X into an unlabelled SeriesSet whose series are named X[0], X[1], ...

    X: a 3-D array (N, T, C), where a series ends before its trailing all-NaN steps; a 2-D
    array (N, T) of univariate series; or a list of (T_i, C) (or univariate (T_i,)) arrays.
    float32 stays float32, other dtypes become float64 (standardised in float64 later).
    ValueError (TypeError for sparse input) names the series, step and channel at fault:
    wrong rank, no series, NaN inside a series, inf, channel counts that differ.
    """
    import scipy.sparse

    if scipy.sparse.issparse(X):
        raise TypeError(f"{source}: sparse input is not supported; pass a dense array")
    shape_2d = None
    if isinstance(X, (list, tuple)):
        items = [_numeric(x, f"{source}[{i}]") for i, x in enumerate(X)]
        for i, x in enumerate(items):
            if x.ndim not in (1, 2):
                raise ValueError(f"{source}[{i}] has shape {x.shape}; each series must be "
                                 "a (T_i, C) array (or (T_i,) for a univariate one)")
        items = [x[:, None] if x.ndim == 1 else x for x in items]
    else:
        arr = _numeric(X, source)
        if arr.ndim == 3:
            items = list(arr)
        elif arr.ndim == 2:
            items, shape_2d = list(arr[:, :, None]), arr.shape
        else:
            raise ValueError(f"{source} has shape {arr.shape} ({arr.ndim}-D); expected a 3-D "
                             "array (N, T, C), a 2-D array (N, T) of univariate series, or a "
                             "list of (T_i, C) arrays. Reshape your data: one series x of "
                             "shape (T, C) is x[None]")
    if not items:
        raise ValueError(f"{source} holds no series: 0 sample(s)")
    if shape_2d is not None and shape_2d[1] < min_length:
        raise ValueError(f"{source} has {shape_2d[1]} feature(s) (shape={shape_2d}) while a "
                         f"minimum of {min_length} is required: a 2-D {source} holds "
                         f"{shape_2d[0]} univariate series of {shape_2d[1]} steps")
    series = []
    for i, x in enumerate(items):
        name = f"{source}[{i}]"
        x = strip_trailing_nan(x)
        if x.shape[0] == 0:
            raise ValueError(f"{name} has no valid step (empty, or NaN everywhere)")
        bad = ~np.isfinite(x)
        if bad.any():
            t, c = np.argwhere(bad)[0]
            raise ValueError(f"{name} holds {x[t, c]} at step {t}, channel {c}: NaN may only "
                             "pad the end of a series (all channels NaN), inf is refused")
        series.append(x)
    return SeriesSet(series, None, [], source=source, names=[f"{source}[{i}]"
                                                              for i in range(len(series))])


ENCODER_PACKAGE = "src.models."


def _targets(node: Any) -> list[Any]:
    """Every `_target_` value in a nested config of dicts and lists."""
    if isinstance(node, dict):
        found = [node["_target_"]] if "_target_" in node else []
        return found + [t for k, v in node.items() if k != "_target_" for t in _targets(v)]
    if isinstance(node, list):
        return [t for v in node for t in _targets(v)]
    return []


def _build_encoder(model_config: dict[str, Any], n_channels: int,
                   state: dict[str, torch.Tensor] | None = None) -> nn.Module:
    """The encoder of a (resolved) model config sized to n_channels, with weights `state`.

    Every `_target_` of the encoder config must name a class of src.models: a file read by
    TSRep.load passes safe loading with plain strings, and Hydra would call any callable it
    names (builtins.open, shutil.copyfile, ...)."""
    from hydra.utils import instantiate

    from src.run.load import CheckpointError

    bad = [t for t in _targets(model_config.get("encoder"))
           if not (isinstance(t, str) and t.startswith(ENCODER_PACKAGE))]
    if bad or not isinstance(model_config.get("encoder"), dict):
        raise CheckpointError(f"the saved encoder config names {bad[:3] or 'no encoder'}; only "
                              f"classes of {ENCODER_PACKAGE.rstrip('.')} are built: refused")
    encoder = instantiate(model_config["encoder"])(in_channels=n_channels)
    if state is not None:
        from src.run.load import encoder_mismatch

        problem = encoder_mismatch(model_config["encoder"], n_channels, state)
        if problem:
            raise CheckpointError(problem)
        encoder.load_state_dict(state)
    return encoder.eval()


class TSRep(ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator):
    """Self-supervised TS-Rep encoder as a scikit-learn transformer: X -> (N, out_dim).

    X is a 3-D array (N, T, C) (NaN end padding marks shorter series), a list of (T_i, C)
    arrays, or a 2-D array (N, T) of univariate series. fit(X) trains the encoder (y is
    ignored); transform(X) encodes, standardising with the statistics of the fit data.

    Every argument left None takes its default in conf/ (PARAMS says which key it sets):
    trainer.max_steps, model.encoder.* (out_dim, channels, depth, reduced_size, kernel_size,
    negative_slope), model.sampler.* (min_frac, max_frac), model.optimizer.lr,
    model.bank.* (nn_enabled, nn_p, nn_warmup_epochs, bank_mode), dataset.* (batch_size,
    eval_batch_size, standardise) of conf/dataset/npz.yaml, seed, threads,
    trainer.accelerator. `model` picks the model config (conf/model/<model>.yaml, e.g.
    "tloss"); `overrides` are further Hydra overrides ("model.bank.chunk_size=1024"),
    applied before the arguments; progress=False hides the training progress bar.

    Fitted attributes: encoder_ (nn.Module on the CPU, eval mode), mean_/std_ (C,) float64
    training statistics (None without standardisation), n_channels_in_, model_config_ (the resolved
    model config), eval_batch_size_.
    """

    def __init__(self, max_steps: int | None = None, out_dim: int | None = None,
                 channels: int | None = None, depth: int | None = None,
                 reduced_size: int | None = None, kernel_size: int | None = None,
                 negative_slope: float | None = None, min_frac: float | None = None,
                 max_frac: float | None = None, lr: float | None = None,
                 nn_enabled: bool | None = None, nn_p: float | None = None,
                 nn_warmup_epochs: int | None = None, bank_mode: str | None = None,
                 batch_size: int | None = None, eval_batch_size: int | None = None,
                 standardise: bool | None = None, seed: int | None = None,
                 threads: int | None = None, accelerator: str | None = None,
                 model: str | None = None, overrides: list[str] | tuple[str, ...] | None = None,
                 progress: bool | None = None):
        self.max_steps = max_steps
        self.out_dim = out_dim
        self.channels = channels
        self.depth = depth
        self.reduced_size = reduced_size
        self.kernel_size = kernel_size
        self.negative_slope = negative_slope
        self.min_frac = min_frac
        self.max_frac = max_frac
        self.lr = lr
        self.nn_enabled = nn_enabled
        self.nn_p = nn_p
        self.nn_warmup_epochs = nn_warmup_epochs
        self.bank_mode = bank_mode
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size
        self.standardise = standardise
        self.seed = seed
        self.threads = threads
        self.accelerator = accelerator
        self.model = model
        self.overrides = overrides
        self.progress = progress

    def config(self) -> DictConfig:
        """The composed training config with this estimator's arguments applied."""
        overrides = ["dataset=npz", "paths.output_dir=null"]
        if self.model is not None:
            overrides.append(f"model={self.model}")
        cfg = copy.deepcopy(_compose(tuple(overrides + list(self.overrides or []))))
        if cfg.model.get("encoder") is None:
            raise ValueError(f"model={cfg.model.name} has no encoder: TSRep trains the models "
                             "of conf/model/ with an encoder")
        for name, key in PARAMS.items():
            value = getattr(self, name)
            if value is None:
                continue
            check_param(name, value)
            if OmegaConf.select(cfg, key, default=_ABSENT) is _ABSENT:
                raise ValueError(f"TSRep({name}=...) sets {key}, which model="
                                 f"{cfg.model.name} does not have")
            OmegaConf.update(cfg, key, _plain(value), merge=False)
        low, high = cfg.model.get("sampler", {}).get("min_frac"), cfg.model.get(
            "sampler", {}).get("max_frac")
        if low is not None and high is not None and low > high:
            raise ValueError(f"TSRep(min_frac={low}, max_frac={high}): min_frac must not "
                             "exceed max_frac")
        try:
            check_sampler(cfg)  # the sampler's own bounds, as for src.train
        except ConfigError as e:
            given = ", ".join(f"{n}={getattr(self, n)!r}" for n in ("min_frac", "max_frac")
                              if getattr(self, n) is not None)
            raise ValueError(f"TSRep({given}): {e}") from None
        if self.progress is False:
            cfg.callbacks.progress = None
        return cfg

    def fit(self, X: Any, y: Any = None) -> TSRep:
        """Train the encoder on the series of X (y is ignored: self-supervised)."""
        from lightning.pytorch.callbacks import LearningRateMonitor

        from src.callbacks.clusterability import Clusterability
        from src.run.build import (
            build_callbacks,
            build_datamodule,
            build_sampler,
            build_system,
            fit,
            seed_run,
        )

        cfg = self.config()
        sampler = build_sampler(cfg)
        train = as_series_set(X, "X", min_length=getattr(sampler, "min_length", 1))
        if len(train) < 2:
            raise ValueError("TSRep.fit needs at least 2 series (the triplet loss draws "
                             "negatives from the batch); got 1 sample")
        check_crops(cfg, train)  # warns when the crop fractions clamp to 1 step
        with torch.random.fork_rng(devices=list(range(torch.cuda.device_count()))), \
                _keep_global_state():
            seed_run(cfg)
            dm = build_datamodule(cfg, loader=partial(Splits, train, train))
            try:
                system = build_system(cfg, dm)
            except ConfigError as e:  # a value no check above foresaw (src.run.build._built)
                raise ValueError(f"TSRep: cannot build model={cfg.model.name}: {e}") from None
            # Scoring needs labels and a run folder, the lr monitor a logger: both are left out.
            callbacks = build_callbacks(cfg, skip=(Clusterability, LearningRateMonitor))
            with tempfile.TemporaryDirectory() as tmp:
                fit(cfg, system, dm, list(callbacks.values()), logger=False, root_dir=tmp,
                    enable_checkpointing=False)
        self.encoder_ = system.encoder.cpu().eval()
        self.mean_, self.std_ = dm.mean, dm.std
        self.n_channels_in_ = train.n_channels
        self.model_config_ = OmegaConf.to_container(cfg.model, resolve=True)
        self.eval_batch_size_ = int(cfg.dataset.eval_batch_size)
        return self

    def encode(self, X: Any, per_timestep: bool = False, batch_size: int | None = None,
               progress: bool = False, device: str | torch.device | None = None
               ) -> np.ndarray | list[np.ndarray]:
        """Representations of X (as in fit, or a SeriesSet): (N, L) float32, or with
        per_timestep a list of N (T_i, L) arrays (for TS-Rep's causal encoder, step t
        represents the series cut at t)."""
        from src.models.represent import encode_series

        check_is_fitted(self)
        s = X if isinstance(X, SeriesSet) else as_series_set(X, "X")
        if s.n_channels != self.n_channels_in_:
            raise ValueError(f"{s.source} has {s.n_channels} channels; this TSRep was fitted "
                             f"on {self.n_channels_in_}")
        # float64 arithmetic, float32 result; unstandardised input is range-checked
        s = standardise(s, self.mean_, self.std_) if self.mean_ is not None else to_float32(s)
        device = torch.device(device or "cpu")
        try:
            return encode_series(self.encoder_.to(device), s, batch_size or self.eval_batch_size_,
                                 per_timestep=per_timestep, progress=progress, device=device)
        finally:
            self.encoder_.cpu()

    def stream(self, window: int | None = None) -> StreamingEncoder:
        """A stateful exact streaming encoder (src.models.streaming.StreamingEncoder): push(x (n, C))
        -> (n, L), row i the representation after sample i (window=None: of the series since
        the start, = encode([x], per_timestep=True); window=W: the max over the last W
        steps' features), reset(), state_bytes. Standardises with this TSRep's statistics."""
        from src.models.streaming import StreamingEncoder

        check_is_fitted(self)
        return StreamingEncoder.from_tsrep(self, window=window)

    def transform(self, X: Any) -> np.ndarray:
        """Instance representations (N, out_dim) float32 of the series of X."""
        return self.encode(X)

    @property
    def _n_features_out(self) -> int:
        return self.encoder_.out_dim

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "encoder_")

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.transformer_tags.preserves_dtype = ["float32"]  # the output is always float32
        return tags

    def _fitted_state(self) -> dict[str, Any]:
        return {"encoder": {k: v.detach().cpu().clone()
                            for k, v in self.encoder_.state_dict().items()},
                "mean": None if self.mean_ is None else torch.from_numpy(self.mean_),
                "std": None if self.std_ is None else torch.from_numpy(self.std_),
                "n_channels": self.n_channels_in_, "model_config": self.model_config_,
                "eval_batch_size": self.eval_batch_size_}

    def _set_fitted(self, state: dict[str, Any]) -> TSRep:
        self.encoder_ = _build_encoder(state["model_config"], state["n_channels"],
                                       state["encoder"])
        self.mean_ = None if state["mean"] is None else state["mean"].numpy().astype(np.float64)
        self.std_ = None if state["std"] is None else state["std"].numpy().astype(np.float64)
        self.n_channels_in_ = int(state["n_channels"])
        self.model_config_ = state["model_config"]
        self.eval_batch_size_ = int(state["eval_batch_size"])
        return self

    def __getstate__(self) -> dict[str, Any]:
        # Weight-normalised (parametrized) modules refuse pickling: keep their state_dict.
        state = dict(super().__getstate__())  # object.__getstate__ returns __dict__ itself
        if "encoder_" in state:
            fitted = self._fitted_state()
            for key in ("encoder_", "mean_", "std_", "n_channels_in_", "model_config_",
                        "eval_batch_size_"):
                state.pop(key)
            state["_fitted"] = fitted
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        fitted = state.pop("_fitted", None)
        super().__setstate__(state)
        if fitted is not None:
            self._set_fitted(fitted)

    def save(self, path: str | Path) -> Path:
        """Write the arguments and the fitted encoder to one file (torch.save, tensors and
        plain values only: TSRep.load reads it with weights_only=True)."""
        check_is_fitted(self)
        path = Path(path)
        _check_save_path(path)
        params = {k: _plain(v) for k, v in self.get_params(deep=False).items()}
        tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
        try:  # written aside, then renamed: a failed save leaves no half file at `path`
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:  # an OSError (not torch's RuntimeError) if it cannot
                torch.save({"format": SAVE_FORMAT, "params": params, **self._fitted_state()}, f)
            os.replace(tmp, path)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise OSError(e.errno, f"TSRep.save: cannot write {path} ({e.strerror or e})") \
                from None
        return path

    @classmethod
    def load(cls, path: str | Path) -> TSRep:
        """A fitted TSRep from a file written by save()."""
        from src.run.load import CheckpointError, read_checkpoint

        state = read_checkpoint(path)
        if state.get("format") != SAVE_FORMAT:
            raise ValueError(f"{path} is not a file written by TSRep.save")
        try:
            return cls(**state["params"])._set_fitted(state)
        except CheckpointError as e:
            raise CheckpointError(f"{path}: {e}") from None
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise CheckpointError(f"{path} is an incomplete or damaged TSRep.save file "
                                  f"({type(e).__name__}: {e})") from None

    @classmethod
    def from_run(cls, run_dir: str | Path, checkpoint: str | None = None) -> TSRep:
        """The fitted TSRep of a finished `src.train` run: its encoder weights, the training
        standardisation statistics saved in the checkpoint, and as `overrides` the run's
        command-line overrides (so fit() retrains with the run's settings). The training data
        is not read."""
        from src.run.layout import CHECKPOINT
        from src.run.load import load_encoder, load_overrides

        trained = load_encoder(run_dir, checkpoint or CHECKPOINT)
        model = cls(overrides=tuple(load_overrides(run_dir)))
        return model._set_fitted({
            "encoder": trained.state, "mean": trained.mean, "std": trained.std,
            "n_channels": trained.n_channels,
            "model_config": OmegaConf.to_container(trained.cfg.model, resolve=True),
            "eval_batch_size": trained.cfg.dataset.eval_batch_size})


def _check_save_path(path: Path) -> None:
    """ValueError naming the path when TSRep.save cannot write a file there: it is a folder,
    or a part of its folder is a regular file."""
    if path.is_dir():
        raise ValueError(f"TSRep.save({str(path)!r}): {path} is a folder; name a file in it, "
                         f"e.g. {path / 'tsrep.pt'}")
    blocker = next((p for p in path.parents if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise ValueError(f"TSRep.save({str(path)!r}): {blocker} is a file, not a folder")


class _keep_global_state:
    """Restore torch's thread count and Lightning's seed variables on exit (seed_everything
    and set_num_threads are global); the RNGs are restored by fork_rng and the rest here."""

    _ENV = ("PL_GLOBAL_SEED", "PL_SEED_WORKERS")

    def __enter__(self) -> None:
        import random

        self.threads = torch.get_num_threads()
        self.env = {k: os.environ.get(k) for k in self._ENV}
        self.py, self.np = random.getstate(), np.random.get_state()

    def __exit__(self, *exc: Any) -> None:
        import random

        torch.set_num_threads(self.threads)
        for k, v in self.env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        random.setstate(self.py)
        np.random.set_state(self.np)
