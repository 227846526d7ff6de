"""The tuned comparison (src.experiments.tuned, src.tuned): one search's trials serve every
task because TPE's random start-up ignores the values it is told; each task's pick is the
best trial on its own validation metric (ties to the lowest trial, pruned trials never); a
pick's override line drops the search's keys and retrains to records that are matched back
to it; the table puts default and tuned test scores side by side from the records alone;
a tiny real search -> retrain -> table round trip through the command lines."""

from __future__ import annotations

import json
import math

import pytest

from src.experiments import tuned
from src.experiments.records import append_record
from tests.conftest import multirun

optuna = pytest.importorskip("optuna", minversion="5", reason="optuna >= 5 (pyproject.toml)")


def _trial(dataset: str, method: str, k: int, metrics: dict, extra: list[str] = ()) -> dict:
    overrides = [f"hparams_search={method}", f"dataset={dataset}", "threads=1",
                 "hparams.max_steps=500", "hparams.pruner=null", "results=tuned_search",
                 "results_root=/r", "trainer.max_steps=250", f"model.optimizer.lr=0.00{k + 1}",
                 *extra, f"hparams.trial={k}", "hparams.study='s'", "hparams.storage='x'",
                 "dataset.val_fraction=0.2"]
    return {"campaign": "tuned_search", "overrides": overrides, "seed": 0,
            "choices": {"model": method},
            "metrics": {"dataset": dataset, "model": method, "steps": 250,
                        "train_time_s": 10.0, "eval_time_s": 2.0, **metrics}}


def test_the_first_proposals_do_not_depend_on_the_values_told():
    """Why one search serves three objectives: below n_startup_trials (10) TPE samples at
    random from its seed, so studies told different values propose the same parameters."""
    d = optuna.distributions
    space = {"lr": d.FloatDistribution(1e-4, 1e-2, log=True),
             "steps": d.CategoricalDistribution([250, 500]), "depth": d.IntDistribution(1, 10)}
    proposed = []
    for told in (lambda k: k, lambda k: -k, lambda k: math.sin(k)):
        study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0),
                                    direction="maximize")
        params = []
        for k in range(6):
            trial = study.ask(space)
            params.append(trial.params)
            study.tell(trial, told(k))
        proposed.append(params)
    assert proposed[0] == proposed[1] == proposed[2]
    # and past the start-up the values do steer it (the check above is not vacuous)
    a = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0, n_startup_trials=2))
    b = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0, n_startup_trials=2))
    seen_a, seen_b = [], []
    for _ in range(8):
        ta, tb = a.ask(space), b.ask(space)
        seen_a.append(ta.params)
        seen_b.append(tb.params)
        a.tell(ta, ta.params["lr"])
        b.tell(tb, -tb.params["lr"])
    assert seen_a[:2] == seen_b[:2] and seen_a != seen_b


def test_each_task_picks_its_own_best_trial():
    trials = [
        _trial("d", "tsrep", 0, {"cluster_test/nmi": 0.5, "anomaly/auroc": 0.9, "classify/acc": 0.7}),
        _trial("d", "tsrep", 1, {"cluster_test/nmi": 0.8, "anomaly/auroc": 0.6, "classify/acc": 0.7}),
        _trial("d", "tsrep", 2, {"cluster_test/nmi": 0.9, "anomaly/auroc": 0.95,
                                 "classify/acc": 0.99, "pruned_at_step": 200}),  # never picked
        _trial("d", "tsrep", 3, {"cluster_test/nmi": float("nan"), "anomaly/auroc": 0.9,
                                 "classify/acc": 0.8}),
        _trial("d", "dtw_knn", 0, {"classify/acc": 0.6}),
    ]
    found = tuned.searches(trials)
    assert set(found) == {("d", "tsrep"), ("d", "dtw_knn")}
    picks = {p.task: p for p in tuned.pick_best(found["d", "tsrep"])}
    assert (picks["clusterability"].trial, picks["clusterability"].value) == (1, 0.8)
    assert picks["anomaly"].trial == 0  # 0.9 ties trial 3: the lower number
    assert picks["classification"].trial == 3
    line = picks["anomaly"].line
    assert line == ("model=tsrep", "dataset=d", "threads=1", "trainer.max_steps=250",
                    "model.optimizer.lr=0.001")  # no search key, results or seed
    assert [p.task for p in tuned.pick_best(found["d", "dtw_knn"])] == ["classification"]
    assert found["d", "tsrep"].cpu_s == 48.0 and found["d", "tsrep"].steps == 1000


