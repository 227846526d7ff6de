"""Train a method on a dataset and score it: `python -m src.train dataset=... model=...`."""

from __future__ import annotations

import errno
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from lightning.pytorch.callbacks import Timer
from omegaconf import DictConfig, OmegaConf

from src.callbacks.checkpoint import STOP_STATUS, PeriodicCheckpoint, RunStopped, save_atomic
from src.callbacks.clusterability import Clusterability
from src.callbacks.contracts import ScoresTraining
from src.callbacks.progress import EarlySpeed
from src.data.datamodule import SeriesDataModule
from src.data.packed import settle_store_settings
from src.data.series import DataError
from src.experiments.records import code_version, record_job, skip_recorded
from src.experiments.search import SearchError, check_search, objective
from src.experiments.sweep import SweepError, check_job_source, skip_finished
from src.io.commands import python
from src.io.files import write_json_atomic
from src.io.paths import CONF
from src.machine import threads
from src.models.kinds import is_learned
from src.run import lock as run_lock
from src.run.build import build_callbacks, build_datamodule, build_system, fit, seed_run
from src.run.config_checks import check_config, check_data, resume_accepts, resume_overrides
from src.run.guard import check_fresh, check_resumable, clear_run
from src.run.layout import RunDir, summary_line
from src.run.load import RunError, read_checkpoint
from src.run.loggers import build_loggers, log_final
from src.run.scoring import evaluate_after_train, evaluate_run
from src.systems.memory_budget import check_memory


def _base_metrics(cfg: DictConfig, dm: SeriesDataModule, steps: int, epochs: int,
                  train_time: float) -> dict[str, Any]:
    return {
        "dataset": cfg.dataset.name, "model": cfg.model.name, "seed": cfg.seed,
        "steps": steps, "epochs": epochs, "train_time_s": round(train_time, 3),
        "steps_per_s": round(steps / train_time, 3) if steps and train_time > 0 else None,
        "n_train": len(dm.train_set), "n_test": len(dm.test_set),
        "skipped_inputs": len(dm.splits.skipped),
    }


def _fit_featurizer(cfg: DictConfig, dm: SeriesDataModule, run_dir: Path) -> dict[str, Any]:
    """A reference row without representation learning (kind featurizer or predictor: raw,
    MiniRocket, DTW-1NN): fitted on the train set in one pass, then scored."""
    featurizer = instantiate(cfg.model.featurizer)
    start = time.perf_counter()
    featurizer.fit(dm.train_set)
    write_json_atomic(RunDir(run_dir).metrics,
                      _base_metrics(cfg, dm, 0, 0, time.perf_counter() - start))
    metrics = evaluate_after_train(cfg, featurizer, dm.splits, run_dir)
    log_final(build_loggers(cfg, run_dir), run_dir, metrics)  # the trackers (src.run.loggers)
    return metrics


ENV_PACKAGES = ("torch", "lightning", "numpy", "scikit-learn", "faiss-cpu", "aeon",
                "hydra-core", "omegaconf", "tsrep-framework")


def environment() -> dict[str, Any]:
    """Python, platform, the installed versions of ENV_PACKAGES (None: not installed) and
    `machine`: the CPU, its ISA flags, oneDNN / MKL versions, threads (src.machine.hardware.cpu_info);
    `code`: the commit and the src/ + conf/ hash (src.experiments.records.code_version).

    A seed fixes a run only together with these (and the thread count): a float reduction
    order or a library default that changes between versions is another trajectory."""
    import platform
    from importlib import metadata

    from src.machine.hardware import cpu_info

    env: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ENV_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = None
    env["machine"] = cpu_info()
    env["code"] = code_version()  # commit and src/ + conf/ hash (src.experiments.records)
    return env


def _given_overrides() -> list[str] | None:
    """The command line's overrides of this Hydra job (None outside a Hydra app)."""
    if not HydraConfig.initialized():
        return None
    return list(HydraConfig.get().overrides.task)


