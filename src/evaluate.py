"""Score a run on the downstream tasks its dataset config enables: `python -m src.evaluate run_dir=<run>`.

The command line over src.run.scoring, which encodes the run's train and test sets, runs
clusterability (train and test), anomaly detection and classification
(src/evaluation/tasks.py), writes tsne.png / anomaly_roc.png / confusion_matrix.png into the
run folder, and merges the metrics into <run>/metrics.json (atomically) and <run>/tb
(scalars, figures, the embedding projector). Extra `key=value` arguments override the run's
config, e.g. `dataset.eval.cv10=true`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from omegaconf import OmegaConf

from src.data.series import DataError
from src.io.commands import exit_on_help
from src.io.console import cli_logging
from src.run.load import RunError, load_config
from src.run.loggers import log_final_scores
from src.run.scoring import evaluate_after_train, evaluate_run, merge_metrics, represent

__all__ = ["evaluate_after_train", "evaluate_run", "main", "merge_metrics", "represent"]


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    usage = "usage: python -m src.evaluate run_dir=<run folder> [key=value ...]"
    bad = [a for a in argv if "=" not in a]
    if bad:
        raise SystemExit(f"{usage}\nerror: arguments must be key=value; got {bad}")
    args = OmegaConf.from_dotlist(argv)
    if "run_dir" not in args:
        raise SystemExit(usage)
    run_dir = Path(args.pop("run_dir"))
    # the stage lines on the console and appended to the run's train.log
    cli_logging(str(run_dir / "train.log") if run_dir.is_dir() else None)
    try:
        cfg = OmegaConf.merge(load_config(run_dir), args)
        metrics = evaluate_run(run_dir, cfg=cfg)
        log_final_scores(cfg, run_dir, metrics)
    except (DataError, RunError) as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps(metrics, indent=2, sort_keys=True))


if __name__ == "__main__":
    main()
