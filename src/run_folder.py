"""A run folder is never overwritten or mixed with another run by accident.

A fresh `python -m src.train` into a folder that already holds a run is refused, naming the
folder: `resume=true` continues that run, `overwrite=true` replaces it (its artefacts are
deleted first, so TensorBoard never mixes the events of two runs). `RunFolderGuard` (a
Hydra callback, conf/hydra/default.yaml) makes the check before Hydra writes anything into
the folder, and keeps the run's own `.hydra/` files when it is resumed; train.py makes the
same check for every other caller.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from src.runs import RunError

# What a run writes into its folder (train.py, src.evaluate), besides Hydra's .hydra/ and log;
# EVIDENCE: what shows that a run trained or was scored there (run_config.yaml alone is left
# by a run refused before training, which may be retried in the same folder).
ARTEFACTS = ("run_config.yaml", "environment.json", "metrics.json", "checkpoints", "tb",
             "tsne.png", "anomaly_roc.png", "confusion_matrix.png")
EVIDENCE = ("metrics.json", "checkpoints", "tb")
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")


def previous_run(run_dir: str | Path) -> list[str]:
    """The artefacts that show an earlier run in run_dir (empty: no run there)."""
    run_dir = Path(run_dir)
    return [name for name in EVIDENCE if (run_dir / name).exists()]


def check_fresh(run_dir: str | Path, resume: bool, overwrite: bool) -> None:
    """RunError when a fresh run (neither resume nor overwrite) would write into a folder that
    holds a run."""
    found = previous_run(run_dir)
    if found and not resume and not overwrite:
        raise RunError(f"{run_dir} already holds a run ({', '.join(found)}); continue it with "
                       "resume=true, replace it with overwrite=true, or choose another "
                       "hydra.run.dir")


def clear_run(run_dir: str | Path) -> list[str]:
    """Delete the artefacts of the run in run_dir (for overwrite=true); returns their names."""
    run_dir = Path(run_dir)
    found = [name for name in ARTEFACTS if (run_dir / name).exists()]
    for name in found:
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
    return found


class RunFolderGuard(Callback):
    """Hydra callback for single runs: refuses a fresh run into a folder holding a run before
    Hydra writes `.hydra/` there, and for `resume=true` puts the run's own `.hydra/` files back
    after Hydra has written those of the resuming command (src.evaluate and TSRep.from_run
    read them)."""

    def __init__(self) -> None:
        self.saved: dict[Path, bytes] = {}

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = Path(str(config.hydra.run.dir))
        try:
            check_fresh(run_dir, bool(config.get("resume")), bool(config.get("overwrite")))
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
