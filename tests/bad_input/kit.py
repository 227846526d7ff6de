"""The bad-input table's kit: the Case row, its Ctx, and the makers of bad inputs.

tests/test_bad_input.py runs the table; its rows live there and in the modules of this
package (one per area), which import what they need from here.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import torch

from tests.conftest import compose_cfg

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["model/encoder=small_cnn", "trainer.max_steps=4", "dataset.batch_size=8", "threads=1",
        "callbacks.clusterability=null"]
API_TINY = dict(max_steps=2, progress=False, threads=1)
RUN_CHANNELS = 6  # the trained_run fixture: BasicMotions, 6 channels
OFFSET = 1e8


# ---------------------------------------------------------------- the table


@dataclass
class Case:
    """One bad or edge input.

    entry:  train (src.train.run in-process; build gives overrides, or (overrides, run_dir)),
            cli (python -m src.train; build gives the arguments), evaluate | encode | export |
            report (their main(argv); build gives argv), api or load_* (build gives a
            callable of no arguments).
    expect: fragments that must all be in the message (or, for a row that succeeds, in the
            output); raises: the exception type (None: the input must work); code: the
            exit code of a SystemExit that carries one (argparse); warns: a fragment of a
            warning that must be emitted; forbid: fragments the message must not hold;
            check(ctx, result): more assertions on a row's result; env: environment
            variables set for the row.
    """

    id: str
    entry: str
    build: Callable[[Ctx], Any]
    expect: tuple[str, ...] = ()
    raises: type[BaseException] | None = SystemExit
    code: int | None = None
    warns: str | None = None
    forbid: tuple[str, ...] = ()
    check: Callable[[Ctx, Any], None] | None = None
    env: dict[str, str] = field(default_factory=dict)
    marks: tuple = ()


class Ctx:
    """A row's tmp_path, and a copy of the session's finished tiny run made on first use."""

    def __init__(self, tmp_path: Path, request: pytest.FixtureRequest):
        self.tmp = tmp_path
        self.request = request
        self._run: Path | None = None
        self.run_dir = tmp_path / "run"  # where a `train` row trains
        self.marker = tmp_path / "payload_ran"  # what a malicious checkpoint would create

    @property
    def run(self) -> Path:
        """A finished run (copy of tests/conftest.py trained_run), free to modify."""
        if self._run is None:
            self._run = self.tmp / "finished"
            shutil.copytree(self.request.getfixturevalue("trained_run"), self._run)
        return self._run

    @property
    def ckpt(self) -> Path:
        return self.run / "checkpoints" / "last.ckpt"


# ---------------------------------------------------------------- input makers


def _rng() -> np.random.Generator:
    return np.random.default_rng(0)


def npz(ctx: Ctx, data: np.ndarray | None = None, labels: Any = "default",
        name: str = "d.npz") -> Path:
    """An .npz with `data` (default 12 x 20 x 2 noise) and `labels` (default a a b b c c x2;
    None: no labels array)."""
    data = _rng().normal(size=(12, 20, 2)) if data is None else data
    if isinstance(labels, str) and labels == "default":
        labels = np.array(list("aabbcc" * 2))[: len(data)]
    path = ctx.tmp / name
    np.savez(path, data=data, **({} if labels is None else {"labels": labels}))
    return path


def npz_run(ctx: Ctx, *extra: str, **kw: Any) -> list[str]:
    """Overrides of a tiny dataset=npz run on npz(ctx, **kw)."""
    return ["dataset=npz", f"dataset.path={npz(ctx, **kw)}", *TINY, *extra]


def _frame(t: int = 12, columns: tuple[str, ...] = ("fx", "fy"), seed: int = 0) -> pd.DataFrame:
    x = np.random.default_rng(seed).normal(size=(t, len(columns)))
    return pd.DataFrame({"time": np.arange(t) * 0.01, **dict(zip(columns, x.T, strict=True))})


def folder(ctx: Ctx, suffix: str = ".csv", classes: tuple[str, ...] = ("fault", "normal"),
           per_class: int = 3) -> Path:
    """root/<class>/s<i><suffix>: one series (time, fx, fy; 12 steps) per file."""
    root = ctx.tmp / "logs"
    for c in classes:
        (root / c).mkdir(parents=True, exist_ok=True)
        for i in range(per_class):
            write(root / c / f"s{i}{suffix}", _frame(seed=i))
    return root


def write(path: Path, frame: pd.DataFrame) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(path, index=False) if path.suffix == ".csv" else frame.to_parquet(path)
    return path


def folder_run(ctx: Ctx, edit: Callable[[Path], Any] | None = None, *extra: str,
               suffix: str = ".csv") -> list[str]:
    """Overrides of a tiny dataset=folder run on folder(ctx), after edit(root)."""
    root = folder(ctx, suffix)
    if edit is not None:
        edit(root)
    return ["dataset=folder", f"dataset.root={root}", *TINY, *extra]


def _nan_inside(root: Path) -> None:
    f = _frame()
    f.loc[4, "fy"] = np.nan
    write(root / "normal" / "s1.csv", f)


def published(ctx: Ctx, edit: Callable[[dict[str, np.ndarray]], None] | None = None,
              part: str = "training") -> Path:
    """The published manipulation files (fixed variant): training, val, test."""
    stem = "manipulation_std_resampled"
    for p, n in (("training", 4), ("val", 3), ("test", 2)):
        arrays = {"data": _rng().normal(size=(n, 6, 3)), "labels": np.arange(n, dtype=float) % 2}
        if p == part and edit is not None:
            edit(arrays)
        np.savez(ctx.tmp / f"{stem}_{p}_set.npz", **arrays)
    return ctx.tmp


LP_ROW = "\t1\t2\t3\t4\t5\t6\n"
LP_14_ROWS = "normal\n" + LP_ROW * 14


def uci(ctx: Ctx, text: str) -> Path:
    (ctx.tmp / "lp1.data").write_text(text)
    return ctx.tmp


def boreal(ctx: Ctx, imu_00: str | None = None) -> Path:
    """ASPHALT and ICE, 3 runs each of imu (100 Hz) and pro (6.5 Hz) files, 3 s."""
    for terrain in ("ASPHALT", "ICE"):
        d = ctx.tmp / terrain
        d.mkdir(parents=True, exist_ok=True)
        for k in range(3):
            t = np.arange(0, 3.0, 0.01)
            (d / f"imu_{k:02d}.csv").write_text("time,wx,wy,wz,ax,ay,az\n" + "".join(
                f"{x:.2f},{x},1,2,3,4,5\n" for x in t))
            t = np.arange(0, 3.0, 1 / 6.5)
            (d / f"pro_{k:02d}.csv").write_text("time,curL,curR,velL,velR\n" + "".join(
                f"{x},{2 * x},0,1,1\n" for x in t))
    if imu_00 is not None:
        (ctx.tmp / "ASPHALT" / "imu_00.csv").write_text(imu_00)
    return ctx.tmp


IMU = "time,wx,wy,wz,ax,ay,az\n"
IMU_TIME_REPEATS = IMU + "0,1,2,3,4,5,6\n0,1,2,3,4,5,6\n"


def truncated(ctx: Ctx) -> Path:
    """The run's checkpoint cut to half its size (a copy interrupted, a full disk)."""
    data = ctx.ckpt.read_bytes()
    ctx.ckpt.write_bytes(data[: len(data) // 2])
    return ctx.ckpt


class _Payload:
    """Pickles as a call of os.system: what a checkpoint from a stranger may hold."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def malicious(ctx: Ctx, path: Path | None = None) -> Path:
    """A checkpoint (by default the run's) whose unpickling would run a shell command."""
    path = path or ctx.ckpt
    torch.save({"state_dict": {"w": _Payload(ctx.marker)}, "format": "tsrep-api/1"}, path)
    return path


def _payload_did_not_run(ctx: Ctx, _: Any) -> None:
    assert not ctx.marker.exists(), "the pickled payload ran"


NO_CODE = dict(raises=SystemExit, forbid=("weights_only=False",),
               env={"TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD": "1"}, check=_payload_did_not_run)


def api(fn: Callable[[Ctx], Any]) -> Callable[[Ctx], Callable[[], Any]]:
    return lambda ctx: (lambda: fn(ctx))


def _tsrep(**kw: Any):
    from src import TSRep

    return TSRep(**{**API_TINY, **kw})


def _x(n: int = 6, t: int = 20, c: int = 2) -> np.ndarray:
    return _rng().normal(size=(n, t, c))


def _enc(ctx: Ctx, *extra: str, input: Path | None = None, output: str = "z.npy",
         cut: bool = False, payload: bool = False) -> list[str]:
    """src.encode arguments on the finished run (input: a 3-series 6-channel npz), its
    checkpoint truncated (cut) or replaced by a pickle holding code (payload)."""
    if cut:
        truncated(ctx)
    if payload:
        malicious(ctx)
    if input is None:
        input = ctx.tmp / "x6.npz"
        np.savez(input, data=_rng().normal(size=(3, 30, RUN_CHANNELS)))
    return [f"run_dir={ctx.run}", f"input={input}", f"output={ctx.tmp / output}",
            "progress=false", *extra]


# ---------------------------------------------------------------- checks of rows that work


def _metrics(ctx: Ctx, run_dir: Path | None = None) -> dict[str, Any]:
    return json.loads(((run_dir or ctx.run_dir) / "metrics.json").read_text())


def _finite_numbers(m: dict[str, Any]) -> None:
    bad = {k: v for k, v in m.items() if isinstance(v, float) and not np.isfinite(v)}
    assert not bad, f"non-finite metrics {bad}"


def _overwritten(ctx: Ctx, _: Any) -> None:
    m = _metrics(ctx, ctx.run)
    assert m["dataset"] == "npz" and m["steps"] == 4  # the new run, not the old one (6 steps)
    old = {p.name for p in (ctx.request.getfixturevalue("trained_run") / "tb").rglob("events.*")}
    events = {p.name for p in (ctx.run / "tb").rglob("events.*")}
    assert old and events and not old & events, (old, events)  # the old run's events deleted


def _one_series_per_class(ctx: Ctx, _: Any) -> None:
    assert (ctx.run_dir / "checkpoints" / "last.ckpt").is_file()
    m = _metrics(ctx)
    assert m["n_train"] == 3 and m["n_test"] == 3
    skipped = m.get("skipped_metrics") or {}
    assert any(k.startswith("cluster") for k in skipped), skipped
    assert all(isinstance(v, str) and v for v in skipped.values())
    _finite_numbers(m)


def _trained_with_test_only_class(ctx: Ctx, _: Any) -> None:
    m = _metrics(ctx)
    assert m["steps"] == 4 and "classify/acc" in m
    _finite_numbers(m)


def _unlabelled_then_encoded(ctx: Ctx, _: Any) -> None:
    from src.encode import main

    m = _metrics(ctx)
    assert m["steps"] == 4
    assert m["skipped_metrics"] and all("unlabelled data" in v
                                        for v in m["skipped_metrics"].values())
    # run() in-process writes run_config.yaml; .hydra/config.yaml (what src.encode reads) is
    # written by Hydra's command line, with the same unresolved config.
    (ctx.run_dir / ".hydra").mkdir()
    shutil.copy(ctx.run_dir / "run_config.yaml", ctx.run_dir / ".hydra" / "config.yaml")
    out = ctx.tmp / "z.npy"
    main([f"run_dir={ctx.run_dir}", f"input={ctx.tmp / 'd.npz'}", f"output={out}",
          "progress=false"])
    z = np.load(out)
    assert z.shape == (12, 4) and np.isfinite(z).all()


def _resumed_to_8(ctx: Ctx, res: subprocess.CompletedProcess) -> None:
    assert _metrics(ctx, ctx.run)["steps"] == 8
    assert "resume=true: trainer.max_steps=8" in res.stdout


def _offset_kept(ctx: Ctx, est: Any) -> None:
    x = _x(8, 40)
    assert est.mean_.dtype == np.float64 and abs(est.mean_[0] - OFFSET) < 1
    assert abs(est.std_[0] - x[..., 0].std()) < 1e-6  # the variance survives the offset
    z = est.transform(x + [OFFSET, 0.0])
    assert np.isfinite(z).all() and np.ptp(z, axis=0).max() > 1e-3


def _offset_dm(ctx: Ctx) -> Any:
    from hydra.utils import instantiate

    from src.data.datamodule import SeriesDataModule

    path = npz(ctx, _x(8, 40) + [OFFSET, 0.0], labels=None)
    cfg = compose_cfg(["dataset=npz", f"dataset.path={path}", "dataset.labels=null"])
    dm = SeriesDataModule(instantiate(cfg.dataset.loader), batch_size=4, eval_batch_size=8,
                          seed=0)
    dm.setup("fit")
    return dm


def _unit_std(ctx: Ctx, dm: Any) -> None:
    allsteps = np.concatenate(dm.train_set.series)
    np.testing.assert_allclose(allsteps.std(0), [1.0, 1.0], rtol=1e-5)
    assert dm.state_dict()["mean"].dtype == torch.float64


def _archive(ctx: Ctx) -> Path:
    """root/metadata.csv beside the class folders, ' fx' headers, a linked class folder."""
    root, store = ctx.tmp / "archive", ctx.tmp / "store"
    for i in range(3):
        write(root / "Class A" / f"s{i}.csv", _frame(columns=(" fx", " fy"), seed=i))
        write(store / f"s{i}.csv", _frame(columns=(" fx", " fy"), seed=10 + i))
    os.symlink(store, root / "Class B")
    (root / "metadata.csv").write_text("file,class\n")
    return root


def _archive_loaded(ctx: Ctx, s: Any) -> None:
    names = sorted([*s.train.names, *s.test.names])
    assert names == [f"Class {c}/s{i}.csv" for c in "AB" for i in range(3)]  # link followed
    assert s.train.class_names == ["Class A", "Class B"] and s.train.n_channels == 2


def _load_folder(**kw: Any) -> Callable[[Path], Any]:
    from src.data.series_files import load_folder

    return lambda root: load_folder(root, **kw)


# ---------------------------------------------------------------- helpers of the rows


def _with(x: np.ndarray, where: tuple, value: float) -> np.ndarray:
    x = x.copy()
    x[where] = value
    return x


def _corrupt_npz(ctx: Ctx) -> Path:
    path = ctx.tmp / "bad.npz"
    path.write_bytes(b"PK\x03\x04 not a zip archive")
    return path


def _mkdir(ctx: Ctx, name: str) -> Path:
    (ctx.tmp / name).mkdir()
    return ctx.tmp / name


def _touch(ctx: Ctx, name: str) -> Path:
    (ctx.tmp / name).write_text("x")
    return ctx.tmp / name


def _cut(ctx: Ctx) -> Path:
    return truncated(ctx).parents[1]


def _bad(ctx: Ctx) -> Path:
    return malicious(ctx).parents[1]


def _without_ckpt(ctx: Ctx) -> Path:
    shutil.rmtree(ctx.run / "checkpoints")
    (ctx.run / "metrics.json").unlink()
    return ctx.run


def _cut_copy(ctx: Ctx) -> Path:
    """A TSRep.save file cut short: the run's encoder saved, then half of it kept."""
    path = _from_run(ctx.ckpt).save(ctx.tmp / "m.pt")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _save_naming_a_target(ctx: Ctx) -> Path:
    """A TSRep.save file of plain values only (it passes weights_only=True) whose model config
    names builtins.open as the encoder's _target_, to create the marker file."""
    path = ctx.tmp / "m.pt"
    torch.save({"format": "tsrep-api/1", "params": {}, "encoder": {}, "mean": None,
                "std": None, "n_channels": 2, "eval_batch_size": 8,
                "model_config": {"encoder": {"_target_": "builtins.open",
                                             "_args_": [str(ctx.marker), "w"]}}}, path)
    return path


def _bad_metrics(ctx: Ctx) -> Path:
    (ctx.run / "metrics.json").write_text('{"steps": 6, "data')
    return ctx.run


def _from_run(ckpt: Path):
    from src import TSRep

    return TSRep.from_run(ckpt.parents[1] if ckpt.name.endswith(".ckpt") else ckpt)


def _load(path: Path):
    from src import TSRep

    return TSRep.load(path)


def _published(*args: Any, **kw: Any):
    from src.data.published import load_published

    return load_published(*args, **kw)


def _uci(*args: Any, **kw: Any):
    from src.data.uci_robot import load_uci_robot

    return load_uci_robot(*args, **kw)


def _boreal(root: Path, **kw: Any):
    from src.data.borealtc import load_borealtc

    return load_borealtc(root, **{"classes": ["ASPHALT", "ICE"], "windows": 1.0, **kw})


def _data_error() -> type[BaseException]:
    from src.data.series import DataError

    return DataError


def _missing() -> type[BaseException]:
    from src.data.series import MissingDataError

    return MissingDataError


def _run_error() -> type[BaseException]:
    from src.run.load import RunError

    return RunError


def _checkpoint_error() -> type[BaseException]:
    from src.run.load import CheckpointError

    return CheckpointError


def _not_fitted() -> type[BaseException]:
    from sklearn.exceptions import NotFittedError

    return NotFittedError
