"""Faults and scale: exact resume after SIGKILL and SIGTERM, determinism, a run folder in use
by another run, non-finite loss, DDP bank."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from src.io.commands import python
from tests.conftest import REPO, train_cli

# BasicMotions: 40 train series, batch 8 -> 5 steps per epoch; NN active from epoch 2.
SHORT = ["trainer.max_steps=30", "model.bank.warmup_epochs=2", "eval.after_train=false",
         "callbacks.clusterability.every_n_epochs=3", "threads=1"]


def _cmd(run_dir, *extra) -> list[str]:
    return [sys.executable, "-m", "src.train", *SHORT, f"hydra.run.dir={run_dir}", *extra]


def _metrics(run_dir) -> dict:
    m = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in m.items() if "time" not in k and "per_s" not in k}


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> Path:
    """The SHORT run, uninterrupted (in this process)."""
    run = tmp_path_factory.mktemp("faults") / "full"
    res = train_cli(*_cmd(run)[3:])
    assert res.returncode == 0, res.stderr[-2000:]
    return run


def _wait_for(condition, proc: subprocess.Popen, what: str) -> None:
    while not condition():
        assert proc.poll() is None, f"the run ended before {what}"
        time.sleep(0.02)


def test_killed_run_resumes_to_the_same_metrics_and_runs_are_deterministic(full, tmp_path):
    again, killed = tmp_path / "again", tmp_path / "killed"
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
    assert (killed / ".run.lock").read_text().startswith(f"pid {proc.pid} ")  # left, not held
    res = train_cli("resume=true", f"hydra.run.dir={killed}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"was held by a run that did not end (pid {proc.pid} on" in res.stdout  # stale
    assert _metrics(killed) == _metrics(full)
    assert (killed / ".run.lock").read_text() == ""  # released by the resumed run


def test_a_folder_in_use_is_refused_and_sigterm_stops_a_run_that_resumes_exactly(full,
                                                                                tmp_path):
    """Two real processes: run A trains in R; a second start into R (another seed) is
    refused naming A's pid before it writes anything, and A's files are A's. SIGTERM then
    stops A with its checkpoint saved, a resume line and status 143; the resume ends as the
    uninterrupted run."""
    run = tmp_path / "R"
    log = tmp_path / "stderr"
    with log.open("w") as f:
        proc = subprocess.Popen(_cmd(run, "checkpoint.every_n_steps=7"), cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=f)
    lock = run / ".run.lock"
    _wait_for(lambda: lock.is_file() and lock.read_text().startswith("pid"), proc, "its lock")
    second = train_cli(*SHORT, "seed=2", f"hydra.run.dir={run}")
    assert second.returncode == 1 and "Traceback" not in second.stderr
    assert f"is in use by another run (pid {proc.pid} on {socket.gethostname()}" in \
        second.stderr
    ckpt, err = _signal_after_first_checkpoint(proc, run, log, signal.SIGTERM, 143)
    assert "Traceback" not in err
    stop = re.search(r"stopped by SIGTERM at step (\d+): the checkpoint of step (\d+) is kept "
                     rf"in {re.escape(str(ckpt))}; continue the run with: \S*python -m src.train "
                     rf"resume=true hydra.run.dir={re.escape(str(run))}", err)
    assert stop, err[-2000:]
    step = torch.load(ckpt, weights_only=True)["global_step"]
    assert 7 < step < 30 and int(stop.group(1)) == int(stop.group(2)) == step  # saved at stop
    assert not (run / "metrics.json").exists() and lock.read_text() == ""  # ended, released
    overrides = (run / ".hydra" / "overrides.yaml").read_text()  # A's, not the second's
    assert "seed=2" not in overrides and "checkpoint.every_n_steps=7" in overrides
    assert "seed: 0" in (run / "run_config.yaml").read_text()
    assert len(list((run / "tb").rglob("events.*"))) == 1
    res = train_cli("resume=true", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert _metrics(run) == _metrics(full)


def _signal_after_first_checkpoint(proc: subprocess.Popen, run: Path, log: Path, sig: int,
                                   status: int) -> tuple[Path, str]:
    """Send `sig` once the run's first checkpoint exists; assert the exit `status`; return
    the checkpoint path and the run's stderr."""
    ckpt = run / "checkpoints" / "last.ckpt"
    _wait_for(ckpt.exists, proc, "its first checkpoint")
    proc.send_signal(sig)
    proc.wait(timeout=300)
    err = log.read_text()
    assert proc.returncode == status, err[-2000:]
    return ckpt, err