def test_a_retrain_record_is_matched_to_its_pick_and_the_table_is_built(tmp_path):
    root = tmp_path / "results"
    for r in [_trial("d", "tsrep", 0, {"cluster_test/nmi": 0.5, "classify/acc": 0.9}),
              _trial("d", "tsrep", 1, {"cluster_test/nmi": 0.8, "classify/acc": 0.6})]:
        append_record(root / "tuned_search" / "runs.jsonl", r)
    campaign = tuned.load(root)
    picks = {p.task: p for p in campaign.picks("d")}
    assert picks["clusterability"].trial == 1 and picks["classification"].trial == 0
    # the retrain command carries the line, the seeds and the campaign
    cmd = tuned.retrain_command(picks["clusterability"], tmp_path / "out", root, seeds=2)
    assert cmd[:3] == ["-m", "src.train", "-m"] and "seed=0,1" in cmd and "results=tuned" in cmd
    for seed, nmi in ((0, 0.7), (1, 0.9)):  # what the retrain's jobs record
        append_record(root / "tuned" / "runs.jsonl", {
            "campaign": "tuned", "seed": seed, "choices": {"model": "tsrep"},
            "overrides": [*picks["clusterability"].line, f"seed={seed}", "results=tuned",
                          f"results_root={root}", "eval.plots=false"],
            "metrics": {"dataset": "d", "model": "tsrep", "cluster_test/nmi": nmi,
                        "classify/acc": 0.5, "train_time_s": 30.0, "eval_time_s": 0.0}})
    for seed, nmi in ((0, 0.4), (1, 0.6)):  # the default settings
        append_record(root / "methods" / "runs.jsonl", {
            "campaign": "methods", "seed": seed, "choices": {"model": "tsrep"},
            "overrides": ["model=tsrep", "experiment=paper_anomaly", "dataset=d", f"seed={seed}"],
            "metrics": {"dataset": "d", "model": "tsrep", "cluster_test/nmi": nmi,
                        "classify/acc": 0.8}})
    append_record(root / "methods" / "runs.jsonl", {  # another configuration: not a default
        "campaign": "methods", "seed": 0, "choices": {"model": "tsrep"},
        "overrides": ["model=tsrep", "dataset=d", "seed=0", "dataset.problems=[lp1]"],
        "metrics": {"dataset": "d", "model": "tsrep", "cluster_test/nmi": 0.0}})
    campaign = tuned.load(root)
    assert len(campaign.retrained(picks["clusterability"])) == 2
    assert campaign.retrained(picks["classification"]) == []  # another line
    lines = tuned.table(campaign, "d")
    assert lines[0].startswith("| method | cluster_test/nmi default | cluster_test/nmi tuned |")
    row = next(line for line in lines if line.startswith("| tsrep |")).strip("| ").split(" | ")
    assert row[1] == "0.500 ± 0.141 (n=2)" and row[2] == "**0.800 ± 0.141** (n=2)"
    assert row[3] == "0.800 ± 0.000 (n=2)" and row[4] == "-"  # classification not retrained
    assert row[5:9] == ["2", "500", "0.4", "1.0"]  # trials, steps, search min, retrain min
    picks_lines = tuned.picks_table(campaign, "d")
    assert picks_lines[2:] == ["| tsrep | clusterability | 1 | 0.8000 | 1 of 2 | 2 |",
                               "| tsrep | classification | 0 | 0.9000 | 1 of 2 | 0 |"]
    with pytest.raises(SystemExit, match="no search of dataset nope"):
        tuned.table_lines(["--dataset", "nope", "--results", str(root)])


