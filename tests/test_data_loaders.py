"""Loaders of the paper's .npz datasets, UCI robot failures, BorealTC, custom data; bad input."""

from __future__ import annotations

import io
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from src.data.borealtc import fuse, load_borealtc
from src.data.published import load_published
from src.data.series import (
    DataError,
    MissingDataError,
    SeriesSet,
    check_min_length,
    resolve_class,
    stratified_split,
)
from src.data.series_files import load_folder, load_npz
from src.data.uci_robot import load_uci_robot
from tests.conftest import SHARED_DATA

REPO = Path(__file__).resolve().parents[1]
SHARED = SHARED_DATA  # $TSREP_SHARED_DATA, else <repo>/../shared/data
UCI = SHARED / "uci_robot_failures"
BOREAL = SHARED / "borealtc"
needs_uci = pytest.mark.skipif(not UCI.is_dir(), reason=f"shared UCI robot data absent ({UCI})")
needs_boreal = pytest.mark.skipif(not BOREAL.is_dir(), reason=f"shared BorealTC data absent ({BOREAL})")


def write_npz(path: Path, data: np.ndarray, labels: np.ndarray | None = None, **extra) -> Path:
    """One file in the published format: data (N, T, C), labels (N,)."""
    arrays = {"data": data, **extra}
    if labels is not None:
        arrays["labels"] = labels
    np.savez(path, **arrays)
    return path