def test_sigint_saves_at_the_next_step_and_the_run_resumes_exactly(full, tmp_path):
    """Ctrl-C (SIGINT) as SIGTERM: the step in progress ends, a checkpoint is saved there,
    the resume line is printed, status 130; the resumed run ends as the uninterrupted one."""
    run = tmp_path / "interrupted"
    log = tmp_path / "stderr"
    with log.open("w") as f:
        proc = subprocess.Popen(_cmd(run, "checkpoint.every_n_steps=7"), cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=f)
    ckpt, err = _signal_after_first_checkpoint(proc, run, log, signal.SIGINT, 130)
    assert "Traceback" not in err and "Ctrl-C: saving a checkpoint at the next step" in err
    stop = re.search(r"stopped by SIGINT at step (\d+): the checkpoint of step (\d+) is kept "
                     rf"in {re.escape(str(ckpt))}; continue the run with: \S*python -m src.train "
                     rf"resume=true hydra.run.dir={re.escape(str(run))}", err)
    assert stop, err[-2000:]
    step = torch.load(ckpt, weights_only=True)["global_step"]
    assert 7 < step < 30 and int(stop.group(1)) == int(stop.group(2)) == step  # saved at stop
    res = train_cli("resume=true", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert _metrics(run) == _metrics(full)


class _Trainer:
    global_step = 12


def test_a_second_ctrl_c_stops_at_once_and_keeps_the_last_checkpoint(tmp_path, capsys):
    """The first SIGINT asks for a saved stop; a second one, before that stop is made,
    raises KeyboardInterrupt at once, and the stop names the checkpoint on disk."""
    from src.callbacks.checkpoint import PeriodicCheckpoint

    ckpt = tmp_path / "last.ckpt"
    ckpt.write_bytes(b"x")
    cb = PeriodicCheckpoint(ckpt, 7)
    cb.saved_step = 7
    cb._on_signal(signal.SIGINT, None)
    assert cb.stop_requested == "SIGINT" and cb.stopped_by is None
    assert "Ctrl-C again stops at once, keeping the checkpoint of step 7" in \
        capsys.readouterr().err
    previous = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(KeyboardInterrupt):
            cb._on_signal(signal.SIGINT, None)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    cb.on_exception(_Trainer(), None, KeyboardInterrupt())  # Lightning's handling
    stop = cb.stop_message(tmp_path)
    assert stop.status == 130 and str(stop).startswith(
        f"stopped by SIGINT at step 12: the checkpoint of step 7 is kept in {ckpt}")


def test_sigterm_then_ctrl_c_stops_at_once(tmp_path):
    from src.callbacks.checkpoint import PeriodicCheckpoint

    cb = PeriodicCheckpoint(tmp_path / "last.ckpt", 0)
    cb._on_signal(signal.SIGTERM, None)
    cb._on_signal(signal.SIGTERM, None)  # a second SIGTERM: still the saved stop
    assert cb.stop_requested == "SIGTERM"
    previous = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(KeyboardInterrupt):
            cb._on_signal(signal.SIGINT, None)
    finally:
        signal.signal(signal.SIGINT, previous)


class _Crash(Exception):
    """The machine failing (as a SIGKILL would) at a chosen moment of the fake clock."""


def test_a_time_triggered_checkpoint_resumes_to_the_same_metrics(full, tmp_path,
                                                                 monkeypatch):
    """checkpoint.every_minutes=1, no step saves, a clock that advances 25 s per reading:
    a save is due every third step (75 s >= 60 s), made at a step boundary (deferred by one
    step at an epoch's last batch, as the step saves). The run dies at step 19; the
    time-triggered checkpoint of step 16 resumes to the uninterrupted run's metrics."""
    from src.callbacks import checkpoint as module

    readings = []
    saves = []
    real_save = module.PeriodicCheckpoint._save

    def clock() -> float:
        readings.append(None)
        return 25.0 * len(readings)

    def save(self, trainer) -> None:
        real_save(self, trainer)
        saves.append(trainer.global_step)

    monkeypatch.setattr(module, "_now", clock)
    monkeypatch.setattr(module.PeriodicCheckpoint, "_save", save)
    monkeypatch.setattr(module.PeriodicCheckpoint, "on_train_batch_end",
                        _crash_after(module.PeriodicCheckpoint.on_train_batch_end, 18))
    run = tmp_path / "timed"
    res = train_cli(*SHORT, "checkpoint.every_n_steps=0", "checkpoint.every_minutes=1",
                    f"hydra.run.dir={run}")
    assert res.returncode == 1 and "_Crash" in res.stderr
    # steps 3, 6, 9, 12 by time; 15 is an epoch's last batch (5 per epoch): saved at 16
    assert saves == [3, 6, 9, 12, 16]
    ckpt = run / "checkpoints" / "last.ckpt"
    assert torch.load(ckpt, weights_only=True)["global_step"] == 16
    monkeypatch.undo()
    res = train_cli("resume=true", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert _metrics(run) == _metrics(full)


def _crash_after(hook, step: int):
    """on_train_batch_end that raises _Crash once the trainer is past `step`."""
    def wrapped(self, trainer, *args) -> None:
        if trainer.global_step > step:
            raise _Crash
        hook(self, trainer, *args)
    return wrapped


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
    from src.models.represent import encode_set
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


def test_ctrl_c_outside_the_training_loop_says_what_is_kept(tmp_path):
    from src.train import _interrupted

    assert _interrupted(tmp_path) == "stopped by SIGINT before training started"
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"x")
    assert f"continue with {python()} -m src.train resume=true hydra.run.dir=" in \
        _interrupted(tmp_path)
    (tmp_path / "metrics.json").write_text("{}")  # trained: interrupted while scoring
    assert _interrupted(tmp_path) == (
        f"stopped by SIGINT after training: the trained run is kept in {tmp_path}; score it "
        f"with: {python()} -m src.evaluate run_dir={tmp_path}")
