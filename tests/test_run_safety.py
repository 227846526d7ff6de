"""No lost or overwritten runs: the run-folder guard, resume rules, the checkpoint written
before scoring, and safe loading pinned on every path (issue 14, items 3-5)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from tests.conftest import TINY_RUN_ARGS, compose_cfg, train_cli


def _copy(run: Path, tmp_path: Path, name: str = "run") -> Path:
    return Path(shutil.copytree(run, tmp_path / name))


def _train(*args: str) -> subprocess.CompletedProcess:
    return train_cli(*args)


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*"))
            if p.is_file() and p.name != "train.log"}


class _Evil:
    """Unpickling it runs `touch <marker>`: what a crafted checkpoint could do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_fresh_run_into_a_finished_run_is_refused_and_the_run_is_untouched(trained_run,
                                                                           tmp_path):
    run = _copy(trained_run, tmp_path)
    before = _snapshot(run)
    res = _train(*TINY_RUN_ARGS, "model.optimizer.lr=0.01", f"hydra.run.dir={run}")
    assert res.returncode == 1 and "Traceback" not in res.stderr + res.stdout
    assert f"{run} already holds a run" in res.stderr and "resume=true" in res.stderr
    assert "overwrite=true" in res.stderr
    assert _snapshot(run) == before  # .hydra/, checkpoint, metrics.json, tb/ byte for byte


def test_overwrite_replaces_the_run_without_mixing_its_events(trained_run, tmp_path):
    from src.train import run as run_cli

    run = _copy(trained_run, tmp_path)
    old_events = {p.name for p in (run / "tb").rglob("events.*")}
    cfg = compose_cfg(["paths.output_dir=unused", *TINY_RUN_ARGS, "trainer.max_steps=3",
                       "overwrite=true"])
    metrics = run_cli(cfg, run)
    assert metrics["steps"] == 3
    new_events = {p.name for p in (run / "tb").rglob("events.*")}
    assert new_events and not (new_events & old_events)
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3


def test_resume_extends_max_steps_exactly_and_refuses_what_it_would_ignore(trained_run,
                                                                           tmp_path):
    run = _copy(trained_run, tmp_path, "resumed")
    overrides = (run / ".hydra" / "overrides.yaml").read_text()
    res = _train("resume=true", "dataset=japanesevowels", "model.optimizer.lr=0.1",
                 f"hydra.run.dir={run}")
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "refused: dataset, model.optimizer.lr (0.001 in the run, 0.1 given)" in res.stderr
    assert (run / ".hydra" / "overrides.yaml").read_text() == overrides  # kept, not Hydra's

    res = _train("resume=true", *TINY_RUN_ARGS, "trainer.max_steps=9", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "trainer.max_steps=9" in (run / ".hydra" / "overrides.yaml").read_text()
    assert "dataset=basicmotions" in (run / ".hydra" / "overrides.yaml").read_text()
    assert "max_steps: 9" in (run / ".hydra" / "config.yaml").read_text()
    resumed = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert resumed["global_step"] == 9

    # 6 steps, then 3 more on resume == 9 steps in one go (same seed, same batches).
    from src.train import run as run_cli

    straight = tmp_path / "straight"  # in-process: the same code path as the CLI's, no start-up
    run_cli(compose_cfg(["paths.output_dir=unused", *TINY_RUN_ARGS, "trainer.max_steps=9"]),
            straight)
    expected = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)
    for key, value in expected["state_dict"].items():
        torch.testing.assert_close(resumed["state_dict"][key], value, rtol=0, atol=0, msg=key)


def test_the_checkpoint_is_written_before_the_final_scoring(tmp_path, monkeypatch):
    import src.callbacks.clusterability as clusterability_callback
    from src.train import train

    def broken(*args, **kwargs):
        raise RuntimeError("scoring failed")

    monkeypatch.setattr(clusterability_callback, "clusterability", broken)
    args = [a for a in TINY_RUN_ARGS if not a.startswith("callbacks.clusterability")]
    cfg = compose_cfg(["paths.output_dir=unused", *args,
                       "callbacks.clusterability.every_n_epochs=0"])  # scores at the end only
    with pytest.raises(RuntimeError, match="scoring failed"):
        train(cfg, tmp_path / "run")
    ckpt = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 6  # the trained weights survive a crash in scoring


def test_every_checkpoint_load_is_safe_even_when_torch_is_told_otherwise(trained_run, tmp_path,
                                                                         monkeypatch):
    from src import TSRep
    from src.run.load import CheckpointError, read_checkpoint
    from src.train import run as run_cli

    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    run = _copy(trained_run, tmp_path)
    marker = tmp_path / "payload_ran"
    ckpt = run / "checkpoints" / "last.ckpt"
    torch.save({"state_dict": _Evil(marker)}, ckpt)
    for load in (lambda: read_checkpoint(ckpt), lambda: TSRep.from_run(run),
                 lambda: TSRep.load(ckpt)):
        with pytest.raises(CheckpointError, match="refused by safe loading") as e:
            load()
        assert "weights_only=False" not in str(e.value)
    cfg = compose_cfg(["paths.output_dir=unused", *TINY_RUN_ARGS, "resume=true"])
    with pytest.raises(SystemExit, match="not a plain checkpoint"):
        run_cli(cfg, run)

    # Lightning's own load on resume is pinned too, not only our check before it.
    monkeypatch.setattr("src.train.read_checkpoint", lambda path: {})
    with pytest.raises(Exception, match="(?i)weights.only|unsupported global"):
        run_cli(cfg, run)
    assert not marker.exists()
