"""Issue 16's fidelity ledger: the reference's choices as options (experiment=reference), the
L = 512 row's sizes, the evaluation sets of QCAT-6 and of PUTany's 10-fold CV, and that
docs/fidelity.md names real reference files and options that compose."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate

import src.evaluation.classify as classify_mod
from src.data.published import load_published
from src.experiments import sweep
from tests.conftest import CONF, REPO, compose_cfg
from tests.test_data_loaders import write_npz, write_published

REFERENCE = REPO.parent / "shared" / "reference-impl" / "ts-rep"
needs_reference = pytest.mark.skipif(not REFERENCE.is_dir(),
                                     reason=f"reference implementation absent ({REFERENCE})")
LEDGER = REPO / "docs" / "fidelity.md"


# --- experiment=reference: one switch ---------------------------------------------------------

REFERENCE_CHOICES = {"model.bank.mode": "online", "model.bank.warmup": "reference",
                     "drop_last": False, "trainer.precision": "64-true",
                     "eval.svm_max_iter": 10_000_000}


def _select(cfg, key):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def test_reference_experiment_sets_every_reference_choice():
    for overrides in (["experiment=reference"],
                      ["experiment=reference", "dataset=basicmotions"],
                      ["experiment=reference", "dataset=putany"]):
        cfg = compose_cfg(overrides)
        assert {k: _select(cfg, k) for k in REFERENCE_CHOICES} == REFERENCE_CHOICES, overrides
        assert cfg.model.name == "tsrep"
        # the system reads the switched values
        assert cfg.model.system.bank_mode == "online"
        assert cfg.model.system.nn_warmup_rule == "reference"
    # the published datasets already default to the published (reference) values
    assert compose_cfg(["experiment=reference", "dataset=putany"]).dataset.standardise is False
    # the defaults are not the reference's where the ledger says they differ
    default = compose_cfg([])
    assert default.model.bank.warmup == "paper"
    assert default.trainer.precision == "auto"  # 32-true on CPUs without AMX (test_hardware)


def test_reference_experiment_as_a_multirun():
    jobs = sweep.plan(["experiment=reference", "dataset=basicmotions", "hydra.sweep.dir=/s"], CONF)
    assert [j.cfg.seed for j in jobs] == list(range(5))
    assert all(j.cfg.model.bank.mode == "online" and j.cfg.trainer.precision == "64-true"
               for j in jobs)
    assert jobs[0].run_dir == Path("/s/dataset=basicmotions,experiment=reference/seed0")
    # the default counterpart in the same folder gets its own configuration folder
    default = sweep.plan(["dataset=basicmotions", "seed=0", "hydra.sweep.dir=/s"], CONF)
    assert default[0].run_dir == Path("/s/dataset=basicmotions/seed0")
    # any other method composes with it too
    tloss = sweep.plan(["experiment=reference", "model=tloss", "seed=0", "hydra.sweep.dir=/s"],
                       CONF)
    assert tloss[0].cfg.trainer.precision == "64-true"


# --- the L = 512 classification row -------------------------------------------------------------

def test_l512_row_has_the_reference_sizes():
    cfg = compose_cfg(["+classification=tsrep_l512", "dataset=putany"])
    enc = cfg.model.encoder
    assert (enc.out_dim, enc.reduced_size, cfg.dataset.batch_size) == (512, 160, 64)
    jobs = {j.overrides[0]: j.cfg for j in sweep.plan(
        ["experiment=paper_classification", "dataset=putany", "seed=0", "hydra.sweep.dir=x"],
        CONF)}
    l512, l100 = jobs["classification=tsrep_l512"], jobs["classification=tsrep_l100"]
    assert (l512.model.encoder.out_dim, l512.model.encoder.reduced_size) == (512, 160)
    assert (l100.model.encoder.out_dim, l100.model.encoder.reduced_size) == (100, 80)
    assert (l512.dataset.batch_size, l100.dataset.batch_size) == (64, 256)


@needs_reference
def test_l512_sizes_are_the_ones_putany_sh_comments_out():
    script = (REFERENCE / "scripts" / "putany.sh").read_text()
    commented = {k: int(v) for k, v in re.findall(r"^(\w+)=\d+ #(\d+)", script, re.M)}
    assert commented == {"OUT_CHANNELS": 512, "BATCH_SIZE": 64, "CNN_OUTPUT_SIZE": 160}
    enc = compose_cfg(["+classification=tsrep_l512", "dataset=putany"])
    assert (enc.model.encoder.out_dim, enc.dataset.batch_size,
            enc.model.encoder.reduced_size) == (512, 64, 160)


# --- PUTany's 10-fold CV set (Table 7) ------------------------------------------------------------

def _fake_putany(root: Path) -> dict[str, int]:
    """Published-format PUTany files: val_test holds val + test, as published."""
    sizes = {"training": 12, "val": 5, "test": 6}
    parts = write_published(root, "putany_std", sizes, t=8, c=6, n_classes=2)
    write_npz(root / "putany_std_val_test_set.npz",
              np.concatenate([parts["val"][0], parts["test"][0]]),
              np.concatenate([parts["val"][1], parts["test"][1]]))
    return {**sizes, "val_test": sizes["val"] + sizes["test"]}


def _table7_overrides() -> list[str]:
    """The documented Table 7 command's overrides (docs/experiments.md)."""
    lines = [line for line in (REPO / "docs" / "experiments.md").read_text().splitlines()
             if "dataset=putany" in line and "eval_split=val_test" in line]
    assert len(lines) == 1, "docs/experiments.md: one Table 7 command with eval_split=val_test"
    args = shlex.split(lines[0].split("#")[0])
    assert args[:5] == [".venv/bin/python", "-m", "src.train", "-m",
                        "experiment=paper_classification"]
    return args[4:]


