"""Sweeps: every experiment's configurations compose as the paper's tables need them, tiny
real multiruns finish, a rerun skips finished jobs, the report gives known means and stds."""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from src.data import transforms
from src.data.series import SeriesSet, Splits
from src.evaluation import metrics
from src.experiments import paper_numbers, sweep
from src.experiments.report import report
from src.run.build import build_datamodule
from tests.conftest import CONF, multirun

EXPERIMENTS = ["paper_clustering", "paper_anomaly", "paper_classification", "ablation",
               "training_time"]
METHODS = ["incr_vae", "tloss", "tstcc", "ts2vec", "tsrep"]

# Smallest runs: one step, L = 4, one thread; these keys stay out of the folder names.
TINY = ["debug=tiny", "trainer.max_steps=1", "eval.plots=false"]
TINY_CNN = ["model.encoder.depth=1", "model.encoder.channels=4", "model.encoder.reduced_size=4"]
SMALL_L = ["model.encoder.out_dim=4"]


def _exclude(extra: list[str]) -> str:
    keys = ["seed"] + [o.split("=")[0] for o in extra]
    return f"hydra.job.config.override_dirname.exclude_keys=[{','.join(keys)}]"


def _jobs(overrides: list[str]) -> list[sweep.Job]:
    return sweep.plan(overrides, CONF)


def _configurations(experiment: str) -> list[str]:
    cfg = OmegaConf.load(CONF / "experiment" / f"{experiment}.yaml")
    params = cfg.hydra.sweeper.params
    key = next(k for k in params if k != "seed")
    return [key, *str(params[key]).split(",")]


# --- every experiment composes into the paper's configurations -----------------------------

@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_sweeps_ten_seeds_with_the_resume_callback(experiment):
    cfg = OmegaConf.load(CONF / "experiment" / f"{experiment}.yaml")
    assert cfg.hydra.sweeper.params.seed == "range(10)"
    assert cfg.hydra.callbacks.sweep._target_ == "src.experiments.sweep.SweepCallback"
    assert cfg.report.metrics


def _compose_all(experiment: str, dataset: str) -> dict[str, object]:
    key, *choices = _configurations(experiment)
    jobs = _jobs([f"experiment={experiment}", f"dataset={dataset}", "seed=0", "hydra.sweep.dir=x"])
    assert [j.overrides[0] for j in jobs] == [f"{key}={c}" for c in choices]
    return {c: j.cfg for c, j in zip(choices, jobs, strict=True)}


@pytest.mark.parametrize("experiment", ["paper_clustering", "paper_anomaly", "training_time"])
def test_method_experiments_compose_the_five_methods_at_l100(experiment):
    cfgs = _compose_all(experiment, "wmr")
    assert list(cfgs) == METHODS
    for name, cfg in cfgs.items():
        assert cfg.model.name == name
        assert cfg.model.encoder.out_dim == 100
        assert cfg.dataset.name == "wmr_fixed"
        assert cfg.eval.after_train == (experiment == "paper_anomaly")
    if experiment == "training_time":
        assert all(c.callbacks.clusterability.every_n_epochs == 0 for c in cfgs.values())


def test_ablation_composes_table_8():
    cfgs = _compose_all("ablation", "wmr")
    assert list(cfgs) == ["fixed_length", "varying_length", "overlapping_positive",
                          "train_negatives", "no_nn"]
    for name, cfg in cfgs.items():
        assert cfg.model.name == "tsrep" and cfg.eval.after_train is False
        sampler = cfg.model.sampler
        assert sampler.get("positive", "adjacent") == (
            "inside" if name == "overlapping_positive" else "adjacent")
        assert sampler.get("negatives", "batch") == (
            "train" if name == "train_negatives" else "batch")
        assert cfg.model.bank.enabled == (name != "no_nn")
        varying = name == "varying_length"
        assert cfg.dataset.name == ("wmr_varying" if varying else "wmr_fixed")
        assert cfg.dataset.length == ("native" if varying else "pad")


