"""Downstream tasks against answers worked out by hand, and src.evaluate on real run folders."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf
from sklearn.metrics import silhouette_score
from threadpoolctl import threadpool_limits

from src.evaluation import classify as classify_mod
from src.evaluation.anomaly import (
    anomaly_metrics,
    detect_anomalies,
    fpr_at_tpr,
    three_sigma_bounds,
    three_sigma_predict,
)
from src.evaluation.classify import C_GRID, classify, fit_svm
from src.evaluation.cluster import clusterability
from src.evaluation.tasks import evaluate_representations
from tests.conftest import compose_cfg, svm_near_pairs, untimed

EVAL_ALL = {"nominal_class": "a", "classify": True, "cv10": True}


def _blobs(n_per_class: int, n_classes: int, dim: int, spread: float, seed: int):
    """Gaussian blobs of unit std, centres `spread` apart along separate axes."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_classes), n_per_class)
    centres = np.zeros((n_classes, dim))
    centres[np.arange(n_classes), np.arange(n_classes)] = spread
    return centres[y] + rng.normal(size=(len(y), dim)), y


# --- clusterability ------------------------------------------------------------------------


def test_separated_clusters_give_nmi_one_and_better_silhouette_than_shuffled_labels():
    z, y = _blobs(20, 3, 5, spread=50.0, seed=0)
    shuffled = np.random.default_rng(1).permutation(y)
    with threadpool_limits(1):  # small matrices: threads only slow the GMM down
        _check_clusterability(z, y, shuffled)


def _check_clusterability(z, y, shuffled):
    scores, skipped = clusterability(z, y, n_clusters=3, seed=0)
    assert skipped == {} and set(scores) == {"nmi", "silhouette", "dbi"}
    assert scores["nmi"] == pytest.approx(1.0)
    assert clusterability(z, shuffled, n_clusters=3, seed=0)[0]["nmi"] < 0.2
    # The GMM recovers the true clusters, so its Silhouette is the true labels' one ...
    assert scores["silhouette"] == pytest.approx(silhouette_score(z, y))
    assert scores["silhouette"] > 0.9
    assert silhouette_score(z, shuffled) < 0.1
    # ... and beats structureless data of the same shape.
    noise = np.random.default_rng(2).normal(size=z.shape)
    assert scores["silhouette"] > clusterability(noise, y, 3, seed=0)[0]["silhouette"] + 0.5


def test_undefined_clusterability_is_skipped_with_a_reason_never_nan_or_a_crash():
    rng = np.random.default_rng(0)
    # One series per class: the mixture puts each sample in its own cluster.
    scores, skipped = clusterability(rng.normal(size=(3, 4)), np.arange(3), n_clusters=3, seed=0)
    assert set(scores) == {"nmi"} and set(skipped) == {"silhouette", "dbi"}
    assert "3 cluster(s)" in skipped["silhouette"] and "N - 1" in skipped["dbi"]
    scores, skipped = clusterability(rng.normal(size=(2, 4)), np.arange(2), n_clusters=3, seed=0)
    assert scores == {} and "2 samples for a mixture of 3" in skipped["nmi"]
    bad = rng.normal(size=(9, 4))
    bad[3, 1] = np.nan
    scores, skipped = clusterability(bad, np.arange(9) % 3, n_clusters=3, seed=0)
    assert scores == {} and "non-finite" in skipped["dbi"]


# --- anomaly detection ---------------------------------------------------------------------

# 10 anomalous (positive) scores and 4 nominal ones; the lowest positive ties a negative.
POS = np.array([10, 9, 8, 7, 6, 5, 4, 3, 2, 1], dtype=float)
NEG = np.array([5.5, 1, 0, -1], dtype=float)


