"""Shared test fixtures: the real config, small encoders, random ragged series."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import runpy
import subprocess
import sys
import traceback
import warnings
from pathlib import Path
from unittest.mock import patch

import pytest
import torch
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"


def shared_data_dir() -> Path:
    """The folder of the real data sets some tests read (uci_robot_failures/, borealtc/):
    $TSREP_SHARED_DATA where set (a clone anywhere), else <repo>/../shared/data."""
    env = os.environ.get("TSREP_SHARED_DATA", "").strip()
    return Path(env).expanduser() if env else REPO.parent / "shared" / "data"


SHARED_DATA = shared_data_dir()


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
TINY_RUN_ARGS = ["dataset=basicmotions", "model/encoder=small_cnn", "trainer.max_steps=6",
                 "dataset.batch_size=8", "eval.after_train=false",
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


@contextlib.contextmanager
def _src_train_in_process(argv: list[str]):
    """sys.argv set for `python -m src.train <argv>` for the body, which runs the module;
    Hydra's global state, the root logger, the warning filters and the working directory are
    restored afterwards, so in-process runs leave nothing behind for the other tests."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    root = logging.getLogger()
    handlers, level, cwd = root.handlers[:], root.level, os.getcwd()
    with patch.object(sys, "argv", ["src/train.py", *argv]), warnings.catch_warnings():
        warnings.filterwarnings("ignore", ".*found in sys.modules", RuntimeWarning)  # runpy's
        try:
            os.chdir(REPO)
            yield
        finally:
            os.chdir(cwd)
            GlobalHydra.instance().clear()
            HydraConfig.instance().cfg = None
            root.handlers[:] = handlers
            root.setLevel(level)


def _run_src_train() -> None:
    runpy.run_module("src.train", run_name="__main__", alter_sys=False)


def train_cli(*args: str) -> subprocess.CompletedProcess:
    """`python -m src.train <args>` run in this process, as the command line runs it (Hydra's
    own main: argument parsing, run folder, logging), without an interpreter start-up
    (~4-10 s of importing torch and Lightning per call on 2 cores).

    Returns what subprocess.run(..., capture_output=True, text=True) would: returncode 0 on
    success; a SystemExit's message goes to stderr with returncode 1, as the interpreter
    prints it; any other exception is printed as a Traceback (returncode 1).
    """
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            _src_train_in_process(list(args)):
        try:
            _run_src_train()
        except SystemExit as e:
            if isinstance(e.code, int) or e.code is None:
                code = e.code or 0
            else:
                print(e.code, file=sys.stderr)
                code = 1
        except Exception:  # what the interpreter would print for an escaped exception
            traceback.print_exc()
            code = 1
    return subprocess.CompletedProcess(["src.train", *args], code, out.getvalue(),
                                       err.getvalue())


def multirun(args: list[str]) -> None:
    """`python -m src.train -m <args>` in this process (output left to capsys); a non-zero
    exit fails the test. One BLAS thread: the GMM's tiny linear algebra crawls when BLAS
    threads contend."""
    from threadpoolctl import threadpool_limits

    with _src_train_in_process(["-m", *args]), threadpool_limits(1):
        warnings.simplefilter("ignore")
        try:
            _run_src_train()
        except SystemExit as e:
            assert not e.code, f"multirun failed: {e}"


def svm_near_pairs(seed: int, n: int = 60):
    """Representations z (n, 3) and labels y (n,) of 2 classes 1.5 apart, in which 6 pairs of
    points of different classes nearly coincide (1e-4 apart): C = inf has no finite solution
    in some StratifiedKFold(5) folds (sklearn: "dual coefficients or intercepts are not
    finite"), though every value is below 5."""
    import numpy as np

    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    z = rng.normal(size=(n, 3)) + 1.5 * y[:, None]
    for i in range(0, 24, 4):
        z[i + 1] = z[i] + rng.normal(size=3) * 1e-4
    return z, y
