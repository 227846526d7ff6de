"""Tables of a multirun folder or a campaign's records: `python -m src.report <folder>
[--paper] [--metrics a,b/] [--where key=value ...] [--over key ...]`.

<folder> is an outputs/ (multirun) folder, or results/<campaign> whose runs.jsonl (src.experiments.records)
gives the runs; the same runs give the same tables either way. Writes into the folder: report.md and report.csv (one row per configuration, its seeds
grouped: mean ± sample std (ddof 1) over the seeds with n, the best mean per column and
dataset marked, a training-time column) and one bar plot per metric, report_<metric>.png.
A configuration is a run's overrides (.hydra/overrides.yaml) without `seed` and the keys of
src.experiments.records.IDENTITY_IGNORED (threads, launcher, data paths), in sorted order, on one data:
runs of different data (src.experiments.records.data_identity: a fingerprint of the files, else their
paths) are different rows, never pooled, and where one dataset name stands for several data
the dataset column says which (`npz (a.npz)`). A folder holding runs.jsonl is reported from
its records; run folders beside it that are not recorded are named in a warning. A run
folder whose metrics.json is unreadable is left out with a warning naming the file. The
report warns when one table mixes code versions (the src/ + conf/ hash), library versions, CPU
models or thread counts, or a row holds one seed twice. The columns are
the experiment's `report.metrics` (conf/experiment/*.yaml), else every metric found;
--metrics picks others (an entry ending in "/" takes every metric with that prefix).
--paper adds the paper's published numbers (src/experiments/paper_numbers.py) for the paper's datasets.
--where key=value (repeatable) keeps the runs whose overrides hold it, e.g. the default bank
mode's rows of a campaign that holds three; key!=value the runs without that override; !key
the runs that leave key at its default (e.g. --where '!dataset.problems': every UCI problem).
--over key (repeatable) drops key from the configuration too, pooling its values like seeds:
--over dataset.fold gives one row per configuration, mean ± std over the folds.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from src.evaluation.metrics import lower_is_better
from src.experiments import paper_numbers, records
from src.experiments.sweep import finished
from src.io.commands import python
from src.run.layout import RunDir

TIME = "train_time_s"


@dataclass
class Run:
    """One run folder: its metrics.json (empty if absent), overrides and group choices."""

    path: Path
    metrics: dict[str, Any]
    overrides: list[str]
    choices: dict[str, str]
    job_num: int | None
    report_metrics: list[str]
    finished: bool
    environment: dict[str, Any] = field(default_factory=dict)  # environment.json, no code
    code: dict[str, Any] = field(default_factory=dict)  # commit, dirty, source_hash
    threads: int | None = None
    data: dict[str, Any] = field(default_factory=dict)  # src.experiments.records.data_identity


def dataset_name(run: Run) -> str:
    """The run's dataset name (metrics.json's, else its dataset choice; "" if neither)."""
    return str(run.metrics.get("dataset") or run.choices.get("dataset") or "")


@dataclass
class Row:
    """One configuration on one data: its runs (seeds) and per-metric values. data: the
    src.experiments.records.data_key of its runs; shown: the dataset column where one name stands for
    several data in the table (else the name)."""

    key: tuple[str, ...]
    runs: list[Run] = field(default_factory=list)
    label: str = ""
    data: str = ""
    shown: str = ""

    @property
    def name(self) -> str:
        names = [n for n in map(dataset_name, self.runs) if n]
        return max(set(names), key=names.count) if names else ""

    @property
    def dataset(self) -> str:
        return self.shown or self.name

    @property
    def paper_row(self) -> str:
        """The row's key in src.experiments.paper_numbers: the ablation or classification choice, else
        the model name."""
        for group in ("ablation", "classification"):
            for run in self.runs:
                if run.choices.get(group):
                    return f"{group}/{run.choices[group]}"
        models = [r.metrics.get("model") or r.choices.get("model") for r in self.runs]
        return next((m for m in models if m), "")

    def stats(self, metric: str) -> tuple[float, float, int]:
        """(mean, sample std (ddof 1; nan for n < 2), n) over the seeds that have `metric`."""
        mean, std, n = summary([self], [metric]).iloc[0]
        return float(mean), float(std), int(n)


def _number(value: Any) -> float:
    """A metric value as a float: nan for a missing, non-numeric, boolean or infinite one."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else math.nan


