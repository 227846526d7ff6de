"""Bad-input rows of issue 35: the online monitor (python -m src.monitor) and the stored
anomaly detector (tests/test_bad_input.py runs them).

Each row runs src.monitor.main(argv) on a copy of the session's tiny run (6 channels) with a
stored detector fitted here on random 4-dim representations (the policies do not depend on
what the detector learnt). The policies (src/stream/monitor.py): another channel count is an
error naming the line; a NaN / empty / non-numeric cell is skipped and counted (bad_rows=
error: an error naming line, column and value); a timestamp not after the previous one is
skipped and counted; a gap resets the stream and is counted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tests.bad_input.kit import RUN_CHANNELS, Case, Ctx, api

COLUMNS = ["time"] + [f"c{j}" for j in range(RUN_CHANNELS)]


def _run(ctx: Ctx, detector: bool = True) -> Path:
    """The finished run with a stored detector (of 4-dim representations, as its encoder)."""
    from src.evaluation.detector import fit_detector

    if detector:
        rng = np.random.default_rng(0)
        fit_detector(rng.normal(size=(20, 4)), "standing", 2).save(ctx.run)
    return ctx.run


def _csv(ctx: Ctx, edit=None, rows: int = 60, name: str = "s.csv") -> Path:
    """time + 6 channels at 10 Hz; edit(lines) changes the text lines (line 0: header)."""
    rng = np.random.default_rng(1)
    lines = [",".join(COLUMNS)] + [
        ",".join([f"{0.1 * i:.1f}", *(f"{v:.4f}" for v in rng.normal(size=RUN_CHANNELS))])
        for i in range(rows)]
    if edit is not None:
        edit(lines)
    path = ctx.tmp / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(line: int, column: int, value: str):
    def edit(lines: list[str]) -> None:
        cells = lines[line - 1].split(",")
        cells[column] = value
        lines[line - 1] = ",".join(cells)
    return edit


def _monitor(ctx: Ctx, *extra: str, input: Path | str | None = None,
             detector: bool = True) -> Any:
    from src.monitor import main

    run = _run(ctx, detector)
    return main([f"run_dir={run}", f"input={input if input is not None else _csv(ctx)}",
                 "window=20", "every=5", *extra])


def _long_row(lines: list[str]) -> None:
    lines[10] = lines[10] + ",0.5"  # line 11: one cell too many


def _short_row(lines: list[str]) -> None:
    lines[10] = ",".join(lines[10].split(",")[:-1])  # line 11: one cell short


def _five_channels(lines: list[str]) -> None:
    lines[:] = [",".join(x.split(",")[:-1]) for x in lines]


def _backwards(lines: list[str]) -> None:
    lines[30] = "0.5," + lines[30].split(",", 1)[1]  # line 31: time 0.5 after 2.8


def _repeat_time(lines: list[str]) -> None:
    lines[30] = lines[29].split(",", 1)[0] + "," + lines[30].split(",", 1)[1]


def _gap(lines: list[str]) -> None:
    for i in range(40, len(lines)):
        t, rest = lines[i].split(",", 1)
        lines[i] = f"{float(t) + 30:.1f},{rest}"


def _main(argv: list[str]) -> Any:
    from src.monitor import main

    return main(argv)


def _damaged_detector(ctx: Ctx) -> Any:
    from src.monitor import main

    run = _run(ctx)
    (run / "anomaly_detector.npz").write_bytes(b"not a zip")
    return main([f"run_dir={run}", f"input={_csv(ctx)}", "window=20"])


CASES: list[Case] = [
    Case("monitor-clean-replay", "api", api(lambda c: _monitor(c)), raises=None,
         expect=('"samples": 60', '"encoded": 60', '"windows_scored": 9',
                 '"skipped": {"bad_value": 0, "time_not_increasing": 0}', '"gaps_reset": 0')),
    Case("monitor-row-with-another-channel-count", "api",
         api(lambda c: _monitor(c, input=_csv(c, _long_row))),
         ("error: ", "s.csv line 11: 8 cells, the header has 7 (6 channels + time)",
          "another channel count is refused")),
    Case("monitor-row-one-cell-short", "api",
         api(lambda c: _monitor(c, input=_csv(c, _short_row))),
         ("s.csv line 11: 6 cells, the header has 7",)),
    Case("monitor-nan-cell-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _cell(5, 2, "nan")))), raises=None,
         expect=('"samples": 60', '"encoded": 59', '"bad_value": 1')),
    Case("monitor-empty-cell-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _cell(5, 2, "")))), raises=None,
         expect=('"encoded": 59', '"bad_value": 1')),
    Case("monitor-non-numeric-cell-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _cell(7, 3, "n/a")))), raises=None,
         expect=('"encoded": 59', '"bad_value": 1')),
    Case("monitor-non-numeric-cell-error-policy", "api",
         api(lambda c: _monitor(c, "bad_rows=error", input=_csv(c, _cell(7, 3, "n/a")))),
         ("s.csv line 7: column 'c2' is 'n/a', not a finite number",
          "bad_rows=skip skips such rows")),
    Case("monitor-inf-cell-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _cell(9, 1, "inf")))), raises=None,
         expect=('"bad_value": 1',)),
    Case("monitor-bad-time-cell-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _cell(9, 0, "x")))), raises=None,
         expect=('"encoded": 59', '"bad_value": 1')),
    Case("monitor-time-backwards-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _backwards))), raises=None,
         expect=('"encoded": 59', '"time_not_increasing": 1', '"gaps_reset": 0')),
    Case("monitor-time-repeated-skipped", "api",
         api(lambda c: _monitor(c, input=_csv(c, _repeat_time))), raises=None,
         expect=('"time_not_increasing": 1',)),
    Case("monitor-gap-resets", "api",
         api(lambda c: _monitor(c, input=_csv(c, _gap))), raises=None,
         # 39 rows then 21 after the reset: windows at 20, 25, 30, 35 and at 20
         expect=('"gaps_reset": 1', '"encoded": 60', '"windows_scored": 5')),
    Case("monitor-gap-option", "api",
         api(lambda c: _monitor(c, "gap=60", input=_csv(c, _gap))), raises=None,
         expect=('"gaps_reset": 0', '"windows_scored": 9')),
    Case("monitor-no-stored-detector", "api", api(lambda c: _monitor(c, detector=False)),
         ("error: ", "anomaly_detector.npz not found", "eval.nominal_class",
          "python -m src.evaluate")),
    Case("monitor-damaged-detector", "api", api(_damaged_detector),
         ("error: ", "anomaly_detector.npz", "damaged detector files")),
    Case("monitor-input-missing", "api", api(lambda c: _monitor(c, input=c.tmp / "no.csv")),
         ("error: ", "no.csv not found",)),
    Case("monitor-input-unknown-type", "api",
         api(lambda c: _monitor(c, input=_csv(c, name="s.txt"))),
         ("error: ", "unknown input type '.txt'")),
    Case("monitor-empty-csv", "api", api(lambda c: _monitor(c, input=_csv(
        c, lambda lines: lines.clear()))), ("error: ", "empty input (no header line)")),
    Case("monitor-too-few-channels", "api",
         api(lambda c: _monitor(c, input=_csv(c, _five_channels))),
         ("error: ", "5 channel columns", "trained on 6")),
    Case("monitor-label-column-missing", "api",
         api(lambda c: _monitor(c, "label_column=state")),
         ("error: ", "no label column 'state'",)),
    Case("monitor-window-zero", "api", api(lambda c: _monitor(c, "window=0")),
         ("error: window=0: must be a positive integer",)),
    Case("monitor-every-text", "api", api(lambda c: _monitor(c, "every=often")),
         ("error: every='often': must be a positive integer",)),
    Case("monitor-threshold-text", "api", api(lambda c: _monitor(c, "threshold=high")),
         ("error: threshold='high': must be a number",)),
    Case("monitor-bad-rows-policy-unknown", "api", api(lambda c: _monitor(c, "bad_rows=fix")),
         ("error: bad_rows='fix': choose skip or error",)),
    Case("monitor-context-unknown", "api", api(lambda c: _monitor(c, "context=past")),
         ("error: context='past': choose full", "or window")),
    Case("monitor-unknown-key", "api", api(lambda c: _monitor(c, "windows=3")),
         ("error: unknown keys ['windows']",)),
    Case("monitor-missing-window", "api", api(lambda c: _main(
        [f"run_dir={c.tmp}", "input=x.csv"])), ("error: missing window=...", "usage:")),
    Case("monitor-not-a-run-folder", "api", api(lambda c: _main(
        [f"run_dir={c.tmp}", f"input={_csv(c)}", "window=5"])),
         ("error: ", "anomaly_detector.npz not found")),
]
