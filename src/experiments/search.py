"""Hyperparameter search on the project's Optuna sweeper: the job side and the sweep's end.

    python -m src.train -m hparams_search=<method> dataset=<name> [hydra.sweeper.n_trials=N]

conf/hparams_search/<method>.yaml holds a method's search space (hydra.sweeper.params) on top
of conf/hparams_search/common.yaml: the sweeper (src.experiments.optuna_sweeper: TPE seeded
by `seed`, a persistent study in <sweep dir>/optuna.db, a median pruner), the budget
(`hydra.sweeper.n_trials` and `hparams.max_steps`, the same for every method),
`dataset.val_fraction` (the validation split that replaces the test set:
src/data/val_split.py), the pruning callback (src.callbacks.pruning) and SearchCallback.

Each trial is one run of src.train in <sweep dir>/trial<k>, k its Optuna trial number
(hparams.trial). Before training, check_search refuses a search that could read the test set
or name an objective the run does not compute; after it, `objective` gives the sweeper
metrics.json[hparams.objective] (NaN, a failed trial for Optuna, when the metric is
undefined). At the end SearchCallback writes best_overrides.txt (a ready-to-run override
line), best_config.yaml, and with `hparams.final=true` retrains that line on the whole
training set, scored on test, in <sweep dir>/best_final. A pruned trial (metrics.json
pruned_at_step) is never the best: it trained fewer steps than its configuration says.

train.py hooks: main() calls `check_search(cfg, run_dir)` first and returns
`objective(cfg, run_dir)`.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from src.callbacks.pruning import PRUNED_KEY
from src.evaluation.metrics import lower_is_better
from src.io.commands import python
from src.run.config_checks import ConfigError
from src.run.layout import RunDir, summary_line

BEST_OVERRIDES = "best_overrides.txt"
BEST_CONFIG = "best_config.yaml"
FINAL_DIR = "best_final"
OPTUNA_RESULTS = "optimization_results.yaml"  # written by src.experiments.optuna_sweeper
# Overrides of a trial that belong to the search, not to the configuration it found.
SEARCH_KEYS = ("hparams_search", "hparams.", "hydra.", "dataset.val_fraction",
               "dataset.val_seed")
# Overrides that name the records campaign of the search's trials
RECORD_KEYS = ("results", "results_root")


class SearchError(ConfigError):
    """A search that could read the test set, or whose objective cannot be computed."""


def in_search(cfg: DictConfig) -> bool:
    """Whether cfg is a trial of a search (hparams_search=<method> sets hparams.search)."""
    return bool(OmegaConf.select(cfg, "hparams.search", default=False))


def check_search(cfg: DictConfig, run_dir: str | Path) -> None:
    """For train.py's main(), before anything else: nothing outside a search. In a search,
    raise SearchError when the run would read the test set (no dataset.val_fraction), when
    the model is not the one the search space is for, when hparams.objective is not a metric
    this run computes (src.experiments.sweep.required_keys), or when hparams.direction does not suit it.

    A trial folder holding a run of another configuration (a rerun into the same sweep folder
    whose sampler proposed something else) is emptied, so the trial is trained anew rather
    than skipped as finished."""
    if not in_search(cfg):
        return
    from src.evaluation.metrics import required_keys
    from src.run.guard import clear_run

    hp = cfg.hparams
    if cfg.dataset.get("val_fraction") is None:
        raise SearchError("a search is scored on a validation split, and "
                          "dataset.val_fraction=null would score it on the test set; set "
                          "dataset.val_fraction (e.g. 0.2)")
    method = hp.get("method")
    if method and cfg.model.name != method:
        raise SearchError(f"hparams_search={method} is the search space of model {method}, "
                          f"but the model is {cfg.model.name}; use "
                          f"hparams_search={cfg.model.name} (conf/hparams_search/)")
    available = sorted(required_keys(cfg) - {"dataset", "model", "seed"})
    if hp.objective not in available:
        raise SearchError(f"hparams.objective={hp.objective} is not a metric of this run; "
                          f"choose one of {', '.join(available)}")
    if hp.direction not in ("maximize", "minimize"):
        raise SearchError(f"hparams.direction={hp.direction}: maximize or minimize")
    if (hp.direction == "minimize") != lower_is_better(str(hp.objective)):
        better = "lower" if lower_is_better(str(hp.objective)) else "higher"
        raise SearchError(f"hparams.direction={hp.direction}, but {better} is better for "
                          f"{hp.objective}")
    files = RunDir(run_dir)
    if files.run_config.is_file():
        saved = OmegaConf.to_container(OmegaConf.load(files.run_config), resolve=False)
        if saved != OmegaConf.to_container(cfg, resolve=False):
            cleared = clear_run(run_dir)
            print(f"{run_dir} held a run of another configuration; deleted its "
                  f"{', '.join(cleared)}", flush=True)


def objective(cfg: DictConfig, run_dir: str | Path) -> float | None:
    """For train.py's main(): the value the Optuna sweeper records for this trial, read from
    run_dir/metrics.json (so a trial skipped as finished gives its value too); None outside a
    search. An undefined metric (listed in skipped_metrics) gives NaN, which Optuna records as
    a failed trial. Raises SearchError when the run left no metrics.json."""
    if not in_search(cfg):
        return None
    path = RunDir(run_dir).metrics
    if not path.is_file():
        raise SearchError(f"{run_dir}: no metrics.json, so no value of {cfg.hparams.objective}")
    metrics = json.loads(path.read_text())
    value = metrics.get(cfg.hparams.objective)
    if not isinstance(value, int | float) or not math.isfinite(value):
        why = (metrics.get("skipped_metrics") or {}).get(cfg.hparams.objective, "not computed")
        print(f"{run_dir}: {cfg.hparams.objective} is undefined ({why}); Optuna records a "
              "failed trial", flush=True)
        return math.nan
    print(f"trial value: {cfg.hparams.objective} = {value:.6g} (validation split)", flush=True)
    return float(value)


@dataclass
class Trial:
    """One trial of a search folder, read back from its run folder."""

    number: int
    folder: Path
    overrides: list[str]
    params: dict[str, Any]
    value: float | None
    objective: str
    direction: str
    model_choice: str | None
    notes: dict[str, Any] = field(default_factory=dict)
    pruned_at: int | None = None  # the step the pruner stopped it at

    @property
    def complete(self) -> bool:
        """A finite value of a trial that ran to its end (not pruned)."""
        return self.pruned_at is None and self.value is not None and math.isfinite(self.value)


def _split(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


SWEEP = re.compile(r"^(choice|range|interval|int|float|tag|shuffle|sort)\(")


def _swept(hydra: dict[str, Any], sweep_dir: str | Path) -> set[str]:
    """The keys a search sampled: hydra.sweeper.params' (null dropped) and the command line's
    sweeps (<sweep dir>/multirun.yaml), less the keys the command line fixed."""
    keys = {k for k, v in ((hydra.get("sweeper") or {}).get("params") or {}).items()
            if v is not None}
    path = Path(sweep_dir) / "multirun.yaml"
    if path.is_file():
        task = ((yaml.safe_load(path.read_text()).get("hydra") or {}).get("overrides")
                or {}).get("task") or []
        for o in task:
            key, value = _split(o)
            (keys.add if SWEEP.match(value.strip()) else keys.discard)(key)
    return keys


def read_trials(sweep_dir: str | Path) -> list[Trial]:
    """The trials of a search folder (every <sweep dir>/*/ with .hydra/hydra.yaml and
    hparams.search in its run config), by trial number (hparams.trial; Hydra's job number
    for a folder of the old sweeper); value None for a trial that left no finite objective
    (a trial killed while training among them). params are the trial's values of the swept
    keys."""
    trials = []
    for hydra_file in sorted(Path(sweep_dir).glob("*/.hydra/hydra.yaml")):
        folder = hydra_file.parents[1]
        cfg_path = RunDir(folder).config
        if not cfg_path.is_file():
            continue
        cfg = OmegaConf.load(cfg_path)
        if not in_search(cfg):
            continue
        hydra = yaml.safe_load(hydra_file.read_text())["hydra"]
        overrides = list(yaml.safe_load((folder / ".hydra" / "overrides.yaml").read_text()))
        swept = _swept(hydra, sweep_dir)
        params = {}
        for o in overrides:
            key, value = _split(o)
            if key in swept:
                params[key] = yaml.safe_load(value)
        value, pruned = None, None
        metrics_path = RunDir(folder).metrics
        if metrics_path.is_file():
            metrics = json.loads(metrics_path.read_text())
            v = metrics.get(cfg.hparams.objective)
            value = float(v) if isinstance(v, int | float) else None
            pruned = metrics.get(PRUNED_KEY)
        number = OmegaConf.select(cfg, "hparams.trial", default=None)
        trials.append(Trial(int(hydra["job"]["num"] if number is None else number), folder,
                            overrides, params, value,
                            str(cfg.hparams.objective), str(cfg.hparams.direction),
                            (hydra.get("runtime") or {}).get("choices", {}).get("model"),
                            pruned_at=None if pruned is None else int(pruned)))
    return sorted(trials, key=lambda t: t.number)


def best_trial(trials: list[Trial]) -> Trial:
    """The complete (not pruned) trial with the best value (the first one on a tie). Raises
    SearchError when no trial completed."""
    done = [t for t in trials if t.complete]
    if not done:
        raise SearchError("no trial of this search has a value of its objective")
    sign = -1.0 if done[0].direction == "maximize" else 1.0
    return min(done, key=lambda t: (sign * t.value, t.number))


def configuration(overrides: list[str], model_choice: str | None,
                  drop: tuple[str, ...] = ()) -> list[str]:
    """A trial's overrides as the configuration it found: without the search's own keys
    (SEARCH_KEYS), the campaign it was recorded in (RECORD_KEYS: a retrain is not one of
    the search's trials) and the keys in drop; model=<model_choice> first."""
    kept = [o for o in overrides if not _split(o)[0].startswith(SEARCH_KEYS)
            and _split(o)[0] not in (*RECORD_KEYS, *drop)]
    if model_choice and not any(_split(o)[0] == "model" for o in kept):
        kept.insert(0, f"model={model_choice}")
    return kept


def best_overrides(trial: Trial) -> list[str]:
    """The trial's configuration (`configuration`): model=<it> first, then the dataset and
    every fixed override, then the found values. Run as `python -m src.train <these>`:
    trained on the whole training set, scored on test."""
    return configuration(trial.overrides, trial.model_choice)


def write_best(sweep_dir: str | Path) -> tuple[Trial, list[str]]:
    """Write <sweep dir>/best_overrides.txt (one line) and best_config.yaml (objective,
    direction, value, trial, its params and the override line); return (best trial, line)."""
    sweep_dir = Path(sweep_dir)
    trials = read_trials(sweep_dir)
    best = best_trial(trials)
    line = best_overrides(best)
    (sweep_dir / BEST_OVERRIDES).write_text(" ".join(line) + "\n")
    summary = {
        "objective": best.objective, "direction": best.direction, "value": best.value,
        "trial": best.number, "folder": str(best.folder), "params": best.params,
        "overrides": line, "command": "python -m src.train " + " ".join(line),
        "trials": len(trials), "complete": sum(t.complete for t in trials),
        "pruned": sum(t.pruned_at is not None for t in trials),
    }
    (sweep_dir / BEST_CONFIG).write_text(yaml.safe_dump(summary, sort_keys=False))
    return best, line


def final_retrain(sweep_dir: str | Path, line: list[str],
                  searchpath: list[str] | None = None) -> dict[str, Any]:
    """Train the best override line in <sweep dir>/best_final (the whole training set, scored
    on test) and return its metrics.json object. It runs as `python -m src.train <line>` in a
    child process, exactly as a user would rerun it (with the running app's extra config
    search path, if any)."""
    run_dir = Path(sweep_dir) / FINAL_DIR
    extra = [f"hydra.searchpath=[{','.join(searchpath)}]"] if searchpath else []
    cmd = [sys.executable, "-m", "src.train", *line, *extra, f"hydra.run.dir={run_dir}"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SearchError(f"the final retrain failed ({' '.join(cmd[1:])}):\n"
                          f"{res.stderr.strip()[-2000:]}")
    return json.loads(RunDir(run_dir).metrics.read_text())


def unfinished_trials(sweep_dir: str | Path) -> int:
    """The trials RUNNING or WAITING in the study named by <sweep dir>/optimization_results.yaml
    (0 when there is none: a folder of the old sweeper)."""
    path = Path(sweep_dir) / OPTUNA_RESULTS
    saved = yaml.safe_load(path.read_text()) if path.is_file() else None
    if not saved or "storage" not in saved:
        return 0
    import optuna
    from optuna.trial import TrialState

    study = optuna.load_study(study_name=saved["study"], storage=saved["storage"])
    return len(study.get_trials(deepcopy=False,
                                states=(TrialState.RUNNING, TrialState.WAITING)))


class SearchCallback(Callback):
    """At the end of a search (hydra.callbacks.search in conf/hparams_search/common.yaml):
    write best_overrides.txt and best_config.yaml into the sweep folder, print them, and
    with hparams.final=true retrain the best configuration on the whole training set, scored
    on test, in <sweep dir>/best_final (its scores are added to best_config.yaml)."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        try:
            best, line = write_best(sweep_dir)
        except SearchError as e:  # every trial failed (or was pruned): not a success
            raise SystemExit(f"error: search {sweep_dir}: {e} (each trial's failure is "
                             "printed above; its run folder holds the log)") from None
        print(f"search: best trial {best.number} ({best.folder.name}): {best.objective} = "
              f"{best.value:.6g} on the validation split", flush=True)
        print(f"search: {sweep_dir / BEST_OVERRIDES}: {' '.join(line)}", flush=True)
        if not OmegaConf.select(config, "hparams.final", default=False):
            print(f"search: to score it on test: {python()} -m src.train $(cat "
                  f"{sweep_dir / BEST_OVERRIDES})", flush=True)
            return
        busy = unfinished_trials(sweep_dir)
        if busy:  # another worker of the study: the last one to end retrains
            print(f"search: {busy} trials of the study are still running or queued (another "
                  "worker); the final retrain is left to the worker that ends last", flush=True)
            return
        try:
            metrics = final_retrain(sweep_dir, line,
                                    list(OmegaConf.select(config, "hydra.searchpath") or []))
        except SearchError as e:
            print(f"search: {e}", flush=True)
            return
        summary = yaml.safe_load((sweep_dir / BEST_CONFIG).read_text())
        summary["final"] = {"folder": str(sweep_dir / FINAL_DIR),
                            best.objective: metrics.get(best.objective),
                            "note": "trained on all of train, scored on the test set"}
        (sweep_dir / BEST_CONFIG).write_text(yaml.safe_dump(summary, sort_keys=False))
        print(f"search: final retrain (test set): {summary_line(sweep_dir / FINAL_DIR, metrics)}",
              flush=True)
