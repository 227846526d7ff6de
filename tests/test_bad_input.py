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

import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import torch

from tests.bad_input import (
    data_files,
    encode_export,
    memory,
    recordings,
    records_config,
    run_folders,
    stores,
    streaming,
)
from tests.bad_input.kit import (
    IMU,
    IMU_TIME_REPEATS,
    LP_14_ROWS,
    LP_ROW,
    NO_CODE,
    OFFSET,
    TINY,
    Case,
    Ctx,
    _archive,
    _archive_loaded,
    _bad,
    _bad_metrics,
    _boreal,
    _checkpoint_error,
    _corrupt_npz,
    _cut,
    _cut_copy,
    _data_error,
    _enc,
    _frame,
    _from_run,
    _load,
    _load_folder,
    _missing,
    _mkdir,
    _nan_inside,
    _not_fitted,
    _offset_dm,
    _offset_kept,
    _one_series_per_class,
    _overwritten,
    _payload_did_not_run,
    _published,
    _resumed_to_8,
    _run_error,
    _save_naming_a_target,
    _touch,
    _trained_with_test_only_class,
    _tsrep,
    _uci,
    _unit_std,
    _unlabelled_then_encoded,
    _with,
    _without_ckpt,
    _x,
    api,
    boreal,
    folder_run,
    malicious,
    npz,
    npz_run,
    published,
    truncated,
    uci,
    write,
)
from tests.conftest import compose_cfg, train_cli

pytestmark = pytest.mark.usefixtures("one_thread")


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
         ("missing input=..., output=...", "python -m src.encode")),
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
         ("python -m src.export run_dir=",)),
    Case("export-unknown-key", "export", lambda c: [f"run_dir={c.tmp}", "output=e.pt", "x=1"],
         ("python -m src.export", "error: unknown keys ['x']")),
    Case("export-output-suffix", "export",
         lambda c: [f"run_dir={c.tmp}", f"output={c.tmp / 'e.zip'}"],
         ("e.zip: use .pt (TorchScript) or .onnx",)),
    Case("export-not-a-run-folder", "export",
         lambda c: [f"run_dir={c.tmp}", f"output={c.tmp / 'e.pt'}"],
         ("config.yaml not found: is", "a run folder of src.train?")),
    Case("export-output-parent-is-a-file", "export",
         lambda c: [f"run_dir={c.run}", f"output={_touch(c, 'plain')}/e.pt"],
         ("plain",)),
    # ------------------------------------------------ src.experiments.report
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
# the rows of issue 31, one module per area (tests/bad_input/)
CASES += [*run_folders.CASES, *stores.CASES, *data_files.CASES, *encode_export.CASES,
          *memory.CASES, *records_config.CASES, *recordings.CASES, *streaming.CASES]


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
