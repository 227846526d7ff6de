"""Hyperparameter search (src.experiments.search, src.experiments.optuna_sweeper,
src.callbacks.pruning, conf/hparams_search/): the validation split is stratified, seeded,
disjoint from the rest of train, and replaces the test set so that a search never sees it;
every method's space holds its own knobs under one budget; a tiny real 2-trial search writes
the best files into a study Optuna's own load_study opens, retrains the best line on test,
and src.experiments.report reads the folder; a search killed by SIGKILL mid-trial resumes
with its finished trials kept and the killed one asked again; a trial whose reported values
are bad is pruned and told PRUNED."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from src.callbacks.pruning import PRUNED_KEY, OptunaPruning
from src.data.series import DataError, SeriesSet, Splits
from src.data.val_split import validation_split, with_validation
from src.experiments import search
from src.experiments.optuna_sweeper import StudySweeper, default_storage, parse_space
from src.run.build import build_datamodule
from tests.conftest import CONF, REPO, compose_cfg, multirun, train_cli

optuna = pytest.importorskip("optuna", minversion="5", reason="optuna >= 5 (pyproject.toml)")

METHODS = ["tsrep", "tloss", "ts2vec", "tstcc", "incr_vae", "minirocket", "dtw_knn"]
LEARNED = ["tsrep", "tloss", "ts2vec", "tstcc", "incr_vae"]
# each method's own knobs, which its search space must hold (issue 36)
KNOBS = {"tsrep": ["model.encoder.depth", "model.encoder.channels", "model.bank.warmup_steps"],
         "tloss": ["model.encoder.depth", "model.encoder.channels"],
         "ts2vec": ["model.encoder.depth", "model.encoder.hidden_dim"],
         "tstcc": ["model.encoder.kernel_size", "model.encoder.out_dim"],
         "incr_vae": ["model.encoder.num_layers", "model.encoder.hidden_size"],
         "minirocket": ["model.featurizer.n_kernels"], "dtw_knn": ["model.featurizer.window"]}
# the tiny encoder fixed on the command line (a fixed override takes a key out of the space);
# hparams.max_steps caps the steps choice: 4 steps a trial
TINY = ["debug=tiny", "model/encoder=tiny_cnn", "model.encoder.depth=1",
        "model.encoder.channels=4", "hparams.max_steps=4"]
MARK = 1.0e6  # the value of every series of the fake test split


def _set(labels: list[int], value: float = 0.0, source: str = "train") -> SeriesSet:
    rng = np.random.default_rng(len(labels))
    series = [rng.normal(value, 1.0, size=(12, 2)) for _ in labels]
    return SeriesSet(series, np.array(labels), ["a", "b", "c"], source,
                     names=[f"{source}{i}" for i in range(len(labels))])


def fake_loader(**_: object) -> Splits:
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


def _space(method: str):
    """(config with the hydra node, Optuna distributions, fixed overrides) of a method."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        full = compose("config", [f"hparams_search={method}"], return_hydra_config=True)
    sweeper = full.hydra.sweeper
    params = OmegaConf.to_container(sweeper.params)
    space, fixed = parse_space(params, [], OverridesParser.create(), sweeper.max_steps)
    return full, space, fixed


def test_every_method_has_its_knobs_and_the_same_budget():
    budgets, caps, steps = set(), set(), set()
    for method in METHODS:
        full, space, fixed = _space(method)
        assert full.model.name == method and full.hparams.method == method
        assert full.hydra.sweeper._target_ == \
            "hydra_plugins.tsrep_optuna_sweeper.TSRepOptunaSweeper"
        assert full.hydra.sweeper.sampler.seed == full.seed
        assert full.hydra.callbacks.search._target_ == "src.experiments.search.SearchCallback"
        assert set(KNOBS[method]) <= set(space), method
        # a plain value is fixed for every trial: DTW's band needs aeon's engine
        assert fixed == (["model.featurizer.engine=aeon"] if method == "dtw_knn" else [])
        budgets.add(full.hydra.sweeper.n_trials)
        if method in LEARNED:  # the training budget: one capped choice for all
            caps.add(full.hydra.sweeper.max_steps)
            steps.add(tuple(space["trainer.max_steps"].choices))
        else:
            assert "trainer.max_steps" not in space  # nothing to train
        search.check_search(full, Path("/nonexistent"))  # objective and direction fit
    assert budgets == {20} and caps == {2000} and steps == {(250, 500, 1000, 2000)}
    # TS-Rep's NN positive starts before the shortest trial ends, in every trial
    _, space, _ = _space("tsrep")
    assert "model.bank.warmup_epochs" not in space
    assert max(space["model.bank.warmup_steps"].choices) < min(space["trainer.max_steps"].choices)


