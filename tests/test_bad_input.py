"""Bad and edge inputs, one table row each (issue 14, "Trustworthy runs").

Each Case names an input made on the fly in tmp_path, the entry point it goes to, and what
the user must get: for the command lines (train, evaluate, encode, export, report) a
SystemExit whose message starts with "error:" (or a usage line) and names the file, series
or value; for the Python API and the loaders an exception of a given type and message; for
an edge input that must work, the run or result it gives. No row may print a Traceback.
The entry points run in-process (capsys) except the few `cli` rows, which need Hydra's own
command line (a finished run folder, resume). docs/reliability.md lists the rows in words.

"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import torch

from tests.conftest import compose_cfg, train_cli

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["trainer.max_steps=4", "model.encoder.channels=8", "model.encoder.depth=3",
        "model.encoder.reduced_size=8", "model.encoder.out_dim=4", "dataset.batch_size=8",
        "threads=1", "callbacks.clusterability=null"]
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
    events = list((ctx.run / "tb").rglob("events.*"))
    assert len(events) == 1, events  # the old run's TensorBoard events were deleted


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
    from src.data.custom import load_folder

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
    from src.runs import RunError

    return RunError


def _checkpoint_error() -> type[BaseException]:
    from src.runs import CheckpointError

    return CheckpointError


def _not_fitted() -> type[BaseException]:
    from sklearn.exceptions import NotFittedError

    return NotFittedError


# ---------------------------------------------------------------- the rows

CASES: list[Case] = [
    # ------------------------------------------------ dataset=npz (train, in-process)
    Case("npz-no-path", "train", lambda c: ["dataset=npz", *TINY],
         ("dataset=npz needs dataset.path",)),
    Case("npz-missing-file", "train",
         lambda c: ["dataset=npz", f"dataset.path={c.tmp / 'absent.npz'}", *TINY],
         ("absent.npz not found", "dataset.path")),
    Case("npz-corrupt", "train", lambda c: ["dataset=npz", f"dataset.path={_corrupt_npz(c)}",
                                            *TINY],
         ("bad.npz: not a readable .npz file",)),
    Case("npz-pickled-object-array", "train", lambda c: npz_run(
        c, data=np.array([np.zeros((3, 2)), np.zeros((4, 2))], dtype=object), labels=[0, 1]),
         ("d.npz: not a readable .npz file", "allow_pickle=False")),
    Case("npz-nan-inside", "train", lambda c: npz_run(c, data=_with(_x(12), (1, 2, 0), np.nan)),
         ("series d.npz[1] holds a non-finite value nan at step 2, channel 0",)),
    Case("npz-inf", "train", lambda c: npz_run(c, data=_with(_x(12), (3, 5, 1), np.inf)),
         ("series d.npz[3] holds a non-finite value inf at step 5, channel 1",)),
    Case("npz-all-nan-series", "train", lambda c: npz_run(c, data=_with(_x(12), (4,), np.nan)),
         ("series d.npz[4] is empty (length 0)",)),
    Case("npz-wrong-rank", "train", lambda c: npz_run(c, data=_x(12)[:, :, 0]),
         ("d.npz: 'data' has shape (12, 20); expected (N, T, C)",)),
    Case("npz-not-numeric", "train", lambda c: npz_run(c, data=np.full((12, 20, 2), "x")),
         ("d.npz: 'data' is not numeric",)),
    Case("npz-label-count", "train", lambda c: npz_run(c, labels=np.zeros(5)),
         ("d.npz: 'labels' has shape (5,) for 12 series",)),
    Case("npz-no-labels-array", "train", lambda c: npz_run(c, labels=None),
         ("d.npz: no array 'labels'", "dataset.labels=null")),
    Case("npz-test-file-channels-differ", "train", lambda c: npz_run(
        c, f"dataset.test_path={npz(c, _x(4, 20, 3), name='test.npz')}"),
         ("series test.npz[0] has 3 channels; the first series has 2",)),
    Case("npz-series-too-short", "train", lambda c: npz_run(c, data=_x(12, 1)),
         ("series d.npz[", "has length 1; the view sampler needs at least 2 steps")),
    Case("npz-test-fraction-out-of-range", "train",
         lambda c: npz_run(c, "dataset.loader.test_fraction=1.5"),
         ("test_fraction must lie strictly between 0 and 1, got 1.5",)),
    # ------------------------------------------------ labels
    Case("npz-nan-labels", "train",
         lambda c: npz_run(c, labels=np.array([0.0, 1.0, np.nan] * 4)),
         ("series d.npz[2] has no label (nan); 4 of 12 series lack a label",
          "dataset.labels=null")),
    Case("npz-text-nan-label", "train",
         lambda c: npz_run(c, labels=np.array(["a", "b", "nan"] * 4)),
         ("series d.npz[2] has no label ('nan')",)),
    Case("single-class-train-set", "train", lambda c: npz_run(c, labels=np.array(["a"] * 12)),
         ("the train set holds one class ('a')", "dataset.labels=null")),
    Case("nominal-class-not-a-class", "train",
         lambda c: npz_run(c, "dataset.eval.nominal_class=zzz"),
         ("no class named 'zzz'; the classes are ['a', 'b', 'c']",)),
    Case("unlabelled-with-nominal-class", "train", lambda c: npz_run(
        c, "dataset.labels=null", "dataset.eval.classify=false", "dataset.eval.nominal_class=a",
        labels=None),
         ("the data is unlabelled, so dataset.eval.nominal_class='a' cannot be used",)),
    Case("classes-only-in-test-set", "train", lambda c: npz_run(
        c, f"dataset.test_path={npz(c, _x(6), np.array(list('abcabc')), 'test.npz')}",
        labels=np.array(list("ab" * 6))),
         raises=None, warns="classes ['c'] appear only in the test set",
         check=_trained_with_test_only_class),
    Case("one-train-series-per-class", "train", lambda c: npz_run(
        c, "dataset.loader.test_fraction=0.5", data=_x(6), labels=np.array(list("aabbcc"))),
         raises=None, check=_one_series_per_class),
    Case("unlabelled-npz-trains-and-encodes", "train", lambda c: npz_run(
        c, "dataset.labels=null", "dataset.eval.classify=false", labels=None),
         ("unlabelled data",), raises=None, check=_unlabelled_then_encoded),
    # ------------------------------------------------ dataset=folder, CSV and Parquet
    Case("folder-no-root", "train", lambda c: ["dataset=folder", *TINY],
         ("dataset=folder needs dataset.root",)),
    Case("folder-root-missing", "train",
         lambda c: ["dataset=folder", f"dataset.root={c.tmp / 'nowhere'}", *TINY],
         ("nowhere not found: dataset.root must be a folder",)),
    Case("csv-nan-inside", "train", lambda c: folder_run(c, _nan_inside),
         ("series normal/s1.csv holds a non-finite value nan at step 4, channel 1",)),
    Case("csv-inf", "train", lambda c: folder_run(c, lambda r: (r / "fault" / "s2.csv").write_text(
        "time,fx,fy\n0,1,2\n1,inf,3\n")),
         ("series fault/s2.csv holds a non-finite value inf at step 1, channel 0",)),
    Case("csv-empty", "train", lambda c: folder_run(
        c, lambda r: (r / "normal" / "s0.csv").write_text("")),
         ("normal/s0.csv: empty file",)),
    Case("csv-header-only", "train", lambda c: folder_run(
        c, lambda r: (r / "normal" / "s0.csv").write_text("time,fx,fy\n")),
         ("normal/s0.csv: no rows",)),
    Case("csv-non-numeric-cell", "train", lambda c: folder_run(
        c, lambda r: (r / "normal" / "s2.csv").write_text("time,fx,fy\n0,1,2\n1,2,high\n")),
         ("normal/s2.csv: non-numeric value 'high' in column 'fy', data row 1",)),
    Case("csv-time-column-only", "train", lambda c: folder_run(
        c, lambda r: (r / "normal" / "s2.csv").write_text("time\n0\n1\n")),
         ("normal/s2.csv: no channel column",)),
    Case("csv-channels-differ", "train", lambda c: folder_run(
        c, lambda r: write(r / "normal" / "s1.csv", _frame(columns=("fx",)))),
         ("normal/s1.csv: columns ['fx'] differ from those of fault/s0.csv: ['fx', 'fy']",)),
    Case("csv-selected-column-absent", "train",
         lambda c: folder_run(c, None, "dataset.loader.columns=[fx,fz]"),
         ("fault/s0.csv: no column ['fz'] (the columns are ['fx', 'fy'])",)),
    Case("csv-columns-equal-once-stripped", "train", lambda c: folder_run(
        c, lambda r: (r / "normal" / "s1.csv").write_text("time,fx, fx\n0,1,2\n1,2,3\n")),
         ("normal/s1.csv: columns 'fx' and ' fx' are both 'fx'",)),
    Case("folder-files-but-no-class-folders", "train", lambda c: folder_run(
        c, lambda r: [shutil.move(str(p), r / f"{p.parent.name}_{p.name}")
                      for p in sorted(r.glob("*/*.csv"))]),
         ("no .csv/.parquet/.pq files in class sub-folders",)),
    Case("parquet-corrupt", "train", lambda c: folder_run(
        c, lambda r: (r / "fault" / "s1.parquet").write_bytes(b"PAR1 not a parquet file"),
        suffix=".parquet"),
         ("fault/s1.parquet: not a readable .parquet file",)),
    Case("parquet-nan-inside", "train", lambda c: folder_run(
        c, lambda r: write(r / "normal" / "s0.parquet", _frame().assign(
            fx=lambda f: f.fx.where(f.index != 3))), suffix=".parquet"),
         ("series normal/s0.parquet holds a non-finite value nan at step 3, channel 0",)),
    Case("parquet-non-numeric-column", "train", lambda c: folder_run(
        c, lambda r: write(r / "normal" / "s0.parquet", _frame().assign(fy="x")),
        suffix=".parquet"),
         ("normal/s0.parquet: non-numeric value 'x' in column 'fy', data row 0",)),
    Case("labels-csv-absent", "train", lambda c: folder_run(c, None, "dataset.labels=labels.csv"),
         ("labels.csv not found: the labels file (columns file,label)",)),
    Case("labels-csv-wrong-columns", "train", lambda c: folder_run(
        c, lambda r: (r / "labels.csv").write_text("name,class\nfault/s0.csv,x\n"),
        "dataset.labels=labels.csv"),
         ("labels.csv: the labels file needs columns 'file' and 'label'",
          "(it has ['name', 'class'])")),
    Case("labels-csv-file-without-label", "train", lambda c: folder_run(
        c, lambda r: (r / "labels.csv").write_text("file,label\n" + "".join(
            f"{p.relative_to(r).as_posix()},x\n" for p in sorted(r.glob("*/*.csv"))[:-1])),
        "dataset.labels=labels.csv"),
         ("normal/s2.csv: no label for 'normal/s2.csv' in", "labels.csv")),
    Case("labels-csv-empty-label", "train", lambda c: folder_run(
        c, lambda r: (r / "labels.csv").write_text("file,label\n" + "".join(
            f"{p.relative_to(r).as_posix()},{'' if i == 1 else 'x'}\n"
            for i, p in enumerate(sorted(r.glob("*/*.csv"))))),
        "dataset.labels=labels.csv"),
         ("labels.csv: no label for ['fault/s1.csv']",)),
    Case("labels-csv-nan-label", "train", lambda c: folder_run(
        c, lambda r: (r / "labels.csv").write_text("file,label\n" + "".join(
            f"{p.relative_to(r).as_posix()},{'nan' if i == 1 else 'x' if i % 2 else 'y'}\n"
            for i, p in enumerate(sorted(r.glob("*/*.csv"))))),
        "dataset.labels=labels.csv"),
         ("series fault/s1.csv has no label ('nan')",)),
    Case("labels-csv-lists-absent-file", "train", lambda c: folder_run(
        c, lambda r: (r / "labels.csv").write_text("file,label\nfault/zzz.csv,x\n"),
        "dataset.labels=labels.csv"),
         ("listed files not found under", "['fault/zzz.csv']")),
    # ------------------------------------------------ uci_robot and borealtc (train)
    Case("uci-robot-sample-rows", "train", lambda c: [
        "dataset=uci_robot", f"dataset.root={uci(c, LP_14_ROWS)}",
        "dataset.problems=[lp1]", *TINY],
         ("lp1.data: sample 0 ('normal', line 1) has 14 rows; expected 15",)),
    Case("borealtc-time-not-increasing", "train", lambda c: [
        "dataset=borealtc", f"dataset.root={boreal(c, IMU_TIME_REPEATS)}",
        "dataset.loader.classes=[ASPHALT,ICE]", *TINY],
         ("ASPHALT/imu_00.csv: time 0.0 at data row 1 does not increase",)),
    # ------------------------------------------------ the loaders called directly
    Case("published-missing-file", "load_published", api(
        lambda c: _published("manipulation", "test", root=c.tmp / "none")),
         ("manipulation_std_resampled_training_set.npz not found",
          "python -m src.data.download manipulation"), raises=_missing()),
    Case("published-unknown-dataset", "load_published",
         api(lambda c: _published("boats", "test")), ("unknown published dataset 'boats'",),
         raises=_data_error()),
    Case("published-nan-label", "load_published", api(lambda c: _published(
        "manipulation", "val_test", root=published(c, lambda a: a["labels"].__setitem__(1, np.nan),
                                                   "val"))),
         ("manipulation_std_resampled_val_set.npz: series "
          "manipulation_std_resampled_val_set.npz[1] has no label (nan)",),
         raises=_data_error()),
    Case("published-nan-inside", "load_published", api(lambda c: _published(
        "manipulation", "test", root=published(c, lambda a: a["data"].__setitem__((2, 1, 0),
                                                                                 np.nan)))),
         ("series manipulation_std_resampled_training_set.npz[2] holds a non-finite value nan "
          "at step 1, channel 0",), raises=_data_error()),
    Case("published-modality-not-qcat", "load_published",
         api(lambda c: _published("manipulation", "test", modality="imu")),
         ("manipulation: modality 'imu' applies to qcat and qcat6 only",),
         raises=_data_error()),
    Case("uci-robot-missing-file", "load_uci_robot",
         api(lambda c: _uci(c.tmp / "none", ["lp2"])),
         ("lp2.data not found", "python -m src.data.download uci_robot"), raises=_missing()),
    Case("uci-robot-values-per-row", "load_uci_robot",
         api(lambda c: _uci(uci(c, "normal\n" + LP_ROW * 3 + "\t1\t2\n"), ["lp1"])),
         ("lp1.data: sample 0 ('normal'), line 5 has 2 values; expected 6",),
         raises=_data_error()),
    Case("uci-robot-numbers-before-class", "load_uci_robot",
         api(lambda c: _uci(uci(c, LP_ROW), ["lp1"])),
         ("lp1.data: line 1 holds numbers before any class name",), raises=_data_error()),
    Case("borealtc-missing-column", "load_borealtc", api(lambda c: _boreal(
        boreal(c, "time,wx,wy,wz,ax,ay\n0,1,2,3,4,5\n"))),
         ("ASPHALT/imu_00.csv: no column ['az']",), raises=_data_error()),
    Case("borealtc-empty-cell", "load_borealtc", api(lambda c: _boreal(
        boreal(c, IMU + "0,1,2,3,4,5,6\n0.01,1,,3,4,5,6\n"))),
         ("ASPHALT/imu_00.csv: value nan in column 'wy', data row 1",), raises=_data_error()),
    Case("borealtc-missing-class-folder", "load_borealtc",
         api(lambda c: _boreal(c.tmp, classes=["SNOW"])),
         ("SNOW not found", "python -m src.data.download borealtc"), raises=_missing()),
    Case("borealtc-window-longer-than-runs", "load_borealtc",
         api(lambda c: _boreal(boreal(c), windows=10.0)),
         ("no usable run in ['ASPHALT', 'ICE']",), raises=_data_error(),
         warns="shorter than one window of 500"),
    # the data-trust work (float64 offset, NaN labels above, real log archives)
    Case("npz-float64-offset-keeps-variance", "load_npz", lambda c: (lambda: _offset_dm(c)),
         raises=None, check=_unit_std),
    Case("folder-archive-metadata-links-spaces", "load_folder",
         lambda c: (lambda: _load_folder(test_fraction=0.34)(_archive(c))),
         raises=None, warns="ignored 1 file(s) outside the class sub-folders, first "
                            "'metadata.csv'", check=_archive_loaded),
    Case("folder-column-names-stripped", "load_folder",
         lambda c: (lambda: _load_folder(test_fraction=0.34, columns=["fx", "fy"])(_archive(c))),
         raises=None, warns="column names stripped of surrounding spaces: ' fx' -> 'fx', "
                            "' fy' -> 'fy'", check=_archive_loaded),
    # ------------------------------------------------ configs (pre-training checks)
    Case("seed-not-integer", "train", lambda c: npz_run(c, "seed=1.5"),
         ("seed=1.5: must be an integer",)),
    Case("seed-negative", "train", lambda c: npz_run(c, "seed=-1"),
         ("seed=-1: must be at least 0",)),
    Case("threads-zero", "train", lambda c: npz_run(c, "threads=0"),
         ("threads=0: must be at least 1",)),
    Case("batch-size-one", "train", lambda c: npz_run(c, "dataset.batch_size=1"),
         ("dataset.batch_size=1: must be at least 2",)),
    Case("eval-batch-size-zero", "train", lambda c: npz_run(c, "dataset.eval_batch_size=0"),
         ("dataset.eval_batch_size=0: must be at least 1",)),
    Case("max-steps-zero", "train", lambda c: npz_run(c, "trainer.max_steps=0"),
         ("trainer.max_steps=0: must be at least 1",)),
    Case("max-steps-not-integer", "train", lambda c: npz_run(c, "trainer.max_steps=2.5"),
         ("trainer.max_steps=2.5: must be an integer",)),
    Case("checkpoint-interval-negative", "train", lambda c: npz_run(c, "checkpoint.every_n_steps=-1"),
         ("checkpoint.every_n_steps=-1: must be at least 0",)),
    Case("lr-negative", "train", lambda c: npz_run(c, "model.optimizer.lr=-1"),
         ("model.optimizer.lr",)),
    Case("lr-not-a-number", "train", lambda c: npz_run(c, "model.optimizer.lr=abc"),
         ("model.optimizer.lr",)),
    Case("sampler-min-frac-above-max-frac", "train", lambda c: npz_run(
        c, "model.sampler.min_frac=0.9", "model.sampler.max_frac=0.1"),
         ("min_frac",)),
    Case("encoder-out-dim-zero", "train", lambda c: npz_run(c, "model.encoder.out_dim=0"),
         ("model.encoder.out_dim",)),
    Case("bank-p-above-one", "train", lambda c: npz_run(c, "model.bank.p=2.0"),
         ("model.bank.p",)),
    # ------------------------------------------------ run folders
    Case("fresh-run-into-a-run-folder", "train", lambda c: (npz_run(c), c.run),
         ("already holds a run (metrics.json, checkpoints, tb)", "resume=true",
          "overwrite=true")),
    Case("overwrite-replaces-the-run", "train", lambda c: (npz_run(
        c, "overwrite=true", "eval.after_train=false"), c.run),
         ("overwrite=true: deleted", "run_config.yaml", "metrics.json", "checkpoints", "tb"),
         raises=None, check=_overwritten),
    Case("resume-without-a-run", "train", lambda c: npz_run(c, "resume=true"),
         ("resume=true, but", "run_config.yaml does not exist: nothing to resume",)),
    Case("resume-without-a-checkpoint", "train", lambda c: (
        ["resume=true"], _without_ckpt(c)),
         ("resume=true, but", "last.ckpt does not exist: the run saved no checkpoint")),
    Case("cli-fresh-run-into-a-run-folder", "cli", lambda c: [
        "dataset=npz", f"dataset.path={npz(c)}", *TINY, f"hydra.run.dir={c.run}"],
         ("error: ", "already holds a run", "resume=true", "overwrite=true")),
    Case("cli-resume-with-changing-overrides", "cli", lambda c: [
        "resume=true", "dataset=npz", "model.optimizer.lr=0.1", f"hydra.run.dir={c.run}"],
         ("these overrides would change it and are refused: dataset, model.optimizer.lr "
          "(0.001 in the run, 0.1 given)", "Only trainer.max_steps, threads, eval.after_train")),
    Case("cli-resume-to-more-steps", "cli", lambda c: [
        "resume=true", "trainer.max_steps=8", "threads=1", f"hydra.run.dir={c.run}"],
         raises=None, check=_resumed_to_8),
    Case("cli-nan-labels", "cli", lambda c: npz_run(
        c, f"hydra.run.dir={c.run_dir}", labels=np.array([0.0, 1.0, np.nan] * 4)),
         ("error: ", "series d.npz[2] has no label (nan)")),
    # ------------------------------------------------ checkpoints
    Case("resume-truncated-checkpoint", "train", lambda c: (["resume=true"], _cut(c)),
         ("last.ckpt is truncated or corrupt, not a readable checkpoint",)),
    Case("resume-pickle-with-code", "train", lambda c: (["resume=true"], _bad(c)),
         ("last.ckpt is not a plain checkpoint and was refused by safe loading",), **NO_CODE),
    Case("evaluate-truncated-checkpoint", "evaluate",
         lambda c: [f"run_dir={truncated(c).parents[1]}"],
         ("last.ckpt is truncated or corrupt, not a readable checkpoint",)),
    Case("evaluate-pickle-with-code", "evaluate", lambda c: [f"run_dir={malicious(c).parents[1]}"],
         ("last.ckpt is not a plain checkpoint and was refused by safe loading",), **NO_CODE),
    Case("encode-truncated-checkpoint", "encode", lambda c: _enc(c, cut=True),
         ("last.ckpt is truncated or corrupt, not a readable checkpoint",)),
    Case("encode-pickle-with-code", "encode", lambda c: _enc(c, payload=True),
         ("last.ckpt is not a plain checkpoint and was refused by safe loading",), **NO_CODE),
    Case("export-truncated-checkpoint", "export",
         lambda c: [f"run_dir={truncated(c).parents[1]}", f"output={c.tmp / 'e.pt'}"],
         ("last.ckpt is truncated or corrupt, not a readable checkpoint",)),
    Case("export-pickle-with-code", "export",
         lambda c: [f"run_dir={malicious(c).parents[1]}", f"output={c.tmp / 'e.pt'}"],
         ("last.ckpt is not a plain checkpoint and was refused by safe loading",), **NO_CODE),
    Case("api-from-run-truncated-checkpoint", "api", api(lambda c: _from_run(truncated(c))),
         ("last.ckpt is truncated or corrupt, not a readable checkpoint",),
         raises=_checkpoint_error()),
    Case("api-load-truncated-file", "api", api(lambda c: _load(_cut_copy(c))),
         ("m.pt is truncated or corrupt, not a readable checkpoint",), raises=_checkpoint_error()),
    Case("api-load-pickle-with-code", "api", api(lambda c: _load(malicious(c, c.tmp / "m.pt"))),
         ("m.pt is not a plain checkpoint and was refused by safe loading",),
         **{**NO_CODE, "raises": _checkpoint_error()}),
    Case("api-load-save-file-naming-a-target", "api", api(lambda c: _load(_save_naming_a_target(c))),
         ("m.pt",), raises=_checkpoint_error(), check=_payload_did_not_run),
    Case("api-load-a-train-checkpoint", "api", api(lambda c: _load(c.ckpt)),
         ("last.ckpt is not a file written by TSRep.save",), raises=ValueError),
    Case("api-load-missing-file", "api", api(lambda c: _load(c.tmp / "none.pt")),
         ("none.pt not found: no such checkpoint",), raises=_run_error()),
    # ------------------------------------------------ src.evaluate
    Case("evaluate-no-run-dir", "evaluate", lambda c: [],
         ("usage: python -m src.evaluate run_dir=",)),
    Case("evaluate-not-a-run-folder", "evaluate", lambda c: [f"run_dir={c.tmp}"],
         ("config.yaml not found: is", "a run folder of src.train?")),
    Case("evaluate-corrupt-metrics-json", "evaluate", lambda c: [f"run_dir={_bad_metrics(c)}"],
         ("metrics.json",)),
    Case("evaluate-stray-argument", "evaluate", lambda c: [f"run_dir={c.run}", "dataset.eval.cv10"],
         ("dataset.eval.cv10",)),
    # ------------------------------------------------ src.encode
    Case("encode-missing-arguments", "encode", lambda c: [f"run_dir={c.tmp}"],
         ("missing input=..., output=...", "usage: python -m src.encode")),
    Case("encode-not-key-value", "encode", lambda c: ["run_dir"],
         ("arguments must be key=value; got ['run_dir']",)),
    Case("encode-unknown-key", "encode", lambda c: _enc(c, "batchsize=3"),
         ("unknown keys ['batchsize']",)),
    Case("encode-output-suffix", "encode", lambda c: _enc(c, output="z.csv"),
         ("z.csv: use a .npy or .parquet file",)),
    Case("encode-output-is-a-folder", "encode", lambda c: _enc(c, output=_mkdir(c, "out.npy")),
         ("out.npy is a folder",)),
    Case("encode-output-parent-is-a-file", "encode",
         lambda c: _enc(c, output=f"{_touch(c, 'plain')}/z.npy"),
         ("plain is a file, not a folder",)),
    Case("encode-input-missing", "encode", lambda c: _enc(c, input=c.tmp / "none.npz"),
         ("none.npz not found: input must be",)),
    Case("encode-input-unknown-type", "encode", lambda c: _enc(c, input=_touch(c, "x.txt")),
         ("x.txt: unknown input type '.txt'",)),
    Case("encode-input-empty-folder", "encode", lambda c: _enc(c, input=_mkdir(c, "empty")),
         ("empty: no .csv/.parquet/.pq files",)),
    Case("encode-input-channels", "encode",
         lambda c: _enc(c, input=npz(c, _x(3, 30, 3), labels=None)),
         ("d.npz: 'data' has 3 channels; the run's encoder was trained on 6",)),
    Case("encode-input-nan-inside", "encode", lambda c: _enc(c, input=write(
        c.tmp / "new" / "a.csv", pd.DataFrame(_with(_x(1, 10, 6)[0], (4, 2), np.nan))).parent),
         ("series a.csv holds a non-finite value nan at step 4, channel 2",)),
    Case("encode-checkpoint-missing", "encode", lambda c: _enc(c, "checkpoint=other.ckpt"),
         ("other.ckpt not found",)),
    Case("encode-not-a-run-folder", "encode",
         lambda c: [f"run_dir={c.tmp}", f"input={c.tmp}", f"output={c.tmp / 'z.npy'}"],
         ("config.yaml not found: is", "a run folder of src.train?")),
    Case("encode-batch-size-negative", "encode", lambda c: _enc(c, "batch_size=-1"),
         ("batch_size",)),
    Case("encode-batch-size-text", "encode", lambda c: _enc(c, "batch_size=x"),
         ("batch_size",)),
    Case("encode-device-cuda-without-gpu", "encode", lambda c: _enc(c, "device=cuda"),
         ("device=cuda: this machine has no CUDA device",),
         marks=(pytest.mark.skipif(torch.cuda.is_available(), reason="a machine with CUDA"),)),
    # ------------------------------------------------ src.export
    Case("export-missing-output", "export", lambda c: [f"run_dir={c.tmp}"],
         ("usage: python -m src.export run_dir=",)),
    Case("export-unknown-key", "export", lambda c: [f"run_dir={c.tmp}", "output=e.pt", "x=1"],
         ("usage: python -m src.export", "error: unknown keys ['x']")),
    Case("export-output-suffix", "export",
         lambda c: [f"run_dir={c.tmp}", f"output={c.tmp / 'e.zip'}"],
         ("e.zip: use .pt (TorchScript) or .onnx",)),
    Case("export-not-a-run-folder", "export",
         lambda c: [f"run_dir={c.tmp}", f"output={c.tmp / 'e.pt'}"],
         ("config.yaml not found: is", "a run folder of src.train?")),
    Case("export-output-parent-is-a-file", "export",
         lambda c: [f"run_dir={c.run}", f"output={_touch(c, 'plain')}/e.pt"],
         ("plain",)),
    # ------------------------------------------------ src.report
    Case("report-no-folder-argument", "report", lambda c: [],
         ("usage: python -m src.report", "the following arguments are required: folder"),
         code=2),
    Case("report-folder-missing", "report", lambda c: [str(c.tmp / "none")],
         ("none is not a folder",)),
    Case("report-no-runs", "report", lambda c: [str(_mkdir(c, "multirun"))],
         ("no run folders (metrics.json or .hydra/) under",)),
    # ------------------------------------------------ the API: TSRep arguments and arrays
    Case("api-depth-negative", "api", api(lambda c: _tsrep(depth=-1).fit(_x())),
         ("TSRep(depth=-1): must be at least 1 (an encoder size)",), raises=ValueError),
    Case("api-lr-text", "api", api(lambda c: _tsrep(lr="x").fit(_x())),
         ("TSRep(lr='x'): must be a number (the learning rate)",), raises=ValueError),
    Case("api-batch-size-one", "api", api(lambda c: _tsrep(batch_size=1).fit(_x())),
         ("TSRep(batch_size=1): must be at least 2 (the triplet",), raises=ValueError),
    Case("api-bank-mode", "api", api(lambda c: _tsrep(bank_mode="x").fit(_x())),
         ("TSRep(bank_mode='x'): choose one of ['epoch', 'online', 'previous_epoch']",), raises=ValueError),
    Case("api-min-frac-above-max-frac", "api",
         api(lambda c: _tsrep(min_frac=0.8, max_frac=0.5).fit(_x())),
         ("TSRep(min_frac=0.8, max_frac=0.5): min_frac must not exceed max_frac",),
         raises=ValueError),
    Case("api-nn-p-above-one", "api", api(lambda c: _tsrep(nn_p=2.0).fit(_x())),
         ("TSRep(nn_p=2.0): must lie in [0, 1] (the probability",), raises=ValueError),
    Case("api-max-steps-bool", "api", api(lambda c: _tsrep(max_steps=True).fit(_x())),
         ("TSRep(max_steps=True): must be an integer",), raises=ValueError),
    Case("api-bad-override", "api", api(lambda c: _tsrep(overrides=["nonsense=1"]).fit(_x())),
         ("cannot compose conf/ with overrides", "nonsense=1"), raises=ValueError),
    Case("api-x-wrong-rank", "api", api(lambda c: _tsrep().fit(_x()[0, :, 0])),
         ("X has shape (20,) (1-D); expected a 3-D array",), raises=ValueError),
    Case("api-x-nan-inside", "api", api(lambda c: _tsrep().fit(_with(_x(), (1, 3, 0), np.nan))),
         ("X[1] holds nan at step 3, channel 0",), raises=ValueError),
    Case("api-x-one-series", "api", api(lambda c: _tsrep().fit(_x(1))),
         ("TSRep.fit needs at least 2 series",), raises=ValueError),
    Case("api-x-channels-differ", "api",
         api(lambda c: _tsrep().fit([np.zeros((5, 2)), np.zeros((5, 3))])),
         ("X: series X[1] has 3 channels; the first series has 2",), raises=ValueError),
    Case("api-x-beyond-float32", "api",
         api(lambda c: _tsrep(standardise=False).fit(np.full((4, 5, 2), 1e39))),
         ("X[0] holds 1e+39 at step 0, channel 0, beyond float32's range",), raises=ValueError),
    Case("api-transform-before-fit", "api", api(lambda c: _tsrep().transform(_x())),
         ("This TSRep instance is not fitted yet",), raises=_not_fitted()),
    Case("api-transform-channels", "api", api(lambda c: _from_run(c.ckpt).transform(_x())),
         ("X has 2 channels; this TSRep was fitted on 6",), raises=ValueError),
    Case("api-from-run-not-a-run", "api", api(lambda c: _from_run(c.tmp / "x" / "y" / "z")),
         ("config.yaml not found: is",), raises=_run_error()),
    Case("api-float64-offset-keeps-variance", "api", api(
        lambda c: _tsrep(channels=8, depth=2, reduced_size=8, out_dim=4, batch_size=4).fit(
            _x(8, 40) + [OFFSET, 0.0])), raises=None, check=_offset_kept),
]


# ---------------------------------------------------------------- the test


def _call(case: Case, ctx: Ctx) -> Any:
    """Run the row's entry point and return its result."""
    built = case.build(ctx)
    if case.entry == "train":
        from src.train import run

        overrides, run_dir = built if isinstance(built, tuple) else (built, ctx.run_dir)
        return run(compose_cfg(["paths.output_dir=unused", *overrides]), run_dir)
    if case.entry in ("evaluate", "encode", "export", "report"):
        import importlib

        return importlib.import_module(f"src.{case.entry}").main(built)
    return built()