def _run_config(cfg: DictConfig, run_dir: Path) -> tuple[DictConfig, dict[str, Any]]:
    """The config this run trains with, and (for `resume=true`) the overrides it changes in
    the saved run: every check of config and folder, nothing written (_commit writes).

    A fresh run saves its config as run_dir/run_config.yaml (and the machine as
    run_dir/environment.json); `resume=true` reloads the config from there, so only the run
    folder has to be named. A fresh run into a folder holding a run is refused (RunError)
    unless `overwrite=true`, which deletes that run's artefacts first (all checked deletable
    before). On resume, the overrides of the command line that would change the saved run
    are refused (ConfigError) except checks.RESUME_ALLOWED (a longer trainer.max_steps,
    threads, eval.after_train, ...), which are applied and saved.
    """
    if not cfg.get("resume"):
        note = settle_store_settings(cfg)  # dataset=packed: the store's settings, as values
        if note:
            print(note, flush=True)
        check_config(cfg)
        check_fresh(run_dir, resume=False, overwrite=bool(cfg.get("overwrite")))
        return cfg, {}
    check_resumable(run_dir)
    saved = OmegaConf.load(RunDir(run_dir).run_config)
    given = _given_overrides()
    changes = resume_overrides(given, cfg, saved) if given is not None else {}
    for key, value in changes.items():
        OmegaConf.update(saved, key, value, merge=False)
    check_config(saved)
    saved.resume = True
    saved.paths = cfg.paths
    return saved, changes


def _thread_choice(cfg: DictConfig, run_dir: Path) -> threads.ThreadChoice:
    """The torch threads of this run (src.machine.threads.choose): `threads` as given; threads=null
    on a fresh run: the cores free of other processes now; on `resume=true`: the count the
    run started with (environment.json), as a different count changes the float results
    and the resume would not end as the uninterrupted run (threads=<n> overrides)."""
    default = threads.torch_default()
    if cfg.get("resume") and not cfg.get("threads"):
        try:
            env = json.loads(RunDir(run_dir).environment.read_text(encoding="utf-8"))
            first = int(env["machine"]["torch_threads"])
        except (OSError, ValueError, KeyError, TypeError):
            first = 0
        if first > 0:
            return threads.ThreadChoice(first, f"threads=null on resume: the run's first "
                                               f"count ({RunDir(run_dir).environment.name}), "
                                               "so it continues exactly")
    return threads.choose(cfg.get("threads"), default)


def _save_resume_changes(run_dir: Path, changes: dict[str, Any]) -> None:
    """Write the overrides a resume changes into run_config.yaml, .hydra/config.yaml and
    .hydra/overrides.yaml (what TSRep.from_run retrains with)."""
    files = RunDir(run_dir)
    saved = OmegaConf.load(files.run_config)
    for key, value in changes.items():
        OmegaConf.update(saved, key, value, merge=False)
    OmegaConf.save(saved, files.run_config)
    if files.hydra_config.exists():
        OmegaConf.save(saved, files.hydra_config)
    if files.overrides.exists():
        kept = [o for o in OmegaConf.load(files.overrides)
                if o.split("=", 1)[0].lstrip("+~") not in changes]
        OmegaConf.save(OmegaConf.create(kept + [f"{k}={v}" for k, v in changes.items()]),
                       files.overrides)
    print(f"resume=true: {', '.join(f'{k}={v}' for k, v in changes.items())} "
          f"(saved in {files.run_config})", flush=True)


