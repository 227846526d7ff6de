"""TSRep, the scikit-learn API: estimator checks, pipelines, the config as the one source of
defaults, equality with a CLI training run, input validation, persistence."""

from __future__ import annotations

import inspect
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
from sklearn.pipeline import make_pipeline
from sklearn.svm import SVC
from sklearn.utils.estimator_checks import parametrize_with_checks

from src.api import PARAMS, TSRep
from tests.conftest import REPO, TINY_RUN_ARGS, compose_cfg

SMALL = dict(channels=4, depth=1, reduced_size=4, out_dim=3, max_steps=2, batch_size=8,
             eval_batch_size=64, threads=1, progress=False)

# Checks that do not apply to a time-series transformer. A 2-D X is read as (N, T)
# univariate series, so X.shape[1] is a series length, which may differ between fit and
# transform; the input width that must match is the number of channels (n_channels_in_).
EXPECTED_FAILED = {
    "check_n_features_in": "n_features_in_ is not set: a 2-D X's width is a series length, "
                           "free to vary; the channel count is n_channels_in_",
    "check_n_features_in_after_fitting": "same: transform accepts other lengths than fit",
    "check_transformer_general": "its last step requires an error for another X.shape[1] "
                                 "(another length) at transform; its other steps pass",
}


pytestmark = pytest.mark.usefixtures("one_thread")


@parametrize_with_checks([TSRep(**SMALL)], expected_failed_checks=lambda est: EXPECTED_FAILED)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def _basicmotions():
    from src.data.aeon_bundled import load_aeon

    s = load_aeon("BasicMotions")
    return (np.stack(s.train.series), s.train.labels, np.stack(s.test.series), s.test.labels)


def test_pipeline_with_svc_classifies_basicmotions():
    X, y, X_test, y_test = _basicmotions()
    clf = make_pipeline(TSRep(**{**SMALL, "channels": 8, "depth": 2, "reduced_size": 16,
                                 "out_dim": 8, "max_steps": 10}), SVC())
    acc = clf.fit(X, y).score(X_test, y_test)
    assert acc >= 0.6, acc  # 4 classes, chance 0.25
    assert clf[0].get_feature_names_out().tolist() == [f"tsrep{i}" for i in range(8)]


def test_fit_equals_a_cli_training_run(trained_run):
    # The same config through TSRep.fit and `python -m src.train`: the same encoder.
    X, _, X_test, _ = _basicmotions()
    cli = dict(a.split("=", 1) for a in TINY_RUN_ARGS)
    est = TSRep(max_steps=int(cli["trainer.max_steps"]), channels=8, depth=3, reduced_size=8,
                out_dim=4, batch_size=8, eval_batch_size=64, threads=1, progress=False)
    z = est.fit(X).transform(X_test)
    from_run = TSRep.from_run(trained_run)
    np.testing.assert_allclose(z, from_run.transform(X_test), atol=1e-6)
    np.testing.assert_allclose(est.mean_, from_run.mean_, rtol=1e-6)
    assert "trainer.max_steps=6" in from_run.get_params()["overrides"]
    assert from_run.config().model.encoder.depth == 3  # refitting keeps the run's settings


def test_defaults_live_in_the_config():
    assert all(p.default is None for p in inspect.signature(TSRep).parameters.values())
    cfg, default = TSRep().config(), compose_cfg(["dataset=npz", "paths.output_dir=null"])
    from omegaconf import OmegaConf

    for key in PARAMS.values():
        assert OmegaConf.select(cfg, key) == OmegaConf.select(default, key), key
    cfg = TSRep(max_steps=7, out_dim=3, nn_p=np.float64(0.25), seed=0).config()
    assert (cfg.trainer.max_steps, cfg.model.encoder.out_dim, cfg.seed) == (7, 3, 0)
    assert cfg.model.system.nn_p == 0.25  # interpolations follow
    assert TSRep(model="tloss").config().model.name == "tloss"
    with pytest.raises(ValueError, match="sets model.bank.p, which model=tloss does not have"):
        TSRep(model="tloss", nn_p=0.5).config()
    with pytest.raises(ValueError, match="cannot compose"):
        TSRep(overrides=["model.nope=1"]).config()
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF

    with initialize_config_dir(config_dir=str(CONF / "model"), version_base="1.3"):
        assert TSRep(max_steps=3).config().trainer.max_steps == 3  # inside another Hydra app
        assert compose(config_name="raw").name == "raw"  # which is left as it was


