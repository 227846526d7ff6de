"""The work of `python -m src.monitor` (src/monitor.py documents its keys): the arguments
checked, a finished run's streaming encoder and stored detector loaded, and an input (a
CSV, Parquet or .npz recording, or CSV rows on standard input) replayed through
src.stream.monitor, with one JSON line per alarm and a summary."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from src.data.series import DataError

ARGS: dict[str, Any] = {"run_dir": None, "input": None, "window": None, "every": 1,
                        "threshold": None, "label_column": None, "nominal": None,
                        "rate": None, "gap": None, "bad_rows": "skip", "time_column": None,
                        "columns": None, "data_key": None, "checkpoint": None, "threads": 1,
                        "context": "full", "calibrate": None}
TEXT = ("run_dir", "input", "label_column", "nominal", "time_column", "data_key", "checkpoint",
        "calibrate")
USAGE = ("usage: python -m src.monitor run_dir=<run> input=<file.csv | file.parquet | "
         "file.npz | -> window=<steps> [every=1] (--help for the rest)")


def _positive(args: dict[str, Any], key: str, kind: type, allow_none: bool = False) -> None:
    v = args[key]
    if v is None and allow_none:
        return
    ok = not isinstance(v, bool) and isinstance(v, (int, float) if kind is float else int)
    if not ok or v <= 0 or (kind is float and v != v):
        raise DataError(f"{key}={v!r}: must be a positive "
                        f"{'number' if kind is float else 'integer'}")


def parse_args(argv: list[str]) -> dict[str, Any]:
    """key=value arguments (YAML values) over ARGS; DataError for a bad one."""
    from omegaconf import OmegaConf

    bad = [a for a in argv if "=" not in a]
    if bad:
        raise DataError(f"arguments must be key=value; got {bad}\n{USAGE}")
    given = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    unknown = sorted(set(given) - set(ARGS))
    if unknown:
        raise DataError(f"unknown keys {unknown}; the keys are {sorted(ARGS)}")
    args = {**ARGS, **given}
    for a in argv:  # paths and names as written ("-" and "1" are not YAML values here)
        key, _, value = a.partition("=")
        if key in TEXT:
            args[key] = value
    missing = [k for k in ("run_dir", "input", "window") if args[k] is None]
    if missing:
        raise DataError(f"missing {', '.join(f'{k}=...' for k in missing)}\n{USAGE}")
    _positive(args, "window", int)
    _positive(args, "every", int)
    _positive(args, "threads", int)
    _positive(args, "rate", float, allow_none=True)
    _positive(args, "gap", float, allow_none=True)
    th = args["threshold"]
    if th is not None and (isinstance(th, bool) or not isinstance(th, int | float)):
        raise DataError(f"threshold={th!r}: must be a number (an anomaly score)")
    if th is not None and args["calibrate"] is not None:
        raise DataError("threshold= and calibrate= both set the alarm rule: give one")
    if args["calibrate"] == "-":
        raise DataError("calibrate=-: the calibration replay must be a file (standard input "
                        "is the monitored stream)")
    if args["context"] not in ("full", "window"):
        raise DataError(f"context={args['context']!r}: choose full (the streaming windowed "
                        "max, O(1) per sample) or window (each scored window encoded alone)")
    if args["bad_rows"] not in ("skip", "error"):
        raise DataError(f"bad_rows={args['bad_rows']!r}: choose skip or error")
    cols = args["columns"]
    if cols is not None and not (isinstance(cols, list) and cols):
        raise DataError(f"columns={cols!r}: must be a list of the file's column names")
    return args


def monitor_run(args: dict[str, Any], out=None) -> dict[str, Any]:
    """Run the monitor as the command line does; returns the summary (also printed)."""
    import torch

    from src.evaluation.detector import Detector
    from src.models.streaming import StreamingEncoder
    from src.run.encode_files import _read_defaults, run_channels
    from src.run.layout import CHECKPOINT
    from src.run.load import load_config
    from src.stream import monitor as mon

    out = sys.stdout if out is None else out
    torch.set_num_threads(int(args["threads"]))
    run_dir = Path(str(args["run_dir"])).expanduser()
    detector = Detector.load(run_dir)  # before the encoder: the cheaper refusal first
    from src.api import TSRep

    model = TSRep.from_run(run_dir, checkpoint=args["checkpoint"])
    stream = StreamingEncoder.from_tsrep(model, window=int(args["window"]))
    if detector.out_dim != stream.out_dim:
        raise DataError(f"{run_dir}: the stored detector scores {detector.out_dim}-dim "
                        f"representations; the encoder gives {stream.out_dim}")
    cfg = load_config(run_dir)
    defaults = _read_defaults(cfg)
    pick = {"run_channels": run_channels(run_dir, cfg, args["checkpoint"] or CHECKPOINT),
            "columns": args["columns"], "label_column": args["label_column"],
            "time_column": args["time_column"] or defaults.get("time_column") or "time"}
    source = "stdin" if args["input"] == "-" else str(Path(str(args["input"])).expanduser())
    data_key = args["data_key"] or defaults.get("data_key") or "data"
    if args["calibrate"] is not None:
        detector = _calibrated(model, detector, args, pick, data_key, mon)
    monitor = _monitor(mon, args, model, stream, detector, source,
                       emit=lambda e: mon.emit_json(e, out), threshold=args["threshold"],
                       nominal=args["nominal"], calibrated=args["calibrate"])
    summary = _replay(monitor, args["input"], source, pick, data_key, mon)
    mon.emit_json(summary, out)
    return summary


def _monitor(mon: Any, args: dict[str, Any], model: Any, stream: Any, detector: Any,
             source: str, **extra: Any) -> Any:
    """A src.stream.monitor.Monitor with the streaming settings of `args` (every, gap, rate,
    bad_rows, context), shared by the monitored input and its calibration replay."""
    crop = (lambda w: model.encode(list(w))) if args["context"] == "window" else None
    return mon.Monitor(stream, detector, every=int(args["every"]), gap=args["gap"],
                       rate=args["rate"], bad_rows=args["bad_rows"], source=source, crop=crop,
                       **extra)


def _replay(monitor: Any, input: str, source: str, pick: dict[str, Any], data_key: str,
            mon: Any) -> dict[str, Any]:
    """Feed `input` (a file, or - for CSV rows on standard input) through `monitor`; its
    summary."""
    n = monitor.stream.in_channels
    if input == "-":
        return mon.replay(monitor, mon.read_csv(sys.stdin, source, n, batch=1, **pick))
    path = Path(source)
    if not path.is_file():
        raise DataError(f"{path} not found: input must be a CSV, Parquet or .npz file, "
                        "or - for CSV rows on standard input")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        with open(path, newline="") as f:
            return mon.replay(monitor, mon.read_csv(f, source, n, **pick))
    if suffix == ".parquet":
        return mon.replay(monitor, mon.read_parquet(path, n, **pick))
    if suffix == ".npz":
        return mon.replay(monitor, mon.read_npz(path, n, data_key))
    raise DataError(f"{path}: unknown input type {path.suffix!r}; expected .csv, .parquet, "
                    ".npz or -")


def _calibrated(model: Any, detector: Any, args: dict[str, Any], pick: dict[str, Any],
                data_key: str, mon: Any) -> Any:
    """The detector with its bounds recomputed by the 3-sigma rule on the scores of a
    nominal replay (`calibrate=<file>`), streamed exactly as the monitored input will be
    (same window, every, context): the stored bounds come from whole training series
    encoded alone, which a stream's windows need not resemble (docs/usage_python.md)."""
    import dataclasses

    import numpy as np

    from src.evaluation.detector import three_sigma_bounds
    from src.models.streaming import StreamingEncoder

    source = str(Path(str(args["calibrate"])).expanduser())
    stream = StreamingEncoder.from_tsrep(model, window=int(args["window"]))
    scores: list[float] = []
    calib = _monitor(mon, args, model, stream, detector, source, emit=lambda e: None,
                     on_scores=scores.extend)
    _replay(calib, source, source, pick, data_key, mon)  # the input's columns

    if len(scores) < 2:
        raise DataError(f"calibrate={source}: {len(scores)} windows scored; the calibration "
                        f"replay needs at least 2 windows of {args['window']} samples")
    bounds = three_sigma_bounds(np.asarray(scores))
    print(f"calibrate: {len(scores)} nominal windows of {source} give the bounds "
          f"[{bounds[0]:.6g}, {bounds[1]:.6g}] (stored: [{detector.bounds[0]:.6g}, "
          f"{detector.bounds[1]:.6g}])", file=sys.stderr, flush=True)
    return dataclasses.replace(detector, bounds=bounds)