@pytest.mark.parametrize("method", ["minirocket", "dtw_knn"])
def test_every_choice_of_a_featurizer_space_builds(method):
    """Each combination of a featurizer's choices (with the space's fixed values) builds its
    model: the dtw_knn space once asked for a band of the numba engine, which computes full
    DTW only, and every trial of the search failed."""
    import itertools

    from hydra.utils import instantiate

    full, space, _ = _space(method)
    params = OmegaConf.to_container(full.hydra.sweeper.params)
    fixed = {k: v for k, v in params.items() if v is not None and "(" not in str(v)}
    keys = sorted(space)
    for values in itertools.product(*(space[k].choices for k in keys)):
        cfg = compose_cfg([f"model={method}", *(f"{k}={v}" for k, v in fixed.items()),
                           *(f"{k}={v}" for k, v in zip(keys, values, strict=True))])
        instantiate(cfg.model.featurizer)


def test_search_space_syntax_and_the_steps_cap():
    from hydra.core.override_parser.overrides_parser import OverridesParser

    d = optuna.distributions
    params = {"a": "choice(1, 2, 5)", "lr": "tag(log, interval(1e-4, 1e-2))",
              "n": "int(interval(0, 100))", "r": "range(2, 10, 2)", "x": "interval(0.0, 1.0)",
              "trainer.max_steps": "choice(250, 500, 1000, 2000)", "gone": None, "b": "3",
              "model": {"bank": {"p": "interval(0.3, 0.9)"}}}
    space, fixed = parse_space(params, ["x=0.5", "c=choice(a, b)"], OverridesParser.create(), 600)
    assert space == {"a": d.CategoricalDistribution([1, 2, 5]),
                     "lr": d.FloatDistribution(1e-4, 1e-2, log=True),
                     "n": d.IntDistribution(0, 100), "r": d.IntDistribution(2, 8, step=2),
                     "trainer.max_steps": d.CategoricalDistribution([250, 500, 600]),
                     "model.bank.p": d.FloatDistribution(0.3, 0.9),
                     "c": d.CategoricalDistribution(["a", "b"])}
    assert fixed == ["b=3", "x=0.5"]  # the command line fixes a swept key; null drops one


def _study(sweep: Path):
    return optuna.load_study(study_name=str(sweep.resolve()), storage=default_storage(sweep))