def frame(rows: list[Row], metrics: list[str]) -> pd.DataFrame:
    """One line per run, indexed by its configuration (the row's number and label), dataset
    and seed; a column per metric (nan where the run has no finite number)."""
    index = pd.MultiIndex.from_tuples(
        [(i, row.label, row.dataset,
          seed if isinstance(seed := run.metrics.get("seed"), int) else None)
         for i, row in enumerate(rows) for run in row.runs],
        names=["row", "configuration", "dataset", "seed"])
    values = [[_number(run.metrics.get(m)) for m in metrics] for row in rows for run in row.runs]
    return pd.DataFrame(values, index=index, columns=metrics, dtype=float)


def summary(rows: list[Row], metrics: list[str]) -> pd.DataFrame:
    """Per row (index: its number) and metric: mean, sample std (ddof 1; nan for n < 2) and
    count of the runs with the metric; columns (metric, "mean" | "std" | "count")."""
    return frame(rows, metrics).groupby(level="row").agg(["mean", "std", "count"])


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text()) if path.exists() else None
    except (OSError, yaml.YAMLError):
        return None


def _read_json_object(path: Path) -> dict[str, Any]:
    """A JSON object file's content; {} when it is absent, unreadable or not an object."""
    try:
        value = json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _read_run(path: Path) -> Run:
    """The run folder `path`; records.RecordError when its metrics.json exists but is not a
    JSON object (the run cannot be reported)."""
    metrics = records.read_json(path / "metrics.json") if (path / "metrics.json").exists() \
        else {}
    overrides = _read_yaml(path / ".hydra" / "overrides.yaml") or []
    hydra = (_read_yaml(path / ".hydra" / "hydra.yaml") or {}).get("hydra", {})
    choices = {k: str(v) for k, v in (hydra.get("runtime", {}).get("choices") or {}).items()
               if v is not None and not k.startswith("hydra/")}
    _choices_from(overrides, choices)
    job = hydra.get("job", {}).get("num")
    config = _read_yaml(RunDir(path).config) or {}
    report_metrics = list((config.get("report") or {}).get("metrics") or [])
    done = bool(metrics)
    if done and (path / ".hydra" / "config.yaml").exists():
        try:
            done = finished(path)
        except Exception:  # a config this version cannot read: metrics.json decides
            pass
    env = _read_json_object(path / "environment.json")
    code = env.pop("code", None) or {}
    data = metrics.get("data")  # written at training time where src.train does
    if not isinstance(data, dict):
        data = records.data_identity(config) if config else \
            records.data_of_overrides([str(o) for o in overrides])
    return Run(path, metrics, [str(o) for o in overrides], choices,
               int(job) if isinstance(job, int) else None, report_metrics, done, env, code,
               records.threads_of(config.get("threads"), env), data)


def _choices_from(overrides: list[str], choices: dict[str, str]) -> dict[str, str]:
    """Add the group choices the overrides name (for runs without hydra.yaml's choices)."""
    for o in overrides:
        k, _, v = o.lstrip("+~").partition("=")
        if k in ("ablation", "classification", "model", "dataset", "experiment"):
            choices.setdefault(k, v)
    return choices


def run_of_record(record: dict[str, Any], folder: Path) -> Run:
    """A Run from a src.experiments.records record (normalised); its path is folder / record["run"]."""
    overrides = [str(o) for o in record.get("overrides") or []]
    choices = _choices_from(overrides, {k: str(v) for k, v in
                                        (record.get("choices") or {}).items()})
    job = record.get("job")
    return Run(folder / str(record.get("run") or f"line{record.get('_line')}"),
               dict(record["metrics"]), overrides, choices,
               job if isinstance(job, int) else None,
               [str(m) for m in record.get("report_metrics") or []], True,
               dict(record.get("environment") or {}), dict(record.get("code") or {}),
               record.get("threads"), records.data_of(record))


def from_records(folder: str | Path) -> tuple[list[Run], list[str]]:
    """The runs of folder/runs.jsonl (src.experiments.records) and the problems of its lines."""
    folder = Path(folder)
    found, problems = records.read_records(folder / records.RUNS_FILE)
    return [run_of_record(r, folder) for r in found], problems


def collect(folder: str | Path) -> tuple[list[Run], list[str]]:
    """Every run folder under `folder` (a folder with metrics.json or .hydra/), outside
    hidden folders such as .submitit, and a problem line for each one left out (its
    metrics.json unreadable)."""
    runs, problems = [], []
    for path in records.run_folders(folder):
        try:
            runs.append(_read_run(path))
        except records.RecordError as e:
            problems.append(f"{e}: run {path} left out of the report")
    return runs, problems


