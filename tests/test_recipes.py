"""The recipes of docs/architecture.md, run for real: a new method, a new dataset and a new
metric, each written outside src/ and conf/ (a module on PYTHONPATH, a config on Hydra's
search path) and trained and scored by the unchanged src.train."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import train_cli

TINY = ["trainer.max_steps=4", "model.encoder.channels=8", "model.encoder.depth=2",
        "model.encoder.reduced_size=8", "model.encoder.out_dim=4", "dataset.batch_size=8",
        "threads=1", "callbacks.clusterability=null", "eval.plots=false"]


def _train_outside(tmp_path, monkeypatch, module: tuple[str, str], config: tuple[str, str],
                   *args: str) -> tuple[dict, Path]:
    """Write `module` (name, source) on PYTHONPATH and `config` (conf/<group>/<name>.yaml,
    text) on Hydra's search path, train the unchanged src.train with `args` and the tiny
    settings; -> (metrics.json, the run folder)."""
    (tmp_path / f"{module[0]}.py").write_text(module[1])
    yaml = tmp_path / "conf" / config[0]
    yaml.parent.mkdir(parents=True)
    yaml.write_text(config[1])
    run = tmp_path / "run"
    monkeypatch.syspath_prepend(str(tmp_path))  # the module importable, as by PYTHONPATH
    res = train_cli(f"hydra.searchpath=[file://{tmp_path / 'conf'}]", *args, *TINY,
                    f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads((run / "metrics.json").read_text()), run


NEW_METHOD = '''
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from src.data.batch import SeriesBatch
from src.systems.base import RepresentationSystem


def ntxent(z1: Tensor, z2: Tensor, temperature: float) -> Tensor:
    z = F.normalize(torch.cat([z1, z2]), dim=1)
    sim = z @ z.T / temperature
    sim.fill_diagonal_(float("-inf"))
    b = len(z1)
    return F.cross_entropy(sim, torch.cat([torch.arange(b, 2 * b), torch.arange(b)]))


@dataclass
class JitterPair:
    x1: Tensor
    x2: Tensor
    lengths: Tensor
    batch: SeriesBatch


class JitterSampler:
    def __init__(self, sigma: float):
        self.sigma = sigma

    def __call__(self, batch, generator, pool):
        mask = (torch.arange(batch.x.shape[1])[None, :] < batch.lengths[:, None])[..., None]
        noise = [torch.randn(batch.x.shape, generator=generator) * self.sigma for _ in "ab"]
        return JitterPair(batch.x + noise[0] * mask, batch.x + noise[1] * mask, batch.lengths,
                          batch)


class NTXentSystem(RepresentationSystem):
    def compute_loss(self, views):
        return self.loss(self.encoder(views.x1, views.lengths),
                         self.encoder(views.x2, views.lengths))
'''

NEW_CONFIG = """
defaults:
  - encoder: causal_cnn
  - _self_
name: ntxent
kind: learned
sampler: {_target_: newmethod.JitterSampler, sigma: 0.1}
loss: {_target_: newmethod.ntxent, _partial_: true, temperature: 0.1}
optimizer: {_target_: torch.optim.Adam, _partial_: true, lr: 1.0e-3}
system: {_target_: newmethod.NTXentSystem, _partial_: true}
"""


def test_a_new_method_is_its_loss_views_system_and_config(tmp_path, monkeypatch):
    """docs/architecture.md's worked example, for real: a method written outside src/ and
    conf/ (its module on PYTHONPATH, its config on Hydra's search path) trains, checkpoints
    and is scored by the unchanged src.train."""
    metrics, run = _train_outside(tmp_path, monkeypatch, ("newmethod", NEW_METHOD),
                                  ("model/ntxent.yaml", NEW_CONFIG), "model=ntxent")
    assert metrics["model"] == "ntxent" and metrics["steps"] == 4
    assert {"cluster/nmi", "anomaly/auroc", "classify/acc"} <= set(metrics)
    assert (run / "checkpoints" / "last.ckpt").is_file()


NEW_DATASET = '''
import numpy as np

from src.data.series import SeriesSet, Splits


def load_waves(n: int = 24, length: int = 40, seed: int = 0) -> Splits:
    """Two classes of noisy sine waves (slow, fast) of 2 channels; every fourth one is test."""
    rng = np.random.default_rng(seed)
    t = np.arange(length)
    series, labels = [], []
    for i in range(n):
        k = i % 2
        x = np.stack([np.sin(t * (0.2 + 0.6 * k)), np.cos(t * (0.2 + 0.6 * k))], axis=1)
        series.append((x + 0.1 * rng.normal(size=x.shape)).astype(np.float32))
        labels.append(k)
    test = np.arange(n) % 4 == 0
    pick = lambda m: SeriesSet([s for s, keep in zip(series, m) if keep],
                               np.asarray(labels)[m], ["slow", "fast"], source="waves")
    return Splits(pick(~test), pick(test))
'''

DATASET_CONFIG = """
name: waves
loader:
  _target_: waves.load_waves
  _partial_: true
  n: 24
batch_size: 8
eval_batch_size: 64
standardise: true
"""


def test_a_new_dataset_is_its_loader_and_config(tmp_path, monkeypatch):
    """The loader returns Splits of SeriesSets; the config names it and its batch sizes.
    Without an `eval` block the dataset gets the defaults of src.evaluation.metrics
    (clusterability and classification; no anomaly detection)."""
    metrics, _ = _train_outside(tmp_path, monkeypatch, ("waves", NEW_DATASET),
                                ("dataset/waves.yaml", DATASET_CONFIG), "dataset=waves")
    assert metrics["dataset"] == "waves" and metrics["steps"] == 4
    assert {"cluster/nmi", "cluster_test/dbi", "classify/acc"} <= set(metrics)
    assert not any(k.startswith("anomaly/") for k in metrics)


NEW_METRIC = '''
import numpy as np


def nearest_centroid(z_train, y_train, z_test, y_test, class_names, normalise=True):
    """Accuracy of the nearest class centroid of the train representations."""
    if normalise:
        z_train = z_train / np.linalg.norm(z_train, axis=1, keepdims=True)
        z_test = z_test / np.linalg.norm(z_test, axis=1, keepdims=True)
    classes = np.unique(y_train)
    centroids = np.stack([z_train[y_train == c].mean(axis=0) for c in classes])
    d = ((z_test[:, None, :] - centroids[None]) ** 2).sum(axis=2)
    return {"acc": float((classes[d.argmin(axis=1)] == y_test).mean()),
            "classes": len(classes)}
'''

METRIC_CONFIG = """
# @package _global_
eval:
  metrics:
    centroid:
      _target_: mymetrics.nearest_centroid
      _partial_: true
      normalise: true
"""


def test_a_new_metric_is_a_function_and_a_config_entry(tmp_path, monkeypatch):
    """eval.metrics.<prefix>: a function of the representations -> {name: number}, recorded
    as <prefix>/<name> beside the built-in tasks' keys."""
    metrics, _ = _train_outside(tmp_path, monkeypatch, ("mymetrics", NEW_METRIC),
                                ("experiment/centroid.yaml", METRIC_CONFIG),
                                "experiment=centroid", "dataset=basicmotions")
    assert metrics["centroid/classes"] == 4.0
    assert 0.0 <= metrics["centroid/acc"] <= 1.0
    assert {"cluster/nmi", "anomaly/auroc", "classify/acc"} <= set(metrics)