def test_two_trial_search_writes_the_best_files_retrains_and_reports(tmp_path, capsys,
                                                                      one_thread):
    sweep = tmp_path / "search"
    multirun(["hparams_search=tsrep", "dataset=basicmotions", "hydra.sweeper.n_trials=2",
              "hparams.final=true", f"hydra.sweep.dir={sweep}", *TINY])
    trials = {p.name: json.loads((p / "metrics.json").read_text())
              for p in sorted(sweep.glob("trial*"))}
    assert list(trials) == ["trial0", "trial1"]
    for m in trials.values():  # 40 train series of BasicMotions: 8 validation, 32 trained on
        assert (m["n_train"], m["n_test"]) == (32, 8) and m["steps"] == 4
    values = {k: m["cluster_test/nmi"] for k, m in trials.items()}
    best_name = max(values, key=lambda k: (values[k], -int(k[5:])))

    best = yaml.safe_load((sweep / "best_config.yaml").read_text())
    assert best["value"] == values[best_name] and best["folder"].endswith(best_name)
    assert best["objective"] == "cluster_test/nmi" and best["direction"] == "maximize"
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert results["best_value"] == pytest.approx(best["value"])
    assert set(results["best_params"]) == set(best["params"])
    assert results["trials"] == {"COMPLETE": 2}

    # the study, opened with Optuna's own API (as optuna-dashboard opens it)
    study = _study(sweep)
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert [t.value for t in study.trials] == [values["trial0"], values["trial1"]]
    assert study.best_value == best["value"] and study.direction.name == "MAXIMIZE"
    assert study.user_attrs["search"]["objective"] == "cluster_test/nmi"

    line = (sweep / "best_overrides.txt").read_text().split()
    assert line[0] == "model=tsrep" and "dataset=basicmotions" in line
    assert "debug=tiny" in line and "trainer.max_steps=4" in line  # capped at 4
    assert not any(o.startswith(("hparams", "hydra.", "dataset.val_")) for o in line)
    for key, value in best["params"].items():
        assert f"{key}={value}" in line
    saved = OmegaConf.load(sweep / best_name / "run_config.yaml")
    assert saved.model.optimizer.lr == best["params"]["model.optimizer.lr"]
    assert saved.hparams.trial == int(best_name[5:])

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

    # the same command again continues the study: 2 of 2 trials done, nothing trained
    mtime = (sweep / "trial0" / "metrics.json").stat().st_mtime_ns
    multirun(["hparams_search=tsrep", "dataset=basicmotions", "hydra.sweeper.n_trials=2",
              f"hydra.sweep.dir={sweep}", *TINY])
    assert "2 of 2 trials finished or running" in capsys.readouterr().out
    assert len(_study(sweep).trials) == 2
    assert (sweep / "trial0" / "metrics.json").stat().st_mtime_ns == mtime
    with pytest.raises(AssertionError, match="multirun failed"):  # another search, same folder
        multirun(["hparams_search=tsrep", "dataset=basicmotions", f"hydra.sweep.dir={sweep}",
                  "hparams.objective=cluster_test/silhouette", *TINY])
    assert "was started with another objective" in capsys.readouterr().err


# A pruner that prunes every report (NMI < 2), values every 5 steps, and a steps choice of
# 4 (no report before the end: the trial completes) or 30 (pruned at step 5): which trial
# is pruned follows from the seeded sampler only, not from float results.
PRUNE_ALL = ["~hparams.pruner", "+hparams.pruner={_target_:optuna.pruners.ThresholdPruner,lower:2.0}",
             "hparams.report_every_n_steps=5", "trainer.max_steps=choice(4,30)"]


def _search_cmd(sweep: Path, n_trials: int) -> list[str]:
    return [sys.executable, "-m", "src.train", "-m", "hparams_search=tsrep",
            "dataset=basicmotions", f"hydra.sweeper.n_trials={n_trials}",
            f"hydra.sweep.dir={sweep}", *TINY[:-1], "hparams.max_steps=30", *PRUNE_ALL]


def test_a_killed_pruned_search_resumes_with_its_finished_trials(tmp_path):
    """SIGKILL while a trial trains, after a first one has finished; the same command again
    keeps the finished trials (not retrained), fails the killed one and asks its
    parameters again, and ends with n_trials finished, the 30-step ones pruned."""
    sweep = tmp_path / "search"
    cmd = _search_cmd(sweep, 5)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    log = (tmp_path / "first.log").open("w")
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            done = [p.parent.name for p in sweep.glob("trial*/metrics.json")]
            running = [p.parent.name for p in sweep.glob("trial*/run_config.yaml")
                       if p.parent.name not in done]
            if done and running:
                break
            time.sleep(0.02)
        assert proc.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    before = {t.number: t for t in _study(sweep).trials}
    finished = {n: t for n, t in before.items() if t.state.is_finished()}
    killed = [n for n, t in before.items() if t.state.name == "RUNNING"]
    assert finished and len(killed) == 1 and 0 in finished
    mtimes = {n: (sweep / f"trial{n}" / "metrics.json").stat().st_mtime_ns for n in finished}

    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"trials {killed} were running when killed: asked again" in res.stdout
    after = {t.number: t for t in _study(sweep).trials}
    for n, t in finished.items():  # kept as they were, not retrained
        assert (after[n].state, after[n].value) == (t.state, t.value)
        assert (sweep / f"trial{n}" / "metrics.json").stat().st_mtime_ns == mtimes[n]
    assert after[killed[0]].state.name == "FAIL"
    retry = [t for t in after.values() if killed[0] in t.system_attrs.get("retry_history", [])]
    assert len(retry) == 1 and retry[0].params == before[killed[0]].params
    states = [t.state.name for n, t in sorted(after.items()) if n != killed[0]]
    assert len(states) == 5 and {"COMPLETE", "PRUNED"} == set(states)
    for n, t in after.items():
        if n == killed[0]:
            continue
        m = json.loads((sweep / f"trial{n}" / "metrics.json").read_text())
        if t.params["trainer.max_steps"] == 30:  # stopped cleanly at the first report
            assert t.state.name == "PRUNED" and m[PRUNED_KEY] == m["steps"] == 5
            assert list(t.intermediate_values) == [5]
        else:
            assert t.state.name == "COMPLETE" and m["steps"] == 4 and PRUNED_KEY not in m
    best = yaml.safe_load((sweep / "best_config.yaml").read_text())
    complete = [t for t in after.values() if t.state.name == "COMPLETE"]
    assert best["value"] == max(t.value for t in complete)
    assert best["pruned"] == states.count("PRUNED")