def write_published(root: Path, stem: str, sizes: dict[str, int], t: int = 12, c: int = 3,
                    n_classes: int = 3, seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Published files {stem}_{part}_set.npz with float labels as published (0.0, 1.0, ...)."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    out = {}
    for part, n in sizes.items():
        data = rng.normal(size=(n, t, c))
        labels = (np.arange(n) % n_classes).astype(np.float64)
        write_npz(root / f"{stem}_{part}_set.npz", data, labels)
        out[part] = (data, labels)
    return out


# ---------------------------------------------------------------- series helpers


def test_resolve_class_and_unknown_class():
    s = SeriesSet([np.zeros((3, 2))] * 3, np.array([0, 1, 2]), ["0", "1", "2"], source="x")
    assert resolve_class(s, "2") == 2
    assert resolve_class(s, 1) == 1  # YAML may give an int
    with pytest.raises(DataError, match=r"no class named 'standing'.*\['0', '1', '2'\]"):
        resolve_class(s, "standing")


def test_check_min_length_names_series_and_length():
    s = SeriesSet([np.zeros((9, 2)), np.zeros((3, 2))], None, [], source="f.npz", names=["a", "b"])
    check_min_length(s, 3)
    with pytest.raises(DataError, match=r"f.npz: series b has length 3, shorter than the minimum 4"):
        check_min_length(s, 4)


def test_stratified_split_is_seeded_and_stratified():
    labels = np.repeat([0, 1, 2], [10, 20, 3])
    tr, te = stratified_split(labels, 0.3, seed=0)
    tr2, te2 = stratified_split(labels, 0.3, seed=0)
    assert np.array_equal(te, te2) and np.array_equal(tr, tr2)
    assert not np.array_equal(te, stratified_split(labels, 0.3, seed=1)[1])
    assert sorted([*tr, *te]) == list(range(labels.size))
    assert np.bincount(labels[te]).tolist() == [3, 6, 1]
    one = stratified_split(np.array([0, 0, 1]), 0.5, 0)  # a singleton class stays in train
    assert 2 in one[0]


# ---------------------------------------------------------------- the paper's .npz files


def test_published_fixed_val_plus_test_as_evaluation(tmp_path):
    parts = write_published(tmp_path, "manipulation_std_resampled",
                            {"training": 6, "val": 2, "test": 3}, c=4)
    s = load_published("manipulation", "val_test", root=tmp_path)
    assert (len(s.train), len(s.test), s.train.n_channels) == (6, 5, 4)
    assert s.train.class_names == ["0", "1", "2"]
    np.testing.assert_allclose(s.train.series[1], parts["training"][0][1], rtol=1e-6)
    np.testing.assert_allclose(s.test.series[2], parts["test"][0][0], rtol=1e-6)
    assert s.test.labels.tolist() == [0, 1, 0, 1, 2]
    assert "val_set.npz[1]" in s.test.name(1)
    only_test = load_published("manipulation", "test", root=tmp_path)
    assert len(only_test.test) == 3


def test_published_varying_strips_nan_end_padding_and_keeps_zero_padding(tmp_path):
    data = np.random.default_rng(0).normal(size=(3, 10, 2))
    data[0, 6:] = np.nan
    data[2, 9:] = np.nan
    for part in ("training", "val", "test"):
        write_npz(tmp_path / f"boat_std_nan_padded_{part}_set.npz", data, np.array([0, 1, 0]))
        zero = data.copy()
        zero[np.isnan(zero)] = 0.0
        write_npz(tmp_path / f"boat_std_zero_padded_{part}_set.npz", zero, np.array([0, 1, 0]))
    varying = load_published("wmr", "val_test", root=tmp_path, variant="varying")
    assert varying.train.lengths.tolist() == [6, 10, 9]
    fixed = load_published("wmr", "val_test", root=tmp_path, variant="fixed")
    assert fixed.train.lengths.tolist() == [10, 10, 10]
    assert (fixed.train.series[0][6:] == 0).all()


def test_qcat_val_test_file_and_modalities(tmp_path):
    parts = write_published(tmp_path, "qcat_std_zero_padded",
                            {"training": 6, "val": 2, "test": 2, "val_test": 5}, c=22)
    full = load_published("qcat", "val_test", root=tmp_path)
    assert len(full.test) == 5  # the published val_test file, not val + test
    np.testing.assert_allclose(full.test.series[4], parts["val_test"][0][4], rtol=1e-6)
    force = load_published("qcat", "val_test", root=tmp_path, modality="force")
    imu = load_published("qcat", "val_test", root=tmp_path, modality="imu")
    assert (force.train.n_channels, imu.train.n_channels) == (12, 10)
    np.testing.assert_allclose(imu.train.series[0], parts["training"][0][0][:, 12:], rtol=1e-6)
    with pytest.raises(DataError, match="modality 'imu' applies to qcat and qcat6 only"):
        load_published("putany", "val_test", root=tmp_path, modality="imu")
    write_published(tmp_path / "few", "qcat_std_zero_padded_speed_66",
                    {"training": 3, "val": 1, "test": 1}, c=6)
    with pytest.raises(DataError, match=r"6 channels; modality 'force' needs the 22"):
        load_published("qcat6", "val_test", root=tmp_path / "few", modality="force")


def test_missing_published_file_names_file_and_download_command(tmp_path):
    with pytest.raises(MissingDataError) as e:
        load_published("qcat", "val_test", root=tmp_path)
    msg = str(e.value)
    assert "\n" not in msg
    assert str(tmp_path / "qcat_std_zero_padded_training_set.npz") in msg
    assert "python -m src.data.download qcat" in msg


def test_default_root_is_data_slash_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_published(tmp_path / "data" / "putany", "putany_std",
                    {"training": 4, "val": 2, "test": 2, "val_test": 4})
    assert len(load_published("putany", "test").test) == 2
    assert len(load_published("putany", "val_test").test) == 4


@pytest.mark.parametrize("case, pattern", [
    ("nan_inside", r"series .*training_set.npz\[1\] holds a non-finite value nan at step 2, channel 0"),
    ("inf", r"series .*training_set.npz\[0\] holds a non-finite value inf"),
    ("rank", r"'data' has shape \(4, 5\); expected \(N, T, C\)"),
    ("no_labels", r"no array 'labels' \(the file holds \['data'\]\)"),
    ("label_count", r"'labels' has shape \(3,\) for 4 series"),
    ("empty_file", r"not a readable .npz file"),
    ("text_file", r"not a readable .npz file"),
    ("strings", r"'data' is not numeric"),
    ("all_nan", r"series .*\[3\] is empty \(length 0\)"),
])
def test_bad_published_input_is_refused_naming_file_series_value(tmp_path, case, pattern):
    write_published(tmp_path, "putany_std", {"training": 4, "val": 2, "test": 2, "val_test": 4})
    path = tmp_path / "putany_std_training_set.npz"
    data = np.random.default_rng(0).normal(size=(4, 5, 2))
    labels = np.zeros(4)
    if case == "nan_inside":
        data[1, 2, 0] = np.nan
    elif case == "inf":
        data[0, 0, 1] = np.inf
    elif case == "rank":
        data = data[:, :, 0]
    elif case == "label_count":
        labels = labels[:3]
    elif case == "all_nan":
        data[3] = np.nan
    if case == "empty_file":
        path.write_bytes(b"")
    elif case == "text_file":
        path.write_text("1,2,3\n")
    elif case == "strings":
        write_npz(path, np.full((4, 5, 2), "x"), labels)
    else:
        write_npz(path, data, None if case == "no_labels" else labels)
    with pytest.raises(DataError, match=pattern) as e:
        load_published("putany", "val_test", root=tmp_path)
    assert "putany_std_training_set.npz" in str(e.value)


# ---------------------------------------------------------------- dataset configs


def _compose(dataset: str, *overrides: str):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=[f"dataset={dataset}", *overrides])


