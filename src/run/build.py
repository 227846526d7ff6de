"""Build what a run is made of from its config, and fit it: the one training path.

The lower layer of the package: src.train (the command line), src.run.load (reloading a run),
src.run.scoring and the Python API (TSRep.fit) build and fit through these functions only.

    seed_run(cfg)                       seeds and thread count
    build_datamodule(cfg[, loader])     SeriesDataModule, set up (data read, standardised)
    build_system(cfg, dm)               the model's LightningModule, encoder sized to the data
    build_callbacks(cfg[, skip])        conf/callbacks/, instantiated
    fit(cfg, system, dm, ...)           a Lightning Trainer from conf/trainer/, fitted
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from src.data.datamodule import SeriesDataModule
from src.data.series import Splits
from src.data.transforms import with_length
from src.data.val_split import with_validation
from src.machine.hardware import FP32, resolve_precision
from src.systems.base import RepresentationSystem


def seed_run(cfg: DictConfig) -> None:
    """Seed Python, numpy and torch from cfg.seed (dataloader workers too) and set torch's
    intra-op threads to cfg.threads (None keeps torch's default)."""
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))


def build_sampler(cfg: DictConfig) -> Any | None:
    """The model's view sampler (conf/model/sampler/), or None for a model without views."""
    return instantiate(cfg.model.sampler) if cfg.model.get("sampler") else None


def build_datamodule(cfg: DictConfig, loader: Callable[[], Splits] | None = None
                     ) -> SeriesDataModule:
    """The dataset's DataModule with the model's view sampler; setup() already run.

    loader: what gives the splits; default the dataset config's loader (with the
    fixed-length transform of `dataset.length`). TSRep.fit passes its arrays here."""
    if loader is None:  # dataset.val_fraction: the test split replaced by validation (searches)
        loader = with_validation(instantiate(cfg.dataset.loader), cfg.dataset.get("val_fraction"),
                                 int(cfg.dataset.get("val_seed") or 0))
        loader = with_length(loader, cfg.dataset.get("length"))
    dm = SeriesDataModule(loader=loader,
                          batch_size=cfg.dataset.batch_size,
                          eval_batch_size=cfg.dataset.eval_batch_size,
                          standardise=cfg.dataset.standardise, seed=cfg.seed,
                          view_sampler=build_sampler(cfg),
                          drop_last=bool(cfg.get("drop_last", False)),
                          zero_padding=bool(cfg.dataset.get("zero_padding", False)),
                          num_workers=int(cfg.dataset.get("num_workers") or 0))
    dm.setup("fit")
    return dm


def build_system(cfg: DictConfig, dm: SeriesDataModule) -> RepresentationSystem:
    """The model's system (src.systems.base.RepresentationSystem), its encoder sized to the
    data: the config's system factory gets encoder, loss and optimizer, and the data
    arguments the system class declares in `data_args` (n_train)."""
    factory = instantiate(cfg.model.system)  # a functools.partial of the system class
    cls = factory.func
    if not (isinstance(cls, type) and issubclass(cls, RepresentationSystem)):
        raise TypeError(f"model.system._target_ {cfg.model.system._target_} is not a "
                        "src.systems.base.RepresentationSystem")
    data = {"n_train": len(dm.train_set)}
    unknown = sorted(set(cls.data_args) - set(data))
    if unknown:
        raise TypeError(f"{cls.__name__}.data_args names {unknown}; build_system gives "
                        f"{sorted(data)}")
    encoder = _built("model.encoder", lambda: instantiate(cfg.model.encoder)(
        in_channels=dm.n_channels))
    loss = _built("model.loss", lambda: instantiate(cfg.model.loss))
    optimizer = _built("model.optimizer", lambda: instantiate(cfg.model.optimizer))
    return _built("model.system", lambda: factory(
        encoder=encoder, loss=loss, optimizer=optimizer,
        **{name: data[name] for name in cls.data_args}))


def _built(key: str, make: Callable[[], Any]) -> Any:
    """make(); a constructor's refusal (Hydra's InstantiationException, or the ValueError or
    TypeError of a class called directly) as ConfigError naming the config node and the
    innermost cause, in one line: a value no check of src.run.config_checks foresaw."""
    from hydra.errors import InstantiationException

    from src.data.series import ConfigError

    try:
        return make()
    except (InstantiationException, ValueError, TypeError) as e:
        if isinstance(e, ConfigError):
            raise
        while e.__cause__ is not None:
            e = e.__cause__
        first = str(e).splitlines()[0] if str(e) else ""
        raise ConfigError(f"{key}: cannot be built: {type(e).__name__}: {first}") from None


def build_callbacks(cfg: DictConfig, skip: tuple[type, ...] = ()) -> dict[str, L.Callback]:
    """The callbacks of conf/callbacks/ (null entries left out), by name, except instances
    of the `skip` classes."""
    built = {name: instantiate(c) for name, c in cfg.callbacks.items() if c is not None}
    return {name: c for name, c in built.items() if not isinstance(c, skip)}


# Lightning's notices that say nothing about a run of this package (one worker on purpose,
# the GPU left unused on request, a logging interval longer than a tiny run, a deprecation,
# the system's own transfer_batch_to_device, which keeps host_lengths, taking precedence).
QUIET = (".*does not have many workers.*", ".*GPU available but not used.*", ".*LeafSpec.*",
         ".*smaller than the logging interval.*",
         ".*overridden `transfer_batch_to_device` in `LightningModule`.*")


def quiet_lightning() -> None:
    """Mute QUIET and Lightning's INFO lines (device summary); done by fit()."""
    for message in QUIET:
        warnings.filterwarnings("ignore", message=message)
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(logging.WARNING)


def fit(cfg: DictConfig, system: L.LightningModule, dm: SeriesDataModule,
        callbacks: list[L.Callback], logger: Any, root_dir: str | Path,
        ckpt_path: str | Path | None = None, **trainer_args: Any) -> L.Trainer:
    """Fit `system` on `dm` with the Trainer of conf/trainer/ (plus trainer_args); resume
    from ckpt_path when given, loaded with weights_only=True. `trainer.precision=auto` /
    `auto-bf16` are resolved by src.machine.hardware.resolve_precision (auto: 32-true; auto-bf16:
    bf16-mixed on native-bf16 hardware, else 32-true). Returns the trainer."""
    quiet_lightning()
    trainer_args.setdefault("precision", resolve_precision(
        cfg.trainer.get("precision", FP32), cfg.trainer.get("accelerator")))
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger,
                                     default_root_dir=str(root_dir), **trainer_args)
    trainer.fit(system, datamodule=dm, ckpt_path=None if ckpt_path is None else str(ckpt_path),
                weights_only=True)
    return trainer
