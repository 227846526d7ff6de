"""Reload a finished run: its config, data and trained system."""

from __future__ import annotations

import json
import pickle
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from src.data.datamodule import SeriesDataModule
from src.run.build import build_datamodule, build_system
from src.run.layout import CHECKPOINT, RunDir


class RunError(FileNotFoundError):
    """A run folder lacks what is needed to reload it."""


class CheckpointError(RunError):
    """A checkpoint file that cannot be read: truncated, corrupt, or refused by safe loading."""


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The contents of a checkpoint (or TSRep.save) file, read with weights_only=True.

    Only tensors and plain containers are accepted, whatever TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD
    says (an explicit weights_only=True wins over it): no code runs while loading. Raises
    RunError when the file is absent, CheckpointError (one line naming the file) when it is
    truncated or corrupt, or holds objects that safe loading refuses.
    """
    path = Path(path)
    if not path.is_file():
        raise RunError(f"{path} not found: no such checkpoint")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's notes on pickle protocols and on the env
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        lines = [line.strip() for line in str(e).splitlines() if line.strip()]
        detail = next((line for line in lines if "GLOBAL" in line or "Unsupported" in line),
                      "it holds objects other than tensors and containers")
        raise CheckpointError(f"{path} is not a plain checkpoint and was refused by safe "
                              f"loading ({detail.rstrip('.')[:200]}); load only checkpoints "
                              "written by this framework") from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile, KeyError) as e:
        first = str(e).split(". ")[0].splitlines()[0][:160] if str(e) else "empty file"
        raise CheckpointError(f"{path} is truncated or corrupt, not a readable checkpoint "
                              f"({type(e).__name__}: {first})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} holds a {type(state).__name__}, not a checkpoint "
                              "dictionary")
    return state


def load_config(run_dir: str | Path) -> DictConfig:
    """The config a run was trained with (RunDir.config: run_config.yaml, else .hydra/)."""
    path = RunDir(run_dir).config
    if not path.exists():
        raise RunError(f"{path} not found: is {run_dir} a run folder of src.train?")
    try:
        return OmegaConf.load(path)
    except Exception as e:  # YAML and OmegaConf raise several types
        raise RunError(f"{path} is not a readable config ({type(e).__name__}: "
                       f"{str(e).splitlines()[0] if str(e) else ''})") from None


def read_metrics(path: str | Path) -> dict[str, Any]:
    """A run's metrics.json ({} when absent); RunError naming the file when it is not a
    JSON object (a truncated file is never silently replaced)."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        metrics = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RunError(f"{path} is not valid JSON ({e}); move it away to score the run "
                       "anew") from None
    if not isinstance(metrics, dict):
        raise RunError(f"{path} holds a {type(metrics).__name__}, not a JSON object")
    return metrics


def read_run_checkpoint(run_dir: str | Path, checkpoint: str = CHECKPOINT) -> dict[str, Any]:
    """The checkpoint <run_dir>/checkpoints/<checkpoint> of a src.train run (read_checkpoint),
    with its state_dict; RunError / CheckpointError naming the file otherwise."""
    path = RunDir(run_dir).checkpoint_file(checkpoint)
    if not path.exists():
        raise RunError(f"{path} not found: the run did not finish a checkpoint")
    ckpt = read_checkpoint(path)
    if "state_dict" not in ckpt:
        raise CheckpointError(f"{path} holds no state_dict: not a checkpoint of src.train")
    return ckpt


