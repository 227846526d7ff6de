"""Experiment trackers (src.run.loggers): one tiny real run logs to CSV, MLflow (a local store in
tmp_path) and W&B offline at once; each holds the training scalars, the config as parameters,
metrics.json's numbers, and (MLflow, W&B) metrics.json and the plots as artefacts."""

from __future__ import annotations

import csv
import importlib.util
import json
import re
import time
import warnings
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from src.run import loggers
from src.train import train
from tests.conftest import compose_cfg

HAS_WANDB = importlib.util.find_spec("wandb") is not None
TINY = ["dataset=basicmotions", "debug=tiny", "model/encoder=tiny_cnn", "trainer.max_steps=4",
        "trainer.log_every_n_steps=1", "callbacks.clusterability.every_n_epochs=1"]


@pytest.fixture(scope="module")
def tracked_run(tmp_path_factory, one_thread) -> tuple[Path, str, dict]:
    """(run folder, MLflow tracking URI, metrics.json) of one run with every logger at once.

    MLflow's file store here: a new sqlite store (the default, tested below) spends ~15 s
    of this machine creating its tables."""
    pytest.importorskip("mlflow", reason="mlflow is an optional extra: pip install -e '.[tracking]'")
    root = tmp_path_factory.mktemp("tracked")
    uri = f"file:{root / 'mlruns'}"
    names = ["tensorboard", "csv", "mlflow"] + (["wandb"] if HAS_WANDB else [])
    cfg = compose_cfg([*TINY, f"logger=[{','.join(names)}]",
                       f"logger.mlflow.tracking_uri={uri}"])
    run_dir = root / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = train(cfg, run_dir)
    return run_dir, uri, metrics


def test_csv_logger_holds_the_scalars_params_and_final_metrics(tracked_run):
    run_dir, _, metrics = tracked_run
    rows = list(csv.DictReader((run_dir / "csv" / "metrics.csv").open()))
    losses = [r["train/loss"] for r in rows if r.get("train/loss")]
    assert len(losses) == 4  # every step (log_every_n_steps=1)
    during = [r for r in rows if r.get("cluster/nmi") and not r.get("classify/acc")]
    assert during, "the clusterability callback's scores reach every logger"
    final = rows[-1]
    for key in ("cluster/nmi", "cluster_test/nmi", "classify/acc", "anomaly/auroc", "steps"):
        assert float(final[key]) == pytest.approx(metrics[key])
    params = yaml.safe_load((run_dir / "csv" / "hparams.yaml").read_text())
    assert params["model"]["optimizer"]["lr"] == 1e-3
    assert params["dataset"]["name"] == "basicmotions"
    assert params["paths"]["output_dir"] == str(run_dir)  # resolved, outside a Hydra app
    assert "logger" not in params


def test_mlflow_run_holds_metrics_params_and_artefacts(tracked_run):
    from mlflow.tracking import MlflowClient

    run_dir, uri, metrics = tracked_run
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("basicmotions")
    (run,) = client.search_runs([experiment.experiment_id])
    assert run.info.status == "FINISHED" and run.info.run_name == "tsrep_seed0"
    assert run.data.tags["run_dir"] == str(run_dir)
    for key in ("cluster/nmi", "cluster_test/nmi", "classify/acc", "train_time_s"):
        assert run.data.metrics[key] == pytest.approx(metrics[key])
    assert len(client.get_metric_history(run.info.run_id, "train/loss")) == 4
    assert run.data.params["model/optimizer/lr"] == "0.001"
    assert run.data.params["trainer/max_steps"] == "4"
    artefacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"metrics.json", "tsne.png", "anomaly_roc.png", "confusion_matrix.png"} <= artefacts


def test_mlflow_default_store_is_a_local_database_with_artefacts_beside_it(tmp_path):
    cfg = compose_cfg(["logger=mlflow"])
    assert cfg.logger.mlflow.tracking_uri == "sqlite:///mlruns/mlflow.db"
    args = {"tracking_uri": f"sqlite:///{tmp_path / 'store' / 'mlflow.db'}"}
    loggers._mlflow_store(args)
    assert (tmp_path / "store").is_dir()  # sqlite creates the file, not its folder
    assert args["artifact_location"] == str(tmp_path / "store" / "artifacts")


