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
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from src.data.series import DataError, SeriesSet
from src.io.commands import exit_on_help, python
from src.io.paths import CONF
from src.models.contracts import PerStepEncoder
from src.run.layout import CHECKPOINT
from src.run.outputs import check_output_path

OUTPUT_SUFFIXES = (".npy", ".parquet")
ARGS: dict[str, Any] = {"run_dir": None, "input": None, "output": None, "per_timestep": False,
                        "batch_size": None, "device": "auto", "progress": True, "threads": None,
                        "checkpoint": None}
READ_ARGS = ("time_column", "columns", "data_key", "header")
DEFAULTED = ("time_column", "data_key")  # defaults from the dataset configs


def _files(folder: Path) -> list[Path]:
    """The CSV/Parquet files under `folder` as dataset=folder finds them (links followed,
    sorted by path; src.data.series_files.data_files)."""
    from src.data.series_files import data_files

    return data_files(folder)


def read_input(path: str | Path, n_channels: int, time_column: str | None = None,
               columns: list[str] | None = None, data_key: str = "data",
               progress: bool = False, run_channels: list[str] | None = None,
               subset: bool = False, header: bool = True) -> SeriesSet:
    """The series of a CSV/Parquet folder or file, or of an .npz file, unlabelled.

    Reads with src.data.series_files's readers (Table, read_npz): float64 from CSV/Parquet,
    .npz as stored, so that TSRep.encode standardises in float64. Every series must have
    `n_channels` channels, else DataError naming the file.

    Columns, by name: with `run_channels` (the run's channel names), each file's columns of
    those names are taken, in the run's order, wherever they stand in the file; a file
    lacking one of them, or (unless `subset`: the run selected its columns itself) holding
    a channel column beyond them, raises DataError naming the file, the run's names and the
    file's. `columns` (the user's override) takes those file columns, in that order, as the
    run's channels. By position: header=False (CSV files without a header row: every
    column a channel), files for a run without names (with a warning), and .npz arrays,
    which have no names (with a warning when the run has names).
    """
    from src.data.published import read_npz
    from src.data.series_files import SUFFIXES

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
        if run_channels is not None:
            warnings.warn(f"{path}: .npz arrays have no channel names: channels are taken by "
                          f"position as the run's {run_channels}", stacklevel=2)
        return SeriesSet(series, None, [], source=str(path),
                         names=[f"{path.name}[{i}]" for i in range(len(series))])
    if path.is_file() and path.suffix.lower() not in SUFFIXES:
        raise DataError(f"{path}: unknown input type {path.suffix!r}; expected a folder, "
                        f"{'/'.join(SUFFIXES)} or .npz")
    root = path if path.is_dir() else path.parent
    files = _files(path) if path.is_dir() else [path]
    if not files:
        raise DataError(f"{path}: no {'/'.join(SUFFIXES)} files")
    if run_channels is None and columns is None and header:
        warnings.warn(f"{path}: the run records no channel names (its training data had "
                      "none): columns are taken by position", stacklevel=2)
    series, names, first, warned = [], [], None, set()
    for f in tqdm(files, desc="read", unit="file", disable=not progress or len(files) < 100,
                  dynamic_ncols=True, mininterval=0.5):
        values, cols = _read_file(f, time_column, columns, run_channels, subset, header,
                                  warned)
        if len(cols) != n_channels:
            raise DataError(f"{f}: {len(cols)} channels (columns {cols}); the run's encoder was "
                            f"trained on {n_channels}")
        if first is None:
            first = (f, cols)
        elif cols != first[1]:
            raise DataError(f"{f}: columns {cols} differ from those of {first[0]}: {first[1]}")
        series.append(values)
        names.append(f.relative_to(root).as_posix())
    return SeriesSet(series, None, [], source=str(path), names=names,
                     channels=first[1] if header else None)


def _read_file(f: Path, time_column: str | None, columns: list[str] | None,
               run_channels: list[str] | None, subset: bool, header: bool,
               warned: set[str]) -> tuple[np.ndarray, list[str]]:
    """(T, C) values and channel names of one file, selected as read_input says."""
    from src.data.series_files import Table

    table = Table(f, header=header)
    if not header:
        return table.values(None, None, warned)
    if columns is not None or run_channels is None:
        return table.values(time_column, columns, warned)
    have = table.channel_names(time_column)
    missing = [c for c in run_channels if c not in have]
    extra = [] if subset else [c for c in have if c not in run_channels]
    if missing or extra:
        what = "; ".join(([f"missing {missing}"] if missing else [])
                         + ([f"not in the run: {extra}"] if extra else []))
        raise DataError(f"{f}: columns {have} do not match the run's channels {run_channels} "
                        f"({what}); columns=[...] names the file's columns for the run's "
                        "channels in order, header=false reads CSV files without a header "
                        "row by position")
    return table.values(time_column, run_channels, warned)


def run_channels(run_dir: str | Path, cfg: Any, checkpoint: str) -> list[str] | None:
    """The channel names of a run: those its checkpoint records (SeriesDataModule
    channel_names); for a dataset=folder run that predates them, dataset.loader.columns or
    the header of its first training file when the folder is still there; None when its
    data had no names (.npz arrays, the published and bundled datasets)."""
    from src.data.series_files import folder_channels
    from src.run.load import read_run_checkpoint

    names = read_run_checkpoint(run_dir, checkpoint).get("SeriesDataModule", {}).get(
        "channel_names")
    if names is not None:
        return [str(n) for n in names]
    loader = cfg.dataset.get("loader") or {}
    if loader.get("_target_") != "src.data.series_files.load_folder":
        return None
    try:
        return folder_channels(loader.get("root"), loader.get("labels", "folders"),
                               loader.get("time_column", "time"), _plain(loader.get("columns")))
    except DataError:
        return None


def _plain(v: Any) -> Any:
    """A config value as plain Python (lists of a DictConfig become lists)."""
    return OmegaConf.to_object(v) if OmegaConf.is_config(v) else v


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
    """time_column/data_key of the run's dataset loader when it has them, else those of
    conf/dataset/folder.yaml and conf/dataset/npz.yaml. (The columns default to the run's
    channel names: run_channels.)"""
    found: dict[str, Any] = {}
    loaders = [run_cfg.dataset.get("loader", {})] + [
        OmegaConf.load(CONF / "dataset" / f"{name}.yaml").loader for name in ("folder", "npz")]
    for key in DEFAULTED:
        for loader in loaders:
            if key in loader:
                found[key] = _plain(loader[key])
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