class _Trainer:
    """What OptunaPruning reads of a Lightning trainer."""

    def __init__(self, step: int, max_steps: int = 100):
        self.global_step, self.max_steps, self.should_stop = step, max_steps, False


def test_pruning_stops_a_trial_whose_reported_values_are_bad(tmp_path):
    from hydra.core.utils import JobReturn, JobStatus

    url = default_storage(tmp_path)
    study = optuna.create_study(study_name="s", storage=url, direction="maximize")
    for v in (0.8, 0.9):  # two finished trials whose NMI was 0.8, 0.9 at every step
        study.add_trial(optuna.create_trial(value=v, intermediate_values={5: v, 10: v}))
    pruner = optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=6)
    bad, good = study.ask(), study.ask()
    calls = {}
    for trial, value in ((bad, 0.1), (good, 0.95)):
        cb = OptunaPruning("cluster_test/nmi", 5, 0, url, "s", trial.number, pruner)
        cb.value = lambda trainer, module, v=value: v  # the fake objective
        trainer = _Trainer(5)
        cb.on_train_batch_end(trainer, None, None, None, 0)  # in the warm-up: reported only
        assert not trainer.should_stop and cb.final == {}
        trainer.global_step = 10
        cb.on_train_batch_end(trainer, None, None, None, 0)
        calls[trial.number] = (trainer.should_stop, cb.final)
    assert calls[bad.number] == (True, {PRUNED_KEY: 10})
    assert calls[good.number] == (False, {})
    frozen = {t.number: t for t in study.get_trials()}
    assert frozen[bad.number].intermediate_values == {5: 0.1, 10: 0.1}
    assert frozen[bad.number].user_attrs[PRUNED_KEY] == 10
    assert PRUNED_KEY not in frozen[good.number].user_attrs
    # the sweeper tells a job whose metrics.json says pruned PRUNED, the other COMPLETE
    sweeper = StudySweeper("maximize", 4)
    for trial, pruned in ((bad, 10), (good, None)):
        folder = tmp_path / f"trial{trial.number}"
        folder.mkdir()
        (folder / "metrics.json").write_text(json.dumps({PRUNED_KEY: pruned}))
        ret = JobReturn(status=JobStatus.COMPLETED,
                        hydra_cfg=OmegaConf.create({"hydra": {"runtime": {
                            "output_dir": str(folder)}}}))
        ret.return_value = 0.5
        sweeper.tell(study, trial, ret)
    states = {t.number: t.state.name for t in study.get_trials()}
    assert (states[bad.number], states[good.number]) == ("PRUNED", "COMPLETE")
    # outside a search trial the callback does nothing
    idle = OptunaPruning("cluster_test/nmi", 5, 0)
    trainer = _Trainer(10)
    idle.on_train_batch_end(trainer, None, None, None, 0)
    assert not idle.active and not trainer.should_stop


def test_a_pruned_trial_is_never_the_best(tmp_path):
    base = dict(folder=tmp_path, overrides=[], params={}, objective="cluster_test/nmi",
                direction="maximize", model_choice="tsrep")
    trials = [search.Trial(0, value=0.5, **base), search.Trial(1, value=0.9, pruned_at=10, **base)]
    assert search.best_trial(trials).number == 0 and not trials[1].complete


