"""The tuned comparison (campaign `tuned`): every method searched with one budget on the
validation split, the best configuration for each task retrained over seeds on the whole
training set and scored on test, beside the methods' default settings. Everything here is
read from the committed records alone:

- `results/tuned_search/runs.jsonl`: one record per search trial (validation scores);
- `results/tuned/runs.jsonl`: the retrains of the picked configurations (test scores);
- `results/methods`, `results/classification`: the default settings' runs (test scores);
  `results/tuned_defaults`: default-settings runs scored on test for this comparison where
  those campaigns did not score test (BorealTC's `methods` runs scored the train set only).

One set of trials serves the three tasks. A search's trials are all scored on every task
(clusterability: `cluster_test/nmi`, anomaly detection: `anomaly/auroc` where the dataset
has a nominal class, classification: `classify/acc`, all on the validation split), and each
task's best trial is picked from the same trials. With fewer trials than TPE's random
start-up (`n_startup_trials`, 10) the sampler never reads the values it is told, so three
searches with three objectives would propose exactly these configurations (the seed fixes
them): picking per task from one search is those three searches at a third of the cost
(tests/test_tuned.py checks that a study's first proposals do not depend on its values).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import statistics
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from src.evaluation.metrics import lower_is_better
from src.experiments.records import (
    IDENTITY_IGNORED,
    campaign_file,
    identity_overrides,
    override_key,
    read_records,
    results_root,
)
from src.experiments.search import configuration
from src.io.paths import PROJECT_ROOT

SEARCH_CAMPAIGN = "tuned_search"
CAMPAIGN = "tuned"
DEFAULT_CAMPAIGNS = ("methods", "tuned_defaults", "classification")
SEEDS = 5
# task -> the metric its search objective is (validation) and its table reports (test)
TASKS: dict[str, str] = {"clusterability": "cluster_test/nmi",
                         "anomaly": "anomaly/auroc",
                         "classification": "classify/acc"}
METHODS = ("tsrep", "tloss", "ts2vec", "tstcc", "incr_vae", "minirocket", "raw", "dtw_knn")
LEARNED = ("tsrep", "tloss", "ts2vec", "tstcc", "incr_vae")
# Overrides a retrain adds that do not change its numbers (beside IDENTITY_IGNORED)
RETRAIN_EXTRA = ("eval.plots",)


@dataclass
class Pick:
    """The best trial of one search for one task: its validation value and the override
    line that retrains it (model=<method> first, the dataset, every fixed and found value)."""

    dataset: str
    method: str
    task: str
    trial: int
    value: float
    line: tuple[str, ...]


@dataclass
class Search:
    """The trials of one (dataset, method) search, read from their records."""

    dataset: str
    method: str
    trials: list[dict[str, Any]] = field(default_factory=list)

    @property
    def cpu_s(self) -> float:
        """The trials' training + scoring wall time, summed (one thread each)."""
        return sum(_time(r) for r in self.trials)

    @property
    def steps(self) -> int:
        return sum(int(r["metrics"].get("steps") or 0) for r in self.trials)


def _time(record: dict[str, Any]) -> float:
    m = record["metrics"]
    return float(m.get("train_time_s") or 0.0) + float(m.get("eval_time_s") or 0.0)


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def trial_number(record: dict[str, Any]) -> int:
    """hparams.trial=<k> of a trial's overrides (-1 if absent)."""
    for o in record.get("overrides") or []:
        if override_key(o) == "hparams.trial":
            return int(o.partition("=")[2])
    return -1


def method_of(record: dict[str, Any]) -> str:
    return str(record["metrics"].get("model") or (record.get("choices") or {}).get("model"))


def config_line(record: dict[str, Any]) -> tuple[str, ...]:
    """The trial's configuration as a `python -m src.train` override line
    (src.experiments.search.configuration, without seed: the retrain sweeps it)."""
    return tuple(configuration(list(record.get("overrides") or []), method_of(record),
                               drop=("seed",)))


