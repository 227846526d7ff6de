"""Progress on every long stage (issue 32): each logs a start and an end line with its time
(src.io.console.stage, through logging: the console and train.log), bars show on a
terminal only, the numbers do not depend on either, and the training bar is closed when a
run stops on an error (not printed by tqdm's finaliser at interpreter exit)."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest

from src.callbacks.progress import StepProgress
from src.data.series import SeriesSet
from src.io.console import stage

EVAL = {"nominal_class": None, "classify": True, "cv10": False}
TIMED = re.compile(r" \.\.\. \d+\.\d s$")


def _lines(caplog, prefix: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith(prefix)]


def _start_end(caplog, prefix: str) -> tuple[str, str]:
    """The start line and the end line (with its time) of the one stage named `prefix`."""
    lines = _lines(caplog, prefix)
    assert len(lines) == 2, lines
    assert lines[0].endswith(" ..."), lines
    assert TIMED.search(lines[1]) and lines[1].startswith(lines[0][:-4]), lines
    return lines[0], lines[1]


def _blobs(n_per_class: int = 20, classes: int = 3, dim: int = 6, seed: int = 0):
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(classes), n_per_class)
    z = rng.normal(size=(len(y), dim)) + 3.0 * y[:, None]
    return z.astype(np.float32), y


def _series(n: int = 12, t: int = 30, c: int = 2, seed: int = 0) -> SeriesSet:
    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 2
    series = [(rng.normal(size=(t, c)) + k).astype(np.float32) for k in labels]
    return SeriesSet(series, labels.astype(np.int64), ["a", "b"], source="tiny.npz")


def test_stage_logs_start_end_and_a_failure(caplog):
    with caplog.at_level(logging.INFO):
        with stage("work"):
            pass
        with pytest.raises(KeyError), stage("broken"):
            raise KeyError("x")
    _start_end(caplog, "work")
    assert _lines(caplog, "broken")[1].startswith("broken ... failed after ")


def test_svm_grid_logs_its_50_fits_and_the_final_fit(caplog):
    from src.evaluation.classify import fit_svm

    z, y = _blobs()
    with caplog.at_level(logging.INFO):
        _, info = fit_svm(z, y)
    start, _ = _start_end(caplog, "SVM grid:")
    assert "50 fits (5 folds x 10 C) on 60 x 6 features" in start
    _start_end(caplog, "SVM: final fit, C = ")
    assert info["path"] == "grid"


def test_minirocket_fit_and_transform_log_and_a_chunked_bar_changes_no_value(
        caplog, monkeypatch):
    import src.models.featurizers as featurizers

    train, test = _series(), _series(n=9, seed=1)
    with caplog.at_level(logging.INFO):
        rocket = featurizers.MiniRocketFeatures(84, 8, "pad", seed=0).fit(train)
        whole = rocket.transform(test)
    start, _ = _start_end(caplog, "MiniRocket: fit")
    assert "84 kernels on 12 series of tiny.npz" in start
    _start_end(caplog, "MiniRocket: transform 9 series")
    monkeypatch.setattr(featurizers, "TRANSFORM_CHUNK", 2)  # 5 steps of the bar
    np.testing.assert_array_equal(rocket.transform(test), whole)
    assert whole.shape == (9, 84)


def test_final_scoring_logs_each_task_and_the_metrics_do_not_depend_on_logging(caplog):
    from src.evaluation.tasks import evaluate_representations

    z_train, y_train = _blobs(seed=0)
    z_test, y_test = _blobs(n_per_class=10, seed=1)
    args = (z_train, y_train, z_test, y_test, ["a", "b", "c"], EVAL)
    quiet = evaluate_representations(*args, seed=0, plots=False)
    with caplog.at_level(logging.INFO):
        loud = evaluate_representations(*args, seed=0, plots=False)
    assert loud == quiet and loud["classify/acc"] == 1.0  # separated blobs
    for prefix in ("scoring: cluster (60 series, 3 clusters)",
                   "scoring: cluster_test (30 series, 3 clusters)",
                   "scoring: classification (60 train, 30 test series)", "SVM grid:"):
        _start_end(caplog, prefix)


def test_export_logs_its_stage(caplog, small_encoder, tmp_path):
    from src.export import export_torchscript

    with caplog.at_level(logging.INFO):
        export_torchscript(small_encoder, tmp_path / "enc.pt")
    _start_end(caplog, "export: TorchScript")
    assert (tmp_path / "enc.pt").stat().st_size > 0


def test_a_run_stopped_by_an_error_closes_its_bar_at_once():
    """The stray `train: 6/6 ... s/step` at the end of `make test`: a bar left open by a
    run that raised was printed by tqdm's finaliser when the test process exited."""
    import lightning as L
    from lightning.pytorch.demos.boring_classes import BoringModel

    class Crash(L.Callback):
        def on_train_batch_end(self, trainer, *args) -> None:
            if trainer.global_step >= 3:
                raise RuntimeError("stop")

    progress = StepProgress(refresh_every=1)
    trainer = L.Trainer(max_steps=6, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False,
                        callbacks=[progress, Crash()], accelerator="cpu")
    with pytest.raises(RuntimeError, match="stop"):
        trainer.fit(BoringModel())
    assert progress.bar is None