def test_paper_classification_composes_tables_3_6_7():
    cfgs = _compose_all("paper_classification", "putany")
    assert list(cfgs) == ["tsrep_l100", "tsrep_l512", "minirocket", "dtw_knn"]
    assert cfgs["tsrep_l100"].model.encoder.out_dim == 100
    assert cfgs["tsrep_l100"].dataset.batch_size == 256
    assert cfgs["tsrep_l512"].model.encoder.out_dim == 512
    assert cfgs["tsrep_l512"].dataset.batch_size == 64
    assert cfgs["minirocket"].model.name == "minirocket"
    assert cfgs["dtw_knn"].model.name == "dtw_knn"
    assert all(c.dataset.eval.cv10 and c.eval.after_train for c in cfgs.values())


def test_command_line_overrides_replace_the_experiments_sweep():
    jobs = _jobs(["experiment=ablation", "ablation=no_nn,fixed_length", "seed=3,4",
                  "trainer.max_steps=7", "hydra.sweep.dir=/s"])
    assert [(j.cfg.model.bank.enabled, j.cfg.seed) for j in jobs] == [
        (False, 3), (False, 4), (True, 3), (True, 4)]
    assert all(j.cfg.trainer.max_steps == 7 for j in jobs)
    # seeds grouped under one configuration folder, named by the overrides
    assert jobs[0].run_dir == Path(
        "/s/ablation=no_nn,experiment=ablation,trainer.max_steps=7/seed3")
    assert jobs[1].run_dir.parent == jobs[0].run_dir.parent


def test_launchers_compose_with_the_experiments():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        joblib = compose("config", ["experiment=ablation", "hydra/launcher=joblib"],
                         return_hydra_config=True)
        slurm = compose("config", ["experiment=ablation", "hydra/launcher=slurm",
                                   "hydra.launcher.partition=gpu"], return_hydra_config=True)
    assert joblib.hydra.launcher.n_jobs == -1
    assert joblib.hydra.launcher._target_.endswith("JoblibLauncher")
    assert slurm.hydra.launcher._target_.endswith("SlurmLauncher")
    assert slurm.hydra.launcher.partition == "gpu"
    assert slurm.hydra.launcher.timeout_min > 0
    assert slurm.hydra.sweeper.params.ablation  # the experiment's sweep is untouched


def test_sweep_refuses_anomaly_detection_without_a_nominal_class():
    jobs = _jobs(["experiment=paper_anomaly", "dataset=borealtc", "model=tsrep", "seed=0",
                  "hydra.sweep.dir=x"])
    with pytest.raises(sweep.SweepError, match="dataset.eval.nominal_class"):
        sweep.check_requirements(jobs, ["dataset.eval.nominal_class"])
    ok = _jobs(["experiment=paper_anomaly", "dataset=borealtc", "model=tsrep", "seed=0",
                "dataset.eval.nominal_class=ASPHALT", "hydra.sweep.dir=x"])
    sweep.check_requirements(ok, ["dataset.eval.nominal_class"])


# --- finished(): the required key set ------------------------------------------------------

