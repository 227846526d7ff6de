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

from src.build import build_datamodule, build_system
from src.data.datamodule import SeriesDataModule
from src.run_dir import CHECKPOINT, RunDir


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
    state = {k.removeprefix("encoder."): v for k, v in ckpt["state_dict"].items()
             if k.startswith("encoder.")}
    return TrainedEncoder(cfg, state, mean, std, int(n_channels))


def load_run(run_dir: str | Path) -> tuple[DictConfig, L.LightningModule, SeriesDataModule]:
    """(config, system with the weights of checkpoints/last.ckpt in eval mode, datamodule
    with its splits standardised as in training)."""
    cfg = load_config(run_dir)
    ckpt = read_run_checkpoint(run_dir)  # before the data is read: a bad file fails at once
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    system.load_state_dict(ckpt["state_dict"])
    return cfg, system.eval(), dm
