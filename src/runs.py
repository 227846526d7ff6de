"""Reload a finished run: its config, data and trained system."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from src.data.datamodule import SeriesDataModule


class RunError(FileNotFoundError):
    """A run folder lacks what is needed to reload it."""


def load_config(run_dir: str | Path) -> DictConfig:
    """The resolved config that Hydra saved in <run_dir>/.hydra/config.yaml."""
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.exists():
        raise RunError(f"{path} not found: is {run_dir} a run folder of src.train?")
    return OmegaConf.load(path)


def load_run(run_dir: str | Path) -> tuple[DictConfig, L.LightningModule, SeriesDataModule]:
    """(config, system with the weights of checkpoints/last.ckpt in eval mode, datamodule
    with its splits standardised as in training)."""
    from src.train import build_datamodule, build_system

    cfg = load_config(run_dir)
    ckpt_path = Path(run_dir) / "checkpoints" / "last.ckpt"
    if not ckpt_path.exists():
        raise RunError(f"{ckpt_path} not found: the run did not finish a checkpoint")
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    system.load_state_dict(ckpt["state_dict"])
    return cfg, system.eval(), dm
