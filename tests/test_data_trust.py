"""Data correctness (issue 14, "Trustworthy runs"): float64 channels with a large offset keep
their variance, missing labels are refused rather than made a class, and dataset=folder
reads a real public log archive (metadata beside the class folders, spaces, links)."""

from __future__ import annotations

import os
import warnings
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from src.data.datamodule import SeriesDataModule
from src.data.published import load_published, read_npz
from src.data.series import DataError, SeriesSet, Splits, encode_labels, label_strings
from src.data.series_files import load_folder, load_npz, read_table
from src.data.standardise import channel_stats, standardise
from tests.conftest import compose_cfg

OFFSET = 1e8  # absolute encoder counts, Unix times: float32 resolves steps of 8 there
TINY = dict(max_steps=2, channels=8, depth=2, reduced_size=8, out_dim=4, batch_size=4,
            eval_batch_size=16, threads=1, progress=False)

pytestmark = pytest.mark.usefixtures("one_thread")


def _offset_series(n: int = 8, t: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(N, T, 2) float64 noise, and the same with channel 0 moved to OFFSET + N(0, 1)."""
    x = np.random.default_rng(seed).normal(size=(n, t, 2))
    return x, x + [OFFSET, 0.0]


def _assert_unit_std(series: list[np.ndarray]) -> None:
    allsteps = np.concatenate(series)
    assert allsteps.dtype == np.float32
    np.testing.assert_allclose(allsteps.std(0), [1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(allsteps.mean(0), [0.0, 0.0], atol=1e-5)


# ---------------------------------------------------------------- 1. float64 precision


def test_offset_channel_keeps_its_variance_through_stats_and_standardise():
    x, shifted = _offset_series()
    s = SeriesSet(list(shifted), None, [], source="counts.npz")
    assert s.series[0].dtype == np.float64  # float64 is not cast down on construction
    assert SeriesSet(list(x.astype(np.float32)), None, [], "f").series[0].dtype == np.float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither "constant" nor "quantised"
        mean, std = channel_stats(s)
    assert mean.dtype == std.dtype == np.float64
    assert abs(std[0] - x[..., 0].std()) < 1e-6 and abs(mean[0] - OFFSET) < 1
    out = standardise(s, mean, std)
    _assert_unit_std(out.series)
    ref = standardise(SeriesSet(list(x), None, [], "x"), *channel_stats(SeriesSet(list(x), None, [], "x")))
    np.testing.assert_allclose(np.concatenate(out.series), np.concatenate(ref.series), atol=1e-5)


def test_float32_offset_channel_is_warned_as_quantised():
    _, shifted = _offset_series()
    s = SeriesSet(list(shifted.astype(np.float32)), None, [], source="f32.npz")
    with pytest.warns(UserWarning, match=r"f32.npz: channels \[0\] (are constant|vary by under 100 "
                                         r"float32 resolution steps)"):
        channel_stats(s)


def test_offset_channel_through_npz_datamodule_keeps_float64_stats(tmp_path):
    x, shifted = _offset_series()
    np.savez(tmp_path / "counts.npz", data=shifted)
    cfg = compose_cfg(["dataset=npz", f"dataset.path={tmp_path / 'counts.npz'}",
                       "dataset.labels=null"])
    from hydra.utils import instantiate

    dm = SeriesDataModule(instantiate(cfg.dataset.loader), batch_size=4, eval_batch_size=8, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dm.setup("fit")
    _assert_unit_std(dm.train_set.series)
    assert dm.test_set.series[0].dtype == np.float32
    state = dm.state_dict()
    assert state["mean"].dtype == state["std"].dtype == torch.float64
    train_idx = [int(n.split("[")[1][:-1]) for n in dm.train_set.names]
    assert abs(state["mean"][0].item() - shifted[train_idx, :, 0].mean()) < 1e-6


def _write_csvs(folder: Path, data: np.ndarray, header: str = "time,enc,v") -> list[Path]:
    """One CSV per series (time column first), full float64 precision."""
    paths = []
    for i, x in enumerate(data):
        path = folder / f"s{i:02d}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        table = pd.DataFrame(np.column_stack([np.arange(len(x)) * 0.01, x]),
                             columns=header.split(","))
        table.to_csv(path, index=False, float_format="%.17g")
        paths.append(path)
    return paths


def test_offset_channel_through_a_folder_of_csvs(tmp_path):
    _, shifted = _offset_series()
    _write_csvs(tmp_path / "logs" / "run", shifted)
    values, cols = read_table(tmp_path / "logs" / "run" / "s00.csv", "time", None)
    assert values.dtype == np.float64 and cols == ["enc", "v"]
    np.testing.assert_allclose(values, shifted[0], rtol=1e-15)  # pandas' parser: 1 ulp
    dm = SeriesDataModule(partial(load_folder, tmp_path / "logs", test_fraction=0.25),
                          batch_size=4, eval_batch_size=8, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dm.setup("fit")
    _assert_unit_std(dm.train_set.series)
    assert dm.state_dict()["mean"].dtype == torch.float64


def test_tsrep_fit_transform_ignores_the_offset_and_keeps_float64_stats(tmp_path):
    from src.api import TSRep
    from src.encode import read_input

    x, shifted = _offset_series()
    est = TSRep(**TINY).fit(shifted)
    z = est.transform(shifted)
    assert est.mean_.dtype == est.std_.dtype == np.float64 and abs(est.mean_[0] - OFFSET) < 1
    assert np.ptp(z, axis=0).max() > 1e-3  # different series, different representations
    np.testing.assert_allclose(z, TSRep(**TINY).fit(x).transform(x), atol=1e-4)
    back = TSRep.load(est.save(tmp_path / "est.pt"))
    assert back.mean_.dtype == np.float64 and np.array_equal(back.mean_, est.mean_)
    np.testing.assert_array_equal(back.transform(shifted), z)
    # src.encode: the files are read in float64 and standardised in float64 by TSRep.encode.
    _write_csvs(tmp_path / "new", shifted)
    s = read_input(tmp_path / "new", n_channels=2, time_column="time")
    assert s.series[0].dtype == np.float64
    _assert_unit_std(standardise(s, *channel_stats(s)).series)
    np.testing.assert_allclose(est.encode(s), z, atol=1e-6)


def test_run_checkpoint_keeps_float64_statistics(trained_run):
    from src.api import TSRep

    ckpt = torch.load(trained_run / "checkpoints" / "last.ckpt", map_location="cpu",
                      weights_only=True)
    assert ckpt["SeriesDataModule"]["mean"].dtype == torch.float64
    assert TSRep.from_run(trained_run).mean_.dtype == np.float64


def test_unstandardised_value_beyond_float32_range_is_refused():
    series = [np.zeros((5, 2)), np.zeros((6, 2))]
    series[1][3, 1] = 1e39
    s = SeriesSet(series, None, [], source="big.npz", names=["big.npz[0]", "big.npz[1]"])
    dm = SeriesDataModule(partial(Splits, s, s), batch_size=2, eval_batch_size=2, seed=0,
                          standardise=False)
    with pytest.raises(DataError, match=r"big.npz: series big.npz\[1\] holds 1e\+39 at step 3, "
                                        r"channel 1, beyond float32's range"):
        dm.setup("fit")
    ok = SeriesDataModule(partial(Splits, SeriesSet(series[:1], None, [], "ok"),
                                  SeriesSet(series[:1], None, [], "ok")),
                          batch_size=1, eval_batch_size=1, seed=0, standardise=False)
    ok.setup("fit")
    assert ok.train_set.series[0].dtype == np.float32 and ok.mean is None


# ---------------------------------------------------------------- 2. missing labels


@pytest.mark.parametrize("labels, shown", [
    (np.array([0.0, 1.0, np.nan, 0.0, np.nan, 1.0]), "nan"),
    (np.array(["walk", "run", "nan", "walk", "", "run"]), "'nan'"),
])
def test_npz_missing_labels_are_refused_not_a_class(tmp_path, labels, shown):
    data = np.random.default_rng(0).normal(size=(6, 5, 2))
    np.savez(tmp_path / "train.npz", data=data, labels=labels)
    with pytest.raises(DataError, match=rf"train.npz: series train.npz\[2\] has no label "
                                        rf"\({shown}\); 2 of 6 series lack a label: .*"
                                        r"dataset.labels=null for unlabelled data"):
        load_npz(tmp_path / "train.npz")
    assert load_npz(tmp_path / "train.npz", labels=None).train.labels is None


def test_integral_float_labels_still_become_integer_classes(tmp_path):
    data = np.random.default_rng(0).normal(size=(6, 5, 2))
    np.savez(tmp_path / "train.npz", data=data, labels=np.array([0.0, 1.0, 2.0] * 2))
    assert load_npz(tmp_path / "train.npz").train.class_names == ["0", "1", "2"]


@pytest.mark.parametrize("missing, shown", [(None, "None"), (np.nan, "nan"), (pd.NA, "<NA>"),
                                            (pd.NaT, "NaT")])
def test_object_labels_with_none_na_nat_are_refused(missing, shown):
    raw = np.array(["a", "b", missing, "a"], dtype=object)
    with pytest.raises(DataError, match=rf"src: series r2 has no label \({shown}\); 1 of 4 "):
        encode_labels(raw, "src", names=["r0", "r1", "r2", "r3"])


def test_masked_labels_are_refused():
    raw = np.ma.masked_array([1, 2, 1], mask=[False, False, True])
    with pytest.raises(DataError, match=r"x: series 2 has no label \(masked\); 1 of 3"):
        label_strings(raw, "x")
    assert label_strings(np.array([1.0, 2.0]), "x").tolist() == ["1", "2"]


def test_published_nan_label_names_file_and_series(tmp_path):
    rng = np.random.default_rng(0)
    stem = "manipulation_std_resampled"
    for part, n in (("training", 4), ("val", 3), ("test", 2)):
        labels = np.arange(n, dtype=np.float64) % 2
        if part == "val":
            labels[1] = np.nan
        np.savez(tmp_path / f"{stem}_{part}_set.npz", data=rng.normal(size=(n, 6, 3)),
                 labels=labels)
    pattern = rf"{stem}_val_set.npz: series {stem}_val_set.npz\[1\] has no label \(nan\); 1 of 3"
    with pytest.raises(DataError, match=pattern):
        read_npz(tmp_path / f"{stem}_val_set.npz", "")
    with pytest.raises(DataError, match=pattern):
        load_published("manipulation", "val_test", root=tmp_path)
    assert load_published("manipulation", "test", root=tmp_path).train.class_names == ["0", "1"]


@pytest.mark.parametrize("label, pattern", [
    ("", r"labels.csv: no label for \['b/y.csv'\]"),
    ("nan", r"series b/y.csv has no label \('nan'\); 1 of 3 series lack a label"),
])
def test_labels_csv_missing_label_is_refused(tmp_path, label, pattern):
    for f in ("a/x.csv", "b/y.csv", "b/z.csv"):
        (tmp_path / f).parent.mkdir(exist_ok=True)
        (tmp_path / f).write_text("time,fx\n0,1\n1,2\n")
    (tmp_path / "labels.csv").write_text(f"file,label\na/x.csv,ok\nb/y.csv,{label}\nb/z.csv,ok\n")
    with pytest.raises(DataError, match=pattern):
        load_folder(tmp_path, labels="labels.csv")


# ---------------------------------------------------------------- 3. a real log archive


HEADER = "time, Force Sensor 1, Force Sensor 2"  # leading spaces, as in the archive


def _archive(tmp_path: Path, n: int = 4) -> Path:
    """root/README.md, metadata.csv (header only), "Class A"/ (leading-space headers, one
    linked file, a link back to root: a cycle) and "Class B" -> a folder outside the root."""
    root, store = tmp_path / "archive", tmp_path / "store"
    data = np.random.default_rng(0).normal(size=(2 * n, 6, 2))
    _write_csvs(root / "Class A", data[:n - 1], HEADER)
    _write_csvs(store / "b", data[n:], HEADER)
    _write_csvs(store / "file", data[n - 1:n], HEADER)
    os.symlink(store / "file" / "s00.csv", root / "Class A" / "s99.csv")
    os.symlink(root, root / "Class A" / "loop")
    os.symlink(store / "b", root / "Class B")
    (root / "README.md").write_text("# A public archive\n")
    (root / "metadata.csv").write_text("file,class,operator\n")
    return root


def test_folder_archive_metadata_spaces_and_links(tmp_path):
    root = _archive(tmp_path)
    with pytest.warns(UserWarning) as record:
        s = load_folder(root, labels="folders", time_column="time", test_fraction=0.25)
    messages = [str(w.message) for w in record]
    assert [m for m in messages if "ignored" in m] == [
        f"{root}: ignored 1 file(s) outside the class sub-folders, first 'metadata.csv' "
        "(labels: folders reads only files in a class sub-folder)"]
    stripped = [m for m in messages if "stripped" in m]
    assert len(stripped) == 1 and stripped[0].endswith(
        "column names stripped of surrounding spaces: ' Force Sensor 1' -> 'Force Sensor 1', "
        "' Force Sensor 2' -> 'Force Sensor 2'")
    names = sorted([*s.train.names, *s.test.names])
    assert names == ["Class A/s00.csv", "Class A/s01.csv", "Class A/s02.csv", "Class A/s99.csv",
                     "Class B/s00.csv", "Class B/s01.csv", "Class B/s02.csv", "Class B/s03.csv"]
    assert s.train.class_names == ["Class A", "Class B"] and (len(s.train), len(s.test)) == (6, 2)
    for part in (s.train, s.test):
        assert all(part.class_names[c] == n.split("/")[0] for c, n in zip(part.labels, part.names,
                                                                           strict=True))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = load_folder(root, labels="folders", time_column="time", test_fraction=0.25)
        one = load_folder(root, time_column="time", columns=["Force Sensor 2"],
                          test_fraction=0.25)
    assert again.train.names == s.train.names  # sorted by path: reproducible
    assert one.train.n_channels == 1


def test_folder_archive_loads_through_the_config_and_datamodule(tmp_path):
    from hydra.utils import instantiate

    root = _archive(tmp_path)
    cfg = compose_cfg(["dataset=folder", f"dataset.root={root}"])
    dm = SeriesDataModule(instantiate(cfg.dataset.loader), batch_size=2, eval_batch_size=8,
                          seed=0)
    with pytest.warns(UserWarning) as record:
        dm.setup("fit")
    assert sorted(str(w.message).split(": ")[1][:12] for w in record) == [
        "column names", "ignored 1 fi"]
    assert dm.n_channels == 2 and len(dm.train_set) + len(dm.test_set) == 8
    assert dm.train_set.class_names == ["Class A", "Class B"]


def test_folder_given_split_ignores_files_beside_the_class_folders(tmp_path):
    data = np.random.default_rng(0).normal(size=(2, 5, 2))
    for split in ("train", "test"):
        for cls in ("Class A", "Class B"):
            _write_csvs(tmp_path / split / cls, data)
    _write_csvs(tmp_path / "train", data[:1])  # train/s00.csv: an index, not a series
    with pytest.warns(UserWarning, match=r"ignored 1 file\(s\) outside the class sub-folders, "
                                         r"first 'train/s00.csv'"):
        s = load_folder(tmp_path, time_column="time")
    assert (len(s.train), len(s.test)) == (4, 4)
    with pytest.raises(DataError, match=r"no .csv/.parquet/.pq files in class sub-folders"):
        for cls in ("Class A", "Class B"):
            for p in (tmp_path / "test" / cls).iterdir():
                p.unlink()
        load_folder(tmp_path, time_column="time")


def test_columns_equal_once_stripped_are_refused(tmp_path):
    path = tmp_path / "c" / "a.csv"
    path.parent.mkdir()
    path.write_text("time,fx, fx\n0,1,2\n1,2,3\n")
    with pytest.raises(DataError, match=r"a.csv: columns 'fx' and ' fx' are both 'fx' once "
                                        r"surrounding spaces are stripped"):
        read_table(path, "time", None)


def test_encode_read_input_follows_links(tmp_path):
    from src.encode import read_input

    root = _archive(tmp_path)
    (root / "metadata.csv").unlink()
    with pytest.warns(UserWarning, match="stripped of surrounding spaces") as record:
        s = read_input(root, n_channels=2, time_column="time", columns=["Force Sensor 1",
                                                                         "Force Sensor 2"])
    assert len([w for w in record if "stripped" in str(w.message)]) == 1
    assert s.names == ["Class A/s00.csv", "Class A/s01.csv", "Class A/s02.csv", "Class A/s99.csv",
                       "Class B/s00.csv", "Class B/s01.csv", "Class B/s02.csv", "Class B/s03.csv"]


# ------------------------------------------------ issue 31: headers, cells, labels, arrays


def test_clash_and_repeated_names_matter_only_among_the_columns_used(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text("time, Force Sensor 1,Force Sensor 1,a,a,b\n0,1,2,3,4,5\n1,6,7,8,9,10\n")
    x, cols = read_table(f, "time", ["b"])
    assert cols == ["b"] and x.tolist() == [[5.0], [10.0]]
    with pytest.raises(DataError, match="columns ' Force Sensor 1' and 'Force Sensor 1' are "
                                        "both 'Force Sensor 1'"):
        read_table(f, "time", None)
    with pytest.raises(DataError, match="s.csv: column 'a' appears 2 times in the header"):
        read_table(f, "time", ["b", "a"])
    with pytest.raises(DataError, match=r"name \['b'\] more than once"):
        read_table(f, "time", ["b", " b"])


def test_header_cells_are_read_as_written(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text('"t,x",,b\n0,1,2\n')  # quoted comma, an empty cell (pandas' Unnamed: 1)
    x, cols = read_table(f, None, None)
    assert cols == ["t,x", "Unnamed: 1", "b"] and x.tolist() == [[0.0, 1.0, 2.0]]


@pytest.mark.parametrize("cells, row", [("True\nFalse", 0), ("1\nTrue", 1), ("True\n", 0)])
def test_true_false_cells_are_refused_not_read_as_one(tmp_path, cells, row):
    f = tmp_path / "s.csv"
    f.write_text("a,flag\n" + "\n".join(f"{i},{v}" for i, v in enumerate(cells.split("\n"))))
    with pytest.raises(DataError, match=f"non-numeric value 'True' in column 'flag', data "
                                        f"row {row}; True/False values are not read as 1/0"):
        read_table(f, None, None)


def test_parquet_bool_and_text_columns_are_refused_nullable_numbers_kept(tmp_path):
    f = tmp_path / "s.parquet"
    pd.DataFrame({"a": [1.0, 2.0], "flag": [False, True]}).to_parquet(f)
    with pytest.raises(DataError, match="non-numeric value 'False' in column 'flag', data row 0"):
        read_table(f, None, None)
    pd.DataFrame({"a": [1.0, 2.0], "s": ["3", "4"]}).to_parquet(f)
    with pytest.raises(DataError, match="value '3' in column 's', data row 0; a text column"):
        read_table(f, None, None)
    pd.DataFrame({"a": pd.array([1, None, 3], dtype="Int64"), "b": [1.0, 2.0, 3.0]}).to_parquet(f)
    with pytest.raises(DataError, match="non-finite value nan at step 1, channel 0"):
        SeriesSet([read_table(f, None, None)[0]], None, [], "s")  # NA is NaN, refused inside


def test_labels_are_stripped_and_equal_spellings_are_one_class():
    with pytest.warns(UserWarning, match=r"' a' -> 'a', 'a ' -> 'a'; now one class each: 'a' "
                                         r"\(' a' and 'a' and 'a '\)"):
        codes, classes = encode_labels(np.array([" a", "a", "a ", "b"]), "src")
    assert classes == ["a", "b"] and codes.tolist() == [0, 0, 0, 1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no spaces, no warning
        assert encode_labels(np.array(["a", "b b"]), "src")[1] == ["a", "b b"]
    from src.data.series import class_index

    assert class_index(["a", "b"], " b", "src") == 1


def test_complex_and_zero_channel_arrays_are_refused(tmp_path):
    np.savez(tmp_path / "c.npz", data=np.ones((3, 4, 2)) * (1 + 1j), labels=np.arange(3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # never numpy's ComplexWarning: refused before any cast
        with pytest.raises(DataError, match=r"c.npz: 'data' is complex \(dtype complex128\)"):
            load_npz(tmp_path / "c.npz")
    np.savez(tmp_path / "z.npz", data=np.zeros((3, 4, 0)), labels=np.arange(3))
    with pytest.raises(DataError, match=r"series z.npz\[0\] has 0 channels \(shape \(4, 0\)\)"):
        load_npz(tmp_path / "z.npz")


def test_channel_names_follow_the_series_through_split_and_standardise(tmp_path):
    for c in ("x", "y"):
        for i in range(3):
            (tmp_path / c).mkdir(exist_ok=True)
            pd.DataFrame({"time": [0, 1, 2], " b": [1.0, 2, i], "a": [3.0, i, 4]}).to_csv(
                tmp_path / c / f"s{i}.csv", index=False)
    s = load_folder(tmp_path, test_fraction=0.34)
    assert s.train.channels == s.test.channels == ["b", "a"]
    mean, std = channel_stats(s.train)
    assert standardise(s.test, mean, std).channels == ["b", "a"]
    with pytest.raises(DataError, match=r"1 channel names \['a'\] for 2 channels"):
        SeriesSet([np.zeros((3, 2))], None, [], "s", channels=["a"])
