"""Same seed, same config, same numbers: full default runs against values recorded before
the issue-15 refactor (issue 15, "Behaviour stays exactly the same").

Recorded at commit e7f0e46 (`python -m src.train dataset=<name> threads=1`, full defaults:
2000 steps) on an AMD EPYC with AVX2 (no AVX-512), torch 2.13.0+cpu, numpy 2.3.5,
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
        "anomaly/auroc": 0.9633333333333334,
        "anomaly/f1": 0.9310344827586207,
        "anomaly/fpr95": 0.1,
        "classify/acc": 0.975,
        "cluster/dbi": 1.127524525744493,
        "cluster/nmi": 0.5669125042808478,
        "cluster/silhouette": 0.43265658617019653,
        "cluster_test/dbi": 1.066832757475666,
        "cluster_test/nmi": 0.466395378188293,
        "cluster_test/silhouette": 0.28348439931869507,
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
        "anomaly/auroc": 0.9984774954800648,
        "anomaly/f1": 0.9925925925925926,
        "anomaly/fpr95": 0.0,
        "classify/acc": 0.9621621621621622,
        "cluster/dbi": 1.3704554947449215,
        "cluster/nmi": 0.8528498683369165,
        "cluster/silhouette": 0.2751486897468567,
        "cluster_test/dbi": 1.480560225488077,
        "cluster_test/nmi": 0.7608591942852502,
        "cluster_test/silhouette": 0.23735599219799042,
        "dataset": "japanesevowels",
        "epochs": 500,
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
