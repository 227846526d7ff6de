"""Train a method on a dataset and score it: `python -m src.train dataset=... model=...`."""

from __future__ import annotations

import logging
import time
import warnings
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.callbacks.clusterability import Clusterability
from src.data.datamodule import SeriesDataModule
from src.data.series import DataError
from src.io import write_json_atomic

log = logging.getLogger(__name__)

warnings.filterwarnings("ignore", message=".*does not have many workers.*")
warnings.filterwarnings("ignore", message=".*GPU available but not used.*")
warnings.filterwarnings("ignore", message=".*LeafSpec.*")
warnings.filterwarnings("ignore", message=".*smaller than the logging interval.*")
for _name in ("lightning.pytorch", "lightning.fabric", "lightning"):
    logging.getLogger(_name).setLevel(logging.WARNING)


def build_datamodule(cfg: DictConfig) -> SeriesDataModule:
    """The dataset's DataModule with the model's view sampler; setup() already run."""
    sampler = instantiate(cfg.model.sampler) if cfg.model.get("sampler") else None
    dm = SeriesDataModule(loader=instantiate(cfg.dataset.loader),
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


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Train and score one run in run_dir; returns (and writes) its metrics.json object."""
    run_dir = Path(run_dir)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    callbacks = {name: instantiate(c) for name, c in cfg.callbacks.items() if c is not None}
    logger = instantiate(cfg.logger, save_dir=str(run_dir))
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=list(callbacks.values()),
                                     logger=logger, default_root_dir=str(run_dir))
    start = time.perf_counter()
    trainer.fit(system, datamodule=dm)
    wall = time.perf_counter() - start
    trainer.save_checkpoint(run_dir / "checkpoints" / "last.ckpt")

    scoring = sum(c.seconds for c in callbacks.values() if isinstance(c, Clusterability))
    train_time = wall - scoring
    metrics: dict[str, Any] = {
        "dataset": cfg.dataset.name, "model": cfg.model.name, "seed": cfg.seed,
        "steps": trainer.global_step, "epochs": trainer.current_epoch,
        "train_time_s": round(train_time, 3),
        "steps_per_s": round(trainer.global_step / train_time, 3) if train_time > 0 else None,
        "n_train": len(dm.train_set), "n_test": len(dm.test_set),
        "skipped_inputs": len(dm.splits.skipped),
    }
    for c in callbacks.values():
        if isinstance(c, Clusterability):
            metrics.update(c.final)
    write_json_atomic(run_dir / "metrics.json", metrics)
    if cfg.eval.after_train:
        from src.evaluate import evaluate_run

        metrics = evaluate_run(run_dir, cfg=cfg, system=system, datamodule=dm)
    return metrics


def summary_line(run_dir: Path, metrics: dict[str, Any]) -> str:
    """One line: run folder and headline metrics."""
    keys = ["cluster/nmi", "cluster/silhouette", "cluster/dbi", "anomaly/auroc", "classify/acc"]
    parts = [f"{k} {metrics[k]:.3f}" for k in keys if isinstance(metrics.get(k), float)]
    return (f"run folder: {run_dir} | {metrics['steps']} steps in {metrics['train_time_s']:.0f} s"
            f" | " + " ".join(parts))


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = train(cfg, run_dir)
    except DataError as e:
        raise SystemExit(f"error: {e}") from None
    print(summary_line(run_dir, metrics))


if __name__ == "__main__":
    main()
