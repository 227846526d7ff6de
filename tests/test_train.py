"""Training end to end: the NN warm-up, the online bank, and real CLI runs with all outputs."""

from __future__ import annotations

import json
import math
import re

import lightning as L
import numpy as np
import pytest
import torch

from src.train import build_datamodule, build_system
from tests.conftest import compose_cfg, train_cli


class _Record(L.Callback):
    def __init__(self):
        self.rows: list[tuple[int, float]] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.rows.append((trainer.current_epoch,
                          float(trainer.callback_metrics["train/nn_fraction"])))


def _fit(overrides: list[str], steps: int):
    cfg = compose_cfg(["paths.output_dir=unused", *overrides])
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    record = _Record()
    from hydra.utils import instantiate

    refresh = instantiate(cfg.callbacks.bank_refresh)  # with model.bank.refresh_every_n_steps
    trainer = L.Trainer(max_steps=steps, max_epochs=-1, logger=False, enable_progress_bar=False,
                        enable_checkpointing=False, enable_model_summary=False,
                        callbacks=[refresh, record], num_sanity_val_steps=0,
                        limit_val_batches=0)
    trainer.fit(system, datamodule=dm)
    return system, dm, record.rows


def test_nn_warmup_is_honoured_and_bank_holds_train_representations():
    # BasicMotions: 40 series, batch 8 -> 5 steps per epoch.
    system, dm, rows = _fit(["model.bank.mode=epoch", "model.bank.warmup_epochs=3",
                             "model.bank.p=1.0"], steps=30)
    assert [f for e, f in rows if e < 3] == [0.0] * 15
    assert [f for e, f in rows if e >= 3] == [1.0] * 15
    from src.models.represent import encode_set

    # The bank was refreshed at the last epoch end with the current weights.
    z = encode_set(system.encoder, dm.train_set, 64)
    torch.testing.assert_close(system.bank.values, torch.from_numpy(z))


def test_online_bank_is_written_per_batch():
    system, dm, rows = _fit(["model.bank.mode=online", "model.bank.warmup_epochs=100"], steps=5)
    assert bool(system.bank.filled.all())  # one epoch of 5 batches of 8 covers all 40
    assert all(f == 0.0 for _, f in rows)


def test_without_nn_the_bank_is_never_used():
    system, _, rows = _fit(["model.bank.enabled=false", "model.bank.warmup_epochs=0"], steps=10)
    assert all(f == 0.0 for _, f in rows)
    assert not bool(system.bank.filled.any())


def _run_cli(tmp_path, dataset: str, extra: list[str] = ()):
    run_dir = tmp_path / dataset
    res = train_cli(f"dataset={dataset}", "trainer.max_steps=30", "model.bank.warmup_epochs=2",
                    "callbacks.clusterability.every_n_epochs=2", "threads=1",
                    f"hydra.run.dir={run_dir}", *extra)
    assert res.returncode == 0, res.stderr[-3000:]
    return run_dir, res


@pytest.mark.parametrize("dataset", ["basicmotions", "japanesevowels"])
def test_cli_run_writes_every_output(tmp_path, dataset):
    run_dir, res = _run_cli(tmp_path, dataset, ["eval.after_train=false"])
    assert f"run folder: {run_dir}" in res.stdout
    # the thread count, why, and the speed early in the run: one line, also in train.log
    speed = re.search(r"training on 1 thread \(threads=1\); ([\d.]+) steps/s over steps 2-(\d+)"
                      r" \((\d+) steps left: about ", (run_dir / "train.log").read_text())
    assert speed and float(speed.group(1)) > 0, res.stdout[-2000:]
    assert int(speed.group(2)) + int(speed.group(3)) == 30 and int(speed.group(2)) <= 21
    assert (run_dir / ".hydra" / "config.yaml").exists()
    env = json.loads((run_dir / "environment.json").read_text())
    assert env["torch"] == torch.__version__ and env["numpy"] == np.__version__
    metrics = json.loads((run_dir / "metrics.json").read_text())
    for key in ("dataset", "model", "seed", "steps", "train_time_s", "cluster/nmi",
                "cluster/silhouette", "cluster/dbi"):
        assert key in metrics, key
    assert metrics["dataset"] == dataset and metrics["model"] == "tsrep"
    assert metrics["seed"] == 0 and metrics["steps"] == 30
    for key in ("train_time_s", "cluster/nmi", "cluster/silhouette", "cluster/dbi"):
        assert math.isfinite(metrics[key]), key
    assert 0.0 <= metrics["cluster/nmi"] <= 1.0

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb")).Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/loss", "cluster/nmi", "cluster/silhouette", "cluster/dbi"} <= tags
    assert any(t.startswith("lr") for t in tags)

    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 30
    assert ckpt["optimizer_states"] and "bank.values" in ckpt["state_dict"]
    assert any(k.startswith("encoder.") for k in ckpt["state_dict"])
    assert ckpt["SeriesDataModule"]["global_step"] == 30
    assert ckpt["SeriesDataModule"]["mean"].shape == (6 if dataset == "basicmotions" else 12,)


@pytest.mark.parametrize("precision", ["64-true", "bf16-mixed"])
def test_precision_flags_train_with_finite_loss(precision):
    cfg = compose_cfg(["paths.output_dir=unused", "model.bank.warmup_epochs=0"])
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    losses = []

    class Keep(L.Callback):
        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            losses.append(float(outputs["loss"]))

    from src.callbacks.bank import BankRefresh

    L.Trainer(max_steps=6, precision=precision, logger=False, enable_progress_bar=False,
              enable_checkpointing=False, enable_model_summary=False,
              callbacks=[BankRefresh(), Keep()], num_sanity_val_steps=0,
              limit_val_batches=0).fit(system, datamodule=dm)
    assert len(losses) == 6 and all(math.isfinite(v) for v in losses)
    expected = torch.float64 if precision == "64-true" else torch.float32
    assert next(system.encoder.parameters()).dtype == expected


def test_train_set_clusterability_is_fitted_once_and_is_the_callbacks(tmp_path, monkeypatch):
    """With eval.after_train the evaluation scores the train representations (cluster/*), so
    the callback skips its end-of-training scoring: one GMM fit on the train set, not two
    (24 min of a BorealTC L = 512 run). The numbers are the callback's own."""
    import src.callbacks.clusterability as cb_mod
    import src.evaluation.cluster as cluster_mod

    calls: list[str] = []
    real = cluster_mod.clusterability

    def counted(where):
        def f(*args, **kwargs):
            calls.append(where)
            return real(*args, **kwargs)
        return f

    monkeypatch.setattr(cb_mod, "clusterability", counted("callback"))
    monkeypatch.setattr(cluster_mod, "clusterability", counted("evaluation"))
    common = ["dataset=basicmotions", "trainer.max_steps=10", "threads=1", "eval.plots=false"]
    res = train_cli(*common, f"hydra.run.dir={tmp_path / 'a'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert calls == ["evaluation", "evaluation"]  # train and test, nothing at train end
    after = json.loads((tmp_path / "a" / "metrics.json").read_text())
    calls.clear()
    res = train_cli(*common, "eval.after_train=false", f"hydra.run.dir={tmp_path / 'b'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert calls == ["callback"]
    alone = json.loads((tmp_path / "b" / "metrics.json").read_text())
    for key in ("cluster/nmi", "cluster/silhouette", "cluster/dbi"):
        assert after[key] == pytest.approx(alone[key], rel=1e-6), key