PUBLISHED = {  # config -> (stem, parts, channels, batch size, nominal class, cv10)
    "manipulation": ("manipulation_std_resampled", ["training", "val", "test"], 84, 8, "2", False),
    "wmr": ("boat_std_zero_padded", ["training", "val", "test"], 6, 64, "0", False),
    "qcat6": ("qcat_std_zero_padded_speed_66", ["training", "val", "test"], 22, 64, "0", False),
    "qcat": ("qcat_std_zero_padded", ["training", "val", "test", "val_test"], 22, 256, "0", True),
    "putany": ("putany_std", ["training", "val", "test", "val_test"], 6, 256, "0", True),
}


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_published_config_composes_and_loads(tmp_path, name):
    from hydra.utils import instantiate

    stem, parts, c, batch, nominal, cv10 = PUBLISHED[name]
    write_published(tmp_path, stem, dict.fromkeys(parts, 3), t=7, c=c)
    cfg = _compose(name, f"dataset.root={tmp_path}")
    assert (cfg.dataset.batch_size, cfg.dataset.eval.cv10) == (batch, cv10)
    splits = instantiate(cfg.dataset.loader)()
    assert splits.train.n_channels == c and len(splits.train) == 3
    assert resolve_class(splits.train, cfg.dataset.eval.nominal_class) == int(nominal)
    assert cfg.dataset.name.startswith(name)


def test_config_variant_and_modality_overrides(tmp_path):
    from hydra.utils import instantiate

    write_published(tmp_path, "qcat_std_zero_padded_speed_66", dict.fromkeys(["training", "val", "test"], 2), c=22)
    cfg = _compose("qcat6", f"dataset.root={tmp_path}", "dataset.modality=force")
    assert cfg.dataset.name == "qcat6_force"
    assert instantiate(cfg.dataset.loader)().train.n_channels == 12
    write_published(tmp_path, "manipulation_std_nan_padded", dict.fromkeys(["training", "val", "test"], 2), c=84)
    cfg = _compose("manipulation", f"dataset.root={tmp_path}", "dataset.variant=varying")
    assert cfg.dataset.name == "manipulation_varying"
    assert instantiate(cfg.dataset.loader)().train.n_channels == 84


# ---------------------------------------------------------------- UCI robot execution failures


@needs_uci
def test_uci_robot_lp1_and_all_problems():
    lp1 = load_uci_robot(UCI, ["lp1"])
    assert len(lp1.train) + len(lp1.test) == 88
    assert lp1.train.class_names == ["collision", "fr_collision", "normal", "obstruction"]
    assert lp1.train.n_channels == 6 and set(lp1.train.lengths) == {15}
    everything = load_uci_robot(UCI)
    assert len(everything.train) + len(everything.test) == 463
    names = everything.train.class_names
    assert "normal" in names and "ok" not in names and "lp3/ok" not in names
    assert "lp1/collision" in names and "lp4/collision" in names
    n_normal = sum(int(np.sum(s.labels == names.index("normal")))
                   for s in (everything.train, everything.test))
    assert n_normal == 21 + 20 + 20 + 24 + 44
    lp3 = load_uci_robot(UCI, ["lp3"])
    assert resolve_class(lp3.train, "normal") == lp3.train.class_names.index("normal")


@needs_uci
def test_uci_robot_split_is_stratified_and_seeded():
    a, b = load_uci_robot(UCI, test_fraction=0.3, split_seed=0), load_uci_robot(UCI, split_seed=0)
    assert [x.tobytes() for x in a.test.series] == [x.tobytes() for x in b.test.series]
    assert len(a.test) == 140
    counts = np.bincount(a.test.labels, minlength=a.test.n_classes)
    totals = counts + np.bincount(a.train.labels, minlength=a.train.n_classes)
    assert np.all(np.abs(counts - 0.3 * totals) <= 0.5 + 1e-9)
    c = load_uci_robot(UCI, split_seed=1)
    assert [x.tobytes() for x in a.test.series] != [x.tobytes() for x in c.test.series]


@needs_uci
def test_uci_robot_config():
    from hydra.utils import instantiate

    cfg = _compose("uci_robot", f"dataset.root={UCI}", "dataset.problems=[lp1]")
    s = instantiate(cfg.dataset.loader)()
    assert len(s.train) == 62 and resolve_class(s.train, cfg.dataset.eval.nominal_class) == 2


