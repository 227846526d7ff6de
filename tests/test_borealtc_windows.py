"""BorealTC windowing rules: ours (windows from whole runs) and upstream's (5 s partitions,
windows inside them, class-balancing stride), on a tiny synthetic tree with hand-computed
counts, and on the shared copy of the real data when it is there."""

from __future__ import annotations

import collections
import warnings
from pathlib import Path

import numpy as np
import pytest

from src.data.borealtc import load_borealtc
from src.data.series import DataError
from tests.conftest import SHARED_DATA

REPO = Path(__file__).resolve().parents[1]
BOREAL = SHARED_DATA / "borealtc"  # $TSREP_SHARED_DATA, else <repo>/../shared/data
needs_boreal = pytest.mark.skipif(not BOREAL.is_dir(),
                                  reason=f"shared BorealTC data absent ({BOREAL})")
CLASSES = ["ASPHALT", "ICE"]


def _write(folder: Path, run: str, imu_end: float, pro_end: float) -> None:
    """IMU every 0.01 s over [0, imu_end], wheels every 0.5 s over [0, pro_end]; wx = t,
    curL = 2 t, so the grid time of every step can be read back."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.round(np.arange(0, imu_end + 1e-9, 0.01), 2)
    (folder / f"imu_{run}.csv").write_text(
        "time,wx,wy,wz,ax,ay,az\n" + "".join(f"{x:.2f},{x:.2f},0,0,0,0,9.8\n" for x in t))
    t = np.arange(0, pro_end + 1e-9, 0.5)
    (folder / f"pro_{run}.csv").write_text(
        "time,curL,curR,velL,velR\n" + "".join(f"{x},{2 * x},0,1,1\n" for x in t))


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    # At rate 10 Hz a span of s seconds is floor(10 s) + 1 grid steps.
    #   ASPHALT/00: IMU 6.99 s (70 steps), wheels 5.5 s: common span 56 steps
    #   ASPHALT/01: IMU 3.99 s (40 steps), wheels 4.0 s: common span 40 steps
    #   ICE/00:     IMU 9.99 s (100 steps), wheels 10 s: common span 100 steps
    _write(tmp_path / "ASPHALT", "00", 6.99, 5.5)
    _write(tmp_path / "ASPHALT", "01", 3.99, 4.0)
    _write(tmp_path / "ICE", "00", 9.99, 10.0)
    return tmp_path


def _load(root: Path, **kw):
    """load_borealtc on the tiny tree, split by a 2-fold over windows (ICE has one run, too
    few for a split by run; the counts below are over train and test together)."""
    return load_borealtc(root, **{"split": "window_kfold", "n_folds": 2, **kw})


def _counts(s) -> list[int]:
    c = collections.Counter(int(y) for y in [*s.train.labels, *s.test.labels])
    return [c[k] for k in range(len(s.train.class_names))]


def _all(s):
    return [*s.train.series, *s.test.series], [*s.train.names, *s.test.names]


def test_windows_from_whole_runs_default_rule(tree):
    # windows 1 s = 10 steps, non-overlapping: 56 // 10 + 40 // 10 = 9; 100 // 10 = 10
    s = _load(tree, classes=CLASSES, rate=10, windows=1.0)
    assert _counts(s) == [9, 10] and set(s.train.lengths) | set(s.test.lengths) == {10}


def test_partitions_as_series_and_the_span_rule(tree):
    # partition 3 s = 30 steps, incomplete last dropped. common span: 56 // 30 + 40 // 30 = 2,
    # 100 // 30 = 3. IMU span (upstream): 70 // 30 + 40 // 30 = 3, 3.
    s = _load(tree, classes=CLASSES, rate=10, windows=None, partition=3.0)
    assert _counts(s) == [2, 3] and set(s.train.lengths) | set(s.test.lengths) == {30}
    s = _load(tree, classes=CLASSES, rate=10, windows=None, partition=3.0, span="imu")
    assert _counts(s) == [3, 3]
    series, names = _all(s)
    second = series[names.index("ASPHALT/00@3.00s")]  # grid 3.0 .. 5.9 s; wheels end at 5.5 s
    np.testing.assert_allclose(second[:, 0], 3.0 + np.arange(30) / 10, atol=1e-9)  # wx = t
    curl = second[:, 6]
    np.testing.assert_allclose(curl[:26], 2 * second[:26, 0], atol=1e-9)
    np.testing.assert_allclose(curl[26:], 11.0)  # held at its last value, 2 * 5.5


def test_windows_inside_partitions_never_cross_one(tree):
    # 3 windows of 10 steps per 30-step partition (starts 0, 10, 20): 2 * 3 = 6, 3 * 3 = 9
    s = _load(tree, classes=CLASSES, rate=10, windows=1.0, partition=3.0)
    assert _counts(s) == [6, 9]
    # stride 0.5 s = 5 steps: starts 0, 5, ..., 20 = 5 per partition
    s = _load(tree, classes=CLASSES, rate=10, windows=1.0, partition=3.0, stride=0.5)
    assert _counts(s) == [10, 15]
    series, _ = _all(s)
    for x in series:  # a window's grid times lie inside one partition
        assert int(round(x[0, 0] * 10)) // 30 == int(round(x[-1, 0] * 10)) // 30


def test_balance_is_upstreams_homogeneous_augmentation(tree):
    # P = 30, W = 10, H = stride 0.2 s = 2 steps: (P - W) // H = 10 slides per partition for
    # the class with fewest partitions. common span: n = ASPHALT 2, ICE 3, n_min = 2:
    #   ASPHALT k = 10 * 2 // 2 = 10 windows per partition, every 20 // 10 = 2 steps: 20
    #   ICE     k = 10 * 2 // 3 = 6 windows per partition, every 20 // 6 = 3 steps:   18
    s = _load(tree, classes=CLASSES, rate=10, windows=1.0, partition=3.0, stride=0.2,
                      balance=True)
    assert _counts(s) == [20, 18]
    series, names = _all(s)
    ice = sorted(int(round(x[0, 0] * 10)) for x, n in zip(series, names, strict=True)
                 if n.startswith("ICE"))  # window starts in grid steps
    assert ice == sorted(p + o for p in (0, 30, 60) for o in (0, 3, 6, 9, 12, 15))
    # IMU span: 3 partitions each, n_min = 3, k = 10 for both classes: 30, 30
    s = _load(tree, classes=CLASSES, rate=10, windows=1.0, partition=3.0, stride=0.2,
                      balance=True, span="imu")
    assert _counts(s) == [30, 30]


def test_kfold_over_partitions_keeps_a_partitions_windows_together(tree):
    kw = dict(classes=CLASSES, rate=10, windows=1.0, partition=3.0, stride=0.5, span="imu",
              split="window_kfold", n_folds=3)
    seen = set()
    for fold in range(3):
        s = load_borealtc(tree, fold=fold, **kw)
        part = lambda n: (n.split("@")[0], int(float(n.split("@")[1][:-1]) // 3))  # noqa: E731
        test, train = {part(n) for n in s.test.names}, {part(n) for n in s.train.names}
        assert not test & train and len(test) == 2  # one partition per class per fold
        assert len(s.test) == 2 * 5 and not test & seen
        seen |= test
    assert len(seen) == 6


def test_bad_partition_options(tree):
    with pytest.raises(DataError, match="balance needs a partition"):
        _load(tree, classes=CLASSES, rate=10, balance=True)
    with pytest.raises(DataError, match="shorter than one window"):
        _load(tree, classes=CLASSES, rate=10, windows=4.0, partition=3.0)
    with pytest.raises(DataError, match="span must be"):
        _load(tree, classes=CLASSES, rate=10, sensors=["pro"], span="imu")
    _write(tree / "ASPHALT", "02", 6.99, 7.0)  # 70 steps: one 50-step partition
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = _load(tree, classes=CLASSES, rate=10, windows=None, partition=5.0)
    assert s.skipped == ["ASPHALT/01"] and _counts(s) == [2, 2]  # 40 steps < one partition
    assert any("shorter than one partition of 50" in str(w.message) for w in caught)


def test_config_passes_the_partition_keys(tree):
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[
            "dataset=borealtc", f"dataset.root={tree}", "dataset.loader.classes=[ASPHALT,ICE]",
            "dataset.windows=1.0", "dataset.partition=3.0", "dataset.balance=true",
            "dataset.loader.stride=0.2", "dataset.loader.rate=10", "dataset.split=window_kfold",
            "dataset.loader.n_folds=2"])
    assert cfg.dataset.partition == 3.0 and cfg.dataset.loader.span == "common"
    assert _counts(instantiate(cfg.dataset.loader)()) == [20, 18]


def test_a_class_of_one_run_is_named_by_the_split_by_run(tree):
    with pytest.raises(DataError, match=r"class 'ICE' has 1 recording\(s\) \(ICE/00\): a split "
                                        "by recording needs at least 2 per class"):
        load_borealtc(tree, classes=CLASSES, rate=10, windows=1.0)


# Per class on the shared copy (FLOORING/04, FLOORING/06 and ICE/01 have no IMU file there).
# Upstream (full data) reports 111 / 423 / 450 / 126 / 281: its 5 s partitions.
REAL = {
    "default: 1.7 s windows from whole runs": ({}, [331, 644, 497, 382, 852]),
    "upstream partitions (100 Hz, IMU span)": (
        dict(windows=None, partition=5.0, rate=100, span="imu"), [111, 216, 165, 126, 281]),
    "upstream balanced 1.7 s windows (50 Hz, common span)": (
        dict(partition=5.0, stride=0.1, balance=True), [3630, 3456, 3608, 3528, 3384]),
}


@needs_boreal
@pytest.mark.parametrize("rule", list(REAL))
def test_real_copy_counts_per_class(rule):
    kw, expected = REAL[rule]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_borealtc(BOREAL, **kw)
    assert s.train.class_names == ["ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW"]
    assert sorted(s.skipped) == ["FLOORING/04", "FLOORING/06", "ICE/01"]
    assert _counts(s) == expected


# The loader before it became a configuration of src.data.recordings (git 39d30ca) gave these
# (train, test) sizes and this sha256 (its first 16 hex digits) of every window's float64
# bytes, the names, the labels (train, then test) and the skipped runs: the new loader must
# give the very same bits.
PINNED = {
    "default": ({}, 2167, 539, "2d88572e7b4f11d2"),
    "whole runs, IMU span": (dict(windows=None, span="imu"), 48, 20, "e364be1a1d3fac08"),
    "upstream partitions (100 Hz, IMU span)": (
        dict(windows=None, partition=5.0, rate=100, span="imu"), 720, 179, "6e084268d4e8f460"),
    "upstream balanced, window k-fold 1": (
        dict(partition=5.0, stride=0.1, balance=True, split="window_kfold", fold=1),
        14082, 3524, "2da44f231e2f794f"),
    "window k-fold 3, seed 2": (dict(split="window_kfold", fold=3, split_seed=2), 2165, 541,
                                "cf14a7c8d781ab4f"),
    "wheels only, stride 0.5": (dict(sensors=["pro"], stride=0.5), 11756, 2378,
                                "a400741bf92d91f6"),
}


def _digest(s) -> str:
    import hashlib

    h = hashlib.sha256()
    for st in (s.train, s.test):
        for x in st.series:
            h.update(np.ascontiguousarray(x).tobytes())
        h.update("\n".join(st.names).encode())
        h.update(np.asarray(st.labels, np.int64).tobytes())
    h.update("\n".join(s.skipped).encode())
    return h.hexdigest()[:16]


@needs_boreal
@pytest.mark.parametrize("rule", list(PINNED))
def test_real_copy_bit_identical_to_the_loader_before(rule):
    kw, n_train, n_test, digest = PINNED[rule]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_borealtc(BOREAL, **kw)
    assert (len(s.train), len(s.test), _digest(s)) == (n_train, n_test, digest)
    assert s.train.series[0].dtype == np.float64


@needs_boreal
def test_real_copy_through_the_recordings_config_is_the_same():
    """dataset=borealtc (src.data.recordings.load_recordings with BorealTC's settings) gives
    the pinned bits too, and names the channels by sensor."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["dataset=borealtc", f"dataset.root={BOREAL}",
                                           "dataset.split=window_kfold", "dataset.fold=3",
                                           "dataset.loader.split_seed=2"])
    assert cfg.dataset.loader._target_ == "src.data.recordings.load_recordings"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = instantiate(cfg.dataset.loader)()
    _, n_train, n_test, digest = PINNED["window k-fold 3, seed 2"]
    assert (len(s.train), len(s.test), _digest(s)) == (n_train, n_test, digest)
    assert s.train.channels[:2] == ["imu.wx", "imu.wy"] and s.train.channels[-1] == "pro.velR"
