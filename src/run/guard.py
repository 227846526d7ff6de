"""A run folder is never overwritten or mixed with another run by accident.

A fresh `python -m src.train` into a folder that already holds a run is refused, naming the
folder: `resume=true` continues that run, `overwrite=true` replaces it (its artefacts are
deleted first, so TensorBoard never mixes the events of two runs; every one of them is
checked deletable before the first is deleted). `RunFolderGuard` (a Hydra callback,
conf/hydra/default.yaml) takes the folder's lock (src.run.lock: a second run into the folder
is refused while the first lives) and makes the checks before Hydra writes anything into
the folder, and keeps the run's own `.hydra/` files when it is resumed; train.py makes the
same checks for every other caller.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from src.run import lock as run_lock
from src.run.layout import RunDir
from src.run.load import RunError

# What a run writes into its folder (train.py, src.evaluate), besides Hydra's .hydra/ and log;
# EVIDENCE: what shows that a run trained or was scored there (run_config.yaml alone is left
# by a run refused before training, which may be retried in the same folder).
ARTEFACTS = ("run_config.yaml", "environment.json", "metrics.json", "checkpoints", "tb",
             "tsne.png", "anomaly_roc.png", "confusion_matrix.png", "anomaly_detector.npz",
             "anomaly_detector.json")
EVIDENCE = ("metrics.json", "checkpoints", "tb")
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")


def previous_run(run_dir: str | Path) -> list[str]:
    """The artefacts that show an earlier run in run_dir (empty: no run there)."""
    run_dir = Path(run_dir)
    return [name for name in EVIDENCE if (run_dir / name).exists()]


def check_fresh(run_dir: str | Path, resume: bool, overwrite: bool) -> None:
    """RunError when a fresh run (neither resume nor overwrite) would write into a folder that
    holds a run, when resume=true finds no run to continue, and when overwrite=true could not
    delete every artefact of the run there. The other ranks of a DDP run skip it: rank 0 made
    the check before it started them, and its loggers may have written there since."""
    if run_lock.other_rank():
        return
    found = previous_run(run_dir)
    if resume:
        check_resumable(run_dir)
    elif overwrite:
        check_deletable(run_dir)
    elif found:
        raise RunError(f"{run_dir} already holds a run ({', '.join(found)}); continue it with "
                       "resume=true, replace it with overwrite=true, or choose another "
                       "hydra.run.dir")


def check_resumable(run_dir: str | Path) -> None:
    """RunError when run_dir holds no run config to resume from."""
    path = RunDir(run_dir).run_config
    if not path.exists():
        raise RunError(f"resume=true, but {path} does not exist: nothing to resume in {run_dir}")


def _undeletable(path: Path) -> Path | None:
    """The first folder whose entries cannot be deleted when `path` (a file, a link or a
    whole tree) is: deleting an entry needs write and search permission on its folder."""
    folders = [path.parent]
    if path.is_dir() and not path.is_symlink():
        folders += [Path(root) for root, _, _ in os.walk(path)]
    need = os.W_OK | os.X_OK
    return next((f for f in folders if not os.access(f, need)
                 or (f != path.parent and not os.access(f, os.R_OK))), None)


def check_deletable(run_dir: str | Path) -> list[str]:
    """The artefacts of the run in run_dir (ARTEFACTS present); RunError when any of them
    cannot be deleted (checked for all before anything is deleted)."""
    run_dir = Path(run_dir)
    found = [name for name in ARTEFACTS if os.path.lexists(run_dir / name)]
    for name in found:
        folder = _undeletable(run_dir / name)
        if folder is not None:
            raise RunError(f"overwrite=true cannot delete {run_dir / name}: {folder} is not "
                           "writable by this user; nothing was deleted (fix the permissions or "
                           "choose another hydra.run.dir)")
    return found


def clear_run(run_dir: str | Path) -> list[str]:
    """Delete the artefacts of the run in run_dir (for overwrite=true); returns their names.
    RunError, before anything is deleted, when one of them cannot be deleted."""
    run_dir = Path(run_dir)
    found = check_deletable(run_dir)
    for name in found:
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
    return found


class RunFolderGuard(Callback):
    """Hydra callback for single runs, before Hydra writes `.hydra/` into the run folder:
    takes the folder's lock for the process' life (src.run.lock; a folder in use by another
    run is refused, naming its pid), refuses a fresh run into a folder holding a run, a resume
    of nothing and an overwrite that could not delete the run; for `resume=true` it puts the
    run's own `.hydra/` files back after Hydra has written those of the resuming command
    (src.evaluate and TSRep.from_run read them). src.train.main releases the lock."""

    def __init__(self) -> None:
        self.saved: dict[Path, bytes] = {}

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = Path(str(config.hydra.run.dir))
        resume = bool(config.get("resume"))
        try:
            if resume:
                check_resumable(run_dir)  # before the claim would make the folder
            note = run_lock.claim(run_dir)
            if note:
                print(note, flush=True)
            try:
                check_fresh(run_dir, resume, bool(config.get("overwrite")))
            except RunError:
                run_lock.release(run_dir)
                raise
        except RunError as e:
            print(f"error: {e}", file=sys.stderr, flush=True)
            raise SystemExit(1) from None
        if config.get("resume"):
            hydra_dir = run_dir / str(config.hydra.output_subdir or ".hydra")
            self.saved = {hydra_dir / name: (hydra_dir / name).read_bytes()
                          for name in HYDRA_FILES if (hydra_dir / name).is_file()}

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        for path, content in self.saved.items():
            path.write_bytes(content)