def searches(records: list[dict[str, Any]]) -> dict[tuple[str, str], Search]:
    """The search trials by (dataset, method); a pruned trial is kept for the compute it cost
    but never picked (pick_best)."""
    found: dict[tuple[str, str], Search] = {}
    for r in records:
        key = (str(r["metrics"].get("dataset")), method_of(r))
        found.setdefault(key, Search(*key)).trials.append(r)
    for s in found.values():
        s.trials.sort(key=trial_number)
    return found


def pick_best(search: Search) -> list[Pick]:
    """Each task's best trial of the search (by its validation metric; the lowest trial
    number on a tie); a task none of its trials scored (no nominal class, a classifier's
    clusterability) has no pick."""
    picks = []
    for task, metric in TASKS.items():
        done = [r for r in search.trials if _finite(r["metrics"].get(metric))
                and r["metrics"].get("pruned_at_step") is None]
        if not done:
            continue
        sign = 1.0 if lower_is_better(metric) else -1.0
        best = min(done, key=lambda r: (sign * r["metrics"][metric], trial_number(r)))
        picks.append(Pick(search.dataset, search.method, task, trial_number(best),
                          float(best["metrics"][metric]), config_line(best)))
    return picks


def line_identity(overrides: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """An override line as a retrain's record is matched to it: the records' identity
    (src.experiments.records.identity_overrides) without RETRAIN_EXTRA either."""
    return identity_overrides([o for o in overrides if override_key(o) not in RETRAIN_EXTRA])


def sweep_dir(pick: Pick, outputs: str | Path) -> Path:
    """outputs/tuned/<dataset>/<method>/<8 hex of the line>: one folder per distinct line."""
    digest = hashlib.sha1(" ".join(line_identity(pick.line)).encode()).hexdigest()[:8]
    return Path(outputs) / "tuned" / pick.dataset / pick.method / digest


def retrain_command(pick: Pick, outputs: str | Path, root: str | Path,
                    seeds: int = SEEDS) -> list[str]:
    """The multirun that retrains a pick with `seeds` seeds on the whole training set,
    scored on test, recorded in the `tuned` campaign under root."""
    return ["-m", "src.train", "-m", *pick.line, f"seed={','.join(map(str, range(seeds)))}",
            f"results={CAMPAIGN}", f"results_root={root}", "eval.plots=false",
            f"hydra.sweep.dir={sweep_dir(pick, outputs)}", "hydra.sweep.subdir=seed${seed}"]


@dataclass
class Campaign:
    """The records of the comparison, read once."""

    searches: dict[tuple[str, str], Search]
    retrains: list[dict[str, Any]]
    defaults: list[dict[str, Any]]
    problems: list[str]

    def picks(self, dataset: str | None = None, method: str | None = None) -> list[Pick]:
        return [p for (d, m), s in sorted(self.searches.items())
                if dataset in (None, d) and method in (None, m) for p in pick_best(s)]

    def retrained(self, pick: Pick) -> list[dict[str, Any]]:
        """The `tuned` records of the pick's line (one per seed)."""
        want = line_identity(pick.line)
        return [r for r in self.retrains if line_identity(r.get("overrides") or []) == want]


def load(root: str | Path | None = None, search: str = SEARCH_CAMPAIGN) -> Campaign:
    """The campaign's records under root (default: the project's results/); search: the
    campaign holding the search trials."""
    root = Path(root) if root is not None else results_root()
    problems: list[str] = []

    def read(campaign: str) -> list[dict[str, Any]]:
        path = campaign_file(campaign, root)
        if not path.is_file():
            return []
        records, bad = read_records(path)
        problems.extend(bad)
        return records

    defaults = [r for c in DEFAULT_CAMPAIGNS for r in read(c)]
    return Campaign(searches(read(search)), read(CAMPAIGN), defaults, problems)


# --- the default settings' runs ------------------------------------------------------------

# overrides a default run may carry (anything else, e.g. dataset.problems=[lp1], makes it
# another configuration)
DEFAULT_KEYS = ("experiment", "dataset", "model", "classification", "seed", *IDENTITY_IGNORED)


# a method's default settings in the `classification` campaign (conf/classification/): the
# last fallback where neither `methods` nor `tuned_defaults` scored a task
DEFAULT_CLASSIFICATION = {"tsrep": "tsrep_l100", "minirocket": "minirocket"}


def default_runs(campaign: Campaign, dataset: str, method: str,
                 metric: str) -> list[dict[str, Any]]:
    """The default-settings records of a method on a dataset: models from `methods`
    (paper_anomaly: every task scored), DTW-1NN from `classification`. A method none of
    whose `methods` runs scored `metric` takes the first campaign that did:
    `tuned_defaults` (default settings scored on test for this comparison), then its default
    configuration in `classification` (DEFAULT_CLASSIFICATION)."""
    def runs(wanted: str, choice: str | None = None) -> list[dict[str, Any]]:
        out = []
        for r in campaign.defaults:
            if r.get("campaign") != wanted or str(r["metrics"].get("dataset")) != dataset:
                continue
            if method_of(r) != method:
                continue
            if choice is not None and (r.get("choices") or {}).get("classification") != choice:
                continue
            if all(override_key(o) in DEFAULT_KEYS for o in r.get("overrides") or []):
                out.append(r)
        return out

    if method == "dtw_knn":
        return runs("classification")
    found = runs("methods")
    choice = DEFAULT_CLASSIFICATION.get(method)
    for candidate in (found, runs("tuned_defaults"),
                      runs("classification", choice) if choice is not None else []):
        if any(_finite(r["metrics"].get(metric)) for r in candidate):
            return candidate
    return found


def stats(records: list[dict[str, Any]], metric: str) -> tuple[float, float, int] | None:
    """(mean, sample std (nan for one value), n) of metric over records; None without one."""
    values = [float(r["metrics"][metric]) for r in records if _finite(r["metrics"].get(metric))]
    if not values:
        return None
    std = statistics.stdev(values) if len(values) > 1 else math.nan
    return statistics.fmean(values), std, len(values)


def _cell(s: tuple[float, float, int] | None, bold: bool = False) -> str:
    if s is None:
        return "-"
    mean, std, n = s
    text = f"{mean:.3f}" if math.isnan(std) else f"{mean:.3f} ± {std:.3f}"
    text = f"**{text}**" if bold else text
    return text if n == SEEDS else f"{text} (n={n})"


def task_columns(campaign: Campaign, dataset: str) -> list[str]:
    """The tasks any search on the dataset scored (anomaly only with a nominal class)."""
    tasks = {p.task for p in campaign.picks(dataset)}
    return [t for t in TASKS if t in tasks]


def table(campaign: Campaign, dataset: str) -> list[str]:
    """The markdown table of one dataset: per method and task, the default settings' test
    score and the tuned one (the task's pick retrained, mean ± std over seeds; the best
    tuned mean of each task in bold), and what the search cost."""
    tasks = task_columns(campaign, dataset)
    picks = {(p.method, p.task): p for p in campaign.picks(dataset)}
    tuned: dict[tuple[str, str], tuple[float, float, int] | None] = {}
    default: dict[tuple[str, str], tuple[float, float, int] | None] = {}
    for m in METHODS:
        for t in tasks:
            default[m, t] = stats(default_runs(campaign, dataset, m, TASKS[t]), TASKS[t])
            if m == "raw":  # nothing to tune: its default is its tuned row
                tuned[m, t] = default[m, t]
            elif (m, t) in picks:
                tuned[m, t] = stats(campaign.retrained(picks[m, t]), TASKS[t])
            else:
                tuned[m, t] = None
    best = {t: max((tuned[m, t][0] for m in METHODS if tuned[m, t] is not None),
                   default=None) for t in tasks}
    head = ["method"]
    for t in tasks:
        head += [f"{TASKS[t]} default", f"{TASKS[t]} tuned"]
    head += ["search trials", "search steps", "search CPU min", "retrain CPU min"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in METHODS:
        search = campaign.searches.get((dataset, m))
        if search is None and m != "raw" and not any(default[m, t] for t in tasks):
            continue
        row = [m]
        for t in tasks:
            row += [_cell(default[m, t]),
                    _cell(tuned[m, t], tuned[m, t] is not None and tuned[m, t][0] == best[t])]
        lines_done = {line_identity(p.line): p for t in tasks
                      if (p := picks.get((m, t))) is not None}
        retrain_s = sum(_time(r) for p in lines_done.values() for r in campaign.retrained(p))
        if search is None:
            row += ["no knobs" if m == "raw" else "-", "-", "-", "-"]
        else:
            row += [str(len(search.trials)), str(search.steps), f"{search.cpu_s / 60:.1f}",
                    f"{retrain_s / 60:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def picks_table(campaign: Campaign, dataset: str) -> list[str]:
    """Which trial each task picked, its validation value, how many of the search's trials
    reached that value too (a tie is broken by the lower trial number: a saturated
    validation split cannot rank configurations), and the seeds retrained."""
    lines = ["| method | task | trial | validation value | trials at that value | "
             "retrained seeds |", "|---|---|---|---|---|---|"]
    for p in campaign.picks(dataset):
        trials = campaign.searches[p.dataset, p.method].trials
        tied = sum(1 for r in trials if r["metrics"].get("pruned_at_step") is None
                   and _finite(r["metrics"].get(TASKS[p.task]))
                   and abs(float(r["metrics"][TASKS[p.task]]) - p.value) < 1e-9)
        lines.append(f"| {p.method} | {p.task} | {p.trial} | {p.value:.4f} | "
                     f"{tied} of {len(trials)} | {len(campaign.retrained(p))} |")
    return lines


def distinct_picks(picks: list[Pick]) -> list[tuple[Pick, list[str]]]:
    """One pick per distinct line, with the tasks that picked it."""
    by_line: dict[tuple[str, ...], list[Pick]] = defaultdict(list)
    for p in picks:
        by_line[line_identity(p.line)].append(p)
    return [(ps[0], [p.task for p in ps]) for ps in by_line.values()]


# --- the command line (src.tuned) -------------------------------------------------------------

def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m src.tuned",
                                description="The tuned comparison: picks, retrains, tables.")
    p.add_argument("action", choices=("plan", "retrain", "table"),
                   help="plan: each search's picks and what is retrained; retrain: run the "
                        "retrains not yet recorded; table: the markdown table of --dataset")
    p.add_argument("--dataset", default=None, help="one dataset (default: every searched one)")
    p.add_argument("--method", default=None, help="plan / retrain: one method (default: all)")
    p.add_argument("--results", type=Path, default=None,
                   help="the records root (default: the project's results/)")
    p.add_argument("--outputs", type=Path, default=PROJECT_ROOT / "outputs",
                   help="where retrain run folders go (default: outputs/)")
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per retrain ({SEEDS})")
    p.add_argument("--dry-run", action="store_true", help="retrain: print the commands only")
    p.add_argument("--picks", action="store_true",
                   help="table: which trial each task picked, instead")
    p.add_argument("--search", default=SEARCH_CAMPAIGN,
                   help=f"the campaign of the search trials ({SEARCH_CAMPAIGN})")
    return p


def table_lines(argv: list[str], root: str | Path = PROJECT_ROOT) -> list[str]:
    """The lines `python -m src.tuned table <argv>` prints (src.doc_tables checks them);
    a relative --results is read under root (default: <root>/results)."""
    args = parser().parse_args(["table", *argv])
    if not args.dataset:
        raise SystemExit("error: python -m src.tuned table needs --dataset <name>")
    results = Path(root) / (args.results or "results")
    campaign = load(results, args.search)
    if not any(d == args.dataset for d, _ in campaign.searches):
        raise SystemExit(f"error: no search of dataset {args.dataset} is recorded in "
                         f"{results / args.search}")
    return (picks_table if args.picks else table)(campaign, args.dataset)