def test_two_workers_share_one_study(tmp_path):
    """Two processes running the same command pull trials from the one study: n_trials
    finished in all, each number once, its own folder, both workers used."""
    sweep = tmp_path / "search"
    cmd = [sys.executable, "-m", "src.train", "-m", "hparams_search=tsrep",
           "dataset=basicmotions", "hydra.sweeper.n_trials=6", f"hydra.sweep.dir={sweep}",
           *TINY[:-1], "hparams.max_steps=30", "hparams.pruner=null"]
    logs = [(tmp_path / f"worker{i}.log").open("w") for i in range(2)]
    procs = [subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
             for log in logs]
    assert [p.wait(timeout=300) for p in procs] == [0, 0], \
        "\n".join((tmp_path / f"worker{i}.log").read_text()[-2000:] for i in range(2))
    trials = _study(sweep).trials
    run = [t for t in trials if not t.user_attrs.get("over_budget")]
    assert [t.state.name for t in run] == ["COMPLETE"] * 6
    assert len({t.user_attrs["worker"] for t in run}) == 2
    for t in run:
        m = json.loads((sweep / f"trial{t.number}" / "metrics.json").read_text())
        assert m["cluster_test/nmi"] == t.value and m["steps"] == 30


def test_the_search_never_reads_the_test_set_end_to_end(tmp_path, one_thread):
    """The poisoned-test check on the sweeper: a real 1-trial search (pruning callback on) on
    the loader whose test series hold MARK trains on 29 series and is scored, reported and
    pruned on the 7 validation ones; the 12 test series never appear."""
    sweep = tmp_path / "search"
    multirun(["hparams_search=tsrep", "dataset=basicmotions", "hydra.sweeper.n_trials=1",
              f"hydra.sweep.dir={sweep}", "~dataset.loader",
              f"+dataset.loader={{_target_:{__name__}.fake_loader,_partial_:true}}",
              "dataset.eval.nominal_class=null", *TINY[:-1], "hparams.max_steps=6",
              "hparams.report_every_n_steps=2"])
    m = json.loads((sweep / "trial0" / "metrics.json").read_text())
    assert (m["n_train"], m["n_test"]) == (29, 7)
    trial = _study(sweep).trials[0]
    assert list(trial.intermediate_values) == [2, 4]  # reported on the validation split
    assert trial.value == m["cluster_test/nmi"]


def test_the_sweeper_is_registered_with_hydra_under_its_config_name():
    """conf/hparams_search/common.yaml names PLUGIN; no hydra_plugins folder exists, so
    register_plugin (SweepCallback.on_multirun_start calls it) gives Hydra the class."""
    import importlib

    from hydra.core.plugins import Plugins

    from src.experiments.optuna_sweeper import PLUGIN, StudySweeper, register_plugin

    cls = register_plugin()
    assert register_plugin() is cls  # once per process
    assert f"{cls.__module__}.{cls.__name__}" == PLUGIN and issubclass(cls, StudySweeper)
    assert Plugins.instance().class_name_to_class[PLUGIN] is cls
    assert getattr(importlib.import_module(cls.__module__), cls.__name__) is cls


def test_no_pruner_means_no_pruning(tmp_path):
    """hparams.pruner=null: the job's trial never prunes (optuna.load_study(pruner=None)
    would give Optuna's default MedianPruner; a search with hparams.pruner=null pruned)."""
    import optuna

    from src.callbacks.pruning import load_trial

    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    study = optuna.create_study(study_name="s", storage=storage, direction="maximize")
    for value in (0.9, 0.9, 0.9):  # finished trials with good values at every step
        t = study.ask()
        for step in (100, 200, 300):
            t.report(value, step)
        study.tell(t, value)
    bad = study.ask()
    for pruner, prunes in ((None, False), (optuna.pruners.MedianPruner(0, 0), True)):
        trial = load_trial(storage, "s", bad.number, pruner)
        trial.report(0.1, 300)
        assert bool(trial.should_prune()) is prunes, pruner


def test_a_search_whose_every_trial_failed_exits_1(tmp_path):
    """A search with no trial value is a failure, not a silent success (the dtw_knn space once
    failed every trial and the search still exited 0)."""
    res = train_cli("-m", "hparams_search=dtw_knn", "dataset=basicmotions", "debug=tiny",
                    "hydra.sweeper.n_trials=2", "model.featurizer.engine=numba",
                    f"hydra.sweep.dir={tmp_path}")
    assert res.returncode == 1
    assert "no trial of this search has a value of its objective" in res.stderr
    assert "the numba engine computes full DTW only" in res.stdout
