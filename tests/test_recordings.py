"""dataset=recordings (src.data.recordings): a synthetic 3-sensor archive with segment labels
(tests/bad_input/recordings.py), with hand-computed windows, labels, grid values and splits,
its packed streaming, and a run trained and scored through `python -m src.train`.

The archive at 10 Hz: each recording's common span [0, 20] s is 201 grid steps; 2 s windows
(20 steps) every 1 s start at steps 0, 10, ..., 180: 19 windows. A window starting at step k
covers k/10 .. k/10 + 1.9 s; the labels change at 8.25 s, so windows at k <= 60 are normal
(7), windows at k >= 90 are fault (10), and those at k = 70 (13 normal steps, 7 fault) and
k = 80 (3 normal, 17 fault) straddle.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from src.data.packed import PackedSeries
from src.data.recordings import load_recordings
from src.data.series import DataError
from src.data.val_split import validation_split
from src.io.commands import python
from tests.bad_input.recordings import SENSORS, archive, load, sensor_csv
from tests.conftest import train_cli

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = ["trainer.max_steps=4", "model.encoder.channels=8", "model.encoder.depth=2",
        "model.encoder.reduced_size=8", "model.encoder.out_dim=8", "dataset.batch_size=8",
        "threads=1", "callbacks.clusterability=null", "eval.plots=false"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    return archive(tmp_path_factory.mktemp("recordings") / "logs")


def _all(s):
    return ([*s.train.series, *s.test.series], [*s.train.names, *s.test.names],
            [s.train.class_names[y] for y in [*s.train.labels, *s.test.labels]])


def test_windows_take_their_segments_label_and_straddlers_are_counted(logs, capsys):
    s = load(logs)
    assert "dropped windows: 12 straddling two labels" in capsys.readouterr().out
    series, names, labels = _all(s)
    assert len(series) == 6 * 17 and labels.count("normal") == 6 * 7
    by_name = dict(zip(names, zip(series, labels, strict=True), strict=True))
    assert "rec0@7.00s" not in by_name and "rec0@8.00s" not in by_name
    x, label = by_name["rec0@9.00s"]
    assert label == "fault" and x.shape == (20, 4)
    t = 9.0 + np.arange(20) / 10  # imu.a = t, imu.b = -t, motor.x = 2 t, force.x = 3 t
    np.testing.assert_allclose(x, np.stack([t, -t, 2 * t, 3 * t], 1), atol=1e-9)
    assert s.train.channels == ["imu.a", "imu.b", "motor.x", "force.x"]
    assert by_name["rec3@6.00s"][1] == "normal"
    m = load(logs, straddle="majority")
    _, names, labels = _all(m)
    got = dict(zip(names, labels, strict=True))
    assert len(names) == 6 * 19 and got["rec0@7.00s"] == "normal" and got["rec0@8.00s"] == "fault"
    assert "dropped windows" not in capsys.readouterr().out


def test_split_by_recording_keeps_each_recording_on_one_side(logs):
    s = load(logs)
    rec = lambda st: {n.split("@")[0] for n in st.names}  # noqa: E731
    assert not rec(s.train) & rec(s.test) and len(rec(s.test)) == 2  # round(0.3 * 6)
    assert len(s.test) == 2 * 17 and set(s.test.labels) == {0, 1}
    # the groups follow the windows into train, and the validation split is by recording
    assert s.train.groups is not None and len(set(s.train.groups.tolist())) == 4
    v = validation_split(s, 0.5, 0)
    assert not rec(v.train) & rec(v.test) and len(rec(v.test)) == 2


def test_kfold_over_recordings_puts_each_recording_in_one_test_fold(logs):
    seen: list[str] = []
    for fold in range(3):
        s = load(logs, split="kfold", n_folds=3, fold=fold)
        test = {n.split("@")[0] for n in s.test.names}
        assert len(test) == 2 and not test & {n.split("@")[0] for n in s.train.names}
        seen += sorted(test)
    assert sorted(seen) == [f"rec{r}" for r in range(6)]
    with pytest.raises(DataError, match=r"class 'fault' has 6 recording\(s\) .*7-fold over "
                                        "recordings needs at least 7 per class"):
        load(logs, split="kfold", n_folds=7)
    s = load(logs, split="window_kfold", n_folds=3)  # leaks: a recording on both sides
    assert {n.split("@")[0] for n in s.test.names} & {n.split("@")[0] for n in s.train.names}


def test_window_in_steps_null_and_the_time_unit(logs, tmp_path):
    a, b = load(logs), load(logs, window="20steps", stride="10steps")
    np.testing.assert_array_equal(np.concatenate(a.train.series), np.concatenate(b.train.series))
    whole = load(logs, window=None)  # with segments: each segment is one series
    series, names, labels = _all(whole)
    # [start, end) half-open: 0 .. 8.2 s and 8.3 .. 19.9 s
    assert len(series) == 12 and sorted({len(x) for x in series}) == [83, 117]
    ms = load(archive(tmp_path / "ms", unit=1000.0), time_unit="ms")
    np.testing.assert_allclose(np.concatenate(ms.train.series), np.concatenate(a.train.series),
                               atol=1e-9)


def test_one_file_per_recording_with_folder_labels(tmp_path):
    for c, slope in (("idle", 0.0), ("moving", 1.0)):
        for r in range(3):
            sensor_csv(tmp_path / c / f"run{r}.csv", np.arange(0, 4.01, 0.05), ["v"], (slope,))
    s = load_recordings(tmp_path, rate=10.0, window=1.0, progress=False)
    assert s.train.class_names == ["idle", "moving"] and s.train.channels == ["v"]
    assert len(s.train) + len(s.test) == 6 * 4  # 41 steps: 4 windows of 10
    # round(0.3 * 3) = 1 recording of each class in test (stratified_split, seed 0)
    assert sorted({n.split("@")[0] for n in s.test.names}) == ["idle/run2", "moving/run2"]


def test_pack_streams_the_windows_into_a_store_equal_to_memory(logs, tmp_path, capsys):
    mem = load(logs)
    store = tmp_path / "store"
    packed = load(logs, pack=str(store))
    assert isinstance(packed.train, PackedSeries) and packed.train.names[0] == mem.train.names[0]
    for split in ("train", "test"):
        a, b = getattr(mem, split), getattr(packed, split)
        assert list(b.names) == a.names and (b.labels == a.labels).all()
        assert b.groups is not None and (b.groups == a.groups).all()  # the recordings
        np.testing.assert_array_equal(np.concatenate([b.read(i) for i in range(len(b))]),
                                      np.concatenate(a.series).astype(np.float32))
    manifest = json.loads((store / "manifest.json").read_text())
    assert manifest["dataset"]["recordings"]["window"] == 2.0
    assert not list(tmp_path.glob(".store.spill-*"))  # the spilled grids are removed
    capsys.readouterr()
    again = load(logs, pack=str(store))
    assert "reusing the packed windows" in capsys.readouterr().out and len(again.train) == len(mem.train)


def test_a_validation_split_of_packed_windows_keeps_each_recording_on_one_side(logs, tmp_path):
    """The store keeps each window's recording (groups.npy), so dataset.val_fraction on
    packed windows splits by recording, as it does in memory: no leak."""
    from src.data.val_split import validation_split

    mem = load(logs)
    packed = load(logs, pack=str(tmp_path / "store"))
    for splits in (mem, packed):
        out = validation_split(splits, 0.3, seed=0)
        train_groups = set(np.asarray(out.train.groups).tolist())
        val_groups = set(np.asarray(out.test.groups).tolist())
        assert train_groups and val_groups and not train_groups & val_groups
    a = validation_split(mem, 0.3, seed=0)
    b = validation_split(packed, 0.3, seed=0)
    assert list(a.test.names) == list(b.test.names)  # the same windows held out


def test_trains_and_scores_from_the_command_line(logs, tmp_path):
    run = tmp_path / "run"
    res = train_cli("dataset=recordings", f"dataset.root={logs}",
                    f"dataset.sensors=[{','.join(SENSORS)}]", "dataset.labels=segments.csv",
                    "dataset.window=2.0", "dataset.stride=1.0", "dataset.rate=10",
                    "dataset.eval.nominal_class=normal", "dataset.loader.progress=false",
                    *TINY, f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["n_train"] == 4 * 17 and m["n_test"] == 2 * 17 and m["steps"] == 4
    assert 0 <= m["classify/acc"] <= 1 and 0 <= m["anomaly/auroc"] <= 1
    assert "dropped windows: 12 straddling two labels" in res.stdout + res.stderr


def test_recording_labels_csv_and_unlabelled(logs, tmp_path):
    table = tmp_path / "labels.csv"
    table.write_text("recording,label\n" + "".join(f"rec{r},{'ab'[r % 2]}\n" for r in range(6)))
    s = load(logs, labels=str(table))
    series, names, labels = _all(s)
    assert len(series) == 6 * 19 and s.train.class_names == ["a", "b"]
    assert all(lab == "ab"[int(n[3]) % 2] for n, lab in zip(names, labels, strict=True))
    assert len({n.split("@")[0] for n in s.test.names}) == 2  # round(0.3 * 3) of each class
    table.write_text("recording,label\nrec0,a\n")
    with pytest.raises(DataError, match=r"labels.csv: no label for recording 'rec1'"):
        load(logs, labels=str(table))
    u = load(logs, labels=None)
    assert u.train.labels is None and len(u.train) + len(u.test) == 6 * 19


def test_the_pack_command_on_this_dataset(logs, tmp_path):
    from src.data.pack import pack

    out, command = pack(["dataset=recordings", f"dataset.root={logs}",
                         f"dataset.sensors=[{','.join(SENSORS)}]", "dataset.labels=segments.csv",
                         "dataset.rate=10", "dataset.stride=1.0", "dataset.loader.progress=false",
                         f"output={tmp_path / 'store'}", "progress=false"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["splits"]["train"]["n_series"] == 4 * 17 and manifest["channels"] == 4
    assert command.startswith(f"{python()} -m src.train dataset=packed")


def test_trains_on_the_packed_windows(logs, tmp_path):
    run, store = tmp_path / "run", tmp_path / "store"
    res = train_cli("dataset=recordings", f"dataset.root={logs}",
                    f"dataset.sensors=[{','.join(SENSORS)}]", "dataset.labels=segments.csv",
                    "dataset.stride=1.0", "dataset.rate=10", f"dataset.pack={store}",
                    "dataset.loader.progress=false", "eval.after_train=false", *TINY,
                    f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["n_train"] == 4 * 17 and m["steps"] == 4
    assert json.loads((store / "manifest.json").read_text())["splits"]["test"]["n_series"] == 34