def _cv_set_size(cfg, monkeypatch) -> int:
    """Series in the 10-fold CV of one run of `cfg`, through the real evaluation code."""
    from src.evaluation.tasks import evaluate_representations

    splits = instantiate(cfg.dataset.loader)()
    seen = []
    monkeypatch.setattr(classify_mod, "cv10_accuracy",
                        lambda svm, z, y: seen.append(len(z)) or 0.5)
    feats = [np.stack([s.mean(0) for s in part.series]) for part in (splits.train, splits.test)]
    ev = {**cfg.dataset.eval, "nominal_class": None}
    evaluate_representations(feats[0], splits.train.labels, feats[1], splits.test.labels,
                             splits.train.class_names, ev, seed=0)
    assert len(seen) == 1
    return seen[0]


def test_table7_cv_runs_over_train_plus_val_test(tmp_path, monkeypatch):
    sizes = _fake_putany(tmp_path)
    overrides = _table7_overrides()
    jobs = sweep.plan([*overrides, "seed=0", f"dataset.root={tmp_path}", "hydra.sweep.dir=x"],
                      CONF)
    assert {j.overrides[0] for j in jobs} == {"classification=tsrep_l100",
                                              "classification=tsrep_l512"}
    for job in jobs:
        assert job.cfg.dataset.eval_split == "val_test" and job.cfg.dataset.eval.cv10
        assert _cv_set_size(job.cfg, monkeypatch) == sizes["training"] + sizes["val_test"]
    # Table 6's default split: the CV would run over train + test only
    cfg = compose_cfg(["dataset=putany", f"dataset.root={tmp_path}"])
    assert cfg.dataset.eval_split == "test"
    assert _cv_set_size(cfg, monkeypatch) == sizes["training"] + sizes["test"]


# --- QCAT-6's evaluation set ----------------------------------------------------------------------

def test_qcat6_reads_the_val_test_file_when_the_archive_has_it(tmp_path):
    stem = "qcat_std_zero_padded_speed_66"
    write_published(tmp_path, stem, {"training": 6, "val": 2, "test": 3}, c=22)
    fallback = load_published("qcat6", "val_test", root=tmp_path)
    assert len(fallback.test) == 5  # val + test
    assert "val_set.npz" in fallback.test.source and "test_set.npz" in fallback.test.source
    val_test = write_published(tmp_path, stem, {"val_test": 4}, c=22, seed=1)["val_test"]
    s = load_published("qcat6", "val_test", root=tmp_path)
    assert len(s.test) == 4 and s.test.source.endswith(f"{stem}_val_test_set.npz")
    np.testing.assert_allclose(s.test.series[3], val_test[0][3], rtol=1e-6)
    assert len(load_published("qcat6", "test", root=tmp_path).test) == 3
    cfg = compose_cfg(["dataset=qcat6", f"dataset.root={tmp_path}"])
    assert len(instantiate(cfg.dataset.loader)().test) == 4
    # manipulation and wmr keep val + test, as the reference's Boat.py / Manipulation.py
    write_published(tmp_path, "boat_std_zero_padded",
                    {"training": 4, "val": 2, "test": 2, "val_test": 3})
    assert len(load_published("wmr", "val_test", root=tmp_path).test) == 4


# --- the ledger itself ------------------------------------------------------------------------------

def _ledger_rows() -> list[list[str]]:
    text = LEDGER.read_text().splitlines()
    start = next(i for i, line in enumerate(text) if line.startswith("|"))
    end = next((i for i in range(start, len(text)) if not text[i].startswith("|")), len(text))
    lines = text[start:end]  # the ledger: the first table (the measurements come after it)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["aspect", "paper", "reference code (file)", "our default", "option"]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines[2:]]
    assert all(len(r) == len(header) for r in rows), "a cell holds a '|'"
    return [r for r in rows if not r[0].startswith("**")]  # section rows


def test_ledger_has_every_row_the_issue_asks_for():
    aspects = " ".join(r[0] for r in _ledger_rows())
    for word in ("encoder", "positive length", "adjacency", "negatives", "loss", "bank",
                 "warm-up", "probability", "distance", "exclusions", "standardisation",
                 "zero padding", "partial batches", "batch sizes", "QCAT-6", "PUTany",
                 "optimiser", "steps", "precision", "clusterability", "OCSVM", "3-sigma",
                 "SVM", "10-fold CV"):
        assert word in aspects, word
    assert "## Measured effect" in LEDGER.read_text()


@needs_reference
def test_ledger_cites_reference_files_that_exist():
    files = {p.relative_to(REFERENCE).as_posix() for p in REFERENCE.rglob("*") if p.is_file()}
    for row in _ledger_rows():
        cited = re.findall(r"[\w/]+\.(?:py|sh)", row[2])
        assert cited, f"{row[0]}: no reference file cited"
        for name in cited:
            assert any(f == name or f.endswith("/" + name) for f in files), (row[0], name)


def test_ledger_options_compose():
    for row in _ledger_rows():
        for span in re.findall(r"`([^`]+)`", row[4]):
            overrides = span.split()
            if all("=" in o for o in overrides):
                compose_cfg(overrides)  # raises on an unknown key or group
