"""Train a method on a dataset and score it: `python -m src.train dataset=... model=...`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from lightning.pytorch.callbacks import Timer
from omegaconf import DictConfig, OmegaConf

from src.build import build_callbacks, build_datamodule, build_system, fit, seed_run
from src.callbacks.checkpoint import PeriodicCheckpoint, save_atomic
from src.callbacks.clusterability import Clusterability
from src.callbacks.contracts import ScoresTraining
from src.checks import check_config, check_data, resume_overrides
from src.data.datamodule import SeriesDataModule
from src.data.series import DataError
from src.io import write_json_atomic
from src.kinds import is_learned
from src.loggers import build_loggers, log_final
from src.records import code_version, record_job, skip_recorded
from src.run_dir import RunDir, summary_line
from src.run_folder import check_fresh, clear_run
from src.runs import RunError, read_checkpoint
from src.scoring import evaluate_after_train, evaluate_run
from src.search import SearchError, check_search, objective
from src.sweep import SweepError, check_job_source, skip_finished


def _base_metrics(cfg: DictConfig, dm: SeriesDataModule, steps: int, epochs: int,
                  train_time: float) -> dict[str, Any]:
    return {
        "dataset": cfg.dataset.name, "model": cfg.model.name, "seed": cfg.seed,
        "steps": steps, "epochs": epochs, "train_time_s": round(train_time, 3),
        "steps_per_s": round(steps / train_time, 3) if steps and train_time > 0 else None,
        "n_train": len(dm.train_set), "n_test": len(dm.test_set),
        "skipped_inputs": len(dm.splits.skipped),
    }


def _fit_featurizer(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """A reference row without representation learning (kind featurizer or predictor: raw,
    MiniRocket, DTW-1NN): fitted on the train set in one pass, then scored."""
    dm = build_datamodule(cfg)
    check_data(cfg, dm.splits)
    featurizer = instantiate(cfg.model.featurizer)
    start = time.perf_counter()
    featurizer.fit(dm.train_set)
    write_json_atomic(RunDir(run_dir).metrics,
                      _base_metrics(cfg, dm, 0, 0, time.perf_counter() - start))
    metrics = evaluate_after_train(cfg, featurizer, dm.splits, run_dir)
    log_final(build_loggers(cfg, run_dir), run_dir, metrics)  # the trackers (src.loggers)
    return metrics


ENV_PACKAGES = ("torch", "lightning", "numpy", "scikit-learn", "faiss-cpu", "aeon",
                "hydra-core", "omegaconf", "tsrep-framework")


def environment() -> dict[str, Any]:
    """Python, platform, the installed versions of ENV_PACKAGES (None: not installed) and
    `machine`: the CPU, its ISA flags, oneDNN / MKL versions, threads (src.hardware.cpu_info);
    `code`: the commit and the src/ + conf/ hash (src.records.code_version).

    A seed fixes a run only together with these (and the thread count): a float reduction
    order or a library default that changes between versions is another trajectory."""
    import platform
    from importlib import metadata

    from src.hardware import cpu_info

    env: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ENV_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = None
    env["machine"] = cpu_info()
    env["code"] = code_version()  # commit and src/ + conf/ hash (src.records)
    return env


def _given_overrides() -> list[str] | None:
    """The command line's overrides of this Hydra job (None outside a Hydra app)."""
    if not HydraConfig.initialized():
        return None
    return list(HydraConfig.get().overrides.task)


