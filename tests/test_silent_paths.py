"""Issue 32, "Paths that change a run silently": dataset=packed trains with the settings of the
dataset the store was packed from (batch sizes, evaluation options) unless overridden, and
saves the values it used; a results=<campaign> rerun whose jobs are all recorded leaves no
multirun folder of half-made run folders behind."""

from __future__ import annotations

import json
from pathlib import Path
from unittest.mock import patch

import pytest
from omegaconf import OmegaConf

from src.data.pack import pack
from src.data.packed import STORE_SETTINGS, settle_store_settings, source_setting
from src.experiments import records
from src.experiments.report import report
from src.io.commands import python
from tests.conftest import compose_cfg, multirun, train_cli

# --- dataset=packed takes the store's settings ------------------------------------------------

# 10 steps of a small encoder, scored (no plots): BasicMotions has 40 train series, so batch 8
# gives 5 steps an epoch and batch 16 gives 3 (16, 16, 8); metrics.json's epochs (Lightning's
# current_epoch at the end) is then ceil(10 / 5) = 2 against ceil(10 / 3) = 4.
RUN = ["trainer.max_steps=10", "threads=1", "model.encoder.depth=1", "model.encoder.channels=4",
       "model.encoder.reduced_size=4", "model.encoder.out_dim=4",
       "callbacks.clusterability.every_n_epochs=0", "callbacks.progress=null", "eval.plots=false"]


@pytest.fixture(scope="module")
def bm_store(tmp_path_factory) -> Path:
    """BasicMotions packed by the CLI's function (its config: batch 8, nominal class
    standing; packed.yaml's defaults: batch 16, no nominal class)."""
    out = tmp_path_factory.mktemp("silent") / "bm"
    store, command = pack(["dataset=basicmotions", f"output={out}", "progress=false"])
    assert command.splitlines()[0] == f"{python()} -m src.train dataset=packed dataset.path={out}"
    assert "batch_size=8" in command and "eval.nominal_class=standing" in command
    return store


def _dataset(cfg) -> dict:
    return {key: OmegaConf.select(cfg.dataset, key) for key in STORE_SETTINGS}


def test_packed_composes_with_the_stores_settings_and_an_override_wins(bm_store, tmp_path):
    source = compose_cfg(["dataset=basicmotions"])
    packed = compose_cfg(["dataset=packed", f"dataset.path={bm_store}"])
    assert _dataset(packed) == {**_dataset(source), "zero_padding": False}
    assert (packed.dataset.batch_size, packed.dataset.eval.nominal_class) == (8, "standing")
    given = compose_cfg(["dataset=packed", f"dataset.path={bm_store}", "dataset.batch_size=4",
                         "dataset.eval.nominal_class=null"])
    assert (given.dataset.batch_size, given.dataset.eval.nominal_class) == (4, None)
    assert given.dataset.eval_batch_size == 256
    # no store (yet): packed.yaml's defaults, and load_packed says what is missing
    for path in (None, tmp_path / "none"):
        cfg = compose_cfg(["dataset=packed"] + ([f"dataset.path={path}"] if path else []))
        assert (cfg.dataset.batch_size, cfg.dataset.eval.nominal_class) == (16, None)
    assert source_setting(bm_store, "eval.cv10", True) is False  # the store's, not the default
    assert source_setting(bm_store, "zero_padding", "d") == "d"  # basicmotions does not set it


def test_settling_writes_the_values_into_the_config(bm_store):
    cfg = compose_cfg(["dataset=packed", f"dataset.path={bm_store}", "dataset.batch_size=4"])
    note = settle_store_settings(cfg)
    raw = OmegaConf.to_container(cfg.dataset, resolve=False)
    assert raw["batch_size"] == 4 and raw["eval"]["nominal_class"] == "standing"
    assert raw["eval_batch_size"] == 256 and raw["zero_padding"] is False
    assert not any("${store:" in str(raw[k]) for k in ("standardise", "eval_batch_size"))
    assert note.startswith("dataset=packed: using the store's settings eval_batch_size=256, "
                           "standardise=true, eval.nominal_class=standing, ")
    assert "batch_size=4" not in note and str(bm_store / "manifest.json") in note
    assert settle_store_settings(cfg) is None  # nothing left to settle
    assert settle_store_settings(compose_cfg(["dataset=basicmotions"])) is None


def _train(run_dir: Path, *overrides: str) -> tuple[dict, dict, str]:
    res = train_cli(*RUN, *overrides, f"hydra.run.dir={run_dir}")
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    saved = OmegaConf.to_container(OmegaConf.load(run_dir / "run_config.yaml"), resolve=False)
    return metrics, saved["dataset"], res.stdout