def test_search_retrain_table_round_trip(tmp_path, capsys):
    """A real 2-trial search recorded in tuned_search, `src.tuned retrain` (2 seeds), and a
    table whose tuned cell is the retrains' mean test score."""
    root, out = tmp_path / "results", tmp_path / "out"
    multirun(["hparams_search=tsrep", "dataset=basicmotions", "debug=tiny",
              "model/encoder=tiny_cnn", "hparams.max_steps=2", "hydra.sweeper.n_trials=2",
              "hparams.pruner=null", "results=tuned_search", f"results_root={root}",
              f"hydra.sweep.dir={tmp_path / 'search'}"])
    # the search's own best line is a configuration, not another record of its campaign
    best_line = (tmp_path / "search" / "best_overrides.txt").read_text().split()
    assert best_line[0] == "model=tsrep" and not any(o.startswith("results") for o in best_line)
    from src import tuned as cli

    cli.main(["retrain", "--results", str(root), "--outputs", str(out), "--seeds", "2"])
    campaign = tuned.load(root)
    picks = campaign.picks("basicmotions")
    assert {p.task for p in picks} == {"clusterability", "anomaly", "classification"}
    runs = {p.task: campaign.retrained(p) for p in picks}
    assert all(len(r) == 2 for r in runs.values())
    assert all(r["metrics"]["n_test"] == 40 for rs in runs.values() for r in rs)  # test, not val
    acc = sum(r["metrics"]["classify/acc"] for r in runs["classification"]) / 2
    row = next(x for x in tuned.table(campaign, "basicmotions") if x.startswith("| tsrep |"))
    assert f"{acc:.3f}" in row.strip("| ").split(" | ")[6]
    cli.main(["plan", "--results", str(root), "--seeds", "2"])  # nothing left
    assert "0 retrains left" in capsys.readouterr().out
    assert json.loads((root / "tuned" / "runs.jsonl").read_text().splitlines()[0])["campaign"] \
        == "tuned"


def test_a_default_row_falls_back_to_the_classification_campaigns_defaults(tmp_path):
    """BorealTC's `methods` runs scored the train set only: a task none of them scored takes
    the default settings' runs of `tuned_defaults`, else of `classification` (TS-Rep:
    tsrep_l100, never the L = 512 variant); a task they did score keeps them."""
    root = tmp_path / "results"
    append_record(root / "tuned_search" / "runs.jsonl",
                  _trial("d", "tsrep", 0, {"cluster_test/nmi": 0.5, "classify/acc": 0.9}))
    append_record(root / "methods" / "runs.jsonl", {
        "campaign": "methods", "seed": 0, "choices": {"model": "tsrep"},
        "overrides": ["model=tsrep", "experiment=paper_clustering", "dataset=d", "seed=0"],
        "metrics": {"dataset": "d", "model": "tsrep", "cluster/nmi": 0.3,
                    "classify/acc": 0.6}})
    for choice, acc, nmi in (("tsrep_l100", 0.7, 0.4), ("tsrep_l512", 0.99, 0.99)):
        append_record(root / "classification" / "runs.jsonl", {
            "campaign": "classification", "seed": 0,
            "choices": {"model": "tsrep", "classification": choice},
            "overrides": [f"classification={choice}", "experiment=paper_classification",
                          "dataset=d", "seed=0"],
            "metrics": {"dataset": "d", "model": "tsrep", "cluster_test/nmi": nmi,
                        "classify/acc": acc}})
    campaign = tuned.load(root)
    [nmi_run] = tuned.default_runs(campaign, "d", "tsrep", "cluster_test/nmi")
    assert nmi_run["campaign"] == "classification" and nmi_run["metrics"]["cluster_test/nmi"] == 0.4
    [acc_run] = tuned.default_runs(campaign, "d", "tsrep", "classify/acc")
    assert acc_run["campaign"] == "methods"  # methods scored it: no fallback
    assert tuned.default_runs(campaign, "d", "tloss", "cluster_test/nmi") == []
    row = next(x for x in tuned.table(campaign, "d") if x.startswith("| tsrep |"))
    assert row.strip("| ").split(" | ")[1:4:2] == ["0.400 (n=1)", "0.600 (n=1)"]
    # default settings scored on test for this comparison come before classification's
    append_record(root / "tuned_defaults" / "runs.jsonl", {
        "campaign": "tuned_defaults", "seed": 0, "choices": {"model": "tsrep"},
        "overrides": ["model=tsrep", "dataset=d", "seed=0", "results=tuned_defaults"],
        "metrics": {"dataset": "d", "model": "tsrep", "cluster_test/nmi": 0.45}})
    [nmi_run] = tuned.default_runs(tuned.load(root), "d", "tsrep", "cluster_test/nmi")
    assert nmi_run["campaign"] == "tuned_defaults"
