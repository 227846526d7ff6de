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

from src.experiments.search import (
    BEST_CONFIG,
    BEST_OVERRIDES,
    OPTUNA_RESULTS,
    Trial,
    best_overrides,
    best_trial,
    read_trials,
)
from src.io.commands import python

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


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


LOG_LABELS = 6
"""At most about this many labelled ticks on a log axis (log_ticks), so that labels never overlap."""


def log_ticks(lo: float, hi: float) -> list[float]:
    """Labelled ticks of a log axis over [lo, hi] (0 < lo < hi): the powers of ten in it when
    there are 3 or more, else the 1-2-5 values of each decade, else every 1..9 x 10^k, kept
    at least 1/LOG_LABELS of the axis apart (log units); else (an axis inside 1..2 x 10^k,
    nearly linear) round linear steps (matplotlib's MaxNLocator)."""
    decades = range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    gap = math.log10(hi / lo) / LOG_LABELS

    def within(subs: tuple[int, ...]) -> list[float]:
        ticks = [float(f"{s}e{d}") for d in decades for s in subs]
        kept: list[float] = []
        for t in ticks:
            if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9) and (
                    not kept or math.log10(t / kept[-1]) >= gap * (1 - 1e-9)):
                kept.append(t)
        return kept

    for subs in ((1,), (1, 2, 5), tuple(range(1, 10))):
        ticks = within(subs)
        if len(ticks) >= 3:
            return ticks
    from matplotlib.ticker import MaxNLocator

    ticks = MaxNLocator(nbins=4, steps=[1, 2, 5, 10]).tick_values(lo, hi)  # nearly linear
    return [float(f"{t:.6g}") for t in ticks if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9)]


def _log_axis(ax, xs: list[float]) -> None:
    """A log x axis over the points xs with labelled ticks (log_ticks), 10 % (in log units)
    beyond the outer points, and unlabelled minor ticks."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    lo, hi = min(xs), max(xs)
    pad = 10 ** (0.1 * max(math.log10(hi / lo), 0.3))
    ax.set_xscale("log")
    ax.set_xlim(lo / pad, hi * pad)
    ax.xaxis.set_major_locator(FixedLocator(log_ticks(lo / pad, hi * pad)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.tick_params(axis="x", labelsize=8)


def objective_figure(done: list[Trial]):
    """The objective of each complete trial against its number, the best so far as a line."""
    objective, maximize = done[0].objective, done[0].direction == "maximize"
    fig = _figure(6, 3.5)
    ax = fig.subplots()
    ax.plot([t.number for t in done], [t.value for t in done], "o", label="trial")
    best, running = [], None
    for t in done:
        running = t.value if running is None else (max if maximize else min)(running, t.value)
        best.append(running)
    ax.step([t.number for t in done], best, where="post", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{objective} (validation)")
    ax.legend()
    return fig


def params_figure(done: list[Trial], log_keys: set[str]):
    """One panel per searched parameter of the complete trials: the objective against the
    parameter's value; a key of log_keys (a log-scaled search space) on a log axis with
    labelled ticks (_log_axis)."""
    keys = list(done[0].params)
    objective = done[0].objective
    cols = min(3, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig = _figure(4 * cols, 3 * rows)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, key in zip(axes.flat, keys, strict=False):
        points = [(t.params.get(key), t.value) for t in done if key in t.params]
        numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x, _ in points)
        xs = [x if numeric else str(x) for x, _ in points]
        ax.plot(xs, [y for _, y in points], "o")
        if numeric and key in log_keys and min(xs) > 0:
            _log_axis(ax, xs)
        ax.set_title(key, fontsize=9)
        ax.set_ylabel(objective, fontsize=8)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    return fig


def plot(trials: list[Trial], folder: Path) -> list[Path]:
    """search_objective.png and search_params.png (the latter when parameters were
    searched); returns the paths written."""
    done = [t for t in trials if t.complete]
    if not done:
        return []
    objective_figure(done).savefig(folder / OBJECTIVE_PNG, dpi=110)
    out = [folder / OBJECTIVE_PNG]
    if done[0].params:
        log_keys = {k for k in done[0].params if _log_scale(done[0], k)}
        params_figure(done, log_keys).savefig(folder / PARAMS_PNG, dpi=110)
        out.append(folder / PARAMS_PNG)
    return out


def search_report(folder: str | Path) -> str:
    """Write search_report.md / .csv and the two plots into a search folder; return the
    markdown. Raises SearchError (src.experiments.search) when no trial has a value."""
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
              f"{python()} -m src.train " + " ".join(best_overrides(best)), "```", ""]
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
    """For src.experiments.report's command line: print the search report of folder."""
    from src.experiments.search import SearchError

    try:
        md = search_report(folder)
    except SearchError as e:
        raise SystemExit(f"error: {folder}: {e}") from None
    print(md, end="")
    print(f"written: {Path(folder) / REPORT_MD}, {REPORT_CSV}, {OBJECTIVE_PNG}, {PARAMS_PNG}")
