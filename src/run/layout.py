"""Every path inside a run folder, named once.

    RunDir(path).checkpoint            checkpoints/last.ckpt (or .checkpoint_file(name))
    .metrics  .run_config  .environment  .tb  .hydra  .hydra_config  .overrides  .config
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

CHECKPOINT = "last.ckpt"


@dataclass(frozen=True)
class RunDir:
    """The files of one run of src.train (a light object: no I/O until asked)."""

    path: Path

    def __init__(self, path: str | Path) -> None:
        object.__setattr__(self, "path", Path(path))

    def checkpoint_file(self, name: str = CHECKPOINT) -> Path:
        return self.path / "checkpoints" / name

    @property
    def checkpoint(self) -> Path:
        """checkpoints/last.ckpt: written every checkpoint.every_n_steps and at the end."""
        return self.checkpoint_file()

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.json"

    @property
    def run_config(self) -> Path:
        """The config the run trains with (written by src.train, updated on resume)."""
        return self.path / "run_config.yaml"

    @property
    def environment(self) -> Path:
        return self.path / "environment.json"

    @property
    def tb(self) -> Path:
        return self.path / "tb"

    @property
    def hydra(self) -> Path:
        return self.path / ".hydra"

    @property
    def hydra_config(self) -> Path:
        return self.hydra / "config.yaml"

    @property
    def overrides(self) -> Path:
        """.hydra/overrides.yaml: the command line's overrides."""
        return self.hydra / "overrides.yaml"

    @property
    def config(self) -> Path:
        """The run's config file: run_config.yaml, else (folders of older versions, or made
        by Hydra alone) .hydra/config.yaml."""
        return self.run_config if self.run_config.is_file() else self.hydra_config

    def __str__(self) -> str:
        return str(self.path)


def summary_line(run_dir: Path, metrics: dict[str, Any]) -> str:
    """One line: run folder and headline metrics."""
    keys = ["cluster/nmi", "cluster/silhouette", "cluster/dbi", "anomaly/auroc", "classify/acc"]
    parts = [f"{k} {metrics[k]:.3f}" for k in keys if isinstance(metrics.get(k), float)]
    if metrics.get("skipped_metrics"):
        parts.append(f"({len(metrics['skipped_metrics'])} metrics skipped: see metrics.json "
                     "skipped_metrics)")
    return (f"run folder: {run_dir} | {metrics['steps']} steps in {metrics['train_time_s']:.0f} s"
            f" | " + " ".join(parts))