def unrecorded(folder: Path, found: list[dict[str, Any]]) -> list[Path]:
    """The run folders under `folder` that no record of `found` stands for (same identity
    and data, src.experiments.records.same_run; unfinished or unreadable ones count too)."""
    out = []
    for path in records.run_folders(folder):
        try:
            rec = records.record_of(path)
        except records.RecordError:
            out.append(path)
            continue
        if not any(records.same_run(r, rec) for r in found):
            out.append(path)
    return out


def _seedless(run: Run, folder: Path, over: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The run's configuration: its identity overrides without the `over` keys (pooled like
    seeds), else (run folders without overrides) its folder."""
    if run.overrides:
        return tuple(o for o in records.identity_overrides(run.overrides)
                     if records.override_key(o) not in over)
    rel = run.path.relative_to(folder)
    parent = rel.parent if re.fullmatch(r"seed-?\d+", rel.name) else rel
    return (str(parent),)


def group(runs: list[Run], folder: str | Path, over: tuple[str, ...] = ()) -> list[Row]:
    """One Row per configuration, in the sweep's job order; labels name what differs.
    over: override keys pooled like seeds (e.g. dataset.fold: one row over the folds); a key
    that no run sets is an error (a typo would pool nothing, silently)."""
    unused = [k for k in over if not any(records.override_key(o) == k
                                         for r in runs for o in r.overrides)]
    if unused:
        raise SystemExit(f"error: --over {' '.join(unused)}: none of the {len(runs)} runs "
                         f"under {folder} sets that override, so nothing would be pooled")
    rows: dict[tuple[str, tuple[str, ...]], Row] = {}
    for run, data in zip(runs, _data_keys(runs), strict=True):
        key = _seedless(run, Path(folder), over)
        rows.setdefault((data, key), Row(key, data=data)).runs.append(run)

    def order(row: Row) -> tuple:
        nums = [r.job_num for r in row.runs if r.job_num is not None]
        return (min(nums) if nums else math.inf, str(row.runs[0].path))

    out = sorted(rows.values(), key=order)
    common = set.intersection(*(set(r.key) for r in out)) if len(out) > 1 else set()
    for row in out:
        rest = [k for k in row.key if k not in common]
        row.label = ", ".join(rest) if rest else (", ".join(row.key) or ".")
    for name, same_name in _several_data(out).items():
        _name_data(name, same_name)
    return out


def _paths_text(data: dict[str, Any]) -> str:
    return json.dumps(data.get("paths") or {}, sort_keys=True)


def _data_keys(runs: list[Run]) -> list[str]:
    """src.experiments.records.data_key of each run's data. A run without a fingerprint (a record older
    than them) whose dataset name and paths are those of fingerprinted runs of one
    fingerprint takes theirs: the same files at the same place."""
    known: dict[tuple[str, str], set[str]] = {}
    for r in runs:
        if r.data.get("fingerprint"):
            known.setdefault((dataset_name(r), _paths_text(r.data)), set()).add(
                records.data_key(r.data))
    out = []
    for r in runs:
        hits = set() if r.data.get("fingerprint") else \
            known.get((dataset_name(r), _paths_text(r.data)), set())
        out.append(next(iter(hits)) if len(hits) == 1 else records.data_key(r.data))
    return out


def _several_data(rows: list[Row]) -> dict[str, list[Row]]:
    """{dataset name: its rows} for the names that stand for more than one data here."""
    by_name: dict[str, list[Row]] = {}
    for row in rows:
        by_name.setdefault(row.name, []).append(row)
    return {n: rs for n, rs in by_name.items() if len({r.data for r in rs}) > 1}


def _data_of(row: Row) -> dict[str, Any]:
    """The data dict of a row's runs (one with a fingerprint where there is one)."""
    return next((r.data for r in row.runs if r.data.get("fingerprint")), row.runs[0].data)


def _name_data(name: str, rows: list[Row]) -> None:
    """Set `shown` of rows of one dataset name on several data: the name and the last part
    of its paths ("npz (a.npz)"), with the files' fingerprint where those are alike."""
    def short(data: dict[str, Any]) -> str:
        return " + ".join(Path(v).name for _, v in sorted((data.get("paths") or {}).items())) \
            or "no paths"

    texts = {row.data: short(_data_of(row)) for row in rows}
    for row in rows:
        text = texts[row.data]
        if sum(t == text for t in texts.values()) > 1:
            fp = _data_of(row).get("fingerprint")
            text += f", files {fp[:8]}" if fp else f", at {_paths_text(_data_of(row))}"
        row.shown = f"{name} ({text})"


