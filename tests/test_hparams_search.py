"""Hyperparameter search (src.experiments.search, conf/hparams_search/): the validation split is
stratified, seeded, disjoint from the rest of train, and replaces the test set so that a
search never sees it; a tiny real 2-trial Optuna sweep writes the best files, retrains the
best line on test, and src.experiments.report reads the folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from src.data.series import DataError, SeriesSet, Splits
from src.data.val_split import validation_split, with_validation
from src.experiments import search
from src.run.build import build_datamodule
from tests.conftest import CONF, compose_cfg, multirun

pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="hydra-optuna-sweeper")

METHODS = ["tsrep", "tloss", "ts2vec", "tstcc", "incr_vae", "minirocket", "dtw_knn"]
TINY = ["debug=tiny", "model.encoder.depth=1", "model.encoder.channels=4",
        "model.encoder.reduced_size=4"]
MARK = 1.0e6  # the value of every series of the fake test split


def _set(labels: list[int], value: float = 0.0, source: str = "train") -> SeriesSet:
    rng = np.random.default_rng(len(labels))
    series = [rng.normal(value, 1.0, size=(12, 2)) for _ in labels]
    return SeriesSet(series, np.array(labels), ["a", "b", "c"], source,
                     names=[f"{source}{i}" for i in range(len(labels))])


def fake_loader() -> Splits:
    """A loader (as conf/dataset's `loader`) whose test series all hold MARK."""
    labels = [0] * 10 + [1] * 20 + [2] * 6
    return Splits(_set(labels), _set([0, 1, 2] * 4, MARK, "test"))


def test_validation_split_is_stratified_seeded_and_disjoint():
    splits = fake_loader()
    a = validation_split(splits, 0.25, seed=0)
    val_names, rest_names = a.test.names, a.train.names
    assert not set(val_names) & set(rest_names)
    assert sorted(val_names + rest_names) == sorted(splits.train.names)  # nothing lost
    assert np.bincount(a.test.labels).tolist() == [2, 5, 2]  # round(0.25 * n) per class
    assert a.test.class_names == splits.train.class_names
    assert validation_split(splits, 0.25, seed=0).test.names == val_names  # seeded
    assert validation_split(splits, 0.25, seed=1).test.names != val_names
    assert all(not name.startswith("test") for name in val_names)
    with pytest.raises(DataError, match="val_fraction=1.5"):
        validation_split(splits, 1.5, seed=0)
    assert with_validation(fake_loader, None) is fake_loader


def test_a_search_datamodule_never_sees_the_test_set():
    cfg = compose_cfg(["hparams_search=tsrep", *TINY])
    assert cfg.dataset.val_fraction == 0.2 and cfg.hparams.search
    cfg.dataset.loader = OmegaConf.create({"_target_": f"{__name__}.fake_loader",
                                           "_partial_": True})
    cfg.dataset.eval.nominal_class = None
    dm = build_datamodule(cfg)
    assert len(dm.train_set) == 29 and len(dm.test_set) == 7  # 36 train series, none of test
    assert dm.test_set.names is not None and all(n.startswith("train") for n in dm.test_set.names)
    assert max(float(np.abs(s).max()) for s in dm.test_set.series) < 100  # no MARK anywhere
    # without val_fraction the same loader's test split is the evaluation set
    cfg.dataset.val_fraction = None
    assert len(build_datamodule(cfg).test_set) == 12


def test_check_search_refuses_what_would_read_test_or_cannot_be_scored(tmp_path):
    base = compose_cfg(["hparams_search=tsrep", "dataset=basicmotions"])
    search.check_search(base, tmp_path)  # the defaults pass
    plain = base.copy()
    plain.hparams.search = False
    plain.dataset.val_fraction = None
    search.check_search(plain, tmp_path)  # not a search: nothing checked
    cases = {
        "dataset.val_fraction": (None, "would score it on the test set"),
        "hparams.objective": ("classify/cv10_acc", "not a metric of this run"),
        "hparams.direction": ("up", "maximize or minimize"),
        "model.name": ("tloss", "search space of model tsrep"),
    }
    for key, (value, message) in cases.items():
        cfg = base.copy()
        OmegaConf.update(cfg, key, value)
        with pytest.raises(search.SearchError, match=message):
            search.check_search(cfg, tmp_path)
    cfg = base.copy()
    cfg.hparams.objective = "cluster_test/dbi"
    with pytest.raises(search.SearchError, match="lower is better"):
        search.check_search(cfg, tmp_path)
    cfg.hparams.direction = "minimize"
    search.check_search(cfg, tmp_path)


def test_every_method_has_a_search_space_with_the_same_budget():
    from hydra import compose, initialize_config_dir

    budgets = set()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for method in METHODS:
            full = compose("config", [f"hparams_search={method}"], return_hydra_config=True)
            assert full.model.name == method and full.hparams.method == method
            assert full.hydra.sweeper._target_.endswith("OptunaSweeper")
            assert len(full.hydra.sweeper.params) >= 1
            assert full.hydra.sweeper.sampler.seed == full.seed
            assert full.hydra.callbacks.search._target_ == "src.experiments.search.SearchCallback"
            budgets.add(full.hydra.sweeper.n_trials)
            search.check_search(full, Path("/nonexistent"))  # objective and direction fit
    assert budgets == {20}


def test_two_trial_search_writes_the_best_files_retrains_and_reports(tmp_path, capsys,
                                                                      one_thread):
    sweep = tmp_path / "search"
    multirun(["hparams_search=tsrep", "dataset=basicmotions", "hydra.sweeper.n_trials=2",
              "hparams.final=true", f"hydra.sweep.dir={sweep}", *TINY])
    trials = {p.name: json.loads((p / "metrics.json").read_text())
              for p in sorted(sweep.glob("trial*"))}
    assert list(trials) == ["trial0", "trial1"]
    for m in trials.values():  # 40 train series of BasicMotions: 8 validation, 32 trained on
        assert (m["n_train"], m["n_test"]) == (32, 8)
    values = {k: m["cluster_test/nmi"] for k, m in trials.items()}
    best_name = max(values, key=lambda k: (values[k], -int(k[5:])))

    best = yaml.safe_load((sweep / "best_config.yaml").read_text())
    assert best["value"] == values[best_name] and best["folder"].endswith(best_name)
    assert best["objective"] == "cluster_test/nmi" and best["direction"] == "maximize"
    optuna = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert optuna["best_value"] == pytest.approx(best["value"])
    assert set(optuna["best_params"]) == set(best["params"])

    line = (sweep / "best_overrides.txt").read_text().split()
    assert line[0] == "model=tsrep" and "dataset=basicmotions" in line
    assert "debug=tiny" in line  # the trials' own overrides are kept
    assert not any(o.startswith(("hparams", "hydra.", "dataset.val_")) for o in line)
    for key, value in best["params"].items():
        assert f"{key}={value}" in line
    saved = OmegaConf.load(sweep / best_name / "run_config.yaml")
    assert saved.model.optimizer.lr == best["params"]["model.optimizer.lr"]

    # the final retrain: the line on all 40 train series, scored on the 40 test series
    final = json.loads((sweep / "best_final" / "metrics.json").read_text())
    assert (final["n_train"], final["n_test"]) == (40, 40)
    assert best["final"]["cluster_test/nmi"] == final["cluster_test/nmi"]
    out = capsys.readouterr().out
    assert "search: best trial" in out and "final retrain (test set)" in out

    from src.experiments.search_report import REPORT_MD, is_search_folder, search_report

    assert is_search_folder(sweep) and not is_search_folder(tmp_path)
    md = search_report(sweep)
    assert md.count("| trial | cluster_test/nmi |") == 1 and f"**{best_name}**" in md
    for name in (REPORT_MD, "search_report.csv", "search_objective.png", "search_params.png"):
        assert (sweep / name).is_file()
    (sweep / REPORT_MD).unlink()
    from src.experiments.report import main as report_main

    report_main([str(sweep)])  # python -m src.report <search folder> dispatches here
    assert "**Best: trial" in capsys.readouterr().out and (sweep / REPORT_MD).is_file()