def _run_config(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """The config this run trains with. A fresh run saves it as run_dir/run_config.yaml
    (and the package versions as run_dir/environment.json); `resume=true` reloads the config
    from there, so only the run folder has to be named.

    A fresh run into a folder holding a run is refused (RunError) unless `overwrite=true`,
    which deletes that run's artefacts first. On resume, the overrides of the command line
    that would change the saved run are refused (ConfigError) except checks.RESUME_ALLOWED
    (a longer trainer.max_steps, threads, eval.after_train), which are applied and saved.
    """
    files = RunDir(run_dir)
    path = files.run_config
    if not cfg.get("resume"):
        if cfg.get("overwrite"):
            cleared = clear_run(run_dir)
            if cleared:
                print(f"overwrite=true: deleted {', '.join(cleared)} of the run in {run_dir}",
                      flush=True)
        check_fresh(run_dir, resume=False, overwrite=False)
        check_config(cfg)
        run_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(OmegaConf.to_container(cfg, resolve=False), path)
        write_json_atomic(files.environment, environment())
        return cfg
    if not path.exists():
        raise RunError(f"resume=true, but {path} does not exist: nothing to resume in {run_dir}")
    saved = OmegaConf.load(path)
    given = _given_overrides()
    changes = resume_overrides(given, cfg, saved) if given is not None else {}
    for key, value in changes.items():
        OmegaConf.update(saved, key, value, merge=False)
    if changes:
        OmegaConf.save(saved, path)
        if files.hydra_config.exists():
            OmegaConf.save(saved, files.hydra_config)
        if files.overrides.exists():  # what TSRep.from_run retrains with
            kept = [o for o in OmegaConf.load(files.overrides)
                    if o.split("=", 1)[0].lstrip("+~") not in changes]
            OmegaConf.save(OmegaConf.create(kept + [f"{k}={v}" for k, v in changes.items()]),
                           files.overrides)
        print(f"resume=true: {', '.join(f'{k}={v}' for k, v in changes.items())} "
              f"(saved in {path})", flush=True)
    check_config(saved)
    saved.resume = True
    saved.paths = cfg.paths
    return saved


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Train and score one run in run_dir; returns (and writes) its metrics.json object.

    `resume=true` continues the run in run_dir from checkpoints/last.ckpt and ends exactly as
    an uninterrupted run with the same seed would. Every check (src.checks) is made before
    the first step; the checkpoint is written before the final scoring, so a metric that
    cannot be computed never costs the trained run.
    """
    run_dir = Path(run_dir)
    cfg = _run_config(cfg, run_dir)
    seed_run(cfg)
    if not is_learned(cfg):
        return _fit_featurizer(cfg, run_dir)
    ckpt = RunDir(run_dir).checkpoint
    if cfg.resume:
        if not ckpt.exists():
            raise RunError(f"resume=true, but {ckpt} does not exist: the run saved no checkpoint")
        read_checkpoint(ckpt)  # one line for a truncated, corrupt or unsafe file
    dm = build_datamodule(cfg)
    for note in check_data(cfg, dm.splits):
        print(note, flush=True)
    system = build_system(cfg, dm)
    # The checkpoint callback first: its on_train_end save precedes the final scoring.
    callbacks = {"checkpoint": PeriodicCheckpoint(ckpt, cfg.checkpoint.every_n_steps)}
    callbacks.update(build_callbacks(cfg))
    if cfg.eval.after_train:  # the evaluation scores the train representations' cluster/*
        for c in callbacks.values():
            if isinstance(c, Clusterability):
                c.at_end = False
    callbacks["timer"] = Timer(verbose=False)
    # logger=... (src.loggers), config as hparams; resume=true continues the tracker runs
    loggers = build_loggers(cfg, run_dir, resume=bool(cfg.resume))
    trainer = fit(cfg, system, dm, list(callbacks.values()), loggers or False, run_dir,
                  ckpt_path=ckpt if cfg.resume else None)
    save_atomic(trainer, ckpt)
    if not trainer.is_global_zero:
        return {}

    scorers = [c for c in callbacks.values() if isinstance(c, ScoresTraining)]
    train_time = callbacks["timer"].time_elapsed("train") - sum(c.seconds for c in scorers)
    metrics = _base_metrics(cfg, dm, trainer.global_step, trainer.current_epoch, train_time)
    metrics["precision"] = str(trainer.precision)  # trainer.precision=auto resolved
    skipped: dict[str, str] = {}
    for c in scorers:
        metrics.update(c.final)
        skipped.update(c.skipped)
    if skipped:
        metrics["skipped_metrics"] = skipped
    write_json_atomic(RunDir(run_dir).metrics, metrics)
    if cfg.eval.after_train:
        metrics = evaluate_run(run_dir, cfg=cfg, system=system, datamodule=dm)
    log_final(loggers, run_dir, metrics)  # metrics.json and the plots to the trackers
    return metrics


def run(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """train() as the command line runs it: a user error (bad data, config, run folder or
    checkpoint; a non-finite loss) becomes SystemExit with one line, "error: ...". For
    main() and for tests that drive the CLI in-process."""
    run_dir = Path(run_dir)
    try:
        return train(cfg, run_dir)
    except (DataError, RunError, SweepError) as e:
        raise SystemExit(f"error: {e}") from None
    except FloatingPointError as e:
        raise SystemExit(f"error: {e} ({RunDir(run_dir).checkpoint})") from None


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    """One run or multirun job; in a search (hparams_search=<method>) returns the trial's
    objective, the value the Optuna sweeper records (src.search), else None."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        check_search(cfg, run_dir)  # a search never reads the test set
    except SearchError as e:
        raise SystemExit(f"error: {e}") from None
    if skip_finished(cfg, run_dir):
        record_job(cfg, run_dir)  # results=<campaign>: a finished run not yet recorded
        return objective(cfg, run_dir)
    if skip_recorded(cfg):
        return objective(cfg, run_dir)
    try:
        check_job_source(cfg)
    except SweepError as e:
        raise SystemExit(f"error: {e}") from None
    if HydraConfig.get().mode == RunMode.MULTIRUN and not cfg.get("resume"):
        cleared = clear_run(run_dir)  # an unfinished job of an earlier launch: restart it
        if cleared:
            print(f"restarting the unfinished job in {run_dir} (deleted its "
                  f"{', '.join(cleared)})", flush=True)
    metrics = run(cfg, run_dir)
    if metrics:  # rank 0
        print(summary_line(run_dir, metrics))
        record_job(cfg, run_dir)
    return objective(cfg, run_dir)


if __name__ == "__main__":
    main()
