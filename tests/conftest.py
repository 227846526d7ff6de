"""Shared test fixtures: the real config, small encoders, random ragged series."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
SHARED_DATA = REPO.parent / "shared" / "data"


def compose_cfg(overrides: list[str] | None = None):
    """Compose the real conf/config.yaml with overrides (no Hydra run)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=overrides or [])


@pytest.fixture
def small_encoder():
    from src.models.encoder import CausalCNNEncoder

    torch.manual_seed(0)
    return CausalCNNEncoder(in_channels=3, channels=8, depth=4, reduced_size=12, out_dim=5,
                            kernel_size=3, negative_slope=0.01)


# A tiny TS-Rep run on BasicMotions (6 channels x 100 steps), made once per session by the
# real CLI, for the tests of what uses a finished run (encode, API, export).
TINY_RUN_ARGS = ["dataset=basicmotions", "trainer.max_steps=6", "model.encoder.channels=8",
                 "model.encoder.depth=3", "model.encoder.reduced_size=8",
                 "model.encoder.out_dim=4", "dataset.batch_size=8", "eval.after_train=false",
                 "callbacks.clusterability=null", "threads=1"]


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("tiny_run") / "run"
    res = subprocess.run([sys.executable, "-m", "src.train", *TINY_RUN_ARGS,
                          f"hydra.run.dir={run_dir}"], cwd=REPO, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return run_dir


@pytest.fixture(scope="module")
def one_thread():
    """torch on one thread for a module: on 2 shared cores more threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


TIMES = ("eval_time_s", "train_time_s", "steps_per_s")


def untimed(metrics: dict) -> dict:
    """A metrics.json object without its wall-clock times (which differ between reruns)."""
    return {k: v for k, v in metrics.items() if k not in TIMES}