def _commit_of(run: Run) -> str:
    code = run.code or {}
    commit = code.get("commit")
    return f"commit {commit}{'+dirty' if code.get('dirty') else ''}" if commit else ""


def _code_of(run: Run) -> str:
    """A run's code version: its source hash (10 digits), else its commit, else unknown."""
    if (run.code or {}).get("source_hash"):
        return run.code["source_hash"][:10]
    return f"{_commit_of(run)} (no source hash)" if _commit_of(run) else "unknown"


def _libraries_of(run: Run, varying: list[str]) -> str:
    libs = records.libraries(run.environment)
    if not libs:
        return "unknown"
    return ", ".join(f"{k} {libs.get(k)}" for k in varying)


# What one table must not mix silently: (name, value of a run).
def _facets(runs: list[Run]) -> list[tuple[str, list[str]]]:
    libs = [records.libraries(r.environment) for r in runs]
    names = sorted({k for lib in libs for k in lib})
    varying = [k for k in names if len({lib.get(k) for lib in libs if lib}) > 1]
    return [
        ("code versions (src/ + conf/ hash)", [_code_of(r) for r in runs]),
        ("library versions", [_libraries_of(r, varying or names[:1]) for r in runs]),
        ("CPU models", [str((r.environment.get("machine") or {}).get("cpu") or "unknown")
                        for r in runs]),
        ("thread counts", [str(r.threads) if r.threads is not None else "unknown"
                           for r in runs]),
    ]


def _pooled(run: Run, over: tuple[str, ...]) -> tuple[str, ...]:
    """The run's values of the `over` keys ("dataset.fold=3"), sorted."""
    return tuple(sorted(o.lstrip("+") for o in run.overrides
                        if records.override_key(o) in over))


def mixing(rows: list[Row], over: tuple[str, ...] = ()) -> list[str]:
    """Warnings for one table: each of code version, library versions, CPU model and thread
    count that takes more than one value over its runs (with the runs of each value and the
    rows that mix them), and rows holding one seed (with the same `over` values) more than
    once."""
    runs = [run for row in rows for run in row.runs]
    owner = [row for row in rows for _ in row.runs]
    out = []
    for name, values in _facets(runs):
        if len(set(values)) < 2:
            continue
        counts = pd.Series(values).value_counts(sort=False)
        mixed = [row.label for row in rows
                 if len({v for v, o in zip(values, owner, strict=True) if o is row}) > 1]
        if name.startswith("code"):  # one hash may come from several commits
            commits = {v: sorted({_commit_of(r) for r, w in zip(runs, values, strict=True)
                                  if w == v and _commit_of(r)}) for v in counts.index}
            names = {v: f"{v} ({', '.join(c)})" if c and v != "unknown"
                     and not v.endswith("(no source hash)") else v for v, c in commits.items()}
        else:
            names = {v: v for v in counts.index}
        text = "; ".join(f"{names[v]}: {n} run{'s' if n != 1 else ''}"
                         for v, n in counts.items())
        where = (f"; rows mixing them: {', '.join(mixed[:5])}"
                 + (f" and {len(mixed) - 5} more" if len(mixed) > 5 else "")) if mixed else \
            "; each row has one (the rows differ)"
        out.append(f"this table mixes {name}: {text}{where}")
    for name, same_name in _several_data(rows).items():
        kinds = {row.data: row for row in same_name}
        counts = {d: sum(len(r.runs) for r in same_name if r.data == d) for d in kinds}
        text = "; ".join(f"{row.dataset}: {records.data_text(_data_of(row))}, {counts[d]} "
                         f"run{'s' if counts[d] != 1 else ''}" for d, row in kinds.items())
        out.append(f"dataset {name} stands for {len(kinds)} different data here, kept in "
                   f"different rows: {text}")
    for row in rows:
        seeds = [(r.metrics.get("seed"), _pooled(r, over)) for r in row.runs]
        twice = sorted({s for s in seeds if s[0] is not None and seeds.count(s) > 1}, key=str)
        if twice:
            which = ", ".join(" ".join(map(str, (s, *pooled))) for s, pooled in twice)
            out.append(f"row {row.label} holds seed {which} more than once (its mean counts "
                       "each)")
    return out


