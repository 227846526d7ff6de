"""The report of a hyperparameter search folder (`python -m src.report <search folder>`).

Writes into the folder:

- search_report.md: the objective and direction, the best trial (its value, parameters and
  the override line of best_overrides.txt), the final retrain's test score when there is
  one, then one row per trial (number, value, every searched parameter, folder), the best
  in bold.
- search_report.csv: the trials table, machine-readable.
- search_objective.png: the objective of each trial against its number, with the best so
  far as a line.
- search_params.png: one panel per searched parameter, the objective against its value
  (log axis for a log-scale search space), which shows each parameter's effect.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import yaml

from src.search import (
    BEST_CONFIG,
    BEST_OVERRIDES,
    OPTUNA_RESULTS,
    Trial,
    best_overrides,
    best_trial,
    read_trials,
)

REPORT_MD = "search_report.md"
REPORT_CSV = "search_report.csv"
OBJECTIVE_PNG = "search_objective.png"
PARAMS_PNG = "search_params.png"


def is_search_folder(folder: str | Path) -> bool:
    """Whether folder is a search's sweep folder: the Optuna sweeper's results or this
    package's best files are there, or a trial folder of a search."""
    folder = Path(folder)
    if (folder / OPTUNA_RESULTS).is_file() or (folder / BEST_CONFIG).is_file():
        return True
    return bool(read_trials(folder)) if any(folder.glob("trial*/.hydra/hydra.yaml")) else False


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def _log_scale(trial: Trial, key: str) -> bool:
    """Whether the search space of `key` was log-scaled (tag(log, ...))."""
    hydra = yaml.safe_load((trial.folder / ".hydra" / "hydra.yaml").read_text())["hydra"]
    return "log" in str(((hydra.get("sweeper") or {}).get("params") or {}).get(key, ""))


def plot(trials: list[Trial], folder: Path) -> list[Path]:
    """search_objective.png and search_params.png (the latter when parameters were
    searched); returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    done = [t for t in trials if t.complete]
    if not done:
        return []
    objective, maximize = done[0].objective, done[0].direction == "maximize"
    out = []
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([t.number for t in done], [t.value for t in done], "o", label="trial")
    best, running = [], None
    for t in done:
        running = t.value if running is None else (max if maximize else min)(running, t.value)
        best.append(running)
    ax.step([t.number for t in done], best, where="post", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{objective} (validation)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / OBJECTIVE_PNG, dpi=110)
    plt.close(fig)
    out.append(folder / OBJECTIVE_PNG)

    keys = list(done[0].params)
    if keys:
        cols = min(3, len(keys))
        rows = math.ceil(len(keys) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
        for ax, key in zip(axes.flat, keys, strict=False):
            points = [(t.params.get(key), t.value) for t in done if key in t.params]
            numeric = all(isinstance(x, int | float) for x, _ in points)
            xs = [x if numeric else str(x) for x, _ in points]
            ax.plot(xs, [y for _, y in points], "o")
            if numeric and _log_scale(done[0], key):
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())  # no crowded minor labels
            ax.set_title(key, fontsize=9)
            ax.set_ylabel(objective, fontsize=8)
        for ax in list(axes.flat)[len(keys):]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(folder / PARAMS_PNG, dpi=110)
        plt.close(fig)
        out.append(folder / PARAMS_PNG)
    return out


def search_report(folder: str | Path) -> str:
    """Write search_report.md / .csv and the two plots into a search folder; return the
    markdown. Raises SearchError (src.search) when no trial has a value."""
    folder = Path(folder)
    trials = read_trials(folder)
    best = best_trial(trials)
    keys = list(best.params)
    lines = [f"# Search: {folder}", "",
             f"Objective: {best.objective} ({best.direction}), on the validation split; "
             f"{sum(t.complete for t in trials)} of {len(trials)} trials complete.", "",
             f"**Best: trial {best.number}, {best.objective} = {best.value:.4g}**", ""]
    lines += [f"- {k} = {_fmt(v)}" for k, v in best.params.items()]
    lines += ["", "Ready to run (trains on all of train, scored on test):", "", "```bash",
              "python -m src.train " + " ".join(best_overrides(best)), "```", ""]
    summary = folder / BEST_CONFIG
    final = yaml.safe_load(summary.read_text()).get("final") if summary.is_file() else None
    if final:
        lines += [f"Final retrain ({final['folder']}): {best.objective} = "
                  f"{_fmt(final.get(best.objective))} on the test set.", ""]
    header = ["trial", best.objective, *keys, "folder"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    table = []
    for t in trials:
        row = [str(t.number), _fmt(t.value) if t.complete else "failed",
               *(_fmt(t.params.get(k)) for k in keys), t.folder.name]
        table.append(row)
        cells = [f"**{c}**" for c in row] if t is best else row
        lines.append("| " + " | ".join(cells) + " |")
    written = plot(trials, folder)
    lines += [""] + [f"![{p.stem}]({p.name})" for p in written]
    md = "\n".join(lines) + "\n"
    (folder / REPORT_MD).write_text(md)
    with (folder / REPORT_CSV).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(table)
    if not (folder / BEST_OVERRIDES).is_file():
        (folder / BEST_OVERRIDES).write_text(" ".join(best_overrides(best)) + "\n")
    return md


def main(folder: str | Path) -> None:
    """For src.report's command line: print the search report of folder."""
    from src.search import SearchError

    try:
        md = search_report(folder)
    except SearchError as e:
        raise SystemExit(f"error: {folder}: {e}") from None
    print(md, end="")
    print(f"written: {Path(folder) / REPORT_MD}, {REPORT_CSV}, {OBJECTIVE_PNG}, {PARAMS_PNG}")
