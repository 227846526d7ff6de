"""Encode new data with a trained run:
`python -m src.encode run_dir=<run> input=<file or folder> output=<file.npy | file.parquet>`.

input:  a folder of CSV/Parquet files (one series per file, searched recursively, sorted by
        path, read as `dataset=folder` reads them), one CSV/Parquet file, or an .npz file
        with a (N, T, C) array (NaN end padding marks shorter series, as `dataset=npz`).
output: .npy (N, L) instance representations, or (N, T_max, L) with per_timestep=true
        (NaN after each series' end); .parquet: a `series` column (file path relative to the
        input folder, or `<file>.npz[i]`), with per_timestep=true a `step` column, and
        columns z0 .. z{L-1}. Rows follow the input order.

Columns are taken by name: a run trained on CSV/Parquet files records its channel names,
and each input file's columns of those names are used in the run's order, wherever they
stand in the file (time,c,a,b encodes as time,a,b,c). A file without one of them, or with
a channel column the run did not have (when the run took every column), is refused,
naming the file, the run's names and the file's. Overrides: columns=[x,y,z] takes those
file columns, in that order, as the run's channels (files that name them otherwise);
header=false reads CSV files without a header row, every column a channel by position
(no time column is recognised). By position, with a warning: .npz input (arrays have no
names), and CSV/Parquet input to a run whose data had no names (npz, published sets).

Series are standardised with the training statistics saved in the run's checkpoint (never
recomputed). Other keys: per_timestep=false, batch_size (default: the run's
dataset.eval_batch_size), device=auto|cpu|cuda, progress=true, threads, checkpoint (default
last.ckpt), and for reading: time_column, columns, header=true (CSV/Parquet), data_key
(.npz); time_column and data_key default to those of the run's dataset config when it read
such files, else those of conf/dataset/folder.yaml and conf/dataset/npz.yaml.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from src.data.series import DataError
from src.io.commands import exit_on_help, python
from src.models.contracts import PerStepEncoder
from src.run.encode_files import (
    OUTPUT_SUFFIXES,
    READ_ARGS,
    _plain,
    _read_defaults,
    read_input,
    run_channels,
    write_output,
)
from src.run.layout import CHECKPOINT
from src.run.outputs import check_output_path

ARGS: dict[str, Any] = {"run_dir": None, "input": None, "output": None, "per_timestep": False,
                        "batch_size": None, "device": "auto", "progress": True, "threads": None,
                        "checkpoint": None}


def parse_args(argv: list[str]) -> dict[str, Any]:
    """key=value arguments (values parsed as YAML: true, 8, null, [a,b]) over ARGS."""
    bad = [a for a in argv if "=" not in a]
    if bad:
        raise DataError(f"arguments must be key=value; got {bad}")
    given = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    unknown = sorted(set(given) - set(ARGS) - set(READ_ARGS))
    if unknown:
        raise DataError(f"unknown keys {unknown}; the keys are {sorted([*ARGS, *READ_ARGS])}")
    args = {**ARGS, **given}
    missing = [k for k in ("run_dir", "input", "output") if args[k] is None]
    if missing:
        raise DataError(f"missing {', '.join(f'{k}=...' for k in missing)}\nusage: {python()} -m "
                        "src.encode run_dir=<run> input=<file or folder> output=<out.npy|parquet>")
    check_output(Path(str(args["output"])).expanduser())
    bs = args["batch_size"]
    if bs is not None and (isinstance(bs, bool) or not isinstance(bs, int) or bs < 1):
        raise DataError(f"batch_size={bs!r}: must be a positive integer (series per batch)")
    th = args["threads"]
    if th is not None and (isinstance(th, bool) or not isinstance(th, int) or th < 1):
        raise DataError(f"threads={th!r}: must be a positive integer")
    if args["device"] not in ("auto", "cpu", "cuda") and not str(args["device"]).startswith(
            "cuda:"):
        raise DataError(f"device={args['device']!r}: choose auto, cpu or cuda")
    if str(args["device"]).startswith("cuda") and not torch.cuda.is_available():
        raise DataError(f"device={args['device']}: this machine has no CUDA device "
                        "(device=auto picks the GPU when there is one)")
    cols = args.get("columns")
    if cols is not None and not (isinstance(cols, list) and cols):
        raise DataError(f"columns={cols!r}: must be a list of the file's column names, "
                        "e.g. columns=[fx,fy,fz]")
    for key in ("per_timestep", "progress", "header"):
        if key in args and not isinstance(args[key], bool):
            raise DataError(f"{key}={args[key]!r}: must be true or false")
    return args


def check_output(path: Path) -> None:
    """DataError, before anything is read or encoded, when `path` cannot take the output."""
    check_output_path(path, OUTPUT_SUFFIXES)


def encode_run(args: dict[str, Any]) -> dict[str, Any]:
    """Encode args["input"] with the run args["run_dir"] into args["output"]; returns figures."""
    from src.api import TSRep
    from src.run.load import load_config

    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    model = TSRep.from_run(args["run_dir"], **({"checkpoint": args["checkpoint"]}
                                                if args["checkpoint"] else {}))
    if args["per_timestep"] and not isinstance(model.encoder_, PerStepEncoder):
        raise DataError(f"per_timestep=true: the run's encoder "
                        f"({type(model.encoder_).__name__}) has no per-step output")
    cfg = load_config(args["run_dir"])
    read = {**_read_defaults(cfg), **{k: args[k] for k in READ_ARGS if k in args}}
    s = read_input(args["input"], model.n_channels_in_, progress=bool(args["progress"]),
                   run_channels=run_channels(args["run_dir"], cfg,
                                             args["checkpoint"] or CHECKPOINT),
                   subset=_plain(cfg.dataset.get("loader", {}).get("columns")) is not None,
                   **read)
    device = args["device"]
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    start = time.perf_counter()
    z = model.encode(s, per_timestep=bool(args["per_timestep"]), batch_size=args["batch_size"],
                     progress=bool(args["progress"]), device=device)
    seconds = time.perf_counter() - start
    out = write_output(args["output"], z, [s.name(i) for i in range(len(s))])
    lengths = s.lengths
    return {"output": str(out), "n_series": len(s), "channels": s.n_channels,
            "min_length": int(lengths.min()), "max_length": int(lengths.max()),
            "seconds": seconds, "series_per_s": len(s) / seconds if seconds > 0 else None,
            "device": str(device)}


def main(argv: list[str] | None = None) -> None:
    from src.run.load import RunError

    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    try:
        args = parse_args(argv)
        r = encode_run(args)
    except (DataError, RunError) as e:
        raise SystemExit(f"error: {e}") from None
    print(f"encoded {r['n_series']} series ({r['channels']} channels, lengths "
          f"{r['min_length']}..{r['max_length']}) in {r['seconds']:.2f} s "
          f"({r['series_per_s']:.0f} series/s on {r['device']}) -> {r['output']}")


if __name__ == "__main__":
    main()