def _commit(cfg: DictConfig, run_dir: Path, changes: dict[str, Any]) -> None:
    """The run's first writes, made once every check has passed (a refused command changes
    nothing in the folder) and after seed_run (environment.json records the thread count
    the run trains with): overwrite=true's deletions, then a fresh run's run_config.yaml and
    environment.json, or a resume's changed overrides."""
    if run_lock.other_rank():  # a DDP rank > 0: rank 0 committed before it started them
        return
    if cfg.get("resume"):
        if changes:
            _save_resume_changes(run_dir, changes)
        return
    files = RunDir(run_dir)
    if cfg.get("overwrite"):
        cleared = clear_run(run_dir)
        if cleared:
            print(f"overwrite=true: deleted {', '.join(cleared)} of the run in {run_dir}",
                  flush=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(OmegaConf.to_container(cfg, resolve=False), files.run_config)
    write_json_atomic(files.environment, environment())


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Train and score one run in run_dir; returns (and writes) its metrics.json object.

    `resume=true` continues the run in run_dir from checkpoints/last.ckpt and ends exactly as
    an uninterrupted run with the same seed would. Every check (src.run.config_checks) is made before
    the first step; the checkpoint is written before the final scoring, so a metric that
    cannot be computed never costs the trained run.
    """
    run_dir = Path(run_dir)
    cfg, changes = _run_config(cfg, run_dir)
    thread_choice = _thread_choice(cfg, run_dir)
    seed_run(cfg)
    torch.set_num_threads(thread_choice.n)  # before _commit: environment.json records it
    dm = build_datamodule(cfg)
    notes = check_data(cfg, dm.splits)
    if not is_learned(cfg):
        _commit(cfg, run_dir, changes)
        return _fit_featurizer(cfg, dm, run_dir)
    ckpt = RunDir(run_dir).checkpoint
    if cfg.resume:
        if not ckpt.exists():
            raise RunError(f"resume=true, but {ckpt} does not exist: the run saved no checkpoint")
        read_checkpoint(ckpt)  # one line for a truncated, corrupt or unsafe file
    system = build_system(cfg, dm)
    check_memory(dm, system)  # a step that cannot fit is refused before anything is written
    _commit(cfg, run_dir, changes)
    for note in notes:
        print(note, flush=True)
    # The checkpoint callback first: its on_train_end save precedes the final scoring.
    checkpoint = PeriodicCheckpoint(ckpt, cfg.checkpoint.every_n_steps,
                                    cfg.checkpoint.get("every_minutes"))
    callbacks: dict[str, Any] = {"checkpoint": checkpoint}
    callbacks.update(build_callbacks(cfg))
    if cfg.eval.after_train:  # the evaluation scores the train representations' cluster/*
        for c in callbacks.values():
            if isinstance(c, Clusterability):
                c.at_end = False
    callbacks["timer"] = Timer(verbose=False)
    s = "" if thread_choice.n == 1 else "s"
    callbacks["speed"] = EarlySpeed(f"training on {thread_choice.n} thread{s} "
                                    f"({thread_choice.reason})")
    # logger=... (src.run.loggers), config as hparams; resume=true continues the tracker runs
    loggers = build_loggers(cfg, run_dir, resume=bool(cfg.resume))
    try:
        trainer = fit(cfg, system, dm, list(callbacks.values()), loggers or False, run_dir,
                      ckpt_path=ckpt if cfg.resume else None)
    except BaseException:
        if checkpoint.stopped_by is None:
            raise
        raise checkpoint.stop_message(run_dir) from None
    if checkpoint.stopped_by is not None:  # SIGTERM on the last steps: saved, not scored
        raise checkpoint.stop_message(run_dir)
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


# OS errors that are the folder's or the disk's, not the program's: one line, no traceback.
USER_OS_ERRORS = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT)


def run(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """train() as the command line runs it, holding the run folder's lock (src.run.lock; a
    no-op when main's Hydra callback holds it already): a user error (bad data, config, run
    folder or checkpoint; a non-finite loss; a folder or disk that refuses a write) becomes
    SystemExit with one line, "error: ..."; a stop by SIGTERM / SIGINT prints how to resume
    and exits with status 143 / 130. For main() and for tests that drive the CLI
    in-process."""
    run_dir = Path(run_dir)
    try:
        with run_lock.holding(run_dir, create=not cfg.get("resume")):
            return train(cfg, run_dir)
    except RunStopped as e:
        print(e, file=sys.stderr, flush=True)
        raise SystemExit(e.status) from None
    except KeyboardInterrupt:  # Ctrl-C outside the training loop (which stops saved)
        print(_interrupted(run_dir), file=sys.stderr, flush=True)
        raise SystemExit(STOP_STATUS["SIGINT"]) from None
    except (DataError, RunError, SweepError) as e:
        raise SystemExit(f"error: {e}") from None
    except FloatingPointError as e:
        raise SystemExit(f"error: {e} ({RunDir(run_dir).checkpoint})") from None
    except OSError as e:
        if e.errno not in USER_OS_ERRORS:
            raise
        raise SystemExit(f"error: {e.filename or run_dir}: {e.strerror} (the run folder "
                         f"{run_dir} must be writable, on a disk with room)") from None


def _interrupted(run_dir: Path) -> str:
    """What a Ctrl-C outside the training loop leaves: while scoring, the trained run (its
    checkpoint and metrics.json are written before the scoring) and how to score it; before
    training, what is kept of an earlier start."""
    files = RunDir(run_dir)
    if files.metrics.exists() and files.checkpoint.exists():
        return (f"stopped by SIGINT after training: the trained run is kept in {run_dir}; "
                f"score it with: {python()} -m src.evaluate run_dir={run_dir}")
    kept = (f"; the checkpoint in {files.checkpoint} is kept: continue with {python()} -m "
            f"src.train resume=true hydra.run.dir={run_dir}" if files.checkpoint.exists()
            else "")
    return f"stopped by SIGINT before training started{kept}"


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    """One run or multirun job; in a search (hparams_search=<method>) returns the trial's
    objective, the value the Optuna sweeper records (src.experiments.search), else None."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        return _job(cfg, run_dir)
    finally:
        run_lock.release(run_dir)  # taken by src.run.guard.RunFolderGuard or _job