def test_auroc_and_fpr95_of_a_hand_built_score_vector():
    # AUROC = P(pos > neg) + P(tie) / 2 over 40 pairs: 5 + 9.5 + 10 + 10 = 34.5.
    # ROC by decreasing threshold: ... (fpr 0.25, tpr 0.9) at threshold 2, then the tie at 1
    # jumps to (0.5, 1.0). TPR 0.95 lies halfway: FPR = 0.25 + 0.5 * 0.25 = 0.375.
    is_anomalous = np.r_[np.ones(10, bool), np.zeros(4, bool)]
    result = anomaly_metrics(is_anomalous, np.r_[POS, NEG], train_scores=np.array([0.0, 1.0]))
    assert result.auroc == pytest.approx(34.5 / 40)
    assert result.fpr95 == pytest.approx(0.375)


def test_fpr_at_tpr_takes_an_exact_hit_and_interpolates_otherwise():
    fpr = np.array([0.0, 0.1, 0.2, 0.6, 1.0])
    tpr = np.array([0.0, 0.5, 0.95, 0.95, 1.0])
    assert fpr_at_tpr(fpr, tpr, 0.95) == pytest.approx(0.2)  # first point at the level
    assert fpr_at_tpr(fpr, tpr, 0.7) == pytest.approx(0.1 + (0.2 / 0.45) * 0.1)
    with pytest.raises(ValueError):
        fpr_at_tpr(np.array([0.0, 1.0]), np.array([0.0, 0.9]), 0.95)


def test_three_sigma_rule_on_a_constructed_case():
    train = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # mean 3, population std sqrt(2)
    low, high = three_sigma_bounds(train)
    assert (low, high) == pytest.approx((3 - 3 * np.sqrt(2), 3 + 3 * np.sqrt(2)))  # -1.243, 7.243
    # 7.3 and -1.3 lie outside (with the sample std, ddof=1, the bound is 7.743: 7.3 inside).
    test = np.array([7.2, 7.3, -1.2, -1.3, 3.0])
    assert three_sigma_predict(train, test).tolist() == [False, True, False, True, False]
    # truth: the first four are anomalous -> TP 2, FN 1 (7.2), FP 0 (-1.2 is predicted
    # nominal), so precision 1, recall 2/3, F1 0.8.
    truth = np.array([True, True, False, True, False])
    assert anomaly_metrics(truth, test, train).f1 == pytest.approx(0.8)


def test_ocsvm_detector_is_scale_invariant_and_separates_an_offset_class():
    rng = np.random.default_rng(0)
    nominal = rng.normal(size=(40, 8)) + 5 * np.eye(8)[0]
    other = rng.normal(size=(40, 8)) + 5 * np.eye(8)[1]
    z_train, y_train = np.r_[nominal[:20], other[:20]], np.repeat([0, 1], 20)
    z_test, y_test = np.r_[nominal[20:], other[20:]], np.repeat([0, 1], 20)
    result = detect_anomalies(z_train, y_train, z_test, y_test, nominal=0)
    assert result.auroc > 0.95
    assert result.is_anomalous.tolist() == (y_test == 1).tolist()
    # Rows are L2-normalised: rescaling any representation changes no score.
    scale = rng.uniform(0.1, 10, size=(len(z_test), 1))
    rescaled = detect_anomalies(z_train * 3, y_train, z_test * scale, y_test, nominal=0)
    np.testing.assert_allclose(rescaled.scores, result.scores, rtol=1e-6, atol=1e-9)


# --- classification ------------------------------------------------------------------------


@pytest.mark.parametrize("n_per_class,n_classes,path", [
    (4, 3, "hard_margin"),    # 12 // 3 = 4 < 5 per class
    (15, 3, "hard_margin"),   # 45 < 50 in all
    (5, 10, "grid"),          # 50 // 10 = 5, 50 in all: the first size to get the grid
    (20, 3, "grid"),
])
def test_svm_protocol_path(n_per_class, n_classes, path):
    z, y = _blobs(n_per_class, n_classes, 12, spread=6.0, seed=0)
    svm, info = fit_svm(z, y)
    assert info["path"] == path
    assert info["n_fit"] == len(y)
    if path == "hard_margin":
        assert info["C"] == np.inf and svm.C == np.inf
    else:
        assert info["C"] in C_GRID