ENCODER_MODELS = [m for m in sorted(p.stem for p in (REPO / "conf" / "model").glob("*.yaml"))
                  if compose_cfg([f"model={m}"]).model.get("encoder") is not None]
TINY = {"tsrep": ["model.encoder.depth=1", "model.encoder.channels=4"],
        "tloss": ["model.encoder.depth=1", "model.encoder.channels=4"],
        "ts2vec": ["model.encoder.depth=1", "model.encoder.hidden_dim=4"]}


@pytest.mark.parametrize("model", ENCODER_MODELS)
def test_every_encoder_model_fits_and_transforms(model):
    X = np.random.default_rng(0).normal(size=(10, 40, 3)).astype(np.float32)
    X[2, 30:] = np.nan
    est = TSRep(model=model, max_steps=2, out_dim=3, batch_size=5, threads=1, progress=False,
                overrides=TINY.get(model, [])).fit(X)
    z = est.transform(X)
    assert z.shape == (10, 3) and np.isfinite(z).all()
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(est)).transform(X), z)
    if hasattr(est.encoder_, "per_timestep"):
        assert est.encode(X, per_timestep=True)[2].shape == (30, 3)


def test_models_without_encoder_are_refused():
    with pytest.raises(ValueError, match="model=raw has no encoder"):
        TSRep(model="raw").fit(np.zeros((4, 10, 2)))


def test_varying_length_nan_padding_list_and_alone_agree():
    rng = np.random.default_rng(0)
    lengths = [30, 7, 19, 2, 30, 11]
    series = [rng.normal(size=(t, 2)) for t in lengths]
    padded = np.full((6, 30, 2), np.nan)
    for i, x in enumerate(series):
        padded[i, :len(x)] = x
    est = TSRep(**{**SMALL, "max_steps": 3, "batch_size": 6}).fit(padded)
    z = est.transform(padded)
    np.testing.assert_array_equal(z, est.transform(series))
    for x, zi in zip(series, z, strict=True):
        np.testing.assert_allclose(est.transform([x])[0], zi, atol=1e-6)
    steps = est.encode(series, per_timestep=True)
    assert [s.shape for s in steps] == [(t, 3) for t in lengths]
    np.testing.assert_allclose(np.stack([s[-1] for s in steps]), z, atol=1e-6)
    mean = np.concatenate(series).astype(np.float32).mean(0, dtype=np.float64)
    np.testing.assert_allclose(est.mean_, mean, rtol=1e-6)  # NaN padding is not data


def test_bad_input_errors_are_clear():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(6, 12, 3))
    est = TSRep(**SMALL).fit(X)
    cases = [
        (X[0, :, 0], "shape \\(12,\\) \\(1-D\\); expected a 3-D array \\(N, T, C\\)"),
        (X[None], "4-D"),
        (X[:, :, :2], "X has 2 channels; this TSRep was fitted on 3"),
        ([X[0], X[1][:, :2]], "series X\\[1\\] has 2 channels; the first series has 3"),
        ([X[0], X[1][None]], "X\\[1\\] has shape \\(1, 12, 3\\); each series must be"),
        ([], "no series"),
    ]
    hole = X.copy()
    hole[2, 5, 1] = np.nan
    cases.append((hole, "X\\[2\\] holds nan at step 5, channel 1: NaN may only pad the end"))
    inf = X.copy()
    inf[4, 0, 0] = np.inf
    cases.append((inf, "X\\[4\\] holds inf at step 0, channel 0"))
    allnan = X.copy()
    allnan[1] = np.nan
    cases.append((allnan, "X\\[1\\] has no valid step"))
    for bad, match in cases:
        with pytest.raises(ValueError, match=match):
            est.transform(bad)
    with pytest.raises(ValueError, match="at least 2 series"):
        TSRep(**SMALL).fit(X[:1])
    with pytest.raises(ValueError, match="length 1; the view sampler needs at least 2"):
        TSRep(**SMALL).fit([X[0], X[1][:1]])