def select_metrics(runs: list[Run], wanted: list[str] | None) -> list[str]:
    """The metric columns: `wanted` (prefixes ending in "/" expanded), else the runs'
    report.metrics, else every numeric metric key with a "/"; train_time_s always last."""
    found = sorted({k for r in runs for k, v in r.metrics.items()
                    if "/" in k and isinstance(v, (int, float)) and not isinstance(v, bool)})
    if not wanted:
        wanted = list(dict.fromkeys(m for r in runs for m in r.report_metrics)) or found
    out: list[str] = []
    for w in wanted:
        out += [k for k in found if k.startswith(w)] if w.endswith("/") else [w]
    out = [m for m in dict.fromkeys(out) if m != TIME]
    return out + [TIME]


def best_rows(rows: list[Row], metric: str, stats: pd.DataFrame | None = None) -> set[int]:
    """Indices of the rows with the best mean of `metric` within their dataset (ties: all).
    stats: summary(rows, [metric, ...]) when already computed."""
    stats = summary(rows, [metric]) if stats is None else stats
    score = stats[(metric, "mean")] * (-1.0 if lower_is_better(metric) else 1.0)
    top = score.groupby([r.dataset for r in rows]).transform("max")
    return {i for i, (s, t) in enumerate(zip(score, top, strict=True))
            if not math.isnan(s) and math.isclose(s, t, rel_tol=1e-12, abs_tol=1e-12)}


def _fmt(mean: float, std: float | None, n: int | None = None, time: bool = False) -> str:
    if n == 0 or mean is None or math.isnan(mean):
        return "—"
    digits = 1 if time else 3
    text = f"{mean:.{digits}f}"
    if std is not None:
        text += " ± —" if math.isnan(std) else f" ± {std:.{digits}f}"
    return text + (f" (n={n})" if n is not None else "")


def _paper(row: Row, metric: str) -> tuple[float, float | None, str] | None:
    hit = paper_numbers.lookup(row.dataset, row.paper_row, metric)
    if hit is None:
        return None
    (mean, std), table = hit
    return mean, std, table


def _fmt_paper(hit, metric: str) -> str:
    if hit is None:
        return "—"
    mean, std, table = hit
    if metric == TIME:
        return f"{mean / 3600:.2f} h ({table})"
    return f"{_fmt(mean, std)} ({table})"


def column_name(metric: str) -> str:
    arrow = "↓" if lower_is_better(metric) else "↑"
    return ("train time (s)" if metric == TIME else metric) + f" {arrow}"


def table_lines(rows: list[Row], metrics: list[str], paper: bool,
                stats: pd.DataFrame | None = None) -> list[str]:
    """The markdown table of report.md (header, rule, one line per row): what the docs paste
    and src.doc_tables checks."""
    stats = summary(rows, metrics) if stats is None else stats
    head = ["configuration", "dataset", "runs"]
    columns = [[r.label.replace("|", "\\|") for r in rows], [r.dataset for r in rows],
               [str(len(r.runs)) for r in rows]]
    if paper:
        head.append("paper row")
        columns.append([paper_numbers.label(r.paper_row)
                        if paper_numbers.paper_dataset(r.dataset) is not None else "—"
                        for r in rows])
    for m in metrics:
        best = best_rows(rows, m, stats)
        cells = [_fmt(mean, std, n, time=m == TIME)
                 for mean, std, n in stats[m].itertuples(index=False, name=None)]
        head.append(column_name(m))
        columns.append([f"**{c}**" if i in best else c for i, c in enumerate(cells)])
        if paper:
            head.append("paper")
            columns.append([_fmt_paper(_paper(r, m), m) for r in rows])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cells) + " |" for cells in zip(*columns, strict=True)]
    return lines