def _job(cfg: DictConfig, run_dir: Path) -> float | None:
    """main()'s job in run_dir; a multirun job takes the folder's lock here, before it
    restarts an unfinished job."""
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
    multirun = HydraConfig.get().mode == RunMode.MULTIRUN
    if multirun:
        try:
            note = run_lock.claim(run_dir, create=not cfg.get("resume"))
        except RunError as e:
            raise SystemExit(f"error: {e}") from None
        if note:
            print(note, flush=True)
    if multirun and not cfg.get("resume"):
        try:  # an unfinished job of an earlier launch: restart it
            cleared = clear_run(run_dir)
        except RunError as e:
            raise SystemExit(f"error: {e}") from None
        if cleared:
            print(f"restarting the unfinished job in {run_dir} (deleted its "
                  f"{', '.join(cleared)})", flush=True)
    metrics = run(cfg, run_dir)
    if metrics:  # rank 0
        print(summary_line(run_dir, metrics))
        record_job(cfg, run_dir)
    return objective(cfg, run_dir)


def check_resume_argv(argv: list[str]) -> None:
    """SystemExit with one line when a `resume=true` command line carries an override that
    the default config cannot take (`dataset.path=X` of a dataset=npz run, without
    `dataset=npz`): Hydra would stop with its `+dataset.path` advice, which does not apply
    to a resume (its config is the saved one)."""
    overrides = [a for a in argv if not a.startswith("-")]
    if {"-m", "--multirun"} & set(argv) or not any(re.fullmatch(r"\+?resume=(?i:true)", a) for a in overrides):
        return
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    task = [o for o in overrides if not o.lstrip("+~").startswith("hydra.")]
    try:
        with initialize_config_dir(str(CONF), version_base="1.3"):
            compose("config", overrides=task)
    except HydraException as e:
        found = re.search(r"override '([^']+)'", str(e))
        given = next((o for o in task if found and o.lstrip("+~").split("=", 1)[0]
                      == found.group(1)), None)
        what = (f"{given} names a key the default config does not have" if given
                else f"the overrides do not apply to the default config "
                     f"({str(e).splitlines()[0]})")
        raise SystemExit(f"error: resume=true continues the run in hydra.run.dir with its "
                         f"saved run_config.yaml, but {what}; {resume_accepts()}: drop "
                         f"{given or 'that override'} (or name the config group it belongs "
                         "to, as the run was started)") from None


if __name__ == "__main__":
    check_resume_argv(sys.argv[1:])
    main()