@pytest.mark.skipif(not HAS_WANDB, reason="wandb is an optional extra: pip install -e '.[tracking]'")
def test_wandb_offline_writes_its_run_folder(tracked_run):
    run_dir, _, metrics = tracked_run
    (offline,) = (run_dir / "wandb").glob("offline-run-*")
    files = offline / "files"  # wandb.save'd files (links to the run folder's)
    assert json.loads((files / "metrics.json").read_text()) == metrics
    assert {p.name.split("_")[0] for p in (files / "media" / "images" / "plots").glob("*.png")
            } == {"tsne", "anomaly", "confusion"}  # logged images
    records = next(offline.glob("run-*.wandb"))  # the offline run's records
    assert _wait_for_bytes(records, b'"lr":0.001', 60.0)
    assert b'"optimizer":{"_target_":"torch.optim.Adam"' in records.read_bytes()


def test_tensorboard_stays_the_default_and_single_form_configs_still_build(tmp_path):
    cfg = compose_cfg(["dataset=basicmotions"])
    assert list(loggers.logger_configs(cfg)) == ["tensorboard"]
    # a run folder of an older version: `logger` is one logger's config
    old = OmegaConf.create({"logger": {"_target_": "lightning.pytorch.loggers.CSVLogger",
                                       "save_dir": "${paths.output_dir}", "name": "csv"},
                            "paths": {"output_dir": "${hydra:runtime.output_dir}"}})
    (built,) = loggers.build_loggers(old, tmp_path)
    assert type(built).__name__ == "CSVLogger" and Path(built.save_dir) == tmp_path
    assert loggers.build_loggers(compose_cfg(["logger=[]"]), tmp_path) == []


def test_a_logger_without_target_or_package_is_a_clear_error(monkeypatch, tmp_path):
    bad = OmegaConf.create({"logger": {"mine": {"save_dir": "x"}}})
    with pytest.raises(loggers.LoggerConfigError, match="logger.mine has no _target_"):
        loggers.logger_configs(bad)
    real_import = __import__

    def no_wandb(name, *args, **kwargs):
        if name == "wandb":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr("builtins.__import__", no_wandb)
    with pytest.raises(loggers.LoggerConfigError, match=r"pip install -e '.\[tracking\]'"):
        loggers.build_loggers(compose_cfg(["logger=wandb"]), tmp_path)


def test_final_scalars_keep_only_finite_numbers():
    got = loggers.final_scalars({"a": 1, "b": 0.5, "c": float("nan"), "d": True, "e": "x",
                                 "f": None, "g": {"h": 1}})
    assert got == {"a": 1.0, "b": 0.5}