def write_markdown(path: Path, folder: Path, rows: list[Row], metrics: list[str],
                   runs: list[Run], paper: bool, stats: pd.DataFrame | None = None,
                   warnings: list[str] | None = None, source: str | None = None,
                   over: tuple[str, ...] = ()) -> None:
    """report.md: the table, what its cells are, warnings (mixing, unreadable record lines)
    and the unfinished runs. source: where the runs come from, when not run folders. over:
    the override keys pooled like seeds."""
    stats = summary(rows, metrics) if stats is None else stats
    lines = [f"# Report: {folder}", ""]
    if source:
        lines += [f"Runs from {source}.", ""]
    for w in warnings or []:
        lines += [f"**Warning:** {w}", ""]
    n_open = sum(not r.finished for r in runs)
    lines.append(f"{len(runs)} runs in {len(rows)} configurations; {n_open} not finished. "
                 f"Cells: mean ± sample std (ddof 1) over {_over_text(over)} "
                 "(n = runs with the metric); "
                 "**bold**: best mean of the column for that dataset (↑ higher is better, "
                 "↓ lower). Train time: the fit's wall time without clusterability scoring.")
    if paper:
        lines.append("Paper: the published number (src/experiments/paper_numbers.py; accuracies as "
                     "fractions, times in hours on the paper's GTX 1080 Ti; Table 8 gives "
                     "no std). The paper's method tables use the fixed-length files.")
        unpublished = sorted({r.dataset for r in rows
                              if paper_numbers.paper_dataset(r.dataset) is None})
        if unpublished:
            lines.append(f"The paper has no numbers for {', '.join(unpublished)}.")
    lines += [""] + table_lines(rows, metrics, paper, stats)
    if paper:
        lines += _published_only(rows, metrics)
    unfinished = [r for r in runs if not r.finished]
    if unfinished:
        lines += ["", "Not finished (rerun the sweep into this folder to complete them):", ""]
        lines += [f"- {r.path.relative_to(folder)}" for r in unfinished]
    path.write_text("\n".join(lines) + "\n")


def _published_only(rows: list[Row], metrics: list[str]) -> list[str]:
    """Published rows of the shown datasets and metrics that no row here stands for."""
    ours = {(r.dataset, paper_numbers.ALIASES.get(r.paper_row, r.paper_row)) for r in rows}
    ours |= {(r.dataset, r.paper_row) for r in rows}
    extra: dict[tuple[str, str], list[str]] = {}
    for dataset in dict.fromkeys(r.dataset for r in rows):
        for m in metrics:
            for prow, ((mean, std), table) in paper_numbers.published_rows(dataset, m).items():
                if (dataset, prow) in ours or prow.startswith("ablation/") or m == TIME:
                    continue
                extra.setdefault((dataset, prow), []).append(
                    f"{m} {_fmt(mean, std)} ({table})")
    if not extra:
        return []
    lines = ["", "Published rows without a configuration here:", ""]
    for (dataset, prow), cells in extra.items():
        lines.append(f"- {dataset}, {paper_numbers.label(prow)}: " + "; ".join(cells))
    return lines


def write_csv(path: Path, rows: list[Row], metrics: list[str], paper: bool,
              stats: pd.DataFrame | None = None) -> None:
    """One line per row; empty cells where there is no number (csv's \\r\\n line ends)."""
    stats = summary(rows, metrics) if stats is None else stats
    table = pd.DataFrame({"configuration": [r.label for r in rows],
                          "dataset": [r.dataset for r in rows],
                          "paper_row": [r.paper_row for r in rows],
                          "runs": [len(r.runs) for r in rows]})
    best = {m: best_rows(rows, m, stats) for m in metrics}
    for m in metrics:
        for stat, name in (("mean", "mean"), ("std", "std"), ("count", "n")):
            table[f"{m} {name}"] = stats[(m, stat)].to_numpy()
        if paper:
            hits = [_paper(r, m) or (None, None, None) for r in rows]
            for k, name in enumerate(("mean", "std", "table")):
                table[f"{m} paper {name}"] = [h[k] for h in hits]
    table["best"] = [";".join(m for m in metrics if i in best[m]) for i in range(len(rows))]
    table.to_csv(path, index=False, lineterminator="\r\n")


def plot_file(metric: str) -> str:
    return "report_" + re.sub(r"[^A-Za-z0-9]+", "_", metric).strip("_") + ".png"


ZOOM_MARGIN = 0.15
"""A report plot's value axis runs past the data (the error bars and paper markers included)
by this fraction of their range on each side."""
ZERO_WITHIN = 1.0
"""The value axis starts at 0 when 0 is at most this many data ranges from the data, else it
is zoomed to the data (and its label says so): 0.800 and 0.806 must not look equal."""


def value_limits(lows: np.ndarray, highs: np.ndarray) -> tuple[float, float, bool]:
    """The value axis of a report plot: (lo, hi, zoomed) for bars whose error bars run from
    lows (R,) to highs (R,) (NaN: a row without a value); zoomed: 0 is not on the axis."""
    lo, hi = float(np.nanmin(lows)), float(np.nanmax(highs))
    span = hi - lo if hi > lo else max(abs(hi) * 0.05, 1e-3)
    margin = ZOOM_MARGIN * span
    if lo <= 0 <= hi:
        return lo - margin if lo < 0 else 0.0, hi + margin if hi > 0 else 0.0, False
    if 0 < lo <= ZERO_WITHIN * span:
        return 0.0, hi + margin, False
    if -ZERO_WITHIN * span <= hi < 0:
        return lo - margin, 0.0, False
    return lo - margin, hi + margin, True