def test_svm_subsamples_large_training_sets_stratified(monkeypatch):
    monkeypatch.setattr(classify_mod, "MAX_SAMPLES", 60)
    z, y = _blobs(40, 3, 6, spread=6.0, seed=0)  # 120 > 60
    svm, info = fit_svm(z, y)
    assert info == {"path": "grid", "C": svm.C, "n_fit": 60, "unconverged_C": [],
                    "failed_C": {}}
    assert svm.shape_fit_ == (60, 6)  # the best C was refit on the subsample


@pytest.mark.parametrize("kernel", classify_mod.KERNELS)
@pytest.mark.parametrize("seed,spread", [(0, 0.5), (1, 1.0), (2, 2.0), (3, 0.2)])
def test_grid_search_chooses_what_gridsearchcv_chooses(seed, spread, kernel):
    """The hand-written grid (parallel folds, convergence recorded) is GridSearchCV's on
    sklearn's own RBF SVC, whichever way the kernel reaches libsvm."""
    from sklearn.model_selection import GridSearchCV

    z, y = _blobs(12, 4, 8, spread=spread, seed=seed)
    ref = GridSearchCV(classify_mod._svc(kernel="libsvm"), {"C": list(C_GRID)}, cv=5).fit(z, y)
    best, means, unconverged, failed = classify_mod.grid_search_c(z, y, n_jobs=2,
                                                                   kernel=kernel)
    assert best == ref.best_params_["C"]
    np.testing.assert_allclose(means, ref.cv_results_["mean_test_score"])
    assert unconverged == [] and failed == {}


@pytest.mark.parametrize("C", [0.01, 1.0, 100.0])
def test_precomputed_kernel_svm_is_sklearns_rbf_svm(C):
    """The same SVM problem as SVC(kernel="rbf", gamma="scale"): the same gamma, support
    vectors, predictions, and decision values up to libsvm's tolerance."""
    from sklearn.svm import SVC

    z, y = _blobs(40, 3, 20, spread=1.5, seed=0)  # overlapping: a soft margin matters
    zt, yt = _blobs(30, 3, 20, spread=1.5, seed=1)
    ref = SVC(C=C, kernel="rbf", gamma="scale").fit(z, y)
    ours = classify_mod.PrecomputedRBFSVC(C=C).fit(z, y)
    assert ours.gamma_ == pytest.approx(ref._gamma, rel=1e-12)
    np.testing.assert_array_equal(ours.svc_.support_, ref.support_)
    np.testing.assert_array_equal(ours.predict(zt), ref.predict(zt))
    np.testing.assert_allclose(ours.svc_.decision_function(ours.kernel(zt)),
                               ref.decision_function(zt), atol=1e-4)
    assert ours.score(zt, yt) == ref.score(zt, yt)
    assert ours.shape_fit_ == ref.shape_fit_ and ours.C == C
    # predicting in chunks is predicting at once
    np.testing.assert_array_equal(ours.predict(zt, chunk=7), ours.predict(zt))
    assert ours.predict(zt[:0]).shape == (0,)


def test_precomputed_distances_survive_features_far_from_zero():
    """|a|^2 + |b|^2 - 2ab cancels catastrophically on features near 1e8 (sensor counts,
    timestamps: unshifted, float64 loses the distances of unit-scale differences there);
    the shift by the column means keeps them exact, and identical rows at distance 0."""
    from scipy.spatial.distance import cdist

    z, y = _blobs(30, 3, 6, spread=3.0, seed=0)
    zt, _ = _blobs(10, 3, 6, spread=3.0, seed=1)
    far = 1e8 + np.arange(6) * 1e7
    d2 = classify_mod.sq_distances(zt + far, z + far)
    np.testing.assert_allclose(d2, cdist(zt, z, "sqeuclidean"), rtol=1e-6, atol=1e-6)
    same = classify_mod.sq_distances(z, z)
    assert same.min() >= 0.0 and np.abs(np.diag(same)).max() < 1e-9


