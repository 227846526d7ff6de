"""Reload a finished run: its config, data and trained system."""

from __future__ import annotations

import json
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from src.build import build_datamodule, build_system
from src.data.datamodule import SeriesDataModule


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


RUN_CONFIG = "run_config.yaml"  # written by src.train into every run folder (and on resume)
HYDRA_CONFIG = Path(".hydra") / "config.yaml"  # written by Hydra for runs of the CLI


def config_path(run_dir: str | Path) -> Path:
    """The config file of a run: run_config.yaml (what the run trains with, kept up to date
    on resume), else Hydra's .hydra/config.yaml (folders of older versions)."""
    run_dir = Path(run_dir)
    return run_dir / RUN_CONFIG if (run_dir / RUN_CONFIG).is_file() else run_dir / HYDRA_CONFIG


def load_config(run_dir: str | Path) -> DictConfig:
    """The config a run was trained with (see config_path)."""
    path = config_path(run_dir)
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


def load_run(run_dir: str | Path) -> tuple[DictConfig, L.LightningModule, SeriesDataModule]:
    """(config, system with the weights of checkpoints/last.ckpt in eval mode, datamodule
    with its splits standardised as in training)."""
    cfg = load_config(run_dir)
    ckpt_path = Path(run_dir) / "checkpoints" / "last.ckpt"
    if not ckpt_path.exists():
        raise RunError(f"{ckpt_path} not found: the run did not finish a checkpoint")
    ckpt = read_checkpoint(ckpt_path)  # before the data is read: a bad file fails at once
    if "state_dict" not in ckpt:
        raise CheckpointError(f"{ckpt_path} holds no state_dict: not a checkpoint of src.train")
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    system.load_state_dict(ckpt["state_dict"])
    return cfg, system.eval(), dm