def bar_figure(names: list[str], means: np.ndarray, errs: np.ndarray, metric: str,
               title: str, paper: list[tuple[int, float]] | None = None):
    """A horizontal bar chart of one metric: means (R,) ± errs (R,) per row (NaN mean: no
    value, marked "no value"; NaN err: none), the paper's (row, value) as diamonds. The value
    axis is value_limits' (its label says where a zoomed axis starts), the legend below the
    axes, clear of the error bars. Returns a matplotlib Figure (Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    means, errs = np.asarray(means, dtype=float), np.asarray(errs, dtype=float)
    width = min(16.0, 4.5 + 0.065 * max(map(len, names), default=0))  # room for the labels
    fig = Figure(figsize=(width, 0.45 * len(names) + 1.9), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    y = np.arange(len(names))
    has = np.isfinite(means)
    ax.barh(y[has], means[has], xerr=errs[has], color="tab:blue", alpha=0.8, capsize=3,
            label="mean ± std over seeds")
    paper = paper or []
    if paper:
        ax.scatter([v for _, v in paper], [i for i, _ in paper], marker="D", color="tab:red",
                   zorder=3, label="paper")
    extra = np.array([v for _, v in paper], dtype=float)
    reach = np.nan_to_num(errs)
    lo, hi, zoomed = value_limits(np.concatenate([means - reach, extra]),
                                  np.concatenate([means + reach, extra]))
    ax.set_xlim(lo, hi)
    for i in y[~has]:
        ax.text(lo + 0.01 * (hi - lo), i, "no value", va="center", fontsize=8, color="grey")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_ylim(len(names) - 0.5, -0.5)  # the first row on top
    label = column_name(metric)
    ax.set_xlabel(f"{label}  (axis starts at {lo:.4g}, not 0)" if zoomed else label)
    ax.set_title(title, fontsize=9)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8)
    return fig


def write_plots(folder: Path, rows: list[Row], metrics: list[str], paper: bool,
                stats: pd.DataFrame | None = None) -> list[Path]:
    """One horizontal bar chart per metric (bar_figure): mean ± std per configuration,
    paper: a marker; report_<metric>.png in folder. Returns the paths written."""
    several = len({r.dataset for r in rows}) > 1
    names = [f"{r.dataset}: {r.label}" if several else r.label for r in rows]
    stats = summary(rows, metrics) if stats is None else stats
    written = []
    for m in metrics:
        if not stats[(m, "count")].any():
            continue
        hits = [(i, _paper(r, m)) for i, r in enumerate(rows)] if paper else []
        fig = bar_figure(names, stats[(m, "mean")].to_numpy(), stats[(m, "std")].to_numpy(),
                         m, f"{m} — {folder.name}",
                         [(i, h[0]) for i, h in hits if h is not None])
        out = folder / plot_file(m)
        fig.savefig(out, dpi=120)
        written.append(out)
    return written


def matches(run: Run, where: list[str]) -> bool:
    """Whether the run's overrides pass every condition of where: `key=value` (the run has
    that override, compared as written, e.g. model.bank.mode=online), `key!=value` (it has
    not), `!key` (it overrides no value of key: the config's default, e.g. `!dataset.problems`
    for every UCI problem). A leading + or ~ on either side is ignored."""
    given = {o.lstrip("+~") for o in run.overrides}
    keys = {o.split("=", 1)[0] for o in given}

    def holds(cond: str) -> bool:
        if cond.startswith("!"):
            return cond[1:].lstrip("+~") not in keys
        if "!=" in cond:
            return cond.lstrip("+~").replace("!=", "=", 1) not in given
        return cond.lstrip("+~") in given

    return all(holds(w) for w in where)


def select(folder: str | Path, where: list[str] | None = None
           ) -> tuple[list[Run], str | None, list[str]]:
    """The runs of `folder` (its records, else its run folders) that pass `where`, where they
    come from (None: run folders, unfiltered) and the problems of unreadable record lines.
    Exits with one line when nothing is left."""
    folder = Path(folder)
    source, problems = None, []
    file = folder / records.RUNS_FILE
    if file.is_file():
        found, problems = records.read_records(file)
        runs = [run_of_record(r, folder) for r in found]
        source = f"the records of {file}"
        if not runs:
            raise SystemExit(f"error: no readable record in {file}"
                             + "".join(f"\n  {p}" for p in problems))
        beside = unrecorded(folder, found)
        if beside:
            problems.append(
                f"{len(beside)} run folder{'s' if len(beside) != 1 else ''} under {folder} "
                f"{'are' if len(beside) != 1 else 'is'} not in its records and not in this "
                f"report (it reads {file} alone): `{python()} -m src.records export "
                f"{shlex.quote(str(folder))} --campaign {folder.name} --root "
                f"{shlex.quote(str(folder.parent))}` records them (runs "
                "recorded already are skipped)")
    else:
        runs, problems = collect(folder)
        if not runs and problems:
            raise SystemExit(f"error: no readable run under {folder}: {problems[0]}"
                             + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
    if not runs:
        raise SystemExit(f"error: no run folders (metrics.json or .hydra/) under {folder}")
    if where:
        bad = [w for w in where if "=" not in w and not w.startswith("!")]
        if bad:
            raise SystemExit(f"error: --where takes key=value, key!=value or !key; got {bad}")
        kept = [r for r in runs if matches(r, where)]
        if not kept:
            raise SystemExit(f"error: none of the {len(runs)} runs under {folder} has the "
                             f"overrides {where}")
        runs = kept
        source = f"{source or 'the run folders'}, only those with {' '.join(where)}"
    return runs, source, problems


def _over_text(over: tuple[str, ...]) -> str:
    return " and ".join(["seeds", *(f"the values of {k}" for k in over)])


def report(folder: str | Path, paper: bool = False, metrics: list[str] | None = None,
           where: list[str] | None = None, over: list[str] | None = None) -> list[Row]:
    """Write report.md, report.csv and the plots into `folder`; return the rows.
    where: keep only the runs whose overrides hold each of these `key=value` (`matches`).
    over: override keys pooled like seeds (`group`)."""
    folder = Path(folder)
    pooled = tuple(over or ())
    runs, source, problems = select(folder, where)
    rows = group(runs, folder, pooled)
    columns = select_metrics(runs, metrics)
    stats = summary(rows, columns)
    notes = problems + mixing(rows, pooled)
    for note in notes:
        print(f"warning: {note}", file=sys.stderr, flush=True)
    write_markdown(folder / "report.md", folder, rows, columns, runs, paper, stats, notes,
                   source, pooled)
    write_csv(folder / "report.csv", rows, columns, paper, stats)
    write_plots(folder, rows, columns, paper, stats)
    return rows


def parser() -> argparse.ArgumentParser:
    """The command line of src.experiments.report (src.doc_tables parses the pasted commands with it)."""
    parser = argparse.ArgumentParser(prog="python -m src.report", description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path,
                        help="a multirun folder (outputs/multirun/<time>) or a campaign's "
                             "records folder (results/<campaign>, its runs.jsonl)")
    parser.add_argument("--paper", action="store_true",
                        help="put the paper's published numbers beside ours")
    parser.add_argument("--metrics", default=None,
                        help="comma-separated metric keys or prefixes ending in '/', "
                             "e.g. cluster/,anomaly/auroc")
    parser.add_argument("--where", action="append", default=[], metavar="KEY=VALUE",
                        help="only the runs with this override (repeatable), e.g. "
                             "--where model.bank.mode=online; KEY!=VALUE: without it; "
                             "!KEY: KEY left at its default")
    parser.add_argument("--over", action="append", default=[], metavar="KEY",
                        help="pool the runs that differ only in this override (repeatable) "
                             "into one row, like seeds: e.g. --over dataset.fold gives "
                             "mean ± std over the folds of a k-fold protocol")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if not args.folder.is_dir():
        raise SystemExit(f"error: {args.folder} is not a folder")
    from src.experiments import search_report  # a hyperparameter search folder: its own report
    if search_report.is_search_folder(args.folder):
        return search_report.main(args.folder)
    wanted = [m for m in args.metrics.split(",") if m] if args.metrics else None
    rows = report(args.folder, paper=args.paper, metrics=wanted, where=args.where,
                  over=args.over)
    print(f"{len(rows)} configurations: {args.folder / 'report.md'}, "
          f"{args.folder / 'report.csv'}")
