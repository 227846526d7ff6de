"""Faults and scale: exact resume after SIGKILL, determinism, non-finite loss, DDP bank."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import torch

from tests.conftest import REPO, train_cli

# BasicMotions: 40 train series, batch 8 -> 5 steps per epoch; NN active from epoch 2.
SHORT = ["trainer.max_steps=30", "model.bank.warmup_epochs=2", "eval.after_train=false",
         "callbacks.clusterability.every_n_epochs=3", "threads=1"]


def _cmd(run_dir, *extra) -> list[str]:
    return [sys.executable, "-m", "src.train", *SHORT, f"hydra.run.dir={run_dir}", *extra]


def _metrics(run_dir) -> dict:
    m = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in m.items() if "time" not in k and "per_s" not in k}


def test_killed_run_resumes_to_the_same_metrics_and_runs_are_deterministic(tmp_path):
    full, again, killed = tmp_path / "full", tmp_path / "again", tmp_path / "killed"
    res = train_cli(*_cmd(full)[3:])  # in this process ...
    assert res.returncode == 0, res.stderr[-2000:]
    subprocess.run(_cmd(again), cwd=REPO, check=True, capture_output=True, timeout=600)
    assert _metrics(full) == _metrics(again)  # ... and in a fresh one: same metrics (times aside)

    proc = subprocess.Popen(_cmd(killed, "checkpoint.every_n_steps=7"), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = killed / "checkpoints" / "last.ckpt"
    while not ckpt.exists() and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    step = torch.load(ckpt, weights_only=True)["global_step"]
    assert 7 <= step < 30 and not (killed / "metrics.json").exists()
    res = train_cli("resume=true", f"hydra.run.dir={killed}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert _metrics(killed) == _metrics(full)


def test_resume_without_a_checkpoint_is_one_clear_line(tmp_path):
    res = train_cli("resume=true", f"hydra.run.dir={tmp_path / 'none'}")
    assert res.returncode != 0
    assert "resume=true" in res.stderr and "Traceback" not in res.stderr


def test_non_finite_loss_stops_with_the_step_and_keeps_the_last_good_checkpoint(tmp_path):
    run = tmp_path / "nan"
    res = train_cli(*_cmd(run, "model.optimizer.lr=1e20", "checkpoint.every_n_steps=1")[3:])
    assert res.returncode != 0
    assert "non-finite training loss" in res.stderr and "at step" in res.stderr
    assert "Traceback" not in res.stderr
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert all(torch.isfinite(v).all() for k, v in ckpt["state_dict"].items()
               if k.startswith("encoder.") and v.is_floating_point())


def test_ddp_two_processes_share_the_single_process_bank(tmp_path):
    from src.represent import encode_set
    from src.train import build_datamodule, build_system
    from tests.conftest import compose_cfg

    run = tmp_path / "ddp"
    # 2 ranks x batch 8 -> 2 steps per epoch; 12 steps end on an epoch end (bank refreshed).
    res = subprocess.run(
        [sys.executable, "-m", "src.train", "trainer=ddp", "trainer.accelerator=cpu",
         "trainer.devices=2", "trainer.max_steps=12", "model.bank.mode=epoch",
         "model.bank.warmup_epochs=1",
         "eval.after_train=false", "callbacks.clusterability.every_n_epochs=0", "threads=1",
         f"hydra.run.dir={run}"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["steps"] == 12 and metrics["epochs"] == 6
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    cfg = compose_cfg(["paths.output_dir=unused", "model.bank.mode=epoch"])
    dm = build_datamodule(cfg)
    system = build_system(cfg, dm)
    system.load_state_dict(ckpt["state_dict"])
    single = encode_set(system.encoder, dm.train_set, 64)
    assert bool(system.bank.filled.all())
    torch.testing.assert_close(system.bank.values, torch.from_numpy(single), rtol=1e-5, atol=1e-5)