def _train_then_resume(overrides: list[str], run_dir: Path, name: str) -> tuple[str, dict]:
    """(tracker run id after the first part, metrics.json after the resume): a run of 4
    steps, then resume=true to 6 (the max_steps change saved in the run config, as the CLI
    does), with the loggers of `overrides`; `name` is the logger whose id is returned."""
    cfg = compose_cfg([*TINY, *overrides, "callbacks.clusterability.every_n_epochs=0",
                       "eval.after_train=false"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(cfg, run_dir)
        first = json.loads((run_dir / loggers.TRACKER_RUNS).read_text())[name]
        saved = OmegaConf.load(run_dir / "run_config.yaml")
        saved.trainer.max_steps = 6
        OmegaConf.save(saved, run_dir / "run_config.yaml")
        OmegaConf.update(cfg, "resume", True)
        return first, train(cfg, run_dir)


def test_resume_continues_the_mlflow_run_instead_of_starting_another(tmp_path, one_thread):
    """4 steps, then resume=true to 6: one MLflow run holds all 6 losses; its parameters stay
    those it started with (MLflow refuses to change one); tracker_runs.json names it."""
    pytest.importorskip("mlflow", reason="mlflow is an optional extra: pip install -e '.[tracking]'")
    from mlflow.tracking import MlflowClient

    uri = f"file:{tmp_path / 'mlruns'}"
    run_dir = tmp_path / "run"
    first, metrics = _train_then_resume(["logger=[mlflow]", f"logger.mlflow.tracking_uri={uri}"],
                                        run_dir, "mlflow")
    assert metrics["steps"] == 6
    client = MlflowClient(uri)
    (run,) = client.search_runs([client.get_experiment_by_name("basicmotions").experiment_id])
    assert run.info.run_id == first
    assert json.loads((run_dir / loggers.TRACKER_RUNS).read_text()) == {"mlflow": first}
    assert len(client.get_metric_history(first, "train/loss")) == 6
    assert run.data.params["trainer/max_steps"] == "4"


@pytest.mark.skipif(not HAS_WANDB, reason="wandb is an optional extra: pip install -e '.[tracking]'")
def test_resume_continues_the_wandb_run_under_its_id(tmp_path, one_thread):
    """W&B offline: the resumed part of a run (4 steps, then resume=true to 6) is written
    under the first part's run id (wandb.init(id=..., resume="allow")), so a `wandb sync` of
    the run folder uploads one run, not two; tracker_runs.json names that id."""
    run_dir = tmp_path / "run"
    first, metrics = _train_then_resume(["logger=[wandb]"], run_dir, "wandb")
    assert metrics["steps"] == 6
    parts = sorted((run_dir / "wandb").glob("offline-run-*"))
    # offline-run-<date>_<time>-<id>, with "-1" appended when both parts start in one second
    ids = [re.fullmatch(r"offline-run-\d{8}_\d{6}-([a-z0-9]+)(-\d+)?", p.name) for p in parts]
    assert len(parts) == 2 and all(m and m.group(1) == first for m in ids), parts
    assert json.loads((run_dir / loggers.TRACKER_RUNS).read_text()) == {"wandb": first}
    # the resumed steps are logged into that run. wandb's service process may still be
    # writing the .wandb file after finish() returns (CI once read its 7-byte header alone)
    assert _wait_for_bytes(next(parts[1].glob("run-*.wandb")), b"train/loss", 60.0)


def _wait_for_bytes(path: Path, needle: bytes, timeout_s: float) -> bool:
    """Whether `needle` appears in the file at `path` within `timeout_s` seconds."""
    deadline = time.monotonic() + timeout_s
    while needle not in path.read_bytes():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.5)
    return True


@pytest.mark.parametrize("store", ["sqlite-under-a-file", "sqlite-unwritable", "file-unwritable"])
def test_an_unwritable_mlflow_store_is_one_line_before_mlflow_retries(tmp_path, store):
    """A store MLflow cannot write is refused by build_loggers at once, in one line naming
    the URI, instead of MLflow's retries for minutes and two tracebacks."""
    (tmp_path / "plain").write_text("x")
    uri = {"sqlite-under-a-file": f"sqlite:///{tmp_path / 'plain' / 'mlflow.db'}",
           "sqlite-unwritable": "sqlite:////proc/mlflow.db",
           "file-unwritable": "file:/proc/mlruns"}[store]
    cfg = compose_cfg(["logger=mlflow", f"logger.mlflow.tracking_uri={uri}",
                       f"paths.output_dir={tmp_path / 'run'}"])
    start = time.perf_counter()
    with pytest.raises(loggers.LoggerConfigError) as info:
        loggers.build_loggers(cfg, tmp_path / "run")
    message = str(info.value)
    assert message.startswith(f"logger.mlflow.tracking_uri={uri}: cannot write the MLflow "
                              "store in ") and "\n" not in message
    if store == "sqlite-under-a-file":
        assert f"{tmp_path / 'plain'} is a file, not a folder" in message
    assert time.perf_counter() - start < 5 and (tmp_path / "plain").read_text() == "x"


def test_a_logger_constructor_that_fails_is_one_line(tmp_path):
    cfg = compose_cfg(["logger=csv", f"paths.output_dir={tmp_path}"])
    cfg.logger.csv._target_ = "tests.test_loggers._failing_logger"
    with pytest.raises(loggers.LoggerConfigError, match="^logger.csv: cannot start "
                                                        "_failing_logger .*: OSError: disk full$"):
        loggers.build_loggers(cfg, tmp_path)


def _failing_logger(**_):
    raise OSError("disk full")