def _run_folder(path: Path, overrides: list[str], metrics: dict | None, cfg=None,
                choices: dict | None = None, job: int | None = None) -> Path:
    (path / ".hydra").mkdir(parents=True)
    (path / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    if cfg is not None:
        OmegaConf.save(cfg, path / ".hydra" / "config.yaml")
    hydra = {"hydra": {"runtime": {"choices": choices or {}}, "job": {"num": job}}}
    (path / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(hydra))
    if metrics is not None:
        (path / "metrics.json").write_text(json.dumps(metrics))
    return path


BASE = {"dataset": "basicmotions", "model": "tsrep", "seed": 0, "steps": 2000,
        "train_time_s": 1.0}


def test_finished_needs_every_required_key_and_all_steps(tmp_path):
    from tests.conftest import compose_cfg

    cfg = compose_cfg(["eval.after_train=false"])
    good = _run_folder(tmp_path / "a", [], dict(BASE, **{"cluster/nmi": None}), cfg)
    assert sweep.finished(good)  # null values count as present
    assert not sweep.finished(_run_folder(tmp_path / "b", [], None, cfg))
    short = _run_folder(tmp_path / "c", [], dict(BASE, steps=1999), cfg)
    assert sweep.missing(short) == ["steps 1999 < trainer.max_steps 2000"]
    bad = _run_folder(tmp_path / "d", [], None, cfg)
    (bad / "metrics.json").write_text('{"dataset": ')
    assert not sweep.finished(bad)
    # training done, evaluation missing: not finished
    scored = compose_cfg([])
    assert "classify/acc" in sweep.missing(good, scored)
    full = dict(BASE, **{k: 0.5 for k in metrics.required_keys(scored) - set(BASE)})
    assert sweep.finished(_run_folder(tmp_path / "e", [], full, scored))


def test_fixed_length_pads_with_the_train_mean_or_resamples():
    rng = np.random.default_rng(0)
    train = SeriesSet([rng.normal(size=(t, 2)).astype(np.float32) + 5 for t in (3, 5)],
                      np.array([0, 1]), ["a", "b"], "train")
    test = SeriesSet([rng.normal(size=(6, 2)).astype(np.float32)], np.array([0]), ["a", "b"],
                     "test")
    splits = Splits(train, test)
    assert transforms.fixed_length(splits, "native") is splits
    padded = transforms.fixed_length(splits, "pad")
    assert set(padded.train.lengths) == set(padded.test.lengths) == {6}
    mean = np.concatenate(train.series).mean(0)
    np.testing.assert_allclose(padded.train.series[0][3:], np.tile(mean, (3, 1)), rtol=1e-6)
    np.testing.assert_array_equal(padded.train.series[0][:3], train.series[0])
    resampled = transforms.fixed_length(splits, "resample")
    assert set(resampled.train.lengths) == {6}
    np.testing.assert_allclose(resampled.train.series[1][[0, -1]], train.series[1][[0, -1]])
    with pytest.raises(ValueError, match="dataset.length"):
        transforms.with_length(lambda: splits, "crop")


# --- the report of a constructed folder ----------------------------------------------------

def test_report_gives_known_means_stds_and_best_marks(tmp_path):
    folder = tmp_path / "multirun"
    values = {"tsrep": [0.9, 1.0, 1.1], "tloss": [0.5, 0.7]}
    dbi = {"tsrep": [2.0, 2.0, 2.3], "tloss": [1.0, 1.2]}
    for job, model in enumerate(["tsrep", "tloss"]):
        for seed, (nmi, d) in enumerate(zip(values[model], dbi[model], strict=True)):
            m = dict(BASE, model=model, dataset="wmr_fixed", seed=seed,
                     train_time_s=10.0 * (seed + 1))
            m.update({"cluster/nmi": nmi, "cluster/dbi": d})
            _run_folder(folder / f"model={model}" / f"seed{seed}",
                        [f"model={model}", "experiment=paper_clustering", f"seed={seed}"], m,
                        choices={"model": model, "experiment": "paper_clustering"},
                        job=2 * job + seed)
    _run_folder(folder / "model=tloss" / "seed9", ["model=tloss", "experiment=paper_clustering", "seed=9"], None)  # unfinished
    rows = report(folder, paper=True, metrics=["cluster/"])
    assert [r.label for r in rows] == ["model=tsrep", "model=tloss"]
    with (folder / "report.csv").open() as f:
        table = {r["configuration"]: r for r in csv.DictReader(f)}
    ts = table["model=tsrep"]
    assert float(ts["cluster/nmi mean"]) == pytest.approx(1.0)
    assert float(ts["cluster/nmi std"]) == pytest.approx(0.1)  # sample std, ddof 1
    assert int(ts["cluster/nmi n"]) == 3
    tl = table["model=tloss"]
    assert float(tl["cluster/nmi mean"]) == pytest.approx(0.6)
    assert float(tl["cluster/nmi std"]) == pytest.approx(math.sqrt(0.02))
    assert int(tl["cluster/nmi n"]) == 2 and tl["runs"] == "3"
    assert float(ts["train_time_s mean"]) == pytest.approx(20.0)
    # best: higher NMI, lower DBI, lower time
    assert ts["best"] == "cluster/nmi"
    assert set(tl["best"].split(";")) == {"cluster/dbi", "train_time_s"}
    # the paper's Table 1 / Table 5 beside ours
    assert float(ts["cluster/nmi paper mean"]) == 1.00
    assert float(tl["cluster/dbi paper mean"]) == 1.72
    assert float(tl["cluster/dbi paper std"]) == 0.14
    assert float(ts["train_time_s paper mean"]) == pytest.approx(0.29 * 3600)
    md = (folder / "report.md").read_text()
    assert "**1.000 ± 0.100 (n=3)**" in md and "0.600 ± 0.141 (n=2)" in md
    assert "**1.100 ± 0.141 (n=2)**" in md  # tloss's DBI, lower is better
    assert "1 not finished" in md and "model=tloss/seed9" in md
    for m in ("cluster/nmi", "cluster/dbi", "train_time_s"):
        assert (folder / f"report_{m.replace('/', '_')}.png").stat().st_size > 0


def test_paper_numbers_are_transcribed():
    assert paper_numbers.lookup("manipulation_fixed", "tsrep", "cluster/dbi") == (
        (1.26, 0.22), "Table 1")
    assert paper_numbers.lookup("qcat6_force_imu", "incr_vae", "anomaly/fpr95") == (
        (0.01, 0.02), "Table 2")
    assert paper_numbers.lookup("qcat_force", "classification/tsrep_l100",
                                "classify/cv10_acc")[0] == pytest.approx((0.9414, 0.0047))
    assert paper_numbers.lookup("putany", "classification/tsrep_l512", "classify/acc")[0] == (
        pytest.approx(0.902), None)
    assert paper_numbers.lookup("wmr_varying", "ablation/varying_length", "cluster/silhouette"
                                ) == ((0.73, None), "Table 8")
    assert paper_numbers.lookup("wmr_varying", "tsrep", "cluster/nmi") is None
    assert paper_numbers.lookup("qcat6_force_imu", "ablation/varying_length",
                                "cluster/nmi") is None
    assert paper_numbers.lookup("basicmotions", "tsrep", "cluster/nmi") is None
    # Table 5's per-dataset hours add up to Table 1's totals
    for method, total in paper_numbers.TABLE1_TOTAL_HOURS.items():
        hours = sum(paper_numbers.TABLE5[d][method] for d in ("manipulation", "wmr", "qcat6"))
        assert hours == pytest.approx(total, abs=0.015)


# --- tiny real multiruns -------------------------------------------------------------------

def _metrics_mtimes(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("metrics.json")}


def test_tiny_ablation_sweep_runs_reruns_and_reports(tmp_path, capsys):
    # clusterability only (what Table 8 reports): no SVM grid, no anomaly detection
    extra = [*TINY, *TINY_CNN, *SMALL_L, "dataset.eval.classify=false",
             "dataset.eval.nominal_class=null"]
    args = ["experiment=ablation", "dataset=japanesevowels", "seed=0",
            f"hydra.sweep.dir={tmp_path}", *extra, _exclude(extra)]
    multirun(args)
    jobs = _jobs(args)
    assert len(jobs) == 5 and all(j.finished for j in jobs)
    out = capsys.readouterr().out
    assert "sweep: 5 jobs" in out and "5 finished now" in out
    lengths = {}
    for j in jobs:
        dm = build_datamodule(j.cfg)
        lengths[j.overrides[0]] = set(dm.train_set.lengths) | set(dm.test_set.lengths)
    assert lengths["ablation=fixed_length"] == lengths["ablation=no_nn"] == {29}
    assert len(lengths["ablation=varying_length"]) > 1

    rows = report(tmp_path, paper=True)
    assert [r.label for r in rows] == [f"ablation={c}" for c in _configurations("ablation")[1:]]
    assert all(r.stats("cluster/nmi")[2] == 1 for r in rows)  # seeds' grouping: test_records

    before = _metrics_mtimes(tmp_path)
    multirun(args)
    out = capsys.readouterr().out
    assert "5 already finished, skipped" in out
    assert out.count("skipped (finished)") == 5
    assert "5 skipped (finished before), 0 finished now, 0 not finished" in out
    assert _metrics_mtimes(tmp_path) == before

    # an unfinished job (metrics.json lost) is the only one run again
    lost = jobs[3].run_dir / "metrics.json"
    lost.unlink()
    multirun(args)
    out = capsys.readouterr().out
    assert "4 already finished" in out and "1 finished now" in out
    assert lost.exists() and sweep.finished(jobs[3].run_dir)


def test_tiny_method_and_classification_sweeps_run(tmp_path, capsys):
    methods = METHODS
    args = ["experiment=paper_clustering", "dataset=basicmotions", f"model={','.join(methods)}",
            "seed=0", f"hydra.sweep.dir={tmp_path / 'clustering'}", *TINY, *SMALL_L,
            _exclude(TINY + SMALL_L)]
    multirun(args)
    rows = report(tmp_path / "clustering")
    assert [r.paper_row for r in rows] == methods
    assert all(r.stats("cluster/nmi")[2] == 1 for r in rows)

    extra = [*TINY, "dataset.eval.nominal_class=null"]
    args = ["experiment=paper_classification", "dataset=basicmotions",
            "classification=tsrep_l512,dtw_knn", "seed=0",
            f"hydra.sweep.dir={tmp_path / 'classification'}", *extra, _exclude(extra)]
    multirun(args)
    rows = report(tmp_path / "classification")
    assert [r.paper_row for r in rows] == ["classification/tsrep_l512",
                                           "classification/dtw_knn"]
    assert all(r.stats("classify/acc")[2] == 1 for r in rows)
    assert all(j.finished for j in _jobs(args))


def test_a_seed_only_sweep_stays_inside_its_folder(tmp_path):
    # override_dirname is empty here: the job folders must not become /seed0, /seed1
    jobs = _jobs(["seed=0,1", f"hydra.sweep.dir={tmp_path}"])
    assert [j.run_dir for j in jobs] == [tmp_path / "seed0", tmp_path / "seed1"]
    jobs = _jobs(["seed=3", "trainer.max_steps=7", f"hydra.sweep.dir={tmp_path}"])
    assert [j.run_dir for j in jobs] == [tmp_path / "trainer.max_steps=7" / "seed3"]


def test_submitit_local_launcher_runs_a_two_job_sweep(tmp_path, capsys):
    """The SLURM path without a cluster: submitit's local executor runs each job in its own
    process, as sbatch would, with the same sweep callback (summary, finished-run check)."""
    extra = [*TINY, "eval.after_train=false", "callbacks.clusterability=null", *TINY_CNN,
             *SMALL_L]
    args = ["hydra/launcher=submitit_local", "seed=0,1", f"hydra.sweep.dir={tmp_path}", *extra,
            _exclude(extra)]
    multirun(args)
    out = capsys.readouterr().out
    assert "sweep: 2 jobs: 0 skipped (finished before), 2 finished now, 0 not finished" in out
    jobs = _jobs(args)
    assert [j.run_dir for j in jobs] == [tmp_path / "seed0", tmp_path / "seed1"]
    assert all(j.finished for j in jobs)
    assert len(list((tmp_path / ".submitit").glob("*/*_log.out"))) == 2  # one process each
    seeds = {json.loads((j.run_dir / "metrics.json").read_text())["seed"] for j in jobs}
    assert seeds == {0, 1}


# --- the source guard: a job refuses code or configs changed since its sweep started ------

def test_check_source_names_changed_new_and_deleted_files(tmp_path):
    (tmp_path / "src" / "models").mkdir(parents=True)
    (tmp_path / "conf").mkdir()
    (tmp_path / "src" / "models" / "a.py").write_text("x = 1\n")
    (tmp_path / "conf" / "b.yaml").write_text("k: 1\n")
    (tmp_path / "conf" / "notes.txt").write_text("not a config")  # not part of the source
    sweep_dir = tmp_path / "multirun"
    sweep.record_source(sweep_dir, tmp_path)
    assert set(json.loads((sweep_dir / sweep.SOURCE_FILE).read_text())["files"]) == {
        "src/models/a.py", "conf/b.yaml"}
    sweep.check_source(sweep_dir, tmp_path)  # unchanged: passes
    (tmp_path / "conf" / "notes.txt").write_text("edited")
    sweep.check_source(sweep_dir, tmp_path)

    (tmp_path / "src" / "models" / "a.py").write_text("x = 2\n")
    with pytest.raises(sweep.SweepError, match=r"changed since this multirun started "
                                               r"\(src/models/a\.py\)"):
        sweep.check_source(sweep_dir, tmp_path)
    (tmp_path / "src" / "models" / "a.py").write_text("x = 1\n")
    (tmp_path / "conf" / "b.yaml").unlink()
    (tmp_path / "conf" / "c.yaml").write_text("k: 2\n")
    with pytest.raises(sweep.SweepError, match=r"conf/c\.yaml \(new\), conf/b\.yaml \(deleted\)"):
        sweep.check_source(sweep_dir, tmp_path)
    sweep.check_source(tmp_path / "other_sweep", tmp_path)  # nothing recorded: no check
    (sweep_dir / sweep.SOURCE_FILE).write_text("{")
    with pytest.raises(sweep.SweepError, match="not a sweep source record"):
        sweep.check_source(sweep_dir, tmp_path)


def test_a_multirun_job_refuses_source_changed_since_the_sweep_started(tmp_path):
    record = sweep.record_source

    def record_then_edit(sweep_dir, root=sweep.PROJECT_ROOT):
        """Record, then pretend src/train.py was edited after the sweep began."""
        path = record(sweep_dir, root)
        recorded = json.loads(path.read_text())
        assert recorded["files"]["src/train.py"] != "0" * 40
        recorded["files"]["src/train.py"] = "0" * 40
        path.write_text(json.dumps(recorded))
        return path

    extra = TINY + TINY_CNN + SMALL_L
    args = ["dataset=basicmotions", "seed=0", f"hydra.sweep.dir={tmp_path}", *extra,
            _exclude(extra)]
    with patch.object(sweep, "record_source", record_then_edit), \
            pytest.raises(AssertionError, match=r"error: the code or configs .* changed since "
                                                r"this multirun started \(src/train\.py\)"):
        multirun(args)
    assert not list(tmp_path.rglob("metrics.json"))

    multirun(args)  # a rerun records the tree as it is now, and runs
    assert len(list(tmp_path.rglob("metrics.json"))) == 1
    sweep.check_source(tmp_path)


# --- one folder, one data (issue 31) ----------------------------------------------------------

def test_two_jobs_of_one_folder_are_refused_before_the_sweep_starts(tmp_path):
    """dataset.path=a.npz,b.npz: folder names leave data paths out, so both jobs would write
    into dataset=npz/seed0 and the second be skipped as finished (a's numbers as b's)."""
    jobs = _jobs(["dataset=npz", f"dataset.path={tmp_path}/a.npz,{tmp_path}/b.npz", "seed=0",
                  f"hydra.sweep.dir={tmp_path}"])
    assert [j.run_dir for j in jobs] == [tmp_path / "dataset=npz" / "seed0"] * 2
    with pytest.raises(sweep.SweepError, match=r"two jobs of this multirun write into one "
                       r"run folder, .*dataset=npz/seed0: .*a\.npz .* and .*b\.npz"):
        sweep.check_folders(jobs)
    sweep.check_folders(_jobs(["dataset=npz", f"dataset.path={tmp_path}/a.npz", "seed=0,1",
                               f"hydra.sweep.dir={tmp_path}"]))


def test_a_finished_folder_on_other_data_is_not_this_jobs_run(tmp_path):
    from tests.conftest import compose_cfg

    for name, value in (("a", 0.0), ("b", 1.0)):
        np.savez(tmp_path / f"{name}.npz", data=np.full((4, 5, 1), value))
    (tmp_path / "moved").mkdir()
    (tmp_path / "moved" / "a.npz").write_bytes((tmp_path / "a.npz").read_bytes())

    def cfg(path: Path):
        return compose_cfg(["dataset=npz", f"dataset.path={path}"])

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    OmegaConf.save(cfg(tmp_path / "a.npz"), run_dir / "run_config.yaml")
    assert sweep.other_data(run_dir, cfg(tmp_path / "a.npz")) is None
    assert sweep.other_data(run_dir, cfg(tmp_path / "moved" / "a.npz")) is None  # same bytes
    why = sweep.other_data(run_dir, cfg(tmp_path / "b.npz"))
    assert why.startswith("it holds a run on other data (files ") and "b.npz)" in why
    # the files at the run's path changed since it trained (metrics.json's `data` says so)
    trained = sweep.data_identity(cfg(tmp_path / "b.npz"))
    (run_dir / "metrics.json").write_text(json.dumps({"data": trained}))
    assert "other data" in sweep.other_data(run_dir, cfg(tmp_path / "a.npz"))