def test_save_load_pickle_and_global_state(tmp_path):
    X = np.random.default_rng(1).normal(size=(8, 16, 2)).astype(np.float32)
    np.random.seed(123)
    torch.manual_seed(123)
    before = (np.random.get_state()[1].copy(), torch.get_rng_state().clone())
    est = TSRep(**{**SMALL, "seed": 5}).fit(X)
    assert np.array_equal(np.random.get_state()[1], before[0])  # fit leaves global RNGs alone
    assert torch.equal(torch.get_rng_state(), before[1])
    z = est.transform(X)
    for other in (pickle.loads(pickle.dumps(est)), TSRep.load(est.save(tmp_path / "m.pt"))):
        assert other.get_params() == est.get_params()
        np.testing.assert_array_equal(other.transform(X), z)
    with pytest.raises(ValueError, match="not a file written by TSRep.save"):
        torch.save({"x": 1}, tmp_path / "other.pt")
        TSRep.load(tmp_path / "other.pt")


def test_import_src_is_cheap_and_exposes_tsrep():
    code = ("import sys, src; assert 'torch' not in sys.modules and 'src.api' not in "
            "sys.modules, sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=60)
    import src

    assert src.TSRep is TSRep
    with pytest.raises(AttributeError):
        src.NotThere  # noqa: B018


@pytest.mark.parametrize("kind", ["text-array", "one-text-cell"])
def test_numbers_written_as_text_are_refused_as_by_the_npz_loader(kind):
    X = np.random.default_rng(0).normal(size=(6, 12, 2))
    est = TSRep(**SMALL).fit(X)
    bad = X.astype(str) if kind == "text-array" else X.astype(object)
    if kind == "one-text-cell":
        bad[2, 3, 1] = "0.5"  # one cell of text among numbers
    with pytest.raises(ValueError, match="is not numeric: it holds text"):
        est.transform(bad)
    with pytest.raises(ValueError, match="X is not numeric: it holds text"):
        TSRep(**SMALL).fit(bad)
    np.testing.assert_array_equal(est.transform(X.astype(object)), est.transform(X))  # numbers


def test_save_to_a_bad_path_is_one_clear_error_and_writes_nothing(tmp_path):
    est = TSRep(**SMALL).fit(np.random.default_rng(0).normal(size=(6, 12, 2)))
    (tmp_path / "plain").write_text("x")
    (tmp_path / "out").mkdir()
    with pytest.raises(ValueError, match="plain is a file, not a folder"):
        est.save(tmp_path / "plain" / "sub" / "m.pt")
    with pytest.raises(ValueError, match="out is a folder; name a file in it"):
        est.save(tmp_path / "out")
    assert (tmp_path / "plain").read_text() == "x" and list((tmp_path / "out").iterdir()) == []
    path = est.save(tmp_path / "new" / "m.pt")  # a missing folder is created
    assert [p.name for p in path.parent.iterdir()] == ["m.pt"]  # no partial file left


def test_a_saved_model_config_of_another_size_names_the_sizes(tmp_path):
    from src.run.load import CheckpointError

    est = TSRep(**SMALL).fit(np.random.default_rng(0).normal(size=(6, 12, 2)))
    state = torch.load(est.save(tmp_path / "m.pt"), weights_only=True)
    state["model_config"]["encoder"].update(channels=6, depth=3)
    torch.save(state, tmp_path / "m.pt")
    with pytest.raises(CheckpointError) as info:
        TSRep.load(tmp_path / "m.pt")
    assert "channels 6 in the run config, 4 in the checkpoint" in str(info.value)
    assert "depth 3 in the run config, 1 in the checkpoint" in str(info.value)