def test_unknown_svm_kernel_is_refused_before_training():
    from src.run.config_checks import ConfigError, check_config

    with pytest.raises(ConfigError, match="eval.svm_kernel='rbf2': expected one of "
                                          "precomputed, libsvm"):
        check_config(compose_cfg(["model=tsrep", "eval.svm_kernel=rbf2"]))
    check_config(compose_cfg(["model=tsrep", "eval.svm_kernel=libsvm"]))
    with pytest.raises(ValueError, match="eval.svm_kernel='rbf2'"):
        fit_svm(*_blobs(20, 3, 4, spread=3.0, seed=0), kernel="rbf2")


def test_svm_fit_stopped_at_max_iter_is_recorded_not_hidden():
    """C = inf on points that no margin separates (identical rows, different labels) stops
    at max_iter; the info names that C, and the scoring writes it to metric_notes."""
    z, y = _blobs(20, 3, 5, spread=4.0, seed=0)
    z[::2] = z[0]  # 30 identical points of all three classes
    svm, info = fit_svm(z, y, max_iter=2000)
    assert info["path"] == "grid" and float(np.inf) in info["unconverged_C"]
    assert info["C"] != np.inf  # the unconverged fit is not the grid's best
    few = np.r_[0:4, 20:24, 40:44]  # 12 series, 4 per class: the hard-margin path
    assert sorted(set(y[few])) == [0, 1, 2]
    svm, info = fit_svm(z[few], y[few], max_iter=5)
    assert info == {"path": "hard_margin", "C": np.inf, "n_fit": 12,
                    "unconverged_C": [np.inf], "failed_C": {}}
    notes: dict = {}
    evaluate_representations(z, y, z, y, ["a", "b", "c"],
                             {"nominal_class": None, "classify": True, "cv10": False}, seed=0,
                             notes=notes, svm_max_iter=2000)
    assert "max_iter=2000" in notes["classify/acc"] and "inf" in notes["classify/acc"]


def test_classify_accuracy_and_cv10_on_separable_and_on_random_labels():
    z, y = _blobs(30, 3, 12, spread=8.0, seed=0)
    idx = np.random.default_rng(0).permutation(len(y))
    tr, te = idx[:60], idx[60:]
    r = classify(z[tr], y[tr], z[te], y[te], cv10=True)
    assert r.acc == 1.0 and r.cv10_acc == 1.0
    assert set(r.metrics()) == {"classify/acc", "classify/cv10_acc"}
    noise = np.random.default_rng(1).normal(size=z.shape)
    r = classify(noise[tr], y[tr], noise[te], y[te], cv10=False)
    assert r.acc < 0.7 and r.cv10_acc is None and set(r.metrics()) == {"classify/acc"}


# --- every task together -------------------------------------------------------------------


def test_evaluate_representations_gives_every_key_and_figures_deterministically(tmp_path):
    z, y = _blobs(20, 3, 10, spread=8.0, seed=0)
    idx = np.random.default_rng(0).permutation(len(y))
    tr, te = idx[:36], idx[36:]
    runs = [evaluate_representations(z[tr], y[tr], z[te], y[te], ["a", "b", "c"], EVAL_ALL,
                                     seed=0, out_dir=tmp_path / str(i)) for i in range(2)]
    assert runs[0] == runs[1]
    assert set(runs[0]) == {f"{p}/{k}" for p in ("cluster", "cluster_test")
                            for k in ("nmi", "silhouette", "dbi")} | {
        "anomaly/f1", "anomaly/auroc", "anomaly/fpr95", "classify/acc", "classify/cv10_acc"}
    assert runs[0]["classify/acc"] == 1.0 and runs[0]["anomaly/auroc"] > 0.95
    for name in ("tsne.png", "anomaly_roc.png", "confusion_matrix.png"):
        assert (tmp_path / "0" / name).read_bytes()[:4] == b"\x89PNG"
    no_plots = evaluate_representations(z[tr], y[tr], z[te], y[te], ["a", "b", "c"], EVAL_ALL,
                                        seed=0, out_dir=tmp_path / "np", plots=False)
    assert no_plots == runs[0] and not any((tmp_path / "np").glob("*.png"))
    off = evaluate_representations(z[tr], y[tr], z[te], y[te], ["a", "b", "c"],
                                   {"nominal_class": None, "classify": False, "cv10": False}, 0)
    assert set(off) == {k for k in runs[0] if k.startswith("cluster")}
    with pytest.raises(ValueError, match="no class named 'd'"):
        evaluate_representations(z[tr], y[tr], z[te], y[te], ["a", "b", "c"],
                                 {**EVAL_ALL, "nominal_class": "d"}, 0)


