"""Build what a run is made of from its config: the DataModule and the LightningModule.

The lower layer of the package: src.train, src.runs (reloading a run), src.scoring and the
Python API build through these functions and nothing else."""

from __future__ import annotations

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig

from src.data.datamodule import SeriesDataModule
from src.data.transforms import with_length


def build_datamodule(cfg: DictConfig) -> SeriesDataModule:
    """The dataset's DataModule with the model's view sampler; setup() already run."""
    sampler = instantiate(cfg.model.sampler) if cfg.model.get("sampler") else None
    loader = with_length(instantiate(cfg.dataset.loader), cfg.dataset.get("length"))
    dm = SeriesDataModule(loader=loader,
                          batch_size=cfg.dataset.batch_size,
                          eval_batch_size=cfg.dataset.eval_batch_size,
                          standardise=cfg.dataset.standardise, seed=cfg.seed,
                          view_sampler=sampler)
    dm.setup("fit")
    return dm


def build_system(cfg: DictConfig, dm: SeriesDataModule) -> L.LightningModule:
    """The model's LightningModule, its encoder sized to the data."""
    encoder = instantiate(cfg.model.encoder)(in_channels=dm.n_channels)
    return instantiate(cfg.model.system)(
        encoder=encoder, loss=instantiate(cfg.model.loss),
        optimizer=instantiate(cfg.model.optimizer), n_train=len(dm.train_set), seed=cfg.seed)