def _lp(tmp_path: Path, text: str) -> Path:
    for p in ("lp1", "lp2", "lp3", "lp4", "lp5"):
        (tmp_path / f"{p}.data").write_text(text)
    return tmp_path


ROW = "\t1\t2\t3\t4\t5\t6\n"


@pytest.mark.parametrize("text, pattern", [
    ("normal\n" + ROW * 14 + "\n", r"lp1.data: sample 0 \('normal', line 1\) has 14 rows; expected 15"),
    ("normal\n" + ROW * 3 + "\t1\t2\n" + ROW * 11, r"lp1.data: sample 0 \('normal'\), line 5 has 2 values; expected 6"),
    ("", r"lp1.data: no samples"),
    (ROW, r"lp1.data: line 1 holds numbers before any class name"),
    ("normal\n" + ROW * 3 + "\t1\tx\t3\t4\t5\t6\n", r"lp1.data: line 5 .* is neither a class name nor 6 numbers"),
])
def test_uci_robot_bad_files(tmp_path, text, pattern):
    with pytest.raises(DataError, match=pattern):
        load_uci_robot(_lp(tmp_path, text), ["lp1"])


def test_uci_robot_missing_file(tmp_path):
    with pytest.raises(MissingDataError, match=r"lp2.data not found: .*python -m src.data.download uci_robot"):
        load_uci_robot(_lp(tmp_path, "normal\n" + ROW * 15).parent / "nowhere", ["lp2"])


# ---------------------------------------------------------------- BorealTC


def test_fuse_interpolates_linearly_over_the_common_span():
    t_fast = np.arange(0, 10.001, 0.01)
    t_slow = np.arange(0.5, 9.0, 1 / 6.5)
    fast = (t_fast, np.stack([2 * t_fast, -t_fast], 1))
    slow = (t_slow, (3 * t_slow + 1)[:, None])
    out = fuse([fast, slow], rate=50)
    grid = t_slow[0] + np.arange(out.shape[0]) / 50
    assert grid[-1] <= t_slow[-1] + 1e-9 and grid[-1] > t_slow[-1] - 1 / 50
    np.testing.assert_allclose(out, np.stack([2 * grid, -grid, 3 * grid + 1], 1), rtol=1e-5, atol=1e-5)


def _run(folder: Path, run: str, seconds: float, imu: bool = True, pro: bool = True, value=None):
    folder.mkdir(parents=True, exist_ok=True)
    if imu:
        t = np.arange(0, seconds, 0.01)
        rows = "\n".join(f"{x:.2f},{x},1,2,3,4,{value if value is not None else 5}" for x in t)
        (folder / f"imu_{run}.csv").write_text("time,wx,wy,wz,ax,ay,az\n" + rows + "\n")
    if pro:
        t = np.arange(0, seconds, 1 / 6.5)
        rows = "\n".join(f"{x},{2 * x},0,1,1" for x in t)
        (folder / f"pro_{run}.csv").write_text("time,curL,curR,velL,velR\n" + rows + "\n")


def _boreal_tree(root: Path) -> Path:
    for terrain in ("ASPHALT", "ICE"):
        for k in range(4):
            _run(root / terrain, f"{k:02d}", 4.0 + k, imu=not (terrain == "ICE" and k == 1))
    return root


def test_borealtc_windows_fusion_and_skipped_run(tmp_path):
    root = _boreal_tree(tmp_path)
    with pytest.warns(UserWarning, match=r"skipping run ICE/01: .*imu_01.csv is missing"):
        s = load_borealtc(root, classes=["ASPHALT", "ICE"], windows=1.0, test_fraction=0.34)
    assert s.skipped == ["ICE/01"]
    assert s.train.n_channels == 10 and set(s.train.lengths) | set(s.test.lengths) == {50}
    x = s.train.series[0]
    np.testing.assert_allclose(x[:, 0], x[:, 6] / 2, atol=1e-4)  # wx = t, curL = 2t: one grid
    np.testing.assert_allclose(np.diff(x[:, 0]), 0.02, atol=1e-4)
    runs = lambda st: {n.split("@")[0] for n in st.names}  # noqa: E731
    assert not runs(s.train) & runs(s.test)  # split by run
    assert len(runs(s.test)) == 2  # one run per class
    whole = load_borealtc(root, classes=["ASPHALT", "ICE"], windows=None, sensors=["pro"])
    assert whole.skipped == [] and len(whole.train) + len(whole.test) == 8
    assert whole.train.n_channels == 4