assert len({c.id for c in CASES}) == len(CASES), "duplicate case ids"


@pytest.mark.parametrize("case", [pytest.param(c, marks=c.marks) for c in CASES],
                         ids=[c.id for c in CASES])
def test_bad_input(case: Case, tmp_path: Path, request: pytest.FixtureRequest,
                   capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    for key, value in case.env.items():
        monkeypatch.setenv(key, value)
    ctx = Ctx(tmp_path, request)
    if case.entry == "cli":
        return _cli(case, ctx)
    raises = case.raises
    result, message = None, ""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if raises is None:
            result = _call(case, ctx)
        else:
            with pytest.raises(raises) as exc:
                _call(case, ctx)
            value = exc.value
            message = (value.code if isinstance(value, SystemExit) else str(value))
    out = capsys.readouterr()
    printed = out.out + out.err
    if raises is SystemExit:
        if case.code is not None:
            assert message == case.code
            message = out.err
        assert isinstance(message, str), f"SystemExit({message!r}) carries no message"
        assert message.startswith(("error: ", "usage: ")), message
    text = message if raises is not None else printed
    for fragment in case.expect:
        assert fragment in text, f"{fragment!r} not in:\n{text}"
    for fragment in case.forbid:
        assert fragment not in message
    assert "Traceback" not in printed + str(message)
    if case.warns is not None:
        messages = [str(w.message) for w in caught]
        assert any(case.warns in m for m in messages), messages
    if case.check is not None:
        case.check(ctx, result)


def _cli(case: Case, ctx: Ctx) -> None:
    res = train_cli(*case.build(ctx))  # Hydra's own command line, in this process
    output = res.stdout + res.stderr
    if case.raises is None:
        assert res.returncode == 0, res.stderr[-3000:]
    else:
        assert res.returncode != 0, output[-3000:]
    for fragment in case.expect:
        assert fragment in (res.stderr if case.raises else output), res.stderr[-3000:]
    assert "Traceback" not in output
    if case.check is not None:
        case.check(ctx, res)
