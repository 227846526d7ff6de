"""The files src.encode (and src.monitor) reads and writes: the input series read by the
run's channel names (`read_input`, `run_channels`, the reading defaults of the run's dataset
config) and the representations written as .npy or .parquet (`write_output`). The
command line and its keys are src/encode.py's documentation."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from src.data.series import DataError, SeriesSet
from src.io.paths import CONF

OUTPUT_SUFFIXES = (".npy", ".parquet")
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