def test_cluster_dim_reduces_only_clusterability():
    z, y = _blobs(20, 2, 300, spread=10.0, seed=0)
    cfg = {"nominal_class": "a", "classify": True, "cv10": False}
    full = evaluate_representations(z[::2], y[::2], z[1::2], y[1::2], ["a", "b"], cfg, 0)
    small = evaluate_representations(z[::2], y[::2], z[1::2], y[1::2], ["a", "b"], cfg, 0,
                                     cluster_dim=5)
    assert small["cluster/nmi"] == pytest.approx(1.0)
    assert small["cluster/silhouette"] != pytest.approx(full["cluster/silhouette"])
    assert {k: v for k, v in small.items() if not k.startswith("cluster")} == {
        k: v for k, v in full.items() if not k.startswith("cluster")}


# --- src.evaluate on run folders ------------------------------------------------------------


def _featurizer_run(tmp_path, model: str, dataset: str = "basicmotions"):
    run = tmp_path / model
    (run / ".hydra").mkdir(parents=True)
    cfg = compose_cfg([f"model={model}", f"dataset={dataset}"])
    (run / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    (run / "metrics.json").write_text(json.dumps({"model": model, "steps": 0}))
    return run


ALL_KEYS = {f"{p}/{k}" for p in ("cluster", "cluster_test") for k in ("nmi", "silhouette", "dbi")
            } | {"anomaly/f1", "anomaly/auroc", "anomaly/fpr95", "classify/acc"}


def test_src_evaluate_cli_on_a_short_trained_run_adds_every_key_twice_identically(tmp_path,
                                                                                  capsys):
    from src.evaluate import evaluate_run
    from src.evaluate import main as evaluate_cli
    from src.train import train

    run = tmp_path / "tsrep"
    cfg = compose_cfg(["trainer.max_steps=5", "eval.after_train=false", f"paths.output_dir={run}",
                       "callbacks.clusterability.every_n_epochs=0", "model.bank.warmup_epochs=0",
                       "model.encoder.depth=3", "model.encoder.channels=16", "threads=1"])
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    train(cfg, run)
    trained = json.loads((run / "metrics.json").read_text())
    capsys.readouterr()
    evaluate_cli([f"run_dir={run}"])  # the command line's main, in this process
    metrics = json.loads((run / "metrics.json").read_text())
    assert json.loads(capsys.readouterr().out) == metrics
    for key, value in trained.items():  # merged, not replaced
        if not key.startswith("cluster/") and key != "eval_time_s":
            assert metrics[key] == value, key
    assert 0 < metrics["eval_time_s"] < 300
    assert metrics["cluster/nmi"] == pytest.approx(trained["cluster/nmi"])  # same protocol
    assert ALL_KEYS <= set(metrics) and "classify/cv10_acc" not in metrics  # cv10: false
    assert all(isinstance(metrics[k], float) for k in ALL_KEYS)
    for name in ("tsne.png", "anomaly_roc.png", "confusion_matrix.png"):
        assert (run / name).exists(), name
    assert (run / "tb" / "projector_config.pbtxt").exists()
    assert untimed(evaluate_run(run)) == untimed(metrics)  # a rerun: identical numbers

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb")).Reload()
    # cluster/* extend the training curves; the other numbers are one-point final/<key>
    # (the Time Series tab opens on the curves: src.run.scoring, src.run.loggers)
    tags = set(events.Tags()["scalars"])
    assert {k if k.startswith("cluster/") else "final/" + k for k in ALL_KEYS} <= tags
    assert not {k for k in ALL_KEYS if not k.startswith("cluster/")} & tags
    assert {"eval/tsne", "eval/anomaly_roc", "eval/confusion_matrix"} <= set(
        events.Tags()["images"])


def test_featurizer_run_reruns_identically(tmp_path):
    from src.evaluate import evaluate_run

    run = _featurizer_run(tmp_path, "raw")
    first = evaluate_run(run)
    assert ALL_KEYS <= set(first) and first["model"] == "raw"
    assert first["classify/acc"] >= 0.85  # measured 0.925
    assert untimed(evaluate_run(run)) == untimed(first)


def test_dtw_knn_run_is_classification_only(tmp_path):
    from src.evaluate import evaluate_run

    run = _featurizer_run(tmp_path, "dtw_knn")
    metrics = evaluate_run(run, cfg=OmegaConf.merge(
        OmegaConf.load(run / ".hydra" / "config.yaml"), {"dataset": {"eval": {"cv10": True}}}))
    assert set(metrics) == {"model", "steps", "classify/acc", "classify/cv10_acc", "eval_time_s"}
    assert metrics["classify/acc"] >= 0.8
    assert (run / "confusion_matrix.png").exists() and not (run / "tsne.png").exists()
    # eval.plots=false: the same scores, and no figure at all
    (run / "confusion_matrix.png").unlink()
    quiet = evaluate_run(run, cfg=OmegaConf.merge(
        OmegaConf.load(run / ".hydra" / "config.yaml"),
        {"dataset": {"eval": {"cv10": True}}, "eval": {"plots": False}}))
    assert untimed(quiet) == untimed(metrics) and not list(run.glob("*.png"))




@pytest.mark.parametrize("kernel", classify_mod.KERNELS)
def test_a_grid_c_that_cannot_be_fitted_is_skipped_and_the_rest_chosen(kernel):
    """C = inf fails (sklearn: dual coefficients not finite) in some folds: it is skipped
    with its reason, and the grid chooses among the rest what GridSearchCV chooses (its
    error_score=nan ranks the failing C last); classify() scores as GridSearchCV's model."""
    import warnings

    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.svm import SVC

    z, y = svm_near_pairs(1)
    zt, yt = svm_near_pairs(11)
    # (the failing C's reason below is sklearn's NOT_FINITE error: the data does its job; an
    # unbounded SVC(C=inf).fit of its own may not end, so the test makes none)
    best, means, _, failed = classify_mod.grid_search_c(z, y, kernel=kernel)
    assert list(failed) == [np.inf] and "in 2 of 5 folds" in failed[np.inf]
    assert np.isnan(means[-1]) and not np.isnan(means[:-1]).any()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = GridSearchCV(SVC(kernel="rbf", gamma="scale", max_iter=classify_mod.MAX_ITER),
                           {"C": list(C_GRID)}, cv=StratifiedKFold(5)).fit(z, y)
    assert best == ref.best_params_["C"]
    np.testing.assert_allclose(means[:-1], ref.cv_results_["mean_test_score"][:-1])
    result = classify(z, y, zt, yt, kernel=kernel)
    assert result.acc == ref.score(zt, yt) and result.info["C"] == best
    assert list(result.info["failed_C"]) == ["inf"]
    note = result.notes()["classify/acc"]
    assert note.startswith("SVM grid: C in [inf] skipped (C=inf: libsvm's solution is not "
                           "finite") and f"chosen among the rest: C {best}" in note
    assert "large values" not in note


def test_an_unfittable_hard_margin_is_one_clear_error():
    """Tiny data (the hard margin, C = inf only): no other C to choose, so a ValueError
    naming the hard margin and why, not sklearn's advice about large values."""
    z, y = svm_near_pairs(1, n=40)
    z[1::2] = z[::2] + 1e-4  # every point has a twin of the other class
    with pytest.raises(classify_mod.UnfittableC, match="the hard margin .C = inf"):
        fit_svm(z, y)


def test_every_grid_c_unfittable_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(classify_mod, "C_GRID", (np.inf,))
    z, y = svm_near_pairs(1)
    with pytest.raises(classify_mod.UnfittableC, match="no C of the SVM grid can be fitted"):
        fit_svm(z, y)
