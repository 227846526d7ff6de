"""Reference rows (raw, MiniRocket, 1-NN DTW) on the real bundled data, built from conf/model/."""

from __future__ import annotations

import numpy as np
import pytest
from hydra.utils import instantiate

from src.data.series import DataError, SeriesSet
from src.evaluation.classify import classify
from src.models.featurizers import DTWKNN, MiniRocketFeatures, RawFeatures, resample
from src.train import build_datamodule
from tests.conftest import compose_cfg


@pytest.fixture(scope="module")
def basicmotions():
    return build_datamodule(compose_cfg(["model=raw", "dataset=basicmotions"])).splits


@pytest.fixture(scope="module")
def japanesevowels():
    return build_datamodule(compose_cfg(["model=raw", "dataset=japanesevowels"])).splits


@pytest.mark.parametrize("model,cls", [("raw", RawFeatures), ("minirocket", MiniRocketFeatures),
                                       ("dtw_knn", DTWKNN)])
def test_model_configs_build_their_featurizer(model, cls):
    cfg = compose_cfg([f"model={model}", "seed=7"])
    featurizer = instantiate(cfg.model.featurizer)
    assert type(featurizer) is cls and cfg.model.name == model
    if model == "minirocket":
        assert featurizer.seed == 7


def test_resample_is_linear_interpolation_on_a_common_time_axis():
    x = np.array([[0.0, 10.0], [1.0, 20.0], [2.0, 40.0]], dtype=np.float32)
    np.testing.assert_allclose(resample(x, 5)[:, 0], [0, 0.5, 1, 1.5, 2])
    np.testing.assert_allclose(resample(x, 5)[:, 1], [10, 15, 20, 30, 40])
    np.testing.assert_allclose(resample(x[:1], 3), np.repeat(x[:1], 3, axis=0))
    assert resample(x, 3) is x


def test_raw_features_shapes_and_values(basicmotions, japanesevowels):
    raw = RawFeatures().fit(basicmotions.train)
    z = raw.transform(basicmotions.test)
    assert z.shape == (40, 100 * 6)
    np.testing.assert_array_equal(z[3].reshape(100, 6), basicmotions.test.series[3])
    # JapaneseVowels: lengths 7-26 (train), 7-29 (test) -> all resampled to 26 steps.
    raw = RawFeatures().fit(japanesevowels.train)
    assert raw.transform(japanesevowels.train).shape == (270, 26 * 12)
    z = raw.transform(japanesevowels.test)
    assert z.shape == (370, 26 * 12)
    i = int(np.argmax(japanesevowels.test.lengths))
    x = japanesevowels.test.series[i]
    np.testing.assert_allclose(z[i].reshape(26, 12)[[0, -1]], x[[0, -1]], rtol=1e-6)


def test_raw_features_with_the_svm_protocol_classify_basicmotions(basicmotions):
    raw = RawFeatures().fit(basicmotions.train)
    r = classify(raw.transform(basicmotions.train), basicmotions.train.labels,
                 raw.transform(basicmotions.test), basicmotions.test.labels)
    assert r.info["path"] == "hard_margin"  # 40 train series < 50
    assert r.acc >= 0.85  # measured 0.925; chance is 0.25


def test_minirocket_shapes_seeding_and_unequal_lengths(basicmotions, japanesevowels):
    def build(seed, unequal="pad"):
        return MiniRocketFeatures(n_kernels=168, max_dilations_per_kernel=32,
                                  unequal_length=unequal, seed=seed)

    mr = build(0).fit(basicmotions.train)
    z = mr.transform(basicmotions.test)
    assert z.shape == (40, 168) and z.dtype == np.float32 and np.isfinite(z).all()
    np.testing.assert_array_equal(build(0).fit(basicmotions.train).transform(basicmotions.test), z)
    assert not np.array_equal(build(1).fit(basicmotions.train).transform(basicmotions.test), z)
    mr = build(0).fit(japanesevowels.train)
    assert mr.transform(japanesevowels.train).shape == (270, 168)
    with pytest.warns(UserWarning, match="truncated"):  # test lengths reach 29 > 26
        assert mr.transform(japanesevowels.test).shape == (370, 168)
    # "pad" pads with zeros at the end; "resample" stretches to the longest train length.
    short = SeriesSet([japanesevowels.train.series[0][:7]], None, [], "short")
    padded = build(0).fit(japanesevowels.train)._array(short)[0]
    assert padded.shape == (12, 26) and (padded[:, 7:] == 0).all()
    stretched = build(0, "resample").fit(japanesevowels.train)._array(short)[0]
    assert stretched.shape == (12, 26) and (stretched[:, -1] == short.series[0][-1]).all()


