"""Encode new data with a trained run:
`python -m src.encode run_dir=<run> input=<file or folder> output=<file.npy | file.parquet>`.

input:  a folder of CSV/Parquet files (one series per file, searched recursively, sorted by
        path, read as `dataset=folder` reads them), one CSV/Parquet file, or an .npz file
        with a (N, T, C) array (NaN end padding marks shorter series, as `dataset=npz`).
output: .npy (N, L) instance representations, or (N, T_max, L) with per_timestep=true
        (NaN after each series' end); .parquet: a `series` column (file path relative to the
        input folder, or `<file>.npz[i]`), with per_timestep=true a `step` column, and
        columns z0 .. z{L-1}. Rows follow the input order.

Series are standardised with the training statistics saved in the run's checkpoint (never
recomputed). Other keys: per_timestep=false, batch_size (default: the run's
dataset.eval_batch_size), device=auto|cpu|cuda, progress=true, threads, checkpoint (default last.ckpt),
and for reading: time_column, columns (CSV/Parquet), data_key (.npz) — by default those of
the run's dataset config when it read such files, else those of conf/dataset/folder.yaml
and conf/dataset/npz.yaml.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from src.cli import exit_on_help
from src.data.series import DataError, SeriesSet
from src.io import check_output_path
from src.models.contracts import PerStepEncoder
from src.run_dir import CONF

OUTPUT_SUFFIXES = (".npy", ".parquet")
ARGS: dict[str, Any] = {"run_dir": None, "input": None, "output": None, "per_timestep": False,
                        "batch_size": None, "device": "auto", "progress": True, "threads": None,
                        "checkpoint": None}
READ_ARGS = ("time_column", "columns", "data_key")  # defaults from the dataset configs


def _files(folder: Path) -> list[Path]:
    """The CSV/Parquet files under `folder` as dataset=folder finds them (links followed,
    sorted by path; src.data.custom.data_files)."""
    from src.data.custom import data_files

    return data_files(folder)


def read_input(path: str | Path, n_channels: int, time_column: str | None = None,
               columns: list[str] | None = None, data_key: str = "data",
               progress: bool = False) -> SeriesSet:
    """The series of a CSV/Parquet folder or file, or of an .npz file, unlabelled.

    Reads with src.data.custom's readers (read_table, read_npz): float64 from CSV/Parquet,
    .npz as stored, so that TSRep.encode standardises in float64. Every series must have
    `n_channels` channels, else DataError naming the file.
    """
    from src.data.custom import SUFFIXES, read_table
    from src.data.published import read_npz

    path = Path(path).expanduser()
    if not path.exists():
        raise DataError(f"{path} not found: input must be a folder of CSV/Parquet files, "
                        "a CSV/Parquet file or an .npz file")
    if path.is_file() and path.suffix.lower() == ".npz":
        series, _ = read_npz(path, "", data_key=data_key, labels_key=None)
        got = series[0].shape[1] if series else n_channels
        if got != n_channels:
            raise DataError(f"{path}: {data_key!r} has {got} channels; the run's encoder was "
                            f"trained on {n_channels}")
        return SeriesSet(series, None, [], source=str(path),
                         names=[f"{path.name}[{i}]" for i in range(len(series))])
    if path.is_file() and path.suffix.lower() not in SUFFIXES:
        raise DataError(f"{path}: unknown input type {path.suffix!r}; expected a folder, "
                        f"{'/'.join(SUFFIXES)} or .npz")
    root = path if path.is_dir() else path.parent
    files = _files(path) if path.is_dir() else [path]
    if not files:
        raise DataError(f"{path}: no {'/'.join(SUFFIXES)} files")
    series, names, first, warned = [], [], None, set()
    for f in tqdm(files, desc="read", unit="file", disable=not progress or len(files) < 100,
                  dynamic_ncols=True, mininterval=0.5):
        values, cols = read_table(f, time_column, columns, warned)
        if len(cols) != n_channels:
            raise DataError(f"{f}: {len(cols)} channels (columns {cols}); the run's encoder was "
                            f"trained on {n_channels}")
        if first is None:
            first = (f, cols)
        elif cols != first[1]:
            raise DataError(f"{f}: columns {cols} differ from those of {first[0]}: {first[1]}")
        series.append(values)
        names.append(f.relative_to(root).as_posix())
    return SeriesSet(series, None, [], source=str(path), names=names)


def write_output(path: str | Path, z: np.ndarray | list[np.ndarray], names: list[str]) -> Path:
    """Write representations: (N, L) array, or a list of (T_i, L) arrays (per time step)."""
    import pandas as pd

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    per_step = isinstance(z, list)
    if path.suffix == ".npy":
        if per_step:
            t_max = max(s.shape[0] for s in z)
            padded = np.full((len(z), t_max, z[0].shape[1]), np.nan, dtype=np.float32)
            for i, s in enumerate(z):
                padded[i, :s.shape[0]] = s
            z = padded
        np.save(path, z)
    elif path.suffix == ".parquet":
        values = np.concatenate(z) if per_step else z
        table = pd.DataFrame(values, columns=[f"z{j}" for j in range(values.shape[1])])
        if per_step:
            table.insert(0, "step", np.concatenate([np.arange(s.shape[0]) for s in z]))
            table.insert(0, "series", np.repeat(names, [s.shape[0] for s in z]))
        else:
            table.insert(0, "series", names)
        table.to_parquet(path, index=False)
    else:
        raise DataError(f"output {path}: unknown suffix {path.suffix!r}; use "
                        f"{' or '.join(OUTPUT_SUFFIXES)}")
    return path


def _read_defaults(run_cfg: Any) -> dict[str, Any]:
    """time_column/columns/data_key of the run's dataset loader when it has them, else those
    of conf/dataset/folder.yaml and conf/dataset/npz.yaml."""
    found: dict[str, Any] = {}
    loaders = [run_cfg.dataset.get("loader", {})] + [
        OmegaConf.load(CONF / "dataset" / f"{name}.yaml").loader for name in ("folder", "npz")]
    for key in READ_ARGS:
        for loader in loaders:
            if key in loader:
                found[key] = OmegaConf.to_object(loader[key]) if OmegaConf.is_config(
                    loader[key]) else loader[key]
                break
    return found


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
        raise DataError(f"missing {', '.join(f'{k}=...' for k in missing)}\nusage: python -m "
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
    for key in ("per_timestep", "progress"):
        if not isinstance(args[key], bool):
            raise DataError(f"{key}={args[key]!r}: must be true or false")
    return args


def check_output(path: Path) -> None:
    """DataError, before anything is read or encoded, when `path` cannot take the output."""
    check_output_path(path, OUTPUT_SUFFIXES)


def encode_run(args: dict[str, Any]) -> dict[str, Any]:
    """Encode args["input"] with the run args["run_dir"] into args["output"]; returns figures."""
    from src.api import TSRep
    from src.runs import load_config

    if args["threads"]:
        torch.set_num_threads(int(args["threads"]))
    model = TSRep.from_run(args["run_dir"], **({"checkpoint": args["checkpoint"]}
                                                if args["checkpoint"] else {}))
    if args["per_timestep"] and not isinstance(model.encoder_, PerStepEncoder):
        raise DataError(f"per_timestep=true: the run's encoder "
                        f"({type(model.encoder_).__name__}) has no per-step output")
    read = {**_read_defaults(load_config(args["run_dir"])),
            **{k: args[k] for k in READ_ARGS if k in args}}
    s = read_input(args["input"], model.n_channels_in_, progress=bool(args["progress"]), **read)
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
    from src.runs import RunError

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