def test_borealtc_run_shorter_than_a_window_is_skipped_with_warning(tmp_path):
    root = _boreal_tree(tmp_path)
    _run(root / "ASPHALT", "09", 0.5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = load_borealtc(root, classes=["ASPHALT", "ICE"], windows=1.0)
    assert "ASPHALT/09" in s.skipped
    assert any("ASPHALT/09" in str(w.message) and "shorter than one window" in str(w.message)
               for w in caught)


@pytest.mark.parametrize("content, pattern", [
    ("", r"imu_00.csv: empty file"),
    ("time,wx,wy,wz,ax,ay,az\n", r"imu_00.csv: header only"),
    ("time,wx,wy,wz,ax,ay\n0,1,2,3,4,5\n", r"imu_00.csv: no column \['az'\]"),
    ("time,wx,wy,wz,ax,ay,az\n0,1,2,3,4,5,6\n0.01,1,oops,3,4,5,6\n",
     r"imu_00.csv: non-numeric value 'oops' in column 'wy', data row 1"),
    ("time,wx,wy,wz,ax,ay,az\n0,1,2,3,4,5,6\n0.01,1,,3,4,5,6\n", r"imu_00.csv: value nan in column 'wy', data row 1"),
    ("time,wx,wy,wz,ax,ay,az\n0,1,2,3,4,5,6\n0,1,2,3,4,5,6\n", r"imu_00.csv: time 0.0 at data row 1 does not increase"),
])
def test_borealtc_bad_csv(tmp_path, content, pattern):
    root = _boreal_tree(tmp_path)
    (root / "ASPHALT" / "imu_00.csv").write_text(content)
    with pytest.raises(DataError, match=pattern):
        load_borealtc(root, classes=["ASPHALT", "ICE"], windows=1.0)


def test_borealtc_missing_class_folder(tmp_path):
    with pytest.raises(MissingDataError, match=r"SNOW not found: .*python -m src.data.download borealtc"):
        load_borealtc(tmp_path, classes=["SNOW"])


@pytest.fixture(scope="module")
def boreal_default():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        splits = load_borealtc(BOREAL)
    return splits, [str(w.message) for w in caught]


@needs_boreal
def test_borealtc_real_default_windows(boreal_default):
    s, messages = boreal_default
    assert s.train.class_names == ["ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW"]
    assert s.train.n_channels == 10 and set(s.train.lengths) == {85}  # 1.7 s at 50 Hz
    assert sorted(s.skipped) == ["FLOORING/04", "FLOORING/06", "ICE/01"]
    for run, f in [("FLOORING/04", "imu_04.csv"), ("FLOORING/06", "imu_06.csv"), ("ICE/01", "imu_01.csv")]:
        assert any(run in m and f in m for m in messages)
    runs = lambda st: {n.split("@")[0] for n in st.names}  # noqa: E731
    assert not runs(s.train) & runs(s.test)
    assert len(s.train) + len(s.test) > 2500


@needs_boreal
def test_borealtc_real_window_kfold_and_whole_runs():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        folds = [load_borealtc(BOREAL, classes=["ASPHALT", "SANDY_LOAM"], split="window_kfold", fold=k)
                 for k in (0, 1)]
        runs = load_borealtc(BOREAL, classes=["ASPHALT"], windows=None)
    n = len(folds[0].train) + len(folds[0].test)
    assert abs(len(folds[0].test) - n / 5) <= 2
    assert not set(folds[0].test.names) & set(folds[1].test.names)
    assert len(runs.train) + len(runs.test) == 7 and len(set(runs.train.lengths)) > 1
    with pytest.raises(DataError, match="fold 5 outside 0..4"):
        load_borealtc(BOREAL, split="window_kfold", fold=5)


@needs_boreal
def test_borealtc_config():
    from hydra.utils import instantiate

    cfg = _compose("borealtc", f"dataset.root={BOREAL}", "dataset.sensors=[pro]", "dataset.windows=null")
    s = instantiate(cfg.dataset.loader)()
    assert s.train.n_channels == 4 and len(set(s.train.lengths)) > 1 and s.skipped == []


# ---------------------------------------------------------------- custom data


def _csv(path: Path, rows: list[list], header: str = "time,fx,fy") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return path


def _series(n: int, offset: float = 0.0) -> list[list]:
    return [[0.1 * t, t + offset, -t] for t in range(n)]


def test_folder_with_class_subfolders_and_seeded_split(tmp_path):
    for cls, n in (("normal", 6), ("fault", 4)):
        for k in range(n):
            _csv(tmp_path / cls / f"run{k}.csv", _series(5 + k, offset=k))
    s = load_folder(tmp_path)
    assert s.train.class_names == ["fault", "normal"]
    assert (len(s.train), len(s.test)) == (7, 3) and s.train.n_channels == 2  # time dropped
    first = dict(zip(s.train.names, s.train.series, strict=True))["fault/run0.csv"]
    np.testing.assert_array_equal(first, np.array(_series(5))[:, 1:])
    again = load_folder(tmp_path)
    assert again.test.names == s.test.names


def test_folder_train_test_subfolders_parquet_and_labels_file(tmp_path):
    import pandas as pd

    for split, n in (("train", 4), ("test", 2)):
        (tmp_path / split).mkdir()
        for k in range(n):
            frame = pd.DataFrame(np.array(_series(6, k))[:, 1:], columns=["fx", "fy"])
            frame.to_parquet(tmp_path / split / f"s{k}.parquet")
    (tmp_path / "labels.csv").write_text("file,label\n" + "".join(
        f"{split}/s{k}.parquet,{'ok' if k % 2 else 'bad'}\n" for split, n in (("train", 4), ("test", 2))
        for k in range(n)))
    s = load_folder(tmp_path, labels="labels.csv")
    assert (len(s.train), len(s.test)) == (4, 2) and s.test.names == ["test/s0.parquet", "test/s1.parquet"]
    assert [s.train.class_names[i] for i in s.train.labels] == ["bad", "ok", "bad", "ok"]
    unlabelled = load_folder(tmp_path, labels=None)
    assert unlabelled.train.labels is None and len(unlabelled.test) == 2


@pytest.mark.parametrize("case, pattern", [
    ("nan_inside", r"series normal/a.csv holds a non-finite value nan at step 1, channel 0"),
    ("inf", r"series normal/a.csv holds a non-finite value inf"),
    ("channels", r"normal/b.csv: columns \['fx'\] differ from those of fault/a.csv: \['fx', 'fy'\]"),
    ("empty", r"normal/a.csv: empty file"),
    ("header_only", r"normal/a.csv: no rows"),
    ("text", r"normal/a.csv: non-numeric value 'high' in column 'fy', data row 2"),
    ("missing_label", r"no label for 'normal/b.csv' in .*labels.csv"),
    ("label_of_absent_file", r"listed files not found under .*: \['normal/zzz.csv'\]"),
])
def test_folder_bad_input(tmp_path, case, pattern):
    _csv(tmp_path / "fault" / "a.csv", _series(5))
    _csv(tmp_path / "fault" / "b.csv", _series(5))
    a, b = tmp_path / "normal" / "a.csv", tmp_path / "normal" / "b.csv"
    _csv(a, _series(5))
    _csv(b, _series(5))
    labels = "folders"
    if case == "nan_inside":
        _csv(a, [[0, 1, 2], [1, "", 3], [2, 3, 4]])
    elif case == "inf":
        _csv(a, [[0, 1, 2], [1, "inf", 3]])
    elif case == "channels":
        _csv(b, [[0, 1], [1, 2]], header="time,fx")
    elif case == "empty":
        a.write_text("")
    elif case == "header_only":
        a.write_text("time,fx,fy\n")
    elif case == "text":
        _csv(a, [[0, 1, 2], [1, 2, 3], [2, 3, "high"]])
    elif case in ("missing_label", "label_of_absent_file"):
        listed = ["fault/a.csv", "fault/b.csv", "normal/a.csv"]
        listed += ["normal/zzz.csv"] if case == "label_of_absent_file" else []
        (tmp_path / "labels.csv").write_text("file,label\n" + "".join(f"{f},x\n" for f in listed))
        labels = "labels.csv"
    with pytest.raises(DataError, match=pattern):
        load_folder(tmp_path, labels=labels)


def test_folder_trailing_empty_rows_are_end_padding(tmp_path):
    _csv(tmp_path / "c" / "a.csv", [[0, 1, 2], [1, 2, 3], [2, "", ""]])
    _csv(tmp_path / "c" / "b.csv", _series(4))
    s = load_folder(tmp_path, test_fraction=0.5)
    assert sorted([*s.train.lengths, *s.test.lengths]) == [2, 4]


def test_npz_custom_arrays_with_nan_end_padding(tmp_path):
    data = np.random.default_rng(0).normal(size=(10, 8, 3))
    data[2, 5:] = np.nan
    labels = np.array(["walk", "run"] * 5)
    write_npz(tmp_path / "mine.npz", data, labels)
    s = load_npz(tmp_path / "mine.npz", test_fraction=0.2)
    assert s.train.class_names == ["run", "walk"] and (len(s.train), len(s.test)) == (8, 2)
    lengths = dict(zip(s.train.names + s.test.names, [*s.train.lengths, *s.test.lengths], strict=True))
    assert lengths["mine.npz[2]"] == 5 and lengths["mine.npz[3]"] == 8
    write_npz(tmp_path / "test.npz", data[:3], labels[:3])
    given = load_npz(tmp_path / "mine.npz", test_path=tmp_path / "test.npz")
    assert (len(given.train), len(given.test)) == (10, 3)
    write_npz(tmp_path / "nolabels.npz", data)
    assert load_npz(tmp_path / "nolabels.npz", labels=None).train.labels is None
    with pytest.raises(DataError, match=r"no array 'labels' .*set dataset.labels=null"):
        load_npz(tmp_path / "nolabels.npz")
    write_npz(tmp_path / "other.npz", data[:, :, :2], labels)
    with pytest.raises(DataError, match=r"series other.npz\[0\] has 2 channels; the first series has 3"):
        load_npz(tmp_path / "mine.npz", test_path=tmp_path / "other.npz")
    with pytest.raises(MissingDataError, match=r"absent.npz not found: set dataset.path"):
        load_npz(tmp_path / "absent.npz")
    write_npz(tmp_path / "rank.npz", data[:, :, 0], labels)
    with pytest.raises(DataError, match=r"rank.npz: 'data' has shape \(10, 8\); expected \(N, T, C\)"):
        load_npz(tmp_path / "rank.npz")


@pytest.mark.parametrize("name", ["folder", "npz"])
def test_custom_configs(tmp_path, name):
    from hydra.utils import instantiate

    for k in range(4):
        _csv(tmp_path / ("a" if k % 2 else "b") / f"{k}.csv", _series(6))
    write_npz(tmp_path / "x.npz", np.zeros((4, 6, 2)) + np.arange(6)[:, None], np.array([0, 1, 0, 1]))
    override = f"dataset.root={tmp_path}" if name == "folder" else f"dataset.path={tmp_path / 'x.npz'}"
    s = instantiate(_compose(name, override).dataset.loader)()
    assert s.train.n_channels == 2 and len(s.train) + len(s.test) == 4
    key = "root" if name == "folder" else "path"
    with pytest.raises(DataError, match=f"dataset={name} needs dataset.{key}="):
        instantiate(_compose(name).dataset.loader)()


# ---------------------------------------------------------------- download command


@pytest.fixture
def server(monkeypatch):
    """A fake internet: an HTTP server on localhost that src.data.download's URLs point at.
    url -> body bytes (or (body, Content-Length), or a list of those: one per request);
    records the requests. Unknown pages: 404. Pooch's waits before a retry are skipped."""
    import http.server
    import threading
    import time

    from src.data import download as dl

    pages, asked = {}, []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            url = base + self.path
            asked.append(url)
            page = pages.get(url)
            if isinstance(page, list):
                page = page.pop(0) if len(page) > 1 else page[0]
            if page is None:
                return self.send_error(404)
            body, length = page if isinstance(page, tuple) else (page, len(page))
            self.send_response(200)
            self.send_header("Content-Length", str(length))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    base = f"http://127.0.0.1:{httpd.server_port}"
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    for name in ("FIGSHARE", "UCI_FILE", "UCI_ZIP", "BOREAL_ZIP"):
        monkeypatch.setattr(dl, name, f"{base}/{getattr(dl, name).removeprefix('https://')}")
    monkeypatch.setenv("no_proxy", "127.0.0.1")
    monkeypatch.setattr(time, "sleep", lambda s: None)
    yield pages, asked
    httpd.shutdown()
    httpd.server_close()


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def test_download_is_a_no_op_when_present(tmp_path, server, capsys):
    from src.data.download import main

    write_published(tmp_path, "putany_std", dict.fromkeys(["training", "val", "test", "val_test"], 2))
    assert main(["putany", "--root", str(tmp_path)]) == 0
    assert server[1] == [] and "already present" in capsys.readouterr().out


def test_download_unpacks_figshare_zip_into_root(tmp_path, server):
    from src.data.download import ARTICLES, FIGSHARE, download

    src = tmp_path / "src"
    write_published(src, "qcat_std_zero_padded_speed_66", dict.fromkeys(["training", "val", "test"], 3), c=22)
    server[0][FIGSHARE.format(*ARTICLES[("qcat6", "fixed")])] = _zip(
        {f"QCAT-6/{p.name}": p.read_bytes() for p in src.iterdir()} | {"notes.txt": b"x"})
    root = download("qcat6", tmp_path / "data" / "qcat6")
    assert sorted(p.name for p in root.iterdir()) == sorted(p.name for p in src.iterdir())
    assert len(load_published("qcat6", "val_test", root=root).test) == 6
    asked = len(server[1])
    download("qcat6", root)  # second call: nothing fetched
    assert len(server[1]) == asked


def test_download_checksum_mismatch_and_truncation_are_refused(tmp_path, server, capsys):
    from src.data.download import UCI_FILE, UCI_ZIP, DownloadError, download, main

    server[0][UCI_FILE.format("lp1.data")] = b"normal\n" + ROW.encode() * 15
    server[0][UCI_ZIP] = (b"PK truncated", 1000)
    with pytest.raises(DownloadError) as e:
        download("uci_robot", tmp_path)
    msg = str(e.value)
    assert "md5" in msg and "4ba60d58e515e959c5ea10d14e362ba8" in msg and "received 12 bytes" in msg
    assert list(tmp_path.iterdir()) == []  # nothing half-written is left
    download_root = tmp_path / "new"
    with pytest.raises(DownloadError):
        download("uci_robot", download_root)
    assert not download_root.exists()  # nor an empty folder it made
    assert main(["uci_robot", "--root", str(tmp_path)]) == 1
    last = capsys.readouterr().err.splitlines()[-1]  # above it: the progress bars
    assert last.startswith("error: lp1: every source failed") and "Traceback" not in last


@needs_uci
def test_download_uci_from_zip_fallback_and_existing_bad_file(tmp_path, server):
    from src.data.download import UCI_ZIP, DownloadError, download

    server[0][UCI_ZIP] = _zip({f"{p}.data": (UCI / f"{p}.data").read_bytes()
                               for p in ("lp1", "lp2", "lp3", "lp4", "lp5")})
    download("uci_robot", tmp_path)
    assert len(load_uci_robot(tmp_path).train) == 323
    (tmp_path / "lp2.data").write_text("edited\n")
    with pytest.raises(DownloadError, match=r"lp2.data exists but its md5 .* --force"):
        download("uci_robot", tmp_path)
    download("uci_robot", tmp_path, force=True)
    assert (tmp_path / "lp2.data").read_bytes() == (UCI / "lp2.data").read_bytes()


def test_download_borealtc_takes_the_data_folder_of_the_repository_zip(tmp_path, server):
    from src.data.borealtc import CLASSES
    from src.data.download import BOREAL_ZIP, download

    members = {"BorealTC-main/README.md": b"# upstream", "BorealTC-main/data/vulpi/x.csv": b"1"}
    for c in CLASSES:
        members[f"BorealTC-main/data/borealtc/{c}/pro_00.csv"] = b"time,curL,curR,velL,velR\n0,1,1,1,1\n"
    server[0][BOREAL_ZIP] = _zip(members)
    root = download("borealtc", tmp_path / "b")
    assert sorted(p.name for p in root.iterdir()) == sorted(CLASSES)
    assert (root / "ICE" / "pro_00.csv").is_file()


def test_download_retries_a_broken_transfer(tmp_path, server):
    from src.data.download import ARTICLES, FIGSHARE, download

    src = tmp_path / "src"
    write_published(src, "qcat_std_zero_padded_speed_66", dict.fromkeys(["training", "val", "test"], 3), c=22)
    url = FIGSHARE.format(*ARTICLES[("qcat6", "fixed")])
    server[0][url] = [(b"PK short", 1000), _zip({p.name: p.read_bytes() for p in src.iterdir()})]
    root = download("qcat6", tmp_path / "data")
    assert server[1] == [url, url] and len(list(root.iterdir())) == 3


def test_download_without_network_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    import socket

    from src.data import download as dl

    with socket.socket() as s:  # a port that nobody listens on once the socket is closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(dl, "FIGSHARE", f"http://127.0.0.1:{port}/{{}}?private_link={{}}")
    monkeypatch.setattr(dl, "RETRIES", 0)
    monkeypatch.setenv("no_proxy", "127.0.0.1")
    assert dl.main(["qcat6", "--root", str(tmp_path / "q")]) == 1
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith(
        f"error: qcat6 (fixed): every source failed: http://127.0.0.1:{port}/")
    assert "Traceback" not in err and not (tmp_path / "q").exists()