def test_dtw_knn_classifies_unequal_lengths_and_clones_unfitted(japanesevowels):
    sub = SeriesSet(japanesevowels.train.series[::3], japanesevowels.train.labels[::3],
                    japanesevowels.train.class_names, "jv train / 3")
    knn = DTWKNN().fit(sub)
    # 1-NN: every training series is its own nearest neighbour.
    np.testing.assert_array_equal(knn.predict(sub), sub.labels)
    pred = knn.predict(japanesevowels.test)
    assert pred.shape == (370,) and pred.dtype == np.int64
    assert (pred == japanesevowels.test.labels).mean() >= 0.85  # measured 0.951 (0.959 with all 270)
    clone = knn.clone()
    assert (clone.window, clone.engine) == (knn.window, knn.engine)
    assert not hasattr(clone, "train_") and not hasattr(clone, "knn_")
    # the aeon engine (the reference's classifier) finds the same neighbours
    aeon = DTWKNN(engine="aeon").fit(sub)
    np.testing.assert_array_equal(aeon.predict(japanesevowels.test), pred)


def _ragged(rng, n: int, channels: int, low: int, high: int) -> list[np.ndarray]:
    return [np.cumsum(rng.normal(size=(int(rng.integers(low, high)), channels)), axis=0)
            for _ in range(n)]


@pytest.mark.parametrize("low,high", [(85, 86), (2, 30)])  # equal lengths, and ragged
def test_numba_dtw_search_is_aeons_dtw(low, high):
    """The pruned search returns aeon's full-DTW distance to the nearest train series and
    its index (ties, here a duplicated series: the lowest index)."""
    from aeon.distances import dtw_distance, dtw_pairwise_distance

    from src.models.dtw import dtw_bounded, nearest, pack

    rng = np.random.default_rng(0)
    train, test = _ragged(rng, 120, 3, low, high), _ragged(rng, 25, 3, low, high)
    train[70] = test[3].copy()  # an exact match ...
    train[90] = test[3].copy()  # ... twice: index 70 wins
    idx, dist = nearest(*pack(test), *pack(train), 3)
    full = dtw_pairwise_distance([x.T.copy() for x in test], [x.T.copy() for x in train])
    np.testing.assert_allclose(dist, full.min(axis=1), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(idx, full.argmin(axis=1))
    assert idx[3] == 70 and dist[3] == 0.0
    # one pair: exact under a loose bound; above a tight one, exact or abandoned (inf)
    x, y = test[0], train[0]
    d = dtw_distance(x.T.copy(), y.T.copy())
    xt, yt = np.ascontiguousarray(x.T), np.ascontiguousarray(y.T)
    assert dtw_bounded(xt, yt, np.inf) == pytest.approx(d, rel=1e-12)
    assert dtw_bounded(xt, yt, d * 1.0001) == pytest.approx(d, rel=1e-12)
    assert dtw_bounded(xt, yt, d * 0.5) in (np.inf, pytest.approx(d, rel=1e-12))
    first = float(((x[0] - y[0]) ** 2).sum())  # every path starts with this step
    assert dtw_bounded(xt, yt, first * 0.5) == np.inf  # abandoned after the first row


def test_dtw_knn_refuses_nan_channels_and_an_unsupported_window():
    rng = np.random.default_rng(0)
    train = SeriesSet(_ragged(rng, 6, 2, 5, 9), np.arange(6) % 2, ["a", "b"], "toy train")
    knn = DTWKNN().fit(train)
    # a SeriesSet refuses NaN; the search itself marks a NaN query as matched to nothing
    from src.models.dtw import nearest, pack

    bad = [s.copy() for s in train.series]
    bad[4][2, 1] = np.nan
    idx, dist = nearest(*pack(bad), *knn.train_, 2)
    assert idx[4] == -1 and dist[4] == np.inf and (idx[[0, 1, 2, 3, 5]] >= 0).all()
    with pytest.raises(DataError, match="series of 3 channels, the train series have 2"):
        knn.predict(SeriesSet(_ragged(rng, 2, 3, 5, 9), None, ["a", "b"], "toy 3ch"))
    with pytest.raises(ValueError, match="engine=aeon for a band"):
        DTWKNN(window=0.1)
    assert DTWKNN(window=0.1, engine="aeon").fit(train).predict(train).tolist() == \
        train.labels.tolist()
