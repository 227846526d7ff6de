"""Reference rows (raw, MiniRocket, 1-NN DTW) on the real bundled data, built from conf/model/."""

from __future__ import annotations

import numpy as np
import pytest
from hydra.utils import instantiate

from src.data.series import SeriesSet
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
    assert clone.window == knn.window and not hasattr(clone, "knn_")