def test_a_store_trains_with_its_batch_size_and_scores_anomalies(bm_store, tmp_path):
    metrics, saved, out = _train(tmp_path / "run", "dataset=packed", f"dataset.path={bm_store}")
    assert metrics["steps"] == 10 and metrics["epochs"] == 2  # 5 batches of 8 an epoch
    assert 0.0 <= metrics["anomaly/auroc"] <= 1.0 and "anomaly/f1" in metrics
    assert "anomaly/auroc" not in (metrics.get("skipped_metrics") or {})
    assert "dataset=packed: using the store's settings batch_size=8, " in out
    # the saved config holds the values used, not the store lookups
    assert saved["batch_size"] == 8 and saved["eval"]["nominal_class"] == "standing"
    assert "${store:" not in json.dumps(saved)

    metrics, saved, out = _train(tmp_path / "given", "dataset=packed",
                                 f"dataset.path={bm_store}", "dataset.batch_size=16",
                                 "dataset.eval.nominal_class=null")
    assert metrics["steps"] == 10 and metrics["epochs"] == 4  # batches of 16, 16, 8
    assert not any(k.startswith("anomaly/") for k in metrics)
    assert saved["batch_size"] == 16 and saved["eval"]["nominal_class"] is None
    line = next(t for t in out.splitlines() if "using the store's settings" in t)
    assert " batch_size=" not in line and "nominal_class" not in line  # both given


# --- a results=<campaign> rerun that skips every job leaves nothing --------------------------

TINY = ["debug=tiny", "model/encoder=tiny_cnn", "trainer.max_steps=1", "eval.after_train=false",
        "sweep_source_check=false"]  # other sessions edit the tree while the tests run
EXCLUDE = ("hydra.job.config.override_dirname.exclude_keys=[seed,results,results_root,"
           + ",".join(o.split("=")[0] for o in TINY) + "]")
HASH = "c" * 40  # the src/ + conf/ hash these tests pretend (other sessions edit the tree)


def _sweep(sweep_dir: Path, results: Path, seeds: str) -> None:
    with patch.object(records, "source_hash", lambda root=None: HASH):
        multirun(["dataset=basicmotions", f"seed={seeds}", *TINY, "results=camp",
                  f"results_root={results}", f"hydra.sweep.dir={sweep_dir}", EXCLUDE])


def test_a_rerun_of_recorded_jobs_leaves_no_folder(tmp_path, capsys):
    results = tmp_path / "results"
    runs = results / "camp" / "runs.jsonl"
    _sweep(tmp_path / "first", results, "0")
    assert len(runs.read_text().splitlines()) == 1
    capsys.readouterr()

    _sweep(tmp_path / "again", results, "0")  # every job recorded: nothing is left
    out = capsys.readouterr().out
    assert f"skipped: record exists in {runs} (line 1)" in out
    assert "1 skipped (recorded), 0 finished now, 0 not finished" in out
    assert f"removed the sweep folder {tmp_path / 'again'}" in out
    assert not (tmp_path / "again").exists()
    assert len(runs.read_text().splitlines()) == 1

    # one job recorded, one new: the recorded job's folder goes, the new run stays whole,
    # and the report of the folder has that run, finished, and nothing unfinished
    _sweep(tmp_path / "mixed", results, "0,1")
    out = capsys.readouterr().out
    assert "1 skipped (recorded), 1 finished now, 0 not finished" in out
    assert "removed the sweep folder" not in out
    job = tmp_path / "mixed" / "dataset=basicmotions"
    assert sorted(p.name for p in job.iterdir()) == ["seed1"]
    assert (job / "seed1" / "metrics.json").is_file()
    rows = report(tmp_path / "mixed")
    assert [len(r.runs) for r in rows] == [1]
    assert "Not finished" not in (tmp_path / "mixed" / "report.md").read_text()
    assert len(runs.read_text().splitlines()) == 2

    # a folder that was there before the rerun is never removed, nor its sweep folder
    kept = tmp_path / "kept" / "dataset=basicmotions" / "seed0"
    (kept / ".hydra").mkdir(parents=True)
    (kept / ".hydra" / "config.yaml").write_text("{}\n")
    _sweep(tmp_path / "kept", results, "0")
    assert "skipped: record exists" in capsys.readouterr().out
    assert (kept / ".hydra" / "config.yaml").is_file()
