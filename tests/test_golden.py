"""Same seed, same config, same numbers: full default runs against recorded values. A code
change that is meant to keep behaviour (a refactor) must keep them to every digit; a change
of defaults re-records them, saying so in its commit.

Recorded for the defaults of issue 16 (online NN bank, partial batches kept; the issue-15
refactor had kept the values recorded at e7f0e46 to every digit), by
`python -m src.train dataset=<name> threads=1` (full defaults: 2000 steps;
basicmotions from the bank-mode sweep's `model.bank.mode=online` seed 0, the same config),
on an AMD EPYC with AVX2 (no AVX-512), torch 2.13.0+cpu, numpy 2.3.5,
scikit-learn 1.9.1, faiss-cpu 1.16.1, lightning 2.6.6. A float reduction order differs
between CPU kinds and library versions, so on another machine a mismatch in the last digits
is not by itself a regression: compare against a run of the previous commit there.
Slow (about 2.5 + 4 minutes on 2 cores): `make test-slow`.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import REPO

RECORDED = {
    "basicmotions": {
        "anomaly/auroc": 1.0,
        "anomaly/f1": 0.9836065573770492,
        "anomaly/fpr95": 0.0,
        "classify/acc": 0.9,
        "cluster/dbi": 1.0624074819020042,
        "cluster/nmi": 0.6416670749775173,
        "cluster/silhouette": 0.4573153555393219,
        "cluster_test/dbi": 1.249575722407406,
        "cluster_test/nmi": 0.7673564979967855,
        "cluster_test/silhouette": 0.4690409302711487,
        "dataset": "basicmotions",
        "epochs": 400,
        "model": "tsrep",
        "n_test": 40,
        "n_train": 40,
        "seed": 0,
        "skipped_inputs": 0,
        "steps": 2000
    },
    "japanesevowels": {
        "anomaly/auroc": 0.9999048434675041,
        "anomaly/f1": 0.9985228951255539,
        "anomaly/fpr95": 0.0,
        "classify/acc": 0.9783783783783784,
        "cluster/dbi": 1.097887040111034,
        "cluster/nmi": 0.9309147655150566,
        "cluster/silhouette": 0.38134926557540894,
        "cluster_test/dbi": 1.2712507828829365,
        "cluster_test/nmi": 0.863249795919187,
        "cluster_test/silhouette": 0.307750940322876,
        "dataset": "japanesevowels",
        "epochs": 400,
        "model": "tsrep",
        "n_test": 370,
        "n_train": 270,
        "seed": 0,
        "skipped_inputs": 0,
        "steps": 2000
    }
}


@pytest.mark.slow
@pytest.mark.parametrize("dataset", sorted(RECORDED))
def test_full_default_run_matches_the_recorded_metrics(dataset, tmp_path):
    run = tmp_path / dataset
    res = subprocess.run([sys.executable, "-m", "src.train", f"dataset={dataset}", "threads=1",
                          f"hydra.run.dir={run}"], cwd=REPO, capture_output=True, text=True,
                         timeout=1800)
    assert res.returncode == 0, res.stderr[-2000:]
    metrics = json.loads((run / "metrics.json").read_text())
    got = {k: v for k, v in metrics.items() if "time" not in k and "per_s" not in k}
    assert got == RECORDED[dataset]