def _shapes(module: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def _build(encoder_cfg: dict[str, Any], n_channels: int) -> torch.nn.Module:
    from hydra.utils import instantiate

    return instantiate(encoder_cfg)(in_channels=n_channels)


def _size_keys(encoder_cfg: dict[str, Any]) -> list[str]:
    return [k for k, v in encoder_cfg.items()
            if isinstance(v, int) and not isinstance(v, bool) and not k.startswith("_")]


def checkpoint_sizes(encoder_cfg: dict[str, Any], n_channels: int,
                     state: dict[str, torch.Tensor], search: int = 256) -> dict[str, int]:
    """The encoder sizes (integer keys of encoder_cfg, and in_channels) that the weights
    `state` were trained with, where their shapes tell. A size that sets a tensor dimension
    (channels, out_dim, kernel_size) is read from a dimension that equals it in an encoder of
    the run's config and follows it when it changes; then one that sets the number of
    weights (depth) is found by building encoders of those sizes and depth 1..search until
    the weight names match."""
    run = {**encoder_cfg, "in_channels": n_channels}
    base = _shapes(_build(encoder_cfg, n_channels))
    want = {k: tuple(v.shape) for k, v in state.items()}
    found: dict[str, int] = {}
    structural = []
    for key in [*_size_keys(encoder_cfg), "in_channels"]:
        value = run[key]
        try:
            probe = _shapes(_built_from({**run, key: value + 1}))
        except Exception:  # a size whose neighbour is not a valid encoder
            continue
        if probe.keys() != base.keys():  # the size sets the number of weights
            structural.append(key)
            continue
        for name, shape in base.items():
            dims = [d for d, (a, b) in enumerate(zip(shape, probe[name], strict=True))
                    if a == value and b == value + 1]
            if dims and name in want and len(want[name]) == len(shape):
                found[key] = want[name][dims[0]]
                break
    sized = {**run, **found}
    for key in structural:
        for v in range(1, search + 1):
            if set(_shapes(_built_from({**sized, key: v}))) == set(want):
                found[key] = v
                break
    return found


def _built_from(sizes: dict[str, Any]) -> torch.nn.Module:
    """_build of an encoder config whose in_channels is one of its keys."""
    return _build({k: v for k, v in sizes.items() if k != "in_channels"}, sizes["in_channels"])


def encoder_mismatch(encoder_cfg: dict[str, Any], n_channels: int,
                     state: dict[str, torch.Tensor]) -> str | None:
    """Why the encoder weights `state` do not fit an encoder built from encoder_cfg (the
    resolved model.encoder config) for n_channels inputs, in one line naming the sizes that
    differ (run config vs checkpoint) and the weights; None when they fit."""
    model = _shapes(_build(encoder_cfg, n_channels))
    given = {k: tuple(v.shape) for k, v in state.items()}
    differ = [k for k in model if k in given and model[k] != given[k]]
    missing, extra = sorted(set(model) - set(given)), sorted(set(given) - set(model))
    if not (differ or missing or extra):
        return None
    sizes = checkpoint_sizes(encoder_cfg, n_channels, state)
    run = {**encoder_cfg, "in_channels": n_channels}
    changed = [f"{k} {run[k]} in the run config, {v} in the checkpoint"
               for k, v in sizes.items() if v != run[k]]
    keys = []
    if differ:
        keys.append(f"{len(differ)} weights differ in shape, e.g. {differ[0]}: "
                    f"{list(given[differ[0]])} in the checkpoint, {list(model[differ[0]])} "
                    "for the run config")
    if missing:
        keys.append(f"{len(missing)} missing, e.g. {missing[0]}")
    if extra:
        keys.append(f"{len(extra)} unexpected, e.g. {extra[0]}")
    return (f"the encoder weights do not fit the run's model.encoder config "
            f"({'; '.join(changed) or 'sizes not recognised'}): {'; '.join(keys)}. The "
            "checkpoint comes from a run of another encoder size: use its own run folder "
            "(or restore the run config it was trained with)")


def check_encoder_fits(cfg: DictConfig, n_channels: int, state: dict[str, torch.Tensor],
                       path: str | Path) -> None:
    """CheckpointError naming `path` when the encoder weights of a checkpoint (state, without
    the "encoder." prefix) do not fit the encoder of cfg (encoder_mismatch)."""
    encoder_cfg = OmegaConf.to_container(cfg.model.encoder, resolve=True)
    problem = encoder_mismatch(encoder_cfg, n_channels, state)
    if problem:
        raise CheckpointError(f"{path}: {problem}")


def load_overrides(run_dir: str | Path) -> list[str]:
    """The command-line overrides a run was launched with (.hydra/overrides.yaml), without
    Hydra's own keys; [] when the run has none (in-process runs)."""
    path = RunDir(run_dir).overrides
    return [str(o) for o in (OmegaConf.load(path) if path.exists() else [])
            if not str(o).lstrip("+~").startswith("hydra")]


@dataclass
class TrainedEncoder:
    """What a run's checkpoint holds for encoding new data, without its training data.

    cfg: the run config; state: the encoder's state_dict; mean, std: (C,) float64 training
    statistics (None without standardisation); n_channels: C the encoder was built for."""

    cfg: DictConfig
    state: dict[str, torch.Tensor]
    mean: torch.Tensor | None
    std: torch.Tensor | None
    n_channels: int


def load_encoder(run_dir: str | Path, checkpoint: str = CHECKPOINT) -> TrainedEncoder:
    """The trained encoder of a run and its standardisation statistics; the data is not read
    (for TSRep.from_run, src.encode, src.export)."""
    cfg = load_config(run_dir)
    if cfg.model.get("encoder") is None:
        raise RunError(f"{run_dir} is a model={cfg.model.name} run: no trained encoder")
    ckpt = read_run_checkpoint(run_dir, checkpoint)
    path = RunDir(run_dir).checkpoint_file(checkpoint)
    stats = ckpt.get("SeriesDataModule", {})
    mean, std = stats.get("mean"), stats.get("std")
    if cfg.dataset.standardise and mean is None:
        raise RunError(f"{path} holds no standardisation statistics (SeriesDataModule mean/"
                       "std); it predates them: retrain the run")
    n_channels = stats.get("n_channels", len(mean) if mean is not None else None)
    if n_channels is None:
        raise RunError(f"{path} records no channel count (SeriesDataModule n_channels); it "
                       "predates it: retrain the run")
    state = encoder_state(ckpt)
    check_encoder_fits(cfg, int(n_channels), state, path)
    return TrainedEncoder(cfg, state, mean, std, int(n_channels))


def encoder_state(ckpt: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The encoder's weights in a src.train checkpoint, without their "encoder." prefix."""
    return {k.removeprefix("encoder."): v for k, v in ckpt["state_dict"].items()
            if k.startswith("encoder.")}


def load_run(run_dir: str | Path) -> tuple[DictConfig, L.LightningModule, SeriesDataModule]:
    """(config, system with the weights of checkpoints/last.ckpt in eval mode, datamodule
    with its splits standardised as in training)."""
    cfg = load_config(run_dir)
    ckpt = read_run_checkpoint(run_dir)  # before the data is read: a bad file fails at once
    n_channels = ckpt.get("SeriesDataModule", {}).get("n_channels")
    if cfg.model.get("encoder") is not None and n_channels is not None:
        check_encoder_fits(cfg, int(n_channels), encoder_state(ckpt),
                           RunDir(run_dir).checkpoint_file(CHECKPOINT))
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    system.load_state_dict(ckpt["state_dict"])
    return cfg, system.eval(), dm
